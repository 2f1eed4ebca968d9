//! Issue 6 acceptance, end to end through the binary: a simulated roundabout drive with moving
//! traffic written as a real recording (MCAP bag, DBC, Lanelet2 map), labelled by `labeler
//! run`, the three GLR variants trained on that dataset with `labeler classify train`, then
//! `labeler roadmap` with the three models. Its objects.jsonl is scored against the simulator's
//! vehicle boxes (`sim::drive::Traffic::prims`) and its last RoadGrid against the road cells the
//! vehicles crossed.
//!
//! Truth per rotation: the vehicle boxes at the rotation's mid time, in the LiDAR frame at the
//! rotation's start (truth_scans row with the same start_ns as the roadmap stamp_ns). A vehicle
//! counts when it lies wholly inside the grid and has ≥ 30 truth echoes on its body; it is
//! found when an object's extent overlaps its box's extent (the rule of tests/mapper_sim.rs).

use std::collections::HashMap;
use std::fs;
use std::io::BufWriter;
use std::path::Path;

use labeler::dataset::npy::read_npy_f32;
use labeler::evidential::features::FeatureSet;
use labeler::evidential::mapper::{cell_index, MapperConfig};
use labeler::sim::truth;
use labeler::sim::{self, SimConfig};
use serde_json::Value;

use crate::common::{label_short_drive, labeler_in, ok_json};

use crate::common::traffic::{lidar_to_map_xy, to_lidar, vehicle_boxes, BoxMap};

const SEED: u64 = 5;
/// A truth vehicle counts when it has at least this many truth echoes in the rotation.
const MIN_POINTS: usize = 30;
/// Rotations before recall is counted: the RoadGrid needs road evidence to conflict with.
const WARM_UP: usize = 3;
const DRIVE_S: f64 = 6.0;
/// Traffic advanced along its paths so that vehicles cross the grid within a short drive.
const TRAFFIC_ADVANCE_S: f64 = 3.5;

/// Write the drive as `labeler simulate` does (map, DBC, bag, truth), with the traffic advanced.
fn write_recording(dir: &Path, world: &sim::World, cfg: &SimConfig) -> sim::DriveSummary {
    let stem = format!("roundabout_s{SEED}");
    fs::create_dir_all(dir.join("recordings")).unwrap();
    fs::create_dir_all(dir.join("maps")).unwrap();
    let mut map = BufWriter::new(fs::File::create(dir.join(format!("maps/{stem}.osm"))).unwrap());
    sim::write_map(world, cfg, &mut map).unwrap();
    drop(map);
    fs::write(dir.join(format!("recordings/{stem}.dbc")), sim::output::DBC).unwrap();
    let file = |ext: &str| {
        BufWriter::new(fs::File::create(dir.join(format!("truth/{stem}.{ext}"))).unwrap())
    };
    // Truth outside recordings/ so that `labeler run` sees only the bag.
    fs::create_dir_all(dir.join("truth")).unwrap();
    let mut bag =
        BufWriter::new(fs::File::create(dir.join(format!("recordings/{stem}.mcap"))).unwrap());
    let (mut points, mut scans) = (file("truth_points.parquet"), file("truth_scans.parquet"));
    let s = sim::run_drive(
        world,
        cfg,
        SEED,
        DRIVE_S,
        &mut bag,
        &mut points,
        &mut scans,
        &mut |_| {},
    )
    .unwrap();
    drop((bag, points, scans));
    s
}

