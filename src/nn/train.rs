//! Training a network on a labelled dataset (`labeler train`): the paper's loss, the
//! cross-entropy against the soft label P(road) over valid, not-ignored pixels, with
//! SqueezeSegV2's recipe (momentum SGD, weight decay 1e-4, step learning-rate decay), a fixed
//! seed, left/right flips, a checkpoint each epoch and the best validation F1 kept.
//!
//! Scans are read from `scans/NAME.npy` one batch at a time: memory is the model, its
//! optimiser state and one batch (2.8 MB a 32 × 1800 scan), whatever the dataset's size.

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::decay::WeightDecayConfig;
use burn::optim::momentum::MomentumConfig;
use burn::optim::{AdamConfig, GradientsParams, SgdConfig};
use burn::tensor::activation::{relu, sigmoid};
use burn::tensor::{Device, Tensor, TensorData};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use serde::{Deserialize, Serialize};

use super::model::{NetworkModel, NnError};
use super::roadseg::{Network, Variant};
use crate::dataset::labelled::{read_labelled_image, LabelledImage, IGNORE, VALID};
use crate::eval::{Binary, Scores};

const P_ROAD: usize = 9;

/// `[train]` section: how `labeler train` trains a network.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// "sgd" (momentum SGD, SqueezeSegV2's optimiser) or "adam". Default "sgd".
    pub optimizer: String,
    /// Initial learning rate. Default 0.01 (SqueezeSegV2).
    pub learning_rate: f64,
    /// SGD momentum. Default 0.9.
    pub momentum: f64,
    /// L2 weight decay on every weight. Default 0.0001 (the paper's; it keeps the head's
    /// evidence small, paper eq. wdres).
    pub weight_decay: f64,
    /// The learning rate is multiplied by this every `lr_decay_epochs`. Default 0.5.
    pub lr_decay_factor: f64,
    /// Epochs between learning-rate decays, ≥ 1. Default 10.
    pub lr_decay_epochs: usize,
    /// Scans per step, ≥ 1. Default 4 (the paper used 10 on a GPU). `--batch` overrides.
    pub batch_size: usize,
    /// Epochs. Default 10. `--epochs` overrides.
    pub epochs: usize,
    /// Seed of the initial weights, the scan order and the flips. Default 0.
    pub seed: u64,
    /// Mirror half the training scans left/right (y → −y, azimuth → 360° − azimuth, columns
    /// reversed). Default true.
    pub flip: bool,
    /// Divides every channel count (1, 2 or 4): 1 is the paper's network. Default 1.
    /// `--width-divisor` overrides.
    pub width_divisor: usize,
}

impl Default for TrainConfig {
    fn default() -> Self {
        TrainConfig {
            optimizer: "sgd".into(),
            learning_rate: 0.01,
            momentum: 0.9,
            weight_decay: 1e-4,
            lr_decay_factor: 0.5,
            lr_decay_epochs: 10,
            batch_size: 4,
            epochs: 10,
            seed: 0,
            flip: true,
            width_divisor: 1,
        }
    }
}

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TrainError {
    #[error("{path}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Scan { path: String, message: String },
    #[error("[train] {0}")]
    Config(String),
    #[error("{0}: no scans in that split (run `labeler run` first)")]
    EmptySplit(String),
    #[error(transparent)]
    Model(#[from] NnError),
}

/// One epoch's figures (a row of OUT.curves.csv).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpochRow {
    pub epoch: usize,
    pub learning_rate: f64,
    pub train_loss: f64,
    pub val_loss: f64,
    pub val_precision: f64,
    pub val_recall: f64,
    pub val_f1: f64,
    pub val_iou: f64,
    pub scans_per_s: f64,
}

/// What `--resume` reads back (OUT.train.json).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainState {
    pub variant: String,
    pub config: TrainConfig,
    pub max_scans: Option<usize>,
    pub rows: Vec<EpochRow>,
    pub best_f1: f64,
    pub best_epoch: usize,
}

pub struct TrainRequest<'a> {
    pub dataset: &'a Path,
    pub variant: Variant,
    pub out: &'a Path,
    pub max_scans: Option<usize>,
    pub resume: bool,
    pub config: TrainConfig,
}

/// Files written beside OUT.
pub fn side_files(out: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let with = |ext: &str| {
        let mut s = out.as_os_str().to_owned();
        s.push(ext);
        PathBuf::from(s)
    };
    (
        with(".checkpoint.safetensors"),
        with(".train.json"),
        with(".curves.csv"),
    )
}

