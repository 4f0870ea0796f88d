//! AprilTags in the database images: detection ([`detect`]), triangulation of each tag's
//! corners with the known poses ([`triangulate`]), and the metric scale, gravity and world
//! frame of the model they give ([`frame`]); surveyed tags from `--tags` ([`reference`]).
//!
//! [`estimate_tag_frame`] runs the last three steps on the detections of a model's images and
//! returns a [`TagFrameReport`]: plain structs (serde) the map store saves.

pub mod detect;
pub mod frame;
pub mod reference;
pub mod triangulate;

use std::collections::BTreeMap;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use reloc_pdr_core::geometry::{Similarity, SimilarityJson};
use reloc_pdr_core::{Error, Result};

use crate::colmap::{Camera, Reconstruction};

pub use detect::{
    detect_files, load_grey, DetectorConfig, GreyDecoder, TagDetection, TagDetector, TagFamily,
};
pub use frame::{
    estimate_gravity, estimate_scale, fit_world_from_model, gravity_error_deg, rotation_up_to_z,
    CornerResidual, GravityEstimate, GravitySource, ScaleEstimate, TagScale, WorldFit,
    WorldFitConfig,
};
pub use reference::{read_tag_reference, ReferenceTag, TAG_REFERENCE_HEADER};
pub use triangulate::{
    triangulate_tag, SkippedTag, TagView, TriangulatedTag, TriangulationConfig, ViewResidual,
};

/// Where tag sizes come from.
#[derive(Debug, Clone, PartialEq)]
pub enum TagScaleInput {
    /// One size for every tag (`--tag-size`), metres.
    Size(f64),
    /// Surveyed tags (`--tags FILE`): sizes and world corners.
    Reference(Vec<ReferenceTag>),
}

/// Settings of [`estimate_tag_frame`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TagFrameConfig {
    /// Triangulation thresholds.
    pub triangulation: TriangulationConfig,
    /// World fit.
    pub world_fit: WorldFitConfig,
}

/// Everything the tags say about a model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TagFrameReport {
    /// Triangulated tags (model frame).
    pub tags: Vec<TriangulatedTag>,
    /// Tags left out and why.
    pub skipped: Vec<SkippedTag>,
    /// Scale from tag edges.
    pub scale: ScaleEstimate,
    /// Gravity in the model frame.
    pub gravity: GravityEstimate,
    /// The fit on surveyed tags, with `--tags`.
    pub world_fit: Option<WorldFit>,
    /// `world_from_colmap`: the world fit when there is one, else scale × (up onto +z), no
    /// translation.
    pub world_from_colmap: SimilarityJson,
}

impl TagFrameReport {
    /// Up direction in the model frame implied by `world_from_colmap` (z of the world).
    pub fn up_in_model(&self) -> Vector3<f64> {
        Similarity::from_json(&self.world_from_colmap)
            .rotation
            .transpose()
            * Vector3::z()
    }

    /// Errors against a known `world_from_colmap` (synthetic scenes): relative scale error
    /// (of the reported transform and of the tag-edge estimate) and gravity error in degrees.
    pub fn errors_against(&self, truth: &Similarity) -> FrameErrors {
        let sim = Similarity::from_json(&self.world_from_colmap);
        FrameErrors {
            scale_error: sim.scale / truth.scale - 1.0,
            edge_scale_error: self.scale.metres_per_unit / truth.scale - 1.0,
            gravity_error_deg: gravity_error_deg(&self.up_in_model(), truth),
        }
    }
}

/// Errors of a [`TagFrameReport`] against the truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FrameErrors {
    /// `scale / true − 1` of `world_from_colmap`.
    pub scale_error: f64,
    /// `scale / true − 1` of the tag-edge estimate.
    pub edge_scale_error: f64,
    /// Angle between estimated and true up, degrees.
    pub gravity_error_deg: f64,
}

