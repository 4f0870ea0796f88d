//! `reloc-pdr fuse`: Replay a factor log through the incremental solver.
//!
//! Reads a factor log (`kind,i,j,z0,z1,s0,s1,robust,c`, see docs/FORMATS.md), runs one
//! incremental update per `update` row with the solver settings of its `solver` row (or of
//! `--config`), the final convergence pass at its `converge` row, writes `i,x,y` for every variable after the last update
//! and prints the timing statistics as JSON on stdout.

use std::path::PathBuf;

use anyhow::Context;
use reloc_pdr_core::fusion::factor_log::read_factor_log;
use reloc_pdr_core::fusion::replay::{replay, write_estimates};
use reloc_pdr_core::fusion::smoother::SmootherConfig;

/// Arguments of `reloc-pdr fuse`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Factor log to replay (CSV `kind,i,j,z0,z1,s0,s1,robust,c`).
    #[arg(long)]
    pub factor_log: PathBuf,
    /// Output: the estimate of every variable after the last update (CSV `i,x,y`).
    #[arg(long)]
    pub out: PathBuf,
    /// Config TOML whose `[fusion.smoother]` section sets the solver thresholds (instead of the
    /// log's `solver` row).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

#[derive(Debug, Default, serde::Deserialize)]
struct FileConfig {
    #[serde(default)]
    fusion: FusionSection,
}

#[derive(Debug, Default, serde::Deserialize)]
struct FusionSection {
    #[serde(default)]
    smoother: SmootherConfig,
}

/// Runs the subcommand.
pub fn execute(args: Args) -> anyhow::Result<()> {
    let smoother = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            let cfg: FileConfig =
                toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
            Some(cfg.fusion.smoother)
        }
        None => None,
    };
    let log = read_factor_log(&args.factor_log)?;
    let result = replay(&log.rows, &log.lines, smoother, &args.factor_log)?;
    write_estimates(&args.out, &result.estimates)?;
    println!("{}", serde_json::to_string_pretty(&result.stats)?);
    Ok(())
}
