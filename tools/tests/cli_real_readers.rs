//! The real-data readers through the CLI (issue 8, figure 5), on small synthetic files written
//! here: a GetSensorData log with every line type a field log carries goes through `run` (the
//! other types skipped and counted per type), and `eval --align start` on a reference that
//! begins 60 s into the walk anchors the estimate at that time.

use std::f64::consts::TAU;
use std::path::Path;
use std::process::{Command, Output};

use reloc_pdr_core::trajectory::read_trajectory_csv;

/// GetSensorData IMU rate (Hz) and walk length (s): 100 s, so that 60 s in the walker is far
/// from the start.
const RATE: f64 = 50.0;
const SECONDS: f64 = 100.0;
const CADENCE: f64 = 1.8;

/// The other line types of a field log and how many of each the log holds.
const OTHER_TYPES: [(&str, &str, usize); 10] = [
    ("MAGN", "12.5;-3.1;40.2;3", 5),
    ("POSI", "1;40.31;-3.48;0;0", 2),
    ("WIFI", "eduroam;00:11:22:33:44:55;2412;-70", 7),
    ("BLE4", "12:34:56:78:9A:BC;-80;-59;ibeacon", 3),
    ("GNSS", "40.3;-3.4;650;10;12;0;0;3;4", 4),
    ("LIGH", "250;0", 6),
    ("SOUN", "0.02;-60;0", 1),
    ("PROX", "5;0", 2),
    ("PRES", "1013.2;0", 8),
    ("AHRS", "0.1;0.2;0.3;0;0;0;3", 9),
];

fn reloc_pdr(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_reloc-pdr"))
        .args(args)
        .output()
        .unwrap()
}

fn ok(o: &Output) -> String {
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{stderr}");
    stderr
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A GetSensorData log of a straight walk: ACCE with a vertical bump per step at `CADENCE`,
/// GYRO at rest, the other types interleaved (each `count` times, spread over the walk), blank
/// lines, comments and trailing `;`.
fn write_getsensordata(path: &Path) {
    let mut log = String::from(
        "% LogFile created by the 'GetSensorData' App for Android.\n% Phone used: synthetic\n%\n",
    );
    let n = (SECONDS * RATE) as usize;
    for i in 0..n {
        let t = i as f64 / RATE;
        // The app receives each sample 5 ms after the sensor took it.
        let (app, sensor) = (t + 0.005, t);
        let az = 9.81 + 2.5 * (TAU * CADENCE * t).sin();
        log.push_str(&format!("ACCE;{app:.4};{sensor:.4};0.0;0.0;{az:.5};3\n"));
        log.push_str(&format!("GYRO;{app:.4};{sensor:.4};0.0;0.0;0.0;3;\n"));
        for (k, (tag, body, count)) in OTHER_TYPES.iter().enumerate() {
            if i % (n / count) == k {
                log.push_str(&format!("{tag};{app:.4};{sensor:.4};{body}\n"));
            }
        }
        if i % 1000 == 17 {
            log.push('\n');
        }
    }
    std::fs::write(path, log).unwrap();
}

/// Linear interpolation of the trajectory CSV positions at `t`.
fn at(points: &[(f64, [f64; 2])], t: f64) -> [f64; 2] {
    let j = points.partition_point(|p| p.0 <= t);
    let ((ta, a), (tb, b)) = (points[j - 1], points[j]);
    let w = (t - ta) / (tb - ta);
    [a[0] + w * (b[0] - a[0]), a[1] + w * (b[1] - a[1])]
}

#[test]
fn getsensordata_log_with_every_line_type_and_a_reference_starting_60_s_in() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("walk.txt");
    write_getsensordata(&log);
    let est = dir.path().join("pdr.csv");

    // 1. The log loads through `run`; every other type is skipped and counted.
    let stderr = ok(&reloc_pdr(&[
        "-v",
        "run",
        "--imu",
        s(&log),
        "--out",
        s(&est),
    ]));
    let total: usize = OTHER_TYPES.iter().map(|t| t.2).sum();
    let mut sorted = OTHER_TYPES.to_vec();
    sorted.sort_by_key(|t| t.0);
    let per_type: Vec<String> = sorted.iter().map(|t| format!("{} {}", t.0, t.2)).collect();
    let expected = format!(
        "skipped {total} lines of other types ({})",
        per_type.join(", ")
    );
    println!("GetSensorData: {expected}");
    assert!(stderr.contains(&expected), "{stderr}");
    let steps = read_trajectory_csv(&est).unwrap();
    let expected_steps = SECONDS * CADENCE;
    println!(
        "GetSensorData: {} steps ({expected_steps:.0} walked)",
        steps.len()
    );
    assert!(
        (steps.len() as f64 - expected_steps).abs() < 0.05 * expected_steps,
        "{} steps",
        steps.len()
    );

    // 2. A marker reference that begins 60 s into the walk: the estimate's own path from
    // t = 60 s, rotated by 30 degrees and moved. `--align start` must anchor the estimate at
    // t = 60 s (not at its origin, ~60 s of walking earlier), so every marker is matched.
    let points: Vec<(f64, [f64; 2])> = steps.iter().map(|p| (p.t, [p.x, p.y])).collect();
    let anchor = at(&points, 60.0);
    let (sin, cos) = 30f64.to_radians().sin_cos();
    let mut markers = String::from("t,x,y\n");
    for t in [60.0, 66.0, 72.0, 80.0, 90.0] {
        let p = at(&points, t);
        let (dx, dy) = (p[0] - anchor[0], p[1] - anchor[1]);
        markers.push_str(&format!(
            "{t},{},{}\n",
            5.0 + cos * dx - sin * dy,
            -3.0 + sin * dx + cos * dy
        ));
    }
    let reference = dir.path().join("markers.csv");
    std::fs::write(&reference, markers).unwrap();
    let out = dir.path().join("eval");
    ok(&reloc_pdr(&[
        "eval",
        "--reference",
        s(&reference),
        "--estimate",
        s(&est),
        "--align",
        "start",
        "--out",
        s(&out),
    ]));
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    let e = &json["estimates"][0];
    let f = |v: &serde_json::Value| v.as_f64().unwrap();
    let walked = anchor[0].hypot(anchor[1]);
    println!(
        "eval --align start, reference from t = 60 s ({walked:.1} m from the origin): \
         RMSE {:.2e} m, max {:.2e} m over {} markers, yaw {:.6} deg",
        f(&e["rmse"]),
        f(&e["max"]),
        e["n"],
        f(&e["ref_from_est"]["yaw_deg"])
    );
    assert!(
        walked > 50.0,
        "the walker is only {walked} m from the start at 60 s"
    );
    assert_eq!(e["n"], 5);
    assert!(e["max"].as_f64().unwrap() < 1e-6, "{e}");
    assert!(
        (e["ref_from_est"]["yaw_deg"].as_f64().unwrap() - 30.0).abs() < 1e-6,
        "{e}"
    );
}
