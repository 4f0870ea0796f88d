//! Relocalization fixes: the observations CSV (`OBS.csv`) and the fix type fusion consumes.
//!
//! Format: header `t,x,y,z,qw,qx,qy,qz,inliers,sigma_m`; one row per relocalized photo: time `t`
//! (seconds, IMU clock, non-decreasing), the camera pose in the map frame as world-from-camera
//! (`x,y,z` the camera centre in metres, `qw..qz` the rotation), camera axes as COLMAP/OpenCV
//! (x right, y down, z forward), the PnP inlier count (a non-negative integer), and optionally
//! `sigma_m`, the horizontal position sigma the relocalizer gives the fix (metres, positive;
//! empty or an absent column: unknown, the fusion then uses its inlier-count law). Files
//! without the `sigma_m` column (the layout before it) are read as before.
//!
//! The camera yaw is the direction of the camera's z axis (viewing direction) projected on the
//! horizontal map plane, `atan2(z_w.y, z_w.x)`; it is undefined when the camera looks within
//! [`MIN_HORIZONTAL_VIEW`] of straight up or down (then the fix has no yaw).
//!
//! Malformed rows (wrong field count, text where a number belongs, a bad inlier count, time going
//! backwards, a bad header) are errors naming file, line and field. Rows that are well-formed
//! but unusable are dropped with a warning and counted: a non-finite value (NaN/inf, as a
//! relocalizer may write for a failed photo), or a quaternion whose norm is off 1 by more than
//! [`QUATERNION_NORM_TOLERANCE`]; near-unit quaternions are normalised.

use std::path::Path;

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::io::{csv_with_header_prefix, numbered_records};
use crate::{Error, Result};

/// Header of the observations CSV.
pub const OBSERVATIONS_HEADER: [&str; 10] = [
    "t", "x", "y", "z", "qw", "qx", "qy", "qz", "inliers", "sigma_m",
];

/// Columns every observations file has (`sigma_m` is optional).
pub const OBSERVATIONS_REQUIRED: usize = 9;

/// A quaternion is accepted (and normalised) when `| |q| - 1 |` is at most this.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// Smallest horizontal component of the unit viewing direction for the yaw to be defined.
pub const MIN_HORIZONTAL_VIEW: f64 = 1e-3;

/// One relocalization result, reduced to what fusion uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fix {
    /// Time of the photo, seconds.
    pub t: f64,
    /// Camera centre in the map frame, metres.
    pub x: f64,
    /// Camera centre in the map frame, metres.
    pub y: f64,
    /// Camera yaw in the map frame (radians CCW from +x), None when the camera looks vertically.
    pub camera_yaw: Option<f64>,
    /// PnP inlier count.
    pub inliers: u32,
    /// Horizontal position sigma the relocalizer gives this fix (the PnP geometry's, see
    /// `relocalization::uncertainty`), metres; `None`: only the inlier count is known.
    pub position_sigma_m: Option<f64>,
}

/// A row of the observations file that was dropped, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct DroppedRow {
    /// 1-based line number.
    pub line: usize,
    /// Reason.
    pub reason: String,
}

/// The usable fixes of an observations file and the rows dropped.
#[derive(Debug, Clone, PartialEq)]
pub struct Observations {
    /// Fixes in time order.
    pub fixes: Vec<Fix>,
    /// Rows dropped (non-finite values, non-unit quaternions).
    pub dropped: Vec<DroppedRow>,
}

/// Camera yaw of a world-from-camera rotation: the heading of the camera z axis projected on the
/// horizontal plane.
pub fn camera_yaw(world_from_cam: &UnitQuaternion<f64>) -> Option<f64> {
    let z = world_from_cam * Vector3::z();
    let h = z.x.hypot(z.y);
    (h >= MIN_HORIZONTAL_VIEW).then(|| z.y.atan2(z.x))
}

/// The world-from-camera rotation of a camera at height-level looking along map `yaw` (camera
/// z forward = yaw, x right, y down): the inverse of [`camera_yaw`], used to write fixes.
pub fn level_camera(yaw: f64) -> UnitQuaternion<f64> {
    let (s, c) = yaw.sin_cos();
    let forward = Vector3::new(c, s, 0.0);
    let down = -Vector3::z();
    let right = down.cross(&forward);
    // Columns: camera x (right), y (down), z (forward) in the world.
    let m = nalgebra::Matrix3::from_columns(&[right, down, forward]);
    UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(m))
}

