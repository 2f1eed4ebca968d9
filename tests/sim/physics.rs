//! Physics checks of the simulated VLP-32C against closed forms, decoding the genuine packets
//! with an independent minimal reader (layout and timing from VELODYNE.md).

use labeler::sim::drive::{LidarParams, Linear, Pose, ScanOut, Sweep, Traffic};
use labeler::sim::lidar::{ReturnMode, VLP32C_LASERS_DEG};
use labeler::sim::scene::{Ground, Material, Prim, Scene};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const H: f64 = 1.9;

fn params(rpm: f64, noise: f64) -> LidarParams {
    LidarParams {
        rpm,
        mode: ReturnMode::Strongest,
        range_noise_m: noise,
        max_range_m: 200.0,
        min_range_m: 1.0,
        grazing_min_deg: 1.0,
        foliage_pass: 0.0,
    }
}

fn sweep(rpm: f64, noise: f64) -> Sweep {
    Sweep::new(
        params(rpm, noise),
        Pose::from_rpy(0.0, 0.0, 0.0, [0.0, 0.0, H]),
        0,
        0.05,
        ChaCha8Rng::seed_from_u64(1),
    )
}

/// (packet stamp ns, block, laser, raw distance, block azimuth cdeg) of every return.
fn returns(scan: &ScanOut) -> Vec<(i64, usize, usize, u16, u16)> {
    let mut out = Vec::new();
    for (p, stamp) in &scan.packets {
        assert_eq!(p[1205], 0x28);
        for b in 0..12 {
            let o = b * 100;
            assert_eq!(&p[o..o + 2], &[0xFF, 0xEE]);
            let az = u16::from_le_bytes([p[o + 2], p[o + 3]]);
            for j in 0..32 {
                let q = o + 4 + 3 * j;
                let d = u16::from_le_bytes([p[q], p[q + 1]]);
                if d != 0 {
                    out.push((*stamp, b, j, d, az));
                }
            }
        }
    }
    out
}

#[test]
fn flat_ground_rings_match_h_over_tan() {
    let sigma = 0.02;
    let scene = Scene::new(Ground::flat(-100.0, -100.0, 0.5, 400, 400, 0.0), vec![]);
    let motion = Linear {
        p0: [0.0, 0.0, 0.0],
        yaw_rad: 0.0,
        speed_mps: 0.0,
    };
    let mut s = sweep(600.0, sigma);
    let scan = s.next_scan(&scene, &motion, &Traffic { paths: vec![] });
    let mut sum = [0.0f64; 32];
    let mut n = [0usize; 32];
    for (_, _, j, d, _) in returns(&scan) {
        let w = VLP32C_LASERS_DEG[j].0.to_radians();
        let expected = H / (-w).tan();
        let r = d as f64 * 0.004;
        assert!(
            w < 0.0,
            "laser {j} (elevation {}) returned from flat ground",
            VLP32C_LASERS_DEG[j].0
        );
        let radius = r * w.cos();
        assert!(
            (radius - expected).abs() < 5.0 * sigma + 0.004,
            "laser {j}: radius {radius} vs {expected}"
        );
        sum[j] += radius;
        n[j] += 1;
    }
    for j in 0..32 {
        let w = VLP32C_LASERS_DEG[j].0.to_radians();
        if w < 0.0 && H / (-w).tan() < 90.0 {
            // Lasers whose ring lies inside the 100 m ground return on (nearly) every firing.
            assert!(n[j] > 1700, "laser {j}: {} returns", n[j]);
            let mean = sum[j] / n[j] as f64;
            let tol = 4.0 * sigma / (n[j] as f64).sqrt() + 0.002;
            assert!(
                (mean - H / (-w).tan()).abs() < tol,
                "laser {j}: mean radius {mean}"
            );
        }
    }
}

fn room() -> Scene {
    let g = Ground::flat(-40.0, -40.0, 0.5, 160, 160, 0.0);
    let wall = |c: [f64; 2], yaw: f64| Prim::boxed(c, yaw, 70.0, 1.0, -1.0, 20.0, Material::Wall);
    Scene::new(
        g,
        vec![
            wall([30.5, 0.0], std::f64::consts::FRAC_PI_2),
            wall([-30.5, 0.0], std::f64::consts::FRAC_PI_2),
            wall([0.0, 30.5], 0.0),
            wall([0.0, -30.5], 0.0),
        ],
    )
}

