//! The networks on the flex CPU backend: forward ms per full-width scan (32 × 1800, one scan a
//! batch) for each variant on one thread and two, and training scans/s of RoadSeg-Cartesian
//! (forward, backward, one SGD step on one scan). The input is a scan-like image: a flat road
//! 1.9 m below the sensor seen by 32 lasers, intensity varying by column, 5 % cells empty.

use burn::optim::{GradientsParams, SgdConfig};
use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Tensor};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use labeler::nn::infer::FastNet;
use labeler::nn::roadseg::Features;
use labeler::nn::{input_tensor, Network, Variant};

const ROWS: usize = 32;
const COLS: usize = 1800;

fn scan() -> Vec<f32> {
    let mut img = vec![0.0f32; ROWS * COLS * 12];
    for r in 0..ROWS {
        let elev = 15.0 - 40.0 * r as f32 / 31.0;
        for c in 0..COLS {
            if (r * 7 + c * 13) % 20 == 0 {
                continue; // empty cell
            }
            let az = c as f32 * 0.2;
            let (s, co) = az.to_radians().sin_cos();
            let e = elev.to_radians();
            let range = if e < -0.01 {
                (1.9 / -e.sin()).min(60.0)
            } else {
                60.0
            };
            let px = &mut img[(r * COLS + c) * 12..][..12];
            px[0] = range * e.cos() * co;
            px[1] = range * e.cos() * s;
            px[2] = range * e.sin();
            px[3] = (c % 97) as f32 * 2.0;
            px[4] = range;
            px[5] = az;
            px[6] = elev;
            px[7] = 1.0;
        }
    }
    img
}

fn pool(threads: usize) -> rayon::ThreadPool {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
}

fn forward(c: &mut Criterion) {
    let img = scan();
    let device = Device::flex();
    let mut g = c.benchmark_group("network_forward");
    g.sample_size(10);
    g.throughput(Throughput::Elements(1));
    for variant in Variant::ALL {
        let net = Network::new(variant, 1, &device);
        let x = input_tensor(&[&img], ROWS, COLS, 12, variant.features(), &device);
        for threads in [1, 2] {
            let p = pool(threads);
            g.bench_function(format!("{variant}/{threads}t"), |b| {
                b.iter(|| {
                    p.install(|| {
                        let y = net.forward(x.clone());
                        y.into_data().try_to_vec::<f32>().unwrap().len()
                    })
                })
            });
        }
    }
    g.finish();
}

/// The inference pass that `--models` uses (src/nn/infer.rs): the same networks with their
/// BatchNorms folded, channels innermost, convolutions as `gemm` products.
fn forward_fast(c: &mut Criterion) {
    let img = scan();
    let device = Device::flex();
    let mut g = c.benchmark_group("network_fast");
    g.sample_size(10);
    g.throughput(Throughput::Elements(1));
    for variant in Variant::ALL {
        let net = Network::new(variant, 1, &device);
        let fast = FastNet::new(&net);
        let picked = variant.features().channels();
        for threads in [1, 2] {
            let p = pool(threads);
            g.bench_function(format!("{variant}/{threads}t"), |b| {
                b.iter(|| {
                    p.install(|| {
                        fast.run(ROWS, COLS, |k, r, c| img[(r * COLS + c) * 12 + picked[k]])
                            .values
                            .len()
                    })
                })
            });
        }
    }
    g.finish();
}

fn train_step(c: &mut Criterion) {
    let img = scan();
    let device = Device::flex().autodiff();
    let mut g = c.benchmark_group("network_train");
    g.sample_size(10);
    g.throughput(Throughput::Elements(1));
    let variant: Variant = "roadseg-cartesian".parse().unwrap();
    let x = input_tensor(&[&img], ROWS, COLS, 12, Features::Cartesian, &device);
    let target = Tensor::<4>::zeros([1, 1, ROWS, COLS], &device).add_scalar(0.5);
    for threads in [1, 2] {
        let p = pool(threads);
        let mut net = Some(Network::new(variant, 1, &device));
        let mut optim = SgdConfig::new().init();
        g.bench_function(format!("{variant}/{threads}t"), |b| {
            b.iter(|| {
                p.install(|| {
                    let n = net.take().unwrap();
                    let p_road = sigmoid(n.forward(x.clone()));
                    let d = p_road - target.clone();
                    let loss = (d.clone() * d).mean();
                    let grads = GradientsParams::from_grads(loss.backward(), &n);
                    net = Some(optim.step(1e-3, n, grads));
                })
            })
        });
    }
    g.finish();
}

criterion_group!(benches, forward, forward_fast, train_step);
criterion_main!(benches);
