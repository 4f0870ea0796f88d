//! File helpers shared by every writer: outputs are written to a temporary file beside the
//! target and renamed into place, so that a failure never leaves a half-written file. Each
//! temporary file is registered while it is written ([`UnfinishedFile`]), so that an interrupt
//! handler can delete them ([`remove_unfinished`]) before the process exits.

use std::collections::BTreeSet;
use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard, PoisonError};

use nalgebra::{Quaternion, UnitQuaternion};

use crate::{Error, Result};

/// Writes `path` atomically: `write` fills a buffered temporary file in the same directory,
/// which is renamed onto `path` only if `write` succeeds. On error the temporary file is
/// removed and `path` is left untouched.
///
/// # Errors
/// Any I/O error, or the error returned by `write`.
pub fn write_atomic<F>(path: &Path, write: F) -> Result<()>
where
    F: FnOnce(&mut BufWriter<File>) -> Result<()>,
{
    let tmp = temp_path(path);
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    }
    let _unfinished = UnfinishedFile::new(&tmp);
    let result = (|| {
        let file = File::create(&tmp).map_err(|e| Error::io(&tmp, e))?;
        let mut w = BufWriter::new(file);
        write(&mut w)?;
        w.flush().map_err(|e| Error::io(&tmp, e))?;
        w.get_ref().sync_all().map_err(|e| Error::io(&tmp, e))?;
        Ok(())
    })();
    match result {
        Ok(()) => std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e)),
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

/// Temporary files being written now (see [`UnfinishedFile`]).
static UNFINISHED: Mutex<BTreeSet<PathBuf>> = Mutex::new(BTreeSet::new());

fn unfinished() -> MutexGuard<'static, BTreeSet<PathBuf>> {
    UNFINISHED.lock().unwrap_or_else(PoisonError::into_inner)
}

/// A temporary file being written: [`remove_unfinished`] deletes it until this guard is
/// dropped. Create it before the file, and drop it after the file is renamed or removed.
#[derive(Debug)]
pub struct UnfinishedFile(PathBuf);

impl UnfinishedFile {
    /// Registers `path`.
    pub fn new(path: &Path) -> Self {
        unfinished().insert(path.to_path_buf());
        UnfinishedFile(path.to_path_buf())
    }
}

impl Drop for UnfinishedFile {
    fn drop(&mut self) {
        unfinished().remove(&self.0);
    }
}

/// Deletes every temporary file still being written and returns how many existed: for an
/// interrupt handler, which then exits. (The map writer's SQLite file has no journal beside it:
/// it runs with `journal_mode = OFF`.)
pub fn remove_unfinished() -> usize {
    unfinished()
        .iter()
        .filter(|path| std::fs::remove_file(path).is_ok())
        .count()
}

/// The temporary sibling used by [`write_atomic`]: `.<name>.tmp-<pid>`.
fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "out".to_owned());
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// Opens `path` for reading, mapping the error to one that names the file.
///
/// # Errors
/// [`Error::Io`] when the file cannot be opened.
pub fn open(path: &Path) -> Result<File> {
    File::open(path).map_err(|e| Error::io(path, e))
}

/// The UTF-8 byte-order mark, which spreadsheet programs and some editors write at the start of
/// a text file.
pub const UTF8_BOM: &[u8] = b"\xef\xbb\xbf";

/// Opens a text file for reading line by line, past a leading UTF-8 byte-order mark (else the
/// mark would become part of the first field, which then is "not a number" in an error that
/// shows nothing wrong).
///
/// # Errors
/// [`Error::Io`] when the file cannot be opened or read.
pub fn open_text(path: &Path) -> Result<BufReader<File>> {
    let mut reader = BufReader::new(open(path)?);
    let head = reader.fill_buf().map_err(|e| Error::io(path, e))?;
    if head.starts_with(UTF8_BOM) {
        reader.consume(UTF8_BOM.len());
    }
    Ok(reader)
}

