//! The evidential road-grid mapper on a simulated roundabout drive with moving vehicles,
//! against simulator truth: the moving vehicles' boxes (`sim::drive::Traffic::prims`) and the
//! per-point truth classes.
//!
//! Points: the truth echoes (`*.truth_points.parquet`, true hit points in the map frame at their
//! firing time) expressed in the LiDAR frame at the scan's start (`*.truth_scans.parquet`), i.e.
//! a perfectly motion-compensated scan; decoding and compensation are tested elsewhere
//! (tests/sim/decode.rs, tests/motion_sim.rs) and would only add their own errors here. Masses
//! come from the truth class with 5 % random flips, standing in for the classifier fusion.
//! EgoMotion from the true base_link poses (the CAN EKF is tested in `evidential::odometry`).

use std::io::Cursor;

use labeler::evidential::mapper::{GridPoint, Mapper, MapperConfig};
use labeler::evidential::odometry::ego_motion;
use labeler::evidential::Mass;
use labeler::sim::truth::{self, CLASS_ROAD};
use labeler::sim::{self, SimConfig};
use rand::{Rng, SeedableRng};

use crate::common::traffic::{lidar_to_map_xy, to_lidar, vehicle_boxes, BoxMap};

const SEED: u64 = 5;
/// A truth vehicle counts when it has at least this many projected points in the scan.
const MIN_POINTS: usize = 30;
/// Scans before recall is counted: the RoadGrid needs road evidence to conflict with.
const WARM_UP: usize = 3;
const DRIVE_S: f64 = 3.5;
const TRAFFIC_ADVANCE_S: f64 = 3.5;

struct Outcome {
    truth_vehicles: usize,
    found: usize,
    crossed_cells: usize,
    crossed_road_kept: usize,
    objects_total: usize,
    mean_step_ms: f64,
}

/// Run the mapper (`cfg`) over the drive; recall of the moving vehicles and the state of the
/// road cells they crossed at the end.
fn run(
    cfg: &MapperConfig,
    world: &sim::World,
    rows: &[truth::ScanTruthRow],
    scans: &[Vec<GridPoint>],
    start_ns: i64,
    lidar_xy: [f64; 2],
) -> Outcome {
    let spec = cfg.spec();
    let mut mapper = Mapper::new(cfg);
    let mut out = Outcome {
        truth_vehicles: 0,
        found: 0,
        crossed_cells: 0,
        crossed_road_kept: 0,
        objects_total: 0,
        mean_step_ms: 0.0,
    };
    let mut footprints: Vec<BoxMap> = Vec::new();
    let mut elapsed = 0.0;
    for (k, (row, points)) in rows.iter().zip(scans).enumerate() {
        let motion = if k == 0 {
            Default::default()
        } else {
            let p = &rows[k - 1];
            ego_motion(
                [p.base_xyz_m[0], p.base_xyz_m[1], p.base_yaw_rad],
                [row.base_xyz_m[0], row.base_xyz_m[1], row.base_yaw_rad],
                lidar_xy,
            )
        };
        let t0 = std::time::Instant::now();
        let report = mapper.step(points, motion);
        elapsed += t0.elapsed().as_secs_f64();
        out.objects_total += report.objects.len();
        let t_s = ((row.start_ns + row.end_ns) / 2 - start_ns) as f64 * 1e-9;
        let boxes = vehicle_boxes(world, t_s);
        footprints.extend(boxes.iter().copied());
        if k < WARM_UP {
            continue;
        }
        for b in &boxes {
            // Projected points of this vehicle (in z range and in the grid).
            let n = points
                .iter()
                .filter(|p| {
                    let [x, y] = [f64::from(p.x_m), f64::from(p.y_m)];
                    labeler::evidential::mapper::cell_index(&spec, x, y).is_some()
                        && (cfg.z_min_m..=cfg.z_max_m).contains(&f64::from(p.z_m))
                        && b.contains(lidar_to_map_xy(row, [x, y]), 0.5)
                        && p.z_m > -1.5 // above the ground: the body
                })
                .count();
            if std::env::var_os("MAPPER_SIM_DEBUG").is_some() {
                let q = to_lidar(row, [b.c[0], b.c[1], row.lidar_xyz_m[2]]);
                eprintln!(
                    "scan {k}: vehicle at ({:.1}, {:.1}) in the sensor frame, {n} points",
                    q[0], q[1]
                );
            }
            // The box in the sensor frame; it must lie wholly inside the grid (a vehicle
            // entering over the edge stands on cells without road evidence yet).
            let cs = b
                .corners()
                .map(|c| to_lidar(row, [c[0], c[1], row.lidar_xyz_m[2]]));
            let inside = cs
                .iter()
                .all(|c| labeler::evidential::mapper::cell_index(&spec, c[0], c[1]).is_some());
            if n < MIN_POINTS || !inside {
                continue;
            }
            out.truth_vehicles += 1;
            let (x0, x1) = cs
                .iter()
                .fold((f64::MAX, f64::MIN), |a, c| (a.0.min(c[0]), a.1.max(c[0])));
            let (y0, y1) = cs
                .iter()
                .fold((f64::MAX, f64::MIN), |a, c| (a.0.min(c[1]), a.1.max(c[1])));
            let hit = report
                .objects
                .iter()
                .any(|o| o.min_x_m <= x1 && o.max_x_m >= x0 && o.min_y_m <= y1 && o.max_y_m >= y0);
            out.found += usize::from(hit);
        }
    }
    out.mean_step_ms = 1e3 * elapsed / scans.len() as f64;
    // Road cells that a vehicle covered earlier and no vehicle covers now.
    let last = rows.last().expect("rows");
    let t_s = ((last.start_ns + last.end_ns) / 2 - start_ns) as f64 * 1e-9;
    let now = vehicle_boxes(world, t_s);
    let g = mapper.road_grid();
    for i in 0..g.len() {
        let [x, y] = spec.cell_centre_sensor(i / spec.cols, i % spec.cols);
        let p = lidar_to_map_xy(last, [x, y]);
        // The inner part of the footprint (the vehicles drive on lane centres: road there).
        let crossed = footprints.iter().any(|b| b.contains(p, -0.4));
        let occupied = now.iter().any(|b| b.contains(p, 1.0));
        let m = g.mass(i);
        if !crossed || occupied || g.observed[i] == 0 || m.road + m.not_road == 0.0 {
            continue;
        }
        out.crossed_cells += 1;
        out.crossed_road_kept += usize::from(m.road > m.not_road);
    }
    out
}

