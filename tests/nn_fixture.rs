//! labeler's networks against PyTorch: weights, input and logits made once by
//! scripts/make_nn_fixture.py (torch 1.13, eval mode, width divisor 4) and committed in
//! tests/fixtures/nn/. The weights load by their PyTorch names; the logits must agree within
//! 1e-4 per pixel (scaled by the logit where it exceeds 1).

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::store::ModuleSnapshot;
use burn::tensor::{Device, Tensor, TensorData};
use labeler::nn::infer::FastNet;
use labeler::nn::{load_pytorch_weights, Network, RoadSeg, SqueezeSegV2};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/nn")
        .join(name)
}

/// One tensor of a safetensors file: its shape and f32 values.
fn read_tensor(path: &Path, name: &str) -> (Vec<usize>, Vec<f32>) {
    let bytes = std::fs::read(path).unwrap();
    let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let t = st.tensor(name).unwrap();
    assert_eq!(t.dtype(), safetensors::Dtype::F32);
    let values = t
        .data()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    (t.shape().to_vec(), values)
}

fn load<M: Module + ModuleSnapshot>(model: &mut M, name: &str) {
    load_pytorch_weights(model, &fixture(&format!("{name}.safetensors")), name).unwrap();
}

/// burn's forward and the inference pass (`FastNet`, what `--models` runs) against PyTorch.
fn check(name: &str, net: Network, device: &Device) {
    let io = fixture(&format!("{name}_io.safetensors"));
    let (shape, input) = read_tensor(&io, "input");
    let (out_shape, want) = read_tensor(&io, "logits");
    let dims: [usize; 4] = shape.try_into().unwrap();
    let x = Tensor::from_data(TensorData::new(input.clone(), dims), device);
    let got = net.forward(x);
    assert_eq!(got.dims().to_vec(), out_shape, "{name}: output shape");
    let got = got.into_data().try_to_vec::<f32>().unwrap();
    compare(&format!("{name} (burn)"), &got, &want);
    let fast = FastNet::new(&net);
    let [b, _, rows, cols] = dims;
    let got: Vec<f32> = (0..b)
        .flat_map(|i| fast.run_planes(&input, i, rows, cols).logits())
        .collect();
    compare(&format!("{name} (inference pass)"), &got, &want);
}

fn compare(name: &str, got: &[f32], want: &[f32]) {
    assert_eq!(got.len(), want.len(), "{name}: logits");
    let mut worst = 0.0f32;
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let err = (g - w).abs() / w.abs().max(1.0);
        assert!(err < 1e-4, "{name}: logit {i}: {g} vs PyTorch {w}");
        worst = worst.max(err);
    }
    println!(
        "{name}: {} logits, worst scaled difference {worst:.2e}",
        got.len()
    );
}

#[test]
fn roadseg_matches_pytorch() {
    let device = Device::flex();
    let mut net = RoadSeg::new(8, false, 4, &device);
    load(&mut net, "roadseg");
    check("roadseg", Network::RoadSeg(net), &device);
}

#[test]
fn roadseg_cartesian_with_tnet_matches_pytorch() {
    let device = Device::flex();
    let mut net = RoadSeg::new(4, true, 4, &device);
    load(&mut net, "roadseg_cartesian_tnet");
    check("roadseg_cartesian_tnet", Network::RoadSeg(net), &device);
}

#[test]
fn squeezesegv2_matches_pytorch() {
    let device = Device::flex();
    let mut net = SqueezeSegV2::new(8, 4, &device);
    load(&mut net, "squeezesegv2");
    check("squeezesegv2", Network::SqueezeSegV2(net), &device);
}
