//! Resampling raw streams onto a uniform grid by linear interpolation, with gap reporting.
//!
//! # Grid
//! `t_k = t_0 + k / rate_hz` for `k = 0 .. n-1`, where `t_0` is the later of the two streams'
//! first samples and the last grid time is at or before the earlier of their last samples
//! (the span where both streams exist; only the accelerometer's without a gyroscope; a stream
//! reaching more than 1 s beyond that span is warned about, since its excess is dropped). Each
//! stream is interpolated linearly between the two raw samples around `t_k`; there is no
//! anti-alias filter (PDR low-passes far below the Nyquist rate of the output). A recording
//! already on the grid is returned unchanged.
//!
//! # Gaps
//! A step between consecutive raw samples of a stream is a gap when it is longer than both
//! `gap_median_periods` times the stream's median step and `gap_output_periods` output
//! periods (defaults 5 and 3: a dropped burst of samples, not clock jitter). Gaps are still
//! interpolated across (the output stays uniform, which the streaming PDR needs), but each is
//! returned in [`ImuRecording::gaps`] (merged across streams, clipped to the output span) and
//! logged with `tracing::warn`, so a caller can discard or flag steps inside them.

use serde::{Deserialize, Serialize};

use super::raw::{RawImu, RawSample, MIN_RAW_SAMPLES};
use super::{Gap, ImuRecording, ImuSample};
use crate::{Error, Result};

/// Default output rate, Hz: the rate the paper runs PDR at.
pub const DEFAULT_RATE_HZ: f64 = 100.0;
/// Default gap rule, in median raw periods.
pub const DEFAULT_GAP_MEDIAN_PERIODS: f64 = 5.0;
/// Default gap rule, in output periods.
pub const DEFAULT_GAP_OUTPUT_PERIODS: f64 = 3.0;
/// Largest number of output samples per raw sample: more means the times are not in seconds
/// (e.g. nanoseconds in a canonical CSV), and the grid would not fit in memory.
const MAX_GRID_PER_RAW_SAMPLE: usize = 1_000;
/// Tolerance, in output periods, for the last grid time to reach the end of the span despite
/// rounding.
const GRID_END_TOLERANCE: f64 = 1e-6;
/// A stream that starts or ends this much (seconds) beyond the span both streams share has that
/// part dropped with a warning (a gyroscope file cut short, or two streams from different takes).
const UNSHARED_SPAN_WARN_S: f64 = 1.0;

/// Resampling parameters (TOML table, every field optional).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ResampleConfig {
    /// Output rate, Hz.
    pub rate_hz: f64,
    /// A raw step is a gap only if longer than this many median raw steps of its stream.
    pub gap_median_periods: f64,
    /// A raw step is a gap only if longer than this many output periods.
    pub gap_output_periods: f64,
}

impl Default for ResampleConfig {
    /// 100 Hz (the paper's PDR rate); gaps > 5 median raw periods and > 3 output periods,
    /// which flags no step of the shared humolire (418 Hz) and Oxford (100 Hz) recordings,
    /// whose longest steps are 3 ms and 18 ms.
    fn default() -> Self {
        Self {
            rate_hz: DEFAULT_RATE_HZ,
            gap_median_periods: DEFAULT_GAP_MEDIAN_PERIODS,
            gap_output_periods: DEFAULT_GAP_OUTPUT_PERIODS,
        }
    }
}

impl ResampleConfig {
    /// Checks that every value is positive and finite.
    ///
    /// # Errors
    /// [`Error::Config`] naming the offending field.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("rate_hz", self.rate_hz),
            ("gap_median_periods", self.gap_median_periods),
            ("gap_output_periods", self.gap_output_periods),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::Config(format!(
                    "imu resampling: {name} = {v} must be a positive finite number"
                )));
            }
        }
        Ok(())
    }
}

