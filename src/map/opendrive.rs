//! OpenDRIVE 1.4–1.8 reader (`.xodr`): every lane of every lane section becomes one classified
//! polygon feature, tessellated from the road's reference line.
//!
//! Read: `header/geoReference` (the CRS of the inertial x/y, a PROJ string, EPSG code or WKT the
//! project's projections accept) and `header/offset` (1.6+: projected = offset + R(hdg)·inertial);
//! per `road`: `planView` (`line`, `arc`, `spiral` by Fresnel integrals, `poly3`, `paramPoly3`
//! with `pRange` `arcLength` or `normalized`), `lanes/laneOffset`, `laneSection`s with their
//! `left`/`right` lanes (`width` polynomials accumulated outward from the lane-offset line, or
//! `border` polynomials: the outer edge's t from the reference line, ASAM 1.8.1 §11.6.2; `width`
//! wins where a lane has both); `junction`s (their connecting
//! roads are ordinary roads; a connection naming a missing road is an error). Elevation,
//! superelevation, lane heights, objects and signals do not change the 2-D road area: ignored.
//! Lane types become classes by `[map] opendrive_road_types` / `opendrive_dont_care_types`
//! (case-insensitive); every other type is not road.
//!
//! Borders are sampled at shared stations per lane section (neighbouring lanes share their border
//! exactly) until every border deviates from its chord by at most [`CHORD_TOLERANCE_M`].
//!
//! False origin: LGSVL and CARLA write `+x_0`/`+y_0` (the origin's UTM easting/northing) but give
//! x/y relative to `lat_0`/`lon_0`. `[map] opendrive_false_origin = "auto"` drops `+x_0`/`+y_0`
//! when the map's reference lines lie nearer (0, 0) than the false origin; `keep` / `drop` force.
//! LGSVL's BorregasAve.xodr is also turned a quarter turn against its geoReference (its x runs
//! south): `<offset hdg="-1.5707963"/>` in its header places it on its Lanelet2 twin.

use std::collections::{BTreeMap, BTreeSet};
use std::f64::consts::PI;

use quick_xml::events::Event;
use quick_xml::Reader;

use super::{ClassRules, Feature, LatLon, MapError, MapFormat, Shape, SourceMap};
use crate::geo::Projector;

/// Largest distance between a tessellated border and the exact border, metres.
pub const CHORD_TOLERANCE_M: f64 = 0.02;
/// Lane stretches narrower than this are gaps (lanes opening from or closing to zero width).
pub const MIN_LANE_WIDTH_M: f64 = 1e-3;
/// Chord error allowed at the probes (quarter points of a step): the rest of the tolerance
/// covers the error between probes.
const PROBE_TOLERANCE_M: f64 = 0.8 * CHORD_TOLERANCE_M;
/// Longest tessellation step, metres: keeps the chord test from stepping over wiggles.
const MAX_STEP_M: f64 = 10.0;
/// Stations per lane section at most: the depth limit alone allows 2^40 when no chord ever
/// meets the tolerance (a width polynomial with a coefficient of 1e19 did that); real maps
/// need a few hundred (10 m steps at most: 8192 covers an 80 km section).
const MAX_STATIONS: usize = 8192;
/// Strip outlines with more points than this are halved before the validity check, which is
/// quadratic in the outline's length (geo 0.33): pieces share their cut stations, and the
/// road union joins them again.
const MAX_CHECKED_RING: usize = 1024;

// ---------------------------------------------------------------------------------------------
// XML → a small element tree.

#[derive(Debug, Default)]
struct El {
    name: String,
    attrs: Vec<(String, String)>,
    children: Vec<El>,
    text: String,
}

impl El {
    fn get(&self, key: &str) -> Option<&str> {
        self.attrs
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }
    fn child(&self, name: &str) -> Option<&El> {
        self.children.iter().find(|c| c.name == name)
    }
    fn all<'a>(&'a self, name: &'a str) -> impl Iterator<Item = &'a El> + 'a {
        self.children.iter().filter(move |c| c.name == name)
    }
}

fn odr_err(context: impl Into<String>, element: impl Into<String>, problem: String) -> MapError {
    MapError::OpenDrive {
        context: context.into(),
        element: element.into(),
        problem,
    }
}

/// The innermost open `<road>`'s id, for errors in the XML itself.
fn open_road(stack: &[El]) -> String {
    stack
        .iter()
        .rev()
        .find(|e| e.name == "road")
        .map(|r| format!("road {}", r.get("id").unwrap_or("?")))
        .unwrap_or_else(|| "document".into())
}

fn parse_tree(bytes: &[u8]) -> Result<El, MapError> {
    let text = std::str::from_utf8(bytes).map_err(|e| MapError::Xml {
        offset: e.valid_up_to() as u64,
        message: "not UTF-8".into(),
    })?;
    let mut reader = Reader::from_str(text);
    reader.config_mut().trim_text(true);
    let mut stack: Vec<El> = Vec::new();
    let mut root: Option<El> = None;
    let xml_err = |stack: &[El], offset: u64, message: String| {
        odr_err(
            open_road(stack),
            "XML",
            format!("at byte {offset}: {message}"),
        )
    };
    loop {
        let event = reader
            .read_event()
            .map_err(|e| xml_err(&stack, reader.error_position(), e.to_string()))?;
        let offset = reader.buffer_position();
        let start = |e: &quick_xml::events::BytesStart<'_>, stack: &[El]| -> Result<El, MapError> {
            let mut attrs = Vec::new();
            for a in e.attributes() {
                let a = a.map_err(|err| xml_err(stack, offset, err.to_string()))?;
                let v = a
                    .normalized_value(quick_xml::XmlVersion::Implicit1_0)
                    .map_err(|err| xml_err(stack, offset, err.to_string()))?;
                attrs.push((a.key.as_ref().to_string(), v.into_owned()));
            }
            Ok(El {
                name: e.name().as_ref().to_string(),
                attrs,
                ..El::default()
            })
        };
        match event {
            Event::Start(e) => {
                let el = start(&e, &stack)?;
                stack.push(el);
            }
            Event::Empty(e) => {
                let el = start(&e, &stack)?;
                match stack.last_mut() {
                    Some(p) => p.children.push(el),
                    None => root = root.or(Some(el)),
                }
            }
            Event::End(_) => {
                let Some(el) = stack.pop() else {
                    return Err(xml_err(
                        &stack,
                        offset,
                        "end tag without a start tag".into(),
                    ));
                };
                match stack.last_mut() {
                    Some(p) => p.children.push(el),
                    None => root = root.or(Some(el)),
                }
            }
            Event::Text(t) => {
                if let Some(p) = stack.last_mut() {
                    p.text
                        .push_str(&t.xml_content(quick_xml::XmlVersion::Implicit1_0));
                }
            }
            Event::CData(t) => {
                if let Some(p) = stack.last_mut() {
                    p.text.push_str(&t.into_inner());
                }
            }
            Event::GeneralRef(r) => {
                if let Some(p) = stack.last_mut() {
                    let s = match &*r {
                        "amp" => "&",
                        "lt" => "<",
                        "gt" => ">",
                        "quot" => "\"",
                        "apos" => "'",
                        _ => "",
                    };
                    p.text.push_str(s);
                }
            }
            Event::Eof => break,
            _ => {}
        }
    }
    if let Some(open) = stack.last() {
        return Err(odr_err(
            open_road(&stack),
            "XML",
            format!("<{}> is not closed at the end of the file", open.name),
        ));
    }
    root.ok_or_else(|| odr_err("document", "XML", "has no root element".into()))
}

// ---------------------------------------------------------------------------------------------
// Numbers.

fn num(el: &El, key: &str, ctx: &str, what: &str) -> Result<f64, MapError> {
    let v = el
        .get(key)
        .ok_or_else(|| odr_err(ctx, what, format!("attribute {key:?} is missing")))?;
    let x: f64 = v.trim().parse().map_err(|_| {
        odr_err(
            ctx,
            what,
            format!("attribute {key} = {v:?} is not a number"),
        )
    })?;
    if !x.is_finite() {
        return Err(odr_err(
            ctx,
            what,
            format!("attribute {key} = {v:?} is not finite"),
        ));
    }
    Ok(x)
}

fn num_or(el: &El, key: &str, default: f64, ctx: &str, what: &str) -> Result<f64, MapError> {
    if el.get(key).is_some() {
        num(el, key, ctx, what)
    } else {
        Ok(default)
    }
}

