//! COLMAP sparse models in COLMAP's text format (`cameras.txt`, `images.txt`, `points3D.txt`),
//! read and written exactly as COLMAP's `model_converter --output_type TXT` does.
//!
//! Conventions carried over from COLMAP: an image's pose is `cam_from_world` (COLMAP stores
//! `QW QX QY QZ TX TY TZ` with `x_cam = R x_world + t`); camera frame x right, y down, z
//! forward; pixel coordinates with the centre of the top-left pixel at (0.5, 0.5); ids are
//! positive integers; a 2-D point with no 3-D point has `POINT3D_ID = -1`.

mod read;
mod write;

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Point3};

pub use read::read_text_model;
pub use write::write_text_model;

/// Camera models of COLMAP with their parameter lists (the ones this project meets).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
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
        Some(match name {
            "SIMPLE_PINHOLE" => Self::SimplePinhole,
            "PINHOLE" => Self::Pinhole,
            "SIMPLE_RADIAL" => Self::SimpleRadial,
            "RADIAL" => Self::Radial,
            "OPENCV" => Self::Opencv,
            _ => return None,
        })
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
    /// Parameters in the model's order.
    pub params: Vec<f64>,
}

impl Camera {
    /// Focal lengths and principal point `(fx, fy, cx, cy)`.
    pub fn pinhole(&self) -> (f64, f64, f64, f64) {
        let p = &self.params;
        match self.model {
            CameraModel::Pinhole | CameraModel::Opencv => (p[0], p[1], p[2], p[3]),
            _ => (p[0], p[0], p[1], p[2]),
        }
    }
}

/// One 2-D keypoint of an image and the 3-D point it observes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Point2D {
    /// Pixel position (COLMAP convention).
    pub xy: [f64; 2],
    /// Observed 3-D point, if triangulated.
    pub point3d_id: Option<u64>,
}

/// One registered image.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// Image id.
    pub image_id: u32,
    /// Pose: maps world (model) points into the camera frame.
    pub cam_from_world: Isometry3<f64>,
    /// Camera id.
    pub camera_id: u32,
    /// Image file name, relative to the image folder.
    pub name: String,
    /// Keypoints.
    pub points2d: Vec<Point2D>,
}

impl Image {
    /// Camera centre in the model frame.
    pub fn center(&self) -> Point3<f64> {
        Point3::from(self.cam_from_world.inverse().translation.vector)
    }
}

/// One element of a 3-D point's track.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TrackElement {
    /// Image id.
    pub image_id: u32,
    /// Index into that image's `points2d`.
    pub point2d_idx: u32,
}

/// One triangulated 3-D point.
#[derive(Debug, Clone, PartialEq)]
pub struct Point3D {
    /// Point id.
    pub point3d_id: u64,
    /// Position in the model frame.
    pub xyz: Point3<f64>,
    /// Colour.
    pub rgb: [u8; 3],
    /// Mean reprojection error, pixels.
    pub error: f64,
    /// Observations.
    pub track: Vec<TrackElement>,
}

/// A sparse reconstruction.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Reconstruction {
    /// Cameras by id.
    pub cameras: BTreeMap<u32, Camera>,
    /// Images by id.
    pub images: BTreeMap<u32, Image>,
    /// 3-D points by id.
    pub points3d: BTreeMap<u64, Point3D>,
}

impl Reconstruction {
    /// Checks cross references: every image's camera exists, every track element names an
    /// existing image and 2-D point that refers back to the same 3-D point.
    pub fn check_consistency(&self) -> std::result::Result<(), String> {
        for im in self.images.values() {
            if !self.cameras.contains_key(&im.camera_id) {
                return Err(format!(
                    "image {} uses unknown camera {}",
                    im.image_id, im.camera_id
                ));
            }
            for (k, p) in im.points2d.iter().enumerate() {
                if let Some(id) = p.point3d_id {
                    let Some(pt) = self.points3d.get(&id) else {
                        return Err(format!(
                            "image {} point {k} names unknown 3-D point {id}",
                            im.image_id
                        ));
                    };
                    let back = TrackElement {
                        image_id: im.image_id,
                        point2d_idx: k as u32,
                    };
                    if !pt.track.contains(&back) {
                        return Err(format!(
                            "3-D point {id} does not list image {} point {k}",
                            im.image_id
                        ));
                    }
                }
            }
        }
        for pt in self.points3d.values() {
            for e in &pt.track {
                let ok = self
                    .images
                    .get(&e.image_id)
                    .and_then(|im| im.points2d.get(e.point2d_idx as usize))
                    .is_some_and(|p| p.point3d_id == Some(pt.point3d_id));
                if !ok {
                    return Err(format!(
                        "3-D point {} track element ({}, {}) does not refer back",
                        pt.point3d_id, e.image_id, e.point2d_idx
                    ));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn sample() -> Reconstruction {
        let mut r = Reconstruction::default();
        r.cameras.insert(
            1,
            Camera {
                camera_id: 1,
                model: CameraModel::Pinhole,
                width: 640,
                height: 480,
                params: vec![500.0, 501.0, 320.0, 240.0],
            },
        );
        for id in 1..=2u32 {
            r.images.insert(
                id,
                Image {
                    image_id: id,
                    cam_from_world: Isometry3::from_parts(
                        Translation3::new(0.1 * id as f64, -0.2, 1.5),
                        UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3 * id as f64),
                    ),
                    camera_id: 1,
                    name: format!("{id:05}.png"),
                    points2d: vec![
                        Point2D {
                            xy: [10.5, 20.25],
                            point3d_id: Some(7),
                        },
                        Point2D {
                            xy: [100.0, 200.0],
                            point3d_id: None,
                        },
                    ],
                },
            );
        }
        r.points3d.insert(
            7,
            Point3D {
                point3d_id: 7,
                xyz: Point3::new(1.0, 2.0, 3.0),
                rgb: [10, 20, 30],
                error: 0.5,
                track: vec![
                    TrackElement {
                        image_id: 1,
                        point2d_idx: 0,
                    },
                    TrackElement {
                        image_id: 2,
                        point2d_idx: 0,
                    },
                ],
            },
        );
        r
    }

    #[test]
    fn text_model_round_trips() {
        let r = sample();
        r.check_consistency().expect("consistent");
        let dir = tempfile::tempdir().expect("tmp");
        write_text_model(dir.path(), &r).expect("write");
        let back = read_text_model(dir.path()).expect("read");
        assert_eq!(back.cameras, r.cameras);
        assert_eq!(back.points3d, r.points3d);
        for (id, im) in &r.images {
            let b = &back.images[id];
            assert_eq!(b.name, im.name);
            assert_eq!(b.points2d, im.points2d);
            let d = b.cam_from_world.inverse() * im.cam_from_world;
            assert!(d.translation.vector.norm() < 1e-9 && d.rotation.angle() < 1e-9);
        }
        let c = back.images[&1].center();
        let expect = r.images[&1].cam_from_world.inverse() * Point3::origin();
        assert!((c - expect).norm() < 1e-9);
    }

    #[test]
    fn inconsistent_track_is_reported() {
        let mut r = sample();
        if let Some(p) = r.points3d.get_mut(&7) {
            p.track[1].point2d_idx = 1;
        }
        assert!(r.check_consistency().is_err());
    }
}
