//! The live pipeline: IMU samples stream into PDR; at each detected step the photo nearest in
//! time goes to the relocalization [`WorkerPool`] (PDR never waits); each pose that comes back
//! becomes a fix, moved to its step's time ([`Sequencer::align`]) and given to the fusion
//! thread in an order that attaches it to the step it was taken at ([`Sequencer`]).
//!
//! Offline the recording is replayed as fast as PDR runs, so the relocalization queue fills at
//! once: the latency reported per photo is its processing time, the queue wait is reported
//! apart, and the real-time factor is the walk's duration over the wall time of the whole run.

use std::time::Instant;

use serde::Serialize;

use super::localizer::{CameraPose, LocalizeAnswer, LocalizeJob, PhotoLocalizer, PriorHint};
use super::photos::{Photo, PhotoStream};
use super::pool::{JobResult, WorkerPool};
use super::prior::{LiveEstimate, PriorConfig, SharedEstimate};
use super::sequencer::Sequencer;
use crate::fusion::{Event, Fix, FusionConfig, FusionOutput, Method};
use crate::imu::ImuRecording;
use crate::pdr::{Pdr, PdrConfig};
use crate::relocalization::PhotoSkipped;
use crate::{Error, Result};

/// Tunables of the live pipeline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LiveConfig {
    /// A step takes the photo nearest in time within this many seconds (default 0.2 s: the
    /// 3 Hz stream has one within 0.17 s).
    pub photo_tolerance_s: f64,
    /// Move each fix to its step's time by the PDR motion between (default true).
    pub align_fixes: bool,
    /// Send the fused live estimate as a position prior with each photo (default off). The
    /// offline replay then goes in lockstep (below): a prior needs the fusion to have seen the
    /// answers of the earlier photos, as it has live when relocalization keeps up with the steps.
    pub prior: Option<PriorConfig>,
    /// Offline replay in lockstep: before each photo is sent, the answers of the earlier photos
    /// are back and fused (PDR waits; this emulates a relocalizer faster than the step rate).
    /// Without it (default) the replay runs as fast as PDR and the answers come back late.
    pub lockstep: bool,
    /// Keep the factor log of [`Method::Paper`] (`run --map --factor-log`; default off).
    pub record_factor_log: bool,
}

impl Default for LiveConfig {
    fn default() -> Self {
        LiveConfig {
            photo_tolerance_s: 0.2,
            align_fixes: true,
            prior: None,
            lockstep: false,
            record_factor_log: false,
        }
    }
}

impl LiveConfig {
    /// Whether the offline replay goes in lockstep (asked for, or implied by the prior).
    pub fn in_lockstep(&self) -> bool {
        self.lockstep || self.prior.is_some()
    }

    /// Checks the values.
    ///
    /// # Errors
    /// [`Error::Config`] naming the field.
    pub fn validate(&self) -> Result<()> {
        if !(self.photo_tolerance_s.is_finite() && self.photo_tolerance_s >= 0.0) {
            return Err(Error::Config(
                "live.photo_tolerance_s must be a non-negative number".into(),
            ));
        }
        if let Some(p) = &self.prior {
            p.validate()?;
        }
        Ok(())
    }
}

/// One photo sent for relocalization and what came of it.
#[derive(Debug, Clone, PartialEq)]
pub struct JobRecord {
    /// Step index the photo was taken at.
    pub step: usize,
    /// Step time, seconds.
    pub step_t: f64,
    /// The photo.
    pub photo: Photo,
    /// The prior sent with it.
    pub prior: Option<PriorHint>,
    /// The pose found, if any.
    pub pose: Option<CameraPose>,
    /// The fix given to the fusion (moved to the step's time when configured).
    pub fix: Option<Fix>,
    /// Processing time, seconds.
    pub latency_s: f64,
    /// Time waiting in the queue, seconds.
    pub queued_s: f64,
    /// Worker index.
    pub worker: usize,
    /// Stage times `(name, ms)`.
    pub stages: Vec<(String, f64)>,
}

/// Median, 90th percentile and maximum of a sample (0 when empty).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct Percentiles {
    /// Median.
    pub median: f64,
    /// 90th percentile (nearest rank).
    pub p90: f64,
    /// Maximum.
    pub max: f64,
}

impl Percentiles {
    /// Of `values` (any order).
    pub fn of(values: &[f64]) -> Self {
        let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        if v.is_empty() {
            return Self::default();
        }
        v.sort_by(f64::total_cmp);
        let rank = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
        Percentiles {
            median: rank(0.5),
            p90: rank(0.9),
            max: v[v.len() - 1],
        }
    }
}

