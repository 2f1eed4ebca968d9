//! `labeler run`: every recording × its map → a labelled dataset under OUT/NAME/.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Instant;

use anyhow::Context;
use clap::{Args, ValueEnum};
use rayon::prelude::*;
use serde::Serialize;

use super::{Ctx, UsageError};
use crate::config::Config;
use crate::dataset::manifest::{self, FinalizeInputs, ImageLayout};
use crate::dataset::store::{self, RecordingState, ScanMeta, Store};
use crate::dataset::{self, labelled::LabelledScan};
use crate::error::Outcome;
use crate::geo::Projector;
use crate::label::select::{self, Candidate, Odometer, Selector, SkipCounts, SkipReason};
use crate::map::{self, RoadMap, SourceMap};
use crate::motion;
use crate::pipeline::{self, LabelSetup, LabelledRotation, ScanMotion};
use crate::recording;
use crate::sensor::velodyne::{Scan, SkipPoints};

/// How often the staging folder's filesystem is flushed while a run writes it (see
/// [`dataset::PeriodicFlush`]).
const FLUSH_PERIOD: std::time::Duration = std::time::Duration::from_millis(500);

/// Example: `labeler run --every 10m` (recordings/ × maps/ → out/dataset/).
///
/// For each recording (ROS 2 bag: .mcap, .db3 or a bag folder) the map whose extent holds its
/// trajectory is chosen; one complete rotation every DIST travelled whose GNSS variances are
/// at most [select] max_variance_m2 is labelled: ground detection, motion compensation,
/// projection into the map, P(road) = Φ(d/σ_b). Outputs under OUT/NAME/ (schemas/dataset.md):
/// scans/*.npy, previews/*.png, grids/*.npy, dataset.parquet, splits/, manifest.json, and
/// with --export the SemanticKITTI and LAS files. Incremental: recordings whose bytes, map
/// and settings are unchanged are not relabelled; an interrupted run leaves the previous
/// dataset intact and resumes. When RECORDINGS is the default and holds no recording, the
/// built-in sample drive is simulated into recordings/ and maps/ first.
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
    /// (LAS 1.4 with P(road) and ground as extra bytes). Adds to [dataset] exports.
    #[arg(long, value_delimiter = ',')]
    pub export: Vec<Export>,
    /// Relabel every recording even when nothing changed.
    #[arg(long)]
    pub force: bool,
    /// Worker threads (default: one per core).
    #[arg(long)]
    pub threads: Option<usize>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Export {
    Kitti,
    Las,
}

/// A recording found in the recordings folder.
#[derive(Debug, Clone)]
pub struct Found {
    pub path: PathBuf,
    /// File name used in the dataset (state file, scan names).
    pub id: String,
}

/// Recordings in `dir`: .mcap and .db3 files and rosbag2 folders (metadata.yaml). A .db3
/// inside a bag folder belongs to the folder. pcap captures carry no GNSS covariance and are
/// reported, not labelled.
pub fn find_recordings(dir: &Path) -> anyhow::Result<(Vec<Found>, Vec<String>)> {
    let mut found = Vec::new();
    let mut ignored = Vec::new();
    let entries =
        std::fs::read_dir(dir).with_context(|| format!("cannot list {}", dir.display()))?;
    let mut paths: Vec<PathBuf> = entries.flatten().map(|e| e.path()).collect();
    paths.sort();
    for p in paths {
        let name = p
            .file_name()
            .map(|n| n.to_string_lossy().to_string())
            .unwrap_or_default();
        if name.starts_with('.') {
            continue;
        }
        let ext = p
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        if p.is_dir() {
            if p.join("metadata.yaml").exists() {
                found.push(Found {
                    path: p.clone(),
                    id: name,
                });
            }
            continue;
        }
        match ext.as_deref() {
            Some("mcap") | Some("db3") => {
                let stem = p
                    .file_stem()
                    .map(|s| s.to_string_lossy().to_string())
                    .unwrap_or(name.clone());
                found.push(Found {
                    path: p.clone(),
                    id: stem,
                })
            }
            Some("pcap") | Some("pcapng") => ignored.push(format!(
                "{}: pcap captures carry no GNSS covariance; not labelled",
                p.display()
            )),
            _ => {}
        }
    }
    Ok((found, ignored))
}

