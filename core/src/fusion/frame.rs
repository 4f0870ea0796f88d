//! Frame start: the rotation and offset `map_from_pdr` from the first few fixes and the PDR
//! displacement between them, robust to one wrong yaw or one wrong position among them.
//!
//! Candidate rotations come from every fix's walking direction (`yaw - psi_k`) and from every
//! pair of fixes PDR carried at least `frame_min_pair_m` apart (direction of the fix
//! displacement minus direction of the PDR displacement). Each candidate is scored by its
//! support: the fixes whose position fits (the offset most fixes agree with, within
//! `gate_sigmas * sigma + frame_drift_fraction * distance from the centroid`) plus, among those
//! fixes only, the yaws within `frame_yaw_tolerance_rad` (a wrong fix's random yaw that happens
//! to agree with a rotation is no evidence for it); the best (then the smallest summed
//! residual) wins. The
//! rotation is then refined as the inverse-variance circular mean of the supporting yaw and pair
//! candidates, the offset as the mean over the fitting fixes. The graph refines both afterwards.

use super::config::FusionConfig;
use super::factors::wrap_angle;
use super::observations::Fix;
use crate::Step;

/// A fix attached to a step node.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NodeFix {
    /// The step node.
    pub node: usize,
    /// The fix.
    pub fix: Fix,
}

/// How fast PDR turns at step `node`: the largest heading change to a neighbouring step that
/// exists, radians. A fix's walking direction is compared with the heading of one step; where
/// the walker turns (a fix taken at a corner) that step's heading is ambiguous by about this
/// much, so it is added to the fix's yaw sigma ([`yaw_sigma_at`]).
pub fn local_turn(steps: &[Step], node: usize) -> f64 {
    let Some(here) = steps.get(node) else {
        return 0.0;
    };
    let back = node
        .checked_sub(1)
        .and_then(|j| steps.get(j))
        .map_or(0.0, |s| wrap_angle(here.heading - s.heading).abs());
    let ahead = steps
        .get(node + 1)
        .map_or(0.0, |s| wrap_angle(s.heading - here.heading).abs());
    back.max(ahead)
}

/// The yaw sigma of `fix` at step `node`: the fix's own (`yaw_sigma`) and the ambiguity of the
/// step heading it is compared with where PDR turns ([`local_turn`]), in quadrature.
pub fn yaw_sigma_at(config: &FusionConfig, steps: &[Step], node: usize, fix: &Fix) -> f64 {
    config.yaw_sigma(fix.inliers).hypot(local_turn(steps, node))
}

/// A fitted frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameFit {
    /// Rotation PDR -> map, radians.
    pub theta: f64,
    /// Offset: `map = R(theta) pdr + translation`.
    pub translation: [f64; 2],
    /// Per start fix: its position fits the frame.
    pub inliers: Vec<bool>,
    /// Support of the chosen rotation (fitting positions plus their agreeing yaws).
    pub support: usize,
    /// Fixes whose position fits and whose yaw agrees with the rotation.
    pub yaw_inliers: usize,
}

impl FrameFit {
    /// Number of fixes whose position fits.
    pub fn position_inliers(&self) -> usize {
        self.inliers.iter().filter(|b| **b).count()
    }

    /// Map position of a PDR-frame point.
    pub fn apply(&self, q: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.theta.sin_cos();
        [
            c * q[0] - s * q[1] + self.translation[0],
            s * q[0] + c * q[1] + self.translation[1],
        ]
    }
}

fn rotate(theta: f64, q: [f64; 2]) -> [f64; 2] {
    let (s, c) = theta.sin_cos();
    [c * q[0] - s * q[1], s * q[0] + c * q[1]]
}

/// A rotation candidate: angle, precision weight, and the fixes it comes from.
struct Candidate {
    theta: f64,
    weight: f64,
    from: (usize, Option<usize>),
}

