//! Recording input: ROS 2 bags (MCAP, sqlite3 .db3) and pcap/pcapng captures, read as
//! time-ordered streams. Everything streams: memory does not grow with the recording's length.
//!
//! Contract used by the rest of the crate (owned by this module):
//! - [`open`] sniffs the format from the file's magic bytes (and a bag folder's metadata.yaml).
//! - [`Recording::topics`] lists what the file holds (pcap: one pseudo-topic per UDP port).
//! - [`Recording::lidar_packets`] streams every Velodyne data packet in file order as
//!   [`LidarPacket`]s, unpacking `velodyne_msgs/msg/VelodyneScan` (or one `VelodynePacket` per
//!   message). An `Err` item is a skipped message (counted by the caller), iteration goes on;
//!   a fatal error (file unreadable past that point) is yielded once and ends the stream
//!   ([`RecordingError::is_fatal`]); `stats()` on every stream counts both.
//! - [`Recording::messages`] is the generic stream (topic, type, log time, index, CDR bytes)
//!   for later decoders, which read CDR with [`cdr::CdrReader`];
//!   [`Recording::position_packets`] gives the NMEA sentences of pcap position packets.
//!
//! Order: db3 by (timestamp, row id); MCAP and pcap in file order; split bags file by file
//! in metadata.yaml's order.

use std::borrow::Cow;
use std::io::Read;
use std::path::Path;
use std::sync::Arc;

use serde::{Deserialize, Serialize};

mod bag;
pub mod cdr;
mod db3;
mod mcap_file;
pub mod pcap;
pub mod velodyne_msgs;

pub use cdr::{CdrError, CdrReader};
pub use mcap_file::SkipSpan;
pub use pcap::Ports;
pub use velodyne_msgs::{ScanView, PACKET_TYPE, SCAN_TYPE};

/// Why a recording could not be read, or why one message was skipped. Per-message problems
/// ([`RecordingError::is_fatal`] false) are `Err` items in a stream that goes on; a fatal one
/// is the stream's last item.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordingError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error(
        "{path}: not a recording this tool reads (first bytes {head}); expected MCAP, SQLite \
         (ROS 2 .db3), pcap, pcapng, or a bag folder with metadata.yaml"
    )]
    UnknownFormat { path: String, head: String },
    #[error("{path}: {message}")]
    Metadata { path: String, message: String },
    #[error("{path}: MCAP unreadable at message {msg_index}: {source}")]
    Mcap {
        path: String,
        msg_index: u64,
        source: mcap::McapError,
    },
    #[error("{path}: SQLite: {source}")]
    Sqlite {
        path: String,
        source: rusqlite::Error,
    },
    #[error("{path}: pcap unreadable at frame {frame_index}: {message}")]
    Pcap {
        path: String,
        frame_index: u64,
        message: String,
    },
    #[error("{path}: message {msg_index}: {message}")]
    Corrupt {
        path: String,
        msg_index: u64,
        message: String,
    },
    #[error("{path}: frame {msg_index}: {message}")]
    Frame {
        path: String,
        msg_index: u64,
        message: String,
    },
    #[error(
        "{path}: message {msg_index} on {topic} ({msg_type}) does not match its schema: {source}"
    )]
    Cdr {
        path: String,
        msg_index: u64,
        topic: Arc<str>,
        msg_type: Arc<str>,
        source: CdrError,
    },
    #[error(
        "{path}: frame {msg_index} on {topic}: payload is {found} bytes, expected {expected} \
         for {msg_type}"
    )]
    PayloadSize {
        path: String,
        msg_index: u64,
        topic: Arc<str>,
        msg_type: Arc<str>,
        expected: usize,
        found: usize,
    },
    #[error("{path}: position packet in frame {msg_index}: {message}")]
    Position {
        path: String,
        msg_index: u64,
        message: String,
    },
    #[error(
        "{path}: no Velodyne packets (types {SCAN_TYPE}, {PACKET_TYPE}, or UDP port {data_port}); \
         the recording holds: {available}"
    )]
    NoLidarTopic {
        path: String,
        data_port: u16,
        available: String,
    },
    #[error("{path}: {count} Velodyne topics ({candidates}); name one; the recording holds: {available}")]
    AmbiguousLidarTopic {
        path: String,
        count: usize,
        candidates: String,
        available: String,
    },
    #[error("{path}: no topic {topic:?}; the recording holds: {available}")]
    NoSuchTopic {
        path: String,
        topic: String,
        available: String,
    },
    #[error("{path}: topic {topic} has type {msg_type}, expected {expected}")]
    WrongTopicType {
        path: String,
        topic: String,
        msg_type: String,
        expected: String,
    },
    #[error("{path}: {what} is not available in {format} recordings")]
    Unsupported {
        path: String,
        what: String,
        format: String,
    },
}

