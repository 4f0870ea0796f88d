//! The fusion engine: attaches fixes to steps and feeds every requested method, either in the
//! caller's thread ([`Fusion`]) or in its own thread behind a channel ([`FusionThread`]), as in
//! the paper: PDR sends steps and fixes through an unbounded crossbeam channel and never waits
//! for the optimiser.

use std::thread::JoinHandle;

use crossbeam_channel::{unbounded, Sender};
use serde::Serialize;

use super::attach::{Attacher, FixCounts};
use super::config::FusionConfig;
use super::factor_log::LogRow;
use super::methods::{Method, MethodOutput, MethodRunner};
use super::observations::Fix;
use crate::{Error, Result, Step};

/// An input of the fusion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    /// A PDR step (PDR frame).
    Step(Step),
    /// A relocalization fix (map frame).
    Fix(Fix),
}

/// What happened to the inputs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct FusionSummary {
    /// Steps received.
    pub steps: usize,
    /// Fixes received and where they went.
    pub fixes: FixCounts,
    /// Fixes dropped because they came before the map frame existed and had no yaw.
    pub before_map_frame: usize,
}

/// Everything the fusion produced.
#[derive(Debug, Clone)]
pub struct FusionOutput {
    /// One output per requested method, in request order.
    pub methods: Vec<MethodOutput>,
    /// Input accounting.
    pub summary: FusionSummary,
    /// The factor log of the paper model, when requested.
    pub factor_log: Option<Vec<LogRow>>,
}

/// Synchronous fusion of an event stream.
pub struct Fusion {
    attacher: Attacher,
    runners: Vec<MethodRunner>,
    steps: usize,
}

impl Fusion {
    /// A fusion of `methods`; `record_log` keeps the factor log of [`Method::Paper`].
    ///
    /// # Errors
    /// [`Error::Config`] for an invalid configuration or an empty method list.
    pub fn new(config: &FusionConfig, methods: &[Method], record_log: bool) -> Result<Self> {
        config.validate()?;
        if methods.is_empty() {
            return Err(Error::Config("no fusion method requested".into()));
        }
        let runners = methods
            .iter()
            .map(|m| MethodRunner::new(*m, config, record_log))
            .collect::<Result<Vec<_>>>()?;
        Ok(Fusion {
            attacher: Attacher::new(config),
            runners,
            steps: 0,
        })
    }

    /// Processes one event.
    ///
    /// # Errors
    /// When a graph cannot be solved.
    pub fn push(&mut self, event: Event) -> Result<()> {
        match event {
            Event::Fix(f) => self.attacher.on_fix(f),
            Event::Step(s) => {
                self.steps += 1;
                let attached = self.attacher.on_step(s);
                for r in &mut self.runners {
                    r.on_step(&attached)?;
                }
            }
        }
        Ok(())
    }

    /// The live estimate of `method` (see [`MethodRunner::live_estimate`]); None when the
    /// method was not requested or is not placed in the map yet.
    pub fn live_estimate(&self, method: Method) -> Option<(Step, Option<[[f64; 2]; 2]>)> {
        self.runners
            .iter()
            .find(|r| r.method() == method)?
            .live_estimate()
    }

    /// Ends the stream and returns the outputs.
    ///
    /// # Errors
    /// When no step arrived, PDR could not be placed in the map, or solving fails.
    pub fn finish(mut self) -> Result<FusionOutput> {
        if self.steps == 0 {
            return Err(Error::invalid("<fusion>", "no PDR step to fuse"));
        }
        let last = self.attacher.finish();
        let mut methods = Vec::new();
        let mut factor_log = None;
        let mut before_map_frame = 0;
        for r in self.runners {
            before_map_frame = before_map_frame.max(r.dropped_before_frame);
            let (out, log) = r.finish(&last)?;
            methods.push(out);
            if log.is_some() {
                factor_log = log;
            }
        }
        Ok(FusionOutput {
            methods,
            summary: FusionSummary {
                steps: self.steps,
                fixes: self.attacher.counts,
                before_map_frame,
            },
            factor_log,
        })
    }
}

/// Fusion in its own thread, optionally holding the time-sorted fixes of an observations file
/// and sending each just before the first step later than it (so the fusion sees events in time
/// order, as live).
pub struct FusionThread {
    sender: Sender<Event>,
    handle: JoinHandle<Result<FusionOutput>>,
    fixes: Vec<Fix>,
    next_fix: usize,
}

impl FusionThread {
    /// Starts the fusion thread.
    ///
    /// # Errors
    /// As [`Fusion::new`].
    pub fn spawn(config: &FusionConfig, methods: &[Method], record_log: bool) -> Result<Self> {
        let mut fusion = Fusion::new(config, methods, record_log)?;
        let (sender, receiver) = unbounded::<Event>();
        let handle = std::thread::Builder::new()
            .name("fusion".into())
            .spawn(move || {
                for event in receiver {
                    fusion.push(event)?;
                }
                fusion.finish()
            })
            .map_err(|e| Error::io("<fusion thread>", e))?;
        Ok(FusionThread {
            sender,
            handle,
            fixes: Vec::new(),
            next_fix: 0,
        })
    }

    /// Starts the fusion thread with the fixes of a file, sent by [`FusionThread::send_step`] in
    /// time order with the steps.
    ///
    /// # Errors
    /// As [`Fusion::new`].
    pub fn spawn_with_fixes(
        config: &FusionConfig,
        methods: &[Method],
        record_log: bool,
        mut fixes: Vec<Fix>,
    ) -> Result<Self> {
        fixes.sort_by(|a, b| a.t.total_cmp(&b.t));
        let mut thread = Self::spawn(config, methods, record_log)?;
        thread.fixes = fixes;
        Ok(thread)
    }

    /// Sends the held fixes not later than `step`, then `step`, without waiting. Returns false
    /// when the fusion thread has stopped.
    pub fn send_step(&mut self, step: Step) -> bool {
        while self.next_fix < self.fixes.len() && self.fixes[self.next_fix].t <= step.t {
            if !self.send(Event::Fix(self.fixes[self.next_fix])) {
                return false;
            }
            self.next_fix += 1;
        }
        self.send(Event::Step(step))
    }

    /// Sends an event without waiting (the channel is unbounded). Returns false when the
    /// fusion thread has stopped (its error is returned by [`FusionThread::finish`]).
    pub fn send(&self, event: Event) -> bool {
        self.sender.send(event).is_ok()
    }

    /// Closes the stream and waits for the outputs.
    ///
    /// # Errors
    /// The fusion's error, or a panic of the fusion thread reported as an error.
    pub fn finish(self) -> Result<FusionOutput> {
        for f in &self.fixes[self.next_fix..] {
            if self.sender.send(Event::Fix(*f)).is_err() {
                break;
            }
        }
        drop(self.sender);
        self.handle
            .join()
            .map_err(|_| Error::invalid("<fusion thread>", "the fusion thread panicked"))?
    }
}

/// Runs the fusion thread over a step stream and fixes (see [`FusionThread::send_step`]).
///
/// # Errors
/// As [`Fusion::finish`].
pub fn run(
    steps: impl IntoIterator<Item = Step>,
    fixes: &[Fix],
    config: &FusionConfig,
    methods: &[Method],
    record_log: bool,
) -> Result<FusionOutput> {
    let mut thread = FusionThread::spawn_with_fixes(config, methods, record_log, fixes.to_vec())?;
    for step in steps {
        if !thread.send_step(step) {
            break;
        }
    }
    thread.finish()
}
