//! Synthetic packets from the documented geometry and timing, decoded back. The expected
//! values are computed here from the manuals' formulas (firing timing tables, REP 103
//! projection), independently of the decoder's tables.

use std::collections::HashMap;

use labeler::sensor::velodyne::testing::Synth;
use labeler::sensor::velodyne::{
    Calibration, ClockSource, DecodeConfig, Model, ReturnFilter, ReturnMode, Scan, ScanAssembler,
    SkipPoints, RETURN_LAST, RETURN_STRONGEST, SKIP_SPAN_MARGIN_NS,
};

const HOUR_NS: i64 = 3_600_000_000_000;

/// Manuals' firing time of channel `ch` of firing `i` inside a packet, µs.
fn firing_offset_us(model: Model, i: usize, ch: usize) -> f64 {
    match model {
        Model::Vlp32c => 55.296 * i as f64 + 2.304 * (ch / 2) as f64,
        Model::Vlp16 => 110.592 * i as f64 + 55.296 * (ch / 16) as f64 + 2.304 * (ch % 16) as f64,
        Model::Hdl32e => 46.08 * i as f64 + 1.152 * ch as f64,
    }
}

fn block_us(model: Model) -> f64 {
    match model {
        Model::Vlp32c => 55.296,
        Model::Vlp16 => 110.592,
        Model::Hdl32e => 46.08,
    }
}

fn unit_m(model: Model) -> f64 {
    if model == Model::Vlp32c {
        0.004
    } else {
        0.002
    }
}

fn laser_of(model: Model, ch: usize) -> usize {
    if model == Model::Vlp16 {
        ch % 16
    } else {
        ch
    }
}

/// Deterministic raw distances: mostly 0.4–80 m, some no-returns, some below min range.
fn raw_distance(k: u64, firing: usize, ch: usize, which: usize) -> u16 {
    let h = (k as usize * 7919 + firing * 104729 + ch * 1299709 + which * 15485863) % 100_003;
    match h % 23 {
        0 => 0,
        1 => 40, // 0.08–0.16 m: under min range
        _ => (200 + h % 19_000) as u16,
    }
}

type Packets = Vec<(i64, [u8; 1206])>;
/// Expected point by (laser id, stamp ns, return flags).
type Expected = HashMap<(u8, i64, u8), Expect>;

struct Expect {
    xyz: [f64; 3],
    range_m: f64,
    /// Unwrapped corrected azimuth since packet 0's block 0, degrees (for the cut check).
    unwrapped_deg: f64,
}

/// Packets, recorder stamps and the expected point of every (laser, stamp, return flags).
fn stream(synth: &Synth, n: u64, hour_base_ns: i64, config: &DecodeConfig) -> (Packets, Expected) {
    let model = synth.model;
    let cal = Calibration::builtin(model);
    let dual = synth.mode == ReturnMode::Dual;
    let rate_deg_per_us = synth.step_cdeg as f64 / 100.0 / block_us(model);
    let mut packets = Vec::new();
    let mut expect = HashMap::new();
    for k in 0..n {
        let p = synth.packet(k, |f, ch| {
            let last = raw_distance(k, f, ch, 0);
            // Dual: a third of the firings have identical returns.
            let strongest = if (k as usize + f + ch).is_multiple_of(3) {
                last
            } else {
                raw_distance(k, f, ch, 1)
            };
            [(last, (ch * 3 + f) as u8), (strongest, (ch * 5 + f) as u8)]
        });
        let toh_us = synth.packet_toh_us(k).round() as i64;
        let packet_ns = hour_base_ns + toh_us * 1000;
        // Recorder sees the packet 2.5 ms after it was sent.
        packets.push((packet_ns + 2_500_000, p));
        for f in 0..synth.firings_per_packet() {
            for ch in 0..32 {
                let laser = laser_of(model, ch);
                let l = cal.lasers[laser];
                let t_us = firing_offset_us(model, f, ch);
                let stamp = packet_ns + (t_us * 1000.0).round() as i64;
                let since_start_us = synth.packet_toh_us(k) - synth.start_toh_us + t_us;
                let az_unwrapped = synth.start_az_cdeg as f64 / 100.0
                    + rate_deg_per_us * since_start_us
                    - l.rot_correction_rad.to_degrees();
                let a = az_unwrapped.to_radians();
                let w = l.vert_correction_rad;
                let last = raw_distance(k, f, ch, 0);
                let strongest = if (k as usize + f + ch).is_multiple_of(3) {
                    last
                } else {
                    raw_distance(k, f, ch, 1)
                };
                let mut returns = vec![];
                if !dual {
                    let flag = if synth.mode == ReturnMode::Last {
                        RETURN_LAST
                    } else {
                        RETURN_STRONGEST
                    };
                    returns.push((last, flag));
                } else if last == strongest || strongest == 0 {
                    returns.push((last, RETURN_LAST | RETURN_STRONGEST));
                } else if last == 0 {
                    returns.push((strongest, RETURN_LAST | RETURN_STRONGEST));
                } else {
                    returns.push((last, RETURN_LAST));
                    returns.push((strongest, RETURN_STRONGEST));
                }
                for (raw, flag) in returns {
                    let d = raw as f64 * unit_m(model);
                    if raw == 0 || d <= config.min_range_m || d >= config.max_range_m {
                        continue;
                    }
                    let keep = match config.returns {
                        ReturnFilter::All => true,
                        ReturnFilter::Strongest => !dual || flag & RETURN_STRONGEST != 0,
                        ReturnFilter::Last => !dual || flag & RETURN_LAST != 0,
                    };
                    if !keep {
                        continue;
                    }
                    let xyz = [d * w.cos() * a.cos(), -d * w.cos() * a.sin(), d * w.sin()];
                    expect.insert(
                        (laser as u8, stamp, flag),
                        Expect {
                            xyz,
                            range_m: d,
                            unwrapped_deg: az_unwrapped,
                        },
                    );
                }
            }
        }
    }
    (packets, expect)
}

