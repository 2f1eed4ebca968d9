//! The networks' forward pass for inference, outside burn: BatchNorms folded into the
//! convolutions, activations laid out pixel by pixel with channels innermost, and every
//! convolution one to three calls of the `gemm` crate's matrix product.
//!
//! Why by hand: burn-flex 0.22 ran a full-width RoadSeg at 6 GMAC/s (an im2col per 3 × 3
//! convolution, element-wise passes for BatchNorm and ReLU, one thread per image), where
//! `gemm` reaches 60+ GMAC/s a core on the same shapes. Here a 3 × 3 convolution needs no
//! im2col: on a canvas with one padding row above and below and one wrapped column on each
//! side, the 3 × Cin inputs of one kernel row for consecutive pixels overlap in memory at a
//! stride of Cin, so each kernel row is one product with a strided left operand. Outputs are
//! computed for the padding columns too (garbage, then overwritten by the wrap copies), which
//! keeps every product one contiguous run of pixels. Training stays in burn; this module reads
//! a trained [`Network`]'s weights once and is checked against burn's forward and against
//! PyTorch's (tests/nn_fixture.rs).

use burn::nn::conv::{Conv2d, ConvTranspose2d};
use burn::nn::{BatchNorm, Linear};
use burn::tensor::Tensor;
use rayon::prelude::*;

use super::blocks::{Cam, ConvBnRelu, Fire, FireDeconv, Head, WrapConv};
use super::roadseg::{Network, RoadSeg, SqueezeSegV2};
use super::tnet::TNet;

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap_or_default()
}

/// An activation of `rows` × `cols` pixels and `ch` channels, channels innermost, on a canvas
/// of (rows + 2) × (cols + 2) pixels: row −1 and row `rows` are zero (the networks pad rows
/// with zeros), column −1 repeats column cols − 1 and column `cols` column 0 (the scan's
/// azimuth closes on itself). One zero guard pixel before and after lets a 3 × 3 product read
/// the corners' neighbours.
#[derive(Clone)]
struct Canvas {
    rows: usize,
    cols: usize,
    ch: usize,
    data: Vec<f32>,
}

impl Canvas {
    fn new(rows: usize, cols: usize, ch: usize) -> Canvas {
        Canvas {
            rows,
            cols,
            ch,
            data: vec![0.0; ((rows + 2) * (cols + 2) + 2) * ch],
        }
    }

    /// Pixels per canvas row.
    fn stride(&self) -> usize {
        self.cols + 2
    }

    /// Pixel index of (r, c), r in −1 ..= rows, c in −1 ..= cols.
    fn at(&self, r: isize, c: isize) -> usize {
        (r + 1) as usize * self.stride() + (c + 1) as usize + 1
    }

    /// First pixel of the run every product computes: (0, −1), then rows × stride pixels.
    fn run_start(&self) -> usize {
        self.at(0, -1)
    }

    fn run_len(&self) -> usize {
        self.rows * self.stride()
    }

    /// Copies columns cols − 1 and 0 of rows 0 .. rows into the wrap columns, channels
    /// `off .. off + n`.
    fn wrap(&mut self, off: usize, n: usize) {
        let (ch, cols) = (self.ch, self.cols as isize);
        for r in 0..self.rows as isize {
            let (l, last) = (self.at(r, -1) * ch + off, self.at(r, cols - 1) * ch + off);
            self.data.copy_within(last..last + n, l);
            let (rr, first) = (self.at(r, cols) * ch + off, self.at(r, 0) * ch + off);
            self.data.copy_within(first..first + n, rr);
        }
    }

    /// Rows of the computed run (each `stride` pixels of `ch` values), for parallel passes.
    fn run_rows_mut(&mut self) -> impl IndexedParallelIterator<Item = &mut [f32]> {
        let (start, len, row) = (
            self.run_start() * self.ch,
            self.run_len() * self.ch,
            self.stride() * self.ch,
        );
        self.data[start..start + len].par_chunks_mut(row)
    }

    /// The interior pixels (r, c) in row-major order, `ch` values each.
    fn interior(&self) -> impl Iterator<Item = &[f32]> + '_ {
        (0..self.rows as isize).flat_map(move |r| {
            let s = self.at(r, 0) * self.ch;
            self.data[s..s + self.cols * self.ch].chunks_exact(self.ch)
        })
    }
}

