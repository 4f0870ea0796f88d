//! Configuration types of the simulated walk, read from the world file: the route, the gait,
//! the phone's holding, the IMU errors and the walk as a whole. A leaf module: it imports none
//! of the simulator's models (`world`, `walk`, `walk_path`, `gait`, `holding`, `imu_model`
//! import it), so there is no import circle among them. The models are documented where they
//! are implemented; each type is re-exported there under its old path.

use serde::{Deserialize, Serialize};

use reloc_pdr_core::{Error, Result};

/// One route waypoint: a 2-D point in the world frame and how long the walker stands there.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Waypoint {
    /// x, metres.
    pub x: f64,
    /// y, metres.
    pub y: f64,
    /// Time the walker stands still at this waypoint, seconds (0 = walk through).
    #[serde(default)]
    pub stop_s: f64,
}

/// The walked route: a 2-D polyline in the world frame. A loop repeats its first point last.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Route {
    /// Waypoints in walking order; at least two, consecutive points distinct.
    pub waypoints: Vec<Waypoint>,
}

/// Minimum length of a route segment, metres (shorter segments are treated as input errors).
const MIN_SEGMENT_M: f64 = 0.05;

impl Route {
    /// Total polyline length, metres.
    pub fn length(&self) -> f64 {
        self.waypoints
            .windows(2)
            .map(|w| ((w[1].x - w[0].x).powi(2) + (w[1].y - w[0].y).powi(2)).sqrt())
            .sum()
    }

    /// Whether the route ends where it starts (within 1 cm).
    pub fn is_loop(&self) -> bool {
        match (self.waypoints.first(), self.waypoints.last()) {
            (Some(a), Some(b)) if self.waypoints.len() > 2 => (a.x - b.x).hypot(a.y - b.y) < 0.01,
            _ => false,
        }
    }

    /// The waypoints as 2-D points.
    pub fn points(&self) -> Vec<[f64; 2]> {
        self.waypoints.iter().map(|w| [w.x, w.y]).collect()
    }

    /// Checks there are at least two waypoints, finite values, non-negative stops and no
    /// degenerate segment.
    pub fn validate(&self) -> std::result::Result<(), String> {
        if self.waypoints.len() < 2 {
            return Err(format!(
                "route.waypoints: needs at least two waypoints, got {}",
                self.waypoints.len()
            ));
        }
        for (i, w) in self.waypoints.iter().enumerate() {
            if !(w.x.is_finite() && w.y.is_finite() && w.stop_s.is_finite()) || w.stop_s < 0.0 {
                return Err(format!(
                    "route.waypoints[{i}]: non-finite value or negative stop_s"
                ));
            }
        }
        for (i, w) in self.waypoints.windows(2).enumerate() {
            let len = (w[1].x - w[0].x).hypot(w[1].y - w[0].y);
            if len < MIN_SEGMENT_M {
                return Err(format!(
                    "route.waypoints: points {i} and {} are {len:.3} m apart (a segment must \
                     be >= {MIN_SEGMENT_M} m)",
                    i + 1
                ));
            }
        }
        Ok(())
    }
}

/// Shortest initial still period (attitude initialisation needs it), seconds.
pub const MIN_INITIAL_STILL_S: f64 = 2.0;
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
    /// 100 Hz, 3 s still at the start and 2 s at the end, 1.5 m turns, default gait, holding and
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

