//! Per-step update cost of the incremental smoother at a history of 1,000, 10,000 and 100,000
//! steps, with a fix every 3 steps of which 10% are gross outliers (5-30 m off), for both
//! models, with the solver settings `run` uses (`FusionConfig::default().smoother`).
//!
//! The history stays within `n` to `n + n / 10` states: each measured run starts from a copy of
//! the chain prefilled to `n` states and times at most `n / 10` steps (push + fix + update)
//! before starting again from a fresh copy (the copies are not timed). Criterion reports the
//! mean time of one step; a pre-pass prints the per-update median and p99 of 30,000
//! individually timed steps in the same windows, for steps with a fix and without one
//! separately, and the memory per step.

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use nalgebra::SVector;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use reloc_pdr_core::fusion::factors::{
    heading_state, HeadingStep, HeadingUnary, PositionFix, RatePrior, ScalePrior, Translation,
    YawFix,
};
use reloc_pdr_core::fusion::methods::HeadingSmoother;
use reloc_pdr_core::fusion::replay::Point2Smoother;
use reloc_pdr_core::fusion::robust::Kernel;
use reloc_pdr_core::fusion::FusionConfig;

const FIX_EVERY: usize = 3;
const OUTLIER_FRACTION: f64 = 0.1;
const STEP: f64 = 0.7;
const TIMED_STEPS: usize = 30_000;

/// A walk generator: true path along slowly turning headings, noisy PDR, noisy fixes.
#[derive(Clone)]
struct Walk {
    rng: ChaCha8Rng,
    k: usize,
    truth: [f64; 2],
    heading: f64,
}

struct Sample {
    length: f64,
    heading: f64,
    fix: Option<([f64; 2], f64)>,
}

impl Walk {
    fn new() -> Self {
        Walk {
            rng: ChaCha8Rng::seed_from_u64(7),
            k: 0,
            truth: [0.0, 0.0],
            heading: 0.0,
        }
    }
    fn next(&mut self) -> Sample {
        self.k += 1;
        if self.k.is_multiple_of(40) {
            self.heading +=
                std::f64::consts::FRAC_PI_2 * if self.rng.random::<bool>() { 1.0 } else { -1.0 };
        }
        self.truth[0] += STEP * self.heading.cos();
        self.truth[1] += STEP * self.heading.sin();
        let length = STEP * (1.0 + 0.03 * (self.rng.random::<f64>() - 0.5));
        let heading = self.heading + 0.02 * (self.rng.random::<f64>() - 0.5);
        let fix = self.k.is_multiple_of(FIX_EVERY).then(|| {
            if self.rng.random::<f64>() < OUTLIER_FRACTION {
                let r = self.rng.random_range(5.0..30.0);
                let a = self.rng.random_range(-3.1..3.1);
                (
                    [
                        self.truth[0] + r * f64::cos(a),
                        self.truth[1] + r * f64::sin(a),
                    ],
                    a,
                )
            } else {
                let n = |rng: &mut ChaCha8Rng| 0.6 * (rng.random::<f64>() - 0.5);
                (
                    [
                        self.truth[0] + n(&mut self.rng),
                        self.truth[1] + n(&mut self.rng),
                    ],
                    self.heading,
                )
            }
        });
        Sample {
            length,
            heading,
            fix,
        }
    }
}

trait Model: Clone {
    fn start() -> Self;
    fn step(&mut self, s: &Sample);
    fn len(&self) -> usize;
    fn memory(&self) -> usize;
}

fn fix_factor(z: [f64; 2], kernel: Kernel) -> PositionFix {
    PositionFix {
        z,
        sigma: [0.5, 0.5],
        kernel,
    }
}

impl Model for Point2Smoother {
    fn start() -> Self {
        let mut s = Point2Smoother::new(FusionConfig::default().smoother).unwrap();
        s.push_first(SVector::<f64, 2>::zeros()).unwrap();
        s.add_unary(0, fix_factor([0.0, 0.0], Kernel::NONE))
            .unwrap();
        s.update().unwrap();
        s
    }
    fn step(&mut self, x: &Sample) {
        let k = self
            .push(Translation {
                d: [x.length * x.heading.cos(), x.length * x.heading.sin()],
                sigma: [0.25, 0.25],
            })
            .unwrap();
        if let Some((z, _)) = x.fix {
            self.add_unary(k, fix_factor(z, Kernel::tukey(4.685)))
                .unwrap();
        }
        self.update().unwrap();
    }
    fn len(&self) -> usize {
        Point2Smoother::len(self)
    }
    fn memory(&self) -> usize {
        self.memory_bytes()
    }
}