/// dst[i·dst_rs + j] (+)= Σ_k lhs[i·lhs_rs + k] · rhs[k·n + j] for i < m, j < n: `gemm` on
/// checked slices (row strides in elements, unit column strides).
#[allow(clippy::too_many_arguments)]
fn matmul(
    m: usize,
    k: usize,
    n: usize,
    lhs: &[f32],
    lhs_rs: usize,
    rhs: &[f32],
    dst: &mut [f32],
    dst_rs: usize,
    accumulate: bool,
) {
    if m == 0 || n == 0 || k == 0 {
        return;
    }
    assert!(lhs.len() >= (m - 1) * lhs_rs + k, "lhs too short");
    assert!(rhs.len() >= k * n, "rhs too short");
    assert!(dst.len() >= (m - 1) * dst_rs + n, "dst too short");
    let threads = rayon::current_num_threads();
    let parallelism = if threads > 1 {
        gemm::Parallelism::Rayon(threads)
    } else {
        gemm::Parallelism::None
    };
    // SAFETY: the asserts above keep every element the strides address inside its slice; dst
    // is borrowed mutably, so it aliases neither operand.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            dst_rs as isize,
            accumulate,
            lhs.as_ptr(),
            1,
            lhs_rs as isize,
            rhs.as_ptr(),
            1,
            n as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
}

/// A BatchNorm in inference: y = x · scale + shift per channel.
fn bn_affine(bn: &BatchNorm) -> (Vec<f32>, Vec<f32>) {
    let gamma = values(bn.gamma.val());
    let beta = values(bn.beta.val());
    let mean = values(bn.running_mean.value());
    let var = values(bn.running_var.value());
    let scale: Vec<f32> = gamma
        .iter()
        .zip(&var)
        .map(|(g, v)| (*g as f64 / (*v as f64 + bn.epsilon).sqrt()) as f32)
        .collect();
    let shift = beta
        .iter()
        .zip(&mean)
        .zip(&scale)
        .map(|((b, m), s)| b - m * s)
        .collect();
    (scale, shift)
}

/// A layer's per-output scale and bias with its BatchNorm (if any) folded in:
/// BN(x·w + b) = x·(w·scale) + (b·scale + shift).
fn fold(
    bias: Option<&burn::module::Param<Tensor<1>>>,
    n: usize,
    bn: Option<&BatchNorm>,
) -> (Vec<f32>, Vec<f32>) {
    let bias = bias
        .map(|b| values(b.val()))
        .unwrap_or_else(|| vec![0.0; n]);
    let (scale, shift) = match bn {
        Some(bn) => bn_affine(bn),
        None => (vec![1.0; n], vec![0.0; n]),
    };
    let folded = (0..n).map(|c| bias[c] * scale[c] + shift[c]).collect();
    (scale, folded)
}

#[derive(Clone, Copy, PartialEq)]
enum Act {
    None,
    Relu,
    Sigmoid,
}

/// A 1 × 1 or 3 × 3 convolution with its BatchNorm folded in. `w` is [Cin × Cout] for 1 × 1;
/// for 3 × 3 three blocks [3·Cin × Cout], one per kernel row, rows ordered (column, Cin).
struct Conv {
    k: usize,
    cin: usize,
    cout: usize,
    w: Vec<f32>,
    b: Vec<f32>,
    act: Act,
}

impl Conv {
    fn from_burn(conv: &Conv2d, bn: Option<&BatchNorm>, act: Act) -> Conv {
        let [cout, cin, kh, kw] = conv.weight.val().dims();
        assert!(kh == kw && (kh == 1 || kh == 3), "kernel {kh} × {kw}");
        let raw = values(conv.weight.val());
        let (scale, b) = fold(conv.bias.as_ref(), cout, bn);
        let k = kh;
        let mut w = vec![0.0f32; k * k * cin * cout];
        for co in 0..cout {
            for ci in 0..cin {
                for dr in 0..k {
                    for dc in 0..k {
                        let v = raw[((co * cin + ci) * k + dr) * k + dc] * scale[co];
                        w[((dr * k + dc) * cin + ci) * cout + co] = v;
                    }
                }
            }
        }
        Conv {
            k,
            cin,
            cout,
            w,
            b,
            act,
        }
    }

    fn wrapped(c: &WrapConv, act: Act) -> Conv {
        Conv::from_burn(&c.conv, None, act)
    }

    fn cbr(c: &ConvBnRelu) -> Conv {
        Conv::from_burn(&c.conv.conv, Some(&c.bn), Act::Relu)
    }

