//! Classic pcap and pcapng captures, memory-mapped and read frame by frame.
//!
//! Frames are unwrapped down to UDP with `etherparse` (Ethernet with VLAN tags, Linux SLL and
//! SLL2, raw IPv4/IPv6); every UDP datagram becomes a message on the pseudo-topic
//! `udp/<destination port>`. Frames that are not UDP are counted as `non-udp` traffic.

use std::borrow::Cow;
use std::path::Path;
use std::sync::Arc;

use etherparse::{EtherType, SlicedPacket, TransportSlice};
use memmap2::Mmap;
use pcap_parser::nom;
use pcap_parser::pcapng::{parse_block_be, parse_block_le, parse_sectionheaderblock, Block};

use super::{Message, RecordingError, TopicInfo};

/// Pseudo-topic type of Velodyne data datagrams.
pub const DATA_TYPE: &str = "velodyne/data";
/// Pseudo-topic type of Velodyne position (NMEA) datagrams.
pub const POSITION_TYPE: &str = "velodyne/position";
/// Pseudo-topic type of any other UDP port.
pub const UDP_TYPE: &str = "udp";
/// Pseudo-topic counting frames that carry no UDP datagram.
pub const NON_UDP_TOPIC: &str = "non-udp";

// Link-layer header types (tcpdump.org/linktypes.html).
const LINKTYPE_ETHERNET: i32 = 1;
const LINKTYPE_RAW: i32 = 101;
const LINKTYPE_LINUX_SLL: i32 = 113;
const LINKTYPE_IPV4: i32 = 228;
const LINKTYPE_IPV6: i32 = 229;
const LINKTYPE_LINUX_SLL2: i32 = 276;
/// The link types [`udp_of`] unpacks.
const SUPPORTED_LINKTYPES: [i32; 6] = [
    LINKTYPE_ETHERNET,
    LINKTYPE_RAW,
    LINKTYPE_LINUX_SLL,
    LINKTYPE_IPV4,
    LINKTYPE_IPV6,
    LINKTYPE_LINUX_SLL2,
];

/// The UDP ports that get Velodyne pseudo-topic types.
#[derive(Debug, Clone, Copy)]
pub struct Ports {
    pub data: u16,
    pub position: u16,
}

impl Ports {
    pub(crate) fn topic_type(&self, port: u16) -> &'static str {
        if port == self.data {
            DATA_TYPE
        } else if port == self.position {
            POSITION_TYPE
        } else {
            UDP_TYPE
        }
    }
}

pub(crate) struct PcapPart {
    pub(crate) path: String,
    map: Mmap,
    ng: bool,
}

impl PcapPart {
    pub(crate) fn open(path: &Path, file: std::fs::File, ng: bool) -> Result<Self, RecordingError> {
        let shown = path.display().to_string();
        let map = crate::platform::map_readonly(&file).map_err(|source| RecordingError::Io {
            path: shown.clone(),
            source,
        })?;
        let part = PcapPart {
            path: shown,
            map,
            ng,
        };
        // Check the file header now so `open` reports a broken one.
        part.frames().check_header()?;
        Ok(part)
    }

    fn frames(&self) -> Frames<'_> {
        Frames::new(&self.path, &self.map, self.ng)
    }

    /// Every UDP port (and the non-UDP remainder) with counts and stamps; one pass.
    pub(crate) fn topics(&self, ports: Ports) -> Result<Vec<TopicInfo>, RecordingError> {
        let mut topics: Vec<(u16, TopicInfo)> = Vec::new();
        let mut other = TopicInfo::new(NON_UDP_TOPIC, "other");
        for frame in self.frames() {
            let frame = match frame {
                Ok(f) => f,
                Err(e) if e.is_fatal() => return Err(e),
                Err(_) => continue,
            };
            match udp_of(frame.linktype, frame.data) {
                Some((port, _)) => {
                    let i = match topics.iter().position(|(p, _)| *p == port) {
                        Some(i) => i,
                        None => {
                            let name = format!("udp/{port}");
                            topics.push((port, TopicInfo::new(&name, ports.topic_type(port))));
                            topics.len() - 1
                        }
                    };
                    topics[i].1.add(frame.stamp_ns);
                }
                None => other.add(frame.stamp_ns),
            }
        }
        topics.sort_by_key(|(p, _)| *p);
        let mut out: Vec<TopicInfo> = topics.into_iter().map(|(_, t)| t).collect();
        if other.count > 0 {
            out.push(other);
        }
        Ok(out)
    }

    /// True when at least one UDP datagram goes to `port`; stops at the first.
    pub(crate) fn has_port(&self, port: u16) -> Result<bool, RecordingError> {
        for frame in self.frames() {
            match frame {
                Ok(f) => {
                    if udp_of(f.linktype, f.data).is_some_and(|(p, _)| p == port) {
                        return Ok(true);
                    }
                }
                Err(e) if e.is_fatal() => return Err(e),
                Err(_) => {}
            }
        }
        Ok(false)
    }

    pub(crate) fn messages(
        &self,
        port: Option<u16>,
        ports: Ports,
        base_index: u64,
    ) -> UdpMessages<'_> {
        UdpMessages {
            frames: self.frames(),
            port,
            ports,
            base_index,
            names: Vec::new(),
        }
    }
}

