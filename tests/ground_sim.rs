//! Ground detection against simulator truth: a short roundabout drive with moving vehicles is
//! simulated, decoded with the project's decoder, segmented, and every decoded point matched to
//! its truth echo (laser + firing time). Also the truth reader and `labeler ground`.

use std::io::Cursor;

use labeler::ground::{segment_scan, GroundConfig, GroundMethod};
use labeler::sensor::velodyne::{DecodeConfig, RangeImage, Scan};
use labeler::sim::truth::{self, CLASS_OBSTACLE, CLASS_OTHER_GROUND, CLASS_ROAD};
use labeler::sim::{self, SimConfig};

use crate::common::{decode_all, labeler};

struct Drive {
    dir: tempfile::TempDir,
    scans: Vec<Scan>,
    truth: truth::TruthPoints,
    scan_rows: Vec<truth::ScanTruthRow>,
    summary: sim::DriveSummary,
    sensor_height_m: f32,
}

fn drive(duration_s: f64) -> Drive {
    let cfg = SimConfig::default();
    assert!(
        cfg.moving_vehicles > 0,
        "the acceptance scene has moving vehicles"
    );
    let world = sim::build_world("roundabout", 5, &cfg).unwrap();
    let (mut bag, mut points, mut scans) = (Cursor::new(Vec::new()), Vec::new(), Vec::new());
    let summary = sim::run_drive(
        &world,
        &cfg,
        5,
        duration_s,
        &mut bag,
        &mut points,
        &mut scans,
        &mut |_| {},
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let bag_path = dir.path().join("roundabout_s5.mcap");
    let points_path = dir.path().join("roundabout_s5.truth_points.parquet");
    let scans_path = dir.path().join("roundabout_s5.truth_scans.parquet");
    std::fs::write(&bag_path, bag.into_inner()).unwrap();
    std::fs::write(&points_path, &points).unwrap();
    std::fs::write(&scans_path, &scans).unwrap();
    let (_, decoded) = decode_all(&bag_path);
    Drive {
        truth: truth::read_points(&points_path).unwrap(),
        scan_rows: truth::read_scans(&scans_path).unwrap(),
        dir,
        scans: decoded,
        summary,
        sensor_height_m: cfg.lidar_xyz_m[2] as f32,
    }
}

#[derive(Default, Clone, Copy)]
struct Counts {
    n: u64,
    ground: u64,
}

fn frac(a: u64, b: u64) -> f64 {
    if b == 0 {
        f64::NAN
    } else {
        a as f64 / b as f64
    }
}

#[test]
fn ground_detection_meets_the_issue_targets_on_simulated_truth() {
    let d = drive(3.0);
    // Truth reader: every row, every rotation, scans contiguous and indexable.
    assert_eq!(d.truth.len() as u64, d.summary.points);
    assert_eq!(d.scan_rows.len() as u64, d.summary.scans);
    for row in &d.scan_rows {
        let rows = d.truth.scan(row.scan);
        assert_eq!(rows.len(), row.points as usize, "scan {}", row.scan);
        assert!(rows.iter().all(|p| p.scan == row.scan));
    }

    let paper = GroundConfig {
        sensor_ground_reference: false,
        face_foot_m: 0.0,
        ..GroundConfig::default()
    };
    eprintln!("-- paper's method (both deviations off):");
    let m = evaluate(&d, &paper);
    eprintln!("-- defaults (sensor-ground reference, face foot):");
    let m_default = evaluate(&d, &GroundConfig::default());
    // `labeler ground` on the same bag writes one .npy per complete rotation, holding the
    // library's per-point flags.
    let out = d.dir.path().join("flags");
    labeler()
        .args(["ground", "--sensor-height", "1.9"])
        .arg(d.dir.path().join("roundabout_s5.mcap"))
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    let columns = DecodeConfig::default().columns;
    let cfg = GroundConfig::default();
    let complete: Vec<&Scan> = d.scans.iter().filter(|s| s.complete).collect();
    assert_eq!(std::fs::read_dir(&out).unwrap().count(), complete.len());
    for scan in complete {
        let img = RangeImage::from_scan(scan, columns);
        let want = segment_scan(&cfg, scan, &img, 1.9).points;
        let path = out.join(format!("{:06}.npy", scan.index));
        let got = npy_u8(&std::fs::read(&path).unwrap(), want.len());
        assert!(got == want, "{}", path.display());
    }
    // The deviations exist because they help: neither metric may get worse.
    assert!(m_default.recall_road >= m.recall_road);
    assert!(m_default.precision >= m.precision);
    assert!(
        m_default.recall_road >= 0.98,
        "road recall {}",
        m_default.recall_road
    );
    assert!(
        m_default.precision >= 0.95,
        "precision {}",
        m_default.precision
    );
    // Patchwork++ with its published defaults holds the same targets.
    eprintln!("-- Patchwork++:");
    let pw = GroundConfig {
        method: GroundMethod::Patchwork,
        ..GroundConfig::default()
    };
    let m_pw = evaluate(&d, &pw);
    assert!(m_pw.recall_road >= 0.98, "road recall {}", m_pw.recall_road);
    assert!(m_pw.precision >= 0.95, "precision {}", m_pw.precision);
}

struct Metrics {
    precision: f64,
    recall_road: f64,
}

fn evaluate(d: &Drive, cfg: &GroundConfig) -> Metrics {
    let columns = DecodeConfig::default().columns;
    // [class][range band]; bands 0–10, 10–20, 20–40, ≥ 40 m.
    let mut by = [[Counts::default(); 4]; 3];
    let mut material = std::collections::BTreeMap::<u8, Counts>::new();
    let (mut matched, mut total) = (0u64, 0u64);
    let mut img = RangeImage::from_scan(&d.scans[0], columns);
    for scan in d.scans.iter().filter(|s| s.complete) {
        img.fill(scan, columns);
        let flags = segment_scan(cfg, scan, &img, d.sensor_height_m);
        assert_eq!(flags.points.len(), scan.points.len());
        let m = truth::match_points(&scan.points, &d.truth.points);
        for ((p, f), t) in scan.points.iter().zip(&flags.points).zip(&m) {
            total += 1;
            let Some(t) = t else { continue };
            matched += 1;
            let t = &d.truth.points[*t as usize];
            let band = match p.range_m {
                r if r < 10.0 => 0,
                r if r < 20.0 => 1,
                r if r < 40.0 => 2,
                _ => 3,
            };
            let c = &mut by[t.class.min(2) as usize][band];
            c.n += 1;
            c.ground += *f as u64;
            let c = material.entry(t.material).or_default();
            c.n += 1;
            c.ground += *f as u64;
        }
    }
    assert!(total > 100_000, "{total} decoded points in complete scans");
    // Every decoded point has its truth echo.
    assert_eq!(matched, total, "matched {matched} of {total}");

    let sum = |class: usize| {
        by[class].iter().fold(Counts::default(), |a, c| Counts {
            n: a.n + c.n,
            ground: a.ground + c.ground,
        })
    };
    let (road, other, obst) = (
        sum(CLASS_ROAD as usize),
        sum(CLASS_OTHER_GROUND as usize),
        sum(CLASS_OBSTACLE as usize),
    );
    let predicted = road.ground + other.ground + obst.ground;
    let precision = frac(road.ground + other.ground, predicted);
    let recall_road = frac(road.ground, road.n);
    let recall_other = frac(other.ground, other.n);
    eprintln!(
        "points {total}: road {} other-ground {} obstacle {}",
        road.n, other.n, obst.n
    );
    eprintln!(
        "precision {precision:.4}  recall road {recall_road:.4}  recall other ground {recall_other:.4}"
    );
    eprintln!(
        "truth ground classified non-ground: road {:.4}, other ground {:.4}",
        1.0 - recall_road,
        1.0 - recall_other
    );
    for (name, class) in [("road", 0), ("other", 1), ("obstacle", 2)] {
        let bands: Vec<String> = by[class]
            .iter()
            .zip(["<10", "10-20", "20-40", ">=40"])
            .map(|(c, b)| format!("{b} m: {}/{} ({:.4})", c.ground, c.n, frac(c.ground, c.n)))
            .collect();
        eprintln!("{name:>8} flagged ground by range: {}", bands.join(", "));
    }
    for (m, c) in &material {
        eprintln!(
            "material {m:>2}: {:>7} points, flagged ground {:.4}",
            c.n,
            frac(c.ground, c.n)
        );
    }
    Metrics {
        precision,
        recall_road,
    }
}

/// A closed-form scene as a 64-beam spinning sensor at 1.73 m (KITTI's height) would see it:
/// flat ground, and a 2 m high wall 12 m ahead spanning ±20° of azimuth.
fn kitti_scene() -> (Vec<[f32; 4]>, Vec<bool>, Vec<u16>) {
    let h = 1.73f32;
    let (mut pts, mut is_ground, mut ring) = (Vec::new(), Vec::new(), Vec::new());
    for b in 0..64 {
        let e = (2.0 - 26.8 * b as f32 / 63.0).to_radians();
        for a in 0..1000 {
            let az = (a as f32 * 0.36 - 180.0).to_radians();
            let (dx, dy) = (az.cos(), az.sin());
            let t = e.tan();
            let wall = az.abs() < 20f32.to_radians();
            // Wall plane x = 12: horizontal distance along this azimuth to it.
            let d_wall = 12.0 / dx;
            if wall && t * d_wall >= -h && t * d_wall <= 2.0 - h {
                pts.push([d_wall * dx, d_wall * dy, t * d_wall, 0.3]);
                is_ground.push(false);
                ring.push(b as u16);
                continue;
            }
            if t < 0.0 {
                let d = h / -t;
                if d < 80.0 && !(wall && d > d_wall) {
                    pts.push([d * dx, d * dy, -h, 0.2]);
                    is_ground.push(true);
                    ring.push(b as u16);
                }
            }
        }
    }
    (pts, is_ground, ring)
}

/// Ground points missed and high wall points flagged, of `flags` against the scene's truth.
fn scene_errors(pts: &[[f32; 4]], is_ground: &[bool], flags: &[u8]) -> (usize, usize, usize) {
    let (mut wrong_ground, mut wrong_wall, mut ground_n) = (0, 0, 0);
    for (i, (&f, &g)) in flags.iter().zip(is_ground).enumerate() {
        if g {
            ground_n += 1;
            wrong_ground += (f != 1) as usize;
        } else if pts[i][2] > -1.73 + 0.2 {
            wrong_wall += (f != 0) as usize;
        }
    }
    (wrong_ground, wrong_wall, ground_n)
}

/// The uint8 payload of a 1-D .npy file of `n` values.
fn npy_u8(bytes: &[u8], n: usize) -> Vec<u8> {
    // .npy v1: magic, version, header length (u16 LE), header, data.
    assert_eq!(&bytes[..6], b"\x93NUMPY");
    let hlen = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let header = String::from_utf8_lossy(&bytes[10..10 + hlen]).to_string();
    assert!(header.contains("'|u1'"), "{header}");
    assert!(header.contains(&format!("({n},)")), "{header}");
    let data = bytes[10 + hlen..].to_vec();
    assert_eq!(data.len(), n);
    data
}

#[test]
fn ground_command_uses_pcd_rings() {
    let dir = tempfile::tempdir().unwrap();
    let (pts, is_ground, ring) = kitti_scene();
    let cloud: Vec<labeler::dataset::pcd::PcdPoint> = pts
        .iter()
        .zip(&ring)
        .map(|(p, &r)| labeler::dataset::pcd::PcdPoint {
            x: p[0],
            y: p[1],
            z: p[2],
            intensity: 10.0,
            ring: r,
            time: 0.0,
        })
        .collect();
    let pcd = dir.path().join("scene.pcd");
    labeler::dataset::pcd::write_scan_pcd(&pcd, &cloud).unwrap();
    // Both methods: Patchwork++ (the default for clouds) and Chu's walk over the PCD's rings.
    for method in ["patchwork", "chu"] {
        let out = dir.path().join(format!("scene_{method}.npy"));
        labeler()
            .args(["ground", "--sensor-height", "1.73", "--cols", "1000"])
            .args(["--method", method])
            .arg(&pcd)
            .arg("--out")
            .arg(&out)
            .assert()
            .success();
        let flags = npy_u8(&std::fs::read(&out).unwrap(), pts.len());
        let (wrong_ground, wrong_wall, ground_n) = scene_errors(&pts, &is_ground, &flags);
        eprintln!(
            "pcd scene, {method}: {ground_n} ground, {wrong_ground} missed, {wrong_wall} wall \
             points flagged"
        );
        assert!(
            wrong_ground * 100 <= ground_n,
            "{method}: {wrong_ground} of {ground_n}"
        );
        assert_eq!(wrong_wall, 0, "{method}");
    }
}

#[test]
fn ground_command_flags_a_kitti_bin_in_input_order() {
    let dir = tempfile::tempdir().unwrap();
    let (pts, is_ground, _) = kitti_scene();
    let bin = dir.path().join("000000.bin");
    let bytes: Vec<u8> = pts
        .iter()
        .flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes()))
        .collect();
    std::fs::write(&bin, bytes).unwrap();
    let out = dir.path().join("000000.npy");
    let assert = labeler()
        .args([
            "ground",
            "--json",
            "--rows",
            "64",
            "--fov-up",
            "3",
            "--fov-down",
            "-25",
        ])
        .args(["--sensor-height", "1.73"])
        .arg(&bin)
        .arg("--out")
        .arg(&out)
        .assert()
        .success();
    let stdout = String::from_utf8(assert.get_output().stdout.clone()).unwrap();
    let v: serde_json::Value = serde_json::from_str(stdout.trim()).unwrap();
    assert_eq!(v["points"].as_u64(), Some(pts.len() as u64), "{stdout}");
    let flags = npy_u8(&std::fs::read(&out).unwrap(), pts.len());
    let (wrong_ground, wrong_wall, ground_n) = scene_errors(&pts, &is_ground, &flags);
    eprintln!(
        "kitti scene: {ground_n} ground, {wrong_ground} missed, {wrong_wall} wall points flagged"
    );
    assert!(
        wrong_ground * 100 <= ground_n,
        "{wrong_ground} of {ground_n} ground points missed"
    );
    assert_eq!(wrong_wall, 0);
    let frac = v["ground_fraction"].as_f64().unwrap();
    let expect = flags.iter().filter(|&&f| f == 1).count() as f64 / flags.len() as f64;
    assert!((frac - expect).abs() < 1e-9, "{frac} vs {expect}");
    // Chu's walk: the scene is stored laser by laser, so its rows come from the point order.
    let v = crate::common::ok_json(
        labeler()
            .args([
                "ground",
                "--json",
                "--method",
                "chu",
                "--sensor-height",
                "1.73",
            ])
            .arg(&bin)
            .arg("--out")
            .arg(&out),
    );
    assert_eq!(v["rows"], "point-order", "{v}");
    let flags = npy_u8(&std::fs::read(&out).unwrap(), pts.len());
    let (wrong_ground, wrong_wall, ground_n) = scene_errors(&pts, &is_ground, &flags);
    assert!(
        wrong_ground * 100 <= ground_n,
        "chu: {wrong_ground} of {ground_n} ground points missed"
    );
    assert_eq!(wrong_wall, 0, "chu");
}

#[test]
fn ground_command_rejects_a_truncated_bin() {
    let dir = tempfile::tempdir().unwrap();
    let bin = dir.path().join("bad.bin");
    std::fs::write(&bin, [0u8; 18]).unwrap();
    labeler()
        .arg("ground")
        .arg(&bin)
        .arg("--out")
        .arg(dir.path().join("bad.npy"))
        .assert()
        .code(1);
}
