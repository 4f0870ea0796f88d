//! The relocalization worker pool: N threads, each owning its own [`PhotoLocalizer`]; jobs go
//! in through an unbounded channel (the submitter never waits), results come back through
//! another with their processing time and the time they waited in the queue.

use std::thread::JoinHandle;
use std::time::Instant;

use crossbeam_channel::{unbounded, Receiver, Sender};

use super::localizer::{LocalizeAnswer, LocalizeJob, PhotoLocalizer};
use crate::{Error, Result};

/// A finished job.
#[derive(Debug)]
pub struct JobResult {
    /// The job.
    pub job: LocalizeJob,
    /// The localizer's answer.
    pub answer: Result<LocalizeAnswer>,
    /// Seconds between submission and the start of processing.
    pub queued_s: f64,
    /// Seconds of processing (the relocalization latency of this photo).
    pub latency_s: f64,
    /// Worker that processed it.
    pub worker: usize,
}

/// The pool.
pub struct WorkerPool {
    jobs: Option<Sender<(LocalizeJob, Instant)>>,
    results: Receiver<JobResult>,
    handles: Vec<JoinHandle<()>>,
    pending: usize,
}

impl WorkerPool {
    /// Starts one thread per localizer.
    ///
    /// # Errors
    /// [`Error::Config`] without localizer; [`Error::Io`] when a thread cannot be spawned.
    pub fn new<L: PhotoLocalizer + 'static>(localizers: Vec<L>) -> Result<Self> {
        if localizers.is_empty() {
            return Err(Error::Config(
                "the worker pool needs at least one localizer".into(),
            ));
        }
        let (job_tx, job_rx) = unbounded::<(LocalizeJob, Instant)>();
        let (res_tx, res_rx) = unbounded::<JobResult>();
        let mut handles = Vec::new();
        for (worker, mut loc) in localizers.into_iter().enumerate() {
            let job_rx = job_rx.clone();
            let res_tx = res_tx.clone();
            let h = std::thread::Builder::new()
                .name(format!("reloc-{worker}"))
                .spawn(move || {
                    for (job, submitted) in job_rx {
                        let start = Instant::now();
                        let answer = loc.localize(&job);
                        let result = JobResult {
                            job,
                            answer,
                            queued_s: (start - submitted).as_secs_f64(),
                            latency_s: start.elapsed().as_secs_f64(),
                            worker,
                        };
                        if res_tx.send(result).is_err() {
                            break;
                        }
                    }
                })
                .map_err(|e| Error::io("<relocalization worker>", e))?;
            handles.push(h);
        }
        Ok(WorkerPool {
            jobs: Some(job_tx),
            results: res_rx,
            handles,
            pending: 0,
        })
    }

    /// Number of worker threads.
    pub fn workers(&self) -> usize {
        self.handles.len()
    }

    /// Jobs submitted and not yet returned.
    pub fn pending(&self) -> usize {
        self.pending
    }

    /// Queues a job without waiting.
    ///
    /// # Errors
    /// When every worker has stopped (a worker panicked).
    pub fn submit(&mut self, job: LocalizeJob) -> Result<()> {
        let sent = self
            .jobs
            .as_ref()
            .is_some_and(|tx| tx.send((job, Instant::now())).is_ok());
        if !sent {
            return Err(Error::invalid(
                "<relocalization workers>",
                "every worker has stopped",
            ));
        }
        self.pending += 1;
        Ok(())
    }

    /// The results that are ready, without waiting.
    pub fn ready(&mut self) -> Vec<JobResult> {
        let out: Vec<JobResult> = self.results.try_iter().collect();
        self.pending -= out.len();
        out
    }

    /// Waits for the next result; None when nothing is pending.
    ///
    /// # Errors
    /// When the workers stopped with jobs pending (a worker panicked).
    pub fn wait(&mut self) -> Result<Option<JobResult>> {
        if self.pending == 0 {
            return Ok(None);
        }
        match self.results.recv() {
            Ok(r) => {
                self.pending -= 1;
                Ok(Some(r))
            }
            Err(_) => Err(Error::invalid(
                "<relocalization workers>",
                "a worker stopped with jobs pending (it panicked)",
            )),
        }
    }

    /// Stops the workers (after the queued jobs) and joins them.
    ///
    /// # Errors
    /// When a worker panicked.
    pub fn shutdown(mut self) -> Result<()> {
        self.jobs = None;
        let mut panicked = false;
        for h in self.handles.drain(..) {
            panicked |= h.join().is_err();
        }
        if panicked {
            return Err(Error::invalid(
                "<relocalization workers>",
                "a worker panicked",
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use std::path::PathBuf;

    use super::*;
    use crate::live::photos::Photo;

    struct Slow(u64);
    impl PhotoLocalizer for Slow {
        fn localize(&mut self, _job: &LocalizeJob) -> Result<LocalizeAnswer> {
            std::thread::sleep(std::time::Duration::from_millis(self.0));
            Ok(LocalizeAnswer::default())
        }
    }

    fn job(step: usize) -> LocalizeJob {
        LocalizeJob {
            step,
            step_t: step as f64,
            photo: Photo {
                index: step,
                t: step as f64,
                path: PathBuf::from("x.png"),
            },
            prior: None,
        }
    }

    #[test]
    fn submit_never_waits_and_every_job_comes_back_once() {
        let mut pool = WorkerPool::new(vec![Slow(20), Slow(20)]).unwrap();
        let start = Instant::now();
        for k in 0..10 {
            pool.submit(job(k)).unwrap();
        }
        // Ten 20 ms jobs on two workers take >= 100 ms; submitting took far less.
        let submit_s = start.elapsed().as_secs_f64();
        assert_eq!(pool.pending(), 10);
        let mut seen = Vec::new();
        while let Some(r) = pool.wait().unwrap() {
            assert!(r.latency_s >= 0.019);
            seen.push(r.job.step);
        }
        assert!(submit_s < start.elapsed().as_secs_f64() / 2.0);
        seen.sort_unstable();
        assert_eq!(seen, (0..10).collect::<Vec<_>>());
        pool.shutdown().unwrap();
        assert!(WorkerPool::new(Vec::<Slow>::new()).is_err());
    }
}