impl RecordingError {
    /// True when the file cannot be read past this point (the stream ends after it).
    pub fn is_fatal(&self) -> bool {
        !matches!(
            self,
            RecordingError::Corrupt { .. }
                | RecordingError::Frame { .. }
                | RecordingError::Cdr { .. }
                | RecordingError::PayloadSize { .. }
                | RecordingError::Position { .. }
        )
    }
}

/// Recording input settings (`[recording]` in labeler.toml).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Eq)]
#[serde(default, deny_unknown_fields)]
pub struct RecordingConfig {
    /// UDP destination port of Velodyne data packets in pcap captures. Default 2368.
    pub data_port: u16,
    /// UDP destination port of Velodyne position (NMEA) packets in pcap captures. Default 8308.
    pub position_port: u16,
}

impl Default for RecordingConfig {
    fn default() -> Self {
        RecordingConfig {
            data_port: 2368,
            position_port: 8308,
        }
    }
}

impl RecordingConfig {
    /// Ports must be non-zero and distinct.
    pub fn validate(&self) -> Result<(), String> {
        if self.data_port == 0 || self.position_port == 0 {
            return Err(format!(
                "data_port {} and position_port {} must be 1..=65535",
                self.data_port, self.position_port
            ));
        }
        if self.data_port == self.position_port {
            return Err(format!(
                "data_port and position_port are both {}; they must differ",
                self.data_port
            ));
        }
        Ok(())
    }

    fn ports(&self) -> Ports {
        Ports {
            data: self.data_port,
            position: self.position_port,
        }
    }
}

/// Storage format of a recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum Format {
    Mcap,
    Db3,
    /// A rosbag2 folder (metadata.yaml + one or more .db3/.mcap files).
    BagFolder,
    Pcap,
    PcapNg,
}

impl std::fmt::Display for Format {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Format::Mcap => "MCAP",
            Format::Db3 => "sqlite3 (.db3)",
            Format::BagFolder => "rosbag2 folder",
            Format::Pcap => "pcap",
            Format::PcapNg => "pcapng",
        })
    }
}

/// One topic (pcap: one UDP destination port, plus `non-udp` for other frames).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TopicInfo {
    pub name: String,
    /// ROS 2 type (`velodyne_msgs/msg/VelodyneScan`) or pcap pseudo-type (`velodyne/data`).
    pub msg_type: String,
    pub count: u64,
    /// Log time of the first / last message, ns since the epoch; None without messages.
    pub first_ns: Option<i64>,
    pub last_ns: Option<i64>,
}

impl TopicInfo {
    fn new(name: &str, msg_type: &str) -> Self {
        TopicInfo {
            name: name.to_string(),
            msg_type: msg_type.to_string(),
            count: 0,
            first_ns: None,
            last_ns: None,
        }
    }

    fn add(&mut self, stamp_ns: i64) {
        self.count += 1;
        self.first_ns = Some(self.first_ns.map_or(stamp_ns, |f| f.min(stamp_ns)));
        self.last_ns = Some(self.last_ns.map_or(stamp_ns, |l| l.max(stamp_ns)));
    }

    fn merge(&mut self, other: &TopicInfo) {
        self.count += other.count;
        self.first_ns = match (self.first_ns, other.first_ns) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        };
        self.last_ns = match (self.last_ns, other.last_ns) {
            (Some(a), Some(b)) => Some(a.max(b)),
            (a, b) => a.or(b),
        };
    }
}

/// One recorded message: a bag message (CDR bytes) or a pcap UDP payload.
#[derive(Debug, Clone)]
pub struct Message<'a> {
    pub topic: Arc<str>,
    pub msg_type: Arc<str>,
    /// Recorder's receive time, ns since the epoch (pcap: capture time).
    pub log_time_ns: i64,
    /// 0-based position in the recording's stream order over all topics (pcap: frame index;
    /// split bags: counted across files).
    pub msg_index: u64,
    /// Serialized message: CDR with its encapsulation header (bags) or the UDP payload.
    pub data: Cow<'a, [u8]>,
}

