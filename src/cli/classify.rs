//! `labeler classify`: train GLR point classifiers on a dataset, write their masses and fused
//! masses per scan, and score them and every fusion of them at the point level.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context};
use clap::{Args, Subcommand};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

use super::{Ctx, UsageError};
use crate::dataset::labelled::{read_labelled_image, LabelledImage as Image, P_ROAD};
use crate::error::Outcome;
use crate::eval::{Binary, Scores};
use crate::evidential::features::{self, FeatureSet};
use crate::evidential::fusion::fuse_pairwise;
use crate::evidential::glr::{self, column_stats, GlrModel};
use crate::evidential::{Mass, MassSource};
use crate::sources::load_source;

#[derive(Debug, Subcommand)]
pub enum ClassifyCommand {
    /// Train a GLR classifier on the train split (splits/train.txt) and save it as JSON.
    ///
    /// Example: `labeler classify train out/dataset --features cartesian --out cart.json`
    Train(TrainArgs),
    /// Masses of each model and of their Dempster fusion, per scan, as float32 .npy.
    ///
    /// Example: `labeler classify predict out/dataset --models c.json,s.json,i.json --out pred`
    ///
    /// Each DIR/NAME.npy is rows × cols × (3·(k+1) + 1): for each of the k models in the given
    /// order m(R), m(¬R), m(Ω), then the fused m(R), m(¬R), m(Ω), then the fusion's conflict
    /// m(∅) before normalisation. Invalid pixels hold the vacuous mass (0, 0, 1) and conflict 0.
    /// DIR/layout.json names the channels.
    Predict(PredictArgs),
    /// Point-level precision, recall, F1 and IoU of each model and of every fusion of two or
    /// more (decision: plausibility P(R) > 0.5; truth: p_road > 0.5 on valid, non-ignored pixels).
    ///
    /// Example: `labeler classify eval out/dataset --models c.json,s.json,i.json --split val`
    Eval(EvalArgs),
    /// Re-derive a network model's α (Denœux's optimum) from the mean head features over the
    /// valid pixels of range images, and write it as a new model file.
    ///
    /// Example: `labeler classify alpha rc.safetensors out/dataset --out rc-alpha.safetensors`
    ///
    /// SOURCE is a dataset (its `--split` scans) or a folder of range images written by
    /// `labeler decode --format npy`: labels are never read, so unlabelled recordings serve.
    /// The α source recorded in the model is `training` for a dataset's train split and
    /// `unlabelled` otherwise. Masses change; the decision Pl > 0.5 does not (Σα is kept).
    Alpha(AlphaArgs),
}

#[derive(Debug, Args)]
pub struct AlphaArgs {
    /// Network model (.safetensors) written by `labeler train`.
    pub model: PathBuf,
    /// Dataset folder, or a folder of decoded range images (.npy).
    pub source: PathBuf,
    /// Dataset split whose scans are averaged (train, val or all); ignored for a folder of
    /// decoded images.
    #[arg(long, default_value = "train")]
    pub split: String,
    /// Model file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// When `labeler run` or `split` is rewriting the dataset, wait instead of failing.
    #[arg(long)]
    pub wait: bool,
}

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Dataset folder written by `labeler run`.
    pub dataset: PathBuf,
    /// Feature group.
    #[arg(long, value_enum)]
    pub features: FeatureSet,
    /// Model JSON to write.
    #[arg(long)]
    pub out: PathBuf,
    /// L2 weight decay λ (overrides [classify] l2).
    #[arg(long)]
    pub l2: Option<f64>,
    /// Where α comes from: "train" (Denœux's optimum over the training points; with
    /// standardised features the uniform split β0/d), "val" (optimum over the validation
    /// scans' features, labels unused) or "none" (uniform split, no optimisation).
    #[arg(long, value_enum, default_value = "train")]
    pub alpha: AlphaFrom,
    /// Most training points (overrides [classify] max_points).
    #[arg(long)]
    pub max_points: Option<usize>,
    /// When `labeler run` or `split` is rewriting the dataset (its lock OUT/.NAME.lock is
    /// held), wait for it to finish instead of failing at once.
    #[arg(long)]
    pub wait: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum AlphaFrom {
    Train,
    Val,
    None,
}

