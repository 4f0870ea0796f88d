//! Steps at the ends of a walking bout: Weinberg's length overstates the last step before a
//! standstill (the body moves part of a step) and the weight shift of setting off is detected
//! as a step while the walker has hardly moved. The heading model gives both a looser
//! along-track sigma (`bout_end_sigma_m`), so that the fixes at the stop, taken as the walker
//! stands there, place it.

use reloc_pdr_core::fusion::{run, Fix, FusionConfig, Method};
use reloc_pdr_core::Step;

const STEP_M: f64 = 0.7;
const PERIOD_S: f64 = 0.5;
const STOP_S: f64 = 20.0;
/// Steps before the stop; the last of them really moves half a step.
const BEFORE: usize = 30;

/// (PDR steps, true positions along x): every step is counted STEP_M; the last step before the
/// stop moves half of that, the first after it (setting off) 0.05 m.
fn walk() -> (Vec<Step>, Vec<f64>) {
    let mut steps = Vec::new();
    let mut truth = Vec::new();
    let (mut x, mut t) = (0.0, 10.0);
    for k in 0..2 * BEFORE {
        let moved = match k {
            k if k == BEFORE - 1 => 0.5 * STEP_M,
            k if k == BEFORE => 0.05,
            _ => STEP_M,
        };
        t += if k == BEFORE { STOP_S } else { PERIOD_S };
        x += moved;
        truth.push(x);
        steps.push(Step {
            t,
            step: k,
            x: STEP_M * (k + 1) as f64,
            y: 0.0,
            heading: 0.0,
            step_length: STEP_M,
        });
    }
    (steps, truth)
}

/// A fix at every step, at the true position, 6 cm sigma.
fn fixes(steps: &[Step], truth: &[f64]) -> Vec<Fix> {
    steps
        .iter()
        .zip(truth)
        .map(|(s, &x)| Fix {
            t: s.t,
            x,
            y: 0.0,
            camera_yaw: Some(0.0),
            inliers: 200,
            position_sigma_m: Some(0.01),
        })
        .collect()
}

/// Smoothed error at the last step before the stop and the first after it, and fixes gated.
fn errors_at_the_stop(config: &FusionConfig) -> (f64, f64, usize) {
    let (steps, truth) = walk();
    let out = run(
        steps.clone(),
        &fixes(&steps, &truth),
        config,
        &[Method::Heading],
        false,
    )
    .unwrap();
    let m = &out.methods[0];
    let err = |k: usize| (m.smoothed[k].x - truth[k]).hypot(m.smoothed[k].y);
    (err(BEFORE - 1), err(BEFORE), m.fixes_gated)
}

#[test]
fn the_stop_is_placed_by_the_fixes_not_by_the_overlong_bout_end_steps() {
    let config = FusionConfig::default();
    let (last, first, gated) = errors_at_the_stop(&config);
    println!(
        "bout-end sigma {}: last {last:.3} m, first {first:.3} m, {gated} gated",
        config.bout_end_sigma_m
    );
    // Without the looser bout ends (the walking sigma everywhere).
    let plain = FusionConfig {
        bout_end_sigma_m: config.heading_sigma_along_m,
        ..config
    };
    let (last_plain, first_plain, gated_plain) = errors_at_the_stop(&plain);
    println!(
        "walking sigma: last {last_plain:.3} m, first {first_plain:.3} m, {gated_plain} gated"
    );
    // 0.012 and 0.022 m here. Without the replaced factor of the last step before the stop
    // (only the first step after it loosened) the last step is 0.06 m off.
    assert!(last < 0.03 && first < 0.05, "{last} {first}");
    // There the fix after the stop is outvoted by the steps (Tukey) and the walker is put
    // a third of a metre on.
    assert!(
        last_plain.max(first_plain) > 0.3,
        "{last_plain} {first_plain}"
    );
    assert_eq!(gated, 0);
}
