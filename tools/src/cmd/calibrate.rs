//! `reloc-pdr calibrate`: Fit the Weinberg step-length coefficient K on a walk of known length.

/// Arguments of `reloc-pdr calibrate`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn execute(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`calibrate` is being built")
}
