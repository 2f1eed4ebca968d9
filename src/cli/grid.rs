use std::path::PathBuf;

use clap::Args;

use super::Ctx;
use crate::error::Outcome;

#[derive(Debug, Args)]
pub struct GridArgs {
    /// Map: Lanelet2 .osm or GeoJSON.
    pub map: PathBuf,
    /// Vehicle pose as LAT,LON,YAW_DEG (yaw counter-clockwise from east, degrees).
    #[arg(long, allow_hyphen_values = true)]
    pub pose: String,
    /// Output file: .npy (uint8) or .png.
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(_args: GridArgs, _ctx: &Ctx) -> anyhow::Result<Outcome> {
    anyhow::bail!("grid: not implemented yet")
}
