//! Road geometry against closed forms and a brute-force oracle; raster against exact; grids.

use geo::{Contains, Intersects, Point};
use labeler::grid::{self, GridConfig, Pose};
use labeler::map::raster::RasterCache;
use labeler::map::{Class, MetricFeature, MetricShape, RoadMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::common::{lanelet, random_quads};

fn line(a: [f64; 2], b: [f64; 2], n: usize) -> Vec<[f64; 2]> {
    (0..=n)
        .map(|k| {
            let t = k as f64 / n as f64;
            [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]
        })
        .collect()
}

/// Two lanes along +x, x in [0, 100], y in [0, 3.5] and [3.5, 7]; the middle way is shared.
fn two_lane() -> Vec<MetricFeature> {
    let right = line([0.0, 0.0], [100.0, 0.0], 10);
    let mid = line([0.0, 3.5], [100.0, 3.5], 7);
    let left = line([0.0, 7.0], [100.0, 7.0], 5);
    vec![
        lanelet("lanelet 1", Class::Road, mid.clone(), right),
        // Second lane drawn in the opposite direction, bounds reversed against each other.
        lanelet(
            "lanelet 2",
            Class::Road,
            left.into_iter().rev().collect(),
            mid,
        ),
    ]
}

const N_RING: usize = 16; // vertices per quarter

fn arc(r: f64, q: usize) -> Vec<[f64; 2]> {
    (0..=N_RING)
        .map(|k| {
            let a = (q * N_RING + k) as f64 * std::f64::consts::TAU / (4 * N_RING) as f64;
            [r * a.cos(), r * a.sin()]
        })
        .collect()
}

/// Ring 12 m .. 20 m around the origin in four lanelets (64-gon), island in the middle.
fn roundabout() -> Vec<MetricFeature> {
    (0..4)
        .map(|q| {
            lanelet(
                format!("lanelet {q}"),
                Class::Road,
                arc(20.0, q),
                arc(12.0, q),
            )
        })
        .collect()
}

/// A + junction of two 7 m roads, 100 m long, four lanes overlapping in the middle.
fn junction() -> Vec<MetricFeature> {
    vec![
        lanelet(
            "lanelet 1",
            Class::Road,
            line([-50.0, 0.0], [50.0, 0.0], 4),
            line([-50.0, -3.5], [50.0, -3.5], 4),
        ),
        lanelet(
            "lanelet 2",
            Class::Road,
            line([-50.0, 3.5], [50.0, 3.5], 4),
            line([-50.0, 0.0], [50.0, 0.0], 4),
        ),
        lanelet(
            "lanelet 3",
            Class::Road,
            line([-3.5, -50.0], [-3.5, 50.0], 4),
            line([0.0, -50.0], [0.0, 50.0], 4),
        ),
        lanelet(
            "lanelet 4",
            Class::Road,
            line([0.0, -50.0], [0.0, 50.0], 4),
            line([3.5, -50.0], [3.5, 50.0], 4),
        ),
    ]
}

fn sd(map: &RoadMap, p: [f64; 2]) -> f64 {
    map.query(p).signed_distance_m
}

/// The union snaps vertices to a fixed-point lattice (~1e-8 relative to the map's size).
fn close(a: f64, b: f64) {
    assert!((a - b).abs() < 1e-7, "{a} vs {b}");
}

#[test]
fn two_lane_road_closed_form() {
    let map = RoadMap::build(&two_lane()).unwrap();
    close(map.road_area_m2(), 700.0);
    // Shared middle boundary is not an edge: perimeter only.
    close(map.edge_length_m(), 214.0);
    close(sd(&map, [50.0, 1.0]), 1.0);
    close(sd(&map, [50.0, 3.5]), 3.5);
    close(sd(&map, [50.0, 5.0]), 2.0);
    close(sd(&map, [50.0, -2.0]), -2.0);
    close(sd(&map, [-3.0, -4.0]), -5.0);
    close(sd(&map, [103.0, 11.0]), -5.0);
    close(sd(&map, [0.5, 3.5]), 0.5);
    assert_eq!(map.query([50.0, 1.0]).class, Class::Road);
    assert_eq!(map.query([50.0, 8.0]).class, Class::NotRoad);
}

#[test]
fn roundabout_island_is_a_hole() {
    let map = RoadMap::build(&roundabout()).unwrap();
    let n = (4 * N_RING) as f64;
    let c = (std::f64::consts::PI / n).cos(); // apothem / circumradius
                                              // Direction of an edge midpoint (between vertices 0 and 1).
    let mid = std::f64::consts::PI / n;
    let at = |r: f64, a: f64| [r * a.cos(), r * a.sin()];
    close(sd(&map, [0.0, 0.0]), -12.0 * c);
    assert_eq!(map.query([0.0, 0.0]).class, Class::NotRoad);
    close(
        sd(&map, at(16.0, mid)),
        (16.0 - 12.0 * c).min(20.0 * c - 16.0),
    );
    close(sd(&map, at(13.0, 5.0 * mid)), 13.0 - 12.0 * c);
    // Outside, towards a vertex: the vertex is nearest.
    close(sd(&map, at(25.0, 0.0)), -5.0);
    close(sd(&map, at(25.0, std::f64::consts::FRAC_PI_2)), -5.0);
    // One exterior and one hole, area = difference of the two 64-gons.
    assert_eq!(map.road_area().0.len(), 1);
    assert_eq!(map.road_area().0[0].interiors().len(), 1);
    let area_ngon = |r: f64| 0.5 * n * r * r * (std::f64::consts::TAU / n).sin();
    assert!((map.road_area_m2() - (area_ngon(20.0) - area_ngon(12.0))).abs() < 1e-6);
}

#[test]
fn junction_corners() {
    let map = RoadMap::build(&junction()).unwrap();
    close(sd(&map, [0.0, 0.0]), 3.5 * 2f64.sqrt());
    close(sd(&map, [5.0, 5.0]), -1.5);
    close(sd(&map, [55.0, 5.0]), -(5f64.hypot(1.5)));
    close(sd(&map, [10.0, 0.0]), 3.5);
    close(sd(&map, [4.0, 2.0]), 1.5);
    close(sd(&map, [2.0, 5.0]), 1.5);
    close(sd(&map, [-20.0, 30.0]), -16.5);
    close(map.road_area_m2(), 2.0 * 700.0 - 49.0);
}

/// Random quads + the test shapes; every query against brute force over all edges, with the
/// sign from geo's point-in-polygon.
#[test]
fn rtree_matches_brute_force() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut feats = junction();
    feats.extend(roundabout().into_iter().map(|mut f| {
        if let MetricShape::Lanelet { left, right } = &mut f.shape {
            for p in left.iter_mut().chain(right.iter_mut()) {
                p[0] += 60.0;
                p[1] += 60.0;
            }
        }
        f.id = format!("{} shifted", f.id);
        f
    }));
    feats.extend(random_quads(&mut rng, 5));
    let map = RoadMap::build(&feats).unwrap();
    let edges: Vec<_> = map.road_edges().collect();
    assert!(edges.len() > 100);
    for _ in 0..3000 {
        let p = [
            rng.random_range(-100.0..120.0),
            rng.random_range(-100.0..120.0),
        ];
        let d = edges
            .iter()
            .map(|&(a, b)| {
                let ab = [b[0] - a[0], b[1] - a[1]];
                let t = (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1])
                    / (ab[0] * ab[0] + ab[1] * ab[1]))
                    .clamp(0.0, 1.0);
                (p[0] - a[0] - t * ab[0]).hypot(p[1] - a[1] - t * ab[1])
            })
            .fold(f64::INFINITY, f64::min);
        let q = map.query(p);
        assert!(
            (q.signed_distance_m.abs() - d).abs() < 1e-9,
            "{p:?}: {q:?} vs {d}"
        );
        if d > 1e-9 {
            let inside = map.road_area().contains(&Point::new(p[0], p[1]));
            assert_eq!(q.signed_distance_m > 0.0, inside, "{p:?}: {q:?}");
            let dc = !inside && map.dont_care_area().intersects(&Point::new(p[0], p[1]));
            let want = if inside {
                Class::Road
            } else if dc {
                Class::DontCare
            } else {
                Class::NotRoad
            };
            // Do-not-care boundary itself is measure zero for random points.
            assert_eq!(q.class, want, "{p:?}");
        }
    }
    let mut batch = Vec::new();
    let pts: Vec<[f64; 2]> = (0..10_000)
        .map(|_| {
            [
                rng.random_range(-100.0..120.0),
                rng.random_range(-100.0..120.0),
            ]
        })
        .collect();
    map.query_batch(&pts, &mut batch);
    assert_eq!(batch.len(), pts.len());
    for (p, q) in pts.iter().zip(&batch) {
        assert_eq!(*q, map.query(*p));
    }
}

