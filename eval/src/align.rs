//! Alignment of an estimate onto the reference: a similarity `ref_from_est`
//! (`p_ref = s · R · p_est + t`) chosen by [`AlignMode`].
//!
//! - `none`: identity (the estimate is already in the reference frame).
//! - `start`: for PDR in its own frame. Against a marker reference that begins no later than
//!   the estimate's first step, an estimate with an origin (a trajectory CSV: the position
//!   before its first step) has its origin moved onto the first reference point (the walk starts
//!   where the reference starts; anchor time `t_a` = first reference time). Otherwise (dense TUM
//!   reference, no origin, or a reference that begins later, e.g. 60 s into the log when the
//!   walker first walks to the start point) the estimate's position at
//!   `t_a = max(first reference time, first estimate time)` is moved onto the reference at `t_a`
//!   (both interpolated linearly in time). It is then rotated about z so that its displacement
//!   from the anchor to the time of the first reference point at least
//!   [`MIN_HEADING_SEGMENT_M`] away from the anchor points along the reference's displacement
//!   over the same interval (the first reference segment).
//! - `se2` / `sim2`: least-squares rigid / similarity fit over all associated pairs in the
//!   horizontal plane (Umeyama 1991), as evo's `-a` / `-as` restricted to 2-D; z is untouched.
//! - `se3` / `sim3`: the same in 3-D, exactly evo's `-a` / `-as` (for TUM references).
//!
//! The similarity type and the Umeyama fit are `reloc_pdr_core::geometry`'s.

use nalgebra::{Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use crate::associate::{estimate_at, reference_at, Pair};
use crate::estimate::EstimatePoint;
use crate::reference::RefPoint;
pub use reloc_pdr_core::geometry::{umeyama, Similarity};

/// Minimum horizontal length of the first reference segment used by `start`, metres.
pub const MIN_HEADING_SEGMENT_M: f64 = 1.0;
/// Minimum horizontal displacement of the estimate over that segment, metres: below it the
/// estimate has not moved and its heading is undefined.
pub const MIN_ESTIMATE_DISPLACEMENT_M: f64 = 1e-6;

/// How the estimate is aligned onto the reference.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum AlignMode {
    /// No alignment.
    #[default]
    None,
    /// Start position and first-segment heading (PDR in its own frame).
    Start,
    /// Horizontal rigid least-squares fit (evo `-a` in 2-D).
    Se2,
    /// Horizontal similarity least-squares fit (evo `-as` in 2-D).
    Sim2,
    /// 3-D rigid least-squares fit (evo `-a`).
    Se3,
    /// 3-D similarity least-squares fit (evo `-as`).
    Sim3,
}

impl AlignMode {
    /// The lower-case name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            AlignMode::None => "none",
            AlignMode::Start => "start",
            AlignMode::Se2 => "se2",
            AlignMode::Sim2 => "sim2",
            AlignMode::Se3 => "se3",
            AlignMode::Sim3 => "sim3",
        }
    }

    /// A one-line description for reports.
    pub fn description(self) -> &'static str {
        match self {
            AlignMode::None => "no alignment",
            AlignMode::Start => "start position and first-segment heading",
            AlignMode::Se2 => "horizontal rigid Umeyama fit over all pairs",
            AlignMode::Sim2 => "horizontal similarity Umeyama fit over all pairs",
            AlignMode::Se3 => "3-D rigid Umeyama fit over all pairs",
            AlignMode::Sim3 => "3-D similarity Umeyama fit over all pairs",
        }
    }
}

/// The `start` alignment (see the module documentation).
///
/// # Errors
/// A message when the estimate and reference do not overlap in time, the reference never moves
/// [`MIN_HEADING_SEGMENT_M`] from its anchor while the estimate runs, or the estimate does not move.
pub fn start_alignment(
    reference: &[RefPoint],
    estimate: &[EstimatePoint],
    origin: Option<Vector3<f64>>,
) -> Result<Similarity, String> {
    let (Some(r0), Some(e0)) = (reference.first(), estimate.first()) else {
        return Err("empty trajectory".into());
    };
    let (t_a, ref_a, est_a) = match origin {
        Some(o) if r0.t <= e0.t => (r0.t, r0.position(), o),
        _ => {
            let t_a = r0.t.max(e0.t);
            let (Some(ref_a), Some((est_a, _))) =
                (reference_at(reference, t_a), estimate_at(estimate, t_a))
            else {
                return Err(format!("no common time at the anchor t = {t_a:.3} s"));
            };
            (t_a, ref_a, est_a)
        }
    };
    let horizontal = |v: Vector3<f64>| v.x.hypot(v.y);
    let seg_end = reference
        .iter()
        .find(|p| p.t > t_a && horizontal(p.position() - ref_a) >= MIN_HEADING_SEGMENT_M)
        .ok_or_else(|| {
            format!("the reference never moves {MIN_HEADING_SEGMENT_M} m from its start")
        })?;
    let (est_b, _) = estimate_at(estimate, seg_end.t).ok_or_else(|| {
        format!(
            "the estimate ends before the end of the first reference segment (t = {:.3} s)",
            seg_end.t
        )
    })?;
    let d_ref = seg_end.position() - ref_a;
    let d_est = est_b - est_a;
    if horizontal(d_est) < MIN_ESTIMATE_DISPLACEMENT_M {
        return Err("the estimate does not move over the first reference segment".into());
    }
    let yaw = d_ref.y.atan2(d_ref.x) - d_est.y.atan2(d_est.x);
    let rotation = *Rotation3::from_axis_angle(&Vector3::z_axis(), yaw).matrix();
    Ok(Similarity {
        rotation,
        translation: ref_a - rotation * est_a,
        scale: 1.0,
        planar: true,
    })
}

