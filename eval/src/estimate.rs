//! Estimated trajectories to evaluate: a trajectory CSV written by `reloc-pdr run` (one row per
//! detected step) or a TUM trajectory (any tool), detected from the first content line.

use std::io::BufRead;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use reloc_pdr_core::trajectory::{read_trajectory_csv, read_tum, Step};

use crate::error::{EvalError, Result};

/// One timed estimated position.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimatePoint {
    /// Time, seconds (estimate clock).
    pub t: f64,
    /// Position, metres (z = 0 for planar PDR trajectories).
    pub position: Vector3<f64>,
    /// Detected step index (trajectory CSV), or the pose index (TUM).
    pub step: usize,
}

/// The file format of an estimate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EstimateFormat {
    /// Trajectory CSV `t,step,x,y,heading,step_length`.
    TrajectoryCsv,
    /// TUM `t tx ty tz qx qy qz qw`.
    Tum,
}

/// An estimated trajectory with its label.
#[derive(Debug, Clone, PartialEq)]
pub struct Estimate {
    /// Label used in tables and legends.
    pub label: String,
    /// The file it was read from.
    pub source: PathBuf,
    /// The format it was read as.
    pub format: EstimateFormat,
    /// Points in time order.
    pub points: Vec<EstimatePoint>,
    /// Where the estimate starts before its first point, when the format says: for a
    /// trajectory CSV the position before the first step (first row minus its step vector
    /// `step_length · (cos heading, sin heading)`); `None` for TUM.
    pub origin: Option<Vector3<f64>>,
}

impl Estimate {
    /// Path length of the estimate (sum of the 3-D distances between consecutive points), metres.
    pub fn distance(&self) -> f64 {
        path_length(self.points.iter().map(|p| p.position))
    }
}

/// Sum of the distances between consecutive points, metres.
pub fn path_length(points: impl IntoIterator<Item = Vector3<f64>>) -> f64 {
    let mut total = 0.0;
    let mut prev: Option<Vector3<f64>> = None;
    for p in points {
        if let Some(q) = prev {
            total += (p - q).norm();
        }
        prev = Some(p);
    }
    total
}

impl Estimate {
    /// A per-step trajectory (as written by `reloc-pdr run`) as an estimate. Its origin, the
    /// position before the first step, is the first row minus that row's step vector.
    pub fn from_steps(label: String, source: &Path, steps: &[Step]) -> Estimate {
        let origin = steps.first().map(|s| {
            Vector3::new(
                s.x - s.step_length * s.heading.cos(),
                s.y - s.step_length * s.heading.sin(),
                0.0,
            )
        });
        let points = steps
            .iter()
            .map(|s| EstimatePoint {
                t: s.t,
                position: Vector3::new(s.x, s.y, 0.0),
                step: s.step,
            })
            .collect();
        Estimate {
            label,
            source: source.to_path_buf(),
            format: EstimateFormat::TrajectoryCsv,
            points,
            origin,
        }
    }

    /// Makes a per-step trajectory stand still through its pauses: where two steps are more
    /// than `standstill_s` apart, the earlier position is held until one step period (the
    /// median interval of the steps that are not pauses) before the later step, which is then
    /// walked in that time instead of over the whole pause. Interpolating across a 20 s pause
    /// would move the walker while they stood. TUM estimates (poses at any rate) and
    /// `standstill_s <= 0` are left as they are. Returns the number of pauses.
    pub fn hold_standstills(&mut self, standstill_s: f64) -> usize {
        if self.format != EstimateFormat::TrajectoryCsv || standstill_s <= 0.0 {
            return 0;
        }
        let mut walking: Vec<f64> = self
            .points
            .windows(2)
            .map(|w| w[1].t - w[0].t)
            .filter(|dt| *dt <= standstill_s)
            .collect();
        walking.sort_by(f64::total_cmp);
        let step_period = walking
            .get(walking.len() / 2)
            .copied()
            .unwrap_or(standstill_s);
        let mut points = Vec::with_capacity(self.points.len());
        let mut pauses = 0;
        for (k, p) in self.points.iter().enumerate() {
            if let Some(prev) = k.checked_sub(1).map(|i| self.points[i]) {
                if p.t - prev.t > standstill_s {
                    points.push(EstimatePoint {
                        t: p.t - step_period,
                        ..prev
                    });
                    pauses += 1;
                }
            }
            points.push(*p);
        }
        self.points = points;
        pauses
    }
}

/// The default label of an estimate: its file stem.
pub fn default_label(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string())
}

