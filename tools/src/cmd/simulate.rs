//! `reloc-pdr simulate`: Generate a synthetic scenario with ground truth.

/// Arguments of `reloc-pdr simulate`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn execute(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`simulate` is being built")
}
