//! Recording input: writer round-trips (MCAP, db3 with/without metadata.yaml, split bags,
//! pcap/pcapng in all their variants) and bad input, each error checked for what it names.

use labeler::recording::{self, Format, LidarPacket, RecordingError, PACKET_TYPE, SCAN_TYPE};

use crate::common::recording::*;

const IMU: &str = "sensor_msgs/msg/Imu";

/// Two scans (3 + 2 packets) on /velodyne_packets plus an IMU topic interleaved.
fn sample_topics() -> (Vec<Scan>, Vec<TopicData>) {
    let scans = vec![scan(3, 1, "velodyne"), scan(2, 2, "velodyne")];
    let lidar = scans
        .iter()
        .enumerate()
        .map(|(i, s)| (1_000 + 100 * i as u64, cdr_le(s)))
        .collect();
    let imu = (0..4)
        .map(|i| (1_000 + 40 * i, vec![0, 1, 0, 0, i as u8]))
        .collect();
    (
        scans,
        vec![("/velodyne_packets", SCAN_TYPE, lidar), ("/imu", IMU, imu)],
    )
}

fn expected_packets(scans: &[Scan]) -> Vec<(i64, [u8; 1206])> {
    scans
        .iter()
        .flat_map(|s| s.packets.iter().map(|p| (ns(&p.stamp), p.data)))
        .collect()
}

fn packets_of(rec: &recording::Recording) -> Vec<LidarPacket> {
    rec.lidar_packets(None)
        .unwrap()
        .map(|p| p.unwrap())
        .collect()
}

fn check_sample(rec: &recording::Recording, scans: &[Scan]) {
    let got = packets_of(rec);
    let want = expected_packets(scans);
    assert_eq!(got.len(), want.len());
    for (g, (s, d)) in got.iter().zip(&want) {
        assert_eq!(g.stamp_ns, *s);
        assert_eq!(&g.data, d);
    }
    let topics = rec.topics().unwrap();
    let lidar = topics
        .iter()
        .find(|t| t.name == "/velodyne_packets")
        .unwrap();
    assert_eq!((lidar.msg_type.as_str(), lidar.count), (SCAN_TYPE, 2));
    assert_eq!((lidar.first_ns, lidar.last_ns), (Some(1_000), Some(1_100)));
    let imu = topics.iter().find(|t| t.name == "/imu").unwrap();
    assert_eq!((imu.msg_type.as_str(), imu.count), (IMU, 4));
    assert_eq!(
        recording::Recording::time_span_ns(&topics),
        Some((1_000, 1_120))
    );
    // Generic stream: every message in log-time order with dense indexes.
    let all: Vec<_> = rec.messages(None).unwrap().map(|m| m.unwrap()).collect();
    assert_eq!(all.len(), 6);
    assert!(all.windows(2).all(|w| w[0].log_time_ns <= w[1].log_time_ns));
    assert_eq!(
        all.iter().map(|m| m.msg_index).collect::<Vec<_>>(),
        (0..6).collect::<Vec<u64>>()
    );
    let imu_msgs: Vec<_> = rec
        .messages(Some("/imu"))
        .unwrap()
        .map(|m| m.unwrap())
        .collect();
    assert_eq!(imu_msgs.len(), 4);
    assert_eq!(&*imu_msgs[2].data, &[0, 1, 0, 0, 2]);
    assert_eq!(&*imu_msgs[2].msg_type, IMU);
}

#[test]
fn mcap_round_trip() {
    let dir = tempfile::tempdir().unwrap();
    let (scans, topics) = sample_topics();
    let path = dir.path().join("bag.mcap");
    write_mcap(&path, &topics);
    let rec = recording::open(&path).unwrap();
    assert_eq!(rec.format(), Format::Mcap);
    check_sample(&rec, &scans);
}

