//! Reading a map: indexed look-ups, nothing loaded until asked for.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion};
use rusqlite::{params, Connection, OpenFlags, OptionalExtension};
use serde::Serialize;

use reloc_pdr_core::geometry::{Similarity, SimilarityJson};
use reloc_pdr_core::{Error, Result};

use super::blob;
use super::schema::SCHEMA_VERSION;
use super::{
    sql_err, ImageFeatures, ImageRecord, MapMeta, MatchRecord, ModelId, Observation, PointRecord,
    StoreKind, TagRecord,
};
use crate::colmap::{Camera, CameraModel};

/// An open map (read-only).
#[derive(Debug)]
pub struct Map {
    conn: Connection,
    path: PathBuf,
    meta: MapMeta,
    dtype_f16: bool,
}

/// Summary figures of a map.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MapStats {
    /// Database images.
    pub images: usize,
    /// Cameras.
    pub cameras: usize,
    /// Keypoints over all images.
    pub keypoints: usize,
    /// Triangulated 3-D points.
    pub points3d: usize,
    /// Observations of 3-D points.
    pub observations: usize,
    /// Mean track length (observations per point), 0 without points.
    pub mean_track_length: f64,
    /// Mean reprojection error over all observations, pixels.
    pub mean_reprojection_error_px: f64,
    /// Image pairs with verified matches.
    pub matched_pairs: usize,
    /// Images with a global descriptor.
    pub global_descriptors: usize,
    /// Tags.
    pub tags: usize,
}

impl Map {
    /// Opens a map, checking the schema version. Does not check the feature model: use
    /// [`Map::open_for_model`] before querying the map with features of a given network.
    ///
    /// # Errors
    /// A missing file, a file that is not a map, another schema version.
    pub fn open(path: &Path) -> Result<Self> {
        if !path.is_file() {
            return Err(Error::invalid(path, "no such map file"));
        }
        let conn = Connection::open_with_flags(
            path,
            OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )
        .map_err(sql_err(path))?;
        let get = |key: &str| -> Result<Option<String>> {
            conn.query_row("SELECT value FROM meta WHERE key = ?1", [key], |r| r.get(0))
                .optional()
                .map_err(|e| {
                    Error::invalid(path, format!("not a reloc-pdr map (table `meta`: {e})"))
                })
        };
        let need = |key: &str| -> Result<String> {
            get(key)?.ok_or_else(|| Error::invalid(path, format!("map header lacks `{key}`")))
        };
        let version: i64 = need("schema_version")?
            .parse()
            .map_err(|_| Error::invalid(path, "map header: `schema_version` is not an integer"))?;
        if version != SCHEMA_VERSION {
            return Err(Error::invalid(
                path,
                format!(
                    "map schema version {version}, this program reads version {SCHEMA_VERSION}: rebuild the map"
                ),
            ));
        }
        let kind = match need("kind")?.as_str() {
            "map" => StoreKind::Map,
            "shard" => {
                let s = need("shard")?;
                let (k, n) = s
                    .split_once('/')
                    .and_then(|(k, n)| Some((k.parse().ok()?, n.parse().ok()?)))
                    .ok_or_else(|| Error::invalid(path, format!("map header: bad shard `{s}`")))?;
                StoreKind::Shard { index: k, count: n }
            }
            other => {
                return Err(Error::invalid(
                    path,
                    format!("map header: unknown kind `{other}`"),
                ))
            }
        };
        let feature_model = ModelId {
            name: need("feature_model_name")?,
            sha256: need("feature_model_sha256")?,
        };
        let descriptor_dim = need("descriptor_dim")?
            .parse()
            .map_err(|_| Error::invalid(path, "map header: bad `descriptor_dim`"))?;
        let dtype_f16 = need("descriptor_dtype")? == "f16";
        let global_model = match (get("global_model_name")?, get("global_model_sha256")?) {
            (Some(name), Some(sha256)) => Some(ModelId { name, sha256 }),
            _ => None,
        };
        let wfc: SimilarityJson = serde_json::from_str(&need("world_from_colmap")?)
            .map_err(|e| Error::invalid(path, format!("map header: `world_from_colmap`: {e}")))?;
        let gravity_error_deg = match get("gravity_error_deg")? {
            Some(s) => Some(
                s.parse()
                    .map_err(|_| Error::invalid(path, "map header: bad `gravity_error_deg`"))?,
            ),
            None => None,
        };
        let max_keypoints = match get("max_keypoints")? {
            Some(s) => Some(
                s.parse::<usize>()
                    .ok()
                    .filter(|&n| n > 0)
                    .ok_or_else(|| Error::invalid(path, "map header: bad `max_keypoints`"))?,
            ),
            None => None,
        };
        let build = serde_json::from_str(&need("build")?)
            .map_err(|e| Error::invalid(path, format!("map header: `build`: {e}")))?;
        let meta = MapMeta {
            kind,
            feature_model,
            descriptor_dim,
            global_model,
            world_from_colmap: Similarity::from_json(&wfc),
            scale_known: need("scale_known")? == "1",
            gravity_error_deg,
            max_keypoints,
            build,
        };
        Ok(Map {
            conn,
            path: path.to_path_buf(),
            meta,
            dtype_f16,
        })
    }

