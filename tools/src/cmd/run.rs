//! `reloc-pdr run`: Run the pipeline on a recorded walk (PDR; with --observations, fusion).
//!
//! PDR part: load the IMU recording (format detected or `--imu-format`, resampled at `--rate`),
//! run the streaming PDR of `reloc_pdr_core::pdr` with the config of `--config` (defaults
//! otherwise), write one trajectory CSV row per step to `--out` and optionally the TUM file of
//! `--tum`, and print a summary line to stderr. `--print-config` prints the effective config as
//! TOML and exits.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use reloc_pdr_core::imu::{self, ImuFormat, ImuRecording};
use reloc_pdr_core::pdr::{Pdr, PdrConfig};
use reloc_pdr_core::trajectory::{steps_to_tum, write_trajectory_csv, write_tum};
use reloc_pdr_core::Step;

/// Default resampling rate, Hz (the paper's 100 Hz).
pub const DEFAULT_RATE_HZ: f64 = 100.0;
/// Recordings with at least this many samples (about 1 h at 100 Hz) show a progress bar.
const PROGRESS_MIN_SAMPLES: usize = 360_000;
/// Samples processed between two progress bar updates.
const PROGRESS_CHUNK: usize = 1 << 16;

/// Arguments of `reloc-pdr run`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// IMU recording: canonical CSV, humolire folder, GetSensorData logfile or Oxford CSV.
    #[arg(long, value_name = "PATH", required_unless_present = "print_config")]
    pub imu: Option<PathBuf>,
    /// Format of --imu (csv|humolire|getsensordata|oxford); detected from the content if absent.
    #[arg(long, value_name = "F")]
    pub imu_format: Option<ImuFormat>,
    /// Rate the IMU is resampled to, Hz.
    #[arg(long, value_name = "HZ", default_value_t = DEFAULT_RATE_HZ)]
    pub rate: f64,
    /// PDR config (TOML); missing keys take their defaults.
    #[arg(long, value_name = "CFG.toml")]
    pub config: Option<PathBuf>,
    /// Print the effective PDR config as TOML and exit.
    #[arg(long)]
    pub print_config: bool,
    /// Output trajectory CSV `t,step,x,y,heading,step_length`, one row per step.
    #[arg(
        long,
        value_name = "traj.csv",
        required_unless_present = "print_config"
    )]
    pub out: Option<PathBuf>,
    /// Also write the trajectory in TUM format (`t tx ty tz qx qy qz qw`, z = 0, yaw = heading).
    #[arg(long, value_name = "PATH")]
    pub tum: Option<PathBuf>,
}

/// Runs the subcommand.
pub fn execute(args: Args) -> Result<()> {
    let config = load_config(args.config.as_deref())?;
    if args.print_config {
        print!("{}", config.to_toml()?);
        return Ok(());
    }
    let (Some(imu_path), Some(out)) = (args.imu.as_deref(), args.out.as_deref()) else {
        bail!("--imu and --out are required (unless --print-config)");
    };
    check_input_exists(imu_path, "--imu")?;
    let mut outputs = vec![("--out", out)];
    outputs.extend(args.tum.as_deref().map(|t| ("--tum", t)));
    check_outputs(&[("--imu", imu_path)], &outputs)?;
    config
        .validate_for_rate(args.rate)
        .context("--rate does not suit the PDR config")?;

    let recording = load_recording(imu_path, args.imu_format, args.rate)?;
    let steps = run_pdr_with_progress(&config, &recording)?;
    write_trajectory_csv(out, &steps)
        .with_context(|| format!("cannot write the trajectory {}", out.display()))?;
    if let Some(tum) = &args.tum {
        write_tum(tum, &steps_to_tum(&steps))
            .with_context(|| format!("cannot write the TUM trajectory {}", tum.display()))?;
    }
    eprintln!("{}", summary(&recording, &steps, out));
    Ok(())
}

