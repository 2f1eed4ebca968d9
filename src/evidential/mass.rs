//! Mass functions on the binary frame Ω = {R, ¬R} (R: the point or cell is road).

use serde::{Deserialize, Serialize};

/// A normalised mass function on 2^Ω without mass on ∅: m({R}) + m({¬R}) + m(Ω) = 1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Mass {
    /// m({R}).
    pub road: f64,
    /// m({¬R}).
    pub not_road: f64,
    /// m(Ω) = m({R, ¬R}): ignorance.
    pub omega: f64,
}

impl Mass {
    /// Total ignorance, m(Ω) = 1: the state of an unobserved cell.
    pub const VACUOUS: Mass = Mass {
        road: 0.0,
        not_road: 0.0,
        omega: 1.0,
    };

    /// Probability of R by the plausibility transform (Cobb and Shenoy 2006):
    /// Pl(R) / (Pl(R) + Pl(¬R)), 0.5 for the vacuous mass.
    pub fn plausibility_road(&self) -> f64 {
        let pl_r = self.road + self.omega;
        let pl_n = self.not_road + self.omega;
        let s = pl_r + pl_n;
        if s > 0.0 {
            pl_r / s
        } else {
            0.5
        }
    }

    /// The simple mass function {R}^w: m(R) = 1 − e^{−w}, m(Ω) = e^{−w} (w ≥ 0, +∞ allowed).
    pub fn simple_road(weight: f64) -> Mass {
        let w = weight.max(0.0);
        Mass {
            road: -(-w).exp_m1(),
            not_road: 0.0,
            omega: (-w).exp(),
        }
    }

    /// The simple mass function {¬R}^w: m(¬R) = 1 − e^{−w}, m(Ω) = e^{−w} (w ≥ 0).
    pub fn simple_not_road(weight: f64) -> Mass {
        let w = weight.max(0.0);
        Mass {
            road: 0.0,
            not_road: -(-w).exp_m1(),
            omega: (-w).exp(),
        }
    }

    /// Decomposable entropy (Jiroušek and Shenoy 2018) in bits, as the paper writes it:
    /// H(m) = −Pl(R)·log2 Pl(R) − Pl(¬R)·log2 Pl(¬R) + m(Ω)·log2 m(Ω), with 0·log 0 = 0.
    /// 0 for a categorical mass, 1 for m(R) = m(¬R) = ½, and 0 again for the vacuous mass
    /// (the formula's own value: the paper's measure is not maximal at ignorance).
    pub fn entropy(&self) -> f64 {
        let xlog2x = |x: f64| if x > 0.0 { x * x.log2() } else { 0.0 };
        -xlog2x(self.road + self.omega) - xlog2x(self.not_road + self.omega) + xlog2x(self.omega)
    }

    /// Commonalities Q(A) = Σ_{B ⊇ A} m(B); Q(∅) = 1 for a normalised mass.
    pub fn commonality(&self) -> Commonality {
        Commonality {
            empty: self.road + self.not_road + self.omega,
            road: self.road + self.omega,
            not_road: self.not_road + self.omega,
            omega: self.omega,
        }
    }

    /// m(R) + m(¬R) + m(Ω) (1 for a normalised mass).
    pub fn total(&self) -> f64 {
        self.road + self.not_road + self.omega
    }
}

/// Commonality function of a mass on 2^Ω, Ω = {R, ¬R} (paper eq. m2q).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Commonality {
    /// Q(∅) = Σ m(B) over all B, ∅ included.
    pub empty: f64,
    /// Q({R}) = m(R) + m(Ω).
    pub road: f64,
    /// Q({¬R}) = m(¬R) + m(Ω).
    pub not_road: f64,
    /// Q(Ω) = m(Ω).
    pub omega: f64,
}

impl Commonality {
    /// Back to masses by Möbius inversion (paper eq. q2m): m(A) = Σ_{B ⊇ A} (−1)^{|B|−|A|} Q(B).
    /// Returns (m on the non-empty sets, m(∅)), not normalised.
    pub fn to_mass(&self) -> (Mass, f64) {
        let m = Mass {
            road: self.road - self.omega,
            not_road: self.not_road - self.omega,
            omega: self.omega,
        };
        (m, self.empty - self.road - self.not_road + self.omega)
    }
}

/// Weight of evidence w = −ln(1 − s) of a simple mass function with mass s on its focal set.
pub fn weight_of_evidence(s: f64) -> f64 {
    -(-s).ln_1p()
}

