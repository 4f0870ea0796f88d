//! Error statistics. An error is the distance between an aligned estimated position and the
//! reference position paired with it: horizontal (x, y) by default, as in the paper's tables, or
//! 3-D for TUM references (evo's APE translation part).
//!
//! RMSE = sqrt(mean e²); max; mean; median (mean of the two middle values for an even count).

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Which components enter a position error.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ErrorDims {
    /// x and y only (the paper's "horizontal positioning error"; evo `--project_to_plane xy`).
    #[default]
    Horizontal,
    /// x, y and z.
    #[serde(rename = "3d")]
    Full3d,
}

impl ErrorDims {
    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            ErrorDims::Horizontal => "horizontal",
            ErrorDims::Full3d => "3d",
        }
    }

    /// The error between two positions, metres.
    pub fn distance(self, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
        let d = a - b;
        match self {
            ErrorDims::Horizontal => d.x.hypot(d.y),
            ErrorDims::Full3d => d.norm(),
        }
    }
}

/// Summary statistics of a set of errors, metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorStats {
    /// Root mean square error.
    pub rmse: f64,
    /// Largest error.
    pub max: f64,
    /// Mean error.
    pub mean: f64,
    /// Median error.
    pub median: f64,
    /// Number of errors.
    pub n: usize,
}

/// Statistics of `errors`; `None` when empty.
pub fn error_stats(errors: &[f64]) -> Option<ErrorStats> {
    if errors.is_empty() {
        return None;
    }
    let n = errors.len();
    let sum_sq: f64 = errors.iter().map(|e| e * e).sum();
    let mut sorted = errors.to_vec();
    sorted.sort_by(f64::total_cmp);
    let median = if n % 2 == 1 {
        sorted[n / 2]
    } else {
        0.5 * (sorted[n / 2 - 1] + sorted[n / 2])
    };
    Some(ErrorStats {
        rmse: (sum_sq / n as f64).sqrt(),
        max: sorted[n - 1],
        mean: errors.iter().sum::<f64>() / n as f64,
        median,
        n,
    })
}

/// The empirical cumulative distribution of `errors`: sorted errors with the fraction of errors
/// at or below each, for CDF plots.
pub fn empirical_cdf(errors: &[f64]) -> Vec<(f64, f64)> {
    let mut sorted = errors.to_vec();
    sorted.sort_by(f64::total_cmp);
    let n = sorted.len() as f64;
    sorted
        .into_iter()
        .enumerate()
        .map(|(k, e)| (e, (k + 1) as f64 / n))
        .collect()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;

    #[test]
    fn stats_on_a_hand_computed_example() {
        // errors 3, 4, 0, 5: sum of squares 50, rmse sqrt(12.5), mean 3, median (3 + 4) / 2.
        let s = error_stats(&[3.0, 4.0, 0.0, 5.0]).unwrap();
        assert!((s.rmse - 12.5f64.sqrt()).abs() < 1e-12);
        assert_eq!((s.max, s.mean, s.median, s.n), (5.0, 3.0, 3.5, 4));
        assert_eq!(error_stats(&[2.0, 9.0, 1.0]).unwrap().median, 2.0);
        assert!(error_stats(&[]).is_none());
    }

    #[test]
    fn horizontal_errors_ignore_height() {
        let a = Vector3::new(3.0, 4.0, 12.0);
        let b = Vector3::zeros();
        assert_eq!(ErrorDims::Horizontal.distance(&a, &b), 5.0);
        assert_eq!(ErrorDims::Full3d.distance(&a, &b), 13.0);
    }

    #[test]
    fn cdf_is_sorted_and_ends_at_one() {
        let c = empirical_cdf(&[0.3, 0.1, 0.2, 0.4]);
        assert_eq!(c[0], (0.1, 0.25));
        assert_eq!(c[3], (0.4, 1.0));
    }
}
