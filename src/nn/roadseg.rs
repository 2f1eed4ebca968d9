//! RoadSeg (paper §5) and the SqueezeSegV2 baseline without CRF, on range images
//! [batch, channels, 32, 1800] whose channels are a variant's features.

use std::fmt;
use std::str::FromStr;

use burn::module::Module;
use burn::nn::{BatchNorm, BatchNormConfig, Dropout, DropoutConfig};
use burn::tensor::{Device, Tensor, TensorData};

use super::blocks::{
    prior_logit, wrap_max_pool, Cam, ConvBnRelu, Fire, FireDeconv, Head, WrapConv,
};
use super::tnet::TNet;

/// Which image channels a network reads (indices into the labelled image of
/// schemas/dataset.md, the decoder's first 8 channels).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Features {
    /// x, y, z, intensity, range, azimuth, elevation, valid.
    All,
    /// intensity, elevation, valid.
    Intensity,
    /// range, azimuth, elevation, valid.
    Spherical,
    /// x, y, z, valid.
    Cartesian,
}

impl Features {
    pub fn channels(self) -> &'static [usize] {
        match self {
            Features::All => &[0, 1, 2, 3, 4, 5, 6, 7],
            Features::Intensity => &[3, 6, 7],
            Features::Spherical => &[4, 5, 6, 7],
            Features::Cartesian => &[0, 1, 2, 7],
        }
    }

    pub fn channel_names(self) -> Vec<&'static str> {
        use crate::sensor::velodyne::CHANNELS;
        self.channels().iter().map(|&c| CHANNELS[c]).collect()
    }

    /// Whether x, y, z are the first three input channels (what a T-Net transforms).
    pub fn has_xyz(self) -> bool {
        matches!(self, Features::All | Features::Cartesian)
    }
}

/// The networks of the paper's tables.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    RoadSeg { features: Features, tnet: bool },
    SqueezeSegV2,
}

impl Variant {
    pub const ALL: [Variant; 7] = [
        Variant::RoadSeg {
            features: Features::All,
            tnet: false,
        },
        Variant::RoadSeg {
            features: Features::All,
            tnet: true,
        },
        Variant::RoadSeg {
            features: Features::Intensity,
            tnet: false,
        },
        Variant::RoadSeg {
            features: Features::Spherical,
            tnet: false,
        },
        Variant::RoadSeg {
            features: Features::Cartesian,
            tnet: false,
        },
        Variant::RoadSeg {
            features: Features::Cartesian,
            tnet: true,
        },
        Variant::SqueezeSegV2,
    ];

    pub fn features(self) -> Features {
        match self {
            Variant::RoadSeg { features, .. } => features,
            Variant::SqueezeSegV2 => Features::All,
        }
    }

    pub fn input_channels(self) -> usize {
        self.features().channels().len()
    }
}

impl fmt::Display for Variant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = match self {
            Variant::SqueezeSegV2 => "squeezesegv2",
            Variant::RoadSeg { features, tnet } => match (features, tnet) {
                (Features::All, false) => "roadseg",
                (Features::All, true) => "roadseg-tnet",
                (Features::Intensity, _) => "roadseg-intensity",
                (Features::Spherical, _) => "roadseg-spherical",
                (Features::Cartesian, false) => "roadseg-cartesian",
                (Features::Cartesian, true) => "roadseg-cartesian-tnet",
            },
        };
        f.write_str(s)
    }
}

impl FromStr for Variant {
    type Err = String;
    fn from_str(s: &str) -> Result<Variant, String> {
        Variant::ALL
            .into_iter()
            .find(|v| v.to_string() == s)
            .ok_or_else(|| {
                let names: Vec<String> = Variant::ALL.iter().map(|v| v.to_string()).collect();
                format!(
                    "unknown network variant {s:?}; one of: {}",
                    names.join(", ")
                )
            })
    }
}

/// RoadSeg: input BatchNorm, optional T-Net on x, y, z, conv1 (3 × 3, stride 1, 64), three
/// (1, 2)-strided 3 × 3 pools between Fire2–3, Fire4–5 and Fire6–9 (96, 128, 192, 256 × 5
/// channels), three Fire-deconvolutions back to full width, each added to the encoder layer of
/// its width (Fire5, Fire3, conv1), and the InstanceNorm head: one logit per pixel.
///
/// Squeeze widths are a quarter of the expansions, SqueezeSeg's ratio (the paper gives only
/// the output widths); the Fire-deconvolutions are SqueezeSeg's (64/128, 32/64, 16/32).
#[derive(Module, Debug)]
pub struct RoadSeg {
    pub(super) input_bn: BatchNorm,
    pub(super) tnet: Option<TNet>,
    pub(super) conv1: ConvBnRelu,
    pub(super) fire2: Fire,
    pub(super) fire3: Fire,
    pub(super) fire4: Fire,
    pub(super) fire5: Fire,
    pub(super) fire6: Fire,
    pub(super) fire7: Fire,
    pub(super) fire8: Fire,
    pub(super) fire9: Fire,
    pub(super) fire10: FireDeconv,
    pub(super) fire11: FireDeconv,
    pub(super) fire12: FireDeconv,
    pub(super) head: Head,
}

