//! Network model files and the networks as mass sources (paper §3).
//!
//! A model file is one safetensors file (schemas/network_model.md): the weights under the
//! PyTorch names of scripts/make_nn_fixture.py's modules (so `safetensors.torch.load_file`
//! gives a state_dict those modules load), and string metadata: kind, version, variant, width
//! divisor, input channels, normalisation, α and the training provenance. It is validated on
//! load; weights must match the variant one to one.

use std::collections::HashMap;
use std::path::Path;
use std::sync::OnceLock;

use burn::module::Module;
use burn::store::{BurnToPyTorchAdapter, ModuleSnapshot, PyTorchToBurnAdapter, SafetensorsStore};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Serialize};

use super::infer::{Evidence, FastNet};
use super::roadseg::{input_tensor, Network, Variant};
use crate::dataset::labelled::VALID;
use crate::evidential::glr::optimal_alpha;
use crate::evidential::{m_lr, Mass, MassSource};

/// Layout version of the model file.
pub const MODEL_VERSION: u32 = 1;
/// The `kind` metadata value.
pub const MODEL_KIND: &str = "network";

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum NnError {
    #[error("{path}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: not a safetensors model file: {message}")]
    Format { path: String, message: String },
    #[error("{path}: metadata {key:?}: {message}")]
    Metadata {
        path: String,
        key: &'static str,
        message: String,
    },
    #[error("{path}: weights do not fit a {variant} network: {message}")]
    Weights {
        path: String,
        variant: String,
        message: String,
    },
    #[error("{0}: its one logit is its only weight of evidence: there is no α to optimise")]
    NoAlpha(String),
    #[error("{what}: {found} values, expected {expected} ({rows} × {cols} × {channels})")]
    Shape {
        what: String,
        found: usize,
        expected: usize,
        rows: usize,
        cols: usize,
        channels: usize,
    },
}

/// Where the masses' α came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AlphaFrom {
    /// The head's InstanceNorm biases (the paper's "vanilla" masses).
    Vanilla,
    /// Denœux's optimum over the training split's valid pixels.
    Training,
    /// Denœux's optimum over other (unlabelled) scans.
    Unlabelled,
}

/// What a model file says of itself, beside its weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelInfo {
    pub variant: String,
    pub width_divisor: usize,
    /// Input channel names, in order (schemas/dataset.md names).
    pub channels: Vec<String>,
    /// "input_batchnorm": raw channels in, normalised by the network's first layer.
    pub normalisation: String,
    /// α per head channel (RoadSeg) with Σα equal to the sum of the head's biases.
    pub alpha: Vec<f64>,
    pub alpha_from: AlphaFrom,
    /// Provenance (dataset, scans, epochs, seed, validation F1…), free-form JSON.
    pub trained_on: serde_json::Value,
    /// labeler version that wrote the file.
    pub labeler: String,
}

/// A network with its description: what `--models` loads from a `.safetensors` file.
#[derive(Debug)]
pub struct NetworkModel {
    pub variant: Variant,
    pub info: ModelInfo,
    net: Network,
    /// The inference pass, built from `net` on first use.
    fast: OnceLock<FastNet>,
    name: String,
    device: Device,
}

/// The InstanceNorm's affine parameters are `weight`/`bias` in PyTorch, `gamma`/`beta` here;
/// burn-store 0.22's PyTorch adapter renames them for BatchNorm but not for InstanceNorm.
const HEAD_TO_BURN: [(&str, &str); 2] = [
    (r"^head\.norm\.weight$", "head.norm.gamma"),
    (r"^head\.norm\.bias$", "head.norm.beta"),
];
const HEAD_TO_TORCH: [(&str, &str); 2] = [
    (r"^head\.norm\.gamma$", "head.norm.weight"),
    (r"^head\.norm\.beta$", "head.norm.bias"),
];

