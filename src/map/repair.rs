//! What was repaired or skipped while reading and building a map, by kind, with element ids.
//!
//! Real maps are drawn by hand or converted: bow-tie lanelets, duplicate nodes, spikes,
//! dangling references. Each element is repaired on its own (made
//! valid as GEOS `make_valid` does) or, when nothing drivable is left of it, skipped; the map is
//! never refused whole unless `[map] strict` asks for it.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use super::MapError;

/// One kind of repair (the element is kept) or skip (it is dropped).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RepairKind {
    /// Consecutive equal points removed.
    DuplicatePoints,
    /// Vertices where the outline doubles back on itself (zero-width spikes) removed.
    Spike,
    /// Self-intersecting outline (a bow tie) made valid: split into its lobes.
    SelfIntersection,
    /// Other invalid rings (hole outside its shell, rings crossing) made valid.
    InvalidRings,
    /// Skipped: fewer than three distinct points.
    TooFewPoints,
    /// Skipped: nothing of positive area left.
    ZeroArea,
    /// Skipped: refers to a node or way that is not in the map, or lacks a bound.
    DanglingReference,
    /// Skipped: a multipolygon ring that does not close.
    UnclosedRing,
    /// Skipped: the repair itself failed (non-finite or extreme coordinates).
    Unrepairable,
}

impl RepairKind {
    pub fn as_str(self) -> &'static str {
        match self {
            RepairKind::DuplicatePoints => "duplicate_points",
            RepairKind::Spike => "spike",
            RepairKind::SelfIntersection => "self_intersection",
            RepairKind::InvalidRings => "invalid_rings",
            RepairKind::TooFewPoints => "too_few_points",
            RepairKind::ZeroArea => "zero_area",
            RepairKind::DanglingReference => "dangling_reference",
            RepairKind::UnclosedRing => "unclosed_ring",
            RepairKind::Unrepairable => "unrepairable",
        }
    }

    /// True when the element is dropped rather than kept.
    pub fn is_skip(self) -> bool {
        matches!(
            self,
            RepairKind::TooFewPoints
                | RepairKind::ZeroArea
                | RepairKind::DanglingReference
                | RepairKind::UnclosedRing
                | RepairKind::Unrepairable
        )
    }
}

/// One repair or skip of one element.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Repair {
    /// `lanelet 45566`, `area -3`, `feature 4`.
    pub element: String,
    pub kind: RepairKind,
    /// What was found, with numbers.
    pub detail: String,
}

impl std::fmt::Display for Repair {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let what = if self.kind.is_skip() {
            "skipped"
        } else {
            "repaired"
        };
        write!(
            f,
            "{}: {what} ({}): {}",
            self.element,
            self.kind.as_str(),
            self.detail
        )
    }
}

/// Repairs and skips by kind: kind → element ids, as `map info --json` and `manifest.json`
/// write them.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RepairSummary {
    pub repaired: BTreeMap<String, Vec<String>>,
    pub skipped: BTreeMap<String, Vec<String>>,
}

impl RepairSummary {
    pub fn of(repairs: &[Repair]) -> RepairSummary {
        let mut s = RepairSummary::default();
        for r in repairs {
            let side = if r.kind.is_skip() {
                &mut s.skipped
            } else {
                &mut s.repaired
            };
            let ids = side.entry(r.kind.as_str().to_string()).or_default();
            if ids.last() != Some(&r.element) {
                ids.push(r.element.clone());
            }
        }
        s
    }

    pub fn is_empty(&self) -> bool {
        self.repaired.is_empty() && self.skipped.is_empty()
    }
}

/// `[map] strict`: refuse a map that needed any repair, naming every element.
pub fn refuse_if_any(repairs: &[Repair]) -> Result<(), MapError> {
    if repairs.is_empty() {
        return Ok(());
    }
    Err(MapError::Strict {
        count: repairs.len(),
        list: repairs
            .iter()
            .map(|r| format!("{}: {} ({})", r.element, r.kind.as_str(), r.detail))
            .collect::<Vec<_>>()
            .join("; "),
    })
}

/// Log every repair at info level (`-v`), one line each.
pub fn log_all(map: &str, repairs: &[Repair]) {
    for r in repairs {
        log::info!("map {map}: {r}");
    }
}
