use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Args, Subcommand};
use serde::Serialize;

use super::{Ctx, UsageError};
use crate::error::Outcome;
use crate::geo::Projector;
use crate::map::{self, MapFormat, RoadMap, SourceMap};

#[derive(Debug, Subcommand)]
pub enum MapCommand {
    /// Lanelets by subtype, road area in m², edge length, bounding box in lat/lon and in the CRS.
    Info(InfoArgs),
    /// Render the map's classes to a PNG (road dark grey, not road light grey, do-not-care
    /// orange, road edges black), with a JSON sidecar FILE.json giving CRS and georeference.
    Render(RenderArgs),
    /// Class and distance to the nearest road edge for points given as lat,lon in a CSV.
    Query(QueryArgs),
    /// Validate a Lanelet2 map: invalid or self-intersecting polygons, bounds in inconsistent
    /// directions, missing or unknown subtypes, dangling references, duplicate ids, nodes far
    /// outside the map, elevation jumps. Each finding: severity, element, lat/lon, what was
    /// expected. Exit 0 when clean (notes only), 3 with errors or warnings.
    Check(CheckArgs),
}

#[derive(Debug, Args)]
pub struct CheckArgs {
    #[command(flatten)]
    pub map: MapArgs,
}

/// Map file and CRS, shared by the map commands and `grid`.
#[derive(Debug, Args)]
pub struct MapArgs {
    /// Map: Lanelet2 .osm or GeoJSON .geojson/.json.
    pub map: PathBuf,
    /// Metric CRS: "utm", "local", "mgrs:<square>", or a PROJ string / EPSG code (default:
    /// [map] crs, "utm"); see [map] crs for what builds without `--features proj` cover.
    #[arg(long)]
    pub crs: Option<String>,
    /// Autoware map_projector_info.yaml whose frame the nodes' local_x/local_y are in
    /// (default: map_projector_info.yaml or <prefix>_map_projector_info.yaml beside the map).
    #[arg(long, value_name = "FILE")]
    pub projector: Option<PathBuf>,
    /// Refuse a map that needs any repair, naming every element (default: [map] strict).
    #[arg(long)]
    pub strict: bool,
}

#[derive(Debug, Args)]
pub struct InfoArgs {
    #[command(flatten)]
    pub map: MapArgs,
}

#[derive(Debug, Args)]
pub struct RenderArgs {
    #[command(flatten)]
    pub map: MapArgs,
    /// Output PNG.
    #[arg(long)]
    pub png: PathBuf,
    /// Metres per pixel (default: the map's larger side over 2000 px, at least 0.05 m).
    #[arg(long)]
    pub resolution: Option<f64>,
}