/// Resamples `raw` onto the uniform grid described in the module docs.
///
/// # Errors
/// [`Error::Config`] for an invalid `config`; [`Error::Invalid`] naming `raw.source` when a
/// stream has fewer than two samples, a non-finite value or non-increasing times, or when the
/// streams overlap for less than one output period.
pub fn resample(raw: &RawImu, config: &ResampleConfig) -> Result<ImuRecording> {
    config.validate()?;
    let source = raw.source.as_path();
    check_stream(source, "accelerometer", &raw.acc)?;
    if let Some(gyro) = &raw.gyro {
        check_stream(source, "gyroscope", gyro)?;
    }
    let acc = raw.acc.as_slice();
    let gyro = raw.gyro.as_deref();
    let first = |s: &[RawSample]| s.first().map_or(f64::NAN, |r| r.t);
    let last = |s: &[RawSample]| s.last().map_or(f64::NAN, |r| r.t);
    let span = |s: &[RawSample]| format!("{:.3}..{:.3} s", first(s), last(s));
    let t0 = gyro.map_or(first(acc), |g| first(acc).max(first(g)));
    let t_end = gyro.map_or(last(acc), |g| last(acc).min(last(g)));
    let rate = config.rate_hz;
    let periods = (t_end - t0) * rate;
    if periods.is_nan() || periods < 1.0 {
        let message = match gyro {
            Some(g) => format!(
                "the accelerometer ({}) and gyroscope ({}) streams overlap for less than one \
                 output period at {rate} Hz",
                span(acc),
                span(g)
            ),
            None => format!(
                "the accelerometer stream ({}) is shorter than one output period at {rate} Hz",
                span(acc)
            ),
        };
        return Err(Error::invalid(source, message));
    }
    let raw_len = acc.len().max(gyro.map_or(0, <[RawSample]>::len));
    if periods > (MAX_GRID_PER_RAW_SAMPLE * raw_len) as f64 {
        return Err(Error::invalid(
            source,
            format!(
                "{raw_len} raw samples span {:.6e} s: {periods:.3e} output samples at {rate} Hz \
                 would be more than {MAX_GRID_PER_RAW_SAMPLE} per raw sample (are the times in \
                 seconds?)",
                t_end - t0
            ),
        ));
    }
    let n = (periods + GRID_END_TOLERANCE).floor() as usize + 1;
    if let Some(g) = gyro {
        let dropped = |s: &[RawSample]| (t0 - first(s)) + (last(s) - t_end);
        let (lost_acc, lost_gyro) = (dropped(acc), dropped(g));
        if lost_acc.max(lost_gyro) > UNSHARED_SPAN_WARN_S {
            tracing::warn!(
                path = %source.display(),
                "the accelerometer ({}) and gyroscope ({}) streams share only {t0:.3}..{t_end:.3} \
                 s: {lost_acc:.1} s of accelerometer and {lost_gyro:.1} s of gyroscope data \
                 outside it are dropped",
                span(acc),
                span(g)
            );
        }
    }

    let mut gaps = find_gaps(acc, config, t0, t_end);
    if let Some(g) = gyro {
        gaps.extend(find_gaps(g, config, t0, t_end));
    }
    let gaps = merge_gaps(gaps);
    report_gaps(source, &gaps);

    let mut samples = Vec::new();
    samples
        .try_reserve_exact(n)
        .map_err(|e| Error::invalid(source, format!("cannot allocate {n} output samples: {e}")))?;
    let mut acc_at = Cursor::new(acc);
    let mut gyro_at = gyro.map(Cursor::new);
    for k in 0..n {
        let t = t0 + k as f64 / rate;
        samples.push(ImuSample {
            t,
            acc: acc_at.at(t),
            gyro: gyro_at.as_mut().map_or([0.0; 3], |c| c.at(t)),
        });
    }
    Ok(ImuRecording {
        source: raw.source.clone(),
        samples,
        rate_hz: rate,
        has_gyro: gyro.is_some(),
        gaps,
    })
}

/// Checks the invariants the interpolation relies on.
fn check_stream(source: &std::path::Path, what: &str, s: &[RawSample]) -> Result<()> {
    if s.len() < MIN_RAW_SAMPLES {
        return Err(Error::invalid(
            source,
            format!(
                "{what}: {} samples, at least {MIN_RAW_SAMPLES} are needed",
                s.len()
            ),
        ));
    }
    for (i, r) in s.iter().enumerate() {
        if !(r.t.is_finite() && r.v.iter().all(|v| v.is_finite())) {
            return Err(Error::invalid(
                source,
                format!("{what} sample {i} is not finite"),
            ));
        }
        if i > 0 && r.t <= s[i - 1].t {
            return Err(Error::invalid(
                source,
                format!("{what} sample {i}: time {} does not increase strictly", r.t),
            ));
        }
    }
    Ok(())
}

