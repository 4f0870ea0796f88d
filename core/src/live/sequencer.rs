//! Ordering the fusion's input while relocalization runs behind: a fix must reach the fusion
//! before the step after the one it was taken at, or the fusion's attacher
//! ([`crate::fusion::attach::Attacher`], which only looks at the newest step and the one before)
//! cannot attach it there. PDR never waits: its steps are buffered here and released to the
//! fusion as soon as every relocalization job of the earlier steps has come back. The fused
//! live estimate therefore lags PDR by at most one relocalization latency.
//!
//! Each fix is moved to the time of its step (`align`): the photo nearest a step is up to half
//! a frame interval (about 0.17 s at 3 Hz, 0.2 m of walking) away from it, and the fusion
//! places a fix on its step's node. The PDR displacement between photo time and step time
//! (PDR positions interpolated linearly in time between steps) is rotated into the map by the
//! fix's own camera yaw against the PDR heading and added to the fix.

use std::collections::BTreeMap;

use crate::fusion::{Event, Fix};
use crate::Step;

/// The release buffer.
#[derive(Debug, Clone, Default)]
pub struct Sequencer {
    /// `Some(mount offset)`: fixes are moved to their step's time when released.
    align: Option<f64>,
    steps: Vec<Step>,
    next_release: usize,
    outstanding: BTreeMap<usize, usize>,
    ready: BTreeMap<usize, Vec<Fix>>,
}

impl Sequencer {
    /// An empty buffer that gives fixes as they came.
    pub fn new() -> Self {
        Self::default()
    }

    /// An empty buffer that moves each fix to its step's time when it releases it (see
    /// [`Sequencer::align`]; the step after it is known by then, so the motion is
    /// interpolated, not extrapolated, whatever the timing of the answer).
    pub fn aligning(mount_offset: f64) -> Self {
        Sequencer {
            align: Some(mount_offset),
            ..Self::default()
        }
    }

    /// The fix as this buffer releases it.
    pub fn released_fix(&self, k: usize, fix: Fix) -> Fix {
        match self.align {
            Some(offset) => self.align(k, fix, offset),
            None => fix,
        }
    }

    /// Every step received so far (PDR frame).
    pub fn steps(&self) -> &[Step] {
        &self.steps
    }

    /// Steps already given to the fusion.
    pub fn released(&self) -> usize {
        self.next_release
    }

    /// A new PDR step; returns its index.
    pub fn on_step(&mut self, step: Step) -> usize {
        self.steps.push(step);
        self.steps.len() - 1
    }

    /// A relocalization job was submitted for step `k`.
    pub fn on_job(&mut self, k: usize) {
        *self.outstanding.entry(k).or_insert(0) += 1;
    }

    /// The job of step `k` came back, with a fix or not.
    pub fn on_result(&mut self, k: usize, fix: Option<Fix>) {
        if let Some(n) = self.outstanding.get_mut(&k) {
            *n -= 1;
            if *n == 0 {
                self.outstanding.remove(&k);
            }
        }
        if let Some(f) = fix {
            self.ready.entry(k).or_default().push(f);
        }
    }

    /// Jobs not yet back.
    pub fn outstanding(&self) -> usize {
        self.outstanding.values().sum()
    }

    /// Sends every event that can go now, in order: the fixes of the earlier steps, then each
    /// step whose predecessors have all their fixes. Returns false when `send` did.
    pub fn release(&mut self, send: &mut dyn FnMut(Event) -> bool) -> bool {
        while self.next_release < self.steps.len() {
            let k = self.next_release;
            if self.outstanding.range(..k).next().is_some() {
                break;
            }
            if !self.send_fixes_before(k, send) {
                return false;
            }
            if !send(Event::Step(self.steps[k])) {
                return false;
            }
            self.next_release += 1;
        }
        true
    }

    /// End of the stream (no more steps, every job back): releases everything.
    pub fn finish(&mut self, send: &mut dyn FnMut(Event) -> bool) -> bool {
        self.outstanding.clear();
        self.release(send) && self.send_fixes_before(usize::MAX, send)
    }

    fn send_fixes_before(&mut self, k: usize, send: &mut dyn FnMut(Event) -> bool) -> bool {
        let keys: Vec<usize> = self.ready.range(..k).map(|(s, _)| *s).collect();
        for s in keys {
            for f in self.ready.remove(&s).unwrap_or_default() {
                if !send(Event::Fix(self.released_fix(s, f))) {
                    return false;
                }
            }
        }
        true
    }

    /// PDR position (PDR frame) at time `t`: linear in time between the steps around it;
    /// before the first step, the first step's position; after the last, extrapolated along
    /// the last step's heading at its speed.
    pub fn pdr_position_at(&self, t: f64) -> Option<[f64; 2]> {
        let steps = &self.steps;
        let first = steps.first()?;
        if t <= first.t {
            return Some([first.x, first.y]);
        }
        let i = steps.partition_point(|s| s.t <= t);
        if i < steps.len() {
            let (a, b) = (&steps[i - 1], &steps[i]);
            let u = if b.t > a.t {
                (t - a.t) / (b.t - a.t)
            } else {
                1.0
            };
            return Some([a.x + u * (b.x - a.x), a.y + u * (b.y - a.y)]);
        }
        let last = steps[steps.len() - 1];
        let speed = if steps.len() >= 2 {
            let prev = steps[steps.len() - 2];
            if last.t > prev.t {
                last.step_length / (last.t - prev.t)
            } else {
                0.0
            }
        } else {
            0.0
        };
        let d = speed * (t - last.t);
        Some([
            last.x + d * last.heading.cos(),
            last.y + d * last.heading.sin(),
        ])
    }

