//! `--export foxglove`: the MCAP of a labelled drive read back with the `mcap` crate and its
//! messages decoded with Foxglove's published protobuf schemas (the `foxglove` crate's types),
//! against the dataset's own files.

use std::collections::BTreeMap;

use foxglove::messages::{Grid, LocationFix, PointCloud, SceneUpdate};
use foxglove::Decode;

use crate::common::{labeler_in, ok_json, simulate};

#[test]
fn foxglove_export_holds_every_labelled_scan_with_published_schemas() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    simulate(dir, "6", "2s", &[]);
    let run =
        ok_json(labeler_in(dir).args(["--json", "run", "--every", "3m", "--export", "foxglove"]));
    let scans = run["scans"].as_u64().unwrap() as usize;
    assert!(scans >= 2, "{scans} scans");
    let ds = dir.join("out/dataset");
    let path = ds.join("foxglove/roundabout_s6.mcap");
    let bytes = std::fs::read(&path).unwrap();
    // Schemas and encodings per topic, and message counts.
    let mut by_topic: BTreeMap<String, Vec<Vec<u8>>> = BTreeMap::new();
    let mut schema_of = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let s = m.channel.schema.as_ref().unwrap();
        schema_of.insert(
            m.channel.topic.clone(),
            (
                s.name.clone(),
                s.encoding.clone(),
                m.channel.message_encoding.clone(),
            ),
        );
        by_topic
            .entry(m.channel.topic.clone())
            .or_default()
            .push(m.data.to_vec());
    }
    let want = [
        ("/labels", "foxglove.PointCloud", scans),
        ("/ground_truth_grid", "foxglove.Grid", scans),
        ("/gnss", "foxglove.LocationFix", scans),
        ("/tf", "foxglove.FrameTransform", scans),
        ("/map/road_edges", "foxglove.SceneUpdate", 1),
    ];
    for (topic, schema, n) in want {
        let (name, enc, msg_enc) = &schema_of[topic];
        assert_eq!(name, schema, "{topic}");
        assert_eq!(enc, "protobuf", "{topic}");
        assert_eq!(msg_enc, "protobuf", "{topic}");
        assert_eq!(by_topic[topic].len(), n, "{topic}");
    }
    // The first labelled scan's cloud: every point of the scan (count from its state), soft
    // labels in [0, 1].
    let state: serde_json::Value =
        serde_json::from_slice(&std::fs::read(ds.join("state/roundabout_s6.json")).unwrap())
            .unwrap();
    let first = &state["scans"][0];
    let clouds: Vec<PointCloud> = by_topic["/labels"]
        .iter()
        .map(|b| PointCloud::decode(b.as_slice()).unwrap())
        .collect();
    let stamp = first["stamp_ns"].as_i64().unwrap();
    let cloud = clouds
        .iter()
        .find(|c| {
            let t = c.timestamp.unwrap();
            t.sec() as i64 * 1_000_000_000 + t.nsec() as i64 == stamp
        })
        .expect("a cloud at the first scan's stamp");
    assert_eq!(cloud.frame_id, "lidar");
    assert_eq!(cloud.point_stride, 28);
    let names: Vec<&str> = cloud.fields.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(
        names,
        ["x", "y", "z", "intensity", "p_road", "ground", "ignore"]
    );
    assert_eq!(
        cloud.data.len() / 28,
        first["points"].as_u64().unwrap() as usize
    );
    let f = |k: usize, field: usize| {
        let o = k * 28 + 4 * field;
        f32::from_le_bytes(cloud.data[o..o + 4].try_into().unwrap())
    };
    let n = cloud.data.len() / 28;
    assert!(
        (0..n).all(|k| (0.0..=1.0).contains(&f(k, 4))),
        "p_road in [0, 1]"
    );
    assert!((0..n).any(|k| f(k, 4) > 0.9), "some road points");
    // Ground-truth grid: the dataset's grids/NAME.npy, re-laid out (x along columns).
    let name = first["name"].as_str().unwrap();
    let npy = std::fs::read(ds.join(format!("grids/{name}.npy"))).unwrap();
    let hlen = u16::from_le_bytes([npy[8], npy[9]]) as usize;
    let cells = &npy[10 + hlen..];
    let grid = by_topic["/ground_truth_grid"]
        .iter()
        .map(|b| Grid::decode(b.as_slice()).unwrap())
        .find(|g| g.timestamp == cloud.timestamp)
        .unwrap();
    let (nx, ny) = (
        grid.column_count as usize,
        grid.data.len() / grid.column_count as usize,
    );
    assert_eq!((nx, ny), (400, 250));
    for (r, c) in [(0, 0), (10, 200), (399, 249), (123, 45)] {
        assert_eq!(
            grid.data[(ny - 1 - c) * nx + (nx - 1 - r)],
            cells[r * 250 + c],
            "cell ({r}, {c})"
        );
    }
    // GNSS fix inside the simulated town (48.7° N, 2.2° E) with a diagonal covariance.
    let fix = LocationFix::decode(by_topic["/gnss"][0].as_slice()).unwrap();
    assert!((fix.latitude - 48.7).abs() < 0.01 && (fix.longitude - 2.2).abs() < 0.01);
    assert!(fix.position_covariance[0] > 0.0 && fix.position_covariance[1] == 0.0);
    let edges = SceneUpdate::decode(by_topic["/map/road_edges"][0].as_slice()).unwrap();
    assert!(!edges.entities[0].lines.is_empty());
    // The file is indexed with the recording (a rerun keeps it).
    let files = first["files"].as_array().unwrap();
    assert!(files.iter().any(|f| f == "foxglove/roundabout_s6.mcap"));
    let out = labeler_in(dir)
        .args(["run", "--every", "3m", "--export", "foxglove"])
        .output()
        .unwrap();
    assert!(out.status.success());
    assert_eq!(std::fs::read(&path).unwrap(), bytes, "kept as it was");
}
