//! Drives recorded without ROS: the real gpsd NMEA logs against pynmea2's reading of them
//! (tests/data/nmea_reference.csv, made by scripts/nmea_reference.py), the real Toyota RAV4
//! candump log decoded with its DBC against comma's reference speeds and the phone gyro, and a
//! simulated drive written as files (pcap + NMEA + candump + DBC) labelled like its bag.

use std::collections::BTreeMap;
use std::path::Path;

use labeler::config::Config;
use labeler::motion::{self, nmea, MotionConfig};
use labeler::pipeline::{self, RunPlan, RunReport};

use crate::common::{real, simulate};

/// hh:mm:ss(.ffffff)(+00:00) → ms since midnight.
fn iso_time_ms(s: &str) -> i64 {
    let t = s.split('+').next().unwrap();
    let p: Vec<&str> = t.split(':').collect();
    let h: i64 = p[0].parse().unwrap();
    let m: i64 = p[1].parse().unwrap();
    let sec: f64 = p[2].parse().unwrap();
    h * 3_600_000 + m * 60_000 + (sec * 1000.0).round() as i64
}

#[test]
fn real_gpsd_nmea_logs_parse_as_pynmea2_reads_them() {
    let Some(dir) = real("nmea") else { return };
    let reference = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/nmea_reference.csv"),
    )
    .unwrap();
    let mut by_file: BTreeMap<String, Vec<Vec<String>>> = BTreeMap::new();
    for l in reference.lines().skip(1) {
        let row: Vec<String> = l.split(',').map(str::to_string).collect();
        by_file.entry(row[0].clone()).or_default().push(row);
    }
    let mut logs = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().and_then(|x| x.to_str()) != Some("log") {
            continue;
        }
        let name = p.file_name().unwrap().to_string_lossy().to_string();
        let text = std::fs::read_to_string(&p).unwrap();
        let log = nmea::parse_nmea(&text, &name, None).unwrap();
        // Independent counts straight from the text: every GGA is a fix, every GST a σ.
        let count = |ty: &str| {
            text.lines()
                .filter(|l| l.starts_with('$') && l.get(3..6) == Some(ty))
                .count()
        };
        let rows = by_file
            .get(&name)
            .unwrap_or_else(|| panic!("{name} not in the fixture"));
        assert_eq!(log.fixes.len(), count("GGA"), "{name}");
        assert_eq!(log.fixes.len(), rows.len(), "{name}");
        let with_sigma = log.fixes.iter().filter(|f| f.sigma_lat_m.is_some()).count();
        assert_eq!(with_sigma, count("GST"), "{name}");
        assert!(log.skipped.is_empty(), "{name}: {:?}", log.skipped);
        for (f, r) in log.fixes.iter().zip(rows) {
            let (y, m, d) = labeler::recording::file_drive::ymd(&r[2]).unwrap();
            let want_ns =
                (nmea::days_from_civil(y, m, d) * 86_400_000 + iso_time_ms(&r[1])) * 1_000_000;
            assert_eq!(f.stamp_ns, want_ns, "{name} line {}", f.line);
            let lat: f64 = r[3].parse().unwrap();
            let lon: f64 = r[4].parse().unwrap();
            assert!((f.lat_deg - lat).abs() < 1e-9, "{name} line {}", f.line);
            assert!((f.lon_deg - lon).abs() < 1e-9, "{name} line {}", f.line);
            let h: f64 = r[5].parse().unwrap();
            assert!((f.alt_m - h).abs() < 1e-3, "{name} line {}", f.line);
            assert_eq!(u64::from(f.quality), r[6].parse::<u64>().unwrap());
            assert_eq!(f.sigma_lat_m, Some(r[7].parse().unwrap()), "{name}");
            assert_eq!(f.sigma_lon_m, Some(r[8].parse().unwrap()), "{name}");
        }
        eprintln!(
            "{name}: {} fixes, {} with GST σ, sentences {:?}",
            log.fixes.len(),
            with_sigma,
            log.sentences
        );
        logs += 1;
    }
    assert_eq!(logs, by_file.len(), "every log of the fixture was read");
}

/// Linear interpolation of (t, v) samples sorted by t; None outside.
fn interp(s: &[(f64, f64)], t: f64) -> Option<f64> {
    let i = s.partition_point(|x| x.0 < t);
    if i == 0 || i == s.len() {
        return None;
    }
    let (a, b) = (s[i - 1], s[i]);
    Some(a.1 + (b.1 - a.1) * (t - a.0) / (b.0 - a.0))
}

