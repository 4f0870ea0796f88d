//! The canonical IMU CSV: header `t,ax,ay,az,gx,gy,gz`, one row per sample; `t` seconds,
//! strictly increasing; accelerometer m/s² including gravity; gyroscope rad/s; phone axes.
//! Blank lines and lines starting with `#` are ignored; spaces around fields are allowed.
//! A non-increasing `t` is an error (this is the format the tools write, so it must be clean).

use std::io::Write;
use std::path::Path;

use super::raw::{RawImu, RawSample, StreamBuilder, TimePolicy};
use super::ImuSample;
use crate::io::{parse_f64, write_atomic};
use crate::{Error, Result};

/// The header line of the canonical IMU CSV.
pub const CSV_HEADER: &str = "t,ax,ay,az,gx,gy,gz";
/// Column names of the canonical IMU CSV, in order.
const COLUMNS: [&str; 7] = ["t", "ax", "ay", "az", "gx", "gy", "gz"];
/// Rough bytes per row, to size buffers.
const BYTES_PER_ROW: u64 = 64;

/// Opens a CSV reader over `path` with the conventions shared by the comma formats.
/// Quoting is off: no supported format quotes fields, and GetSensorData `WIFI` lines may hold
/// stray quotes in network names.
pub(super) fn csv_reader(
    path: &Path,
    delimiter: u8,
    comment: u8,
) -> Result<(csv::Reader<std::fs::File>, usize)> {
    let file = crate::io::open(path)?;
    let rows = file
        .metadata()
        .map(|m| (m.len() / BYTES_PER_ROW) as usize)
        .unwrap_or(0);
    let reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .flexible(true)
        .delimiter(delimiter)
        .quoting(false)
        .comment(Some(comment))
        .trim(csv::Trim::All)
        .from_reader(file);
    Ok((reader, rows))
}

/// Reads the next record into `record`; `Ok(false)` at the end of the file.
pub(super) fn next_record(
    reader: &mut csv::Reader<std::fs::File>,
    record: &mut csv::ByteRecord,
    path: &Path,
) -> Result<bool> {
    reader.read_byte_record(record).map_err(|e| {
        let line = e.position().map_or(0, |p| p.line() as usize);
        match e.into_kind() {
            csv::ErrorKind::Io(io) => Error::io(path, io),
            other => Error::parse(path, line, "row", format!("{other:?}")),
        }
    })
}

/// The 1-based line where `record` starts.
pub(super) fn record_line(record: &csv::ByteRecord) -> usize {
    record.position().map_or(0, |p| p.line() as usize)
}

/// Parses field `index` of `record` as a finite number, naming `field` in the error.
pub(super) fn field_f64(
    record: &csv::ByteRecord,
    index: usize,
    path: &Path,
    line: usize,
    field: &str,
) -> Result<f64> {
    let bytes = record.get(index).unwrap_or_default();
    let text = std::str::from_utf8(bytes)
        .map_err(|_| Error::parse(path, line, field, "not valid UTF-8, so not a number"))?;
    parse_f64(text, path, line, field)
}

/// Reads a canonical IMU CSV into raw streams (accelerometer and gyroscope share `t`).
pub(super) fn read(path: &Path) -> Result<RawImu> {
    let (mut reader, rows) = csv_reader(path, b',', b'#')?;
    let mut record = csv::ByteRecord::new();
    if !next_record(&mut reader, &mut record, path)? {
        return Err(Error::invalid(
            path,
            format!("empty file: expected the header `{CSV_HEADER}`"),
        ));
    }
    if record.len() != COLUMNS.len() || record.iter().zip(COLUMNS).any(|(f, c)| f != c.as_bytes()) {
        let found: Vec<String> = record
            .iter()
            .map(|f| String::from_utf8_lossy(f).into_owned())
            .collect();
        return Err(Error::parse(
            path,
            record_line(&record),
            "header",
            format!("expected `{CSV_HEADER}`, found `{}`", found.join(",")),
        ));
    }
    let mut acc = StreamBuilder::new(path, "t", TimePolicy::Strict, rows);
    let mut gyro = Vec::with_capacity(rows);
    while next_record(&mut reader, &mut record, path)? {
        let line = record_line(&record);
        if record.len() != COLUMNS.len() {
            return Err(Error::parse(
                path,
                line,
                "row",
                format!(
                    "expected {} columns ({CSV_HEADER}), found {}",
                    COLUMNS.len(),
                    record.len()
                ),
            ));
        }
        let mut values = [0.0; 7];
        for (i, (value, name)) in values.iter_mut().zip(COLUMNS).enumerate() {
            *value = field_f64(&record, i, path, line, name)?;
        }
        let [t, ax, ay, az, gx, gy, gz] = values;
        acc.push(line, t, [ax, ay, az])?;
        gyro.push(RawSample { t, v: [gx, gy, gz] });
    }
    let acc = acc.finish("samples")?;
    Ok(RawImu {
        source: path.to_path_buf(),
        acc,
        gyro: Some(gyro),
    })
}

/// Writes `samples` as a canonical IMU CSV, atomically (the target is replaced only when the
/// whole file is written). Numbers are written in Rust's shortest round-trip form, so reading
/// the file back gives the same values bit for bit.
///
/// # Errors
/// [`Error::Invalid`] (nothing written) when a value is not finite or `t` does not increase
/// strictly; [`Error::Io`] on a write failure.
pub fn write_imu_csv(path: &Path, samples: &[ImuSample]) -> Result<()> {
    for (i, s) in samples.iter().enumerate() {
        let finite = s.t.is_finite() && s.acc.iter().chain(&s.gyro).all(|v| v.is_finite());
        if !finite {
            return Err(Error::invalid(
                path,
                format!("sample {i} has a non-finite value"),
            ));
        }
        if i > 0 && s.t <= samples[i - 1].t {
            return Err(Error::invalid(
                path,
                format!("sample {i}: t = {} does not increase strictly", s.t),
            ));
        }
    }
    write_atomic(path, |w| {
        let io = |e| Error::io(path, e);
        writeln!(w, "{CSV_HEADER}").map_err(io)?;
        for s in samples {
            let [ax, ay, az] = s.acc;
            let [gx, gy, gz] = s.gyro;
            writeln!(w, "{},{ax},{ay},{az},{gx},{gy},{gz}", s.t).map_err(io)?;
        }
        Ok(())
    })
}
