//! The whole-run speed paths give the answers of the plain ones: the row-coherent exact
//! ground-truth grid against one map query per cell, and the parallel indexed MCAP pass over
//! the small topics against the message stream.

use std::collections::BTreeMap;

use labeler::grid::{self, GridConfig, Pose};
use labeler::map::{Class, RoadMap};
use labeler::recording::{self, Recording};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::common::recording::write_metadata;
use crate::common::{lanelet, random_quads};

/// Random quads (some do-not-care, overlapping the road ones) and a long road, as in the map
/// geometry tests.
fn random_map(seed: u64) -> RoadMap {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut feats = vec![lanelet(
        "long road",
        Class::Road,
        vec![[-90.0, 3.5], [40.0, 10.0], [110.0, 3.5]],
        vec![[-90.0, 0.0], [40.0, 6.5], [110.0, 0.0]],
    )];
    feats.extend(random_quads(&mut rng, 4));
    RoadMap::build(&feats).unwrap()
}

#[test]
fn class_line_equals_a_query_per_point() {
    let map = random_map(5);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut classes = BTreeMap::new();
    for line in 0..400 {
        let p0 = [
            rng.random_range(-120.0..130.0),
            rng.random_range(-120.0..130.0),
        ];
        let a: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        // Grid-like 0.2 m steps, also tiny and long ones; one line in 50 stands still.
        let step_m = match line % 50 {
            0 => 0.0,
            1..=9 => rng.random_range(0.001..0.05),
            10..=19 => rng.random_range(1.0..6.0),
            _ => 0.2,
        };
        let step = [step_m * a.cos(), step_m * a.sin()];
        let n = rng.random_range(1..400);
        let mut out = vec![7u8; n];
        map.class_line(p0, step, &mut out);
        for (k, &c) in out.iter().enumerate() {
            let kf = k as f64;
            let p = [p0[0] + kf * step[0], p0[1] + kf * step[1]];
            let want = map.query(p).class as u8;
            assert_eq!(c, want, "line {line}, point {k} at {p:?}");
            *classes.entry(c).or_insert(0u64) += 1;
        }
    }
    // The lines cross every class, so the skipping is exercised at each kind of boundary.
    for c in [Class::Road, Class::NotRoad, Class::DontCare] {
        assert!(
            classes.get(&(c as u8)).copied().unwrap_or(0) > 300,
            "{classes:?}"
        );
    }
    // Non-finite points are not road, as for a query.
    let mut out = [7u8; 3];
    map.class_line([f64::NAN, 0.0], [0.2, 0.0], &mut out);
    assert_eq!(out, [Class::NotRoad as u8; 3]);
}

#[test]
fn ground_truth_map_equals_the_per_cell_grid() {
    let map = random_map(11);
    let spec = GridConfig::default().spec();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..6 {
        let pose = Pose {
            east_m: rng.random_range(-60.0..80.0),
            north_m: rng.random_range(-60.0..80.0),
            yaw_rad: rng.random_range(-3.2..3.2),
        };
        let fast = grid::ground_truth_map(&spec, &pose, &map);
        let slow = grid::ground_truth(&spec, &pose, |p| map.query(p).class);
        assert_eq!(fast.len(), spec.rows * spec.cols);
        let diff = fast.iter().zip(&slow).filter(|(a, b)| a != b).count();
        assert_eq!(diff, 0, "{diff} cells differ at {pose:?}");
    }
}

const LIDAR: &str = "velodyne_msgs/msg/VelodyneScan";