/// One captured frame.
pub(crate) struct Frame<'a> {
    pub(crate) index: u64,
    pub(crate) stamp_ns: i64,
    pub(crate) linktype: i32,
    pub(crate) data: &'a [u8],
}

/// pcapng interface: link type and clock, from its Interface Description Block.
#[derive(Clone, Copy)]
struct Interface {
    linktype: i32,
    units_per_s: u64,
    offset_s: i64,
}

enum FrameSource<'a> {
    Legacy {
        rem: &'a [u8],
        big_endian: bool,
        ns_resolution: bool,
        linktype: i32,
    },
    Ng {
        rem: &'a [u8],
        big_endian: bool,
        interfaces: Vec<Interface>,
    },
}

/// Frames of a capture in file order. State is one small header per interface.
pub(crate) struct Frames<'a> {
    path: &'a str,
    bytes: &'a [u8],
    source: Result<FrameSource<'a>, String>,
    next_index: u64,
    done: bool,
}

impl<'a> Frames<'a> {
    fn new(path: &'a str, bytes: &'a [u8], ng: bool) -> Self {
        let source = if ng {
            match parse_sectionheaderblock(bytes) {
                Ok(_) => Ok(FrameSource::Ng {
                    rem: bytes,
                    big_endian: false,
                    interfaces: Vec::new(),
                }),
                Err(e) => Err(format!("bad pcapng section header: {}", describe(&e))),
            }
        } else {
            match pcap_parser::parse_pcap_header(bytes) {
                // One link type for the whole file: frames of another would all be "non-udp".
                Ok((_, h)) if !SUPPORTED_LINKTYPES.contains(&h.network.0) => Err(format!(
                    "link type {} is not supported (Ethernet 1, raw IP 101/228/229, Linux SLL 113, SLL2 276)",
                    h.network.0
                )),
                Ok((rem, h)) => Ok(FrameSource::Legacy {
                    rem,
                    big_endian: h.is_bigendian(),
                    ns_resolution: h.is_nanosecond_precision(),
                    linktype: h.network.0,
                }),
                Err(e) => Err(format!("bad pcap file header: {}", describe(&e))),
            }
        };
        Frames {
            path,
            bytes,
            source,
            next_index: 0,
            done: false,
        }
    }

    fn check_header(&self) -> Result<(), RecordingError> {
        match &self.source {
            Ok(_) => Ok(()),
            Err(m) => Err(self.fatal(m.clone())),
        }
    }

    fn fatal(&self, message: String) -> RecordingError {
        RecordingError::Pcap {
            path: self.path.to_string(),
            frame_index: self.next_index,
            message,
        }
    }

    fn offset_of(&self, rem: &[u8]) -> usize {
        self.bytes.len() - rem.len()
    }
}

