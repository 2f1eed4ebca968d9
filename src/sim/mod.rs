//! Simulator: procedural towns written as Lanelet2 maps, and drives through them written as
//! genuine ROS 2 recordings (VLP-32C packets, GNSS with covariance, heading, CAN, twist) with
//! exact per-point truth. Deterministic for a seed: ChaCha RNGs, ordered maps, stamps from the
//! config's epoch.
//!
//! Flow: [`town::build_town`] → [`scene::build_scene`] → [`drive::Sweep::next_scan`] per
//! rotation, with [`gnss::GnssModel`] and CAN between scans → [`output`] writers.

pub mod drive;
pub mod files;
pub mod gnss;
pub mod lidar;
pub mod msgs;
pub mod output;
pub mod scene;
pub mod town;
pub mod truth;

use std::io::{Seek, Write};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use drive::{LidarParams, Motion, Pose, RouteMotion, Sweep, Traffic, Trajectory};
pub use lidar::ReturnMode;
use output::{Bag, LocalProjection, PointsWriter, ScanTruth};

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum SimError {
    #[error(transparent)]
    Town(#[from] town::TownError),
    #[error("projection: {0}")]
    Projection(String),
    #[error("writing MCAP: {0}")]
    Mcap(String),
    #[error("writing Parquet: {0}")]
    Parquet(String),
    #[error("writing: {0}")]
    Io(String),
}

/// `[sim]` section.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Town origin latitude, degrees (WGS84). Default 48.7.
    pub origin_lat_deg: f64,
    /// Town origin longitude, degrees (WGS84). Default 2.2.
    pub origin_lon_deg: f64,
    /// Ellipsoidal height of the town's road level, m. Default 100.
    pub origin_alt_m: f64,
    /// Height-field cell size, m (0.05–0.5). Default 0.2.
    pub cell_m: f64,
    /// Rotor speed, revolutions per minute (300–1200). Default 600.
    pub rpm: f64,
    /// Return mode: "strongest", "last" or "dual". Default "strongest".
    pub return_mode: ReturnMode,
    /// Range noise σ, m (0–0.05). Default 0.02.
    pub range_noise_m: f64,
    /// No return past this range, m. Default 200.
    pub max_range_m: f64,
    /// No return closer than this, m. Default 1.0.
    pub min_range_m: f64,
    /// No return below this angle between beam and surface, degrees. Default 1.0.
    pub grazing_min_deg: f64,
    /// Probability that a beam through foliage also gives a last return (dual mode). Default 0.3.
    pub foliage_pass: f64,
    /// LiDAR position in base_link (x forward, y left, z up), m. Default [1.0, 0.0, 1.9].
    pub lidar_xyz_m: [f64; 3],
    /// LiDAR roll, pitch, yaw in base_link, degrees. Default [0, 0, 0].
    pub lidar_rpy_deg: [f64; 3],
    /// GNSS antenna position in base_link, m. Default [0.0, 0.0, 1.8].
    pub gnss_xyz_m: [f64; 3],
    /// Top speed on straights, km/h (5–70). Default 30.
    pub speed_kmh: f64,
    /// Lateral acceleration limit in curves, m/s². Default 2.0.
    pub lateral_accel_mps2: f64,
    /// Longitudinal acceleration limit, m/s². Default 1.5.
    pub long_accel_mps2: f64,
    /// Wheelbase (ground-following pitch), m. Default 2.7.
    pub wheelbase_m: f64,
    /// Track width (wheel speeds), m. Default 1.6.
    pub track_m: f64,
    /// GNSS/INS rate, Hz (1–50). Default 10.
    pub gnss_rate_hz: f64,
    /// Correlation time of the GNSS error, s. Default 10.
    pub gnss_tau_s: f64,
    /// CAN and twist rate, Hz (1–200). Default 50.
    pub can_rate_hz: f64,
    /// Moving vehicles on the opposite lane(s). Default 3.
    pub moving_vehicles: u32,
    /// Pedestrians standing on the sidewalks (static). Default 8.
    pub pedestrians: u32,
    /// First stamp of every drive, s since the Unix epoch. Default 1704067200 (2024-01-01).
    pub start_unix_s: i64,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            origin_lat_deg: 48.7,
            origin_lon_deg: 2.2,
            origin_alt_m: 100.0,
            cell_m: 0.2,
            rpm: 600.0,
            return_mode: ReturnMode::Strongest,
            range_noise_m: 0.02,
            max_range_m: 200.0,
            min_range_m: 1.0,
            grazing_min_deg: 1.0,
            foliage_pass: 0.3,
            lidar_xyz_m: [1.0, 0.0, 1.9],
            lidar_rpy_deg: [0.0; 3],
            gnss_xyz_m: [0.0, 0.0, 1.8],
            speed_kmh: 30.0,
            lateral_accel_mps2: 2.0,
            long_accel_mps2: 1.5,
            wheelbase_m: 2.7,
            track_m: 1.6,
            gnss_rate_hz: 10.0,
            gnss_tau_s: 10.0,
            can_rate_hz: 50.0,
            moving_vehicles: 3,
            pedestrians: 8,
            start_unix_s: 1_704_067_200,
        }
    }
}

