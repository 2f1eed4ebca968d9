//! SemanticKITTI export of one labelled scan: `velodyne/NAME.bin`, `labels/NAME.label`,
//! `probs/NAME.bin` under a sequence folder (layout in schemas/dataset.md).

use std::io::Write;
use std::path::{Path, PathBuf};

use super::labelled::{LabelledPoint, LabelledScan};
use super::{write_atomic_with, Durability};

/// SemanticKITTI ids (semantic-kitti.yaml `labels`) used by the export.
pub const LABEL_UNLABELED: u32 = 0;
pub const LABEL_ROAD: u32 = 40;
pub const LABEL_OTHER_GROUND: u32 = 49;
pub const LABEL_OTHER_OBJECT: u32 = 99;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum KittiError {
    #[error("{path}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("scan {index}: name {name:?} is not a plain file stem")]
    BadName { index: u64, name: String },
}

/// Hard SemanticKITTI label of a point: ignore → 0 unlabeled; ground with P(road) > 0.5 →
/// 40 road; other ground → 49 other-ground; everything else → 99 other-object (the labeller
/// knows only road / ground / not ground). Instance id 0 in the high 16 bits.
pub fn semantic_kitti_label(p: &LabelledPoint) -> u32 {
    if p.ignore {
        LABEL_UNLABELED
    } else if p.ground && p.p_road > 0.5 {
        LABEL_ROAD
    } else if p.ground {
        LABEL_OTHER_GROUND
    } else {
        LABEL_OTHER_OBJECT
    }
}

/// The three files written for one scan.
#[derive(Debug, Clone, PartialEq)]
pub struct KittiFiles {
    pub velodyne: PathBuf,
    pub labels: PathBuf,
    pub probs: PathBuf,
}

/// Write `scan` under `dir` (a SemanticKITTI sequence folder): float32 x, y, z, remission =
/// intensity / 255 per point; uint32 labels; float32 P(road). All little-endian.
pub fn write_kitti(dir: &Path, scan: &LabelledScan) -> Result<KittiFiles, KittiError> {
    write_kitti_with(dir, scan, Durability::Fsync)
}

/// [`write_kitti`] with the given durability.
pub fn write_kitti_with(
    dir: &Path,
    scan: &LabelledScan,
    durability: Durability,
) -> Result<KittiFiles, KittiError> {
    let plain = !scan.name.is_empty()
        && !scan.name.contains(['/', '\\'])
        && scan.name != "."
        && scan.name != "..";
    if !plain {
        return Err(KittiError::BadName {
            index: scan.scan_index,
            name: scan.name.clone(),
        });
    }
    let files = KittiFiles {
        velodyne: dir.join("velodyne").join(format!("{}.bin", scan.name)),
        labels: dir.join("labels").join(format!("{}.label", scan.name)),
        probs: dir.join("probs").join(format!("{}.bin", scan.name)),
    };
    let pts = &scan.points;
    let mut velodyne = Vec::with_capacity(pts.len() * 16);
    let mut labels = Vec::with_capacity(pts.len() * 4);
    let mut probs = Vec::with_capacity(pts.len() * 4);
    for p in pts {
        for v in [p.x_m, p.y_m, p.z_m, p.intensity as f32 / 255.0] {
            velodyne.extend_from_slice(&v.to_le_bytes());
        }
        labels.extend_from_slice(&semantic_kitti_label(p).to_le_bytes());
        probs.extend_from_slice(&p.p_road.to_le_bytes());
    }
    for (path, bytes) in [
        (&files.velodyne, &velodyne),
        (&files.labels, &labels),
        (&files.probs, &probs),
    ] {
        let io = |source| KittiError::Io {
            path: path.display().to_string(),
            source,
        };
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(io)?;
        }
        write_atomic_with(path, durability, |w| w.write_all(bytes)).map_err(io)?;
    }
    Ok(files)
}

/// The per-sequence files [`write_sequence_files`] writes, in write order.
pub const SEQUENCE_FILES: [&str; 3] = ["poses.txt", "times.txt", "calib.txt"];

/// One scan of a SemanticKITTI sequence, for [`write_sequence_files`].
#[derive(Debug, Clone)]
pub struct SequenceScan {
    /// File stem of `velodyne/NAME.bin`.
    pub name: String,
    pub stamp_ns: i64,
    /// CRS of the pose.
    pub crs: String,
    /// Lidar pose in the map at the scan start.
    pub lidar_in_map: crate::motion::Iso3,
}

/// What [`write_sequence_files`] wrote, relative to the sequence folder.
#[derive(Debug, Clone, PartialEq)]
pub enum SequenceFiles {
    Written(Vec<String>),
    /// Nothing written: the scans' poses are in different CRSs (different maps), which one
    /// `poses.txt` cannot hold.
    MixedCrs(Vec<String>),
}

