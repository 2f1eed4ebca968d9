//! LAS 1.4 export (point format 6) of labelled scans in the map CRS, for CloudCompare / PDAL:
//! coordinates = `p_map`, ASPRS classes, GPS time, extra bytes `p_road`, `ground`, `ignore`
//! with their Extra Bytes VLR, and the CRS as an OGC WKT VLR (schemas/dataset.md).

#[cfg(feature = "proj")]
use std::ffi::{CStr, CString};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use las::point::{Classification, Format};
use las::{Builder, GpsTimeType, Point, Transform, Vector, Version, Vlr, Writer};

use super::labelled::{LabelledPoint, LabelledScan};
use super::temp_path;

/// ASPRS classes used: 0 created-never-classified (ignore), 1 unclassified (not ground),
/// 2 ground (not road), 11 road surface.
pub const CLASS_IGNORE: u8 = 0;
pub const CLASS_UNCLASSIFIED: u8 = 1;
pub const CLASS_GROUND: u8 = 2;
pub const CLASS_ROAD_SURFACE: u8 = 11;

/// Extra bytes per point, in order: `p_road` float32, `ground` uint8, `ignore` uint8.
pub const EXTRA_BYTES: u16 = 6;

/// Seconds from the Unix epoch to the GPS epoch (1980-01-06), and GPS − UTC since 2017-01-01.
const GPS_EPOCH_UNIX_S: f64 = 315_964_800.0;
const GPS_LEAP_S: f64 = 18.0;

#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum LasError {
    #[error("{path}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: las: {message}")]
    Las { path: String, message: String },
    #[error("CRS {crs:?}: no WKT for it: {message}")]
    Crs { crs: String, message: String },
    #[error(
        "{path}: scans are in different CRSs: scan {index} has {found:?}, expected {expected:?}"
    )]
    MixedCrs {
        path: String,
        index: u64,
        expected: String,
        found: String,
    },
    #[error("{path}: no scans to write")]
    Empty { path: String },
    #[error("{path}: scan {index} point {point}: coordinate {value} m is not finite")]
    BadCoordinate {
        path: String,
        index: u64,
        point: usize,
        value: f64,
    },
}

/// ASPRS class of a point (see the constants).
pub fn las_class(p: &LabelledPoint) -> u8 {
    if p.ignore {
        CLASS_IGNORE
    } else if p.ground && p.p_road > 0.5 {
        CLASS_ROAD_SURFACE
    } else if p.ground {
        CLASS_GROUND
    } else {
        CLASS_UNCLASSIFIED
    }
}

/// Unix ns → adjusted standard GPS time (GPS seconds − 1e9), the LAS 1.4 convention.
pub fn adjusted_gps_time_s(unix_ns: i64) -> f64 {
    unix_ns as f64 * 1e-9 - GPS_EPOCH_UNIX_S + GPS_LEAP_S - 1e9
}

/// One 192-byte Extra Bytes descriptor (LAS 1.4 R15 Table 24) with min and max set.
fn extra_bytes_descriptor(
    data_type: u8,
    name: &str,
    min: f64,
    max: f64,
    description: &str,
) -> [u8; 192] {
    let mut d = [0u8; 192];
    d[2] = data_type;
    d[3] = 0b0000_0110; // options: min and max are set
    let n = name.as_bytes();
    d[4..4 + n.len().min(32)].copy_from_slice(&n[..n.len().min(32)]);
    // min / max are "anytype" of the data type: integers for integer types, doubles for floats.
    let put = |d: &mut [u8; 192], at: usize, v: f64| {
        if data_type == 9 || data_type == 10 {
            d[at..at + 8].copy_from_slice(&v.to_le_bytes());
        } else {
            d[at..at + 8].copy_from_slice(&(v as u64).to_le_bytes());
        }
    };
    put(&mut d, 64, min);
    put(&mut d, 88, max);
    let t = description.as_bytes();
    d[160..160 + t.len().min(32)].copy_from_slice(&t[..t.len().min(32)]);
    d
}