impl SimConfig {
    pub fn validate(&self) -> Result<(), String> {
        let check = |ok: bool, what: &str, v: f64, range: &str| {
            if ok {
                Ok(())
            } else {
                Err(format!("{what} = {v} is outside {range}"))
            }
        };
        check(
            (-80.0..=80.0).contains(&self.origin_lat_deg),
            "origin_lat_deg",
            self.origin_lat_deg,
            "[-80, 80]",
        )?;
        check(
            (-180.0..=180.0).contains(&self.origin_lon_deg),
            "origin_lon_deg",
            self.origin_lon_deg,
            "[-180, 180]",
        )?;
        check(
            (0.05..=0.5).contains(&self.cell_m),
            "cell_m",
            self.cell_m,
            "[0.05, 0.5]",
        )?;
        check(
            (300.0..=1200.0).contains(&self.rpm),
            "rpm",
            self.rpm,
            "[300, 1200]",
        )?;
        check(
            (0.0..=0.05).contains(&self.range_noise_m),
            "range_noise_m",
            self.range_noise_m,
            "[0, 0.05]",
        )?;
        check(
            (10.0..=262.0).contains(&self.max_range_m),
            "max_range_m",
            self.max_range_m,
            "[10, 262] (u16 × 4 mm)",
        )?;
        check(
            (0.0..=10.0).contains(&self.min_range_m),
            "min_range_m",
            self.min_range_m,
            "[0, 10]",
        )?;
        check(
            (0.0..=45.0).contains(&self.grazing_min_deg),
            "grazing_min_deg",
            self.grazing_min_deg,
            "[0, 45]",
        )?;
        check(
            (0.0..=1.0).contains(&self.foliage_pass),
            "foliage_pass",
            self.foliage_pass,
            "[0, 1]",
        )?;
        check(
            (5.0..=70.0).contains(&self.speed_kmh),
            "speed_kmh",
            self.speed_kmh,
            "[5, 70]",
        )?;
        check(
            self.lateral_accel_mps2 > 0.1 && self.lateral_accel_mps2 <= 8.0,
            "lateral_accel_mps2",
            self.lateral_accel_mps2,
            "(0.1, 8]",
        )?;
        check(
            self.long_accel_mps2 > 0.1 && self.long_accel_mps2 <= 8.0,
            "long_accel_mps2",
            self.long_accel_mps2,
            "(0.1, 8]",
        )?;
        check(
            (1.0..=5.0).contains(&self.wheelbase_m),
            "wheelbase_m",
            self.wheelbase_m,
            "[1, 5]",
        )?;
        check(
            (0.5..=3.0).contains(&self.track_m),
            "track_m",
            self.track_m,
            "[0.5, 3]",
        )?;
        check(
            (1.0..=50.0).contains(&self.gnss_rate_hz),
            "gnss_rate_hz",
            self.gnss_rate_hz,
            "[1, 50]",
        )?;
        check(
            self.gnss_tau_s > 0.0 && self.gnss_tau_s <= 600.0,
            "gnss_tau_s",
            self.gnss_tau_s,
            "(0, 600]",
        )?;
        check(
            (1.0..=200.0).contains(&self.can_rate_hz),
            "can_rate_hz",
            self.can_rate_hz,
            "[1, 200]",
        )?;
        check(
            self.moving_vehicles <= 20,
            "moving_vehicles",
            self.moving_vehicles as f64,
            "[0, 20]",
        )?;
        check(
            self.lidar_xyz_m[2] > 0.3 && self.lidar_xyz_m[2] < 5.0,
            "lidar_xyz_m[2]",
            self.lidar_xyz_m[2],
            "(0.3, 5)",
        )?;
        Ok(())
    }

