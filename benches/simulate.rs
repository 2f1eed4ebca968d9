//! Scans simulated per second on one core (target ≥ 20, twice real time at 600 RPM):
//! one full VLP-32C rotation (ray casting, packet encoding, truth) in the roundabout town.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use labeler::sim::{self, drive::RouteMotion, drive::Sweep, SimConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn rotation(c: &mut Criterion) {
    let cfg = SimConfig::default();
    let world = sim::build_world("roundabout", 7, &cfg).expect("roundabout town");
    let motion = RouteMotion {
        traj: &world.traj,
        scene: &world.scene,
        wheelbase_m: cfg.wheelbase_m,
    };
    let mut sweep = Sweep::new(
        cfg.lidar_params(),
        cfg.lidar_extrinsic(),
        0,
        0.05,
        ChaCha8Rng::seed_from_u64(1),
    );
    let mut g = c.benchmark_group("simulate");
    g.throughput(Throughput::Elements(1));
    g.bench_function("vlp32c_rotation_roundabout", |b| {
        b.iter(|| {
            sweep
                .next_scan(&world.scene, &motion, &world.traffic)
                .points
                .len()
        })
    });
    g.finish();
}

criterion_group!(benches, rotation);
criterion_main!(benches);
