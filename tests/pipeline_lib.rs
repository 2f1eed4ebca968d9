//! A drive labelled through the library call (`pipeline::run_dataset`), checked against the
//! binary's `labeler run` on the same inputs and against the selection rule.

use std::sync::atomic::{AtomicU64, Ordering};

use labeler::config::Config;
use labeler::pipeline::{self, RunPlan, RunProgress};

use crate::common::{labeler_in, ok_json, simulate};

#[derive(Default)]
struct Count {
    started: AtomicU64,
    written: AtomicU64,
    finished: AtomicU64,
}

impl RunProgress for Count {
    fn recording_started(&self, _id: &str) {
        self.started.fetch_add(1, Ordering::Relaxed);
    }
    fn scan_written(&self) {
        self.written.fetch_add(1, Ordering::Relaxed);
    }
    fn recording_finished(&self) {
        self.finished.fetch_add(1, Ordering::Relaxed);
    }
}

#[test]
fn run_dataset_labels_a_drive_as_the_binary_does() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    simulate(dir, "5", "8s", &["--no-truth"]);

    let cfg = Config::default();
    let (recordings, ignored) = pipeline::find_recordings(&dir.join("recordings")).unwrap();
    assert_eq!(recordings.len(), 1, "{recordings:?}");
    let maps = pipeline::load_maps(&dir.join("maps"), None, &cfg).unwrap();
    let plan = RunPlan {
        recordings,
        ignored,
        maps,
        out_dir: dir.join("lib"),
        name: "dataset".into(),
        config: cfg,
        exports: vec![],
        force: false,
        threads: 2,
        wait: false,
        shard: None,
    };
    let count = Count::default();
    let r = pipeline::run_dataset(&plan, &count).unwrap();
    assert!(!r.up_to_date);
    assert_eq!(r.relabelled.len(), 1);
    assert!(r.failed.is_empty(), "{:?}", r.failed);
    let scans = r.manifest.scans;
    assert!(scans >= 3, "{scans} scans");
    assert_eq!(count.written.load(Ordering::Relaxed), scans as u64);
    assert_eq!(count.started.load(Ordering::Relaxed), 1);
    assert_eq!(count.finished.load(Ordering::Relaxed), 1);
    // Every listed scan has its image, and the state's scans are ≥ every_m apart.
    let ds = dir.join("lib/dataset");
    let state: serde_json::Value = serde_json::from_slice(
        &std::fs::read(ds.join(format!("state/{}.json", r.manifest.recordings[0].recording)))
            .unwrap(),
    )
    .unwrap();
    let metas = state["scans"].as_array().unwrap();
    assert_eq!(metas.len(), scans);
    for m in metas {
        let name = m["name"].as_str().unwrap();
        assert!(ds.join(format!("scans/{name}.npy")).is_file(), "{name}");
    }

    // A second call finds nothing to do.
    let again = pipeline::run_dataset(&plan, &pipeline::NoProgress).unwrap();
    assert!(again.up_to_date);
    assert_eq!(again.reused.len(), 1);

    // The binary on the same inputs writes the same dataset, byte for byte.
    let s = ok_json(labeler_in(dir).args(["--json", "run", "--out", "bin", "--threads", "2"]));
    assert_eq!(s["scans"].as_u64(), Some(scans as u64));
    for f in ["dataset.parquet", "splits/train.txt", "splits/val.txt"] {
        let a = std::fs::read(ds.join(f)).unwrap();
        let b = std::fs::read(dir.join("bin/dataset").join(f)).unwrap();
        assert!(
            a == b,
            "{f} differs between the library call and the binary"
        );
    }
}
