//! Lane-level HD maps: Lanelet2 OSM, OpenDRIVE and GeoJSON readers, classes from subtypes, road geometry in
//! one metric CRS with exact (bucket grid + R-tree) and raster (O(1)) road queries.
//!
//! Flow: bytes → [`lanelet2::parse`] / [`opendrive::parse`] / [`geojson::parse`] → [`SourceMap`] (WGS84) →
//! [`SourceMap::project`] with a [`crate::geo::Projector`] → [`RoadMap::build`] →
//! [`RoadMap::query`] / [`raster::RasterCache`].
//!
//! Sign convention: the signed distance is positive inside the road area, negative outside, in
//! metres, to the nearest road edge (boundary of the union of drivable polygons).

pub mod autoware;
pub mod check;
pub mod geojson;
pub mod lanelet2;
pub mod opendrive;
pub mod raster;
pub mod repair;
pub mod road;

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::geo::{GeoError, LatLonBox, Projector};

pub use repair::{Repair, RepairKind, RepairSummary};
pub use road::{Query, RoadMap};

/// Errors of the map stage.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum MapError {
    #[error("XML error at byte {offset}: {message}")]
    Xml { offset: u64, message: String },
    #[error("{element}: attribute {attribute:?} {problem}")]
    Attribute {
        element: String,
        attribute: &'static str,
        problem: String,
    },
    #[error("way {way}: node {node} is not in the map")]
    MissingNode { way: i64, node: i64 },
    #[error("relation {relation}: member way {way} (role {role:?}) is not in the map")]
    MissingWay {
        relation: i64,
        way: i64,
        role: String,
    },
    #[error("lanelet {lanelet}: {problem}")]
    Lanelet { lanelet: i64, problem: String },
    #[error("area {area}: {problem}")]
    Area { area: i64, problem: String },
    #[error("OpenDRIVE {context}: {element}: {problem}")]
    OpenDrive {
        context: String,
        element: String,
        problem: String,
    },
    #[error("{0}")]
    Unsupported(String),
    #[error("GeoJSON: {0}")]
    GeoJson(String),
    #[error("GeoJSON feature {index}: {problem}")]
    Feature { index: usize, problem: String },
    #[error("{id}: invalid geometry: {problem}")]
    InvalidGeometry { id: String, problem: String },
    #[error("the map has no drivable road ({features} features, {road} of class road, {skipped} skipped as unrepairable)")]
    NoRoad {
        features: usize,
        road: usize,
        skipped: usize,
    },
    #[error("strict: {count} repair(s) needed, refused: {list}")]
    Strict { count: usize, list: String },
    #[error(transparent)]
    ProjectorInfo(#[from] autoware::ProjectorInfoError),
    #[error("{id}")]
    Projection {
        id: String,
        #[source]
        source: GeoError,
    },
}

/// Cell/point class. The numeric values are those written into grids.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum Class {
    NotRoad = 0,
    Road = 1,
    DontCare = 255,
}

impl Class {
    pub fn as_str(self) -> &'static str {
        match self {
            Class::NotRoad => "not_road",
            Class::Road => "road",
            Class::DontCare => "dont_care",
        }
    }
}

/// `[map]` section: classes and projection.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MapConfig {
    /// Metric CRS for map and GNSS: `"utm"` (zone of the map centre), `"local"` (transverse
    /// Mercator at the map centre), `"mgrs:<square>"` (UTM from that 100 km square's corner),
    /// a tmerc/utm/lcc PROJ string or an `EPSG:` code the built-in projections cover (UTM,
    /// national TM/LCC grids); any PROJ definition with `--features proj`. Default `"utm"`.
    pub crs: String,
    /// Lanelet2 subtypes (and area subtypes) that are drivable road. Default
    /// `["road", "highway", "play_street", "emergency_lane", "crosswalk"]` (crosswalks lie on the
    /// carriageway). Lanelets without a subtype tag are `road`, as in Lanelet2.
    pub road_subtypes: Vec<String>,
    /// Subtypes labelled do-not-care, as the paper treats reserved bus lanes. Default
    /// `["bus_lane"]`. Every other subtype (walkway, stairs, bicycle_lane, …) is not road.
    pub dont_care_subtypes: Vec<String>,
    /// Refuse a map that needs any repair (bow ties, duplicate points, spikes, dangling
    /// references) and name every element, instead of repairing or skipping them.
    /// Default `false`.
    pub strict: bool,
    /// OpenDRIVE lane types that are drivable road (case-insensitive). Default `["driving",
    /// "entry", "exit", "onRamp", "offRamp", "connectingRamp", "bidirectional"]`.
    pub opendrive_road_types: Vec<String>,
    /// OpenDRIVE lane types labelled do-not-care. Default `["bus", "taxi", "HOV", "tram",
    /// "rail"]`. Every other type (shoulder, border, sidewalk, parking, biking, curb, median,
    /// none, …) is not road.
    pub opendrive_dont_care_types: Vec<String>,
    /// `+x_0`/`+y_0` of an OpenDRIVE `geoReference`: `"keep"` (PROJ's meaning), `"drop"` (x/y
    /// relative to `lat_0`/`lon_0`, as LGSVL and CARLA write them) or `"auto"` (drop when the
    /// reference lines lie nearer (0, 0) than the false origin). Default `"auto"`.
    pub opendrive_false_origin: String,
}

