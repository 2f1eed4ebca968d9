//! End to end on real captures: recording input → decoder → scans, against the reference
//! decode of another driver (tier4/nebula) and the facts of the pcap samples.
//! Skipped with a printed reason when the real-data folder (`common::real`) is absent.

use std::collections::HashMap;
use std::path::Path;

use labeler::dataset::pcd::read_pcd;
use labeler::pipeline::{decode_recording, DecodeSummary};
use labeler::recording::RecordingConfig;
use labeler::sensor::velodyne::{DecodeConfig, Scan};

use crate::common::real;

fn decode_all(path: &Path, config: &DecodeConfig) -> (DecodeSummary, Vec<Scan>) {
    let mut scans = Vec::new();
    let summary = decode_recording(path, None, &RecordingConfig::default(), config, |s| {
        scans.push(s);
        Ok(())
    })
    .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    (summary, scans)
}

/// Fraction of `a` with a point of `b` within `tol_m` (voxel hash; exact, not approximate).
fn matched_fraction(a: &[[f32; 3]], b: &[[f32; 3]], tol_m: f32) -> f64 {
    let key = |p: &[f32; 3]| {
        (
            (p[0] / tol_m).floor() as i64,
            (p[1] / tol_m).floor() as i64,
            (p[2] / tol_m).floor() as i64,
        )
    };
    let mut grid: HashMap<(i64, i64, i64), Vec<[f32; 3]>> = HashMap::new();
    for p in b {
        grid.entry(key(p)).or_default().push(*p);
    }
    let hits = a
        .iter()
        .filter(|p| {
            let (i, j, k) = key(p);
            (-1..=1).any(|di| {
                (-1..=1).any(|dj| {
                    (-1..=1).any(|dk| {
                        grid.get(&(i + di, j + dj, k + dk)).is_some_and(|cell| {
                            cell.iter().any(|q| {
                                let d2 = (p[0] - q[0]).powi(2)
                                    + (p[1] - q[1]).powi(2)
                                    + (p[2] - q[2]).powi(2);
                                d2 <= tol_m * tol_m
                            })
                        })
                    })
                })
            })
        })
        .count();
    hits as f64 / a.len().max(1) as f64
}

fn check_against_nebula(bag: &str) {
    let (Some(bag), Some(pcd), Some(yaml)) = (
        real(bag),
        real("velodyne/nebula_vlp16_dual_reference.pcd"),
        real("calib/nebula_VLP16.yaml"),
    ) else {
        return;
    };
    // The settings nebula used for the reference (data README).
    let config = DecodeConfig {
        sensor: Some("VLP-16".into()),
        calibration: Some(yaml),
        min_range_m: 0.3,
        max_range_m: 300.0,
        cut_azimuth_deg: 0.0,
        ..DecodeConfig::default()
    };
    let (summary, scans) = decode_all(&bag, &config);
    assert_eq!(summary.model, "VLP-16");
    assert_eq!(summary.return_mode, "dual");
    assert_eq!(summary.packets, 603);
    assert_eq!(summary.lost(), 0, "{summary:?}");
    // The reference is the last full rotation of the bag.
    let last = scans
        .iter()
        .rev()
        .find(|s| s.complete)
        .expect("a complete rotation");
    let reference = read_pcd(&std::fs::read(pcd).unwrap()).unwrap();
    let (x, y, z) = (
        reference.column("x").unwrap(),
        reference.column("y").unwrap(),
        reference.column("z").unwrap(),
    );
    let theirs: Vec<[f32; 3]> = (0..reference.len())
        .map(|i| [x[i] as f32, y[i] as f32, z[i] as f32])
        .collect();
    let ours: Vec<[f32; 3]> = last.points.iter().map(|p| [p.x_m, p.y_m, p.z_m]).collect();
    let (n_ref, n) = (theirs.len() as f64, ours.len() as f64);
    assert!(
        (n - n_ref).abs() / n_ref <= 0.01,
        "{n} points decoded, nebula has {n_ref}"
    );
    let ref_in_ours = matched_fraction(&theirs, &ours, 0.02);
    let ours_in_ref = matched_fraction(&ours, &theirs, 0.02);

    // nebula (at the reference's commit) interpolates no azimuth in block 10 of a dual-return
    // VLP-16 packet (its azimuth_diff is 0 there), so the second firing sequence of the last
    // block pair sits 0.2° early in the reference. Those firings start 608.256 µs into the
    // packet; compare the rest strictly, and show the window is where the difference is.
    let mut tohs: Vec<u32> = labeler::recording::open(&bag)
        .unwrap()
        .lidar_packets(None)
        .unwrap()
        .map(|p| {
            labeler::sensor::velodyne::packet_info(&p.unwrap().data)
                .unwrap()
                .stamp_toh_us
        })
        .collect();
    tohs.sort_unstable();
    // Back onto the sensor clock (the bag's sensor is not synchronised: stamps are shifted).
    let offset_ns = last.clock.offset_ns();
    let in_window = |stamp_ns: i64| {
        let toh = (((stamp_ns - offset_ns) / 1000) % 3_600_000_000) as u32;
        let i = tohs.partition_point(|&t| t <= toh);
        let offset_us = toh - tohs[i.saturating_sub(1)];
        (608..664).contains(&offset_us)
    };
    let (window, rest): (Vec<_>, Vec<_>) = last.points.iter().partition(|p| in_window(p.stamp_ns));
    let xyz = |v: &[&labeler::sensor::velodyne::Point]| -> Vec<[f32; 3]> {
        v.iter().map(|p| [p.x_m, p.y_m, p.z_m]).collect()
    };
    let rest_in_ref = matched_fraction(&xyz(&rest), &theirs, 0.02);
    let window_in_ref = matched_fraction(&xyz(&window), &theirs, 0.02);
    eprintln!(
        "{}: {n} points vs nebula {n_ref}; nebula's within 2 cm of ours {ref_in_ours:.4}; \
         ours within 2 cm of nebula's {ours_in_ref:.4} (outside block pair 5's second \
         sequence {rest_in_ref:.4} of {}, inside {window_in_ref:.4} of {})",
        bag.display(),
        rest.len(),
        window.len()
    );
    assert!(ref_in_ours >= 0.99, "{ref_in_ours}");
    assert!(rest_in_ref >= 0.99, "{rest_in_ref}");
    assert!(ours_in_ref >= 0.97, "{ours_in_ref}");
    // The window is where the two decoders disagree, not a place where ours is wrong at random.
    assert!(
        window_in_ref < rest_in_ref - 0.1,
        "{window_in_ref} vs {rest_in_ref}"
    );
}

