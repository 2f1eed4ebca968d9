//! Motion stage: compensation against closed forms, trajectory and inputs against simulator
//! truth, and bad input (bags written with the simulator's own CDR writers).

use std::collections::BTreeMap;

use arrow_array::{Array, Int64Array};
use labeler::geo::Projector;
use labeler::motion::{
    self, compensate, default_vehicles, Compensation, Iso3, MotionConfig, RateSource, Trajectory,
};
use labeler::sim::{self, msgs, output, SimConfig};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

use crate::common::{self, column_f64};

const S: f64 = 0.1; // sweep period, s
const CUT_DEG: f64 = 180.0; // front of the car mid-scan

/// Rays of a spinning lidar towards a wall x = `wall_x` (lidar frame at t = 0): azimuth
/// (Velodyne: clockwise from +x), elevation, and the firing time S·θ/360 from the cut.
fn rays() -> Vec<(f64, f64, f64)> {
    let mut v = Vec::new();
    for k in 0..600 {
        let az = (300.0 + k as f64 * 0.2) % 360.0; // −60° … +60°
        for elev in [-10.0f64, -3.0, 0.0, 5.0] {
            let theta = (az - CUT_DEG).rem_euclid(360.0);
            v.push((az, elev, S * theta / 360.0));
        }
    }
    v
}

