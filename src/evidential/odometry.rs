//! CAN odometry for the road-grid mapper (paper section 7): an extended Kalman filter on the
//! Constant Turn Rate and Velocity model, state `[x, y, yaw, v, yaw_rate]` (m, m, rad, m/s,
//! rad/s) in a local odometry frame, fed by CAN speed and yaw-rate readings; and the sensor
//! motion between two base_link poses that the mapper reprojects its grid by.

use serde::{Deserialize, Serialize};

/// Pose of the new sensor frame expressed in the previous one (what the grid must be moved by):
/// a point q in the new frame is R(dyaw)·q + (dx, dy) in the previous one.
#[derive(Debug, Clone, Copy, Default)]
pub struct EgoMotion {
    pub dx_m: f64,
    pub dy_m: f64,
    pub dyaw_rad: f64,
}

/// `[mapper.odometry]` section: process and measurement noise of the CAN odometry.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OdometryConfig {
    /// σ of the longitudinal acceleration (white noise driving the speed), m/s². Default 1.0.
    pub accel_sigma_mps2: f64,
    /// σ of the yaw acceleration (white noise driving the yaw rate), rad/s². Default 0.5.
    pub yaw_accel_sigma_rps2: f64,
    /// σ of the initial speed estimate, m/s. Default 5.
    pub initial_speed_sigma_mps: f64,
    /// σ of the initial yaw-rate estimate, rad/s. Default 0.5.
    pub initial_yaw_rate_sigma_rps: f64,
    /// σ of one CAN speed reading, m/s (the variance passed to `update_speed`). Default 0.1.
    pub speed_sigma_mps: f64,
    /// σ of one CAN yaw-rate reading, rad/s (the variance passed to `update_yaw_rate`).
    /// Default 0.005.
    pub yaw_rate_sigma_rps: f64,
}

impl Default for OdometryConfig {
    fn default() -> Self {
        OdometryConfig {
            accel_sigma_mps2: 1.0,
            yaw_accel_sigma_rps2: 0.5,
            initial_speed_sigma_mps: 5.0,
            initial_yaw_rate_sigma_rps: 0.5,
            speed_sigma_mps: 0.1,
            yaw_rate_sigma_rps: 0.005,
        }
    }
}

impl OdometryConfig {
    pub fn validate(&self) -> Result<(), String> {
        for (name, v) in [
            ("accel_sigma_mps2", self.accel_sigma_mps2),
            ("yaw_accel_sigma_rps2", self.yaw_accel_sigma_rps2),
            ("initial_speed_sigma_mps", self.initial_speed_sigma_mps),
            (
                "initial_yaw_rate_sigma_rps",
                self.initial_yaw_rate_sigma_rps,
            ),
            ("speed_sigma_mps", self.speed_sigma_mps),
            ("yaw_rate_sigma_rps", self.yaw_rate_sigma_rps),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!(
                    "odometry.{name} = {v}, expected a positive standard deviation"
                ));
            }
        }
        Ok(())
    }
}

/// State `[x_m, y_m, yaw_rad, v_mps, yaw_rate_rps]`.
pub type CtrvState = [f64; 5];
type Mat5 = [[f64; 5]; 5];

/// Exact CTRV motion over `dt_s` (constant v and yaw rate: an arc of radius v/ω; below
/// |ω·dt| = 1e-3, where the closed form loses digits to cancellation, its series to (ω·dt)³,
/// which also gives the straight line at ω = 0).
pub fn ctrv_step(s: &CtrvState, dt_s: f64) -> CtrvState {
    let [x, y, yaw, v, w] = *s;
    let wdt = w * dt_s;
    let (dx, dy) = if wdt.abs() > 1e-3 {
        (
            v / w * ((yaw + wdt).sin() - yaw.sin()),
            v / w * (yaw.cos() - (yaw + wdt).cos()),
        )
    } else {
        let (sy, cy) = yaw.sin_cos();
        let (a2, a3) = (wdt * wdt / 6.0, wdt * wdt * wdt / 24.0);
        (
            v * dt_s * (cy - 0.5 * wdt * sy - a2 * cy + a3 * sy),
            v * dt_s * (sy + 0.5 * wdt * cy - a2 * sy - a3 * cy),
        )
    };
    [x + dx, y + dy, yaw + wdt, v, w]
}