/// The Extra Bytes VLR (user id LASF_Spec, record id 4) of [`EXTRA_BYTES`].
pub fn extra_bytes_vlr() -> Vlr {
    let mut data = Vec::with_capacity(3 * 192);
    data.extend_from_slice(&extra_bytes_descriptor(
        9,
        "p_road",
        0.0,
        1.0,
        "P(road), soft label",
    ));
    data.extend_from_slice(&extra_bytes_descriptor(
        1,
        "ground",
        0.0,
        1.0,
        "1 = ground point",
    ));
    data.extend_from_slice(&extra_bytes_descriptor(
        1,
        "ignore",
        0.0,
        1.0,
        "1 = do-not-care point",
    ));
    Vlr {
        user_id: "LASF_Spec".to_string(),
        record_id: 4,
        description: "labeler extra bytes".to_string(),
        data,
    }
}

/// OGC WKT 1 (GDAL flavour, what LAS 1.4 readers expect) of a CRS definition.
///
/// Default build: without PROJ, by [`crate::geo::builtin_wkt1`] (the EPSG table's WKT for
/// `EPSG:code`, built from the parameters for the PROJ strings the built-in projections read).
#[cfg(not(feature = "proj"))]
pub fn crs_wkt1(crs: &str) -> Result<String, LasError> {
    crate::geo::builtin_wkt1(crs).map_err(|e| LasError::Crs {
        crs: crs.to_string(),
        message: match e {
            crate::geo::GeoError::UnknownCrs { message, .. } => message,
            other => other.to_string(),
        },
    })
}

/// OGC WKT 1 (GDAL flavour, what LAS 1.4 readers expect) of a CRS definition, from PROJ.
/// The `proj` crate 0.27 does not expose `proj_as_wkt`, so this calls PROJ through proj-sys.
#[cfg(feature = "proj")]
pub fn crs_wkt1(crs: &str) -> Result<String, LasError> {
    let err = |message: String| LasError::Crs {
        crs: crs.to_string(),
        message,
    };
    let def = CString::new(crs).map_err(|e| err(e.to_string()))?;
    // SAFETY: a private context is created and destroyed here; every pointer is checked for
    // null before use, the WKT string is copied before the object that owns it is destroyed.
    unsafe {
        let ctx = proj_sys::proj_context_create();
        if ctx.is_null() {
            return Err(err("proj_context_create failed".into()));
        }
        // Failures are returned, not logged to stderr by PROJ.
        proj_sys::proj_log_level(ctx, proj_sys::PJ_LOG_LEVEL_PJ_LOG_NONE);
        let pj = proj_sys::proj_create(ctx, def.as_ptr());
        let result = if pj.is_null() {
            let m = proj_sys::proj_context_errno_string(ctx, proj_sys::proj_context_errno(ctx));
            Err(err(if m.is_null() {
                "proj_create failed".into()
            } else {
                CStr::from_ptr(m).to_string_lossy().into_owned()
            }))
        } else {
            let w = proj_sys::proj_as_wkt(
                ctx,
                pj,
                proj_sys::PJ_WKT_TYPE_PJ_WKT1_GDAL,
                std::ptr::null(),
            );
            let r = if w.is_null() {
                Err(err("not a CRS (proj_as_wkt returned nothing)".into()))
            } else {
                Ok(CStr::from_ptr(w).to_string_lossy().into_owned())
            };
            proj_sys::proj_destroy(pj);
            r
        };
        proj_sys::proj_context_destroy(ctx);
        result
    }
}

/// Summary of a LAS export.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LasSummary {
    pub points: u64,
    /// Coordinate offsets (east, north, up), metres; scale is 0.001 m on every axis.
    pub offset_m: [f64; 3],
}

/// Coordinate resolution, metres.
pub const LAS_SCALE_M: f64 = 0.001;

/// Write `scans` (one or several, same CRS) to the LAS 1.4 file `path`, atomically. Points
/// keep their scan order; `point_source_id` = scan index mod 65536, `user_data` = ring.
pub fn write_las(path: &Path, scans: &[&LabelledScan]) -> Result<LasSummary, LasError> {
    write_las_with(path, scans, super::Durability::Fsync)
}

