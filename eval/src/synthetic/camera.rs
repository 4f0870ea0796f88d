//! Camera model of the synthetic phone: pinhole with one radial distortion coefficient
//! (COLMAP's `RADIAL`/`OPENCV` k1 term: `x_d = x (1 + k1 r²)` on normalised coordinates), and
//! the fixed mounting of the rear camera in the phone.
//!
//! Pixel convention is COLMAP's: the centre of the top-left pixel is (0.5, 0.5), so the
//! principal point of a centred camera is (width/2, height/2). Camera frame: x right, y down,
//! z forward (optical axis).

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::Serialize;

/// Newton iterations used to invert the radial distortion.
const UNDISTORT_ITERATIONS: usize = 8;

/// Intrinsics of the synthetic camera.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Intrinsics {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length x, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Radial distortion k1 (0 = pinhole).
    pub k1: f64,
}

impl Intrinsics {
    /// A centred camera of the given horizontal field of view (square pixels).
    pub fn from_hfov(width: u32, height: u32, hfov_deg: f64, k1: f64) -> Self {
        let fx = (width as f64 / 2.0) / (hfov_deg.to_radians() / 2.0).tan();
        Self {
            width,
            height,
            fx,
            fy: fx,
            cx: width as f64 / 2.0,
            cy: height as f64 / 2.0,
            k1,
        }
    }

    /// Projects a point in the camera frame to pixels; `None` behind the camera.
    pub fn project(&self, p_cam: &Vector3<f64>) -> Option<[f64; 2]> {
        if p_cam.z <= 1e-9 {
            return None;
        }
        let (x, y) = (p_cam.x / p_cam.z, p_cam.y / p_cam.z);
        let d = 1.0 + self.k1 * (x * x + y * y);
        Some([self.fx * x * d + self.cx, self.fy * y * d + self.cy])
    }

    /// Whether a pixel position lies inside the image.
    pub fn contains(&self, uv: [f64; 2]) -> bool {
        uv[0] >= 0.0 && uv[1] >= 0.0 && uv[0] < self.width as f64 && uv[1] < self.height as f64
    }

    /// The unit ray (camera frame) through pixel position `(u, v)`.
    pub fn unproject(&self, u: f64, v: f64) -> Vector3<f64> {
        let (xd, yd) = ((u - self.cx) / self.fx, (v - self.cy) / self.fy);
        if self.k1 == 0.0 {
            return Vector3::new(xd, yd, 1.0).normalize();
        }
        let rd = (xd * xd + yd * yd).sqrt();
        // Solve r (1 + k1 r²) = rd for r by Newton's method.
        let mut r = rd;
        for _ in 0..UNDISTORT_ITERATIONS {
            let f = r * (1.0 + self.k1 * r * r) - rd;
            let df = 1.0 + 3.0 * self.k1 * r * r;
            r -= f / df;
        }
        let s = if rd > 1e-12 { r / rd } else { 1.0 };
        Vector3::new(xd * s, yd * s, 1.0).normalize()
    }

    /// The 3x3 calibration matrix (without distortion).
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }
}

/// Rear camera in the phone (Android axes: x right, y up along the screen, z out of the
/// screen): the camera looks along the phone's -z, image x along phone x, image y along
/// phone -y. Placed 5 cm above the phone centre on its back.
pub fn phone_from_cam() -> Isometry3<f64> {
    let r = Rotation3::from_matrix_unchecked(Matrix3::new(
        1.0, 0.0, 0.0, //
        0.0, -1.0, 0.0, //
        0.0, 0.0, -1.0,
    ));
    Isometry3::from_parts(
        Translation3::new(0.0, 0.05, -0.004),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

/// A camera looking along horizontal heading `yaw` (rad, CCW from +x) tilted down by `tilt`
/// (rad), at `position`, as `world_from_cam`.
pub fn world_from_cam_looking(position: Point3<f64>, yaw: f64, tilt: f64) -> Isometry3<f64> {
    let forward = Vector3::new(yaw.cos() * tilt.cos(), yaw.sin() * tilt.cos(), -tilt.sin());
    let right = Vector3::new(yaw.sin(), -yaw.cos(), 0.0);
    let down = forward.cross(&right);
    let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[right, down, forward]));
    Isometry3::from_parts(
        position.coords.into(),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unproject_inverts_project_with_distortion() {
        let k = Intrinsics::from_hfov(640, 480, 65.0, -0.05);
        for &(u, v) in &[(10.0, 20.0), (320.0, 240.0), (600.0, 470.0)] {
            let ray = k.unproject(u, v);
            let p = k.project(&(ray * 3.0)).expect("in front");
            assert!((p[0] - u).abs() < 1e-6 && (p[1] - v).abs() < 1e-6, "{p:?}");
        }
    }

    #[test]
    fn looking_camera_axes() {
        let c = world_from_cam_looking(Point3::new(0.0, 0.0, 1.0), 0.0, 0.0);
        let fwd = c.rotation * Vector3::z();
        let down = c.rotation * Vector3::y();
        assert!((fwd - Vector3::x()).norm() < 1e-12);
        assert!((down + Vector3::z()).norm() < 1e-12);
    }

    #[test]
    fn upright_phone_camera_looks_forward() {
        // Phone upright, screen towards the walker facing +x: phone z = -x, y = +z, x = -y.
        let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[
            Vector3::new(0.0, -1.0, 0.0),
            Vector3::new(0.0, 0.0, 1.0),
            Vector3::new(-1.0, 0.0, 0.0),
        ]));
        let world_from_phone = Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_rotation_matrix(&r),
        );
        let world_from_cam = world_from_phone * phone_from_cam();
        let fwd = world_from_cam.rotation * Vector3::z();
        assert!((fwd - Vector3::x()).norm() < 1e-12);
    }
}
