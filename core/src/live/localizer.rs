//! What the live pipeline asks of a relocalizer: [`PhotoLocalizer`], one per worker thread (a
//! feature extractor needs `&mut`), answering one [`LocalizeJob`] at a time.

use std::path::Path;

use nalgebra::{Isometry3, UnitQuaternion};

use super::photos::Photo;
use crate::fusion::observations::camera_yaw;
use crate::fusion::Fix;
use crate::Result;

/// Where PDR and the fusion expect the phone, for a relocalizer that restricts its search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PriorHint {
    /// Map frame, metres.
    pub x: f64,
    /// Map frame, metres.
    pub y: f64,
    /// Search radius, metres (fused uncertainty and PDR drift since the estimate).
    pub radius: f64,
}

/// One photo to relocalize, taken at a step.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalizeJob {
    /// Index of the step (0-based, PDR order) the photo was taken at.
    pub step: usize,
    /// Time of that step, seconds (IMU clock).
    pub step_t: f64,
    /// The photo.
    pub photo: Photo,
    /// Optional position prior.
    pub prior: Option<PriorHint>,
}

/// A relocalized camera pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPose {
    /// Camera pose in the map frame (world-from-camera, camera axes as OpenCV: x right, y down,
    /// z forward).
    pub world_from_cam: Isometry3<f64>,
    /// PnP inliers.
    pub inliers: u32,
    /// Horizontal position sigma from the PnP geometry, metres, when the relocalizer gives one.
    pub position_sigma_m: Option<f64>,
}

impl CameraPose {
    /// The fusion fix of this pose at time `t`: camera centre and camera yaw.
    pub fn to_fix(&self, t: f64) -> Fix {
        let c = self.world_from_cam.translation.vector;
        Fix {
            t,
            x: c.x,
            y: c.y,
            camera_yaw: camera_yaw(&self.world_from_cam.rotation),
            inliers: self.inliers,
            position_sigma_m: self.position_sigma_m,
        }
    }

    /// The rotation world-from-camera.
    pub fn rotation(&self) -> UnitQuaternion<f64> {
        self.world_from_cam.rotation
    }
}

/// The answer to a job.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LocalizeAnswer {
    /// The pose, or None when the photo could not be localized.
    pub pose: Option<CameraPose>,
    /// Time of each stage, `(name, milliseconds)`, in order.
    pub stages: Vec<(String, f64)>,
}

/// A relocalizer owned by one worker thread.
pub trait PhotoLocalizer: Send {
    /// Relocalizes the photo of `job`.
    ///
    /// # Errors
    /// When the photo cannot be read or the relocalizer fails (not when the photo simply
    /// cannot be localized: that is `Ok` with no pose).
    fn localize(&mut self, job: &LocalizeJob) -> Result<LocalizeAnswer>;

    /// A short name for logs and summaries.
    fn name(&self) -> &str {
        "localizer"
    }
}

/// Checks that a photo file exists (workers read it themselves), for clear errors up front.
///
/// # Errors
/// [`crate::Error::Invalid`] when missing.
pub fn check_photo(path: &Path) -> Result<()> {
    if path.is_file() {
        Ok(())
    } else {
        Err(crate::Error::invalid(path, "photo file missing"))
    }
}
