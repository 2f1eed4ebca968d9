//! nebula's decoder output for a dual-return VLP-16 bag (tier4/nebula test resources) against
//! ours. Settings from the data README: VLP16, dual, nebula_VLP16.yaml, min 0.3 m, max 300 m,
//! scan_phase 0.

use std::path::PathBuf;

use labeler::sensor::velodyne::{
    Calibration, ClockSource, DecodeConfig, Model, ReturnMode, Scan, ScanAssembler, RETURN_LAST,
    RETURN_STRONGEST,
};

use crate::common::real;

/// Packets of every VelodyneScan message: (bag message stamp, [(packet stamp ns, bytes)]).
/// (packet stamp ns, 1206 bytes).
type Packet = (i64, Vec<u8>);

fn read_db3(path: &PathBuf) -> Vec<(i64, Vec<Packet>)> {
    let conn =
        rusqlite::Connection::open_with_flags(path, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
            .unwrap();
    let mut stmt = conn
        .prepare("SELECT timestamp, data FROM messages ORDER BY timestamp")
        .unwrap();
    let rows = stmt
        .query_map([], |r| Ok((r.get::<_, i64>(0)?, r.get::<_, Vec<u8>>(1)?)))
        .unwrap();
    let mut out = Vec::new();
    for row in rows {
        let (stamp, data) = row.unwrap();
        out.push((stamp, parse_velodyne_scan(&data)));
    }
    out
}

/// Hand-written CDR reader for velodyne_msgs/VelodyneScan (alignment relative to byte 4).
fn parse_velodyne_scan(data: &[u8]) -> Vec<Packet> {
    let body = &data[4..];
    let u32_at = |o: usize| u32::from_le_bytes(body[o..o + 4].try_into().unwrap());
    let align = |o: usize| (o + 3) & !3;
    let mut o = 8; // header stamp
    let frame_len = u32_at(o) as usize;
    o = align(o + 4 + frame_len);
    let n = u32_at(o) as usize;
    o += 4;
    let mut packets = Vec::with_capacity(n);
    for _ in 0..n {
        o = align(o);
        let sec = u32_at(o) as i32 as i64;
        let nsec = u32_at(o + 4) as i64;
        o += 8;
        packets.push((sec * 1_000_000_000 + nsec, body[o..o + 1206].to_vec()));
        o += 1206;
    }
    assert_eq!(align(o), body.len(), "VelodyneScan fully consumed");
    packets
}

/// x, y, z and nebula's return_type of a binary PCD, located by its FIELDS/SIZE/COUNT header.
fn read_pcd(path: &PathBuf) -> (Vec<[f32; 3]>, Vec<u8>) {
    let bytes = std::fs::read(path).unwrap();
    let mut pos = 0;
    let (mut fields, mut sizes, mut counts, mut n) = (vec![], vec![], vec![], 0usize);
    loop {
        let end = pos + bytes[pos..].iter().position(|&b| b == b'\n').unwrap();
        let line = std::str::from_utf8(&bytes[pos..end])
            .unwrap()
            .trim()
            .to_string();
        pos = end + 1;
        let mut it = line.split_whitespace();
        match it.next() {
            Some("FIELDS") => fields = it.map(str::to_string).collect(),
            Some("SIZE") => sizes = it.map(|s| s.parse::<usize>().unwrap()).collect(),
            Some("COUNT") => counts = it.map(|s| s.parse::<usize>().unwrap()).collect(),
            Some("POINTS") => n = it.next().unwrap().parse().unwrap(),
            Some("DATA") => {
                assert_eq!(it.next(), Some("binary"));
                break;
            }
            _ => {}
        }
    }
    let offset_of = |name: &str| {
        let i = fields.iter().position(|f| f == name).unwrap();
        (0..i).map(|j| sizes[j] * counts[j]).sum::<usize>()
    };
    let stride: usize = sizes.iter().zip(&counts).map(|(s, c)| s * c).sum();
    let (ox, oy, oz) = (offset_of("x"), offset_of("y"), offset_of("z"));
    assert_eq!(bytes.len() - pos, n * stride, "PCD payload size");
    let ort = offset_of("return_type");
    let f = |o: usize| f32::from_le_bytes(bytes[o..o + 4].try_into().unwrap());
    let xyz = (0..n)
        .map(|i| {
            let b = pos + i * stride;
            [f(b + ox), f(b + oy), f(b + oz)]
        })
        .collect();
    let types = (0..n).map(|i| bytes[pos + i * stride + ort]).collect();
    (xyz, types)
}

fn nebula_config() -> DecodeConfig {
    DecodeConfig {
        cut_azimuth_deg: 0.0,
        min_range_m: 0.3,
        max_range_m: 300.0,
        ..DecodeConfig::default()
    }
}

/// Feed the bag as nebula's test does: packet by packet, noting the bag message each scan
/// completed in.
fn decode_bag(db3: &PathBuf, calib: &Calibration) -> Vec<(i64, Scan)> {
    // (bag message stamp the scan completed in, scan); i64::MAX = at the end of the stream.
    let mut asm = ScanAssembler::new(&nebula_config(), Model::Vlp16, false, calib).unwrap();
    let mut scans = Vec::new();
    for (msg_stamp, packets) in read_db3(db3) {
        for (stamp, bytes) in packets {
            for s in asm.push(stamp, &bytes).unwrap() {
                scans.push((msg_stamp, s));
            }
        }
    }
    for s in asm.finish() {
        scans.push((i64::MAX, s));
    }
    let c = asm.counters();
    assert_eq!(
        (c.corrupt, c.duplicates, c.out_of_order, c.dropped_packets),
        (0, 0, 0, 0),
        "{c:?}"
    );
    scans
}

#[test]
fn matches_nebula_reference_scan() {
    let (Some(db3), Some(pcd), Some(yaml)) = (
        real("velodyne/nebula_vlp16_dual.db3"),
        real("velodyne/nebula_vlp16_dual_reference.pcd"),
        real("calib/nebula_VLP16.yaml"),
    ) else {
        return;
    };
    let calib = Calibration::from_ros_yaml(&std::fs::read_to_string(yaml).unwrap()).unwrap();
    let (reference, return_types) = read_pcd(&pcd);
    let scans = decode_bag(&db3, &calib);
    // The reference is the bag's last full rotation: the last complete scan (the stream
    // ends a few firings past the cut; those points start a partial scan of their own).
    let complete: Vec<&Scan> = scans
        .iter()
        .map(|(_, s)| s)
        .filter(|s| s.complete)
        .collect();
    assert_eq!(
        complete.len(),
        3,
        "the 603 packets hold 4 rotations, the first partial"
    );
    let scan = complete[2];
    assert!(!scans[0].1.complete && !scans.last().unwrap().1.complete);
    assert_eq!(scan.model, Model::Vlp16);
    assert_eq!(scan.return_mode, ReturnMode::Dual);
    let n_ref = reference.len() as f64;
    let n = scan.points.len() as f64;
    eprintln!("reference {n_ref} points, ours {n}");
    assert!(
        (n - n_ref).abs() / n_ref < 0.01,
        "point count {n} vs nebula {n_ref}"
    );
    // Every reference point has a decoded point within 2 cm (2 cm hash grid, 27 cells).
    let cell = |p: [f32; 3]| p.map(|v| (v / 0.02).floor() as i32);
    let mut grid: std::collections::HashMap<[i32; 3], Vec<[f32; 3]>> = Default::default();
    for p in &scan.points {
        let xyz = [p.x_m, p.y_m, p.z_m];
        grid.entry(cell(xyz)).or_default().push(xyz);
    }
    let near = reference
        .iter()
        .filter(|r| {
            let c = cell(**r);
            (-1..=1).any(|dx| {
                (-1..=1).any(|dy| {
                    (-1..=1).any(|dz| {
                        grid.get(&[c[0] + dx, c[1] + dy, c[2] + dz])
                            .is_some_and(|v| {
                                v.iter().any(|o| {
                                    let d2 = (o[0] - r[0]).powi(2)
                                        + (o[1] - r[1]).powi(2)
                                        + (o[2] - r[2]).powi(2);
                                    d2 < 0.02 * 0.02
                                })
                            })
                    })
                })
            })
        })
        .count() as f64;
    eprintln!("{near} of {n_ref} reference points matched within 2 cm");
    assert!(
        near / n_ref >= 0.99,
        "only {near} of {n_ref} reference points matched"
    );
    // nebula's return_type 6 (IDENTICAL: one valid return, or two equal ones) is our point
    // flagged both.
    let identical_ref = return_types.iter().filter(|&&t| t == 6).count() as f64;
    let identical = scan
        .points
        .iter()
        .filter(|p| p.returns == RETURN_LAST | RETURN_STRONGEST)
        .count() as f64;
    eprintln!("identical returns: reference {identical_ref}, ours {identical}");
    assert!((identical - identical_ref).abs() / identical_ref < 0.01);
    // Dual returns: both single flags occur too.
    assert!(scan.points.iter().any(|p| p.returns == RETURN_LAST));
    assert!(scan.points.iter().any(|p| p.returns == RETURN_STRONGEST));
    assert!(scan
        .points
        .iter()
        .any(|p| p.returns == RETURN_LAST | RETURN_STRONGEST));
    let rpm = scan.rpm.unwrap();
    assert!((500.0..700.0).contains(&rpm), "rpm {rpm}");
}

#[test]
fn unsynchronised_bag_stamps_follow_the_bag_clock() {
    let (Some(db3), Some(yaml)) = (
        real("velodyne/nebula_vlp16_dual.db3"),
        real("calib/nebula_VLP16.yaml"),
    ) else {
        return;
    };
    let calib = Calibration::from_ros_yaml(&std::fs::read_to_string(yaml).unwrap()).unwrap();
    let tol_ns = (nebula_config().clock_tolerance_s * 1e9) as i64;
    // This sensor's clock is ~1531 s behind the bag's: recorder hour + µs past the hour
    // would put every point 25 min early.
    let packets: Vec<(i64, Vec<u8>)> = read_db3(&db3).into_iter().flat_map(|m| m.1).collect();
    let scans = decode_bag(&db3, &calib);
    let (first_rec, last_rec) = (packets[0].0, packets.last().unwrap().0);
    for (msg_stamp, s) in &scans {
        let ClockSource::RecorderAligned { offset_ns } = s.clock else {
            panic!("scan {} on the sensor clock", s.index);
        };
        assert!(
            (1_520e9 as i64..1_540e9 as i64).contains(&offset_ns),
            "offset {offset_ns} ns"
        );
        assert!(s.start_ns >= first_rec - tol_ns && s.end_ns <= last_rec + tol_ns);
        // A scan completes in a message stamped after its last firing (within the latency).
        if *msg_stamp != i64::MAX {
            let lag = msg_stamp - s.end_ns;
            assert!(
                (-tol_ns..tol_ns).contains(&lag),
                "scan {}: {lag} ns",
                s.index
            );
        }
    }
    // Every point's time is within the tolerance of its packet's recorder stamp.
    let all: Vec<i64> = scans
        .iter()
        .flat_map(|(_, s)| s.points.iter().map(|p| p.stamp_ns))
        .collect();
    let rec: Vec<i64> = packets.iter().map(|p| p.0).collect();
    for t in all {
        let i = rec.partition_point(|&r| r <= t);
        let near = [i.saturating_sub(1), i.min(rec.len() - 1)]
            .iter()
            .map(|&j| (rec[j] - t).abs())
            .min()
            .unwrap();
        assert!(
            near <= tol_ns,
            "point at {t} is {near} ns from every packet stamp"
        );
    }
}
