//! The canonical IMU CSV through the public entry point `imu::load`: bad input gives an error
//! naming the file, the 1-based line and the field; a written file loads back unchanged.

use std::path::{Path, PathBuf};

use reloc_pdr_core::imu::{
    detect_format, load, write_imu_csv, ImuFormat, ImuSample, CSV_HEADER, DEFAULT_RATE_HZ,
};
use reloc_pdr_core::Error;

const GOOD_ROWS: &str = "0.00,0.1,0.2,9.8,0.01,0.02,0.03\n0.01,0.1,0.2,9.8,0.01,0.02,0.03\n";

fn write(dir: &Path, body: &str) -> PathBuf {
    let p = dir.join("imu.csv");
    std::fs::write(&p, body).unwrap();
    p
}

/// Loads `body` as a canonical CSV (format detected) and returns the error message.
fn load_err(body: &str) -> (Error, String) {
    let d = tempfile::tempdir().unwrap();
    let p = write(d.path(), body);
    let e = load(&p, None, DEFAULT_RATE_HZ).unwrap_err();
    let msg = e.to_string();
    assert!(
        msg.contains("imu.csv"),
        "the message must name the file: {msg}"
    );
    (e, msg)
}

#[test]
fn missing_file_is_io_naming_the_path() {
    for format in [None].into_iter().chain(ImuFormat::ALL.map(Some)) {
        let e = load(Path::new("/nonexistent/walk.csv"), format, DEFAULT_RATE_HZ).unwrap_err();
        assert!(matches!(e, Error::Io { .. }), "{e}");
        assert!(e.to_string().contains("/nonexistent/walk.csv"), "{e}");
    }
}

#[test]
fn non_numeric_field() {
    let (e, msg) = load_err(&format!(
        "{CSV_HEADER}\n{GOOD_ROWS}0.02,0.1,abc,9.8,0,0,0\n"
    ));
    assert!(matches!(e, Error::Parse { line: 4, .. }), "{msg}");
    assert!(
        msg.contains("imu.csv:4") && msg.contains("`ay`") && msg.contains("abc"),
        "{msg}"
    );
}

#[test]
fn wrong_column_count() {
    let (e, msg) = load_err(&format!("{CSV_HEADER}\n{GOOD_ROWS}0.02,0.1,0.2,9.8,0,0\n"));
    assert!(matches!(e, Error::Parse { line: 4, .. }), "{msg}");
    assert!(
        msg.contains("imu.csv:4") && msg.contains("`row`") && msg.contains("found 6"),
        "{msg}"
    );
    let (_, msg) = load_err(&format!("{CSV_HEADER}\n0.0,1,2,3,4,5,6,7\n{GOOD_ROWS}"));
    assert!(
        msg.contains("imu.csv:2") && msg.contains("found 8"),
        "{msg}"
    );
}

#[test]
fn non_increasing_t() {
    let (e, msg) = load_err(&format!(
        "{CSV_HEADER}\n{GOOD_ROWS}0.01,0.1,0.2,9.8,0,0,0\n"
    ));
    assert!(matches!(e, Error::Parse { line: 4, .. }), "{msg}");
    assert!(
        msg.contains("imu.csv:4") && msg.contains("`t`") && msg.contains("strictly"),
        "{msg}"
    );
    let (_, msg) = load_err(&format!(
        "{CSV_HEADER}\n{GOOD_ROWS}0.005,0.1,0.2,9.8,0,0,0\n"
    ));
    assert!(msg.contains("imu.csv:4") && msg.contains("`t`"), "{msg}");
}

#[test]
fn nan_and_inf_values() {
    let (e, msg) = load_err(&format!(
        "{CSV_HEADER}\n{GOOD_ROWS}0.02,0.1,0.2,9.8,NaN,0,0\n"
    ));
    assert!(matches!(e, Error::Parse { line: 4, .. }), "{msg}");
    assert!(
        msg.contains("imu.csv:4") && msg.contains("`gx`") && msg.contains("finite"),
        "{msg}"
    );
    let (_, msg) = load_err(&format!("{CSV_HEADER}\n0.0,inf,0.2,9.8,0,0,0\n{GOOD_ROWS}"));
    assert!(msg.contains("imu.csv:2") && msg.contains("`ax`"), "{msg}");
}

#[test]
fn empty_file() {
    let d = tempfile::tempdir().unwrap();
    let p = write(d.path(), "");
    // Detection cannot tell an empty file's format; the CSV reader says it is empty.
    let e = load(&p, None, DEFAULT_RATE_HZ).unwrap_err();
    assert!(
        matches!(e, Error::Invalid { .. }) && e.to_string().contains("empty"),
        "{e}"
    );
    let e = load(&p, Some(ImuFormat::Csv), DEFAULT_RATE_HZ).unwrap_err();
    assert!(matches!(e, Error::Invalid { .. }), "{e}");
    assert!(
        e.to_string().contains("imu.csv") && e.to_string().contains("empty"),
        "{e}"
    );
}

