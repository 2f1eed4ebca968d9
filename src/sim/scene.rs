//! Scene geometry for ray casting: a blocky height field (one flat top per cell, with exact
//! vertical steps between cells, so curbs are true steps) carrying material and map flags, plus
//! boxes and vertical cylinders in a uniform 2-D grid. Approximations: cell tops are flat
//! (slopes, undulation, ramp and bump are stair-stepped at the cell size), distances to the road
//! use a chamfer transform (≈ 4 % error), the area outside the raster returns nothing.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::town::{Town, P2};

/// Surface material; decides reflectivity and the truth class of ground hits.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Material {
    Asphalt = 0,
    Paint = 1,
    Concrete = 2,
    Grass = 3,
    Wall = 4,
    Glass = 5,
    VehiclePaint = 6,
    Metal = 7,
    Bark = 8,
    Foliage = 9,
    Person = 10,
}

impl Material {
    fn from_u8(v: u8) -> Material {
        match v {
            0 => Material::Asphalt,
            1 => Material::Paint,
            2 => Material::Concrete,
            _ => Material::Grass,
        }
    }
    /// Base reflectivity on the VLP-32C's 0–255 scale at normal incidence.
    pub fn reflectivity(self) -> f64 {
        match self {
            Material::Asphalt => 12.0,
            Material::Paint => 85.0,
            Material::Concrete => 35.0,
            Material::Grass => 22.0,
            Material::Wall => 45.0,
            Material::Glass => 0.0,
            Material::VehiclePaint => 60.0,
            Material::Metal => 90.0,
            Material::Bark => 25.0,
            Material::Foliage => 18.0,
            Material::Person => 30.0,
        }
    }
}

/// Truth class of a point.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Class {
    Road = 0,
    OtherGround = 1,
    Obstacle = 2,
}

/// Height field: cell (ix, iy) covers [x0 + ix·cell, x0 + (ix+1)·cell) × same in y.
#[derive(Debug, Clone)]
pub struct Ground {
    pub x0_m: f64,
    pub y0_m: f64,
    pub cell_m: f64,
    pub nx: usize,
    pub ny: usize,
    pub height_m: Vec<f32>,
    pub material: Vec<u8>,
    /// 1 where the cell lies inside a mapped lanelet.
    pub mapped: Vec<u8>,
    block_max_m: Vec<f32>,
    bnx: usize,
    bny: usize,
    zmin_m: f64,
    zmax_m: f64,
}

const BLOCK: usize = 16;

impl Ground {
    /// Flat ground at `height_m`, all asphalt and mapped (used by physics tests).
    pub fn flat(x0_m: f64, y0_m: f64, cell_m: f64, nx: usize, ny: usize, height_m: f32) -> Ground {
        let n = nx * ny;
        let mut g = Ground {
            x0_m,
            y0_m,
            cell_m,
            nx,
            ny,
            height_m: vec![height_m; n],
            material: vec![Material::Asphalt as u8; n],
            mapped: vec![1; n],
            block_max_m: Vec::new(),
            bnx: 0,
            bny: 0,
            zmin_m: 0.0,
            zmax_m: 0.0,
        };
        g.finish();
        g
    }

    /// Recompute the per-block maxima and global height range after editing heights.
    pub fn finish(&mut self) {
        self.bnx = self.nx.div_ceil(BLOCK);
        self.bny = self.ny.div_ceil(BLOCK);
        self.block_max_m = vec![f32::NEG_INFINITY; self.bnx * self.bny];
        let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
        for iy in 0..self.ny {
            for ix in 0..self.nx {
                let h = self.height_m[iy * self.nx + ix];
                let b = (iy / BLOCK) * self.bnx + ix / BLOCK;
                self.block_max_m[b] = self.block_max_m[b].max(h);
                lo = lo.min(h);
                hi = hi.max(h);
            }
        }
        self.zmin_m = lo as f64;
        self.zmax_m = hi as f64;
    }