/// ∂ ctrv_step / ∂ state at `s` (series in ω below |ω·dt| = 1e-3, where the closed form
/// loses digits to cancellation).
pub fn ctrv_jacobian(s: &CtrvState, dt_s: f64) -> Mat5 {
    let [_, _, yaw, v, w] = *s;
    let t = dt_s;
    let wdt = w * t;
    let (s0, c0) = yaw.sin_cos();
    let (s1, c1) = (yaw + wdt).sin_cos();
    // Position as v·∫₀ᵗ (cos, sin)(yaw + ω τ) dτ; its derivatives by ω are −v·∫ τ sin and v·∫ τ cos.
    let (ix_c, ix_s, d_w_x, d_w_y) = if wdt.abs() > 1e-3 {
        let ic = (s1 - s0) / w; // ∫ cos
        let is = (c0 - c1) / w; // ∫ sin
        let itc = (t * s1 + (c1 - c0) / w) / w; // ∫ τ cos
        let its = (-t * c1 + (s1 - s0) / w) / w; // ∫ τ sin
        (ic, is, -v * its, v * itc)
    } else {
        let ic = t * c0 - 0.5 * w * t * t * s0 - w * w * t * t * t * c0 / 6.0;
        let is = t * s0 + 0.5 * w * t * t * c0 - w * w * t * t * t * s0 / 6.0;
        let itc = 0.5 * t * t * c0 - w * t * t * t * s0 / 3.0 - w * w * t.powi(4) * c0 / 8.0;
        let its = 0.5 * t * t * s0 + w * t * t * t * c0 / 3.0 - w * w * t.powi(4) * s0 / 8.0;
        (ic, is, -v * its, v * itc)
    };
    let mut f = identity();
    // ∂x/∂yaw = −v ∫ sin, ∂y/∂yaw = v ∫ cos.
    f[0][2] = -v * ix_s;
    f[1][2] = v * ix_c;
    f[0][3] = ix_c;
    f[1][3] = ix_s;
    f[0][4] = d_w_x;
    f[1][4] = d_w_y;
    f[2][4] = t;
    f
}

/// a·b.
fn mul(a: &Mat5, b: &Mat5) -> Mat5 {
    std::array::from_fn(|i| std::array::from_fn(|j| (0..5).map(|k| a[i][k] * b[k][j]).sum()))
}

/// a·bᵀ.
fn mul_bt(a: &Mat5, b: &Mat5) -> Mat5 {
    std::array::from_fn(|i| std::array::from_fn(|j| (0..5).map(|k| a[i][k] * b[j][k]).sum()))
}

fn identity() -> Mat5 {
    let mut m = [[0.0; 5]; 5];
    for (i, row) in m.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    m
}

/// Extended Kalman filter on the CTRV model.
#[derive(Debug, Clone)]
pub struct CtrvEkf {
    state: CtrvState,
    cov: Mat5,
    accel_var: f64,
    yaw_accel_var: f64,
}

impl CtrvEkf {
    /// At the origin of its odometry frame (x = y = yaw = 0, exactly known), speed and yaw
    /// rate 0 with the configured initial uncertainty.
    pub fn new(cfg: &OdometryConfig) -> Self {
        let mut cov = [[0.0; 5]; 5];
        cov[3][3] = cfg.initial_speed_sigma_mps.powi(2);
        cov[4][4] = cfg.initial_yaw_rate_sigma_rps.powi(2);
        CtrvEkf {
            state: [0.0; 5],
            cov,
            accel_var: cfg.accel_sigma_mps2.powi(2),
            yaw_accel_var: cfg.yaw_accel_sigma_rps2.powi(2),
        }
    }

    /// Replace the state and its covariance (e.g. a known initial speed).
    pub fn set_state(&mut self, state: CtrvState, cov: [[f64; 5]; 5]) {
        self.state = state;
        self.cov = cov;
    }

    pub fn state(&self) -> CtrvState {
        self.state
    }

    pub fn covariance(&self) -> [[f64; 5]; 5] {
        self.cov
    }