/// [`write_las`] with the given durability.
pub fn write_las_with(
    path: &Path,
    scans: &[&LabelledScan],
    durability: super::Durability,
) -> Result<LasSummary, LasError> {
    let shown = path.display().to_string();
    let first = scans.first().ok_or_else(|| LasError::Empty {
        path: shown.clone(),
    })?;
    for s in scans {
        if s.crs != first.crs {
            return Err(LasError::MixedCrs {
                path: shown,
                index: s.scan_index,
                expected: first.crs.clone(),
                found: s.crs.clone(),
            });
        }
        for (i, p) in s.points.iter().enumerate() {
            if let Some(&v) = p.p_map.iter().find(|v| !v.is_finite()) {
                return Err(LasError::BadCoordinate {
                    path: shown,
                    index: s.scan_index,
                    point: i,
                    value: v,
                });
            }
        }
    }
    // Offsets: the minimum, floored to 100 m, keeps every coordinate a small positive integer.
    let mut lo = [f64::INFINITY; 3];
    for p in scans.iter().flat_map(|s| s.points.iter()) {
        for (l, v) in lo.iter_mut().zip(p.p_map) {
            *l = l.min(v);
        }
    }
    let offset_m = lo.map(|v| {
        if v.is_finite() {
            (v / 100.0).floor() * 100.0
        } else {
            0.0
        }
    });
    let wkt = crs_wkt1(&first.crs)?;

    let lase = |e: las::Error| LasError::Las {
        path: shown.clone(),
        message: e.to_string(),
    };
    let mut b = Builder::from(Version::new(1, 4));
    b.point_format = Format::new(6).map_err(lase)?;
    b.point_format.extra_bytes = EXTRA_BYTES;
    b.gps_time_type = GpsTimeType::Standard;
    b.system_identifier = "labeler".to_string();
    b.generating_software = format!("labeler {}", env!("CARGO_PKG_VERSION"));
    let t = |offset| Transform {
        scale: LAS_SCALE_M,
        offset,
    };
    b.transforms = Vector {
        x: t(offset_m[0]),
        y: t(offset_m[1]),
        z: t(offset_m[2]),
    };
    b.vlrs.push(extra_bytes_vlr());
    let mut header = b.into_header().map_err(lase)?;
    header.set_wkt_crs(wkt.into_bytes()).map_err(lase)?;

    let tmp = temp_path(path);
    let result = (|| {
        let io = |source| LasError::Io {
            path: tmp.display().to_string(),
            source,
        };
        if let Some(parent) = tmp.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(io)?;
        }
        let file = File::create(&tmp).map_err(io)?;
        let mut w = Writer::new(BufWriter::with_capacity(1 << 20, file), header).map_err(lase)?;
        let mut points = 0u64;
        for s in scans {
            for p in &s.points {
                let mut extra = Vec::with_capacity(EXTRA_BYTES as usize);
                extra.extend_from_slice(&p.p_road.to_le_bytes());
                extra.push(p.ground as u8);
                extra.push(p.ignore as u8);
                let stamp_ns = s.stamp_ns as f64 + p.time_offset_s as f64 * 1e9;
                let point = Point {
                    x: p.p_map[0],
                    y: p.p_map[1],
                    z: p.p_map[2],
                    // 8-bit reflectivity spread over LAS's 16 bits (255 → 65535).
                    intensity: p.intensity as u16 * 257,
                    return_number: 1,
                    number_of_returns: 1,
                    classification: Classification::new(las_class(p)).map_err(lase)?,
                    user_data: p.ring,
                    point_source_id: (s.scan_index % 65536) as u16,
                    gps_time: Some(adjusted_gps_time_s(stamp_ns.round() as i64)),
                    extra_bytes: extra,
                    ..Default::default()
                };
                w.write_point(point).map_err(lase)?;
                points += 1;
            }
        }
        let mut buf = w.into_inner().map_err(lase)?;
        buf.flush().map_err(io)?;
        let file = buf.into_inner().map_err(|e| io(e.into_error()))?;
        super::sync_file(&file, durability).map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)?;
        Ok(LasSummary { points, offset_m })
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}