impl Default for MapConfig {
    fn default() -> Self {
        MapConfig {
            crs: "utm".into(),
            road_subtypes: [
                "road",
                "highway",
                "play_street",
                "emergency_lane",
                "crosswalk",
            ]
            .map(String::from)
            .to_vec(),
            dont_care_subtypes: vec!["bus_lane".into()],
            strict: false,
            opendrive_road_types: [
                "driving",
                "entry",
                "exit",
                "onRamp",
                "offRamp",
                "connectingRamp",
                "bidirectional",
            ]
            .map(String::from)
            .to_vec(),
            opendrive_dont_care_types: ["bus", "taxi", "HOV", "tram", "rail"]
                .map(String::from)
                .to_vec(),
            opendrive_false_origin: "auto".into(),
        }
    }
}

impl MapConfig {
    pub fn validate(&self) -> Result<(), String> {
        if self.crs.trim().is_empty() {
            return Err("crs is empty (use \"utm\", \"local\" or a PROJ/EPSG definition)".into());
        }
        if let Some(s) = self
            .road_subtypes
            .iter()
            .find(|s| self.dont_care_subtypes.contains(s))
        {
            return Err(format!(
                "subtype {s:?} is in both road_subtypes and dont_care_subtypes"
            ));
        }
        if let Some(t) = self.opendrive_road_types.iter().find(|t| {
            self.opendrive_dont_care_types
                .iter()
                .any(|d| d.eq_ignore_ascii_case(t))
        }) {
            return Err(format!(
                "lane type {t:?} is in both opendrive_road_types and opendrive_dont_care_types"
            ));
        }
        if opendrive::FalseOrigin::parse(&self.opendrive_false_origin).is_none() {
            return Err(format!(
                "opendrive_false_origin = {:?}: expected \"auto\", \"keep\" or \"drop\"",
                self.opendrive_false_origin
            ));
        }
        Ok(())
    }

    /// The classes as plain data for the readers.
    pub fn classes(&self) -> ClassRules {
        ClassRules {
            road: self.road_subtypes.clone(),
            dont_care: self.dont_care_subtypes.clone(),
            opendrive: opendrive::OpenDriveRules {
                road_types: self.opendrive_road_types.clone(),
                dont_care_types: self.opendrive_dont_care_types.clone(),
                false_origin: opendrive::FalseOrigin::parse(&self.opendrive_false_origin)
                    .unwrap_or(opendrive::FalseOrigin::Auto),
            },
        }
    }
}

/// Subtype → class rules.
#[derive(Debug, Clone)]
pub struct ClassRules {
    pub road: Vec<String>,
    pub dont_care: Vec<String>,
    /// OpenDRIVE lane types and CRS handling.
    pub opendrive: opendrive::OpenDriveRules,
}

impl Default for ClassRules {
    fn default() -> Self {
        MapConfig::default().classes()
    }
}

impl ClassRules {
    pub fn class_of(&self, subtype: &str) -> Class {
        if self.road.iter().any(|s| s == subtype) {
            Class::Road
        } else if self.dont_care.iter().any(|s| s == subtype) {
            Class::DontCare
        } else {
            Class::NotRoad
        }
    }
}

/// A map position, WGS84 degrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LatLon {
    pub lat_deg: f64,
    pub lon_deg: f64,
}

