//! COLMAP camera models: parameters, projection with distortion and its inverse, as COLMAP's
//! `sensor/models.h` defines them.
//!
//! A camera-frame point `(X, Y, Z)` (Z forward) becomes normalised coordinates
//! `(u, v) = (X / Z, Y / Z)`, is distorted to `(u + du, v + dv)` and mapped to pixels by
//! `x = fx · (u + du) + cx`, `y = fy · (v + dv) + cy`. With `r² = u² + v²`:
//!
//! | model | params | `du`, `dv` |
//! |---|---|---|
//! | SIMPLE_PINHOLE | `f, cx, cy` | 0 |
//! | PINHOLE | `fx, fy, cx, cy` | 0 |
//! | SIMPLE_RADIAL | `f, cx, cy, k` | `u·k r²`, `v·k r²` |
//! | RADIAL | `f, cx, cy, k1, k2` | `u·(k1 r² + k2 r⁴)`, `v·(…)` |
//! | OPENCV | `fx, fy, cx, cy, k1, k2, p1, p2` | `u·(k1 r² + k2 r⁴) + 2 p1 u v + p2 (r² + 2u²)`, `v·(…) + 2 p2 u v + p1 (r² + 2v²)` |
//!
//! Unprojection inverts the distortion by Newton iterations on the 2x2 system (COLMAP uses the
//! same fixed-point idea with a numeric Jacobian).

use nalgebra::{Matrix2, Point3, Vector2, Vector3};

/// Camera models of COLMAP with their parameter lists (the ones this project reads and writes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CameraModel {
    /// `f, cx, cy`.
    SimplePinhole,
    /// `fx, fy, cx, cy`.
    Pinhole,
    /// `f, cx, cy, k`.
    SimpleRadial,
    /// `f, cx, cy, k1, k2`.
    Radial,
    /// `fx, fy, cx, cy, k1, k2, p1, p2`.
    Opencv,
}

impl CameraModel {
    /// Every supported model.
    pub const ALL: [CameraModel; 5] = [
        Self::SimplePinhole,
        Self::Pinhole,
        Self::SimpleRadial,
        Self::Radial,
        Self::Opencv,
    ];

    /// COLMAP's model name.
    pub fn name(self) -> &'static str {
        match self {
            Self::SimplePinhole => "SIMPLE_PINHOLE",
            Self::Pinhole => "PINHOLE",
            Self::SimpleRadial => "SIMPLE_RADIAL",
            Self::Radial => "RADIAL",
            Self::Opencv => "OPENCV",
        }
    }

    /// The model of a COLMAP name.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.name() == name)
    }

    /// COLMAP's numeric model id (binary models, `database.db`).
    pub fn id(self) -> i32 {
        match self {
            Self::SimplePinhole => 0,
            Self::Pinhole => 1,
            Self::SimpleRadial => 2,
            Self::Radial => 3,
            Self::Opencv => 4,
        }
    }

    /// The model of a COLMAP numeric id.
    pub fn from_id(id: i64) -> Option<Self> {
        Self::ALL.into_iter().find(|m| i64::from(m.id()) == id)
    }

    /// Number of parameters.
    pub fn num_params(self) -> usize {
        match self {
            Self::SimplePinhole => 3,
            Self::Pinhole => 4,
            Self::SimpleRadial => 4,
            Self::Radial => 5,
            Self::Opencv => 8,
        }
    }
}

/// One camera (intrinsics shared by images).
#[derive(Debug, Clone, PartialEq)]
pub struct Camera {
    /// Camera id.
    pub camera_id: u32,
    /// Model.
    pub model: CameraModel,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// Parameters in the model's order (`params.len() == model.num_params()`; the readers
    /// guarantee it, [`Camera::new`] checks it).
    pub params: Vec<f64>,
}

/// Newton iterations of [`Camera::unproject`].
const UNDISTORT_MAX_ITERATIONS: usize = 100;
/// Convergence threshold of [`Camera::unproject`] in normalised coordinates.
const UNDISTORT_EPS: f64 = 1e-12;

impl Camera {
    /// A camera, or a message when the parameter count does not fit the model.
    pub fn new(
        camera_id: u32,
        model: CameraModel,
        width: u32,
        height: u32,
        params: Vec<f64>,
    ) -> Result<Self, String> {
        if params.len() != model.num_params() {
            return Err(format!(
                "{} takes {} parameters, found {}",
                model.name(),
                model.num_params(),
                params.len()
            ));
        }
        Ok(Self {
            camera_id,
            model,
            width,
            height,
            params,
        })
    }

