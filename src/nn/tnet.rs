//! The optional T-Net of RoadSeg (paper §5, after PointNet): it predicts a 3 × 3 matrix from
//! the whole scan and applies it to the Cartesian channels.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, Linear, LinearConfig};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor};

/// 1 × 1 convolutions to 32, 64 and 512 channels (BatchNorm, ReLU), a max over every pixel,
/// then linear layers to 256 and 128 (BatchNorm, ReLU) and 9: M = I + reshape(out, 3 × 3),
/// row-major, and each pixel's (x, y, z) becomes M·(x, y, z). The last layer starts at zero,
/// so an untrained T-Net is the identity.
#[derive(Module, Debug)]
pub struct TNet {
    pub(super) conv1: Conv2d,
    pub(super) bn1: BatchNorm,
    pub(super) conv2: Conv2d,
    pub(super) bn2: BatchNorm,
    pub(super) conv3: Conv2d,
    pub(super) bn3: BatchNorm,
    pub(super) fc1: Linear,
    pub(super) bn4: BatchNorm,
    pub(super) fc2: Linear,
    pub(super) bn5: BatchNorm,
    pub(super) fc3: Linear,
}

impl TNet {
    /// `width_divisor` divides the inner widths, as for the network around it.
    pub fn new(width_divisor: usize, device: &Device) -> TNet {
        let c = |n: usize| (n / width_divisor.max(1)).max(1);
        let conv = |i, o| Conv2dConfig::new([i, o], [1, 1]).init(device);
        let bn = |n| BatchNormConfig::new(n).init(device);
        let mut fc3 = LinearConfig::new(c(128), 9).init(device);
        fc3.weight = fc3.weight.map(|w| w.zeros_like());
        fc3.bias = fc3.bias.map(|b| b.map(|b| b.zeros_like()));
        TNet {
            conv1: conv(3, c(32)),
            bn1: bn(c(32)),
            conv2: conv(c(32), c(64)),
            bn2: bn(c(64)),
            conv3: conv(c(64), c(512)),
            bn3: bn(c(512)),
            fc1: LinearConfig::new(c(512), c(256)).init(device),
            bn4: bn(c(256)),
            fc2: LinearConfig::new(c(256), c(128)).init(device),
            bn5: bn(c(128)),
            fc3,
        }
    }

    /// The matrices M, [batch, 3, 3], for Cartesian channels `xyz` ([batch, 3, rows, columns]).
    pub fn matrices(&self, xyz: Tensor<4>) -> Tensor<3> {
        let [b, _, _, _] = xyz.dims();
        let device = xyz.device();
        let f = relu(self.bn1.forward(self.conv1.forward(xyz)));
        let f = relu(self.bn2.forward(self.conv2.forward(f)));
        let f = relu(self.bn3.forward(self.conv3.forward(f)));
        let [_, c, h, w] = f.dims();
        let global: Tensor<2> = f.reshape([b, c, h * w]).max_dim(2).reshape([b, c]);
        let g = relu(self.bn4.forward(self.fc1.forward(global)));
        let g = relu(self.bn5.forward(self.fc2.forward(g)));
        let m: Tensor<3> = self.fc3.forward(g).reshape([b, 3, 3]);
        m + Tensor::<2>::eye(3, &device).unsqueeze::<3>()
    }

    /// `xyz` ([batch, 3, rows, columns]) transformed pixel by pixel by its scan's matrix.
    pub fn forward(&self, xyz: Tensor<4>) -> Tensor<4> {
        let [b, c, h, w] = xyz.dims();
        let m = self.matrices(xyz.clone());
        m.matmul(xyz.reshape([b, c, h * w])).reshape([b, c, h, w])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::module::Param;
    use burn::tensor::{Distribution, TensorData};

    fn values(t: Tensor<4>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    /// Untrained, the T-Net is the identity; with its last layer's bias set to R − I it applies
    /// R to every pixel's (x, y, z), checked against the product written out.
    #[test]
    fn tnet_applies_its_matrix_to_every_pixel() {
        let device = Device::flex();
        let mut tnet = TNet::new(4, &device);
        let xyz = Tensor::<4>::random([2, 3, 4, 6], Distribution::Normal(0.0, 3.0), &device);
        let same = values(tnet.forward(xyz.clone()));
        let x = values(xyz.clone());
        assert!(same.iter().zip(&x).all(|(a, b)| (a - b).abs() < 1e-6));

        let (s, c) = 0.3f32.sin_cos();
        let r = [c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.2];
        let eye = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        let bias: Vec<f32> = r.iter().zip(eye).map(|(a, b)| a - b).collect();
        tnet.fc3.bias = Some(Param::from_tensor(Tensor::from_data(
            TensorData::new(bias, [9]),
            &device,
        )));
        let got = values(tnet.forward(xyz));
        let plane = 4 * 6;
        for b in 0..2 {
            for p in 0..plane {
                let v = |k: usize| x[(b * 3 + k) * plane + p];
                for i in 0..3 {
                    let want: f32 = (0..3).map(|j| r[i * 3 + j] * v(j)).sum();
                    let g = got[(b * 3 + i) * plane + p];
                    assert!((g - want).abs() < 1e-5, "{g} vs {want}");
                }
            }
        }
    }
}
