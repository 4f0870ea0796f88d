//! How the phone is held while walking: its pose from the walked path and the gait state.
//!
//! # Phone frame
//! The phone frame is the Android device frame: x right, y up along the screen, z out of the
//! screen. The phone is held in front of the walker (`hold.forward_m` ahead of the body axis, at
//! `hold.height_m`), screen facing up and back towards the walker, with its +y axis pointing
//! forward and pitched up by θ above the horizontal:
//! `world_from_phone = Rz(ψ − 90°) · Rx(θ) · Ry(φ)` (intrinsic z-x-y), where ψ is the phone's yaw
//! (the direction its +y axis points, CCW from world +x), θ the pitch and φ the roll about the
//! phone's own y axis. Flat on a table (θ = φ = 0) the phone's z axis points up. The camera on
//! the back looks along −z, i.e. forward and down by 90° − θ.
//! - ψ = path heading + constant offset `N(0, yaw_offset_sd_deg)` + trunk rotation once per stride
//!   (`yaw_sway_deg`) + hand sway.
//! - θ wanders smoothly within `[pitch_min_deg, pitch_max_deg]` as a function of distance walked
//!   (wavelength about `pitch_wander_m`), plus a bob once per step (`pitch_bob_deg`) and hand sway.
//! - φ sways once per stride (`roll_sway_deg`) plus hand sway.
//! - Position: the COM's vertical motion reaches the hand scaled by `vertical_gain` (the arm damps
//!   it), plus the COM's lateral sway and the hand's own sway.
//!
//! Hand sway is band-limited noise (a sum of 8 sinusoids with random frequencies in
//! `hand_band_hz` and random phases, standard deviation `hand_position_sd_m` / `hand_angle_sd_deg`),
//! at full strength while walking and at `standing_sway_fraction` (default 0.1) while standing
//! (a held phone is never still). Physiological tremor (the same kind of noise in
//! `tremor_band_hz`, default 8-12 Hz, σ = `tremor_position_sd_m` = 10 µm and
//! `tremor_angle_sd_deg` = 0.01°, i.e. about 0.04 m/s² and 0.6 °/s) is always on.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector2, Vector3};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

pub use super::config::HoldConfig;
use super::gait::GaitState;
use super::walk_path::PathPoint;

/// Sinusoids per band-limited noise process.
const NOISE_COMPONENTS: usize = 8;
/// Shapes the pitch wander: θ = mid + half-range · (2/π) · atan(PITCH_SPREAD · p), p ~ N(0, 1).
const PITCH_SPREAD: f64 = 1.5;

/// Band-limited noise: a sum of sinusoids with random frequencies and phases.
#[derive(Debug, Clone)]
struct SmoothNoise {
    components: Vec<(f64, f64, f64)>,
}

impl SmoothNoise {
    /// Standard deviation `sd`, frequencies uniform in `[lo, hi]` (per unit of the argument).
    fn new(sd: f64, lo: f64, hi: f64, rng: &mut ChaCha8Rng) -> Self {
        let amp = sd * (2.0 / NOISE_COMPONENTS as f64).sqrt();
        let components = (0..NOISE_COMPONENTS)
            .map(|_| {
                let f = lo + (hi - lo) * rng.random::<f64>();
                let phase = std::f64::consts::TAU * rng.random::<f64>();
                (amp, f, phase)
            })
            .collect();
        Self { components }
    }

    fn at(&self, x: f64) -> f64 {
        self.components
            .iter()
            .map(|(a, f, p)| a * (std::f64::consts::TAU * f * x + p).sin())
            .sum()
    }
}

/// The holding model with its random draws.
#[derive(Debug, Clone)]
pub(crate) struct Holding {
    config: HoldConfig,
    yaw_offset: f64,
    pitch_wander: SmoothNoise,
    /// Hand sway: forward, left, up (metres), yaw, pitch, roll (radians).
    hand: [SmoothNoise; 6],
    /// Physiological tremor, same axes (never gated).
    tremor: [SmoothNoise; 6],
    bob_phase: f64,
    yaw_phase: f64,
}

impl Holding {
    pub(crate) fn new(config: &HoldConfig, rng: &mut ChaCha8Rng) -> Self {
        let z: f64 = rng.sample(StandardNormal);
        let yaw_offset = config.yaw_offset_sd_deg.to_radians() * z;
        let wander_f = 1.0 / config.pitch_wander_m;
        let pitch_wander = SmoothNoise::new(1.0, 0.5 * wander_f, 2.0 * wander_f, rng);
        let [lo, hi] = config.hand_band_hz;
        let pos = config.hand_position_sd_m;
        let ang = config.hand_angle_sd_deg.to_radians();
        let hand = [pos, pos, pos, ang, ang, ang].map(|sd| SmoothNoise::new(sd, lo, hi, rng));
        let [tlo, thi] = config.tremor_band_hz;
        let (tpos, tang) = (
            config.tremor_position_sd_m,
            config.tremor_angle_sd_deg.to_radians(),
        );
        let tremor =
            [tpos, tpos, tpos, tang, tang, tang].map(|sd| SmoothNoise::new(sd, tlo, thi, rng));
        let bob_phase = std::f64::consts::TAU * rng.random::<f64>();
        let yaw_phase = std::f64::consts::TAU * rng.random::<f64>();
        Self {
            config: config.clone(),
            yaw_offset,
            pitch_wander,
            hand,
            tremor,
            bob_phase,
            yaw_phase,
        }
    }

