//! RoadGrid files: `.npy` and PNG panels.

use std::io;
use std::path::Path;

use super::grids::RoadGrid;

/// The RoadGrid as `.npy` (float32, shape (rows, cols, 5), channels m_road, m_not_road,
/// m_omega, points, observed; schemas/roadmap.md), written atomically.
pub fn write_road_grid_npy(path: &Path, grid: &RoadGrid) -> io::Result<()> {
    let n = grid.len();
    let mut data = Vec::with_capacity(n * 5);
    for i in 0..n {
        data.extend_from_slice(&[
            grid.road[i],
            grid.not_road[i],
            grid.omega[i],
            grid.points[i] as f32,
            f32::from(grid.observed[i]),
        ]);
    }
    crate::dataset::npy::write_f32(path, &[grid.spec.rows, grid.spec.cols, 5], &data)
}

/// Colour of cluster `id` (0 black): hues spaced by the golden angle.
pub(super) fn cluster_rgb(id: u32) -> [u8; 3] {
    if id == 0 {
        return [0, 0, 0];
    }
    let h = (f64::from(id) * 0.618_033_988_75).fract() * 6.0;
    let x = 1.0 - (h % 2.0 - 1.0).abs();
    let (r, g, b) = match h as u32 {
        0 => (1.0, x, 0.0),
        1 => (x, 1.0, 0.0),
        2 => (0.0, 1.0, x),
        3 => (0.0, x, 1.0),
        4 => (x, 0.0, 1.0),
        _ => (1.0, 0.0, x),
    };
    [(r * 255.0) as u8, (g * 255.0) as u8, (b * 255.0) as u8]
}

/// Four panels side by side (each `cols` wide × `rows` high, front up, left on the left):
/// m(R), m(¬R), m(Ω) as grey levels (white = 1), and the clusters in colour on black.
pub fn road_grid_png(grid: &RoadGrid, clusters: &[u32]) -> image::RgbImage {
    let (rows, cols) = (grid.spec.rows, grid.spec.cols);
    let mut img = image::RgbImage::new(4 * cols as u32, rows as u32);
    let grey = |m: f32| {
        let g = (m.clamp(0.0, 1.0) * 255.0).round() as u8;
        [g, g, g]
    };
    for r in 0..rows {
        for c in 0..cols {
            let i = r * cols + c;
            let px = [
                grey(grid.road[i]),
                grey(grid.not_road[i]),
                grey(grid.omega[i]),
                cluster_rgb(clusters.get(i).copied().unwrap_or(0)),
            ];
            for (p, rgb) in px.iter().enumerate() {
                img.put_pixel((p * cols + c) as u32, r as u32, image::Rgb(*rgb));
            }
        }
    }
    img
}
