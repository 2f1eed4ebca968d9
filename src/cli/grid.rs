use std::path::PathBuf;

use anyhow::Context;
use clap::Args;

use super::map::{load, write_sidecar, MapArgs, Sidecar};
use super::{Ctx, UsageError};
use crate::error::Outcome;
use crate::grid::{self, Pose};

/// Grid size and resolution come from the [grid] config section (80 m × 50 m at 0.2 m).
#[derive(Debug, Args)]
pub struct GridArgs {
    #[command(flatten)]
    pub map: MapArgs,
    /// Vehicle pose as LAT,LON,YAW_DEG (yaw counter-clockwise from east, degrees).
    #[arg(long, allow_hyphen_values = true)]
    pub pose: String,
    /// Output file: .npy (uint8, rows × cols) or .png; FILE.json beside it gives CRS and layout.
    #[arg(long)]
    pub out: PathBuf,
}

fn parse_pose(s: &str) -> Result<(f64, f64, f64), UsageError> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let bad = || {
        UsageError(format!(
            "--pose {s:?}: expected LAT,LON,YAW_DEG (three numbers)"
        ))
    };
    let [lat, lon, yaw] = parts.as_slice() else {
        return Err(bad());
    };
    let num = |v: &str| v.parse::<f64>().ok().filter(|x| x.is_finite());
    match (num(lat), num(lon), num(yaw)) {
        (Some(a), Some(b), Some(c)) => Ok((a, b, c)),
        _ => Err(bad()),
    }
}

pub fn run(args: GridArgs, ctx: &Ctx) -> anyhow::Result<Outcome> {
    let (lat, lon, yaw_deg) = parse_pose(&args.pose)?;
    let ext = args
        .out
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase);
    if !matches!(ext.as_deref(), Some("npy") | Some("png")) {
        return Err(UsageError(format!(
            "--out {}: expected a .npy or .png file name",
            args.out.display()
        ))
        .into());
    }
    let m = load(&args.map, ctx)?;
    let (east_m, north_m) = m.projector.forward(lat, lon).context("--pose")?;
    let pose = Pose {
        east_m,
        north_m,
        yaw_rad: yaw_deg.to_radians(),
    };
    let spec = ctx.config.grid.spec();
    let cells = grid::ground_truth(&spec, &pose, |p| m.road.query(p).class);
    let shown = args.out.display();
    if ext.as_deref() == Some("npy") {
        grid::write_npy(&args.out, &spec, &cells)
            .with_context(|| format!("cannot write {shown}"))?;
    } else {
        grid::write_png(&args.out, &grid::to_rgb(&spec, &cells))
            .with_context(|| format!("cannot write {shown}"))?;
    }
    write_sidecar(
        &args.out,
        &Sidecar {
            crs: m.projector.crs(),
            what: "ground-truth grid: row 0 front (x max), column 0 left (y max); \
                   1 road, 0 not road, 255 do-not-care",
            rows: spec.rows,
            cols: spec.cols,
            resolution_m: spec.resolution_m,
            extra: serde_json::json!({
                "pose": { "lat_deg": lat, "lon_deg": lon, "yaw_deg": yaw_deg,
                          "east_m": east_m, "north_m": north_m },
                "road_cells": cells.iter().filter(|&&c| c == 1).count(),
                "dont_care_cells": cells.iter().filter(|&&c| c == 255).count(),
            }),
        },
    )?;
    log::info!("wrote {shown} ({} × {})", spec.rows, spec.cols);
    Ok(Outcome::Ok)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose_parsing() {
        assert_eq!(parse_pose("48.7,2.2,-90").unwrap(), (48.7, 2.2, -90.0));
        assert_eq!(
            parse_pose(" 48.7 , 2.2 , 10.5 ").unwrap(),
            (48.7, 2.2, 10.5)
        );
        assert!(parse_pose("48.7,2.2").is_err());
        assert!(parse_pose("48.7,2.2,x").is_err());
        assert!(parse_pose("48.7,2.2,1,2").is_err());
        assert!(parse_pose("nan,2.2,1").is_err());
    }
}