fn run(synth: &Synth, n: u64, config: &DecodeConfig) -> (Vec<Scan>, ScanAssembler, Expected) {
    let hour_base = 490_000 * HOUR_NS / 1000 * 1000; // some hour in 2025
    let (packets, expect) = stream(synth, n, hour_base, config);
    let model = synth.model;
    let mut asm = ScanAssembler::new(config, model, false, &Calibration::builtin(model)).unwrap();
    let mut scans = Vec::new();
    for (stamp, p) in &packets {
        scans.extend(asm.push(*stamp, p).unwrap());
    }
    scans.extend(asm.finish());
    (scans, asm, expect)
}

/// Every expected point decoded once, within 1 mm, in the scan its corrected azimuth falls in.
fn check_round_trip(synth: Synth, config: DecodeConfig, n: u64) {
    let (scans, asm, expect) = run(&synth, n, &config);
    let c = asm.counters();
    assert_eq!(
        (
            c.corrupt,
            c.duplicates,
            c.out_of_order,
            c.gaps,
            c.late_points
        ),
        (0, 0, 0, 0, 0)
    );
    let mut seen = 0usize;
    let mut rotation_of_scan = vec![];
    for s in &scans {
        let mut rot = None;
        for p in &s.points {
            let e = expect
                .get(&(p.laser_id, p.stamp_ns, p.returns))
                .unwrap_or_else(|| panic!("unexpected point {p:?}"));
            let err = ((p.x_m as f64 - e.xyz[0]).powi(2)
                + (p.y_m as f64 - e.xyz[1]).powi(2)
                + (p.z_m as f64 - e.xyz[2]).powi(2))
            .sqrt();
            assert!(
                err < 1e-3,
                "{:?}: {err} m off for {p:?} vs {:?}",
                synth.model,
                e.xyz
            );
            assert!((p.range_m as f64 - e.range_m).abs() < 1e-4);
            // A point exactly on the cut opens the next scan (1e-9 absorbs f64 rounding here).
            let r = ((e.unwrapped_deg - config.cut_azimuth_deg) / 360.0 + 1e-9).floor() as i64;
            assert_eq!(
                *rot.get_or_insert(r),
                r,
                "scan {} mixes rotations: point {p:?} unwrapped {}",
                s.index,
                e.unwrapped_deg
            );
            seen += 1;
        }
        rotation_of_scan.push(rot);
    }
    assert_eq!(
        seen,
        expect.len(),
        "{:?} {:?}: points lost or duplicated",
        synth.model,
        synth.mode
    );
    // Consecutive scans hold consecutive rotations; interior ones are complete.
    let rots: Vec<i64> = rotation_of_scan.into_iter().flatten().collect();
    assert!(rots.windows(2).all(|w| w[1] == w[0] + 1), "{rots:?}");
    assert!(scans.len() >= 3);
    assert!(!scans[0].complete);
    for s in &scans[1..scans.len() - 1] {
        assert!(s.complete, "scan {}", s.index);
        let rpm = s.rpm.unwrap() as f64;
        assert!(
            (rpm - synth.rpm()).abs() < 0.01 * synth.rpm(),
            "rpm {rpm} vs {}",
            synth.rpm()
        );
        assert_eq!(s.return_mode, synth.mode);
    }
}