impl Model for HeadingSmoother {
    fn start() -> Self {
        let mut s = HeadingSmoother::new(FusionConfig::default().smoother).unwrap();
        s.push_first(heading_state(0.0, 0.0)).unwrap();
        s.add_unary(
            0,
            HeadingUnary::Scale(ScalePrior {
                scale: 1.0,
                sigma: 0.1,
            }),
        )
        .unwrap();
        s.add_unary(0, HeadingUnary::Rate(RatePrior { sigma: 0.01 }))
            .unwrap();
        s.add_unary(
            0,
            HeadingUnary::Position(fix_factor([0.0, 0.0], Kernel::NONE)),
        )
        .unwrap();
        s.add_unary(
            0,
            HeadingUnary::Yaw(YawFix {
                heading: 0.0,
                yaw: 0.0,
                sigma: 0.1,
                kernel: Kernel::NONE,
            }),
        )
        .unwrap();
        s.update().unwrap();
        s
    }
    fn step(&mut self, x: &Sample) {
        let k = self
            .push(HeadingStep {
                length: x.length,
                heading: x.heading,
                sigma_along: 0.1,
                sigma_cross: 0.1,
                sigma_offset: 0.005,
                sigma_scale: 0.002,
                dt: 0.55,
                sigma_rate: 5e-5,
            })
            .unwrap();
        if let Some((z, yaw)) = x.fix {
            self.add_unary(
                k,
                HeadingUnary::Position(fix_factor(z, Kernel::tukey(4.685))),
            )
            .unwrap();
            self.add_unary(
                k,
                HeadingUnary::Yaw(YawFix {
                    heading: x.heading,
                    yaw,
                    sigma: 0.1,
                    kernel: Kernel::tukey(4.685),
                }),
            )
            .unwrap();
        }
        self.update().unwrap();
    }
    fn len(&self) -> usize {
        HeadingSmoother::len(self)
    }
    fn memory(&self) -> usize {
        self.memory_bytes()
    }
}

fn prefilled<M: Model>(n: usize, walk: &mut Walk) -> M {
    let mut m = M::start();
    while m.len() < n {
        m.step(&walk.next());
    }
    m
}

/// The longest run of steps timed from one copy of a chain prefilled to `n` states.
fn window(n: usize) -> usize {
    (n / 10).max(1)
}

/// Runs `count` steps on copies of `base` (prefilled to `n` states, `walk` positioned after
/// it), at most `window(n)` steps per copy; `time` sees each step and its sample and returns
/// what it measured. The copies are made outside the measured steps.
fn in_windows<M: Model, T>(
    base: &M,
    walk: &Walk,
    n: usize,
    count: usize,
    mut time: impl FnMut(&mut M, &Sample) -> T,
) -> Vec<T> {
    let mut out = Vec::with_capacity(count);
    while out.len() < count {
        let (mut m, mut w) = (base.clone(), walk.clone());
        for _ in 0..window(n).min(count - out.len()) {
            let s = w.next();
            out.push(time(&mut m, &s));
        }
    }
    out
}

fn median_p99(v: &mut [f64]) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], v[v.len() * 99 / 100])
}

/// Per-update median and p99 (microseconds) of individually timed steps with and without a
/// fix, history `n` to `n + window(n)`, and bytes per step.
fn report<M: Model>(name: &str, base: &M, walk: &Walk, n: usize) {
    let timed = in_windows(base, walk, n, TIMED_STEPS, |m, s| {
        let t = Instant::now();
        m.step(s);
        (s.fix.is_some(), t.elapsed().as_secs_f64() * 1e6)
    });
    let (mut with, mut without): (Vec<f64>, Vec<f64>) = (Vec::new(), Vec::new());
    for (fix, us) in timed {
        if fix {
            with.push(us);
        } else {
            without.push(us);
        }
    }
    let (wm, wp) = median_p99(&mut with);
    let (om, op) = median_p99(&mut without);
    println!(
        "{name} history {n}-{}: steps with a fix ({}) median {wm:.3} us, p99 {wp:.3} us; \
         without ({}) median {om:.3} us, p99 {op:.3} us; memory {:.0} bytes/step",
        n + window(n),
        with.len(),
        without.len(),
        base.memory() as f64 / base.len() as f64
    );
}

fn bench_model<M: Model>(c: &mut Criterion, name: &str) {
    let mut group = c.benchmark_group(format!("fusion_update/{name}"));
    group.measurement_time(Duration::from_secs(3));
    group.warm_up_time(Duration::from_millis(500));
    for n in [1_000usize, 10_000, 100_000] {
        let mut walk = Walk::new();
        let base: M = prefilled(n, &mut walk);
        report(name, &base, &walk, n);
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                in_windows(&base, &walk, n, iters as usize, |m, s| {
                    let t = Instant::now();
                    m.step(black_box(s));
                    total += t.elapsed();
                });
                total
            })
        });
    }
    group.finish();
}

fn benches(c: &mut Criterion) {
    bench_model::<Point2Smoother>(c, "paper");
    bench_model::<HeadingSmoother>(c, "heading");
}

criterion_group!(fusion, benches);
criterion_main!(fusion);