/// A Velodyne position packet's NMEA sentence with its stamps.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PositionPacket {
    /// Capture time of the frame, ns since the epoch.
    pub stamp_ns: i64,
    /// Frame index in the capture.
    pub msg_index: u64,
    /// Sensor clock: µs past the top of the hour (bytes 198..202).
    pub toh_us: u32,
    /// The NMEA sentence (bytes 206..334), without trailing CR/LF and NUL padding.
    pub nmea: String,
}

/// Where the NMEA sentence sits in a 512-byte position packet (VLP-16 / HDL-32E manuals;
/// checked against hdl32e_sample.pcap).
const NMEA_OFFSET: usize = 206;
const NMEA_LEN: usize = 128;
const TOH_OFFSET: usize = 198;

enum Part {
    Mcap(mcap_file::McapPart),
    Db3(db3::Db3Part),
    Pcap(pcap::PcapPart),
}

impl Part {
    fn topics(&self, ports: Ports) -> Result<Vec<TopicInfo>, RecordingError> {
        match self {
            Part::Mcap(p) => p.topics(),
            Part::Db3(p) => p.topics(),
            Part::Pcap(p) => p.topics(ports),
        }
    }
}

/// An opened recording: one or more storage files read in order.
pub struct Recording {
    path: String,
    format: Format,
    parts: Vec<Part>,
    ports: Ports,
}

impl std::fmt::Debug for Recording {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Recording")
            .field("path", &self.path)
            .field("format", &self.format)
            .field("parts", &self.parts.len())
            .finish_non_exhaustive()
    }
}

const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";
const SQLITE_MAGIC: &[u8] = b"SQLite format 3\0";

/// Open with default ports (data 2368, position 8308).
pub fn open(path: impl AsRef<Path>) -> Result<Recording, RecordingError> {
    open_with(path, &RecordingConfig::default())
}

/// Open a file (format from its magic bytes) or a rosbag2 folder holding metadata.yaml.
pub fn open_with(
    path: impl AsRef<Path>,
    config: &RecordingConfig,
) -> Result<Recording, RecordingError> {
    let path = path.as_ref();
    let shown = path.display().to_string();
    let (format, parts) = if path.is_dir() {
        let files = bag::storage_files(path)?;
        let parts = files
            .iter()
            .map(|f| match open_file(f)? {
                (Format::Mcap | Format::Db3, part) => Ok(part),
                (other, _) => Err(RecordingError::Metadata {
                    path: shown.clone(),
                    message: format!("storage file {} is {other}, not a bag", f.display()),
                }),
            })
            .collect::<Result<Vec<_>, _>>()?;
        (Format::BagFolder, parts)
    } else {
        let (format, part) = open_file(path)?;
        (format, vec![part])
    };
    Ok(Recording {
        path: shown,
        format,
        parts,
        ports: config.ports(),
    })
}

fn open_file(path: &Path) -> Result<(Format, Part), RecordingError> {
    let shown = path.display().to_string();
    let io = |source| RecordingError::Io {
        path: shown.clone(),
        source,
    };
    let mut file = std::fs::File::open(path).map_err(io)?;
    let mut head = [0u8; 16];
    let mut n = 0;
    while n < head.len() {
        match file.read(&mut head[n..]).map_err(io)? {
            0 => break,
            k => n += k,
        }
    }
    let head = &head[..n];
    if head.starts_with(MCAP_MAGIC) {
        return Ok((
            Format::Mcap,
            Part::Mcap(mcap_file::McapPart::open(path, file)?),
        ));
    }
    if head.starts_with(SQLITE_MAGIC) {
        drop(file);
        return Ok((Format::Db3, Part::Db3(db3::Db3Part::open(path)?)));
    }
    match head.get(..4) {
        Some([0xa1, 0xb2, 0xc3, 0xd4] | [0xd4, 0xc3, 0xb2, 0xa1])
        | Some([0xa1, 0xb2, 0x3c, 0x4d] | [0x4d, 0x3c, 0xb2, 0xa1]) => Ok((
            Format::Pcap,
            Part::Pcap(pcap::PcapPart::open(path, file, false)?),
        )),
        Some([0x0a, 0x0d, 0x0d, 0x0a]) => Ok((
            Format::PcapNg,
            Part::Pcap(pcap::PcapPart::open(path, file, true)?),
        )),
        Some([0x28, 0xb5, 0x2f, 0xfd]) => Err(RecordingError::Metadata {
            path: shown,
            message: "zstd-compressed storage file (rosbag2 file compression); not read \
                      directly; decompress it first (zstd -d)"
                .into(),
        }),
        _ => Err(RecordingError::UnknownFormat {
            path: shown,
            head: if head.is_empty() {
                "none: the file is empty".to_string()
            } else {
                head.iter()
                    .map(|b| format!("{b:02x}"))
                    .collect::<Vec<_>>()
                    .join(" ")
            },
        }),
    }
}

