//! The IMU readers on the shared real recordings (skipped when `RELOC_PDR_SHARED` is unset):
//! humolire walks (Ghaoui et al. 2023, CC BY 4.0) and Oxford Step Counter walks (CC BY 4.0).

use reloc_pdr_core::imu::{
    detect_format, load, read_raw, ImuFormat, ImuRecording, DEFAULT_RATE_HZ,
};
use reloc_pdr_core::shared_data::shared_path;

/// Mean |acc| over the recording, m/s².
fn mean_acc_norm(r: &ImuRecording) -> f64 {
    let sum: f64 = r
        .samples
        .iter()
        .map(|s| s.acc.iter().map(|v| v * v).sum::<f64>().sqrt())
        .sum();
    sum / r.samples.len() as f64
}

/// Mean |gyro| over the recording, rad/s.
fn mean_gyro_norm(r: &ImuRecording) -> f64 {
    let sum: f64 = r
        .samples
        .iter()
        .map(|s| s.gyro.iter().map(|v| v * v).sum::<f64>().sqrt())
        .sum();
    sum / r.samples.len() as f64
}

fn duration(r: &ImuRecording) -> f64 {
    r.samples.last().unwrap().t - r.samples[0].t
}

fn check_uniform(r: &ImuRecording) {
    let dt = 1.0 / r.rate_hz;
    for w in r.samples.windows(2) {
        assert!(
            (w[1].t - w[0].t - dt).abs() < 1e-9,
            "grid step {}",
            w[1].t - w[0].t
        );
    }
}

/// (walk, raw accelerometer rows, raw gyroscope rows, first grid time s (gyro start), grid
/// samples): all as observed; README: square_2x 81 s, straight 164 s; weinberg_1f 168 s.
const HUMOLIRE: [(&str, usize, usize, f64, usize); 3] = [
    ("square_2x", 33_992, 33_961, 0.112, 8_124),
    ("straight", 68_584, 68_553, 0.107, 16_400),
    ("weinberg_1f", 70_443, 70_414, 0.126, 16_844),
];

#[test]
fn humolire_walks_load_at_100_hz() {
    for (walk, acc_rows, gyro_rows, t0, n) in HUMOLIRE {
        let Some(dir) = shared_path(&format!("data/humolire/user1/{walk}")) else {
            return;
        };
        assert_eq!(detect_format(&dir).unwrap(), ImuFormat::Humolire);
        // Every data row is kept: no duplicate or backward sensor timestamps in these files.
        let raw = read_raw(&dir, ImuFormat::Humolire).unwrap();
        assert_eq!(raw.acc.len(), acc_rows, "{walk}");
        assert_eq!(raw.gyro.as_ref().unwrap().len(), gyro_rows, "{walk}");
        let raw_rate = (raw.acc.len() - 1) as f64 / (raw.acc[raw.acc.len() - 1].t - raw.acc[0].t);
        assert!(
            (raw_rate - 418.0).abs() < 2.0,
            "{walk}: raw rate {raw_rate}"
        );

        let r = load(&dir, None, DEFAULT_RATE_HZ).unwrap();
        assert_eq!(r.rate_hz, DEFAULT_RATE_HZ);
        assert!(r.has_gyro);
        assert!(r.gaps.is_empty(), "{walk}: {:?}", r.gaps);
        check_uniform(&r);
        // The grid keeps the sensor clock (shared with references.txt), from the later start.
        assert!(
            (r.samples[0].t - t0).abs() < 1e-9,
            "{walk}: {}",
            r.samples[0].t
        );
        assert_eq!(r.samples.len(), n, "{walk}");
        let g = mean_acc_norm(&r);
        assert!((g - 9.78).abs() < 0.05, "{walk}: mean |acc| {g}");
        let w = mean_gyro_norm(&r);
        assert!(w > 0.3 && w < 0.6, "{walk}: mean |gyro| {w}");
    }
}

#[test]
fn humolire_durations_match_the_readme() {
    for (walk, secs) in [
        ("square_2x", 81.0),
        ("straight", 164.0),
        ("weinberg_1f", 168.4),
    ] {
        let Some(dir) = shared_path(&format!("data/humolire/user1/{walk}")) else {
            return;
        };
        let r = load(&dir, Some(ImuFormat::Humolire), DEFAULT_RATE_HZ).unwrap();
        assert!(
            (duration(&r) - secs).abs() < 0.5,
            "{walk}: {}",
            duration(&r)
        );
    }
}

/// (file, raw rows, grid samples, duration s): as observed (README: ~200 s each; 145 s).
const OXFORD: [(&str, usize, usize, f64); 4] = [
    ("user1_hand_1506421989895.csv", 19_405, 19_399, 193.98),
    (
        "user1_frontpocket_1506422223341.csv",
        19_311,
        19_222,
        192.21,
    ),
    ("user1_bag_1506423095164.csv", 20_605, 20_575, 205.74),
    (
        "optimisation/Samsung_Jamie_Hard_InHand_1/accelerometer.csv",
        14_537,
        14_537,
        145.36,
    ),
];

#[test]
fn oxford_walks_load_without_gyro() {
    for (file, rows, n, secs) in OXFORD {
        let Some(path) = shared_path(&format!("data/oxford-step-counter/{file}")) else {
            return;
        };
        assert_eq!(detect_format(&path).unwrap(), ImuFormat::Oxford);
        let raw = read_raw(&path, ImuFormat::Oxford).unwrap();
        assert_eq!(raw.acc.len(), rows, "{file}");
        assert!(raw.gyro.is_none());
        let raw_rate = (rows - 1) as f64 / raw.acc[rows - 1].t;
        assert!(
            (raw_rate - 100.0).abs() < 1.0,
            "{file}: raw rate {raw_rate}"
        );

        let r = load(&path, None, DEFAULT_RATE_HZ).unwrap();
        assert!(!r.has_gyro);
        assert!(r.samples.iter().all(|s| s.gyro == [0.0; 3]));
        assert!(r.gaps.is_empty(), "{file}: {:?}", r.gaps);
        check_uniform(&r);
        assert_eq!(r.samples[0].t, 0.0);
        assert_eq!(r.samples.len(), n, "{file}");
        assert!(
            (duration(&r) - secs).abs() < 0.01,
            "{file}: {}",
            duration(&r)
        );
        let g = mean_acc_norm(&r);
        assert!(g > 9.5 && g < 11.5, "{file}: mean |acc| {g}");
    }
}

#[test]
fn resampling_at_another_rate() {
    let Some(dir) = shared_path("data/humolire/user1/square_2x") else {
        return;
    };
    let r = load(&dir, None, 50.0).unwrap();
    assert_eq!(r.rate_hz, 50.0);
    assert_eq!(r.samples.len(), 4_062);
    check_uniform(&r);
}
