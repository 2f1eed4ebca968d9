use std::path::PathBuf;

use clap::Args;

use super::Ctx;
use crate::error::Outcome;

#[derive(Debug, Args)]
pub struct SimulateArgs {
    /// Town to simulate (see --list).
    #[arg(long)]
    pub town: Option<String>,
    /// List the towns and exit.
    #[arg(long)]
    pub list: bool,
    /// Output folder for the bag, its DBC and its truth file.
    #[arg(long, default_value = "recordings")]
    pub out: PathBuf,
    /// Output folder for the Lanelet2 map.
    #[arg(long, default_value = "maps")]
    pub maps: PathBuf,
}

pub fn run(_args: SimulateArgs, _ctx: &Ctx) -> anyhow::Result<Outcome> {
    anyhow::bail!("simulate: not implemented yet")
}
