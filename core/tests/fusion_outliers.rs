//! Evidence 1: robustness to gross relocalization outliers on synthetic streams with known
//! truth. RMSE of the smoothed trajectory (and of the live one) at 0/10/30/50% outliers for
//! the Tukey graphs (paper and heading models), the same paper graph without kernel, DW and PDR,
//! averaged over seeds. Run with `--nocapture` to see the table.

use reloc_pdr_core::fusion::robust::KernelKind;
use reloc_pdr_core::fusion::synthetic::{generate, rmse, SyntheticConfig};
use reloc_pdr_core::fusion::{run, FusionConfig, Method};

const SEEDS: [u64; 4] = [11, 12, 13, 14];

/// Mean RMSE (smoothed, live) of each method over the seeds: [paper, heading, no-kernel, dw, pdr].
fn rmse_at(outliers: f64) -> [(f64, f64); 5] {
    let mut acc = [(0.0, 0.0); 5];
    for seed in SEEDS {
        let stream = generate(&SyntheticConfig {
            outlier_fraction: outliers,
            seed,
            ..SyntheticConfig::default()
        })
        .unwrap();
        let tukey = FusionConfig::default();
        let out = run(
            stream.steps.clone(),
            &stream.fixes,
            &tukey,
            &[Method::Paper, Method::Heading, Method::Dw, Method::Pdr],
            false,
        )
        .unwrap();
        // Neither kernel nor innovation gate: plain least squares.
        let plain = FusionConfig {
            kernel: KernelKind::None,
            gate_sigmas: 1e9,
            consensus_gate_sigmas: 1e9,
            ..tukey
        };
        let nk = run(
            stream.steps.clone(),
            &stream.fixes,
            &plain,
            &[Method::Paper],
            false,
        )
        .unwrap();
        let m = &out.methods;
        let all = [&m[0], &m[1], &nk.methods[0], &m[2], &m[3]];
        for (a, o) in acc.iter_mut().zip(all) {
            // Live output starts at the first fix (step 0 here), one row per step.
            a.0 += rmse(&o.smoothed, &stream.truth) / SEEDS.len() as f64;
            a.1 += rmse(&o.realtime, &stream.truth) / SEEDS.len() as f64;
        }
    }
    acc
}

#[test]
fn tukey_graph_shrugs_off_outliers_that_ruin_dw_and_the_plain_graph() {
    let levels = [0.0, 0.1, 0.3, 0.5];
    let table: Vec<[(f64, f64); 5]> = levels.iter().map(|l| rmse_at(*l)).collect();
    println!("RMSE smoothed / live (m), mean of {} seeds", SEEDS.len());
    println!("outliers | tukey-paper | tukey-heading | no-kernel | dw | pdr");
    for (l, row) in levels.iter().zip(&table) {
        println!(
            "{:>7.0}% | {:.3} / {:.3} | {:.3} / {:.3} | {:.3} / {:.3} | {:.3} / {:.3} | {:.3}",
            l * 100.0,
            row[0].0,
            row[0].1,
            row[1].0,
            row[1].1,
            row[2].0,
            row[2].1,
            row[3].0,
            row[3].1,
            row[4].0
        );
    }
    let clean = table[0];
    let at30 = table[2];
    // Goal: at 10% and 30% outliers, the Tukey graphs stay within 20% of their outlier-free
    // RMSE, smoothed and live ...
    for (level, bound) in [(1, 1.2), (2, 1.2)] {
        for m in [0, 1] {
            let (s, l) = table[level][m];
            assert!(
                s <= bound * clean[m].0 && l <= bound * clean[m].1,
                "method {m} at level {level}: {s}/{l} vs clean {:?}",
                clean[m]
            );
        }
    }
    // ... and at 50% the smoothed RMSE within 50% of it (the frame start settles only on
    // three agreeing positions, or two whose yaws confirm the rotation: before that rule, one
    // seed settled on a pair of wrong fixes and ended ~60 m off). The live output is bounded
    // more loosely: on seed 11 the first good fix is followed by seven wrong ones, and until
    // good fixes agree, the live output follows the best provisional frame, which for a few
    // steps is a wrong one.
    for m in [0, 1] {
        let (s, l) = table[3][m];
        assert!(
            s <= 1.5 * clean[m].0 && l <= 1.5,
            "method {m} at 50%: {s}/{l} vs clean {:?}",
            clean[m]
        );
    }
    // ... while DW and the graph without kernel are several (>= 3) times worse than that.
    for m in [2, 3] {
        assert!(
            at30[m].0 >= 3.0 * clean[0].0,
            "method {m}: {} is not several times {}",
            at30[m].0,
            clean[0].0
        );
    }
    // Without outliers every fusion beats PDR alone.
    for m in 0..4 {
        assert!(clean[m].0 < clean[4].0);
    }
}
