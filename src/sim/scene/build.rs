//! Building a scene from a town: ground raster, curbs, map flags, objects.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::{Ground, Material, Prim, Scene, Shape};
use crate::sim::town::{Town, P2};

/// Rasterise a town into a height field and place its static primitives.
/// `pedestrians`: people standing on the sidewalks.
pub fn build_scene(town: &Town, cell_m: f64, pedestrians: u32, rng: &mut ChaCha8Rng) -> Scene {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for l in &town.lanelets {
        for p in l.left.iter().chain(&l.right) {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
    }
    let margin = 45.0;
    let (x0, y0) = (lo[0] - margin, lo[1] - margin);
    let nx = ((hi[0] - lo[0] + 2.0 * margin) / cell_m).ceil() as usize;
    let ny = ((hi[1] - lo[1] + 2.0 * margin) / cell_m).ceil() as usize;
    let mut g = Ground::flat(x0, y0, cell_m, nx, ny, 0.0);
    g.mapped.iter_mut().for_each(|m| *m = 0);
    let centre = |ix: usize, iy: usize| {
        [
            x0 + (ix as f64 + 0.5) * cell_m,
            y0 + (iy as f64 + 0.5) * cell_m,
        ]
    };
    let span = |a: f64, b: f64, o: f64, n: usize| {
        let i0 = (((a.min(b) - o) / cell_m).floor().max(0.0) as usize).min(n);
        let i1 = (((a.max(b) - o) / cell_m).ceil().max(0.0) as usize).min(n);
        i0..i1
    };
    // Mapped road: every lanelet quad.
    for l in &town.lanelets {
        for k in 0..l.left.len().min(l.right.len()).saturating_sub(1) {
            let q = [l.left[k], l.left[k + 1], l.right[k + 1], l.right[k]];
            let (qx0, qx1) = (
                q.iter().map(|p| p[0]).fold(f64::INFINITY, f64::min),
                q.iter().map(|p| p[0]).fold(f64::NEG_INFINITY, f64::max),
            );
            let (qy0, qy1) = (
                q.iter().map(|p| p[1]).fold(f64::INFINITY, f64::min),
                q.iter().map(|p| p[1]).fold(f64::NEG_INFINITY, f64::max),
            );
            for iy in span(qy0, qy1, y0, ny) {
                for ix in span(qx0, qx1, x0, nx) {
                    if point_in_poly(centre(ix, iy), &q) {
                        g.mapped[iy * nx + ix] = 1;
                    }
                }
            }
        }
    }
    let mut surface: Vec<bool> = g.mapped.iter().map(|&m| m != 0).collect();
    for r in &town.parking {
        for iy in span(r[0][1], r[1][1], y0, ny) {
            for ix in span(r[0][0], r[1][0], x0, nx) {
                surface[iy * nx + ix] = true;
            }
        }
    }
    // Lane paint: solid right bounds, dashed (3 m on, 3 m off) left bounds.
    for l in &town.lanelets {
        for (line, dashed) in [(&l.right, false), (&l.left, true)] {
            let mut s = 0.0;
            for seg in line.windows(2) {
                let len =
                    ((seg[1][0] - seg[0][0]).powi(2) + (seg[1][1] - seg[0][1]).powi(2)).sqrt();
                let on = !dashed || (s % 6.0) < 3.0;
                s += len;
                if !on {
                    continue;
                }
                for iy in span(seg[0][1] - 0.2, seg[1][1] + 0.2, y0, ny) {
                    for ix in span(seg[0][0] - 0.2, seg[1][0] + 0.2, x0, nx) {
                        let c = iy * nx + ix;
                        if surface[c]
                            && seg_dist(centre(ix, iy), seg[0], seg[1]) < 0.5 * cell_m.max(0.15)
                        {
                            g.material[c] = Material::Paint as u8;
                        }
                    }
                }
            }
        }
    }
    let dist = chamfer(&surface, nx, ny, cell_m);
    let undulation_phase: f64 = rng.random_range(0.0..std::f64::consts::TAU);
    for iy in 0..ny {
        for ix in 0..nx {
            let c = iy * nx + ix;
            let p = centre(ix, iy);
            let mut h = 0.0;
            if !surface[c] {
                let d = dist[c];
                if d <= town.sidewalk_width_m {
                    h = town.curb_height_m;
                    g.material[c] = Material::Concrete as u8;
                } else {
                    // Grass verge: 4 % slope up to 8 m, then gentle undulation (±10 cm).
                    let e = (d - town.sidewalk_width_m).min(8.0);
                    h = town.curb_height_m
                        + 0.04 * e
                        + 0.1
                            * (e / 8.0)
                            * ((p[0] * 0.21 + undulation_phase).sin() * (p[1] * 0.17).cos());
                    g.material[c] = Material::Grass as u8;
                }
            }
            // Ramp on the top straight, fading in over 10 m across the road direction.
            let wy = ((p[1] - town.ramp_y_m) / 10.0).clamp(0.0, 1.0);
            let u = (p[0] - town.ramp_x0_m) / town.ramp_len_m;
            let ramp = if u <= 0.0 || u >= 3.0 {
                0.0
            } else if u < 1.0 {
                u
            } else if u < 2.0 {
                1.0
            } else {
                3.0 - u
            };
            h += town.ramp_height_m * ramp * wy * wy * (3.0 - 2.0 * wy);
            // Speed bump: 8 cm, 1.2 m long, cos² profile.
            let bx = p[0] - town.bump_x_m;
            if surface[c] && bx.abs() < 0.6 && p[1] > town.bump_y_m[0] && p[1] < town.bump_y_m[1] {
                h += 0.08 * (std::f64::consts::PI * bx / 1.2).cos().powi(2);
            }
            g.height_m[c] = h as f32;
        }
    }
    g.finish();
    let prims = place_objects(town, &g, &dist, pedestrians, rng);
    Scene::new(g, prims)
}

pub(super) fn point_in_poly(p: P2, q: &[P2]) -> bool {
    let mut inside = false;
    let n = q.len();
    for i in 0..n {
        let (a, b) = (q[i], q[(i + 1) % n]);
        if (a[1] > p[1]) != (b[1] > p[1])
            && p[0] < a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0])
        {
            inside = !inside;
        }
    }
    inside
}

