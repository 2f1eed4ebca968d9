//! Lanelet2 OSM reader (XML as JOSM and the Lanelet2 tools write it).
//!
//! Read: `node` (lat/lon authoritative, unless an Autoware frame is given: then `local_x`/
//! `local_y` with `mgrs_code` place it, see [`super::autoware`]; `ele` kept for `map check`),
//! `way` (`nd` refs), `relation` with `type=lanelet` (members `left`/`right`, optional
//! `centerline`; tag `subtype`, default `road`), `type=multipolygon` areas (`outer`/`inner` ways,
//! stitched into rings; holes of multi-part areas go to the part that holds them),
//! `type=regulatory_element` (counted). Elements with `action="delete"` or `visible="false"` are
//! skipped; ids may be negative (unsaved JOSM edits). Only ways used by a lanelet or area are
//! resolved; a lanelet or area with a missing member, node or bound is skipped and reported in
//! [`SourceMap::repairs`], never the whole map refused. Malformed XML and attributes still are
//! errors naming the byte offset or element.

use std::collections::{BTreeMap, HashMap};

use quick_xml::events::{BytesStart, Event};
use quick_xml::Reader;

use super::autoware::{LocalFrame, LocalPoint};
use super::{
    ClassRules, Feature, LatLon, MapError, MapFormat, Repair, RepairKind, Shape, SourceMap,
};

#[derive(Debug, Default)]
struct Relation {
    members: Vec<(String, i64, String)>, // (type, ref, role)
    tags: HashMap<String, String>,
}

#[derive(Clone, Copy, PartialEq)]
enum Open {
    None,
    Node,
    Way(i64),
    Relation(i64),
    Skipped,
}

fn attr_err(element: String, attribute: &'static str, problem: String) -> MapError {
    MapError::Attribute {
        element,
        attribute,
        problem,
    }
}

/// Attributes of one element as (key, value) strings.
fn attributes(e: &BytesStart<'_>, offset: u64) -> Result<Vec<(String, String)>, MapError> {
    let mut out = Vec::new();
    for a in e.attributes() {
        let a = a.map_err(|err| MapError::Xml {
            offset,
            message: err.to_string(),
        })?;
        let key = a.key.as_ref().to_string();
        let value = a
            .normalized_value(quick_xml::XmlVersion::Implicit1_0)
            .map_err(|err| MapError::Xml {
                offset,
                message: err.to_string(),
            })?
            .into_owned();
        out.push((key, value));
    }
    Ok(out)
}

fn get<'a>(attrs: &'a [(String, String)], key: &str) -> Option<&'a str> {
    attrs
        .iter()
        .find(|(k, _)| k == key)
        .map(|(_, v)| v.as_str())
}

fn parse_id(attrs: &[(String, String)], element: &str, offset: u64) -> Result<i64, MapError> {
    let what = || format!("{element} at byte {offset}");
    let v = get(attrs, "id").ok_or_else(|| attr_err(what(), "id", "is missing".into()))?;
    v.trim()
        .parse::<i64>()
        .map_err(|_| attr_err(what(), "id", format!("= {v:?} is not an integer")))
}

fn parse_ref(attrs: &[(String, String)], element: String) -> Result<i64, MapError> {
    let v =
        get(attrs, "ref").ok_or_else(|| attr_err(element.clone(), "ref", "is missing".into()))?;
    v.trim()
        .parse::<i64>()
        .map_err(|_| attr_err(element, "ref", format!("= {v:?} is not an integer")))
}

fn parse_deg(
    attrs: &[(String, String)],
    key: &'static str,
    limit: f64,
    node: i64,
) -> Result<f64, MapError> {
    let element = format!("node {node}");
    let v = get(attrs, key).ok_or_else(|| attr_err(element.clone(), key, "is missing".into()))?;
    let x: f64 = v
        .trim()
        .parse()
        .map_err(|_| attr_err(element.clone(), key, format!("= {v:?} is not a number")))?;
    if !(x.is_finite() && x.abs() <= limit) {
        return Err(attr_err(
            element,
            key,
            format!("= {x} is outside [-{limit}, {limit}] degrees"),
        ));
    }
    Ok(x)
}

