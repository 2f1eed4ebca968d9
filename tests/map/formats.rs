//! Lanelet2 OSM and GeoJSON readers: real-tool quirks, classes, full path through PROJ, and
//! bad input (errors naming the element, never a panic).

use labeler::geo::Projector;
use labeler::map::{self, Class, ClassRules, MapError, RoadMap, SourceMap};

const LAT0: f64 = 48.78;
const LON0: f64 = 2.03;

/// Lanelet2 OSM from local metric coordinates (via the "local" projection's inverse), the way
/// the simulator writes one: `nodes` as (id, x_m, y_m), then raw way/relation XML.
fn osm(nodes: &[(i64, f64, f64)], rest: &str) -> String {
    let p = Projector::local(LAT0, LON0).unwrap();
    let mut s = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<osm version=\"0.6\" generator=\"test\">\n  <bounds minlat=\"48\" minlon=\"2\" maxlat=\"49\" maxlon=\"3\"/>\n");
    for &(id, x, y) in nodes {
        let (lat, lon) = p.inverse(x, y).unwrap();
        s.push_str(&format!(
            "  <node id=\"{id}\" lat=\"{lat:.11}\" lon=\"{lon:.11}\" version=\"1\">\n    <tag k=\"ele\" v=\"0.0\"/>\n    <tag k=\"local_x\" v=\"{x}\"/>\n    <tag k=\"local_y\" v=\"{y}\"/>\n  </node>\n"
        ));
    }
    s.push_str(rest);
    s.push_str("</osm>\n");
    s
}

fn way(id: i64, nodes: &[i64]) -> String {
    let mut s = format!("  <way id=\"{id}\">\n");
    for n in nodes {
        s.push_str(&format!("    <nd ref=\"{n}\"/>\n"));
    }
    s + "    <tag k=\"type\" v=\"line_thin\"/>\n  </way>\n"
}

fn lanelet(id: i64, left: i64, right: i64, subtype: &str) -> String {
    format!(
        "  <relation id=\"{id}\">\n    <member type=\"way\" ref=\"{left}\" role=\"left\"/>\n    <member type=\"way\" ref=\"{right}\" role=\"right\"/>\n    <tag k=\"type\" v=\"lanelet\"/>\n    <tag k=\"subtype\" v=\"{subtype}\"/>\n    <tag k=\"location\" v=\"urban\"/>\n    <tag k=\"one_way\" v=\"yes\"/>\n  </relation>\n"
    )
}

/// Road x 0..100, lanes y 0..3.5 (road), 3.5..7 (road, bounds reversed, negative JOSM ids),
/// 7..10 (bus lane: do-not-care), walkway -2..0 (not road), a deleted lanelet, a regulatory
/// element, and a multipolygon parking area with a hole.
fn town() -> String {
    let nodes = [
        (1, 0.0, 0.0),
        (2, 100.0, 0.0),
        (3, 0.0, 3.5),
        (4, 100.0, 3.5),
        (-5, 0.0, 7.0),
        (-6, 100.0, 7.0),
        (7, 0.0, 10.0),
        (8, 100.0, 10.0),
        (9, 0.0, -2.0),
        (10, 100.0, -2.0),
        (20, 0.0, 20.0),
        (21, 30.0, 20.0),
        (22, 30.0, 40.0),
        (23, 0.0, 40.0),
        (24, 10.0, 25.0),
        (25, 20.0, 25.0),
        (26, 20.0, 35.0),
        (27, 10.0, 35.0),
    ];
    let mut rest = String::new();
    rest += &way(100, &[1, 2]);
    rest += &way(101, &[3, 4]);
    rest += &way(-102, &[-6, -5]); // drawn backwards
    rest += &way(103, &[7, 8]);
    rest += &way(104, &[9, 10]);
    rest += &way(110, &[20, 21, 22]);
    rest += &way(111, &[22, 23, 20]);
    rest += &way(112, &[24, 25, 26, 27, 24]);
    rest += &lanelet(1000, 101, 100, "road");
    rest += &lanelet(-1001, -102, 101, "road"); // shares way 101 with lanelet 1000
    rest += &lanelet(1002, 103, -102, "bus_lane");
    rest += &lanelet(1003, 100, 104, "walkway");
    rest += "  <relation id=\"1004\" action=\"delete\">\n    <member type=\"way\" ref=\"999\" role=\"left\"/>\n    <tag k=\"type\" v=\"lanelet\"/>\n  </relation>\n";
    rest += "  <relation id=\"1005\" visible=\"false\">\n    <tag k=\"type\" v=\"lanelet\"/>\n  </relation>\n";
    rest += "  <relation id=\"2000\">\n    <member type=\"relation\" ref=\"1000\" role=\"refers\"/>\n    <tag k=\"type\" v=\"regulatory_element\"/>\n    <tag k=\"subtype\" v=\"speed_limit\"/>\n  </relation>\n";
    rest += "  <relation id=\"3000\">\n    <member type=\"way\" ref=\"110\" role=\"outer\"/>\n    <member type=\"way\" ref=\"111\" role=\"outer\"/>\n    <member type=\"way\" ref=\"112\" role=\"inner\"/>\n    <tag k=\"type\" v=\"multipolygon\"/>\n    <tag k=\"subtype\" v=\"road\"/>\n  </relation>\n";
    osm(&nodes, &rest)
}

