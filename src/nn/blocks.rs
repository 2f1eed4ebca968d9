//! Convolutions with circular column padding, the Fire module, and the head whose output is
//! read as a generalised logistic regression (paper §3).

use burn::module::{Module, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, InstanceNorm, InstanceNormConfig, PaddingConfig2d};
use burn::tensor::activation::{relu, sigmoid};
use burn::tensor::{Device, Tensor};

/// logit(p), p kept inside [1e-4, 1 − 1e-4]: the bias that starts a logit layer at prior p.
pub fn prior_logit(p: f64) -> f64 {
    let p = p.clamp(1e-4, 1.0 - 1e-4);
    (p / (1.0 - p)).ln()
}

/// `x` ([batch, channels, rows, columns]) with `p` columns added on each side, taken from the
/// other end: the azimuth axis of a 360° scan closes on itself. At most the width.
pub fn wrap_pad_width(x: Tensor<4>, p: usize) -> Tensor<4> {
    if p == 0 {
        return x;
    }
    let w = x.dims()[3];
    assert!(p <= w, "wrap padding of {p} columns on a width of {w}");
    let left = x.clone().narrow(3, w - p, p);
    let right = x.clone().narrow(3, 0, p);
    Tensor::cat(vec![left, x, right], 3)
}

/// A k × k max-pool (k odd) with row stride 1 and column stride `stride_w` (1 or 2): rows
/// padded, columns wrapped, so the width becomes ⌊(w − 1) / stride_w⌋ + 1 (1800 → 900 for
/// stride 2). Its inputs follow a ReLU, so the row padding's value (0) never wins over a real
/// one. Written as maxima of shifted views (then every other column): burn-flex 0.22's
/// max-pool computes indices in a generic 3-D loop and took a quarter of a RoadSeg forward.
pub fn wrap_max_pool(x: Tensor<4>, kernel: usize, stride_w: usize) -> Tensor<4> {
    assert!(kernel % 2 == 1 && (1..=2).contains(&stride_w));
    let pad = kernel / 2;
    let [b, c, h, w] = x.dims();
    let device = x.device();
    let window_max = |t: Tensor<4>, dim: usize, len: usize| {
        (1..kernel).fold(t.clone().narrow(dim, 0, len), |m, k| {
            m.max_pair(t.clone().narrow(dim, k, len))
        })
    };
    let zeros = Tensor::<4>::zeros([b, c, pad, w], &device);
    let rows = window_max(Tensor::cat(vec![zeros.clone(), x, zeros], 2), 2, h);
    let cols = window_max(wrap_pad_width(rows, pad), 3, w);
    if stride_w == 1 {
        return cols;
    }
    // Columns 0, 2, 4, …: pair the columns up (one more when w is odd) and keep the first.
    let cols = if w % 2 == 1 {
        Tensor::cat(vec![cols.clone(), cols.narrow(3, w - 1, 1)], 3)
    } else {
        cols
    };
    let half = cols.dims()[3] / 2;
    cols.reshape([b, c, h, half, 2])
        .narrow(4, 0, 1)
        .reshape([b, c, h, half])
}

/// A k × k convolution (k odd) with rows zero-padded and columns wrapped: stride 1 keeps the
/// image size, column stride 2 halves the width (rounding up).
#[derive(Module, Debug)]
pub struct WrapConv {
    pub(super) conv: Conv2d,
    pub(super) pad: usize,
}

impl WrapConv {
    pub fn new(channels: [usize; 2], kernel: usize, device: &Device) -> WrapConv {
        WrapConv::strided(channels, kernel, 1, device)
    }

    /// Column stride `stride_w` (rows keep stride 1: the paper only downsamples horizontally).
    pub fn strided(
        channels: [usize; 2],
        kernel: usize,
        stride_w: usize,
        device: &Device,
    ) -> WrapConv {
        assert!(kernel % 2 == 1, "kernel {kernel} is not odd");
        let pad = kernel / 2;
        let conv = Conv2dConfig::new(channels, [kernel, kernel])
            .with_stride([1, stride_w])
            .with_padding(PaddingConfig2d::Explicit(pad, 0, pad, 0))
            .init(device);
        WrapConv { conv, pad }
    }

    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.conv.forward(wrap_pad_width(x, self.pad))
    }

    /// Every output channel's bias set to `value` (a logit layer's class prior).
    pub fn set_bias(&mut self, value: f32) {
        if let Some(bias) = &self.conv.bias {
            let shape = bias.val().dims();
            let device = bias.val().device();
            self.conv.bias = Some(Param::from_tensor(Tensor::full(shape, value, &device)));
        }
    }
}

