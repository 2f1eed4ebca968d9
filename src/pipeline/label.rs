//! Labelling one rotation (used by `run` and `eval`):
//! 1. range image of the uncompensated rotation (the dataset's input, as in the paper);
//! 2. ground / non-ground per point (Chu et al. 2017 over the image's columns);
//! 3. motion compensation to the scan-start lidar frame (paper / ctrv / none);
//! 4. rigid projection into the map CRS with the lidar pose at the scan start;
//! 5. P(road) = Φ(d/σ_b) for ground points, 0 otherwise; do-not-care areas ignored;
//! 6. the labels go back onto the uncompensated points and image cells.

use crate::sensor::velodyne::{self, Scan};

/// Fixed inputs of [`label_scan`] for one recording.
pub struct LabelSetup<'a> {
    pub ground: &'a crate::ground::GroundConfig,
    pub label: &'a crate::label::LabelConfig,
    pub compensation: crate::motion::Compensation,
    pub road: &'a crate::map::RoadMap,
    pub extrinsics: &'a crate::motion::Extrinsics,
    pub columns: usize,
    pub sensor_height_m: f32,
}

/// The vehicle's state for one rotation.
#[derive(Debug, Clone, Copy)]
pub struct ScanMotion {
    /// base_link pose at the scan start.
    pub base: crate::motion::VehiclePose,
    /// Speed for the compensation (the paper: the CAN measure closest to the end of the scan).
    pub speed_mps: f64,
    pub yaw_rate_rps: f64,
    pub sigma: crate::label::PoseSigma,
}

impl ScanMotion {
    /// The state `method` uses for the rotation [`start_ns`, `end_ns`] with base pose `base`
    /// at its start; σ and the E–N covariance from the pose.
    pub fn at_scan(
        trajectory: &crate::motion::Trajectory,
        method: crate::motion::Compensation,
        base: crate::motion::VehiclePose,
        start_ns: i64,
        end_ns: i64,
    ) -> ScanMotion {
        let (speed_mps, yaw_rate_rps) = scan_speed(trajectory, method, start_ns, end_ns);
        ScanMotion {
            base,
            speed_mps,
            yaw_rate_rps,
            sigma: crate::label::PoseSigma {
                var_east_m2: base.sigma_e_m.powi(2),
                var_north_m2: base.sigma_n_m.powi(2),
                cov_en_m2: base.cov_en_m2,
            },
        }
    }
}

/// Channels of a labelled range image: the decoder's, then these.
pub const LABEL_CHANNELS: [&str; 3] = ["p_road", "ground", "ignore"];

/// All channel names of a labelled image.
pub fn labelled_channels() -> Vec<String> {
    velodyne::CHANNELS
        .iter()
        .chain(LABEL_CHANNELS.iter())
        .map(|s| s.to_string())
        .collect()
}

/// A rotation labelled: image, points and the numbers the dataset indexes.
pub struct LabelledRotation {
    pub image: Vec<f32>,
    pub rows: usize,
    pub cols: usize,
    pub points: Vec<crate::dataset::labelled::LabelledPoint>,
    /// Lidar pose in the map at the scan start.
    pub lidar_in_map: crate::motion::Iso3,
    pub ground_points: u64,
    pub road_points: u64,
    pub ignored_points: u64,
    pub sigma_b_m: f64,
}

