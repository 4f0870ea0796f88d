//! Reading COLMAP binary models (`cameras.bin`, `images.bin`, `points3D.bin`, and COLMAP
//! 3.12+'s `rigs.bin`, `frames.bin`), little endian, with errors naming file, byte offset and
//! field. Counts in the files are never trusted for allocation: vectors grow as records are
//! actually read.

use std::collections::{BTreeMap, HashSet};
use std::path::Path;

use nalgebra::{Isometry3, Point3, Quaternion, Translation3};

use reloc_pdr_core::{Error, Result};

use super::camera::{Camera, CameraModel};
use super::model::{
    DataId, Frame, Image, Point2D, Point3D, Rig, RigSensor, SensorId, SensorType, TrackElement,
};
use super::unit_quaternion;

/// A cursor over a file's bytes that reports errors with the byte offset of the field.
struct Cursor<'a> {
    path: &'a Path,
    data: &'a [u8],
    pos: usize,
}

impl<'a> Cursor<'a> {
    fn new(path: &'a Path, data: &'a [u8]) -> Self {
        Self { path, data, pos: 0 }
    }

    fn error_at(&self, pos: usize, field: &str, message: impl std::fmt::Display) -> Error {
        Error::invalid(self.path, format!("byte {pos}: field `{field}`: {message}"))
    }

    fn take<const N: usize>(&mut self, field: &str) -> Result<[u8; N]> {
        let end = self.pos.checked_add(N).filter(|&e| e <= self.data.len());
        let Some(end) = end else {
            return Err(self.error_at(
                self.pos,
                field,
                format!(
                    "file ends: {N} bytes needed, {} left",
                    self.data.len() - self.pos
                ),
            ));
        };
        let mut out = [0u8; N];
        out.copy_from_slice(&self.data[self.pos..end]);
        self.pos = end;
        Ok(out)
    }

    fn u8(&mut self, field: &str) -> Result<u8> {
        Ok(self.take::<1>(field)?[0])
    }

    fn u32(&mut self, field: &str) -> Result<u32> {
        Ok(u32::from_le_bytes(self.take(field)?))
    }

    fn i32(&mut self, field: &str) -> Result<i32> {
        Ok(i32::from_le_bytes(self.take(field)?))
    }

    fn u64(&mut self, field: &str) -> Result<u64> {
        Ok(u64::from_le_bytes(self.take(field)?))
    }

    /// A finite double.
    fn f64(&mut self, field: &str) -> Result<f64> {
        let pos = self.pos;
        let v = f64::from_le_bytes(self.take(field)?);
        if !v.is_finite() {
            return Err(self.error_at(pos, field, format!("{v} is not finite")));
        }
        Ok(v)
    }

    /// A count field (u64) whose records take at least `min_record` bytes each: rejected when
    /// the rest of the file cannot hold that many.
    fn count(&mut self, field: &str, min_record: usize) -> Result<u64> {
        let pos = self.pos;
        let n = self.u64(field)?;
        let left = (self.data.len() - self.pos) as u64;
        if n.checked_mul(min_record as u64).is_none_or(|b| b > left) {
            return Err(self.error_at(
                pos,
                field,
                format!("{n} records of at least {min_record} bytes do not fit in the {left} bytes left"),
            ));
        }
        Ok(n)
    }

    /// A NUL-terminated UTF-8 string.
    fn cstring(&mut self, field: &str) -> Result<String> {
        let start = self.pos;
        let Some(len) = self.data[start..].iter().position(|&b| b == 0) else {
            return Err(self.error_at(start, field, "no terminating NUL byte before the end"));
        };
        let s = std::str::from_utf8(&self.data[start..start + len])
            .map_err(|e| self.error_at(start, field, format!("not UTF-8: {e}")))?;
        self.pos = start + len + 1;
        Ok(s.to_owned())
    }

