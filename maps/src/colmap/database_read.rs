//! Reading the tables of a COLMAP database, with every blob checked against its `rows` and
//! `cols` (errors name the table, the row and the column).

use std::collections::BTreeMap;

use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};
use rusqlite::types::ValueRef;
use rusqlite::{OptionalExtension, Row};

use reloc_pdr_core::Result;

use super::{
    image_ids_of_pair, pair_id, Database, DbImage, Descriptors, Keypoints, TwoViewConfig,
    TwoViewGeometry,
};
use crate::colmap::{Camera, CameraModel};

/// A blob column (NULL reads as empty).
fn blob(row: &Row<'_>, col: &str) -> rusqlite::Result<Vec<u8>> {
    Ok(match row.get_ref(col)? {
        ValueRef::Blob(b) => b.to_vec(),
        ValueRef::Null => Vec::new(),
        ValueRef::Text(t) => t.to_vec(),
        other => {
            return Err(rusqlite::Error::InvalidColumnType(
                0,
                col.to_owned(),
                other.data_type(),
            ))
        }
    })
}

fn f64s(b: &[u8]) -> Vec<f64> {
    b.chunks_exact(8)
        .map(|c| {
            let mut a = [0u8; 8];
            a.copy_from_slice(c);
            f64::from_le_bytes(a)
        })
        .collect()
}

