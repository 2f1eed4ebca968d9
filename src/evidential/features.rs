//! Per-pixel features of a range image for the GLR classifiers, in three disjoint groups that
//! mirror RoadSeg-Cartesian, -Spherical and -Intensity (paper section 6): each group reads only
//! its own decoder channels, so the three classifiers err in different places and their
//! Dempster fusion has something to gain.
//!
//! Only the 9 decoder channels ([`crate::sensor::velodyne::CHANNELS`]) are read, so the same
//! code serves labelled images (12 channels) and pipeline range images (9).
//!
//! Neighbours: rows r ± 1 in the same column (the lasers above and below) and columns c ± 1 in
//! the same row, wrapping at 0/360°. An invalid or absent neighbour (no return, image edge)
//! counts as a copy of the centre pixel, so its difference is 0 and it adds nothing to a
//! window's spread; window statistics (3×3, 1×9) use only the valid pixels of the window.

use serde::{Deserialize, Serialize};

/// Channel indices in the decoder's order.
const X: usize = 0;
const Y: usize = 1;
const Z: usize = 2;
const INTENSITY: usize = 3;
const RANGE: usize = 4;
const AZIMUTH: usize = 5;
const ELEVATION: usize = 6;
const VALID: usize = 7;
/// Channels the features need at least.
pub const MIN_CHANNELS: usize = 9;

/// Which feature group a classifier uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum FeatureSet {
    /// x, y, z and local height structure (RoadSeg-Cartesian).
    Cartesian,
    /// range, azimuth, elevation and local range structure (RoadSeg-Spherical).
    Spherical,
    /// intensity, elevation and local intensity texture (RoadSeg-Intensity).
    Intensity,
}

const CARTESIAN: [&str; 25] = [
    "x_m",
    "y_m",
    "abs_y_m",
    "z_m",
    "z_sq_m2",
    "ln_rho_m",
    "dz_up_m",
    "dz_down_m",
    "dz_left_m",
    "dz_right_m",
    "max_abs_dz_m",
    "z_std_3x3_m",
    "z_above_column_min_m",
    "ln1p_slope_up",
    "ln1p_slope_down",
    "column_min_z_m",
    "relu_z_above_min_0.05_m",
    "relu_z_above_min_0.1_m",
    "relu_z_above_min_0.2_m",
    "relu_z_above_min_0.5_m",
    "ln_z_std_3x3",
    "ln_max_abs_dz",
    "z_above_min_3x31_m",
    "relu_z_above_min_3x31_0.05_m",
    "relu_z_above_min_3x31_0.1_m",
];

const SPHERICAL: [&str; 25] = [
    "ln_range_m",
    "sin_azimuth",
    "cos_azimuth",
    "elevation_deg",
    "range_sin_elevation_m",
    "range_sin_elevation_sq_m2",
    "ln_range_cos_elevation_m",
    "dlnr_up",
    "dlnr_down",
    "dlnr_left",
    "dlnr_right",
    "max_abs_dlnr",
    "lnr_std_3x3",
    "ln_range_over_column_max",
    "flatness_up",
    "flatness_down",
    "relu_h_above_min_0.05_m",
    "relu_h_above_min_0.1_m",
    "relu_h_above_min_0.2_m",
    "relu_h_above_min_0.5_m",
    "ln_lnr_std_3x3",
    "ln_max_abs_dlnr",
    "h_above_min_3x31_m",
    "relu_h_above_min_3x31_0.05_m",
    "relu_h_above_min_3x31_0.1_m",
];

const INTENSITY_NAMES: [&str; 31] = [
    "intensity",
    "ln1p_intensity",
    "elevation_deg",
    "elevation_sq_deg2",
    "elevation_cu_deg3",
    "di_up",
    "di_down",
    "di_left",
    "di_right",
    "i_mean_3x3",
    "i_std_3x3",
    "i_mean_1x9",
    "i_min_3x3",
    "i_max_3x3",
    "i_min_3x9",
    "ln1p_i_min_3x9",
    "i_mean_3x9",
    "ln1p_i_mean_3x9",
    "ln_contrast_3x3",
    "ln_contrast_3x9",
    "relu_intensity_10",
    "relu_intensity_20",
    "ln1p_intensity_x_elevation",
    "ln_contrast_3x9_x_elevation",
    "ln1p_i_min_3x9_x_elevation",
    "ln1p_intensity_x_ln1p_i_min_3x9",
    "bright_on_dark",
    "bright_on_dark_below_horizon",
    "ln1p_i_two_sided_min_1x9",
    "ln_stripe_contrast_1x9",
    "ln_stripe_contrast_x_elevation",
];

impl FeatureSet {
    pub const ALL: [FeatureSet; 3] = [
        FeatureSet::Cartesian,
        FeatureSet::Spherical,
        FeatureSet::Intensity,
    ];