/// The median step between consecutive samples (at least two samples).
fn median_step(s: &[RawSample]) -> f64 {
    let mut steps: Vec<f64> = s.windows(2).map(|w| w[1].t - w[0].t).collect();
    let mid = steps.len() / 2;
    let (_, median, _) = steps.select_nth_unstable_by(mid, f64::total_cmp);
    *median
}

/// The gaps of one stream (rule in the module docs) that overlap `t0..t_end`, clipped to it.
fn find_gaps(s: &[RawSample], config: &ResampleConfig, t0: f64, t_end: f64) -> Vec<Gap> {
    let median = median_step(s);
    let threshold =
        (config.gap_median_periods * median).max(config.gap_output_periods / config.rate_hz);
    s.windows(2)
        .filter(|w| w[1].t - w[0].t > threshold && w[1].t > t0 && w[0].t < t_end)
        .map(|w| Gap {
            start: w[0].t.max(t0),
            end: w[1].t.min(t_end),
        })
        .collect()
}

/// Sorts gaps by start and merges overlapping ones.
fn merge_gaps(mut gaps: Vec<Gap>) -> Vec<Gap> {
    gaps.sort_by(|a, b| a.start.total_cmp(&b.start));
    let mut merged: Vec<Gap> = Vec::with_capacity(gaps.len());
    for g in gaps {
        match merged.last_mut() {
            Some(m) if g.start <= m.end => m.end = m.end.max(g.end),
            _ => merged.push(g),
        }
    }
    merged
}

/// Logs the gaps: one warning with the summary, one debug line per gap.
fn report_gaps(source: &std::path::Path, gaps: &[Gap]) {
    if gaps.is_empty() {
        return;
    }
    let total: f64 = gaps.iter().map(|g| g.end - g.start).sum();
    let longest = gaps.iter().map(|g| g.end - g.start).fold(0.0, f64::max);
    tracing::warn!(
        path = %source.display(),
        "{} gaps in the raw IMU data ({total:.3} s in all, longest {longest:.3} s, first at \
         {:.3} s): interpolated across and reported",
        gaps.len(),
        gaps[0].start
    );
    for g in gaps {
        tracing::debug!(start = g.start, end = g.end, "IMU gap");
    }
}

/// Linear interpolation of one stream at non-decreasing query times, in one forward sweep.
struct Cursor<'a> {
    s: &'a [RawSample],
    i: usize,
}

impl<'a> Cursor<'a> {
    fn new(s: &'a [RawSample]) -> Self {
        Self { s, i: 0 }
    }

