//! [`LocalizationMap`]: everything a query is localized against, in memory. The core crate
//! cannot read the map store (the store lives in `reloc-pdr-maps`), so the maps crate fills this
//! type (`Map::localization_map`) and tests can build one by hand.

use nalgebra::{Isometry3, Point3, Vector3};

use super::camera::QueryCamera;
use crate::features::{FeatureKind, Features, Keypoint};
use crate::retrieval::{GlobalIndex, Vocabulary};
use crate::{Error, Result};

/// One database image.
#[derive(Debug, Clone, PartialEq)]
pub struct DbImage {
    /// Image id of the map.
    pub image_id: u32,
    /// File name.
    pub name: String,
    /// Its camera.
    pub camera: QueryCamera,
    /// Pose: map-frame points into the camera frame.
    pub cam_from_world: Isometry3<f64>,
    /// Local features (keypoints in pixels, COLMAP convention; descriptors L2-normalised).
    pub features: Features,
    /// Per keypoint, the index into [`LocalizationMap::points`] of its 3-D point.
    pub point_of_keypoint: Vec<Option<u32>>,
}

impl DbImage {
    /// Camera centre in the map frame.
    pub fn centre(&self) -> Point3<f64> {
        self.cam_from_world.inverse() * Point3::origin()
    }

    /// Viewing direction (camera +z) in the map frame, unit.
    pub fn view_direction(&self) -> Vector3<f64> {
        self.cam_from_world.rotation.inverse() * Vector3::z()
    }
}

/// The identity of the feature model a map was built with.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FeatureModelId {
    /// Backend name (`xfeat`, `superpoint`).
    pub name: String,
    /// sha256 of the weights file.
    pub sha256: String,
}

/// Where a query's global descriptor comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum GlobalSource {
    /// VLAD of the query's own local descriptors over the map's vocabulary.
    Vlad(Vocabulary),
    /// A NetVLAD-style network ([`crate::retrieval::GlobalNet`]): queries must run the model
    /// the map was built with (name and sha256 of its file).
    Network(FeatureModelId),
}

/// A map for relocalization.
#[derive(Debug, Clone)]
pub struct LocalizationMap {
    /// Feature model the database features come from (queries must use the same).
    pub feature_model: FeatureModelId,
    /// The backend of that model.
    pub feature_kind: FeatureKind,
    /// Database images, in the map's id order.
    pub images: Vec<DbImage>,
    /// 3-D points, map frame.
    pub points: Vec<Point3<f64>>,
    /// How queries compute the global descriptor the map's images were described with.
    pub global_source: GlobalSource,
    /// Global descriptors, row `i` for `images[i]`.
    pub global: GlobalIndex,
    /// Per image, `(other image index, shared 3-D points)`, most shared first.
    pub covisibility: Vec<Vec<(usize, u32)>>,
    /// Keypoints per image the database features were extracted with (`build-map
    /// --max-keypoints`), when the map records it.
    pub max_keypoints: Option<usize>,
}