/// Load PyTorch-named weights (a state_dict saved with `safetensors.torch.save_file`) into
/// `module`, requiring every tensor of the module and no other.
pub fn load_pytorch_weights<M: Module + ModuleSnapshot>(
    module: &mut M,
    path: &Path,
    variant: &str,
) -> Result<(), NnError> {
    let shown = path.display().to_string();
    let mut store = SafetensorsStore::from_file(path)
        .with_from_adapter(PyTorchToBurnAdapter)
        .allow_partial(true);
    for (from, to) in HEAD_TO_BURN {
        store = store.with_key_remapping(from, to);
    }
    let result = module.load_from(&mut store).map_err(|e| NnError::Format {
        path: shown.clone(),
        message: e.to_string(),
    })?;
    let mut problems = Vec::new();
    if !result.errors.is_empty() {
        problems.push(format!(
            "{} tensors of the wrong shape or type: {:?}",
            result.errors.len(),
            first(&result.errors)
        ));
    }
    if !result.missing.is_empty() {
        let names: Vec<&String> = result.missing.iter().map(|(n, _)| n).collect();
        problems.push(format!(
            "{} tensors missing: {:?}",
            names.len(),
            first(&names)
        ));
    }
    if !result.unused.is_empty() {
        problems.push(format!(
            "{} tensors not in the network: {:?}",
            result.unused.len(),
            first(&result.unused)
        ));
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(NnError::Weights {
            path: shown,
            variant: variant.to_string(),
            message: problems.join("; "),
        })
    }
}

fn first<T>(v: &[T]) -> &[T] {
    &v[..v.len().min(5)]
}

impl NetworkModel {
    /// A freshly initialised network (burn's default initialisers, seeded by the device's RNG).
    pub fn new(variant: Variant, width_divisor: usize, device: &Device) -> NetworkModel {
        let net = Network::new(variant, width_divisor, device);
        let mut model = NetworkModel {
            variant,
            info: ModelInfo {
                variant: variant.to_string(),
                width_divisor,
                channels: variant
                    .features()
                    .channel_names()
                    .iter()
                    .map(|s| s.to_string())
                    .collect(),
                normalisation: "input_batchnorm".to_string(),
                alpha: Vec::new(),
                alpha_from: AlphaFrom::Vanilla,
                trained_on: serde_json::Value::Null,
                labeler: env!("CARGO_PKG_VERSION").to_string(),
            },
            net,
            fast: OnceLock::new(),
            name: variant.to_string(),
            device: device.clone(),
        };
        model.set_alpha_vanilla();
        model
    }

    pub fn device(&self) -> &Device {
        &self.device
    }

    pub fn network(&self) -> &Network {
        &self.net
    }

    pub fn into_network(self) -> Network {
        self.net
    }

    /// Replaces the weights (a training run's best epoch).
    pub fn set_network(&mut self, net: Network) {
        self.net = net;
        self.fast = OnceLock::new();
    }

    /// The inference pass of these weights (built once).
    pub fn fast(&self) -> &FastNet {
        self.fast.get_or_init(|| FastNet::new(&self.net))
    }

    /// α = the head's biases (RoadSeg); empty for SqueezeSegV2, whose one logit is its
    /// only weight of evidence.
    pub fn set_alpha_vanilla(&mut self) {
        self.info.alpha = match &self.net {
            Network::RoadSeg(r) => r.head().biases().iter().map(|&b| b as f64).collect(),
            Network::SqueezeSegV2(_) => Vec::new(),
        };
        self.info.alpha_from = AlphaFrom::Vanilla;
    }

    /// Denœux's optimal α from the mean normalised head features φ̄_j over a set of pixels.
    pub fn set_alpha_from_means(&mut self, phi_means: &[f64], from: AlphaFrom) {
        if let Network::RoadSeg(r) = &self.net {
            let gamma: Vec<f64> = r.head().weights().iter().map(|&g| g as f64).collect();
            let beta0: f64 = r.head().biases().iter().map(|&b| b as f64).sum();
            self.info.alpha = optimal_alpha(beta0, &gamma, phi_means);
            self.info.alpha_from = from;
        }
    }