#[derive(Debug, Args)]
pub struct QueryArgs {
    #[command(flatten)]
    pub map: MapArgs,
    /// CSV with header columns lat,lon (WGS84 degrees).
    #[arg(long)]
    pub points: PathBuf,
    /// Output CSV (default stdout): the input columns plus class,distance_m.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// A map read, projected and built.
pub struct LoadedMap {
    pub source: SourceMap,
    pub projector: Projector,
    pub road: RoadMap,
    /// Every repair and skip, reader's then geometry's.
    pub repairs: Vec<map::Repair>,
}

/// Read `args.map`, resolve the CRS and build the road geometry.
pub fn load(args: &MapArgs, ctx: &Ctx) -> anyhow::Result<LoadedMap> {
    let shown = args.map.display();
    let bytes = std::fs::read(&args.map).with_context(|| format!("cannot read map {shown}"))?;
    let source = map::parse_file(
        &bytes,
        &args.map,
        &ctx.config.map.classes(),
        args.projector.as_deref(),
    )
    .with_context(|| format!("map {shown}"))?;
    if let Some((file, n)) = &source.projector_file {
        log::info!(
            "map {shown}: {n} nodes placed by local_x/local_y in the frame of {}",
            file.display()
        );
    }
    let crs = args.crs.as_deref().unwrap_or(&ctx.config.map.crs);
    let projector = Projector::new(crs, source.extent()).with_context(|| format!("map {shown}"))?;
    log::info!("map {shown}: CRS {}", projector.crs());
    let features = source
        .project(&projector)
        .with_context(|| format!("map {shown}"))?;
    let road = RoadMap::build(&features).with_context(|| {
        // Elements the reader skipped explain a map without road.
        let skipped: Vec<String> = source.repairs.iter().map(|r| r.to_string()).collect();
        if skipped.is_empty() {
            format!("map {shown}")
        } else {
            format!(
                "map {shown} (skipped while reading: {})",
                skipped.join("; ")
            )
        }
    })?;
    let mut repairs = source.repairs.clone();
    repairs.extend_from_slice(road.repairs());
    map::repair::log_all(&shown.to_string(), &repairs);
    if args.strict || ctx.config.map.strict {
        map::repair::refuse_if_any(&repairs).with_context(|| format!("map {shown}"))?;
    }
    Ok(LoadedMap {
        source,
        projector,
        road,
        repairs,
    })
}

pub fn run(cmd: MapCommand, ctx: &Ctx) -> anyhow::Result<Outcome> {
    match cmd {
        MapCommand::Info(a) => info(a, ctx),
        MapCommand::Render(a) => render(a, ctx),
        MapCommand::Query(a) => query(a, ctx),
        MapCommand::Check(a) => check(a, ctx),
    }
}

fn check(args: CheckArgs, ctx: &Ctx) -> anyhow::Result<Outcome> {
    let a = &args.map;
    let shown = a.map.display();
    let bytes = std::fs::read(&a.map).with_context(|| format!("cannot read map {shown}"))?;
    if bytes.iter().find(|b| !b.is_ascii_whitespace()) == Some(&b'{') {
        return Err(UsageError(format!("{shown}: map check reads Lanelet2 (.osm) maps")).into());
    }
    let crs = a.crs.as_deref().unwrap_or(&ctx.config.map.crs);
    let findings = map::check_file(
        &bytes,
        &a.map,
        &ctx.config.map.classes(),
        a.projector.as_deref(),
        crs,
        &map::check::CheckLimits::default(),
    )
    .with_context(|| format!("map {shown}"))?;
    let count = |s| findings.iter().filter(|f| f.severity == s).count();
    let errors = count(map::check::Severity::Error);
    let warnings = count(map::check::Severity::Warning);
    let infos = count(map::check::Severity::Info);
    let mut out = std::io::stdout().lock();
    if ctx.json {
        let v = serde_json::json!({
            "map": shown.to_string(),
            "errors": errors,
            "warnings": warnings,
            "infos": infos,
            "findings": findings,
        });
        serde_json::to_writer(&mut out, &v)?;
        writeln!(out)?;
    } else {
        for f in &findings {
            let sev = match f.severity {
                map::check::Severity::Error => "error",
                map::check::Severity::Warning => "warning",
                map::check::Severity::Info => "info",
            };
            writeln!(
                out,
                "{sev:<8}{:<16}{:<30}{:.7},{:.7}  {}; expected {}",
                f.element, f.check, f.lat_deg, f.lon_deg, f.found, f.expected
            )?;
        }
        writeln!(
            out,
            "{shown}: {errors} error(s), {warnings} warning(s), {infos} note(s)"
        )?;
    }
    Ok(if errors + warnings == 0 {
        Outcome::Ok
    } else {
        Outcome::DataLoss
    })
}

#[derive(Serialize)]
struct Info {
    map: String,
    format: MapFormat,
    crs: String,
    lanelets_by_subtype: BTreeMap<String, usize>,
    areas: usize,
    regulatory_elements: usize,
    nodes: usize,
    ways: usize,
    road_area_m2: f64,
    edge_length_m: f64,
    /// [lat_min, lon_min, lat_max, lon_max], degrees.
    bbox_latlon_deg: [f64; 4],
    /// [e_min, n_min, e_max, n_max], metres in `crs`.
    bbox_crs_m: [f64; 4],
    /// Autoware projector file that placed the nodes, when one did.
    projector_file: Option<String>,
    /// kind → element ids repaired / skipped.
    repairs: map::RepairSummary,
    /// Every repair and skip with what was found.
    repair_details: Vec<map::Repair>,
}

fn info(args: InfoArgs, ctx: &Ctx) -> anyhow::Result<Outcome> {
    let m = load(&args.map, ctx)?;
    let b = m
        .source
        .extent()
        .context("map has no features (no extent)")?;
    let info = Info {
        map: args.map.map.display().to_string(),
        format: m.source.format,
        crs: m.projector.crs().to_string(),
        lanelets_by_subtype: m.source.lanelets_by_subtype.clone(),
        areas: m.source.areas,
        regulatory_elements: m.source.regulatory_elements,
        nodes: m.source.nodes,
        ways: m.source.ways,
        road_area_m2: m.road.road_area_m2(),
        edge_length_m: m.road.edge_length_m(),
        bbox_latlon_deg: [b.lat_min_deg, b.lon_min_deg, b.lat_max_deg, b.lon_max_deg],
        bbox_crs_m: m.road.extent_m(),
        projector_file: m
            .source
            .projector_file
            .as_ref()
            .map(|(f, _)| f.display().to_string()),
        repairs: map::RepairSummary::of(&m.repairs),
        repair_details: m.repairs.clone(),
    };
    let mut out = std::io::stdout().lock();
    if ctx.json {
        serde_json::to_writer(&mut out, &info)?;
        writeln!(out)?;
    } else {
        writeln!(out, "map                  {}", info.map)?;
        writeln!(out, "format               {:?}", info.format)?;
        writeln!(out, "crs                  {}", info.crs)?;
        for (s, n) in &info.lanelets_by_subtype {
            writeln!(out, "lanelets {s:<12}{n:>8}")?;
        }
        writeln!(out, "areas                {}", info.areas)?;
        writeln!(out, "regulatory elements  {}", info.regulatory_elements)?;
        writeln!(out, "nodes / ways         {} / {}", info.nodes, info.ways)?;
        writeln!(out, "road area            {:.1} m²", info.road_area_m2)?;
        writeln!(out, "road edge length     {:.1} m", info.edge_length_m)?;
        let [a, b, c, d] = info.bbox_latlon_deg;
        writeln!(out, "bbox lat/lon         {a:.7} {b:.7} .. {c:.7} {d:.7}")?;
        let [a, b, c, d] = info.bbox_crs_m;
        writeln!(out, "bbox in crs (m)      {a:.2} {b:.2} .. {c:.2} {d:.2}")?;
        if let Some(f) = &info.projector_file {
            writeln!(out, "projector            {f} (local_x/local_y)")?;
        }
        for (side, kinds) in [
            ("repaired", &info.repairs.repaired),
            ("skipped", &info.repairs.skipped),
        ] {
            for (kind, ids) in kinds {
                let shown: Vec<&str> = ids.iter().take(5).map(String::as_str).collect();
                let more = if ids.len() > 5 {
                    format!(", … {} more", ids.len() - 5)
                } else {
                    String::new()
                };
                writeln!(
                    out,
                    "{side:<9}{kind:<19}{:>5}  {}{more}",
                    ids.len(),
                    shown.join(", ")
                )?;
            }
        }
    }
    Ok(Outcome::Ok)
}

/// Georeference written beside images and grids.
#[derive(Serialize)]
pub struct Sidecar<'a> {
    pub crs: &'a str,
    pub what: &'a str,
    pub rows: usize,
    pub cols: usize,
    pub resolution_m: f64,
    #[serde(flatten)]
    pub extra: serde_json::Value,
}