#[test]
fn points_per_rotation_match_nominal_count() {
    let scene = room();
    let motion = Linear {
        p0: [0.0, 0.0, 0.0],
        yaw_rad: 0.0,
        speed_mps: 0.0,
    };
    for (rpm, lo, hi) in [(600.0, 150, 151), (1200.0, 75, 76), (300.0, 301, 302)] {
        let mut s = sweep(rpm, 0.01);
        for _ in 0..3 {
            let scan = s.next_scan(&scene, &motion, &Traffic { paths: vec![] });
            let packets = scan.packets.len();
            assert!((lo..=hi).contains(&packets), "rpm {rpm}: {packets} packets");
            // In a closed room every firing returns: 12 blocks × 32 lasers per packet.
            assert_eq!(returns(&scan).len(), packets * 384, "rpm {rpm}");
            assert_eq!(scan.points.len(), packets * 384);
            // Nominal 1206-byte packet rate: 1 / (12 × 55.296 µs) = 1507 packets/s.
            let period_ns = (scan.end_ns - scan.start_ns) as f64;
            assert!((period_ns - packets as f64 * 663_552.0).abs() < 1.0);
            let rot_ns = 60e9 / rpm;
            assert!(
                (period_ns - rot_ns).abs() < 663_552.0,
                "rpm {rpm}: period {period_ns}"
            );
        }
    }
}

#[test]
fn moving_sensor_distorts_a_straight_wall_as_the_closed_form() {
    let x_wall = 25.0;
    let v = 20.0;
    let g = Ground::flat(-60.0, -60.0, 0.5, 240, 240, 0.0);
    let wall = Prim::boxed(
        [x_wall + 0.5, 0.0],
        0.0,
        1.0,
        100.0,
        -1.0,
        10.0,
        Material::Wall,
    );
    let scene = Scene::new(g, vec![wall]);
    let motion = Linear {
        p0: [0.0, 0.0, 0.0],
        yaw_rad: 0.0,
        speed_mps: v,
    };
    let sigma = 0.01;
    let mut s = sweep(600.0, sigma);
    let scan = s.next_scan(&scene, &motion, &Traffic { paths: vec![] });
    let deg_per_ns = 600.0 * 6.0 * 1e-9;
    let (mut n, mut st, mut sx, mut stt, mut stx) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (stamp, b, j, d, az) in returns(&scan) {
        let (elev, rc) = VLP32C_LASERS_DEG[j];
        if elev != 0.0 {
            continue;
        }
        // Firing time from the documented timing; azimuth from the block's plus rotation.
        let dt_ns = b as f64 * 55_296.0 + (j / 2) as f64 * 2_304.0;
        let t_s = (stamp as f64 + dt_ns) * 1e-9;
        let alpha = (az as f64 / 100.0 + deg_per_ns * (j / 2) as f64 * 2_304.0 - rc).to_radians();
        let r = d as f64 * 0.004;
        let c = alpha.cos();
        if c < 0.5 {
            continue;
        }
        let sensor_x = v * t_s + 1.0 * 0.0;
        let expected = (x_wall - sensor_x) / c;
        assert!(
            (r - expected).abs() < 5.0 * sigma + 0.004 + expected * 1e-4,
            "r {r} vs {expected} at t {t_s}"
        );
        // Apparent wall position if the motion were ignored: x_wall − v·t.
        let x_app = r * c;
        n += 1.0;
        st += t_s;
        sx += x_app;
        stt += t_s * t_s;
        stx += t_s * x_app;
    }
    assert!(n > 300.0, "{n} wall points");
    let slope = (n * stx - st * sx) / (n * stt - st * st);
    assert!(
        (slope + v).abs() < 0.02 * v,
        "apparent wall moves at {slope} m/s, expected {}",
        -v
    );
}

#[test]
fn dual_return_doubles_packets_and_pairs_blocks() {
    let scene = room();
    let motion = Linear {
        p0: [0.0, 0.0, 0.0],
        yaw_rad: 0.0,
        speed_mps: 0.0,
    };
    let mut p = params(600.0, 0.01);
    p.mode = ReturnMode::Dual;
    let mut s = Sweep::new(
        p,
        Pose::from_rpy(0.0, 0.0, 0.0, [0.0, 0.0, H]),
        0,
        0.05,
        ChaCha8Rng::seed_from_u64(1),
    );
    let scan = s.next_scan(&scene, &motion, &Traffic { paths: vec![] });
    assert!(
        (301..=302).contains(&scan.packets.len()),
        "{} packets",
        scan.packets.len()
    );
    for (pk, _) in &scan.packets {
        assert_eq!(pk[1204], 0x39);
        for b in (0..12).step_by(2) {
            // Blocks (i, i+1) share one firing: same azimuth; one surface: same echo.
            assert_eq!(
                pk[b * 100 + 2..b * 100 + 4],
                pk[(b + 1) * 100 + 2..(b + 1) * 100 + 4]
            );
        }
    }
    assert_eq!(returns(&scan).len(), scan.packets.len() * 384);
}
