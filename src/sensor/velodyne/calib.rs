//! Per-laser geometry: built-in tables from the manuals, or ROS `velodyne_pointcloud` YAML.

use serde::Deserialize;

use super::{Model, VelodyneError};

/// Geometry of one laser, in the ROS `velodyne_pointcloud` conventions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaserCalibration {
    /// Elevation, radians (ROS `vert_correction`).
    pub vert_correction_rad: f64,
    /// Azimuth correction, radians, subtracted from the firing azimuth (ROS `rot_correction`).
    pub rot_correction_rad: f64,
    /// Added to every non-zero distance, metres (ROS `dist_correction`).
    pub dist_correction_m: f64,
    /// Vertical offset of the laser origin, metres (ROS `vert_offset_correction`).
    pub vert_offset_m: f64,
    /// Horizontal offset of the laser origin, metres (ROS `horiz_offset_correction`).
    pub horiz_offset_m: f64,
    /// Two-point distance correction (ROS `dist_correction_x`, `dist_correction_y`, metres),
    /// applied when the file sets `two_pt_correction_available: true`, as the ROS driver does.
    pub two_point_m: Option<(f64, f64)>,
}

/// Calibration of one sensor, indexed by laser id.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    pub lasers: Vec<LaserCalibration>,
    /// Metres per raw distance unit.
    pub distance_resolution_m: f64,
}

/// VLP-32C in firing order, user manual table 9-2: (elevation °, azimuth offset as ROS
/// `rot_correction` °). Also the simulator's sensor model.
pub const VLP32C_LASERS_DEG: [(f64, f64); 32] = [
    (-25.0, -1.4),
    (-1.0, 4.2),
    (-1.667, -1.4),
    (-15.639, 1.4),
    (-11.31, -1.4),
    (0.0, 1.4),
    (-0.667, -4.2),
    (-8.843, 1.4),
    (-7.254, -1.4),
    (0.333, 4.2),
    (-0.333, -1.4),
    (-6.148, 1.4),
    (-5.333, -4.2),
    (1.333, 1.4),
    (0.667, -4.2),
    (-4.0, 1.4),
    (-4.667, -1.4),
    (1.667, 4.2),
    (1.0, -1.4),
    (-3.667, 4.2),
    (-3.333, -4.2),
    (3.333, 1.4),
    (2.333, -1.4),
    (-2.667, 1.4),
    (-3.0, -1.4),
    (7.0, 1.4),
    (4.667, -1.4),
    (-2.333, 4.2),
    (-2.0, -4.2),
    (15.0, 1.4),
    (10.333, -1.4),
    (-1.333, 1.4),
];

// VLP-16: -15° .. 15° in 2° steps, interleaved (laser 0 = -15°, 1 = +1°, ...).
const VLP16_ELEVATION_DEG: [f64; 16] = [
    -15.0, 1.0, -13.0, 3.0, -11.0, 5.0, -9.0, 7.0, -7.0, 9.0, -5.0, 11.0, -3.0, 13.0, -1.0, 15.0,
];

// HDL-32E: -30.67° .. 10.67° in 1.33° steps, interleaved.
const HDL32E_ELEVATION_DEG: [f64; 32] = [
    -30.67, -9.33, -29.33, -8.00, -28.00, -6.67, -26.67, -5.33, -25.33, -4.00, -24.00, -2.67,
    -22.67, -1.33, -21.33, 0.00, -20.00, 1.33, -18.67, 2.67, -17.33, 4.00, -16.00, 5.33, -14.67,
    6.67, -13.33, 8.00, -12.00, 9.33, -10.67, 10.67,
];

fn laser(elevation_deg: f64, rot_deg: f64) -> LaserCalibration {
    LaserCalibration {
        vert_correction_rad: elevation_deg.to_radians(),
        rot_correction_rad: rot_deg.to_radians(),
        dist_correction_m: 0.0,
        vert_offset_m: 0.0,
        horiz_offset_m: 0.0,
        two_point_m: None,
    }
}

