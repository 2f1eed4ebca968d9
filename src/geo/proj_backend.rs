//! The `proj` feature's backend: the system PROJ library through the `proj` crate (any PROJ
//! string or `AUTHORITY:CODE`, the full EPSG database and PROJ's choice of datum
//! transformation).

/// A WGS 84 ↔ CRS transformation pair.
pub(crate) struct ProjBackend {
    forward: proj::Proj,
    inverse: proj::Proj,
}

impl ProjBackend {
    pub fn new(crs: &str) -> Result<ProjBackend, String> {
        // new_known_crs normalises axis order to lon/lat and E/N whatever the CRS declares.
        let forward =
            proj::Proj::new_known_crs("EPSG:4326", crs, None).map_err(|e| e.to_string())?;
        let inverse =
            proj::Proj::new_known_crs(crs, "EPSG:4326", None).map_err(|e| e.to_string())?;
        Ok(ProjBackend { forward, inverse })
    }

    /// WGS 84 (lat, lon) degrees → (east, north) metres.
    pub fn forward(&self, lat_deg: f64, lon_deg: f64) -> Result<(f64, f64), String> {
        self.forward
            .convert((lon_deg, lat_deg))
            .map_err(|e| e.to_string())
    }

    /// (east, north) metres → WGS 84 (lat, lon) degrees.
    pub fn inverse(&self, east_m: f64, north_m: f64) -> Result<(f64, f64), String> {
        let (lon, lat) = self
            .inverse
            .convert((east_m, north_m))
            .map_err(|e| e.to_string())?;
        Ok((lat, lon))
    }
}
