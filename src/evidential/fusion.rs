//! Dempster fusion of n sources, pairwise or through log-commonalities (paper section 7.1):
//! both give the same mass and report the conflict m(∅) of the unnormalised combination.

use super::mass::{combine, Mass};

/// ln Q of a mass on the non-empty sets (Q(∅) = 1 for a normalised mass, so ln Q(∅) = 0).
/// Sums of these over sources are the log-commonalities of the conjunctive combination, which
/// is what lets a grid mapper fuse points by histogramming them.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LogCommonality {
    /// ln Q({R}) = ln(m(R) + m(Ω)); −∞ when zero.
    pub road: f64,
    /// ln Q({¬R}).
    pub not_road: f64,
    /// ln Q(Ω) = ln m(Ω).
    pub omega: f64,
}

impl LogCommonality {
    /// The neutral element (vacuous mass: Q = 1 everywhere).
    pub const ZERO: LogCommonality = LogCommonality {
        road: 0.0,
        not_road: 0.0,
        omega: 0.0,
    };

    pub fn of(m: &Mass) -> LogCommonality {
        let q = m.commonality();
        LogCommonality {
            road: q.road.ln(),
            not_road: q.not_road.ln(),
            omega: q.omega.ln(),
        }
    }

    /// Accumulate one more source.
    pub fn add(&mut self, other: &LogCommonality) {
        self.road += other.road;
        self.not_road += other.not_road;
        self.omega += other.omega;
    }

    /// Back to a normalised mass: exp, Möbius inversion, division by 1 − m(∅). Returns
    /// (mass, m(∅) before normalisation); total conflict gives (vacuous, 1).
    pub fn to_mass(&self) -> (Mass, f64) {
        // Everything is scaled by 1/max(Q(R), Q(¬R)) before the Möbius inversion, and
        // Q(A) − Q(Ω) is formed as Q(A)·(1 − e^{ln Q(Ω) − ln Q(A)}) with expm1: many sources
        // make the commonalities tiny and the conflict close to 1, where the plain
        // differences would cancel.
        let top = self.road.max(self.not_road);
        if top == f64::NEG_INFINITY || top.is_nan() {
            return (Mass::VACUOUS, 1.0);
        }
        let part = |ln_q: f64| {
            if ln_q == f64::NEG_INFINITY {
                0.0
            } else {
                ((ln_q - top).exp() * -(self.omega - ln_q).exp_m1()).max(0.0)
            }
        };
        let road = part(self.road);
        let not_road = part(self.not_road);
        let omega = (self.omega - top).exp();
        let norm = road + not_road + omega;
        if norm <= 0.0 || !norm.is_finite() {
            return (Mass::VACUOUS, 1.0);
        }
        // m(∅) = 1 − Q(R) − Q(¬R) + Q(Ω) = 1 − norm·e^{top}.
        let empty = -(top + norm.ln()).exp_m1();
        (
            Mass {
                road: road / norm,
                not_road: not_road / norm,
                omega: omega / norm,
            },
            empty.clamp(0.0, 1.0),
        )
    }
}

/// Dempster's rule over n sources as a fold of [`combine`]: (m_1 ⊕ … ⊕ m_n, conflict) with
/// the conflict m(∅) of the unnormalised conjunctive combination, 1 − Π(1 − K_i).
/// No source gives the vacuous mass; total conflict gives (vacuous, 1).
pub fn fuse_pairwise(masses: &[Mass]) -> (Mass, f64) {
    let mut acc = Mass::VACUOUS;
    let mut kept = 1.0; // Π (1 − K_i)
    for m in masses {
        let (next, k) = combine(&acc, m);
        if k >= 1.0 {
            return (Mass::VACUOUS, 1.0);
        }
        kept *= 1.0 - k;
        acc = next;
    }
    (acc, 1.0 - kept)
}