/// A cubic a + b·ds + c·ds² + d·ds³ starting at `s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cubic {
    pub s: f64,
    pub a: f64,
    pub b: f64,
    pub c: f64,
    pub d: f64,
}

impl Cubic {
    fn at(&self, ds: f64) -> f64 {
        self.a + ds * (self.b + ds * (self.c + ds * self.d))
    }
    fn read(el: &El, s_key: &str, ctx: &str, what: &str) -> Result<Cubic, MapError> {
        Ok(Cubic {
            s: num(el, s_key, ctx, what)?,
            a: num(el, "a", ctx, what)?,
            b: num(el, "b", ctx, what)?,
            c: num(el, "c", ctx, what)?,
            d: num(el, "d", ctx, what)?,
        })
    }
}

/// The piece of a piecewise cubic holding `s` (the last starting at or before it), at `s`.
fn piecewise(pieces: &[Cubic], s: f64) -> Option<f64> {
    let k = pieces.partition_point(|p| p.s <= s);
    let p = pieces.get(k.saturating_sub(1))?;
    Some(p.at(s - p.s))
}

// ---------------------------------------------------------------------------------------------
// Plan view.

/// Fresnel integrals (C(x), S(x)) = ∫₀ˣ (cos, sin)(π t²/2) dt: power series for |x| ≤ 1.5, the
/// continued fraction of erfc beyond (Numerical Recipes §6.9), to ~1e-15.
pub fn fresnel(x: f64) -> (f64, f64) {
    let ax = x.abs();
    let (c, s) = if ax < 1e-150 {
        (ax, 0.0)
    } else if ax <= 1.5 {
        // C = Σ (-1)^k (π/2)^(2k) x^(4k+1) / ((4k+1)(2k)!), S likewise with odd powers.
        let f = PI / 2.0 * ax * ax;
        let (mut c, mut s) = (0.0, 0.0);
        let mut term = ax; // (π/2)^n x^(2n+1) / n!
        for n in 0..60 {
            let add = term / (2 * n + 1) as f64;
            let sign = if (n / 2) % 2 == 0 { 1.0 } else { -1.0 };
            if n % 2 == 0 {
                c += sign * add;
            } else {
                s += sign * add;
            }
            term *= f / (n + 1) as f64;
            if term < 1e-18 * (c.abs() + s.abs()) {
                break;
            }
        }
        (c, s)
    } else {
        type Cx = (f64, f64);
        let mul = |a: Cx, b: Cx| (a.0 * b.0 - a.1 * b.1, a.0 * b.1 + a.1 * b.0);
        let inv = |a: Cx| {
            let d = a.0 * a.0 + a.1 * a.1;
            (a.0 / d, -a.1 / d)
        };
        let pix2 = PI * ax * ax;
        let mut b: Cx = (1.0, -pix2);
        let mut cc: Cx = (1e300, 0.0);
        let mut d = inv(b);
        let mut h = d;
        let mut n = -1.0;
        for _ in 2..200 {
            n += 2.0;
            let a = -n * (n + 1.0);
            b = (b.0 + 4.0, b.1);
            d = inv((a * d.0 + b.0, a * d.1 + b.1));
            let q = inv(cc);
            cc = (b.0 + a * q.0, b.1 + a * q.1);
            let del = mul(cc, d);
            h = mul(h, del);
            if (del.0 - 1.0).abs() + del.1.abs() < 1e-16 {
                break;
            }
        }
        h = mul((ax, -ax), h);
        let e = mul(((0.5 * pix2).cos(), (0.5 * pix2).sin()), h);
        let cs = mul((0.5, 0.5), (1.0 - e.0, -e.1));
        (cs.0, cs.1)
    };
    if x < 0.0 {
        (-c, -s)
    } else {
        (c, s)
    }
}

/// The shape of one plan-view geometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Curve {
    Line,
    Arc {
        curvature: f64,
    },
    Spiral {
        curv_start: f64,
        curv_end: f64,
    },
    /// v(u) = a + b·u + c·u² + d·u³ in the local frame, u along the start heading.
    Poly3 {
        a: f64,
        b: f64,
        c: f64,
        d: f64,
    },
    /// (u, v)(p) cubics; p runs over [0, length] (`arcLength`) or [0, 1] (`normalized`).
    ParamPoly3 {
        u: [f64; 4],
        v: [f64; 4],
        normalized: bool,
    },
}

/// One `planView/geometry`: a curve from (x, y) with heading `hdg` over [s, s + length].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geometry {
    pub s: f64,
    pub x: f64,
    pub y: f64,
    pub hdg: f64,
    pub length: f64,
    pub curve: Curve,
}

fn cubic(k: &[f64; 4], p: f64) -> f64 {
    k[0] + p * (k[1] + p * (k[2] + p * k[3]))
}
fn dcubic(k: &[f64; 4], p: f64) -> f64 {
    k[1] + p * (2.0 * k[2] + p * 3.0 * k[3])
}

/// 5-point Gauss–Legendre nodes and weights on [-1, 1].
const GL5: [(f64, f64); 5] = [
    (0.0, 0.568_888_888_888_888_9),
    (-0.538_469_310_105_683_1, 0.478_628_670_499_366_5),
    (0.538_469_310_105_683_1, 0.478_628_670_499_366_5),
    (-0.906_179_845_938_664, 0.236_926_885_056_189_1),
    (0.906_179_845_938_664, 0.236_926_885_056_189_1),
];

/// ∫₀ᵘ f by composite 5-point Gauss–Legendre on pieces of at most 1 unit.
fn integrate(u: f64, f: impl Fn(f64) -> f64) -> f64 {
    let n = (u.abs().ceil() as usize).clamp(1, 100_000);
    let h = u / n as f64;
    let mut sum = 0.0;
    for i in 0..n {
        let mid = (i as f64 + 0.5) * h;
        for (x, w) in GL5 {
            sum += w * f(mid + 0.5 * h * x);
        }
    }
    sum * 0.5 * h
}

impl Geometry {
    /// (x, y, heading) at `ds` ∈ [0, length] from the start.
    pub fn pose(&self, ds: f64) -> [f64; 3] {
        let (sh, ch) = self.hdg.sin_cos();
        let local = |u: f64, v: f64, heading: f64| {
            [
                self.x + ch * u - sh * v,
                self.y + sh * u + ch * v,
                self.hdg + heading,
            ]
        };
        match self.curve {
            Curve::Line => local(ds, 0.0, 0.0),
            Curve::Arc { curvature } => arc(self.x, self.y, self.hdg, curvature, ds),
            Curve::Spiral {
                curv_start,
                curv_end,
            } => spiral(self, curv_start, (curv_end - curv_start) / self.length, ds),
            Curve::Poly3 { a, b, c, d } => {
                let k = [a, b, c, d];
                let speed = |u: f64| dcubic(&k, u).hypot(1.0);
                // Arc length → u by Newton on L(u) = ∫₀ᵘ √(1 + v'²).
                let mut u = ds;
                for _ in 0..30 {
                    let step = (integrate(u, speed) - ds) / speed(u);
                    u -= step;
                    if step.abs() < 1e-12 {
                        break;
                    }
                }
                local(u, cubic(&k, u), dcubic(&k, u).atan())
            }
            Curve::ParamPoly3 { u, v, normalized } => {
                let p = if normalized { ds / self.length } else { ds };
                let (du, dv) = (dcubic(&u, p), dcubic(&v, p));
                local(cubic(&u, p), cubic(&v, p), dv.atan2(du))
            }
        }
    }
}

fn arc(x: f64, y: f64, hdg: f64, k: f64, ds: f64) -> [f64; 3] {
    let h1 = hdg + k * ds;
    if (k * ds).abs() < 1e-9 {
        // Chord of a nearly straight arc, exact to O((k·ds)²·ds).
        let hm = hdg + 0.5 * k * ds;
        return [x + ds * hm.cos(), y + ds * hm.sin(), h1];
    }
    [
        x + (h1.sin() - hdg.sin()) / k,
        y + (hdg.cos() - h1.cos()) / k,
        h1,
    ]
}

