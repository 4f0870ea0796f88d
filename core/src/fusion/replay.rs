//! Replays a factor log through the incremental smoother, one `update` row at a time, timing
//! each update (the time of inserting the rows since the previous update plus the update).

use std::io::Write;
use std::path::Path;
use std::time::Instant;

use nalgebra::SVector;
use serde::Serialize;

use super::factor_log::LogRow;
use super::factors::{PositionFix, Translation};
use super::smoother::{ChainSmoother, SmootherConfig};
use crate::io::write_atomic;
use crate::{Error, Result};

/// The smoother of 2-D position chains (the paper's model and the factor log).
pub type Point2Smoother = ChainSmoother<2, PositionFix, Translation>;

/// Timing statistics of a replay (per-update times in microseconds).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TimingStats {
    /// Variables (nodes) after the last update.
    pub n_vars: usize,
    /// Factors after the last update.
    pub n_factors: usize,
    /// Number of updates.
    pub n_updates: usize,
    /// Sum of all update times, seconds.
    pub total_update_seconds: f64,
    /// Median update time, microseconds.
    pub median: f64,
    /// 90th percentile, microseconds.
    pub p90: f64,
    /// 99th percentile, microseconds.
    pub p99: f64,
    /// Maximum, microseconds.
    pub max: f64,
}

impl TimingStats {
    /// Statistics of per-update durations in microseconds.
    pub fn from_micros(mut micros: Vec<f64>, n_vars: usize, n_factors: usize) -> Self {
        micros.sort_by(f64::total_cmp);
        let q = |p: f64| -> f64 {
            if micros.is_empty() {
                return 0.0;
            }
            // Nearest-rank percentile.
            let rank = ((p * micros.len() as f64).ceil() as usize).clamp(1, micros.len());
            micros[rank - 1]
        };
        TimingStats {
            n_vars,
            n_factors,
            n_updates: micros.len(),
            // `+ 0.0`: the empty `f64` sum is -0.0, which JSON would print as `-0.0`.
            total_update_seconds: micros.iter().sum::<f64>() * 1e-6 + 0.0,
            median: q(0.5),
            p90: q(0.9),
            p99: q(0.99),
            max: micros.last().copied().unwrap_or(0.0),
        }
    }
}

/// The result of a replay.
#[derive(Debug, Clone)]
pub struct Replay {
    /// Estimate of every node after the last update.
    pub estimates: Vec<[f64; 2]>,
    /// Timing.
    pub stats: TimingStats,
}

/// Feeds one log row (1-based `line` for errors) into the smoother.
fn insert(s: &mut Point2Smoother, row: &LogRow, line: usize, source: &Path) -> Result<()> {
    let bad = |m: String| Error::parse(source, line, "i", m);
    match *row {
        LogRow::Prior2 {
            i,
            z,
            sigma,
            kernel,
        } => {
            if s.is_empty() && i == 0 {
                s.push_first(SVector::<f64, 2>::new(z[0], z[1]))?;
            } else if i >= s.len() {
                return Err(bad(format!(
                    "prior2 on node {i}, but nodes 0..{} exist and a new node must be introduced \
                     by a between2 from its predecessor",
                    s.len()
                )));
            }
            s.add_unary(i, PositionFix { z, sigma, kernel })
        }
        LogRow::Between2 { i, j, d, sigma } => {
            if j != i + 1 {
                return Err(bad(format!(
                    "between2 {i}->{j}: the chain solver takes factors between consecutive nodes only"
                )));
            }
            if s.is_empty() && i == 0 {
                s.push_first(SVector::<f64, 2>::zeros())?;
            }
            if j != s.len() {
                return Err(bad(format!(
                    "between2 {i}->{j}: expected the next node {} (one between factor per pair)",
                    s.len()
                )));
            }
            s.push(Translation { d, sigma }).map(|_| ())
        }
        LogRow::Init2 { i, x } => {
            if !(s.is_empty() && i == 0) {
                return Err(bad(format!(
                    "init2 on node {i}: only the first node of an empty graph takes an initial value"
                )));
            }
            s.push_first(SVector::<f64, 2>::new(x[0], x[1])).map(|_| ())
        }
        LogRow::Update { .. } | LogRow::Solver(_) | LogRow::Converge { .. } => Ok(()),
    }
}

