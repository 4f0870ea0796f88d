//! A database image as geometry: its camera and known pose.

use nalgebra::{Isometry3, Point3, Vector2};

use crate::colmap::Camera;

/// One posed image: camera intrinsics and `cam_from_world` (COLMAP frame).
#[derive(Debug, Clone, Copy)]
pub struct View<'a> {
    /// Intrinsics.
    pub camera: &'a Camera,
    /// Pose.
    pub cam_from_world: Isometry3<f64>,
}

impl View<'_> {
    /// Normalised image coordinates `(x/z, y/z)` of a pixel (distortion removed).
    pub fn normalized(&self, xy: [f32; 2]) -> Option<Vector2<f64>> {
        self.camera
            .pixel_to_normalized([f64::from(xy[0]), f64::from(xy[1])])
            .map(|[u, v]| Vector2::new(u, v))
    }

    /// Pixel of a world point, `None` behind the camera.
    pub fn project(&self, x_world: &Point3<f64>) -> Option<[f64; 2]> {
        self.camera.project(&(self.cam_from_world * x_world))
    }

    /// Mean focal length, pixels (to turn normalised distances into pixels).
    pub fn focal(&self) -> f64 {
        let (fx, fy, _, _) = self.camera.pinhole();
        0.5 * (fx + fy)
    }

    /// Camera centre, world frame.
    pub fn center(&self) -> Point3<f64> {
        self.cam_from_world.inverse() * Point3::origin()
    }
}
