//! Throughput of the IMU input layer: resampling raw streams (in memory), and reading +
//! resampling whole files (canonical CSV, humolire folder), in raw samples per second.

use std::path::Path;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use reloc_pdr_core::imu::{
    load, read_raw, resample, write_imu_csv, ImuFormat, ImuSample, RawImu, RawSample,
    ResampleConfig,
};
use reloc_pdr_core::shared_data::shared_path;

/// Raw samples per stream: about 40 min at 418 Hz.
const RAW_SAMPLES: usize = 1_000_000;
/// Samples in the file benchmarks: about 8 min at 418 Hz.
const FILE_SAMPLES: usize = 200_000;

/// A humolire-like irregular stream (~418 Hz, 2-3 ms steps).
fn stream(n: usize, offset: f64) -> Vec<RawSample> {
    let mut t = offset;
    (0..n)
        .map(|k| {
            t += if k % 5 < 3 { 0.002 } else { 0.003 };
            let p = t * 11.3;
            RawSample {
                t,
                v: [p.sin(), p.cos(), 9.8 + 0.5 * p.sin()],
            }
        })
        .collect()
}

fn bench_resample(c: &mut Criterion) {
    let raw = RawImu {
        source: "bench".into(),
        acc: stream(RAW_SAMPLES, 0.0),
        gyro: Some(stream(RAW_SAMPLES, 0.001)),
    };
    let mut group = c.benchmark_group("imu_resample");
    group.throughput(Throughput::Elements(2 * RAW_SAMPLES as u64));
    group.sample_size(20);
    group.bench_function("418Hz_to_100Hz_acc_gyro", |b| {
        b.iter(|| resample(&raw, &ResampleConfig::default()).map(|r| r.samples.len()))
    });
    group.finish();
}

fn write_humolire(dir: &Path) {
    let header = "x\n\nAll values are in SI units.\nhttp://x\n\n\
                  elapsed-time-system elapsed-time-sensor x y z\n";
    for (name, offset) in [
        ("accelerometer-calibrated.txt", 0.0),
        ("gyroscope-calibrated.txt", 0.001),
    ] {
        let mut text = header.to_owned();
        for s in stream(FILE_SAMPLES, offset) {
            let [x, y, z] = s.v;
            text.push_str(&format!("{:.3} {:.3} {x} {y} {z}\n", s.t + 0.001, s.t));
        }
        std::fs::write(dir.join(name), text).expect("write bench file");
    }
}

fn bench_load(c: &mut Criterion) {
    let dir = tempfile::tempdir().expect("temp dir");
    let csv = dir.path().join("imu.csv");
    let samples: Vec<ImuSample> = stream(FILE_SAMPLES, 0.0)
        .into_iter()
        .map(|s| ImuSample {
            t: s.t,
            acc: s.v,
            gyro: s.v,
        })
        .collect();
    write_imu_csv(&csv, &samples).expect("write bench csv");
    let humolire = dir.path().join("walk");
    std::fs::create_dir_all(&humolire).expect("bench folder");
    write_humolire(&humolire);

    let mut group = c.benchmark_group("imu_load");
    group.sample_size(10);
    for (path, format) in [(&csv, ImuFormat::Csv), (&humolire, ImuFormat::Humolire)] {
        // Raw samples: one row per sample in the CSV, one row per stream in humolire.
        let rows = match format {
            ImuFormat::Humolire => 2 * FILE_SAMPLES,
            _ => FILE_SAMPLES,
        };
        group.throughput(Throughput::Elements(rows as u64));
        group.bench_with_input(BenchmarkId::from_parameter(format), path, |b, p| {
            b.iter(|| load(p, Some(format), 100.0).map(|r| r.samples.len()))
        });
    }
    group.finish();
}

/// Loading the shared real recordings (only with `RELOC_PDR_SHARED` set), in raw rows per
/// second.
fn bench_real(c: &mut Criterion) {
    let walks = [
        (
            "humolire_straight",
            "data/humolire/user1/straight",
            ImuFormat::Humolire,
        ),
        (
            "oxford_hand",
            "data/oxford-step-counter/user1_hand_1506421989895.csv",
            ImuFormat::Oxford,
        ),
    ];
    let mut group = c.benchmark_group("imu_load_real");
    group.sample_size(20);
    for (name, relative, format) in walks {
        let Some(path) = shared_path(relative) else {
            return;
        };
        let raw = read_raw(&path, format).expect("shared recording");
        let rows = raw.acc.len() + raw.gyro.as_ref().map_or(0, Vec::len);
        group.throughput(Throughput::Elements(rows as u64));
        group.bench_function(name, |b| {
            b.iter(|| load(&path, None, 100.0).map(|r| r.samples.len()))
        });
    }
    group.finish();
}

criterion_group!(benches, bench_resample, bench_load, bench_real);
criterion_main!(benches);
