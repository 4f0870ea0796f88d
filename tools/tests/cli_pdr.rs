//! `reloc-pdr run` and `reloc-pdr calibrate` end to end: on a synthetic walk with known truth
//! written as a canonical IMU CSV, and on the shared humolire walks (skipped when
//! `RELOC_PDR_SHARED` is unset).

use std::f64::consts::TAU;
use std::path::Path;
use std::process::{Command, Output};

use reloc_pdr_core::imu::{write_imu_csv, ImuSample};
use reloc_pdr_core::pdr::PdrConfig;
use reloc_pdr_core::shared_data::shared_path;
use reloc_pdr_core::trajectory::{read_trajectory_csv, read_tum};

const RATE: f64 = 100.0;
const CADENCE: f64 = 1.8;
const SECONDS: f64 = 40.0;
/// Walking speed of the synthetic walk along world +x, m/s.
const SPEED: f64 = 1.3;

fn reloc_pdr(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_reloc-pdr"))
        .args(args)
        .output()
        .unwrap()
}

fn ok(output: &Output) -> String {
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(output.status.success(), "failed: {stderr}");
    String::from_utf8_lossy(&output.stdout).into_owned()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `run --imu imu --out out`, which must succeed; its stderr.
fn run_ok_stderr(imu: &Path, out: &Path) -> String {
    let output = reloc_pdr(&["run", "--imu", s(imu), "--out", s(out)]);
    ok(&output);
    String::from_utf8_lossy(&output.stderr).into_owned()
}

/// Writes 20 s of a flat walk at `RATE`, one `line(i, t, a_z)` per sample.
fn write_walk_lines(path: &Path, line: impl Fn(usize, f64, f64) -> String) {
    let text: String = (0..(20.0 * RATE) as usize)
        .map(|i| {
            let t = i as f64 / RATE;
            line(i, t, 9.81 + 2.5 * (TAU * CADENCE * t).sin())
        })
        .collect();
    std::fs::write(path, text).unwrap();
}

/// A phone held flat walking straight: vertical specific force g + 2.5 sin(2π f t), no rotation.
fn write_synthetic_walk(path: &Path) {
    let n = (SECONDS * RATE) as usize;
    let samples: Vec<ImuSample> = (0..n)
        .map(|i| {
            let t = i as f64 / RATE;
            ImuSample {
                t,
                acc: [0.0, 0.0, 9.81 + 2.5 * (TAU * CADENCE * t).sin()],
                gyro: [0.0; 3],
            }
        })
        .collect();
    write_imu_csv(path, &samples).unwrap();
}

#[test]
fn run_writes_trajectory_csv_and_tum() {
    let dir = tempfile::tempdir().unwrap();
    let imu = dir.path().join("walk.csv");
    write_synthetic_walk(&imu);
    let (out, tum) = (dir.path().join("traj.csv"), dir.path().join("traj.tum"));
    let output = reloc_pdr(&["run", "--imu", s(&imu), "--out", s(&out), "--tum", s(&tum)]);
    ok(&output);
    let stderr = String::from_utf8_lossy(&output.stderr);
    let steps = read_trajectory_csv(&out).unwrap();
    // Peaks of the sinusoid at (0.25 + k) / f within 40 s: 72.
    assert_eq!(steps.len(), 72);
    assert!(stderr.contains("72 steps"), "{stderr}");
    let poses = read_tum(&tum).unwrap();
    assert_eq!(poses.len(), steps.len());
    for (p, st) in poses.iter().zip(&steps) {
        assert!((p.t - st.t).abs() < 1e-6);
        assert!((p.position.x - st.x).abs() < 1e-6 && (p.position.y - st.y).abs() < 1e-6);
        assert_eq!(p.position.z, 0.0);
    }
}

#[test]
fn print_config_round_trips_through_config() {
    let dir = tempfile::tempdir().unwrap();
    let default_text = ok(&reloc_pdr(&["run", "--print-config"]));
    let parsed = PdrConfig::from_toml(&default_text).unwrap();
    assert_eq!(parsed, PdrConfig::default());
    // A changed config printed back through --config gives the same text and values.
    let cfg = dir.path().join("cfg.toml");
    std::fs::write(
        &cfg,
        default_text.replace("delta_min = 0.4", "delta_min = 0.55"),
    )
    .unwrap();
    let printed = ok(&reloc_pdr(&["run", "--config", s(&cfg), "--print-config"]));
    let back = PdrConfig::from_toml(&printed).unwrap();
    assert_eq!(back.step_detection.delta_min, 0.55);
    let cfg2 = dir.path().join("cfg2.toml");
    std::fs::write(&cfg2, &printed).unwrap();
    assert_eq!(
        ok(&reloc_pdr(&["run", "--config", s(&cfg2), "--print-config"])),
        printed
    );
}

#[test]
fn run_rejects_an_invalid_config_before_work() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("bad.toml");
    std::fs::write(&cfg, "[step_length]\nk = -1\n").unwrap();
    let out = dir.path().join("traj.csv");
    let output = reloc_pdr(&[
        "run",
        "--imu",
        s(&cfg),
        "--config",
        s(&cfg),
        "--out",
        s(&out),
    ]);
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(!output.status.success());
    assert!(
        stderr.contains("bad.toml") && stderr.contains("step_length.k"),
        "{stderr}"
    );
    assert!(!out.exists());
}

