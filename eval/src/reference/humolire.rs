//! humolire reference folder (Ghaoui et al., IEEE Sensors J. 2023): `keypoints.json` holds the
//! marker positions in metres in the building's 2-D frame (`starting_position`, `count`, then
//! `"0"`..`"N-1"` with `x`, `y`); `references.txt` has 6 header lines, then one line per marker
//! pass whose first field is the time (seconds from the start of the record, the IMU clock) at
//! which marker k, in order, was reached.
//!
//! The start position counts as a reference point too, at t = 0 s (the start of the record,
//! which is where the IMU clock starts): the walker stands there when the recording begins.

use std::io::BufRead;
use std::path::Path;

use reloc_pdr_core::io::{open_text, parse_f64, read_text};
use serde_json::Value;

use super::{RefPoint, Reference, ReferenceFormat};
use crate::error::{EvalError, Result};

/// Name of the marker position file in a humolire folder.
pub const KEYPOINTS_FILE: &str = "keypoints.json";
/// Name of the marker pass times file in a humolire folder.
pub const REFERENCES_FILE: &str = "references.txt";
/// Number of header lines of `references.txt`.
pub const REFERENCES_HEADER_LINES: usize = 6;
/// Time given to the start position: the start of the record, seconds.
pub const START_TIME_S: f64 = 0.0;

/// Reads a humolire folder: the start position at t = 0 followed by one point per marker pass.
///
/// # Errors
/// I/O errors; [`EvalError::Json`] naming the missing/malformed key; parse errors naming the line
/// of `references.txt`; `Invalid` when the number of passes differs from `count`.
pub fn read_humolire(dir: &Path) -> Result<Reference> {
    let kp_path = dir.join(KEYPOINTS_FILE);
    let text = read_text(&kp_path)?;
    let json: Value = serde_json::from_str(&text).map_err(|e| EvalError::Json {
        path: kp_path.clone(),
        field: "document".into(),
        message: format!("line {}: {e}", e.line()),
    })?;
    let json_err = |field: &str, message: &str| EvalError::Json {
        path: kp_path.clone(),
        field: field.to_owned(),
        message: message.to_owned(),
    };
    let xy = |key: &str| -> Result<(f64, f64)> {
        let obj = json.get(key).ok_or_else(|| json_err(key, "missing"))?;
        let coord = |c: &str| {
            obj.get(c)
                .and_then(Value::as_f64)
                .filter(|v| v.is_finite())
                .ok_or_else(|| json_err(&format!("{key}.{c}"), "missing or not a finite number"))
        };
        Ok((coord("x")?, coord("y")?))
    };
    let count = json
        .get("count")
        .and_then(Value::as_u64)
        .ok_or_else(|| json_err("count", "missing or not a non-negative integer"))?;
    let count = usize::try_from(count).map_err(|_| json_err("count", "too large"))?;
    let start = xy("starting_position")?;
    let times = read_pass_times(&dir.join(REFERENCES_FILE))?;
    if times.len() != count {
        return Err(EvalError::invalid(
            dir.join(REFERENCES_FILE),
            format!(
                "{} marker passes but keypoints.json has count {count}",
                times.len()
            ),
        ));
    }
    let mut points = vec![RefPoint {
        t: START_TIME_S,
        x: start.0,
        y: start.1,
        z: None,
        id: Some("start".into()),
    }];
    for (k, t) in times.into_iter().enumerate() {
        let (x, y) = xy(&k.to_string())?;
        points.push(RefPoint {
            t,
            x,
            y,
            z: None,
            id: Some(k.to_string()),
        });
    }
    let notes = vec![format!(
        "humolire: the starting_position counts as a reference point at t = {START_TIME_S} s"
    )];
    Reference::new(dir.to_path_buf(), ReferenceFormat::Humolire, points, notes)
}

/// Reads the pass times of `references.txt` (first field of each line after the header).
fn read_pass_times(path: &Path) -> Result<Vec<f64>> {
    let reader = open_text(path)?;
    let mut times = Vec::new();
    for (i, line) in reader.lines().enumerate() {
        let line = line.map_err(|e| EvalError::io(path, e))?;
        if i < REFERENCES_HEADER_LINES || line.trim().is_empty() {
            continue;
        }
        let first = line.split_whitespace().next().unwrap_or_default();
        let t = parse_f64(first, path, i + 1, "time")?;
        if times.last().is_some_and(|&prev| t < prev) {
            return Err(EvalError::parse(path, i + 1, "time", "time decreases"));
        }
        times.push(t);
    }
    Ok(times)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;

    fn write_folder(dir: &Path, count: usize, times: &[&str]) {
        let mut kp =
            String::from(r#"{"starting_position":{"x":1.0,"y":2.0},"starting_heading":0,"#);
        kp.push_str(&format!(r#""count":{count}"#));
        for k in 0..count {
            kp.push_str(&format!(
                r#","{k}":{{"x":{},"y":2.0}}"#,
                1.0 + 10.0 * (k + 1) as f64
            ));
        }
        kp.push('}');
        std::fs::write(dir.join(KEYPOINTS_FILE), kp).unwrap();
        let mut r = String::from("references.txt\n\nh\nh\n\nelapsed-time-system\n");
        for t in times {
            r.push_str(&format!("{t} 0.0 0.0\n"));
        }
        std::fs::write(dir.join(REFERENCES_FILE), r).unwrap();
    }

    #[test]
    fn start_counts_as_a_point_at_time_zero() {
        let dir = tempfile::tempdir().unwrap();
        write_folder(dir.path(), 2, &["3.5", "7.0"]);
        let r = read_humolire(dir.path()).unwrap();
        assert_eq!(r.points.len(), 3);
        assert_eq!(
            (r.points[0].t, r.points[0].x, r.points[0].y),
            (0.0, 1.0, 2.0)
        );
        assert_eq!((r.points[2].t, r.points[2].x), (7.0, 21.0));
        assert!(!r.is_loop);
        // keypoints.json saved with a byte-order mark (a spreadsheet or Windows editor).
        let kp = dir.path().join(KEYPOINTS_FILE);
        let text = std::fs::read_to_string(&kp).unwrap();
        std::fs::write(&kp, format!("\u{feff}{text}")).unwrap();
        assert_eq!(read_humolire(dir.path()).unwrap().points, r.points);
    }

    #[test]
    fn count_mismatch_and_bad_time_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        write_folder(dir.path(), 2, &["3.5"]);
        assert!(read_humolire(dir.path())
            .unwrap_err()
            .to_string()
            .contains("count 2"));
        write_folder(dir.path(), 2, &["3.5", "x"]);
        let e = read_humolire(dir.path()).unwrap_err().to_string();
        assert!(e.contains("references.txt:8") && e.contains("time"), "{e}");
    }

    #[test]
    fn shared_square_walk_is_a_loop() {
        let Some(dir) = reloc_pdr_core::shared_data::shared_path("data/humolire/user1/square_2x")
        else {
            return;
        };
        let r = read_humolire(&dir).unwrap();
        assert_eq!(r.points.len(), 9);
        assert!(r.is_loop && r.end_to_start < 1e-9);
        assert!((r.points[8].t - 80.799).abs() < 1e-9);
        let Some(dir) = reloc_pdr_core::shared_data::shared_path("data/humolire/user1/straight")
        else {
            return;
        };
        let r = read_humolire(&dir).unwrap();
        assert_eq!(r.points.len(), 29);
        assert!(
            r.is_loop && (r.end_to_start - 0.2848).abs() < 1e-3,
            "{}",
            r.end_to_start
        );
    }
}