/// Parameters of the gait model (see the module docs for the model).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GaitConfig {
    /// Body height, metres.
    pub height_m: f64,
    /// Leg length (greater trochanter height) as a fraction of body height (anthropometric
    /// tables: about 0.53).
    pub leg_length_per_height: f64,
    /// Walk ratio (step length / cadence in steps/min) per metre of body height, m·min/step/m.
    pub walk_ratio_per_height: f64,
    /// Mean cadence of the walk, steps/s.
    pub cadence_mean_hz: f64,
    /// Lowest cadence, steps/s.
    pub cadence_min_hz: f64,
    /// Highest cadence, steps/s.
    pub cadence_max_hz: f64,
    /// Standard deviation of the slow cadence wander, steps/s.
    pub cadence_slow_sd_hz: f64,
    /// Correlation length of the slow cadence wander, steps.
    pub cadence_slow_corr_steps: f64,
    /// Step-to-step coefficient of variation of the step time.
    pub step_time_cv: f64,
    /// Step-to-step coefficient of variation of the step length.
    pub step_length_cv: f64,
    /// Step-length factor for steps taken on a turn.
    pub turn_step_factor: f64,
    /// Length factor of the first step from standing.
    pub first_step_length_factor: f64,
    /// Duration factor of the first step from standing (gait initiation is slower).
    pub first_step_time_factor: f64,
    /// Length factor of the last step before standing.
    pub last_step_length_factor: f64,
    /// Time from the last heel strike until the walker stands upright, in step times.
    pub settle_step_fraction: f64,
    /// Fraction of the inverted-pendulum COM drop that remains after the determinants of gait.
    pub excursion_gain: f64,
    /// Step-to-step coefficient of variation of the COM drop.
    pub excursion_cv: f64,
    /// Weights of harmonics 1, 2, 3 of the pendulum arc (double support rounds the cusp).
    pub vertical_harmonics: [f64; 3],
    /// Forward speed oscillation per unit of the vertical shape, β (dimensionless).
    pub forward_speed_coupling: f64,
    /// Lateral COM sway amplitude, metres.
    pub lateral_sway_m: f64,
    /// Lag of the COM's vertical minimum behind the heel strike, in steps (the COM is lowest
    /// in mid double support, about 10 % of a step after the heel strike).
    pub vertical_min_lag_steps: f64,
    /// Peak vertical acceleration of the heel-strike impact transient at the phone, m/s².
    pub impact_accel_mps2: f64,
    /// Ringing frequency of the impact transient, Hz (the arm and hand filter the foot's shock).
    pub impact_freq_hz: f64,
    /// Time constant of the impact envelope `(τ/τd)³ e^(−τ/τd)`, seconds (peak at 3 τd).
    pub impact_decay_s: f64,
    /// Forward (braking) part of the impact relative to its vertical part.
    pub impact_forward_ratio: f64,
}

impl Default for GaitConfig {
    /// A 1.75 m adult at a normal indoor pace: 1.8 steps/s, about 0.7 m steps, 1.25 m/s.
    fn default() -> Self {
        Self {
            height_m: 1.75,
            leg_length_per_height: 0.53,
            walk_ratio_per_height: 0.0037,
            cadence_mean_hz: 1.8,
            cadence_min_hz: 1.6,
            cadence_max_hz: 2.0,
            cadence_slow_sd_hz: 0.07,
            cadence_slow_corr_steps: 30.0,
            step_time_cv: 0.025,
            step_length_cv: 0.03,
            turn_step_factor: 0.85,
            first_step_length_factor: 0.6,
            first_step_time_factor: 1.25,
            last_step_length_factor: 0.8,
            settle_step_fraction: 0.6,
            excursion_gain: 0.6,
            excursion_cv: 0.08,
            vertical_harmonics: [1.0, 0.45, 0.2],
            forward_speed_coupling: 0.2,
            lateral_sway_m: 0.02,
            vertical_min_lag_steps: 0.1,
            impact_accel_mps2: 3.0,
            impact_freq_hz: 15.0,
            impact_decay_s: 0.01,
            impact_forward_ratio: 0.4,
        }
    }
}

