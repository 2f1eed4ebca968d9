//! Why a recording could not be read, or one message was skipped.

use std::sync::Arc;

use super::{CdrError, PACKET_TYPE, SCAN_TYPE};

/// Why a recording could not be read, or why one message was skipped. Per-message problems
/// ([`RecordingError::is_fatal`] false) are `Err` items in a stream that goes on; a fatal one
/// is the stream's last item.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RecordingError {
    #[error("{path}")]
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
    #[error("{path}: MCAP unreadable at message {msg_index}")]
    Mcap {
        path: String,
        msg_index: u64,
        source: mcap::McapError,
    },
    #[error("{path}: SQLite")]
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
