//! PNG preview of a labelled range image: five panels stacked top to bottom, each
//! `rows × row_scale` pixels tall and `cols` wide: range, intensity, P(road), ground, ignore;
//! each panel's channel name in a column on its left ([`LABEL_W`] pixels) and its colour bar
//! with its scale (or its flag's swatch) in a column on its right ([`LEGEND_W`] pixels).

use std::io::Write;
use std::path::Path;
use std::sync::{Arc, Mutex};

use image::{ImageEncoder, RgbImage};

use super::labelled::LabelledScan;
use super::{write_atomic_with, Durability};

/// Panels, top to bottom.
pub const PANELS: [&str; 5] = ["range_m", "intensity", "p_road", "ground", "ignore"];

/// Width of the channel-name column left of the panels, pixels.
pub const LABEL_W: usize = 80;
/// Width of the colour-bar column right of the panels, pixels.
pub const LEGEND_W: usize = 160;
/// Background of the two side columns (distinct from the panels' black "no point").
pub const SIDE_RGB: [u8; 3] = [40, 40, 40];

/// Viridis at 0, 0.25, 0.5, 0.75, 1 (matplotlib's table); P(road) is interpolated linearly.
pub const VIRIDIS: [[u8; 3]; 5] = [
    [68, 1, 84],
    [59, 82, 139],
    [33, 145, 140],
    [94, 201, 98],
    [253, 231, 37],
];

/// Colour of a cell without a point (valid = 0) in the range, intensity and P(road) panels.
pub const EMPTY_RGB: [u8; 3] = [0, 0, 0];
/// Colour of ignored cells in the P(road) panel, and of set flags in the ignore panel.
pub const IGNORE_RGB: [u8; 3] = [255, 0, 255];

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum PreviewError {
    #[error("scan {index} ({name}): no {channel:?} channel in {channels:?}")]
    MissingChannel {
        index: u64,
        name: String,
        channel: &'static str,
        channels: Vec<String>,
    },
    #[error("{0}")]
    Shape(String),
    #[error("scan {index}: preview of {width} × {height} pixels is too large")]
    TooLarge {
        index: u64,
        width: usize,
        height: usize,
    },
    #[error("{path}")]
    Io {
        path: String,
        source: std::io::Error,
    },
}

/// Knobs of the preview (from `[writers]`).
#[derive(Debug, Clone, Copy)]
pub struct PreviewOptions {
    /// Pixel rows per image row (vertical stretch for legibility).
    pub row_scale: u32,
    /// Range shown white, metres (grey = range / max, farther saturates).
    pub max_range_m: f32,
}

impl Default for PreviewOptions {
    fn default() -> Self {
        PreviewOptions {
            row_scale: 2,
            max_range_m: 80.0,
        }
    }
}

/// Viridis colour of `p` in [0, 1] (clamped; NaN → 0).
#[inline]
pub fn viridis(p: f32) -> [u8; 3] {
    // Most cells are off the ground (0) or well inside a road (1): the table's ends, exactly
    // what the interpolation below gives there.
    if p.is_nan() || p <= 0.0 {
        return VIRIDIS[0];
    }
    if p >= 1.0 {
        return VIRIDIS[4];
    }
    let x = p * 4.0;
    // x ≥ 0: truncation is floor, without floor's libm call.
    let i = (x as usize).min(3);
    let t = x - i as f32;
    let (a, b) = (VIRIDIS[i], VIRIDIS[i + 1]);
    let lerp = |k: usize| round_u8(a[k] as f32 + (b[k] as f32 - a[k] as f32) * t);
    [lerp(0), lerp(1), lerp(2)]
}

/// `x.round() as u8` for `x` in [0, 255], without the libm call `round` compiles to on
/// baseline x86-64 (a tenth of the preview's time): `x − trunc(x)` is exact below 2²³.
#[inline]
fn round_u8(x: f32) -> u8 {
    let i = x as u8;
    if x - i as f32 >= 0.5 {
        i + 1
    } else {
        i
    }
}

fn grey(v: f32) -> [u8; 3] {
    let g = round_u8(v.clamp(0.0, 1.0) * 255.0);
    [g, g, g]
}

