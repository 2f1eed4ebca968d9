//! The plain types of a sharded run, shared by the config, the dataset's state files and the
//! planner (the `shard` module): the `[shard]` section, `--shard I/N`, and a recording's time
//! window.

use serde::{Deserialize, Serialize};

/// `[shard]` section.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ShardConfig {
    /// With `--shard`, recordings longer than this are cut into equal time windows of at most
    /// this length, each a work unit of its own, seconds; 0 never cuts. Default 600.
    pub window_s: f64,
}

impl Default for ShardConfig {
    fn default() -> Self {
        ShardConfig { window_s: 600.0 }
    }
}

impl ShardConfig {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.window_s.is_finite() && self.window_s >= 0.0) {
            return Err(format!(
                "window_s = {}, expected a duration of 0 or more",
                self.window_s
            ));
        }
        Ok(())
    }
}

/// Shard I of N (1 ≤ I ≤ N), written `I/N` as in `--shard 2/8`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ShardSpec {
    pub index: u32,
    pub count: u32,
}

impl std::str::FromStr for ShardSpec {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("{s:?}: expected I/N with 1 ≤ I ≤ N, e.g. 2/8");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let index: u32 = i.trim().parse().map_err(|_| bad())?;
        let count: u32 = n.trim().parse().map_err(|_| bad())?;
        if index == 0 || index > count {
            return Err(bad());
        }
        Ok(ShardSpec { index, count })
    }
}

impl std::fmt::Display for ShardSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl ShardSpec {
    /// The partial dataset's name: `NAME-shard-02-of-12` (zero-padded so that names sort).
    pub fn dataset_name(&self, name: &str) -> String {
        let w = self.count.to_string().len();
        format!("{name}-shard-{:0w$}-of-{}", self.index, self.count, w = w)
    }
}

/// A time window of a recording: the rotations whose first packet is stamped in
/// `[from_ns, to_ns)`. The first window starts at `i64::MIN` and the last ends at `i64::MAX`,
/// so together they hold every rotation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Window {
    /// 0-based.
    pub index: u32,
    pub count: u32,
    pub from_ns: i64,
    pub to_ns: i64,
}

impl Window {
    pub fn contains(&self, t_ns: i64) -> bool {
        t_ns >= self.from_ns && t_ns < self.to_ns
    }

    pub fn is_last(&self) -> bool {
        self.index + 1 == self.count
    }

    /// Suffix of the unit's id: `~w002of006`.
    pub fn suffix(&self) -> String {
        format!("~w{:03}of{:03}", self.index + 1, self.count)
    }
}

/// The work unit's id: the recording's id, with the window's suffix for a window.
pub fn unit_id(recording: &str, window: Option<&Window>) -> String {
    match window {
        Some(w) => format!("{recording}{}", w.suffix()),
        None => recording.to_string(),
    }
}
