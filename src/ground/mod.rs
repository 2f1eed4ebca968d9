//! Ground / non-ground per point. Two methods: Chu et al. 2017, the paper's detector, a walk up
//! each vertical column of an organised cloud ([`chu`]); and Patchwork++ (Lee et al. 2022),
//! region-wise plane fitting on a concentric zone model ([`patchwork`]). Clouds without rings
//! are organised by [`organise`]; [`eval`] scores either method on SemanticKITTI frames.

pub mod chu;
pub mod eval;
pub mod organise;
pub mod patchwork;

pub use chu::segment;
pub use organise::{
    organise_cloud, rank_rings, ring_image, rings_from_order, rings_from_table, spherical_image,
    Organised, RowSource, SensorModel, SphericalParams,
};
pub use patchwork::{PatchworkConfig, PatchworkState};

use serde::{Deserialize, Serialize};

use crate::sensor::velodyne::{RangeImage, Scan, CHANNELS, NO_POINT};
use organise::cells_from_image;

/// `[ground]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GroundConfig {
    /// Method: "chu" (Chu et al. 2017, the paper's), "patchwork" (Patchwork++) or "auto":
    /// Patchwork++ for `labeler ground` and `ground-eval` on clouds, Chu for recordings and
    /// `labeler run`. Default "auto".
    pub method: GroundMethod,
    /// Gradient (slope angle) between consecutive points of a column above which the upper one
    /// is a threshold point, degrees (0–60). Default 10.
    pub max_slope_deg: f32,
    /// Consecutive missing returns before a point that make it a lost threshold point (it must
    /// then pass the start-ground test), count (≥ 1). Default 2.
    pub lost_points: u32,
    /// Horizontal distance jump between consecutive points of a column that makes the farther
    /// one suspect (it must then pass the start-ground test), metres (> 0). Default 5.
    pub distance_jump_m: f32,
    /// Start-ground test: largest height difference to the last ground point (or to the
    /// ground under the sensor when there is none yet), metres (> 0). Default 0.2.
    pub start_ground_height_m: f32,
    /// Start-ground test on slopes: extra allowed height per metre of horizontal distance from
    /// the last ground point, as a slope angle in degrees (0 = plain height test, the paper's;
    /// ≤ max_slope_deg). Default 0.
    pub start_ground_slope_deg: f32,
    /// Points that lost their range-image cell to another return take the winner's flag when
    /// their heights differ by at most this, metres (else 0). Default 0.2.
    pub same_surface_m: f32,
    /// Deviation from the paper: the start-ground test also accepts a point within
    /// `start_ground_height_m` of the ground under the sensor (z = −sensor height), not only
    /// of the last ground point, so that road seen beyond a raised verge or island is found
    /// again. Default true.
    pub sensor_ground_reference: bool,
    /// Deviation from the paper: when a threshold point stands on the same vertical face as
    /// the ground point just below it (horizontal distances within this, metres), that point
    /// is the face's foot and is not ground either. 0 disables. Default 0.15.
    pub face_foot_m: f32,
    /// Robustness on dense sensors: the gradient is taken from the latest ground point at
    /// least this much nearer (horizontally) than the point, not from the previous point,
    /// so that range noise over the few centimetres between neighbouring lasers of a dense
    /// sensor (HDL-64E, OS1-128) is not read as a slope; metres (0–2, 0 = the paper's
    /// point-to-point gradient). Sparse sensors are hardly affected: VLP-32C lasers are
    /// farther apart than this on the ground. Default 0.25.
    pub gradient_baseline_m: f32,
    /// Patchwork++ parameters.
    pub patchwork: PatchworkConfig,
}

/// `[ground] method`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum GroundMethod {
    #[default]
    Auto,
    Chu,
    Patchwork,
}

impl GroundMethod {
    /// The method to run where "auto" means `auto`.
    pub fn resolve(self, auto: Method) -> Method {
        match self {
            GroundMethod::Auto => auto,
            GroundMethod::Chu => Method::Chu,
            GroundMethod::Patchwork => Method::Patchwork,
        }
    }
}

/// A ground method to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    Chu,
    Patchwork,
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Method::Chu => "chu",
            Method::Patchwork => "patchwork",
        }
    }
}

impl Default for GroundConfig {
    fn default() -> Self {
        GroundConfig {
            method: GroundMethod::Auto,
            max_slope_deg: 10.0,
            lost_points: 2,
            distance_jump_m: 5.0,
            start_ground_height_m: 0.2,
            start_ground_slope_deg: 0.0,
            same_surface_m: 0.2,
            sensor_ground_reference: true,
            face_foot_m: 0.15,
            gradient_baseline_m: 0.25,
            patchwork: PatchworkConfig::default(),
        }
    }
}

impl GroundConfig {
    pub fn validate(&self) -> Result<(), String> {
        let finite = [
            self.max_slope_deg,
            self.distance_jump_m,
            self.start_ground_height_m,
            self.start_ground_slope_deg,
            self.same_surface_m,
            self.face_foot_m,
            self.gradient_baseline_m,
        ]
        .iter()
        .all(|v| v.is_finite());
        if !finite {
            return Err("every value must be finite".into());
        }
        if !(0.0..=60.0).contains(&self.max_slope_deg) {
            return Err(format!(
                "max_slope_deg must be in 0–60, found {}",
                self.max_slope_deg
            ));
        }
        if self.lost_points < 1 {
            return Err("lost_points must be at least 1, found 0".into());
        }
        if self.distance_jump_m <= 0.0 {
            return Err(format!(
                "distance_jump_m must be > 0, found {}",
                self.distance_jump_m
            ));
        }
        if self.start_ground_height_m <= 0.0 {
            return Err(format!(
                "start_ground_height_m must be > 0, found {}",
                self.start_ground_height_m
            ));
        }
        if !(0.0..=self.max_slope_deg).contains(&self.start_ground_slope_deg) {
            return Err(format!(
                "start_ground_slope_deg must be in 0–max_slope_deg ({}), found {}",
                self.max_slope_deg, self.start_ground_slope_deg
            ));
        }
        if !(0.0..=1.0).contains(&self.face_foot_m) {
            return Err(format!(
                "face_foot_m must be in 0–1, found {}",
                self.face_foot_m
            ));
        }
        if !(0.0..=2.0).contains(&self.gradient_baseline_m) {
            return Err(format!(
                "gradient_baseline_m must be in 0–2, found {}",
                self.gradient_baseline_m
            ));
        }
        if self.same_surface_m < 0.0 {
            return Err(format!(
                "same_surface_m must be ≥ 0, found {}",
                self.same_surface_m
            ));
        }
        self.patchwork.validate()
    }
}

