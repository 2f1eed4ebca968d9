//! `labeler run`: every recording × its map → a labelled dataset under OUT/NAME/. Parses the
//! arguments, resolves them into a [`RunPlan`], calls [`pipeline::run_dataset`] and reports.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use clap::Args;
use serde::Serialize;

use super::{Ctx, UsageError};
use crate::dataset::fanout::Export;
use crate::error::Outcome;
use crate::label::select;
use crate::motion;
use crate::pipeline::shard::{self, ShardSpec};
use crate::pipeline::{self, RunPlan, RunProgress, RunReport, ShardRun};

/// Example: `labeler run --every 10m` (recordings/ × maps/ → out/dataset/).
///
/// For each recording (ROS 2 bag: .mcap, .db3 or a bag folder) the map whose extent holds its
/// trajectory is chosen; one complete rotation every DIST travelled whose GNSS variances are
/// at most [select] max_variance_m2 is labelled: ground detection, motion compensation,
/// projection into the map, P(road) = Φ(d/σ_b). Outputs under OUT/NAME/ (schemas/dataset.md):
/// scans/*.npy, previews/*.png, grids/*.npy, dataset.parquet, splits/, manifest.json, and
/// with --export the SemanticKITTI and LAS files. Incremental: recordings whose bytes, map
/// and settings are unchanged are not relabelled; an interrupted run leaves the previous
/// dataset intact and resumes. One writer per dataset: while a run or split holds
/// OUT/.NAME.lock, a second run fails at once naming the holder's pid and command (or waits
/// with --wait). When RECORDINGS is the default and holds no recording, the built-in sample
/// drive is simulated into recordings/ and maps/ first.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// Folder of recordings.
    #[arg(long, default_value = "recordings", value_name = "DIR")]
    pub recordings: PathBuf,
    /// Folder of HD maps (Lanelet2 .osm, GeoJSON .geojson/.json).
    #[arg(long, default_value = "maps", value_name = "DIR")]
    pub maps: PathBuf,
    /// Output folder; the dataset goes to OUT/NAME/.
    #[arg(long, default_value = "out", value_name = "DIR")]
    pub out: PathBuf,
    /// Dataset name.
    #[arg(long, default_value = "dataset")]
    pub name: String,
    /// One labelled scan every DIST travelled: 10m, 25m, 5m, 0.1km; 0 labels every rotation
    /// that qualifies. Overrides [select] every_m.
    #[arg(long, value_name = "DIST", value_parser = select::parse_distance_m)]
    pub every: Option<f64>,
    /// Use this map for every recording instead of choosing by geography.
    #[arg(long, value_name = "FILE")]
    pub map: Option<PathBuf>,
    /// Motion compensation: paper, ctrv or none. Overrides [motion] compensation.
    #[arg(long)]
    pub compensation: Option<motion::Compensation>,
    /// Extra exports, comma-separated: kitti (SemanticKITTI velodyne/labels/probs), las
    /// (LAS 1.4 with P(road) and ground as extra bytes), foxglove (foxglove/RECORDING.mcap:
    /// labelled clouds, ground-truth grids, GNSS fixes, transforms and road edges with
    /// Foxglove's schemas). Adds to [dataset] exports.
    #[arg(long, value_delimiter = ',')]
    pub export: Vec<Export>,
    /// Relabel every recording even when nothing changed.
    #[arg(long)]
    pub force: bool,
    /// Worker threads (default: one per core).
    #[arg(long)]
    pub threads: Option<usize>,
    /// When another process is writing or reading OUT/NAME (its lock OUT/.NAME.lock is
    /// held), wait for it to finish instead of failing at once.
    #[arg(long)]
    pub wait: bool,
    /// Label only shard I of N (1 ≤ I ≤ N) into the partial dataset OUT/NAME-shard-I-of-N;
    /// `labeler merge` joins the N parts into the dataset a whole run gives. Every shard
    /// plans the same work units from the same inputs (recordings; those longer than
    /// [shard] window_s cut into time windows) and deals them by size, so the N tasks of a
    /// Slurm array or a Ray job need no coordination. A finished shard rerun does nothing.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<ShardSpec>,
    /// Cut recordings longer than DUR into time windows with --shard: 10m, 600s, 0 (never).
    /// Overrides [shard] window_s.
    #[arg(long, value_name = "DUR", value_parser = parse_window_s)]
    pub window: Option<f64>,
}