/// A convolution, then BatchNorm, then ReLU: the paper puts a BatchNorm after every
/// convolution.
#[derive(Module, Debug)]
pub struct ConvBnRelu {
    pub(super) conv: WrapConv,
    pub(super) bn: BatchNorm,
}

impl ConvBnRelu {
    pub fn new(channels: [usize; 2], kernel: usize, device: &Device) -> ConvBnRelu {
        ConvBnRelu::strided(channels, kernel, 1, device)
    }

    pub fn strided(
        channels: [usize; 2],
        kernel: usize,
        stride_w: usize,
        device: &Device,
    ) -> ConvBnRelu {
        ConvBnRelu {
            conv: WrapConv::strided(channels, kernel, stride_w, device),
            bn: BatchNormConfig::new(channels[1]).init(device),
        }
    }

    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        relu(self.bn.forward(self.conv.forward(x)))
    }
}

/// SqueezeNet's Fire module as SqueezeSeg uses it: a 1 × 1 squeeze to `squeeze` channels,
/// then 1 × 1 and 3 × 3 expansions of `expand` channels each, concatenated (2 × `expand`
/// out).
#[derive(Module, Debug)]
pub struct Fire {
    pub(super) squeeze: ConvBnRelu,
    pub(super) expand1: ConvBnRelu,
    pub(super) expand3: ConvBnRelu,
}

impl Fire {
    pub fn new(input: usize, squeeze: usize, expand: usize, device: &Device) -> Fire {
        Fire {
            squeeze: ConvBnRelu::new([input, squeeze], 1, device),
            expand1: ConvBnRelu::new([squeeze, expand], 1, device),
            expand3: ConvBnRelu::new([squeeze, expand], 3, device),
        }
    }

    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let s = self.squeeze.forward(x);
        Tensor::cat(
            vec![self.expand1.forward(s.clone()), self.expand3.forward(s)],
            1,
        )
    }
}

/// SqueezeSeg's Fire-deconvolution: a 1 × 1 squeeze, a transposed convolution doubling the
/// width (kernel 1 × 4, stride (1, 2)), then the Fire expansions (2 × `expand` out). The
/// transposed convolution runs on the input with one wrapped column on each side and keeps the
/// 2w middle columns, so the columns that a zero-padded one would drop at either edge land on
/// the other side: the circular form of PyTorch's `padding = 1`.
#[derive(Module, Debug)]
pub struct FireDeconv {
    pub(super) squeeze: ConvBnRelu,
    pub(super) deconv: ConvTranspose2d,
    pub(super) deconv_bn: BatchNorm,
    pub(super) expand1: ConvBnRelu,
    pub(super) expand3: ConvBnRelu,
}

impl FireDeconv {
    pub fn new(input: usize, squeeze: usize, expand: usize, device: &Device) -> FireDeconv {
        FireDeconv {
            squeeze: ConvBnRelu::new([input, squeeze], 1, device),
            deconv: ConvTranspose2dConfig::new([squeeze, squeeze], [1, 4])
                .with_stride([1, 2])
                .init(device),
            deconv_bn: BatchNormConfig::new(squeeze).init(device),
            expand1: ConvBnRelu::new([squeeze, expand], 1, device),
            expand3: ConvBnRelu::new([squeeze, expand], 3, device),
        }
    }

    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let s = self.squeeze.forward(x);
        let w = s.dims()[3];
        // Column i of the padded input is column i − 1 of s; its taps land at 2i .. 2i + 3,
        // that is at 2(i − 1) + 2 .. + 5 of the full output: keep columns 3 .. 3 + 2w.
        let up = self
            .deconv
            .forward(wrap_pad_width(s, 1))
            .narrow(3, 3, 2 * w);
        let up = relu(self.deconv_bn.forward(up));
        Tensor::cat(
            vec![self.expand1.forward(up.clone()), self.expand3.forward(up)],
            1,
        )
    }
}