/// Reads an observations CSV.
///
/// # Errors
/// [`Error::Io`] when unreadable, [`Error::Parse`] for a malformed row or header.
pub fn read_observations(path: &Path) -> Result<Observations> {
    let (mut rdr, columns) =
        csv_with_header_prefix(path, &OBSERVATIONS_HEADER, OBSERVATIONS_REQUIRED)?;
    let mut fixes = Vec::new();
    let mut dropped = Vec::new();
    let mut last_t = f64::NEG_INFINITY;
    for (line, rec) in numbered_records(&mut rdr, path)? {
        let rec = rec.map_err(|e| Error::parse(path, line, "row", e.to_string()))?;
        if rec.len() != columns {
            return Err(Error::parse(
                path,
                line,
                "row",
                format!("{} fields, expected {columns}", rec.len()),
            ));
        }
        let mut v = [0.0; 8];
        for (k, value) in v.iter_mut().enumerate() {
            let text = rec[k].trim();
            *value = text.parse::<f64>().map_err(|_| {
                Error::parse(
                    path,
                    line,
                    OBSERVATIONS_HEADER[k],
                    format!("`{text}` is not a number"),
                )
            })?;
        }
        let inl_text = rec[8].trim();
        let inliers = inl_text.parse::<u32>().map_err(|_| {
            Error::parse(
                path,
                line,
                "inliers",
                format!("`{inl_text}` is not a non-negative integer"),
            )
        })?;
        if let Some(k) = v.iter().position(|x| !x.is_finite()) {
            let reason = format!("field `{}` is not finite", OBSERVATIONS_HEADER[k]);
            tracing::warn!("{}:{line}: fix dropped: {reason}", path.display());
            dropped.push(DroppedRow { line, reason });
            continue;
        }
        if v[0] < last_t {
            return Err(Error::parse(path, line, "t", "time decreases"));
        }
        last_t = v[0];
        let q = Quaternion::new(v[4], v[5], v[6], v[7]);
        if (q.norm() - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            let reason = format!(
                "quaternion norm {:.6} is not 1 (tolerance {QUATERNION_NORM_TOLERANCE})",
                q.norm()
            );
            tracing::warn!("{}:{line}: fix dropped: {reason}", path.display());
            dropped.push(DroppedRow { line, reason });
            continue;
        }
        let position_sigma_m = match rec.get(9).map(str::trim) {
            None | Some("") => None,
            Some(text) => match text.parse::<f64>() {
                Ok(s) if s.is_finite() && s > 0.0 => Some(s),
                _ => {
                    return Err(Error::parse(
                        path,
                        line,
                        "sigma_m",
                        format!("`{text}` is not a positive number (or empty)"),
                    ))
                }
            },
        };
        let rot = UnitQuaternion::from_quaternion(q);
        fixes.push(Fix {
            t: v[0],
            x: v[1],
            y: v[2],
            camera_yaw: camera_yaw(&rot),
            inliers,
            position_sigma_m,
        });
    }
    Ok(Observations { fixes, dropped })
}

/// The `sigma_m` field of a fix: its value, or empty when unknown.
pub fn sigma_field(sigma: Option<f64>) -> String {
    sigma.map(|s| format!("{s}")).unwrap_or_default()
}

/// Writes fixes as an observations CSV (level camera at height 0 looking along the yaw; a
/// fix without yaw looks along +x), atomically.
///
/// # Errors
/// I/O errors naming `path`.
pub fn write_observations(path: &Path, fixes: &[Fix]) -> Result<()> {
    use std::io::Write;
    crate::io::write_atomic(path, |w| {
        writeln!(w, "{}", OBSERVATIONS_HEADER.join(",")).map_err(|e| Error::io(path, e))?;
        for f in fixes {
            let q = level_camera(f.camera_yaw.unwrap_or(0.0));
            let q = q.quaternion();
            writeln!(
                w,
                "{},{},{},0,{},{},{},{},{},{}",
                f.t,
                f.x,
                f.y,
                q.w,
                q.i,
                q.j,
                q.k,
                f.inliers,
                sigma_field(f.position_sigma_m)
            )
            .map_err(|e| Error::io(path, e))?;
        }
        Ok(())
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;

    #[test]
    fn level_camera_round_trips_yaw_and_has_opencv_axes() {
        for yaw in [-3.0, -1.0, 0.0, 0.5, 2.0, 3.1] {
            let q = level_camera(yaw);
            let back = camera_yaw(&q).unwrap();
            assert!((back - yaw).abs() < 1e-9, "{yaw} -> {back}");
            // Camera y axis (down) points to world -z.
            assert!(((q * Vector3::y()).z + 1.0).abs() < 1e-9);
            // A right-handed rotation.
            assert!((q.to_rotation_matrix().matrix().determinant() - 1.0).abs() < 1e-9);
        }
        // Looking straight down: no yaw.
        let down = UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0);
        assert!(camera_yaw(&down).is_none());
    }
}
