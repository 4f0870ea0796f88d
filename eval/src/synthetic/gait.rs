//! Gait model of the synthetic pedestrian: the step sequence (cadence, step length) and the
//! motion of the centre of mass (COM) along the walked path, as smooth functions of time.
//!
//! # Steps
//! Cadence (steps/s) follows a slow AR(1) process around `cadence_mean_hz` (the walker speeds up
//! and slows down over tens of steps) plus independent step-to-step jitter of the step time
//! (coefficient of variation `step_time_cv`, 2-3 % in healthy adults), clamped to
//! `[cadence_min_hz, cadence_max_hz]`. Step length follows the *walk ratio* relation of the gait
//! literature: the ratio of step length to cadence is nearly constant for a person across speeds
//! and scales with body height, so `L = walk_ratio_per_height · height · 60 · cadence` (60 turns
//! steps/s into steps/min), times `1 + N(0, step_length_cv)`. Steps that fall on a turn are
//! shortened by `turn_step_factor`; the COM progress of the first step of a bout (from
//! standing, where the COM starts above the feet and reaches only the middle of the first foot
//! separation) and of the last (to standing) by `first_step_length_factor` and
//! `last_step_length_factor`; the first step also takes longer (`first_step_time_factor`), so
//! that the walker accelerates smoothly from rest. The lengths of a bout
//! are finally scaled (by less than a few % on long bouts) so that they add up exactly to the
//! path length of the bout.
//!
//! # Centre of mass
//! Each walking bout has a gait phase `Φ(t)`: `Φ = k` at the k-th heel strike of the bout,
//! `Φ = -0.5` when the walker starts from standing and `N - 0.5` when it stands again (standing
//! is the mid-stance posture, legs straight). `Φ(t)` and the progress along the path `S(t)`
//! are C² quintic Hermite interpolants through the heel-strike times (zero slope at the bout
//! ends), so every derived acceleration is continuous.
//!
//! Vertical: inverted-pendulum walking. Over single support the COM vaults over the stance leg
//! (length `l = leg_length_per_height · height`); at double support it is lowest, by
//! `l − √(l² − (L/2)²)` for step length `L`. Knee flexion and pelvic tilt (the "determinants of
//! gait") reduce this to about 60 % (`excursion_gain`), i.e. 3-5 cm. Within a step the pendulum
//! arc is a periodic parabola in phase, whose Fourier series is `Σ 4/(π² n²) cos(2πnΦ)`; the
//! double-support phase rounds its cusp, modelled by damping the harmonics with
//! `vertical_harmonics` (n = 1, 2, 3). Normalised to depth 1 at heel strike and 0 at mid-stance
//! this is the shape `g(Φ)`, and `z_com = −A(t) · g(Φ)` with `A(t)` the per-step depth (from the
//! foot separation at the heel strike, i.e. the nominal step length, also for the first and
//! last step)
//! (`× (1 + N(0, excursion_cv))`), smoothly interpolated between heel strikes.
//!
//! Forward: the pendulum trades kinetic for potential energy, so the forward speed is highest at
//! double support and lowest at mid-stance. The progress is `s(t) = S(t) + β ℓ(t) w(t) G(Φ)`
//! with `G = ∫(g − ḡ) dΦ` (zero at every heel strike, so the true step lengths are exact),
//! `β = forward_speed_coupling` (±10 % speed oscillation) and `ℓ(t)` the smoothed step length.
//!
//! Lateral: the COM shifts over the stance foot once per stride, `y = lateral_sway_m · w(t) ·
//! sin(πΦ)`. `w(t)` is a C² envelope that rises from 0 over the first step of a bout and falls
//! back to 0 over the last one; it gates every walking oscillation (also the hand's, in
//! `holding.rs`), so the body is still between bouts (the hand is not: see `holding.rs`).
//!
//! Vertical minimum: the COM is lowest in mid double support, not at the heel strike; the
//! shape is evaluated at `Φ − λ w(t)` with `λ = vertical_min_lag_steps` (default 0.1 step,
//! about 55 ms at 1.8 steps/s), gated by the envelope so standing stays at mid-stance height.
//!
//! Heel-strike impact: each heel strike `t_k` adds a transient at the hand,
//! `z += A h(t − t_k)`, `h(τ) = (τ/τd)³ e^(−τ/τd) sin(2π f τ)` (zero before the strike, C² at
//! it), scaled so that its peak acceleration is `impact_accel_mps2` (default 3 m/s², at
//! `f = impact_freq_hz` = 15 Hz, `τd = impact_decay_s` = 10 ms: the peak comes 20-40 ms after the
//! strike), plus a forward braking part `−impact_forward_ratio · A h`. Its displacement is below
//! 1 mm, so the step lengths stay exact.

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use reloc_pdr_core::{Error, Result};