impl GaitConfig {
    /// Checks every value is finite and in its physical range.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("gait.height_m", self.height_m),
            ("gait.leg_length_per_height", self.leg_length_per_height),
            ("gait.walk_ratio_per_height", self.walk_ratio_per_height),
            ("gait.cadence_min_hz", self.cadence_min_hz),
            ("gait.cadence_slow_corr_steps", self.cadence_slow_corr_steps),
            ("gait.turn_step_factor", self.turn_step_factor),
            (
                "gait.first_step_length_factor",
                self.first_step_length_factor,
            ),
            ("gait.first_step_time_factor", self.first_step_time_factor),
            ("gait.last_step_length_factor", self.last_step_length_factor),
            ("gait.settle_step_fraction", self.settle_step_fraction),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::Config(format!("{name} must be > 0, got {v}")));
            }
        }
        let non_negative = [
            ("gait.cadence_slow_sd_hz", self.cadence_slow_sd_hz),
            ("gait.step_time_cv", self.step_time_cv),
            ("gait.step_length_cv", self.step_length_cv),
            ("gait.excursion_gain", self.excursion_gain),
            ("gait.excursion_cv", self.excursion_cv),
            ("gait.forward_speed_coupling", self.forward_speed_coupling),
            ("gait.lateral_sway_m", self.lateral_sway_m),
            ("gait.vertical_min_lag_steps", self.vertical_min_lag_steps),
            ("gait.impact_accel_mps2", self.impact_accel_mps2),
            ("gait.impact_forward_ratio", self.impact_forward_ratio),
            ("gait.vertical_harmonics[0]", self.vertical_harmonics[0]),
            ("gait.vertical_harmonics[1]", self.vertical_harmonics[1]),
            ("gait.vertical_harmonics[2]", self.vertical_harmonics[2]),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::Config(format!("{name} must be >= 0, got {v}")));
            }
        }
        if !(self.cadence_min_hz <= self.cadence_mean_hz
            && self.cadence_mean_hz <= self.cadence_max_hz
            && self.cadence_max_hz.is_finite())
        {
            return Err(Error::Config(format!(
                "gait: need cadence_min_hz <= cadence_mean_hz <= cadence_max_hz, got {} {} {}",
                self.cadence_min_hz, self.cadence_mean_hz, self.cadence_max_hz
            )));
        }
        if self.vertical_min_lag_steps >= 0.5 {
            return Err(Error::Config(format!(
                "gait.vertical_min_lag_steps must be < 0.5 (the minimum after the heel strike \
                 and before mid-stance), got {}",
                self.vertical_min_lag_steps
            )));
        }
        if !(self.impact_freq_hz.is_finite() && (1.0..=45.0).contains(&self.impact_freq_hz)) {
            return Err(Error::Config(format!(
                "gait.impact_freq_hz must be in 1..=45 Hz, got {}",
                self.impact_freq_hz
            )));
        }
        if !(self.impact_decay_s.is_finite() && (0.002..=0.1).contains(&self.impact_decay_s)) {
            return Err(Error::Config(format!(
                "gait.impact_decay_s must be in 0.002..=0.1 s, got {}",
                self.impact_decay_s
            )));
        }
        if self.vertical_harmonics[0] <= 0.0 {
            return Err(Error::Config(
                "gait.vertical_harmonics[0] (the fundamental) must be > 0".into(),
            ));
        }
        if self.forward_speed_coupling >= MAX_FORWARD_COUPLING {
            return Err(Error::Config(format!(
                "gait.forward_speed_coupling must be < {MAX_FORWARD_COUPLING} (the walker would \
                 move backwards), got {}",
                self.forward_speed_coupling
            )));
        }
        if self.step_length_m(self.cadence_max_hz) * self.first_step_length_factor.max(1.0)
            >= 2.0 * self.leg_length_m()
        {
            return Err(Error::Config(
                "gait: step length exceeds twice the leg length (walk_ratio_per_height too large)"
                    .into(),
            ));
        }
        Ok(())
    }

    /// Leg length, metres.
    pub fn leg_length_m(&self) -> f64 {
        self.leg_length_per_height * self.height_m
    }

    /// Nominal step length at a cadence (steps/s), metres: the walk-ratio relation.
    pub fn step_length_m(&self, cadence_hz: f64) -> f64 {
        self.walk_ratio_per_height * self.height_m * SECONDS_PER_MINUTE * cadence_hz
    }

    /// COM drop at double support for a step of length `step_m`, metres (inverted pendulum
    /// reduced by `excursion_gain`).
    pub fn com_drop_m(&self, step_m: f64) -> f64 {
        let l = self.leg_length_m();
        let half = (0.5 * step_m).min(l);
        self.excursion_gain * (l - (l * l - half * half).sqrt())
    }
}

/// Seconds per minute (walk ratio is defined with cadence in steps/min).
const SECONDS_PER_MINUTE: f64 = 60.0;
/// Above this forward coupling the COM speed could turn negative.
const MAX_FORWARD_COUPLING: f64 = 0.5;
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
    /// Hand sway while standing, as a fraction of the walking sway (the hand is never still).
    pub standing_sway_fraction: f64,
    /// Physiological tremor of the position, standard deviation per axis, metres (always on).
    pub tremor_position_sd_m: f64,
    /// Physiological tremor of yaw, pitch and roll, standard deviation, degrees.
    pub tremor_angle_sd_deg: f64,
    /// Frequency band of the tremor, Hz (physiological hand tremor: 8-12 Hz).
    pub tremor_band_hz: [f64; 2],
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
            standing_sway_fraction: 0.1,
            tremor_position_sd_m: 1e-5,
            tremor_angle_sd_deg: 0.01,
            tremor_band_hz: [8.0, 12.0],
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
            ("hold.standing_sway_fraction", self.standing_sway_fraction),
            ("hold.tremor_position_sd_m", self.tremor_position_sd_m),
            ("hold.tremor_angle_sd_deg", self.tremor_angle_sd_deg),
            ("hold.tremor_band_hz[0]", self.tremor_band_hz[0]),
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
        if !(self.tremor_band_hz[1].is_finite()
            && self.tremor_band_hz[1] >= self.tremor_band_hz[0]
            && self.tremor_band_hz[1] <= 40.0)
        {
            return Err(Error::Config(
                "hold.tremor_band_hz must be [low, high] with low <= high <= 40 Hz".into(),
            ));
        }
        if self.standing_sway_fraction > 1.0 {
            return Err(Error::Config(
                "hold.standing_sway_fraction must be in 0..=1".into(),
            ));
        }
        if !(self.hand_band_hz[1].is_finite() && self.hand_band_hz[1] >= self.hand_band_hz[0]) {
            return Err(Error::Config(
                "hold.hand_band_hz must be [low, high] with low <= high".into(),
            ));
        }
        Ok(())
    }
}

