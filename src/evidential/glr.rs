//! Binary generalised-logistic-regression (GLR) classifiers over the [`features`] groups, and
//! their reading as evidential mass sources (paper section 3).
//!
//! p_R(x) = S(β0 + Σ β_j φ_j(x)) with φ_j the j-th feature standardised by the training mean
//! and standard deviation stored in the model. Per point the weights of evidence are
//! w_j = β_j φ_j(x) + α_j with Σ α_j = β0, and the mass is [`m_lr`]`(w)`; its plausibility
//! transform is p_R(x) whatever α is, α only moves mass between {R}, {¬R} and Ω.
//!
//! Standardising plays the part of the paper's instance normalisation in the last layer: the
//! features are centred on the training set, so Denœux's optimal α over the training set
//! ([`optimal_alpha`] with means 0) is the uniform split β0/d, and the L2 weight decay of the
//! training is what keeps Σ_i Σ_j (β_j φ_j + α_j)² small (paper eq. wdres). α from other scans
//! (validation or unlabelled ones, whose feature means are not 0) is the paper's second option.
//!
//! [`features`]: super::features

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::features::FeatureSet;
use super::mass::{m_lr, Mass};

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GlrError {
    #[error("{path}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: not a GLR model: {message}")]
    Format { path: String, message: String },
    #[error("{path}: invalid GLR model: {message}")]
    Invalid { path: String, message: String },
    #[error("training data: {found} feature values for {points} points, expected {expected}")]
    Shape {
        points: usize,
        expected: usize,
        found: usize,
    },
    #[error("training data: no points")]
    NoData,
    #[error("training data: point {index} has a non-finite feature or target outside [0, 1]")]
    BadValue { index: usize },
}

/// `[classify]` section: training of the GLR point classifiers (`labeler classify`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ClassifyConfig {
    /// L2 weight decay λ on β (standardised features; mean cross-entropy + λ/2·|β|²), ≥ 0.
    /// Default 0.0001 (the paper's weight decay). `--l2` overrides.
    pub l2: f64,
    /// Most training points; larger training splits are subsampled evenly per scan, seeded.
    /// Default 300000. `--max-points` overrides.
    pub max_points: usize,
    /// Seed of the subsampling. Default 0.
    pub seed: u64,
    /// Most Newton iterations, ≥ 1. Default 50.
    pub max_iter: usize,
}

impl Default for ClassifyConfig {
    fn default() -> Self {
        ClassifyConfig {
            l2: 1e-4,
            max_points: 300_000,
            seed: 0,
            max_iter: 50,
        }
    }
}

impl ClassifyConfig {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.l2.is_finite() && self.l2 >= 0.0) {
            return Err(format!("l2 = {}, expected a finite value ≥ 0", self.l2));
        }
        if self.max_points == 0 {
            return Err("max_points = 0, expected at least 1".into());
        }
        if self.max_iter == 0 {
            return Err("max_iter = 0, expected at least 1".into());
        }
        Ok(())
    }
}

/// Denœux (2019) optimal α (paper eq. best_a) from the feature means φ̄ over any set of scans:
/// α_j = β0/d + (1/d) Σ_q β_q φ̄_q − β_j φ̄_j. It minimises Σ_i Σ_j (β_j φ_j(x_i) + α_j)² under
/// Σ α_j = β0 (the means are all that problem depends on).
pub fn optimal_alpha(beta0: f64, beta: &[f64], feature_means: &[f64]) -> Vec<f64> {
    let d = beta.len().min(feature_means.len());
    if d == 0 {
        return Vec::new();
    }
    let df = d as f64;
    let s: f64 = (0..d).map(|q| beta[q] * feature_means[q]).sum();
    (0..d)
        .map(|j| beta0 / df + s / df - beta[j] * feature_means[j])
        .collect()
}

/// What the model was trained on (kept in its JSON for provenance).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(default)]
pub struct TrainedOn {
    /// Dataset folder.
    pub dataset: String,
    /// Training scans read.
    pub scans: usize,
    /// Points the fit used (after subsampling).
    pub points: usize,
    /// L2 weight decay λ.
    pub l2: f64,
    /// Subsampling seed.
    pub seed: u64,
    /// Newton iterations.
    pub iterations: usize,
    /// Final mean cross-entropy (nats, without the L2 term).
    pub loss: f64,
}

