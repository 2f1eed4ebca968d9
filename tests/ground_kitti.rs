//! Ground detection on real SemanticKITTI frames (Velodyne HDL-64E) with their labels, under the
//! Patchwork++ protocol; the scores are computed here from the labels and the flags that
//! `labeler ground` writes, independently of `ground::eval`, and compared with what
//! `labeler ground-eval` reports. Skipped with a printed reason when the real data are absent.

use std::path::{Path, PathBuf};

use labeler::ground::eval::parse_kitti_bin;
use labeler::ground::rings_from_order;

use crate::common::{labeler, ok_json, real};

const FRAMES: [&str; 2] = ["semkitti_seq00_000000", "semkitti_seq00_000001"];

fn frames() -> Option<PathBuf> {
    real("semantickitti/semkitti_seq00_000000.bin")
        .map(|p| p.parent().expect("folder").to_path_buf())
}

/// (tp, fp, fn) of flags against labels: ground = road 40, parking 44, sidewalk 48,
/// other-ground 49, lane-marking 60, terrain 72; unlabelled 0, outlier 1, vegetation 70 left out.
fn confusion(labels: &[u32], flags: &[u8]) -> (u64, u64, u64) {
    let (mut tp, mut fp, mut fn_) = (0, 0, 0);
    for (&l, &f) in labels.iter().zip(flags) {
        let class = l & 0xFFFF;
        if [0, 1, 70].contains(&class) {
            continue;
        }
        let truth = [40, 44, 48, 49, 60, 72].contains(&class);
        match (f == 1, truth) {
            (true, true) => tp += 1,
            (true, false) => fp += 1,
            (false, true) => fn_ += 1,
            _ => {}
        }
    }
    (tp, fp, fn_)
}

fn prf(tp: u64, fp: u64, fn_: u64) -> (f64, f64, f64) {
    let p = tp as f64 / (tp + fp) as f64;
    let r = tp as f64 / (tp + fn_) as f64;
    (p, r, 2.0 * p * r / (p + r))
}