    pub fn name(self) -> &'static str {
        match self {
            FeatureSet::Cartesian => "cartesian",
            FeatureSet::Spherical => "spherical",
            FeatureSet::Intensity => "intensity",
        }
    }

    /// Feature names in the order of [`PixelFeatures::values`].
    pub fn names(self) -> &'static [&'static str] {
        match self {
            FeatureSet::Cartesian => &CARTESIAN,
            FeatureSet::Spherical => &SPHERICAL,
            FeatureSet::Intensity => &INTENSITY_NAMES,
        }
    }

    pub fn dim(self) -> usize {
        self.names().len()
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FeatureError {
    #[error("range image has {found} channels, expected at least {expected}")]
    Channels { expected: usize, found: usize },
    #[error("range image has {found} values, expected {rows}×{cols}×{channels} = {expected}")]
    Size {
        rows: usize,
        cols: usize,
        channels: usize,
        expected: usize,
        found: usize,
    },
}

/// Features of the valid pixels of one image.
#[derive(Debug, Clone, PartialEq)]
pub struct PixelFeatures {
    /// Features per pixel.
    pub dim: usize,
    /// Row-major pixel index (row·cols + col) of each feature row.
    pub pixels: Vec<usize>,
    /// pixels.len() × dim, row-major.
    pub values: Vec<f64>,
}

struct View<'a> {
    image: &'a [f32],
    rows: usize,
    cols: usize,
    channels: usize,
}

impl View<'_> {
    #[inline]
    fn at(&self, r: usize, c: usize, ch: usize) -> f64 {
        self.image[(r * self.cols + c) * self.channels + ch] as f64
    }
    #[inline]
    fn valid(&self, r: usize, c: usize) -> bool {
        self.image[(r * self.cols + c) * self.channels + VALID] > 0.0
    }
    /// Value of channel `ch` (through `f`) at (r + dr, c + dc), columns wrapping; None when off
    /// the image or invalid.
    #[inline]
    fn neighbour(&self, r: usize, c: usize, dr: isize, dc: isize) -> Option<(usize, usize)> {
        let rr = r as isize + dr;
        if rr < 0 || rr >= self.rows as isize {
            return None;
        }
        let (cols, cc) = (self.cols as isize, c as isize + dc);
        // The same column as rem_euclid, without a division for the usual one-wrap case.
        let cc = if cc >= 0 && cc < cols {
            cc
        } else if cc < 0 && cc >= -cols {
            cc + cols
        } else if cc >= cols && cc < 2 * cols {
            cc - cols
        } else {
            cc.rem_euclid(cols)
        } as usize;
        let rr = rr as usize;
        self.valid(rr, cc).then_some((rr, cc))
    }
    /// Difference centre − neighbour of `value`, 0 for an invalid neighbour.
    #[inline]
    fn diff(
        &self,
        r: usize,
        c: usize,
        dr: isize,
        dc: isize,
        value: impl Fn(usize, usize) -> f64,
    ) -> f64 {
        match self.neighbour(r, c, dr, dc) {
            Some((rr, cc)) => value(r, c) - value(rr, cc),
            None => 0.0,
        }
    }
    /// (mean, std, min, max) of `value` over the valid pixels of a (2h+1)×(2w+1) window.
    fn window(
        &self,
        r: usize,
        c: usize,
        h: isize,
        w: isize,
        value: impl Fn(usize, usize) -> f64,
    ) -> (f64, f64, f64, f64) {
        let (mut n, mut s, mut s2) = (0.0, 0.0, 0.0);
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for dr in -h..=h {
            for dc in -w..=w {
                if let Some((rr, cc)) = self.neighbour(r, c, dr, dc) {
                    let v = value(rr, cc);
                    n += 1.0;
                    s += v;
                    s2 += v * v;
                    lo = lo.min(v);
                    hi = hi.max(v);
                }
            }
        }
        // The centre is valid, so n ≥ 1.
        let mean = s / n;
        let var = (s2 / n - mean * mean).max(0.0);
        (mean, var.sqrt(), lo, hi)
    }
}