#[derive(Debug, Args)]
pub struct PredictArgs {
    /// Dataset folder written by `labeler run`.
    pub dataset: PathBuf,
    /// Model JSON files, comma-separated.
    #[arg(long, value_delimiter = ',', required = true)]
    pub models: Vec<PathBuf>,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Only the scans of this split (train or val); default every scan.
    #[arg(long)]
    pub split: Option<String>,
    /// When `labeler run` or `split` is rewriting the dataset (its lock OUT/.NAME.lock is
    /// held), wait for it to finish instead of failing at once.
    #[arg(long)]
    pub wait: bool,
}

#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Dataset folder written by `labeler run`.
    pub dataset: PathBuf,
    /// Model JSON files, comma-separated (at most 6).
    #[arg(long, value_delimiter = ',', required = true)]
    pub models: Vec<PathBuf>,
    /// Split to score (train or val).
    #[arg(long, default_value = "val")]
    pub split: String,
    /// When `labeler run` or `split` is rewriting the dataset (its lock OUT/.NAME.lock is
    /// held), wait for it to finish instead of failing at once.
    #[arg(long)]
    pub wait: bool,
}

pub fn run(cmd: ClassifyCommand, ctx: &Ctx) -> anyhow::Result<Outcome> {
    use crate::dataset::lock::Access;
    // Held while the scans are read: a run cannot swap the dataset away under them.
    let _lock = match &cmd {
        ClassifyCommand::Train(a) => super::lock_dataset(&a.dataset, Access::Read, a.wait)?,
        ClassifyCommand::Predict(a) => super::lock_dataset(&a.dataset, Access::Read, a.wait)?,
        ClassifyCommand::Eval(a) => super::lock_dataset(&a.dataset, Access::Read, a.wait)?,
        ClassifyCommand::Alpha(a) if a.source.join("splits").is_dir() => {
            super::lock_dataset(&a.source, Access::Read, a.wait)?
        }
        ClassifyCommand::Alpha(_) => None,
    };
    match cmd {
        ClassifyCommand::Train(a) => train(a, ctx),
        ClassifyCommand::Predict(a) => predict(a, ctx),
        ClassifyCommand::Eval(a) => eval(a, ctx),
        ClassifyCommand::Alpha(a) => alpha(a, ctx),
    }
}

/// Scan names of `split` ("train" / "val"), or every scan under scans/ when None.
fn scan_names(dataset: &Path, split: Option<&str>) -> anyhow::Result<Vec<String>> {
    match split {
        Some(s) => {
            if s != "train" && s != "val" {
                return Err(UsageError(format!("--split {s:?}: expected train or val")).into());
            }
            let p = dataset.join("splits").join(format!("{s}.txt"));
            crate::dataset::split::read_split(dataset, s)
                .with_context(|| format!("cannot read {} (run `labeler run` first)", p.display()))
        }
        None => {
            let dir = dataset.join("scans");
            let mut names = Vec::new();
            for e in
                std::fs::read_dir(&dir).with_context(|| format!("cannot list {}", dir.display()))?
            {
                let p = e?.path();
                if p.extension().is_some_and(|x| x == "npy") {
                    if let Some(s) = p.file_stem() {
                        names.push(s.to_string_lossy().into_owned());
                    }
                }
            }
            names.sort();
            Ok(names)
        }
    }
}

/// A labelled scan of the dataset (its errors name the file).
fn read_scan(dataset: &Path, name: &str) -> anyhow::Result<Image> {
    Ok(read_labelled_image(dataset, name)?)
}

/// Features and soft targets of the scored pixels of one scan, at most `quota` of them
/// (a seeded sample when more).
fn scan_samples(
    set: FeatureSet,
    img: &Image,
    quota: usize,
    seed: u64,
) -> anyhow::Result<(Vec<f64>, Vec<f64>)> {
    let f = features::compute(set, &img.values, img.rows, img.cols, img.channels)?;
    let keep: Vec<usize> = (0..f.pixels.len())
        .filter(|&k| img.scored(f.pixels[k]))
        .collect();
    let chosen: Vec<usize> = if keep.len() > quota {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut idx: Vec<usize> = rand::seq::index::sample(&mut rng, keep.len(), quota).into_vec();
        idx.sort_unstable();
        idx.into_iter().map(|i| keep[i]).collect()
    } else {
        keep
    };
    let mut x = Vec::with_capacity(chosen.len() * f.dim);
    let mut y = Vec::with_capacity(chosen.len());
    for k in chosen {
        x.extend_from_slice(&f.values[k * f.dim..][..f.dim]);
        y.push(img.at(f.pixels[k], P_ROAD).clamp(0.0, 1.0) as f64);
    }
    Ok((x, y))
}

