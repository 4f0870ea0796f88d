//! Reading COLMAP text models (`cameras.txt`, `images.txt`, `points3D.txt`, and COLMAP
//! 3.12+'s `rigs.txt`, `frames.txt`), with errors that name file, line and field.

use std::collections::{BTreeMap, HashSet};
use std::path::Path;
use std::str::FromStr;

use nalgebra::{Isometry3, Point3, Quaternion, Translation3};

use reloc_pdr_core::io::parse_f64;
use reloc_pdr_core::{Error, Result};

use super::camera::{Camera, CameraModel};
use super::model::{
    DataId, Frame, Image, Point2D, Point3D, Rig, RigSensor, SensorId, SensorType, TrackElement,
};
use super::unit_quaternion;

/// Lines with their 1-based numbers, trimmed, comments (`#` first) removed. Empty lines are
/// kept: an image's 2-D point line may be empty.
fn data_lines(text: &str) -> Vec<(usize, &str)> {
    text.lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.starts_with('#'))
        .collect()
}

fn parse_int<T: FromStr>(text: &str, path: &Path, line: usize, field: &str) -> Result<T> {
    text.parse().map_err(|_| {
        Error::parse(
            path,
            line,
            field,
            format!(
                "`{text}` is not a valid integer in range for {}",
                std::any::type_name::<T>()
            ),
        )
    })
}

fn need(fields: &[&str], n: usize, path: &Path, line: usize, what: &str) -> Result<()> {
    if fields.len() < n {
        return Err(Error::parse(
            path,
            line,
            what,
            format!("expected at least {n} fields, found {}", fields.len()),
        ));
    }
    Ok(())
}

/// Seven fields `QW QX QY QZ TX TY TZ` as a rigid transform.
fn pose(f: &[&str], path: &Path, line: usize) -> Result<Isometry3<f64>> {
    let v = |i: usize, name: &str| parse_f64(f[i], path, line, name);
    let q = Quaternion::new(v(0, "QW")?, v(1, "QX")?, v(2, "QY")?, v(3, "QZ")?);
    let Some(rotation) = unit_quaternion(q) else {
        return Err(Error::parse(
            path,
            line,
            "QW",
            format!("quaternion of norm {} is not of unit norm", q.norm()),
        ));
    };
    Ok(Isometry3::from_parts(
        Translation3::new(v(4, "TX")?, v(5, "TY")?, v(6, "TZ")?),
        rotation,
    ))
}

/// Parses the text of a `cameras.txt` (`path` names it in errors).
pub fn parse_cameras_txt(path: &Path, text: &str) -> Result<BTreeMap<u32, Camera>> {
    let mut out = BTreeMap::new();
    for (line, text) in data_lines(text).into_iter().filter(|(_, t)| !t.is_empty()) {
        let f: Vec<&str> = text.split_whitespace().collect();
        need(&f, 4, path, line, "camera")?;
        let model = CameraModel::from_name(f[1]).ok_or_else(|| {
            Error::parse(
                path,
                line,
                "MODEL",
                format!(
                    "unsupported model `{}` (supported: SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV)",
                    f[1]
                ),
            )
        })?;
        let params = f[4..]
            .iter()
            .map(|v| parse_f64(v, path, line, "PARAMS"))
            .collect::<Result<Vec<f64>>>()?;
        let camera_id = parse_int(f[0], path, line, "CAMERA_ID")?;
        let cam = Camera::new(
            camera_id,
            model,
            parse_int(f[2], path, line, "WIDTH")?,
            parse_int(f[3], path, line, "HEIGHT")?,
            params,
        )
        .map_err(|m| Error::parse(path, line, "PARAMS", m))?;
        if out.insert(camera_id, cam).is_some() {
            return Err(Error::parse(
                path,
                line,
                "CAMERA_ID",
                format!("camera {camera_id} appears twice"),
            ));
        }
    }
    Ok(out)
}

