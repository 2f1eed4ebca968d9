//! Cross-check of the built-in backend against PROJ, for every family it supports.
//!
//! Default build: against `testdata/cs2cs_reference.txt`, a table made once with PROJ's `cs2cs`
//! (how: `testdata/make_cs2cs_reference.sh`, whose output it is; PROJ 9.1.1, Debian proj-data).
//! With `--features proj`: also against the proj backend directly, on the same grids, and for
//! every EPSG code the built-in backend accepts, on a grid over the code's area of use.
//!
//! Agreement required: forward ≤ 1 mm; inverse of the same E/N ≤ 1e-9°; forward-then-inverse
//! round trip within 1e-9° of PROJ's round trip (for CRSs without a datum shift that is the
//! starting point; with a Helmert, PROJ's inverse assumes height 0 on the CRS's own ellipsoid, so
//! its round trip misses the start by up to ~1e-8°, and the built-in backend does the same).

use super::builtin::Crs;

const FWD_TOL_M: f64 = 1e-3;
const INV_TOL_DEG: f64 = 1e-9;

const TABLE: &str = include_str!("testdata/cs2cs_reference.txt");

struct Section<'a> {
    name: &'a str,
    def: &'a str,
    /// south, west, north, east
    bbox: [f64; 4],
    k: usize,
    /// lat lon E N lat_back lon_back
    rows: Vec<[f64; 6]>,
}

fn sections() -> Vec<Section<'static>> {
    let mut out: Vec<Section> = Vec::new();
    for line in TABLE.lines() {
        if line.starts_with('#') || line.trim().is_empty() {
            continue;
        }
        if let Some(head) = line.strip_prefix("@ ") {
            let f: Vec<&str> = head.split(" | ").map(str::trim).collect();
            let nums: Vec<f64> = f[2].split(' ').map(|v| v.parse().unwrap()).collect();
            out.push(Section {
                name: f[0],
                def: f[1],
                bbox: [nums[0], nums[1], nums[2], nums[3]],
                k: f[3].parse().unwrap(),
                rows: Vec::new(),
            });
            continue;
        }
        let v: Vec<f64> = line
            .split_whitespace()
            .map(|x| x.parse().unwrap())
            .collect();
        out.last_mut()
            .unwrap()
            .rows
            .push(v.try_into().expect("6 numbers a row"));
    }
    out
}

fn deg_diff(a: (f64, f64), b: (f64, f64)) -> f64 {
    (a.0 - b.0).abs().max((a.1 - b.1).abs())
}

fn dist(a: (f64, f64), b: (f64, f64)) -> f64 {
    (a.0 - b.0).hypot(a.1 - b.1)
}

/// Worst forward (m), inverse (deg) and round-trip (deg) differences of one CRS.
#[derive(Default)]
struct Worst {
    fwd_m: f64,
    inv_deg: f64,
    round_trip_deg: f64,
}

impl Worst {
    fn check(&self, name: &str) {
        assert!(
            self.fwd_m <= FWD_TOL_M
                && self.inv_deg <= INV_TOL_DEG
                && self.round_trip_deg <= INV_TOL_DEG,
            "{name}: forward {:.3e} m, inverse {:.3e} deg, round trip {:.3e} deg",
            self.fwd_m,
            self.inv_deg,
            self.round_trip_deg
        );
    }
}

#[test]
fn table_covers_the_families_and_the_resolved_strings() {
    let s = sections();
    assert_eq!(s.len(), 35);
    for sec in &s {
        assert_eq!(sec.rows.len(), sec.k * sec.k, "{}", sec.name);
        if let Some(sq) = sec.name.strip_prefix("mgrs:") {
            assert_eq!(super::mgrs_tmerc(sq).unwrap(), sec.def);
        }
        if let Some(o) = sec.name.strip_prefix("local ") {
            let o: Vec<f64> = o.split(' ').map(|v| v.parse().unwrap()).collect();
            assert_eq!(super::local_tmerc(o[0], o[1]), sec.def);
        }
        // Rows are the grid's cell centres.
        let [s0, w0, n0, e0] = sec.bbox;
        let (i, j) = (sec.k - 1, sec.k - 1);
        let last = sec.rows[sec.k * sec.k - 1];
        let lat = s0 + (n0 - s0) * (i as f64 + 0.5) / sec.k as f64;
        let lon = w0 + (e0 - w0) * (j as f64 + 0.5) / sec.k as f64;
        assert!((last[0] - lat).abs() < 1e-9 && (last[1] - lon).abs() < 1e-9);
    }
}

