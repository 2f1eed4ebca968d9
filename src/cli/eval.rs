//! `labeler eval`: label quality of a dataset built from simulated recordings, against the
//! simulator's per-point truth.

use std::io::Write;
use std::path::PathBuf;

use clap::Args;

use super::{Ctx, UsageError};
use crate::error::Outcome;
use crate::eval::against_truth::{evaluate_against_truth, EvalProgress};

/// Example: `labeler eval out/dataset --truth`
///
/// Relabels every scan of the dataset exactly as `run` did (the dataset's own config), once
/// per compensation method (paper, ctrv, none), matches each decoded point to its simulated
/// echo (RECORDINGS/<recording>.truth_points.parquet) and reports: ground detection
/// precision / recall / F1 (truth ground = road surface or other ground; recall also on the
/// road surface alone); the soft labels' Brier score, the Brier score of hard labels from the
/// same poses, expected calibration error and precision / recall / F1 / IoU of P > 0.5
/// against the true "on a mapped road and not an obstacle"; horizontal error of the
/// compensated, projected points; all per compensation method and per σ_b band. Writes
/// DATASET/eval.json too.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Dataset folder written by `labeler run`.
    pub dataset: PathBuf,
    /// Compare with the simulator truth files beside the recordings (the only reference
    /// available; required).
    #[arg(long)]
    pub truth: bool,
    /// Folder holding the recordings and their truth files (default: the folder the dataset's
    /// manifest records, else ./recordings).
    #[arg(long)]
    pub recordings: Option<PathBuf>,
    /// Folder of maps (default: the folder the manifest records, else ./maps).
    #[arg(long)]
    pub maps: Option<PathBuf>,
    /// When `labeler run` or `split` is rewriting the dataset (its lock OUT/.NAME.lock is
    /// held), wait for it to finish instead of failing at once.
    #[arg(long)]
    pub wait: bool,
}

/// The progress bar of an evaluation.
struct Bar(std::cell::RefCell<Option<indicatif::ProgressBar>>, Ctx);

impl EvalProgress for Bar {
    fn start(&self, scans: u64) {
        *self.0.borrow_mut() = Some(super::progress_bar(Some(scans), "eval", &self.1));
    }
    fn inc(&self) {
        if let Some(b) = self.0.borrow().as_ref() {
            b.inc(1);
        }
    }
    fn finish(&self) {
        if let Some(b) = self.0.borrow_mut().take() {
            b.finish_and_clear();
        }
    }
}

pub fn run(args: EvalArgs, ctx: &Ctx) -> anyhow::Result<Outcome> {
    if !args.truth {
        return Err(UsageError(
            "eval: --truth is required (simulator truth is the only reference so far)".into(),
        )
        .into());
    }
    let dir = &args.dataset;
    let _lock = super::lock_dataset(dir, crate::dataset::lock::Access::Read, args.wait)?;
    let bar = Bar(std::cell::RefCell::new(None), ctx.clone());
    let report =
        evaluate_against_truth(dir, args.recordings.as_deref(), args.maps.as_deref(), &bar)?;
    let g = report.ground.all;
    let json = serde_json::to_vec_pretty(&report)?;
    crate::dataset::write_atomic(&dir.join("eval.json"), |w| w.write_all(&json))?;
    if ctx.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!(
            "eval         {} scans, {} points matched to truth ({} unmatched)",
            report.scans, report.matched_points, report.unmatched_points
        );
        println!(
            "ground       precision {:.4} recall {:.4} F1 {:.4}; road-surface recall {:.4}, other-ground recall {:.4}; ground called obstacle {:.2} %",
            g.precision,
            g.recall,
            g.f1,
            report.ground.road_surface_recall,
            report.ground.other_ground_recall,
            100.0 * report.ground.ground_as_obstacle
        );
        for m in &report.ground_methods {
            let g = &m.scores;
            println!(
                "  {:<10} precision {:.4} recall {:.4} F1 {:.4}; road-surface recall {:.4}",
                m.method.name(),
                g.all.precision,
                g.all.recall,
                g.all.f1,
                g.road_surface_recall
            );
        }
        println!(
            "{:<12} {:>8} {:>10} {:>8} {:>9} {:>8} {:>8} {:>8} {:>11} {:>9}",
            "compensation",
            "brier",
            "hard brier",
            "ece",
            "precision",
            "recall",
            "f1",
            "iou",
            "xy err med",
            "xy p95"
        );
        for m in &report.methods {
            let l = &m.labels;
            println!(
                "{:<12} {:>8.5} {:>10.5} {:>8.5} {:>9.4} {:>8.4} {:>8.4} {:>8.4} {:>10.3}m {:>8.3}m",
                m.compensation,
                l.brier,
                l.hard_brier,
                l.ece,
                l.decision.precision,
                l.decision.recall,
                l.decision.f1,
                l.decision.iou,
                m.horizontal_error_m.median,
                m.horizontal_error_m.p95
            );
            for b in &m.by_sigma_b {
                println!(
                    "  σ_b ≥ {:.1} m {:>7} pts brier {:.5} hard {:.5} ece {:.5}",
                    b.sigma_b_from_m,
                    b.labels.points,
                    b.labels.brier,
                    b.labels.hard_brier,
                    b.labels.ece
                );
            }
        }
    }
    Ok(Outcome::Ok)
}