/// Skip deleted (JOSM `action="delete"`) and invisible (`visible="false"`) elements.
fn is_live(attrs: &[(String, String)]) -> bool {
    get(attrs, "action") != Some("delete") && get(attrs, "visible") != Some("false")
}

/// A node as read: WGS 84 position (from local coordinates when a frame is given), `ele`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawNode {
    pub pos: LatLon,
    /// `ele` tag, metres; None when absent.
    pub ele_m: Option<f64>,
}

/// A relation as read: members (type, ref, role) and tags.
pub type RawRelation = (Vec<(String, i64, String)>, HashMap<String, String>);

/// The OSM elements as read, before lanelets and areas are built (for `map check`).
#[derive(Debug, Default)]
pub struct RawOsm {
    pub nodes: HashMap<i64, RawNode>,
    pub ways: HashMap<i64, Vec<i64>>,
    /// Relations: members (type, ref, role) and tags.
    pub relations: BTreeMap<i64, RawRelation>,
    /// (element kind, id) of every id seen more than once; the last one read is kept.
    pub duplicates: Vec<(&'static str, i64)>,
    /// Nodes whose position came from `local_x`/`local_y`.
    pub local_nodes: usize,
}

/// Parse a Lanelet2 OSM document (lat/lon authoritative).
pub fn parse(bytes: &[u8], rules: &ClassRules) -> Result<SourceMap, MapError> {
    parse_with(bytes, rules, None)
}

/// Parse a Lanelet2 OSM document; with `frame`, nodes' `local_x`/`local_y` (and `mgrs_code`)
/// define their position, as Autoware's loader does.
pub fn parse_with(
    bytes: &[u8],
    rules: &ClassRules,
    frame: Option<&LocalFrame>,
) -> Result<SourceMap, MapError> {
    let raw = read_raw(bytes, frame)?;
    build(&raw, rules)
}

fn node_of(
    id: i64,
    ll: Option<LatLon>,
    tags: &HashMap<String, String>,
    frame: Option<&LocalFrame>,
    local_nodes: &mut usize,
) -> Result<RawNode, MapError> {
    let element = || format!("node {id}");
    let num = |key: &'static str| -> Result<Option<f64>, MapError> {
        match tags.get(key) {
            None => Ok(None),
            Some(v) => match v.trim().parse::<f64>() {
                Ok(x) if x.is_finite() => Ok(Some(x)),
                _ => Err(attr_err(
                    element(),
                    key,
                    format!("= {v:?} is not a finite number"),
                )),
            },
        }
    };
    let ele_m = num("ele")?;
    if let Some(frame) = frame {
        if let (Some(x_m), Some(y_m)) = (num("local_x")?, num("local_y")?) {
            let p = LocalPoint {
                x_m,
                y_m,
                ele_m: ele_m.unwrap_or(0.0),
                mgrs_code: tags.get("mgrs_code").cloned(),
            };
            let (lat_deg, lon_deg) = frame
                .to_latlon(&p)
                .map_err(|problem| attr_err(element(), "local_x", problem))?;
            *local_nodes += 1;
            return Ok(RawNode {
                pos: LatLon { lat_deg, lon_deg },
                ele_m,
            });
        }
    }
    let pos = ll.ok_or_else(|| {
        attr_err(
            element(),
            "lat",
            "is missing (and no local_x/local_y with a projector file)".into(),
        )
    })?;
    Ok(RawNode { pos, ele_m })
}