fn u32s(b: &[u8]) -> Vec<u32> {
    b.chunks_exact(4)
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

/// The matches of one pair `((id1, id2), [idx in id1, idx in id2])`, `id1 < id2`.
pub type PairMatches = ((u32, u32), Vec<[u32; 2]>);

/// A raw row of a `rows/cols/data` table.
struct Matrix {
    key: i64,
    rows: i64,
    cols: i64,
    data: Vec<u8>,
}

impl Database {
    /// Checks `rows * cols * elem` bytes and returns `rows`, `cols` as sizes.
    fn check_blob(&self, table: &str, m: &Matrix, elem: usize) -> Result<(usize, usize)> {
        let bad = |msg: String| self.err(&format!("table `{table}`, row {}", m.key), msg);
        let rows = usize::try_from(m.rows).map_err(|_| bad(format!("rows = {}", m.rows)))?;
        let cols = usize::try_from(m.cols).map_err(|_| bad(format!("cols = {}", m.cols)))?;
        let want = rows.checked_mul(cols).and_then(|n| n.checked_mul(elem));
        if want != Some(m.data.len()) {
            return Err(bad(format!(
                "field `data`: {} bytes, rows {rows} x cols {cols} x {elem} needs {}",
                m.data.len(),
                want.map_or("more than fits".to_owned(), |w| w.to_string())
            )));
        }
        Ok((rows, cols))
    }

    fn matrices(&self, table: &str, key: &str, filter: Option<i64>) -> Result<Vec<Matrix>> {
        let sql = match filter {
            Some(_) => format!("SELECT {key}, rows, cols, data FROM {table} WHERE {key} = ?1"),
            None => format!("SELECT {key}, rows, cols, data FROM {table} ORDER BY {key}"),
        };
        let what = format!("reading table `{table}`");
        let mut stmt = self.conn.prepare(&sql).map_err(|e| self.err(&what, e))?;
        let map = |r: &Row<'_>| {
            Ok(Matrix {
                key: r.get(0)?,
                rows: r.get(1)?,
                cols: r.get(2)?,
                data: blob(r, "data")?,
            })
        };
        let rows = match filter {
            Some(v) => stmt.query_map([v], map),
            None => stmt.query_map([], map),
        }
        .map_err(|e| self.err(&what, e))?;
        rows.collect::<rusqlite::Result<Vec<_>>>()
            .map_err(|e| self.err(&what, e))
    }

    /// All cameras by id.
    pub fn cameras(&self) -> Result<BTreeMap<u32, Camera>> {
        let what = "reading table `cameras`";
        let mut stmt = self
            .conn
            .prepare(
                "SELECT camera_id, model, width, height, params FROM cameras ORDER BY camera_id",
            )
            .map_err(|e| self.err(what, e))?;
        let rows = stmt
            .query_map([], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    r.get::<_, i64>(1)?,
                    r.get::<_, i64>(2)?,
                    r.get::<_, i64>(3)?,
                    blob(r, "params")?,
                ))
            })
            .map_err(|e| self.err(what, e))?
            .collect::<rusqlite::Result<Vec<_>>>()
            .map_err(|e| self.err(what, e))?;
        let mut out = BTreeMap::new();
        for (id, model, w, h, params) in rows {
            let bad = |msg: String| self.err(&format!("table `cameras`, camera {id}"), msg);
            let model = CameraModel::from_id(model).ok_or_else(|| {
                bad(format!(
                    "field `model`: unsupported camera model id {model}"
                ))
            })?;
            let camera_id =
                u32::try_from(id).map_err(|_| bad("field `camera_id` out of range".into()))?;
            let width = u32::try_from(w).map_err(|_| bad(format!("field `width` = {w}")))?;
            let height = u32::try_from(h).map_err(|_| bad(format!("field `height` = {h}")))?;
            if params.len() != 8 * model.num_params() {
                return Err(bad(format!(
                    "field `params`: {} bytes, {} needs {}",
                    params.len(),
                    model.name(),
                    8 * model.num_params()
                )));
            }
            let cam = Camera::new(camera_id, model, width, height, f64s(&params))
                .map_err(|m| bad(format!("field `params`: {m}")))?;
            out.insert(camera_id, cam);
        }
        Ok(out)
    }

    /// The column names of `table`.
    fn columns(&self, table: &str) -> Result<Vec<String>> {
        let what = format!("reading the columns of table `{table}`");
        let mut stmt = self
            .conn
            .prepare(&format!("PRAGMA table_info({table})"))
            .map_err(|e| self.err(&what, e))?;
        let names = stmt
            .query_map([], |r| r.get::<_, String>("name"))
            .map_err(|e| self.err(&what, e))?
            .collect::<rusqlite::Result<Vec<_>>>()
            .map_err(|e| self.err(&what, e))?;
        Ok(names)
    }

    /// All images by id. The pose-prior columns of COLMAP 3.8 are read where the table has
    /// them; later versions have none (COLMAP 4: `images(image_id, name, camera_id)`, priors
    /// in a `pose_priors` table of positions) and `prior` is `None`.
    pub fn images(&self) -> Result<BTreeMap<u32, DbImage>> {
        let what = "reading table `images`";
        const PRIORS: [&str; 7] = [
            "prior_qw", "prior_qx", "prior_qy", "prior_qz", "prior_tx", "prior_ty", "prior_tz",
        ];
        let columns = self.columns("images")?;
        let with_priors = PRIORS.iter().all(|c| columns.iter().any(|k| k == c));
        let sql = if with_priors {
            format!(
                "SELECT image_id, name, camera_id, {} FROM images ORDER BY image_id",
                PRIORS.join(", ")
            )
        } else {
            "SELECT image_id, name, camera_id FROM images ORDER BY image_id".to_owned()
        };
        let mut stmt = self.conn.prepare(&sql).map_err(|e| self.err(what, e))?;
        let rows = stmt
            .query_map([], |r| {
                let mut p = [None; 7];
                if with_priors {
                    for (k, v) in p.iter_mut().enumerate() {
                        *v = r.get::<_, Option<f64>>(3 + k)?;
                    }
                }
                Ok((
                    r.get::<_, i64>(0)?,
                    r.get::<_, String>(1)?,
                    r.get::<_, i64>(2)?,
                    p,
                ))
            })
            .map_err(|e| self.err(what, e))?
            .collect::<rusqlite::Result<Vec<_>>>()
            .map_err(|e| self.err(what, e))?;
        let mut out = BTreeMap::new();
        for (id, name, cam, p) in rows {
            let bad = |f: &str| {
                self.err(
                    &format!("table `images`, image {id}"),
                    format!("field `{f}` out of range"),
                )
            };
            let image_id = u32::try_from(id).map_err(|_| bad("image_id"))?;
            let camera_id = u32::try_from(cam).map_err(|_| bad("camera_id"))?;
            let prior = if p.iter().all(|v| v.is_some_and(f64::is_finite)) {
                Some(p.map(|v| v.unwrap_or(0.0)))
            } else {
                None
            };
            out.insert(
                image_id,
                DbImage {
                    image_id,
                    name,
                    camera_id,
                    prior,
                },
            );
        }
        Ok(out)
    }

    /// Keypoints of an image, `None` when it has no row.
    pub fn keypoints(&self, image_id: u32) -> Result<Option<Keypoints>> {
        let Some(m) = self
            .matrices("keypoints", "image_id", Some(image_id.into()))?
            .pop()
        else {
            return Ok(None);
        };
        let (rows, cols) = self.check_blob("keypoints", &m, 4)?;
        if rows > 0 && ![2, 4, 6].contains(&cols) {
            return Err(self.err(
                &format!("table `keypoints`, row {image_id}"),
                format!("field `cols`: {cols}, COLMAP keypoints have 2, 4 or 6"),
            ));
        }
        let data = m
            .data
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        Ok(Some(Keypoints {
            cols: cols.max(2),
            data,
        }))
    }

    /// Descriptors of an image, `None` when it has no row.
    pub fn descriptors(&self, image_id: u32) -> Result<Option<Descriptors>> {
        let Some(m) = self
            .matrices("descriptors", "image_id", Some(image_id.into()))?
            .pop()
        else {
            return Ok(None);
        };
        let (_, cols) = self.check_blob("descriptors", &m, 1)?;
        Ok(Some(Descriptors { cols, data: m.data }))
    }

    fn pairs_of(&self, table: &str, m: &Matrix) -> Result<Vec<[u32; 2]>> {
        let (rows, cols) = self.check_blob(table, m, 4)?;
        if rows > 0 && cols != 2 {
            return Err(self.err(
                &format!("table `{table}`, pair {}", m.key),
                format!("field `cols`: {cols}, matches have 2"),
            ));
        }
        Ok(u32s(&m.data)
            .chunks_exact(2)
            .map(|c| [c[0], c[1]])
            .collect())
    }

    fn pair_key(&self, table: &str, key: i64) -> Result<(u32, u32)> {
        let k = u64::try_from(key).map_err(|_| {
            self.err(
                &format!("table `{table}`"),
                format!("field `pair_id` = {key}"),
            )
        })?;
        Ok(image_ids_of_pair(k))
    }

    /// Raw matches of a pair in the order asked for (`[idx in 1, idx in 2]`), `None` when the
    /// pair has no row.
    pub fn matches(&self, image_id1: u32, image_id2: u32) -> Result<Option<Vec<[u32; 2]>>> {
        let key = pair_id(image_id1, image_id2) as i64;
        let Some(m) = self.matrices("matches", "pair_id", Some(key))?.pop() else {
            return Ok(None);
        };
        let mut v = self.pairs_of("matches", &m)?;
        if image_id1 > image_id2 {
            v.iter_mut().for_each(|p| p.swap(0, 1));
        }
        Ok(Some(v))
    }

    /// Every row of `matches` as `((id1, id2), matches)` with `id1 < id2`.
    pub fn all_matches(&self) -> Result<Vec<PairMatches>> {
        self.matrices("matches", "pair_id", None)?
            .iter()
            .map(|m| {
                Ok((
                    self.pair_key("matches", m.key)?,
                    self.pairs_of("matches", m)?,
                ))
            })
            .collect()
    }

    fn geometry_rows(&self, filter: Option<i64>) -> Result<Vec<((u32, u32), TwoViewGeometry)>> {
        let what = "reading table `two_view_geometries`";
        let sql = format!(
            "SELECT pair_id, rows, cols, data, config, F, E, H, qvec, tvec FROM two_view_geometries {}",
            if filter.is_some() { "WHERE pair_id = ?1" } else { "ORDER BY pair_id" }
        );
        let mut stmt = self.conn.prepare(&sql).map_err(|e| self.err(what, e))?;
        let map = |r: &Row<'_>| {
            Ok((
                Matrix {
                    key: r.get(0)?,
                    rows: r.get(1)?,
                    cols: r.get(2)?,
                    data: blob(r, "data")?,
                },
                r.get::<_, i64>(4)?,
                [
                    blob(r, "F")?,
                    blob(r, "E")?,
                    blob(r, "H")?,
                    blob(r, "qvec")?,
                    blob(r, "tvec")?,
                ],
            ))
        };
        let rows = match filter {
            Some(v) => stmt.query_map([v], map),
            None => stmt.query_map([], map),
        }
        .map_err(|e| self.err(what, e))?
        .collect::<rusqlite::Result<Vec<_>>>()
        .map_err(|e| self.err(what, e))?;
        let mut out = Vec::new();
        for (m, config, [f, e, h, q, t]) in rows {
            let table = "two_view_geometries";
            let bad = |field: &str, msg: String| {
                self.err(
                    &format!("table `{table}`, pair {}", m.key),
                    format!("field `{field}`: {msg}"),
                )
            };
            let inliers = self.pairs_of(table, &m)?;
            let config = TwoViewConfig::from_id(config)
                .ok_or_else(|| bad("config", format!("unknown configuration {config}")))?;
            let mat = |b: &[u8], field: &str| -> Result<Option<Matrix3<f64>>> {
                match b.len() {
                    0 => Ok(None),
                    72 => Ok(Some(Matrix3::from_row_slice(&f64s(b)))),
                    n => Err(bad(field, format!("{n} bytes, a 3x3 matrix has 72"))),
                }
            };
            let cam2_from_cam1 = match (q.len(), t.len()) {
                (0, 0) => None,
                (32, 24) => {
                    let q = f64s(&q);
                    let qq = Quaternion::new(q[0], q[1], q[2], q[3]);
                    if qq.norm() < 1e-12 || !qq.norm().is_finite() {
                        None
                    } else {
                        Some((
                            UnitQuaternion::from_quaternion(qq),
                            Vector3::from_column_slice(&f64s(&t)),
                        ))
                    }
                }
                (a, b) => {
                    return Err(bad(
                        "qvec",
                        format!("qvec {a} / tvec {b} bytes, need 32 / 24"),
                    ))
                }
            };
            out.push((
                self.pair_key(table, m.key)?,
                TwoViewGeometry {
                    config,
                    inliers,
                    f: mat(&f, "F")?,
                    e: mat(&e, "E")?,
                    h: mat(&h, "H")?,
                    cam2_from_cam1,
                },
            ));
        }
        Ok(out)
    }

    /// The two-view geometry of a pair in the order asked for, `None` when it has no row.
    pub fn two_view_geometry(
        &self,
        image_id1: u32,
        image_id2: u32,
    ) -> Result<Option<TwoViewGeometry>> {
        let Some((_, g)) = self
            .geometry_rows(Some(pair_id(image_id1, image_id2) as i64))?
            .pop()
        else {
            return Ok(None);
        };
        Ok(Some(if image_id1 > image_id2 {
            g.swapped()
        } else {
            g
        }))
    }

    /// Every row of `two_view_geometries` as `((id1, id2), geometry)` with `id1 < id2`.
    pub fn all_two_view_geometries(&self) -> Result<Vec<((u32, u32), TwoViewGeometry)>> {
        self.geometry_rows(None)
    }

    /// Number of rows of a table (`cameras`, `images`, `keypoints`, `descriptors`, `matches`,
    /// `two_view_geometries`).
    pub fn count(&self, table: &str) -> Result<usize> {
        if ![
            "cameras",
            "images",
            "keypoints",
            "descriptors",
            "matches",
            "two_view_geometries",
        ]
        .contains(&table)
        {
            return Err(self.err("count", format!("`{table}` is not a COLMAP table")));
        }
        let n: i64 = self
            .conn
            .query_row(&format!("SELECT COUNT(*) FROM {table}"), [], |r| r.get(0))
            .optional()
            .map_err(|e| self.err(&format!("counting `{table}`"), e))?
            .unwrap_or(0);
        Ok(n.max(0) as usize)
    }
}
