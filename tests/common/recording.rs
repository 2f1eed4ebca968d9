//! Shared by the recording tests: serde mirror of velodyne_msgs for the `cdr` crate oracle,
//! and builders of small recordings.
#![allow(dead_code)]

use labeler::recording::ScanView;
use serde::{Deserialize, Serialize};
use serde_big_array::BigArray;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Packet {
    pub stamp: Time,
    #[serde(with = "BigArray")]
    pub data: [u8; 1206],
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scan {
    pub header: Header,
    pub packets: Vec<Packet>,
}

/// A ROS time in nanoseconds.
pub fn ns(t: &Time) -> i64 {
    i64::from(t.sec) * 1_000_000_000 + i64::from(t.nanosec)
}

pub fn assert_same(oracle: &Scan, view: &ScanView<'_>) {
    assert_eq!(view.stamp_ns, ns(&oracle.header.stamp));
    assert_eq!(view.frame_id, oracle.header.frame_id);
    assert_eq!(view.len(), oracle.packets.len());
    for (i, p) in oracle.packets.iter().enumerate() {
        let (stamp, data) = view.packet(i).unwrap();
        assert_eq!(stamp, ns(&p.stamp), "packet {i}");
        assert_eq!(data, &p.data, "packet {i}");
    }
}

// ---- builders -------------------------------------------------------------------------

use std::path::Path;

/// A scan of `n` packets whose bytes and stamps derive from `seed`.
pub fn scan(n: usize, seed: u32, frame_id: &str) -> Scan {
    let packets = (0..n)
        .map(|i| {
            let mut data = [0u8; 1206];
            for (k, b) in data.iter_mut().enumerate() {
                *b = (k as u32)
                    .wrapping_mul(31)
                    .wrapping_add(seed)
                    .wrapping_add(i as u32) as u8;
            }
            Packet {
                stamp: Time {
                    sec: 1_700_000_000 + seed as i32,
                    nanosec: (i as u32) * 1_327_000,
                },
                data,
            }
        })
        .collect();
    Scan {
        header: Header {
            stamp: Time {
                sec: 1_700_000_000 + seed as i32,
                nanosec: 999,
            },
            frame_id: frame_id.to_string(),
        },
        packets,
    }
}

pub fn cdr_le<T: Serialize>(v: &T) -> Vec<u8> {
    cdr::serialize::<_, _, cdr::CdrLe>(v, cdr::Infinite).unwrap()
}

pub fn cdr_be<T: Serialize>(v: &T) -> Vec<u8> {
    cdr::serialize::<_, _, cdr::CdrBe>(v, cdr::Infinite).unwrap()
}

/// (topic, type, messages as (log time ns, CDR bytes)).
pub type TopicData = (&'static str, &'static str, Vec<(u64, Vec<u8>)>);

/// An MCAP file as rosbag2 writes it: profile ros2, ros2msg schemas, cdr messages.
pub fn write_mcap(path: &Path, topics: &[TopicData]) {
    let file = std::io::BufWriter::new(std::fs::File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new()
        .profile("ros2")
        .compression(Some(mcap::Compression::Zstd))
        .chunk_size(Some(64 * 1024))
        .create(file)
        .unwrap();
    let mut msgs = Vec::new();
    for (topic, ty, data) in topics {
        let schema = w
            .add_schema(ty, "ros2msg", b"# definition omitted\n")
            .unwrap();
        let ch = w
            .add_channel(schema, topic, "cdr", &Default::default())
            .unwrap();
        for (t, d) in data {
            msgs.push((*t, ch, d));
        }
    }
    msgs.sort_by_key(|(t, _, _)| *t);
    for (seq, (t, ch, d)) in msgs.into_iter().enumerate() {
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: seq as u32,
                log_time: t,
                publish_time: t,
            },
            d,
        )
        .unwrap();
    }
    w.finish().unwrap();
}