/// Fits `map_from_pdr` to the start fixes; `steps` are the PDR steps (PDR frame) the fixes'
/// nodes index. None when no rotation can be formed (no yaw and no pair far enough apart).
pub fn fit_frame(config: &FusionConfig, steps: &[Step], fixes: &[NodeFix]) -> Option<FrameFit> {
    let q: Vec<[f64; 2]> = fixes
        .iter()
        .map(|f| [steps[f.node].x, steps[f.node].y])
        .collect();
    let sigma: Vec<f64> = fixes
        .iter()
        .map(|f| config.fix_position_sigma(&f.fix))
        .collect();
    let mut candidates = Vec::new();
    let mut yaw_theta: Vec<Option<f64>> = Vec::with_capacity(fixes.len());
    for (i, f) in fixes.iter().enumerate() {
        let t = f
            .fix
            .camera_yaw
            .map(|y| wrap_angle(y + config.mount_offset_rad - steps[f.node].heading));
        // A yaw taken where PDR turns by more than the tolerance within a step cannot tell the
        // rotation to within that tolerance: it is neither a candidate nor support.
        let t = t.filter(|_| local_turn(steps, f.node) <= config.frame_yaw_tolerance_rad);
        if let Some(theta) = t {
            candidates.push(Candidate {
                theta,
                weight: yaw_sigma_at(config, steps, f.node, &f.fix).powi(-2),
                from: (i, None),
            });
        }
        yaw_theta.push(t);
    }
    for i in 0..fixes.len() {
        for j in i + 1..fixes.len() {
            let dq = [q[j][0] - q[i][0], q[j][1] - q[i][1]];
            let d = dq[0].hypot(dq[1]);
            if d < config.frame_min_pair_m {
                continue;
            }
            let dz = [
                fixes[j].fix.x - fixes[i].fix.x,
                fixes[j].fix.y - fixes[i].fix.y,
            ];
            let theta = wrap_angle(dz[1].atan2(dz[0]) - dq[1].atan2(dq[0]));
            let s2 = sigma[i].powi(2) + sigma[j].powi(2);
            candidates.push(Candidate {
                theta,
                weight: d * d / s2,
                from: (i, Some(j)),
            });
        }
    }
    if candidates.is_empty() {
        return None;
    }
    let centroid = [
        q.iter().map(|p| p[0]).sum::<f64>() / q.len() as f64,
        q.iter().map(|p| p[1]).sum::<f64>() / q.len() as f64,
    ];
    let tolerance: Vec<f64> = (0..fixes.len())
        .map(|i| {
            config.gate_sigmas * sigma[i]
                + config.frame_drift_fraction * (q[i][0] - centroid[0]).hypot(q[i][1] - centroid[1])
        })
        .collect();
    // Score every candidate rotation.
    let evaluate = |theta: f64| -> (Vec<bool>, [f64; 2], usize, f64, usize) {
        let offsets: Vec<[f64; 2]> = fixes
            .iter()
            .zip(&q)
            .map(|(f, p)| {
                let r = rotate(theta, *p);
                [f.fix.x - r[0], f.fix.y - r[1]]
            })
            .collect();
        // Each fix's offset is a hypothesis; the one most fixes agree with wins (a consensus,
        // not a median: a run of wrong fixes after a good one must not outvote it).
        let mut best: Option<(usize, f64, Vec<bool>)> = None;
        for h in &offsets {
            let mut inliers = Vec::with_capacity(fixes.len());
            let mut residual = 0.0;
            for (i, o) in offsets.iter().enumerate() {
                let r = (o[0] - h[0]).hypot(o[1] - h[1]);
                inliers.push(r <= tolerance[i]);
                residual += r.min(tolerance[i]);
            }
            let count = inliers.iter().filter(|b| **b).count();
            let better = match &best {
                None => true,
                Some((c, r, _)) => count > *c || (count == *c && residual < *r),
            };
            if better {
                best = Some((count, residual, inliers));
            }
        }
        let (_, residual, inliers) = best.unwrap_or((0, 0.0, vec![false; offsets.len()]));
        let n_in = inliers.iter().filter(|b| **b).count().max(1) as f64;
        let mut t = [0.0; 2];
        for (o, ok) in offsets.iter().zip(&inliers) {
            if *ok {
                t[0] += o[0] / n_in;
                t[1] += o[1] / n_in;
            }
        }
        let yaws = yaw_theta
            .iter()
            .zip(&inliers)
            .filter(|(y, ok)| {
                **ok && y
                    .is_some_and(|y| wrap_angle(y - theta).abs() <= config.frame_yaw_tolerance_rad)
            })
            .count();
        let support = inliers.iter().filter(|b| **b).count() + yaws;
        (inliers, t, support, residual, yaws)
    };
    let mut best: Option<(usize, f64, usize)> = None;
    for (k, c) in candidates.iter().enumerate() {
        let (_, _, support, residual, _) = evaluate(c.theta);
        let better = match best {
            None => true,
            Some((s, r, _)) => support > s || (support == s && residual < r),
        };
        if better {
            best = Some((support, residual, k));
        }
    }
    let (_, _, k) = best?;
    let seed = candidates[k].theta;
    let (inliers, _, _, _, _) = evaluate(seed);
    // Refine: inverse-variance circular mean of the candidates that agree with the seed and
    // come from fitting fixes only.
    let (mut sx, mut sy) = (0.0, 0.0);
    for c in &candidates {
        let fits = inliers[c.from.0] && c.from.1.is_none_or(|j| inliers[j]);
        if fits && wrap_angle(c.theta - seed).abs() <= config.frame_yaw_tolerance_rad {
            sx += c.weight * c.theta.cos();
            sy += c.weight * c.theta.sin();
        }
    }
    let theta = if sx == 0.0 && sy == 0.0 {
        seed
    } else {
        sy.atan2(sx)
    };
    let (inliers, _, support, _, yaw_inliers) = evaluate(theta);
    let n_in = inliers.iter().filter(|b| **b).count().max(1) as f64;
    let mut translation = [0.0; 2];
    for ((f, p), ok) in fixes.iter().zip(&q).zip(&inliers) {
        if *ok {
            let r = rotate(theta, *p);
            translation[0] += (f.fix.x - r[0]) / n_in;
            translation[1] += (f.fix.y - r[1]) / n_in;
        }
    }
    Some(FrameFit {
        theta,
        translation,
        inliers,
        support,
        yaw_inliers,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;

    /// An L-shaped PDR walk; the map is PDR rotated by 0.7 rad and shifted by (10, -5).
    fn scene() -> (Vec<Step>, Vec<NodeFix>, f64) {
        let theta = 0.7;
        let mut steps = Vec::new();
        let (mut x, mut y) = (0.0, 0.0);
        for i in 0..80 {
            let heading = if i < 40 { 0.0 } else { 1.5 };
            x += 0.7 * f64::cos(heading);
            y += 0.7 * f64::sin(heading);
            steps.push(Step {
                t: i as f64 * 0.5,
                step: i,
                x,
                y,
                heading,
                step_length: 0.7,
            });
        }
        let fit = FrameFit {
            theta,
            translation: [10.0, -5.0],
            inliers: vec![],
            support: 0,
            yaw_inliers: 0,
        };
        let fixes = [5, 25, 45, 65]
            .iter()
            .map(|&k| {
                let s: &Step = &steps[k];
                let p = fit.apply([s.x, s.y]);
                NodeFix {
                    node: k,
                    fix: Fix {
                        t: s.t,
                        x: p[0],
                        y: p[1],
                        camera_yaw: Some(s.heading + theta),
                        inliers: 100,
                        position_sigma_m: None,
                    },
                }
            })
            .collect();
        (steps, fixes, theta)
    }

    #[test]
    fn exact_fixes_give_the_exact_frame() {
        let (steps, fixes, theta) = scene();
        let f = fit_frame(&FusionConfig::default(), &steps, &fixes).unwrap();
        assert!((f.theta - theta).abs() < 1e-9, "{f:?}");
        assert!((f.translation[0] - 10.0).abs() < 1e-9);
        assert!((f.translation[1] + 5.0).abs() < 1e-9);
        assert_eq!(f.position_inliers(), 4);
    }

    #[test]
    fn one_wrong_yaw_or_position_does_not_decide_it() {
        let cfg = FusionConfig::default();
        let (steps, mut fixes, theta) = scene();
        fixes[0].fix.camera_yaw = fixes[0]
            .fix
            .camera_yaw
            .map(|y| y + std::f64::consts::FRAC_PI_2);
        // Even with two fixes only, the pair direction outvotes the wrong yaw.
        let f2 = fit_frame(&cfg, &steps, &fixes[..2]).unwrap();
        assert!((f2.theta - theta).abs() < 1e-9, "{f2:?}");
        let f = fit_frame(&cfg, &steps, &fixes).unwrap();
        assert!((f.theta - theta).abs() < 1e-9, "{f:?}");
        let (steps, mut fixes, theta) = scene();
        fixes[0].fix.x += 12.0;
        let f = fit_frame(&cfg, &steps, &fixes[..3]).unwrap();
        assert!((f.theta - theta).abs() < 1e-9, "{f:?}");
        assert_eq!(f.inliers, vec![false, true, true]);
        assert!((f.translation[0] - 10.0).abs() < 1e-9);
    }

    #[test]
    fn a_yaw_at_a_corner_is_weighed_by_the_turn() {
        let cfg = FusionConfig::default();
        let (steps, fixes, _) = scene();
        // Straight on: the fix's own sigma; at the corner (steps 39 -> 40 turn by 1.5 rad) the
        // turn dominates, on both sides of it.
        assert_eq!(local_turn(&steps, 10), 0.0);
        assert!((local_turn(&steps, 39) - 1.5).abs() < 1e-12);
        assert!((local_turn(&steps, 40) - 1.5).abs() < 1e-12);
        assert_eq!(local_turn(&steps, 79), 0.0);
        assert_eq!(local_turn(&steps, 80), 0.0);
        let f = &fixes[0].fix;
        assert!((yaw_sigma_at(&cfg, &steps, 10, f) - 0.1).abs() < 1e-12);
        assert!((yaw_sigma_at(&cfg, &steps, 40, f) - 0.1f64.hypot(1.5)).abs() < 1e-12);
        // A yaw 0.3 rad off (within the tolerance) taken at the corner is no rotation candidate
        // and no support: the pair alone decides, exactly.
        let mut at_corner = fixes[..2].to_vec();
        at_corner[0].node = 40;
        let s = &steps[40];
        let p = FrameFit {
            theta: 0.7,
            translation: [10.0, -5.0],
            inliers: vec![],
            support: 0,
            yaw_inliers: 0,
        }
        .apply([s.x, s.y]);
        at_corner[0].fix = Fix {
            x: p[0],
            y: p[1],
            camera_yaw: Some(steps[40].heading + 0.7 + 0.3),
            ..at_corner[0].fix
        };
        at_corner[1].node = 70;
        let s = &steps[70];
        let p = FrameFit {
            theta: 0.7,
            translation: [10.0, -5.0],
            inliers: vec![],
            support: 0,
            yaw_inliers: 0,
        }
        .apply([s.x, s.y]);
        at_corner[1].fix = Fix {
            x: p[0],
            y: p[1],
            camera_yaw: None,
            ..at_corner[1].fix
        };
        let fit = fit_frame(&cfg, &steps, &at_corner).unwrap();
        assert!((fit.theta - 0.7).abs() < 1e-9, "{fit:?}");
        assert_eq!(fit.yaw_inliers, 0);
    }

    #[test]
    fn no_yaw_and_no_pair_gives_no_frame() {
        let (steps, mut fixes, _) = scene();
        fixes[0].fix.camera_yaw = None;
        assert!(fit_frame(&FusionConfig::default(), &steps, &fixes[..1]).is_none());
        let f = fit_frame(&FusionConfig::default(), &steps, &{
            let mut v = fixes[..2].to_vec();
            v[1].fix.camera_yaw = None;
            v
        })
        .unwrap();
        assert!((f.theta - 0.7).abs() < 1e-9);
    }
}
