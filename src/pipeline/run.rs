//! A labelling run over many drives into one dataset (`labeler run`):
//! 1. the dataset's exclusive lock is taken (one writer per dataset), every recording is
//!    keyed by its bytes, the maps and the settings that change labels; when every key
//!    matches the committed dataset, nothing is done;
//! 2. a staging folder of these settings is opened beside the dataset; recordings whose key matches the staged
//!    (interrupted run) or committed state are reused, the others are labelled:
//!    [`super::open_drive`], then the decoder thread feeds the rotations the
//!    [`SelectionPlan`] takes to worker threads, which label them ([`super::label_scan`]) and
//!    write their files ([`ScanOutputs`]);
//! 3. splits, statistics, `dataset.parquet` and `manifest.json` are written
//!    ([`manifest::finalize`]), the staging folder is synced and swapped in.

use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Instant;

use rayon::prelude::*;

use super::decode::PipelineError;
use super::drive::{open_drive, DriveError, Found, MapFile};
use super::label::{label_scan, labelled_channels, LabelSetup, ScanMotion};
use super::selection::SelectionPlan;
use crate::config::Config;
use crate::dataset::fanout::{Export, FanoutError, ScanOutputs};
use crate::dataset::foxglove::FoxgloveExport;
use crate::dataset::lock::{Access, DatasetLock, LockError};
use crate::dataset::manifest::{self, FinalizeInputs, ImageLayout, Manifest, ManifestError};
use crate::dataset::store::{self, RecordingState, ScanMeta, Store};
use crate::dataset::{self, Durability};
use crate::error::error_chain;
use crate::sensor::velodyne::Scan;

/// How often the staging folder's filesystem is flushed while a run writes it (see
/// [`dataset::PeriodicFlush`]).
const FLUSH_PERIOD: std::time::Duration = std::time::Duration::from_millis(500);

/// Everything a run needs, resolved by the caller.
pub struct RunPlan {
    pub recordings: Vec<Found>,
    /// Inputs found but not labelled, with why (reported as they are).
    pub ignored: Vec<String>,
    pub maps: Vec<MapFile>,
    /// The dataset goes to `out_dir/name/`.
    pub out_dir: PathBuf,
    pub name: String,
    pub config: Config,
    /// Sorted, without duplicates.
    pub exports: Vec<Export>,
    /// Relabel every recording even when nothing changed.
    pub force: bool,
    /// Worker threads; 0: one per core.
    pub threads: usize,
    /// When another process holds the dataset's lock, wait for it instead of failing.
    pub wait: bool,
    /// One shard of a sharded run: `recordings` are this shard's units, the dataset is the
    /// partial one ([`super::shard`]).
    pub shard: Option<ShardRun>,
}

/// A shard's place in the sharded run.
#[derive(Debug, Clone)]
pub struct ShardRun {
    pub spec: super::shard::ShardSpec,
    /// Every unit of the run (ids, in plan order).
    pub plan: Vec<String>,
}

/// Hooks for a progress display; every method has a default that does nothing.
pub trait RunProgress: Sync {
    /// A recording starts being labelled.
    fn recording_started(&self, _id: &str) {}
    /// One more scan of it is written (called from worker threads).
    fn scan_written(&self) {}
    /// The recording is done.
    fn recording_finished(&self) {}
    /// The dataset is locked by `holder` and the run waits for it (`RunPlan::wait`).
    fn waiting_for_lock(&self, _holder: &str) {}
}

/// No progress display.
pub struct NoProgress;
impl RunProgress for NoProgress {}

/// What a run did.
#[derive(Debug, Clone)]
pub struct RunReport {
    /// The committed dataset folder.
    pub dataset: PathBuf,
    pub manifest: Manifest,
    /// Nothing had changed: nothing was done.
    pub up_to_date: bool,
    pub relabelled: Vec<String>,
    pub reused: Vec<String>,
    pub ignored: Vec<String>,
    /// "path: error" of every recording that could not be labelled.
    pub failed: Vec<String>,
}

impl RunReport {
    /// Data lost or left out: corrupt or dropped packets, failed recordings, scans without a
    /// pose or without the speed to compensate them (a nonzero value is exit code 3).
    pub fn lost(&self) -> u64 {
        let m = &self.manifest;
        let skipped = |k: &str| m.skips.get(k).copied().unwrap_or(0);
        m.lost + self.failed.len() as u64 + skipped("no_pose") + skipped("no_speed")
    }
}

