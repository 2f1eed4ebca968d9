//! Map-derived ground-truth grids around a vehicle pose, as in the paper's evaluation: each
//! cell is road (1), not road (0) or do-not-care (255) from the class of its centre.
//!
//! Frames: the grid lies in the sensor's xy-plane, x forward, y left. The pose is the sensor
//! position (east_m, north_m) in the map CRS and its yaw: heading counter-clockwise from east
//! (ENU), so yaw 0 looks east and yaw π/2 looks north. The vehicle sits at the grid centre.
//! Layout (row-major, `rows × cols`): row 0 is the front edge (largest x), column 0 the left
//! edge (largest y); cell (r, c) has its centre at
//! x = L/2 − (r + ½)·res, y = W/2 − (c + ½)·res. See schemas/grid.md.

pub mod morphology;

use std::io;
use std::path::Path;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::map::raster::RasterCache;
use crate::map::Class;

/// `[grid]` section.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GridConfig {
    /// Extent along the sensor's x axis (forward), metres. Default 80.
    pub length_m: f64,
    /// Extent along the sensor's y axis (left), metres. Default 50.
    pub width_m: f64,
    /// Cell size, metres. Default 0.2.
    pub resolution_m: f64,
    /// Cell size of the signed-distance raster used by the fast path, metres. Default 0.05.
    pub raster_resolution_m: f64,
}

impl Default for GridConfig {
    fn default() -> Self {
        GridConfig {
            length_m: 80.0,
            width_m: 50.0,
            resolution_m: 0.2,
            raster_resolution_m: 0.05,
        }
    }
}

impl GridConfig {
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("length_m", self.length_m),
            ("width_m", self.width_m),
            ("resolution_m", self.resolution_m),
            ("raster_resolution_m", self.raster_resolution_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!(
                    "{name} = {v}, expected a positive number of metres"
                ));
            }
        }
        let spec = self.spec();
        if spec.rows == 0 || spec.cols == 0 || spec.rows * spec.cols > 100_000_000 {
            return Err(format!(
                "{} × {} cells from {} m × {} m at {} m: expected 1 to 1e8 cells",
                spec.rows, spec.cols, self.length_m, self.width_m, self.resolution_m
            ));
        }
        Ok(())
    }

    /// Cell counts from the extents (rounded to whole cells).
    pub fn spec(&self) -> GridSpec {
        GridSpec {
            rows: (self.length_m / self.resolution_m).round() as usize,
            cols: (self.width_m / self.resolution_m).round() as usize,
            resolution_m: self.resolution_m,
        }
    }
}

/// Grid shape: `rows` along x (forward), `cols` along y (left).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GridSpec {
    pub rows: usize,
    pub cols: usize,
    pub resolution_m: f64,
}

/// Sensor pose in the map CRS.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Pose {
    pub east_m: f64,
    pub north_m: f64,
    /// Heading counter-clockwise from east, radians.
    pub yaw_rad: f64,
}

impl GridSpec {
    /// Sensor-frame (x, y) of the centre of cell (row, col), metres.
    #[inline]
    pub fn cell_centre_sensor(&self, row: usize, col: usize) -> [f64; 2] {
        let half_l = 0.5 * self.rows as f64 * self.resolution_m;
        let half_w = 0.5 * self.cols as f64 * self.resolution_m;
        [
            half_l - (row as f64 + 0.5) * self.resolution_m,
            half_w - (col as f64 + 0.5) * self.resolution_m,
        ]
    }

    /// Map-frame bounding box (min, max) of the grid at `pose`, metres.
    pub fn bbox_map(&self, pose: &Pose) -> ([f64; 2], [f64; 2]) {
        let hl = 0.5 * self.rows as f64 * self.resolution_m;
        let hw = 0.5 * self.cols as f64 * self.resolution_m;
        let (s, c) = pose.yaw_rad.sin_cos();
        let ex = hl * c.abs() + hw * s.abs();
        let ey = hl * s.abs() + hw * c.abs();
        (
            [pose.east_m - ex, pose.north_m - ey],
            [pose.east_m + ex, pose.north_m + ey],
        )
    }
}

/// Sensor (x forward, y left) → map (E, N) at `pose`.
#[inline]
pub fn sensor_to_map(pose: &Pose, p_sensor: [f64; 2]) -> [f64; 2] {
    let (s, c) = pose.yaw_rad.sin_cos();
    [
        pose.east_m + c * p_sensor[0] - s * p_sensor[1],
        pose.north_m + s * p_sensor[0] + c * p_sensor[1],
    ]
}

