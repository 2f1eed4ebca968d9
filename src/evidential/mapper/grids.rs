//! The mapper's grids: the accumulated RoadGrid and one scan's ScanGrid, with the cell lookup.

use serde::Serialize;

use crate::evidential::mass::Mass;
use crate::grid::GridSpec;

/// A point in the sensor frame at the scan's reference time (x forward, y left, z up, m) with its fused mass.
#[derive(Debug, Clone, Copy)]
pub struct GridPoint {
    pub x_m: f32,
    pub y_m: f32,
    pub z_m: f32,
    pub mass: Mass,
}

/// The accumulated road grid: masses per cell (f32 structure of arrays, row-major), the points
/// of the last scan in each cell and whether the cell was ever observed.
#[derive(Debug, Clone)]
pub struct RoadGrid {
    pub spec: GridSpec,
    pub road: Vec<f32>,
    pub not_road: Vec<f32>,
    pub omega: Vec<f32>,
    /// Points of the last scan in the cell.
    pub points: Vec<u32>,
    /// 1 if the cell received ≥ 1 point since it entered the grid (carried by the reprojection).
    pub observed: Vec<u8>,
}

impl RoadGrid {
    /// All cells vacuous and unobserved.
    pub fn vacuous(spec: GridSpec) -> RoadGrid {
        let n = spec.rows * spec.cols;
        RoadGrid {
            spec,
            road: vec![0.0; n],
            not_road: vec![0.0; n],
            omega: vec![1.0; n],
            points: vec![0; n],
            observed: vec![0; n],
        }
    }

    pub fn len(&self) -> usize {
        self.road.len()
    }

    pub fn is_empty(&self) -> bool {
        self.road.is_empty()
    }

    /// Mass of cell `i` (row-major index) in f64.
    pub fn mass(&self, i: usize) -> Mass {
        Mass {
            road: f64::from(self.road[i]),
            not_road: f64::from(self.not_road[i]),
            omega: f64::from(self.omega[i]),
        }
    }

    #[inline]
    pub(super) fn reset(&mut self, i: usize) {
        self.road[i] = 0.0;
        self.not_road[i] = 0.0;
        self.omega[i] = 1.0;
    }
}

/// The grid of one scan: fused point masses per cell (vacuous without points), point counts and
/// mean z of the projected points.
#[derive(Debug, Clone)]
pub struct ScanGrid {
    pub spec: GridSpec,
    pub road: Vec<f32>,
    pub not_road: Vec<f32>,
    pub omega: Vec<f32>,
    pub points: Vec<u32>,
    /// Mean sensor-frame z of the cell's points, metres (0 without points).
    pub mean_z_m: Vec<f32>,
}

impl ScanGrid {
    pub fn vacuous(spec: GridSpec) -> ScanGrid {
        let n = spec.rows * spec.cols;
        ScanGrid {
            spec,
            road: vec![0.0; n],
            not_road: vec![0.0; n],
            omega: vec![1.0; n],
            points: vec![0; n],
            mean_z_m: vec![0.0; n],
        }
    }

    pub fn mass(&self, i: usize) -> Mass {
        Mass {
            road: f64::from(self.road[i]),
            not_road: f64::from(self.not_road[i]),
            omega: f64::from(self.omega[i]),
        }
    }
}

/// Row-major index of the cell holding sensor-frame (x, y), None outside the grid.
#[inline]
pub fn cell_index(spec: &GridSpec, x_m: f64, y_m: f64) -> Option<usize> {
    let r = (0.5 * spec.rows as f64 * spec.resolution_m - x_m) / spec.resolution_m;
    let c = (0.5 * spec.cols as f64 * spec.resolution_m - y_m) / spec.resolution_m;
    // Also rejects NaN.
    if r >= 0.0 && c >= 0.0 && r < spec.rows as f64 && c < spec.cols as f64 {
        Some(r as usize * spec.cols + c as usize)
    } else {
        None
    }
}

/// Where the points of one scan went.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct ProjectionCounts {
    /// Projected into a cell.
    pub used: usize,
    /// z in range but (x, y) outside the grid.
    pub outside: usize,
    /// z outside [z_min_m, z_max_m].
    pub z_rejected: usize,
    /// Non-finite coordinates or a mass that is not a mass (negative, non-finite, zero sum).
    pub invalid: usize,
}