/// Parses the text of an `images.txt` (two lines per image: pose and name, then the 2-D
/// points as `X Y POINT3D_ID` triples, possibly empty).
pub fn parse_images_txt(path: &Path, text: &str) -> Result<BTreeMap<u32, Image>> {
    let lines = data_lines(text);
    let mut out = BTreeMap::new();
    let mut names: HashSet<String> = HashSet::new();
    let mut k = 0;
    while k < lines.len() {
        let (line, text) = lines[k];
        if text.is_empty() {
            k += 1;
            continue;
        }
        let f: Vec<&str> = text.split_whitespace().collect();
        need(&f, 10, path, line, "image")?;
        let image_id = parse_int(f[0], path, line, "IMAGE_ID")?;
        let name = f[9..].join(" ");
        if !names.insert(name.clone()) {
            return Err(Error::parse(
                path,
                line,
                "NAME",
                format!("image name `{name}` appears twice"),
            ));
        }
        let mut image = Image {
            image_id,
            cam_from_world: pose(&f[1..8], path, line)?,
            camera_id: parse_int(f[8], path, line, "CAMERA_ID")?,
            name,
            points2d: Vec::new(),
        };
        if let Some(&(pline, ptext)) = lines.get(k + 1) {
            let p: Vec<&str> = ptext.split_whitespace().collect();
            if !p.len().is_multiple_of(3) {
                return Err(Error::parse(
                    path,
                    pline,
                    "POINTS2D",
                    format!("expected triples X Y POINT3D_ID, found {} fields", p.len()),
                ));
            }
            for c in p.chunks(3) {
                let id: i64 = parse_int(c[2], path, pline, "POINT3D_ID")?;
                if id < -1 {
                    return Err(Error::parse(
                        path,
                        pline,
                        "POINT3D_ID",
                        format!("{id}: ids are non-negative, -1 for none"),
                    ));
                }
                image.points2d.push(Point2D {
                    xy: [
                        parse_f64(c[0], path, pline, "X")?,
                        parse_f64(c[1], path, pline, "Y")?,
                    ],
                    point3d_id: u64::try_from(id).ok(),
                });
            }
        }
        if out.insert(image_id, image).is_some() {
            return Err(Error::parse(
                path,
                line,
                "IMAGE_ID",
                format!("image {image_id} appears twice"),
            ));
        }
        k += 2;
    }
    Ok(out)
}

