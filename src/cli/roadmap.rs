//! `labeler roadmap`: the evidential road-grid mapper over a whole recording (paper section 7):
//! per rotation, the mass sources' per-point masses fused by Dempster's rule, projected into a
//! ScanGrid, conflict analysis against the RoadGrid, road-object clustering, and accumulation
//! with CAN odometry.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use serde::Serialize;

use super::Ctx;
use crate::dataset;
use crate::error::Outcome;
use crate::evidential::mapper::{self, GridObject};
use crate::evidential::source::MassSource;
use crate::motion;
use crate::pipeline::{self, roadmap::MappedRotation, roadmap::RoadMapping};
use crate::recording;
use crate::sensor::velodyne::Scan;
use crate::sources::load_source;

/// Example: `labeler roadmap recordings/roundabout_s7.mcap --models cart.json,sph.json,int.json --out out/roadmap --png`
///
/// Writes DIR/roadgrid/<index:06>.npy (float32 rows × cols × 5: m_road, m_not_road, m_omega,
/// points, observed; schemas/roadmap.md), optional DIR/png/<index:06>.png (m(R), m(¬R), m(Ω),
/// clusters), DIR/objects.jsonl (one road object per line), DIR/roadmap.csv (one row per
/// rotation: index, stamp_ns, odometry pose, points, objects, file) and DIR/roadmap.json. The
/// grid follows the LiDAR, odometry is an EKF on CAN speed and yaw rate only (no GNSS), as in
/// the paper. Grid and conflict settings from [mapper].
#[derive(Debug, Args)]
pub struct RoadmapArgs {
    /// Recording (ROS 2 bag).
    pub recording: PathBuf,
    /// Mass sources, comma-separated (model files from `labeler classify train`); their
    /// per-point masses are fused by Dempster's rule. One model is allowed.
    #[arg(long, value_delimiter = ',', required = true)]
    pub models: Vec<PathBuf>,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write DIR/png/<index:06>.png.
    #[arg(long)]
    pub png: bool,
    /// Skip the rotations that start before this many seconds into the recording.
    #[arg(long, value_name = "S", default_value_t = 0.0)]
    pub start: f64,
    /// Stop after this many seconds of recording (default: to the end).
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Also write DIR/roadmap.mcap for Foxglove: per rotation the road grid (m_road,
    /// m_not_road, m_omega) as foxglove.Grid, the road objects as foxglove.SceneUpdate cubes
    /// and the odometry as foxglove.FrameTransform.
    #[arg(long)]
    pub foxglove: bool,
}

#[derive(Debug, Default, Serialize)]
struct RoadmapSummary {
    recording: String,
    models: Vec<String>,
    rotations: u64,
    partial_rotations: u64,
    mapped: u64,
    objects: u64,
    rows: usize,
    cols: usize,
    resolution_m: f64,
    speed_messages: usize,
    yaw_rate_messages: usize,
    mean_points_used: f64,
    mean_conflict: f64,
    ms_per_scan_masses: f64,
    ms_per_scan_mapper: f64,
    out: String,
}

/// One object of one rotation, as a line of objects.jsonl.
#[derive(Serialize)]
struct ObjectLine<'a> {
    index: u64,
    stamp_ns: i64,
    #[serde(flatten)]
    object: &'a GridObject,
}