#[test]
fn header_only_and_too_few_samples() {
    let (e, msg) = load_err(&format!("{CSV_HEADER}\n"));
    assert!(
        matches!(e, Error::Invalid { .. }) && msg.contains("0 samples"),
        "{msg}"
    );
    let (e, msg) = load_err(&format!("{CSV_HEADER}\n0.0,0.1,0.2,9.8,0,0,0\n"));
    assert!(
        matches!(e, Error::Invalid { .. }) && msg.contains("1 samples"),
        "{msg}"
    );
}

#[test]
fn wrong_header_is_a_parse_error_on_its_line() {
    let d = tempfile::tempdir().unwrap();
    let p = write(
        d.path(),
        &format!("# comment\nt,ax,ay,az,gx,gy\n{GOOD_ROWS}"),
    );
    let e = load(&p, Some(ImuFormat::Csv), DEFAULT_RATE_HZ)
        .unwrap_err()
        .to_string();
    assert!(e.contains("imu.csv:2") && e.contains("`header`"), "{e}");
}

#[test]
fn undetectable_file_names_it() {
    let (e, msg) = load_err("time;x;y;z\n1;2;3;4\n");
    assert!(matches!(e, Error::Invalid { .. }), "{msg}");
    assert!(
        msg.contains("cannot detect") && msg.contains("line 1"),
        "{msg}"
    );
    let d = tempfile::tempdir().unwrap();
    let e = detect_format(d.path()).unwrap_err().to_string();
    assert!(e.contains("accelerometer-calibrated.txt"), "{e}");
}

/// A synthetic walk-like signal on a 100 Hz grid, times k / 100 exactly.
fn synthetic(n: usize) -> Vec<ImuSample> {
    (0..n)
        .map(|k| {
            let t = k as f64 / 100.0;
            let phase = 2.0 * std::f64::consts::PI * 1.8 * t;
            ImuSample {
                t,
                acc: [
                    0.3 * phase.sin(),
                    0.1 * phase.cos(),
                    9.81 + 1.5 * phase.sin(),
                ],
                gyro: [0.01, -0.02, 0.2 * (0.1 * t).sin()],
            }
        })
        .collect()
}

#[test]
fn write_then_load_round_trips() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("sim/imu.csv");
    let samples = synthetic(2_000);
    write_imu_csv(&p, &samples).unwrap();
    let text = std::fs::read_to_string(&p).unwrap();
    assert_eq!(text.lines().next(), Some(CSV_HEADER));
    assert_eq!(detect_format(&p).unwrap(), ImuFormat::Csv);
    let r = load(&p, None, 100.0).unwrap();
    assert_eq!(r.rate_hz, 100.0);
    assert!(r.has_gyro && r.gaps.is_empty());
    assert_eq!(r.source, p);
    assert_eq!(r.samples.len(), samples.len());
    for (a, b) in r.samples.iter().zip(&samples) {
        assert_eq!(a.t, b.t);
        for j in 0..3 {
            assert!((a.acc[j] - b.acc[j]).abs() < 1e-12, "{a:?} {b:?}");
            assert!((a.gyro[j] - b.gyro[j]).abs() < 1e-12, "{a:?} {b:?}");
        }
    }
}

#[test]
fn write_rejects_bad_samples_and_leaves_no_file() {
    let d = tempfile::tempdir().unwrap();
    let p = d.path().join("imu.csv");
    let mut samples = synthetic(10);
    samples[5].t = samples[4].t;
    assert!(matches!(
        write_imu_csv(&p, &samples),
        Err(Error::Invalid { .. })
    ));
    samples = synthetic(10);
    samples[3].acc[1] = f64::NAN;
    assert!(matches!(
        write_imu_csv(&p, &samples),
        Err(Error::Invalid { .. })
    ));
    assert!(!p.exists());
    assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 0);
}

#[test]
fn irregular_csv_is_resampled() {
    // 200 Hz input with jitter, loaded at 100 Hz: a linear signal stays exact.
    let d = tempfile::tempdir().unwrap();
    let mut body = format!("{CSV_HEADER}\n");
    for k in 0..400 {
        let t = 10.0 + k as f64 * 0.005 + if k % 2 == 0 { 0.0 } else { 0.001 };
        body.push_str(&format!("{t},{},{},9.8,0,0,{}\n", 2.0 * t, -t, 0.5 * t));
    }
    let p = write(d.path(), &body);
    let r = load(&p, None, 100.0).unwrap();
    assert_eq!(r.samples.len(), 200);
    assert!((r.samples[0].t - 10.0).abs() < 1e-12);
    for s in &r.samples {
        assert!((s.acc[0] - 2.0 * s.t).abs() < 1e-9 && (s.gyro[2] - 0.5 * s.t).abs() < 1e-9);
    }
}
