//! OGC WKT 1 (GDAL flavour, as LAS 1.4 readers expect) without PROJ: the table's WKT for EPSG
//! codes, and for the PROJ strings the built-in backend reads a WKT built from their parameters in
//! the layout PROJ 9.1's `PJ_WKT1_GDAL` writes for the same string.

use super::builtin::{self, DatumSpec, Method, ProjString};

/// WKT 1 of a resolved definition (`EPSG:code` or a PROJ string the built-in backend reads).
pub(crate) fn wkt1(def: &str) -> Result<String, String> {
    let def = def.trim();
    if def.starts_with('+') {
        return from_proj_string(&builtin::parse_proj_string(def, false)?);
    }
    match def
        .split_once(':')
        .filter(|(auth, _)| auth.eq_ignore_ascii_case("EPSG"))
    {
        Some((_, c)) => {
            let code = c
                .trim()
                .parse::<u32>()
                .map_err(|_| format!("EPSG code {c:?} is not a number"))?;
            Ok(builtin::epsg_entry(code)?.def.wkt.to_string())
        }
        None => Err("not a PROJ string (+proj=...) or EPSG:code".into()),
    }
}

fn from_proj_string(p: &ProjString) -> Result<String, String> {
    let e = &p.ellipsoid;
    let spheroid = match p.ellipsoid_name {
        Some(n) => format!(
            "SPHEROID[\"{}\",{},{},AUTHORITY[\"EPSG\",\"{}\"]]",
            n.wkt,
            e.a,
            e.rf(),
            n.epsg
        ),
        None => format!("SPHEROID[\"unknown\",{},{}]", e.a, e.rf()),
    };
    let based_on = |extra: &str| match p.ellipsoid_name {
        Some(n) => format!("Unknown based on {} ellipsoid{extra}", n.proj),
        None => "unknown".to_string(),
    };
    let datum = match p.datum {
        DatumSpec::Wgs84 => {
            format!("DATUM[\"WGS_1984\",{spheroid},AUTHORITY[\"EPSG\",\"6326\"]]")
        }
        DatumSpec::Nad83 => {
            format!("DATUM[\"North_American_Datum_1983\",{spheroid},AUTHORITY[\"EPSG\",\"6269\"]]")
        }
        DatumSpec::Unknown => format!("DATUM[\"{}\",{spheroid}]", based_on("")),
        DatumSpec::ToWgs84(t, n) => {
            let given = &t[..n];
            let list = |v: &[f64]| v.iter().map(f64::to_string).collect::<Vec<_>>().join(",");
            format!(
                "DATUM[\"{}\",{spheroid},TOWGS84[{}]]",
                based_on(&format!(" using towgs84={}", list(given))),
                list(&t)
            )
        }
    };
    let param = |name: &str, v: f64| format!(",PARAMETER[\"{name}\",{v}]");
    let (projection, params) = match p.method {
        Method::Tmerc {
            lat0,
            lon0,
            k0,
            x0,
            y0,
        } => (
            "Transverse_Mercator",
            [
                param("latitude_of_origin", lat0),
                param("central_meridian", lon0),
                param("scale_factor", k0),
                param("false_easting", x0),
                param("false_northing", y0),
            ]
            .concat(),
        ),
        Method::Lcc {
            lat0,
            lon0,
            lat1,
            lat2,
            k0,
            x0,
            y0,
            two_sp,
        } => {
            if !two_sp && lat0 == lat1 {
                (
                    "Lambert_Conformal_Conic_1SP",
                    [
                        param("latitude_of_origin", lat0),
                        param("central_meridian", lon0),
                        param("scale_factor", k0),
                        param("false_easting", x0),
                        param("false_northing", y0),
                    ]
                    .concat(),
                )
            } else if k0 == 1.0 {
                (
                    "Lambert_Conformal_Conic_2SP",
                    [
                        param("latitude_of_origin", lat0),
                        param("central_meridian", lon0),
                        param("standard_parallel_1", lat1),
                        param("standard_parallel_2", lat2),
                        param("false_easting", x0),
                        param("false_northing", y0),
                    ]
                    .concat(),
                )
            } else {
                return Err(format!(
                    "a Lambert conic with scale factor {k0} and its origin off the standard \
                     parallel has no WKT 1 form"
                ));
            }
        }
    };
    Ok(format!(
        "PROJCS[\"unknown\",GEOGCS[\"unknown\",{datum},PRIMEM[\"Greenwich\",0,AUTHORITY[\"EPSG\",\
         \"8901\"]],UNIT[\"degree\",0.0174532925199433,AUTHORITY[\"EPSG\",\"9122\"]]],\
         PROJECTION[\"{projection}\"]{params},UNIT[\"metre\",1,AUTHORITY[\"EPSG\",\"9001\"]],\
         AXIS[\"Easting\",EAST],AXIS[\"Northing\",NORTH]]"
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `projinfo -o WKT1_GDAL --single-line -q '<string>'` (PROJ 9.1.1) for the same strings.
    #[test]
    fn same_text_as_proj_for_proj_strings() {
        let cases = [
            (
                "+proj=tmerc +lat_0=48.700000000 +lon_0=2.200000000 +k=1 +x_0=0 +y_0=0 \
                 +ellps=WGS84 +units=m +no_defs +type=crs",
                "PROJCS[\"unknown\",GEOGCS[\"unknown\",DATUM[\"Unknown based on WGS84 ellipsoid\",\
                 SPHEROID[\"WGS 84\",6378137,298.257223563,AUTHORITY[\"EPSG\",\"7030\"]]],\
                 PRIMEM[\"Greenwich\",0,AUTHORITY[\"EPSG\",\"8901\"]],UNIT[\"degree\",\
                 0.0174532925199433,AUTHORITY[\"EPSG\",\"9122\"]]],PROJECTION[\"Transverse_Mercator\"],\
                 PARAMETER[\"latitude_of_origin\",48.7],PARAMETER[\"central_meridian\",2.2],\
                 PARAMETER[\"scale_factor\",1],PARAMETER[\"false_easting\",0],\
                 PARAMETER[\"false_northing\",0],UNIT[\"metre\",1,AUTHORITY[\"EPSG\",\"9001\"]],\
                 AXIS[\"Easting\",EAST],AXIS[\"Northing\",NORTH]]",
            ),
            (
                "+proj=tmerc +lat_0=0 +lon_0=141 +k=0.9996 +x_0=200000 +y_0=-3900000 \
                 +datum=WGS84 +units=m +no_defs +type=crs",
                "PROJCS[\"unknown\",GEOGCS[\"unknown\",DATUM[\"WGS_1984\",SPHEROID[\"WGS 84\",\
                 6378137,298.257223563,AUTHORITY[\"EPSG\",\"7030\"]],AUTHORITY[\"EPSG\",\"6326\"]],\
                 PRIMEM[\"Greenwich\",0,AUTHORITY[\"EPSG\",\"8901\"]],UNIT[\"degree\",\
                 0.0174532925199433,AUTHORITY[\"EPSG\",\"9122\"]]],PROJECTION[\"Transverse_Mercator\"],\
                 PARAMETER[\"latitude_of_origin\",0],PARAMETER[\"central_meridian\",141],\
                 PARAMETER[\"scale_factor\",0.9996],PARAMETER[\"false_easting\",200000],\
                 PARAMETER[\"false_northing\",-3900000],UNIT[\"metre\",1,AUTHORITY[\"EPSG\",\
                 \"9001\"]],AXIS[\"Easting\",EAST],AXIS[\"Northing\",NORTH]]",
            ),
            (
                "+proj=utm +zone=31 +south +ellps=GRS80 +towgs84=1,2,3 +units=m +no_defs +type=crs",
                "PROJCS[\"unknown\",GEOGCS[\"unknown\",DATUM[\"Unknown based on GRS80 ellipsoid \
                 using towgs84=1,2,3\",SPHEROID[\"GRS 1980\",6378137,298.257222101,AUTHORITY[\
                 \"EPSG\",\"7019\"]],TOWGS84[1,2,3,0,0,0,0]],PRIMEM[\"Greenwich\",0,AUTHORITY[\
                 \"EPSG\",\"8901\"]],UNIT[\"degree\",0.0174532925199433,AUTHORITY[\"EPSG\",\
                 \"9122\"]]],PROJECTION[\"Transverse_Mercator\"],PARAMETER[\"latitude_of_origin\",\
                 0],PARAMETER[\"central_meridian\",3],PARAMETER[\"scale_factor\",0.9996],\
                 PARAMETER[\"false_easting\",500000],PARAMETER[\"false_northing\",10000000],UNIT[\
                 \"metre\",1,AUTHORITY[\"EPSG\",\"9001\"]],AXIS[\"Easting\",EAST],AXIS[\
                 \"Northing\",NORTH]]",
            ),
            (
                "+proj=lcc +lat_1=49 +lat_2=44 +lat_0=46.5 +lon_0=3 +x_0=700000 +y_0=6600000 \
                 +ellps=GRS80 +towgs84=0,0,0,0,0,0,0 +units=m +no_defs +type=crs",
                "PROJCS[\"unknown\",GEOGCS[\"unknown\",DATUM[\"Unknown based on GRS80 ellipsoid \
                 using towgs84=0,0,0,0,0,0,0\",SPHEROID[\"GRS 1980\",6378137,298.257222101,\
                 AUTHORITY[\"EPSG\",\"7019\"]],TOWGS84[0,0,0,0,0,0,0]],PRIMEM[\"Greenwich\",0,\
                 AUTHORITY[\"EPSG\",\"8901\"]],UNIT[\"degree\",0.0174532925199433,AUTHORITY[\
                 \"EPSG\",\"9122\"]]],PROJECTION[\"Lambert_Conformal_Conic_2SP\"],PARAMETER[\
                 \"latitude_of_origin\",46.5],PARAMETER[\"central_meridian\",3],PARAMETER[\
                 \"standard_parallel_1\",49],PARAMETER[\"standard_parallel_2\",44],PARAMETER[\
                 \"false_easting\",700000],PARAMETER[\"false_northing\",6600000],UNIT[\"metre\",\
                 1,AUTHORITY[\"EPSG\",\"9001\"]],AXIS[\"Easting\",EAST],AXIS[\"Northing\",NORTH]]",
            ),
            (
                "+proj=utm +zone=31 +datum=NAD83 +type=crs",
                "PROJCS[\"unknown\",GEOGCS[\"unknown\",DATUM[\"North_American_Datum_1983\",\
                 SPHEROID[\"GRS 1980\",6378137,298.257222101,AUTHORITY[\"EPSG\",\"7019\"]],\
                 AUTHORITY[\"EPSG\",\"6269\"]],PRIMEM[\"Greenwich\",0,AUTHORITY[\"EPSG\",\"8901\"]],\
                 UNIT[\"degree\",0.0174532925199433,AUTHORITY[\"EPSG\",\"9122\"]]],PROJECTION[\
                 \"Transverse_Mercator\"],PARAMETER[\"latitude_of_origin\",0],PARAMETER[\
                 \"central_meridian\",3],PARAMETER[\"scale_factor\",0.9996],PARAMETER[\
                 \"false_easting\",500000],PARAMETER[\"false_northing\",0],UNIT[\"metre\",1,\
                 AUTHORITY[\"EPSG\",\"9001\"]],AXIS[\"Easting\",EAST],AXIS[\"Northing\",NORTH]]",
            ),
        ];
        for (def, want) in cases {
            assert_eq!(wkt1(def).unwrap(), want, "{def}");
        }
    }

    #[test]
    fn epsg_codes_take_the_table_text() {
        let w = wkt1("EPSG:2154").unwrap();
        assert!(w.starts_with("PROJCS[\"RGF93 / Lambert-93\""), "{w}");
        assert!(w.ends_with("AUTHORITY[\"EPSG\",\"2154\"]]"), "{w}");
        assert!(wkt1("epsg:32631").unwrap().contains("UTM zone 31N"));
        assert!(wkt1("EPSG:99999").is_err());
        assert!(wkt1("not a crs").is_err());
        assert!(wkt1("+proj=merc").is_err());
        let one_sp =
            wkt1("+proj=lcc +lat_1=49 +lon_0=3 +k_0=0.999 +a=6378249.2 +b=6356515").unwrap();
        assert!(
            one_sp.contains("Lambert_Conformal_Conic_1SP")
                && one_sp.contains("SPHEROID[\"unknown\",6378249.2,293.46602")
                && one_sp.contains("PARAMETER[\"scale_factor\",0.999]"),
            "{one_sp}"
        );
    }
}