impl Recording {
    pub fn format(&self) -> Format {
        self.format
    }

    /// The path given to [`open`].
    pub fn path(&self) -> &str {
        &self.path
    }

    /// Every topic with counts and time span, merged over split files. MCAP and pcap need one
    /// streaming pass over the file; db3 answers from an index.
    pub fn topics(&self) -> Result<Vec<TopicInfo>, RecordingError> {
        let mut out: Vec<TopicInfo> = Vec::new();
        for part in &self.parts {
            for t in part.topics(self.ports)? {
                match out.iter_mut().find(|o| o.name == t.name) {
                    Some(o) => o.merge(&t),
                    None => out.push(t),
                }
            }
        }
        Ok(out)
    }

    /// (first, last) log time over all topics, ns; None for an empty recording.
    pub fn time_span_ns(topics: &[TopicInfo]) -> Option<(i64, i64)> {
        let first = topics.iter().filter_map(|t| t.first_ns).min()?;
        let last = topics.iter().filter_map(|t| t.last_ns).max()?;
        Some((first, last))
    }

    /// (topic, type) pairs, cheap where the format allows (db3 table, MCAP summary).
    fn channels(&self) -> Result<Vec<(String, String)>, RecordingError> {
        let mut out: Vec<(String, String)> = Vec::new();
        for part in &self.parts {
            let chans = match part {
                Part::Db3(p) => p.channels(),
                Part::Mcap(p) => p.channels(),
                other => other
                    .topics(self.ports)?
                    .into_iter()
                    .map(|t| (t.name, t.msg_type))
                    .collect(),
            };
            for c in chans {
                if !out.contains(&c) {
                    out.push(c);
                }
            }
        }
        Ok(out)
    }

    fn listing(&self) -> String {
        match self.channels() {
            Ok(c) if c.is_empty() => "no topics".to_string(),
            Ok(c) => c
                .iter()
                .map(|(n, t)| format!("{n} [{t}]"))
                .collect::<Vec<_>>()
                .join(", "),
            Err(e) => format!("(listing failed: {e})"),
        }
    }