pub(super) fn seg_dist(p: P2, a: P2, b: P2) -> f64 {
    let (vx, vy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = vx * vx + vy * vy;
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * vx + (p[1] - a[1]) * vy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    ((p[0] - a[0] - t * vx).powi(2) + (p[1] - a[1] - t * vy).powi(2)).sqrt()
}

/// Two-pass chamfer distance (m) from every cell to the nearest `src` cell.
pub(super) fn chamfer(src: &[bool], nx: usize, ny: usize, cell: f64) -> Vec<f64> {
    let (a, b) = (cell, cell * std::f64::consts::SQRT_2);
    let mut d: Vec<f64> = src.iter().map(|&s| if s { 0.0 } else { 1e9 }).collect();
    for iy in 0..ny {
        for ix in 0..nx {
            let c = iy * nx + ix;
            let mut v = d[c];
            if ix > 0 {
                v = v.min(d[c - 1] + a);
            }
            if iy > 0 {
                v = v.min(d[c - nx] + a);
                if ix > 0 {
                    v = v.min(d[c - nx - 1] + b);
                }
                if ix + 1 < nx {
                    v = v.min(d[c - nx + 1] + b);
                }
            }
            d[c] = v;
        }
    }
    for iy in (0..ny).rev() {
        for ix in (0..nx).rev() {
            let c = iy * nx + ix;
            let mut v = d[c];
            if ix + 1 < nx {
                v = v.min(d[c + 1] + a);
            }
            if iy + 1 < ny {
                v = v.min(d[c + nx] + a);
                if ix + 1 < nx {
                    v = v.min(d[c + nx + 1] + b);
                }
                if ix > 0 {
                    v = v.min(d[c + nx - 1] + b);
                }
            }
            d[c] = v;
        }
    }
    d
}

/// Buildings, trees, poles, parked cars and standing pedestrians, placed by distance to the
/// road surface.
pub(super) fn place_objects(
    town: &Town,
    g: &Ground,
    dist: &[f64],
    pedestrians: u32,
    rng: &mut ChaCha8Rng,
) -> Vec<Prim> {
    let d_at = |p: P2| g.cell_of(p[0], p[1]).map_or(-1.0, |c| dist[c]);
    let grad_yaw = |p: P2| {
        let e = 1.0;
        let gx = d_at([p[0] + e, p[1]]) - d_at([p[0] - e, p[1]]);
        let gy = d_at([p[0], p[1] + e]) - d_at([p[0], p[1] - e]);
        gy.atan2(gx)
    };
    let (w, h) = (g.nx as f64 * g.cell_m, g.ny as f64 * g.cell_m);
    let rand_pt = |rng: &mut ChaCha8Rng| {
        [
            g.x0_m + rng.random_range(0.0..w),
            g.y0_m + rng.random_range(0.0..h),
        ]
    };
    let mut prims: Vec<Prim> = Vec::new();
    let free = |prims: &[Prim], p: P2, r: f64| {
        prims.iter().all(|q| {
            let c = q.centre();
            ((c[0] - p[0]).powi(2) + (c[1] - p[1]).powi(2)).sqrt() > r + q.radius()
        })
    };
    let sw = town.sidewalk_width_m;
    let mut n = 0;
    for _ in 0..1500 {
        if n >= 60 {
            break;
        }
        let p = rand_pt(rng);
        let (len, wid, ht) = (
            rng.random_range(8.0..18.0),
            rng.random_range(7.0..12.0),
            rng.random_range(6.0..20.0),
        );
        let d = d_at(p);
        if d < sw + 6.0 + wid / 2.0 || d > sw + 25.0 {
            continue;
        }
        let yaw = grad_yaw(p) + std::f64::consts::FRAC_PI_2;
        let (c, s) = (yaw.cos(), yaw.sin());
        let corners_ok = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
            .iter()
            .all(|(a, b)| {
                let q = [
                    p[0] + a * len / 2.0 * c - b * wid / 2.0 * s,
                    p[1] + a * len / 2.0 * s + b * wid / 2.0 * c,
                ];
                d_at(q) > sw + 5.0
            });
        if !corners_ok || !free(&prims, p, (len * len + wid * wid).sqrt() / 2.0 + 1.0) {
            continue;
        }
        let z0 = g.height_at(p[0], p[1]) - 0.3;
        let mut b = Prim::boxed(p, yaw, len, wid, z0, z0 + ht, Material::Wall);
        b.windows = true;
        prims.push(b);
        n += 1;
    }
    let mut n = 0;
    for _ in 0..1500 {
        if n >= 80 {
            break;
        }
        let p = rand_pt(rng);
        let d = d_at(p);
        if d < sw + 1.5 || d > sw + 7.0 || !free(&prims, p, 3.0) {
            continue;
        }
        let z0 = g.height_at(p[0], p[1]) - 0.1;
        let (rt, ht) = (rng.random_range(0.15..0.3), rng.random_range(2.5..3.5));
        let rc = rng.random_range(1.2..2.5);
        prims.push(Prim {
            shape: Shape::Cyl { c: p, r: rt },
            z0_m: z0,
            z1_m: z0 + ht,
            material: Material::Bark,
            windows: false,
        });
        prims.push(Prim {
            shape: Shape::Cyl { c: p, r: rc },
            z0_m: z0 + ht - 0.3,
            z1_m: z0 + ht + rng.random_range(2.5..5.0),
            material: Material::Foliage,
            windows: false,
        });
        n += 1;
    }
    let mut n = 0;
    for _ in 0..3000 {
        if n >= 40 {
            break;
        }
        let p = rand_pt(rng);
        let d = d_at(p);
        if !(0.4..0.8).contains(&d) || !free(&prims, p, 15.0) {
            continue;
        }
        let z0 = g.height_at(p[0], p[1]);
        prims.push(Prim {
            shape: Shape::Cyl { c: p, r: 0.1 },
            z0_m: z0,
            z1_m: z0 + 6.0,
            material: Material::Metal,
            windows: false,
        });
        n += 1;
    }
    for lot in &town.parking {
        let mut x = lot[0][0] + 2.0;
        while x + 2.0 < lot[1][0] {
            if rng.random_bool(0.7) {
                let p = [x, lot[1][1] - 3.0];
                prims.push(Prim::boxed(
                    p,
                    std::f64::consts::FRAC_PI_2,
                    4.5,
                    1.8,
                    0.15,
                    1.5,
                    Material::VehiclePaint,
                ));
            }
            x += 2.8;
        }
    }
    let mut n = 0;
    for _ in 0..3000 {
        if n >= pedestrians {
            break;
        }
        let p = rand_pt(rng);
        let d = d_at(p);
        if !(0.8..sw - 0.3).contains(&d) || !free(&prims, p, 1.0) {
            continue;
        }
        let z0 = g.height_at(p[0], p[1]);
        prims.push(Prim {
            shape: Shape::Cyl { c: p, r: 0.25 },
            z0_m: z0,
            z1_m: z0 + 1.75,
            material: Material::Person,
            windows: false,
        });
        n += 1;
    }
    prims
}