/// A rosbag2 sqlite3 file with the Humble schema.
pub fn write_db3(path: &Path, topics: &[TopicData]) {
    let conn = rusqlite::Connection::open(path).unwrap();
    conn.execute_batch(
        "CREATE TABLE schema(schema_version INTEGER PRIMARY KEY,ros_distro TEXT NOT NULL);
         INSERT INTO schema VALUES (3, 'humble');
         CREATE TABLE metadata(id INTEGER PRIMARY KEY,metadata_version INTEGER NOT NULL,metadata TEXT NOT NULL);
         CREATE TABLE topics(id INTEGER PRIMARY KEY,name TEXT NOT NULL,type TEXT NOT NULL,serialization_format TEXT NOT NULL,offered_qos_profiles TEXT NOT NULL);
         CREATE TABLE messages(id INTEGER PRIMARY KEY,topic_id INTEGER NOT NULL,timestamp INTEGER NOT NULL, data BLOB NOT NULL);
         CREATE INDEX timestamp_idx ON messages (timestamp ASC);",
    )
    .unwrap();
    let mut rows = Vec::new();
    for (i, (topic, ty, data)) in topics.iter().enumerate() {
        conn.execute(
            "INSERT INTO topics VALUES (?1, ?2, ?3, 'cdr', '')",
            rusqlite::params![i as i64 + 1, topic, ty],
        )
        .unwrap();
        for (t, d) in data {
            rows.push((*t, i as i64 + 1, d));
        }
    }
    rows.sort_by_key(|(t, _, _)| *t);
    let tx = conn.unchecked_transaction().unwrap();
    for (t, id, d) in rows {
        tx.execute(
            "INSERT INTO messages (topic_id, timestamp, data) VALUES (?1, ?2, ?3)",
            rusqlite::params![id, t as i64, d],
        )
        .unwrap();
    }
    tx.commit().unwrap();
}

pub fn write_metadata(folder: &Path, storage: &str, files: &[&str]) {
    let list: String = files.iter().map(|f| format!("    - {f}\n")).collect();
    let text = format!(
        "rosbag2_bagfile_information:\n  version: 5\n  storage_identifier: {storage}\n  \
         duration:\n    nanoseconds: 1\n  starting_time:\n    nanoseconds_since_epoch: 1\n  \
         message_count: 0\n  topics_with_message_count: []\n  compression_format: \"\"\n  \
         compression_mode: \"\"\n  relative_file_paths:\n{list}"
    );
    std::fs::write(folder.join("metadata.yaml"), text).unwrap();
}

// ---- network frames -------------------------------------------------------------------

pub enum Link {
    Ethernet,
    Vlan,
    Ipv6,
}

/// An Ethernet frame (optionally VLAN-tagged, optionally IPv6) carrying one UDP datagram.
pub fn udp_frame(link: Link, dst_port: u16, payload: &[u8]) -> Vec<u8> {
    use etherparse::PacketBuilder;
    let mac_a = [0x60, 0x76, 0x88, 0x20, 0x12, 0x6e];
    let mac_b = [0xff; 6];
    let mut out = Vec::new();
    match link {
        Link::Ethernet => PacketBuilder::ethernet2(mac_a, mac_b)
            .ipv4([192, 168, 1, 201], [255, 255, 255, 255], 64)
            .udp(2368, dst_port)
            .write(&mut out, payload)
            .unwrap(),
        Link::Vlan => PacketBuilder::ethernet2(mac_a, mac_b)
            .single_vlan(etherparse::VlanId::try_new(7).unwrap())
            .ipv4([192, 168, 1, 201], [255, 255, 255, 255], 64)
            .udp(2368, dst_port)
            .write(&mut out, payload)
            .unwrap(),
        Link::Ipv6 => PacketBuilder::ethernet2(mac_a, mac_b)
            .ipv6([0xfe; 16], [0xff; 16], 64)
            .udp(2368, dst_port)
            .write(&mut out, payload)
            .unwrap(),
    }
    out
}

