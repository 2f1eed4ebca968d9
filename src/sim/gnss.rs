//! GNSS/INS error model: a regime (RTK fixed / float / degraded) that changes over time sets the
//! reported standard deviations; the actual error is a unit-variance first-order Gauss–Markov
//! process scaled by them, so error²/σ² averages 1 per axis whatever the regime.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quality {
    RtkFixed,
    RtkFloat,
    Degraded,
}

impl Quality {
    /// Horizontal σ (m) and heading σ (deg) of the regime.
    pub fn sigmas(self) -> (f64, f64) {
        match self {
            Quality::RtkFixed => (0.02, 0.2),
            Quality::RtkFloat => (0.3, 0.5),
            Quality::Degraded => (1.5, 2.0),
        }
    }
    /// sensor_msgs/NavSatStatus status value.
    pub fn status(self) -> i8 {
        match self {
            Quality::RtkFixed | Quality::RtkFloat => 2,
            Quality::Degraded => 0,
        }
    }
}

/// One GNSS/INS sample: reported σ and the error actually applied (ENU, m; heading, rad).
#[derive(Debug, Clone, Copy)]
pub struct GnssSample {
    pub quality: Quality,
    pub sigma_enu_m: [f64; 3],
    pub error_enu_m: [f64; 3],
    pub sigma_heading_rad: f64,
    pub error_heading_rad: f64,
}

pub struct GnssModel {
    rng: ChaCha8Rng,
    quality: Quality,
    until_s: f64,
    z: [f64; 4],
    tau_s: f64,
    last_s: Option<f64>,
}

impl GnssModel {
    /// `tau_s`: correlation time of the error.
    pub fn new(mut rng: ChaCha8Rng, tau_s: f64) -> GnssModel {
        let z = [0; 4].map(|_| StandardNormal.sample(&mut rng));
        GnssModel {
            rng,
            quality: Quality::RtkFixed,
            until_s: 0.0,
            z,
            tau_s,
            last_s: None,
        }
    }

    /// Sample at `t_s` (increasing).
    pub fn sample(&mut self, t_s: f64) -> GnssSample {
        while t_s >= self.until_s {
            let u: f64 = self.rng.random();
            let (next, mean_s) = match self.quality {
                Quality::RtkFixed if u < 0.7 => (Quality::RtkFloat, 10.0),
                Quality::RtkFixed => (Quality::Degraded, 8.0),
                Quality::RtkFloat if u < 0.7 => (Quality::RtkFixed, 40.0),
                Quality::RtkFloat => (Quality::Degraded, 8.0),
                Quality::Degraded if u < 0.6 => (Quality::RtkFloat, 10.0),
                Quality::Degraded => (Quality::RtkFixed, 40.0),
            };
            // The first regime of a drive is RTK fixed for 20–60 s.
            if self.until_s == 0.0 {
                self.until_s = self.rng.random_range(20.0..60.0);
                continue;
            }
            self.quality = next;
            let e: f64 = self.rng.random_range(1e-6..1.0);
            self.until_s += -mean_s * e.ln() + 2.0;
        }
        if let Some(last) = self.last_s {
            let phi = (-(t_s - last).max(0.0) / self.tau_s).exp();
            let k = (1.0 - phi * phi).sqrt();
            for z in &mut self.z {
                let n: f64 = StandardNormal.sample(&mut self.rng);
                *z = phi * *z + k * n;
            }
        }
        self.last_s = Some(t_s);
        let (s, sh) = self.quality.sigmas();
        let sigma = [s, s, 1.8 * s];
        let sh = sh.to_radians();
        GnssSample {
            quality: self.quality,
            sigma_enu_m: sigma,
            error_enu_m: [
                sigma[0] * self.z[0],
                sigma[1] * self.z[1],
                sigma[2] * self.z[2],
            ],
            sigma_heading_rad: sh,
            error_heading_rad: sh * self.z[3],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn error_is_consistent_with_reported_covariance() {
        let mut m = GnssModel::new(ChaCha8Rng::seed_from_u64(3), 5.0);
        let (mut nees, mut n, mut regimes) = (0.0, 0, std::collections::BTreeSet::new());
        // Two hours at 10 Hz.
        for k in 0..72_000 {
            let s = m.sample(k as f64 * 0.1);
            nees += (s.error_enu_m[0] / s.sigma_enu_m[0]).powi(2)
                + (s.error_enu_m[1] / s.sigma_enu_m[1]).powi(2);
            n += 1;
            regimes.insert(format!("{:?}", s.quality));
        }
        let mean = nees / n as f64;
        assert!((mean - 2.0).abs() < 0.25, "mean NEES {mean}");
        assert_eq!(regimes.len(), 3, "{regimes:?}");
    }

    #[test]
    fn error_is_time_correlated() {
        let mut m = GnssModel::new(ChaCha8Rng::seed_from_u64(4), 5.0);
        let z: Vec<f64> = (0..20_000)
            .map(|k| {
                let s = m.sample(k as f64 * 0.1);
                s.error_enu_m[0] / s.sigma_enu_m[0]
            })
            .collect();
        let c1: f64 = z.windows(2).map(|w| w[0] * w[1]).sum::<f64>() / z.len() as f64;
        // Lag-1 autocorrelation of a Gauss–Markov process: exp(−Δt/τ) = exp(−0.02) ≈ 0.98.
        assert!((c1 - (-0.02f64).exp()).abs() < 0.1, "{c1}");
    }
}
