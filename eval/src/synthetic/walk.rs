//! The synthetic pedestrian walk: a route (2-D polyline with stops) walked by the gait model of
//! [`super::gait`] with a phone held in front, giving the phone's ground-truth pose at 100 Hz,
//! the true steps and the phone's IMU ([`super::imu_model`]).
//!
//! # Path
//! The walker follows the route's polyline with its corners rounded: around a corner of angle
//! Δ the heading changes as `ψ_in + Δ · smootherstep(u / ℓ)` over an arc length `ℓ = |Δ| ·
//! turn_radius_m` (curvature is continuous, peaking at 1.875/turn_radius_m), symmetric about the
//! corner's bisector, so the turn leaves and rejoins the two legs at the same set-back from the
//! corner (3 steps for a 90° turn at the default 1.2 m). Turns sharper than 170° are rejected,
//! and so are turns whose set-backs do not fit on their legs. The walked path is therefore a
//! little shorter than the polyline; step lengths add up to the walked path's length
//! ([`Walk::path_length`]).
//!
//! # Timeline
//! Still for `initial_still_s` (plus the first waypoint's `stop_s`; at least 2 s, for attitude
//! initialisation), then walking bouts separated by the stops of waypoints with `stop_s > 0`
//! (a stop at a corner happens at the middle of its turn), then still for `final_still_s` plus the
//! last waypoint's `stop_s`. The phone is exactly still while the walker stands.
//!
//! # Phone frame and holding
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
//! gated by the walking envelope like every other oscillation.

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector2, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use reloc_pdr_core::imu::ImuSample;
use reloc_pdr_core::{Error, Result};

use super::gait::{smootherstep, BoutRequest, CadenceProcess, Gait, GaitConfig, GaitState};
use super::imu_model::{synthesize_imu, ImuErrorConfig};

pub use super::world::{Route, Waypoint};

/// Shortest initial still period (attitude initialisation needs it), seconds.
pub const MIN_INITIAL_STILL_S: f64 = 2.0;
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
/// Sinusoids per band-limited noise process.
const NOISE_COMPONENTS: usize = 8;
/// Shapes the pitch wander: θ = mid + half-range · (2/π) · atan(PITCH_SPREAD · p), p ~ N(0, 1).
const PITCH_SPREAD: f64 = 1.5;
/// Offset between the walk's and the IMU errors' random streams (seeded independently, so that
/// switching the IMU errors off leaves the walk unchanged).
const IMU_SEED_OFFSET: u64 = 0x9E37_79B9_7F4A_7C15;

/// How the phone is held (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HoldConfig {
    /// Phone height above the floor while standing, metres.
    pub height_m: f64,
    /// Phone ahead of the body axis, metres.
    pub forward_m: f64,
    /// Phone left (+) or right (−) of the body axis, metres.
    pub lateral_m: f64,
    /// Fraction of the COM's vertical motion that reaches the phone.
    pub vertical_gain: f64,
    /// Lowest pitch of the phone's +y axis above the horizontal, degrees.
    pub pitch_min_deg: f64,
    /// Highest pitch, degrees.
    pub pitch_max_deg: f64,
    /// Typical distance over which the pitch wanders between its bounds, metres.
    pub pitch_wander_m: f64,
    /// Pitch bob once per step, amplitude, degrees.
    pub pitch_bob_deg: f64,
    /// Roll sway once per stride, amplitude, degrees.
    pub roll_sway_deg: f64,
    /// Yaw sway (trunk rotation) once per stride, amplitude, degrees.
    pub yaw_sway_deg: f64,
    /// Constant yaw of the phone relative to the direction of travel, standard deviation, degrees.
    pub yaw_offset_sd_deg: f64,
    /// Hand sway of the position, standard deviation per axis, metres.
    pub hand_position_sd_m: f64,
    /// Hand sway of yaw, pitch and roll, standard deviation, degrees.
    pub hand_angle_sd_deg: f64,
    /// Frequency band of the hand sway, Hz.
    pub hand_band_hz: [f64; 2],
}

impl Default for HoldConfig {
    /// Reading the screen while walking: phone at 1.3 m, 0.3 m ahead, pitched 20-40°.
    fn default() -> Self {
        Self {
            height_m: 1.3,
            forward_m: 0.3,
            lateral_m: 0.0,
            vertical_gain: 0.85,
            pitch_min_deg: 20.0,
            pitch_max_deg: 40.0,
            pitch_wander_m: 30.0,
            pitch_bob_deg: 1.0,
            roll_sway_deg: 1.5,
            yaw_sway_deg: 2.0,
            yaw_offset_sd_deg: 3.0,
            hand_position_sd_m: 0.01,
            hand_angle_sd_deg: 1.0,
            hand_band_hz: [0.2, 1.5],
        }
    }
}

