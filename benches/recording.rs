//! Recording input throughput: packets streamed per second from MCAP (zstd), db3 and pcap.
//! Real captures from the real-data folder ($LABELER_REAL_DATA) when present, plus a generated 100-scan bag, also
//! read as `labeler run` reads an indexed MCAP: the inputs pass over every chunk, then the
//! Velodyne pass chunk by chunk (skipping nothing here).

use std::hint::black_box;
use std::path::{Path, PathBuf};

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use labeler::recording::{self, SCAN_TYPE};

#[path = "../tests/common/recording.rs"]
mod common;

/// `$LABELER_REAL_DATA/velodyne/<name>`, else under `shared/data/real` above the crate.
fn real(name: &str) -> Option<PathBuf> {
    if let Some(d) = std::env::var_os("LABELER_REAL_DATA") {
        return Some(PathBuf::from(d).join("velodyne").join(name)).filter(|p| p.exists());
    }
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .ancestors()
        .skip(1)
        .map(|a| a.join("shared/data/real/velodyne").join(name))
        .find(|p| p.exists())
}

fn stream(path: &Path) -> u64 {
    let rec = recording::open(path).unwrap();
    let mut n = 0u64;
    for p in rec.lidar_packets(None).unwrap() {
        n += u64::from(black_box(p.unwrap()).data[100]);
    }
    n
}

fn two_passes(path: &Path) -> u64 {
    let rec = recording::open(path).unwrap();
    let kept = rec
        .messages_kept(&|_, ty| !recording::Recording::is_lidar_type(ty))
        .unwrap();
    assert!(kept.indexed, "the generated bag has a chunk index");
    let mut n = kept.messages.len() as u64;
    for p in rec.lidar_packets_skipping(None, &|_, _| false).unwrap() {
        n += u64::from(black_box(p.unwrap()).data[100]);
    }
    n
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("recording");
    let dir = tempfile::tempdir().unwrap();
    let msgs: Vec<(u64, Vec<u8>)> = (0..100)
        .map(|i| {
            (
                i * 100_000_000,
                common::cdr_le(&common::scan(151, i as u32, "velodyne")),
            )
        })
        .collect();
    let topics = [("/velodyne_packets", SCAN_TYPE, msgs)];
    let mcap = dir.path().join("gen.mcap");
    let db3 = dir.path().join("gen.db3");
    common::write_mcap(&mcap, &topics);
    common::write_db3(&db3, &topics);
    let mcap_path = mcap.clone();
    let mut cases = vec![
        ("generated_mcap_15100", mcap, 15_100),
        ("generated_db3_15100", db3, 15_100),
    ];
    for (name, file, n) in [
        ("nebula_mcap_603", "nebula_vlp16_dual.mcap", 603),
        ("nebula_db3_603", "nebula_vlp16_dual.db3", 603),
        ("vlp16_pcap_84", "vlp16_sample.pcap", 84),
    ] {
        match real(file) {
            Some(p) => cases.push((name, p, n)),
            None => eprintln!("skipped {name}: {file} not found (set LABELER_REAL_DATA)"),
        }
    }
    g.throughput(Throughput::Elements(15_100));
    g.bench_function("generated_mcap_15100_two_passes", |b| {
        b.iter(|| two_passes(&mcap_path))
    });
    for (name, path, packets) in cases {
        g.throughput(Throughput::Elements(packets));
        g.bench_function(name, |b| b.iter(|| stream(&path)));
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