/// A clothoid with curvature k0 + c·t: ∫ exp(iθ), θ = h + k0 t + c t²/2 = φ + sign(c)·(π/2)u²
/// with u = a(t + k0/c), a = √(|c|/π); so the position is exp(iφ)/a · (ΔC + i·sign(c)·ΔS).
fn spiral(g: &Geometry, k0: f64, c: f64, ds: f64) -> [f64; 3] {
    let theta = g.hdg + k0 * ds + 0.5 * c * ds * ds;
    if c.abs() * g.length.powi(3) < 1e-9 {
        let p = arc(g.x, g.y, g.hdg, k0, ds);
        return [p[0], p[1], theta];
    }
    let a = (c.abs() / PI).sqrt();
    let (u0, u1) = (a * k0 / c, a * (ds + k0 / c));
    if u0.abs().max(u1.abs()) > 1e4 {
        // Nearly an arc far from the clothoid's origin: Fresnel differences would cancel.
        let re = integrate(ds, |t| (g.hdg + k0 * t + 0.5 * c * t * t).cos());
        let im = integrate(ds, |t| (g.hdg + k0 * t + 0.5 * c * t * t).sin());
        return [g.x + re, g.y + im, theta];
    }
    let ((c0, s0), (c1, s1)) = (fresnel(u0), fresnel(u1));
    let (dc, dsn) = (c1 - c0, c.signum() * (s1 - s0));
    let phi = g.hdg - k0 * k0 / (2.0 * c);
    let (sp, cp) = phi.sin_cos();
    [
        g.x + (cp * dc - sp * dsn) / a,
        g.y + (sp * dc + cp * dsn) / a,
        theta,
    ]
}

fn read_geometry(el: &El, ctx: &str, k: usize) -> Result<Geometry, MapError> {
    let what = format!("planView/geometry {k}");
    let length = num(el, "length", ctx, &what)?;
    if length < 0.0 {
        return Err(odr_err(ctx, &what, format!("length {length} is negative")));
    }
    let shape = el
        .children
        .first()
        .ok_or_else(|| odr_err(ctx, &what, "has no line/arc/spiral/poly3/paramPoly3".into()))?;
    let w = format!("{what} <{}>", shape.name);
    let curve = match shape.name.as_str() {
        "line" => Curve::Line,
        "arc" => Curve::Arc {
            curvature: num(shape, "curvature", ctx, &w)?,
        },
        "spiral" => Curve::Spiral {
            curv_start: num(shape, "curvStart", ctx, &w)?,
            curv_end: num(shape, "curvEnd", ctx, &w)?,
        },
        "poly3" => Curve::Poly3 {
            a: num(shape, "a", ctx, &w)?,
            b: num(shape, "b", ctx, &w)?,
            c: num(shape, "c", ctx, &w)?,
            d: num(shape, "d", ctx, &w)?,
        },
        "paramPoly3" => {
            let mut u = [0.0; 4];
            let mut v = [0.0; 4];
            for (i, l) in ["a", "b", "c", "d"].iter().enumerate() {
                u[i] = num(shape, &format!("{l}U"), ctx, &w)?;
                v[i] = num(shape, &format!("{l}V"), ctx, &w)?;
            }
            let normalized = match shape.get("pRange").unwrap_or("normalized") {
                "normalized" => true,
                "arcLength" => false,
                other => {
                    return Err(odr_err(
                        ctx,
                        &w,
                        format!("pRange {other:?} is neither \"arcLength\" nor \"normalized\""),
                    ))
                }
            };
            Curve::ParamPoly3 { u, v, normalized }
        }
        other => {
            return Err(odr_err(
                ctx,
                &what,
                format!("<{other}> is not line, arc, spiral, poly3 or paramPoly3"),
            ))
        }
    };
    Ok(Geometry {
        s: num(el, "s", ctx, &what)?,
        x: num(el, "x", ctx, &what)?,
        y: num(el, "y", ctx, &what)?,
        hdg: num(el, "hdg", ctx, &what)?,
        length,
        curve,
    })
}

// ---------------------------------------------------------------------------------------------
// Roads and lanes.

/// One lane of a lane section: `width` (accumulated outward) or `border` (outer edge's t from the
/// reference line) cubics, s relative to the section start.
#[derive(Debug, Clone)]
pub struct Lane {
    pub id: i64,
    pub kind: String,
    pub widths: Vec<Cubic>,
    pub borders: Vec<Cubic>,
}

#[derive(Debug, Clone)]
pub struct LaneSection {
    pub s: f64,
    /// Ids 1, 2, … outward.
    pub left: Vec<Lane>,
    /// Ids -1, -2, … outward.
    pub right: Vec<Lane>,
}

/// One `road` as plain data.
#[derive(Debug, Clone)]
pub struct Road {
    pub id: String,
    /// `junction` attribute, None for -1.
    pub junction: Option<String>,
    pub length: f64,
    pub plan: Vec<Geometry>,
    pub lane_offsets: Vec<Cubic>,
    pub sections: Vec<LaneSection>,
}

impl Road {
    /// Reference-line (x, y, heading) at `s`.
    pub fn pose(&self, s: f64) -> [f64; 3] {
        let k = self.plan.partition_point(|g| g.s <= s).saturating_sub(1);
        let g = &self.plan[k];
        g.pose((s - g.s).clamp(0.0, g.length))
    }

    /// Lateral position t of every border of `section` at `s`: lane-offset line, then left lanes
    /// outward, then right lanes outward.
    fn border_ts(&self, section: &LaneSection, s: f64, out: &mut Vec<f64>) {
        out.clear();
        let t0 = piecewise(&self.lane_offsets, s).unwrap_or(0.0);
        out.push(t0);
        let ds = s - section.s;
        for (lanes, sign) in [(&section.left, 1.0), (&section.right, -1.0)] {
            let mut t = t0;
            for lane in lanes {
                t = if let Some(w) = piecewise(&lane.widths, ds) {
                    t + sign * w
                } else if let Some(b) = piecewise(&lane.borders, ds) {
                    b
                } else {
                    t
                };
                out.push(t);
            }
        }
    }

    /// Border points (x, y) at `s`.
    fn border_points(&self, section: &LaneSection, s: f64, ts: &mut Vec<f64>) -> Vec<[f64; 2]> {
        let [x, y, h] = self.pose(s);
        let (sh, ch) = h.sin_cos();
        self.border_ts(section, s, ts);
        ts.iter().map(|t| [x - sh * t, y + ch * t]).collect()
    }

    /// Stations of section `k` such that every border's chord error is ≤ [`CHORD_TOLERANCE_M`],
    /// with the border points at each.
    pub fn tessellate(&self, k: usize) -> Vec<(f64, Vec<[f64; 2]>)> {
        let sec = &self.sections[k];
        let s0 = sec.s;
        let s1 = self.sections.get(k + 1).map_or(self.length, |n| n.s);
        // Stations where a plan-view geometry starts (heading may jump there). Where a lane
        // offset, width or border piece starts the lateral profile may kink: those are probed
        // and become stations only where the chord misses them (LGSVL writes a C1 spline of
        // width pieces every metre, which needs no station per piece).
        let within = |v: &mut Vec<f64>| {
            v.retain(|s| *s > s0 + 1e-9 && *s < s1 - 1e-9);
            v.sort_by(f64::total_cmp);
            v.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
        };
        let mut breaks: Vec<f64> = self.plan.iter().map(|g| g.s).collect();
        within(&mut breaks);
        breaks.insert(0, s0);
        breaks.push(s1);
        let mut kinks: Vec<f64> = self.lane_offsets.iter().map(|p| p.s).collect();
        for l in sec.left.iter().chain(&sec.right) {
            kinks.extend(l.widths.iter().chain(&l.borders).map(|p| s0 + p.s));
        }
        within(&mut kinks);
        let mut ts = Vec::new();
        let mut out = vec![(s0, self.border_points(sec, s0, &mut ts))];
        for w in breaks.windows(2) {
            let pb = self.border_points(sec, w[1], &mut ts);
            let pa = out.last().expect("starts with s0").1.clone();
            self.refine(sec, &kinks, (w[0], &pa), (w[1], pb), 0, &mut ts, &mut out);
        }
        out
    }