#[test]
fn builtin_matches_the_cs2cs_table() {
    let mut report = String::new();
    for sec in sections() {
        let crs = Crs::new(sec.def).unwrap_or_else(|e| panic!("{}: {e}", sec.name));
        let mut w = Worst::default();
        for r in &sec.rows {
            let en = crs.forward(r[0], r[1]).unwrap();
            w.fwd_m = w.fwd_m.max(dist(en, (r[2], r[3])));
            let ll = crs.inverse(r[2], r[3]).unwrap();
            w.inv_deg = w.inv_deg.max(deg_diff(ll, (r[4], r[5])));
            let back = crs.inverse(en.0, en.1).unwrap();
            w.round_trip_deg = w.round_trip_deg.max(deg_diff(back, (r[4], r[5])));
        }
        report += &format!(
            "{:24} fwd {:.2e} m  inv {:.1e} deg  round trip {:.1e} deg\n",
            sec.name, w.fwd_m, w.inv_deg, w.round_trip_deg
        );
        w.check(sec.name);
    }
    eprintln!("built-in backend vs cs2cs table:\n{report}");
}

/// Through the public API as well, in whichever backend this build uses.
#[test]
fn projector_matches_the_cs2cs_table() {
    for sec in sections() {
        let p = super::Projector::new(sec.def, None).unwrap();
        for r in sec.rows.iter().step_by(7) {
            let en = p.forward(r[0], r[1]).unwrap();
            assert!(
                dist(en, (r[2], r[3])) <= FWD_TOL_M,
                "{} {r:?} {en:?}",
                sec.name
            );
            let ll = p.inverse(r[2], r[3]).unwrap();
            assert!(
                deg_diff(ll, (r[4], r[5])) <= INV_TOL_DEG,
                "{} {r:?} {ll:?}",
                sec.name
            );
        }
    }
}

/// The LAS writer's WKT (`crs_wkt1`, from PROJ with the feature, built in without), for the
/// resolved definitions this module's backends produce; the same checks as the LAS tests.
#[test]
fn las_wkt1_of_the_supported_families() {
    use crate::dataset::las::crs_wkt1;
    let w = crs_wkt1(&super::local_tmerc(48.7, 2.2)).unwrap();
    assert!(
        w.contains("Transverse_Mercator") && w.contains("48.7"),
        "{w}"
    );
    let w = crs_wkt1("EPSG:32631").unwrap();
    assert!(w.contains("UTM zone 31N"), "{w}");
    let w = crs_wkt1("EPSG:2154").unwrap();
    assert!(w.starts_with("PROJCS[\"RGF93") && w.contains("AUTHORITY[\"EPSG\",\"2154\"]"));
    assert!(crs_wkt1("not a crs").is_err());
    for sec in sections() {
        let w = crs_wkt1(sec.def).unwrap_or_else(|e| panic!("{}: {e}", sec.name));
        assert!(w.starts_with("PROJCS["), "{}: {w}", sec.name);
        if !cfg!(feature = "proj") {
            assert_eq!(w, super::builtin_wkt1(sec.def).unwrap());
        }
    }
}

#[cfg(feature = "proj")]
mod with_proj {
    use super::super::builtin::{self, Crs};
    use super::super::proj_backend::ProjBackend;
    use super::*;

    /// Compare both backends on a k × k grid over `bbox` (points the built-in backend refuses,
    /// where PROJ changes its datum shift, are skipped and counted).
    fn compare(def: &str, bbox: [f64; 4], k: usize) -> Result<(Worst, usize), String> {
        let ours = Crs::new(def)?;
        let proj = ProjBackend::new(def)?;
        let mut w = Worst::default();
        let mut refused = 0;
        let [s, west, n, mut e] = bbox;
        if e < west {
            e += 360.0;
        }
        for i in 0..k {
            for j in 0..k {
                let lat = s + (n - s) * (i as f64 + 0.5) / k as f64;
                let mut lon = west + (e - west) * (j as f64 + 0.5) / k as f64;
                if lon > 180.0 {
                    lon -= 360.0;
                }
                let Ok(en) = ours.forward(lat, lon) else {
                    refused += 1;
                    continue;
                };
                let pen = proj.forward(lat, lon)?;
                w.fwd_m = w.fwd_m.max(dist(en, pen));
                let pll = proj.inverse(pen.0, pen.1)?;
                let ll = ours.inverse(pen.0, pen.1)?;
                w.inv_deg = w.inv_deg.max(deg_diff(ll, pll));
                let back = ours.inverse(en.0, en.1)?;
                w.round_trip_deg = w.round_trip_deg.max(deg_diff(back, pll));
            }
        }
        Ok((w, refused))
    }

    #[test]
    fn builtin_matches_proj_on_the_table_grids() {
        let mut report = String::new();
        for sec in sections() {
            let (w, refused) =
                compare(sec.def, sec.bbox, 10).unwrap_or_else(|e| panic!("{}: {e}", sec.name));
            assert_eq!(refused, 0, "{}", sec.name);
            report += &format!(
                "{:24} fwd {:.2e} m  inv {:.1e} deg  round trip {:.1e} deg\n",
                sec.name, w.fwd_m, w.inv_deg, w.round_trip_deg
            );
            w.check(sec.name);
        }
        eprintln!("built-in backend vs proj backend:\n{report}");
    }

