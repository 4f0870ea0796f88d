//! The walked path: the route's polyline with its corners rounded, by arc length.
//!
//! # Path
//! The walker follows the route's polyline with its corners rounded: around a corner of angle
//! Δ the heading changes as `ψ_in + Δ · smootherstep(u / ℓ)` over an arc length `ℓ = |Δ| ·
//! turn_radius_m` (curvature is continuous, peaking at 1.875/turn_radius_m), symmetric about the
//! corner's bisector, so the turn leaves and rejoins the two legs at the same set-back from the
//! corner (about 4 steps for a 90° turn at the default 1.5 m). Turns sharper than 170° are rejected,
//! and so are turns whose set-backs do not fit on their legs. The walked path is therefore a
//! little shorter than the polyline; step lengths add up to the walked path's length
//! ([`super::walk::Walk::path_length`]).

use nalgebra::Vector2;

use reloc_pdr_core::{Error, Result};

use super::config::Route;
use super::curves::smootherstep;

/// Sharpest accepted turn, radians (170°).
const MAX_TURN_RAD: f64 = 170.0 * std::f64::consts::PI / 180.0;
/// Turns below this angle are treated as straight, radians.
const MIN_TURN_RAD: f64 = 1e-6;
/// Gauss-Legendre panels for the position along a turn.
const TURN_PANELS: usize = 8;
/// 5-point Gauss-Legendre nodes and weights on [-1, 1].
const GL_NODES: [f64; 5] = [
    0.0,
    -0.538_469_310_105_683_1,
    0.538_469_310_105_683_1,
    -0.906_179_845_938_664,
    0.906_179_845_938_664,
];
const GL_WEIGHTS: [f64; 5] = [
    0.568_888_888_888_888_9,
    0.478_628_670_499_366_5,
    0.478_628_670_499_366_5,
    0.236_926_885_056_189_1,
    0.236_926_885_056_189_1,
];

/// A point of the walked path.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct PathPoint {
    pub(crate) xy: Vector2<f64>,
    /// Heading of travel, radians CCW from +x (continuous, not wrapped).
    pub(crate) heading: f64,
}

/// One piece of the walked path.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Piece {
    Line {
        start: Vector2<f64>,
        heading: f64,
        length: f64,
    },
    Turn {
        start: Vector2<f64>,
        heading_in: f64,
        delta: f64,
        length: f64,
    },
}

impl Piece {
    fn length(&self) -> f64 {
        match *self {
            Piece::Line { length, .. } | Piece::Turn { length, .. } => length,
        }
    }

    fn point(&self, u: f64) -> PathPoint {
        match *self {
            Piece::Line { start, heading, .. } => PathPoint {
                xy: start + u * Vector2::new(heading.cos(), heading.sin()),
                heading,
            },
            Piece::Turn {
                start,
                heading_in,
                delta,
                length,
            } => {
                let heading_at = |v: f64| heading_in + delta * smootherstep(v / length);
                PathPoint {
                    xy: start + integrate_heading(&heading_at, u),
                    heading: heading_at(u),
                }
            }
        }
    }
}

/// ∫₀ᵘ (cos ψ(v), sin ψ(v)) dv by composite Gauss-Legendre (smooth in u).
fn integrate_heading(heading_at: &dyn Fn(f64) -> f64, u: f64) -> Vector2<f64> {
    let panel = u / TURN_PANELS as f64;
    let mut sum = Vector2::zeros();
    for p in 0..TURN_PANELS {
        let centre = (p as f64 + 0.5) * panel;
        for (x, w) in GL_NODES.iter().zip(GL_WEIGHTS) {
            let psi = heading_at(centre + 0.5 * panel * x);
            sum += w * Vector2::new(psi.cos(), psi.sin());
        }
    }
    sum * 0.5 * panel
}

/// The walked path: the route's polyline with rounded corners, by arc length.
#[derive(Debug, Clone)]
pub(crate) struct WalkPath {
    pieces: Vec<Piece>,
    starts: Vec<f64>,
    pub(crate) length: f64,
    /// Arc length of each waypoint's point on the path (a corner's: the middle of its turn).
    pub(crate) waypoint_s: Vec<f64>,
}

