//! Geodesy: one metric CRS for map and GNSS coordinates, through PROJ.
//!
//! A [`Projector`] turns WGS84 latitude/longitude (degrees) into easting/northing (metres) of
//! one projected CRS and back. The CRS is given as
//! - any PROJ string or `AUTHORITY:CODE` (`"EPSG:2154"`),
//! - `"utm"`: the UTM zone (WGS84, EPSG:326zz / 327zz) holding the centre of the map extent,
//! - `"local"`: a transverse Mercator with scale 1 centred on the map extent (or on an explicit
//!   origin with [`Projector::local`]); near the origin E/N are metres east/north of it.
//!
//! [`Projector::crs`] is the resolved definition (never `"utm"`/`"local"`), to be written into
//! every output so that a later run can reproduce the same frame.

/// Errors of the geodesy stage.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum GeoError {
    #[error("unknown or unusable CRS {spec:?}: {message}")]
    UnknownCrs { spec: String, message: String },
    #[error("CRS {spec:?} needs the map extent to pick its {what}, but none was given")]
    NeedsExtent { spec: String, what: &'static str },
    #[error("latitude {lat_deg} / longitude {lon_deg} out of range (|lat| <= 90, |lon| <= 180)")]
    OutOfRange { lat_deg: f64, lon_deg: f64 },
    #[error("projecting lat {lat_deg}, lon {lon_deg} to {crs}: {message}")]
    Forward {
        lat_deg: f64,
        lon_deg: f64,
        crs: String,
        message: String,
    },
    #[error("projecting E {east_m}, N {north_m} from {crs} to lat/lon: {message}")]
    Inverse {
        east_m: f64,
        north_m: f64,
        crs: String,
        message: String,
    },
}

/// A lat/lon bounding box in WGS84 degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LatLonBox {
    pub lat_min_deg: f64,
    pub lon_min_deg: f64,
    pub lat_max_deg: f64,
    pub lon_max_deg: f64,
}

impl LatLonBox {
    /// Centre as (lat, lon) degrees.
    pub fn centre_deg(&self) -> (f64, f64) {
        (
            0.5 * (self.lat_min_deg + self.lat_max_deg),
            0.5 * (self.lon_min_deg + self.lon_max_deg),
        )
    }
}

/// UTM zone (1..=60) of a longitude, without the Norway/Svalbard exceptions.
pub fn utm_zone(lon_deg: f64) -> u32 {
    let z = ((lon_deg + 180.0) / 6.0).floor() as i64 + 1;
    z.clamp(1, 60) as u32
}

/// The PROJ string of the "local" transverse Mercator at an origin.
pub fn local_tmerc(origin_lat_deg: f64, origin_lon_deg: f64) -> String {
    format!(
        "+proj=tmerc +lat_0={origin_lat_deg:.9} +lon_0={origin_lon_deg:.9} +k=1 +x_0=0 +y_0=0 \
         +ellps=WGS84 +units=m +no_defs +type=crs"
    )
}

/// WGS84 lat/lon ↔ E/N metres of one projected CRS.
pub struct Projector {
    crs: String,
    forward: proj::Proj,
    inverse: proj::Proj,
}

impl std::fmt::Debug for Projector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Projector").field("crs", &self.crs).finish()
    }
}

