//! Reading COLMAP text models, with errors that name file, line and field.

use std::path::Path;
use std::str::FromStr;

use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion};

use reloc_pdr_core::io::parse_f64;
use reloc_pdr_core::{Error, Result};

use super::{Camera, CameraModel, Image, Point2D, Point3D, Reconstruction, TrackElement};

/// Largest accepted deviation of a stored quaternion from unit norm.
const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

/// Non-comment lines with their 1-based line numbers (empty lines kept: an image's 2-D point
/// line may be empty).
fn data_lines(path: &Path) -> Result<Vec<(usize, String)>> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    Ok(text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.starts_with('#'))
        .map(|(i, l)| (i + 1, l.trim().to_owned()))
        .collect())
}

fn parse_int<T: FromStr>(text: &str, path: &Path, line: usize, field: &str) -> Result<T> {
    text.parse().map_err(|_| {
        Error::parse(
            path,
            line,
            field,
            format!("`{text}` is not a valid integer"),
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

/// Reads `cameras.txt`, `images.txt` and `points3D.txt` from `dir` and checks their cross
/// references.
pub fn read_text_model(dir: &Path) -> Result<Reconstruction> {
    let mut model = Reconstruction::default();

    let path = dir.join("cameras.txt");
    for (line, text) in data_lines(&path)?
        .into_iter()
        .filter(|(_, t)| !t.is_empty())
    {
        let f: Vec<&str> = text.split_whitespace().collect();
        need(&f, 4, &path, line, "camera")?;
        let model_kind = CameraModel::from_name(f[1]).ok_or_else(|| {
            Error::parse(
                &path,
                line,
                "MODEL",
                format!("unsupported model `{}`", f[1]),
            )
        })?;
        let params = f[4..]
            .iter()
            .map(|v| parse_f64(v, &path, line, "PARAMS"))
            .collect::<Result<Vec<f64>>>()?;
        if params.len() != model_kind.num_params() {
            return Err(Error::parse(
                &path,
                line,
                "PARAMS",
                format!(
                    "{} takes {} parameters, found {}",
                    f[1],
                    model_kind.num_params(),
                    params.len()
                ),
            ));
        }
        let cam = Camera {
            camera_id: parse_int(f[0], &path, line, "CAMERA_ID")?,
            model: model_kind,
            width: parse_int(f[2], &path, line, "WIDTH")?,
            height: parse_int(f[3], &path, line, "HEIGHT")?,
            params,
        };
        model.cameras.insert(cam.camera_id, cam);
    }

    let path = dir.join("images.txt");
    let lines = data_lines(&path)?;
    let mut k = 0;
    while k < lines.len() {
        let (line, text) = &lines[k];
        if text.is_empty() {
            k += 1;
            continue;
        }
        let f: Vec<&str> = text.split_whitespace().collect();
        need(&f, 10, &path, *line, "image")?;
        let v = |i: usize, name: &str| parse_f64(f[i], &path, *line, name);
        let q = Quaternion::new(v(1, "QW")?, v(2, "QX")?, v(3, "QY")?, v(4, "QZ")?);
        if (q.norm() - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
            return Err(Error::parse(
                &path,
                *line,
                "QW",
                "quaternion is not of unit norm",
            ));
        }
        let cam_from_world = Isometry3::from_parts(
            Translation3::new(v(5, "TX")?, v(6, "TY")?, v(7, "TZ")?),
            UnitQuaternion::from_quaternion(q),
        );
        let mut image = Image {
            image_id: parse_int(f[0], &path, *line, "IMAGE_ID")?,
            cam_from_world,
            camera_id: parse_int(f[8], &path, *line, "CAMERA_ID")?,
            name: f[9..].join(" "),
            points2d: Vec::new(),
        };
        if let Some((pline, ptext)) = lines.get(k + 1) {
            let p: Vec<&str> = ptext.split_whitespace().collect();
            if !p.len().is_multiple_of(3) {
                return Err(Error::parse(
                    &path,
                    *pline,
                    "POINTS2D",
                    "expected triples X Y POINT3D_ID",
                ));
            }
            for c in p.chunks(3) {
                let id: i64 = parse_int(c[2], &path, *pline, "POINT3D_ID")?;
                image.points2d.push(Point2D {
                    xy: [
                        parse_f64(c[0], &path, *pline, "X")?,
                        parse_f64(c[1], &path, *pline, "Y")?,
                    ],
                    point3d_id: (id >= 0).then_some(id as u64),
                });
            }
        }
        model.images.insert(image.image_id, image);
        k += 2;
    }

    let path = dir.join("points3D.txt");
    for (line, text) in data_lines(&path)?
        .into_iter()
        .filter(|(_, t)| !t.is_empty())
    {
        let f: Vec<&str> = text.split_whitespace().collect();
        need(&f, 8, &path, line, "point")?;
        if !(f.len() - 8).is_multiple_of(2) {
            return Err(Error::parse(
                &path,
                line,
                "TRACK",
                "expected pairs IMAGE_ID POINT2D_IDX",
            ));
        }
        let v = |i: usize, name: &str| parse_f64(f[i], &path, line, name);
        let track = f[8..]
            .chunks(2)
            .map(|c| {
                Ok(TrackElement {
                    image_id: parse_int(c[0], &path, line, "IMAGE_ID")?,
                    point2d_idx: parse_int(c[1], &path, line, "POINT2D_IDX")?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let p = Point3D {
            point3d_id: parse_int(f[0], &path, line, "POINT3D_ID")?,
            xyz: Point3::new(v(1, "X")?, v(2, "Y")?, v(3, "Z")?),
            rgb: [
                parse_int(f[4], &path, line, "R")?,
                parse_int(f[5], &path, line, "G")?,
                parse_int(f[6], &path, line, "B")?,
            ],
            error: v(7, "ERROR")?,
            track,
        };
        model.points3d.insert(p.point3d_id, p);
    }
    model
        .check_consistency()
        .map_err(|m| Error::invalid(dir, m))?;
    Ok(model)
}
