//! Ground segmentation scored on SemanticKITTI-format frames (`velodyne/*.bin` +
//! `labels/*.label`, or `NAME.bin` + `NAME.label` pairs) under the Patchwork++ protocol: ground
//! = road, parking, sidewalk, other-ground, lane-marking, terrain; unlabelled, outlier and
//! vegetation are left out of the score; everything else is not ground.

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::Serialize;

use super::organise::{self, RowSource, SensorModel, SphericalParams};
use super::{patchwork, GroundConfig, Method};

/// SemanticKITTI class ids (low 16 bits of a label) and names, as in semantic-kitti.yaml.
pub const CLASS_NAMES: [(u16, &str); 34] = [
    (0, "unlabeled"),
    (1, "outlier"),
    (10, "car"),
    (11, "bicycle"),
    (13, "bus"),
    (15, "motorcycle"),
    (16, "on-rails"),
    (18, "truck"),
    (20, "other-vehicle"),
    (30, "person"),
    (31, "bicyclist"),
    (32, "motorcyclist"),
    (40, "road"),
    (44, "parking"),
    (48, "sidewalk"),
    (49, "other-ground"),
    (50, "building"),
    (51, "fence"),
    (52, "other-structure"),
    (60, "lane-marking"),
    (70, "vegetation"),
    (71, "trunk"),
    (72, "terrain"),
    (80, "pole"),
    (81, "traffic-sign"),
    (99, "other-object"),
    (252, "moving-car"),
    (253, "moving-bicyclist"),
    (254, "moving-person"),
    (255, "moving-motorcyclist"),
    (256, "moving-on-rails"),
    (257, "moving-bus"),
    (258, "moving-truck"),
    (259, "moving-other-vehicle"),
];

pub fn class_name(id: u16) -> String {
    CLASS_NAMES
        .iter()
        .find(|c| c.0 == id)
        .map_or_else(|| format!("class-{id}"), |c| c.1.to_string())
}

/// What a label counts as in the Patchwork++ protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Truth {
    Ground,
    NotGround,
    LeftOut,
}

pub fn truth_of(class: u16) -> Truth {
    match class {
        40 | 44 | 48 | 49 | 60 | 72 => Truth::Ground,
        0 | 1 | 70 => Truth::LeftOut,
        _ => Truth::NotGround,
    }
}

/// Range bands (horizontal distance from the sensor) of the report, metres.
pub const BANDS_M: [(f32, f32); 5] = [
    (0.0, 10.0),
    (10.0, 20.0),
    (20.0, 40.0),
    (40.0, 80.0),
    (80.0, f32::INFINITY),
];

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Counts {
    pub tp: u64,
    pub fp: u64,
    #[serde(rename = "fn")]
    pub fn_: u64,
    pub tn: u64,
}

impl Counts {
    fn add(&mut self, pred: bool, truth: bool) {
        match (pred, truth) {
            (true, true) => self.tp += 1,
            (true, false) => self.fp += 1,
            (false, true) => self.fn_ += 1,
            (false, false) => self.tn += 1,
        }
    }
    fn merge(&mut self, o: &Counts) {
        self.tp += o.tp;
        self.fp += o.fp;
        self.fn_ += o.fn_;
        self.tn += o.tn;
    }
    pub fn scores(&self) -> Scores {
        let ratio = |a: u64, b: u64| {
            if b == 0 {
                f64::NAN
            } else {
                a as f64 / b as f64
            }
        };
        let precision = ratio(self.tp, self.tp + self.fp);
        let recall = ratio(self.tp, self.tp + self.fn_);
        let f1 = if precision + recall > 0.0 {
            2.0 * precision * recall / (precision + recall)
        } else {
            f64::NAN
        };
        Scores {
            precision,
            recall,
            f1,
            counts: *self,
        }
    }
}

/// Precision, recall and F1 of the ground class (NaN where undefined; JSON null).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Scores {
    #[serde(serialize_with = "nan_null")]
    pub precision: f64,
    #[serde(serialize_with = "nan_null")]
    pub recall: f64,
    #[serde(serialize_with = "nan_null")]
    pub f1: f64,
    #[serde(flatten)]
    pub counts: Counts,
}

fn nan_null<S: serde::Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    if v.is_finite() {
        s.serialize_f64(*v)
    } else {
        s.serialize_none()
    }
}

/// Per class: points, and how many were flagged ground.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ClassCount {
    pub class: u16,
    pub name: String,
    pub truth: &'static str,
    pub points: u64,
    pub flagged_ground: u64,
}