    /// Writes the convolution of `x` into channels `off .. off + cout` of `out` (same size),
    /// bias and activation applied, wrap columns refreshed.
    fn run_into(&self, x: &Canvas, out: &mut Canvas, off: usize) {
        assert_eq!((x.rows, x.cols, x.ch), (out.rows, out.cols, self.cin));
        let (m, start, ch) = (x.run_len(), x.run_start(), out.ch);
        let dst = &mut out.data[start * ch + off..];
        if self.k == 1 {
            matmul(
                m,
                self.cin,
                self.cout,
                &x.data[start * self.cin..],
                self.cin,
                &self.w,
                dst,
                ch,
                false,
            );
        } else {
            let block = 3 * self.cin * self.cout;
            for dr in 0..3 {
                // Pixel (r + dr − 1, c − 1) for output (r, c): the kernel row's first input.
                let first = start + dr * x.stride() - x.stride() - 1;
                matmul(
                    m,
                    3 * self.cin,
                    self.cout,
                    &x.data[first * self.cin..],
                    self.cin,
                    &self.w[dr * block..][..block],
                    dst,
                    ch,
                    dr > 0,
                );
            }
        }
        let (b, act, n) = (&self.b, self.act, self.cout);
        out.run_rows_mut().for_each(|row| {
            for px in row.chunks_exact_mut(ch) {
                for (v, b) in px[off..off + n].iter_mut().zip(b) {
                    *v = match act {
                        Act::None => *v + b,
                        Act::Relu => (*v + b).max(0.0),
                        Act::Sigmoid => 1.0 / (1.0 + (-(*v + b)).exp()),
                    };
                }
            }
        });
        out.wrap(off, n);
    }

    fn run(&self, x: &Canvas) -> Canvas {
        let mut out = Canvas::new(x.rows, x.cols, self.cout);
        self.run_into(x, &mut out, 0);
        out
    }
}

/// The 3 × 3 max-pool with column stride 2 (or 1) of [`super::blocks::wrap_max_pool`]: its
/// inputs follow a ReLU, so the zero rows never win.
fn max_pool3(x: &Canvas, stride_w: usize) -> Canvas {
    let cols = (x.cols - 1) / stride_w + 1;
    let mut out = Canvas::new(x.rows, cols, x.ch);
    let ch = x.ch;
    let row_len = out.stride() * ch;
    let start = out.run_start() * ch;
    let len = out.run_len() * ch;
    out.data[start..start + len]
        .par_chunks_mut(row_len)
        .enumerate()
        .for_each(|(r, row)| {
            let r = r as isize;
            for j in 0..cols {
                let o = &mut row[(j + 1) * ch..][..ch];
                o.fill(f32::NEG_INFINITY);
                for dr in -1..=1 {
                    for dc in -1..=1 {
                        let p = x.at(r + dr, (j * stride_w) as isize + dc) * ch;
                        for (o, v) in o.iter_mut().zip(&x.data[p..p + ch]) {
                            *o = o.max(*v);
                        }
                    }
                }
            }
        });
    out.wrap(0, ch);
    out
}

struct FireI {
    squeeze: Conv,
    expand1: Conv,
    expand3: Conv,
}

impl FireI {
    fn new(f: &Fire) -> FireI {
        FireI {
            squeeze: Conv::cbr(&f.squeeze),
            expand1: Conv::cbr(&f.expand1),
            expand3: Conv::cbr(&f.expand3),
        }
    }

    fn expand(e1: &Conv, e3: &Conv, s: &Canvas) -> Canvas {
        let mut out = Canvas::new(s.rows, s.cols, e1.cout + e3.cout);
        e1.run_into(s, &mut out, 0);
        e3.run_into(s, &mut out, e1.cout);
        out
    }

    fn run(&self, x: &Canvas) -> Canvas {
        FireI::expand(&self.expand1, &self.expand3, &self.squeeze.run(x))
    }
}

/// The Fire-deconvolution: squeeze, the (1, 2)-strided 1 × 4 transposed convolution with its
/// BatchNorm folded in (wrapped at both ends, as in [`FireDeconv`]), ReLU, expansions.
struct FireDeconvI {
    squeeze: Conv,
    /// [Cs × 4·Cs]: row ci, column (tap, co).
    up_w: Vec<f32>,
    up_b: Vec<f32>,
    expand1: Conv,
    expand3: Conv,
}

impl FireDeconvI {
    fn new(f: &FireDeconv) -> FireDeconvI {
        let deconv: &ConvTranspose2d = &f.deconv;
        let [cin, cout, kh, kw] = deconv.weight.val().dims();
        assert_eq!((kh, kw), (1, 4));
        let raw = values(deconv.weight.val());
        let (scale, up_b) = fold(deconv.bias.as_ref(), cout, Some(&f.deconv_bn));
        let mut up_w = vec![0.0f32; cin * 4 * cout];
        for ci in 0..cin {
            for co in 0..cout {
                for t in 0..4 {
                    up_w[(ci * 4 + t) * cout + co] = raw[(ci * cout + co) * 4 + t] * scale[co];
                }
            }
        }
        FireDeconvI {
            squeeze: Conv::cbr(&f.squeeze),
            up_w,
            up_b,
            expand1: Conv::cbr(&f.expand1),
            expand3: Conv::cbr(&f.expand3),
        }
    }

