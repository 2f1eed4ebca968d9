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

/// An OpenDRIVE document of one straight road `id` of `length_m` with one right lane whose
/// `<width>` records are `widths`.
fn one_lane_road(id: u32, length_m: u32, widths: &str) -> String {
    format!(
        r#"<?xml version="1.0"?>
<OpenDRIVE>
  <header revMajor="1" revMinor="4"><geoReference><![CDATA[+proj=tmerc +lat_0=37.4 +lon_0=-122.0]]></geoReference></header>
  <road name="" length="{length_m}" id="{id}" junction="-1">
    <planView><geometry s="0" x="0" y="0" hdg="0" length="{length_m}"><line/></geometry></planView>
    <lanes>
      <laneSection s="0">
        <center><lane id="0" type="driving" level="false"/></center>
        <right><lane id="-1" type="driving" level="false">{widths}</lane></right>
      </laneSection>
    </lanes>
  </road>
</OpenDRIVE>"#
    )
}

/// `fuzz opendrive`: a lane width polynomial with a coefficient of 2e19 keeps every chord
/// outside the tolerance, and the refinement, limited only by depth 40, split 2^40 times (a
/// hang), then the strip validity check, quadratic in the outline, ran on 40 000 points.
/// Stations per lane section are now bounded and long outlines are checked in pieces.
#[test]
fn opendrive_runaway_width_polynomial_is_bounded() {
    use labeler::map::opendrive::read_document;
    let xodr = one_lane_road(
        0,
        100,
        r#"<width sOffset="0" a="3.3" b="0.3" c="0.04" d="-2e19"/>"#,
    );
    // Read: refused, naming the lane and how far the width reaches.
    let err = read_document(xodr.as_bytes()).unwrap_err().to_string();
    assert!(
        err.contains("laneSection 0 lane -1 <width>") && err.contains("is no road"),
        "{err}"
    );
    // Built past the reader's check, tessellation still stops at its station bound.
    let sane = xodr.replace("d=\"-2e19\"", "d=\"0\"");
    let mut doc = read_document(sane.as_bytes()).expect("reads");
    doc.roads[0].sections[0].right[0].widths[0].d = -2e19;
    let stations = doc.roads[0].tessellate(0);
    // The runaway happened (stations far past what 100 m needs) and stopped at the bound.
    assert!(stations.len() > 1000, "{} stations", stations.len());
    assert!(stations.len() <= 8192 + 64, "{} stations", stations.len());
    let lanes = labeler::map::opendrive::lane_polygons(&doc.roads[0]);
    assert_eq!(lanes.len(), 1);
}

