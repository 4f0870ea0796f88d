//! Streaming multi-threshold peak detector (paper eq. 1 plus the sliding-window check).
//!
//! Input: the low-passed acceleration magnitude `a_m` (m/s²) sample by sample, with a payload
//! carried along (the PDR uses it for the vertical acceleration and attitude). A sample `c` is
//! a step when
//! 1. `δmin < |a_m(c) − g| < δmax` (eq. 1, magnitude thresholds),
//! 2. `t(c) − t(previous step) > δt` (eq. 1, minimum interval),
//! 3. `a_m(c)` is the maximum of the sliding window `[c − h, c + h]` (strictly above the
//!    earlier samples, at least the later ones, so a flat top counts once).
//!
//! The check needs the `h` samples after `c`, so the detector delays its output by `h`
//! samples (half the window): each call returns the sample `h` samples back and whether it is
//! a step. The window is a fixed ring buffer; no allocation after construction.

/// One delayed sample: its time, filtered magnitude and the caller's payload.
#[derive(Debug, Clone, Copy)]
pub struct Delayed<P> {
    /// Time, seconds.
    pub t: f64,
    /// Low-passed acceleration magnitude, m/s².
    pub magnitude: f64,
    /// The caller's data for this sample.
    pub payload: P,
}

/// Thresholds of the peak rule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PeakRule {
    /// Gravity magnitude `g`, m/s².
    pub gravity: f64,
    /// δmin, m/s².
    pub delta_min: f64,
    /// δmax, m/s².
    pub delta_max: f64,
    /// δt, seconds.
    pub min_interval_s: f64,
    /// Half-width `h` of the sliding window, samples (at least 1).
    pub half_window: usize,
}

/// The streaming detector.
#[derive(Debug, Clone)]
pub struct StepDetector<P> {
    rule: PeakRule,
    ring: Vec<Delayed<P>>,
    /// Index in `ring` of the newest sample.
    newest: usize,
    /// Number of samples stored (≤ ring length).
    len: usize,
    last_step_t: f64,
}

impl<P: Copy> StepDetector<P> {
    /// A detector with the given thresholds (`half_window` is raised to at least 1).
    pub fn new(mut rule: PeakRule) -> Self {
        rule.half_window = rule.half_window.max(1);
        Self {
            rule,
            ring: Vec::with_capacity(2 * rule.half_window + 1),
            newest: 0,
            len: 0,
            last_step_t: f64::NEG_INFINITY,
        }
    }

    /// Adds a sample; returns the sample half a window back, with `true` when it is a step.
    #[inline]
    pub fn push(&mut self, sample: Delayed<P>) -> Option<(Delayed<P>, bool)> {
        let cap = self.ring.capacity();
        if self.ring.len() < cap {
            self.ring.push(sample);
            self.newest = self.ring.len() - 1;
        } else {
            self.newest = if self.newest + 1 == cap {
                0
            } else {
                self.newest + 1
            };
            self.ring[self.newest] = sample;
        }
        self.len = (self.len + 1).min(cap);
        let h = self.rule.half_window;
        if self.len <= h {
            return None;
        }
        Some(self.judge(h))
    }

    /// End of the stream: the samples still waiting for their right half-window, judged on
    /// the samples that exist after them (at least one: the last sample is never a peak, it may
    /// be on a rising edge).
    pub fn flush(&mut self) -> Vec<(Delayed<P>, bool)> {
        let h = self.rule.half_window;
        // Samples `back` = h-1 .. 0 behind the newest have not been judged yet (or fewer when
        // the stream was shorter than h samples).
        let pending = self.len.min(h);
        let out = (0..pending).rev().map(|back| self.judge(back)).collect();
        self.len = 0;
        self.ring.clear();
        out
    }

