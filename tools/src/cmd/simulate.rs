//! `reloc-pdr simulate`: generate a synthetic scenario with ground truth (rendered mapping and
//! query images, COLMAP export, IMU, markers, true steps) from a built-in or user world file.

use std::path::PathBuf;
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};

use reloc_pdr_eval::synthetic::scenario::{simulate, Progress, SimulateOptions};
use reloc_pdr_eval::synthetic::world::{WorldDescription, BUILTIN_SCENARIOS};

use super::flag_values;

/// Arguments of `reloc-pdr simulate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Built-in scenario: corridor, overcast, night or tiny.
    #[arg(long, conflicts_with = "world")]
    scenario: Option<String>,
    /// A world description file (JSON; copy one of eval/scenarios/*.json to start).
    #[arg(long)]
    world: Option<PathBuf>,
    /// Random seed (the output is a deterministic function of world, seed and size).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Output folder: new or empty (a non-empty folder is refused unless --force).
    #[arg(long, required_unless_present = "print_world")]
    out: Option<PathBuf>,
    /// Clear an earlier scenario in --out first (refused if --out holds anything else).
    #[arg(long)]
    force: bool,
    /// Image size WIDTHxHEIGHT (default: the world's camera, e.g. 640x480; the paper: 600x800).
    #[arg(long, value_parser = flag_values::image_size)]
    size: Option<(u32, u32)>,
    /// Print the built-in world description of --scenario as JSON and exit.
    #[arg(long)]
    print_world: bool,
}

/// Progress bars, one per stage.
struct Bars {
    bar: Mutex<Option<ProgressBar>>,
}

impl Progress for Bars {
    fn start(&self, stage: &str, total: usize) {
        let bar = ProgressBar::new(total as u64);
        if let Ok(style) =
            ProgressStyle::with_template("{msg:>16} [{bar:40}] {pos}/{len} {elapsed_precise}")
        {
            bar.set_style(style.progress_chars("=> "));
        }
        bar.set_message(stage.to_owned());
        if let Ok(mut b) = self.bar.lock() {
            if let Some(old) = b.take() {
                old.finish();
            }
            *b = Some(bar);
        }
    }

    fn advance(&self) {
        if let Ok(b) = self.bar.lock() {
            if let Some(bar) = b.as_ref() {
                bar.inc(1);
            }
        }
    }
}

/// Runs the subcommand.
pub fn execute(args: Args) -> anyhow::Result<()> {
    let world = match (&args.scenario, &args.world) {
        (Some(name), None) => WorldDescription::builtin(name)?,
        (None, Some(path)) => WorldDescription::from_file(path)?,
        _ => bail!(
            "give --scenario NAME ({}) or --world FILE",
            BUILTIN_SCENARIOS.join(", ")
        ),
    };
    if args.print_world {
        println!(
            "{}",
            serde_json::to_string_pretty(&world).context("serialising the world")?
        );
        return Ok(());
    }
    let out = args.out.context("--out is required")?;
    let options = SimulateOptions {
        seed: args.seed,
        size: args.size,
        out: out.clone(),
        force: args.force,
    };
    let started = Instant::now();
    let bars = Bars {
        bar: Mutex::new(None),
    };
    let summary = simulate(&world, &options, &bars).with_context(|| {
        format!(
            "generating scenario `{}` into {}",
            world.name,
            out.display()
        )
    })?;
    if let Ok(mut b) = bars.bar.lock() {
        if let Some(bar) = b.take() {
            bar.finish();
        }
    }
    println!(
        "{}: {} mapping images, {} query frames at {} Hz, {} steps, {} tags, {} 3-D points; walk {:.1} m in {:.1} s; {:.1} s",
        summary.name,
        summary.mapping_images,
        summary.query_images,
        summary.camera_stream.rate_hz,
        summary.steps,
        summary.tags,
        summary.points3d,
        summary.walk_length_m,
        summary.walk_duration_s,
        started.elapsed().as_secs_f64()
    );
    Ok(())
}
