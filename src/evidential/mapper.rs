//! Evidential road-grid mapper and road-object detection (paper section 7, after Capellier
//! et al.): per scan, the points' fused masses are projected into a ScanGrid by a histogram of
//! log-commonalities; the conflict with the previous RoadGrid (reprojected by the ego-motion)
//! gives obstacle and displaced-object masses; displaced cells are reset in the RoadGrid,
//! obstacle cells are dilated, clustered (8-connected) and reset in the ScanGrid; the ScanGrid
//! is then fused into the RoadGrid by Dempster's rule.
//!
//! Layout: [`crate::grid::GridSpec`] (schemas/grid.md): row-major, row 0 the front edge
//! (largest x), column 0 the left edge (largest y), the sensor at the centre, so RoadGrids
//! compare cell by cell with the map-derived ground-truth grids. Masses are f32
//! structure-of-arrays; the per-scan histogram accumulates in f64. Single-threaded (the paper's
//! 10 Hz budget is met on one core, see benches/mapper.rs).

use std::io;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::fusion::LogCommonality;
use super::mass::Mass;
use super::odometry::OdometryConfig;
use crate::grid::GridSpec;

/// `[mapper]` section: the road grid and its conflict analysis, defaults from the paper.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MapperConfig {
    /// Grid extent along the sensor's x axis (forward), metres. Default 80.
    pub length_m: f64,
    /// Grid extent along the sensor's y axis (left), metres. Default 50.
    pub width_m: f64,
    /// Cell size, metres. Default 0.2.
    pub resolution_m: f64,
    /// Points below this sensor-frame z are not projected, metres. Default −2.5.
    pub z_min_m: f64,
    /// Points above this sensor-frame z are not projected, metres. Default 0.
    pub z_max_m: f64,
    /// ν: growth of the discount α(z) = min(exp(ν(z + ξ)), 1), 1/m. Default 4.
    pub nu: f64,
    /// ξ: depth below the sensor above which conflict is not discounted (α = 1), metres.
    /// Default 1.5.
    pub xi_m: f64,
    /// Side of the square maximum filter applied to the obstacle map, cells (odd). Default 5.
    pub max_filter_cells: usize,
    /// A cell is an obstacle when m_obs(O) exceeds this. Default 0.5.
    pub obstacle_threshold: f64,
    /// A RoadGrid cell is reset when m_displaced(D) exceeds this. Default 0.5.
    pub displaced_threshold: f64,
    /// Clusters with fewer cells (after the maximum filter) are dropped: not reported, not
    /// reset in the ScanGrid. Default 1 (keep all, as the paper).
    pub min_cluster_cells: usize,
    /// CAN odometry (CTRV EKF) noise.
    pub odometry: OdometryConfig,
}

impl Default for MapperConfig {
    fn default() -> Self {
        MapperConfig {
            length_m: 80.0,
            width_m: 50.0,
            resolution_m: 0.2,
            z_min_m: -2.5,
            z_max_m: 0.0,
            nu: 4.0,
            xi_m: 1.5,
            max_filter_cells: 5,
            obstacle_threshold: 0.5,
            displaced_threshold: 0.5,
            min_cluster_cells: 1,
            odometry: OdometryConfig::default(),
        }
    }
}

impl MapperConfig {
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("length_m", self.length_m),
            ("width_m", self.width_m),
            ("resolution_m", self.resolution_m),
            ("nu", self.nu),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} = {v}, expected a positive number"));
            }
        }
        if !(self.z_min_m.is_finite() && self.z_max_m.is_finite() && self.z_min_m < self.z_max_m) {
            return Err(format!(
                "z_min_m = {}, z_max_m = {}: expected finite metres with z_min_m < z_max_m",
                self.z_min_m, self.z_max_m
            ));
        }
        if !self.xi_m.is_finite() {
            return Err(format!("xi_m = {}, expected finite metres", self.xi_m));
        }
        if self.max_filter_cells.is_multiple_of(2) || self.max_filter_cells > 99 {
            return Err(format!(
                "max_filter_cells = {}, expected an odd number of cells, 1 to 99",
                self.max_filter_cells
            ));
        }
        for (name, v) in [
            ("obstacle_threshold", self.obstacle_threshold),
            ("displaced_threshold", self.displaced_threshold),
        ] {
            if !(0.0..1.0).contains(&v) {
                return Err(format!("{name} = {v}, expected a mass in [0, 1)"));
            }
        }
        if self.min_cluster_cells == 0 {
            return Err("min_cluster_cells = 0, expected at least 1".into());
        }
        let spec = self.spec();
        if spec.rows == 0 || spec.cols == 0 || spec.rows * spec.cols > 100_000_000 {
            return Err(format!(
                "{} × {} cells from {} m × {} m at {} m: expected 1 to 1e8 cells",
                spec.rows, spec.cols, self.length_m, self.width_m, self.resolution_m
            ));
        }
        self.odometry.validate()
    }

    /// Cell counts from the extents, rounded to whole cells (as `[grid]`).
    pub fn spec(&self) -> GridSpec {
        GridSpec {
            rows: (self.length_m / self.resolution_m).round() as usize,
            cols: (self.width_m / self.resolution_m).round() as usize,
            resolution_m: self.resolution_m,
        }
    }
}

/// A point in the sensor frame at the scan's reference time (x forward, y left, z up, m) with its fused mass.
#[derive(Debug, Clone, Copy)]
pub struct GridPoint {
    pub x_m: f32,
    pub y_m: f32,
    pub z_m: f32,
    pub mass: Mass,
}

/// Pose of the new sensor frame expressed in the previous one (what the grid must be moved by):
/// a point q in the new frame is R(dyaw)·q + (dx, dy) in the previous one.
#[derive(Debug, Clone, Copy, Default)]
pub struct EgoMotion {
    pub dx_m: f64,
    pub dy_m: f64,
    pub dyaw_rad: f64,
}

/// The accumulated road grid: masses per cell (f32 structure of arrays, row-major), the points
/// of the last scan in each cell and whether the cell was ever observed.
#[derive(Debug, Clone)]
pub struct RoadGrid {
    pub spec: GridSpec,
    pub road: Vec<f32>,
    pub not_road: Vec<f32>,
    pub omega: Vec<f32>,
    /// Points of the last scan in the cell.
    pub points: Vec<u32>,
    /// 1 if the cell received ≥ 1 point since it entered the grid (carried by the reprojection).
    pub observed: Vec<u8>,
}

impl RoadGrid {
    /// All cells vacuous and unobserved.
    pub fn vacuous(spec: GridSpec) -> RoadGrid {
        let n = spec.rows * spec.cols;
        RoadGrid {
            spec,
            road: vec![0.0; n],
            not_road: vec![0.0; n],
            omega: vec![1.0; n],
            points: vec![0; n],
            observed: vec![0; n],
        }
    }

    pub fn len(&self) -> usize {
        self.road.len()
    }

    pub fn is_empty(&self) -> bool {
        self.road.is_empty()
    }

    /// Mass of cell `i` (row-major index) in f64.
    pub fn mass(&self, i: usize) -> Mass {
        Mass {
            road: f64::from(self.road[i]),
            not_road: f64::from(self.not_road[i]),
            omega: f64::from(self.omega[i]),
        }
    }

    #[inline]
    fn reset(&mut self, i: usize) {
        self.road[i] = 0.0;
        self.not_road[i] = 0.0;
        self.omega[i] = 1.0;
    }
}

/// The grid of one scan: fused point masses per cell (vacuous without points), point counts and
/// mean z of the projected points.
#[derive(Debug, Clone)]
pub struct ScanGrid {
    pub spec: GridSpec,
    pub road: Vec<f32>,
    pub not_road: Vec<f32>,
    pub omega: Vec<f32>,
    pub points: Vec<u32>,
    /// Mean sensor-frame z of the cell's points, metres (0 without points).
    pub mean_z_m: Vec<f32>,
}

impl ScanGrid {
    pub fn vacuous(spec: GridSpec) -> ScanGrid {
        let n = spec.rows * spec.cols;
        ScanGrid {
            spec,
            road: vec![0.0; n],
            not_road: vec![0.0; n],
            omega: vec![1.0; n],
            points: vec![0; n],
            mean_z_m: vec![0.0; n],
        }
    }