/// Per pixel, the lowest `values` entry over the valid pixels of the (2h+1)×(2w+1) window
/// around it (columns wrapping, rows clipped; +∞ where none is valid): the minima along the
/// rows first, then across them. Minima are exact, so this equals the pixel-by-pixel window.
fn window_min(v: &View<'_>, values: &[f64], h: usize, w: usize) -> Vec<f64> {
    let (rows, cols) = (v.rows, v.cols);
    let masked: Vec<f64> = (0..rows * cols)
        .map(|i| {
            if v.valid(i / cols, i % cols) {
                values[i]
            } else {
                f64::INFINITY
            }
        })
        .collect();
    let mut along = vec![f64::INFINITY; rows * cols];
    let span = 2 * w + 1;
    // The row unrolled from column −w to cols − 1 + w (wrapping), then van Herk / Gil–Werman:
    // minima of blocks of `span` from their left and from their right; the window at i is
    // suffix[i] ∧ prefix[i + span − 1].
    let n = cols + 2 * w;
    let (mut ext, mut prefix, mut suffix) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    for r in 0..rows {
        let row = &masked[r * cols..][..cols];
        for (i, e) in ext.iter_mut().enumerate() {
            *e = row[(i + cols * (w / cols + 1) - w) % cols];
        }
        for i in 0..n {
            prefix[i] = if i % span == 0 {
                ext[i]
            } else {
                prefix[i - 1].min(ext[i])
            };
        }
        for i in (0..n).rev() {
            suffix[i] = if i % span == span - 1 || i == n - 1 {
                ext[i]
            } else {
                suffix[i + 1].min(ext[i])
            };
        }
        for c in 0..cols {
            along[r * cols + c] = suffix[c].min(prefix[c + span - 1]);
        }
    }
    let mut out = vec![f64::INFINITY; rows * cols];
    for r in 0..rows {
        for rr in r.saturating_sub(h)..(r + h + 1).min(rows) {
            for c in 0..cols {
                out[r * cols + c] = out[r * cols + c].min(along[rr * cols + c]);
            }
        }
    }
    out
}

/// Features of every valid pixel of a row-major rows × cols × channels range image in the
/// decoder's channel order (`channels` ≥ 9).
pub fn compute(
    set: FeatureSet,
    image: &[f32],
    rows: usize,
    cols: usize,
    channels: usize,
) -> Result<PixelFeatures, FeatureError> {
    let per_row = compute_rows(
        set,
        image,
        rows,
        cols,
        channels,
        &|p: &[usize], v: &[f64]| (p.to_vec(), v.to_vec()),
    )?;
    let n: usize = per_row.iter().map(|(p, _)| p.len()).sum();
    let dim = set.dim();
    let mut pixels = Vec::with_capacity(n);
    let mut values = Vec::with_capacity(n * dim);
    for (p, v) in per_row {
        pixels.extend(p);
        values.extend(v);
    }
    debug_assert_eq!(values.len(), pixels.len() * dim);
    Ok(PixelFeatures {
        dim,
        pixels,
        values,
    })
}

