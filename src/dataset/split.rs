//! Spatially disjoint train/validation splits: scans are grouped by square geographic tiles
//! of the map CRS and whole tiles go to one side, as the paper split its data by location, so
//! no validation scan shares a tile with a training scan. Tiles alone still let a training
//! scan sit a metre from a validation scan across a tile edge, both seeing the same place, so
//! training scans within `buffer_m` of a validation scan are left out of both splits
//! ([`Side::Buffer`]).

use std::collections::BTreeMap;

use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// `[split]` section.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SplitConfig {
    /// Fraction of scans that go to validation, in [0, 1). Default 0.2.
    pub val_fraction: f64,
    /// Side of the square tiles scans are grouped by, metres. Default 200.
    pub tile_m: f64,
    /// Seed of the tile shuffle. Default 0.
    pub seed: u64,
    /// Training scans closer than this to a validation scan (same CRS) are left out of both
    /// splits, metres; 0 keeps them. Default 50 (about the range at which a VLP-32C still
    /// sees the ground, so a training scan never sees what a validation scan sees).
    pub buffer_m: f64,
}

impl Default for SplitConfig {
    fn default() -> Self {
        SplitConfig {
            val_fraction: 0.2,
            tile_m: 200.0,
            seed: 0,
            buffer_m: 50.0,
        }
    }
}

impl SplitConfig {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.val_fraction.is_finite() && (0.0..1.0).contains(&self.val_fraction)) {
            return Err(format!(
                "val_fraction = {}, expected a fraction in [0, 1)",
                self.val_fraction
            ));
        }
        if !(self.tile_m.is_finite() && self.tile_m > 0.0) {
            return Err(format!(
                "tile_m = {}, expected a positive length",
                self.tile_m
            ));
        }
        if !(self.buffer_m.is_finite() && self.buffer_m >= 0.0) {
            return Err(format!(
                "buffer_m = {}, expected a length of 0 or more",
                self.buffer_m
            ));
        }
        Ok(())
    }
}

/// Which side a scan is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Side {
    Train,
    Val,
    /// In a training tile but within `buffer_m` of a validation scan: in neither split.
    Buffer,
}

impl Side {
    pub fn as_str(self) -> &'static str {
        match self {
            Side::Train => "train",
            Side::Val => "val",
            Side::Buffer => "buffer",
        }
    }
}

/// Positions of one CRS in an R-tree, for nearest-neighbour queries.
struct Points(std::collections::HashMap<String, rstar::RTree<[f64; 2]>>);

impl Points {
    fn new<'a>(scans: impl Iterator<Item = &'a (String, f64, f64)>) -> Points {
        let mut by_crs: std::collections::HashMap<String, Vec<[f64; 2]>> = Default::default();
        for (crs, e, n) in scans {
            by_crs.entry(crs.clone()).or_default().push([*e, *n]);
        }
        Points(
            by_crs
                .into_iter()
                .map(|(k, v)| (k, rstar::RTree::bulk_load(v)))
                .collect(),
        )
    }

    /// Distance to the nearest point of the same CRS, metres.
    fn nearest_m(&self, crs: &str, e: f64, n: f64) -> Option<f64> {
        let p = self.0.get(crs)?.nearest_neighbor(&[e, n])?;
        Some(((p[0] - e).powi(2) + (p[1] - n).powi(2)).sqrt())
    }
}

/// The smallest distance between a training and a validation scan of the same CRS, metres
/// (None without such a pair).
pub fn min_train_val_distance_m(scans: &[(String, f64, f64)], sides: &[Side]) -> Option<f64> {
    let val = Points::new(
        scans
            .iter()
            .zip(sides)
            .filter(|(_, s)| **s == Side::Val)
            .map(|(p, _)| p),
    );
    scans
        .iter()
        .zip(sides)
        .filter(|(_, s)| **s == Side::Train)
        .filter_map(|((crs, e, n), _)| val.nearest_m(crs, *e, *n))
        .min_by(f64::total_cmp)
}

/// Tile index of a position (east, north) in metres. Tiles of different CRSs never mix: the
/// caller keys them by CRS too.
pub fn tile_of(east_m: f64, north_m: f64, tile_m: f64) -> (i64, i64) {
    (
        (east_m / tile_m).floor() as i64,
        (north_m / tile_m).floor() as i64,
    )
}

