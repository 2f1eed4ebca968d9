//! Writer throughput on full-size 32 × 1800 × 12 labelled scans (~53 k points each): Parquet
//! (8 scans per iteration, one row group), .npy, SemanticKITTI, LAS 1.4 and the PNG preview.
//! Throughput is raw image bytes (2.76 MB per scan); scans/s = 1 / time per scan.
//!
//! `cargo bench --bench writers -- --warm-up-time 1 --measurement-time 3`
//!
//! First figures (2-core dev VM shared with other builds, load average 2.5): Parquet 15.8 /
//! 18.9 / 47 ms per scan at zstd 1 / 3 / 9 (0.535 / 0.527 / 0.502 MB per scan), npy 3.6 ms,
//! SemanticKITTI 4.0 ms, LAS 11.7 ms (4.5 M points/s), PNG preview 8.0 ms.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use labeler::dataset::kitti::write_kitti;
use labeler::dataset::labelled::testing::example_scan;
use labeler::dataset::labelled::{LabelledScan, LABELLED_CHANNELS};
use labeler::dataset::las::write_las;
use labeler::dataset::npy::write_f32;
use labeler::dataset::parquet::{DatasetWriter, ParquetOptions};
use labeler::dataset::preview::{write_preview, PreviewOptions};

const ROWS: usize = 32;
const COLS: usize = 1800;
const SCANS: usize = 8;

fn bench(c: &mut Criterion) {
    let scans: Vec<LabelledScan> = (0..SCANS as u64)
        .map(|i| example_scan(ROWS, COLS, i))
        .collect();
    let raw_bytes = (ROWS * COLS * LABELLED_CHANNELS.len() * 4) as u64;
    let channels: Vec<String> = LABELLED_CHANNELS.iter().map(|s| s.to_string()).collect();
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();

    let mut g = c.benchmark_group("writers");
    g.sample_size(10);
    g.throughput(Throughput::Bytes(raw_bytes * SCANS as u64));
    for level in [1, 3, 9] {
        g.bench_function(format!("parquet_8_scans_zstd{level}"), |b| {
            let opt = ParquetOptions {
                row_group_scans: 8,
                zstd_level: level,
                ..Default::default()
            };
            b.iter(|| {
                let path = d.join(format!("dataset_zstd{level}.parquet"));
                let mut w = DatasetWriter::with_options(&path, ROWS, COLS, &channels, opt).unwrap();
                for s in &scans {
                    w.write(s).unwrap();
                }
                black_box(w.finish().unwrap())
            })
        });
    }
    g.throughput(Throughput::Bytes(raw_bytes));
    g.bench_function("npy_1_scan", |b| {
        let s = &scans[0];
        b.iter(|| write_f32(&d.join("s.npy"), &[ROWS, COLS, 12], &s.image).unwrap())
    });
    g.bench_function("kitti_1_scan", |b| {
        b.iter(|| black_box(write_kitti(&d.join("kitti"), &scans[0]).unwrap()))
    });
    g.bench_function("las_1_scan", |b| {
        b.iter(|| black_box(write_las(&d.join("s.las"), &[&scans[0]]).unwrap()))
    });
    g.bench_function("preview_1_scan", |b| {
        b.iter(|| {
            black_box(
                write_preview(&d.join("s.png"), &scans[0], PreviewOptions::default()).unwrap(),
            )
        })
    });
    g.finish();
    for level in [1, 3, 9] {
        let path = d.join(format!("dataset_zstd{level}.parquet"));
        let size = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
        eprintln!(
            "dataset.parquet zstd {level}: {SCANS} scans, {size} bytes ({:.3} MB/scan, raw {:.2} MB/scan)",
            size as f64 / SCANS as f64 / 1e6,
            raw_bytes as f64 / 1e6
        );
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