pub use super::config::GaitConfig;
use super::curves::{smootherstep, C2Curve};

/// Shortest walking bout (between stops), metres: at least a few steps.
pub const MIN_BOUT_M: f64 = 1.5;

/// One step of the plan: its heel-strike time and the path length covered since the previous
/// heel strike (or since the start of the bout).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct PlannedStep {
    pub(crate) t: f64,
    pub(crate) length: f64,
}

/// One walking bout between two still periods.
#[derive(Debug, Clone)]
pub(crate) struct Bout {
    /// Time the walker starts moving, seconds.
    pub(crate) t_start: f64,
    /// Time the walker stands upright again, seconds.
    pub(crate) t_end: f64,
    /// Path arc length at the start of the bout, metres.
    s_start: f64,
    /// Path arc length at the end of the bout, metres.
    s_end: f64,
    phase: C2Curve,
    progress: C2Curve,
    drop: C2Curve,
    step_length: C2Curve,
    /// Heel strikes of the second-to-last and last step (envelope fall).
    fall: (f64, f64),
    /// First heel strike (envelope rise ends).
    rise_end: f64,
    /// Every heel strike of the bout (impact transients).
    strikes: Vec<f64>,
}

/// The COM state at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct GaitState {
    /// Arc length along the walked path, metres.
    pub(crate) s: f64,
    /// Vertical COM offset from standing height (<= 0), metres.
    pub(crate) vertical: f64,
    /// Lateral COM offset (+ left of travel), metres.
    pub(crate) lateral: f64,
    /// Gait phase (integer at heel strikes).
    pub(crate) phase: f64,
    /// Walking envelope 0..1 (0 when standing).
    pub(crate) envelope: f64,
    /// Vertical displacement of the heel-strike impact transients at the hand, metres.
    pub(crate) impact_vertical: f64,
    /// Forward displacement of the impact transients at the hand, metres.
    pub(crate) impact_forward: f64,
}

/// The gait of a whole walk: bouts separated by still periods.
#[derive(Debug, Clone)]
pub(crate) struct Gait {
    bouts: Vec<Bout>,
    harmonics: [f64; 3],
    norm: f64,
    forward_coupling: f64,
    lateral_sway_m: f64,
    /// Lag of the vertical minimum behind the heel strike, steps.
    lag: f64,
    /// Impact displacement amplitude (metres) for the configured peak acceleration.
    impact_amp: f64,
    impact_omega: f64,
    impact_decay: f64,
    impact_forward_ratio: f64,
}

/// The impact transient's duration, in decay time constants (beyond it the envelope is below
/// 2e-5 of its peak).
const IMPACT_SPAN_DECAYS: f64 = 20.0;

/// Unit impact displacement `h(τ) = (τ/τd)³ e^(−τ/τd) sin(ωτ)` for τ >= 0 (0 before): C² at the
/// heel strike, upward acceleration first, then damped ringing.
fn impact_shape(tau: f64, omega: f64, decay: f64) -> f64 {
    if tau <= 0.0 || tau >= IMPACT_SPAN_DECAYS * decay {
        return 0.0;
    }
    let x = tau / decay;
    x * x * x * (-x).exp() * (omega * tau).sin()
}

