//! The per-scan outputs of a labelling run, in one place: the range image (`.npy`), the
//! preview, the ground-truth grid and the optional SemanticKITTI and LAS exports of one
//! labelled rotation, and the [`ScanMeta`] that indexes them.

use std::path::Path;

use serde::Serialize;

use super::kitti::KittiError;
use super::labelled::LabelledScan;
use super::las::LasError;
use super::preview::PreviewError;
use super::store::ScanMeta;
use super::{manifest, stats::ChannelSums};
use crate::config::Config;
use crate::grid::GridSpec;
use crate::map::RoadMap;
use crate::pipeline::{pose_enu_yaw, LabelledRotation, ScanMotion};

/// Extra exports of a dataset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, clap::ValueEnum, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Export {
    /// SemanticKITTI velodyne/labels/probs.
    Kitti,
    /// LAS 1.4 with P(road) and ground as extra bytes.
    Las,
    /// One MCAP per recording with Foxglove schemas (foxglove/RECORDING.mcap).
    Foxglove,
}

/// A per-scan file that could not be written.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FanoutError {
    #[error("cannot write {file}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    /// The source names the file.
    #[error("cannot write the preview")]
    Preview {
        file: String,
        #[source]
        source: PreviewError,
    },
    /// The source names the file.
    #[error("cannot write the bird's-eye preview")]
    Birdseye {
        file: String,
        #[source]
        source: super::birdseye::BirdseyeError,
    },
    /// The source names the file.
    #[error("cannot write the Foxglove export")]
    Foxglove(#[source] super::foxglove::FoxgloveError),
    #[error("cannot write the SemanticKITTI files of {scan}")]
    Kitti {
        scan: String,
        #[source]
        source: KittiError,
    },
    /// The source names the file.
    #[error("cannot write the LAS export")]
    Las {
        file: String,
        #[source]
        source: LasError,
    },
}

/// What every scan of one recording is written with.
pub struct ScanOutputs<'a> {
    /// The staging folder.
    pub dir: &'a Path,
    /// Recording id (scan names start with it).
    pub recording: &'a str,
    pub crs: &'a str,
    pub channels: &'a [String],
    pub exports: &'a [Export],
    pub cfg: &'a Config,
    pub road: &'a RoadMap,
    pub spec: &'a GridSpec,
    pub durability: super::Durability,
    /// The recording's Foxglove MCAP (with `--export foxglove`).
    pub foxglove: Option<&'a super::foxglove::FoxgloveExport>,
}

/// Number of leading channels whose sums make the train statistics.
const STATS_CHANNELS: usize = 7;

impl ScanOutputs<'_> {
    /// Write labelled rotation number `k` (its scan started at `stamp_ns`) and index it.
    /// `fix_deg_m`: the vehicle's latitude, longitude (degrees) and height (m) at the scan
    /// start, for the Foxglove export (the projection is not shared with the workers: PROJ
    /// handles are single-threaded).
    pub fn write(
        &self,
        k: u64,
        stamp_ns: i64,
        motion: &ScanMotion,
        fix_deg_m: Option<[f64; 3]>,
        out: LabelledRotation,
    ) -> Result<ScanMeta, FanoutError> {
        let dir = self.dir;
        let name = format!("{}_{:06}", self.recording, k);
        let io = |file: &str| {
            let file = file.to_string();
            move |source| FanoutError::Io { file, source }
        };
        let mut files = Vec::new();
        let nc = self.channels.len();
        let img_rel = manifest::image_file(&name);
        let d = self.durability;
        super::npy::write_f32_with(
            &dir.join(&img_rel),
            &[out.rows, out.cols, nc],
            &out.image,
            d,
        )
        .map_err(io(&img_rel))?;
        files.push(img_rel);
        let [east_m, north_m, up_m, yaw_rad] = pose_enu_yaw(&out.lidar_in_map);
        let [roll_rad, pitch_rad, _] = out.lidar_in_map.rpy();
        let sums = ChannelSums::of_image(&out.image, nc, STATS_CHANNELS);
        let n_points = out.points.len() as u64;
        let labelled = LabelledScan {
            name: name.clone(),
            recording: self.recording.to_string(),
            scan_index: k,
            stamp_ns,
            east_m,
            north_m,
            up_m,
            yaw_rad,
            crs: self.crs.to_string(),
            sigma_n_m: motion.sigma.sigma_n_m(),
            sigma_e_m: motion.sigma.sigma_e_m(),
            sigma_b_m: out.sigma_b_m,
            split: String::new(),
            rows: out.rows,
            cols: out.cols,
            channels: self.channels.to_vec(),
            image: out.image,
            points: out.points,
        };
        let cfg = self.cfg;
        if cfg.dataset.previews {
            let rel = format!("previews/{name}.png");
            super::preview::write_preview_with(
                &dir.join(&rel),
                &labelled,
                cfg.writers.preview(),
                d,
            )
            .map_err(|source| FanoutError::Preview {
                file: rel.clone(),
                source,
            })?;
            files.push(rel);
        }
        let mut cells = None;
        if cfg.dataset.grids || cfg.dataset.birdseye || self.foxglove.is_some() {
            let pose = crate::grid::Pose {
                east_m,
                north_m,
                yaw_rad,
            };
            let cells_ = crate::grid::ground_truth_map(self.spec, &pose, self.road);
            if cfg.dataset.grids {
                let rel = format!("grids/{name}.npy");
                crate::grid::write_npy_with(&dir.join(&rel), self.spec, &cells_, d)
                    .map_err(io(&rel))?;
                files.push(rel);
            }
            if cfg.dataset.birdseye {
                let rel = format!("previews/{name}_bev.png");
                super::birdseye::write_birdseye_with(
                    &dir.join(&rel),
                    self.spec,
                    &cells_,
                    &labelled,
                    d,
                )
                .map_err(|source| FanoutError::Birdseye {
                    file: rel.clone(),
                    source,
                })?;
                files.push(rel);
            }
            cells = Some(cells_);
        }
        if let Some(fx) = self.foxglove {
            fx.scan(&labelled, self.spec, cells.as_deref(), fix_deg_m);
        }
        if self.exports.contains(&Export::Kitti) {
            let k = super::kitti::write_kitti_with(&dir.join("kitti"), &labelled, d).map_err(
                |source| FanoutError::Kitti {
                    scan: name.clone(),
                    source,
                },
            )?;
            for p in [k.velodyne, k.labels, k.probs] {
                if let Ok(rel) = p.strip_prefix(dir) {
                    files.push(rel.to_string_lossy().to_string());
                }
            }
        }
        if self.exports.contains(&Export::Las) {
            let rel = format!("las/{name}.las");
            super::las::write_las_with(&dir.join(&rel), &[&labelled], d).map_err(|source| {
                FanoutError::Las {
                    file: rel.clone(),
                    source,
                }
            })?;
            files.push(rel);
        }
        Ok(ScanMeta {
            name,
            recording: self.recording.to_string(),
            scan_index: k,
            stamp_ns,
            east_m,
            north_m,
            up_m,
            yaw_rad,
            roll_rad,
            pitch_rad,
            crs: self.crs.to_string(),
            sigma_n_m: labelled.sigma_n_m,
            sigma_e_m: labelled.sigma_e_m,
            sigma_b_m: out.sigma_b_m,
            speed_mps: motion.speed_mps,
            points: n_points,
            ground_points: out.ground_points,
            road_points: out.road_points,
            ignored_points: out.ignored_points,
            sums,
            files,
        })
    }
}