/// Counts and timings of a run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct LiveStats {
    /// PDR steps.
    pub steps: usize,
    /// Photos in the stream.
    pub photos: usize,
    /// Photos sent for relocalization (steps with a photo within the tolerance).
    pub jobs: usize,
    /// Photos localized (a pose came back).
    pub localized: usize,
    /// Photos sent but unreadable (missing, truncated or not an image): skipped with a warning,
    /// as a photo without a pose.
    pub unreadable: usize,
    /// Photos sent that do not fit their camera (another aspect ratio: rotated in their pixels,
    /// or cropped): skipped with a warning before any network runs, as a photo without a pose.
    pub camera_mismatch: usize,
    /// Worker threads.
    pub workers: usize,
    /// Relocalization processing time per photo, ms.
    pub latency_ms: Percentiles,
    /// Time in the queue per photo, ms (offline replay: the whole walk is queued at once).
    pub queued_ms: Percentiles,
    /// Duration of the IMU recording, s.
    pub walk_s: f64,
    /// Wall time of the run, s.
    pub wall_s: f64,
    /// `walk_s / wall_s`: above 1 is faster than real time.
    pub realtime_factor: f64,
    /// Photos per second the pool sustained (`jobs / sum of latencies * workers`).
    pub pool_photos_per_s: f64,
}

/// Everything a run produced.
#[derive(Debug, Clone)]
pub struct LiveOutput {
    /// Fusion trajectories and accounting.
    pub fusion: FusionOutput,
    /// One record per photo sent, in step order.
    pub jobs: Vec<JobRecord>,
    /// Counts and timings.
    pub stats: LiveStats,
}

/// Progress of a run, for a front end's progress bar.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    /// IMU time reached by PDR.
    pub imu_t: f64,
    /// Last IMU time of the recording.
    pub imu_end: f64,
    /// Photos submitted so far.
    pub jobs_submitted: usize,
    /// Photos back so far.
    pub jobs_done: usize,
}

/// Samples between two progress reports while PDR runs.
const PROGRESS_SAMPLES: usize = 500;

/// Runs the live pipeline over a recording and a photo stream with one worker per localizer.
///
/// # Errors
/// Invalid configurations, a localizer's error (naming the photo), or the fusion's error.
#[allow(clippy::too_many_arguments)]
pub fn run_live<L: PhotoLocalizer + 'static>(
    recording: &ImuRecording,
    mut photos: PhotoStream,
    pdr_config: &PdrConfig,
    fusion_config: &FusionConfig,
    methods: &[Method],
    live: &LiveConfig,
    localizers: Vec<L>,
    progress: &mut dyn FnMut(&Progress),
) -> Result<LiveOutput> {
    live.validate()?;
    let start = Instant::now();
    let mut pdr = Pdr::new(*pdr_config, recording.rate_hz, recording.has_gyro)?;
    let mut pool = WorkerPool::new(localizers)?;
    let workers = pool.workers();
    let estimate = SharedEstimate::default();
    let prior_method = methods
        .iter()
        .copied()
        .find(|m| matches!(m, Method::Paper | Method::Heading))
        .unwrap_or(methods.first().copied().unwrap_or(Method::Paper));
    let fusion = super::prior::EstimatingFusion::spawn(
        fusion_config,
        methods,
        live.record_factor_log,
        live.prior.map(|_| (prior_method, estimate.clone())),
    )?;
    let mut run = Run {
        seq: if live.align_fixes {
            Sequencer::aligning(fusion_config.mount_offset_rad)
        } else {
            Sequencer::new()
        },
        fusion,
        records: Vec::new(),
        jobs_submitted: 0,
        unreadable: 0,
        camera_mismatch: 0,
        fusion_stopped: false,
    };
    let photos_total = photos.len();
    let imu_end = recording.samples.last().map_or(0.0, |s| s.t);
    let walk_s = match recording.samples.first() {
        Some(a) => imu_end - a.t,
        None => 0.0,
    };
    let report = |run: &Run, imu_t: f64, progress: &mut dyn FnMut(&Progress)| {
        progress(&Progress {
            imu_t,
            imu_end,
            jobs_submitted: run.jobs_submitted,
            jobs_done: run.records.len(),
        });
    };
    for (i, sample) in recording.samples.iter().enumerate() {
        if let Some(step) = pdr.push(sample) {
            run.on_step(step, sample.t, &mut photos, &mut pool, live, &estimate)?;
        }
        for r in pool.ready() {
            run.on_result(r)?;
        }
        run.release();
        if i % PROGRESS_SAMPLES == 0 {
            report(&run, sample.t, progress);
        }
    }
    for step in pdr.finish() {
        run.on_step(step, f64::INFINITY, &mut photos, &mut pool, live, &estimate)?;
    }
    report(&run, imu_end, progress);
    while let Some(r) = pool.wait()? {
        run.on_result(r)?;
        run.release();
        report(&run, imu_end, progress);
    }
    pool.shutdown()?;
    let Run {
        mut seq,
        fusion,
        mut records,
        unreadable,
        camera_mismatch,
        ..
    } = run;
    let mut fusion_send = |e: Event| fusion.send(e);
    seq.finish(&mut fusion_send);
    let localized = records.iter().filter(|r| r.pose.is_some()).count();
    let output = fusion.finish().map_err(|e| match e {
        // "No reliable fix" and the like: say what the photos gave, so a clock offset (no photo
        // near a step) or a map of another place (none localized) shows.
        Error::Invalid { path, message } => Error::invalid(
            path,
            format!(
                "{message} ({} of {photos_total} photos sent, {localized} localized, \
                 {unreadable} unreadable, {camera_mismatch} not fitting the camera)",
                records.len()
            ),
        ),
        other => other,
    })?;
    records.sort_by_key(|r| (r.step, r.photo.index));
    for r in &mut records {
        r.fix = r.fix.map(|f| seq.released_fix(r.step, f));
    }
    let wall_s = start.elapsed().as_secs_f64();
    let latencies: Vec<f64> = records.iter().map(|r| r.latency_s * 1e3).collect();
    let queued: Vec<f64> = records.iter().map(|r| r.queued_s * 1e3).collect();
    let busy: f64 = records.iter().map(|r| r.latency_s).sum();
    let stats = LiveStats {
        steps: seq.steps().len(),
        photos: photos_total,
        jobs: records.len(),
        localized,
        unreadable,
        camera_mismatch,
        workers,
        latency_ms: Percentiles::of(&latencies),
        queued_ms: Percentiles::of(&queued),
        walk_s,
        wall_s,
        realtime_factor: if wall_s > 0.0 { walk_s / wall_s } else { 0.0 },
        pool_photos_per_s: if busy > 0.0 {
            records.len() as f64 / busy * workers as f64
        } else {
            0.0
        },
    };
    Ok(LiveOutput {
        fusion: output,
        jobs: records,
        stats,
    })
}

