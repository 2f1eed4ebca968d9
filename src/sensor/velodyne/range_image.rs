//! One scan as a rows × columns × channels image (layout in schemas/range_image.md).

use super::point::RETURN_STRONGEST;
use super::scan::Scan;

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
        };
        img.fill(scan, columns);
        img
    }

    /// [`RangeImage::from_scan`] into this image's buffers, reusing their memory: first
    /// touches of fresh pages dominate the cost of a new 2 MB image per scan.
    pub fn fill(&mut self, scan: &Scan, columns: usize) {
        let cols = columns.clamp(1, 36000);
        let rows = scan.row_elevation_deg.len().max(1);
        let nc = CHANNELS.len();
        let cells = rows * cols;
        self.rows = rows;
        self.cols = cols;
        // Plain slices below (not the Vecs inside self): their lengths stay in registers
        // instead of being reloaded after every store.
        self.cell_point.clear();
        self.cell_point.resize(cells, NO_POINT);
        let cell_point = &mut self.cell_point[..];
        self.point_cell.clear();
        self.point_cell.resize(scan.points.len(), (0, 0));
        let point_cell = &mut self.point_cell[..];
        let data = &mut self.data;
        // A reused buffer of the same shape is not cleared: every won cell is overwritten
        // whole below, and only the empty cells are zeroed after the pass (a few percent).
        let reused = data.len() == cells * nc;
        if !reused {
            data.clear();
            data.resize(cells * nc, 0.0);
        }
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
        let (pixels, _) = data.as_chunks_mut::<{ CHANNELS.len() }>();
        // One pass: a winner writes its cell at once; a later winner overwrites it.
        for (i, (p, slot)) in scan.points.iter().zip(point_cell.iter_mut()).enumerate() {
            let u = u_of(p.azimuth_deg);
            let col = (u as u32 as usize).min(cols - 1);
            let row = (p.ring as usize).min(rows - 1);
            *slot = (row as u16, col as u16);
            let cell = row * cols + col;
            let centre = col as f32 + 0.5;
            let current = cell_point[cell];
            // The holder's key is recomputed (same arithmetic) rather than kept: most cells
            // get one point, and a key buffer is another image-sized write per scan.
            let wins = match scan.points.get(current as usize) {
                None => true,
                Some(held) => {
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
            cell_point[cell] = i as u32;
            let Some(px) = pixels.get_mut(cell) else {
                continue;
            };
            *px = [
                p.x_m,
                p.y_m,
                p.z_m,
                p.intensity as f32,
                p.range_m,
                p.azimuth_deg,
                elevation_deg[row],
                1.0,
                p.stamp_ns.wrapping_sub(scan.start_ns) as f32 * 1e-3,
            ];
        }
        if reused {
            for (px, &held) in pixels.iter_mut().zip(cell_point.iter()) {
                if held == NO_POINT {
                    px.fill(0.0);
                }
            }
        }
    }

    /// Value of `channel` (index into [`CHANNELS`]) at (row, col).
    pub fn get(&self, row: usize, col: usize, channel: usize) -> f32 {
        self.data[(row * self.cols + col) * CHANNELS.len() + channel]
    }
}
