//! The simulator and the decoder agree: decoding a simulated bag with the project's decoder
//! (through the recording reader) returns the simulated ranges within the 4 mm quantisation
//! step, at the simulated azimuths and firing times, for every simulated echo.

use std::collections::HashMap;
use std::io::Cursor;

use arrow_array::cast::AsArray;
use arrow_array::types::{Int64Type, UInt8Type};
use labeler::sensor::velodyne::Point;
use labeler::sim::{self, lidar::VLP32C_LASERS_DEG, SimConfig};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

use crate::common::{column_f64, decode_all};

struct Truth {
    laser: u8,
    stamp_ns: i64,
    azimuth_deg: f64,
    range_noisy_m: f64,
}

#[test]
fn decoded_simulated_bag_matches_truth() {
    let cfg = SimConfig::default();
    let world = sim::build_world("roundabout", 3, &cfg).unwrap();
    let (mut bag, mut points, mut scans) = (Cursor::new(Vec::new()), Vec::new(), Vec::new());
    let summary = sim::run_drive(
        &world,
        &cfg,
        3,
        0.35,
        &mut bag,
        &mut points,
        &mut scans,
        &mut |_| {},
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let bag_path = dir.path().join("drive.mcap");
    std::fs::write(&bag_path, bag.into_inner()).unwrap();

    let (report, decoded) = decode_all(&bag_path);
    assert_eq!(report.model, "VLP-32C");
    assert_eq!(report.return_mode, "strongest");
    assert_eq!(report.packets, summary.packets);
    assert_eq!(report.lost(), 0, "{report:?}");
    assert_eq!(report.duplicate_packets + report.out_of_order_packets, 0);
    let rpm = report.rpm.unwrap();
    assert!((rpm - cfg.rpm).abs() < 0.01 * cfg.rpm, "rpm {rpm}");

    let truth_path = dir.path().join("points.parquet");
    std::fs::write(&truth_path, &points).unwrap();
    let reader =
        ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(&truth_path).unwrap())
            .unwrap()
            .build()
            .unwrap();
    let mut truth = Vec::new();
    for batch in reader {
        let b = batch.unwrap();
        let laser = b
            .column_by_name("laser")
            .unwrap()
            .as_primitive::<UInt8Type>()
            .clone();
        let stamp = b
            .column_by_name("stamp_ns")
            .unwrap()
            .as_primitive::<Int64Type>()
            .clone();
        let az = column_f64(&b, "azimuth_deg");
        let noisy = column_f64(&b, "range_noisy_m");
        for i in 0..b.num_rows() {
            truth.push(Truth {
                laser: laser.value(i),
                stamp_ns: stamp.value(i),
                azimuth_deg: az[i],
                range_noisy_m: noisy[i],
            });
        }
    }
    assert_eq!(truth.len() as u64, summary.points);

    // Decoded points by laser, in time order: each truth echo must have exactly one partner.
    let mut by_laser: HashMap<u8, Vec<Point>> = HashMap::new();
    for p in decoded.iter().flat_map(|s| s.points.iter()) {
        by_laser.entry(p.laser_id).or_default().push(*p);
    }
    for v in by_laser.values_mut() {
        v.sort_by_key(|p| p.stamp_ns);
    }
    let decoded_points: usize = by_laser.values().map(Vec::len).sum();
    assert_eq!(decoded_points, truth.len(), "decoded vs simulated echoes");

    let (mut worst_range, mut worst_az, mut worst_t) = (0.0f64, 0.0f64, 0i64);
    for t in &truth {
        let v = &by_laser[&t.laser];
        let i = v.partition_point(|p| p.stamp_ns < t.stamp_ns);
        let p = [i.checked_sub(1), Some(i)]
            .into_iter()
            .flatten()
            .filter_map(|j| v.get(j))
            .min_by_key(|p| (p.stamp_ns - t.stamp_ns).abs())
            .unwrap();
        // The packet carries whole µs past the hour, so stamps agree to within 1 µs.
        let dt = (p.stamp_ns - t.stamp_ns).abs();
        worst_t = worst_t.max(dt);
        // Half the 4 mm step, plus float32 rounding of the decoded range.
        let dr = (p.range_m as f64 - t.range_noisy_m).abs();
        worst_range = worst_range.max(dr);
        // Decoded azimuth is corrected by rot_correction; the truth is the rotor azimuth.
        let rot = VLP32C_LASERS_DEG[t.laser as usize].1;
        let da = ((p.azimuth_deg as f64 + rot - t.azimuth_deg + 540.0) % 360.0 - 180.0).abs();
        worst_az = worst_az.max(da);
    }
    eprintln!(
        "{} echoes: worst |Δrange| {worst_range:.5} m, |Δazimuth| {worst_az:.5}°, |Δt| {worst_t} ns",
        truth.len()
    );
    assert!(worst_t < 1_000, "firing time off by {worst_t} ns");
    assert!(worst_range <= 0.002 + 1e-4, "range off by {worst_range} m");
    // Block azimuths are written in 0.01° steps and interpolated from them.
    assert!(worst_az <= 0.011, "azimuth off by {worst_az}°");
}
