//! Dataset-level files, rebuilt from the recordings' states: `splits/train.txt`,
//! `splits/val.txt`, `dataset.parquet` and `manifest.json` (resolved config, tool version,
//! input hashes, counts, skip reasons, per-channel statistics over the train split).
//! `labeler split` calls [`finalize`] alone, so splits change without relabelling.

use std::collections::BTreeMap;
use std::io::{self, Write};
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::split::{self, Side, SplitConfig};
use super::stats::{ChannelStat, ChannelSums};
use super::store::RecordingState;
use super::writers_config::ParquetLayout;

/// Name of the labelled range image of a scan, relative to the dataset folder.
pub fn image_file(name: &str) -> String {
    format!("scans/{name}.npy")
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SplitSummary {
    pub val_fraction: f64,
    pub tile_m: f64,
    pub seed: u64,
    /// Training scans this close to a validation scan are left out, metres (0 in manifests
    /// of versions without the buffer).
    #[serde(default)]
    pub buffer_m: f64,
    pub train_scans: usize,
    pub val_scans: usize,
    /// Scans left out of both splits by the buffer.
    #[serde(default)]
    pub buffer_scans: usize,
    pub train_tiles: usize,
    pub val_tiles: usize,
    /// Smallest distance between a training and a validation scan position, metres.
    pub min_train_val_distance_m: Option<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct InputRecord {
    pub recording: String,
    pub hash: String,
    pub map: String,
    pub crs: String,
    pub extrinsics_source: String,
    pub distance_m: f64,
    pub duration_s: f64,
    pub candidates: u64,
    pub scans: usize,
    pub skips: BTreeMap<String, u64>,
    pub lost: u64,
    pub lost_reasons: Vec<String>,
    /// A sharded run's time window of the recording (see [`RecordingState::window`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub window: Option<crate::pipeline::window::Window>,
}

impl InputRecord {
    /// The state file of this input, relative to the dataset folder.
    pub fn state_file(&self) -> String {
        format!(
            "state/{}.json",
            crate::pipeline::window::unit_id(&self.recording, self.window.as_ref())
        )
    }
}

/// What a partial dataset of a sharded run (`run --shard I/N`) holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ShardSummary {
    pub index: u32,
    pub count: u32,
    /// Work units of the whole run, in plan order (recording ids, windows suffixed).
    pub plan: Vec<String>,
    /// This shard's units.
    pub units: Vec<String>,
    /// This shard's units that could not be labelled ("unit: error").
    pub failed: Vec<String>,
    /// Hash of the settings that change labels: parts merge only when it is the same.
    pub settings: String,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Manifest {
    pub tool: String,
    pub tool_version: String,
    pub config: serde_json::Value,
    pub image: ImageLayout,
    pub recordings: Vec<InputRecord>,
    pub maps: BTreeMap<String, String>,
    /// Absolute folders the recordings and maps were read from (where `eval` looks for them
    /// and their truth files); absent in manifests of older versions.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recordings_dir: Option<String>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub maps_dir: Option<String>,
    /// Map file → what was repaired and skipped in it (kind → element ids).
    #[serde(default)]
    pub map_repairs: BTreeMap<String, crate::map::RepairSummary>,
    pub scans: usize,
    pub skips: BTreeMap<String, u64>,
    pub lost: u64,
    pub split: SplitSummary,
    pub train_stats: Vec<ChannelStat>,
    pub files: Vec<String>,
    /// Set in a sharded run's partial dataset.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<ShardSummary>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ImageLayout {
    pub rows: usize,
    pub cols: usize,
    pub channels: Vec<String>,
}

/// Everything [`finalize`] needs besides the states.
pub struct FinalizeInputs<'a> {
    pub split: &'a SplitConfig,
    pub parquet: super::parquet::ParquetOptions,
    pub config: serde_json::Value,
    pub layout: ImageLayout,
    /// Map file → hash.
    pub maps: BTreeMap<String, String>,
    /// Absolute folders of the recordings and maps, recorded for `eval`.
    pub recordings_dir: Option<String>,
    pub maps_dir: Option<String>,
    /// Map file → repairs and skips.
    pub map_repairs: BTreeMap<String, crate::map::RepairSummary>,
    /// How the files written are made durable.
    pub durability: super::Durability,
    /// A sharded run's partial dataset.
    pub shard: Option<ShardSummary>,
    /// One Parquet file or one per recording.
    pub parquet_layout: ParquetLayout,
    /// With the single layout, append these files' row groups (a merge's parts) instead of
    /// encoding the rows from the scans' images: rows in the parts' order, `split` rewritten.
    pub parquet_from: Option<Vec<std::path::PathBuf>>,
}

/// The folder of the partitioned layout's Parquet files.
pub const PARTS_DIR: &str = "dataset";

/// A dataset-level file that could not be written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ManifestError {
    #[error("cannot write {}", path.display())]
    Io {
        path: std::path::PathBuf,
        #[source]
        source: io::Error,
    },
    /// The source names the file it failed on (the Parquet file or an image it reads).
    #[error("cannot write dataset.parquet")]
    Parquet {
        path: std::path::PathBuf,
        #[source]
        source: ParquetPartError,
    },
    #[error("cannot write the SemanticKITTI sequence files")]
    Kitti(#[source] super::kitti::KittiError),
    #[error("cannot serialize the manifest")]
    Json(#[source] serde_json::Error),
}

/// Why `dataset.parquet` could not be written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ParquetPartError {
    #[error(transparent)]
    Io(#[from] io::Error),
    #[error(transparent)]
    Read(#[from] super::npy::NpyError),
    #[error(transparent)]
    Write(#[from] super::parquet::ParquetWriteError),
}

/// Assign splits and write splits/, dataset.parquet and manifest.json into `dir`.
/// Returns the manifest.
pub fn finalize(
    dir: &Path,
    states: &[RecordingState],
    inputs: FinalizeInputs<'_>,
) -> Result<Manifest, ManifestError> {
    let d = inputs.durability;
    let wio = |path: &Path| {
        let path = path.to_path_buf();
        move |source| ManifestError::Io { path, source }
    };
    let scans: Vec<&super::store::ScanMeta> = states.iter().flat_map(|s| &s.scans).collect();
    let keys: Vec<(String, f64, f64)> = scans
        .iter()
        .map(|s| (s.crs.clone(), s.east_m, s.north_m))
        .collect();
    let sides = split::assign(&keys, inputs.split);

    // Splits.
    for side in [Side::Train, Side::Val, Side::Buffer] {
        let mut text = String::new();
        for (s, _) in scans.iter().zip(&sides).filter(|(_, x)| **x == side) {
            text.push_str(&s.name);
            text.push('\n');
        }
        let path = dir.join("splits").join(format!("{}.txt", side.as_str()));
        super::write_atomic_with(&path, d, |w| w.write_all(text.as_bytes())).map_err(wio(&path))?;
    }

    // Train statistics.
    let mut sums = ChannelSums::default();
    for (s, _) in scans.iter().zip(&sides).filter(|(_, x)| **x == Side::Train) {
        sums.add(&s.sums);
    }
    let train_stats = sums.stats(&inputs.layout.channels);

    // Parquet, streamed from the per-scan images: one file, or one per recording.
    let single = dir.join("dataset.parquet");
    let parts_dir = dir.join(PARTS_DIR);
    let options = super::parquet::ParquetOptions {
        durability: d,
        ..inputs.parquet
    };
    let write = |rel: &str, scans: &[&super::store::ScanMeta], sides: &[Side]| {
        let path = dir.join(rel);
        write_parquet(dir, &path, scans, sides, &inputs.layout, options)
            .map_err(|source| ManifestError::Parquet { path, source })
    };
    let mut parquet_files: Vec<String> = Vec::new();
    match inputs.parquet_layout {
        ParquetLayout::Single => {
            // No row to write (every recording was skipped): no Parquet file rather than one
            // of unknown image shape.
            if let (Some(parts), false) = (&inputs.parquet_from, scans.is_empty()) {
                let side: std::collections::HashMap<&str, &'static str> = scans
                    .iter()
                    .zip(&sides)
                    .map(|(s, x)| (s.name.as_str(), x.as_str()))
                    .collect();
                let rows = super::parquet::append_row_groups(
                    parts,
                    &single,
                    &|name| side.get(name).copied(),
                    d,
                )
                .map_err(|e| ManifestError::Parquet {
                    path: single.clone(),
                    source: e.into(),
                })?;
                if rows != scans.len() as u64 {
                    let _ = std::fs::remove_file(&single);
                    return Err(ManifestError::Parquet {
                        path: single.clone(),
                        source: ParquetPartError::Io(io::Error::other(format!(
                            "the parts hold {rows} rows for {} scans",
                            scans.len()
                        ))),
                    });
                }
                parquet_files.push("dataset.parquet".into());
            } else if !scans.is_empty() {
                write("dataset.parquet", &scans, &sides)?;
                parquet_files.push("dataset.parquet".into());
            } else {
                let _ = std::fs::remove_file(&single);
            }
            let _ = std::fs::remove_dir_all(&parts_dir);
        }
        ParquetLayout::Partitioned => {
            std::fs::create_dir_all(&parts_dir).map_err(wio(&parts_dir))?;
            let mut at = 0;
            for st in states {
                let n = st.scans.len();
                if n == 0 {
                    continue;
                }
                let rel = format!("{PARTS_DIR}/part-{:05}.parquet", parquet_files.len());
                write(&rel, &scans[at..at + n], &sides[at..at + n])?;
                at += n;
                parquet_files.push(rel);
            }
            // Parts of an earlier layout or of more recordings go once the new ones exist.
            let _ = std::fs::remove_file(&single);
            for e in std::fs::read_dir(&parts_dir)
                .map_err(wio(&parts_dir))?
                .flatten()
            {
                let rel = format!("{PARTS_DIR}/{}", e.file_name().to_string_lossy());
                if !parquet_files.contains(&rel) {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
    }

    let kitti_files = write_kitti_sequence(dir, &scans, d).map_err(ManifestError::Kitti)?;

    let tile = |s: &super::store::ScanMeta| {
        let (x, y) = split::tile_of(s.east_m, s.north_m, inputs.split.tile_m);
        (s.crs.clone(), x, y)
    };
    let mut train_tiles = std::collections::BTreeSet::new();
    let mut val_tiles = std::collections::BTreeSet::new();
    for (s, side) in scans.iter().zip(&sides) {
        match side {
            Side::Train => {
                train_tiles.insert(tile(s));
            }
            Side::Val => {
                val_tiles.insert(tile(s));
            }
            Side::Buffer => {}
        }
    }
    let min_d = split::min_train_val_distance_m(&keys, &sides);

    let mut skips: BTreeMap<String, u64> = BTreeMap::new();
    let mut recordings = Vec::new();
    let mut lost = 0;
    for st in states {
        let mut rs = BTreeMap::new();
        for (k, v) in &st.skips {
            *skips.entry(k.as_str().to_string()).or_default() += v;
            rs.insert(k.as_str().to_string(), *v);
        }
        lost += st.lost;
        recordings.push(InputRecord {
            recording: st.recording.clone(),
            hash: st.key.clone(),
            map: st.map.clone(),
            crs: st.crs.clone(),
            extrinsics_source: st.extrinsics_source.clone(),
            distance_m: st.distance_m,
            duration_s: st.duration_s,
            candidates: st.candidates,
            scans: st.scans.len(),
            skips: rs,
            lost: st.lost,
            lost_reasons: st.lost_reasons.clone(),
            window: st.window,
        });
    }
    let count = |x: Side| sides.iter().filter(|s| **s == x).count();
    let (val_scans, buffer_scans) = (count(Side::Val), count(Side::Buffer));
    // A shard's part is a slice of the run: its split says nothing about the merged one.
    if buffer_scans > 0 && count(Side::Train) == 0 && inputs.shard.is_none() {
        log::warn!(
            "the split's {} m buffer left out every training scan ({buffer_scans} scans within \
             it of a validation scan): the drive is short for {} m tiles; lower [split] \
             buffer_m (labeler split --buffer DIST) or tile_m",
            inputs.split.buffer_m,
            inputs.split.tile_m
        );
    }
    let manifest = Manifest {
        tool: "labeler".into(),
        tool_version: env!("CARGO_PKG_VERSION").into(),
        config: inputs.config,
        image: inputs.layout,
        recordings,
        maps: inputs.maps,
        recordings_dir: inputs.recordings_dir,
        maps_dir: inputs.maps_dir,
        map_repairs: inputs.map_repairs,
        scans: scans.len(),
        skips,
        lost,
        split: SplitSummary {
            val_fraction: inputs.split.val_fraction,
            tile_m: inputs.split.tile_m,
            seed: inputs.split.seed,
            buffer_m: inputs.split.buffer_m,
            train_scans: scans.len() - val_scans - buffer_scans,
            val_scans,
            buffer_scans,
            train_tiles: train_tiles.len(),
            val_tiles: val_tiles.len(),
            min_train_val_distance_m: min_d,
        },
        train_stats,
        files: parquet_files
            .into_iter()
            .chain([
                "splits/train.txt".into(),
                "splits/val.txt".into(),
                "splits/buffer.txt".into(),
            ])
            .chain(kitti_files)
            .collect(),
        shard: inputs.shard,
    };
    let json = serde_json::to_vec_pretty(&manifest).map_err(ManifestError::Json)?;
    let mpath = dir.join("manifest.json");
    super::write_atomic_with(&mpath, d, |w| w.write_all(&json)).map_err(wio(&mpath))?;
    Ok(manifest)
}

/// `kitti/poses.txt`, `times.txt`, `calib.txt` for the scans exported to SemanticKITTI;
/// returns the files written, relative to `dir`.
fn write_kitti_sequence(
    dir: &Path,
    scans: &[&super::store::ScanMeta],
    durability: super::Durability,
) -> Result<Vec<String>, super::kitti::KittiError> {
    use super::kitti::{write_sequence_files, SequenceFiles, SequenceScan, SEQUENCE_FILES};
    let seq: Vec<SequenceScan> = scans
        .iter()
        .filter(|s| {
            let bin = format!("kitti/velodyne/{}.bin", s.name);
            s.files.contains(&bin)
        })
        .map(|s| SequenceScan {
            name: s.name.clone(),
            stamp_ns: s.stamp_ns,
            crs: s.crs.clone(),
            lidar_in_map: crate::motion::Iso3::from_rpy(
                s.roll_rad,
                s.pitch_rad,
                s.yaw_rad,
                [s.east_m, s.north_m, s.up_m],
            ),
        })
        .collect();
    let kitti = dir.join("kitti");
    for name in SEQUENCE_FILES {
        let _ = std::fs::remove_file(kitti.join(name));
    }
    if seq.is_empty() {
        return Ok(Vec::new());
    }
    Ok(match write_sequence_files(&kitti, &seq, durability)? {
        SequenceFiles::Written(files) => files.into_iter().map(|f| format!("kitti/{f}")).collect(),
        SequenceFiles::MixedCrs(crss) => {
            log::warn!(
                "kitti/poses.txt not written: the exported scans are in {} CRSs ({}); export \
                 one map's recordings per dataset for SemanticKITTI poses",
                crss.len(),
                crss.join(", ")
            );
            Vec::new()
        }
    })
}

fn write_parquet(
    dir: &Path,
    path: &Path,
    scans: &[&super::store::ScanMeta],
    sides: &[Side],
    layout: &ImageLayout,
    options: super::parquet::ParquetOptions,
) -> Result<(), ParquetPartError> {
    use super::labelled::LabelledScan;
    let tmp = super::temp_path(path);
    let result = (|| -> Result<(), ParquetPartError> {
        let mut w = super::parquet::DatasetWriter::with_options(
            &tmp,
            layout.rows,
            layout.cols,
            &layout.channels,
            options,
        )?;
        // Row groups in a pipeline: while the writer encodes one group's columns (one rayon
        // task per column), the next group's images are read and de-interleaved in parallel.
        let group = options.row_group_scans.max(1);
        let maker = w.batch_maker();
        let rows: Vec<(&&super::store::ScanMeta, &Side)> = scans.iter().zip(sides).collect();
        let read_group = |batch: &[(&&super::store::ScanMeta, &Side)]| {
            use rayon::prelude::*;
            batch
                .par_iter()
                .map(|(s, side)| -> Result<_, ParquetPartError> {
                    let img_path = dir.join(image_file(&s.name));
                    let (shape, image) = super::npy::read_npy_f32(&img_path)?;
                    let expected = [layout.rows, layout.cols, layout.channels.len()];
                    if shape.as_slice() != expected {
                        return Err(io::Error::other(format!(
                            "{}: shape {shape:?}, expected {expected:?}",
                            img_path.display()
                        ))
                        .into());
                    }
                    Ok(maker.batch(&LabelledScan {
                        name: s.name.clone(),
                        recording: s.recording.clone(),
                        scan_index: s.scan_index,
                        stamp_ns: s.stamp_ns,
                        east_m: s.east_m,
                        north_m: s.north_m,
                        up_m: s.up_m,
                        yaw_rad: s.yaw_rad,
                        crs: s.crs.clone(),
                        sigma_n_m: s.sigma_n_m,
                        sigma_e_m: s.sigma_e_m,
                        sigma_b_m: s.sigma_b_m,
                        split: side.as_str().to_string(),
                        rows: layout.rows,
                        cols: layout.cols,
                        channels: layout.channels.clone(),
                        image,
                        points: Vec::new(),
                    })?)
                })
                .collect::<Result<Vec<_>, ParquetPartError>>()
        };
        let mut groups = rows.chunks(group);
        let mut ready = groups.next().map(read_group).transpose()?;
        while let Some(batches) = ready.take() {
            let next = groups.next();
            let (written, read) = rayon::join(
                || -> Result<(), ParquetPartError> {
                    for b in batches {
                        w.write_batch(b)?;
                    }
                    Ok(())
                },
                || next.map(read_group).transpose(),
            );
            written?;
            ready = read?;
            crate::platform::release_free_heap();
        }
        w.finish()?;
        Ok(())
    })();
    match result {
        Ok(()) => {
            std::fs::rename(&tmp, path)?;
            Ok(())
        }
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}
