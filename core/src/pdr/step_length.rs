//! Step length (Weinberg, paper eq. 2), position update (eq. 3) and the calibration of K.
//!
//! Eq. 2: `S_k = K · (a_z,max − a_z,min)^(1/4)`, with the extremes of the (low-passed) vertical
//! acceleration during step k, m/s², and K in m / (m/s²)^(1/4).
//!
//! Eq. 3: `x_k = x_{k−1} + S_k cos ψ_k`, `y_k = y_{k−1} + S_k sin ψ_k`.
//!
//! Calibration: on a walk of known path, made of segments of known length `D_j` walked between
//! known times, K is the ratio of the whole known distance to the sum of the Weinberg amplitudes
//! `r_k = (a_z,max − a_z,min)^(1/4)` of the steps in the walked time span, `K = Σ D_j / Σ r_k`,
//! so the calibrated PDR reproduces the walked distance exactly. The residual reported is the
//! RMS over segments of `K·Σ_{k∈j} r_k − D_j` (metres): how well one K explains each segment.

use crate::stats::median;
use crate::trajectory::Step;
use crate::{Error, Result};

/// Weinberg step length (eq. 2), metres. A negative range (impossible from max/min, but
/// guarded) gives 0.
#[inline]
pub fn weinberg_step_length(k: f64, vertical_max: f64, vertical_min: f64) -> f64 {
    k * (vertical_max - vertical_min).max(0.0).sqrt().sqrt()
}

/// Position update (eq. 3): the position after a step of length `step_length` (m) in the
/// direction `heading` (rad CCW from +x).
#[inline]
pub fn advance(x: f64, y: f64, step_length: f64, heading: f64) -> (f64, f64) {
    let (sin, cos) = heading.sin_cos();
    (x + step_length * cos, y + step_length * sin)
}

/// A part of a calibration walk of known length walked between two times.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathSegment {
    /// Time the segment starts, seconds (IMU clock).
    pub t_start: f64,
    /// Time the segment ends, seconds.
    pub t_end: f64,
    /// Length of the segment, metres.
    pub length: f64,
}

/// Result of fitting K.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KCalibration {
    /// Fitted Weinberg K, m / (m/s²)^(1/4).
    pub k: f64,
    /// Steps detected in the calibrated time span.
    pub steps: usize,
    /// Known path length over the span, metres.
    pub distance: f64,
    /// RMS over segments of (PDR length with the fitted K − known length), metres.
    pub residual_rms: f64,
    /// Number of segments.
    pub segments: usize,
}

/// Fits K on `steps` computed with Weinberg coefficient `k_used` (their amplitudes are
/// `step_length / k_used`). A step belongs to the segment whose `(t_start, t_end]` contains its
/// time; steps outside every segment are ignored.
///
/// # Errors
/// [`Error::Config`] when `k_used` is not positive, there are no segments, a segment is
/// malformed (end before start, negative length), or no step falls in the segments.
pub fn calibrate_k(steps: &[Step], k_used: f64, segments: &[PathSegment]) -> Result<KCalibration> {
    if !(k_used.is_finite() && k_used > 0.0) {
        return Err(Error::Config(format!(
            "calibration: K used must be positive, got {k_used}"
        )));
    }
    if segments.is_empty() {
        return Err(Error::Config("calibration: no path segment".into()));
    }
    let mut amplitude_per_segment = vec![0.0; segments.len()];
    let mut steps_in_span = 0;
    for (j, seg) in segments.iter().enumerate() {
        if !(seg.t_end >= seg.t_start && seg.length >= 0.0 && seg.length.is_finite()) {
            return Err(Error::Config(format!(
                "calibration: segment {j} is malformed ({} s to {} s, {} m)",
                seg.t_start, seg.t_end, seg.length
            )));
        }
        for s in steps
            .iter()
            .filter(|s| s.t > seg.t_start && s.t <= seg.t_end)
        {
            amplitude_per_segment[j] += s.step_length / k_used;
            steps_in_span += 1;
        }
    }
    let amplitude: f64 = amplitude_per_segment.iter().sum();
    if steps_in_span == 0 || amplitude <= 0.0 {
        return Err(Error::Config(
            "calibration: no step detected while the known path was walked".into(),
        ));
    }
    let distance: f64 = segments.iter().map(|s| s.length).sum();
    let k = distance / amplitude;
    let sum_sq: f64 = amplitude_per_segment
        .iter()
        .zip(segments)
        .map(|(r, seg)| (k * r - seg.length).powi(2))
        .sum();
    Ok(KCalibration {
        k,
        steps: steps_in_span,
        distance,
        residual_rms: (sum_sq / segments.len() as f64).sqrt(),
        segments: segments.len(),
    })
}