fn dir(az_deg: f64, elev_deg: f64) -> [f64; 3] {
    let (a, e) = (az_deg.to_radians(), elev_deg.to_radians());
    [e.cos() * a.cos(), -e.cos() * a.sin(), e.sin()]
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// base₀ ← base_t for constant speed and yaw rate, written out independently of the crate.
fn ctrv_pose(v: f64, w: f64, t: f64) -> Iso3 {
    let phi = w * t;
    let (x, y) = if w.abs() < 1e-12 {
        (v * t, 0.0)
    } else {
        (v / w * phi.sin(), v / w * (1.0 - phi.cos()))
    };
    Iso3::from_rpy(0.0, 0.0, phi, [x, y, 0.0])
}

/// Sample a wall at x = 20 m in the world (= base₀) frame from a lidar mounted at `ext` on a
/// base moving as CTRV: the ray at azimuth az leaves the lidar at its own time.
/// (points in the lidar frame, azimuths, times, true points in the world).
type Sampled = (Vec<[f32; 3]>, Vec<f32>, Vec<f32>, Vec<[f64; 3]>);

fn sample_wall(v: f64, w: f64, ext: &Iso3) -> Sampled {
    let (mut p, mut az, mut dt, mut world) = (vec![], vec![], vec![], vec![]);
    for (a, e, t) in rays() {
        let lidar_t = ctrv_pose(v, w, t).compose(ext);
        let d_l = dir(a, e);
        let d_w = lidar_t.rotate(d_l);
        let o = lidar_t.t;
        let s = (20.0 - o[0]) / d_w[0];
        let hit = [o[0] + s * d_w[0], o[1] + s * d_w[1], o[2] + s * d_w[2]];
        let pl = lidar_t.inverse().apply(hit);
        p.push(pl.map(|x| x as f32));
        az.push(a as f32);
        dt.push(t as f32);
        world.push(hit);
    }
    (p, az, dt, world)
}

#[test]
fn straight_line_paper_and_ctrv_exact_none_off_by_v_dt() {
    let v = 70.0 / 3.6;
    let ext = Iso3::IDENTITY;
    let (p, az, dt, world) = sample_wall(v, 0.0, &ext);
    let mut out = Vec::new();
    for method in [Compensation::Paper, Compensation::Ctrv] {
        compensate(method, &p, &az, &dt, S, CUT_DEG, v, 0.0, &ext, &mut out);
        let worst = out
            .iter()
            .zip(&world)
            .map(|(a, b)| dist(*a, *b))
            .fold(0.0, f64::max);
        // f32 inputs at 20–40 m carry ~3 µm rounding; the models themselves are exact here.
        assert!(worst < 2e-5, "{method:?}: worst {worst} m");
    }
    compensate(
        Compensation::None,
        &p,
        &az,
        &dt,
        S,
        CUT_DEG,
        v,
        0.0,
        &ext,
        &mut out,
    );
    for ((q, w), t) in out.iter().zip(&world).zip(&dt) {
        let expect = v * f64::from(*t);
        assert!(
            (dist(*q, *w) - expect).abs() < 2e-5,
            "{} vs {expect}",
            dist(*q, *w)
        );
    }
}

#[test]
fn turn_ctrv_recovers_wall_paper_off_by_rotation_none_by_motion() {
    // 70 km/h on a 40 m radius, lidar 1.5 m ahead of and 0.3 m left of the rear axle, 2° yaw.
    let v = 70.0 / 3.6;
    let w = v / 40.0;
    let ext = Iso3::from_rpy(0.0, 0.0, 2f64.to_radians(), [1.5, 0.3, 1.9]);
    let (p, az, dt, world) = sample_wall(v, w, &ext);
    let einv = ext.inverse();
    let truth: Vec<[f64; 3]> = world.iter().map(|x| einv.apply(*x)).collect();
    let mut out = Vec::new();
    compensate(
        Compensation::Ctrv,
        &p,
        &az,
        &dt,
        S,
        CUT_DEG,
        v,
        w,
        &ext,
        &mut out,
    );
    let worst = out
        .iter()
        .zip(&truth)
        .map(|(a, b)| dist(*a, *b))
        .fold(0.0, f64::max);
    assert!(worst < 1e-3, "ctrv worst {worst} m");
    assert!(
        worst < 5e-5,
        "ctrv should be exact up to f32 rounding: {worst} m"
    );

    // Paper: x += v·Δt in the lidar frame, no rotation. Its error is exactly
    // E⁻¹·B(t)·E·p − (p + v·t·x̂), evaluated here from the closed-form arc.
    compensate(
        Compensation::Paper,
        &p,
        &az,
        &dt,
        S,
        CUT_DEG,
        v,
        w,
        &ext,
        &mut out,
    );
    let mut mean_err = 0.0;
    for i in 0..p.len() {
        let t = f64::from(dt[i]);
        let pl = p[i].map(f64::from);
        let expect_paper = [pl[0] + v * t, pl[1], pl[2]];
        assert!(dist(out[i], expect_paper) < 1e-6); // f32 azimuth vs f32 dt
        let err = dist(out[i], truth[i]);
        let predicted = dist(expect_paper, truth[i]);
        assert!((err - predicted).abs() < 5e-5);
        // First order: rotation by ωt of a point at range r moves it by ≈ r·ω·t.
        let r = (pl[0] * pl[0] + pl[1] * pl[1]).sqrt();
        assert!(
            (err - r * w * t).abs() < 0.05 * r * w * t + 0.02,
            "{err} vs {}",
            r * w * t
        );
        mean_err += err;
    }
    mean_err /= p.len() as f64;
    eprintln!("70 km/h, R = 40 m: paper mean error {mean_err:.3} m, ctrv worst {worst:.1e} m");
    assert!(
        mean_err > 0.3,
        "paper error in the turn should be decimetres: {mean_err}"
    );

    compensate(
        Compensation::None,
        &p,
        &az,
        &dt,
        S,
        CUT_DEG,
        v,
        w,
        &ext,
        &mut out,
    );
    let none_mean: f64 = out
        .iter()
        .zip(&truth)
        .map(|(a, b)| dist(*a, *b))
        .sum::<f64>()
        / p.len() as f64;
    let vdt_mean: f64 = dt.iter().map(|t| v * f64::from(*t)).sum::<f64>() / p.len() as f64;
    assert!(none_mean > 0.8 * vdt_mean, "{none_mean} vs v·dt {vdt_mean}");
}

#[test]
fn lidar_pose_in_map_composes_base_and_extrinsic() {
    let base = motion::VehiclePose {
        stamp_ns: 0,
        east_m: 100.0,
        north_m: 200.0,
        up_m: 50.0,
        roll_rad: 0.0,
        pitch_rad: 0.0,
        yaw_rad: std::f64::consts::FRAC_PI_2,
        sigma_e_m: 0.0,
        sigma_n_m: 0.0,
        cov_en_m2: 0.0,
        sigma_yaw_rad: 0.0,
    };
    let ext = motion::Extrinsics {
        lidar_in_base: Iso3::from_rpy(0.0, 0.0, 0.0, [1.0, 0.0, 2.0]),
        gnss_in_base_m: [0.0; 3],
    };
    let m = motion::lidar_pose_in_map(&base, &ext);
    // Facing north, 1 m forward is 1 m north.
    assert!(dist(m.t, [100.0, 201.0, 52.0]) < 1e-12);
    assert!(dist(m.apply([1.0, 0.0, 0.0]), [100.0, 202.0, 52.0]) < 1e-12);
}

#[test]
fn simulated_roundabout_poses_match_truth_within_reported_sigma() {
    let cfg = SimConfig {
        cell_m: 0.4,
        max_range_m: 40.0,
        moving_vehicles: 0,
        pedestrians: 0,
        range_noise_m: 0.0,
        lidar_xyz_m: [1.3, 0.1, 1.85],
        lidar_rpy_deg: [0.5, -1.0, 2.0],
        gnss_xyz_m: [-0.4, 0.2, 1.7],
        ..SimConfig::default()
    };
    let seed = 11;
    let world = sim::build_world("roundabout", seed, &cfg).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let bag_path = dir.path().join("roundabout_s11.mcap");
    let scans_path = dir.path().join("roundabout_s11.truth_scans.parquet");
    let bag = std::fs::File::create(&bag_path).unwrap();
    let (mut scans, mut points) = (Vec::new(), Vec::new());
    sim::run_drive(
        &world,
        &cfg,
        seed,
        3.0,
        bag,
        &mut points,
        &mut scans,
        &mut |_| {},
    )
    .unwrap();
    std::fs::write(&scans_path, &scans).unwrap();
    std::fs::write(dir.path().join("roundabout_s11.dbc"), output::DBC).unwrap();

    let rec = labeler::recording::open(&bag_path).unwrap();
    let mcfg = MotionConfig::default();
    let inputs = motion::read_inputs(&rec, &mcfg, &default_vehicles(), None).unwrap();
    assert_eq!(inputs.extrinsics_source, "tf_static");
    assert_eq!(inputs.speed_source, RateSource::Can);
    assert_eq!(inputs.yaw_rate_source, RateSource::Can);
    assert!(inputs.skipped.is_empty(), "{:?}", inputs.skipped);
    // Extrinsics from /tf_static equal the simulator's mounting (not the "sim" profile).
    let r = cfg.lidar_rpy_deg.map(f64::to_radians);
    let want = Iso3::from_rpy(r[0], r[1], r[2], cfg.lidar_xyz_m);
    let got = inputs.extrinsics.lidar_in_base;
    for i in 0..3 {
        assert!((got.t[i] - want.t[i]).abs() < 1e-12);
        assert!((inputs.extrinsics.gnss_in_base_m[i] - cfg.gnss_xyz_m[i]).abs() < 1e-12);
        for j in 0..3 {
            assert!((got.r[i][j] - want.r[i][j]).abs() < 1e-12);
        }
    }
    // CAN speed = true speed at the frame stamp, within half the DBC's 0.01 km/h step.
    let start_ns = cfg.start_unix_s * 1_000_000_000;
    assert!(inputs.speeds.len() >= 140, "{}", inputs.speeds.len());
    for s in &inputs.speeds {
        let truth = world
            .traj
            .state((s.stamp_ns - start_ns) as f64 * 1e-9)
            .speed_mps;
        assert!(
            (s.speed_mps - truth).abs() <= 0.005 / 3.6 + 1e-9,
            "{} vs {truth}",
            s.speed_mps
        );
    }
    for w in &inputs.yaw_rates {
        let truth = world
            .traj
            .state((w.stamp_ns - start_ns) as f64 * 1e-9)
            .yaw_rate_rps;
        assert!((w.yaw_rate_rps - truth).abs() <= 0.005f64.to_radians() + 1e-9);
    }

    // Truth is in the town's local transverse Mercator frame.
    let proj = Projector::local(cfg.origin_lat_deg, cfg.origin_lon_deg).unwrap();
    let traj = Trajectory::new(&inputs, &proj, mcfg.max_pose_gap_s).unwrap();
    assert!(traj.skipped.is_empty(), "{:?}", traj.skipped);
    let file = std::fs::File::open(&scans_path).unwrap();
    let mut reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .unwrap()
        .build()
        .unwrap();
    let b = reader.next().unwrap().unwrap();
    let starts = b.column_by_name("start_ns").unwrap();
    let starts = starts.as_any().downcast_ref::<Int64Array>().unwrap();
    let (bx, by, byaw) = (
        column_f64(&b, "base_x_m"),
        column_f64(&b, "base_y_m"),
        column_f64(&b, "base_yaw_rad"),
    );
    let (lx, ly, speed) = (
        column_f64(&b, "lidar_x_m"),
        column_f64(&b, "lidar_y_m"),
        column_f64(&b, "speed_mps"),
    );
    let (mut within, mut n, mut z2, mut worst_yaw) = (0usize, 0usize, 0.0, 0.0f64);
    for i in 0..b.num_rows() {
        let t = starts.value(i);
        let Some(p) = traj.pose_at(t) else {
            // Only the first scan may start before the first fix.
            assert!(i == 0, "scan {i} has no pose");
            continue;
        };
        let (ze, zn) = (
            (p.east_m - bx[i]) / p.sigma_e_m,
            (p.north_m - by[i]) / p.sigma_n_m,
        );
        within += usize::from(ze.abs() < 4.0) + usize::from(zn.abs() < 4.0);
        n += 2;
        z2 += ze * ze + zn * zn;
        let dyaw = (p.yaw_rad - byaw[i] + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
        worst_yaw = worst_yaw.max(dyaw.abs());
        // The lidar origin in the map follows with the same accuracy.
        let l = motion::lidar_pose_in_map(&p, &inputs.extrinsics);
        assert!((l.t[0] - lx[i]).abs() < 4.0 * p.sigma_e_m + 0.01);
        assert!((l.t[1] - ly[i]).abs() < 4.0 * p.sigma_n_m + 0.01);
        let v = traj.speed_at(t).unwrap();
        assert!((v - speed[i]).abs() < 0.02, "speed {v} vs {}", speed[i]);
        assert!(traj.nearest_speed_before(t).is_some() && traj.yaw_rate_at(t).is_some());
    }
    eprintln!(
        "{} scans, {n} normalised errors: {within} within 4σ, mean z² {:.3}, worst yaw {:.4}°",
        b.num_rows(),
        z2 / n as f64,
        worst_yaw.to_degrees()
    );
    assert!(n >= 50, "{n}");
    assert!(within as f64 >= 0.99 * n as f64, "{within}/{n} within 4σ");
    assert!(
        z2 / (n as f64) < 4.0,
        "normalised errors too large: mean z² {}",
        z2 / n as f64
    );
    assert!(
        worst_yaw.to_degrees() < 1.0,
        "worst yaw error {}°",
        worst_yaw.to_degrees()
    );
    // Outside the drive: no pose.
    assert!(traj.pose_at(start_ns - 1_000_000_000).is_none());

    compensation_against_truth_points(&bag_path, &points, &world, &cfg, &traj, &inputs.extrinsics);
}

/// Decoded scans compensated with each method and put in the map with the *true* lidar pose
/// at the scan start: the distance to the true hit point is the compensation error alone.
fn compensation_against_truth_points(
    bag_path: &std::path::Path,
    points: &[u8],
    world: &sim::World,
    cfg: &SimConfig,
    traj: &Trajectory,
    ext: &motion::Extrinsics,
) {
    use arrow_array::cast::AsArray;
    use arrow_array::types::{Float32Type, Int64Type, UInt8Type};
    use labeler::sim::drive::{Motion, RouteMotion};
    // Per laser, (stamp, true hit) sorted by stamp; the packet's whole-µs clock makes decoded
    // stamps agree with the truth to within 1 µs, so points match by nearest stamp.
    let mut truth: std::collections::HashMap<u8, Vec<(i64, [f64; 3])>> = Default::default();
    let points_path = bag_path.with_extension("truth_points.parquet");
    std::fs::write(&points_path, points).unwrap();
    let file = std::fs::File::open(&points_path).unwrap();
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .unwrap()
        .build()
        .unwrap();
    for b in reader {
        let b = b.unwrap();
        let stamp = b
            .column_by_name("stamp_ns")
            .unwrap()
            .as_primitive::<Int64Type>()
            .clone();
        let laser = b
            .column_by_name("laser")
            .unwrap()
            .as_primitive::<UInt8Type>()
            .clone();
        let xyz = ["x_m", "y_m", "z_m"].map(|n| {
            b.column_by_name(n)
                .unwrap()
                .as_primitive::<Float32Type>()
                .clone()
        });
        for i in 0..b.num_rows() {
            let p = [0, 1, 2].map(|k| f64::from(xyz[k].value(i)));
            truth
                .entry(laser.value(i))
                .or_default()
                .push((stamp.value(i), p));
        }
    }
    truth.values_mut().for_each(|v| v.sort_by_key(|x| x.0));
    let find = |laser: u8, t: i64| -> Option<[f64; 3]> {
        let v = truth.get(&laser)?;
        let i = v.partition_point(|x| x.0 < t);
        [i.checked_sub(1), Some(i)]
            .into_iter()
            .flatten()
            .filter_map(|j| v.get(j))
            .min_by_key(|x| (x.0 - t).abs())
            .filter(|x| (x.0 - t).abs() < 1_000)
            .map(|x| x.1)
    };
    let mut scans = Vec::new();
    labeler::pipeline::decode_recording(
        bag_path,
        None,
        &labeler::recording::RecordingConfig::default(),
        &labeler::sensor::velodyne::DecodeConfig::default(),
        |s| {
            scans.push(s);
            Ok(())
        },
    )
    .unwrap();
    let motion_model = RouteMotion {
        traj: &world.traj,
        scene: &world.scene,
        wheelbase_m: cfg.wheelbase_m,
    };
    let start_ns = cfg.start_unix_s * 1_000_000_000;
    let mut err = [0.0f64; 3];
    let mut n = 0usize;
    let mut out = Vec::new();
    for scan in scans.iter().filter(|s| s.complete) {
        let ts = (scan.start_ns - start_ns) as f64 * 1e-9;
        let l = motion_model.base_pose(ts).compose(&cfg.lidar_extrinsic());
        let lidar_true = Iso3 { r: l.r, t: l.p };
        let mid = scan.start_ns + 50_000_000;
        let (v, w) = (traj.speed_at(mid).unwrap(), traj.yaw_rate_at(mid).unwrap());
        let v_end = traj.nearest_speed_before(scan.end_ns).unwrap().speed_mps;
        for (k, (m, speed)) in [
            (Compensation::None, v),
            (Compensation::Paper, v_end),
            (Compensation::Ctrv, v),
        ]
        .into_iter()
        .enumerate()
        {
            motion::compensate_scan(m, scan, 0.1, speed, w, &ext.lidar_in_base, &mut out);
            for (p, q) in scan.points.iter().zip(&out) {
                if p.range_m > 40.0 {
                    continue;
                }
                if let Some(t) = find(p.laser_id, p.stamp_ns) {
                    err[k] += dist(lidar_true.apply(*q), t);
                    n += usize::from(k == 0);
                }
            }
        }
    }
    let mean = err.map(|e| e / n as f64);
    eprintln!(
        "{n} points: mean error none {:.4} m, paper {:.4} m, ctrv {:.4} m",
        mean[0], mean[1], mean[2]
    );
    assert!(n > 100_000, "{n} matched points");
    // Range quantisation (4 mm) and f32 coordinates bound what any method can reach.
    assert!(mean[2] < 0.01, "ctrv mean error {}", mean[2]);
    assert!(mean[2] < mean[1] && mean[1] < mean[0], "{mean:?}");
}

/// A bag with only the auxiliary topics, written with the simulator's writers.
fn aux_bag(path: &std::path::Path, fixes: &[(i8, [f64; 3])], can: bool, twist: bool) {
    let f = std::fs::File::create(path).unwrap();
    let mut bag = output::Bag::new(f).unwrap();
    let t0 = 1_704_067_200_000_000_000i64;
    let mut msgs_out: Vec<(i64, usize, Vec<u8>)> = Vec::new();
    for (k, (status, lla)) in fixes.iter().enumerate() {
        let t = t0 + k as i64 * 100_000_000;
        msgs_out.push((
            t,
            1,
            msgs::nav_sat_fix(t, "gnss", *status, *lla, [1e-4, 1e-4, 4e-4]),
        ));
        let q = [0.0, 0.0, 0.0, 1.0];
        msgs_out.push((t, 2, msgs::imu(t, "gnss", q, [1e-6; 3], 0.1, 1e-6)));
        if can {
            let d = output::yaw_rate_frame(0.1, 5.0);
            msgs_out.push((
                t,
                3,
                msgs::can_frame(t, "can", output::CAN_ID_YAW_RATE, d, 4),
            ));
        }
        if twist {
            msgs_out.push((
                t,
                4,
                msgs::twist_stamped(t, "base_link", [5.0, 0.0, 0.0], [0.0, 0.0, 0.1]),
            ));
        }
    }
    for (t, topic, d) in &msgs_out {
        bag.write(*topic, *t, d).unwrap();
    }
    bag.finish().unwrap();
}

#[test]
fn invalid_fixes_are_skipped_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.mcap");
    let ok = [48.7, 2.2, 100.0];
    aux_bag(
        &path,
        &[
            (2, ok),
            (-1, ok),
            (2, [f64::NAN, 2.2, 100.0]),
            (0, ok),
            (2, ok),
        ],
        false,
        true,
    );
    let rec = labeler::recording::open(&path).unwrap();
    let inputs =
        motion::read_inputs(&rec, &MotionConfig::default(), &default_vehicles(), None).unwrap();
    assert_eq!(inputs.fixes.len(), 3);
    let want: BTreeMap<String, u64> = [
        ("/gnss/fix: status -1 (no fix)".to_string(), 1),
        ("/gnss/fix: non-finite position".to_string(), 1),
    ]
    .into_iter()
    .collect();
    assert_eq!(inputs.skipped, want);
    // No /tf_static and no CAN: vehicle profile and twist fallback, said so.
    assert_eq!(inputs.extrinsics_source, "vehicle profile sim");
    assert_eq!(inputs.speed_source, RateSource::Twist);
    assert_eq!(inputs.yaw_rate_source, RateSource::Imu);
    assert_eq!(inputs.speeds.len(), 5);
    // The 0.3 s gap left by the skipped fixes is bridged with the default 0.5 s, not with 0.15 s.
    let proj = Projector::local(48.7, 2.2).unwrap();
    let t0 = 1_704_067_200_000_000_000i64;
    let traj = Trajectory::new(&inputs, &proj, 0.5).unwrap();
    let p = traj.pose_at(t0 + 250_000_000).unwrap();
    // Antenna at the origin, 1.8 m above base_link, heading east: base_link below it.
    assert!(p.east_m.abs() < 1e-6 && p.north_m.abs() < 1e-6 && (p.up_m - 98.2).abs() < 1e-6);
    assert!((p.sigma_e_m - 0.01).abs() < 1e-12);
    assert!(Trajectory::new(&inputs, &proj, 0.15)
        .unwrap()
        .pose_at(t0 + 250_000_000)
        .is_none());
}

#[test]
fn dbc_without_configured_signal_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("drive.mcap");
    aux_bag(&path, &[(2, [48.7, 2.2, 100.0])], true, false);
    let dbc = dir.path().join("drive.dbc");
    std::fs::write(&dbc, output::DBC.replace("VEHICLE_SPEED", "SPEED_X")).unwrap();
    let rec = labeler::recording::open(&path).unwrap();
    let e = motion::read_inputs(&rec, &MotionConfig::default(), &default_vehicles(), None)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("drive.dbc") && e.contains("VEHICLE_SPEED") && e.contains("SPEED_X"),
        "{e}"
    );
    // With the full DBC beside the bag, CAN decodes: 5 km/h and 0.1 rad/s within a step.
    std::fs::write(&dbc, output::DBC).unwrap();
    let i = motion::read_inputs(&rec, &MotionConfig::default(), &default_vehicles(), None).unwrap();
    assert_eq!((i.speed_source, i.speeds.len()), (RateSource::Can, 1));
    assert!((i.speeds[0].speed_mps - 5.0).abs() < 0.005 / 3.6);
    assert!((i.yaw_rates[0].yaw_rate_rps - 0.1).abs() < 0.005f64.to_radians());
    assert_eq!(i.dbc_path.as_deref(), Some(dbc.as_path()));
}

