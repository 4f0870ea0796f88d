//! The phone's IMU: ideal specific force and angular rate from a smooth pose trajectory, plus
//! the errors of a phone-grade MEMS accelerometer and gyroscope.
//!
//! # Ideal measurements
//! For a pose `world_from_phone(t) = (R(t), p(t))` (world z up), the accelerometer measures the
//! specific force in phone axes, `f = Rᵀ (p̈ − g_vec)` with `g_vec = (0, 0, −9.80665)` m/s²: at
//! rest it reads +9.80665 m/s² along the phone axis that points up. The gyroscope measures the
//! body-frame angular rate `ω` with `Ṙ = R [ω]×`. Both are computed from the analytic
//! (C²) trajectory by central differences with step [`DIFF_STEP_S`] = 1 ms, far finer than the
//! 100 Hz output: `p̈ ≈ (p(t+h) − 2p(t) + p(t−h)) / h²` and
//! `ω ≈ log(R(t−h)ᵀ R(t+h)) / 2h`, both with O(h²) error (below 1e-4 m/s² and 1e-5 rad/s here).
//!
//! # Errors (defaults: a phone-grade 6-axis MEMS, datasheet values)
//! - White noise from the noise density `ND` over the output bandwidth, taken as the Nyquist
//!   band `rate/2` (the sensors' digital low-pass is set near ODR/2): per-sample σ = ND·√(rate/2).
//!   Accelerometer 180 µg/√Hz and gyroscope 0.007 °/s/√Hz: Bosch BMI160 datasheet
//!   (BST-BMI160-DS000, table "accelerometer / gyroscope output noise"). (The humolire phone's
//!   ST LSM6DS3 lists 90 µg/√Hz and 7 mdps/√Hz.)
//! - Constant turn-on bias per axis, `N(0, σ)`. Datasheet zero-g offset (±40 mg) and zero-rate
//!   offset (±3 °/s) are for the raw, uncalibrated part; Android's calibrated sensor streams
//!   (what the humolire files are) remove most of it at run time, so the defaults are the
//!   residual: 3 mg and 0.05 °/s (assumed, not a datasheet value).
//! - Bias random walk `b_{k+1} = b_k + σ_rw √dt · N(0, 1)`: 0.03 mg/√s (accelerometer) and
//!   0.0005 °/s/√s (gyroscope), i.e. bias drift over a 6-minute walk of about 0.6 mg and
//!   0.01 °/s, the order of the in-run bias instability of consumer MEMS gyros (several °/h)
//!   (assumed, not a datasheet value).
//! - Scale-factor error per axis, `N(0, σ)`: 0.5 % for both (BMI160 sensitivity tolerance ±1 %
//!   for the gyroscope; residual after factory calibration).
//! - Timestamps: each sample is taken at `k/rate + j_k`, `j_k ~ N(0, σ_j)` clamped to ±0.4/rate,
//!   so the output stays strictly increasing; σ_j = 1 ms (Android sensor event jitter).

use nalgebra::{Isometry3, Vector3};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

pub use super::config::ImuErrorConfig;
use reloc_pdr_core::imu::ImuSample;
use reloc_pdr_core::{Error, Result};

/// Standard gravity, m/s² (the accelerometer reads this at rest).
pub const STANDARD_GRAVITY: f64 = 9.80665;
/// Central-difference step for the ideal measurements, seconds.
pub const DIFF_STEP_S: f64 = 1e-3;
/// Largest timestamp jitter, as a fraction of the sample period (keeps times increasing).
const MAX_JITTER_FRACTION: f64 = 0.4;
/// Micro-g to m/s².
const MICRO_G: f64 = STANDARD_GRAVITY * 1e-6;
/// Milli-g to m/s².
const MILLI_G: f64 = STANDARD_GRAVITY * 1e-3;