    pub fn lidar_params(&self) -> LidarParams {
        LidarParams {
            rpm: self.rpm,
            mode: self.return_mode,
            range_noise_m: self.range_noise_m,
            max_range_m: self.max_range_m,
            min_range_m: self.min_range_m,
            grazing_min_deg: self.grazing_min_deg,
            foliage_pass: self.foliage_pass,
        }
    }

    pub fn lidar_extrinsic(&self) -> Pose {
        let r = self.lidar_rpy_deg.map(f64::to_radians);
        Pose::from_rpy(r[0], r[1], r[2], self.lidar_xyz_m)
    }
}

/// A town ready to drive in: map, scene, route and traffic.
pub struct World {
    pub town: town::Town,
    pub scene: scene::Scene,
    pub traj: Trajectory,
    pub traffic: Traffic,
}

/// Build the named town and its scene for `seed`.
pub fn build_world(name: &str, seed: u64, cfg: &SimConfig) -> Result<World, SimError> {
    let town = town::build_town(name, seed)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5ce7e);
    let scene = scene::build_scene(&town, cfg.cell_m, cfg.pedestrians, &mut rng);
    let traj = Trajectory::new(
        &town.route,
        cfg.speed_kmh / 3.6,
        cfg.lateral_accel_mps2,
        cfg.long_accel_mps2,
    );
    let mut paths = Vec::new();
    for k in 0..cfg.moving_vehicles as usize {
        if let Some(p) = town.traffic.get(k % town.traffic.len().max(1)) {
            let tr = Trajectory::new(p, 8.0, cfg.lateral_accel_mps2, cfg.long_accel_mps2);
            let t0 = tr.lap_s * (k as f64 + 0.37) / cfg.moving_vehicles as f64;
            paths.push((tr, t0));
        }
    }
    Ok(World {
        town,
        scene,
        traj,
        traffic: Traffic { paths },
    })
}

/// Counts of what a drive produced.
#[derive(Debug, Clone, Default, Serialize)]
pub struct DriveSummary {
    pub scans: u64,
    pub packets: u64,
    pub points: u64,
    pub gnss_messages: u64,
    pub can_frames: u64,
    pub duration_s: f64,
    pub lap_s: f64,
    pub start_ns: i64,
}

