//! `reloc-pdr run`: Run the pipeline on a recorded walk (PDR; with --observations, fusion).
//!
//! PDR part: load the IMU recording (format detected or `--imu-format`, resampled at `--rate`),
//! run the streaming PDR of `reloc_pdr_core::pdr` with the config of `--config` (defaults
//! otherwise), write one trajectory CSV row per step to `--out` and optionally the TUM file of
//! `--tum`, and print a summary line to stderr. `--print-config` prints the effective config as
//! TOML and exits.
//!
//! Fusion part (`--observations OBS.csv`): PDR streams each step, as it is detected, into the
//! fusion thread of `reloc_pdr_core::fusion` together with the relocalization fixes of the file
//! (in time order); `--method pdr|dw|ours|all` selects the output (`ours` = the graph of
//! `--fusion paper|heading`, default from the config's `[fusion]` section), `--out` gets the
//! smoothed trajectory (with `all`: a folder with `pdr.csv`, `dw.csv`, `ours-paper.csv`,
//! `ours-heading.csv`), `--realtime-out` what a live user saw, `--factor-log` the paper graph's
//! factor log. The `[fusion]` section of `--config` holds the fusion tunables
//! (`--print-config --fusion M` prints it too).
//!
//! Live part (`--map map.db --images images.csv`): the live pipeline of
//! `reloc_pdr_core::live`: at each step the photo nearest in time (photo times minus the clock
//! offset of `camera.json` beside `images.csv`) is relocalized against the map by `--threads`
//! workers while PDR goes on, and every pose is fused at the step it was taken at. Outputs as
//! with `--observations`; `--observations-out` keeps every fix (accepted by the fusion or not),
//! `--photo-log` one row per photo, `--summary-json` the counts and timings.

use std::path::{Path, PathBuf};

use super::flag_values;
use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use reloc_pdr_core::fusion::config::{fusion_section_toml, split_fusion_section};
use reloc_pdr_core::fusion::factor_log::write_factor_log;
use reloc_pdr_core::fusion::{read_observations, FusionConfig, FusionModel, FusionOutput, Method};
use reloc_pdr_core::imu::{self, ImuFormat, ImuRecording};
use reloc_pdr_core::live::replay::run_with_fixes;
use reloc_pdr_core::pdr::{Pdr, PdrConfig};
use reloc_pdr_core::trajectory::{steps_to_tum, write_trajectory_csv, write_tum};
use reloc_pdr_core::Step;

/// Default resampling rate, Hz (the paper's 100 Hz).
const DEFAULT_RATE_HZ: f64 = 100.0;
/// Recordings with at least this many samples (about 1 h at 100 Hz) show a progress bar.
const PROGRESS_MIN_SAMPLES: usize = 360_000;
/// Samples processed between two progress bar updates.
const PROGRESS_CHUNK: usize = 1 << 16;

/// How an IMU recording is read (`run`, `calibrate`).
#[derive(Debug, Clone, clap::Args)]
pub struct ImuReadArgs {
    /// Format of --imu (csv|humolire|getsensordata|oxford); detected from the content if absent.
    #[arg(long, value_name = "F")]
    pub imu_format: Option<ImuFormat>,
    /// Rate the IMU is resampled to, Hz.
    #[arg(
        long,
        value_parser = flag_values::positive,
        allow_negative_numbers = true,
        value_name = "HZ",
        default_value_t = DEFAULT_RATE_HZ
    )]
    pub rate: f64,
}

impl ImuReadArgs {
    /// Fails when `config`'s filters do not suit --rate.
    ///
    /// # Errors
    /// The config's error, in the context of --rate.
    pub fn check_rate(&self, config: &PdrConfig) -> Result<()> {
        config
            .validate_for_rate(self.rate)
            .context("--rate does not suit the PDR config")?;
        Ok(())
    }

    /// Loads and resamples the IMU recording at `path`; warns when it has no gyroscope.
    ///
    /// # Errors
    /// The reader's error (file, line, field) with context.
    pub fn load(&self, path: &Path) -> Result<ImuRecording> {
        let recording = imu::load(path, self.imu_format, self.rate)
            .with_context(|| format!("cannot load the IMU recording {}", path.display()))?;
        if recording.samples.is_empty() {
            bail!("{}: the IMU recording has no sample", path.display());
        }
        if !recording.has_gyro {
            eprintln!(
                "warning: {} has no gyroscope: heading is unavailable and kept at 0 (step count \
                 and step length are still estimated)",
                path.display()
            );
        }
        Ok(recording)
    }
}

