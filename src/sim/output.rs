//! Writers of the simulator's files: Lanelet2 OSM, DBC, truth Parquet, ROS 2 MCAP bag.
//! Each takes a writer, not a path; the CLI makes them atomic.

use std::collections::BTreeMap;
use std::io::{Seek, Write};
use std::sync::Arc;

use arrow_array::RecordBatch;
use arrow_array::{
    ArrayRef, BooleanArray, Float32Array, Float64Array, Int64Array, UInt16Array, UInt32Array,
    UInt8Array,
};
use arrow_schema::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, Encoding, ZstdLevel};
use parquet::file::properties::WriterProperties;
use parquet::schema::types::ColumnPath;

use super::drive::ScanOut;
use super::town::{LaneKind, Town};
use super::SimError;

/// Local metric frame ↔ WGS84 through PROJ: transverse Mercator at the town origin (x east,
/// y north, metres), the same definition `geo::Projector::local` gives the map commands.
pub struct LocalProjection {
    proj: crate::geo::Projector,
}

impl LocalProjection {
    pub fn new(lat0_deg: f64, lon0_deg: f64) -> Result<LocalProjection, SimError> {
        let proj = crate::geo::Projector::local(lat0_deg, lon0_deg)
            .map_err(|e| SimError::Projection(e.to_string()))?;
        Ok(LocalProjection { proj })
    }

    /// (lat, lon) in degrees of local (x, y).
    pub fn to_lat_lon(&self, x_m: f64, y_m: f64) -> Result<(f64, f64), SimError> {
        self.proj
            .inverse(x_m, y_m)
            .map_err(|e| SimError::Projection(e.to_string()))
    }
}

/// Lanelet2 OSM: nodes shared where bounds meet (merged on a 1 mm grid), one way per bound,
/// one `type=lanelet` relation per lanelet.
pub fn write_lanelet2<W: Write>(
    town: &Town,
    proj: &LocalProjection,
    w: &mut W,
) -> Result<(), SimError> {
    let mut ids: BTreeMap<(i64, i64), u64> = BTreeMap::new();
    let mut nodes: Vec<(u64, f64, f64)> = Vec::new();
    let mut node_id = |p: [f64; 2], nodes: &mut Vec<(u64, f64, f64)>| -> u64 {
        let key = (
            (p[0] * 1000.0).round() as i64,
            (p[1] * 1000.0).round() as i64,
        );
        let next = ids.len() as u64 + 1;
        *ids.entry(key).or_insert_with(|| {
            nodes.push((next, p[0], p[1]));
            next
        })
    };
    let mut ways: Vec<(u64, Vec<u64>, bool)> = Vec::new();
    let mut rels: Vec<(u64, u64, u64, LaneKind, f64)> = Vec::new();
    let mut next_way = 1_000_000u64;
    for (i, l) in town.lanelets.iter().enumerate() {
        let mut way = |pts: &[[f64; 2]], dashed: bool, nodes: &mut Vec<(u64, f64, f64)>| {
            let refs: Vec<u64> = pts.iter().map(|&p| node_id(p, nodes)).collect();
            next_way += 1;
            ways.push((next_way, refs, dashed));
            next_way
        };
        let left = way(&l.left, true, &mut nodes);
        let right = way(&l.right, false, &mut nodes);
        rels.push((2_000_000 + i as u64, left, right, l.kind, l.speed_limit_kmh));
    }
    let io = |e: std::io::Error| SimError::Io(e.to_string());
    writeln!(w, "<?xml version=\"1.0\" encoding=\"UTF-8\"?>").map_err(io)?;
    writeln!(
        w,
        "<osm version=\"0.6\" generator=\"labeler simulate ({})\">",
        town.name
    )
    .map_err(io)?;
    for (id, x, y) in &nodes {
        let (lat, lon) = proj.to_lat_lon(*x, *y)?;
        writeln!(
            w,
            "  <node id=\"{id}\" visible=\"true\" version=\"1\" lat=\"{lat:.10}\" lon=\"{lon:.10}\">\n    <tag k=\"ele\" v=\"0\"/>\n    <tag k=\"local_x\" v=\"{x:.4}\"/>\n    <tag k=\"local_y\" v=\"{y:.4}\"/>\n  </node>"
        )
        .map_err(io)?;
    }
    for (id, refs, dashed) in &ways {
        writeln!(w, "  <way id=\"{id}\" visible=\"true\" version=\"1\">").map_err(io)?;
        for r in refs {
            writeln!(w, "    <nd ref=\"{r}\"/>").map_err(io)?;
        }
        let sub = if *dashed { "dashed" } else { "solid" };
        writeln!(
            w,
            "    <tag k=\"type\" v=\"line_thin\"/>\n    <tag k=\"subtype\" v=\"{sub}\"/>\n  </way>"
        )
        .map_err(io)?;
    }
    for (id, left, right, kind, limit) in &rels {
        let sub = match kind {
            LaneKind::Road => "road",
            LaneKind::Bus => "bus_lane",
        };
        writeln!(
            w,
            "  <relation id=\"{id}\" visible=\"true\" version=\"1\">\n    <member type=\"way\" role=\"left\" ref=\"{left}\"/>\n    <member type=\"way\" role=\"right\" ref=\"{right}\"/>\n    <tag k=\"type\" v=\"lanelet\"/>\n    <tag k=\"subtype\" v=\"{sub}\"/>\n    <tag k=\"location\" v=\"urban\"/>\n    <tag k=\"one_way\" v=\"yes\"/>\n    <tag k=\"speed_limit\" v=\"{limit:.0}\"/>"
        )
        .map_err(io)?;
        if *kind == LaneKind::Bus {
            writeln!(w, "    <tag k=\"participant:vehicle\" v=\"no\"/>\n    <tag k=\"participant:vehicle:bus\" v=\"yes\"/>").map_err(io)?;
        }
        writeln!(w, "  </relation>").map_err(io)?;
    }
    writeln!(w, "</osm>").map_err(io)?;
    Ok(())
}

