//! Evidential road-grid mapper and road-object detection (paper section 7, after Capellier
//! et al.): per scan, the points' fused masses are projected into a ScanGrid by a histogram of
//! log-commonalities; the conflict with the previous RoadGrid (reprojected by the ego-motion)
//! gives obstacle and displaced-object masses; displaced cells are reset in the RoadGrid,
//! obstacle cells are dilated, clustered (8-connected) and reset in the ScanGrid; the ScanGrid
//! is then fused into the RoadGrid by Dempster's rule.
//!
//! Layout: [`crate::grid::GridSpec`] (schemas/grid.md): row-major, row 0 the front edge
//! (largest x), column 0 the left edge (largest y), the sensor at the centre, so RoadGrids
//! compare cell by cell with the map-derived ground-truth grids. Masses are f32
//! structure-of-arrays; the per-scan histogram accumulates in f64. Single-threaded (the paper's
//! 10 Hz budget is met on one core, see benches/mapper.rs).

mod config;
mod conflict;
mod grids;
mod histogram;
mod io;
mod reproject;
mod step;
#[cfg(test)]
mod tests;

pub use self::config::MapperConfig;
pub use self::conflict::{alpha, conflict_masses};
pub use self::grids::{cell_index, GridPoint, ProjectionCounts, RoadGrid, ScanGrid};
pub use self::histogram::LogCommonalityHistogram;
pub use self::io::{road_grid_png, write_road_grid_npy};
pub use self::reproject::{reproject, reproject_tracked};
#[cfg(test)]
use self::step::combine_f32;
pub use self::step::{GridObject, Mapper, StepReport};
pub use crate::evidential::odometry::EgoMotion;
pub use crate::grid::morphology::{label_8connected, max_filter};