/// Mean cross-entropy (nats) and decision counts of `model` on the scored pixels of scans.
fn score_model(
    model: &GlrModel,
    dataset: &Path,
    names: &[String],
) -> anyhow::Result<(f64, Binary)> {
    let parts: Vec<anyhow::Result<(f64, u64, Binary)>> = names
        .par_iter()
        .map(|name| {
            let img = read_scan(dataset, name)?;
            let f = features::compute(
                model.features,
                &img.values,
                img.rows,
                img.cols,
                img.channels,
            )?;
            let (mut loss, mut n, mut bin) = (0.0, 0u64, Binary::default());
            for (k, &pix) in f.pixels.iter().enumerate() {
                if !img.scored(pix) {
                    continue;
                }
                let p = model
                    .probability(&f.values[k * f.dim..][..f.dim])
                    .clamp(1e-15, 1.0 - 1e-15);
                let y = img.at(pix, P_ROAD).clamp(0.0, 1.0) as f64;
                loss -= y * p.ln() + (1.0 - y) * (1.0 - p).ln();
                n += 1;
                bin.add(p > 0.5, y > 0.5);
            }
            Ok((loss, n, bin))
        })
        .collect();
    let (mut loss, mut n, mut bin) = (0.0, 0u64, Binary::default());
    for p in parts {
        let (l, k, b) = p?;
        loss += l;
        n += k;
        bin.merge(&b);
    }
    Ok((if n > 0 { loss / n as f64 } else { f64::NAN }, bin))
}

#[derive(Debug, Serialize)]
struct TrainSummary {
    model: String,
    features: &'static str,
    train_scans: usize,
    val_scans: usize,
    points: usize,
    l2: f64,
    alpha_from: String,
    iterations: usize,
    converged: bool,
    seconds: f64,
    train_loss: f64,
    train: Scores,
    val_loss: f64,
    val: Option<Scores>,
}

