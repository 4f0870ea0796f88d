//! The optional PDR prior of a photo: the fusion's newest live estimate, carried forward to the
//! photo's step by the PDR motion since, with a search radius from the fused uncertainty and
//! the drift since. The fusion runs in [`EstimatingFusion`], a thread around
//! [`crate::fusion::Fusion`] that publishes its live estimate after each step when asked.

use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;

use crossbeam_channel::{unbounded, Sender};

use super::localizer::PriorHint;
use crate::fusion::{Event, Fusion, FusionConfig, FusionOutput, Method};
use crate::{Error, Result, Step};

/// The fusion's live estimate at one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LiveEstimate {
    /// Index of the step (PDR order) the estimate is for.
    pub step: usize,
    /// The fused state (map frame; heading in the map frame).
    pub state: Step,
    /// One-sigma horizontal position uncertainty, metres (`sqrt` of the covariance trace);
    /// None for methods without a covariance.
    pub sigma: Option<f64>,
}

#[derive(Debug, Default)]
struct State {
    estimate: Option<LiveEstimate>,
    processed_steps: usize,
    stopped: bool,
}

/// The newest live estimate, shared between the fusion thread and the pipeline, with the
/// number of steps the fusion has processed.
#[derive(Debug, Clone, Default)]
pub struct SharedEstimate(Arc<(Mutex<State>, Condvar)>);

impl SharedEstimate {
    /// The newest estimate, if any.
    pub fn get(&self) -> Option<LiveEstimate> {
        self.0 .0.lock().ok().and_then(|g| g.estimate)
    }

    fn update(&self, f: impl FnOnce(&mut State)) {
        if let Ok(mut g) = self.0 .0.lock() {
            f(&mut g);
        }
        self.0 .1.notify_all();
    }

    /// Waits until the fusion has processed `steps` steps (or stopped); returns the estimate.
    pub fn wait_for_steps(&self, steps: usize) -> Option<LiveEstimate> {
        let (lock, cvar) = &*self.0;
        let mut g = lock.lock().ok()?;
        while g.processed_steps < steps && !g.stopped {
            g = cvar.wait(g).ok()?;
        }
        g.estimate
    }
}

/// How the prior's radius is made.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PriorConfig {
    /// Radius = `sigmas` x the fused one-sigma uncertainty ...
    pub sigmas: f64,
    /// ... plus this fraction of the distance PDR walked since the estimate ...
    pub drift_fraction: f64,
    /// ... and at least this, metres.
    pub min_radius_m: f64,
}

impl Default for PriorConfig {
    fn default() -> Self {
        PriorConfig {
            sigmas: 3.0,
            drift_fraction: 0.1,
            min_radius_m: 3.0,
        }
    }
}

impl PriorConfig {
    /// Checks the values.
    ///
    /// # Errors
    /// [`Error::Config`] naming the field.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("sigmas", self.sigmas),
            ("drift_fraction", self.drift_fraction),
            ("min_radius_m", self.min_radius_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::Config(format!(
                    "live.prior.{name} must be a non-negative number"
                )));
            }
        }
        Ok(())
    }

    /// The prior of a photo at step `k` of `steps` (PDR frame) from the estimate `e` of an
    /// earlier (or the same) step; None when `e` is of a later step than `k`.
    pub fn hint(&self, e: &LiveEstimate, steps: &[Step], k: usize) -> Option<PriorHint> {
        if e.step > k || k >= steps.len() {
            return None;
        }
        let at = steps[e.step];
        let now = steps[k];
        // PDR motion since the estimate, turned into the map by the estimate's heading.
        let turn = e.state.heading - at.heading;
        let (s, c) = turn.sin_cos();
        let d = [now.x - at.x, now.y - at.y];
        let walked: f64 = steps[e.step + 1..=k].iter().map(|s| s.step_length).sum();
        let radius = (self.sigmas * e.sigma.unwrap_or(0.0) + self.drift_fraction * walked)
            .max(self.min_radius_m);
        Some(PriorHint {
            x: e.state.x + c * d[0] - s * d[1],
            y: e.state.y + s * d[0] + c * d[1],
            radius,
        })
    }
}

