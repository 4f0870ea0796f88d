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
    println!("method | history (steps) | updates without fix: median / p99 us | with fix: median / p99 us");
    for method in [Method::Paper, Method::Heading] {
        for steps in [1_000usize, 10_000, 100_000] {
            let stream = generate(&SyntheticConfig {
                steps,
                outlier_fraction: 0.1,
                seed: 3,
                ..SyntheticConfig::default()
            })
            .expect("synthetic stream");
            let fix_steps: std::collections::HashSet<usize> = (0..steps)
                .filter(|j| j % SyntheticConfig::default().fix_every == 0)
                .collect();
            let out = run(stream.steps, &stream.fixes, &config, &[method], false).expect("fusion");
            let m = &out.methods[0];
            // The last 10% of the walk: history between 0.9 n and n.
            let from = steps * 9 / 10;
            let (mut with, mut without) = (Vec::new(), Vec::new());
            for (j, us) in m.update_micros.iter().enumerate().skip(from) {
                if fix_steps.contains(&j) || fix_steps.contains(&(j.saturating_sub(1))) {
                    with.push(*us);
                } else {
                    without.push(*us);
                }
            }
            println!(
                "{} | {}-{} | {:.2} / {:.2} | {:.2} / {:.2}",
                method.label(),
                from,
                steps,
                percentile(&mut without.clone(), 0.5),
                percentile(&mut without, 0.99),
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
            let first = b.div_ceil(every) * every;
            let mut times = Vec::new();
            for _ in 0..20 {
                let out =
                    run(stream.steps.clone(), &fixes, &config, &[method], false).expect("fusion");
                let m = &out.methods[0];
                // A fix is attached when the next step arrives: its update is step first + 1
                // or first.
                let t = m.update_micros[first].max(m.update_micros[first + 1]);
                times.push(t);
            }
            println!(
                "{} | {outage} | {first} | {:.2}",
                method.label(),
                percentile(&mut times, 0.5)
            );
        }
    }
}