    #[allow(clippy::too_many_arguments)]
    fn refine(
        &self,
        sec: &LaneSection,
        kinks: &[f64],
        (sa, pa): (f64, &[[f64; 2]]),
        (sb, pb): (f64, Vec<[f64; 2]>),
        depth: u32,
        ts: &mut Vec<f64>,
        out: &mut Vec<(f64, Vec<[f64; 2]>)>,
    ) {
        let misses = |s: f64, ts: &mut Vec<f64>| {
            let p = self.border_points(sec, s, ts);
            p.iter()
                .zip(pa.iter().zip(&pb))
                .any(|(q, (a, b))| seg_dist(*a, *b, *q) > PROBE_TOLERANCE_M)
        };
        let lo = kinks.partition_point(|&k| k <= sa + 1e-9);
        let hi = kinks.partition_point(|&k| k < sb - 1e-9);
        let at = if depth >= 40 || out.len() >= MAX_STATIONS {
            None
        } else if let Some(&k) = kinks
            .get(lo..hi) // empty, not reversed, when sb - sa < 2e-9
            .unwrap_or_default()
            .iter()
            .find(|&&k| misses(k, ts))
        {
            Some(k)
        } else if sb - sa > MAX_STEP_M
            || [0.25, 0.5, 0.75]
                .iter()
                .any(|f| misses(sa + f * (sb - sa), ts))
        {
            Some(0.5 * (sa + sb))
        } else {
            None
        };
        match at {
            Some(sm) => {
                let pm = self.border_points(sec, sm, ts);
                self.refine(sec, kinks, (sa, pa), (sm, pm.clone()), depth + 1, ts, out);
                self.refine(sec, kinks, (sm, &pm), (sb, pb), depth + 1, ts, out);
            }
            None => out.push((sb, pb)),
        }
    }
}

fn seg_dist(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy)
}

fn read_lanes(side: Option<&El>, sign: i64, ctx: &str, sec: usize) -> Result<Vec<Lane>, MapError> {
    let mut lanes = Vec::new();
    let Some(side) = side else {
        return Ok(lanes);
    };
    for el in side.all("lane") {
        let what = format!("laneSection {sec} lane");
        let id_text = el.get("id").unwrap_or("");
        let id: i64 = id_text.trim().parse().map_err(|_| {
            odr_err(
                ctx,
                &what,
                format!("attribute id = {id_text:?} is not an integer"),
            )
        })?;
        let what = format!("laneSection {sec} lane {id}");
        if id.signum() != sign {
            return Err(odr_err(
                ctx,
                &what,
                format!(
                    "id {id} in <{}>: left lanes have positive ids, right lanes negative",
                    if sign > 0 { "left" } else { "right" }
                ),
            ));
        }
        let read = |name: &str| -> Result<Vec<Cubic>, MapError> {
            let mut v = el
                .all(name)
                .map(|w| Cubic::read(w, "sOffset", ctx, &format!("{what} <{name}>")))
                .collect::<Result<Vec<_>, _>>()?;
            v.sort_by(|a, b| a.s.total_cmp(&b.s));
            Ok(v)
        };
        let kind = el.get("type").unwrap_or("none").to_string();
        let (widths, borders) = (read("width")?, read("border")?);
        if widths.is_empty() && borders.is_empty() && !kind.eq_ignore_ascii_case("none") {
            return Err(odr_err(
                ctx,
                &what,
                format!("type {kind:?} has neither <width> nor <border>"),
            ));
        }
        lanes.push(Lane {
            id,
            kind,
            widths,
            borders,
        });
    }
    lanes.sort_by_key(|l| l.id.abs());
    if let Some(w) = lanes.windows(2).find(|w| w[0].id == w[1].id) {
        return Err(odr_err(
            ctx,
            format!("laneSection {sec} lane {}", w[0].id),
            "id appears twice".into(),
        ));
    }
    Ok(lanes)
}

fn read_road(el: &El) -> Result<Road, MapError> {
    let id = el.get("id").unwrap_or("?").to_string();
    let ctx = format!("road {id}");
    let ctx = ctx.as_str();
    if el.get("id").is_none() {
        return Err(odr_err(ctx, "road", "attribute \"id\" is missing".into()));
    }
    let length = num(el, "length", ctx, "road")?;
    let junction = el
        .get("junction")
        .map(str::trim)
        .filter(|j| *j != "-1" && !j.is_empty())
        .map(String::from);
    let plan_el = el
        .child("planView")
        .ok_or_else(|| odr_err(ctx, "planView", "is missing".into()))?;
    let mut plan = plan_el
        .all("geometry")
        .enumerate()
        .map(|(k, g)| read_geometry(g, ctx, k))
        .collect::<Result<Vec<_>, _>>()?;
    if plan.is_empty() {
        return Err(odr_err(ctx, "planView", "has no <geometry>".into()));
    }
    plan.sort_by(|a, b| a.s.total_cmp(&b.s));
    let lanes_el = el
        .child("lanes")
        .ok_or_else(|| odr_err(ctx, "lanes", "is missing".into()))?;
    let mut lane_offsets = lanes_el
        .all("laneOffset")
        .map(|o| Cubic::read(o, "s", ctx, "lanes/laneOffset"))
        .collect::<Result<Vec<_>, _>>()?;
    lane_offsets.sort_by(|a, b| a.s.total_cmp(&b.s));
    let mut sections = Vec::new();
    for (k, sec) in lanes_el.all("laneSection").enumerate() {
        let s = num(sec, "s", ctx, &format!("laneSection {k}"))?;
        sections.push(LaneSection {
            s,
            left: read_lanes(sec.child("left"), 1, ctx, k)?,
            right: read_lanes(sec.child("right"), -1, ctx, k)?,
        });
    }
    if sections.is_empty() {
        return Err(odr_err(ctx, "lanes", "has no <laneSection>".into()));
    }
    if let Some(k) = (0..sections.len()).find(|&k| sections[k].s > length + 1e-6) {
        return Err(odr_err(
            ctx,
            format!("laneSection {k}"),
            format!(
                "s = {} is beyond the road's length {length} m",
                sections[k].s
            ),
        ));
    }
    if let Some(k) = (1..sections.len()).find(|&k| sections[k].s < sections[k - 1].s) {
        return Err(odr_err(
            ctx,
            format!("laneSection {k}"),
            format!(
                "s = {} is before the previous section's s = {}",
                sections[k].s,
                sections[k - 1].s
            ),
        ));
    }
    // Lateral polynomials that leave the road's neighbourhood are damage, not geometry: their
    // strips would span kilometres and make the road union crawl.
    let offset_ends = |k: usize| lane_offsets.get(k + 1).map_or(length, |n| n.s);
    for (k, p) in lane_offsets.iter().enumerate() {
        check_lateral(p, offset_ends(k) - p.s, ctx, "<laneOffset>")?;
    }
    for (k, sec) in sections.iter().enumerate() {
        let sec_len = sections.get(k + 1).map_or(length, |n| n.s) - sec.s;
        for lane in sec.left.iter().chain(&sec.right) {
            for (name, pieces) in [("width", &lane.widths), ("border", &lane.borders)] {
                for (i, p) in pieces.iter().enumerate() {
                    let end = pieces.get(i + 1).map_or(sec_len, |n| n.s);
                    let what = format!("laneSection {k} lane {} <{name}>", lane.id);
                    check_lateral(p, end - p.s, ctx, &what)?;
                }
            }
        }
    }
    Ok(Road {
        id,
        junction,
        length,
        plan,
        lane_offsets,
        sections,
    })
}

/// No lane offset, width or border of a real road reaches this far from its reference line, m.
pub const MAX_LATERAL_M: f64 = 1000.0;