    /// Sums of the normalised head features φ_j = (w_j − β_j) / γ_j over the valid pixels of
    /// one image, and their count; None for SqueezeSegV2 (no head of weights).
    pub fn head_feature_sums(
        &self,
        image: &[f32],
        rows: usize,
        cols: usize,
        channels: usize,
    ) -> Result<Option<(Vec<f64>, u64)>, NnError> {
        let Network::RoadSeg(r) = &self.net else {
            return Ok(None);
        };
        self.check_images(&[image], rows, cols, channels)?;
        let ev = self.run(image, rows, cols, channels);
        let c = ev.channels;
        let beta = r.head().biases();
        // γ_j kept away from 0, so that φ_j = (w_j − β_j) / γ_j stays finite.
        let gamma: Vec<f32> = r
            .head()
            .weights()
            .iter()
            .map(|&g| if g.abs() > 1e-12 { g } else { 1e-12 })
            .collect();
        let mut sums = vec![0.0f64; c];
        let mut valid = 0u64;
        for (p, terms) in ev.values.chunks_exact(c).enumerate() {
            if image[p * channels + VALID] <= 0.5 {
                continue;
            }
            valid += 1;
            for (j, sum) in sums.iter_mut().enumerate() {
                *sum += ((terms[j] - beta[j]) / gamma[j]) as f64;
            }
        }
        Ok(Some((sums, valid)))
    }

    /// Denœux's optimal α from the mean head features over the valid pixels of these range
    /// images (`labeler decode --format npy` images or a dataset's scans: labels are not
    /// read). Returns the pixels averaged; an error for SqueezeSegV2.
    pub fn set_alpha_from_images(
        &mut self,
        paths: &[std::path::PathBuf],
        from: AlphaFrom,
    ) -> Result<u64, NnError> {
        let Network::RoadSeg(r) = &self.net else {
            return Err(NnError::NoAlpha(self.name.clone()));
        };
        let mut sums = vec![0.0f64; r.head().weights().len()];
        let mut n = 0u64;
        for p in paths {
            let shown = p.display().to_string();
            let format = |message: String| NnError::Format {
                path: shown.clone(),
                message,
            };
            let (shape, values) =
                crate::dataset::npy::read_npy_f32(p).map_err(|e| format(e.to_string()))?;
            if shape.len() != 3 {
                return Err(format(format!(
                    "shape {shape:?}, expected rows × cols × channels"
                )));
            }
            let (s, k) = self
                .head_feature_sums(&values, shape[0], shape[1], shape[2])
                .map_err(|e| format(e.to_string()))?
                .ok_or_else(|| NnError::NoAlpha(self.name.clone()))?;
            for (a, b) in sums.iter_mut().zip(&s) {
                *a += b;
            }
            n += k;
        }
        if n == 0 {
            return Err(NnError::Format {
                path: format!("{} images", paths.len()),
                message: "no valid pixel to average the head features over".into(),
            });
        }
        let means: Vec<f64> = sums.iter().map(|s| s / n as f64).collect();
        self.set_alpha_from_means(&means, from);
        Ok(n)
    }