/// A TCP frame: traffic the reader must ignore.
pub fn tcp_frame(dst_port: u16) -> Vec<u8> {
    let mut out = Vec::new();
    etherparse::PacketBuilder::ethernet2([1; 6], [2; 6])
        .ipv4([10, 0, 0, 1], [10, 0, 0, 2], 64)
        .tcp(5000, dst_port, 1, 1000)
        .write(&mut out, b"not lidar")
        .unwrap();
    out
}

/// One pcapng section: SHB, one IDB (`linktype`, `if_tsresol` code), EPBs.
pub fn pcapng_section(
    big_endian: bool,
    linktype: u16,
    tsresol: u8,
    frames: &[(u64, Vec<u8>)],
) -> Vec<u8> {
    let u16b = |v: u16| {
        if big_endian {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    };
    let u32b = |v: u32| {
        if big_endian {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    };
    let block = |ty: u32, body: &[u8]| {
        let mut b = body.to_vec();
        while !b.len().is_multiple_of(4) {
            b.push(0);
        }
        let len = 12 + b.len() as u32;
        let mut out = Vec::new();
        out.extend(u32b(ty));
        out.extend(u32b(len));
        out.extend(b);
        out.extend(u32b(len));
        out
    };
    let mut out = Vec::new();
    let mut shb = Vec::new();
    shb.extend(u32b(0x1A2B_3C4D));
    shb.extend(u16b(1));
    shb.extend(u16b(0));
    shb.extend([0xFF; 8]); // section length unknown
    out.extend(block(0x0A0D_0D0A, &shb));
    let mut idb = Vec::new();
    idb.extend(u16b(linktype));
    idb.extend(u16b(0));
    idb.extend(u32b(0)); // snaplen
    idb.extend(u16b(9)); // if_tsresol
    idb.extend(u16b(1));
    idb.extend([tsresol, 0, 0, 0]);
    idb.extend(u16b(0)); // opt_endofopt
    idb.extend(u16b(0));
    out.extend(block(1, &idb));
    for (ticks, data) in frames {
        let mut epb = Vec::new();
        epb.extend(u32b(0));
        epb.extend(u32b((ticks >> 32) as u32));
        epb.extend(u32b(*ticks as u32));
        epb.extend(u32b(data.len() as u32));
        epb.extend(u32b(data.len() as u32));
        epb.extend(data);
        out.extend(block(6, &epb));
    }
    out
}

/// A classic pcap file; `nanos` picks the a1b23c4d magic, `big_endian` the byte order.
pub fn pcap_file(
    big_endian: bool,
    nanos: bool,
    linktype: u32,
    frames: &[(u32, u32, Vec<u8>)],
) -> Vec<u8> {
    let u16b = |v: u16| {
        if big_endian {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    };
    let u32b = |v: u32| {
        if big_endian {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    };
    let mut out = Vec::new();
    out.extend(u32b(if nanos { 0xa1b2_3c4d } else { 0xa1b2_c3d4 }));
    out.extend(u16b(2));
    out.extend(u16b(4));
    out.extend(u32b(0));
    out.extend(u32b(0));
    out.extend(u32b(65535));
    out.extend(u32b(linktype));
    for (sec, frac, data) in frames {
        out.extend(u32b(*sec));
        out.extend(u32b(*frac));
        out.extend(u32b(data.len() as u32));
        out.extend(u32b(data.len() as u32));
        out.extend(data);
    }
    out
}

/// A 512-byte position packet carrying `nmea` at byte 206 and `toh_us` at byte 198.
pub fn position_payload(toh_us: u32, nmea: &str) -> Vec<u8> {
    let mut p = vec![0u8; 512];
    p[198..202].copy_from_slice(&toh_us.to_le_bytes());
    p[206..206 + nmea.len()].copy_from_slice(nmea.as_bytes());
    p
}