/// Assign each scan (crs, east, north) a side. Tiles are shuffled with the seed and taken for
/// validation, in that order, while the validation count stays at or under the target
/// `round(val_fraction · n)`; a tile that would overshoot is skipped, so the ratio is met as
/// closely as whole tiles allow. With more than one tile and `val_fraction > 0`, at least one
/// tile goes to validation. Then training scans within `buffer_m` of a validation scan become
/// [`Side::Buffer`]: validation keeps every scan of its tiles (it is the scarce side), and no
/// training scan lies within `buffer_m` of a validation scan.
pub fn assign(scans: &[(String, f64, f64)], cfg: &SplitConfig) -> Vec<Side> {
    let mut tiles: BTreeMap<(String, i64, i64), Vec<usize>> = BTreeMap::new();
    for (i, (crs, e, n)) in scans.iter().enumerate() {
        let (tx, ty) = tile_of(*e, *n, cfg.tile_m);
        tiles.entry((crs.clone(), tx, ty)).or_default().push(i);
    }
    let mut order: Vec<Vec<usize>> = tiles.into_values().collect();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    order.shuffle(&mut rng);
    let target = (cfg.val_fraction * scans.len() as f64).round() as usize;
    let mut side = vec![Side::Train; scans.len()];
    let mut val = 0usize;
    for tile in &order {
        if val + tile.len() <= target {
            val += tile.len();
            for &i in tile {
                side[i] = Side::Val;
            }
        }
    }
    if val == 0 && cfg.val_fraction > 0.0 && order.len() > 1 {
        // Every tile is bigger than the target: the smallest one still goes to validation.
        if let Some(tile) = order.iter().min_by_key(|t| t.len()) {
            for &i in tile {
                side[i] = Side::Val;
            }
        }
    }
    if cfg.buffer_m > 0.0 {
        let val = Points::new(
            scans
                .iter()
                .zip(&side)
                .filter(|(_, s)| **s == Side::Val)
                .map(|(p, _)| p),
        );
        for ((crs, e, n), s) in scans.iter().zip(side.iter_mut()) {
            if *s == Side::Train && val.nearest_m(crs, *e, *n).is_some_and(|d| d < cfg.buffer_m) {
                *s = Side::Buffer;
            }
        }
    }
    side
}

