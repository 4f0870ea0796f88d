//! End-to-end tests of `reloc-pdr eval` on small synthetic files with known errors, and its
//! behaviour on bad input (clear error naming the file, non-zero exit, no output files).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_reloc-pdr"))
}

/// Markers: one before the estimate starts (dropped), then a loop ending 0.5 m from its start.
const MARKERS: &str = "t,x,y,id\n0.5,0,0,M0\n1,0,0,M1\n2,5,0,M2\n3,5,5,M3\n4,0,0.5,M4\n";
/// Steps at the marker times, off by (0.3, 0.4), (0, 1.2), (0, 0) and (-0.5, 1.2):
/// errors 0.5, 1.2, 0, 1.3 m; RMSE sqrt((0.25 + 1.44 + 0 + 1.69) / 4) = sqrt(0.845);
/// loop error |(-0.5, 1.7) - (0, 0.5)| = 1.3 m.
const ESTIMATE: &str = "t,step,x,y,heading,step_length\n\
                        1,0,0.3,0.4,0,0.7\n2,1,5,1.2,0,0.7\n3,2,5,5,0,0.7\n4,3,-0.5,1.7,0,0.7\n";

struct Files {
    dir: tempfile::TempDir,
}

impl Files {
    fn new() -> Self {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("markers.csv"), MARKERS).unwrap();
        std::fs::write(dir.path().join("pdr.csv"), ESTIMATE).unwrap();
        Files { dir }
    }
    fn path(&self, name: &str) -> PathBuf {
        self.dir.path().join(name)
    }
}

fn run(args: &[&Path]) -> Output {
    let mut c = bin();
    c.arg("eval");
    for a in args {
        c.arg(a);
    }
    c.output().unwrap()
}

fn out_files(dir: &Path) -> Vec<String> {
    match std::fs::read_dir(dir) {
        Ok(rd) => rd
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect(),
        Err(_) => Vec::new(),
    }
}

