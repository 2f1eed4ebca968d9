//! Road geometry in the metric CRS: the road area is the union of drivable polygons (so a
//! boundary shared by two adjacent lanelets is not a road edge, and holes such as medians and
//! roundabout islands stay holes); per point, a bucket grid of candidate boundary segments (an
//! R-tree outside the grid) gives the nearest road edge, hence the class and the signed
//! distance.

use ::geo::orient::{Direction, Orient};
use ::geo::{Area, Coord, LineString, MultiPolygon, Polygon, Validation};
use rayon::prelude::*;
use rstar::primitives::{GeomWithData, Line};
use rstar::RTree;

use super::{Class, MapError, MetricFeature, MetricShape, Repair, RepairKind};

/// Answer for one point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Query {
    pub class: Class,
    /// Distance to the nearest road edge in metres: > 0 inside the road area, < 0 outside.
    pub signed_distance_m: f64,
}

type Seg = GeomWithData<Line<[f64; 2]>, u32>;

/// Closed oriented rings (exterior CCW, holes CW) as segments, with ring neighbours, so the
/// side of the nearest feature (edge or vertex) tells inside from outside.
#[derive(Debug, Clone)]
struct EdgeSet {
    start: Vec<[f64; 2]>,
    end: Vec<[f64; 2]>,
    prev: Vec<u32>,
    next: Vec<u32>,
    tree: RTree<Seg>,
    buckets: Buckets,
}

/// Uniform grid over the edges' bounding box (plus a margin); each cell lists every segment
/// that can be nearest to some point of the cell. With `c` the cell centre, `h` its
/// half-diagonal and `d(c)` the distance from `c` to the edges, the nearest segment `s*` of any
/// point `p` in the cell has `dist(c, s*) ≤ dist(p, s*) + h ≤ d(c) + 2h`, so the list of
/// segments within `d(c) + 2h` of `c` is exact. Points outside the grid use the R-tree.
///
/// A cell's list is sorted by `dist(c, s)`: since `dist(p, s) ≥ dist(c, s) − h`, a query
/// stops at the first segment with `dist(c, s) − h` beyond the best distance found, usually
/// after two or three of the list's dozen segments.
#[derive(Debug, Clone, Default)]
struct Buckets {
    origin_m: [f64; 2],
    inv_cell_m: f64,
    nx: usize,
    ny: usize,
    /// Candidates of cell `k` are `ids[offsets[k]..offsets[k + 1]]`; cells row-major (y, x),
    /// each cell's sorted by (distance from the cell centre, id).
    offsets: Vec<u32>,
    ids: Vec<u32>,
    /// Distance from the cell centre to each candidate, metres, parallel to `ids`.
    centre_dist_m: Vec<f64>,
    /// Half-diagonal of a cell plus a rounding slack, metres.
    reach_m: f64,
}

/// Slack for rounding in the early-exit bound, metres (distances here are computed to about
/// 1e-12 m).
const EXIT_SLACK_M: f64 = 1e-6;

/// Cells per segment: cells about a lane width or less, so that a query near an edge (most
/// labelled ground points) scans a handful of candidates; build time stays a fraction of map
/// load (the candidate list is exact at any cell size, only its length changes).
const CELLS_PER_SEGMENT: f64 = 16.0;
/// Grid margin beyond the edges' box, metres (at least two cells): LiDAR ground points and
/// grid cells a few tens of metres outside a map's edges stay off the slower R-tree path.
const MARGIN_M: f64 = 30.0;
/// Upper bound on the number of cells (offsets memory 4 bytes each).
const MAX_CELLS: f64 = 4_000_000.0;

