//! labeler: LiDAR road-segmentation datasets from Velodyne recordings and lane-level HD maps.
//!
//! Stages are plain functions over plain data (see the README's design section):
//! `recording` → `sensor::velodyne` → (`motion` → `ground` → `label`) → `dataset`,
//! with `geo`/`map`/`grid` for the HD map side and `sim` for synthetic drives.
//! Nothing below `cli` prints to stdout.

pub mod cli;
pub mod config;
pub mod dataset;
pub mod error;
pub mod eval;
pub mod evidential;
pub mod geo;
pub mod grid;
pub mod ground;
pub mod label;
pub mod map;
pub mod motion;
pub mod nn;
pub mod pipeline;
pub mod platform;
pub mod recording;
pub mod sensor;
pub mod sim;
pub mod sources;
