//! OpenDRIVE on the real Sunnyvale street (BorregasAve.xodr): against its Lanelet2 twin (road
//! area, placement on the Earth) and against an independent reader's lane polygons (pyxodr,
//! tests/fixtures/borregasave_xodr_reference.csv from scripts/opendrive_reference.py).

use labeler::geo::Projector;
use labeler::map::{self, opendrive, Class, ClassRules, RoadMap};

use crate::common::{labeler, ok_json, real};

const XODR: &str = "maps/BorregasAve.xodr";
const TWIN: &str = "maps/borregasave_lanelet2_map.osm";

fn road_map(path: &std::path::Path, crs: &str) -> (map::SourceMap, RoadMap) {
    let bytes = std::fs::read(path).unwrap();
    let src = map::parse(&bytes, &ClassRules::default()).unwrap();
    let p = Projector::new(crs, src.extent()).unwrap();
    let road = RoadMap::build(&src.project(&p).unwrap()).unwrap();
    (src, road)
}

/// IoU of two [e_min, n_min, e_max, n_max] boxes.
fn box_iou(a: [f64; 4], b: [f64; 4]) -> f64 {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let area = |e: [f64; 4]| (e[2] - e[0]) * (e[3] - e[1]);
    w * h / (area(a) + area(b) - w * h)
}

#[test]
fn borregas_matches_its_lanelet2_twin_in_area_and_place() {
    let (Some(xodr), Some(twin)) = (real(XODR), real(TWIN)) else {
        return;
    };
    let (xs, x) = road_map(&xodr, "utm");
    let (_, l) = road_map(&twin, "utm");
    let (ax, al) = (x.road_area_m2(), l.road_area_m2());
    assert_eq!(xs.format, map::MapFormat::OpenDrive);
    // Same UTM zone, so the extents compare in metres. LGSVL's export turns its x/y a quarter
    // turn against the geoReference (x is south, y east: the street runs north-south in the
    // twin, east-west as written); an `<offset hdg="-pi/2">` in the header (projected =
    // R(hdg)·inertial + offset) puts it onto the twin.
    let (ex, el) = (x.extent_m(), l.extent_m());
    let text = std::fs::read_to_string(&xodr).unwrap();
    let turned = text.replacen(
        "</geoReference>",
        "</geoReference>\n<offset x=\"0\" y=\"0\" z=\"0\" hdg=\"-1.5707963267948966\"/>",
        1,
    );
    let src = map::parse(turned.as_bytes(), &ClassRules::default()).unwrap();
    let p = Projector::new("utm", src.extent()).unwrap();
    let et = RoadMap::build(&src.project(&p).unwrap()).unwrap();
    let (iou_as_is, iou_turned) = (box_iou(ex, el), box_iou(et.extent_m(), el));
    eprintln!(
        "road area: OpenDRIVE {ax:.1} m², Lanelet2 {al:.1} m²; extent IoU with the twin {iou_as_is:.2} as written, {iou_turned:.2} turned"
    );
    assert!((ax - al).abs() / al < 0.02, "{ax} vs {al}");
    assert!((et.road_area_m2() - ax).abs() < 1e-6 * ax);
    assert!(
        iou_turned > 0.9 && iou_as_is < 0.5,
        "{ex:?} / {:?} vs {el:?}",
        et.extent_m()
    );
}

#[test]
fn borregas_classes_agree_with_an_independent_reader() {
    let Some(xodr) = real(XODR) else {
        return;
    };
    let fixture = include_str!("../fixtures/borregasave_xodr_reference.csv");
    let bytes = std::fs::read(&xodr).unwrap();
    let src = map::parse(&bytes, &ClassRules::default()).unwrap();
    // The reference is in the file's inertial x/y: project into the geoReference's own CRS, as
    // the reader resolved it, so that map metres are inertial metres.
    let doc = opendrive::read_document(&bytes).unwrap();
    let def = opendrive::resolve_false_origin(
        &doc.geo_reference,
        opendrive::FalseOrigin::Auto,
        [doc.roads[0].plan[0].x, doc.roads[0].plan[0].y],
    );
    let p = Projector::new(&def, None).unwrap();
    let road = RoadMap::build(&src.project(&p).unwrap()).unwrap();
    let header = fixture.lines().next().unwrap();
    let ref_area: f64 = header
        .split_whitespace()
        .find_map(|t| t.strip_prefix("road_area_m2="))
        .unwrap()
        .parse()
        .unwrap();
    let (mut n, mut agree) = (0usize, 0usize);
    for line in fixture.lines().skip(2) {
        let f: Vec<&str> = line.split(',').collect();
        let (x, y): (f64, f64) = (f[0].parse().unwrap(), f[1].parse().unwrap());
        let expected = match f[2] {
            "road" => Class::Road,
            "dont_care" => Class::DontCare,
            _ => Class::NotRoad,
        };
        n += 1;
        agree += usize::from(road.query([x, y]).class == expected);
    }
    let share = agree as f64 / n as f64;
    let area = road.road_area_m2();
    eprintln!(
        "class agreement with pyxodr {share:.4} on {n} points; road area {area:.1} vs {ref_area:.1} m²"
    );
    assert_eq!(n, 2000);
    assert!(share >= 0.99, "{share}");
    assert!(
        (area - ref_area).abs() / ref_area < 0.01,
        "{area} vs {ref_area}"
    );
}

#[test]
fn map_info_reads_opendrive() {
    let Some(xodr) = real(XODR) else {
        return;
    };
    let v = ok_json(labeler().args(["--json", "map", "info"]).arg(&xodr));
    assert_eq!(v["format"], "open_drive");
    assert!(v["road_area_m2"].as_f64().unwrap() > 5000.0, "{v}");
    assert!(v["crs"].as_str().unwrap().starts_with("EPSG:326"), "{v}");
}

/// `map query` (the CLI path, default UTM) classes the fixture's points as pyxodr does, away
/// from the edges (the points go to lat/lon through the geoReference).
#[test]
fn map_query_on_opendrive_agrees_with_the_reference() {
    let Some(xodr) = real(XODR) else {
        return;
    };
    let bytes = std::fs::read(&xodr).unwrap();
    let doc = opendrive::read_document(&bytes).unwrap();
    let def = opendrive::resolve_false_origin(
        &doc.geo_reference,
        opendrive::FalseOrigin::Drop,
        [0.0, 0.0],
    );
    let p = Projector::new(&def, None).unwrap();
    let fixture = include_str!("../fixtures/borregasave_xodr_reference.csv");
    let mut csv = String::from("lat,lon,expected\n");
    for line in fixture.lines().skip(2) {
        let f: Vec<&str> = line.split(',').collect();
        if f[3].parse::<f64>().unwrap().abs() < 0.1 {
            continue;
        }
        let (lat, lon) = p
            .inverse(f[0].parse().unwrap(), f[1].parse().unwrap())
            .unwrap();
        csv += &format!("{lat:.10},{lon:.10},{}\n", f[2]);
    }
    let dir = tempfile::tempdir().unwrap();
    let pts = dir.path().join("pts.csv");
    std::fs::write(&pts, csv).unwrap();
    let out = labeler()
        .args(["map", "query"])
        .arg(&xodr)
        .arg("--points")
        .arg(&pts)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let rows: Vec<Vec<&str>> = text
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    let wrong: Vec<_> = rows.iter().filter(|r| r[2] != r[3]).collect();
    assert!(
        rows.len() > 1900 && wrong.is_empty(),
        "{} rows, {wrong:?}",
        rows.len()
    );
}