#[test]
fn db3_round_trip_without_and_with_metadata() {
    let dir = tempfile::tempdir().unwrap();
    let (scans, topics) = sample_topics();
    let path = dir.path().join("bag_0.db3");
    write_db3(&path, &topics);
    let rec = recording::open(&path).unwrap();
    assert_eq!(rec.format(), Format::Db3);
    check_sample(&rec, &scans);
    write_metadata(dir.path(), "sqlite3", &["bag_0.db3"]);
    let rec = recording::open(dir.path()).unwrap();
    assert_eq!(rec.format(), Format::BagFolder);
    check_sample(&rec, &scans);
}

#[test]
fn split_bag_folder_reads_files_in_order_with_running_indexes() {
    let dir = tempfile::tempdir().unwrap();
    let s1 = scan(2, 1, "velodyne");
    let s2 = scan(4, 2, "velodyne");
    let s3 = scan(1, 3, "velodyne");
    write_mcap(
        &dir.path().join("b_0.mcap"),
        &[(
            "/velodyne_packets",
            SCAN_TYPE,
            vec![(10, cdr_le(&s1)), (20, cdr_le(&s2))],
        )],
    );
    write_mcap(
        &dir.path().join("b_1.mcap"),
        &[("/velodyne_packets", SCAN_TYPE, vec![(30, cdr_le(&s3))])],
    );
    // Older rosbag2 prefixed the folder name; both spellings resolve.
    write_metadata(dir.path(), "mcap", &["b_0.mcap", "oldname/b_1.mcap"]);
    let rec = recording::open(dir.path()).unwrap();
    let got = packets_of(&rec);
    let want = expected_packets(&[s1, s2, s3]);
    assert_eq!(got.len(), 7);
    assert!(got
        .iter()
        .zip(&want)
        .all(|(g, w)| g.stamp_ns == w.0 && g.data == w.1));
    let idx: Vec<u64> = got.iter().map(|p| p.msg_index).collect();
    assert_eq!(idx, [0, 0, 1, 1, 1, 1, 2]);
    let t = rec.topics().unwrap();
    assert_eq!(t.len(), 1);
    assert_eq!(
        (t[0].count, t[0].first_ns, t[0].last_ns),
        (3, Some(10), Some(30))
    );
}

#[test]
fn big_endian_cdr_and_single_packet_messages_decode() {
    let dir = tempfile::tempdir().unwrap();
    let s = scan(3, 9, "lidar_be");
    let single: Vec<(u64, Vec<u8>)> = s
        .packets
        .iter()
        .enumerate()
        .map(|(i, p)| (100 + i as u64, cdr_le(p)))
        .collect();
    let path = dir.path().join("be.mcap");
    write_mcap(&path, &[("/scan_be", SCAN_TYPE, vec![(1, cdr_be(&s))])]);
    let got = packets_of(&recording::open(&path).unwrap());
    assert_eq!(got.len(), 3);
    assert!(got
        .iter()
        .zip(&s.packets)
        .all(|(g, p)| g.data == p.data && g.stamp_ns == ns(&p.stamp)));
    let path = dir.path().join("single.db3");
    write_db3(&path, &[("/velodyne_packet", PACKET_TYPE, single)]);
    let got = packets_of(&recording::open(&path).unwrap());
    assert_eq!(got.len(), 3);
    assert_eq!(
        got.iter().map(|p| p.msg_index).collect::<Vec<_>>(),
        [0, 1, 2]
    );
    assert!(got.iter().zip(&s.packets).all(|(g, p)| g.data == p.data));
}

#[test]
fn oracle_agrees_on_random_scans() {
    // Frame ids of every length 0..8 shift the packet array through all paddings.
    for n in 0..4 {
        for id_len in 0..8 {
            let s = scan(n, (n * 8 + id_len) as u32, &"f".repeat(id_len));
            for bytes in [cdr_le(&s), cdr_be(&s)] {
                let view = recording::ScanView::parse(&bytes).unwrap();
                assert_same(&s, &view);
            }
        }
    }
}