impl Projector {
    /// Resolve `crs_spec` (`"utm"`, `"local"`, or a PROJ/EPSG definition) against the map extent
    /// (needed only by `"utm"` and `"local"`).
    pub fn new(crs_spec: &str, extent: Option<LatLonBox>) -> Result<Projector, GeoError> {
        let spec = crs_spec.trim();
        let resolved = match spec.to_ascii_lowercase().as_str() {
            "utm" => {
                let e = extent.ok_or_else(|| GeoError::NeedsExtent {
                    spec: spec.to_string(),
                    what: "zone",
                })?;
                let (lat, lon) = e.centre_deg();
                check_range(lat, lon)?;
                let base = if lat >= 0.0 { 32600 } else { 32700 };
                format!("EPSG:{}", base + utm_zone(lon))
            }
            "local" => {
                let e = extent.ok_or_else(|| GeoError::NeedsExtent {
                    spec: spec.to_string(),
                    what: "origin",
                })?;
                let (lat, lon) = e.centre_deg();
                check_range(lat, lon)?;
                local_tmerc(lat, lon)
            }
            "" => {
                return Err(GeoError::UnknownCrs {
                    spec: spec.to_string(),
                    message: "empty".into(),
                })
            }
            _ => spec.to_string(),
        };
        Self::from_definition(&resolved)
    }

    /// The "local" transverse Mercator at an explicit origin (for the simulator: local metric
    /// coordinates ↔ lat/lon).
    pub fn local(origin_lat_deg: f64, origin_lon_deg: f64) -> Result<Projector, GeoError> {
        check_range(origin_lat_deg, origin_lon_deg)?;
        Self::from_definition(&local_tmerc(origin_lat_deg, origin_lon_deg))
    }

    fn from_definition(crs: &str) -> Result<Projector, GeoError> {
        let unknown = |e: proj::ProjCreateError| GeoError::UnknownCrs {
            spec: crs.to_string(),
            message: e.to_string(),
        };
        // new_known_crs normalises axis order to lon/lat and E/N whatever the CRS declares.
        let forward = proj::Proj::new_known_crs("EPSG:4326", crs, None).map_err(unknown)?;
        let inverse = proj::Proj::new_known_crs(crs, "EPSG:4326", None).map_err(unknown)?;
        let p = Projector {
            crs: crs.to_string(),
            forward,
            inverse,
        };
        // A geographic target (degrees) would silently break every metric computation.
        let (e, n) = p.forward(0.0, 0.0).unwrap_or((0.0, 0.0));
        let (e1, n1) = p.forward(0.001, 0.001).unwrap_or((0.0, 0.0));
        if ((e1 - e).abs() + (n1 - n).abs()) < 1.0 {
            return Err(GeoError::UnknownCrs {
                spec: crs.to_string(),
                message: "not a projected CRS in metres (0.001 deg moves less than 1 unit)".into(),
            });
        }
        Ok(p)
    }

    /// The resolved CRS definition (EPSG code or PROJ string), for outputs.
    pub fn crs(&self) -> &str {
        &self.crs
    }

    /// WGS84 (lat, lon) degrees → (east_m, north_m).
    pub fn forward(&self, lat_deg: f64, lon_deg: f64) -> Result<(f64, f64), GeoError> {
        check_range(lat_deg, lon_deg)?;
        let (e, n) = self
            .forward
            .convert((lon_deg, lat_deg))
            .map_err(|err| GeoError::Forward {
                lat_deg,
                lon_deg,
                crs: self.crs.clone(),
                message: err.to_string(),
            })?;
        if !(e.is_finite() && n.is_finite()) {
            return Err(GeoError::Forward {
                lat_deg,
                lon_deg,
                crs: self.crs.clone(),
                message: "result is not finite".into(),
            });
        }
        Ok((e, n))
    }

    /// (east_m, north_m) → WGS84 (lat, lon) degrees.
    pub fn inverse(&self, east_m: f64, north_m: f64) -> Result<(f64, f64), GeoError> {
        let err = |message: String| GeoError::Inverse {
            east_m,
            north_m,
            crs: self.crs.clone(),
            message,
        };
        let (lon, lat) = self
            .inverse
            .convert((east_m, north_m))
            .map_err(|e| err(e.to_string()))?;
        if !(lat.is_finite() && lon.is_finite()) {
            return Err(err("result is not finite".into()));
        }
        Ok((lat, lon))
    }
}

