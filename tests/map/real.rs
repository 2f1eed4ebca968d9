//! Real Lanelet2 maps (../shared/data/real/maps): every one loads, repaired where it must be;
//! road areas and 2,000 query points per map against GEOS, and Autoware's projector frames
//! against pyproj (tests/data/map_reference.json, made once by scripts/map_reference.py).

use std::path::Path;

use labeler::geo::Projector;
use labeler::map::autoware::{LocalFrame, LocalPoint, ProjectorInfo};
use labeler::map::{self, ClassRules, RepairKind, RoadMap};
use serde_json::Value;

use crate::common;

fn reference() -> Value {
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/map_reference.json"),
    )
    .unwrap();
    serde_json::from_str(&text).unwrap()
}

fn load(path: &Path) -> (map::SourceMap, Projector, RoadMap) {
    let bytes = std::fs::read(path).unwrap();
    let src = map::parse_file(&bytes, path, &ClassRules::default(), None)
        .unwrap_or_else(|e| panic!("{}: {}", path.display(), labeler::error::error_chain(&e)));
    let p = Projector::new("utm", src.extent()).unwrap();
    let road = RoadMap::build(&src.project(&p).unwrap())
        .unwrap_or_else(|e| panic!("{}: {}", path.display(), labeler::error::error_chain(&e)));
    (src, p, road)
}

#[test]
fn every_real_lanelet2_map_loads() {
    let Some(dir) = common::real("maps") else {
        return;
    };
    let mut paths: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "osm"))
        .collect();
    paths.sort();
    assert!(paths.len() >= 3, "{paths:?}");
    for p in &paths {
        let (src, _, road) = load(p);
        assert!(road.road_area_m2() > 1000.0, "{}", p.display());
        let name = p.file_name().unwrap().to_string_lossy().to_string();
        eprintln!(
            "{name}: road {:.1} m², {} repairs by the reader, {} by the build, projector {:?}",
            road.road_area_m2(),
            src.repairs.len(),
            road.repairs().len(),
            src.projector_file
        );
        if name == "lanelet2_mapping_example.osm" {
            // The bow tie that used to refuse the whole map is split into its lobes.
            assert!(
                road.repairs().iter().any(|r| r.element == "lanelet 45566"
                    && r.kind == RepairKind::SelfIntersection),
                "{:?}",
                road.repairs()
            );
        }
        if name.starts_with("autoware") || name.starts_with("borregas") {
            // Autoware maps: positions from local_x/local_y (projector file or mgrs_code).
            let (_, n) = src.projector_file.as_ref().expect("local coordinates used");
            assert!(*n > 100, "{n}");
        }
    }
}

/// Road area within 0.5 % of GEOS; on 2,000 points, class agreement ≥ 99.5 % and distance
/// within 2 cm for ≥ 99 %.
#[test]
fn real_maps_agree_with_geos() {
    let Some(dir) = common::real("maps") else {
        return;
    };
    let r = reference();
    for m in r["maps"].as_array().unwrap() {
        let file = m["file"].as_str().unwrap();
        let (_, p, road) = load(&dir.join(file));
        assert_eq!(p.crs(), m["crs"].as_str().unwrap(), "{file}");
        let geos = m["road_area_closed_m2"].as_f64().unwrap();
        let area = road.road_area_m2();
        let rel = (area - geos).abs() / geos;
        let pts = m["points"].as_array().unwrap();
        let (mut same, mut near) = (0usize, 0usize);
        for q in pts {
            let (lat, lon) = (q[0].as_f64().unwrap(), q[1].as_f64().unwrap());
            let (e, n) = p.forward(lat, lon).unwrap();
            let a = road.query([e, n]);
            same += usize::from(a.class.as_str() == q[2].as_str().unwrap());
            near += usize::from((a.signed_distance_m.abs() - q[3].as_f64().unwrap()).abs() <= 0.02);
        }
        let (fs, fn_) = (
            same as f64 / pts.len() as f64,
            near as f64 / pts.len() as f64,
        );
        eprintln!(
            "{file}: area {area:.1} m² vs GEOS {geos:.1} m² ({:.3} %), class {:.2} %, distance within 2 cm {:.2} %",
            100.0 * rel,
            100.0 * fs,
            100.0 * fn_
        );
        assert!(rel < 0.005, "{file}: {area} vs {geos}");
        assert!(fs >= 0.995, "{file}: class agreement {fs}");
        assert!(fn_ >= 0.99, "{file}: distance agreement {fn_}");
    }
}

