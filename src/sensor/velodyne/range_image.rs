//! One scan as a rows × columns × channels image (layout in schemas/range_image.md).

use super::scan::{Scan, RETURN_STRONGEST};

/// Channel order of [`RangeImage::data`].
pub const CHANNELS: [&str; 9] = [
    "x_m",
    "y_m",
    "z_m",
    "intensity",
    "range_m",
    "azimuth_deg",
    "elevation_deg",
    "valid",
    "time_offset_us",
];

/// Channels per cell.
const NC: usize = CHANNELS.len();

/// Column-major winners of the last fill: working memory kept between fills, not part of
/// the image (ignored by `==`).
#[derive(Clone, Default)]
struct Scratch(Vec<u32>);

impl PartialEq for Scratch {
    fn eq(&self, _: &Scratch) -> bool {
        true
    }
}

impl std::fmt::Debug for Scratch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("..")
    }
}

/// [`RangeImage::cell_point`] value of an empty cell.
pub const NO_POINT: u32 = u32::MAX;

/// Row r = r-th highest laser; column c covers azimuth [cut + c·360/W, cut + (c+1)·360/W)
/// (Velodyne convention, clockwise seen from above). Data is row-major H × W × C, f32.
#[derive(Debug, Clone, PartialEq)]
pub struct RangeImage {
    pub rows: usize,
    pub cols: usize,
    /// rows × cols × CHANNELS.len(), row-major; empty cells are all 0 (valid = 0).
    pub data: Vec<f32>,
    /// For each scan point (same order as `Scan::points`): its (row, column), whether or not
    /// it won the cell.
    pub point_cell: Vec<(u16, u16)>,
    /// For each cell (row-major): index of the scan point shown there, or [`NO_POINT`].
    pub cell_point: Vec<u32>,
    scratch: Scratch,
}

impl RangeImage {
    /// Place `scan`'s points. When several points land in one cell the one whose azimuth is
    /// nearest the column centre wins; on a tie (the two returns of one firing share their
    /// azimuth) the strongest return wins, then the earlier firing, then the earlier point.
    /// `columns` must be in 1..=36000 (checked by `DecodeConfig::validate`; clamped here).
    pub fn from_scan(scan: &Scan, columns: usize) -> RangeImage {
        let mut img = RangeImage {
            rows: 0,
            cols: 0,
            data: Vec::new(),
            point_cell: Vec::new(),
            cell_point: Vec::new(),
            scratch: Scratch::default(),
        };
        img.fill(scan, columns);
        img
    }

    /// [`RangeImage::from_scan`] into this image's buffers, reusing their memory: first
    /// touches of fresh pages dominate the cost of a new 2 MB image per scan.
    ///
    /// Points come in firing order (column by column) and the image is row-major, so the
    /// winner of each cell is tracked in a column-major scratch: one firing's lasers hit two
    /// adjacent cache lines there instead of 32 rows 7 KB apart. A winner's channels are
    /// written at once (each point is read once); `cell_point` and the zeros of empty cells
    /// come from the scratch at the end, so the 2 MB image is never cleared first.
    pub fn fill(&mut self, scan: &Scan, columns: usize) {
        let cols = columns.clamp(1, 36000);
        let rows = scan.row_elevation_deg.len().max(1);
        let cells = rows * cols;
        self.rows = rows;
        self.cols = cols;
        let winners = &mut self.scratch.0;
        winners.clear();
        winners.resize(cells, NO_POINT);
        let point_cell = &mut self.point_cell;
        point_cell.clear();
        point_cell.reserve(scan.points.len());
        // Every cell is written below (winner or zeros): only grow, never clear.
        let data = &mut self.data;
        data.truncate(cells * NC);
        data.resize(cells * NC, 0.0);
        let cut = scan.cut_azimuth_deg as f32;
        let per_deg = cols as f32 / 360.0;
        // Column coordinate of an azimuth. Azimuth and cut are both in [0, 360): one branch
        // wraps (no fmod per point).
        let u_of = |azimuth_deg: f32| {
            let mut phase = azimuth_deg - cut;
            if phase < 0.0 {
                phase += 360.0;
            }
            if phase >= 360.0 {
                phase -= 360.0;
            }
            phase * per_deg
        };
        let elevation_deg: Vec<f32> = (0..rows)
            .map(|r| scan.row_elevation_deg.get(r).copied().unwrap_or(0.0))
            .collect();
        for (i, p) in scan.points.iter().enumerate() {
            let u = u_of(p.azimuth_deg);
            let col = (u as u32 as usize).min(cols - 1);
            let row = (p.ring as usize).min(rows - 1);
            point_cell.push((row as u16, col as u16));
            let Some(slot) = winners.get_mut(col * rows + row) else {
                continue;
            };
            // The holder's key is recomputed (same arithmetic) rather than kept: most cells
            // get one point, and a key buffer is another image-sized write per scan.
            let wins = match scan.points.get(*slot as usize) {
                None => true,
                Some(held) => {
                    let centre = col as f32 + 0.5;
                    let key = (u - centre).abs();
                    let held_key = (u_of(held.azimuth_deg) - centre).abs();
                    // Points come in firing order, so an equal key keeps the earlier firing
                    // unless the newcomer is the strongest return of the same firing.
                    key < held_key
                        || (key == held_key
                            && p.returns & RETURN_STRONGEST != 0
                            && held.returns & RETURN_STRONGEST == 0
                            && held.stamp_ns == p.stamp_ns)
                }
            };
            if !wins {
                continue;
            }
            *slot = i as u32;
            let o = (row * cols + col) * NC;
            let Some(px) = data.get_mut(o..o + NC) else {
                continue;
            };
            px.copy_from_slice(&[
                p.x_m,
                p.y_m,
                p.z_m,
                p.intensity as f32,
                p.range_m,
                p.azimuth_deg,
                elevation_deg[row],
                1.0,
                p.stamp_ns.wrapping_sub(scan.start_ns) as f32 * 1e-3,
            ]);
        }
        self.finish_cells();
    }

    /// `cell_point` (row-major) from the column-major scratch, and zeros in the cells no
    /// point reached (they still hold the previous image).
    fn finish_cells(&mut self) {
        let (rows, cols) = (self.rows, self.cols);
        self.cell_point.truncate(rows * cols);
        self.cell_point.resize(rows * cols, NO_POINT);
        let winners = &self.scratch.0;
        // Tiles of columns: a tile's scratch (TILE × rows × 4 bytes) stays in L1 while its
        // rows are written.
        const TILE: usize = 64;
        for c0 in (0..cols).step_by(TILE) {
            let c1 = (c0 + TILE).min(cols);
            for row in 0..rows {
                let (first, last) = (row * cols + c0, row * cols + c1);
                let (Some(cell_point), Some(out)) = (
                    self.cell_point.get_mut(first..last),
                    self.data.get_mut(first * NC..last * NC),
                ) else {
                    continue;
                };
                for ((c, cp), px) in (c0..c1)
                    .zip(cell_point.iter_mut())
                    .zip(out.chunks_exact_mut(NC))
                {
                    let w = winners.get(c * rows + row).copied().unwrap_or(NO_POINT);
                    *cp = w;
                    if w == NO_POINT {
                        px.fill(0.0);
                    }
                }
            }
        }
    }

    /// Value of `channel` (index into [`CHANNELS`]) at (row, col).
    pub fn get(&self, row: usize, col: usize, channel: usize) -> f32 {
        self.data[(row * self.cols + col) * CHANNELS.len() + channel]
    }
}