    /// Opens a map to be queried with features of `model`; refuses a map built with another
    /// feature model (different name or sha256).
    ///
    /// # Errors
    /// As [`Map::open`], and the model mismatch.
    pub fn open_for_model(path: &Path, model: &ModelId) -> Result<Self> {
        let map = Self::open(path)?;
        let built = &map.meta.feature_model;
        if built != model {
            return Err(Error::invalid(
                path,
                format!(
                    "the map was built with feature model `{}` (sha256 {}), not `{}` (sha256 {}): \
                     use the same model or rebuild the map",
                    built.name, built.sha256, model.name, model.sha256
                ),
            ));
        }
        Ok(map)
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The header.
    pub fn meta(&self) -> &MapMeta {
        &self.meta
    }

    fn bad(&self, what: String) -> Error {
        Error::invalid(&self.path, format!("corrupt map: {what}"))
    }

    /// All cameras.
    ///
    /// # Errors
    /// SQLite errors, corrupt rows.
    pub fn cameras(&self) -> Result<Vec<Camera>> {
        let mut st = self
            .conn
            .prepare_cached(
                "SELECT camera_id, model, width, height, params FROM cameras ORDER BY camera_id",
            )
            .map_err(sql_err(&self.path))?;
        let rows = st
            .query_map([], |r| {
                Ok((
                    r.get::<_, u32>(0)?,
                    r.get::<_, String>(1)?,
                    r.get::<_, u32>(2)?,
                    r.get::<_, u32>(3)?,
                    r.get::<_, Vec<u8>>(4)?,
                ))
            })
            .map_err(sql_err(&self.path))?;
        let mut out = Vec::new();
        for row in rows {
            let (camera_id, model, width, height, params) = row.map_err(sql_err(&self.path))?;
            let model = CameraModel::from_name(&model)
                .ok_or_else(|| self.bad(format!("camera {camera_id}: unknown model `{model}`")))?;
            let params = blob::to_f64(&params)
                .filter(|p| p.len() == model.num_params())
                .ok_or_else(|| self.bad(format!("camera {camera_id}: bad parameter blob")))?;
            out.push(Camera {
                camera_id,
                model,
                width,
                height,
                params,
            });
        }
        Ok(out)
    }

    /// All images with their map-frame poses, by id.
    ///
    /// # Errors
    /// SQLite errors.
    pub fn images(&self) -> Result<Vec<ImageRecord>> {
        let mut st = self
            .conn
            .prepare_cached(
                "SELECT image_id, name, camera_id, qw, qx, qy, qz, tx, ty, tz FROM images ORDER BY image_id",
            )
            .map_err(sql_err(&self.path))?;
        let rows = st
            .query_map([], |r| {
                let q = Quaternion::new(r.get(3)?, r.get(4)?, r.get(5)?, r.get(6)?);
                let t = Translation3::new(r.get(7)?, r.get(8)?, r.get(9)?);
                Ok(ImageRecord {
                    image_id: r.get(0)?,
                    name: r.get(1)?,
                    camera_id: r.get(2)?,
                    cam_from_world: Isometry3::from_parts(t, UnitQuaternion::from_quaternion(q)),
                })
            })
            .map_err(sql_err(&self.path))?;
        rows.collect::<rusqlite::Result<Vec<_>>>()
            .map_err(sql_err(&self.path))
    }

    /// The local features of one image (an indexed look-up).
    ///
    /// # Errors
    /// An unknown image, corrupt blobs.
    pub fn features(&self, image_id: u32) -> Result<ImageFeatures> {
        let row = self
            .conn
            .prepare_cached(
                "SELECT k.count, k.xy, k.scores, d.cols, d.data FROM keypoints k \
                 JOIN descriptors d ON d.image_id = k.image_id WHERE k.image_id = ?1",
            )
            .map_err(sql_err(&self.path))?
            .query_row([image_id], |r| {
                Ok((
                    r.get::<_, u32>(0)? as usize,
                    r.get::<_, Vec<u8>>(1)?,
                    r.get::<_, Vec<u8>>(2)?,
                    r.get::<_, u32>(3)? as usize,
                    r.get::<_, Vec<u8>>(4)?,
                ))
            })
            .optional()
            .map_err(sql_err(&self.path))?
            .ok_or_else(|| {
                Error::invalid(&self.path, format!("no features for image {image_id}"))
            })?;
        let (n, xy, scores, dim, data) = row;
        let xy = blob::to_f32(&xy).filter(|v| v.len() == 2 * n);
        let scores = blob::to_f32(&scores).filter(|v| v.len() == n);
        let desc = if self.dtype_f16 {
            blob::f16_to_f32_vec(&data)
        } else {
            blob::to_f32(&data)
        }
        .filter(|v| v.len() == n * dim);
        match (xy, scores, desc) {
            (Some(xy), Some(scores), Some(descriptors)) => Ok(ImageFeatures {
                keypoints: xy.chunks_exact(2).map(|c| [c[0], c[1]]).collect(),
                scores,
                descriptors,
                dim,
            }),
            _ => Err(self.bad(format!("image {image_id}: feature blobs of wrong length"))),
        }
    }

    /// The 3-D point a keypoint observes, if any.
    ///
    /// # Errors
    /// SQLite errors.
    pub fn point_of_keypoint(&self, image_id: u32, keypoint_idx: u32) -> Result<Option<u64>> {
        self.conn
            .prepare_cached(
                "SELECT point3d_id FROM observations WHERE image_id = ?1 AND keypoint_idx = ?2",
            )
            .map_err(sql_err(&self.path))?
            .query_row(params![image_id, keypoint_idx], |r| r.get::<_, i64>(0))
            .optional()
            .map(|o| o.map(|v| v as u64))
            .map_err(sql_err(&self.path))
    }

    /// `(keypoint index, 3-D point id)` of every triangulated keypoint of an image.
    ///
    /// # Errors
    /// SQLite errors.
    pub fn points_of_image(&self, image_id: u32) -> Result<Vec<(u32, u64)>> {
        let mut st = self
            .conn
            .prepare_cached(
                "SELECT keypoint_idx, point3d_id FROM observations WHERE image_id = ?1 ORDER BY keypoint_idx",
            )
            .map_err(sql_err(&self.path))?;
        let rows = st
            .query_map([image_id], |r| Ok((r.get(0)?, r.get::<_, i64>(1)? as u64)))
            .map_err(sql_err(&self.path))?;
        rows.collect::<rusqlite::Result<Vec<_>>>()
            .map_err(sql_err(&self.path))
    }

    /// One 3-D point with its track.
    ///
    /// # Errors
    /// SQLite errors.
    pub fn point(&self, point3d_id: u64) -> Result<Option<PointRecord>> {
        let id = point3d_id as i64;
        let head = self
            .conn
            .prepare_cached("SELECT x, y, z, r, g, b, error FROM points3d WHERE point3d_id = ?1")
            .map_err(sql_err(&self.path))?
            .query_row([id], |r| {
                Ok((
                    Point3::new(r.get(0)?, r.get(1)?, r.get(2)?),
                    [r.get(3)?, r.get(4)?, r.get(5)?],
                    r.get::<_, f64>(6)?,
                ))
            })
            .optional()
            .map_err(sql_err(&self.path))?;
        let Some((xyz, rgb, error)) = head else {
            return Ok(None);
        };
        let mut st = self
            .conn
            .prepare_cached(
                "SELECT image_id, keypoint_idx FROM observations WHERE point3d_id = ?1 \
                 ORDER BY image_id, keypoint_idx",
            )
            .map_err(sql_err(&self.path))?;
        let track = st
            .query_map([id], |r| {
                Ok(Observation {
                    image_id: r.get(0)?,
                    keypoint_idx: r.get(1)?,
                })
            })
            .map_err(sql_err(&self.path))?
            .collect::<rusqlite::Result<Vec<_>>>()
            .map_err(sql_err(&self.path))?;
        Ok(Some(PointRecord {
            point3d_id,
            xyz,
            rgb,
            error,
            track,
        }))
    }

    /// All 3-D points with their tracks, by id.
    ///
    /// # Errors
    /// SQLite errors.
    pub fn points(&self) -> Result<Vec<PointRecord>> {
        let mut st = self
            .conn
            .prepare_cached(
                "SELECT point3d_id, x, y, z, r, g, b, error FROM points3d ORDER BY point3d_id",
            )
            .map_err(sql_err(&self.path))?;
        let mut points: Vec<PointRecord> = st
            .query_map([], |r| {
                Ok(PointRecord {
                    point3d_id: r.get::<_, i64>(0)? as u64,
                    xyz: Point3::new(r.get(1)?, r.get(2)?, r.get(3)?),
                    rgb: [r.get(4)?, r.get(5)?, r.get(6)?],
                    error: r.get(7)?,
                    track: Vec::new(),
                })
            })
            .map_err(sql_err(&self.path))?
            .collect::<rusqlite::Result<Vec<_>>>()
            .map_err(sql_err(&self.path))?;
        let index: std::collections::HashMap<u64, usize> = points
            .iter()
            .enumerate()
            .map(|(i, p)| (p.point3d_id, i))
            .collect();
        let mut st = self
            .conn
            .prepare_cached("SELECT point3d_id, image_id, keypoint_idx FROM observations")
            .map_err(sql_err(&self.path))?;
        let rows = st
            .query_map([], |r| {
                Ok((
                    r.get::<_, i64>(0)? as u64,
                    Observation {
                        image_id: r.get(1)?,
                        keypoint_idx: r.get(2)?,
                    },
                ))
            })
            .map_err(sql_err(&self.path))?;
        for row in rows {
            let (pid, o) = row.map_err(sql_err(&self.path))?;
            let i = *index
                .get(&pid)
                .ok_or_else(|| self.bad(format!("observation of unknown point {pid}")))?;
            points[i].track.push(o);
        }
        for p in &mut points {
            p.track.sort();
        }
        Ok(points)
    }

    /// All verified matches, by pair.
    ///
    /// # Errors
    /// SQLite errors, corrupt blobs.
    pub fn matches(&self) -> Result<Vec<MatchRecord>> {
        let mut st = self
            .conn
            .prepare_cached(
                "SELECT image_id1, image_id2, count, data FROM matches ORDER BY image_id1, image_id2",
            )
            .map_err(sql_err(&self.path))?;
        let rows = st
            .query_map([], |r| {
                Ok((
                    r.get::<_, u32>(0)?,
                    r.get::<_, u32>(1)?,
                    r.get::<_, u32>(2)? as usize,
                    r.get::<_, Vec<u8>>(3)?,
                ))
            })
            .map_err(sql_err(&self.path))?;
        let mut out = Vec::new();
        for row in rows {
            let (a, b, n, data) = row.map_err(sql_err(&self.path))?;
            let flat = blob::to_u32(&data)
                .filter(|v| v.len() == 2 * n)
                .ok_or_else(|| self.bad(format!("matches {a}-{b}: blob of wrong length")))?;
            out.push(MatchRecord {
                image_id1: a,
                image_id2: b,
                pairs: flat.chunks_exact(2).map(|c| [c[0], c[1]]).collect(),
            });
        }
        Ok(out)
    }

    /// Images sharing 3-D points with `image_id`, most shared first (ties by id), at most
    /// `limit`: `(other image, shared points)`.
    ///
    /// # Errors
    /// SQLite errors.
    pub fn covisible(&self, image_id: u32, limit: usize) -> Result<Vec<(u32, u32)>> {
        let mut st = self
            .conn
            .prepare_cached(
                "SELECT other_id, shared_points FROM covisibility WHERE image_id = ?1 \
                 ORDER BY shared_points DESC, other_id LIMIT ?2",
            )
            .map_err(sql_err(&self.path))?;
        let rows = st
            .query_map(params![image_id, limit as i64], |r| {
                Ok((r.get(0)?, r.get(1)?))
            })
            .map_err(sql_err(&self.path))?;
        rows.collect::<rusqlite::Result<Vec<_>>>()
            .map_err(sql_err(&self.path))
    }

    /// Every image's global descriptor, by image id.
    ///
    /// # Errors
    /// SQLite errors, corrupt blobs.
    pub fn global_descriptors(&self) -> Result<Vec<(u32, Vec<f32>)>> {
        let mut st = self
            .conn
            .prepare_cached("SELECT image_id, dim, data FROM global_descriptors ORDER BY image_id")
            .map_err(sql_err(&self.path))?;
        let rows = st
            .query_map([], |r| {
                Ok((
                    r.get::<_, u32>(0)?,
                    r.get::<_, u32>(1)? as usize,
                    r.get::<_, Vec<u8>>(2)?,
                ))
            })
            .map_err(sql_err(&self.path))?;
        let mut out = Vec::new();
        for row in rows {
            let (id, dim, data) = row.map_err(sql_err(&self.path))?;
            let v = blob::to_f32(&data)
                .filter(|v| v.len() == dim)
                .ok_or_else(|| self.bad(format!("global descriptor of image {id}")))?;
            out.push((id, v));
        }
        Ok(out)
    }

    /// A named blob.
    ///
    /// # Errors
    /// SQLite errors.
    pub fn blob(&self, key: &str) -> Result<Option<Vec<u8>>> {
        self.conn
            .prepare_cached("SELECT data FROM blobs WHERE key = ?1")
            .map_err(sql_err(&self.path))?
            .query_row([key], |r| r.get(0))
            .optional()
            .map_err(sql_err(&self.path))
    }

    /// All tags, by id.
    ///
    /// # Errors
    /// SQLite errors, corrupt blobs.
    pub fn tags(&self) -> Result<Vec<TagRecord>> {
        let mut st = self
            .conn
            .prepare_cached(
                "SELECT tag_id, size, corners, views, reprojection_rms_px, edge_residual FROM tags ORDER BY tag_id",
            )
            .map_err(sql_err(&self.path))?;
        let rows = st
            .query_map([], |r| {
                Ok((
                    r.get::<_, u32>(0)?,
                    r.get::<_, f64>(1)?,
                    r.get::<_, Vec<u8>>(2)?,
                    r.get::<_, u32>(3)?,
                    r.get::<_, f64>(4)?,
                    r.get::<_, f64>(5)?,
                ))
            })
            .map_err(sql_err(&self.path))?;
        let mut out = Vec::new();
        for row in rows {
            let (tag_id, size, c, views, rms, edge) = row.map_err(sql_err(&self.path))?;
            let c = blob::to_f64(&c)
                .filter(|v| v.len() == 12)
                .ok_or_else(|| self.bad(format!("tag {tag_id}: corner blob")))?;
            let p = |i: usize| Point3::new(c[3 * i], c[3 * i + 1], c[3 * i + 2]);
            out.push(TagRecord {
                tag_id,
                size,
                corners: [p(0), p(1), p(2), p(3)],
                views,
                reprojection_rms_px: rms,
                edge_residual: edge,
            });
        }
        Ok(out)
    }

    fn count(&self, table: &str) -> Result<usize> {
        self.conn
            .query_row(&format!("SELECT COUNT(*) FROM {table}"), [], |r| {
                r.get::<_, i64>(0)
            })
            .map(|n| n as usize)
            .map_err(sql_err(&self.path))
    }

    /// Summary figures.
    ///
    /// # Errors
    /// SQLite errors.
    pub fn stats(&self) -> Result<MapStats> {
        let (points3d, observations, err_sum): (i64, i64, f64) = self
            .conn
            .query_row(
                "SELECT COUNT(*), COALESCE(SUM(track_length), 0), COALESCE(SUM(error * track_length), 0.0) FROM points3d",
                [],
                |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)),
            )
            .map_err(sql_err(&self.path))?;
        let keypoints: i64 = self
            .conn
            .query_row("SELECT COALESCE(SUM(count), 0) FROM keypoints", [], |r| {
                r.get(0)
            })
            .map_err(sql_err(&self.path))?;
        let obs = observations.max(0) as f64;
        Ok(MapStats {
            images: self.count("images")?,
            cameras: self.count("cameras")?,
            keypoints: keypoints as usize,
            points3d: points3d as usize,
            observations: observations as usize,
            mean_track_length: if points3d > 0 {
                obs / points3d as f64
            } else {
                0.0
            },
            mean_reprojection_error_px: if obs > 0.0 { err_sum / obs } else { 0.0 },
            matched_pairs: self.count("matches")?,
            global_descriptors: self.count("global_descriptors")?,
            tags: self.count("tags")?,
        })
    }
}