    /// One decoder step: this layer on `x`, cut to the skip's width, plus the skip.
    fn up(&self, x: &Canvas, skip: &Canvas) -> Canvas {
        let mut out = self.run(x, skip.cols);
        add(&mut out, skip);
        out
    }

    /// Output `cols` wide: twice the input's width, then cut to the skip's `cols` (as
    /// burn's `fit_width`, after the expansions: an odd skip width drops the last column).
    fn run(&self, x: &Canvas, cols: usize) -> Canvas {
        let s = self.squeeze.run(x);
        let (cs, wide) = (s.ch, 2 * s.cols);
        assert!(cols <= wide);
        // Every input pixel's four taps, for the wrap columns too.
        let mut taps = vec![0.0f32; s.run_len() * 4 * cs];
        matmul(
            s.run_len(),
            cs,
            4 * cs,
            &s.data[s.run_start() * cs..],
            cs,
            &self.up_w,
            &mut taps,
            4 * cs,
            false,
        );
        let mut up = Canvas::new(s.rows, wide, cs);
        let (in_row, b) = (s.stride() * 4 * cs, &self.up_b);
        up.run_rows_mut().enumerate().for_each(|(r, row)| {
            let t = &taps[r * in_row..][..in_row];
            // Tap k of canvas column i (input column i − 1) starts at (i·4 + k)·cs.
            let tap = |i: usize, k: usize| &t[(i * 4 + k) * cs..][..cs];
            for o in 0..wide {
                let m = o / 2 + 1; // canvas column of input column o / 2
                let (a, c) = if o % 2 == 0 {
                    (tap(m, 1), tap(m - 1, 3))
                } else {
                    (tap(m + 1, 0), tap(m, 2))
                };
                let px = &mut row[(o + 1) * cs..][..cs];
                for (((v, a), c), b) in px.iter_mut().zip(a).zip(c).zip(b) {
                    *v = (a + c + b).max(0.0);
                }
            }
        });
        up.wrap(0, cs);
        let out = FireI::expand(&self.expand1, &self.expand3, &up);
        if cols == wide {
            return out;
        }
        let mut cut = Canvas::new(out.rows, cols, out.ch);
        for r in 0..out.rows as isize {
            let (d, s) = (cut.at(r, 0) * out.ch, out.at(r, 0) * out.ch);
            let n = cols * out.ch;
            cut.data[d..d + n].copy_from_slice(&out.data[s..s + n]);
        }
        cut.wrap(0, cut.ch);
        cut
    }
}

/// `a += b`, whole canvases (zero rows and wrap columns stay consistent).
fn add(a: &mut Canvas, b: &Canvas) {
    assert_eq!((a.rows, a.cols, a.ch), (b.rows, b.cols, b.ch));
    a.data
        .par_chunks_mut(4096)
        .zip(b.data.par_chunks(4096))
        .for_each(|(a, b)| a.iter_mut().zip(b).for_each(|(a, b)| *a += b));
}

struct LinearI {
    w: Vec<f32>,
    b: Vec<f32>,
    n_out: usize,
}

impl LinearI {
    fn new(l: &Linear, bn: Option<&BatchNorm>) -> LinearI {
        let [n_in, n_out] = l.weight.val().dims();
        let mut w = values(l.weight.val());
        let (scale, b) = fold(l.bias.as_ref(), n_out, bn);
        for i in 0..n_in {
            for o in 0..n_out {
                w[i * n_out + o] *= scale[o];
            }
        }
        LinearI { w, b, n_out }
    }

    fn run(&self, x: &[f32], relu: bool) -> Vec<f32> {
        let mut y = self.b.clone();
        for (i, xi) in x.iter().enumerate() {
            for (y, w) in y.iter_mut().zip(&self.w[i * self.n_out..][..self.n_out]) {
                *y += xi * w;
            }
        }
        if relu {
            y.iter_mut().for_each(|v| *v = v.max(0.0));
        }
        y
    }
}

struct TNetI {
    conv1: Conv,
    conv2: Conv,
    conv3: Conv,
    fc1: LinearI,
    fc2: LinearI,
    fc3: LinearI,
}