/// Why a run failed as a whole (the previous dataset, if any, is unchanged).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RunError {
    #[error(transparent)]
    Drive(#[from] DriveError),
    #[error(transparent)]
    Lock(#[from] LockError),
    /// Output failures end the run (a full disk is not the recording's fault); the staging
    /// folder keeps the recordings finished so far for the next run.
    #[error("{}: cannot write its labelled scans into {}", recording.display(), staging.display())]
    Write {
        recording: PathBuf,
        staging: PathBuf,
        #[source]
        source: Box<FanoutError>,
    },
    #[error("{what} {}", path.display())]
    Io {
        what: &'static str,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot start worker threads")]
    Threads(#[source] rayon::ThreadPoolBuildError),
    #[error("cannot serialize the settings")]
    Settings(#[source] serde_json::Error),
    #[error(
        "no recording could be labelled (the previous dataset, if any, is unchanged):\n  {}",
        failed.join("\n  ")
    )]
    NothingLabelled { failed: Vec<String> },
    /// The image's path is in the source's message.
    #[error("cannot learn the image layout from the first labelled scan")]
    ReadImage {
        #[source]
        source: dataset::npy::NpyError,
    },
    #[error(transparent)]
    Manifest(#[from] ManifestError),
}

/// Why one recording could not be labelled (the run goes on with the others).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LabelError {
    #[error(transparent)]
    Drive(#[from] DriveError),
    #[error(transparent)]
    Decode(#[from] PipelineError),
    #[error(transparent)]
    Write(#[from] FanoutError),
    #[error("labelling worker panicked")]
    WorkerPanicked,
}

fn io_err(what: &'static str, path: &Path) -> impl FnOnce(std::io::Error) -> RunError {
    let path = path.to_path_buf();
    move |source| RunError::Io { what, path, source }
}

/// The settings that change labels or files, hashed into every recording's key.
fn settings_key(cfg: &Config, exports: &[Export]) -> Result<String, serde_json::Error> {
    // skip_chunks changes how much of a bag is read, not what is labelled.
    let mut select = serde_json::to_value(&cfg.select)?;
    if let Some(m) = select.as_object_mut() {
        m.remove("skip_chunks");
    }
    let v = serde_json::json!({
        "decode": cfg.decode, "map": cfg.map, "grid": cfg.grid, "ground": cfg.ground,
        "label": cfg.label, "select": select, "motion": cfg.motion,
        "vehicles": cfg.vehicles, "dataset": cfg.dataset, "recording": cfg.recording,
        "exports": exports, "version": env!("CARGO_PKG_VERSION"),
    });
    Ok(store::hash_str(&serde_json::to_string(&v)?))
}

/// Label `plan.recordings` into `plan.out_dir/plan.name/` (steps above).
pub fn run_dataset(plan: &RunPlan, progress: &dyn RunProgress) -> Result<RunReport, RunError> {
    let cfg = &plan.config;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(plan.threads)
        .build()
        .map_err(RunError::Threads)?;
    let maps_key = store::hash_str(
        &plan
            .maps
            .iter()
            .map(|m| format!("{}={}", m.path.display(), m.hash))
            .collect::<Vec<_>>()
            .join(";"),
    );
    let settings = settings_key(cfg, &plan.exports).map_err(RunError::Settings)?;
    std::fs::create_dir_all(&plan.out_dir).map_err(io_err("cannot create", &plan.out_dir))?;
    let dataset_dir = plan.out_dir.join(&plan.name);
    // Held until the run returns: the kernel releases it if the run dies.
    let _lock = DatasetLock::acquire(&dataset_dir, Access::Write, plan.wait, &|holder| {
        progress.waiting_for_lock(holder)
    })?;
    let tag = store::hash_str(&format!("{maps_key}/{settings}"));
    let store = Store::open(&plan.out_dir, &plan.name, &tag[..16])
        .map_err(io_err("cannot open dataset", &dataset_dir))?;

    let t_hash = Phase::start();
    let mut keys = Vec::new();
    for f in &plan.recordings {
        let h = store::hash_path(&f.path).map_err(io_err("cannot read", &f.path))?;
        keys.push(store::hash_str(&format!("{h}/{maps_key}/{settings}")));
    }
    log::info!(
        "{} recording(s) hashed in {}",
        plan.recordings.len(),
        t_hash.done()
    );
    let ids: Vec<String> = plan.recordings.iter().map(|f| f.unit_id()).collect();
    let report = |manifest, up_to_date, relabelled, reused, failed| RunReport {
        dataset: dataset_dir.clone(),
        manifest,
        up_to_date,
        relabelled,
        reused,
        ignored: plan.ignored.clone(),
        failed,
    };

    // Nothing changed: nothing to do.
    let previous: Option<Manifest> = std::fs::read(store.final_dir.join("manifest.json"))
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok());
    let same_split = |m: &Manifest| {
        m.split.val_fraction == cfg.split.val_fraction
            && m.split.tile_m == cfg.split.tile_m
            && m.split.seed == cfg.split.seed
            && m.split.buffer_m == cfg.split.buffer_m
    };
    let unchanged = !plan.force
        && store.current_recordings() == {
            let mut v = ids.clone();
            v.sort();
            v
        }
        && plan.recordings.iter().zip(&keys).all(|(f, k)| {
            store
                .current(&f.unit_id())
                .is_some_and(|s| &s.key == k && s.window == f.window)
        });
    if let Some(m) = previous.filter(|m| unchanged && same_split(m)) {
        return Ok(report(m, true, vec![], ids, vec![]));
    }

    store.begin(&ids).map_err(io_err(
        "cannot prepare the staging folder",
        &store.staging_dir,
    ))?;
    // One sync of the staging folder at commit instead of one per file.
    let durability = Durability::Deferred;
    let flush = dataset::PeriodicFlush::start(&store.staging_dir, FLUSH_PERIOD);
    let mut states: Vec<RecordingState> = Vec::new();
    let mut relabelled = Vec::new();
    let mut reused = Vec::new();
    let mut failed = Vec::new();
    for (f, key) in plan.recordings.iter().zip(&keys) {
        let unit = f.unit_id();
        let same = |s: &RecordingState| &s.key == key && s.window == f.window;
        if !plan.force {
            if let Some(st) = store.staged(&unit).filter(same) {
                log::info!("{unit}: resumed from the interrupted run");
                reused.push(unit);
                states.push(st);
                continue;
            }
            if let Some(st) = store.current(&unit).filter(same) {
                store.adopt(&st).map_err(io_err(
                    "cannot reuse the previous dataset's files in",
                    &store.staging_dir,
                ))?;
                reused.push(unit);
                states.push(st);
                continue;
            }
        }
        if let Some(st) = store.staged(&unit) {
            store.discard_staged(&st);
        }
        match label_recording(plan, f, key, &store, durability, &pool, progress) {
            Ok(st) => {
                store.save(&st).map_err(io_err(
                    "cannot record the recording's state in",
                    &store.staging_dir,
                ))?;
                relabelled.push(unit);
                states.push(st);
            }
            Err(LabelError::Write(source)) => {
                // The recordings finished so far stay staged for the next run.
                let _ = store.tidy(&ids);
                return Err(RunError::Write {
                    recording: f.path.clone(),
                    staging: store.staging_dir.clone(),
                    source: Box::new(source),
                });
            }
            Err(e) => {
                // Drive errors name the recording already.
                let line = match &e {
                    LabelError::Drive(_) => error_chain(&e),
                    _ => format!("{}: {}", f.path.display(), error_chain(&e)),
                };
                log::error!("{line}");
                failed.push(line);
            }
        }
    }
    // A shard may hold no unit (more shards than units) or only failed ones: its partial
    // dataset still says so, for the merge.
    if states.is_empty() && plan.shard.is_none() {
        return Err(RunError::NothingLabelled { failed });
    }
    let rows = states
        .iter()
        .flat_map(|s| s.scans.first())
        .next()
        .map(|s| scan_rows(&store.staging_dir, s))
        .transpose()?
        .unwrap_or(0);
    let layout = ImageLayout {
        rows,
        cols: cfg.decode.columns,
        channels: labelled_channels(),
    };
    let t_finalize = Phase::start();
    let manifest = manifest::finalize(
        &store.staging_dir,
        &states,
        FinalizeInputs {
            split: &cfg.split,
            parquet: cfg.writers.parquet(),
            parquet_layout: cfg.writers.parquet_layout,
            parquet_from: None,
            config: serde_json::to_value(cfg).map_err(RunError::Settings)?,
            layout,
            maps: plan
                .maps
                .iter()
                .map(|m| (m.path.display().to_string(), m.hash.clone()))
                .collect(),
            recordings_dir: folder_of(plan.recordings.first().map(|f| f.path.as_path())),
            maps_dir: folder_of(plan.maps.first().map(|m| m.path.as_path())),
            map_repairs: plan
                .maps
                .iter()
                .map(|m| {
                    let s = crate::map::RepairSummary::of(&m.repairs);
                    (m.path.display().to_string(), s)
                })
                .collect(),
            durability,
            shard: plan.shard.as_ref().map(|sh| manifest::ShardSummary {
                index: sh.spec.index,
                count: sh.spec.count,
                plan: sh.plan.clone(),
                units: ids.clone(),
                failed: failed.clone(),
                settings: settings.clone(),
            }),
        },
    )?;
    log::info!(
        "dataset.parquet, splits, statistics and exports in {}",
        t_finalize.done()
    );
    let t_commit = Phase::start();
    drop(flush);
    store
        .commit()
        .map_err(io_err("cannot swap the new dataset in at", &dataset_dir))?;
    log::info!(
        "staging folder synced and swapped in in {}",
        t_commit.done()
    );
    Ok(report(manifest, false, relabelled, reused, failed))
}

/// Image rows of a written scan (the dataset's layout).
fn scan_rows(dir: &Path, s: &ScanMeta) -> Result<usize, RunError> {
    let path = dir.join(manifest::image_file(&s.name));
    let (shape, _) =
        dataset::npy::read_npy_f32(&path).map_err(|source| RunError::ReadImage { source })?;
    Ok(shape.first().copied().unwrap_or(0))
}

/// A labelling job for the workers.
struct Job {
    k: u64,
    scan: Scan,
    motion: ScanMotion,
    /// Vehicle latitude, longitude, height at the scan start (Foxglove export only).
    fix_deg_m: Option<[f64; 3]>,
}

/// The Foxglove export of a recording, relative to the dataset.
fn foxglove_rel(recording: &str) -> String {
    format!("foxglove/{recording}.mcap")
}

/// The absolute folder holding `path` (a recording or a map), for the manifest.
fn folder_of(path: Option<&Path>) -> Option<String> {
    let abs = std::fs::canonicalize(path?).ok()?;
    Some(abs.parent()?.display().to_string())
}

/// Label one recording into the staging folder; its state for the store.
fn label_recording(
    plan: &RunPlan,
    f: &Found,
    key: &str,
    store: &Store,
    durability: Durability,
    pool: &rayon::ThreadPool,
    progress: &dyn RunProgress,
) -> Result<RecordingState, LabelError> {
    let cfg = &plan.config;
    let t_open = Phase::start();
    let mut drive = open_drive(&f.path, &plan.maps, cfg)?;
    // The trajectory's series grow with the drive: file-backed, they leave anonymous memory.
    if let Err(e) = drive.trajectory.spill_into(&store.staging_dir) {
        log::debug!("{}: trajectory kept in memory ({e})", f.id);
    }
    log::info!("{}: inputs, map and trajectory in {}", f.id, t_open.done());
    let t_label = Phase::start();
    let crs = drive.projector.crs().to_string();
    // base_link lies on the ground under the vehicle (REP 105), so the lidar's height in it
    // is its height above the road.
    let sensor_height_m = drive.inputs.extrinsics.lidar_in_base.t[2] as f32;
    let setup = LabelSetup {
        ground: &cfg.ground,
        label: &cfg.label,
        compensation: cfg.motion.compensation,
        road: &drive.road,
        extrinsics: &drive.inputs.extrinsics,
        columns: cfg.decode.columns,
        sensor_height_m,
    };
    let spec = cfg.grid.spec();
    let channels = labelled_channels();
    let foxglove = if plan.exports.contains(&Export::Foxglove) {
        let path = store.staging_dir.join(foxglove_rel(&f.id));
        Some(FoxgloveExport::create(&path, &drive.road, &crs).map_err(FanoutError::Foxglove)?)
    } else {
        None
    };
    let outputs = ScanOutputs {
        dir: &store.staging_dir,
        recording: &f.id,
        crs: &crs,
        channels: &channels,
        exports: &plan.exports,
        cfg,
        road: &drive.road,
        spec: &spec,
        durability,
        foxglove: foxglove.as_ref(),
    };
    let selection = SelectionPlan::new(cfg, &drive.track, &drive.trajectory, drive.road.extent_m())
        .with_window(f.window);

    progress.recording_started(&f.id);
    // Room for the decoder to run ahead (a decoded rotation is about 2 MB): through a stretch of
    // rotations the variance gate refuses, the workers label the backlog instead of idling.
    let queue = (2 * pool.current_num_threads()).max(32);
    let (tx, rx) = mpsc::sync_channel::<Job>(queue);

    let (selected, metas) = std::thread::scope(|s| -> Result<_, LabelError> {
        let workers = s.spawn(|| -> Result<Vec<ScanMeta>, FanoutError> {
            pool.install(|| {
                rx.into_iter()
                    .par_bridge()
                    .map(|job: Job| -> Result<ScanMeta, FanoutError> {
                        let out = label_scan(&setup, &job.scan, &job.motion);
                        let meta = outputs.write(
                            job.k,
                            job.scan.start_ns,
                            &job.motion,
                            job.fix_deg_m,
                            out,
                        )?;
                        progress.scan_written();
                        // Now and then: freed image buffers otherwise stay resident (see
                        // `release_free_heap`), more of them the longer the drive.
                        if job.k.is_multiple_of(TRIM_EVERY_SCANS) {
                            crate::platform::release_free_heap();
                        }
                        Ok(meta)
                    })
                    .collect()
            })
        });
        let result = selection.decode(&drive.rec, &cfg.decode, &mut |k, scan, motion| {
            let fix_deg_m = foxglove.as_ref().and_then(|_| {
                let b = &motion.base;
                let (lat, lon) = drive.projector.inverse(b.east_m, b.north_m).ok()?;
                Some([lat, lon, b.up_m])
            });
            tx.send(Job {
                k,
                scan,
                motion,
                fix_deg_m,
            })
            .map_err(|_| "the labelling workers stopped (see the error below)".to_string())
        });
        drop(tx);
        let metas = workers.join().map_err(|_| LabelError::WorkerPanicked)??;
        Ok((result?, metas))
    })?;
    progress.recording_finished();
    log::info!(
        "{}: {} scans decoded, labelled and written in {}",
        f.id,
        metas.len(),
        t_label.done()
    );
    let mut metas = metas;
    metas.sort_by_key(|m| m.scan_index);
    if let Some(fx) = foxglove {
        fx.finish().map_err(FanoutError::Foxglove)?;
        // A per-recording file, indexed under the recording's first scan so that incremental
        // runs carry it with the recording.
        if let Some(first) = metas.first_mut() {
            first.files.push(foxglove_rel(&f.id));
        }
    }
    let decoded = &selected.decoded;
    let (inputs, trajectory) = (&drive.inputs, &drive.trajectory);
    Ok(RecordingState {
        recording: f.id.clone(),
        key: key.to_string(),
        map: drive.map.path.display().to_string(),
        crs,
        extrinsics_source: inputs.extrinsics_source.clone(),
        distance_m: selection.odometer().total_m(),
        duration_s: trajectory
            .span_ns()
            .map_or(0.0, |(a, b)| (b - a) as f64 * 1e-9),
        candidates: selected.candidates,
        skips: selected.skips.clone(),
        lost: decoded.lost()
            + inputs.skipped.values().sum::<u64>()
            + trajectory.skipped.values().sum::<u64>(),
        lost_reasons: decoded
            .skips
            .iter()
            .map(|s| s.reason.clone())
            .chain(
                inputs
                    .skipped
                    .iter()
                    .chain(&trajectory.skipped)
                    .map(|(k, v)| format!("{k} ({v}×)")),
            )
            .collect(),
        scans: metas,
        window: f.window,
    })
}

/// Rotation-index stride of the hand-backs of the allocator's free pages.
const TRIM_EVERY_SCANS: u64 = 16;

/// Wall and process CPU time of one phase of a run, for `-v` logs: CPU near 2× wall on two
/// cores means the phase keeps both busy.
struct Phase {
    wall: Instant,
    cpu_s: f64,
}

impl Phase {
    fn start() -> Phase {
        Phase {
            wall: Instant::now(),
            cpu_s: crate::platform::process_cpu_s(),
        }
    }

    fn done(&self) -> String {
        format!(
            "{:.2} s ({:.2} s CPU)",
            self.wall.elapsed().as_secs_f64(),
            crate::platform::process_cpu_s() - self.cpu_s
        )
    }
}