#[test]
fn nebula_mcap_matches_reference() {
    check_against_nebula("velodyne/nebula_vlp16_dual.mcap");
}

#[test]
fn nebula_db3_matches_reference() {
    check_against_nebula("velodyne/nebula_vlp16_dual.db3");
}

#[test]
fn mcap_and_db3_decode_identically() {
    let (Some(mcap), Some(db3)) = (
        real("velodyne/nebula_vlp16_dual.mcap"),
        real("velodyne/nebula_vlp16_dual.db3"),
    ) else {
        return;
    };
    let config = DecodeConfig::default();
    let (_, a) = decode_all(&mcap, &config);
    let (_, b) = decode_all(&db3, &config);
    assert_eq!(a, b);
}

fn check_pcap(rel: &str, model: &str, rpm_range: std::ops::Range<f64>) {
    let Some(path) = real(rel) else { return };
    let (summary, scans) = decode_all(&path, &DecodeConfig::default());
    assert_eq!(summary.model, model);
    assert_eq!(summary.return_mode, "strongest");
    assert_eq!(summary.dropped_packets, 0, "{summary:?}");
    assert_eq!(summary.gaps, 0);
    assert_eq!(summary.corrupt_packets + summary.bad_messages, 0);
    assert_eq!(summary.duplicate_packets + summary.out_of_order_packets, 0);
    let rpm = summary.rpm.unwrap();
    assert!(rpm_range.contains(&rpm), "rpm {rpm}");
    // A capture shorter than a rotation: partial scans only, flagged as such.
    assert!(scans.iter().all(|s| !s.complete));
    let points: usize = scans.iter().map(|s| s.points.len()).sum();
    assert_eq!(points as u64, summary.points);
    assert!(points > 0);
}

#[test]
fn vlp16_pcap_sample() {
    // 84 packets at 754/s, 600 RPM nominal.
    check_pcap("velodyne/vlp16_sample.pcap", "VLP-16", 590.0..610.0);
}

#[test]
fn hdl32e_pcap_sample() {
    // The azimuth advances 0.1975° per 46.08 µs firing: 714 RPM.
    check_pcap("velodyne/hdl32e_sample.pcap", "HDL-32E", 705.0..720.0);
}
