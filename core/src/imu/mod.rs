//! IMU input: readers for the supported recording formats and resampling onto a uniform grid.
//!
//! Every reader produces raw [`ImuSample`]s on the phone's own axes (Android convention:
//! x right, y up along the screen, z out of the screen); accelerometer in m/s² including
//! gravity, gyroscope in rad/s.
//!
//! # Pipeline
//! [`load`] is the one entry point: [`detect_format`] (unless the format is given), then
//! [`read_raw`] gives a [`RawImu`] (the accelerometer and gyroscope streams as recorded, each
//! with its own, possibly irregular, timestamps), then [`resample`] interpolates both streams
//! linearly onto a uniform grid `t_k = t_0 + k / rate_hz` over the span where both exist
//! (default [`DEFAULT_RATE_HZ`]). Gaps in a raw stream are reported in [`ImuRecording::gaps`]
//! (see [`ResampleConfig`] for the rule).
//!
//! # Time
//! Times are seconds, on the clock of the recording where it has one that other files share
//! (humolire: `elapsed-time-sensor`, the clock of `references.txt`; GetSensorData: the sensor
//! timestamps shifted onto the app clock of the other lines; canonical CSV: `t` as written);
//! Oxford timestamps (boot-time nanoseconds) become seconds since the first sample.
//!
//! # Formats
//! See [`ImuFormat`] and `docs/FORMATS.md`, section "IMU input".

use std::path::{Path, PathBuf};

use crate::Result;

mod detect;
mod raw;
mod read_csv;
mod read_getsensordata;
mod read_humolire;
mod read_oxford;
mod resample;
mod text;

pub use detect::{detect_format, ImuFormat, UnknownImuFormat};
pub use raw::{RawImu, RawSample};
pub use read_csv::{write_imu_csv, CSV_HEADER};
pub use read_oxford::OXFORD_WALK_COLUMNS;
pub use resample::{resample, ResampleConfig, DEFAULT_RATE_HZ};

/// One IMU sample: time, specific force (including gravity) and angular rate, phone axes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Time, seconds.
    pub t: f64,
    /// Accelerometer, m/s², including gravity.
    pub acc: [f64; 3],
    /// Gyroscope, rad/s (zeros when the recording has no gyroscope).
    pub gyro: [f64; 3],
}

/// A stretch of a recording with no raw samples, longer than the resampler bridges silently.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gap {
    /// Time of the last sample before the gap, seconds.
    pub start: f64,
    /// Time of the first sample after the gap, seconds.
    pub end: f64,
}

/// A recording resampled onto a uniform time grid, ready for PDR.
#[derive(Debug, Clone)]
pub struct ImuRecording {
    /// The file or folder it was read from.
    pub source: PathBuf,
    /// Samples at `rate_hz`, strictly increasing times.
    pub samples: Vec<ImuSample>,
    /// Sampling rate of `samples`, Hz.
    pub rate_hz: f64,
    /// Whether the recording has a gyroscope (heading is unavailable without one).
    pub has_gyro: bool,
    /// Gaps in the raw data that were longer than a few samples (reported, not hidden).
    pub gaps: Vec<Gap>,
}

/// Reads the raw streams of `path` in `format` (no resampling).
///
/// # Errors
/// [`crate::Error::Io`] when the file or folder cannot be read, [`crate::Error::Parse`] for a
/// malformed line (naming file, 1-based line and field), [`crate::Error::Invalid`] when the
/// file is empty or has too few samples.
pub fn read_raw(path: &Path, format: ImuFormat) -> Result<RawImu> {
    match format {
        ImuFormat::Csv => read_csv::read(path),
        ImuFormat::Humolire => read_humolire::read(path),
        ImuFormat::GetSensorData => read_getsensordata::read(path),
        ImuFormat::Oxford => read_oxford::read(path),
    }
}

/// Loads an IMU recording: detects the format (unless `format` is given), reads it and
/// resamples it at `rate_hz` with the default gap rule of [`ResampleConfig`].
///
/// # Errors
/// As [`detect_format`], [`read_raw`] and [`resample`]; [`crate::Error::Config`] when
/// `rate_hz` is not a positive finite number.
pub fn load(path: &Path, format: Option<ImuFormat>, rate_hz: f64) -> Result<ImuRecording> {
    let config = ResampleConfig {
        rate_hz,
        ..ResampleConfig::default()
    };
    load_with(path, format, &config)
}

/// As [`load`], with every resampling parameter given by `config`.
///
/// # Errors
/// As [`load`].
pub fn load_with(
    path: &Path,
    format: Option<ImuFormat>,
    config: &ResampleConfig,
) -> Result<ImuRecording> {
    config.validate()?;
    let format = match format {
        Some(f) => f,
        None => detect_format(path)?,
    };
    let raw = read_raw(path, format)?;
    tracing::debug!(
        path = %path.display(),
        %format,
        acc = raw.acc.len(),
        gyro = raw.gyro.as_ref().map_or(0, Vec::len),
        "read raw IMU streams"
    );
    resample(&raw, config)
}