/// Peak |h''| of the unit impact (numerically, on a fine grid).
fn impact_peak_accel(omega: f64, decay: f64) -> f64 {
    let h = decay / 400.0;
    let n = (IMPACT_SPAN_DECAYS * decay / h) as usize;
    (1..n)
        .map(|i| {
            let t = i as f64 * h;
            ((impact_shape(t + h, omega, decay) - 2.0 * impact_shape(t, omega, decay)
                + impact_shape(t - h, omega, decay))
                / (h * h))
                .abs()
        })
        .fold(0.0, f64::max)
}

/// Plans one bout's steps and builds its curves.
pub(crate) struct BoutRequest<'a> {
    /// Start time, seconds.
    pub(crate) t_start: f64,
    /// Path arc length at the start and at the end of the bout, metres.
    pub(crate) s_range: (f64, f64),
    /// Whether arc length `s` lies on a turn.
    pub(crate) on_turn: &'a dyn Fn(f64) -> bool,
}

/// Cadence process state carried from step to step (and across bouts).
pub(crate) struct CadenceProcess {
    slow: f64,
}

impl CadenceProcess {
    /// Starts the slow wander at a random point of its stationary distribution.
    pub(crate) fn new(config: &GaitConfig, rng: &mut ChaCha8Rng) -> Self {
        let z: f64 = rng.sample(StandardNormal);
        Self {
            slow: config.cadence_slow_sd_hz * z,
        }
    }

    /// The next step's cadence, steps/s.
    fn next(&mut self, config: &GaitConfig, rng: &mut ChaCha8Rng) -> f64 {
        let rho = (-1.0 / config.cadence_slow_corr_steps).exp();
        let z: f64 = rng.sample(StandardNormal);
        self.slow = rho * self.slow + (1.0 - rho * rho).sqrt() * config.cadence_slow_sd_hz * z;
        let base = (config.cadence_mean_hz + self.slow)
            .clamp(config.cadence_min_hz, config.cadence_max_hz);
        let jitter: f64 = rng.sample(StandardNormal);
        // Step-time jitter: T = (1 + cv·z) / base, then clamp the cadence to its range.
        (base / (1.0 + config.step_time_cv * jitter).max(0.5))
            .clamp(config.cadence_min_hz, config.cadence_max_hz)
    }
}

impl Gait {
    /// An empty gait (the walker stands at arc length 0).
    pub(crate) fn new(config: &GaitConfig) -> Self {
        let harmonics = config.vertical_harmonics;
        let norm = shape_raw(&harmonics, 0.0);
        let impact_omega = std::f64::consts::TAU * config.impact_freq_hz;
        let peak = impact_peak_accel(impact_omega, config.impact_decay_s);
        let impact_amp = if peak > 0.0 {
            config.impact_accel_mps2 / peak
        } else {
            0.0
        };
        Self {
            bouts: Vec::new(),
            harmonics,
            norm,
            forward_coupling: config.forward_speed_coupling,
            lateral_sway_m: config.lateral_sway_m,
            lag: config.vertical_min_lag_steps,
            impact_amp,
            impact_omega,
            impact_decay: config.impact_decay_s,
            impact_forward_ratio: config.impact_forward_ratio,
        }
    }

