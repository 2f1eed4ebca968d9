//! The paper's RoadSeg networks (§5) in burn, on its pure-Rust `flex` CPU backend: the
//! building blocks, each checked against a closed form or a property the paper relies on.
//!
//! Range images are `[batch, channels, rows, columns]`, columns the azimuth of a 360° scan:
//! every convolution pads the columns circularly ([`wrap_pad_width`]) and the rows with
//! zeros, so the first and last columns are neighbours and a rotated scan gives the rotated
//! output (tested).

pub mod blocks;
pub mod infer;
pub mod model;
pub mod roadseg;
pub mod tnet;
pub mod train;

pub use blocks::{wrap_max_pool, wrap_pad_width, Cam, Fire, FireDeconv, Head, WrapConv};
pub use model::{load_pytorch_weights, AlphaFrom, ModelInfo, NetworkModel, NnError};
pub use roadseg::{input_tensor, Features, Network, RoadSeg, SqueezeSegV2, Variant};
pub use tnet::TNet;