/// A labelled scan of the dataset, as a training error when it cannot be read.
pub fn read_scan(dataset: &Path, name: &str) -> Result<LabelledImage, TrainError> {
    read_labelled_image(dataset, name).map_err(|e| TrainError::Scan {
        path: e.path,
        message: e.message,
    })
}

/// Names listed in DATASET/splits/SPLIT.txt.
pub fn split_names(dataset: &Path, split: &str) -> Result<Vec<String>, TrainError> {
    crate::dataset::split::read_split(dataset, split).map_err(|source| TrainError::Io {
        path: dataset
            .join("splits")
            .join(format!("{split}.txt"))
            .display()
            .to_string(),
        source,
    })
}

/// The image mirrored left/right: columns reversed, y and the azimuth mirrored.
pub fn flip(img: &LabelledImage) -> Vec<f32> {
    let (w, c) = (img.cols, img.channels);
    let mut out = vec![0.0f32; img.values.len()];
    for r in 0..img.rows {
        for col in 0..w {
            let src = &img.values[(r * w + col) * c..][..c];
            let dst = &mut out[(r * w + (w - 1 - col)) * c..][..c];
            dst.copy_from_slice(src);
            if src[VALID] > 0.5 {
                dst[1] = -src[1];
                dst[5] = (360.0 - src[5]).rem_euclid(360.0);
            }
        }
    }
    out
}

/// Soft targets and the 0/1 mask of pixels that count (valid, not ignored), [batch, 1, h, w].
fn targets(images: &[&[f32]], rows: usize, cols: usize, channels: usize) -> (Vec<f32>, Vec<f32>) {
    let plane = rows * cols;
    let mut t = Vec::with_capacity(images.len() * plane);
    let mut m = Vec::with_capacity(images.len() * plane);
    for img in images {
        for p in 0..plane {
            let px = &img[p * channels..][..channels];
            let counts = px[VALID] > 0.5 && px[IGNORE] < 0.5;
            t.push(px[P_ROAD].clamp(0.0, 1.0));
            m.push(if counts { 1.0 } else { 0.0 });
        }
    }
    (t, m)
}

/// Mean binary cross-entropy of `logits` against soft `target` over the mask (stable form:
/// max(l, 0) − l·t + log(1 + e^{−|l|})).
pub fn masked_bce(logits: Tensor<4>, target: Tensor<4>, mask: Tensor<4>) -> Tensor<1> {
    let per_pixel =
        relu(logits.clone()) - logits.clone() * target + logits.abs().neg().exp().log1p();
    let n = mask.clone().sum().clamp_min(1.0);
    (per_pixel * mask).sum() / n
}

fn tensor4(data: Vec<f32>, shape: [usize; 4], device: &Device) -> Tensor<4> {
    Tensor::from_data(TensorData::new(data, shape), device)
}

/// Mean soft label over the counted pixels of these scans (the class prior).
fn road_fraction(dataset: &Path, names: &[String]) -> Result<f64, TrainError> {
    let (mut sum, mut n) = (0.0f64, 0.0f64);
    for name in names {
        let img = read_scan(dataset, name)?;
        let (t, m) = targets(&[&img.values], img.rows, img.cols, img.channels);
        for (t, m) in t.iter().zip(&m) {
            sum += (*t * *m) as f64;
            n += *m as f64;
        }
    }
    Ok(if n > 0.0 { sum / n } else { 0.5 })
}

/// Validation: loss and the Pl > 0.5 decision against label > 0.5 over the counted pixels.
fn validate(
    net: &Network,
    model: &NetworkModel,
    dataset: &Path,
    names: &[String],
) -> Result<(f64, Binary), TrainError> {
    let device = model.device().clone();
    let mut counts = Binary::default();
    let (mut loss_sum, mut pixels) = (0.0f64, 0.0f64);
    for name in names {
        let img = read_scan(dataset, name)?;
        let x = model.input(&[&img.values], img.rows, img.cols, img.channels)?;
        let logits = net.forward(x);
        let (t, m) = targets(&[&img.values], img.rows, img.cols, img.channels);
        let shape = [1, 1, img.rows, img.cols];
        let n: f64 = m.iter().map(|&v| v as f64).sum();
        let loss = masked_bce(
            logits.clone(),
            tensor4(t.clone(), shape, &device),
            tensor4(m.clone(), shape, &device),
        )
        .into_scalar::<f32>() as f64;
        loss_sum += loss * n;
        pixels += n;
        let p: Vec<f32> = sigmoid(logits).into_data().try_to_vec().unwrap_or_default();
        for ((p, t), m) in p.iter().zip(&t).zip(&m) {
            if *m > 0.5 {
                counts.add(*p > 0.5, *t > 0.5);
            }
        }
    }
    Ok((loss_sum / pixels.max(1.0), counts))
}

