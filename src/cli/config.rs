use clap::Args;

use super::Ctx;
use crate::config::Config;
use crate::error::Outcome;

/// Example: `labeler config --default > my.toml`
///
/// Prints the configuration in effect (built-in defaults, overridden by ./labeler.toml or
/// --config) as TOML; with --json as JSON.
#[derive(Debug, Args)]
pub struct ConfigArgs {
    /// Print the built-in defaults, ignoring any config file.
    #[arg(long)]
    pub default: bool,
}

pub fn run(args: ConfigArgs, ctx: &Ctx) -> anyhow::Result<Outcome> {
    let config = if args.default {
        Config::default()
    } else {
        ctx.config.clone()
    };
    if ctx.json {
        println!("{}", serde_json::to_string_pretty(&config)?);
    } else {
        print!("{}", toml::to_string(&config)?);
    }
    Ok(Outcome::Ok)
}
