//! [`Map::localization_map`]: the whole map loaded into core's
//! [`LocalizationMap`](reloc_pdr_core::relocalization::LocalizationMap) for relocalization
//! (images and cameras, features, 3-D point of every keypoint, 3-D points, VLAD vocabulary and
//! global descriptors, covisibility), through the store's public read API.

use std::collections::HashMap;

use reloc_pdr_core::features::FeatureKind;
use reloc_pdr_core::relocalization::{
    features_from_parts, DbImage, FeatureModelId, LocalizationMap, QueryCamera,
};
use reloc_pdr_core::retrieval::{GlobalIndex, Vocabulary};
use reloc_pdr_core::{Error, Result};

use super::Map;
use crate::build::global::VOCABULARY_BLOB;
use crate::colmap::Camera;

/// The PnP camera of a COLMAP camera (every model the store knows maps onto it exactly).
///
/// # Errors
/// [`Error::Config`] for unusable intrinsics.
pub fn query_camera(camera: &Camera) -> Result<QueryCamera> {
    QueryCamera::from_colmap(
        camera.model.name(),
        camera.width,
        camera.height,
        &camera.params,
    )
}

impl Map {
    /// Loads everything relocalization needs. The map must be a finished map with VLAD global
    /// descriptors for every image.
    ///
    /// # Errors
    /// A map without global descriptors or vocabulary, an unknown feature model name, corrupt
    /// rows (each names the map file).
    pub fn localization_map(&self) -> Result<LocalizationMap> {
        let path = self.path().to_path_buf();
        let bad = |m: String| Error::invalid(&path, m);
        let meta = self.meta();
        let feature_kind: FeatureKind = meta.feature_model.name.parse().map_err(|_| {
            bad(format!(
                "feature model `{}` is not one this program runs",
                meta.feature_model.name
            ))
        })?;
        match &meta.global_model {
            Some(g) if g.name.starts_with("vlad") => {}
            Some(g) => {
                return Err(bad(format!(
                    "global model `{}`: relocalization reads VLAD maps only",
                    g.name
                )))
            }
            None => return Err(bad("the map has no global descriptors: rebuild it".into())),
        }
        let vocabulary = Vocabulary::from_bytes(
            &self
                .blob(VOCABULARY_BLOB)?
                .ok_or_else(|| bad(format!("the map has no `{VOCABULARY_BLOB}` blob")))?,
        )
        .map_err(|e| bad(e.to_string()))?;
        let cameras: HashMap<u32, QueryCamera> = self
            .cameras()?
            .iter()
            .map(|c| {
                query_camera(c)
                    .map(|q| (c.camera_id, q))
                    .map_err(|e| bad(format!("camera {}: {e}", c.camera_id)))
            })
            .collect::<Result<_>>()?;
        let records = self.images()?;
        let index_of: HashMap<u32, usize> = records
            .iter()
            .enumerate()
            .map(|(i, r)| (r.image_id, i))
            .collect();

        // 3-D points and, per image, keypoint -> point index.
        let points = self.points()?;
        let mut point_of: Vec<HashMap<u32, u32>> = vec![HashMap::new(); records.len()];
        for (pi, p) in points.iter().enumerate() {
            for o in &p.track {
                let i = *index_of.get(&o.image_id).ok_or_else(|| {
                    bad(format!(
                        "point {} observed in unknown image {}",
                        p.point3d_id, o.image_id
                    ))
                })?;
                point_of[i].insert(o.keypoint_idx, pi as u32);
            }
        }

        let mut globals: HashMap<u32, Vec<f32>> = self.global_descriptors()?.into_iter().collect();
        let mut images = Vec::with_capacity(records.len());
        let mut vectors = Vec::with_capacity(records.len());
        let mut covisibility = Vec::with_capacity(records.len());
        for (i, r) in records.iter().enumerate() {
            let camera = *cameras
                .get(&r.camera_id)
                .ok_or_else(|| bad(format!("image {}: unknown camera {}", r.name, r.camera_id)))?;
            let f = self.features(r.image_id)?;
            let n = f.keypoints.len();
            if let Some(k) = point_of[i].keys().find(|k| **k as usize >= n) {
                return Err(bad(format!(
                    "image {}: observation of keypoint {k}, the image has {n}",
                    r.name
                )));
            }
            let point_of_keypoint = (0..n as u32)
                .map(|k| point_of[i].get(&k).copied())
                .collect();
            let features = features_from_parts(
                &f.keypoints,
                &f.scores,
                f.descriptors,
                f.dim,
                (camera.width as usize, camera.height as usize),
            );
            vectors.push(
                globals
                    .remove(&r.image_id)
                    .ok_or_else(|| bad(format!("image {} has no global descriptor", r.name)))?,
            );
            covisibility.push(
                self.covisible(r.image_id, usize::MAX)?
                    .into_iter()
                    .filter_map(|(other, n)| index_of.get(&other).map(|&j| (j, n)))
                    .collect(),
            );
            images.push(DbImage {
                image_id: r.image_id,
                name: r.name.clone(),
                camera,
                cam_from_world: r.cam_from_world,
                features,
                point_of_keypoint,
            });
        }
        let dim = vectors.first().map_or(0, Vec::len);
        let global = GlobalIndex::new(dim, &vectors).map_err(|e| bad(e.to_string()))?;
        let map = LocalizationMap {
            feature_model: FeatureModelId {
                name: meta.feature_model.name.clone(),
                sha256: meta.feature_model.sha256.clone(),
            },
            feature_kind,
            images,
            points: points.iter().map(|p| p.xyz).collect(),
            vocabulary,
            global,
            covisibility,
        };
        map.validate().map_err(|e| bad(e.to_string()))?;
        Ok(map)
    }
}