/// The paper's m_LR (eq. mlrfull): Dempster fusion of the simple masses
/// {R}^{w_j⁺} ⊕ {¬R}^{w_j⁻} of a GLR classifier's per-feature weights w_j, as (mass, K) with
/// K = (1 − e^{−w⁺})(1 − e^{−w⁻}). The plausibility transform of the mass is S(Σ w_j).
///
/// Stable for large |w|: numerators and 1 − K are divided by e^{−min(w⁺, w⁻)}, so nothing
/// underflows to 0/0, and 1 − e^{−w} is computed with `exp_m1`.
pub fn m_lr(weights: &[f64]) -> (Mass, f64) {
    let mut wp = 0.0;
    let mut wn = 0.0;
    for &w in weights {
        if w > 0.0 {
            wp += w;
        } else {
            wn -= w;
        }
    }
    let a = -(-wp).exp_m1(); // 1 − e^{−w⁺}
    let b = -(-wn).exp_m1(); // 1 − e^{−w⁻}
    let k = a * b;
    // Divided by e^{−min(w⁺, w⁻)}: m(R) ∝ a·e^{−(w⁻−s)}, m(¬R) ∝ b·e^{−(w⁺−s)},
    // m(Ω) ∝ e^{−max(w⁺, w⁻)} with s = min(w⁺, w⁻).
    let s = wp.min(wn);
    let road = a * (-(wn - s)).exp();
    let not_road = b * (-(wp - s)).exp();
    let omega = (-(wp.max(wn))).exp();
    let norm = road + not_road + omega;
    (
        Mass {
            road: road / norm,
            not_road: not_road / norm,
            omega: omega / norm,
        },
        k,
    )
}

