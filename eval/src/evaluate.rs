//! The evaluation of estimates against a reference: time offset, association, alignment,
//! errors and statistics, loop error, and the per-step errors plotted against detected steps.
//!
//! Per estimate: a per-step trajectory first stands still through its pauses
//! ([`Estimate::hold_standstills`], `standstill_s`); its times are shifted by `time_offset_s` into the reference clock (and, for a
//! phone held `phone_ahead_m` in front of a walker whose body the reference follows, its points
//! moved back along its motion, [`walker_positions`]); pairs are
//! formed by [`associate`]; the alignment is fitted on those pairs (or on the start for
//! `start`) and applied to the estimate; each pair's error is the distance ([`ErrorDims`])
//! between the aligned estimate and the reference. The loop error, defined only when the
//! reference is a loop and the estimate runs to within [`LOOP_END_MAX_GAP_S`] of the reference's
//! last time (it walked the whole loop), is the same distance between the aligned estimate's last
//! point and the reference's last point. `distance` is the path length of the estimate as given (before any
//! scale correction). Per-step errors: for dense (TUM) references, the reference interpolated at
//! every estimate time; for marker references, the error at each marker, with the step count
//! there.

use reloc_pdr_core::trajectory::STANDSTILL_S;
use serde::{Deserialize, Serialize};

use crate::align::{fit_alignment, AlignMode, Similarity};
use crate::associate::{
    associate, reference_at, Association, Pair, DEFAULT_END_HOLD_S, EVO_DEFAULT_MAX_TIME_DIFF_S,
};
use crate::error::{EvalError, Result};
use crate::estimate::{Estimate, EstimatePoint};
use crate::metrics::{error_stats, ErrorDims, ErrorStats};
use crate::phone_ahead::walker_positions;
use crate::reference::{Reference, LOOP_THRESHOLD_M};

/// An estimate ending more than this before the reference's last time has not walked the whole
/// loop and gets no loop error, seconds. It allows for standing still after the last step.
pub const LOOP_END_MAX_GAP_S: f64 = 5.0;

/// Options of an evaluation. The defaults are evo's conventions (no alignment, 0.01 s nearest
/// association window) with the paper's horizontal errors and linear interpolation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalConfig {
    /// Alignment of each estimate onto the reference.
    pub align: AlignMode,
    /// How estimate and reference points are paired.
    pub association: Association,
    /// Maximum time difference of a nearest-stamp pair, seconds (evo `--t_max_diff`).
    pub max_time_diff_s: f64,
    /// How long after its last point an estimate holds its last position (interpolation).
    pub end_hold_s: f64,
    /// Added to every estimate time to bring it into the reference clock, seconds.
    pub time_offset_s: f64,
    /// Horizontal or 3-D errors.
    pub errors: ErrorDims,
    /// The estimates are of a phone held this far ahead of the walker, and the reference is
    /// the walker's body (marker points): each estimate point is moved back by it along the
    /// estimate's direction of motion first ([`walker_positions`]), metres; 0 = compare as given.
    pub phone_ahead_m: f64,
    /// Per-step estimates stand still where two steps are more than this apart
    /// ([`Estimate::hold_standstills`]), seconds; 0 = interpolate across pauses.
    pub standstill_s: f64,
}

impl Default for EvalConfig {
    fn default() -> Self {
        EvalConfig {
            align: AlignMode::None,
            association: Association::Interpolate,
            max_time_diff_s: EVO_DEFAULT_MAX_TIME_DIFF_S,
            end_hold_s: DEFAULT_END_HOLD_S,
            time_offset_s: 0.0,
            errors: ErrorDims::Horizontal,
            phone_ahead_m: 0.0,
            standstill_s: STANDSTILL_S,
        }
    }
}