    pub fn cell_of(&self, x: f64, y: f64) -> Option<usize> {
        let ix = ((x - self.x0_m) / self.cell_m).floor();
        let iy = ((y - self.y0_m) / self.cell_m).floor();
        if ix < 0.0 || iy < 0.0 || ix >= self.nx as f64 || iy >= self.ny as f64 {
            None
        } else {
            Some(iy as usize * self.nx + ix as usize)
        }
    }

    /// Height of the cell under (x, y), 0 outside.
    pub fn height_at(&self, x: f64, y: f64) -> f64 {
        self.cell_of(x, y).map_or(0.0, |c| self.height_m[c] as f64)
    }

    /// Bilinear height between cell centres: what a wheel feels (curb steps smoothed).
    pub fn height_smooth(&self, x: f64, y: f64) -> f64 {
        let fx = (x - self.x0_m) / self.cell_m - 0.5;
        let fy = (y - self.y0_m) / self.cell_m - 0.5;
        let (ix, iy) = (fx.floor(), fy.floor());
        let (tx, ty) = (fx - ix, fy - iy);
        let h = |dx: f64, dy: f64| {
            self.height_at(
                self.x0_m + (ix + dx + 0.5) * self.cell_m,
                self.y0_m + (iy + dy + 0.5) * self.cell_m,
            )
        };
        (h(0.0, 0.0) * (1.0 - tx) + h(1.0, 0.0) * tx) * (1.0 - ty)
            + (h(0.0, 1.0) * (1.0 - tx) + h(1.0, 1.0) * tx) * ty
    }

    pub fn is_mapped(&self, x: f64, y: f64) -> bool {
        self.cell_of(x, y).is_some_and(|c| self.mapped[c] != 0)
    }

    /// First intersection with the height field within [0, tmax]: (t, cell, normal).
    fn cast(&self, o: [f64; 3], d: [f64; 3], tmax: f64) -> Option<(f64, usize, [f64; 3])> {
        let (mut ta, mut tb) = (0.0f64, tmax);
        if d[2] < 0.0 {
            ta = ta.max((self.zmax_m - o[2]) / d[2]);
            tb = tb.min((self.zmin_m - o[2]) / d[2] + 1e-9);
        } else if o[2] > self.zmax_m {
            return None;
        } else if d[2] > 0.0 {
            tb = tb.min((self.zmax_m - o[2]) / d[2]);
        }
        let w = self.cell_m * self.nx as f64;
        let h = self.cell_m * self.ny as f64;
        clip_slab(o[0] - self.x0_m, d[0], w, &mut ta, &mut tb);
        clip_slab(o[1] - self.y0_m, d[1], h, &mut ta, &mut tb);
        if ta > tb {
            return None;
        }
        let bs = self.cell_m * BLOCK as f64;
        dda(
            [o[0] - self.x0_m, o[1] - self.y0_m],
            [d[0], d[1]],
            bs,
            self.bnx,
            self.bny,
            ta,
            tb,
            |bx, by, t0, t1, axis0| {
                let bmax = self.block_max_m[by * self.bnx + bx] as f64;
                if (o[2] + d[2] * t0).min(o[2] + d[2] * t1) > bmax {
                    return None;
                }
                let ox = o[0] - self.x0_m - (bx * BLOCK) as f64 * self.cell_m;
                let oy = o[1] - self.y0_m - (by * BLOCK) as f64 * self.cell_m;
                let cw = BLOCK.min(self.nx - bx * BLOCK);
                let ch = BLOCK.min(self.ny - by * BLOCK);
                let mut first = true;
                dda(
                    [ox, oy],
                    [d[0], d[1]],
                    self.cell_m,
                    cw,
                    ch,
                    t0,
                    t1,
                    |cx, cy, s0, s1, ax| {
                        let axis = if first { axis0 } else { ax };
                        first = false;
                        let cell = (by * BLOCK + cy) * self.nx + bx * BLOCK + cx;
                        let hc = self.height_m[cell] as f64;
                        let za = o[2] + d[2] * s0;
                        if za < hc && axis < 2 {
                            let mut n = [0.0; 3];
                            n[axis as usize] = -d[axis as usize].signum();
                            return Some((s0, cell, n));
                        }
                        let zb = o[2] + d[2] * s1;
                        if zb <= hc && d[2] < 0.0 {
                            let t = ((hc - o[2]) / d[2]).clamp(s0, s1);
                            return Some((t, cell, [0.0, 0.0, 1.0]));
                        }
                        None
                    },
                )
            },
        )
    }
}

