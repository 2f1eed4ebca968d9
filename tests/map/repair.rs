//! Repair, never refuse whole: bow ties split into their lobes (closed-form areas), duplicate
//! points and spikes removed, unrepairable elements skipped, each counted with its id; strict
//! mode refuses naming every element; mutated real maps never panic and every mutation is
//! repaired or reported; `labeler run` labels a drive whose map has injected bow ties.

use labeler::geo::Projector;
use labeler::map::{self, Class, ClassRules, MetricFeature, MetricShape, RepairKind, RoadMap};
use serde_json::Value;

use crate::common::{self, labeler_in, lanelet, simulate};

fn kinds_of(road: &RoadMap, id: &str) -> Vec<RepairKind> {
    road.repairs()
        .iter()
        .filter(|r| r.element == id)
        .map(|r| r.kind)
        .collect()
}

#[test]
fn bow_tie_becomes_its_two_lobes() {
    // Bounds cross at (5, 1): lobes (0,0)-(5,1)-(0,2) and (10,0)-(5,1)-(10,2), 5 m² each.
    let bow = lanelet(
        "lanelet 42",
        Class::Road,
        vec![[0.0, 0.0], [10.0, 2.0]],
        vec![[0.0, 2.0], [10.0, 0.0]],
    );
    let road = RoadMap::build(std::slice::from_ref(&bow)).unwrap();
    assert!(
        (road.road_area_m2() - 10.0).abs() < 1e-9,
        "{}",
        road.road_area_m2()
    );
    assert_eq!(
        kinds_of(&road, "lanelet 42"),
        [RepairKind::SelfIntersection]
    );
    assert_eq!(road.road_area().0.len(), 2);
    assert_eq!(road.query([1.0, 1.0]).class, Class::Road);
    assert_eq!(road.query([9.0, 1.0]).class, Class::Road);
    assert_eq!(road.query([5.0, 0.2]).class, Class::NotRoad);
    // Point (1, 1): nearest edge is the lobe's slanted side y = x/5 → distance (5 − 1)/√26.
    let d = road.query([1.0, 1.0]).signed_distance_m;
    assert!((d - 4.0 / 26f64.sqrt()).abs() < 1e-9, "{d}");
    // With a neighbour over the right lobe (winding −1 there): the lobe stays road, the union
    // is left lobe + rectangle = 5 + 10 m², no hole.
    let rect = lanelet(
        "lanelet 43",
        Class::Road,
        vec![[5.0, 2.0], [10.0, 2.0]],
        vec![[5.0, 0.0], [10.0, 0.0]],
    );
    let road = RoadMap::build(&[bow, rect]).unwrap();
    assert!(
        (road.road_area_m2() - 15.0).abs() < 1e-9,
        "{}",
        road.road_area_m2()
    );
    assert!(road.road_area().0.iter().all(|p| p.interiors().is_empty()));
    assert!(kinds_of(&road, "lanelet 43").is_empty());
}

#[test]
fn duplicates_spikes_and_degenerate_elements() {
    // A 10 m × 4 m area with a duplicated corner and a 3 m spike out of its east side.
    let area = MetricFeature {
        id: "area 7".into(),
        class: Class::Road,
        shape: MetricShape::Polygons(vec![vec![vec![
            [0.0, 0.0],
            [10.0, 0.0],
            [10.0, 0.0],
            [10.0, 2.0],
            [13.0, 2.0],
            [10.0, 2.0],
            [10.0, 4.0],
            [0.0, 4.0],
            [0.0, 0.0],
        ]]]),
    };
    // Both bounds on one line: nothing drivable.
    let flat = lanelet(
        "lanelet 8",
        Class::Road,
        vec![[0.0, 10.0], [5.0, 10.0]],
        vec![[0.0, 10.0], [5.0, 10.0]],
    );
    // Right bound drawn against the left one.
    let rev = lanelet(
        "lanelet 9",
        Class::Road,
        vec![[0.0, 20.0], [10.0, 20.0]],
        vec![[10.0, 17.0], [0.0, 17.0]],
    );
    let road = RoadMap::build(&[area, flat.clone(), rev]).unwrap();
    assert!(
        (road.road_area_m2() - 70.0).abs() < 1e-9,
        "{}",
        road.road_area_m2()
    );
    let mut a = kinds_of(&road, "area 7");
    a.sort();
    assert_eq!(a, [RepairKind::DuplicatePoints, RepairKind::Spike]);
    assert!(kinds_of(&road, "lanelet 8").iter().any(|k| k.is_skip()));
    // Bounds drawn against each other are aligned, as Lanelet2 does: no repair.
    assert!(kinds_of(&road, "lanelet 9").is_empty());
    // The spike is no road edge: 1 m east of the old spike's base is outside.
    assert_eq!(road.query([11.0, 2.0]).class, Class::NotRoad);
    // Only unrepairable elements: no road, and the message says how many were skipped.
    let e = RoadMap::build(&[flat]).unwrap_err().to_string();
    assert!(
        e.contains("no drivable road") && e.contains("1 skipped"),
        "{e}"
    );
    let s = map::RepairSummary::of(road.repairs());
    assert_eq!(s.repaired["spike"], ["area 7"]);
    assert_eq!(s.skipped.values().flatten().count(), 1);
}