/// A duration (`10m`, `600s`, `1h`) or 0.
fn parse_window_s(s: &str) -> Result<f64, String> {
    if s.trim().parse::<f64>() == Ok(0.0) {
        return Ok(0.0);
    }
    super::simulate::parse_duration_s(s)
}

#[derive(Debug, Serialize)]
struct RunSummary<'a> {
    /// `I/N` for a sharded run's partial dataset.
    #[serde(skip_serializing_if = "Option::is_none")]
    shard: Option<String>,
    dataset: String,
    up_to_date: bool,
    recordings: usize,
    relabelled: &'a [String],
    reused: &'a [String],
    ignored: &'a [String],
    failed: &'a [String],
    scans: usize,
    train_scans: usize,
    val_scans: usize,
    /// Left out of both splits by the buffer.
    buffer_scans: usize,
    skips: &'a BTreeMap<String, u64>,
    lost: u64,
    seconds: f64,
    scans_per_s: f64,
}

/// One spinner per recording being labelled.
struct Bars<'c> {
    ctx: &'c Ctx,
    bar: Mutex<Option<indicatif::ProgressBar>>,
}

impl RunProgress for Bars<'_> {
    fn recording_started(&self, id: &str) {
        if let Ok(mut b) = self.bar.lock() {
            *b = Some(super::progress_bar(None, id, self.ctx));
        }
    }
    fn scan_written(&self) {
        if let Ok(b) = self.bar.lock() {
            if let Some(b) = b.as_ref() {
                b.inc(1);
            }
        }
    }
    fn recording_finished(&self) {
        if let Ok(mut b) = self.bar.lock() {
            if let Some(b) = b.take() {
                b.finish_and_clear();
            }
        }
    }
    fn waiting_for_lock(&self, holder: &str) {
        eprintln!("waiting: the dataset is in use by {holder}");
    }
}

pub fn run(args: RunArgs, ctx: &Ctx) -> anyhow::Result<Outcome> {
    let mut t0 = Instant::now();
    let mut cfg = ctx.config.clone();
    if let Some(e) = args.every {
        cfg.select.every_m = e;
    }
    if let Some(c) = args.compensation {
        cfg.motion.compensation = c;
    }
    if let Some(w) = args.window {
        cfg.shard.window_s = w;
    }
    let mut exports: Vec<Export> = args.export.clone();
    for e in &cfg.dataset.exports {
        exports.push(
            <Export as clap::ValueEnum>::from_str(e, false).map_err(|_| {
                UsageError(format!(
                    "[dataset] exports: unknown export {e:?} (kitti, las, foxglove)"
                ))
            })?,
        );
    }
    exports.sort();
    exports.dedup();
    if args.name.is_empty() || args.name.contains(['/', '\\']) || args.name.starts_with('.') {
        return Err(UsageError(format!(
            "--name {:?}: expected a plain folder name",
            args.name
        ))
        .into());
    }

    // Inputs.
    let default_dirs = args.recordings == Path::new("recordings") && args.map.is_none();
    let (mut recordings, ignored) = if args.recordings.exists() {
        pipeline::find_recordings(&args.recordings)?
    } else {
        (Vec::new(), Vec::new())
    };
    if recordings.is_empty() && default_dirs {
        let bag = super::simulate::builtin_sample(ctx)?;
        recordings = pipeline::find_recordings(bag.parent().unwrap_or(Path::new(".")))?.0;
        // The summary's speed is the labelling's, not the simulation's.
        t0 = Instant::now();
    }
    if recordings.is_empty() {
        return Err(UsageError(format!(
            "{}: no recording (.mcap, .db3 or rosbag2 folder)",
            args.recordings.display()
        ))
        .into());
    }
    let maps = pipeline::load_maps(&args.maps, args.map.as_deref(), &cfg)?;
    if maps.is_empty() {
        return Err(UsageError(format!("{}: no map (.osm, .geojson)", args.maps.display())).into());
    }
    let (recordings, name, shard_run) = match args.shard {
        None => (recordings, args.name.clone(), None),
        Some(spec) => {
            // One Foxglove file per recording: a recording's windows would each write it.
            let window_s = if exports.contains(&Export::Foxglove) {
                0.0
            } else {
                cfg.shard.window_s
            };
            let units = shard::plan_units(&recordings, window_s, &cfg.recording);
            let run = ShardRun {
                spec,
                plan: units.iter().map(|u| u.found.unit_id()).collect(),
            };
            (
                shard::assign(&units, spec),
                spec.dataset_name(&args.name),
                Some(run),
            )
        }
    };
    let plan = RunPlan {
        recordings,
        ignored,
        maps,
        out_dir: args.out.clone(),
        name,
        config: cfg,
        exports,
        force: args.force,
        threads: args.threads.unwrap_or(0),
        wait: args.wait,
        shard: shard_run,
    };
    let bars = Bars {
        ctx,
        bar: Mutex::new(None),
    };
    let r = pipeline::run_dataset(&plan, &bars)?;
    report(ctx, &r, t0.elapsed().as_secs_f64())
}

