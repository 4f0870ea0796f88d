//! `reloc-pdr`: the command-line tool. Thin: each subcommand turns its arguments into a library
//! configuration and calls the library; `main` only maps errors to exit codes.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod cmd;

/// Visual relocalization enhanced pedestrian dead reckoning.
#[derive(Debug, Parser)]
#[command(name = "reloc-pdr", version, about)]
struct Cli {
    /// More log output (-v info, -vv debug, -vvv trace). Logs go to stderr.
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    verbose: u8,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the pipeline on a recorded walk: PDR; with --observations or --map, fusion.
    Run(cmd::run::Args),
    /// Fit the Weinberg step-length coefficient K on a walk with markers (to their positions).
    Calibrate(cmd::calibrate::Args),
    /// Evaluate trajectories against a reference: tables and plots.
    Eval(cmd::eval::Args),
    /// Replay a factor log through the incremental solver.
    Fuse(cmd::fuse::Args),
    /// Generate a synthetic scenario with ground truth.
    Simulate(cmd::simulate::Args),
    /// Build a learned-feature map from a COLMAP model of the database images.
    BuildMap(cmd::build_map::Args),
    /// Retrieval pairs for COLMAP mapping: each image's top-K most similar others (hloc format).
    Pairs(cmd::pairs::Args),
    /// Show what a map holds.
    MapInfo(cmd::map_info::Args),
    /// Relocalize query photos against a map (hloc results format, per-query log).
    Localize(cmd::localize::Args),
    /// Recall of localization results against ground truth.
    EvalLoc(cmd::eval_loc::Args),
    /// A degraded copy of a photo stream (photos replaced, blacked out) for robustness runs.
    DegradePhotos(cmd::degrade_photos::Args),
    /// The whole pipeline on a built-in scenario: simulate, build-map, run --map, eval, report.
    Demo(cmd::demo::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    init_logging(cli.verbose);
    remove_unfinished_outputs_on_interrupt();
    let result = match cli.command {
        Command::Run(args) => cmd::run::execute(args),
        Command::Demo(args) => cmd::demo::execute(args),
        Command::Calibrate(args) => cmd::calibrate::execute(args),
        Command::Eval(args) => cmd::eval::execute(args),
        Command::Fuse(args) => cmd::fuse::execute(args),
        Command::Simulate(args) => cmd::simulate::execute(args),
        Command::BuildMap(args) => cmd::build_map::execute(args),
        Command::Pairs(args) => cmd::pairs::execute(args),
        Command::MapInfo(args) => cmd::map_info::execute(args),
        Command::Localize(args) => cmd::localize::execute(args),
        Command::EvalLoc(args) => cmd::eval_loc::execute(args),
        Command::DegradePhotos(args) => cmd::degrade_photos::execute(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {}", error_chain(&e));
            ExitCode::FAILURE
        }
    }
}

/// Exit code of a run stopped by SIGINT (Ctrl-C), SIGTERM (a scheduler's preemption) or SIGHUP.
const INTERRUPTED: i32 = 130;

/// On SIGINT, SIGTERM or SIGHUP: delete the temporary files being written (a map, a trajectory,
/// a plot), so that an interrupted run leaves no partial output beside the finished ones, and
/// exit with [`INTERRUPTED`].
fn remove_unfinished_outputs_on_interrupt() {
    let handler = || {
        let removed = reloc_pdr_core::io::remove_unfinished();
        eprintln!("interrupted: {removed} unfinished output file(s) removed");
        std::process::exit(INTERRUPTED);
    };
    if let Err(e) = ctrlc::set_handler(handler) {
        tracing::warn!("no interrupt handler ({e}): an interrupted run may leave temporary files");
    }
}

/// The error and its causes, `: `-separated as anyhow's `{:#}`, leaving out a cause the message
/// before it already ends with (the core errors print their I/O source in their own message).
fn error_chain(e: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in e.chain() {
        let part = cause.to_string();
        if text.ends_with(&part) {
            continue;
        }
        if !text.is_empty() {
            text.push_str(": ");
        }
        text.push_str(&part);
    }
    text
}

/// Quiet by default (warnings only); `-v` raises the level. `RUST_LOG` overrides.
fn init_logging(verbose: u8) {
    let level = match verbose {
        0 => "warn",
        1 => "info",
        2 => "debug",
        _ => "trace",
    };
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(level));
    tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .init();
}

#[cfg(test)]
mod tests {
    use super::error_chain;

    #[test]
    fn a_cause_already_in_the_message_is_not_repeated() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "gone");
        let core = reloc_pdr_core::Error::io("/x.tum", io);
        let e = anyhow::Error::new(core).context("reading the reference");
        assert_eq!(error_chain(&e), "reading the reference: /x.tum: gone");
        let plain = anyhow::anyhow!("inner").context("outer");
        assert_eq!(error_chain(&plain), "outer: inner");
    }
}