fn datagrams() -> (Vec<[u8; 1206]>, Vec<Vec<u8>>) {
    let packets: Vec<[u8; 1206]> = scan(4, 5, "x").packets.iter().map(|p| p.data).collect();
    let frames = vec![
        udp_frame(Link::Ethernet, 2368, &packets[0]),
        tcp_frame(2368),
        udp_frame(Link::Vlan, 2368, &packets[1]),
        udp_frame(
            Link::Ethernet,
            8308,
            &position_payload(1_234_567, "$GPRMC,000001,A*00\r\n"),
        ),
        udp_frame(Link::Ipv6, 2368, &packets[2]),
        udp_frame(Link::Ethernet, 9999, b"other"),
        udp_frame(Link::Ethernet, 2368, &packets[3]),
    ];
    (packets, frames)
}

fn check_capture(rec: &recording::Recording, packets: &[[u8; 1206]], stamps_ns: &[i64]) {
    let got = packets_of(rec);
    assert_eq!(got.len(), 4);
    assert!(got.iter().zip(packets).all(|(g, p)| &g.data == p));
    assert_eq!(
        got.iter().map(|p| p.msg_index).collect::<Vec<_>>(),
        [0, 2, 4, 6]
    );
    let want: Vec<i64> = [0, 2, 4, 6].iter().map(|&i| stamps_ns[i]).collect();
    assert_eq!(got.iter().map(|p| p.stamp_ns).collect::<Vec<_>>(), want);
    let pos: Vec<_> = rec
        .position_packets()
        .unwrap()
        .map(|p| p.unwrap())
        .collect();
    assert_eq!(pos.len(), 1);
    assert_eq!(pos[0].nmea, "$GPRMC,000001,A*00");
    assert_eq!(
        (pos[0].toh_us, pos[0].stamp_ns, pos[0].msg_index),
        (1_234_567, stamps_ns[3], 3)
    );
    let topics = rec.topics().unwrap();
    let summary: Vec<(&str, &str, u64)> = topics
        .iter()
        .map(|t| (t.name.as_str(), t.msg_type.as_str(), t.count))
        .collect();
    assert_eq!(
        summary,
        [
            ("udp/2368", "velodyne/data", 4),
            ("udp/8308", "velodyne/position", 1),
            ("udp/9999", "udp", 1),
            ("non-udp", "other", 1)
        ]
    );
}

#[test]
fn pcapng_round_trip_both_byte_orders_and_resolutions() {
    let dir = tempfile::tempdir().unwrap();
    let (packets, frames) = datagrams();
    for (big_endian, tsresol, units) in
        [(false, 9u8, 1u64), (true, 6, 1_000), (false, 0x80 | 20, 0)]
    {
        let base_s = 1_700_000_000u64;
        let ticks: Vec<u64> = (0..frames.len() as u64)
            .map(|i| match tsresol {
                9 | 6 => (base_s * 1_000_000_000 + i * 1_327_001) / units,
                _ => (base_s << 20) + i * 1024, // 2^-20 s ticks
            })
            .collect();
        let stamps: Vec<i64> = ticks
            .iter()
            .map(|&t| match tsresol {
                9 | 6 => (t * units) as i64,
                _ => ((t as u128 * 1_000_000_000) >> 20) as i64,
            })
            .collect();
        let blocks: Vec<(u64, Vec<u8>)> =
            ticks.iter().copied().zip(frames.iter().cloned()).collect();
        let path = dir
            .path()
            .join(format!("cap_{big_endian}_{tsresol}.pcapng"));
        std::fs::write(&path, pcapng_section(big_endian, 1, tsresol, &blocks)).unwrap();
        let rec = recording::open(&path).unwrap();
        assert_eq!(rec.format(), Format::PcapNg);
        check_capture(&rec, &packets, &stamps);
    }
}