impl EvalConfig {
    /// Checks the values.
    ///
    /// # Errors
    /// [`EvalError::Config`] naming the bad value.
    pub fn validate(&self) -> Result<()> {
        if !(self.max_time_diff_s.is_finite() && self.max_time_diff_s > 0.0) {
            return Err(EvalError::Config(format!(
                "max_time_diff_s = {} must be > 0",
                self.max_time_diff_s
            )));
        }
        if !(self.end_hold_s.is_finite() && self.end_hold_s >= 0.0) {
            return Err(EvalError::Config(format!(
                "end_hold_s = {} must be >= 0",
                self.end_hold_s
            )));
        }
        if !self.time_offset_s.is_finite() {
            return Err(EvalError::Config("time_offset_s must be finite".into()));
        }
        if !(self.phone_ahead_m.is_finite() && self.phone_ahead_m >= 0.0) {
            return Err(EvalError::Config(format!(
                "phone_ahead_m = {} must be >= 0",
                self.phone_ahead_m
            )));
        }
        if !(self.standstill_s.is_finite() && self.standstill_s >= 0.0) {
            return Err(EvalError::Config(format!(
                "standstill_s = {} must be >= 0",
                self.standstill_s
            )));
        }
        Ok(())
    }
}

/// The error at one detected step (or marker), for plots.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StepError {
    /// Detected step index (or pose index of a TUM estimate).
    pub step: usize,
    /// Time, seconds (reference clock).
    pub t: f64,
    /// Error, metres.
    pub error: f64,
}

/// The evaluation of one estimate.
#[derive(Debug, Clone, PartialEq)]
pub struct EstimateResult {
    /// Label of the estimate.
    pub label: String,
    /// The estimate's file.
    pub source: std::path::PathBuf,
    /// The fitted `ref_from_est` transform.
    pub ref_from_est: Similarity,
    /// Statistics of the pair errors.
    pub stats: ErrorStats,
    /// Loop error, metres; `None` when the reference is not a loop or the estimate stops early.
    pub loop_error: Option<f64>,
    /// Why `loop_error` is `None`, when it is.
    pub loop_note: Option<String>,
    /// Path length of the estimate, metres.
    pub distance: f64,
    /// Reference points that could not be paired.
    pub dropped: usize,
    /// The pairs, with the estimate side aligned.
    pub pairs: Vec<Pair>,
    /// The error of each pair, metres.
    pub errors: Vec<f64>,
    /// Errors at detected steps (dense references) or at markers (sparse references).
    pub step_errors: Vec<StepError>,
    /// The aligned estimate, times in the reference clock.
    pub aligned: Vec<EstimatePoint>,
    /// The aligned origin of the estimate (see [`Estimate::origin`]).
    pub aligned_origin: Option<nalgebra::Vector3<f64>>,
}

/// The evaluation of every estimate against one reference.
#[derive(Debug, Clone, PartialEq)]
pub struct Evaluation {
    /// The reference.
    pub reference: Reference,
    /// The options used.
    pub config: EvalConfig,
    /// One result per estimate, in input order.
    pub results: Vec<EstimateResult>,
}

impl Evaluation {
    /// Why the loop error is missing, when it is.
    pub fn loop_note(&self) -> Option<String> {
        (!self.reference.is_loop).then(|| {
            format!(
                "the reference is not a loop: its end is {:.3} m from its start (threshold {LOOP_THRESHOLD_M} m)",
                self.reference.end_to_start
            )
        })
    }
}

/// Evaluates every estimate against `reference`.
///
/// # Errors
/// [`EvalError::Config`] for bad options or 3-D errors on a reference without heights;
/// [`EvalError::NoOverlap`] when an estimate pairs with no reference point;
/// [`EvalError::Alignment`] when its alignment cannot be computed.
pub fn evaluate(
    reference: &Reference,
    estimates: &[Estimate],
    cfg: &EvalConfig,
) -> Result<Evaluation> {
    cfg.validate()?;
    if cfg.errors == ErrorDims::Full3d && !reference.has_height() {
        return Err(EvalError::Config(format!(
            "3-D errors need a reference with heights; {} has none",
            reference.source.display()
        )));
    }
    let results = estimates
        .iter()
        .map(|e| evaluate_one(reference, e, cfg))
        .collect::<Result<Vec<_>>>()?;
    Ok(Evaluation {
        reference: reference.clone(),
        config: *cfg,
        results,
    })
}

