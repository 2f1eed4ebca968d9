//! Autoware's map projector conventions: a `map_projector_info.yaml` beside the map names the
//! frame of the nodes' `local_x`/`local_y` tags, which then define the geometry (Autoware's
//! loader ignores lat/lon, which may be 0 or absent). Node-level `mgrs_code` tags name the
//! 100 km square of that node's local coordinates.
//!
//! Frames, as `autoware_lanelet2_extension` projects them:
//! - `MGRS` (`mgrs_grid: 54SUE`): metres from the square's south-west corner in its UTM zone.
//! - `LocalCartesianUTM` (`map_origin`): UTM of the origin's zone, minus the origin's UTM.
//! - `TransverseMercator` (`map_origin`): transverse Mercator on the origin's meridian, scale
//!   0.9996, northing from the origin (GeographicLib `TransverseMercatorExact`).
//! - `LocalCartesian` (`map_origin` with altitude): east/north/up tangent plane at the origin
//!   (GeographicLib `LocalCartesian`); the node's `ele` is its up coordinate.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::geo::{self, Projector};

/// A node's local coordinates, metres, and its `mgrs_code` tag.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalPoint {
    pub x_m: f64,
    pub y_m: f64,
    pub ele_m: f64,
    pub mgrs_code: Option<String>,
}

/// `projector_type` and its parameters.
#[derive(Debug, Clone, PartialEq)]
pub enum ProjectorInfo {
    /// `mgrs_grid`, e.g. `54SUE`; None: taken from each node's `mgrs_code`.
    Mgrs {
        grid: Option<String>,
    },
    LocalCartesianUtm {
        origin: [f64; 3],
    },
    TransverseMercator {
        origin: [f64; 3],
    },
    LocalCartesian {
        origin: [f64; 3],
    },
}

/// A planar frame: its projector and the offset (metres) added to local x, y before the inverse.
type Planar = std::sync::Arc<(Projector, [f64; 2])>;

/// Local coordinates → WGS 84, for one map.
pub struct LocalFrame {
    info: ProjectorInfo,
    /// Projector and offset (metres added to local x, y before the inverse) per frame key.
    cache: std::sync::Mutex<HashMap<String, Planar>>,
}

impl std::fmt::Debug for LocalFrame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LocalFrame")
            .field("info", &self.info)
            .finish()
    }
}

/// The 100 km square of an `mgrs_code` such as `10SEG871415` (zone, band, two letters).
fn square_of(code: &str) -> &str {
    let digits = code.bytes().take_while(u8::is_ascii_digit).count();
    &code[..(digits + 3).min(code.len())]
}

impl LocalFrame {
    pub fn new(info: ProjectorInfo) -> LocalFrame {
        LocalFrame {
            info,
            cache: Default::default(),
        }
    }

    pub fn info(&self) -> &ProjectorInfo {
        &self.info
    }

    fn planar(&self, key: &str) -> Result<Planar, String> {
        let mut cache = self.cache.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(p) = cache.get(key) {
            return Ok(p.clone());
        }
        let made = match &self.info {
            ProjectorInfo::Mgrs { .. } => (
                Projector::new(&format!("mgrs:{key}"), None).map_err(|e| e.to_string())?,
                [0.0; 2],
            ),
            ProjectorInfo::LocalCartesianUtm { origin } => {
                let zone = geo::utm_zone(origin[1]);
                let code = if origin[0] >= 0.0 { 32600 } else { 32700 } + zone;
                let p = Projector::new(&format!("EPSG:{code}"), None).map_err(|e| e.to_string())?;
                let (e0, n0) = p.forward(origin[0], origin[1]).map_err(|e| e.to_string())?;
                (p, [e0, n0])
            }
            ProjectorInfo::TransverseMercator { origin } => {
                let def = format!(
                    "+proj=tmerc +lat_0={:.12} +lon_0={:.12} +k=0.9996 +x_0=0 +y_0=0 +ellps=WGS84 \
                     +units=m +no_defs +type=crs",
                    origin[0], origin[1]
                );
                (
                    Projector::new(&def, None).map_err(|e| e.to_string())?,
                    [0.0; 2],
                )
            }
            ProjectorInfo::LocalCartesian { .. } => unreachable!("not planar"),
        };
        let made = std::sync::Arc::new(made);
        cache.insert(key.to_string(), made.clone());
        Ok(made)
    }

