//! Line-oriented text parsing shared by the readers: exact 1-based line numbers (blank and
//! comment lines count), fields split without allocating.
//!
//! Hand-written rather than the `csv` crate: its record positions do not count comment and
//! blank lines (csv 1.4 reports the line of `1,2` in `"a,b\n\n\n1,2\n"` as 2), and error
//! messages must name the line a user sees in an editor. No supported format quotes fields.

use std::borrow::Cow;
use std::path::Path;

use crate::io::{parse_f64, UTF8_BOM};
use crate::{Error, Result};

/// The bytes of a whole file (see [`as_text`] for the decoding).
pub(super) fn read_bytes(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| Error::io(path, e))
}

/// The text of `bytes`, borrowed when it is valid UTF-8 (checked on the fast path of
/// `str::from_utf8`); otherwise invalid sequences are replaced by U+FFFD, so a field holding one
/// fails number parsing with its line, while ignored lines (e.g. GetSensorData `WIFI` names)
/// may hold any bytes.
/// A leading UTF-8 byte-order mark (as spreadsheet programs write) is skipped.
pub(super) fn as_text(bytes: &[u8]) -> Cow<'_, str> {
    let bytes = bytes.strip_prefix(UTF8_BOM).unwrap_or(bytes);
    match std::str::from_utf8(bytes) {
        Ok(text) => Cow::Borrowed(text),
        Err(_) => String::from_utf8_lossy(bytes),
    }
}

/// The lines of `text` that are neither blank nor start with `comment` (after leading
/// whitespace), with their 1-based line numbers, trimmed.
pub(super) fn data_lines(text: &str, comment: char) -> impl Iterator<Item = (usize, &str)> {
    text.lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(move |(_, l)| !l.is_empty() && !l.starts_with(comment))
}

/// Splits `line` at `delimiter` into `out` (fields trimmed) and returns the number of fields,
/// which may exceed `out.len()` (the extra fields are counted, not stored).
pub(super) fn split_fields<'a>(line: &'a str, delimiter: char, out: &mut [&'a str]) -> usize {
    let mut count = 0;
    for field in line.split(delimiter) {
        if let Some(slot) = out.get_mut(count) {
            *slot = field.trim();
        }
        count += 1;
    }
    count
}

/// Parses `fields[i]` for each `i` in `indices` as finite numbers named by `names[i]`.
pub(super) fn parse_fields<const N: usize>(
    fields: &[&str],
    indices: [usize; N],
    names: &[&str],
    path: &Path,
    line: usize,
) -> Result<[f64; N]> {
    let mut values = [0.0; N];
    for (value, i) in values.iter_mut().zip(indices) {
        let name = names.get(i).copied().unwrap_or("field");
        *value = parse_f64(fields.get(i).copied().unwrap_or(""), path, line, name)?;
    }
    Ok(values)
}

/// The wrong-column-count error.
pub(super) fn column_count_error(path: &Path, line: usize, expected: &str, found: usize) -> Error {
    Error::parse(
        path,
        line,
        "row",
        format!("expected {expected}, found {found} columns"),
    )
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;

    #[test]
    fn line_numbers_count_comments_and_blanks() {
        let lines: Vec<_> = data_lines("# c\na,b\n\n  \n 1,2 \n", '#').collect();
        assert_eq!(lines, vec![(2, "a,b"), (5, "1,2")]);
    }

    #[test]
    fn byte_order_mark_and_crlf_are_ignored() {
        let text = as_text(b"\xef\xbb\xbft,ax\r\n1,2\r\n");
        let lines: Vec<_> = data_lines(&text, '#').collect();
        assert_eq!(lines, vec![(1, "t,ax"), (2, "1,2")]);
    }

    #[test]
    fn split_counts_extra_fields() {
        let mut out = [""; 3];
        assert_eq!(split_fields("1, 2 ,3,4", ',', &mut out), 4);
        assert_eq!(out, ["1", "2", "3"]);
        assert_eq!(split_fields("1", ',', &mut out), 1);
    }

    #[test]
    fn parse_names_field() {
        let p = Path::new("f");
        let v = parse_fields(&["1", "x", "3"], [0, 2], &["a", "b", "c"], p, 7).unwrap();
        assert_eq!(v, [1.0, 3.0]);
        let e = parse_fields(&["1", "x"], [1], &["a", "b"], p, 7)
            .unwrap_err()
            .to_string();
        assert!(e.contains("f:7") && e.contains("`b`"), "{e}");
    }
}
