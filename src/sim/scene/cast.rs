//! The scene: ground plus primitives in a uniform grid, and the ray cast over both.

use super::ground::{clip_slab, dda};
use super::{Class, Ground, Material, Prim};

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
    pub(super) grid_cell_m: f64,
    pub(super) gnx: usize,
    pub(super) gny: usize,
    pub(super) starts: Vec<u32>,
    pub(super) items: Vec<u32>,
    pub(super) prim_zmax_m: f64,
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
