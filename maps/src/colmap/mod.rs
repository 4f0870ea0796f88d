//! COLMAP sparse models, text and binary, and COLMAP's `database.db`, read and written as
//! COLMAP does (its `model_converter` text/binary layout; COLMAP 3.12+'s rigs and frames).
//!
//! Conventions carried over from COLMAP: an image's pose is `cam_from_world` (COLMAP stores
//! `QW QX QY QZ TX TY TZ` with `x_cam = R x_world + t`); camera frame x right, y down, z
//! forward; pixel coordinates with the centre of the top-left pixel at (0.5, 0.5); ids are
//! positive integers; a 2-D point with no 3-D point has `POINT3D_ID = -1` (text) or
//! `u64::MAX` (binary).
//!
//! - [`read_model`] reads a model folder, binary (`*.bin`) when present, else text
//!   (`*.txt`), the way COLMAP's own reader chooses; [`write_text`] and [`write_binary`] write
//!   one. Every reader checks cross references (cameras, tracks, names) so a model that loads
//!   is consistent; a model without 3-D points (poses only) is valid.
//! - [`Reconstruction::without_images`] drops images and their observations (hold-out
//!   evaluations: the reduced model keeps the full model's frame).
//! - Rigs and frames (COLMAP 3.12+): when `rigs.*` and `frames.*` are present they are read
//!   and kept in [`Reconstruction::rigs`] / [`Reconstruction::frames`], and each image's
//!   `cam_from_world` is taken from its frame (`sensor_from_rig · rig_from_world`), as COLMAP
//!   does; a model of trivial single-camera rigs loads into the same images as its 3.8 export.
//! - Errors name the file and the line and field (text) or the byte offset and field
//!   (binary); truncated or corrupt files give errors, never panics, and counts in binary
//!   files are checked against the bytes left before anything is allocated.

mod binary_read;
mod binary_write;
mod camera;
pub mod database;
mod model;
mod subset;
mod text_read;
mod text_write;

use std::path::{Path, PathBuf};

use reloc_pdr_core::io::read_text;
use reloc_pdr_core::{Error, Result};

pub use binary_read::{
    parse_cameras_bin, parse_frames_bin, parse_images_bin, parse_points3d_bin, parse_rigs_bin,
};
pub use binary_write::{cameras_bin, frames_bin, images_bin, points3d_bin, rigs_bin, write_binary};
pub use camera::{Camera, CameraModel};
pub use model::{
    DataId, Frame, Image, ModelStats, Point2D, Point3D, Reconstruction, Rig, RigSensor, SensorId,
    SensorType, TrackElement,
};
pub use subset::SubsetReport;
pub use text_read::{
    parse_cameras_txt, parse_frames_txt, parse_images_txt, parse_points3d_txt, parse_rigs_txt,
};
pub use text_write::{write_text, write_text_model};

/// Largest accepted deviation of a stored quaternion from unit norm.
pub(crate) const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// A stored quaternion `QW QX QY QZ` as a rotation; `None` when its norm is off unit by more
/// than [`QUATERNION_NORM_TOLERANCE`]. A quaternion of unit norm to within 1e-12 is kept
/// bit-for-bit (so models round-trip exactly), others are normalised.
pub(crate) fn unit_quaternion(
    q: nalgebra::Quaternion<f64>,
) -> Option<nalgebra::UnitQuaternion<f64>> {
    let n = q.norm();
    if (n - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        None
    } else if (n - 1.0).abs() < 1e-12 {
        Some(nalgebra::UnitQuaternion::new_unchecked(q))
    } else {
        Some(nalgebra::UnitQuaternion::from_quaternion(q))
    }
}

/// The two on-disk forms of a model.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModelFormat {
    /// `cameras.txt`, `images.txt`, `points3D.txt` (+ `rigs.txt`, `frames.txt`).
    Text,
    /// `cameras.bin`, `images.bin`, `points3D.bin` (+ `rigs.bin`, `frames.bin`).
    Binary,
}