    /// The fix of a photo taken at `fix.t`, moved to the time of step `k` (see the module
    /// doc); `mount_offset` is the fusion's camera-yaw-to-heading offset. A fix without yaw
    /// keeps its position and only takes the step's time when `photo_t` equals it.
    pub fn align(&self, k: usize, fix: Fix, mount_offset: f64) -> Fix {
        let Some(step) = self.steps.get(k) else {
            return fix;
        };
        let (Some(yaw), Some(at_photo), Some(at_step)) = (
            fix.camera_yaw,
            self.pdr_position_at(fix.t),
            self.pdr_position_at(step.t),
        ) else {
            return fix;
        };
        let phi = yaw + mount_offset - step.heading;
        let (s, c) = phi.sin_cos();
        let d = [at_step[0] - at_photo[0], at_step[1] - at_photo[1]];
        Fix {
            t: step.t,
            x: fix.x + c * d[0] - s * d[1],
            y: fix.y + s * d[0] + c * d[1],
            ..fix
        }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;
    use crate::fusion::attach::Attacher;
    use crate::fusion::FusionConfig;

    fn step(k: usize) -> Step {
        Step {
            t: 1.0 + 0.5 * k as f64,
            step: k,
            x: 0.7 * k as f64,
            y: 0.0,
            heading: 0.0,
            step_length: 0.7,
        }
    }

    fn fix(t: f64, x: f64) -> Fix {
        Fix {
            t,
            x,
            y: 0.0,
            camera_yaw: Some(0.0),
            inliers: 200,
            position_sigma_m: None,
        }
    }

    /// Drives the attacher with what the sequencer releases; returns (step index, fix x) of
    /// every attached fix.
    fn attached_through(events: Vec<Event>) -> Vec<(usize, f64)> {
        let mut a = Attacher::new(&FusionConfig::default());
        let mut out = Vec::new();
        for e in events {
            match e {
                Event::Fix(f) => a.on_fix(f),
                Event::Step(s) => {
                    let att = a.on_step(s);
                    out.extend(att.fixes_prev.iter().map(|f| (s.step - 1, f.x)));
                    out.extend(att.fixes.iter().map(|f| (s.step, f.x)));
                }
            }
        }
        let last = a.finish();
        out.extend(last.iter().map(|f| (usize::MAX, f.x)));
        out
    }

    #[test]
    fn attacher_alone_drops_a_fix_that_comes_back_steps_late() {
        // Without the sequencer: the fix of step 1 arrives after steps 2..4 were fused.
        let mut events: Vec<Event> = (0..5).map(|k| Event::Step(step(k))).collect();
        events.insert(5, Event::Fix(fix(step(1).t, 42.0)));
        assert!(attached_through(events).is_empty());
    }

    #[test]
    fn a_late_fix_is_attached_to_the_step_it_was_taken_at() {
        let mut seq = Sequencer::new();
        let mut events = Vec::new();
        let mut send = |e: Event| {
            events.push(e);
            true
        };
        for k in 0..2 {
            seq.on_step(step(k));
        }
        seq.on_job(1);
        assert!(seq.release(&mut send));
        // Steps 2..4 arrive while the job of step 1 runs: held back.
        for k in 2..5 {
            seq.on_step(step(k));
            assert!(seq.release(&mut send));
        }
        assert_eq!(seq.released(), 2);
        seq.on_job(3);
        seq.on_result(1, Some(fix(step(1).t, 42.0)));
        assert!(seq.release(&mut send));
        // Step 3 is out, step 4 waits for the job of step 3.
        assert_eq!(seq.released(), 4);
        seq.on_result(3, None);
        assert!(seq.finish(&mut send));
        assert_eq!(seq.released(), 5);
        assert_eq!(attached_through(events), vec![(1, 42.0)]);
    }

    #[test]
    fn the_fix_of_the_last_step_is_kept() {
        let mut seq = Sequencer::new();
        let mut events = Vec::new();
        let mut send = |e: Event| {
            events.push(e);
            true
        };
        seq.on_step(step(0));
        seq.on_step(step(1));
        seq.on_job(1);
        seq.on_result(1, Some(fix(step(1).t, 7.0)));
        assert!(seq.finish(&mut send));
        assert_eq!(attached_through(events), vec![(usize::MAX, 7.0)]);
    }

    #[test]
    fn alignment_moves_the_fix_by_the_pdr_motion_in_the_map_frame() {
        let mut seq = Sequencer::new();
        for k in 0..4 {
            seq.on_step(step(k));
        }
        // PDR walks +x at 1.4 m/s; the map is PDR turned by 90 deg (camera yaw pi/2): a photo
        // 0.1 s before step 2 sees the phone 0.14 m short of it along map +y.
        let f = Fix {
            t: step(2).t - 0.1,
            x: 5.0,
            y: 2.0,
            camera_yaw: Some(std::f64::consts::FRAC_PI_2),
            inliers: 100,
            position_sigma_m: None,
        };
        let a = seq.align(2, f, 0.0);
        assert!((a.t - step(2).t).abs() < 1e-12);
        assert!((a.x - 5.0).abs() < 1e-9, "{a:?}");
        assert!((a.y - 2.14).abs() < 1e-9, "{a:?}");
        // After the last step: extrapolated at the last step's speed.
        let p = seq.pdr_position_at(step(3).t + 0.5).unwrap();
        assert!((p[0] - (2.1 + 0.7)).abs() < 1e-9);
        // No yaw: unchanged.
        let g = Fix {
            camera_yaw: None,
            ..f
        };
        assert_eq!(seq.align(2, g, 0.0), g);
    }
}