    pub(crate) fn world_from_phone(
        &self,
        point: &PathPoint,
        gait: &GaitState,
        t: f64,
    ) -> Isometry3<f64> {
        let c = &self.config;
        let e = gait.envelope;
        let pi = std::f64::consts::PI;
        // Hand sway (full while walking, reduced while standing) plus tremor (always).
        let sway_gain = e + (1.0 - e) * c.standing_sway_fraction;
        let hand = |i: usize| sway_gain * self.hand[i].at(t) + self.tremor[i].at(t);
        let heading = point.heading;
        let forward = Vector2::new(heading.cos(), heading.sin());
        let left = Vector2::new(-heading.sin(), heading.cos());
        let xy = point.xy
            + forward * (c.forward_m + hand(0) + gait.impact_forward)
            + left * (c.lateral_m + gait.lateral + hand(1));
        let z = c.height_m + c.vertical_gain * gait.vertical + gait.impact_vertical + hand(2);

        let stride = pi * gait.phase;
        let yaw = heading
            + self.yaw_offset
            + e * c.yaw_sway_deg.to_radians() * (stride + self.yaw_phase).sin()
            + hand(3);
        let (lo, hi) = (c.pitch_min_deg.to_radians(), c.pitch_max_deg.to_radians());
        let wander = (2.0 / pi) * (PITCH_SPREAD * self.pitch_wander.at(gait.s)).atan();
        let pitch = 0.5 * (lo + hi)
            + 0.5 * (hi - lo) * wander
            + e * c.pitch_bob_deg.to_radians() * (2.0 * stride + self.bob_phase).sin()
            + hand(4);
        let roll = e * c.roll_sway_deg.to_radians() * stride.sin() + hand(5);
        let rotation = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw - 0.5 * pi)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), pitch)
            * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), roll);
        Isometry3::from_parts(Translation3::new(xy.x, xy.y, z), rotation)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn standing(s: f64) -> GaitState {
        GaitState {
            s,
            vertical: 0.0,
            lateral: 0.0,
            phase: -0.5,
            envelope: 0.0,
            impact_vertical: 0.0,
            impact_forward: 0.0,
        }
    }

    #[test]
    fn standing_phone_points_along_the_path_pitched_within_bounds() {
        let config = HoldConfig {
            yaw_offset_sd_deg: 0.0,
            standing_sway_fraction: 0.0,
            tremor_position_sd_m: 0.0,
            tremor_angle_sd_deg: 0.0,
            ..HoldConfig::default()
        };
        let holding = Holding::new(&config, &mut ChaCha8Rng::seed_from_u64(3));
        let heading = 0.7_f64;
        let point = PathPoint {
            xy: Vector2::new(2.0, -1.0),
            heading,
        };
        for s in [0.0, 10.0, 40.0, 100.0] {
            let pose = holding.world_from_phone(&point, &standing(s), 5.0);
            let y = pose.rotation * Vector3::y();
            let x = pose.rotation * Vector3::x();
            // +y: along the heading, pitched up within [20°, 40°]; +x horizontal, to the right.
            assert!((y.y.atan2(y.x) - heading).abs() < 1e-12);
            let pitch = y.z.atan2(y.x.hypot(y.y)).to_degrees();
            assert!((20.0..=40.0).contains(&pitch), "{pitch}");
            assert!(x.z.abs() < 1e-12);
            assert!((x.y.atan2(x.x) - (heading - std::f64::consts::FRAC_PI_2)).abs() < 1e-12);
            // Held 0.3 m ahead at 1.3 m.
            let p = pose.translation.vector;
            let ahead = Vector2::new(p.x, p.y) - point.xy;
            assert!((ahead - 0.3 * Vector2::new(heading.cos(), heading.sin())).norm() < 1e-12);
            assert!((p.z - 1.3).abs() < 1e-12);
        }
    }

    #[test]
    fn smooth_noise_has_the_requested_spread() {
        let noise = SmoothNoise::new(2.0, 0.2, 1.5, &mut ChaCha8Rng::seed_from_u64(9));
        let n = 200_000;
        let var = (0..n)
            .map(|i| noise.at(i as f64 * 0.01).powi(2))
            .sum::<f64>()
            / n as f64;
        assert!((var.sqrt() / 2.0 - 1.0).abs() < 0.1, "{}", var.sqrt());
    }

    #[test]
    fn invalid_holding_is_rejected() {
        let config = HoldConfig {
            pitch_min_deg: 50.0,
            pitch_max_deg: 40.0,
            ..HoldConfig::default()
        };
        assert!(config.validate().is_err());
    }
}
