//! Real captures and calibration files from the real-data folder (`common::real`; skipped when
//! absent).

use std::path::PathBuf;

use labeler::sensor::velodyne::{
    packet_info, Calibration, DecodeConfig, Model, ReturnMode, Scan, ScanAssembler,
};
use pcap_parser::{LegacyPcapSlice, PcapBlockOwned};

use crate::common::real;

/// UDP payloads of a classic pcap (Ethernet / IPv4 / UDP): (capture stamp ns, dst port, payload).
fn udp_payloads(path: &PathBuf) -> Vec<(i64, u16, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap();
    let mut out = Vec::new();
    for block in LegacyPcapSlice::from_slice(&bytes).unwrap() {
        let PcapBlockOwned::Legacy(b) = block.unwrap() else {
            continue;
        };
        let d = b.data;
        if d.len() < 42 || d[12..14] != [0x08, 0x00] || d[23] != 17 {
            continue; // not IPv4/UDP
        }
        let ihl = (d[14] & 0x0F) as usize * 4;
        let udp = 14 + ihl;
        let port = u16::from_be_bytes([d[udp + 2], d[udp + 3]]);
        let stamp = b.ts_sec as i64 * 1_000_000_000 + b.ts_usec as i64 * 1000;
        out.push((stamp, port, d[udp + 8..].to_vec()));
    }
    out
}

fn data_packets(path: &PathBuf) -> Vec<(i64, Vec<u8>)> {
    udp_payloads(path)
        .into_iter()
        .filter(|(_, port, p)| *port == 2368 && p.len() == 1206)
        .map(|(s, _, p)| (s, p))
        .collect()
}

fn assemble(packets: &[(i64, Vec<u8>)], model: Model) -> (Vec<Scan>, ScanAssembler) {
    let config = DecodeConfig::default();
    let mut asm = ScanAssembler::new(&config, model, false, &Calibration::builtin(model)).unwrap();
    let mut scans = Vec::new();
    for (stamp, p) in packets {
        scans.extend(asm.push(*stamp, p).unwrap());
    }
    scans.extend(asm.finish());
    (scans, asm)
}

/// Model, return mode, clean-stream counters, packet timing and RPM of one capture.
fn check_capture(file: &str, model: Model, n_packets: usize, period_us: f64, sequence_ns: f64) {
    let Some(path) = real(file) else { return };
    let packets = data_packets(&path);
    assert_eq!(packets.len(), n_packets);
    let mut prev_toh: Option<u32> = None;
    for (_, p) in &packets {
        let info = packet_info(p).unwrap();
        assert_eq!(info.model, Ok(model));
        assert_eq!(info.return_mode, ReturnMode::Strongest);
        // Sensor clock steps by the model's packet period (12 firings): checks the timing table.
        if let Some(prev) = prev_toh {
            let dt = info.stamp_toh_us as f64 - prev as f64;
            assert!(
                (dt - period_us).abs() <= 2.0,
                "{file}: packet step {dt} µs, expected {period_us}"
            );
        }
        prev_toh = Some(info.stamp_toh_us);
    }
    let (scans, asm) = assemble(&packets, model);
    let c = asm.counters();
    assert_eq!(c.packets as usize, n_packets);
    assert_eq!(
        (
            c.corrupt,
            c.duplicates,
            c.out_of_order,
            c.gaps,
            c.dropped_packets
        ),
        (0, 0, 0, 0, 0)
    );
    assert!(!scans.is_empty());
    let total: usize = scans.iter().map(|s| s.points.len()).sum();
    assert!(total > 1000, "{file}: {total} points");
    for s in &scans {
        eprintln!(
            "{file}: scan {} complete {} packets {} points {} rpm {:?}",
            s.index,
            s.complete,
            s.packets,
            s.points.len(),
            s.rpm
        );
        assert_eq!(s.model, model);
        assert_eq!(s.dropped_packets, 0);
        assert!(s.start_ns <= s.end_ns);
        if let Some(rpm) = s.rpm {
            assert!((300.0..=1200.0).contains(&rpm), "{file}: rpm {rpm}");
        }
        for p in &s.points {
            let r = (p.x_m * p.x_m + p.y_m * p.y_m + p.z_m * p.z_m).sqrt();
            assert!(
                (r - p.range_m).abs() < 1e-3,
                "no offsets in built-in tables: |xyz| = range"
            );
        }
    }
    assert!(scans.iter().any(|s| s.rpm.is_some()));
    // Per-channel azimuth interpolation on real data: a laser's successive firings (one firing
    // sequence apart in time) advance in azimuth by rate × Δt, inside blocks and across them
    // (tolerance: the encoder's 0.01° steps jitter by ~0.015°; no interpolation would be 0.1°).
    let mut checked = 0;
    for s in scans.iter().filter(|s| s.rpm.is_some()) {
        let deg_per_ns = s.rpm.unwrap() as f64 * 6.0 * 1e-9;
        let mut last: std::collections::HashMap<u8, (i64, f32)> = Default::default();
        for p in &s.points {
            if let Some((t, az)) = last.insert(p.laser_id, (p.stamp_ns, p.azimuth_deg)) {
                let dt = p.stamp_ns - t;
                if (dt as f64 - sequence_ns).abs() < 1.0 {
                    let daz = (p.azimuth_deg - az).rem_euclid(360.0) as f64;
                    let want = deg_per_ns * dt as f64;
                    assert!(
                        (daz - want).abs() < 0.025,
                        "{file}: laser {} step {daz}° vs {want}°",
                        p.laser_id
                    );
                    checked += 1;
                }
            }
        }
    }
    assert!(
        checked > 1000,
        "{file}: only {checked} firing pairs checked"
    );
    assert_eq!(
        scans.iter().map(|s| s.packets as usize).sum::<usize>(),
        n_packets
    );
}