    /// Save atomically (temporary name, then rename), weights under PyTorch names.
    pub fn save(&self, path: &Path) -> Result<(), NnError> {
        let shown = path.display().to_string();
        let tmp = crate::dataset::temp_path(path);
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(|source| NnError::Io {
                path: shown.clone(),
                source,
            })?;
        }
        let info = serde_json::to_string(&self.info).expect("model info serialises");
        let mut store = SafetensorsStore::from_file(&tmp)
            .with_to_adapter(BurnToPyTorchAdapter)
            .metadata("kind", MODEL_KIND)
            .metadata("version", MODEL_VERSION.to_string())
            .metadata("labeler", info);
        for (from, to) in HEAD_TO_TORCH {
            store = store.with_key_remapping(from, to);
        }
        let saved = match &self.net {
            Network::RoadSeg(n) => n.save_into(&mut store),
            Network::SqueezeSegV2(n) => n.save_into(&mut store),
        };
        let result = saved
            .map_err(|e| NnError::Format {
                path: shown.clone(),
                message: e.to_string(),
            })
            .and_then(|()| {
                // burn-store creates the file owner-only (0600); a model is shared like the
                // datasets it was trained on.
                #[cfg(unix)]
                {
                    use std::os::unix::fs::PermissionsExt;
                    let _ = std::fs::set_permissions(&tmp, std::fs::Permissions::from_mode(0o644));
                }
                std::fs::rename(&tmp, path).map_err(|source| NnError::Io {
                    path: shown.clone(),
                    source,
                })
            });
        if result.is_err() {
            let _ = std::fs::remove_file(&tmp);
        }
        result
    }

    /// Load and validate a model file.
    pub fn load(path: &Path, device: &Device) -> Result<NetworkModel, NnError> {
        let shown = path.display().to_string();
        let meta = read_metadata(path)?;
        let get = |key: &'static str| {
            meta.get(key).ok_or_else(|| NnError::Metadata {
                path: shown.clone(),
                key,
                message: "missing".to_string(),
            })
        };
        let kind = get("kind")?;
        if kind != MODEL_KIND {
            return Err(NnError::Metadata {
                path: shown,
                key: "kind",
                message: format!("{kind:?}, expected {MODEL_KIND:?}"),
            });
        }
        let version = get("version")?;
        if version.parse::<u32>().ok() != Some(MODEL_VERSION) {
            return Err(NnError::Metadata {
                path: shown,
                key: "version",
                message: format!("{version:?}, this labeler reads version {MODEL_VERSION}"),
            });
        }
        let info: ModelInfo =
            serde_json::from_str(get("labeler")?).map_err(|e| NnError::Metadata {
                path: shown.clone(),
                key: "labeler",
                message: e.to_string(),
            })?;
        let bad = |message: String| NnError::Metadata {
            path: shown.clone(),
            key: "labeler",
            message,
        };
        let variant: Variant = info.variant.parse().map_err(bad)?;
        if ![1, 2, 4].contains(&info.width_divisor) {
            return Err(bad(format!(
                "width_divisor {}, expected 1, 2 or 4",
                info.width_divisor
            )));
        }
        let want: Vec<&str> = variant.features().channel_names();
        if info.channels != want {
            return Err(bad(format!(
                "channels {:?}, a {variant} network reads {want:?}",
                info.channels
            )));
        }
        let mut net = Network::new(variant, info.width_divisor, device);
        match &mut net {
            Network::RoadSeg(n) => load_pytorch_weights(n, path, &info.variant)?,
            Network::SqueezeSegV2(n) => load_pytorch_weights(n, path, &info.variant)?,
        }
        let mut model = NetworkModel {
            variant,
            info: info.clone(),
            net,
            fast: OnceLock::new(),
            name: path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| info.variant.clone()),
            device: device.clone(),
        };
        let heads = match &model.net {
            Network::RoadSeg(r) => r.head().biases(),
            Network::SqueezeSegV2(_) => Vec::new(),
        };
        if info.alpha.len() != heads.len() || info.alpha.iter().any(|a| !a.is_finite()) {
            return Err(bad(format!(
                "alpha has {} values (finite?), the head has {} channels",
                info.alpha.len(),
                heads.len()
            )));
        }
        let beta0: f64 = heads.iter().map(|&b| b as f64).sum();
        let sum: f64 = info.alpha.iter().sum();
        if (sum - beta0).abs() > 1e-4 * beta0.abs().max(1.0) {
            return Err(bad(format!(
                "Σ alpha = {sum}, the head's biases sum to {beta0}"
            )));
        }
        model.info = info;
        Ok(model)
    }

    /// The network input of images laid out rows × cols × `channels` (dataset or decoder
    /// order, at least the 8 measured channels).
    pub fn input(
        &self,
        images: &[&[f32]],
        rows: usize,
        cols: usize,
        channels: usize,
    ) -> Result<Tensor<4>, NnError> {
        self.check_images(images, rows, cols, channels)?;
        Ok(input_tensor(
            images,
            rows,
            cols,
            channels,
            self.variant.features(),
            &self.device,
        ))
    }

    /// Images laid out rows × cols × `channels` with at least the 8 measured channels.
    fn check_images(
        &self,
        images: &[&[f32]],
        rows: usize,
        cols: usize,
        channels: usize,
    ) -> Result<(), NnError> {
        for (i, image) in images.iter().enumerate() {
            if channels < 8 || image.len() != rows * cols * channels {
                return Err(NnError::Shape {
                    what: format!("image {i}"),
                    found: image.len(),
                    expected: rows * cols * channels,
                    rows,
                    cols,
                    channels,
                });
            }
        }
        Ok(())
    }

    /// The inference pass on one checked image (rows × cols × `channels`).
    fn run(&self, image: &[f32], rows: usize, cols: usize, channels: usize) -> Evidence {
        let picked = self.variant.features().channels();
        self.fast().run(rows, cols, |k, r, c| {
            image[(r * cols + c) * channels + picked[k]]
        })
    }

    /// Per pixel (row-major) the weights of evidence the mass is read from: for RoadSeg the
    /// head's terms with α in place of the biases, for SqueezeSegV2 its one logit.
    pub fn evidence(
        &self,
        image: &[f32],
        rows: usize,
        cols: usize,
        channels: usize,
    ) -> Result<(Vec<f64>, usize), NnError> {
        self.check_images(&[image], rows, cols, channels)?;
        let ev = self.run(image, rows, cols, channels);
        Ok(match &self.net {
            Network::RoadSeg(r) => {
                let c = ev.channels;
                let shift: Vec<f64> = r
                    .head()
                    .biases()
                    .iter()
                    .zip(&self.info.alpha)
                    .map(|(b, a)| a - *b as f64)
                    .collect();
                let out = ev
                    .values
                    .chunks_exact(c)
                    .flat_map(|t| t.iter().zip(&shift).map(|(v, s)| *v as f64 + s))
                    .collect();
                (out, c)
            }
            Network::SqueezeSegV2(_) => (ev.values.into_iter().map(f64::from).collect(), 1),
        })
    }
}

