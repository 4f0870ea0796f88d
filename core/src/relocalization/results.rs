//! hloc's localization results file: one `name qw qx qy qz tx ty tz` line per localized image,
//! `cam_from_world` as COLMAP writes image poses (space separated, `#` comments allowed).

use std::io::Write;
use std::path::Path;

use nalgebra::{Isometry3, Quaternion, Translation3};

use crate::io::{for_each_text_row, parse_numeric_row, unit_quaternion_field, write_atomic};
use crate::{Error, Result};

/// One line of a results file.
#[derive(Debug, Clone, PartialEq)]
pub struct LocalizedImage {
    /// Image name.
    pub name: String,
    /// Map-frame points into the camera frame.
    pub cam_from_world: Isometry3<f64>,
}

/// Writes a results file atomically.
///
/// # Errors
/// I/O errors naming `path`.
pub fn write_results(path: &Path, images: &[LocalizedImage]) -> Result<()> {
    write_atomic(path, |w| {
        for im in images {
            let q = im.cam_from_world.rotation.quaternion();
            let t = im.cam_from_world.translation.vector;
            writeln!(
                w,
                "{} {} {} {} {} {} {} {}",
                im.name, q.w, q.i, q.j, q.k, t.x, t.y, t.z
            )
            .map_err(|e| Error::io(path, e))?;
        }
        Ok(())
    })
}

/// Reads a results file.
///
/// # Errors
/// [`Error::Parse`] naming line and field (a quaternion off unit norm by more than 1e-3 too).
pub fn read_results(path: &Path) -> Result<Vec<LocalizedImage>> {
    const FIELDS: [&str; 7] = ["qw", "qx", "qy", "qz", "tx", "ty", "tz"];
    const LAYOUT: &str = "name qw qx qy qz tx ty tz";
    let mut out = Vec::new();
    for_each_text_row(path, |line, parts| {
        let Some((name, numbers)) = parts.split_first() else {
            return Ok(());
        };
        if numbers.len() != FIELDS.len() {
            return Err(Error::parse(
                path,
                line,
                "row",
                format!("{} fields, expected 8 ({LAYOUT})", parts.len()),
            ));
        }
        let v = parse_numeric_row(numbers, &FIELDS, LAYOUT, path, line)?;
        let rotation =
            unit_quaternion_field(Quaternion::new(v[0], v[1], v[2], v[3]), 1e-3, path, line)?;
        out.push(LocalizedImage {
            name: (*name).to_string(),
            cam_from_world: Isometry3::from_parts(Translation3::new(v[4], v[5], v[6]), rotation),
        });
        Ok(())
    })?;
    Ok(out)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    #[test]
    fn round_trip_and_errors() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("poses.txt");
        let ims = vec![LocalizedImage {
            name: "images/00001.png".into(),
            cam_from_world: Isometry3::from_parts(
                Translation3::new(1.0, -2.0, 0.5),
                UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
            ),
        }];
        write_results(&p, &ims).unwrap();
        let back = read_results(&p).unwrap();
        assert_eq!(back[0].name, ims[0].name);
        assert!(
            (back[0].cam_from_world.translation.vector - ims[0].cam_from_world.translation.vector)
                .norm()
                < 1e-12
        );
        std::fs::write(&p, "a.png 1 0 0 0 1 2\n").unwrap();
        let msg = read_results(&p).unwrap_err().to_string();
        assert!(msg.contains("poses.txt:1"), "{msg}");
        std::fs::write(&p, "a.png 1 0 0 0 1 2 x\n").unwrap();
        let msg = read_results(&p).unwrap_err().to_string();
        assert!(msg.contains("tz"), "{msg}");
        std::fs::write(&p, "a.png 2 0 0 0 1 2 3\n").unwrap();
        assert!(read_results(&p).is_err());
    }
}
