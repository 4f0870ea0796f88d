//! The live pipeline (`reloc_pdr_core::live::run_live`) on a simulated `tiny` walk, with a
//! relocalizer that answers from the scenario's ground truth (a test fixture): every fix is
//! attached to its step even when the answers come back late, moving fixes to step time helps,
//! the PDR prior contains the true position, and wrong places every few photos do not pull the
//! fused trajectory. The scenario is simulated at a small image size (the fixture reads no
//! pixel), so the whole test takes seconds.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use common::groundtruth_localizer::{Truth, TruthLocalizer};
use reloc_pdr_core::fusion::{FusionConfig, FusionModel, Method};
use reloc_pdr_core::imu;
use reloc_pdr_core::live::{run_live, LiveConfig, LiveOutput, PhotoStream, PriorConfig};
use reloc_pdr_core::pdr::PdrConfig;
use reloc_pdr_core::Step;
use reloc_pdr_eval::estimate::Estimate;
use reloc_pdr_eval::evaluate::{evaluate, EvalConfig};
use reloc_pdr_eval::reference::read_tum_reference;

fn simulate_tiny(dir: &Path) -> PathBuf {
    let out = dir.join("tiny");
    let o = Command::new(env!("CARGO_BIN_EXE_reloc-pdr"))
        .args([
            "simulate",
            "--scenario",
            "tiny",
            "--seed",
            "7",
            "--size",
            "96x72",
            "--out",
        ])
        .arg(&out)
        .output()
        .expect("run reloc-pdr simulate");
    assert!(
        o.status.success(),
        "simulate failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    out
}

fn ours() -> Method {
    match FusionConfig::default().model {
        FusionModel::Paper => Method::Paper,
        FusionModel::Heading => Method::Heading,
    }
}

fn run(
    scenario: &Path,
    live: &LiveConfig,
    make: impl Fn() -> TruthLocalizer,
    workers: usize,
) -> LiveOutput {
    let recording = imu::load(&scenario.join("query/imu.csv"), None, 100.0).expect("imu");
    let (photos, camera) =
        PhotoStream::read_with_camera_json(&scenario.join("query/images.csv")).expect("photos");
    assert!(camera.is_some(), "query/camera.json is read");
    run_live(
        &recording,
        photos,
        &PdrConfig::default(),
        &FusionConfig::default(),
        &[Method::Pdr, Method::Dw, ours()],
        live,
        (0..workers).map(|_| make()).collect(),
        &mut |_| {},
    )
    .expect("run_live")
}

/// Horizontal RMSE and max error of `steps` against the phone's true trajectory.
fn errors(scenario: &Path, steps: &[Step]) -> (f64, f64) {
    let tum = scenario.join("query/groundtruth.tum");
    let reference = read_tum_reference(&tum).expect("reference");
    let est = Estimate::from_steps("est".into(), Path::new("est"), steps);
    let cfg = EvalConfig {
        end_hold_s: 0.0,
        ..EvalConfig::default()
    };
    let ev = evaluate(&reference, &[est], &cfg).expect("evaluate");
    let s = ev.results[0].stats;
    (s.rmse, s.max)
}

fn method(out: &LiveOutput, m: Method) -> &[Step] {
    &out.fusion
        .methods
        .iter()
        .find(|o| o.method == m)
        .expect("method output")
        .smoothed
}

#[test]
fn live_pipeline_with_a_ground_truth_relocalizer() {
    let dir = tempfile::tempdir().expect("tmp");
    let scenario = simulate_tiny(dir.path());
    let truth = Truth::read(&scenario);
    let fixture = |sigma: f64, delay_ms: u64, wrong_every: usize| {
        let truth = truth.clone();
        move || TruthLocalizer {
            truth: truth.clone(),
            sigma_m: sigma,
            wrong_every,
            wrong_offset_m: 8.0,
            delay: Duration::from_millis(delay_ms),
            inliers: 300,
        }
    };

    // Slow answers on two workers: PDR runs through the whole walk long before the fixes come
    // back, yet every fix is attached (none dropped as far from its step).
    let live = LiveConfig::default();
    let slow = run(&scenario, &live, fixture(0.05, 5, 0), 2);
    let st = slow.stats;
    let c = slow.fusion.summary.fixes;
    eprintln!(
        "tiny, truth fixture: {} steps, {} photos, {} jobs, {} localized; fixes {c:?}; queue wait median {:.0} ms",
        st.steps, st.photos, st.jobs, st.localized, st.queued_ms.median
    );
    assert!(st.jobs * 10 >= st.steps * 9, "a photo for most steps");
    assert_eq!(st.localized, st.jobs);
    assert_eq!(c.received, st.localized);
    assert_eq!(c.attached, st.localized, "every fix attached: {c:?}");
    assert!(st.queued_ms.max > 20.0, "answers did come back late");
    let (rmse, max) = errors(&scenario, method(&slow, ours()));
    let (pdr_rmse, _) = errors(&scenario, method(&slow, Method::Pdr));
    eprintln!("  ours {rmse:.3} m RMSE, {max:.3} m max; pdr {pdr_rmse:.3} m");
    assert!(rmse < 0.15 && max < 0.4, "ours {rmse} / {max}");

    // The same answers without delay give the same trajectory (order does not matter).
    let fast = run(&scenario, &live, fixture(0.05, 0, 0), 1);
    let (rmse_fast, _) = errors(&scenario, method(&fast, ours()));
    assert!((rmse_fast - rmse).abs() < 1e-9, "{rmse_fast} vs {rmse}");

    // Moving fixes to step time is better than leaving them at photo time.
    let unaligned = LiveConfig {
        align_fixes: false,
        ..LiveConfig::default()
    };
    let raw = run(&scenario, &unaligned, fixture(0.0, 0, 0), 1);
    let aligned = run(&scenario, &live, fixture(0.0, 0, 0), 1);
    let (e_raw, _) = errors(&scenario, method(&raw, ours()));
    let (e_al, _) = errors(&scenario, method(&aligned, ours()));
    eprintln!("  noise-free fixes: at photo time {e_raw:.3} m, moved to step time {e_al:.3} m");
    assert!(e_al < e_raw, "{e_al} vs {e_raw}");

    // The prior: the fused estimate carried forward contains the true camera position.
    let with_prior = LiveConfig {
        prior: Some(PriorConfig::default()),
        ..LiveConfig::default()
    };
    let p = run(&scenario, &with_prior, fixture(0.05, 0, 0), 1);
    let hints: Vec<_> = p.jobs.iter().filter(|j| j.prior.is_some()).collect();
    assert!(
        hints.len() * 2 >= p.jobs.len(),
        "{} of {}",
        hints.len(),
        p.jobs.len()
    );
    for j in hints {
        let h = j.prior.expect("prior");
        let c = truth.camera_at(j.photo.t).translation.vector;
        let d = (h.x - c.x).hypot(h.y - c.y);
        assert!(
            d <= h.radius,
            "photo {}: prior {d:.2} m off, radius {:.2}",
            j.photo.index,
            h.radius
        );
    }

    // Every fifth photo answers a place 8 m away: the fused trajectory does not go there.
    let wrong = run(&scenario, &live, fixture(0.05, 0, 5), 1);
    let (rmse_w, max_w) = errors(&scenario, method(&wrong, ours()));
    let (dw_w, _) = errors(&scenario, method(&wrong, Method::Dw));
    eprintln!(
        "  every 5th photo 8 m off: ours {rmse_w:.3} m RMSE, {max_w:.3} m max; dw {dw_w:.3} m"
    );
    assert!(max_w < 0.6, "ours max {max_w}");
    assert!(rmse_w < dw_w, "ours {rmse_w} vs dw {dw_w}");
}
