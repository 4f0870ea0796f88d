//! Reference trajectories for evaluation: timed ground-truth points in the map frame (metres,
//! seconds), read from a marker CSV, a humolire folder, the `POSI` lines of a GetSensorData
//! logfile, or a TUM trajectory (e.g. FAST-LIO2 output).
//!
//! A reference is a *loop* when its last point lies within [`LOOP_THRESHOLD_M`] (horizontal
//! distance) of its first point; only then is the loop error of an estimate defined.

mod getsensordata;
mod humolire;
mod markers;

use std::io::BufRead;
use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use reloc_pdr_core::pdr::PathSegment;
use serde::{Deserialize, Serialize};

use crate::error::{EvalError, Result};

pub use getsensordata::{read_posi, wgs84_to_local_enu, GeodeticFix};
pub use humolire::read_humolire;
pub use markers::read_marker_csv;

/// A reference is a loop when its end lies within this horizontal distance of its start, metres.
/// One metre is well above marker placement error and well below a marker spacing.
pub const LOOP_THRESHOLD_M: f64 = 1.0;

/// One timed reference point.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RefPoint {
    /// Time, seconds, in the reference's clock.
    pub t: f64,
    /// Horizontal position, metres.
    pub x: f64,
    /// Horizontal position, metres.
    pub y: f64,
    /// Height, metres, when the reference has one (TUM).
    pub z: Option<f64>,
    /// Marker identifier, when the reference has one.
    pub id: Option<String>,
}

impl RefPoint {
    /// The point as a 3-D vector (z = 0 when the reference has no height).
    pub fn position(&self) -> Vector3<f64> {
        Vector3::new(self.x, self.y, self.z.unwrap_or(0.0))
    }
}

/// The file formats a reference can be read from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ReferenceFormat {
    /// Marker CSV: header `t,x,y` with an optional `id` column.
    Markers,
    /// humolire folder: `keypoints.json` + `references.txt`.
    Humolire,
    /// The `POSI` lines of an Android GetSensorData logfile (latitude/longitude).
    GetSensorData,
    /// A TUM trajectory `t tx ty tz qx qy qz qw`.
    Tum,
}

impl ReferenceFormat {
    /// The lower-case name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            ReferenceFormat::Markers => "markers",
            ReferenceFormat::Humolire => "humolire",
            ReferenceFormat::GetSensorData => "getsensordata",
            ReferenceFormat::Tum => "tum",
        }
    }

    /// Whether the reference is a dense trajectory (interpolated at estimate times for per-step
    /// errors) rather than a set of sparse marker passes.
    pub fn is_dense(self) -> bool {
        matches!(self, ReferenceFormat::Tum)
    }
}

impl std::str::FromStr for ReferenceFormat {
    type Err = EvalError;

    fn from_str(s: &str) -> Result<Self> {
        match s {
            "markers" => Ok(ReferenceFormat::Markers),
            "humolire" => Ok(ReferenceFormat::Humolire),
            "getsensordata" => Ok(ReferenceFormat::GetSensorData),
            "tum" => Ok(ReferenceFormat::Tum),
            other => Err(EvalError::Config(format!(
                "unknown reference format `{other}` (markers|humolire|getsensordata|tum)"
            ))),
        }
    }
}

/// A reference: timed points, where they came from, and whether the walk is a loop.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Reference {
    /// The file or folder it was read from.
    pub source: PathBuf,
    /// The format it was read as.
    pub format: ReferenceFormat,
    /// Points in time order (non-decreasing `t`).
    pub points: Vec<RefPoint>,
    /// Horizontal distance between the last and the first point, metres.
    pub end_to_start: f64,
    /// Whether `end_to_start` is within [`LOOP_THRESHOLD_M`].
    pub is_loop: bool,
    /// Format-specific remarks (e.g. that the humolire start position counts as a point).
    pub notes: Vec<String>,
}

impl Reference {
    /// The known path as the segments between consecutive reference points, for calibrating the
    /// step-length coefficient on a walk of known length.
    pub fn path_segments(&self) -> Vec<PathSegment> {
        self.points
            .windows(2)
            .map(|w| PathSegment {
                t_start: w[0].t,
                t_end: w[1].t,
                length: (w[1].x - w[0].x).hypot(w[1].y - w[0].y),
            })
            .collect()
    }

    /// Builds a reference from points in time order, computing the loop flag.
    ///
    /// # Errors
    /// [`EvalError::Core`] `Invalid` when there are fewer than two points or times decrease.
    pub fn new(
        source: PathBuf,
        format: ReferenceFormat,
        points: Vec<RefPoint>,
        notes: Vec<String>,
    ) -> Result<Self> {
        if points.len() < 2 {
            return Err(EvalError::invalid(
                &source,
                format!(
                    "a reference needs at least 2 points, found {}",
                    points.len()
                ),
            ));
        }
        if let Some(w) = points.windows(2).find(|w| w[1].t < w[0].t) {
            return Err(EvalError::invalid(
                &source,
                format!("reference times decrease ({} after {})", w[1].t, w[0].t),
            ));
        }
        let (first, last) = (&points[0], &points[points.len() - 1]);
        let end_to_start = (last.x - first.x).hypot(last.y - first.y);
        Ok(Reference {
            source,
            format,
            points,
            end_to_start,
            is_loop: end_to_start <= LOOP_THRESHOLD_M,
            notes,
        })
    }

    /// Whether every point has a height (3-D errors are possible).
    pub fn has_height(&self) -> bool {
        self.points.iter().all(|p| p.z.is_some())
    }

