//! The map's world frame from AprilTags (through [`crate::tags`]): scale from `--tag-size`
//! (z up from gravity), or the marker frame of a surveyed tag file (`--tags`).

use std::collections::BTreeMap;

use nalgebra::{Point3, Vector3};

use reloc_pdr_core::geometry::Similarity;
use reloc_pdr_core::{Error, Result};

use super::{BuildConfig, FrameSource};
use crate::colmap::Reconstruction;
use crate::store::TagRecord;
use crate::tags::{
    detect_files, estimate_tag_frame, gravity_error_deg, read_tag_reference, views_from_detections,
    DetectorConfig, TagFamily, TagScaleInput,
};

/// The frame a build ends up with.
#[derive(Debug, Clone)]
pub struct WorldFrame {
    /// `world_from_colmap`.
    pub world_from_colmap: Similarity,
    /// Whether the scale is metric.
    pub scale_known: bool,
    /// Angle between the gravity estimate and the surveyed frame's z, degrees (`--tags`).
    pub gravity_error_deg: Option<f64>,
    /// The tags, map frame.
    pub tags: Vec<TagRecord>,
    /// The tag module's full report (JSON), for the map's build record.
    pub report: serde_json::Value,
}

/// What the frame stage needs, read before any heavy work so that bad input fails early.
#[derive(Debug, Clone)]
pub struct FrameInput {
    scale: TagScaleInput,
    family: TagFamily,
}

/// Reads and checks the frame inputs (the tag file, the family name).
///
/// # Errors
/// A bad tag file (file, line, field) or an unknown family.
pub fn prepare_frame(config: &BuildConfig) -> Result<Option<FrameInput>> {
    Ok(match &config.frame {
        FrameSource::Colmap => None,
        FrameSource::TagSize { size, family } => Some(FrameInput {
            scale: TagScaleInput::Size(*size),
            family: TagFamily::parse(family)?,
        }),
        FrameSource::TagsFile { path, family } => Some(FrameInput {
            scale: TagScaleInput::Reference(read_tag_reference(path)?),
            family: TagFamily::parse(family)?,
        }),
    })
}

/// Detects the tags in every database image and derives the frame.
///
/// # Errors
/// Unreadable images, no tag detected in any image (naming the image folder), no usable tag,
/// a failed world fit.
pub fn recover_frame(
    config: &BuildConfig,
    model: &Reconstruction,
    input: Option<&FrameInput>,
) -> Result<WorldFrame> {
    let Some(input) = input else {
        return Ok(WorldFrame {
            world_from_colmap: Similarity::identity(),
            scale_known: false,
            gravity_error_deg: None,
            tags: Vec::new(),
            report: serde_json::Value::Null,
        });
    };
    let ids: Vec<u32> = model.images.keys().copied().collect();
    let paths: Vec<_> = model
        .images
        .values()
        .map(|im| config.images_dir.join(&im.name))
        .collect();
    let detector = DetectorConfig {
        family: input.family,
        ..DetectorConfig::default()
    };
    let detections: BTreeMap<u32, _> = ids
        .into_iter()
        .zip(detect_files(&paths, &detector)?)
        .collect();
    if detections.values().all(Vec::is_empty) {
        return Err(Error::invalid(
            &config.images_dir,
            format!(
                "no {} AprilTag found in any of the {} database images: --tags / --tag-size \
                 need tags in the mapping images (without either the map keeps the COLMAP frame)",
                input.family.name(),
                detections.len()
            ),
        ));
    }
    let views = views_from_detections(model, &detections, |cam, px| cam.pixel_to_normalized(px))?;
    let cameras: Vec<_> = model.images.values().map(|im| im.cam_from_world).collect();
    let report = estimate_tag_frame(&views, &cameras, &input.scale, &config.tag_frame)?;
    let wfc = Similarity::from_json(&report.world_from_colmap);
    let gravity = report.surveyed_fit().map(|fit| {
        let up = Vector3::from(report.gravity.up);
        gravity_error_deg(&up, &fit)
    });
    let sighted: BTreeMap<u32, [[f64; 3]; 4]> = report.sighted_corners.iter().copied().collect();
    let sizes: BTreeMap<u32, (f64, f64)> = report
        .scale
        .tags
        .iter()
        .map(|t| (t.id, (t.size_m, t.relative_residual)))
        .collect();
    let tags = report
        .tags
        .iter()
        .filter_map(|t| {
            let &(size, residual) = sizes.get(&t.id)?;
            // Corners from the single-view sightings when the tag has some (see tags::pnp).
            let corners = sighted.get(&t.id).copied().unwrap_or(t.corners);
            let c = |k: usize| wfc.apply_point(&Point3::from(corners[k]));
            Some(TagRecord {
                tag_id: t.id,
                size,
                corners: [c(0), c(1), c(2), c(3)],
                views: t.views.len() as u32,
                reprojection_rms_px: t.rms_px,
                edge_residual: residual,
            })
        })
        .collect();
    Ok(WorldFrame {
        world_from_colmap: wfc,
        scale_known: true,
        gravity_error_deg: gravity,
        tags,
        report: serde_json::to_value(&report).unwrap_or(serde_json::Value::Null),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::colmap::{Camera, CameraModel, Image};

    #[test]
    fn images_without_tags_are_a_clear_error() {
        let dir = tempfile::tempdir().expect("tmp");
        let mut model = Reconstruction::default();
        model.cameras.insert(
            1,
            Camera {
                camera_id: 1,
                model: CameraModel::Pinhole,
                width: 64,
                height: 48,
                params: vec![50.0, 50.0, 32.0, 24.0],
            },
        );
        for id in 1..=3u32 {
            let name = format!("{id}.png");
            image::GrayImage::from_pixel(64, 48, image::Luma([128u8]))
                .save(dir.path().join(&name))
                .expect("png");
            model.images.insert(
                id,
                Image {
                    image_id: id,
                    cam_from_world: Default::default(),
                    camera_id: 1,
                    name,
                    points2d: Vec::new(),
                },
            );
        }
        let mut config = BuildConfig::new(
            &dir.path().join("model"),
            dir.path(),
            &dir.path().join("m.db"),
        );
        config.frame = FrameSource::TagSize {
            size: 0.16,
            family: "tag36h11".into(),
        };
        let input = prepare_frame(&config).expect("input");
        let e = recover_frame(&config, &model, input.as_ref()).expect_err("no tags");
        let text = e.to_string();
        assert!(
            text.contains("no tag36h11 AprilTag found in any of the 3"),
            "{text}"
        );
        assert!(text.contains(&dir.path().display().to_string()), "{text}");
    }
}