#[test]
fn raster_within_bound_of_exact() {
    let map = RoadMap::build(&roundabout()).unwrap();
    let mut raster = RasterCache::new(0.1, 6);
    let built = raster.ensure(&map, [-25.0, -25.0], [25.0, 25.0]);
    assert!(built > 0);
    let bound = raster.error_bound_m();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut max_err: f64 = 0.0;
    for _ in 0..20_000 {
        let p = [rng.random_range(-25.0..25.0), rng.random_range(-25.0..25.0)];
        let exact = map.query(p);
        let r = raster.query(p).expect("inside window");
        let err = (r.signed_distance_m - exact.signed_distance_m).abs();
        max_err = max_err.max(err);
        assert!(err <= bound + 1e-5, "{p:?}: raster {r:?} exact {exact:?}");
        if exact.signed_distance_m.abs() > bound {
            assert_eq!(r.class, exact.class, "{p:?}");
        }
    }
    // The bound is not vacuous: errors come close to it.
    assert!(max_err > 0.5 * bound, "max error {max_err}");
    assert!(raster.query([100.0, 0.0]).is_none());
    // Moving the window keeps overlapping tiles.
    let n_before = raster.tiles();
    let rebuilt = raster.ensure(&map, [-20.0, -25.0], [30.0, 25.0]);
    assert!(rebuilt < n_before, "{rebuilt} of {n_before}");
    let p = [29.0, 0.3];
    let e = map.query(p).signed_distance_m;
    assert!((raster.query(p).unwrap().signed_distance_m - e).abs() <= bound + 1e-5);
}

