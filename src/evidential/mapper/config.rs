//! `[mapper]` configuration.

use crate::grid::GridSpec;

use serde::{Deserialize, Serialize};

use crate::evidential::odometry::OdometryConfig;

/// `[mapper]` section: the road grid and its conflict analysis, defaults from the paper.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MapperConfig {
    /// Grid extent along the sensor's x axis (forward), metres. Default 80.
    pub length_m: f64,
    /// Grid extent along the sensor's y axis (left), metres. Default 50.
    pub width_m: f64,
    /// Cell size, metres. Default 0.2.
    pub resolution_m: f64,
    /// Points below this sensor-frame z are not projected, metres. Default −2.5.
    pub z_min_m: f64,
    /// Points above this sensor-frame z are not projected, metres. Default 0.
    pub z_max_m: f64,
    /// ν: growth of the discount α(z) = min(exp(ν(z + ξ)), 1), 1/m. Default 4.
    pub nu: f64,
    /// ξ: depth below the sensor above which conflict is not discounted (α = 1), metres.
    /// Default 1.5.
    pub xi_m: f64,
    /// Side of the square maximum filter applied to the obstacle map, cells (odd). Default 5.
    pub max_filter_cells: usize,
    /// A cell is an obstacle when m_obs(O) exceeds this. Default 0.5.
    pub obstacle_threshold: f64,
    /// A RoadGrid cell is reset when m_displaced(D) exceeds this. Default 0.5.
    pub displaced_threshold: f64,
    /// Clusters with fewer cells (after the maximum filter) are dropped: not reported, not
    /// reset in the ScanGrid. Default 1 (keep all, as the paper).
    pub min_cluster_cells: usize,
    /// CAN odometry (CTRV EKF) noise.
    pub odometry: OdometryConfig,
}

impl Default for MapperConfig {
    fn default() -> Self {
        MapperConfig {
            length_m: 80.0,
            width_m: 50.0,
            resolution_m: 0.2,
            z_min_m: -2.5,
            z_max_m: 0.0,
            nu: 4.0,
            xi_m: 1.5,
            max_filter_cells: 5,
            obstacle_threshold: 0.5,
            displaced_threshold: 0.5,
            min_cluster_cells: 1,
            odometry: OdometryConfig::default(),
        }
    }
}

impl MapperConfig {
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("length_m", self.length_m),
            ("width_m", self.width_m),
            ("resolution_m", self.resolution_m),
            ("nu", self.nu),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} = {v}, expected a positive number"));
            }
        }
        if !(self.z_min_m.is_finite() && self.z_max_m.is_finite() && self.z_min_m < self.z_max_m) {
            return Err(format!(
                "z_min_m = {}, z_max_m = {}: expected finite metres with z_min_m < z_max_m",
                self.z_min_m, self.z_max_m
            ));
        }
        if !self.xi_m.is_finite() {
            return Err(format!("xi_m = {}, expected finite metres", self.xi_m));
        }
        if self.max_filter_cells.is_multiple_of(2) || self.max_filter_cells > 99 {
            return Err(format!(
                "max_filter_cells = {}, expected an odd number of cells, 1 to 99",
                self.max_filter_cells
            ));
        }
        for (name, v) in [
            ("obstacle_threshold", self.obstacle_threshold),
            ("displaced_threshold", self.displaced_threshold),
        ] {
            if !(0.0..1.0).contains(&v) {
                return Err(format!("{name} = {v}, expected a mass in [0, 1)"));
            }
        }
        if self.min_cluster_cells == 0 {
            return Err("min_cluster_cells = 0, expected at least 1".into());
        }
        let spec = self.spec();
        if spec.rows == 0 || spec.cols == 0 || spec.rows * spec.cols > 100_000_000 {
            return Err(format!(
                "{} × {} cells from {} m × {} m at {} m: expected 1 to 1e8 cells",
                spec.rows, spec.cols, self.length_m, self.width_m, self.resolution_m
            ));
        }
        self.odometry.validate()
    }

    /// Cell counts from the extents, rounded to whole cells (as `[grid]`).
    pub fn spec(&self) -> GridSpec {
        GridSpec {
            rows: (self.length_m / self.resolution_m).round() as usize,
            cols: (self.width_m / self.resolution_m).round() as usize,
            resolution_m: self.resolution_m,
        }
    }
}