/// Map position of the centre of cell (row, 0) and the map step from one column to the next.
#[inline]
fn row_start_and_step(spec: &GridSpec, pose: &Pose, row: usize) -> ([f64; 2], [f64; 2]) {
    let (s, c) = pose.yaw_rad.sin_cos();
    let [x, y0] = spec.cell_centre_sensor(row, 0);
    let p0 = [pose.east_m + c * x - s * y0, pose.north_m + s * x + c * y0];
    // Moving one column is −res along y: (E, N) += res·(sin, −cos).
    (p0, [s * spec.resolution_m, -c * spec.resolution_m])
}

/// The grid (row-major, `spec.rows × spec.cols`, values of [`Class`] as u8), each cell from
/// `classify` at its centre in map coordinates; rows in parallel.
pub fn ground_truth<F>(spec: &GridSpec, pose: &Pose, classify: F) -> Vec<u8>
where
    F: Fn([f64; 2]) -> Class + Sync,
{
    let mut out = vec![0u8; spec.rows * spec.cols];
    out.par_chunks_mut(spec.cols.max(1))
        .enumerate()
        .for_each(|(r, row)| {
            let (p0, step) = row_start_and_step(spec, pose, r);
            for (k, cell) in row.iter_mut().enumerate() {
                let kf = k as f64;
                *cell = classify([p0[0] + kf * step[0], p0[1] + kf * step[1]]) as u8;
            }
        });
    out
}

/// [`ground_truth`] with `road.query(p).class`, the same cells exactly, computed row by row
/// with [`RoadMap::class_line`] (a few exact queries per row instead of one per cell).
pub fn ground_truth_map(spec: &GridSpec, pose: &Pose, road: &crate::map::RoadMap) -> Vec<u8> {
    let mut out = vec![0u8; spec.rows * spec.cols];
    out.par_chunks_mut(spec.cols.max(1))
        .enumerate()
        .for_each(|(r, row)| {
            let (p0, step) = row_start_and_step(spec, pose, r);
            road.class_line(p0, step, row);
        });
    out
}

/// [`ground_truth`] from a raster: the same cell centres, classes from
/// [`RasterCache::class_line`] (do-not-care outside the raster's window), rows in parallel.
pub fn ground_truth_raster(spec: &GridSpec, pose: &Pose, raster: &RasterCache) -> Vec<u8> {
    let mut out = vec![0u8; spec.rows * spec.cols];
    out.par_chunks_mut(spec.cols.max(1))
        .enumerate()
        .for_each(|(r, row)| {
            let (p0, step) = row_start_and_step(spec, pose, r);
            raster.class_line(p0, step, row);
        });
    out
}

/// Colour of a class in PNGs: road dark grey, not road light grey, do-not-care orange.
pub fn class_rgb(class: u8) -> [u8; 3] {
    match class {
        1 => [60, 60, 60],
        255 => [255, 150, 0],
        _ => [205, 205, 205],
    }
}

/// Grid as an RGB image (rows × cols), the vehicle footprint (4.5 m × 1.8 m at the centre)
/// in red with its front half brighter so the heading shows.
pub fn to_rgb(spec: &GridSpec, grid: &[u8]) -> image::RgbImage {
    let mut img = image::RgbImage::new(spec.cols as u32, spec.rows as u32);
    for (i, px) in img.pixels_mut().enumerate() {
        let [x, y] = spec.cell_centre_sensor(i / spec.cols, i % spec.cols);
        let rgb = if x.abs() <= 2.25 && y.abs() <= 0.9 {
            if x > 0.0 {
                [255, 40, 40]
            } else {
                [160, 0, 0]
            }
        } else {
            class_rgb(grid.get(i).copied().unwrap_or(0))
        };
        *px = image::Rgb(rgb);
    }
    img
}

/// Write the grid as `.npy` (uint8, shape rows × cols).
pub fn write_npy(path: &Path, spec: &GridSpec, grid: &[u8]) -> io::Result<()> {
    write_npy_with(path, spec, grid, crate::dataset::Durability::Fsync)
}

/// [`write_npy`] with the given durability.
pub fn write_npy_with(
    path: &Path,
    spec: &GridSpec,
    grid: &[u8],
    durability: crate::dataset::Durability,
) -> io::Result<()> {
    crate::dataset::npy::write_u8_with(path, &[spec.rows, spec.cols], grid, durability)
}

/// Write an RGB image as PNG, atomically.
pub fn write_png(path: &Path, img: &image::RgbImage) -> io::Result<()> {
    crate::dataset::write_atomic(path, |w| {
        img.write_to(w, image::ImageFormat::Png)
            .map_err(|e| io::Error::other(e.to_string()))
    })
}
