//! Phone attitude from the gyroscope: initial roll/pitch from gravity, then quaternion
//! integration with the midpoint ("median") rule; vertical acceleration and heading from it.
//!
//! Frames: `body` is the phone (Android: x right, y up along the screen, z out of the screen);
//! `world` has z up (opposite to gravity) and an arbitrary yaw, chosen so that the walking
//! heading is 0 at the start. The state is `world_from_body`.
//!
//! Kinematics `q̇ = ½ q ⊗ (0, ω)` with ω the body rate (rad/s). The midpoint rule integrates
//! one sample interval as `q_{k+1} = q_k ⊗ Exp(½ (ω_k + ω_{k+1}) Δt)`, exact for a rate that
//! varies linearly in time about a fixed axis.
//!
//! Heading: with the phone held in front, screen up, the walking direction is the phone's +y
//! axis projected on the horizontal plane. That projection degenerates when the phone is
//! pitched up towards vertical (portrait, screen facing the walker), and it swings with the
//! pitch sway of walking. The heading used is instead the horizontal direction perpendicular
//! to the phone's x axis (its right edge): `forward = up × x_world`, i.e. `heading = yaw of
//! body x + 90°` (the ZYX yaw of the attitude, up to that constant). For a flat phone it is
//! exactly the +y projection; it does not change with pitch (rotation about body x) at all,
//! nor, for a flat phone, with roll; it degenerates only when the x axis is vertical (phone
//! held in landscape). Radians CCW from world +x.

use nalgebra::{UnitQuaternion, Vector3};

/// The attitude `world_from_body` that maps the measured specific force at rest (pointing up,
/// body frame) onto world +z, with the yaw chosen so that [`heading_of`] is 0.
/// A zero vector gives the identity.
pub fn initial_attitude(gravity_body: &Vector3<f64>) -> UnitQuaternion<f64> {
    let up = Vector3::z();
    let tilt = UnitQuaternion::rotation_between(gravity_body, &up).unwrap_or_else(|| {
        if gravity_body.dot(&up) < 0.0 {
            // Exactly upside down: any half turn about a horizontal axis.
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
        } else {
            UnitQuaternion::identity()
        }
    });
    let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -heading_of(&tilt));
    yaw * tilt
}

/// Walking heading of an attitude: the horizontal direction perpendicular to the phone's
/// x axis (see module docs), radians CCW from world +x, in (−π, π].
#[inline]
pub fn heading_of(world_from_body: &UnitQuaternion<f64>) -> f64 {
    // Body x in the world (first column of the rotation matrix); forward = up × x.
    let q = world_from_body.quaternion();
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    let right_x = 1.0 - 2.0 * (y * y + z * z);
    let right_y = 2.0 * (x * y + w * z);
    right_x.atan2(-right_y)
}

/// Acceleration projected on the world vertical (z up), m/s², including gravity.
#[inline]
pub fn vertical_of(world_from_body: &UnitQuaternion<f64>, acc: &[f64; 3]) -> f64 {
    // Third row of the rotation matrix of a unit quaternion (w, x, y, z).
    let q = world_from_body.quaternion();
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    2.0 * (x * z - w * y) * acc[0]
        + 2.0 * (y * z + w * x) * acc[1]
        + (1.0 - 2.0 * (x * x + y * y)) * acc[2]
}

/// Gyroscope integrator with the midpoint rule.
#[derive(Debug, Clone, Copy)]
pub struct Attitude {
    world_from_body: UnitQuaternion<f64>,
    last_t: f64,
    last_gyro: [f64; 3],
}

impl Attitude {
    /// Starts at `world_from_body` at time `t` with body rate `gyro` (rad/s).
    pub fn new(world_from_body: UnitQuaternion<f64>, t: f64, gyro: [f64; 3]) -> Self {
        Self {
            world_from_body,
            last_t: t,
            last_gyro: gyro,
        }
    }

    /// Advances to time `t` where the body rate is `gyro` (rad/s), integrating the midpoint
    /// rate over the interval.
    #[inline]
    pub fn update(&mut self, t: f64, gyro: [f64; 3]) {
        let half_dt = 0.5 * (t - self.last_t);
        let rotation = Vector3::new(
            (self.last_gyro[0] + gyro[0]) * half_dt,
            (self.last_gyro[1] + gyro[1]) * half_dt,
            (self.last_gyro[2] + gyro[2]) * half_dt,
        );
        self.world_from_body *= exp_small(&rotation);
        self.last_t = t;
        self.last_gyro = gyro;
    }

    /// The current attitude.
    #[inline]
    pub fn world_from_body(&self) -> &UnitQuaternion<f64> {
        &self.world_from_body
    }
}

/// Below this rotation angle per sample (rad), [`exp_small`] uses its Taylor series.
const SERIES_MAX_ANGLE: f64 = 0.05;