/// SqueezeSegV2's context aggregation module: a 7 × 7 max-pool (stride 1), a 1 × 1 convolution
/// to channels / 16 with ReLU, one back with a sigmoid, and the input scaled by it (no
/// BatchNorm, as in SqueezeSegV2).
#[derive(Module, Debug)]
pub struct Cam {
    pub(super) reduce: Conv2d,
    pub(super) expand: Conv2d,
}

impl Cam {
    pub fn new(channels: usize, device: &Device) -> Cam {
        let inner = (channels / 16).max(1);
        Cam {
            reduce: Conv2dConfig::new([channels, inner], [1, 1]).init(device),
            expand: Conv2dConfig::new([inner, channels], [1, 1]).init(device),
        }
    }

    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let pooled = wrap_max_pool(x.clone(), 7, 1);
        let gate = sigmoid(self.expand.forward(relu(self.reduce.forward(pooled))));
        x * gate
    }
}

/// RoadSeg's head: an affine InstanceNorm, then the sum over channels, one logit per pixel
/// ([batch, 1, rows, columns]). Each channel's normalised feature times its InstanceNorm
/// weight is one term of a logistic regression, its bias one α of the paper's masses (§3).
#[derive(Module, Debug)]
pub struct Head {
    pub(super) norm: InstanceNorm,
}

impl Head {
    /// γ starts at 1/C rather than InstanceNorm's 1: the logit sums C normalised, strongly
    /// correlated channels, so unit γ starts logits near ±C and the loss near 3 nats, which
    /// the first hundreds of steps spend undoing.
    pub fn new(channels: usize, device: &Device) -> Head {
        let mut norm = InstanceNormConfig::new(channels).init(device);
        norm.gamma = Some(Param::from_tensor(Tensor::full(
            [channels],
            1.0 / channels as f32,
            device,
        )));
        Head { norm }
    }