    /// Parameter `i`, 0 when missing (only a hand-built camera with the wrong count has
    /// missing parameters).
    fn p(&self, i: usize) -> f64 {
        self.params.get(i).copied().unwrap_or(0.0)
    }

    /// Focal lengths and principal point `(fx, fy, cx, cy)`.
    pub fn pinhole(&self) -> (f64, f64, f64, f64) {
        match self.model {
            CameraModel::Pinhole | CameraModel::Opencv => {
                (self.p(0), self.p(1), self.p(2), self.p(3))
            }
            _ => (self.p(0), self.p(0), self.p(1), self.p(2)),
        }
    }

    /// Distortion offset `(du, dv)` of normalised coordinates `(u, v)`.
    pub fn distortion(&self, u: f64, v: f64) -> (f64, f64) {
        let r2 = u * u + v * v;
        match self.model {
            CameraModel::SimplePinhole | CameraModel::Pinhole => (0.0, 0.0),
            CameraModel::SimpleRadial => {
                let radial = self.p(3) * r2;
                (u * radial, v * radial)
            }
            CameraModel::Radial => {
                let radial = self.p(3) * r2 + self.p(4) * r2 * r2;
                (u * radial, v * radial)
            }
            CameraModel::Opencv => {
                let (k1, k2, p1, p2) = (self.p(4), self.p(5), self.p(6), self.p(7));
                let radial = k1 * r2 + k2 * r2 * r2;
                (
                    u * radial + 2.0 * p1 * u * v + p2 * (r2 + 2.0 * u * u),
                    v * radial + 2.0 * p2 * u * v + p1 * (r2 + 2.0 * v * v),
                )
            }
        }
    }

    /// Jacobian of the distorted coordinates `(u + du, v + dv)` with respect to `(u, v)`.
    fn distortion_jacobian(&self, u: f64, v: f64) -> Matrix2<f64> {
        let r2 = u * u + v * v;
        let (radial, dradial_dr2) = match self.model {
            CameraModel::SimplePinhole | CameraModel::Pinhole => (0.0, 0.0),
            CameraModel::SimpleRadial => (self.p(3) * r2, self.p(3)),
            CameraModel::Radial | CameraModel::Opencv => {
                let (k1, k2) = if self.model == CameraModel::Radial {
                    (self.p(3), self.p(4))
                } else {
                    (self.p(4), self.p(5))
                };
                (k1 * r2 + k2 * r2 * r2, k1 + 2.0 * k2 * r2)
            }
        };
        // d(u·radial)/du = radial + u · dradial/dr2 · 2u, etc.
        let mut j = Matrix2::new(
            1.0 + radial + 2.0 * u * u * dradial_dr2,
            2.0 * u * v * dradial_dr2,
            2.0 * u * v * dradial_dr2,
            1.0 + radial + 2.0 * v * v * dradial_dr2,
        );
        if self.model == CameraModel::Opencv {
            let (p1, p2) = (self.p(6), self.p(7));
            j[(0, 0)] += 2.0 * p1 * v + 6.0 * p2 * u;
            j[(0, 1)] += 2.0 * p1 * u + 2.0 * p2 * v;
            j[(1, 0)] += 2.0 * p2 * v + 2.0 * p1 * u;
            j[(1, 1)] += 2.0 * p2 * u + 6.0 * p1 * v;
        }
        j
    }

    /// Pixel of a camera-frame point, `None` behind (or on) the image plane `z <= 0`.
    pub fn project(&self, point_cam: &Point3<f64>) -> Option<[f64; 2]> {
        if point_cam.z <= f64::EPSILON {
            return None;
        }
        let (u, v) = (point_cam.x / point_cam.z, point_cam.y / point_cam.z);
        Some(self.normalized_to_pixel(u, v))
    }

    /// Pixel of undistorted normalised coordinates `(u, v)` (distortion applied).
    pub fn normalized_to_pixel(&self, u: f64, v: f64) -> [f64; 2] {
        let (du, dv) = self.distortion(u, v);
        let (fx, fy, cx, cy) = self.pinhole();
        [fx * (u + du) + cx, fy * (v + dv) + cy]
    }

