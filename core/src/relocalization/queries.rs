//! Lists of query photos: a folder of images, `simulate`'s `images.csv` (`t,file`, camera
//! clock; `camera.json` beside it gives `clock_offset_s`, IMU time = `t − clock_offset_s`), or
//! an hloc list (`name` per line, or `queries_with_intrinsics.txt`: `name MODEL W H PARAMS...`).

use std::io::BufRead;
use std::path::{Path, PathBuf};

use super::camera::{read_queries_with_intrinsics, QueryCamera};
use crate::io::{csv_with_header, numbered_records, parse_f64};
use crate::{Error, Result};

/// One query photo.
#[derive(Debug, Clone, PartialEq)]
pub struct QuerySpec {
    /// Name written to the results file (as listed, or relative to the folder).
    pub name: String,
    /// The file.
    pub path: PathBuf,
    /// Time on the list's clock (`images.csv` only), seconds.
    pub t: Option<f64>,
    /// Its own intrinsics (`queries_with_intrinsics.txt` only).
    pub camera: Option<QueryCamera>,
}

fn is_image(p: &Path) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
}

/// Reads a query list. `root` is the folder names are relative to (default: the list's own
/// folder; for a folder of images, the folder).
///
/// # Errors
/// An unreadable or empty source, a malformed line (naming file, line and field).
pub fn read_query_list(source: &Path, root: Option<&Path>) -> Result<Vec<QuerySpec>> {
    if source.is_dir() {
        let root = root.unwrap_or(source);
        let mut names: Vec<PathBuf> = std::fs::read_dir(source)
            .map_err(|e| Error::io(source, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_file() && is_image(p))
            .collect();
        names.sort();
        if names.is_empty() {
            return Err(Error::invalid(source, "no .png/.jpg images in the folder"));
        }
        return Ok(names
            .into_iter()
            .map(|p| QuerySpec {
                name: p
                    .strip_prefix(root)
                    .unwrap_or(&p)
                    .to_string_lossy()
                    .into_owned(),
                path: p,
                t: None,
                camera: None,
            })
            .collect());
    }
    let base = root
        .map(Path::to_path_buf)
        .or_else(|| source.parent().map(Path::to_path_buf))
        .unwrap_or_default();
    let csv = source
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"));
    let out = if csv {
        let mut rdr = csv_with_header(source, &["t", "file"])?;
        let mut out = Vec::new();
        for (line, rec) in numbered_records(&mut rdr, source)? {
            let rec = rec.map_err(|e| Error::parse(source, line, "row", e.to_string()))?;
            if rec.len() != 2 {
                return Err(Error::parse(
                    source,
                    line,
                    "row",
                    format!("{} fields, expected 2", rec.len()),
                ));
            }
            let t = parse_f64(rec[0].trim(), source, line, "t")?;
            let name = rec[1].trim().to_string();
            if name.is_empty() {
                return Err(Error::parse(source, line, "file", "empty"));
            }
            out.push(QuerySpec {
                path: base.join(&name),
                name,
                t: Some(t),
                camera: None,
            });
        }
        out
    } else {
        // One name per line, or hloc's queries_with_intrinsics.
        let reader = crate::io::open_text(source)?;
        let mut with_intrinsics = false;
        let mut names = Vec::new();
        for line in reader.lines() {
            let line = line.map_err(|e| Error::io(source, e))?;
            let text = line.trim();
            if text.is_empty() || text.starts_with('#') {
                continue;
            }
            with_intrinsics |= text.split_whitespace().count() > 1;
            names.push(text.to_string());
        }
        if with_intrinsics {
            read_queries_with_intrinsics(source)?
                .into_iter()
                .map(|(name, cam)| QuerySpec {
                    path: base.join(&name),
                    name,
                    t: None,
                    camera: Some(cam),
                })
                .collect()
        } else {
            names
                .into_iter()
                .map(|name| QuerySpec {
                    path: base.join(&name),
                    name,
                    t: None,
                    camera: None,
                })
                .collect()
        }
    };
    if out.is_empty() {
        return Err(Error::invalid(source, "no queries listed"));
    }
    Ok(out)
}

/// `clock_offset_s` of a `camera.json` (`simulate`'s `query/camera.json`).
///
/// # Errors
/// An unreadable file, bad JSON, a missing or non-finite `clock_offset_s`.
pub fn read_clock_offset(path: &Path) -> Result<f64> {
    let text = crate::io::read_text(path)?;
    let v: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| Error::invalid(path, format!("not JSON: {e}")))?;
    v.get("clock_offset_s")
        .and_then(serde_json::Value::as_f64)
        .filter(|x| x.is_finite())
        .ok_or_else(|| Error::invalid(path, "field `clock_offset_s` missing or not a number"))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn three_kinds_of_list() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        std::fs::create_dir(d.join("images")).unwrap();
        for n in ["b.png", "a.jpg", "notes.txt"] {
            std::fs::write(d.join("images").join(n), b"x").unwrap();
        }
        let q = read_query_list(&d.join("images"), None).unwrap();
        let names: Vec<&str> = q.iter().map(|q| q.name.as_str()).collect();
        assert_eq!(names, ["a.jpg", "b.png"]);

        std::fs::write(
            d.join("images.csv"),
            "t,file\n1.5,images/a.jpg\n2.0,images/b.png\n",
        )
        .unwrap();
        let q = read_query_list(&d.join("images.csv"), None).unwrap();
        assert_eq!(q[1].t, Some(2.0));
        assert_eq!(q[1].path, d.join("images/b.png"));
        std::fs::write(d.join("bad.csv"), "t,file\nx,images/a.jpg\n").unwrap();
        let msg = read_query_list(&d.join("bad.csv"), None)
            .unwrap_err()
            .to_string();
        assert!(msg.contains("bad.csv:2") && msg.contains("`t`"), "{msg}");

        std::fs::write(
            d.join("q.txt"),
            "images/a.jpg PINHOLE 640 480 500 500 320 240\n",
        )
        .unwrap();
        let q = read_query_list(&d.join("q.txt"), None).unwrap();
        assert_eq!(q[0].camera.unwrap().fx, 500.0);
        std::fs::write(d.join("list.txt"), "images/a.jpg\n").unwrap();
        assert!(read_query_list(&d.join("list.txt"), None).unwrap()[0]
            .camera
            .is_none());

        std::fs::write(
            d.join("camera.json"),
            r#"{"rate_hz":3,"clock_offset_s":0.035}"#,
        )
        .unwrap();
        assert_eq!(read_clock_offset(&d.join("camera.json")).unwrap(), 0.035);
        // Saved by an editor that writes a byte-order mark.
        std::fs::write(d.join("camera.json"), "\u{feff}{\"clock_offset_s\":-0.5}").unwrap();
        assert_eq!(read_clock_offset(&d.join("camera.json")).unwrap(), -0.5);
        std::fs::write(d.join("camera.json"), r#"{"rate_hz":3}"#).unwrap();
        assert!(read_clock_offset(&d.join("camera.json")).is_err());
    }
}
