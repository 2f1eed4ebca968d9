//! Moving the RoadGrid by the ego-motion between scans.

use super::grids::RoadGrid;
use crate::evidential::odometry::EgoMotion;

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
