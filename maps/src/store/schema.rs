//! The SQL schema of a map file (version [`SCHEMA_VERSION`]); documented in docs/FORMATS.md.
//!
//! Blobs are little-endian arrays: keypoints `f32 × 2` per keypoint (x, y in COLMAP pixel
//! convention), scores `f32`, descriptors `f32` or `f16` row-major `rows × cols`, camera
//! parameters `f64`, global descriptors `f32`, matches `u32 × 2` (keypoint index in image 1,
//! in image 2), tag corners `f64 × 12`.

/// Version of the schema below. A map with another version is refused on opening.
pub const SCHEMA_VERSION: i64 = 1;

/// Creates every table and index of an empty map.
pub const CREATE: &str = r#"
CREATE TABLE meta (
    key   TEXT PRIMARY KEY NOT NULL,
    value TEXT NOT NULL
);
CREATE TABLE cameras (
    camera_id INTEGER PRIMARY KEY NOT NULL,
    model     TEXT NOT NULL,
    width     INTEGER NOT NULL,
    height    INTEGER NOT NULL,
    params    BLOB NOT NULL
);
CREATE TABLE images (
    image_id  INTEGER PRIMARY KEY NOT NULL,
    name      TEXT NOT NULL UNIQUE,
    camera_id INTEGER NOT NULL REFERENCES cameras(camera_id),
    qw REAL NOT NULL, qx REAL NOT NULL, qy REAL NOT NULL, qz REAL NOT NULL,
    tx REAL NOT NULL, ty REAL NOT NULL, tz REAL NOT NULL
);
CREATE TABLE keypoints (
    image_id INTEGER PRIMARY KEY NOT NULL REFERENCES images(image_id),
    count    INTEGER NOT NULL,
    xy       BLOB NOT NULL,
    scores   BLOB NOT NULL
);
CREATE TABLE descriptors (
    image_id INTEGER PRIMARY KEY NOT NULL REFERENCES images(image_id),
    rows     INTEGER NOT NULL,
    cols     INTEGER NOT NULL,
    dtype    TEXT NOT NULL CHECK (dtype IN ('f32', 'f16')),
    data     BLOB NOT NULL
);
CREATE TABLE matches (
    image_id1 INTEGER NOT NULL,
    image_id2 INTEGER NOT NULL,
    count     INTEGER NOT NULL,
    data      BLOB NOT NULL,
    PRIMARY KEY (image_id1, image_id2)
) WITHOUT ROWID;
CREATE TABLE points3d (
    point3d_id INTEGER PRIMARY KEY NOT NULL,
    x REAL NOT NULL, y REAL NOT NULL, z REAL NOT NULL,
    r INTEGER NOT NULL, g INTEGER NOT NULL, b INTEGER NOT NULL,
    error REAL NOT NULL,
    track_length INTEGER NOT NULL
);
CREATE TABLE observations (
    image_id     INTEGER NOT NULL,
    keypoint_idx INTEGER NOT NULL,
    point3d_id   INTEGER NOT NULL REFERENCES points3d(point3d_id),
    PRIMARY KEY (image_id, keypoint_idx)
) WITHOUT ROWID;
CREATE INDEX observations_by_point ON observations(point3d_id);
CREATE TABLE global_descriptors (
    image_id INTEGER PRIMARY KEY NOT NULL REFERENCES images(image_id),
    dim      INTEGER NOT NULL,
    data     BLOB NOT NULL
);
CREATE TABLE blobs (
    key  TEXT PRIMARY KEY NOT NULL,
    data BLOB NOT NULL
);
CREATE TABLE covisibility (
    image_id     INTEGER NOT NULL,
    other_id     INTEGER NOT NULL,
    shared_points INTEGER NOT NULL,
    PRIMARY KEY (image_id, other_id)
) WITHOUT ROWID;
CREATE TABLE tags (
    tag_id   INTEGER PRIMARY KEY NOT NULL,
    size     REAL NOT NULL,
    corners  BLOB NOT NULL,
    views    INTEGER NOT NULL,
    reprojection_rms_px REAL NOT NULL,
    edge_residual REAL NOT NULL
);
"#;