    /// Advance by `dt_s` (ignored unless finite and positive): exact CTRV mean, P = F P Fᵀ + Q
    /// with the accelerations as white noise entering through G = [½dt²cos, ½dt²sin, 0, dt, 0;
    /// 0, 0, ½dt², 0, dt]ᵀ.
    pub fn predict(&mut self, dt_s: f64) {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return;
        }
        let f = ctrv_jacobian(&self.state, dt_s);
        let (s, c) = self.state[2].sin_cos();
        self.state = ctrv_step(&self.state, dt_s);
        let mut p = mul_bt(&mul(&f, &self.cov), &f);
        let h = 0.5 * dt_s * dt_s;
        let ga = [h * c, h * s, 0.0, dt_s, 0.0];
        let gw = [0.0, 0.0, h, 0.0, dt_s];
        for i in 0..5 {
            for j in 0..5 {
                p[i][j] += self.accel_var * ga[i] * ga[j] + self.yaw_accel_var * gw[i] * gw[j];
            }
        }
        self.cov = p;
    }

    /// Fuse a CAN speed reading `v_mps` of variance `var` ((m/s)²); ignored unless both are
    /// finite and `var` > 0.
    pub fn update_speed(&mut self, v_mps: f64, var: f64) {
        self.update_component(3, v_mps, var);
    }

    /// Fuse a CAN yaw-rate reading `w_rps` of variance `var` ((rad/s)²); ignored unless both
    /// are finite and `var` > 0.
    pub fn update_yaw_rate(&mut self, w_rps: f64, var: f64) {
        self.update_component(4, w_rps, var);
    }

    /// Scalar update with H = e_k (Joseph form keeps P symmetric and positive).
    fn update_component(&mut self, k: usize, z: f64, var: f64) {
        if !(z.is_finite() && var.is_finite() && var > 0.0) {
            return;
        }
        let s = self.cov[k][k] + var;
        let gain: [f64; 5] = std::array::from_fn(|i| self.cov[i][k] / s);
        let innovation = z - self.state[k];
        for (x, g) in self.state.iter_mut().zip(gain) {
            *x += g * innovation;
        }
        // P' = (I − K H) P (I − K H)ᵀ + K var Kᵀ.
        let mut a = identity();
        for (i, row) in a.iter_mut().enumerate() {
            row[k] -= gain[i];
        }
        let mut p = mul_bt(&mul(&a, &self.cov), &a);
        for (i, row) in p.iter_mut().enumerate() {
            for (j, x) in row.iter_mut().enumerate() {
                *x += gain[i] * var * gain[j];
            }
        }
        self.cov = p;
    }

    /// Base_link pose `[x_m, y_m, yaw_rad]` in the odometry frame.
    pub fn pose(&self) -> [f64; 3] {
        [self.state[0], self.state[1], self.state[2]]
    }
}

