//! `map check`: a Lanelet2 validator in the spirit of `lanelet2_validation`. Each finding names
//! the element, where it is (lat/lon) and what was expected; the map itself is not changed.

use std::collections::{HashMap, HashSet};

use serde::Serialize;

use super::lanelet2::RawOsm;
use super::{road, LatLon, MetricFeature, RepairKind, Shape, SourceMap};
use crate::geo::Projector;

/// How bad a finding is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Severity {
    /// The element is wrong: labels near it come from a repair or it is skipped.
    Error,
    /// Suspicious, usually harmless for labels.
    Warning,
    /// Allowed by Lanelet2 but worth knowing (bounds drawn in opposite directions, which the
    /// loader aligns); does not make the exit code 3.
    Info,
}

/// One finding.
#[derive(Debug, Clone, Serialize)]
pub struct Finding {
    pub severity: Severity,
    /// `lanelet 12`, `way 5`, `node 7`.
    pub element: String,
    /// What kind of problem: `invalid_polygon`, `duplicate_id`, …
    pub check: &'static str,
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// What was found, with numbers.
    pub found: String,
    /// What a valid map has instead.
    pub expected: String,
}

/// Thresholds of the checks.
#[derive(Debug, Clone)]
pub struct CheckLimits {
    /// A node farther than this from the box of the lanelets' and areas' nodes is "far
    /// outside the map", metres.
    pub far_m: f64,
    /// Elevation steps between consecutive way nodes steeper than this (rise over run) and
    /// larger than `jump_min_m` are jumps.
    pub max_grade: f64,
    pub jump_min_m: f64,
    /// Bounds of two lanelets within this of each other along their whole length are one
    /// boundary drawn twice (a seam), metres.
    pub seam_m: f64,
    /// Up to this apart along their whole length, they are neighbours with a gap, metres.
    pub gap_max_m: f64,
}

impl Default for CheckLimits {
    fn default() -> Self {
        CheckLimits {
            far_m: 1000.0,
            max_grade: 0.3,
            jump_min_m: 1.0,
            seam_m: 0.05,
            gap_max_m: 0.5,
        }
    }
}

/// Lanelet subtypes of the Lanelet2 tagging spec and Autoware's additions.
const KNOWN_LANELET_SUBTYPES: &[&str] = &[
    "road",
    "highway",
    "play_street",
    "emergency_lane",
    "bus_lane",
    "bicycle_lane",
    "exit",
    "walkway",
    "shared_walkway",
    "crosswalk",
    "stairs",
    "road_shoulder",
    "pedestrian_lane",
];

fn first_point(shape: &Shape) -> Option<LatLon> {
    match shape {
        Shape::Lanelet { left, .. } => left.first().copied(),
        Shape::Polygons(ps) => ps.first()?.first()?.first().copied(),
    }
}