/// Read nodes, ways and relations.
pub fn read_raw(bytes: &[u8], frame: Option<&LocalFrame>) -> Result<RawOsm, MapError> {
    let text = std::str::from_utf8(bytes).map_err(|e| MapError::Xml {
        offset: e.valid_up_to() as u64,
        message: "not UTF-8".into(),
    })?;
    let mut reader = Reader::from_str(text);
    reader.config_mut().trim_text(true);

    let mut raw = RawOsm::default();
    let mut relations: BTreeMap<i64, Relation> = BTreeMap::new();
    let mut open = Open::None;
    let mut saw_osm = false;
    // The node being read: id, lat/lon when given, tags.
    let mut node: Option<(i64, Option<LatLon>, HashMap<String, String>)> = None;

    loop {
        let offset = reader.buffer_position();
        let event = reader.read_event().map_err(|e| MapError::Xml {
            offset: reader.error_position(),
            message: e.to_string(),
        })?;
        let (e, is_empty) = match &event {
            Event::Start(e) => (e, false),
            Event::Empty(e) => (e, true),
            Event::End(e) => {
                let name = e.name();
                if matches!(name.as_ref(), "node" | "way" | "relation") {
                    open = Open::None;
                }
                if name.as_ref() != "node" {
                    continue;
                }
                if let Some((id, ll, tags)) = node.take() {
                    let n = node_of(id, ll, &tags, frame, &mut raw.local_nodes)?;
                    if raw.nodes.insert(id, n).is_some() {
                        raw.duplicates.push(("node", id));
                    }
                }
                continue;
            }
            Event::Eof => break,
            _ => continue,
        };
        let name = e.name();
        match name.as_ref() {
            "osm" => saw_osm = true,
            "node" | "way" | "relation" => {
                let attrs = attributes(e, offset)?;
                let element = name.as_ref().to_string();
                let id = parse_id(&attrs, &element, offset)?;
                open = if !is_live(&attrs) {
                    Open::Skipped
                } else {
                    match name.as_ref() {
                        "node" => {
                            // With a frame, lat/lon may be absent (local coordinates rule).
                            let deg = |k, lim| match (frame, get(&attrs, k)) {
                                (Some(_), None) => Ok(None),
                                _ => parse_deg(&attrs, k, lim, id).map(Some),
                            };
                            let ll = match (deg("lat", 90.0)?, deg("lon", 180.0)?) {
                                (Some(lat_deg), Some(lon_deg)) => Some(LatLon { lat_deg, lon_deg }),
                                _ => None,
                            };
                            node = Some((id, ll, HashMap::new()));
                            Open::Node
                        }
                        "way" => {
                            if raw.ways.insert(id, Vec::new()).is_some() {
                                raw.duplicates.push(("way", id));
                            }
                            Open::Way(id)
                        }
                        _ => {
                            if relations.insert(id, Relation::default()).is_some() {
                                raw.duplicates.push(("relation", id));
                            }
                            Open::Relation(id)
                        }
                    }
                };
                if is_empty {
                    open = Open::None;
                    if let Some((id, ll, tags)) = node.take() {
                        let n = node_of(id, ll, &tags, frame, &mut raw.local_nodes)?;
                        if raw.nodes.insert(id, n).is_some() {
                            raw.duplicates.push(("node", id));
                        }
                    }
                }
            }
            "nd" => {
                if let Open::Way(w) = open {
                    let attrs = attributes(e, offset)?;
                    let r = parse_ref(&attrs, format!("way {w} nd"))?;
                    if let Some(list) = raw.ways.get_mut(&w) {
                        list.push(r);
                    }
                }
            }
            "member" => {
                if let Open::Relation(rid) = open {
                    let attrs = attributes(e, offset)?;
                    let r = parse_ref(&attrs, format!("relation {rid} member"))?;
                    let ty = get(&attrs, "type").unwrap_or("").to_string();
                    let role = get(&attrs, "role").unwrap_or("").to_string();
                    if let Some(rel) = relations.get_mut(&rid) {
                        rel.members.push((ty, r, role));
                    }
                }
            }
            "tag" => {
                let attrs = attributes(e, offset)?;
                if let (Some(k), Some(v)) = (get(&attrs, "k"), get(&attrs, "v")) {
                    match open {
                        Open::Relation(rid) => {
                            if let Some(rel) = relations.get_mut(&rid) {
                                rel.tags.insert(k.to_string(), v.to_string());
                            }
                        }
                        Open::Node => {
                            if let Some((_, _, tags)) = node.as_mut() {
                                tags.insert(k.to_string(), v.to_string());
                            }
                        }
                        _ => {}
                    }
                }
            }
            _ => {}
        }
    }
    if !saw_osm {
        return Err(MapError::Xml {
            offset: 0,
            message: "no <osm> root element: not a Lanelet2/OSM file".into(),
        });
    }
    raw.relations = relations
        .into_iter()
        .map(|(id, r)| (id, (r.members, r.tags)))
        .collect();
    Ok(raw)
}

