//! `labeler train`: parse, hand the work to `nn::train`, report.

use std::path::PathBuf;

use clap::Args;

use super::{Ctx, UsageError};
use crate::error::Outcome;
use crate::nn::train::{train, TrainRequest};
use crate::nn::Variant;

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Dataset folder written by `labeler run` (reads splits/ and scans/).
    pub dataset: PathBuf,
    /// Network: roadseg, roadseg-tnet, roadseg-intensity, roadseg-spherical,
    /// roadseg-cartesian, roadseg-cartesian-tnet or squeezesegv2.
    #[arg(long)]
    pub variant: Variant,
    /// Model file to write (safetensors): the epoch with the best validation F1. Beside it:
    /// OUT.checkpoint.safetensors (the last epoch), OUT.train.json (what --resume reads) and
    /// OUT.curves.csv (one row per epoch).
    #[arg(long)]
    pub out: PathBuf,
    /// Epochs in all, counting those already done when resuming (overrides [train] epochs).
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Train on at most N scans of the train split (a seeded sample); validation uses all.
    #[arg(long)]
    pub max_scans: Option<usize>,
    /// Scans per step (overrides [train] batch_size).
    #[arg(long)]
    pub batch: Option<usize>,
    /// Divide every channel count by 1, 2 or 4 (overrides [train] width_divisor).
    #[arg(long)]
    pub width_divisor: Option<usize>,
    /// Go on from OUT.checkpoint.safetensors and OUT.train.json (optimiser momentum restarts
    /// from zero).
    #[arg(long)]
    pub resume: bool,
    /// When `labeler run` or `split` is rewriting the dataset, wait instead of failing.
    #[arg(long)]
    pub wait: bool,
}

pub fn run(a: TrainArgs, ctx: &Ctx) -> anyhow::Result<Outcome> {
    use crate::dataset::lock::Access;
    let _lock = super::lock_dataset(&a.dataset, Access::Read, a.wait)?;
    let mut config = ctx.config.train.clone();
    if let Some(v) = a.epochs {
        config.epochs = v;
    }
    if let Some(v) = a.batch {
        config.batch_size = v;
    }
    if let Some(v) = a.width_divisor {
        config.width_divisor = v;
    }
    if a.max_scans == Some(0) {
        return Err(UsageError("--max-scans 0: train on at least one scan".into()).into());
    }
    let req = TrainRequest {
        dataset: &a.dataset,
        variant: a.variant,
        out: &a.out,
        max_scans: a.max_scans,
        resume: a.resume,
        config,
    };
    let bar = super::progress_bar(Some(1), "train", ctx);
    let state = train(
        &req,
        |step, steps, loss| {
            bar.set_length(steps as u64);
            bar.set_position(step as u64);
            bar.set_message(format!("loss {loss:.4}"));
        },
        |row| {
            bar.suspend(|| {
                if !ctx.json {
                    eprintln!(
                        "epoch {:>3}  lr {:.2e}  train loss {:.4}  val loss {:.4}  P {:.4}  R {:.4}  F1 {:.4}  IoU {:.4}  {:.2} scans/s",
                        row.epoch,
                        row.learning_rate,
                        row.train_loss,
                        row.val_loss,
                        row.val_precision,
                        row.val_recall,
                        row.val_f1,
                        row.val_iou,
                        row.scans_per_s
                    );
                }
            })
        },
    )?;
    bar.finish_and_clear();
    if ctx.json {
        println!("{}", serde_json::to_string(&state)?);
    } else {
        println!(
            "model       {} ({}, best validation F1 {:.4} at epoch {})",
            a.out.display(),
            state.variant,
            state.best_f1,
            state.best_epoch
        );
    }
    Ok(Outcome::Ok)
}
