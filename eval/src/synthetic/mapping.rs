//! The mapping capture: a smooth camera path along the route, as a mapper walking with a
//! phone held upright would record on video; one frame every `spacing_m` (as if downsampled
//! from 30 Hz video).
//!
//! Path: the route polyline with each corner replaced by a circular arc of radius
//! [`MAPPING_TURN_RADIUS_M`] (less where the legs are short), walked at `speed_mps` but slowed
//! on the arcs to turn at most [`MAX_YAW_RATE_RAD_S`]; the
//! camera looks along the path tangent, `tilt_deg` below the horizon, at `height_m`.
//! Stops are not part of the mapping capture. Frames
//! are key frames: a new one after `spacing_m` of travel or [`MAX_YAW_STEP_DEG`] of turning.

use nalgebra::{Isometry3, Point3, Vector2};

use super::camera::world_from_cam_looking;
use super::world::{MappingSpec, Route};

/// Radius of the rounded corners of the mapping path, metres.
pub const MAPPING_TURN_RADIUS_M: f64 = 0.8;
/// Largest turning rate of the mapping camera, rad/s (the mapper slows down on turns).
pub const MAX_YAW_RATE_RAD_S: f64 = 0.6;
/// Largest heading change between two mapping frames, degrees.
pub const MAX_YAW_STEP_DEG: f64 = 15.0;
/// Arc-length resolution of the frame selection, metres.
const FRAME_SEARCH_STEP_M: f64 = 0.01;
/// Largest fraction of a leg a corner's rounding may take.
const MAX_LEG_FRACTION: f64 = 0.45;

#[derive(Debug, Clone, Copy)]
enum Piece {
    Line {
        a: Vector2<f64>,
        dir: Vector2<f64>,
        len: f64,
    },
    Arc {
        center: Vector2<f64>,
        radius: f64,
        start: f64,
        sweep: f64,
    },
}

impl Piece {
    fn len(&self) -> f64 {
        match *self {
            Piece::Line { len, .. } => len,
            Piece::Arc { radius, sweep, .. } => radius * sweep.abs(),
        }
    }

    /// Position and heading at arc length `s` within the piece.
    fn at(&self, s: f64) -> (Vector2<f64>, f64) {
        match *self {
            Piece::Line { a, dir, .. } => (a + dir * s, dir.y.atan2(dir.x)),
            Piece::Arc {
                center,
                radius,
                start,
                sweep,
            } => {
                let ang = start + sweep.signum() * s / radius;
                let p = center + Vector2::new(ang.cos(), ang.sin()) * radius;
                (p, ang + sweep.signum() * std::f64::consts::FRAC_PI_2)
            }
        }
    }
}

/// The mapping camera path.
#[derive(Debug, Clone)]
pub struct MappingPath {
    pieces: Vec<Piece>,
    length: f64,
    spec: MappingSpec,
}

/// One mapping frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MappingFrame {
    /// Time, seconds from the start of the capture.
    pub t: f64,
    /// Camera pose.
    pub world_from_cam: Isometry3<f64>,
}

impl MappingPath {
    /// Builds the path of `route` (corners rounded).
    pub fn new(route: &Route, spec: &MappingSpec) -> Self {
        let pts: Vec<Vector2<f64>> = route
            .waypoints
            .iter()
            .map(|w| Vector2::new(w.x, w.y))
            .collect();
        let mut pieces = Vec::new();
        let mut cursor = pts[0];
        for i in 1..pts.len() {
            let (a, b) = (pts[i - 1], pts[i]);
            let d_in = (b - a).normalize();
            let Some(&c) = pts.get(i + 1) else {
                pieces.push(line(cursor, b));
                break;
            };
            let d_out = (c - b).normalize();
            let turn = d_in.perp(&d_out).atan2(d_in.dot(&d_out));
            if turn.abs() < 1e-6 {
                continue;
            }
            let max_setback = MAX_LEG_FRACTION * (b - a).norm().min((c - b).norm());
            let radius = MAPPING_TURN_RADIUS_M.min(max_setback / (turn.abs() / 2.0).tan());
            let setback = radius * (turn.abs() / 2.0).tan();
            let (p_in, p_out) = (b - d_in * setback, b + d_out * setback);
            pieces.push(line(cursor, p_in));
            let normal = Vector2::new(-d_in.y, d_in.x) * turn.signum();
            let center = p_in + normal * radius;
            let start = (p_in - center).y.atan2((p_in - center).x);
            pieces.push(Piece::Arc {
                center,
                radius,
                start,
                sweep: turn,
            });
            cursor = p_out;
        }
        pieces.retain(|p| p.len() > 1e-9);
        let length = pieces.iter().map(Piece::len).sum();
        Self {
            pieces,
            length,
            spec: spec.clone(),
        }
    }

    /// Path length, metres.
    pub fn length(&self) -> f64 {
        self.length
    }

    /// Mapper speed on a piece: the walking speed, slowed on turns so that the camera turns at
    /// most [`MAX_YAW_RATE_RAD_S`].
    fn speed_on(&self, p: &Piece) -> f64 {
        match *p {
            Piece::Line { .. } => self.spec.speed_mps,
            Piece::Arc { radius, .. } => self.spec.speed_mps.min(MAX_YAW_RATE_RAD_S * radius),
        }
    }

    /// Arc length reached at time `t` (clamped to the capture).
    fn arc_at_time(&self, t: f64) -> f64 {
        let (mut s, mut rest) = (0.0, t.max(0.0));
        for p in &self.pieces {
            let v = self.speed_on(p);
            let duration = p.len() / v;
            if rest <= duration {
                return s + rest * v;
            }
            rest -= duration;
            s += p.len();
        }
        self.length
    }