/// Dempster's rule over n sources through log-commonalities (sum of ln Q, back to m,
/// normalise), as the paper's grid mapper does; equal to [`fuse_pairwise`] up to rounding.
pub fn fuse_commonality(masses: &[Mass]) -> (Mass, f64) {
    let mut acc = LogCommonality::ZERO;
    for m in masses {
        acc.add(&LogCommonality::of(m));
    }
    acc.to_mass()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evidential::mass::m_lr;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_mass(rng: &mut ChaCha8Rng) -> Mass {
        let a: f64 = rng.random_range(0.0..1.0);
        let b: f64 = rng.random_range(0.0..1.0);
        let c: f64 = rng.random_range(0.05..1.0);
        let s = a + b + c;
        Mass {
            road: a / s,
            not_road: b / s,
            omega: c / s,
        }
    }

    fn close(a: &Mass, b: &Mass, tol: f64) -> bool {
        (a.road - b.road).abs() < tol
            && (a.not_road - b.not_road).abs() < tol
            && (a.omega - b.omega).abs() < tol
    }

    /// Three sources against the conjunctive rule written out over all 3³ focal triples.
    #[test]
    fn three_sources_match_the_explicit_conjunctive_sum() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let ms: Vec<Mass> = (0..3).map(|_| random_mass(&mut rng)).collect();
        // Sets as bit masks: R = 1, ¬R = 2, Ω = 3; ∅ = 0.
        let focal = |m: &Mass| [(1u8, m.road), (2u8, m.not_road), (3u8, m.omega)];
        let mut acc = [0.0f64; 4];
        for (a, pa) in focal(&ms[0]) {
            for (b, pb) in focal(&ms[1]) {
                for (c, pc) in focal(&ms[2]) {
                    acc[(a & b & c) as usize] += pa * pb * pc;
                }
            }
        }
        let norm = 1.0 - acc[0];
        let want = Mass {
            road: acc[1] / norm,
            not_road: acc[2] / norm,
            omega: acc[3] / norm,
        };
        for (m, k) in [fuse_pairwise(&ms), fuse_commonality(&ms)] {
            assert!(close(&m, &want, 1e-14), "{m:?} vs {want:?}");
            assert!((k - acc[0]).abs() < 1e-14, "{k} vs {}", acc[0]);
        }
    }

    #[test]
    fn pairwise_equals_log_commonality_on_random_masses() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for n in 0..40 {
            let ms: Vec<Mass> = (0..n).map(|_| random_mass(&mut rng)).collect();
            let (a, ka) = fuse_pairwise(&ms);
            let (b, kb) = fuse_commonality(&ms);
            assert!(close(&a, &b, 1e-12), "n = {n}: {a:?} vs {b:?}");
            assert!((ka - kb).abs() < 1e-12, "n = {n}: {ka} vs {kb}");
            assert!((a.total() - 1.0).abs() < 1e-12);
        }
    }

    #[test]
    fn fusion_is_commutative_and_associative() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..100 {
            let (x, y, z) = (
                random_mass(&mut rng),
                random_mass(&mut rng),
                random_mass(&mut rng),
            );
            assert!(close(&combine(&x, &y).0, &combine(&y, &x).0, 1e-15));
            let left = combine(&combine(&x, &y).0, &z).0;
            let right = combine(&x, &combine(&y, &z).0).0;
            assert!(close(&left, &right, 1e-13), "{left:?} vs {right:?}");
            assert!(close(&fuse_pairwise(&[z, x, y]).0, &left, 1e-13));
        }
    }

    /// The paper's identity (section 6.4): the plausibility transform of the fused m_LR masses is
    /// the independent-opinion-poll product Π p_i / (Π p_i + Π (1 − p_i)), whatever the α split.
    #[test]
    fn plausibility_of_fused_m_lr_is_the_normalised_product() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..200 {
            let k = rng.random_range(1..5);
            let mut masses = Vec::new();
            let (mut prod_p, mut prod_q) = (1.0, 1.0);
            for _ in 0..k {
                let d = rng.random_range(1..8);
                let w: Vec<f64> = (0..d).map(|_| rng.random_range(-3.0..3.0)).collect();
                let p = 1.0 / (1.0 + (-w.iter().sum::<f64>()).exp());
                prod_p *= p;
                prod_q *= 1.0 - p;
                masses.push(m_lr(&w).0);
            }
            let want = prod_p / (prod_p + prod_q);
            for (m, _) in [fuse_pairwise(&masses), fuse_commonality(&masses)] {
                assert!((m.plausibility_road() - want).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn total_conflict_and_empty_input() {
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
        assert_eq!(fuse_pairwise(&[r, n]), (Mass::VACUOUS, 1.0));
        assert_eq!(fuse_commonality(&[r, n]), (Mass::VACUOUS, 1.0));
        assert_eq!(fuse_pairwise(&[]), (Mass::VACUOUS, 0.0));
        assert_eq!(fuse_commonality(&[]), (Mass::VACUOUS, 0.0));
    }
}