/// Reads a whole UTF-8 text file without a leading byte-order mark (see [`open_text`]).
///
/// # Errors
/// [`Error::Io`] when the file cannot be read; [`Error::Invalid`] naming the file's first byte
/// that is not UTF-8.
pub fn read_text(path: &Path) -> Result<String> {
    let mut bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let mark = if bytes.starts_with(UTF8_BOM) {
        UTF8_BOM.len()
    } else {
        0
    };
    bytes.drain(..mark);
    String::from_utf8(bytes).map_err(|e| {
        let at = mark + e.utf8_error().valid_up_to();
        Error::invalid(path, format!("byte {at}: not UTF-8 text"))
    })
}

/// Opens a CSV file whose header must be exactly `expected` (names trimmed), for readers of
/// the project's fixed-layout CSVs. Rows may have any field count: callers check it per line.
///
/// # Errors
/// [`Error::Io`] when the file cannot be opened, [`Error::Parse`] on line 1 for a header that
/// differs from `expected`.
pub fn csv_with_header(path: &Path, expected: &[&str]) -> Result<csv::Reader<File>> {
    csv_with_header_prefix(path, expected, expected.len()).map(|(r, _)| r)
}

/// The records of a CSV reader over the file `path`, each with its file line (1-based; the
/// header is line 1). The csv crate skips blank lines without counting them, so the line is
/// found from the record's byte offset in the file, past the blank lines before it.
///
/// # Errors
/// [`Error::Io`] when `path` cannot be read again.
pub fn numbered_records<'a, R: std::io::Read>(
    rdr: &'a mut csv::Reader<R>,
    path: &Path,
) -> Result<impl Iterator<Item = (usize, csv::Result<csv::StringRecord>)> + 'a> {
    // Where each line starts and where its text ends (before `\r\n`): a blank line ends
    // where it starts. The csv reader skips blank lines.
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let mut lines: Vec<(u64, u64)> = Vec::new();
    let mut start = 0;
    for text in bytes.split_inclusive(|b| *b == b'\n') {
        let content = text.iter().rposition(|b| *b != b'\n' && *b != b'\r');
        lines.push((start, start + content.map_or(0, |k| k as u64 + 1)));
        start += text.len() as u64;
    }
    drop(bytes);
    Ok(rdr.records().enumerate().map(move |(i, rec)| {
        let position = match &rec {
            Ok(r) => r.position(),
            Err(e) => e.position(),
        };
        // The position is where the reader started: possibly at the end of the previous line
        // or before the blank lines it skipped. The record is on the first line from there
        // that is not blank and has text after that position.
        let line = position.map_or(i + 2, |p| {
            let at = p.byte();
            let from = lines.partition_point(|(s, _)| *s <= at).max(1) - 1;
            from + 1
                + lines[from..]
                    .iter()
                    .take_while(|(start, end)| end == start || *end <= at)
                    .count()
        });
        (line, rec)
    }))
}

/// Like [`csv_with_header`] for a layout whose trailing columns are optional: the header must
/// be the first `n` names of `expected` for some `n >= required`; returns the reader and `n`.
///
/// # Errors
/// As [`csv_with_header`].
pub fn csv_with_header_prefix(
    path: &Path,
    expected: &[&str],
    required: usize,
) -> Result<(csv::Reader<File>, usize)> {
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(true)
        .from_reader(open(path)?);
    let header = rdr
        .headers()
        .map_err(|e| Error::parse(path, 1, "header", e.to_string()))?;
    let names: Vec<&str> = header.iter().map(str::trim).collect();
    let n = names.len();
    if n < required || n > expected.len() || names != expected[..n] {
        let optional = if required < expected.len() {
            format!(" (the last {} optional)", expected.len() - required)
        } else {
            String::new()
        };
        return Err(Error::parse(
            path,
            1,
            "header",
            format!(
                "expected `{}`{optional}, got `{}`",
                expected.join(","),
                names.join(",")
            ),
        ));
    }
    Ok((rdr, n))
}

