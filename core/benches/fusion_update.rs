//! Per-step update cost of the incremental smoother at 1,000, 10,000 and 100,000 steps of
//! history, with a fix every 3 steps of which 10% are gross outliers (5-30 m off), for both
//! models. Criterion measures the mean time of one step (push + fix + update) after the chain
//! has been prefilled to the given length, with the solver settings `run` uses
//! (`FusionConfig::default().smoother`); a pre-pass also prints the per-update median and
//! p99 over 30,000 individually timed steps and the memory per step.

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

trait Model {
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

/// Per-update median and p99 (microseconds) over individually timed steps, and bytes per step.
fn report<M: Model>(name: &str, n: usize) {
    let mut walk = Walk::new();
    let mut m: M = prefilled(n, &mut walk);
    let mut micros: Vec<f64> = (0..TIMED_STEPS)
        .map(|_| {
            let s = walk.next();
            let t = Instant::now();
            m.step(&s);
            t.elapsed().as_secs_f64() * 1e6
        })
        .collect();
    micros.sort_by(f64::total_cmp);
    println!(
        "{name} history {n}: per-update median {:.3} us, p99 {:.3} us, max {:.1} us; memory {:.0} bytes/step",
        micros[micros.len() / 2],
        micros[micros.len() * 99 / 100],
        micros[micros.len() - 1],
        m.memory() as f64 / m.len() as f64
    );
}

fn bench_model<M: Model>(c: &mut Criterion, name: &str) {
    let mut group = c.benchmark_group(format!("fusion_update/{name}"));
    group.measurement_time(Duration::from_secs(3));
    group.warm_up_time(Duration::from_millis(500));
    for n in [1_000usize, 10_000, 100_000] {
        report::<M>(name, n);
        let mut walk = Walk::new();
        let mut m: M = prefilled(n, &mut walk);
        group.bench_with_input(BenchmarkId::from_parameter(n), &n, |b, _| {
            b.iter(|| {
                let s = walk.next();
                m.step(black_box(&s));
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