#[test]
fn real_toyota_can_log_decodes_speed_and_yaw_rate_like_the_reference() {
    let Some(log_path) = real("can/comma2k19_rav4_2018-08-02_seg40.candump.log") else {
        return;
    };
    let Some(dbc) = real("can/opendbc_toyota_rav4_2017_pt_generated_2018-08.dbc") else {
        return;
    };
    let Some(ref_speed) = real("can/comma2k19_rav4_seg40_reference_speed_steer.csv") else {
        return;
    };
    let Some(ref_gyro) = real("can/comma2k19_rav4_seg40_reference_gnss_gyro.csv") else {
        return;
    };
    let log = motion::parse_candump(&std::fs::read_to_string(&log_path).unwrap(), None);
    assert_eq!(log.frames.len(), 98_800);
    assert!(log.skipped.is_empty(), "{:?}", log.skipped);
    // The Toyota's DBC leaves KINEMATICS.YAW_RATE without a unit: the config names one.
    let cfg = MotionConfig {
        can_speed_message: "SPEED".into(),
        can_speed_signal: "SPEED".into(),
        can_yaw_rate_message: "KINEMATICS".into(),
        can_yaw_rate_signal: "YAW_RATE".into(),
        can_yaw_rate_unit: Some("deg/s".into()),
        ..MotionConfig::default()
    };
    let mut skipped = BTreeMap::new();
    let (speeds, rates) = motion::decode_can_rates(&log.frames, &dbc, &cfg, &mut skipped).unwrap();
    assert!(skipped.is_empty(), "{skipped:?}");
    let csv = std::fs::read_to_string(&ref_speed).unwrap();
    let reference: Vec<Vec<f64>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();

    // The four wheel speeds are what comma's own decoder read, at the frames' own stamps.
    for (k, (signal, col)) in [
        ("WHEEL_SPEED_FL", 3),
        ("WHEEL_SPEED_FR", 4),
        ("WHEEL_SPEED_RL", 5),
        ("WHEEL_SPEED_RR", 6),
    ]
    .into_iter()
    .enumerate()
    {
        let wcfg = MotionConfig {
            can_speed_message: "WHEEL_SPEEDS".into(),
            can_speed_signal: signal.into(),
            ..cfg.clone()
        };
        let (w, _) = motion::decode_can_rates(&log.frames, &dbc, &wcfg, &mut skipped).unwrap();
        let w: Vec<(f64, f64)> = w
            .iter()
            .map(|s| (s.stamp_ns as f64 * 1e-9, s.speed_mps))
            .collect();
        let errs: Vec<f64> = reference
            .iter()
            .filter_map(|r| interp(&w, r[0]).map(|v| (v - r[col]).abs()))
            .collect();
        let within = errs.iter().filter(|e| **e <= 1e-3).count() as f64 / errs.len() as f64;
        let max = errs.iter().cloned().fold(0.0, f64::max);
        eprintln!(
            "{signal}: {:.2} % within 1 mm/s, max {max:.2e} m/s",
            100.0 * within
        );
        assert!(within >= 0.999, "{signal} (column {k}): {within}");
    }

    // The vehicle speed signal the pipeline uses (SPEED.SPEED, the dashboard speed) against
    // comma's car speed (the wheel-speed mean): the dashboard reads a few percent high.
    let v: Vec<(f64, f64)> = speeds
        .iter()
        .map(|s| (s.stamp_ns as f64 * 1e-9, s.speed_mps))
        .collect();
    let errs: Vec<f64> = reference
        .iter()
        .filter_map(|r| interp(&v, r[0]).map(|x| (x - r[1]).abs()))
        .collect();
    let within = errs.iter().filter(|e| **e <= 0.5).count() as f64 / errs.len() as f64;
    let max = errs.iter().cloned().fold(0.0, f64::max);
    let mut sorted = errs.clone();
    sorted.sort_by(f64::total_cmp);
    eprintln!(
        "SPEED.SPEED vs car_speed_mps: {} reference frames, {:.2} % within 0.5 m/s, median {:.3}, \
         max {max:.3} m/s",
        errs.len(),
        100.0 * within,
        sorted[sorted.len() / 2]
    );
    assert!(errs.len() >= 4900);
    assert!(within >= 0.99, "{within}");

    // Yaw rate against the phone gyro (EON frame forward, right, down: yaw rate = −gz), in
    // 1 s means: the DBC's scale of this signal is marked "verify", so the test asserts that
    // it tracks the gyro and reports the scale a fit finds.
    let gyro: Vec<(f64, f64)> = std::fs::read_to_string(&ref_gyro)
        .unwrap()
        .lines()
        .filter(|l| l.starts_with("gyro,"))
        .map(|l| {
            let p: Vec<f64> = l
                .split(',')
                .skip(1)
                .filter(|x| !x.is_empty())
                .map(|x| x.parse().unwrap())
                .collect();
            (p[0], -p[3])
        })
        .collect();
    let w: Vec<(f64, f64)> = rates
        .iter()
        .map(|r| (r.stamp_ns as f64 * 1e-9, r.yaw_rate_rps))
        .collect();
    let mean_in = |s: &[(f64, f64)], a: f64, b: f64| {
        let v: Vec<f64> = s
            .iter()
            .filter(|x| x.0 >= a && x.0 < b)
            .map(|x| x.1)
            .collect();
        (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
    };
    let t0 = w[0].0.max(gyro[0].0);
    let pairs: Vec<(f64, f64)> = (0..59)
        .filter_map(|k| {
            let a = t0 + k as f64;
            Some((mean_in(&w, a, a + 1.0)?, mean_in(&gyro, a, a + 1.0)?))
        })
        .collect();
    let n = pairs.len() as f64;
    let (mx, my) = (
        pairs.iter().map(|p| p.0).sum::<f64>() / n,
        pairs.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxy: f64 = pairs.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = pairs.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let syy: f64 = pairs.iter().map(|p| (p.1 - my).powi(2)).sum();
    let corr = sxy / (sxx * syy).sqrt();
    let slope = sxy / sxx;
    eprintln!(
        "KINEMATICS.YAW_RATE as deg/s vs gyro: {} s, correlation {corr:.3}, gyro = {slope:.3} × CAN \
         (CAN mean {:.3} °/s, gyro mean {:.3} °/s)",
        pairs.len(),
        mx.to_degrees(),
        my.to_degrees()
    );
    assert!(pairs.len() >= 55);
    assert!(corr >= 0.95, "{corr}");
    assert!(slope > 0.0, "counter-clockwise positive, as the gyro");
}

/// Label every recording of `recordings` with the maps of `maps` into `out/dataset`.
fn label_folder(recordings: &Path, maps: &Path, out: &Path, cfg: &Config) -> RunReport {
    let (found, ignored) = pipeline::find_recordings(recordings).unwrap();
    assert_eq!(
        found.len(),
        1,
        "one drive = one recording: {found:?} {ignored:?}"
    );
    let plan = RunPlan {
        recordings: found,
        ignored,
        maps: pipeline::load_maps(maps, None, cfg).unwrap(),
        out_dir: out.to_path_buf(),
        name: "dataset".into(),
        config: cfg.clone(),
        exports: vec![],
        force: false,
        threads: 2,
        wait: false,
        shard: None,
    };
    let r = pipeline::run_dataset(&plan, &pipeline::NoProgress).unwrap();
    assert!(r.failed.is_empty(), "{:?}", r.failed);
    r
}

/// (stamp, image) of every scan of a committed dataset's one recording.
fn scans_of(ds: &Path) -> Vec<(i64, serde_json::Value, Vec<f32>)> {
    let state = std::fs::read_dir(ds.join("state"))
        .unwrap()
        .next()
        .unwrap()
        .unwrap();
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(state.path()).unwrap()).unwrap();
    v["scans"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            let name = s["name"].as_str().unwrap();
            let (shape, data) =
                labeler::dataset::npy::read_npy_f32(&ds.join(format!("scans/{name}.npy"))).unwrap();
            assert_eq!(shape[2], 12);
            (s["stamp_ns"].as_i64().unwrap(), s.clone(), data)
        })
        .collect()
}