impl RoadSeg {
    /// `width_divisor` divides every channel count (1 is the paper's network; 2 and 4 give
    /// lighter ones for CPU training and test fixtures).
    pub fn new(input: usize, tnet: bool, width_divisor: usize, device: &Device) -> RoadSeg {
        assert!(
            !tnet || input >= 3,
            "a T-Net needs x, y, z in the first 3 channels"
        );
        let c = |n: usize| (n / width_divisor.max(1)).max(1);
        let fire = |i, s, e| Fire::new(c(i), c(s), c(e), device);
        let deconv = |i, s, e| FireDeconv::new(c(i), c(s), c(e), device);
        RoadSeg {
            input_bn: BatchNormConfig::new(input).init(device),
            tnet: tnet.then(|| TNet::new(width_divisor, device)),
            conv1: ConvBnRelu::new([input, c(64)], 3, device),
            fire2: fire(64, 12, 48),
            fire3: fire(96, 16, 64),
            fire4: fire(128, 24, 96),
            fire5: fire(192, 32, 128),
            fire6: fire(256, 32, 128),
            fire7: fire(256, 32, 128),
            fire8: fire(256, 32, 128),
            fire9: fire(256, 32, 128),
            fire10: deconv(256, 64, 128),
            fire11: deconv(256, 32, 64),
            fire12: deconv(128, 16, 32),
            head: Head::new(c(64), device),
        }
    }

    /// The 64 channels the head reads, [batch, 64, rows, columns].
    pub fn features(&self, x: Tensor<4>) -> Tensor<4> {
        let mut x = self.input_bn.forward(x);
        if let Some(tnet) = &self.tnet {
            let c = x.dims()[1];
            let xyz = tnet.forward(x.clone().narrow(1, 0, 3));
            x = if c > 3 {
                Tensor::cat(vec![xyz, x.narrow(1, 3, c - 3)], 1)
            } else {
                xyz
            };
        }
        let conv1 = self.conv1.forward(x);
        let f3 = self
            .fire3
            .forward(self.fire2.forward(wrap_max_pool(conv1.clone(), 3, 2)));
        let f5 = self
            .fire5
            .forward(self.fire4.forward(wrap_max_pool(f3.clone(), 3, 2)));
        let f9 = [&self.fire6, &self.fire7, &self.fire8, &self.fire9]
            .iter()
            .fold(wrap_max_pool(f5.clone(), 3, 2), |x, f| f.forward(x));
        [
            (&self.fire10, f5),
            (&self.fire11, f3),
            (&self.fire12, conv1),
        ]
        .into_iter()
        .fold(f9, |x, (deconv, skip)| up(deconv, x, skip))
    }

    /// One logit per pixel, [batch, 1, rows, columns].
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.head.forward(self.features(x))
    }

    pub fn head(&self) -> &Head {
        &self.head
    }
}

/// SqueezeSegV2 without its CRF, the baseline: conv1 (3 × 3, column stride 2) with a CAM and a
/// full-width 1 × 1 skip, four (1, 2) downsamplings, SqueezeSeg's Fire widths (128, 128, 256,
/// 256, 384, 384, 512, 512), CAMs after conv1, Fire3 and Fire5, four Fire-deconvolutions with
/// skips, dropout 0.5 and a 3 × 3 convolution to one logit. The input BatchNorm replaces its
/// fixed normalisation, as for RoadSeg, so both train on the same data.
#[derive(Module, Debug)]
pub struct SqueezeSegV2 {
    pub(super) input_bn: BatchNorm,
    pub(super) conv1: ConvBnRelu,
    pub(super) cam1: Cam,
    pub(super) conv1_skip: ConvBnRelu,
    pub(super) fire2: Fire,
    pub(super) fire3: Fire,
    pub(super) cam3: Cam,
    pub(super) fire4: Fire,
    pub(super) fire5: Fire,
    pub(super) cam5: Cam,
    pub(super) fire6: Fire,
    pub(super) fire7: Fire,
    pub(super) fire8: Fire,
    pub(super) fire9: Fire,
    pub(super) fire10: FireDeconv,
    pub(super) fire11: FireDeconv,
    pub(super) fire12: FireDeconv,
    pub(super) fire13: FireDeconv,
    pub(super) dropout: Dropout,
    pub(super) conv14: WrapConv,
}