/// Computes the alignment `mode` from the associated pairs (least-squares modes) or from the
/// trajectories themselves (`start`).
///
/// # Errors
/// A message explaining why the alignment is not possible.
pub fn fit_alignment(
    mode: AlignMode,
    pairs: &[Pair],
    reference: &[RefPoint],
    estimate: &[EstimatePoint],
    origin: Option<Vector3<f64>>,
) -> Result<Similarity, String> {
    let src: Vec<Vector3<f64>> = pairs.iter().map(|p| p.estimate).collect();
    let dst: Vec<Vector3<f64>> = pairs.iter().map(|p| p.reference).collect();
    match mode {
        AlignMode::None => Ok(Similarity::identity()),
        AlignMode::Start => start_alignment(reference, estimate, origin),
        AlignMode::Se2 => umeyama(&src, &dst, 2, false),
        AlignMode::Sim2 => umeyama(&src, &dst, 2, true),
        AlignMode::Se3 => umeyama(&src, &dst, 3, false),
        AlignMode::Sim3 => umeyama(&src, &dst, 3, true),
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;

    #[test]
    fn start_alignment_places_and_rotates() {
        // Estimate walks along +x from the origin; the reference walks along +y from (10, 5).
        let est: Vec<_> = (0..5)
            .map(|k| EstimatePoint {
                t: 1.0 + k as f64,
                position: Vector3::new(k as f64, 0.0, 0.0),
                step: k,
            })
            .collect();
        let refs = vec![
            RefPoint {
                t: 0.0,
                x: 10.0,
                y: 4.0,
                z: None,
                id: None,
            },
            RefPoint {
                t: 5.0,
                x: 10.0,
                y: 8.0,
                z: None,
                id: None,
            },
        ];
        let a = start_alignment(&refs, &est, None).unwrap();
        assert!((a.yaw_deg() - 90.0).abs() < 1e-9);
        // Anchor at t = 1: reference interpolated at (10, 4.8), estimate at the origin.
        assert!((a.apply(&est[0].position) - Vector3::new(10.0, 4.8, 0.0)).norm() < 1e-12);
        assert!((a.apply(&est[4].position) - Vector3::new(10.0, 8.8, 0.0)).norm() < 1e-12);
        // With an origin one metre behind the first point, the origin lands on the reference
        // start (10, 4) at t = 0 and the heading comes from origin -> estimate at t = 5.
        let a = start_alignment(&refs, &est, Some(Vector3::new(-1.0, 0.0, 0.0))).unwrap();
        assert!((a.yaw_deg() - 90.0).abs() < 1e-9);
        assert!(
            (a.apply(&Vector3::new(-1.0, 0.0, 0.0)) - Vector3::new(10.0, 4.0, 0.0)).norm() < 1e-12
        );
        assert!((a.apply(&est[4].position) - Vector3::new(10.0, 9.0, 0.0)).norm() < 1e-12);
    }

    /// A reference that begins 60 s into the walk (the walker first walked to the start point):
    /// the anchor is the estimate at the reference's first time, not the estimate's origin.
    #[test]
    fn start_alignment_anchors_at_a_late_reference_start() {
        // 100 s of walking along +x at 1 m/s from t = 0; the reference starts at t = 60 at
        // (0, 0) and walks along +y.
        let est: Vec<_> = (0..100)
            .map(|k| EstimatePoint {
                t: k as f64 + 0.5,
                position: Vector3::new(k as f64 + 0.5, 0.0, 0.0),
                step: k,
            })
            .collect();
        let refs = vec![
            RefPoint {
                t: 60.0,
                x: 0.0,
                y: 0.0,
                z: None,
                id: None,
            },
            RefPoint {
                t: 70.0,
                x: 0.0,
                y: 10.0,
                z: None,
                id: None,
            },
        ];
        let a = start_alignment(&refs, &est, Some(Vector3::zeros())).unwrap();
        assert!((a.yaw_deg() - 90.0).abs() < 1e-9);
        // The estimate at t = 60 (x = 60) lands on the reference start.
        assert!((a.apply(&Vector3::new(60.0, 0.0, 0.0))).norm() < 1e-9);
        assert!(
            (a.apply(&Vector3::new(70.0, 0.0, 0.0)) - Vector3::new(0.0, 10.0, 0.0)).norm() < 1e-9
        );
    }
}
