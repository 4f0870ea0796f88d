//! Raw sensor streams as read from a file, before resampling, and the time-order policy the
//! readers share.

use std::path::{Path, PathBuf};

use crate::{Error, Result};

/// Fewest raw samples a stream needs to be interpolated.
pub const MIN_RAW_SAMPLES: usize = 2;

/// One raw reading of a three-axis sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawSample {
    /// Time, seconds.
    pub t: f64,
    /// The reading: m/s² for an accelerometer, rad/s for a gyroscope, phone axes.
    pub v: [f64; 3],
}

/// The raw streams of one recording: each with its own strictly increasing timestamps, which
/// may be irregular and differ between the streams.
#[derive(Debug, Clone, PartialEq)]
pub struct RawImu {
    /// The file or folder it was read from.
    pub source: PathBuf,
    /// Accelerometer, m/s² including gravity.
    pub acc: Vec<RawSample>,
    /// Gyroscope, rad/s; `None` when the recording has none.
    pub gyro: Option<Vec<RawSample>>,
}

/// What a reader does with a timestamp that is not after the previous one of its stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum TimePolicy {
    /// Any non-increasing time is an error (the canonical CSV).
    Strict,
    /// Exact duplicates of the previous time are dropped and counted (real logs whose clock
    /// resolution is coarser than the sample period); earlier times are an error.
    DropDuplicates,
}

/// Collects one stream, enforcing the [`TimePolicy`] line by line.
pub(super) struct StreamBuilder<'a> {
    path: &'a Path,
    time_field: &'static str,
    policy: TimePolicy,
    samples: Vec<RawSample>,
    dropped: usize,
}

impl<'a> StreamBuilder<'a> {
    /// A builder for the stream read from `path`, whose time column is called `time_field`.
    pub(super) fn new(
        path: &'a Path,
        time_field: &'static str,
        policy: TimePolicy,
        capacity: usize,
    ) -> Self {
        Self {
            path,
            time_field,
            policy,
            samples: Vec::with_capacity(capacity),
            dropped: 0,
        }
    }

    /// Appends the sample of 1-based `line`.
    pub(super) fn push(&mut self, line: usize, t: f64, v: [f64; 3]) -> Result<()> {
        if let Some(last) = self.samples.last() {
            if t <= last.t {
                if t == last.t && self.policy == TimePolicy::DropDuplicates {
                    self.dropped += 1;
                    return Ok(());
                }
                return Err(Error::parse(
                    self.path,
                    line,
                    self.time_field,
                    format!(
                        "time {t} is not after the previous sample's {}: timestamps must \
                         increase strictly",
                        last.t
                    ),
                ));
            }
        }
        self.samples.push(RawSample { t, v });
        Ok(())
    }

    /// The collected stream; warns about dropped duplicates.
    ///
    /// # Errors
    /// [`Error::Invalid`] with fewer than [`MIN_RAW_SAMPLES`] samples.
    pub(super) fn finish(self, what: &str) -> Result<Vec<RawSample>> {
        if self.dropped > 0 {
            tracing::warn!(
                path = %self.path.display(),
                dropped = self.dropped,
                "{what}: dropped {} samples whose timestamp duplicates the previous one",
                self.dropped
            );
        }
        if self.samples.len() < MIN_RAW_SAMPLES {
            return Err(Error::invalid(
                self.path,
                format!(
                    "{what}: {} samples, at least {MIN_RAW_SAMPLES} are needed",
                    self.samples.len()
                ),
            ));
        }
        Ok(self.samples)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;

    #[test]
    fn strict_rejects_duplicate_and_names_line() {
        let p = Path::new("x.csv");
        let mut b = StreamBuilder::new(p, "t", TimePolicy::Strict, 4);
        b.push(2, 0.0, [0.0; 3]).unwrap();
        let e = b.push(3, 0.0, [0.0; 3]).unwrap_err().to_string();
        assert!(e.contains("x.csv:3") && e.contains("`t`"), "{e}");
    }

    #[test]
    fn drop_duplicates_keeps_first_and_rejects_backwards() {
        let p = Path::new("x.txt");
        let mut b = StreamBuilder::new(p, "ts", TimePolicy::DropDuplicates, 4);
        b.push(1, 0.0, [1.0; 3]).unwrap();
        b.push(2, 0.0, [2.0; 3]).unwrap();
        b.push(3, 0.5, [3.0; 3]).unwrap();
        assert!(b.push(4, 0.4, [0.0; 3]).is_err());
        let s = b.finish("acc").unwrap();
        assert_eq!(s.len(), 2);
        assert_eq!(s[0].v, [1.0; 3]);
    }

    #[test]
    fn too_few_samples_is_invalid() {
        let p = Path::new("x.txt");
        let mut b = StreamBuilder::new(p, "ts", TimePolicy::Strict, 1);
        b.push(1, 0.0, [0.0; 3]).unwrap();
        let e = b.finish("acc").unwrap_err();
        assert!(matches!(e, Error::Invalid { .. }), "{e}");
    }
}