impl SqueezeSegV2 {
    pub fn new(input: usize, width_divisor: usize, device: &Device) -> SqueezeSegV2 {
        let c = |n: usize| (n / width_divisor.max(1)).max(1);
        let fire = |i, s, e| Fire::new(c(i), c(s), c(e), device);
        let deconv = |i, s, e| FireDeconv::new(c(i), c(s), c(e), device);
        SqueezeSegV2 {
            input_bn: BatchNormConfig::new(input).init(device),
            conv1: ConvBnRelu::strided([input, c(64)], 3, 2, device),
            cam1: Cam::new(c(64), device),
            conv1_skip: ConvBnRelu::new([input, c(64)], 1, device),
            fire2: fire(64, 16, 64),
            fire3: fire(128, 16, 64),
            cam3: Cam::new(c(128), device),
            fire4: fire(128, 32, 128),
            fire5: fire(256, 32, 128),
            cam5: Cam::new(c(256), device),
            fire6: fire(256, 48, 192),
            fire7: fire(384, 48, 192),
            fire8: fire(384, 64, 256),
            fire9: fire(512, 64, 256),
            fire10: deconv(512, 64, 128),
            fire11: deconv(256, 32, 64),
            fire12: deconv(128, 16, 32),
            fire13: deconv(64, 16, 32),
            dropout: DropoutConfig::new(0.5).init(),
            conv14: WrapConv::new([c(64), 1], 3, device),
        }
    }

    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let x = self.input_bn.forward(x);
        let skip = self.conv1_skip.forward(x.clone());
        let c1 = self.cam1.forward(self.conv1.forward(x));
        let f3 = self
            .cam3
            .forward(
                self.fire3
                    .forward(self.fire2.forward(wrap_max_pool(c1.clone(), 3, 2))),
            );
        let f5 = self
            .cam5
            .forward(
                self.fire5
                    .forward(self.fire4.forward(wrap_max_pool(f3.clone(), 3, 2))),
            );
        let f9 = [&self.fire6, &self.fire7, &self.fire8, &self.fire9]
            .iter()
            .fold(wrap_max_pool(f5.clone(), 3, 2), |x, f| f.forward(x));
        let u13 = [
            (&self.fire10, f5),
            (&self.fire11, f3),
            (&self.fire12, c1),
            (&self.fire13, skip),
        ]
        .into_iter()
        .fold(f9, |x, (deconv, skip)| up(deconv, x, skip));
        self.conv14.forward(self.dropout.forward(u13))
    }
}

/// One decoder step: the Fire-deconvolution of `x` cut to the width of the skip it is added
/// to (a width that is odd at some level, 1800 / 16 = 112.5, comes back one column wider),
/// plus the skip.
fn up(deconv: &FireDeconv, x: Tensor<4>, skip: Tensor<4>) -> Tensor<4> {
    let up = deconv.forward(x);
    let w = skip.dims()[3];
    let up = if up.dims()[3] > w {
        up.narrow(3, 0, w)
    } else {
        up
    };
    up + skip
}

/// Any of the networks, as one module (a model file holds one). Both variants are large and a
/// process holds a few at most: boxing (which burn's Module derive does not take) buys nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Module, Debug)]
pub enum Network {
    RoadSeg(RoadSeg),
    SqueezeSegV2(SqueezeSegV2),
}

impl Network {
    pub fn new(variant: Variant, width_divisor: usize, device: &Device) -> Network {
        let input = variant.input_channels();
        match variant {
            Variant::RoadSeg { tnet, .. } => {
                Network::RoadSeg(RoadSeg::new(input, tnet, width_divisor, device))
            }
            Variant::SqueezeSegV2 => {
                Network::SqueezeSegV2(SqueezeSegV2::new(input, width_divisor, device))
            }
        }
    }

    /// One logit per pixel, [batch, 1, rows, columns].
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        match self {
            Network::RoadSeg(n) => n.forward(x),
            Network::SqueezeSegV2(n) => n.forward(x),
        }
    }

    /// Start an untrained network at plausibility `p` (the training split's road fraction)
    /// through the last layer's biases.
    pub fn set_prior(&mut self, p: f64) {
        match self {
            Network::RoadSeg(n) => n.head.set_prior(p),
            Network::SqueezeSegV2(n) => n.conv14.set_bias(prior_logit(p) as f32),
        }
    }
}

/// A batch of labelled (or decoder) images, each rows × cols × `channels` interleaved as the
/// dataset stores them, as the network input [batch, features, rows, cols].
pub fn input_tensor(
    images: &[&[f32]],
    rows: usize,
    cols: usize,
    channels: usize,
    features: Features,
    device: &Device,
) -> Tensor<4> {
    let picked = features.channels();
    let plane = rows * cols;
    let mut data = vec![0.0f32; images.len() * picked.len() * plane];
    for (b, image) in images.iter().enumerate() {
        assert_eq!(image.len(), plane * channels, "image {b}: size");
        for (k, &c) in picked.iter().enumerate() {
            let out = &mut data[(b * picked.len() + k) * plane..][..plane];
            for (p, v) in out.iter_mut().enumerate() {
                *v = image[p * channels + c];
            }
        }
    }
    Tensor::from_data(
        TensorData::new(data, [images.len(), picked.len(), rows, cols]),
        device,
    )
}
