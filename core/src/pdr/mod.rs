//! Pedestrian dead reckoning exactly as section III-A of the ReLoc-PDR paper, streaming.
//!
//! Per sample (phone axes, see [`crate::imu`]):
//! 1. **Attitude** ([`attitude`]): `world_from_body` starts from gravity (roll, pitch; the yaw
//!    makes the initial heading 0) and is integrated from the gyroscope with the midpoint rule.
//!    The gravity vector is the mean specific force over the first
//!    [`AttitudeConfig::alignment_s`] seconds, each sample rotated into the frame of the first
//!    one by the integrated gyro (so the phone may move); its norm is the `g` of eq. 1.
//! 2. **Step detection** ([`step_detector`]): the magnitude |a| goes through a causal
//!    4th-order Butterworth low-pass ([`filter`]); a peak is a step under eq. 1
//!    (`δmin < |a_m − g| < δmax`, `ΔT > δt`) and the sliding-window maximum check. A step is
//!    confirmed half a window after its peak. Its time is the time of the filtered peak minus
//!    the filter's DC group delay ([`filter::Butterworth4::dc_group_delay_samples`], 0.139 s
//!    at 3 Hz), i.e. the time of the peak in the unfiltered signal.
//! 3. **Step length** ([`step_length`]): Weinberg, eq. 2, `S_k = K (a_z,max − a_z,min)^(1/4)`
//!    over the samples since the previous step, `a_z` = specific force projected on world z,
//!    low-passed by a 4th-order Butterworth ([`StepLengthConfig::vertical_cutoff_hz`]).
//! 4. **Heading** = yaw of the attitude at the step time ([`attitude::heading_of`]; gyro only,
//!    no magnetometer): the attitude is delayed by the filter's group delay (rounded to whole
//!    samples) so that it lines up with the filtered peak. With `heading.mode = step` it is the
//!    circular mean of that yaw over the samples since the previous peak, with `stride` over
//!    the last two steps ([`HeadingMode`]). Without a gyroscope it stays 0.
//! 5. **Position** eq. 3 from (0, 0).
//!
//! [`Pdr::push`] consumes one sample and returns a step as soon as one is confirmed. Until the
//! alignment window has been seen, samples are buffered and then replayed (the steps found
//! there are returned by the following calls, or by [`Pdr::finish`]). [`run_pdr`] is the batch
//! loop over the same code. No allocation per sample once aligned.

pub mod attitude;
pub mod config;
pub mod filter;
pub mod step_detector;
pub mod step_length;

use std::collections::VecDeque;

use nalgebra::{UnitQuaternion, Vector3};

pub use config::{
    AttitudeConfig, HeadingConfig, HeadingMode, PdrConfig, StepDetectionConfig, StepLengthConfig,
};
pub use step_length::{
    calibrate_k, calibrate_k_local, calibrate_k_similarity, KCalibration, KLocal, KSimilarity,
    PathSegment,
};

use crate::imu::{ImuRecording, ImuSample};
use crate::trajectory::Step;
use crate::Result;
use attitude::{heading_of, initial_attitude, vertical_of, Attitude};
use filter::Butterworth4;
use step_detector::{Delayed, PeakRule, StepDetector};
use step_length::{advance, weinberg_step_length};

/// Streaming PDR: push samples, get steps.
#[derive(Debug, Clone)]
pub struct Pdr {
    config: PdrConfig,
    rate_hz: f64,
    has_gyro: bool,
    stage: Stage,
    /// The low-pass as designed for this rate, copied into the running state.
    low_pass: Butterworth4,
    /// The vertical-acceleration low-pass as designed for this rate.
    vertical_low_pass: Butterworth4,
    ready: VecDeque<Step>,
    last_t: f64,
    skipped: usize,
}

#[derive(Debug, Clone)]
enum Stage {
    Aligning(Alignment),
    Running(Box<Running>),
}

/// Buffer of the start of the walk and the gyro-compensated sum of specific forces.
#[derive(Debug, Clone, Default)]
struct Alignment {
    buffer: Vec<ImuSample>,
    /// `body0_from_body` integrated from the first sample.
    relative: Option<Attitude>,
    sum_body0: Vector3<f64>,
}

/// What the step detector carries along with each delayed sample.
#[derive(Debug, Clone, Copy)]
struct Payload {
    /// Low-passed vertical acceleration, m/s².
    vertical: f64,
    world_from_body: UnitQuaternion<f64>,
}

