//! `[motion]` and `[vehicles.NAME]` sections.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// Motion compensation of a scan's points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Compensation {
    /// Capellier et al.: Δt_i = S·θ_i/360, x += Δt_i·v_s (sensor x forward, no rotation).
    Paper,
    /// Constant turn rate and velocity of base_link over each point's own time.
    Ctrv,
    /// Points left as measured.
    None,
}

impl Compensation {
    pub fn as_str(self) -> &'static str {
        match self {
            Compensation::Paper => "paper",
            Compensation::Ctrv => "ctrv",
            Compensation::None => "none",
        }
    }
}

/// Where the vehicle heading comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HeadingSource {
    /// `sensor_msgs/msg/Imu` when the recording has it, else `nav_msgs/msg/Odometry`.
    Auto,
    /// `sensor_msgs/msg/Imu` orientation only.
    Imu,
    /// `nav_msgs/msg/Odometry` pose orientation only.
    Odometry,
}

/// `[motion]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MotionConfig {
    /// Motion compensation: "paper", "ctrv" or "none". Default "ctrv".
    pub compensation: Compensation,
    /// No pose when the GNSS (or heading) samples around a time are further apart than this,
    /// s. Default 0.5.
    pub max_pose_gap_s: f64,
    /// Heading source: "auto" (Imu, else Odometry), "imu" or "odometry". Default "auto".
    pub heading_source: HeadingSource,
    /// NavSatFix topic. Default: none (the only `sensor_msgs/msg/NavSatFix` topic).
    pub fix_topic: Option<String>,
    /// Heading topic (Imu or Odometry). Default: none (the only topic of the chosen type).
    pub heading_topic: Option<String>,
    /// DBC file decoding the CAN frames. Default: none (`<recording stem>.dbc` beside the
    /// recording).
    pub dbc: Option<String>,
    /// DBC message holding the vehicle speed. Default "YAW_RATE".
    pub can_speed_message: String,
    /// DBC signal of the vehicle speed (unit from the DBC: km/h, m/s or mph). Default
    /// "VEHICLE_SPEED".
    pub can_speed_signal: String,
    /// DBC message holding the yaw rate. Default "YAW_RATE".
    pub can_yaw_rate_message: String,
    /// DBC signal of the yaw rate, counter-clockwise positive (unit from the DBC: deg/s or
    /// rad/s). Default "YAW_RATE".
    pub can_yaw_rate_signal: String,
    /// Unit of the speed signal when the DBC gives none or a wrong one ("km/h", "m/s",
    /// "mph"). Default: none (the DBC's).
    pub can_speed_unit: Option<String>,
    /// Unit of the yaw-rate signal when the DBC gives none or a wrong one ("deg/s",
    /// "rad/s"). Default: none (the DBC's).
    pub can_yaw_rate_unit: Option<String>,
    /// Use `geometry_msgs/msg/TwistStamped` speed and yaw rate when there is no CAN topic or no
    /// DBC file. Default true.
    pub twist_fallback: bool,
    /// Vehicle profile (a `[vehicles.NAME]` table) giving the extrinsics when the recording
    /// has no `/tf_static`. Default "sim".
    pub vehicle: String,
    /// `/tf_static` frame of the vehicle. Default "base_link".
    pub base_frame: String,
    /// `/tf_static` frame of the LiDAR. Default "velodyne".
    pub lidar_frame: String,
    /// `/tf_static` frame of the GNSS antenna. Default: none (the NavSatFix header frame_id).
    pub gnss_frame: Option<String>,
}

impl Default for MotionConfig {
    fn default() -> Self {
        MotionConfig {
            compensation: Compensation::Ctrv,
            max_pose_gap_s: 0.5,
            heading_source: HeadingSource::Auto,
            fix_topic: None,
            heading_topic: None,
            dbc: None,
            can_speed_message: "YAW_RATE".into(),
            can_speed_signal: "VEHICLE_SPEED".into(),
            can_yaw_rate_message: "YAW_RATE".into(),
            can_yaw_rate_signal: "YAW_RATE".into(),
            can_speed_unit: None,
            can_yaw_rate_unit: None,
            twist_fallback: true,
            vehicle: "sim".into(),
            base_frame: "base_link".into(),
            lidar_frame: "velodyne".into(),
            gnss_frame: None,
        }
    }
}

