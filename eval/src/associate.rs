//! Association of estimate and reference points in time (both in the reference clock, i.e. after
//! the time offset has been applied to the estimate).
//!
//! - [`Association::Interpolate`] (default, the paper's marker evaluation): at every reference
//!   time the estimate is interpolated linearly in time between its two neighbouring points.
//!   Reference times outside the estimate's time span are dropped and counted, never extrapolated,
//!   except that a reference time at most `end_hold_s` after the estimate's last point takes that
//!   last position: a step-wise estimate ends at the walker's last detected step, and a walker who
//!   reaches the final marker a few hundredths of a second later is still there (default
//!   [`DEFAULT_END_HOLD_S`]).
//! - [`Association::Nearest`] (evo's `evo_ape tum` association): starting from the trajectory
//!   with fewer poses (the estimate when both have as many), each of its stamps is paired with the
//!   nearest stamp of the other one when they differ by at most `max_time_diff` seconds (evo's
//!   `--t_max_diff`, default 0.01 s); ties go to the earlier stamp, as in evo's
//!   `matching_time_indices`.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::estimate::EstimatePoint;
use crate::reference::RefPoint;

/// How long after its last point an estimate holds its last position for interpolation, seconds.
pub const DEFAULT_END_HOLD_S: f64 = 1.0;

/// evo's default `--t_max_diff`, seconds.
pub const EVO_DEFAULT_MAX_TIME_DIFF_S: f64 = 0.01;

/// How estimate and reference points are paired.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Association {
    /// Interpolate the estimate linearly at every reference time.
    #[default]
    Interpolate,
    /// Pair nearest stamps within a maximum time difference (evo).
    Nearest,
}

impl Association {
    /// The lower-case name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Association::Interpolate => "interpolate",
            Association::Nearest => "nearest",
        }
    }
}

/// One associated pair of positions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pair {
    /// Time of the reference point, seconds (reference clock).
    pub t: f64,
    /// Index of the reference point.
    pub ref_index: usize,
    /// Reference position, metres.
    pub reference: Vector3<f64>,
    /// Estimated position at (or nearest to) `t`, metres.
    pub estimate: Vector3<f64>,
    /// The estimate's step count at `t`: the step index of its last point at or before `t`.
    pub step: usize,
}

/// The result of an association.
#[derive(Debug, Clone, PartialEq)]
pub struct Associated {
    /// Pairs in time order.
    pub pairs: Vec<Pair>,
    /// Reference points that could not be paired (outside the estimate's span, or no stamp
    /// within the maximum time difference).
    pub dropped: usize,
}

/// Linear interpolation in time over points sorted by time: the position at `t` and the index of
/// the point at or before `t`; `None` when `t` lies outside `[first, last]`.
pub fn interpolate_at<T>(
    items: &[T],
    t: f64,
    time: impl Fn(&T) -> f64,
    position: impl Fn(&T) -> Vector3<f64>,
) -> Option<(Vector3<f64>, usize)> {
    let (first, last) = (items.first()?, items.last()?);
    if t < time(first) || t > time(last) {
        return None;
    }
    // First index with time > t; the point at or before t is the one before it.
    let upper = items.partition_point(|p| time(p) <= t);
    let lower = upper.saturating_sub(1);
    if upper >= items.len() {
        return Some((position(&items[lower]), lower));
    }
    let (a, b) = (&items[lower], &items[upper]);
    let dt = time(b) - time(a);
    let w = if dt > 0.0 { (t - time(a)) / dt } else { 0.0 };
    Some((position(a) + (position(b) - position(a)) * w, lower))
}

/// The estimate's position interpolated at `t` and its step count there.
pub fn estimate_at(points: &[EstimatePoint], t: f64) -> Option<(Vector3<f64>, usize)> {
    interpolate_at(points, t, |p| p.t, |p| p.position).map(|(pos, k)| (pos, points[k].step))
}

/// As [`estimate_at`], and the last position for `t` at most `end_hold_s` after the last point.
fn estimate_at_or_held(
    points: &[EstimatePoint],
    t: f64,
    end_hold_s: f64,
) -> Option<(Vector3<f64>, usize)> {
    estimate_at(points, t).or_else(|| {
        let last = points.last()?;
        (t > last.t && t <= last.t + end_hold_s).then_some((last.position, last.step))
    })
}

/// The reference's position interpolated at `t`.
pub fn reference_at(points: &[RefPoint], t: f64) -> Option<Vector3<f64>> {
    interpolate_at(points, t, |p| p.t, RefPoint::position).map(|(pos, _)| pos)
}

/// Pairs estimate and reference points with the given association. `end_hold_s` applies to
/// [`Association::Interpolate`] only (see the module docs).
pub fn associate(
    reference: &[RefPoint],
    estimate: &[EstimatePoint],
    association: Association,
    max_time_diff: f64,
    end_hold_s: f64,
) -> Associated {
    let pairs: Vec<Pair> = match association {
        Association::Interpolate => reference
            .iter()
            .enumerate()
            .filter_map(|(i, r)| {
                estimate_at_or_held(estimate, r.t, end_hold_s).map(|(pos, step)| Pair {
                    t: r.t,
                    ref_index: i,
                    reference: r.position(),
                    estimate: pos,
                    step,
                })
            })
            .collect(),
        Association::Nearest => {
            let ref_t: Vec<f64> = reference.iter().map(|r| r.t).collect();
            let est_t: Vec<f64> = estimate.iter().map(|e| e.t).collect();
            // evo starts from the shorter trajectory; the estimate when both are as long.
            let est_is_base = estimate.len() <= reference.len();
            let (base, other) = if est_is_base {
                (&est_t, &ref_t)
            } else {
                (&ref_t, &est_t)
            };
            matching_time_indices(base, other, max_time_diff)
                .into_iter()
                .map(|(b, o)| {
                    let (e, r) = if est_is_base { (b, o) } else { (o, b) };
                    Pair {
                        t: reference[r].t,
                        ref_index: r,
                        reference: reference[r].position(),
                        estimate: estimate[e].position,
                        step: estimate[e].step,
                    }
                })
                .collect()
        }
    };
    let dropped = reference.len() - pairs.len();
    Associated { pairs, dropped }
}

