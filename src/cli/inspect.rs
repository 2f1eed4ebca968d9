use std::path::PathBuf;

use clap::Args;

use super::Ctx;
use crate::error::Outcome;

#[derive(Debug, Args)]
pub struct InspectArgs {
    /// Recording: ROS 2 bag (.mcap, .db3 or its folder with metadata.yaml), .pcap or .pcapng.
    pub file: PathBuf,
}

pub fn run(_args: InspectArgs, _ctx: &Ctx) -> anyhow::Result<Outcome> {
    anyhow::bail!("inspect: not implemented yet")
}
