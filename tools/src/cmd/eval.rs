//! `reloc-pdr eval`: evaluate trajectories against a reference; writes `metrics.json`,
//! `table.{md,csv,tex}` and plots (PNG + SVG) into `--out`, prints the Markdown table.

use std::path::PathBuf;

use super::flag_values;
use anyhow::{bail, Context};
use clap::ValueEnum;
use reloc_pdr_core::trajectory::STANDSTILL_S;
use reloc_pdr_eval::align::AlignMode;
use reloc_pdr_eval::associate::{Association, DEFAULT_END_HOLD_S, EVO_DEFAULT_MAX_TIME_DIFF_S};
use reloc_pdr_eval::estimate::load_estimate;
use reloc_pdr_eval::evaluate::{evaluate, EvalConfig};
use reloc_pdr_eval::metrics::ErrorDims;
use reloc_pdr_eval::reference::{load_reference, ReferenceFormat};
use reloc_pdr_eval::sync::{spike_offset_from_files, SpikeConfig};
use reloc_pdr_eval::{plot, report};

/// Reference file formats.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum RefFormatArg {
    /// CSV `t,x,y[,id]`.
    Markers,
    /// humolire folder (`keypoints.json` + `references.txt`).
    Humolire,
    /// `POSI` lines of a GetSensorData logfile.
    Getsensordata,
    /// TUM trajectory.
    Tum,
}

/// Alignments.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum AlignArg {
    /// No alignment.
    None,
    /// Start position + heading of the first reference segment (PDR in its own frame).
    Start,
    /// Horizontal rigid Umeyama fit (evo -a, 2-D).
    Se2,
    /// Horizontal similarity Umeyama fit (evo -as, 2-D).
    Sim2,
    /// 3-D rigid Umeyama fit (evo -a).
    Se3,
    /// 3-D similarity Umeyama fit (evo -as).
    Sim3,
}

/// Associations.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum AssociateArg {
    /// Interpolate the estimate linearly at each reference time.
    Interpolate,
    /// Nearest timestamps within --t-max-diff (evo).
    Nearest,
}

/// Error components.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum ErrorsArg {
    /// x, y (the paper's horizontal error).
    Horizontal,
    /// x, y, z (TUM references).
    #[value(name = "3d")]
    Full3d,
}

/// Arguments of `reloc-pdr eval`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Reference: marker CSV, humolire folder, GetSensorData logfile (POSI lines) or TUM file.
    #[arg(long)]
    reference: PathBuf,
    /// Reference format (detected from the content when omitted).
    #[arg(long, value_enum)]
    reference_format: Option<RefFormatArg>,
    /// Estimate to evaluate: trajectory CSV or TUM (repeatable).
    #[arg(long = "estimate", required = true)]
    estimates: Vec<PathBuf>,
    /// Label of each estimate, in the order of --estimate (default: file stem).
    #[arg(long = "label")]
    labels: Vec<String>,
    /// Alignment of each estimate onto the reference.
    #[arg(long, value_enum, default_value = "none")]
    align: AlignArg,
    /// Association of estimate and reference points.
    #[arg(long, value_enum, default_value = "interpolate")]
    associate: AssociateArg,
    /// With --associate nearest: maximum time difference of a pair, seconds (evo --t_max_diff;
    /// default 0.01).
    #[arg(long, value_parser = flag_values::positive, allow_negative_numbers = true)]
    t_max_diff: Option<f64>,
    /// With --associate interpolate: a reference time at most this long after an estimate's last
    /// point takes that last position, seconds [default: 1 for marker references, 0 for TUM].
    #[arg(long, value_parser = flag_values::non_negative, allow_negative_numbers = true)]
    end_hold: Option<f64>,
    /// Error components.
    #[arg(long, value_enum, default_value = "horizontal")]
    errors: ErrorsArg,
    /// Phone IMU recording whose first acceleration spike is aligned with --sync-reference-accel.
    #[arg(
        long,
        requires = "sync_reference_accel",
        conflicts_with = "time_offset"
    )]
    sync_accel: Option<PathBuf>,
    /// Reference recorder's IMU recording (e.g. the LiDAR's built-in IMU).
    #[arg(long, requires = "sync_accel")]
    sync_reference_accel: Option<PathBuf>,
    /// Seconds added to the estimate times to get reference times.
    #[arg(long, value_parser = flag_values::finite, allow_negative_numbers = true)]
    time_offset: Option<f64>,
    /// The estimates are a phone held this far ahead of the walker and the reference is the
    /// walker's body (marker points passed on foot): estimate points are moved back by it along
    /// their direction of motion before comparing, metres.
    #[arg(
        long,
        value_parser = flag_values::non_negative,
        allow_negative_numbers = true,
        default_value_t = 0.0
    )]
    phone_ahead: f64,
    /// A per-step trajectory (CSV) stands still where two steps are more than this apart: the
    /// position is held until one step period before the later step, seconds (0: interpolate
    /// across the pause).
    #[arg(
        long,
        value_parser = flag_values::non_negative,
        allow_negative_numbers = true,
        default_value_t = STANDSTILL_S
    )]
    standstill: f64,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
}

