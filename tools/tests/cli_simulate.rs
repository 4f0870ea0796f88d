//! `reloc-pdr simulate` from the command line: a small run of `tiny`, a user world file, and
//! bad input (unknown scenario, malformed world file, bad size) failing clearly without output.

use std::path::Path;
use std::process::{Command, Output};

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_reloc-pdr"))
        .args(args)
        .output()
        .expect("run reloc-pdr")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn tiny_at_a_small_size_writes_the_scenario() {
    let dir = tempfile::tempdir().expect("tmp");
    let out = dir.path().join("tiny");
    let o = run(&[
        "simulate",
        "--scenario",
        "tiny",
        "--seed",
        "2",
        "--size",
        "96x72",
        "--out",
        out.to_str().expect("utf8"),
    ]);
    assert!(o.status.success(), "simulate failed: {}", stderr(&o));
    let summary = String::from_utf8_lossy(&o.stdout);
    assert!(summary.contains("mapping images"), "{summary}");
    for f in [
        "scenario.json",
        "world/tags.csv",
        "query/imu.csv",
        "query/images.csv",
        "mapping/colmap/images.txt",
    ] {
        assert!(out.join(f).is_file(), "missing {f}");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("scenario.json")).expect("json"))
            .expect("parse");
    assert_eq!(json["intrinsics"]["width"], 96);
    assert_eq!(json["seed"], 2);
}

#[test]
fn print_world_round_trips_through_world_file() {
    let dir = tempfile::tempdir().expect("tmp");
    let o = run(&[
        "simulate",
        "--scenario",
        "tiny",
        "--out",
        "unused",
        "--print-world",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let world_file = dir.path().join("my_world.json");
    std::fs::write(&world_file, &o.stdout).expect("write world");
    let out = dir.path().join("mine");
    let o = run(&[
        "simulate",
        "--world",
        world_file.to_str().expect("utf8"),
        "--size",
        "64x48",
        "--out",
        out.to_str().expect("utf8"),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(out.join("scenario.json").is_file());
}

fn assert_fails_without_output(args: &[&str], out: &Path, expect: &str) {
    let o = run(args);
    assert_eq!(
        o.status.code(),
        Some(1),
        "expected exit code 1: {}",
        stderr(&o)
    );
    let err = stderr(&o);
    assert!(err.contains(expect), "stderr `{err}` lacks `{expect}`");
    assert!(!out.exists(), "output folder created on failure");
}

#[test]
fn bad_input_fails_clearly_and_writes_nothing() {
    let dir = tempfile::tempdir().expect("tmp");
    let out = dir.path().join("never");
    let out_s = out.to_str().expect("utf8");
    assert_fails_without_output(
        &["simulate", "--scenario", "moon", "--out", out_s],
        &out,
        "unknown scenario `moon`",
    );
    let missing = dir.path().join("missing.json");
    assert_fails_without_output(
        &[
            "simulate",
            "--world",
            missing.to_str().expect("utf8"),
            "--out",
            out_s,
        ],
        &out,
        "missing.json",
    );
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, "{\n  \"name\": \"x\",\n  \"route\": 5\n}\n").expect("write");
    assert_fails_without_output(
        &[
            "simulate",
            "--world",
            bad.to_str().expect("utf8"),
            "--out",
            out_s,
        ],
        &out,
        "line 3",
    );
    assert_fails_without_output(&["simulate", "--out", out_s], &out, "--scenario");
    let o = run(&[
        "simulate",
        "--scenario",
        "tiny",
        "--size",
        "10x5000",
        "--out",
        out_s,
    ]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("16..=8192"), "{}", stderr(&o));
    assert!(!out.exists());
}

/// The built-in `tiny` world as JSON, edited by `edit`, written to `dir/name`.
fn edited_world(dir: &Path, name: &str, edit: impl Fn(&mut serde_json::Value)) -> String {
    let o = run(&["simulate", "--scenario", "tiny", "--print-world"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mut world: serde_json::Value = serde_json::from_slice(&o.stdout).expect("world json");
    edit(&mut world);
    let path = dir.join(name);
    std::fs::write(&path, serde_json::to_string_pretty(&world).expect("json")).expect("write");
    path.to_str().expect("utf8").to_owned()
}

/// A degenerate world file fails with exit 1, naming the file and the field, writing nothing.
fn assert_bad_world(name: &str, field: &str, edit: impl Fn(&mut serde_json::Value)) {
    let dir = tempfile::tempdir().expect("tmp");
    let world = edited_world(dir.path(), name, edit);
    let out = dir.path().join("never");
    let args = [
        "simulate",
        "--world",
        &world,
        "--size",
        "32x24",
        "--out",
        out.to_str().expect("utf8"),
    ];
    assert_fails_without_output(&args, &out, name);
    assert_fails_without_output(&args, &out, field);
}

#[test]
fn route_with_two_identical_points_names_file_and_field() {
    assert_bad_world("same_points.json", "route.waypoints: points 1 and 2", |w| {
        let p = w["route"]["waypoints"][1].clone();
        w["route"]["waypoints"][2] = p;
    });
}

#[test]
fn zero_length_corridor_names_file_and_field() {
    assert_bad_world("flat_corridor.json", "corridors[0].path", |w| {
        w["corridors"][0]["path"] = serde_json::json!([[2.0, 1.0], [2.0, 1.0]]);
    });
}

#[test]
fn one_point_occluder_path_names_file_and_field() {
    assert_bad_world("lonely_occluder.json", "occluders[0].path", |w| {
        w["occluders"][0]["path"] = serde_json::json!([[1.0, 1.0]]);
    });
}

#[test]
fn non_empty_out_is_refused_and_force_clears_an_earlier_scenario() {
    let dir = tempfile::tempdir().expect("tmp");
    let out = dir.path().join("scn");
    let out_s = out.to_str().expect("utf8");
    let base = [
        "simulate",
        "--scenario",
        "tiny",
        "--size",
        "32x24",
        "--out",
        out_s,
    ];
    std::fs::create_dir_all(out.join("mapping/images")).expect("mkdir");
    let stale = out.join("mapping/images/99999.png");
    std::fs::write(&stale, b"stale").expect("write");
    let o = run(&base);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("not empty"), "{}", stderr(&o));
    assert!(stderr(&o).contains("--force"), "{}", stderr(&o));
    assert!(stale.is_file() && !out.join("scenario.json").exists());
    let mut forced = base.to_vec();
    forced.push("--force");
    let o = run(&forced);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!stale.exists(), "stale image mixed into the new scenario");
    let n_map = std::fs::read_dir(out.join("mapping/images"))
        .expect("dir")
        .count();
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("scenario.json")).expect("json"))
            .expect("parse");
    assert_eq!(n_map as u64, json["mapping_images"].as_u64().expect("n"));
    // Anything that is not a scenario entry is never cleared.
    std::fs::write(out.join("thesis.tex"), b"precious").expect("write");
    let o = run(&forced);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("thesis.tex"), "{}", stderr(&o));
    assert!(out.join("thesis.tex").is_file());
}
