//! End-to-end PDR tests on a synthetic walk with known truth.

use std::f64::consts::PI;
use std::path::PathBuf;

use nalgebra::{UnitQuaternion, Vector3};

use super::*;

const RATE: f64 = 100.0;
const G: f64 = 9.81;
const CADENCE: f64 = 1.8;
const AMPLITUDE: f64 = 2.5;

/// A phone held flat (pitched up by `pitch`), walker turning at `yaw_rate`: world specific
/// force `(0, 0, g + A sin 2π f t)`, gyroscope = yaw rate about world z seen in the body.
fn walk(seconds: f64, yaw_rate: f64, pitch: f64, has_gyro: bool) -> ImuRecording {
    let n = (seconds * RATE) as usize;
    let tilt = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), pitch);
    let samples = (0..n)
        .map(|i| {
            let t = i as f64 / RATE;
            let world_from_body =
                UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rate * t) * tilt;
            let f_world = Vector3::new(0.0, 0.0, G + AMPLITUDE * (2.0 * PI * CADENCE * t).sin());
            let acc = world_from_body.inverse() * f_world;
            let gyro = if has_gyro {
                world_from_body.inverse() * Vector3::new(0.0, 0.0, yaw_rate)
            } else {
                Vector3::zeros()
            };
            ImuSample {
                t,
                acc: acc.into(),
                gyro: gyro.into(),
            }
        })
        .collect();
    ImuRecording {
        source: PathBuf::from("synthetic"),
        samples,
        rate_hz: RATE,
        has_gyro,
        gaps: Vec::new(),
    }
}

/// Expected peak count: peaks of sin at t = (0.25 + k) / f inside [0, seconds).
fn expected_steps(seconds: f64) -> usize {
    ((seconds * CADENCE - 0.25).floor() + 1.0) as usize
}

#[test]
fn straight_walk_counts_every_step_with_weinberg_length() {
    let config = PdrConfig::default();
    let rec = walk(30.0, 0.0, 0.2, true);
    let steps = run_pdr(&config, &rec).unwrap();
    assert_eq!(steps.len(), expected_steps(30.0));
    // The vertical low-pass passes 1.8 Hz with gain 1 / sqrt(1 + (tan(π 1.8/100) / tan(π fc/100))^8).
    let cutoff = config.step_length.vertical_cutoff_hz;
    let ratio = (PI * CADENCE / RATE).tan() / (PI * cutoff / RATE).tan();
    let gain = 1.0 / (1.0 + ratio.powi(8)).sqrt();
    let expected_len = config.step_length.k * (2.0 * AMPLITUDE * gain).powf(0.25);
    for s in &steps[1..] {
        assert!(
            (s.step_length - expected_len).abs() < 1e-3 * expected_len,
            "{s:?}"
        );
        assert!(s.heading.abs() < 1e-9);
    }
    let last = steps.last().unwrap();
    let distance: f64 = steps.iter().map(|s| s.step_length).sum();
    assert!((last.x - distance).abs() < 1e-9 && last.y.abs() < 1e-9);
    for (k, s) in steps.iter().enumerate() {
        assert_eq!(s.step, k);
    }
}

#[test]
fn heading_follows_the_turn_and_positions_follow_eq3() {
    let yaw_rate = 0.2;
    let rec = walk(20.0, yaw_rate, 0.5, true);
    let mut config = PdrConfig::default();
    config.heading.mode = crate::pdr::HeadingMode::Peak;
    let steps = run_pdr(&config, &rec).unwrap();
    assert_eq!(steps.len(), expected_steps(20.0));
    let (mut x, mut y) = (0.0, 0.0);
    for s in &steps {
        // The attitude is read back by the filter delay rounded to whole samples: within half
        // a sample of the step time.
        let expected = yaw_rate * s.t;
        let d = s.heading - expected;
        let within = yaw_rate * 0.5 / RATE + 1e-9;
        assert!(
            d.sin().hypot(1.0 - d.cos()) < within,
            "{} vs {expected}",
            s.heading
        );
        x += s.step_length * s.heading.cos();
        y += s.step_length * s.heading.sin();
        assert!((s.x - x).abs() < 1e-9 && (s.y - y).abs() < 1e-9);
    }
}

