//! Road geometry in the metric CRS: the road area is the union of drivable polygons (so a
//! boundary shared by two adjacent lanelets is not a road edge, and holes such as medians and
//! roundabout islands stay holes); an R-tree over its boundary segments answers, per point,
//! the class and the signed distance to the nearest road edge.

use ::geo::orient::{Direction, Orient};
use ::geo::{Area, Coord, LineString, MultiPolygon, Polygon, Validation};
use rayon::prelude::*;
use rstar::primitives::{GeomWithData, Line};
use rstar::RTree;

use super::{Class, MapError, MetricFeature, MetricShape};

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
        s
    }

    fn is_empty(&self) -> bool {
        self.start.is_empty()
    }

    /// Signed distance to the rings (> 0 inside); None without rings.
    #[inline]
    fn signed_distance(&self, p: [f64; 2]) -> Option<f64> {
        let i = self.tree.nearest_neighbor(&p)?.data as usize;
        let (a, b) = (self.start[i], self.end[i]);
        let ab = sub(b, a);
        let ap = sub(p, a);
        let len2 = ab[0] * ab[0] + ab[1] * ab[1];
        let t = ((ap[0] * ab[0] + ap[1] * ab[1]) / len2).clamp(0.0, 1.0);
        let q = [a[0] + t * ab[0], a[1] + t * ab[1]];
        let d = (p[0] - q[0]).hypot(p[1] - q[1]);
        let inside = if t <= 0.0 {
            self.inside_at_vertex(self.prev[i] as usize, i, p)
        } else if t >= 1.0 {
            self.inside_at_vertex(i, self.next[i] as usize, p)
        } else {
            cross(ab, ap) >= 0.0
        };
        Some(if inside { d } else { -d })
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
}

fn ring_of(id: &str, what: &str, pts: &[[f64; 2]]) -> Result<LineString<f64>, MapError> {
    let mut pts = dedup(pts.to_vec());
    if pts.len() > 1 && pts[0] == pts[pts.len() - 1] {
        pts.pop();
    }
    if pts.len() < 3 {
        return Err(MapError::InvalidGeometry {
            id: id.to_string(),
            problem: format!(
                "{what} has {} distinct point(s), need at least 3",
                pts.len()
            ),
        });
    }
    let mut ls: LineString<f64> = pts.iter().map(|p| Coord { x: p[0], y: p[1] }).collect();
    ls.close();
    Ok(ls)
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Polygons of one feature, checked (no self-intersection, rings closed).
fn polygons_of(f: &MetricFeature) -> Result<Vec<Polygon<f64>>, MapError> {
    let polys = match &f.shape {
        MetricShape::Lanelet { left, right } => {
            if left.len() < 2 || right.len() < 2 {
                return Err(MapError::InvalidGeometry {
                    id: f.id.clone(),
                    problem: format!(
                        "bounds have {} and {} point(s), need at least 2 each",
                        left.len(),
                        right.len()
                    ),
                });
            }
            let (l, mut r) = (left.clone(), right.clone());
            let (l0, ln, r0, rn) = (l[0], l[l.len() - 1], r[0], r[r.len() - 1]);
            // Bounds drawn against each other (one reversed): align them first.
            if dist(l0, rn) + dist(ln, r0) < dist(l0, r0) + dist(ln, rn) {
                r.reverse();
            }
            let ring: Vec<[f64; 2]> = l.iter().chain(r.iter().rev()).copied().collect();
            vec![Polygon::new(
                ring_of(&f.id, "lanelet outline", &ring)?,
                vec![],
            )]
        }
        MetricShape::Polygons(ps) => {
            let mut out = Vec::with_capacity(ps.len());
            for rings in ps {
                let Some((ext, holes)) = rings.split_first() else {
                    continue;
                };
                let ext = ring_of(&f.id, "exterior ring", ext)?;
                let holes = holes
                    .iter()
                    .enumerate()
                    .map(|(k, h)| ring_of(&f.id, &format!("hole {k}"), h))
                    .collect::<Result<Vec<_>, _>>()?;
                out.push(Polygon::new(ext, holes));
            }
            out
        }
    };
    for p in &polys {
        if let Err(e) = p.check_validation() {
            return Err(MapError::InvalidGeometry {
                id: f.id.clone(),
                problem: e.to_string(),
            });
        }
    }
    Ok(polys)
}

fn union(polys: &[Polygon<f64>]) -> MultiPolygon<f64> {
    if polys.is_empty() {
        return MultiPolygon::new(vec![]);
    }
    // unary_union picks its fill rule from the first ring's winding: orient all alike.
    let oriented: Vec<Polygon<f64>> = polys.iter().map(|p| p.orient(Direction::Default)).collect();
    ::geo::unary_union(&oriented).orient(Direction::Default)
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
        for f in features {
            let polys = polygons_of(f)?;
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
        if road.is_empty() {
            return Err(MapError::NoRoad {
                features: features.len(),
                road: 0,
            });
        }
        let road_area = union(&road);
        let dont_care_area = union(&dont_care);
        let road_edges = EdgeSet::new(&road_area);
        if road_edges.is_empty() {
            return Err(MapError::NoRoad {
                features: features.len(),
                road: road.len(),
            });
        }
        Ok(RoadMap {
            road: road_edges,
            dont_care: EdgeSet::new(&dont_care_area),
            road_area,
            dont_care_area,
            extent_m,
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
}