    pub fn mass(&self, i: usize) -> Mass {
        Mass {
            road: f64::from(self.road[i]),
            not_road: f64::from(self.not_road[i]),
            omega: f64::from(self.omega[i]),
        }
    }
}

/// Row-major index of the cell holding sensor-frame (x, y), None outside the grid.
#[inline]
pub fn cell_index(spec: &GridSpec, x_m: f64, y_m: f64) -> Option<usize> {
    let r = (0.5 * spec.rows as f64 * spec.resolution_m - x_m) / spec.resolution_m;
    let c = (0.5 * spec.cols as f64 * spec.resolution_m - y_m) / spec.resolution_m;
    // Also rejects NaN.
    if r >= 0.0 && c >= 0.0 && r < spec.rows as f64 && c < spec.cols as f64 {
        Some(r as usize * spec.cols + c as usize)
    } else {
        None
    }
}

/// Where the points of one scan went.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct ProjectionCounts {
    /// Projected into a cell.
    pub used: usize,
    /// z in range but (x, y) outside the grid.
    pub outside: usize,
    /// z outside [z_min_m, z_max_m].
    pub z_rejected: usize,
    /// Non-finite coordinates or a mass that is not a mass (negative, non-finite, zero sum).
    pub invalid: usize,
}

/// Per-cell sums of ln Q(R), ln Q(¬R), ln Q(Ω) over the points of a scan (f64), with point
/// counts and z sums. Q(Ω) = m(Ω), Q(R) = m(R) + m(Ω), Q(¬R) = m(¬R) + m(Ω); Q = 0 gives
/// ln Q = −∞, which the sums carry exactly (exp(−∞) = 0).
#[derive(Debug, Clone)]
pub struct LogCommonalityHistogram {
    pub spec: GridSpec,
    pub ln_q_road: Vec<f64>,
    pub ln_q_not_road: Vec<f64>,
    pub ln_q_omega: Vec<f64>,
    pub points: Vec<u32>,
    pub z_sum_m: Vec<f64>,
    /// Cells with ≥ 1 point, in order of their first point.
    pub touched: Vec<u32>,
}

impl LogCommonalityHistogram {
    pub fn new(spec: GridSpec) -> Self {
        let n = spec.rows * spec.cols;
        LogCommonalityHistogram {
            spec,
            ln_q_road: vec![0.0; n],
            ln_q_not_road: vec![0.0; n],
            ln_q_omega: vec![0.0; n],
            points: vec![0; n],
            z_sum_m: vec![0.0; n],
            touched: Vec::new(),
        }
    }

    /// Back to empty, touching only the cells used.
    pub fn clear(&mut self) {
        for &i in &self.touched {
            let i = i as usize;
            self.ln_q_road[i] = 0.0;
            self.ln_q_not_road[i] = 0.0;
            self.ln_q_omega[i] = 0.0;
            self.points[i] = 0;
            self.z_sum_m[i] = 0.0;
        }
        self.touched.clear();
    }

    /// Add the points with z in [z_min_m, z_max_m] that fall inside the grid. Masses are
    /// normalised on the way.
    pub fn accumulate(
        &mut self,
        points: &[GridPoint],
        z_min_m: f64,
        z_max_m: f64,
    ) -> ProjectionCounts {
        let mut counts = ProjectionCounts::default();
        for p in points {
            let (x, y, z) = (f64::from(p.x_m), f64::from(p.y_m), f64::from(p.z_m));
            let m = p.mass;
            let sum = m.road + m.not_road + m.omega;
            let mass_ok = m.road >= 0.0
                && m.not_road >= 0.0
                && m.omega >= 0.0
                && sum.is_finite()
                && sum > 0.0;
            if !(mass_ok && x.is_finite() && y.is_finite() && z.is_finite()) {
                counts.invalid += 1;
                continue;
            }
            if !(z_min_m..=z_max_m).contains(&z) {
                counts.z_rejected += 1;
                continue;
            }
            let Some(i) = cell_index(&self.spec, x, y) else {
                counts.outside += 1;
                continue;
            };
            counts.used += 1;
            let inv = 1.0 / sum;
            let (r, n, o) = (m.road * inv, m.not_road * inv, m.omega * inv);
            if self.points[i] == 0 {
                self.touched.push(i as u32);
            }
            self.points[i] += 1;
            self.z_sum_m[i] += z;
            self.ln_q_road[i] += (r + o).ln();
            self.ln_q_not_road[i] += (n + o).ln();
            self.ln_q_omega[i] += o.ln();
        }
        counts
    }

    /// Dempster combination of the cell's points (vacuous without points).
    pub fn cell_mass(&self, i: usize) -> Mass {
        let sums = LogCommonality {
            road: self.ln_q_road[i],
            not_road: self.ln_q_not_road[i],
            omega: self.ln_q_omega[i],
        };
        sums.to_mass().0
    }
}

/// Discount α(z) = min(exp(ν(z + ξ)), 1) of the obstacle conflict for a cell of mean z.
#[inline]
pub fn alpha(z_m: f64, nu: f64, xi_m: f64) -> f64 {
    (nu * (z_m + xi_m)).exp().min(1.0)
}

/// (m_obs(O), m_displaced(D)) of a cell: α(z̄)·m_{t−1}(R)·m_t(¬R) and
/// (1 − α(z̄))·m_t(R)·m_{t−1}(¬R).
#[inline]
pub fn conflict_masses(prev: &Mass, cur: &Mass, mean_z_m: f64, nu: f64, xi_m: f64) -> (f64, f64) {
    let a = alpha(mean_z_m, nu, xi_m);
    (
        a * prev.road * cur.not_road,
        (1.0 - a) * cur.road * prev.not_road,
    )
}

/// Binary dilation of `mask` (rows × cols, 0/1) by a `size` × `size` square (the maximum
/// filter; `size` odd), separably with running sums; cells beyond the edges count as 0.
pub fn max_filter(mask: &[u8], rows: usize, cols: usize, size: usize, out: &mut Vec<u8>) {
    let h = size / 2;
    let n = rows * cols;
    out.clear();
    out.resize(n, 0);
    if h == 0 {
        out.copy_from_slice(&mask[..n]);
        return;
    }
    let mut tmp = vec![0u8; n];
    for r in 0..rows {
        let row = &mask[r * cols..(r + 1) * cols];
        let dst = &mut tmp[r * cols..(r + 1) * cols];
        let mut count: u32 = row[..h.min(cols)].iter().map(|&v| u32::from(v)).sum();
        for c in 0..cols {
            if c + h < cols {
                count += u32::from(row[c + h]);
            }
            if c > h {
                count -= u32::from(row[c - h - 1]);
            }
            dst[c] = u8::from(count > 0);
        }
    }
    let mut count = vec![0u32; cols];
    for r in 0..h.min(rows) {
        for (k, v) in count.iter_mut().zip(&tmp[r * cols..(r + 1) * cols]) {
            *k += u32::from(*v);
        }
    }
    for r in 0..rows {
        if r + h < rows {
            for (k, v) in count
                .iter_mut()
                .zip(&tmp[(r + h) * cols..(r + h + 1) * cols])
            {
                *k += u32::from(*v);
            }
        }
        if r > h {
            let old = r - h - 1;
            for (k, v) in count.iter_mut().zip(&tmp[old * cols..(old + 1) * cols]) {
                *k -= u32::from(*v);
            }
        }
        for (o, k) in out[r * cols..(r + 1) * cols].iter_mut().zip(&count) {
            *o = u8::from(*k > 0);
        }
    }
}

fn find(parent: &mut [u32], mut a: u32) -> u32 {
    while parent[a as usize] != a {
        let p = parent[a as usize];
        parent[a as usize] = parent[p as usize];
        a = p;
    }
    a
}

