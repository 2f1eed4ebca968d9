//! Command-line interface: one file per subcommand. The only place that knows about paths,
//! progress bars, stdout and exit codes.

use std::path::PathBuf;

use clap::{Parser, Subcommand};

use crate::config::Config;
use crate::error::Outcome;

pub mod classify;
pub mod config;
pub mod decode;
pub mod eval;
pub mod eval_grids;
pub mod grid;
pub mod grids;
pub mod ground;
pub mod ground_eval;
pub mod inspect;
pub mod map;
pub mod merge;
pub mod roadmap;
pub mod run;
pub mod simulate;
pub mod split;
pub mod train;

/// Turn Velodyne drive recordings and lane-level HD maps into LiDAR road-segmentation datasets.
///
/// Results go to stdout (a table, or JSON with --json); logs and progress bars go to stderr.
/// Exit codes: 0 ok, 1 error, 2 usage error, 3 finished but some data was skipped
/// (the summary says what and why).
#[derive(Debug, Parser)]
#[command(name = "labeler", version, propagate_version = true)]
pub struct Cli {
    /// More log output on stderr (-v info, -vv debug, -vvv trace).
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    pub verbose: u8,

    /// Print the command's summary as one JSON object on stdout.
    #[arg(long, global = true)]
    pub json: bool,

    /// Configuration file (TOML); any subset of the keys in labeler.toml.
    /// Default: ./labeler.toml when it exists, else the built-in defaults.
    #[arg(long, global = true, value_name = "FILE")]
    pub config: Option<PathBuf>,

    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Label a dataset: every recording × its HD map → labelled range images, Parquet,
    /// splits, ground-truth grids and a manifest under OUT/NAME/ (the main job).
    Run(run::RunArgs),
    /// Join the partial datasets of a sharded run (`run --shard I/N`) into one dataset.
    Merge(merge::MergeArgs),
    /// Regenerate a dataset's spatially disjoint train/validation split without relabelling.
    Split(split::SplitArgs),
    /// Map-derived ground-truth grids along a whole drive (every rotation or every N metres).
    Grids(grids::GridsArgs),
    /// Label quality of a dataset built from simulated recordings, against simulator truth.
    Eval(eval::EvalArgs),
    /// Estimated evidential road grids against ground-truth grids, scan by scan: Map-Score,
    /// Overall Error, cross-correlation, precision / recall / F1 / IoU, CSV and plot.
    EvalGrids(eval_grids::EvalGridsArgs),
    /// Evidential road grid over a drive: fused per-point masses of the classifiers, conflict
    /// analysis, road-object clusters, accumulation with CAN odometry (paper section 7).
    Roadmap(roadmap::RoadmapArgs),
    /// Show what a recording holds: topics, message types, counts, time span, and for Velodyne
    /// data the sensor model, return mode, RPM, packets per rotation, rotations and dropped packets.
    Inspect(inspect::InspectArgs),
    /// Decode Velodyne data into one range image (.npy) and/or point cloud (.pcd) per rotation.
    Decode(decode::DecodeArgs),
    /// Lane-level HD maps (Lanelet2 OSM, GeoJSON): info, render, query.
    #[command(subcommand)]
    Map(map::MapCommand),
    /// Map-derived ground-truth grid (road / not road / do-not-care) around one vehicle pose.
    Grid(grid::GridArgs),
    /// Ground flags (Patchwork++ or Chu et al. 2017) for a KITTI .bin, a PCD or a recording,
    /// as uint8 .npy.
    Ground(ground::GroundArgs),
    /// Ground segmentation scored on SemanticKITTI-format frames: precision, recall, F1 per
    /// frame, pooled, by range band and by class, for both methods.
    GroundEval(ground_eval::GroundEvalArgs),
    /// Simulate a town and a drive: a Lanelet2 map, a ROS 2 bag (MCAP) and per-point truth.
    Simulate(simulate::SimulateArgs),
    /// Print the configuration in effect (or the built-in defaults) as TOML.
    Config(config::ConfigArgs),
    /// GLR point classifiers as evidential mass sources: train, predict masses, evaluate fusions.
    #[command(subcommand)]
    Classify(classify::ClassifyCommand),
    /// Train a network (RoadSeg and its variants, or SqueezeSegV2) on a dataset's train split,
    /// keeping the epoch with the best validation F1 as a safetensors model for `--models`.
    ///
    /// Example: `labeler train out/dataset --variant roadseg-cartesian --out rc.safetensors`
    Train(train::TrainArgs),
}

/// What every command gets besides its own arguments.
#[derive(Debug, Clone)]
pub struct Ctx {
    pub json: bool,
    pub verbose: u8,
    pub config: Config,
}

/// A usage error found after parsing (bad combination of arguments): exit code 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

pub fn init_logging(verbose: u8) {
    let level = match verbose {
        0 => log::LevelFilter::Warn,
        1 => log::LevelFilter::Info,
        2 => log::LevelFilter::Debug,
        _ => log::LevelFilter::Trace,
    };
    let _ = env_logger::Builder::new()
        .filter_level(level)
        .format_timestamp(None)
        .target(env_logger::Target::Stderr)
        .try_init();
}

