//! Process-level checks of `labeler simulate`: exit codes and the files it writes.

use std::path::Path;

use crate::common::labeler;

#[test]
fn list_shows_every_town() {
    let out = labeler().args(["simulate", "--list"]).assert().success();
    let text = String::from_utf8(out.get_output().stdout.clone()).unwrap();
    for name in ["two_lane", "roundabout", "crossroads", "busway"] {
        assert!(text.contains(name), "{text}");
    }
}

#[test]
fn unknown_town_and_bad_values_are_usage_errors() {
    labeler()
        .args(["simulate", "--town", "atlantis"])
        .assert()
        .code(2);
    labeler()
        .args(["simulate", "--rpm", "5000"])
        .assert()
        .code(2);
    labeler()
        .args(["simulate", "--duration", "-3s"])
        .assert()
        .code(2);
}

/// `simulate --json` of a short busway drive (seed 3) into `out` and `maps` with `extra`
/// arguments; its summary.
fn simulate_busway(cfg: &Path, out: &Path, maps: &Path, extra: &[&str]) -> serde_json::Value {
    let run = labeler()
        .arg("--config")
        .arg(cfg)
        .args(["simulate", "--town", "busway", "--duration", "0.15s"])
        .args(["--seed", "3", "--json"])
        .args(extra)
        .arg("--out")
        .arg(out)
        .arg("--maps")
        .arg(maps)
        .assert()
        .success();
    serde_json::from_slice(&run.get_output().stdout).expect("--json prints one object")
}

#[test]
fn short_drive_writes_map_bag_dbc_and_truth() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("sim.toml");
    std::fs::write(&cfg, "[sim]\ncell_m = 0.4\n").unwrap();
    let (out, maps) = (dir.path().join("rec"), dir.path().join("maps"));
    let v = simulate_busway(&cfg, &out, &maps, &[]);
    let points = out.join("busway_s3.truth_points.parquet");
    assert_eq!(v["truth_points"].as_str(), points.to_str());
    for f in [
        "busway_s3.mcap",
        "busway_s3.dbc",
        "busway_s3.truth_points.parquet",
        "busway_s3.truth_scans.parquet",
    ] {
        assert!(std::fs::metadata(out.join(f)).unwrap().len() > 100, "{f}");
    }
    let osm = std::fs::read_to_string(maps.join("busway_s3.osm")).unwrap();
    assert!(osm.contains("v=\"bus_lane\""));
    // No temporary files left behind.
    assert!(std::fs::read_dir(&out).unwrap().all(|e| !e
        .unwrap()
        .file_name()
        .to_string_lossy()
        .starts_with('.')));
    // --no-truth writes no per-point truth, removes a stale one and names none.
    let v = simulate_busway(&cfg, &out, &maps, &["--no-truth"]);
    assert!(v["truth_points"].is_null(), "{v}");
    assert!(!points.exists());
    assert!(out.join("busway_s3.truth_scans.parquet").exists());
}
