//! Which rotations get labelled: one every `every_m` metres travelled (the paper labels one
//! scan every 10 m to limit redundancy), only complete rotations with a pose whose GNSS
//! variances are both at or under `max_variance_m2` (0.5 m² in the paper).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// `[select]` section.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SelectConfig {
    /// Distance travelled between two labelled scans, metres; 0 labels every rotation that
    /// qualifies. Default 10 (`--every 10m`).
    pub every_m: f64,
    /// Largest σn² and σe² of the pose for a scan to be labelled, m². Default 0.5.
    pub max_variance_m2: f64,
    /// Leave compressed the chunks of an indexed MCAP bag that cannot hold a due rotation
    /// (the labels are the same; false reads every chunk). Default true.
    pub skip_chunks: bool,
}

impl Default for SelectConfig {
    fn default() -> Self {
        SelectConfig {
            every_m: 10.0,
            max_variance_m2: 0.5,
            skip_chunks: true,
        }
    }
}

impl SelectConfig {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.every_m.is_finite() && self.every_m >= 0.0) {
            return Err(format!("every_m = {}, expected ≥ 0 m", self.every_m));
        }
        if !(self.max_variance_m2.is_finite() && self.max_variance_m2 > 0.0) {
            return Err(format!(
                "max_variance_m2 = {}, expected > 0 m²",
                self.max_variance_m2
            ));
        }
        Ok(())
    }
}

/// Parse a distance such as `10m`, `2.5 m`, `0.5km` or `10` (metres).
pub fn parse_distance_m(s: &str) -> Result<f64, String> {
    let t = s.trim();
    let (num, scale) = if let Some(v) = t.strip_suffix("km") {
        (v, 1000.0)
    } else if let Some(v) = t.strip_suffix('m') {
        (v, 1.0)
    } else {
        (t, 1.0)
    };
    match num.trim().parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v * scale),
        _ => Err(format!(
            "distance {s:?}: expected a non-negative number with an optional unit m or km (10m, 0.5km)"
        )),
    }
}

/// Why a candidate rotation was not labelled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SkipReason {
    /// The rotation is partial (first/last of a recording, or cut by dropped packets).
    PartialRotation,
    /// No pose within the configured gap at the rotation's start.
    NoPose,
    /// σn² or σe² above `max_variance_m2`.
    HighVariance,
    /// The pose lies outside the map.
    OutsideMap,
    /// The recording has speeds (CAN or twist) but none within `max_pose_gap_s` of the
    /// rotation, which motion compensation needs (CAN silent).
    NoSpeed,
}

impl SkipReason {
    pub fn as_str(self) -> &'static str {
        match self {
            SkipReason::PartialRotation => "partial_rotation",
            SkipReason::NoPose => "no_pose",
            SkipReason::HighVariance => "high_variance",
            SkipReason::OutsideMap => "outside_map",
            SkipReason::NoSpeed => "no_speed",
        }
    }
}

/// Skip counts by reason.
pub type SkipCounts = BTreeMap<SkipReason, u64>;

/// What is known about a candidate rotation.
#[derive(Debug, Clone, Copy)]
pub struct Candidate {
    pub complete: bool,
    /// Distance travelled at the rotation start, and the pose variances (E, N), when a pose
    /// exists.
    pub pose: Option<(f64, f64, f64)>,
}

/// Distance-based selection state over one recording.
#[derive(Debug, Clone)]
pub struct Selector {
    every_m: f64,
    max_variance_m2: f64,
    last_m: Option<f64>,
}

impl Selector {
    pub fn new(cfg: &SelectConfig) -> Selector {
        Selector {
            every_m: cfg.every_m,
            max_variance_m2: cfg.max_variance_m2,
            last_m: None,
        }
    }

    /// Whether a rotation at travelled distance `dist_m` (None: unknown, no pose) is due for
    /// labelling. Unknown positions are due, so that they are examined and counted.
    pub fn due(&self, dist_m: Option<f64>) -> bool {
        match (dist_m, self.last_m) {
            (_, None) | (None, _) => true,
            (Some(d), Some(last)) => d - last >= self.every_m,
        }
    }

    /// Check a due rotation; on success it becomes the last labelled one.
    pub fn take(&mut self, c: &Candidate) -> Result<(), SkipReason> {
        let Some((dist_m, var_e, var_n)) = c.pose else {
            return Err(SkipReason::NoPose);
        };
        if !c.complete {
            return Err(SkipReason::PartialRotation);
        }
        if !(var_e <= self.max_variance_m2 && var_n <= self.max_variance_m2) {
            return Err(SkipReason::HighVariance);
        }
        self.last_m = Some(dist_m);
        Ok(())
    }
}

/// Distance travelled along a trajectory, linear between samples.
#[derive(Debug, Clone, Default)]
pub struct Odometer {
    stamps_ns: Vec<i64>,
    dist_m: Vec<f64>,
}