fn synth(model: Model, mode: ReturnMode, step_cdeg: u32) -> Synth {
    Synth {
        model,
        mode,
        step_cdeg,
        start_az_cdeg: 35_000,
        start_toh_us: 1_000_000.0,
    }
}

#[test]
fn vlp32c_round_trip_single_return() {
    // 20 × 0.01° per 55.296 µs firing ≈ 603 RPM.
    check_round_trip(
        synth(Model::Vlp32c, ReturnMode::Strongest, 20),
        DecodeConfig::default(),
        400,
    );
}

#[test]
fn vlp32c_round_trip_dual_and_cut() {
    let config = DecodeConfig {
        cut_azimuth_deg: 123.4,
        ..DecodeConfig::default()
    };
    check_round_trip(synth(Model::Vlp32c, ReturnMode::Dual, 20), config, 700);
}

#[test]
fn vlp16_round_trip_last_and_dual() {
    // 40 × 0.01° per 110.592 µs block ≈ 603 RPM.
    check_round_trip(
        synth(Model::Vlp16, ReturnMode::Last, 40),
        DecodeConfig::default(),
        250,
    );
    check_round_trip(
        synth(Model::Vlp16, ReturnMode::Dual, 40),
        DecodeConfig::default(),
        450,
    );
}

#[test]
fn hdl32e_round_trip() {
    // 20 × 0.01° per 46.08 µs ≈ 723 RPM.
    check_round_trip(
        synth(Model::Hdl32e, ReturnMode::Strongest, 20),
        DecodeConfig::default(),
        300,
    );
}

#[test]
fn dual_return_filters_keep_one_return() {
    for returns in [ReturnFilter::Strongest, ReturnFilter::Last] {
        let config = DecodeConfig {
            returns,
            max_range_m: 50.0,
            ..DecodeConfig::default()
        };
        check_round_trip(synth(Model::Vlp16, ReturnMode::Dual, 40), config, 320);
    }
}

#[test]
fn gaps_duplicates_and_reordering_are_counted() {
    let s = synth(Model::Vlp32c, ReturnMode::Strongest, 20);
    let config = DecodeConfig::default();
    let hour_base = 490_000 * HOUR_NS;
    let (packets, _) = stream(&s, 400, hour_base, &config);
    let mut fed: Vec<&(i64, [u8; 1206])> = Vec::new();
    for (i, p) in packets.iter().enumerate() {
        match i {
            100..=104 => {}            // 5 dropped
            200 => fed.extend([p, p]), // one duplicate
            300 => {}                  // 301 before 300: 300 arrives late
            301 => fed.extend([p, &packets[300]]),
            _ => fed.push(p),
        }
    }
    let mut asm = ScanAssembler::new(
        &config,
        Model::Vlp32c,
        false,
        &Calibration::builtin(Model::Vlp32c),
    )
    .unwrap();
    let mut scans = Vec::new();
    for (stamp, p) in fed {
        scans.extend(asm.push(*stamp, p).unwrap());
    }
    scans.extend(asm.finish());
    let c = asm.counters();
    assert_eq!(c.duplicates, 1);
    assert_eq!(c.out_of_order, 1);
    // Packet 300 is lost too (skipped as out of order), so 300 → 301 is not a gap, but
    // 299 → 301 is: 1 packet.
    assert_eq!((c.gaps, c.dropped_packets), (2, 6), "{c:?}");
    assert_eq!(scans.iter().map(|s| s.dropped_packets).sum::<u64>(), 6);
    assert_eq!(c.packets, 400 - 5 - 1);
}

#[test]
fn sensor_clock_hour_wrap_keeps_stamps_continuous() {
    // Sensor stamp starts 20 ms before the hour; the recorder's clock (2.5 ms later) crosses
    // the hour after the sensor does.
    let mut s = synth(Model::Vlp16, ReturnMode::Strongest, 40);
    s.start_toh_us = 3_600_000_000.0 - 20_000.0;
    let config = DecodeConfig::default();
    let hour_base = 490_000 * HOUR_NS;
    let (packets, _) = stream(&s, 60, hour_base, &config);
    let mut asm = ScanAssembler::new(
        &config,
        Model::Vlp16,
        false,
        &Calibration::builtin(Model::Vlp16),
    )
    .unwrap();
    let mut scans = Vec::new();
    for (stamp, p) in &packets {
        scans.extend(asm.push(*stamp, p).unwrap());
    }
    scans.extend(asm.finish());
    let c = asm.counters();
    assert_eq!((c.gaps, c.out_of_order, c.packets), (0, 0, 60));
    let stamps: Vec<i64> = scans
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.stamp_ns))
        .collect();
    assert!(
        stamps.windows(2).all(|w| w[1] >= w[0]),
        "stamps go back across the hour"
    );
    let first = hour_base + (3_600_000_000 - 20_000) * 1000;
    // First decoded firing is in the first block (some channels carry no return).
    let lead = stamps.iter().min().unwrap() - first;
    assert!(
        (0..110_592).contains(&lead),
        "first stamp {lead} ns after the packet stamp"
    );
    let span = stamps.iter().max().unwrap() - first;
    assert!(
        (span as f64 - 60.0 * 1327.104e3).abs() < 1400e3,
        "span {span} ns"
    );
}