/// A map read and checked; projected per recording CRS when chosen.
pub struct MapFile {
    pub path: PathBuf,
    pub hash: String,
    pub source: SourceMap,
}

pub fn load_maps(dir: &Path, only: Option<&Path>, cfg: &Config) -> anyhow::Result<Vec<MapFile>> {
    let mut paths = Vec::new();
    if let Some(p) = only {
        paths.push(p.to_path_buf());
    } else {
        let entries =
            std::fs::read_dir(dir).with_context(|| format!("cannot list {}", dir.display()))?;
        for e in entries.flatten() {
            let p = e.path();
            let ext = p
                .extension()
                .and_then(|e| e.to_str())
                .map(str::to_ascii_lowercase);
            if matches!(ext.as_deref(), Some("osm") | Some("geojson") | Some("json")) {
                paths.push(p);
            }
        }
        paths.sort();
    }
    let rules = cfg.map.classes();
    let mut maps = Vec::new();
    for p in paths {
        let bytes =
            std::fs::read(&p).with_context(|| format!("cannot read map {}", p.display()))?;
        let source = map::parse(&bytes, &rules).with_context(|| format!("map {}", p.display()))?;
        maps.push(MapFile {
            hash: format!("{:032x}", xxhash_rust::xxh3::xxh3_128(&bytes)),
            path: p,
            source,
        });
    }
    Ok(maps)
}

/// The map whose lat/lon extent holds the largest share of `fixes` (at least half).
pub fn choose_map<'m>(maps: &'m [MapFile], fixes: &[(f64, f64)]) -> Option<&'m MapFile> {
    let mut best: Option<(&MapFile, usize)> = None;
    for m in maps {
        let Some(b) = m.source.extent() else { continue };
        let inside = fixes
            .iter()
            .filter(|(lat, lon)| {
                (b.lat_min_deg..=b.lat_max_deg).contains(lat)
                    && (b.lon_min_deg..=b.lon_max_deg).contains(lon)
            })
            .count();
        if best.is_none_or(|(_, n)| inside > n) {
            best = Some((m, inside));
        }
    }
    best.filter(|(_, n)| *n > 0 && 2 * n >= fixes.len())
        .map(|(m, _)| m)
}