    /// `QW QX QY QZ TX TY TZ` as a rigid transform.
    fn pose(&mut self, what: &str) -> Result<Isometry3<f64>> {
        let pos = self.pos;
        let q = Quaternion::new(
            self.f64(&format!("{what} QW"))?,
            self.f64(&format!("{what} QX"))?,
            self.f64(&format!("{what} QY"))?,
            self.f64(&format!("{what} QZ"))?,
        );
        let Some(rotation) = unit_quaternion(q) else {
            return Err(self.error_at(
                pos,
                &format!("{what} QW"),
                format!("quaternion of norm {} is not of unit norm", q.norm()),
            ));
        };
        let t = Translation3::new(
            self.f64(&format!("{what} TX"))?,
            self.f64(&format!("{what} TY"))?,
            self.f64(&format!("{what} TZ"))?,
        );
        Ok(Isometry3::from_parts(t, rotation))
    }

    fn finish(&self) -> Result<()> {
        if self.pos != self.data.len() {
            return Err(self.error_at(
                self.pos,
                "end",
                format!("{} bytes of trailing data", self.data.len() - self.pos),
            ));
        }
        Ok(())
    }
}

/// Parses the bytes of a `cameras.bin` (`path` names it in errors).
pub fn parse_cameras_bin(path: &Path, data: &[u8]) -> Result<BTreeMap<u32, Camera>> {
    let mut c = Cursor::new(path, data);
    let n = c.count("num_cameras", 4 + 4 + 8 + 8)?;
    let mut out = BTreeMap::new();
    for _ in 0..n {
        let at = c.pos;
        let camera_id = c.u32("camera_id")?;
        let model_at = c.pos;
        let model_id = c.i32("model_id")?;
        let model = CameraModel::from_id(model_id.into()).ok_or_else(|| {
            c.error_at(
                model_at,
                "model_id",
                format!("unsupported camera model id {model_id} (supported: SIMPLE_PINHOLE 0, PINHOLE 1, SIMPLE_RADIAL 2, RADIAL 3, OPENCV 4)"),
            )
        })?;
        let width_at = c.pos;
        let width = u32::try_from(c.u64("width")?)
            .map_err(|_| c.error_at(width_at, "width", "larger than 2^32 - 1"))?;
        let height_at = c.pos;
        let height = u32::try_from(c.u64("height")?)
            .map_err(|_| c.error_at(height_at, "height", "larger than 2^32 - 1"))?;
        let mut params = Vec::new();
        for _ in 0..model.num_params() {
            params.push(c.f64("params")?);
        }
        let cam = Camera {
            camera_id,
            model,
            width,
            height,
            params,
        };
        if out.insert(camera_id, cam).is_some() {
            return Err(c.error_at(at, "camera_id", format!("camera {camera_id} appears twice")));
        }
    }
    c.finish()?;
    Ok(out)
}

/// Parses the bytes of an `images.bin`.
pub fn parse_images_bin(path: &Path, data: &[u8]) -> Result<BTreeMap<u32, Image>> {
    let mut c = Cursor::new(path, data);
    let n = c.count("num_reg_images", 4 + 7 * 8 + 4 + 1 + 8)?;
    let mut out = BTreeMap::new();
    let mut names = HashSet::new();
    for _ in 0..n {
        let at = c.pos;
        let image_id = c.u32("image_id")?;
        let cam_from_world = c.pose("cam_from_world")?;
        let camera_id = c.u32("camera_id")?;
        let name_at = c.pos;
        let name = c.cstring("name")?;
        if !names.insert(name.clone()) {
            return Err(c.error_at(
                name_at,
                "name",
                format!("image name `{name}` appears twice"),
            ));
        }
        let np = c.count("num_points2D", 8 + 8 + 8)?;
        let mut points2d = Vec::new();
        for _ in 0..np {
            let xy = [c.f64("x")?, c.f64("y")?];
            let id = c.u64("point3D_id")?;
            points2d.push(Point2D {
                xy,
                point3d_id: (id != u64::MAX).then_some(id),
            });
        }
        let im = Image {
            image_id,
            cam_from_world,
            camera_id,
            name,
            points2d,
        };
        if out.insert(image_id, im).is_some() {
            return Err(c.error_at(at, "image_id", format!("image {image_id} appears twice")));
        }
    }
    c.finish()?;
    Ok(out)
}

