//! `reloc-pdr calibrate`: Fit the Weinberg step-length coefficient K on a walk with markers.
//!
//! PDR runs with the base config (`--config` or the defaults). `--fit local` (the default,
//! `reloc_pdr_core::pdr::calibrate_k_local`): K = K_used times the robust scale of the local
//! similarities between consecutive markers (marker chord over PDR chord between the two marker
//! times), which the heading drift of PDR does not bias. `--fit similarity`
//! (`calibrate_k_similarity`): K = K_used times the scale of one robust 2-D similarity between
//! the PDR positions at the marker times and all the markers; PDR's heading drift bends the walk
//! and enters that scale (2 % on humolire `weinberg_1f`). The markers are, for a humolire folder,
//! the start position, then marker 0, 1, ...; for a marker CSV `t,x,y[,id]` its rows.
//! `--fit length` (`calibrate_k`): K = length of the polyline through the markers /
//! Σ (a_z,max − a_z,min)^(1/4) over the steps in the walked span; it comes out short where the
//! route turns between two markers (the polyline cuts the corner). The full effective config
//! with that K is written to `--out-config`; `run --config` uses it.

use std::io::Write;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use reloc_pdr_core::io::write_atomic;
use reloc_pdr_core::pdr::{
    calibrate_k, calibrate_k_local, calibrate_k_similarity, PathSegment, PdrConfig,
};
use reloc_pdr_core::Error;
use reloc_pdr_eval::reference::{load_reference, Reference, ReferenceFormat};

use super::run::{
    check_input_exists, check_outputs, load_config, run_pdr_with_progress, ImuReadArgs,
};

/// Arguments of `reloc-pdr calibrate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// IMU recording of the calibration walk (any format `run` reads).
    #[arg(long, value_name = "WALK")]
    pub imu: PathBuf,
    #[command(flatten)]
    pub imu_read: ImuReadArgs,
    /// Known path: a humolire folder (`keypoints.json` + `references.txt`) or a marker CSV
    /// `t,x,y[,id]`.
    #[arg(long, value_name = "MARKERS")]
    pub reference: PathBuf,
    /// Base PDR config (every parameter but K is kept); defaults if absent.
    #[arg(long, value_name = "CFG.toml")]
    pub config: Option<PathBuf>,
    /// Where to write the full effective config with the fitted K.
    #[arg(long, value_name = "CFG.toml")]
    pub out_config: PathBuf,
    /// How K is fitted: local similarities between consecutive markers, one similarity to all
    /// markers, or the polyline length.
    #[arg(long, value_enum, default_value_t = Fit::Local)]
    pub fit: Fit,
}

/// `--fit`: what K is fitted to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Fit {
    /// Marker positions, pair by pair: the robust scale of the similarities between consecutive
    /// markers (marker chord / PDR chord).
    Local,
    /// Marker positions: the scale of a robust 2-D similarity between PDR and the markers.
    Similarity,
    /// The polyline length through the markers.
    Length,
}

/// Runs the subcommand.
pub fn execute(args: Args) -> Result<()> {
    let base = load_config(args.config.as_deref())?;
    check_input_exists(&args.imu, "--imu")?;
    check_input_exists(&args.reference, "--reference")?;
    let mut inputs = vec![
        ("--imu", args.imu.as_path()),
        ("--reference", args.reference.as_path()),
    ];
    inputs.extend(args.config.as_deref().map(|c| ("--config", c)));
    check_outputs(&inputs, &[("--out-config", args.out_config.as_path())])?;
    args.imu_read.check_rate(&base)?;
    let reference = load_reference(&args.reference, None)
        .with_context(|| format!("cannot read the reference {}", args.reference.display()))?;
    let segments = known_path(&reference)?;

    let recording = args.imu_read.load(&args.imu)?;
    let steps = run_pdr_with_progress(&base, &recording)?;
    let markers: Vec<[f64; 3]> = reference.points.iter().map(|p| [p.t, p.x, p.y]).collect();
    let (k, description) = match args.fit {
        Fit::Length => {
            let fit = calibrate_k(&steps, base.step_length.k, &segments)
                .with_context(|| format!("cannot fit K on {}", args.imu.display()))?;
            (
                fit.k,
                format!(
                    "{} steps over {:.2} m known distance ({} segments), segment residual RMS \
                     {:.3} m",
                    fit.steps, fit.distance, fit.segments, fit.residual_rms
                ),
            )
        }
        Fit::Local => {
            let fit = calibrate_k_local(&steps, base.step_length.k, &markers)
                .with_context(|| format!("cannot fit K on {}", args.imu.display()))?;
            (
                fit.k,
                format!(
                    "local similarity scale {:.4} x K used {:.4}, {} of {} marker pairs kept, \
                     per-pair spread {:.3}",
                    fit.scale, base.step_length.k, fit.inliers, fit.pairs, fit.spread
                ),
            )
        }
        Fit::Similarity => {
            let fit = calibrate_k_similarity(&steps, base.step_length.k, &markers)
                .with_context(|| format!("cannot fit K on {}", args.imu.display()))?;
            (
                fit.k,
                format!(
                    "similarity scale {:.4} x K used {:.4}, {} of {} markers kept, residual RMS \
                     {:.3} m",
                    fit.scale, base.step_length.k, fit.inliers, fit.markers, fit.residual_rms
                ),
            )
        }
    };
    let mut config = base;
    config.step_length.k = k;
    config
        .validate()
        .context("the fitted K is not a valid step-length coefficient")?;
    write_config(&args, &config, &description)?;
    println!(
        "K = {k:.4} m/(m/s²)^(1/4): {description}; wrote {}",
        args.out_config.display()
    );
    Ok(())
}

/// The legs between consecutive reference points.
fn known_path(reference: &Reference) -> Result<Vec<PathSegment>> {
    if !matches!(
        reference.format,
        ReferenceFormat::Markers | ReferenceFormat::Humolire
    ) {
        bail!(
            "{}: calibration needs a marker CSV or a humolire folder, got a {} reference",
            reference.source.display(),
            reference.format.name()
        );
    }
    let segments = reference.path_segments();
    if segments.iter().map(|s| s.length).sum::<f64>() <= 0.0 {
        bail!(
            "{}: the known path has zero length",
            reference.source.display()
        );
    }
    Ok(segments)
}

/// Writes the effective config, with a comment saying where K comes from.
fn write_config(args: &Args, config: &PdrConfig, description: &str) -> Result<()> {
    let toml = config.to_toml()?;
    let path = &args.out_config;
    write_atomic(path, |w| {
        writeln!(
            w,
            "# PDR config written by `reloc-pdr calibrate --imu {} --reference {}`:\n\
             # K fitted ({:?}): {description}.",
            args.imu.display(),
            args.reference.display(),
            args.fit,
        )
        .and_then(|()| w.write_all(toml.as_bytes()))
        .map_err(|e| Error::io(path, e))
    })
    .with_context(|| format!("cannot write {}", path.display()))
}
