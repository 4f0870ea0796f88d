//! Ground-truth steps for evaluating step detection (Oxford Step Counter dataset, CC BY 4.0).
//!
//! - User walk CSV (header-less `timestamp_ns,accx,accy,accz,steps_app,steps_groundtruth,
//!   steps_hw`, cumulative counts): the ground-truth count is the final `steps_groundtruth`.
//! - Foot-switch file `stepcounter.csv` (header-less `ts_ns,foot1,foot2`, contact states 0/1):
//!   a step is each 0→1 transition of `foot1` or `foot2` from one row to the next, timed at the
//!   row where it happens. Times are returned in seconds since a clock origin in nanoseconds: the
//!   first timestamp of the matching accelerometer file ([`read_oxford_origin_ns`]), which is
//!   where `reloc_pdr_core::imu` puts t = 0 for Oxford files.
//!
//! Metrics: count error `(detected − truth) / truth`; step-time precision and recall with a
//! one-to-one matching of detected to reference times within ±tolerance.

use std::io::BufRead;
use std::path::Path;

use reloc_pdr_core::imu::OXFORD_WALK_COLUMNS;
use reloc_pdr_core::io::open_text;

use crate::error::{EvalError, Result};

/// Index of `steps_groundtruth`.
const GROUNDTRUTH_COLUMN: usize = 5;
/// Columns of a foot-switch file.
const FOOT_SWITCH_FIELDS: [&str; 3] = ["ts_ns", "foot1", "foot2"];
/// Seconds per nanosecond.
const SECONDS_PER_NS: f64 = 1e-9;

/// The non-blank lines of a header-less comma file, split, with their 1-based line numbers;
/// each must have `fields.len()` columns.
fn rows(path: &Path, fields: &[&str]) -> Result<Vec<(usize, Vec<String>)>> {
    let mut out = Vec::new();
    for (i, line) in open_text(path)?.lines().enumerate() {
        let line = line.map_err(|e| EvalError::io(path, e))?;
        if line.trim().is_empty() {
            continue;
        }
        let cols: Vec<String> = line.split(',').map(|c| c.trim().to_owned()).collect();
        if cols.len() != fields.len() {
            return Err(EvalError::parse(
                path,
                i + 1,
                "row",
                format!(
                    "{} fields, expected {} ({})",
                    cols.len(),
                    fields.len(),
                    fields.join(",")
                ),
            ));
        }
        out.push((i + 1, cols));
    }
    if out.is_empty() {
        return Err(EvalError::invalid(path, "no rows"));
    }
    Ok(out)
}

fn integer(text: &str, path: &Path, line: usize, field: &str) -> Result<i64> {
    text.parse::<i64>()
        .map_err(|_| EvalError::parse(path, line, field, format!("`{text}` is not an integer")))
}

/// The final ground-truth step count of an Oxford user walk CSV.
///
/// # Errors
/// Parse errors naming line and field; `Invalid` for an empty file or a count that decreases.
pub fn read_oxford_step_count(path: &Path) -> Result<u64> {
    let field = OXFORD_WALK_COLUMNS[GROUNDTRUTH_COLUMN];
    let mut last = 0;
    for (line, cols) in rows(path, &OXFORD_WALK_COLUMNS)? {
        let count = integer(&cols[GROUNDTRUTH_COLUMN], path, line, field)?;
        if count < last {
            return Err(EvalError::parse(
                path,
                line,
                field,
                "cumulative count decreases",
            ));
        }
        last = count;
    }
    u64::try_from(last).map_err(|_| EvalError::invalid(path, "negative step count"))
}

/// The first timestamp (nanoseconds) of an Oxford CSV (either layout): the clock origin.
///
/// # Errors
/// I/O errors; parse errors naming the line; `Invalid` for an empty file.
pub fn read_oxford_origin_ns(path: &Path) -> Result<i64> {
    for (i, line) in open_text(path)?.lines().enumerate() {
        let line = line.map_err(|e| EvalError::io(path, e))?;
        if let Some(first) = line.split(',').next().filter(|f| !f.trim().is_empty()) {
            return integer(first.trim(), path, i + 1, "timestamp_ns");
        }
    }
    Err(EvalError::invalid(path, "no rows"))
}

/// Step times of a foot-switch file, seconds since `origin_ns`.
///
/// # Errors
/// Parse errors naming line and field (states must be 0 or 1, timestamps increasing);
/// `Invalid` for an empty file.
pub fn read_foot_switch_steps(path: &Path, origin_ns: i64) -> Result<Vec<f64>> {
    let mut steps = Vec::new();
    let mut previous: Option<(i64, [i64; 2])> = None;
    for (line, cols) in rows(path, &FOOT_SWITCH_FIELDS)? {
        let ts = integer(&cols[0], path, line, FOOT_SWITCH_FIELDS[0])?;
        let mut state = [0; 2];
        for (k, s) in state.iter_mut().enumerate() {
            let field = FOOT_SWITCH_FIELDS[k + 1];
            *s = integer(&cols[k + 1], path, line, field)?;
            if !matches!(*s, 0 | 1) {
                return Err(EvalError::parse(
                    path,
                    line,
                    field,
                    "contact state must be 0 or 1",
                ));
            }
        }
        if let Some((prev_ts, prev_state)) = previous {
            if ts <= prev_ts {
                return Err(EvalError::parse(
                    path,
                    line,
                    "ts_ns",
                    "timestamps must increase",
                ));
            }
            let t = (i128::from(ts) - i128::from(origin_ns)) as f64 * SECONDS_PER_NS;
            for k in 0..2 {
                if prev_state[k] == 0 && state[k] == 1 {
                    steps.push(t);
                }
            }
        }
        previous = Some((ts, state));
    }
    Ok(steps)
}

