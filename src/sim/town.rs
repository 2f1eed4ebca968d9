//! Procedural towns: lane paths (closed loops and stubs) turned into Lanelet2-style lanelets.
//! Every town is a loop the ego vehicle can drive forever; junctions and roundabouts sit on it.
//! Frame: local metric map frame, x east, y north, metres, origin at the town origin.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

pub type P2 = [f64; 2];

/// Names accepted by [`build_town`], with one line each for `--list`.
pub const TOWNS: [(&str, &str); 4] = [
    ("two_lane", "two opposite lanes on a loop with straights and curves"),
    ("roundabout", "two-lane loop through a roundabout with a central island and two stub arms"),
    ("crossroads", "two-lane loop with a crossroad on one straight and a T-junction on the other"),
    ("busway", "dual carriageway of two-lane one-way roads with a curb-separated bus lane crossing a roundabout island"),
];

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LaneKind {
    Road,
    Bus,
}

/// One lanelet: left and right bounds in driving direction.
#[derive(Debug, Clone)]
pub struct Lanelet {
    pub left: Vec<P2>,
    pub right: Vec<P2>,
    pub kind: LaneKind,
    pub speed_limit_kmh: f64,
}

/// A town: its map (lanelets), the ego route, paths for other traffic and surface features.
#[derive(Debug, Clone)]
pub struct Town {
    pub name: String,
    pub lanelets: Vec<Lanelet>,
    /// Closed ego path (lane centre), sampled about every 1 m.
    pub route: Vec<P2>,
    /// Closed paths driven by other vehicles.
    pub traffic: Vec<Vec<P2>>,
    /// Unmapped asphalt areas (road surface that is not in the map), axis-aligned [min, max].
    pub parking: Vec<[P2; 2]>,
    pub curb_height_m: f64,
    pub sidewalk_width_m: f64,
    /// Speed bump across the road: centre x on the top straight, y range.
    pub bump_x_m: f64,
    pub bump_y_m: [f64; 2],
    /// Ramp on the top straight: x where it starts climbing, length of each part, height.
    pub ramp_x0_m: f64,
    pub ramp_len_m: f64,
    pub ramp_height_m: f64,
    /// y from which the ramp lifts the ground (fades in over 10 m).
    pub ramp_y_m: f64,
}

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum TownError {
    #[error("unknown town {name:?}; known towns: {known}")]
    Unknown { name: String, known: String },
}

struct LaneSpec {
    offset_m: f64,
    width_m: f64,
    kind: LaneKind,
    reversed: bool,
}