/// Train, reporting each epoch to `on_epoch`; returns every epoch's row.
pub fn train(
    req: &TrainRequest<'_>,
    mut on_step: impl FnMut(usize, usize, f64),
    mut on_epoch: impl FnMut(&EpochRow),
) -> Result<TrainState, TrainError> {
    let cfg = &req.config;
    if cfg.batch_size == 0 || cfg.epochs == 0 || cfg.lr_decay_epochs == 0 {
        return Err(TrainError::Config(
            "batch_size, epochs and lr_decay_epochs must be ≥ 1".into(),
        ));
    }
    if ![1, 2, 4].contains(&cfg.width_divisor) {
        return Err(TrainError::Config(format!(
            "width_divisor {}: expected 1, 2 or 4",
            cfg.width_divisor
        )));
    }
    let mut train_names = split_names(req.dataset, "train")?;
    let val_names = split_names(req.dataset, "val")?;
    if train_names.is_empty() {
        return Err(TrainError::EmptySplit("train".into()));
    }
    if val_names.is_empty() {
        return Err(TrainError::EmptySplit("val".into()));
    }
    let mut rng = rand::rngs::StdRng::seed_from_u64(cfg.seed);
    if let Some(n) = req.max_scans {
        train_names.shuffle(&mut rng);
        train_names.truncate(n.max(1));
        train_names.sort();
    }
    let (ckpt, state_path, curves) = side_files(req.out);
    let device = Device::flex().autodiff();
    device.seed(cfg.seed);
    let inference = Device::flex();
    let mut state = TrainState {
        variant: req.variant.to_string(),
        config: cfg.clone(),
        max_scans: req.max_scans,
        rows: Vec::new(),
        best_f1: f64::NEG_INFINITY,
        best_epoch: 0,
    };
    let mut net = Network::new(req.variant, cfg.width_divisor, &device);
    if !req.resume {
        net.set_prior(road_fraction(req.dataset, &train_names)?);
    }
    if req.resume {
        let text = std::fs::read_to_string(&state_path).map_err(|source| TrainError::Io {
            path: state_path.display().to_string(),
            source,
        })?;
        state = serde_json::from_str(&text).map_err(|e| TrainError::Scan {
            path: state_path.display().to_string(),
            message: e.to_string(),
        })?;
        if state.variant != req.variant.to_string() {
            return Err(TrainError::Config(format!(
                "--resume: {} trains a {}, not a {}",
                state_path.display(),
                state.variant,
                req.variant
            )));
        }
        net = NetworkModel::load(&ckpt, &device)?.into_network();
    }
    let mut model = NetworkModel::new(req.variant, cfg.width_divisor, &inference);
    let mut sgd = SgdConfig::new()
        .with_momentum(Some(MomentumConfig::new().with_momentum(cfg.momentum)))
        .with_weight_decay(Some(WeightDecayConfig::new(cfg.weight_decay as f32)))
        .init();
    let mut adam = AdamConfig::new()
        .with_weight_decay(Some(WeightDecayConfig::new(cfg.weight_decay as f32)))
        .init();
    let use_adam = match cfg.optimizer.as_str() {
        "sgd" => false,
        "adam" => true,
        o => {
            return Err(TrainError::Config(format!(
                "optimizer {o:?}: expected sgd or adam"
            )))
        }
    };
    let first_epoch = state.rows.len() + 1;
    for epoch in first_epoch..=cfg.epochs {
        let lr = cfg.learning_rate
            * cfg
                .lr_decay_factor
                .powi(((epoch - 1) / cfg.lr_decay_epochs) as i32);
        let mut order = train_names.clone();
        let mut epoch_rng = rand::rngs::StdRng::seed_from_u64(cfg.seed ^ (epoch as u64) << 32);
        order.shuffle(&mut epoch_rng);
        let started = Instant::now();
        let (mut loss_sum, mut steps) = (0.0f64, 0usize);
        for (k, batch) in order.chunks(cfg.batch_size).enumerate() {
            let mut images = Vec::with_capacity(batch.len());
            let mut shape = (0, 0, 0);
            for name in batch {
                let img = read_scan(req.dataset, name)?;
                if shape != (0, 0, 0) && shape != (img.rows, img.cols, img.channels) {
                    return Err(TrainError::Scan {
                        path: name.clone(),
                        message: format!(
                            "{} × {} × {}, the batch's other scans are {shape:?}",
                            img.rows, img.cols, img.channels
                        ),
                    });
                }
                shape = (img.rows, img.cols, img.channels);
                images.push(if cfg.flip && rand::Rng::random_bool(&mut epoch_rng, 0.5) {
                    flip(&img)
                } else {
                    img.values
                });
            }
            let (rows, cols, channels) = shape;
            let refs: Vec<&[f32]> = images.iter().map(|v| v.as_slice()).collect();
            let x = super::roadseg::input_tensor(
                &refs,
                rows,
                cols,
                channels,
                req.variant.features(),
                &device,
            );
            let (t, m) = targets(&refs, rows, cols, channels);
            let s = [refs.len(), 1, rows, cols];
            let loss = masked_bce(
                net.forward(x),
                tensor4(t, s, &device),
                tensor4(m, s, &device),
            );
            let value = loss.clone().into_scalar::<f32>() as f64;
            let grads = GradientsParams::from_grads(loss.backward(), &net);
            net = if use_adam {
                adam.step(lr, net, grads)
            } else {
                sgd.step(lr, net, grads)
            };
            loss_sum += value;
            steps += 1;
            on_step(k + 1, order.len().div_ceil(cfg.batch_size), value);
        }
        let secs = started.elapsed().as_secs_f64();
        let valid_net = net.valid();
        let (val_loss, counts) = validate(&valid_net, &model, req.dataset, &val_names)?;
        let sc: Scores = counts.scores();
        let row = EpochRow {
            epoch,
            learning_rate: lr,
            train_loss: loss_sum / steps.max(1) as f64,
            val_loss,
            val_precision: sc.precision,
            val_recall: sc.recall,
            val_f1: sc.f1,
            val_iou: sc.iou,
            scans_per_s: order.len() as f64 / secs.max(1e-9),
        };
        on_epoch(&row);
        state.rows.push(row);
        model.set_network(valid_net);
        model.set_alpha_vanilla();
        model.info.trained_on = serde_json::json!({
            "dataset": req.dataset.display().to_string(),
            "train_scans": train_names.len(),
            "val_scans": val_names.len(),
            "epoch": epoch,
            "val_f1": sc.f1,
            "seed": cfg.seed,
            "config": cfg,
        });
        model.save(&ckpt)?;
        let f1 = if sc.f1.is_nan() { 0.0 } else { sc.f1 };
        if f1 > state.best_f1 {
            state.best_f1 = f1;
            state.best_epoch = epoch;
            model.save(req.out)?;
        }
        write_text(&state_path, &serde_json::to_string_pretty(&state).unwrap())?;
        write_text(&curves, &curves_csv(&state.rows))?;
        let png = curves.with_extension("png");
        let img = render_curves(&state.rows).map_err(|message| TrainError::Scan {
            path: png.display().to_string(),
            message,
        })?;
        let mut bytes = Vec::new();
        img.write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Png,
        )
        .map_err(|e| TrainError::Scan {
            path: png.display().to_string(),
            message: e.to_string(),
        })?;
        crate::dataset::write_atomic(&png, |w| std::io::Write::write_all(w, &bytes)).map_err(
            |source| TrainError::Io {
                path: png.display().to_string(),
                source,
            },
        )?;
    }
    Ok(state)
}

