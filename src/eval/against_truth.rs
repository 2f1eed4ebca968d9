//! Label quality of a dataset built from simulated recordings, against the simulator's
//! per-point truth (`labeler eval --truth`): every scan of the dataset is relabelled exactly as
//! `run` did (the dataset's own config), once per compensation method, and each decoded point
//! is matched to its simulated echo.

use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::{Binary, ProbMetrics, ProbSummary, Scores};
use crate::config::Config;
use crate::dataset::manifest::Manifest;
use crate::dataset::store::RecordingState;
use crate::geo::{GeoError, Projector};
use crate::motion::Compensation;
use crate::pipeline::{
    self, find_recordings, load_maps, open_drive, Drive, DriveError, LabelSetup, PipelineError,
    ScanMotion,
};
use crate::sensor::velodyne::Scan;
use crate::sim::truth::{self, TruthError, TruthPoint};

/// Why an evaluation failed.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum EvalError {
    #[error("cannot read {}", path.display())]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: unreadable", path.display())]
    Json {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error("recording {recording} not found in {}", dir.display())]
    MissingRecording { recording: String, dir: PathBuf },
    #[error("{}: no simulator truth", path.display())]
    Truth {
        path: PathBuf,
        #[source]
        source: TruthError,
    },
    #[error(transparent)]
    Geo(#[from] GeoError),
    #[error(transparent)]
    Drive(#[from] DriveError),
    #[error(transparent)]
    Decode(#[from] PipelineError),
}

/// Progress of an evaluation, in scans.
pub trait EvalProgress {
    fn start(&self, _scans: u64) {}
    fn inc(&self) {}
    fn finish(&self) {}
}

impl EvalProgress for () {}

/// σ_b bands of the per-band report, metres (lower bounds).
const SIGMA_BANDS_M: [f64; 4] = [0.0, 0.2, 0.3, 0.5];

#[derive(Debug, Default, Clone, Serialize)]
pub struct GroundMetrics {
    /// Predicted ground vs truth ground (class 0 or 1), valid matched points.
    all: Binary,
    /// Recall on the road surface (class 0) only.
    road_surface: Binary,
    /// Recall on other ground (class 1) only.
    other_ground: Binary,
}

#[derive(Debug, Default, Clone)]
struct MethodAcc {
    labels: ProbMetrics,
    bands: BTreeMap<usize, ProbMetrics>,
    pos_err_m: Vec<f32>,
}

#[derive(Debug, Serialize)]
pub struct MethodReport {
    pub compensation: &'static str,
    pub labels: ProbSummary,
    pub by_sigma_b: Vec<BandReport>,
    pub horizontal_error_m: ErrorStats,
}

#[derive(Debug, Serialize)]
pub struct BandReport {
    pub sigma_b_from_m: f64,
    pub sigma_b_to_m: Option<f64>,
    pub labels: ProbSummary,
}

#[derive(Debug, Serialize)]
pub struct ErrorStats {
    pub points: usize,
    pub mean: f64,
    pub median: f64,
    pub p95: f64,
}

#[derive(Debug, Serialize)]
pub struct EvalReport {
    pub dataset: String,
    pub scans: usize,
    pub matched_points: u64,
    pub unmatched_points: u64,
    /// Ground detection by the dataset's `[ground] method` (the one its labels used).
    pub ground: GroundScores,
    /// Both ground methods on the same scans, for comparison.
    pub ground_methods: Vec<GroundMethodScores>,
    pub methods: Vec<MethodReport>,
}

#[derive(Debug, Serialize)]
pub struct GroundMethodScores {
    pub method: crate::ground::Method,
    #[serde(flatten)]
    pub scores: GroundScores,
}

#[derive(Debug, Serialize)]
pub struct GroundScores {
    pub all: Scores,
    pub road_surface_recall: f64,
    pub other_ground_recall: f64,
    /// Share of true ground points classified as obstacles (the paper assumes none).
    pub ground_as_obstacle: f64,
}

const GROUND_METHODS: [crate::ground::Method; 2] =
    [crate::ground::Method::Chu, crate::ground::Method::Patchwork];

impl GroundMetrics {
    /// One matched point: predicted ground, truth class (0 road surface, 1 other ground).
    fn add(&mut self, predicted: bool, class: u8) {
        self.all.add(predicted, class <= 1);
        if class == 0 {
            self.road_surface.add(predicted, true);
        } else if class == 1 {
            self.other_ground.add(predicted, true);
        }
    }

    fn report(&self) -> GroundScores {
        let truth_ground = self.all.tp + self.all.fn_;
        GroundScores {
            all: self.all.scores(),
            road_surface_recall: self.road_surface.scores().recall,
            other_ground_recall: self.other_ground.scores().recall,
            ground_as_obstacle: if truth_ground > 0 {
                self.all.fn_ as f64 / truth_ground as f64
            } else {
                f64::NAN
            },
        }
    }
}

const METHODS: [Compensation; 3] = [Compensation::Paper, Compensation::Ctrv, Compensation::None];

fn band_of(sigma_b_m: f64) -> usize {
    SIGMA_BANDS_M
        .iter()
        .rposition(|&lo| sigma_b_m >= lo)
        .unwrap_or(0)
}

fn err_stats(mut v: Vec<f32>) -> ErrorStats {
    if v.is_empty() {
        return ErrorStats {
            points: 0,
            mean: f64::NAN,
            median: f64::NAN,
            p95: f64::NAN,
        };
    }
    v.sort_by(f32::total_cmp);
    let n = v.len();
    ErrorStats {
        points: n,
        mean: v.iter().map(|&x| x as f64).sum::<f64>() / n as f64,
        median: v[n / 2] as f64,
        p95: v[(n * 95 / 100).min(n - 1)] as f64,
    }
}

/// Affine map local sim frame → dataset CRS, fitted through PROJ at three points around
/// `centre` (sub-millimetre over a scan's 100 m for conformal projections).
fn local_to_crs(
    local: &Projector,
    crs: &Projector,
    centre: [f64; 2],
) -> Result<[f64; 6], GeoError> {
    let f = |x: f64, y: f64| -> Result<(f64, f64), GeoError> {
        let (lat, lon) = local.inverse(x, y)?;
        crs.forward(lat, lon)
    };
    let (x0, y0) = (centre[0], centre[1]);
    let o = f(x0, y0)?;
    let ex = f(x0 + 100.0, y0)?;
    let ey = f(x0, y0 + 100.0)?;
    // p_crs = o + J·(p_local − centre), expressed as constant + J·p_local.
    let j = [
        (ex.0 - o.0) / 100.0,
        (ey.0 - o.0) / 100.0,
        (ex.1 - o.1) / 100.0,
        (ey.1 - o.1) / 100.0,
    ];
    Ok([
        o.0 - j[0] * x0 - j[1] * y0,
        j[0],
        j[1],
        o.1 - j[2] * x0 - j[3] * y0,
        j[2],
        j[3],
    ])
}

/// Evaluate the dataset in `dir` against the truth files beside its recordings in
/// `recordings_dir`, with the maps of `maps_dir`.
///
/// `recordings_dir` / `maps_dir`: where the recordings (with their truth files) and maps are;
/// None takes the folders the manifest recorded, else `recordings` / `maps`.
pub fn evaluate_against_truth(
    dir: &Path,
    recordings_dir: Option<&Path>,
    maps_dir: Option<&Path>,
    progress: &dyn EvalProgress,
) -> Result<EvalReport, EvalError> {
    let mpath = dir.join("manifest.json");
    let bytes = std::fs::read(&mpath).map_err(|source| EvalError::Read {
        path: mpath.clone(),
        source,
    })?;
    let manifest: Manifest = serde_json::from_slice(&bytes).map_err(|source| EvalError::Json {
        path: mpath.clone(),
        source,
    })?;
    let from_manifest = |given: Option<&Path>, recorded: &Option<String>, default: &str| {
        given.map_or_else(
            || {
                recorded
                    .as_ref()
                    .map_or_else(|| default.into(), std::path::PathBuf::from)
            },
            Path::to_path_buf,
        )
    };
    let recordings_dir = &from_manifest(recordings_dir, &manifest.recordings_dir, "recordings");
    let maps_dir = &from_manifest(maps_dir, &manifest.maps_dir, "maps");
    let cfg: Config =
        serde_json::from_value(manifest.config.clone()).map_err(|source| EvalError::Json {
            path: mpath.clone(),
            source,
        })?;
    let local = Projector::local(cfg.sim.origin_lat_deg, cfg.sim.origin_lon_deg)?;

    let mut ground = GroundMetrics::default();
    let mut by_method = [GroundMetrics::default(), GroundMetrics::default()];
    let mut acc: Vec<MethodAcc> = vec![MethodAcc::default(); METHODS.len()];
    let (mut matched, mut unmatched, mut scans_done) = (0u64, 0u64, 0usize);
    progress.start(manifest.scans as u64);

    let (found, _) = find_recordings(recordings_dir)?;
    let maps = load_maps(maps_dir, None, &cfg)?;
    for r in &manifest.recordings {
        let sp = dir.join("state").join(format!("{}.json", r.recording));
        let bytes = std::fs::read(&sp).map_err(|source| EvalError::Read {
            path: sp.clone(),
            source,
        })?;
        let state: RecordingState =
            serde_json::from_slice(&bytes).map_err(|source| EvalError::Json {
                path: sp.clone(),
                source,
            })?;
        if state.scans.is_empty() {
            continue;
        }
        let f = found.iter().find(|f| f.id == r.recording).ok_or_else(|| {
            EvalError::MissingRecording {
                recording: r.recording.clone(),
                dir: recordings_dir.to_path_buf(),
            }
        })?;
        let truth_path = recordings_dir.join(format!("{}.truth_points.parquet", r.recording));
        let mut truth_stream =
            truth::PointsByScan::open(&truth_path).map_err(|source| EvalError::Truth {
                path: truth_path.clone(),
                source,
            })?;
        let Drive {
            rec,
            inputs,
            projector,
            road,
            trajectory,
            ..
        } = open_drive(&f.path, &maps, &cfg)?;
        let sensor_height_m = inputs.extrinsics.lidar_in_base.t[2] as f32;
        let mut wanted: Vec<i64> = state.scans.iter().map(|s| s.stamp_ns).collect();
        wanted.sort_unstable();
        let mut buffer: VecDeque<Vec<TruthPoint>> = VecDeque::new();
        let mut truth_done = false;
        let mut failure: Option<EvalError> = None;

        // Whether a scan's ±0.25 s window meets [a, b]: the first scan stamp at or after
        // a − 0.25 s is at most b + 0.25 s.
        let meets = |a: i64, b: i64| {
            let i = wanted.partition_point(|&s| s < a - 250_000_000);
            wanted.get(i).is_some_and(|&s| s <= b + 250_000_000)
        };
        let mut due = |t: i64| meets(t, t);
        // Chunks whose packets all lie outside every scan's window need not be read.
        let never_due = |a: i64, b: i64| cfg.select.skip_chunks && !meets(a, b);
        let mut on_scan = |scan: Scan| -> Result<(), String> {
            if wanted.binary_search(&scan.start_ns).is_err() || failure.is_some() {
                return Ok(());
            }
            // Truth rows of this rotation (the simulator's messages may cut elsewhere).
            while let Some(front) = buffer.front() {
                if front.last().is_some_and(|p| p.stamp_ns < scan.start_ns) {
                    buffer.pop_front();
                } else {
                    break;
                }
            }
            while !truth_done
                && buffer
                    .back()
                    .and_then(|b| b.last())
                    .is_none_or(|p| p.stamp_ns <= scan.end_ns)
            {
                match truth_stream.next_scan() {
                    Ok(Some(v)) => buffer.push_back(v),
                    Ok(None) => truth_done = true,
                    Err(source) => {
                        failure = Some(EvalError::Truth {
                            path: truth_path.clone(),
                            source,
                        });
                        return Ok(());
                    }
                }
            }
            let rows: Vec<TruthPoint> = buffer
                .iter()
                .flatten()
                .filter(|p| p.stamp_ns >= scan.start_ns - 1000 && p.stamp_ns <= scan.end_ns + 1000)
                .copied()
                .collect();
            let m = truth::match_points(&scan.points, &rows);
            let Some(base) = trajectory.pose_at(scan.start_ns) else {
                return Ok(());
            };
            let affine = match local_to_crs(&local, &projector, truth_centroid(&rows)) {
                Ok(a) => a,
                Err(e) => {
                    failure = Some(e.into());
                    return Ok(());
                }
            };
            let img = crate::sensor::velodyne::RangeImage::from_scan(&scan, cfg.decode.columns);
            for (gm, metrics) in GROUND_METHODS.iter().zip(by_method.iter_mut()) {
                let mut state = crate::ground::PatchworkState::new(&cfg.ground.patchwork);
                let flags = crate::ground::segment_scan_with(
                    &cfg.ground,
                    *gm,
                    &scan,
                    &img,
                    sensor_height_m,
                    &mut state,
                );
                for (k, &f) in flags.points.iter().enumerate() {
                    if let Some(ti) = m[k] {
                        metrics.add(f != 0, rows[ti as usize].class);
                    }
                }
            }
            for (mi, method) in METHODS.iter().enumerate() {
                let setup = LabelSetup {
                    ground: &cfg.ground,
                    label: &cfg.label,
                    compensation: *method,
                    road: &road,
                    extrinsics: &inputs.extrinsics,
                    columns: cfg.decode.columns,
                    sensor_height_m,
                };
                let motion =
                    ScanMotion::at_scan(&trajectory, *method, base, scan.start_ns, scan.end_ns);
                let out = pipeline::label_scan(&setup, &scan, &motion);
                let band = band_of(out.sigma_b_m);
                let a = &mut acc[mi];
                for (k, p) in out.points.iter().enumerate() {
                    let Some(ti) = m[k] else {
                        if mi == 0 {
                            unmatched += 1;
                        }
                        continue;
                    };
                    let t = &rows[ti as usize];
                    let truth_ground = t.class <= 1;
                    if mi == 0 {
                        matched += 1;
                        ground.add(p.ground, t.class);
                    }
                    let (tx, ty) = (t.x_m as f64, t.y_m as f64);
                    let te = affine[0] + affine[1] * tx + affine[2] * ty;
                    let tn = affine[3] + affine[4] * tx + affine[5] * ty;
                    if truth_ground {
                        let de = p.p_map[0] - te;
                        let dn = p.p_map[1] - tn;
                        a.pos_err_m.push((de * de + dn * dn).sqrt() as f32);
                    }
                    if p.ignore {
                        continue;
                    }
                    let y = t.on_map_road && t.class != 2;
                    let pr = p.p_road as f64;
                    let hard = p.ground && pr >= 0.5;
                    a.labels.add(pr, hard, y);
                    a.bands.entry(band).or_default().add(pr, hard, y);
                }
            }
            scans_done += 1;
            progress.inc();
            Ok(())
        };
        pipeline::decode_selected(
            &rec,
            None,
            &cfg.decode,
            &mut due,
            Some(&never_due),
            &Default::default(),
            &mut on_scan,
        )?;
        if let Some(e) = failure {
            return Err(e);
        }
    }
    progress.finish();

    let report = EvalReport {
        dataset: dir.display().to_string(),
        scans: scans_done,
        matched_points: matched,
        unmatched_points: unmatched,
        ground: ground.report(),
        ground_methods: GROUND_METHODS
            .iter()
            .zip(&by_method)
            .map(|(&method, g)| GroundMethodScores {
                method,
                scores: g.report(),
            })
            .collect(),
        methods: METHODS
            .iter()
            .zip(acc)
            .map(|(m, a)| MethodReport {
                compensation: m.as_str(),
                labels: a.labels.summary(),
                by_sigma_b: a
                    .bands
                    .iter()
                    .map(|(b, pm)| BandReport {
                        sigma_b_from_m: SIGMA_BANDS_M[*b],
                        sigma_b_to_m: SIGMA_BANDS_M.get(b + 1).copied(),
                        labels: pm.summary(),
                    })
                    .collect(),
                horizontal_error_m: err_stats(a.pos_err_m),
            })
            .collect(),
    };
    Ok(report)
}

/// Rough local-frame position of the scan (truth points' centroid): only the centre of the
/// affine fit, so any point near the scan does.
fn truth_centroid(rows: &[TruthPoint]) -> [f64; 2] {
    if rows.is_empty() {
        return [0.0, 0.0];
    }
    let n = rows.len() as f64;
    [
        rows.iter().map(|p| p.x_m as f64).sum::<f64>() / n,
        rows.iter().map(|p| p.y_m as f64).sum::<f64>() / n,
    ]
}
