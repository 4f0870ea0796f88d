//! Synthetic observation streams with known truth, for testing and benchmarking fusion
//! without IMU or vision: a corridor-like walk (straight legs joined by 90 degree turns), PDR steps with
//! step-length noise and a drifting gyro heading (linear bias plus random walk) in a PDR frame
//! rotated away from the map, and relocalization fixes every few steps with Gaussian noise and a
//! fraction of gross outliers (uniformly 5-30 m off in a random direction, random yaw, inlier
//! counts that pass the reliability test, as the paper's abnormal relocalizations do).
//!
//! The first fix is always an inlier: it anchors the map frame (the paper's prior), and a wrong
//! anchor is outside what a robust kernel can repair.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::factors::wrap_angle;
use super::observations::Fix;
use crate::{Error, Result, Step};

/// Parameters of a synthetic stream.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SyntheticConfig {
    /// Number of steps.
    pub steps: usize,
    /// Time between steps, seconds.
    pub step_period_s: f64,
    /// True step length, metres.
    pub step_length_m: f64,
    /// Steps per straight leg before a 90 degree turn.
    pub leg_steps: usize,
    /// Relative step-length noise (sigma).
    pub step_length_noise: f64,
    /// Gyro heading bias, radians per step.
    pub heading_bias_rad: f64,
    /// Random walk of the heading error, radians per step (sigma).
    pub heading_walk_rad: f64,
    /// Rotation of the PDR frame from the map frame, radians.
    pub pdr_frame_rad: f64,
    /// A fix every this many steps.
    pub fix_every: usize,
    /// Fix position noise (sigma), metres.
    pub fix_noise_m: f64,
    /// Fix yaw noise (sigma), radians.
    pub yaw_noise_rad: f64,
    /// Fraction of fixes that are gross outliers.
    pub outlier_fraction: f64,
    /// Outlier displacement range, metres.
    pub outlier_range_m: (f64, f64),
    /// Inlier count written on every fix (reliable).
    pub inliers: u32,
    /// Random seed.
    pub seed: u64,
}

impl Default for SyntheticConfig {
    /// A 600-step walk (5.5 min), fixes every 3 steps with 0.3 m noise, a 0.015 degree per step
    /// gyro bias (9 degrees of drift by the end) plus a 0.03 degree per step random walk (PDR
    /// alone ends about 2% of the distance off, like the paper's PDR), no outliers.
    fn default() -> Self {
        SyntheticConfig {
            steps: 600,
            step_period_s: 0.55,
            step_length_m: 0.7,
            leg_steps: 40,
            step_length_noise: 0.03,
            heading_bias_rad: 0.015_f64.to_radians(),
            heading_walk_rad: 0.03_f64.to_radians(),
            pdr_frame_rad: 0.8,
            fix_every: 3,
            fix_noise_m: 0.3,
            yaw_noise_rad: 3.0_f64.to_radians(),
            outlier_fraction: 0.0,
            outlier_range_m: (5.0, 30.0),
            inliers: 100,
            seed: 1,
        }
    }
}

/// A generated stream.
#[derive(Debug, Clone)]
pub struct SyntheticStream {
    /// PDR steps (PDR frame).
    pub steps: Vec<Step>,
    /// Fixes (map frame), time-sorted.
    pub fixes: Vec<Fix>,
    /// Whether each fix is a gross outlier.
    pub outlier: Vec<bool>,
    /// True map position after each step.
    pub truth: Vec<[f64; 2]>,
}

