//! Attaching fixes to step nodes: each reliable fix goes to the step nearest in time (the paper
//! triggers photos at steps). A fix arriving after the newest step waits for the next step to
//! decide which is nearer. Fixes farther than `max_fix_interval_s` from every step, before the
//! first step or after the last one are dropped, logged (`tracing::warn`) and counted; fixes
//! with too few inliers are skipped (the paper's reliability test) and counted.

use serde::Serialize;

use super::config::FusionConfig;
use super::observations::Fix;
use crate::Step;

/// Counts of fixes that did not reach the graph.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct FixCounts {
    /// Fixes received.
    pub received: usize,
    /// Fixes attached to a step (reliable and near a step).
    pub attached: usize,
    /// Skipped: inliers not above `min_inliers`.
    pub unreliable: usize,
    /// Dropped: earlier than the first step by more than the interval.
    pub before_first_step: usize,
    /// Dropped: later than the last step by more than the interval (or no step at all).
    pub after_last_step: usize,
    /// Dropped: between two steps but farther than the interval from both.
    pub far_from_steps: usize,
}

/// A step with the fixes attached to it or, arriving late, to the step before it.
#[derive(Debug, Clone, PartialEq)]
pub struct AttachedStep {
    /// The new step.
    pub step: Step,
    /// Fixes attached to the previous step (they were nearer to it in time).
    pub fixes_prev: Vec<Fix>,
    /// Fixes attached to this step.
    pub fixes: Vec<Fix>,
}

/// The attachment state machine.
#[derive(Debug, Clone)]
pub struct Attacher {
    min_inliers: u32,
    max_interval: f64,
    pending: Vec<Fix>,
    last_step: Option<Step>,
    /// What happened to the fixes so far.
    pub counts: FixCounts,
}

impl Attacher {
    /// A new attacher with the reliability threshold and interval of `config`.
    pub fn new(config: &FusionConfig) -> Self {
        Attacher {
            min_inliers: config.min_inliers,
            max_interval: config.max_fix_interval_s,
            pending: Vec::new(),
            last_step: None,
            counts: FixCounts::default(),
        }
    }

    /// Receives a fix.
    pub fn on_fix(&mut self, fix: Fix) {
        self.counts.received += 1;
        if fix.inliers <= self.min_inliers {
            self.counts.unreliable += 1;
            tracing::debug!("fix at t={} skipped: {} inliers", fix.t, fix.inliers);
            return;
        }
        self.pending.push(fix);
    }

    /// Receives a step; returns it with the pending fixes attached.
    pub fn on_step(&mut self, step: Step) -> AttachedStep {
        let mut out = AttachedStep {
            step,
            fixes_prev: Vec::new(),
            fixes: Vec::new(),
        };
        for fix in std::mem::take(&mut self.pending) {
            let ds = (fix.t - step.t).abs();
            match self.last_step {
                None => {
                    if ds <= self.max_interval {
                        out.fixes.push(fix);
                    } else {
                        self.counts.before_first_step += 1;
                        tracing::warn!(
                            "fix at t={} dropped: {ds:.3} s before the first step",
                            fix.t
                        );
                    }
                }
                Some(prev) => {
                    let dp = (fix.t - prev.t).abs();
                    if dp <= ds && dp <= self.max_interval {
                        out.fixes_prev.push(fix);
                    } else if ds < dp && ds <= self.max_interval {
                        out.fixes.push(fix);
                    } else {
                        self.counts.far_from_steps += 1;
                        tracing::warn!(
                            "fix at t={} dropped: nearest step {:.3} s away (max {})",
                            fix.t,
                            dp.min(ds),
                            self.max_interval
                        );
                    }
                }
            }
        }
        self.counts.attached += out.fixes_prev.len() + out.fixes.len();
        self.last_step = Some(step);
        out
    }

    /// End of the stream: the pending fixes near the last step, for it.
    pub fn finish(&mut self) -> Vec<Fix> {
        let mut out = Vec::new();
        for fix in std::mem::take(&mut self.pending) {
            match self.last_step {
                Some(last) if (fix.t - last.t).abs() <= self.max_interval => out.push(fix),
                _ => {
                    self.counts.after_last_step += 1;
                    tracing::warn!("fix at t={} dropped: after the last step", fix.t);
                }
            }
        }
        self.counts.attached += out.len();
        out
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;

    fn step(t: f64, i: usize) -> Step {
        Step {
            t,
            step: i,
            x: 0.0,
            y: 0.0,
            heading: 0.0,
            step_length: 0.7,
        }
    }

    fn fix(t: f64, inliers: u32) -> Fix {
        Fix {
            t,
            x: 0.0,
            y: 0.0,
            camera_yaw: Some(0.0),
            inliers,
            position_sigma_m: None,
        }
    }

    #[test]
    fn fixes_go_to_the_nearest_step_or_are_counted_as_dropped() {
        let cfg = FusionConfig {
            max_fix_interval_s: 0.3,
            ..FusionConfig::default()
        };
        let mut a = Attacher::new(&cfg);
        a.on_fix(fix(-5.0, 100)); // far before the first step
        a.on_fix(fix(0.9, 100)); // near step 0
        a.on_fix(fix(0.95, 10)); // unreliable
        let s0 = a.on_step(step(1.0, 0));
        assert_eq!(s0.fixes.len(), 1);
        a.on_fix(fix(1.1, 100)); // nearer step 0 than step 1
        a.on_fix(fix(1.45, 100)); // nearer step 1
        let s1 = a.on_step(step(1.5, 1));
        assert_eq!((s1.fixes_prev.len(), s1.fixes.len()), (1, 1));
        a.on_fix(fix(3.0, 100)); // between 1.5 and 4.5, 1.5 s from both
        let s2 = a.on_step(step(4.5, 2));
        assert!(s2.fixes.is_empty() && s2.fixes_prev.is_empty());
        a.on_fix(fix(4.6, 100));
        a.on_fix(fix(9.0, 100));
        assert_eq!(a.finish().len(), 1);
        let c = a.counts;
        assert_eq!(c.received, 8);
        assert_eq!(c.unreliable, 1);
        assert_eq!(c.before_first_step, 1);
        assert_eq!(c.far_from_steps, 1);
        assert_eq!(c.after_last_step, 1);
        assert_eq!(c.attached, 4);
    }
}
