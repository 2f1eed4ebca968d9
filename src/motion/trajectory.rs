//! base_link trajectory in the map's metric CRS: fixes projected, the antenna lever arm removed
//! with the heading, yaw unwrapped, all interpolated linearly between samples no further apart
//! than `max_pose_gap_s`.

use std::collections::BTreeMap;

use crate::geo::Projector;
use crate::platform::Records;

use super::inputs::{Heading, Inputs, Speed, YawRate};
use super::iso3::Iso3;
use super::MotionError;

/// base_link pose at one time, map CRS.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehiclePose {
    pub stamp_ns: i64,
    pub east_m: f64,
    pub north_m: f64,
    /// Ellipsoidal height, m.
    pub up_m: f64,
    pub roll_rad: f64,
    pub pitch_rad: f64,
    /// Counter-clockwise from the map's grid east, (−π, π].
    pub yaw_rad: f64,
    /// Reported GNSS standard deviations, interpolated, m.
    pub sigma_e_m: f64,
    pub sigma_n_m: f64,
    /// East–north covariance of the fix, m² (0 when the receiver reports none).
    pub cov_en_m2: f64,
    /// Reported heading standard deviation, rad.
    pub sigma_yaw_rad: f64,
}

#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
struct BaseSample {
    t_ns: i64,
    e_m: f64,
    n_m: f64,
    u_m: f64,
    sigma_e_m: f64,
    sigma_n_m: f64,
    cov_en_m2: f64,
    /// Grid convergence: angle from true north to grid north at the fix, rad.
    conv_rad: f64,
}

#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
struct AttSample {
    t_ns: i64,
    roll_rad: f64,
    pitch_rad: f64,
    /// Unwrapped.
    yaw_rad: f64,
    sigma_yaw_rad: f64,
}

/// The ENU covariance (var_e, var_n, cov_en) in axes turned counter-clockwise by `angle_rad`
/// (R Σ Rᵀ): the fix reports true east/north, the map's grid axes differ by the convergence.
fn rotate_cov(var_e: f64, var_n: f64, cov_en: f64, angle_rad: f64) -> (f64, f64, f64) {
    let (s, c) = angle_rad.sin_cos();
    (
        c * c * var_e - 2.0 * s * c * cov_en + s * s * var_n,
        s * s * var_e + 2.0 * s * c * cov_en + c * c * var_n,
        s * c * (var_e - var_n) + (c * c - s * s) * cov_en,
    )
}

/// Interpolable base_link trajectory plus the speed and yaw-rate series.
#[derive(Debug, Clone)]
pub struct Trajectory {
    base: Records<BaseSample>,
    att: Records<AttSample>,
    speeds: Records<Speed>,
    yaw_rates: Records<YawRate>,
    max_gap_ns: i64,
    /// Fixes not turned into poses, by reason.
    pub skipped: BTreeMap<String, u64>,
}

/// Fastest a vehicle moves between two fixes, m/s (324 km/h): a fix farther than this (plus
/// [`JUMP_SLACK_M`]) from the previous one kept is a jump.
pub const MAX_VEHICLE_SPEED_MPS: f64 = 90.0;
/// Allowance for fix noise in the jump test, m.
pub const JUMP_SLACK_M: f64 = 10.0;

/// Index `i` with `t[i] ≤ t ≤ t[i+1]` and the weight of `i+1`; None outside or across a gap.
fn bracket(
    times: impl Fn(usize) -> i64,
    len: usize,
    t: i64,
    max_gap_ns: i64,
) -> Option<(usize, f64)> {
    if len == 0 || t < times(0) || t > times(len - 1) {
        return None;
    }
    // First index with time > t.
    let (mut lo, mut hi) = (0usize, len);
    while lo < hi {
        let mid = (lo + hi) / 2;
        if times(mid) <= t {
            lo = mid + 1;
        } else {
            hi = mid;
        }
    }
    let j = lo; // times(j-1) ≤ t < times(j)
    if j >= len {
        return Some((len - 1, 0.0)); // t equals the last stamp
    }
    let i = j - 1;
    let span = times(j) - times(i);
    if span > max_gap_ns {
        return None;
    }
    let w = if span == 0 {
        0.0
    } else {
        (t - times(i)) as f64 / span as f64
    };
    Some((i, w))
}

/// A yaw-rate sample that differs by more than this from both neighbours, which agree with
/// each other within it, is a spike (a bit error on the bus), rad/s.
pub const YAW_RATE_SPIKE_RPS: f64 = 0.5;

