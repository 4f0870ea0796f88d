//! [`Map::localization_map`]: the whole map loaded into core's
//! [`LocalizationMap`](reloc_pdr_core::relocalization::LocalizationMap) for relocalization
//! (images and cameras, features, 3-D point of every keypoint, 3-D points, the global
//! descriptors and how queries compute theirs, covisibility), through the store's public read
//! API.

use std::collections::HashMap;

use reloc_pdr_core::features::FeatureKind;
use reloc_pdr_core::relocalization::{
    features_from_parts, DbImage, FeatureModelId, GlobalSource, LocalizationMap, QueryCamera,
};
use reloc_pdr_core::retrieval::{GlobalIndex, Vocabulary, NETVLAD_NAME};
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
    /// Loads everything relocalization needs. The map must be a finished map with global
    /// descriptors for every image: VLAD (with its vocabulary) or from a `netvlad` model.
    ///
    /// # Errors
    /// A map without global descriptors or vocabulary, an unknown feature or global model
    /// name, corrupt rows (each names the map file).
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
        let global_source = match &meta.global_model {
            Some(g) if g.name.starts_with("vlad") => GlobalSource::Vlad(
                Vocabulary::from_bytes(
                    &self
                        .blob(VOCABULARY_BLOB)?
                        .ok_or_else(|| bad(format!("the map has no `{VOCABULARY_BLOB}` blob")))?,
                )
                .map_err(|e| bad(e.to_string()))?,
            ),
            Some(g) if g.name == NETVLAD_NAME => GlobalSource::Network(FeatureModelId {
                name: g.name.clone(),
                sha256: g.sha256.clone(),
            }),
            Some(g) => {
                return Err(bad(format!(
                "global model `{}` is not one this program runs (known: vlad-k*, {NETVLAD_NAME})",
                g.name
            )))
            }
            None => return Err(bad("the map has no global descriptors: rebuild it".into())),
        };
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
            global_source,
            global,
            covisibility,
            max_keypoints: meta.max_keypoints,
        };
        map.validate().map_err(|e| bad(e.to_string()))?;
        Ok(map)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};

    use reloc_pdr_core::geometry::Similarity;
    use reloc_pdr_core::retrieval::Vocabulary;

    use super::super::*;
    use super::VOCABULARY_BLOB;
    use crate::colmap::{Camera, CameraModel};

    fn write(path: &std::path::Path, with_vocabulary: bool) {
        let mut w = MapWriter::create(path, DescriptorType::F32).unwrap();
        w.set_meta(&MapMeta {
            kind: StoreKind::Map,
            feature_model: ModelId {
                name: "xfeat".into(),
                sha256: "ab".repeat(32),
            },
            descriptor_dim: 3,
            global_model: Some(ModelId {
                name: "vlad-k2".into(),
                sha256: "cd".repeat(32),
            }),
            world_from_colmap: Similarity::identity(),
            scale_known: false,
            gravity_error_deg: None,
            max_keypoints: None,
            build: serde_json::json!({}),
        })
        .unwrap();
        w.add_camera(&Camera {
            camera_id: 1,
            model: CameraModel::SimpleRadial,
            width: 640,
            height: 480,
            params: vec![500.0, 320.0, 240.0, -0.03],
        })
        .unwrap();
        for id in 1..=2u32 {
            w.add_image(&ImageRecord {
                image_id: id,
                name: format!("{id:05}.png"),
                camera_id: 1,
                cam_from_world: Isometry3::from_parts(
                    Translation3::new(0.5 * f64::from(id), 0.0, 1.0),
                    UnitQuaternion::identity(),
                ),
            })
            .unwrap();
            w.add_features(
                id,
                &ImageFeatures {
                    keypoints: vec![[10.5, 20.5], [30.25, 40.0], [1.0, 2.0]],
                    scores: vec![0.9, 0.5, 0.1],
                    descriptors: vec![1.0, 0.0, 0.0, 0.0, 0.6, 0.8, 0.0, 0.0, 1.0],
                    dim: 3,
                },
            )
            .unwrap();
            w.add_global_descriptor(id, &[f64::from(id) as f32, 0.5, 0.0, 0.0, 0.1, 0.2])
                .unwrap();
        }
        w.add_point(&PointRecord {
            point3d_id: 1,
            xyz: Point3::new(1.0, 2.0, 3.0),
            rgb: [0, 0, 0],
            error: 0.5,
            track: vec![
                Observation {
                    image_id: 1,
                    keypoint_idx: 1,
                },
                Observation {
                    image_id: 2,
                    keypoint_idx: 0,
                },
            ],
        })
        .unwrap();
        w.add_covisibility(1, 2, 1).unwrap();
        if with_vocabulary {
            let v = Vocabulary {
                k: 2,
                dim: 3,
                seed: 1,
                centers: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
            };
            w.add_blob(VOCABULARY_BLOB, &v.to_bytes()).unwrap();
        }
        w.finish().unwrap();
    }

    #[test]
    fn loads_everything_relocalization_needs() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.db");
        write(&p, true);
        let lm = Map::open(&p).unwrap().localization_map().unwrap();
        assert_eq!(lm.images.len(), 2);
        assert_eq!(lm.images[0].point_of_keypoint, vec![None, Some(0), None]);
        assert_eq!(lm.images[1].point_of_keypoint, vec![Some(0), None, None]);
        assert_eq!(lm.points, vec![Point3::new(1.0, 2.0, 3.0)]);
        assert_eq!(lm.covisibility[0], vec![(1, 1)]);
        assert_eq!(lm.images[0].camera.dist, [-0.03, 0.0, 0.0, 0.0]);
        assert_eq!(lm.global.len(), 2);
        assert_eq!(lm.feature_model.sha256, "ab".repeat(32));

        let p2 = dir.path().join("novocab.db");
        write(&p2, false);
        let msg = Map::open(&p2)
            .unwrap()
            .localization_map()
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("novocab.db") && msg.contains(VOCABULARY_BLOB),
            "{msg}"
        );
    }
}