/// The settings that change labels or files, hashed into every recording's key.
fn settings_key(cfg: &Config, exports: &[Export]) -> anyhow::Result<String> {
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

#[derive(Debug, Serialize)]
struct RunSummary<'a> {
    dataset: String,
    up_to_date: bool,
    recordings: usize,
    relabelled: Vec<String>,
    reused: Vec<String>,
    ignored: &'a [String],
    failed: Vec<String>,
    scans: usize,
    train_scans: usize,
    val_scans: usize,
    skips: BTreeMap<String, u64>,
    lost: u64,
    seconds: f64,
    scans_per_s: f64,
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
    let mut exports: Vec<Export> = args.export.clone();
    for e in &cfg.dataset.exports {
        match e.as_str() {
            "kitti" => exports.push(Export::Kitti),
            "las" => exports.push(Export::Las),
            other => {
                return Err(UsageError(format!(
                    "[dataset] exports: unknown export {other:?} (kitti, las)"
                ))
                .into())
            }
        }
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
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads.unwrap_or(0))
        .build()
        .context("cannot start worker threads")?;

    // Inputs.
    let default_dirs = args.recordings == Path::new("recordings") && args.map.is_none();
    let (mut found, ignored) = if args.recordings.exists() {
        find_recordings(&args.recordings)?
    } else {
        (Vec::new(), Vec::new())
    };
    if found.is_empty() && default_dirs {
        let bag = super::simulate::builtin_sample(ctx)?;
        found = find_recordings(bag.parent().unwrap_or(Path::new(".")))?.0;
        // The summary's speed is the labelling's, not the simulation's.
        t0 = Instant::now();
    }
    if found.is_empty() {
        return Err(UsageError(format!(
            "{}: no recording (.mcap, .db3 or rosbag2 folder)",
            args.recordings.display()
        ))
        .into());
    }
    let maps = load_maps(&args.maps, args.map.as_deref(), &cfg)?;
    if maps.is_empty() {
        return Err(UsageError(format!("{}: no map (.osm, .geojson)", args.maps.display())).into());
    }
    let maps_key = store::hash_str(
        &maps
            .iter()
            .map(|m| format!("{}={}", m.path.display(), m.hash))
            .collect::<Vec<_>>()
            .join(";"),
    );
    let settings = settings_key(&cfg, &exports)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let store = Store::open(&args.out, &args.name)
        .with_context(|| format!("cannot open dataset {}", args.name))?;

    let t_hash = Phase::start();
    let mut keys = Vec::new();
    for f in &found {
        let h = store::hash_path(&f.path)
            .with_context(|| format!("cannot read {}", f.path.display()))?;
        keys.push(store::hash_str(&format!("{h}/{maps_key}/{settings}")));
    }
    log::info!("{} recording(s) hashed in {}", found.len(), t_hash.done());
    let ids: Vec<String> = found.iter().map(|f| f.id.clone()).collect();

    // Nothing changed: nothing to do.
    let manifest_path = store.final_dir.join("manifest.json");
    let previous: Option<manifest::Manifest> = std::fs::read(&manifest_path)
        .ok()
        .and_then(|b| serde_json::from_slice(&b).ok());
    let unchanged = !args.force
        && previous.as_ref().is_some_and(|m| {
            m.split.val_fraction == cfg.split.val_fraction
                && m.split.tile_m == cfg.split.tile_m
                && m.split.seed == cfg.split.seed
        })
        && store.current_recordings() == {
            let mut v = ids.clone();
            v.sort();
            v
        }
        && found
            .iter()
            .zip(&keys)
            .all(|(f, k)| store.current(&f.id).is_some_and(|s| &s.key == k));
    if unchanged {
        let m = previous.expect("checked above");
        return report(&args, ctx, &m, true, vec![], ids, &ignored, vec![], t0);
    }

    store.begin().context("cannot create the staging folder")?;
    // One sync of the staging folder at commit instead of one per file.
    dataset::defer_sync(true);
    let flush = dataset::PeriodicFlush::start(&store.staging_dir, FLUSH_PERIOD);
    store.prune(&ids);
    let mut states: Vec<RecordingState> = Vec::new();
    let mut relabelled = Vec::new();
    let mut reused = Vec::new();
    let mut failed = Vec::new();
    let layout = ImageLayout {
        rows: 0,
        cols: cfg.decode.columns,
        channels: pipeline::labelled_channels(),
    };
    for (f, key) in found.iter().zip(&keys) {
        if !args.force {
            if let Some(st) = store.staged(&f.id).filter(|s| &s.key == key) {
                log::info!("{}: resumed from the interrupted run", f.id);
                reused.push(f.id.clone());
                states.push(st);
                continue;
            }
            if let Some(st) = store.current(&f.id).filter(|s| &s.key == key) {
                store
                    .adopt(&st)
                    .context("cannot reuse the previous dataset's files")?;
                reused.push(f.id.clone());
                states.push(st);
                continue;
            }
        }
        if let Some(st) = store.staged(&f.id) {
            store.discard_staged(&st);
        }
        match label_recording(f, key, &maps, &cfg, &exports, &store, &pool, ctx) {
            Ok(st) => {
                store
                    .save(&st)
                    .context("cannot record the recording's state")?;
                relabelled.push(f.id.clone());
                states.push(st);
            }
            Err(e) => {
                log::error!("{}: {e:#}", f.path.display());
                failed.push(format!("{}: {e:#}", f.path.display()));
            }
        }
    }
    if states.is_empty() {
        anyhow::bail!(
            "no recording could be labelled (the previous dataset, if any, is unchanged):\n  {}",
            failed.join("\n  ")
        );
    }
    let rows = states
        .iter()
        .flat_map(|s| s.scans.first())
        .next()
        .map(|s| scan_rows(&store.staging_dir, s))
        .transpose()?
        .unwrap_or(0);
    let layout = ImageLayout { rows, ..layout };
    let t_finalize = Phase::start();
    let manifest = manifest::finalize(
        &store.staging_dir,
        &states,
        FinalizeInputs {
            split: &cfg.split,
            parquet: cfg.writers.parquet(),
            config: serde_json::to_value(&cfg)?,
            layout,
            maps: maps
                .iter()
                .map(|m| (m.path.display().to_string(), m.hash.clone()))
                .collect(),
        },
    )?;
    log::info!(
        "dataset.parquet, splits, statistics and exports in {}",
        t_finalize.done()
    );
    let t_commit = Phase::start();
    drop(flush);
    store.commit().context("cannot swap the new dataset in")?;
    log::info!(
        "staging folder synced and swapped in in {}",
        t_commit.done()
    );
    report(
        &args, ctx, &manifest, false, relabelled, reused, &ignored, failed, t0,
    )
}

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
            cpu_s: process_cpu_s(),
        }
    }

    fn done(&self) -> String {
        format!(
            "{:.2} s ({:.2} s CPU)",
            self.wall.elapsed().as_secs_f64(),
            process_cpu_s() - self.cpu_s
        )
    }
}