/// [`compute`] one image row at a time, rows in parallel: `each(pixels, values)` gets a row's
/// valid pixels (row-major indexes) and their features (pixels.len() × dim), and its results
/// come back in row order. Consumers that reduce features at once (masses) never hold the
/// whole image's features.
pub fn compute_rows<T: Send>(
    set: FeatureSet,
    image: &[f32],
    rows: usize,
    cols: usize,
    channels: usize,
    each: &(dyn Fn(&[usize], &[f64]) -> T + Sync),
) -> Result<Vec<T>, FeatureError> {
    if channels < MIN_CHANNELS {
        return Err(FeatureError::Channels {
            expected: MIN_CHANNELS,
            found: channels,
        });
    }
    let expected = rows * cols * channels;
    if image.len() != expected {
        return Err(FeatureError::Size {
            rows,
            cols,
            channels,
            expected,
            found: image.len(),
        });
    }
    let v = View {
        image,
        rows,
        cols,
        channels,
    };
    let dim = set.dim();
    // Per-column extremes: the lowest return of a column is usually the ground next to the car,
    // the farthest one bounds how far the ground is seen along that azimuth.
    let mut col_min_z = vec![f64::INFINITY; cols];
    let mut col_max_lnr = vec![f64::NEG_INFINITY; cols];
    // The same lowest point from the spherical channels: r·sin(elevation).
    let mut col_min_h = vec![f64::INFINITY; cols];
    for r in 0..rows {
        for c in 0..cols {
            if v.valid(r, c) {
                col_min_z[c] = col_min_z[c].min(v.at(r, c, Z));
                col_max_lnr[c] = col_max_lnr[c].max(v.at(r, c, RANGE).max(1e-3).ln());
                col_min_h[c] =
                    col_min_h[c].min(v.at(r, c, RANGE) * v.at(r, c, ELEVATION).to_radians().sin());
            }
        }
    }
    // Per-pixel values read by the windows, computed once each (not once per window that
    // holds the pixel), and the lowest valid value of each 3×31 window.
    let plane = |f: &dyn Fn(usize, usize) -> f64| -> Vec<f64> {
        (0..rows * cols).map(|i| f(i / cols, i % cols)).collect()
    };
    let (zp, rhop, lnrp, vertp, lo31) = match set {
        FeatureSet::Cartesian => {
            let zp = plane(&|r, c| v.at(r, c, Z));
            let lo = window_min(&v, &zp, 1, 15);
            (
                zp,
                plane(&|r, c| v.at(r, c, X).hypot(v.at(r, c, Y))),
                Vec::new(),
                Vec::new(),
                lo,
            )
        }
        FeatureSet::Spherical => {
            let vert = plane(&|r, c| v.at(r, c, RANGE) * v.at(r, c, ELEVATION).to_radians().sin());
            let lo = window_min(&v, &vert, 1, 15);
            (
                Vec::new(),
                Vec::new(),
                plane(&|r, c| v.at(r, c, RANGE).max(1e-3).ln()),
                vert,
                lo,
            )
        }
        FeatureSet::Intensity => (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new()),
    };
    let z = |r: usize, c: usize| zp[r * cols + c];
    let rho = |r: usize, c: usize| rhop[r * cols + c];
    let lnr = |r: usize, c: usize| lnrp[r * cols + c];
    let inten = |r: usize, c: usize| v.at(r, c, INTENSITY);
    // One row at a time, rows in parallel: a row's features depend on the image only.
    let row = |r: usize| -> T {
        let mut pixels = Vec::new();
        let mut values = Vec::with_capacity(cols * dim);
        for c in 0..cols {
            if !v.valid(r, c) {
                continue;
            }
            pixels.push(r * cols + c);
            match set {
                FeatureSet::Cartesian => {
                    let (x, y, zc) = (v.at(r, c, X), v.at(r, c, Y), z(r, c));
                    let d = [
                        v.diff(r, c, -1, 0, z),
                        v.diff(r, c, 1, 0, z),
                        v.diff(r, c, 0, -1, z),
                        v.diff(r, c, 0, 1, z),
                    ];
                    let max_abs = d.iter().fold(0.0f64, |m, x| m.max(x.abs()));
                    let (_, z_std, _, _) = v.window(r, c, 1, 1, z);
                    // |Δz| / |Δρ| to the lasers above and below: ~0 on flat ground, large on
                    // walls, curbs and vehicles; 5 cm floor keeps it finite.
                    let slope = |dr: isize| match v.neighbour(r, c, dr, 0) {
                        Some((rr, cc)) => ((zc - z(rr, cc)).abs()
                            / ((rho(r, c) - rho(rr, cc)).abs() + 0.05))
                            .ln_1p(),
                        None => 0.0,
                    };
                    values.extend_from_slice(&[
                        x,
                        y,
                        y.abs(),
                        zc,
                        zc * zc,
                        rho(r, c).max(1e-3).ln(),
                        d[0],
                        d[1],
                        d[2],
                        d[3],
                        max_abs,
                        z_std,
                        zc - col_min_z[c],
                        slope(-1),
                        slope(1),
                    ]);
                    // Hinges of the height above the column's lowest return and logs of the
                    // roughness: a linear model can then draw the narrow road band (asphalt
                    // just above the lowest return, curbs and sidewalks a little higher).
                    let above = zc - col_min_z[c];
                    values.extend_from_slice(&[
                        col_min_z[c],
                        (above - 0.05).max(0.0),
                        (above - 0.1).max(0.0),
                        (above - 0.2).max(0.0),
                        (above - 0.5).max(0.0),
                        (z_std + 0.005).ln(),
                        (max_abs + 0.005).ln(),
                    ]);
                    // Height above the lowest return within ±3° and the lasers above and below:
                    // a local ground reference where the column minimum (near the car) is far
                    // away or the terrain slopes; asphalt sits at it, curbs and sidewalks above.
                    let local = zc - lo31[r * cols + c];
                    values.extend_from_slice(&[
                        local,
                        (local - 0.05).max(0.0),
                        (local - 0.1).max(0.0),
                    ]);
                }
                FeatureSet::Spherical => {
                    let az = v.at(r, c, AZIMUTH).to_radians();
                    let el = v.at(r, c, ELEVATION).to_radians();
                    let range = v.at(r, c, RANGE);
                    let d = [
                        v.diff(r, c, -1, 0, lnr),
                        v.diff(r, c, 1, 0, lnr),
                        v.diff(r, c, 0, -1, lnr),
                        v.diff(r, c, 0, 1, lnr),
                    ];
                    let max_abs = d.iter().fold(0.0f64, |m, x| m.max(x.abs()));
                    let (_, s, _, _) = v.window(r, c, 1, 1, lnr);
                    // Vertical offset r·sin(e) of this return and of a ring neighbour, over
                    // the range: the angle between the two returns seen from the lower one
                    // (≈ 0 on flat ground, large on walls and vehicles).
                    let vert = |rr: usize, cc: usize| vertp[rr * cols + cc];
                    let flat = |dr: isize| match v.neighbour(r, c, dr, 0) {
                        Some((rr, cc)) => ((vert(r, c) - vert(rr, cc))
                            / (range - v.at(rr, cc, RANGE)).abs().max(0.05))
                        .abs()
                        .ln_1p(),
                        None => 0.0,
                    };
                    let h = range * el.sin();
                    values.extend_from_slice(&[
                        lnr(r, c),
                        az.sin(),
                        az.cos(),
                        v.at(r, c, ELEVATION),
                        h,
                        h * h,
                        (range * el.cos()).max(1e-3).ln(),
                        d[0],
                        d[1],
                        d[2],
                        d[3],
                        max_abs,
                        s,
                        lnr(r, c) - col_max_lnr[c],
                        flat(-1),
                        flat(1),
                    ]);
                    let above = h - col_min_h[c];
                    values.extend_from_slice(&[
                        (above - 0.05).max(0.0),
                        (above - 0.1).max(0.0),
                        (above - 0.2).max(0.0),
                        (above - 0.5).max(0.0),
                        (s + 1e-4).ln(),
                        (max_abs + 1e-4).ln(),
                    ]);
                    let local = h - lo31[r * cols + c];
                    values.extend_from_slice(&[
                        local,
                        (local - 0.05).max(0.0),
                        (local - 0.1).max(0.0),
                    ]);
                }
                FeatureSet::Intensity => {
                    let i = inten(r, c);
                    let e = v.at(r, c, ELEVATION);
                    let (m3, s3, lo3, hi3) = v.window(r, c, 1, 1, inten);
                    let (m9, _, _, _) = v.window(r, c, 0, 4, inten);
                    // Lane markings are bright spots on dark asphalt: the darkest return of a
                    // wider window still says "asphalt" on a marking.
                    let (m39, _, lo39, _) = v.window(r, c, 1, 4, inten);
                    let li = i.max(0.0).ln_1p();
                    let llo39 = lo39.max(0.0).ln_1p();
                    let bright_on_dark = (li - 16f64.ln()).max(0.0) * (7f64.ln() - llo39).max(0.0);
                    values.extend_from_slice(&[
                        i,
                        li,
                        e,
                        e * e,
                        e * e * e,
                        v.diff(r, c, -1, 0, inten),
                        v.diff(r, c, 1, 0, inten),
                        v.diff(r, c, 0, -1, inten),
                        v.diff(r, c, 0, 1, inten),
                        m3,
                        s3,
                        m9,
                        lo3,
                        hi3,
                        lo39,
                        llo39,
                        m39,
                        m39.max(0.0).ln_1p(),
                        // Log contrast to the darkest neighbour: high on a marking (bright on
                        // dark), ~0 inside a uniformly bright wall or vegetation.
                        li - lo3.max(0.0).ln_1p(),
                        li - llo39,
                        (i - 10.0).max(0.0),
                        (i - 20.0).max(0.0),
                        // Interactions: what an intensity means depends on the laser (the
                        // elevation sets range and incidence on the ground) and on the dark
                        // neighbourhood.
                        li * e,
                        (li - llo39) * e,
                        llo39 * e,
                        li * llo39,
                        // Paint: a bright return (> 15) whose 3×9 neighbourhood reaches asphalt
                        // darkness (< 6), seen by a laser below the horizon.
                        bright_on_dark,
                        bright_on_dark * (-e).max(0.0) / 10.0,
                    ]);
                    // Stripe: darker on both sides along the ring (a marking on asphalt), unlike
                    // an edge (curb or sidewalk next to asphalt) that is dark on one side only.
                    // The brighter of the two sides' minima, capped by the centre; a side
                    // without valid returns counts as the centre.
                    let side = |sign: isize| {
                        (1..=4isize)
                            .filter_map(|k| v.neighbour(r, c, 0, sign * k))
                            .map(|(rr, cc)| inten(rr, cc))
                            .fold(i, f64::min)
                    };
                    let two_sided = side(-1).max(side(1)).min(i);
                    let lts = two_sided.max(0.0).ln_1p();
                    values.extend_from_slice(&[lts, li - lts, (li - lts) * e]);
                }
            }
        }
        each(&pixels, &values)
    };
    use rayon::prelude::*;
    Ok((0..rows).into_par_iter().map(row).collect())
}

