//! COLMAP's `database.db` (SQLite, through rusqlite), with the schema exactly as COLMAP 3.8
//! creates it, read and written.
//!
//! - `cameras(camera_id, model, width, height, params, prior_focal_length)`: `params` is the
//!   model's parameters as little-endian f64.
//! - `images(image_id, name UNIQUE, camera_id, prior_qw .. prior_tz)`.
//! - `keypoints(image_id, rows, cols, data)`: f32, row-major `rows x cols`, `cols` 2 (`x y`),
//!   4 (`x y scale orientation`) or 6 (`x y a11 a12 a21 a22`).
//! - `descriptors(image_id, rows, cols, data)`: u8, row-major.
//! - `matches(pair_id, rows, cols = 2, data)`: u32 keypoint index pairs.
//! - `two_view_geometries(pair_id, rows, cols, data, config, F, E, H, qvec, tvec)`: inlier
//!   matches as in `matches`, the configuration, `F`, `E`, `H` as 9 f64 each in row-major
//!   order (COLMAP transposes its column-major Eigen matrices before storing; checked here on
//!   geometries COLMAP 3.8 wrote: the epipolar residual of its inliers is ~0.2 px read
//!   row-major, ~26 px read column-major), `qvec` (`qw qx qy qz`) and `tvec` of
//!   `cam2_from_cam1`.
//!
//! A pair is stored once under `pair_id = id1 * 2147483647 + id2` with `id1 < id2`; matches
//! given for `(id2, id1)` are stored with their columns swapped (and a two-view geometry with
//! `F`, `E` transposed, `H` inverted and the relative pose inverted), and read back in the
//! order asked for, as COLMAP does.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use rusqlite::{params, Connection, OpenFlags, OptionalExtension};

use reloc_pdr_core::{Error, Result};

use super::camera::Camera;

/// The `file:` URI that opens `path` immutable, when it is a SQLite file in WAL mode (header
/// bytes 18 and 19 are 2) whose `-wal` log is absent or empty; None otherwise (and for a path
/// that is not UTF-8), when it is opened by name.
fn immutable_uri(path: &Path) -> Result<Option<String>> {
    let mut header = [0u8; 20];
    let mut file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    if std::io::Read::read_exact(&mut file, &mut header).is_err()
        || &header[..16] != b"SQLite format 3\0"
        || header[18] != 2
        || header[19] != 2
    {
        // Not a WAL database (or not SQLite at all: SQLite's own error says so).
        return Ok(None);
    }
    let mut wal = path.as_os_str().to_owned();
    wal.push("-wal");
    if std::fs::metadata(&wal).is_ok_and(|m| m.len() > 0) {
        return Ok(None);
    }
    let absolute = std::path::absolute(path).map_err(|e| Error::io(path, e))?;
    let Some(name) = absolute.to_str() else {
        return Ok(None);
    };
    // RFC 3986 unreserved characters and `/` stay; every other byte is %-encoded, as SQLite's
    // URI parser decodes them (`?` and `#` would otherwise end the path).
    let mut uri = String::from("file://");
    for b in name.bytes() {
        if b.is_ascii_alphanumeric() || b"/-._~".contains(&b) {
            uri.push(char::from(b));
        } else {
            uri.push_str(&format!("%{b:02X}"));
        }
    }
    uri.push_str("?immutable=1");
    Ok(Some(uri))
}

/// COLMAP's largest image id plus one (`kMaxNumImages`), the pair-id multiplier.
pub const MAX_NUM_IMAGES: u64 = 2_147_483_647;

