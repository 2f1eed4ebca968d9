//! The evidential road mapper over a drive (`labeler roadmap`), one rotation at a time:
//! 1. the range image of the rotation; every mass source's per-pixel masses, fused by
//!    Dempster's rule;
//! 2. the points compensated (ctrv, CAN speed and yaw rate at mid-scan) to the scan-start
//!    LiDAR frame;
//! 3. the CAN odometry (an EKF fed speed and yaw-rate messages in time order) advanced to the
//!    rotation's start gives the ego-motion since the previous one;
//! 4. one [`Mapper::step`].

use std::time::Instant;

use crate::evidential::mapper::{GridPoint, Mapper, MapperConfig, StepReport};
use crate::evidential::odometry::{ego_motion, CtrvEkf, EgoMotion};
use crate::evidential::source::MassSource;
use crate::evidential::{fusion, Mass};
use crate::motion::{self, Compensation, Iso3, Speed, YawRate};
use crate::sensor::velodyne::{self, RangeImage, Scan};

/// CAN odometry fed in time order up to each rotation's start.
pub struct CanOdometry<'a> {
    ekf: CtrvEkf,
    speeds: &'a [Speed],
    yaw_rates: &'a [YawRate],
    next_speed: usize,
    next_yaw_rate: usize,
    t_ns: Option<i64>,
    speed_var: f64,
    yaw_rate_var: f64,
}

impl<'a> CanOdometry<'a> {
    pub fn new(cfg: &MapperConfig, speeds: &'a [Speed], yaw_rates: &'a [YawRate]) -> Self {
        CanOdometry {
            ekf: CtrvEkf::new(&cfg.odometry),
            speeds,
            yaw_rates,
            next_speed: 0,
            next_yaw_rate: 0,
            t_ns: None,
            speed_var: cfg.odometry.speed_sigma_mps.powi(2),
            yaw_rate_var: cfg.odometry.yaw_rate_sigma_rps.powi(2),
        }
    }

    /// Feed every message stamped up to `t_ns`, then predict to `t_ns`.
    pub fn advance(&mut self, t_ns: i64) {
        let dt = |ekf: &mut CtrvEkf, from: &mut Option<i64>, to: i64| {
            if let Some(f) = *from {
                if to > f {
                    ekf.predict((to - f) as f64 * 1e-9);
                }
            }
            *from = Some(to.max(from.unwrap_or(to)));
        };
        loop {
            let s = self
                .speeds
                .get(self.next_speed)
                .filter(|s| s.stamp_ns <= t_ns);
            let w = self
                .yaw_rates
                .get(self.next_yaw_rate)
                .filter(|w| w.stamp_ns <= t_ns);
            match (s, w) {
                (Some(s), w) if w.is_none_or(|w| s.stamp_ns <= w.stamp_ns) => {
                    dt(&mut self.ekf, &mut self.t_ns, s.stamp_ns);
                    self.ekf.update_speed(s.speed_mps, self.speed_var);
                    self.next_speed += 1;
                }
                (_, Some(w)) => {
                    dt(&mut self.ekf, &mut self.t_ns, w.stamp_ns);
                    self.ekf.update_yaw_rate(w.yaw_rate_rps, self.yaw_rate_var);
                    self.next_yaw_rate += 1;
                }
                _ => break,
            }
        }
        dt(&mut self.ekf, &mut self.t_ns, t_ns);
    }

    /// (x, y, yaw) of base_link in the odometry frame.
    pub fn pose(&self) -> [f64; 3] {
        self.ekf.pose()
    }
}

/// Value of a time series at `t_ns` (linear between samples, held at the ends); None when empty.
pub fn series_at<T>(
    items: &[T],
    t_ns: i64,
    stamp: impl Fn(&T) -> i64,
    value: impl Fn(&T) -> f64,
) -> Option<f64> {
    let i = items.partition_point(|x| stamp(x) <= t_ns);
    match (i.checked_sub(1).and_then(|k| items.get(k)), items.get(i)) {
        (Some(a), Some(b)) => {
            let (ta, tb) = (stamp(a), stamp(b));
            let w = if tb > ta {
                (t_ns - ta) as f64 / (tb - ta) as f64
            } else {
                0.0
            };
            Some(value(a) + w * (value(b) - value(a)))
        }
        (Some(a), None) => Some(value(a)),
        (None, Some(b)) => Some(value(b)),
        (None, None) => None,
    }
}

