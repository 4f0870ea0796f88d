//! The map store: one SQLite file (rusqlite) holding everything relocalization needs.
//!
//! A map is written by [`MapWriter`] into a temporary sibling file (`.<name>.tmp-<pid>`) inside
//! one transaction and renamed onto the target only by [`MapWriter::finish`]: an interrupted or
//! failed build never leaves a half-written map (the temporary file is removed on drop). It is
//! read by [`Map`], which checks the schema version and, through [`Map::open_for_model`],
//! refuses a map built with a different local-feature model (sha256 of the model file).
//!
//! Frames: image poses are `cam_from_world` and 3-D points are in the **map frame**, which is
//! `world_from_colmap` applied to the COLMAP model (the identity when no world frame was
//! known, a scaled and gravity-aligned frame with tags, the marker frame with `--tags`). The
//! schema is in [`schema`] and docs/FORMATS.md.

mod blob;
mod localization;
mod read;
pub mod schema;
mod write;

use nalgebra::{Isometry3, Point3};
use serde::{Deserialize, Serialize};

use reloc_pdr_core::geometry::Similarity;

pub use blob::{f16_to_f32, f32_to_f16};
pub use localization::query_camera;
pub use read::{Map, MapStats};
pub use write::MapWriter;

/// A network identified by name and the sha256 of its weights file.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ModelId {
    /// Name, e.g. `xfeat`, `superpoint`, `vlad-k64`.
    pub name: String,
    /// Lower-case hex sha256 of the weights file (for a model without weights, of its
    /// defining parameters).
    pub sha256: String,
}

/// What a store file holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StoreKind {
    /// A finished map.
    Map,
    /// One shard of a sharded build: features and verified matches of part of the images.
    Shard {
        /// 1-based shard index.
        index: u32,
        /// Number of shards.
        count: u32,
    },
}

/// Storage type of local descriptors.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DescriptorType {
    /// 32-bit floats (exact).
    #[default]
    F32,
    /// IEEE half floats: half the size, relative error below 1e-3 (enough for L2-normalised
    /// descriptors compared by dot product).
    F16,
}

impl DescriptorType {
    /// Name stored in the `dtype` column.
    pub fn name(self) -> &'static str {
        match self {
            Self::F32 => "f32",
            Self::F16 => "f16",
        }
    }
}

/// The map's header (table `meta`).
#[derive(Debug, Clone, PartialEq)]
pub struct MapMeta {
    /// Map or shard.
    pub kind: StoreKind,
    /// Local-feature model.
    pub feature_model: ModelId,
    /// Local descriptor dimension.
    pub descriptor_dim: usize,
    /// Global-descriptor model, if the map has global descriptors.
    pub global_model: Option<ModelId>,
    /// `world_from_colmap`: the similarity from the COLMAP model frame into the map frame.
    pub world_from_colmap: Similarity,
    /// Whether `world_from_colmap.scale` is a measured metric scale (metres per COLMAP unit).
    pub scale_known: bool,
    /// Angle between the map's z axis and true up, degrees, when a reference frame was given.
    pub gravity_error_deg: Option<f64>,
    /// Keypoints kept per image when the features were extracted (`--max-keypoints`), if known.
    pub max_keypoints: Option<usize>,
    /// Free-form build record (inputs, settings, timings), JSON.
    pub build: serde_json::Value,
}

/// One database image and its pose in the map frame.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageRecord {
    /// Image id (the COLMAP model's).
    pub image_id: u32,
    /// File name relative to the image folder.
    pub name: String,
    /// Camera id.
    pub camera_id: u32,
    /// Pose: map-frame points into the camera frame.
    pub cam_from_world: Isometry3<f64>,
}

/// Local features of one image.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ImageFeatures {
    /// Keypoints in pixels, COLMAP convention (top-left pixel centre at (0.5, 0.5)).
    pub keypoints: Vec<[f32; 2]>,
    /// Detection scores, one per keypoint.
    pub scores: Vec<f32>,
    /// Descriptors, row-major `keypoints.len() × dim`.
    pub descriptors: Vec<f32>,
    /// Descriptor dimension.
    pub dim: usize,
}

/// Verified matches of an image pair (`image_id1 < image_id2`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MatchRecord {
    /// First image.
    pub image_id1: u32,
    /// Second image.
    pub image_id2: u32,
    /// Keypoint index pairs `(in image 1, in image 2)`.
    pub pairs: Vec<[u32; 2]>,
}

/// One observation of a 3-D point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Observation {
    /// Image id.
    pub image_id: u32,
    /// Keypoint index in that image's features.
    pub keypoint_idx: u32,
}

/// A triangulated 3-D point in the map frame.
#[derive(Debug, Clone, PartialEq)]
pub struct PointRecord {
    /// Point id.
    pub point3d_id: u64,
    /// Position, map frame.
    pub xyz: Point3<f64>,
    /// Colour.
    pub rgb: [u8; 3],
    /// Mean reprojection error, pixels.
    pub error: f64,
    /// Observations, sorted.
    pub track: Vec<Observation>,
}

/// A surveyed or triangulated AprilTag.
#[derive(Debug, Clone, PartialEq)]
pub struct TagRecord {
    /// Tag id.
    pub tag_id: u32,
    /// Edge of the black square, metres.
    pub size: f64,
    /// Corners in the map frame, detector order.
    pub corners: [Point3<f64>; 4],
    /// Number of images that saw it.
    pub views: u32,
    /// RMS reprojection error of its corners, pixels.
    pub reprojection_rms_px: f64,
    /// Relative residual of its edge lengths against the scale estimate.
    pub edge_residual: f64,
}

fn sql_err(path: &std::path::Path) -> impl Fn(rusqlite::Error) -> reloc_pdr_core::Error + '_ {
    move |e| reloc_pdr_core::Error::invalid(path, format!("map store (SQLite): {e}"))
}

#[cfg(test)]
mod tests;
