//! Ground / non-ground per point after S. Lee, H. Lim, H. Myung, "Patchwork++: Fast and Robust
//! Ground Segmentation Solving Partial Under-Segmentation Using 3D Point Cloud", IROS 2022.
//!
//! The cloud is binned into a concentric zone model (zones of rings × sectors, finer near the
//! sensor). In each patch, points that lie on a vertical plane among the lowest ones are
//! removed (region-wise vertical plane fitting, nearest zone only), then a plane is fitted to
//! the lowest points and refined by PCA a few times (region-wise ground plane fitting); points
//! within `th_dist_m` above it are ground candidates. The patch's plane then passes or fails
//! ground likelihood estimation: uprightness (normal within 45° of vertical), elevation and
//! flatness against thresholds that adapt from the patches accepted in earlier frames, and
//! heading (the plane lies below the sensor). Patches refused only for elevation are reverted
//! to ground when their flatness is typical of the ring's accepted patches (temporal ground
//! revert). Reflections below the ground (low, steep-down, weak returns) are removed first.

use serde::{Deserialize, Serialize};

/// `[ground.patchwork]` section. Defaults are those published with Patchwork++.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PatchworkConfig {
    /// Plane-refinement iterations per patch, count (≥ 1). Default 3.
    pub num_iter: u32,
    /// Lowest points whose mean height seeds a patch's plane, count (≥ 1). Default 20.
    pub num_lpr: u32,
    /// Patches with fewer points are not ground, count. Default 10.
    pub num_min_pts: u32,
    /// Seeds: points within this height above the lowest points' mean, metres (> 0). Default
    /// 0.125.
    pub th_seeds_m: f32,
    /// Ground: points within this distance above the fitted plane, metres (> 0). Default 0.125.
    pub th_dist_m: f32,
    /// Vertical-plane seeds: as `th_seeds_m` for the vertical plane fit, metres (> 0). Default
    /// 0.25.
    pub th_seeds_v_m: f32,
    /// Vertical-plane members: distance to the vertical plane, metres (> 0). Default 0.1.
    pub th_dist_v_m: f32,
    /// Horizontal range of the zone model, metres (0 < min < max). Points outside are not
    /// ground. Defaults 2.7 and 80.
    pub min_range_m: f32,
    pub max_range_m: f32,
    /// Uprightness: smallest z component of a ground plane's unit normal (cos of the largest
    /// tilt, 0–1). Default 0.707 (45°).
    pub uprightness: f32,
    /// In the nearest zone, points lower than this many sensor heights below the sensor are
    /// left out of the seed height (they are reflections or pits). Default −1.2.
    pub seed_margin_sensor_heights: f32,
    /// Reflected-noise removal: points below this elevation angle, degrees … Default −15.
    pub rnr_elevation_deg: f32,
    /// … and with intensity below this (0–1 scale; 8-bit intensities are divided by 255) …
    /// Default 0.2.
    pub rnr_intensity: f32,
    /// … and more than this far below the ground under the sensor, metres, are noise. Default
    /// 0.8.
    pub rnr_depth_m: f32,
    /// Reflected-noise removal on. Default true.
    pub rnr: bool,
    /// Region-wise vertical plane fitting on. Default true.
    pub rvpf: bool,
    /// Temporal ground revert on. Default true.
    pub tgr: bool,
    /// Zone model: inner edge of each zone, metres (ascending; the first is `min_range_m`).
    /// Default [2.7, 12.3625, 22.025, 41.35].
    pub zone_min_ranges_m: Vec<f32>,
    /// Rings per zone. Default [2, 4, 4, 4].
    pub zone_rings: Vec<u32>,
    /// Sectors per zone. Default [16, 32, 54, 32].
    pub zone_sectors: Vec<u32>,
    /// Rings (counted from the sensor) whose patches go through elevation and flatness tests
    /// and the revert, count. Default 4.
    pub rings_of_interest: u32,
    /// Initial elevation thresholds of the rings of interest, metres in the sensor frame (a
    /// patch's mean height below this is "not elevated"); they adapt frame by frame. Default
    /// [0, 0, 0, 0].
    pub elevation_thr_m: Vec<f32>,
    /// Initial flatness thresholds (smallest eigenvalue of the patch covariance), m²; they
    /// adapt frame by frame. Default [0, 0, 0, 0].
    pub flatness_thr_m2: Vec<f32>,
    /// Accepted patches remembered per ring for the adaptation, count. Default 1000.
    pub storage: u32,
}