impl TNetI {
    fn new(t: &TNet) -> TNetI {
        TNetI {
            conv1: Conv::from_burn(&t.conv1, Some(&t.bn1), Act::Relu),
            conv2: Conv::from_burn(&t.conv2, Some(&t.bn2), Act::Relu),
            conv3: Conv::from_burn(&t.conv3, Some(&t.bn3), Act::Relu),
            fc1: LinearI::new(&t.fc1, Some(&t.bn4)),
            fc2: LinearI::new(&t.fc2, Some(&t.bn5)),
            fc3: LinearI::new(&t.fc3, None),
        }
    }

    /// Applies the predicted matrix to channels 0 .. 3 of `x` in place.
    fn apply(&self, x: &mut Canvas) {
        let mut xyz = Canvas::new(x.rows, x.cols, 3);
        for (d, s) in xyz.data.chunks_exact_mut(3).zip(x.data.chunks_exact(x.ch)) {
            d.copy_from_slice(&s[..3]);
        }
        let f = self.conv2.run(&self.conv1.run(&xyz));
        // The 512-channel layer a band of rows at a time, keeping only its maxima.
        let (n, stride) = (self.conv3.cout, f.stride());
        let band = 8usize;
        let mut global = vec![f32::NEG_INFINITY; n];
        let mut buf = vec![0.0f32; band * stride * n];
        for r0 in (0..f.rows).step_by(band) {
            let rows = band.min(f.rows - r0);
            let start = f.at(r0 as isize, -1);
            matmul(
                rows * stride,
                f.ch,
                n,
                &f.data[start * f.ch..],
                f.ch,
                &self.conv3.w,
                &mut buf,
                n,
                false,
            );
            for r in 0..rows {
                for c in 1..=f.cols {
                    let px = &buf[(r * stride + c) * n..][..n];
                    for ((g, v), b) in global.iter_mut().zip(px).zip(&self.conv3.b) {
                        *g = g.max((v + b).max(0.0));
                    }
                }
            }
        }
        let g = self.fc1.run(&global, true);
        let g = self.fc2.run(&g, true);
        let d = self.fc3.run(&g, false);
        let m: Vec<f32> = (0..9)
            .map(|i| d[i] + if i % 4 == 0 { 1.0 } else { 0.0 })
            .collect();
        for px in x.data.chunks_exact_mut(x.ch) {
            let (a, b, c) = (px[0], px[1], px[2]);
            for i in 0..3 {
                px[i] = m[i * 3] * a + m[i * 3 + 1] * b + m[i * 3 + 2] * c;
            }
        }
    }
}

/// The head's affine InstanceNorm: per pixel the C terms γ_j (x_j − μ_j) / σ_j + β_j, whose sum
/// is the logit.
struct HeadI {
    gamma: Vec<f32>,
    beta: Vec<f32>,
    eps: f64,
}

impl HeadI {
    fn new(h: &Head) -> HeadI {
        HeadI {
            gamma: h.weights(),
            beta: h.biases(),
            eps: h.norm.epsilon,
        }
    }

    fn terms(&self, f: &Canvas) -> Vec<f32> {
        let (c, n) = (f.ch, (f.rows * f.cols) as f64);
        let mut sum = vec![0.0f64; c];
        let mut sq = vec![0.0f64; c];
        for px in f.interior() {
            for j in 0..c {
                let v = px[j] as f64;
                sum[j] += v;
                sq[j] += v * v;
            }
        }
        let (mut a, mut b) = (vec![0.0f32; c], vec![0.0f32; c]);
        for j in 0..c {
            let mean = sum[j] / n;
            let var = (sq[j] / n - mean * mean).max(0.0);
            let s = self.gamma[j] as f64 / (var + self.eps).sqrt();
            a[j] = s as f32;
            b[j] = (self.beta[j] as f64 - mean * s) as f32;
        }
        let mut out = Vec::with_capacity(f.rows * f.cols * c);
        for px in f.interior() {
            out.extend(px.iter().zip(&a).zip(&b).map(|((v, a), b)| v * a + b));
        }
        out
    }
}

struct RoadSegI {
    input: (Vec<f32>, Vec<f32>),
    tnet: Option<TNetI>,
    conv1: Conv,
    fires: [FireI; 8],
    ups: [FireDeconvI; 3],
    head: HeadI,
}