#[test]
fn classic_pcap_round_trip_all_magics() {
    let dir = tempfile::tempdir().unwrap();
    let (packets, frames) = datagrams();
    for big_endian in [false, true] {
        for nanos in [false, true] {
            let recs: Vec<(u32, u32, Vec<u8>)> = frames
                .iter()
                .enumerate()
                .map(|(i, f)| (1_700_000_000, 1000 + i as u32 * 7, f.clone()))
                .collect();
            let stamps: Vec<i64> = recs
                .iter()
                .map(|(s, f, _)| {
                    *s as i64 * 1_000_000_000 + *f as i64 * if nanos { 1 } else { 1000 }
                })
                .collect();
            let path = dir.path().join(format!("cap_{big_endian}_{nanos}.pcap"));
            std::fs::write(&path, pcap_file(big_endian, nanos, 1, &recs)).unwrap();
            let rec = recording::open(&path).unwrap();
            assert_eq!(rec.format(), Format::Pcap);
            check_capture(&rec, &packets, &stamps);
        }
    }
}

#[test]
fn pcap_link_types_sll_sll2_raw_ip() {
    let dir = tempfile::tempdir().unwrap();
    let packet = scan(1, 3, "x").packets[0].data;
    let eth = udp_frame(Link::Ethernet, 2368, &packet);
    let ip = eth[14..].to_vec();
    // SLL: packet type, ARPHRD, addr len, 8-byte addr, protocol (16 bytes).
    let mut sll = vec![0, 0, 0, 1, 0, 6];
    sll.extend([0; 8]);
    sll.extend([0x08, 0x00]);
    sll.extend(&ip);
    // SLL2: protocol, reserved, ifindex, ARPHRD, packet type, addr len, 8-byte addr (20 bytes).
    let mut sll2 = vec![0x08, 0x00, 0, 0, 0, 0, 0, 2, 0, 1, 0, 6];
    sll2.extend([0; 8]);
    sll2.extend(&ip);
    for (linktype, frame) in [(113u32, sll), (276, sll2), (101, ip.clone()), (228, ip)] {
        let path = dir.path().join(format!("link{linktype}.pcap"));
        std::fs::write(&path, pcap_file(false, false, linktype, &[(1, 2, frame)])).unwrap();
        let got = packets_of(&recording::open(&path).unwrap());
        assert_eq!(got.len(), 1, "link type {linktype}");
        assert_eq!(got[0].data, packet);
    }
}