impl Default for PatchworkConfig {
    fn default() -> Self {
        PatchworkConfig {
            num_iter: 3,
            num_lpr: 20,
            num_min_pts: 10,
            th_seeds_m: 0.125,
            th_dist_m: 0.125,
            th_seeds_v_m: 0.25,
            th_dist_v_m: 0.1,
            min_range_m: 2.7,
            max_range_m: 80.0,
            uprightness: 0.707,
            seed_margin_sensor_heights: -1.2,
            rnr_elevation_deg: -15.0,
            rnr_intensity: 0.2,
            rnr_depth_m: 0.8,
            rnr: true,
            rvpf: true,
            tgr: true,
            zone_min_ranges_m: vec![2.7, 12.3625, 22.025, 41.35],
            zone_rings: vec![2, 4, 4, 4],
            zone_sectors: vec![16, 32, 54, 32],
            rings_of_interest: 4,
            elevation_thr_m: vec![0.0; 4],
            flatness_thr_m2: vec![0.0; 4],
            storage: 1000,
        }
    }
}

impl PatchworkConfig {
    pub fn validate(&self) -> Result<(), String> {
        let scalars = [
            self.th_seeds_m,
            self.th_dist_m,
            self.th_seeds_v_m,
            self.th_dist_v_m,
            self.min_range_m,
            self.max_range_m,
            self.uprightness,
            self.seed_margin_sensor_heights,
            self.rnr_elevation_deg,
            self.rnr_intensity,
            self.rnr_depth_m,
        ];
        let lists = self
            .zone_min_ranges_m
            .iter()
            .chain(&self.elevation_thr_m)
            .chain(&self.flatness_thr_m2);
        if !scalars.iter().chain(lists).all(|v| v.is_finite()) {
            return Err("patchwork: every value must be finite".into());
        }
        if self.num_iter < 1 || self.num_lpr < 1 {
            return Err(format!(
                "patchwork: num_iter and num_lpr must be ≥ 1, found {} and {}",
                self.num_iter, self.num_lpr
            ));
        }
        for (name, v) in [
            ("th_seeds_m", self.th_seeds_m),
            ("th_dist_m", self.th_dist_m),
            ("th_seeds_v_m", self.th_seeds_v_m),
            ("th_dist_v_m", self.th_dist_v_m),
        ] {
            if v <= 0.0 {
                return Err(format!("patchwork: {name} must be > 0, found {v}"));
            }
        }
        if !(self.min_range_m >= 0.0 && self.min_range_m < self.max_range_m) {
            return Err(format!(
                "patchwork: need 0 ≤ min_range_m < max_range_m, found {} and {}",
                self.min_range_m, self.max_range_m
            ));
        }
        if !(0.0..=1.0).contains(&self.uprightness) {
            return Err(format!(
                "patchwork: uprightness must be in 0–1, found {}",
                self.uprightness
            ));
        }
        let zones = self.zone_min_ranges_m.len();
        if zones == 0 || self.zone_rings.len() != zones || self.zone_sectors.len() != zones {
            return Err(format!(
                "patchwork: zone_min_ranges_m, zone_rings and zone_sectors need one entry per \
                 zone, found {}, {} and {}",
                zones,
                self.zone_rings.len(),
                self.zone_sectors.len()
            ));
        }
        let ascending = self.zone_min_ranges_m.windows(2).all(|w| w[0] < w[1]);
        let inside = self.zone_min_ranges_m[zones - 1] < self.max_range_m;
        if !ascending || !inside {
            return Err(format!(
                "patchwork: zone_min_ranges_m must ascend below max_range_m ({}), found {:?}",
                self.max_range_m, self.zone_min_ranges_m
            ));
        }
        let bad_count = |v: &[u32]| v.iter().any(|&n| n == 0 || n > 1024);
        if bad_count(&self.zone_rings) || bad_count(&self.zone_sectors) {
            return Err("patchwork: zone_rings and zone_sectors must be in 1–1024".into());
        }
        let rings: u32 = self.zone_rings.iter().sum();
        let roi = self.rings_of_interest as usize;
        if self.rings_of_interest > rings
            || self.elevation_thr_m.len() < roi
            || self.flatness_thr_m2.len() < roi
        {
            return Err(format!(
                "patchwork: rings_of_interest ({}) must be ≤ the rings of the model ({rings}) \
                 and elevation_thr_m / flatness_thr_m2 need that many entries",
                self.rings_of_interest
            ));
        }
        Ok(())
    }
}

