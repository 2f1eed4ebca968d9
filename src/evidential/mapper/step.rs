//! The mapper's state across scans and one step of it.

use serde::Serialize;

use super::config::MapperConfig;
use super::conflict::conflict_masses;
use super::grids::{GridPoint, RoadGrid, ScanGrid};
use super::histogram::LogCommonalityHistogram;
use super::reproject::reproject_tracked;
use crate::evidential::odometry::EgoMotion;
use crate::grid::morphology::{label_8connected, max_filter};
use crate::grid::GridSpec;

/// Dempster's rule in f32 on (R, ¬R, Ω) triples, with the conflict K; total conflict gives the
/// vacuous mass and K = 1, as [`super::combine`].
#[inline]
pub(super) fn combine_f32(a: [f32; 3], b: [f32; 3]) -> ([f32; 3], f32) {
    let k = a[0] * b[1] + a[1] * b[0];
    let norm = 1.0 - k;
    if norm <= 0.0 {
        return ([0.0, 0.0, 1.0], 1.0);
    }
    let inv = 1.0 / norm;
    (
        [
            (a[0] * b[0] + a[0] * b[2] + a[2] * b[0]) * inv,
            (a[1] * b[1] + a[1] * b[2] + a[2] * b[1]) * inv,
            a[2] * b[2] * inv,
        ],
        k,
    )
}

/// A road obstacle: one cluster of the filtered obstacle map (sensor frame, metres; the extent
/// spans the cells' edges).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GridObject {
    /// Id in the cluster map (1-based).
    pub id: u32,
    pub cells: u32,
    pub centroid_x_m: f64,
    pub centroid_y_m: f64,
    pub min_x_m: f64,
    pub max_x_m: f64,
    pub min_y_m: f64,
    pub max_y_m: f64,
    /// Mean m_obs(O) over the cluster's cells (the filter's added cells count with their own,
    /// usually 0).
    pub mean_m_obs: f64,
}

/// What one [`Mapper::step`] did.
#[derive(Debug, Clone, Default, Serialize)]
pub struct StepReport {
    pub objects: Vec<GridObject>,
    /// Points projected into a cell.
    pub points_used: usize,
    /// Points with z in range outside the grid's extent.
    pub points_outside: usize,
    /// Points with z outside [z_min_m, z_max_m].
    pub points_z_rejected: usize,
    /// Points with non-finite coordinates or an invalid mass.
    pub points_invalid: usize,
    /// Cells that received ≥ 1 point.
    pub scan_cells: usize,
    /// Cells with m_obs(O) above the threshold (before the maximum filter).
    pub obstacle_cells: usize,
    /// Cells of the kept clusters (after the maximum filter).
    pub cluster_cells: usize,
    /// RoadGrid cells reset because m_displaced(D) was above the threshold.
    pub displaced_cells: usize,
    /// Mean Dempster conflict K of the fusion over the scan cells outside clusters (0 when none).
    pub conflict_mean: f64,
}

/// The mapper's state across scans.
pub struct Mapper {
    cfg: MapperConfig,
    spec: GridSpec,
    road: RoadGrid,
    spare: RoadGrid,
    scan: ScanGrid,
    hist: LogCommonalityHistogram,
    m_obs: Vec<f32>,
    obs: Vec<u8>,
    dilated: Vec<u8>,
    clusters: Vec<u32>,
    /// Scan cells touched last step (to reset the ScanGrid sparsely).
    last_touched: Vec<u32>,
    /// Where each RoadGrid cell's content sits off its centre (see [`reproject_tracked`]).
    offset_m: Vec<[f32; 2]>,
    spare_offset_m: Vec<[f32; 2]>,
}

