//! The synthetic pedestrian walk: a route (2-D polyline with stops) walked by the gait model of
//! [`super::gait`] with a phone held in front, giving the phone's ground-truth pose at 100 Hz,
//! the true steps and the phone's IMU ([`super::imu_model`]).
//!
//! The path (the route with rounded corners) is built in `walk_path.rs`, the phone's holding in
//! [`super::holding`]; see there and `docs/SIMULATION.md` for the models.
//!
//! # Timeline
//! Still for `initial_still_s` (plus the first waypoint's `stop_s`; at least 2 s, for attitude
//! initialisation), then walking bouts separated by the stops of waypoints with `stop_s > 0`
//! (a stop at a corner happens at the middle of its turn), then still for `final_still_s` plus the
//! last waypoint's `stop_s`. While the walker stands, the phone keeps a reduced hand sway and
//! tremor (see [`super::holding`]).
//!
//! # Phone frame
//! The Android device frame: x right, y up along the screen, z out of the screen;
//! `world_from_phone = Rz(ψ − 90°) · Rx(θ) · Ry(φ)` with ψ the direction the phone's +y axis
//! points, θ its pitch above the horizontal and φ the roll about the phone's y axis (see
//! [`super::holding`]).

use nalgebra::Isometry3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use reloc_pdr_core::imu::ImuSample;
use reloc_pdr_core::{Error, Result};

use super::gait::{BoutRequest, CadenceProcess, Gait};
use super::holding::Holding;
use super::imu_model::synthesize_imu;
use super::seeds::{stream_seed, Stream};
use super::walk_path::WalkPath;

pub use super::config::{HoldConfig, Route, WalkConfig, Waypoint, MIN_INITIAL_STILL_S};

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

/// Simulates a walk of `route` (deterministic for a given `seed`): the walk from the
/// [`Stream::Walk`] stream of `seed`, the IMU errors from its [`Stream::Imu`] stream (so that
/// switching the IMU errors off leaves the walk unchanged). `simulate` uses the same streams.
pub fn simulate_walk(config: &WalkConfig, route: &Route, seed: u64) -> Result<Walk> {
    config.validate()?;
    route.validate().map_err(Error::Config)?;
    let mut rng = ChaCha8Rng::seed_from_u64(stream_seed(seed, Stream::Walk));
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
    let mut imu_rng = ChaCha8Rng::seed_from_u64(stream_seed(seed, Stream::Imu));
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