pub fn write_sidecar(path: &Path, sidecar: &Sidecar<'_>) -> anyhow::Result<PathBuf> {
    let mut name = path.as_os_str().to_owned();
    name.push(".json");
    let side = PathBuf::from(name);
    let text = serde_json::to_string_pretty(sidecar)?;
    crate::dataset::write_atomic(&side, |w| w.write_all(text.as_bytes()))
        .with_context(|| format!("cannot write {}", side.display()))?;
    Ok(side)
}

fn render(args: RenderArgs, ctx: &Ctx) -> anyhow::Result<Outcome> {
    let m = load(&args.map, ctx)?;
    let [e0, n0, e1, n1] = m.road.extent_m();
    let margin = 5.0;
    let (e0, n0, e1, n1) = (e0 - margin, n0 - margin, e1 + margin, n1 + margin);
    let res = match args.resolution {
        Some(r) if r.is_finite() && r > 0.0 => r,
        Some(r) => return Err(UsageError(format!("--resolution {r}: expected > 0 m")).into()),
        None => ((e1 - e0).max(n1 - n0) / 2000.0).max(0.05),
    };
    // Whole pixels; projection noise of a micrometre must not add a column.
    let cols = ((e1 - e0) / res - 1e-6).ceil().max(1.0) as usize;
    let rows = ((n1 - n0) / res - 1e-6).ceil().max(1.0) as usize;
    if rows * cols > 100_000_000 {
        return Err(UsageError(format!(
            "{rows} × {cols} pixels at {res} m: too large, raise --resolution"
        ))
        .into());
    }
    // Row 0 is north, column 0 west, as maps are drawn.
    let centres: Vec<[f64; 2]> = (0..rows * cols)
        .map(|i| {
            let (r, c) = (i / cols, i % cols);
            [e0 + (c as f64 + 0.5) * res, n1 - (r as f64 + 0.5) * res]
        })
        .collect();
    let mut answers = Vec::new();
    m.road.query_batch(&centres, &mut answers);
    let mut img = image::RgbImage::new(cols as u32, rows as u32);
    for (px, q) in img.pixels_mut().zip(&answers) {
        let rgb = if q.signed_distance_m.abs() <= 0.75 * res {
            [0, 0, 0]
        } else {
            crate::grid::class_rgb(q.class as u8)
        };
        *px = image::Rgb(rgb);
    }
    crate::grid::write_png(&args.png, &img)
        .with_context(|| format!("cannot write {}", args.png.display()))?;
    let side = write_sidecar(
        &args.png,
        &Sidecar {
            crs: m.projector.crs(),
            what: "map render: row 0 north, column 0 west; pixel (r, c) centre at \
                   (west_m + (c+0.5)·res, north_m − (r+0.5)·res)",
            rows,
            cols,
            resolution_m: res,
            extra: serde_json::json!({ "west_m": e0, "north_m": n1 }),
        },
    )?;
    log::info!("wrote {} and {}", args.png.display(), side.display());
    Ok(Outcome::Ok)
}

