//! Clouds organised into range images for the column walk of Chu's method: rows from a ring
//! field, from the point order of a KITTI scan, from a named sensor's elevation table, or, as
//! the last resort, from a uniform spherical projection.

use serde::{Deserialize, Serialize};

use crate::sensor::velodyne::{RangeImage, CHANNELS, NO_POINT};

/// A cloud organised into a range image.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Organised {
    pub rows: usize,
    pub cols: usize,
    /// Per cell (row-major): the winning point's xyz, [0; 3] when empty.
    pub xyz: Vec<[f32; 3]>,
    pub valid: Vec<bool>,
    /// Per cell: index of the point shown there, or [`NO_POINT`].
    pub cell_point: Vec<u32>,
    /// Per input point: its cell (row-major index), whether or not it won it.
    pub point_cell: Vec<u32>,
}

impl Organised {
    fn empty(rows: usize, cols: usize, points: usize) -> Organised {
        let cells = rows * cols;
        Organised {
            rows,
            cols,
            xyz: vec![[0.0; 3]; cells],
            valid: vec![false; cells],
            cell_point: vec![NO_POINT; cells],
            point_cell: Vec::with_capacity(points),
        }
    }

    /// Put point `i` in (row, col); the nearest point wins a cell.
    fn place(&mut self, i: usize, p: [f32; 3], row: usize, col: usize, best_range: &mut [f32]) {
        let cell = row * self.cols + col;
        self.point_cell.push(cell as u32);
        let range = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        if range < best_range[cell] {
            best_range[cell] = range;
            self.cell_point[cell] = i as u32;
            self.xyz[cell] = p;
            self.valid[cell] = true;
        }
    }
}

/// Column of azimuth `atan2(y, x)`: column 0 at azimuth 180° (behind), growing clockwise seen
/// from above so that forward (+x) is the middle column.
fn column_of(p: [f32; 3], cols: usize) -> usize {
    let yaw = p[1].atan2(p[0]);
    let u = 0.5 * (1.0 - yaw / std::f32::consts::PI) * cols as f32;
    (u.max(0.0) as usize).min(cols - 1)
}

fn usable(p: [f32; 3]) -> bool {
    let range2 = p[0] * p[0] + p[1] * p[1] + p[2] * p[2];
    range2.is_finite() && range2 > 0.0
}

/// Spherical projection for clouds without rings: row 0 at `fov_up_deg`, the last row at
/// `fov_down_deg` (points outside are clamped to the first or last row, as RangeNet++ does);
/// columns as [`ring_image`]. The nearest point wins a cell.
pub fn spherical_image(
    xyz: &[[f32; 3]],
    rows: usize,
    cols: usize,
    fov_up_deg: f32,
    fov_down_deg: f32,
) -> Organised {
    let rows = rows.max(1);
    let cols = cols.max(1);
    let mut o = Organised::empty(rows, cols, xyz.len());
    let up = fov_up_deg.to_radians();
    let fov = (fov_up_deg - fov_down_deg).to_radians();
    let mut best_range = vec![f32::INFINITY; rows * cols];
    for (i, &p) in xyz.iter().enumerate() {
        if !usable(p) || fov <= 0.0 {
            o.point_cell.push(NO_POINT);
            continue;
        }
        let range = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        let pitch = (p[2] / range).asin();
        let v = (up - pitch) / fov * rows as f32;
        let row = (v.max(0.0) as usize).min(rows - 1);
        o.place(i, p, row, column_of(p, cols), &mut best_range);
    }
    o
}

/// Organise a cloud with rings (`ring[i]` = row, 0 = highest beam) into `cols` azimuth
/// columns (column 0 at azimuth 180°, clockwise seen from above); the nearest point wins a
/// cell.
pub fn ring_image(xyz: &[[f32; 3]], ring: &[u16], rows: usize, cols: usize) -> Organised {
    let rows = rows.max(1);
    let cols = cols.max(1);
    let mut o = Organised::empty(rows, cols, xyz.len());
    let mut best_range = vec![f32::INFINITY; rows * cols];
    for (i, (&p, &r)) in xyz.iter().zip(ring).enumerate() {
        if !usable(p) {
            o.point_cell.push(NO_POINT);
            continue;
        }
        let row = (r as usize).min(rows - 1);
        o.place(i, p, row, column_of(p, cols), &mut best_range);
    }
    o
}

