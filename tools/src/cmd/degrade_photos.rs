//! `reloc-pdr degrade-photos`: a degraded copy of a photo stream for robustness runs (photos
//! replaced by others from elsewhere on the walk, blacked out at random, or blacked out over a
//! stretch of the walk); see `reloc_pdr_eval::photo_degradation`.

use std::path::PathBuf;

use super::flag_values;
use reloc_pdr_eval::photo_degradation::{degrade_photos, DegradationConfig};

/// Arguments of `reloc-pdr degrade-photos`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The photo stream (`images.csv`, with `camera.json` beside it if the clocks differ).
    #[arg(long)]
    images: PathBuf,
    /// The phone's ground-truth TUM trajectory on the IMU clock (`query/groundtruth.tum`),
    /// which places each photo on the walk.
    #[arg(long)]
    groundtruth: PathBuf,
    /// Output folder (must not already hold an `images.csv`).
    #[arg(long)]
    out: PathBuf,
    /// Fraction of the photos replaced by a photo taken elsewhere on the walk.
    #[arg(
        long,
        value_parser = flag_values::fraction,
        allow_negative_numbers = true,
        default_value_t = 0.0
    )]
    replace: f64,
    /// Fraction of the photos blacked out, drawn from those not replaced.
    #[arg(
        long,
        value_parser = flag_values::fraction,
        allow_negative_numbers = true,
        default_value_t = 0.0
    )]
    black: f64,
    /// Black out every photo from this walked distance (metres from the start) on...
    #[arg(
        long,
        value_parser = flag_values::non_negative,
        allow_negative_numbers = true,
        requires = "blackout_length"
    )]
    blackout_start: Option<f64>,
    /// ...over this many metres.
    #[arg(
        long,
        value_parser = flag_values::positive,
        allow_negative_numbers = true,
        requires = "blackout_start"
    )]
    blackout_length: Option<f64>,
    /// A replacement photo is at least this far from the one it replaces (metres).
    #[arg(
        long,
        value_parser = flag_values::non_negative,
        allow_negative_numbers = true,
        default_value_t = 20.0
    )]
    min_distance: f64,
    /// Seed of the choice.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

/// Runs the command.
pub fn execute(args: Args) -> anyhow::Result<()> {
    let config = DegradationConfig {
        replace_fraction: args.replace,
        black_fraction: args.black,
        blackout: args.blackout_start.zip(args.blackout_length),
        min_replacement_distance_m: args.min_distance,
        seed: args.seed,
    };
    let s = degrade_photos(&args.images, &args.groundtruth, &args.out, &config)?;
    println!(
        "{}: {} photos, {} replaced by photos from elsewhere, {} blacked out at random, {} in the \
         blackout stretch (what happened to each: degradation.csv)",
        args.out.join("images.csv").display(),
        s.photos,
        s.replaced,
        s.blacked,
        s.blacked_out
    );
    Ok(())
}