impl Buckets {
    fn build(start: &[[f64; 2]], end: &[[f64; 2]], tree: &RTree<Seg>) -> Buckets {
        if start.is_empty() {
            return Buckets::default();
        }
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for p in start.iter().chain(end) {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        let span = [(hi[0] - lo[0]).max(1e-3), (hi[1] - lo[1]).max(1e-3)];
        let cells = (CELLS_PER_SEGMENT * start.len() as f64).clamp(16.0, MAX_CELLS);
        let mut cell_m = (span[0] * span[1] / cells).sqrt();
        // A thin map (one straight road) must not get millions of cells along its length.
        cell_m = cell_m.max(span[0].max(span[1]) / cells);
        // Margin: queries outside the edges' box but near it stay on the fast path.
        let margin_cells = (MARGIN_M / cell_m).ceil().clamp(2.0, 64.0);
        let origin_m = [lo[0] - margin_cells * cell_m, lo[1] - margin_cells * cell_m];
        let nx = ((span[0] / cell_m).ceil() as usize + 2 * margin_cells as usize).max(1);
        let ny = ((span[1] / cell_m).ceil() as usize + 2 * margin_cells as usize).max(1);
        let half_diag_m = cell_m * std::f64::consts::FRAC_1_SQRT_2;
        let lists: Vec<Vec<(f64, u32)>> = (0..nx * ny)
            .into_par_iter()
            .with_min_len(256)
            .map(|k| {
                let c = [
                    origin_m[0] + ((k % nx) as f64 + 0.5) * cell_m,
                    origin_m[1] + ((k / nx) as f64 + 0.5) * cell_m,
                ];
                let i = tree.nearest_neighbor(&c).map_or(0, |s| s.data as usize);
                let d_m = seg_dist2(start[i], end[i], c).sqrt();
                // Relative and absolute slack for rounding in the distance computations.
                let r_m = (d_m + 2.0 * half_diag_m) * (1.0 + 1e-9) + 1e-9;
                let mut ids: Vec<(f64, u32)> = tree
                    .locate_within_distance(c, r_m * r_m)
                    .map(|s| {
                        let i = s.data as usize;
                        (seg_dist2(start[i], end[i], c).sqrt(), s.data)
                    })
                    .collect();
                ids.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                ids
            })
            .collect();
        let total = lists.iter().map(Vec::len).sum();
        let mut offsets = Vec::with_capacity(lists.len() + 1);
        let mut ids = Vec::with_capacity(total);
        let mut centre_dist_m = Vec::with_capacity(total);
        offsets.push(0u32);
        for l in &lists {
            for &(d, i) in l {
                centre_dist_m.push(d);
                ids.push(i);
            }
            offsets.push(ids.len() as u32);
        }
        Buckets {
            origin_m,
            inv_cell_m: 1.0 / cell_m,
            nx,
            ny,
            offsets,
            ids,
            centre_dist_m,
            reach_m: half_diag_m + EXIT_SLACK_M,
        }
    }

    /// Candidate segments of the cell holding `p` and their distances from the cell centre;
    /// None outside the grid (or non-finite `p`).
    #[inline]
    fn candidates(&self, p: [f64; 2]) -> Option<(&[u32], &[f64])> {
        let u = (p[0] - self.origin_m[0]) * self.inv_cell_m;
        let v = (p[1] - self.origin_m[1]) * self.inv_cell_m;
        // Negated comparisons so NaN falls outside.
        if !(u >= 0.0 && v >= 0.0 && u < self.nx as f64 && v < self.ny as f64) {
            return None;
        }
        let k = (v as usize) * self.nx + u as usize;
        let (a, b) = (*self.offsets.get(k)?, *self.offsets.get(k + 1)?);
        let range = a as usize..b as usize;
        Some((self.ids.get(range.clone())?, self.centre_dist_m.get(range)?))
    }
}

/// Squared distance from `p` to the segment `a`–`b`.
#[inline]
fn seg_dist2(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    let ab = sub(b, a);
    let ap = sub(p, a);
    let len2 = ab[0] * ab[0] + ab[1] * ab[1];
    let t = ((ap[0] * ab[0] + ap[1] * ab[1]) / len2).clamp(0.0, 1.0);
    let (dx, dy) = (ap[0] - t * ab[0], ap[1] - t * ab[1]);
    dx * dx + dy * dy
}

#[inline]
fn cross(u: [f64; 2], v: [f64; 2]) -> f64 {
    u[0] * v[1] - u[1] * v[0]
}

#[inline]
fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

impl EdgeSet {
    fn new(area: &MultiPolygon<f64>) -> EdgeSet {
        let mut s = EdgeSet {
            start: Vec::new(),
            end: Vec::new(),
            prev: Vec::new(),
            next: Vec::new(),
            tree: RTree::new(),
            buckets: Buckets::default(),
        };
        for poly in area {
            for ring in std::iter::once(poly.exterior()).chain(poly.interiors()) {
                let pts: Vec<[f64; 2]> = ring.0.iter().map(|c| [c.x, c.y]).collect();
                let mut pts = dedup(pts);
                if pts.len() > 1 && pts[0] == pts[pts.len() - 1] {
                    pts.pop();
                }
                if pts.len() < 3 {
                    continue;
                }
                let base = s.start.len() as u32;
                let n = pts.len() as u32;
                for k in 0..n {
                    s.start.push(pts[k as usize]);
                    s.end.push(pts[((k + 1) % n) as usize]);
                    s.prev.push(base + (k + n - 1) % n);
                    s.next.push(base + (k + 1) % n);
                }
            }
        }
        let segs: Vec<Seg> = (0..s.start.len())
            .map(|i| GeomWithData::new(Line::new(s.start[i], s.end[i]), i as u32))
            .collect();
        s.tree = RTree::bulk_load(segs);
        s.buckets = Buckets::build(&s.start, &s.end, &s.tree);
        s
    }