/// Largest |ΔP(road)| between two datasets' scans, after checking that they have the same
/// scans (stamps), the same points, ground and ignore flags.
fn compare(a: &Path, b: &Path) -> f64 {
    let (sa, sb) = (scans_of(a), scans_of(b));
    assert_eq!(sa.len(), sb.len());
    assert!(sa.len() >= 3, "{} scans", sa.len());
    let mut max_dp = 0f64;
    for ((ta, ma, ia), (tb, mb, ib)) in sa.iter().zip(&sb) {
        assert_eq!(ta, tb, "same scan stamps");
        for k in ["points", "ground_points", "ignored_points"] {
            assert_eq!(ma[k], mb[k], "{k} of scan {ta}");
        }
        for (px, (x, y)) in ia.chunks(12).zip(ib.chunks(12)).enumerate() {
            // Decoder channels and the ground / ignore flags are identical; P(road) moves with
            // the pose by the NMEA's printed precision.
            assert_eq!(x[..9], y[..9], "pixel {px} of scan {ta}");
            assert_eq!(x[10..], y[10..], "pixel {px} of scan {ta}");
            if x[9].is_finite() {
                max_dp = max_dp.max(f64::from((x[9] - y[9]).abs()));
            }
        }
    }
    max_dp
}

/// The NMEA's precision moves a point by at most Δd ≈ r·Δψ + Δp: heading and course printed
/// to 0.001° (half a step, 8.7e-6 rad, at the 120 m of the farthest labelled point ≈ 1.0 mm)
/// plus latitude / longitude to 1e-7 minute (≈ 0.1 mm) and σ to 1 mm. P = Φ(d/σ_b) moves by
/// at most φ(0)·Δd/σ_b + |∂P/∂σ_b|·Δσ_b ≤ 0.4 × 1.1 mm / 0.1 m + 0.24 × 0.5 mm / 0.1 m ≈ 0.0056
/// (σ_b ≥ γ = 0.1 m).
const P_ROAD_TOLERANCE: f64 = 0.006;

