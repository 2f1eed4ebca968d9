//! Per-cell log-commonality histogram: how a scan's point masses become ScanGrid masses.

use super::grids::{cell_index, GridPoint, ProjectionCounts};
use crate::evidential::fusion::LogCommonality;
use crate::evidential::mass::Mass;
use crate::grid::GridSpec;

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