fn report(ctx: &Ctx, r: &RunReport, secs: f64) -> anyhow::Result<Outcome> {
    let m = &r.manifest;
    let s = RunSummary {
        shard: m
            .shard
            .as_ref()
            .map(|sh| format!("{}/{}", sh.index, sh.count)),
        dataset: r.dataset.display().to_string(),
        up_to_date: r.up_to_date,
        recordings: m.recordings.len(),
        relabelled: &r.relabelled,
        reused: &r.reused,
        ignored: &r.ignored,
        failed: &r.failed,
        scans: m.scans,
        train_scans: m.split.train_scans,
        val_scans: m.split.val_scans,
        buffer_scans: m.split.buffer_scans,
        skips: &m.skips,
        lost: m.lost,
        seconds: secs,
        scans_per_s: if r.up_to_date || secs <= 0.0 {
            0.0
        } else {
            m.scans as f64 / secs
        },
    };
    if ctx.json {
        println!("{}", serde_json::to_string(&s)?);
        return Ok(Outcome::from_lost(r.lost()));
    }
    let up = if r.up_to_date {
        " (up to date: nothing to do)"
    } else {
        ""
    };
    println!("dataset      {}{up}", s.dataset);
    if let Some(sh) = &m.shard {
        println!(
            "shard        {}/{}: {} of the run's {} work unit(s)",
            sh.index,
            sh.count,
            sh.units.len(),
            sh.plan.len()
        );
    }
    let buffer = if s.buffer_scans > 0 {
        format!(
            ", {} within {} m of validation left out",
            s.buffer_scans, m.split.buffer_m
        )
    } else {
        String::new()
    };
    println!(
        "scans        {} labelled ({} train, {} val{buffer}) from {} recording(s)",
        s.scans, s.train_scans, s.val_scans, s.recordings
    );
    println!(
        "{:<24} {:>8} {:>10} {:>8}  skipped",
        "recording", "scans", "distance", "cand."
    );
    for rec in &m.recordings {
        let skips: Vec<String> = rec.skips.iter().map(|(k, v)| format!("{k} {v}")).collect();
        println!(
            "{:<24} {:>8} {:>9.0}m {:>8}  {}",
            rec.recording,
            rec.scans,
            rec.distance_m,
            rec.candidates,
            if skips.is_empty() {
                "-".to_string()
            } else {
                skips.join(", ")
            }
        );
    }
    for i in &r.ignored {
        println!("ignored      {i}");
    }
    for f in &r.failed {
        println!("failed       {f}");
    }
    if m.lost > 0 {
        println!(
            "lost         {} corrupt/dropped packets or bad messages (manifest.json lists them)",
            m.lost
        );
    }
    println!("time         {:.2} s ({:.1} scans/s)", secs, s.scans_per_s);
    Ok(Outcome::from_lost(r.lost()))
}