/// Arguments of `reloc-pdr run`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// IMU recording: canonical CSV, humolire folder, GetSensorData logfile or Oxford CSV.
    #[arg(long, value_name = "PATH", required_unless_present = "print_config")]
    pub imu: Option<PathBuf>,
    #[command(flatten)]
    pub imu_read: ImuReadArgs,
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
    /// Relocalization fixes (CSV `t,x,y,z,qw,qx,qy,qz,inliers`): enables fusion.
    #[arg(long, value_name = "OBS.csv")]
    pub observations: Option<PathBuf>,
    /// Graph model of `--method ours` (default: the config's `[fusion] model`).
    #[arg(long, value_name = "paper|heading")]
    pub fusion: Option<FusionModel>,
    /// Output method with --observations; `all` makes --out (and --realtime-out) folders.
    #[arg(long, value_enum, default_value_t = MethodArg::Ours)]
    pub method: MethodArg,
    /// What a live user saw: the newest state right after each update (trajectory CSV).
    #[arg(long, value_name = "PATH")]
    pub realtime_out: Option<PathBuf>,
    /// Every factor and update of the paper graph (CSV `kind,i,j,z0,z1,s0,s1,robust,c`).
    #[arg(long, value_name = "PATH")]
    pub factor_log: Option<PathBuf>,
    /// Live: relocalize the walk's photos against this map (SQLite, `build-map`) and fuse.
    #[arg(
        long,
        value_name = "map.db",
        requires = "images",
        conflicts_with = "observations"
    )]
    pub map: Option<PathBuf>,
    #[command(flatten)]
    pub live: super::run_live::LiveArgs,
}

/// `--method`: which trajectory fusion writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum MethodArg {
    /// PDR placed in the map by the first reliable fix.
    Pdr,
    /// DW-PDR/vision (dynamic weighting).
    Dw,
    /// The factor graph of `--fusion`.
    Ours,
    /// All four: pdr, dw, ours-paper, ours-heading.
    All,
}

/// Runs the subcommand.
pub fn execute(args: Args) -> Result<()> {
    let config = load_config(args.config.as_deref())?;
    if args.print_config {
        print!("{}", config.to_toml()?);
        if let Some(model) = args.fusion {
            let fusion = FusionConfig {
                model,
                ..load_fusion_config(args.config.as_deref())?
            };
            print!("\n{}", fusion_section_toml(&fusion)?);
        }
        return Ok(());
    }
    let (Some(imu_path), Some(out)) = (args.imu.as_deref(), args.out.as_deref()) else {
        bail!("--imu and --out are required (unless --print-config)");
    };
    if let Some(observations) = args.observations.as_deref() {
        return run_fusion(&args, &config, imu_path, observations, out);
    }
    if let Some(map) = args.map.as_deref() {
        return super::run_live::run_map(&args, &config, imu_path, map, out).map(|_| ());
    }
    args.live.refuse_without_map()?;
    for (flag, given) in [
        ("--fusion", args.fusion.is_some()),
        ("--method", args.method != MethodArg::Ours),
        ("--realtime-out", args.realtime_out.is_some()),
        ("--factor-log", args.factor_log.is_some()),
    ] {
        if given {
            bail!("{flag} needs --observations");
        }
    }
    check_input_exists(imu_path, "--imu")?;
    let mut outputs = vec![("--out", out)];
    outputs.extend(args.tum.as_deref().map(|t| ("--tum", t)));
    check_outputs(&[("--imu", imu_path)], &outputs)?;
    args.imu_read.check_rate(&config)?;

    let recording = args.imu_read.load(imu_path)?;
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
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read {}", p.display()))?;
            let (_, pdr_text) = split_fusion_section(&text)
                .with_context(|| format!("invalid config {}", p.display()))?;
            PdrConfig::from_toml(&pdr_text)
                .with_context(|| format!("invalid PDR config {}", p.display()))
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
    // `+ 0.0`: without steps the `f64` sum is -0.0, printed as `-0.0 m`.
    let distance = steps.iter().map(|s| s.step_length).sum::<f64>() + 0.0;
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

/// The `[fusion]` section of the config file, or the defaults.
///
/// # Errors
/// When the file cannot be read or the section is invalid.
pub fn load_fusion_config(path: Option<&Path>) -> Result<FusionConfig> {
    match path {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read {}", p.display()))?;
            let (fusion, _) = split_fusion_section(&text)
                .with_context(|| format!("invalid [fusion] section in {}", p.display()))?;
            Ok(fusion)
        }
        None => Ok(FusionConfig::default()),
    }
}

/// The methods of `--method` (and `--fusion`, default from the config).
///
/// # Errors
/// When the `[fusion]` section of the config is invalid.
pub fn fusion_setup(args: &Args) -> Result<(FusionConfig, Vec<Method>)> {
    if args.fusion.is_some() && args.method != MethodArg::Ours {
        bail!(
            "--fusion chooses the graph of --method ours: --method pdr and dw use no graph, and \
             --method all runs both"
        );
    }
    let mut fusion = load_fusion_config(args.config.as_deref())?;
    if let Some(model) = args.fusion {
        fusion.model = model;
    }
    let ours = ours_method(fusion.model);
    let methods = match args.method {
        MethodArg::Pdr => vec![Method::Pdr],
        MethodArg::Dw => vec![Method::Dw],
        MethodArg::Ours => vec![ours],
        MethodArg::All => vec![Method::Pdr, Method::Dw, Method::Paper, Method::Heading],
    };
    Ok((fusion, methods))
}