/// Relative count error `(detected − truth) / truth` (0 when both are 0).
pub fn count_error(detected: usize, truth: u64) -> f64 {
    if truth == 0 {
        return if detected == 0 { 0.0 } else { f64::INFINITY };
    }
    (detected as f64 - truth as f64) / truth as f64
}

/// One-to-one matching of detected to reference step times.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepMatch {
    /// Detected steps.
    pub detected: usize,
    /// Reference steps.
    pub reference: usize,
    /// Detected steps matched to a reference step within the tolerance.
    pub matched: usize,
    /// `matched / detected` (1 when nothing was detected).
    pub precision: f64,
    /// `matched / reference` (1 when there is no reference step).
    pub recall: f64,
    /// Mean of (detected − reference) time over the matches, seconds (0 without match).
    pub mean_offset: f64,
}

/// Matches sorted `detected` and `reference` times one to one within `± tolerance` seconds,
/// greedily in time order (for interval tolerance on a line this maximises the matches).
pub fn match_steps(detected: &[f64], reference: &[f64], tolerance: f64) -> StepMatch {
    let (mut i, mut j, mut matched, mut offset_sum) = (0, 0, 0, 0.0);
    while i < detected.len() && j < reference.len() {
        let d = detected[i] - reference[j];
        if d.abs() <= tolerance {
            matched += 1;
            offset_sum += d;
            i += 1;
            j += 1;
        } else if d < 0.0 {
            i += 1;
        } else {
            j += 1;
        }
    }
    let ratio = |n: usize, of: usize| if of == 0 { 1.0 } else { n as f64 / of as f64 };
    StepMatch {
        detected: detected.len(),
        reference: reference.len(),
        matched,
        precision: ratio(matched, detected.len()),
        recall: ratio(matched, reference.len()),
        mean_offset: if matched == 0 {
            0.0
        } else {
            offset_sum / matched as f64
        },
    }
}

#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn foot_switch_steps_are_rising_edges_of_either_foot() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("stepcounter.csv");
        std::fs::write(
            &p,
            "1000000000,1,1\n1500000000,0,1\n2000000000,1,1\n2500000000,1,0\n3000000000,0,1\n",
        )
        .unwrap();
        let steps = read_foot_switch_steps(&p, 500_000_000).unwrap();
        assert_eq!(steps, vec![1.5, 2.5]);
    }

    #[test]
    fn foot_switch_errors_name_line_and_field() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("stepcounter.csv");
        std::fs::write(&p, "1,1,1\n2,2,1\n").unwrap();
        let e = read_foot_switch_steps(&p, 0).unwrap_err().to_string();
        assert!(e.contains(":2:") && e.contains("foot1"), "{e}");
        std::fs::write(&p, "1,1,1\n1,0,1\n").unwrap();
        let e = read_foot_switch_steps(&p, 0).unwrap_err().to_string();
        assert!(e.contains(":2:") && e.contains("ts_ns"), "{e}");
    }

    #[test]
    fn oxford_count_is_the_final_groundtruth() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("walk.csv");
        std::fs::write(&p, "10,0,0,9.8,0,0,0\n20,0,0,9.8,1,1,0\n30,0,0,9.8,3,2,0\n").unwrap();
        assert_eq!(read_oxford_step_count(&p).unwrap(), 2);
        assert_eq!(read_oxford_origin_ns(&p).unwrap(), 10);
        std::fs::write(&p, "10,0,0,9.8,0,0,0\n20,0,0,9.8,1,x,0\n").unwrap();
        let e = read_oxford_step_count(&p).unwrap_err().to_string();
        assert!(e.contains(":2:") && e.contains("steps_groundtruth"), "{e}");
    }

    #[test]
    fn matching_is_one_to_one_within_tolerance() {
        let reference = [1.0, 2.0, 3.0, 4.0];
        let detected = [1.1, 1.2, 2.9, 4.5];
        let m = match_steps(&detected, &reference, 0.25);
        assert_eq!(m.matched, 2);
        assert!((m.precision - 0.5).abs() < 1e-12 && (m.recall - 0.5).abs() < 1e-12);
        assert!((m.mean_offset - 0.0).abs() < 1e-12);
        assert!((count_error(330, 326) - 4.0 / 326.0).abs() < 1e-12);
    }
}
