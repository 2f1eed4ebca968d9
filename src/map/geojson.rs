//! GeoJSON reader (RFC 7946: WGS84, positions `[lon, lat]`): a FeatureCollection of Polygon /
//! MultiPolygon features whose `class` property is `road`, `dont_care`, or anything else (not
//! road). Features with other geometry types are errors, not silently dropped.

use std::collections::BTreeMap;

use super::{Class, ClassRules, Feature, LatLon, MapError, MapFormat, Shape, SourceMap};

/// Parse a GeoJSON FeatureCollection. `_rules` is unused: GeoJSON carries the class itself.
pub fn parse(bytes: &[u8], _rules: &ClassRules) -> Result<SourceMap, MapError> {
    let text = std::str::from_utf8(bytes)
        .map_err(|e| MapError::GeoJson(format!("not UTF-8 (at byte {})", e.valid_up_to())))?;
    let gj: ::geojson::GeoJson = text
        .parse()
        .map_err(|e: ::geojson::Error| MapError::GeoJson(e.to_string()))?;
    let fc = match gj {
        ::geojson::GeoJson::FeatureCollection(fc) => fc,
        other => {
            return Err(MapError::GeoJson(format!(
                "expected a FeatureCollection, found a {}",
                match other {
                    ::geojson::GeoJson::Geometry(_) => "Geometry",
                    _ => "single Feature",
                }
            )))
        }
    };
    let mut features = Vec::new();
    let mut by_class = BTreeMap::new();
    for (index, f) in fc.features.iter().enumerate() {
        let err = |problem: String| MapError::Feature { index, problem };
        let class_name = match f.property("class") {
            Some(serde_json::Value::String(s)) => s.clone(),
            Some(other) => {
                return Err(err(format!(
                    "property \"class\" is {other}, expected a string"
                )))
            }
            None => String::new(),
        };
        let class = match class_name.as_str() {
            "road" => Class::Road,
            "dont_care" => Class::DontCare,
            _ => Class::NotRoad,
        };
        let geometry = f
            .geometry
            .as_ref()
            .ok_or_else(|| err("has no geometry".into()))?;
        let polys: Vec<&::geojson::PolygonType> = match &geometry.value {
            ::geojson::GeometryValue::Polygon { coordinates } => vec![coordinates],
            ::geojson::GeometryValue::MultiPolygon { coordinates } => coordinates.iter().collect(),
            other => {
                return Err(err(format!(
                    "geometry is a {}, expected Polygon or MultiPolygon",
                    other.type_name()
                )))
            }
        };
        let mut out = Vec::with_capacity(polys.len());
        for rings in polys {
            let mut rs = Vec::with_capacity(rings.len());
            for (ri, ring) in rings.iter().enumerate() {
                let mut pts = Vec::with_capacity(ring.len());
                for (pi, pos) in ring.iter().enumerate() {
                    let s = pos.as_slice();
                    if s.len() < 2 {
                        return Err(err(format!(
                            "ring {ri} position {pi} has {} coordinate(s), expected [lon, lat]",
                            s.len()
                        )));
                    }
                    let (lon, lat) = (s[0], s[1]);
                    if !(lon.is_finite()
                        && lat.is_finite()
                        && lon.abs() <= 180.0
                        && lat.abs() <= 90.0)
                    {
                        return Err(err(format!(
                            "ring {ri} position {pi} = [{lon}, {lat}] is not a WGS84 [lon, lat]"
                        )));
                    }
                    pts.push(LatLon {
                        lat_deg: lat,
                        lon_deg: lon,
                    });
                }
                rs.push(pts);
            }
            out.push(rs);
        }
        *by_class.entry(class_name.clone()).or_insert(0) += 1;
        features.push(Feature {
            id: format!("feature {index}"),
            subtype: class_name,
            class,
            shape: Shape::Polygons(out),
        });
    }
    Ok(SourceMap {
        format: MapFormat::GeoJson,
        areas: features.len(),
        features,
        lanelets_by_subtype: by_class,
        regulatory_elements: 0,
        nodes: 0,
        ways: 0,
        repairs: Vec::new(),
        projector_file: None,
    })
}