/// Drive `duration_s` through `world`: bag to `bag`, per-point truth to `points`, per-scan
/// truth to `scans`. `progress(scans_done)` after every rotation.
#[allow(clippy::too_many_arguments)]
pub fn run_drive<WB: Write + Seek, WP: Write + Send, WS: Write + Send>(
    world: &World,
    cfg: &SimConfig,
    seed: u64,
    duration_s: f64,
    bag: WB,
    points: WP,
    scans: WS,
    progress: &mut dyn FnMut(u64),
) -> Result<DriveSummary, SimError> {
    let proj = LocalProjection::new(cfg.origin_lat_deg, cfg.origin_lon_deg)?;
    let start_ns = cfg.start_unix_s * 1_000_000_000;
    let motion = RouteMotion {
        traj: &world.traj,
        scene: &world.scene,
        wheelbase_m: cfg.wheelbase_m,
    };
    let extrinsic = cfg.lidar_extrinsic();
    let mut sweep = Sweep::new(
        cfg.lidar_params(),
        extrinsic,
        start_ns,
        0.05,
        ChaCha8Rng::seed_from_u64(seed ^ 0x1da7),
    );
    let mut gnss = gnss::GnssModel::new(ChaCha8Rng::seed_from_u64(seed ^ 0x9e55), cfg.gnss_tau_s);
    let mut bag = Bag::new(bag)?;
    let mut pw = PointsWriter::new(points)?;
    let mut rows = Vec::new();
    let mut sum = DriveSummary {
        lap_s: world.traj.lap_s,
        start_ns,
        ..Default::default()
    };
    let q_ext = extrinsic.quaternion();
    let tf = msgs::tf_message(
        start_ns,
        &[
            msgs::Tf {
                parent: "base_link",
                child: "velodyne",
                t: cfg.lidar_xyz_m,
                q: q_ext,
            },
            msgs::Tf {
                parent: "base_link",
                child: "gnss",
                t: cfg.gnss_xyz_m,
                q: [0.0, 0.0, 0.0, 1.0],
            },
        ],
    );
    bag.write(5, start_ns, &tf)?;
    let (mut k_gnss, mut k_can) = (0u64, 0u64);
    let end_ns = start_ns + (duration_s * 1e9) as i64;
    loop {
        let scan = sweep.next_scan(&world.scene, &motion, &world.traffic);
        if scan.end_ns > end_ns && sum.scans > 0 {
            break;
        }
        // Aux messages stamped before this scan's end, in time order with the scan message.
        let mut aux: Vec<(i64, usize, Vec<u8>)> = Vec::new();
        loop {
            let t = start_ns + (k_gnss as f64 * 1e9 / cfg.gnss_rate_hz) as i64;
            if t >= scan.end_ns {
                break;
            }
            let ts = (t - start_ns) as f64 * 1e-9;
            let base = motion.base_pose(ts);
            let ant = base.apply(cfg.gnss_xyz_m);
            let s = gnss.sample(ts);
            let e = s.error_enu_m;
            let (lat, lon) = proj.to_lat_lon(ant[0] + e[0], ant[1] + e[1])?;
            let var = s.sigma_enu_m.map(|v| v * v);
            aux.push((
                t,
                1,
                msgs::nav_sat_fix(
                    t,
                    "gnss",
                    s.quality.status(),
                    [lat, lon, cfg.origin_alt_m + ant[2] + e[2]],
                    var,
                ),
            ));
            let yaw = base.yaw() + s.error_heading_rad;
            let q = Pose::from_rpy(0.0, base.pitch(), yaw, [0.0; 3]).quaternion();
            let st = world.traj.state(ts);
            let sh2 = s.sigma_heading_rad.powi(2);
            aux.push((
                t,
                2,
                msgs::imu(t, "gnss", q, [sh2, sh2, sh2], st.yaw_rate_rps, 1e-6),
            ));
            sum.gnss_messages += 1;
            k_gnss += 1;
        }
        loop {
            let t = start_ns + (k_can as f64 * 1e9 / cfg.can_rate_hz) as i64;
            if t >= scan.end_ns {
                break;
            }
            let st = world.traj.state((t - start_ns) as f64 * 1e-9);
            let dv = st.yaw_rate_rps * cfg.track_m / 2.0;
            let v = st.speed_mps;
            let ws = output::wheel_speeds_frame([v - dv, v + dv, v - dv, v + dv]);
            aux.push((
                t,
                3,
                msgs::can_frame(t, "can", output::CAN_ID_WHEEL_SPEEDS, ws, 8),
            ));
            let yr = output::yaw_rate_frame(st.yaw_rate_rps, v);
            aux.push((
                t,
                3,
                msgs::can_frame(t, "can", output::CAN_ID_YAW_RATE, yr, 4),
            ));
            aux.push((
                t,
                4,
                msgs::twist_stamped(t, "base_link", [v, 0.0, 0.0], [0.0, 0.0, st.yaw_rate_rps]),
            ));
            sum.can_frames += 2;
            k_can += 1;
        }
        // Scan stamp = its last packet's stamp, as velodyne_driver publishes it.
        let scan_stamp = scan.packets.last().map_or(scan.start_ns, |p| p.1);
        aux.push((
            scan_stamp,
            0,
            msgs::velodyne_scan(scan_stamp, "velodyne", &scan.packets),
        ));
        aux.sort_by_key(|m| (m.0, m.1));
        for (t, topic, data) in &aux {
            bag.write(*topic, *t, data)?;
        }
        let idx = sum.scans as u32;
        pw.write_scan(idx, &scan)?;
        let ts = (scan.start_ns - start_ns) as f64 * 1e-9;
        let base = motion.base_pose(ts);
        let lidar = base.compose(&extrinsic);
        rows.push(ScanTruth {
            scan: idx,
            start_ns: scan.start_ns,
            end_ns: scan.end_ns,
            packets: scan.packets.len() as u32,
            points: scan.points.len() as u32,
            base_xyz_m: base.p,
            base_yaw_rad: base.yaw(),
            base_pitch_rad: base.pitch(),
            speed_mps: world.traj.state(ts).speed_mps,
            lidar_xyz_m: lidar.p,
            lidar_quat_xyzw: lidar.quaternion(),
        });
        sum.scans += 1;
        sum.packets += scan.packets.len() as u64;
        sum.points += scan.points.len() as u64;
        progress(sum.scans);
    }
    sum.duration_s = (rows.last().map_or(start_ns, |r| r.end_ns) - start_ns) as f64 * 1e-9;
    bag.finish()?;
    pw.finish()?;
    output::write_scans(scans, &rows)?;
    Ok(sum)
}

/// Write the town's Lanelet2 map.
pub fn write_map<W: Write>(world: &World, cfg: &SimConfig, w: &mut W) -> Result<(), SimError> {
    let proj = LocalProjection::new(cfg.origin_lat_deg, cfg.origin_lon_deg)?;
    output::write_lanelet2(&world.town, &proj, w)
}
