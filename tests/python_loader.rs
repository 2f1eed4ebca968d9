//! The PyTorch loader (`python/labeler_dataset.py`) read against a fresh dataset's own `.npy`
//! files and split lists by `python/test_labeler_dataset.py`. Skipped, with the reason printed,
//! when python3 with numpy and pyarrow is not available (`.ci/run` installs them).

use std::process::Command;

use crate::common::{labeler_in, ok_json, simulate};

#[test]
fn the_python_loader_reads_what_run_wrote() {
    let probe = Command::new("python3")
        .args(["-c", "import numpy, pyarrow"])
        .output();
    match probe {
        Ok(o) if o.status.success() => {}
        Ok(o) => {
            eprintln!(
                "skipped: python3 lacks numpy or pyarrow: {}",
                String::from_utf8_lossy(&o.stderr)
                    .lines()
                    .last()
                    .unwrap_or("")
            );
            return;
        }
        Err(e) => {
            eprintln!("skipped: no python3 ({e})");
            return;
        }
    }
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    simulate(dir, "4", "2s", &[]);
    ok_json(labeler_in(dir).args(["--json", "run", "--every", "3m"]));
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/python/test_labeler_dataset.py"
    );
    let out = Command::new("python3")
        .arg(script)
        .arg(dir.join("out/dataset"))
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("{text}");
    assert!(out.status.success(), "{text}");
    assert!(text.contains("scans match their .npy files"), "{text}");
}