/// Scores of one frame or of a pool of frames.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Tally {
    pub all: Counts,
    pub bands: [Counts; BANDS_M.len()],
    /// Indexed by class id (0–65535), only the seen ones filled.
    pub classes: std::collections::BTreeMap<u16, (u64, u64)>,
    pub left_out: u64,
}

impl Tally {
    /// Score flags against labels (one each per point).
    pub fn of(xyz: &[[f32; 3]], labels: &[u32], flags: &[u8]) -> Tally {
        let mut t = Tally::default();
        for ((p, &l), &f) in xyz.iter().zip(labels).zip(flags) {
            let class = (l & 0xFFFF) as u16;
            let e = t.classes.entry(class).or_default();
            e.0 += 1;
            e.1 += (f != 0) as u64;
            let truth = match truth_of(class) {
                Truth::LeftOut => {
                    t.left_out += 1;
                    continue;
                }
                Truth::Ground => true,
                Truth::NotGround => false,
            };
            t.all.add(f != 0, truth);
            let d = (p[0] * p[0] + p[1] * p[1]).sqrt();
            if let Some(b) = BANDS_M.iter().position(|&(lo, hi)| d >= lo && d < hi) {
                t.bands[b].add(f != 0, truth);
            }
        }
        t
    }

    pub fn merge(&mut self, o: &Tally) {
        self.all.merge(&o.all);
        for (a, b) in self.bands.iter_mut().zip(&o.bands) {
            a.merge(b);
        }
        for (k, v) in &o.classes {
            let e = self.classes.entry(*k).or_default();
            e.0 += v.0;
            e.1 += v.1;
        }
        self.left_out += o.left_out;
    }