/// Result of fitting K by the scale of a robust similarity between PDR and the markers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KSimilarity {
    /// Fitted Weinberg K (`k_used` times the similarity's scale), m / (m/s²)^(1/4).
    pub k: f64,
    /// Scale of the fitted 2-D similarity (PDR -> markers).
    pub scale: f64,
    /// Markers inside the PDR span.
    pub markers: usize,
    /// Markers kept by the robust fit.
    pub inliers: usize,
    /// RMS residual of the kept markers after the fit, metres.
    pub residual_rms: f64,
}

/// Rounds of the trimmed similarity fit.
const SIMILARITY_ROUNDS: usize = 5;
/// A marker is kept while its residual is at most this many times the median residual ...
const SIMILARITY_TRIM: f64 = 3.0;
/// ... or this many metres, whichever is larger.
const SIMILARITY_FLOOR_M: f64 = 0.5;

/// PDR position at time `t` by linear interpolation between steps (None outside them).
fn pdr_position_at(steps: &[Step], t: f64) -> Option<[f64; 2]> {
    let k = steps.iter().position(|s| s.t >= t)?;
    if k == 0 {
        return (steps[0].t == t).then(|| [steps[0].x, steps[0].y]);
    }
    let (a, b) = (&steps[k - 1], &steps[k]);
    let u = (t - a.t) / (b.t - a.t);
    Some([a.x + u * (b.x - a.x), a.y + u * (b.y - a.y)])
}

/// The time spans of markers and steps, for errors about markers outside the PDR span (a marker
/// file on another clock).
fn spans_note(steps: &[Step], markers: &[[f64; 3]]) -> String {
    let span = |a: Option<f64>, b: Option<f64>| match (a, b) {
        (Some(a), Some(b)) => format!("{a:.1}..{b:.1} s"),
        _ => "none".to_owned(),
    };
    format!(
        "markers at {}, steps at {}",
        span(markers.first().map(|m| m[0]), markers.last().map(|m| m[0])),
        span(steps.first().map(|s| s.t), steps.last().map(|s| s.t))
    )
}

/// Fits K so that PDR has the size of the marked path: `K = k_used * s` with `s` the scale of
/// the 2-D similarity (Umeyama, [`crate::geometry::umeyama`]) between the PDR positions at the
/// marker times and the markers (`[t, x, y]`), trimmed robustly (markers whose residual exceeds
/// 3x the median, and 0.5 m, are dropped and the fit repeated). Unlike a length fit, a route
/// that turns between two markers does not shorten K: the markers' positions, not a polyline
/// through them, are matched.
///
/// # Errors
/// [`Error::Config`] when `k_used` is not positive, fewer than 3 markers fall inside the PDR
/// span, or the fit is degenerate.
pub fn calibrate_k_similarity(
    steps: &[Step],
    k_used: f64,
    markers: &[[f64; 3]],
) -> Result<KSimilarity> {
    use nalgebra::Vector3;
    if !(k_used.is_finite() && k_used > 0.0) {
        return Err(Error::Config(format!(
            "calibration: K used must be positive, got {k_used}"
        )));
    }
    let mut src = Vec::new();
    let mut dst = Vec::new();
    for m in markers {
        if let Some(p) = pdr_position_at(steps, m[0]) {
            src.push(Vector3::new(p[0], p[1], 0.0));
            dst.push(Vector3::new(m[1], m[2], 0.0));
        }
    }
    let n = src.len();
    if n < 3 {
        return Err(Error::Config(format!(
            "calibration: {n} markers inside the PDR span, at least 3 are needed ({})",
            spans_note(steps, markers)
        )));
    }
    let mut keep = vec![true; n];
    let mut fit = None;
    for _ in 0..SIMILARITY_ROUNDS {
        let (s, d): (Vec<_>, Vec<_>) = src
            .iter()
            .zip(&dst)
            .zip(&keep)
            .filter(|(_, k)| **k)
            .map(|((a, b), _)| (*a, *b))
            .unzip();
        let sim = crate::geometry::umeyama(&s, &d, 2, true)
            .map_err(|e| Error::Config(format!("calibration: similarity fit failed: {e}")))?;
        let residuals: Vec<f64> = src
            .iter()
            .zip(&dst)
            .map(|(a, b)| (sim.apply(a) - b).norm())
            .collect();
        let mut sorted: Vec<f64> = residuals
            .iter()
            .zip(&keep)
            .filter(|(_, k)| **k)
            .map(|(r, _)| *r)
            .collect();
        sorted.sort_by(f64::total_cmp);
        let median = sorted[sorted.len() / 2];
        let limit = (SIMILARITY_TRIM * median).max(SIMILARITY_FLOOR_M);
        let next: Vec<bool> = residuals.iter().map(|r| *r <= limit).collect();
        let kept = next.iter().filter(|k| **k).count();
        let rms = (residuals
            .iter()
            .zip(&keep)
            .filter(|(_, k)| **k)
            .map(|(r, _)| r * r)
            .sum::<f64>()
            / keep.iter().filter(|k| **k).count() as f64)
            .sqrt();
        fit = Some((sim.scale, keep.iter().filter(|k| **k).count(), rms));
        if next == keep || kept < 3 {
            break;
        }
        keep = next;
    }
    let (scale, inliers, residual_rms) =
        fit.ok_or_else(|| Error::Config("calibration: no fit".into()))?;
    Ok(KSimilarity {
        k: k_used * scale,
        scale,
        markers: n,
        inliers,
        residual_rms,
    })
}