/// The solver settings of a replay: `config` when given, else the log's `solver` row, else the
/// defaults.
pub fn replay_config(rows: &[LogRow], config: Option<SmootherConfig>) -> SmootherConfig {
    config.unwrap_or_else(|| match rows.first() {
        Some(LogRow::Solver(c)) => *c,
        _ => SmootherConfig::default(),
    })
}

/// Replays `rows` with the solver settings of [`replay_config`]; a `converge` row runs the final
/// convergence pass (timed as an update). Errors name `source` and the row's line in `lines`
/// (the file line of each row, as [`super::factor_log::read_factor_log`] gives them; rows past
/// its end are numbered from line 2 on, as in a log without blank lines).
///
/// # Errors
/// A row that does not fit the chain, or a graph that is not determined at an update.
pub fn replay(
    rows: &[LogRow],
    lines: &[usize],
    config: Option<SmootherConfig>,
    source: &Path,
) -> Result<Replay> {
    let (s, micros) = replay_into(rows, lines, replay_config(rows, config), source)?;
    let stats = TimingStats::from_micros(micros, s.len(), s.factor_count());
    let estimates = s.estimates().iter().map(|v| [v[0], v[1]]).collect();
    Ok(Replay { estimates, stats })
}

/// Replays `rows` and returns the smoother after the last update with the per-update times
/// (microseconds).
///
/// # Errors
/// As [`replay`].
pub fn replay_into(
    rows: &[LogRow],
    lines: &[usize],
    config: SmootherConfig,
    source: &Path,
) -> Result<(Point2Smoother, Vec<f64>)> {
    let mut s = Point2Smoother::new(config)?;
    // The log gives the final size: reserve it, so the timed updates never copy the chain.
    let between = rows
        .iter()
        .filter(|r| matches!(r, LogRow::Between2 { .. }))
        .count();
    let priors = rows
        .iter()
        .filter(|r| matches!(r, LogRow::Prior2 { .. }))
        .count();
    s.reserve(between + 1, priors);
    let mut micros = Vec::new();
    let mut start = Instant::now();
    for (k, row) in rows.iter().enumerate() {
        let line = lines.get(k).copied().unwrap_or(k + 2);
        insert(&mut s, row, line, source)?;
        let solved = match *row {
            LogRow::Update { .. } => s.update().map(|_| true)?,
            LogRow::Converge {
                tolerance,
                max_passes,
                ..
            } => s.converge(tolerance, max_passes).map(|_| true)?,
            _ => false,
        };
        if solved {
            micros.push(start.elapsed().as_secs_f64() * 1e6);
            start = Instant::now();
        }
    }
    Ok((s, micros))
}

