//! Downstream evidential stage (paper sections 3, 6.3–6.5 and 7): mass functions on the frame
//! Ω = {R, ¬R}, Dempster fusion, classifiers as mass sources, the evidential road-grid mapper
//! and the grid metrics.

pub mod mapper;
pub mod mass;
pub mod odometry;

pub use mass::{combine, Mass};