/// The graph method of a fusion model.
pub fn ours_method(model: FusionModel) -> Method {
    match model {
        FusionModel::Paper => Method::Paper,
        FusionModel::Heading => Method::Heading,
    }
}

/// Checks the output options of a fusion run (before any work): `--tum` only with one
/// method, `--factor-log` only with the paper graph, no output on an input.
///
/// # Errors
/// Naming the options concerned.
pub fn check_fusion_outputs(
    args: &Args,
    methods: &[Method],
    inputs: &[(&str, &Path)],
    out: &Path,
    extra: &[(&str, &Path)],
) -> Result<()> {
    let all = args.method == MethodArg::All;
    if args.factor_log.is_some() && !methods.contains(&Method::Paper) {
        bail!("--factor-log records the paper graph: use --fusion paper or --method all");
    }
    if all && args.tum.is_some() {
        bail!("--tum takes one trajectory: use it with a single --method");
    }
    let mut files: Vec<(&str, &Path)> = Vec::new();
    if !all {
        files.push(("--out", out));
        files.extend(args.realtime_out.as_deref().map(|p| ("--realtime-out", p)));
    }
    files.extend(args.tum.as_deref().map(|p| ("--tum", p)));
    files.extend(args.factor_log.as_deref().map(|p| ("--factor-log", p)));
    files.extend_from_slice(extra);
    check_outputs(inputs, &files)
}

/// PDR streamed into the fusion thread with the fixes of `observations`; writes the outputs.
fn run_fusion(
    args: &Args,
    config: &PdrConfig,
    imu_path: &Path,
    observations: &Path,
    out: &Path,
) -> Result<()> {
    check_input_exists(observations, "--observations")?;
    args.live.refuse_without_map()?;
    let (fusion, methods) = fusion_setup(args)?;
    let inputs = [("--imu", imu_path), ("--observations", observations)];
    check_fusion_outputs(args, &methods, &inputs, out, &[])?;
    args.imu_read.check_rate(config)?;

    let obs = read_observations(observations)
        .with_context(|| format!("cannot read the observations {}", observations.display()))?;
    let recording = args.imu_read.load(imu_path)?;
    let output = run_with_fixes(
        &recording,
        config,
        &fusion,
        &methods,
        args.factor_log.is_some(),
        obs.fixes,
    )
    .context("fusion failed")?;
    write_fusion_outputs(args, out, &output)?;
    let c = output.summary.fixes;
    eprintln!(
        "run: {} steps; observations {}: {} rows dropped as unusable, {} fixes read, {} unreliable \
         (inliers <= {}), {} attached, dropped: {} before the first step, {} after the last, \
         {} far from any step, {} before the map frame",
        output.summary.steps,
        observations.display(),
        obs.dropped.len(),
        c.received,
        c.unreliable,
        fusion.min_inliers,
        c.attached,
        c.before_first_step,
        c.after_last_step,
        c.far_from_steps,
        output.summary.before_map_frame
    );
    Ok(())
}

/// Writes the trajectories of every method (a folder with `--method all`), the live output,
/// the TUM file and the factor log; one line per method on stderr.
///
/// # Errors
/// When a file cannot be written.
pub fn write_fusion_outputs(args: &Args, out: &Path, output: &FusionOutput) -> Result<()> {
    let all = args.method == MethodArg::All;
    for m in &output.methods {
        let (smoothed, realtime) = if all {
            let name = format!("{}.csv", m.method.label());
            (
                out.join(&name),
                args.realtime_out.as_ref().map(|d| d.join(&name)),
            )
        } else {
            (out.to_path_buf(), args.realtime_out.clone())
        };
        write_trajectory_csv(&smoothed, &m.smoothed)
            .with_context(|| format!("cannot write {}", smoothed.display()))?;
        if let Some(rt) = realtime {
            write_trajectory_csv(&rt, &m.realtime)
                .with_context(|| format!("cannot write {}", rt.display()))?;
        }
        if let (Some(tum), false) = (&args.tum, all) {
            write_tum(tum, &steps_to_tum(&m.smoothed))
                .with_context(|| format!("cannot write the TUM trajectory {}", tum.display()))?;
        }
        let mut micros = m.update_micros.clone();
        micros.sort_by(f64::total_cmp);
        let median = micros.get(micros.len() / 2).copied().unwrap_or(0.0);
        eprintln!(
            "fuse {}: {} states, {} fixes used, {} gated out, {} robust factors at zero weight, \
             {} re-acquisitions, median update {median:.1} us -> {}",
            m.method.label(),
            m.smoothed.len(),
            m.fixes_used,
            m.fixes_gated,
            m.fixes_rejected,
            m.reacquisitions,
            smoothed.display()
        );
    }
    if let (Some(path), Some(rows)) = (&args.factor_log, &output.factor_log) {
        write_factor_log(path, rows)
            .with_context(|| format!("cannot write the factor log {}", path.display()))?;
    }
    Ok(())
}