/// Lanelet2 text with a bow tie and a dangling reference: repaired and skipped, and strict
/// mode refuses naming both.
#[test]
fn reader_skips_dangling_elements_and_strict_refuses() {
    let tmp = tempfile::tempdir().unwrap();
    let path = tmp.path().join("m.osm");
    let p = Projector::local(48.0, 11.0).unwrap();
    let node = |id: i64, x: f64, y: f64| {
        let (lat, lon) = p.inverse(x, y).unwrap();
        format!("  <node id=\"{id}\" lat=\"{lat:.11}\" lon=\"{lon:.11}\"/>\n")
    };
    let way = |id: i64, n: &[i64]| {
        let nds: String = n.iter().map(|r| format!("<nd ref=\"{r}\"/>")).collect();
        format!("  <way id=\"{id}\">{nds}</way>\n")
    };
    let ll = |id: i64, l: i64, r: i64| {
        format!("  <relation id=\"{id}\"><member type=\"way\" ref=\"{l}\" role=\"left\"/><member type=\"way\" ref=\"{r}\" role=\"right\"/><tag k=\"type\" v=\"lanelet\"/><tag k=\"subtype\" v=\"road\"/></relation>\n")
    };
    let text = format!(
        "<osm>\n{}{}{}{}{}{}{}{}{}{}</osm>\n",
        node(1, 0.0, 0.0),
        node(2, 10.0, 2.0),
        node(3, 0.0, 2.0),
        node(4, 10.0, 0.0),
        way(10, &[1, 2]),
        way(11, &[3, 4]),
        way(12, &[3, 99]),
        ll(100, 10, 11),
        ll(101, 12, 10),
        ll(102, 10, 55),
    );
    std::fs::write(&path, &text).unwrap();
    let src = map::parse_file(text.as_bytes(), &path, &ClassRules::default(), None).unwrap();
    let skipped: Vec<_> = src
        .repairs
        .iter()
        .map(|r| (r.element.as_str(), r.kind))
        .collect();
    assert_eq!(
        skipped,
        [
            ("lanelet 101", RepairKind::DanglingReference),
            ("lanelet 102", RepairKind::DanglingReference)
        ]
    );
    assert!(src.repairs[0].detail.contains("way 12") && src.repairs[0].detail.contains("node 99"));
    assert!(src.repairs[1].detail.contains("way 55"));
    let pr = Projector::new("local", src.extent()).unwrap();
    let road = RoadMap::build(&src.project(&pr).unwrap()).unwrap();
    assert!((road.road_area_m2() - 10.0).abs() < 1e-3);
    assert_eq!(
        kinds_of(&road, "lanelet 100"),
        [RepairKind::SelfIntersection]
    );

    // CLI: info lists them (text and JSON); --strict refuses naming every element.
    let out = labeler_in(tmp.path())
        .args(["--json", "map", "info", "m.osm", "--crs", "local"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        v["repairs"]["repaired"]["self_intersection"][0],
        "lanelet 100"
    );
    assert_eq!(
        v["repairs"]["skipped"]["dangling_reference"],
        serde_json::json!(["lanelet 101", "lanelet 102"])
    );
    let out = labeler_in(tmp.path())
        .args(["map", "info", "m.osm", "--crs", "local"])
        .output()
        .unwrap();
    let text_out = String::from_utf8_lossy(&out.stdout);
    assert!(
        text_out.contains("self_intersection") && text_out.contains("lanelet 102"),
        "{text_out}"
    );
    let out = labeler_in(tmp.path())
        .args(["map", "info", "m.osm", "--crs", "local", "--strict"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    for id in ["lanelet 100", "lanelet 101", "lanelet 102", "m.osm"] {
        assert!(err.contains(id), "{id}: {err}");
    }
    // map check: findings with lat/lon, exit 3.
    let out = labeler_in(tmp.path())
        .args(["--json", "map", "check", "m.osm", "--crs", "local"])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let f = v["findings"].as_array().unwrap();
    let has = |el: &str, check: &str| {
        f.iter().any(|x| {
            x["element"] == el
                && x["check"] == check
                && x["lat_deg"]
                    .as_f64()
                    .is_some_and(|l| (l - 48.0).abs() < 0.01)
        })
    };
    assert!(has("lanelet 100", "invalid_polygon"), "{v}");
    assert!(has("lanelet 101", "dangling_reference"), "{v}");
    assert!(has("way 12", "dangling_reference"), "{v}");
    assert_eq!(v["errors"].as_u64(), Some(3), "{v}");
}

/// `map check` on a clean map exits 0; on the findings a validator must report, exit 3.
#[test]
fn map_check_reports_each_kind() {
    let tmp = tempfile::tempdir().unwrap();
    let p = Projector::local(48.0, 11.0).unwrap();
    let node = |id: i64, x: f64, y: f64, ele: f64| {
        let (lat, lon) = p.inverse(x, y).unwrap();
        format!("  <node id=\"{id}\" lat=\"{lat:.11}\" lon=\"{lon:.11}\"><tag k=\"ele\" v=\"{ele}\"/></node>\n")
    };
    let way = |id: i64, n: &[i64]| {
        let nds: String = n.iter().map(|r| format!("<nd ref=\"{r}\"/>")).collect();
        format!("  <way id=\"{id}\">{nds}</way>\n")
    };
    let ll = |id: i64, l: i64, r: i64, sub: Option<&str>| {
        let st = sub
            .map(|s| format!("<tag k=\"subtype\" v=\"{s}\"/>"))
            .unwrap_or_default();
        format!("  <relation id=\"{id}\"><member type=\"way\" ref=\"{l}\" role=\"left\"/><member type=\"way\" ref=\"{r}\" role=\"right\"/><tag k=\"type\" v=\"lanelet\"/>{st}</relation>\n")
    };
    let clean = format!(
        "<osm>\n{}{}{}{}{}{}{}</osm>\n",
        node(1, 0.0, 3.0, 0.0),
        node(2, 20.0, 3.0, 0.5),
        node(3, 0.0, 0.0, 0.0),
        node(4, 20.0, 0.0, 0.5),
        way(10, &[1, 2]),
        way(11, &[3, 4]),
        ll(100, 10, 11, Some("road")),
    );
    std::fs::write(tmp.path().join("clean.osm"), &clean).unwrap();
    let out = labeler_in(tmp.path())
        .args(["map", "check", "clean.osm"])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    // Below lanelet 100: its bound drawn again 2 cm away (a seam); above lanelet 101: a 30 cm gap.
    let neighbours = [
        node(20, 0.0, -0.02, 0.0),
        node(21, 20.0, -0.02, 0.0),
        node(22, 0.0, -3.0, 0.0),
        node(23, 20.0, -3.0, 0.0),
        node(24, 0.0, 9.0, 0.0),
        node(25, 20.0, 9.0, 0.0),
        node(26, 0.0, 6.3, 0.0),
        node(27, 20.0, 6.3, 0.0),
        way(14, &[20, 21]),
        way(15, &[22, 23]),
        way(16, &[24, 25]),
        way(17, &[26, 27]),
        ll(103, 14, 15, Some("road")),
        ll(104, 16, 17, Some("road")),
    ]
    .concat();
    let bad = format!(
        "<osm>\n{}{}{}{}{}{}{}{}{}{}{}{}{}{}{}",
        node(1, 0.0, 3.0, 0.0),
        node(2, 20.0, 3.0, 8.0), // 8 m up over 20 m: a jump
        node(3, 0.0, 0.0, 0.0),
        node(4, 20.0, 0.0, 0.5),
        node(5, 5000.0, 0.0, 0.0), // far outside
        node(5, 5000.0, 0.0, 0.0), // duplicate id
        node(6, 0.0, 6.0, 0.0),
        node(7, 20.0, 6.0, 0.0),
        way(10, &[1, 2]),
        way(11, &[3, 4]),
        way(12, &[7, 6]), // drawn against way 10
        way(13, &[5]),
        ll(100, 10, 11, Some("road")),
        ll(101, 12, 10, None),
        ll(102, 12, 10, Some("magic_carpet")),
    ) + &neighbours
        + "</osm>\n";
    std::fs::write(tmp.path().join("bad.osm"), &bad).unwrap();
    let out = labeler_in(tmp.path())
        .args(["--json", "map", "check", "bad.osm"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(3));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let f = v["findings"].as_array().unwrap();
    let found = |check: &str, a: &str, b: &str| {
        f.iter().any(|x| {
            let s = format!("{} {}", x["element"], x["found"]);
            x["check"] == check && s.contains(a) && s.contains(b)
        })
    };
    assert!(found("shared_bound_not_shared_way", "100", "103"), "{v}");
    assert!(found("gap_between_neighbours", "101", "104"), "{v}");
    // Lanelets sharing a way (100 and 101) are neither.
    assert!(!found("gap_between_neighbours", "100", "101"), "{v}");
    for (el, check) in [
        ("node 5", "duplicate_id"),
        ("node 5", "node_far_outside"),
        ("way 10", "elevation_jump"),
        ("lanelet 101", "missing_subtype"),
        ("lanelet 102", "unknown_subtype"),
        ("lanelet 101", "inconsistent_bound_direction"),
    ] {
        assert!(
            f.iter().any(|x| x["element"] == el
                && x["check"] == check
                && x["expected"].as_str().is_some_and(|s| !s.is_empty())),
            "{el} {check}: {v}"
        );
    }
}

/// Mutated real map (nodes swapped into bow ties, deleted, duplicated, ways reversed): no
/// panic, and each mutation shows up as a repair or skip of the lanelet it touched.
mod mutated {
    use super::*;
    use proptest::prelude::*;

    fn base() -> Option<(Vec<u8>, std::path::PathBuf)> {
        let p = common::real("maps/borregasave_lanelet2_map.osm")?;
        Some((std::fs::read(&p).unwrap(), p))
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]
        #[test]
        fn every_mutation_is_repaired_or_reported(pick in 0usize..1000, what in 0u8..4) {
            let Some((bytes, path)) = base() else { return Ok(()); };
            let (mut raw, _) = map::read_lanelet2_file(&bytes, &path, None).unwrap();
            let lanelets: Vec<i64> = raw
                .relations
                .iter()
                .filter(|(_, (_, t))| t.get("type").map(String::as_str) == Some("lanelet"))
                .map(|(id, _)| *id)
                .collect();
            let id = lanelets[pick % lanelets.len()];
            let way_of = |raw: &map::lanelet2::RawOsm, role: &str| {
                raw.relations[&id].0.iter().find(|(_, _, r)| r == role).map(|(_, w, _)| *w).unwrap()
            };
            let (lw, rw) = (way_of(&raw, "left"), way_of(&raw, "right"));
            let expect: &[RepairKind] = match what {
                0 => {
                    // Swap the left bound's last node with the right bound's end beside it (the
                    // right way may be drawn either way): the outline crosses itself there.
                    let a = *raw.ways[&lw].last().unwrap();
                    let (r0, rn) = (raw.ways[&rw][0], *raw.ways[&rw].last().unwrap());
                    let deg = |x: i64, y: i64| {
                        let (p, q) = (raw.nodes[&x].pos, raw.nodes[&y].pos);
                        (p.lat_deg - q.lat_deg).hypot(p.lon_deg - q.lon_deg)
                    };
                    let b = if deg(a, rn) <= deg(a, r0) { rn } else { r0 };
                    prop_assume!(a != b);
                    let (na, nb) = (raw.nodes[&a], raw.nodes[&b]);
                    raw.nodes.insert(a, nb);
                    raw.nodes.insert(b, na);
                    &[RepairKind::SelfIntersection, RepairKind::InvalidRings]
                }
                1 => {
                    let n = raw.ways[&lw][0];
                    raw.nodes.remove(&n);
                    &[RepairKind::DanglingReference]
                }
                2 => {
                    let w = raw.ways.get_mut(&lw).unwrap();
                    let n = w[0];
                    w.insert(0, n);
                    &[RepairKind::DuplicatePoints]
                }
                _ => {
                    // Reversing one bound toggles map check's bound-direction note.
                    let noted = |raw: &map::lanelet2::RawOsm| {
                        let src = map::lanelet2::build(raw, &ClassRules::default()).unwrap();
                        let p = Projector::new("utm", src.extent()).unwrap();
                        let f = src.project(&p).unwrap();
                        map::check::check(raw, &src, &f, &p, &Default::default())
                            .iter()
                            .any(|x| x.element == format!("lanelet {id}") && x.check == "inconsistent_bound_direction")
                    };
                    let before = noted(&raw);
                    raw.ways.get_mut(&lw).unwrap().reverse();
                    prop_assert_ne!(before, noted(&raw));
                    &[]
                }
            };
            let touched = what != 3;
            let src = map::lanelet2::build(&raw, &ClassRules::default()).unwrap();
            let p = Projector::new("utm", src.extent()).unwrap();
            let features = src.project(&p).unwrap();
            let road = RoadMap::build(&features).unwrap();
            let _ = road.query([0.0, 0.0]);
            let all = map::repairs_of(&src, &features);
            let el = format!("lanelet {id}");
            prop_assert!(
                !touched || all.iter().any(|r| r.element == el && expect.contains(&r.kind)),
                "mutation {what} of {el}: {:?}",
                all.iter().filter(|r| r.element == el).collect::<Vec<_>>()
            );
        }
    }
}

/// `labeler run` on a simulated drive whose map has injected bow ties: labelled, with the
/// repairs in the manifest.
#[test]
fn run_labels_a_drive_whose_map_has_bow_ties() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    simulate(dir, "5", "2s", &[]);
    let maps: Vec<_> = std::fs::read_dir(dir.join("maps"))
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "osm"))
        .collect();
    assert_eq!(maps.len(), 1, "{maps:?}");
    let text = std::fs::read_to_string(&maps[0]).unwrap();
    let (raw, _) = map::read_lanelet2_file(text.as_bytes(), &maps[0], None).unwrap();
    // Swap the end nodes of the two bounds of the first three lanelets (in their ways' nd
    // lists): each outline crosses itself.
    let mut edited = text.clone();
    let mut bowed = Vec::new();
    for (id, (members, tags)) in raw.relations.iter() {
        if tags.get("type").map(String::as_str) != Some("lanelet") || bowed.len() == 3 {
            continue;
        }
        let way = |role: &str| {
            members
                .iter()
                .find(|(_, _, r)| r == role)
                .map(|(_, w, _)| *w)
        };
        let (Some(l), Some(r)) = (way("left"), way("right")) else {
            continue;
        };
        let (wl, wr) = (&raw.ways[&l], &raw.ways[&r]);
        let (a, b) = (*wl.last().unwrap(), *wr.last().unwrap());
        // Open bounds with distinct ends (a closed loop's last node is also its first).
        if a == b || wl[0] == a || wr[0] == b {
            continue;
        }
        let (pa, pb) = (raw.nodes[&a].pos, raw.nodes[&b].pos);
        // Move node a to b's place and b to a's: rewrite their lat/lon attributes.
        let find = |t: &str, n: i64| {
            t.find(&format!("<node id=\"{n}\""))
                .or_else(|| t.find(&format!("<node id='{n}'")))
        };
        let (Some(ia), Some(ib)) = (find(&edited, a), find(&edited, b)) else {
            continue;
        };
        let set = |t: &mut String, at: usize, lat: f64, lon: f64| {
            let end = at + t[at..].find('>').unwrap();
            let head = &t[at..end];
            let id_part = head.split(" lat").next().unwrap().to_string();
            let tail = if head.ends_with('/') { "/" } else { "" };
            t.replace_range(
                at..end,
                &format!("{id_part} lat=\"{lat:.11}\" lon=\"{lon:.11}\"{tail}"),
            );
        };
        set(&mut edited, ia, pb.lat_deg, pb.lon_deg);
        let ib = if ib > ia {
            find(&edited, b).unwrap()
        } else {
            ib
        };
        set(&mut edited, ib, pa.lat_deg, pa.lon_deg);
        bowed.push(format!("lanelet {id}"));
    }
    assert_eq!(bowed.len(), 3);
    std::fs::write(&maps[0], &edited).unwrap();
    let out = labeler_in(dir)
        .args(["--json", "run", "--every", "5m"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let m: Value =
        serde_json::from_slice(&std::fs::read(dir.join("out/dataset/manifest.json")).unwrap())
            .unwrap();
    assert!(m["scans"].as_u64().unwrap() > 0, "{m}");
    let reps = m["map_repairs"].as_object().unwrap();
    assert_eq!(reps.len(), 1, "{reps:?}");
    let rep = reps.values().next().unwrap();
    let listed: Vec<String> = ["self_intersection", "invalid_rings"]
        .iter()
        .flat_map(|k| rep["repaired"][k].as_array().cloned().unwrap_or_default())
        .filter_map(|v| v.as_str().map(String::from))
        .collect();
    for b in &bowed {
        assert!(listed.contains(b), "{b}: {rep}");
    }
}
