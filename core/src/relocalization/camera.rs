//! The pinhole + OpenCV-distortion camera used for PnP, and how query intrinsics are given:
//! `MODEL,W,H,PARAMS` on the command line, or hloc's `queries_with_intrinsics.txt`
//! (`name MODEL W H PARAMS...`).
//!
//! COLMAP's SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL and OPENCV models map exactly onto
//! OpenCV's `K` and distortion `(k1, k2, p1, p2)` (COLMAP documents its models as OpenCV's).
//! Pixel coordinates follow COLMAP (top-left pixel centre at `(0.5, 0.5)`), as the keypoints
//! do; OpenCV's PnP only needs the two to agree.

use std::path::Path;

use nalgebra::{Matrix3, Point3};

use crate::io::for_each_text_row;
use crate::{Error, Result};

/// Largest relative change of the aspect ratio [`QueryCamera::scaled_to`] accepts (a resize
/// rounds each side to whole pixels).
pub const MAX_ASPECT_CHANGE: f64 = 0.01;

/// A camera for PnP: size, pinhole intrinsics and OpenCV distortion `(k1, k2, p1, p2)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QueryCamera {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Focal length x, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point x, pixels (COLMAP convention).
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// OpenCV distortion `k1, k2, p1, p2`.
    pub dist: [f64; 4],
}

impl QueryCamera {
    /// An undistorted pinhole camera.
    pub fn pinhole(width: u32, height: u32, fx: f64, fy: f64, cx: f64, cy: f64) -> Self {
        Self {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            dist: [0.0; 4],
        }
    }

    /// The camera of a COLMAP model name and parameter list.
    ///
    /// # Errors
    /// [`Error::Config`] for an unsupported model, a wrong parameter count, a zero size or a
    /// non-positive or non-finite focal length.
    pub fn from_colmap(model: &str, width: u32, height: u32, params: &[f64]) -> Result<Self> {
        let need = match model {
            "SIMPLE_PINHOLE" => 3,
            "PINHOLE" | "SIMPLE_RADIAL" => 4,
            "RADIAL" => 5,
            "OPENCV" => 8,
            other => {
                return Err(Error::Config(format!(
                    "camera model `{other}` is not supported (SIMPLE_PINHOLE, PINHOLE, \
                     SIMPLE_RADIAL, RADIAL, OPENCV)"
                )))
            }
        };
        if params.len() != need {
            return Err(Error::Config(format!(
                "camera model {model} takes {need} parameters, got {}",
                params.len()
            )));
        }
        let p = params;
        let (fx, fy, cx, cy, dist) = match model {
            "SIMPLE_PINHOLE" => (p[0], p[0], p[1], p[2], [0.0; 4]),
            "PINHOLE" => (p[0], p[1], p[2], p[3], [0.0; 4]),
            "SIMPLE_RADIAL" => (p[0], p[0], p[1], p[2], [p[3], 0.0, 0.0, 0.0]),
            "RADIAL" => (p[0], p[0], p[1], p[2], [p[3], p[4], 0.0, 0.0]),
            _ => (p[0], p[1], p[2], p[3], [p[4], p[5], p[6], p[7]]),
        };
        let cam = Self {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            dist,
        };
        cam.validate()?;
        Ok(cam)
    }

    /// Parses `MODEL,W,H,P1,P2,...` (commas or spaces), e.g. `PINHOLE,640,480,492.8,492.8,320,240`.
    ///
    /// # Errors
    /// [`Error::Config`] naming the bad field.
    pub fn parse_spec(spec: &str) -> Result<Self> {
        let parts: Vec<&str> = spec
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|s| !s.is_empty())
            .collect();
        Self::from_fields(&parts).map_err(|e| Error::Config(format!("camera `{spec}`: {e}")))
    }

    fn from_fields(parts: &[&str]) -> std::result::Result<Self, String> {
        if parts.len() < 4 {
            return Err("expected MODEL,WIDTH,HEIGHT,PARAMS...".into());
        }
        let int = |s: &str, what: &str| {
            s.parse::<u32>()
                .map_err(|_| format!("{what} `{s}` is not a positive integer"))
        };
        let width = int(parts[1], "width")?;
        let height = int(parts[2], "height")?;
        let params = parts[3..]
            .iter()
            .enumerate()
            .map(|(i, s)| {
                s.parse::<f64>()
                    .map_err(|_| format!("parameter {} `{s}` is not a number", i + 1))
            })
            .collect::<std::result::Result<Vec<f64>, String>>()?;
        Self::from_colmap(parts[0], width, height, &params).map_err(|e| match e {
            Error::Config(m) => m,
            other => other.to_string(),
        })
    }

    /// Checks the size and intrinsics.
    ///
    /// # Errors
    /// [`Error::Config`] for a zero size, a non-positive focal length or a non-finite value.
    pub fn validate(&self) -> Result<()> {
        let finite = [self.fx, self.fy, self.cx, self.cy]
            .iter()
            .chain(&self.dist)
            .all(|v| v.is_finite());
        if self.width == 0 || self.height == 0 || !finite || self.fx <= 0.0 || self.fy <= 0.0 {
            return Err(Error::Config(format!(
                "camera {}x{} with fx {}, fy {}, cx {}, cy {}, distortion {:?} is not usable",
                self.width, self.height, self.fx, self.fy, self.cx, self.cy, self.dist
            )));
        }
        Ok(())
    }

    /// The calibration matrix `K`.
    pub fn k(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }

    /// This camera for an image of `width x height` (intrinsics scaled per axis), so that a
    /// photo delivered at another resolution than calibrated still localizes; `None` when the
    /// image has another aspect ratio (more than [`MAX_ASPECT_CHANGE`] off: a photo rotated
    /// in its pixels, or cropped), which scaling would only stretch.
    pub fn scaled_to(&self, width: u32, height: u32) -> Option<Self> {
        if width == self.width && height == self.height {
            return Some(*self);
        }
        let sx = f64::from(width) / f64::from(self.width);
        let sy = f64::from(height) / f64::from(self.height);
        if (sx / sy - 1.0).abs() > MAX_ASPECT_CHANGE {
            return None;
        }
        Some(Self {
            width,
            height,
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: self.cx * sx,
            cy: self.cy * sy,
            dist: self.dist,
        })
    }

    /// Projects a camera-frame point (z forward) to pixels with OpenCV's distortion; `None`
    /// behind the camera.
    pub fn project(&self, p: &Point3<f64>) -> Option<[f64; 2]> {
        if p.z <= 1e-9 {
            return None;
        }
        let (u, v) = (p.x / p.z, p.y / p.z);
        let [k1, k2, p1, p2] = self.dist;
        let r2 = u * u + v * v;
        let radial = 1.0 + k1 * r2 + k2 * r2 * r2;
        let ud = u * radial + 2.0 * p1 * u * v + p2 * (r2 + 2.0 * u * u);
        let vd = v * radial + 2.0 * p2 * u * v + p1 * (r2 + 2.0 * v * v);
        Some([self.fx * ud + self.cx, self.fy * vd + self.cy])
    }
}