/// 8-connected component labelling of `mask` (rows × cols, non-zero = set) into `labels`:
/// 0 for unset cells, components numbered 1, 2, … in raster order of their first cell.
/// Two passes with union-find. Returns the number of components.
pub fn label_8connected(mask: &[u8], rows: usize, cols: usize, labels: &mut Vec<u32>) -> u32 {
    let n = rows * cols;
    labels.clear();
    labels.resize(n, 0);
    let mut parent: Vec<u32> = vec![0];
    for r in 0..rows {
        for c in 0..cols {
            let i = r * cols + c;
            if mask[i] == 0 {
                continue;
            }
            // Already-visited neighbours: W, NW, N, NE.
            let mut best = 0u32;
            let mut neigh = [0u32; 4];
            if c > 0 {
                neigh[0] = labels[i - 1];
            }
            if r > 0 {
                let up = i - cols;
                if c > 0 {
                    neigh[1] = labels[up - 1];
                }
                neigh[2] = labels[up];
                if c + 1 < cols {
                    neigh[3] = labels[up + 1];
                }
            }
            for &l in &neigh {
                if l != 0 {
                    let root = find(&mut parent, l);
                    best = if best == 0 { root } else { best.min(root) };
                }
            }
            if best == 0 {
                let l = parent.len() as u32;
                parent.push(l);
                labels[i] = l;
            } else {
                for &l in &neigh {
                    if l != 0 {
                        let root = find(&mut parent, l);
                        parent[root as usize] = best;
                    }
                }
                labels[i] = best;
            }
        }
    }
    // Final ids in raster order of each component's first cell.
    let mut final_id = vec![0u32; parent.len()];
    let mut next = 0u32;
    for l in labels.iter_mut() {
        if *l == 0 {
            continue;
        }
        let root = find(&mut parent, *l) as usize;
        if final_id[root] == 0 {
            next += 1;
            final_id[root] = next;
        }
        *l = final_id[root];
    }
    next
}

/// Reproject `prev` into the new sensor frame: each new cell takes the cell of `prev` that
/// holds its centre moved by `motion` (nearest neighbour: masses are copied, never blended, and
/// a shift by whole cells is exact); cells from outside the old grid are vacuous and
/// unobserved. `points` is cleared (it belongs to the scan to come).
pub fn reproject(prev: &RoadGrid, motion: EgoMotion, out: &mut RoadGrid) {
    let spec = prev.spec;
    if out.spec != spec || out.len() != prev.len() {
        *out = RoadGrid::vacuous(spec);
    }
    let (s, c) = motion.dyaw_rad.sin_cos();
    let res = spec.resolution_m;
    let half_l = 0.5 * spec.rows as f64 * res;
    let half_w = 0.5 * spec.cols as f64 * res;
    // In cell units of the old grid: u = (L/2 − x)/res (row), v = (W/2 − y)/res (column).
    // One new column is −res along new y: old (x, y) += res·(sin, −cos).
    let (du, dv) = (-s, c);
    for r in 0..spec.rows {
        let [x0, y0] = spec.cell_centre_sensor(r, 0);
        let px = motion.dx_m + c * x0 - s * y0;
        let py = motion.dy_m + s * x0 + c * y0;
        let mut u = (half_l - px) / res;
        let mut v = (half_w - py) / res;
        let base = r * spec.cols;
        for k in 0..spec.cols {
            let i = base + k;
            if u >= 0.0 && v >= 0.0 && u < spec.rows as f64 && v < spec.cols as f64 {
                let j = u as usize * spec.cols + v as usize;
                out.road[i] = prev.road[j];
                out.not_road[i] = prev.not_road[j];
                out.omega[i] = prev.omega[j];
                out.observed[i] = prev.observed[j];
            } else {
                out.road[i] = 0.0;
                out.not_road[i] = 0.0;
                out.omega[i] = 1.0;
                out.observed[i] = 0;
            }
            out.points[i] = 0;
            u += du;
            v += dv;
        }
    }
}

/// [`reproject`] for a grid whose cell contents sit `prev_offset_m[i]` (sensor-frame metres)
/// off their cell centres: each new cell takes, among the old cell holding its moved centre
/// and that cell's 8 neighbours, the content nearest to it, and `out_offset_m` records where
/// that content now sits. Plain nearest neighbour drops a fraction of a cell at every step
/// (at 30 km/h, 0.83 m = 4.15 cells a scan, the map slips 3 cm a scan behind the world, and
/// in turns the far cells slip sideways); with the offsets the error stays within about half
/// a cell however long the drive.
pub fn reproject_tracked(
    prev: &RoadGrid,
    prev_offset_m: &[[f32; 2]],
    motion: EgoMotion,
    out: &mut RoadGrid,
    out_offset_m: &mut Vec<[f32; 2]>,
) {
    let spec = prev.spec;
    let n = prev.len();
    if out.spec != spec || out.len() != n {
        *out = RoadGrid::vacuous(spec);
    }
    out_offset_m.clear();
    out_offset_m.resize(n, [0.0; 2]);
    let (s, c) = motion.dyaw_rad.sin_cos();
    let res = spec.resolution_m;
    let half_l = 0.5 * spec.rows as f64 * res;
    let half_w = 0.5 * spec.cols as f64 * res;
    let (rows, cols) = (spec.rows as i64, spec.cols as i64);
    let offset = |j: usize| prev_offset_m.get(j).copied().unwrap_or([0.0; 2]);
    let half_res = 0.5 * res;
    for r in 0..spec.rows {
        let [x0, y0] = spec.cell_centre_sensor(r, 0);
        // Moved centre of (r, 0) in the old frame and the step of one column (−res along new y).
        let mut px = motion.dx_m + c * x0 - s * y0;
        let mut py = motion.dy_m + s * x0 + c * y0;
        let (step_x, step_y) = (s * res, -c * res);
        for k in 0..spec.cols {
            let i = r * spec.cols + k;
            let (u, v) = ((half_l - px) / res, (half_w - py) / res);
            let (ur, vc) = (u.floor() as i64, v.floor() as i64);
            let inside = ur >= 0 && vc >= 0 && ur < rows && vc < cols;
            // The holding cell's content if it lies within half a cell of here (most cells),
            // else the nearest content among the 3 × 3 cells around it.
            let mut best: Option<(usize, f64, f64)> = None;
            let mut best_d2 = f64::INFINITY;
            if inside {
                let j = (ur * cols + vc) as usize;
                let [ox, oy] = offset(j);
                // Centre of (ur, vc) minus p is res·(u − ur − ½) along x (likewise y).
                let ex = res * (u - ur as f64 - 0.5) + f64::from(ox);
                let ey = res * (v - vc as f64 - 0.5) + f64::from(oy);
                if ex.abs() <= half_res && ey.abs() <= half_res {
                    best = Some((j, ex, ey));
                    best_d2 = 0.0;
                } else {
                    // Neighbours' offsets are alike: the cell the content displacement points
                    // at usually holds the right content.
                    let (ur1, vc1) = (
                        (u + f64::from(ox) / res).floor() as i64,
                        (v + f64::from(oy) / res).floor() as i64,
                    );
                    if ur1 >= 0 && vc1 >= 0 && ur1 < rows && vc1 < cols {
                        let j1 = (ur1 * cols + vc1) as usize;
                        let [ox1, oy1] = offset(j1);
                        let ex1 = res * (u - ur1 as f64 - 0.5) + f64::from(ox1);
                        let ey1 = res * (v - vc1 as f64 - 0.5) + f64::from(oy1);
                        if ex1.abs() <= half_res && ey1.abs() <= half_res {
                            best = Some((j1, ex1, ey1));
                            best_d2 = 0.0;
                        }
                    }
                }
            }
            if best.is_none() {
                for dr in -1..=1i64 {
                    for dc in -1..=1i64 {
                        let (rr, cc) = (ur + dr, vc + dc);
                        if rr < 0 || cc < 0 || rr >= rows || cc >= cols {
                            continue;
                        }
                        let j = (rr * cols + cc) as usize;
                        let [ox, oy] = offset(j);
                        let ex = res * (u - rr as f64 - 0.5) + f64::from(ox);
                        let ey = res * (v - cc as f64 - 0.5) + f64::from(oy);
                        let d2 = ex * ex + ey * ey;
                        if d2 < best_d2 {
                            best_d2 = d2;
                            best = Some((j, ex, ey));
                        }
                    }
                }
            }
            // Content farther than a cell from here (the old grid's edge) is not taken.
            match best.filter(|_| best_d2 <= res * res) {
                Some((j, ex, ey)) => {
                    out.road[i] = prev.road[j];
                    out.not_road[i] = prev.not_road[j];
                    out.omega[i] = prev.omega[j];
                    out.observed[i] = prev.observed[j];
                    out_offset_m[i] = [(c * ex + s * ey) as f32, (-s * ex + c * ey) as f32];
                }
                None => {
                    out.road[i] = 0.0;
                    out.not_road[i] = 0.0;
                    out.omega[i] = 1.0;
                    out.observed[i] = 0;
                }
            }
            out.points[i] = 0;
            px += step_x;
            py += step_y;
        }
    }
}