/// Rings numbered so that 0 is the highest beam: flipped when the mean elevation of ring 0 is
/// below that of the highest ring number (ROS velodyne driver clouds number rings from the
/// lowest; KITTI's point order runs from the highest).
pub fn rank_rings(xyz: &[[f32; 3]], ring: &[u16]) -> Vec<u16> {
    let max = ring.iter().copied().max().unwrap_or(0);
    let mean_elev = |r: u16| {
        let (mut s, mut n) = (0.0f64, 0u64);
        for (p, &q) in xyz.iter().zip(ring) {
            if q == r && usable(*p) {
                let d = (p[0] * p[0] + p[1] * p[1]).sqrt();
                s += p[2].atan2(d) as f64;
                n += 1;
            }
        }
        if n == 0 {
            0.0
        } else {
            s / n as f64
        }
    };
    if max > 0 && mean_elev(0) < mean_elev(max) {
        ring.iter().map(|&r| max - r).collect()
    } else {
        ring.to_vec()
    }
}

/// Rings from the point order of a scan stored laser by laser, each laser one full turn from
/// the same cut azimuth (KITTI .bin, a driver's per-laser unpacking): the seam is put just
/// before the first point's azimuth, and a new ring starts each time the azimuth, measured
/// from the seam in the direction of travel, wraps around. `None` when the order does not
/// look like that (fewer than 4 or more than 1024 rings, or most rings far shorter than a
/// turn), so the caller falls back to another organisation.
pub fn rings_from_order(xyz: &[[f32; 3]]) -> Option<Vec<u16>> {
    use std::f32::consts::{PI, TAU};
    let yaw: Vec<f32> = xyz
        .iter()
        .map(|p| {
            if usable(*p) {
                p[1].atan2(p[0])
            } else {
                f32::NAN
            }
        })
        .collect();
    let yaw0 = *yaw.iter().find(|y| !y.is_nan())?;
    // Direction of travel: the sign of most small steps between consecutive points.
    let (mut up, mut down) = (0usize, 0usize);
    let mut last = f32::NAN;
    for &y in yaw.iter().filter(|y| !y.is_nan()) {
        let d = y - last;
        if d.abs() < 0.1 {
            if d > 0.0 {
                up += 1;
            } else if d < 0.0 {
                down += 1;
            }
        }
        last = y;
    }
    let sign = if up >= down { 1.0 } else { -1.0 };
    // Tolerance for rings that begin a little before the first point, radians.
    const SEAM_MARGIN_RAD: f32 = 1e-3;
    let mut ring = Vec::with_capacity(xyz.len());
    let mut r = 0u32;
    let mut last = f32::NAN;
    // Azimuth covered by the current ring, radians.
    let mut covered = 0.0f32;
    let mut turns = Vec::new();
    for &y in &yaw {
        if !y.is_nan() {
            let rel = (sign * (y - yaw0) + SEAM_MARGIN_RAD).rem_euclid(TAU);
            if !last.is_nan() {
                let d = rel - last;
                if d < -PI {
                    turns.push(covered);
                    r += 1;
                    covered = 0.0;
                } else if d > 0.0 {
                    covered += d;
                }
            }
            last = rel;
        }
        ring.push(r.min(u16::MAX as u32) as u16);
    }
    turns.push(covered);
    let rings = r as usize + 1;
    if !(4..=1024).contains(&rings) {
        return None;
    }
    let full = turns.iter().filter(|&&c| c > 0.75 * TAU).count();
    (2 * full >= rings).then_some(ring)
}

/// Sensors whose nominal elevation tables organise clouds that carry neither rings nor a
/// laser-ordered point sequence (`--sensor`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
pub enum SensorModel {
    /// Velodyne HDL-64E S2/S3 (KITTI): 32 lasers +2° to −8.33° in 1/3° steps, 32 lasers
    /// −8.83° to −24.33° in 1/2° steps.
    #[value(name = "HDL-64E")]
    #[serde(rename = "HDL-64E")]
    Hdl64e,
    /// Velodyne VLP-32C, the manual's table (−25° to +15°, non-uniform).
    #[value(name = "VLP-32C")]
    #[serde(rename = "VLP-32C")]
    Vlp32c,
    /// Velodyne VLP-16: −15° to +15° in 2° steps.
    #[value(name = "VLP-16")]
    #[serde(rename = "VLP-16")]
    Vlp16,
    /// Velodyne HDL-32E: −30.67° to +10.67° in 4/3° steps.
    #[value(name = "HDL-32E")]
    #[serde(rename = "HDL-32E")]
    Hdl32e,
    /// Ouster OS1-64 (uniform beams, rev 6 and later): +22.5° to −22.5°.
    #[value(name = "OS1-64")]
    #[serde(rename = "OS1-64")]
    Os1_64,
    /// Ouster OS1-128: +22.5° to −22.5°, uniform.
    #[value(name = "OS1-128")]
    #[serde(rename = "OS1-128")]
    Os1_128,
}