fn same_angle(a: f64, b: f64) -> bool {
    use std::f64::consts::{PI, TAU};
    ((a - b + PI).rem_euclid(TAU) - PI).abs() < 1e-9
}

/// nav_msgs/msg/Odometry with heading `yaw_rad` and yaw rate `rate_rps`.
fn odometry(stamp_ns: i64, yaw_rad: f64, rate_rps: f64) -> Vec<u8> {
    let mut c = msgs::Cdr::new();
    c.header(stamp_ns, "odom");
    c.string("base_link");
    c.vec3([0.0; 3]);
    c.quat([0.0, 0.0, (yaw_rad / 2.0).sin(), (yaw_rad / 2.0).cos()]);
    let mut cov = [0.0; 36];
    cov[35] = 1e-4;
    cov.iter().for_each(|&x| c.f64(x));
    c.vec3([5.0, 0.0, 0.0]);
    c.vec3([0.0, 0.0, rate_rps]);
    [0.0; 36].iter().for_each(|&x| c.f64(x));
    c.buf
}

#[test]
fn odometry_heading_unwraps_and_removes_the_lever_arm() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("odom.mcap");
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .create(std::io::BufWriter::new(
            std::fs::File::create(&path).unwrap(),
        ))
        .unwrap();
    let schemas = msgs::schemas();
    let fix_schema = &schemas
        .iter()
        .find(|s| s.0 == "sensor_msgs/msg/NavSatFix")
        .unwrap()
        .1;
    let sf = w
        .add_schema(
            "sensor_msgs/msg/NavSatFix",
            "ros2msg",
            fix_schema.as_bytes(),
        )
        .unwrap();
    let so = w
        .add_schema("nav_msgs/msg/Odometry", "ros2msg", b"")
        .unwrap();
    let meta = BTreeMap::new();
    let cf = w.add_channel(sf, "/fix", "cdr", &meta).unwrap();
    let co = w.add_channel(so, "/odom", "cdr", &meta).unwrap();
    let t0 = 1_704_067_200_000_000_000i64;
    // Heading turns through ±π: 2.9, 3.0, … rad, wrapped as ROS publishes it.
    let yaw = |k: i64| 2.9 + 0.1 * k as f64;
    for k in 0..6i64 {
        let t = t0 + k * 100_000_000;
        let h = |ch, seq| mcap::records::MessageHeader {
            channel_id: ch,
            sequence: seq,
            log_time: t as u64,
            publish_time: t as u64,
        };
        let fix = msgs::nav_sat_fix(t, "gnss", 2, [48.7, 2.2, 100.0], [1e-4, 1e-4, 4e-4]);
        w.write_to_known_channel(&h(cf, k as u32), &fix).unwrap();
        let y = yaw(k);
        let wrapped =
            (y + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
        w.write_to_known_channel(&h(co, k as u32), &odometry(t, wrapped, 1.0))
            .unwrap();
    }
    w.finish().unwrap();
    drop(w);

    let rec = labeler::recording::open(&path).unwrap();
    let cfg = MotionConfig {
        vehicle: "zoecab".into(),
        ..MotionConfig::default()
    };
    let inputs = motion::read_inputs(&rec, &cfg, &default_vehicles(), None).unwrap();
    assert_eq!(inputs.heading_topic.as_deref(), Some("/odom"));
    assert_eq!(inputs.yaw_rate_source, RateSource::Odometry);
    assert_eq!(inputs.speed_source, RateSource::None);
    assert_eq!(inputs.extrinsics_source, "vehicle profile zoecab");
    let proj = Projector::local(48.7, 2.2).unwrap();
    let traj = Trajectory::new(&inputs, &proj, 0.5).unwrap();
    let arm = default_vehicles()["zoecab"].gnss_xyz_m;
    for k in [0i64, 2, 3, 5] {
        let p = traj.pose_at(t0 + k * 100_000_000).unwrap();
        let y = yaw(k);
        // Antenna at the projection origin (no grid convergence there): base_link = −R(yaw)·arm.
        assert!(
            (p.east_m + (y.cos() * arm[0] - y.sin() * arm[1])).abs() < 1e-6,
            "{k}"
        );
        assert!(
            (p.north_m + (y.sin() * arm[0] + y.cos() * arm[1])).abs() < 1e-6,
            "{k}"
        );
        assert!(same_angle(p.yaw_rad, y), "{k}: {} vs {y}", p.yaw_rad);
    }
    // Half-way across the ±π wrap the unwrapped interpolation gives 3.15 rad, not ~0.
    let p = traj.pose_at(t0 + 250_000_000).unwrap();
    assert!(same_angle(p.yaw_rad, 3.15), "{}", p.yaw_rad);
    assert!((traj.yaw_rate_at(t0 + 250_000_000).unwrap() - 1.0).abs() < 1e-12);
}