#[test]
fn unsynchronised_sensor_clock_is_put_on_the_recorder_clock() {
    // The sensor clock runs 25 min behind the recorder's (no GPS/PTP); recorder latency
    // jitters by up to 1 ms; at packet 150 the recorder clock steps forward by 10 s.
    let s = synth(Model::Vlp32c, ReturnMode::Strongest, 20);
    let config = DecodeConfig::default();
    let tol_ns = (config.clock_tolerance_s * 1e9) as i64;
    let hour_base = 490_000 * HOUR_NS;
    let (n, jump_at, jump_ns) = (300u64, 150usize, 10_000_000_000i64);
    let (packets, expect) = stream(&s, n, hour_base, &config);
    let skew_ns = 25 * 60 * 1_000_000_000i64;
    // (sensor packet stamp, recorder stamp, bytes); stream() stamps = sensor + 2.5 ms.
    let shifted: Vec<(i64, i64, [u8; 1206])> = packets
        .iter()
        .enumerate()
        .map(|(k, (rec, p))| {
            let jitter = (k as i64 * 37 % 11) * 100_000;
            let jump = if k >= jump_at { jump_ns } else { 0 };
            (rec - 2_500_000, rec + skew_ns + jitter + jump, *p)
        })
        .collect();
    let mut asm = ScanAssembler::new(
        &config,
        Model::Vlp32c,
        false,
        &Calibration::builtin(s.model),
    )
    .unwrap();
    assert_eq!(asm.clock(), None);
    let mut scans = Vec::new();
    for (k, (_, rec, p)) in shifted.iter().enumerate() {
        scans.extend(asm.push(*rec, p).unwrap());
        if k == 0 {
            assert_eq!(
                asm.clock(),
                Some(ClockSource::RecorderAligned {
                    offset_ns: skew_ns + 2_500_000
                })
            );
        }
    }
    scans.extend(asm.finish());
    // One offset per stretch: recorder − sensor time of the stretch's first packet.
    let off1 = shifted[0].1 - shifted[0].0;
    let off2 = shifted[jump_at].1 - shifted[jump_at].0;
    assert_eq!(
        asm.clock(),
        Some(ClockSource::RecorderAligned { offset_ns: off2 })
    );
    assert_eq!(asm.counters().clock_changes, 1);
    assert_eq!(
        scans[0].clock,
        ClockSource::RecorderAligned { offset_ns: off1 }
    );
    let sensor_stamps: Vec<i64> = shifted.iter().map(|s| s.0).collect();
    let packet_of = |sensor_ns: i64| {
        sensor_stamps
            .partition_point(|&t| t <= sensor_ns)
            .checked_sub(1)
    };
    let mut seen = 0usize;
    for p in scans.iter().flat_map(|s| &s.points) {
        // Relative timing exact: the stamp minus its stretch's offset is the sensor time of
        // one expected firing, in a packet of that stretch.
        let (sensor_ns, k) = [(off1, false), (off2, true)]
            .iter()
            .filter_map(|&(o, after_jump)| {
                let t = p.stamp_ns - o;
                let k = packet_of(t)?;
                ((k >= jump_at) == after_jump && expect.contains_key(&(p.laser_id, t, p.returns)))
                    .then_some((t, k))
            })
            .next()
            .unwrap_or_else(|| panic!("stamp {} matches no sensor time", p.stamp_ns));
        let want_off = if k >= jump_at { off2 } else { off1 };
        assert_eq!(p.stamp_ns - sensor_ns, want_off, "packet {k}");
        // And on the recorder's clock: within the tolerance of the packet's recorder stamp.
        let d = (p.stamp_ns - shifted[k].1).abs();
        assert!(d <= tol_ns, "packet {k}: {d} ns from the recorder stamp");
        seen += 1;
    }
    assert_eq!(seen, expect.len());
}