#[test]
fn known_errors_end_to_end() {
    let f = Files::new();
    let out = f.path("out");
    let o = run(&[
        "--reference".as_ref(),
        &f.path("markers.csv"),
        "--estimate".as_ref(),
        &f.path("pdr.csv"),
        "--label".as_ref(),
        "PDR".as_ref(),
        "--out".as_ref(),
        &out,
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        stdout.contains("| PDR | **0.9192** | **1.3000** | **1.3000** |"),
        "{stdout}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let e = &json["estimates"][0];
    assert!(
        (e["rmse"].as_f64().unwrap() - 0.845f64.sqrt()).abs() < 1e-12,
        "{e}"
    );
    assert!((e["max"].as_f64().unwrap() - 1.3).abs() < 1e-12);
    assert!((e["mean"].as_f64().unwrap() - 0.75).abs() < 1e-12);
    assert!((e["median"].as_f64().unwrap() - 0.85).abs() < 1e-12);
    assert!((e["loop_error"].as_f64().unwrap() - 1.3).abs() < 1e-12);
    assert_eq!(e["n"], 4);
    assert_eq!(e["dropped"], 1);
    assert_eq!(e["label"], "PDR");
    assert_eq!(json["alignment"], "none");
    assert_eq!(json["reference"]["loop"], true);
    let mut files = out_files(&out);
    files.sort();
    assert_eq!(
        files,
        [
            "error_cdf.png",
            "error_cdf.svg",
            "error_vs_step.png",
            "error_vs_step.svg",
            "metrics.json",
            "step_errors.csv",
            "table.csv",
            "table.md",
            "table.tex",
            "trajectories.png",
            "trajectories.svg"
        ]
    );
    let csv = std::fs::read_to_string(out.join("table.csv")).unwrap();
    assert_eq!(
        csv,
        "method,RMSE(m),Max Error(m),Loop Error(m)\nPDR,0.9192,1.3000,1.3000\n"
    );
    let png = std::fs::read(out.join("trajectories.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
}

#[test]
fn mismatched_label_count_is_an_error() {
    let f = Files::new();
    let out = f.path("out");
    let o = run(&[
        "--reference".as_ref(),
        &f.path("markers.csv"),
        "--estimate".as_ref(),
        &f.path("pdr.csv"),
        "--label".as_ref(),
        "A".as_ref(),
        "--label".as_ref(),
        "B".as_ref(),
        "--out".as_ref(),
        &out,
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("2 --label for 1 --estimate"), "{err}");
    assert!(out_files(&out).is_empty());
}

#[test]
fn missing_estimate_names_the_file() {
    let f = Files::new();
    let out = f.path("out");
    let missing = f.path("nope.csv");
    let o = run(&[
        "--reference".as_ref(),
        &f.path("markers.csv"),
        "--estimate".as_ref(),
        &missing,
        "--out".as_ref(),
        &out,
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("nope.csv"), "{err}");
    assert!(out_files(&out).is_empty());
}

#[test]
fn malformed_marker_row_names_file_line_and_field() {
    let f = Files::new();
    std::fs::write(f.path("markers.csv"), "t,x,y\n1,0,0\n2,five,0\n3,5,5\n").unwrap();
    let out = f.path("out");
    let o = run(&[
        "--reference".as_ref(),
        &f.path("markers.csv"),
        "--estimate".as_ref(),
        &f.path("pdr.csv"),
        "--out".as_ref(),
        &out,
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("markers.csv:3") && err.contains("`x`") && err.contains("five"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    assert!(out_files(&out).is_empty());
}

#[test]
fn no_time_overlap_is_an_error() {
    let f = Files::new();
    let out = f.path("out");
    let o = run(&[
        "--reference".as_ref(),
        &f.path("markers.csv"),
        "--estimate".as_ref(),
        &f.path("pdr.csv"),
        "--time-offset".as_ref(),
        "100".as_ref(),
        "--out".as_ref(),
        &out,
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("estimate `pdr`") && err.contains("no reference point pairs"),
        "{err}"
    );
    assert!(out_files(&out).is_empty());
}

#[test]
fn humolire_walk_with_start_alignment() {
    let Some(walk) = reloc_pdr_core::shared_data::shared_path("data/humolire/user1/square_2x")
    else {
        return;
    };
    // A synthetic estimate in its own frame: the square's marker path rotated by 90 degrees and
    // moved, sampled at the marker times. `start` must undo the rotation and translation.
    let f = Files::new();
    let r = reloc_pdr_eval::reference::read_humolire(&walk).unwrap();
    let p0 = &r.points[0];
    let mut csv = String::from("t,step,x,y,heading,step_length\n");
    let mut prev = (0.0, 0.0);
    for (k, p) in r.points.iter().enumerate().skip(1) {
        // local frame: x_local = y - y0, y_local = -(x - x0)  (rotation by -90 degrees)
        let (x, y) = (p.y - p0.y, -(p.x - p0.x));
        let (dx, dy): (f64, f64) = (x - prev.0, y - prev.1);
        csv.push_str(&format!(
            "{},{},{x},{y},{},{}\n",
            p.t,
            k - 1,
            dy.atan2(dx),
            dx.hypot(dy)
        ));
        prev = (x, y);
    }
    std::fs::write(f.path("walk.csv"), csv).unwrap();
    let out = f.path("out");
    let o = run(&[
        "--reference".as_ref(),
        &walk,
        "--estimate".as_ref(),
        &f.path("walk.csv"),
        "--align".as_ref(),
        "start".as_ref(),
        "--out".as_ref(),
        &out,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let e = &json["estimates"][0];
    assert!(e["rmse"].as_f64().unwrap() < 1e-9, "{e}");
    assert!(
        (e["ref_from_est"]["yaw_deg"].as_f64().unwrap() - 90.0).abs() < 1e-9,
        "{e}"
    );
    assert_eq!(e["n"], 8);
    assert_eq!(json["reference"]["format"], "humolire");
}

/// A canonical IMU CSV: still at 9.81 m/s² with small alternating noise, and an upward jerk
/// (0.8 g Gaussian bump, 30 ms wide) peaking at `t_spike`.
fn imu_csv(t0: f64, rate: f64, seconds: f64, t_spike: f64) -> String {
    let mut s = String::from("t,ax,ay,az,gx,gy,gz\n");
    for k in 0..(rate * seconds) as usize {
        let t = t0 + k as f64 / rate;
        let noise = if k % 2 == 0 { 0.05 } else { -0.05 };
        let az = 9.81 + noise + 0.8 * 9.81 * (-((t - t_spike) / 0.03).powi(2)).exp();
        s.push_str(&format!("{t},0,0,{az},0,0,0\n"));
    }
    s
}

#[test]
fn tum_reference_synchronised_by_acceleration_spikes() {
    // Phone clock: spike at 2.0 s. Reference (LiDAR) clock: spike at 1003.5 s. Offset 1001.5 s.
    let f = Files::new();
    std::fs::write(f.path("phone_imu.csv"), imu_csv(0.0, 100.0, 30.0, 2.0)).unwrap();
    std::fs::write(
        f.path("lidar_imu.csv"),
        imu_csv(1000.0, 200.0, 30.0, 1003.5),
    )
    .unwrap();
    // Reference: walking along +x at 1 m/s from t = 1005 (reference clock), 10 Hz, z = 0.3.
    let mut tum = String::from("# t tx ty tz qx qy qz qw\n");
    for k in 0..=200 {
        let t = 1005.0 + k as f64 * 0.1;
        tum.push_str(&format!("{t} {} 0 0.3 0 0 0 1\n", t - 1005.0));
    }
    std::fs::write(f.path("fastlio.tum"), tum).unwrap();
    // Estimate in the phone clock: one step per 0.5 s along +x, 0.1 m to the side.
    let mut est = String::from("t,step,x,y,heading,step_length\n");
    for k in 0..36 {
        let t = 4.0 + k as f64 * 0.5;
        est.push_str(&format!("{t},{k},{},0.1,0,0.5\n", t + 1001.5 - 1005.0));
    }
    std::fs::write(f.path("pdr.csv"), est).unwrap();
    let out = f.path("out");
    let base: Vec<PathBuf> = [
        "--reference",
        "fastlio.tum",
        "--estimate",
        "pdr.csv",
        "--out",
        "out",
    ]
    .iter()
    .enumerate()
    .map(|(k, a)| {
        if k % 2 == 1 {
            f.path(a)
        } else {
            PathBuf::from(a)
        }
    })
    .collect();
    let mut args: Vec<&Path> = base.iter().map(PathBuf::as_path).collect();
    // Without the offset, the clocks do not overlap.
    let o = run(&args);
    assert_eq!(o.status.code(), Some(1));
    assert!(out_files(&out).is_empty());
    let (phone, lidar) = (f.path("phone_imu.csv"), f.path("lidar_imu.csv"));
    args.extend(["--sync-accel".as_ref(), phone.as_path()]);
    args.extend(["--sync-reference-accel".as_ref(), lidar.as_path()]);
    let o = run(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let offset = json["time_offset_s"].as_f64().unwrap();
    assert!((offset - 1001.5).abs() < 0.006, "{offset}");
    // Horizontal error: the 0.1 m side offset plus at most |offset error| x 1 m/s along track.
    let e = &json["estimates"][0];
    let rmse = e["rmse"].as_f64().unwrap();
    assert!((rmse - 0.1).abs() < 2e-4, "{e}");
    assert_eq!(json["reference"]["format"], "tum");
}

#[test]
fn association_options_of_the_other_association_are_refused() {
    let f = Files::new();
    let (out, markers, pdr) = (f.path("out"), f.path("markers.csv"), f.path("pdr.csv"));
    for (extra, needle) in [
        (
            &["--t-max-diff", "0.5"][..],
            "--t-max-diff applies to --associate nearest",
        ),
        (
            &["--associate", "nearest", "--end-hold", "2"][..],
            "--end-hold applies to --associate interpolate",
        ),
    ] {
        let mut args: Vec<&Path> = vec![
            "--reference".as_ref(),
            &markers,
            "--estimate".as_ref(),
            &pdr,
            "--out".as_ref(),
            &out,
        ];
        args.extend(extra.iter().map(Path::new));
        let o = run(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(
            !o.status.success() && err.contains(needle),
            "{extra:?}: {err}"
        );
        assert!(out_files(&out).is_empty(), "{extra:?}: output written");
    }
    // Each with its own association runs (the estimate is per step; nearest pairs the
    // markers within the tolerance).
    let o = run(&[
        "--reference".as_ref(),
        &markers,
        "--estimate".as_ref(),
        &pdr,
        "--associate".as_ref(),
        "nearest".as_ref(),
        "--t-max-diff".as_ref(),
        "0.5".as_ref(),
        "--out".as_ref(),
        &out,
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}