/// Parses the bytes of a `points3D.bin`.
pub fn parse_points3d_bin(path: &Path, data: &[u8]) -> Result<BTreeMap<u64, Point3D>> {
    let mut c = Cursor::new(path, data);
    let n = c.count("num_points3D", 8 + 3 * 8 + 3 + 8 + 8)?;
    let mut out = BTreeMap::new();
    for _ in 0..n {
        let at = c.pos;
        let point3d_id = c.u64("point3D_id")?;
        let xyz = Point3::new(c.f64("x")?, c.f64("y")?, c.f64("z")?);
        let rgb = [c.u8("r")?, c.u8("g")?, c.u8("b")?];
        let error = c.f64("error")?;
        let nt = c.count("track_length", 8)?;
        let mut track = Vec::new();
        for _ in 0..nt {
            track.push(TrackElement {
                image_id: c.u32("image_id")?,
                point2d_idx: c.u32("point2D_idx")?,
            });
        }
        let p = Point3D {
            point3d_id,
            xyz,
            rgb,
            error,
            track,
        };
        if out.insert(point3d_id, p).is_some() {
            return Err(c.error_at(
                at,
                "point3D_id",
                format!("3-D point {point3d_id} appears twice"),
            ));
        }
    }
    c.finish()?;
    Ok(out)
}

fn sensor(c: &mut Cursor<'_>, what: &str) -> Result<SensorId> {
    let at = c.pos;
    let t = c.i32(&format!("{what} type"))?;
    let kind = SensorType::from_id(t).ok_or_else(|| {
        c.error_at(
            at,
            &format!("{what} type"),
            format!("unknown sensor type {t} (CAMERA 0, IMU 1)"),
        )
    })?;
    Ok(SensorId {
        kind,
        id: c.u32(&format!("{what} id"))?,
    })
}

/// Parses the bytes of a `rigs.bin` (COLMAP 3.12+).
pub fn parse_rigs_bin(path: &Path, data: &[u8]) -> Result<BTreeMap<u32, Rig>> {
    let mut c = Cursor::new(path, data);
    let n = c.count("num_rigs", 4 + 4)?;
    let mut out = BTreeMap::new();
    for _ in 0..n {
        let at = c.pos;
        let rig_id = c.u32("rig_id")?;
        let num_sensors = c.u32("num_sensors")?;
        let ref_sensor = if num_sensors > 0 {
            Some(sensor(&mut c, "ref_sensor")?)
        } else {
            None
        };
        let mut sensors = Vec::new();
        for _ in 1..num_sensors {
            let s = sensor(&mut c, "sensor")?;
            let has_at = c.pos;
            let sensor_from_rig = match c.u8("has_pose")? {
                0 => None,
                1 => Some(c.pose("sensor_from_rig")?),
                v => return Err(c.error_at(has_at, "has_pose", format!("{v} is not 0 or 1"))),
            };
            sensors.push(RigSensor {
                sensor: s,
                sensor_from_rig,
            });
        }
        let rig = Rig {
            rig_id,
            ref_sensor,
            sensors,
        };
        if out.insert(rig_id, rig).is_some() {
            return Err(c.error_at(at, "rig_id", format!("rig {rig_id} appears twice")));
        }
    }
    c.finish()?;
    Ok(out)
}

/// Parses the bytes of a `frames.bin` (COLMAP 3.12+).
pub fn parse_frames_bin(path: &Path, data: &[u8]) -> Result<BTreeMap<u32, Frame>> {
    let mut c = Cursor::new(path, data);
    let n = c.count("num_frames", 4 + 4 + 7 * 8 + 4)?;
    let mut out = BTreeMap::new();
    for _ in 0..n {
        let at = c.pos;
        let frame_id = c.u32("frame_id")?;
        let rig_id = c.u32("rig_id")?;
        let rig_from_world = c.pose("rig_from_world")?;
        let nd = c.u32("num_data_ids")?;
        let mut data_ids = Vec::new();
        for _ in 0..nd {
            let s = sensor(&mut c, "data sensor")?;
            data_ids.push(DataId {
                sensor: s,
                id: c.u64("data id")?,
            });
        }
        let f = Frame {
            frame_id,
            rig_id,
            rig_from_world,
            data_ids,
        };
        if out.insert(frame_id, f).is_some() {
            return Err(c.error_at(at, "frame_id", format!("frame {frame_id} appears twice")));
        }
    }
    c.finish()?;
    Ok(out)
}