/// The schema of COLMAP 3.8's `Database::CreateTables` (as `colmap database_creator` writes
/// it; checked against `sqlite3 .schema` of Debian's colmap 3.8).
const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS cameras   (camera_id            INTEGER  PRIMARY KEY AUTOINCREMENT  NOT NULL,    model                INTEGER                             NOT NULL,    width                INTEGER                             NOT NULL,    height               INTEGER                             NOT NULL,    params               BLOB,    prior_focal_length   INTEGER                             NOT NULL);
CREATE TABLE IF NOT EXISTS images   (image_id   INTEGER  PRIMARY KEY AUTOINCREMENT  NOT NULL,    name       TEXT                                NOT NULL UNIQUE,    camera_id  INTEGER                             NOT NULL,    prior_qw   REAL,    prior_qx   REAL,    prior_qy   REAL,    prior_qz   REAL,    prior_tx   REAL,    prior_ty   REAL,    prior_tz   REAL,CONSTRAINT image_id_check CHECK(image_id >= 0 and image_id < 2147483647),FOREIGN KEY(camera_id) REFERENCES cameras(camera_id));
CREATE UNIQUE INDEX IF NOT EXISTS index_name ON images(name);
CREATE TABLE IF NOT EXISTS keypoints   (image_id  INTEGER  PRIMARY KEY  NOT NULL,    rows      INTEGER               NOT NULL,    cols      INTEGER               NOT NULL,    data      BLOB,FOREIGN KEY(image_id) REFERENCES images(image_id) ON DELETE CASCADE);
CREATE TABLE IF NOT EXISTS descriptors   (image_id  INTEGER  PRIMARY KEY  NOT NULL,    rows      INTEGER               NOT NULL,    cols      INTEGER               NOT NULL,    data      BLOB,FOREIGN KEY(image_id) REFERENCES images(image_id) ON DELETE CASCADE);
CREATE TABLE IF NOT EXISTS matches   (pair_id  INTEGER  PRIMARY KEY  NOT NULL,    rows     INTEGER               NOT NULL,    cols     INTEGER               NOT NULL,    data     BLOB);
CREATE TABLE IF NOT EXISTS two_view_geometries   (pair_id  INTEGER  PRIMARY KEY  NOT NULL,    rows     INTEGER               NOT NULL,    cols     INTEGER               NOT NULL,    data     BLOB,    config   INTEGER               NOT NULL,    F        BLOB,    E        BLOB,    H        BLOB,    qvec     BLOB,    tvec     BLOB);
";

/// `pair_id` of two image ids (order-free).
pub fn pair_id(image_id1: u32, image_id2: u32) -> u64 {
    let (a, b) = if image_id1 < image_id2 {
        (image_id1, image_id2)
    } else {
        (image_id2, image_id1)
    };
    u64::from(a) * MAX_NUM_IMAGES + u64::from(b)
}

/// The two image ids `(id1, id2)`, `id1 < id2`, of a `pair_id`.
pub fn image_ids_of_pair(pair_id: u64) -> (u32, u32) {
    let b = pair_id % MAX_NUM_IMAGES;
    let a = (pair_id - b) / MAX_NUM_IMAGES;
    (a as u32, b as u32)
}

/// An image row.
#[derive(Debug, Clone, PartialEq)]
pub struct DbImage {
    /// Image id.
    pub image_id: u32,
    /// File name relative to the image folder.
    pub name: String,
    /// Camera id.
    pub camera_id: u32,
    /// Pose prior `qw qx qy qz tx ty tz`, if any (COLMAP 3.8 leaves them NULL or NaN; the
    /// databases of later versions, such as COLMAP 4, have no such columns).
    pub prior: Option<[f64; 7]>,
}

/// Keypoints of one image: `cols` f32 per keypoint (2, 4 or 6), row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Keypoints {
    /// Values per keypoint: 2, 4 or 6.
    pub cols: usize,
    /// `rows * cols` values.
    pub data: Vec<f32>,
}

impl Keypoints {
    /// Keypoints with positions only.
    pub fn from_xy(xy: &[[f32; 2]]) -> Self {
        Self {
            cols: 2,
            data: xy.iter().flatten().copied().collect(),
        }
    }

    /// Number of keypoints.
    pub fn len(&self) -> usize {
        self.data.len().checked_div(self.cols).unwrap_or(0)
    }

    /// No keypoints.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Position of keypoint `i`.
    pub fn xy(&self, i: usize) -> Option<[f32; 2]> {
        let r = self.data.get(i * self.cols..i * self.cols + 2)?;
        Some([r[0], r[1]])
    }
}

/// Descriptors of one image: `cols` bytes per keypoint, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Descriptors {
    /// Bytes per descriptor (128 for SIFT).
    pub cols: usize,
    /// `rows * cols` bytes.
    pub data: Vec<u8>,
}