#[test]
fn roadmap_with_trained_glr_models_clusters_the_moving_vehicles() {
    let t_all = std::time::Instant::now();
    let cfg = SimConfig::default();
    assert!(cfg.moving_vehicles > 0);
    let mut world = sim::build_world("roundabout", SEED, &cfg).unwrap();
    for (_, t0) in &mut world.traffic.paths {
        *t0 += TRAFFIC_ADVANCE_S;
    }
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let summary = write_recording(dir, &world, &cfg);
    eprintln!(
        "simulated {} scans, {} points ({:.1} s)",
        summary.scans,
        summary.points,
        t_all.elapsed().as_secs_f64()
    );

    let (run, split) = label_short_drive(dir, "2m");
    eprintln!("run: {run} ({:.1} s)", t_all.elapsed().as_secs_f64());
    eprintln!("split: {split}");
    let mut models = Vec::new();
    for set in FeatureSet::ALL {
        let name = format!("{}.json", set.name());
        let s = ok_json(labeler_in(dir).args([
            "--json",
            "classify",
            "train",
            "out/dataset",
            "--features",
            set.name(),
            "--out",
            &name,
            "--max-points",
            "20000",
        ]));
        eprintln!("train {}: {s}", set.name());
        models.push(name);
    }
    eprintln!("trained ({:.1} s)", t_all.elapsed().as_secs_f64());
    let stem = format!("roundabout_s{SEED}");
    let rm = ok_json(labeler_in(dir).args([
        "--json",
        "roadmap",
        &format!("recordings/{stem}.mcap"),
        "--models",
        &models.join(","),
        "--out",
        "roadmap",
        "--foxglove",
    ]));
    eprintln!("roadmap: {rm} ({:.1} s)", t_all.elapsed().as_secs_f64());
    check_foxglove(
        &dir.join("roadmap"),
        rm["mapped"].as_u64().unwrap() as usize,
    );

    // Truth.
    let rows = truth::read_scans(&dir.join(format!("truth/{stem}.truth_scans.parquet"))).unwrap();
    let truth_points =
        truth::read_points(&dir.join(format!("truth/{stem}.truth_points.parquet"))).unwrap();
    // The decoded rotation starts at its first firing; the simulator's row at its cut: the
    // nearest row within a few ms is the same rotation.
    let max_dt_ns = std::cell::Cell::new(0i64);
    let nearest = |stamp_ns: i64| -> Option<&truth::ScanTruthRow> {
        let r = rows.iter().min_by_key(|r| (r.start_ns - stamp_ns).abs())?;
        let dt = (r.start_ns - stamp_ns).abs();
        max_dt_ns.set(max_dt_ns.get().max(dt));
        (dt < 5_000_000).then_some(r)
    };
    let mut objects: HashMap<i64, Vec<Value>> = HashMap::new();
    for line in fs::read_to_string(dir.join("roadmap/objects.jsonl"))
        .unwrap()
        .lines()
    {
        let v: Value = serde_json::from_str(line).unwrap();
        objects
            .entry(v["stamp_ns"].as_i64().unwrap())
            .or_default()
            .push(v);
    }
    let csv = fs::read_to_string(dir.join("roadmap/roadmap.csv")).unwrap();
    let mapped: Vec<(i64, String)> = csv
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[1].parse().unwrap(), f[f.len() - 1].to_string())
        })
        .collect();
    assert!(mapped.len() >= 20, "{} rotations mapped", mapped.len());

    let mcfg = MapperConfig::default();
    let spec = mcfg.spec();
    let (mut truth_vehicles, mut found, mut unmatched) = (0usize, 0usize, 0usize);
    let (mut objects_scored, mut other_objects) = (0usize, 0usize);
    let mut footprints: Vec<BoxMap> = Vec::new();
    for (k, (stamp_ns, _)) in mapped.iter().enumerate() {
        let Some(row) = nearest(*stamp_ns) else {
            unmatched += 1;
            continue;
        };
        let t_s = ((row.start_ns + row.end_ns) / 2 - summary.start_ns) as f64 * 1e-9;
        let boxes = vehicle_boxes(&world, t_s);
        footprints.extend(boxes.iter().copied());
        if k < WARM_UP {
            continue;
        }
        let pts: Vec<[f64; 3]> = truth_points
            .scan(row.scan)
            .iter()
            .map(|p| to_lidar(row, [f64::from(p.x_m), f64::from(p.y_m), f64::from(p.z_m)]))
            .collect();
        let objs = objects.get(stamp_ns).map(Vec::as_slice).unwrap_or(&[]);
        // Objects away from every moving vehicle (static obstacles on the road, or false alarms).
        let extents: Vec<[f64; 4]> = boxes
            .iter()
            .map(|b| {
                let cs = b
                    .corners()
                    .map(|c| to_lidar(row, [c[0], c[1], row.lidar_xyz_m[2]]));
                cs.iter()
                    .fold([f64::MAX, f64::MIN, f64::MAX, f64::MIN], |a, c| {
                        [
                            a[0].min(c[0]),
                            a[1].max(c[0]),
                            a[2].min(c[1]),
                            a[3].max(c[1]),
                        ]
                    })
            })
            .collect();
        objects_scored += objs.len();
        other_objects += objs
            .iter()
            .filter(|o| {
                !extents.iter().any(|e| {
                    o["min_x_m"].as_f64().unwrap() <= e[1] + 0.5
                        && o["max_x_m"].as_f64().unwrap() >= e[0] - 0.5
                        && o["min_y_m"].as_f64().unwrap() <= e[3] + 0.5
                        && o["max_y_m"].as_f64().unwrap() >= e[2] - 0.5
                })
            })
            .count();
        for b in &boxes {
            let n = pts
                .iter()
                .filter(|q| {
                    cell_index(&spec, q[0], q[1]).is_some()
                        && (mcfg.z_min_m..=mcfg.z_max_m).contains(&q[2])
                        && q[2] > -1.5
                        && b.contains(lidar_to_map_xy(row, [q[0], q[1]]), 0.5)
                })
                .count();
            let cs = b
                .corners()
                .map(|c| to_lidar(row, [c[0], c[1], row.lidar_xyz_m[2]]));
            let inside = cs.iter().all(|c| cell_index(&spec, c[0], c[1]).is_some());
            if std::env::var_os("ROADMAP_SIM_DEBUG").is_some() {
                let q = to_lidar(row, [b.c[0], b.c[1], row.lidar_xyz_m[2]]);
                eprintln!(
                    "rotation {k}: truth vehicle at ({:.1}, {:.1}) m, {n} echoes, inside {inside}",
                    q[0], q[1]
                );
            }
            if n < MIN_POINTS || !inside {
                continue;
            }
            truth_vehicles += 1;
            let (x0, x1) = cs
                .iter()
                .fold((f64::MAX, f64::MIN), |a, c| (a.0.min(c[0]), a.1.max(c[0])));
            let (y0, y1) = cs
                .iter()
                .fold((f64::MAX, f64::MIN), |a, c| (a.0.min(c[1]), a.1.max(c[1])));
            let hit = objs.iter().any(|o| {
                o["min_x_m"].as_f64().unwrap() <= x1
                    && o["max_x_m"].as_f64().unwrap() >= x0
                    && o["min_y_m"].as_f64().unwrap() <= y1
                    && o["max_y_m"].as_f64().unwrap() >= y0
            });
            found += usize::from(hit);
            eprintln!(
                "rotation {k}: vehicle at ({:.1}, {:.1}) m, {n} echoes, {} objects, found {hit}",
                (x0 + x1) / 2.0,
                (y0 + y1) / 2.0,
                objs.len()
            );
        }
    }
    eprintln!(
        "roadmap stamp vs truth scan start: at most {:.3} ms apart",
        max_dt_ns.get() as f64 * 1e-6
    );
    assert_eq!(unmatched, 0, "roadmap stamps without a truth scan");

    // Road cells a vehicle covered earlier and no vehicle covers at the last rotation.
    let (last_stamp, last_file) = mapped.last().unwrap();
    let last = nearest(*last_stamp).unwrap();
    let t_s = ((last.start_ns + last.end_ns) / 2 - summary.start_ns) as f64 * 1e-9;
    let now = vehicle_boxes(&world, t_s);
    let (shape, g) = read_npy_f32(&dir.join("roadmap").join(last_file)).unwrap();
    assert_eq!(shape, vec![spec.rows, spec.cols, 5]);
    let (mut crossed_cells, mut kept) = (0usize, 0usize);
    for i in 0..spec.rows * spec.cols {
        let c = &g[i * 5..][..5];
        let [x, y] = spec.cell_centre_sensor(i / spec.cols, i % spec.cols);
        let p = lidar_to_map_xy(last, [x, y]);
        let crossed = footprints.iter().any(|b| b.contains(p, -0.4));
        let occupied = now.iter().any(|b| b.contains(p, 1.0));
        if !crossed || occupied || c[4] == 0.0 || c[0] + c[1] == 0.0 {
            continue;
        }
        crossed_cells += 1;
        kept += usize::from(c[0] > c[1]);
    }
    let recall = found as f64 / truth_vehicles.max(1) as f64;
    let kept_frac = kept as f64 / crossed_cells.max(1) as f64;
    eprintln!(
        "{} rotations mapped, {} objects; vehicle recall {found}/{truth_vehicles} = {recall:.3}; \
         crossed road cells with m(R) > m(¬R): {kept}/{crossed_cells} = {kept_frac:.3}; \
         {other_objects}/{objects_scored} objects after warm-up away from every moving vehicle; total {:.1} s",
        mapped.len(),
        objects.values().map(Vec::len).sum::<usize>(),
        t_all.elapsed().as_secs_f64()
    );
    assert!(
        truth_vehicles >= 5,
        "too few vehicle sightings to measure: {truth_vehicles}"
    );
    assert!(recall >= 0.9, "recall {recall}");
    assert!(
        crossed_cells >= 50,
        "too few crossed cells: {crossed_cells}"
    );
    assert!(kept_frac >= 0.9, "crossed road kept {kept_frac}");
}

