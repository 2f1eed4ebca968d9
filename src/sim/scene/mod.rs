//! Scene geometry for ray casting: a blocky height field (one flat top per cell, with exact
//! vertical steps between cells, so curbs are true steps) carrying material and map flags, plus
//! boxes and vertical cylinders in a uniform 2-D grid. Approximations: cell tops are flat
//! (slopes, undulation, ramp and bump are stair-stepped at the cell size), distances to the road
//! use a chamfer transform (≈ 4 % error), the area outside the raster returns nothing.

mod build;
mod cast;
mod ground;
mod material;
mod prims;
#[cfg(test)]
mod tests;

pub use self::build::build_scene;
pub use self::cast::{Hit, Scene};
pub use self::ground::Ground;
pub use self::material::{Class, Material};
pub use self::prims::{Prim, Shape};