/// User + system CPU time of this process so far, s (0 when the OS does not say).
fn process_cpu_s() -> f64 {
    // SAFETY: getrusage only writes the struct it is given.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
        return 0.0;
    }
    let s = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    s(u.ru_utime) + s(u.ru_stime)
}

fn scan_rows(dir: &Path, s: &ScanMeta) -> anyhow::Result<usize> {
    let path = dir.join(manifest::image_file(&s.name));
    let (shape, _) = dataset::npy::read_npy_f32(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    Ok(shape.first().copied().unwrap_or(0))
}

#[allow(clippy::too_many_arguments)]
fn report(
    args: &RunArgs,
    ctx: &Ctx,
    m: &manifest::Manifest,
    up_to_date: bool,
    relabelled: Vec<String>,
    reused: Vec<String>,
    ignored: &[String],
    failed: Vec<String>,
    t0: Instant,
) -> anyhow::Result<Outcome> {
    let secs = t0.elapsed().as_secs_f64();
    let s = RunSummary {
        dataset: args.out.join(&args.name).display().to_string(),
        up_to_date,
        recordings: m.recordings.len(),
        relabelled: relabelled.clone(),
        reused,
        ignored,
        failed: failed.clone(),
        scans: m.scans,
        train_scans: m.split.train_scans,
        val_scans: m.split.val_scans,
        skips: m.skips.clone(),
        lost: m.lost,
        seconds: secs,
        scans_per_s: if up_to_date || secs <= 0.0 {
            0.0
        } else {
            m.scans as f64 / secs
        },
    };
    if ctx.json {
        println!("{}", serde_json::to_string(&s)?);
    } else {
        println!(
            "dataset      {}{}",
            s.dataset,
            if up_to_date {
                " (up to date: nothing to do)"
            } else {
                ""
            }
        );
        println!(
            "scans        {} labelled ({} train, {} val) from {} recording(s)",
            s.scans, s.train_scans, s.val_scans, s.recordings
        );
        println!(
            "{:<24} {:>8} {:>10} {:>8}  skipped",
            "recording", "scans", "distance", "cand."
        );
        for r in &m.recordings {
            let skips: Vec<String> = r.skips.iter().map(|(k, v)| format!("{k} {v}")).collect();
            println!(
                "{:<24} {:>8} {:>9.0}m {:>8}  {}",
                r.recording,
                r.scans,
                r.distance_m,
                r.candidates,
                if skips.is_empty() {
                    "-".to_string()
                } else {
                    skips.join(", ")
                }
            );
        }
        for i in ignored {
            println!("ignored      {i}");
        }
        for f in &failed {
            println!("failed       {f}");
        }
        if m.lost > 0 {
            println!("lost         {} corrupt/dropped packets or bad messages (manifest.json lists them)", m.lost);
        }
        println!("time         {:.2} s ({:.1} scans/s)", secs, s.scans_per_s);
    }
    let loss = m.lost + failed.len() as u64 + m.skips.get("no_pose").copied().unwrap_or(0);
    Ok(Outcome::from_lost(loss))
}

/// A recording opened for labelling: its inputs, the map that holds it, the trajectory.
pub struct Drive<'m> {
    pub rec: recording::Recording,
    pub inputs: motion::Inputs,
    pub map: &'m MapFile,
    pub projector: Projector,
    pub road: RoadMap,
    pub trajectory: motion::Trajectory,
    /// (stamp, east, north) of base_link at every fix that has a pose, for odometers.
    pub track: Vec<(i64, f64, f64)>,
}

