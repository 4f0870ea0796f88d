//! Surveyed tag positions (`--tags FILE`): the `world/tags.csv` format that `simulate` writes
//! (see docs/FORMATS.md). One header line
//! `id,size,cx,cy,cz,nx,ny,nz,x0,y0,z0,x1,y1,z1,x2,y2,z2,x3,y3,z3`, then one row per tag: id,
//! black-square edge in metres, centre, unit outward normal, the 4 corners in detector order,
//! world frame, metres. Blank lines are ignored. Only the id, size and corners are used for
//! the fit; centre and normal are checked against the corners.

use std::path::Path;

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

use reloc_pdr_core::io::parse_f64;
use reloc_pdr_core::{Error, Result};

/// The header of a tag reference file.
pub const TAG_REFERENCE_HEADER: &str =
    "id,size,cx,cy,cz,nx,ny,nz,x0,y0,z0,x1,y1,z1,x2,y2,z2,x3,y3,z3";

/// One surveyed tag.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ReferenceTag {
    /// Tag id.
    pub id: u32,
    /// Black-square edge, metres.
    pub size_m: f64,
    /// Centre, world frame.
    pub center: [f64; 3],
    /// Unit outward normal, world frame.
    pub normal: [f64; 3],
    /// Corners in detector order, world frame.
    pub corners: [[f64; 3]; 4],
}

impl ReferenceTag {
    /// Corner `k` as a point.
    pub fn corner(&self, k: usize) -> Point3<f64> {
        Point3::from(self.corners[k])
    }
}

/// Relative tolerance on edge lengths against `size` and of the centre against the corners.
const GEOMETRY_TOLERANCE: f64 = 0.01;

/// Reads a tag reference file.
///
/// # Errors
/// [`Error::Parse`] with file, line and field for a bad header, a wrong field count, a value
/// that is not a number, a non-positive size, a normal that is not unit, corners that do not
/// form a square of `size` around `center`, or a repeated id; [`Error::Invalid`] for a file
/// without tags.
pub fn read_tag_reference(path: &Path) -> Result<Vec<ReferenceTag>> {
    let text = reloc_pdr_core::io::read_text(path)?;
    let mut lines = text.lines();
    let header = lines.next().map(str::trim).unwrap_or("");
    if header != TAG_REFERENCE_HEADER {
        return Err(Error::parse(
            path,
            1,
            "header",
            format!("expected `{TAG_REFERENCE_HEADER}`, found `{header}`"),
        ));
    }
    let names: Vec<&str> = TAG_REFERENCE_HEADER.split(',').collect();
    let mut tags: Vec<ReferenceTag> = Vec::new();
    for (i, line) in lines.enumerate() {
        let line_no = i + 2;
        if line.trim().is_empty() {
            continue;
        }
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != names.len() {
            return Err(Error::parse(
                path,
                line_no,
                "row",
                format!("expected {} fields, found {}", names.len(), fields.len()),
            ));
        }
        let id: u32 = fields[0].trim().parse().map_err(|_| {
            Error::parse(
                path,
                line_no,
                "id",
                format!("`{}` is not an unsigned integer", fields[0].trim()),
            )
        })?;
        if tags.iter().any(|t| t.id == id) {
            return Err(Error::parse(
                path,
                line_no,
                "id",
                format!("tag {id} listed twice"),
            ));
        }
        let mut v = [0.0; 19];
        for (k, value) in v.iter_mut().enumerate() {
            *value = parse_f64(fields[k + 1], path, line_no, names[k + 1])?;
        }
        let size = v[0];
        if size.is_nan() || size <= 0.0 {
            return Err(Error::parse(
                path,
                line_no,
                "size",
                format!("must be positive, got {size}"),
            ));
        }
        let normal = Vector3::new(v[4], v[5], v[6]);
        if (normal.norm() - 1.0).abs() > GEOMETRY_TOLERANCE {
            return Err(Error::parse(
                path,
                line_no,
                "nx",
                format!("normal is not a unit vector (norm {:.4})", normal.norm()),
            ));
        }
        let corners: [[f64; 3]; 4] =
            [0, 1, 2, 3].map(|k| [v[7 + 3 * k], v[8 + 3 * k], v[9 + 3 * k]]);
        let pts = corners.map(Point3::from);
        for k in 0..4 {
            let edge = (pts[(k + 1) % 4] - pts[k]).norm();
            if (edge - size).abs() > GEOMETRY_TOLERANCE * size {
                return Err(Error::parse(
                    path,
                    line_no,
                    names[8 + 3 * ((k + 1) % 4)],
                    format!(
                        "edge {k}-{} is {edge:.4} m, size says {size} m",
                        (k + 1) % 4
                    ),
                ));
            }
        }
        let mean = pts.iter().fold(Vector3::zeros(), |a, p| a + p.coords) / 4.0;
        let center = Vector3::new(v[1], v[2], v[3]);
        if (mean - center).norm() > GEOMETRY_TOLERANCE * size {
            return Err(Error::parse(
                path,
                line_no,
                "cx",
                "centre is not the mean of the corners",
            ));
        }
        tags.push(ReferenceTag {
            id,
            size_m: size,
            center: [v[1], v[2], v[3]],
            normal: [normal.x, normal.y, normal.z],
            corners,
        });
    }
    if tags.is_empty() {
        return Err(Error::invalid(path, "no tags listed"));
    }
    Ok(tags)
}