/// Quaternion exponential of a rotation vector (axis × angle, rad). For the small angles of one
/// IMU interval (< 0.05 rad, i.e. < 5 rad/s at 100 Hz) the 4th-order Taylor series of
/// cos(θ/2) and sin(θ/2)/θ is used (truncation error < 1e-10), avoiding trigonometry; the result
/// is renormalised, which also keeps the integrated quaternion on the unit sphere.
#[inline]
fn exp_small(rotation: &Vector3<f64>) -> UnitQuaternion<f64> {
    let theta2 = rotation.norm_squared();
    if theta2 < SERIES_MAX_ANGLE * SERIES_MAX_ANGLE {
        let w = 1.0 - theta2 / 8.0 + theta2 * theta2 / 384.0;
        let s = 0.5 - theta2 / 48.0 + theta2 * theta2 / 3840.0;
        UnitQuaternion::new_normalize(nalgebra::Quaternion::new(
            w,
            s * rotation.x,
            s * rotation.y,
            s * rotation.z,
        ))
    } else {
        UnitQuaternion::from_scaled_axis(*rotation)
    }
}

#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
#[cfg(test)]
mod tests {
    use super::*;

    const RATE: f64 = 100.0;

    fn integrate(rate_at: impl Fn(f64) -> [f64; 3], seconds: f64) -> UnitQuaternion<f64> {
        let mut att = Attitude::new(UnitQuaternion::identity(), 0.0, rate_at(0.0));
        let n = (seconds * RATE) as usize;
        for i in 1..=n {
            let t = i as f64 / RATE;
            att.update(t, rate_at(t));
        }
        *att.world_from_body()
    }

    #[test]
    fn constant_rate_matches_analytic_rotation() {
        let w = [0.3, -0.5, 1.2];
        let q = integrate(|_| w, 10.0);
        let expected = UnitQuaternion::from_scaled_axis(Vector3::from(w) * 10.0);
        assert!(q.angle_to(&expected) < 1e-9, "{}", q.angle_to(&expected));
    }

    #[test]
    fn fast_constant_rate_uses_exact_exponential() {
        let w = [0.0, 0.0, 8.0]; // 0.08 rad per sample: above the series range
        let q = integrate(|_| w, 2.0);
        let expected = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 16.0);
        assert!(q.angle_to(&expected) < 1e-9);
    }

    #[test]
    fn midpoint_rule_is_exact_for_linear_rate_about_fixed_axis() {
        // ω(t) = 0.2 t about z: angle = 0.1 t².
        let q = integrate(|t| [0.0, 0.0, 0.2 * t], 5.0);
        let expected = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.1 * 25.0);
        assert!(q.angle_to(&expected) < 1e-9);
    }

    #[test]
    fn initial_attitude_levels_gravity_and_zeroes_heading() {
        // Phone pitched up by 30° about its x axis, rolled a little.
        let tilt = UnitQuaternion::from_euler_angles(0.1, 0.0, 0.0)
            * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 30f64.to_radians());
        let g_body = tilt.inverse() * Vector3::new(0.0, 0.0, 9.81);
        let q = initial_attitude(&g_body);
        let up = q * g_body.normalize();
        assert!((up - Vector3::z()).norm() < 1e-12);
        assert!(heading_of(&q).abs() < 1e-12);
        assert!((vertical_of(&q, &[g_body.x, g_body.y, g_body.z]) - 9.81).abs() < 1e-12);
    }

    #[test]
    fn heading_follows_yaw_and_is_robust_to_pitch() {
        // World from body = yaw ψ after pitching the top edge up by θ (about body x). With
        // q = identity the phone's +y points along world +y (heading π/2).
        for pitch_deg in [-30.0, 0.0, 45.0, 89.0, 90.0, 120.0] {
            for psi in [-2.0, 0.0, 0.7] {
                let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), psi)
                    * UnitQuaternion::from_axis_angle(
                        &Vector3::x_axis(),
                        f64::to_radians(pitch_deg),
                    );
                let expected = psi + std::f64::consts::FRAC_PI_2;
                let d = heading_of(&q) - expected;
                let err = d.sin().hypot(1.0 - d.cos());
                assert!(
                    err < 1e-9,
                    "pitch {pitch_deg}, psi {psi}: {}",
                    heading_of(&q)
                );
            }
        }
    }

    #[test]
    fn heading_of_a_flat_phone_ignores_roll() {
        // Roll (about body y, the walking direction of a flat phone) does not turn the heading.
        for roll_deg in [-20.0, 5.0, 30.0] {
            let q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.4)
                * UnitQuaternion::from_axis_angle(&Vector3::y_axis(), f64::to_radians(roll_deg));
            let d = heading_of(&q) - (0.4 + std::f64::consts::FRAC_PI_2);
            assert!(d.sin().hypot(1.0 - d.cos()) < 1e-9, "roll {roll_deg}");
        }
    }

    #[test]
    fn upside_down_gravity_gives_a_level_attitude() {
        let q = initial_attitude(&Vector3::new(0.0, 0.0, -9.81));
        assert!(((q * Vector3::new(0.0, 0.0, -1.0)) - Vector3::z()).norm() < 1e-12);
    }
}
