//! Label and detection quality against truth: binary counts (precision, recall, F1, IoU),
//! Brier score and expected calibration error of probabilities.

pub mod against_truth;

use serde::Serialize;

/// Confusion counts of a binary decision.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Binary {
    pub tp: u64,
    pub fp: u64,
    pub fn_: u64,
    pub tn: u64,
}

/// Precision, recall, F1 and IoU of [`Binary`] counts (NaN where undefined).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Scores {
    pub precision: f64,
    pub recall: f64,
    pub f1: f64,
    pub iou: f64,
    pub support: u64,
}

impl Binary {
    #[inline]
    pub fn add(&mut self, predicted: bool, truth: bool) {
        match (predicted, truth) {
            (true, true) => self.tp += 1,
            (true, false) => self.fp += 1,
            (false, true) => self.fn_ += 1,
            (false, false) => self.tn += 1,
        }
    }

    pub fn merge(&mut self, o: &Binary) {
        self.tp += o.tp;
        self.fp += o.fp;
        self.fn_ += o.fn_;
        self.tn += o.tn;
    }

    pub fn scores(&self) -> Scores {
        let (tp, fp, fn_) = (self.tp as f64, self.fp as f64, self.fn_ as f64);
        let div = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
        Scores {
            precision: div(tp, tp + fp),
            recall: div(tp, tp + fn_),
            f1: div(2.0 * tp, 2.0 * tp + fp + fn_),
            iou: div(tp, tp + fp + fn_),
            support: self.tp + self.fn_,
        }
    }
}

/// Number of equal-width probability bins of the calibration error.
pub const ECE_BINS: usize = 10;

/// Probabilistic labels against binary truth.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ProbMetrics {
    pub n: u64,
    /// Σ (p − y)².
    pub sq_err: f64,
    /// Σ |p − y|.
    pub abs_err: f64,
    /// Σ (h − y)² for the hard label h = [p ≥ 0.5 … as given by the caller].
    pub hard_sq_err: f64,
    /// Per bin: (count, Σ p, Σ y).
    pub bins: Vec<(u64, f64, f64)>,
    /// Decision p > 0.5 vs truth.
    pub decision: Binary,
}

/// Summary of [`ProbMetrics`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProbSummary {
    pub points: u64,
    pub brier: f64,
    pub hard_brier: f64,
    pub mean_abs_error: f64,
    pub ece: f64,
    pub decision: Scores,
}

impl ProbMetrics {
    /// One point: soft label `p`, hard label `hard` from the same pose, truth `y`.
    #[inline]
    pub fn add(&mut self, p: f64, hard: bool, y: bool) {
        if self.bins.is_empty() {
            self.bins = vec![(0, 0.0, 0.0); ECE_BINS];
        }
        let yf = y as u8 as f64;
        self.n += 1;
        self.sq_err += (p - yf).powi(2);
        self.abs_err += (p - yf).abs();
        self.hard_sq_err += (hard as u8 as f64 - yf).powi(2);
        let b = ((p * ECE_BINS as f64) as usize).min(ECE_BINS - 1);
        self.bins[b].0 += 1;
        self.bins[b].1 += p;
        self.bins[b].2 += yf;
        self.decision.add(p > 0.5, y);
    }

    pub fn merge(&mut self, o: &ProbMetrics) {
        if self.bins.is_empty() {
            self.bins = vec![(0, 0.0, 0.0); ECE_BINS];
        }
        self.n += o.n;
        self.sq_err += o.sq_err;
        self.abs_err += o.abs_err;
        self.hard_sq_err += o.hard_sq_err;
        for (a, b) in self.bins.iter_mut().zip(&o.bins) {
            a.0 += b.0;
            a.1 += b.1;
            a.2 += b.2;
        }
        self.decision.merge(&o.decision);
    }

    /// Expected calibration error: Σ_b (n_b / n)·|mean p_b − mean y_b|.
    pub fn ece(&self) -> f64 {
        if self.n == 0 {
            return f64::NAN;
        }
        self.bins
            .iter()
            .filter(|b| b.0 > 0)
            .map(|&(c, sp, sy)| (c as f64 / self.n as f64) * ((sp - sy) / c as f64).abs())
            .sum()
    }

    pub fn summary(&self) -> ProbSummary {
        let n = self.n.max(1) as f64;
        let nan_if_empty = |v: f64| if self.n == 0 { f64::NAN } else { v };
        ProbSummary {
            points: self.n,
            brier: nan_if_empty(self.sq_err / n),
            hard_brier: nan_if_empty(self.hard_sq_err / n),
            mean_abs_error: nan_if_empty(self.abs_err / n),
            ece: self.ece(),
            decision: self.decision.scores(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scores_from_counts() {
        let b = Binary {
            tp: 8,
            fp: 2,
            fn_: 4,
            tn: 86,
        };
        let s = b.scores();
        assert!((s.precision - 0.8).abs() < 1e-12);
        assert!((s.recall - 8.0 / 12.0).abs() < 1e-12);
        assert!((s.f1 - 16.0 / 22.0).abs() < 1e-12);
        assert!((s.iou - 8.0 / 14.0).abs() < 1e-12);
        assert!(Binary::default().scores().precision.is_nan());
    }

    #[test]
    fn brier_and_ece_by_hand() {
        let mut m = ProbMetrics::default();
        // Two points at p = 0.8 (one true, one false), one at p = 0.1 (false).
        m.add(0.8, true, true);
        m.add(0.8, true, false);
        m.add(0.1, false, false);
        let s = m.summary();
        let brier = (0.04 + 0.64 + 0.01) / 3.0;
        assert!((s.brier - brier).abs() < 1e-12);
        assert!((s.hard_brier - 1.0 / 3.0).abs() < 1e-12);
        // Bins: p 0.8 → mean p 0.8, mean y 0.5, weight 2/3; p 0.1 → |0.1 − 0|, weight 1/3.
        let ece = 2.0 / 3.0 * 0.3 + 1.0 / 3.0 * 0.1;
        assert!((s.ece - ece).abs() < 1e-12, "{} vs {ece}", s.ece);
        // A perfectly calibrated constant predictor has ECE 0.
        let mut c = ProbMetrics::default();
        for k in 0..10 {
            c.add(0.3, false, k < 3);
        }
        assert!(c.ece() < 1e-12);
    }
}