/// The fusion in its own thread (as [`crate::fusion::FusionThread`]), publishing the live
/// estimate of one method after each step when given a [`SharedEstimate`].
pub struct EstimatingFusion {
    sender: Sender<Event>,
    handle: JoinHandle<Result<FusionOutput>>,
}

impl EstimatingFusion {
    /// Starts the thread; `record_log` as in [`Fusion::new`]; `publish`: the method whose
    /// estimate to publish, and where.
    ///
    /// # Errors
    /// As [`Fusion::new`].
    pub fn spawn(
        config: &FusionConfig,
        methods: &[Method],
        record_log: bool,
        publish: Option<(Method, SharedEstimate)>,
    ) -> Result<Self> {
        let mut fusion = Fusion::new(config, methods, record_log)?;
        let (sender, receiver) = unbounded::<Event>();
        let handle = std::thread::Builder::new()
            .name("fusion".into())
            .spawn(move || {
                let mut steps = 0usize;
                let result = (|| {
                    for event in receiver {
                        let is_step = matches!(event, Event::Step(_));
                        fusion.push(event)?;
                        if let (true, Some((method, shared))) = (is_step, &publish) {
                            steps += 1;
                            let e =
                                fusion
                                    .live_estimate(*method)
                                    .map(|(state, cov)| LiveEstimate {
                                        step: steps - 1,
                                        state,
                                        sigma: cov.map(|c| (c[0][0] + c[1][1]).max(0.0).sqrt()),
                                    });
                            shared.update(|s| {
                                s.estimate = e;
                                s.processed_steps = steps;
                            });
                        }
                    }
                    Ok(())
                })();
                if let Some((_, shared)) = &publish {
                    shared.update(|s| s.stopped = true);
                }
                result.and_then(|()| fusion.finish())
            })
            .map_err(|e| Error::io("<fusion thread>", e))?;
        Ok(EstimatingFusion { sender, handle })
    }

    /// Sends an event without waiting; false when the thread has stopped (its error comes
    /// from [`EstimatingFusion::finish`]).
    pub fn send(&self, event: Event) -> bool {
        self.sender.send(event).is_ok()
    }

    /// Closes the stream and waits for the outputs.
    ///
    /// # Errors
    /// The fusion's error, or a panic of the thread reported as an error.
    pub fn finish(self) -> Result<FusionOutput> {
        drop(self.sender);
        self.handle
            .join()
            .map_err(|_| Error::invalid("<fusion thread>", "the fusion thread panicked"))?
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;

    #[test]
    fn hint_carries_the_estimate_forward_by_pdr_turned_into_the_map() {
        let steps: Vec<Step> = (0..5)
            .map(|k| Step {
                t: k as f64 * 0.5,
                step: k,
                x: 0.7 * k as f64,
                y: 0.0,
                heading: 0.0,
                step_length: 0.7,
            })
            .collect();
        // The map is PDR turned by +90 deg.
        let e = LiveEstimate {
            step: 1,
            state: Step {
                x: 10.0,
                y: 20.0,
                heading: std::f64::consts::FRAC_PI_2,
                ..steps[1]
            },
            sigma: Some(0.5),
        };
        let cfg = PriorConfig {
            sigmas: 3.0,
            drift_fraction: 0.1,
            min_radius_m: 1.0,
        };
        let h = cfg.hint(&e, &steps, 4).unwrap();
        assert!(
            (h.x - 10.0).abs() < 1e-9 && (h.y - 22.1).abs() < 1e-9,
            "{h:?}"
        );
        assert!((h.radius - (1.5 + 0.21)).abs() < 1e-9);
        assert!(cfg.hint(&e, &steps, 0).is_none());
        let none = LiveEstimate { sigma: None, ..e };
        assert!((cfg.hint(&none, &steps, 1).unwrap().radius - 1.0).abs() < 1e-12);
    }
}
