//! `reloc-pdr run`: Run the pipeline on a recorded walk (PDR; with --observations, fusion).

/// Arguments of `reloc-pdr run`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn execute(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`run` is being built")
}
