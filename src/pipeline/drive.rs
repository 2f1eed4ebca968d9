//! Drive discovery and map choice, shared by `run`, `grids` and `eval`: the recordings of a
//! folder, the maps of another, and one recording opened with its inputs, the map that holds
//! its trajectory, the road geometry in the map's CRS and the trajectory.

use std::path::{Path, PathBuf};

use crate::config::Config;
use crate::geo::{GeoError, Projector};
use crate::map::{self, MapError, RoadMap, SourceMap};
use crate::motion::{self, MotionError};
use crate::recording::{self, RecordingError};

/// Why a folder could not be read or a drive could not be opened.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum DriveError {
    #[error("cannot list {path}")]
    ListDir {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("cannot read map {path}")]
    ReadMap {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("map {path}")]
    Map {
        path: PathBuf,
        #[source]
        source: Box<MapError>,
    },
    #[error("map {path}")]
    Projection {
        path: PathBuf,
        #[source]
        source: Box<GeoError>,
    },
    #[error("drive folder {path}")]
    FileDrive {
        path: PathBuf,
        #[source]
        source: Box<recording::file_drive::FileDriveError>,
    },
    #[error("cannot open {path}")]
    Open {
        path: PathBuf,
        #[source]
        source: Box<RecordingError>,
    },
    #[error("{path}: reading GNSS, heading, speed and extrinsics")]
    Inputs {
        path: PathBuf,
        #[source]
        source: Box<MotionError>,
    },
    #[error(
        "{path}: no usable GNSS fix (sensor_msgs/msg/NavSatFix, or NMEA GGA/RMC with GST): \
         scans cannot be posed{skipped}"
    )]
    NoFix {
        path: PathBuf,
        /// "; skipped: reason (n×), …" or empty.
        skipped: String,
    },
    #[error("{path}: no map in the maps folder holds this recording's trajectory ({fixes} fixes)")]
    NoMap { path: PathBuf, fixes: usize },
    #[error("{path}: trajectory")]
    Trajectory {
        path: PathBuf,
        #[source]
        source: Box<MotionError>,
    },
}

/// A recording found in the recordings folder.
#[derive(Debug, Clone)]
pub struct Found {
    pub path: PathBuf,
    /// File name used in the dataset (state file, scan names).
    pub id: String,
    /// Only this time window of it (a sharded run's work unit).
    pub window: Option<super::window::Window>,
}

impl Found {
    /// The work unit's id (its state file): the id, with the window's suffix.
    pub fn unit_id(&self) -> String {
        super::window::unit_id(&self.id, self.window.as_ref())
    }
}