/// Reads hloc's `queries_with_intrinsics.txt`: one `name MODEL W H PARAMS...` per line
/// (`#` comments and blank lines skipped), each with its line number.
///
/// # Errors
/// [`Error::Io`] when unreadable, [`Error::Parse`] naming the line and field.
pub fn read_queries_with_intrinsics(path: &Path) -> Result<Vec<(usize, String, QueryCamera)>> {
    let mut out = Vec::new();
    for_each_text_row(path, |line, parts| {
        if parts.len() < 5 {
            return Err(Error::parse(
                path,
                line,
                "row",
                "expected `name MODEL WIDTH HEIGHT PARAMS...`",
            ));
        }
        let cam = QueryCamera::from_fields(&parts[1..])
            .map_err(|m| Error::parse(path, line, "camera", m))?;
        out.push((line, parts[0].to_string(), cam));
        Ok(())
    })?;
    if out.is_empty() {
        return Err(Error::invalid(path, "no queries"));
    }
    Ok(out)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn colmap_models_map_onto_opencv() {
        let c = QueryCamera::parse_spec("SIMPLE_RADIAL,640,480,500,320,240,-0.03").unwrap();
        assert_eq!((c.fx, c.fy, c.cx, c.cy), (500.0, 500.0, 320.0, 240.0));
        assert_eq!(c.dist, [-0.03, 0.0, 0.0, 0.0]);
        let c = QueryCamera::parse_spec("OPENCV 10 20 1 2 3 4 5 6 7 8").unwrap();
        assert_eq!((c.width, c.height, c.fx, c.fy), (10, 20, 1.0, 2.0));
        assert_eq!(c.dist, [5.0, 6.0, 7.0, 8.0]);
        let c = QueryCamera::parse_spec("RADIAL,4,4,2,1,1,0.1,0.2").unwrap();
        assert_eq!(c.dist, [0.1, 0.2, 0.0, 0.0]);
        for bad in [
            "FISHEYE,640,480,1,2,3",
            "PINHOLE,640,480,1,2,3",
            "PINHOLE,640,x,1,2,3,4",
            "PINHOLE,640,480,-1,2,3,4",
            "PINHOLE,640",
        ] {
            assert!(QueryCamera::parse_spec(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn projection_and_scaling() {
        let c = QueryCamera::pinhole(640, 480, 500.0, 500.0, 320.0, 240.0);
        let p = c.project(&Point3::new(0.1, -0.2, 2.0)).unwrap();
        assert!((p[0] - 345.0).abs() < 1e-9 && (p[1] - 190.0).abs() < 1e-9);
        assert!(c.project(&Point3::new(0.0, 0.0, -1.0)).is_none());
        let s = c.scaled_to(320, 240).unwrap();
        assert_eq!((s.fx, s.cx, s.cy), (250.0, 160.0, 120.0));
        // 641 x 480 rounds like a resize; a portrait photo or a 16:9 crop does not fit.
        assert!(c.scaled_to(641, 480).is_some());
        assert!(c.scaled_to(480, 640).is_none());
        assert!(c.scaled_to(640, 360).is_none());
    }

    #[test]
    fn queries_file_names_the_bad_line() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("q.txt");
        std::fs::write(
            &p,
            "# c\na.png PINHOLE 640 480 500 500 320 240\nb.png PINHOLE 640 480 x 1 1 1\n",
        )
        .unwrap();
        let msg = read_queries_with_intrinsics(&p).unwrap_err().to_string();
        assert!(
            msg.contains("q.txt:3") && msg.contains("not a number"),
            "{msg}"
        );
        std::fs::write(&p, "\na.png SIMPLE_PINHOLE 640 480 500 320 240\n").unwrap();
        let q = read_queries_with_intrinsics(&p).unwrap();
        assert_eq!((q[0].0, q[0].1.as_str()), (2, "a.png"));
    }
}