/// Runs the subcommand.
pub fn execute(args: Args) -> anyhow::Result<()> {
    match args.associate {
        AssociateArg::Interpolate if args.t_max_diff.is_some() => {
            bail!(
                "--t-max-diff applies to --associate nearest (interpolate pairs every reference \
                 time)"
            )
        }
        AssociateArg::Nearest if args.end_hold.is_some() => {
            bail!("--end-hold applies to --associate interpolate")
        }
        _ => {}
    }
    if !args.labels.is_empty() && args.labels.len() != args.estimates.len() {
        bail!(
            "{} --label for {} --estimate: give one label per estimate, in the same order",
            args.labels.len(),
            args.estimates.len()
        );
    }
    let format = args.reference_format.map(|f| match f {
        RefFormatArg::Markers => ReferenceFormat::Markers,
        RefFormatArg::Humolire => ReferenceFormat::Humolire,
        RefFormatArg::Getsensordata => ReferenceFormat::GetSensorData,
        RefFormatArg::Tum => ReferenceFormat::Tum,
    });
    let reference = load_reference(&args.reference, format).context("reading the reference")?;
    let estimates = args
        .estimates
        .iter()
        .enumerate()
        .map(|(k, p)| load_estimate(p, args.labels.get(k).cloned()))
        .collect::<Result<Vec<_>, _>>()
        .context("reading an estimate")?;
    let time_offset_s = match (&args.sync_accel, &args.sync_reference_accel) {
        (Some(phone), Some(rf)) => {
            let off = spike_offset_from_files(phone, rf, &SpikeConfig::default())
                .context("time sync by acceleration spike")?;
            tracing::info!(offset_s = off, "time offset from acceleration spikes");
            off
        }
        _ => args.time_offset.unwrap_or(0.0),
    };
    let cfg = EvalConfig {
        align: match args.align {
            AlignArg::None => AlignMode::None,
            AlignArg::Start => AlignMode::Start,
            AlignArg::Se2 => AlignMode::Se2,
            AlignArg::Sim2 => AlignMode::Sim2,
            AlignArg::Se3 => AlignMode::Se3,
            AlignArg::Sim3 => AlignMode::Sim3,
        },
        association: match args.associate {
            AssociateArg::Interpolate => Association::Interpolate,
            AssociateArg::Nearest => Association::Nearest,
        },
        max_time_diff_s: args.t_max_diff.unwrap_or(EVO_DEFAULT_MAX_TIME_DIFF_S),
        end_hold_s: args.end_hold.unwrap_or(match reference.format {
            ReferenceFormat::Tum => 0.0,
            _ => DEFAULT_END_HOLD_S,
        }),
        time_offset_s,
        errors: match args.errors {
            ErrorsArg::Horizontal => ErrorDims::Horizontal,
            ErrorsArg::Full3d => ErrorDims::Full3d,
        },
        phone_ahead_m: args.phone_ahead,
        standstill_s: args.standstill,
    };
    let ev = evaluate(&reference, &estimates, &cfg)?;
    report::write_reports(&ev, &args.out)?;
    plot::write_plots(&ev, &args.out)?;
    print!("{}", report::table_markdown(&ev));
    Ok(())
}