    /// The stream at `t`: interpolated inside, held at the end samples outside.
    fn at(&mut self, t: f64) -> [f64; 3] {
        let s = self.s;
        // Invariant: i + 1 < len (streams have at least two samples).
        while self.i + 2 < s.len() && s[self.i + 1].t <= t {
            self.i += 1;
        }
        let (a, b) = (&s[self.i], &s[self.i + 1]);
        let w = ((t - a.t) / (b.t - a.t)).clamp(0.0, 1.0);
        [0, 1, 2].map(|j| a.v[j] + w * (b.v[j] - a.v[j]))
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;
    use approx::assert_relative_eq;
    use std::path::PathBuf;

    fn stream(times: &[f64], f: impl Fn(f64) -> f64) -> Vec<RawSample> {
        times
            .iter()
            .map(|&t| RawSample {
                t,
                v: [f(t), 2.0 * f(t), -f(t)],
            })
            .collect()
    }

    fn raw(acc: Vec<RawSample>, gyro: Option<Vec<RawSample>>) -> RawImu {
        RawImu {
            source: PathBuf::from("r"),
            acc,
            gyro,
        }
    }

    #[test]
    fn linear_signal_is_reproduced_on_common_span() {
        // Irregular times; a linear signal must be interpolated exactly.
        let ta: Vec<f64> = (0..500)
            .map(|i| 0.003 * i as f64 + 0.001 * (i % 3) as f64)
            .collect();
        let tg: Vec<f64> = (0..400).map(|i| 0.05 + 0.0037 * i as f64).collect();
        let r = raw(stream(&ta, |t| 3.0 * t + 1.0), Some(stream(&tg, |t| -t)));
        let out = resample(&r, &ResampleConfig::default()).unwrap();
        assert_relative_eq!(out.samples[0].t, 0.05);
        let (last, end) = (out.samples.last().unwrap().t, ta[499].min(tg[399]));
        assert!(last <= end + 1e-12 && last > end - 0.01, "{last} {end}");
        for s in &out.samples {
            assert_relative_eq!(s.acc[0], 3.0 * s.t + 1.0, epsilon = 1e-9);
            assert_relative_eq!(s.acc[1], 2.0 * (3.0 * s.t + 1.0), epsilon = 1e-9);
            assert_relative_eq!(s.gyro[0], -s.t, epsilon = 1e-9);
        }
        for w in out.samples.windows(2) {
            assert_relative_eq!(w[1].t - w[0].t, 0.01, epsilon = 1e-9);
        }
        assert!(out.has_gyro && out.gaps.is_empty());
    }

    #[test]
    fn gap_is_reported_and_interpolated() {
        let mut ta: Vec<f64> = (0..100).map(|i| i as f64 * 0.01).collect();
        ta.extend((150..250).map(|i| i as f64 * 0.01)); // 0.99 -> 1.50 missing
        let r = raw(stream(&ta, |t| t), None);
        let out = resample(&r, &ResampleConfig::default()).unwrap();
        assert_eq!(out.gaps.len(), 1);
        assert_relative_eq!(out.gaps[0].start, 0.99, epsilon = 1e-12);
        assert_relative_eq!(out.gaps[0].end, 1.50, epsilon = 1e-12);
        let inside = out.samples.iter().find(|s| s.t > 1.2).unwrap();
        assert_relative_eq!(inside.acc[0], inside.t, epsilon = 1e-9);
        assert!(!out.has_gyro);
        assert_eq!(out.samples[10].gyro, [0.0; 3]);
    }

    #[test]
    fn short_step_is_not_a_gap() {
        // 25 ms step in a 100 Hz stream: > 2 x median but < 3 output periods.
        let mut ta: Vec<f64> = (0..100).map(|i| i as f64 * 0.01).collect();
        ta.extend((0..100).map(|i| 1.015 + i as f64 * 0.01));
        let out = resample(&raw(stream(&ta, |t| t), None), &ResampleConfig::default()).unwrap();
        assert!(out.gaps.is_empty());
    }

    #[test]
    fn overlapping_gaps_merge() {
        let m = merge_gaps(vec![
            Gap {
                start: 2.0,
                end: 3.0,
            },
            Gap {
                start: 0.0,
                end: 1.0,
            },
            Gap {
                start: 0.5,
                end: 1.5,
            },
        ]);
        assert_eq!(
            m,
            vec![
                Gap {
                    start: 0.0,
                    end: 1.5
                },
                Gap {
                    start: 2.0,
                    end: 3.0
                }
            ]
        );
    }

    #[test]
    fn invalid_inputs_are_errors() {
        let ok = stream(&[0.0, 1.0], |t| t);
        let bad = |r: RawImu, cfg: &ResampleConfig| resample(&r, cfg).unwrap_err().to_string();
        let cfg = ResampleConfig::default();
        assert!(bad(raw(stream(&[0.0], |t| t), None), &cfg).contains("at least 2"));
        assert!(bad(raw(stream(&[0.0, 0.0, 1.0], |t| t), None), &cfg).contains("increase"));
        assert!(bad(raw(stream(&[0.0, 1.0], |_| f64::NAN), None), &cfg).contains("finite"));
        let disjoint = Some(stream(&[2.0, 3.0], |t| t));
        assert!(bad(raw(ok.clone(), disjoint), &cfg).contains("overlap"));
        let nanoseconds = stream(&[0.0, 1e12], |t| t);
        assert!(bad(raw(nanoseconds, None), &cfg).contains("are the times in seconds"));
        let zero = ResampleConfig {
            rate_hz: 0.0,
            ..cfg
        };
        assert!(bad(raw(ok, None), &zero).contains("rate_hz"));
    }
}