/// The config of `path`, or the defaults.
///
/// # Errors
/// When the file cannot be read or is not a valid PDR config.
pub fn load_config(path: Option<&Path>) -> Result<PdrConfig> {
    match path {
        Some(p) => {
            check_input_exists(p, "--config")?;
            PdrConfig::load(p).with_context(|| format!("invalid PDR config {}", p.display()))
        }
        None => Ok(PdrConfig::default()),
    }
}

/// Fails unless `path` exists (before any work is done).
///
/// # Errors
/// Naming the option and the path.
pub fn check_input_exists(path: &Path, option: &str) -> Result<()> {
    if !path.exists() {
        bail!("{option} {}: no such file or folder", path.display());
    }
    Ok(())
}

/// Fails when an output path is an existing folder, the same as an input, or the same as another
/// output.
///
/// # Errors
/// Naming the options concerned.
pub fn check_outputs(inputs: &[(&str, &Path)], outputs: &[(&str, &Path)]) -> Result<()> {
    for (i, (name, out)) in outputs.iter().enumerate() {
        if out.is_dir() {
            bail!(
                "{name} {}: is a folder, expected a file path",
                out.display()
            );
        }
        for (other, path) in inputs.iter().chain(&outputs[..i]) {
            if same_path(out, path) {
                bail!("{name} {} is the same path as {other}", out.display());
            }
        }
    }
    Ok(())
}

fn same_path(a: &Path, b: &Path) -> bool {
    match (a.canonicalize(), b.canonicalize()) {
        (Ok(a), Ok(b)) => a == b,
        _ => a == b,
    }
}

/// Loads and resamples an IMU recording; warns when it has no gyroscope.
///
/// # Errors
/// The reader's error (file, line, field) with context.
pub fn load_recording(path: &Path, format: Option<ImuFormat>, rate: f64) -> Result<ImuRecording> {
    let recording = imu::load(path, format, rate)
        .with_context(|| format!("cannot load the IMU recording {}", path.display()))?;
    if recording.samples.is_empty() {
        bail!("{}: the IMU recording has no sample", path.display());
    }
    if !recording.has_gyro {
        eprintln!(
            "warning: {} has no gyroscope: heading is unavailable and kept at 0 (step count and \
             step length are still estimated)",
            path.display()
        );
    }
    Ok(recording)
}

/// Runs the streaming PDR over a recording, with a progress bar for long recordings.
///
/// # Errors
/// When the config does not suit the recording's rate.
pub fn run_pdr_with_progress(config: &PdrConfig, recording: &ImuRecording) -> Result<Vec<Step>> {
    let mut pdr = Pdr::new(*config, recording.rate_hz, recording.has_gyro)
        .context("the PDR config does not suit this recording")?;
    let n = recording.samples.len();
    let bar = if n >= PROGRESS_MIN_SAMPLES {
        let bar = ProgressBar::new(n as u64);
        bar.set_style(
            ProgressStyle::with_template("PDR [{bar:40}] {pos}/{len} samples ({eta})")?
                .progress_chars("=> "),
        );
        bar
    } else {
        ProgressBar::hidden()
    };
    let mut steps = Vec::new();
    for chunk in recording.samples.chunks(PROGRESS_CHUNK) {
        steps.extend(chunk.iter().filter_map(|s| pdr.push(s)));
        bar.inc(chunk.len() as u64);
    }
    bar.finish_and_clear();
    steps.extend(pdr.finish());
    Ok(steps)
}

/// One line: steps, distance, duration, source and output.
fn summary(recording: &ImuRecording, steps: &[Step], out: &Path) -> String {
    let distance: f64 = steps.iter().map(|s| s.step_length).sum();
    let duration = match (recording.samples.first(), recording.samples.last()) {
        (Some(a), Some(b)) => b.t - a.t,
        _ => 0.0,
    };
    format!(
        "run: {} steps, {distance:.1} m walked, {duration:.1} s of IMU at {} Hz from {} -> {}",
        steps.len(),
        recording.rate_hz,
        recording.source.display(),
        out.display()
    )
}