/// Build the named town; geometry varies with `seed`.
pub fn build_town(name: &str, seed: u64) -> Result<Town, TownError> {
    use rand::SeedableRng;
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x70776e);
    let w = rng.random_range(3.0..3.75);
    let curb = rng.random_range(0.10..0.15);
    let sidewalk = rng.random_range(1.5..3.0);
    let len = rng.random_range(120.0..200.0);
    let r = rng.random_range(32.0..45.0);
    let island = rng.random_range(8.0..14.0);
    let limit = 50.0;
    let mut lanelets = Vec::new();
    let mut traffic = Vec::new();
    let route;
    let two = |o: f64| {
        vec![
            LaneSpec {
                offset_m: o - w / 2.0,
                width_m: w,
                kind: LaneKind::Road,
                reversed: false,
            },
            LaneSpec {
                offset_m: o + w / 2.0,
                width_m: w,
                kind: LaneKind::Road,
                reversed: true,
            },
        ]
    };
    let one = |o: f64, wd: f64, kind: LaneKind| LaneSpec {
        offset_m: o,
        width_m: wd,
        kind,
        reversed: false,
    };
    let mut road_half = w;
    match name {
        "two_lane" | "crossroads" => {
            let c = stadium(len, r, 0.0, None);
            lanelets.extend(lanelets_along(&c, true, &two(0.0), limit));
            route = resample_closed(&offset_path(&c, true, -w / 2.0), 1.0);
            traffic.push(resample_closed(
                &reversed(&offset_path(&c, true, w / 2.0)),
                1.0,
            ));
            if name == "crossroads" {
                let xc = rng.random_range(-len / 4.0..len / 4.0);
                let cross = resample(&[[xc, -r - 70.0], [xc, r - w]], false, 1.0);
                lanelets.extend(lanelets_along(&cross, false, &two(0.0), limit));
            }
        }
        "roundabout" => {
            let rr = island + w / 2.0;
            let e = stadium(len, r, -w / 2.0, Some(ring_detour(r, rr, -w / 2.0, false)));
            let wb = stadium(len, r, w / 2.0, Some(ring_detour(r, rr, w / 2.0, true)));
            lanelets.extend(lanelets_along(
                &e,
                true,
                &[one(0.0, w, LaneKind::Road)],
                limit,
            ));
            let wrev = reversed(&wb);
            lanelets.extend(lanelets_along(
                &wrev,
                true,
                &[one(0.0, w, LaneKind::Road)],
                limit,
            ));
            for dir in [-1.0, 1.0] {
                let arm = resample(
                    &[
                        [0.0, -r + dir * (rr + w)],
                        [0.0, -r + dir * (rr + w + 50.0)],
                    ],
                    false,
                    1.0,
                );
                lanelets.extend(lanelets_along(&arm, false, &two(0.0), limit));
            }
            route = e;
            traffic.push(wrev);
        }
        "busway" => {
            let median = 2.0;
            let sep = 1.0;
            let wbus = 3.5;
            let rr = island + w;
            let o_ccw = -(median / 2.0 + w);
            let o_cw = median / 2.0 + w;
            let ccw = stadium(len, r, o_ccw, Some(ring_detour(r, rr, o_ccw, false)));
            let cw = reversed(&stadium(len, r, o_cw, Some(ring_detour(r, rr, o_cw, true))));
            let pair = [
                one(-w / 2.0, w, LaneKind::Road),
                one(w / 2.0, w, LaneKind::Road),
            ];
            lanelets.extend(lanelets_along(&ccw, true, &pair, limit));
            lanelets.extend(lanelets_along(&cw, true, &pair, limit));
            let o_bus = -(median / 2.0 + 2.0 * w + sep + wbus / 2.0);
            let yb = -r + o_bus;
            let detour = vec![
                [-(rr + 45.0), yb],
                [-(rr + 12.0), -r],
                [rr + 12.0, -r],
                [rr + 45.0, yb],
            ];
            let bus = stadium(len, r, o_bus, Some(resample(&detour, false, 2.0)));
            lanelets.extend(lanelets_along(
                &bus,
                true,
                &[one(0.0, wbus, LaneKind::Bus)],
                limit,
            ));
            route = resample_closed(&offset_path(&ccw, true, -w / 2.0), 1.0);
            traffic.push(resample_closed(&offset_path(&cw, true, -w / 2.0), 1.0));
            road_half = median / 2.0 + 2.0 * w + sep + wbus;
        }
        _ => {
            return Err(TownError::Unknown {
                name: name.to_string(),
                known: TOWNS.iter().map(|t| t.0).collect::<Vec<_>>().join(", "),
            })
        }
    }
    let parking = vec![[[-20.0, r + road_half], [20.0, r + road_half + 18.0]]];
    Ok(Town {
        name: name.to_string(),
        lanelets,
        route,
        traffic,
        parking,
        curb_height_m: curb,
        sidewalk_width_m: sidewalk,
        bump_x_m: len / 4.0,
        bump_y_m: [r - road_half - 0.5, r + road_half + 0.5],
        ramp_x0_m: -len / 2.0 + 5.0,
        ramp_len_m: (len / 2.0 - 30.0) / 3.0,
        ramp_height_m: 1.0,
        ramp_y_m: r - road_half - 15.0,
    })
}