    /// WGS 84 (lat, lon) degrees of a node's local coordinates.
    pub fn to_latlon(&self, p: &LocalPoint) -> Result<(f64, f64), String> {
        let key = match &self.info {
            ProjectorInfo::LocalCartesian { origin } => {
                let (lat, lon, _) = geo::local_cartesian_inverse(*origin, [p.x_m, p.y_m, p.ele_m]);
                return Ok((lat, lon));
            }
            // A node's own mgrs_code wins: its local coordinates are in that square.
            ProjectorInfo::Mgrs { grid } => match (&p.mgrs_code, grid) {
                (Some(code), _) => square_of(code.trim()).to_ascii_uppercase(),
                (None, Some(g)) => g.trim().to_ascii_uppercase(),
                (None, None) => {
                    return Err(
                        "MGRS frame without mgrs_grid and the node has no mgrs_code tag".into(),
                    )
                }
            },
            _ => String::new(),
        };
        let planar = self.planar(&key)?;
        let (proj, off) = (&planar.0, planar.1);
        proj.inverse(p.x_m + off[0], p.y_m + off[1])
            .map_err(|e| e.to_string())
    }
}

/// Why a projector file could not be used.
#[derive(Debug, thiserror::Error)]
#[error("{}: {problem}", path.display())]
pub struct ProjectorInfoError {
    pub path: PathBuf,
    pub problem: String,
}

/// The projector file of `map`: `map_projector_info.yaml` in the same folder (Autoware's
/// name), else the `<prefix>_map_projector_info.yaml` whose prefix starts like the map's file
/// name (same first `_`-separated word) and shares the most words with it
/// (`autoware_road_shoulder_…` for `autoware_test_utils_road_shoulder_lanelet2_map.osm`).
pub fn find_beside(map: &Path) -> Option<PathBuf> {
    let dir = map
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let plain = dir.join("map_projector_info.yaml");
    if plain.is_file() {
        return Some(plain);
    }
    let name = map.file_stem()?.to_string_lossy().to_string();
    let words: Vec<&str> = name.split('_').collect();
    let mut best: Option<(usize, PathBuf)> = None;
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .ok()?
        .flatten()
        .map(|e| e.path())
        .collect();
    entries.sort();
    for p in entries {
        let Some(f) = p.file_name().map(|n| n.to_string_lossy().to_string()) else {
            continue;
        };
        let Some(prefix) = f.strip_suffix("_map_projector_info.yaml") else {
            continue;
        };
        let theirs: Vec<&str> = prefix.split('_').collect();
        if theirs.first() != words.first() {
            continue;
        }
        let score = theirs.iter().filter(|w| words.contains(w)).count();
        if best.as_ref().is_none_or(|(s, _)| score > *s) {
            best = Some((score, p));
        }
    }
    best.map(|(_, p)| p)
}

/// Read a `map_projector_info.yaml`. `projector_type: local` (no geographic frame) gives None.
pub fn read(path: &Path) -> Result<Option<ProjectorInfo>, ProjectorInfoError> {
    let err = |problem: String| ProjectorInfoError {
        path: path.to_path_buf(),
        problem,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err(format!("cannot read: {e}")))?;
    parse(&text).map_err(err)
}