    /// Time span `[first, last]` of the reference, seconds.
    pub fn span(&self) -> (f64, f64) {
        (self.points[0].t, self.points[self.points.len() - 1].t)
    }
}

/// Reads a reference, detecting its format with [`detect_format`] unless `format` is given.
///
/// # Errors
/// I/O and parse errors naming file, line and field; [`EvalError::UnknownFormat`].
pub fn load_reference(path: &Path, format: Option<ReferenceFormat>) -> Result<Reference> {
    let format = match format {
        Some(f) => f,
        None => detect_format(path)?,
    };
    match format {
        ReferenceFormat::Markers => read_marker_csv(path),
        ReferenceFormat::Humolire => read_humolire(path),
        ReferenceFormat::GetSensorData => read_posi(path),
        ReferenceFormat::Tum => read_tum_reference(path),
    }
}

/// Detects a reference format: a directory is a humolire folder; a file whose first content
/// line starts with `t,` is a marker CSV, one with `;`-separated fields or `%` comments is a
/// GetSensorData logfile, and one with 8 whitespace-separated fields is TUM.
///
/// # Errors
/// [`EvalError::UnknownFormat`] when none matches; I/O errors.
pub fn detect_format(path: &Path) -> Result<ReferenceFormat> {
    if path.is_dir() {
        return Ok(ReferenceFormat::Humolire);
    }
    let reader = reloc_pdr_core::io::open_text(path)?;
    for line in reader.lines() {
        let line = line.map_err(|e| EvalError::io(path, e))?;
        let text = line.trim();
        if text.is_empty() {
            continue;
        }
        if text.starts_with('%') || text.contains(';') {
            return Ok(ReferenceFormat::GetSensorData);
        }
        if text.starts_with('#') {
            continue;
        }
        if text.split(',').next().map(str::trim) == Some("t") {
            return Ok(ReferenceFormat::Markers);
        }
        if text.split_whitespace().count() == 8 {
            return Ok(ReferenceFormat::Tum);
        }
        return Err(EvalError::UnknownFormat {
            path: path.to_path_buf(),
            message: format!("first line `{text}`"),
        });
    }
    Err(EvalError::invalid(path, "empty file"))
}

/// Reads a TUM trajectory as a dense reference with heights.
///
/// # Errors
/// Parse errors of [`reloc_pdr_core::trajectory::read_tum`].
pub fn read_tum_reference(path: &Path) -> Result<Reference> {
    let poses = reloc_pdr_core::trajectory::read_tum(path)?;
    let points = poses
        .iter()
        .map(|p| RefPoint {
            t: p.t,
            x: p.position.x,
            y: p.position.y,
            z: Some(p.position.z),
            id: None,
        })
        .collect();
    Reference::new(path.to_path_buf(), ReferenceFormat::Tum, points, Vec::new())
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;

    fn pt(t: f64, x: f64, y: f64) -> RefPoint {
        RefPoint {
            t,
            x,
            y,
            z: None,
            id: None,
        }
    }

    #[test]
    fn loop_detection_uses_the_threshold() {
        let closed = vec![pt(0.0, 0.0, 0.0), pt(1.0, 10.0, 0.0), pt(2.0, 0.6, 0.8)];
        let r = Reference::new("a".into(), ReferenceFormat::Markers, closed, vec![]).unwrap();
        assert!((r.end_to_start - 1.0).abs() < 1e-12);
        assert!(r.is_loop);
        let open = vec![pt(0.0, 0.0, 0.0), pt(1.0, 10.0, 0.0), pt(2.0, 0.6, 0.81)];
        let r = Reference::new("a".into(), ReferenceFormat::Markers, open, vec![]).unwrap();
        assert!(!r.is_loop);
    }

    #[test]
    fn too_few_points_and_decreasing_times_are_errors() {
        let one = vec![pt(0.0, 0.0, 0.0)];
        assert!(Reference::new("a".into(), ReferenceFormat::Markers, one, vec![]).is_err());
        let back = vec![pt(1.0, 0.0, 0.0), pt(0.5, 1.0, 0.0)];
        let e = Reference::new("a".into(), ReferenceFormat::Markers, back, vec![]).unwrap_err();
        assert!(e.to_string().contains("decrease"), "{e}");
    }

    #[test]
    fn formats_are_detected_from_content() {
        let dir = tempfile::tempdir().unwrap();
        let m = dir.path().join("m.csv");
        std::fs::write(&m, "t,x,y\n0,0,0\n").unwrap();
        assert_eq!(detect_format(&m).unwrap(), ReferenceFormat::Markers);
        let g = dir.path().join("log.txt");
        std::fs::write(&g, "% GetSensorData\nPOSI;1.0;1;40.0;-3.0;0;0\n").unwrap();
        assert_eq!(detect_format(&g).unwrap(), ReferenceFormat::GetSensorData);
        let t = dir.path().join("gt.txt");
        std::fs::write(&t, "# tum\n1 0 0 0 0 0 0 1\n").unwrap();
        assert_eq!(detect_format(&t).unwrap(), ReferenceFormat::Tum);
        assert_eq!(
            detect_format(dir.path()).unwrap(),
            ReferenceFormat::Humolire
        );
        let bad = dir.path().join("bad.txt");
        std::fs::write(&bad, "hello world\n").unwrap();
        assert!(matches!(
            detect_format(&bad),
            Err(EvalError::UnknownFormat { .. })
        ));
    }
}
