//! PDR parameters: every threshold of section III-A of the paper, read from TOML.
//!
//! The file has four sections, each optional (missing keys take their default):
//!
//! ```toml
//! [attitude]
//! alignment_s = 2.0          # s: start of the walk used to estimate gravity (roll, pitch)
//!
//! [step_detection]
//! cutoff_hz = 3.0            # Hz: 4th-order Butterworth low-pass on |a|
//! delta_min = 0.4            # m/s²: eq. 1 lower bound on |a_m - g| at a peak
//! delta_max = 15.0           # m/s²: eq. 1 upper bound on |a_m - g| at a peak
//! min_step_interval_s = 0.38 # s: eq. 1 δt, minimum time between accepted peaks
//! peak_window_s = 0.6        # s: sliding window of the local-maximum check
//!
//! [step_length]
//! k = 0.5109                 # Weinberg K (eq. 2), m / (m/s²)^(1/4)
//! vertical_cutoff_hz = 3.0   # Hz: low-pass on the vertical acceleration of eq. 2
//!
//! [heading]
//! mode = "peak"              # peak | step | stride: yaw at the peak, or mean over the step/stride
//! ```
//!
//! The defaults are tuned on the shared data (humolire user 1 walks, Oxford step counter user 1
//! and the foot-switch recording) with one configuration for all recordings; `k` is the value
//! fitted by `reloc-pdr calibrate` on `humolire/user1/weinberg_1f`.

use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// All PDR parameters.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PdrConfig {
    /// Initial attitude from gravity.
    pub attitude: AttitudeConfig,
    /// Step detection: low-pass filter and the multi-threshold peak rule (eq. 1).
    pub step_detection: StepDetectionConfig,
    /// Step length: Weinberg model (eq. 2).
    pub step_length: StepLengthConfig,
    /// Step heading: which yaw of the attitude a step takes.
    pub heading: HeadingConfig,
}

/// Which yaw a step takes as its heading.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum HeadingMode {
    /// The yaw of the attitude at the step's peak (the paper's PDR): body sway at the peak
    /// becomes heading noise.
    Peak,
    /// The circular mean of the yaw over the samples since the previous step's peak (the
    /// interval the step's displacement covers).
    Step,
    /// The circular mean of the yaw over the last two steps (one stride, left and right: the
    /// body's sway has the period of a stride and averages out over it).
    Stride,
}

impl std::str::FromStr for HeadingMode {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        match s {
            "peak" => Ok(HeadingMode::Peak),
            "step" => Ok(HeadingMode::Step),
            "stride" => Ok(HeadingMode::Stride),
            o => Err(format!("`{o}` is not one of peak|step|stride")),
        }
    }
}

/// Step heading.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HeadingConfig {
    /// `peak`, `step` or `stride` (see [`HeadingMode`]).
    pub mode: HeadingMode,
}

/// `peak` by default. Measured on the three shared humolire walks of user 1 (training figures,
/// K 0.5208, the fit with `step`), fixes at every other marker: `step` lowers the heading model's RMSE at the other
/// markers (0.742 / 0.521 / 0.448 m on square_2x / straight / weinberg_1f against 0.749 / 0.562 /
/// 0.464 m) and after an outage of half of `weinberg_1f` (0.22 against 0.31 m), but after the same
/// outage on `straight` the first correct fix is gated out and the error after resumption grows
/// from 1.00 to 1.46 m (live 1.45 to 2.22 m); PDR's se2 RMSE is 0.98 / 4.15 / 2.54 m against
/// 0.96 / 4.15 / 2.60 m. Not better on every figure, so not the default; `stride` lags a step
/// behind at corners (square_2x 2.59 m with K 0.4741).
impl Default for HeadingConfig {
    fn default() -> Self {
        Self {
            mode: HeadingMode::Peak,
        }
    }
}

/// Initial attitude: roll and pitch from the mean specific force at the start of the walk.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AttitudeConfig {
    /// Length of the start of the recording whose gyro-compensated mean specific force gives the
    /// gravity direction (roll, pitch) and magnitude `g`, seconds. Still or walking both work:
    /// walking accelerations average out over whole strides (2 s ≈ 2 strides). Steps are emitted
    /// once this window has been seen.
    pub alignment_s: f64,
}