    /// Time at which arc length `s` is reached.
    fn time_at_arc(&self, s: f64) -> f64 {
        let (mut t, mut rest) = (0.0, s.clamp(0.0, self.length));
        for p in &self.pieces {
            let v = self.speed_on(p);
            if rest <= p.len() {
                return t + rest / v;
            }
            rest -= p.len();
            t += p.len() / v;
        }
        t
    }

    /// Camera pose at arc length `s`.
    fn pose_at_arc(&self, s: f64) -> Isometry3<f64> {
        let mut s = s.clamp(0.0, self.length);
        let mut last = (Vector2::zeros(), 0.0);
        for p in &self.pieces {
            if s <= p.len() {
                last = p.at(s);
                break;
            }
            s -= p.len();
            last = p.at(p.len());
        }
        let (xy, yaw) = last;
        world_from_cam_looking(
            Point3::new(xy.x, xy.y, self.spec.height_m),
            yaw,
            self.spec.tilt_deg.to_radians(),
        )
    }

    /// Camera pose at time `t` (clamped to the capture).
    pub fn world_from_cam_at(&self, t: f64) -> Isometry3<f64> {
        self.pose_at_arc(self.arc_at_time(t))
    }

    /// Heading (rad) at arc length `s`.
    fn yaw_at(&self, s: f64) -> f64 {
        let r = self.pose_at_arc(s).rotation * nalgebra::Vector3::z();
        r.y.atan2(r.x)
    }

    /// The frames: a new frame once the camera has moved `spacing_m` or turned
    /// [`MAX_YAW_STEP_DEG`] since the last one (key-frame selection of a video).
    pub fn frames(&self) -> Vec<MappingFrame> {
        let frame = |s: f64| MappingFrame {
            t: self.time_at_arc(s),
            world_from_cam: self.pose_at_arc(s),
        };
        let mut out = vec![frame(0.0)];
        let (mut last_s, mut last_yaw) = (0.0, self.yaw_at(0.0));
        let mut s = 0.0;
        while s < self.length {
            s = (s + FRAME_SEARCH_STEP_M).min(self.length);
            let yaw = self.yaw_at(s);
            let turned = (yaw - last_yaw + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            if s - last_s >= self.spec.spacing_m - 1e-9
                || turned.abs() >= MAX_YAW_STEP_DEG.to_radians()
            {
                out.push(frame(s));
                (last_s, last_yaw) = (s, yaw);
            }
        }
        out
    }
}

fn line(a: Vector2<f64>, b: Vector2<f64>) -> Piece {
    let len = (b - a).norm();
    let dir = if len > 0.0 {
        (b - a) / len
    } else {
        Vector2::x()
    };
    Piece::Line { a, dir, len }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::world::Waypoint;
    use nalgebra::Vector3;

    fn spec() -> MappingSpec {
        MappingSpec {
            spacing_m: 0.5,
            height_m: 1.4,
            speed_mps: 1.0,
            tilt_deg: 0.0,
            pose_noise_m: 0.0,
            pose_noise_deg: 0.0,
            points_per_image: 10,
            pose_drift_m: 0.0,
            pose_drift_deg: 0.0,
            focal_error: [0.0, 0.0],
            principal_point_error_px: 0.0,
        }
    }

    #[test]
    fn rounded_square_is_continuous_and_shorter() {
        let w = |x, y| Waypoint { x, y, stop_s: 0.0 };
        let route = Route {
            waypoints: vec![w(0.0, 0.0), w(10.0, 0.0), w(10.0, 10.0), w(0.0, 10.0)],
        };
        let path = MappingPath::new(&route, &spec());
        let r = MAPPING_TURN_RADIUS_M;
        let expect = 30.0 - 4.0 * r + std::f64::consts::PI * r;
        assert!((path.length() - expect).abs() < 1e-9, "{}", path.length());
        let frames = path.frames();
        for f in frames.windows(2) {
            let d = (f[1].world_from_cam.translation.vector
                - f[0].world_from_cam.translation.vector)
                .norm();
            let (a, b) = (f[0].world_from_cam.rotation, f[1].world_from_cam.rotation);
            let turn = a.angle_to(&b).to_degrees();
            assert!(d <= 0.5 + 1e-6, "step {d}");
            assert!(turn <= MAX_YAW_STEP_DEG + 0.5, "turn {turn}");
            assert!(
                d > 0.45 || turn > MAX_YAW_STEP_DEG - 0.5 || f[1].t == frames[frames.len() - 1].t,
                "step {d}, turn {turn}"
            );
        }
        // Halfway up the second leg the camera looks along +y.
        let s_mid = 10.0 - r + std::f64::consts::FRAC_PI_2 * r + 5.0 - r;
        let mid = path.pose_at_arc(s_mid);
        // Time runs slower on the arc: 0.6 rad/s at 0.8 m radius is 0.48 m/s.
        let t_mid = path.time_at_arc(s_mid);
        let expect_t = (s_mid - std::f64::consts::FRAC_PI_2 * r) / 1.0
            + std::f64::consts::FRAC_PI_2 * r / (MAX_YAW_RATE_RAD_S * r);
        assert!((t_mid - expect_t).abs() < 1e-9, "{t_mid} vs {expect_t}");
        assert!((path.arc_at_time(t_mid) - s_mid).abs() < 1e-9);
        let fwd = mid.rotation * Vector3::z();
        assert!((fwd - Vector3::y()).norm() < 1e-9, "{fwd}");
        assert!((mid.translation.vector - Vector3::new(10.0, 5.0, 1.4)).norm() < 1e-9);
    }
}