impl RoadSegI {
    fn new(n: &RoadSeg) -> RoadSegI {
        RoadSegI {
            input: bn_affine(&n.input_bn),
            tnet: n.tnet.as_ref().map(TNetI::new),
            conv1: Conv::cbr(&n.conv1),
            fires: [
                &n.fire2, &n.fire3, &n.fire4, &n.fire5, &n.fire6, &n.fire7, &n.fire8, &n.fire9,
            ]
            .map(FireI::new),
            ups: [&n.fire10, &n.fire11, &n.fire12].map(FireDeconvI::new),
            head: HeadI::new(&n.head),
        }
    }

    fn features(&self, mut x: Canvas) -> Canvas {
        if let Some(t) = &self.tnet {
            t.apply(&mut x);
        }
        let f = &self.fires;
        let conv1 = self.conv1.run(&x);
        let f3 = f[1].run(&f[0].run(&max_pool3(&conv1, 2)));
        let f5 = f[3].run(&f[2].run(&max_pool3(&f3, 2)));
        let f9 = f[4..].iter().fold(max_pool3(&f5, 2), |x, f| f.run(&x));
        let skips = [&f5, &f3, &conv1];
        self.ups.iter().zip(skips).fold(f9, |x, (d, s)| d.up(&x, s))
    }
}

struct CamI {
    reduce: Conv,
    expand: Conv,
}

impl CamI {
    fn new(c: &Cam) -> CamI {
        CamI {
            reduce: Conv::from_burn(&c.reduce, None, Act::Relu),
            expand: Conv::from_burn(&c.expand, None, Act::Sigmoid),
        }
    }

    /// x scaled by the gate computed from its 7 × 7 (stride 1) window maxima; x ≥ 0 (a ReLU
    /// precedes), so the zero rows never win and are left out.
    fn run(&self, x: Canvas) -> Canvas {
        let (rows, cols, ch) = (x.rows, x.cols, x.ch);
        let mut tall = Canvas::new(rows, cols, ch);
        let row_len = tall.stride() * ch;
        let start = tall.run_start() * ch;
        let len = tall.run_len() * ch;
        tall.data[start..start + len]
            .par_chunks_mut(row_len)
            .enumerate()
            .for_each(|(r, row)| {
                let (lo, hi) = (r.saturating_sub(3), (r + 3).min(rows - 1));
                for c in 0..cols {
                    let o = &mut row[(c + 1) * ch..][..ch];
                    o.fill(f32::NEG_INFINITY);
                    for rr in lo..=hi {
                        let p = x.at(rr as isize, c as isize) * ch;
                        for (o, v) in o.iter_mut().zip(&x.data[p..p + ch]) {
                            *o = o.max(*v);
                        }
                    }
                }
            });
        let mut pooled = Canvas::new(rows, cols, ch);
        let tall = &tall;
        pooled.data[start..start + len]
            .par_chunks_mut(row_len)
            .enumerate()
            .for_each(|(r, row)| {
                for c in 0..cols as isize {
                    let o = &mut row[(c + 1) as usize * ch..][..ch];
                    o.fill(f32::NEG_INFINITY);
                    for dc in -3..=3 {
                        let cc = (c + dc).rem_euclid(cols as isize);
                        let p = tall.at(r as isize, cc) * ch;
                        for (o, v) in o.iter_mut().zip(&tall.data[p..p + ch]) {
                            *o = o.max(*v);
                        }
                    }
                }
            });
        pooled.wrap(0, ch);
        let gate = self.expand.run(&self.reduce.run(&pooled));
        let mut x = x;
        x.data
            .par_chunks_mut(4096)
            .zip(gate.data.par_chunks(4096))
            .for_each(|(x, g)| x.iter_mut().zip(g).for_each(|(x, g)| *x *= g));
        x
    }
}

struct SqueezeSegV2I {
    input: (Vec<f32>, Vec<f32>),
    conv1: Conv,
    cam1: CamI,
    conv1_skip: Conv,
    fires: [FireI; 8],
    cam3: CamI,
    cam5: CamI,
    ups: [FireDeconvI; 4],
    conv14: Conv,
}

impl SqueezeSegV2I {
    fn new(n: &SqueezeSegV2) -> SqueezeSegV2I {
        SqueezeSegV2I {
            input: bn_affine(&n.input_bn),
            conv1: Conv::cbr(&n.conv1),
            cam1: CamI::new(&n.cam1),
            conv1_skip: Conv::cbr(&n.conv1_skip),
            fires: [
                &n.fire2, &n.fire3, &n.fire4, &n.fire5, &n.fire6, &n.fire7, &n.fire8, &n.fire9,
            ]
            .map(FireI::new),
            cam3: CamI::new(&n.cam3),
            cam5: CamI::new(&n.cam5),
            ups: [&n.fire10, &n.fire11, &n.fire12, &n.fire13].map(FireDeconvI::new),
            conv14: Conv::wrapped(&n.conv14, Act::None),
        }
    }