pub fn run(cli: Cli) -> anyhow::Result<Outcome> {
    let config = Config::load(cli.config.as_deref())?;
    let ctx = Ctx {
        json: cli.json,
        verbose: cli.verbose,
        config,
    };
    match cli.command {
        Command::Run(args) => run::run(args, &ctx),
        Command::Merge(args) => merge::run(args, &ctx),
        Command::Split(args) => split::run(args, &ctx),
        Command::Grids(args) => grids::run(args, &ctx),
        Command::Eval(args) => eval::run(args, &ctx),
        Command::EvalGrids(args) => eval_grids::run(args, &ctx),
        Command::Roadmap(args) => roadmap::run(args, &ctx),
        Command::Inspect(args) => inspect::run(args, &ctx),
        Command::Decode(args) => decode::run(args, &ctx),
        Command::Map(cmd) => map::run(cmd, &ctx),
        Command::Grid(args) => grid::run(args, &ctx),
        Command::Ground(args) => ground::run(args, &ctx),
        Command::GroundEval(args) => ground_eval::run(args, &ctx),
        Command::Simulate(args) => simulate::run(args, &ctx),
        Command::Config(args) => config::run(args, &ctx),
        Command::Classify(cmd) => classify::run(cmd, &ctx),
        Command::Train(args) => train::run(args, &ctx),
    }
}

/// The lock of the dataset folder `dir` for the life of the returned value: `Write` for the
/// commands that rewrite it, `Read` for those that read it (none when `dir` is not a folder, so
/// the command reports that itself; none, with a warning, when the lock file cannot be created
/// beside a dataset on a read-only share). `wait`: block while another process holds it.
pub fn lock_dataset(
    dir: &std::path::Path,
    access: crate::dataset::lock::Access,
    wait: bool,
) -> anyhow::Result<Option<crate::dataset::lock::DatasetLock>> {
    use crate::dataset::lock::{Access, DatasetLock, LockError};
    if !dir.is_dir() {
        return Ok(None);
    }
    let on_wait = |holder: &str| eprintln!("waiting: {} is in use by {holder}", dir.display());
    match DatasetLock::acquire(dir, access, wait, &on_wait) {
        Ok(l) => Ok(Some(l)),
        Err(LockError::Io { path, source }) if access == Access::Read => {
            log::warn!(
                "reading {} without its lock ({}: {source})",
                dir.display(),
                path.display()
            );
            Ok(None)
        }
        Err(e) => Err(e.into()),
    }
}

/// A progress bar on stderr, hidden when stderr is not a terminal or logs are verbose.
pub fn progress_bar(len: Option<u64>, what: &str, ctx: &Ctx) -> indicatif::ProgressBar {
    use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
    let bar = match len {
        Some(n) => ProgressBar::new(n),
        None => ProgressBar::new_spinner(),
    };
    let template = if len.is_some() {
        "{msg:>10} [{bar:30}] {pos}/{len} {per_sec} eta {eta}"
    } else {
        "{msg:>10} {spinner} {pos} {per_sec}"
    };
    if let Ok(style) = ProgressStyle::with_template(template) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_message(what.to_string());
    if ctx.verbose > 0 {
        bar.set_draw_target(ProgressDrawTarget::hidden());
    } else {
        bar.set_draw_target(ProgressDrawTarget::stderr());
    }
    bar
}

/// Decoder settings shared by the commands that decode Velodyne data; each overrides the
/// `[decode]` key of the same name in the config.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct SensorArgs {
    /// Sensor model, overriding the packets' product id: VLP-32C, VLP-16 or HDL-32E.
    #[arg(long, value_name = "MODEL")]
    pub sensor: Option<String>,
    /// ROS velodyne_pointcloud calibration YAML (default: the model's built-in table).
    #[arg(long, value_name = "YAML")]
    pub calibration: Option<PathBuf>,
    /// Azimuth where one rotation ends and the next begins, degrees [0, 360)
    /// (0 = forward, clockwise seen from above).
    #[arg(long, value_name = "DEG")]
    pub cut_azimuth: Option<f64>,
    /// Drop points at or below this range, metres (default 0.3).
    #[arg(long, value_name = "M")]
    pub min_range: Option<f64>,
    /// Drop points at or beyond this range, metres (default 300).
    #[arg(long, value_name = "M")]
    pub max_range: Option<f64>,
    /// Dual-return data: keep "all" returns (flagged), only "strongest" or only "last".
    #[arg(long, value_name = "WHICH")]
    pub returns: Option<Returns>,
    /// Range-image columns per rotation (default 1800 = 0.2°).
    #[arg(long, value_name = "N")]
    pub columns: Option<usize>,
}

impl SensorArgs {
    /// `base` with these overrides, checked.
    pub fn apply(
        &self,
        base: &crate::sensor::velodyne::DecodeConfig,
    ) -> Result<crate::sensor::velodyne::DecodeConfig, UsageError> {
        let mut c = base.clone();
        if let Some(s) = &self.sensor {
            c.sensor = Some(s.clone());
        }
        if let Some(p) = &self.calibration {
            c.calibration = Some(p.clone());
        }
        if let Some(v) = self.cut_azimuth {
            c.cut_azimuth_deg = v;
        }
        if let Some(v) = self.min_range {
            c.min_range_m = v;
        }
        if let Some(v) = self.max_range {
            c.max_range_m = v;
        }
        if let Some(v) = self.returns {
            use crate::sensor::velodyne::ReturnFilter;
            c.returns = match v {
                Returns::All => ReturnFilter::All,
                Returns::Strongest => ReturnFilter::Strongest,
                Returns::Last => ReturnFilter::Last,
            };
        }
        if let Some(v) = self.columns {
            c.columns = v;
        }
        c.validate().map_err(UsageError)?;
        Ok(c)
    }
}

/// `--returns` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Returns {
    All,
    Strongest,
    Last,
}
