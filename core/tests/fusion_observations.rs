//! Evidence 5: bad input in OBS.csv. Malformed rows are errors naming file, line and field;
//! unusable rows (NaN, non-unit quaternions) and fixes before the first step, after the last or
//! far from any step are dropped, warned about and counted; nothing panics.

use std::path::Path;

use reloc_pdr_core::fusion::observations::{read_observations, write_observations};
use reloc_pdr_core::fusion::{run, Fix, FusionConfig, Method};
use reloc_pdr_core::{Error, Step};

const HEADER: &str = "t,x,y,z,qw,qx,qy,qz,inliers";
/// A level camera looking along +x (world-from-camera, OpenCV axes).
const LEVEL_X: &str = "0.5,-0.5,0.5,-0.5";

fn write(dir: &Path, body: &str) -> std::path::PathBuf {
    let p = dir.join("obs.csv");
    std::fs::write(&p, format!("{HEADER}\n{body}")).unwrap();
    p
}

fn parse_error(body: &str) -> (usize, String) {
    let dir = tempfile::tempdir().unwrap();
    parse_error_of(&write(dir.path(), body))
}

/// Line and field of the parse error reading `p` gives (it must give one, naming `p`).
fn parse_error_of(p: &Path) -> (usize, String) {
    match read_observations(p).unwrap_err() {
        Error::Parse {
            path, line, field, ..
        } => {
            assert_eq!(path, p);
            (line, field)
        }
        other => panic!("expected a parse error, got {other}"),
    }
}

#[test]
fn malformed_rows_are_errors_naming_line_and_field() {
    let good = format!("1.0,2,3,0,{LEVEL_X},100\n");
    assert_eq!(
        parse_error(&format!("{good}2.0,abc,3,0,{LEVEL_X},100\n")),
        (3, "x".into())
    );
    assert_eq!(
        parse_error(&format!("{good}2.0,2,3,0,{LEVEL_X}\n")),
        (3, "row".into())
    );
    assert_eq!(
        parse_error(&format!("{good}2.0,2,3,0,{LEVEL_X},-4\n")),
        (3, "inliers".into())
    );
    assert_eq!(
        parse_error(&format!("{good}2.0,2,3,0,{LEVEL_X},12.5\n")),
        (3, "inliers".into())
    );
    assert_eq!(
        parse_error(&format!("{good}0.5,2,3,0,{LEVEL_X},100\n")),
        (3, "t".into())
    );
    // Blank lines (which the csv reader skips) still count.
    assert_eq!(
        parse_error(&format!("{good}\n\r\n2.0,abc,3,0,{LEVEL_X},100\n")),
        (5, "x".into())
    );
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("obs.csv");
    std::fs::write(&p, "t,x,y,qw,qx,qy,qz,inliers\n").unwrap();
    let e = read_observations(&p).unwrap_err().to_string();
    assert!(e.contains(":1:") && e.contains("header"), "{e}");
    let missing = read_observations(&dir.path().join("none.csv")).unwrap_err();
    assert!(matches!(missing, Error::Io { .. }));
}

#[test]
fn the_optional_sigma_column_is_read_written_and_checked() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("obs.csv");
    std::fs::write(
        &p,
        format!("{HEADER},sigma_m\n1.0,2,3,0,{LEVEL_X},100,0.012\n2.0,2,3,0,{LEVEL_X},90,\n"),
    )
    .unwrap();
    let obs = read_observations(&p).unwrap();
    assert_eq!(obs.fixes[0].position_sigma_m, Some(0.012));
    assert_eq!(obs.fixes[1].position_sigma_m, None);
    let q = dir.path().join("back.csv");
    write_observations(&q, &obs.fixes).unwrap();
    let back = read_observations(&q).unwrap();
    assert_eq!(back.fixes, obs.fixes);
    // Without the column (the older layout) there is no sigma.
    let old = write(dir.path(), &format!("1.0,2,3,0,{LEVEL_X},100\n"));
    assert_eq!(
        read_observations(&old).unwrap().fixes[0].position_sigma_m,
        None
    );
    for (bad, why) in [
        ("-0.1", "negative"),
        ("abc", "text"),
        ("0", "zero"),
        ("NaN", "NaN"),
    ] {
        std::fs::write(
            &p,
            format!("{HEADER},sigma_m\n1.0,2,3,0,{LEVEL_X},100,{bad}\n"),
        )
        .unwrap();
        assert_eq!(parse_error_of(&p), (2, "sigma_m".into()), "{why}");
    }
    // A row without the sigma field in a file that has the column.
    std::fs::write(&p, format!("{HEADER},sigma_m\n1.0,2,3,0,{LEVEL_X},100\n")).unwrap();
    assert_eq!(parse_error_of(&p), (2, "row".into()));
    // An unknown extra column is a header error.
    std::fs::write(&p, format!("{HEADER},sigma_m,extra\n")).unwrap();
    let e = read_observations(&p).unwrap_err().to_string();
    assert!(e.contains(":1:") && e.contains("optional"), "{e}");
}

