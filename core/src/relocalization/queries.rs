//! Lists of query photos: a folder of images, `simulate`'s `images.csv` (`t,file`, camera
//! clock; `camera.json` beside it gives `clock_offset_s`, IMU time = `t − clock_offset_s`), or
//! an hloc list (`name` per line, or `queries_with_intrinsics.txt`: `name MODEL W H PARAMS...`).

use std::path::{Path, PathBuf};

use super::camera::{read_queries_with_intrinsics, QueryCamera};
use crate::io::{csv_with_header, for_each_text_row, numbered_records, parse_f64};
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
    /// The line of the list that names it (lists only, not a folder).
    pub line: Option<usize>,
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
                line: None,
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
                line: Some(line),
            });
        }
        out
    } else {
        // One name per line, or hloc's queries_with_intrinsics.
        let mut names = Vec::new();
        let mut with_intrinsics = false;
        for_each_text_row(source, |line, fields| {
            with_intrinsics |= fields.len() > 1;
            names.push((line, fields[0].to_string()));
            Ok(())
        })?;
        if with_intrinsics {
            read_queries_with_intrinsics(source)?
                .into_iter()
                .map(|(line, name, cam)| QuerySpec {
                    path: base.join(&name),
                    name,
                    t: None,
                    camera: Some(cam),
                    line: Some(line),
                })
                .collect()
        } else {
            names
                .into_iter()
                .map(|(line, name)| QuerySpec {
                    path: base.join(&name),
                    name,
                    t: None,
                    camera: None,
                    line: Some(line),
                })
                .collect()
        }
    };
    if out.is_empty() {
        return Err(Error::invalid(source, "no queries listed"));
    }
    Ok(out)
}

/// Checks that every photo of `list` (read from `source`) is a file, so that a batch stops
/// before any work rather than at the first missing photo.
///
/// # Errors
/// The first missing photo: [`Error::Parse`] naming the list's line, or [`Error::Invalid`]
/// naming the photo for a folder; the message counts the others missing.
pub fn check_photos_exist(list: &[QuerySpec], source: &Path) -> Result<()> {
    let mut missing = list.iter().filter(|q| !q.path.is_file());
    let Some(first) = missing.next() else {
        return Ok(());
    };
    let others = match missing.count() {
        0 => String::new(),
        1 => "; 1 other listed photo is missing too".to_string(),
        n => format!("; {n} other listed photos are missing too"),
    };
    let message = format!(
        "`{}` is not a file ({}){others}",
        first.name,
        first.path.display()
    );
    Err(match first.line {
        Some(line) => Error::parse(source, line, "file", message),
        None => Error::invalid(&first.path, message),
    })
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

    #[test]
    fn a_missing_photo_is_named_by_the_line_that_lists_it() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        std::fs::create_dir(d.join("images")).unwrap();
        std::fs::write(d.join("images/a.png"), b"x").unwrap();
        std::fs::write(
            d.join("images.csv"),
            "t,file\n1.0,images/a.png\n2.0,images/gone.png\n3.0,images/a.png\n4.0,images/b.png\n",
        )
        .unwrap();
        let csv = d.join("images.csv");
        let list = read_query_list(&csv, None).unwrap();
        assert_eq!(list[1].line, Some(3));
        let msg = check_photos_exist(&list, &csv).unwrap_err().to_string();
        assert!(
            msg.contains("images.csv:3")
                && msg.contains("`images/gone.png`")
                && msg.contains("1 other listed photo is missing"),
            "{msg}"
        );
        // Lines count the comments and blank lines of a plain list.
        let txt = d.join("list.txt");
        std::fs::write(&txt, "# queries\n\nimages/a.png\nimages/b.png\n").unwrap();
        let list = read_query_list(&txt, None).unwrap();
        let msg = check_photos_exist(&list, &txt).unwrap_err().to_string();
        assert!(
            msg.contains("list.txt:4") && !msg.contains("other"),
            "{msg}"
        );
        std::fs::write(d.join("images/b.png"), b"x").unwrap();
        check_photos_exist(&read_query_list(&txt, None).unwrap(), &txt).unwrap();
        check_photos_exist(&read_query_list(&csv, None).unwrap()[..1], &csv).unwrap();
    }
}
