//! One writer per dataset: a second `labeler run` into the same `--out` fails at once naming
//! the holder (or waits with `--wait`), and the committed dataset holds exactly its own files.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::Stdio;

use labeler::dataset::lock::{Access, DatasetLock};

use crate::common::{consistent_scans, labeler_in, simulate};

/// Staging and swap folders left beside the dataset.
fn leftovers(out: &Path) -> Vec<String> {
    std::fs::read_dir(out)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".staging") || n.ends_with(".old"))
        .collect()
}

#[test]
fn a_second_writer_fails_naming_the_holder_or_waits_for_it() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    simulate(dir, "9", "1.2s", &["--no-truth"]);
    std::fs::create_dir_all(dir.join("out")).unwrap();
    let held =
        DatasetLock::acquire(&dir.join("out/dataset"), Access::Write, false, &|_| {}).unwrap();

    let out = labeler_in(dir)
        .args(["run", "--every", "3m", "--threads", "1"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!("in use by pid {}", std::process::id())),
        "{err}"
    );
    assert!(
        err.contains("--wait") && err.contains(".dataset.lock"),
        "{err}"
    );
    assert!(!dir.join("out/dataset").exists());
    assert!(leftovers(&dir.join("out")).is_empty());
    // Readers are refused too while a writer holds it.
    std::fs::create_dir_all(dir.join("out/dataset")).unwrap();
    let out = labeler_in(dir)
        .args(["split", "out/dataset"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("in use by pid"));
    std::fs::remove_dir(dir.join("out/dataset")).unwrap();

    // With --wait it says whom it waits for, and runs once the holder lets go.
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_labeler"))
        .current_dir(dir)
        .args(["--json", "run", "--every", "3m", "--threads", "1", "--wait"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let line = lines
        .by_ref()
        .map(Result::unwrap)
        .find(|l| l.starts_with("waiting:"))
        .expect("a waiting run says so");
    // Keep reading, so the child never writes into a closed pipe.
    let rest = std::thread::spawn(move || lines.map(Result::unwrap).collect::<Vec<_>>());
    assert!(
        line.contains(&format!("pid {}", std::process::id())),
        "{line}"
    );
    drop(held);
    let done = child.wait_with_output().unwrap();
    let rest = rest.join().unwrap();
    assert!(done.status.success(), "{rest:?}");
    let summary = crate::common::json_of(&done.stdout);
    let scans = consistent_scans(&dir.join("out/dataset"));
    assert_eq!(summary["scans"].as_u64(), Some(scans as u64));
    assert!(leftovers(&dir.join("out")).is_empty());
}

#[test]
fn two_runs_at_once_commit_one_consistent_dataset() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    simulate(dir, "9", "1.2s", &["--no-truth"]);
    let start = |extra: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_labeler"))
            .current_dir(dir)
            .args(["--json", "run", "--every", "3m", "--threads", "1"])
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap()
    };

    // Without --wait: whichever loses the race is refused with the message (when the first
    // has already finished, the second finds the dataset up to date).
    let (a, b) = (start(&["--force"]), start(&["--force"]));
    let outs = [a.wait_with_output().unwrap(), b.wait_with_output().unwrap()];
    let mut ok = 0;
    for o in &outs {
        let err = String::from_utf8_lossy(&o.stderr);
        match o.status.code() {
            Some(0) => ok += 1,
            Some(1) => assert!(err.contains("is in use by pid"), "{err}"),
            c => panic!("exit {c:?}: {err}"),
        }
    }
    assert!(ok >= 1);
    let scans = consistent_scans(&dir.join("out/dataset"));
    assert!(leftovers(&dir.join("out")).is_empty());

    // With --wait both succeed, one after the other, into the same dataset.
    let (a, b) = (start(&["--force", "--wait"]), start(&["--force", "--wait"]));
    for o in [a.wait_with_output().unwrap(), b.wait_with_output().unwrap()] {
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        assert_eq!(
            crate::common::json_of(&o.stdout)["scans"].as_u64(),
            Some(scans as u64)
        );
    }
    assert_eq!(consistent_scans(&dir.join("out/dataset")), scans);
    assert!(leftovers(&dir.join("out")).is_empty());
}