fn train(a: TrainArgs, ctx: &Ctx) -> anyhow::Result<Outcome> {
    let mut cfg = ctx.config.classify.clone();
    if let Some(v) = a.l2 {
        cfg.l2 = v;
    }
    if let Some(v) = a.max_points {
        cfg.max_points = v;
    }
    cfg.validate()
        .map_err(|m| UsageError(format!("classify: {m}")))?;
    let t0 = Instant::now();
    let train_names = scan_names(&a.dataset, Some("train"))?;
    if train_names.is_empty() {
        bail!("{}: the train split is empty", a.dataset.display());
    }
    let val_names = scan_names(&a.dataset, Some("val")).unwrap_or_default();
    let quota = cfg.max_points.div_ceil(train_names.len());
    let bar = super::progress_bar(Some(train_names.len() as u64), "features", ctx);
    let parts: Vec<anyhow::Result<(Vec<f64>, Vec<f64>)>> = train_names
        .par_iter()
        .enumerate()
        .map(|(i, name)| {
            let img = read_scan(&a.dataset, name)?;
            let r = scan_samples(
                a.features,
                &img,
                quota,
                cfg.seed ^ (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
            );
            bar.inc(1);
            r
        })
        .collect();
    bar.finish_and_clear();
    let (mut x, mut y) = (Vec::new(), Vec::new());
    for p in parts {
        let (px, py) = p?;
        x.extend(px);
        y.extend(py);
    }
    log::info!(
        "{} training points from {} scans",
        y.len(),
        train_names.len()
    );
    let (mut model, report) = glr::train(a.features, &x, &y, cfg.l2, cfg.max_iter)?;
    drop(x);
    model.trained_on.dataset = a.dataset.display().to_string();
    model.trained_on.scans = train_names.len();
    model.trained_on.seed = cfg.seed;
    match a.alpha {
        AlphaFrom::Train => {}
        AlphaFrom::None => model.set_alpha_uniform(),
        AlphaFrom::Val => {
            if val_names.is_empty() {
                return Err(UsageError("--alpha val: the val split is empty".into()).into());
            }
            // Means over every valid pixel of the val scans: no labels are read.
            let d = a.features.dim();
            let mut sum = vec![0.0; d];
            let mut n = 0usize;
            for name in &val_names {
                let img = read_scan(&a.dataset, name)?;
                let f =
                    features::compute(a.features, &img.values, img.rows, img.cols, img.channels)?;
                let (m, _) = column_stats(&f.values, d);
                let k = f.pixels.len();
                for j in 0..d {
                    sum[j] += m[j] * k as f64;
                }
                n += k;
            }
            let means: Vec<f64> = sum.iter().map(|s| s / n.max(1) as f64).collect();
            model.set_alpha_from_means(&means, "validation");
        }
    }
    let seconds = t0.elapsed().as_secs_f64();
    let (train_loss, train_bin) = score_model(&model, &a.dataset, &train_names)?;
    let (val_loss, val_bin) = if val_names.is_empty() {
        (f64::NAN, None)
    } else {
        let (l, b) = score_model(&model, &a.dataset, &val_names)?;
        (l, Some(b))
    };
    model.save(&a.out)?;
    let s = TrainSummary {
        model: a.out.display().to_string(),
        features: a.features.name(),
        train_scans: train_names.len(),
        val_scans: val_names.len(),
        points: model.trained_on.points,
        l2: cfg.l2,
        alpha_from: model.alpha_from.clone(),
        iterations: report.iterations,
        converged: report.converged,
        seconds,
        train_loss,
        train: train_bin.scores(),
        val_loss,
        val: val_bin.map(|b| b.scores()),
    };
    if ctx.json {
        println!("{}", serde_json::to_string(&s)?);
    } else {
        println!(
            "model       {} ({} features, {} points from {} scans, λ = {}, α from {})",
            s.model, s.features, s.points, s.train_scans, s.l2, s.alpha_from
        );
        println!(
            "fit         {} Newton iterations{}, {:.2} s",
            s.iterations,
            if s.converged { "" } else { " (not converged)" },
            s.seconds
        );
        let line = |what: &str, loss: f64, sc: &Scores| {
            println!(
                "{what:<11} loss {loss:.4}  precision {:.4}  recall {:.4}  F1 {:.4}  IoU {:.4}",
                sc.precision, sc.recall, sc.f1, sc.iou
            )
        };
        line("train", s.train_loss, &s.train);
        if let Some(v) = &s.val {
            line("val", s.val_loss, v);
        }
    }
    Ok(Outcome::Ok)
}

fn load_models(paths: &[PathBuf]) -> anyhow::Result<Vec<Box<dyn MassSource>>> {
    if paths.is_empty() || paths.len() > 6 {
        return Err(UsageError(format!("--models: {} given, expected 1 to 6", paths.len())).into());
    }
    paths
        .iter()
        .map(|p| load_source(p).map_err(anyhow::Error::from))
        .collect()
}

fn stem(p: &Path) -> String {
    p.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| p.display().to_string())
}

