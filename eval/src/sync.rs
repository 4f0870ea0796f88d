//! Time synchronisation of a phone estimate with a reference recorder (the paper's method for
//! its FAST-LIO2 reference): before walking, the rig is jerked upwards, which produces an
//! acceleration spike in the phone IMU and in the reference's own IMU; aligning the first spike
//! of each gives the clock offset.
//!
//! Spike detector, on the magnitude |a| of the raw accelerometer: the still baseline is the mean
//! `μ` and standard deviation `σ` of |a| over the first [`SpikeConfig::still_window_s`] seconds.
//! The spike starts at the first later sample whose relative deviation `||a|/μ - 1|` exceeds
//! `max(k·σ/μ, min_relative_deviation)`; its time is that of the largest deviation within
//! [`SpikeConfig::peak_window_s`] after that sample (the peak the paper aligns). Relative
//! deviations make the detector independent of units (m/s² on phones, g on Livox LiDAR IMUs).
//!
//! The offset `reference_spike - phone_spike` is added to the estimate's times to bring them
//! into the reference clock.

use reloc_pdr_core::imu::ImuSample;
use serde::{Deserialize, Serialize};

use crate::error::{EvalError, Result};

/// Tunables of the spike detector. Defaults are tuned for a deliberate upward jerk of a
/// hand-held rig (several tenths of g) after at least one second of standing still.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SpikeConfig {
    /// Length of the still window at the start that defines the baseline, seconds.
    pub still_window_s: f64,
    /// Threshold in baseline standard deviations.
    pub k_sigma: f64,
    /// Lower bound of the threshold, as a fraction of the still mean |a| (0.2 = 0.2 g).
    pub min_relative_deviation: f64,
    /// Window after the threshold crossing in which the peak is searched, seconds.
    pub peak_window_s: f64,
}

impl Default for SpikeConfig {
    fn default() -> Self {
        SpikeConfig {
            still_window_s: 1.0,
            k_sigma: 8.0,
            min_relative_deviation: 0.2,
            peak_window_s: 0.25,
        }
    }
}

impl SpikeConfig {
    /// Checks that every value is positive and finite.
    ///
    /// # Errors
    /// [`EvalError::Config`] naming the bad value.
    pub fn validate(&self) -> Result<()> {
        let fields = [
            ("still_window_s", self.still_window_s),
            ("k_sigma", self.k_sigma),
            ("min_relative_deviation", self.min_relative_deviation),
            ("peak_window_s", self.peak_window_s),
        ];
        for (name, v) in fields {
            if !(v.is_finite() && v > 0.0) {
                return Err(EvalError::Config(format!("spike.{name} = {v} must be > 0")));
            }
        }
        Ok(())
    }
}

/// Why no spike was found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SpikeError {
    /// The recording is shorter than the still window (or has fewer than 2 samples in it).
    TooShort,
    /// The still window is not still: its mean |a| is zero.
    NoBaseline,
    /// No sample deviates enough from the baseline.
    NoSpike,
}

impl std::fmt::Display for SpikeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            SpikeError::TooShort => "recording shorter than the still window",
            SpikeError::NoBaseline => "no usable still baseline (zero acceleration)",
            SpikeError::NoSpike => "no acceleration spike above the threshold",
        })
    }
}

fn magnitude(s: &ImuSample) -> f64 {
    (s.acc[0] * s.acc[0] + s.acc[1] * s.acc[1] + s.acc[2] * s.acc[2]).sqrt()
}

/// Time (seconds, the recording's clock) of the first acceleration spike of `samples`.
///
/// # Errors
/// A [`SpikeError`] when the recording is too short, has no baseline or no spike.
pub fn first_spike(samples: &[ImuSample], cfg: &SpikeConfig) -> Result<f64, SpikeError> {
    let t0 = samples.first().ok_or(SpikeError::TooShort)?.t;
    let still_end = samples.partition_point(|s| s.t < t0 + cfg.still_window_s);
    if still_end < 2 || still_end >= samples.len() {
        return Err(SpikeError::TooShort);
    }
    let still: Vec<f64> = samples[..still_end].iter().map(magnitude).collect();
    let mean = still.iter().sum::<f64>() / still.len() as f64;
    if mean <= 0.0 {
        return Err(SpikeError::NoBaseline);
    }
    let var = still.iter().map(|m| (m - mean).powi(2)).sum::<f64>() / still.len() as f64;
    let threshold = (cfg.k_sigma * var.sqrt() / mean).max(cfg.min_relative_deviation);
    let deviation = |s: &ImuSample| (magnitude(s) / mean - 1.0).abs();
    let start = samples[still_end..]
        .iter()
        .position(|s| deviation(s) > threshold)
        .ok_or(SpikeError::NoSpike)?
        + still_end;
    let t_start = samples[start].t;
    let peak = samples[start..]
        .iter()
        .take_while(|s| s.t <= t_start + cfg.peak_window_s)
        .max_by(|a, b| deviation(a).total_cmp(&deviation(b)))
        .ok_or(SpikeError::NoSpike)?;
    Ok(peak.t)
}