/// COLMAP's `TwoViewGeometry::ConfigurationType`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TwoViewConfig {
    /// 0: not estimated.
    Undefined,
    /// 1: degenerate.
    Degenerate,
    /// 2: essential matrix (calibrated cameras).
    Calibrated,
    /// 3: fundamental matrix (uncalibrated).
    Uncalibrated,
    /// 4: homography, planar scene.
    Planar,
    /// 5: homography, pure rotation.
    Panoramic,
    /// 6: homography, planar or rotation.
    PlanarOrPanoramic,
    /// 7: watermark.
    Watermark,
    /// 8: multiple models.
    Multiple,
}

impl TwoViewConfig {
    /// COLMAP's integer.
    pub fn id(self) -> i64 {
        self as i64
    }

    /// The configuration of COLMAP's integer.
    pub fn from_id(id: i64) -> Option<Self> {
        use TwoViewConfig::*;
        [
            Undefined,
            Degenerate,
            Calibrated,
            Uncalibrated,
            Planar,
            Panoramic,
            PlanarOrPanoramic,
            Watermark,
            Multiple,
        ]
        .into_iter()
        .find(|c| c.id() == id)
    }
}

/// A verified image pair as in `two_view_geometries`, in the order `(image 1, image 2)` it
/// was asked for: `x2ᵀ F x1 = 0`, `x2 ~ H x1`, `cam2_from_cam1 = (qvec, tvec)`.
#[derive(Debug, Clone, PartialEq)]
pub struct TwoViewGeometry {
    /// Configuration.
    pub config: TwoViewConfig,
    /// Inlier matches `[idx in image 1, idx in image 2]`.
    pub inliers: Vec<[u32; 2]>,
    /// Fundamental matrix.
    pub f: Option<Matrix3<f64>>,
    /// Essential matrix.
    pub e: Option<Matrix3<f64>>,
    /// Homography.
    pub h: Option<Matrix3<f64>>,
    /// Relative pose `cam2_from_cam1` (rotation, translation).
    pub cam2_from_cam1: Option<(UnitQuaternion<f64>, Vector3<f64>)>,
}

impl TwoViewGeometry {
    /// The geometry seen from the other image.
    pub fn swapped(&self) -> Self {
        Self {
            config: self.config,
            inliers: self.inliers.iter().map(|m| [m[1], m[0]]).collect(),
            f: self.f.map(|m| m.transpose()),
            e: self.e.map(|m| m.transpose()),
            h: self.h.and_then(|m| m.try_inverse()),
            cam2_from_cam1: self.cam2_from_cam1.map(|(q, t)| {
                let qi = q.inverse();
                (qi, -(qi * t))
            }),
        }
    }
}

/// An open COLMAP database.
#[derive(Debug)]
pub struct Database {
    conn: Connection,
    path: PathBuf,
}

