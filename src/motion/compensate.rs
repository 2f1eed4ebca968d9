//! Rigid transforms and motion compensation of one scan.

use super::config::Compensation;
use super::inputs::Extrinsics;
use super::iso3::Iso3;
use super::trajectory::VehiclePose;

/// map ← lidar at the pose's time: map ← base_link (E, N, U and roll, pitch, yaw) ∘ base ←
/// lidar.
pub fn lidar_pose_in_map(base: &VehiclePose, ext: &Extrinsics) -> Iso3 {
    Iso3::from_rpy(
        base.roll_rad,
        base.pitch_rad,
        base.yaw_rad,
        [base.east_m, base.north_m, base.up_m],
    )
    .compose(&ext.lidar_in_base)
}

/// (sin(a)/a, (1 − cos a)/a) by their series, error < 1e-13 for |a| < 0.3 (the common case:
/// |ω·t| ≤ 0.1 rad in a sweep). Multiplications by constant reciprocals: divisions would
/// dominate the per-point cost.
#[inline]
fn sinc_cosc_series(a: f64) -> (f64, f64) {
    const K6: f64 = 1.0 / 6.0;
    const K20: f64 = 1.0 / 20.0;
    const K42: f64 = 1.0 / 42.0;
    const K72: f64 = 1.0 / 72.0;
    const K12: f64 = 1.0 / 12.0;
    const K30: f64 = 1.0 / 30.0;
    const K56: f64 = 1.0 / 56.0;
    const K90: f64 = 1.0 / 90.0;
    let a2 = a * a;
    let sinc = 1.0 - a2 * K6 * (1.0 - a2 * K20 * (1.0 - a2 * K42 * (1.0 - a2 * K72)));
    let cosc = a * 0.5 * (1.0 - a2 * K12 * (1.0 - a2 * K30 * (1.0 - a2 * K56 * (1.0 - a2 * K90))));
    (sinc, cosc)
}

/// (sin a, cos a, sin(a)/a, (1 − cos a)/a), exact at 0 (series below 0.3 rad).
fn sinc_cosc(a: f64) -> (f64, f64, f64, f64) {
    if a.abs() < 0.3 {
        let (sinc, cosc) = sinc_cosc_series(a);
        (a * sinc, 1.0 - a * cosc, sinc, cosc)
    } else {
        let (s, c) = a.sin_cos();
        (s, c, s / a, (1.0 - c) / a)
    }
}

/// Points (lidar frame, uncompensated, times relative to scan start) → points expressed in
/// the lidar frame at the scan-start time.
///
/// - `azimuth_deg`: each point's rotor azimuth (Velodyne convention, clockwise from +x), used by
///   `Paper` only: θ_i = (azimuth − `cut_azimuth_deg`) mod 360, in the rotation direction.
/// - `dt_s`: each point's firing time − scan start, s; used by `Ctrv`.
/// - `sweep_period_s`: S, one rotation, s (`Paper`).
/// - `speed_mps`, `yaw_rate_rps`: base_link speed (paper: the CAN measure closest to the scan
///   end) and yaw rate, counter-clockwise positive.
/// - `lidar_in_base`: base_link ← lidar (`Ctrv`: a lidar off the rear axle also translates
///   sideways in a turn).
///
/// `out` is cleared and gets one point per input point (missing `azimuth_deg`/`dt_s` entries
/// count as 0).
#[allow(clippy::too_many_arguments)]
pub fn compensate(
    method: Compensation,
    p_lidar: &[[f32; 3]],
    azimuth_deg: &[f32],
    dt_s: &[f32],
    sweep_period_s: f64,
    cut_azimuth_deg: f64,
    speed_mps: f64,
    yaw_rate_rps: f64,
    lidar_in_base: &Iso3,
    out: &mut Vec<[f64; 3]>,
) {
    out.clear();
    out.reserve(p_lidar.len());
    let f = |p: &[f32; 3]| [f64::from(p[0]), f64::from(p[1]), f64::from(p[2])];
    match method {
        Compensation::None => out.extend(p_lidar.iter().map(f)),
        Compensation::Paper => {
            let k = sweep_period_s / 360.0 * speed_mps;
            out.extend(p_lidar.iter().enumerate().map(|(i, p)| {
                let az = azimuth_deg.get(i).map_or(0.0, |&a| f64::from(a));
                // Both angles are normally in [0, 360): one add instead of an fmod.
                let mut theta = az - cut_azimuth_deg;
                if theta < 0.0 {
                    theta += 360.0;
                }
                if !(0.0..360.0).contains(&theta) {
                    theta = theta.rem_euclid(360.0);
                }
                let mut q = f(p);
                q[0] += k * theta;
                q
            }))
        }
        Compensation::Ctrv => {
            // lidar₀ ← lidar_t = E⁻¹ · B(t) · E with B(t) = base₀ ← base_t on the CTRV arc.
            // Two element-wise passes (arc terms, then transforms) so both vectorise; `out`
            // holds [sinc, cosc, t] in between.
            let (e, einv) = (lidar_in_base, lidar_in_base.inverse());
            let (v, w) = (speed_mps, yaw_rate_rps);
            let n = p_lidar.len();
            let dt = &dt_s[..n.min(dt_s.len())];
            let t_max = dt.iter().fold(0.0f32, |m, t| m.max(t.abs()));
            if (w * f64::from(t_max)).abs() < 0.3 {
                out.extend(dt.iter().map(|&t| {
                    let t = f64::from(t);
                    let (sinc, cosc) = sinc_cosc_series(w * t);
                    [sinc, cosc, t]
                }));
            } else {
                out.extend(dt.iter().map(|&t| {
                    let t = f64::from(t);
                    let (_, _, sinc, cosc) = sinc_cosc(w * t);
                    [sinc, cosc, t]
                }));
            }
            out.resize(n, [1.0, 0.0, 0.0]); // points without a time: t = 0
            for (o, p) in out.iter_mut().zip(p_lidar) {
                let [sinc, cosc, t] = *o;
                let a = w * t;
                let (s, c) = (a * sinc, 1.0 - a * cosc);
                let d = v * t;
                let pb = e.apply(f(p));
                let qb = [
                    c * pb[0] - s * pb[1] + d * sinc,
                    s * pb[0] + c * pb[1] + d * cosc,
                    pb[2],
                ];
                *o = einv.apply(qb);
            }
        }
    }
}