/// A trained GLR classifier, as saved to JSON.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GlrModel {
    /// Always "glr".
    pub kind: String,
    /// Format version, 1.
    pub version: u32,
    pub features: FeatureSet,
    /// Must equal `features.names()`.
    pub feature_names: Vec<String>,
    /// Training mean of each raw feature.
    pub mean: Vec<f64>,
    /// Training standard deviation of each raw feature (1 for a constant one).
    pub std: Vec<f64>,
    pub beta0: f64,
    pub beta: Vec<f64>,
    /// Σ α_j = β0.
    pub alpha: Vec<f64>,
    /// "training", "validation" or "none" (uniform β0/d).
    pub alpha_from: String,
    pub trained_on: TrainedOn,
}

/// How a fit went.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FitReport {
    pub iterations: usize,
    /// Mean cross-entropy, nats, without the L2 term.
    pub loss: f64,
    /// Largest gradient component at the end.
    pub gradient: f64,
    pub converged: bool,
}

/// Mean cross-entropy with soft targets from logits: ln(1 + e^z) − y·z, stably.
#[inline]
fn xent(z: f64, y: f64) -> f64 {
    let softplus = if z > 0.0 {
        z + (-z).exp().ln_1p()
    } else {
        z.exp().ln_1p()
    };
    softplus - y * z
}

#[inline]
fn sigmoid(z: f64) -> f64 {
    if z >= 0.0 {
        1.0 / (1.0 + (-z).exp())
    } else {
        let e = z.exp();
        e / (1.0 + e)
    }
}

/// Solve A x = b for a symmetric positive definite A (n×n, row-major) by Cholesky; None when
/// A is not positive definite.
fn cholesky_solve(a: &[f64], b: &[f64], n: usize) -> Option<Vec<f64>> {
    let mut l = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..=i {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= l[i * n + k] * l[j * n + k];
            }
            if i == j {
                if s <= 0.0 || !s.is_finite() {
                    return None;
                }
                l[i * n + i] = s.sqrt();
            } else {
                l[i * n + j] = s / l[j * n + j];
            }
        }
    }
    let mut y = vec![0.0; n];
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= l[i * n + k] * y[k];
        }
        y[i] = s / l[i * n + i];
    }
    let mut x = vec![0.0; n];
    for i in (0..n).rev() {
        let mut s = y[i];
        for k in i + 1..n {
            s -= l[k * n + i] * x[k];
        }
        x[i] = s / l[i * n + i];
    }
    Some(x)
}

/// Objective (mean cross-entropy + λ/2·|β|²) and plain mean cross-entropy at θ = (β0, β).
fn objective(x: &[f64], y: &[f64], d: usize, theta: &[f64], l2: f64) -> (f64, f64) {
    let n = y.len();
    let mut loss = 0.0;
    for i in 0..n {
        let xi = &x[i * d..][..d];
        let z = theta[0] + xi.iter().zip(&theta[1..]).map(|(a, b)| a * b).sum::<f64>();
        loss += xent(z, y[i]);
    }
    let ce = loss / n as f64;
    let reg = 0.5 * l2 * theta[1..].iter().map(|b| b * b).sum::<f64>();
    (ce + reg, ce)
}

