//! `labeler merge`: the partial datasets of a sharded run (`run --shard I/N`) joined into
//! the dataset an unsharded run gives. The parts' scan files are hard-linked (copied across
//! filesystems) into a staging folder, a recording's windows are joined back into its state,
//! and the dataset-level files are rebuilt by the same [`manifest::finalize`] a run calls:
//! splits over all scans (a tile never straddles train and validation, whichever shard its
//! scans came from), train statistics from the per-scan sums, and `dataset.parquet` from the
//! parts' row groups appended as stored (only the split column rewritten: no image is
//! decoded or recompressed; rows follow the parts' order). The previous dataset stays intact
//! until the new one is swapped in.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use crate::config::Config;
use crate::dataset::lock::{Access, DatasetLock, LockError};
use crate::dataset::manifest::{self, FinalizeInputs, Manifest, ManifestError};
use crate::dataset::store::{self, RecordingState, Store};
use crate::dataset::Durability;

/// What to merge.
pub struct MergePlan {
    /// Partial dataset folders, in any order.
    pub parts: Vec<PathBuf>,
    /// The dataset folder to write (OUT/NAME).
    pub out: PathBuf,
    /// Wait for locks held by other processes instead of failing.
    pub wait: bool,
}

/// What a merge did.
#[derive(Debug, Clone)]
pub struct MergeReport {
    pub dataset: PathBuf,
    pub manifest: Manifest,
    pub parts: usize,
    /// Work units joined (recordings and windows).
    pub units: usize,
    /// Scan files linked or copied.
    pub files: usize,
}