/// The safetensors header's string metadata. Reads only the header (an 8-byte little-endian
/// length, then that much JSON): the weights are read once, by burn-store.
pub fn read_metadata(path: &Path) -> Result<HashMap<String, String>, NnError> {
    use std::io::Read;
    let shown = path.display().to_string();
    let io = |source| NnError::Io {
        path: shown.clone(),
        source,
    };
    let format = |message: String| NnError::Format {
        path: shown.clone(),
        message,
    };
    let mut file = std::fs::File::open(path).map_err(io)?;
    let file_len = file.metadata().map_err(io)?.len();
    let mut len = [0u8; 8];
    file.read_exact(&mut len)
        .map_err(|e| format(format!("no safetensors header length: {e}")))?;
    let len = u64::from_le_bytes(len);
    // safetensors caps its header at 100 MB.
    if len > 100_000_000 || len > file_len.saturating_sub(8) {
        return Err(format(format!(
            "header length {len} bytes, the file holds {file_len}"
        )));
    }
    let mut header = vec![0u8; len as usize];
    file.read_exact(&mut header).map_err(io)?;
    #[derive(Deserialize)]
    struct Header {
        #[serde(rename = "__metadata__", default)]
        metadata: HashMap<String, String>,
    }
    let header: Header =
        serde_json::from_slice(&header).map_err(|e| format(format!("safetensors header: {e}")))?;
    Ok(header.metadata)
}

impl MassSource for NetworkModel {
    fn name(&self) -> &str {
        &self.name
    }

