//! AprilTags of the synthetic worlds: tag36h11 bitmaps taken from the AprilTag C library
//! itself (`apriltag_to_image`, bundled with `apriltag-sys`), the surveyed tag placements and
//! the `world/tags.csv` file.
//!
//! Geometry: a tag of size `s` (the AprilTag library's "tag size": the edge of the black
//! square, 8 of the 10 modules of a tag36h11 bitmap) hangs on a vertical wall, upright. Its
//! bitmap including the 1-module white border is `s * 10 / 8` wide. Corners are listed in the
//! detector's order (`apriltag_detection_t::p`): for an upright tag seen from the front,
//! bottom-left, bottom-right, top-right, top-left.
//!
//! `tags.csv` columns: `id,size,cx,cy,cz,nx,ny,nz,x0,y0,z0,x1,y1,z1,x2,y2,z2,x3,y3,z3`: the
//! centre, the unit normal pointing out of the wall (towards the viewer), and the four corners
//! in detector order, world frame, metres.

use std::io::Write;
use std::path::Path;

use nalgebra::{Point3, Vector3};

use reloc_pdr_core::{Error, Result};

use super::texture::{Mapping, Texture};

/// Modules across a tag36h11 bitmap including its white border.
pub const TAG36H11_TOTAL_MODULES: f64 = 10.0;
/// Modules across the black square of a tag36h11 (what "tag size" measures).
pub const TAG36H11_BORDER_MODULES: f64 = 8.0;

/// The tag36h11 bitmap (the detector crate's, so the rendered tags are the ones it reads).
pub use reloc_pdr_maps::tags::tag36h11_bitmap;

/// The bitmap of tag `id` as a stretched, nearest-sampled texture (printed black and white
/// paper: albedo 0.05 and 0.9).
pub fn tag_texture(id: u32) -> Result<Texture> {
    const BLACK: u8 = 13;
    const WHITE: u8 = 230;
    let (n, pixels) = tag36h11_bitmap(id)
        .ok_or_else(|| Error::Config(format!("tag id {id} is outside tag36h11")))?;
    Ok(Texture {
        width: n,
        height: n,
        texels: pixels
            .iter()
            .map(|&p| {
                let v = if p > 127 { WHITE } else { BLACK };
                [v, v, v, 0]
            })
            .collect(),
        mapping: Mapping::Stretch { nearest: true },
        detail: 0.0,
        detail_seed: 0,
    })
}

/// A tag placed in the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlacedTag {
    /// tag36h11 id.
    pub id: u32,
    /// Edge of the black square, metres.
    pub size_m: f64,
    /// Centre, world frame.
    pub center: Point3<f64>,
    /// Unit normal out of the wall.
    pub normal: Vector3<f64>,
    /// Unit vector along the tag's rows (to the viewer's right), horizontal.
    pub right: Vector3<f64>,
}

impl PlacedTag {
    /// An upright tag on a vertical wall with outward normal `normal`.
    pub fn upright(id: u32, size_m: f64, center: Point3<f64>, normal: Vector3<f64>) -> Self {
        let n = Vector3::new(normal.x, normal.y, 0.0).normalize();
        // Viewer faces -n; their right is (-n) x z.
        let right = (-n).cross(&Vector3::z());
        Self {
            id,
            size_m,
            center,
            normal: n,
            right,
        }
    }

    /// The four black-square corners in detector order (see module docs).
    pub fn corners(&self) -> [Point3<f64>; 4] {
        let (r, u) = (
            self.right * self.size_m / 2.0,
            Vector3::z() * self.size_m / 2.0,
        );
        let c = self.center;
        [c - r - u, c + r - u, c + r + u, c - r + u]
    }

    /// Lower-left corner and edges of the full bitmap (with white border) for rendering.
    pub fn bitmap_quad(&self) -> (Point3<f64>, Vector3<f64>, Vector3<f64>) {
        let full = self.size_m * TAG36H11_TOTAL_MODULES / TAG36H11_BORDER_MODULES;
        let (r, u) = (self.right * full, Vector3::z() * full);
        (self.center - r / 2.0 - u / 2.0, r, u)
    }
}

