//! Writing a map: a temporary sibling file, one transaction, rename on success.

use std::path::{Path, PathBuf};

use rusqlite::{params, Connection};

use reloc_pdr_core::io::UnfinishedFile;
use reloc_pdr_core::{Error, Result};

use super::blob;
use super::schema::{CREATE, SCHEMA_VERSION};
use super::{
    sql_err, DescriptorType, ImageFeatures, ImageRecord, MapMeta, MatchRecord, PointRecord,
    StoreKind, TagRecord,
};
use crate::colmap::Camera;

/// Writes one map file. Nothing appears at the target path until [`MapWriter::finish`]
/// succeeds; dropping an unfinished writer deletes its temporary file.
#[derive(Debug)]
pub struct MapWriter {
    conn: Option<Connection>,
    tmp: PathBuf,
    /// Keeps `tmp` on the list an interrupt handler deletes; dropped after `Drop` removes it.
    _unfinished: UnfinishedFile,
    path: PathBuf,
    descriptor_type: DescriptorType,
}

impl MapWriter {
    /// Starts a map that will be written to `path` (replaced if it exists, but only at the
    /// end), storing descriptors as `descriptor_type`.
    ///
    /// # Errors
    /// When the temporary file cannot be created.
    pub fn create(path: &Path, descriptor_type: DescriptorType) -> Result<Self> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        }
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .ok_or_else(|| Error::invalid(path, "the map path has no file name"))?;
        let tmp = path.with_file_name(format!(".{name}.tmp-{}", std::process::id()));
        let _ = std::fs::remove_file(&tmp);
        let unfinished = UnfinishedFile::new(&tmp);
        let conn = Connection::open(&tmp).map_err(sql_err(&tmp))?;
        let w = MapWriter {
            conn: Some(conn),
            tmp,
            _unfinished: unfinished,
            path: path.to_path_buf(),
            descriptor_type,
        };
        {
            let conn = w.conn()?;
            // The file is private until renamed: no journal needed, one transaction.
            conn.execute_batch("PRAGMA journal_mode = OFF; PRAGMA synchronous = OFF;")
                .map_err(sql_err(&w.tmp))?;
            conn.execute_batch(CREATE).map_err(sql_err(&w.tmp))?;
            conn.execute_batch("BEGIN").map_err(sql_err(&w.tmp))?;
        }
        Ok(w)
    }

    fn conn(&self) -> Result<&Connection> {
        self.conn
            .as_ref()
            .ok_or_else(|| Error::invalid(&self.tmp, "map writer already finished"))
    }

    fn exec(&self, sql: &str, p: impl rusqlite::Params) -> Result<()> {
        let conn = self.conn()?;
        let mut st = conn.prepare_cached(sql).map_err(sql_err(&self.tmp))?;
        st.execute(p).map_err(sql_err(&self.tmp))?;
        Ok(())
    }

    fn put_meta(&self, key: &str, value: &str) -> Result<()> {
        self.exec(
            "INSERT OR REPLACE INTO meta (key, value) VALUES (?1, ?2)",
            params![key, value],
        )
    }

    /// Writes the header.
    ///
    /// # Errors
    /// SQLite errors.
    pub fn set_meta(&mut self, meta: &MapMeta) -> Result<()> {
        self.put_meta("schema_version", &SCHEMA_VERSION.to_string())?;
        match meta.kind {
            StoreKind::Map => self.put_meta("kind", "map")?,
            StoreKind::Shard { index, count } => {
                self.put_meta("kind", "shard")?;
                self.put_meta("shard", &format!("{index}/{count}"))?;
            }
        }
        self.put_meta("feature_model_name", &meta.feature_model.name)?;
        self.put_meta("feature_model_sha256", &meta.feature_model.sha256)?;
        self.put_meta("descriptor_dim", &meta.descriptor_dim.to_string())?;
        self.put_meta("descriptor_dtype", self.descriptor_type.name())?;
        if let Some(g) = &meta.global_model {
            self.put_meta("global_model_name", &g.name)?;
            self.put_meta("global_model_sha256", &g.sha256)?;
        }
        let json = serde_json::to_string(&meta.world_from_colmap.to_json())
            .map_err(|e| Error::invalid(&self.tmp, e.to_string()))?;
        self.put_meta("world_from_colmap", &json)?;
        self.put_meta("scale_known", if meta.scale_known { "1" } else { "0" })?;
        if let Some(g) = meta.gravity_error_deg {
            self.put_meta("gravity_error_deg", &g.to_string())?;
        }
        if let Some(n) = meta.max_keypoints {
            self.put_meta("max_keypoints", &n.to_string())?;
        }
        self.put_meta("build", &meta.build.to_string())
    }

    /// Adds a camera.
    ///
    /// # Errors
    /// SQLite errors (e.g. a repeated id).
    pub fn add_camera(&mut self, c: &Camera) -> Result<()> {
        self.exec(
            "INSERT INTO cameras (camera_id, model, width, height, params) VALUES (?1,?2,?3,?4,?5)",
            params![
                c.camera_id,
                c.model.name(),
                c.width,
                c.height,
                blob::from_f64(&c.params)
            ],
        )
    }

    /// Adds an image with its map-frame pose.
    ///
    /// # Errors
    /// SQLite errors (e.g. a repeated id or name).
    pub fn add_image(&mut self, im: &ImageRecord) -> Result<()> {
        let q = im.cam_from_world.rotation.quaternion();
        let t = im.cam_from_world.translation.vector;
        self.exec(
            "INSERT INTO images (image_id, name, camera_id, qw, qx, qy, qz, tx, ty, tz) \
             VALUES (?1,?2,?3,?4,?5,?6,?7,?8,?9,?10)",
            params![
                im.image_id,
                im.name,
                im.camera_id,
                q.w,
                q.i,
                q.j,
                q.k,
                t.x,
                t.y,
                t.z
            ],
        )
    }

    /// Adds the local features of an image.
    ///
    /// # Errors
    /// Inconsistent lengths, SQLite errors.
    pub fn add_features(&mut self, image_id: u32, f: &ImageFeatures) -> Result<()> {
        let n = f.keypoints.len();
        if f.scores.len() != n || f.descriptors.len() != n * f.dim {
            return Err(Error::invalid(
                &self.tmp,
                format!(
                    "image {image_id}: {n} keypoints, {} scores, {} descriptor values of dim {}",
                    f.scores.len(),
                    f.descriptors.len(),
                    f.dim
                ),
            ));
        }
        let xy: Vec<f32> = f.keypoints.iter().flatten().copied().collect();
        self.exec(
            "INSERT INTO keypoints (image_id, count, xy, scores) VALUES (?1,?2,?3,?4)",
            params![
                image_id,
                n as i64,
                blob::from_f32(&xy),
                blob::from_f32(&f.scores)
            ],
        )?;
        let data = match self.descriptor_type {
            DescriptorType::F32 => blob::from_f32(&f.descriptors),
            DescriptorType::F16 => blob::from_f32_as_f16(&f.descriptors),
        };
        self.exec(
            "INSERT INTO descriptors (image_id, rows, cols, dtype, data) VALUES (?1,?2,?3,?4,?5)",
            params![
                image_id,
                n as i64,
                f.dim as i64,
                self.descriptor_type.name(),
                data
            ],
        )
    }

    /// Adds the verified matches of an image pair.
    ///
    /// # Errors
    /// SQLite errors.
    pub fn add_matches(&mut self, m: &MatchRecord) -> Result<()> {
        let flat: Vec<u32> = m.pairs.iter().flatten().copied().collect();
        self.exec(
            "INSERT INTO matches (image_id1, image_id2, count, data) VALUES (?1,?2,?3,?4)",
            params![
                m.image_id1,
                m.image_id2,
                m.pairs.len() as i64,
                blob::from_u32(&flat)
            ],
        )
    }

    /// Adds a 3-D point and its observations.
    ///
    /// # Errors
    /// SQLite errors (e.g. a keypoint observing two points).
    pub fn add_point(&mut self, p: &PointRecord) -> Result<()> {
        let id = i64::try_from(p.point3d_id)
            .map_err(|_| Error::invalid(&self.tmp, "3-D point id above i64::MAX"))?;
        self.exec(
            "INSERT INTO points3d (point3d_id, x, y, z, r, g, b, error, track_length) \
             VALUES (?1,?2,?3,?4,?5,?6,?7,?8,?9)",
            params![
                id,
                p.xyz.x,
                p.xyz.y,
                p.xyz.z,
                p.rgb[0],
                p.rgb[1],
                p.rgb[2],
                p.error,
                p.track.len() as i64
            ],
        )?;
        for o in &p.track {
            self.exec(
                "INSERT INTO observations (image_id, keypoint_idx, point3d_id) VALUES (?1,?2,?3)",
                params![o.image_id, o.keypoint_idx, id],
            )?;
        }
        Ok(())
    }

    /// Adds the global descriptor of an image.
    ///
    /// # Errors
    /// SQLite errors.
    pub fn add_global_descriptor(&mut self, image_id: u32, d: &[f32]) -> Result<()> {
        self.exec(
            "INSERT INTO global_descriptors (image_id, dim, data) VALUES (?1,?2,?3)",
            params![image_id, d.len() as i64, blob::from_f32(d)],
        )
    }

    /// Stores a named blob (e.g. the VLAD vocabulary under `global_vocabulary`).
    ///
    /// # Errors
    /// SQLite errors.
    pub fn add_blob(&mut self, key: &str, data: &[u8]) -> Result<()> {
        self.exec(
            "INSERT OR REPLACE INTO blobs (key, data) VALUES (?1, ?2)",
            params![key, data],
        )
    }

    /// Records that images `a` and `b` share `shared` 3-D points (stored both ways).
    ///
    /// # Errors
    /// SQLite errors.
    pub fn add_covisibility(&mut self, a: u32, b: u32, shared: u32) -> Result<()> {
        for (x, y) in [(a, b), (b, a)] {
            self.exec(
                "INSERT OR REPLACE INTO covisibility (image_id, other_id, shared_points) \
                 VALUES (?1,?2,?3)",
                params![x, y, shared],
            )?;
        }
        Ok(())
    }

    /// Adds a tag.
    ///
    /// # Errors
    /// SQLite errors.
    pub fn add_tag(&mut self, t: &TagRecord) -> Result<()> {
        let corners: Vec<f64> = t.corners.iter().flat_map(|c| [c.x, c.y, c.z]).collect();
        self.exec(
            "INSERT INTO tags (tag_id, size, corners, views, reprojection_rms_px, edge_residual) \
             VALUES (?1,?2,?3,?4,?5,?6)",
            params![
                t.tag_id,
                t.size,
                blob::from_f64(&corners),
                t.views,
                t.reprojection_rms_px,
                t.edge_residual
            ],
        )
    }

    /// Commits, closes and renames the file onto its target path.
    ///
    /// # Errors
    /// SQLite or rename errors; the temporary file is removed then.
    pub fn finish(mut self) -> Result<()> {
        let conn = self
            .conn
            .take()
            .ok_or_else(|| Error::invalid(&self.tmp, "map writer already finished"))?;
        conn.execute_batch("COMMIT").map_err(sql_err(&self.tmp))?;
        conn.close().map_err(|(_, e)| sql_err(&self.tmp)(e))?;
        std::fs::rename(&self.tmp, &self.path).map_err(|e| Error::io(&self.path, e))
    }
}

impl Drop for MapWriter {
    fn drop(&mut self) {
        // Unfinished (an error or a panic upstream): leave nothing behind.
        if let Some(conn) = self.conn.take() {
            drop(conn);
            let _ = std::fs::remove_file(&self.tmp);
        } else if self.tmp.exists() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}
