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

/// Tiles of the raster over the current window; after [`RasterCache::ensure`] every tile of
/// the window is present, so a query is one tile lookup and two loads.
pub struct RasterCache {
    resolution_m: f64,
    inv_res: f64,
    shift: u32,
    tx0: i64,
    ty0: i64,
    ntx: i64,
    nty: i64,
    /// Row-major (ty, tx) over the window.
    tiles: Vec<Tile>,
}

fn class_from_u8(v: u8) -> Class {
    match v {
        1 => Class::Road,
        255 => Class::DontCare,
        _ => Class::NotRoad,
    }
}

/// Largest |coordinate / resolution| handled: beyond it (and for NaN) a point is outside any
/// window, and integer cell arithmetic cannot overflow.
const MAX_CELL: f64 = (1u64 << 52) as f64;

/// `floor(v)` as an integer without a libm call (baseline x86-64 has no SSE4.1 `roundsd`);
/// exact for |v| ≤ [`MAX_CELL`], where callers keep it.
#[inline(always)]
fn floor_i64(v: f64) -> i64 {
    let t = v as i64;
    t - ((t as f64) > v) as i64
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
        let v = e_m * self.inv_res;
        let v = if v.is_nan() {
            0.0
        } else {
            v.clamp(-MAX_CELL, MAX_CELL)
        };
        floor_i64(v) >> self.shift
    }

    /// Make the window cover the box `min`..`max` (E/N m): tiles already built are kept, new
    /// ones computed from `road` (in parallel), tiles outside the box dropped. Returns how many
    /// tiles were built.
    pub fn ensure(&mut self, road: &RoadMap, min: [f64; 2], max: [f64; 2]) -> usize {
        let (tx0, ty0) = (self.tile_of(min[0]), self.tile_of(min[1]));
        let (tx1, ty1) = (self.tile_of(max[0]), self.tile_of(max[1]));
        let (ntx, nty) = ((tx1 - tx0 + 1).max(0), (ty1 - ty0 + 1).max(0));
        let mut old: Vec<Option<Tile>> = std::mem::take(&mut self.tiles)
            .into_iter()
            .map(Some)
            .collect();
        // Per slot of the new window: a kept tile, or None to build (tx, ty) in `missing`.
        let mut kept: Vec<Option<Tile>> = Vec::with_capacity((ntx * nty) as usize);
        let mut missing = Vec::new();
        for ty in ty0..ty0 + nty {
            for tx in tx0..tx0 + ntx {
                let (ox, oy) = (tx - self.tx0, ty - self.ty0);
                let k = if ox >= 0 && oy >= 0 && ox < self.ntx && oy < self.nty {
                    old[(oy * self.ntx + ox) as usize].take()
                } else {
                    None
                };
                if k.is_none() {
                    missing.push((tx, ty));
                }
                kept.push(k);
            }
        }
        let n = 1usize << self.shift;
        let res = self.resolution_m;
        let shift = self.shift;
        let built: Vec<Tile> = missing
            .par_iter()
            .map(|&(tx, ty)| {
                let mut sd_m = vec![0f32; n * n];
                let mut class = vec![0u8; n * n];
                sd_m.par_chunks_mut(n)
                    .zip(class.par_chunks_mut(n))
                    .enumerate()
                    .for_each(|(iy, (sd_row, class_row))| {
                        let gy = (ty << shift) + iy as i64;
                        let y = (gy as f64 + 0.5) * res;
                        for ix in 0..n {
                            let gx = (tx << shift) + ix as i64;
                            let q = road.query([(gx as f64 + 0.5) * res, y]);
                            sd_row[ix] = q.signed_distance_m as f32;
                            class_row[ix] = q.class as u8;
                        }
                    });
                Tile {
                    sd_m: sd_m.into_boxed_slice(),
                    class: class.into_boxed_slice(),
                }
            })
            .collect();
        let count = built.len();
        // `missing` was filled in slot order, so the built tiles fill the holes in order.
        let mut fresh = built.into_iter();
        self.tiles = kept
            .into_iter()
            .filter_map(|k| k.or_else(|| fresh.next()))
            .collect();
        (self.tx0, self.ty0, self.ntx, self.nty) = (tx0, ty0, ntx, nty);
        count
    }

    /// Tile and cell index of (east_m, north_m); None outside the window or non-finite.
    #[inline(always)]
    fn locate(&self, p: [f64; 2]) -> Option<(&Tile, usize)> {
        let (u, v) = (p[0] * self.inv_res, p[1] * self.inv_res);
        // Negated so NaN is rejected too.
        if !(u.abs() < MAX_CELL && v.abs() < MAX_CELL) {
            return None;
        }
        let (gx, gy) = (floor_i64(u), floor_i64(v));
        // One unsigned compare per axis also rejects points left of / below the window.
        let tx = ((gx >> self.shift) - self.tx0) as u64;
        let ty = ((gy >> self.shift) - self.ty0) as u64;
        if tx >= self.ntx as u64 || ty >= self.nty as u64 {
            return None;
        }
        let tile = self.tiles.get((ty * self.ntx as u64 + tx) as usize)?;
        let mask = (1i64 << self.shift) - 1;
        let k = (((gy & mask) << self.shift) | (gx & mask)) as usize;
        Some((tile, k))
    }

    /// The raster answer at (east_m, north_m); None outside the window.
    #[inline]
    pub fn query(&self, p: [f64; 2]) -> Option<Query> {
        let (tile, k) = self.locate(p)?;
        Some(Query {
            class: class_from_u8(*tile.class.get(k)?),
            signed_distance_m: *tile.sd_m.get(k)? as f64,
        })
    }

    /// Class (as u8, see [`Class`]) at (east_m, north_m); do-not-care (255) outside the
    /// window, where the raster knows nothing.
    #[inline]
    pub fn class_u8(&self, p: [f64; 2]) -> u8 {
        match self.locate(p) {
            Some((tile, k)) => tile.class.get(k).copied().unwrap_or(Class::DontCare as u8),
            None => Class::DontCare as u8,
        }
    }

    /// [`Self::query`] over a slice: `sd_m` and `class` are cleared and filled with one value
    /// per point (NaN and do-not-care outside the window). Returns the number of points
    /// outside the window.
    pub fn query_batch(
        &self,
        points: &[[f64; 2]],
        sd_m: &mut Vec<f32>,
        class: &mut Vec<u8>,
    ) -> usize {
        sd_m.clear();
        class.clear();
        sd_m.reserve(points.len());
        class.reserve(points.len());
        // Fixed chunks through stack buffers: one write pass over the outputs, no pre-fill.
        const CHUNK: usize = 64;
        let (mut sd_buf, mut class_buf) = ([0f32; CHUNK], [0u8; CHUNK]);
        let mut outside = 0;
        for chunk in points.chunks(CHUNK) {
            for ((p, s), c) in chunk.iter().zip(&mut sd_buf).zip(&mut class_buf) {
                (*s, *c) = match self.locate(*p) {
                    Some((tile, k)) => (
                        tile.sd_m.get(k).copied().unwrap_or(f32::NAN),
                        tile.class.get(k).copied().unwrap_or(Class::DontCare as u8),
                    ),
                    None => {
                        outside += 1;
                        (f32::NAN, Class::DontCare as u8)
                    }
                };
            }
            sd_m.extend_from_slice(&sd_buf[..chunk.len()]);
            class.extend_from_slice(&class_buf[..chunk.len()]);
        }
        outside
    }

    /// Classes of the points `p0 + k·step` for k in 0..out.len() (as [`Self::class_u8`]);
    /// the points are computed as `p0 + (k as f64)·step`, the same as a caller stepping
    /// through cell centres would.
    pub fn class_line(&self, p0: [f64; 2], step: [f64; 2], out: &mut [u8]) {
        for (k, cell) in out.iter_mut().enumerate() {
            let kf = k as f64;
            *cell = self.class_u8([p0[0] + kf * step[0], p0[1] + kf * step[1]]);
        }
    }

    /// Number of tiles in the window.
    pub fn tiles(&self) -> usize {
        self.tiles.len()
    }
}