/// `poses.txt`, `times.txt` and `calib.txt` of a sequence folder, one line per scan in the
/// order SemanticKITTI loaders read `velodyne/` (sorted file names). Poses are the lidar's
/// 3×4 [R|t] relative to the first scan's lidar frame (KITTI's convention: the first pose is
/// the identity), so the map's large UTM offsets never reach a float32 reader; `calib.txt`
/// has `Tr` = identity (the "camera" frame of the poses is the lidar frame) and identity
/// `P0`–`P3` (no camera). Times are seconds since the first scan.
pub fn write_sequence_files(
    dir: &Path,
    scans: &[SequenceScan],
    durability: Durability,
) -> Result<SequenceFiles, KittiError> {
    let mut order: Vec<&SequenceScan> = scans.iter().collect();
    order.sort_by_cached_key(|s| format!("{}.bin", s.name));
    let Some(first) = order.first() else {
        return Ok(SequenceFiles::Written(Vec::new()));
    };
    let crss: std::collections::BTreeSet<&str> = order.iter().map(|s| s.crs.as_str()).collect();
    if crss.len() > 1 {
        return Ok(SequenceFiles::MixedCrs(
            crss.into_iter().map(String::from).collect(),
        ));
    }
    let origin = first.lidar_in_map.inverse();
    let mut poses = String::new();
    let mut times = String::new();
    for s in &order {
        let rel = origin.compose(&s.lidar_in_map);
        let mut row = Vec::with_capacity(12);
        for i in 0..3 {
            row.extend(rel.r[i].iter().map(|v| format!("{v:.9e}")));
            row.push(format!("{:.9e}", rel.t[i]));
        }
        poses.push_str(&row.join(" "));
        poses.push('\n');
        times.push_str(&format!(
            "{:.6e}\n",
            (s.stamp_ns - first.stamp_ns) as f64 * 1e-9
        ));
    }
    let identity = "1 0 0 0 0 1 0 0 0 0 1 0";
    let calib =
        format!("P0: {identity}\nP1: {identity}\nP2: {identity}\nP3: {identity}\nTr: {identity}\n");
    std::fs::create_dir_all(dir).map_err(|source| KittiError::Io {
        path: dir.display().to_string(),
        source,
    })?;
    for (name, text) in SEQUENCE_FILES.iter().zip([poses, times, calib]) {
        let path = dir.join(name);
        write_atomic_with(&path, durability, |w| w.write_all(text.as_bytes())).map_err(
            |source| KittiError::Io {
                path: path.display().to_string(),
                source,
            },
        )?;
    }
    Ok(SequenceFiles::Written(
        SEQUENCE_FILES.iter().map(|s| s.to_string()).collect(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::motion::Iso3;

    fn scan(name: &str, stamp_ns: i64, crs: &str, yaw: f64, t: [f64; 3]) -> SequenceScan {
        SequenceScan {
            name: name.into(),
            stamp_ns,
            crs: crs.into(),
            lidar_in_map: Iso3::from_rpy(0.0, 0.0, yaw, t),
        }
    }

    #[test]
    fn poses_are_relative_to_the_first_file_in_name_order() {
        let dir = tempfile::tempdir().unwrap();
        let half_pi = std::f64::consts::FRAC_PI_2;
        // Given out of order; "a" sorts first. From a (heading north at (500000, 5e6)), b lies
        // 10 m ahead and is turned a further 90° left.
        let scans = [
            scan(
                "b",
                3_500_000_000,
                "EPSG:32631",
                std::f64::consts::PI,
                [500_000.0, 5e6 + 10.0, 2.0],
            ),
            scan(
                "a",
                1_000_000_000,
                "EPSG:32631",
                half_pi,
                [500_000.0, 5e6, 2.0],
            ),
        ];
        let files = write_sequence_files(dir.path(), &scans, Durability::Fsync).unwrap();
        assert_eq!(
            files,
            SequenceFiles::Written(vec![
                "poses.txt".into(),
                "times.txt".into(),
                "calib.txt".into()
            ])
        );
        let poses = std::fs::read_to_string(dir.path().join("poses.txt")).unwrap();
        let rows: Vec<Vec<f64>> = poses
            .lines()
            .map(|l| l.split(' ').map(|v| v.parse().unwrap()).collect())
            .collect();
        let identity = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0];
        let b = [0.0, -1.0, 0.0, 10.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0];
        for (got, want) in rows.iter().zip([identity, b]) {
            for (g, w) in got.iter().zip(want) {
                assert!((g - w).abs() < 1e-9, "{poses}");
            }
        }
        let times = std::fs::read_to_string(dir.path().join("times.txt")).unwrap();
        let t: Vec<f64> = times.lines().map(|l| l.parse().unwrap()).collect();
        assert_eq!(t, vec![0.0, 2.5]);
    }

    #[test]
    fn mixed_crs_writes_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let scans = [
            scan("a", 0, "EPSG:32631", 0.0, [0.0; 3]),
            scan("b", 1, "EPSG:32632", 0.0, [0.0; 3]),
        ];
        assert!(matches!(
            write_sequence_files(dir.path(), &scans, Durability::Fsync).unwrap(),
            SequenceFiles::MixedCrs(c) if c.len() == 2
        ));
        assert!(!dir.path().join("poses.txt").exists());
    }
}