#[test]
fn step_heading_is_the_mean_yaw_since_the_previous_step() {
    let yaw_rate = 0.2;
    let rec = walk(20.0, yaw_rate, 0.5, true);
    let config = PdrConfig::default();
    assert_eq!(config.heading.mode, crate::pdr::HeadingMode::Step);
    let steps = run_pdr(&config, &rec).unwrap();
    assert_eq!(steps.len(), expected_steps(20.0));
    let (mut x, mut y) = (0.0, 0.0);
    for (k, s) in steps.iter().enumerate() {
        if k > 0 {
            // Turning at a constant rate, the mean yaw over the samples of (t_{k-1}, t_k] is
            // the yaw at the middle of the step (within a sample).
            let expected = yaw_rate * 0.5 * (steps[k - 1].t + s.t);
            let d = s.heading - expected;
            assert!(
                d.sin().hypot(1.0 - d.cos()) < yaw_rate / RATE + 1e-9,
                "step {k}: {} vs {expected}",
                s.heading
            );
        }
        x += s.step_length * s.heading.cos();
        y += s.step_length * s.heading.sin();
        assert!((s.x - x).abs() < 1e-9 && (s.y - y).abs() < 1e-9);
    }
    // `peak` reads the yaw at the step time instead: half a step later than `step` here.
    let mut peak = config;
    peak.heading.mode = crate::pdr::HeadingMode::Peak;
    let at_peak = run_pdr(&peak, &rec).unwrap();
    let lag = at_peak[5].heading - steps[5].heading;
    assert!(
        (lag - yaw_rate * 0.5 * (steps[5].t - steps[4].t)).abs() < 2.0 * yaw_rate / RATE,
        "{lag}"
    );
}

#[test]
fn streaming_matches_batch_and_emits_steps_as_they_are_confirmed() {
    let config = PdrConfig::default();
    let rec = walk(15.0, 0.1, 0.3, true);
    let batch = run_pdr(&config, &rec).unwrap();
    let mut pdr = Pdr::new(config, RATE, true).unwrap();
    let mut streamed = Vec::new();
    let half_window = config.step_detection.peak_window_s / 2.0;
    let delay = filter::Butterworth4::new(config.step_detection.cutoff_hz, RATE)
        .unwrap()
        .dc_group_delay_samples()
        / RATE;
    for s in &rec.samples {
        if let Some(step) = pdr.push(s) {
            // After the alignment backlog, a step comes half a window after its filtered peak,
            // which is the filter delay after the step time.
            if s.t > config.attitude.alignment_s + 1.0 {
                let lag = s.t - step.t;
                assert!((lag - half_window - delay).abs() < 1.5 / RATE, "{lag}");
            }
            streamed.push(step);
        }
    }
    // The mean of the gait over 2 s (3.6 cycles) is off by at most A / (π f T) = 0.22 m/s².
    assert!(
        pdr.gravity().is_some_and(|g| (g - G).abs() < 0.22),
        "{:?}",
        pdr.gravity()
    );
    streamed.extend(pdr.finish());
    assert_eq!(streamed, batch);
}

#[test]
fn without_gyro_steps_are_counted_and_heading_stays_zero() {
    let rec = walk(20.0, 0.3, 0.2, false);
    let steps = run_pdr(&PdrConfig::default(), &rec).unwrap();
    assert_eq!(steps.len(), expected_steps(20.0));
    assert!(steps
        .iter()
        .all(|s| s.heading == 0.0 && s.y == 0.0 && s.step_length > 0.3));
}

#[test]
fn short_recording_is_aligned_at_finish() {
    let rec = walk(1.5, 0.0, 0.0, true);
    let steps = run_pdr(&PdrConfig::default(), &rec).unwrap();
    assert_eq!(steps.len(), expected_steps(1.5));
}

#[test]
fn standing_still_gives_no_step() {
    let mut rec = walk(10.0, 0.0, 0.0, true);
    for s in &mut rec.samples {
        s.acc = [0.0, 0.0, G];
    }
    assert!(run_pdr(&PdrConfig::default(), &rec).unwrap().is_empty());
}

#[test]
fn repeated_timestamps_are_skipped() {
    let rec = walk(5.0, 0.0, 0.0, true);
    let mut pdr = Pdr::new(PdrConfig::default(), RATE, true).unwrap();
    let mut steps = Vec::new();
    for s in &rec.samples {
        steps.extend(pdr.push(s));
        steps.extend(pdr.push(s));
    }
    assert_eq!(pdr.skipped_samples(), rec.samples.len());
    steps.extend(pdr.finish());
    assert_eq!(steps, run_pdr(&PdrConfig::default(), &rec).unwrap());
}