/// Detects the estimate format: a first content line starting with `t,` is a trajectory CSV,
/// anything else is read as TUM.
///
/// # Errors
/// I/O errors; `Invalid` for an empty file.
pub fn detect_estimate_format(path: &Path) -> Result<EstimateFormat> {
    let reader = reloc_pdr_core::io::open_text(path)?;
    for line in reader.lines() {
        let line = line.map_err(|e| EvalError::io(path, e))?;
        let text = line.trim();
        if text.is_empty() || text.starts_with('#') {
            continue;
        }
        return Ok(if text.split(',').next().map(str::trim) == Some("t") {
            EstimateFormat::TrajectoryCsv
        } else {
            EstimateFormat::Tum
        });
    }
    Err(EvalError::invalid(path, "empty file"))
}

/// Reads an estimate (format detected), labelled `label` or by its file stem.
///
/// # Errors
/// I/O and parse errors naming file, line and field.
pub fn load_estimate(path: &Path, label: Option<String>) -> Result<Estimate> {
    let format = detect_estimate_format(path)?;
    let (points, origin) = match format {
        EstimateFormat::TrajectoryCsv => {
            let estimate = Estimate::from_steps(String::new(), path, &read_trajectory_csv(path)?);
            (estimate.points, estimate.origin)
        }
        EstimateFormat::Tum => {
            let points = read_tum(path)?
                .iter()
                .enumerate()
                .map(|(k, p)| EstimatePoint {
                    t: p.t,
                    position: p.position,
                    step: k,
                })
                .collect();
            (points, None)
        }
    };
    Ok(Estimate {
        label: label.unwrap_or_else(|| default_label(path)),
        source: path.to_path_buf(),
        format,
        points,
        origin,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;

    fn steps_at(times: &[f64]) -> Vec<Step> {
        times
            .iter()
            .enumerate()
            .map(|(k, &t)| Step {
                t,
                step: k,
                x: 0.5 * k as f64,
                y: 0.0,
                heading: 0.0,
                step_length: 0.5,
            })
            .collect()
    }

    #[test]
    fn a_pause_is_held_until_one_step_period_before_the_next_step() {
        let steps = steps_at(&[1.0, 1.6, 2.2, 22.2, 22.8]);
        let mut e = Estimate::from_steps("e".into(), Path::new("e"), &steps);
        assert_eq!(e.hold_standstills(1.5), 1);
        let t: Vec<f64> = e.points.iter().map(|p| p.t).collect();
        assert_eq!(t.len(), 6);
        // Median walking interval 0.6 s: held at step 2's position until 21.6 s.
        assert!((t[3] - 21.6).abs() < 1e-9, "{t:?}");
        assert_eq!(e.points[3].position, e.points[2].position);
        assert_eq!(e.points[3].step, 2);
        assert_eq!(e.points[4].t, 22.2);
        // Nothing to do without a pause, for TUM, or when switched off.
        let mut e = Estimate::from_steps("e".into(), Path::new("e"), &steps);
        assert_eq!(e.hold_standstills(0.0), 0);
        assert_eq!(e.hold_standstills(30.0), 0);
        assert_eq!(e.points.len(), 5);
        e.format = EstimateFormat::Tum;
        assert_eq!(e.hold_standstills(1.5), 0);
    }

    #[test]
    fn reads_both_formats_with_default_label() {
        let dir = tempfile::tempdir().unwrap();
        let csv = dir.path().join("pdr_walk.csv");
        std::fs::write(
            &csv,
            "t,step,x,y,heading,step_length\n1,0,0.7,0,0,0.7\n2,1,1.4,0,0,0.7\n",
        )
        .unwrap();
        let e = load_estimate(&csv, None).unwrap();
        assert_eq!(e.label, "pdr_walk");
        assert_eq!(e.format, EstimateFormat::TrajectoryCsv);
        assert!((e.distance() - 0.7).abs() < 1e-12);
        assert!((e.origin.unwrap() - Vector3::zeros()).norm() < 1e-12);
        let tum = dir.path().join("est.tum");
        std::fs::write(&tum, "# c\n1 0 0 0 0 0 0 1\n2 3 4 0 0 0 0 1\n").unwrap();
        let e = load_estimate(&tum, Some("X".into())).unwrap();
        assert_eq!((e.label.as_str(), e.format), ("X", EstimateFormat::Tum));
        assert!((e.distance() - 5.0).abs() < 1e-12);
        assert_eq!(e.points[1].step, 1);
        assert!(e.origin.is_none());
    }
}
