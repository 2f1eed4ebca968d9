//! Labelled scans per second: decode + compensation + ground + map queries + labels, writing
//! excluded, on one core and on two; and a whole `labeler run` over a simulated recording as
//! a multiple of real time.

use std::path::Path;
use std::process::Command;
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use rayon::prelude::*;

use labeler::config::Config;
use labeler::geo::Projector;
use labeler::map::{self, RoadMap};
use labeler::motion;
use labeler::pipeline::{self, LabelSetup, ScanMotion};
use labeler::recording;
use labeler::sensor::velodyne::Scan;

fn labeler_bin() -> std::path::PathBuf {
    // target/release/deps/label-… → target/release/labeler
    let exe = std::env::current_exe().unwrap();
    exe.parent().unwrap().parent().unwrap().join("labeler")
}

fn simulate(dir: &Path, seconds: &str, no_truth: bool) {
    let mut c = Command::new(labeler_bin());
    c.current_dir(dir).args([
        "simulate",
        "--town",
        "roundabout",
        "--seed",
        "11",
        "--duration",
        seconds,
        "--out",
        "recordings",
        "--maps",
        "maps",
    ]);
    if no_truth {
        c.arg("--no-truth");
    }
    assert!(
        c.status().unwrap().success(),
        "simulate failed (cargo build --release first)"
    );
}

fn bench_label(c: &mut Criterion) {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    simulate(dir, "3s", true);
    let cfg = Config::default();
    let bag = dir.join("recordings/roundabout_s11.mcap");
    let rec = recording::open(&bag).unwrap();
    let inputs = motion::read_inputs(&rec, &cfg.motion, &cfg.vehicles, None).unwrap();
    let bytes = std::fs::read(dir.join("maps/roundabout_s11.osm")).unwrap();
    let source = map::parse(&bytes, &cfg.map.classes()).unwrap();
    let projector = Projector::new(&cfg.map.crs, source.extent()).unwrap();
    let road = RoadMap::build(&source.project(&projector).unwrap()).unwrap();
    let trajectory =
        motion::Trajectory::new(&inputs, &projector, cfg.motion.max_pose_gap_s).unwrap();
    let mut scans: Vec<Scan> = Vec::new();
    let mut due = |_t: i64| true;
    let mut keep = |s: Scan| {
        if s.complete {
            scans.push(s);
        }
        Ok(())
    };
    pipeline::decode_selected(
        &rec,
        None,
        &cfg.decode,
        &mut due,
        None,
        &Default::default(),
        &mut keep,
    )
    .unwrap();
    let jobs: Vec<(Scan, ScanMotion)> = scans
        .into_iter()
        .filter_map(|s| {
            let base = trajectory.pose_at(s.start_ns)?;
            let m = ScanMotion::at_scan(
                &trajectory,
                cfg.motion.compensation,
                base,
                s.start_ns,
                s.end_ns,
            );
            Some((s, m))
        })
        .collect();
    assert!(jobs.len() >= 10, "{} scans", jobs.len());
    let setup = LabelSetup {
        ground: &cfg.ground,
        label: &cfg.label,
        compensation: cfg.motion.compensation,
        road: &road,
        extrinsics: &inputs.extrinsics,
        columns: cfg.decode.columns,
        sensor_height_m: inputs.extrinsics.lidar_in_base.t[2] as f32,
    };
    let points: usize = jobs.iter().map(|j| j.0.points.len()).sum();
    println!(
        "label bench: {} rotations, {:.0} points each",
        jobs.len(),
        points as f64 / jobs.len() as f64
    );

    let mut g = c.benchmark_group("label");
    g.throughput(Throughput::Elements(jobs.len() as u64));
    g.sample_size(10);
    for threads in [1usize, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        g.bench_function(format!("scans_{threads}_threads"), |b| {
            b.iter(|| {
                pool.install(|| {
                    jobs.par_iter()
                        .map(|(s, m)| pipeline::label_scan(&setup, s, m).road_points)
                        .sum::<u64>()
                })
            })
        });
    }
    g.finish();
}

/// A whole `labeler run --every 10m` over a 60 s drive (release binary), against the drive's
/// duration. Printed, not a criterion measurement: one run is seconds long. Knobs:
/// `LABEL_BENCH_DRIVE_S` (drive length to simulate, s) or `LABEL_BENCH_DRIVE_DIR`, a folder
/// holding `recordings/` and `maps/` from an earlier `labeler simulate` (a 10-minute drive
/// takes minutes to simulate), then labelled into a temporary folder. CPU time (user + sys of
/// the run) is printed too: on a loaded machine it moves less than wall time.
fn bench_whole_run(_c: &mut Criterion) {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let (recordings, maps) = match std::env::var("LABEL_BENCH_DRIVE_DIR") {
        Ok(d) => {
            let d = std::path::PathBuf::from(d);
            (d.join("recordings"), d.join("maps"))
        }
        Err(_) => {
            let seconds: f64 = std::env::var("LABEL_BENCH_DRIVE_S")
                .ok()
                .and_then(|s| s.parse().ok())
                .unwrap_or(60.0);
            simulate(dir, &format!("{seconds}s"), true);
            (dir.join("recordings"), dir.join("maps"))
        }
    };
    let cpu_before = children_cpu_s();
    let t = Instant::now();
    let out = Command::new(labeler_bin())
        .current_dir(dir)
        .arg("--json")
        .arg("run")
        .args(["--every", "10m", "--force", "--out"])
        .arg(dir.join("out"))
        .arg("--recordings")
        .arg(&recordings)
        .arg("--maps")
        .arg(&maps)
        .output()
        .unwrap();
    let wall = t.elapsed().as_secs_f64();
    let cpu = children_cpu_s() - cpu_before;
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).lines().last().unwrap()).unwrap();
    let seconds = drive_seconds(&dir.join("out/dataset/manifest.json")).unwrap_or(f64::NAN);
    println!(
        "whole run: {seconds:.0} s drive, {} scans labelled in {wall:.2} s wall ({cpu:.1} s CPU) = {:.0}× real time",
        s["scans"],
        seconds / wall
    );
}

/// Recorded duration summed over the manifest's recordings, seconds.
fn drive_seconds(manifest: &Path) -> Option<f64> {
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(manifest).ok()?).ok()?;
    Some(
        m["recordings"]
            .as_array()?
            .iter()
            .filter_map(|r| r["duration_s"].as_f64())
            .sum(),
    )
}

/// User + system CPU seconds of the finished children of this process.
fn children_cpu_s() -> f64 {
    // SAFETY: getrusage fills the struct we pass and touches nothing else.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut u) } != 0 {
        return f64::NAN;
    }
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    tv(u.ru_utime) + tv(u.ru_stime)
}

criterion_group!(benches, bench_label, bench_whole_run);
criterion_main!(benches);
