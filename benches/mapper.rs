//! Road-grid mapper throughput: one full `Mapper::step` (default config: 400 × 250 cells at
//! 0.2 m) on a synthetic VLP-32C-like scan of 57 600 points (32 rings × 1800 columns on a flat
//! road 1.9 m below the sensor, a few boxes standing on it, facades around), after a warm-up drive so that the
//! RoadGrid is populated and the conflict analysis finds obstacles. Single-threaded.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use labeler::evidential::mapper::{
    reproject, reproject_tracked, EgoMotion, GridPoint, Mapper, MapperConfig, RoadGrid,
};
use labeler::evidential::Mass;

/// Rays of 32 lasers (−25° … +15°) over 1800 azimuths hitting the plane z = −1.9, a box, or a
/// facade 45 m away: every ray returns (57 600 points, those above z = 0 are not projected).
/// Ground road within |y| < 7 m, else not road; boxes and facades not road.
fn scan(shift_x_m: f64) -> Vec<GridPoint> {
    let boxes = [(15.0, 3.0), (-12.0, -3.5), (28.0, -2.0), (6.0, 5.0)];
    let mut out = Vec::with_capacity(57_600);
    for l in 0..32 {
        let elev = (-25.0 + 40.0 * l as f64 / 31.0f64).to_radians();
        for a in 0..1800 {
            let az = (a as f64 * 0.2).to_radians();
            let (dx, dy, dz) = (elev.cos() * az.cos(), elev.cos() * az.sin(), elev.sin());
            // Ground, or a building facade 45 m away (horizontally) for the rays that miss it.
            let wall = 45.0 / elev.cos();
            let mut range = if dz < -1e-3 {
                (-1.9 / dz).min(wall)
            } else {
                wall
            };
            let mut on_box = false;
            for &(bx, by) in &boxes {
                // Vertical face of a 4.5 × 1.8 × 1.5 m box, crude: first hit along the ray in xy.
                let bx = bx - shift_x_m;
                let t = ((bx - 2.25 * dx.signum()) / dx).max(0.0);
                let (hx, hy, hz) = (t * dx, t * dy, t * dz);
                if t < range
                    && (hy - by).abs() < 0.9
                    && hz > -1.7
                    && hz < -0.2
                    && (hx - bx).abs() <= 2.3
                {
                    range = t;
                    on_box = true;
                }
            }
            let (x, y, z) = (range * dx, range * dy, range * dz);
            let road = !on_box && range < wall && y.abs() < 7.0;
            let mass = if road {
                Mass {
                    road: 0.7,
                    not_road: 0.05,
                    omega: 0.25,
                }
            } else {
                Mass {
                    road: 0.05,
                    not_road: 0.7,
                    omega: 0.25,
                }
            };
            out.push(GridPoint {
                x_m: x as f32,
                y_m: y as f32,
                z_m: z as f32,
                mass,
            });
        }
    }
    out
}

fn bench(c: &mut Criterion) {
    let cfg = MapperConfig::default();
    let motion = EgoMotion {
        dx_m: 0.83,
        dy_m: 0.0,
        dyaw_rad: 0.002,
    };
    let mut mapper = Mapper::new(&cfg);
    // Warm-up: an empty road, then the scene as the boxes appear.
    let empty: Vec<GridPoint> = scan(1e6);
    for _ in 0..5 {
        mapper.step(&empty, motion);
    }
    let points = scan(0.0);
    let report = mapper.step(&points, motion);
    eprintln!(
        "scan: {} points, {} used, {} scan cells, {} obstacle cells, {} objects",
        points.len(),
        report.points_used,
        report.scan_cells,
        report.obstacle_cells,
        report.objects.len()
    );
    let mut g = c.benchmark_group("mapper");
    g.throughput(Throughput::Elements(points.len() as u64));
    g.bench_function("step_57600_points_400x250", |b| {
        b.iter(|| mapper.step(std::hint::black_box(&points), motion))
    });
    // The reprojection alone, plain nearest neighbour against the offset-tracking one used by
    // `step`, on the populated RoadGrid.
    let grid = mapper.road_grid().clone();
    let mut out = RoadGrid::vacuous(grid.spec);
    g.throughput(Throughput::Elements(grid.len() as u64));
    g.bench_function("reproject_plain_400x250", |b| {
        b.iter(|| reproject(std::hint::black_box(&grid), motion, &mut out))
    });
    let offsets = vec![[0.03f32, -0.04]; grid.len()];
    let mut out_offsets = Vec::new();
    g.bench_function("reproject_tracked_400x250", |b| {
        b.iter(|| {
            reproject_tracked(
                std::hint::black_box(&grid),
                &offsets,
                motion,
                &mut out,
                &mut out_offsets,
            )
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