#[test]
fn grid_matches_closed_form() {
    let map = RoadMap::build(&two_lane()).unwrap();
    assert_eq!(
        (
            GridConfig::default().spec().rows,
            GridConfig::default().spec().cols
        ),
        (400, 250)
    );
    // Small grid: the test profile runs this crate unoptimised.
    let spec = GridConfig {
        length_m: 20.0,
        width_m: 12.0,
        ..GridConfig::default()
    }
    .spec();
    for yaw_deg in [0.0f64, 90.0, 30.0] {
        let pose = Pose {
            east_m: 50.03,
            north_m: 3.51,
            yaw_rad: yaw_deg.to_radians(),
        };
        let g = grid::ground_truth(&spec, &pose, |p| map.query(p).class);
        assert_eq!(g.len(), 100 * 60);
        for r in 0..spec.rows {
            for c in 0..spec.cols {
                let [e, n] = grid::sensor_to_map(&pose, spec.cell_centre_sensor(r, c));
                let road = (0.0..=100.0).contains(&e) && (0.0..=7.0).contains(&n);
                assert_eq!(
                    g[r * spec.cols + c],
                    road as u8,
                    "yaw {yaw_deg} cell {r},{c} at {e},{n}"
                );
            }
        }
    }
    // Yaw 0 looks east: the front row is 40 m east, column 0 is 25 m north (left).
    let spec = GridConfig::default().spec();
    let pose = Pose {
        east_m: 0.0,
        north_m: 0.0,
        yaw_rad: 0.0,
    };
    let [e, n] = grid::sensor_to_map(&pose, spec.cell_centre_sensor(0, 0));
    assert!((e - 39.9).abs() < 1e-9 && (n - 24.9).abs() < 1e-9);
    let pose = Pose {
        yaw_rad: std::f64::consts::FRAC_PI_2,
        ..pose
    };
    let [e, n] = grid::sensor_to_map(&pose, spec.cell_centre_sensor(0, 0));
    assert!((e + 24.9).abs() < 1e-9 && (n - 39.9).abs() < 1e-9);
    let (lo, hi) = spec.bbox_map(&pose);
    assert!((lo[0] + 25.0).abs() < 1e-9 && (hi[1] - 40.0).abs() < 1e-9);
}

#[test]
fn grid_from_raster_agrees_with_exact_away_from_edges() {
    let map = RoadMap::build(&roundabout()).unwrap();
    let spec = GridConfig {
        length_m: 30.0,
        width_m: 20.0,
        ..GridConfig::default()
    }
    .spec();
    let pose = Pose {
        east_m: 3.0,
        north_m: -2.0,
        yaw_rad: 0.4,
    };
    let (lo, hi) = spec.bbox_map(&pose);
    let mut raster = RasterCache::new(0.1, 6);
    raster.ensure(&map, lo, hi);
    let exact = grid::ground_truth(&spec, &pose, |p| map.query(p).class);
    let fast = grid::ground_truth(&spec, &pose, |p| {
        raster.query(p).map_or(Class::DontCare, |q| q.class)
    });
    let mut differ = 0;
    for r in 0..spec.rows {
        for c in 0..spec.cols {
            let k = r * spec.cols + c;
            if exact[k] != fast[k] {
                differ += 1;
                let p = grid::sensor_to_map(&pose, spec.cell_centre_sensor(r, c));
                assert!(map.query(p).signed_distance_m.abs() <= raster.error_bound_m() + 1e-5);
            }
        }
    }
    assert!(differ < 100, "{differ} cells differ");
    // The raster grid path visits the same cell centres as the closure path.
    assert_eq!(grid::ground_truth_raster(&spec, &pose, &raster), fast);
    // A pose whose grid leaves the window: cells outside read do-not-care on both paths.
    let far = Pose {
        east_m: 20.0,
        ..pose
    };
    let slow = grid::ground_truth(&spec, &far, |p| {
        raster.query(p).map_or(Class::DontCare, |q| q.class)
    });
    assert!(slow.contains(&255));
    assert_eq!(grid::ground_truth_raster(&spec, &far, &raster), slow);
}