/// Render the preview of `scan` (width cols, height 5 · rows · row_scale).
pub fn render_preview(scan: &LabelledScan, opt: PreviewOptions) -> Result<RgbImage, PreviewError> {
    if let Some(m) = scan.shape_error() {
        return Err(PreviewError::Shape(m));
    }
    let ch = |channel: &'static str| {
        scan.channel(channel)
            .ok_or_else(|| PreviewError::MissingChannel {
                index: scan.scan_index,
                name: scan.name.clone(),
                channel,
                channels: scan.channels.clone(),
            })
    };
    let (range, intensity, p_road) = (ch("range_m")?, ch("intensity")?, ch("p_road")?);
    let (ground, ignore, valid) = (ch("ground")?, ch("ignore")?, ch("valid")?);
    let scale = opt.row_scale.max(1) as usize;
    let panel_h = scan.rows * scale;
    let (width, height) = (scan.cols, PANELS.len() * panel_h);
    if width > u32::MAX as usize || height > u32::MAX as usize || width * height > 1 << 28 {
        return Err(PreviewError::TooLarge {
            index: scan.scan_index,
            width,
            height,
        });
    }
    let nc = scan.channels.len();
    let max_range = if opt.max_range_m > 0.0 {
        opt.max_range_m
    } else {
        80.0
    };
    // Pixels go straight into the raw buffer: each image row is drawn once per panel, then
    // copied to the `scale − 1` rows under it.
    let row_bytes = width * 3;
    let mut raw = vec![0u8; row_bytes * height];
    for r in 0..scan.rows {
        for c in 0..scan.cols {
            let cell = &scan.image[(r * scan.cols + c) * nc..][..nc];
            let is_valid = cell[valid] > 0.5;
            let is_ignored = cell[ignore] > 0.5;
            let colours = [
                if is_valid {
                    grey(cell[range] / max_range)
                } else {
                    EMPTY_RGB
                },
                if is_valid {
                    grey(cell[intensity] / 255.0)
                } else {
                    EMPTY_RGB
                },
                if is_ignored {
                    IGNORE_RGB
                } else if is_valid {
                    viridis(cell[p_road])
                } else {
                    EMPTY_RGB
                },
                if cell[ground] > 0.5 { [255; 3] } else { [0; 3] },
                if is_ignored { IGNORE_RGB } else { [0; 3] },
            ];
            for (k, rgb) in colours.into_iter().enumerate() {
                let at = (k * panel_h + r * scale) * row_bytes + c * 3;
                raw[at..at + 3].copy_from_slice(&rgb);
            }
        }
        for k in 0..PANELS.len() {
            let first = (k * panel_h + r * scale) * row_bytes;
            for dy in 1..scale {
                raw.copy_within(first..first + row_bytes, first + dy * row_bytes);
            }
        }
    }
    // Panels between the name column and the legend column.
    let full_w = LABEL_W + width + LEGEND_W;
    let mut out = vec![0u8; full_w * 3 * height];
    let (left, right) = side_columns(panel_h, opt);
    for y in 0..height {
        let o = y * full_w * 3;
        out[o..o + LABEL_W * 3].copy_from_slice(&left[y * LABEL_W * 3..][..LABEL_W * 3]);
        out[o + LABEL_W * 3..o + (LABEL_W + width) * 3]
            .copy_from_slice(&raw[y * row_bytes..][..row_bytes]);
        out[o + (LABEL_W + width) * 3..o + full_w * 3]
            .copy_from_slice(&right[y * LEGEND_W * 3..][..LEGEND_W * 3]);
    }
    RgbImage::from_raw(full_w as u32, height as u32, out).ok_or(PreviewError::TooLarge {
        index: scan.scan_index,
        width: full_w,
        height,
    })
}

/// The name and legend columns for this panel height and range scale, drawn once per process
/// and setting (every scan of a run shares them) instead of once per scan.
fn side_columns(panel_h: usize, opt: PreviewOptions) -> (Arc<Vec<u8>>, Arc<Vec<u8>>) {
    type Columns = (usize, u32, Arc<Vec<u8>>, Arc<Vec<u8>>);
    static LAST: Mutex<Option<Columns>> = Mutex::new(None);
    let key = (panel_h, opt.max_range_m.to_bits());
    let mut last = LAST.lock().unwrap_or_else(|p| p.into_inner());
    if let Some((h, r, left, right)) = last.as_ref() {
        if (*h, *r) == key {
            return (left.clone(), right.clone());
        }
    }
    let left = Arc::new(side_column(LABEL_W, panel_h, opt, true));
    let right = Arc::new(side_column(LEGEND_W, panel_h, opt, false));
    *last = Some((key.0, key.1, left.clone(), right.clone()));
    (left, right)
}

