//! IMU input: readers for the supported recording formats and resampling onto a uniform grid.
//!
//! Every reader produces raw [`ImuSample`]s on the phone's own axes (Android convention:
//! x right, y up along the screen, z out of the screen); accelerometer in m/s² including
//! gravity, gyroscope in rad/s.

use std::path::PathBuf;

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
