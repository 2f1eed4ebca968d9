//! `labeler merge`: the partial datasets of a sharded run into one dataset. Parses the
//! arguments, calls [`pipeline::merge_datasets`] and reports.

use std::path::PathBuf;

use clap::Args;
use serde::Serialize;

use super::{Ctx, UsageError};
use crate::error::Outcome;
use crate::pipeline::{self, MergePlan};

/// Example: `labeler merge out/dataset-shard-*-of-3 --out out/dataset`
///
/// Joins the N partial datasets of `labeler run --shard I/N` (all of them, any order) into
/// the dataset an unsharded `labeler run` writes: the same scans, names, rows, splits and
/// train statistics. Scan files are hard-linked from the parts (copied across
/// filesystems) and the parts' Parquet row groups appended as stored; the splits are recomputed over all scans with the tile rule and the buffer,
/// so a tile never straddles train and validation whichever shard its scans came from. A
/// missing or failed shard is named; the previous dataset at OUT stays intact until the
/// merged one is swapped in. The parts are read under a shared lock, OUT under its
/// exclusive lock.
#[derive(Debug, Args)]
pub struct MergeArgs {
    /// Partial dataset folders (OUT/NAME-shard-I-of-N).
    #[arg(required = true, value_name = "PARTS")]
    pub parts: Vec<PathBuf>,
    /// The merged dataset's folder (OUT/NAME).
    #[arg(long, value_name = "DATASET")]
    pub out: PathBuf,
    /// Wait for locks held by other processes instead of failing at once.
    #[arg(long)]
    pub wait: bool,
}

#[derive(Debug, Serialize)]
struct MergeSummary {
    dataset: String,
    parts: usize,
    units: usize,
    recordings: usize,
    scans: usize,
    train_scans: usize,
    val_scans: usize,
    buffer_scans: usize,
    files_linked: usize,
    lost: u64,
    seconds: f64,
}

pub fn run(args: MergeArgs, ctx: &Ctx) -> anyhow::Result<Outcome> {
    let t0 = std::time::Instant::now();
    if args.out.file_name().is_none() {
        return Err(UsageError(format!(
            "--out {}: expected a dataset folder such as out/dataset",
            args.out.display()
        ))
        .into());
    }
    let r = pipeline::merge_datasets(&MergePlan {
        parts: args.parts.clone(),
        out: args.out.clone(),
        wait: args.wait,
    })?;
    let m = &r.manifest;
    let s = MergeSummary {
        dataset: r.dataset.display().to_string(),
        parts: r.parts,
        units: r.units,
        recordings: m.recordings.len(),
        scans: m.scans,
        train_scans: m.split.train_scans,
        val_scans: m.split.val_scans,
        buffer_scans: m.split.buffer_scans,
        files_linked: r.files,
        lost: m.lost,
        seconds: t0.elapsed().as_secs_f64(),
    };
    if ctx.json {
        println!("{}", serde_json::to_string(&s)?);
    } else {
        println!("dataset      {}", s.dataset);
        println!(
            "merged       {} parts, {} work units, {} recording(s), {} files linked",
            s.parts, s.units, s.recordings, s.files_linked
        );
        println!(
            "scans        {} ({} train, {} val, {} left out by the {} m buffer)",
            s.scans, s.train_scans, s.val_scans, s.buffer_scans, m.split.buffer_m
        );
        if let Some(d) = m.split.min_train_val_distance_m {
            println!("closest      train and val scans {d:.1} m apart");
        }
        println!("time         {:.2} s", s.seconds);
    }
    Ok(Outcome::from_lost(m.lost))
}
