//! Velodyne data and position packets unpacked from a recording's messages.

use std::borrow::Cow;

use super::{
    velodyne_msgs, CdrError, Message, Messages, RecordingError, ScanView, StreamStats, PACKET_TYPE,
    SCAN_TYPE,
};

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

/// Packets of the VelodyneScan message being unpacked.
pub(super) struct OpenScan<'a> {
    pub(super) data: Cow<'a, [u8]>,
    pub(super) msg_index: u64,
    pub(super) next: usize,
}

/// Velodyne data packets in stream order; holds at most one message.
pub struct LidarPackets<'a> {
    pub(super) messages: Messages<'a>,
    pub(super) scan: Option<OpenScan<'a>>,
    pub(super) packets: u64,
    /// Messages read but not decodable as Velodyne packets.
    pub(super) bad_messages: u64,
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

    pub(super) fn bad_message(&mut self, m: &Message<'_>, source: CdrError) -> RecordingError {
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
    pub(super) fn bad_payload(&mut self, m: &Message<'_>) -> RecordingError {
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
    pub(super) messages: Messages<'a>,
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