    /// Every message, or those of one topic, in stream order.
    pub fn messages(&self, topic: Option<&str>) -> Result<Messages<'_>, RecordingError> {
        if let Some(t) = topic {
            // A pcap port needs no scan: a port without traffic simply yields nothing.
            let pcap_port = matches!(self.parts[0], Part::Pcap(_))
                && t.strip_prefix("udp/")
                    .is_some_and(|p| p.parse::<u16>().is_ok());
            if !pcap_port && !self.channels()?.iter().any(|(n, _)| n == t) {
                return Err(RecordingError::NoSuchTopic {
                    path: self.path.clone(),
                    topic: t.to_string(),
                    available: self.listing(),
                });
            }
        }
        Ok(Messages::new(self, topic))
    }

    /// [`Recording::messages`]`(None)` without the messages `keep(topic, type)` rejects (its
    /// errors kept), collected: each MCAP file (of a split bag too) with a chunk index has
    /// its chunks decompressed in parallel, other parts are streamed. For passes over the
    /// small topics (GNSS, IMU, CAN, tf) of a bag whose bytes are mostly Velodyne packets;
    /// on the way it notes each chunk's Velodyne packet stamps for
    /// [`Recording::lidar_packets_skipping`].
    pub fn messages_kept(
        &self,
        keep: &(dyn Fn(&str, &str) -> bool + Sync),
    ) -> Result<KeptMessages, RecordingError> {
        let mut messages = Vec::new();
        let mut indexed = true;
        let mut base_index = 0u64;
        for (i, part) in self.parts.iter().enumerate() {
            if let Part::Mcap(p) = part {
                if let Some((v, count)) = p.messages_indexed(keep, base_index) {
                    messages.extend(v.into_iter().map(Ok));
                    base_index += count;
                    continue;
                }
            }
            indexed = false;
            let mut stream = Messages::new(self, None);
            stream.part = i;
            stream.end_part = i + 1;
            stream.base_index = base_index;
            messages.extend(
                stream
                    .by_ref()
                    .filter(|m| m.as_ref().map_or(true, |m| keep(&m.topic, &m.msg_type)))
                    .map(|m| {
                        m.map(|m| Message {
                            data: Cow::Owned(m.data.into_owned()),
                            ..m
                        })
                    }),
            );
            // A fatal error ends the whole stream, as in `messages`.
            if stream.stats.truncated {
                break;
            }
            base_index = stream.base_index;
        }
        Ok(KeptMessages { messages, indexed })
    }

    /// Whether messages of `msg_type` carry Velodyne data packets.
    pub fn is_lidar_type(msg_type: &str) -> bool {
        matches!(msg_type, SCAN_TYPE | PACKET_TYPE | pcap::DATA_TYPE)
    }

    /// The Velodyne topic: the named one (checked), else the only one whose type carries
    /// Velodyne packets.
    pub fn lidar_topic(&self, topic: Option<&str>) -> Result<String, RecordingError> {
        let is_lidar = |ty: &str| matches!(ty, SCAN_TYPE | PACKET_TYPE | pcap::DATA_TYPE);
        if let (Some(t), Part::Pcap(_)) = (topic, &self.parts[0]) {
            // pcap topics are ports: any port may be named, whatever the configured one.
            if let Some(port) = t.strip_prefix("udp/").and_then(|p| p.parse::<u16>().ok()) {
                return Ok(format!("udp/{port}"));
            }
        }
        let channels = match (&self.parts[0], topic) {
            (Part::Pcap(p), None) => {
                // Stops at the first data datagram: only a capture without one is read to the end.
                if p.has_port(self.ports.data)? {
                    return Ok(format!("udp/{}", self.ports.data));
                }
                return Err(RecordingError::NoLidarTopic {
                    path: self.path.clone(),
                    data_port: self.ports.data,
                    available: self.listing(),
                });
            }
            _ => self.channels()?,
        };
        if let Some(t) = topic {
            return match channels.iter().find(|(n, _)| n == t) {
                Some((_, ty)) if is_lidar(ty) => Ok(t.to_string()),
                Some((_, ty)) => Err(RecordingError::WrongTopicType {
                    path: self.path.clone(),
                    topic: t.to_string(),
                    msg_type: ty.clone(),
                    expected: format!("{SCAN_TYPE} or {PACKET_TYPE}"),
                }),
                None => Err(RecordingError::NoSuchTopic {
                    path: self.path.clone(),
                    topic: t.to_string(),
                    available: self.listing(),
                }),
            };
        }
        let found: Vec<&(String, String)> =
            channels.iter().filter(|(_, ty)| is_lidar(ty)).collect();
        match found.as_slice() {
            [(name, _)] => Ok(name.clone()),
            [] => Err(RecordingError::NoLidarTopic {
                path: self.path.clone(),
                data_port: self.ports.data,
                available: self.listing(),
            }),
            many => Err(RecordingError::AmbiguousLidarTopic {
                path: self.path.clone(),
                count: many.len(),
                candidates: many
                    .iter()
                    .map(|(n, _)| n.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
                available: self.listing(),
            }),
        }
    }

    /// Every Velodyne data packet of the Velodyne topic (see [`Recording::lidar_topic`]).
    pub fn lidar_packets(&self, topic: Option<&str>) -> Result<LidarPackets<'_>, RecordingError> {
        let topic = self.lidar_topic(topic)?;
        Ok(LidarPackets {
            messages: Messages::new(self, Some(&topic)),
            scan: None,
            packets: 0,
            bad_messages: 0,
        })
    }

    /// [`Recording::lidar_packets`] for a reader that needs only some spans of time: the
    /// chunks of an indexed MCAP file whose packet-stamp span `skip(first_ns, last_ns)`
    /// rejects (asked as each chunk is reached) are not decompressed; their messages count
    /// in [`StreamStats::skipped`]. The spans are noted by [`Recording::messages_kept`]; before
    /// it ran, and for other recordings, everything is read.
    pub fn lidar_packets_skipping<'a>(
        &'a self,
        topic: Option<&str>,
        skip: &'a SkipSpan<'a>,
    ) -> Result<LidarPackets<'a>, RecordingError> {
        let mut packets = self.lidar_packets(topic)?;
        packets.messages.skip = Some(skip);
        Ok(packets)
    }

    /// NMEA sentences of Velodyne position packets (pcap/pcapng only).
    pub fn position_packets(&self) -> Result<PositionPackets<'_>, RecordingError> {
        if !matches!(self.format, Format::Pcap | Format::PcapNg) {
            return Err(RecordingError::Unsupported {
                path: self.path.clone(),
                what: "Velodyne position packets (UDP)".into(),
                format: self.format.to_string(),
            });
        }
        let topic = format!("udp/{}", self.ports.position);
        Ok(PositionPackets {
            messages: Messages::new(self, Some(&topic)),
        })
    }
}

