//! Ground segmentation throughput, one thread, both methods (Chu et al. 2017 and Patchwork++,
//! default config): on the range image of one decoded rotation of a simulated roundabout drive
//! (VLP-32C, 32 × 1800 = 57,600 cells), and on a real 124,668-point HDL-64E frame (SemanticKITTI
//! sequence 00 frame 0, from `$LABELER_REAL_DATA` or a `shared/data/real` above the crate; skipped with a
//! printed reason when absent).

use std::io::Cursor;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use labeler::ground::eval::{parse_kitti_bin, segment_cloud, CloudOptions};
use labeler::ground::{
    segment, segment_scan, segment_scan_with, GroundConfig, Method, PatchworkState, SphericalParams,
};
use labeler::pipeline::decode_recording;
use labeler::recording::RecordingConfig;
use labeler::sensor::velodyne::{DecodeConfig, RangeImage, Scan, CHANNELS};
use labeler::sim::{self, SimConfig};

/// One complete rotation and its range image.
fn input() -> (Scan, RangeImage) {
    let cfg = SimConfig::default();
    let world = sim::build_world("roundabout", 5, &cfg).expect("town");
    let (mut bag, mut pts, mut scans) = (Cursor::new(Vec::new()), Vec::new(), Vec::new());
    sim::run_drive(
        &world,
        &cfg,
        5,
        0.35,
        &mut bag,
        &mut pts,
        &mut scans,
        &mut |_| {},
    )
    .expect("drive");
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("bench.mcap");
    std::fs::write(&path, bag.into_inner()).expect("write bag");
    let mut decoded = Vec::new();
    decode_recording(
        &path,
        None,
        &RecordingConfig::default(),
        &DecodeConfig::default(),
        |s| {
            decoded.push(s);
            Ok(())
        },
    )
    .expect("decode");
    let scan = decoded
        .into_iter()
        .find(|s| s.complete)
        .expect("a complete rotation");
    let img = RangeImage::from_scan(&scan, DecodeConfig::default().columns);
    (scan, img)
}

fn bench(c: &mut Criterion) {
    let (scan, img) = input();
    let nc = CHANNELS.len();
    let xyz: Vec<[f32; 3]> = img
        .data
        .chunks_exact(nc)
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    let valid: Vec<bool> = img.data.chunks_exact(nc).map(|p| p[7] > 0.5).collect();
    let cfg = GroundConfig::default();
    let mut out = Vec::new();
    let mut g = c.benchmark_group("ground");
    g.throughput(Throughput::Elements(scan.points.len() as u64));
    g.bench_function("segment_32x1800", |b| {
        b.iter(|| {
            segment(&cfg, img.rows, img.cols, &xyz, &valid, 1.9, &mut out);
            std::hint::black_box(&out);
        })
    });
    g.bench_function("segment_scan_with_point_flags", |b| {
        b.iter(|| std::hint::black_box(segment_scan(&cfg, &scan, &img, 1.9)))
    });
    g.bench_function("patchwork_scan_32x1800", |b| {
        let mut state = PatchworkState::new(&cfg.patchwork);
        b.iter(|| {
            std::hint::black_box(segment_scan_with(
                &cfg,
                Method::Patchwork,
                &scan,
                &img,
                1.9,
                &mut state,
            ))
        })
    });
    g.finish();

    let Some((xyz, remission)) = kitti_frame() else {
        return;
    };
    let opts = CloudOptions {
        sensor: None,
        cols: 2048,
        spherical: SphericalParams {
            rows: 64,
            fov_up_deg: 3.0,
            fov_down_deg: -25.0,
        },
        sensor_height_m: 1.73,
    };
    let mut g = c.benchmark_group("ground_hdl64e");
    g.throughput(Throughput::Elements(xyz.len() as u64));
    for method in [Method::Chu, Method::Patchwork] {
        let mut state = PatchworkState::new(&cfg.patchwork);
        g.bench_function(method.name(), |b| {
            b.iter(|| {
                std::hint::black_box(segment_cloud(
                    &cfg,
                    method,
                    &xyz,
                    Some(&remission),
                    None,
                    &opts,
                    &mut state,
                ))
            })
        });
    }
    g.finish();
}

/// The real HDL-64E frame, or None with the reason printed.
fn kitti_frame() -> Option<(Vec<[f32; 3]>, Vec<f32>)> {
    let dir = std::env::var_os("LABELER_REAL_DATA")
        .map(std::path::PathBuf::from)
        .or_else(|| {
            std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .ancestors()
                .skip(1)
                .map(|a| a.join("shared/data/real"))
                .find(|p| p.is_dir())
        })
        .unwrap_or_default();
    let path = dir.join("semantickitti/semkitti_seq00_000000.bin");
    match std::fs::read(&path) {
        Ok(bytes) => Some(parse_kitti_bin(&bytes).expect("KITTI frame")),
        Err(e) => {
            eprintln!("skipping the HDL-64E benches: {}: {e}", path.display());
            None
        }
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