impl<'a> Iterator for Frames<'a> {
    type Item = Result<Frame<'a>, RecordingError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let index = self.next_index;
        let at = match &self.source {
            Ok(FrameSource::Legacy { rem, .. }) | Ok(FrameSource::Ng { rem, .. }) => {
                self.offset_of(rem)
            }
            Err(_) => 0,
        };
        let message: String = match &mut self.source {
            Err(m) => m.clone(),
            Ok(FrameSource::Legacy {
                rem,
                big_endian,
                ns_resolution,
                linktype,
            }) => {
                if rem.is_empty() {
                    self.done = true;
                    return None;
                }
                let parsed = if *big_endian {
                    pcap_parser::parse_pcap_frame_be(rem)
                } else {
                    pcap_parser::parse_pcap_frame(rem)
                };
                match parsed {
                    Ok((next, b)) => {
                        *rem = next;
                        let frac_ns = if *ns_resolution {
                            i64::from(b.ts_usec)
                        } else {
                            i64::from(b.ts_usec) * 1000
                        };
                        self.next_index += 1;
                        return Some(Ok(Frame {
                            index,
                            stamp_ns: i64::from(b.ts_sec) * 1_000_000_000 + frac_ns,
                            linktype: *linktype,
                            data: b.data,
                        }));
                    }
                    Err(e) => format!(
                        "record at byte {at} is truncated or corrupt ({} bytes left): {}",
                        rem.len(),
                        describe(&e)
                    ),
                }
            }
            Ok(FrameSource::Ng {
                rem,
                big_endian,
                interfaces,
            }) => loop {
                if rem.is_empty() {
                    self.done = true;
                    return None;
                }
                let at = self.bytes.len() - rem.len();
                // pcap-parser 0.17 takes 12 from some blocks' length unchecked (a Process
                // Information Block of length 8 panicked, found by fuzz/pcap): a block shorter
                // than its own 12-byte frame is corrupt. A section header sets its own order.
                let len = rem.get(4..8).map(|b| {
                    let b = [b[0], b[1], b[2], b[3]];
                    if *big_endian {
                        u32::from_be_bytes(b)
                    } else {
                        u32::from_le_bytes(b)
                    }
                });
                if let (false, Some(len @ 0..12)) =
                    (rem.starts_with(&[0x0a, 0x0d, 0x0d, 0x0a]), len)
                {
                    break format!(
                        "block at byte {at} has length {len}, less than its 12-byte frame"
                    );
                }
                let parsed = if *big_endian {
                    parse_block_be(rem)
                } else {
                    parse_block_le(rem)
                };
                let block = match parsed {
                    Ok((next, block)) => {
                        *rem = next;
                        block
                    }
                    Err(e) => {
                        break format!(
                            "block at byte {at} is truncated or corrupt ({} bytes left): {}",
                            rem.len(),
                            describe(&e)
                        )
                    }
                };
                match block {
                    Block::SectionHeader(shb) => {
                        // Each section has its own byte order and interfaces.
                        *big_endian = shb.big_endian();
                        interfaces.clear();
                    }
                    Block::InterfaceDescription(idb) => match ts_units_per_s(idb.if_tsresol) {
                        Some(units_per_s) if units_per_s > 0 => interfaces.push(Interface {
                            linktype: idb.linktype.0,
                            units_per_s,
                            offset_s: idb.ts_offset(),
                        }),
                        _ => {
                            break format!(
                                "interface {} (block at byte {at}) has invalid timestamp \
                                 resolution code {}",
                                interfaces.len(),
                                idb.if_tsresol
                            )
                        }
                    },
                    Block::EnhancedPacket(epb) => {
                        self.next_index += 1;
                        let Some(iface) = interfaces.get(epb.if_id as usize).copied() else {
                            return Some(Err(RecordingError::Frame {
                                path: self.path.to_string(),
                                msg_index: index,
                                message: format!(
                                    "packet block at byte {at} names interface {}, but only {} \
                                     are described",
                                    epb.if_id,
                                    interfaces.len()
                                ),
                            }));
                        };
                        let ticks = (u64::from(epb.ts_high) << 32) | u64::from(epb.ts_low);
                        let ns = u128::from(ticks) * 1_000_000_000 / u128::from(iface.units_per_s);
                        let stamp_ns = i64::try_from(ns)
                            .unwrap_or(i64::MAX)
                            .saturating_add(iface.offset_s.saturating_mul(1_000_000_000));
                        let caplen = (epb.caplen as usize).min(epb.data.len());
                        return Some(Ok(Frame {
                            index,
                            stamp_ns,
                            linktype: iface.linktype,
                            data: &epb.data[..caplen],
                        }));
                    }
                    Block::SimplePacket(_) => {
                        self.next_index += 1;
                        return Some(Err(RecordingError::Frame {
                            path: self.path.to_string(),
                            msg_index: index,
                            message: format!(
                                "simple packet block at byte {at} carries no timestamp; skipped"
                            ),
                        }));
                    }
                    _ => {}
                }
            },
        };
        self.done = true;
        Some(Err(self.fatal(message)))
    }
}