/// Default alignment window: about two strides at a normal cadence.
pub const DEFAULT_ALIGNMENT_S: f64 = 2.0;

impl Default for AttitudeConfig {
    fn default() -> Self {
        Self {
            alignment_s: DEFAULT_ALIGNMENT_S,
        }
    }
}

/// Step detection on the low-passed acceleration magnitude.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StepDetectionConfig {
    /// Cut-off of the causal 4th-order Butterworth low-pass on |a| (and on the vertical
    /// acceleration used for step length), Hz. Walking cadence is 1.6-2.0 steps/s; 3 Hz keeps
    /// the fundamental at any cadence up to 2.5 steps/s nearly unattenuated while suppressing
    /// the heel-strike harmonics (> 4 Hz) that make double peaks.
    pub cutoff_hz: f64,
    /// δmin of eq. 1: a peak needs |a_m − g| above this, m/s².
    pub delta_min: f64,
    /// δmax of eq. 1: a peak needs |a_m − g| below this (rejects knocks and drops), m/s².
    pub delta_max: f64,
    /// δt of eq. 1: minimum time between two accepted peaks, seconds.
    pub min_step_interval_s: f64,
    /// Width of the sliding window in which a peak must be the maximum, seconds (centred on
    /// the peak; a peak is confirmed half a window after it occurred).
    pub peak_window_s: f64,
}

/// Tuned with one setting for all four Oxford Step Counter recordings (user 1 hand, front
/// pocket, bag; the foot-switch walk): count errors +0.6%, +0.6%, +1.4%, −1.9%. A softer gait
/// (the foot-switch walk) has peaks only 0.5 m/s² above g, hence the low δmin; δt = 0.38 s and
/// the 0.6 s window reject the double peaks of a swinging bag while passing 2.5 steps/s.
impl Default for StepDetectionConfig {
    fn default() -> Self {
        Self {
            cutoff_hz: 3.0,
            delta_min: 0.4,
            delta_max: 15.0,
            min_step_interval_s: 0.38,
            peak_window_s: 0.6,
        }
    }
}

/// Step length from the vertical acceleration range over the step.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StepLengthConfig {
    /// Weinberg coefficient K of eq. 2, m / (m/s²)^(1/4). Walker dependent: fit it with
    /// `reloc-pdr calibrate`.
    pub k: f64,
    /// Cut-off of the causal 4th-order Butterworth low-pass on the vertical acceleration whose
    /// range over the step enters eq. 2, Hz.
    pub vertical_cutoff_hz: f64,
}

/// Weinberg K for humolire user 1 (186 cm, OnePlus A6010 in the hand), fitted with the other
/// defaults by `reloc-pdr calibrate --imu ../shared/data/humolire/user1/weinberg_1f --reference
/// ../shared/data/humolire/user1/weinberg_1f --out-config k.toml` (`--fit local`): the robust
/// scale of the local similarities between consecutive markers, 26 of 26 marker pairs kept. A
/// training figure: weinberg_1f is the calibration walk. The earlier fits were biased: the
/// length fit (0.4741) matched the polyline through the markers, which cuts the corners, and the
/// trimmed similarity over the whole walk (0.5233) took part of PDR's heading drift for scale
/// (the sim2 scale of PDR to all of this walk's markers was 0.979 with it).
pub const DEFAULT_WEINBERG_K: f64 = 0.5109;

/// Default cut-off of the vertical-acceleration low-pass, Hz.
pub const DEFAULT_VERTICAL_CUTOFF_HZ: f64 = 3.0;

impl Default for StepLengthConfig {
    fn default() -> Self {
        Self {
            k: DEFAULT_WEINBERG_K,
            vertical_cutoff_hz: DEFAULT_VERTICAL_CUTOFF_HZ,
        }
    }
}