/// Groups detections by tag into [`TagView`]s. `detections` maps a COLMAP image id to its
/// detections (pixels); `unproject(camera, pixel)` returns normalised undistorted coordinates
/// (the camera model's inverse; `None` drops the detection). Images missing from the model are
/// an error; detections of tags absent from `reference` (when given) are kept.
///
/// # Errors
/// [`Error::Config`] naming an image id that is not in the model or a camera that is missing.
pub fn views_from_detections(
    model: &Reconstruction,
    detections: &BTreeMap<u32, Vec<TagDetection>>,
    unproject: impl Fn(&Camera, [f64; 2]) -> Option<[f64; 2]>,
) -> Result<BTreeMap<u32, Vec<TagView>>> {
    let mut out: BTreeMap<u32, Vec<TagView>> = BTreeMap::new();
    for (image_id, dets) in detections {
        let image = model.images.get(image_id).ok_or_else(|| {
            Error::Config(format!(
                "tag detections for image {image_id}, not in the model"
            ))
        })?;
        let camera = model.cameras.get(&image.camera_id).ok_or_else(|| {
            Error::Config(format!(
                "image {image_id} uses camera {}, not in the model",
                image.camera_id
            ))
        })?;
        let (fx, fy, _, _) = camera.pinhole();
        for d in dets {
            let mut corners = [[0.0; 2]; 4];
            let mut ok = true;
            for (k, c) in d.corners.iter().enumerate() {
                match unproject(camera, *c) {
                    Some(n) => corners[k] = n,
                    None => ok = false,
                }
            }
            if ok {
                out.entry(d.id).or_default().push(TagView {
                    image_id: *image_id,
                    cam_from_world: image.cam_from_world,
                    corners,
                    focal_px: 0.5 * (fx + fy),
                });
            }
        }
    }
    Ok(out)
}

/// Normalised coordinates of a pixel for cameras without distortion (PINHOLE,
/// SIMPLE_PINHOLE, or distorted models whose distortion parameters are all zero); `None`
/// otherwise. Cameras with distortion need the camera model's own unprojection.
pub fn unproject_undistorted(camera: &Camera, px: [f64; 2]) -> Option<[f64; 2]> {
    use crate::colmap::CameraModel;
    let distortion_free = match camera.model {
        CameraModel::SimplePinhole | CameraModel::Pinhole => true,
        CameraModel::SimpleRadial => camera.params.get(3).is_some_and(|&k| k == 0.0),
        CameraModel::Radial => camera.params[3..].iter().all(|&k| k == 0.0),
        CameraModel::Opencv => camera.params[4..].iter().all(|&k| k == 0.0),
    };
    if !distortion_free || camera.params.len() != camera.model.num_params() {
        return None;
    }
    let (fx, fy, cx, cy) = camera.pinhole();
    Some([(px[0] - cx) / fx, (px[1] - cy) / fy])
}

/// Triangulates every tag, then estimates scale and gravity and, with surveyed tags, fits
/// `world_from_colmap`. `cameras` are the database images' poses (for gravity).
///
/// # Errors
/// [`Error::Config`] when no tag could be triangulated, none has a size, or the fit fails.
pub fn estimate_tag_frame(
    views: &BTreeMap<u32, Vec<TagView>>,
    cameras: &[nalgebra::Isometry3<f64>],
    input: &TagScaleInput,
    config: &TagFrameConfig,
) -> Result<TagFrameReport> {
    use rayon::prelude::*;
    let results: Vec<std::result::Result<TriangulatedTag, SkippedTag>> = views
        .par_iter()
        .map(|(id, v)| triangulate_tag(*id, v, &config.triangulation))
        .collect();
    let mut tags = Vec::new();
    let mut skipped = Vec::new();
    for r in results {
        match r {
            Ok(t) => tags.push(t),
            Err(s) => skipped.push(s),
        }
    }
    for s in &skipped {
        tracing::debug!(tag = s.id, views = s.views, reason = %s.reason, "tag skipped");
    }
    if tags.is_empty() {
        return Err(Error::Config(format!(
            "no tag could be triangulated ({} seen, {} skipped)",
            views.len(),
            skipped.len()
        )));
    }
    let scale = match input {
        TagScaleInput::Size(s) => estimate_scale(&tags, |_| Some(*s))?,
        TagScaleInput::Reference(r) => {
            estimate_scale(&tags, |id| r.iter().find(|t| t.id == id).map(|t| t.size_m))?
        }
    };
    let gravity = estimate_gravity(&tags, cameras)?;
    let world_fit = match input {
        TagScaleInput::Reference(r) => Some(fit_world_from_model(&tags, r, &config.world_fit)?),
        TagScaleInput::Size(_) => None,
    };
    let world_from_colmap = match &world_fit {
        Some(f) => f.world_from_model,
        None => Similarity::new(
            scale.metres_per_unit,
            rotation_up_to_z(&gravity.up_vector()),
            Vector3::zeros(),
        )
        .to_json(),
    };
    tracing::info!(
        tags = tags.len(),
        skipped = skipped.len(),
        scale = scale.metres_per_unit,
        "tag frame"
    );
    Ok(TagFrameReport {
        tags,
        skipped,
        scale,
        gravity,
        world_fit,
        world_from_colmap,
    })
}