/// Check a Lanelet2 map: `raw` as read, `source` built from it, `features` its projection by
/// `projector`. Findings sorted by severity, then element.
pub fn check(
    raw: &RawOsm,
    source: &SourceMap,
    features: &[MetricFeature],
    projector: &Projector,
    limits: &CheckLimits,
) -> Vec<Finding> {
    let mut out = Vec::new();
    let pos_of: HashMap<&str, LatLon> = source
        .features
        .iter()
        .filter_map(|f| Some((f.id.as_str(), first_point(&f.shape)?)))
        .collect();
    // Where an element is: its first point, else the first node of its first way member.
    let locate = |element: &str| -> LatLon {
        if let Some(p) = pos_of.get(element) {
            return *p;
        }
        let id: Option<i64> = element.rsplit(' ').next().and_then(|s| s.parse().ok());
        let node = |n: &i64| raw.nodes.get(n).map(|n| n.pos);
        id.and_then(|id| {
            if element.starts_with("node") {
                return node(&id);
            }
            if element.starts_with("way") {
                return raw.ways.get(&id)?.iter().find_map(node);
            }
            let (members, _) = raw.relations.get(&id)?;
            members
                .iter()
                .filter_map(|(_, w, _)| raw.ways.get(w))
                .flatten()
                .find_map(node)
        })
        .unwrap_or(LatLon {
            lat_deg: f64::NAN,
            lon_deg: f64::NAN,
        })
    };
    let mut add = |severity, element: String, check, found: String, expected: &str| {
        let p = locate(&element);
        out.push(Finding {
            severity,
            element,
            check,
            lat_deg: p.lat_deg,
            lon_deg: p.lon_deg,
            found,
            expected: expected.to_string(),
        });
    };

    for (kind, id) in &raw.duplicates {
        add(
            Severity::Error,
            format!("{kind} {id}"),
            "duplicate_id",
            format!("{kind} id {id} is used more than once; the last one read is kept"),
            "each node, way and relation id once",
        );
    }
    // References the reader had to skip elements for.
    for r in &source.repairs {
        add(
            Severity::Error,
            r.element.clone(),
            match r.kind {
                RepairKind::UnclosedRing => "unclosed_ring",
                RepairKind::TooFewPoints => "too_few_points",
                _ => "dangling_reference",
            },
            format!("{}; the element is skipped", r.detail),
            "members and nodes that exist in the map, closed area rings",
        );
    }
    // Ways with nodes that are not in the map (those of lanelets are reported above).
    for (w, refs) in sorted(&raw.ways) {
        let missing: Vec<String> = refs
            .iter()
            .filter(|n| !raw.nodes.contains_key(n))
            .map(i64::to_string)
            .collect();
        if !missing.is_empty() {
            add(
                Severity::Warning,
                format!("way {w}"),
                "dangling_reference",
                format!("refers to missing node(s) {}", missing.join(", ")),
                "every nd ref a node of the map",
            );
        }
    }
    // Subtypes.
    for (id, (_, tags)) in &raw.relations {
        if tags.get("type").map(String::as_str) != Some("lanelet") {
            continue;
        }
        match tags.get("subtype") {
            None => add(
                Severity::Warning,
                format!("lanelet {id}"),
                "missing_subtype",
                "no subtype tag (read as road)".into(),
                "a subtype tag (road, highway, crosswalk, walkway, …)",
            ),
            Some(s) if !KNOWN_LANELET_SUBTYPES.contains(&s.as_str()) => add(
                Severity::Warning,
                format!("lanelet {id}"),
                "unknown_subtype",
                format!("subtype {s:?} is not a Lanelet2 or Autoware subtype (read as not road)"),
                "one of road, highway, play_street, emergency_lane, bus_lane, bicycle_lane, exit, walkway, shared_walkway, crosswalk, stairs, road_shoulder, pedestrian_lane",
            ),
            _ => {}
        }
    }
    // Geometry of each lanelet and area: what a repair would have to do.
    for f in features {
        if let super::MetricShape::Lanelet { left, right } = &f.shape {
            if road::bounds_reversed(left, right) {
                add(
                    Severity::Info,
                    f.id.clone(),
                    "inconsistent_bound_direction",
                    "the right bound runs against the left one (aligned on load, as Lanelet2 does)"
                        .into(),
                    "left and right bounds drawn in the same direction",
                );
            }
        }
        for r in road::repair_feature(f).1 {
            let (severity, check, expected) = match r.kind {
                RepairKind::SelfIntersection | RepairKind::InvalidRings => (
                    Severity::Error,
                    "invalid_polygon",
                    "an outline that does not cross itself",
                ),
                RepairKind::DuplicatePoints => (
                    Severity::Warning,
                    "duplicate_points",
                    "no two consecutive equal points",
                ),
                RepairKind::Spike => (
                    Severity::Warning,
                    "spike",
                    "no outline running straight back on itself",
                ),
                _ => (
                    Severity::Error,
                    "degenerate_polygon",
                    "an outline with at least 3 distinct points and positive area",
                ),
            };
            add(severity, r.element, check, r.detail, expected);
        }
    }
    // Nodes far outside the box of the lanelets' and areas' nodes.
    let mut used = HashSet::new();
    for (members, tags) in raw.relations.values() {
        if matches!(
            tags.get("type").map(String::as_str),
            Some("lanelet") | Some("multipolygon")
        ) {
            for (_, w, _) in members {
                used.extend(raw.ways.get(w).into_iter().flatten().copied());
            }
        }
    }
    let metric: HashMap<i64, [f64; 2]> = raw
        .nodes
        .iter()
        .filter_map(|(id, n)| {
            let (e, m) = projector.forward(n.pos.lat_deg, n.pos.lon_deg).ok()?;
            Some((*id, [e, m]))
        })
        .collect();
    let mut bx = [
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    ];
    for p in used.iter().filter_map(|n| metric.get(n)) {
        bx = [
            bx[0].min(p[0]),
            bx[1].min(p[1]),
            bx[2].max(p[0]),
            bx[3].max(p[1]),
        ];
    }
    if bx[0].is_finite() {
        for (id, p) in sorted(&metric) {
            let dx = (bx[0] - p[0]).max(p[0] - bx[2]).max(0.0);
            let dy = (bx[1] - p[1]).max(p[1] - bx[3]).max(0.0);
            let d_m = dx.hypot(dy);
            if d_m > limits.far_m {
                add(
                    Severity::Warning,
                    format!("node {id}"),
                    "node_far_outside",
                    format!("{d_m:.0} m outside the box of the lanelets' and areas' nodes"),
                    &format!("nodes within {} m of the mapped road", limits.far_m),
                );
            }
        }
    }
    neighbours(raw, &metric, limits, &mut add);
    // Elevation jumps along ways.
    for (w, refs) in sorted(&raw.ways) {
        for pair in refs.windows(2) {
            let (Some(a), Some(b)) = (raw.nodes.get(&pair[0]), raw.nodes.get(&pair[1])) else {
                continue;
            };
            let (Some(za), Some(zb)) = (a.ele_m, b.ele_m) else {
                continue;
            };
            let (Some(pa), Some(pb)) = (metric.get(&pair[0]), metric.get(&pair[1])) else {
                continue;
            };
            let run_m = (pa[0] - pb[0]).hypot(pa[1] - pb[1]);
            let rise_m = (zb - za).abs();
            if rise_m > limits.jump_min_m && rise_m > limits.max_grade * run_m {
                add(
                    Severity::Warning,
                    format!("way {w}"),
                    "elevation_jump",
                    format!(
                        "ele changes by {rise_m:.2} m over {run_m:.2} m between nodes {} and {}",
                        pair[0], pair[1]
                    ),
                    &format!(
                        "grades below {:.0} % (or steps under {} m)",
                        100.0 * limits.max_grade,
                        limits.jump_min_m
                    ),
                );
                break;
            }
        }
    }
    out.sort_by(|a, b| (a.severity, &a.element, a.check).cmp(&(b.severity, &b.element, b.check)));
    out
}