#[test]
fn simulated_drive_as_files_labels_like_its_bag() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    simulate(dir, "5", "1.5s", &["--no-truth"]);
    let bag = dir.join("recordings/roundabout_s5.mcap");
    let files = dir.join("files/roundabout_s5");
    let written = labeler::sim::files::write_drive_files(&bag, &files, "roundabout_s5").unwrap();
    assert!(
        written.data_packets > 2000 && written.fixes >= 15,
        "{written:?}"
    );
    assert_eq!(written.position_packets, written.fixes);
    let mut cfg = Config::default();
    cfg.select.every_m = 3.0;
    cfg.dataset.previews = false;
    cfg.dataset.grids = false;
    cfg.dataset.birdseye = false;
    let maps = dir.join("maps");
    // A sharded run cuts the drive folder into time windows by its capture's span, as a bag.
    let (found, _) = pipeline::find_recordings(&dir.join("files")).unwrap();
    let units = pipeline::shard::plan_units(&found, 0.5, &cfg.recording);
    assert_eq!(units.len(), 3, "1.5 s in 0.5 s windows: {units:?}");
    let from_bag = label_folder(&dir.join("recordings"), &maps, &dir.join("out_bag"), &cfg);
    let from_files = label_folder(&dir.join("files"), &maps, &dir.join("out_files"), &cfg);
    assert_eq!(from_files.manifest.lost, 0, "{:?}", from_files.manifest);
    assert_eq!(from_bag.manifest.scans, from_files.manifest.scans);
    let dp = compare(&dir.join("out_bag/dataset"), &dir.join("out_files/dataset"));
    eprintln!(
        "{} scans, same stamps and flags; max |ΔP(road)| bag vs files {dp:.5}",
        from_files.manifest.scans
    );
    assert!(dp <= P_ROAD_TOLERANCE, "{dp}");

    // The same drive with only the pcap's position packets for GNSS (GPRMC: no GST, no
    // height, course over ground for the heading) and the simulator's σ configured: the same
    // fixes and headings as from the NMEA log.
    let pp = dir.join("pcap_only/roundabout_s5");
    std::fs::create_dir_all(&pp).unwrap();
    for f in [&written.pcap, &written.candump, &written.dbc] {
        std::fs::copy(f, pp.join(f.file_name().unwrap())).unwrap();
    }
    std::fs::write(
        pp.join("drive.toml"),
        "nmea = \"pcap\"\ngnss_sigma_m = 0.02\n",
    )
    .unwrap();
    let inputs_of = |d: &Path| {
        let fd = labeler::recording::file_drive::load(d).unwrap();
        let rec = labeler::recording::open(&fd.pcap).unwrap();
        motion::read_file_inputs(&fd, &rec, &cfg.motion, &cfg.vehicles).unwrap()
    };
    let (log, packets) = (inputs_of(&files), inputs_of(&pp));
    assert_eq!(packets.fixes.len(), log.fixes.len());
    for (a, b) in log.fixes.iter().zip(&packets.fixes) {
        assert_eq!(
            (a.stamp_ns, a.lat_deg, a.lon_deg),
            (b.stamp_ns, b.lat_deg, b.lon_deg)
        );
        assert_eq!((b.var_e_m2, b.var_n_m2), (0.02f64.powi(2), 0.02f64.powi(2)));
    }
    // The car moves from the start (course over ground needs 1 m/s): one heading per fix.
    assert_eq!(packets.headings.len(), log.headings.len());
    for (a, b) in log.headings.iter().zip(&packets.headings) {
        assert_eq!(a.stamp_ns, b.stamp_ns);
        assert!((a.yaw_rad - b.yaw_rad).abs() < 1e-12, "course = heading");
    }
    assert_eq!(packets.speeds, log.speeds, "CAN speeds");
}