/// Closed counter-clockwise stadium (straights along x at y = ±(r − offset), semicircles at
/// x = ±len/2), offset positive to the left of travel. `detour` replaces the bottom straight
/// between its first and last x.
fn stadium(len: f64, r: f64, offset: f64, detour: Option<Vec<P2>>) -> Vec<P2> {
    let ro = r - offset;
    let h = len / 2.0;
    let mut pts: Vec<P2> = Vec::new();
    match &detour {
        Some(d) => {
            let (x0, x1) = (d[0][0], d[d.len() - 1][0]);
            pts.extend(resample(&[[-h, -ro], [x0, -ro]], false, 2.0));
            pts.extend(d.iter().copied());
            pts.extend(resample(&[[x1, -ro], [h, -ro]], false, 2.0));
        }
        None => pts.extend(resample(&[[-h, -ro], [h, -ro]], false, 2.0)),
    }
    pts.extend(arc(
        [h, 0.0],
        ro,
        -90f64.to_radians(),
        90f64.to_radians(),
        2.0,
    ));
    pts.extend(resample(&[[h, ro], [-h, ro]], false, 2.0));
    pts.extend(arc(
        [-h, 0.0],
        ro,
        90f64.to_radians(),
        270f64.to_radians(),
        2.0,
    ));
    dedup(&mut pts);
    if pts.len() > 1 && dist(pts[0], pts[pts.len() - 1]) < 1e-6 {
        pts.pop();
    }
    // Coarse resampling before corner cutting rounds joins over several metres, so that lane
    // offsets of up to ~7 m stay free of self-intersections.
    let smooth = chaikin(&resample_closed(&pts, 5.0), 4);
    resample_closed(&smooth, 1.0)
}

/// Path through a roundabout centred at (0, −r), ring lane radius `rr`, counter-clockwise:
/// the eastbound side (`north == false`) passes south of the island, the westbound side north.
/// Returned in eastbound order for the loop at `offset`.
fn ring_detour(r: f64, rr: f64, offset: f64, north: bool) -> Vec<P2> {
    let y = -r + offset;
    let c = [0.0, -r];
    let mut pts = vec![[-(rr + 25.0), y]];
    if north {
        // Travelled westbound: from 160° down to 20° in eastbound order.
        pts.extend(arc(c, rr, 160f64.to_radians(), 20f64.to_radians(), 1.0));
    } else {
        pts.extend(arc(c, rr, 200f64.to_radians(), 340f64.to_radians(), 1.0));
    }
    pts.push([rr + 25.0, y]);
    pts
}

fn dist(a: P2, b: P2) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

fn dedup(p: &mut Vec<P2>) {
    p.dedup_by(|a, b| dist(*a, *b) < 1e-6);
}

fn arc(c: P2, r: f64, a0: f64, a1: f64, step: f64) -> Vec<P2> {
    let n = ((r * (a1 - a0).abs() / step).ceil() as usize).max(2);
    (0..=n)
        .map(|i| {
            let a = a0 + (a1 - a0) * i as f64 / n as f64;
            [c[0] + r * a.cos(), c[1] + r * a.sin()]
        })
        .collect()
}

/// Open polyline resampled at about `step` metres, endpoints kept.
pub fn resample(p: &[P2], closed: bool, step: f64) -> Vec<P2> {
    if closed {
        return resample_closed(p, step);
    }
    let mut out = vec![p[0]];
    for s in p.windows(2) {
        let d = dist(s[0], s[1]);
        let n = ((d / step).ceil() as usize).max(1);
        for i in 1..=n {
            let t = i as f64 / n as f64;
            out.push([
                s[0][0] + (s[1][0] - s[0][0]) * t,
                s[0][1] + (s[1][1] - s[0][1]) * t,
            ]);
        }
    }
    out
}

fn resample_closed(p: &[P2], step: f64) -> Vec<P2> {
    let mut ring = p.to_vec();
    ring.push(p[0]);
    let total: f64 = ring.windows(2).map(|s| dist(s[0], s[1])).sum();
    let n = (total / step).round().max(3.0) as usize;
    let ds = total / n as f64;
    let mut out = Vec::with_capacity(n);
    let (mut seg, mut acc) = (0usize, 0.0);
    for i in 0..n {
        let s = i as f64 * ds;
        while seg + 1 < ring.len() - 1 && acc + dist(ring[seg], ring[seg + 1]) < s {
            acc += dist(ring[seg], ring[seg + 1]);
            seg += 1;
        }
        let l = dist(ring[seg], ring[seg + 1]).max(1e-12);
        let t = ((s - acc) / l).clamp(0.0, 1.0);
        out.push([
            ring[seg][0] + (ring[seg + 1][0] - ring[seg][0]) * t,
            ring[seg][1] + (ring[seg + 1][1] - ring[seg][1]) * t,
        ]);
    }
    out
}