/// The clock offset `reference_spike - phone_spike`, seconds: add it to phone times to get
/// reference times. The paths only name the recordings in errors.
///
/// # Errors
/// [`EvalError::Sync`] naming the recording without a spike.
pub fn spike_offset(
    phone: &[ImuSample],
    phone_path: &std::path::Path,
    reference: &[ImuSample],
    reference_path: &std::path::Path,
    cfg: &SpikeConfig,
) -> Result<f64> {
    cfg.validate()?;
    let spike = |s: &[ImuSample], p: &std::path::Path| {
        first_spike(s, cfg).map_err(|e| EvalError::Sync {
            path: p.to_path_buf(),
            message: e.to_string(),
        })
    };
    Ok(spike(reference, reference_path)? - spike(phone, phone_path)?)
}

/// Rate the IMU files are resampled to for spike detection, Hz: fine enough to time a spike to
/// 5 ms, above the rate of phone and LiDAR IMUs' spike bandwidth.
pub const SYNC_RESAMPLE_HZ: f64 = 200.0;

/// Reads both IMU files (any format [`reloc_pdr_core::imu::load`] detects, resampled to
/// [`SYNC_RESAMPLE_HZ`]) and returns [`spike_offset`].
///
/// # Errors
/// Read errors naming the file; [`EvalError::Sync`] when a recording has no spike.
pub fn spike_offset_from_files(
    phone_path: &std::path::Path,
    reference_path: &std::path::Path,
    cfg: &SpikeConfig,
) -> Result<f64> {
    let phone = reloc_pdr_core::imu::load(phone_path, None, SYNC_RESAMPLE_HZ)?;
    let reference = reloc_pdr_core::imu::load(reference_path, None, SYNC_RESAMPLE_HZ)?;
    spike_offset(
        &phone.samples,
        phone_path,
        &reference.samples,
        reference_path,
        cfg,
    )
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;

    /// Still at `g` with a small alternating noise, a jerk peaking at `t_spike`, units `g`.
    fn recording(rate: f64, seconds: f64, t_spike: f64, g: f64) -> Vec<ImuSample> {
        (0..(rate * seconds) as usize)
            .map(|k| {
                let t = 10.0 + k as f64 / rate;
                let noise = if k % 2 == 0 { 0.01 * g } else { -0.01 * g };
                let bump = 0.8 * g * (-((t - t_spike) / 0.03).powi(2)).exp();
                ImuSample {
                    t,
                    acc: [0.0, 0.0, g + noise + bump],
                    gyro: [0.0; 3],
                }
            })
            .collect()
    }

    #[test]
    fn finds_the_spike_peak_in_any_unit() {
        let cfg = SpikeConfig::default();
        let phone = recording(100.0, 5.0, 12.5, 9.81);
        assert!((first_spike(&phone, &cfg).unwrap() - 12.5).abs() < 0.011);
        let lidar = recording(200.0, 5.0, 13.3, 1.0);
        assert!((first_spike(&lidar, &cfg).unwrap() - 13.3).abs() < 0.006);
        let off = spike_offset(&phone, "p".as_ref(), &lidar, "l".as_ref(), &cfg).unwrap();
        assert!((off - 0.8).abs() < 0.011, "{off}");
    }

    #[test]
    fn still_recordings_have_no_spike() {
        let cfg = SpikeConfig::default();
        let still = recording(100.0, 5.0, 100.0, 9.81);
        assert_eq!(first_spike(&still, &cfg), Err(SpikeError::NoSpike));
        assert_eq!(first_spike(&still[..50], &cfg), Err(SpikeError::TooShort));
        let e = spike_offset(&still, "phone.csv".as_ref(), &still, "r".as_ref(), &cfg).unwrap_err();
        assert!(e.to_string().contains("no acceleration spike"), "{e}");
    }
}
