use std::path::PathBuf;

use clap::Args;

use super::Ctx;
use crate::error::Outcome;

#[derive(Debug, Args)]
pub struct DecodeArgs {
    /// Recording: ROS 2 bag (.mcap, .db3 or its folder), .pcap or .pcapng.
    pub file: PathBuf,
    /// Output folder; files are named <index:06>.npy / <index:06>.pcd.
    #[arg(long)]
    pub out: PathBuf,
}

pub fn run(_args: DecodeArgs, _ctx: &Ctx) -> anyhow::Result<Outcome> {
    anyhow::bail!("decode: not implemented yet")
}