#[test]
fn calibrate_on_markers_fits_k_and_run_accepts_the_config() {
    let dir = tempfile::tempdir().unwrap();
    let imu = dir.path().join("walk.csv");
    write_synthetic_walk(&imu);
    // Markers every 5 s along +x at the walking speed, from 5 s to 35 s: 39 m known.
    let markers = dir.path().join("markers.csv");
    let mut text = String::from("t,x,y,id\n");
    for k in 1..=7 {
        let t = 5.0 * k as f64;
        text += &format!("{t},{},0,m{k}\n", SPEED * t);
    }
    std::fs::write(&markers, text).unwrap();
    let cfg = dir.path().join("k.toml");
    let stdout = ok(&reloc_pdr(&[
        "calibrate",
        "--imu",
        s(&imu),
        "--reference",
        s(&markers),
        "--out-config",
        s(&cfg),
        "--fit",
        "length",
    ]));
    assert!(
        stdout.contains("K = ") && stdout.contains("39.00 m"),
        "{stdout}"
    );
    let config = PdrConfig::load(&cfg).unwrap();
    // 54 steps (1.8/s over 30 s) cover 39 m: each step is 39/54 m long.
    let steps_in_span = 54.0;
    let step_len = 39.0 / steps_in_span;
    let out = dir.path().join("traj.csv");
    ok(&reloc_pdr(&[
        "run",
        "--imu",
        s(&imu),
        "--config",
        s(&cfg),
        "--out",
        s(&out),
    ]));
    let steps = read_trajectory_csv(&out).unwrap();
    for st in &steps[1..] {
        assert!((st.step_length - step_len).abs() < 1e-3, "{st:?}");
    }
    assert!(config.step_length.k > 0.0);
}

#[test]
fn humolire_walk_runs_and_calibration_reproduces_the_known_length() {
    let Some(walk) = shared_path("data/humolire/user1/weinberg_1f") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("k.toml");
    let stdout = ok(&reloc_pdr(&[
        "calibrate",
        "--imu",
        s(&walk),
        "--reference",
        s(&walk),
        "--out-config",
        s(&cfg),
    ]));
    // The local fit (the default of `calibrate`): K from the scales of the similarities between
    // consecutive markers; larger than the length fit where the route turns between markers.
    println!("{stdout}");
    let local = PdrConfig::load(&cfg).unwrap().step_length.k;
    let stdout = ok(&reloc_pdr(&[
        "calibrate",
        "--imu",
        s(&walk),
        "--reference",
        s(&walk),
        "--out-config",
        s(&cfg),
        "--fit",
        "length",
    ]));
    println!("{stdout}");
    let fitted = PdrConfig::load(&cfg).unwrap();
    // The shipped default K is the local fit on this walk (the fits are one pass: the step
    // length is linear in K, so refitting from the default K gives it back).
    assert!(
        (local - PdrConfig::default().step_length.k).abs() < 1e-4,
        "{local}"
    );
    assert!(local > fitted.step_length.k, "{local}");
    let (out, tum) = (dir.path().join("traj.csv"), dir.path().join("traj.tum"));
    let output = reloc_pdr(&[
        "run",
        "--imu",
        s(&walk),
        "--config",
        s(&cfg),
        "--out",
        s(&out),
        "--tum",
        s(&tum),
    ]);
    ok(&output);
    let steps = read_trajectory_csv(&out).unwrap();
    assert_eq!(read_tum(&tum).unwrap().len(), steps.len());
    assert!(steps.len() > 250, "{} steps", steps.len());
    // All steps lie within the marker span of this walk (168 s), so the calibrated PDR length
    // equals the 218.94 m marker path.
    let distance: f64 = steps.iter().map(|st| st.step_length).sum();
    assert!((distance - 218.94).abs() < 1.0, "{distance} m");
    assert!(steps
        .iter()
        .all(|st| st.heading.is_finite() && st.step_length > 0.2));
}

#[test]
fn recording_without_gyro_warns_and_keeps_heading_zero() {
    // Oxford layout: header-less `timestamp_ns,accx,accy,accz,steps_app,steps_groundtruth,
    // steps_hw`, 100 Hz, accelerometer only.
    let dir = tempfile::tempdir().unwrap();
    let imu = dir.path().join("oxford.csv");
    write_walk_lines(&imu, |i, _, az| {
        format!(
            "{},0.1,0.2,{az},0,0,0\n",
            1_000_000_000_000u64 + i as u64 * 10_000_000
        )
    });
    let out = dir.path().join("traj.csv");
    let stderr = run_ok_stderr(&imu, &out);
    assert!(
        stderr.contains("no gyroscope") && stderr.contains("heading"),
        "{stderr}"
    );
    let steps = read_trajectory_csv(&out).unwrap();
    assert_eq!(steps.len(), 36);
    assert!(steps.iter().all(|st| st.heading == 0.0 && st.y == 0.0));
}

#[test]
fn gyroscope_cut_short_warns_what_is_dropped() {
    // GetSensorData log: 20 s of accelerometer, the gyroscope only for its first 0.3 s
    // (too short for a step).
    let dir = tempfile::tempdir().unwrap();
    let imu = dir.path().join("log.txt");
    write_walk_lines(&imu, |_, t, az| {
        let gyro = if t < 0.3 {
            format!("GYRO;{t};{t};0;0;0;3\n")
        } else {
            String::new()
        };
        format!("ACCE;{t};{t};0.1;0.2;{az};3\n{gyro}")
    });
    let out = dir.path().join("traj.csv");
    let stderr = run_ok_stderr(&imu, &out);
    assert!(
        stderr.contains("share only 0.000..0.290 s") && stderr.contains("19.7 s of accelerometer"),
        "{stderr}"
    );
    assert!(stderr.contains("0 steps, 0.0 m walked"), "{stderr}");
    // A complete recording has no such warning.
    let full = dir.path().join("walk.csv");
    write_synthetic_walk(&full);
    assert!(!run_ok_stderr(&full, &out).contains("share only"));
}