/// [`compensate`] over a decoded scan: each point's dt from `scan.start_ns`, θ from
/// `scan.cut_azimuth_deg`, S from the scan's measured rotation rate (else
/// `nominal_sweep_period_s`). Output in `scan.points` order.
pub fn compensate_scan(
    method: Compensation,
    scan: &crate::sensor::velodyne::Scan,
    nominal_sweep_period_s: f64,
    speed_mps: f64,
    yaw_rate_rps: f64,
    lidar_in_base: &Iso3,
    out: &mut Vec<[f64; 3]>,
) {
    let pts = &scan.points;
    let p: Vec<[f32; 3]> = pts.iter().map(|q| [q.x_m, q.y_m, q.z_m]).collect();
    let az: Vec<f32> = pts.iter().map(|q| q.azimuth_deg).collect();
    let dt: Vec<f32> = pts
        .iter()
        .map(|q| ((q.stamp_ns - scan.start_ns) as f64 * 1e-9) as f32)
        .collect();
    let sweep = match scan.rpm {
        Some(rpm) if rpm.is_finite() && rpm > 1.0 => 60.0 / f64::from(rpm),
        _ => nominal_sweep_period_s,
    };
    compensate(
        method,
        &p,
        &az,
        &dt,
        sweep,
        scan.cut_azimuth_deg,
        speed_mps,
        yaw_rate_rps,
        lidar_in_base,
        out,
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn series_matches_libm() {
        for a in [-0.29, -0.1, 1e-9, 0.05, 0.2999, 0.31, 2.0] {
            let (s, c, sinc, cosc) = sinc_cosc(a);
            assert!((s - a.sin()).abs() < 1e-13, "{a}");
            assert!((c - a.cos()).abs() < 1e-13, "{a}");
            assert!((sinc - a.sin() / a).abs() < 1e-12, "{a}");
            // 2·sin²(a/2)/a avoids the cancellation of (1 − cos a)/a near 0.
            assert!(
                (cosc - 2.0 * (a / 2.0).sin().powi(2) / a).abs() < 1e-12,
                "{a}"
            );
        }
        assert_eq!(sinc_cosc(0.0), (0.0, 1.0, 1.0, 0.0));
    }

    #[test]
    fn ctrv_large_angles_match_composed_transforms() {
        // |ω·t| up to 1 rad takes the sin_cos path; compare with E⁻¹·B(t)·E built explicitly.
        let e = Iso3::from_rpy(0.02, -0.01, 0.3, [1.2, -0.4, 1.8]);
        let (v, w) = (10.0, 2.0);
        let p = [[5.0f32, 1.0, -1.0], [-3.0, 7.0, 0.5], [20.0, -2.0, 0.0]];
        let dt = [0.0f32, 0.25, 0.5];
        let mut out = Vec::new();
        compensate(
            Compensation::Ctrv,
            &p,
            &[],
            &dt,
            0.1,
            0.0,
            v,
            w,
            &e,
            &mut out,
        );
        for i in 0..3 {
            let t = f64::from(dt[i]);
            let phi = w * t;
            let b = Iso3::from_rpy(
                0.0,
                0.0,
                phi,
                [v / w * phi.sin(), v / w * (1.0 - phi.cos()), 0.0],
            );
            let want = e
                .inverse()
                .compose(&b)
                .compose(&e)
                .apply(p[i].map(f64::from));
            for k in 0..3 {
                assert!(
                    (out[i][k] - want[k]).abs() < 1e-9,
                    "{i}: {:?} vs {want:?}",
                    out[i]
                );
            }
        }
    }
}