/// Geometry of one map element in WGS84.
#[derive(Debug, Clone)]
pub enum Shape {
    /// A lanelet: left and right bounds (either may run against the other; fixed on build).
    Lanelet {
        left: Vec<LatLon>,
        right: Vec<LatLon>,
    },
    /// Polygons (each: exterior ring, then holes), rings closed or not.
    Polygons(Vec<Vec<Vec<LatLon>>>),
}

/// One classified map element.
#[derive(Debug, Clone)]
pub struct Feature {
    /// Names the element in errors: `lanelet 12`, `area -3`, `feature 4`.
    pub id: String,
    pub subtype: String,
    pub class: Class,
    pub shape: Shape,
}

/// Map format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum MapFormat {
    Lanelet2,
    OpenDrive,
    GeoJson,
}

/// A map as read, in WGS84, before projection.
#[derive(Debug, Clone)]
pub struct SourceMap {
    pub format: MapFormat,
    pub features: Vec<Feature>,
    /// Lanelets (or GeoJSON features) by subtype/class.
    pub lanelets_by_subtype: BTreeMap<String, usize>,
    pub areas: usize,
    pub regulatory_elements: usize,
    pub nodes: usize,
    pub ways: usize,
    /// Elements skipped (or repaired) while reading: dangling references, unclosed rings.
    pub repairs: Vec<Repair>,
    /// Autoware projector file whose frame gave the nodes' positions (`local_x`/`local_y`),
    /// and how many nodes it placed.
    pub projector_file: Option<(std::path::PathBuf, usize)>,
}

/// A feature's geometry in the metric CRS: (east_m, north_m).
#[derive(Debug, Clone)]
pub enum MetricShape {
    Lanelet {
        left: Vec<[f64; 2]>,
        right: Vec<[f64; 2]>,
    },
    Polygons(Vec<Vec<Vec<[f64; 2]>>>),
}

/// One classified element in the metric CRS.
#[derive(Debug, Clone)]
pub struct MetricFeature {
    pub id: String,
    pub class: Class,
    pub shape: MetricShape,
}

impl SourceMap {
    /// Bounding box of every feature's coordinates; None for a map without features.
    pub fn extent(&self) -> Option<LatLonBox> {
        let mut b: Option<LatLonBox> = None;
        let mut add = |p: &LatLon| {
            let bb = b.get_or_insert(LatLonBox {
                lat_min_deg: p.lat_deg,
                lon_min_deg: p.lon_deg,
                lat_max_deg: p.lat_deg,
                lon_max_deg: p.lon_deg,
            });
            bb.lat_min_deg = bb.lat_min_deg.min(p.lat_deg);
            bb.lat_max_deg = bb.lat_max_deg.max(p.lat_deg);
            bb.lon_min_deg = bb.lon_min_deg.min(p.lon_deg);
            bb.lon_max_deg = bb.lon_max_deg.max(p.lon_deg);
        };
        for f in &self.features {
            match &f.shape {
                Shape::Lanelet { left, right } => left.iter().chain(right).for_each(&mut add),
                Shape::Polygons(ps) => ps.iter().flatten().flatten().for_each(&mut add),
            }
        }
        b
    }

    /// Project every feature with `projector`.
    pub fn project(&self, projector: &Projector) -> Result<Vec<MetricFeature>, MapError> {
        let mut out = Vec::with_capacity(self.features.len());
        for f in &self.features {
            let pr = |pts: &[LatLon]| -> Result<Vec<[f64; 2]>, MapError> {
                pts.iter()
                    .map(|p| {
                        projector
                            .forward(p.lat_deg, p.lon_deg)
                            .map(|(e, n)| [e, n])
                            .map_err(|source| MapError::Projection {
                                id: f.id.clone(),
                                source,
                            })
                    })
                    .collect()
            };
            let shape = match &f.shape {
                Shape::Lanelet { left, right } => MetricShape::Lanelet {
                    left: pr(left)?,
                    right: pr(right)?,
                },
                Shape::Polygons(ps) => MetricShape::Polygons(
                    ps.iter()
                        .map(|rings| rings.iter().map(|r| pr(r)).collect())
                        .collect::<Result<_, _>>()?,
                ),
            };
            out.push(MetricFeature {
                id: f.id.clone(),
                class: f.class,
                shape,
            });
        }
        Ok(out)
    }
}