fn clip_slab(o: f64, d: f64, size: f64, ta: &mut f64, tb: &mut f64) {
    if d.abs() < 1e-12 {
        if o < 0.0 || o >= size {
            *ta = f64::INFINITY;
        }
        return;
    }
    let (t0, t1) = ((0.0 - o) / d, (size - o) / d);
    *ta = ta.max(t0.min(t1));
    *tb = tb.min(t0.max(t1) - 1e-9);
}

/// Walk the cells of an nx × ny grid (origin 0, cell size `cs`) along o + t·d for t in
/// [t0, t1]; `f(ix, iy, t_enter, t_exit, axis)` with axis 0/1 = x/y plane crossed on entry,
/// 2 = the walk started in this cell. Stops at the first Some.
#[allow(clippy::too_many_arguments)]
fn dda<R>(
    o: [f64; 2],
    d: [f64; 2],
    cs: f64,
    nx: usize,
    ny: usize,
    t0: f64,
    t1: f64,
    mut f: impl FnMut(usize, usize, f64, f64, u8) -> Option<R>,
) -> Option<R> {
    let px = o[0] + d[0] * t0;
    let py = o[1] + d[1] * t0;
    let mut ix = ((px / cs).floor() as i64).clamp(0, nx as i64 - 1);
    let mut iy = ((py / cs).floor() as i64).clamp(0, ny as i64 - 1);
    let (sx, sy) = (
        if d[0] > 0.0 { 1 } else { -1 },
        if d[1] > 0.0 { 1 } else { -1 },
    );
    let next = |i: i64, o: f64, d: f64| -> f64 {
        if d > 0.0 {
            ((i + 1) as f64 * cs - o) / d
        } else if d < 0.0 {
            (i as f64 * cs - o) / d
        } else {
            f64::INFINITY
        }
    };
    let mut tnx = next(ix, o[0], d[0]);
    let mut tny = next(iy, o[1], d[1]);
    let dtx = if d[0] != 0.0 {
        cs / d[0].abs()
    } else {
        f64::INFINITY
    };
    let dty = if d[1] != 0.0 {
        cs / d[1].abs()
    } else {
        f64::INFINITY
    };
    let mut t = t0;
    let mut axis = 2u8;
    loop {
        let te = tnx.min(tny).min(t1);
        if let Some(r) = f(ix as usize, iy as usize, t, te, axis) {
            return Some(r);
        }
        if te >= t1 {
            return None;
        }
        if tnx < tny {
            ix += sx;
            t = tnx;
            tnx += dtx;
            axis = 0;
        } else {
            iy += sy;
            t = tny;
            tny += dty;
            axis = 1;
        }
        if ix < 0 || iy < 0 || ix >= nx as i64 || iy >= ny as i64 {
            return None;
        }
    }
}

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

    fn radius(&self) -> f64 {
        match self.shape {
            Shape::Box { hx, hy, .. } => (hx * hx + hy * hy).sqrt(),
            Shape::Cyl { r, .. } => r,
        }
    }
    fn centre(&self) -> P2 {
        match self.shape {
            Shape::Box { c, .. } | Shape::Cyl { c, .. } => c,
        }
    }

    /// Nearest entry point in (1e-6, tmax): (t, normal, material).
    fn intersect(&self, o: [f64; 3], d: [f64; 3], tmax: f64) -> Option<(f64, [f64; 3], Material)> {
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

/// A ray hit.
#[derive(Debug, Clone, Copy)]
pub struct Hit {
    pub t_m: f64,
    pub point: [f64; 3],
    pub normal: [f64; 3],
    pub material: Material,
    pub class: Class,
    pub on_map_road: bool,
}

/// Static scene: ground plus primitives in a uniform grid.
#[derive(Debug, Clone)]
pub struct Scene {
    pub ground: Ground,
    pub prims: Vec<Prim>,
    grid_cell_m: f64,
    gnx: usize,
    gny: usize,
    starts: Vec<u32>,
    items: Vec<u32>,
    prim_zmax_m: f64,
}

impl Scene {
    pub fn new(ground: Ground, prims: Vec<Prim>) -> Scene {
        let grid_cell_m = 4.0;
        let gnx = ((ground.nx as f64 * ground.cell_m) / grid_cell_m)
            .ceil()
            .max(1.0) as usize;
        let gny = ((ground.ny as f64 * ground.cell_m) / grid_cell_m)
            .ceil()
            .max(1.0) as usize;
        let mut lists: Vec<Vec<u32>> = vec![Vec::new(); gnx * gny];
        for (i, p) in prims.iter().enumerate() {
            let c = p.centre();
            let r = p.radius();
            let gx =
                |x: f64| (((x - ground.x0_m) / grid_cell_m).floor().max(0.0) as usize).min(gnx - 1);
            let gy =
                |y: f64| (((y - ground.y0_m) / grid_cell_m).floor().max(0.0) as usize).min(gny - 1);
            for iy in gy(c[1] - r)..=gy(c[1] + r) {
                for ix in gx(c[0] - r)..=gx(c[0] + r) {
                    lists[iy * gnx + ix].push(i as u32);
                }
            }
        }
        let mut starts = Vec::with_capacity(lists.len() + 1);
        let mut items = Vec::new();
        for l in &lists {
            starts.push(items.len() as u32);
            items.extend_from_slice(l);
        }
        starts.push(items.len() as u32);
        let prim_zmax_m = prims
            .iter()
            .map(|p| p.z1_m)
            .fold(f64::NEG_INFINITY, f64::max);
        Scene {
            ground,
            prims,
            grid_cell_m,
            gnx,
            gny,
            starts,
            items,
            prim_zmax_m,
        }
    }

    /// First hit along the unit ray o + t·d, t < tmax, against ground, static and `dynamic`
    /// primitives.
    pub fn cast(&self, o: [f64; 3], d: [f64; 3], tmax: f64, dynamic: &[Prim]) -> Option<Hit> {
        let g = &self.ground;
        let mut best: Option<(f64, [f64; 3], Material, Class)> = None;
        let mut tlim = tmax;
        if let Some((t, cell, n)) = g.cast(o, d, tmax) {
            let m = Material::from_u8(g.material[cell]);
            let class = if matches!(m, Material::Asphalt | Material::Paint) {
                Class::Road
            } else {
                Class::OtherGround
            };
            best = Some((t, n, m, class));
            tlim = t;
        }
        let mut tb = tlim;
        if d[2] > 0.0 {
            tb = tb.min((self.prim_zmax_m - o[2]) / d[2]);
        }
        let mut ta = 0.0;
        let w = self.grid_cell_m * self.gnx as f64;
        let h = self.grid_cell_m * self.gny as f64;
        clip_slab(o[0] - g.x0_m, d[0], w, &mut ta, &mut tb);
        clip_slab(o[1] - g.y0_m, d[1], h, &mut ta, &mut tb);
        if ta <= tb && !self.prims.is_empty() {
            let found = dda(
                [o[0] - g.x0_m, o[1] - g.y0_m],
                [d[0], d[1]],
                self.grid_cell_m,
                self.gnx,
                self.gny,
                ta,
                tb,
                |ix, iy, _t0, t1, _| {
                    let c = iy * self.gnx + ix;
                    for &k in &self.items[self.starts[c] as usize..self.starts[c + 1] as usize] {
                        if let Some((t, n, m)) = self.prims[k as usize].intersect(o, d, tlim) {
                            tlim = t;
                            best = Some((t, n, m, Class::Obstacle));
                        }
                    }
                    (tlim <= t1).then_some(())
                },
            );
            let _ = found;
        }
        for p in dynamic {
            if let Some((t, n, m)) = p.intersect(o, d, tlim) {
                tlim = t;
                best = Some((t, n, m, Class::Obstacle));
            }
        }
        best.map(|(t, n, m, class)| {
            let point = [o[0] + d[0] * t, o[1] + d[1] * t, o[2] + d[2] * t];
            Hit {
                t_m: t,
                point,
                normal: n,
                material: m,
                class,
                on_map_road: g.is_mapped(point[0] - n[0] * 1e-6, point[1] - n[1] * 1e-6),
            }
        })
    }
}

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

fn point_in_poly(p: P2, q: &[P2]) -> bool {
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

fn seg_dist(p: P2, a: P2, b: P2) -> f64 {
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
fn chamfer(src: &[bool], nx: usize, ny: usize, cell: f64) -> Vec<f64> {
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
fn place_objects(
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
            shape: super::scene::Shape::Cyl { c: p, r: rt },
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn flat_ground_hit_is_exact() {
        let s = Scene::new(Ground::flat(-50.0, -50.0, 0.2, 500, 500, 0.0), vec![]);
        let e = (-10f64).to_radians();
        let d = [e.cos() * 0.6, e.cos() * 0.8, e.sin()];
        let h = s.cast([0.0, 0.0, 2.0], d, 200.0, &[]).unwrap();
        assert!((h.t_m - 2.0 / (-e).sin()).abs() < 1e-9, "{}", h.t_m);
        assert_eq!(h.class, Class::Road);
    }

    #[test]
    fn curb_step_is_a_vertical_wall() {
        let mut g = Ground::flat(0.0, -10.0, 0.2, 100, 100, 0.0);
        for iy in 0..100 {
            for ix in 50..100 {
                g.height_m[iy * 100 + ix] = 0.12;
                g.material[iy * 100 + ix] = Material::Concrete as u8;
            }
        }
        g.finish();
        let s = Scene::new(g, vec![]);
        // Nearly horizontal ray at z = 0.05 towards +x hits the wall at x = 10 m.
        let h = s
            .cast([1.0, 0.0, 0.05], [1.0, 0.0, 0.0], 100.0, &[])
            .unwrap();
        assert!((h.point[0] - 10.0).abs() < 1e-9, "{:?}", h.point);
        assert_eq!(h.normal, [-1.0, 0.0, 0.0]);
        assert_eq!(h.class, Class::OtherGround);
    }

    #[test]
    fn box_and_cylinder_against_closed_form() {
        let g = Ground::flat(-50.0, -50.0, 0.5, 200, 200, -5.0);
        let b = Prim::boxed([20.0, 0.0], 0.3, 4.0, 2.0, -5.0, 3.0, Material::Wall);
        let c = Prim {
            shape: Shape::Cyl {
                c: [0.0, 15.0],
                r: 0.5,
            },
            z0_m: -5.0,
            z1_m: 3.0,
            material: Material::Metal,
            windows: false,
        };
        let s = Scene::new(g, vec![b, c]);
        let h = s
            .cast([0.0, 0.0, 0.0], [0.0, 1.0, 0.0], 100.0, &[])
            .unwrap();
        assert!((h.t_m - 14.5).abs() < 1e-9);
        // Ray along the box's own axis through its centre: enters at 20 − 2 m.
        let d = [0.3f64.cos(), 0.3f64.sin(), 0.0];
        let o = [20.0 - 30.0 * d[0], -30.0 * d[1], 0.0];
        let h = s.cast(o, d, 100.0, &[]).unwrap();
        assert!((h.t_m - 28.0).abs() < 1e-9, "{}", h.t_m);
        assert_eq!(h.class, Class::Obstacle);
    }
}