/// Recordings in `dir`: .mcap and .db3 files, rosbag2 folders (metadata.yaml) and drive
/// folders recorded without ROS (pcap + NMEA + candump, see [`recording::file_drive`]). A .db3
/// inside a bag folder belongs to the folder. A pcap alone carries no GNSS covariance: it is
/// reported (second list), not labelled.
pub fn find_recordings(dir: &Path) -> Result<(Vec<Found>, Vec<String>), DriveError> {
    let mut found = Vec::new();
    let mut ignored = Vec::new();
    let entries = std::fs::read_dir(dir).map_err(|source| DriveError::ListDir {
        path: dir.to_path_buf(),
        source,
    })?;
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
            if p.join("metadata.yaml").exists() || recording::file_drive::is_file_drive(&p) {
                found.push(Found {
                    path: p.clone(),
                    id: name,
                    window: None,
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
                    window: None,
                })
            }
            Some("pcap") | Some("pcapng") => ignored.push(format!(
                "{}: a pcap alone carries no GNSS covariance; not labelled (put it in a drive \
                 folder with its NMEA log)",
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
    /// xxh3-128 of the file's bytes, hex.
    pub hash: String,
    pub source: SourceMap,
    /// Every repair and skip (reader's, then geometry's in `[map] crs`), for the manifest.
    pub repairs: Vec<map::Repair>,
}

/// The maps of `dir` (.osm, .xodr, .geojson, .json; sorted by path), or only `only`.
pub fn load_maps(
    dir: &Path,
    only: Option<&Path>,
    cfg: &Config,
) -> Result<Vec<MapFile>, DriveError> {
    let mut paths = Vec::new();
    if let Some(p) = only {
        paths.push(p.to_path_buf());
    } else {
        let entries = std::fs::read_dir(dir).map_err(|source| DriveError::ListDir {
            path: dir.to_path_buf(),
            source,
        })?;
        for e in entries.flatten() {
            let p = e.path();
            let ext = p
                .extension()
                .and_then(|e| e.to_str())
                .map(str::to_ascii_lowercase);
            if matches!(
                ext.as_deref(),
                Some("osm") | Some("xodr") | Some("geojson") | Some("json")
            ) {
                paths.push(p);
            }
        }
        paths.sort();
    }
    let rules = cfg.map.classes();
    let mut maps = Vec::new();
    for p in paths {
        let bytes = std::fs::read(&p).map_err(|source| DriveError::ReadMap {
            path: p.clone(),
            source,
        })?;
        let in_map = |source| DriveError::Map {
            path: p.clone(),
            source: Box::new(source),
        };
        let source = map::parse_file(&bytes, &p, &rules, None).map_err(in_map)?;
        // The geometry's repairs in the CRS the drives use; refused here when strict, before
        // any labelling starts.
        let projector = Projector::new(&cfg.map.crs, source.extent()).map_err(|source| {
            DriveError::Projection {
                path: p.clone(),
                source: Box::new(source),
            }
        })?;
        let features = source.project(&projector).map_err(in_map)?;
        let repairs = map::repairs_of(&source, &features);
        map::repair::log_all(&p.display().to_string(), &repairs);
        if !repairs.is_empty() {
            let s = map::RepairSummary::of(&repairs);
            log::warn!(
                "map {}: {} element(s) repaired, {} skipped (-v lists them)",
                p.display(),
                s.repaired.values().map(Vec::len).sum::<usize>(),
                s.skipped.values().map(Vec::len).sum::<usize>()
            );
        }
        if cfg.map.strict {
            map::repair::refuse_if_any(&repairs).map_err(in_map)?;
        }
        maps.push(MapFile {
            hash: format!("{:032x}", xxhash_rust::xxh3::xxh3_128(&bytes)),
            path: p,
            source,
            repairs,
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

/// A recording opened for labelling: its inputs, the map that holds it, the trajectory.
pub struct Drive<'m> {
    pub rec: recording::Recording,
    /// Sources, extrinsics and skips; its series (fixes, headings, speeds, yaw rates) are
    /// emptied once the trajectory and track hold what labelling needs of them.
    pub inputs: motion::Inputs,
    pub map: &'m MapFile,
    pub projector: Projector,
    pub road: RoadMap,
    pub trajectory: motion::Trajectory,
    /// (stamp, east, north) of base_link at every fix that has a pose, for odometers.
    pub track: Vec<(i64, f64, f64)>,
}

/// Open `path`, read its GNSS / heading / speed / extrinsics, choose its map among `maps` by
/// geography and build the road geometry and trajectory.
pub fn open_drive<'m>(
    path: &Path,
    maps: &'m [MapFile],
    cfg: &Config,
) -> Result<Drive<'m>, DriveError> {
    let open = |p: &Path| {
        recording::open_with(p, &cfg.recording).map_err(|source| DriveError::Open {
            path: p.to_path_buf(),
            source: Box::new(source),
        })
    };
    let in_inputs = |source| DriveError::Inputs {
        path: path.to_path_buf(),
        source: Box::new(source),
    };
    let (rec, mut inputs) = if recording::file_drive::is_file_drive(path) {
        let fd = recording::file_drive::load(path).map_err(|source| DriveError::FileDrive {
            path: path.to_path_buf(),
            source: Box::new(source),
        })?;
        let rec = open(&fd.pcap)?;
        let inputs =
            motion::read_file_inputs(&fd, &rec, &cfg.motion, &cfg.vehicles).map_err(in_inputs)?;
        (rec, inputs)
    } else {
        let rec = open(path)?;
        let inputs =
            motion::read_inputs(&rec, &cfg.motion, &cfg.vehicles, None).map_err(in_inputs)?;
        (rec, inputs)
    };
    if inputs.fixes.is_empty() {
        let why: Vec<String> = inputs
            .skipped
            .iter()
            .map(|(k, v)| format!("{k} ({v}×)"))
            .collect();
        return Err(DriveError::NoFix {
            path: path.to_path_buf(),
            skipped: if why.is_empty() {
                String::new()
            } else {
                format!("; skipped: {}", why.join(", "))
            },
        });
    }
    let latlon: Vec<(f64, f64)> = inputs
        .fixes
        .iter()
        .map(|x| (x.lat_deg, x.lon_deg))
        .collect();
    let map = choose_map(maps, &latlon).ok_or_else(|| DriveError::NoMap {
        path: path.to_path_buf(),
        fixes: latlon.len(),
    })?;
    let in_map = |source| DriveError::Map {
        path: map.path.clone(),
        source: Box::new(source),
    };
    let projector = Projector::new(&cfg.map.crs, map.source.extent()).map_err(|source| {
        DriveError::Projection {
            path: map.path.clone(),
            source: Box::new(source),
        }
    })?;
    let features = map.source.project(&projector).map_err(in_map)?;
    let road = RoadMap::build(&features).map_err(in_map)?;
    let trajectory = motion::Trajectory::new(&inputs, &projector, cfg.motion.max_pose_gap_s)
        .map_err(|source| DriveError::Trajectory {
            path: path.to_path_buf(),
            source: Box::new(source),
        })?;
    let track = inputs
        .fixes
        .iter()
        .filter_map(|x| {
            trajectory
                .pose_at(x.stamp_ns)
                .map(|p| (x.stamp_ns, p.east_m, p.north_m))
        })
        .collect();
    // Held twice, the series would grow the run's memory with the drive's length.
    inputs.clear_series();
    crate::platform::release_free_heap();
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