/// Logistic regression by Newton's method with backtracking, on already standardised features
/// `x` (n × d row-major) and soft targets `y` in [0, 1]; L2 weight decay λ on β (not β0).
/// Deterministic. Returns (β0, β, report).
pub fn fit_logistic(
    x: &[f64],
    y: &[f64],
    d: usize,
    l2: f64,
    max_iter: usize,
) -> Result<(f64, Vec<f64>, FitReport), GlrError> {
    let n = y.len();
    if n == 0 {
        return Err(GlrError::NoData);
    }
    if x.len() != n * d {
        return Err(GlrError::Shape {
            points: n,
            expected: n * d,
            found: x.len(),
        });
    }
    if let Some(index) = (0..n)
        .find(|&i| !(0.0..=1.0).contains(&y[i]) || x[i * d..][..d].iter().any(|v| !v.is_finite()))
    {
        return Err(GlrError::BadValue { index });
    }
    let p1 = d + 1;
    let nf = n as f64;
    let mut theta = vec![0.0; p1];
    // Start at the prior log-odds: one Newton step less and no early overshoot.
    let ybar = (y.iter().sum::<f64>() / nf).clamp(1e-6, 1.0 - 1e-6);
    theta[0] = (ybar / (1.0 - ybar)).ln();
    let (mut obj, mut ce) = objective(x, y, d, &theta, l2);
    let mut report = FitReport {
        iterations: 0,
        loss: ce,
        gradient: f64::INFINITY,
        converged: false,
    };
    let mut xi1 = vec![0.0; p1];
    for it in 0..max_iter {
        let mut g = vec![0.0; p1];
        let mut h = vec![0.0; p1 * p1];
        for i in 0..n {
            xi1[0] = 1.0;
            xi1[1..].copy_from_slice(&x[i * d..][..d]);
            let z: f64 = xi1.iter().zip(&theta).map(|(a, b)| a * b).sum();
            let p = sigmoid(z);
            let r = p - y[i];
            let wgt = p * (1.0 - p);
            for a in 0..p1 {
                g[a] += r * xi1[a];
                let wa = wgt * xi1[a];
                for b in 0..=a {
                    h[a * p1 + b] += wa * xi1[b];
                }
            }
        }
        for a in 0..p1 {
            g[a] /= nf;
            for b in 0..=a {
                h[a * p1 + b] /= nf;
                h[b * p1 + a] = h[a * p1 + b];
            }
        }
        for a in 1..p1 {
            g[a] += l2 * theta[a];
            h[a * p1 + a] += l2;
        }
        // A tiny ridge keeps the solve defined on separable or constant data.
        for a in 0..p1 {
            h[a * p1 + a] += 1e-12;
        }
        let gmax = g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        report.gradient = gmax;
        report.iterations = it;
        if gmax < 1e-9 {
            report.converged = true;
            break;
        }
        let step = match cholesky_solve(&h, &g, p1) {
            Some(s) => s,
            None => g.clone(),
        };
        let slope: f64 = -g.iter().zip(&step).map(|(a, b)| a * b).sum::<f64>();
        let mut t = 1.0;
        let mut accepted = false;
        for _ in 0..40 {
            let cand: Vec<f64> = theta.iter().zip(&step).map(|(a, s)| a - t * s).collect();
            let (o, c) = objective(x, y, d, &cand, l2);
            if o <= obj + 1e-4 * t * slope {
                let gain = obj - o;
                theta = cand;
                obj = o;
                ce = c;
                accepted = true;
                report.iterations = it + 1;
                if gain.abs() < 1e-14 * obj.abs().max(1.0) {
                    report.converged = true;
                }
                break;
            }
            t *= 0.5;
        }
        if !accepted || report.converged {
            report.converged = true;
            break;
        }
    }
    report.loss = ce;
    Ok((theta[0], theta[1..].to_vec(), report))
}

/// Mean and standard deviation of each column of `x` (n × d); a constant column gets std 1.
pub fn column_stats(x: &[f64], d: usize) -> (Vec<f64>, Vec<f64>) {
    let n = x.len().checked_div(d).unwrap_or(0);
    let mut mean = vec![0.0; d];
    let mut m2 = vec![0.0; d];
    for i in 0..n {
        for j in 0..d {
            mean[j] += x[i * d + j];
        }
    }
    for m in &mut mean {
        *m /= n.max(1) as f64;
    }
    for i in 0..n {
        for j in 0..d {
            m2[j] += (x[i * d + j] - mean[j]).powi(2);
        }
    }
    let std = m2
        .iter()
        .map(|s| {
            let sd = (s / n.max(1) as f64).sqrt();
            if sd > 1e-12 && sd.is_finite() {
                sd
            } else {
                1.0
            }
        })
        .collect();
    (mean, std)
}

