//! `labeler run --shard I/N` + `labeler merge` against an unsharded `labeler run` of the same
//! inputs: the same scans, names, rows, splits, statistics, manifest and SemanticKITTI / LAS
//! exports, file by file (`dataset.parquet`: the same rows, whose order follows the parts),
//! with a recording cut into time windows across shards; reruns of finished shards do
//! nothing; a missing shard is named.

use std::path::Path;

use serde_json::Value;

use crate::common::{assert_merged_equals, consistent_scans, labeler_in, ok_json, simulate};

fn run(dir: &Path, name: &str, shard: Option<&str>) -> Value {
    let mut c = labeler_in(dir);
    c.args([
        "--json", "run", "--every", "10m", "--out", "out", "--name", name,
    ]);
    c.args(["--window", "3s", "--threads", "2", "--export", "kitti,las"]);
    if let Some(s) = shard {
        c.args(["--shard", s]);
    }
    ok_json(&mut c)
}

#[test]
fn merged_shards_equal_the_unsharded_run() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    simulate(dir, "5", "9s", &["--no-truth"]);
    // A second recording: the same bytes under another name (scan names differ).
    let rec = dir.join("recordings");
    let bag = std::fs::read_dir(&rec)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .find(|p| p.extension().is_some_and(|e| e == "mcap"))
        .unwrap();
    std::fs::copy(&bag, rec.join("zz_copy.mcap")).unwrap();
    std::fs::copy(bag.with_extension("dbc"), rec.join("zz_copy.dbc")).unwrap();
    // Small tiles so the split has several; the buffer is on (default).
    std::fs::write(
        dir.join("labeler.toml"),
        "[split]\ntile_m = 40.0\nval_fraction = 0.3\n\n[dataset]\npreviews = false\nbirdseye = false\n",
    )
    .unwrap();

    let whole = run(dir, "whole", None);
    let whole_dir = dir.join("out/whole");
    let n = consistent_scans(&whole_dir);
    assert!(n >= 4, "{n} scans");
    assert_eq!(whole["scans"].as_u64(), Some(n as u64));
    // The default 50 m buffer: no validation scan within 50 m of a training scan.
    let m: Value =
        serde_json::from_slice(&std::fs::read(whole_dir.join("manifest.json")).unwrap()).unwrap();
    let sp = &m["split"];
    assert_eq!(sp["buffer_m"].as_f64(), Some(50.0));
    let count = |k: &str| sp[k].as_u64().unwrap();
    assert_eq!(
        count("train_scans") + count("val_scans") + count("buffer_scans"),
        n as u64
    );
    if let Some(d) = sp["min_train_val_distance_m"].as_f64() {
        assert!(d >= 50.0, "{sp}");
    }

    for count in [1u32, 2, 3] {
        let mut parts = Vec::new();
        let mut units = 0;
        for i in 1..=count {
            let spec = format!("{i}/{count}");
            let s = run(dir, "ds", Some(&spec));
            assert_eq!(s["shard"].as_str(), Some(spec.as_str()), "{s}");
            let name = format!("ds-shard-{i}-of-{count}");
            let m: Value = serde_json::from_slice(
                &std::fs::read(dir.join("out").join(&name).join("manifest.json")).unwrap(),
            )
            .unwrap();
            let plan = m["shard"]["plan"].as_array().unwrap();
            // 9 s in 3 s windows: each recording in 3 windows.
            assert_eq!(plan.len(), 6, "{plan:?}");
            assert!(plan
                .iter()
                .any(|u| u.as_str().unwrap().ends_with("~w003of003")));
            units += m["shard"]["units"].as_array().unwrap().len();
            parts.push(format!("out/{name}"));
        }
        assert_eq!(units, 6, "N = {count}: every unit in exactly one shard");
        if count == 2 {
            // A finished shard rerun does nothing.
            let again = run(dir, "ds", Some("2/2"));
            assert_eq!(again["up_to_date"], Value::Bool(true), "{again}");
        }

        let out = format!("merged{count}");
        let mut c = labeler_in(dir);
        c.args(["--json", "merge"])
            .args(&parts)
            .args(["--out", &format!("out/{out}")]);
        let m = ok_json(&mut c);
        assert_eq!(m["scans"].as_u64(), Some(n as u64), "{m}");
        assert_merged_equals(&whole_dir, &dir.join("out").join(&out));
    }

    // A missing shard is named, and nothing is written.
    let out = labeler_in(dir)
        .args([
            "merge",
            "out/ds-shard-1-of-3",
            "out/ds-shard-3-of-3",
            "--out",
            "out/bad",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("shard 2/3 not given"), "{err}");
    assert!(!dir.join("out/bad").exists());
    // Parts of different runs do not merge.
    let out = labeler_in(dir)
        .args([
            "merge",
            "out/ds-shard-1-of-2",
            "out/ds-shard-2-of-3",
            "--out",
            "out/bad",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("shard count"), "{err}");
}
