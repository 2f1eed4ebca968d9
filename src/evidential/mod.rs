//! Downstream evidential stage (paper sections 3, 6.3–6.5 and 7): mass functions on the frame
//! Ω = {R, ¬R}, Dempster fusion, classifiers as mass sources, the evidential road-grid mapper
//! and the grid metrics.

pub mod features;
pub mod fusion;
pub mod glr;
pub mod mapper;
pub mod mass;
pub mod metrics;
pub mod odometry;
pub mod source;

pub use fusion::{fuse_commonality, fuse_pairwise, LogCommonality};
pub use mass::{combine, m_lr, Mass};
pub use source::{EvidentialError, MassSource};