/// Corner cutting on a closed polyline: rounds the joins between arcs and straights.
fn chaikin(p: &[P2], iters: usize) -> Vec<P2> {
    let mut cur = p.to_vec();
    for _ in 0..iters {
        let n = cur.len();
        let mut next = Vec::with_capacity(2 * n);
        for i in 0..n {
            let a = cur[i];
            let b = cur[(i + 1) % n];
            next.push([0.75 * a[0] + 0.25 * b[0], 0.75 * a[1] + 0.25 * b[1]]);
            next.push([0.25 * a[0] + 0.75 * b[0], 0.25 * a[1] + 0.75 * b[1]]);
        }
        cur = next;
    }
    cur
}

pub fn reversed(p: &[P2]) -> Vec<P2> {
    p.iter().rev().copied().collect()
}

/// Offset a polyline sideways (positive = left of travel) using vertex-averaged normals.
pub fn offset_path(p: &[P2], closed: bool, off: f64) -> Vec<P2> {
    let n = p.len();
    (0..n)
        .map(|i| {
            let prev = if i > 0 {
                p[i - 1]
            } else if closed {
                p[n - 1]
            } else {
                p[0]
            };
            let next = if i + 1 < n {
                p[i + 1]
            } else if closed {
                p[0]
            } else {
                p[n - 1]
            };
            let (tx, ty) = (next[0] - prev[0], next[1] - prev[1]);
            let l = (tx * tx + ty * ty).sqrt().max(1e-12);
            [p[i][0] - ty / l * off, p[i][1] + tx / l * off]
        })
        .collect()
}

/// Lanelets along a path, split about every 40 samples (≈ 40 m), sharing end points.
fn lanelets_along(p: &[P2], closed: bool, lanes: &[LaneSpec], limit: f64) -> Vec<Lanelet> {
    let mut out = Vec::new();
    for lane in lanes {
        let mut left = offset_path(p, closed, lane.offset_m + lane.width_m / 2.0);
        let mut right = offset_path(p, closed, lane.offset_m - lane.width_m / 2.0);
        if closed {
            left.push(left[0]);
            right.push(right[0]);
        }
        let n = left.len();
        let pieces = ((n - 1) as f64 / 40.0).ceil().max(1.0) as usize;
        for k in 0..pieces {
            let i0 = k * (n - 1) / pieces;
            let i1 = (k + 1) * (n - 1) / pieces;
            let (mut l, mut r) = (left[i0..=i1].to_vec(), right[i0..=i1].to_vec());
            if lane.reversed {
                std::mem::swap(&mut l, &mut r);
                l.reverse();
                r.reverse();
            }
            out.push(Lanelet {
                left: l,
                right: r,
                kind: lane.kind,
                speed_limit_kmh: limit,
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_town_builds_and_route_is_closed_and_smooth() {
        for (name, _) in TOWNS {
            let t = build_town(name, 7).unwrap();
            assert!(t.lanelets.len() > 8, "{name}");
            let n = t.route.len();
            for i in 0..n {
                let d = dist(t.route[i], t.route[(i + 1) % n]);
                assert!((0.5..1.5).contains(&d), "{name} step {d} at {i}");
            }
        }
        assert!(build_town("nowhere", 1).is_err());
    }

    #[test]
    fn offset_of_straight_line_is_exact() {
        let p = resample(&[[0.0, 0.0], [10.0, 0.0]], false, 1.0);
        let o = offset_path(&p, false, 2.0);
        assert!(o.iter().all(|q| (q[1] - 2.0).abs() < 1e-12));
    }
}