/// For each stamp of `base`, the index of the nearest stamp of `other` (sorted) within
/// `max_diff`: the same rule as evo's `sync.matching_time_indices` for sorted stamps.
fn matching_time_indices(base: &[f64], other: &[f64], max_diff: f64) -> Vec<(usize, usize)> {
    let (Some(&lo), Some(&hi)) = (other.first(), other.last()) else {
        return Vec::new();
    };
    let mut out = Vec::new();
    for (i, &s) in base.iter().enumerate() {
        if s < lo - max_diff || s > hi + max_diff {
            continue;
        }
        let idx = other.partition_point(|&o| o <= s).min(other.len() - 1);
        let diff_ub = other[idx] - s;
        let diff_lb = if idx > 0 {
            s - other[idx - 1]
        } else {
            f64::INFINITY
        };
        if diff_ub <= max_diff && diff_ub < diff_lb {
            out.push((i, idx));
        } else if diff_lb <= max_diff && diff_lb <= diff_ub {
            out.push((i, idx - 1));
        }
    }
    out
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;

    fn est(ts: &[f64]) -> Vec<EstimatePoint> {
        ts.iter()
            .enumerate()
            .map(|(k, &t)| EstimatePoint {
                t,
                position: Vector3::new(2.0 * t, -t, 0.0),
                step: k,
            })
            .collect()
    }

    fn refs(ts: &[f64]) -> Vec<RefPoint> {
        ts.iter()
            .map(|&t| RefPoint {
                t,
                x: t,
                y: 0.0,
                z: None,
                id: None,
            })
            .collect()
    }

    #[test]
    fn interpolation_is_linear_and_never_extrapolates() {
        let e = est(&[1.0, 2.0, 4.0]);
        let (p, step) = estimate_at(&e, 3.0).unwrap();
        assert!((p - Vector3::new(6.0, -3.0, 0.0)).norm() < 1e-12);
        assert_eq!(step, 1);
        assert_eq!(estimate_at(&e, 4.0).unwrap().1, 2);
        assert_eq!(
            estimate_at(&e, 1.0).unwrap().0,
            Vector3::new(2.0, -1.0, 0.0)
        );
        assert!(estimate_at(&e, 0.999).is_none());
        assert!(estimate_at(&e, 4.001).is_none());
    }

    #[test]
    fn interpolate_association_counts_dropped_points() {
        let a = associate(
            &refs(&[0.0, 1.5, 3.0, 5.0]),
            &est(&[1.0, 2.0, 4.0]),
            Association::Interpolate,
            0.0,
            0.0,
        );
        assert_eq!(a.pairs.len(), 2);
        assert_eq!(a.dropped, 2);
        assert_eq!(a.pairs[0].ref_index, 1);
        assert!((a.pairs[0].estimate.x - 3.0).abs() < 1e-12);
        assert_eq!(a.pairs[1].step, 1);
    }

    #[test]
    fn interpolate_holds_the_last_position_briefly() {
        let r = refs(&[1.5, 4.5, 5.5]);
        let a = associate(
            &r,
            &est(&[1.0, 2.0, 4.0]),
            Association::Interpolate,
            0.0,
            1.0,
        );
        let idx: Vec<usize> = a.pairs.iter().map(|p| p.ref_index).collect();
        assert_eq!(idx, vec![0, 1]);
        assert_eq!(a.pairs[1].estimate, est(&[4.0])[0].position);
        assert_eq!(a.dropped, 1);
    }

    #[test]
    fn nearest_association_follows_evo_rules() {
        // Estimate shorter: each estimate stamp finds the nearest reference stamp within 0.01 s.
        let r = refs(&[0.0, 0.01, 0.02, 0.03, 0.04, 0.05]);
        let e = est(&[0.004, 0.015, 0.1]);
        let a = associate(&r, &e, Association::Nearest, 0.01, 0.0);
        let idx: Vec<usize> = a.pairs.iter().map(|p| p.ref_index).collect();
        // 0.015 is equally far from 0.01 and 0.02 (up to rounding): the earlier one wins ties.
        assert_eq!(idx[0], 0);
        assert_eq!(idx.len(), 2);
        assert!(idx[1] == 1 || idx[1] == 2);
        assert_eq!(a.dropped, 4);
        // Reference shorter: the reference is the base.
        let a = associate(
            &refs(&[0.0, 1.0]),
            &est(&[0.0, 0.5, 0.995, 2.0]),
            Association::Nearest,
            0.01,
            0.0,
        );
        assert_eq!(a.pairs.len(), 2);
        assert!((a.pairs[1].estimate.x - 1.99).abs() < 1e-12);
    }
}