/// Result of fitting K by the scales of the local similarities between consecutive markers.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KLocal {
    /// Fitted Weinberg K (`k_used` times `scale`), m / (m/s²)^(1/4).
    pub k: f64,
    /// Σ marker chord / Σ PDR chord over the kept pairs.
    pub scale: f64,
    /// Pairs of consecutive markers inside the PDR span, both chords long enough.
    pub pairs: usize,
    /// Pairs kept by the robust fit.
    pub inliers: usize,
    /// Robust spread (1.4826 x MAD) of the per-pair scales.
    pub spread: f64,
}

/// A pair of consecutive markers enters the local fit when both chords are at least this long,
/// metres (the marker time's uncertainty, a few decimetres of walking, stays under 10 %).
const LOCAL_MIN_CHORD_M: f64 = 2.0;
/// A pair is kept while its scale is within this many robust spreads of the median ...
const LOCAL_TRIM_SPREADS: f64 = 3.0;
/// ... or within this fraction of it, whichever is wider.
const LOCAL_TRIM_FLOOR: f64 = 0.05;

/// Fits K from the local similarities of PDR to the markers (`[t, x, y]`): for each pair of
/// consecutive markers, the 2-D similarity that maps the PDR positions at the two marker times
/// onto the two markers has the scale `|Δmarker| / |ΔPDR|` (the chords between the two times;
/// the walk between them, corners included, is the same for both). Pairs whose scale is more
/// than 3 robust spreads (and 5 %) from the median are dropped (a mistimed marker, a missed
/// step); `K = k_used · Σ|Δmarker| / Σ|ΔPDR|` over the rest. Unlike one similarity over the whole
/// walk, the heading drift PDR accumulates (it bends the walk, and a global fit takes part of the
/// bend for scale) does not enter: each chord only sees the drift of its own segment.
///
/// # Errors
/// [`Error::Config`] when `k_used` is not positive or fewer than 3 pairs of consecutive markers
/// inside the PDR span have chords of at least 2 m.
pub fn calibrate_k_local(steps: &[Step], k_used: f64, markers: &[[f64; 3]]) -> Result<KLocal> {
    if !(k_used.is_finite() && k_used > 0.0) {
        return Err(Error::Config(format!(
            "calibration: K used must be positive, got {k_used}"
        )));
    }
    let inside: Vec<([f64; 2], [f64; 2])> = markers
        .iter()
        .filter_map(|m| pdr_position_at(steps, m[0]).map(|p| (p, [m[1], m[2]])))
        .collect();
    let chord = |a: [f64; 2], b: [f64; 2]| (b[0] - a[0]).hypot(b[1] - a[1]);
    let pairs: Vec<(f64, f64)> = inside
        .windows(2)
        .map(|w| (chord(w[0].1, w[1].1), chord(w[0].0, w[1].0)))
        .filter(|(m, p)| *m >= LOCAL_MIN_CHORD_M && *p >= LOCAL_MIN_CHORD_M)
        .collect();
    if pairs.len() < 3 {
        return Err(Error::Config(format!(
            "calibration: {} pairs of consecutive markers inside the PDR span have chords of at \
             least {LOCAL_MIN_CHORD_M} m, at least 3 are needed ({})",
            pairs.len(),
            spans_note(steps, markers)
        )));
    }
    let scales: Vec<f64> = pairs.iter().map(|(m, p)| m / p).collect();
    let mid = median(&mut scales.clone());
    let spread = 1.4826 * median(&mut scales.iter().map(|s| (s - mid).abs()).collect::<Vec<_>>());
    let limit = (LOCAL_TRIM_SPREADS * spread).max(LOCAL_TRIM_FLOOR * mid);
    let (mut sum_m, mut sum_p, mut inliers) = (0.0, 0.0, 0);
    for ((m, p), s) in pairs.iter().zip(&scales) {
        if (s - mid).abs() <= limit {
            sum_m += m;
            sum_p += p;
            inliers += 1;
        }
    }
    let scale = sum_m / sum_p;
    Ok(KLocal {
        k: k_used * scale,
        scale,
        pairs: pairs.len(),
        inliers,
        spread,
    })
}

