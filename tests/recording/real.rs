//! Recording input against real captures in the real-data folder (skipped when absent).

use std::path::PathBuf;

use labeler::recording::{self, Format, LidarPacket, SCAN_TYPE};

use crate::common::recording as support;

/// `<real data>/velodyne/<name>` (see `common::real`).
fn real(name: &str) -> Option<PathBuf> {
    crate::common::real(&format!("velodyne/{name}"))
}

fn all_packets(rec: &recording::Recording) -> Vec<LidarPacket> {
    let mut it = rec.lidar_packets(None).unwrap();
    let packets: Vec<LidarPacket> = it.by_ref().map(|p| p.unwrap()).collect();
    assert_eq!(it.stats().errors, 0);
    packets
}

#[test]
fn nebula_mcap_and_db3_hold_the_same_603_packets() {
    let (Some(mcap), Some(db3)) = (
        real("nebula_vlp16_dual.mcap"),
        real("nebula_vlp16_dual.db3"),
    ) else {
        return;
    };
    let a = recording::open(&mcap).unwrap();
    let b = recording::open(&db3).unwrap();
    assert_eq!(a.format(), Format::Mcap);
    assert_eq!(b.format(), Format::Db3);
    for rec in [&a, &b] {
        let topics = rec.topics().unwrap();
        let t = topics
            .iter()
            .find(|t| t.name == "/velodyne_packets")
            .unwrap_or_else(|| panic!("no /velodyne_packets in {topics:?}"));
        assert_eq!(t.msg_type, SCAN_TYPE);
        assert_eq!(t.count, 4);
        assert_eq!(t.first_ns, Some(1_673_400_471_837_873_222));
        assert_eq!(t.last_ns, Some(1_673_400_472_138_016_708));
    }
    let pa = all_packets(&a);
    let pb = all_packets(&b);
    assert_eq!(pa.len(), 603);
    assert_eq!(pb.len(), 603);
    for (x, y) in pa.iter().zip(&pb) {
        assert_eq!(x.stamp_ns, y.stamp_ns);
        assert_eq!(x.msg_index, y.msg_index);
        assert_eq!(x.data, y.data);
    }
    // Every packet is a VLP-16 dual-return packet (product 0x22, mode 0x39), flags FF EE.
    for p in &pa {
        assert_eq!(&p.data[..2], &[0xFF, 0xEE]);
        assert_eq!(p.data[1204], 0x39);
        assert_eq!(p.data[1205], 0x22);
    }
    // Four messages, packets grouped by message index 0..=3, 151+151+151+150.
    let per_msg: Vec<usize> = (0..4)
        .map(|i| pa.iter().filter(|p| p.msg_index == i).count())
        .collect();
    assert_eq!(per_msg, [151, 151, 151, 150]);
    // The first packet stamp, read by hand from the stored bytes (sec 0x63BE1097).
    assert_eq!(
        pa[0].stamp_ns,
        0x63BE_1097_i64 * 1_000_000_000 + 0x2BF9_5F5E
    );
}

#[test]
fn nebula_messages_decode_like_the_serde_cdr_oracle() {
    let Some(db3) = real("nebula_vlp16_dual.db3") else {
        return;
    };
    let rec = recording::open(&db3).unwrap();
    let mut n = 0;
    for m in rec.messages(Some("/velodyne_packets")).unwrap() {
        let m = m.unwrap();
        let oracle: support::Scan = cdr::deserialize(&m.data).unwrap();
        let view = recording::ScanView::parse(&m.data).unwrap();
        support::assert_same(&oracle, &view);
        n += 1;
    }
    assert_eq!(n, 4);
}

#[test]
fn vlp16_pcap_has_84_data_packets() {
    let Some(path) = real("vlp16_sample.pcap") else {
        return;
    };
    let rec = recording::open(&path).unwrap();
    assert_eq!(rec.format(), Format::Pcap);
    let topics = rec.topics().unwrap();
    let data = topics.iter().find(|t| t.name == "udp/2368").unwrap();
    assert_eq!(data.msg_type, "velodyne/data");
    assert_eq!(data.count, 84);
    let packets = all_packets(&rec);
    assert_eq!(packets.len(), 84);
    // This capture stamps frames in batches of 12 (same capture time), so capture stamps only
    // never decrease; the sensor's own µs clock (bytes 1200..1204) strictly increases.
    assert!(packets.windows(2).all(|w| w[0].stamp_ns <= w[1].stamp_ns));
    let toh = |p: &LidarPacket| u32::from_le_bytes(p.data[1200..1204].try_into().unwrap());
    assert!(packets.windows(2).all(|w| toh(&w[0]) < toh(&w[1])));
    assert!(packets
        .iter()
        .all(|p| p.data[1205] == 0x22 && p.data[1204] == 0x37));
    // 0.11 s capture (README)
    let span = packets[83].stamp_ns - packets[0].stamp_ns;
    assert!((100_000_000..120_000_000).contains(&span), "{span}");
}

