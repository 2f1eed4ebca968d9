//! Inputs found by the cargo-fuzz targets (fuzz/README.md), minimised and rebuilt here from
//! synthetic bytes: each once panicked, hung or allocated without bound.

use labeler::motion::nmea::{days_from_civil, parse_nmea, sentence};

/// `fuzz nmea`: a ZDA with a 12-digit year made the epoch's stamp overflow i64
/// (`stamp_ms * 1_000_000`, a panic under overflow checks, a wrapped stamp without).
#[test]
fn nmea_zda_year_out_of_range_is_refused_not_overflowed() {
    let text = [
        sentence("GPZDA,120000.00,02,01,999999999999,00,00"),
        sentence("GPGGA,120000.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"),
    ]
    .join("\n");
    match parse_nmea(&text, "zda.nmea", None) {
        Ok(log) => assert!(log.fixes.is_empty()),
        Err(e) => assert!(e.to_string().contains("date"), "{e}"),
    }
    // A caller's date past 2262 (the end of i64 ns): the epoch is skipped with a reason.
    let late = days_from_civil(2263, 1, 1);
    let log = parse_nmea(&text, "zda.nmea", Some(late)).expect("parses");
    assert!(log.fixes.is_empty());
    assert!(
        log.skipped.keys().any(|k| k.contains("1678–2262")),
        "{:?}",
        log.skipped
    );
    // In range, the same GGA is a fix.
    let log = parse_nmea(&text, "zda.nmea", Some(days_from_civil(2024, 1, 2))).expect("parses");
    assert_eq!(log.fixes.len(), 1);
}

/// `drive.toml` `nmea_date` with a year of more than four digits is refused (it fed the same
/// day count).
#[test]
fn drive_toml_nmea_date_needs_a_four_digit_year() {
    use labeler::recording::file_drive::ymd;
    assert_eq!(ymd("2018-08-02"), Some((2018, 8, 2)));
    assert_eq!(ymd("999999999999-01-01"), None);
    assert_eq!(
        labeler::motion::parse_iso_date("99999999999999-01-01"),
        None
    );
}

/// `fuzz pcd`: WIDTH × HEIGHT past usize overflowed (`width * height`), and fields whose
/// COUNTs are all 0 made a zero-byte point (`chunks_exact(0)` panics). Both are header errors.
#[test]
fn pcd_header_overflow_and_empty_points_are_errors() {
    use labeler::dataset::pcd::read_pcd;
    let head = |fields: &str, width: &str, height: &str| {
        format!(
            "VERSION 0.7\nFIELDS {fields}\nSIZE 4 4\nTYPE F F\nCOUNT {}\nWIDTH {width}\nHEIGHT {height}\nDATA binary\n",
            if fields.contains('y') { "1 1" } else { "0 0" }
        )
    };
    let e = read_pcd(head("x y", "300", "5555555550000133030").as_bytes()).unwrap_err();
    assert!(e.to_string().contains("does not fit"), "{e}");
    let e = read_pcd(head("a b", "2", "1").as_bytes()).unwrap_err();
    assert!(e.to_string().contains("COUNT 0"), "{e}");
    let big = "VERSION 0.7\nFIELDS x y\nSIZE 8 8\nTYPE F F\nCOUNT 2305843009213693952 2305843009213693952\nWIDTH 1\nDATA ascii\n";
    assert!(read_pcd(big.as_bytes()).is_err());
}

/// `fuzz opendrive`: a lane width polynomial with a coefficient of 2e19 keeps every chord
/// outside the tolerance, and the refinement, limited only by depth 40, split 2^40 times (a
/// hang), then the strip validity check, quadratic in the outline, ran on 40 000 points.
/// Stations per lane section are now bounded and long outlines are checked in pieces.
#[test]
fn opendrive_runaway_width_polynomial_is_bounded() {
    use labeler::map::opendrive::read_document;
    let xodr = r#"<?xml version="1.0"?>
<OpenDRIVE>
  <header revMajor="1" revMinor="4"><geoReference><![CDATA[+proj=tmerc +lat_0=37.4 +lon_0=-122.0]]></geoReference></header>
  <road name="" length="100" id="0" junction="-1">
    <planView><geometry s="0" x="0" y="0" hdg="0" length="100"><line/></geometry></planView>
    <lanes>
      <laneSection s="0">
        <center><lane id="0" type="driving" level="false"/></center>
        <right>
          <lane id="-1" type="driving" level="false">
            <width sOffset="0" a="3.3" b="0.3" c="0.04" d="-2e19"/>
          </lane>
        </right>
      </laneSection>
    </lanes>
  </road>
</OpenDRIVE>"#;
    let doc = read_document(xodr.as_bytes()).expect("reads");
    let t0 = std::time::Instant::now();
    let stations = doc.roads[0].tessellate(0);
    // The runaway happened (stations far past what 100 m needs) and stopped at the bound.
    assert!(stations.len() > 1000, "{} stations", stations.len());
    assert!(stations.len() <= 8192 + 64, "{} stations", stations.len());
    let lanes = labeler::map::opendrive::lane_polygons(&doc.roads[0]);
    assert_eq!(lanes.len(), 1);
    assert!(t0.elapsed().as_secs() < 30, "took {:?}", t0.elapsed());
}