    /// Undistorted normalised coordinates `(u, v)` of a pixel (the inverse of
    /// [`Camera::normalized_to_pixel`]); `None` when the focal length is zero or the
    /// distortion cannot be inverted there.
    pub fn pixel_to_normalized(&self, xy: [f64; 2]) -> Option<[f64; 2]> {
        let (fx, fy, cx, cy) = self.pinhole();
        if fx == 0.0 || fy == 0.0 {
            return None;
        }
        let target = Vector2::new((xy[0] - cx) / fx, (xy[1] - cy) / fy);
        if !target.iter().all(|v| v.is_finite()) {
            return None;
        }
        let mut x = target;
        for _ in 0..UNDISTORT_MAX_ITERATIONS {
            let (du, dv) = self.distortion(x.x, x.y);
            let residual = Vector2::new(x.x + du, x.y + dv) - target;
            if residual.norm() < UNDISTORT_EPS {
                return Some([x.x, x.y]);
            }
            let step = self.distortion_jacobian(x.x, x.y).lu().solve(&residual)?;
            x -= step;
            if !x.iter().all(|v| v.is_finite()) {
                return None;
            }
        }
        let (du, dv) = self.distortion(x.x, x.y);
        let residual = Vector2::new(x.x + du, x.y + dv) - target;
        (residual.norm() < 1e-8).then_some([x.x, x.y])
    }

    /// Ray direction (camera frame, `z = 1`) of a pixel; `None` as for
    /// [`Camera::pixel_to_normalized`].
    pub fn unproject(&self, xy: [f64; 2]) -> Option<Vector3<f64>> {
        let [u, v] = self.pixel_to_normalized(xy)?;
        Some(Vector3::new(u, v, 1.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn camera(model: CameraModel) -> Camera {
        let params = match model {
            CameraModel::SimplePinhole => vec![500.0, 320.0, 240.0],
            CameraModel::Pinhole => vec![500.0, 510.0, 320.0, 240.0],
            CameraModel::SimpleRadial => vec![500.0, 320.0, 240.0, -0.08],
            CameraModel::Radial => vec![500.0, 320.0, 240.0, -0.08, 0.01],
            CameraModel::Opencv => vec![500.0, 510.0, 320.0, 240.0, -0.1, 0.02, 0.001, -0.002],
        };
        Camera::new(1, model, 640, 480, params).expect("camera")
    }

    #[test]
    fn names_and_ids_round_trip() {
        for m in CameraModel::ALL {
            assert_eq!(CameraModel::from_name(m.name()), Some(m));
            assert_eq!(CameraModel::from_id(m.id().into()), Some(m));
        }
        assert_eq!(CameraModel::from_name("FOV"), None);
        assert_eq!(CameraModel::from_id(7), None);
        assert!(Camera::new(1, CameraModel::Pinhole, 1, 1, vec![1.0]).is_err());
    }

    #[test]
    fn simple_radial_matches_colmap_formula() {
        let c = camera(CameraModel::SimpleRadial);
        let p = Point3::new(0.2, -0.1, 1.0);
        let r2 = 0.05;
        let d = 1.0 + -0.08 * r2;
        let xy = c.project(&p).expect("in front");
        assert!((xy[0] - (500.0 * 0.2 * d + 320.0)).abs() < 1e-12);
        assert!((xy[1] - (500.0 * -0.1 * d + 240.0)).abs() < 1e-12);
        assert!(c.project(&Point3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn unproject_inverts_project_for_every_model() {
        for m in CameraModel::ALL {
            let c = camera(m);
            for &(x, y) in &[(0.0, 0.0), (0.3, -0.2), (-0.5, 0.4), (0.55, 0.45)] {
                let p = Point3::new(x * 2.0, y * 2.0, 2.0);
                let xy = c.project(&p).expect("in front");
                let ray = c.unproject(xy).expect("invertible");
                assert!(
                    (ray - Vector3::new(x, y, 1.0)).norm() < 1e-9,
                    "{m:?} at ({x}, {y}): {ray:?}"
                );
            }
        }
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        for m in CameraModel::ALL {
            let c = camera(m);
            let (u, v) = (0.31, -0.27);
            let j = c.distortion_jacobian(u, v);
            let h = 1e-7;
            let f = |u: f64, v: f64| {
                let (du, dv) = c.distortion(u, v);
                Vector2::new(u + du, v + dv)
            };
            let ju = (f(u + h, v) - f(u - h, v)) / (2.0 * h);
            let jv = (f(u, v + h) - f(u, v - h)) / (2.0 * h);
            assert!((j.column(0) - ju).norm() < 1e-6, "{m:?}");
            assert!((j.column(1) - jv).norm() < 1e-6, "{m:?}");
        }
    }
}