/// Batch and single-class raster lookups against [`RasterCache::query`], window edges and
/// non-finite points included.
#[test]
fn raster_batch_matches_query() {
    let map = RoadMap::build(&roundabout()).unwrap();
    let mut raster = RasterCache::new(0.1, 5);
    raster.ensure(&map, [-12.0, -9.0], [13.0, 11.0]);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut pts: Vec<[f64; 2]> = (0..5000)
        .map(|_| [rng.random_range(-20.0..20.0), rng.random_range(-20.0..20.0)])
        .collect();
    pts.extend([
        [f64::NAN, 0.0],
        [0.0, f64::INFINITY],
        [-1e300, 0.0],
        [-0.0, -1e-300],
    ]);
    let (mut sd, mut class) = (Vec::new(), Vec::new());
    let outside = raster.query_batch(&pts, &mut sd, &mut class);
    assert_eq!((sd.len(), class.len()), (pts.len(), pts.len()));
    let mut none = 0;
    for (k, p) in pts.iter().enumerate() {
        match raster.query(*p) {
            Some(q) => {
                assert_eq!(sd[k], q.signed_distance_m as f32, "{p:?}");
                assert_eq!(class[k], q.class as u8, "{p:?}");
                assert_eq!(raster.class_u8(*p), q.class as u8);
            }
            None => {
                none += 1;
                assert!(sd[k].is_nan() && class[k] == 255, "{p:?}");
                assert_eq!(raster.class_u8(*p), 255);
            }
        }
    }
    assert_eq!(outside, none);
    assert!(none > 1000 && none < pts.len() - 1000, "{none} outside");
    assert!(raster.query([f64::NAN, 0.0]).is_none());
    // Global lattice: -1e-300 is in cell -1 (below the origin cell), as floor says.
    let below = raster.query([0.05, -1e-300]).unwrap().signed_distance_m;
    let cell = map.query([0.05, -0.05]).signed_distance_m;
    assert!((below - cell).abs() < 1e-6, "{below} vs {cell}");
}

#[test]
fn bad_geometry_is_repaired_or_skipped_by_name() {
    // Bounds that cross each other: the outline self-intersects and is made valid.
    let bad = lanelet(
        "lanelet 42",
        Class::Road,
        vec![[0.0, 0.0], [10.0, 3.0]],
        vec![[0.0, 3.0], [10.0, 0.0], [20.0, 5.0]],
    );
    let map = RoadMap::build(std::slice::from_ref(&bad)).unwrap();
    assert!(
        map.repairs()
            .iter()
            .any(|r| r.element == "lanelet 42" && !r.kind.is_skip()),
        "{:?}",
        map.repairs()
    );
    // Degenerate: both bounds the same line; skipped, named, the rest kept.
    let flat = lanelet(
        "lanelet 7",
        Class::Road,
        line([0.0, 0.0], [5.0, 0.0], 1),
        line([0.0, 0.0], [5.0, 0.0], 1),
    );
    let map = RoadMap::build(&[flat.clone(), bad]).unwrap();
    assert!(
        map.repairs()
            .iter()
            .any(|r| r.element == "lanelet 7" && r.kind.is_skip()),
        "{:?}",
        map.repairs()
    );
    let err = RoadMap::build(&[flat]).unwrap_err();
    assert!(err.to_string().contains("no drivable road"), "{err}");
    // Nothing drivable.
    let walk = lanelet(
        "lanelet 9",
        Class::NotRoad,
        line([0.0, 1.0], [5.0, 1.0], 1),
        line([0.0, 0.0], [5.0, 0.0], 1),
    );
    let err = RoadMap::build(&[walk]).unwrap_err();
    assert!(err.to_string().contains("no drivable road"), "{err}");
    assert!(RoadMap::build(&[]).is_err());
}
