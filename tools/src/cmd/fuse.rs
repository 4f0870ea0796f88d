//! `reloc-pdr fuse`: Replay a factor log through the incremental solver.

/// Arguments of `reloc-pdr fuse`.
#[derive(Debug, clap::Args)]
pub struct Args {}

/// Runs the subcommand.
pub fn execute(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`fuse` is being built")
}