/// Generates a stream.
///
/// # Errors
/// [`Error::Config`] for non-positive sizes or noise levels out of range.
pub fn generate(c: &SyntheticConfig) -> Result<SyntheticStream> {
    if c.steps == 0 || c.fix_every == 0 || c.leg_steps == 0 {
        return Err(Error::Config(
            "synthetic: steps, fix_every and leg_steps must be positive".into(),
        ));
    }
    if !(0.0..=1.0).contains(&c.outlier_fraction) || c.outlier_range_m.0 > c.outlier_range_m.1 {
        return Err(Error::Config(
            "synthetic: outlier fraction in [0, 1], range ordered".into(),
        ));
    }
    let normal = |s: f64| Normal::new(0.0, s).map_err(|e| Error::Config(e.to_string()));
    let (n_len, n_walk, n_fix, n_yaw) = (
        normal(c.step_length_noise)?,
        normal(c.heading_walk_rad)?,
        normal(c.fix_noise_m)?,
        normal(c.yaw_noise_rad)?,
    );
    let mut rng = ChaCha8Rng::seed_from_u64(c.seed);
    let mut steps = Vec::with_capacity(c.steps);
    let mut truth = Vec::with_capacity(c.steps);
    let mut true_heading = Vec::with_capacity(c.steps);
    let (mut tx, mut ty) = (0.0, 0.0);
    let (mut px, mut py) = (0.0, 0.0);
    let mut walk = 0.0;
    for k in 0..c.steps {
        // Legs alternate between the base direction and a 90 degree turn, left for two
        // pairs of legs then right (a staircase with turns both ways).
        let leg = k / c.leg_steps;
        let turn = if leg % 4 < 2 { 1.0 } else { -1.0 };
        let psi = 0.3 + turn * std::f64::consts::FRAC_PI_2 * ((leg % 2) as f64);
        tx += c.step_length_m * psi.cos();
        ty += c.step_length_m * psi.sin();
        truth.push([tx, ty]);
        true_heading.push(psi);
        walk += n_walk.sample(&mut rng);
        let pdr_heading = wrap_angle(psi - c.pdr_frame_rad + c.heading_bias_rad * k as f64 + walk);
        let length = c.step_length_m * (1.0 + n_len.sample(&mut rng));
        px += length * pdr_heading.cos();
        py += length * pdr_heading.sin();
        steps.push(Step {
            t: k as f64 * c.step_period_s,
            step: k,
            x: px,
            y: py,
            heading: pdr_heading,
            step_length: length,
        });
    }
    let mut fixes = Vec::new();
    let mut outlier = Vec::new();
    for k in (0..c.steps).step_by(c.fix_every) {
        let bad = !fixes.is_empty() && rng.random::<f64>() < c.outlier_fraction;
        let (x, y, yaw) = if bad {
            let r = rng.random_range(c.outlier_range_m.0..=c.outlier_range_m.1);
            let a = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            let yaw = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
            (truth[k][0] + r * a.cos(), truth[k][1] + r * a.sin(), yaw)
        } else {
            (
                truth[k][0] + n_fix.sample(&mut rng),
                truth[k][1] + n_fix.sample(&mut rng),
                wrap_angle(true_heading[k] + n_yaw.sample(&mut rng)),
            )
        };
        fixes.push(Fix {
            t: steps[k].t + 0.05,
            x,
            y,
            camera_yaw: Some(yaw),
            inliers: c.inliers,
            position_sigma_m: None,
        });
        outlier.push(bad);
    }
    Ok(SyntheticStream {
        steps,
        fixes,
        outlier,
        truth,
    })
}

/// Horizontal RMSE of `estimate` against `truth`, matching rows by their step index, metres.
pub fn rmse(estimate: &[Step], truth: &[[f64; 2]]) -> f64 {
    let mut sum = 0.0;
    let mut n = 0usize;
    for e in estimate {
        if let Some(t) = truth.get(e.step) {
            sum += (e.x - t[0]).powi(2) + (e.y - t[1]).powi(2);
            n += 1;
        }
    }
    (sum / n.max(1) as f64).sqrt()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;

    #[test]
    fn stream_has_the_requested_shape_and_outlier_rate() {
        let c = SyntheticConfig {
            outlier_fraction: 0.3,
            ..SyntheticConfig::default()
        };
        let s = generate(&c).unwrap();
        assert_eq!(s.steps.len(), 600);
        assert_eq!(s.fixes.len(), 200);
        assert!(!s.outlier[0]);
        let rate = s.outlier.iter().filter(|b| **b).count() as f64 / 200.0;
        assert!((0.2..0.4).contains(&rate), "{rate}");
        assert!(generate(&SyntheticConfig { fix_every: 0, ..c }).is_err());
    }
}