#[derive(Deserialize)]
struct RosFile {
    lasers: Vec<RosLaser>,
    num_lasers: Option<usize>,
    distance_resolution: Option<f64>,
}

#[derive(Deserialize)]
struct RosLaser {
    laser_id: usize,
    #[serde(default)]
    rot_correction: f64,
    vert_correction: f64,
    #[serde(default)]
    dist_correction: f64,
    #[serde(default)]
    dist_correction_x: f64,
    #[serde(default)]
    dist_correction_y: f64,
    #[serde(default)]
    vert_offset_correction: f64,
    #[serde(default)]
    horiz_offset_correction: f64,
    #[serde(default)]
    two_pt_correction_available: bool,
}

impl Calibration {
    /// The model's nominal table (no per-unit offsets).
    pub fn builtin(model: Model) -> Calibration {
        let (lasers, res): (Vec<_>, f64) = match model {
            Model::Vlp32c => (
                VLP32C_LASERS_DEG
                    .iter()
                    .map(|&(e, r)| laser(e, r))
                    .collect(),
                0.004,
            ),
            Model::Vlp16 => (
                VLP16_ELEVATION_DEG.iter().map(|&e| laser(e, 0.0)).collect(),
                0.002,
            ),
            Model::Hdl32e => (
                HDL32E_ELEVATION_DEG
                    .iter()
                    .map(|&e| laser(e, 0.0))
                    .collect(),
                0.002,
            ),
        };
        Calibration {
            lasers,
            distance_resolution_m: res,
        }
    }

    /// Parse a ROS `velodyne_pointcloud` calibration file (angles in radians, lengths in
    /// metres). `distance_resolution` defaults to 0.002 m as in the ROS driver. The two-point
    /// distance correction (`dist_correction_x/y`) is applied to the lasers that set
    /// `two_pt_correction_available: true`, as in the ROS driver. A laser whose x/y corrections
    /// differ from `dist_correction` without that flag is rejected: the ROS driver would drop
    /// them silently, and which was meant cannot be told. `focal_*` (intensity) is ignored.
    pub fn from_ros_yaml(text: &str) -> Result<Calibration, VelodyneError> {
        let file: RosFile = serde_saphyr::from_str(text)
            .map_err(|e| VelodyneError::CalibrationYaml(e.to_string()))?;
        let n = file.lasers.len();
        if let Some(declared) = file.num_lasers {
            if declared != n {
                return Err(VelodyneError::Calibration(format!(
                    "num_lasers is {declared} but {n} lasers are listed"
                )));
            }
        }
        let res = file.distance_resolution.unwrap_or(0.002);
        if !(res.is_finite() && res > 0.0 && res < 1.0) {
            return Err(VelodyneError::Calibration(format!(
                "distance_resolution = {res}, expected a value in (0, 1) m"
            )));
        }
        let mut slots: Vec<Option<LaserCalibration>> = vec![None; n];
        for (i, l) in file.lasers.iter().enumerate() {
            let values = [
                l.rot_correction,
                l.vert_correction,
                l.dist_correction,
                l.dist_correction_x,
                l.dist_correction_y,
                l.vert_offset_correction,
                l.horiz_offset_correction,
            ];
            if values.iter().any(|v| !v.is_finite()) {
                return Err(VelodyneError::Calibration(format!(
                    "laser entry {i} (laser_id {}): non-finite value",
                    l.laser_id
                )));
            }
            if l.vert_correction.abs() > std::f64::consts::FRAC_PI_2
                || l.rot_correction.abs() > std::f64::consts::PI
            {
                return Err(VelodyneError::Calibration(format!(
                    "laser_id {}: vert_correction {} / rot_correction {} rad, expected |v| <= pi/2, |r| <= pi (radians, not degrees)",
                    l.laser_id, l.vert_correction, l.rot_correction
                )));
            }
            let differs = (l.dist_correction_x != 0.0 && l.dist_correction_x != l.dist_correction)
                || (l.dist_correction_y != 0.0 && l.dist_correction_y != l.dist_correction);
            if differs && !l.two_pt_correction_available {
                return Err(VelodyneError::Calibration(format!(
                    "laser_id {}: dist_correction_x {} / dist_correction_y {} differ from dist_correction {} but two_pt_correction_available is not true; set it to apply the two-point correction (as the ROS driver requires), or remove the x/y values",
                    l.laser_id, l.dist_correction_x, l.dist_correction_y, l.dist_correction
                )));
            }
            let slot = slots.get_mut(l.laser_id).ok_or_else(|| {
                VelodyneError::Calibration(format!(
                    "laser entry {i}: laser_id {} out of range 0..{n}",
                    l.laser_id
                ))
            })?;
            if slot.is_some() {
                return Err(VelodyneError::Calibration(format!(
                    "laser_id {} listed twice",
                    l.laser_id
                )));
            }
            *slot = Some(LaserCalibration {
                vert_correction_rad: l.vert_correction,
                rot_correction_rad: l.rot_correction,
                dist_correction_m: l.dist_correction,
                vert_offset_m: l.vert_offset_correction,
                horiz_offset_m: l.horiz_offset_correction,
                two_point_m: l
                    .two_pt_correction_available
                    .then_some((l.dist_correction_x, l.dist_correction_y)),
            });
        }
        // Ids are unique and in 0..n, so every slot is filled.
        let lasers = slots.into_iter().flatten().collect();
        Ok(Calibration {
            lasers,
            distance_resolution_m: res,
        })
    }