#[test]
fn configured_data_port_is_used() {
    let dir = tempfile::tempdir().unwrap();
    let packet = scan(1, 4, "x").packets[0].data;
    let path = dir.path().join("port.pcap");
    let frames = vec![(1, 0, udp_frame(Link::Ethernet, 2370, &packet))];
    std::fs::write(&path, pcap_file(false, false, 1, &frames)).unwrap();
    let err = recording::open(&path)
        .unwrap()
        .lidar_packets(None)
        .unwrap_err();
    assert!(
        matches!(
            err,
            RecordingError::NoLidarTopic {
                data_port: 2368,
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("udp/2370 [udp]"), "{err}");
    let config = recording::RecordingConfig {
        data_port: 2370,
        ..Default::default()
    };
    let rec = recording::open_with(&path, &config).unwrap();
    assert_eq!(packets_of(&rec).len(), 1);
    // Naming the port as a topic works without the config too.
    let rec = recording::open(&path).unwrap();
    assert_eq!(rec.lidar_packets(Some("udp/2370")).unwrap().count(), 1);
}

// ---- bad input ------------------------------------------------------------------------

fn open_err(path: &std::path::Path) -> String {
    recording::open(path).unwrap_err().to_string()
}

#[test]
fn empty_and_unknown_files_say_what_they_found() {
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    let e = open_err(&empty);
    assert!(e.contains("empty.mcap") && e.contains("empty"), "{e}");
    let junk = dir.path().join("junk.bin");
    std::fs::write(&junk, b"PK\x03\x04zipzip").unwrap();
    let e = open_err(&junk);
    assert!(e.contains("junk.bin") && e.contains("50 4b 03 04"), "{e}");
    let zst = dir.path().join("bag_0.db3.zstd");
    std::fs::write(&zst, [0x28, 0xb5, 0x2f, 0xfd, 0, 0]).unwrap();
    let e = open_err(&zst);
    assert!(e.contains("bag_0.db3.zstd") && e.contains("zstd"), "{e}");
    let missing = dir.path().join("nope.db3");
    assert!(open_err(&missing).contains("nope.db3"));
    // A folder without metadata.yaml
    let e = open_err(dir.path());
    assert!(e.contains("metadata.yaml"), "{e}");
}

#[test]
fn bad_metadata_names_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    write_metadata(dir.path(), "sqlite3", &["missing_0.db3"]);
    let e = open_err(dir.path());
    assert!(
        e.contains("missing_0.db3") && e.contains("metadata.yaml"),
        "{e}"
    );
    write_metadata(dir.path(), "rosbag_v2_fancy", &["x.db3"]);
    let e = open_err(dir.path());
    assert!(e.contains("rosbag_v2_fancy"), "{e}");
    write_metadata(dir.path(), "sqlite3", &["x.db3"]);
    let meta = std::fs::read_to_string(dir.path().join("metadata.yaml")).unwrap();
    let meta = meta.replace("compression_mode: \"\"", "compression_mode: MESSAGE");
    std::fs::write(dir.path().join("metadata.yaml"), meta).unwrap();
    let e = open_err(dir.path());
    assert!(e.contains("MESSAGE"), "{e}");
    std::fs::write(dir.path().join("metadata.yaml"), "just: [text").unwrap();
    let e = open_err(dir.path());
    assert!(e.contains("metadata.yaml"), "{e}");
}

#[test]
fn truncated_mcap_ends_the_stream_with_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let (_, topics) = sample_topics();
    let path = dir.path().join("full.mcap");
    write_mcap(&path, &topics);
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let rec = recording::open(&cut).unwrap();
    let mut it = rec.lidar_packets(Some("/velodyne_packets")).unwrap();
    let items: Vec<_> = it.by_ref().collect();
    let last = items.last().unwrap().as_ref().unwrap_err();
    assert!(last.is_fatal());
    let text = last.to_string();
    assert!(
        text.contains("cut.mcap") && text.contains("message"),
        "{text}"
    );
    assert!(it.stats().truncated);
    assert_eq!(it.next().map(|r| r.is_ok()), None);
}

#[test]
fn truncated_pcap_reports_frame_and_byte() {
    let dir = tempfile::tempdir().unwrap();
    let (_, frames) = datagrams();
    let recs: Vec<(u32, u32, Vec<u8>)> = frames.into_iter().map(|f| (1, 0, f)).collect();
    let bytes = pcap_file(false, false, 1, &recs);
    let path = dir.path().join("cut.pcap");
    std::fs::write(&path, &bytes[..bytes.len() - 100]).unwrap();
    let rec = recording::open(&path).unwrap();
    let items: Vec<_> = rec.lidar_packets(None).unwrap().collect();
    assert_eq!(items.iter().filter(|r| r.is_ok()).count(), 3);
    let e = items.last().unwrap().as_ref().unwrap_err().to_string();
    assert!(
        e.contains("cut.pcap") && e.contains("frame 6") && e.contains("truncated"),
        "{e}"
    );
    // pcapng cut inside a block
    let blocks: Vec<(u64, Vec<u8>)> = recs_for_ng();
    let ng = pcapng_section(false, 1, 9, &blocks);
    let path = dir.path().join("cut.pcapng");
    std::fs::write(&path, &ng[..ng.len() - 10]).unwrap();
    let rec = recording::open(&path).unwrap();
    let items: Vec<_> = rec.messages(None).unwrap().collect();
    let e = items.last().unwrap().as_ref().unwrap_err().to_string();
    assert!(e.contains("cut.pcapng") && e.contains("truncated"), "{e}");
}

fn recs_for_ng() -> Vec<(u64, Vec<u8>)> {
    datagrams().1.into_iter().map(|f| (1, f)).collect()
}