fn predict(a: PredictArgs, ctx: &Ctx) -> anyhow::Result<Outcome> {
    let models = load_models(&a.models)?;
    let names = scan_names(&a.dataset, a.split.as_deref())?;
    let k = models.len();
    let nch = 3 * (k + 1) + 1;
    let mut layout: Vec<String> = Vec::new();
    for who in a
        .models
        .iter()
        .map(|p| stem(p))
        .chain(std::iter::once("fused".to_string()))
    {
        for m in ["m_road", "m_not_road", "m_omega"] {
            layout.push(format!("{who}.{m}"));
        }
    }
    layout.push("fused.conflict".into());
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    let bar = super::progress_bar(Some(names.len() as u64), "predict", ctx);
    let done: Vec<anyhow::Result<()>> = names
        .par_iter()
        .map(|name| {
            let img = read_scan(&a.dataset, name)?;
            let per: Vec<Vec<Mass>> = models
                .iter()
                .map(|m| m.masses(&img.values, img.rows, img.cols, img.channels))
                .collect();
            let n = img.rows * img.cols;
            let mut out = vec![0f32; n * nch];
            let mut buf = Vec::with_capacity(k);
            for pix in 0..n {
                buf.clear();
                buf.extend(per.iter().map(|v| v[pix]));
                let (f, conflict) = fuse_pairwise(&buf);
                let o = &mut out[pix * nch..][..nch];
                for (j, m) in buf.iter().chain(std::iter::once(&f)).enumerate() {
                    o[3 * j] = m.road as f32;
                    o[3 * j + 1] = m.not_road as f32;
                    o[3 * j + 2] = m.omega as f32;
                }
                o[nch - 1] = conflict as f32;
            }
            let p = a.out.join(format!("{name}.npy"));
            crate::dataset::npy::write_f32(&p, &[img.rows, img.cols, nch], &out)
                .with_context(|| format!("cannot write {}", p.display()))?;
            bar.inc(1);
            Ok(())
        })
        .collect();
    bar.finish_and_clear();
    for d in done {
        d?;
    }
    let lp = a.out.join("layout.json");
    let text = serde_json::to_string_pretty(&serde_json::json!({ "channels": layout }))?;
    crate::dataset::write_atomic(&lp, |w| {
        use std::io::Write;
        w.write_all(text.as_bytes())
    })
    .with_context(|| format!("cannot write {}", lp.display()))?;
    if ctx.json {
        println!(
            "{}",
            serde_json::json!({ "out": a.out, "scans": names.len(), "channels": layout })
        );
    } else {
        println!(
            "{} scans → {} ({} channels: {})",
            names.len(),
            a.out.display(),
            nch,
            layout.join(", ")
        );
    }
    Ok(Outcome::Ok)
}

/// One row of the eval table.
#[derive(Debug, Serialize)]
pub struct FusionScore {
    /// Model names fused (one name: a single model).
    pub models: Vec<String>,
    #[serde(flatten)]
    pub scores: Scores,
    pub points: u64,
    /// Mean conflict m(∅) of the fusion over the scored points (0 for one model).
    pub mean_conflict: f64,
    /// Mean decomposable entropy of the (fused) masses, bits.
    pub mean_entropy_bits: f64,
    /// Mean decomposable entropy on the misclassified points only (the paper's measure of
    /// how well a source knows when it is wrong), bits.
    pub mean_entropy_misclassified_bits: f64,
}

/// Running sums of one model or fusion over the scored pixels.
#[derive(Debug, Clone, Copy, Default)]
struct EvalAcc {
    counts: Binary,
    conflict: f64,
    entropy: f64,
    entropy_wrong: f64,
    wrong: u64,
}