#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weinberg_is_k_times_fourth_root_of_range() {
        assert!((weinberg_step_length(0.5, 12.0, -4.0) - 1.0).abs() < 1e-12);
        assert!((weinberg_step_length(0.4, 10.81, 9.81) - 0.4).abs() < 1e-12);
        assert_eq!(weinberg_step_length(0.4, 1.0, 2.0), 0.0);
    }

    #[test]
    fn position_update_follows_heading() {
        let (x, y) = advance(1.0, 2.0, 0.7, std::f64::consts::FRAC_PI_2);
        assert!((x - 1.0).abs() < 1e-12 && (y - 2.7).abs() < 1e-12);
        let (x, y) = advance(0.0, 0.0, 2.0, std::f64::consts::PI / 3.0);
        assert!((x - 1.0).abs() < 1e-12 && (y - 3f64.sqrt()).abs() < 1e-12);
    }

    fn step(t: f64, step_length: f64) -> Step {
        Step {
            t,
            step: 0,
            x: 0.0,
            y: 0.0,
            heading: 0.0,
            step_length,
        }
    }

    #[test]
    fn calibration_recovers_k_and_reports_segment_residual() {
        // Amplitudes r = 2 (k_used 0.5 → step_length 1.0). Two segments: 4 steps over 4.0 m and
        // 2 steps over 2.4 m: K = 6.4 / 12 and residuals ±(K·r_j − D_j).
        let steps: Vec<Step> = (1..=6)
            .map(|i| step(i as f64, 1.0))
            .chain([step(9.0, 1.0)])
            .collect();
        let segs = [
            PathSegment {
                t_start: 0.0,
                t_end: 4.0,
                length: 4.0,
            },
            PathSegment {
                t_start: 4.0,
                t_end: 6.0,
                length: 2.4,
            },
        ];
        let c = calibrate_k(&steps, 0.5, &segs).unwrap();
        let k = 6.4 / 12.0;
        assert!((c.k - k).abs() < 1e-12);
        assert_eq!((c.steps, c.segments), (6, 2));
        assert!((c.distance - 6.4).abs() < 1e-12);
        let r1: f64 = k * 8.0 - 4.0;
        let r2: f64 = k * 4.0 - 2.4;
        assert!((c.residual_rms - ((r1 * r1 + r2 * r2) / 2.0).sqrt()).abs() < 1e-12);
    }

    #[test]
    fn calibration_needs_steps_in_the_span() {
        let segs = [PathSegment {
            t_start: 0.0,
            t_end: 1.0,
            length: 3.0,
        }];
        assert!(calibrate_k(&[step(5.0, 0.7)], 0.4, &segs).is_err());
        assert!(calibrate_k(&[step(0.5, 0.7)], 0.4, &[]).is_err());
    }

    /// PDR walks an L at 0.9 of the true size; one marker is 20 m off: K comes out / 0.9.
    #[test]
    fn similarity_calibration_recovers_the_scale_and_drops_a_wrong_marker() {
        let steps: Vec<Step> = (0..100)
            .map(|i| {
                let (x, y) = if i < 50 {
                    (0.63 * i as f64, 0.0)
                } else {
                    (0.63 * 50.0, 0.63 * (i - 50) as f64)
                };
                Step {
                    t: i as f64,
                    step: i,
                    x,
                    y,
                    heading: 0.0,
                    step_length: 0.63,
                }
            })
            .collect();
        // Truth: PDR / 0.9, rotated by 90 degrees, shifted.
        let mut markers: Vec<[f64; 3]> = (0..10)
            .map(|k| {
                let s = &steps[k * 10 + 5];
                [s.t, 5.0 - s.y / 0.9, 2.0 + s.x / 0.9]
            })
            .collect();
        markers[3][1] += 20.0;
        let c = calibrate_k_similarity(&steps, 0.45, &markers).unwrap();
        assert!((c.scale - 1.0 / 0.9).abs() < 1e-9, "{c:?}");
        assert!((c.k - 0.5).abs() < 1e-9);
        assert_eq!((c.markers, c.inliers), (10, 9));
        assert!(calibrate_k_similarity(&steps, 0.45, &markers[..2]).is_err());
    }
    /// PDR bends (a heading drift of 0.3 degrees per step) and walks at 0.9 of the true length;
    /// one marker is mistimed. The local fit finds 1/0.9; the global similarity does not.
    #[test]
    fn local_calibration_ignores_heading_drift_and_drops_a_mistimed_marker() {
        let drift = 0.3f64.to_radians();
        let mut steps = Vec::new();
        let (mut tx, mut ty, mut px, mut py) = (0.0, 0.0, 0.0, 0.0);
        let mut truth = Vec::new();
        for i in 0..200usize {
            // The true walk: a square spiral of straight legs of 40 steps, 0.7 m each.
            let leg = (i / 40) as f64 * std::f64::consts::FRAC_PI_2;
            tx += 0.7 * leg.cos();
            ty += 0.7 * leg.sin();
            let h = leg + drift * i as f64;
            px += 0.63 * h.cos();
            py += 0.63 * h.sin();
            truth.push([tx, ty]);
            steps.push(Step {
                t: i as f64,
                step: i,
                x: px,
                y: py,
                heading: h,
                step_length: 0.63,
            });
        }
        let mut markers: Vec<[f64; 3]> = (0..20)
            .map(|k| {
                let i = k * 10 + 5;
                [i as f64, truth[i][0], truth[i][1]]
            })
            .collect();
        markers[7][0] += 4.0;
        let c = calibrate_k_local(&steps, 0.45, &markers).unwrap();
        assert!((c.scale - 1.0 / 0.9).abs() < 2e-3, "{c:?}");
        assert!((c.k - 0.5).abs() < 1e-3, "{c:?}");
        assert_eq!(c.pairs, 19);
        assert!(c.inliers <= 17, "{c:?}");
        let global = calibrate_k_similarity(&steps, 0.45, &markers).unwrap();
        assert!((global.scale - 1.0 / 0.9).abs() > 0.01, "{global:?}");
        assert!(calibrate_k_local(&steps, 0.45, &markers[..3]).is_err());
        assert!(calibrate_k_local(&steps, 0.0, &markers).is_err());
    }

    /// Markers on another clock (all after the walk): both fits say where each lies in time.
    #[test]
    fn markers_outside_the_walk_name_both_time_spans() {
        let steps: Vec<Step> = (0..20).map(|i| step(i as f64, 0.7)).collect();
        let markers: Vec<[f64; 3]> = (0..5)
            .map(|k| [1000.0 + 10.0 * k as f64, 0.0, 0.0])
            .collect();
        for e in [
            calibrate_k_local(&steps, 0.45, &markers).unwrap_err(),
            calibrate_k_similarity(&steps, 0.45, &markers).unwrap_err(),
        ] {
            let e = e.to_string();
            assert!(
                e.contains("markers at 1000.0..1040.0 s, steps at 0.0..19.0 s"),
                "{e}"
            );
        }
    }
}