fn query(args: QueryArgs, ctx: &Ctx) -> anyhow::Result<Outcome> {
    let m = load(&args.map, ctx)?;
    let shown = args.points.display();
    let mut rdr = csv::Reader::from_path(&args.points)
        .with_context(|| format!("cannot read points {shown}"))?;
    let headers = rdr
        .headers()
        .with_context(|| format!("{shown}: header"))?
        .clone();
    let col = |name: &str| {
        headers
            .iter()
            .position(|h| h.trim().eq_ignore_ascii_case(name))
            .with_context(|| format!("{shown}: no column {name:?} in header {headers:?}"))
    };
    let (lat_col, lon_col) = (col("lat")?, col("lon")?);
    let mut records = Vec::new();
    let mut points = Vec::new();
    for (i, rec) in rdr.records().enumerate() {
        // Row numbers count the header as line 1.
        let line = i + 2;
        let rec = rec.with_context(|| format!("{shown}: line {line}"))?;
        let num = |k: usize, name: &str| -> anyhow::Result<f64> {
            let v = rec.get(k).unwrap_or("");
            v.trim()
                .parse::<f64>()
                .with_context(|| format!("{shown}: line {line}: {name} {v:?} is not a number"))
        };
        let (lat, lon) = (num(lat_col, "lat")?, num(lon_col, "lon")?);
        let (e, n) = m
            .projector
            .forward(lat, lon)
            .with_context(|| format!("{shown}: line {line}"))?;
        points.push([e, n]);
        records.push(rec);
    }
    let mut answers = Vec::new();
    m.road.query_batch(&points, &mut answers);
    let write = |w: &mut dyn Write| -> anyhow::Result<()> {
        let mut wtr = csv::Writer::from_writer(w);
        let mut h = headers.clone();
        h.push_field("class");
        h.push_field("distance_m");
        wtr.write_record(&h)?;
        for (rec, q) in records.iter().zip(&answers) {
            let mut r = rec.clone();
            r.push_field(q.class.as_str());
            r.push_field(&format!("{:.4}", q.signed_distance_m.abs()));
            wtr.write_record(&r)?;
        }
        wtr.flush()?;
        Ok(())
    };
    match &args.out {
        Some(path) => {
            crate::dataset::write_atomic(path, |w| {
                write(w).map_err(|e| std::io::Error::other(e.to_string()))
            })
            .with_context(|| format!("cannot write {}", path.display()))?;
            log::info!(
                "{} points, CRS {}, wrote {}",
                points.len(),
                m.projector.crs(),
                path.display()
            );
        }
        None => write(&mut std::io::stdout().lock())?,
    }
    Ok(Outcome::Ok)
}