#[test]
fn real_lidar_only_bags_give_empty_inputs_and_profile_extrinsics() {
    for rel in [
        "velodyne/nebula_vlp16_dual.db3",
        "velodyne/nebula_vlp16_dual.mcap",
    ] {
        let Some(path) = common::real(rel) else {
            continue;
        };
        let rec = labeler::recording::open(&path).unwrap();
        let i =
            motion::read_inputs(&rec, &MotionConfig::default(), &default_vehicles(), None).unwrap();
        assert!(i.fixes.is_empty() && i.headings.is_empty() && i.speeds.is_empty());
        assert_eq!(
            (i.fix_topic.as_deref(), i.speed_source),
            (None, RateSource::None)
        );
        assert_eq!(i.extrinsics_source, "vehicle profile sim");
        assert!(i.skipped.is_empty(), "{rel}: {:?}", i.skipped);
        let proj = Projector::local(48.7, 2.2).unwrap();
        let traj = Trajectory::new(&i, &proj, 0.5).unwrap();
        assert!(traj.is_empty() && traj.pose_at(1_673_400_472_000_000_000).is_none());
    }
}

/// The spans said to hold no pose under the variance gate, against `pose_at` sampled every
/// 0.5 ms: no sampled time inside a span has a pose that passes, and the spans cover the
/// stretches they must (outside the fixes, a gap, segments above the gate at both ends).
#[test]
fn refused_spans_hold_no_pose_that_passes_the_gate() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("var.mcap");
    let mut bag = output::Bag::new(std::fs::File::create(&path).unwrap()).unwrap();
    let t0 = 1_704_067_200_000_000_000i64;
    // (σe², σn²) per fix at 10 Hz; None = fix missing (fixes 9–15: a 0.8 s gap).
    let var: Vec<Option<(f64, f64)>> = [
        (0.01, 0.01),
        (0.9, 0.01),
        (0.9, 0.01),
        (0.9, 0.9),
        (0.01, 0.9),
        (0.01, 0.9),
        (0.49, 0.49),
        (0.5, 0.5),
        (0.51, 0.01),
    ]
    .into_iter()
    .map(Some)
    .chain(std::iter::repeat_n(None, 7))
    .chain([(2.0, 2.0), (2.0, 2.0), (0.01, 0.01)].into_iter().map(Some))
    .collect();
    for (k, v) in var.iter().enumerate() {
        let t = t0 + k as i64 * 100_000_000;
        let q = [0.0, 0.0, 0.0, 1.0];
        bag.write(2, t, &msgs::imu(t, "gnss", q, [1e-6; 3], 0.1, 1e-6))
            .unwrap();
        if let Some((ve, vn)) = v {
            let fix = msgs::nav_sat_fix(t, "gnss", 2, [48.7, 2.2, 100.0], [*ve, *vn, 4.0 * ve]);
            bag.write(1, t, &fix).unwrap();
        }
    }
    bag.finish().unwrap();
    let rec = labeler::recording::open(&path).unwrap();
    let inputs =
        motion::read_inputs(&rec, &MotionConfig::default(), &default_vehicles(), None).unwrap();
    let proj = Projector::local(48.7, 2.2).unwrap();
    let traj = Trajectory::new(&inputs, &proj, 0.5).unwrap();
    let max = 0.5;
    let spans = traj.spans_refused_ns(max);
    assert!(spans.windows(2).all(|w| w[0].1 < w[1].0), "{spans:?}");
    let inside = |t: i64| spans.iter().any(|&(a, b)| a <= t && t <= b);
    let passes = |t: i64| {
        traj.pose_at(t)
            .is_some_and(|p| p.sigma_e_m.powi(2) <= max && p.sigma_n_m.powi(2) <= max)
    };
    let (mut refused, mut covered) = (0, 0);
    let mut t = t0 - 200_000_000;
    while t <= t0 + 2_100_000_000 {
        let ok = passes(t);
        assert!(!(ok && inside(t)), "t0 + {} ns passes the gate", t - t0);
        refused += usize::from(!ok);
        covered += usize::from(inside(t));
        t += 500_000;
    }
    // Before the first fix; fixes 1–3 (σe² above at both ends of 1–2, 2–3) and 3–5 (σn²);
    // the gap 8–16 merged with 16–17; after the last. Fix 6–8 (0.49, 0.5, 0.51) is not
    // refused throughout, nor 0–1, 5–6 or 17–18.
    let ms = |k: i64| t0 + k * 100_000_000;
    for (a, b) in [(ms(1), ms(5)), (ms(8), ms(17))] {
        assert!(
            spans.contains(&(a, b)),
            "[{}, {}] in {spans:?}",
            a - t0,
            b - t0
        );
    }
    assert_eq!(spans.first().map(|s| s.1), Some(t0 - 1));
    assert_eq!(spans.last().map(|s| s.0), Some(ms(18) + 1));
    // What is left out: the parts of segments with one end under the gate.
    assert!(covered * 10 >= refused * 8, "{covered} of {refused}");
}