/// What [`Recording::messages_kept`] read.
#[derive(Debug)]
pub struct KeptMessages {
    /// The kept messages and the stream's errors, in stream order.
    pub messages: Vec<Result<Message<'static>, RecordingError>>,
    /// True when every part was read from its MCAP chunk index (in parallel), false when
    /// some were streamed.
    pub indexed: bool,
}

/// Counters of a stream so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct StreamStats {
    /// Messages (frames) of the selected topic(s) read.
    pub messages: u64,
    /// `Err` items yielded (skipped messages, plus a fatal error if one ended the stream).
    pub errors: u64,
    /// True when a fatal error ended the stream early.
    pub truncated: bool,
    /// Messages of the selected topic(s) in MCAP chunks left compressed because the caller's
    /// span filter needed none of them.
    pub skipped: u64,
}

enum PartMessages<'a> {
    Mcap(Box<mcap_file::McapMessages<'a>>),
    McapSkipping(Box<mcap_file::SkippingMessages<'a>>),
    Db3(db3::Db3Messages<'a>),
    Pcap(pcap::UdpMessages<'a>),
}

impl PartMessages<'_> {
    fn next_index(&self) -> u64 {
        match self {
            PartMessages::Mcap(m) => m.next_index(),
            PartMessages::McapSkipping(m) => m.next_index(),
            PartMessages::Db3(m) => m.next_index(),
            PartMessages::Pcap(m) => m.next_index(),
        }
    }
}

/// Generic message stream over all parts of a recording. State: one part's cursor.
pub struct Messages<'a> {
    rec: &'a Recording,
    topic: Option<String>,
    part: usize,
    current: Option<PartMessages<'a>>,
    base_index: u64,
    done: bool,
    stats: StreamStats,
    skip: Option<&'a SkipSpan<'a>>,
    /// Parts from `end_part` on are not read.
    end_part: usize,
}

impl<'a> Messages<'a> {
    fn new(rec: &'a Recording, topic: Option<&str>) -> Self {
        Messages {
            rec,
            topic: topic.map(str::to_string),
            part: 0,
            current: None,
            base_index: 0,
            done: false,
            stats: StreamStats::default(),
            skip: None,
            end_part: rec.parts.len(),
        }
    }

    pub fn stats(&self) -> StreamStats {
        let mut s = self.stats;
        if let Some(PartMessages::McapSkipping(m)) = &self.current {
            s.skipped += m.skipped();
        }
        s
    }

    fn open_part(&self, i: usize) -> PartMessages<'a> {
        let topic = self.topic.as_deref();
        match &self.rec.parts[i] {
            Part::Mcap(p) => match self
                .skip
                .zip(topic)
                .and_then(|(skip, t)| p.messages_skipping(t, self.base_index, skip))
            {
                Some(m) => PartMessages::McapSkipping(Box::new(m)),
                None => PartMessages::Mcap(Box::new(p.messages(topic, self.base_index))),
            },
            Part::Db3(p) => PartMessages::Db3(p.messages(topic, self.base_index)),
            Part::Pcap(p) => {
                let port = topic.and_then(|t| t.strip_prefix("udp/")?.parse::<u16>().ok());
                PartMessages::Pcap(p.messages(port, self.rec.ports, self.base_index))
            }
        }
    }
}

impl<'a> Iterator for Messages<'a> {
    type Item = Result<Message<'a>, RecordingError>;