/// The scan names listed in `dataset/splits/SPLIT.txt` (`train`, `val` or `buffer`), blank
/// lines skipped.
pub fn read_split(dataset: &std::path::Path, split: &str) -> std::io::Result<Vec<String>> {
    let text = std::fs::read_to_string(dataset.join("splits").join(format!("{split}.txt")))?;
    Ok(text
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(String::from)
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(n: usize, step_m: f64) -> Vec<(String, f64, f64)> {
        (0..n)
            .map(|i| ("EPSG:32631".to_string(), 1000.0 + i as f64 * step_m, 5000.0))
            .collect()
    }

    fn no_buffer() -> SplitConfig {
        SplitConfig {
            buffer_m: 0.0,
            ..Default::default()
        }
    }

    #[test]
    fn tiles_never_straddle_the_split() {
        let scans = line(500, 10.0); // 5 km, 25 tiles of 20 scans
        let cfg = no_buffer();
        let side = assign(&scans, &cfg);
        let mut by_tile: BTreeMap<(i64, i64), Vec<Side>> = BTreeMap::new();
        for (s, &(_, e, n)) in side.iter().zip(&scans) {
            by_tile.entry(tile_of(e, n, 200.0)).or_default().push(*s);
        }
        for sides in by_tile.values() {
            assert!(sides.iter().all(|s| *s == sides[0]), "a tile straddles");
        }
        let val = side.iter().filter(|s| **s == Side::Val).count();
        assert_eq!(val, 100, "20 % of 500 in whole tiles of 20");
    }

    #[test]
    fn seed_changes_the_choice_but_not_the_ratio() {
        let scans = line(500, 10.0);
        let a = assign(&scans, &SplitConfig::default());
        let b = assign(
            &scans,
            &SplitConfig {
                seed: 1,
                ..Default::default()
            },
        );
        assert_ne!(a, b);
        assert_eq!(a, assign(&scans, &SplitConfig::default()), "deterministic");
        let count = |v: &[Side]| v.iter().filter(|s| **s == Side::Val).count();
        assert_eq!(count(&a), count(&b));
    }

    #[test]
    fn one_tile_goes_to_validation_even_when_tiles_are_big() {
        let scans = line(10, 100.0); // tiles of 2 scans, target 2
        let side = assign(
            &scans,
            &SplitConfig {
                val_fraction: 0.05,
                ..Default::default()
            },
        );
        assert_eq!(side.iter().filter(|s| **s == Side::Val).count(), 2);
        let all_one = assign(&line(3, 1.0), &SplitConfig::default());
        assert!(
            all_one.iter().all(|s| *s == Side::Train),
            "one tile: no split possible"
        );
    }

    /// A winding drive: a square spiral of 10 m steps, so tiles touch on every side.
    fn spiral(n: usize) -> Vec<(String, f64, f64)> {
        let (mut e, mut nn, mut dir, mut leg, mut left) = (0.0, 0.0, 0usize, 1usize, 1usize);
        let mut v = Vec::new();
        for i in 0..n {
            v.push(("EPSG:32631".to_string(), e, nn));
            let (de, dn) = [(10.0, 0.0), (0.0, 10.0), (-10.0, 0.0), (0.0, -10.0)][dir];
            e += de;
            nn += dn;
            left -= 1;
            if left == 0 {
                dir = (dir + 1) % 4;
                if dir % 2 == 0 {
                    leg += 1;
                }
                left = leg * 3 + i % 2;
            }
        }
        v
    }

    #[test]
    fn buffer_leaves_out_exactly_the_training_scans_near_validation() {
        let scans = spiral(2000);
        let cfg = SplitConfig::default();
        let side = assign(&scans, &cfg);
        let plain = assign(&scans, &no_buffer());
        let d = |a: &(String, f64, f64), b: &(String, f64, f64)| {
            ((a.1 - b.1).powi(2) + (a.2 - b.2).powi(2)).sqrt()
        };
        // Brute force: a scan is Buffer iff it is Train without the buffer and a validation
        // scan lies closer than buffer_m.
        let mut buffered = 0;
        for (i, s) in scans.iter().enumerate() {
            let near_val = scans
                .iter()
                .zip(&plain)
                .any(|(o, p)| *p == Side::Val && d(s, o) < cfg.buffer_m);
            let expect = match plain[i] {
                Side::Train if near_val => Side::Buffer,
                p => p,
            };
            assert_eq!(side[i], expect, "scan {i}");
            buffered += (side[i] == Side::Buffer) as usize;
        }
        assert!(buffered > 0, "the spiral crosses tile edges");
        let brute = scans
            .iter()
            .zip(&side)
            .filter(|(_, s)| **s == Side::Train)
            .flat_map(|(a, _)| {
                scans
                    .iter()
                    .zip(&side)
                    .filter(|(_, s)| **s == Side::Val)
                    .map(move |(b, _)| d(a, b))
            })
            .min_by(f64::total_cmp);
        let fast = min_train_val_distance_m(&scans, &side);
        assert_eq!(fast, brute);
        assert!(fast.unwrap() >= cfg.buffer_m);
        let plain_min = min_train_val_distance_m(&scans, &plain).unwrap();
        assert!(
            plain_min < cfg.buffer_m,
            "without the buffer: {plain_min} m"
        );
    }

    #[test]
    fn buffer_ignores_other_crs() {
        let mut scans = line(40, 10.0);
        for s in scans.iter_mut().skip(20) {
            s.0 = "EPSG:32632".into();
            s.1 -= 200.0; // same coordinates as the first half, another zone
        }
        let side = assign(&scans, &SplitConfig::default());
        let plain = assign(&scans, &no_buffer());
        for (i, (a, b)) in side.iter().zip(&plain).enumerate() {
            if *b == Side::Train && *a == Side::Buffer {
                let near = scans.iter().zip(&plain).any(|(o, p)| {
                    *p == Side::Val
                        && o.0 == scans[i].0
                        && ((o.1 - scans[i].1).powi(2) + (o.2 - scans[i].2).powi(2)).sqrt() < 50.0
                });
                assert!(near, "scan {i} buffered by a scan of another CRS");
            }
        }
    }
}
