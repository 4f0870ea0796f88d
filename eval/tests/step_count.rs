//! Step detection on the real Oxford Step Counter recordings (accelerometer only, ~100 Hz)
//! with ONE default PDR config: count error against the final ground-truth count of each
//! user 1 walk, and step-time precision/recall against the per-step foot-switch recording.
//! Goal (issue 2): at most 2% count error on each recording.
//!
//! Run with `RELOC_PDR_SHARED=/work/shared cargo test --release -p reloc-pdr-eval --test
//! step_count -- --nocapture` to see the figures.

use std::path::Path;

use reloc_pdr_core::imu;
use reloc_pdr_core::pdr::{run_pdr, PdrConfig};
use reloc_pdr_core::shared_data::shared_path;
use reloc_pdr_core::Step;
use reloc_pdr_eval::step_reference::{
    count_error, match_steps, read_foot_switch_steps, read_oxford_origin_ns, read_oxford_step_count,
};

/// The pipeline's rate (the paper's 100 Hz).
const RATE_HZ: f64 = 100.0;
/// Largest allowed relative count error.
const MAX_COUNT_ERROR: f64 = 0.02;
/// Step times match within this many seconds.
const MATCH_TOLERANCE_S: f64 = 0.25;
/// Smallest accepted step-time precision on the foot-switch walk (measured 0.996).
const MIN_PRECISION: f64 = 0.98;
/// Smallest accepted step-time recall (measured 0.977: the reference has 4 switch bounces
/// 0.2-0.3 s after a step and one step without an acceleration peak).
const MIN_RECALL: f64 = 0.96;

fn detect(path: &Path) -> Vec<Step> {
    let rec = imu::load(path, None, RATE_HZ).unwrap();
    assert!(!rec.has_gyro, "Oxford recordings have no gyroscope");
    run_pdr(&PdrConfig::default(), &rec).unwrap()
}

fn check_walk(name: &str, expected_truth: u64) {
    let Some(path) = shared_path(&format!("data/oxford-step-counter/{name}")) else {
        return;
    };
    let truth = read_oxford_step_count(&path).unwrap();
    assert_eq!(truth, expected_truth, "ground truth of {name}");
    let detected = detect(&path).len();
    let err = count_error(detected, truth);
    println!(
        "{name}: detected {detected}, ground truth {truth}, count error {:+.2}%",
        100.0 * err
    );
    assert!(err.abs() <= MAX_COUNT_ERROR, "{name}: {:+.2}%", 100.0 * err);
}

#[test]
fn oxford_hand_count() {
    check_walk("user1_hand_1506421989895.csv", 326);
}

#[test]
fn oxford_frontpocket_count() {
    check_walk("user1_frontpocket_1506422223341.csv", 327);
}

#[test]
fn oxford_bag_count() {
    check_walk("user1_bag_1506423095164.csv", 346);
}

#[test]
fn oxford_foot_switch_step_times() {
    let dir = "data/oxford-step-counter/optimisation/Samsung_Jamie_Hard_InHand_1";
    let (Some(acc), Some(switches)) = (
        shared_path(&format!("{dir}/accelerometer.csv")),
        shared_path(&format!("{dir}/stepcounter.csv")),
    ) else {
        return;
    };
    let origin = read_oxford_origin_ns(&acc).unwrap();
    let reference = read_foot_switch_steps(&switches, origin).unwrap();
    assert_eq!(reference.len(), 265);
    let detected: Vec<f64> = detect(&acc).iter().map(|s| s.t).collect();
    let m = match_steps(&detected, &reference, MATCH_TOLERANCE_S);
    let err = count_error(detected.len(), reference.len() as u64);
    println!(
        "foot switch: detected {}, reference {}, count error {:+.2}%, matched {} within ±{} s: \
         precision {:.3}, recall {:.3}, mean offset {:+.3} s",
        m.detected,
        m.reference,
        100.0 * err,
        m.matched,
        MATCH_TOLERANCE_S,
        m.precision,
        m.recall,
        m.mean_offset
    );
    assert!(
        err.abs() <= MAX_COUNT_ERROR,
        "count error {:+.2}%",
        100.0 * err
    );
    assert!(m.precision >= MIN_PRECISION, "precision {:.3}", m.precision);
    assert!(m.recall >= MIN_RECALL, "recall {:.3}", m.recall);
}
