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
}

/// Dempster's rule for two sources: (m1 ⊕ m2, K) with K the conflict
/// m1(R)·m2(¬R) + m1(¬R)·m2(R). Total conflict (K = 1) has no combination: the vacuous mass
/// is returned with K = 1 so that callers can count it.
pub fn combine(a: &Mass, b: &Mass) -> (Mass, f64) {
    let k = a.road * b.not_road + a.not_road * b.road;
    let norm = 1.0 - k;
    if norm <= 0.0 {
        return (Mass::VACUOUS, 1.0);
    }
    let road = a.road * b.road + a.road * b.omega + a.omega * b.road;
    let not_road = a.not_road * b.not_road + a.not_road * b.omega + a.omega * b.not_road;
    let omega = a.omega * b.omega;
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
}