/// Why a merge failed (the previous dataset, if any, is unchanged).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MergeError {
    #[error(transparent)]
    Lock(#[from] LockError),
    #[error("{}: cannot read {what}", path.display())]
    Read {
        path: PathBuf,
        what: &'static str,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: unreadable {what}", path.display())]
    Json {
        path: PathBuf,
        what: &'static str,
        #[source]
        source: serde_json::Error,
    },
    #[error(
        "{}: not a partial dataset of a sharded run (its manifest has no shard; made by \
         `labeler run` without --shard)",
        path.display()
    )]
    NotAPart { path: PathBuf },
    #[error("{}: {what} differs from {}'s ({found} vs {expected}): the parts are not of one run", path.display(), first.display())]
    Mismatch {
        path: PathBuf,
        first: PathBuf,
        what: &'static str,
        expected: String,
        found: String,
    },
    #[error("shard {index}/{count} is given twice: {} and {}", a.display(), b.display())]
    DuplicateShard {
        index: u32,
        count: u32,
        a: PathBuf,
        b: PathBuf,
    },
    #[error("incomplete: {}", missing.join("; "))]
    Incomplete { missing: Vec<String> },
    #[error("work unit {unit} is in two parts: {} and {}", a.display(), b.display())]
    DuplicateUnit {
        unit: String,
        a: PathBuf,
        b: PathBuf,
    },
    #[error("{file} is listed by {} and by {}", a.display(), b.display())]
    FileClash {
        file: String,
        a: PathBuf,
        b: PathBuf,
    },
    #[error("{what} {}", path.display())]
    Io {
        what: &'static str,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: the manifest's config", path.display())]
    Config {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error(transparent)]
    Manifest(#[from] ManifestError),
}

/// One part read.
struct Part {
    dir: PathBuf,
    manifest: Manifest,
    shard: manifest::ShardSummary,
    states: Vec<RecordingState>,
    _lock: DatasetLock,
}

fn read_json<T: serde::de::DeserializeOwned>(
    path: &Path,
    what: &'static str,
) -> Result<T, MergeError> {
    let bytes = std::fs::read(path).map_err(|source| MergeError::Read {
        path: path.to_path_buf(),
        what,
        source,
    })?;
    serde_json::from_slice(&bytes).map_err(|source| MergeError::Json {
        path: path.to_path_buf(),
        what,
        source,
    })
}

fn read_part(dir: &Path, wait: bool) -> Result<Part, MergeError> {
    // A shared lock: a shard still running (or rerun) cannot change the part under the merge.
    let lock = DatasetLock::acquire(dir, Access::Read, wait, &|_| {})?;
    let manifest: Manifest = read_json(&dir.join("manifest.json"), "manifest.json")?;
    let shard = manifest.shard.clone().ok_or_else(|| MergeError::NotAPart {
        path: dir.to_path_buf(),
    })?;
    let states = manifest
        .recordings
        .iter()
        .map(|r| read_json(&dir.join(r.state_file()), "state file"))
        .collect::<Result<Vec<RecordingState>, _>>()?;
    Ok(Part {
        dir: dir.to_path_buf(),
        manifest,
        shard,
        states,
        _lock: lock,
    })
}

/// The parts agree on the run: same plan, shard count, settings, config and image layout.
fn check_parts(parts: &[Part]) -> Result<(), MergeError> {
    let Some(first) = parts.first() else {
        return Err(MergeError::Incomplete {
            missing: vec!["no part given".into()],
        });
    };
    let layout_of = |p: &Part| {
        (p.manifest.scans > 0).then(|| {
            let i = &p.manifest.image;
            format!("{}×{}×[{}]", i.rows, i.cols, i.channels.join(","))
        })
    };
    let mut seen: HashMap<u32, &Path> = HashMap::new();
    let layout = parts.iter().find_map(layout_of);
    for p in parts {
        let mismatch = |what, expected: String, found: String| MergeError::Mismatch {
            path: p.dir.clone(),
            first: first.dir.clone(),
            what,
            expected,
            found,
        };
        if p.shard.count != first.shard.count {
            return Err(mismatch(
                "the shard count",
                first.shard.count.to_string(),
                p.shard.count.to_string(),
            ));
        }
        if p.shard.settings != first.shard.settings || p.manifest.config != first.manifest.config {
            return Err(mismatch(
                "the settings hash",
                first.shard.settings.clone(),
                p.shard.settings.clone(),
            ));
        }
        if p.shard.plan != first.shard.plan {
            return Err(mismatch(
                "the plan of work units",
                format!("{} units", first.shard.plan.len()),
                format!("{} units", p.shard.plan.len()),
            ));
        }
        if let (Some(a), Some(b)) = (&layout, layout_of(p)) {
            if *a != b {
                return Err(mismatch("the image layout", a.clone(), b));
            }
        }
        if let Some(prev) = seen.insert(p.shard.index, &p.dir) {
            return Err(MergeError::DuplicateShard {
                index: p.shard.index,
                count: p.shard.count,
                a: prev.to_path_buf(),
                b: p.dir.clone(),
            });
        }
    }
    let count = first.shard.count;
    let missing: Vec<String> = (1..=count)
        .filter(|i| !seen.contains_key(i))
        .map(|i| format!("shard {i}/{count} not given"))
        .collect();
    if !missing.is_empty() {
        return Err(MergeError::Incomplete { missing });
    }
    Ok(())
}

/// Join a recording's windows (sorted by index, all present) into its whole-run state:
/// the windows' scans and rotation counts add up; what covers the recording up to a window's
/// end (lost packets, distance, duration) is the last window's.
fn join_windows(mut windows: Vec<RecordingState>) -> RecordingState {
    windows.sort_by_key(|s| s.window.map_or(0, |w| w.index));
    let mut whole = windows.pop().expect("at least one window");
    let mut scans = Vec::new();
    let mut candidates = 0;
    let mut skips = crate::label::select::SkipCounts::new();
    for w in windows.iter().chain(std::iter::once(&whole)) {
        scans.extend(w.scans.iter().cloned());
        candidates += w.candidates;
        for (k, v) in &w.skips {
            *skips.entry(*k).or_default() += v;
        }
    }
    whole.scans = scans;
    whole.candidates = candidates;
    whole.skips = skips;
    whole.window = None;
    whole
}

/// The parts' Parquet files in shard order (`dataset.parquet`, or the partitioned layout's
/// parts in name order): their row groups are appended as they are stored.
fn part_parquet_files(parts: &[Part]) -> Vec<PathBuf> {
    let mut order: Vec<&Part> = parts.iter().collect();
    order.sort_by_key(|p| p.shard.index);
    let mut files = Vec::new();
    for p in order {
        let single = p.dir.join("dataset.parquet");
        if single.is_file() {
            files.push(single);
            continue;
        }
        let mut split: Vec<PathBuf> = std::fs::read_dir(p.dir.join(manifest::PARTS_DIR))
            .into_iter()
            .flatten()
            .flatten()
            .map(|e| e.path())
            .filter(|f| f.extension().is_some_and(|x| x == "parquet"))
            .collect();
        split.sort();
        files.extend(split);
    }
    files
}

/// Merge `plan.parts` into `plan.out` (see the module's documentation).
pub fn merge_datasets(plan: &MergePlan) -> Result<MergeReport, MergeError> {
    let out = &plan.out;
    let name = out
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "dataset".into());
    let out_dir = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
        .to_path_buf();
    std::fs::create_dir_all(&out_dir).map_err(|source| MergeError::Io {
        what: "cannot create",
        path: out_dir.clone(),
        source,
    })?;
    let _lock = DatasetLock::acquire(out, Access::Write, plan.wait, &|_| {})?;
    let parts = plan
        .parts
        .iter()
        .map(|p| read_part(p, plan.wait))
        .collect::<Result<Vec<_>, _>>()?;
    check_parts(&parts)?;
    let first = &parts[0];

    // Every unit of the plan labelled exactly once.
    let mut by_unit: HashMap<String, (usize, &RecordingState)> = HashMap::new();
    for (i, p) in parts.iter().enumerate() {
        for st in &p.states {
            if let Some((j, _)) = by_unit.insert(st.unit_id(), (i, st)) {
                return Err(MergeError::DuplicateUnit {
                    unit: st.unit_id(),
                    a: parts[j].dir.clone(),
                    b: p.dir.clone(),
                });
            }
        }
    }
    let mut missing = Vec::new();
    for unit in &first.shard.plan {
        if by_unit.contains_key(unit) {
            continue;
        }
        let why = parts
            .iter()
            .find_map(|p| {
                let failed = p.shard.failed.iter().find(|f| f.contains(unit.as_str()));
                p.shard.units.contains(unit).then(|| match failed {
                    Some(f) => format!(
                        "shard {}/{} failed to label {unit}: {f}",
                        p.shard.index, p.shard.count
                    ),
                    None => format!(
                        "shard {}/{} has no state of {unit}",
                        p.shard.index, p.shard.count
                    ),
                })
            })
            .unwrap_or_else(|| format!("{unit}: in no part"));
        missing.push(why);
    }
    if !missing.is_empty() {
        missing.push("rerun the failed shards alone, then merge again".into());
        return Err(MergeError::Incomplete { missing });
    }

    // Whole-run states in plan order, windows joined.
    let mut order: Vec<String> = Vec::new();
    let mut grouped: BTreeMap<String, Vec<RecordingState>> = BTreeMap::new();
    for unit in &first.shard.plan {
        let (_, st) = by_unit[unit];
        if !grouped.contains_key(&st.recording) {
            order.push(st.recording.clone());
        }
        grouped
            .entry(st.recording.clone())
            .or_default()
            .push((*st).clone());
    }
    let states: Vec<RecordingState> = order
        .iter()
        .map(|r| join_windows(grouped.remove(r).unwrap_or_default()))
        .collect();

    let tag = store::hash_str(&format!("merge/{}", first.shard.settings));
    let store = Store::open(&out_dir, &name, &tag[..16]).map_err(|source| MergeError::Io {
        what: "cannot open dataset",
        path: out.clone(),
        source,
    })?;
    // Nothing of an interrupted merge is kept: linking is cheap.
    let _ = std::fs::remove_dir_all(&store.staging_dir);
    store.begin(&[]).map_err(|source| MergeError::Io {
        what: "cannot prepare the staging folder",
        path: store.staging_dir.clone(),
        source,
    })?;
    let mut owner: HashMap<&str, &Path> = HashMap::new();
    let mut files = 0;
    for p in &parts {
        for st in &p.states {
            for f in st.scans.iter().flat_map(|s| &s.files) {
                if let Some(prev) = owner.insert(f.as_str(), &p.dir) {
                    return Err(MergeError::FileClash {
                        file: f.clone(),
                        a: prev.to_path_buf(),
                        b: p.dir.clone(),
                    });
                }
            }
            files += store
                .link_files(&p.dir, st)
                .map_err(|source| MergeError::Io {
                    what: "cannot link the part's files into",
                    path: store.staging_dir.clone(),
                    source,
                })?;
        }
    }
    for st in &states {
        store.save(st).map_err(|source| MergeError::Io {
            what: "cannot record a recording's state in",
            path: store.staging_dir.clone(),
            source,
        })?;
    }

    let config: Config =
        serde_json::from_value(first.manifest.config.clone()).map_err(|source| {
            MergeError::Config {
                path: first.dir.join("manifest.json"),
                source,
            }
        })?;
    let layout = parts
        .iter()
        .find(|p| p.manifest.scans > 0)
        .unwrap_or(first)
        .manifest
        .image
        .clone();
    let mut maps = BTreeMap::new();
    let mut map_repairs = BTreeMap::new();
    for p in &parts {
        maps.extend(p.manifest.maps.clone());
        map_repairs.extend(p.manifest.map_repairs.clone());
    }
    let recordings_dir = parts.iter().find_map(|p| p.manifest.recordings_dir.clone());
    let maps_dir = parts.iter().find_map(|p| p.manifest.maps_dir.clone());
    let manifest = manifest::finalize(
        &store.staging_dir,
        &states,
        FinalizeInputs {
            split: &config.split,
            parquet: config.writers.parquet(),
            parquet_layout: config.writers.parquet_layout,
            parquet_from: Some(part_parquet_files(&parts)),
            config: first.manifest.config.clone(),
            layout,
            maps,
            recordings_dir,
            maps_dir,
            map_repairs,
            durability: Durability::Deferred,
            shard: None,
        },
    )?;
    store.commit().map_err(|source| MergeError::Io {
        what: "cannot swap the merged dataset in at",
        path: out.clone(),
        source,
    })?;
    Ok(MergeReport {
        dataset: store.final_dir.clone(),
        manifest,
        parts: parts.len(),
        units: first.shard.plan.len(),
        files,
    })
}
