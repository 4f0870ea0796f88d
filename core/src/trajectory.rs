//! Trajectory files: the per-step CSV written by `reloc-pdr run` and the TUM format
//! (`t tx ty tz qx qy qz qw`) read and written for evo, FAST-LIO2 and other tools.
//!
//! Trajectory CSV: header `t,step,x,y,heading,step_length`, one row per detected step; metres;
//! `heading` in radians, counter-clockwise from +x.

use std::io::Write;
use std::path::Path;

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::io::{
    for_each_text_row, numbered_records, open, parse_f64, parse_numeric_row, unit_quaternion_field,
    write_atomic,
};
use crate::{Error, Result};

/// Two steps further apart in time than this have a standstill between them, seconds (the step
/// period of slow walking is about 1 s): the fusion's bout ends and the evaluation of per-step
/// trajectories use it.
pub const STANDSTILL_S: f64 = 1.5;

/// Header of the trajectory CSV.
pub const TRAJECTORY_HEADER: [&str; 6] = ["t", "step", "x", "y", "heading", "step_length"];

/// One detected step and the position reached after it: a row of the trajectory CSV.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Step {
    /// Time of the step event, seconds (clock of the IMU recording).
    pub t: f64,
    /// 0-based step index.
    pub step: usize,
    /// Horizontal position after the step, metres.
    pub x: f64,
    /// Horizontal position after the step, metres.
    pub y: f64,
    /// Walking direction of the step, radians, counter-clockwise from +x.
    pub heading: f64,
    /// Length of the step, metres.
    pub step_length: f64,
}

/// Writes a trajectory CSV atomically.
///
/// # Errors
/// I/O errors naming `path`.
pub fn write_trajectory_csv(path: &Path, steps: &[Step]) -> Result<()> {
    write_atomic(path, |w| {
        let mut cw = csv::Writer::from_writer(w);
        cw.write_record(TRAJECTORY_HEADER)
            .map_err(|e| csv_err(path, e))?;
        for s in steps {
            cw.write_record(&[
                format!("{:.6}", s.t),
                s.step.to_string(),
                format!("{:.6}", s.x),
                format!("{:.6}", s.y),
                format!("{:.6}", s.heading),
                format!("{:.6}", s.step_length),
            ])
            .map_err(|e| csv_err(path, e))?;
        }
        cw.flush().map_err(|e| Error::io(path, e))
    })
}

/// Reads a trajectory CSV, checking the header, every field and that `t` does not decrease.
///
/// # Errors
/// [`Error::Parse`] naming line and field; [`Error::Invalid`] for an empty file.
pub fn read_trajectory_csv(path: &Path) -> Result<Vec<Step>> {
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(true)
        .from_reader(open(path)?);
    let header = rdr.headers().map_err(|e| csv_err(path, e))?.clone();
    let col = |name: &str| -> Result<usize> {
        header
            .iter()
            .position(|h| h.trim() == name)
            .ok_or_else(|| Error::parse(path, 1, name, "missing column in header"))
    };
    let idx = [
        col("t")?,
        col("step")?,
        col("x")?,
        col("y")?,
        col("heading")?,
        col("step_length")?,
    ];
    let mut steps: Vec<Step> = Vec::new();
    for (line, rec) in numbered_records(&mut rdr, path)? {
        let rec = rec.map_err(|e| csv_err(path, e))?;
        if rec.len() != header.len() {
            return Err(Error::parse(
                path,
                line,
                "row",
                format!("{} fields, header has {}", rec.len(), header.len()),
            ));
        }
        let f = |k: usize| parse_f64(&rec[idx[k]], path, line, TRAJECTORY_HEADER[k]);
        let step_text = rec[idx[1]].trim();
        let step = step_text.parse::<usize>().map_err(|_| {
            Error::parse(
                path,
                line,
                "step",
                format!("`{step_text}` is not a step index"),
            )
        })?;
        let s = Step {
            t: f(0)?,
            step,
            x: f(2)?,
            y: f(3)?,
            heading: f(4)?,
            step_length: f(5)?,
        };
        if let Some(prev) = steps.last() {
            if s.t < prev.t {
                return Err(Error::parse(path, line, "t", "time decreases"));
            }
        }
        steps.push(s);
    }
    if steps.is_empty() {
        return Err(Error::invalid(path, "no trajectory rows"));
    }
    Ok(steps)
}

/// A timestamped 3-D pose of the TUM format: `world_from_body`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TumPose {
    /// Timestamp, seconds.
    pub t: f64,
    /// Position, metres.
    pub position: Vector3<f64>,
    /// Orientation (world from body).
    pub rotation: UnitQuaternion<f64>,
}

