//! Bird's-eye PNG of a labelled scan (`previews/NAME_bev.png`): the scan's map-derived
//! ground-truth grid seen from above (road, not road, do-not-care hatched), the road edges of
//! the grid, every point inside it coloured by P(road) (ground points; obstacles red, ignored
//! points magenta), the vehicle and its heading at the centre, and a legend panel with the
//! P(road) colour bar and a 10 m scale bar. Forward is up, left is left.

use std::io::Write;
use std::path::Path;

use image::{Rgb, RgbImage};

use super::labelled::LabelledScan;
use super::preview::{viridis, IGNORE_RGB};
use super::{write_atomic_with, Durability};
use crate::grid::GridSpec;
use crate::map::Class;

/// Pixels per grid cell.
pub const SCALE: u32 = 2;
/// Width of the legend panel, pixels.
pub const LEGEND_W: u32 = 170;

pub const ROAD_RGB: [u8; 3] = [96, 96, 96];
pub const NOT_ROAD_RGB: [u8; 3] = [28, 28, 32];
pub const DONT_CARE_RGB: [u8; 3] = [70, 40, 80];
pub const EDGE_RGB: [u8; 3] = [200, 200, 200];
pub const OBSTACLE_RGB: [u8; 3] = [235, 80, 60];
pub const VEHICLE_RGB: [u8; 3] = [255, 255, 255];

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BirdseyeError {
    #[error("grid of {cells} cells for a {rows} × {cols} spec")]
    Grid {
        cells: usize,
        rows: usize,
        cols: usize,
    },
    #[error("{path}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

/// Pixel (x, y) of a sensor-frame point, or None outside the grid.
fn pixel_of(spec: &GridSpec, x_m: f32, y_m: f32) -> Option<(u32, u32)> {
    let res = spec.resolution_m as f32;
    let half_l = 0.5 * spec.rows as f32 * res;
    let half_w = 0.5 * spec.cols as f32 * res;
    let row = (half_l - x_m) / res;
    let col = (half_w - y_m) / res;
    let inside = row >= 0.0 && col >= 0.0 && row < spec.rows as f32 && col < spec.cols as f32;
    inside.then_some(((col * SCALE as f32) as u32, (row * SCALE as f32) as u32))
}

/// Render: `cells` is the scan's ground-truth grid (`grid::ground_truth_map`, row 0 forward).
pub fn render_birdseye(
    spec: &GridSpec,
    cells: &[u8],
    scan: &LabelledScan,
) -> Result<RgbImage, BirdseyeError> {
    if cells.len() != spec.rows * spec.cols {
        return Err(BirdseyeError::Grid {
            cells: cells.len(),
            rows: spec.rows,
            cols: spec.cols,
        });
    }
    let (gw, gh) = (spec.cols as u32 * SCALE, spec.rows as u32 * SCALE);
    let mut img = RgbImage::from_pixel(gw + LEGEND_W, gh.max(260), Rgb([16, 16, 16]));
    let class = |r: usize, c: usize| cells[r * spec.cols + c];
    let (road, dont_care) = (Class::Road as u8, Class::DontCare as u8);
    for r in 0..spec.rows {
        for c in 0..spec.cols {
            let k = class(r, c);
            // A road cell with a non-road 4-neighbour lies on the road edge.
            let edge = k == road
                && [(0i64, 1i64), (0, -1), (1, 0), (-1, 0)]
                    .iter()
                    .any(|&(dr, dc)| {
                        let (rr, cc) = (r as i64 + dr, c as i64 + dc);
                        rr >= 0
                            && cc >= 0
                            && (rr as usize) < spec.rows
                            && (cc as usize) < spec.cols
                            && class(rr as usize, cc as usize) != road
                    });
            for dy in 0..SCALE {
                for dx in 0..SCALE {
                    let (px, py) = (c as u32 * SCALE + dx, r as u32 * SCALE + dy);
                    let rgb = if edge {
                        EDGE_RGB
                    } else if k == road {
                        ROAD_RGB
                    } else if k == dont_care {
                        // Hatched: diagonal stripes every 6 px.
                        if (px + py) % 6 < 2 {
                            [150, 80, 170]
                        } else {
                            DONT_CARE_RGB
                        }
                    } else {
                        NOT_ROAD_RGB
                    };
                    img.put_pixel(px, py, Rgb(rgb));
                }
            }
        }
    }
    // Grid outline.
    for x in 0..gw {
        img.put_pixel(x, 0, Rgb(EDGE_RGB));
        img.put_pixel(x, gh - 1, Rgb(EDGE_RGB));
    }
    for y in 0..gh {
        img.put_pixel(0, y, Rgb(EDGE_RGB));
        img.put_pixel(gw - 1, y, Rgb(EDGE_RGB));
    }
    // Points: obstacles first, ground over them.
    for pass in [false, true] {
        for p in scan.points.iter().filter(|p| p.ground == pass) {
            let Some((px, py)) = pixel_of(spec, p.x_m, p.y_m) else {
                continue;
            };
            let rgb = if p.ignore {
                IGNORE_RGB
            } else if p.ground {
                viridis(p.p_road)
            } else {
                OBSTACLE_RGB
            };
            for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                if px + dx < gw && py + dy < gh {
                    img.put_pixel(px + dx, py + dy, Rgb(rgb));
                }
            }
        }
    }
    draw_vehicle(&mut img, spec);
    draw_legend(&mut img, spec, gw, &scan.name);
    Ok(img)
}