/// Parses one numeric field, rejecting NaN and infinities, with an error naming file, line and
/// field.
///
/// # Errors
/// [`Error::Parse`] when `text` is not a finite number.
pub fn parse_f64(text: &str, path: &Path, line: usize, field: &str) -> Result<f64> {
    let v: f64 = text.trim().parse().map_err(|_| {
        Error::parse(
            path,
            line,
            field,
            format!("`{}` is not a number", text.trim()),
        )
    })?;
    if !v.is_finite() {
        return Err(Error::parse(
            path,
            line,
            field,
            format!("`{}` is not finite", text.trim()),
        ));
    }
    Ok(v)
}

/// Calls `row(line_number, fields)` for every line of a whitespace-separated text file (TUM,
/// hloc's results and query lists), skipping blank lines and `#` comments; line numbers count
/// every line of the file, so errors point at the right one.
///
/// # Errors
/// I/O errors naming `path`, or the first error `row` returns.
pub fn for_each_text_row<F>(path: &Path, mut row: F) -> Result<()>
where
    F: FnMut(usize, &[&str]) -> Result<()>,
{
    let reader = open_text(path)?;
    for (i, line) in reader.lines().enumerate() {
        let line = line.map_err(|e| Error::io(path, e))?;
        let text = line.trim();
        if text.is_empty() || text.starts_with('#') {
            continue;
        }
        let fields: Vec<&str> = text.split_whitespace().collect();
        row(i + 1, &fields)?;
    }
    Ok(())
}

/// Parses a row of exactly `N` numeric fields named `names`; `layout` spells the row for the
/// error message (e.g. `t tx ty tz qx qy qz qw`).
///
/// # Errors
/// [`Error::Parse`] naming the line, and the field that is not a finite number.
pub fn parse_numeric_row<const N: usize>(
    fields: &[&str],
    names: &[&str; N],
    layout: &str,
    path: &Path,
    line: usize,
) -> Result<[f64; N]> {
    if fields.len() != N {
        return Err(Error::parse(
            path,
            line,
            "row",
            format!("{} fields, expected {N} ({layout})", fields.len()),
        ));
    }
    let mut v = [0.0; N];
    for (k, text) in fields.iter().enumerate() {
        v[k] = parse_f64(text, path, line, names[k])?;
    }
    Ok(v)
}