impl ModelFormat {
    fn ext(self) -> &'static str {
        match self {
            Self::Text => "txt",
            Self::Binary => "bin",
        }
    }
}

/// The format of the model in `dir`: binary when its three core files are present, else
/// text when they are; an error naming what is missing otherwise.
pub fn detect_format(dir: &Path) -> Result<ModelFormat> {
    let has = |f: ModelFormat| {
        ["cameras", "images", "points3D"]
            .iter()
            .all(|n| dir.join(format!("{n}.{}", f.ext())).is_file())
    };
    if has(ModelFormat::Binary) {
        return Ok(ModelFormat::Binary);
    }
    if has(ModelFormat::Text) {
        return Ok(ModelFormat::Text);
    }
    if !dir.is_dir() {
        return Err(Error::invalid(dir, "COLMAP model folder does not exist"));
    }
    let missing: Vec<String> = [ModelFormat::Binary, ModelFormat::Text]
        .iter()
        .flat_map(|f| {
            ["cameras", "images", "points3D"]
                .iter()
                .map(move |n| format!("{n}.{}", f.ext()))
        })
        .filter(|n| !dir.join(n).is_file())
        .collect();
    Err(Error::invalid(
        dir,
        format!(
            "not a COLMAP model: needs cameras, images and points3D as .bin or .txt; missing {}",
            missing.join(", ")
        ),
    ))
}

/// Reads the model in `dir`, binary or text ([`detect_format`]), with its rigs and frames
/// when present, and checks it.
pub fn read_model(dir: &Path) -> Result<Reconstruction> {
    match detect_format(dir)? {
        ModelFormat::Binary => read_binary_model(dir),
        ModelFormat::Text => read_text_model(dir),
    }
}

fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| Error::io(path, e))
}

/// The rigs and frames files of a model, both or neither.
fn rig_files(dir: &Path, ext: &str) -> Result<Option<(PathBuf, PathBuf)>> {
    let rigs = dir.join(format!("rigs.{ext}"));
    let frames = dir.join(format!("frames.{ext}"));
    match (rigs.is_file(), frames.is_file()) {
        (true, true) => Ok(Some((rigs, frames))),
        (false, false) => Ok(None),
        (true, false) => Err(Error::invalid(
            &frames,
            "missing: rigs given without frames",
        )),
        (false, true) => Err(Error::invalid(&rigs, "missing: frames given without rigs")),
    }
}

/// Cross-reference checks and frame poses of a freshly read model.
fn finish(dir: &Path, mut model: Reconstruction) -> Result<Reconstruction> {
    model.apply_frames().map_err(|m| Error::invalid(dir, m))?;
    model
        .check_consistency()
        .map_err(|m| Error::invalid(dir, m))?;
    Ok(model)
}

/// Reads a text model (`cameras.txt`, `images.txt`, `points3D.txt`, and `rigs.txt` +
/// `frames.txt` when present) from `dir` and checks it.
pub fn read_text_model(dir: &Path) -> Result<Reconstruction> {
    let mut model = Reconstruction::default();
    let p = dir.join("cameras.txt");
    model.cameras = parse_cameras_txt(&p, &read_text(&p)?)?;
    let p = dir.join("images.txt");
    model.images = parse_images_txt(&p, &read_text(&p)?)?;
    let p = dir.join("points3D.txt");
    model.points3d = parse_points3d_txt(&p, &read_text(&p)?)?;
    if let Some((r, f)) = rig_files(dir, "txt")? {
        model.rigs = parse_rigs_txt(&r, &read_text(&r)?)?;
        model.frames = parse_frames_txt(&f, &read_text(&f)?)?;
    }
    finish(dir, model)
}