/// Err when the cubic `p` exceeds [`MAX_LATERAL_M`] in magnitude anywhere on [0, len]: its ends
/// and the roots of its derivative.
fn check_lateral(p: &Cubic, len: f64, ctx: &str, what: &str) -> Result<(), MapError> {
    let len = if len.is_finite() { len.max(0.0) } else { 0.0 };
    let mut at = vec![0.0, len];
    let (qa, qb, qc) = (3.0 * p.d, 2.0 * p.c, p.b);
    if qa != 0.0 {
        let disc = qb * qb - 4.0 * qa * qc;
        if disc >= 0.0 {
            let r = disc.sqrt();
            at.extend([(-qb - r) / (2.0 * qa), (-qb + r) / (2.0 * qa)]);
        }
    } else if qb != 0.0 {
        at.push(-qc / qb);
    }
    for x in at.into_iter().filter(|x| (0.0..=len).contains(x)) {
        let v = p.at(x);
        if v.is_nan() || v.abs() > MAX_LATERAL_M {
            return Err(odr_err(
                ctx,
                what,
                format!(
                    "the piece at sOffset {} reaches {v} m at {x} m into it; more than \
                     {MAX_LATERAL_M} m from the reference line is no road",
                    p.s
                ),
            ));
        }
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// CRS.

/// How `+x_0`/`+y_0` of the `geoReference` are treated (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FalseOrigin {
    Auto,
    Keep,
    Drop,
}

impl FalseOrigin {
    pub fn parse(s: &str) -> Option<FalseOrigin> {
        match s {
            "auto" => Some(FalseOrigin::Auto),
            "keep" => Some(FalseOrigin::Keep),
            "drop" => Some(FalseOrigin::Drop),
            _ => None,
        }
    }
}

/// The geoReference definition with `+x_0`/`+y_0` removed when `mode` says so for a map whose
/// reference lines centre on `centre` (inertial metres).
pub fn resolve_false_origin(def: &str, mode: FalseOrigin, centre: [f64; 2]) -> String {
    let value = |key: &str| {
        def.split_whitespace()
            .find_map(|t| t.strip_prefix(key))
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(0.0)
    };
    let (x0, y0) = (value("+x_0="), value("+y_0="));
    let drop = match mode {
        FalseOrigin::Keep => false,
        FalseOrigin::Drop => true,
        FalseOrigin::Auto => {
            (x0, y0) != (0.0, 0.0)
                && centre[0].hypot(centre[1]) < (centre[0] - x0).hypot(centre[1] - y0)
        }
    };
    if !drop || !def.trim_start().starts_with('+') {
        return def.trim().to_string();
    }
    def.split_whitespace()
        .map(|t| {
            if t.starts_with("+x_0=") {
                "+x_0=0"
            } else if t.starts_with("+y_0=") {
                "+y_0=0"
            } else {
                t
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

// ---------------------------------------------------------------------------------------------
// The map.

/// Lane type → class rules of the OpenDRIVE reader.
#[derive(Debug, Clone)]
pub struct OpenDriveRules {
    pub road_types: Vec<String>,
    pub dont_care_types: Vec<String>,
    pub false_origin: FalseOrigin,
}

impl OpenDriveRules {
    pub fn class_of(&self, lane_type: &str) -> super::Class {
        let has = |v: &[String]| v.iter().any(|t| t.eq_ignore_ascii_case(lane_type));
        if has(&self.road_types) {
            super::Class::Road
        } else if has(&self.dont_care_types) {
            super::Class::DontCare
        } else {
            super::Class::NotRoad
        }
    }
}

/// One lane polygon in inertial coordinates, before projection.
#[derive(Debug, Clone)]
pub struct LanePolygons {
    pub id: String,
    pub lane_type: String,
    /// Polygons (exterior ring, then holes; (x, y) metres, open): one per stretch wider than
    /// [`MIN_LANE_WIDTH_M`], more where a lane folds over.
    pub polygons: Vec<Vec<Vec<[f64; 2]>>>,
}

/// The area between two borders sampled at the same stations. Where a border folds over (a
/// lane wider than its curve's radius, as in tight junction turns) the outline crosses itself:
/// the strip is then halved until each piece is valid, down to single station intervals, whose
/// quads become triangles (cross-sections that cross meet at their crossing); the road union
/// joins the pieces into the area the lane sweeps.
fn strip_polygons(outer: &[[f64; 2]], inner: &[[f64; 2]]) -> Vec<Vec<Vec<[f64; 2]>>> {
    let mut out = Vec::new();
    if outer.len() >= 2 {
        strip_pieces(outer, inner, &mut out);
    }
    out
}

fn strip_pieces(outer: &[[f64; 2]], inner: &[[f64; 2]], out: &mut Vec<Vec<Vec<[f64; 2]>>>) {
    use ::geo::{LineString, Polygon, Validation};
    let mut ring: Vec<[f64; 2]> = outer.iter().chain(inner.iter().rev()).copied().collect();
    ring.dedup();
    while ring.len() > 1 && ring.first() == ring.last() {
        ring.pop();
    }
    if ring.len() < 3 {
        return;
    }
    if ring.len() > MAX_CHECKED_RING && outer.len() > 2 {
        let mid = outer.len() / 2;
        strip_pieces(&outer[..=mid], &inner[..=mid], out);
        strip_pieces(&outer[mid..], &inner[mid..], out);
        return;
    }
    let valid = Polygon::new(
        LineString::from(ring.iter().map(|p| (p[0], p[1])).collect::<Vec<_>>()),
        vec![],
    )
    .is_valid();
    if valid {
        out.push(vec![ring]);
        return;
    }
    if outer.len() > 2 {
        let mid = outer.len() / 2;
        strip_pieces(&outer[..=mid], &inner[..=mid], out);
        strip_pieces(&outer[mid..], &inner[mid..], out);
        return;
    }
    let (o0, o1, i0, i1) = (outer[0], outer[1], inner[0], inner[1]);
    let pair = if let Some(x) = crossing(o0, i0, o1, i1) {
        // Cross-sections crossing (the fold): two triangles meeting at the crossing.
        [[x, o0, o1], [x, i1, i0]]
    } else if let Some(y) = crossing(o0, o1, i0, i1) {
        [[y, o0, i0], [y, o1, i1]]
    } else if signed_area(o0, o1, i1) * signed_area(o0, i1, i0) >= 0.0 {
        [[o0, o1, i1], [o0, i1, i0]]
    } else {
        [[o0, o1, i0], [o1, i1, i0]]
    };
    for t in pair {
        // Drop slivers (altitude under 0.1 mm) that projection could turn inside out.
        let longest = (0..3)
            .map(|k| dist(t[k], t[(k + 1) % 3]))
            .fold(0.0, f64::max);
        if longest > 0.0 && 2.0 * signed_area(t[0], t[1], t[2]).abs() / longest > 1e-4 {
            out.push(vec![t.to_vec()]);
        }
    }
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

fn signed_area(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> f64 {
    0.5 * ((b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1]))
}

/// Where segments a–b and c–d cross in their interiors.
fn crossing(a: [f64; 2], b: [f64; 2], c: [f64; 2], d: [f64; 2]) -> Option<[f64; 2]> {
    let (r, s) = ([b[0] - a[0], b[1] - a[1]], [d[0] - c[0], d[1] - c[1]]);
    let den = r[0] * s[1] - r[1] * s[0];
    if den.abs() < 1e-15 {
        return None;
    }
    let (qx, qy) = (c[0] - a[0], c[1] - a[1]);
    let t = (qx * s[1] - qy * s[0]) / den;
    let u = (qx * r[1] - qy * r[0]) / den;
    let inside = |v: f64| v > 1e-12 && v < 1.0 - 1e-12;
    (inside(t) && inside(u)).then(|| [a[0] + t * r[0], a[1] + t * r[1]])
}

/// Lane polygons of `road` in inertial coordinates.
pub fn lane_polygons(road: &Road) -> Vec<LanePolygons> {
    let mut out = Vec::new();
    let name = match &road.junction {
        Some(j) => format!("road {} (junction {j})", road.id),
        None => format!("road {}", road.id),
    };
    for (k, sec) in road.sections.iter().enumerate() {
        let stations = road.tessellate(k);
        // Border indices: 0 the offset line, then left lanes, then right lanes.
        let mut inner = 0usize;
        let nl = sec.left.len();
        for (i, lane) in sec.left.iter().chain(&sec.right).enumerate() {
            let outer = i + 1;
            if i == nl {
                inner = 0;
            }
            let mut polygons = Vec::new();
            let mut run: Vec<usize> = Vec::new();
            let wide = |j: usize| {
                let p = &stations[j].1;
                (p[outer][0] - p[inner][0]).hypot(p[outer][1] - p[inner][1]) > MIN_LANE_WIDTH_M
            };
            let mut flush = |run: &mut Vec<usize>| {
                if run.len() >= 2 {
                    let outer_pts: Vec<[f64; 2]> =
                        run.iter().map(|&j| stations[j].1[outer]).collect();
                    let inner_pts: Vec<[f64; 2]> =
                        run.iter().map(|&j| stations[j].1[inner]).collect();
                    polygons.extend(strip_polygons(&outer_pts, &inner_pts));
                }
                run.clear();
            };
            for j in 0..stations.len() {
                if wide(j) {
                    if run.is_empty() && j > 0 {
                        run.push(j - 1); // the taper's tip
                    }
                    run.push(j);
                } else if !run.is_empty() {
                    run.push(j);
                    flush(&mut run);
                }
            }
            flush(&mut run);
            out.push(LanePolygons {
                id: format!("{name} laneSection {k} lane {}", lane.id),
                lane_type: lane.kind.clone(),
                polygons,
            });
            inner = outer;
        }
    }
    out
}

/// The roads, junctions and CRS of an OpenDRIVE document, as plain data.
#[derive(Debug, Clone)]
pub struct Document {
    pub geo_reference: String,
    /// `header/offset` (x, y, hdg), zero when absent.
    pub offset: [f64; 3],
    pub roads: Vec<Road>,
    /// Junction id → its connecting roads' ids.
    pub junctions: BTreeMap<String, BTreeSet<String>>,
}

/// Read the roads and junctions of an OpenDRIVE document.
pub fn read_document(bytes: &[u8]) -> Result<Document, MapError> {
    let root = parse_tree(bytes)?;
    if root.name != "OpenDRIVE" {
        return Err(odr_err(
            "document",
            root.name.clone(),
            "the root element is not <OpenDRIVE>".into(),
        ));
    }
    let header = root
        .child("header")
        .ok_or_else(|| odr_err("header", "header", "is missing".into()))?;
    let geo_reference = header
        .child("geoReference")
        .map(|g| g.text.trim().to_string())
        .filter(|t| !t.is_empty())
        .ok_or_else(|| {
            odr_err(
                "header",
                "geoReference",
                "is missing or empty: the map's x/y cannot be placed on the Earth".into(),
            )
        })?;
    let offset = match header.child("offset") {
        Some(o) => [
            num_or(o, "x", 0.0, "header", "offset")?,
            num_or(o, "y", 0.0, "header", "offset")?,
            num_or(o, "hdg", 0.0, "header", "offset")?,
        ],
        None => [0.0; 3],
    };
    let roads = root
        .all("road")
        .map(read_road)
        .collect::<Result<Vec<_>, _>>()?;
    let ids: BTreeSet<&str> = roads.iter().map(|r| r.id.as_str()).collect();
    if ids.len() != roads.len() {
        let mut seen = BTreeSet::new();
        let dup = roads
            .iter()
            .find(|r| !seen.insert(&r.id))
            .expect("a duplicate");
        return Err(odr_err(
            format!("road {}", dup.id),
            "road",
            "id appears twice".into(),
        ));
    }
    let mut junctions = BTreeMap::new();
    for j in root.all("junction") {
        let jid = j.get("id").unwrap_or("?").to_string();
        let ctx = format!("junction {jid}");
        let mut connecting = BTreeSet::new();
        for c in j.all("connection") {
            let what = format!("connection {}", c.get("id").unwrap_or("?"));
            let road = c.get("connectingRoad").ok_or_else(|| {
                odr_err(
                    &ctx,
                    &what,
                    "attribute \"connectingRoad\" is missing".into(),
                )
            })?;
            if !ids.contains(road) {
                return Err(odr_err(
                    &ctx,
                    &what,
                    format!("connectingRoad {road} is not a road of the map"),
                ));
            }
            connecting.insert(road.to_string());
        }
        junctions.insert(jid, connecting);
    }
    Ok(Document {
        geo_reference,
        offset,
        roads,
        junctions,
    })
}

/// Parse an OpenDRIVE document into lane features in WGS84.
pub fn parse(bytes: &[u8], rules: &ClassRules) -> Result<SourceMap, MapError> {
    let doc = read_document(bytes)?;
    let lanes: Vec<LanePolygons> = doc.roads.iter().flat_map(lane_polygons).collect();
    let starts = doc.roads.iter().map(|r| [r.plan[0].x, r.plan[0].y]);
    let n = doc.roads.len().max(1) as f64;
    let centre = starts.fold([0.0, 0.0], |c, p| [c[0] + p[0] / n, c[1] + p[1] / n]);
    let def = resolve_false_origin(&doc.geo_reference, rules.opendrive.false_origin, centre);
    let projector = Projector::new(&def, None).map_err(|source| MapError::Projection {
        id: "OpenDRIVE header/geoReference".into(),
        source,
    })?;
    let [ox, oy, oh] = doc.offset;
    let (so, co) = oh.sin_cos();
    let mut features = Vec::with_capacity(lanes.len());
    let mut by_type = BTreeMap::new();
    for l in lanes {
        *by_type.entry(l.lane_type.clone()).or_insert(0) += 1;
        let to_latlon = |ring: &Vec<[f64; 2]>| {
            ring.iter()
                .map(|&[x, y]| {
                    let (e, n) = (ox + co * x - so * y, oy + so * x + co * y);
                    projector
                        .inverse(e, n)
                        .map(|(lat_deg, lon_deg)| LatLon { lat_deg, lon_deg })
                        .map_err(|source| MapError::Projection {
                            id: l.id.clone(),
                            source,
                        })
                })
                .collect::<Result<Vec<_>, _>>()
        };
        let polygons = l
            .polygons
            .iter()
            .map(|rings| rings.iter().map(to_latlon).collect::<Result<Vec<_>, _>>())
            .collect::<Result<Vec<_>, _>>()?;
        if polygons.is_empty() {
            continue;
        }
        features.push(Feature {
            id: l.id,
            class: rules.opendrive.class_of(&l.lane_type),
            subtype: l.lane_type,
            shape: Shape::Polygons(polygons),
        });
    }
    Ok(SourceMap {
        format: MapFormat::OpenDrive,
        features,
        lanelets_by_subtype: by_type,
        areas: 0,
        regulatory_elements: 0,
        nodes: 0,
        ways: 0,
        repairs: Vec::new(),
        projector_file: None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ∫₀ᵇ f by composite Simpson with `n` (even) steps: the independent numerical reference.
    fn simpson(b: f64, n: usize, f: impl Fn(f64) -> f64) -> f64 {
        let h = b / n as f64;
        let mut s = f(0.0) + f(b);
        for i in 1..n {
            s += f(i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        s * h / 3.0
    }

    fn geom(length: f64, curve: Curve) -> Geometry {
        Geometry {
            s: 0.0,
            x: 3.0,
            y: -2.0,
            hdg: 0.7,
            length,
            curve,
        }
    }

    #[test]
    fn fresnel_matches_quadrature_on_both_branches() {
        for x in [0.0, 0.3, 1.0, 1.4999, 1.5001, 2.0, 3.7, 8.0, -2.5] {
            let (c, s) = fresnel(x);
            let cq = simpson(x, 20_000, |t| (PI / 2.0 * t * t).cos());
            let sq = simpson(x, 20_000, |t| (PI / 2.0 * t * t).sin());
            assert!(
                (c - cq).abs() < 1e-10 && (s - sq).abs() < 1e-10,
                "{x}: {c} {s} vs {cq} {sq}"
            );
        }
        let (c, s) = fresnel(1e6);
        assert!((c - 0.5).abs() < 1e-6 && (s - 0.5).abs() < 1e-6);
    }

    #[test]
    fn line_and_arc_are_exact() {
        let g = geom(10.0, Curve::Line);
        let [x, y, h] = g.pose(4.0);
        assert!((x - (3.0 + 4.0 * 0.7f64.cos())).abs() < 1e-12);
        assert!((y - (-2.0 + 4.0 * 0.7f64.sin())).abs() < 1e-12 && h == 0.7);
        for k in [0.05, -0.2, 1e-12] {
            let g = geom(30.0, Curve::Arc { curvature: k });
            let r = 1.0 / k;
            let centre = [3.0 - 0.7f64.sin() * r, -2.0 + 0.7f64.cos() * r];
            for ds in [0.0, 7.5, 30.0] {
                let [x, y, h] = g.pose(ds);
                if k.abs() > 1e-9 {
                    let dist = (x - centre[0]).hypot(y - centre[1]);
                    assert!((dist - r.abs()).abs() < 1e-9, "k {k} ds {ds}: {dist}");
                }
                assert!((h - (0.7 + k * ds)).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn spiral_matches_integrated_curvature() {
        for (k0, k1, len) in [
            (0.0, 0.1, 40.0),
            (0.02, -0.05, 60.0),
            (-0.03, -0.01, 25.0),
            (0.01, 0.010_001, 80.0), // far from the clothoid origin
        ] {
            let g = geom(
                len,
                Curve::Spiral {
                    curv_start: k0,
                    curv_end: k1,
                },
            );
            let c = (k1 - k0) / len;
            let theta = |t: f64| 0.7 + k0 * t + 0.5 * c * t * t;
            for ds in [len * 0.3, len] {
                let x = 3.0 + simpson(ds, 4000, |t| theta(t).cos());
                let y = -2.0 + simpson(ds, 4000, |t| theta(t).sin());
                let [px, py, ph] = g.pose(ds);
                assert!(
                    (px - x).hypot(py - y) < 1e-8,
                    "{k0} {k1}: ({px}, {py}) vs ({x}, {y})"
                );
                assert!((ph - theta(ds)).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn poly3_is_parametrised_by_arc_length() {
        let (a, b, c, d) = (0.5, 0.1, 0.02, -0.0004);
        let g = geom(30.0, Curve::Poly3 { a, b, c, d });
        for ds in [5.0, 30.0] {
            let [x, y, h] = g.pose(ds);
            // Back to the local frame: on the cubic, and ds of arc from u = 0.
            let (sh, ch) = 0.7f64.sin_cos();
            let (dx, dy) = (x - 3.0, y + 2.0);
            let (u, v) = (ch * dx + sh * dy, -sh * dx + ch * dy);
            assert!((v - (a + b * u + c * u * u + d * u * u * u)).abs() < 1e-9);
            let len = simpson(u, 4000, |t| (b + 2.0 * c * t + 3.0 * d * t * t).hypot(1.0));
            assert!((len - ds).abs() < 1e-8, "{len} vs {ds}");
            assert!((h - 0.7 - (b + 2.0 * c * u + 3.0 * d * u * u).atan()).abs() < 1e-12);
        }
    }

    #[test]
    fn param_poly3_both_ranges() {
        let len = 20.0;
        let (ua, va) = ([0.0, 1.0, -0.01, 0.0002], [0.0, 0.0, 0.02, -0.0003]);
        let scale = |k: [f64; 4]| [k[0], k[1] * len, k[2] * len * len, k[3] * len.powi(3)];
        let arc_g = geom(
            len,
            Curve::ParamPoly3 {
                u: ua,
                v: va,
                normalized: false,
            },
        );
        let norm_g = geom(
            len,
            Curve::ParamPoly3 {
                u: scale(ua),
                v: scale(va),
                normalized: true,
            },
        );
        for ds in [0.0, 6.0, 20.0] {
            let p = arc_g.pose(ds);
            let q = norm_g.pose(ds);
            assert!(
                p.iter().zip(q).all(|(a, b)| (a - b).abs() < 1e-9),
                "{p:?} {q:?}"
            );
            let (u, v) = (cubic(&ua, ds), cubic(&va, ds));
            let (sh, ch) = 0.7f64.sin_cos();
            assert!((p[0] - (3.0 + ch * u - sh * v)).abs() < 1e-12);
            assert!((p[1] - (-2.0 + sh * u + ch * v)).abs() < 1e-12);
        }
    }

    fn shoelace(r: &[[f64; 2]]) -> f64 {
        let n = r.len();
        0.5 * (0..n)
            .map(|i| r[i][0] * r[(i + 1) % n][1] - r[(i + 1) % n][0] * r[i][1])
            .sum::<f64>()
            .abs()
    }

    fn area_of(polygons: &[Vec<Vec<[f64; 2]>>]) -> f64 {
        polygons
            .iter()
            .map(|p| shoelace(&p[0]) - p[1..].iter().map(|h| shoelace(h)).sum::<f64>())
            .sum()
    }

    fn xodr(roads: &str) -> String {
        format!(
            "<?xml version=\"1.0\"?>\n<OpenDRIVE>\n<header revMajor=\"1\" revMinor=\"6\">\n\
             <geoReference><![CDATA[+proj=tmerc +lat_0=48.78 +lon_0=2.03 +k=1 +x_0=0 +y_0=0 +ellps=WGS84]]></geoReference>\n\
             </header>\n{roads}</OpenDRIVE>\n"
        )
    }

    fn lane(id: i64, kind: &str, records: &str) -> String {
        format!("<lane id=\"{id}\" type=\"{kind}\" level=\"false\">{records}</lane>\n")
    }

    fn width(s: f64, a: f64, b: f64, c: f64, d: f64) -> String {
        format!("<width sOffset=\"{s}\" a=\"{a}\" b=\"{b}\" c=\"{c}\" d=\"{d}\"/>")
    }

    fn road(id: &str, length: f64, geometry: &str, lanes: &str) -> String {
        format!(
            "<road id=\"{id}\" length=\"{length}\" junction=\"-1\">\n<planView>\n\
             <geometry s=\"0\" x=\"0\" y=\"0\" hdg=\"0\" length=\"{length}\">{geometry}</geometry>\n\
             </planView>\n<lanes>\n{lanes}</lanes>\n</road>\n"
        )
    }

    fn areas(text: &str) -> BTreeMap<String, f64> {
        let doc = read_document(text.as_bytes()).unwrap();
        doc.roads
            .iter()
            .flat_map(lane_polygons)
            .map(|l| (l.id, area_of(&l.polygons)))
            .collect()
    }

    #[test]
    fn width_and_border_polynomials_give_known_areas() {
        // Lane 1: 3 + 0.01 s; lane -1: 3.5 then from s 40: 3.5 - 0.05 s' + 0.001 s'^2; lane -2:
        // border at t = -6; section 2 from s 60; lane offset 0.5 (moves lanes 1 and -1).
        let sec0 = format!(
            "<laneSection s=\"0\"><left>{}</left><center>{}</center><right>{}{}</right></laneSection>\n",
            lane(1, "driving", &width(0.0, 3.0, 0.01, 0.0, 0.0)),
            lane(0, "none", ""),
            lane(
                -1,
                "driving",
                &(width(0.0, 3.5, 0.0, 0.0, 0.0) + &width(40.0, 3.5, -0.05, 0.001, 0.0))
            ),
            lane(-2, "sidewalk", "<border sOffset=\"0\" a=\"-6\" b=\"0\" c=\"0\" d=\"0\"/>"),
        );
        let sec1 = format!(
            "<laneSection s=\"60\"><right>{}</right></laneSection>\n",
            lane(-1, "driving", &width(0.0, 2.0, 0.0, 0.0, 0.0001))
        );
        let lanes = format!("<laneOffset s=\"0\" a=\"0.5\" b=\"0\" c=\"0\" d=\"0\"/>{sec0}{sec1}");
        let a = areas(&xodr(&road("7", 100.0, "<line/>", &lanes)));
        let get = |k: &str| a[&format!("road 7 laneSection {k}")];
        assert!((get("0 lane 1") - (3.0 * 60.0 + 0.005 * 3600.0)).abs() < 1e-6);
        let right = 3.5 * 40.0 + 3.5 * 20.0 - 0.025 * 400.0 + 0.001 / 3.0 * 8000.0;
        // Curved borders lose at most the chord tolerance times their length.
        let bound = CHORD_TOLERANCE_M * 20.0;
        assert!(
            (get("0 lane -1") - right).abs() < bound,
            "{}",
            get("0 lane -1")
        );
        // Lane -2 spans from lane -1's outer edge (t = 0.5 - width) to t = -6.
        assert!((get("0 lane -2") - (6.5 * 60.0 - right)).abs() < bound);
        let cubic_area = 2.0 * 40.0 + 0.0001 / 4.0 * 40f64.powi(4);
        let bound = CHORD_TOLERANCE_M * 40.0;
        assert!(
            (get("1 lane -1") - cubic_area).abs() < bound,
            "{}",
            get("1 lane -1")
        );
    }

    #[test]
    fn arc_lanes_are_annulus_sectors_within_the_chord_error() {
        let (k, len) = (1.0 / 30.0, 60.0);
        let lanes = format!(
            "<laneSection s=\"0\"><left>{}</left><right>{}</right></laneSection>",
            lane(1, "driving", &width(0.0, 4.0, 0.0, 0.0, 0.0)),
            lane(-1, "driving", &width(0.0, 4.0, 0.0, 0.0, 0.0)),
        );
        let text = xodr(&road(
            "a",
            len,
            &format!("<arc curvature=\"{k}\"/>"),
            &lanes,
        ));
        let doc = read_document(text.as_bytes()).unwrap();
        let polys = lane_polygons(&doc.roads[0]);
        let angle = k * len;
        for (l, (r_in, r_out)) in polys.iter().zip([(26.0, 30.0), (30.0, 34.0)]) {
            let exact = 0.5 * angle * (r_out * r_out - r_in * r_in);
            assert_eq!(l.polygons.len(), 1);
            let got = shoelace(&l.polygons[0][0]);
            // Chords cut at most the tolerance off each curved border.
            let bound = CHORD_TOLERANCE_M * angle * (r_in + r_out);
            assert!((exact - got).abs() < bound, "{}: {got} vs {exact}", l.id);
            // Every exact border point is within the tolerance of the polyline.
            let ring = &l.polygons[0][0];
            let centre = [0.0, 30.0];
            for i in 0..=1000 {
                let a = -PI / 2.0 + angle * i as f64 / 1000.0;
                for r in [r_in, r_out] {
                    let p = [centre[0] + r * a.cos(), centre[1] + r * a.sin()];
                    let d = (0..ring.len())
                        .map(|j| seg_dist(ring[j], ring[(j + 1) % ring.len()], p))
                        .fold(f64::INFINITY, f64::min);
                    assert!(d <= CHORD_TOLERANCE_M, "{}: {d} m at angle {a}", l.id);
                }
            }
            assert!(ring.len() < 200, "{} points: over-tessellated", ring.len());
        }
    }

    #[test]
    fn a_lane_wider_than_its_curve_radius_sweeps_through_the_centre() {
        // Left turn of radius 3 m over 1 rad, lane 1 4 m wide: every cross-section runs from
        // radius 3 through the centre to radius 1 beyond, so the lane is a 3 m sector plus
        // the opposite 1 m sector: (9 + 1) / 2 m².
        let lanes = format!(
            "<laneSection s=\"0\"><left>{}</left></laneSection>",
            lane(1, "driving", &width(0.0, 4.0, 0.0, 0.0, 0.0))
        );
        let text = xodr(&road(
            "f",
            3.0,
            "<arc curvature=\"0.3333333333333333\"/>",
            &lanes,
        ));
        let doc = read_document(text.as_bytes()).unwrap();
        let l = &lane_polygons(&doc.roads[0])[0];
        let got = area_of(&l.polygons);
        assert!((got - 5.0).abs() < 0.05, "{got}: {:?}", l.polygons);
        let src = super::super::parse(text.as_bytes(), &ClassRules::default()).unwrap();
        let p = Projector::new("+proj=tmerc +lat_0=48.78 +lon_0=2.03 +ellps=WGS84", None).unwrap();
        let road = super::super::RoadMap::build(&src.project(&p).unwrap()).unwrap();
        assert!((road.road_area_m2() - 5.0).abs() < 0.05);
    }

    #[test]
    fn zero_width_stretches_are_gaps() {
        // A lane opening from 0 to 3 m over 0..30 and closing to 0 at 60..90, absent between.
        let lanes = format!(
            "<laneSection s=\"0\"><right>{}</right></laneSection>",
            lane(
                -1,
                "driving",
                &(width(0.0, 0.0, 0.1, 0.0, 0.0)
                    + &width(30.0, 3.0, -0.1, 0.0, 0.0)
                    + &width(60.0, 0.0, 0.0, 0.0, 0.0)
                    + &width(70.0, 0.0, 0.3, 0.0, 0.0))
            ),
        );
        let doc = read_document(xodr(&road("z", 80.0, "<line/>", &lanes)).as_bytes()).unwrap();
        let l = &lane_polygons(&doc.roads[0])[0];
        assert_eq!(l.polygons.len(), 2, "{:?}", l.polygons);
        let total = area_of(&l.polygons);
        assert!((total - (90.0 + 15.0)).abs() < 1e-6, "{total}");
    }

    #[test]
    fn parse_classifies_and_places_the_lanes() {
        let lanes = format!(
            "<laneSection s=\"0\"><left>{}{}</left><right>{}{}</right></laneSection>",
            lane(1, "driving", &width(0.0, 3.0, 0.0, 0.0, 0.0)),
            lane(2, "sidewalk", &width(0.0, 2.0, 0.0, 0.0, 0.0)),
            lane(-1, "onRamp", &width(0.0, 3.0, 0.0, 0.0, 0.0)),
            lane(-2, "bus", &width(0.0, 3.0, 0.0, 0.0, 0.0)),
        );
        let text = xodr(&road("1", 50.0, "<line/>", &lanes));
        let src = super::super::parse(text.as_bytes(), &ClassRules::default()).unwrap();
        assert_eq!(src.format, MapFormat::OpenDrive);
        let classes: Vec<_> = src
            .features
            .iter()
            .map(|f| (f.id.as_str(), f.class))
            .collect();
        use super::super::Class;
        assert_eq!(
            classes,
            [
                ("road 1 laneSection 0 lane 1", Class::Road),
                ("road 1 laneSection 0 lane 2", Class::NotRoad),
                ("road 1 laneSection 0 lane -1", Class::Road),
                ("road 1 laneSection 0 lane -2", Class::DontCare),
            ]
        );
        let p = Projector::new("+proj=tmerc +lat_0=48.78 +lon_0=2.03 +ellps=WGS84", None).unwrap();
        let road = super::super::RoadMap::build(&src.project(&p).unwrap()).unwrap();
        assert!(
            (road.road_area_m2() - 300.0).abs() < 1e-3,
            "{}",
            road.road_area_m2()
        );
        let q = |x, y| road.query([x, y]).class;
        assert_eq!(
            (q(25.0, 1.0), q(25.0, -4.5), q(25.0, 4.0)),
            (Class::Road, Class::DontCare, Class::NotRoad)
        );
    }

    #[test]
    fn false_origin_is_dropped_only_for_origin_relative_maps() {
        let def = "+proj=tmerc +lat_0=37.4 +lon_0=-122 +x_0=587070 +y_0=4141577 +datum=WGS84";
        let dropped = resolve_false_origin(def, FalseOrigin::Auto, [12.0, 43.0]);
        assert_eq!(
            dropped,
            "+proj=tmerc +lat_0=37.4 +lon_0=-122 +x_0=0 +y_0=0 +datum=WGS84"
        );
        assert_eq!(
            resolve_false_origin(def, FalseOrigin::Auto, [587_000.0, 4_141_600.0]),
            def
        );
        assert_eq!(
            resolve_false_origin(def, FalseOrigin::Keep, [0.0, 0.0]),
            def
        );
        assert_eq!(
            resolve_false_origin(def, FalseOrigin::Drop, [587_000.0, 0.0]),
            dropped
        );
    }

    #[test]
    fn malformed_files_name_the_road_and_the_element() {
        let ok_lanes = format!(
            "<laneSection s=\"0\"><right>{}</right></laneSection>",
            lane(-1, "driving", &width(0.0, 3.0, 0.0, 0.0, 0.0))
        );
        let cases = [
            (road("9", 10.0, "<clothoid/>", &ok_lanes), "road 9: planView/geometry 0: <clothoid> is not"),
            (road("9", 10.0, "<arc/>", &ok_lanes), "road 9: planView/geometry 0 <arc>: attribute \"curvature\" is missing"),
            (road("9", 10.0, "<spiral curvStart=\"x\" curvEnd=\"0\"/>", &ok_lanes), "curvStart = \"x\" is not a number"),
            (road("9", 10.0, "<paramPoly3 aU=\"0\" bU=\"1\" cU=\"0\" dU=\"0\" aV=\"0\" bV=\"0\" cV=\"0\" dV=\"0\" pRange=\"metres\"/>", &ok_lanes), "pRange \"metres\""),
            (road("9", 10.0, "<line/>", &ok_lanes.replace("a=\"3\"", "a=\"NaN\"")), "road 9: laneSection 0 lane -1 <width>: attribute a = \"NaN\" is not finite"),
            (road("9", 10.0, "<line/>", &ok_lanes.replace("id=\"-1\"", "id=\"2\"")), "road 9: laneSection 0 lane 2: id 2 in <right>"),
            (road("9", 10.0, "<line/>", &ok_lanes.replace(&width(0.0, 3.0, 0.0, 0.0, 0.0), "")), "lane -1: type \"driving\" has neither <width> nor <border>"),
            (road("9", 10.0, "<line/>", "") , "road 9: lanes: has no <laneSection>"),
            (road("9", 10.0, "<line/>", &ok_lanes).replace("<lanes>", "<lanes><laneSection s=\"0\">"), "road 9: XML: at byte"),
            (road("9", 10.0, "<line/>", &ok_lanes) + "<junction id=\"4\"><connection id=\"0\" incomingRoad=\"9\" connectingRoad=\"12\"/></junction>", "junction 4: connection 0: connectingRoad 12 is not a road"),
            (road("9", 10.0, "<line/>", &ok_lanes).repeat(2), "road 9: road: id appears twice"),
        ];
        for (roads, expected) in cases {
            let e =
                super::super::parse(xodr(&roads).as_bytes(), &ClassRules::default()).unwrap_err();
            assert!(
                e.to_string().contains(expected),
                "{e}\n  expected: {expected}"
            );
        }
        let no_geo = xodr("")
            .replace("<geoReference>", "<x>")
            .replace("</geoReference>", "</x>");
        let e = super::super::parse(no_geo.as_bytes(), &ClassRules::default()).unwrap_err();
        assert!(
            e.to_string().contains("header: geoReference: is missing"),
            "{e}"
        );
    }
}