/// Fused per-pixel masses of all sources and the per-pixel conflict.
pub fn fuse_sources(per_source: &[Vec<Mass>]) -> (Vec<Mass>, Vec<f32>) {
    let n = per_source.first().map_or(0, Vec::len);
    let mut fused = Vec::with_capacity(n);
    let mut conflict = Vec::with_capacity(n);
    let mut buf = Vec::with_capacity(per_source.len());
    for i in 0..n {
        buf.clear();
        buf.extend(per_source.iter().map(|m| m[i]));
        let (m, k) = fusion::fuse_commonality(&buf);
        fused.push(m);
        conflict.push(k as f32);
    }
    (fused, conflict)
}

/// The mapper over one drive, fed rotation by rotation.
pub struct RoadMapping<'a> {
    sources: &'a [Box<dyn MassSource>],
    speeds: &'a [Speed],
    yaw_rates: &'a [YawRate],
    lidar_in_base: Iso3,
    columns: usize,
    mapper: Mapper,
    odometry: CanOdometry<'a>,
    prev_pose: Option<[f64; 3]>,
    img: Option<RangeImage>,
    comp: Vec<[f64; 3]>,
    /// Seconds spent in masses + compensation, and in the mapper, over all steps.
    pub seconds_masses: f64,
    pub seconds_mapper: f64,
}

/// One mapped rotation.
pub struct MappedRotation {
    pub report: StepReport,
    /// Odometry pose (x, y, yaw) of base_link at the rotation's start.
    pub pose: [f64; 3],
}

impl<'a> RoadMapping<'a> {
    pub fn new(
        cfg: &MapperConfig,
        sources: &'a [Box<dyn MassSource>],
        inputs: &'a motion::Inputs,
        columns: usize,
    ) -> Self {
        RoadMapping {
            sources,
            speeds: &inputs.speeds,
            yaw_rates: &inputs.yaw_rates,
            lidar_in_base: inputs.extrinsics.lidar_in_base,
            columns,
            mapper: Mapper::new(cfg),
            odometry: CanOdometry::new(cfg, &inputs.speeds, &inputs.yaw_rates),
            prev_pose: None,
            img: None,
            comp: Vec::new(),
            seconds_masses: 0.0,
            seconds_mapper: 0.0,
        }
    }

    pub fn mapper(&self) -> &Mapper {
        &self.mapper
    }

    /// Map one complete rotation (steps above).
    pub fn step(&mut self, scan: &Scan) -> MappedRotation {
        let t = Instant::now();
        let img = match self.img.as_mut() {
            Some(i) => {
                i.fill(scan, self.columns);
                &*i
            }
            None => self.img.insert(RangeImage::from_scan(scan, self.columns)),
        };
        let nc = velodyne::CHANNELS.len();
        let per_source: Vec<Vec<Mass>> = {
            use rayon::prelude::*;
            self.sources
                .par_iter()
                .map(|m| m.masses(&img.data, img.rows, img.cols, nc))
                .collect()
        };
        let (fused, _conflict) = fuse_sources(&per_source);
        let mid = scan.start_ns + (scan.end_ns - scan.start_ns) / 2;
        let v = series_at(self.speeds, mid, |x| x.stamp_ns, |x| x.speed_mps).unwrap_or(0.0);
        let w = series_at(self.yaw_rates, mid, |x| x.stamp_ns, |x| x.yaw_rate_rps).unwrap_or(0.0);
        let sweep_s = scan
            .rpm
            .filter(|r| *r > 0.0)
            .map_or(0.1, |r| 60.0 / r as f64);
        motion::compensate_scan(
            Compensation::Ctrv,
            scan,
            sweep_s,
            v,
            w,
            &self.lidar_in_base,
            &mut self.comp,
        );
        let comp = &self.comp;
        let points: Vec<GridPoint> = img
            .cell_point
            .iter()
            .enumerate()
            .filter(|(_, &k)| k != velodyne::NO_POINT)
            .map(|(c, &k)| {
                let p = comp[k as usize];
                GridPoint {
                    x_m: p[0] as f32,
                    y_m: p[1] as f32,
                    z_m: p[2] as f32,
                    mass: fused[c],
                }
            })
            .collect();
        self.seconds_masses += t.elapsed().as_secs_f64();

        let t = Instant::now();
        self.odometry.advance(scan.start_ns);
        let pose = self.odometry.pose();
        let lidar_xy = [self.lidar_in_base.t[0], self.lidar_in_base.t[1]];
        let motion = self
            .prev_pose
            .map_or(EgoMotion::default(), |p| ego_motion(p, pose, lidar_xy));
        self.prev_pose = Some(pose);
        let report = self.mapper.step(&points, motion);
        self.seconds_mapper += t.elapsed().as_secs_f64();
        MappedRotation { report, pose }
    }
}