/// Label one rotation (steps above). Pure: no I/O.
pub fn label_scan(setup: &LabelSetup<'_>, scan: &Scan, motion: &ScanMotion) -> LabelledRotation {
    use crate::dataset::labelled::LabelledPoint;
    use velodyne::RangeImage;

    let img = RangeImage::from_scan(scan, setup.columns);
    let flags = crate::ground::segment_scan(setup.ground, scan, &img, setup.sensor_height_m);

    let sweep_period_s = scan
        .rpm
        .filter(|r| *r > 0.0)
        .map_or(0.1, |r| 60.0 / r as f64);
    let mut p_start = Vec::with_capacity(scan.points.len());
    crate::motion::compensate_scan(
        setup.compensation,
        scan,
        sweep_period_s,
        motion.speed_mps,
        motion.yaw_rate_rps,
        &setup.extrinsics.lidar_in_base,
        &mut p_start,
    );
    let lidar_in_map = crate::motion::lidar_pose_in_map(&motion.base, setup.extrinsics);
    let p_map: Vec<[f64; 3]> = p_start.iter().map(|p| lidar_in_map.apply(*p)).collect();

    let mut labels = crate::label::Labels::default();
    crate::label::label_points(
        setup.label,
        setup.road,
        &motion.sigma,
        &flags.points,
        &p_map,
        &mut labels,
    );

    let nc0 = velodyne::CHANNELS.len();
    let nc = nc0 + LABEL_CHANNELS.len();
    let cells = img.rows * img.cols;
    let mut image = vec![0f32; cells * nc];
    for c in 0..cells {
        let src = &img.data[c * nc0..(c + 1) * nc0];
        let dst = &mut image[c * nc..(c + 1) * nc];
        dst[..nc0].copy_from_slice(src);
        match img.cell_point.get(c).copied() {
            Some(k) if k != velodyne::NO_POINT => {
                let k = k as usize;
                dst[nc0] = labels.p_road[k];
                dst[nc0 + 1] = flags.points[k] as f32;
                dst[nc0 + 2] = labels.ignore[k] as f32;
            }
            // Empty pixels carry the ignore flag: no label is known there.
            _ => dst[nc0 + 2] = 1.0,
        }
    }
    let points: Vec<LabelledPoint> = scan
        .points
        .iter()
        .enumerate()
        .map(|(k, p)| LabelledPoint {
            x_m: p.x_m,
            y_m: p.y_m,
            z_m: p.z_m,
            intensity: p.intensity,
            ring: p.ring,
            time_offset_s: ((p.stamp_ns - scan.start_ns) as f64 * 1e-9) as f32,
            p_road: labels.p_road[k],
            ground: flags.points[k] != 0,
            ignore: labels.ignore[k] != 0,
            p_map: p_map[k],
        })
        .collect();
    let ground_points = flags.points.iter().filter(|&&g| g != 0).count() as u64;
    let road_points = labels.p_road.iter().filter(|&&p| p > 0.5).count() as u64;
    let ignored_points = labels.ignore.iter().filter(|&&i| i != 0).count() as u64;
    LabelledRotation {
        image,
        rows: img.rows,
        cols: img.cols,
        points,
        lidar_in_map,
        ground_points,
        road_points,
        ignored_points,
        sigma_b_m: motion.sigma.sigma_b_m(setup.label.gamma_m),
    }
}

/// (east, north, up, yaw) of a pose in the map (yaw counter-clockwise from east).
pub fn pose_enu_yaw(iso: &crate::motion::Iso3) -> [f64; 4] {
    [iso.t[0], iso.t[1], iso.t[2], iso.rpy()[2]]
}

/// Speed and yaw rate that `method` uses for a rotation: the paper takes the CAN speed
/// closest to the end of the scan (and no turn); ctrv the speed and yaw rate at mid-scan.
/// Whether the speed `method` compensates the rotation with ([`scan_speed`]) was measured
/// (CAN or twist not silent around it); always for `none`.
pub fn speed_measured(
    trajectory: &crate::motion::Trajectory,
    method: crate::motion::Compensation,
    start_ns: i64,
    end_ns: i64,
) -> bool {
    use crate::motion::Compensation;
    match method {
        Compensation::Paper => {
            trajectory.nearest_speed_before(end_ns).is_some()
                || trajectory.speed_at(end_ns).is_some()
        }
        Compensation::Ctrv => trajectory
            .speed_at(start_ns + (end_ns - start_ns) / 2)
            .is_some(),
        Compensation::None => true,
    }
}

pub fn scan_speed(
    trajectory: &crate::motion::Trajectory,
    method: crate::motion::Compensation,
    start_ns: i64,
    end_ns: i64,
) -> (f64, f64) {
    use crate::motion::Compensation;
    let mid = start_ns + (end_ns - start_ns) / 2;
    match method {
        Compensation::Paper => (
            trajectory
                .nearest_speed_before(end_ns)
                .map(|s| s.speed_mps)
                .or_else(|| trajectory.speed_at(end_ns))
                .unwrap_or(0.0),
            0.0,
        ),
        Compensation::Ctrv => (
            trajectory.speed_at(mid).unwrap_or(0.0),
            trajectory.yaw_rate_at(mid).unwrap_or(0.0),
        ),
        Compensation::None => (0.0, 0.0),
    }
}