impl PdrConfig {
    /// Checks that every parameter is in range.
    ///
    /// # Errors
    /// [`Error::Config`] naming the parameter.
    pub fn validate(&self) -> Result<()> {
        let a = &self.attitude;
        let d = &self.step_detection;
        positive("attitude.alignment_s", a.alignment_s)?;
        positive("step_detection.cutoff_hz", d.cutoff_hz)?;
        positive("step_detection.delta_min", d.delta_min)?;
        positive("step_detection.delta_max", d.delta_max)?;
        if d.delta_max <= d.delta_min {
            return Err(Error::Config(format!(
                "step_detection.delta_max ({}) must exceed delta_min ({})",
                d.delta_max, d.delta_min
            )));
        }
        positive("step_detection.min_step_interval_s", d.min_step_interval_s)?;
        positive("step_detection.peak_window_s", d.peak_window_s)?;
        positive("step_length.k", self.step_length.k)?;
        positive(
            "step_length.vertical_cutoff_hz",
            self.step_length.vertical_cutoff_hz,
        )?;
        Ok(())
    }

    /// Checks the parameters that depend on the sampling rate: the cut-off must be below
    /// Nyquist and the peak window at least one sample either side.
    ///
    /// # Errors
    /// [`Error::Config`] naming the parameter.
    pub fn validate_for_rate(&self, rate_hz: f64) -> Result<()> {
        self.validate()?;
        positive("rate", rate_hz)?;
        let d = &self.step_detection;
        if d.cutoff_hz >= rate_hz / 2.0 {
            return Err(Error::Config(format!(
                "step_detection.cutoff_hz ({} Hz) must be below half the sampling rate ({rate_hz} Hz)",
                d.cutoff_hz
            )));
        }
        if self.step_length.vertical_cutoff_hz >= rate_hz / 2.0 {
            return Err(Error::Config(format!(
                "step_length.vertical_cutoff_hz ({} Hz) must be below half the sampling rate ({rate_hz} Hz)",
                self.step_length.vertical_cutoff_hz
            )));
        }
        if d.peak_window_s * rate_hz < 2.0 {
            return Err(Error::Config(format!(
                "step_detection.peak_window_s ({} s) is shorter than two samples at {rate_hz} Hz",
                d.peak_window_s
            )));
        }
        Ok(())
    }

    /// Parses a TOML config and validates it.
    ///
    /// # Errors
    /// [`Error::Config`] for a syntax error, an unknown key or a value out of range.
    pub fn from_toml(text: &str) -> Result<Self> {
        let config: PdrConfig =
            toml::from_str(text).map_err(|e| Error::Config(format!("invalid PDR config: {e}")))?;
        config.validate()?;
        Ok(config)
    }

    /// Reads and validates a TOML config file.
    ///
    /// # Errors
    /// [`Error::Io`] when the file cannot be read; [`Error::Invalid`] naming the file for a
    /// syntax error, unknown key or value out of range.
    pub fn load(path: &std::path::Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_toml(&text).map_err(|e| Error::invalid(path, e.to_string()))
    }

    /// The config as TOML (every key, so that it documents the effective values).
    ///
    /// # Errors
    /// [`Error::Config`] if serialisation fails (it does not for finite values).
    pub fn to_toml(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| Error::Config(format!("cannot serialise config: {e}")))
    }
}

fn positive(name: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(Error::Config(format!(
            "{name} must be positive and finite, got {v}"
        )))
    }
}

#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_valid_and_round_trips() {
        let c = PdrConfig::default();
        c.validate().unwrap();
        let text = c.to_toml().unwrap();
        assert!(
            text.contains("[step_detection]") && text.contains("k = "),
            "{text}"
        );
        assert_eq!(PdrConfig::from_toml(&text).unwrap(), c);
    }

    #[test]
    fn partial_file_takes_defaults() {
        let c = PdrConfig::from_toml("[step_length]\nk = 0.5\n").unwrap();
        assert_eq!(c.step_length.k, 0.5);
        assert_eq!(c.step_detection, StepDetectionConfig::default());
    }

    #[test]
    fn rejects_unknown_keys_and_bad_values() {
        assert!(PdrConfig::from_toml("[step_length]\nkk = 0.5\n").is_err());
        let e = PdrConfig::from_toml("[step_detection]\ndelta_min = 5.0\ndelta_max = 2.0\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("delta_max"), "{e}");
        assert!(PdrConfig::from_toml("[step_length]\nk = -1.0\n").is_err());
        let e = PdrConfig::default()
            .validate_for_rate(5.0)
            .unwrap_err()
            .to_string();
        assert!(e.contains("cutoff_hz"), "{e}");
    }
}