/// An MCAP bag of three topics (one of Velodyne type), many small zstd chunks.
fn write_bag(path: &std::path::Path, options: mcap::WriteOptions) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = options
        .profile("ros2")
        .compression(Some(mcap::Compression::Zstd))
        .chunk_size(Some(4096))
        .create(file)
        .unwrap();
    let topics = [
        ("/velodyne_packets", LIDAR),
        ("/gnss/fix", "sensor_msgs/msg/NavSatFix"),
        ("/can", "can_msgs/msg/Frame"),
    ];
    let mut ids = Vec::new();
    for (topic, ty) in topics {
        let sid = w.add_schema(ty, "ros2msg", b"").unwrap();
        ids.push(w.add_channel(sid, topic, "cdr", &BTreeMap::new()).unwrap());
    }
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for k in 0..3000u32 {
        let c = if k % 3 == 0 {
            0
        } else {
            rng.random_range(1..3)
        };
        let len = if c == 0 { 900 } else { rng.random_range(4..60) };
        let data: Vec<u8> = (0..len).map(|_| rng.random()).collect();
        let header = mcap::records::MessageHeader {
            channel_id: ids[c],
            sequence: k,
            log_time: 1_700_000_000_000_000_000 + k as u64 * 1_000_000,
            publish_time: 0,
        };
        w.write_to_known_channel(&header, &data).unwrap();
    }
    w.finish().unwrap();
}

type Seen = Vec<(String, String, i64, u64, Vec<u8>)>;

fn streamed_without_lidar(rec: &Recording) -> Seen {
    rec.messages(None)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| &*m.msg_type != LIDAR)
        .map(|m| {
            (
                m.topic.to_string(),
                m.msg_type.to_string(),
                m.log_time_ns,
                m.msg_index,
                m.data.to_vec(),
            )
        })
        .collect()
}

fn kept_without_lidar(rec: &Recording) -> (Seen, bool) {
    let kept = rec
        .messages_kept(&|_, ty| !Recording::is_lidar_type(ty))
        .unwrap();
    let seen = kept
        .messages
        .into_iter()
        .map(|m| m.unwrap())
        .map(|m| {
            (
                m.topic.to_string(),
                m.msg_type.to_string(),
                m.log_time_ns,
                m.msg_index,
                m.data.to_vec(),
            )
        })
        .collect();
    (seen, kept.indexed)
}

#[test]
fn indexed_small_topic_pass_equals_the_stream() {
    let tmp = tempfile::tempdir().unwrap();
    // With a summary (chunk index: parallel path) and without (stream fallback).
    for (name, indexed, options) in [
        ("indexed.mcap", true, mcap::WriteOptions::new()),
        (
            "no_summary.mcap",
            false,
            mcap::WriteOptions::new()
                .emit_summary_records(false)
                .emit_chunk_indexes(false)
                .emit_statistics(false),
        ),
    ] {
        let path = tmp.path().join(name);
        write_bag(&path, options);
        let rec = recording::open(&path).unwrap();
        let want = streamed_without_lidar(&rec);
        let (got, was_indexed) = kept_without_lidar(&rec);
        assert_eq!(was_indexed, indexed, "{name}");
        // 2000 small messages; indexes count the Velodyne ones in between.
        assert_eq!(want.len(), 2000, "{name}");
        assert!(want.iter().any(|m| m.3 > 2000), "{name}");
        assert_eq!(got, want, "{name}");
    }
    // A split bag: each indexed part is read from its index, the other streamed, with the
    // stream's message indexes running on across parts.
    for (name, parts, indexed) in [
        (
            "split_mixed",
            vec!["indexed.mcap", "no_summary.mcap", "indexed.mcap"],
            false,
        ),
        ("split_indexed", vec!["indexed.mcap", "indexed.mcap"], true),
    ] {
        let folder = tmp.path().join(name);
        std::fs::create_dir_all(&folder).unwrap();
        let mut files = Vec::new();
        for (k, part) in parts.iter().enumerate() {
            let file = format!("{name}_{k}.mcap");
            std::fs::copy(tmp.path().join(part), folder.join(&file)).unwrap();
            files.push(file);
        }
        let names: Vec<&str> = files.iter().map(String::as_str).collect();
        write_metadata(&folder, "mcap", &names);
        let rec = recording::open(&folder).unwrap();
        let want = streamed_without_lidar(&rec);
        let (got, was_indexed) = kept_without_lidar(&rec);
        assert_eq!(was_indexed, indexed, "{name}");
        assert_eq!(want.len(), 2000 * parts.len(), "{name}");
        assert!(
            want.iter().any(|m| m.3 > 3000 * (parts.len() as u64 - 1)),
            "{name}"
        );
        assert_eq!(got, want, "{name}");
    }
}