    /// Adds a bout; returns its steps and its end time.
    pub(crate) fn add_bout(
        &mut self,
        config: &GaitConfig,
        request: &BoutRequest<'_>,
        cadence: &mut CadenceProcess,
        rng: &mut ChaCha8Rng,
    ) -> Result<(Vec<PlannedStep>, f64)> {
        let (s0, s1) = request.s_range;
        let distance = s1 - s0;
        if distance < MIN_BOUT_M {
            return Err(Error::Config(format!(
                "route: a walking stretch between stops is {distance:.2} m, shorter than \
                 {MIN_BOUT_M} m"
            )));
        }
        // Nominal lengths and durations, step by step, until the bout distance is covered.
        let mut lengths = Vec::new();
        let mut separations = Vec::new();
        let mut durations = Vec::new();
        let mut covered = 0.0;
        loop {
            let c = cadence.next(config, rng);
            let z: f64 = rng.sample(StandardNormal);
            let mut length = config.step_length_m(c) * (1.0 + config.step_length_cv * z).max(0.5);
            let mut duration = 1.0 / c;
            if (request.on_turn)(s0 + covered + 0.5 * length) {
                length *= config.turn_step_factor;
            }
            // The foot separation at the heel strike sets the COM drop (see the module docs).
            let separation = length;
            if lengths.is_empty() {
                length *= config.first_step_length_factor;
                duration *= config.first_step_time_factor;
            }
            let last = length * config.last_step_length_factor;
            if lengths.len() >= 2 && covered + last >= distance {
                lengths.push(last);
                separations.push(separation);
                durations.push(duration);
                break;
            }
            covered += length;
            lengths.push(length);
            separations.push(separation);
            durations.push(duration);
        }
        let scale = distance / lengths.iter().sum::<f64>();
        lengths.iter_mut().for_each(|l| *l *= scale);

        let n = lengths.len();
        let mut times = Vec::with_capacity(n);
        let mut t = request.t_start;
        for d in &durations {
            t += d;
            times.push(t);
        }
        let t_end = t + config.settle_step_fraction * durations[n - 1];
        let mut cumulative = Vec::with_capacity(n);
        let mut acc = s0;
        for l in &lengths {
            acc += l;
            cumulative.push(acc);
        }
        // The last heel strike lands exactly at the end of the bout.
        cumulative[n - 1] = s1;

        let mut knot_t = vec![request.t_start];
        knot_t.extend(&times);
        let mut progress_y = vec![s0];
        progress_y.extend(&cumulative);
        let progress = C2Curve::with_secant_slopes(knot_t.clone(), progress_y);

        let mut phase_t = knot_t.clone();
        phase_t.push(t_end);
        let mut phase_y = vec![-0.5];
        phase_y.extend((0..n).map(|k| k as f64));
        phase_y.push(n as f64 - 0.5);
        let phase = C2Curve::with_secant_slopes(phase_t.clone(), phase_y);

        let drops: Vec<f64> = separations
            .iter()
            .map(|&l| {
                let z: f64 = rng.sample(StandardNormal);
                config.com_drop_m(l) * (1.0 + config.excursion_cv * z).max(0.2)
            })
            .collect();
        let mut drop_y = vec![drops[0]];
        drop_y.extend(&drops);
        drop_y.push(drops[n - 1]);
        let drop = C2Curve::flat(phase_t.clone(), drop_y);
        let mut len_y = vec![lengths[0]];
        len_y.extend(&lengths);
        len_y.push(lengths[n - 1]);
        let step_length = C2Curve::flat(phase_t, len_y);

        self.bouts.push(Bout {
            t_start: request.t_start,
            t_end,
            s_start: s0,
            s_end: s1,
            phase,
            progress,
            drop,
            step_length,
            fall: (times[n - 2], times[n - 1]),
            rise_end: times[0],
            strikes: times.clone(),
        });
        let steps = times
            .iter()
            .zip(&lengths)
            .map(|(&t, &length)| PlannedStep { t, length })
            .collect();
        Ok((steps, t_end))
    }