impl MotionConfig {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.max_pose_gap_s.is_finite() && self.max_pose_gap_s > 0.0) {
            return Err(format!(
                "max_pose_gap_s = {} must be a positive number of seconds",
                self.max_pose_gap_s
            ));
        }
        for (key, v) in [
            ("can_speed_message", &self.can_speed_message),
            ("can_speed_signal", &self.can_speed_signal),
            ("can_yaw_rate_message", &self.can_yaw_rate_message),
            ("can_yaw_rate_signal", &self.can_yaw_rate_signal),
            ("vehicle", &self.vehicle),
            ("base_frame", &self.base_frame),
            ("lidar_frame", &self.lidar_frame),
        ] {
            if v.trim().is_empty() {
                return Err(format!("{key} must not be empty"));
            }
        }
        Ok(())
    }
}

/// One vehicle's sensor mounting (`[vehicles.NAME]`), used when a recording has no
/// `/tf_static`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleProfile {
    /// LiDAR origin in base_link (x forward, y left, z up), m.
    pub lidar_xyz_m: [f64; 3],
    /// LiDAR roll, pitch, yaw in base_link (fixed axes x, y, z), degrees.
    pub lidar_rpy_deg: [f64; 3],
    /// GNSS antenna phase centre in base_link, m.
    pub gnss_xyz_m: [f64; 3],
}

impl VehicleProfile {
    pub fn validate(&self) -> Result<(), String> {
        let all = self
            .lidar_xyz_m
            .iter()
            .chain(&self.lidar_rpy_deg)
            .chain(&self.gnss_xyz_m);
        if all.clone().any(|v| !v.is_finite()) {
            return Err("lidar_xyz_m, lidar_rpy_deg and gnss_xyz_m must be finite".into());
        }
        if self
            .lidar_xyz_m
            .iter()
            .chain(&self.gnss_xyz_m)
            .any(|v| v.abs() > 50.0)
        {
            return Err("a sensor more than 50 m from base_link is not a vehicle mounting".into());
        }
        Ok(())
    }
}

/// `[vehicles.NAME]` tables. A config file that lists any `[vehicles.*]` table replaces the
/// built-in list (`sim`, `zoecab`) as a whole.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Vehicles(pub BTreeMap<String, VehicleProfile>);

impl Default for Vehicles {
    fn default() -> Self {
        Vehicles(default_vehicles())
    }
}

impl std::ops::Deref for Vehicles {
    type Target = BTreeMap<String, VehicleProfile>;
    fn deref(&self) -> &Self::Target {
        &self.0
    }
}

impl Vehicles {
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in &self.0 {
            v.validate().map_err(|e| format!("{name}: {e}"))?;
        }
        Ok(())
    }
}

/// Built-in profiles: `sim` (the simulator's default `[sim]` mounting) and `zoecab`, an example
/// roof mounting in the manner of the paper's ZoeCab platforms (VLP-32C and GNSS antenna on the
/// roof; the figures are illustrative, not measured).
pub fn default_vehicles() -> BTreeMap<String, VehicleProfile> {
    let mut m = BTreeMap::new();
    m.insert(
        "sim".to_string(),
        VehicleProfile {
            lidar_xyz_m: [1.0, 0.0, 1.9],
            lidar_rpy_deg: [0.0, 0.0, 0.0],
            gnss_xyz_m: [0.0, 0.0, 1.8],
        },
    );
    m.insert(
        "zoecab".to_string(),
        VehicleProfile {
            lidar_xyz_m: [1.2, 0.0, 1.75],
            lidar_rpy_deg: [0.0, 0.0, 0.0],
            gnss_xyz_m: [0.4, 0.0, 1.6],
        },
    );
    m
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sim_profile_equals_simulator_default_mounting() {
        let s = crate::sim::SimConfig::default();
        let v = &default_vehicles()["sim"];
        assert_eq!(v.lidar_xyz_m, s.lidar_xyz_m);
        assert_eq!(v.lidar_rpy_deg, s.lidar_rpy_deg);
        assert_eq!(v.gnss_xyz_m, s.gnss_xyz_m);
    }

    #[test]
    fn validate_rejects_bad_values() {
        let c = MotionConfig {
            max_pose_gap_s: 0.0,
            ..MotionConfig::default()
        };
        assert!(c.validate().unwrap_err().contains("max_pose_gap_s"));
        let mut v = default_vehicles()["sim"].clone();
        v.gnss_xyz_m[0] = f64::NAN;
        assert!(v.validate().is_err());
        assert!(MotionConfig::default().validate().is_ok());
    }
}
