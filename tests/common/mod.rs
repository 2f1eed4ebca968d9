//! Helpers shared by the integration-test modules: real captures, the `labeler` binary and its
//! JSON summaries, map features, Parquet columns. `recording` builds small recordings (also
//! used by tests/recording_memory.rs and benches/recording.rs); `traffic` is simulator truth
//! for the road-grid tests.

pub mod recording;
pub mod traffic;

use std::path::{Path, PathBuf};

use arrow_array::types::Float64Type;
use arrow_array::RecordBatch;
use assert_cmd::Command;
use labeler::map::{Class, MetricFeature, MetricShape};
use serde_json::Value;

/// The real-data folder: `$LABELER_REAL_DATA`, else `shared/data/real` in the first folder
/// above the crate root that has one (the layout of the development workspace and of CI).
pub fn real_data_dir() -> Option<PathBuf> {
    if let Some(d) = std::env::var_os("LABELER_REAL_DATA") {
        return Some(PathBuf::from(d));
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .ancestors()
        .skip(1)
        .map(|a| a.join("shared/data/real"))
        .find(|p| p.is_dir())
}

/// `<real data>/<rel>`, or None (with the reason printed) when the real captures are absent.
pub fn real(rel: &str) -> Option<PathBuf> {
    let found = real_data_dir().map(|d| d.join(rel)).filter(|p| p.exists());
    if found.is_none() {
        eprintln!(
            "skipped: {rel} not found in the real-data folder (set LABELER_REAL_DATA; {})",
            match real_data_dir() {
                Some(d) => format!("looked in {}", d.display()),
                None => "no shared/data/real above the crate either".to_string(),
            }
        );
    }
    found
}

/// The `labeler` binary of this package.
pub fn labeler() -> Command {
    Command::cargo_bin("labeler").unwrap()
}

/// The `labeler` binary run in `dir` (never the test process's current directory, which is
/// shared by every test thread).
pub fn labeler_in(dir: &Path) -> Command {
    let mut c = labeler();
    c.current_dir(dir);
    c
}

/// `labeler simulate` of the roundabout town into `dir`: recordings/ and maps/.
pub fn simulate(dir: &Path, seed: &str, duration: &str, extra: &[&str]) {
    let mut c = labeler_in(dir);
    c.args([
        "simulate",
        "--town",
        "roundabout",
        "--seed",
        seed,
        "--duration",
        duration,
        "--out",
        "recordings",
        "--maps",
        "maps",
    ])
    .args(extra);
    c.assert().success();
}

/// The last line of a command's stdout (its JSON summary), parsed.
pub fn json_of(out: &[u8]) -> Value {
    let text = String::from_utf8_lossy(out);
    let line = text.lines().last().unwrap_or_default();
    serde_json::from_str(line).unwrap_or_else(|e| panic!("not JSON ({e}): {text}"))
}

/// Runs `c`, asserts it succeeded (showing its stderr if not) and returns its JSON summary.
pub fn ok_json(c: &mut Command) -> Value {
    let out = c.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    json_of(&out.stdout)
}

/// Scans of a committed dataset, after checking that scans/, dataset.parquet, the manifest
/// and the splits agree on them (no file of another run under a final name).
pub fn consistent_scans(ds: &Path) -> usize {
    use parquet::file::reader::FileReader;
    let files = std::fs::read_dir(ds.join("scans")).unwrap().count();
    let parquet = std::fs::File::open(ds.join("dataset.parquet")).unwrap();
    let rows = parquet::file::reader::SerializedFileReader::new(parquet)
        .unwrap()
        .metadata()
        .file_metadata()
        .num_rows() as usize;
    let manifest: serde_json::Value =
        serde_json::from_slice(&std::fs::read(ds.join("manifest.json")).unwrap()).unwrap();
    let split_lines = ["train", "val", "buffer"]
        .iter()
        .map(|s| {
            std::fs::read_to_string(ds.join(format!("splits/{s}.txt")))
                .unwrap()
                .lines()
                .count()
        })
        .sum::<usize>();
    assert_eq!(files, rows, "{}: scan files vs Parquet rows", ds.display());
    assert_eq!(manifest["scans"].as_u64(), Some(rows as u64));
    assert_eq!(split_lines, rows);
    assert!(rows > 0);
    rows
}

/// A lanelet map feature from its left and right bounds.
pub fn lanelet(
    id: impl Into<String>,
    class: Class,
    left: Vec<[f64; 2]>,
    right: Vec<[f64; 2]>,
) -> MetricFeature {
    MetricFeature {
        id: id.into(),
        class,
        shape: MetricShape::Lanelet { left, right },
    }
}

/// Every rotation of a recording, decoded with the default settings, and the summary.
pub fn decode_all(
    path: &Path,
) -> (
    labeler::pipeline::DecodeSummary,
    Vec<labeler::sensor::velodyne::Scan>,
) {
    let mut scans = Vec::new();
    let summary = labeler::pipeline::decode_recording(
        path,
        None,
        &labeler::recording::RecordingConfig::default(),
        &labeler::sensor::velodyne::DecodeConfig::default(),
        |s| {
            scans.push(s);
            Ok(())
        },
    )
    .unwrap();
    (summary, scans)
}

/// 40 random quadrilateral lanelets over [-80, 100]² m (2–15 m sides, ends skewed by up to
/// 1 m), every `dont_care_every`-th one do-not-care, the rest road.
pub fn random_quads(rng: &mut impl rand::Rng, dont_care_every: usize) -> Vec<MetricFeature> {
    (0..40)
        .map(|k| {
            let (x, y) = (
                rng.random_range(-80.0..100.0),
                rng.random_range(-80.0..100.0),
            );
            let (w, h) = (rng.random_range(2.0..15.0), rng.random_range(2.0..15.0));
            let left = vec![[x, y + h], [x + w, y + h + rng.random_range(-1.0..1.0)]];
            let right = vec![[x, y], [x + w, y + rng.random_range(-1.0..1.0)]];
            let class = if k % dont_care_every == 0 {
                Class::DontCare
            } else {
                Class::Road
            };
            lanelet(format!("quad {k}"), class, left, right)
        })
        .collect()
}

/// A numeric Parquet/Arrow column as f64 (through the truth reader's converter).
pub fn column_f64(b: &RecordBatch, name: &str) -> Vec<f64> {
    let c = b.column_by_name(name).unwrap();
    labeler::sim::truth::column_as::<Float64Type>(c.as_ref())
        .unwrap_or_else(|| panic!("column {name} is {}, not numeric", c.data_type()))
        .values()
        .to_vec()
}

/// Every file under `dir` (relative path → bytes), without the lock/staging siblings.
pub fn tree(dir: &Path) -> std::collections::BTreeMap<String, Vec<u8>> {
    fn walk(root: &Path, d: &Path, out: &mut std::collections::BTreeMap<String, Vec<u8>>) {
        for e in std::fs::read_dir(d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                let rel = p.strip_prefix(root).unwrap().display().to_string();
                out.insert(rel, std::fs::read(&p).unwrap());
            }
        }
    }
    let mut out = std::collections::BTreeMap::new();
    walk(dir, dir, &mut out);
    out
}

