//! ROS 2 sqlite3 bags. Input starting with the SQLite magic: the file as is. Otherwise a
//! byte-driven bag: a schema variant, topics from a fixed list of names/types, then message
//! rows whose columns take fuzzer-chosen SQLite types (integer, real, text, blob, NULL).
//! Then `recording::open` and every reader (see common/recording.rs).
#![no_main]

#[path = "common/recording.rs"]
mod common;

use libfuzzer_sys::fuzz_target;
use rusqlite::types::Value;

const SQLITE_MAGIC: &[u8] = b"SQLite format 3\0";

const SCHEMAS: [&str; 4] = [
    "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL, \
     serialization_format TEXT, offered_qos_profiles TEXT); \
     CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, \
     timestamp INTEGER NOT NULL, data BLOB NOT NULL); \
     CREATE INDEX timestamp_idx ON messages (timestamp ASC);",
    // Loose column types: anything goes in any column.
    "CREATE TABLE topics(id, name, type); CREATE TABLE messages(id, topic_id, timestamp, data);",
    // No messages table.
    "CREATE TABLE topics(id, name, type);",
    // Messages without an index.
    "CREATE TABLE topics(id INTEGER, name TEXT, type TEXT); \
     CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER, timestamp INTEGER, data BLOB);",
];

const NAMES: [&str; 4] = ["/velodyne_packets", "/velodyne_packet", "/gnss", "/tf"];
const TYPES: [&str; 4] = [
    "velodyne_msgs/msg/VelodyneScan",
    "velodyne_msgs/msg/VelodynePacket",
    "sensor_msgs/msg/NavSatFix",
    "tf2_msgs/msg/TFMessage",
];

struct Bytes<'a>(&'a [u8]);

impl Bytes<'_> {
    fn u8(&mut self) -> Option<u8> {
        let (&b, rest) = self.0.split_first()?;
        self.0 = rest;
        Some(b)
    }
    fn i64(&mut self) -> Option<i64> {
        let (b, rest) = self.0.split_first_chunk::<8>()?;
        self.0 = rest;
        Some(i64::from_le_bytes(*b))
    }
    fn take(&mut self, n: usize) -> &[u8] {
        let (a, b) = self.0.split_at(n.min(self.0.len()));
        self.0 = b;
        a
    }
    /// A value of a fuzzer-chosen SQLite type; `int` is the natural integer for the column.
    fn value(&mut self, int: i64, blob_len: usize) -> Value {
        match self.u8().unwrap_or(0) % 8 {
            5 => Value::Null,
            6 => Value::Text(String::from_utf8_lossy(self.take(blob_len.min(16))).into_owned()),
            7 => Value::Real(int as f64 + 0.5),
            4 => Value::Blob(self.take(blob_len).to_vec()),
            _ => Value::Integer(int),
        }
    }
}

fn build(path: &std::path::Path, data: &[u8]) -> rusqlite::Result<()> {
    let _ = std::fs::remove_file(path);
    let conn = rusqlite::Connection::open(path)?;
    let mut b = Bytes(data);
    let schema = b.u8().unwrap_or(0) as usize % SCHEMAS.len();
    conn.execute_batch(SCHEMAS[schema])?;
    let ntopics = b.u8().unwrap_or(0) % 5;
    for id in 0..ntopics as i64 {
        let k = b.u8().unwrap_or(0) as usize;
        let name = Value::Text(NAMES[k % 4].into());
        let ty = Value::Text(TYPES[(k >> 2) % 4].into());
        let idv = if k & 0x80 != 0 {
            b.value(id, 4)
        } else {
            Value::Integer(id)
        };
        conn.execute(
            "INSERT INTO topics(id, name, type) VALUES (?1, ?2, ?3)",
            (idv, name, ty),
        )?;
    }
    if schema == 2 {
        return Ok(());
    }
    let mut id = 0i64;
    while !b.0.is_empty() && id < 64 {
        id += 1;
        let topic = (b.u8().unwrap_or(0) % 6) as i64;
        let stamp = b.i64().unwrap_or(0);
        let len = u16::from_le_bytes([b.u8().unwrap_or(0), b.u8().unwrap_or(0)]) as usize;
        let t = b.value(topic, 4);
        let s = b.value(stamp, 8);
        let d = match b.value(0, len) {
            Value::Integer(_) => Value::Blob(b.take(len).to_vec()),
            v => v,
        };
        // A failed insert (NOT NULL, type) is part of the game: skip the row.
        let _ = conn.execute(
            "INSERT INTO messages(id, topic_id, timestamp, data) VALUES (?1, ?2, ?3, ?4)",
            (id, t, s, d),
        );
    }
    Ok(())
}

fuzz_target!(|data: &[u8]| {
    if data.starts_with(SQLITE_MAGIC) {
        common::exercise(data, "db3");
        return;
    }
    let path = common::scratch_dir().join(format!("labeler-fuzz-build-{}.db3", std::process::id()));
    if build(&path, data).is_ok() {
        if let Ok(bytes) = std::fs::read(&path) {
            common::exercise(&bytes, "db3");
        }
    }
    let _ = std::fs::remove_file(&path);
});