/// Lanelets and areas of the elements read; elements that cannot be built are skipped and
/// reported in [`SourceMap::repairs`].
pub fn build(raw: &RawOsm, rules: &ClassRules) -> Result<SourceMap, MapError> {
    let nodes: HashMap<i64, LatLon> = raw.nodes.iter().map(|(k, n)| (*k, n.pos)).collect();
    let ways = &raw.ways;
    let relations: BTreeMap<i64, Relation> = raw
        .relations
        .iter()
        .map(|(id, (m, t))| {
            (
                *id,
                Relation {
                    members: m.clone(),
                    tags: t.clone(),
                },
            )
        })
        .collect();

    let resolve = |way: i64, relation: i64, role: &str| -> Result<Vec<LatLon>, MapError> {
        let refs = ways.get(&way).ok_or_else(|| MapError::MissingWay {
            relation,
            way,
            role: role.to_string(),
        })?;
        refs.iter()
            .map(|n| {
                nodes
                    .get(n)
                    .copied()
                    .ok_or(MapError::MissingNode { way, node: *n })
            })
            .collect()
    };

    let mut features = Vec::new();
    let mut by_subtype = BTreeMap::new();
    let mut areas = 0;
    let mut regulatory = 0;
    let mut repairs = Vec::new();
    // An element that cannot be built is skipped and reported, never the whole map refused.
    let mut skip = |element: String, kind: RepairKind, e: MapError| {
        repairs.push(Repair {
            element,
            kind,
            detail: e.to_string(),
        })
    };
    for (&rid, rel) in &relations {
        match rel.tags.get("type").map(String::as_str) {
            Some("lanelet") => {
                let bound = |role: &str| -> Result<Vec<LatLon>, (RepairKind, MapError)> {
                    let dangling = |e| (RepairKind::DanglingReference, e);
                    let ms: Vec<_> = rel
                        .members
                        .iter()
                        .filter(|(ty, _, r)| r == role && (ty == "way" || ty.is_empty()))
                        .collect();
                    match ms.as_slice() {
                        [(_, w, _)] => {
                            let pts = resolve(*w, rid, role).map_err(dangling)?;
                            if pts.len() < 2 {
                                return Err((
                                    RepairKind::TooFewPoints,
                                    MapError::Lanelet {
                                        lanelet: rid,
                                        problem: format!(
                                            "{role} bound (way {w}) has {} node(s), need at least 2",
                                            pts.len()
                                        ),
                                    },
                                ));
                            }
                            Ok(pts)
                        }
                        [] => Err(dangling(MapError::Lanelet {
                            lanelet: rid,
                            problem: format!("has no {role} bound (member way with role {role:?})"),
                        })),
                        more => Err(dangling(MapError::Lanelet {
                            lanelet: rid,
                            problem: format!("has {} {role} bounds, expected 1", more.len()),
                        })),
                    }
                };
                let subtype = rel
                    .tags
                    .get("subtype")
                    .cloned()
                    .unwrap_or_else(|| "road".into());
                *by_subtype.entry(subtype.clone()).or_insert(0) += 1;
                let id = format!("lanelet {rid}");
                let (left, right) = match (bound("left"), bound("right")) {
                    (Ok(l), Ok(r)) => (l, r),
                    (Err((kind, e)), _) | (_, Err((kind, e))) => {
                        skip(id, kind, e);
                        continue;
                    }
                };
                features.push(Feature {
                    id,
                    class: rules.class_of(&subtype),
                    subtype,
                    shape: Shape::Lanelet { left, right },
                });
            }
            Some("multipolygon") => {
                areas += 1;
                let subtype = rel.tags.get("subtype").cloned().unwrap_or_default();
                let id = format!("area {rid}");
                let rings_of = |role: &str| -> Result<Vec<Vec<LatLon>>, (RepairKind, MapError)> {
                    let mut parts = Vec::new();
                    for (_, w, r) in rel.members.iter().filter(|(_, _, r)| r == role) {
                        let refs = ways.get(w).ok_or_else(|| {
                            (
                                RepairKind::DanglingReference,
                                MapError::MissingWay {
                                    relation: rid,
                                    way: *w,
                                    role: r.clone(),
                                },
                            )
                        })?;
                        parts.push((*w, refs.clone()));
                    }
                    stitch(rid, role, parts)
                        .map_err(|e| (RepairKind::UnclosedRing, e))?
                        .into_iter()
                        .map(|ring| {
                            ring.iter()
                                .map(|(w, n)| {
                                    nodes.get(n).copied().ok_or((
                                        RepairKind::DanglingReference,
                                        MapError::MissingNode { way: *w, node: *n },
                                    ))
                                })
                                .collect()
                        })
                        .collect()
                };
                let (outers, inners) = match (rings_of("outer"), rings_of("inner")) {
                    (Ok(o), Ok(i)) => (o, i),
                    (Err((kind, e)), _) | (_, Err((kind, e))) => {
                        skip(id, kind, e);
                        continue;
                    }
                };
                if outers.is_empty() {
                    let e = MapError::Area {
                        area: rid,
                        problem: "has no outer ring".into(),
                    };
                    skip(id, RepairKind::DanglingReference, e);
                    continue;
                }
                let mut polys: Vec<Vec<Vec<LatLon>>> =
                    outers.into_iter().map(|o| vec![o]).collect();
                if polys.len() == 1 {
                    polys[0].extend(inners);
                } else {
                    // Several outer rings: each hole goes to the outer ring that holds it.
                    for h in inners {
                        if let Some(p) = polys.iter_mut().find(|p| contains(&p[0], h[0])) {
                            p.push(h);
                        }
                    }
                }
                features.push(Feature {
                    id,
                    class: rules.class_of(&subtype),
                    subtype,
                    shape: Shape::Polygons(polys),
                });
            }
            Some("regulatory_element") => regulatory += 1,
            _ => {}
        }
    }
    Ok(SourceMap {
        format: MapFormat::Lanelet2,
        features,
        lanelets_by_subtype: by_subtype,
        areas,
        regulatory_elements: regulatory,
        nodes: nodes.len(),
        ways: ways.len(),
        repairs,
        projector_file: None,
    })
}