/// A 4.5 m × 1.8 m outline centred on the sensor, with a heading arrow.
fn draw_vehicle(img: &mut RgbImage, spec: &GridSpec) {
    let (len_m, wid_m) = (4.5f32, 1.8f32);
    let corners = [
        (0.5 * len_m, 0.5 * wid_m),
        (0.5 * len_m, -0.5 * wid_m),
        (-0.5 * len_m, -0.5 * wid_m),
        (-0.5 * len_m, 0.5 * wid_m),
    ];
    let px: Vec<(f32, f32)> = corners
        .iter()
        .filter_map(|&(x, y)| pixel_of(spec, x, y).map(|(a, b)| (a as f32, b as f32)))
        .collect();
    if px.len() != 4 {
        return;
    }
    for k in 0..4 {
        line(img, px[k], px[(k + 1) % 4], VEHICLE_RGB);
    }
    if let (Some(a), Some(b)) = (pixel_of(spec, 0.0, 0.0), pixel_of(spec, 6.0, 0.0)) {
        let (a, b) = ((a.0 as f32, a.1 as f32), (b.0 as f32, b.1 as f32));
        line(img, a, b, VEHICLE_RGB);
        line(img, b, (b.0 - 4.0, b.1 + 6.0), VEHICLE_RGB);
        line(img, b, (b.0 + 4.0, b.1 + 6.0), VEHICLE_RGB);
    }
}

fn line(img: &mut RgbImage, a: (f32, f32), b: (f32, f32), rgb: [u8; 3]) {
    let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
    for i in 0..=n {
        let t = i as f32 / n as f32;
        let (x, y) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
        if x >= 0.0 && y >= 0.0 && (x as u32) < img.width() && (y as u32) < img.height() {
            img.put_pixel(x as u32, y as u32, Rgb(rgb));
        }
    }
}

/// Colour bar, class swatches, scale bar and the scan name, right of the grid.
fn draw_legend(img: &mut RgbImage, spec: &GridSpec, x0: u32, name: &str) {
    use plotters::prelude::*;
    crate::evidential::metrics::register_font();
    let (w, h) = (img.width(), img.height());
    // Plotters draws into an RGB buffer the size of the whole image.
    let mut buf = img.as_raw().clone();
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        let text = |s: &str, x: u32, y: u32, size: u32| {
            let _ = root.draw(&Text::new(
                s.to_string(),
                (x as i32, y as i32),
                ("sans-serif", size).into_font().color(&WHITE),
            ));
        };
        let bx = x0 + 16;
        text(name, bx, 8, 13);
        // P(road) colour bar, 1 at the top.
        let (top, bar_h) = (40u32, 120u32);
        text("P(road), ground points", bx, top - 16, 12);
        for i in 0..bar_h {
            let p = 1.0 - i as f32 / (bar_h - 1) as f32;
            let [r, g, b] = viridis(p);
            let _ = root.draw(&Rectangle::new(
                [
                    (bx as i32, (top + i) as i32),
                    (bx as i32 + 18, (top + i) as i32 + 1),
                ],
                RGBColor(r, g, b).filled(),
            ));
        }
        for (p, label) in [(1.0f32, "1"), (0.5, "0.5"), (0.0, "0")] {
            let y = top + ((1.0 - p) * (bar_h - 1) as f32) as u32;
            text(label, bx + 24, y.saturating_sub(6), 12);
        }
        // Swatches.
        let swatches: [([u8; 3], &str); 6] = [
            (OBSTACLE_RGB, "obstacle point"),
            (IGNORE_RGB, "ignored point"),
            (ROAD_RGB, "road (map)"),
            (NOT_ROAD_RGB, "not road"),
            (DONT_CARE_RGB, "do-not-care"),
            (EDGE_RGB, "road edge"),
        ];
        for (k, ([r, g, b], label)) in swatches.iter().enumerate() {
            let y = top + bar_h + 14 + 18 * k as u32;
            let _ = root.draw(&Rectangle::new(
                [(bx as i32, y as i32), (bx as i32 + 12, y as i32 + 12)],
                RGBColor(*r, *g, *b).filled(),
            ));
            text(label, bx + 18, y, 12);
        }
        // Scale bar: 10 m.
        let y = top + bar_h + 14 + 18 * swatches.len() as u32 + 10;
        let len = (10.0 / spec.resolution_m * SCALE as f64) as i32;
        if y + 20 < h {
            let _ = root.draw(&Rectangle::new(
                [(bx as i32, y as i32), (bx as i32 + len, y as i32 + 3)],
                WHITE.filled(),
            ));
            text("10 m", bx, y + 6, 12);
        }
    }
    *img = RgbImage::from_raw(w, h, buf).unwrap_or_else(|| img.clone());
}