    fn masses(&self, image: &[f32], rows: usize, cols: usize, channels: usize) -> Vec<Mass> {
        let mut out = vec![Mass::VACUOUS; rows * cols];
        let (w, d) = match self.evidence(image, rows, cols, channels) {
            Ok(e) => e,
            Err(e) => {
                log::warn!("{} network: {e}; all masses vacuous", self.name);
                return out;
            }
        };
        for (p, m) in out.iter_mut().enumerate() {
            if image[p * channels + VALID] > 0.5 {
                *m = m_lr(&w[p * d..][..d]).0;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::roadseg::Features;

    fn image(rows: usize, cols: usize, seed: u64) -> Vec<f32> {
        let mut s = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let mut next = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 33) as f32) / (1u64 << 31) as f32
        };
        let mut img = vec![0.0f32; rows * cols * 12];
        for px in img.chunks_exact_mut(12) {
            if next() < 0.1 {
                continue;
            }
            for (k, v) in px.iter_mut().enumerate().take(7) {
                *v = (next() - 0.5) * [30.0, 20.0, 2.0, 255.0, 40.0, 360.0, 40.0][k];
            }
            px[7] = 1.0;
        }
        img
    }

    fn sigmoid(x: f64) -> f64 {
        1.0 / (1.0 + (-x).exp())
    }

    /// The head read as a GLR: Σ_j w_j is the logit whatever α (Σα = Σβ), and the
    /// plausibility of m_LR(w) is the network's probability (paper §3).
    #[test]
    fn masses_are_the_head_read_as_a_glr() {
        let device = Device::flex();
        let mut model = NetworkModel::new(
            Variant::RoadSeg {
                features: Features::Cartesian,
                tnet: false,
            },
            4,
            &device,
        );
        let (rows, cols) = (4, 24);
        let img = image(rows, cols, 3);
        let x = model.input(&[&img], rows, cols, 12).unwrap();
        let Network::RoadSeg(net) = model.network() else {
            unreachable!()
        };
        let logits: Vec<f32> = net.forward(x.clone()).into_data().try_to_vec().unwrap();
        let phi_means = vec![
            0.3, -0.2, 0.1, 0.05, -0.4, 0.2, 0.0, 0.1, 0.3, -0.1, 0.2, 0.0, 0.1, -0.3, 0.2, 0.4,
        ];
        for alpha_from in [AlphaFrom::Vanilla, AlphaFrom::Training] {
            if alpha_from == AlphaFrom::Training {
                model.set_alpha_from_means(&phi_means, AlphaFrom::Training);
                assert_eq!(model.info.alpha.len(), 16);
            }
            let (w, d) = model.evidence(&img, rows, cols, 12).unwrap();
            assert_eq!(d, 16);
            let masses = model.masses(&img, rows, cols, 12);
            for p in 0..rows * cols {
                let sum: f64 = w[p * d..][..d].iter().sum();
                assert!(
                    (sum - logits[p] as f64).abs() < 1e-4,
                    "{sum} vs {}",
                    logits[p]
                );
                let m = masses[p];
                if img[p * 12 + 7] > 0.5 {
                    let want = sigmoid(logits[p] as f64);
                    assert!(
                        (m.plausibility_road() - want).abs() < 1e-5,
                        "{alpha_from:?}"
                    );
                    assert!((m.total() - 1.0).abs() < 1e-12);
                } else {
                    assert_eq!(m, Mass::VACUOUS);
                }
            }
        }
        // α moves mass between {R}, {¬R} and Ω: the two choices give different masses.
        let trained = model.masses(&img, rows, cols, 12);
        model.set_alpha_vanilla();
        let vanilla = model.masses(&img, rows, cols, 12);
        assert!(trained
            .iter()
            .zip(&vanilla)
            .any(|(a, b)| (a.omega - b.omega).abs() > 1e-6));
    }

    /// InstanceNorm centres every head channel over the image, so with the prior set the
    /// image's mean logit is exactly logit(p).
    #[test]
    fn the_prior_sets_the_mean_logit() {
        let device = Device::flex();
        let variant = Variant::RoadSeg {
            features: Features::Cartesian,
            tnet: false,
        };
        let mut net = Network::new(variant, 4, &device);
        net.set_prior(0.12);
        let (rows, cols) = (4, 24);
        let img = image(rows, cols, 5);
        let x = input_tensor(&[&img], rows, cols, 12, Features::Cartesian, &device);
        let logits: Vec<f32> = net.forward(x).into_data().try_to_vec().unwrap();
        let mean = logits.iter().map(|&v| v as f64).sum::<f64>() / logits.len() as f64;
        assert!((mean - (0.12f64 / 0.88).ln()).abs() < 1e-4, "{mean}");
    }