    /// Judges the sample `back` samples behind the newest, with `back` later samples (at least
    /// one is needed) and up to `h` earlier ones in the window.
    #[inline]
    fn judge(&mut self, back: usize) -> (Delayed<P>, bool) {
        let cap = self.ring.capacity();
        let at = |k: usize| (self.newest + cap - k) % cap;
        let c = self.ring[at(back)];
        let r = &self.rule;
        let excess = (c.magnitude - r.gravity).abs();
        let mut is_step = back > 0
            && excess > r.delta_min
            && excess < r.delta_max
            && c.t - self.last_step_t > r.min_interval_s;
        if is_step {
            // Later samples (closer to newest): the centre must be >= them.
            is_step = (0..back).all(|k| self.ring[at(k)].magnitude <= c.magnitude);
        }
        if is_step {
            // Earlier samples still in the window: the centre must be > them.
            let earlier = (self.len - 1 - back).min(r.half_window);
            is_step = (back + 1..=back + earlier).all(|k| self.ring[at(k)].magnitude < c.magnitude);
        }
        if is_step {
            self.last_step_t = c.t;
        }
        (c, is_step)
    }
}

#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
#[cfg(test)]
mod tests {
    use super::*;

    const RATE: f64 = 100.0;

    fn rule() -> PeakRule {
        PeakRule {
            gravity: 9.81,
            delta_min: 1.0,
            delta_max: 15.0,
            min_interval_s: 0.3,
            half_window: 25,
        }
    }

    fn detect(signal: impl Fn(f64) -> f64, seconds: f64, rule: PeakRule) -> Vec<f64> {
        let mut det = StepDetector::new(rule);
        let mut steps = Vec::new();
        let n = (seconds * RATE) as usize;
        for i in 0..n {
            let t = i as f64 / RATE;
            let s = Delayed {
                t,
                magnitude: signal(t),
                payload: i,
            };
            if let Some((d, true)) = det.push(s) {
                assert_eq!(d.payload, i - rule.half_window);
                steps.push(d.t);
            }
        }
        steps.extend(
            det.flush()
                .into_iter()
                .filter(|(_, s)| *s)
                .map(|(d, _)| d.t),
        );
        steps
    }

    #[test]
    fn counts_each_period_of_a_sinusoidal_gait() {
        // 1.8 steps/s, amplitude 3 m/s² about g, 20 s: peaks at t = (0.25 + k) / 1.8.
        let f = 1.8;
        let steps = detect(
            |t| 9.81 + 3.0 * (2.0 * std::f64::consts::PI * f * t).sin(),
            20.0,
            rule(),
        );
        assert_eq!(steps.len(), 36);
        for (k, t) in steps.iter().enumerate() {
            let expected = (0.25 + k as f64) / f;
            assert!(
                (t - expected).abs() <= 0.5 / RATE + 1e-9,
                "{t} vs {expected}"
            );
        }
    }

    #[test]
    fn rejects_peaks_outside_the_magnitude_band() {
        let gait = |a: f64| move |t: f64| 9.81 + a * (2.0 * std::f64::consts::PI * 1.8 * t).sin();
        assert!(detect(gait(0.8), 10.0, rule()).is_empty(), "below δmin");
        let above = detect(gait(16.0), 10.0, rule());
        assert!(above.is_empty(), "above δmax: {above:?}");
    }

    #[test]
    fn minimum_interval_suppresses_fast_peaks() {
        // 4 Hz "steps" with a 0.1 s window: the 0.3 s interval keeps every other one at most.
        let r = PeakRule {
            half_window: 5,
            ..rule()
        };
        let steps = detect(
            |t| 9.81 + 3.0 * (2.0 * std::f64::consts::PI * 4.0 * t).sin(),
            10.0,
            r,
        );
        assert!(steps.windows(2).all(|w| w[1] - w[0] > 0.3));
        assert_eq!(steps.len(), 20);
    }

    #[test]
    fn sliding_window_rejects_a_side_lobe() {
        // A main peak with a smaller bump 0.15 s later, both above δmin.
        let signal = |t: f64| {
            let bump = |c: f64, a: f64| a * (-((t - c) / 0.04).powi(2)).exp();
            9.81 + bump(1.0, 4.0) + bump(1.15, 2.5)
        };
        let r = PeakRule {
            min_interval_s: 0.05,
            ..rule()
        };
        assert_eq!(detect(signal, 3.0, r), vec![1.0]);
    }

    #[test]
    fn flush_confirms_a_peak_in_the_last_half_window() {
        let signal = |t: f64| 9.81 + 3.0 * (-((t - 0.95) / 0.05).powi(2)).exp();
        assert_eq!(detect(signal, 1.0, rule()), vec![0.95]);
    }
}