fn f64_blob(values: &[f64]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

fn matrix_blob(m: &Matrix3<f64>) -> Vec<u8> {
    // Row-major: COLMAP transposes its (column-major) Eigen matrices before storing them.
    f64_blob(m.transpose().as_slice())
}

fn u32_pairs_blob(m: &[[u32; 2]]) -> Vec<u8> {
    m.iter().flatten().flat_map(|v| v.to_le_bytes()).collect()
}

impl Database {
    fn err(&self, what: &str, e: impl std::fmt::Display) -> Error {
        Error::invalid(&self.path, format!("{what}: {e}"))
    }

    /// Creates a new, empty database at `path` with COLMAP's schema; an existing file is an
    /// error (remove it first).
    pub fn create(path: &Path) -> Result<Self> {
        if path.exists() {
            return Err(Error::invalid(
                path,
                "already exists; refusing to add to an existing database",
            ));
        }
        let conn = Connection::open(path)
            .map_err(|e| Error::invalid(path, format!("cannot create SQLite file: {e}")))?;
        let db = Self {
            conn,
            path: path.to_owned(),
        };
        db.conn
            .execute_batch(SCHEMA)
            .map_err(|e| db.err("creating COLMAP tables", e))?;
        Ok(db)
    }

    /// Opens an existing database (read-write) and checks it has COLMAP's tables.
    pub fn open(path: &Path) -> Result<Self> {
        Self::open_with(path, OpenFlags::SQLITE_OPEN_READ_WRITE)
    }

    /// Opens an existing database read-only (a user's COLMAP work is never modified) and
    /// checks it has COLMAP's tables.
    ///
    /// COLMAP 4 writes its databases in WAL mode, where even a reader needs a `-shm` file
    /// beside the database: in a folder the user cannot write (a shared dataset) SQLite then
    /// fails with "attempt to write a readonly database". A WAL database whose write-ahead log
    /// is absent or empty holds everything in its main file, so it is opened immutable: no
    /// file is created beside it. One with a non-empty log (a COLMAP run still writing, or one
    /// that stopped before its checkpoint) is opened normally, so that the log is read.
    pub fn open_read_only(path: &Path) -> Result<Self> {
        Self::open_with(path, OpenFlags::SQLITE_OPEN_READ_ONLY)
    }

    fn open_with(path: &Path, mode: OpenFlags) -> Result<Self> {
        if !path.is_file() {
            return Err(Error::invalid(path, "COLMAP database does not exist"));
        }
        let flags = mode | OpenFlags::SQLITE_OPEN_NO_MUTEX;
        let immutable = if mode.contains(OpenFlags::SQLITE_OPEN_READ_ONLY) {
            immutable_uri(path)?
        } else {
            None
        };
        let conn = match immutable {
            Some(uri) => Connection::open_with_flags(uri, flags | OpenFlags::SQLITE_OPEN_URI),
            None => Connection::open_with_flags(path, flags),
        }
        .map_err(|e| Error::invalid(path, format!("cannot open SQLite file: {e}")))?;
        let db = Self {
            conn,
            path: path.to_owned(),
        };
        for table in [
            "cameras",
            "images",
            "keypoints",
            "descriptors",
            "matches",
            "two_view_geometries",
        ] {
            let found: Option<String> = db
                .conn
                .query_row(
                    "SELECT name FROM sqlite_master WHERE type = 'table' AND name = ?1",
                    [table],
                    |r| r.get(0),
                )
                .optional()
                .map_err(|e| db.err("not a readable SQLite database", e))?;
            if found.is_none() {
                return Err(db.err("not a COLMAP database", format!("no table `{table}`")));
            }
        }
        Ok(db)
    }

    /// The database file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Runs `f` in one transaction (much faster for many writes); rolled back on error.
    pub fn transaction<T>(&self, f: impl FnOnce(&Self) -> Result<T>) -> Result<T> {
        self.conn
            .execute_batch("BEGIN")
            .map_err(|e| self.err("BEGIN", e))?;
        match f(self) {
            Ok(v) => {
                self.conn
                    .execute_batch("COMMIT")
                    .map_err(|e| self.err("COMMIT", e))?;
                Ok(v)
            }
            Err(e) => {
                let _ = self.conn.execute_batch("ROLLBACK");
                Err(e)
            }
        }
    }

    /// Adds a camera under its own `camera_id` (COLMAP's `prior_focal_length` flag as given).
    pub fn add_camera(&self, camera: &Camera, prior_focal_length: bool) -> Result<()> {
        self.conn
            .execute(
                "INSERT INTO cameras(camera_id, model, width, height, params, prior_focal_length) VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
                params![
                    camera.camera_id,
                    camera.model.id(),
                    camera.width,
                    camera.height,
                    f64_blob(&camera.params),
                    i64::from(prior_focal_length)
                ],
            )
            .map_err(|e| self.err(&format!("adding camera {}", camera.camera_id), e))?;
        Ok(())
    }

    /// Adds an image under its own `image_id` (must be below 2^31 - 1; names are unique).
    pub fn add_image(&self, image: &DbImage) -> Result<()> {
        let p = image.prior.map(|p| p.map(Some)).unwrap_or([None; 7]);
        self.conn
            .execute(
                "INSERT INTO images(image_id, name, camera_id, prior_qw, prior_qx, prior_qy, prior_qz, prior_tx, prior_ty, prior_tz) VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10)",
                params![image.image_id, image.name, image.camera_id, p[0], p[1], p[2], p[3], p[4], p[5], p[6]],
            )
            .map_err(|e| self.err(&format!("adding image {} `{}`", image.image_id, image.name), e))?;
        Ok(())
    }

    /// Writes (replaces) the keypoints of an image.
    pub fn write_keypoints(&self, image_id: u32, kp: &Keypoints) -> Result<()> {
        if ![2, 4, 6].contains(&kp.cols) || !kp.data.len().is_multiple_of(kp.cols) {
            return Err(self.err(
                &format!("keypoints of image {image_id}"),
                format!(
                    "{} values in rows of {} (2, 4 or 6)",
                    kp.data.len(),
                    kp.cols
                ),
            ));
        }
        let blob: Vec<u8> = kp.data.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.conn
            .execute(
                "INSERT OR REPLACE INTO keypoints(image_id, rows, cols, data) VALUES (?1, ?2, ?3, ?4)",
                params![image_id, kp.len() as i64, kp.cols as i64, blob],
            )
            .map_err(|e| self.err(&format!("writing keypoints of image {image_id}"), e))?;
        Ok(())
    }

    /// Writes (replaces) the descriptors of an image.
    pub fn write_descriptors(&self, image_id: u32, d: &Descriptors) -> Result<()> {
        if d.cols == 0 || !d.data.len().is_multiple_of(d.cols) {
            return Err(self.err(
                &format!("descriptors of image {image_id}"),
                format!("{} bytes in rows of {}", d.data.len(), d.cols),
            ));
        }
        self.conn
            .execute(
                "INSERT OR REPLACE INTO descriptors(image_id, rows, cols, data) VALUES (?1, ?2, ?3, ?4)",
                params![image_id, (d.data.len() / d.cols) as i64, d.cols as i64, d.data],
            )
            .map_err(|e| self.err(&format!("writing descriptors of image {image_id}"), e))?;
        Ok(())
    }

    /// Writes (replaces) the raw matches of a pair, `[idx in image_id1, idx in image_id2]`.
    pub fn write_matches(&self, image_id1: u32, image_id2: u32, m: &[[u32; 2]]) -> Result<()> {
        if image_id1 == image_id2 {
            return Err(self.err("matches", format!("image {image_id1} matched to itself")));
        }
        let swapped: Vec<[u32; 2]>;
        let m = if image_id1 > image_id2 {
            swapped = m.iter().map(|p| [p[1], p[0]]).collect();
            &swapped
        } else {
            m
        };
        self.conn
            .execute(
                "INSERT OR REPLACE INTO matches(pair_id, rows, cols, data) VALUES (?1, ?2, 2, ?3)",
                params![
                    pair_id(image_id1, image_id2) as i64,
                    m.len() as i64,
                    u32_pairs_blob(m)
                ],
            )
            .map_err(|e| self.err(&format!("writing matches {image_id1}-{image_id2}"), e))?;
        Ok(())
    }

    /// Writes (replaces) the two-view geometry of a pair, given in the order
    /// `(image_id1, image_id2)`.
    pub fn write_two_view_geometry(
        &self,
        image_id1: u32,
        image_id2: u32,
        g: &TwoViewGeometry,
    ) -> Result<()> {
        if image_id1 == image_id2 {
            return Err(self.err(
                "two-view geometry",
                format!("image {image_id1} paired with itself"),
            ));
        }
        let swapped;
        let g = if image_id1 > image_id2 {
            swapped = g.swapped();
            &swapped
        } else {
            g
        };
        let m = |x: &Option<Matrix3<f64>>| x.as_ref().map(matrix_blob);
        let (q, t) = match &g.cam2_from_cam1 {
            Some((q, t)) => {
                let q = q.into_inner();
                (
                    Some(f64_blob(&[q.w, q.i, q.j, q.k])),
                    Some(f64_blob(t.as_slice())),
                )
            }
            None => (None, None),
        };
        self.conn
            .execute(
                "INSERT OR REPLACE INTO two_view_geometries(pair_id, rows, cols, data, config, F, E, H, qvec, tvec) VALUES (?1, ?2, 2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
                params![
                    pair_id(image_id1, image_id2) as i64,
                    g.inliers.len() as i64,
                    u32_pairs_blob(&g.inliers),
                    g.config.id(),
                    m(&g.f),
                    m(&g.e),
                    m(&g.h),
                    q,
                    t
                ],
            )
            .map_err(|e| self.err(&format!("writing two-view geometry {image_id1}-{image_id2}"), e))?;
        Ok(())
    }
}

#[path = "database_read.rs"]
mod read;
pub use read::PairMatches;