fn labels_of(path: &Path) -> Vec<u32> {
    std::fs::read(path)
        .unwrap()
        .chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

fn npy_u8(path: &Path) -> Vec<u8> {
    let bytes = std::fs::read(path).unwrap();
    let hlen = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    bytes[10 + hlen..].to_vec()
}

/// Flags from `labeler ground` with `method` (None: the default for clouds).
fn ground_flags(bin: &Path, out: &Path, method: Option<&str>) -> (Vec<u8>, serde_json::Value) {
    let mut c = labeler();
    c.args(["ground", "--json", "--sensor-height", "1.73"])
        .arg(bin)
        .arg("--out")
        .arg(out);
    if let Some(m) = method {
        c.args(["--method", m]);
    }
    let v = ok_json(&mut c);
    (npy_u8(out), v)
}

#[test]
fn kitti_point_order_gives_the_64_lasers() {
    let Some(dir) = frames() else { return };
    for f in FRAMES {
        let (xyz, _) = parse_kitti_bin(&std::fs::read(dir.join(format!("{f}.bin"))).unwrap())
            .expect("KITTI frame");
        let rings = rings_from_order(&xyz).expect("laser-ordered");
        let n = *rings.iter().max().unwrap() as usize + 1;
        assert_eq!(n, 64, "{f}");
        // Each laser's points sit in a narrow elevation band that descends with the ring
        // (HDL-64E lasers are 1/3°–1/2° apart; medians per ring must strictly descend).
        let mut medians = Vec::new();
        for r in 0..n as u16 {
            let mut e: Vec<f32> = xyz
                .iter()
                .zip(&rings)
                .filter(|(_, &q)| q == r)
                .map(|(p, _)| p[2].atan2((p[0] * p[0] + p[1] * p[1]).sqrt()).to_degrees())
                .collect();
            e.sort_by(f32::total_cmp);
            medians.push(e[e.len() / 2]);
        }
        assert!(
            medians.windows(2).all(|w| w[0] > w[1]),
            "{f}: ring medians {medians:?}"
        );
    }
}

#[test]
fn both_methods_meet_the_targets_on_real_kitti_frames() {
    let Some(dir) = frames() else { return };
    let tmp = tempfile::tempdir().unwrap();
    let mut pooled = (0, 0, 0);
    for f in FRAMES {
        let bin = dir.join(format!("{f}.bin"));
        let labels = labels_of(&dir.join(format!("{f}.label")));
        // Default for clouds: Patchwork++.
        let (flags, v) = ground_flags(&bin, &tmp.path().join(format!("{f}.npy")), None);
        assert_eq!(v["method"], "patchwork");
        assert_eq!(flags.len(), labels.len());
        let c = confusion(&labels, &flags);
        pooled = (pooled.0 + c.0, pooled.1 + c.1, pooled.2 + c.2);
        let (p, r, f1) = prf(c.0, c.1, c.2);
        eprintln!("{f} patchwork: P {p:.4} R {r:.4} F1 {f1:.4}");
        assert!(f1 >= 0.95 && r >= 0.95, "{f} patchwork: F1 {f1} recall {r}");
        // The paper's method, rows from KITTI's point order.
        let (flags, v) = ground_flags(&bin, &tmp.path().join(format!("{f}_chu.npy")), Some("chu"));
        assert_eq!(v["method"], "chu");
        assert_eq!(v["rows"], "point-order");
        let (p, r, f1) = {
            let c = confusion(&labels, &flags);
            prf(c.0, c.1, c.2)
        };
        eprintln!("{f} chu: P {p:.4} R {r:.4} F1 {f1:.4}");
        assert!(f1 >= 0.93, "{f} chu: F1 {f1}");
    }
    let (p, r, f1) = prf(pooled.0, pooled.1, pooled.2);
    eprintln!("pooled patchwork: P {p:.4} R {r:.4} F1 {f1:.4}");
    assert!(f1 >= 0.96 && r >= 0.96, "pooled: F1 {f1} recall {r}");
}

#[test]
fn ground_eval_reports_what_the_flags_score() {
    let Some(dir) = frames() else { return };
    // Pairs layout: NAME.bin with NAME.label in one folder (links to the real frames), plus
    // an unlabelled .bin that is skipped and reported (exit 3).
    let tmp = tempfile::tempdir().unwrap();
    let pairs = tmp.path().join("pairs");
    std::fs::create_dir(&pairs).unwrap();
    for f in FRAMES {
        for ext in ["bin", "label"] {
            std::os::unix::fs::symlink(
                dir.join(format!("{f}.{ext}")),
                pairs.join(format!("{f}.{ext}")),
            )
            .unwrap();
        }
    }
    std::fs::write(pairs.join("zz_unlabelled.bin"), [0u8; 32]).unwrap();
    let out = tmp.path().join("report");
    let run = labeler()
        .args(["ground-eval", "--json", "--sensor-height", "1.73"])
        .arg(&pairs)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(
        run.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let v = crate::common::json_of(&run.stdout);
    assert_eq!(v["unlabelled"].as_array().unwrap().len(), 1);
    let frames = v["frames"].as_array().unwrap();
    assert_eq!(frames.len(), 4, "two frames × two methods");
    // Frame 0's Patchwork++ scores: the same flags as `labeler ground` (a first frame).
    let f0 = frames
        .iter()
        .find(|f| f["frame"] == FRAMES[0] && f["method"] == "patchwork")
        .unwrap();
    let labels = labels_of(&dir.join(format!("{}.label", FRAMES[0])));
    let (flags, _) = ground_flags(
        &dir.join(format!("{}.bin", FRAMES[0])),
        &tmp.path().join("f0.npy"),
        None,
    );
    let (tp, fp, fn_) = confusion(&labels, &flags);
    assert_eq!(f0["tp"].as_u64(), Some(tp));
    assert_eq!(f0["fp"].as_u64(), Some(fp));
    assert_eq!(f0["fn"].as_u64(), Some(fn_));
    let (p, r, f1) = prf(tp, fp, fn_);
    assert!((f0["precision"].as_f64().unwrap() - p).abs() < 1e-12);
    assert!((f0["recall"].as_f64().unwrap() - r).abs() < 1e-12);
    assert!((f0["f1"].as_f64().unwrap() - f1).abs() < 1e-12);
    // Range bands partition the scored points; classes count every point.
    let bands = f0["bands"].as_array().unwrap();
    let band_sum: u64 = bands
        .iter()
        .map(|b| b["tp"].as_u64().unwrap() + b["fn"].as_u64().unwrap())
        .sum();
    assert_eq!(band_sum, tp + fn_);
    let class_sum: u64 = f0["classes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["points"].as_u64().unwrap())
        .sum();
    assert_eq!(class_sum as usize, labels.len());
    // The CSV and JSON files are written; the CSV has a pooled row per method.
    let csv = std::fs::read_to_string(out.join("ground_eval.csv")).unwrap();
    assert!(csv.lines().any(|l| l.starts_with("pooled,patchwork,,,")));
    assert!(csv.lines().any(|l| l.starts_with("pooled,chu,,,")));
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("ground_eval.json")).unwrap()).unwrap();
    assert_eq!(json["pooled"].as_array().unwrap().len(), 2);
}

#[test]
fn ground_eval_names_a_label_file_that_does_not_match_its_cloud() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    std::fs::create_dir_all(d.join("velodyne")).unwrap();
    std::fs::create_dir_all(d.join("labels")).unwrap();
    // Two points, three labels.
    std::fs::write(d.join("velodyne/000000.bin"), [0u8; 32]).unwrap();
    std::fs::write(d.join("labels/000000.label"), [0u8; 12]).unwrap();
    let out = labeler().arg("ground-eval").arg(d).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("labels/000000.label") && err.contains("12 bytes for 2 points"),
        "{err}"
    );
    // A folder without frames is an error naming it, not an empty report.
    let empty = d.join("empty");
    std::fs::create_dir(&empty).unwrap();
    let out = labeler().arg("ground-eval").arg(&empty).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no SemanticKITTI frames"));
}