#[test]
fn moving_vehicles_are_clustered_and_the_road_they_cross_stays_road() {
    let cfg = SimConfig::default();
    assert!(cfg.moving_vehicles > 0);
    assert_eq!(
        cfg.lidar_rpy_deg, [0.0; 3],
        "ego_motion assumes a yaw-aligned LiDAR"
    );
    let mut world = sim::build_world("roundabout", SEED, &cfg).unwrap();
    // Advance the traffic 3.5 s along its paths so that a vehicle crosses the grid within a
    // short drive (the simulator and the truth below both read `world.traffic`).
    for (_, t0) in &mut world.traffic.paths {
        *t0 += TRAFFIC_ADVANCE_S;
    }
    let (mut bag, mut points, mut scans) = (Cursor::new(Vec::new()), Vec::new(), Vec::new());
    let t0 = std::time::Instant::now();
    let summary = sim::run_drive(
        &world,
        &cfg,
        SEED,
        DRIVE_S,
        &mut bag,
        &mut points,
        &mut scans,
        &mut |_| {},
    )
    .unwrap();
    let dir = tempfile::tempdir().unwrap();
    let points_path = dir.path().join("points.parquet");
    let scans_path = dir.path().join("scans.parquet");
    std::fs::write(&points_path, &points).unwrap();
    std::fs::write(&scans_path, &scans).unwrap();
    let truth_points = truth::read_points(&points_path).unwrap();
    let rows = truth::read_scans(&scans_path).unwrap();
    eprintln!(
        "simulated {} scans, {} points in {:.1} s",
        rows.len(),
        truth_points.len(),
        t0.elapsed().as_secs_f64()
    );

    // Masses from truth: road → m(R) = 0.7, else m(¬R) = 0.7, m(Ω) = 0.3; 5 % flipped.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(17);
    let road = Mass {
        road: 0.7,
        not_road: 0.0,
        omega: 0.3,
    };
    let not_road = Mass {
        road: 0.0,
        not_road: 0.7,
        omega: 0.3,
    };
    let mut flips = 0usize;
    let grid_scans: Vec<Vec<GridPoint>> = rows
        .iter()
        .map(|row| {
            truth_points
                .scan(row.scan)
                .iter()
                .map(|p| {
                    let q = to_lidar(row, [f64::from(p.x_m), f64::from(p.y_m), f64::from(p.z_m)]);
                    let mut is_road = p.class == CLASS_ROAD;
                    if rng.random_bool(0.05) {
                        is_road = !is_road;
                        flips += 1;
                    }
                    GridPoint {
                        x_m: q[0] as f32,
                        y_m: q[1] as f32,
                        z_m: q[2] as f32,
                        mass: if is_road { road } else { not_road },
                    }
                })
                .collect()
        })
        .collect();
    let n_points: usize = grid_scans.iter().map(Vec::len).sum();
    assert_eq!(n_points as u64, summary.points);
    let lidar_xy = [cfg.lidar_xyz_m[0], cfg.lidar_xyz_m[1]];

    let paper = MapperConfig::default();
    let o = run(
        &paper,
        &world,
        &rows,
        &grid_scans,
        summary.start_ns,
        lidar_xy,
    );
    // Naive accumulation for contrast: thresholds no conflict reaches.
    let naive_cfg = MapperConfig {
        obstacle_threshold: 0.999_999,
        displaced_threshold: 0.999_999,
        ..paper
    };
    let naive = run(
        &naive_cfg,
        &world,
        &rows,
        &grid_scans,
        summary.start_ns,
        lidar_xy,
    );
    let recall = o.found as f64 / o.truth_vehicles.max(1) as f64;
    let kept = o.crossed_road_kept as f64 / o.crossed_cells.max(1) as f64;
    let kept_naive = naive.crossed_road_kept as f64 / naive.crossed_cells.max(1) as f64;
    eprintln!(
        "{} scans, {} points ({flips} flipped); mapper: {} objects reported, vehicle recall {}/{} = {recall:.3}; \
         crossed road cells with m(R) > m(¬R): {}/{} = {kept:.3} (naive accumulation: {}/{} = {kept_naive:.3}); \
         mean step {:.1} ms (debug build); {:.1} objects a scan",
        rows.len(),
        n_points,
        o.objects_total,
        o.found,
        o.truth_vehicles,
        o.crossed_road_kept,
        o.crossed_cells,
        naive.crossed_road_kept,
        naive.crossed_cells,
        o.mean_step_ms,
        o.objects_total as f64 / rows.len() as f64
    );
    assert!(
        o.truth_vehicles >= 5,
        "too few vehicle sightings to measure: {}",
        o.truth_vehicles
    );
    assert!(recall >= 0.9, "recall {recall}");
    assert!(
        o.crossed_cells >= 50,
        "too few crossed cells: {}",
        o.crossed_cells
    );
    assert!(kept >= 0.9, "crossed road kept {kept}");
    assert!(kept >= kept_naive);
}