/// What the adaptive ground likelihood estimation learnt from the frames seen so far. Carry
/// one through a sequence of frames of one sensor; a fresh one reproduces a first frame.
#[derive(Debug, Clone, PartialEq)]
pub struct PatchworkState {
    elevation_thr_m: Vec<f64>,
    flatness_thr_m2: Vec<f64>,
    elevations: Vec<std::collections::VecDeque<f64>>,
    flatnesses: Vec<std::collections::VecDeque<f64>>,
    /// Sensor height re-estimated from the nearest ring's accepted patches, metres.
    sensor_height_m: Option<f64>,
}

impl PatchworkState {
    pub fn new(cfg: &PatchworkConfig) -> Self {
        let roi = cfg.rings_of_interest as usize;
        PatchworkState {
            elevation_thr_m: cfg.elevation_thr_m.iter().map(|&v| v as f64).collect(),
            flatness_thr_m2: cfg.flatness_thr_m2.iter().map(|&v| v as f64).collect(),
            elevations: vec![Default::default(); roi],
            flatnesses: vec![Default::default(); roi],
            sensor_height_m: None,
        }
    }

    /// Sensor height the next frame will use, metres.
    pub fn sensor_height_m(&self, given_m: f32) -> f64 {
        self.sensor_height_m.unwrap_or(given_m as f64)
    }

    fn update(&mut self, cfg: &PatchworkConfig) {
        let cap = cfg.storage as usize;
        for i in 0..self.elevations.len() {
            if !self.elevations[i].is_empty() {
                let (m, s) = mean_std(self.elevations[i].iter().copied());
                if i == 0 {
                    self.elevation_thr_m[i] = m + 3.0 * s;
                    self.sensor_height_m = Some(-m);
                } else {
                    self.elevation_thr_m[i] = m + 2.0 * s;
                }
                while self.elevations[i].len() > cap {
                    self.elevations[i].pop_front();
                }
            }
            if !self.flatnesses[i].is_empty() {
                let (m, s) = mean_std(self.flatnesses[i].iter().copied());
                self.flatness_thr_m2[i] = m + s;
                while self.flatnesses[i].len() > cap {
                    self.flatnesses[i].pop_front();
                }
            }
        }
    }
}

fn mean_std(v: impl Iterator<Item = f64> + Clone) -> (f64, f64) {
    let n = v.clone().count().max(1) as f64;
    let m = v.clone().sum::<f64>() / n;
    let var = v.map(|x| (x - m) * (x - m)).sum::<f64>() / n;
    (m, var.sqrt())
}

/// Plane fitted by PCA: unit normal with z ≥ 0, offset d (n·p + d = 0), the covariance
/// eigenvalues descending, and the mean.
#[derive(Debug, Clone, Copy)]
struct Plane {
    normal: [f64; 3],
    d: f64,
    eig: [f64; 3],
    mean: [f64; 3],
}

impl Plane {
    fn dist(&self, p: [f32; 3]) -> f64 {
        self.normal[0] * p[0] as f64
            + self.normal[1] * p[1] as f64
            + self.normal[2] * p[2] as f64
            + self.d
    }
}

/// The points at `ix`.
fn pts<'a>(ix: &'a [u32], xyz: &'a [[f32; 3]]) -> impl Iterator<Item = [f32; 3]> + Clone + 'a {
    ix.iter().map(|&k| xyz[k as usize])
}