#[test]
fn hdl32e_pcap_has_91_data_and_9_position_packets() {
    let Some(path) = real("hdl32e_sample.pcap") else {
        return;
    };
    let rec = recording::open(&path).unwrap();
    let packets = all_packets(&rec);
    assert_eq!(packets.len(), 91);
    assert!(packets.windows(2).all(|w| w[0].stamp_ns < w[1].stamp_ns));
    assert!(packets.iter().all(|p| p.data[1205] == 0x21));
    let mut it = rec.position_packets().unwrap();
    let pos: Vec<_> = it.by_ref().map(|p| p.unwrap()).collect();
    assert_eq!(it.stats().errors, 0);
    assert_eq!(pos.len(), 9);
    assert!(pos.windows(2).all(|w| w[0].stamp_ns < w[1].stamp_ns));
    for p in &pos {
        assert!(p.nmea.starts_with("$GPRMC,"), "{:?}", p.nmea);
        // NMEA checksum: XOR of the bytes between '$' and '*'.
        let (body, sum) = p.nmea[1..].split_once('*').unwrap();
        let x = body.bytes().fold(0u8, |a, b| a ^ b);
        assert_eq!(u8::from_str_radix(sum, 16).unwrap(), x, "{}", p.nmea);
        // Sensor clock (µs past the hour) agrees with the sentence's mm:ss to the second.
        let hhmmss = &p.nmea[7..13];
        let mmss_s: u32 =
            hhmmss[2..4].parse::<u32>().unwrap() * 60 + hhmmss[4..6].parse::<u32>().unwrap();
        assert!(
            (p.toh_us / 1_000_000).abs_diff(mmss_s) <= 1,
            "{} vs {}",
            p.toh_us,
            p.nmea
        );
    }
    let topics = rec.topics().unwrap();
    let pos_topic = topics.iter().find(|t| t.name == "udp/8308").unwrap();
    assert_eq!(
        (pos_topic.msg_type.as_str(), pos_topic.count),
        ("velodyne/position", 9)
    );
}

#[test]
fn chunk_skipping_on_the_rosbag2_mcap_reads_what_it_must() {
    let Some(mcap) = real("nebula_vlp16_dual.mcap") else {
        return;
    };
    let rec = recording::open(&mcap).unwrap();
    let want = all_packets(&rec);
    let keep = |_: &str, ty: &str| !recording::Recording::is_lidar_type(ty);
    let kept = rec.messages_kept(&keep).unwrap();
    assert!(kept.indexed, "the rosbag2 writer's MCAP has a chunk index");
    let read = |skip: &dyn Fn(i64, i64) -> bool| {
        let mut it = rec.lidar_packets_skipping(None, skip).unwrap();
        let got: Vec<LidarPacket> = it.by_ref().map(|p| p.unwrap()).collect();
        (got, it.stats().skipped)
    };
    // Nothing rejected: every packet, as streamed.
    let (got, skipped) = read(&|_, _| false);
    assert_eq!(skipped, 0);
    assert_eq!(got.len(), want.len());
    for (a, b) in got.iter().zip(&want) {
        assert_eq!(
            (a.stamp_ns, a.msg_index, a.data),
            (b.stamp_ns, b.msg_index, b.data)
        );
    }
    // The spans the inputs pass noted hold the packets' stamps: rejecting every span that
    // starts after the first packet keeps the chunks that hold it, a prefix of the stream.
    let first = want[0].stamp_ns;
    let (got, skipped) = read(&|a, _| a > first);
    assert!(!got.is_empty() && got.len() <= want.len());
    for (a, b) in got.iter().zip(&want) {
        assert_eq!((a.stamp_ns, a.msg_index), (b.stamp_ns, b.msg_index));
    }
    eprintln!(
        "{} of {} packets read, {skipped} VelodyneScan messages skipped",
        got.len(),
        want.len()
    );
    // Everything rejected: no packet read, all 4 messages counted as skipped.
    let (got, skipped) = read(&|_, _| true);
    assert!(got.is_empty());
    assert_eq!(skipped, 4);
}