fn evaluate_one(
    reference: &Reference,
    estimate: &Estimate,
    cfg: &EvalConfig,
) -> Result<EstimateResult> {
    if estimate.points.is_empty() {
        return Err(EvalError::NoOverlap {
            label: estimate.label.clone(),
            message: "the estimate has no points".into(),
        });
    }
    let mut held = estimate.clone();
    held.hold_standstills(cfg.standstill_s);
    let timed: Vec<EstimatePoint> = held
        .points
        .iter()
        .map(|p| EstimatePoint {
            t: p.t + cfg.time_offset_s,
            ..*p
        })
        .collect();
    let shifted = walker_positions(&timed, cfg.phone_ahead_m);
    let assoc = associate(
        &reference.points,
        &shifted,
        cfg.association,
        cfg.max_time_diff_s,
        cfg.end_hold_s,
    );
    if assoc.pairs.is_empty() {
        let (r0, r1) = reference.span();
        let (e0, e1) = (shifted[0].t, shifted[shifted.len() - 1].t);
        return Err(EvalError::NoOverlap {
            label: estimate.label.clone(),
            message: format!(
                "no reference point pairs with the estimate (estimate {e0:.3}..{e1:.3} s, \
                 reference {r0:.3}..{r1:.3} s, time offset {} s, association {})",
                cfg.time_offset_s,
                cfg.association.name()
            ),
        });
    }
    let ref_from_est = fit_alignment(
        cfg.align,
        &assoc.pairs,
        &reference.points,
        &shifted,
        // A dense reference is interpolated at the estimate's first time instead: it may have
        // started long before the walk.
        estimate.origin.filter(|_| !reference.format.is_dense()),
    )
    .map_err(|message| EvalError::Alignment {
        label: estimate.label.clone(),
        alignment: cfg.align.name().into(),
        message,
    })?;
    let aligned: Vec<EstimatePoint> = shifted
        .iter()
        .map(|p| EstimatePoint {
            position: ref_from_est.apply(&p.position),
            ..*p
        })
        .collect();
    let pairs: Vec<Pair> = assoc
        .pairs
        .iter()
        .map(|p| Pair {
            estimate: ref_from_est.apply(&p.estimate),
            ..*p
        })
        .collect();
    let errors: Vec<f64> = pairs
        .iter()
        .map(|p| cfg.errors.distance(&p.estimate, &p.reference))
        .collect();
    let stats = error_stats(&errors).ok_or_else(|| EvalError::NoOverlap {
        label: estimate.label.clone(),
        message: "no pairs".into(),
    })?;
    let ref_last = reference.points[reference.points.len() - 1].position();
    let est_last = aligned[aligned.len() - 1].position;
    let (_, ref_end_t) = reference.span();
    let est_end_t = aligned[aligned.len() - 1].t;
    let (loop_error, loop_note) = if !reference.is_loop {
        (None, Some("the reference is not a loop".to_owned()))
    } else if est_end_t < ref_end_t - LOOP_END_MAX_GAP_S {
        let note = format!(
            "the estimate ends {:.3} s before the reference (more than {LOOP_END_MAX_GAP_S} s): it did not walk the whole loop",
            ref_end_t - est_end_t
        );
        (None, Some(note))
    } else {
        (Some(cfg.errors.distance(&est_last, &ref_last)), None)
    };
    let step_errors = if reference.format.is_dense() {
        aligned
            .iter()
            .filter_map(|p| {
                reference_at(&reference.points, p.t).map(|r| StepError {
                    step: p.step,
                    t: p.t,
                    error: cfg.errors.distance(&p.position, &r),
                })
            })
            .collect()
    } else {
        pairs
            .iter()
            .zip(&errors)
            .map(|(p, &error)| StepError {
                step: p.step,
                t: p.t,
                error,
            })
            .collect()
    };
    Ok(EstimateResult {
        label: estimate.label.clone(),
        source: estimate.source.clone(),
        ref_from_est,
        stats,
        loop_error,
        loop_note,
        distance: estimate.distance(),
        dropped: assoc.dropped,
        pairs,
        errors,
        step_errors,
        aligned,
        aligned_origin: estimate.origin.map(|o| ref_from_est.apply(&o)),
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use nalgebra::Vector3;

    use super::*;
    use crate::estimate::EstimateFormat;
    use crate::reference::{RefPoint, ReferenceFormat};

    fn square_reference() -> Reference {
        let corners = [
            (0.0, 0.0),
            (10.0, 0.0),
            (10.0, 10.0),
            (0.0, 10.0),
            (0.0, 0.0),
        ];
        let points = corners
            .iter()
            .enumerate()
            .map(|(k, &(x, y))| RefPoint {
                t: 10.0 * k as f64,
                x,
                y,
                z: None,
                id: None,
            })
            .collect();
        Reference::new("sq".into(), ReferenceFormat::Markers, points, vec![]).unwrap()
    }

    /// The square walked at 1 m/s with one point per second, shifted by (dx, 0).
    fn walk(dx: f64) -> Estimate {
        let points = (0..=40)
            .map(|k| {
                let s = k as f64;
                let (x, y) = match k {
                    0..=10 => (s, 0.0),
                    11..=20 => (10.0, s - 10.0),
                    21..=30 => (30.0 - s, 10.0),
                    _ => (0.0, 40.0 - s),
                };
                EstimatePoint {
                    t: s,
                    position: Vector3::new(x + dx, y, 0.0),
                    step: k,
                }
            })
            .collect();
        Estimate {
            label: "w".into(),
            source: "w.csv".into(),
            format: EstimateFormat::TrajectoryCsv,
            points,
            origin: None,
        }
    }

    #[test]
    fn a_phone_held_ahead_is_moved_back_onto_the_walker() {
        // Markers passed on foot along x; the phone runs 0.3 m ahead of the walker.
        let points = (0..3)
            .map(|k| RefPoint {
                t: 5.0 * k as f64,
                x: 5.0 * k as f64,
                y: 0.0,
                z: None,
                id: None,
            })
            .collect();
        let r = Reference::new("line".into(), ReferenceFormat::Markers, points, vec![]).unwrap();
        let mut est = walk(0.0);
        est.points = (0..=10)
            .map(|k| EstimatePoint {
                t: k as f64,
                position: Vector3::new(k as f64 + 0.3, 0.0, 0.0),
                step: k,
            })
            .collect();
        let plain = &evaluate(&r, std::slice::from_ref(&est), &EvalConfig::default())
            .unwrap()
            .results[0];
        assert!(
            (plain.stats.rmse - 0.3).abs() < 1e-9,
            "{}",
            plain.stats.rmse
        );
        let cfg = EvalConfig {
            phone_ahead_m: 0.3,
            ..EvalConfig::default()
        };
        let ev = evaluate(&r, &[est], &cfg).unwrap();
        assert!(
            ev.results[0].stats.max < 1e-9,
            "{}",
            ev.results[0].stats.max
        );
        assert!(crate::report::table_markdown(&ev).contains("0.3 m ahead"));
        let bad = EvalConfig {
            phone_ahead_m: -0.3,
            ..EvalConfig::default()
        };
        assert!(matches!(bad.validate(), Err(EvalError::Config(_))));
    }

    #[test]
    fn a_shifted_walk_has_the_shift_as_error_unless_aligned() {
        let r = square_reference();
        let ev = evaluate(&r, &[walk(0.5)], &EvalConfig::default()).unwrap();
        let res = &ev.results[0];
        assert!((res.stats.rmse - 0.5).abs() < 1e-12 && (res.stats.max - 0.5).abs() < 1e-12);
        assert_eq!(res.stats.n, 5);
        assert!((res.loop_error.unwrap() - 0.5).abs() < 1e-12);
        assert!((res.distance - 40.0).abs() < 1e-12);
        for align in [AlignMode::Se2, AlignMode::Start] {
            let cfg = EvalConfig {
                align,
                ..EvalConfig::default()
            };
            let res = &evaluate(&r, &[walk(0.5)], &cfg).unwrap().results[0];
            assert!(res.stats.rmse < 1e-9, "{align:?}: {}", res.stats.rmse);
        }
    }

    /// A walker standing at x = 0 from 2 s to 19 s: a per-step estimate that steps there at
    /// 2 s and on at 20 s is right throughout with `standstill_s`, and read as walking across
    /// the pause without it.
    #[test]
    fn a_pause_of_a_step_trajectory_is_evaluated_standing() {
        let at = |t: f64, x: f64| RefPoint {
            t,
            x,
            y: 0.0,
            z: None,
            id: None,
        };
        let r = Reference::new(
            "stand".into(),
            ReferenceFormat::Markers,
            vec![at(2.0, 0.0), at(10.0, 0.0), at(18.0, 0.0)],
            vec![],
        )
        .unwrap();
        let points = [
            (0.0, -2.0),
            (1.0, -1.0),
            (2.0, 0.0),
            (20.0, 1.0),
            (21.0, 2.0),
        ]
        .iter()
        .enumerate()
        .map(|(k, &(t, x))| EstimatePoint {
            t,
            position: Vector3::new(x, 0.0, 0.0),
            step: k,
        })
        .collect();
        let e = Estimate {
            label: "e".into(),
            source: "e.csv".into(),
            format: EstimateFormat::TrajectoryCsv,
            points,
            origin: None,
        };
        let held = &evaluate(&r, std::slice::from_ref(&e), &EvalConfig::default())
            .unwrap()
            .results[0];
        assert!(held.stats.max < 1e-9, "{}", held.stats.max);
        let cfg = EvalConfig {
            standstill_s: 0.0,
            ..EvalConfig::default()
        };
        let interpolated = &evaluate(&r, &[e], &cfg).unwrap().results[0];
        assert!(interpolated.stats.max > 0.8, "{}", interpolated.stats.max);
    }

    #[test]
    fn time_offset_and_no_overlap() {
        let r = square_reference();
        let cfg = EvalConfig {
            time_offset_s: 100.0,
            ..EvalConfig::default()
        };
        let e = evaluate(&r, &[walk(0.0)], &cfg).unwrap_err();
        assert!(matches!(e, EvalError::NoOverlap { .. }), "{e}");
        // Shifting by 10 s in time against a 10 s corner spacing: markers 1..4 are paired with
        // positions one corner earlier (10 m away), marker 0 is dropped.
        let cfg = EvalConfig {
            time_offset_s: 10.0,
            ..EvalConfig::default()
        };
        let res = &evaluate(&r, &[walk(0.0)], &cfg).unwrap().results[0];
        assert_eq!((res.stats.n, res.dropped), (4, 1));
        assert!((res.stats.rmse - 10.0).abs() < 1e-12);
    }

    #[test]
    fn three_d_errors_need_heights() {
        let cfg = EvalConfig {
            errors: ErrorDims::Full3d,
            ..EvalConfig::default()
        };
        assert!(matches!(
            evaluate(&square_reference(), &[walk(0.0)], &cfg),
            Err(EvalError::Config(_))
        ));
    }

    #[test]
    fn start_on_a_dense_reference_anchors_at_the_estimate_start() {
        // The reference (10 Hz) stands still at (-50, 0) for 100 s, then walks the square;
        // the estimate (with an origin) walks the square from t = 100 in its own frame.
        let mut points: Vec<RefPoint> = (0..1000)
            .map(|k| RefPoint {
                t: k as f64 * 0.1,
                x: -50.0,
                y: 0.0,
                z: Some(0.0),
                id: None,
            })
            .collect();
        for e in walk(0.0).points {
            points.push(RefPoint {
                t: 100.0 + e.t,
                x: e.position.x,
                y: e.position.y,
                z: Some(0.0),
                id: None,
            });
        }
        let r = Reference::new("lidar.tum".into(), ReferenceFormat::Tum, points, vec![]).unwrap();
        let mut est = walk(0.0);
        for p in &mut est.points {
            p.t += 100.0;
            p.position = Vector3::new(-p.position.y, p.position.x, 0.0);
        }
        est.origin = Some(Vector3::zeros());
        let cfg = EvalConfig {
            align: AlignMode::Start,
            ..EvalConfig::default()
        };
        let res = &evaluate(&r, &[est], &cfg).unwrap().results[0];
        assert!(res.stats.max < 1e-9, "{}", res.stats.max);
        assert!((res.ref_from_est.yaw_deg() + 90.0).abs() < 1e-9);
    }
}