fn check_range(lat_deg: f64, lon_deg: f64) -> Result<(), GeoError> {
    if lat_deg.abs() <= 90.0 && lon_deg.abs() <= 180.0 {
        Ok(())
    } else {
        Err(GeoError::OutOfRange { lat_deg, lon_deg })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // Reference values from `echo 48.7 2.2 | cs2cs -f %.4f EPSG:4326 EPSG:2154` (Debian proj-bin,
    // PROJ 9.1.1), also in the project's DEPENDENCIES.md.
    #[test]
    fn lambert93_and_utm31_match_cs2cs() {
        let l93 = Projector::new("EPSG:2154", None).unwrap();
        let (e, n) = l93.forward(48.7, 2.2).unwrap();
        assert!((e - 641125.6059).abs() < 1e-3, "{e}");
        assert!((n - 6844726.5973).abs() < 1e-3, "{n}");
        let bbox = LatLonBox {
            lat_min_deg: 48.6,
            lon_min_deg: 2.1,
            lat_max_deg: 48.8,
            lon_max_deg: 2.3,
        };
        let utm = Projector::new("utm", Some(bbox)).unwrap();
        assert_eq!(utm.crs(), "EPSG:32631");
        let (e, n) = utm.forward(48.7, 2.2).unwrap();
        assert!((e - 441135.6058).abs() < 1e-3, "{e}");
        assert!((n - 5394415.8190).abs() < 1e-3, "{n}");
        let (lat, lon) = utm.inverse(e, n).unwrap();
        assert!((lat - 48.7).abs() < 1e-9 && (lon - 2.2).abs() < 1e-9);
    }

    #[test]
    fn local_is_metric_at_origin() {
        let p = Projector::local(48.7, 2.2).unwrap();
        let (e, n) = p.forward(48.7, 2.2).unwrap();
        assert!(e.abs() < 1e-6 && n.abs() < 1e-6);
        // 100 m north: one meridian arc; WGS84 meridional radius of curvature at 48.7°
        // M = a(1-e²)/(1-e² sin²φ)^1.5.
        let (a, e2) = (6378137.0_f64, 0.00669437999014_f64);
        let phi = 48.7_f64.to_radians();
        let m = a * (1.0 - e2) / (1.0 - e2 * phi.sin().powi(2)).powf(1.5);
        let dlat = (100.0 / m).to_degrees();
        let (e, n) = p.forward(48.7 + dlat, 2.2).unwrap();
        assert!(e.abs() < 1e-6 && (n - 100.0).abs() < 1e-3, "{e} {n}");
        let (lat, lon) = p.inverse(30.0, -40.0).unwrap();
        let (e, n) = p.forward(lat, lon).unwrap();
        assert!((e - 30.0).abs() < 1e-6 && (n + 40.0).abs() < 1e-6);
    }

    #[test]
    fn bad_specs_are_errors() {
        let err = Projector::new("EPSG:999999", None).unwrap_err();
        assert!(err.to_string().contains("EPSG:999999"), "{err}");
        assert!(matches!(
            Projector::new("not a crs", None),
            Err(GeoError::UnknownCrs { .. })
        ));
        assert!(matches!(
            Projector::new("utm", None),
            Err(GeoError::NeedsExtent { .. })
        ));
        // Geographic CRS: degrees, not metres.
        assert!(matches!(
            Projector::new("EPSG:4326", None),
            Err(GeoError::UnknownCrs { .. })
        ));
        let p = Projector::new("EPSG:2154", None).unwrap();
        assert!(matches!(
            p.forward(91.0, 0.0),
            Err(GeoError::OutOfRange { .. })
        ));
    }

    #[test]
    fn utm_zone_edges() {
        assert_eq!(utm_zone(-180.0), 1);
        assert_eq!(utm_zone(2.2), 31);
        assert_eq!(utm_zone(5.99), 31);
        assert_eq!(utm_zone(6.0), 32);
        assert_eq!(utm_zone(179.99), 60);
        assert_eq!(utm_zone(180.0), 60);
    }
}