    fn logits(&self, x: Canvas) -> Vec<f32> {
        let skip = self.conv1_skip.run(&x);
        // conv1's column stride 2: the stride-1 result at every other column.
        let full = self.conv1.run(&x);
        let half = (full.cols - 1) / 2 + 1;
        let mut c1 = Canvas::new(full.rows, half, full.ch);
        for r in 0..full.rows as isize {
            for j in 0..half as isize {
                let (d, s) = (c1.at(r, j) * c1.ch, full.at(r, 2 * j) * full.ch);
                c1.data[d..d + c1.ch].copy_from_slice(&full.data[s..s + full.ch]);
            }
        }
        c1.wrap(0, c1.ch);
        let c1 = self.cam1.run(c1);
        let f = &self.fires;
        let f3 = self.cam3.run(f[1].run(&f[0].run(&max_pool3(&c1, 2))));
        let f5 = self.cam5.run(f[3].run(&f[2].run(&max_pool3(&f3, 2))));
        let f9 = f[4..].iter().fold(max_pool3(&f5, 2), |x, f| f.run(&x));
        let skips = [&f5, &f3, &c1, &skip];
        let u13 = self.ups.iter().zip(skips).fold(f9, |x, (d, s)| d.up(&x, s));
        let out = self.conv14.run(&u13);
        out.interior().map(|px| px[0]).collect()
    }
}

/// Boxed: the layers' weight vectors are on the heap anyway, their headers are not small.
enum Compiled {
    RoadSeg(Box<RoadSegI>),
    SqueezeSegV2(Box<SqueezeSegV2I>),
}

/// What a forward pass yields per pixel (row-major): RoadSeg's head terms (`channels` per
/// pixel, summing to the logit) or SqueezeSegV2's one logit.
pub struct Evidence {
    pub channels: usize,
    pub values: Vec<f32>,
}

impl Evidence {
    /// One logit per pixel.
    pub fn logits(&self) -> Vec<f32> {
        self.values
            .chunks_exact(self.channels)
            .map(|t| t.iter().sum())
            .collect()
    }
}

/// A trained network's weights, read once, for inference (eval mode: BatchNorms use their
/// running statistics, dropout is off).
pub struct FastNet {
    net: Compiled,
}

impl std::fmt::Debug for FastNet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let kind = match &self.net {
            Compiled::RoadSeg(_) => "RoadSeg",
            Compiled::SqueezeSegV2(_) => "SqueezeSegV2",
        };
        write!(f, "FastNet({kind}, {} inputs)", self.input_channels())
    }
}

impl FastNet {
    pub fn new(net: &Network) -> FastNet {
        FastNet {
            net: match net {
                Network::RoadSeg(n) => Compiled::RoadSeg(Box::new(RoadSegI::new(n))),
                Network::SqueezeSegV2(n) => Compiled::SqueezeSegV2(Box::new(SqueezeSegV2I::new(n))),
            },
        }
    }

    /// Input channels the network reads.
    pub fn input_channels(&self) -> usize {
        match &self.net {
            Compiled::RoadSeg(n) => n.input.0.len(),
            Compiled::SqueezeSegV2(n) => n.input.0.len(),
        }
    }

    /// The forward pass of one image whose channel `k` (of the network's inputs) is
    /// `value(k, row, col)`.
    pub fn run(
        &self,
        rows: usize,
        cols: usize,
        value: impl Fn(usize, usize, usize) -> f32,
    ) -> Evidence {
        let (scale, shift) = match &self.net {
            Compiled::RoadSeg(n) => &n.input,
            Compiled::SqueezeSegV2(n) => &n.input,
        };
        let ch = scale.len();
        let mut x = Canvas::new(rows, cols, ch);
        for r in 0..rows {
            let base = x.at(r as isize, 0);
            for c in 0..cols {
                let px = &mut x.data[(base + c) * ch..][..ch];
                for k in 0..ch {
                    px[k] = value(k, r, c) * scale[k] + shift[k];
                }
            }
        }
        x.wrap(0, ch);
        match &self.net {
            Compiled::RoadSeg(n) => {
                let f = n.features(x);
                Evidence {
                    channels: f.ch,
                    values: n.head.terms(&f),
                }
            }
            Compiled::SqueezeSegV2(n) => Evidence {
                channels: 1,
                values: n.logits(x),
            },
        }
    }

