//! Map building (paper section IV-A): from a COLMAP model of the database images to a map
//! file, in stages:
//!
//! 1. read the COLMAP model, check that every image exists in the image folder;
//! 2. extract local features on every database image (rayon over images);
//! 3. choose image pairs ([`pairs`]: COLMAP covisibility, else nearby cameras);
//! 4. match them with the feature preset and verify each match with the known relative pose
//!    ([`verify`]);
//! 5. join the matches into tracks and triangulate them with the known poses
//!    ([`triangulate`], native);
//! 6. the world frame (scale, gravity, marker frame) from AprilTags (run right after step 1,
//!    so that a build without usable tags fails before the feature work);
//! 7. global descriptors for retrieval, covisibility of the new 3-D points;
//! 8. the store ([`crate::store`]), written to a temporary file and renamed at the end.
//!
//! Sharding ([`Work::Shard`]): a shard extracts the features of a deterministic 1/N of the
//! images and matches the pairs whose first image it owns, and writes them to its own store
//! file; [`Work::Merge`] reads the shards instead of extracting and matching, then runs stages
//! 5-8. Every stage is deterministic, so a merged build equals a one-shot build.

pub mod features;
pub mod frame;
pub mod global;
pub mod pairs;
mod run;
pub mod shard;
pub mod triangulate;
pub mod verify;
pub mod view;

use std::path::{Path, PathBuf};

use serde::Serialize;

use reloc_pdr_core::Result;

use crate::store::{DescriptorType, ImageFeatures, ModelId};

pub use pairs::{PairConfig, PairSource};
pub use run::run;
pub use shard::ShardSpec;
pub use triangulate::{TriangulationConfig, TriangulationStats};
pub use verify::VerifyConfig;

/// Local features and matching, as the pipeline uses them (implemented over
/// `reloc_pdr_core::features` by [`OrtFeatures`](features::OrtFeatures), or by
/// anything else that extracts keypoints with descriptors).
pub trait FeatureBackend: Sync {
    /// The model's identity, recorded in the map.
    fn model(&self) -> ModelId;
    /// Keypoints (COLMAP pixel convention) and descriptors of one image file.
    ///
    /// # Errors
    /// An unreadable image, a failing network.
    fn extract(&self, image: &Path) -> Result<ImageFeatures>;
    /// Keypoints kept per image (recorded in the map, so queries use the same budget);
    /// `None` when unbounded.
    fn max_keypoints(&self) -> Option<usize>;
    /// Putative matches `(index in a, index in b)` between two images' features.
    ///
    /// # Errors
    /// Inconsistent descriptors.
    fn match_pair(&self, a: &ImageFeatures, b: &ImageFeatures) -> Result<Vec<[u32; 2]>>;
}

/// Global descriptors of the database images, for retrieval.
pub trait GlobalBackend: Sync {
    /// The model's identity (for VLAD, of its vocabulary settings).
    fn model(&self) -> ModelId;
    /// Whether [`GlobalBackend::describe`] reads the images' local features (VLAD does; a
    /// network reads the photos only, so callers may skip extraction).
    fn uses_local_features(&self) -> bool {
        true
    }
    /// One descriptor per image (in the given order), and named blobs the map keeps (e.g. the
    /// VLAD vocabulary) — the backend may learn from the features first. `tick` is called once
    /// per image described (progress).
    ///
    /// # Errors
    /// A failing network, an unreadable image.
    fn describe(
        &self,
        images: &[(u32, PathBuf, &ImageFeatures)],
        tick: &(dyn Fn() + Sync),
    ) -> Result<GlobalOutput>;
}

/// What a [`GlobalBackend`] produces.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct GlobalOutput {
    /// `(image id, descriptor)`.
    pub descriptors: Vec<(u32, Vec<f32>)>,
    /// `(key, data)` blobs to store.
    pub blobs: Vec<(String, Vec<u8>)>,
}

/// Where the map's world frame comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum FrameSource {
    /// Keep the COLMAP frame (no scale).
    Colmap,
    /// Scale and gravity from AprilTags of this edge length (metres).
    TagSize {
        /// Edge of the black square, metres.
        size: f64,
        /// Tag family name (`tag36h11`).
        family: String,
    },
    /// The marker frame of a surveyed tag file (`world/tags.csv` format).
    TagsFile {
        /// The file.
        path: PathBuf,
        /// Tag family name.
        family: String,
    },
}

/// What this invocation does.
#[derive(Debug, Clone, PartialEq)]
pub enum Work {
    /// Everything, one process.
    OneShot,
    /// Extract and match one shard into its own file.
    Shard(ShardSpec),
    /// Join shard files, then triangulate and finish the map.
    Merge(Vec<PathBuf>),
}

