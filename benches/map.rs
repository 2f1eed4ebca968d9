//! Map benches: load (parse + project + union + R-tree) of a ~2400-lanelet Lanelet2 town,
//! exact queries/s (one thread), raster queries/s (one thread), and one 400 × 250
//! ground-truth grid (raster and exact paths, rayon).
//!
//! `cargo bench --bench map -- --warm-up-time 1 --measurement-time 3`
//!
//! First figures (2-core dev VM shared with three other builds, load average about 8, so
//! pessimistic): load 486 ms, exact 0.38 M queries/s, raster 5.8 M queries/s (random points
//! over a 20 MB window: cache-bound), grid 2.66 ms (raster) / 107 ms (exact).
//!
//! After the bucket grid and the raster lookup rework (same VM, load average 4.6 to 4.7, i.e.
//! each benchmark thread got well under one core): load 233 ms, exact 5.6 M queries/s
//! (5.8 M/s in scan order), raster 34 M/s random (TLB/cache-bound 20 MB window; batch 19 M/s
//! including its 5 MB of output writes), raster in scan order 81 M/s (batch 63 M/s), grid
//! 0.74 ms (`ground_truth_raster`) / 1.41 ms (closure over `RasterCache::query`) / 22 ms (exact).

use std::fmt::Write as _;
use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use labeler::geo::Projector;
use labeler::grid::{self, GridConfig, Pose};
use labeler::map::raster::RasterCache;
use labeler::map::{self, Class, ClassRules, RoadMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const N: usize = 25; // intersections per side, 100 m apart
const SPACING_M: f64 = 100.0;

/// A Manhattan town as Lanelet2 OSM: every street segment is two lanes (shared middle way),
/// running 3.5 m into the junctions at both ends, 11 nodes per bound.
fn town_osm() -> String {
    let p = Projector::local(48.78, 2.03).unwrap();
    let mut nodes = String::new();
    let mut rest = String::new();
    let mut next_id = 1i64;
    let mut way = |pts: &[[f64; 2]], nodes: &mut String, rest: &mut String| -> i64 {
        let mut refs = Vec::new();
        for q in pts {
            let (lat, lon) = p.inverse(q[0], q[1]).unwrap();
            writeln!(
                nodes,
                "<node id=\"{next_id}\" lat=\"{lat:.11}\" lon=\"{lon:.11}\"/>"
            )
            .unwrap();
            refs.push(next_id);
            next_id += 1;
        }
        let id = next_id;
        next_id += 1;
        write!(rest, "<way id=\"{id}\">").unwrap();
        for r in refs {
            write!(rest, "<nd ref=\"{r}\"/>").unwrap();
        }
        writeln!(rest, "</way>").unwrap();
        id
    };
    let mut lanelets = Vec::new();
    for i in 0..N {
        for j in 0..N - 1 {
            for vertical in [false, true] {
                let (a, b) = (j as f64 * SPACING_M - 3.5, (j + 1) as f64 * SPACING_M + 3.5);
                let c = i as f64 * SPACING_M;
                let line = |off: f64| -> Vec<[f64; 2]> {
                    (0..=10)
                        .map(|k| {
                            let s = a + (b - a) * k as f64 / 10.0;
                            if vertical {
                                [c + off, s]
                            } else {
                                [s, c + off]
                            }
                        })
                        .collect()
                };
                let w0 = way(&line(-3.5), &mut nodes, &mut rest);
                let w1 = way(&line(0.0), &mut nodes, &mut rest);
                let w2 = way(&line(3.5), &mut nodes, &mut rest);
                lanelets.push((w1, w0));
                lanelets.push((w2, w1));
            }
        }
    }
    for (left, right) in lanelets {
        let id = next_id;
        next_id += 1;
        writeln!(
            rest,
            "<relation id=\"{id}\"><member type=\"way\" ref=\"{left}\" role=\"left\"/>\
             <member type=\"way\" ref=\"{right}\" role=\"right\"/><tag k=\"type\" v=\"lanelet\"/>\
             <tag k=\"subtype\" v=\"road\"/><tag k=\"one_way\" v=\"yes\"/></relation>"
        )
        .unwrap();
    }
    format!("<?xml version=\"1.0\"?>\n<osm version=\"0.6\">\n{nodes}{rest}</osm>\n")
}

fn load(text: &str) -> RoadMap {
    let src = map::parse(text.as_bytes(), &ClassRules::default()).unwrap();
    let p = Projector::new("local", src.extent()).unwrap();
    RoadMap::build(&src.project(&p).unwrap()).unwrap()
}

fn benches(c: &mut Criterion) {
    let text = town_osm();
    let road = load(&text);
    let [e0, n0, e1, n1] = road.extent_m();

    let mut g = c.benchmark_group("map");
    g.sample_size(10);
    g.bench_function("load_2400_lanelets", |b| b.iter(|| black_box(load(&text))));

    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let pts: Vec<[f64; 2]> = (0..100_000)
        .map(|_| [rng.random_range(e0..e1), rng.random_range(n0..n1)])
        .collect();
    g.sample_size(20);
    g.throughput(Throughput::Elements(pts.len() as u64));
    g.bench_function("exact_query_1thread", |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for p in &pts {
                acc += road.query(*p).signed_distance_m;
            }
            black_box(acc)
        })
    });

    // Raster window of 100 m × 100 m around a point on a street.
    let centre = [e0 + 3.5 * SPACING_M, n0 + 3.5 * SPACING_M + 3.5];
    let mut raster = RasterCache::new(0.05, 8);
    raster.ensure(
        &road,
        [centre[0] - 50.0, centre[1] - 50.0],
        [centre[0] + 50.0, centre[1] + 50.0],
    );
    let rpts: Vec<[f64; 2]> = (0..1_000_000)
        .map(|_| {
            [
                centre[0] + rng.random_range(-50.0..50.0),
                centre[1] + rng.random_range(-50.0..50.0),
            ]
        })
        .collect();
    g.throughput(Throughput::Elements(rpts.len() as u64));
    g.bench_function("raster_query_1thread", |b| {
        b.iter(|| {
            let mut acc = 0.0f64;
            for p in &rpts {
                if let Some(q) = raster.query(*p) {
                    acc += q.signed_distance_m;
                }
            }
            black_box(acc)
        })
    });
    let (mut sd_m, mut class) = (Vec::new(), Vec::new());
    g.bench_function("raster_batch_random_1thread", |b| {
        b.iter(|| black_box(raster.query_batch(&rpts, &mut sd_m, &mut class)))
    });

    // One VLP-32C-like scan in firing order: 1800 azimuth steps of 0.2°, 32 returns per
    // firing along the ray from 3 m to 48 m (ground and obstacles at increasing range).
    let scan: Vec<[f64; 2]> = (0..1800)
        .flat_map(|a| {
            let (s, c) = (a as f64 * 0.2f64).to_radians().sin_cos();
            (0..32).map(move |ch| {
                let r_m = 3.0 + 45.0 * (ch as f64 / 31.0).powi(2);
                [centre[0] + r_m * c, centre[1] + r_m * s]
            })
        })
        .collect();
    g.throughput(Throughput::Elements(scan.len() as u64));
    g.bench_function("raster_scan_order_1thread", |b| {
        b.iter(|| {
            let mut acc = 0.0f64;
            for p in &scan {
                if let Some(q) = raster.query(*p) {
                    acc += q.signed_distance_m;
                }
            }
            black_box(acc)
        })
    });
    g.bench_function("raster_batch_scan_order_1thread", |b| {
        b.iter(|| black_box(raster.query_batch(&scan, &mut sd_m, &mut class)))
    });
    g.bench_function("exact_scan_order_1thread", |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for p in &scan {
                acc += road.query(*p).signed_distance_m;
            }
            black_box(acc)
        })
    });

    let spec = GridConfig::default().spec();
    let pose = Pose {
        east_m: centre[0],
        north_m: centre[1],
        yaw_rad: 0.3,
    };
    let (lo, hi) = spec.bbox_map(&pose);
    raster.ensure(&road, lo, hi);
    g.throughput(Throughput::Elements((spec.rows * spec.cols) as u64));
    g.bench_function("grid_400x250_raster", |b| {
        b.iter(|| {
            black_box(grid::ground_truth(&spec, &pose, |p| {
                raster.query(p).map_or(Class::DontCare, |q| q.class)
            }))
        })
    });
    g.bench_function("grid_400x250_raster_rows", |b| {
        b.iter(|| black_box(grid::ground_truth_raster(&spec, &pose, &raster)))
    });
    g.bench_function("grid_400x250_exact", |b| {
        b.iter(|| black_box(grid::ground_truth(&spec, &pose, |p| road.query(p).class)))
    });
    g.finish();
}

criterion_group!(map_benches, benches);
criterion_main!(map_benches);