impl WalkPath {
    pub(crate) fn new(route: &Route, turn_radius_m: f64) -> Result<Self> {
        let pts: Vec<Vector2<f64>> = route
            .waypoints
            .iter()
            .map(|w| Vector2::new(w.x, w.y))
            .collect();
        let m = pts.len() - 1;
        let mut headings = Vec::with_capacity(m);
        for i in 0..m {
            let d = pts[i + 1] - pts[i];
            let raw = d.y.atan2(d.x);
            let h = match headings.last() {
                Some(&prev) => prev + wrap_angle(raw - prev),
                None => raw,
            };
            headings.push(h);
        }
        // Turn angle and set-back of every waypoint (0 at the ends).
        let mut turns = vec![(0.0, 0.0, 0.0); m + 1];
        for i in 1..m {
            let delta = headings[i] - headings[i - 1];
            if delta.abs() > MAX_TURN_RAD {
                return Err(Error::Config(format!(
                    "route waypoint {i}: turn of {:.0}° is sharper than the {:.0}° the walk model \
                     supports",
                    delta.to_degrees(),
                    MAX_TURN_RAD.to_degrees()
                )));
            }
            if delta.abs() >= MIN_TURN_RAD {
                let length = delta.abs() * turn_radius_m;
                let heading_at = |v: f64| delta * smootherstep(v / length);
                let setback = integrate_heading(&heading_at, length).x / (1.0 + delta.cos());
                turns[i] = (delta, length, setback);
            }
        }
        let mut pieces = Vec::new();
        let mut waypoint_s = vec![0.0; m + 1];
        let mut s = 0.0;
        for i in 0..m {
            let seg = pts[i + 1] - pts[i];
            let seg_len = seg.norm();
            let dir = seg / seg_len;
            let line = seg_len - turns[i].2 - turns[i + 1].2;
            if line < -1e-9 {
                return Err(Error::Config(format!(
                    "route segment {i} ({seg_len:.2} m) is too short for the turns at its ends \
                     (turn_radius_m too large)"
                )));
            }
            if line > 0.0 {
                pieces.push(Piece::Line {
                    start: pts[i] + dir * turns[i].2,
                    heading: headings[i],
                    length: line,
                });
                s += line;
            }
            let (delta, length, setback) = turns[i + 1];
            if length > 0.0 {
                pieces.push(Piece::Turn {
                    start: pts[i + 1] - dir * setback,
                    heading_in: headings[i],
                    delta,
                    length,
                });
                waypoint_s[i + 1] = s + 0.5 * length;
                s += length;
            } else {
                waypoint_s[i + 1] = s;
            }
        }
        let mut starts = Vec::with_capacity(pieces.len());
        let mut acc = 0.0;
        for p in &pieces {
            starts.push(acc);
            acc += p.length();
        }
        Ok(Self {
            pieces,
            starts,
            length: s,
            waypoint_s,
        })
    }

    fn piece_at(&self, s: f64) -> (usize, f64) {
        let i = self.starts.partition_point(|&a| a <= s).saturating_sub(1);
        (i, (s - self.starts[i]).clamp(0.0, self.pieces[i].length()))
    }

    pub(crate) fn point(&self, s: f64) -> PathPoint {
        let (i, u) = self.piece_at(s);
        self.pieces[i].point(u)
    }

    pub(crate) fn on_turn(&self, s: f64) -> bool {
        let (i, _) = self.piece_at(s);
        matches!(self.pieces[i], Piece::Turn { .. })
    }
}

/// Wraps an angle to (−π, π].
fn wrap_angle(a: f64) -> f64 {
    let tau = std::f64::consts::TAU;
    let w = a - tau * (a / tau).round();
    if w <= -std::f64::consts::PI {
        w + tau
    } else {
        w
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::super::world::Waypoint;
    use super::*;

    fn route(points: &[(f64, f64)]) -> Route {
        Route {
            waypoints: points
                .iter()
                .map(|&(x, y)| Waypoint { x, y, stop_s: 0.0 })
                .collect(),
        }
    }

    #[test]
    fn rounded_corner_is_symmetric_and_joins_both_legs() {
        let path = WalkPath::new(&route(&[(0.0, 0.0), (10.0, 0.0), (10.0, 10.0)]), 1.2).unwrap();
        // Line, turn, line.
        assert_eq!(path.pieces.len(), 3);
        let (_, turn_len, setback) = match path.pieces[1] {
            Piece::Turn { delta, length, .. } => (delta, length, 10.0 - path.pieces[0].length()),
            _ => panic!("expected a turn"),
        };
        let end_of_turn = path.pieces[1].point(turn_len);
        assert!((end_of_turn.xy - Vector2::new(10.0, setback)).norm() < 1e-9);
        assert!((end_of_turn.heading - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let end = path.point(path.length);
        assert!((end.xy - Vector2::new(10.0, 10.0)).norm() < 1e-9);
        // The walked path is shorter than the polyline by less than the two set-backs.
        assert!(path.length < 20.0 && path.length > 20.0 - 2.0 * setback);
        // The middle of the turn is on the bisector.
        let mid = path.point(path.waypoint_s[1]);
        assert!(((10.0 - mid.xy.x) - mid.xy.y).abs() < 1e-9);
    }

    #[test]
    fn too_tight_turns_and_u_turns_are_rejected() {
        assert!(WalkPath::new(&route(&[(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)]), 1.2).is_err());
        assert!(WalkPath::new(&route(&[(0.0, 0.0), (10.0, 0.0), (0.0, 0.01)]), 1.2).is_err());
    }

    #[test]
    fn wrap_angle_is_in_range() {
        for a in [-7.0, -3.2, 0.0, 3.2, 7.0, std::f64::consts::PI] {
            let w = wrap_angle(a);
            assert!(w > -std::f64::consts::PI && w <= std::f64::consts::PI);
            assert!(((a - w) / std::f64::consts::TAU).fract().abs() < 1e-12);
        }
    }
}
