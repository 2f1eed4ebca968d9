//! End-to-end: a short simulated drive written as MCAP + Parquet, read back with independent
//! readers (mcap crate, cdr crate, parquet crate) and checked against the truth.

use std::collections::BTreeMap;

use labeler::sim::{self, SimConfig};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use serde::Deserialize;

use crate::common::recording::{Header, Scan};

#[derive(Deserialize)]
struct Fix {
    #[allow(dead_code)]
    header: Header,
    status: (i8, u16),
    latitude: f64,
    longitude: f64,
    #[allow(dead_code)]
    altitude: f64,
    position_covariance: [f64; 9],
    position_covariance_type: u8,
}

fn drive(seed: u64, duration_s: f64) -> (Vec<u8>, Vec<u8>, Vec<u8>, sim::DriveSummary) {
    let cfg = SimConfig {
        cell_m: 0.4,
        ..SimConfig::default()
    };
    let world = sim::build_world("roundabout", seed, &cfg).unwrap();
    let (mut b, mut p, mut s) = (std::io::Cursor::new(Vec::new()), Vec::new(), Vec::new());
    let sum = sim::run_drive(
        &world,
        &cfg,
        seed,
        duration_s,
        &mut b,
        &mut p,
        &mut s,
        &mut |_| {},
    )
    .unwrap();
    (b.into_inner(), p, s, sum)
}

#[test]
fn bag_packets_agree_with_truth_and_drive_is_deterministic() {
    let (bag, points, scans, sum) = drive(7, 0.25);
    assert_eq!(sum.scans, 2);
    // Topics and schemas as rosbag2 writes them.
    let mut counts: BTreeMap<String, usize> = BTreeMap::new();
    let mut packets: Vec<(i64, [u8; 1206])> = Vec::new();
    let mut fixes = 0;
    for m in mcap::MessageStream::new(&bag).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().unwrap();
        assert_eq!(schema.encoding, "ros2msg");
        assert_eq!(m.channel.message_encoding, "cdr");
        *counts.entry(m.channel.topic.clone()).or_default() += 1;
        match m.channel.topic.as_str() {
            "/velodyne_packets" => {
                assert_eq!(schema.name, "velodyne_msgs/msg/VelodyneScan");
                let text = std::str::from_utf8(&schema.data).unwrap();
                assert!(text.contains("MSG: velodyne_msgs/VelodynePacket\nbuiltin_interfaces/Time stamp\nuint8[1206] data"));
                let s: Scan = cdr::deserialize(&m.data).unwrap();
                for p in s.packets {
                    packets.push((
                        p.stamp.sec as i64 * 1_000_000_000 + p.stamp.nanosec as i64,
                        p.data,
                    ));
                }
            }
            "/gnss/fix" => {
                let f: Fix = cdr::deserialize(&m.data).unwrap();
                assert_eq!(f.position_covariance_type, 2);
                assert_eq!(f.status.1, 1);
                assert!((f.latitude - 48.7).abs() < 0.01 && (f.longitude - 2.2).abs() < 0.01);
                assert!(f.position_covariance[0] > 0.0 && f.position_covariance[1] == 0.0);
                fixes += 1;
            }
            _ => {}
        }
    }
    assert_eq!(counts["/tf_static"], 1);
    assert_eq!(counts["/velodyne_packets"], 2);
    assert!(
        fixes >= 2 && counts["/can/rx"] >= 20 && counts["/vehicle/twist"] >= 10,
        "{counts:?}"
    );

    // Every truth row is found in the packets: raw distance, block azimuth and firing time.
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("p.parquet");
    std::fs::write(&path, &points).unwrap();
    let reader = ParquetRecordBatchReaderBuilder::try_new(std::fs::File::open(&path).unwrap())
        .unwrap()
        .build()
        .unwrap();
    let (mut rows, mut classes) = (0, [0usize; 3]);
    let mut inten = [(0.0, 0.0); 2];
    let mut offsets = vec![0usize];
    for m in mcap::MessageStream::new(&bag).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/velodyne_packets" {
            let s: Scan = cdr::deserialize(&m.data).unwrap();
            let last = *offsets.last().unwrap();
            offsets.push(last + s.packets.len());
        }
    }
    for batch in reader {
        let b = batch.unwrap();
        use arrow_array::cast::AsArray;
        use arrow_array::types::*;
        use arrow_array::{Float32Array, Int64Array, UInt16Array, UInt32Array, UInt8Array};
        let col = |n: &str| b.column_by_name(n).unwrap().clone();
        let scan = col("scan");
        let scan = scan.as_primitive::<UInt32Type>();
        let packet = col("packet");
        let packet: &UInt32Array = packet.as_primitive::<UInt32Type>();
        let block = col("block");
        let block: &UInt8Array = block.as_primitive::<UInt8Type>();
        let laser = col("laser");
        let laser: &UInt8Array = laser.as_primitive::<UInt8Type>();
        let raw = col("distance_raw");
        let raw: &UInt16Array = raw.as_primitive::<UInt16Type>();
        let az = col("azimuth_block_cdeg");
        let az: &UInt16Array = az.as_primitive::<UInt16Type>();
        let stamp = col("stamp_ns");
        let stamp: &Int64Array = stamp.as_primitive::<Int64Type>();
        let noisy = col("range_noisy_m");
        let noisy: &Float32Array = noisy.as_primitive::<Float32Type>();
        let material = col("material");
        let material: &UInt8Array = material.as_primitive::<UInt8Type>();
        let intensity = col("intensity");
        let intensity: &UInt8Array = intensity.as_primitive::<UInt8Type>();
        for i in 0..b.num_rows() {
            let m = material.value(i) as usize;
            if m < 2 {
                inten[m].0 += intensity.value(i) as f64;
                inten[m].1 += 1.0;
            }
        }
        let class = col("class");
        let class: &UInt8Array = class.as_primitive::<UInt8Type>();
        for i in 0..b.num_rows() {
            let (pk_t, pk) = &packets[offsets[scan.value(i) as usize] + packet.value(i) as usize];
            let (bl, la) = (block.value(i) as usize, laser.value(i) as usize);
            let q = bl * 100 + 4 + 3 * la;
            assert_eq!(u16::from_le_bytes([pk[q], pk[q + 1]]), raw.value(i));
            assert_eq!(
                u16::from_le_bytes([pk[bl * 100 + 2], pk[bl * 100 + 3]]),
                az.value(i)
            );
            let t = pk_t + bl as i64 * 55_296 + (la / 2) as i64 * 2_304;
            assert_eq!(t, stamp.value(i));
            assert!((raw.value(i) as f64 * 0.004 - noisy.value(i) as f64).abs() <= 0.002 + 1e-4);
            let us = u32::from_le_bytes([pk[1200], pk[1201], pk[1202], pk[1203]]) as i64;
            assert_eq!(us, (pk_t % 3_600_000_000_000) / 1000);
            classes[class.value(i) as usize] += 1;
            rows += 1;
        }
    }
    assert_eq!(rows as u64, sum.points);
    assert!(
        classes.iter().all(|&c| c > 100),
        "road / other ground / obstacle counts {classes:?}"
    );
    assert!(!scans.is_empty());
    // Lane paint is brighter than asphalt.
    let (asphalt, paint) = (inten[0].0 / inten[0].1, inten[1].0 / inten[1].1);
    assert!(
        inten[1].1 > 50.0 && paint > 3.0 * asphalt,
        "paint {paint} asphalt {asphalt}"
    );

    let (bag2, points2, _, _) = drive(7, 0.25);
    assert!(
        bag == bag2 && points == points2,
        "same seed, different output"
    );
}

