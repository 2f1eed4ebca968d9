//! Writer round-trips: every dataset file is read back with an independent reader (arrow-rs,
//! the las crate, the png decoder, hand parsing of the byte layouts) and compared to the input.

use std::fs;

use arrow_array::{
    Array, FixedSizeListArray, Float32Array, Float64Array, Int64Array, StringArray, UInt64Array,
};
use arrow_schema::DataType;
use labeler::dataset::kitti::{self, write_kitti};
use labeler::dataset::labelled::testing::example_scan;
use labeler::dataset::labelled::{LabelledPoint, LabelledScan, LABELLED_CHANNELS};
use labeler::dataset::las::{self as dlas, write_las};
use labeler::dataset::npy::{read_npy_f32, write_f32, NpyError};
use labeler::dataset::parquet::{DatasetWriter, ParquetWriteError};
use labeler::dataset::preview::{
    render_preview, viridis, write_preview, PreviewOptions, LABEL_W, LEGEND_W, SIDE_RGB,
};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::basic::{Compression, Encoding};

const ROWS: usize = 16;
const COLS: usize = 360;

fn channels() -> Vec<String> {
    LABELLED_CHANNELS.iter().map(|s| s.to_string()).collect()
}

#[test]
fn parquet_round_trip_every_column_and_layout() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("dataset.parquet");
    let scans: Vec<LabelledScan> = (0..19).map(|i| example_scan(ROWS, COLS, i)).collect();
    let mut w = DatasetWriter::create(&path, ROWS, COLS, &channels()).unwrap();
    for s in &scans {
        w.write(s).unwrap();
    }
    assert!(!path.exists(), "final name must appear only at finish");
    assert_eq!(w.finish().unwrap(), 19);
    let leftovers = fs::read_dir(dir.path()).unwrap().count();
    assert_eq!(leftovers, 1, "temporary file left behind");

    let builder = ParquetRecordBatchReaderBuilder::try_new(fs::File::open(&path).unwrap()).unwrap();
    let meta = builder.metadata().clone();
    // 19 scans at 8 per row group.
    assert_eq!(meta.num_row_groups(), 3);
    assert_eq!(meta.file_metadata().num_rows(), 19);
    let kv = meta.file_metadata().key_value_metadata().unwrap();
    let get = |k: &str| kv.iter().find(|e| e.key == k).and_then(|e| e.value.clone());
    assert_eq!(get("labeler.rows").as_deref(), Some("16"));
    assert_eq!(get("labeler.cols").as_deref(), Some("360"));
    for rg in meta.row_groups() {
        for col in rg.columns() {
            assert!(
                matches!(col.compression(), Compression::ZSTD(_)),
                "{:?}",
                col.column_path()
            );
            let top = col.column_path().parts()[0].as_str();
            let bss = col.encodings().any(|e| e == Encoding::BYTE_STREAM_SPLIT);
            let want = ["x_m", "y_m", "z_m", "intensity", "range_m"].contains(&top);
            assert_eq!(bss, want, "{top} encodings");
            let dict = col
                .encodings()
                .any(|e| matches!(e, Encoding::RLE_DICTIONARY | Encoding::PLAIN_DICTIONARY));
            let is_float = matches!(
                col.column_type(),
                parquet::basic::Type::FLOAT | parquet::basic::Type::DOUBLE
            );
            assert!(!(is_float && dict), "{top}: no dictionary on floats");
        }
    }
    let schema = builder.schema().clone();
    let names: Vec<&str> = schema.fields().iter().map(|f| f.name().as_str()).collect();
    let mut want = vec![
        "name",
        "recording",
        "scan_index",
        "stamp_ns",
        "east_m",
        "north_m",
        "up_m",
        "yaw_rad",
        "crs",
        "sigma_n_m",
        "sigma_e_m",
        "sigma_b_m",
        "split",
    ];
    want.extend(LABELLED_CHANNELS);
    assert_eq!(names, want);
    match schema.field_with_name("p_road").unwrap().data_type() {
        DataType::FixedSizeList(item, n) => {
            assert_eq!(*n as usize, ROWS * COLS);
            assert_eq!(item.data_type(), &DataType::Float32);
        }
        t => panic!("p_road is {t:?}"),
    }

    let mut row = 0usize;
    for batch in builder.build().unwrap() {
        let b = batch.unwrap();
        let col = |n: &str| b.column_by_name(n).unwrap().clone();
        let strs = |n: &str| {
            col(n)
                .as_any()
                .downcast_ref::<StringArray>()
                .unwrap()
                .clone()
        };
        let f64s = |n: &str| {
            col(n)
                .as_any()
                .downcast_ref::<Float64Array>()
                .unwrap()
                .clone()
        };
        for i in 0..b.num_rows() {
            let s = &scans[row];
            assert_eq!(strs("name").value(i), s.name);
            assert_eq!(strs("recording").value(i), s.recording);
            assert_eq!(strs("crs").value(i), s.crs);
            assert_eq!(strs("split").value(i), s.split);
            let idx = col("scan_index");
            assert_eq!(
                idx.as_any().downcast_ref::<UInt64Array>().unwrap().value(i),
                s.scan_index
            );
            let st = col("stamp_ns");
            assert_eq!(
                st.as_any().downcast_ref::<Int64Array>().unwrap().value(i),
                s.stamp_ns
            );
            for (n, v) in [
                ("east_m", s.east_m),
                ("north_m", s.north_m),
                ("up_m", s.up_m),
                ("yaw_rad", s.yaw_rad),
                ("sigma_n_m", s.sigma_n_m),
                ("sigma_e_m", s.sigma_e_m),
                ("sigma_b_m", s.sigma_b_m),
            ] {
                assert_eq!(f64s(n).value(i).to_bits(), v.to_bits(), "{n}");
            }
            let nc = LABELLED_CHANNELS.len();
            for (ch, name) in LABELLED_CHANNELS.iter().enumerate() {
                let list = col(name);
                let list = list.as_any().downcast_ref::<FixedSizeListArray>().unwrap();
                let plane = list.value(i);
                let plane = plane.as_any().downcast_ref::<Float32Array>().unwrap();
                assert_eq!(plane.len(), ROWS * COLS);
                for cell in 0..ROWS * COLS {
                    let want = s.image[cell * nc + ch];
                    assert_eq!(
                        plane.value(cell).to_bits(),
                        want.to_bits(),
                        "{name} cell {cell}"
                    );
                }
            }
            row += 1;
        }
    }
    assert_eq!(row, 19);
}