/// Open `path`, read its GNSS / heading / speed / extrinsics, choose its map among `maps` by
/// geography and build the road geometry and trajectory (shared by `run`, `grids`, `eval`).
pub fn open_drive<'m>(path: &Path, maps: &'m [MapFile], cfg: &Config) -> anyhow::Result<Drive<'m>> {
    let shown = path.display().to_string();
    let rec = recording::open_with(path, &cfg.recording)
        .with_context(|| format!("cannot open {shown}"))?;
    let inputs = motion::read_inputs(&rec, &cfg.motion, &cfg.vehicles, None)
        .with_context(|| format!("{shown}: reading GNSS, heading, speed and extrinsics"))?;
    if inputs.fixes.is_empty() {
        let why: Vec<String> = inputs
            .skipped
            .iter()
            .map(|(k, v)| format!("{k} ({v}×)"))
            .collect();
        anyhow::bail!(
            "no usable GNSS fix (sensor_msgs/msg/NavSatFix): scans cannot be posed{}",
            if why.is_empty() {
                String::new()
            } else {
                format!("; skipped: {}", why.join(", "))
            }
        );
    }
    let latlon: Vec<(f64, f64)> = inputs
        .fixes
        .iter()
        .map(|x| (x.lat_deg, x.lon_deg))
        .collect();
    let map = choose_map(maps, &latlon).ok_or_else(|| {
        anyhow::anyhow!(
            "no map in the maps folder holds this recording's trajectory ({} fixes)",
            latlon.len()
        )
    })?;
    let in_map = || format!("map {}", map.path.display());
    let projector = Projector::new(&cfg.map.crs, map.source.extent()).with_context(in_map)?;
    let features = map.source.project(&projector).with_context(in_map)?;
    let road = RoadMap::build(&features).with_context(in_map)?;
    let trajectory = motion::Trajectory::new(&inputs, &projector, cfg.motion.max_pose_gap_s)
        .with_context(|| format!("{shown}: trajectory"))?;
    let track = inputs
        .fixes
        .iter()
        .filter_map(|x| {
            trajectory
                .pose_at(x.stamp_ns)
                .map(|p| (x.stamp_ns, p.east_m, p.north_m))
        })
        .collect();
    Ok(Drive {
        rec,
        inputs,
        map,
        projector,
        road,
        trajectory,
        track,
    })
}

/// A labelling job for the workers.
struct Job {
    k: u64,
    scan: Scan,
    motion: ScanMotion,
}