impl HoldConfig {
    /// Checks ranges.
    pub fn validate(&self) -> Result<()> {
        let non_negative = [
            ("hold.height_m", self.height_m),
            ("hold.vertical_gain", self.vertical_gain),
            ("hold.pitch_bob_deg", self.pitch_bob_deg),
            ("hold.roll_sway_deg", self.roll_sway_deg),
            ("hold.yaw_sway_deg", self.yaw_sway_deg),
            ("hold.yaw_offset_sd_deg", self.yaw_offset_sd_deg),
            ("hold.hand_position_sd_m", self.hand_position_sd_m),
            ("hold.hand_angle_sd_deg", self.hand_angle_sd_deg),
            ("hold.hand_band_hz[0]", self.hand_band_hz[0]),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::Config(format!("{name} must be >= 0, got {v}")));
            }
        }
        for (name, v) in [
            ("hold.forward_m", self.forward_m),
            ("hold.lateral_m", self.lateral_m),
        ] {
            if !v.is_finite() {
                return Err(Error::Config(format!("{name} must be finite, got {v}")));
            }
        }
        if !(-90.0 < self.pitch_min_deg
            && self.pitch_min_deg <= self.pitch_max_deg
            && self.pitch_max_deg <= 90.0)
        {
            return Err(Error::Config(format!(
                "hold: need -90 < pitch_min_deg <= pitch_max_deg <= 90, got {} {}",
                self.pitch_min_deg, self.pitch_max_deg
            )));
        }
        if !(self.pitch_wander_m.is_finite() && self.pitch_wander_m > 0.0) {
            return Err(Error::Config("hold.pitch_wander_m must be > 0".into()));
        }
        if !(self.hand_band_hz[1].is_finite() && self.hand_band_hz[1] >= self.hand_band_hz[0]) {
            return Err(Error::Config(
                "hold.hand_band_hz must be [low, high] with low <= high".into(),
            ));
        }
        Ok(())
    }
}

/// Everything that shapes a synthetic walk.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WalkConfig {
    /// Output rate of poses and IMU samples, Hz.
    pub rate_hz: f64,
    /// Still period at the start (attitude initialisation), seconds, >= 2.
    pub initial_still_s: f64,
    /// Still period at the end, seconds.
    pub final_still_s: f64,
    /// Mean radius of the rounded corners, metres.
    pub turn_radius_m: f64,
    /// Gait model.
    pub gait: GaitConfig,
    /// How the phone is held.
    pub hold: HoldConfig,
    /// IMU errors.
    pub imu: ImuErrorConfig,
}

impl Default for WalkConfig {
    /// 100 Hz, 3 s still at the start and 2 s at the end, 1.2 m turns, default gait, holding and
    /// phone-grade IMU.
    fn default() -> Self {
        Self {
            rate_hz: 100.0,
            initial_still_s: 3.0,
            final_still_s: 2.0,
            turn_radius_m: 1.5,
            gait: GaitConfig::default(),
            hold: HoldConfig::default(),
            imu: ImuErrorConfig::default(),
        }
    }
}

impl WalkConfig {
    /// Checks every section.
    pub fn validate(&self) -> Result<()> {
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0) {
            return Err(Error::Config(format!(
                "rate_hz must be > 0, got {}",
                self.rate_hz
            )));
        }
        if !(self.initial_still_s.is_finite() && self.initial_still_s >= MIN_INITIAL_STILL_S) {
            return Err(Error::Config(format!(
                "initial_still_s must be >= {MIN_INITIAL_STILL_S} s (attitude initialisation), \
                 got {}",
                self.initial_still_s
            )));
        }
        if !(self.final_still_s.is_finite() && self.final_still_s >= 0.0) {
            return Err(Error::Config("final_still_s must be >= 0".into()));
        }
        if !(self.turn_radius_m.is_finite() && self.turn_radius_m > 0.0) {
            return Err(Error::Config("turn_radius_m must be > 0".into()));
        }
        self.gait.validate()?;
        self.hold.validate()?;
        self.imu.validate()
    }
}

