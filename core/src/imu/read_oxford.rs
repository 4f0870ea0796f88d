//! The Oxford Step Counter dataset CSVs (Samsung S6, ~100 Hz): header-less comma rows with an
//! integer nanosecond timestamp (device boot clock) first, accelerometer only (m/s² including
//! gravity; no gyroscope, so heading is unavailable). Two layouts, told apart by the column
//! count of the first row:
//! - 7 columns, the user walks: `timestamp_ns,accx,accy,accz,steps_app,steps_groundtruth,steps_hw`
//!   (cumulative step counts, not read here);
//! - 5 columns, the `optimisation/*/accelerometer.csv` files: `ts_ns,accuracy,x,y,z`.
//!
//! Times become seconds since the first row (integer arithmetic, so no precision is lost). A row
//! whose timestamp equals the previous one is dropped (counted in a warning); one going
//! backwards is an error.

use std::path::Path;

use super::raw::{RawImu, StreamBuilder, TimePolicy};
use super::text::{as_text, column_count_error, data_lines, read_bytes, split_fields};
use crate::io::parse_f64;
use crate::{Error, Result};

/// Seconds per nanosecond.
const SECONDS_PER_NS: f64 = 1e-9;
/// Lines starting with this are comments.
const COMMENT: char = '#';
/// Rough bytes per row, to size buffers.
const BYTES_PER_ROW: usize = 50;
/// Columns of the widest layout.
const MAX_COLUMNS: usize = 7;

/// A column layout: names (every column after the timestamp must be numeric), and the
/// columns of the accelerometer x, y, z.
struct Layout {
    columns: &'static [&'static str],
    acc: [usize; 3],
}

/// Columns of an Oxford user-walk CSV (header-less; the step columns are cumulative counts).
pub const OXFORD_WALK_COLUMNS: [&str; 7] = [
    "timestamp_ns",
    "accx",
    "accy",
    "accz",
    "steps_app",
    "steps_groundtruth",
    "steps_hw",
];

/// The user-walk layout (7 columns).
const WALK: Layout = Layout {
    columns: &OXFORD_WALK_COLUMNS,
    acc: [1, 2, 3],
};
/// The optimisation-folder layout (5 columns).
const OPTIMISATION: Layout = Layout {
    columns: &["ts_ns", "accuracy", "x", "y", "z"],
    acc: [2, 3, 4],
};

/// Reads an Oxford step-counter accelerometer CSV.
pub(super) fn read(path: &Path) -> Result<RawImu> {
    let bytes = read_bytes(path)?;
    let text = as_text(&bytes);
    let mut fields = [""; MAX_COLUMNS];
    let mut lines = data_lines(&text, COMMENT).peekable();
    let Some(&(number, first_line)) = lines.peek() else {
        return Err(Error::invalid(path, "empty file: no samples"));
    };
    let count = split_fields(first_line, ',', &mut fields);
    let layout = [&WALK, &OPTIMISATION]
        .into_iter()
        .find(|l| l.columns.len() == count)
        .ok_or_else(|| {
            let expected = format!(
                "{} columns ({}) or {} ({})",
                WALK.columns.len(),
                WALK.columns.join(","),
                OPTIMISATION.columns.len(),
                OPTIMISATION.columns.join(",")
            );
            column_count_error(path, number, &expected, count)
        })?;
    let time_field = layout.columns[0];
    let first_ns = parse_ns(fields[0], path, number, time_field)?;
    let mut stream = StreamBuilder::new(
        path,
        time_field,
        TimePolicy::DropDuplicates,
        bytes.len() / BYTES_PER_ROW,
    );
    let mut values = [0.0; MAX_COLUMNS];
    for (number, line) in lines {
        let count = split_fields(line, ',', &mut fields);
        if count != layout.columns.len() {
            let expected = format!(
                "{} columns ({}) like the first row",
                layout.columns.len(),
                layout.columns.join(",")
            );
            return Err(column_count_error(path, number, &expected, count));
        }
        let ns = parse_ns(fields[0], path, number, time_field)?;
        for (i, (text, name)) in fields.iter().zip(layout.columns).enumerate().skip(1) {
            values[i] = parse_f64(text, path, number, name)?;
        }
        let t = (i128::from(ns) - i128::from(first_ns)) as f64 * SECONDS_PER_NS;
        stream.push(number, t, layout.acc.map(|i| values[i]))?;
    }
    Ok(RawImu {
        source: path.to_path_buf(),
        acc: stream.finish("samples")?,
        gyro: None,
    })
}

/// Parses an integer nanosecond timestamp.
fn parse_ns(text: &str, path: &Path, line: usize, field: &str) -> Result<i64> {
    text.parse().map_err(|_| {
        Error::parse(
            path,
            line,
            field,
            format!("`{text}` is not an integer nanosecond timestamp"),
        )
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;

    fn write(body: &str) -> (tempfile::TempDir, std::path::PathBuf) {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("walk.csv");
        std::fs::write(&p, body).unwrap();
        (d, p)
    }

    #[test]
    fn both_layouts_relative_seconds() {
        let (_d, p) = write("1000000000,1,2,3,0,0,0\n1010000000,4,5,6,0,1,0\n");
        let raw = read(&p).unwrap();
        assert_eq!(raw.acc[0].t, 0.0);
        assert!((raw.acc[1].t - 0.01).abs() < 1e-12);
        assert_eq!(raw.acc[1].v, [4.0, 5.0, 6.0]);
        assert!(raw.gyro.is_none());
        let (_d, p) = write("5000,3,1,2,3\n10005000,3,4,5,6\n10005000,3,7,8,9\n");
        let raw = read(&p).unwrap();
        assert_eq!(raw.acc.len(), 2, "duplicate timestamp dropped");
        assert_eq!(raw.acc[1].v, [4.0, 5.0, 6.0]);
    }

    #[test]
    fn errors_name_file_line_field() {
        let (_d, p) = write("1000000000,1,2,3,0,0,0\n1010000000,4,x,6,0,1,0\n");
        let e = read(&p).unwrap_err().to_string();
        assert!(e.contains("walk.csv:2") && e.contains("accy"), "{e}");
        let (_d, p) = write("1000000000,1,2,3,0,0,0\n1010000000,4,5,6,0,1\n");
        let e = read(&p).unwrap_err().to_string();
        assert!(
            e.contains("walk.csv:2") && e.contains("row") && e.contains("found 6"),
            "{e}"
        );
        let (_d, p) = write("1000000000,3,1,2,3\n1.5e9,3,4,5,6\n");
        let e = read(&p).unwrap_err().to_string();
        assert!(e.contains("walk.csv:2") && e.contains("ts_ns"), "{e}");
        let (_d, p) = write("1000000000,3,1,2,3\n900000000,3,4,5,6\n");
        let e = read(&p).unwrap_err().to_string();
        assert!(e.contains("walk.csv:2") && e.contains("ts_ns"), "{e}");
        let (_d, p) = write("1000000000,3,1,NaN,3\n");
        let e = read(&p).unwrap_err().to_string();
        assert!(e.contains("walk.csv:1") && e.contains("`y`"), "{e}");
        let (_d, p) = write("1,2,3\n");
        assert!(read(&p).unwrap_err().to_string().contains("found 3"));
        let (_d, p) = write("");
        assert!(matches!(read(&p), Err(Error::Invalid { .. })));
        let (_d, p) = write("1000000000,3,1,2,3\n");
        assert!(matches!(read(&p), Err(Error::Invalid { .. })));
    }
}