/// Train a GLR model on raw features `x` (n × set.dim(), from [`super::features::compute`]) and
/// soft targets p_road; α from the training means ("training"; the uniform split, see the
/// module docs).
pub fn train(
    set: FeatureSet,
    x: &[f64],
    y: &[f64],
    l2: f64,
    max_iter: usize,
) -> Result<(GlrModel, FitReport), GlrError> {
    let d = set.dim();
    if x.len() != y.len() * d {
        return Err(GlrError::Shape {
            points: y.len(),
            expected: y.len() * d,
            found: x.len(),
        });
    }
    let (mean, std) = column_stats(x, d);
    let xs: Vec<f64> = x
        .iter()
        .enumerate()
        .map(|(k, v)| (v - mean[k % d]) / std[k % d])
        .collect();
    let (beta0, beta, report) = fit_logistic(&xs, y, d, l2, max_iter)?;
    let (phi_mean, _) = column_stats(&xs, d);
    let alpha = optimal_alpha(beta0, &beta, &phi_mean);
    let model = GlrModel {
        kind: "glr".into(),
        version: 1,
        features: set,
        feature_names: set.names().iter().map(|s| s.to_string()).collect(),
        mean,
        std,
        beta0,
        beta,
        alpha,
        alpha_from: "training".into(),
        trained_on: TrainedOn {
            points: y.len(),
            l2,
            iterations: report.iterations,
            loss: report.loss,
            ..TrainedOn::default()
        },
    };
    Ok((model, report))
}

impl GlrModel {
    pub fn dim(&self) -> usize {
        self.beta.len()
    }

    /// Standardised features φ of one point's raw features.
    #[inline]
    pub fn standardise(&self, raw: &[f64], phi: &mut [f64]) {
        for j in 0..self.dim() {
            phi[j] = (raw[j] - self.mean[j]) / self.std[j];
        }
    }

    /// Weights of evidence w_j = β_j φ_j + α_j of one point's raw features.
    #[inline]
    pub fn weights(&self, raw: &[f64], w: &mut [f64]) {
        for j in 0..self.dim() {
            w[j] = self.beta[j] * (raw[j] - self.mean[j]) / self.std[j] + self.alpha[j];
        }
    }

    /// p_R = S(β0 + Σ β_j φ_j).
    pub fn probability(&self, raw: &[f64]) -> f64 {
        let z = self.beta0
            + raw
                .iter()
                .zip(&self.mean)
                .zip(&self.std)
                .zip(&self.beta)
                .map(|(((x, m), s), b)| b * (x - m) / s)
                .sum::<f64>();
        sigmoid(z)
    }

    /// m_LR of one point and its internal conflict K.
    pub fn mass(&self, raw: &[f64]) -> (Mass, f64) {
        let mut w = [0.0f64; 64];
        let d = self.dim().min(64);
        self.weights(raw, &mut w[..d]);
        m_lr(&w[..d])
    }

    /// Replace α by Denœux's optimum over scans whose raw feature means are `raw_means`
    /// (`from` names them, e.g. "validation").
    pub fn set_alpha_from_means(&mut self, raw_means: &[f64], from: &str) {
        let phi: Vec<f64> = (0..self.dim())
            .map(|j| {
                (raw_means.get(j).copied().unwrap_or(self.mean[j]) - self.mean[j]) / self.std[j]
            })
            .collect();
        self.alpha = optimal_alpha(self.beta0, &self.beta, &phi);
        self.alpha_from = from.to_string();
    }

    /// α_j = β0/d: no optimisation.
    pub fn set_alpha_uniform(&mut self) {
        let d = self.dim().max(1) as f64;
        self.alpha = vec![self.beta0 / d; self.dim()];
        self.alpha_from = "none".into();
    }