    /// The COM state at time `t`.
    pub(crate) fn state(&self, t: f64) -> GaitState {
        let standing = |s: f64| GaitState {
            s,
            vertical: 0.0,
            lateral: 0.0,
            phase: -0.5,
            envelope: 0.0,
            impact_vertical: 0.0,
            impact_forward: 0.0,
        };
        // The last bout that started at or before t.
        let idx = self.bouts.partition_point(|b| b.t_start <= t);
        if idx == 0 {
            return standing(self.bouts.first().map_or(0.0, |b| b.s_start));
        }
        let bout = &self.bouts[idx - 1];
        if t >= bout.t_end {
            return standing(bout.s_end);
        }
        let phase = bout.phase.eval(t);
        let envelope = smootherstep((t - bout.t_start) / (bout.rise_end - bout.t_start))
            * (1.0 - smootherstep((t - bout.fall.0) / (bout.fall.1 - bout.fall.0)));
        // The vertical minimum lags the heel strike by `lag` steps while walking (the shift is
        // gated by the envelope so that standing stays at mid-stance height); the forward term
        // stays zero at every heel strike, so the step lengths are exact.
        let shift = self.lag * envelope;
        let forward = self.forward_coupling
            * bout.step_length.eval(t)
            * envelope
            * (self.shape_integral(phase - shift) - self.shape_integral(-shift));
        let impact = self.impact_at(bout, t);
        GaitState {
            s: (bout.progress.eval(t) + forward).clamp(bout.s_start, bout.s_end),
            vertical: -bout.drop.eval(t) * self.shape(phase - shift),
            lateral: self.lateral_sway_m * envelope * (std::f64::consts::PI * phase).sin(),
            phase,
            envelope,
            impact_vertical: impact,
            impact_forward: -self.impact_forward_ratio * impact,
        }
    }

    /// Sum of the impact transients of the bout's heel strikes at time `t` (unit: metres of
    /// vertical displacement).
    fn impact_at(&self, bout: &Bout, t: f64) -> f64 {
        if self.impact_amp == 0.0 {
            return 0.0;
        }
        let span = IMPACT_SPAN_DECAYS * self.impact_decay;
        let first = bout.strikes.partition_point(|&s| s < t - span);
        bout.strikes[first..]
            .iter()
            .take_while(|&&s| s < t)
            .map(|&s| self.impact_amp * impact_shape(t - s, self.impact_omega, self.impact_decay))
            .sum()
    }

    /// Vertical shape g(Φ): 1 at heel strike, 0 at mid-stance.
    fn shape(&self, phase: f64) -> f64 {
        shape_raw(&self.harmonics, phase) / self.norm
    }

    /// G(Φ) = ∫ (g − mean g) dΦ: zero at every integer and half-integer phase.
    fn shape_integral(&self, phase: f64) -> f64 {
        let tau = std::f64::consts::TAU;
        self.harmonics
            .iter()
            .enumerate()
            .map(|(i, d)| {
                let n = (i + 1) as f64;
                d * harmonic_weight(n) * (tau * n * phase).sin() / (tau * n)
            })
            .sum::<f64>()
            / self.norm
    }
}

/// Fourier weight of harmonic n of the periodic parabola, 4 / (π² n²).
fn harmonic_weight(n: f64) -> f64 {
    4.0 / (std::f64::consts::PI.powi(2) * n * n)
}