fn load(text: &str) -> Result<SourceMap, MapError> {
    map::parse(text.as_bytes(), &ClassRules::default())
}

#[test]
fn town_reads_with_real_tool_quirks() {
    let src = load(&town()).unwrap();
    assert_eq!(src.lanelets_by_subtype.get("road"), Some(&2));
    assert_eq!(src.lanelets_by_subtype.get("bus_lane"), Some(&1));
    assert_eq!(src.lanelets_by_subtype.get("walkway"), Some(&1));
    assert_eq!(src.lanelets_by_subtype.values().sum::<usize>(), 4);
    assert_eq!(src.regulatory_elements, 1);
    assert_eq!(src.areas, 1);
    let p = Projector::new("local", src.extent()).unwrap();
    let p_local = Projector::local(LAT0, LON0).unwrap();
    let road = RoadMap::build(&src.project(&p).unwrap()).unwrap();
    // Query in the map CRS at points given in the test's local frame.
    let q = |x: f64, y: f64| {
        let (lat, lon) = p_local.inverse(x, y).unwrap();
        let (e, n) = p.forward(lat, lon).unwrap();
        road.query([e, n])
    };
    // Tmerc scale error over 100 m is below 1e-6 m; the origins differ, so allow mm.
    let a = q(50.0, 1.0);
    assert_eq!(a.class, Class::Road);
    assert!((a.signed_distance_m - 1.0).abs() < 2e-3, "{a:?}");
    let b = q(50.0, 3.5); // shared way: not an edge
    assert!((b.signed_distance_m - 3.5).abs() < 2e-3, "{b:?}");
    let c = q(50.0, 8.0); // bus lane
    assert_eq!(c.class, Class::DontCare);
    assert!((c.signed_distance_m + 1.0).abs() < 2e-3, "{c:?}");
    let d = q(50.0, -1.0); // walkway
    assert_eq!(d.class, Class::NotRoad);
    assert!((d.signed_distance_m + 1.0).abs() < 2e-3, "{d:?}");
    let e = q(15.0, 30.0); // hole in the area
    assert_eq!(e.class, Class::NotRoad);
    assert!((e.signed_distance_m + 5.0).abs() < 2e-3, "{e:?}");
    let f = q(5.0, 30.0); // in the area's ring
    assert_eq!(f.class, Class::Road);
    assert!((f.signed_distance_m - 5.0).abs() < 2e-3, "{f:?}");
    // Road area: two lanes 700 m² + ring 600 − 100 m².
    assert!(
        (road.road_area_m2() - 1200.0).abs() < 0.01,
        "{}",
        road.road_area_m2()
    );
}

#[test]
fn classes_are_configurable() {
    let rules = ClassRules {
        road: vec!["road".into(), "bus_lane".into()],
        dont_care: vec!["walkway".into()],
        ..ClassRules::default()
    };
    let src = map::parse(town().as_bytes(), &rules).unwrap();
    let classes: Vec<(String, Class)> = src
        .features
        .iter()
        .map(|f| (f.subtype.clone(), f.class))
        .collect();
    assert!(classes.contains(&("bus_lane".into(), Class::Road)));
    assert!(classes.contains(&("walkway".into(), Class::DontCare)));
}