/// Dempster's rule in f32 on (R, ¬R, Ω) triples, with the conflict K; total conflict gives the
/// vacuous mass and K = 1, as [`super::combine`].
#[inline]
fn combine_f32(a: [f32; 3], b: [f32; 3]) -> ([f32; 3], f32) {
    let k = a[0] * b[1] + a[1] * b[0];
    let norm = 1.0 - k;
    if norm <= 0.0 {
        return ([0.0, 0.0, 1.0], 1.0);
    }
    let inv = 1.0 / norm;
    (
        [
            (a[0] * b[0] + a[0] * b[2] + a[2] * b[0]) * inv,
            (a[1] * b[1] + a[1] * b[2] + a[2] * b[1]) * inv,
            a[2] * b[2] * inv,
        ],
        k,
    )
}

/// A road obstacle: one cluster of the filtered obstacle map (sensor frame, metres; the extent
/// spans the cells' edges).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GridObject {
    /// Id in the cluster map (1-based).
    pub id: u32,
    pub cells: u32,
    pub centroid_x_m: f64,
    pub centroid_y_m: f64,
    pub min_x_m: f64,
    pub max_x_m: f64,
    pub min_y_m: f64,
    pub max_y_m: f64,
    /// Mean m_obs(O) over the cluster's cells (the filter's added cells count with their own,
    /// usually 0).
    pub mean_m_obs: f64,
}

/// What one [`Mapper::step`] did.
#[derive(Debug, Clone, Default, Serialize)]
pub struct StepReport {
    pub objects: Vec<GridObject>,
    /// Points projected into a cell.
    pub points_used: usize,
    /// Points with z in range outside the grid's extent.
    pub points_outside: usize,
    /// Points with z outside [z_min_m, z_max_m].
    pub points_z_rejected: usize,
    /// Points with non-finite coordinates or an invalid mass.
    pub points_invalid: usize,
    /// Cells that received ≥ 1 point.
    pub scan_cells: usize,
    /// Cells with m_obs(O) above the threshold (before the maximum filter).
    pub obstacle_cells: usize,
    /// Cells of the kept clusters (after the maximum filter).
    pub cluster_cells: usize,
    /// RoadGrid cells reset because m_displaced(D) was above the threshold.
    pub displaced_cells: usize,
    /// Mean Dempster conflict K of the fusion over the scan cells outside clusters (0 when none).
    pub conflict_mean: f64,
}

/// The mapper's state across scans.
pub struct Mapper {
    cfg: MapperConfig,
    spec: GridSpec,
    road: RoadGrid,
    spare: RoadGrid,
    scan: ScanGrid,
    hist: LogCommonalityHistogram,
    m_obs: Vec<f32>,
    obs: Vec<u8>,
    dilated: Vec<u8>,
    clusters: Vec<u32>,
    /// Scan cells touched last step (to reset the ScanGrid sparsely).
    last_touched: Vec<u32>,
    /// Where each RoadGrid cell's content sits off its centre (see [`reproject_tracked`]).
    offset_m: Vec<[f32; 2]>,
    spare_offset_m: Vec<[f32; 2]>,
}

impl Mapper {
    /// An empty (vacuous, unobserved) RoadGrid. `cfg` is expected validated.
    pub fn new(cfg: &MapperConfig) -> Mapper {
        let spec = cfg.spec();
        let n = spec.rows * spec.cols;
        Mapper {
            cfg: *cfg,
            spec,
            road: RoadGrid::vacuous(spec),
            spare: RoadGrid::vacuous(spec),
            scan: ScanGrid::vacuous(spec),
            hist: LogCommonalityHistogram::new(spec),
            m_obs: vec![0.0; n],
            obs: vec![0; n],
            dilated: vec![0; n],
            clusters: vec![0; n],
            last_touched: Vec::new(),
            offset_m: vec![[0.0; 2]; n],
            spare_offset_m: Vec::with_capacity(n),
        }
    }

    /// One scan: reproject RoadGrid(t−1) by `motion`, ScanGrid from `points`, conflicts, moved-object removal,
    /// ObsMap → max filter → 8-connected labelling → clusters, fusion into RoadGrid(t).
    pub fn step(&mut self, points: &[GridPoint], motion: EgoMotion) -> StepReport {
        let cfg = self.cfg;
        let spec = self.spec;
        // RoadGrid(t−1) in the new frame.
        reproject_tracked(
            &self.road,
            &self.offset_m,
            motion,
            &mut self.spare,
            &mut self.spare_offset_m,
        );
        std::mem::swap(&mut self.road, &mut self.spare);
        std::mem::swap(&mut self.offset_m, &mut self.spare_offset_m);

        // ScanGrid(t): reset last scan's cells, histogram the new points.
        for &i in &self.last_touched {
            let i = i as usize;
            self.scan.road[i] = 0.0;
            self.scan.not_road[i] = 0.0;
            self.scan.omega[i] = 1.0;
            self.scan.points[i] = 0;
            self.scan.mean_z_m[i] = 0.0;
            self.m_obs[i] = 0.0;
            self.obs[i] = 0;
        }
        self.hist.clear();
        let counts = self.hist.accumulate(points, cfg.z_min_m, cfg.z_max_m);
        let mut report = StepReport {
            points_used: counts.used,
            points_outside: counts.outside,
            points_z_rejected: counts.z_rejected,
            points_invalid: counts.invalid,
            scan_cells: self.hist.touched.len(),
            ..StepReport::default()
        };

        // Per scan cell: masses, conflicts, moved-object removal, obstacle map.
        for &t in &self.hist.touched {
            let i = t as usize;
            let m = self.hist.cell_mass(i);
            let n = self.hist.points[i];
            let mean_z = self.hist.z_sum_m[i] / f64::from(n);
            self.scan.road[i] = m.road as f32;
            self.scan.not_road[i] = m.not_road as f32;
            self.scan.omega[i] = m.omega as f32;
            self.scan.points[i] = n;
            self.scan.mean_z_m[i] = mean_z as f32;
            self.road.points[i] = n;
            self.road.observed[i] = 1;
            let (m_obs, m_disp) = conflict_masses(&self.road.mass(i), &m, mean_z, cfg.nu, cfg.xi_m);
            if m_disp > cfg.displaced_threshold {
                self.road.reset(i);
                report.displaced_cells += 1;
            }
            self.m_obs[i] = m_obs as f32;
            if m_obs > cfg.obstacle_threshold {
                self.obs[i] = 1;
                report.obstacle_cells += 1;
            }
        }

        // Clusters of the dilated obstacle map.
        if report.obstacle_cells > 0 {
            max_filter(
                &self.obs,
                spec.rows,
                spec.cols,
                cfg.max_filter_cells,
                &mut self.dilated,
            );
            let n = label_8connected(&self.dilated, spec.rows, spec.cols, &mut self.clusters);
            report.objects = self.cluster_objects(n);
            report.cluster_cells = report.objects.iter().map(|o| o.cells as usize).sum();
            // Cluster cells are vacuous in the ScanGrid (only scan cells can be non-vacuous).
            for &t in &self.hist.touched {
                let i = t as usize;
                if self.clusters[i] != 0 {
                    self.scan.road[i] = 0.0;
                    self.scan.not_road[i] = 0.0;
                    self.scan.omega[i] = 1.0;
                }
            }
        } else if self.clusters.iter().any(|&c| c != 0) {
            self.clusters.iter_mut().for_each(|c| *c = 0);
        }

        // RoadGrid(t) = RoadGrid(t−1) ⊕ ScanGrid(t).
        let (mut k_sum, mut k_n) = (0.0f64, 0usize);
        for &t in &self.hist.touched {
            let i = t as usize;
            if self.clusters[i] != 0 {
                continue;
            }
            let a = [self.road.road[i], self.road.not_road[i], self.road.omega[i]];
            let b = [self.scan.road[i], self.scan.not_road[i], self.scan.omega[i]];
            let (m, k) = combine_f32(a, b);
            self.road.road[i] = m[0];
            self.road.not_road[i] = m[1];
            self.road.omega[i] = m[2];
            k_sum += f64::from(k);
            k_n += 1;
        }
        report.conflict_mean = if k_n > 0 { k_sum / k_n as f64 } else { 0.0 };
        self.last_touched.clear();
        self.last_touched.extend_from_slice(&self.hist.touched);
        report
    }