/// Differences between two dataset trees, by file (none when equal).
pub fn diff(
    a: &std::collections::BTreeMap<String, Vec<u8>>,
    b: &std::collections::BTreeMap<String, Vec<u8>>,
) -> Vec<String> {
    let mut d = Vec::new();
    for k in a.keys().chain(b.keys()) {
        if a.get(k) != b.get(k) && !d.contains(k) {
            d.push(k.clone());
        }
    }
    d
}

/// A dataset Parquet file's rows by scan name (each column's value as Arrow data).
pub type RowsByName = std::collections::BTreeMap<String, Vec<arrow_array::ArrayRef>>;

/// Every row of a dataset Parquet file by scan name, and the footer's key-value metadata:
/// what two files hold, whatever their row order and groups.
pub fn parquet_rows(path: &Path) -> (RowsByName, Vec<(String, Option<String>)>) {
    use arrow_array::Array;
    let f = std::fs::File::open(path).unwrap();
    let b = parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder::try_new(f).unwrap();
    let kv = b
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .map(|v| v.iter().map(|k| (k.key.clone(), k.value.clone())).collect())
        .unwrap_or_default();
    let mut rows = std::collections::BTreeMap::new();
    for batch in b.build().unwrap() {
        let batch = batch.unwrap();
        let names = batch
            .column_by_name("name")
            .unwrap()
            .as_any()
            .downcast_ref::<arrow_array::StringArray>()
            .unwrap()
            .clone();
        for r in 0..batch.num_rows() {
            let cols = batch.columns().iter().map(|c| c.slice(r, 1)).collect();
            rows.insert(names.value(r).to_string(), cols);
        }
    }
    (rows, kv)
}

/// `merged` (a `labeler merge` output) holds what `whole` (an unsharded run) holds: every file
/// byte for byte but `dataset.parquet`, whose rows (every column) and footer are the same, in
/// the order of the merged parts' row groups.
pub fn assert_merged_equals(whole: &Path, merged: &Path) {
    let d = diff(&tree(whole), &tree(merged));
    assert!(
        d.is_empty() || d == ["dataset.parquet"],
        "{} differs from {}: {d:?}",
        merged.display(),
        whole.display()
    );
    let (a, kv_a) = parquet_rows(&whole.join("dataset.parquet"));
    let (b, kv_b) = parquet_rows(&merged.join("dataset.parquet"));
    assert_eq!(kv_a, kv_b);
    assert_eq!(a.keys().collect::<Vec<_>>(), b.keys().collect::<Vec<_>>());
    for (name, cols) in &a {
        for (c, (x, y)) in cols.iter().zip(&b[name]).enumerate() {
            assert_eq!(x.to_data(), y.to_data(), "{name}, column {c}");
        }
    }
}

/// Label a short simulated drive in `dir` for the classifier tests: `run --every EVERY` without
/// previews, grids or bird's-eye views and with no split buffer (a 50 m buffer would leave a
/// short drive no training scan), then `split --tile 10m --val 0.3` (validation from several
/// places, spatially apart from training). Returns the run's and the split's JSON.
pub fn label_short_drive(dir: &Path, every: &str) -> (Value, Value) {
    std::fs::write(
        dir.join("labeler.toml"),
        "[dataset]\npreviews = false\ngrids = false\nbirdseye = false\n\n[split]\nbuffer_m = 0.0\n",
    )
    .unwrap();
    let run = ok_json(labeler_in(dir).args(["--json", "run", "--every", every]));
    let split = ok_json(labeler_in(dir).args([
        "--json",
        "split",
        "out/dataset",
        "--tile",
        "10m",
        "--val",
        "0.3",
    ]));
    (run, split)
}