/// Clock ticks per second from an `if_tsresol` code: 10^code, or 2^(code & 0x7f) when the
/// top bit is set (pcap-parser 0.17 rejects every binary code, so this is done here).
fn ts_units_per_s(code: u8) -> Option<u64> {
    if code & 0x80 == 0 {
        (code <= 19).then(|| 10u64.pow(u32::from(code)))
    } else {
        let exp = code & 0x7f;
        (exp <= 63).then(|| 1u64 << exp)
    }
}

/// pcap-parser's errors hold the remaining input; show only the kind.
fn describe<E: std::fmt::Debug>(e: &nom::Err<pcap_parser::PcapError<E>>) -> String {
    match e {
        nom::Err::Incomplete(nom::Needed::Size(n)) => format!("{n} more bytes needed"),
        nom::Err::Incomplete(nom::Needed::Unknown) => "more bytes needed".to_string(),
        nom::Err::Error(pe) | nom::Err::Failure(pe) => match pe {
            pcap_parser::PcapError::NomError(_, kind) => format!("parse error {kind:?}"),
            pcap_parser::PcapError::OwnedNomError(_, kind) => format!("parse error {kind:?}"),
            other => format!("{other:?}"),
        },
    }
}

/// Destination port and payload of the UDP datagram in a frame, if it carries one.
pub(crate) fn udp_of(linktype: i32, data: &[u8]) -> Option<(u16, &[u8])> {
    let sliced = match linktype {
        LINKTYPE_ETHERNET => SlicedPacket::from_ethernet(data).ok()?,
        LINKTYPE_LINUX_SLL => SlicedPacket::from_linux_sll(data).ok()?,
        LINKTYPE_LINUX_SLL2 => {
            // SLL2: protocol type (u16 BE) first, 20-byte header.
            if data.len() < 20 {
                return None;
            }
            let proto = u16::from_be_bytes([data[0], data[1]]);
            SlicedPacket::from_ether_type(EtherType(proto), &data[20..]).ok()?
        }
        LINKTYPE_RAW | LINKTYPE_IPV4 | LINKTYPE_IPV6 => SlicedPacket::from_ip(data).ok()?,
        _ => return None,
    };
    match sliced.transport {
        Some(TransportSlice::Udp(udp)) => Some((udp.destination_port(), udp.payload())),
        _ => None,
    }
}

/// UDP datagrams as messages `udp/<port>`.
pub(crate) struct UdpMessages<'a> {
    frames: Frames<'a>,
    port: Option<u16>,
    ports: Ports,
    base_index: u64,
    /// Interned topic names, one per port seen (bounded by 65536, in practice a handful).
    names: Vec<(u16, Arc<str>, Arc<str>)>,
}

impl UdpMessages<'_> {
    pub(crate) fn next_index(&self) -> u64 {
        self.base_index + self.frames.next_index
    }

    fn names(&mut self, port: u16) -> (Arc<str>, Arc<str>) {
        if let Some((_, t, m)) = self.names.iter().find(|(p, _, _)| *p == port) {
            return (t.clone(), m.clone());
        }
        let t: Arc<str> = format!("udp/{port}").into();
        let m: Arc<str> = self.ports.topic_type(port).into();
        self.names.push((port, t.clone(), m.clone()));
        (t, m)
    }
}

impl<'a> Iterator for UdpMessages<'a> {
    type Item = Result<Message<'a>, RecordingError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            let frame = match self.frames.next()? {
                Ok(f) => f,
                Err(e) => return Some(Err(e)),
            };
            let Some((port, payload)) = udp_of(frame.linktype, frame.data) else {
                continue;
            };
            if self.port.is_some_and(|p| p != port) {
                continue;
            }
            let (topic, msg_type) = self.names(port);
            return Some(Ok(Message {
                topic,
                msg_type,
                log_time_ns: frame.stamp_ns,
                msg_index: self.base_index + frame.index,
                data: Cow::Borrowed(payload),
            }));
        }
    }
}
