//! Conflict between the previous RoadGrid and the new ScanGrid: obstacle and displaced-object masses.

use crate::evidential::mass::Mass;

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