    /// Objects of the `n` labelled clusters; clusters under `min_cluster_cells` are removed
    /// from the cluster map and the remaining ones renumbered 1, 2, … in raster order.
    fn cluster_objects(&mut self, n: u32) -> Vec<GridObject> {
        struct Acc {
            cells: u32,
            sx: f64,
            sy: f64,
            min_r: usize,
            max_r: usize,
            min_c: usize,
            max_c: usize,
            m_obs: f64,
        }
        let spec = self.spec;
        let mut acc: Vec<Acc> = (0..n)
            .map(|_| Acc {
                cells: 0,
                sx: 0.0,
                sy: 0.0,
                min_r: usize::MAX,
                max_r: 0,
                min_c: usize::MAX,
                max_c: 0,
                m_obs: 0.0,
            })
            .collect();
        for (i, &id) in self.clusters.iter().enumerate() {
            if id == 0 {
                continue;
            }
            let (r, c) = (i / spec.cols, i % spec.cols);
            let [x, y] = spec.cell_centre_sensor(r, c);
            let a = &mut acc[id as usize - 1];
            a.cells += 1;
            a.sx += x;
            a.sy += y;
            a.min_r = a.min_r.min(r);
            a.max_r = a.max_r.max(r);
            a.min_c = a.min_c.min(c);
            a.max_c = a.max_c.max(c);
            a.m_obs += f64::from(self.m_obs[i]);
        }
        let mut remap = vec![0u32; n as usize + 1];
        let mut objects = Vec::new();
        let half = 0.5 * spec.resolution_m;
        for (k, a) in acc.iter().enumerate() {
            if (a.cells as usize) < self.cfg.min_cluster_cells {
                continue;
            }
            let id = objects.len() as u32 + 1;
            remap[k + 1] = id;
            // Row 0 is the largest x, column 0 the largest y.
            let [x_hi, y_hi] = spec.cell_centre_sensor(a.min_r, a.min_c);
            let [x_lo, y_lo] = spec.cell_centre_sensor(a.max_r, a.max_c);
            let cells = f64::from(a.cells);
            objects.push(GridObject {
                id,
                cells: a.cells,
                centroid_x_m: a.sx / cells,
                centroid_y_m: a.sy / cells,
                min_x_m: x_lo - half,
                max_x_m: x_hi + half,
                min_y_m: y_lo - half,
                max_y_m: y_hi + half,
                mean_m_obs: a.m_obs / cells,
            });
        }
        if objects.len() != n as usize {
            for c in self.clusters.iter_mut() {
                *c = remap[*c as usize];
            }
        }
        objects
    }

    pub fn road_grid(&self) -> &RoadGrid {
        &self.road
    }

    /// Last ScanGrid (after object cells were reset).
    pub fn scan_grid(&self) -> &ScanGrid {
        &self.scan
    }