/// Ideal accelerometer (specific force, m/s²) and gyroscope (rad/s) readings in phone axes at
/// time `t` of the trajectory `world_from_phone`.
pub fn ideal_imu_at(
    world_from_phone: &dyn Fn(f64) -> Isometry3<f64>,
    t: f64,
) -> (Vector3<f64>, Vector3<f64>) {
    let h = DIFF_STEP_S;
    let before = world_from_phone(t - h);
    let now = world_from_phone(t);
    let after = world_from_phone(t + h);
    // Differences relative to the current position keep the rounding error small far from the
    // origin.
    let p0 = now.translation.vector;
    let acc_world = ((after.translation.vector - p0) + (before.translation.vector - p0)) / (h * h);
    let gravity = Vector3::new(0.0, 0.0, -STANDARD_GRAVITY);
    let specific_force = now.rotation.inverse() * (acc_world - gravity);
    let gyro = (before.rotation.inverse() * after.rotation).scaled_axis() / (2.0 * h);
    (specific_force, gyro)
}

/// Per-axis error state of one sensor.
struct SensorErrors {
    bias: Vector3<f64>,
    scale: Vector3<f64>,
    noise_sd: f64,
    walk_sd: f64,
}

impl SensorErrors {
    fn new(bias_sd: f64, scale_sd: f64, noise_sd: f64, walk_sd: f64, rng: &mut ChaCha8Rng) -> Self {
        let mut normal3 = || {
            let v: [f64; 3] = std::array::from_fn(|_| rng.sample(StandardNormal));
            Vector3::from(v)
        };
        let bias = normal3() * bias_sd;
        let scale = Vector3::repeat(1.0) + normal3() * scale_sd;
        Self {
            bias,
            scale,
            noise_sd,
            walk_sd,
        }
    }

    fn measure(&mut self, truth: &Vector3<f64>, rng: &mut ChaCha8Rng) -> [f64; 3] {
        let noise: [f64; 3] = std::array::from_fn(|_| rng.sample(StandardNormal));
        let walk: [f64; 3] = std::array::from_fn(|_| rng.sample(StandardNormal));
        let value =
            truth.component_mul(&self.scale) + self.bias + Vector3::from(noise) * self.noise_sd;
        self.bias += Vector3::from(walk) * self.walk_sd;
        [value.x, value.y, value.z]
    }
}

