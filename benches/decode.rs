//! Decode throughput: synthetic VLP-32C packets (single return, ~603 RPM) → scans → range
//! images, on one core. Real time: a VLP-32C delivers ~1507 packets/s, ~0.58 M points/s.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use labeler::sensor::velodyne::testing::Synth;
use labeler::sensor::velodyne::{
    Calibration, DecodeConfig, Model, RangeImage, ReturnMode, ScanAssembler,
};

/// Two seconds of packets (≈20 rotations), ranges 1–60 m, about 3 % no-returns.
fn input() -> (Vec<(i64, [u8; 1206])>, f64) {
    let synth = Synth {
        model: Model::Vlp32c,
        mode: ReturnMode::Strongest,
        step_cdeg: 20,
        start_az_cdeg: 0,
        start_toh_us: 1e9,
    };
    let n = 3014u64;
    let packets = (0..n)
        .map(|k| {
            let p = synth.packet(k, |f, ch| {
                let h = (k as usize * 7919 + f * 104_729 + ch * 1_299_709) % 15_000;
                let d = if h.is_multiple_of(33) {
                    0
                } else {
                    250 + h as u16
                };
                [(d, (h % 255) as u8), (0, 0)]
            });
            (
                1_700_000_000_000_000_000 + (synth.packet_toh_us(k) * 1000.0) as i64,
                p,
            )
        })
        .collect();
    (packets, n as f64 * synth.packet_period_us() * 1e-6)
}

/// Packets → scans only (no range image): the decoder and assembler stage alone.
fn decode_scans(
    packets: &[(i64, [u8; 1206])],
    config: &DecodeConfig,
    calib: &Calibration,
) -> usize {
    let mut asm = ScanAssembler::new(config, Model::Vlp32c, false, calib).unwrap();
    let mut points = 0;
    for (stamp, p) in packets {
        for s in asm.push(*stamp, p).unwrap() {
            points += std::hint::black_box(s).points.len();
        }
    }
    for s in asm.finish() {
        points += std::hint::black_box(s).points.len();
    }
    points
}

fn decode_all(packets: &[(i64, [u8; 1206])], config: &DecodeConfig, calib: &Calibration) -> usize {
    let mut asm = ScanAssembler::new(config, Model::Vlp32c, false, calib).unwrap();
    let mut points = 0;
    // One image reused across scans, as a writer loop would.
    let mut img: Option<RangeImage> = None;
    let mut image = |s: labeler::sensor::velodyne::Scan| {
        match &mut img {
            Some(i) => i.fill(&s, config.columns),
            None => img = Some(RangeImage::from_scan(&s, config.columns)),
        }
        points += s.points.len();
        std::hint::black_box(&img);
    };
    for (stamp, p) in packets {
        for s in asm.push(*stamp, p).unwrap() {
            image(s);
        }
    }
    for s in asm.finish() {
        image(s);
    }
    points
}

fn bench(c: &mut Criterion) {
    let (packets, real_s) = input();
    let config = DecodeConfig::default();
    let calib = Calibration::builtin(Model::Vlp32c);
    let points = decode_all(&packets, &config, &calib);
    eprintln!(
        "input: {} packets, {points} points, {real_s:.3} s of sensor time = {:.3} M points/s real time",
        packets.len(),
        points as f64 / real_s / 1e6
    );
    let mut g = c.benchmark_group("decode");
    g.throughput(Throughput::Elements(points as u64));
    g.bench_function("vlp32c_packets_to_scans", |b| {
        b.iter(|| decode_scans(std::hint::black_box(&packets), &config, &calib))
    });
    g.bench_function("vlp32c_packets_to_range_images", |b| {
        b.iter(|| decode_all(std::hint::black_box(&packets), &config, &calib))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