#[allow(clippy::too_many_arguments)]
fn label_recording(
    f: &Found,
    key: &str,
    maps: &[MapFile],
    cfg: &Config,
    exports: &[Export],
    store: &Store,
    pool: &rayon::ThreadPool,
    ctx: &Ctx,
) -> anyhow::Result<RecordingState> {
    let t_open = Phase::start();
    let Drive {
        rec,
        inputs,
        map: chosen,
        projector,
        road,
        trajectory,
        track,
    } = open_drive(&f.path, maps, cfg)?;
    log::info!("{}: inputs, map and trajectory in {}", f.id, t_open.done());
    let t_label = Phase::start();
    let odo = Odometer::new(&track);
    let crs = projector.crs().to_string();
    // base_link lies on the ground under the vehicle (REP 105), so the lidar's height in it
    // is its height above the road.
    let sensor_height_m = inputs.extrinsics.lidar_in_base.t[2] as f32;
    let setup = LabelSetup {
        ground: &cfg.ground,
        label: &cfg.label,
        compensation: cfg.motion.compensation,
        road: &road,
        extrinsics: &inputs.extrinsics,
        columns: cfg.decode.columns,
        sensor_height_m,
    };
    let spec = cfg.grid.spec();

    let bar = super::progress_bar(None, &f.id, ctx);
    let selector = std::cell::RefCell::new(Selector::new(&cfg.select));
    let mut skips = SkipCounts::new();
    let mut candidates = 0u64;
    let mut next_k = 0u64;
    // Room for the decoder to run ahead (a decoded rotation is about 2 MB): through a stretch of
    // rotations the variance gate refuses, the workers label the backlog instead of idling.
    let queue = (2 * pool.current_num_threads()).max(32);
    let (tx, rx) = mpsc::sync_channel::<Job>(queue);
    let channels = pipeline::labelled_channels();

    let (decoded, metas) = std::thread::scope(|s| -> anyhow::Result<_> {
        let workers = s.spawn(|| -> anyhow::Result<Vec<ScanMeta>> {
            pool.install(|| {
                rx.into_iter()
                    .par_bridge()
                    .map(|job: Job| -> anyhow::Result<ScanMeta> {
                        let out = pipeline::label_scan(&setup, &job.scan, &job.motion);
                        let name = format!("{}_{:06}", f.id, job.k);
                        let meta = write_scan_files(
                            &store.staging_dir,
                            &name,
                            f,
                            &job,
                            out,
                            &crs,
                            &channels,
                            exports,
                            cfg,
                            &road,
                            &spec,
                        )?;
                        bar.inc(1);
                        Ok(meta)
                    })
                    .collect()
            })
        });
        let mut due = |t_ns: i64| selector.borrow().due(odo.at(t_ns));
        // `due` is monotone in time between takes (the odometer never decreases), so a span
        // whose end is not due and that lies inside the track holds no due packet.
        let never_due = |a_ns: i64, b_ns: i64| {
            cfg.select.skip_chunks
                && odo.at(a_ns).is_some()
                && odo
                    .at(b_ns)
                    .is_some_and(|d| !selector.borrow().due(Some(d)))
        };
        let extent = road.extent_m();
        // `take` refuses a rotation on its start and completeness alone in these cases, so
        // their points are not decoded (the skip counts stay those of decoded rotations).
        let skip = SkipPoints {
            all: false,
            incomplete: true,
            spans_ns: trajectory
                .spans_refused_ns(cfg.select.max_variance_m2)
                .into(),
        };
        let result = pipeline::decode_selected(
            &rec,
            None,
            &cfg.decode,
            &mut due,
            Some(&never_due),
            &skip,
            &mut |scan: Scan| {
                candidates += 1;
                let base = trajectory.pose_at(scan.start_ns);
                let cand = Candidate {
                    complete: scan.complete,
                    pose: base.as_ref().and_then(|b| {
                        odo.at(scan.start_ns)
                            .map(|d| (d, b.sigma_e_m.powi(2), b.sigma_n_m.powi(2)))
                    }),
                };
                let taken = selector.borrow_mut().take(&cand);
                let reason = match (taken, base) {
                    (Ok(()), Some(b)) => {
                        let inside = b.east_m >= extent[0]
                            && b.east_m <= extent[2]
                            && b.north_m >= extent[1]
                            && b.north_m <= extent[3];
                        if inside {
                            let motion = ScanMotion::at_scan(
                                &trajectory,
                                cfg.motion.compensation,
                                b,
                                scan.start_ns,
                                scan.end_ns,
                            );
                            let k = next_k;
                            next_k += 1;
                            return tx.send(Job { k, scan, motion }).map_err(|_| {
                                "the labelling workers stopped (see the error below)".to_string()
                            });
                        }
                        SkipReason::OutsideMap
                    }
                    (Ok(()), None) => SkipReason::NoPose,
                    (Err(r), _) => r,
                };
                *skips.entry(reason).or_default() += 1;
                Ok(())
            },
        );
        drop(tx);
        let metas = workers
            .join()
            .map_err(|_| anyhow::anyhow!("labelling worker panicked"))??;
        Ok((result?, metas))
    })?;
    bar.finish_and_clear();
    log::info!(
        "{}: {} scans decoded, labelled and written in {}",
        f.id,
        metas.len(),
        t_label.done()
    );
    let mut metas = metas;
    metas.sort_by_key(|m| m.scan_index);
    Ok(RecordingState {
        recording: f.id.clone(),
        key: key.to_string(),
        map: chosen.path.display().to_string(),
        crs,
        extrinsics_source: inputs.extrinsics_source.clone(),
        distance_m: odo.total_m(),
        duration_s: trajectory
            .span_ns()
            .map_or(0.0, |(a, b)| (b - a) as f64 * 1e-9),
        candidates,
        skips,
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
    })
}

