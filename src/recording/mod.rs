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

mod bag;
pub mod cdr;
mod config;
mod db3;
mod error;
pub mod file_drive;
mod mcap_file;
mod messages;
mod packets;
pub mod pcap;
pub mod velodyne_msgs;

pub use cdr::{CdrError, CdrReader};
pub use config::RecordingConfig;
pub use error::RecordingError;
pub use mcap_file::SkipSpan;
pub use messages::{KeptMessages, Messages, StreamStats};
pub(crate) use packets::{packet_stamp_span, span_union};
pub use packets::{
    parse_position, LidarPacket, LidarPackets, PositionPacket, PositionPackets,
    POSITION_PACKET_LEN, VELODYNE_PACKET_LEN,
};
pub use pcap::Ports;
pub use velodyne_msgs::{ScanView, PACKET_TYPE, SCAN_TYPE};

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

    /// (first, last) log time over all messages, ns, from the MCAP summary's statistics or
    /// the db3 index where they exist (else one streaming pass, as [`Recording::topics`]);
    /// None for an empty recording.
    pub fn quick_time_span_ns(&self) -> Result<Option<(i64, i64)>, RecordingError> {
        let mut span: Option<(i64, i64)> = None;
        for part in &self.parts {
            let s = match part {
                Part::Mcap(p) => match p.summary_time_span_ns() {
                    Some(s) => Some(s),
                    None => Self::time_span_ns(&p.topics()?),
                },
                other => Self::time_span_ns(&other.topics(self.ports)?),
            };
            span = match (span, s) {
                (Some(a), Some(b)) => Some((a.0.min(b.0), a.1.max(b.1))),
                (a, b) => a.or(b),
            };
        }
        Ok(span)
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

    /// [`Recording::messages`]`(None)` without the messages `keep(topic, type)` rejects, each
    /// passed to `f` (with the stream's errors) in stream order: each MCAP file (of a split
    /// bag too) with a chunk index has its chunks decompressed in parallel, a batch at a
    /// time, other parts are streamed. Nothing is collected, so a pass over the small topics
    /// (GNSS, IMU, CAN, tf) of a bag whose bytes are mostly Velodyne packets holds no more for
    /// a long drive than for a short one. On the way it notes each chunk's Velodyne packet
    /// stamps for [`Recording::lidar_packets_skipping`]. Returns true when every part was
    /// read from its chunk index.
    pub fn for_each_kept(
        &self,
        keep: &(dyn Fn(&str, &str) -> bool + Sync),
        f: &mut dyn FnMut(Result<Message<'_>, RecordingError>),
    ) -> bool {
        let mut indexed = true;
        let mut base_index = 0u64;
        for (i, part) in self.parts.iter().enumerate() {
            // Messages of this part already handed on (kept or not) by the indexed reader.
            let mut done = 0u64;
            if let Part::Mcap(p) = part {
                match p.for_each_indexed(keep, base_index, &mut |m| f(Ok(m))) {
                    mcap_file::IndexedRead::Done { read, total } => {
                        if read != total {
                            // Messages outside chunks, or statistics that miscount: the
                            // chunks' messages were read, the difference is reported.
                            f(Err(RecordingError::Corrupt {
                                path: p.path.clone(),
                                msg_index: base_index + read,
                                message: format!(
                                    "summary counts {total} messages, its chunks hold {read}"
                                ),
                            }));
                        }
                        base_index += read.max(total);
                        continue;
                    }
                    mcap_file::IndexedRead::Failed { read } => done = read,
                    mcap_file::IndexedRead::Unindexed => {}
                }
            }
            indexed = false;
            let mut stream = Messages::new(self, None);
            stream.part = i;
            stream.end_part = i + 1;
            stream.base_index = base_index;
            let first_new = base_index + done;
            for m in stream.by_ref() {
                match m {
                    Ok(m) if m.msg_index < first_new => {}
                    Ok(m) if keep(&m.topic, &m.msg_type) => f(Ok(m)),
                    Ok(_) => {}
                    Err(e) => f(Err(e)),
                }
            }
            // A fatal error ends the whole stream, as in `messages`.
            if stream.stats.truncated {
                break;
            }
            base_index = stream.base_index;
        }
        indexed
    }

    /// [`Recording::for_each_kept`], collected (owned): for tests and small recordings.
    pub fn messages_kept(
        &self,
        keep: &(dyn Fn(&str, &str) -> bool + Sync),
    ) -> Result<KeptMessages, RecordingError> {
        let mut messages = Vec::new();
        let indexed = self.for_each_kept(keep, &mut |m| {
            messages.push(m.map(|m| Message {
                data: Cow::Owned(m.data.into_owned()),
                ..m
            }))
        });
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