/// `fuzz opendrive`: a width piece of 342 km (a damaged digit) among sane ones is refused
/// before its kilometre-wide strip reaches the road union; a piece whose cubic peaks inside
/// its interval is caught there too, not only at its ends.
#[test]
fn opendrive_lane_width_far_from_the_reference_line_is_refused() {
    use labeler::map::opendrive::read_document;
    let doc = |widths: &str| one_lane_road(7, 20, widths);
    let ok = doc(r#"<width sOffset="0" a="3.5" b="0" c="0" d="0"/>"#);
    assert!(read_document(ok.as_bytes()).is_ok());
    let jump = doc(
        r#"<width sOffset="0" a="1.44" b="0.1" c="0" d="0"/><width sOffset="9.86" a="0342255.74" b="0.07" c="-0.02" d="0.006"/>"#,
    );
    let err = read_document(jump.as_bytes()).unwrap_err().to_string();
    assert!(
        err.contains("road 7") && err.contains("sOffset 9.86"),
        "{err}"
    );
    // 3.5 m at both ends of its 20 m and 1003.5 m at 10 m: a peak inside the interval.
    let hump = doc(r#"<width sOffset="0" a="3.5" b="200" c="-10" d="0"/>"#);
    let err = read_document(hump.as_bytes()).unwrap_err().to_string();
    assert!(err.contains("at 10 m into it"), "{err}");
}

/// `fuzz nmea`: a time or coordinate field with a multi-byte character before its sixth byte
/// (`1é0000.00`, `4é7.0`) was sliced inside the character.
#[test]
fn nmea_non_ascii_time_and_coordinate_fields_are_skipped() {
    let text = [
        sentence("GPZDA,120000.00,02,01,2024,00,00"),
        sentence("GPGGA,1\u{e9}0000.00,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"),
        sentence("GPGGA,120001.00,4\u{e9}7.0,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"),
        sentence("GPRMC,120002.00,A,4807.038,N,01\u{e9}1.000,E,0.0,0.0,020124,,"),
    ]
    .join("\n");
    let log = parse_nmea(&text, "utf8.nmea", None).expect("parses");
    assert!(log.fixes.is_empty(), "{:?}", log.fixes);
    assert_eq!(
        log.skipped.values().map(|v| v.0).sum::<u64>(),
        3,
        "{:?}",
        log.skipped
    );
}

/// An MCAP file of a header, one chunk (times 0, `uncompressed_size`, CRC 0, `compression`,
/// `records`), a data end and a footer, written to `dir/name`.
fn mcap_of_one_chunk(
    dir: &std::path::Path,
    name: &str,
    uncompressed_size: u64,
    compression: &str,
    records: &[u8],
) -> std::path::PathBuf {
    let rec = mcap_record;
    fn s(x: &str) -> Vec<u8> {
        [&(x.len() as u32).to_le_bytes()[..], x.as_bytes()].concat()
    }
    let magic = b"\x89MCAP0\r\n";
    let mut chunk = Vec::new();
    for v in [0u64, 0, uncompressed_size] {
        chunk.extend_from_slice(&v.to_le_bytes());
    }
    chunk.extend_from_slice(&0u32.to_le_bytes());
    chunk.extend_from_slice(&s(compression));
    chunk.extend_from_slice(&(records.len() as u64).to_le_bytes());
    chunk.extend_from_slice(records);
    let file = [
        &magic[..],
        &rec(0x01, &[s("ros2"), s("t")].concat()),
        &rec(0x06, &chunk),
        &rec(0x0F, &0u32.to_le_bytes()),
        &rec(0x02, &[0u8; 20]),
        &magic[..],
    ]
    .concat();
    let path = dir.join(name);
    std::fs::write(&path, file).unwrap();
    path
}

/// One MCAP record: opcode, body length (u64 LE), body.
fn mcap_record(op: u8, body: &[u8]) -> Vec<u8> {
    let mut v = vec![op];
    v.extend_from_slice(&(body.len() as u64).to_le_bytes());
    v.extend_from_slice(body);
    v
}

/// The message stream of the MCAP file at `path` yields something, and only errors.
fn assert_stream_only_errors(path: &std::path::Path) {
    let rec = labeler::recording::open(path).expect("the header is sound");
    let items: Vec<_> = rec.messages(None).expect("stream").collect();
    assert!(
        !items.is_empty() && items.iter().all(|m| m.is_err()),
        "{}: {items:?}",
        path.display()
    );
}

/// `fuzz mcap`: an uncompressed chunk holding a record whose length is near u64::MAX made
/// mcap 0.26's chunk reader overflow `9 + len` (a panic; without overflow checks a slice
/// panic), also in a chunk cut off by the end of the file. The stream now stops at that
/// chunk with an error.
#[test]
fn mcap_chunk_record_length_overflow_is_an_error() {
    let mut records = vec![0x05];
    records.extend_from_slice(&(u64::MAX - 3).to_le_bytes());
    records.extend_from_slice(&[0u8; 16]);
    let dir = tempfile::tempdir().unwrap();
    let path = mcap_of_one_chunk(
        dir.path(),
        "overflow.mcap",
        records.len() as u64,
        "",
        &records,
    );
    let rec = labeler::recording::open(&path).expect("the header is sound");
    let items: Vec<_> = rec.messages(None).expect("stream").collect();
    assert!(items.iter().any(|m| m.is_err()), "{items:?}");
    assert!(items.iter().all(|m| m.is_err()));
    // The same chunk cut off by the end of the file 4 bytes into the record's body.
    let header_len = 9 + 8 + 5;
    let cut = 8 + header_len + 9 + 40 + 13;
    let short = std::fs::read(&path).unwrap()[..cut].to_vec();
    std::fs::write(&path, short).unwrap();
    let rec = labeler::recording::open(&path).expect("the header is sound");
    let items: Vec<_> = rec.messages(None).expect("stream").collect();
    assert!(items.iter().all(|m| m.is_err()), "{items:?}");
}

/// `fuzz opendrive`: plan-view pieces 1.5e-9 m apart with a lane-width kink between them
/// made `kinks[lo..hi]` a reversed range (lo > hi).
#[test]
fn opendrive_stations_closer_than_the_kink_tolerance() {
    use labeler::map::opendrive::{lane_polygons, read_document};
    let xodr = r#"<?xml version="1.0"?>
<OpenDRIVE>
  <header revMajor="1" revMinor="4"><geoReference><![CDATA[+proj=tmerc +lat_0=37.4 +lon_0=-122.0]]></geoReference></header>
  <road name="" length="100" id="0" junction="-1">
    <planView>
      <geometry s="0" x="0" y="0" hdg="0" length="50"><line/></geometry>
      <geometry s="50" x="50" y="0" hdg="0" length="0.0000000015"><line/></geometry>
      <geometry s="50.0000000015" x="50.0000000015" y="0" hdg="0" length="49.9999999985"><line/></geometry>
    </planView>
    <lanes>
      <laneSection s="0">
        <center><lane id="0" type="driving" level="false"/></center>
        <right>
          <lane id="-1" type="driving" level="false">
            <width sOffset="0" a="3.5" b="0" c="0" d="0"/>
            <width sOffset="50.00000000075" a="3.5" b="0.01" c="0" d="0"/>
          </lane>
        </right>
      </laneSection>
    </lanes>
  </road>
</OpenDRIVE>"#;
    let doc = read_document(xodr.as_bytes()).expect("reads");
    let stations = doc.roads[0].tessellate(0);
    assert!(stations.len() >= 3);
    assert_eq!(lane_polygons(&doc.roads[0]).len(), 1);
}

/// `fuzz pcap`: a pcapng block (here a Process Information Block) whose length field is 8,
/// less than the 12-byte block frame, made pcap-parser 0.17 subtract with overflow.
#[test]
fn pcapng_block_shorter_than_its_frame_is_an_error() {
    let mut file = Vec::new();
    // Section header: type, length 28, byte-order magic, version 1.0, section length -1.
    for v in [0x0A0D_0D0Au32, 28, 0x1A2B_3C4D] {
        file.extend_from_slice(&v.to_le_bytes());
    }
    file.extend_from_slice(&1u16.to_le_bytes());
    file.extend_from_slice(&0u16.to_le_bytes());
    file.extend_from_slice(&(-1i64).to_le_bytes());
    file.extend_from_slice(&28u32.to_le_bytes());
    // Process Information Block, length 8.
    for v in [0x8000_0001u32, 8, 8] {
        file.extend_from_slice(&v.to_le_bytes());
    }
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("short.pcapng");
    std::fs::write(&path, file).unwrap();
    let rec = labeler::recording::open(&path).expect("the section header is sound");
    let items: Vec<_> = rec.messages(None).expect("stream").collect();
    assert!(items.iter().any(|m| m.is_err()), "{items:?}");
    assert!(rec.topics().is_err() || rec.topics().is_ok());
}

/// `fuzz mcap`: a zstd chunk declaring 2.8e18 uncompressed bytes made mcap 0.26 reserve them
/// (an allocation failure aborts). A chunk declaring more than 1 GiB now ends the stream
/// with an error.
#[test]
fn mcap_chunk_declaring_a_huge_uncompressed_size_is_an_error() {
    let records = [0x28u8, 0xb5, 0x2f, 0xfd, 0, 0, 0, 0];
    let dir = tempfile::tempdir().unwrap();
    let path = mcap_of_one_chunk(
        dir.path(),
        "huge.mcap",
        2_821_266_740_685_002_505,
        "zstd",
        &records,
    );
    let rec = labeler::recording::open(&path).expect("the header is sound");
    let items: Vec<_> = rec.messages(None).expect("stream").collect();
    assert!(items.iter().all(|m| m.is_err()), "{items:?}");
    assert!(!items.is_empty());
}

/// `fuzz mcap`: a top-level record whose length is u64::MAX overflowed `9 + len` inside
/// mcap 0.26's linear reader; the stream now ends before it, with an error.
#[test]
fn mcap_top_level_record_length_overflow_is_an_error() {
    let mut file = b"\x89MCAP0\r\n".to_vec();
    let header = [&4u32.to_le_bytes()[..], b"ros2", &1u32.to_le_bytes(), b"t"].concat();
    file.push(0x01);
    file.extend_from_slice(&(header.len() as u64).to_le_bytes());
    file.extend_from_slice(&header);
    file.push(0xff);
    file.extend_from_slice(&u64::MAX.to_le_bytes());
    file.extend_from_slice(&[0xff; 64]);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("record_overflow.mcap");
    std::fs::write(&path, &file).unwrap();
    let Ok(rec) = labeler::recording::open(&path) else {
        return; // refused on open: as good
    };
    let items: Vec<_> = rec.messages(None).expect("stream").collect();
    assert!(
        !items.is_empty() && items.iter().all(|m| m.is_err()),
        "{items:?}"
    );
}

/// `fuzz mcap`: a zstd chunk whose first record declares 7.2e16 bytes made mcap 0.26's chunk
/// reader reserve them before checking them against the chunk (an allocation failure
/// aborts). Such a chunk, zstd or lz4, now ends the stream with an error; the same chunk
/// with a record that fits reads.
#[test]
fn mcap_compressed_chunk_record_longer_than_the_chunk_is_an_error() {
    use std::io::Write;
    let record = |len: u64| {
        let mut r = vec![0x0F]; // data end, which a chunk may not hold: any record will do
        r.extend_from_slice(&len.to_le_bytes());
        r.extend_from_slice(&[0u8; 4]);
        r
    };
    let lz4 = |plain: &[u8]| {
        let mut e = lz4::EncoderBuilder::new().build(Vec::new()).unwrap();
        e.write_all(plain).unwrap();
        e.finish().0
    };
    let dir = tempfile::tempdir().unwrap();
    for (compression, long) in [
        ("zstd", true),
        ("zstd", false),
        ("lz4", true),
        ("lz4", false),
    ] {
        let plain = record(if long { 0x0101_0101_0101_0101 } else { 4 });
        let packed = match compression {
            "zstd" => zstd::bulk::compress(&plain, 3).unwrap(),
            _ => lz4(&plain),
        };
        let name = format!("{compression}_{long}.mcap");
        let path = mcap_of_one_chunk(dir.path(), &name, plain.len() as u64, compression, &packed);
        if long {
            assert_stream_only_errors(&path);
        } else {
            let rec = labeler::recording::open(&path).expect("the header is sound");
            let items: Vec<_> = rec.messages(None).expect("stream").collect();
            assert!(items.iter().all(|m| m.is_ok()), "{name}: {items:?}");
        }
    }
}

/// `fuzz mcap`: an attachment record whose body ends inside the CRC after a header that
/// parses made mcap 0.26 slice `body[header..len - 4]` backwards (a panic), at the top level
/// and inside a chunk. The stream now ends before it with an error.
#[test]
fn mcap_attachment_shorter_than_its_crc_is_an_error() {
    let rec = mcap_record;
    // Times, an empty name, media type "ros2", data length 0, then 3 of the CRC's 4 bytes.
    let mut body = vec![0u8; 16];
    body.extend_from_slice(&0u32.to_le_bytes());
    body.extend_from_slice(&4u32.to_le_bytes());
    body.extend_from_slice(b"ros2");
    body.extend_from_slice(&0u64.to_le_bytes());
    let whole = [&body[..], &[0u8; 4]].concat();
    body.extend_from_slice(&[0u8; 3]);
    let dir = tempfile::tempdir().unwrap();
    let header = [&4u32.to_le_bytes()[..], b"ros2", &1u32.to_le_bytes(), b"t"].concat();
    let magic = b"\x89MCAP0\r\n";
    for (name, attachment, short) in [("top.mcap", &body, true), ("top_whole.mcap", &whole, false)]
    {
        let file = [
            &magic[..],
            &rec(0x01, &header),
            &rec(0x09, attachment),
            &rec(0x0F, &0u32.to_le_bytes()),
            &rec(0x02, &[0u8; 20]),
            &magic[..],
        ]
        .concat();
        let path = dir.path().join(name);
        std::fs::write(&path, file).unwrap();
        let rec = labeler::recording::open(&path).expect("the header is sound");
        let items: Vec<_> = rec.messages(None).expect("stream").collect();
        assert_eq!(items.iter().any(|m| m.is_err()), short, "{name}: {items:?}");
    }
    let records = rec(0x09, &body);
    let path = mcap_of_one_chunk(dir.path(), "chunk.mcap", records.len() as u64, "", &records);
    assert_stream_only_errors(&path);
}

/// `fuzz mcap`: a zstd chunk whose first block decodes to 0xff bytes (a record header
/// declaring u64::MAX bytes), followed by a block of a reserved type, overflowed `9 + len` in
/// mcap 0.26's chunk reader (a panic): mcap's decoder hands out the first block before it
/// meets the damage, which a one-call decode reports as an error without output. The stream
/// now ends before the chunk with an error.
#[test]
fn mcap_damaged_zstd_chunk_decoding_to_an_overflowing_record_is_an_error() {
    // A zstd frame: magic, one segment of 4096 bytes (4-byte content size); an RLE block of
    // 100 × 0xff, then a last block of the reserved type 3.
    let mut frame = vec![0x28, 0xb5, 0x2f, 0xfd, 0xa0];
    frame.extend_from_slice(&4096u32.to_le_bytes());
    let rle = (100u32 << 3) | (1 << 1);
    frame.extend_from_slice(&rle.to_le_bytes()[..3]);
    frame.push(0xff);
    let reserved = (1u32 << 3) | (3 << 1) | 1;
    frame.extend_from_slice(&reserved.to_le_bytes()[..3]);
    frame.push(0);
    assert!(
        zstd::bulk::decompress(&frame, 1 << 20).is_err(),
        "the frame is damaged"
    );
    let dir = tempfile::tempdir().unwrap();
    let path = mcap_of_one_chunk(dir.path(), "damaged.mcap", 4096, "zstd", &frame);
    assert_stream_only_errors(&path);
}