/// Writes estimates as CSV `i,x,y` atomically.
///
/// # Errors
/// I/O errors naming `path`.
pub fn write_estimates(path: &Path, estimates: &[[f64; 2]]) -> Result<()> {
    write_atomic(path, |w| {
        writeln!(w, "i,x,y").map_err(|e| Error::io(path, e))?;
        for (i, p) in estimates.iter().enumerate() {
            writeln!(w, "{i},{},{}", p[0], p[1]).map_err(|e| Error::io(path, e))?;
        }
        Ok(())
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;
    use crate::fusion::robust::Kernel;

    /// Two nodes 1 m apart and a prior on the second at (5, 1).
    fn two_nodes(kernel: Kernel) -> [LogRow; 2] {
        [
            LogRow::Between2 {
                i: 0,
                j: 1,
                d: [1.0, 0.0],
                sigma: [1.0, 1.0],
            },
            LogRow::Prior2 {
                i: 1,
                z: [5.0, 1.0],
                sigma: [0.1, 0.1],
                kernel,
            },
        ]
    }

    #[test]
    fn replay_solves_and_rejects_non_chain_rows() {
        let mut rows = two_nodes(Kernel::NONE).to_vec();
        rows.push(LogRow::Update { i: 1 });
        let r = replay(&rows, &[], None, Path::new("l.csv")).unwrap();
        assert!((r.estimates[0][0] - 4.0).abs() < 1e-9);
        assert_eq!(r.stats.n_vars, 2);
        assert_eq!(r.stats.n_factors, 2);
        assert_eq!(r.stats.n_updates, 1);
        let mut bad = rows.clone();
        bad.push(LogRow::Between2 {
            i: 1,
            j: 3,
            d: [0.0, 0.0],
            sigma: [1.0, 1.0],
        });
        let e = replay(&bad, &[], None, Path::new("l.csv"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("l.csv:5") && e.contains("consecutive"), "{e}");
    }

    #[test]
    fn solver_row_init2_and_converge_are_replayed() {
        let logged = SmootherConfig {
            max_iterations: 3,
            ..SmootherConfig::default()
        };
        let mut rows = vec![
            LogRow::Solver(logged),
            LogRow::Init2 {
                i: 0,
                x: [3.0, 4.0],
            },
        ];
        rows.extend(two_nodes(Kernel::tukey(4.685)));
        rows.extend([
            LogRow::Update { i: 1 },
            LogRow::Converge {
                i: 1,
                tolerance: 1e-9,
                max_passes: 50,
            },
        ]);
        assert_eq!(replay_config(&rows, None), logged);
        let other = SmootherConfig::default();
        assert_eq!(replay_config(&rows, Some(other)), other);
        assert_eq!(replay_config(&rows[1..], None), other);
        let (s, micros) = replay_into(&rows, &[], logged, Path::new("l.csv")).unwrap();
        // The update and the convergence pass are both timed.
        assert_eq!(micros.len(), 2);
        assert_eq!(s.initial_values()[0], SVector::<f64, 2>::new(3.0, 4.0));
        assert!((s.estimate(0)[0] - 4.0).abs() < 1e-9);
        let mut late = rows.clone();
        late.insert(
            3,
            LogRow::Init2 {
                i: 1,
                x: [0.0, 0.0],
            },
        );
        let e = replay(&late, &[], None, Path::new("l.csv"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("l.csv:5") && e.contains("init2"), "{e}");
    }

    /// The replay reserves the log's final size before the first update: a log of 200 states
    /// ends with exactly the storage reserved up front, not a grown (doubled) one.
    #[test]
    fn replay_reserves_the_logged_chain_up_front() {
        let mut rows = Vec::new();
        for i in 0..199 {
            rows.push(LogRow::Between2 {
                i,
                j: i + 1,
                d: [1.0, 0.0],
                sigma: [0.1, 0.1],
            });
            if i % 4 == 0 {
                rows.push(LogRow::Prior2 {
                    i: i + 1,
                    z: [i as f64 + 1.0, 0.0],
                    sigma: [0.2, 0.2],
                    kernel: Kernel::NONE,
                });
            }
            rows.push(LogRow::Update { i: i + 1 });
        }
        let config = SmootherConfig::default();
        let (s, _) = replay_into(&rows, &[], config, Path::new("l.csv")).unwrap();
        assert_eq!(s.len(), 200);
        let mut reserved = Point2Smoother::new(config).unwrap();
        reserved.reserve(200, 50);
        assert_eq!(s.memory_bytes(), reserved.memory_bytes());
    }

    #[test]
    fn percentiles_use_nearest_rank() {
        let s = TimingStats::from_micros((1..=100).map(f64::from).collect(), 1, 1);
        assert_eq!(s.median, 50.0);
        assert_eq!(s.p90, 90.0);
        assert_eq!(s.p99, 99.0);
        assert_eq!(s.max, 100.0);
    }

    #[test]
    fn a_log_without_updates_reports_positive_zero_time() {
        let s = TimingStats::from_micros(Vec::new(), 1, 0);
        assert!(s.total_update_seconds.is_sign_positive());
        let json = serde_json::to_string(&s).unwrap();
        assert!(json.contains("\"total_update_seconds\":0.0"), "{json}");
    }
}