#[test]
fn lanelet2_map_nodes_project_back_to_local_coordinates() {
    let cfg = SimConfig::default();
    let world = sim::build_world("two_lane", 3, &cfg).unwrap();
    let mut out = Vec::new();
    sim::write_map(&world, &cfg, &mut out).unwrap();
    let text = String::from_utf8(out).unwrap();
    assert!(text.contains("<tag k=\"type\" v=\"lanelet\"/>"));
    let relations = text.matches("<relation ").count();
    assert_eq!(relations, world.town.lanelets.len());
    // Independent check of the projection: near the origin the local north offset equals the
    // meridian arc, Δφ · M with M = a(1 − e²)/(1 − e² sin²φ)^1.5.
    let (a, f) = (6_378_137.0f64, 1.0 / 298.257_223_563);
    let e2 = f * (2.0 - f);
    let phi = 48.7f64.to_radians();
    let m = a * (1.0 - e2) / (1.0 - e2 * phi.sin().powi(2)).powf(1.5);
    let n = a / (1.0 - e2 * phi.sin().powi(2)).sqrt();
    let mut checked = 0;
    for node in text.split("<node ").skip(1).take(200) {
        let attr = |k: &str| -> f64 {
            let s = node.split(&format!("{k}=\"")).nth(1).unwrap();
            s[..s.find('"').unwrap()].parse().unwrap()
        };
        let (lat, lon) = (attr("lat"), attr("lon"));
        let lx: f64 = node
            .split("local_x\" v=\"")
            .nth(1)
            .unwrap()
            .split('"')
            .next()
            .unwrap()
            .parse()
            .unwrap();
        let ly: f64 = node
            .split("local_y\" v=\"")
            .nth(1)
            .unwrap()
            .split('"')
            .next()
            .unwrap()
            .parse()
            .unwrap();
        let north = (lat - 48.7).to_radians() * m;
        let east = (lon - 2.2).to_radians() * n * phi.cos();
        // Within the town (< 300 m) the small-offset formulas agree to a few mm.
        assert!(
            (north - ly).abs() < 0.02 && (east - lx).abs() < 0.02,
            "{lat} {lon} vs {lx} {ly}"
        );
        checked += 1;
    }
    assert!(checked > 100);
}
