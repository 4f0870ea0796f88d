//! `reloc-pdr demo` on bad input: each case exits 1 before any stage runs, says what is wrong and
//! leaves no report behind. (The whole chain is exercised by `cli_run_map` on `tiny`; a corridor
//! demo takes tens of minutes and is a documented command, not a test.)

use std::path::Path;
use std::process::{Command, Output};

fn demo(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_reloc-pdr"))
        .arg("demo")
        .args(args)
        .output()
        .expect("run reloc-pdr")
}

fn assert_refused(out: &Output, needle: &str, report: &Path) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "stderr: {stderr}");
    assert!(stderr.contains(needle), "`{needle}` not in: {stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(!report.exists(), "the report folder was created");
}

#[test]
fn a_scenario_dir_that_is_no_finished_scenario_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("not-a-scenario");
    std::fs::create_dir(&empty).unwrap();
    let report = dir.path().join("report");
    let out = demo(&[
        "--scenario",
        "tiny",
        "--scenario-dir",
        empty.to_str().unwrap(),
        "--out",
        report.to_str().unwrap(),
    ]);
    assert_refused(&out, "not a finished `tiny` scenario", &report);
}

#[test]
fn a_map_without_its_scenario_is_refused_by_the_parser() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("report");
    let out = demo(&["--map", "m.db", "--out", report.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2), "clap's usage error");
    assert!(String::from_utf8_lossy(&out.stderr).contains("--scenario-dir"));
    assert!(!report.exists());
}