    /// Row-major, 0 = no cluster.
    pub fn cluster_map(&self) -> &[u32] {
        &self.clusters
    }
}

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
fn cluster_rgb(id: u32) -> [u8; 3] {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evidential::combine;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn mass(r: f64, n: f64) -> Mass {
        Mass {
            road: r,
            not_road: n,
            omega: 1.0 - r - n,
        }
    }

    fn random_mass(rng: &mut ChaCha8Rng) -> Mass {
        // Uniform on the simplex.
        let (a, b): (f64, f64) = (rng.random(), rng.random());
        let (lo, hi) = if a < b { (a, b) } else { (b, a) };
        Mass {
            road: lo,
            not_road: hi - lo,
            omega: 1.0 - hi,
        }
    }

    fn small_spec() -> GridSpec {
        GridSpec {
            rows: 20,
            cols: 30,
            resolution_m: 0.5,
        }
    }

    fn close(a: f64, b: f64, rel: f64) -> bool {
        (a - b).abs() <= rel * a.abs().max(b.abs()).max(1e-3)
    }

    #[test]
    fn log_commonality_histogram_equals_folding_dempster_over_each_cell() {
        let spec = small_spec();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut points = Vec::new();
        for _ in 0..3000 {
            let x = rng.random_range(-4.99..4.99f32);
            let y = rng.random_range(-7.49..7.49f32);
            points.push(GridPoint {
                x_m: x,
                y_m: y,
                z_m: rng.random_range(-2.4..-0.1),
                mass: random_mass(&mut rng),
            });
        }
        let mut hist = LogCommonalityHistogram::new(spec);
        let counts = hist.accumulate(&points, -2.5, 0.0);
        assert_eq!(counts.used, 3000);
        // Oracle: fold `combine` over the points of each cell, found by brute force.
        let mut checked = 0;
        for r in 0..spec.rows {
            for c in 0..spec.cols {
                let [cx, cy] = spec.cell_centre_sensor(r, c);
                let mut fold = Mass::VACUOUS;
                let mut n = 0u32;
                let mut z = 0.0;
                for p in &points {
                    let (x, y) = (f64::from(p.x_m), f64::from(p.y_m));
                    if (x - cx).abs() < 0.25 && (y - cy).abs() < 0.25 {
                        fold = combine(&fold, &p.mass).0;
                        n += 1;
                        z += f64::from(p.z_m);
                    }
                }
                let i = r * spec.cols + c;
                assert_eq!(hist.points[i], n);
                let got = hist.cell_mass(i);
                for (g, w) in [
                    (got.road, fold.road),
                    (got.not_road, fold.not_road),
                    (got.omega, fold.omega),
                ] {
                    assert!(
                        close(g, w, 1e-9),
                        "cell {r},{c} ({n} pts): {got:?} vs {fold:?}"
                    );
                }
                if n > 0 {
                    assert!((hist.z_sum_m[i] - z).abs() < 1e-9);
                    checked += 1;
                }
            }
        }
        assert!(checked > 200, "{checked} cells");
    }

    #[test]
    fn zero_omega_points_and_vacuous_cells() {
        let spec = small_spec();
        let mut hist = LogCommonalityHistogram::new(spec);
        let p = |m: Mass| GridPoint {
            x_m: 0.1,
            y_m: 0.1,
            z_m: -1.0,
            mass: m,
        };
        // m(Ω) = 0 on one point: ln Q(Ω) = −∞, the cell keeps no ignorance.
        let pts = [p(mass(0.6, 0.4)), p(mass(0.5, 0.2)), p(mass(0.1, 0.3))];
        hist.accumulate(&pts, -2.5, 0.0);
        let i = cell_index(&spec, 0.1, 0.1).unwrap();
        let fold = pts
            .iter()
            .fold(Mass::VACUOUS, |acc, q| combine(&acc, &q.mass).0);
        let got = hist.cell_mass(i);
        assert_eq!(got.omega, 0.0);
        assert!(close(got.road, fold.road, 1e-12) && close(got.not_road, fold.not_road, 1e-12));
        // Total conflict (m(R) = 1 then m(¬R) = 1): vacuous, as `combine`.
        hist.clear();
        hist.accumulate(&[p(mass(1.0, 0.0)), p(mass(0.0, 1.0))], -2.5, 0.0);
        assert_eq!(hist.cell_mass(i), Mass::VACUOUS);
        // Cells without points are vacuous; 400 points of m(Ω) = 0.3 do not underflow.
        hist.clear();
        assert_eq!(hist.cell_mass(i), Mass::VACUOUS);
        let many = vec![p(mass(0.7, 0.0)); 400];
        hist.accumulate(&many, -2.5, 0.0);
        let m = hist.cell_mass(i);
        assert!(m.road > 0.999_999 && m.omega >= 0.0 && m.omega < 1e-100);
        // Points outside z, outside the grid, or invalid are counted, not used.
        hist.clear();
        let bad = [
            GridPoint {
                z_m: 0.5,
                ..p(mass(0.5, 0.1))
            },
            GridPoint {
                z_m: -2.6,
                ..p(mass(0.5, 0.1))
            },
            GridPoint {
                x_m: 5.01,
                ..p(mass(0.5, 0.1))
            }, // beyond the front edge, L/2 = 5 m
            GridPoint {
                y_m: f32::NAN,
                ..p(mass(0.5, 0.1))
            },
            p(Mass {
                road: -0.1,
                not_road: 0.6,
                omega: 0.5,
            }),
            GridPoint {
                x_m: 4.99,
                y_m: -7.49,
                ..p(mass(0.5, 0.1))
            },
        ];
        let counts = hist.accumulate(&bad, -2.5, 0.0);
        assert_eq!(
            counts,
            ProjectionCounts {
                used: 1,
                outside: 1,
                z_rejected: 2,
                invalid: 2
            }
        );
        assert_eq!(hist.touched, vec![(spec.cols - 1) as u32]); // row 0, last column
    }

    #[test]
    fn conflict_masses_match_hand_computed_values() {
        // ν = 4, ξ = 1.5: α(−2) = e^(−2), α(−1.5) = 1, α(−1) = 1 (capped).
        assert!((alpha(-2.0, 4.0, 1.5) - (-2.0f64).exp()).abs() < 1e-15);
        assert_eq!(alpha(-1.5, 4.0, 1.5), 1.0);
        assert_eq!(alpha(-1.0, 4.0, 1.5), 1.0);
        let prev = mass(0.8, 0.1);
        let cur = mass(0.2, 0.7);
        let (o, d) = conflict_masses(&prev, &cur, -2.0, 4.0, 1.5);
        let a = (-2.0f64).exp();
        assert!((o - a * 0.8 * 0.7).abs() < 1e-15);
        assert!((d - (1.0 - a) * 0.2 * 0.1).abs() < 1e-15);
        // Obstacle above the ξ plane: no discount, m_obs = 0.8·0.7 = 0.56, no displacement.
        assert_eq!(
            conflict_masses(&prev, &cur, -1.0, 4.0, 1.5),
            (0.8 * 0.7, 0.0)
        );
    }

    fn flood_fill(mask: &[u8], rows: usize, cols: usize) -> Vec<u32> {
        let mut out = vec![0u32; rows * cols];
        let mut next = 0;
        for start in 0..rows * cols {
            if mask[start] == 0 || out[start] != 0 {
                continue;
            }
            next += 1;
            let mut stack = vec![start];
            out[start] = next;
            while let Some(i) = stack.pop() {
                let (r, c) = ((i / cols) as i64, (i % cols) as i64);
                for dr in -1..=1 {
                    for dc in -1..=1 {
                        let (rr, cc) = (r + dr, c + dc);
                        if rr < 0 || cc < 0 || rr >= rows as i64 || cc >= cols as i64 {
                            continue;
                        }
                        let j = rr as usize * cols + cc as usize;
                        if mask[j] != 0 && out[j] == 0 {
                            out[j] = next;
                            stack.push(j);
                        }
                    }
                }
            }
        }
        out
    }

    #[test]
    fn labelling_equals_brute_force_flood_fill_on_random_grids() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut labels = Vec::new();
        for trial in 0..300 {
            let rows = rng.random_range(1..40);
            let cols = rng.random_range(1..40);
            let p = rng.random_range(0.05..0.7);
            let mask: Vec<u8> = (0..rows * cols)
                .map(|_| u8::from(rng.random_bool(p)))
                .collect();
            let n = label_8connected(&mask, rows, cols, &mut labels);
            let want = flood_fill(&mask, rows, cols);
            assert_eq!(labels, want, "trial {trial}: {rows}×{cols}");
            assert_eq!(n, want.iter().copied().max().unwrap_or(0));
        }
        // A U shape joins at the bottom; diagonal touch connects (8-connectivity).
        let mask = [1, 0, 1, 1, 0, 1, 1, 1, 1, 0, 0, 0, 0, 0, 0, 1];
        // Rows 1011 / 0111 / 1000 / 0001: the first three rows join diagonally, (3, 3) is alone.
        assert_eq!(label_8connected(&mask, 4, 4, &mut labels), 2);
        assert_eq!((labels[0], labels[8], labels[15]), (1, 1, 2));
        let diag = [1, 0, 0, 1];
        assert_eq!(label_8connected(&diag, 2, 2, &mut labels), 1);
    }

    #[test]
    fn max_filter_equals_brute_force_dilation() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut out = Vec::new();
        for _ in 0..100 {
            let rows = rng.random_range(1..30);
            let cols = rng.random_range(1..30);
            let size = [1, 3, 5, 7][rng.random_range(0..4)];
            let mask: Vec<u8> = (0..rows * cols)
                .map(|_| u8::from(rng.random_bool(0.03)))
                .collect();
            max_filter(&mask, rows, cols, size, &mut out);
            let h = (size / 2) as i64;
            for r in 0..rows as i64 {
                for c in 0..cols as i64 {
                    let mut any = 0u8;
                    for rr in (r - h).max(0)..=(r + h).min(rows as i64 - 1) {
                        for cc in (c - h).max(0)..=(c + h).min(cols as i64 - 1) {
                            any |= mask[rr as usize * cols + cc as usize];
                        }
                    }
                    assert_eq!(
                        out[r as usize * cols + c as usize],
                        any,
                        "{size} at {r},{c}"
                    );
                }
            }
        }
    }

    fn random_grid(spec: GridSpec, rng: &mut ChaCha8Rng) -> RoadGrid {
        let mut g = RoadGrid::vacuous(spec);
        for i in 0..g.len() {
            let m = random_mass(rng);
            g.road[i] = m.road as f32;
            g.not_road[i] = m.not_road as f32;
            g.omega[i] = m.omega as f32;
            g.observed[i] = u8::from(rng.random_bool(0.5));
            g.points[i] = 3;
        }
        g
    }

    #[test]
    fn reprojection_by_whole_cells_shifts_exactly() {
        let spec = small_spec();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let prev = random_grid(spec, &mut rng);
        let mut out = RoadGrid::vacuous(spec);
        // Forward 3 cells (1.5 m) and left 2 cells (1 m): new cell (r, c) is old (r − 3, c − 2).
        reproject(
            &prev,
            EgoMotion {
                dx_m: 1.5,
                dy_m: 1.0,
                dyaw_rad: 0.0,
            },
            &mut out,
        );
        for r in 0..spec.rows {
            for c in 0..spec.cols {
                let i = r * spec.cols + c;
                assert_eq!(out.points[i], 0);
                if r >= 3 && c >= 2 {
                    let j = (r - 3) * spec.cols + c - 2;
                    assert_eq!(
                        (out.road[i], out.not_road[i], out.omega[i], out.observed[i]),
                        (
                            prev.road[j],
                            prev.not_road[j],
                            prev.omega[j],
                            prev.observed[j]
                        )
                    );
                } else {
                    assert_eq!((out.road[i], out.omega[i], out.observed[i]), (0.0, 1.0, 0));
                }
            }
        }
    }

    #[test]
    fn reprojection_equals_a_brute_force_transform_of_cell_centres() {
        let spec = small_spec();
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let prev = random_grid(spec, &mut rng);
        let mut out = RoadGrid::vacuous(spec);
        for _ in 0..20 {
            let m = EgoMotion {
                dx_m: rng.random_range(-3.0..3.0),
                dy_m: rng.random_range(-2.0..2.0),
                dyaw_rad: rng.random_range(-0.8..0.8),
            };
            reproject(&prev, m, &mut out);
            let (s, c) = m.dyaw_rad.sin_cos();
            let mut mismatches = 0;
            for r in 0..spec.rows {
                for k in 0..spec.cols {
                    let [x, y] = spec.cell_centre_sensor(r, k);
                    let (px, py) = (m.dx_m + c * x - s * y, m.dy_m + s * x + c * y);
                    // Nearest old cell centre by search over all cells (within half a cell).
                    let mut want = None;
                    for j in 0..prev.len() {
                        let [qx, qy] = spec.cell_centre_sensor(j / spec.cols, j % spec.cols);
                        if (px - qx).abs() <= 0.25 && (py - qy).abs() <= 0.25 {
                            want = Some(j);
                            break;
                        }
                    }
                    let i = r * spec.cols + k;
                    match want {
                        Some(j) => {
                            if out.road[i] != prev.road[j] || out.omega[i] != prev.omega[j] {
                                mismatches += 1; // only on a cell edge (ties)
                            }
                        }
                        None => {
                            if out.omega[i] != 1.0 || out.observed[i] != 0 {
                                mismatches += 1;
                            }
                        }
                    }
                }
            }
            assert!(mismatches <= 2, "{m:?}: {mismatches} cells differ");
        }
    }

    #[test]
    fn tracked_reprojection_does_not_drift_over_many_fractional_steps() {
        let spec = GridSpec {
            rows: 400,
            cols: 50,
            resolution_m: 0.2,
        };
        let mut grid = RoadGrid::vacuous(spec);
        let mark = 10 * spec.cols + 20; // centre (37.9, 0.9)
        grid.road[mark] = 1.0;
        grid.omega[mark] = 0.0;
        let [mut x, y] = spec.cell_centre_sensor(10, 20);
        let motion = EgoMotion {
            dx_m: 0.83,
            dy_m: 0.0,
            dyaw_rad: 0.0,
        };
        let (mut plain, mut out) = (grid.clone(), RoadGrid::vacuous(spec));
        let (mut off, mut off_out) = (vec![[0.0f32; 2]; grid.len()], Vec::new());
        for _ in 0..60 {
            reproject_tracked(&grid, &off, motion, &mut out, &mut off_out);
            std::mem::swap(&mut grid, &mut out);
            std::mem::swap(&mut off, &mut off_out);
            reproject(&plain, motion, &mut out);
            std::mem::swap(&mut plain, &mut out);
            x -= 0.83;
        }
        // The world point is now at x = 37.9 − 49.8 = −11.9 m.
        let found = |g: &RoadGrid| {
            let i = g.road.iter().position(|&r| r == 1.0).unwrap();
            spec.cell_centre_sensor(i / spec.cols, i % spec.cols)
        };
        let [gx, gy] = found(&grid);
        assert!(
            (gx - x).abs() <= 0.1 + 1e-9 && (gy - y).abs() < 1e-9,
            "{gx} vs {x}"
        );
        let i = grid.road.iter().position(|&r| r == 1.0).unwrap();
        assert!(
            (f64::from(off[i][0]) - (x - gx)).abs() < 1e-5,
            "{:?}",
            off[i]
        );
        // Plain nearest neighbour slips 3 cm a step: 1.8 m behind after 60 steps.
        let [px, _] = found(&plain);
        assert!((px - x - 1.8).abs() < 0.11, "{px} vs {x}");
    }

    #[test]
    fn tracked_reprojection_follows_a_turn() {
        let spec = GridSpec {
            rows: 200,
            cols: 200,
            resolution_m: 0.2,
        };
        let motion = EgoMotion {
            dx_m: 0.37,
            dy_m: 0.02,
            dyaw_rad: 0.023,
        };
        let (s, c) = motion.dyaw_rad.sin_cos();
        for (r0, c0) in [(30usize, 40usize), (100, 20), (170, 150)] {
            let mut grid = RoadGrid::vacuous(spec);
            let mut plain = RoadGrid::vacuous(spec);
            // A 3 × 3 block (single cells can be dropped or doubled by any nearest-neighbour
            // resampling under rotation); its centroid is compared with the world point.
            for g in [&mut grid, &mut plain] {
                for i in [r0 - 1, r0, r0 + 1] {
                    for j in [c0 - 1, c0, c0 + 1] {
                        g.road[i * spec.cols + j] = 1.0;
                        g.omega[i * spec.cols + j] = 0.0;
                    }
                }
            }
            let mut q = spec.cell_centre_sensor(r0, c0);
            let (mut off, mut off_out, mut out) = (
                vec![[0.0f32; 2]; grid.len()],
                Vec::new(),
                RoadGrid::vacuous(spec),
            );
            let (mut worst, mut worst_plain) = (0.0f64, 0.0f64);
            for _ in 0..40 {
                reproject_tracked(&grid, &off, motion, &mut out, &mut off_out);
                std::mem::swap(&mut grid, &mut out);
                std::mem::swap(&mut off, &mut off_out);
                reproject(&plain, motion, &mut out);
                std::mem::swap(&mut plain, &mut out);
                // Where the world point now is: Rᵀ (q − t).
                let (dx, dy) = (q[0] - motion.dx_m, q[1] - motion.dy_m);
                q = [c * dx + s * dy, -s * dx + c * dy];
                if q[0].abs() > 19.0 || q[1].abs() > 19.0 {
                    break;
                }
                let at = |g: &RoadGrid| {
                    let (mut n, mut sx, mut sy) = (0.0, 0.0, 0.0);
                    for i in (0..g.len()).filter(|&i| g.road[i] == 1.0) {
                        let [x, y] = spec.cell_centre_sensor(i / spec.cols, i % spec.cols);
                        n += 1.0;
                        sx += x;
                        sy += y;
                    }
                    assert!(n > 0.0, "block lost at {q:?}");
                    ((sx / n - q[0]).powi(2) + (sy / n - q[1]).powi(2)).sqrt()
                };
                worst = worst.max(at(&grid));
                worst_plain = worst_plain.max(at(&plain));
            }
            // Within a cell all along, where plain nearest neighbour drifts away.
            eprintln!("({r0}, {c0}): tracked {worst:.3} m, plain {worst_plain:.3} m");
            assert!(worst <= 0.2, "({r0}, {c0}): tracked off by {worst} m");
            assert!(
                worst_plain > 2.0 * worst,
                "({r0}, {c0}): plain {worst_plain} m"
            );
        }
    }

    #[test]
    fn combine_f32_matches_combine() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        for _ in 0..1000 {
            let (a, b) = (random_mass(&mut rng), random_mass(&mut rng));
            let (m, k) = combine(&a, &b);
            let f = |m: &Mass| [m.road as f32, m.not_road as f32, m.omega as f32];
            let (g, kg) = combine_f32(f(&a), f(&b));
            assert!((f64::from(kg) - k).abs() < 1e-6);
            let tol = 1e-5 / (1.0 - k).max(1e-3);
            assert!((f64::from(g[0]) - m.road).abs() < tol, "{a:?} {b:?}");
            assert!((f64::from(g[1]) - m.not_road).abs() < tol);
            assert!((f64::from(g[2]) - m.omega).abs() < tol);
        }
    }

    fn pt(x: f32, y: f32, z: f32, m: Mass) -> GridPoint {
        GridPoint {
            x_m: x,
            y_m: y,
            z_m: z,
            mass: m,
        }
    }

    #[test]
    fn step_detects_an_obstacle_on_known_road_and_keeps_the_road() {
        let cfg = MapperConfig {
            length_m: 20.0,
            width_m: 10.0,
            ..MapperConfig::default()
        };
        let spec = cfg.spec();
        let mut mapper = Mapper::new(&cfg);
        let road = mass(0.7, 0.0);
        let ground: Vec<GridPoint> = (0..spec.rows * spec.cols)
            .flat_map(|i| {
                let [x, y] = spec.cell_centre_sensor(i / spec.cols, i % spec.cols);
                [pt(x as f32, y as f32, -1.9, road); 2]
            })
            .collect();
        // Scan 1: all road (two points per cell: m(R) = 1 − 0.3² = 0.91), nothing to detect.
        let r1 = mapper.step(&ground, EgoMotion::default());
        assert_eq!(
            (r1.points_used, r1.obstacle_cells, r1.objects.len()),
            (ground.len(), 0, 0)
        );
        let i = 26 * spec.cols + 24; // centre of the obstacle below, (4.7, 0.1)
        assert!((mapper.road_grid().road[i] - 0.91).abs() < 1e-6);
        assert_eq!(mapper.road_grid().observed[i], 1);
        // Scan 2: an obstacle on cells rows 24..29 × cols 22..27, 0.8 m above the ground: the
        // cells conflict (m_obs = 1·0.91·0.91 > 0.5), form one cluster after the 5 × 5 filter
        // (rows 22..=30, cols 20..=28), and the road under it keeps its previous mass.
        let block =
            |k: usize| (24..29).contains(&(k / spec.cols)) && (22..27).contains(&(k % spec.cols));
        let obstacle = mass(0.0, 0.7);
        let mut scan2 = Vec::new();
        for k in 0..spec.rows * spec.cols {
            let [x, y] = spec.cell_centre_sensor(k / spec.cols, k % spec.cols);
            let p = if block(k) {
                pt(x as f32, y as f32, -1.1, obstacle)
            } else {
                pt(x as f32, y as f32, -1.9, road)
            };
            scan2.extend([p; 2]);
        }
        let r2 = mapper.step(&scan2, EgoMotion::default());
        assert_eq!(r2.obstacle_cells, 25, "{r2:?}");
        assert_eq!(r2.objects.len(), 1);
        let o = &r2.objects[0];
        assert_eq!((o.id, o.cells), (1, 81)); // 5 × 5 dilated by ±2 cells
                                              // Edges: x = 10 − 0.2·22 = 5.6 down to 10 − 0.2·31 = 3.8; y = 5 − 0.2·20 = 1.0 to −0.8.
        assert!(
            (o.max_x_m - 5.6).abs() < 1e-9 && (o.min_x_m - 3.8).abs() < 1e-9,
            "{o:?}"
        );
        assert!(
            (o.max_y_m - 1.0).abs() < 1e-9 && (o.min_y_m + 0.8).abs() < 1e-9,
            "{o:?}"
        );
        assert!((o.centroid_x_m - 4.7).abs() < 1e-9 && (o.centroid_y_m - 0.1).abs() < 1e-9);
        assert!(
            (o.mean_m_obs - 25.0 * 0.91 * 0.91 / 81.0).abs() < 1e-5,
            "{o:?}"
        );
        assert!((r2.conflict_mean).abs() < 1e-12); // road on road elsewhere
        let g = mapper.road_grid();
        let m = g.mass(i);
        // Unchanged by the obstacle's evidence.
        assert!((m.road - 0.91).abs() < 1e-6 && m.not_road == 0.0, "{m:?}");
        assert_eq!(mapper.cluster_map()[i], 1);
        assert_eq!(mapper.scan_grid().omega[i], 1.0);
        assert_eq!(g.points[i], 2);
        // Elsewhere road accumulated: 0.91 ⊕ 0.91 → 1 − 0.09².
        let j = cell_index(&spec, -5.1, 3.1).unwrap();
        assert!((g.road[j] - (1.0 - 0.0081)).abs() < 1e-6);
        assert_eq!(mapper.cluster_map()[j], 0);
        // Scan 3, same obstacle: still detected (the RoadGrid kept its road).
        let r3 = mapper.step(&scan2, EgoMotion::default());
        assert_eq!((r3.obstacle_cells, r3.objects.len()), (25, 1));
    }

    #[test]
    fn step_resets_a_cell_vacated_by_a_parked_car() {
        let cfg = MapperConfig {
            length_m: 10.0,
            width_m: 10.0,
            ..MapperConfig::default()
        };
        let spec = cfg.spec();
        let mut mapper = Mapper::new(&cfg);
        let i = cell_index(&spec, 2.1, 2.1).unwrap();
        let [x, y] = spec.cell_centre_sensor(i / spec.cols, i % spec.cols);
        let (x, y) = (x as f32, y as f32);
        // A car seen from the start: ground-level ¬R evidence accumulates (no prior road).
        for _ in 0..3 {
            mapper.step(&[pt(x, y, -1.9, mass(0.0, 0.7))], EgoMotion::default());
        }
        let before = mapper.road_grid().mass(i);
        assert!(before.not_road > 0.97, "{before:?}");
        // It leaves: road points at z = −1.9 (α = e^(−1.6)), m_displaced = (1 − α)·0.91·m(¬R) > 0.5.
        let r = mapper.step(&[pt(x, y, -1.9, mass(0.7, 0.0)); 2], EgoMotion::default());
        assert_eq!(r.displaced_cells, 1);
        assert_eq!(r.objects.len(), 0);
        let after = mapper.road_grid().mass(i);
        // Reset to vacuous, then fused with this scan only.
        assert!(
            (after.road - 0.91).abs() < 1e-6 && after.not_road == 0.0,
            "{after:?}"
        );
    }

    #[test]
    fn min_cluster_cells_drops_small_clusters_and_renumbers() {
        let cfg = MapperConfig {
            length_m: 20.0,
            width_m: 20.0,
            max_filter_cells: 1,
            min_cluster_cells: 2,
            ..MapperConfig::default()
        };
        let spec = cfg.spec();
        let mut mapper = Mapper::new(&cfg);
        let road: Vec<GridPoint> = [(5.1f32, 5.1f32), (-3.1, -3.1), (-3.1, -3.3)]
            .iter()
            .flat_map(|&(x, y)| [pt(x, y, -1.9, mass(0.7, 0.0)); 2])
            .collect();
        mapper.step(&road, EgoMotion::default());
        let obst: Vec<GridPoint> = road
            .iter()
            .map(|p| GridPoint {
                z_m: -1.0,
                mass: mass(0.0, 0.9),
                ..*p
            })
            .collect();
        let r = mapper.step(&obst, EgoMotion::default());
        assert_eq!(r.obstacle_cells, 3);
        assert_eq!(r.objects.len(), 1);
        assert_eq!((r.objects[0].id, r.objects[0].cells), (1, 2));
        let lone = cell_index(&spec, 5.1, 5.1).unwrap();
        assert_eq!(mapper.cluster_map()[lone], 0);
        assert_eq!(mapper.cluster_map().iter().filter(|&&c| c == 1).count(), 2);
        // The dropped cluster's evidence was fused.
        assert!(mapper.road_grid().not_road[lone] > 0.0);
    }

    #[test]
    fn config_defaults_are_the_papers_and_validate() {
        let c = MapperConfig::default();
        assert!(c.validate().is_ok());
        assert_eq!(
            c.spec(),
            GridSpec {
                rows: 400,
                cols: 250,
                resolution_m: 0.2
            }
        );
        for bad in [
            MapperConfig {
                max_filter_cells: 4,
                ..c
            },
            MapperConfig { z_min_m: 0.0, ..c },
            MapperConfig {
                obstacle_threshold: 1.0,
                ..c
            },
            MapperConfig {
                min_cluster_cells: 0,
                ..c
            },
            MapperConfig {
                resolution_m: 0.0,
                ..c
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }

    #[test]
    fn npy_and_png_layouts() {
        let spec = small_spec();
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let g = random_grid(spec, &mut rng);
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("road.npy");
        write_road_grid_npy(&path, &g).unwrap();
        let (shape, values) = crate::dataset::npy::read_npy_f32(&path).unwrap();
        assert_eq!(shape, vec![spec.rows, spec.cols, 5]);
        let i = 7 * spec.cols + 11;
        assert_eq!(
            &values[i * 5..i * 5 + 5],
            &[
                g.road[i],
                g.not_road[i],
                g.omega[i],
                3.0,
                f32::from(g.observed[i])
            ]
        );
        let mut clusters = vec![0u32; g.len()];
        clusters[i] = 2;
        let img = road_grid_png(&g, &clusters);
        assert_eq!(img.dimensions(), (4 * spec.cols as u32, spec.rows as u32));
        let grey = (g.not_road[i] * 255.0).round() as u8;
        assert_eq!(img.get_pixel((spec.cols + 11) as u32, 7).0, [grey; 3]);
        assert_ne!(img.get_pixel((3 * spec.cols + 11) as u32, 7).0, [0, 0, 0]);
        assert_eq!(img.get_pixel((3 * spec.cols + 12) as u32, 7).0, [0, 0, 0]);
    }
}