/// `rates` (sorted by stamp) without their isolated spikes, counted in `skipped`.
fn drop_yaw_rate_spikes(rates: &[YawRate], skipped: &mut BTreeMap<String, u64>) -> Vec<YawRate> {
    let w = |i: usize| rates[i].yaw_rate_rps;
    let mut out = Vec::with_capacity(rates.len());
    for (i, r) in rates.iter().enumerate() {
        let spike = i > 0
            && i + 1 < rates.len()
            && (w(i) - w(i - 1)).abs() > YAW_RATE_SPIKE_RPS
            && (w(i) - w(i + 1)).abs() > YAW_RATE_SPIKE_RPS
            && (w(i - 1) - w(i + 1)).abs() <= YAW_RATE_SPIKE_RPS;
        if spike || !r.yaw_rate_rps.is_finite() {
            *skipped.entry("yaw rate spike".into()).or_default() += 1;
        } else {
            out.push(*r);
        }
    }
    out
}

fn lerp(a: f64, b: f64, w: f64) -> f64 {
    a + (b - a) * w
}

fn wrap_pi(a: f64) -> f64 {
    let w = (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    if w <= -std::f64::consts::PI {
        w + std::f64::consts::TAU
    } else {
        w
    }
}

impl Trajectory {
    /// Project every fix with `projector` (WGS84 → map CRS) and remove the antenna lever arm
    /// (`inputs.extrinsics.gnss_in_base_m`) with the attitude interpolated at the fix time.
    pub fn new(
        inputs: &Inputs,
        projector: &Projector,
        max_pose_gap_s: f64,
    ) -> Result<Trajectory, MotionError> {
        let max_gap_ns = (max_pose_gap_s * 1e9).round() as i64;
        let att = unwrap_headings(&inputs.headings);
        let mut t = Trajectory {
            base: Vec::new().into(),
            att: att.into(),
            speeds: inputs.speeds.clone().into(),
            yaw_rates: Vec::new().into(),
            max_gap_ns,
            skipped: BTreeMap::new(),
        };
        t.yaw_rates = drop_yaw_rate_spikes(&inputs.yaw_rates, &mut t.skipped).into();
        let mut base: Vec<BaseSample> = Vec::with_capacity(inputs.fixes.len());
        let lever = inputs.extrinsics.gnss_in_base_m;
        for (index, f) in inputs.fixes.iter().enumerate() {
            let proj_err = |e: crate::geo::GeoError| MotionError::Projection {
                index,
                lat_deg: f.lat_deg,
                lon_deg: f.lon_deg,
                message: e.to_string(),
            };
            let (e_m, n_m) = projector.forward(f.lat_deg, f.lon_deg).map_err(proj_err)?;
            // Grid convergence from a point 1e-5° (≈ 1 m) north.
            let (e2, n2) = projector
                .forward((f.lat_deg + 1e-5).min(90.0), f.lon_deg)
                .map_err(proj_err)?;
            let conv_rad = (e2 - e_m).atan2(n2 - n_m);
            let Some((roll, pitch, yaw_true, _)) = t.attitude_at(f.stamp_ns) else {
                *t.skipped
                    .entry("fix without heading within max_pose_gap_s".into())
                    .or_default() += 1;
                continue;
            };
            let r = Iso3::from_rpy(roll, pitch, yaw_true - conv_rad, [0.0; 3]);
            let arm = r.rotate(lever);
            let (e_m, n_m) = (e_m - arm[0], n_m - arm[1]);
            if let Some(p) = base.last() {
                // Farther than any vehicle goes since the last fix kept: a multipath or
                // re-acquisition jump, measured against the fixes before it.
                let dt_s = (f.stamp_ns - p.t_ns) as f64 * 1e-9;
                let reach_m = MAX_VEHICLE_SPEED_MPS * dt_s + JUMP_SLACK_M;
                if (e_m - p.e_m).hypot(n_m - p.n_m) > reach_m {
                    *t.skipped
                        .entry("fix jumps (position out of reach of the previous fix)".into())
                        .or_default() += 1;
                    continue;
                }
            }
            let (var_e, var_n, cov_en) = rotate_cov(f.var_e_m2, f.var_n_m2, f.cov_en_m2, -conv_rad);
            base.push(BaseSample {
                t_ns: f.stamp_ns,
                e_m,
                n_m,
                u_m: f.alt_m - arm[2],
                sigma_e_m: var_e.max(0.0).sqrt(),
                sigma_n_m: var_n.max(0.0).sqrt(),
                cov_en_m2: cov_en,
                conv_rad,
            });
        }
        t.base = base.into();
        Ok(t)
    }

    /// Moves the sample series into unnamed files in `dir`, mapped (see [`Records`]): what a
    /// long drive's trajectory holds then leaves anonymous memory. On an error the series
    /// not yet moved stay in memory.
    pub fn spill_into(&mut self, dir: &std::path::Path) -> std::io::Result<()> {
        self.base.spill_into(dir)?;
        self.att.spill_into(dir)?;
        self.speeds.spill_into(dir)?;
        self.yaw_rates.spill_into(dir)
    }

    /// Whether the recording gave any speed (CAN, twist).
    pub fn has_speeds(&self) -> bool {
        !self.speeds.is_empty()
    }

    /// Number of base_link samples (fixes with a heading).
    pub fn len(&self) -> usize {
        self.base.len()
    }

    pub fn is_empty(&self) -> bool {
        self.base.is_empty()
    }

    /// First and last sample stamps.
    pub fn span_ns(&self) -> Option<(i64, i64)> {
        Some((self.base.first()?.t_ns, self.base.last()?.t_ns))
    }

    /// Stamp spans (sorted, disjoint, closed, ns) in which [`Self::pose_at`] gives no pose
    /// with σe² and σn² both at most `max_variance_m2`: before the first fix, after the last,
    /// across gaps, and over fix-to-fix segments whose σe (or σn) is above the gate at both
    /// ends. σ is interpolated linearly and is never negative, so it stays above in between; a
    /// relative margin of 1e-9 keeps the interpolation's rounding on the safe side.
    pub fn spans_refused_ns(&self, max_variance_m2: f64) -> Vec<(i64, i64)> {
        let b = &self.base;
        let (Some(first), Some(last)) = (b.first(), b.last()) else {
            return vec![(i64::MIN, i64::MAX)];
        };
        let limit = max_variance_m2 * (1.0 + 1e-9);
        let above = |s: f64| s.is_nan() || (s >= 0.0 && s * s > limit);
        let mut spans: Vec<(i64, i64)> = Vec::new();
        let mut push = |a: i64, z: i64| {
            if a > z {
                return;
            }
            match spans.last_mut() {
                Some(l) if a <= l.1.saturating_add(1) => l.1 = l.1.max(z),
                _ => spans.push((a, z)),
            }
        };
        // Checked ends: a fix stamped at either end of the i64 range leaves no span beyond it.
        if let Some(z) = first.t_ns.checked_sub(1) {
            push(i64::MIN, z);
        }
        for w in b.windows(2) {
            let (p, q) = (&w[0], &w[1]);
            if q.t_ns.saturating_sub(p.t_ns) > self.max_gap_ns {
                // No pose strictly inside; at q's stamp the next segment decides.
                push(p.t_ns, q.t_ns - 1);
            } else if (above(p.sigma_e_m) && above(q.sigma_e_m))
                || (above(p.sigma_n_m) && above(q.sigma_n_m))
            {
                push(p.t_ns, q.t_ns);
            }
        }
        if let Some(a) = last.t_ns.checked_add(1) {
            push(a, i64::MAX);
        }
        spans
    }

    /// (roll, pitch, unwrapped true yaw, σ yaw) at `t_ns`.
    fn attitude_at(&self, t_ns: i64) -> Option<(f64, f64, f64, f64)> {
        let a = &self.att;
        let (i, w) = bracket(|k| a[k].t_ns, a.len(), t_ns, self.max_gap_ns)?;
        let (p, q) = (&a[i], &a[(i + 1).min(a.len() - 1)]);
        Some((
            lerp(p.roll_rad, q.roll_rad, w),
            lerp(p.pitch_rad, q.pitch_rad, w),
            lerp(p.yaw_rad, q.yaw_rad, w),
            lerp(p.sigma_yaw_rad, q.sigma_yaw_rad, w),
        ))
    }

    /// base_link pose at `t_ns`; None outside the trajectory or when the fixes (or headings)
    /// around it are more than `max_pose_gap_s` apart.
    pub fn pose_at(&self, t_ns: i64) -> Option<VehiclePose> {
        let b = &self.base;
        let (i, w) = bracket(|k| b[k].t_ns, b.len(), t_ns, self.max_gap_ns)?;
        let (p, q) = (&b[i], &b[(i + 1).min(b.len() - 1)]);
        let (roll, pitch, yaw, sigma_yaw) = self.attitude_at(t_ns)?;
        Some(VehiclePose {
            stamp_ns: t_ns,
            east_m: lerp(p.e_m, q.e_m, w),
            north_m: lerp(p.n_m, q.n_m, w),
            up_m: lerp(p.u_m, q.u_m, w),
            roll_rad: roll,
            pitch_rad: pitch,
            yaw_rad: wrap_pi(yaw - lerp(p.conv_rad, q.conv_rad, w)),
            sigma_e_m: lerp(p.sigma_e_m, q.sigma_e_m, w),
            sigma_n_m: lerp(p.sigma_n_m, q.sigma_n_m, w),
            cov_en_m2: lerp(p.cov_en_m2, q.cov_en_m2, w),
            sigma_yaw_rad: sigma_yaw,
        })
    }

    /// Speed interpolated at `t_ns` (same gap rule), m/s.
    pub fn speed_at(&self, t_ns: i64) -> Option<f64> {
        let s = &self.speeds;
        let (i, w) = bracket(|k| s[k].stamp_ns, s.len(), t_ns, self.max_gap_ns)?;
        let j = (i + 1).min(s.len() - 1);
        Some(lerp(s[i].speed_mps, s[j].speed_mps, w))
    }

    /// The latest speed measured at or before `t_ns`, no older than `max_pose_gap_s` (the
    /// paper's "closest measure at the end of the scan", as a real-time system has it).
    pub fn nearest_speed_before(&self, t_ns: i64) -> Option<Speed> {
        let s = &self.speeds;
        let j = s.partition_point(|x| x.stamp_ns <= t_ns);
        let last = s.get(j.checked_sub(1)?)?;
        (t_ns - last.stamp_ns <= self.max_gap_ns).then_some(*last)
    }

    /// Yaw rate interpolated at `t_ns` (CAN, else IMU/odometry, else twist), rad/s.
    pub fn yaw_rate_at(&self, t_ns: i64) -> Option<f64> {
        let s = &self.yaw_rates;
        let (i, w) = bracket(|k| s[k].stamp_ns, s.len(), t_ns, self.max_gap_ns)?;
        let j = (i + 1).min(s.len() - 1);
        Some(lerp(s[i].yaw_rate_rps, s[j].yaw_rate_rps, w))
    }
}

fn unwrap_headings(h: &[Heading]) -> Vec<AttSample> {
    let mut out: Vec<AttSample> = Vec::with_capacity(h.len());
    for x in h {
        let yaw = match out.last() {
            Some(prev) => prev.yaw_rad + wrap_pi(x.yaw_rad - prev.yaw_rad),
            None => x.yaw_rad,
        };
        out.push(AttSample {
            t_ns: x.stamp_ns,
            roll_rad: x.roll_rad,
            pitch_rad: x.pitch_rad,
            yaw_rad: yaw,
            sigma_yaw_rad: x.var_yaw_rad2.max(0.0).sqrt(),
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bracket_handles_ends_gaps_and_exact_hits() {
        let t = [0i64, 10, 20, 100];
        let f = |k: usize| t[k];
        assert_eq!(bracket(f, 4, -1, 15), None);
        assert_eq!(bracket(f, 4, 101, 15), None);
        assert_eq!(bracket(f, 4, 0, 15), Some((0, 0.0)));
        assert_eq!(bracket(f, 4, 15, 15), Some((1, 0.5)));
        assert_eq!(bracket(f, 4, 50, 15), None); // 20 → 100 is a gap
        assert_eq!(bracket(f, 4, 100, 15), Some((3, 0.0)));
    }

    #[test]
    fn covariance_rotation_keeps_invariants_and_projects_like_the_vector() {
        let (ve, vn, c) = (0.09, 0.04, 0.012);
        let a = 0.37;
        let (re, rn, rc) = rotate_cov(ve, vn, c, a);
        assert!((re + rn - (ve + vn)).abs() < 1e-15, "trace");
        assert!(
            (re * rn - rc * rc - (ve * vn - c * c)).abs() < 1e-15,
            "determinant"
        );
        // 90°: east becomes north.
        let (qe, qn, qc) = rotate_cov(ve, vn, c, std::f64::consts::FRAC_PI_2);
        assert!((qe - vn).abs() < 1e-15 && (qn - ve).abs() < 1e-15 && (qc + c).abs() < 1e-15);
        // Variance along a unit direction u in the old axes equals that along R·u in the new.
        let u = [0.6f64, 0.8];
        let old = u[0] * u[0] * ve + 2.0 * u[0] * u[1] * c + u[1] * u[1] * vn;
        let (s, k) = a.sin_cos();
        let v = [k * u[0] - s * u[1], s * u[0] + k * u[1]];
        let new = v[0] * v[0] * re + 2.0 * v[0] * v[1] * rc + v[1] * v[1] * rn;
        assert!((old - new).abs() < 1e-15);
    }

    #[test]
    fn isolated_yaw_rate_spikes_are_dropped_and_steps_kept() {
        let w = |v: &[f64]| -> Vec<YawRate> {
            v.iter()
                .enumerate()
                .map(|(i, &r)| YawRate {
                    stamp_ns: i as i64 * 10_000_000,
                    yaw_rate_rps: r,
                })
                .collect()
        };
        let mut skipped = BTreeMap::new();
        // A spike, a NaN, then a genuine step (the value stays): only the first two go.
        let kept = drop_yaw_rate_spikes(
            &w(&[0.1, 0.1, 2.5, 0.12, f64::NAN, 0.1, 0.9, 0.9, 0.9]),
            &mut skipped,
        );
        let values: Vec<f64> = kept.iter().map(|r| r.yaw_rate_rps).collect();
        assert_eq!(values, [0.1, 0.1, 0.12, 0.1, 0.9, 0.9, 0.9]);
        assert_eq!(skipped.get("yaw rate spike"), Some(&2));
    }

    #[test]
    fn yaw_unwraps_across_pi() {
        let h = |t: i64, y: f64| Heading {
            stamp_ns: t,
            roll_rad: 0.0,
            pitch_rad: 0.0,
            yaw_rad: y,
            var_yaw_rad2: 0.0,
        };
        let a = unwrap_headings(&[h(0, 3.1), h(10, -3.1), h(20, -2.9)]);
        let pi2 = std::f64::consts::TAU;
        assert!((a[1].yaw_rad - (pi2 - 3.1)).abs() < 1e-12);
        assert!((a[2].yaw_rad - (pi2 - 2.9)).abs() < 1e-12);
        assert!(
            (wrap_pi(lerp(a[0].yaw_rad, a[1].yaw_rad, 0.5)) - std::f64::consts::PI).abs() < 1e-12
        );
    }

    /// A trajectory spilled into files answers every query bit for bit as the one in
    /// memory, and holds its series in the files.
    #[test]
    fn spilled_series_answer_as_in_memory() {
        let n = 2000i64;
        let base: Vec<BaseSample> = (0..n)
            .map(|i| BaseSample {
                t_ns: i * 100_000_000,
                e_m: (i as f64 * 0.37).sin() * 50.0,
                n_m: i as f64 * 1.3,
                u_m: 40.0 + (i % 7) as f64,
                sigma_e_m: 0.02 + (i % 5) as f64 * 0.01,
                sigma_n_m: 0.03,
                cov_en_m2: 1e-4,
                conv_rad: 0.01,
            })
            .collect();
        let att: Vec<AttSample> = (0..n)
            .map(|i| AttSample {
                t_ns: i * 100_000_000 + 3,
                roll_rad: 0.001 * (i % 3) as f64,
                pitch_rad: -0.002,
                yaw_rad: i as f64 * 0.01,
                sigma_yaw_rad: 0.005,
            })
            .collect();
        let speeds: Vec<Speed> = (0..10 * n)
            .map(|i| Speed {
                stamp_ns: i * 10_000_000,
                speed_mps: 10.0 + (i as f64 * 0.01).cos(),
            })
            .collect();
        let yaw_rates: Vec<YawRate> = (0..10 * n)
            .map(|i| YawRate {
                stamp_ns: i * 10_000_000 + 1,
                yaw_rate_rps: (i as f64 * 0.003).sin() * 0.1,
            })
            .collect();
        let memory = Trajectory {
            base: base.into(),
            att: att.into(),
            speeds: speeds.into(),
            yaw_rates: yaw_rates.into(),
            max_gap_ns: 150_000_000,
            skipped: BTreeMap::new(),
        };
        let mut spilled = memory.clone();
        let dir = tempfile::tempdir().unwrap();
        spilled.spill_into(dir.path()).unwrap();
        assert_eq!(format!("{:?}", spilled.speeds), "20000 records in file");
        assert_eq!(format!("{:?}", memory.speeds), "20000 records in memory");
        // Unnamed: nothing is left in the folder.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
        let posed = (0..n * 100)
            .filter(|k| memory.pose_at(k * 2_000_001).is_some())
            .count();
        assert!(posed > 45 * n as usize, "{posed}");
        for k in -5..(n * 100 + 5) {
            let t = k * 2_000_001;
            assert_eq!(spilled.pose_at(t), memory.pose_at(t), "{t}");
            assert_eq!(spilled.speed_at(t), memory.speed_at(t), "{t}");
            assert_eq!(spilled.yaw_rate_at(t), memory.yaw_rate_at(t), "{t}");
        }
        assert_eq!(spilled.span_ns(), memory.span_ns());
        assert_eq!(
            spilled.spans_refused_ns(0.001),
            memory.spans_refused_ns(0.001)
        );
    }
}
