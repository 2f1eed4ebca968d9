use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use serde::Serialize;

use super::{Ctx, SensorArgs, UsageError};
use crate::dataset::{npy, pcd};
use crate::error::Outcome;
use crate::ground::eval::{parse_kitti_bin, segment_cloud, CloudOptions};
use crate::ground::{
    self, GroundConfig, GroundMethod, Method, PatchworkState, RowSource, SensorModel,
    SphericalParams,
};
use crate::pipeline;
use crate::sensor::velodyne::RangeImage;

/// Ground flags for a point cloud: a KITTI .bin (float32 x, y, z, remission), a PCD, or a
/// recording (.mcap, .db3, .pcap: one .npy per complete rotation, named by rotation index,
/// under --out as a folder). Each .npy holds one uint8 per input point, in input order
/// (1 = ground).
///
/// Methods (--method, else `[ground] method`): Patchwork++ (Lee et al. 2022) by default on
/// clouds, Chu et al. 2017 (the paper's) by default on recordings. For Chu's column walk a
/// cloud's rows come from its PCD `ring` field, else from the elevation table of --sensor,
/// else from its point order when it is laser by laser (KITTI), else from a spherical
/// projection (--rows, --fov-up, --fov-down).
#[derive(Debug, Args)]
pub struct GroundArgs {
    /// Point cloud (.bin, .pcd) or recording.
    pub file: PathBuf,
    /// Output .npy (clouds) or folder (recordings).
    #[arg(long)]
    pub out: PathBuf,
    /// Range-image rows for the spherical projection (clouds without rings).
    #[arg(long, default_value_t = 64)]
    pub rows: usize,
    /// Range-image columns for clouds (recordings use [decode] columns).
    #[arg(long, default_value_t = 2048)]
    pub cols: usize,
    /// Upper edge of the vertical field of view, degrees (spherical projection).
    #[arg(long, default_value_t = 3.0, allow_hyphen_values = true)]
    pub fov_up: f32,
    /// Lower edge of the vertical field of view, degrees (spherical projection).
    #[arg(long, default_value_t = -25.0, allow_hyphen_values = true)]
    pub fov_down: f32,
    /// Sensor origin above the ground under the vehicle, metres (KITTI: 1.73).
    #[arg(long, default_value_t = 1.73)]
    pub sensor_height: f32,
    /// Ground method, overriding `[ground] method`.
    #[arg(long, value_enum)]
    pub method: Option<GroundMethod>,
    #[command(flatten)]
    pub sensor: SensorArgs,
}

#[derive(Serialize)]
struct GroundOut {
    input: String,
    out: String,
    kind: &'static str,
    clouds: u64,
    points: u64,
    ground_points: u64,
    ground_fraction: f64,
    /// Segmentation time (organising + segment), milliseconds, over all clouds.
    segment_ms: f64,
    method: Method,
    /// How Chu's rows were found for a cloud (null for Patchwork++ and recordings).
    rows: Option<RowSource>,
    config: GroundConfig,
}

enum Kind {
    Bin,
    Pcd,
    Recording,
}

