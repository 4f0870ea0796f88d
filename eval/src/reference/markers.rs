//! Marker reference CSV: header `t,x,y` with an optional `id` column (any order); one row per
//! marker pass: the time (seconds, estimate clock) at which the walker passed a marker at
//! `(x, y)` metres in the map frame.

use std::path::Path;

use reloc_pdr_core::io::{numbered_records, open, parse_f64};

use super::{RefPoint, Reference, ReferenceFormat};
use crate::error::{EvalError, Result};

/// Reads a marker CSV.
///
/// # Errors
/// Parse errors naming file, line and field (missing column, wrong field count, non-numeric or
/// non-finite value); `Invalid` when there are fewer than two rows or times decrease.
pub fn read_marker_csv(path: &Path) -> Result<Reference> {
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(open(path)?);
    let header = rdr
        .headers()
        .map_err(|e| EvalError::parse(path, 1, "header", e.to_string()))?
        .clone();
    let col = |name: &str| header.iter().position(|h| h == name);
    let missing = |name: &str| EvalError::parse(path, 1, name, "missing column in header `t,x,y`");
    let it = col("t").ok_or_else(|| missing("t"))?;
    let ix = col("x").ok_or_else(|| missing("x"))?;
    let iy = col("y").ok_or_else(|| missing("y"))?;
    let iid = col("id");
    let mut points: Vec<RefPoint> = Vec::new();
    for (line, rec) in numbered_records(&mut rdr, path)? {
        let rec = rec.map_err(|e| EvalError::parse(path, line, "row", e.to_string()))?;
        if rec.len() != header.len() {
            return Err(EvalError::parse(
                path,
                line,
                "row",
                format!("{} fields, header has {}", rec.len(), header.len()),
            ));
        }
        let t = parse_f64(&rec[it], path, line, "t")?;
        if let Some(prev) = points.last() {
            if t < prev.t {
                return Err(EvalError::parse(path, line, "t", "time decreases"));
            }
        }
        points.push(RefPoint {
            t,
            x: parse_f64(&rec[ix], path, line, "x")?,
            y: parse_f64(&rec[iy], path, line, "y")?,
            z: None,
            id: iid.map(|k| rec[k].to_owned()),
        });
    }
    Reference::new(
        path.to_path_buf(),
        ReferenceFormat::Markers,
        points,
        Vec::new(),
    )
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;

    #[test]
    fn reads_rows_with_optional_id() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.csv");
        std::fs::write(&p, "t,x,y,id\n0.0,1.0,2.0,A\n5.5,3.0,4.0,B\n").unwrap();
        let r = read_marker_csv(&p).unwrap();
        assert_eq!(r.points.len(), 2);
        assert_eq!(r.points[1].id.as_deref(), Some("B"));
        assert_eq!(
            (r.points[1].t, r.points[1].x, r.points[1].y),
            (5.5, 3.0, 4.0)
        );
        assert!(!r.is_loop);
    }

    #[test]
    fn malformed_rows_name_line_and_field() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.csv");
        std::fs::write(&p, "t,x,y\n0,0,0\n1,abc,0\n").unwrap();
        let e = read_marker_csv(&p).unwrap_err().to_string();
        assert!(e.contains("m.csv:3") && e.contains("`x`"), "{e}");
        std::fs::write(&p, "t,x,y\n0,0,0\n1,2\n").unwrap();
        let e = read_marker_csv(&p).unwrap_err().to_string();
        assert!(e.contains("m.csv:3") && e.contains("2 fields"), "{e}");
        std::fs::write(&p, "t,x,y\n0,0,0\n\n\n1,abc,0\n").unwrap();
        let e = read_marker_csv(&p).unwrap_err().to_string();
        assert!(e.contains("m.csv:5") && e.contains("`x`"), "{e}");
        std::fs::write(&p, "t,x\n0,0\n").unwrap();
        let e = read_marker_csv(&p).unwrap_err().to_string();
        assert!(e.contains("m.csv:1") && e.contains("`y`"), "{e}");
    }
}