impl Odometer {
    /// From time-ordered (stamp, east, north) samples.
    pub fn new(samples: &[(i64, f64, f64)]) -> Odometer {
        let mut stamps_ns = Vec::with_capacity(samples.len());
        let mut dist_m = Vec::with_capacity(samples.len());
        let mut acc = 0.0;
        for (k, s) in samples.iter().enumerate() {
            if k > 0 {
                let p = samples[k - 1];
                acc += ((s.1 - p.1).powi(2) + (s.2 - p.2).powi(2)).sqrt();
            }
            stamps_ns.push(s.0);
            dist_m.push(acc);
        }
        Odometer { stamps_ns, dist_m }
    }

    /// Distance at `t_ns`, None outside the samples.
    pub fn at(&self, t_ns: i64) -> Option<f64> {
        let n = self.stamps_ns.len();
        if n == 0 || t_ns < self.stamps_ns[0] || t_ns > self.stamps_ns[n - 1] {
            return None;
        }
        let i = self.stamps_ns.partition_point(|&s| s <= t_ns);
        if i >= n {
            return Some(self.dist_m[n - 1]);
        }
        let (t0, t1) = (self.stamps_ns[i - 1], self.stamps_ns[i]);
        let f = (t_ns - t0) as f64 / (t1 - t0).max(1) as f64;
        Some(self.dist_m[i - 1] + f * (self.dist_m[i] - self.dist_m[i - 1]))
    }

    /// Total distance, metres.
    pub fn total_m(&self) -> f64 {
        self.dist_m.last().copied().unwrap_or(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distances_parse() {
        assert_eq!(parse_distance_m("10m"), Ok(10.0));
        assert_eq!(parse_distance_m("2.5 m"), Ok(2.5));
        assert_eq!(parse_distance_m("0.5km"), Ok(500.0));
        assert_eq!(parse_distance_m("25"), Ok(25.0));
        assert_eq!(parse_distance_m("0m"), Ok(0.0));
        assert!(parse_distance_m("-1m").is_err());
        assert!(parse_distance_m("ten").is_err());
        assert!(parse_distance_m("5s").is_err());
    }

    #[test]
    fn one_scan_every_ten_metres_at_constant_speed() {
        // 10 m/s, 10 Hz rotations for 10 s: 100 rotations over 100 m → scans at 0, 10, …, 90 m.
        let odo = Odometer::new(&[(0, 0.0, 0.0), (10_000_000_000, 60.0, 80.0)]);
        assert_eq!(odo.total_m(), 100.0);
        let mut sel = Selector::new(&SelectConfig::default());
        let mut taken = vec![];
        for k in 0..100i64 {
            let t = k * 100_000_000;
            let d = odo.at(t);
            if sel.due(d) {
                let c = Candidate {
                    complete: true,
                    pose: d.map(|d| (d, 0.01, 0.01)),
                };
                if sel.take(&c).is_ok() {
                    taken.push(k);
                }
            }
        }
        assert_eq!(taken, (0..10).map(|k| k * 10).collect::<Vec<_>>());
    }

    #[test]
    fn skipped_rotations_do_not_advance_the_selection() {
        let mut sel = Selector::new(&SelectConfig::default());
        let ok = |d| Candidate {
            complete: true,
            pose: Some((d, 0.1, 0.1)),
        };
        assert!(sel.take(&ok(0.0)).is_ok());
        assert!(!sel.due(Some(9.9)));
        assert!(sel.due(Some(10.0)));
        let noisy = Candidate {
            complete: true,
            pose: Some((10.0, 0.6, 0.1)),
        };
        assert_eq!(sel.take(&noisy), Err(SkipReason::HighVariance));
        let partial = Candidate {
            complete: false,
            pose: Some((10.5, 0.1, 0.1)),
        };
        assert_eq!(sel.take(&partial), Err(SkipReason::PartialRotation));
        let lost = Candidate {
            complete: true,
            pose: None,
        };
        assert_eq!(sel.take(&lost), Err(SkipReason::NoPose));
        // Still due: the next good rotation is taken.
        assert!(sel.due(Some(11.0)));
        assert!(sel.take(&ok(11.0)).is_ok());
        assert!(!sel.due(Some(20.0)));
        // The limit is inclusive (σ² ≤ 0.5 m²).
        assert!(sel.take(&ok(21.0)).is_ok());
        let edge = Candidate {
            complete: true,
            pose: Some((40.0, 0.5, 0.5)),
        };
        assert!(sel.take(&edge).is_ok());
    }

    #[test]
    fn odometer_interpolates_and_refuses_outside() {
        let odo = Odometer::new(&[(0, 0.0, 0.0), (10, 3.0, 4.0), (20, 3.0, 10.0)]);
        assert_eq!(odo.at(5), Some(2.5));
        assert_eq!(odo.at(10), Some(5.0));
        assert_eq!(odo.at(15), Some(8.0));
        assert_eq!(odo.at(20), Some(11.0));
        assert_eq!(odo.at(-1), None);
        assert_eq!(odo.at(21), None);
        assert_eq!(Odometer::new(&[]).at(0), None);
    }
}