#[test]
fn nan_and_non_unit_quaternions_are_dropped_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(
        dir.path(),
        &format!(
            "1.0,2,3,0,{LEVEL_X},100\n\
             2.0,NaN,3,0,{LEVEL_X},100\n\
             3.0,2,3,0,1,1,0,0,100\n\
             4.0,2,3,0,0,0,0,0,100\n\
             5.0,2,3,0,0.50025,-0.50025,0.50025,-0.50025,100\n\
             6.0,2,inf,0,{LEVEL_X},100\n"
        ),
    );
    let obs = read_observations(&p).unwrap();
    let lines: Vec<usize> = obs.dropped.iter().map(|d| d.line).collect();
    assert_eq!(lines, vec![3, 4, 5, 7]);
    assert!(obs.dropped[0].reason.contains("`x`"));
    assert!(obs.dropped[1].reason.contains("quaternion"));
    // The near-unit quaternion (norm 1.0005) is normalised and kept; yaw along +x.
    assert_eq!(obs.fixes.len(), 2);
    assert!(obs.fixes[1].camera_yaw.unwrap().abs() < 1e-9);
    // Written fixes read back identically.
    let q = dir.path().join("back.csv");
    write_observations(&q, &obs.fixes).unwrap();
    let back = read_observations(&q).unwrap();
    assert_eq!(back.fixes.len(), 2);
    assert!((back.fixes[0].x - 2.0).abs() < 1e-12 && back.dropped.is_empty());
}

fn steps(n: usize) -> Vec<Step> {
    (0..n)
        .map(|k| Step {
            t: 10.0 + 0.5 * k as f64,
            step: k,
            x: 0.7 * (k + 1) as f64,
            y: 0.0,
            heading: 0.0,
            step_length: 0.7,
        })
        .collect()
}

fn fix(t: f64, x: f64, inliers: u32) -> Fix {
    Fix {
        t,
        x,
        y: 0.0,
        camera_yaw: Some(0.0),
        inliers,
        position_sigma_m: None,
    }
}

#[test]
fn fixes_outside_the_walk_are_dropped_and_reported_not_panicking() {
    let s = steps(20);
    let fixes = vec![
        fix(1.0, 0.0, 100),   // long before the first step
        fix(10.05, 0.7, 100), // the anchor
        fix(12.0, 3.5, 10),   // unreliable
        fix(13.0, 5.0, 100),
        fix(40.0, 9.0, 100), // long after the last step
    ];
    let config = FusionConfig::default();
    let out = run(
        s.clone(),
        &fixes,
        &config,
        &[Method::Paper, Method::Heading, Method::Dw],
        false,
    )
    .unwrap();
    let c = out.summary.fixes;
    assert_eq!(c.received, 5);
    assert_eq!(c.before_first_step, 1);
    assert_eq!(c.after_last_step, 1);
    assert_eq!(c.unreliable, 1);
    assert_eq!(c.attached, 2);
    for m in &out.methods {
        assert_eq!(m.smoothed.len(), 20);
        assert!((m.smoothed[0].x - 0.7).abs() < 0.05, "{:?}", m.method);
    }
    // A gap between steps wider than the interval drops the fix between them.
    let mut gappy = steps(10);
    for st in gappy.iter_mut().skip(5) {
        st.t += 20.0;
    }
    let out = run(
        gappy,
        &[fix(10.05, 0.7, 100), fix(22.0, 3.0, 100)],
        &config,
        &[Method::Paper],
        false,
    )
    .unwrap();
    assert_eq!(out.summary.fixes.far_from_steps, 1);
    // No reliable fix at all: a clear error, no panic.
    let e = run(s, &[fix(12.0, 1.0, 5)], &config, &[Method::Paper], false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no reliable fix"), "{e}");
    // No step at all.
    let e = run(Vec::new(), &fixes, &config, &[Method::Paper], false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("no PDR step"), "{e}");
}