impl SensorModel {
    /// Nominal laser elevations, degrees, highest first.
    pub fn elevations_deg(self) -> Vec<f32> {
        let uniform = |n: usize, top: f32, bottom: f32| -> Vec<f32> {
            (0..n)
                .map(|i| top - (top - bottom) * i as f32 / (n - 1) as f32)
                .collect()
        };
        match self {
            SensorModel::Hdl64e => {
                let mut e = uniform(32, 2.0, 2.0 - 31.0 / 3.0);
                e.extend(uniform(32, -8.83, -8.83 - 31.0 * 0.5));
                e
            }
            SensorModel::Vlp32c => {
                let mut e: Vec<f32> = crate::sensor::velodyne::VLP32C_LASERS_DEG
                    .iter()
                    .map(|l| l.0 as f32)
                    .collect();
                e.sort_by(|a, b| b.total_cmp(a));
                e
            }
            SensorModel::Vlp16 => uniform(16, 15.0, -15.0),
            SensorModel::Hdl32e => uniform(32, 10.67, -30.67),
            SensorModel::Os1_64 => uniform(64, 22.5, -22.5),
            SensorModel::Os1_128 => uniform(128, 22.5, -22.5),
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            SensorModel::Hdl64e => "HDL-64E",
            SensorModel::Vlp32c => "VLP-32C",
            SensorModel::Vlp16 => "VLP-16",
            SensorModel::Hdl32e => "HDL-32E",
            SensorModel::Os1_64 => "OS1-64",
            SensorModel::Os1_128 => "OS1-128",
        }
    }
}

/// Rings by the nearest laser of `elevations_deg` (highest first) to each point's elevation.
pub fn rings_from_table(xyz: &[[f32; 3]], elevations_deg: &[f32]) -> Vec<u16> {
    // Midpoints between neighbouring lasers, descending.
    let mids: Vec<f32> = elevations_deg
        .windows(2)
        .map(|w| 0.5 * (w[0] + w[1]))
        .collect();
    xyz.iter()
        .map(|p| {
            let d = (p[0] * p[0] + p[1] * p[1]).sqrt();
            let e = p[2].atan2(d).to_degrees();
            // Number of midpoints above e = index of the nearest laser.
            mids.partition_point(|&m| m > e) as u16
        })
        .collect()
}

/// How a cloud's rows were found (reported by `labeler ground` and `ground-eval`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum RowSource {
    RingField,
    PointOrder,
    SensorTable,
    Spherical,
}

/// Projection used when nothing better organises a cloud.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SphericalParams {
    pub rows: usize,
    pub fov_up_deg: f32,
    pub fov_down_deg: f32,
}

/// Organise a cloud by the best source at hand: its ring field, else a named sensor's table,
/// else its point order when that is laser by laser, else a spherical projection.
pub fn organise_cloud(
    xyz: &[[f32; 3]],
    ring: Option<&[u16]>,
    sensor: Option<SensorModel>,
    cols: usize,
    spherical: SphericalParams,
) -> (Organised, RowSource) {
    let by_rings = |r: &[u16]| {
        let r = rank_rings(xyz, r);
        let rows = r.iter().copied().max().map_or(1, |m| m as usize + 1);
        ring_image(xyz, &r, rows, cols)
    };
    if let Some(r) = ring {
        return (by_rings(r), RowSource::RingField);
    }
    if let Some(s) = sensor {
        let e = s.elevations_deg();
        let r = rings_from_table(xyz, &e);
        return (ring_image(xyz, &r, e.len(), cols), RowSource::SensorTable);
    }
    if let Some(r) = rings_from_order(xyz) {
        return (by_rings(&r), RowSource::PointOrder);
    }
    let o = spherical_image(
        xyz,
        spherical.rows,
        cols,
        spherical.fov_up_deg,
        spherical.fov_down_deg,
    );
    (o, RowSource::Spherical)
}