    /// Check that this calibration fits `model`.
    pub fn check_model(&self, model: Model) -> Result<(), VelodyneError> {
        if self.lasers.len() != model.lasers() {
            return Err(VelodyneError::LaserCount {
                model,
                expected: model.lasers(),
                found: self.lasers.len(),
            });
        }
        Ok(())
    }

    /// Laser ids sorted by elevation, highest first: `rows()[r]` is the laser of range-image row r.
    pub fn rows(&self) -> Vec<usize> {
        let mut ids: Vec<usize> = (0..self.lasers.len()).collect();
        // Stable sort: equal elevations keep laser-id order.
        ids.sort_by(|&a, &b| {
            self.lasers[b]
                .vert_correction_rad
                .total_cmp(&self.lasers[a].vert_correction_rad)
        });
        ids
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn builtin_tables_have_model_laser_counts() {
        for m in [Model::Vlp32c, Model::Vlp16, Model::Hdl32e] {
            Calibration::builtin(m).check_model(m).unwrap();
        }
    }

    #[test]
    fn rows_sorted_highest_first() {
        let c = Calibration::builtin(Model::Vlp16);
        let rows = c.rows();
        assert_eq!(rows[0], 15); // +15°
        assert_eq!(rows[15], 0); // -15°
        let c = Calibration::builtin(Model::Vlp32c);
        assert_eq!(c.rows()[0], 29); // +15°
        assert_eq!(c.rows()[31], 0); // -25°
    }

    #[test]
    fn rejects_duplicate_and_out_of_range_ids() {
        let dup = "lasers:\n- {laser_id: 0, vert_correction: 0.1}\n- {laser_id: 0, vert_correction: 0.2}\n";
        let e = Calibration::from_ros_yaml(dup).unwrap_err().to_string();
        assert!(e.contains("laser_id 0 listed twice"), "{e}");
        let oor = "lasers:\n- {laser_id: 5, vert_correction: 0.1}\n";
        let e = Calibration::from_ros_yaml(oor).unwrap_err().to_string();
        assert!(e.contains("laser_id 5 out of range"), "{e}");
        let deg = "lasers:\n- {laser_id: 0, vert_correction: 15.0}\n";
        let e = Calibration::from_ros_yaml(deg).unwrap_err().to_string();
        assert!(e.contains("radians"), "{e}");
        let e = Calibration::from_ros_yaml("lasers: [")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("calibration YAML"), "{e}");
    }
}
