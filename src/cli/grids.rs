//! `labeler grids`: map-derived ground-truth grids along a whole drive, for evaluating road
//! mappers scan by scan.

use std::io::Write;
use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use serde::Serialize;

use super::{Ctx, UsageError};
use crate::dataset;
use crate::error::Outcome;
use crate::grid::{self, Pose};
use crate::label::select::{parse_distance_m, Odometer};
use crate::motion;
use crate::pipeline;
use crate::pipeline::{load_maps, open_drive, Drive};

/// Example: `labeler grids recordings/roundabout_s7.mcap --every-scan --out out/grids`
///
/// Writes DIR/<index:06>.npy (uint8 rows × cols: 1 road, 0 not road, 255 do-not-care; layout
/// in schemas/grid.md) around the LiDAR pose of every rotation (--every-scan) or every DIST
/// travelled (--every 1m), optional PNGs, DIR/grids.csv (index, stamp_ns, pose, road cells)
/// and DIR/grids.json (CRS, layout, map). Grid size from [grid].
#[derive(Debug, Args)]
pub struct GridsArgs {
    /// Recording (ROS 2 bag).
    pub recording: PathBuf,
    /// One grid at the start of every complete rotation.
    #[arg(long, conflicts_with = "every")]
    pub every_scan: bool,
    /// One grid every DIST travelled (1m, 10m).
    #[arg(long, value_name = "DIST", value_parser = parse_distance_m)]
    pub every: Option<f64>,
    /// Map (default: the one in --maps whose extent holds the trajectory).
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// Folder of maps to choose from.
    #[arg(long, default_value = "maps")]
    pub maps: PathBuf,
    /// Also write DIR/<index:06>.png.
    #[arg(long)]
    pub png: bool,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
}

#[derive(Debug, Serialize)]
struct GridsSummary {
    recording: String,
    map: String,
    crs: String,
    grids: usize,
    rows: usize,
    cols: usize,
    resolution_m: f64,
    skipped_no_pose: u64,
    out: String,
}

pub fn run(args: GridsArgs, ctx: &Ctx) -> anyhow::Result<Outcome> {
    if !args.every_scan && args.every.is_none() {
        return Err(UsageError("grids: give --every-scan or --every DIST".into()).into());
    }
    if args.every.is_some_and(|d| d <= 0.0) {
        return Err(UsageError("grids: --every must be more than 0 m".into()).into());
    }
    let cfg = &ctx.config;
    let shown = args.recording.display().to_string();
    let maps = load_maps(&args.maps, args.map.as_deref(), cfg)?;
    let Drive {
        rec,
        inputs,
        map: chosen,
        projector,
        road,
        trajectory,
        track: samples,
    } = open_drive(&args.recording, &maps, cfg).with_context(|| shown.clone())?;

    // Poses: rotation starts, or points every DIST along the odometer.
    let mut stamps: Vec<i64> = Vec::new();
    let mut skipped_no_pose = 0u64;
    if args.every_scan {
        let mut due = |_t: i64| true;
        let mut on_scan = |scan: crate::sensor::velodyne::Scan| {
            if scan.complete {
                stamps.push(scan.start_ns);
            }
            Ok(())
        };
        // Only the rotations' starts are wanted: no point is decoded.
        let skip = crate::sensor::velodyne::SkipPoints {
            all: true,
            ..Default::default()
        };
        pipeline::decode_selected(&rec, None, &cfg.decode, &mut due, None, &skip, &mut on_scan)?;
    } else if let Some(step) = args.every {
        let odo = Odometer::new(&samples);
        let mut next = 0.0;
        for w in samples.windows(2) {
            let (Some(d0), Some(d1)) = (odo.at(w[0].0), odo.at(w[1].0)) else {
                continue;
            };
            while next <= d1 {
                if next >= d0 {
                    let f = if d1 > d0 {
                        (next - d0) / (d1 - d0)
                    } else {
                        0.0
                    };
                    stamps.push(w[0].0 + ((w[1].0 - w[0].0) as f64 * f) as i64);
                }
                next += step;
            }
        }
    }

    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create {}", args.out.display()))?;
    let spec = cfg.grid.spec();
    let mut csv =
        String::from("index,stamp_ns,east_m,north_m,yaw_rad,road_cells,dont_care_cells\n");
    let bar = super::progress_bar(Some(stamps.len() as u64), "grids", ctx);
    let mut written = 0usize;
    for t in stamps {
        bar.inc(1);
        let Some(base) = trajectory.pose_at(t) else {
            skipped_no_pose += 1;
            continue;
        };
        let lidar = motion::lidar_pose_in_map(&base, &inputs.extrinsics);
        let [east_m, north_m, _, yaw_rad] = pipeline::pose_enu_yaw(&lidar);
        let pose = Pose {
            east_m,
            north_m,
            yaw_rad,
        };
        let cells = grid::ground_truth_map(&spec, &pose, &road);
        let path = args.out.join(format!("{written:06}.npy"));
        grid::write_npy(&path, &spec, &cells)
            .with_context(|| format!("cannot write {}", path.display()))?;
        if args.png {
            let png = args.out.join(format!("{written:06}.png"));
            grid::write_png(&png, &grid::to_rgb(&spec, &cells))
                .with_context(|| format!("cannot write {}", png.display()))?;
        }
        let road_cells = cells.iter().filter(|&&c| c == 1).count();
        let dc = cells.iter().filter(|&&c| c == 255).count();
        csv.push_str(&format!(
            "{written},{t},{east_m:.3},{north_m:.3},{yaw_rad:.6},{road_cells},{dc}\n"
        ));
        written += 1;
    }
    bar.finish_and_clear();
    dataset::write_atomic(&args.out.join("grids.csv"), |w| w.write_all(csv.as_bytes()))?;
    let summary = GridsSummary {
        recording: shown,
        map: chosen.path.display().to_string(),
        crs: projector.crs().to_string(),
        grids: written,
        rows: spec.rows,
        cols: spec.cols,
        resolution_m: spec.resolution_m,
        skipped_no_pose,
        out: args.out.display().to_string(),
    };
    let json = serde_json::to_vec_pretty(&serde_json::json!({
        "summary": &summary,
        "layout": "row 0 front (x max), column 0 left (y max); 1 road, 0 not road, 255 do-not-care; \
                   grid centred on the LiDAR at the pose in grids.csv (yaw CCW from east)",
    }))?;
    dataset::write_atomic(&args.out.join("grids.json"), |w| w.write_all(&json))?;
    if ctx.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        println!(
            "grids        {} × ({} × {} at {} m) → {}",
            written, spec.rows, spec.cols, spec.resolution_m, summary.out
        );
        println!("map          {} ({})", summary.map, summary.crs);
        if skipped_no_pose > 0 {
            println!("skipped      {skipped_no_pose} without a pose");
        }
    }
    Ok(Outcome::from_lost(skipped_no_pose))
}