/// Normalises a quaternion read from a file, refusing one whose norm is more than `tolerance`
/// away from 1 (an error names the line and the `qw` field).
///
/// # Errors
/// [`Error::Parse`] for a quaternion off unit norm.
pub fn unit_quaternion_field(
    q: Quaternion<f64>,
    tolerance: f64,
    path: &Path,
    line: usize,
) -> Result<UnitQuaternion<f64>> {
    if (q.norm() - 1.0).abs() > tolerance {
        return Err(Error::parse(
            path,
            line,
            "qw",
            format!("quaternion norm {:.6} is not 1", q.norm()),
        ));
    }
    Ok(UnitQuaternion::from_quaternion(q))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failed_write_leaves_no_file() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out.csv");
        let err = write_atomic(&target, |w| {
            w.write_all(b"partial").unwrap();
            Err(Error::Config("boom".into()))
        });
        assert!(err.is_err());
        assert!(!target.exists());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 0);
    }

    #[test]
    fn the_temporary_file_is_registered_while_it_is_written() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("out.csv");
        let tmp = temp_path(&target);
        write_atomic(&target, |w| {
            assert!(unfinished().contains(&tmp), "not registered while written");
            w.write_all(b"x").map_err(|e| Error::io("t", e))
        })
        .unwrap();
        assert!(
            !unfinished().contains(&tmp),
            "still registered after the rename"
        );
        let _ = write_atomic(&target, |_| Err(Error::Config("boom".into())));
        assert!(
            !unfinished().contains(&tmp),
            "still registered after a failure"
        );
    }

    #[test]
    fn successful_write_replaces_target() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("sub/out.csv");
        write_atomic(&target, |w| {
            w.write_all(b"x").map_err(|e| Error::io("t", e))
        })
        .unwrap();
        assert_eq!(std::fs::read(&target).unwrap(), b"x");
    }

    #[test]
    fn csv_header_must_match() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("h.csv");
        std::fs::write(&p, "a, b\n1,2\n").unwrap();
        assert!(csv_with_header(&p, &["a", "b"]).is_ok());
        let e = csv_with_header(&p, &["a", "c"]).unwrap_err().to_string();
        assert!(
            e.contains(":1:") && e.contains("expected `a,c`, got `a,b`"),
            "{e}"
        );
    }

    #[test]
    fn parse_rejects_nan_and_text() {
        let p = Path::new("f.csv");
        assert!(parse_f64("1.5", p, 1, "t").is_ok());
        let e = parse_f64("NaN", p, 3, "ax").unwrap_err().to_string();
        assert!(e.contains("f.csv:3") && e.contains("ax"), "{e}");
        assert!(parse_f64("abc", p, 2, "t").is_err());
    }

    #[test]
    fn csv_records_keep_file_line_numbers_past_blank_lines() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("a.csv");
        std::fs::write(&p, "t,x\n1,2\n\n\n3,4\r\n\r\n5,6\n").unwrap();
        let mut rdr = csv_with_header(&p, &["t", "x"]).unwrap();
        let lines: Vec<(usize, String)> = numbered_records(&mut rdr, &p)
            .unwrap()
            .map(|(l, r)| (l, r.unwrap()[0].to_string()))
            .collect();
        assert_eq!(lines, [(2, "1".into()), (5, "3".into()), (7, "5".into())]);
    }

    #[test]
    fn a_leading_byte_order_mark_is_skipped_and_nothing_else() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("bom.txt");
        for (bytes, first) in [
            (b"\xef\xbb\xbf1 2\n3 4\n".as_slice(), "1 2"),
            (b"1 2\n3 4\n".as_slice(), "1 2"),
            // A mark past the start is data.
            (b"1 2\n\xef\xbb\xbf3 4\n".as_slice(), "1 2"),
            (b"\xef\xbb\xbf".as_slice(), ""),
        ] {
            std::fs::write(&p, bytes).unwrap();
            let expected = String::from_utf8(bytes.to_vec()).unwrap();
            let expected = expected.strip_prefix('\u{feff}').unwrap_or(&expected);
            assert_eq!(read_text(&p).unwrap(), expected);
            let lines: Vec<String> = open_text(&p).unwrap().lines().map(|l| l.unwrap()).collect();
            assert_eq!(lines.first().map_or("", String::as_str), first);
            assert_eq!(lines.join("\n"), expected.trim_end());
        }
        // Bytes that are not UTF-8 are named by their offset in the file, mark included.
        std::fs::write(&p, b"\xef\xbb\xbf12\xff").unwrap();
        let e = read_text(&p).unwrap_err().to_string();
        assert!(e.contains("byte 5: not UTF-8 text"), "{e}");
        // Rows of a file saved with a mark (a TUM file from a Windows editor) read.
        std::fs::write(&p, b"\xef\xbb\xbf# t x\n1.5 2\n").unwrap();
        let mut rows = Vec::new();
        for_each_text_row(&p, |line, fields| {
            rows.push((
                line,
                parse_numeric_row(fields, &["t", "x"], "t x", &p, line)?,
            ));
            Ok(())
        })
        .unwrap();
        assert_eq!(rows, vec![(2, [1.5, 2.0])]);
    }

    #[test]
    fn text_rows_keep_file_line_numbers_past_blanks_and_comments() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("rows.txt");
        std::fs::write(&p, "# header\n\n1 2\n\n3 x\n").unwrap();
        let mut seen = Vec::new();
        let err = for_each_text_row(&p, |line, fields| {
            let v = parse_numeric_row(fields, &["a", "b"], "a b", &p, line)?;
            seen.push((line, v));
            Ok(())
        })
        .unwrap_err()
        .to_string();
        assert_eq!(seen, vec![(3, [1.0, 2.0])]);
        assert!(err.contains("rows.txt:5") && err.contains('b'), "{err}");
        let q = Quaternion::new(2.0, 0.0, 0.0, 0.0);
        assert!(unit_quaternion_field(q, 1e-3, &p, 1).is_err());
    }
}