/// `roadmap --foxglove`: one foxglove.Grid and one SceneUpdate per mapped rotation; the first
/// grid's m_road equals roadgrid/000000.npy re-laid out (Foxglove columns along +x).
fn check_foxglove(out: &Path, mapped: usize) {
    use foxglove::messages::Grid;
    use foxglove::Decode;
    let bytes = fs::read(out.join("roadmap.mcap")).unwrap();
    let mut grids = Vec::new();
    let mut counts: HashMap<String, usize> = HashMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().unwrap().name.clone();
        *counts
            .entry(format!("{} {schema}", m.channel.topic))
            .or_default() += 1;
        if m.channel.topic == "/road_grid" {
            grids.push((m.log_time, Grid::decode(&m.data[..]).unwrap()));
        }
    }
    assert_eq!(counts["/road_grid foxglove.Grid"], mapped, "{counts:?}");
    assert_eq!(
        counts["/objects foxglove.SceneUpdate"], mapped,
        "{counts:?}"
    );
    assert_eq!(counts["/tf foxglove.FrameTransform"], mapped, "{counts:?}");
    grids.sort_by_key(|g| g.0);
    let g = &grids[0].1;
    let (shape, v) = read_npy_f32(&out.join("roadgrid/000000.npy")).unwrap();
    let (rows, cols) = (shape[0], shape[1]);
    assert_eq!(g.column_count as usize, rows);
    assert_eq!(g.cell_stride, 12);
    for (r, c) in [(0, 0), (rows / 2, cols / 3), (rows - 1, cols - 1)] {
        let k = ((cols - 1 - c) * rows + (rows - 1 - r)) * 12;
        let m_road = f32::from_le_bytes(g.data[k..k + 4].try_into().unwrap());
        assert_eq!(m_road, v[(r * cols + c) * shape[2]], "cell ({r}, {c})");
    }
}