/// The phone's ground-truth pose at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimedPose {
    /// Time, seconds.
    pub t: f64,
    /// Phone (Android device frame) to world (z up), metres.
    pub world_from_phone: Isometry3<f64>,
}

/// One true step: the heel strike that ends it and the path length it covered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrueStep {
    /// Heel-strike time, seconds.
    pub t: f64,
    /// Distance along the walked path since the previous heel strike (or since the walker
    /// started from standing), metres.
    pub length: f64,
}

/// When the walker passed a route waypoint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WaypointPass {
    /// Index of the waypoint in the route.
    pub index: usize,
    /// Time, seconds: departure for the first waypoint, arrival for a stop or the last one,
    /// the middle of the turn for a corner walked through.
    pub t: f64,
    /// The phone's horizontal position at `t` (the ground truth's, not the waypoint's; at a
    /// rounded corner it is about 0.5 m inside the corner), metres.
    pub phone_xy: [f64; 2],
    /// The waypoint's point on the walked path (the walker's body axis) at `t`, metres.
    pub path_xy: [f64; 2],
}

/// A simulated walk.
#[derive(Debug, Clone)]
pub struct Walk {
    /// Phone pose at `rate_hz`, from t = 0 to the end of the final still period.
    pub poses: Vec<TimedPose>,
    /// True steps in time order.
    pub steps: Vec<TrueStep>,
    /// IMU samples (jittered times near the pose times, strictly increasing).
    pub imu: Vec<ImuSample>,
    /// Passes of every waypoint, in route order.
    pub waypoint_passes: Vec<WaypointPass>,
    /// Length of the walked (corner-rounded) path, metres; the step lengths add up to it.
    pub path_length: f64,
    /// Total duration, seconds.
    pub duration_s: f64,
    /// Periods in which the walker stands still, `(start, end)` seconds.
    pub still_periods: Vec<(f64, f64)>,
    model: PhoneTrajectory,
}

impl Walk {
    /// The phone's ground-truth pose at any time (e.g. a photo's), from the same smooth model
    /// as `poses` and `imu`.
    pub fn world_from_phone_at(&self, t: f64) -> Isometry3<f64> {
        self.model.world_from_phone(t)
    }
}

/// Simulates a walk of `route` (deterministic for a given `seed`).
pub fn simulate_walk(config: &WalkConfig, route: &Route, seed: u64) -> Result<Walk> {
    config.validate()?;
    route.validate().map_err(Error::Config)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let path = WalkPath::new(route, config.turn_radius_m)?;
    let holding = Holding::new(&config.hold, &mut rng);
    let mut gait = Gait::new(&config.gait);
    let mut cadence = CadenceProcess::new(&config.gait, &mut rng);

    let waypoints = &route.waypoints;
    let last = waypoints.len() - 1;
    let mut t = config.initial_still_s + waypoints[0].stop_s;
    let mut still_periods = vec![(0.0, t)];
    let mut steps = Vec::new();
    let mut passes = vec![(0usize, t)];
    let mut bout_start = (0usize, t);
    let on_turn = |s: f64| path.on_turn(s);
    for (i, w) in waypoints.iter().enumerate().skip(1) {
        if i != last && w.stop_s <= 0.0 {
            continue;
        }
        let request = BoutRequest {
            t_start: bout_start.1,
            s_range: (path.waypoint_s[bout_start.0], path.waypoint_s[i]),
            on_turn: &on_turn,
        };
        let (bout_steps, t_end) = gait.add_bout(&config.gait, &request, &mut cadence, &mut rng)?;
        let arrival = bout_steps.last().map_or(t_end, |s| s.t);
        // Waypoints walked through within this bout.
        for j in bout_start.0 + 1..i {
            let tj = time_at_arc(&gait, path.waypoint_s[j], bout_start.1, arrival);
            passes.push((j, tj));
        }
        passes.push((i, arrival));
        steps.extend(bout_steps.iter().map(|s| TrueStep {
            t: s.t,
            length: s.length,
        }));
        let stop = if i == last {
            config.final_still_s + w.stop_s
        } else {
            w.stop_s
        };
        still_periods.push((t_end, t_end + stop));
        t = t_end + stop;
        bout_start = (i, t);
    }
    let duration_s = t;
    let model = PhoneTrajectory {
        path,
        gait,
        holding,
    };
    let traj = |t: f64| model.world_from_phone(t);
    let n = (duration_s * config.rate_hz).floor() as usize + 1;
    let poses = (0..n)
        .map(|k| {
            let t = k as f64 / config.rate_hz;
            TimedPose {
                t,
                world_from_phone: traj(t),
            }
        })
        .collect();
    let mut imu_rng = ChaCha8Rng::seed_from_u64(seed.wrapping_add(IMU_SEED_OFFSET));
    let imu = synthesize_imu(&traj, 0.0, n, config.rate_hz, &config.imu, &mut imu_rng)?;
    let waypoint_passes = passes
        .into_iter()
        .map(|(index, t)| {
            let phone = traj(t).translation.vector;
            let p = model.path.point(model.gait.state(t).s).xy;
            WaypointPass {
                index,
                t,
                phone_xy: [phone.x, phone.y],
                path_xy: [p.x, p.y],
            }
        })
        .collect();
    Ok(Walk {
        poses,
        steps,
        imu,
        waypoint_passes,
        path_length: model.path.length,
        duration_s,
        still_periods,
        model,
    })
}