fn fit_plane(pts: impl Iterator<Item = [f32; 3]> + Clone) -> Option<Plane> {
    let n = pts.clone().count();
    if n == 0 {
        return None;
    }
    let mut mean = [0.0f64; 3];
    for p in pts.clone() {
        for k in 0..3 {
            mean[k] += p[k] as f64;
        }
    }
    mean.iter_mut().for_each(|m| *m /= n as f64);
    let mut c = [[0.0f64; 3]; 3];
    for p in pts {
        let q = [
            p[0] as f64 - mean[0],
            p[1] as f64 - mean[1],
            p[2] as f64 - mean[2],
        ];
        for (ci, qi) in c.iter_mut().zip(q) {
            for (cij, qj) in ci.iter_mut().zip(q) {
                *cij += qi * qj;
            }
        }
    }
    c.iter_mut().flatten().for_each(|v| *v /= n as f64);
    let (eig, vecs) = sym_eigen3(c);
    // Smallest eigenvalue's eigenvector, pointing up.
    let mut normal = vecs[2];
    if normal[2] < 0.0 {
        normal = [-normal[0], -normal[1], -normal[2]];
    }
    let d = -(normal[0] * mean[0] + normal[1] * mean[1] + normal[2] * mean[2]);
    Some(Plane {
        normal,
        d,
        eig,
        mean,
    })
}

/// Eigenvalues (descending) and unit eigenvectors of a symmetric 3×3 matrix, by cyclic Jacobi
/// rotations (converges to machine precision in a handful of sweeps for 3×3).
pub(crate) fn sym_eigen3(mut a: [[f64; 3]; 3]) -> ([f64; 3], [[f64; 3]; 3]) {
    let mut v = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for _ in 0..32 {
        let off = a[0][1].abs() + a[0][2].abs() + a[1][2].abs();
        let scale = a[0][0].abs() + a[1][1].abs() + a[2][2].abs();
        if off <= 1e-15 * scale || off == 0.0 {
            break;
        }
        for (p, q) in [(0, 1), (0, 2), (1, 2)] {
            if a[p][q] == 0.0 {
                continue;
            }
            let theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
            let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
            let t = if theta == 0.0 { 1.0 } else { t };
            let c = 1.0 / (t * t + 1.0).sqrt();
            let s = t * c;
            // A ← Jᵀ A J with J the rotation in the (p, q) plane.
            for row in a.iter_mut() {
                let (akp, akq) = (row[p], row[q]);
                row[p] = c * akp - s * akq;
                row[q] = s * akp + c * akq;
            }
            let (rp, rq) = (a[p], a[q]);
            a[p] = std::array::from_fn(|k| c * rp[k] - s * rq[k]);
            a[q] = std::array::from_fn(|k| s * rp[k] + c * rq[k]);
            for row in v.iter_mut() {
                let (vp, vq) = (row[p], row[q]);
                row[p] = c * vp - s * vq;
                row[q] = s * vp + c * vq;
            }
        }
    }
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| a[j][j].total_cmp(&a[i][i]));
    let vals = order.map(|i| a[i][i]);
    let vecs = order.map(|i| [v[0][i], v[1][i], v[2][i]]);
    (vals, vecs)
}

/// Zone model geometry resolved from the config.
struct Czm {
    zone_min: Vec<f32>,
    ring_size: Vec<f32>,
    rings: Vec<usize>,
    sectors: Vec<usize>,
    max_range: f32,
}

impl Czm {
    fn new(cfg: &PatchworkConfig) -> Self {
        let z = cfg.zone_min_ranges_m.len();
        let ring_size = (0..z)
            .map(|i| {
                let hi = if i + 1 < z {
                    cfg.zone_min_ranges_m[i + 1]
                } else {
                    cfg.max_range_m
                };
                (hi - cfg.zone_min_ranges_m[i]) / cfg.zone_rings[i] as f32
            })
            .collect();
        Czm {
            zone_min: cfg.zone_min_ranges_m.clone(),
            ring_size,
            rings: cfg.zone_rings.iter().map(|&n| n as usize).collect(),
            sectors: cfg.zone_sectors.iter().map(|&n| n as usize).collect(),
            max_range: cfg.max_range_m,
        }
    }