/// Dempster's rule for two sources: (m1 ⊕ m2, K) with K the conflict
/// m1(R)·m2(¬R) + m1(¬R)·m2(R). Total conflict (K = 1) has no combination: the vacuous mass
/// is returned with K = 1 so that callers can count it.
pub fn combine(a: &Mass, b: &Mass) -> (Mass, f64) {
    let k = a.road * b.not_road + a.not_road * b.road;
    let road = a.road * b.road + a.road * b.omega + a.omega * b.road;
    let not_road = a.not_road * b.not_road + a.not_road * b.omega + a.omega * b.not_road;
    let omega = a.omega * b.omega;
    // Dividing by the sum of the non-empty parts rather than by 1 − K (equal for normalised
    // inputs) keeps a fold over many sources normalised: with 1 − K the rounding error of the
    // total grew by 1/(1 − K) per step (2e-12 after 23 random sources).
    let norm = road + not_road + omega;
    if k >= 1.0 || norm <= 0.0 {
        return (Mass::VACUOUS, 1.0);
    }
    (
        Mass {
            road: road / norm,
            not_road: not_road / norm,
            omega: omega / norm,
        },
        k,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn combine_matches_hand_computed_values() {
        let a = Mass {
            road: 0.6,
            not_road: 0.1,
            omega: 0.3,
        };
        let b = Mass {
            road: 0.2,
            not_road: 0.5,
            omega: 0.3,
        };
        let (m, k) = combine(&a, &b);
        // K = 0.6·0.5 + 0.1·0.2 = 0.32; R: 0.12 + 0.18 + 0.06 = 0.36; ¬R: 0.05 + 0.03 + 0.15 = 0.23.
        assert!((k - 0.32).abs() < 1e-12);
        assert!((m.road - 0.36 / 0.68).abs() < 1e-12);
        assert!((m.not_road - 0.23 / 0.68).abs() < 1e-12);
        assert!((m.omega - 0.09 / 0.68).abs() < 1e-12);
        assert!((m.road + m.not_road + m.omega - 1.0).abs() < 1e-12);
    }

    #[test]
    fn vacuous_is_neutral_and_total_conflict_is_reported() {
        let a = Mass {
            road: 0.7,
            not_road: 0.2,
            omega: 0.1,
        };
        let (m, k) = combine(&a, &Mass::VACUOUS);
        assert_eq!(k, 0.0);
        assert!((m.road - 0.7).abs() < 1e-15 && (m.omega - 0.1).abs() < 1e-15);
        let r = Mass {
            road: 1.0,
            not_road: 0.0,
            omega: 0.0,
        };
        let n = Mass {
            road: 0.0,
            not_road: 1.0,
            omega: 0.0,
        };
        assert_eq!(combine(&r, &n), (Mass::VACUOUS, 1.0));
        assert_eq!(Mass::VACUOUS.plausibility_road(), 0.5);
    }
    fn sigmoid(x: f64) -> f64 {
        1.0 / (1.0 + (-x).exp())
    }

    /// m_LR against the paper's formula written literally (moderate weights) and against
    /// the fold of its simple masses with `combine`.
    #[test]
    fn m_lr_matches_the_closed_form_and_the_fold_of_simple_masses() {
        let w = [0.8, -0.3, 1.2, -0.05, 0.0];
        let (m, k) = m_lr(&w);
        let wp: f64 = w.iter().map(|v| v.max(0.0)).sum();
        let wn: f64 = w.iter().map(|v| (-v).max(0.0)).sum();
        let k_ref = (1.0 - (-wp).exp()) * (1.0 - (-wn).exp());
        let r = (1.0 - (-wp).exp()) * (-wn).exp() / (1.0 - k_ref);
        let n = (1.0 - (-wn).exp()) * (-wp).exp() / (1.0 - k_ref);
        let o = (-w.iter().map(|v| v.abs()).sum::<f64>()).exp() / (1.0 - k_ref);
        assert!((k - k_ref).abs() < 1e-14);
        assert!((m.road - r).abs() < 1e-14, "{m:?} vs {r}");
        assert!((m.not_road - n).abs() < 1e-14);
        assert!((m.omega - o).abs() < 1e-14);
        let mut fold = Mass::VACUOUS;
        for &wj in &w {
            let mj = combine(
                &Mass::simple_road(wj.max(0.0)),
                &Mass::simple_not_road((-wj).max(0.0)),
            )
            .0;
            fold = combine(&fold, &mj).0;
        }
        assert!((fold.road - m.road).abs() < 1e-12 && (fold.omega - m.omega).abs() < 1e-12);
        assert!((m.plausibility_road() - sigmoid(w.iter().sum())).abs() < 1e-14);
    }

    #[test]
    fn m_lr_is_finite_and_normalised_for_huge_weights() {
        for w in [
            [800.0, -790.0],
            [-1e6, 3.0],
            [1e308, -1e308],
            [0.0, 0.0],
            [40.0, 40.0],
        ] {
            let (m, k) = m_lr(&w);
            assert!(
                m.road.is_finite() && m.not_road.is_finite() && m.omega.is_finite(),
                "{w:?}"
            );
            assert!((m.total() - 1.0).abs() < 1e-12, "{w:?}: {m:?}");
            assert!((0.0..=1.0).contains(&k));
        }
        // Σw = 10 → P(R) = S(10), though both parts are far beyond exp's range.
        let (m, _) = m_lr(&[800.0, -790.0]);
        assert!(
            (m.plausibility_road() - sigmoid(10.0)).abs() < 1e-12,
            "{m:?}"
        );
        assert_eq!(m_lr(&[]).0, Mass::VACUOUS);
    }

    #[test]
    fn weights_of_evidence_invert_simple_masses() {
        for s in [0.0, 0.1, 0.5, 0.999] {
            let m = Mass::simple_road(weight_of_evidence(s));
            assert!((m.road - s).abs() < 1e-12 && (m.omega - (1.0 - s)).abs() < 1e-12);
        }
        assert_eq!(weight_of_evidence(1.0), f64::INFINITY);
    }

    #[test]
    fn entropy_matches_hand_values() {
        let half = Mass {
            road: 0.5,
            not_road: 0.5,
            omega: 0.0,
        };
        assert!((half.entropy() - 1.0).abs() < 1e-15);
        assert_eq!(
            Mass {
                road: 1.0,
                not_road: 0.0,
                omega: 0.0
            }
            .entropy(),
            0.0
        );
        assert_eq!(Mass::VACUOUS.entropy(), 0.0);
        // Pl(R) = 0.5, Pl(¬R) = 0.7, m(Ω) = 0.2.
        let m = Mass {
            road: 0.3,
            not_road: 0.5,
            omega: 0.2,
        };
        let h = -0.5 * 0.5f64.log2() - 0.7 * 0.7f64.log2() + 0.2 * 0.2f64.log2();
        assert!((m.entropy() - h).abs() < 1e-15);
    }

    #[test]
    fn commonalities_invert() {
        let m = Mass {
            road: 0.3,
            not_road: 0.5,
            omega: 0.2,
        };
        let q = m.commonality();
        assert_eq!((q.empty, q.road, q.not_road, q.omega), (1.0, 0.5, 0.7, 0.2));
        let (back, empty) = q.to_mass();
        assert!((back.road - 0.3).abs() < 1e-15 && (back.not_road - 0.5).abs() < 1e-15);
        assert!(empty.abs() < 1e-15);
    }
}