    /// Biases that make the initial plausibility `p` everywhere (Σβ = logit(p), shared equally):
    /// the class prior, so training starts at the prior's entropy (Lin et al. 2017).
    pub fn set_prior(&mut self, p: f64) {
        let c = self.weights().len().max(1);
        let logit = prior_logit(p) / c as f64;
        if let Some(beta) = &self.norm.beta {
            let device = beta.val().device();
            self.norm.beta = Some(Param::from_tensor(Tensor::full([c], logit as f32, &device)));
        }
    }

    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.norm.forward(x).sum_dim(1)
    }

    /// The per-channel terms w_j = γ_j·φ_j + β_j whose sum is the logit ([batch, channels,
    /// rows, columns]): the GLR weights the masses are read from.
    pub fn terms(&self, x: Tensor<4>) -> Tensor<4> {
        self.norm.forward(x)
    }

    /// The InstanceNorm weights γ_j: the GLR coefficients of the normalised features.
    pub fn weights(&self) -> Vec<f32> {
        match &self.norm.gamma {
            Some(g) => g.val().into_data().try_to_vec::<f32>().unwrap_or_default(),
            None => Vec::new(),
        }
    }

    /// The InstanceNorm biases β_j: the paper's "vanilla" α.
    pub fn biases(&self) -> Vec<f32> {
        match &self.norm.beta {
            Some(b) => b.val().into_data().try_to_vec::<f32>().unwrap_or_default(),
            None => Vec::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Distribution, TensorData};

    fn values(t: Tensor<4>) -> Vec<f32> {
        t.into_data().try_to_vec::<f32>().unwrap()
    }

    fn random(shape: [usize; 4], device: &Device) -> Tensor<4> {
        Tensor::random(shape, Distribution::Normal(0.0, 1.0), device)
    }

    #[test]
    fn wrap_padding_takes_columns_from_the_other_end() {
        let device = Device::flex();
        let (b, c, h, w, p) = (2, 3, 4, 7, 2);
        let x = random([b, c, h, w], &device);
        let got = values(wrap_pad_width(x.clone(), p));
        let x = values(x);
        let wp = w + 2 * p;
        assert_eq!(got.len(), b * c * h * wp);
        for plane in 0..b * c * h {
            for j in 0..wp {
                let src = (j + w - p) % w; // brute force: column j of the padded row
                assert_eq!(
                    got[plane * wp + j],
                    x[plane * w + src],
                    "row {plane} col {j}"
                );
            }
        }
    }

    /// With circular column padding a convolution commutes with rotating the scan; with zero
    /// padding it does not (so the check can fail).
    #[test]
    fn wrapped_convolution_and_fire_commute_with_rotating_the_scan() {
        let device = Device::flex();
        let x = random([1, 4, 5, 16], &device);
        let rotated = x.clone().roll_dim(5, 3);
        let max_diff = |a: Tensor<4>, b: Tensor<4>| {
            values(a)
                .iter()
                .zip(values(b))
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max)
        };
        let conv = WrapConv::new([4, 6], 3, &device);
        let d = max_diff(
            conv.forward(rotated.clone()),
            conv.forward(x.clone()).roll_dim(5, 3),
        );
        assert!(d < 1e-5, "{d}");
        let fire = Fire::new(4, 3, 5, &device);
        let y = fire.forward(x.clone());
        assert_eq!(y.dims(), [1, 10, 5, 16]);
        let d = max_diff(fire.forward(rotated.clone()), y.roll_dim(5, 3));
        assert!(d < 1e-5, "{d}");
        let zero_padded = Conv2dConfig::new([4, 6], [3, 3])
            .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
            .init(&device);
        let d = max_diff(
            zero_padded.forward(rotated),
            zero_padded.forward(x).roll_dim(5, 3),
        );
        assert!(d > 1e-3, "zero padding commuted: {d}");
    }

    /// The pool against a brute-force window maximum (rows zero-padded, columns wrapped),
    /// odd and even widths, strides 1 and 2.
    #[test]
    fn wrapped_max_pool_is_the_window_maximum() {
        let device = Device::flex();
        for (w, k, s) in [(9, 3, 2), (8, 3, 2), (10, 7, 1), (5, 3, 1)] {
            let (b, c, h) = (1, 2, 4);
            let x = relu(random([b, c, h, w], &device));
            let got = values(wrap_max_pool(x.clone(), k, s));
            let x = values(x);
            let ow = (w - 1) / s + 1;
            assert_eq!(got.len(), b * c * h * ow, "w {w} k {k} s {s}");
            let p = (k / 2) as isize;
            for ch in 0..c {
                for r in 0..h {
                    for j in 0..ow {
                        let mut m = f32::NEG_INFINITY;
                        for dr in -p..=p {
                            for dc in -p..=p {
                                let rr = r as isize + dr;
                                let v = if rr < 0 || rr >= h as isize {
                                    0.0
                                } else {
                                    let cc =
                                        ((j * s) as isize + dc).rem_euclid(w as isize) as usize;
                                    x[(ch * h + rr as usize) * w + cc]
                                };
                                m = m.max(v);
                            }
                        }
                        assert_eq!(got[(ch * h + r) * ow + j], m, "w {w} k {k} s {s}");
                    }
                }
            }
        }
    }

    /// The head against its closed form: per sample and channel, (x − mean) / √(var + ε)
    /// (biased variance) times γ plus β, summed over channels.
    #[test]
    fn head_is_the_sum_of_affine_normalised_channels() {
        let device = Device::flex();
        let (b, c, h, w) = (2, 3, 4, 5);
        let mut head = Head::new(c, &device);
        let gamma = [0.5f32, -1.25, 2.0];
        let beta = [0.1f32, 0.2, -0.7];
        head.norm.gamma = Some(Param::from_tensor(Tensor::from_data(
            TensorData::new(gamma.to_vec(), [c]),
            &device,
        )));
        head.norm.beta = Some(Param::from_tensor(Tensor::from_data(
            TensorData::new(beta.to_vec(), [c]),
            &device,
        )));
        let x = random([b, c, h, w], &device);
        let got = values(head.forward(x.clone()));
        let x = values(x);
        let n = h * w;
        let mut want = vec![0.0f64; b * n];
        for s in 0..b {
            for k in 0..c {
                let plane = &x[(s * c + k) * n..(s * c + k + 1) * n];
                let mean = plane.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
                let var = plane
                    .iter()
                    .map(|&v| (v as f64 - mean).powi(2))
                    .sum::<f64>()
                    / n as f64;
                for (i, &v) in plane.iter().enumerate() {
                    want[s * n + i] +=
                        (v as f64 - mean) / (var + 1e-5).sqrt() * gamma[k] as f64 + beta[k] as f64;
                }
            }
        }
        assert_eq!(got.len(), want.len());
        for (g, w) in got.iter().zip(&want) {
            assert!((*g as f64 - w).abs() < 1e-4, "{g} vs {w}");
        }
    }
}
