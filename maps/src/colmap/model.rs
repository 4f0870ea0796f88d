//! The reconstruction types (images, 2-D and 3-D points, tracks, rigs and frames), their
//! cross-reference check and summary statistics.

use std::collections::{BTreeMap, HashMap, HashSet};

use nalgebra::{Isometry3, Point3};

use super::camera::Camera;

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
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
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

/// Kind of a rig sensor (COLMAP's `SensorType`: `CAMERA` = 0, `IMU` = 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum SensorType {
    /// A camera; its id is a camera id.
    Camera,
    /// An inertial unit (kept for round trips; unused by this project's pipeline).
    Imu,
}

impl SensorType {
    /// COLMAP's numeric value (binary files).
    pub fn id(self) -> i32 {
        match self {
            Self::Camera => 0,
            Self::Imu => 1,
        }
    }

    /// The type of a numeric value.
    pub fn from_id(id: i32) -> Option<Self> {
        match id {
            0 => Some(Self::Camera),
            1 => Some(Self::Imu),
            _ => None,
        }
    }

    /// COLMAP's name (text files).
    pub fn name(self) -> &'static str {
        match self {
            Self::Camera => "CAMERA",
            Self::Imu => "IMU",
        }
    }

    /// The type of a name.
    pub fn from_name(name: &str) -> Option<Self> {
        match name {
            "CAMERA" => Some(Self::Camera),
            "IMU" => Some(Self::Imu),
            _ => None,
        }
    }
}

/// A sensor of a rig: type and id (for cameras, the camera id).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct SensorId {
    /// Kind of sensor.
    pub kind: SensorType,
    /// Id (camera id for cameras).
    pub id: u32,
}

/// A non-reference sensor of a rig with its calibration, if known.
#[derive(Debug, Clone, PartialEq)]
pub struct RigSensor {
    /// The sensor.
    pub sensor: SensorId,
    /// `sensor_from_rig`; `None` when COLMAP has not calibrated it.
    pub sensor_from_rig: Option<Isometry3<f64>>,
}

/// A rig (COLMAP 3.12+ `rigs.bin`/`rigs.txt`): a reference sensor (the rig frame, identity
/// pose) and further sensors posed relative to it.
#[derive(Debug, Clone, PartialEq)]
pub struct Rig {
    /// Rig id.
    pub rig_id: u32,
    /// Reference sensor; `None` for a rig without sensors.
    pub ref_sensor: Option<SensorId>,
    /// The other sensors.
    pub sensors: Vec<RigSensor>,
}

/// One measurement of a frame: a sensor and the id of its data (for cameras, an image id).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct DataId {
    /// The sensor.
    pub sensor: SensorId,
    /// Data id (image id for cameras).
    pub id: u64,
}

/// A frame (COLMAP 3.12+ `frames.bin`/`frames.txt`): one pose of a rig and the data taken at
/// it.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Frame id.
    pub frame_id: u32,
    /// Rig id.
    pub rig_id: u32,
    /// Pose of the rig: maps world points into the rig frame.
    pub rig_from_world: Isometry3<f64>,
    /// Data of the frame.
    pub data_ids: Vec<DataId>,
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
    /// Rigs by id (COLMAP 3.12+ models; empty for older models, which are written without
    /// `rigs`/`frames` files).
    pub rigs: BTreeMap<u32, Rig>,
    /// Frames by id (COLMAP 3.12+ models; empty for older models).
    pub frames: BTreeMap<u32, Frame>,
}

/// Summary figures of a reconstruction ([`Reconstruction::stats`]).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ModelStats {
    /// Cameras.
    pub cameras: usize,
    /// Registered images.
    pub images: usize,
    /// 3-D points.
    pub points3d: usize,
    /// Track elements over all points (observations).
    pub observations: usize,
    /// Observations per 3-D point (0 without points).
    pub mean_track_length: f64,
    /// Observations per image (0 without images).
    pub mean_observations_per_image: f64,
    /// Mean of the points' stored `ERROR` (what `colmap model_analyzer` reports as mean
    /// reprojection error), pixels; 0 without points.
    pub mean_stored_error_px: f64,
    /// Mean reprojection error recomputed here over every observation (project the point
    /// through the image's pose and camera, distance to the keypoint), pixels; 0 without
    /// observations. Observations behind the camera are counted in `behind_camera` only.
    pub mean_reprojection_error_px: f64,
    /// Observations whose point lies behind the observing camera.
    pub behind_camera: usize,
}