/// One side column (`w` × 5 panels of `panel_h` pixels): the channel names (`names`), or each
/// panel's colour bar with its scale.
fn side_column(w: usize, panel_h: usize, opt: PreviewOptions, names: bool) -> Vec<u8> {
    use plotters::prelude::*;
    crate::evidential::metrics::register_font();
    let h = PANELS.len() * panel_h;
    let mut buf: Vec<u8> = SIDE_RGB.repeat(w * h);
    let max_range = if opt.max_range_m > 0.0 {
        opt.max_range_m
    } else {
        80.0
    };
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w as u32, h as u32)).into_drawing_area();
        let font_px = (panel_h as u32).clamp(6, 13);
        let text = |s: &str, x: i32, y: i32| {
            let _ = root.draw(&Text::new(
                s.to_string(),
                (x, y),
                ("sans-serif", font_px).into_font().color(&WHITE),
            ));
        };
        let rect = |x0: i32, y0: i32, x1: i32, y1: i32, rgb: [u8; 3]| {
            let _ = root.draw(&Rectangle::new(
                [(x0, y0), (x1, y1)],
                RGBColor(rgb[0], rgb[1], rgb[2]).filled(),
            ));
        };
        for (k, name) in PANELS.iter().enumerate() {
            let top = (k * panel_h) as i32;
            if names {
                text(name, 6, top + (panel_h as i32 - font_px as i32) / 2);
                continue;
            }
            // A horizontal bar 0 → max with its ends (and middle) labelled, or a swatch.
            let (bx, bw, bh) = (6i32, 84i32, (panel_h as i32 / 4).clamp(2, 10));
            let by = top + 3;
            let ty = by + bh + 2;
            let bar = |f: &dyn Fn(f32) -> [u8; 3]| {
                for i in 0..bw {
                    rect(
                        bx + i,
                        by,
                        bx + i + 1,
                        by + bh,
                        f(i as f32 / (bw - 1) as f32),
                    );
                }
            };
            match k {
                0 => {
                    bar(&grey);
                    text("0", bx, ty);
                    text(&format!("{max_range:.0} m"), bx + bw - 28, ty);
                }
                1 => {
                    bar(&grey);
                    text("0", bx, ty);
                    text("255", bx + bw - 20, ty);
                }
                2 => {
                    bar(&viridis);
                    text("0", bx, ty);
                    text("0.5", bx + bw / 2 - 8, ty);
                    text("1", bx + bw - 6, ty);
                    rect(bx + bw + 10, by, bx + bw + 10 + bh, by + bh, IGNORE_RGB);
                    text("ignored", bx + bw + 14 + bh, by.max(top));
                }
                3 => {
                    rect(bx, by, bx + bh, by + bh, [255; 3]);
                    text("ground", bx + bh + 4, by.max(top));
                }
                _ => {
                    rect(bx, by, bx + bh, by + bh, IGNORE_RGB);
                    text("ignored", bx + bh + 4, by.max(top));
                }
            }
        }
    }
    buf
}

/// Render and write the preview PNG atomically; returns (width, height).
pub fn write_preview(
    path: &Path,
    scan: &LabelledScan,
    opt: PreviewOptions,
) -> Result<(u32, u32), PreviewError> {
    write_preview_with(path, scan, opt, Durability::Fsync)
}

/// [`write_preview`] with the given durability.
pub fn write_preview_with(
    path: &Path,
    scan: &LabelledScan,
    opt: PreviewOptions,
    durability: Durability,
) -> Result<(u32, u32), PreviewError> {
    let img = render_preview(scan, opt)?;
    let io = |source| PreviewError::Io {
        path: path.display().to_string(),
        source,
    };
    // Paeth with the fast deflater: the doubled rows predict exactly from the row above, which
    // Sub cannot use (about half the bytes, and less deflate work).
    let png = encode_png(&img, image::codecs::png::FilterType::Paeth).map_err(io)?;
    write_atomic_with(path, durability, |w| w.write_all(&png)).map_err(io)?;
    Ok((img.width(), img.height()))
}

/// An RGB image as PNG bytes, with the fast deflater and `filter`.
pub(crate) fn encode_png(
    img: &RgbImage,
    filter: image::codecs::png::FilterType,
) -> std::io::Result<Vec<u8>> {
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new_with_quality(
        &mut png,
        image::codecs::png::CompressionType::Fast,
        filter,
    )
    .write_image(
        img.as_raw(),
        img.width(),
        img.height(),
        image::ExtendedColorType::Rgb8,
    )
    .map_err(|e| std::io::Error::other(e.to_string()))?;
    Ok(png)
}

#[cfg(test)]
mod tests {
    use super::round_u8;

    #[test]
    fn round_u8_is_round_half_away_from_zero() {
        // Every step of 1/1024 and the f32 neighbours of every half-integer, where a
        // truncate-and-compare rounding could go wrong.
        let mut xs: Vec<f32> = (0..=255 * 1024).map(|k| k as f32 / 1024.0).collect();
        for k in 0..255 {
            let h = k as f32 + 0.5;
            xs.extend([
                h,
                f32::from_bits(h.to_bits() - 1),
                f32::from_bits(h.to_bits() + 1),
            ]);
        }
        for x in xs {
            assert_eq!(round_u8(x), x.round() as u8, "x = {x:e}");
        }
    }
}
