//! Boxes and vertical cylinders standing on the ground.

use super::Material;
use crate::sim::town::P2;

/// Shape of a primitive, in the map frame.
#[derive(Debug, Clone, Copy)]
pub enum Shape {
    /// Oriented box: centre, yaw (cos, sin), half sizes.
    Box {
        c: P2,
        cos: f64,
        sin: f64,
        hx: f64,
        hy: f64,
    },
    /// Vertical cylinder.
    Cyl { c: P2, r: f64 },
}

#[derive(Debug, Clone, Copy)]
pub struct Prim {
    pub shape: Shape,
    pub z0_m: f64,
    pub z1_m: f64,
    pub material: Material,
    /// Facade with windows (glass gives no return).
    pub windows: bool,
}

impl Prim {
    pub fn boxed(c: P2, yaw: f64, len: f64, wid: f64, z0: f64, z1: f64, m: Material) -> Prim {
        Prim {
            shape: Shape::Box {
                c,
                cos: yaw.cos(),
                sin: yaw.sin(),
                hx: len / 2.0,
                hy: wid / 2.0,
            },
            z0_m: z0,
            z1_m: z1,
            material: m,
            windows: false,
        }
    }

    pub(super) fn radius(&self) -> f64 {
        match self.shape {
            Shape::Box { hx, hy, .. } => (hx * hx + hy * hy).sqrt(),
            Shape::Cyl { r, .. } => r,
        }
    }
    pub(super) fn centre(&self) -> P2 {
        match self.shape {
            Shape::Box { c, .. } | Shape::Cyl { c, .. } => c,
        }
    }

    /// Nearest entry point in (1e-6, tmax): (t, normal, material).
    pub(super) fn intersect(
        &self,
        o: [f64; 3],
        d: [f64; 3],
        tmax: f64,
    ) -> Option<(f64, [f64; 3], Material)> {
        match self.shape {
            Shape::Box {
                c,
                cos,
                sin,
                hx,
                hy,
            } => {
                let (rx, ry) = (o[0] - c[0], o[1] - c[1]);
                let lo = [rx * cos + ry * sin, -rx * sin + ry * cos, o[2]];
                let ld = [d[0] * cos + d[1] * sin, -d[0] * sin + d[1] * cos, d[2]];
                let lo_b = [-hx, -hy, self.z0_m];
                let hi_b = [hx, hy, self.z1_m];
                let (mut tn, mut tf, mut ax) = (f64::NEG_INFINITY, tmax, 0usize);
                for k in 0..3 {
                    if ld[k].abs() < 1e-12 {
                        if lo[k] < lo_b[k] || lo[k] > hi_b[k] {
                            return None;
                        }
                        continue;
                    }
                    let (a, b) = ((lo_b[k] - lo[k]) / ld[k], (hi_b[k] - lo[k]) / ld[k]);
                    let (a, b) = (a.min(b), a.max(b));
                    if a > tn {
                        tn = a;
                        ax = k;
                    }
                    tf = tf.min(b);
                }
                if tn > tf || tn <= 1e-6 || tn >= tmax {
                    return None;
                }
                let s = -ld[ax].signum();
                let n = match ax {
                    0 => [s * cos, s * sin, 0.0],
                    1 => [-s * sin, s * cos, 0.0],
                    _ => [0.0, 0.0, s],
                };
                let mut m = self.material;
                if self.windows && ax < 2 {
                    // Windows: bands 1.0–2.2 m in each 3 m storey, 2 m of every 4 m of facade.
                    let along = lo[1 - ax] + ld[1 - ax] * tn;
                    let z = o[2] + d[2] * tn - self.z0_m;
                    if z.rem_euclid(3.0) > 1.0
                        && z.rem_euclid(3.0) < 2.2
                        && along.rem_euclid(4.0) > 2.0
                    {
                        m = Material::Glass;
                    }
                }
                Some((tn, n, m))
            }
            Shape::Cyl { c, r } => {
                let (rx, ry) = (o[0] - c[0], o[1] - c[1]);
                let a = d[0] * d[0] + d[1] * d[1];
                let mut best: Option<(f64, [f64; 3])> = None;
                if a > 1e-12 {
                    let b = rx * d[0] + ry * d[1];
                    let cc = rx * rx + ry * ry - r * r;
                    let disc = b * b - a * cc;
                    if disc >= 0.0 {
                        let t = (-b - disc.sqrt()) / a;
                        let z = o[2] + d[2] * t;
                        if t > 1e-6 && t < tmax && z >= self.z0_m && z <= self.z1_m {
                            let (px, py) = ((rx + d[0] * t) / r, (ry + d[1] * t) / r);
                            best = Some((t, [px, py, 0.0]));
                        }
                    }
                }
                if best.is_none() && d[2] < 0.0 && o[2] > self.z1_m {
                    let t = (self.z1_m - o[2]) / d[2];
                    let (px, py) = (rx + d[0] * t, ry + d[1] * t);
                    if t < tmax && px * px + py * py <= r * r {
                        best = Some((t, [0.0, 0.0, 1.0]));
                    }
                }
                best.map(|(t, n)| (t, n, self.material))
            }
        }
    }
}