    fn next(&mut self) -> Option<Self::Item> {
        while !self.done {
            if self.current.is_none() {
                if self.part >= self.end_part {
                    self.done = true;
                    return None;
                }
                self.current = Some(self.open_part(self.part));
            }
            let cur = self.current.as_mut()?;
            let item = match cur {
                PartMessages::Mcap(m) => m.next(),
                PartMessages::McapSkipping(m) => m.next(),
                PartMessages::Db3(m) => m.next(),
                PartMessages::Pcap(m) => m.next(),
            };
            match item {
                Some(Ok(m)) => {
                    self.stats.messages += 1;
                    return Some(Ok(m));
                }
                Some(Err(e)) => {
                    self.stats.errors += 1;
                    if e.is_fatal() {
                        self.stats.truncated = true;
                        self.done = true;
                    }
                    return Some(Err(e));
                }
                None => {
                    if let PartMessages::McapSkipping(m) = cur {
                        self.stats.skipped += m.skipped();
                    }
                    self.base_index = cur.next_index();
                    self.current = None;
                    self.part += 1;
                }
            }
        }
        None
    }
}

/// Packets of the VelodyneScan message being unpacked.
struct OpenScan<'a> {
    data: Cow<'a, [u8]>,
    msg_index: u64,
    next: usize,
}

/// Velodyne data packets in stream order; holds at most one message.
pub struct LidarPackets<'a> {
    messages: Messages<'a>,
    scan: Option<OpenScan<'a>>,
    packets: u64,
    /// Messages read but not decodable as Velodyne packets.
    bad_messages: u64,
}

impl LidarPackets<'_> {
    /// Message counters; `errors` includes messages that did not decode.
    pub fn stats(&self) -> StreamStats {
        let mut s = self.messages.stats();
        s.errors += self.bad_messages;
        s
    }

    /// Packets yielded so far.
    pub fn packets(&self) -> u64 {
        self.packets
    }

    fn bad_message(&mut self, m: &Message<'_>, source: CdrError) -> RecordingError {
        self.bad_messages += 1;
        RecordingError::Cdr {
            path: self.messages.rec.path.clone(),
            msg_index: m.msg_index,
            topic: m.topic.clone(),
            msg_type: m.msg_type.clone(),
            source,
        }
    }
}

impl Iterator for LidarPackets<'_> {
    type Item = Result<LidarPacket, RecordingError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(scan) = &mut self.scan {
                // Checked when the message arrived, so parse cannot fail here.
                let packet = ScanView::parse(&scan.data)
                    .ok()
                    .and_then(|v| v.packet(scan.next));
                match packet {
                    Some((stamp_ns, data)) => {
                        scan.next += 1;
                        self.packets += 1;
                        return Some(Ok(LidarPacket {
                            stamp_ns,
                            msg_index: scan.msg_index,
                            data: *data,
                        }));
                    }
                    None => self.scan = None,
                }
            }
            let m = match self.messages.next()? {
                Ok(m) => m,
                Err(e) => return Some(Err(e)),
            };
            match &*m.msg_type {
                SCAN_TYPE => match ScanView::parse(&m.data) {
                    Ok(_) => {
                        self.scan = Some(OpenScan {
                            data: m.data,
                            msg_index: m.msg_index,
                            next: 0,
                        })
                    }
                    Err(e) => return Some(Err(self.bad_message(&m, e))),
                },
                PACKET_TYPE => {
                    return Some(match velodyne_msgs::parse_packet(&m.data) {
                        Ok((stamp_ns, data)) => {
                            self.packets += 1;
                            Ok(LidarPacket {
                                stamp_ns,
                                msg_index: m.msg_index,
                                data: *data,
                            })
                        }
                        Err(e) => Err(self.bad_message(&m, e)),
                    })
                }
                // A UDP payload (pcap) on the chosen port.
                _ => {
                    return Some(match <&[u8; VELODYNE_PACKET_LEN]>::try_from(&*m.data) {
                        Ok(data) => {
                            self.packets += 1;
                            Ok(LidarPacket {
                                stamp_ns: m.log_time_ns,
                                msg_index: m.msg_index,
                                data: *data,
                            })
                        }
                        Err(_) => Err(self.bad_payload(&m)),
                    })
                }
            }
        }
    }
}

impl LidarPackets<'_> {
    fn bad_payload(&mut self, m: &Message<'_>) -> RecordingError {
        self.bad_messages += 1;
        RecordingError::PayloadSize {
            path: self.messages.rec.path.clone(),
            msg_index: m.msg_index,
            topic: m.topic.clone(),
            msg_type: m.msg_type.clone(),
            expected: VELODYNE_PACKET_LEN,
            found: m.data.len(),
        }
    }
}