/// The state once the initial attitude is known.
#[derive(Debug, Clone)]
struct Running {
    k: f64,
    /// Group delay of the low-pass, subtracted from filtered peak times, seconds.
    event_delay_s: f64,
    has_gyro: bool,
    attitude: Attitude,
    /// The attitudes of the last samples, read back by the filter's group delay.
    attitude_delay: DelayLine<UnitQuaternion<f64>>,
    magnitude_filter: Butterworth4,
    vertical_filter: Butterworth4,
    detector: StepDetector<Payload>,
    vertical_max: f64,
    vertical_min: f64,
    x: f64,
    y: f64,
    steps: usize,
    gravity: f64,
    heading_mode: HeadingMode,
    /// Sums of cos and sin of the yaw over the current step's samples.
    yaw_sum: [f64; 2],
    /// The same sums over the previous step.
    prev_yaw_sum: [f64; 2],
}

impl Pdr {
    /// A PDR for samples at `rate_hz`; `has_gyro = false` keeps the heading at 0.
    ///
    /// # Errors
    /// [`crate::Error::Config`] when the config is out of range for this rate.
    pub fn new(config: PdrConfig, rate_hz: f64, has_gyro: bool) -> Result<Self> {
        config.validate_for_rate(rate_hz)?;
        let low_pass = Butterworth4::new(config.step_detection.cutoff_hz, rate_hz)?;
        let vertical_low_pass = Butterworth4::new(config.step_length.vertical_cutoff_hz, rate_hz)?;
        Ok(Self {
            config,
            rate_hz,
            has_gyro,
            stage: Stage::Aligning(Alignment::default()),
            low_pass,
            vertical_low_pass,
            ready: VecDeque::new(),
            last_t: f64::NEG_INFINITY,
            skipped: 0,
        })
    }

    /// Consumes one sample; returns the next confirmed step, if any. Samples whose time does not
    /// increase are skipped (see [`Pdr::skipped_samples`]).
    #[inline]
    pub fn push(&mut self, sample: &ImuSample) -> Option<Step> {
        if sample.t <= self.last_t || !sample.t.is_finite() {
            self.skipped += 1;
            return self.ready.pop_front();
        }
        self.last_t = sample.t;
        match &mut self.stage {
            Stage::Running(run) => {
                let step = run.process(sample);
                if self.ready.is_empty() {
                    return step;
                }
                self.ready.extend(step);
            }
            Stage::Aligning(al) => {
                al.push(sample);
                if sample.t - al.buffer[0].t >= self.config.attitude.alignment_s {
                    self.start_running();
                }
            }
        }
        self.ready.pop_front()
    }

    /// End of the stream: every step not yet returned (the backlog of the alignment window and
    /// the peaks in the last half window).
    pub fn finish(mut self) -> Vec<Step> {
        if matches!(&self.stage, Stage::Aligning(al) if !al.buffer.is_empty()) {
            self.start_running();
        }
        let mut out: Vec<Step> = self.ready.drain(..).collect();
        if let Stage::Running(run) = &mut self.stage {
            for (d, is_step) in run.detector.flush() {
                out.extend(run.consume(d, is_step));
            }
        }
        out
    }

    /// The gravity magnitude `g` estimated at alignment (m/s²), once aligned.
    pub fn gravity(&self) -> Option<f64> {
        match &self.stage {
            Stage::Running(run) => Some(run.gravity),
            Stage::Aligning(_) => None,
        }
    }

    /// Number of samples skipped because their time did not increase.
    pub fn skipped_samples(&self) -> usize {
        self.skipped
    }

    /// Ends the alignment: initial attitude from the buffered gravity, then replays the buffer.
    fn start_running(&mut self) {
        let Stage::Aligning(al) = &mut self.stage else {
            return;
        };
        let buffer = std::mem::take(&mut al.buffer);
        let gravity_body0 = al.sum_body0 / buffer.len().max(1) as f64;
        let Some(first) = buffer.first() else {
            return;
        };
        let d = &self.config.step_detection;
        let half_window = (0.5 * d.peak_window_s * self.rate_hz).round() as usize;
        let gravity = gravity_body0.norm();
        let settled = |mut f: Butterworth4| {
            f.settle_at(gravity);
            f
        };
        let delay_samples = self.low_pass.dc_group_delay_samples();
        let world_from_body0 = initial_attitude(&gravity_body0);
        let mut run = Running {
            k: self.config.step_length.k,
            event_delay_s: delay_samples / self.rate_hz,
            has_gyro: self.has_gyro,
            attitude: Attitude::new(world_from_body0, first.t, first.gyro),
            attitude_delay: DelayLine::new(delay_samples.round() as usize, world_from_body0),
            magnitude_filter: settled(self.low_pass),
            vertical_filter: settled(self.vertical_low_pass),
            detector: StepDetector::new(PeakRule {
                gravity,
                delta_min: d.delta_min,
                delta_max: d.delta_max,
                min_interval_s: d.min_step_interval_s,
                half_window,
            }),
            vertical_max: f64::NEG_INFINITY,
            vertical_min: f64::INFINITY,
            x: 0.0,
            y: 0.0,
            steps: 0,
            gravity,
            heading_mode: self.config.heading.mode,
            yaw_sum: [0.0; 2],
            prev_yaw_sum: [0.0; 2],
        };
        for s in &buffer {
            self.ready.extend(run.process(s));
        }
        self.stage = Stage::Running(Box::new(run));
    }
}