    /// The head feature sums behind the α optimum agree with φ recovered from the evidence
    /// (w_j − α_j) / γ_j, summed over the valid pixels by brute force.
    #[test]
    fn head_feature_sums_match_the_evidence() {
        let device = Device::flex();
        let model = NetworkModel::new(
            Variant::RoadSeg {
                features: Features::Cartesian,
                tnet: false,
            },
            4,
            &device,
        );
        let (rows, cols) = (4, 24);
        let img = image(rows, cols, 9);
        let (sums, n) = model
            .head_feature_sums(&img, rows, cols, 12)
            .unwrap()
            .unwrap();
        let (w, d) = model.evidence(&img, rows, cols, 12).unwrap();
        let Network::RoadSeg(r) = model.network() else {
            unreachable!()
        };
        let gamma = r.head().weights();
        let valid: Vec<usize> = (0..rows * cols).filter(|p| img[p * 12 + 7] > 0.5).collect();
        assert_eq!(n as usize, valid.len());
        for j in 0..d {
            let want: f64 = valid
                .iter()
                .map(|&p| (w[p * d + j] - model.info.alpha[j]) / gamma[j] as f64)
                .sum();
            assert!(
                (sums[j] - want).abs() < 1e-3 * want.abs().max(1.0),
                "{j}: {} vs {want}",
                sums[j]
            );
        }
    }

    #[test]
    fn model_files_round_trip_and_are_validated() {
        let device = Device::flex();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.safetensors");
        let mut model = NetworkModel::new("roadseg-cartesian-tnet".parse().unwrap(), 4, &device);
        model.info.trained_on = serde_json::json!({"dataset": "x", "scans": 3});
        model.save(&path).unwrap();
        let back = NetworkModel::load(&path, &device).unwrap();
        assert_eq!(back.info, model.info);
        let img = image(4, 24, 9);
        assert_eq!(model.masses(&img, 4, 24, 12), back.masses(&img, 4, 24, 12));
        // Only the file is left in the folder (written under a temporary name, renamed).
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);

        // Weights of one variant under another's name: refused, naming the tensors.
        let mut other = NetworkModel::new("roadseg-spherical".parse().unwrap(), 4, &device);
        other.info = model.info.clone();
        let bad = dir.path().join("bad.safetensors");
        other.save(&bad).unwrap();
        let e = NetworkModel::load(&bad, &device).unwrap_err().to_string();
        assert!(
            e.contains("bad.safetensors") && e.contains("roadseg-cartesian-tnet"),
            "{e}"
        );
        assert!(e.contains("missing") && e.contains("tnet."), "{e}");

        // An α that does not sum to the head's biases.
        let mut skewed = NetworkModel::new("roadseg-intensity".parse().unwrap(), 4, &device);
        skewed.info.alpha[0] += 1.0;
        skewed.save(&bad).unwrap();
        let e = NetworkModel::load(&bad, &device).unwrap_err().to_string();
        assert!(e.contains("Σ alpha"), "{e}");

        // A model cut inside its header: the metadata reader sees the short file.
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&bad, &bytes[..100]).unwrap();
        let e = NetworkModel::load(&bad, &device).unwrap_err();
        assert!(matches!(e, NnError::Format { .. }), "{e}");
        assert!(e.to_string().contains("bad.safetensors"), "{e}");

        // Not a model at all.
        std::fs::write(&bad, b"{\"kind\": \"glr\"}").unwrap();
        assert!(matches!(
            NetworkModel::load(&bad, &device),
            Err(NnError::Format { .. })
        ));
    }

    #[test]
    fn variant_names_round_trip() {
        for v in Variant::ALL {
            assert_eq!(v.to_string().parse::<Variant>().unwrap(), v);
        }
        let e = "roadseg-lidar".parse::<Variant>().unwrap_err();
        assert!(e.contains("roadseg-cartesian-tnet"), "{e}");
    }
}