/// CAN ids of the frames the simulator sends.
pub const CAN_ID_WHEEL_SPEEDS: u32 = 0x1A0;
pub const CAN_ID_YAW_RATE: u32 = 0x1B0;

/// The DBC describing the simulated CAN frames (Intel byte order).
pub const DBC: &str = r#"VERSION ""

NS_ :

BS_:

BU_: SIM

BO_ 416 WHEEL_SPEEDS: 8 SIM
 SG_ WHEEL_SPEED_FL : 0|16@1+ (0.01,0) [0|655.35] "km/h" Vector__XXX
 SG_ WHEEL_SPEED_FR : 16|16@1+ (0.01,0) [0|655.35] "km/h" Vector__XXX
 SG_ WHEEL_SPEED_RL : 32|16@1+ (0.01,0) [0|655.35] "km/h" Vector__XXX
 SG_ WHEEL_SPEED_RR : 48|16@1+ (0.01,0) [0|655.35] "km/h" Vector__XXX

BO_ 432 YAW_RATE: 4 SIM
 SG_ YAW_RATE : 0|16@1- (0.01,0) [-327.68|327.67] "deg/s" Vector__XXX
 SG_ VEHICLE_SPEED : 16|16@1+ (0.01,0) [0|655.35] "km/h" Vector__XXX

CM_ SG_ 432 YAW_RATE "Counter-clockwise positive (ISO 8855).";
"#;

/// WHEEL_SPEEDS payload from four speeds in m/s.
pub fn wheel_speeds_frame(v_mps: [f64; 4]) -> [u8; 8] {
    let mut d = [0u8; 8];
    for (k, v) in v_mps.iter().enumerate() {
        let raw = (v * 3.6 / 0.01).round().clamp(0.0, 65535.0) as u16;
        d[2 * k..2 * k + 2].copy_from_slice(&raw.to_le_bytes());
    }
    d
}

