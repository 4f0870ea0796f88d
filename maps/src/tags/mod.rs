//! AprilTags in the database images: detection ([`detect`]), triangulation of each tag's
//! corners with the known poses ([`triangulate`]), and the metric scale, gravity and world
//! frame of the model they give ([`frame`]); surveyed tags from `--tags` ([`reference`]).
//!
//! [`estimate_tag_frame`] runs the last three steps on the detections of a model's images and
//! returns a [`TagFrameReport`]: plain structs (serde) the map store saves.

pub mod detect;
pub mod frame;
pub mod pnp;
pub mod reference;
pub mod triangulate;

use std::collections::BTreeMap;

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use reloc_pdr_core::geometry::{Similarity, SimilarityJson};
use reloc_pdr_core::{Error, Result};

use crate::colmap::{Camera, Reconstruction};

pub use detect::{
    detect_files, load_grey, normalise_contrast, tag36h11_bitmap, DetectorConfig, GreyDecoder,
    TagDetection, TagDetector, TagFamily,
};
pub use frame::{
    estimate_gravity, estimate_scale, fit_world_from_model, gravity_error_deg, rotation_up_to_z,
    CornerResidual, GravityEstimate, GravitySource, ScaleEstimate, TagScale, WorldFit,
    WorldFitConfig,
};
pub use pnp::{
    fit_world_from_sightings, scale_from_sightings, sightings, SightingConfig, SightingScale,
    SightingWorldFit, TagSighting,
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
    /// Single-view (PnP) sightings: the scale and world fit used when there are enough.
    pub sightings: SightingConfig,
}

/// Everything the tags say about a model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TagFrameReport {
    /// Triangulated tags (model frame).
    pub tags: Vec<TriangulatedTag>,
    /// Tags left out and why.
    pub skipped: Vec<SkippedTag>,
    /// Scale from the triangulated tag edges (kept for comparison; used only when the
    /// sightings give no scale).
    pub scale: ScaleEstimate,
    /// Scale from single-view sightings ([`pnp`]), when two sightings of a tag agree.
    #[serde(default)]
    pub sighting_scale: Option<SightingScale>,
    /// The fit on surveyed tags from single-view sightings, with `--tags` (what
    /// `world_from_colmap` is when present).
    #[serde(default)]
    pub sighting_fit: Option<SightingWorldFit>,
    /// Per tag with sightings, its corners (detector order, model frame): the mean over its
    /// sightings at the final scale.
    #[serde(default)]
    pub sighted_corners: Vec<(u32, [[f64; 3]; 4])>,
    /// Gravity in the model frame.
    pub gravity: GravityEstimate,
    /// The fit of the triangulated corners on surveyed tags, with `--tags`.
    pub world_fit: Option<WorldFit>,
    /// `world_from_colmap`: with `--tags` the sighting fit (else the corner fit); with
    /// `--tag-size` the scale (sightings, else edges) × (up onto +z), no translation.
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

    /// The tag-size scale used: from the sightings when there are, else from the edges.
    pub fn metres_per_unit(&self) -> f64 {
        self.sighting_scale
            .as_ref()
            .map_or(self.scale.metres_per_unit, |s| s.metres_per_unit)
    }

    /// The similarity into the surveyed frame (`--tags`): the sighting fit, else the corner
    /// fit.
    pub fn surveyed_fit(&self) -> Option<Similarity> {
        self.sighting_fit
            .as_ref()
            .map(SightingWorldFit::similarity)
            .or_else(|| self.world_fit.as_ref().map(WorldFit::similarity))
    }

    /// Errors against a known `world_from_colmap` (synthetic scenes): relative scale error
    /// (of the reported transform and of the tag-edge estimate) and gravity error in degrees.
    pub fn errors_against(&self, truth: &Similarity) -> FrameErrors {
        let sim = Similarity::from_json(&self.world_from_colmap);
        FrameErrors {
            scale_error: sim.scale / truth.scale - 1.0,
            edge_scale_error: self.scale.metres_per_unit / truth.scale - 1.0,
            tag_scale_error: self.metres_per_unit() / truth.scale - 1.0,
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
    /// `scale / true − 1` of the tag-size scale used ([`TagFrameReport::metres_per_unit`]).
    pub tag_scale_error: f64,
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
    let size_of = |id: u32| match input {
        TagScaleInput::Size(s) => Some(*s),
        TagScaleInput::Reference(r) => r.iter().find(|t| t.id == id).map(|t| t.size_m),
    };
    let scale = estimate_scale(&tags, size_of)?;
    let seen = pnp::sightings(views, size_of, &config.sightings)?;
    let sighting_scale = match pnp::scale_from_sightings(&seen, &config.sightings) {
        Ok(s) => Some(s),
        Err(e) => {
            tracing::warn!("{e}; the scale comes from the triangulated tag edges");
            None
        }
    };
    // Gravity: tag normals from the sightings where a tag has them (a single view's normal
    // is within a few degrees; the triangulated one can be far off), else triangulated.
    let normals = pnp::sighting_normals(&seen);
    let tags_for_gravity: Vec<TriangulatedTag> = tags
        .iter()
        .map(|t| {
            let mut t = t.clone();
            if let Some(n) = normals.get(&t.id) {
                t.normal = [n.x, n.y, n.z];
            }
            t
        })
        .collect();
    let gravity = estimate_gravity(&tags_for_gravity, cameras)?;
    let (world_fit, sighting_fit) = match input {
        TagScaleInput::Reference(r) => {
            let corner_fit = fit_world_from_model(&tags, r, &config.world_fit);
            let u = 1.0
                / sighting_scale
                    .as_ref()
                    .map_or(scale.metres_per_unit, |s| s.metres_per_unit);
            let sighting_fit = match pnp::fit_world_from_sightings(&seen, r, u, &config.sightings) {
                Ok(f) => Some(f),
                Err(e) => {
                    tracing::warn!("{e}; the world frame comes from the triangulated corners");
                    None
                }
            };
            match (corner_fit, sighting_fit) {
                (Err(e), None) => return Err(e),
                (c, f) => (c.ok(), f),
            }
        }
        TagScaleInput::Size(_) => (None, None),
    };
    let metres_per_unit = sighting_scale
        .as_ref()
        .map_or(scale.metres_per_unit, |s| s.metres_per_unit);
    let world_from_colmap = match (&sighting_fit, &world_fit) {
        (Some(f), _) => f.world_from_model,
        (None, Some(f)) => f.world_from_model,
        (None, None) => Similarity::new(
            metres_per_unit,
            rotation_up_to_z(&gravity.up_vector()),
            Vector3::zeros(),
        )
        .to_json(),
    };
    let units_per_metre = 1.0 / Similarity::from_json(&world_from_colmap).scale;
    let mut sums: BTreeMap<u32, ([Vector3<f64>; 4], usize)> = BTreeMap::new();
    for x in &seen {
        let e = sums.entry(x.id).or_insert(([Vector3::zeros(); 4], 0));
        for (k, c) in e.0.iter_mut().enumerate() {
            *c += x.corner(k, units_per_metre).coords;
        }
        e.1 += 1;
    }
    let sighted_corners = sums
        .into_iter()
        .map(|(id, (c, n))| (id, c.map(|v| (v / n as f64).into())))
        .collect();
    tracing::info!(
        tags = tags.len(),
        skipped = skipped.len(),
        sightings = seen.len(),
        scale = metres_per_unit,
        "tag frame"
    );
    Ok(TagFrameReport {
        tags,
        skipped,
        scale,
        sighting_scale,
        sighting_fit,
        sighted_corners,
        gravity,
        world_fit,
        world_from_colmap,
    })
}