#[test]
fn synchronised_sensor_clock_is_kept() {
    let s = synth(Model::Vlp16, ReturnMode::Strongest, 40);
    let config = DecodeConfig::default();
    let (scans, asm, _) = run(&s, 50, &config);
    assert_eq!(asm.clock(), Some(ClockSource::Sensor));
    assert_eq!(asm.counters().clock_changes, 0);
    assert!(scans.iter().all(|s| s.clock == ClockSource::Sensor));
}

/// Rotations left undecoded keep every field but their points and end: the same start,
/// completeness, packets, drops, rate and clock as decoded, the same counters, and the other
/// rotations the same points. Checked over a cut inside packets, a long interruption (a new
/// segment, so rotations not started by a crossing) and dual returns.
#[test]
fn skipped_rotations_keep_their_start_completeness_and_counts() {
    for (model, mode, step) in [
        (Model::Vlp32c, ReturnMode::Strongest, 20),
        (Model::Vlp16, ReturnMode::Dual, 40),
    ] {
        let s = synth(model, mode, step);
        let config = DecodeConfig {
            cut_azimuth_deg: 123.4,
            ..DecodeConfig::default()
        };
        let (packets, _) = stream(&s, 1500, 490_000 * HOUR_NS, &config);
        // A 120-packet hole (over half a rotation): the assembler starts a new segment.
        let fed: Vec<&(i64, [u8; 1206])> = packets
            .iter()
            .enumerate()
            .filter(|(i, _)| !(600..720).contains(i))
            .map(|(_, p)| p)
            .collect();
        let run = |skip: Option<SkipPoints>| {
            let mut asm =
                ScanAssembler::new(&config, model, false, &Calibration::builtin(model)).unwrap();
            if let Some(skip) = skip {
                asm.skip_points(skip);
            }
            let mut scans = Vec::new();
            for (stamp, p) in &fed {
                scans.extend(asm.push(*stamp, p).unwrap());
            }
            scans.extend(asm.finish());
            (scans, asm.counters())
        };
        let (reference, counters) = run(None);
        assert!(reference.len() >= 8, "{} scans", reference.len());
        assert!(reference.iter().any(|s| !s.complete));
        // Spans around the starts of the second and of the next-to-last complete rotations.
        let complete: Vec<&Scan> = reference.iter().filter(|s| s.complete).collect();
        let mid = |s: &Scan| (s.start_ns - 30_000_000, s.start_ns + 30_000_000);
        let spans = vec![mid(complete[1]), mid(complete[complete.len() - 2])];
        let cases = [
            SkipPoints {
                all: true,
                ..Default::default()
            },
            SkipPoints {
                incomplete: true,
                spans_ns: spans.clone().into(),
                ..Default::default()
            },
        ];
        for skip in cases {
            let (scans, c) = run(Some(skip.clone()));
            assert_eq!(c, counters, "{model:?} {skip:?}");
            assert_eq!(scans.len(), reference.len());
            let mut skipped = 0;
            for (a, r) in scans.iter().zip(&reference) {
                let fields = |s: &Scan| {
                    (
                        s.index,
                        s.start_ns,
                        s.complete,
                        s.packets,
                        s.dropped_packets,
                        s.rpm,
                        s.clock,
                        s.return_mode,
                    )
                };
                assert_eq!(fields(a), fields(r), "{model:?} {skip:?}");
                if a.points_skipped {
                    skipped += 1;
                    assert!(a.points.is_empty() && a.end_ns <= r.end_ns);
                    let in_span = spans
                        .iter()
                        .any(|&(x, y)| x <= a.start_ns && a.start_ns <= y);
                    assert!(
                        skip.all || !r.complete || in_span,
                        "{model:?} scan {}",
                        a.index
                    );
                } else {
                    assert!(!skip.all);
                    assert_eq!(a, r, "{model:?} scan {}", a.index);
                    // Outside the spans' inner parts (less the margin) and started by a
                    // crossing: decoded.
                    let inner = spans.iter().any(|&(x, y)| {
                        x <= a.start_ns - 2_000_000
                            && a.start_ns + SKIP_SPAN_MARGIN_NS + 2_000_000 <= y
                    });
                    assert!(!inner || !r.complete, "{model:?} scan {} decoded", a.index);
                }
            }
            let expected = if skip.all {
                reference.len()
            } else {
                reference.iter().filter(|s| !s.complete).count() + 2
            };
            // Incomplete rotations ended by the interruption still started with a crossing.
            assert!(
                skipped >= 3 && skipped <= expected,
                "{model:?} {skipped} of {expected}"
            );
        }
    }
}
