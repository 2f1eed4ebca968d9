//! `labeler map info|render|query` and `labeler grid`: outputs and exit codes.

use labeler::geo::Projector;

use crate::common::labeler;

const LAT0: f64 = 48.78;
const LON0: f64 = 2.03;

/// GeoJSON: a road square 0..40 m × 0..40 m around the origin's local frame, and a
/// do-not-care strip 40..50 m east of it.
fn write_map(dir: &std::path::Path) -> std::path::PathBuf {
    let p = Projector::local(LAT0, LON0).unwrap();
    let ring = |pts: &[(f64, f64)]| -> String {
        let v: Vec<String> = pts
            .iter()
            .map(|&(x, y)| {
                let (lat, lon) = p.inverse(x, y).unwrap();
                format!("[{lon:.11},{lat:.11}]")
            })
            .collect();
        format!("[[{}]]", v.join(","))
    };
    let road = ring(&[
        (0.0, 0.0),
        (40.0, 0.0),
        (40.0, 40.0),
        (0.0, 40.0),
        (0.0, 0.0),
    ]);
    let dc = ring(&[
        (40.0, 0.0),
        (50.0, 0.0),
        (50.0, 40.0),
        (40.0, 40.0),
        (40.0, 0.0),
    ]);
    let text = format!(
        r#"{{"type":"FeatureCollection","features":[
  {{"type":"Feature","properties":{{"class":"road"}},"geometry":{{"type":"Polygon","coordinates":{road}}}}},
  {{"type":"Feature","properties":{{"class":"dont_care"}},"geometry":{{"type":"Polygon","coordinates":{dc}}}}}]}}"#
    );
    let path = dir.join("square.geojson");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn info_json() {
    let dir = tempfile::tempdir().unwrap();
    let map = write_map(dir.path());
    let out = labeler()
        .args(["--json", "map", "info"])
        .arg(&map)
        .args(["--crs", "EPSG:2154"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["crs"], "EPSG:2154");
    let area = v["road_area_m2"].as_f64().unwrap();
    assert!((area - 1600.0).abs() < 2.0, "{area}"); // Lambert-93 scale error near 1e-4
    let edge = v["edge_length_m"].as_f64().unwrap();
    assert!((edge - 160.0).abs() < 0.1, "{edge}");
    let bbox = v["bbox_latlon_deg"].as_array().unwrap();
    assert!((bbox[0].as_f64().unwrap() - LAT0).abs() < 1e-6);
}

#[test]
fn query_csv_and_grid_outputs() {
    let dir = tempfile::tempdir().unwrap();
    let map = write_map(dir.path());
    let p = Projector::local(LAT0, LON0).unwrap();
    let mut csv = String::from("id,lat,lon\n");
    for (id, x, y) in [(1, 20.0, 10.0), (2, 45.0, 20.0), (3, -3.0, -4.0)] {
        let (lat, lon) = p.inverse(x, y).unwrap();
        csv.push_str(&format!("{id},{lat:.11},{lon:.11}\n"));
    }
    let pts = dir.path().join("pts.csv");
    std::fs::write(&pts, csv).unwrap();
    let out_csv = dir.path().join("out.csv");
    labeler()
        .args(["map", "query"])
        .arg(&map)
        .args(["--crs", "local", "--points"])
        .arg(&pts)
        .arg("--out")
        .arg(&out_csv)
        .assert()
        .success();
    let text = std::fs::read_to_string(&out_csv).unwrap();
    let rows: Vec<Vec<String>> = text
        .lines()
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    assert_eq!(rows[0], ["id", "lat", "lon", "class", "distance_m"]);
    let d = |r: &Vec<String>| r[4].parse::<f64>().unwrap();
    assert_eq!(rows[1][3], "road");
    assert!((d(&rows[1]) - 10.0).abs() < 2e-3, "{:?}", rows[1]);
    assert_eq!(rows[2][3], "dont_care");
    assert!((d(&rows[2]) - 5.0).abs() < 2e-3, "{:?}", rows[2]);
    assert_eq!(rows[3][3], "not_road");
    assert!((d(&rows[3]) - 5.0).abs() < 2e-3, "{:?}", rows[3]);

    // Grid centred on the square, looking north: 80 m along N, 50 m along E.
    let (lat, lon) = p.inverse(20.0, 20.0).unwrap();
    let npy = dir.path().join("g.npy");
    labeler()
        .args(["grid"])
        .arg(&map)
        .args([
            "--crs",
            "local",
            "--pose",
            &format!("{lat},{lon},90"),
            "--out",
        ])
        .arg(&npy)
        .assert()
        .success();
    let bytes = std::fs::read(&npy).unwrap();
    assert_eq!(&bytes[..6], b"\x93NUMPY");
    let header_len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let header = std::str::from_utf8(&bytes[10..10 + header_len]).unwrap();
    assert!(
        header.contains("(400, 250)") && header.contains("|u1"),
        "{header}"
    );
    let cells = &bytes[10 + header_len..];
    assert_eq!(cells.len(), 400 * 250);
    // Yaw 90°: x = north, y = west. Road where |x| < 20 and |y| < 20: 200 × 200 cells;
    // do-not-care east of it, y in (−30, −20), cut by the grid's edge at y = −25: 25 × 200.
    let road = cells.iter().filter(|&&c| c == 1).count();
    let dc = cells.iter().filter(|&&c| c == 255).count();
    assert!((road as i64 - 40_000).abs() <= 400, "{road}");
    assert!((dc as i64 - 5_000).abs() <= 300, "{dc}");
    // Centre cell is road; the front-left corner (x 40, y 25) is not.
    assert_eq!(cells[200 * 250 + 125], 1);
    assert_eq!(cells[0], 0);
    let side: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("g.npy.json")).unwrap()).unwrap();
    assert!(side["crs"].as_str().unwrap().contains("+proj=tmerc"));

    let png = dir.path().join("g.png");
    labeler()
        .args(["grid"])
        .arg(&map)
        .args(["--pose", &format!("{lat},{lon},0"), "--out"])
        .arg(&png)
        .assert()
        .success();
    let img = image::open(&png).unwrap().to_rgb8();
    assert_eq!(img.dimensions(), (250, 400));

    let render = dir.path().join("map.png");
    labeler()
        .args(["map", "render"])
        .arg(&map)
        .arg("--png")
        .arg(&render)
        .args(["--crs", "local", "--resolution", "0.5"])
        .assert()
        .success();
    let img = image::open(&render).unwrap().to_rgb8();
    // 50 m × 40 m plus 5 m margins at 0.5 m per pixel.
    let (w, h) = img.dimensions();
    assert!(w.abs_diff(120) <= 1 && h.abs_diff(100) <= 1, "{w} × {h}");
    assert_eq!(img.get_pixel(w / 2, h / 2).0, labeler::grid::class_rgb(1));
}

#[test]
fn errors_and_exit_codes() {
    let dir = tempfile::tempdir().unwrap();
    let map = write_map(dir.path());
    let out = labeler()
        .args(["map", "info"])
        .arg(&map)
        .args(["--crs", "EPSG:99999999"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("EPSG:99999999"));
    let out = labeler()
        .args(["grid"])
        .arg(&map)
        .args(["--pose", "48.7,2.2", "--out", "x.npy"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("LAT,LON,YAW_DEG"));
    let out = labeler()
        .args(["map", "info", "/nonexistent/map.osm"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/map.osm"));
    let bad = dir.path().join("bad.csv");
    std::fs::write(&bad, "lat,lon\n48.7,2.2\nabc,2.2\n").unwrap();
    let out = labeler()
        .args(["map", "query"])
        .arg(&map)
        .arg("--points")
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("line 3") && err.contains("abc"), "{err}");
}