/// Cell xyz and validity of a decoder [`RangeImage`], into reusable buffers.
pub(crate) fn cells_from_image(img: &RangeImage, xyz: &mut Vec<[f32; 3]>, valid: &mut Vec<bool>) {
    let nc = CHANNELS.len();
    let cells = img.rows * img.cols;
    xyz.clear();
    valid.clear();
    xyz.reserve(cells);
    valid.reserve(cells);
    for px in img.data.chunks_exact(nc).take(cells) {
        xyz.push([px[0], px[1], px[2]]);
        valid.push(px[7] > 0.5);
    }
    xyz.resize(cells, [0.0; 3]);
    valid.resize(cells, false);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spherical_projection_puts_points_in_their_cells() {
        // Forward point at 0° elevation → middle column, row at fov_up/(fov) · rows.
        let pts = [[10.0, 0.0, 0.0], [0.0, -10.0, -1.0], [20.0, 0.0, 0.0]];
        let o = spherical_image(&pts, 28, 360, 3.0, -25.0);
        assert_eq!(o.point_cell[0], (3 * 360 + 180) as u32);
        // Right side (-y) is 90° clockwise from forward: column 270.
        let c1 = o.point_cell[1] as usize % 360;
        assert_eq!(c1, 270);
        // The farther point in the same cell loses it.
        assert_eq!(o.point_cell[2], o.point_cell[0]);
        assert_eq!(o.cell_point[o.point_cell[0] as usize], 0);
    }

    #[test]
    fn rings_are_ranked_from_the_top() {
        // Ring 0 low (driver convention) → flipped.
        let xyz = [[10.0, 0.0, -2.0], [10.0, 0.0, 0.5]];
        assert_eq!(rank_rings(&xyz, &[0, 1]), vec![1, 0]);
        assert_eq!(rank_rings(&xyz, &[1, 0]), vec![1, 0]);
    }

    /// A synthetic laser-by-laser scan: `lasers` turns, each starting at azimuth `start`,
    /// counter-clockwise (KITTI) or clockwise, with `per_turn` points.
    fn laser_ordered(lasers: usize, per_turn: usize, start: f32, ccw: bool) -> Vec<[f32; 3]> {
        let mut v = Vec::new();
        for l in 0..lasers {
            let e = (2.0 - l as f32).to_radians();
            for k in 0..per_turn {
                let a = start + (k as f32 / per_turn as f32) * std::f32::consts::TAU;
                let a = if ccw { a } else { -a };
                v.push([10.0 * a.cos(), 10.0 * a.sin(), 10.0 * e.tan()]);
            }
        }
        v
    }

    #[test]
    fn rings_from_point_order_count_azimuth_wraps() {
        for (start, ccw) in [(0.0, true), (1.0, true), (3.1, false), (0.2, false)] {
            let xyz = laser_ordered(8, 500, start, ccw);
            let r = rings_from_order(&xyz).expect("laser-ordered");
            for (i, &ri) in r.iter().enumerate() {
                assert_eq!(ri as usize, i / 500, "start {start} ccw {ccw} point {i}");
            }
        }
        // Points ordered by azimuth (one turn, lasers interleaved) are not laser-ordered.
        let mut xyz = laser_ordered(8, 500, 0.0, true);
        xyz.sort_by(|a, b| a[1].atan2(a[0]).total_cmp(&b[1].atan2(b[0])));
        assert!(rings_from_order(&xyz).is_none());
    }

    #[test]
    fn sensor_tables_assign_the_nearest_laser() {
        for s in [
            SensorModel::Hdl64e,
            SensorModel::Vlp32c,
            SensorModel::Vlp16,
            SensorModel::Hdl32e,
            SensorModel::Os1_64,
            SensorModel::Os1_128,
        ] {
            let e = s.elevations_deg();
            assert!(e.windows(2).all(|w| w[0] > w[1]), "{} descending", s.name());
            // A point exactly on each laser's elevation gets that laser's row.
            let xyz: Vec<[f32; 3]> = e
                .iter()
                .map(|d| [20.0, 0.0, 20.0 * d.to_radians().tan()])
                .collect();
            let r = rings_from_table(&xyz, &e);
            let want: Vec<u16> = (0..e.len() as u16).collect();
            assert_eq!(r, want, "{}", s.name());
        }
        let e = SensorModel::Hdl64e.elevations_deg();
        assert_eq!(e.len(), 64);
        assert!((e[31] - (2.0 - 31.0 / 3.0)).abs() < 1e-5);
        assert!((e[63] + 24.33).abs() < 1e-4);
    }
}
