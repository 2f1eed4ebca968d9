//! Lanelet2 OSM reader (XML as JOSM and the Lanelet2 tools write it).
//!
//! Read: `node` (lat/lon; `ele`, `local_x`/`local_y` tags are kept out: lat/lon is authoritative),
//! `way` (`nd` refs), `relation` with `type=lanelet` (members `left`/`right`, optional
//! `centerline`; tag `subtype`, default `road`), `type=multipolygon` areas (`outer`/`inner` ways,
//! stitched into rings), `type=regulatory_element` (counted). Elements with `action="delete"` or
//! `visible="false"` are skipped; ids may be negative (unsaved JOSM edits). Only ways used by a
//! lanelet or area are resolved, so a missing node is an error exactly when it matters.

use std::collections::{BTreeMap, HashMap};

use quick_xml::events::{BytesStart, Event};
use quick_xml::Reader;

use super::{ClassRules, Feature, LatLon, MapError, MapFormat, Shape, SourceMap};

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

/// Parse a Lanelet2 OSM document.
pub fn parse(bytes: &[u8], rules: &ClassRules) -> Result<SourceMap, MapError> {
    let text = std::str::from_utf8(bytes).map_err(|e| MapError::Xml {
        offset: e.valid_up_to() as u64,
        message: "not UTF-8".into(),
    })?;
    let mut reader = Reader::from_str(text);
    reader.config_mut().trim_text(true);

    let mut nodes: HashMap<i64, LatLon> = HashMap::new();
    let mut ways: HashMap<i64, Vec<i64>> = HashMap::new();
    let mut relations: BTreeMap<i64, Relation> = BTreeMap::new();
    let mut open = Open::None;
    let mut saw_osm = false;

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
                            let lat_deg = parse_deg(&attrs, "lat", 90.0, id)?;
                            let lon_deg = parse_deg(&attrs, "lon", 180.0, id)?;
                            nodes.insert(id, LatLon { lat_deg, lon_deg });
                            Open::Node
                        }
                        "way" => {
                            ways.insert(id, Vec::new());
                            Open::Way(id)
                        }
                        _ => {
                            relations.insert(id, Relation::default());
                            Open::Relation(id)
                        }
                    }
                };
                if is_empty {
                    open = Open::None;
                }
            }
            "nd" => {
                if let Open::Way(w) = open {
                    let attrs = attributes(e, offset)?;
                    let r = parse_ref(&attrs, format!("way {w} nd"))?;
                    if let Some(list) = ways.get_mut(&w) {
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
                if let Open::Relation(rid) = open {
                    let attrs = attributes(e, offset)?;
                    if let (Some(k), Some(v)) = (get(&attrs, "k"), get(&attrs, "v")) {
                        if let Some(rel) = relations.get_mut(&rid) {
                            rel.tags.insert(k.to_string(), v.to_string());
                        }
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
    for (&rid, rel) in &relations {
        match rel.tags.get("type").map(String::as_str) {
            Some("lanelet") => {
                let bound = |role: &str| -> Result<Vec<LatLon>, MapError> {
                    let ms: Vec<_> = rel
                        .members
                        .iter()
                        .filter(|(ty, _, r)| r == role && (ty == "way" || ty.is_empty()))
                        .collect();
                    match ms.as_slice() {
                        [(_, w, _)] => {
                            let pts = resolve(*w, rid, role)?;
                            if pts.len() < 2 {
                                return Err(MapError::Lanelet {
                                    lanelet: rid,
                                    problem: format!(
                                        "{role} bound (way {w}) has {} node(s), need at least 2",
                                        pts.len()
                                    ),
                                });
                            }
                            Ok(pts)
                        }
                        [] => Err(MapError::Lanelet {
                            lanelet: rid,
                            problem: format!("has no {role} bound (member way with role {role:?})"),
                        }),
                        more => Err(MapError::Lanelet {
                            lanelet: rid,
                            problem: format!("has {} {role} bounds, expected 1", more.len()),
                        }),
                    }
                };
                let left = bound("left")?;
                let right = bound("right")?;
                let subtype = rel
                    .tags
                    .get("subtype")
                    .cloned()
                    .unwrap_or_else(|| "road".into());
                *by_subtype.entry(subtype.clone()).or_insert(0) += 1;
                features.push(Feature {
                    id: format!("lanelet {rid}"),
                    class: rules.class_of(&subtype),
                    subtype,
                    shape: Shape::Lanelet { left, right },
                });
            }
            Some("multipolygon") => {
                areas += 1;
                let subtype = rel.tags.get("subtype").cloned().unwrap_or_default();
                let rings_of = |role: &str| -> Result<Vec<Vec<LatLon>>, MapError> {
                    let mut parts = Vec::new();
                    for (_, w, r) in rel.members.iter().filter(|(_, _, r)| r == role) {
                        let refs = ways.get(w).ok_or_else(|| MapError::MissingWay {
                            relation: rid,
                            way: *w,
                            role: r.clone(),
                        })?;
                        parts.push((*w, refs.clone()));
                    }
                    stitch(rid, role, parts)?
                        .into_iter()
                        .map(|ring| {
                            ring.iter()
                                .map(|(w, n)| {
                                    nodes
                                        .get(n)
                                        .copied()
                                        .ok_or(MapError::MissingNode { way: *w, node: *n })
                                })
                                .collect()
                        })
                        .collect()
                };
                let outers = rings_of("outer")?;
                let inners = rings_of("inner")?;
                if outers.is_empty() {
                    return Err(MapError::Area {
                        area: rid,
                        problem: "has no outer ring".into(),
                    });
                }
                // Holes go to every outer ring; the union step sorts out which one holds them.
                let mut polys: Vec<Vec<Vec<LatLon>>> =
                    outers.into_iter().map(|o| vec![o]).collect();
                if polys.len() == 1 {
                    polys[0].extend(inners);
                } else if !inners.is_empty() {
                    return Err(MapError::Area {
                        area: rid,
                        problem: format!(
                            "{} outer rings with {} inner rings: holes in multi-part areas are not supported",
                            polys.len(),
                            inners.len()
                        ),
                    });
                }
                features.push(Feature {
                    id: format!("area {rid}"),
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