/// Ground flags of one scan: per range-image cell (row-major) and per scan point.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GroundFlags {
    pub cells: Vec<u8>,
    pub points: Vec<u8>,
}

/// Per-point flags from per-cell flags. A point that won its cell takes the cell's flag; one
/// that lost it (the other return of a dual firing, or a second firing in one column) takes
/// the winner's flag when their heights differ by at most `same_surface_m`, else 0.
fn point_flags(
    cells: &[u8],
    cell_point: &[u32],
    point_cell: impl Iterator<Item = usize>,
    z_of: impl Fn(usize) -> f32,
    same_surface_m: f32,
    out: &mut Vec<u8>,
) {
    out.clear();
    for (i, cell) in point_cell.enumerate() {
        let winner = cell_point.get(cell).copied().unwrap_or(NO_POINT);
        let flag = cells.get(cell).copied().unwrap_or(0);
        let f = if winner == NO_POINT {
            0
        } else if winner as usize == i {
            flag
        } else if flag == 1 && (z_of(i) - z_of(winner as usize)).abs() <= same_surface_m {
            1
        } else {
            0
        };
        out.push(f);
    }
}

/// [`segment`] on a decoder [`RangeImage`] (channels x_m, y_m, z_m, valid) of `scan`, plus
/// per-point flags for every point of the scan (same order as `scan.points`; a point that lost
/// its cell takes the winner's flag when on the same surface, see `same_surface_m`).
///
/// The method is `[ground] method`, Chu's where that is "auto"; Patchwork++ runs on the
/// image's cells with a fresh state per scan, so that scans label alike in any order.
pub fn segment_scan(
    cfg: &GroundConfig,
    scan: &Scan,
    img: &RangeImage,
    sensor_height_m: f32,
) -> GroundFlags {
    let method = cfg.method.resolve(Method::Chu);
    let mut state = PatchworkState::new(&cfg.patchwork);
    segment_scan_with(cfg, method, scan, img, sensor_height_m, &mut state)
}

/// [`segment_scan`] by a given method, Patchwork++'s adaptive thresholds carried in `state`.
pub fn segment_scan_with(
    cfg: &GroundConfig,
    method: Method,
    scan: &Scan,
    img: &RangeImage,
    sensor_height_m: f32,
    state: &mut PatchworkState,
) -> GroundFlags {
    let (mut xyz, mut valid) = (Vec::new(), Vec::new());
    cells_from_image(img, &mut xyz, &mut valid);
    let mut flags = GroundFlags::default();
    match method {
        Method::Chu => segment(
            cfg,
            img.rows,
            img.cols,
            &xyz,
            &valid,
            sensor_height_m,
            &mut flags.cells,
        ),
        Method::Patchwork => {
            // Velodyne intensities are 8-bit; Patchwork++'s noise threshold is on 0–1.
            let nc = CHANNELS.len();
            let intensity: Vec<f32> = img.data.chunks_exact(nc).map(|px| px[3] / 255.0).collect();
            patchwork::segment(
                &cfg.patchwork,
                &xyz,
                Some(&valid),
                Some(&intensity),
                sensor_height_m,
                state,
                &mut flags.cells,
            );
        }
    }
    let cols = img.cols;
    point_flags(
        &flags.cells,
        &img.cell_point,
        img.point_cell
            .iter()
            .map(|&(r, c)| r as usize * cols + c as usize),
        |i| scan.points.get(i).map_or(f32::NAN, |p| p.z_m),
        cfg.same_surface_m,
        &mut flags.points,
    );
    flags
}
/// Chu's per-point flags of a cloud organised by [`spherical_image`] (or by rings, as long as
/// `cell_point`/`point_cell` are filled), one u8 per input point in input order.
pub fn segment_organised(
    cfg: &GroundConfig,
    org: &Organised,
    xyz: &[[f32; 3]],
    sensor_height_m: f32,
) -> GroundFlags {
    let mut flags = GroundFlags::default();
    segment(
        cfg,
        org.rows,
        org.cols,
        &org.xyz,
        &org.valid,
        sensor_height_m,
        &mut flags.cells,
    );
    point_flags(
        &flags.cells,
        &org.cell_point,
        org.point_cell.iter().map(|&c| c as usize),
        |i| xyz.get(i).map_or(f32::NAN, |p| p[2]),
        cfg.same_surface_m,
        &mut flags.points,
    );
    flags
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validate_rejects_out_of_range() {
        assert!(GroundConfig::default().validate().is_ok());
        let bad = GroundConfig {
            max_slope_deg: 80.0,
            ..Default::default()
        };
        assert!(bad.validate().unwrap_err().contains("max_slope_deg"));
        let bad = GroundConfig {
            lost_points: 0,
            ..Default::default()
        };
        assert!(bad.validate().is_err());
    }
}