/// Read a map from bytes: GeoJSON when it starts like JSON, OpenDRIVE when its first 4 KiB
/// hold an `<OpenDRIVE` element, Lanelet2 OSM otherwise.
pub fn parse(bytes: &[u8], rules: &ClassRules) -> Result<SourceMap, MapError> {
    let first = bytes
        .iter()
        .copied()
        .find(|b| !b.is_ascii_whitespace() && *b != 0xEF && *b != 0xBB && *b != 0xBF);
    match first {
        Some(b'{') => geojson::parse(bytes, rules),
        _ if is_opendrive(bytes) => opendrive::parse(bytes, rules),
        _ => lanelet2::parse(bytes, rules),
    }
}

/// An `<OpenDRIVE` element in the first 4 KiB.
fn is_opendrive(bytes: &[u8]) -> bool {
    bytes[..bytes.len().min(4096)]
        .windows(11)
        .any(|w| &w[..10] == b"<OpenDRIVE" && (w[10] == b'>' || w[10].is_ascii_whitespace()))
}

/// Read a map file's bytes: as [`parse`], and for Lanelet2 with Autoware's projector
/// conventions: `projector` (`--projector FILE`), else a `map_projector_info.yaml` (or
/// `<prefix>_map_projector_info.yaml`) beside `path`; its frame places the nodes that carry
/// `local_x`/`local_y`.
pub fn parse_file(
    bytes: &[u8],
    path: &std::path::Path,
    rules: &ClassRules,
    projector: Option<&std::path::Path>,
) -> Result<SourceMap, MapError> {
    let first = bytes
        .iter()
        .copied()
        .find(|b| !b.is_ascii_whitespace() && *b != 0xEF && *b != 0xBB && *b != 0xBF);
    if first == Some(b'{') {
        return geojson::parse(bytes, rules);
    }
    if is_opendrive(bytes) {
        return opendrive::parse(bytes, rules);
    }
    let (raw, file) = read_lanelet2_file(bytes, path, projector)?;
    let mut src = lanelet2::build(&raw, rules)?;
    if raw.local_nodes > 0 {
        src.projector_file = Some((
            file.unwrap_or_else(|| "mgrs_code tags".into()),
            raw.local_nodes,
        ));
    }
    Ok(src)
}

/// The elements of a Lanelet2 file with Autoware's projector conventions (see
/// [`parse_file`]), and the projector file used.
pub fn read_lanelet2_file(
    bytes: &[u8],
    path: &std::path::Path,
    projector: Option<&std::path::Path>,
) -> Result<(lanelet2::RawOsm, Option<std::path::PathBuf>), MapError> {
    let file = projector
        .map(std::path::Path::to_path_buf)
        .or_else(|| autoware::find_beside(path));
    let info = match &file {
        Some(f) => autoware::read(f)?,
        None => None,
    };
    // Without a projector file, nodes tagged with `mgrs_code` still name their square.
    let frame = match info {
        Some(i) => Some(autoware::LocalFrame::new(i)),
        None if lanelet2::has_mgrs_codes(bytes) => {
            Some(autoware::LocalFrame::new(autoware::ProjectorInfo::Mgrs {
                grid: None,
            }))
        }
        None => None,
    };
    let raw = lanelet2::read_raw(bytes, frame.as_ref())?;
    Ok((raw, file))
}

/// `map check` of a Lanelet2 file in the metric CRS `crs`: findings, sorted by severity.
pub fn check_file(
    bytes: &[u8],
    path: &std::path::Path,
    rules: &ClassRules,
    projector: Option<&std::path::Path>,
    crs: &str,
    limits: &check::CheckLimits,
) -> Result<Vec<check::Finding>, MapError> {
    if is_opendrive(bytes) {
        return Err(MapError::Unsupported(format!(
            "{}: map check validates Lanelet2 maps; this is OpenDRIVE (map info reads it)",
            path.display()
        )));
    }
    let (raw, _) = read_lanelet2_file(bytes, path, projector)?;
    let src = lanelet2::build(&raw, rules)?;
    let proj = Projector::new(crs, src.extent()).map_err(|source| MapError::Projection {
        id: "map".into(),
        source,
    })?;
    let features = src.project(&proj)?;
    Ok(check::check(&raw, &src, &features, &proj, limits))
}

/// Every repair and skip of a map: the reader's, then the geometry's (of `features`, as
/// [`RoadMap::build`] makes them).
pub fn repairs_of(source: &SourceMap, features: &[MetricFeature]) -> Vec<Repair> {
    let mut all = source.repairs.clone();
    for f in features {
        all.extend(road::repair_feature(f).1);
    }
    all
}