impl Mapper {
    /// An empty (vacuous, unobserved) RoadGrid. `cfg` is expected validated.
    pub fn new(cfg: &MapperConfig) -> Mapper {
        let spec = cfg.spec();
        let n = spec.rows * spec.cols;
        Mapper {
            cfg: *cfg,
            spec,
            road: RoadGrid::vacuous(spec),
            spare: RoadGrid::vacuous(spec),
            scan: ScanGrid::vacuous(spec),
            hist: LogCommonalityHistogram::new(spec),
            m_obs: vec![0.0; n],
            obs: vec![0; n],
            dilated: vec![0; n],
            clusters: vec![0; n],
            last_touched: Vec::new(),
            offset_m: vec![[0.0; 2]; n],
            spare_offset_m: Vec::with_capacity(n),
        }
    }

    /// One scan: reproject RoadGrid(t−1) by `motion`, ScanGrid from `points`, conflicts, moved-object removal,
    /// ObsMap → max filter → 8-connected labelling → clusters, fusion into RoadGrid(t).
    pub fn step(&mut self, points: &[GridPoint], motion: EgoMotion) -> StepReport {
        let cfg = self.cfg;
        let spec = self.spec;
        // RoadGrid(t−1) in the new frame.
        reproject_tracked(
            &self.road,
            &self.offset_m,
            motion,
            &mut self.spare,
            &mut self.spare_offset_m,
        );
        std::mem::swap(&mut self.road, &mut self.spare);
        std::mem::swap(&mut self.offset_m, &mut self.spare_offset_m);

        // ScanGrid(t): reset last scan's cells, histogram the new points.
        for &i in &self.last_touched {
            let i = i as usize;
            self.scan.road[i] = 0.0;
            self.scan.not_road[i] = 0.0;
            self.scan.omega[i] = 1.0;
            self.scan.points[i] = 0;
            self.scan.mean_z_m[i] = 0.0;
            self.m_obs[i] = 0.0;
            self.obs[i] = 0;
        }
        self.hist.clear();
        let counts = self.hist.accumulate(points, cfg.z_min_m, cfg.z_max_m);
        let mut report = StepReport {
            points_used: counts.used,
            points_outside: counts.outside,
            points_z_rejected: counts.z_rejected,
            points_invalid: counts.invalid,
            scan_cells: self.hist.touched.len(),
            ..StepReport::default()
        };

        // Per scan cell: masses, conflicts, moved-object removal, obstacle map.
        for &t in &self.hist.touched {
            let i = t as usize;
            let m = self.hist.cell_mass(i);
            let n = self.hist.points[i];
            let mean_z = self.hist.z_sum_m[i] / f64::from(n);
            self.scan.road[i] = m.road as f32;
            self.scan.not_road[i] = m.not_road as f32;
            self.scan.omega[i] = m.omega as f32;
            self.scan.points[i] = n;
            self.scan.mean_z_m[i] = mean_z as f32;
            self.road.points[i] = n;
            self.road.observed[i] = 1;
            let (m_obs, m_disp) = conflict_masses(&self.road.mass(i), &m, mean_z, cfg.nu, cfg.xi_m);
            if m_disp > cfg.displaced_threshold {
                self.road.reset(i);
                report.displaced_cells += 1;
            }
            self.m_obs[i] = m_obs as f32;
            if m_obs > cfg.obstacle_threshold {
                self.obs[i] = 1;
                report.obstacle_cells += 1;
            }
        }

        // Clusters of the dilated obstacle map.
        if report.obstacle_cells > 0 {
            max_filter(
                &self.obs,
                spec.rows,
                spec.cols,
                cfg.max_filter_cells,
                &mut self.dilated,
            );
            let n = label_8connected(&self.dilated, spec.rows, spec.cols, &mut self.clusters);
            report.objects = self.cluster_objects(n);
            report.cluster_cells = report.objects.iter().map(|o| o.cells as usize).sum();
            // Cluster cells are vacuous in the ScanGrid (only scan cells can be non-vacuous).
            for &t in &self.hist.touched {
                let i = t as usize;
                if self.clusters[i] != 0 {
                    self.scan.road[i] = 0.0;
                    self.scan.not_road[i] = 0.0;
                    self.scan.omega[i] = 1.0;
                }
            }
        } else if self.clusters.iter().any(|&c| c != 0) {
            self.clusters.iter_mut().for_each(|c| *c = 0);
        }

        // RoadGrid(t) = RoadGrid(t−1) ⊕ ScanGrid(t).
        let (mut k_sum, mut k_n) = (0.0f64, 0usize);
        for &t in &self.hist.touched {
            let i = t as usize;
            if self.clusters[i] != 0 {
                continue;
            }
            let a = [self.road.road[i], self.road.not_road[i], self.road.omega[i]];
            let b = [self.scan.road[i], self.scan.not_road[i], self.scan.omega[i]];
            let (m, k) = combine_f32(a, b);
            self.road.road[i] = m[0];
            self.road.not_road[i] = m[1];
            self.road.omega[i] = m[2];
            k_sum += f64::from(k);
            k_n += 1;
        }
        report.conflict_mean = if k_n > 0 { k_sum / k_n as f64 } else { 0.0 };
        self.last_touched.clear();
        self.last_touched.extend_from_slice(&self.hist.touched);
        report
    }