impl Reconstruction {
    /// Checks cross references: image names are unique, every image's camera exists, every
    /// track element names an existing image and 2-D point that refers back to the same 3-D
    /// point.
    pub fn check_consistency(&self) -> std::result::Result<(), String> {
        let mut names = HashSet::new();
        for im in self.images.values() {
            if !names.insert(im.name.as_str()) {
                return Err(format!(
                    "image name `{}` appears twice (image {} and an earlier one)",
                    im.name, im.image_id
                ));
            }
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
                let Some(im) = self.images.get(&e.image_id) else {
                    return Err(format!(
                        "3-D point {} track names unknown image {}",
                        pt.point3d_id, e.image_id
                    ));
                };
                let ok = im
                    .points2d
                    .get(e.point2d_idx as usize)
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

    /// Image id by name.
    pub fn image_by_name(&self, name: &str) -> Option<&Image> {
        self.images.values().find(|im| im.name == name)
    }

    /// Summary figures: counts, mean track length, reprojection errors.
    pub fn stats(&self) -> ModelStats {
        let observations: usize = self.points3d.values().map(|p| p.track.len()).sum();
        let mut err_sum = 0.0;
        let mut err_n = 0usize;
        let mut behind = 0usize;
        for p in self.points3d.values() {
            for e in &p.track {
                let Some(im) = self.images.get(&e.image_id) else {
                    continue;
                };
                let (Some(cam), Some(obs)) = (
                    self.cameras.get(&im.camera_id),
                    im.points2d.get(e.point2d_idx as usize),
                ) else {
                    continue;
                };
                match cam.project(&(im.cam_from_world * p.xyz)) {
                    Some(xy) => {
                        err_sum +=
                            ((xy[0] - obs.xy[0]).powi(2) + (xy[1] - obs.xy[1]).powi(2)).sqrt();
                        err_n += 1;
                    }
                    None => behind += 1,
                }
            }
        }
        let per = |a: f64, n: usize| if n == 0 { 0.0 } else { a / n as f64 };
        ModelStats {
            cameras: self.cameras.len(),
            images: self.images.len(),
            points3d: self.points3d.len(),
            observations,
            mean_track_length: per(observations as f64, self.points3d.len()),
            mean_observations_per_image: per(observations as f64, self.images.len()),
            mean_stored_error_px: per(
                self.points3d.values().map(|p| p.error).sum(),
                self.points3d.len(),
            ),
            mean_reprojection_error_px: per(err_sum, err_n),
            behind_camera: behind,
        }
    }

    /// Applies the frames to the images: each image (data of sensor `CAMERA camera_id` in
    /// exactly one frame) gets `cam_from_world = sensor_from_rig · rig_from_world` (identity
    /// `sensor_from_rig` for the rig's reference sensor). Images of a sensor without
    /// calibration keep their stored pose. Without rigs and frames nothing changes.
    pub fn apply_frames(&mut self) -> std::result::Result<(), String> {
        if self.rigs.is_empty() && self.frames.is_empty() {
            return Ok(());
        }
        let mut frame_of: HashMap<u32, u32> = HashMap::new();
        for f in self.frames.values() {
            let rig = self
                .rigs
                .get(&f.rig_id)
                .ok_or_else(|| format!("frame {} names unknown rig {}", f.frame_id, f.rig_id))?;
            for d in &f.data_ids {
                if d.sensor.kind != SensorType::Camera {
                    continue;
                }
                let image_id = u32::try_from(d.id).map_err(|_| {
                    format!("frame {} names image id {} out of range", f.frame_id, d.id)
                })?;
                let Some(im) = self.images.get_mut(&image_id) else {
                    return Err(format!(
                        "frame {} names image {image_id}, which is not in the model",
                        f.frame_id
                    ));
                };
                if im.camera_id != d.sensor.id {
                    return Err(format!(
                        "frame {} lists image {image_id} under camera {}, the image has camera {}",
                        f.frame_id, d.sensor.id, im.camera_id
                    ));
                }
                if let Some(prev) = frame_of.insert(image_id, f.frame_id) {
                    return Err(format!(
                        "image {image_id} belongs to frames {prev} and {}",
                        f.frame_id
                    ));
                }
                let sensor_from_rig = if rig.ref_sensor == Some(d.sensor) {
                    Some(Isometry3::identity())
                } else {
                    let s = rig
                        .sensors
                        .iter()
                        .find(|s| s.sensor == d.sensor)
                        .ok_or_else(|| {
                            format!(
                                "frame {} lists camera {} which rig {} does not have",
                                f.frame_id, d.sensor.id, rig.rig_id
                            )
                        })?;
                    s.sensor_from_rig
                };
                if let Some(s) = sensor_from_rig {
                    im.cam_from_world = s * f.rig_from_world;
                }
            }
        }
        if let Some(im) = self
            .images
            .values()
            .find(|im| !frame_of.contains_key(&im.image_id))
        {
            return Err(format!("image {} belongs to no frame", im.image_id));
        }
        Ok(())
    }
}