    /// (zone, ring within zone, sector) of a point at horizontal range `r`, or None outside.
    fn patch(&self, p: [f32; 3], r: f32, min_range: f32) -> Option<(usize, usize, usize)> {
        if !(r > min_range && r <= self.max_range) {
            return None;
        }
        let zone = self.zone_min.partition_point(|&m| m <= r).saturating_sub(1);
        let ring =
            (((r - self.zone_min[zone]) / self.ring_size[zone]) as usize).min(self.rings[zone] - 1);
        let theta = p[1].atan2(p[0]).rem_euclid(std::f32::consts::TAU);
        let sector = ((theta / (std::f32::consts::TAU / self.sectors[zone] as f32)) as usize)
            .min(self.sectors[zone] - 1);
        Some((zone, ring, sector))
    }
}

/// Per-point ground flags (1 ground) of one frame. `valid[i]` false marks empty range-image
/// cells (never ground); `intensity` on a 0–1 scale, when the sensor gives one, enables
/// reflected-noise removal. `state` carries the adaptive thresholds from frame to frame.
pub fn segment(
    cfg: &PatchworkConfig,
    xyz: &[[f32; 3]],
    valid: Option<&[bool]>,
    intensity: Option<&[f32]>,
    sensor_height_m: f32,
    state: &mut PatchworkState,
    out: &mut Vec<u8>,
) {
    out.clear();
    out.resize(xyz.len(), 0);
    let h = state.sensor_height_m(sensor_height_m);
    let czm = Czm::new(cfg);
    let offsets: Vec<usize> = czm
        .rings
        .iter()
        .zip(&czm.sectors)
        .scan(0usize, |acc, (r, s)| {
            let o = *acc;
            *acc += r * s;
            Some(o)
        })
        .collect();
    let total: usize = czm.rings.iter().zip(&czm.sectors).map(|(r, s)| r * s).sum();
    let mut patches: Vec<Vec<u32>> = vec![Vec::new(); total];
    let rnr_tan = cfg.rnr_elevation_deg.to_radians().tan();
    for (i, &p) in xyz.iter().enumerate() {
        let ok = valid.is_none_or(|v| v.get(i).copied().unwrap_or(false))
            && p.iter().all(|c| c.is_finite());
        if !ok {
            continue;
        }
        let r = (p[0] * p[0] + p[1] * p[1]).sqrt();
        if cfg.rnr {
            if let Some(inten) = intensity.and_then(|v| v.get(i)) {
                let noise = p[2] < rnr_tan * r
                    && (p[2] as f64) < -h - cfg.rnr_depth_m as f64
                    && *inten < cfg.rnr_intensity;
                if noise {
                    continue;
                }
            }
        }
        if let Some((z, ring, s)) = czm.patch(p, r, cfg.min_range_m) {
            patches[offsets[z] + ring * czm.sectors[z] + s].push(i as u32);
        }
    }
    let roi = cfg.rings_of_interest as usize;
    let mut scratch = Scratch::default();
    let mut concentric = 0usize;
    for zone in 0..czm.rings.len() {
        for ring in 0..czm.rings[zone] {
            let mut candidates: Vec<Candidate> = Vec::new();
            let mut ring_flatness: Vec<f64> = Vec::new();
            for sector in 0..czm.sectors[zone] {
                let patch = &mut patches[offsets[zone] + ring * czm.sectors[zone] + sector];
                if patch.len() < cfg.num_min_pts as usize || patch.is_empty() {
                    continue;
                }
                patch.sort_unstable_by_key(|&k| (ordered_key(xyz[k as usize][2]), k));
                let Some(plane) = ground_of_patch(cfg, zone, patch, xyz, h, &mut scratch) else {
                    continue;
                };
                let upright = plane.normal[2] > cfg.uprightness as f64;
                let elevation = plane.mean[2];
                let flatness = plane.eig[2];
                let line = if plane.eig[1] != 0.0 {
                    plane.eig[0] / plane.eig[1]
                } else {
                    f64::MAX
                };
                let heading = plane.normal[0] * plane.mean[0]
                    + plane.normal[1] * plane.mean[1]
                    + plane.normal[2] * plane.mean[2];
                let near = concentric < roi;
                // At most (not below, as published): noise-free ground that set the
                // thresholds to its own mean must pass them again.
                let not_elevated = near && elevation <= state.elevation_thr_m[concentric];
                let flat = near && flatness <= state.flatness_thr_m2[concentric];
                if upright && not_elevated && near {
                    state.elevations[concentric].push_back(elevation);
                    state.flatnesses[concentric].push_back(flatness);
                    ring_flatness.push(flatness);
                }
                let ground = if !upright {
                    false
                } else if !near || not_elevated || flat {
                    // Beyond the rings of interest an upright plane is ground; nearer, its
                    // plane must lie below the sensor (heading outside) as well.
                    !near || heading < 0.0
                } else if heading >= 0.0 {
                    false
                } else {
                    candidates.push(Candidate {
                        flatness,
                        line,
                        ground: std::mem::take(&mut scratch.ground),
                    });
                    continue;
                };
                if ground {
                    for &k in &scratch.ground {
                        out[k as usize] = 1;
                    }
                }
            }
            if !candidates.is_empty() {
                let (m, s) = mean_std(ring_flatness.iter().copied());
                for c in candidates {
                    let revert = cfg.tgr && revert(c.flatness, c.line, c.ground.len(), m, s, cfg);
                    if revert {
                        for &k in &c.ground {
                            out[k as usize] = 1;
                        }
                    }
                }
            }
            concentric += 1;
        }
    }
    state.update(cfg);
}

