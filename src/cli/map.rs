use std::path::PathBuf;

use clap::{Args, Subcommand};

use super::Ctx;
use crate::error::Outcome;

#[derive(Debug, Subcommand)]
pub enum MapCommand {
    /// Lanelets by subtype, road area in m², edge length, bounding box in lat/lon and in the CRS.
    Info(InfoArgs),
    /// Render the map's classes to a PNG.
    Render(RenderArgs),
    /// Class and distance to the nearest road edge for points given as lat,lon in a CSV.
    Query(QueryArgs),
}

#[derive(Debug, Args)]
pub struct InfoArgs {
    /// Map: Lanelet2 .osm or GeoJSON .geojson/.json.
    pub map: PathBuf,
}

#[derive(Debug, Args)]
pub struct RenderArgs {
    pub map: PathBuf,
    #[arg(long)]
    pub png: PathBuf,
}

#[derive(Debug, Args)]
pub struct QueryArgs {
    pub map: PathBuf,
    /// CSV with header columns lat,lon (WGS84 degrees).
    #[arg(long)]
    pub points: PathBuf,
    /// Output CSV (default stdout): the input columns plus class,distance_m.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn run(_cmd: MapCommand, _ctx: &Ctx) -> anyhow::Result<Outcome> {
    anyhow::bail!("map: not implemented yet")
}
