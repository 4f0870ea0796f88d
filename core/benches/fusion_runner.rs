//! Per-update cost of the whole fusion method (gate, re-acquisition, smoother) on synthetic
//! streams, split the way a live user feels it:
//!
//! - updates of steps that carry a fix vs steps without one (median, p99), measured over the
//!   steps whose history (chain length when the update ran) lies in the stated window;
//! - the first fix after an outage of L steps (L = 30, 100, 300), median over repetitions.
//!
//! The history length is the chain length at the measured update, not the length a chain grew
//! to: every figure names it. Run: `cargo bench -p reloc-pdr-core --bench fusion_runner`.

use reloc_pdr_core::fusion::synthetic::{generate, SyntheticConfig};
use reloc_pdr_core::fusion::{run, Fix, FusionConfig, Method};

fn percentile(v: &mut [f64], p: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        return f64::NAN;
    }
    let rank = ((p * v.len() as f64).ceil() as usize).clamp(1, v.len());
    v[rank - 1]
}

fn main() {
    let config = FusionConfig::default();
    println!(
        "method | history (steps) | updates without fix (n): median / p99 us | with fix (n): median / p99 us"
    );
    for method in [Method::Paper, Method::Heading] {
        for steps in [1_000usize, 10_000, 100_000] {
            let stream = generate(&SyntheticConfig {
                steps,
                outlier_fraction: 0.1,
                seed: 3,
                ..SyntheticConfig::default()
            })
            .expect("synthetic stream");
            let out = run(stream.steps, &stream.fixes, &config, &[method], false).expect("fusion");
            let m = &out.methods[0];
            // The last 10% of the walk: history between 0.9 n and n.
            let from = steps * 9 / 10;
            let (mut with, mut without) = (Vec::new(), Vec::new());
            for (us, &(step, had_fix)) in m.update_micros.iter().zip(&m.update_steps) {
                if step < from {
                    continue;
                }
                if had_fix {
                    with.push(*us);
                } else {
                    without.push(*us);
                }
            }
            println!(
                "{} | {}-{} | ({}) {:.2} / {:.2} | ({}) {:.2} / {:.2}",
                method.label(),
                from,
                steps,
                without.len(),
                percentile(&mut without.clone(), 0.5),
                percentile(&mut without, 0.99),
                with.len(),
                percentile(&mut with.clone(), 0.5),
                percentile(&mut with, 0.99),
            );
        }
    }
    println!("method | outage L (steps) | history at the first fix after it | first fix update: median us (20 runs)");
    for method in [Method::Paper, Method::Heading] {
        for outage in [30usize, 100, 300] {
            let steps = 1_000 + outage;
            let stream = generate(&SyntheticConfig {
                steps,
                seed: 4,
                ..SyntheticConfig::default()
            })
            .expect("synthetic stream");
            let every = SyntheticConfig::default().fix_every;
            let (a, b) = (500, 500 + outage);
            let fixes: Vec<Fix> = stream
                .fixes
                .iter()
                .enumerate()
                .filter(|(k, _)| {
                    let j = k * every;
                    j < a || j >= b
                })
                .map(|(_, f)| *f)
                .collect();
            let mut times = Vec::new();
            let mut first = 0;
            for _ in 0..20 {
                let out =
                    run(stream.steps.clone(), &fixes, &config, &[method], false).expect("fusion");
                let m = &out.methods[0];
                // The first update after the outage that carried a fix.
                let (i, &(step, _)) = m
                    .update_steps
                    .iter()
                    .enumerate()
                    .find(|(_, &(step, had_fix))| had_fix && step >= b)
                    .expect("a fix after the outage");
                first = step + 1;
                times.push(m.update_micros[i]);
            }
            println!(
                "{} | {outage} | {first} | {:.2}",
                method.label(),
                percentile(&mut times, 0.5)
            );
        }
    }
}