/// The state of one run.
struct Run {
    seq: Sequencer,
    fusion: super::prior::EstimatingFusion,
    records: Vec<JobRecord>,
    jobs_submitted: usize,
    unreadable: usize,
    camera_mismatch: usize,
    fusion_stopped: bool,
}

impl Run {
    fn on_step(
        &mut self,
        step: crate::Step,
        now: f64,
        photos: &mut PhotoStream,
        pool: &mut WorkerPool,
        live: &LiveConfig,
        estimate: &SharedEstimate,
    ) -> Result<()> {
        let k = self.seq.on_step(step);
        if let Some(photo) = photos.take_nearest(step.t, live.photo_tolerance_s, now) {
            if live.in_lockstep() {
                while let Some(r) = pool.wait()? {
                    self.on_result(r)?;
                }
                self.release();
            }
            let prior = match &live.prior {
                Some(cfg) if !self.fusion_stopped => estimate
                    .wait_for_steps(self.seq.released())
                    .and_then(|e: LiveEstimate| cfg.hint(&e, self.seq.steps(), k)),
                _ => None,
            };
            self.seq.on_job(k);
            self.jobs_submitted += 1;
            pool.submit(LocalizeJob {
                step: k,
                step_t: step.t,
                photo,
                prior,
            })?;
        }
        Ok(())
    }

    fn on_result(&mut self, r: JobResult) -> Result<()> {
        let answer = match r.answer {
            Ok(answer) => answer,
            // An error about the photo file itself (a frame the camera left truncated, a photo
            // the camera does not fit): the walk goes on without this fix. Any other error (the
            // networks, the map) stops it.
            Err(e) => match PhotoSkipped::of(&e, &r.job.photo.path) {
                Some(kind) => {
                    tracing::warn!("photo skipped (no fix from it): {e}");
                    match kind {
                        PhotoSkipped::CameraMismatch => self.camera_mismatch += 1,
                        PhotoSkipped::Unreadable => self.unreadable += 1,
                    }
                    LocalizeAnswer::default()
                }
                None => {
                    return Err(Error::invalid(
                        &r.job.photo.path,
                        format!("relocalization failed: {e}"),
                    ))
                }
            },
        };
        // Raw here; `fix` of the record is set as released once every step is known.
        let fix = answer.pose.map(|p| p.to_fix(r.job.photo.t));
        self.seq.on_result(r.job.step, fix);
        self.records.push(JobRecord {
            step: r.job.step,
            step_t: r.job.step_t,
            photo: r.job.photo,
            prior: r.job.prior,
            pose: answer.pose,
            fix,
            latency_s: r.latency_s,
            queued_s: r.queued_s,
            worker: r.worker,
            stages: answer.stages,
        });
        Ok(())
    }

    fn release(&mut self) {
        if self.fusion_stopped {
            return;
        }
        let fusion = &self.fusion;
        let mut send = |e: Event| fusion.send(e);
        // A stopped fusion thread reports its error from finish().
        self.fusion_stopped = !self.seq.release(&mut send);
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;

    #[test]
    fn percentiles_by_nearest_rank() {
        let p = Percentiles::of(&[5.0, 1.0, 3.0, 2.0, 4.0, 6.0, 7.0, 8.0, 9.0, 10.0]);
        assert_eq!((p.median, p.p90, p.max), (5.0, 9.0, 10.0));
        assert_eq!(Percentiles::of(&[]), Percentiles::default());
    }

    #[test]
    fn bad_tolerance_is_refused() {
        let c = LiveConfig {
            photo_tolerance_s: -1.0,
            ..LiveConfig::default()
        };
        assert!(c.validate().is_err());
    }
}