/// `simulate --layout files` writes the drive folder (and no bag), `labeler run` finds it as
/// one recording among the recordings and labels it, and `inspect` reads its pcap's NMEA.
#[test]
fn simulate_layout_files_then_run_through_the_binary() {
    use crate::common::{labeler_in, ok_json};
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    simulate(dir, "5", "0.6s", &["--no-truth", "--layout", "files"]);
    let drive = dir.join("recordings/roundabout_s5");
    for f in [
        "roundabout_s5.pcap",
        "roundabout_s5.nmea",
        "roundabout_s5.candump.log",
    ] {
        assert!(drive.join(f).is_file(), "{f}");
    }
    assert!(drive.join("roundabout_s5.dbc").is_file() && drive.join("drive.toml").is_file());
    let left: Vec<_> = std::fs::read_dir(dir.join("recordings"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    assert!(
        !left.iter().any(|n| n.ends_with(".mcap")),
        "no bag left: {left:?}"
    );
    let v = ok_json(labeler_in(dir).args(["--json", "run", "--every", "2m", "--threads", "2"]));
    assert_eq!(v["recordings"], 1, "{v}");
    assert_eq!(v["relabelled"][0], "roundabout_s5", "{v}");
    assert!(v["scans"].as_u64().unwrap() >= 2, "{v}");
    assert_eq!(v["lost"], 0, "{v}");
    let m: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("out/dataset/manifest.json")).unwrap())
            .unwrap();
    assert_eq!(m["recordings"].as_array().unwrap().len(), 1, "{m}");
}

/// The GPRMC of a real HDL-32E capture's position packets (VeloView's Monterey sample) as a
/// drive's GNSS (`nmea = "pcap"`): every packet's sentence passes its checksum, one fix per
/// second of UTC, dated from the RMC.
#[test]
fn real_position_packets_give_dated_fixes() {
    let Some(pcap) = real("velodyne/veloview_hdl32e_monterey_1.5s_gprmc.pcap") else {
        return;
    };
    let rec = labeler::recording::open(&pcap).unwrap();
    let sentences: Vec<String> = rec
        .position_packets()
        .unwrap()
        .map(|p| p.unwrap().nmea)
        .collect();
    assert_eq!(sentences.len(), 299);
    let mut times: Vec<&str> = sentences
        .iter()
        .map(|s| s.split(',').nth(1).unwrap())
        .collect();
    times.dedup();
    let tmp = tempfile::tempdir().unwrap();
    let fd = labeler::recording::file_drive::FileDrive {
        dir: tmp.path().to_path_buf(),
        pcap: pcap.clone(),
        nmea: labeler::recording::file_drive::NmeaSource::PositionPackets,
        candump: None,
        dbc: None,
        nmea_offset_ns: 0,
        can_offset_ns: 0,
        nmea_date: None,
        can_interface: None,
        gnss_sigma_m: Some(2.0),
    };
    let cfg = Config::default();
    let inputs = motion::read_file_inputs(&fd, &rec, &cfg.motion, &cfg.vehicles).unwrap();
    assert!(inputs.skipped.is_empty(), "{:?}", inputs.skipped);
    assert_eq!(inputs.fixes.len(), times.len(), "{times:?}");
    let f = inputs.fixes[0];
    // $GPRMC,220632,A,3707.8324,N,12139.2864,W,…,111212: 2012-12-11 22:06:32 UTC.
    assert_eq!(f.stamp_ns, 1_355_263_592_000_000_000);
    assert!((f.lat_deg - (37.0 + 7.8324 / 60.0)).abs() < 1e-12);
    assert!((f.lon_deg + (121.0 + 39.2864 / 60.0)).abs() < 1e-12);
    assert_eq!(f.var_e_m2, 4.0);
    // Standing still (0.0 knots): no course, so no heading.
    assert!(inputs.headings.is_empty());
    eprintln!(
        "{} position packets, {} fixes ({:?}), speed source {:?}",
        sentences.len(),
        inputs.fixes.len(),
        times,
        inputs.speed_source
    );
}