// Pixels index every model's mass vector at once.
#[allow(clippy::needless_range_loop)]
fn eval(a: EvalArgs, ctx: &Ctx) -> anyhow::Result<Outcome> {
    let models = load_models(&a.models)?;
    let names = scan_names(&a.dataset, Some(&a.split))?;
    if names.is_empty() {
        bail!("{}: the {} split is empty", a.dataset.display(), a.split);
    }
    let k = models.len();
    // Subsets as bit masks, singles first, then by size.
    let mut subsets: Vec<u32> = (1u32..(1 << k)).collect();
    subsets.sort_by_key(|s| (s.count_ones(), *s));
    type Acc = Vec<EvalAcc>;
    let parts: Vec<anyhow::Result<Acc>> = names
        .par_iter()
        .map(|name| {
            let img = read_scan(&a.dataset, name)?;
            let per: Vec<Vec<Mass>> = models
                .iter()
                .map(|m| m.masses(&img.values, img.rows, img.cols, img.channels))
                .collect();
            let mut acc: Acc = vec![EvalAcc::default(); subsets.len()];
            let mut buf = Vec::with_capacity(k);
            for pix in 0..img.rows * img.cols {
                if !img.scored(pix) {
                    continue;
                }
                let truth = img.at(pix, P_ROAD) > 0.5;
                for (si, &s) in subsets.iter().enumerate() {
                    buf.clear();
                    buf.extend((0..k).filter(|j| s & (1 << j) != 0).map(|j| per[j][pix]));
                    let (m, conflict) = fuse_pairwise(&buf);
                    let decided = m.plausibility_road() > 0.5;
                    let h = m.entropy();
                    let a = &mut acc[si];
                    a.counts.add(decided, truth);
                    a.conflict += conflict;
                    a.entropy += h;
                    if decided != truth {
                        a.entropy_wrong += h;
                        a.wrong += 1;
                    }
                }
            }
            Ok(acc)
        })
        .collect();
    let mut total: Acc = vec![EvalAcc::default(); subsets.len()];
    for p in parts {
        for (t, x) in total.iter_mut().zip(p?) {
            t.counts.merge(&x.counts);
            t.conflict += x.conflict;
            t.entropy += x.entropy;
            t.entropy_wrong += x.entropy_wrong;
            t.wrong += x.wrong;
        }
    }
    let labels: Vec<String> = models.iter().map(|m| m.name().to_string()).collect();
    let rows: Vec<FusionScore> = subsets
        .iter()
        .zip(&total)
        .map(|(&s, t)| {
            let b = &t.counts;
            let points = b.tp + b.fp + b.fn_ + b.tn;
            let n = points.max(1) as f64;
            FusionScore {
                models: (0..k)
                    .filter(|j| s & (1 << j) != 0)
                    .map(|j| labels[j].clone())
                    .collect(),
                scores: b.scores(),
                points,
                mean_conflict: t.conflict / n,
                mean_entropy_bits: t.entropy / n,
                mean_entropy_misclassified_bits: t.entropy_wrong / t.wrong.max(1) as f64,
            }
        })
        .collect();
    if ctx.json {
        println!(
            "{}",
            serde_json::json!({ "split": a.split, "scans": names.len(), "results": rows })
        );
    } else {
        println!(
            "{:<34} {:>9} {:>9} {:>9} {:>9} {:>10} {:>9} {:>9} {:>9}",
            "models", "precision", "recall", "F1", "IoU", "points", "conflict", "H bits", "H wrong"
        );
        for r in &rows {
            println!(
                "{:<34} {:>9.4} {:>9.4} {:>9.4} {:>9.4} {:>10} {:>9.4} {:>9.4} {:>9.4}",
                r.models.join(" + "),
                r.scores.precision,
                r.scores.recall,
                r.scores.f1,
                r.scores.iou,
                r.points,
                r.mean_conflict,
                r.mean_entropy_bits,
                r.mean_entropy_misclassified_bits
            );
        }
    }
    Ok(Outcome::Ok)
}

fn alpha(a: AlphaArgs, ctx: &Ctx) -> anyhow::Result<Outcome> {
    use crate::nn::{AlphaFrom as From, NetworkModel};
    let device = burn::tensor::Device::flex();
    let mut model = NetworkModel::load(&a.model, &device)?;
    let dataset = a.source.join("splits").is_dir();
    let (paths, from) = if dataset {
        let split = (a.split != "all").then_some(a.split.as_str());
        let names = scan_names(&a.source, split)?;
        let paths: Vec<PathBuf> = names
            .iter()
            .map(|n| a.source.join("scans").join(format!("{n}.npy")))
            .collect();
        let from = if a.split == "train" {
            From::Training
        } else {
            From::Unlabelled
        };
        (paths, from)
    } else {
        let mut paths: Vec<PathBuf> = std::fs::read_dir(&a.source)
            .with_context(|| format!("cannot list {}", a.source.display()))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "npy"))
            .collect();
        paths.sort();
        (paths, From::Unlabelled)
    };
    if paths.is_empty() {
        bail!("{}: no range images to average over", a.source.display());
    }
    let started = Instant::now();
    let pixels = model.set_alpha_from_images(&paths, from)?;
    model.info.trained_on["alpha"] = serde_json::json!({
        "source": a.source.display().to_string(),
        "split": dataset.then_some(&a.split),
        "images": paths.len(),
        "pixels": pixels,
    });
    model.save(&a.out)?;
    if ctx.json {
        println!(
            "{}",
            serde_json::json!({
                "out": a.out, "images": paths.len(), "pixels": pixels,
                "alpha": model.info.alpha, "alpha_from": model.info.alpha_from,
            })
        );
    } else {
        println!(
            "α from {} images ({} valid pixels, {:.1} s) → {}",
            paths.len(),
            pixels,
            started.elapsed().as_secs_f64(),
            a.out.display()
        );
    }
    Ok(Outcome::Ok)
}