/// Render and write atomically; returns (width, height) in pixels.
pub fn write_birdseye_with(
    path: &Path,
    spec: &GridSpec,
    cells: &[u8],
    scan: &LabelledScan,
    durability: Durability,
) -> Result<(u32, u32), BirdseyeError> {
    let img = render_birdseye(spec, cells, scan)?;
    let io = |source| BirdseyeError::Io {
        path: path.display().to_string(),
        source,
    };
    let png = super::preview::encode_png(&img, image::codecs::png::FilterType::Sub).map_err(io)?;
    write_atomic_with(path, durability, |w| w.write_all(&png)).map_err(io)?;
    Ok((img.width(), img.height()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::labelled::LabelledPoint;

    fn point(x: f32, y: f32, p: f32, ground: bool, ignore: bool) -> LabelledPoint {
        LabelledPoint {
            x_m: x,
            y_m: y,
            z_m: -1.9,
            intensity: 0,
            ring: 0,
            time_offset_s: 0.0,
            p_road: p,
            ground,
            ignore,
            p_map: [0.0; 3],
        }
    }

    #[test]
    fn points_and_classes_land_where_the_grid_puts_them() {
        let spec = GridSpec {
            rows: 400,
            cols: 250,
            resolution_m: 0.2,
        };
        // Left half road, right half not road, a do-not-care block far behind on the right.
        let mut cells = vec![Class::NotRoad as u8; spec.rows * spec.cols];
        for r in 0..spec.rows {
            for c in 0..spec.cols / 2 {
                cells[r * spec.cols + c] = Class::Road as u8;
            }
        }
        for r in 380..400 {
            for c in 200..250 {
                cells[r * spec.cols + c] = Class::DontCare as u8;
            }
        }
        let scan = LabelledScan {
            name: "t".into(),
            points: vec![
                point(30.0, 10.0, 1.0, true, false),   // ahead, left: road, P = 1
                point(30.0, -10.0, 0.0, false, false), // ahead, right: obstacle
                point(-30.0, 10.0, 0.3, true, true),   // behind, left: ignored
                point(100.0, 0.0, 1.0, true, false),   // outside the grid
            ],
            ..Default::default()
        };
        let img = render_birdseye(&spec, &cells, &scan).unwrap();
        assert_eq!(img.width(), 250 * SCALE + LEGEND_W);
        assert_eq!(img.height(), 400 * SCALE);
        // x = 30 → row (40 − 30)/0.2 = 50; y = 10 → col (25 − 10)/0.2 = 75.
        let at = |x: f32, y: f32| {
            let (px, py) = pixel_of(&spec, x, y).unwrap();
            img.get_pixel(px, py).0
        };
        assert_eq!(at(30.0, 10.0), viridis(1.0));
        assert_eq!(pixel_of(&spec, 30.0, 10.0), Some((75 * SCALE, 50 * SCALE)));
        assert_eq!(at(30.0, -10.0), OBSTACLE_RGB);
        assert_eq!(at(-30.0, 10.0), IGNORE_RGB);
        assert!(pixel_of(&spec, 100.0, 0.0).is_none());
        // Background: road at (20, 15), not road at (20, −15), do-not-care hatching behind.
        assert_eq!(at(20.0, 15.0), ROAD_RGB);
        assert_eq!(at(20.0, -15.0), NOT_ROAD_RGB);
        let (px, py) = pixel_of(&spec, -39.0, -20.0).unwrap();
        let dc: Vec<[u8; 3]> = (0..6).map(|k| img.get_pixel(px + k, py).0).collect();
        assert!(dc.contains(&DONT_CARE_RGB) && dc.iter().any(|c| *c != DONT_CARE_RGB));
        // The road edge runs along the middle column; the vehicle is drawn at the centre.
        assert_eq!(
            img.get_pixel((spec.cols as u32 / 2 - 1) * SCALE, 20).0,
            EDGE_RGB
        );
        let (cx, _) = pixel_of(&spec, 3.0, 0.0).unwrap();
        let (_, cy) = pixel_of(&spec, 3.0, 0.0).unwrap();
        assert_eq!(img.get_pixel(cx, cy).0, VEHICLE_RGB, "heading arrow");
        // A grid of the wrong size is an error, not a panic.
        assert!(render_birdseye(&spec, &cells[1..], &scan).is_err());
    }
}