    /// Check kind, version, names and lengths against the feature set, finiteness and Σα = β0;
    /// `path` names the file in the error.
    pub fn validate(&self, path: &str) -> Result<(), GlrError> {
        let bad = |message: String| GlrError::Invalid {
            path: path.to_string(),
            message,
        };
        if self.kind != "glr" {
            return Err(bad(format!("kind {:?}, expected \"glr\"", self.kind)));
        }
        if self.version != 1 {
            return Err(bad(format!("version {}, expected 1", self.version)));
        }
        let names = self.features.names();
        if self.feature_names.len() != names.len()
            || self.feature_names.iter().zip(names).any(|(a, b)| a != b)
        {
            return Err(bad(format!(
                "feature_names {:?}, expected {:?} for features {:?}",
                self.feature_names,
                names,
                self.features.name()
            )));
        }
        let d = names.len();
        for (what, v) in [
            ("mean", &self.mean),
            ("std", &self.std),
            ("beta", &self.beta),
            ("alpha", &self.alpha),
        ] {
            if v.len() != d {
                return Err(bad(format!("{what} has {} values, expected {d}", v.len())));
            }
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(bad(format!("{what}[{i}] = {} is not finite", v[i])));
            }
        }
        if let Some(i) = self.std.iter().position(|&s| s <= 0.0) {
            return Err(bad(format!("std[{i}] = {}, expected > 0", self.std[i])));
        }
        if !self.beta0.is_finite() {
            return Err(bad(format!("beta0 = {} is not finite", self.beta0)));
        }
        let sum: f64 = self.alpha.iter().sum();
        if (sum - self.beta0).abs() > 1e-6 * self.beta0.abs().max(1.0) {
            return Err(bad(format!(
                "alpha sums to {sum}, expected beta0 = {}",
                self.beta0
            )));
        }
        Ok(())
    }

    /// Equal up to a relative `tol` on every number (JSON parsing is exact to one ulp only).
    pub fn same_within(&self, other: &GlrModel, tol: f64) -> bool {
        let close = |a: f64, b: f64| (a - b).abs() <= tol * a.abs().max(b.abs()).max(1e-300);
        let vclose = |a: &[f64], b: &[f64]| {
            a.len() == b.len() && a.iter().zip(b).all(|(x, y)| close(*x, *y))
        };
        self.kind == other.kind
            && self.version == other.version
            && self.features == other.features
            && self.feature_names == other.feature_names
            && self.alpha_from == other.alpha_from
            && close(self.beta0, other.beta0)
            && vclose(&self.mean, &other.mean)
            && vclose(&self.std, &other.std)
            && vclose(&self.beta, &other.beta)
            && vclose(&self.alpha, &other.alpha)
            && self.trained_on.dataset == other.trained_on.dataset
            && self.trained_on.points == other.trained_on.points
    }

    /// Parse and validate a model from JSON text.
    pub fn from_json(text: &str, path: &str) -> Result<GlrModel, GlrError> {
        let m: GlrModel = serde_json::from_str(text).map_err(|e| GlrError::Format {
            path: path.to_string(),
            message: e.to_string(),
        })?;
        m.validate(path)?;
        Ok(m)
    }

    pub fn load(path: &Path) -> Result<GlrModel, GlrError> {
        let shown = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| GlrError::Io {
            path: shown.clone(),
            source,
        })?;
        Self::from_json(&text, &shown)
    }

    /// Write as pretty JSON, atomically.
    pub fn save(&self, path: &Path) -> Result<(), GlrError> {
        let shown = path.display().to_string();
        let text = serde_json::to_string_pretty(self).map_err(|e| GlrError::Format {
            path: shown.clone(),
            message: e.to_string(),
        })?;
        crate::dataset::write_atomic(path, |w| {
            use std::io::Write;
            w.write_all(text.as_bytes())?;
            w.write_all(b"\n")
        })
        .map_err(|source| GlrError::Io {
            path: shown,
            source,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn optimal_alpha_sums_to_beta0_and_minimises_the_paper_objective() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (n, d) = (300, 4);
        let phi: Vec<f64> = (0..n * d)
            .map(|k| rng.random_range(-1.0..3.0) + (k % d) as f64)
            .collect();
        let beta = [0.7, -1.3, 0.2, 2.0];
        let beta0 = -0.4;
        let (means, _) = column_stats(&phi, d);
        let alpha = optimal_alpha(beta0, &beta, &means);
        assert!((alpha.iter().sum::<f64>() - beta0).abs() < 1e-12);
        let f = |a: &[f64]| -> f64 {
            (0..n)
                .map(|i| {
                    (0..d)
                        .map(|j| (beta[j] * phi[i * d + j] + a[j]).powi(2))
                        .sum::<f64>()
                })
                .sum()
        };
        let best = f(&alpha);
        for _ in 0..200 {
            // A perturbation that keeps Σα = β0.
            let mut p: Vec<f64> = (0..d).map(|_| rng.random_range(-0.5..0.5)).collect();
            let m = p.iter().sum::<f64>() / d as f64;
            p.iter_mut().for_each(|v| *v -= m);
            let other: Vec<f64> = alpha.iter().zip(&p).map(|(a, b)| a + b * 0.1).collect();
            assert!(f(&other) > best, "{other:?} beats {alpha:?}");
        }
    }

    /// Newton's fit against the truth of data drawn from a known logistic model, and the
    /// gradient of the objective at the optimum is 0.
    #[test]
    fn newton_recovers_a_known_logistic_model() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let (n, d) = (20_000, 3);
        let truth = [1.5, -2.0, 0.5];
        let b0 = 0.3;
        let x: Vec<f64> = (0..n * d).map(|_| rng.random_range(-1.0..1.0)).collect();
        let y: Vec<f64> = (0..n)
            .map(|i| {
                let z = b0 + (0..d).map(|j| truth[j] * x[i * d + j]).sum::<f64>();
                (rng.random_range(0.0..1.0) < sigmoid(z)) as u8 as f64
            })
            .collect();
        let (beta0, beta, rep) = fit_logistic(&x, &y, d, 0.0, 50).unwrap();
        assert!(rep.converged && rep.iterations < 15, "{rep:?}");
        assert!((beta0 - b0).abs() < 0.1, "{beta0}");
        for j in 0..d {
            assert!((beta[j] - truth[j]).abs() < 0.12, "{beta:?}");
        }
        // Soft targets equal to the model's own probabilities: the fit is exact.
        let ys: Vec<f64> = (0..n)
            .map(|i| sigmoid(b0 + (0..d).map(|j| truth[j] * x[i * d + j]).sum::<f64>()))
            .collect();
        let (beta0, beta, _) = fit_logistic(&x, &ys, d, 0.0, 50).unwrap();
        assert!(
            (beta0 - b0).abs() < 1e-6 && (beta[1] - truth[1]).abs() < 1e-6,
            "{beta:?}"
        );
        // L2 shrinks the weights.
        let (_, shrunk, _) = fit_logistic(&x, &ys, d, 0.1, 50).unwrap();
        assert!(shrunk.iter().zip(&beta).all(|(s, b)| s.abs() < b.abs()));
    }

    #[test]
    fn model_masses_match_its_probability_and_json_validates() {
        let set = FeatureSet::Intensity;
        let d = set.dim();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let n = 500;
        let x: Vec<f64> = (0..n * d).map(|_| rng.random_range(0.0..10.0)).collect();
        let y: Vec<f64> = (0..n).map(|i| (x[i * d] < 5.0) as u8 as f64).collect();
        let (model, _) = train(set, &x, &y, 1e-2, 30).unwrap();
        assert!((model.alpha.iter().sum::<f64>() - model.beta0).abs() < 1e-9);
        for i in 0..20 {
            let raw = &x[i * d..][..d];
            let (m, _) = model.mass(raw);
            assert!((m.total() - 1.0).abs() < 1e-12);
            assert!((m.plausibility_road() - model.probability(raw)).abs() < 1e-12);
        }
        let text = serde_json::to_string(&model).unwrap();
        let back = GlrModel::from_json(&text, "m.json").unwrap();
        // serde_json parses floats to within one ulp (no float_roundtrip feature).
        assert!(back.same_within(&model, 1e-15), "{back:?}");
        let mut bad = model.clone();
        bad.beta.pop();
        let e = GlrModel::from_json(&serde_json::to_string(&bad).unwrap(), "m.json").unwrap_err();
        assert!(e.to_string().contains("beta has"), "{e}");
        let mut bad = model.clone();
        bad.feature_names[0] = "range".into();
        assert!(GlrModel::from_json(&serde_json::to_string(&bad).unwrap(), "m.json").is_err());
        let text = serde_json::to_string(&model)
            .unwrap()
            .replace("\"glr\"", "\"mlp\"");
        assert!(GlrModel::from_json(&text, "m.json").is_err());
        assert!(GlrModel::from_json("{", "m.json").is_err());
    }
}