/// Parses the text of a `points3D.txt`.
pub fn parse_points3d_txt(path: &Path, text: &str) -> Result<BTreeMap<u64, Point3D>> {
    let mut out = BTreeMap::new();
    for (line, text) in data_lines(text).into_iter().filter(|(_, t)| !t.is_empty()) {
        let f: Vec<&str> = text.split_whitespace().collect();
        need(&f, 8, path, line, "point")?;
        if !(f.len() - 8).is_multiple_of(2) {
            return Err(Error::parse(
                path,
                line,
                "TRACK",
                "expected pairs IMAGE_ID POINT2D_IDX",
            ));
        }
        let v = |i: usize, name: &str| parse_f64(f[i], path, line, name);
        let track = f[8..]
            .chunks(2)
            .map(|c| {
                Ok(TrackElement {
                    image_id: parse_int(c[0], path, line, "IMAGE_ID")?,
                    point2d_idx: parse_int(c[1], path, line, "POINT2D_IDX")?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let p = Point3D {
            point3d_id: parse_int(f[0], path, line, "POINT3D_ID")?,
            xyz: Point3::new(v(1, "X")?, v(2, "Y")?, v(3, "Z")?),
            rgb: [
                parse_int(f[4], path, line, "R")?,
                parse_int(f[5], path, line, "G")?,
                parse_int(f[6], path, line, "B")?,
            ],
            error: v(7, "ERROR")?,
            track,
        };
        let id = p.point3d_id;
        if out.insert(id, p).is_some() {
            return Err(Error::parse(
                path,
                line,
                "POINT3D_ID",
                format!("3-D point {id} appears twice"),
            ));
        }
    }
    Ok(out)
}

fn sensor(f: &[&str], path: &Path, line: usize, what: &str) -> Result<SensorId> {
    let kind = SensorType::from_name(f[0]).ok_or_else(|| {
        Error::parse(
            path,
            line,
            format!("{what}_TYPE"),
            format!("unknown sensor type `{}` (CAMERA, IMU)", f[0]),
        )
    })?;
    Ok(SensorId {
        kind,
        id: parse_int(f[1], path, line, &format!("{what}_ID"))?,
    })
}

/// Parses the text of a `rigs.txt` (COLMAP 3.12+): `RIG_ID NUM_SENSORS [REF_SENSOR_TYPE
/// REF_SENSOR_ID] (SENSOR_TYPE SENSOR_ID HAS_POSE [QW QX QY QZ TX TY TZ])*`.
pub fn parse_rigs_txt(path: &Path, text: &str) -> Result<BTreeMap<u32, Rig>> {
    let mut out = BTreeMap::new();
    for (line, text) in data_lines(text).into_iter().filter(|(_, t)| !t.is_empty()) {
        let f: Vec<&str> = text.split_whitespace().collect();
        need(&f, 2, path, line, "rig")?;
        let rig_id = parse_int(f[0], path, line, "RIG_ID")?;
        let num_sensors: u32 = parse_int(f[1], path, line, "NUM_SENSORS")?;
        let mut k = 2;
        let ref_sensor = if num_sensors > 0 {
            need(&f, k + 2, path, line, "REF_SENSOR")?;
            k += 2;
            Some(sensor(&f[k - 2..k], path, line, "REF_SENSOR")?)
        } else {
            None
        };
        let mut sensors = Vec::new();
        for _ in 1..num_sensors {
            need(&f, k + 3, path, line, "SENSORS")?;
            let s = sensor(&f[k..k + 2], path, line, "SENSOR")?;
            let sensor_from_rig = match f[k + 2] {
                "0" => None,
                "1" => {
                    need(&f, k + 10, path, line, "SENSORS")?;
                    Some(pose(&f[k + 3..k + 10], path, line)?)
                }
                other => {
                    return Err(Error::parse(
                        path,
                        line,
                        "HAS_POSE",
                        format!("`{other}` is not 0 or 1"),
                    ))
                }
            };
            k += if sensor_from_rig.is_some() { 10 } else { 3 };
            sensors.push(RigSensor {
                sensor: s,
                sensor_from_rig,
            });
        }
        if k != f.len() {
            return Err(Error::parse(
                path,
                line,
                "SENSORS",
                format!("{} fields after the last sensor", f.len() - k),
            ));
        }
        let rig = Rig {
            rig_id,
            ref_sensor,
            sensors,
        };
        if out.insert(rig_id, rig).is_some() {
            return Err(Error::parse(
                path,
                line,
                "RIG_ID",
                format!("rig {rig_id} appears twice"),
            ));
        }
    }
    Ok(out)
}

/// Parses the text of a `frames.txt` (COLMAP 3.12+): `FRAME_ID RIG_ID QW QX QY QZ TX TY TZ
/// NUM_DATA_IDS (SENSOR_TYPE SENSOR_ID DATA_ID)*`.
pub fn parse_frames_txt(path: &Path, text: &str) -> Result<BTreeMap<u32, Frame>> {
    let mut out = BTreeMap::new();
    for (line, text) in data_lines(text).into_iter().filter(|(_, t)| !t.is_empty()) {
        let f: Vec<&str> = text.split_whitespace().collect();
        need(&f, 10, path, line, "frame")?;
        let frame_id = parse_int(f[0], path, line, "FRAME_ID")?;
        let nd: usize = parse_int(f[9], path, line, "NUM_DATA_IDS")?;
        if f.len() - 10 != nd.saturating_mul(3) {
            return Err(Error::parse(
                path,
                line,
                "DATA_IDS",
                format!(
                    "NUM_DATA_IDS {nd} needs {} fields, found {}",
                    nd.saturating_mul(3),
                    f.len() - 10
                ),
            ));
        }
        let data_ids = f[10..]
            .chunks(3)
            .map(|c| {
                Ok(DataId {
                    sensor: sensor(c, path, line, "SENSOR")?,
                    id: parse_int(c[2], path, line, "DATA_ID")?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let frame = Frame {
            frame_id,
            rig_id: parse_int(f[1], path, line, "RIG_ID")?,
            rig_from_world: pose(&f[2..9], path, line)?,
            data_ids,
        };
        if out.insert(frame_id, frame).is_some() {
            return Err(Error::parse(
                path,
                line,
                "FRAME_ID",
                format!("frame {frame_id} appears twice"),
            ));
        }
    }
    Ok(out)
}