/// Parse the projector YAML: flat `key: value` lines and the `map_origin` block
/// (`latitude`, `longitude`, `altitude`), which is all Autoware writes.
pub fn parse(text: &str) -> Result<Option<ProjectorInfo>, String> {
    let mut top: HashMap<String, String> = HashMap::new();
    let mut origin: HashMap<String, String> = HashMap::new();
    let mut in_origin = false;
    for (k, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("");
        if line.trim().is_empty() || line.trim() == "---" {
            continue;
        }
        let indented = line.starts_with(' ') || line.starts_with('\t');
        let Some((key, value)) = line.trim().split_once(':') else {
            return Err(format!(
                "line {}: expected `key: value`, got {raw:?}",
                k + 1
            ));
        };
        let (key, value) = (
            key.trim().to_string(),
            value.trim().trim_matches(['"', '\'']),
        );
        if indented && in_origin {
            origin.insert(key, value.to_string());
        } else {
            in_origin = key == "map_origin" && value.is_empty();
            top.insert(key, value.to_string());
        }
    }
    let ty = top
        .get("projector_type")
        .ok_or("no projector_type key")?
        .as_str();
    let origin = || -> Result<[f64; 3], String> {
        let num = |k: &str, limit: f64| -> Result<f64, String> {
            let v = origin
                .get(k)
                .ok_or_else(|| format!("projector_type {ty} needs map_origin.{k}"))?;
            let x: f64 = v
                .parse()
                .map_err(|_| format!("map_origin.{k} = {v:?} is not a number"))?;
            if !(x.is_finite() && x.abs() <= limit) {
                return Err(format!("map_origin.{k} = {x} is out of range ±{limit}"));
            }
            Ok(x)
        };
        Ok([
            num("latitude", 90.0)?,
            num("longitude", 180.0)?,
            if origin.contains_key("altitude") {
                num("altitude", 1e5)?
            } else {
                0.0
            },
        ])
    };
    Ok(Some(match ty {
        "MGRS" => ProjectorInfo::Mgrs {
            grid: top.get("mgrs_grid").filter(|g| !g.is_empty()).cloned(),
        },
        "LocalCartesianUTM" => ProjectorInfo::LocalCartesianUtm { origin: origin()? },
        "TransverseMercator" => ProjectorInfo::TransverseMercator { origin: origin()? },
        "LocalCartesian" => ProjectorInfo::LocalCartesian { origin: origin()? },
        "local" | "Local" => return Ok(None),
        other => {
            return Err(format!(
                "projector_type {other:?} is not one of MGRS, LocalCartesianUTM, \
                 TransverseMercator, LocalCartesian, local"
            ))
        }
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_the_autoware_layouts() {
        let m = parse("projector_type: MGRS\nvertical_datum: WGS84\nmgrs_grid: 54SUE\n").unwrap();
        assert_eq!(
            m,
            Some(ProjectorInfo::Mgrs {
                grid: Some("54SUE".into())
            })
        );
        let t = parse(
            "# map_projector_info.yaml\nprojector_type: TransverseMercator\nvertical_datum: WGS84\n\
             map_origin:\n  latitude: 35.6762 # [deg]\n  longitude: 139.6503 # [deg]\n  altitude: 0.0 # [m]\n",
        )
        .unwrap();
        assert_eq!(
            t,
            Some(ProjectorInfo::TransverseMercator {
                origin: [35.6762, 139.6503, 0.0]
            })
        );
        assert_eq!(parse("projector_type: local\n").unwrap(), None);
        assert!(parse("projector_type: LocalCartesianUTM\n")
            .unwrap_err()
            .contains("map_origin.latitude"));
        assert!(parse("projector_type: Foo\n").unwrap_err().contains("Foo"));
        assert_eq!(square_of("10SEG871415"), "10SEG");
    }

    /// LocalCartesian: east/north/up → lat/lon/h → east/north/up returns the input (and the
    /// origin maps to 0), to 0.1 mm over ±5 km.
    #[test]
    fn local_cartesian_round_trip() {
        let o = [35.6762, 139.6503, 40.0];
        let (lat, lon, h) = geo::local_cartesian_inverse(o, [0.0, 0.0, 0.0]);
        assert!(
            (lat - o[0]).abs() < 1e-12 && (lon - o[1]).abs() < 1e-12 && (h - o[2]).abs() < 1e-6
        );
        for enu in [[5000.0, -3000.0, 12.0], [-4000.0, 4500.0, -30.0]] {
            let (lat, lon, h) = geo::local_cartesian_inverse(o, enu);
            let back = geo::local_cartesian_forward(o, [lat, lon, h]);
            for k in 0..3 {
                assert!((back[k] - enu[k]).abs() < 1e-4, "{enu:?} {back:?}");
            }
        }
    }
}