pub fn run(args: GroundArgs, ctx: &Ctx) -> anyhow::Result<Outcome> {
    if args.rows == 0 || args.rows > 1024 || args.cols == 0 || args.cols > 36000 {
        return Err(UsageError(format!(
            "--rows must be in 1–1024 and --cols in 1–36000, found {} and {}",
            args.rows, args.cols
        ))
        .into());
    }
    let fov_ok =
        args.fov_up.is_finite() && args.fov_down.is_finite() && args.fov_up > args.fov_down;
    if !fov_ok {
        return Err(UsageError(format!(
            "--fov-up ({}) must be above --fov-down ({})",
            args.fov_up, args.fov_down
        ))
        .into());
    }
    if !(args.sensor_height.is_finite() && args.sensor_height > 0.0) {
        return Err(UsageError(format!(
            "--sensor-height must be > 0 m, found {}",
            args.sensor_height
        ))
        .into());
    }
    let cfg = &ctx.config.ground;
    let choice = args.method.unwrap_or(cfg.method);
    let ext = args
        .file
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    let kind = match ext.as_deref() {
        Some("bin") => Kind::Bin,
        Some("pcd") => Kind::Pcd,
        _ => Kind::Recording,
    };
    let method = choice.resolve(match kind {
        Kind::Recording => Method::Chu,
        _ => Method::Patchwork,
    });
    let shown = args.file.display().to_string();
    let mut out = GroundOut {
        input: shown.clone(),
        out: args.out.display().to_string(),
        kind: "",
        clouds: 0,
        points: 0,
        ground_points: 0,
        ground_fraction: 0.0,
        segment_ms: 0.0,
        method,
        rows: None,
        config: cfg.clone(),
    };
    let mut state = PatchworkState::new(&cfg.patchwork);
    let mut outcome = Outcome::Ok;
    match kind {
        Kind::Bin | Kind::Pcd => {
            let sensor = match args.sensor.sensor.as_deref() {
                None => None,
                Some(s) => Some(<SensorModel as clap::ValueEnum>::from_str(s, true).map_err(
                    |_| {
                        UsageError(format!(
                            "--sensor {s:?} for a cloud: expected one of HDL-64E, VLP-32C, \
                             VLP-16, HDL-32E, OS1-64, OS1-128"
                        ))
                    },
                )?),
            };
            let bytes =
                std::fs::read(&args.file).with_context(|| format!("cannot read {shown}"))?;
            let cloud = if matches!(kind, Kind::Bin) {
                out.kind = "kitti-bin";
                let (xyz, remission) =
                    parse_kitti_bin(&bytes).map_err(|e| anyhow::anyhow!("{shown}: {e}"))?;
                Cloud {
                    xyz,
                    intensity: Some(remission),
                    ring: None,
                }
            } else {
                out.kind = "pcd";
                read_pcd(&bytes).with_context(|| shown.clone())?
            };
            let opts = CloudOptions {
                sensor,
                cols: args.cols,
                spherical: SphericalParams {
                    rows: args.rows,
                    fov_up_deg: args.fov_up,
                    fov_down_deg: args.fov_down,
                },
                sensor_height_m: args.sensor_height,
            };
            let t0 = Instant::now();
            let (flags, rows) = segment_cloud(
                cfg,
                method,
                &cloud.xyz,
                cloud.intensity.as_deref(),
                cloud.ring.as_deref(),
                &opts,
                &mut state,
            );
            out.segment_ms = t0.elapsed().as_secs_f64() * 1e3;
            out.rows = rows;
            npy::write_u8(&args.out, &[flags.len()], &flags)
                .with_context(|| format!("cannot write {}", args.out.display()))?;
            count(&mut out, &flags);
        }
        Kind::Recording => {
            out.kind = "recording";
            let dcfg = args.sensor.apply(&ctx.config.decode)?;
            std::fs::create_dir_all(&args.out)
                .with_context(|| format!("cannot create {}", args.out.display()))?;
            let bar = super::progress_bar(None, "rotations", ctx);
            let mut img: Option<RangeImage> = None;
            let mut elapsed = 0.0;
            let summary = pipeline::decode_recording(
                &args.file,
                None,
                &ctx.config.recording,
                &dcfg,
                |scan| {
                    bar.inc(1);
                    if !scan.complete {
                        return Ok(());
                    }
                    let t0 = Instant::now();
                    let im = img.get_or_insert_with(|| RangeImage::from_scan(&scan, dcfg.columns));
                    im.fill(&scan, dcfg.columns);
                    // Rotations in order: Patchwork++ adapts its thresholds along the drive.
                    let flags = ground::segment_scan_with(
                        cfg,
                        method,
                        &scan,
                        im,
                        args.sensor_height,
                        &mut state,
                    );
                    elapsed += t0.elapsed().as_secs_f64() * 1e3;
                    let path = args.out.join(format!("{:06}.npy", scan.index));
                    npy::write_u8(&path, &[flags.points.len()], &flags.points)
                        .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
                    count(&mut out, &flags.points);
                    Ok(())
                },
            )?;
            bar.finish_and_clear();
            out.segment_ms = elapsed;
            outcome = Outcome::from_lost(summary.lost());
        }
    }
    out.ground_fraction = if out.points == 0 {
        0.0
    } else {
        out.ground_points as f64 / out.points as f64
    };
    if ctx.json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        println!("input            {}", out.input);
        println!("output           {}", out.out);
        println!("clouds           {}", out.clouds);
        println!("points           {}", out.points);
        println!(
            "ground           {} ({:.1} %)",
            out.ground_points,
            100.0 * out.ground_fraction
        );
        println!("method           {}", out.method.name());
        println!("segment time     {:.2} ms", out.segment_ms);
    }
    Ok(outcome)
}

fn count(out: &mut GroundOut, flags: &[u8]) {
    out.clouds += 1;
    out.points += flags.len() as u64;
    out.ground_points += flags.iter().map(|&f| f as u64).sum::<u64>();
}

struct Cloud {
    xyz: Vec<[f32; 3]>,
    /// On 0–1 (PCD intensities above 1 are taken as 8-bit and divided by 255).
    intensity: Option<Vec<f32>>,
    ring: Option<Vec<u16>>,
}

fn read_pcd(bytes: &[u8]) -> anyhow::Result<Cloud> {
    let cloud = pcd::read_pcd(bytes)?;
    let col = |n: &str| {
        cloud
            .column(n)
            .ok_or_else(|| anyhow::anyhow!("PCD has no field {n:?}"))
    };
    let (x, y, z) = (col("x")?, col("y")?, col("z")?);
    let xyz: Vec<[f32; 3]> = (0..x.len())
        .map(|i| [x[i] as f32, y[i] as f32, z[i] as f32])
        .collect();
    let intensity = cloud.column("intensity").map(|v| {
        let scale = if v.iter().any(|&i| i > 1.0) {
            255.0
        } else {
            1.0
        };
        v.iter().map(|&i| (i / scale) as f32).collect()
    });
    let ring = cloud
        .column("ring")
        .map(|r| r.iter().map(|&r| r.clamp(0.0, 1023.0) as u16).collect());
    Ok(Cloud {
        xyz,
        intensity,
        ring,
    })
}
