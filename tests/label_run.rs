//! End to end on simulated drives: `labeler run`, incremental reruns, `split`, `grids` and
//! `eval --truth` against the simulator's per-point truth (issue 5's acceptance checks).

use serde_json::Value;

use crate::common::{self, json_of, labeler_in, simulate};

#[test]
fn run_rerun_split_grids_and_eval_on_a_simulated_roundabout() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    simulate(dir, "3", "9s", &[]);

    // First run: labels one rotation every 10 m.
    let out = labeler_in(dir)
        .args(["--json", "run", "--every", "10m", "--export", "kitti,las"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = json_of(&out.stdout);
    assert_eq!(s["up_to_date"], false);
    let scans = s["scans"].as_u64().unwrap();
    // 9 s at up to 30 km/h from standstill: 40–75 m driven → 4 to 8 scans.
    assert!((4..=8).contains(&scans), "{s}");
    let ds = dir.join("out/dataset");
    let manifest: Value =
        serde_json::from_slice(&std::fs::read(ds.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["scans"].as_u64(), Some(scans));
    assert_eq!(manifest["image"]["rows"], 32);
    assert_eq!(manifest["image"]["cols"], 1800);
    assert_eq!(manifest["image"]["channels"].as_array().unwrap().len(), 12);
    let rec = &manifest["recordings"][0];
    assert_eq!(
        rec["extrinsics_source"]
            .as_str()
            .map(|s| s.contains("tf_static")),
        Some(true),
        "{rec}"
    );
    // Consecutive labelled scans are ≥ 10 m apart.
    let state: Value =
        serde_json::from_slice(&std::fs::read(ds.join("state/roundabout_s3.json")).unwrap())
            .unwrap();
    let pos: Vec<(f64, f64)> = state["scans"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            (
                s["east_m"].as_f64().unwrap(),
                s["north_m"].as_f64().unwrap(),
            )
        })
        .collect();
    for w in pos.windows(2) {
        let d = ((w[1].0 - w[0].0).powi(2) + (w[1].1 - w[0].1).powi(2)).sqrt();
        assert!(
            d > 8.0,
            "labelled scans {d:.2} m apart (straight-line, ≥ 10 m along the path)"
        );
    }
    for f in ["dataset.parquet", "splits/train.txt", "splits/val.txt"] {
        assert!(ds.join(f).exists(), "{f}");
    }
    let first = state["scans"][0]["name"].as_str().unwrap().to_string();
    for f in [
        format!("scans/{first}.npy"),
        format!("previews/{first}.png"),
        format!("previews/{first}_bev.png"),
        format!("grids/{first}.npy"),
        format!("kitti/velodyne/{first}.bin"),
        format!("kitti/labels/{first}.label"),
        format!("kitti/probs/{first}.bin"),
        format!("las/{first}.las"),
    ] {
        assert!(ds.join(&f).exists(), "{f}");
    }
    // The bird's-eye preview is a PNG of the grid (2 px per cell) plus the legend panel.
    let bev = image::open(ds.join(format!("previews/{first}_bev.png"))).unwrap();
    assert_eq!(
        (bev.width(), bev.height()),
        (250 * 2 + labeler::dataset::birdseye::LEGEND_W, 400 * 2)
    );
    check_kitti_sequence(&ds, &state);
    let train = std::fs::read_to_string(ds.join("splits/train.txt")).unwrap();
    let val = std::fs::read_to_string(ds.join("splits/val.txt")).unwrap();
    assert_eq!((train.lines().count() + val.lines().count()) as u64, scans);
    assert!(!ds.join("../.dataset.staging").exists());

    // Second run, nothing changed: nothing recomputed, files untouched.
    let stamp = std::fs::metadata(ds.join(format!("scans/{first}.npy")))
        .unwrap()
        .modified()
        .unwrap();
    let out = labeler_in(dir)
        .args(["--json", "run", "--every", "10m", "--export", "kitti,las"])
        .output()
        .unwrap();
    assert!(out.status.success());
    assert_eq!(json_of(&out.stdout)["up_to_date"], true);
    assert_eq!(
        std::fs::metadata(ds.join(format!("scans/{first}.npy")))
            .unwrap()
            .modified()
            .unwrap(),
        stamp
    );

    // Splits change without relabelling.
    let out = labeler_in(dir)
        .args([
            "--json",
            "split",
            "out/dataset",
            "--val",
            "0.5",
            "--tile",
            "20m",
            "--seed",
            "4",
            // 20 m tiles along a 220 m drive: a 50 m buffer would leave no training scan.
            "--buffer",
            "0",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let sp = json_of(&out.stdout);
    assert!(sp["val_scans"].as_u64().unwrap() >= 1, "{sp}");
    assert!(sp["train_tiles"].as_u64().unwrap() >= 1);

    // Ground-truth grids along the drive, every 5 m.
    let out = labeler_in(dir)
        .args([
            "--json",
            "grids",
            "recordings/roundabout_s3.mcap",
            "--every",
            "5m",
            "--out",
            "out/grids",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let g = json_of(&out.stdout);
    assert!(g["grids"].as_u64().unwrap() >= 2 * scans - 2, "{g}");
    assert!(dir.join("out/grids/000000.npy").exists());

    // Label quality against the simulator truth.
    let out = labeler_in(dir)
        .args(["--json", "eval", "out/dataset", "--truth"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let e = json_of(&out.stdout);
    println!("{}", serde_json::to_string_pretty(&e).unwrap());
    assert_eq!(e["scans"].as_u64(), Some(scans));
    assert_eq!(e["unmatched_points"], 0);
    let road_recall = e["ground"]["road_surface_recall"].as_f64().unwrap();
    let precision = e["ground"]["all"]["precision"].as_f64().unwrap();
    assert!(
        road_recall >= 0.98,
        "road-surface ground recall {road_recall}"
    );
    assert!(precision >= 0.95, "ground precision {precision}");
    // Both ground methods are reported; the dataset's (Chu's, the default for runs) agrees
    // with the labels' own ground scores, and Patchwork++ holds the same targets.
    let gm = e["ground_methods"].as_array().unwrap();
    assert_eq!(gm.len(), 2);
    assert_eq!(gm[0]["method"], "chu");
    assert_eq!(gm[0]["all"], e["ground"]["all"]);
    assert_eq!(gm[1]["method"], "patchwork");
    assert!(
        gm[1]["road_surface_recall"].as_f64().unwrap() >= 0.98,
        "{}",
        gm[1]
    );
    assert!(
        gm[1]["all"]["precision"].as_f64().unwrap() >= 0.95,
        "{}",
        gm[1]
    );
    for m in e["methods"].as_array().unwrap() {
        let soft = m["labels"]["brier"].as_f64().unwrap();
        let hard = m["labels"]["hard_brier"].as_f64().unwrap();
        assert!(
            soft < hard,
            "{}: soft Brier {soft} ≥ hard {hard}",
            m["compensation"]
        );
    }
}

#[test]
fn ctrv_beats_the_paper_compensation_at_70_kmh_in_curves() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    // Fast through the roundabout: lift the lateral-acceleration limit so curves are taken
    // at speed (up to 6 m/s², a sporty but physical turn).
    std::fs::write(
        dir.join("fast.toml"),
        "[sim]\nspeed_kmh = 70.0\nlateral_accel_mps2 = 6.0\nlong_accel_mps2 = 4.0\n",
    )
    .unwrap();
    let mut c = labeler_in(dir);
    c.args(["--config", "fast.toml"]);
    c.args([
        "simulate",
        "--town",
        "roundabout",
        "--seed",
        "5",
        "--duration",
        "8s",
        "--out",
        "recordings",
        "--maps",
        "maps",
    ]);
    c.assert().success();
    let out = labeler_in(dir)
        .args(["--config", "fast.toml", "--json", "run", "--every", "5m"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = labeler_in(dir)
        .args(["--json", "eval", "out/dataset", "--truth"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let e = json_of(&out.stdout);
    println!("{}", serde_json::to_string_pretty(&e).unwrap());
    let by = |name: &str| {
        e["methods"]
            .as_array()
            .unwrap()
            .iter()
            .find(|m| m["compensation"] == name)
            .unwrap()
            .clone()
    };
    let (paper, ctrv) = (by("paper"), by("ctrv"));
    let err = |m: &Value| m["horizontal_error_m"]["mean"].as_f64().unwrap();
    let brier = |m: &Value| m["labels"]["brier"].as_f64().unwrap();
    assert!(
        err(&ctrv) < err(&paper),
        "xy error ctrv {} vs paper {}",
        err(&ctrv),
        err(&paper)
    );
    assert!(
        brier(&ctrv) < brier(&paper),
        "Brier ctrv {} vs paper {}",
        brier(&ctrv),
        brier(&paper)
    );
}

#[test]
fn windowed_decoding_returns_the_rotations_of_a_continuous_decode() {
    use labeler::pipeline;
    use labeler::sensor::velodyne::{DecodeConfig, Scan, SkipPoints};
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    simulate(dir, "8", "1.6s", &[]);
    let bag = dir.join("recordings/roundabout_s8.mcap");
    let rec = labeler::recording::open(&bag).unwrap();
    let cfg = DecodeConfig::default();
    let mut all: Vec<Scan> = Vec::new();
    pipeline::decode_opened(&rec, None, &cfg, &mut |s| {
        all.push(s);
        Ok(())
    })
    .unwrap();
    let t0 = all[0].start_ns;
    let mut spans_hit = 0;
    // Windows opening at awkward places: mid-rotation, near a cut, right after one.
    for open_ms in [0i64, 37, 95, 99, 101, 250, 333, 712] {
        let from = t0 + open_ms * 1_000_000;
        let window = |skip: &SkipPoints| {
            let mut got: Vec<Scan> = Vec::new();
            pipeline::decode_selected(
                &rec,
                None,
                &cfg,
                &mut |t| t >= from && t < from + 400_000_000,
                None,
                skip,
                &mut |s| {
                    got.push(s);
                    Ok(())
                },
            )
            .unwrap();
            got
        };
        let got = window(&SkipPoints::default());
        // Leaving out the points of incomplete rotations, and of those starting in the
        // window's second 100 ms, changes nothing else: same rotations, same starts.
        let spans_ns = vec![(from + 100_000_000, from + 200_000_000)];
        let skip = SkipPoints {
            incomplete: true,
            spans_ns: spans_ns.clone().into(),
            ..Default::default()
        };
        let lean = window(&skip);
        assert_eq!(lean.len(), got.len(), "window at {open_ms} ms");
        for (a, b) in lean.iter().zip(&got) {
            let in_span = a.start_ns >= spans_ns[0].0 && a.start_ns <= spans_ns[0].1;
            assert_eq!(
                (a.start_ns, a.complete, a.packets),
                (b.start_ns, b.complete, b.packets)
            );
            if a.points_skipped {
                assert!(!a.complete || in_span, "window at {open_ms} ms");
            } else {
                assert!(a.complete, "window at {open_ms} ms");
                assert_eq!(a, b);
            }
        }
        // A 100 ms span holds the start of one rotation (less the margin, 90 % of them).
        let skipped_complete = lean
            .iter()
            .filter(|s| s.points_skipped && s.complete)
            .count();
        assert!(skipped_complete <= 1, "window at {open_ms} ms");
        spans_hit += skipped_complete;
        let complete: Vec<&Scan> = got.iter().filter(|s| s.complete).collect();
        assert!(
            !complete.is_empty(),
            "window at {open_ms} ms gave no rotation"
        );
        for s in complete {
            let twin = all
                .iter()
                .find(|a| a.start_ns == s.start_ns)
                .unwrap_or_else(|| panic!("window at {open_ms} ms: rotation at {} is not one of the continuous decode's", s.start_ns));
            assert_eq!(twin.points, s.points, "window at {open_ms} ms");
        }
    }
    assert!(
        spans_hit >= 5,
        "{spans_hit} of 8 windows skipped a complete rotation"
    );
}

#[test]
fn a_recording_without_gnss_is_named_and_leaves_the_dataset_alone() {
    let Some(bag) = common::real("velodyne/nebula_vlp16_dual.mcap") else {
        return;
    };
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    std::fs::create_dir_all(dir.join("recordings")).unwrap();
    std::fs::create_dir_all(dir.join("maps")).unwrap();
    std::os::unix::fs::symlink(&bag, dir.join("recordings/nebula_vlp16_dual.mcap")).unwrap();
    // Any map will do: the recording has no NavSatFix to place it.
    simulate(dir, "1", "0.2s", &[]);
    std::fs::remove_file(dir.join("recordings/roundabout_s1.mcap")).unwrap();
    let out = labeler_in(dir).args(["run"]).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("nebula_vlp16_dual.mcap") && err.contains("NavSatFix"),
        "{err}"
    );
    assert!(!dir.join("out/dataset").exists());
}

/// `kitti/poses.txt` and `times.txt` against the state's scan poses, recomputed here by plain
/// planar geometry: relative translation T0⁻¹·ti in the first lidar frame, relative yaw, and
/// the first pose the identity (the simulated lidar is mounted level).
fn check_kitti_sequence(ds: &std::path::Path, state: &Value) {
    let mut scans: Vec<&Value> = state["scans"].as_array().unwrap().iter().collect();
    scans.sort_by_key(|s| format!("{}.bin", s["name"].as_str().unwrap()));
    let mut bins: Vec<String> = std::fs::read_dir(ds.join("kitti/velodyne"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    bins.sort();
    let names: Vec<String> = scans
        .iter()
        .map(|s| format!("{}.bin", s["name"].as_str().unwrap()))
        .collect();
    assert_eq!(bins, names);
    let poses = std::fs::read_to_string(ds.join("kitti/poses.txt")).unwrap();
    let times = std::fs::read_to_string(ds.join("kitti/times.txt")).unwrap();
    let calib = std::fs::read_to_string(ds.join("kitti/calib.txt")).unwrap();
    assert!(
        calib.lines().any(|l| l == "Tr: 1 0 0 0 0 1 0 0 0 0 1 0"),
        "{calib}"
    );
    assert_eq!(poses.lines().count(), scans.len());
    assert_eq!(times.lines().count(), scans.len());
    let f = |s: &Value, k: &str| s[k].as_f64().unwrap();
    let s0 = scans[0];
    let (y0, e0, n0, u0) = (
        f(s0, "yaw_rad"),
        f(s0, "east_m"),
        f(s0, "north_m"),
        f(s0, "up_m"),
    );
    for ((s, line), t) in scans.iter().zip(poses.lines()).zip(times.lines()) {
        let m: Vec<f64> = line.split(' ').map(|v| v.parse().unwrap()).collect();
        assert_eq!(m.len(), 12, "{line}");
        let (de, dn) = (f(s, "east_m") - e0, f(s, "north_m") - n0);
        // The map displacement seen from the first scan's heading.
        let fwd = de * y0.cos() + dn * y0.sin();
        let left = -de * y0.sin() + dn * y0.cos();
        let up = f(s, "up_m") - u0;
        for (got, want) in [(m[3], fwd), (m[7], left), (m[11], up)] {
            assert!(
                (got - want).abs() < 1e-3,
                "{line}: translation {got} vs {want}"
            );
        }
        let dyaw = f(s, "yaw_rad") - y0;
        let got_yaw = m[4].atan2(m[0]);
        let wrapped = (got_yaw - dyaw + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
        assert!(wrapped.abs() < 1e-3, "{line}: yaw {got_yaw} vs {dyaw}");
        let dt = (s["stamp_ns"].as_i64().unwrap() - s0["stamp_ns"].as_i64().unwrap()) as f64 * 1e-9;
        let got_t: f64 = t.parse().unwrap();
        assert!((got_t - dt).abs() < 1e-5, "times {got_t} vs {dt}");
    }
    assert!(poses
        .lines()
        .next()
        .unwrap()
        .starts_with("1.000000000e0 0.000000000e0"));
}

#[test]
fn skipping_chunks_without_due_packets_decodes_the_same_rotations() {
    use labeler::pipeline;
    use labeler::recording::Recording;
    use labeler::sensor::velodyne::{DecodeConfig, Scan};
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    simulate(dir, "8", "1.6s", &[]);
    // The same messages in 64 KiB chunks: about one VelodyneScan per chunk.
    let bytes = std::fs::read(dir.join("recordings/roundabout_s8.mcap")).unwrap();
    let small = dir.join("small.mcap");
    let mut w = mcap::WriteOptions::new()
        .chunk_size(Some(64 * 1024))
        .compression(Some(mcap::Compression::Zstd))
        .create(std::io::BufWriter::new(
            std::fs::File::create(&small).unwrap(),
        ))
        .unwrap();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        w.write(&m.unwrap()).unwrap();
    }
    w.finish().unwrap();
    drop(w);
    let rec = labeler::recording::open(&small).unwrap();
    let cfg = DecodeConfig::default();
    // Windows that end with the last packet of a message, so that the next chunk is skipped
    // while a rotation is being assembled: mid-drive, and with every chunk after it skipped.
    let mut last_of: std::collections::BTreeMap<u64, i64> = Default::default();
    for p in rec.lidar_packets(None).unwrap() {
        let p = p.unwrap();
        last_of.insert(p.msg_index, p.stamp_ns);
    }
    let t0 = *last_of.values().next().unwrap() - 100_000_000;
    let ms = |m: i64| t0 + m * 1_000_000;
    let last_near = |t: i64| *last_of.values().min_by_key(|s| (**s - t).abs()).unwrap();
    let cases = [
        vec![(ms(100), last_near(ms(500)) + 1), (ms(1100), ms(1500))],
        vec![(ms(100), last_near(ms(1000)) + 1)],
    ];
    let keep = |_: &str, ty: &str| !Recording::is_lidar_type(ty);
    for (k, windows) in cases.iter().enumerate() {
        let mut due = |t: i64| windows.iter().any(|&(a, b)| t >= a && t < b);
        let never_due = |a: i64, b: i64| windows.iter().all(|&(wa, wb)| b < wa || a >= wb);
        let mut decode = |skip: Option<&dyn Fn(i64, i64) -> bool>| {
            let mut got: Vec<Scan> = Vec::new();
            let summary = pipeline::decode_selected(
                &rec,
                None,
                &cfg,
                &mut due,
                skip,
                &Default::default(),
                &mut |s| {
                    got.push(s);
                    Ok(())
                },
            )
            .unwrap();
            (got, summary.skipped_messages)
        };
        let read_all = if k == 0 {
            // Before the inputs pass has noted the chunks' packet stamps nothing is skipped.
            let (got, skipped) = decode(Some(&never_due));
            assert_eq!(skipped, 0);
            assert!(rec.messages_kept(&keep).unwrap().indexed);
            got
        } else {
            decode(None).0
        };
        let (with_skips, skipped) = decode(Some(&never_due));
        assert!(
            skipped >= 3,
            "case {k}: {skipped} VelodyneScan messages skipped"
        );
        assert_eq!(read_all.len(), with_skips.len(), "case {k}");
        assert!(
            read_all.iter().filter(|s| s.complete).count() >= 2,
            "case {k}"
        );
        for (a, b) in read_all.iter().zip(&with_skips) {
            assert_eq!(
                (a.start_ns, a.complete),
                (b.start_ns, b.complete),
                "case {k}"
            );
            assert_eq!(a.points, b.points, "case {k}");
        }
    }
}

#[test]
fn eval_finds_the_recordings_and_maps_the_manifest_records() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("work");
    std::fs::create_dir_all(&dir).unwrap();
    simulate(&dir, "3", "2s", &[]);
    common::ok_json(labeler_in(&dir).args(["--json", "run", "--every", "3m"]));
    let manifest: Value =
        serde_json::from_slice(&std::fs::read(dir.join("out/dataset/manifest.json")).unwrap())
            .unwrap();
    let canon = |p: &str| std::fs::canonicalize(dir.join(p)).unwrap();
    assert_eq!(
        manifest["recordings_dir"]
            .as_str()
            .map(std::path::PathBuf::from),
        Some(canon("recordings"))
    );
    assert_eq!(
        manifest["maps_dir"].as_str().map(std::path::PathBuf::from),
        Some(canon("maps"))
    );
    // From another folder, with neither --recordings nor --maps.
    let elsewhere = tmp.path().join("elsewhere");
    std::fs::create_dir_all(&elsewhere).unwrap();
    let e = common::ok_json(
        labeler_in(&elsewhere)
            .args(["--json", "eval", "--truth"])
            .arg(dir.join("out/dataset")),
    );
    assert_eq!(e["scans"], manifest["scans"], "{e}");
    assert_eq!(e["unmatched_points"], 0);
    // An explicit folder still wins: an empty one has no recordings to find.
    let empty = tmp.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let out = labeler_in(&elsewhere)
        .args(["eval", "--truth", "--recordings"])
        .arg(&empty)
        .arg(dir.join("out/dataset"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
}