/// Position packets of a pcap capture.
pub struct PositionPackets<'a> {
    messages: Messages<'a>,
}

impl PositionPackets<'_> {
    pub fn stats(&self) -> StreamStats {
        self.messages.stats()
    }
}

impl Iterator for PositionPackets<'_> {
    type Item = Result<PositionPacket, RecordingError>;

    fn next(&mut self) -> Option<Self::Item> {
        let m = match self.messages.next()? {
            Ok(m) => m,
            Err(e) => return Some(Err(e)),
        };
        let err = |message: String| RecordingError::Position {
            path: self.messages.rec.path.clone(),
            msg_index: m.msg_index,
            message,
        };
        Some(
            parse_position(&m.data)
                .map_err(err)
                .map(|(toh_us, nmea)| PositionPacket {
                    stamp_ns: m.log_time_ns,
                    msg_index: m.msg_index,
                    toh_us,
                    nmea,
                }),
        )
    }
}

/// The smallest [first, last] span holding both.
pub(crate) fn span_union(a: (i64, i64), b: (i64, i64)) -> (i64, i64) {
    (a.0.min(b.0), a.1.max(b.1))
}

/// First and last packet stamp of a Velodyne message (`VelodyneScan` or `VelodynePacket`);
/// None when it does not parse or holds no packet.
pub(crate) fn packet_stamp_span(msg_type: &str, data: &[u8]) -> Option<(i64, i64)> {
    match msg_type {
        SCAN_TYPE => ScanView::parse(data)
            .ok()?
            .packets()
            .map(|(t, _)| (t, t))
            .reduce(span_union),
        PACKET_TYPE => velodyne_msgs::parse_packet(data).ok().map(|(t, _)| (t, t)),
        _ => None,
    }
}

/// Sensor time and NMEA text of a 512-byte position packet.
pub fn parse_position(payload: &[u8]) -> Result<(u32, String), String> {
    if payload.len() != POSITION_PACKET_LEN {
        return Err(format!(
            "payload is {} bytes, expected {POSITION_PACKET_LEN}",
            payload.len()
        ));
    }
    let toh = &payload[TOH_OFFSET..TOH_OFFSET + 4];
    let toh_us = u32::from_le_bytes([toh[0], toh[1], toh[2], toh[3]]);
    let field = &payload[NMEA_OFFSET..NMEA_OFFSET + NMEA_LEN];
    let end = field.iter().position(|&b| b == 0).unwrap_or(NMEA_LEN);
    let text = std::str::from_utf8(&field[..end])
        .map_err(|e| format!("NMEA bytes at {NMEA_OFFSET} are not ASCII: {e}"))?
        .trim_end_matches(['\r', '\n']);
    if !text.starts_with('$') {
        return Err(format!(
            "no NMEA sentence at byte {NMEA_OFFSET} (found {:02x?})",
            &field[..end.min(8)]
        ));
    }
    Ok((toh_us, text.to_string()))
}

/// Length of a Velodyne data packet's UDP payload.
pub const VELODYNE_PACKET_LEN: usize = 1206;
/// Length of a Velodyne position packet's UDP payload.
pub const POSITION_PACKET_LEN: usize = 512;

/// One Velodyne data packet as recorded.
#[derive(Clone)]
pub struct LidarPacket {
    /// Time the recorder gave the packet, ns since the Unix epoch: the `stamp` of the packet
    /// inside a VelodyneScan, or the capture time of the pcap frame.
    pub stamp_ns: i64,
    /// Index of the bag message (or pcap frame) it came from, 0-based, for error messages.
    pub msg_index: u64,
    /// The 1206-byte UDP payload.
    pub data: [u8; VELODYNE_PACKET_LEN],
}

impl std::fmt::Debug for LidarPacket {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LidarPacket")
            .field("stamp_ns", &self.stamp_ns)
            .field("msg_index", &self.msg_index)
            .finish_non_exhaustive()
    }
}

impl std::fmt::Debug for Messages<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Messages")
            .field("topic", &self.topic)
            .field("stats", &self.stats)
            .finish_non_exhaustive()
    }
}

impl std::fmt::Debug for LidarPackets<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LidarPackets")
            .field("messages", &self.messages)
            .field("packets", &self.packets)
            .finish_non_exhaustive()
    }
}

impl std::fmt::Debug for PositionPackets<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PositionPackets")
            .field("messages", &self.messages)
            .finish_non_exhaustive()
    }
}