#[test]
fn parquet_rejects_a_mismatched_scan_and_keeps_the_previous_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("dataset.parquet");
    fs::write(&path, b"previous dataset").unwrap();
    let mut w = DatasetWriter::create(&path, ROWS, COLS, &channels()).unwrap();
    w.write(&example_scan(ROWS, COLS, 0)).unwrap();
    let wrong = example_scan(ROWS, COLS / 2, 1);
    let err = w.write(&wrong).unwrap_err();
    assert!(
        matches!(err, ParquetWriteError::Shape { index: 1, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("expected 16 × 360"), "{err}");
    let mut short = example_scan(ROWS, COLS, 2);
    short.image.pop();
    let err = w.write(&short).unwrap_err();
    assert!(
        err.to_string()
            .contains("expected rows 16 × cols 360 × channels 12"),
        "{err}"
    );
    drop(w); // interrupted run
    assert_eq!(fs::read(&path).unwrap(), b"previous dataset");
    assert_eq!(
        fs::read_dir(dir.path()).unwrap().count(),
        1,
        "temporary file left behind"
    );
}

/// A .npy file built by hand per the NumPy format 1.0 spec.
fn npy_bytes(descr: &str, fortran: bool, shape: &str, data: &[u8]) -> Vec<u8> {
    let mut header = format!(
        "{{'descr': '{descr}', 'fortran_order': {}, 'shape': {shape}, }}",
        if fortran { "True" } else { "False" }
    );
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    out.extend_from_slice(data);
    out
}

#[test]
fn npy_reads_back_writer_output_and_hand_built_files() {
    let dir = tempfile::tempdir().unwrap();
    let s = example_scan(4, 10, 3);
    let p = dir.path().join("scan.npy");
    write_f32(&p, &[4, 10, 12], &s.image).unwrap();
    let (shape, values) = read_npy_f32(&p).unwrap();
    assert_eq!(shape, vec![4, 10, 12]);
    assert_eq!(values, s.image);

    // Fortran order: A[i][j] = 10 i + j stored column by column comes back row-major.
    let a: Vec<u8> = [0f32, 10., 1., 11., 2., 12.]
        .iter()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let p = dir.path().join("f.npy");
    fs::write(&p, npy_bytes("<f4", true, "(2, 3)", &a)).unwrap();
    let (shape, values) = read_npy_f32(&p).unwrap();
    assert_eq!(shape, vec![2, 3]);
    assert_eq!(values, vec![0., 1., 2., 10., 11., 12.]);

    let p = dir.path().join("d.npy");
    fs::write(&p, npy_bytes("<f8", false, "(1,)", &1f64.to_le_bytes())).unwrap();
    let err = read_npy_f32(&p).unwrap_err();
    assert!(matches!(err, NpyError::Format { .. }), "{err}");
    assert!(err.to_string().contains("d.npy"), "{err}");
}

fn point(ground: bool, p_road: f32, ignore: bool) -> LabelledPoint {
    LabelledPoint {
        x_m: 1.5,
        y_m: -2.25,
        z_m: -1.75,
        intensity: 51,
        ring: 3,
        time_offset_s: 0.01,
        p_road,
        ground,
        ignore,
        p_map: [651_001.5, 6_861_002.25, 33.25],
    }
}

#[test]
fn kitti_label_mapping_follows_semantic_kitti_ids() {
    // (ground, p_road, ignore) → SemanticKITTI id (semantic-kitti.yaml).
    for (g, p, i, want) in [
        (true, 0.9, false, 40),  // road
        (true, 0.51, false, 40), // road
        (true, 0.5, false, 49),  // other-ground: P(road) must exceed 0.5
        (true, 0.1, false, 49),  // other-ground
        (false, 0.0, false, 99), // other-object
        (false, 0.7, false, 99), // not ground is never road
        (true, 0.9, true, 0),    // unlabeled
        (false, 0.0, true, 0),   // unlabeled
    ] {
        assert_eq!(
            kitti::semantic_kitti_label(&point(g, p, i)),
            want,
            "{g} {p} {i}"
        );
    }
}

fn f32s(bytes: &[u8]) -> Vec<f32> {
    bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

#[test]
fn kitti_files_read_back_with_numpy_layout() {
    let dir = tempfile::tempdir().unwrap();
    let s = example_scan(ROWS, COLS, 5);
    let files = write_kitti(dir.path(), &s).unwrap();
    assert_eq!(
        files.velodyne,
        dir.path().join("velodyne").join(format!("{}.bin", s.name))
    );
    assert_eq!(
        files.labels,
        dir.path().join("labels").join(format!("{}.label", s.name))
    );
    assert_eq!(
        files.probs,
        dir.path().join("probs").join(format!("{}.bin", s.name))
    );
    let n = s.points.len();
    assert!(n > 4000);
    // np.fromfile(f, '<f4').reshape(-1, 4): x, y, z, remission per point, no header.
    let vel = fs::read(&files.velodyne).unwrap();
    assert_eq!(vel.len(), 16 * n);
    let v = f32s(&vel);
    let lab = fs::read(&files.labels).unwrap();
    assert_eq!(lab.len(), 4 * n);
    let probs = f32s(&fs::read(&files.probs).unwrap());
    assert_eq!(probs.len(), n);
    let (mut road, mut other_ground, mut unlabeled) = (0, 0, 0);
    for (i, p) in s.points.iter().enumerate() {
        assert_eq!(
            &v[4 * i..4 * i + 4],
            &[p.x_m, p.y_m, p.z_m, p.intensity as f32 / 255.0]
        );
        let l = u32::from_le_bytes(lab[4 * i..4 * i + 4].try_into().unwrap());
        assert_eq!(l >> 16, 0, "instance id");
        assert_eq!(l, kitti::semantic_kitti_label(p));
        match l {
            40 => road += 1,
            49 => other_ground += 1,
            0 => unlabeled += 1,
            _ => {}
        }
        assert_eq!(probs[i], p.p_road);
    }
    assert!(
        road > 100 && other_ground > 100 && unlabeled > 10,
        "{road} {other_ground} {unlabeled}"
    );

    let mut bad = s.clone();
    bad.name = "../escape".into();
    assert!(matches!(
        write_kitti(dir.path(), &bad),
        Err(kitti::KittiError::BadName { .. })
    ));
}

/// (name, byte offset, data type) of each extra dimension, parsed from the 192-byte
/// descriptors of the LASF_Spec / 4 VLR (LAS 1.4 R15 Table 24).
fn extra_dims(header: &las::Header) -> Vec<(String, usize, u8)> {
    let vlr = header
        .vlrs()
        .iter()
        .find(|v| v.user_id == "LASF_Spec" && v.record_id == 4)
        .expect("Extra Bytes VLR");
    assert_eq!(vlr.data.len() % 192, 0);
    let mut at = 0;
    vlr.data
        .chunks_exact(192)
        .map(|d| {
            let name: String = d[4..36]
                .iter()
                .take_while(|&&b| b != 0)
                .map(|&b| b as char)
                .collect();
            let size = match d[2] {
                1 | 2 => 1,
                9 => 4,
                t => panic!("unexpected data type {t}"),
            };
            let dim = (name, at, d[2]);
            at += size;
            dim
        })
        .collect()
}

#[test]
fn las_round_trip_coordinates_classes_time_and_extra_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("scans.las");
    let a = example_scan(ROWS, COLS, 0);
    let b = example_scan(ROWS, COLS, 7);
    let summary = write_las(&path, &[&a, &b]).unwrap();
    let n = a.points.len() + b.points.len();
    assert_eq!(summary.points as usize, n);
    assert_eq!(
        fs::read_dir(dir.path()).unwrap().count(),
        1,
        "temporary file left behind"
    );

    let mut reader = las::Reader::from_path(&path).unwrap();
    let header = reader.header().clone();
    assert_eq!(header.version(), las::Version::new(1, 4));
    assert_eq!(header.point_format().to_u8().unwrap(), 6);
    assert_eq!(header.point_format().extra_bytes, 6);
    assert_eq!(header.number_of_points() as usize, n);
    assert!(header.gps_time_type().is_standard());
    assert!(header.has_wkt_crs());
    let wkt = String::from_utf8_lossy(header.get_wkt_crs_bytes().unwrap()).into_owned();
    assert!(wkt.starts_with("PROJCS[\"RGF93"), "{wkt}");
    assert!(wkt.contains("AUTHORITY[\"EPSG\",\"2154\"]"), "{wkt}");
    for t in [
        header.transforms().x,
        header.transforms().y,
        header.transforms().z,
    ] {
        assert_eq!(t.scale, 0.001);
    }
    // Offsets near the data: within 100 m below the minimum coordinate.
    assert!((651_000.0 - 100.0..=651_000.0).contains(&header.transforms().x.offset));
    let dims = extra_dims(&header);
    let names: Vec<&str> = dims.iter().map(|d| d.0.as_str()).collect();
    assert_eq!(names, ["p_road", "ground", "ignore"]);
    assert_eq!((dims[0].2, dims[1].2, dims[2].2), (9, 1, 1)); // float, uchar, uchar

    let data = reader.read_all().unwrap();
    let pts: Vec<las::Point> = data.points().map(|p| p.unwrap()).collect();
    assert_eq!(pts.len(), n);
    let mut classes = [0usize; 12];
    for (q, (s, p)) in pts.iter().zip(
        a.points
            .iter()
            .map(|p| (&a, p))
            .chain(b.points.iter().map(|p| (&b, p))),
    ) {
        for (got, want) in [(q.x, p.p_map[0]), (q.y, p.p_map[1]), (q.z, p.p_map[2])] {
            assert!((got - want).abs() <= 0.0005 + 1e-9, "{got} vs {want}");
        }
        assert_eq!(q.intensity, p.intensity as u16 * 257);
        assert_eq!(q.user_data, p.ring);
        assert_eq!(q.point_source_id as u64, s.scan_index);
        let class = u8::from(q.classification);
        let want = match (p.ignore, p.ground, p.p_road > 0.5) {
            (true, _, _) => 0,
            (false, true, true) => 11,
            (false, true, false) => 2,
            (false, false, _) => 1,
        };
        assert_eq!(class, want);
        classes[class as usize] += 1;
        // 2024-01-01T00:00:00Z is GPS second 1388102418 (18 leap seconds), minus 1e9.
        let t_unix_s =
            (s.stamp_ns - 1_704_067_200_000_000_000) as f64 * 1e-9 + p.time_offset_s as f64;
        let want_gps = 388_102_418.0 + t_unix_s;
        assert!(
            (q.gps_time.unwrap() - want_gps).abs() < 1e-6,
            "{:?} vs {want_gps}",
            q.gps_time
        );
        let e = &q.extra_bytes;
        let at = dims[0].1;
        assert_eq!(
            f32::from_le_bytes(e[at..at + 4].try_into().unwrap()),
            p.p_road
        );
        assert_eq!(e[dims[1].1], p.ground as u8);
        assert_eq!(e[dims[2].1], p.ignore as u8);
    }
    assert!(
        classes[11] > 100 && classes[2] > 100 && classes[1] > 100 && classes[0] > 10,
        "{classes:?}"
    );
}

#[test]
fn las_refuses_mixed_crs_and_names_local_projection() {
    let dir = tempfile::tempdir().unwrap();
    let a = example_scan(2, 8, 0);
    let mut b = example_scan(2, 8, 1);
    b.crs = "EPSG:32631".into();
    let path = dir.path().join("x.las");
    let err = write_las(&path, &[&a, &b]).unwrap_err();
    assert!(
        matches!(err, dlas::LasError::MixedCrs { index: 1, .. }),
        "{err}"
    );
    assert!(!path.exists());
    let wkt = dlas::crs_wkt1(&labeler::geo::local_tmerc(48.7, 2.2)).unwrap();
    assert!(
        wkt.contains("Transverse_Mercator") && wkt.contains("48.7"),
        "{wkt}"
    );
    let wkt = dlas::crs_wkt1("EPSG:32631").unwrap();
    assert!(wkt.contains("UTM zone 31N"), "{wkt}");
    assert!(dlas::crs_wkt1("not a crs").is_err());
}

/// 2 × 3 scan with hand-set cells: (0,0) empty; (0,1) road; (0,2) ignored ground;
/// (1,0) off-road ground P 0.5; (1,1) non-ground at 40 m; (1,2) non-ground beyond the range scale.
fn tiny_scan() -> LabelledScan {
    let nc = LABELLED_CHANNELS.len();
    let mut image = vec![0f32; 2 * 3 * nc];
    let mut set = |r: usize, c: usize, range: f32, intensity: f32, p: f32, g: f32, ign: f32| {
        let cell = &mut image[(r * 3 + c) * nc..][..nc];
        cell[3] = intensity;
        cell[4] = range;
        cell[7] = 1.0;
        cell[9] = p;
        cell[10] = g;
        cell[11] = ign;
    };
    set(0, 1, 8.0, 255.0, 1.0, 1.0, 0.0);
    set(0, 2, 20.0, 0.0, 0.9, 1.0, 1.0);
    set(1, 0, 10.0, 102.0, 0.5, 1.0, 0.0);
    set(1, 1, 40.0, 51.0, 0.0, 0.0, 0.0);
    set(1, 2, 200.0, 10.0, 0.0, 0.0, 0.0);
    let mut s = example_scan(2, 3, 0);
    s.image = image;
    s
}

#[test]
fn preview_png_decodes_to_the_panels() {
    assert_eq!(viridis(0.0), [68, 1, 84]);
    assert_eq!(viridis(0.5), [33, 145, 140]);
    assert_eq!(viridis(1.0), [253, 231, 37]);
    assert_eq!(viridis(2.0), [253, 231, 37]);

    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("tiny.png");
    let s = tiny_scan();
    let opt = PreviewOptions {
        row_scale: 2,
        max_range_m: 80.0,
    };
    let w = (LABEL_W + 3 + LEGEND_W) as u32;
    assert_eq!(write_preview(&path, &s, opt).unwrap(), (w, 20));
    let img =
        image::load_from_memory_with_format(&fs::read(&path).unwrap(), image::ImageFormat::Png)
            .unwrap()
            .to_rgb8();
    assert_eq!(img.dimensions(), (w, 5 * 2 * 2));
    assert_eq!(img, render_preview(&s, opt).unwrap());
    // Panel k, image row r occupies pixel rows 4k + 2r and 4k + 2r + 1, column c pixel
    // column LABEL_W + c (right of the channel names).
    let px = |k: u32, r: u32, c: u32| {
        let c = c + LABEL_W as u32;
        let a = img.get_pixel(c, 4 * k + 2 * r).0;
        assert_eq!(a, img.get_pixel(c, 4 * k + 2 * r + 1).0, "row stretch");
        a
    };
    let g = |v: u8| [v, v, v];
    // range: 40 m / 80 m → 128 (127.5 rounded), 200 m saturates, empty black.
    assert_eq!(px(0, 1, 1), g(128));
    assert_eq!(px(0, 1, 2), g(255));
    assert_eq!(px(0, 0, 0), g(0));
    assert_eq!(px(0, 0, 1), g(26)); // 8 / 80 · 255 = 25.5
                                    // intensity: 102 / 255 → 102.
    assert_eq!(px(1, 1, 0), g(102));
    assert_eq!(px(1, 0, 1), g(255));
    // p_road: viridis, ignored magenta, empty black.
    assert_eq!(px(2, 0, 1), [253, 231, 37]);
    assert_eq!(px(2, 1, 0), [33, 145, 140]);
    assert_eq!(px(2, 1, 1), [68, 1, 84]);
    assert_eq!(px(2, 0, 2), [255, 0, 255]);
    assert_eq!(px(2, 0, 0), [0, 0, 0]);
    // ground flag white, ignore flag magenta.
    assert_eq!(px(3, 0, 1), g(255));
    assert_eq!(px(3, 1, 1), g(0));
    assert_eq!(px(4, 0, 2), [255, 0, 255]);
    assert_eq!(px(4, 0, 1), [0, 0, 0]);

    let mut no_road = s.clone();
    no_road.channels[9] = "label".into();
    assert!(render_preview(&no_road, opt).is_err());
}

/// The channel names are written beside their panels and each panel has its colour bar: on a
/// full-size scan the name column holds light (text) pixels in every panel's band, and the
/// legend column holds the viridis ends (P(road) bar) and the grey ramp's ends (range bar).
#[test]
fn preview_names_its_channels_and_draws_their_colour_bars() {
    let s = example_scan(32, 1800, 1);
    let opt = PreviewOptions::default();
    let img = render_preview(&s, opt).unwrap();
    let panel_h = 32 * opt.row_scale;
    assert_eq!(
        img.dimensions(),
        ((LABEL_W + 1800 + LEGEND_W) as u32, 5 * panel_h)
    );
    let light = |x0: u32, x1: u32, y0: u32, y1: u32| {
        (x0..x1)
            .flat_map(|x| (y0..y1).map(move |y| (x, y)))
            .filter(|&(x, y)| img.get_pixel(x, y).0.iter().all(|&v| v > 150))
            .count()
    };
    let has = |x0: u32, x1: u32, y0: u32, y1: u32, rgb: [u8; 3]| {
        (x0..x1).any(|x| (y0..y1).any(|y| img.get_pixel(x, y).0 == rgb))
    };
    for k in 0..5 {
        let (y0, y1) = (k * panel_h, (k + 1) * panel_h);
        let text = light(0, LABEL_W as u32, y0, y1);
        assert!(
            text >= 15,
            "panel {k}: {text} text pixels in the name column"
        );
        // The name column's background is the side colour, not the panels' black.
        assert_eq!(img.get_pixel(LABEL_W as u32 - 1, y1 - 1).0, SIDE_RGB);
    }
    let lx = (LABEL_W + 1800) as u32;
    let band = |k: u32| (k * panel_h, (k + 1) * panel_h);
    let (a, b) = band(2);
    assert!(
        has(lx, lx + LEGEND_W as u32, a, b, viridis(0.0)),
        "P(road) bar from 0"
    );
    assert!(
        has(lx, lx + LEGEND_W as u32, a, b, viridis(1.0)),
        "P(road) bar to 1"
    );
    let (a, b) = band(0);
    assert!(
        has(lx, lx + LEGEND_W as u32, a, b, [0, 0, 0]),
        "range bar from black"
    );
    assert!(
        has(lx, lx + LEGEND_W as u32, a, b, [255; 3]),
        "range bar to white"
    );
    for k in 0..5 {
        let (a, b) = band(k);
        assert!(
            light(lx, lx + LEGEND_W as u32, a, b) >= 10,
            "legend of panel {k}"
        );
    }
}

#[test]
fn parquet_full_size_scan_is_smaller_than_raw() {
    let dir = tempfile::tempdir().unwrap();
    let s = example_scan(32, 1800, 1);
    let path = dir.path().join("dataset.parquet");
    let mut w = DatasetWriter::create(&path, 32, 1800, &channels()).unwrap();
    w.write(&s).unwrap();
    w.finish().unwrap();
    let size = fs::metadata(&path).unwrap().len();
    let raw = (s.image.len() * 4) as u64;
    eprintln!("one 32×1800×12 scan: {size} bytes parquet vs {raw} raw");
    assert!(
        size < raw / 2,
        "zstd + byte-stream-split should at least halve the image: {size}"
    );
}

/// Writes one small dataset of every format; with LABELER_WRITERS_OUT=DIR it is kept in DIR for
/// checks with external readers (pyarrow, polars, numpy, laspy: see the notes).
#[test]
fn every_writer_into_one_dataset_folder() {
    let tmp = tempfile::tempdir().unwrap();
    let out = std::env::var_os("LABELER_WRITERS_OUT")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| tmp.path().to_path_buf());
    fs::create_dir_all(out.join("scans")).unwrap();
    fs::create_dir_all(out.join("previews")).unwrap();
    fs::create_dir_all(out.join("las")).unwrap();
    let scans: Vec<LabelledScan> = (0..3).map(|i| example_scan(32, 1800, i)).collect();
    let mut w = DatasetWriter::create(&out.join("dataset.parquet"), 32, 1800, &channels()).unwrap();
    for s in &scans {
        w.write(s).unwrap();
        write_f32(
            &out.join("scans").join(format!("{}.npy", s.name)),
            &[32, 1800, 12],
            &s.image,
        )
        .unwrap();
        write_kitti(&out.join("kitti"), s).unwrap();
        write_preview(
            &out.join("previews").join(format!("{}.png", s.name)),
            s,
            PreviewOptions::default(),
        )
        .unwrap();
    }
    w.finish().unwrap();
    let refs: Vec<&LabelledScan> = scans.iter().collect();
    write_las(&out.join("las").join("dataset.las"), &refs).unwrap();
    for sub in [
        "scans",
        "previews",
        "kitti/velodyne",
        "kitti/labels",
        "kitti/probs",
    ] {
        assert_eq!(fs::read_dir(out.join(sub)).unwrap().count(), 3, "{sub}");
    }
    let (shape, values) =
        read_npy_f32(&out.join("scans").join(format!("{}.npy", scans[2].name))).unwrap();
    assert_eq!(shape, vec![32, 1800, 12]);
    assert_eq!(values, scans[2].image);
}