/// Un-normalised vertical shape: Σ d_n w_n (cos 2πnΦ − (−1)^n), zero at half-integer phases.
fn shape_raw(harmonics: &[f64; 3], phase: f64) -> f64 {
    harmonics
        .iter()
        .enumerate()
        .map(|(i, d)| {
            let n = (i + 1) as f64;
            let sign = if (i + 1) % 2 == 0 { 1.0 } else { -1.0 };
            d * harmonic_weight(n) * ((std::f64::consts::TAU * n * phase).cos() - sign)
        })
        .sum()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn straight_bout(seed: u64, distance: f64) -> (Gait, Vec<PlannedStep>, f64) {
        let config = GaitConfig::default();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut cadence = CadenceProcess::new(&config, &mut rng);
        let mut gait = Gait::new(&config);
        let on_turn = |_s: f64| false;
        let request = BoutRequest {
            t_start: 1.0,
            s_range: (0.0, distance),
            on_turn: &on_turn,
        };
        let (steps, t_end) = gait
            .add_bout(&config, &request, &mut cadence, &mut rng)
            .unwrap();
        (gait, steps, t_end)
    }

    #[test]
    fn impact_peaks_at_the_configured_acceleration_after_the_heel_strike() {
        let config = GaitConfig::default();
        let (gait, steps, _) = straight_bout(5, 20.0);
        let k = steps.len() / 2;
        let t0 = steps[k].t;
        let h = 1e-4;
        let bout = &gait.bouts[0];
        let accel = |t: f64| {
            (gait.impact_at(bout, t + h) - 2.0 * gait.impact_at(bout, t)
                + gait.impact_at(bout, t - h))
                / (h * h)
        };
        let (mut peak, mut t_peak) = (0.0_f64, 0.0);
        let mut t = t0 - 0.05;
        while t < t0 + 0.3 {
            if accel(t).abs() > peak {
                peak = accel(t).abs();
                t_peak = t;
            }
            t += 1e-4;
        }
        assert!(
            (peak / config.impact_accel_mps2 - 1.0).abs() < 0.02,
            "{peak}"
        );
        assert!(t_peak > t0 && t_peak < t0 + 0.1, "{t_peak} vs {t0}");
        assert_eq!(gait.impact_at(bout, t0), 0.0);
        // The vertical minimum lags the heel strike.
        let lowest = (0..400)
            .map(|i| t0 - 0.1 + i as f64 * 1e-3)
            .min_by(|a, b| gait.state(*a).vertical.total_cmp(&gait.state(*b).vertical))
            .unwrap();
        let step_time = steps[k + 1].t - t0;
        let lag = (lowest - t0) / step_time;
        assert!((lag - config.vertical_min_lag_steps).abs() < 0.03, "{lag}");
    }

    #[test]
    fn shape_is_one_at_heel_strike_zero_at_mid_stance() {
        let gait = Gait::new(&GaitConfig::default());
        assert!((gait.shape(3.0) - 1.0).abs() < 1e-12);
        assert!(gait.shape(2.5).abs() < 1e-12);
        assert!(gait.shape_integral(2.0).abs() < 1e-12);
        assert!(gait.shape_integral(2.5).abs() < 1e-12);
        for i in 0..100 {
            let g = gait.shape(i as f64 / 100.0);
            assert!((-1e-12..=1.0 + 1e-12).contains(&g), "{g}");
        }
    }

    #[test]
    fn steps_cover_the_bout_and_cadence_stays_in_range() {
        let (_, steps, t_end) = straight_bout(7, 50.0);
        let total: f64 = steps.iter().map(|s| s.length).sum();
        assert!((total - 50.0).abs() < 1e-9, "{total}");
        assert!(t_end > steps.last().unwrap().t);
        let config = GaitConfig::default();
        // Interior steps: cadence within range (first step is slower by design).
        for w in steps[..steps.len() - 1].windows(2).skip(1) {
            let cadence = 1.0 / (w[1].t - w[0].t);
            assert!(
                (config.cadence_min_hz - 1e-9..=config.cadence_max_hz + 1e-9).contains(&cadence),
                "{cadence}"
            );
            assert!((0.5..0.9).contains(&w[1].length), "{}", w[1].length);
        }
    }

    #[test]
    fn progress_and_phase_are_monotone_and_hit_heel_strikes() {
        let (gait, steps, t_end) = straight_bout(3, 20.0);
        let mut last = gait.state(0.0);
        let mut t = 0.0;
        while t < t_end + 1.0 {
            let s = gait.state(t);
            assert!(s.s >= last.s - 1e-9, "s decreased at {t}");
            if t < t_end {
                assert!(s.phase >= last.phase - 1e-9, "phase decreased at {t}");
            }
            assert!(s.vertical <= 1e-12);
            last = s;
            t += 0.001;
        }
        let mut s = 0.0;
        for (k, step) in steps.iter().enumerate() {
            s += step.length;
            let state = gait.state(step.t);
            assert!((state.phase - k as f64).abs() < 1e-9);
            assert!((state.s - s).abs() < 1e-9, "{} vs {s}", state.s);
        }
        let end = gait.state(t_end + 0.5);
        assert_eq!(end.envelope, 0.0);
        assert_eq!(end.vertical, 0.0);
    }
}