/// A u32 that orders like the f32 (total order; NaN never reaches here).
fn ordered_key(v: f32) -> u32 {
    let b = v.to_bits();
    if b >> 31 == 1 {
        !b
    } else {
        b | 0x8000_0000
    }
}

/// A near patch refused for elevation and flatness, for the temporal ground revert.
struct Candidate {
    flatness: f64,
    line: f64,
    ground: Vec<u32>,
}

/// Temporal ground revert: flatness close to the ring's accepted patches (sigmoid around
/// mean + 1.5 σ), or a large very flat patch; never a line-like patch.
fn revert(
    flatness: f64,
    line: f64,
    points: usize,
    mean: f64,
    std: f64,
    cfg: &PatchworkConfig,
) -> bool {
    let mu = mean + 1.5 * std;
    let mut p_flat = if mu > 0.0 {
        1.0 / (1.0 + ((flatness - mu) / (mu / 10.0)).exp())
    } else {
        0.0
    };
    let th = cfg.th_dist_m as f64;
    if points > 1500 && flatness < th * th {
        p_flat = 1.0;
    }
    let p_line = if line > 8.0 { 0.0 } else { 1.0 };
    p_line * p_flat > 0.5
}

#[derive(Default)]
struct Scratch {
    /// The patch without vertical-plane points, sorted by height.
    rest: Vec<u32>,
    seeds: Vec<u32>,
    ground: Vec<u32>,
}

/// Seeds of a height-sorted patch: points below the mean height of its lowest `num_lpr`
/// points (in the nearest zone, not counting those below the seed margin) plus `th_seed`.
fn seeds(
    cfg: &PatchworkConfig,
    zone: usize,
    sorted: &[u32],
    xyz: &[[f32; 3]],
    h: f64,
    th_seed: f32,
    out: &mut Vec<u32>,
) {
    out.clear();
    let z = |k: u32| xyz[k as usize][2] as f64;
    let start = if zone == 0 {
        let margin = cfg.seed_margin_sensor_heights as f64 * h;
        sorted.partition_point(|&k| z(k) < margin)
    } else {
        0
    };
    let low = &sorted[start..(start + cfg.num_lpr as usize).min(sorted.len())];
    let lpr = if low.is_empty() {
        0.0
    } else {
        low.iter().map(|&k| z(k)).sum::<f64>() / low.len() as f64
    };
    let limit = lpr + th_seed as f64;
    out.extend(sorted.iter().copied().take_while(|&k| z(k) < limit));
}