fn write_text(path: &Path, text: &str) -> Result<(), TrainError> {
    use std::io::Write;
    crate::dataset::write_atomic(path, |w| w.write_all(text.as_bytes())).map_err(|source| {
        TrainError::Io {
            path: path.display().to_string(),
            source,
        }
    })
}

/// The curves as a two-panel PNG: train and validation loss, then validation precision,
/// recall, F1 and IoU, over the epochs.
pub fn render_curves(rows: &[EpochRow]) -> Result<image::RgbImage, String> {
    use plotters::prelude::*;
    crate::evidential::metrics::register_font();
    let (w, h) = (1000u32, 800u32);
    let mut buf = vec![255u8; (w * h * 3) as usize];
    let err = |e: &dyn std::fmt::Display| e.to_string();
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let panels = root.split_evenly((2, 1));
        type Pick = fn(&EpochRow) -> f64;
        let loss: [(&str, Pick); 2] = [
            ("train loss", |r| r.train_loss),
            ("val loss", |r| r.val_loss),
        ];
        let scores: [(&str, Pick); 4] = [
            ("val precision", |r| r.val_precision),
            ("val recall", |r| r.val_recall),
            ("val F1", |r| r.val_f1),
            ("val IoU", |r| r.val_iou),
        ];
        let x1 = rows.len().max(2) as f64;
        for (panel, (title, series)) in panels
            .iter()
            .zip([("loss", &loss[..]), ("validation", &scores[..])])
        {
            let ys = rows
                .iter()
                .flat_map(|r| series.iter().map(move |(_, f)| f(r)))
                .filter(|v| v.is_finite());
            let y1 = ys.fold(0.0f64, f64::max).max(1e-6) * 1.05;
            let mut chart = ChartBuilder::on(panel)
                .caption(title, ("sans-serif", 22))
                .margin(8)
                .x_label_area_size(40)
                .y_label_area_size(70)
                .build_cartesian_2d(1.0..x1, 0.0..y1)
                .map_err(|e| err(&e))?;
            chart
                .configure_mesh()
                .x_desc("epoch")
                .label_style(("sans-serif", 14))
                .axis_desc_style(("sans-serif", 16))
                .draw()
                .map_err(|e| err(&e))?;
            for (k, (label, f)) in series.iter().enumerate() {
                let color = Palette99::pick(k).to_rgba().stroke_width(2);
                let pts: Vec<(f64, f64)> = rows
                    .iter()
                    .map(|r| (r.epoch as f64, f(r)))
                    .filter(|(_, y)| y.is_finite())
                    .collect();
                chart
                    .draw_series(LineSeries::new(pts, color))
                    .map_err(|e| err(&e))?
                    .label(*label)
                    .legend(move |(lx, ly)| PathElement::new(vec![(lx, ly), (lx + 20, ly)], color));
            }
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .label_font(("sans-serif", 14))
                .position(SeriesLabelPosition::UpperRight)
                .draw()
                .map_err(|e| err(&e))?;
        }
        root.present().map_err(|e| err(&e))?;
    }
    image::RgbImage::from_raw(w, h, buf).ok_or_else(|| "image buffer size".to_string())
}