impl LocalizationMap {
    /// Checks that the parts agree: one global descriptor and one covisibility list per image,
    /// one 3-D point slot per keypoint, point indices in range, one local descriptor dimension
    /// (for VLAD maps, the vocabulary's), the feature kind's name equal to the model's.
    ///
    /// # Errors
    /// [`Error::Config`] naming the first disagreement.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::Config(format!("localization map: {m}")));
        if self.images.is_empty() {
            return bad("no database images".into());
        }
        if self.feature_kind.name() != self.feature_model.name {
            return bad(format!(
                "feature kind {} but model `{}`",
                self.feature_kind, self.feature_model.name
            ));
        }
        if self.global.len() != self.images.len() || self.covisibility.len() != self.images.len() {
            return bad(format!(
                "{} images, {} global descriptors, {} covisibility lists",
                self.images.len(),
                self.global.len(),
                self.covisibility.len()
            ));
        }
        if let GlobalSource::Vlad(v) = &self.global_source {
            if self.global.dim() != v.k * v.dim {
                return bad(format!(
                    "global descriptors of {} values, vocabulary of {} x {}",
                    self.global.dim(),
                    v.k,
                    v.dim
                ));
            }
        }
        let dim = self.descriptor_dim();
        for (i, im) in self.images.iter().enumerate() {
            let f = &im.features;
            if Some(f.dim) != dim && !f.keypoints.is_empty() {
                return bad(format!(
                    "image {}: {}-D descriptors, the map's are {}-D",
                    im.name,
                    f.dim,
                    dim.unwrap_or(0)
                ));
            }
            if f.descriptors.len() != f.keypoints.len() * f.dim
                || im.point_of_keypoint.len() != f.keypoints.len()
            {
                return bad(format!(
                    "image {}: feature arrays of unequal length",
                    im.name
                ));
            }
            if im
                .point_of_keypoint
                .iter()
                .flatten()
                .any(|&p| p as usize >= self.points.len())
            {
                return bad(format!("image {}: 3-D point index out of range", im.name));
            }
            if self.covisibility[i]
                .iter()
                .any(|&(j, _)| j >= self.images.len())
            {
                return bad(format!("image {}: covisible image out of range", im.name));
            }
        }
        Ok(())
    }

    /// The keypoint budget of the database images, which queries should use too (more query
    /// keypoints than the map has per image only add matching cost): the recorded
    /// `max_keypoints`, else the most keypoints any database image has (the budget whenever one
    /// image reached it); `None` for a map without keypoints.
    pub fn keypoint_budget(&self) -> Option<usize> {
        self.max_keypoints.or_else(|| {
            self.images
                .iter()
                .map(|im| im.features.keypoints.len())
                .max()
                .filter(|&n| n > 0)
        })
    }

    /// Dimension of the local descriptors: the vocabulary's for VLAD maps, else that of the
    /// first image with keypoints (`None` when there is none).
    pub fn descriptor_dim(&self) -> Option<usize> {
        match &self.global_source {
            GlobalSource::Vlad(v) => Some(v.dim),
            GlobalSource::Network(_) => self
                .images
                .iter()
                .find(|im| !im.features.keypoints.is_empty())
                .map(|im| im.features.dim),
        }
    }

    /// Index of the image with this name.
    pub fn image_by_name(&self, name: &str) -> Option<usize> {
        self.images.iter().position(|im| im.name == name)
    }

    /// A copy of this map without image `index` (its keypoints' 3-D points stay, observed by
    /// the other images): for leave-one-out tests of real photos.
    ///
    /// # Errors
    /// [`Error::Config`] for an index out of range or a map of one image.
    pub fn without_image(&self, index: usize) -> Result<Self> {
        if index >= self.images.len() || self.images.len() < 2 {
            return Err(Error::Config(format!(
                "cannot leave image {index} out of a map of {} images",
                self.images.len()
            )));
        }
        let mut images = self.images.clone();
        images.remove(index);
        let remap = |j: usize| if j > index { j - 1 } else { j };
        let covisibility = self
            .covisibility
            .iter()
            .enumerate()
            .filter(|(i, _)| *i != index)
            .map(|(_, l)| {
                l.iter()
                    .filter(|(j, _)| *j != index)
                    .map(|&(j, c)| (remap(j), c))
                    .collect()
            })
            .collect();
        let vectors: Vec<Vec<f32>> = (0..self.global.len())
            .filter(|i| *i != index)
            .map(|i| self.global.vector(i).to_vec())
            .collect();
        let global = GlobalIndex::new(self.global.dim(), &vectors)?;
        Ok(Self {
            feature_model: self.feature_model.clone(),
            feature_kind: self.feature_kind,
            images,
            points: self.points.clone(),
            global_source: self.global_source.clone(),
            global,
            covisibility,
            max_keypoints: self.max_keypoints,
        })
    }
}

/// Builds [`Features`] from stored keypoint coordinates, scores and descriptors of an image of
/// `size = (width, height)` pixels.
pub fn features_from_parts(
    keypoints: &[[f32; 2]],
    scores: &[f32],
    descriptors: Vec<f32>,
    dim: usize,
    size: (usize, usize),
) -> Features {
    Features {
        keypoints: keypoints
            .iter()
            .zip(scores.iter().copied().chain(std::iter::repeat(0.0)))
            .map(|(k, score)| Keypoint {
                x: k[0],
                y: k[1],
                score,
            })
            .collect(),
        descriptors,
        dim,
        width: size.0,
        height: size.1,
    }
}
