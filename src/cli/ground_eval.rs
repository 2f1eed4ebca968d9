use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use super::{Ctx, UsageError};
use crate::dataset::write_atomic;
use crate::error::Outcome;
use crate::ground::eval::{self, CloudOptions, GroundEvalReport, Scores};
use crate::ground::{Method, SensorModel, SphericalParams};

/// Score ground segmentation on SemanticKITTI-format frames (DIR/velodyne/*.bin with
/// DIR/labels/*.label, or NAME.bin with NAME.label pairs in DIR) under the Patchwork++
/// protocol: ground = road, parking, sidewalk, other-ground, lane-marking, terrain;
/// unlabelled, outlier and vegetation left out. Per frame and pooled: precision, recall, F1,
/// by range band and by class, and ms per frame, for each method. Frames run in name order;
/// Patchwork++ carries its adaptive thresholds from one frame to the next.
///
/// Example: labeler ground-eval sequences/00 --out eval/ (writes ground_eval.csv and
/// ground_eval.json there).
#[derive(Debug, Args)]
pub struct GroundEvalArgs {
    /// Folder of frames.
    pub dir: PathBuf,
    /// Methods to score, comma-separated.
    #[arg(long, value_enum, value_delimiter = ',', default_values = ["patchwork", "chu"])]
    pub methods: Vec<Method>,
    /// Write ground_eval.csv and ground_eval.json into this folder.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Sensor origin above the ground, metres (KITTI: 1.73).
    #[arg(long, default_value_t = 1.73)]
    pub sensor_height: f32,
    /// Chu's rows from this sensor's elevation table instead of the point order.
    #[arg(long, value_enum)]
    pub sensor: Option<SensorModel>,
    /// Range-image columns for Chu's column walk.
    #[arg(long, default_value_t = 2048)]
    pub cols: usize,
}

pub fn run(args: GroundEvalArgs, ctx: &Ctx) -> anyhow::Result<Outcome> {
    if !(args.sensor_height.is_finite() && args.sensor_height > 0.0) {
        return Err(UsageError(format!(
            "--sensor-height must be > 0 m, found {}",
            args.sensor_height
        ))
        .into());
    }
    if args.cols == 0 || args.cols > 36000 {
        return Err(UsageError(format!("--cols must be in 1–36000, found {}", args.cols)).into());
    }
    let opts = CloudOptions {
        sensor: args.sensor,
        cols: args.cols,
        spherical: SphericalParams {
            rows: 64,
            fov_up_deg: 3.0,
            fov_down_deg: -25.0,
        },
        sensor_height_m: args.sensor_height,
    };
    let bar = super::progress_bar(None, "frames", ctx);
    let report = eval::evaluate_dir(
        &ctx.config.ground,
        &args.dir,
        &args.methods,
        &opts,
        &mut |_| bar.inc(1),
    )?;
    bar.finish_and_clear();
    if let Some(dir) = &args.out {
        let csv = dir.join("ground_eval.csv");
        write_atomic(&csv, |w| w.write_all(eval::to_csv(&report).as_bytes()))
            .with_context(|| format!("cannot write {}", csv.display()))?;
        let json = dir.join("ground_eval.json");
        write_atomic(&json, |w| {
            serde_json::to_writer_pretty(&mut *w, &report)?;
            w.write_all(b"\n")
        })
        .with_context(|| format!("cannot write {}", json.display()))?;
    }
    if ctx.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print_table(&report);
    }
    Ok(if report.unlabelled.is_empty() {
        Outcome::Ok
    } else {
        eprintln!(
            "skipped {} .bin file(s) without labels, e.g. {}",
            report.unlabelled.len(),
            report.unlabelled[0]
        );
        Outcome::DataLoss
    })
}

fn print_table(r: &GroundEvalReport) {
    let pct = |v: f64| {
        if v.is_finite() {
            format!("{:6.2}", 100.0 * v)
        } else {
            "     –".to_string()
        }
    };
    let line = |frame: &str, method: Method, s: &Scores, ms: f64| {
        println!(
            "{frame:<24} {:<10} {} {} {} {ms:9.2}",
            method.name(),
            pct(s.precision),
            pct(s.recall),
            pct(s.f1)
        );
    };
    println!(
        "{:<24} {:<10} {:>6} {:>6} {:>6} {:>9}",
        "frame", "method", "P %", "R %", "F1 %", "ms"
    );
    for f in &r.frames {
        line(&f.frame, f.method, &f.tally.scores, f.ms);
    }
    for p in &r.pooled {
        line("pooled", p.method, &p.tally.scores, p.ms_per_frame);
    }
    for p in &r.pooled {
        println!("\n{} by range band (pooled):", p.method.name());
        for b in &p.tally.bands {
            let to = b.to_m.map_or("∞".to_string(), |v| format!("{v}"));
            println!(
                "  {:>4}–{:<4} m  P {}  R {}  F1 {}  ({} ground points)",
                b.from_m,
                to,
                pct(b.scores.precision),
                pct(b.scores.recall),
                pct(b.scores.f1),
                b.scores.counts.tp + b.scores.counts.fn_
            );
        }
        println!(
            "{} by class (pooled), share flagged ground:",
            p.method.name()
        );
        for c in &p.tally.classes {
            println!(
                "  {:>3} {:<20} {:<10} {} of {}",
                c.class,
                c.name,
                c.truth,
                pct(c.flagged_ground as f64 / c.points.max(1) as f64),
                c.points
            );
        }
    }
}