#[test]
fn geojson_reads_classes() {
    let text = r#"{"type":"FeatureCollection","features":[
      {"type":"Feature","properties":{"class":"road"},"geometry":{"type":"Polygon","coordinates":[[[2.0,48.0],[2.001,48.0],[2.001,48.001],[2.0,48.001],[2.0,48.0]]]}},
      {"type":"Feature","properties":{"class":"dont_care"},"geometry":{"type":"MultiPolygon","coordinates":[[[[2.002,48.0],[2.003,48.0],[2.003,48.001],[2.002,48.0]]]]}},
      {"type":"Feature","properties":{"class":"sidewalk"},"geometry":{"type":"Polygon","coordinates":[[[2.004,48.0],[2.005,48.0],[2.005,48.001],[2.004,48.0]]]}}
    ]}"#;
    let src = load(text).unwrap();
    assert_eq!(src.features.len(), 3);
    assert_eq!(src.features[0].class, Class::Road);
    assert_eq!(src.features[1].class, Class::DontCare);
    assert_eq!(src.features[2].class, Class::NotRoad);
    let p = Projector::new("utm", src.extent()).unwrap();
    assert_eq!(p.crs(), "EPSG:32631");
    let road = RoadMap::build(&src.project(&p).unwrap()).unwrap();
    // 0.001° × 0.001° at 48° N: about 74.5 m × 111.2 m.
    assert!(
        (road.road_area_m2() - 8285.0).abs() < 30.0,
        "{}",
        road.road_area_m2()
    );
    let (e, n) = p.forward(48.0005, 2.0005).unwrap();
    assert_eq!(road.query([e, n]).class, Class::Road);
    let (e, n) = p.forward(48.0002, 2.0028).unwrap();
    assert_eq!(road.query([e, n]).class, Class::DontCare);

    let err = load(r#"{"type":"FeatureCollection","features":[{"type":"Feature","properties":{"class":"road"},"geometry":{"type":"Point","coordinates":[2.0,48.0]}}]}"#).unwrap_err();
    assert!(
        err.to_string().contains("feature 0") && err.to_string().contains("Point"),
        "{err}"
    );
    let err = load(r#"{"type":"FeatureCollection","features":[{"type":"Feature","properties":{"class":"road"},"geometry":{"type":"Polygon","coordinates":[[[200.0,48.0],[2.0,48.0],[2.0,49.0],[200.0,48.0]]]}}]}"#).unwrap_err();
    assert!(err.to_string().contains("200"), "{err}");
    assert!(load("{\"type\":\"Point\",\"coordinates\":[1,2]}").is_err());
    assert!(load("{not json").is_err());
}

fn err_of(text: &str) -> String {
    let r = load(text).and_then(|src| {
        let p = Projector::new("local", src.extent()).map_err(|source| MapError::Projection {
            id: "map".into(),
            source,
        })?;
        RoadMap::build(&src.project(&p)?)
    });
    // The message with its causes, as the CLI prints it.
    labeler::error::error_chain(&r.expect_err("bad input accepted"))
}

#[test]
fn bad_input_names_the_element() {
    let nodes = [(1, 0.0, 0.0), (2, 10.0, 0.0), (3, 0.0, 3.0), (4, 10.0, 3.0)];
    // Elements that cannot be built are skipped and named, the map is not refused whole.
    let skipped = |text: &str| -> String {
        let src = load(text).unwrap();
        let p = Projector::new("local", src.extent()).unwrap();
        let all = map::repairs_of(&src, &src.project(&p).unwrap());
        all.iter().map(|r| format!("{r}\n")).collect()
    };
    let good = way(20, &[3, 4]) + &way(21, &[1, 2]) + &lanelet(1, 20, 21, "road");
    // Way referencing a missing node.
    let e = skipped(&osm(
        &nodes,
        &(good.clone() + &way(11, &[3, 77]) + &lanelet(5, 11, 21, "road")),
    ));
    assert!(
        e.contains("lanelet 5") && e.contains("way 11") && e.contains("node 77"),
        "{e}"
    );
    // Lanelet with one bound.
    let one = "  <relation id=\"6\">\n    <member type=\"way\" ref=\"21\" role=\"left\"/>\n    <tag k=\"type\" v=\"lanelet\"/>\n  </relation>\n";
    let e = skipped(&osm(&nodes, &(good.clone() + one)));
    assert!(e.contains("lanelet 6") && e.contains("right"), "{e}");
    // Member way that is not in the map.
    let e = skipped(&osm(&nodes, &(good.clone() + &lanelet(8, 21, 55, "road"))));
    assert!(e.contains("relation 8") && e.contains("way 55"), "{e}");
    // Self-intersecting bounds (left and right cross): repaired.
    let e = skipped(&osm(
        &nodes,
        &(way(10, &[1, 4]) + &way(11, &[3, 2]) + &lanelet(9, 11, 10, "road")),
    ));
    assert!(
        e.contains("lanelet 9") && e.contains("self_intersection"),
        "{e}"
    );
    // A bound with a single node.
    let e = skipped(&osm(
        &nodes,
        &(good.clone() + &way(10, &[1]) + &lanelet(12, 20, 10, "road")),
    ));
    assert!(e.contains("lanelet 12") && e.contains("1 node"), "{e}");
    // Only skipped elements: no road.
    let only = osm(
        &nodes,
        &(way(10, &[1]) + &way(11, &[3, 4]) + &lanelet(12, 11, 10, "road")),
    );
    let src = load(&only).unwrap();
    assert!(src.features.is_empty() && src.repairs[0].element == "lanelet 12");
    // Empty map.
    let e = err_of(&osm(&[], ""));
    assert!(
        e.contains("extent") || e.contains("no drivable road"),
        "{e}"
    );
    let e = err_of("<osm version=\"0.6\"></osm>");
    assert!(!e.is_empty());
    // Not a number.
    let e = err_of("<osm><node id=\"3\" lat=\"abc\" lon=\"2\"/></osm>");
    assert!(
        e.contains("node 3") && e.contains("lat") && e.contains("abc"),
        "{e}"
    );
    let e = err_of("<osm><node id=\"4\" lat=\"95\" lon=\"2\"/></osm>");
    assert!(e.contains("node 4") && e.contains("95"), "{e}");
    let e = err_of("<osm><node id=\"x1\" lat=\"1\" lon=\"2\"/></osm>");
    assert!(e.contains("x1"), "{e}");
    // Broken XML.
    let e = err_of("<osm><node id=\"1\" lat=\"1\" lon=\"2\"></way></osm>");
    assert!(e.contains("XML"), "{e}");
    let e = err_of("no xml at all");
    assert!(e.contains("osm"), "{e}");
    // Unclosed multipolygon ring: skipped, named.
    let e = skipped(&osm(&nodes, &(good + &way(10, &[1, 2, 4]) + "  <relation id=\"30\">\n    <member type=\"way\" ref=\"10\" role=\"outer\"/>\n    <tag k=\"type\" v=\"multipolygon\"/>\n    <tag k=\"subtype\" v=\"road\"/>\n  </relation>\n")));
    assert!(e.contains("area 30") && e.contains("not closed"), "{e}");
}

#[test]
fn unknown_crs_is_an_error() {
    let src = load(&town()).unwrap();
    let e = Projector::new("EPSG:123456789", src.extent())
        .unwrap_err()
        .to_string();
    assert!(e.contains("EPSG:123456789"), "{e}");
    let e = Projector::new("+proj=nonsense", src.extent())
        .unwrap_err()
        .to_string();
    assert!(e.contains("nonsense"), "{e}");
    // Lambert-93 holds this map: same road area within the projection's scale error.
    let l93 = Projector::new("EPSG:2154", None).unwrap();
    let road = RoadMap::build(&src.project(&l93).unwrap()).unwrap();
    assert!(
        (road.road_area_m2() - 1200.0).abs() / 1200.0 < 2e-3,
        "{}",
        road.road_area_m2()
    );
}

mod fuzzish {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]
        /// Truncated or byte-mutated OSM: an error or a map, never a panic (the fuzz target
        /// fuzz/fuzz_targets/osm.rs does the same at scale).
        #[test]
        fn mutated_osm_never_panics(cut in 0usize..4000, edits in proptest::collection::vec((0usize..4000, any::<u8>()), 0..8)) {
            let mut bytes = town().into_bytes();
            for (at, b) in edits {
                let k = at % bytes.len();
                bytes[k] = b;
            }
            bytes.truncate(cut.min(bytes.len()).max(bytes.len() / 2));
            if let Ok(src) = map::parse(&bytes, &ClassRules::default()) {
                if let Ok(p) = Projector::new("local", src.extent()) {
                    if let Ok(f) = src.project(&p) {
                        if let Ok(road) = RoadMap::build(&f) {
                            let _ = road.query([1.0, 2.0]);
                            let _ = road.query([f64::NAN, 2.0]);
                        }
                    }
                }
            }
        }
    }
}