    /// Objects of the `n` labelled clusters; clusters under `min_cluster_cells` are removed
    /// from the cluster map and the remaining ones renumbered 1, 2, … in raster order.
    pub(super) fn cluster_objects(&mut self, n: u32) -> Vec<GridObject> {
        struct Acc {
            cells: u32,
            sx: f64,
            sy: f64,
            min_r: usize,
            max_r: usize,
            min_c: usize,
            max_c: usize,
            m_obs: f64,
        }
        let spec = self.spec;
        let mut acc: Vec<Acc> = (0..n)
            .map(|_| Acc {
                cells: 0,
                sx: 0.0,
                sy: 0.0,
                min_r: usize::MAX,
                max_r: 0,
                min_c: usize::MAX,
                max_c: 0,
                m_obs: 0.0,
            })
            .collect();
        for (i, &id) in self.clusters.iter().enumerate() {
            if id == 0 {
                continue;
            }
            let (r, c) = (i / spec.cols, i % spec.cols);
            let [x, y] = spec.cell_centre_sensor(r, c);
            let a = &mut acc[id as usize - 1];
            a.cells += 1;
            a.sx += x;
            a.sy += y;
            a.min_r = a.min_r.min(r);
            a.max_r = a.max_r.max(r);
            a.min_c = a.min_c.min(c);
            a.max_c = a.max_c.max(c);
            a.m_obs += f64::from(self.m_obs[i]);
        }
        let mut remap = vec![0u32; n as usize + 1];
        let mut objects = Vec::new();
        let half = 0.5 * spec.resolution_m;
        for (k, a) in acc.iter().enumerate() {
            if (a.cells as usize) < self.cfg.min_cluster_cells {
                continue;
            }
            let id = objects.len() as u32 + 1;
            remap[k + 1] = id;
            // Row 0 is the largest x, column 0 the largest y.
            let [x_hi, y_hi] = spec.cell_centre_sensor(a.min_r, a.min_c);
            let [x_lo, y_lo] = spec.cell_centre_sensor(a.max_r, a.max_c);
            let cells = f64::from(a.cells);
            objects.push(GridObject {
                id,
                cells: a.cells,
                centroid_x_m: a.sx / cells,
                centroid_y_m: a.sy / cells,
                min_x_m: x_lo - half,
                max_x_m: x_hi + half,
                min_y_m: y_lo - half,
                max_y_m: y_hi + half,
                mean_m_obs: a.m_obs / cells,
            });
        }
        if objects.len() != n as usize {
            for c in self.clusters.iter_mut() {
                *c = remap[*c as usize];
            }
        }
        objects
    }

    pub fn road_grid(&self) -> &RoadGrid {
        &self.road
    }

    /// Last ScanGrid (after object cells were reset).
    pub fn scan_grid(&self) -> &ScanGrid {
        &self.scan
    }

    /// Row-major, 0 = no cluster.
    pub fn cluster_map(&self) -> &[u32] {
        &self.clusters
    }
}
