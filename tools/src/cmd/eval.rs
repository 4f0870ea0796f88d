//! `reloc-pdr eval`: Evaluate trajectories against a reference: tables and plots.

/// Arguments of `reloc-pdr eval`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn execute(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`eval` is being built")
}