/// IMU samples of a trajectory at `rate_hz` from `t0` for `n` samples, with the errors of
/// `config` drawn from `rng`.
pub fn synthesize_imu(
    world_from_phone: &dyn Fn(f64) -> Isometry3<f64>,
    t0: f64,
    n: usize,
    rate_hz: f64,
    config: &ImuErrorConfig,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<ImuSample>> {
    config.validate()?;
    if !(rate_hz.is_finite() && rate_hz > 0.0) {
        return Err(Error::Config(format!(
            "IMU rate must be > 0 Hz, got {rate_hz}"
        )));
    }
    let dt = 1.0 / rate_hz;
    let bandwidth_sqrt = (0.5 * rate_hz).sqrt();
    let deg = std::f64::consts::PI / 180.0;
    let mut acc = SensorErrors::new(
        config.acc_bias_mg * MILLI_G,
        config.acc_scale_sd,
        config.acc_noise_ug_per_sqrt_hz * MICRO_G * bandwidth_sqrt,
        config.acc_bias_walk_mg_per_sqrt_s * MILLI_G * dt.sqrt(),
        rng,
    );
    let mut gyro = SensorErrors::new(
        config.gyro_bias_dps * deg,
        config.gyro_scale_sd,
        config.gyro_noise_dps_per_sqrt_hz * deg * bandwidth_sqrt,
        config.gyro_bias_walk_dps_per_sqrt_s * deg * dt.sqrt(),
        rng,
    );
    let jitter_sd = config.timestamp_jitter_ms * 1e-3;
    let max_jitter = MAX_JITTER_FRACTION * dt;
    let mut samples = Vec::with_capacity(n);
    for k in 0..n {
        let z: f64 = rng.sample(StandardNormal);
        let jitter = (jitter_sd * z).clamp(if k == 0 { 0.0 } else { -max_jitter }, max_jitter);
        let t = t0 + k as f64 * dt + jitter;
        let (f, w) = ideal_imu_at(world_from_phone, t);
        samples.push(ImuSample {
            t,
            acc: acc.measure(&f, rng),
            gyro: gyro.measure(&w, rng),
        });
    }
    Ok(samples)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};
    use rand::SeedableRng;

    #[test]
    fn circle_at_constant_yaw_rate_gives_centripetal_force_and_rate() {
        // Phone flat (z up), moving on a circle of radius r at angular rate w, yawing with it.
        let (r, w) = (2.0, 0.7);
        let traj = move |t: f64| {
            Isometry3::from_parts(
                Translation3::new(r * (w * t).cos(), r * (w * t).sin(), 1.0),
                UnitQuaternion::from_euler_angles(0.0, 0.0, w * t),
            )
        };
        let (f, g) = ideal_imu_at(&traj, 3.0);
        // In the rotating (body) frame the centripetal acceleration points to the centre: -x
        // of a frame whose x axis points radially outwards.
        assert!((f.x + r * w * w).abs() < 1e-5, "{f}");
        assert!(f.y.abs() < 1e-5);
        assert!((f.z - STANDARD_GRAVITY).abs() < 1e-6);
        assert!((g - Vector3::new(0.0, 0.0, w)).norm() < 1e-9, "{g}");
    }

    #[test]
    fn body_rate_is_in_phone_axes() {
        // Phone pitched 90° about world x (its y axis up), then rolling about its own y axis.
        let w = 0.3;
        let traj = move |t: f64| {
            let r = UnitQuaternion::from_euler_angles(std::f64::consts::FRAC_PI_2, 0.0, 0.0)
                * UnitQuaternion::from_euler_angles(0.0, w * t, 0.0);
            Isometry3::from_parts(Translation3::identity(), r)
        };
        let (f, g) = ideal_imu_at(&traj, 1.0);
        assert!((g - Vector3::new(0.0, w, 0.0)).norm() < 1e-9, "{g}");
        // Gravity along the phone's +y (which points up), whatever the roll about y.
        assert!(
            (f - Vector3::new(0.0, STANDARD_GRAVITY, 0.0)).norm() < 1e-6,
            "{f}"
        );
    }

    #[test]
    fn noise_matches_the_density_and_times_increase() {
        let traj = |_t: f64| Isometry3::identity();
        let config = ImuErrorConfig {
            acc_bias_mg: 0.0,
            gyro_bias_dps: 0.0,
            acc_bias_walk_mg_per_sqrt_s: 0.0,
            gyro_bias_walk_dps_per_sqrt_s: 0.0,
            ..ImuErrorConfig::default()
        };
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let samples = synthesize_imu(&traj, 0.0, 20_000, 100.0, &config, &mut rng).unwrap();
        assert!(samples.windows(2).all(|w| w[1].t > w[0].t));
        let sd = |v: Vec<f64>| {
            let m = v.iter().sum::<f64>() / v.len() as f64;
            (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64).sqrt()
        };
        let gx = sd(samples.iter().map(|s| s.gyro[0]).collect());
        let ax = sd(samples.iter().map(|s| s.acc[0]).collect());
        let expected_g = 0.007_f64.to_radians() * 50f64.sqrt();
        let expected_a = 180e-6 * STANDARD_GRAVITY * 50f64.sqrt();
        assert!((gx / expected_g - 1.0).abs() < 0.03, "{gx} vs {expected_g}");
        assert!((ax / expected_a - 1.0).abs() < 0.03, "{ax} vs {expected_a}");
    }

    #[test]
    fn invalid_config_is_rejected() {
        let config = ImuErrorConfig {
            gyro_bias_dps: -1.0,
            ..ImuErrorConfig::default()
        };
        assert!(config.validate().is_err());
    }
}
