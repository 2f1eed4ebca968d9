//! Signed-distance raster: the exact answer sampled at cell centres of a fixed global lattice
//! (cell `(gx, gy)` covers `[gx·res, (gx+1)·res) × [gy·res, (gy+1)·res)` in E/N), kept in square
//! tiles over a window that follows the trajectory. A query returns its cell's sample: O(1).
//!
//! Error bound: the signed distance is 1-Lipschitz, and a point is at most `res·√2/2` from its
//! cell centre, so `|raster − exact| ≤ res·√2/2` (3.6 cm at the default 5 cm). The class can
//! differ from the exact one only where the exact |distance| is below that bound (near edges,
//! or near do-not-care boundaries, which the raster treats the same way).

use rayon::prelude::*;

use super::{Class, Query, RoadMap};

struct Tile {
    sd_m: Box<[f32]>,
    class: Box<[u8]>,
}

/// Tiles of the raster over the current window.
pub struct RasterCache {
    resolution_m: f64,
    inv_res: f64,
    shift: u32,
    tx0: i64,
    ty0: i64,
    ntx: i64,
    nty: i64,
    tiles: Vec<Option<Box<Tile>>>,
}

fn class_from_u8(v: u8) -> Class {
    match v {
        1 => Class::Road,
        255 => Class::DontCare,
        _ => Class::NotRoad,
    }
}

impl RasterCache {
    /// Empty cache with cells of `resolution_m` (> 0) and tiles of `2^tile_shift` cells a side.
    pub fn new(resolution_m: f64, tile_shift: u32) -> RasterCache {
        RasterCache {
            resolution_m,
            inv_res: 1.0 / resolution_m,
            shift: tile_shift.clamp(2, 12),
            tx0: 0,
            ty0: 0,
            ntx: 0,
            nty: 0,
            tiles: Vec::new(),
        }
    }

    pub fn resolution_m(&self) -> f64 {
        self.resolution_m
    }

    /// Worst-case distance error of a query, metres.
    pub fn error_bound_m(&self) -> f64 {
        self.resolution_m * std::f64::consts::FRAC_1_SQRT_2
    }

    fn tile_of(&self, e_m: f64) -> i64 {
        ((e_m * self.inv_res).floor() as i64) >> self.shift
    }

    /// Make the window cover the box `min`..`max` (E/N m): tiles already built are kept, new
    /// ones computed from `road` (in parallel), tiles outside the box dropped. Returns how many
    /// tiles were built.
    pub fn ensure(&mut self, road: &RoadMap, min: [f64; 2], max: [f64; 2]) -> usize {
        let (tx0, ty0) = (self.tile_of(min[0]), self.tile_of(min[1]));
        let (tx1, ty1) = (self.tile_of(max[0]), self.tile_of(max[1]));
        let (ntx, nty) = (tx1 - tx0 + 1, ty1 - ty0 + 1);
        let mut old = std::mem::take(&mut self.tiles);
        let mut tiles: Vec<Option<Box<Tile>>> = Vec::with_capacity((ntx * nty) as usize);
        let mut missing = Vec::new();
        for ty in ty0..=ty1 {
            for tx in tx0..=tx1 {
                let (ox, oy) = (tx - self.tx0, ty - self.ty0);
                let kept = if ox >= 0 && oy >= 0 && ox < self.ntx && oy < self.nty {
                    old[(oy * self.ntx + ox) as usize].take()
                } else {
                    None
                };
                if kept.is_none() {
                    missing.push((tiles.len(), tx, ty));
                }
                tiles.push(kept);
            }
        }
        let n = 1usize << self.shift;
        let res = self.resolution_m;
        let built: Vec<(usize, Box<Tile>)> = missing
            .par_iter()
            .map(|&(slot, tx, ty)| {
                let mut sd_m = vec![0f32; n * n];
                let mut class = vec![0u8; n * n];
                sd_m.par_chunks_mut(n)
                    .zip(class.par_chunks_mut(n))
                    .enumerate()
                    .for_each(|(iy, (sd_row, class_row))| {
                        let gy = (ty << self.shift) + iy as i64;
                        let y = (gy as f64 + 0.5) * res;
                        for ix in 0..n {
                            let gx = (tx << self.shift) + ix as i64;
                            let q = road.query([(gx as f64 + 0.5) * res, y]);
                            sd_row[ix] = q.signed_distance_m as f32;
                            class_row[ix] = q.class as u8;
                        }
                    });
                (
                    slot,
                    Box::new(Tile {
                        sd_m: sd_m.into_boxed_slice(),
                        class: class.into_boxed_slice(),
                    }),
                )
            })
            .collect();
        let count = built.len();
        for (slot, t) in built {
            tiles[slot] = Some(t);
        }
        self.tiles = tiles;
        (self.tx0, self.ty0, self.ntx, self.nty) = (tx0, ty0, ntx, nty);
        count
    }

    /// The raster answer at (east_m, north_m); None outside the window.
    #[inline]
    pub fn query(&self, p: [f64; 2]) -> Option<Query> {
        let gx = (p[0] * self.inv_res).floor() as i64;
        let gy = (p[1] * self.inv_res).floor() as i64;
        let tx = (gx >> self.shift) - self.tx0;
        let ty = (gy >> self.shift) - self.ty0;
        if tx < 0 || ty < 0 || tx >= self.ntx || ty >= self.nty {
            return None;
        }
        let tile = self.tiles[(ty * self.ntx + tx) as usize].as_deref()?;
        let mask = (1i64 << self.shift) - 1;
        let k = (((gy & mask) << self.shift) | (gx & mask)) as usize;
        Some(Query {
            class: class_from_u8(tile.class[k]),
            signed_distance_m: tile.sd_m[k] as f64,
        })
    }

    /// Number of tiles in the window.
    pub fn tiles(&self) -> usize {
        self.tiles.len()
    }
}