    /// The forward pass of image `b` of an NCHW batch `[batch, channels, rows, cols]`.
    pub fn run_planes(&self, input: &[f32], b: usize, rows: usize, cols: usize) -> Evidence {
        let ch = self.input_channels();
        let plane = rows * cols;
        let image = &input[b * ch * plane..][..ch * plane];
        self.run(rows, cols, |k, r, c| image[k * plane + r * cols + c])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::roadseg::Variant;
    use burn::module::{Param, RunningState};
    use burn::tensor::{Device, Distribution, TensorData};

    /// Random running statistics and affine parameters in every BatchNorm, so that folding
    /// them is exercised (fresh ones are the identity).
    fn randomise_bn(bn: &mut BatchNorm, device: &Device, seed: &mut u64) {
        let n = bn.gamma.val().dims()[0];
        let mut next = |lo: f32, hi: f32| {
            (0..n)
                .map(|_| {
                    *seed = seed
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    lo + (hi - lo) * ((*seed >> 40) as f32 / (1u64 << 24) as f32)
                })
                .collect::<Vec<f32>>()
        };
        let t = |v: Vec<f32>| Tensor::<1>::from_data(TensorData::new(v, [n]), device);
        bn.gamma = Param::from_tensor(t(next(0.5, 1.5)));
        bn.beta = Param::from_tensor(t(next(-0.2, 0.2)));
        bn.running_mean = RunningState::new(t(next(-0.3, 0.3)));
        bn.running_var = RunningState::new(t(next(0.5, 2.0)));
    }

    fn max_err(got: &[f32], want: &[f32]) -> f32 {
        assert_eq!(got.len(), want.len());
        got.iter()
            .zip(want)
            .map(|(g, w)| (g - w).abs() / w.abs().max(1.0))
            .fold(0.0, f32::max)
    }

    /// burn's forward against this one for every variant, on an odd width (the deconvolutions'
    /// cut and the pools' wrap both matter) with random BatchNorm statistics in the input
    /// layer and RoadSeg's conv1.
    #[test]
    fn matches_burns_forward_for_every_variant() {
        let device = Device::flex();
        let (rows, cols) = (5, 46);
        let mut seed = 7u64;
        for variant in Variant::ALL {
            let mut net = Network::new(variant, 8, &device);
            match &mut net {
                Network::RoadSeg(n) => {
                    randomise_bn(&mut n.input_bn, &device, &mut seed);
                    randomise_bn(&mut n.conv1.bn, &device, &mut seed);
                    randomise_bn(&mut n.fire10.deconv_bn, &device, &mut seed);
                    if let Some(t) = &mut n.tnet {
                        randomise_bn(&mut t.bn3, &device, &mut seed);
                        randomise_bn(&mut t.bn4, &device, &mut seed);
                        // A T-Net that is not the identity.
                        t.fc3.bias = Some(Param::from_tensor(Tensor::from_data(
                            TensorData::new(
                                vec![0.1, -0.2, 0.05, 0.3, 0.0, 0.1, -0.1, 0.2, 0.15],
                                [9],
                            ),
                            &device,
                        )));
                    }
                }
                Network::SqueezeSegV2(n) => {
                    randomise_bn(&mut n.input_bn, &device, &mut seed);
                    randomise_bn(&mut n.conv1.bn, &device, &mut seed);
                }
            }
            let c = variant.input_channels();
            let x =
                Tensor::<4>::random([1, c, rows, cols], Distribution::Normal(0.0, 1.0), &device);
            let input = values(x.clone());
            let want = values(net.forward(x));
            let got = FastNet::new(&net)
                .run_planes(&input, 0, rows, cols)
                .logits();
            let err = max_err(&got, &want);
            assert!(err < 1e-4, "{variant}: worst scaled difference {err}");
        }
    }

    /// The head's terms against burn's InstanceNorm, channel by channel.
    #[test]
    fn head_terms_match_burn() {
        let device = Device::flex();
        let net = Network::new(Variant::ALL[4], 8, &device);
        let Network::RoadSeg(r) = &net else {
            unreachable!()
        };
        let (rows, cols) = (4, 40);
        let x = Tensor::<4>::random([1, 4, rows, cols], Distribution::Normal(0.0, 1.0), &device);
        let input = values(x.clone());
        let terms = values(r.head().terms(r.features(x)));
        let ev = FastNet::new(&net).run_planes(&input, 0, rows, cols);
        let c = ev.channels;
        let plane = rows * cols;
        let want: Vec<f32> = (0..plane * c)
            .map(|i| terms[(i % c) * plane + i / c])
            .collect();
        let err = max_err(&ev.values, &want);
        assert!(err < 1e-4, "{err}");
    }
}
