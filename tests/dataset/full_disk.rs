//! Labelling into a full filesystem: a size-limited tmpfs (mounted when the test runs as root;
//! otherwise it says why it skipped). The run ends with a `No space left` error naming the
//! file, the previous dataset is byte-identical, and the next run, with room again, resumes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use crate::common::{consistent_scans, labeler_in, ok_json, simulate};

const TMPFS_MIB: u64 = 96;

/// A tmpfs of `TMPFS_MIB` MiB mounted at a folder, unmounted when dropped.
struct Mount(PathBuf);

impl Mount {
    fn tmpfs(at: &Path) -> Result<Mount, String> {
        std::fs::create_dir_all(at).map_err(|e| e.to_string())?;
        let o = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={TMPFS_MIB}m"), "tmpfs"])
            .arg(at)
            .output()
            .map_err(|e| format!("cannot run mount: {e}"))?;
        if !o.status.success() {
            return Err(String::from_utf8_lossy(&o.stderr).trim().to_string());
        }
        Ok(Mount(at.to_path_buf()))
    }
}

impl Drop for Mount {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

fn is_root() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("Uid:"))
                .map(|l| l.split_whitespace().nth(1) == Some("0"))
        })
        .unwrap_or(false)
}

/// Every file under `dir` (relative path → bytes).
fn snapshot(dir: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let rel = p.strip_prefix(dir).unwrap().to_path_buf();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

#[test]
fn a_full_disk_names_the_file_keeps_the_dataset_and_resumes() {
    if !is_root() {
        eprintln!("skipped: mounting a size-limited tmpfs needs root");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let mount = match Mount::tmpfs(&dir.join("small")) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("skipped: cannot mount a tmpfs ({e})");
            return;
        }
    };
    simulate(dir, "9", "1.2s", &["--no-truth"]);
    let run = |every: &str| {
        let mut c = labeler_in(dir);
        c.args([
            "--json",
            "run",
            "--out",
            "small",
            "--threads",
            "1",
            "--every",
            every,
        ]);
        c
    };
    ok_json(&mut run("3m"));
    let ds = dir.join("small/dataset");
    let before = snapshot(&ds);
    let used: u64 = before.values().map(|b| b.len() as u64).sum();

    // Leave a third of the dataset's size free; relabelling with other settings needs more.
    let filler = dir.join("small/filler");
    let free = used / 3;
    let fill = (TMPFS_MIB << 20).saturating_sub(used + free);
    std::fs::write(&filler, vec![0u8; fill as usize]).unwrap();
    let o = run("2m").output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("No space left on device"), "{err}");
    assert!(
        err.contains(".staging-") && (err.contains(".npy") || err.contains(".png")),
        "the error names the file: {err}"
    );
    assert_eq!(err.matches("No space left").count(), 1, "{err}");
    assert!(
        !err.contains("I/O error:"),
        "the cause is printed as itself: {err}"
    );
    assert!(snapshot(&ds) == before, "the previous dataset changed");

    // Room again: the same command finishes in the staging folder the failed run tidied.
    std::fs::remove_file(&filler).unwrap();
    let s = ok_json(&mut run("2m"));
    assert_eq!(s["scans"].as_u64(), Some(consistent_scans(&ds) as u64));
    let left: Vec<_> = std::fs::read_dir(dir.join("small"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains("staging"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
    drop(mount);
}