#[test]
fn bag_without_velodyne_data_lists_its_topics() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("imu.db3");
    write_db3(&path, &[("/imu", IMU, vec![(1, vec![0, 1, 0, 0])])]);
    let e = recording::open(&path)
        .unwrap()
        .lidar_packets(None)
        .unwrap_err();
    let text = e.to_string();
    assert!(matches!(e, RecordingError::NoLidarTopic { .. }));
    assert!(
        text.contains("imu.db3") && text.contains("/imu [sensor_msgs/msg/Imu]"),
        "{text}"
    );
    // An empty bag: no topics at all.
    let path = dir.path().join("empty.mcap");
    write_mcap(&path, &[]);
    let rec = recording::open(&path).unwrap();
    assert!(rec.topics().unwrap().is_empty());
    let text = rec.lidar_packets(None).unwrap_err().to_string();
    assert!(text.contains("no topics"), "{text}");
    // Asking for a topic that is absent, or of the wrong type.
    let rec = recording::open(dir.path().join("imu.db3")).unwrap();
    let text = rec.lidar_packets(Some("/points")).unwrap_err().to_string();
    assert!(
        text.contains("\"/points\"") && text.contains("/imu"),
        "{text}"
    );
    let text = rec.lidar_packets(Some("/imu")).unwrap_err().to_string();
    assert!(
        text.contains("sensor_msgs/msg/Imu") && text.contains(SCAN_TYPE),
        "{text}"
    );
    assert!(rec.messages(Some("/nope")).is_err());
    assert!(rec
        .position_packets()
        .unwrap_err()
        .to_string()
        .contains("sqlite3"));
}

#[test]
fn two_velodyne_topics_are_ambiguous() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("two.mcap");
    let s = cdr_le(&scan(1, 1, "v"));
    write_mcap(
        &path,
        &[
            ("/front/velodyne_packets", SCAN_TYPE, vec![(1, s.clone())]),
            ("/rear/velodyne_packets", SCAN_TYPE, vec![(2, s)]),
        ],
    );
    let rec = recording::open(&path).unwrap();
    let e = rec.lidar_packets(None).unwrap_err().to_string();
    assert!(
        e.contains("2 Velodyne topics")
            && e.contains("/front/velodyne_packets")
            && e.contains("/rear/velodyne_packets"),
        "{e}"
    );
    assert_eq!(
        rec.lidar_packets(Some("/rear/velodyne_packets"))
            .unwrap()
            .count(),
        1
    );
}

#[test]
fn corrupt_messages_are_counted_skips_naming_file_and_index() {
    let dir = tempfile::tempdir().unwrap();
    let good = cdr_le(&scan(2, 1, "velodyne"));
    // Short buffer: cut inside the second packet.
    let short = good[..good.len() - 600].to_vec();
    // Sequence length larger than the data.
    let mut long = good.clone();
    let count_at = 4 + 8 + 4 + "velodyne\0".len() + 3; // header, stamp, string, padding to 4
    assert_eq!(&long[count_at..count_at + 4], &2u32.to_le_bytes());
    long[count_at..count_at + 4].copy_from_slice(&1_000_000u32.to_le_bytes());
    // Not CDR at all.
    let junk = vec![7, 7, 7, 7, 7];
    let path = dir.path().join("corrupt.db3");
    write_db3(
        &path,
        &[(
            "/velodyne_packets",
            SCAN_TYPE,
            vec![
                (1, good.clone()),
                (2, short),
                (3, long),
                (4, junk),
                (5, good),
            ],
        )],
    );
    let rec = recording::open(&path).unwrap();
    let mut it = rec.lidar_packets(None).unwrap();
    let items: Vec<_> = it.by_ref().collect();
    assert_eq!(items.iter().filter(|r| r.is_ok()).count(), 4);
    let errs: Vec<String> = items
        .iter()
        .filter_map(|r| r.as_ref().err())
        .map(|e| e.to_string())
        .collect();
    assert_eq!(errs.len(), 3);
    for (e, idx) in errs.iter().zip([1, 2, 3]) {
        assert!(
            e.contains("corrupt.db3") && e.contains(&format!("message {idx} ")),
            "{e}"
        );
        assert!(e.contains("/velodyne_packets"), "{e}");
    }
    assert!(
        errs[0].contains("2 elements") || errs[0].contains("claims 2"),
        "{}",
        errs[0]
    );
    assert!(errs[1].contains("1000000"), "{}", errs[1]);
    assert!(errs[2].contains("encapsulation"), "{}", errs[2]);
    let stats = it.stats();
    assert_eq!(
        (stats.messages, stats.errors, stats.truncated),
        (5, 3, false)
    );
    assert_eq!(it.packets(), 4);
}