/// Motion of the sensor between two base_link poses `[x_m, y_m, yaw_rad]` (same planar frame),
/// for a LiDAR mounted at `lidar_xy_in_base_m` with its axes along base_link's: the pose of
/// the new sensor frame expressed in the previous one.
pub fn ego_motion(prev: [f64; 3], cur: [f64; 3], lidar_xy_in_base_m: [f64; 2]) -> EgoMotion {
    let sensor = |p: [f64; 3]| {
        let (s, c) = p[2].sin_cos();
        let [lx, ly] = lidar_xy_in_base_m;
        [p[0] + c * lx - s * ly, p[1] + s * lx + c * ly]
    };
    let (a, b) = (sensor(prev), sensor(cur));
    let (s, c) = prev[2].sin_cos();
    let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
    let d = cur[2] - prev[2];
    EgoMotion {
        dx_m: c * ex + s * ey,
        dy_m: -s * ex + c * ey,
        dyaw_rad: d.sin().atan2(d.cos()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn constant_speed_and_yaw_rate_drive_the_closed_form_circle() {
        let (v, w) = (8.0, 0.4); // radius 20 m
        let mut ekf = CtrvEkf::new(&OdometryConfig::default());
        let mut cov = [[0.0; 5]; 5];
        cov[3][3] = 1e-4;
        cov[4][4] = 1e-6;
        ekf.set_state([0.0, 0.0, 0.0, v, w], cov);
        for k in 1..=1000 {
            ekf.predict(0.01);
            ekf.update_speed(v, 0.01);
            ekf.update_yaw_rate(w, 1e-4);
            let t = k as f64 * 0.01;
            // Circle of radius v/ω centred at (0, v/ω): x = R sin ωt, y = R (1 − cos ωt).
            let r = v / w;
            let [x, y, yaw] = ekf.pose();
            assert!((x - r * (w * t).sin()).abs() < 1e-9, "t {t}: x {x}");
            assert!((y - r * (1.0 - (w * t).cos())).abs() < 1e-9, "t {t}: y {y}");
            assert!((yaw - w * t).abs() < 1e-12);
            assert!(((x * x + (y - r).powi(2)).sqrt() - r).abs() < 1e-9);
        }
    }

    #[test]
    fn zero_yaw_rate_is_a_straight_line() {
        let mut ekf = CtrvEkf::new(&OdometryConfig::default());
        let yaw0 = 0.7f64;
        ekf.set_state([1.0, 2.0, yaw0, 5.0, 0.0], [[0.0; 5]; 5]);
        for _ in 0..100 {
            ekf.predict(0.1);
        }
        let [x, y, yaw] = ekf.pose();
        assert!((x - (1.0 + 50.0 * yaw0.cos())).abs() < 1e-9);
        assert!((y - (2.0 + 50.0 * yaw0.sin())).abs() < 1e-9);
        assert_eq!(yaw, yaw0);
        // The series branch against the closed form written out here.
        let (v, w, yaw, dt) = (10.0, 0.99e-2, 0.3f64, 0.1);
        let a = ctrv_step(&[0.0, 0.0, yaw, v, w], dt);
        let cx = v / w * ((yaw + w * dt).sin() - yaw.sin());
        let cy = v / w * (yaw.cos() - (yaw + w * dt).cos());
        assert!((a[0] - cx).abs() < 1e-12 && (a[1] - cy).abs() < 1e-12);
    }

    #[test]
    fn jacobian_matches_central_differences() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..200 {
            let w = if rng.random_bool(0.3) {
                rng.random_range(-1e-4..1e-4)
            } else {
                rng.random_range(-1.0..1.0)
            };
            let s = [
                rng.random_range(-10.0..10.0),
                rng.random_range(-10.0..10.0),
                rng.random_range(-3.0..3.0),
                rng.random_range(0.0..20.0),
                w,
            ];
            let dt = rng.random_range(0.001..0.2);
            let f = ctrv_jacobian(&s, dt);
            for j in 0..5 {
                let h = 1e-6;
                let (mut a, mut b) = (s, s);
                a[j] += h;
                b[j] -= h;
                let (fa, fb) = (ctrv_step(&a, dt), ctrv_step(&b, dt));
                for i in 0..5 {
                    let num = (fa[i] - fb[i]) / (2.0 * h);
                    assert!(
                        (num - f[i][j]).abs() < 1e-6 * (1.0 + num.abs()),
                        "∂{i}/∂{j} at {s:?} dt {dt}: numeric {num} vs {}",
                        f[i][j]
                    );
                }
            }
        }
    }

    #[test]
    fn updates_converge_to_noisy_can_readings() {
        let (v, w) = (12.0, -0.15);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let normal = rand_distr::Normal::new(0.0, 1.0).unwrap();
        let cfg = OdometryConfig::default();
        let mut ekf = CtrvEkf::new(&cfg);
        for _ in 0..500 {
            ekf.predict(0.01);
            let nw: f64 = rng.sample(normal);
            ekf.update_yaw_rate(
                w + cfg.yaw_rate_sigma_rps * nw,
                cfg.yaw_rate_sigma_rps.powi(2),
            );
            let nv: f64 = rng.sample(normal);
            ekf.update_speed(v + cfg.speed_sigma_mps * nv, cfg.speed_sigma_mps.powi(2));
        }
        let s = ekf.state();
        let p = ekf.covariance();
        // Within 4 σ of the filter's own uncertainty, which is below the prior's.
        assert!(
            (s[3] - v).abs() < 4.0 * p[3][3].sqrt() && p[3][3].sqrt() < 0.1,
            "v {} P {}",
            s[3],
            p[3][3]
        );
        assert!(
            (s[4] - w).abs() < 4.0 * p[4][4].sqrt() && p[4][4].sqrt() < 0.01,
            "w {} P {}",
            s[4],
            p[4][4]
        );
        for (i, row) in p.iter().enumerate() {
            assert!(row[i] >= 0.0);
            for (j, x) in row.iter().enumerate() {
                assert!((x - p[j][i]).abs() < 1e-9 * (1.0 + x.abs()));
            }
        }
        // Bad readings and steps are ignored, not fused.
        ekf.update_speed(f64::NAN, 0.01);
        ekf.update_yaw_rate(0.0, -1.0);
        ekf.predict(f64::INFINITY);
        assert_eq!(ekf.state(), s);
    }

    #[test]
    fn ego_motion_maps_new_sensor_points_onto_the_same_world_points() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let lidar = [1.2, -0.3];
        for _ in 0..100 {
            let prev = [
                rng.random_range(-50.0..50.0),
                rng.random_range(-50.0..50.0),
                rng.random_range(-3.1..3.1),
            ];
            let cur = [
                prev[0] + rng.random_range(-2.0..2.0),
                prev[1] + rng.random_range(-2.0..2.0),
                prev[2] + rng.random_range(-0.3..0.3),
            ];
            let m = ego_motion(prev, cur, lidar);
            // World point of sensor-frame q for base pose p: p ∘ lidar ∘ q.
            let world = |p: [f64; 3], q: [f64; 2]| {
                let (s, c) = p[2].sin_cos();
                let (lx, ly) = (lidar[0] + q[0], lidar[1] + q[1]);
                [p[0] + c * lx - s * ly, p[1] + s * lx + c * ly]
            };
            let q = [rng.random_range(-40.0..40.0), rng.random_range(-25.0..25.0)];
            let (s, c) = m.dyaw_rad.sin_cos();
            let q_prev = [m.dx_m + c * q[0] - s * q[1], m.dy_m + s * q[0] + c * q[1]];
            let (a, b) = (world(cur, q), world(prev, q_prev));
            assert!((a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9);
        }
        let still = ego_motion([3.0, 4.0, 1.0], [3.0, 4.0, 1.0], lidar);
        assert_eq!((still.dx_m, still.dy_m, still.dyaw_rad), (0.0, 0.0, 0.0));
    }
}