/// The time in `[t0, t1]` at which the walker reaches arc length `s` (bisection; progress is
/// monotone).
fn time_at_arc(gait: &Gait, s: f64, t0: f64, t1: f64) -> f64 {
    let (mut lo, mut hi) = (t0, t1);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if gait.state(mid).s < s {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The full pose model: path, gait and holding.
#[derive(Debug, Clone)]
struct PhoneTrajectory {
    path: WalkPath,
    gait: Gait,
    holding: Holding,
}

impl PhoneTrajectory {
    fn world_from_phone(&self, t: f64) -> Isometry3<f64> {
        let state = self.gait.state(t);
        let point = self.path.point(state.s);
        self.holding.world_from_phone(&point, &state, t)
    }
}

/// A point of the walked path.
#[derive(Debug, Clone, Copy, PartialEq)]
struct PathPoint {
    xy: Vector2<f64>,
    /// Heading of travel, radians CCW from +x (continuous, not wrapped).
    heading: f64,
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
struct WalkPath {
    pieces: Vec<Piece>,
    starts: Vec<f64>,
    length: f64,
    /// Arc length of each waypoint's point on the path (a corner's: the middle of its turn).
    waypoint_s: Vec<f64>,
}

impl WalkPath {
    fn new(route: &Route, turn_radius_m: f64) -> Result<Self> {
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

    fn point(&self, s: f64) -> PathPoint {
        let (i, u) = self.piece_at(s);
        self.pieces[i].point(u)
    }

    fn on_turn(&self, s: f64) -> bool {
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
struct Holding {
    config: HoldConfig,
    yaw_offset: f64,
    pitch_wander: SmoothNoise,
    /// Hand sway: forward, left, up (metres), yaw, pitch, roll (radians).
    hand: [SmoothNoise; 6],
    bob_phase: f64,
    yaw_phase: f64,
}

impl Holding {
    fn new(config: &HoldConfig, rng: &mut ChaCha8Rng) -> Self {
        let z: f64 = rng.sample(StandardNormal);
        let yaw_offset = config.yaw_offset_sd_deg.to_radians() * z;
        let wander_f = 1.0 / config.pitch_wander_m;
        let pitch_wander = SmoothNoise::new(1.0, 0.5 * wander_f, 2.0 * wander_f, rng);
        let [lo, hi] = config.hand_band_hz;
        let pos = config.hand_position_sd_m;
        let ang = config.hand_angle_sd_deg.to_radians();
        let hand = [pos, pos, pos, ang, ang, ang].map(|sd| SmoothNoise::new(sd, lo, hi, rng));
        let bob_phase = std::f64::consts::TAU * rng.random::<f64>();
        let yaw_phase = std::f64::consts::TAU * rng.random::<f64>();
        Self {
            config: config.clone(),
            yaw_offset,
            pitch_wander,
            hand,
            bob_phase,
            yaw_phase,
        }
    }

    fn world_from_phone(&self, point: &PathPoint, gait: &GaitState, t: f64) -> Isometry3<f64> {
        let c = &self.config;
        let e = gait.envelope;
        let pi = std::f64::consts::PI;
        let hand = |i: usize| e * self.hand[i].at(t);
        let heading = point.heading;
        let forward = Vector2::new(heading.cos(), heading.sin());
        let left = Vector2::new(-heading.sin(), heading.cos());
        let xy = point.xy
            + forward * (c.forward_m + hand(0))
            + left * (c.lateral_m + gait.lateral + hand(1));
        let z = c.height_m + c.vertical_gain * gait.vertical + hand(2);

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