#[cfg(test)]
/// The features as first written, straight from their definitions (every window read
/// pixel by pixel): the oracle the faster [`compute`] must match bit for bit.
fn compute_reference(
    set: FeatureSet,
    image: &[f32],
    rows: usize,
    cols: usize,
    channels: usize,
) -> Result<PixelFeatures, FeatureError> {
    if channels < MIN_CHANNELS {
        return Err(FeatureError::Channels {
            expected: MIN_CHANNELS,
            found: channels,
        });
    }
    let expected = rows * cols * channels;
    if image.len() != expected {
        return Err(FeatureError::Size {
            rows,
            cols,
            channels,
            expected,
            found: image.len(),
        });
    }
    let v = View {
        image,
        rows,
        cols,
        channels,
    };
    let dim = set.dim();
    let mut pixels = Vec::new();
    let mut values = Vec::new();
    // Per-column extremes: the lowest return of a column is usually the ground next to the car,
    // the farthest one bounds how far the ground is seen along that azimuth.
    let mut col_min_z = vec![f64::INFINITY; cols];
    let mut col_max_lnr = vec![f64::NEG_INFINITY; cols];
    // The same lowest point from the spherical channels: r·sin(elevation).
    let mut col_min_h = vec![f64::INFINITY; cols];
    for r in 0..rows {
        for c in 0..cols {
            if v.valid(r, c) {
                col_min_z[c] = col_min_z[c].min(v.at(r, c, Z));
                col_max_lnr[c] = col_max_lnr[c].max(v.at(r, c, RANGE).max(1e-3).ln());
                col_min_h[c] =
                    col_min_h[c].min(v.at(r, c, RANGE) * v.at(r, c, ELEVATION).to_radians().sin());
            }
        }
    }
    let z = |r: usize, c: usize| v.at(r, c, Z);
    let rho = |r: usize, c: usize| v.at(r, c, X).hypot(v.at(r, c, Y));
    let lnr = |r: usize, c: usize| v.at(r, c, RANGE).max(1e-3).ln();
    let inten = |r: usize, c: usize| v.at(r, c, INTENSITY);
    for r in 0..rows {
        for c in 0..cols {
            if !v.valid(r, c) {
                continue;
            }
            pixels.push(r * cols + c);
            match set {
                FeatureSet::Cartesian => {
                    let (x, y, zc) = (v.at(r, c, X), v.at(r, c, Y), z(r, c));
                    let d = [
                        v.diff(r, c, -1, 0, z),
                        v.diff(r, c, 1, 0, z),
                        v.diff(r, c, 0, -1, z),
                        v.diff(r, c, 0, 1, z),
                    ];
                    let max_abs = d.iter().fold(0.0f64, |m, x| m.max(x.abs()));
                    let (_, z_std, _, _) = v.window(r, c, 1, 1, z);
                    // |Δz| / |Δρ| to the lasers above and below: ~0 on flat ground, large on
                    // walls, curbs and vehicles; 5 cm floor keeps it finite.
                    let slope = |dr: isize| match v.neighbour(r, c, dr, 0) {
                        Some((rr, cc)) => ((zc - z(rr, cc)).abs()
                            / ((rho(r, c) - rho(rr, cc)).abs() + 0.05))
                            .ln_1p(),
                        None => 0.0,
                    };
                    values.extend_from_slice(&[
                        x,
                        y,
                        y.abs(),
                        zc,
                        zc * zc,
                        rho(r, c).max(1e-3).ln(),
                        d[0],
                        d[1],
                        d[2],
                        d[3],
                        max_abs,
                        z_std,
                        zc - col_min_z[c],
                        slope(-1),
                        slope(1),
                    ]);
                    // Hinges of the height above the column's lowest return and logs of the
                    // roughness: a linear model can then draw the narrow road band (asphalt
                    // just above the lowest return, curbs and sidewalks a little higher).
                    let above = zc - col_min_z[c];
                    values.extend_from_slice(&[
                        col_min_z[c],
                        (above - 0.05).max(0.0),
                        (above - 0.1).max(0.0),
                        (above - 0.2).max(0.0),
                        (above - 0.5).max(0.0),
                        (z_std + 0.005).ln(),
                        (max_abs + 0.005).ln(),
                    ]);
                    // Height above the lowest return within ±3° and the lasers above and below:
                    // a local ground reference where the column minimum (near the car) is far
                    // away or the terrain slopes; asphalt sits at it, curbs and sidewalks above.
                    let (_, _, lo, _) = v.window(r, c, 1, 15, z);
                    let local = zc - lo;
                    values.extend_from_slice(&[
                        local,
                        (local - 0.05).max(0.0),
                        (local - 0.1).max(0.0),
                    ]);
                }
                FeatureSet::Spherical => {
                    let az = v.at(r, c, AZIMUTH).to_radians();
                    let el = v.at(r, c, ELEVATION).to_radians();
                    let range = v.at(r, c, RANGE);
                    let d = [
                        v.diff(r, c, -1, 0, lnr),
                        v.diff(r, c, 1, 0, lnr),
                        v.diff(r, c, 0, -1, lnr),
                        v.diff(r, c, 0, 1, lnr),
                    ];
                    let max_abs = d.iter().fold(0.0f64, |m, x| m.max(x.abs()));
                    let (_, s, _, _) = v.window(r, c, 1, 1, lnr);
                    // Vertical offset r·sin(e) of this return and of a ring neighbour, over
                    // the range: the angle between the two returns seen from the lower one
                    // (≈ 0 on flat ground, large on walls and vehicles).
                    let vert = |rr: usize, cc: usize| {
                        v.at(rr, cc, RANGE) * v.at(rr, cc, ELEVATION).to_radians().sin()
                    };
                    let flat = |dr: isize| match v.neighbour(r, c, dr, 0) {
                        Some((rr, cc)) => ((vert(r, c) - vert(rr, cc))
                            / (range - v.at(rr, cc, RANGE)).abs().max(0.05))
                        .abs()
                        .ln_1p(),
                        None => 0.0,
                    };
                    let h = range * el.sin();
                    values.extend_from_slice(&[
                        lnr(r, c),
                        az.sin(),
                        az.cos(),
                        v.at(r, c, ELEVATION),
                        h,
                        h * h,
                        (range * el.cos()).max(1e-3).ln(),
                        d[0],
                        d[1],
                        d[2],
                        d[3],
                        max_abs,
                        s,
                        lnr(r, c) - col_max_lnr[c],
                        flat(-1),
                        flat(1),
                    ]);
                    let above = h - col_min_h[c];
                    values.extend_from_slice(&[
                        (above - 0.05).max(0.0),
                        (above - 0.1).max(0.0),
                        (above - 0.2).max(0.0),
                        (above - 0.5).max(0.0),
                        (s + 1e-4).ln(),
                        (max_abs + 1e-4).ln(),
                    ]);
                    let (_, _, lo, _) = v.window(r, c, 1, 15, vert);
                    let local = h - lo;
                    values.extend_from_slice(&[
                        local,
                        (local - 0.05).max(0.0),
                        (local - 0.1).max(0.0),
                    ]);
                }
                FeatureSet::Intensity => {
                    let i = inten(r, c);
                    let e = v.at(r, c, ELEVATION);
                    let (m3, s3, lo3, hi3) = v.window(r, c, 1, 1, inten);
                    let (m9, _, _, _) = v.window(r, c, 0, 4, inten);
                    // Lane markings are bright spots on dark asphalt: the darkest return of a
                    // wider window still says "asphalt" on a marking.
                    let (m39, _, lo39, _) = v.window(r, c, 1, 4, inten);
                    let li = i.max(0.0).ln_1p();
                    let llo39 = lo39.max(0.0).ln_1p();
                    let bright_on_dark = (li - 16f64.ln()).max(0.0) * (7f64.ln() - llo39).max(0.0);
                    values.extend_from_slice(&[
                        i,
                        i.max(0.0).ln_1p(),
                        e,
                        e * e,
                        e * e * e,
                        v.diff(r, c, -1, 0, inten),
                        v.diff(r, c, 1, 0, inten),
                        v.diff(r, c, 0, -1, inten),
                        v.diff(r, c, 0, 1, inten),
                        m3,
                        s3,
                        m9,
                        lo3,
                        hi3,
                        lo39,
                        lo39.max(0.0).ln_1p(),
                        m39,
                        m39.max(0.0).ln_1p(),
                        // Log contrast to the darkest neighbour: high on a marking (bright on
                        // dark), ~0 inside a uniformly bright wall or vegetation.
                        i.max(0.0).ln_1p() - lo3.max(0.0).ln_1p(),
                        i.max(0.0).ln_1p() - lo39.max(0.0).ln_1p(),
                        (i - 10.0).max(0.0),
                        (i - 20.0).max(0.0),
                        // Interactions: what an intensity means depends on the laser (the
                        // elevation sets range and incidence on the ground) and on the dark
                        // neighbourhood.
                        li * e,
                        (li - llo39) * e,
                        llo39 * e,
                        li * llo39,
                        // Paint: a bright return (> 15) whose 3×9 neighbourhood reaches asphalt
                        // darkness (< 6), seen by a laser below the horizon.
                        bright_on_dark,
                        bright_on_dark * (-e).max(0.0) / 10.0,
                    ]);
                    // Stripe: darker on both sides along the ring (a marking on asphalt), unlike
                    // an edge (curb or sidewalk next to asphalt) that is dark on one side only.
                    // The brighter of the two sides' minima, capped by the centre; a side
                    // without valid returns counts as the centre.
                    let side = |sign: isize| {
                        (1..=4isize)
                            .filter_map(|k| v.neighbour(r, c, 0, sign * k))
                            .map(|(rr, cc)| inten(rr, cc))
                            .fold(i, f64::min)
                    };
                    let two_sided = side(-1).max(side(1)).min(i);
                    let lts = two_sided.max(0.0).ln_1p();
                    values.extend_from_slice(&[lts, li - lts, (li - lts) * e]);
                }
            }
        }
    }
    debug_assert_eq!(values.len(), pixels.len() * dim);
    Ok(PixelFeatures {
        dim,
        pixels,
        values,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 3×4 image: a flat plane z = −1.8 except one raised pixel; pixel (0, 3) invalid.
    fn image() -> (Vec<f32>, usize, usize, usize) {
        let (rows, cols, ch) = (3, 4, 9);
        let mut img = vec![0f32; rows * cols * ch];
        for r in 0..rows {
            for c in 0..cols {
                let p = &mut img[(r * cols + c) * ch..][..ch];
                let x = 10.0 + 2.0 * (rows - r) as f32;
                let y = c as f32;
                let z = if (r, c) == (1, 1) { -1.5 } else { -1.8 };
                p[..7].copy_from_slice(&[x, y, z, 10.0 + c as f32, x.hypot(y), 0.0, -10.0]);
                p[VALID] = if (r, c) == (0, 3) { 0.0 } else { 1.0 };
            }
        }
        (img, rows, cols, ch)
    }

    #[test]
    fn features_follow_their_definitions_and_skip_invalid_pixels() {
        let (img, rows, cols, ch) = image();
        for set in FeatureSet::ALL {
            let f = compute(set, &img, rows, cols, ch).unwrap();
            assert_eq!(f.pixels.len(), 11, "{set:?}");
            assert!(!f.pixels.contains(&3));
            assert_eq!(f.values.len(), 11 * set.dim());
            assert!(f.values.iter().all(|v| v.is_finite()));
        }
        let f = compute(FeatureSet::Cartesian, &img, rows, cols, ch).unwrap();
        let row = |pix: usize| {
            let i = f.pixels.iter().position(|&p| p == pix).unwrap();
            &f.values[i * f.dim..][..f.dim]
        };
        let n = |name: &str| CARTESIAN.iter().position(|&s| s == name).unwrap();
        // Raised pixel (1, 1) = index 5: 0.3 m above all its neighbours.
        let p = row(5);
        for k in [
            "dz_up_m",
            "dz_down_m",
            "dz_left_m",
            "dz_right_m",
            "max_abs_dz_m",
        ] {
            assert!((p[n(k)] - 0.3).abs() < 1e-6, "{k}: {}", p[n(k)]);
        }
        assert!((p[n("z_above_column_min_m")] - 0.3).abs() < 1e-6);
        // (0, 2) = index 2: right neighbour (0, 3) is invalid → 0; above is off the image → 0.
        let p = row(2);
        assert_eq!(p[n("dz_right_m")], 0.0);
        assert_eq!(p[n("dz_up_m")], 0.0);
        // Column wrap: (2, 0)'s left neighbour is (2, 3), same z → 0; its 3×3 holds (1, 1).
        let p = row(8);
        assert_eq!(p[n("dz_left_m")], 0.0);
        assert!(p[n("z_std_3x3_m")] > 0.05);
        let fi = compute(FeatureSet::Intensity, &img, rows, cols, ch).unwrap();
        // (1, 1): intensity 11, left 10, right 12.
        let i = fi.pixels.iter().position(|&p| p == 5).unwrap();
        let p = &fi.values[i * fi.dim..][..fi.dim];
        assert_eq!((p[0], p[7], p[8], p[9]), (11.0, 1.0, -1.0, 11.0));
    }

    /// A 32×1800 image like a VLP-32C scan over a flat road with boxes and walls, a tenth of
    /// its pixels invalid, values from a fixed pseudo-random sequence.
    fn scan_like(rows: usize, cols: usize) -> Vec<f32> {
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut rnd = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let ch = 9;
        let mut img = vec![0f32; rows * cols * ch];
        for r in 0..rows {
            let el = -25.0 + 40.0 * r as f64 / rows.max(2) as f64;
            for c in 0..cols {
                let az = 360.0 * c as f64 / cols as f64;
                let base = if el < -1.0 {
                    1.9 / (-el).to_radians().sin()
                } else {
                    45.0
                };
                let range = (base * (0.7 + 0.6 * rnd())).min(120.0);
                let (e, a) = (el.to_radians(), az.to_radians());
                let p = &mut img[(r * cols + c) * ch..][..ch];
                p[..8].copy_from_slice(&[
                    (range * e.cos() * a.cos()) as f32,
                    (range * e.cos() * a.sin()) as f32,
                    (range * e.sin()) as f32,
                    (rnd() * 60.0) as f32,
                    range as f32,
                    az as f32,
                    el as f32,
                    if rnd() < 0.1 { 0.0 } else { 1.0 },
                ]);
            }
        }
        img
    }

    #[test]
    fn features_equal_the_pixel_by_pixel_definitions_bit_for_bit() {
        // Full width, and narrow images whose 31-column windows wrap onto themselves.
        for (rows, cols) in [(32, 1800), (3, 20), (2, 7), (1, 1)] {
            let img = scan_like(rows, cols);
            for set in FeatureSet::ALL {
                let fast = compute(set, &img, rows, cols, 9).unwrap();
                let reference = compute_reference(set, &img, rows, cols, 9).unwrap();
                assert_eq!(fast.pixels, reference.pixels, "{set:?} {rows}×{cols}");
                let same = fast
                    .values
                    .iter()
                    .zip(&reference.values)
                    .all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(same, "{set:?} {rows}×{cols}: values differ");
            }
        }
        let (img, rows, cols, ch) = image();
        for set in FeatureSet::ALL {
            assert_eq!(
                compute(set, &img, rows, cols, ch).unwrap(),
                compute_reference(set, &img, rows, cols, ch).unwrap()
            );
        }
    }

    #[test]
    fn bad_shapes_are_errors() {
        let (img, rows, cols, ch) = image();
        assert!(matches!(
            compute(FeatureSet::Spherical, &img, rows, cols, 8),
            Err(FeatureError::Channels { .. })
        ));
        assert!(matches!(
            compute(FeatureSet::Spherical, &img[1..], rows, cols, ch),
            Err(FeatureError::Size { .. })
        ));
    }
}