pub fn run(args: RoadmapArgs, ctx: &Ctx) -> anyhow::Result<Outcome> {
    let cfg = &ctx.config;
    let shown = args.recording.display().to_string();
    let sources: Vec<Box<dyn MassSource>> = args
        .models
        .iter()
        .map(|p| load_source(p).with_context(|| format!("cannot load model {}", p.display())))
        .collect::<anyhow::Result<_>>()?;
    let rec =
        recording::open_with(&args.recording, &cfg.recording).with_context(|| shown.clone())?;
    let inputs = motion::read_inputs(&rec, &cfg.motion, &cfg.vehicles, None)
        .with_context(|| shown.clone())?;
    if inputs.speeds.is_empty() {
        anyhow::bail!(
            "{shown}: no speed messages (CAN or TwistStamped): the mapper's odometry needs them"
        );
    }
    let mcfg = &cfg.mapper;
    let spec = mcfg.spec();
    let mut mapping = RoadMapping::new(mcfg, &sources, &inputs, cfg.decode.columns);

    let grid_dir = args.out.join("roadgrid");
    let png_dir = args.out.join("png");
    std::fs::create_dir_all(&grid_dir)
        .with_context(|| format!("cannot create {}", grid_dir.display()))?;
    if args.png {
        std::fs::create_dir_all(&png_dir)
            .with_context(|| format!("cannot create {}", png_dir.display()))?;
    }
    let mut csv = String::from(
        "index,stamp_ns,odom_x_m,odom_y_m,odom_yaw_rad,points,objects,conflict_mean,file\n",
    );
    let mut objects_jsonl = Vec::<u8>::new();
    let mut s = RoadmapSummary {
        recording: shown.clone(),
        models: sources.iter().map(|m| m.name().to_string()).collect(),
        rows: spec.rows,
        cols: spec.cols,
        resolution_m: spec.resolution_m,
        speed_messages: inputs.speeds.len(),
        yaw_rate_messages: inputs.yaw_rates.len(),
        out: args.out.display().to_string(),
        ..Default::default()
    };
    let bar = super::progress_bar(None, "roadmap", ctx);
    let mut first_ns: Option<i64> = None;
    let (mut sum_used, mut sum_conflict) = (0f64, 0f64);
    let mut write_err: Option<anyhow::Error> = None;

    let fx = if args.foxglove {
        Some(crate::dataset::foxglove::RoadmapFoxglove::create(
            &args.out.join("roadmap.mcap"),
        )?)
    } else {
        None
    };
    let mut on_scan = |scan: Scan| -> Result<(), String> {
        s.rotations += 1;
        let t0 = *first_ns.get_or_insert(scan.start_ns);
        let since_s = (scan.start_ns - t0) as f64 * 1e-9;
        if !scan.complete {
            s.partial_rotations += 1;
            return Ok(());
        }
        if since_s < args.start || args.duration.is_some_and(|d| since_s >= args.start + d) {
            return Ok(());
        }
        bar.inc(1);
        let MappedRotation { report, pose } = mapping.step(&scan);
        let grid = mapping.mapper();
        if let Some(fx) = &fx {
            fx.rotation(scan.start_ns, grid.road_grid(), &report.objects, pose);
        }

        let index = s.mapped;
        let name = format!("{index:06}");
        let file = format!("roadgrid/{name}.npy");
        let res = (|| -> anyhow::Result<()> {
            let path = args.out.join(&file);
            mapper::write_road_grid_npy(&path, grid.road_grid())
                .with_context(|| format!("cannot write {}", path.display()))?;
            if args.png {
                let path = png_dir.join(format!("{name}.png"));
                let img = mapper::road_grid_png(grid.road_grid(), grid.cluster_map());
                crate::grid::write_png(&path, &img)
                    .with_context(|| format!("cannot write {}", path.display()))?;
            }
            for o in &report.objects {
                serde_json::to_writer(
                    &mut objects_jsonl,
                    &ObjectLine {
                        index,
                        stamp_ns: scan.start_ns,
                        object: o,
                    },
                )?;
                objects_jsonl.push(b'\n');
            }
            Ok(())
        })();
        if let Err(e) = res {
            let msg = format!("{e:#}");
            write_err = Some(e);
            return Err(msg);
        }
        csv.push_str(&format!(
            "{index},{},{:.3},{:.3},{:.6},{},{},{:.6},{file}\n",
            scan.start_ns,
            pose[0],
            pose[1],
            pose[2],
            report.points_used,
            report.objects.len(),
            report.conflict_mean
        ));
        s.mapped += 1;
        s.objects += report.objects.len() as u64;
        sum_used += report.points_used as f64;
        sum_conflict += report.conflict_mean;
        Ok(())
    };
    let decoded = pipeline::decode_opened(&rec, None, &cfg.decode, &mut on_scan);
    bar.finish_and_clear();
    if let Some(e) = write_err {
        return Err(e);
    }
    if let Some(fx) = fx {
        fx.finish()?;
    }
    let decoded = decoded.with_context(|| shown.clone())?;
    if s.mapped == 0 {
        anyhow::bail!("{shown}: no complete rotation in the requested span: nothing mapped");
    }
    let n = s.mapped as f64;
    s.mean_points_used = sum_used / n;
    s.mean_conflict = sum_conflict / n;
    s.ms_per_scan_masses = mapping.seconds_masses * 1e3 / n;
    s.ms_per_scan_mapper = mapping.seconds_mapper * 1e3 / n;
    dataset::write_atomic(&args.out.join("objects.jsonl"), |w| {
        w.write_all(&objects_jsonl)
    })?;
    dataset::write_atomic(&args.out.join("roadmap.csv"), |w| {
        w.write_all(csv.as_bytes())
    })?;
    let json = serde_json::to_vec_pretty(&serde_json::json!({
        "summary": &s,
        "mapper": mcfg,
        "layout": "roadgrid/*.npy float32 rows × cols × 5 (m_road, m_not_road, m_omega, points, observed); \
                   row 0 front (x max), column 0 left (y max); grid centred on the LiDAR at the rotation start",
    }))?;
    dataset::write_atomic(&args.out.join("roadmap.json"), |w| w.write_all(&json))?;
    if ctx.json {
        println!("{}", serde_json::to_string(&s)?);
    } else {
        println!(
            "mapped       {} rotations ({} partial skipped) → {}",
            s.mapped, s.partial_rotations, s.out
        );
        println!("models       {}", s.models.join(" ⊕ "));
        println!(
            "objects      {} ({:.2} per rotation)",
            s.objects,
            s.objects as f64 / n
        );
        println!(
            "points       {:.0} per rotation in the grid; mean conflict {:.4}",
            s.mean_points_used, s.mean_conflict
        );
        println!(
            "time         masses {:.1} ms, mapper {:.1} ms per rotation",
            s.ms_per_scan_masses, s.ms_per_scan_mapper
        );
    }
    Ok(Outcome::from_lost(decoded.lost()))
}