    /// Index of the segment nearest to `p` (the lowest index among equally near ones): bucket
    /// candidates, else the R-tree.
    #[inline]
    fn nearest(&self, p: [f64; 2]) -> Option<usize> {
        match self.buckets.candidates(p) {
            Some((ids, centre_dist_m)) => {
                let reach_m = self.buckets.reach_m;
                let (mut best_d2, mut best_d, mut best) = (f64::INFINITY, f64::INFINITY, None);
                for (&i, &dc) in ids.iter().zip(centre_dist_m) {
                    // dist(p, s) ≥ dc − h > best: neither this segment nor a later one (sorted
                    // by dc) can be nearer, or as near.
                    if dc - reach_m > best_d {
                        break;
                    }
                    let d2 = seg_dist2(self.start[i as usize], self.end[i as usize], p);
                    if d2 < best_d2 || (d2 == best_d2 && best.is_some_and(|b| i < b)) {
                        (best_d2, best_d, best) = (d2, d2.sqrt(), Some(i));
                    }
                }
                best.map(|i| i as usize)
            }
            None => self.nearest_tree(p),
        }
    }

    #[inline]
    fn nearest_tree(&self, p: [f64; 2]) -> Option<usize> {
        self.tree.nearest_neighbor(&p).map(|s| s.data as usize)
    }

    fn is_empty(&self) -> bool {
        self.start.is_empty()
    }

    /// Signed distance to the rings (> 0 inside); None without rings.
    #[inline]
    fn signed_distance(&self, p: [f64; 2]) -> Option<f64> {
        let i = self.nearest(p)?;
        Some(self.signed_distance_to(i, p))
    }

    /// Signed distance of `p` to the rings, given the nearest segment `i`.
    #[inline]
    fn signed_distance_to(&self, i: usize, p: [f64; 2]) -> f64 {
        let (a, b) = (self.start[i], self.end[i]);
        let ab = sub(b, a);
        let ap = sub(p, a);
        let len2 = ab[0] * ab[0] + ab[1] * ab[1];
        let t = ((ap[0] * ab[0] + ap[1] * ab[1]) / len2).clamp(0.0, 1.0);
        let q = [a[0] + t * ab[0], a[1] + t * ab[1]];
        // sqrt rather than hypot (a libm call, a tenth of the query): map coordinates are
        // far from overflow.
        let (dx, dy) = (p[0] - q[0], p[1] - q[1]);
        let d = (dx * dx + dy * dy).sqrt();
        let inside = if t <= 0.0 {
            self.inside_at_vertex(self.prev[i] as usize, i, p)
        } else if t >= 1.0 {
            self.inside_at_vertex(i, self.next[i] as usize, p)
        } else {
            cross(ab, ap) >= 0.0
        };
        if inside {
            d
        } else {
            -d
        }
    }

