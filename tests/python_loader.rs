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
    let text = python_ok(&[script.as_ref(), dir.join("out/dataset").as_os_str()]);
    assert!(text.contains("scans match their .npy files"), "{text}");
}

/// Runs python3 with `args`, asserts it succeeded and returns its stdout and stderr (printed).
fn python_ok(args: &[&std::ffi::OsStr]) -> String {
    let out = Command::new("python3").args(args).output().unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    eprintln!("{text}");
    assert!(out.status.success(), "{text}");
    text
}

/// The partitioned layout (`[writers] parquet_layout = "partitioned"`): `pyarrow.dataset` and
/// `polars.scan_parquet` read the folder of parts as one table holding the rows of the
/// single-file layout, and the loader reads it like the single file.
#[test]
fn pyarrow_and_polars_read_the_partitioned_layout() {
    let probe = Command::new("python3")
        .args(["-c", "import numpy, pyarrow"])
        .output();
    if !probe.is_ok_and(|o| o.status.success()) {
        eprintln!("skipped: python3 with numpy and pyarrow is not available");
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    simulate(dir, "4", "2s", &[]);
    // Two recordings, so there are two parts.
    let rec = dir.join("recordings");
    for ext in ["mcap", "dbc"] {
        std::fs::copy(
            rec.join(format!("roundabout_s4.{ext}")),
            rec.join(format!("second.{ext}")),
        )
        .unwrap();
    }
    ok_json(labeler_in(dir).args(["--json", "run", "--every", "3m", "--name", "single"]));
    std::fs::write(
        dir.join("partitioned.toml"),
        "[writers]\nparquet_layout = \"partitioned\"\n",
    )
    .unwrap();
    ok_json(labeler_in(dir).args([
        "--json",
        "--config",
        "partitioned.toml",
        "run",
        "--every",
        "3m",
        "--name",
        "parts",
    ]));
    let parts = dir.join("out/parts");
    assert!(!parts.join("dataset.parquet").exists());
    let names: Vec<String> = std::fs::read_dir(parts.join("dataset"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert_eq!(names.len(), 2, "{names:?}");
    let check = r#"
import sys
import pyarrow.dataset as pds
import pyarrow.parquet as pq
parts, single = sys.argv[1], sys.argv[2]
cols = ["name", "recording", "split", "stamp_ns", "east_m"]
t = pds.dataset(parts + "/dataset", format="parquet").to_table(columns=cols).sort_by("name")
s = pq.read_table(single + "/dataset.parquet", columns=cols).sort_by("name")
assert t.equals(s), (t, s)
assert set(t["recording"].to_pylist()) == {"roundabout_s4", "second"}
print(f"pyarrow.dataset: {t.num_rows} rows as in dataset.parquet")
try:
    import polars as pl
except ImportError:
    print("polars: skipped (not installed)")
    sys.exit(0)
p = pl.scan_parquet(parts + "/dataset/*.parquet").select(cols).collect().sort("name")
assert p["name"].to_list() == t["name"].to_pylist()
assert p["split"].to_list() == t["split"].to_pylist()
print(f"polars.scan_parquet: {p.height} rows as in dataset.parquet")
"#;
    let single = dir.join("out/single");
    let text = python_ok(&[
        "-c".as_ref(),
        check.as_ref(),
        parts.as_os_str(),
        single.as_os_str(),
    ]);
    assert!(text.contains("pyarrow.dataset:"), "{text}");
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/python/test_labeler_dataset.py"
    );
    python_ok(&[script.as_ref(), parts.as_os_str()]);
}