#[test]
fn wrong_size_packet_arrays_are_rejected() {
    let dir = tempfile::tempdir().unwrap();
    // A VelodynePacket whose data array is 1000 bytes, not 1206.
    let mut short_packet = cdr_le(&Time { sec: 1, nanosec: 2 });
    short_packet.extend([0u8; 1000]);
    let path = dir.path().join("packets.mcap");
    write_mcap(
        &path,
        &[("/velodyne_packet", PACKET_TYPE, vec![(1, short_packet)])],
    );
    let rec = recording::open(&path).unwrap();
    let items: Vec<_> = rec.lidar_packets(None).unwrap().collect();
    let e = items[0].as_ref().unwrap_err().to_string();
    assert!(
        e.contains("packets.mcap")
            && e.contains("message 0")
            && e.contains("1206")
            && e.contains("1000"),
        "{e}"
    );
    // A UDP datagram of the wrong size on the data port.
    let path = dir.path().join("small.pcap");
    let frames = vec![(1, 0, udp_frame(Link::Ethernet, 2368, &[0u8; 100]))];
    std::fs::write(&path, pcap_file(false, false, 1, &frames)).unwrap();
    let rec = recording::open(&path).unwrap();
    let e = rec
        .lidar_packets(None)
        .unwrap()
        .next()
        .unwrap()
        .unwrap_err();
    assert!(!e.is_fatal());
    let e = e.to_string();
    assert!(
        e.contains("small.pcap")
            && e.contains("frame 0")
            && e.contains("100 bytes")
            && e.contains("1206"),
        "{e}"
    );
}

#[test]
fn bad_position_packets_are_skips() {
    let dir = tempfile::tempdir().unwrap();
    let frames = vec![
        (1, 0, udp_frame(Link::Ethernet, 8308, &[0u8; 100])),
        (1, 1, udp_frame(Link::Ethernet, 8308, &[0u8; 512])),
        (
            1,
            2,
            udp_frame(Link::Ethernet, 8308, &position_payload(5, "$GPRMC,1*00")),
        ),
    ];
    let path = dir.path().join("pos.pcap");
    std::fs::write(&path, pcap_file(false, false, 1, &frames)).unwrap();
    let items: Vec<_> = recording::open(&path)
        .unwrap()
        .position_packets()
        .unwrap()
        .collect();
    let e0 = items[0].as_ref().unwrap_err().to_string();
    assert!(
        e0.contains("frame 0") && e0.contains("100 bytes") && e0.contains("512"),
        "{e0}"
    );
    let e1 = items[1].as_ref().unwrap_err().to_string();
    assert!(e1.contains("frame 1") && e1.contains("206"), "{e1}");
    assert_eq!(items[2].as_ref().unwrap().nmea, "$GPRMC,1*00");
}

#[test]
fn truncated_db3_is_an_error_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let msgs: Vec<(u64, Vec<u8>)> = (0..20)
        .map(|i| (i, cdr_le(&scan(3, i as u32, "velodyne"))))
        .collect();
    let path = dir.path().join("full.db3");
    write_db3(&path, &[("/velodyne_packets", SCAN_TYPE, msgs)]);
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("cut.db3");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    // Either open or the stream fails; whichever does names the file and stops cleanly.
    let err = match recording::open(&cut) {
        Err(e) => e,
        Ok(rec) => match rec.lidar_packets(None) {
            Err(e) => e,
            Ok(it) => it
                .filter_map(Result::err)
                .last()
                .expect("a stream over a truncated db3 must report an error"),
        },
    };
    let text = err.to_string();
    assert!(text.contains("cut.db3"), "{text}");
}
