//! The canonical IMU CSV: header `t,ax,ay,az,gx,gy,gz`, one row per sample; `t` seconds,
//! strictly increasing; accelerometer m/s² including gravity; gyroscope rad/s; phone axes.
//! Blank lines and lines starting with `#` are ignored; spaces around fields are allowed.
//! A non-increasing `t` is an error (this is the format the tools write, so it must be clean).

use std::io::Write;
use std::path::Path;

use super::raw::{RawImu, RawSample, StreamBuilder, TimePolicy};
use super::text::{
    as_text, column_count_error, data_lines, parse_fields, read_bytes, split_fields,
};
use super::ImuSample;
use crate::io::write_atomic;
use crate::{Error, Result};

/// The header line of the canonical IMU CSV.
pub const CSV_HEADER: &str = "t,ax,ay,az,gx,gy,gz";
/// Column names of the canonical IMU CSV, in order.
const COLUMNS: [&str; 7] = ["t", "ax", "ay", "az", "gx", "gy", "gz"];
/// Rough bytes per row, to size buffers.
const BYTES_PER_ROW: usize = 64;
/// Lines starting with this are comments.
const COMMENT: char = '#';

/// Reads a canonical IMU CSV into raw streams (accelerometer and gyroscope share `t`).
pub(super) fn read(path: &Path) -> Result<RawImu> {
    let bytes = read_bytes(path)?;
    let text = as_text(&bytes);
    let rows = bytes.len() / BYTES_PER_ROW;
    let mut lines = data_lines(&text, COMMENT);
    let Some((number, header)) = lines.next() else {
        return Err(Error::invalid(
            path,
            format!("empty file: expected the header `{CSV_HEADER}`"),
        ));
    };
    let mut fields = [""; 7];
    let count = split_fields(header, ',', &mut fields);
    if count != COLUMNS.len() || fields != COLUMNS {
        return Err(Error::parse(
            path,
            number,
            "header",
            format!("expected `{CSV_HEADER}`, found `{header}`"),
        ));
    }
    let mut acc = StreamBuilder::new(path, "t", TimePolicy::Strict, rows);
    let mut gyro = Vec::with_capacity(rows);
    for (number, line) in lines {
        let count = split_fields(line, ',', &mut fields);
        if count != COLUMNS.len() {
            return Err(column_count_error(
                path,
                number,
                &format!("{} columns ({CSV_HEADER})", COLUMNS.len()),
                count,
            ));
        }
        let [t, ax, ay, az, gx, gy, gz] =
            parse_fields(&fields, [0, 1, 2, 3, 4, 5, 6], &COLUMNS, path, number)?;
        acc.push(number, t, [ax, ay, az])?;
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