    /// The nearest boundary point is the vertex between segments `inc` and `out`: the
    /// interior near it is the intersection (convex vertex) or union (reflex) of the two
    /// left half-planes, and the straight path from `p` to the vertex crosses no boundary.
    #[inline]
    fn inside_at_vertex(&self, inc: usize, out: usize, p: [f64; 2]) -> bool {
        let (u, v, w) = (self.start[inc], self.start[out], self.end[out]);
        let (d_in, d_out) = (sub(v, u), sub(w, v));
        let left_in = cross(d_in, sub(p, u)) >= 0.0;
        let left_out = cross(d_out, sub(p, v)) >= 0.0;
        if cross(d_in, d_out) >= 0.0 {
            left_in && left_out
        } else {
            left_in || left_out
        }
    }
}

fn dedup(mut pts: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    pts.dedup();
    pts
}

/// Road and do-not-care areas with their edge R-trees.
#[derive(Debug, Clone)]
pub struct RoadMap {
    road_area: MultiPolygon<f64>,
    dont_care_area: MultiPolygon<f64>,
    road: EdgeSet,
    dont_care: EdgeSet,
    /// (min_e, min_n, max_e, max_n) of every feature, metres.
    extent_m: [f64; 4],
    /// Geometric repairs and skips of the build, in feature order.
    repairs: Vec<Repair>,
}

/// Outlines with less area than this, m², have nothing drivable left (a lanelet whose bounds
/// coincide, an area folded flat): skipped.
pub const MIN_AREA_M2: f64 = 1e-6;

/// Ring points without consecutive duplicates (closing point dropped) and without spikes
/// (vertices where the outline runs straight back); counts of both.
fn clean_ring(pts: &[[f64; 2]]) -> (Vec<[f64; 2]>, usize, usize) {
    let mut v = dedup(pts.to_vec());
    if v.len() > 1 && v[0] == v[v.len() - 1] {
        v.pop();
    }
    let dups = pts.len() - v.len() - usize::from(pts.len() > 1 && pts[0] == pts[pts.len() - 1]);
    let mut spikes = 0;
    // Drop a vertex whose two edges are antiparallel (cross ≈ 0, dot < 0) until none is left;
    // dropping one can expose another (a spike drawn with several vertices).
    let mut k = 0;
    while v.len() >= 3 && k < v.len() {
        let n = v.len();
        let (a, b, c) = (v[(k + n - 1) % n], v[k], v[(k + 1) % n]);
        let (u, w) = (sub(b, a), sub(c, b));
        let scale = (u[0].hypot(u[1]) * w[0].hypot(w[1])).max(f64::MIN_POSITIVE);
        let back = a == c || (cross(u, w).abs() <= 1e-9 * scale && u[0] * w[0] + u[1] * w[1] < 0.0);
        if back {
            v.remove(k);
            spikes += 1;
            if v.len() >= 2 && v[(k + v.len() - 1) % v.len()] == v[k % v.len()] {
                v.remove(k % v.len());
            }
            k = k.saturating_sub(1);
        } else {
            k += 1;
        }
    }
    (v, dups, spikes)
}

fn closed(pts: &[[f64; 2]]) -> LineString<f64> {
    let mut ls: LineString<f64> = pts.iter().map(|p| Coord { x: p[0], y: p[1] }).collect();
    ls.close();
    ls
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

type Ring = Vec<[f64; 2]>;

/// True when the right bound runs against the left one (its ends are nearer the left bound's
/// opposite ends); bounds with fewer than 2 points are not reversed.
pub fn bounds_reversed(left: &[[f64; 2]], right: &[[f64; 2]]) -> bool {
    let (Some(&l0), Some(&ln), Some(&r0), Some(&rn)) =
        (left.first(), left.last(), right.first(), right.last())
    else {
        return false;
    };
    left.len() >= 2 && right.len() >= 2 && dist(l0, rn) + dist(ln, r0) < dist(l0, r0) + dist(ln, rn)
}

/// Polygons of one feature, each valid, and what it took: duplicate points and spikes removed,
/// bounds aligned, invalid outlines made valid (as GEOS `make_valid`: the linework noded at its
/// self-intersections and filled even-odd, so a bow tie becomes its two lobes). An element with
/// nothing of positive area left gives no polygon and a skip.
pub fn repair_feature(f: &MetricFeature) -> (Vec<Polygon<f64>>, Vec<Repair>) {
    use ::geo::MakeValid;
    let mut repairs = Vec::new();
    let id = &f.id;
    let mut note = |kind: RepairKind, detail: String| {
        repairs.push(Repair {
            element: id.clone(),
            kind,
            detail,
        })
    };
    let mut dups = 0;
    let mut spikes = 0;
    // Rings: (exterior, holes) per polygon, cleaned.
    let mut rings: Vec<(Ring, Vec<Ring>)> = Vec::new();
    match &f.shape {
        MetricShape::Lanelet { left, right } => {
            let (mut l, mut r) = (dedup(left.clone()), dedup(right.clone()));
            dups += left.len() - l.len() + right.len() - r.len();
            // Bounds drawn against each other (a way shared by lanelets of opposite
            // directions): align them, as Lanelet2's loader does; not a fault of the data.
            if bounds_reversed(&l, &r) {
                r.reverse();
            }
            l.extend(r.iter().rev());
            // Bounds that share an end node meet in a duplicate: not a fault of the data.
            let (ring, _, s) = clean_ring(&dedup(l));
            spikes += s;
            rings.push((ring, vec![]));
        }
        MetricShape::Polygons(ps) => {
            for prs in ps {
                let Some((ext, holes)) = prs.split_first() else {
                    continue;
                };
                let (e, d, s) = clean_ring(ext);
                (dups, spikes) = (dups + d, spikes + s);
                let mut hs = Vec::new();
                for h in holes {
                    let (h, d, s) = clean_ring(h);
                    (dups, spikes) = (dups + d, spikes + s);
                    // A hole with fewer than 3 points cuts nothing.
                    if h.len() >= 3 {
                        hs.push(h);
                    }
                }
                rings.push((e, hs));
            }
        }
    }
    if dups > 0 {
        note(
            RepairKind::DuplicatePoints,
            format!("{dups} consecutive duplicate point(s) removed"),
        );
    }
    if spikes > 0 {
        note(
            RepairKind::Spike,
            format!("{spikes} spike vertex(es) removed"),
        );
    }
    let mut out = Vec::new();
    let mut too_few = 0;
    let mut failed = false;
    for (ext, holes) in rings {
        if ext.len() < 3 {
            too_few += 1;
            continue;
        }
        let poly = Polygon::new(closed(&ext), holes.iter().map(|h| closed(h)).collect());
        match poly.check_validation() {
            Ok(()) => out.push(poly),
            Err(e) => {
                let msg = e.to_string();
                let kind = if msg.contains("self-intersection") {
                    RepairKind::SelfIntersection
                } else {
                    RepairKind::InvalidRings
                };
                match poly.make_valid() {
                    Ok(mp) => {
                        let parts = mp.0.len();
                        let area_m2 = mp.unsigned_area();
                        note(
                            kind,
                            format!("{msg}: made valid into {parts} polygon(s), {area_m2:.2} m²"),
                        );
                        out.extend(mp.0);
                    }
                    Err(err) => {
                        note(
                            RepairKind::Unrepairable,
                            format!("{msg}; repair failed: {err}"),
                        );
                        out.clear();
                        failed = true;
                        break;
                    }
                }
            }
        }
    }
    out.retain(|p| p.unsigned_area() >= MIN_AREA_M2);
    if out.is_empty() && !failed {
        if too_few > 0 {
            note(
                RepairKind::TooFewPoints,
                "outline has fewer than 3 distinct points".into(),
            );
        } else {
            note(
                RepairKind::ZeroArea,
                format!("outline encloses less than {MIN_AREA_M2} m²"),
            );
        }
    }
    (out, repairs)
}

/// Holes narrower than this (mean width 2·area/perimeter) are slivers left where two lanelets'
/// shared boundary is drawn twice with slightly different vertices, not medians or islands:
/// they are dropped so that such a seam is not a road edge.
pub const SLIVER_WIDTH_M: f64 = 0.05;

fn union(polys: &[Polygon<f64>]) -> MultiPolygon<f64> {
    use ::geo::{Area, Euclidean, Length};
    if polys.is_empty() {
        return MultiPolygon::new(vec![]);
    }
    // unary_union picks its fill rule from the first ring's winding: orient all alike.
    let oriented: Vec<Polygon<f64>> = polys.iter().map(|p| p.orient(Direction::Default)).collect();
    let merged = ::geo::unary_union(&oriented).orient(Direction::Default);
    let mut slivers = 0usize;
    let cleaned = merged
        .into_iter()
        .map(|p| {
            let (exterior, interiors) = p.into_inner();
            let kept = interiors
                .into_iter()
                .filter(|ring| {
                    let area = Polygon::new(ring.clone(), vec![]).unsigned_area();
                    let perimeter = Euclidean.length(ring);
                    let wide = perimeter > 0.0 && 2.0 * area / perimeter >= SLIVER_WIDTH_M;
                    slivers += usize::from(!wide);
                    wide
                })
                .collect();
            Polygon::new(exterior, kept)
        })
        .collect();
    if slivers > 0 {
        log::info!("road union: dropped {slivers} sliver holes narrower than {SLIVER_WIDTH_M} m");
    }
    MultiPolygon::new(cleaned)
}

impl RoadMap {
    /// Build from projected features. Errors name the offending element.
    pub fn build(features: &[MetricFeature]) -> Result<RoadMap, MapError> {
        let mut road = Vec::new();
        let mut dont_care = Vec::new();
        let mut extent_m = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        let mut repairs = Vec::new();
        for f in features {
            let (polys, r) = repair_feature(f);
            repairs.extend(r);
            for p in &polys {
                for c in p.exterior().coords() {
                    extent_m[0] = extent_m[0].min(c.x);
                    extent_m[1] = extent_m[1].min(c.y);
                    extent_m[2] = extent_m[2].max(c.x);
                    extent_m[3] = extent_m[3].max(c.y);
                }
            }
            match f.class {
                Class::Road => road.extend(polys),
                Class::DontCare => dont_care.extend(polys),
                Class::NotRoad => {}
            }
        }
        let skipped = repairs.iter().filter(|r| r.kind.is_skip()).count();
        if road.is_empty() {
            return Err(MapError::NoRoad {
                features: features.len(),
                road: 0,
                skipped,
            });
        }
        let road_area = union(&road);
        let dont_care_area = union(&dont_care);
        let road_edges = EdgeSet::new(&road_area);
        if road_edges.is_empty() {
            return Err(MapError::NoRoad {
                features: features.len(),
                road: road.len(),
                skipped,
            });
        }
        Ok(RoadMap {
            road: road_edges,
            dont_care: EdgeSet::new(&dont_care_area),
            road_area,
            dont_care_area,
            extent_m,
            repairs,
        })
    }

    /// Class and signed distance to the nearest road edge of a point (east_m, north_m).
    /// Road wins over do-not-care where both overlap; points on an edge count as road.
    /// A non-finite point is not road at NaN distance.
    #[inline]
    pub fn query(&self, p: [f64; 2]) -> Query {
        if !(p[0].is_finite() && p[1].is_finite()) {
            return Query {
                class: Class::NotRoad,
                signed_distance_m: f64::NAN,
            };
        }
        let sd = self.road.signed_distance(p).unwrap_or(f64::NEG_INFINITY);
        let class = if sd >= 0.0 {
            Class::Road
        } else if self.dont_care.signed_distance(p).is_some_and(|d| d >= 0.0) {
            Class::DontCare
        } else {
            Class::NotRoad
        };
        Query {
            class,
            signed_distance_m: sd,
        }
    }

    /// Classes (as u8) of the points `p0 + k·step`, `k < out.len()`, each equal to
    /// [`Self::query`]`(p).class`. Signed distances are 1-Lipschitz: after one exact query at
    /// distance `reach` from the nearest road edge (and do-not-care edge, when that decides),
    /// the following points closer than `reach` (less a rounding margin) share its class and
    /// are not queried. Ground-truth grids (0.2 m cells, edges metres away) query a few cells
    /// per row instead of all.
    pub fn class_line(&self, p0: [f64; 2], step: [f64; 2], out: &mut [u8]) {
        // Far above the rounding of the distance computations at map coordinates (~1e-10 m).
        const MARGIN_M: f64 = 1e-6;
        let step_m = step[0].hypot(step[1]);
        let n = out.len();
        let mut k = 0;
        while k < n {
            let kf = k as f64;
            let p = [p0[0] + kf * step[0], p0[1] + kf * step[1]];
            if !(p[0].is_finite() && p[1].is_finite()) {
                out[k] = Class::NotRoad as u8;
                k += 1;
                continue;
            }
            let sd = self.road.signed_distance(p).unwrap_or(f64::NEG_INFINITY);
            let (class, reach_m) = if sd >= 0.0 {
                (Class::Road, sd)
            } else {
                match self.dont_care.signed_distance(p) {
                    Some(d) if d >= 0.0 => (Class::DontCare, d.min(-sd)),
                    Some(d) => (Class::NotRoad, (-d).min(-sd)),
                    None => (Class::NotRoad, -sd),
                }
            };
            out[k] = class as u8;
            k += 1;
            // Cells j > k - 1 with (j - k + 1)·step ≤ reach − margin keep both signs.
            let free = reach_m - MARGIN_M;
            if step_m > 0.0 && free > step_m {
                let skip = ((free / step_m).floor() as usize).min(n - k);
                out[k..k + skip].fill(class as u8);
                k += skip;
            } else if step_m == 0.0 && free > 0.0 {
                out[k..].fill(class as u8);
                k = n;
            }
        }
    }

    /// [`Self::query`] over a slice, in parallel (rayon); `out` is resized to `points.len()`.
    pub fn query_batch(&self, points: &[[f64; 2]], out: &mut Vec<Query>) {
        points
            .par_iter()
            .with_min_len(4096)
            .map(|p| self.query(*p))
            .collect_into_vec(out);
    }

    /// Union of the drivable polygons (exterior rings CCW, holes CW).
    pub fn road_area(&self) -> &MultiPolygon<f64> {
        &self.road_area
    }

    /// Union of the do-not-care polygons.
    pub fn dont_care_area(&self) -> &MultiPolygon<f64> {
        &self.dont_care_area
    }

    /// Road edges as segments (start, end), metres.
    pub fn road_edges(&self) -> impl Iterator<Item = ([f64; 2], [f64; 2])> + '_ {
        self.road
            .start
            .iter()
            .copied()
            .zip(self.road.end.iter().copied())
    }

    /// Road area in m².
    pub fn road_area_m2(&self) -> f64 {
        self.road_area.unsigned_area()
    }

    /// Total road edge length in m.
    pub fn edge_length_m(&self) -> f64 {
        self.road_edges().map(|(a, b)| dist(a, b)).sum()
    }

    /// (min_e, min_n, max_e, max_n) of all features, metres.
    pub fn extent_m(&self) -> [f64; 4] {
        self.extent_m
    }

    /// What the build repaired or skipped (the reader's skips are in
    /// [`super::SourceMap::repairs`]).
    pub fn repairs(&self) -> &[Repair] {
        &self.repairs
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Bucket candidates find a segment exactly as near as the R-tree's nearest, inside the
    /// grid, on cell borders and outside it (fallback).
    #[test]
    fn buckets_match_rtree() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut polys = Vec::new();
        for _ in 0..30 {
            let (x, y) = (rng.random_range(-50.0..50.0), rng.random_range(-50.0..50.0));
            let r = rng.random_range(1.0..12.0);
            let n = rng.random_range(3..12);
            let ring: Vec<Coord<f64>> = (0..n)
                .map(|k| {
                    let a = std::f64::consts::TAU * k as f64 / n as f64;
                    let rr = r * rng.random_range(0.5..1.0);
                    Coord {
                        x: x + rr * a.cos(),
                        y: y + rr * a.sin(),
                    }
                })
                .collect();
            polys.push(Polygon::new(LineString::new(ring), vec![]));
        }
        let edges = EdgeSet::new(&union(&polys));
        let b = &edges.buckets;
        assert!(b.nx * b.ny >= 16 && !b.ids.is_empty());
        let cell_m = 1.0 / b.inv_cell_m;
        let mut inside_grid = 0;
        for k in 0..20_000 {
            let mut p = [rng.random_range(-70.0..70.0), rng.random_range(-70.0..70.0)];
            if k % 4 == 0 {
                // On a cell corner.
                p[0] = b.origin_m[0] + (((p[0] - b.origin_m[0]) / cell_m).round()) * cell_m;
                p[1] = b.origin_m[1] + (((p[1] - b.origin_m[1]) / cell_m).round()) * cell_m;
            }
            inside_grid += b.candidates(p).is_some() as usize;
            let i = edges.nearest(p).unwrap();
            let j = edges.nearest_tree(p).unwrap();
            let di = seg_dist2(edges.start[i], edges.end[i], p);
            let dj = seg_dist2(edges.start[j], edges.end[j], p);
            assert!((di.sqrt() - dj.sqrt()).abs() < 1e-12, "{p:?}: {di} vs {dj}");
            let (si, sj) = (
                edges.signed_distance_to(i, p),
                edges.signed_distance_to(j, p),
            );
            if dj > 1e-18 {
                assert_eq!(si > 0.0, sj > 0.0, "{p:?}: {si} vs {sj}");
            }
        }
        assert!(inside_grid > 10_000, "{inside_grid}");
        // Brute force over every segment, same tie rule (lowest index among the nearest):
        // the bucket's early exit may skip only segments that cannot be nearest.
        for k in 0..20_000 {
            let mut p = [rng.random_range(-70.0..70.0), rng.random_range(-70.0..70.0)];
            if k % 4 == 0 {
                // On a segment's end, where segments tie.
                let s = rng.random_range(0..edges.start.len());
                p = edges.start[s];
            }
            let brute = (0..edges.start.len())
                .map(|i| (seg_dist2(edges.start[i], edges.end[i], p), i))
                .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)))
                .map(|(_, i)| i);
            if b.candidates(p).is_some() {
                assert_eq!(edges.nearest(p), brute, "{p:?}");
            }
        }
    }

    #[test]
    fn sliver_between_twice_drawn_boundaries_is_not_a_hole() {
        use ::geo::{polygon, Area};
        // Two 10 m × 1 m lanes whose shared boundary bows ±1 mm differently: a 4 m lens hole.
        let a = polygon![(x: 0.0, y: 0.0), (x: 10.0, y: 0.0), (x: 10.0, y: 1.0), (x: 7.0, y: 1.0),
            (x: 5.0, y: 0.999), (x: 3.0, y: 1.0), (x: 0.0, y: 1.0)];
        let b = polygon![(x: 0.0, y: 1.0), (x: 3.0, y: 1.0), (x: 5.0, y: 1.001), (x: 7.0, y: 1.0),
            (x: 10.0, y: 1.0), (x: 10.0, y: 2.0), (x: 0.0, y: 2.0)];
        let u = union(&[a, b]);
        assert_eq!(u.0.len(), 1);
        assert!(u.0[0].interiors().is_empty(), "{:?}", u.0[0].interiors());
        assert!((u.unsigned_area() - 20.0).abs() < 0.01);
        // A real hole (a 2 m × 2 m island) is kept.
        let ring = polygon![exterior: [(x: 0.0, y: 0.0), (x: 10.0, y: 0.0), (x: 10.0, y: 10.0),
            (x: 0.0, y: 10.0)], interiors: [[(x: 4.0, y: 4.0), (x: 6.0, y: 4.0),
            (x: 6.0, y: 6.0), (x: 4.0, y: 6.0)]]];
        assert_eq!(union(&[ring]).0[0].interiors().len(), 1);
    }
}