#[test]
fn vlp16_sample_decodes_cleanly() {
    // VLP-16: 12 blocks × 110.592 µs per packet.
    check_capture(
        "velodyne/vlp16_sample.pcap",
        Model::Vlp16,
        84,
        1327.104,
        55_296.0,
    );
}

#[test]
fn hdl32e_sample_decodes_cleanly() {
    // HDL-32E: 12 blocks × 46.08 µs per packet (the upstream file name says vlp32).
    check_capture(
        "velodyne/hdl32e_sample.pcap",
        Model::Hdl32e,
        91,
        552.96,
        46_080.0,
    );
}

#[test]
fn hdl32e_sample_position_packets_are_not_data() {
    let Some(path) = real("velodyne/hdl32e_sample.pcap") else {
        return;
    };
    let pos: Vec<_> = udp_payloads(&path)
        .into_iter()
        .filter(|(_, port, _)| *port == 8308)
        .collect();
    assert_eq!(pos.len(), 9);
    for (_, _, p) in pos {
        let e = packet_info(&p).unwrap_err().to_string();
        assert!(e.contains("512 bytes, expected 1206"), "{e}");
    }
}

#[test]
fn wrong_product_id_without_override_is_an_error_with_override_decodes() {
    let Some(path) = real("velodyne/vlp16_sample.pcap") else {
        return;
    };
    let packets = data_packets(&path);
    let config = DecodeConfig::default();
    let mut asm = ScanAssembler::new(
        &config,
        Model::Hdl32e,
        false,
        &Calibration::builtin(Model::Hdl32e),
    )
    .unwrap();
    let e = asm
        .push(packets[0].0, &packets[0].1)
        .unwrap_err()
        .to_string();
    assert!(e.contains("0x22") && e.contains("HDL-32E"), "{e}");
    assert_eq!(asm.counters().corrupt, 1);
    // Forced to VLP-16 (as for firmware with a wrong id), the same packets decode.
    let mut asm = ScanAssembler::new(
        &config,
        Model::Vlp16,
        true,
        &Calibration::builtin(Model::Vlp16),
    )
    .unwrap();
    for (s, p) in &packets {
        asm.push(*s, p).unwrap();
    }
    assert_eq!(asm.counters().packets, 84);
}

#[test]
fn ros_calibration_files_load_and_agree_with_builtin_tables() {
    let cases = [
        ("calib/VeloView-VLP-32C.yaml", Model::Vlp32c, 0.004),
        ("calib/VLP16db.yaml", Model::Vlp16, 0.002),
        ("calib/nebula_VLP16.yaml", Model::Vlp16, 0.002),
    ];
    for (file, model, res) in cases {
        let Some(path) = real(file) else { return };
        let c = Calibration::from_ros_yaml(&std::fs::read_to_string(&path).unwrap()).unwrap();
        c.check_model(model).unwrap();
        assert_eq!(c.distance_resolution_m, res, "{file}");
        let b = Calibration::builtin(model);
        for (i, (l, bl)) in c.lasers.iter().zip(&b.lasers).enumerate() {
            let dv = (l.vert_correction_rad - bl.vert_correction_rad)
                .to_degrees()
                .abs();
            let dr = (l.rot_correction_rad - bl.rot_correction_rad)
                .to_degrees()
                .abs();
            assert!(
                dv < 0.01 && dr < 0.01,
                "{file} laser {i}: elevation off {dv}°, rotation off {dr}°"
            );
        }
    }
}