/// Join ways end to end into closed rings of (way, node) pairs.
fn stitch(
    area: i64,
    role: &str,
    mut parts: Vec<(i64, Vec<i64>)>,
) -> Result<Vec<Vec<(i64, i64)>>, MapError> {
    let mut rings = Vec::new();
    parts.retain(|(_, refs)| !refs.is_empty());
    while let Some((w, refs)) = parts.pop() {
        let mut ring: Vec<(i64, i64)> = refs.iter().map(|n| (w, *n)).collect();
        loop {
            let (first, last) = (ring[0].1, ring[ring.len() - 1].1);
            if ring.len() > 1 && first == last {
                break;
            }
            let pos = parts
                .iter()
                .position(|(_, r)| r[0] == last || r[r.len() - 1] == last);
            let Some(pos) = pos else {
                return Err(MapError::Area {
                    area,
                    problem: format!(
                        "{role} ring is not closed: it ends at node {last} (way {}) and no other {role} way continues it",
                        ring[ring.len() - 1].0
                    ),
                });
            };
            let (w2, mut r2) = parts.swap_remove(pos);
            if r2[0] != last {
                r2.reverse();
            }
            ring.extend(r2.iter().skip(1).map(|n| (w2, *n)));
        }
        if ring.len() < 4 {
            return Err(MapError::Area {
                area,
                problem: format!(
                    "{role} ring has {} nodes, need at least 4 (closed)",
                    ring.len()
                ),
            });
        }
        rings.push(ring);
    }
    Ok(rings)
}

/// Even-odd point-in-ring test in degrees (rings of one map element span metres, where the
/// plate carrée is as good as any projection for containment).
fn contains(ring: &[LatLon], p: LatLon) -> bool {
    let mut inside = false;
    for (a, b) in ring.iter().zip(ring.iter().cycle().skip(1)) {
        if (a.lat_deg > p.lat_deg) != (b.lat_deg > p.lat_deg) {
            let t = (p.lat_deg - a.lat_deg) / (b.lat_deg - a.lat_deg);
            if p.lon_deg < a.lon_deg + t * (b.lon_deg - a.lon_deg) {
                inside = !inside;
            }
        }
    }
    inside
}

/// True when some node carries an `mgrs_code` tag next to `local_x` (Autoware maps without a
/// projector file).
pub fn has_mgrs_codes(bytes: &[u8]) -> bool {
    let needle = b"k=\"mgrs_code\"";
    let alt = b"k='mgrs_code'";
    bytes.windows(needle.len()).any(|w| w == needle) || bytes.windows(alt.len()).any(|w| w == alt)
}