impl Alignment {
    fn push(&mut self, s: &ImuSample) {
        let relative = match &mut self.relative {
            Some(r) => {
                r.update(s.t, s.gyro);
                r
            }
            None => self
                .relative
                .insert(Attitude::new(UnitQuaternion::identity(), s.t, s.gyro)),
        };
        self.sum_body0 += relative.world_from_body() * Vector3::from(s.acc);
        self.buffer.push(*s);
    }
}

impl Running {
    #[inline]
    fn process(&mut self, s: &ImuSample) -> Option<Step> {
        if self.has_gyro {
            self.attitude.update(s.t, s.gyro);
        }
        let world_from_body = *self.attitude.world_from_body();
        let magnitude = (s.acc[0] * s.acc[0] + s.acc[1] * s.acc[1] + s.acc[2] * s.acc[2]).sqrt();
        let vertical = self
            .vertical_filter
            .process(vertical_of(&world_from_body, &s.acc));
        let delayed = Delayed {
            t: s.t,
            magnitude: self.magnitude_filter.process(magnitude),
            payload: Payload {
                vertical,
                world_from_body: self.attitude_delay.push(world_from_body),
            },
        };
        let (d, is_step) = self.detector.push(delayed)?;
        self.consume(d, is_step)
    }

    /// Accounts one delayed sample in the current step; closes the step at a peak.
    #[inline]
    fn consume(&mut self, d: Delayed<Payload>, is_step: bool) -> Option<Step> {
        let v = d.payload.vertical;
        self.vertical_max = self.vertical_max.max(v);
        self.vertical_min = self.vertical_min.min(v);
        if self.has_gyro && self.heading_mode != HeadingMode::Peak {
            let (s, c) = heading_of(&d.payload.world_from_body).sin_cos();
            self.yaw_sum[0] += c;
            self.yaw_sum[1] += s;
        }
        if !is_step {
            return None;
        }
        let step_length = weinberg_step_length(self.k, self.vertical_max, self.vertical_min);
        let heading = if !self.has_gyro {
            0.0
        } else {
            let peak = heading_of(&d.payload.world_from_body);
            let sum = match self.heading_mode {
                HeadingMode::Peak => [0.0; 2],
                HeadingMode::Step => self.yaw_sum,
                HeadingMode::Stride => [
                    self.yaw_sum[0] + self.prev_yaw_sum[0],
                    self.yaw_sum[1] + self.prev_yaw_sum[1],
                ],
            };
            self.prev_yaw_sum = std::mem::take(&mut self.yaw_sum);
            // A mean of opposite yaws (no sample, or a half turn within the window) has no
            // direction: the peak's yaw then.
            if sum[0].hypot(sum[1]) > 1e-9 {
                sum[1].atan2(sum[0])
            } else {
                peak
            }
        };
        (self.x, self.y) = advance(self.x, self.y, step_length, heading);
        let step = Step {
            t: d.t - self.event_delay_s,
            step: self.steps,
            x: self.x,
            y: self.y,
            heading,
            step_length,
        };
        self.steps += 1;
        self.vertical_max = f64::NEG_INFINITY;
        self.vertical_min = f64::INFINITY;
        Some(step)
    }
}

/// A fixed delay of `n` samples: each push returns the value pushed `n` pushes earlier (the
/// initial value until then).
#[derive(Debug, Clone)]
struct DelayLine<T> {
    ring: Vec<T>,
    next: usize,
}

impl<T: Copy> DelayLine<T> {
    fn new(n: usize, initial: T) -> Self {
        Self {
            ring: vec![initial; n],
            next: 0,
        }
    }

    #[inline]
    fn push(&mut self, value: T) -> T {
        let Some(slot) = self.ring.get_mut(self.next) else {
            return value;
        };
        let out = std::mem::replace(slot, value);
        self.next = if self.next + 1 == self.ring.len() {
            0
        } else {
            self.next + 1
        };
        out
    }
}

/// Batch PDR over a whole recording: the loop of [`Pdr::push`] and [`Pdr::finish`].
///
/// # Errors
/// [`crate::Error::Config`] when the config is out of range for the recording's rate.
pub fn run_pdr(config: &PdrConfig, recording: &ImuRecording) -> Result<Vec<Step>> {
    let mut pdr = Pdr::new(*config, recording.rate_hz, recording.has_gyro)?;
    let mut steps: Vec<Step> = recording
        .samples
        .iter()
        .filter_map(|s| pdr.push(s))
        .collect();
    steps.extend(pdr.finish());
    Ok(steps)
}

#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
#[cfg(test)]
mod tests;