/// Reads a binary model (`cameras.bin`, `images.bin`, `points3D.bin`, and `rigs.bin` +
/// `frames.bin` when present) from `dir` and checks it.
pub fn read_binary_model(dir: &Path) -> Result<Reconstruction> {
    let mut model = Reconstruction::default();
    let p = dir.join("cameras.bin");
    model.cameras = parse_cameras_bin(&p, &read_bytes(&p)?)?;
    let p = dir.join("images.bin");
    model.images = parse_images_bin(&p, &read_bytes(&p)?)?;
    let p = dir.join("points3D.bin");
    model.points3d = parse_points3d_bin(&p, &read_bytes(&p)?)?;
    if let Some((r, f)) = rig_files(dir, "bin")? {
        model.rigs = parse_rigs_bin(&r, &read_bytes(&r)?)?;
        model.frames = parse_frames_bin(&f, &read_bytes(&f)?)?;
    }
    finish(dir, model)
}

/// Writes `model` into `dir` in `format`.
pub fn write_model(dir: &Path, model: &Reconstruction, format: ModelFormat) -> Result<()> {
    match format {
        ModelFormat::Text => write_text(dir, model),
        ModelFormat::Binary => write_binary(dir, model),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};

    fn sample() -> Reconstruction {
        let mut r = Reconstruction::default();
        r.cameras.insert(
            1,
            Camera {
                camera_id: 1,
                model: CameraModel::Pinhole,
                width: 640,
                height: 480,
                params: vec![500.0, 501.0, 320.0, 240.0],
            },
        );
        for id in 1..=2u32 {
            r.images.insert(
                id,
                Image {
                    image_id: id,
                    cam_from_world: Isometry3::from_parts(
                        Translation3::new(0.1 * id as f64, -0.2, 1.5),
                        UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3 * id as f64),
                    ),
                    camera_id: 1,
                    name: format!("{id:05}.png"),
                    points2d: vec![
                        Point2D {
                            xy: [10.5, 20.25],
                            point3d_id: Some(7),
                        },
                        Point2D {
                            xy: [100.0, 200.0],
                            point3d_id: None,
                        },
                    ],
                },
            );
        }
        r.points3d.insert(
            7,
            Point3D {
                point3d_id: 7,
                xyz: Point3::new(1.0, 2.0, 3.0),
                rgb: [10, 20, 30],
                error: 0.5,
                track: vec![
                    TrackElement {
                        image_id: 1,
                        point2d_idx: 0,
                    },
                    TrackElement {
                        image_id: 2,
                        point2d_idx: 0,
                    },
                ],
            },
        );
        r
    }

    #[test]
    fn text_model_round_trips() {
        let r = sample();
        r.check_consistency().expect("consistent");
        let dir = tempfile::tempdir().expect("tmp");
        write_text_model(dir.path(), &r).expect("write");
        let back = read_text_model(dir.path()).expect("read");
        assert_eq!(back.cameras, r.cameras);
        assert_eq!(back.points3d, r.points3d);
        for (id, im) in &r.images {
            let b = &back.images[id];
            assert_eq!(b.name, im.name);
            assert_eq!(b.points2d, im.points2d);
            let d = b.cam_from_world.inverse() * im.cam_from_world;
            assert!(d.translation.vector.norm() < 1e-9 && d.rotation.angle() < 1e-9);
        }
        let c = back.images[&1].center();
        let expect = r.images[&1].cam_from_world.inverse() * Point3::origin();
        assert!((c - expect).norm() < 1e-9);
        // Each file saved again with a byte-order mark (an editor that writes one) reads the same.
        for f in ["cameras.txt", "images.txt", "points3D.txt"] {
            let p = dir.path().join(f);
            let text = std::fs::read_to_string(&p).expect("read");
            std::fs::write(&p, format!("\u{feff}{text}")).expect("write");
        }
        let marked = read_text_model(dir.path()).expect("read with marks");
        assert_eq!(marked.cameras, back.cameras);
        assert_eq!(marked.points3d, back.points3d);
        assert_eq!(marked.images.len(), back.images.len());
    }

    #[test]
    fn inconsistent_track_is_reported() {
        let mut r = sample();
        if let Some(p) = r.points3d.get_mut(&7) {
            p.track[1].point2d_idx = 1;
        }
        assert!(r.check_consistency().is_err());
    }
}