/// Largest distance from a vertex of `a` to the polyline `b`, metres.
fn directed_hausdorff_m(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    a.iter()
        .map(|p| {
            b.windows(2)
                .map(|s| seg_dist_m(s[0], s[1], *p))
                .fold(f64::INFINITY, f64::min)
        })
        .fold(0.0, f64::max)
}

fn seg_dist_m(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    let (ab, ap) = ([b[0] - a[0], b[1] - a[1]], [p[0] - a[0], p[1] - a[1]]);
    let len2 = ab[0] * ab[0] + ab[1] * ab[1];
    let t = if len2 > 0.0 {
        ((ap[0] * ab[0] + ap[1] * ab[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (ap[0] - t * ab[0]).hypot(ap[1] - t * ab[1])
}

/// A lanelet bound: (lanelet id, role, way id, metric points, bbox).
type Bound<'a> = (i64, &'a str, i64, Vec<[f64; 2]>, [f64; 4]);

/// Neighbouring lanelets: a bound that runs alongside another lanelet's bound (within
/// `limits.gap_max_m` along its whole length) but is a different way is reported: as a
/// duplicated shared bound when within `limits.seam_m`, else as a gap.
fn neighbours(
    raw: &RawOsm,
    metric: &HashMap<i64, [f64; 2]>,
    limits: &CheckLimits,
    add: &mut impl FnMut(Severity, String, &'static str, String, &str),
) {
    let mut bounds: Vec<Bound> = Vec::new();
    for (id, (members, tags)) in &raw.relations {
        if tags.get("type").map(String::as_str) != Some("lanelet") {
            continue;
        }
        for (_, w, role) in members {
            if role != "left" && role != "right" {
                continue;
            }
            let Some(refs) = raw.ways.get(w) else {
                continue;
            };
            let pts: Vec<[f64; 2]> = refs.iter().filter_map(|n| metric.get(n).copied()).collect();
            if pts.len() < 2 {
                continue;
            }
            let mut bx = [
                f64::INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::NEG_INFINITY,
            ];
            for p in &pts {
                bx = [
                    bx[0].min(p[0]),
                    bx[1].min(p[1]),
                    bx[2].max(p[0]),
                    bx[3].max(p[1]),
                ];
            }
            let role: &str = if role == "left" { "left" } else { "right" };
            bounds.push((*id, role, *w, pts, bx));
        }
    }
    let reach = limits.gap_max_m;
    let mut seen = HashSet::new();
    for i in 0..bounds.len() {
        for j in i + 1..bounds.len() {
            let (a, b) = (&bounds[i], &bounds[j]);
            if a.0 == b.0 || a.2 == b.2 {
                continue;
            }
            let (ba, bb) = (a.4, b.4);
            if ba[0] > bb[2] + reach
                || bb[0] > ba[2] + reach
                || ba[1] > bb[3] + reach
                || bb[1] > ba[3] + reach
            {
                continue;
            }
            // Alongside over the whole length, both ways (not merely touching at an end).
            let d_m = directed_hausdorff_m(&a.3, &b.3).max(directed_hausdorff_m(&b.3, &a.3));
            if d_m > reach || !seen.insert((a.0.min(b.0), a.0.max(b.0))) {
                continue;
            }
            let (check, found, expected) = if d_m <= limits.seam_m {
                (
                    "shared_bound_not_shared_way",
                    format!(
                        "its {} bound (way {}) runs within {d_m:.3} m of lanelet {}'s {} bound (way {}), a different way",
                        a.1, a.2, b.0, b.1, b.2
                    ),
                    "neighbouring lanelets sharing one way as their common bound",
                )
            } else {
                (
                    "gap_between_neighbours",
                    format!(
                        "its {} bound (way {}) runs up to {d_m:.2} m from lanelet {}'s {} bound (way {})",
                        a.1, a.2, b.0, b.1, b.2
                    ),
                    "neighbouring lanelets without a gap (one shared bound)",
                )
            };
            add(
                Severity::Warning,
                format!("lanelet {}", a.0),
                check,
                found,
                expected,
            );
        }
    }
}

fn sorted<V>(m: &HashMap<i64, V>) -> Vec<(i64, &V)> {
    let mut v: Vec<(i64, &V)> = m.iter().map(|(k, v)| (*k, v)).collect();
    v.sort_by_key(|(k, _)| *k);
    v
}
