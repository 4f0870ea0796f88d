//! `reloc-pdr run` on bad input: each case exits non-zero, names the file (and the line and
//! field where there is one), does not panic and leaves no output file behind.

use std::path::{Path, PathBuf};
use std::process::Command;

const HEADER: &str = "t,ax,ay,az,gx,gy,gz";
const GOOD_ROW: &str = "0,0.1,9.8,0.2,0.01,0,0";

struct Case {
    _dir: tempfile::TempDir,
    imu: PathBuf,
    out: PathBuf,
}

/// A folder with `imu.csv` holding `text` (unless `None`), and the `--out` path.
fn case(text: Option<&str>) -> Case {
    let dir = tempfile::tempdir().unwrap();
    let imu = dir.path().join("imu.csv");
    if let Some(text) = text {
        std::fs::write(&imu, text).unwrap();
    }
    let out = dir.path().join("traj.csv");
    Case {
        imu,
        out,
        _dir: dir,
    }
}

/// Rows of a valid 100 Hz canonical CSV with `bad` substituted for row `bad_at` (0-based).
fn csv_with(bad_at: usize, bad: &str) -> String {
    let mut text = format!("{HEADER}\n");
    for i in 0..10 {
        if i == bad_at {
            text += bad;
        } else {
            text += &GOOD_ROW.replacen('0', &format!("{:.2}", i as f64 / 100.0), 1);
        }
        text.push('\n');
    }
    text
}

/// Runs `run --imu --out` and checks the common expectations; returns stderr.
fn run_fails(c: &Case) -> String {
    let output = Command::new(env!("CARGO_BIN_EXE_reloc-pdr"))
        .args(["run", "--imu"])
        .arg(&c.imu)
        .arg("--out")
        .arg(&c.out)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&output.stderr).into_owned();
    assert!(!output.status.success(), "exit status {:?}", output.status);
    assert_eq!(output.status.code(), Some(1), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(
        stderr.contains(&c.imu.display().to_string()),
        "file not named: {stderr}"
    );
    assert!(!c.out.exists(), "the output file was written");
    assert_no_temp_files(c.out.parent().unwrap());
    stderr
}

fn assert_no_temp_files(dir: &Path) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let name = entry.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!name.contains("traj.csv"), "left over: {name}");
    }
}

#[test]
fn missing_file() {
    let c = case(None);
    let stderr = run_fails(&c);
    assert!(stderr.contains("no such file"), "{stderr}");
}

#[test]
fn non_numeric_field() {
    // Row 3 of the data is line 5 of the file (header is line 1).
    let c = case(Some(&csv_with(3, "0.03,0.1,abc,0.2,0.01,0,0")));
    let stderr = run_fails(&c);
    assert!(
        stderr.contains(":5:") && stderr.contains("`ay`"),
        "{stderr}"
    );
    assert!(stderr.contains("abc"), "{stderr}");
}

#[test]
fn wrong_column_count() {
    let c = case(Some(&csv_with(2, "0.02,0.1,9.8,0.2,0.01,0")));
    let stderr = run_fails(&c);
    assert!(
        stderr.contains(":4:") && stderr.contains("columns"),
        "{stderr}"
    );
}

#[test]
fn non_increasing_timestamps() {
    let c = case(Some(&csv_with(4, "0.03,0.1,9.8,0.2,0.01,0,0")));
    let stderr = run_fails(&c);
    assert!(stderr.contains(":6:") && stderr.contains("`t`"), "{stderr}");
    assert!(stderr.contains("increase"), "{stderr}");
}

#[test]
fn nan_value() {
    let c = case(Some(&csv_with(6, "0.06,0.1,9.8,NaN,0.01,0,0")));
    let stderr = run_fails(&c);
    assert!(
        stderr.contains(":8:") && stderr.contains("`az`"),
        "{stderr}"
    );
    assert!(stderr.contains("NaN"), "{stderr}");
}

#[test]
fn empty_file() {
    // An empty file has no line to name: the message names the file and says it is empty.
    let c = case(Some(""));
    let stderr = run_fails(&c);
    assert!(stderr.contains("empty"), "{stderr}");
}
