//! The ground: a blocky height field with exact vertical steps, walked by a 2-D DDA.

use super::Material;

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

pub(super) const BLOCK: usize = 16;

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
    pub(super) fn cast(
        &self,
        o: [f64; 3],
        d: [f64; 3],
        tmax: f64,
    ) -> Option<(f64, usize, [f64; 3])> {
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

pub(super) fn clip_slab(o: f64, d: f64, size: f64, ta: &mut f64, tb: &mut f64) {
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
pub(super) fn dda<R>(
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