/// Error model of the phone's accelerometer and gyroscope (values and sources in the module
/// docs). All zeros is an ideal IMU ([`ImuErrorConfig::noise_free`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImuErrorConfig {
    /// Accelerometer white-noise density, µg/√Hz.
    pub acc_noise_ug_per_sqrt_hz: f64,
    /// Gyroscope white-noise density, °/s/√Hz.
    pub gyro_noise_dps_per_sqrt_hz: f64,
    /// Accelerometer constant (turn-on) bias, standard deviation per axis, mg.
    pub acc_bias_mg: f64,
    /// Gyroscope constant (turn-on) bias, standard deviation per axis, °/s.
    pub gyro_bias_dps: f64,
    /// Accelerometer bias random walk, mg/√s.
    pub acc_bias_walk_mg_per_sqrt_s: f64,
    /// Gyroscope bias random walk, °/s/√s.
    pub gyro_bias_walk_dps_per_sqrt_s: f64,
    /// Accelerometer scale-factor error, standard deviation per axis (fraction).
    pub acc_scale_sd: f64,
    /// Gyroscope scale-factor error, standard deviation per axis (fraction).
    pub gyro_scale_sd: f64,
    /// Sample-time jitter, standard deviation, milliseconds.
    pub timestamp_jitter_ms: f64,
}

impl Default for ImuErrorConfig {
    /// A phone-grade MEMS IMU (Bosch BMI160 noise densities, calibrated-stream residual biases).
    fn default() -> Self {
        Self {
            acc_noise_ug_per_sqrt_hz: 180.0,
            gyro_noise_dps_per_sqrt_hz: 0.007,
            acc_bias_mg: 3.0,
            gyro_bias_dps: 0.05,
            acc_bias_walk_mg_per_sqrt_s: 0.03,
            gyro_bias_walk_dps_per_sqrt_s: 0.0005,
            acc_scale_sd: 0.005,
            gyro_scale_sd: 0.005,
            timestamp_jitter_ms: 1.0,
        }
    }
}

impl ImuErrorConfig {
    /// An ideal IMU: no noise, bias, scale error or jitter.
    pub fn noise_free() -> Self {
        Self {
            acc_noise_ug_per_sqrt_hz: 0.0,
            gyro_noise_dps_per_sqrt_hz: 0.0,
            acc_bias_mg: 0.0,
            gyro_bias_dps: 0.0,
            acc_bias_walk_mg_per_sqrt_s: 0.0,
            gyro_bias_walk_dps_per_sqrt_s: 0.0,
            acc_scale_sd: 0.0,
            gyro_scale_sd: 0.0,
            timestamp_jitter_ms: 0.0,
        }
    }

    /// Checks every value is finite and non-negative.
    pub fn validate(&self) -> Result<()> {
        let fields = [
            (
                "imu.acc_noise_ug_per_sqrt_hz",
                self.acc_noise_ug_per_sqrt_hz,
            ),
            (
                "imu.gyro_noise_dps_per_sqrt_hz",
                self.gyro_noise_dps_per_sqrt_hz,
            ),
            ("imu.acc_bias_mg", self.acc_bias_mg),
            ("imu.gyro_bias_dps", self.gyro_bias_dps),
            (
                "imu.acc_bias_walk_mg_per_sqrt_s",
                self.acc_bias_walk_mg_per_sqrt_s,
            ),
            (
                "imu.gyro_bias_walk_dps_per_sqrt_s",
                self.gyro_bias_walk_dps_per_sqrt_s,
            ),
            ("imu.acc_scale_sd", self.acc_scale_sd),
            ("imu.gyro_scale_sd", self.gyro_scale_sd),
            ("imu.timestamp_jitter_ms", self.timestamp_jitter_ms),
        ];
        for (name, v) in fields {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::Config(format!("{name} must be >= 0, got {v}")));
            }
        }
        Ok(())
    }
}