/// Header of `world/tags.csv`.
pub const TAGS_CSV_HEADER: &str = "id,size,cx,cy,cz,nx,ny,nz,x0,y0,z0,x1,y1,z1,x2,y2,z2,x3,y3,z3";

/// Writes `world/tags.csv` (atomically).
pub fn write_tags_csv(path: &Path, tags: &[PlacedTag]) -> Result<()> {
    reloc_pdr_core::io::write_atomic(path, |w| {
        let io = |e| Error::io(path, e);
        writeln!(w, "{TAGS_CSV_HEADER}").map_err(io)?;
        for t in tags {
            write!(
                w,
                "{},{},{:.6},{:.6},{:.6},{:.6},{:.6},{:.6}",
                t.id,
                t.size_m,
                t.center.x,
                t.center.y,
                t.center.z,
                t.normal.x,
                t.normal.y,
                t.normal.z
            )
            .map_err(io)?;
            for c in t.corners() {
                write!(w, ",{:.6},{:.6},{:.6}", c.x, c.y, c.z).map_err(io)?;
            }
            writeln!(w).map_err(io)?;
        }
        Ok(())
    })
}

/// Reads `world/tags.csv` back (centre, normal and size; corners are recomputed and checked).
pub fn read_tags_csv(path: &Path) -> Result<Vec<PlacedTag>> {
    let text = reloc_pdr_core::io::read_text(path)?;
    let mut lines = text.lines();
    if lines.next().map(str::trim) != Some(TAGS_CSV_HEADER) {
        return Err(Error::parse(
            path,
            1,
            "header",
            format!("expected `{TAGS_CSV_HEADER}`"),
        ));
    }
    let names: Vec<&str> = TAGS_CSV_HEADER.split(',').collect();
    let mut tags = Vec::new();
    for (i, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let line_no = i + 2;
        let fields: Vec<&str> = line.split(',').collect();
        if fields.len() != names.len() {
            return Err(Error::parse(
                path,
                line_no,
                "row",
                format!("expected {} fields, found {}", names.len(), fields.len()),
            ));
        }
        let id: u32 = fields[0]
            .trim()
            .parse()
            .map_err(|_| Error::parse(path, line_no, "id", "not an unsigned integer"))?;
        let mut v = [0.0; 19];
        for (k, value) in v.iter_mut().enumerate() {
            *value = reloc_pdr_core::io::parse_f64(fields[k + 1], path, line_no, names[k + 1])?;
        }
        let tag = PlacedTag::upright(
            id,
            v[0],
            Point3::new(v[1], v[2], v[3]),
            Vector3::new(v[4], v[5], v[6]),
        );
        for (k, c) in tag.corners().iter().enumerate() {
            let f = Point3::new(v[7 + 3 * k], v[8 + 3 * k], v[9 + 3 * k]);
            if (c - f).norm() > 1e-4 {
                return Err(Error::parse(
                    path,
                    line_no,
                    names[8 + 3 * k],
                    "corner inconsistent with centre/normal",
                ));
            }
        }
        tags.push(tag);
    }
    Ok(tags)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corners_are_in_detector_order_and_round_trip() {
        let t = PlacedTag::upright(
            3,
            0.16,
            Point3::new(1.0, 2.0, 1.5),
            Vector3::new(-1.0, 0.0, 0.0),
        );
        let c = t.corners();
        // Facing +x (normal -x), right is -y... viewer faces +x, right = (0,-1,0).
        assert!((c[1] - c[0] - Vector3::new(0.0, -0.16, 0.0)).norm() < 1e-12);
        assert!((c[2] - c[1] - Vector3::new(0.0, 0.0, 0.16)).norm() < 1e-12);
        let dir = tempfile::tempdir().expect("tmp");
        let p = dir.path().join("tags.csv");
        write_tags_csv(&p, &[t]).expect("write");
        let back = read_tags_csv(&p).expect("read");
        assert_eq!(back.len(), 1);
        assert!((back[0].center - t.center).norm() < 1e-6);
    }
}