/// Settings of a build.
#[derive(Debug, Clone, PartialEq)]
pub struct BuildConfig {
    /// COLMAP model folder (text or binary).
    pub colmap_dir: PathBuf,
    /// Folder the model's image names are relative to.
    pub images_dir: PathBuf,
    /// Output map (or shard) file.
    pub out: PathBuf,
    /// Optional COLMAP `database.db` of the same images: every model image must be in it under
    /// the same name and id.
    pub database: Option<PathBuf>,
    /// World frame.
    pub frame: FrameSource,
    /// Pair selection.
    pub pairs: PairConfig,
    /// Verification with the known poses.
    pub verify: VerifyConfig,
    /// Triangulation.
    pub triangulation: TriangulationConfig,
    /// Tag triangulation and world fit.
    pub tag_frame: crate::tags::TagFrameConfig,
    /// One-shot, shard or merge.
    pub work: Work,
    /// Storage type of the map's descriptors (shards always store f32).
    pub descriptor_type: DescriptorType,
    /// Model images left out of the map (names as in the model): dropped with their
    /// observations before anything else ([`crate::colmap::Reconstruction::without_images`]),
    /// so the map keeps the model's frame and never saw them (hold-out evaluations).
    pub exclude_images: Vec<String>,
}

impl BuildConfig {
    /// A one-shot build with default settings and no world frame.
    pub fn new(colmap_dir: &Path, images_dir: &Path, out: &Path) -> Self {
        Self {
            colmap_dir: colmap_dir.to_path_buf(),
            images_dir: images_dir.to_path_buf(),
            out: out.to_path_buf(),
            database: None,
            frame: FrameSource::Colmap,
            pairs: PairConfig::default(),
            verify: VerifyConfig::default(),
            triangulation: TriangulationConfig::default(),
            tag_frame: build_tag_frame_config(),
            work: Work::OneShot,
            descriptor_type: DescriptorType::F32,
            exclude_images: Vec::new(),
        }
    }

    /// Checks ranges.
    ///
    /// # Errors
    /// [`reloc_pdr_core::Error::Config`] naming the bad value.
    pub fn validate(&self) -> Result<()> {
        use reloc_pdr_core::Error;
        if let FrameSource::TagSize { size, .. } = &self.frame {
            if !(size.is_finite() && *size > 0.0) {
                return Err(Error::Config(format!("tag size {size} must be positive")));
            }
        }
        if self.pairs.per_image == 0 {
            return Err(Error::Config("pairs per image must be at least 1".into()));
        }
        if !(self.verify.max_epipolar_px > 0.0 && self.triangulation.max_reprojection_px > 0.0) {
            return Err(Error::Config("pixel thresholds must be positive".into()));
        }
        if let Work::Merge(list) = &self.work {
            if list.is_empty() {
                return Err(Error::Config(
                    "--merge needs at least one shard file".into(),
                ));
            }
        }
        Ok(())
    }
}

/// The tag settings of a build: the tag module's defaults with a 4 px RMS (the same as the
/// point triangulation's 4 px; COLMAP-estimated poses reproject tag corners 2-3 px off, so
/// 2 px dropped 7 of the 10 tags of the `tiny` scenario, a training figure) and a 1° ray
/// angle.
pub fn build_tag_frame_config() -> crate::tags::TagFrameConfig {
    let mut c = crate::tags::TagFrameConfig::default();
    c.triangulation.max_rms_px = 4.0;
    c.triangulation.min_ray_angle_deg = 1.0;
    c
}

/// Pipeline stages, for progress reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// Local feature extraction.
    Extract,
    /// Matching and verification.
    Match,
    /// Loading shard files.
    LoadShards,
    /// Triangulation.
    Triangulate,
    /// Tags and world frame.
    Frame,
    /// Global descriptors.
    Global,
    /// Writing the store.
    Store,
}

impl Stage {
    /// A short label.
    pub fn label(self) -> &'static str {
        match self {
            Self::Extract => "extract features",
            Self::Match => "match + verify",
            Self::LoadShards => "load shards",
            Self::Triangulate => "triangulate",
            Self::Frame => "tags / world frame",
            Self::Global => "global descriptors",
            Self::Store => "write map",
        }
    }
}

/// A progress event: a stage starts with `total` work items, advances by one, or ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProgressEvent {
    /// A stage starts.
    Start(Stage, usize),
    /// One item of the current stage is done.
    Advance(Stage),
    /// The stage ended.
    Finish(Stage),
}

/// The summary of a build.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct BuildReport {
    /// Database images.
    pub images: usize,
    /// Model images excluded from the map (`exclude_images`).
    pub excluded_images: usize,
    /// Images whose features this process extracted and stored.
    pub extracted_images: usize,
    /// Pairs chosen.
    pub pairs: usize,
    /// How the pairs were chosen.
    pub pair_source: Option<PairSource>,
    /// Putative matches over the pairs this process matched.
    pub putative_matches: usize,
    /// Matches kept by verification.
    pub verified_matches: usize,
    /// Pairs with verified matches.
    pub verified_pairs: usize,
    /// Triangulation figures (not for a shard).
    pub triangulation: Option<TriangulationStats>,
    /// Metres per COLMAP unit, when measured.
    pub scale: Option<f64>,
    /// Gravity error, degrees, when known.
    pub gravity_error_deg: Option<f64>,
    /// Tags in the map.
    pub tags: usize,
    /// Wall time per stage, seconds.
    pub seconds: Vec<(Stage, f64)>,
    /// Total wall time, seconds.
    pub total_seconds: f64,
}