/// R-VPF then R-GPF on one height-sorted patch; leaves its ground points in `s.ground` and
/// returns the plane fitted to them.
fn ground_of_patch(
    cfg: &PatchworkConfig,
    zone: usize,
    patch: &[u32],
    xyz: &[[f32; 3]],
    h: f64,
    s: &mut Scratch,
) -> Option<Plane> {
    s.rest.clear();
    s.rest.extend_from_slice(patch);
    if cfg.rvpf && zone == 0 {
        for _ in 0..cfg.num_iter {
            seeds(cfg, zone, &s.rest, xyz, h, cfg.th_seeds_v_m, &mut s.seeds);
            let Some(p) = fit_plane(pts(&s.seeds, xyz)) else {
                break;
            };
            if p.normal[2] >= cfg.uprightness as f64 - 0.1 {
                break;
            }
            let th = cfg.th_dist_v_m as f64;
            s.rest.retain(|&k| p.dist(xyz[k as usize]).abs() >= th);
        }
    }
    seeds(cfg, zone, &s.rest, xyz, h, cfg.th_seeds_m, &mut s.seeds);
    let mut plane = fit_plane(pts(&s.seeds, xyz))?;
    let th = cfg.th_dist_m as f64;
    for _ in 0..cfg.num_iter {
        s.ground.clear();
        s.ground.extend(
            s.rest
                .iter()
                .copied()
                .filter(|&k| plane.dist(xyz[k as usize]) < th),
        );
        match fit_plane(pts(&s.ground, xyz)) {
            Some(p) => plane = p,
            None => return None,
        }
    }
    Some(plane)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jacobi_eigen_matches_a_known_decomposition() {
        // A = R diag(5, 2, 0.1) Rᵀ with R a rotation about (1, 1, 1)/√3 by 0.7 rad.
        let (ax, ang) = ([1.0f64 / 3f64.sqrt(); 3], 0.7f64);
        let (c, s) = (ang.cos(), ang.sin());
        let k = ax;
        let mut r = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                let kron = if i == j { 1.0 } else { 0.0 };
                let cross = match (i, j) {
                    (0, 1) => -k[2],
                    (0, 2) => k[1],
                    (1, 0) => k[2],
                    (1, 2) => -k[0],
                    (2, 0) => -k[1],
                    (2, 1) => k[0],
                    _ => 0.0,
                };
                r[i][j] = c * kron + s * cross + (1.0 - c) * k[i] * k[j];
            }
        }
        let d = [5.0, 2.0, 0.1];
        let mut a = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                a[i][j] = (0..3).map(|m| r[i][m] * d[m] * r[j][m]).sum();
            }
        }
        let (vals, vecs) = sym_eigen3(a);
        for m in 0..3 {
            assert!((vals[m] - d[m]).abs() < 1e-12, "{vals:?}");
            let col = [r[0][m], r[1][m], r[2][m]];
            let dot: f64 = (0..3).map(|i| col[i] * vecs[m][i]).sum();
            assert!((dot.abs() - 1.0).abs() < 1e-12, "vector {m}");
        }
    }

    /// Flat ground at z = -h on a polar grid, plus a 2 m × 2 m × 1.5 m box at (8, 0) and a
    /// wall at x = -15.
    fn scene(h: f32) -> (Vec<[f32; 3]>, Vec<u8>) {
        let (mut xyz, mut truth) = (Vec::new(), Vec::new());
        for ri in 0..300 {
            let r = 3.0 + ri as f32 * 0.25;
            for ai in 0..360 {
                let a = (ai as f32).to_radians();
                let p = [r * a.cos(), r * a.sin(), -h];
                let in_box = (p[0] - 8.0).abs() < 1.0 && p[1].abs() < 1.0;
                if !in_box && p[0] > -15.0 {
                    xyz.push(p);
                    truth.push(1);
                }
            }
        }
        for i in 0..20 {
            for k in 0..15 {
                let y = -1.0 + 0.1 * i as f32;
                let z = -h + 0.1 + 0.1 * k as f32;
                xyz.push([7.0, y, z]);
                truth.push(0);
                xyz.push([-15.0, y * 5.0, z]);
                truth.push(0);
            }
        }
        (xyz, truth)
    }

    #[test]
    fn flat_ground_is_ground_and_obstacles_are_not() {
        let cfg = PatchworkConfig::default();
        let (xyz, truth) = scene(1.73);
        let mut state = PatchworkState::new(&cfg);
        let mut out = Vec::new();
        for frame in 0..2 {
            segment(&cfg, &xyz, None, None, 1.73, &mut state, &mut out);
            let (mut tp, mut fp, mut fn_) = (0, 0, 0);
            for (&o, &t) in out.iter().zip(&truth) {
                match (o, t) {
                    (1, 1) => tp += 1,
                    (1, 0) => fp += 1,
                    (0, 1) => fn_ += 1,
                    _ => {}
                }
            }
            // Ground points at the edges of patches cut by the box or the wall may go, and
            // obstacle points within th_dist of the ground are ground by definition.
            let low_obstacle = xyz
                .iter()
                .zip(&truth)
                .filter(|(p, &t)| t == 0 && p[2] < -1.73 + 0.125)
                .count();
            assert!(fp <= low_obstacle, "frame {frame}: {fp} false positives");
            assert!(fn_ * 100 <= tp, "frame {frame}: {fn_} missed of {tp}");
        }
        // The nearest ring re-estimated the sensor height from the ground it accepted.
        assert!((state.sensor_height_m(0.0) - 1.73).abs() < 1e-3);
    }

    #[test]
    fn tilted_wall_patch_is_not_ground() {
        // A patch that is all vertical wall (normal horizontal) is refused by uprightness.
        let cfg = PatchworkConfig::default();
        let mut xyz = Vec::new();
        for i in 0..30 {
            for k in 0..30 {
                xyz.push([30.0, -1.0 + 0.05 * i as f32, -1.7 + 0.05 * k as f32]);
            }
        }
        let mut state = PatchworkState::new(&cfg);
        let mut out = Vec::new();
        segment(&cfg, &xyz, None, None, 1.73, &mut state, &mut out);
        let ground = out.iter().filter(|&&f| f == 1).count();
        assert_eq!(ground, 0);
    }

    #[test]
    fn reflections_below_the_ground_are_noise() {
        let cfg = PatchworkConfig::default();
        let (mut xyz, _) = scene(1.73);
        let n = xyz.len();
        // Weak returns 1.5 m below the ground, steeply down, 4 m out.
        for a in 0..50 {
            let a = (a as f32 * 7.0).to_radians();
            xyz.push([4.0 * a.cos(), 4.0 * a.sin(), -3.3]);
        }
        let mut inten = vec![0.5f32; n];
        inten.extend(std::iter::repeat_n(0.05, 50));
        let mut state = PatchworkState::new(&cfg);
        let mut out = Vec::new();
        segment(&cfg, &xyz, None, Some(&inten), 1.73, &mut state, &mut out);
        assert!(out[n..].iter().all(|&f| f == 0));
    }

    #[test]
    fn ordered_key_orders_like_the_floats() {
        let v = [
            -3.5f32,
            -0.0,
            0.0,
            1e-30,
            -1e-30,
            2.0,
            -1.73,
            f32::MAX,
            f32::MIN,
        ];
        let mut by_key = v.to_vec();
        by_key.sort_by_key(|&x| ordered_key(x));
        let mut by_cmp = v.to_vec();
        by_cmp.sort_by(f32::total_cmp);
        assert_eq!(by_key, by_cmp);
    }

    #[test]
    fn config_validation() {
        assert!(PatchworkConfig::default().validate().is_ok());
        let bad = PatchworkConfig {
            zone_rings: vec![2, 4],
            ..Default::default()
        };
        assert!(bad.validate().unwrap_err().contains("one entry per zone"));
        let bad = PatchworkConfig {
            th_dist_m: 0.0,
            ..Default::default()
        };
        assert!(bad.validate().unwrap_err().contains("th_dist_m"));
    }
}