    /// The numbers of a WKT 1 text: PROJECTION name and PARAMETER values by name, SPHEROID,
    /// TOWGS84 (whitespace and AUTHORITY clauses dropped: PROJ writes several lines).
    fn wkt_numbers(w: &str) -> Vec<(String, String)> {
        // Whitespace out, and commas inside quoted names (PROJ's ellipsoid names have some).
        let mut quoted = false;
        let mut w: String = w
            .chars()
            .filter(|c| !c.is_whitespace())
            .map(|c| {
                quoted ^= c == '"';
                if quoted && c == ',' {
                    ';'
                } else {
                    c
                }
            })
            .collect();
        while let Some(i) = w.find(",AUTHORITY[") {
            let j = i + w[i..].find(']').unwrap();
            w.replace_range(i..=j, "");
        }
        let mut out = Vec::new();
        for key in ["PROJECTION[", "PARAMETER[", "SPHEROID[", "TOWGS84["] {
            for (i, _) in w.match_indices(key) {
                let body = &w[i + key.len()..];
                let fields: Vec<&str> = body[..body.find(']').unwrap()].split(',').collect();
                let (name, vals) = match key {
                    "TOWGS84[" => ("TOWGS84".to_string(), &fields[..]),
                    "SPHEROID[" => ("SPHEROID".to_string(), &fields[1..]),
                    _ => (fields[0].trim_matches('"').to_string(), &fields[1..]),
                };
                let vals: Vec<String> = vals
                    .iter()
                    .map(|v| match v.parse::<f64>() {
                        Ok(x) => format!("{x:.9}"),
                        Err(_) => panic!("{key} {v:?} in {w}"),
                    })
                    .collect();
                out.push((name, vals.join(",")));
            }
        }
        out.sort();
        out
    }

    #[test]
    fn builtin_wkt1_has_the_numbers_of_proj_wkt1() {
        for sec in sections() {
            let ours = super::super::builtin_wkt1(sec.def).unwrap();
            let proj = crate::dataset::las::crs_wkt1(sec.def).unwrap();
            // PROJ writes no TOWGS84 for an EPSG CRS; the table keeps GDAL's.
            let numbers = |w: &str| {
                let mut v = wkt_numbers(w);
                v.retain(|(k, _)| !(k == "TOWGS84" && sec.def.starts_with("EPSG:")));
                v
            };
            assert_eq!(
                numbers(&ours),
                numbers(&proj),
                "{}\n{ours}\n{proj}",
                sec.name
            );
        }
    }

    /// Codes where PROJ 9.1.1 (Debian) is wrong and the built-in backend right.
    const PROJ_DEFECTS: &[(u32, &str)] = &[(
        6996,
        "NAD83(2011) / San Francisco CS13: PROJ reads its scale factor 1.000007 as 1.000007e-06",
    )];

    /// Every EPSG code the built-in backend accepts, 4 × 4 points over its area of use.
    #[test]
    fn every_builtin_epsg_code_matches_proj() {
        let mut checked = 0;
        let mut worst = Worst::default();
        for code in 1..=u16::MAX as u32 {
            if builtin::Crs::from_epsg(code).is_err() {
                continue;
            }
            let def = format!("EPSG:{code}");
            let area = proj::Proj::new(&def)
                .ok()
                .and_then(|p| p.area_of_use().ok())
                .and_then(|(a, _)| a)
                .unwrap_or_else(|| panic!("{def}: PROJ gives no area of use"));
            let bbox = [area.south, area.west, area.north, area.east];
            let (w, _) = compare(&def, bbox, 4).unwrap_or_else(|e| panic!("{def}: {e}"));
            if let Some((_, why)) = PROJ_DEFECTS.iter().find(|(c, _)| *c == code) {
                assert!(
                    w.fwd_m > 1.0,
                    "{def} agrees with PROJ now ({why}): drop it from the list"
                );
                continue;
            }
            w.check(&def);
            worst.fwd_m = worst.fwd_m.max(w.fwd_m);
            worst.inv_deg = worst.inv_deg.max(w.inv_deg);
            worst.round_trip_deg = worst.round_trip_deg.max(w.round_trip_deg);
            checked += 1;
        }
        eprintln!(
            "{checked} EPSG codes: fwd {:.2e} m, inv {:.1e} deg, round trip {:.1e} deg",
            worst.fwd_m, worst.inv_deg, worst.round_trip_deg
        );
        assert!(checked > 1000, "{checked}");
    }
}
