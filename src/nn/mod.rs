//! The paper's RoadSeg networks (§5) in burn, on its pure-Rust `flex` CPU backend: the
//! building blocks, each checked against a closed form or a property the paper relies on.
//!
//! Range images are `[batch, channels, rows, columns]`, columns the azimuth of a 360° scan:
//! every convolution pads the columns circularly ([`wrap_pad_width`]) and the rows with
//! zeros, so the first and last columns are neighbours and a rotated scan gives the rotated
//! output (tested).

pub mod blocks;

pub use blocks::{wrap_pad_width, Fire, Head, WrapConv};