/// YAW_RATE payload from yaw rate (rad/s) and speed (m/s).
pub fn yaw_rate_frame(yaw_rate_rps: f64, v_mps: f64) -> [u8; 8] {
    let mut d = [0u8; 8];
    let yr = (yaw_rate_rps.to_degrees() / 0.01)
        .round()
        .clamp(-32768.0, 32767.0) as i16;
    let v = (v_mps * 3.6 / 0.01).round().clamp(0.0, 65535.0) as u16;
    d[0..2].copy_from_slice(&yr.to_le_bytes());
    d[2..4].copy_from_slice(&v.to_le_bytes());
    d
}

fn props() -> Result<WriterProperties, SimError> {
    let level = ZstdLevel::try_new(3).map_err(|e| SimError::Parquet(e.to_string()))?;
    let mut b = WriterProperties::builder()
        .set_compression(Compression::ZSTD(level))
        .set_max_row_group_row_count(Some(1 << 20));
    // Slowly varying integers delta-encode well; noisy floats compress best byte-split.
    for c in [
        "stamp_ns", "sequence", "scan", "packet", "start_ns", "end_ns",
    ] {
        b = b
            .set_column_dictionary_enabled(ColumnPath::from(c), false)
            .set_column_encoding(ColumnPath::from(c), Encoding::DELTA_BINARY_PACKED);
    }
    for c in [
        "azimuth_deg",
        "range_true_m",
        "range_noisy_m",
        "x_m",
        "y_m",
        "z_m",
    ] {
        b = b
            .set_column_dictionary_enabled(ColumnPath::from(c), false)
            .set_column_encoding(ColumnPath::from(c), Encoding::BYTE_STREAM_SPLIT);
    }
    Ok(b.build())
}

/// Per-point truth, one row per returned echo; columns documented in schemas/truth.md.
pub struct PointsWriter<W: Write + Send> {
    w: ArrowWriter<W>,
    schema: Arc<Schema>,
}

impl<W: Write + Send> PointsWriter<W> {
    pub fn new(out: W) -> Result<Self, SimError> {
        let f = |n: &str, t: DataType| Field::new(n, t, false);
        let schema = Arc::new(Schema::new(vec![
            f("scan", DataType::UInt32),
            f("packet", DataType::UInt32),
            f("block", DataType::UInt8),
            f("laser", DataType::UInt8),
            f("return_kind", DataType::UInt8),
            f("sequence", DataType::UInt32),
            f("stamp_ns", DataType::Int64),
            f("azimuth_deg", DataType::Float32),
            f("azimuth_block_cdeg", DataType::UInt16),
            f("distance_raw", DataType::UInt16),
            f("range_true_m", DataType::Float32),
            f("range_noisy_m", DataType::Float32),
            f("intensity", DataType::UInt8),
            f("x_m", DataType::Float32),
            f("y_m", DataType::Float32),
            f("z_m", DataType::Float32),
            f("class", DataType::UInt8),
            f("material", DataType::UInt8),
            f("on_map_road", DataType::Boolean),
        ]));
        let w = ArrowWriter::try_new(out, schema.clone(), Some(props()?))
            .map_err(|e| SimError::Parquet(e.to_string()))?;
        Ok(PointsWriter { w, schema })
    }

