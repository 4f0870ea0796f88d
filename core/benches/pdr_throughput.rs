//! PDR throughput: samples per second through the streaming [`Pdr`] (single thread), on a
//! synthetic one-hour 100 Hz walk and, when `RELOC_PDR_SHARED` is set, on the humolire
//! `straight` walk repeated to one hour.
//!
//! `cargo bench -p reloc-pdr-core --bench pdr_throughput`

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use nalgebra::{UnitQuaternion, Vector3};
use reloc_pdr_core::imu::{self, ImuSample};
use reloc_pdr_core::pdr::{Pdr, PdrConfig};
use reloc_pdr_core::shared_data::shared_path;

const RATE_HZ: f64 = 100.0;
const SECONDS: f64 = 3600.0;

/// A walk at 1.8 steps/s with a slowly turning heading, a phone pitched 20° and swaying, and
/// deterministic pseudo-noise on every axis.
fn synthetic_walk() -> Vec<ImuSample> {
    let n = (SECONDS * RATE_HZ) as usize;
    let mut noise_state: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut noise = move || {
        noise_state = noise_state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((noise_state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.2
    };
    let tau = std::f64::consts::TAU;
    (0..n)
        .map(|i| {
            let t = i as f64 / RATE_HZ;
            let yaw_rate = 0.05 * (tau * t / 60.0).sin();
            let yaw = -0.05 * 60.0 / tau * (tau * t / 60.0).cos();
            let sway = 0.05 * (tau * 0.9 * t).sin();
            let world_from_body = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw)
                * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.35 + sway);
            let f_world = Vector3::new(
                0.8 * (tau * 1.8 * t + 0.5).sin(),
                0.0,
                9.81 + 2.5 * (tau * 1.8 * t).sin(),
            );
            let acc = world_from_body.inverse() * f_world;
            let gyro = world_from_body.inverse() * Vector3::new(0.0, 0.0, yaw_rate)
                + Vector3::new(0.05 * 0.9 * tau * (tau * 0.9 * t).cos(), 0.0, 0.0);
            ImuSample {
                t,
                acc: [acc.x + noise(), acc.y + noise(), acc.z + noise()],
                gyro: [gyro.x + noise(), gyro.y + noise(), gyro.z + noise()],
            }
        })
        .collect()
}

/// The humolire `straight` walk at 100 Hz, repeated (with shifted times) to one hour.
fn real_walk() -> Option<Vec<ImuSample>> {
    let path = shared_path("data/humolire/user1/straight")?;
    let rec = imu::load(&path, None, RATE_HZ).ok()?;
    let len = rec.samples.len();
    let repeats = (SECONDS * RATE_HZ / len as f64).ceil() as usize;
    let samples = &rec.samples;
    Some(
        (0..repeats * len)
            .map(|k| ImuSample {
                t: k as f64 / RATE_HZ,
                ..samples[k % len]
            })
            .collect(),
    )
}

fn run(samples: &[ImuSample]) -> usize {
    let mut pdr = Pdr::new(PdrConfig::default(), RATE_HZ, true).expect("default config");
    let mut steps = 0;
    for s in samples {
        if pdr.push(black_box(s)).is_some() {
            steps += 1;
        }
    }
    steps + pdr.finish().len()
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("pdr_throughput");
    group.sample_size(20);
    let mut inputs = vec![("synthetic_1h_100hz", synthetic_walk())];
    inputs.extend(real_walk().map(|s| ("humolire_straight_1h_100hz", s)));
    for (name, samples) in &inputs {
        group.throughput(Throughput::Elements(samples.len() as u64));
        group.bench_function(*name, |b| b.iter(|| black_box(run(samples))));
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