#[cfg(test)]
mod tests {
    use super::*;

    const ROW: &str = "3,0.16,1.000000,2.000000,1.500000,-1.000000,0.000000,0.000000,\
1.000000,2.080000,1.420000,1.000000,1.920000,1.420000,1.000000,1.920000,1.580000,\
1.000000,2.080000,1.580000";

    fn write(text: &str) -> (tempfile::TempDir, std::path::PathBuf) {
        let dir = tempfile::tempdir().expect("tmp");
        let p = dir.path().join("tags.csv");
        std::fs::write(&p, text).expect("write");
        (dir, p)
    }

    #[test]
    fn reads_a_valid_file() {
        let (_d, p) = write(&format!("{TAG_REFERENCE_HEADER}\n{ROW}\n\n"));
        let tags = read_tag_reference(&p).expect("read");
        assert_eq!(tags.len(), 1);
        assert_eq!(tags[0].id, 3);
        assert!((tags[0].corner(2).z - 1.58).abs() < 1e-12);
    }

    #[test]
    fn a_file_saved_with_a_byte_order_mark_reads() {
        // As a spreadsheet program writes "CSV UTF-8": the mark before the header.
        let (_d, p) = write(&format!("\u{feff}{TAG_REFERENCE_HEADER}\n{ROW}\n"));
        let tags = read_tag_reference(&p).expect("read");
        assert_eq!(tags.len(), 1);
    }

    fn err(text: &str) -> String {
        let (_d, p) = write(text);
        read_tag_reference(&p).expect_err("bad").to_string()
    }

    #[test]
    fn bad_rows_name_file_line_and_field() {
        let e = err("id,size\n");
        assert!(e.contains("tags.csv:1") && e.contains("header"), "{e}");
        let e = err(&format!("{TAG_REFERENCE_HEADER}\n{ROW}\n3,0.16,1\n"));
        assert!(
            e.contains(":3") && e.contains("row") && e.contains("found 3"),
            "{e}"
        );
        let bad = ROW.replacen("1.500000", "abc", 1);
        let e = err(&format!("{TAG_REFERENCE_HEADER}\n{bad}\n"));
        assert!(e.contains(":2") && e.contains("`cz`"), "{e}");
        let bad = ROW.replacen("0.16", "-0.16", 1);
        let e = err(&format!("{TAG_REFERENCE_HEADER}\n{bad}\n"));
        assert!(e.contains("`size`"), "{e}");
        let bad = ROW.replacen("0.16", "0.30", 1);
        let e = err(&format!("{TAG_REFERENCE_HEADER}\n{bad}\n"));
        assert!(e.contains("edge 0-1"), "{e}");
        let e = err(&format!("{TAG_REFERENCE_HEADER}\n{ROW}\n{ROW}\n"));
        assert!(e.contains(":3") && e.contains("twice"), "{e}");
        let bad = ROW.replacen("3,", "x,", 1);
        let e = err(&format!("{TAG_REFERENCE_HEADER}\n{bad}\n"));
        assert!(e.contains("`id`"), "{e}");
        let e = err(&format!("{TAG_REFERENCE_HEADER}\n"));
        assert!(e.contains("no tags"), "{e}");
    }
}