    pub fn write_scan(&mut self, scan: u32, s: &ScanOut) -> Result<(), SimError> {
        let p = &s.points;
        macro_rules! col {
            ($t:ident, $e:expr) => {
                Arc::new($t::from(p.iter().map($e).collect::<Vec<_>>())) as ArrayRef
            };
        }
        let cols: Vec<ArrayRef> = vec![
            col!(UInt32Array, |_| scan),
            col!(UInt32Array, |q| q.packet),
            col!(UInt8Array, |q| q.block),
            col!(UInt8Array, |q| q.laser),
            col!(UInt8Array, |q| q.return_kind),
            col!(UInt32Array, |q| q.sequence),
            col!(Int64Array, |q| q.stamp_ns),
            col!(Float32Array, |q| q.azimuth_deg as f32),
            col!(UInt16Array, |q| q.azimuth_block_cdeg),
            col!(UInt16Array, |q| q.distance_raw),
            col!(Float32Array, |q| q.range_true_m as f32),
            col!(Float32Array, |q| q.range_noisy_m as f32),
            col!(UInt8Array, |q| q.intensity),
            col!(Float32Array, |q| q.point_map[0] as f32),
            col!(Float32Array, |q| q.point_map[1] as f32),
            col!(Float32Array, |q| q.point_map[2] as f32),
            col!(UInt8Array, |q| q.class as u8),
            col!(UInt8Array, |q| q.material as u8),
            col!(BooleanArray, |q| q.on_map_road),
        ];
        let batch = RecordBatch::try_new(self.schema.clone(), cols)
            .map_err(|e| SimError::Parquet(e.to_string()))?;
        self.w
            .write(&batch)
            .map_err(|e| SimError::Parquet(e.to_string()))
    }

    pub fn finish(self) -> Result<(), SimError> {
        self.w
            .close()
            .map(|_| ())
            .map_err(|e| SimError::Parquet(e.to_string()))
    }
}

/// Per-scan truth: time span and the true base_link and lidar poses at the scan start.
#[derive(Debug, Clone, Copy)]
pub struct ScanTruth {
    pub scan: u32,
    pub start_ns: i64,
    pub end_ns: i64,
    pub packets: u32,
    pub points: u32,
    pub base_xyz_m: [f64; 3],
    pub base_yaw_rad: f64,
    pub base_pitch_rad: f64,
    pub speed_mps: f64,
    pub lidar_xyz_m: [f64; 3],
    pub lidar_quat_xyzw: [f64; 4],
}

/// The f64 columns of `*.truth_scans.parquet`, in file order (writer and reader share them).
pub const SCAN_FLOAT_COLUMNS: [&str; 13] = [
    "base_x_m",
    "base_y_m",
    "base_z_m",
    "base_yaw_rad",
    "base_pitch_rad",
    "speed_mps",
    "lidar_x_m",
    "lidar_y_m",
    "lidar_z_m",
    "lidar_qx",
    "lidar_qy",
    "lidar_qz",
    "lidar_qw",
];

pub fn write_scans<W: Write + Send>(out: W, rows: &[ScanTruth]) -> Result<(), SimError> {
    let f = |n: &str, t: DataType| Field::new(n, t, false);
    let mut fields = vec![
        f("scan", DataType::UInt32),
        f("start_ns", DataType::Int64),
        f("end_ns", DataType::Int64),
        f("packets", DataType::UInt32),
        f("points", DataType::UInt32),
    ];
    fields.extend(SCAN_FLOAT_COLUMNS.iter().map(|n| f(n, DataType::Float64)));
    let schema = Arc::new(Schema::new(fields));
    let mut cols: Vec<ArrayRef> = vec![
        Arc::new(UInt32Array::from(
            rows.iter().map(|r| r.scan).collect::<Vec<_>>(),
        )),
        Arc::new(Int64Array::from(
            rows.iter().map(|r| r.start_ns).collect::<Vec<_>>(),
        )),
        Arc::new(Int64Array::from(
            rows.iter().map(|r| r.end_ns).collect::<Vec<_>>(),
        )),
        Arc::new(UInt32Array::from(
            rows.iter().map(|r| r.packets).collect::<Vec<_>>(),
        )),
        Arc::new(UInt32Array::from(
            rows.iter().map(|r| r.points).collect::<Vec<_>>(),
        )),
    ];
    let getters: [fn(&ScanTruth) -> f64; 13] = [
        |r| r.base_xyz_m[0],
        |r| r.base_xyz_m[1],
        |r| r.base_xyz_m[2],
        |r| r.base_yaw_rad,
        |r| r.base_pitch_rad,
        |r| r.speed_mps,
        |r| r.lidar_xyz_m[0],
        |r| r.lidar_xyz_m[1],
        |r| r.lidar_xyz_m[2],
        |r| r.lidar_quat_xyzw[0],
        |r| r.lidar_quat_xyzw[1],
        |r| r.lidar_quat_xyzw[2],
        |r| r.lidar_quat_xyzw[3],
    ];
    for g in getters {
        cols.push(Arc::new(Float64Array::from(
            rows.iter().map(g).collect::<Vec<_>>(),
        )));
    }
    let pe = |e: parquet::errors::ParquetError| SimError::Parquet(e.to_string());
    let batch =
        RecordBatch::try_new(schema.clone(), cols).map_err(|e| SimError::Parquet(e.to_string()))?;
    let mut w = ArrowWriter::try_new(out, schema, Some(props()?)).map_err(pe)?;
    w.write(&batch).map_err(pe)?;
    w.close().map(|_| ()).map_err(pe)
}