    pub fn report(&self) -> TallyReport {
        TallyReport {
            scores: self.all.scores(),
            left_out: self.left_out,
            bands: BANDS_M
                .iter()
                .zip(&self.bands)
                .map(|(&(lo, hi), c)| BandReport {
                    from_m: lo,
                    to_m: hi.is_finite().then_some(hi),
                    scores: c.scores(),
                })
                .collect(),
            classes: self
                .classes
                .iter()
                .map(|(&class, &(points, flagged))| ClassCount {
                    class,
                    name: class_name(class),
                    truth: match truth_of(class) {
                        Truth::Ground => "ground",
                        Truth::NotGround => "not-ground",
                        Truth::LeftOut => "left-out",
                    },
                    points,
                    flagged_ground: flagged,
                })
                .collect(),
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BandReport {
    pub from_m: f32,
    /// None: no upper bound.
    pub to_m: Option<f32>,
    #[serde(flatten)]
    pub scores: Scores,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TallyReport {
    #[serde(flatten)]
    pub scores: Scores,
    pub left_out: u64,
    pub bands: Vec<BandReport>,
    pub classes: Vec<ClassCount>,
}

/// One frame to score.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub name: String,
    pub cloud: PathBuf,
    pub labels: PathBuf,
}

#[derive(Debug, thiserror::Error)]
pub enum GroundEvalError {
    #[error("{}: no SemanticKITTI frames (velodyne/*.bin with labels/*.label, or NAME.bin with NAME.label)", .0.display())]
    NoFrames(PathBuf),
    #[error("cannot read {}", .path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{}: {what}", .path.display())]
    Malformed { path: PathBuf, what: String },
}

/// Frames under `dir`, sorted by name: `dir/velodyne/N.bin` with `dir/labels/N.label`, else
/// `dir/N.bin` with `dir/N.label`. A `.bin` without a label is left out (listed in the second
/// value).
pub fn find_frames(dir: &Path) -> Result<(Vec<Frame>, Vec<PathBuf>), GroundEvalError> {
    let (clouds, labels) = if dir.join("velodyne").is_dir() {
        (dir.join("velodyne"), dir.join("labels"))
    } else {
        (dir.to_path_buf(), dir.to_path_buf())
    };
    let rd = std::fs::read_dir(&clouds).map_err(|source| GroundEvalError::Io {
        path: clouds.clone(),
        source,
    })?;
    let mut frames = Vec::new();
    let mut unlabelled = Vec::new();
    for e in rd {
        let e = e.map_err(|source| GroundEvalError::Io {
            path: clouds.clone(),
            source,
        })?;
        let path = e.path();
        if path.extension().and_then(|x| x.to_str()) != Some("bin") {
            continue;
        }
        let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("");
        let label = labels.join(format!("{stem}.label"));
        if label.is_file() {
            frames.push(Frame {
                name: stem.to_string(),
                cloud: path,
                labels: label,
            });
        } else {
            unlabelled.push(path);
        }
    }
    frames.sort_by(|a, b| a.name.cmp(&b.name));
    unlabelled.sort();
    if frames.is_empty() {
        return Err(GroundEvalError::NoFrames(dir.to_path_buf()));
    }
    Ok((frames, unlabelled))
}

/// KITTI velodyne .bin: float32 LE x, y, z, remission per point.
pub fn parse_kitti_bin(bytes: &[u8]) -> Result<(Vec<[f32; 3]>, Vec<f32>), String> {
    if !bytes.len().is_multiple_of(16) {
        return Err(format!(
            "size {} is not a multiple of 16 bytes (4 float32 per point); {} trailing bytes",
            bytes.len(),
            bytes.len() % 16
        ));
    }
    let f = |b: &[u8]| f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
    let mut xyz = Vec::with_capacity(bytes.len() / 16);
    let mut remission = Vec::with_capacity(bytes.len() / 16);
    for c in bytes.chunks_exact(16) {
        xyz.push([f(&c[0..4]), f(&c[4..8]), f(&c[8..12])]);
        remission.push(f(&c[12..16]));
    }
    Ok((xyz, remission))
}

fn read(path: &Path) -> Result<Vec<u8>, GroundEvalError> {
    std::fs::read(path).map_err(|source| GroundEvalError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Points, remissions and labels of a frame.
pub type FrameData = (Vec<[f32; 3]>, Vec<f32>, Vec<u32>);

/// A frame's points, remissions and labels.
pub fn read_frame(frame: &Frame) -> Result<FrameData, GroundEvalError> {
    let (xyz, remission) =
        parse_kitti_bin(&read(&frame.cloud)?).map_err(|what| GroundEvalError::Malformed {
            path: frame.cloud.clone(),
            what,
        })?;
    let lb = read(&frame.labels)?;
    if lb.len() != 4 * xyz.len() {
        return Err(GroundEvalError::Malformed {
            path: frame.labels.clone(),
            what: format!(
                "{} bytes for {} points (4 bytes per point expected, as in {})",
                lb.len(),
                xyz.len(),
                frame.cloud.display()
            ),
        });
    }
    let labels = lb
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    Ok((xyz, remission, labels))
}

/// How clouds are organised for Chu's column walk.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CloudOptions {
    pub sensor: Option<SensorModel>,
    pub cols: usize,
    pub spherical: SphericalParams,
    pub sensor_height_m: f32,
}

/// Ground flags of one cloud by `method`; for Patchwork++ `state` carries the adaptive
/// thresholds between frames of a sequence. Also says how Chu's rows were found.
pub fn segment_cloud(
    cfg: &GroundConfig,
    method: Method,
    xyz: &[[f32; 3]],
    intensity: Option<&[f32]>,
    ring: Option<&[u16]>,
    opts: &CloudOptions,
    state: &mut patchwork::PatchworkState,
) -> (Vec<u8>, Option<RowSource>) {
    match method {
        Method::Chu => {
            let (org, src) =
                organise::organise_cloud(xyz, ring, opts.sensor, opts.cols, opts.spherical);
            let flags = super::segment_organised(cfg, &org, xyz, opts.sensor_height_m);
            (flags.points, Some(src))
        }
        Method::Patchwork => {
            let mut out = Vec::new();
            patchwork::segment(
                &cfg.patchwork,
                xyz,
                None,
                intensity,
                opts.sensor_height_m,
                state,
                &mut out,
            );
            (out, None)
        }
    }
}

/// One frame's result for one method.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameReport {
    pub frame: String,
    pub method: Method,
    pub points: usize,
    pub rows: Option<RowSource>,
    pub ms: f64,
    #[serde(flatten)]
    pub tally: TallyReport,
}

/// Everything `ground-eval` reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GroundEvalReport {
    pub dir: String,
    pub frames: Vec<FrameReport>,
    /// Per method: all frames pooled.
    pub pooled: Vec<PooledReport>,
    /// `.bin` files without labels, left out.
    pub unlabelled: Vec<String>,
    pub config: GroundConfig,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PooledReport {
    pub method: Method,
    pub frames: usize,
    pub points: usize,
    /// Mean segmentation time per frame, milliseconds.
    pub ms_per_frame: f64,
    #[serde(flatten)]
    pub tally: TallyReport,
}

/// Score `methods` on every frame under `dir`, frames in name order (Patchwork++'s adaptive
/// thresholds carried from frame to frame, as on a sequence). `progress` is told each frame.
pub fn evaluate_dir(
    cfg: &GroundConfig,
    dir: &Path,
    methods: &[Method],
    opts: &CloudOptions,
    progress: &mut dyn FnMut(&str),
) -> Result<GroundEvalReport, GroundEvalError> {
    let (frames, unlabelled) = find_frames(dir)?;
    let mut states: Vec<_> = methods
        .iter()
        .map(|_| patchwork::PatchworkState::new(&cfg.patchwork))
        .collect();
    let mut pools: Vec<(Tally, f64, usize)> = vec![(Tally::default(), 0.0, 0); methods.len()];
    let mut reports = Vec::new();
    for frame in &frames {
        progress(&frame.name);
        let (xyz, remission, labels) = read_frame(frame)?;
        for (k, &method) in methods.iter().enumerate() {
            let t0 = Instant::now();
            let (flags, rows) = segment_cloud(
                cfg,
                method,
                &xyz,
                Some(&remission),
                None,
                opts,
                &mut states[k],
            );
            let ms = t0.elapsed().as_secs_f64() * 1e3;
            let tally = Tally::of(&xyz, &labels, &flags);
            pools[k].0.merge(&tally);
            pools[k].1 += ms;
            pools[k].2 += xyz.len();
            reports.push(FrameReport {
                frame: frame.name.clone(),
                method,
                points: xyz.len(),
                rows,
                ms,
                tally: tally.report(),
            });
        }
    }
    let pooled = methods
        .iter()
        .zip(&pools)
        .map(|(&method, (t, ms, points))| PooledReport {
            method,
            frames: frames.len(),
            points: *points,
            ms_per_frame: ms / frames.len() as f64,
            tally: t.report(),
        })
        .collect();
    Ok(GroundEvalReport {
        dir: dir.display().to_string(),
        frames: reports,
        pooled,
        unlabelled: unlabelled.iter().map(|p| p.display().to_string()).collect(),
        config: cfg.clone(),
    })
}

/// The report as CSV: one row per frame and method, then one per method pooled (frame
/// `pooled`), overall then by range band.
pub fn to_csv(r: &GroundEvalReport) -> String {
    let mut s = String::from(
        "frame,method,band_from_m,band_to_m,points,precision,recall,f1,tp,fp,fn,tn,ms\n",
    );
    let num = |v: f64| {
        if v.is_finite() {
            format!("{v:.6}")
        } else {
            String::new()
        }
    };
    let mut rows = |frame: &str, method: Method, points: usize, ms: f64, t: &TallyReport| {
        let mut line = |from: String, to: String, sc: &Scores, pts: String, ms: String| {
            s.push_str(&format!(
                "{frame},{},{from},{to},{pts},{},{},{},{},{},{},{},{ms}\n",
                method.name(),
                num(sc.precision),
                num(sc.recall),
                num(sc.f1),
                sc.counts.tp,
                sc.counts.fp,
                sc.counts.fn_,
                sc.counts.tn
            ));
        };
        line(
            String::new(),
            String::new(),
            &t.scores,
            points.to_string(),
            format!("{ms:.3}"),
        );
        for b in &t.bands {
            line(
                format!("{}", b.from_m),
                b.to_m.map_or(String::new(), |v| format!("{v}")),
                &b.scores,
                String::new(),
                String::new(),
            );
        }
    };
    for f in &r.frames {
        rows(&f.frame, f.method, f.points, f.ms, &f.tally);
    }
    for p in &r.pooled {
        rows("pooled", p.method, p.points, p.ms_per_frame, &p.tally);
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn protocol_and_scores_by_hand() {
        // Two road points (one found), a car point flagged ground, a vegetation point (left
        // out) flagged ground, a far terrain point found.
        let xyz = [
            [5.0, 0.0, -1.7],
            [6.0, 0.0, -1.7],
            [7.0, 0.0, -1.0],
            [8.0, 0.0, -1.0],
            [50.0, 0.0, -1.7],
        ];
        let labels = [40u32 | (3 << 16), 40, 10, 70, 72];
        let flags = [1u8, 0, 1, 1, 1];
        let t = Tally::of(&xyz, &labels, &flags);
        assert_eq!(
            t.all,
            Counts {
                tp: 2,
                fp: 1,
                fn_: 1,
                tn: 0
            }
        );
        assert_eq!(t.left_out, 1);
        let s = t.all.scores();
        assert!((s.precision - 2.0 / 3.0).abs() < 1e-12);
        assert!((s.recall - 2.0 / 3.0).abs() < 1e-12);
        assert!((s.f1 - 2.0 / 3.0).abs() < 1e-12);
        // Below 10 m: the two road points and the car (vegetation is left out).
        assert_eq!(t.bands[0].tp + t.bands[0].fp + t.bands[0].fn_, 3);
        assert_eq!(t.bands[3].tp, 1);
        assert_eq!(t.classes[&40], (2, 1));
        let r = t.report();
        let v = serde_json::to_value(&r).unwrap();
        assert_eq!(v["fn"], 1);
        assert_eq!(v["bands"][4]["precision"], serde_json::Value::Null);
    }
}