/// Reads a TUM trajectory (`t tx ty tz qx qy qz qw`, space separated, `#` comments).
/// Quaternions are normalised; a quaternion far from unit norm (|1 - |q|| > 1e-2) is an error.
///
/// # Errors
/// [`Error::Parse`] naming line and field; [`Error::Invalid`] for a file with no pose.
pub fn read_tum(path: &Path) -> Result<Vec<TumPose>> {
    const FIELDS: [&str; 8] = ["t", "tx", "ty", "tz", "qx", "qy", "qz", "qw"];
    let mut poses: Vec<TumPose> = Vec::new();
    for_each_text_row(path, |line, parts| {
        let v = parse_numeric_row(parts, &FIELDS, "t tx ty tz qx qy qz qw", path, line)?;
        let rotation =
            unit_quaternion_field(Quaternion::new(v[7], v[4], v[5], v[6]), 1e-2, path, line)?;
        if let Some(prev) = poses.last() {
            if v[0] <= prev.t {
                return Err(Error::parse(path, line, "t", "timestamps must increase"));
            }
        }
        poses.push(TumPose {
            t: v[0],
            position: Vector3::new(v[1], v[2], v[3]),
            rotation,
        });
        Ok(())
    })?;
    if poses.is_empty() {
        return Err(Error::invalid(path, "no poses"));
    }
    Ok(poses)
}

/// Writes a TUM trajectory atomically.
///
/// # Errors
/// I/O errors naming `path`.
pub fn write_tum(path: &Path, poses: &[TumPose]) -> Result<()> {
    write_atomic(path, |w| {
        for p in poses {
            let q = p.rotation.quaternion();
            writeln!(
                w,
                "{:.6} {:.6} {:.6} {:.6} {:.9} {:.9} {:.9} {:.9}",
                p.t, p.position.x, p.position.y, p.position.z, q.i, q.j, q.k, q.w
            )
            .map_err(|e| Error::io(path, e))?;
        }
        Ok(())
    })
}

/// The planar steps as TUM poses: z = 0, yaw = heading.
pub fn steps_to_tum(steps: &[Step]) -> Vec<TumPose> {
    steps
        .iter()
        .map(|s| TumPose {
            t: s.t,
            position: Vector3::new(s.x, s.y, 0.0),
            rotation: UnitQuaternion::from_euler_angles(0.0, 0.0, s.heading),
        })
        .collect()
}

fn csv_err(path: &Path, e: csv::Error) -> Error {
    let line = e.position().map(|p| p.line() as usize).unwrap_or(0);
    Error::parse(path, line, "row", e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn steps() -> Vec<Step> {
        (0..3)
            .map(|k| Step {
                t: k as f64 * 0.5,
                step: k,
                x: k as f64 * 0.7,
                y: -(k as f64),
                heading: 0.1 * k as f64,
                step_length: 0.7,
            })
            .collect()
    }

    #[test]
    fn csv_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("traj.csv");
        write_trajectory_csv(&p, &steps()).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(text.starts_with("t,step,x,y,heading,step_length\n"));
        assert_eq!(read_trajectory_csv(&p).unwrap(), steps());
    }

    #[test]
    fn csv_errors_name_the_file_line_past_blank_lines() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("traj.csv");
        std::fs::write(
            &p,
            "t,step,x,y,heading,step_length\n0,0,0,0,0,0.7\n\n\n1,1,abc,0,0,0.7\n",
        )
        .unwrap();
        let e = read_trajectory_csv(&p).unwrap_err().to_string();
        assert!(e.contains("traj.csv:5") && e.contains("`x`"), "{e}");
    }

    #[test]
    fn tum_round_trip_keeps_heading_as_yaw() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("traj.tum");
        write_tum(&p, &steps_to_tum(&steps())).unwrap();
        let back = read_tum(&p).unwrap();
        assert_eq!(back.len(), 3);
        let (_, _, yaw) = back[2].rotation.euler_angles();
        assert!((yaw - 0.2).abs() < 1e-9);
        assert!((back[1].position.x - 0.7).abs() < 1e-9);
    }

    #[test]
    fn tum_errors_name_line_and_field() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bad.tum");
        std::fs::write(&p, "# c\n1 0 0 0 0 0 0 1\n2 0 x 0 0 0 0 1\n").unwrap();
        let e = read_tum(&p).unwrap_err().to_string();
        assert!(e.contains(":3:") && e.contains("ty"), "{e}");
    }
}