/// Topics of the simulated bag.
pub const TOPICS: [(&str, &str); 6] = [
    ("/velodyne_packets", "velodyne_msgs/msg/VelodyneScan"),
    ("/gnss/fix", "sensor_msgs/msg/NavSatFix"),
    ("/gnss/heading", "sensor_msgs/msg/Imu"),
    ("/can/rx", "can_msgs/msg/Frame"),
    ("/vehicle/twist", "geometry_msgs/msg/TwistStamped"),
    ("/tf_static", "tf2_msgs/msg/TFMessage"),
];

/// ROS 2 MCAP bag writer: one channel per topic in [`TOPICS`], zstd chunks.
pub struct Bag<W: Write + Seek> {
    w: mcap::Writer<W>,
    channels: Vec<u16>,
    seq: Vec<u32>,
}

impl<W: Write + Seek> Bag<W> {
    pub fn new(out: W) -> Result<Self, SimError> {
        let me = |e: mcap::McapError| SimError::Mcap(e.to_string());
        let mut w = mcap::WriteOptions::new()
            .profile("ros2")
            .library("labeler simulate")
            .compression(Some(mcap::Compression::Zstd))
            .create(out)
            .map_err(me)?;
        let schemas = super::msgs::schemas();
        let mut channels = Vec::new();
        for (topic, ty) in TOPICS {
            let text = schemas
                .iter()
                .find(|s| s.0 == ty)
                .map(|s| s.1.as_str())
                .unwrap_or("");
            let sid = w.add_schema(ty, "ros2msg", text.as_bytes()).map_err(me)?;
            let mut meta = BTreeMap::new();
            if topic == "/tf_static" {
                meta.insert(
                    "offered_qos_profiles".to_string(),
                    "- history: 3\n  depth: 0\n  reliability: 1\n  durability: 1\n  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n  avoid_ros_namespace_conventions: false".to_string(),
                );
            }
            channels.push(w.add_channel(sid, topic, "cdr", &meta).map_err(me)?);
        }
        Ok(Bag {
            w,
            channels,
            seq: vec![0; TOPICS.len()],
        })
    }

    /// Write one message on topic `TOPICS[topic]`, logged at `log_ns`.
    pub fn write(&mut self, topic: usize, log_ns: i64, data: &[u8]) -> Result<(), SimError> {
        self.seq[topic] += 1;
        let header = mcap::records::MessageHeader {
            channel_id: self.channels[topic],
            sequence: self.seq[topic],
            log_time: log_ns.max(0) as u64,
            publish_time: log_ns.max(0) as u64,
        };
        self.w
            .write_to_known_channel(&header, data)
            .map_err(|e| SimError::Mcap(e.to_string()))
    }

    pub fn finish(mut self) -> Result<(), SimError> {
        self.w
            .finish()
            .map(|_| ())
            .map_err(|e| SimError::Mcap(e.to_string()))
    }
}
