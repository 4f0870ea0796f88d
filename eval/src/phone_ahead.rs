//! From the phone to the walker: a phone held in front of the body is `ahead_m` ahead of the
//! walker along the walking direction, so an estimate of the phone (the camera that the fixes
//! locate) misses a reference of the walker's body (marker points passed on foot) by that much
//! even when it is exact. [`walker_positions`] moves each estimate point back by `ahead_m`
//! along the estimate's own direction of motion: the chord from `HALF_WINDOW_S` before to
//! `HALF_WINDOW_S` after it (interpolated, clamped to the ends). Where the estimate moves less
//! than [`MIN_CHORD_M`] over that window (standing still) the last direction walked is kept
//! (before the first step, the first); an estimate that never moves is left as it is.

use nalgebra::Vector3;

use crate::associate::estimate_at;
use crate::estimate::EstimatePoint;

/// Half the time window of the direction of motion, seconds (about one step each way).
pub const HALF_WINDOW_S: f64 = 0.7;

/// Below this horizontal motion over the window the direction is undefined, metres.
pub const MIN_CHORD_M: f64 = 0.1;

/// The walker's positions for an estimate of a phone held `ahead_m` in front (points in time
/// order; heights unchanged).
pub fn walker_positions(points: &[EstimatePoint], ahead_m: f64) -> Vec<EstimatePoint> {
    if ahead_m == 0.0 || points.is_empty() {
        return points.to_vec();
    }
    let (first, last) = (points[0].t, points[points.len() - 1].t);
    let at = |t: f64| estimate_at(points, t.clamp(first, last)).map(|(p, _)| p);
    let mut direction: Vec<Option<Vector3<f64>>> = points
        .iter()
        .map(|p| {
            let (a, b) = (at(p.t - HALF_WINDOW_S)?, at(p.t + HALF_WINDOW_S)?);
            let chord = Vector3::new(b.x - a.x, b.y - a.y, 0.0);
            let n = chord.norm();
            (n >= MIN_CHORD_M).then(|| chord / n)
        })
        .collect();
    // Standing still: the phone stays ahead in the last direction walked (or the next one).
    let mut held = None;
    for d in direction.iter_mut() {
        match d {
            Some(v) => held = Some(*v),
            None => *d = held,
        }
    }
    let mut next = None;
    for d in direction.iter_mut().rev() {
        match d {
            Some(v) => next = Some(*v),
            None => *d = next,
        }
    }
    points
        .iter()
        .zip(direction)
        .map(|(p, d)| EstimatePoint {
            position: p.position - d.unwrap_or_else(Vector3::zeros) * ahead_m,
            ..*p
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn walk(points: &[(f64, f64, f64)]) -> Vec<EstimatePoint> {
        points
            .iter()
            .enumerate()
            .map(|(k, &(t, x, y))| EstimatePoint {
                t,
                position: Vector3::new(x, y, 1.3),
                step: k,
            })
            .collect()
    }

    #[test]
    fn moves_back_along_the_motion_and_keeps_the_last_direction_when_standing() {
        // East at 1 m/s, then north (a corner at t = 5), then standing at t >= 10.
        let mut pts = Vec::new();
        for k in 0..=10 {
            pts.push((k as f64 * 0.5, k as f64 * 0.5, 0.0));
        }
        for k in 1..=10 {
            pts.push((5.0 + k as f64 * 0.5, 5.0, k as f64 * 0.5));
        }
        for k in 1..=6 {
            pts.push((10.0 + k as f64 * 0.5, 5.0, 5.0));
        }
        let est = walk(&pts);
        let w = walker_positions(&est, 0.3);
        assert_eq!(w.len(), est.len());
        // On the east leg: 0.3 m west, height kept.
        assert!((w[4].position.x - (2.0 - 0.3)).abs() < 1e-9 && w[4].position.y.abs() < 1e-9);
        assert_eq!(w[4].position.z, 1.3);
        // On the north leg: 0.3 m south.
        let k = 11 + 4;
        assert!((w[k].position.y - (est[k].position.y - 0.3)).abs() < 1e-9);
        assert!((w[k].position.x - 5.0).abs() < 1e-9);
        // At the corner: back along the diagonal of the chord.
        let c = &w[10].position;
        assert!(((c - est[10].position).norm() - 0.3).abs() < 1e-9);
        assert!(c.x < 5.0 && c.y < 0.0);
        // Standing still at the end: still 0.3 m back along the last direction walked (north).
        let end = w.len() - 1;
        assert!((w[end].position - (est[end].position - Vector3::y() * 0.3)).norm() < 1e-9);
        // Never moving: unchanged.
        let still = walk(&[(0.0, 1.0, 1.0), (1.0, 1.0, 1.0), (2.0, 1.0, 1.0)]);
        assert_eq!(walker_positions(&still, 0.3), still);
        // Zero offset: the estimate itself.
        assert_eq!(walker_positions(&est, 0.0), est);
        assert!(walker_positions(&[], 0.3).is_empty());
    }
}