/// Each Autoware frame places local coordinates where pyproj does, to 1 mm.
#[test]
fn autoware_frames_match_pyproj() {
    let r = reference();
    let f = &r["frames"];
    let o: Vec<f64> = f["origin"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let origin = [o[0], o[1], o[2]];
    let metres = |lat: f64, lon: f64, lat2: f64, lon2: f64| {
        let dn = (lat - lat2).to_radians() * 6_371_000.0;
        let de = (lon - lon2).to_radians() * 6_371_000.0 * lat.to_radians().cos();
        dn.hypot(de)
    };
    let mut checked = 0;
    for (name, info) in [
        (
            "TransverseMercator",
            ProjectorInfo::TransverseMercator { origin },
        ),
        (
            "LocalCartesianUTM",
            ProjectorInfo::LocalCartesianUtm { origin },
        ),
        ("LocalCartesian", ProjectorInfo::LocalCartesian { origin }),
    ] {
        let frame = LocalFrame::new(info);
        for q in f[name].as_array().unwrap() {
            let v: Vec<f64> = q
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            let p = LocalPoint {
                x_m: v[0],
                y_m: v[1],
                ele_m: v[2],
                mgrs_code: None,
            };
            let (lat, lon) = frame.to_latlon(&p).unwrap();
            let d = metres(lat, lon, v[3], v[4]);
            assert!(d < 1e-3, "{name}: {v:?} → {lat}, {lon}: {d} m");
            checked += 1;
        }
    }
    for q in f["MGRS"].as_array().unwrap() {
        let sq = q[0].as_str().unwrap();
        let v: Vec<f64> = (1..5).map(|k| q[k].as_f64().unwrap()).collect();
        // Once from the projector file's grid, once from a node's own mgrs_code.
        for (grid, code) in [
            (Some(sq.to_string()), None),
            (None, Some(format!("{sq}123456"))),
        ] {
            let frame = LocalFrame::new(ProjectorInfo::Mgrs { grid });
            let p = LocalPoint {
                x_m: v[0],
                y_m: v[1],
                ele_m: 0.0,
                mgrs_code: code,
            };
            let (lat, lon) = frame.to_latlon(&p).unwrap();
            let d = metres(lat, lon, v[2], v[3]);
            assert!(d < 1e-3, "{sq}: {v:?} → {lat}, {lon}: {d} m");
            checked += 1;
        }
    }
    assert!(checked >= 100, "{checked}");
}

/// A projector file names the frame; lat/lon may be 0 or absent; `--projector` and the
/// `<prefix>_map_projector_info.yaml` name are found.
#[test]
fn projector_file_beside_the_map_places_local_nodes() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    // A 3.5 m × 30 m lanelet in square 54SUE at local (1000, 2000), lat/lon 0 or absent.
    let node = |id: i64, x: f64, y: f64, ll: &str| {
        format!(
            "  <node id=\"{id}\" {ll}>\n    <tag k=\"local_x\" v=\"{x}\"/>\n    <tag k=\"local_y\" v=\"{y}\"/>\n    <tag k=\"ele\" v=\"3\"/>\n  </node>\n"
        )
    };
    let osm = format!(
        "<?xml version=\"1.0\"?>\n<osm>\n{}{}{}{}  <way id=\"10\"><nd ref=\"1\"/><nd ref=\"2\"/></way>\n  <way id=\"11\"><nd ref=\"3\"/><nd ref=\"4\"/></way>\n  <relation id=\"5\">\n    <member type=\"way\" ref=\"10\" role=\"left\"/>\n    <member type=\"way\" ref=\"11\" role=\"right\"/>\n    <tag k=\"type\" v=\"lanelet\"/>\n    <tag k=\"subtype\" v=\"road\"/>\n  </relation>\n</osm>\n",
        node(1, 1000.0, 2003.5, "lat=\"0\" lon=\"0\""),
        node(2, 1030.0, 2003.5, "lat=\"0\" lon=\"0\""),
        node(3, 1000.0, 2000.0, ""),
        node(4, 1030.0, 2000.0, ""),
    );
    let map = dir.join("site_lanelet2_map.osm");
    std::fs::write(&map, &osm).unwrap();
    // Without a projector file the map is refused for the nodes without lat/lon, by name.
    let e = map::parse_file(osm.as_bytes(), &map, &ClassRules::default(), None).unwrap_err();
    assert!(e.to_string().contains("node 3"), "{e}");
    std::fs::write(
        dir.join("site_map_projector_info.yaml"),
        "projector_type: MGRS\nvertical_datum: WGS84\nmgrs_grid: 54SUE\n",
    )
    .unwrap();
    let src = map::parse_file(osm.as_bytes(), &map, &ClassRules::default(), None).unwrap();
    assert_eq!(src.projector_file.as_ref().map(|(_, n)| *n), Some(4));
    let p = Projector::new("mgrs:54SUE", src.extent()).unwrap();
    let road = RoadMap::build(&src.project(&p).unwrap()).unwrap();
    assert!(
        (road.road_area_m2() - 105.0).abs() < 1e-3,
        "{}",
        road.road_area_m2()
    );
    let [e0, n0, e1, n1] = road.extent_m();
    for (a, b) in [(e0, 1000.0), (n0, 2000.0), (e1, 1030.0), (n1, 2003.5)] {
        assert!((a - b).abs() < 1e-6, "{a} vs {b}");
    }
    // --projector FILE wins over the file beside the map.
    let other = dir.join("other.yaml");
    std::fs::write(&other, "projector_type: MGRS\nmgrs_grid: 54SUF\n").unwrap();
    let src2 = map::parse_file(osm.as_bytes(), &map, &ClassRules::default(), Some(&other)).unwrap();
    let (lat1, _) = p.inverse(1000.0, 2000.0).unwrap();
    let lat2 = src2.extent().unwrap().lat_min_deg;
    // 54SUF is the square north of 54SUE: 100 km, about 0.9°.
    assert!((lat2 - lat1 - 0.9).abs() < 0.05, "{lat1} {lat2}");
    // A bad projector file is named.
    std::fs::write(&other, "projector_type: Mercator\n").unwrap();
    let e = map::parse_file(osm.as_bytes(), &map, &ClassRules::default(), Some(&other))
        .unwrap_err()
        .to_string();
    assert!(e.contains("other.yaml") && e.contains("Mercator"), "{e}");
}