pub fn curves_csv(rows: &[EpochRow]) -> String {
    let mut s = String::from(
        "epoch,learning_rate,train_loss,val_loss,val_precision,val_recall,val_f1,val_iou,scans_per_s\n",
    );
    for r in rows {
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{},{}\n",
            r.epoch,
            r.learning_rate,
            r.train_loss,
            r.val_loss,
            r.val_precision,
            r.val_recall,
            r.val_f1,
            r.val_iou,
            r.scans_per_s
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The loss against its closed form on a few pixels, masked ones left out.
    #[test]
    fn masked_bce_is_the_soft_cross_entropy_of_counted_pixels() {
        let device = Device::flex();
        let l = [2.0f32, -1.0, 0.5, 30.0];
        let t = [0.9f32, 0.2, 0.0, 1.0];
        let m = [1.0f32, 1.0, 0.0, 1.0];
        let got = masked_bce(
            tensor4(l.to_vec(), [1, 1, 1, 4], &device),
            tensor4(t.to_vec(), [1, 1, 1, 4], &device),
            tensor4(m.to_vec(), [1, 1, 1, 4], &device),
        )
        .into_scalar::<f32>() as f64;
        let mut want = 0.0;
        for i in [0, 1, 3] {
            let p = 1.0 / (1.0 + (-(l[i] as f64)).exp());
            let (t, p) = (t[i] as f64, p.clamp(1e-300, 1.0));
            let q = (1.0 - 1.0 / (1.0 + (-(l[i] as f64)).exp())).max(1e-300);
            want += -(t * p.ln() + (1.0 - t) * q.ln());
        }
        want /= 3.0;
        assert!((got - want).abs() < 1e-5, "{got} vs {want}");
    }

    /// Flipping twice is the identity; once, y and the azimuth mirror and columns reverse.
    #[test]
    fn flip_mirrors_the_scan() {
        let (rows, cols, channels) = (2, 5, 12);
        let mut values = vec![0.0f32; rows * cols * channels];
        for (i, v) in values.iter_mut().enumerate() {
            *v = (i % 13) as f32 + 0.5;
        }
        for p in 0..rows * cols {
            values[p * channels + VALID] = 1.0;
            values[p * channels + 5] = (p * 37 % 360) as f32;
        }
        let img = LabelledImage {
            rows,
            cols,
            channels,
            values: values.clone(),
        };
        let once = flip(&img);
        let px = |v: &[f32], r: usize, c: usize, k: usize| v[(r * cols + c) * channels + k];
        assert_eq!(px(&once, 1, 0, 1), -px(&values, 1, cols - 1, 1));
        assert_eq!(px(&once, 1, 0, 0), px(&values, 1, cols - 1, 0));
        assert_eq!(
            px(&once, 0, 2, 5),
            (360.0 - px(&values, 0, 2, 5)).rem_euclid(360.0)
        );
        let twice = flip(&LabelledImage {
            rows,
            cols,
            channels,
            values: once,
        });
        assert_eq!(twice, values);
    }
}