#[allow(clippy::too_many_arguments)]
fn write_scan_files(
    dir: &Path,
    name: &str,
    f: &Found,
    job: &Job,
    out: LabelledRotation,
    crs: &str,
    channels: &[String],
    exports: &[Export],
    cfg: &Config,
    road: &RoadMap,
    spec: &crate::grid::GridSpec,
) -> anyhow::Result<ScanMeta> {
    let mut files = Vec::new();
    let nc = channels.len();
    let img_rel = manifest::image_file(name);
    dataset::npy::write_f32(&dir.join(&img_rel), &[out.rows, out.cols, nc], &out.image)
        .with_context(|| format!("cannot write {img_rel}"))?;
    files.push(img_rel);
    let [east_m, north_m, up_m, yaw_rad] = crate::pipeline::pose_enu_yaw(&out.lidar_in_map);
    let [roll_rad, pitch_rad, _] = out.lidar_in_map.rpy();
    let sums = dataset::stats::ChannelSums::of_image(&out.image, nc, 7);
    let n_points = out.points.len() as u64;
    let labelled = LabelledScan {
        name: name.to_string(),
        recording: f.id.clone(),
        scan_index: job.k,
        stamp_ns: job.scan.start_ns,
        east_m,
        north_m,
        up_m,
        yaw_rad,
        crs: crs.to_string(),
        sigma_n_m: job.motion.sigma.sigma_n_m(),
        sigma_e_m: job.motion.sigma.sigma_e_m(),
        sigma_b_m: out.sigma_b_m,
        split: String::new(),
        rows: out.rows,
        cols: out.cols,
        channels: channels.to_vec(),
        image: out.image,
        points: out.points,
    };
    if cfg.dataset.previews {
        let rel = format!("previews/{name}.png");
        dataset::preview::write_preview(&dir.join(&rel), &labelled, cfg.writers.preview())
            .with_context(|| format!("cannot write {rel}"))?;
        files.push(rel);
    }
    if cfg.dataset.grids {
        let pose = crate::grid::Pose {
            east_m,
            north_m,
            yaw_rad,
        };
        let cells = crate::grid::ground_truth_map(spec, &pose, road);
        let rel = format!("grids/{name}.npy");
        crate::grid::write_npy(&dir.join(&rel), spec, &cells)
            .with_context(|| format!("cannot write {rel}"))?;
        files.push(rel);
    }
    if exports.contains(&Export::Kitti) {
        let k = dataset::kitti::write_kitti(&dir.join("kitti"), &labelled)
            .with_context(|| format!("cannot write the SemanticKITTI files of {name}"))?;
        for p in [k.velodyne, k.labels, k.probs] {
            if let Ok(rel) = p.strip_prefix(dir) {
                files.push(rel.to_string_lossy().to_string());
            }
        }
    }
    if exports.contains(&Export::Las) {
        let rel = format!("las/{name}.las");
        dataset::las::write_las(&dir.join(&rel), &[&labelled])
            .with_context(|| format!("cannot write {rel}"))?;
        files.push(rel);
    }
    Ok(ScanMeta {
        name: name.to_string(),
        recording: f.id.clone(),
        scan_index: job.k,
        stamp_ns: job.scan.start_ns,
        east_m,
        north_m,
        up_m,
        yaw_rad,
        roll_rad,
        pitch_rad,
        crs: crs.to_string(),
        sigma_n_m: labelled.sigma_n_m,
        sigma_e_m: labelled.sigma_e_m,
        sigma_b_m: out.sigma_b_m,
        speed_mps: job.motion.speed_mps,
        points: n_points,
        ground_points: out.ground_points,
        road_points: out.road_points,
        ignored_points: out.ignored_points,
        sums,
        files,
    })
}
