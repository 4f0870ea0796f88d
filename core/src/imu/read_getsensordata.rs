//! Android GetSensorData logfiles (the IPIN competition logger): `;`-separated lines, `%`
//! comment lines, one line per sensor event tagged by a four-letter type:
//! `ACCE;AppTimestamp;SensorTimestamp;Acc_X;Acc_Y;Acc_Z;Accuracy` (m/s²) and
//! `GYRO;AppTimestamp;SensorTimestamp;Gyr_X;Gyr_Y;Gyr_Z;Accuracy` (rad/s), times in seconds,
//! typically 50 Hz. Other line types (`MAGN`, `POSI`, `WIFI`, ...) are ignored; the accuracy
//! field is optional and ignored, and a trailing `;` is allowed.
//!
//! # Time
//! `SensorTimestamp` is when the sensor took the sample, `AppTimestamp` when the app received
//! it; only the app clock is shared with the other lines (e.g. `POSI` references). The samples
//! are timed by `SensorTimestamp` shifted onto the app clock by one constant offset, the
//! smallest `AppTimestamp - SensorTimestamp` over all ACCE and GYRO lines (the delivery with
//! the least latency). A line whose `SensorTimestamp` equals the previous one of its stream is
//! dropped (counted in a warning); one going backwards is an error.

use std::path::Path;

use super::raw::{RawImu, RawSample, StreamBuilder, TimePolicy};
use super::read_csv::{csv_reader, field_f64, next_record, record_line};
use crate::{Error, Result};

/// Tag of accelerometer lines.
const ACC_TAG: &[u8] = b"ACCE";
/// Tag of gyroscope lines.
const GYRO_TAG: &[u8] = b"GYRO";
/// Length of every line-type tag.
const TAG_LEN: usize = 4;
/// Fields of an ACCE/GYRO line without and with the accuracy field.
const FIELD_COUNTS: [usize; 2] = [6, 7];
/// Column names of ACCE lines after the tag.
const ACC_COLUMNS: [&str; 5] = ["AppTimestamp", "SensorTimestamp", "Acc_X", "Acc_Y", "Acc_Z"];
/// Column names of GYRO lines after the tag.
const GYRO_COLUMNS: [&str; 5] = ["AppTimestamp", "SensorTimestamp", "Gyr_X", "Gyr_Y", "Gyr_Z"];

/// Reads the ACCE and GYRO lines of a GetSensorData logfile.
pub(super) fn read(path: &Path) -> Result<RawImu> {
    let (mut reader, rows) = csv_reader(path, b';', b'%')?;
    let mut record = csv::ByteRecord::new();
    let mut acc = StreamBuilder::new(path, ACC_COLUMNS[1], TimePolicy::DropDuplicates, rows / 2);
    let mut gyro = StreamBuilder::new(path, GYRO_COLUMNS[1], TimePolicy::DropDuplicates, rows / 2);
    let (mut acc_lines, mut gyro_lines) = (0usize, 0usize);
    let mut offset = f64::INFINITY;
    while next_record(&mut reader, &mut record, path)? {
        let line = record_line(&record);
        let tag = record.get(0).unwrap_or_default();
        let (stream, columns) = match tag {
            ACC_TAG => {
                acc_lines += 1;
                (&mut acc, &ACC_COLUMNS)
            }
            GYRO_TAG => {
                gyro_lines += 1;
                (&mut gyro, &GYRO_COLUMNS)
            }
            t if t.len() == TAG_LEN && t.iter().all(u8::is_ascii_uppercase) => continue,
            _ => {
                return Err(Error::parse(
                    path,
                    line,
                    "row",
                    format!(
                        "not a GetSensorData line: expected a four-letter type such as ACCE or \
                         GYRO, found `{}`",
                        String::from_utf8_lossy(tag)
                    ),
                ))
            }
        };
        let mut fields = record.len();
        if fields > 1 && record.get(fields - 1).is_some_and(<[u8]>::is_empty) {
            fields -= 1;
        }
        if !FIELD_COUNTS.contains(&fields) {
            return Err(Error::parse(
                path,
                line,
                "row",
                format!(
                    "expected {} or {} fields ({};{};...), found {fields}",
                    FIELD_COUNTS[0],
                    FIELD_COUNTS[1],
                    String::from_utf8_lossy(tag),
                    columns.join(";"),
                ),
            ));
        }
        let mut values = [0.0; 5];
        for (i, (value, name)) in values.iter_mut().zip(columns).enumerate() {
            *value = field_f64(&record, i + 1, path, line, name)?;
        }
        let [app_t, sensor_t, x, y, z] = values;
        offset = offset.min(app_t - sensor_t);
        stream.push(line, sensor_t, [x, y, z])?;
    }
    if acc_lines == 0 {
        return Err(Error::invalid(
            path,
            "no ACCE lines: a GetSensorData log needs accelerometer data",
        ));
    }
    let shift = |mut s: Vec<RawSample>| {
        s.iter_mut().for_each(|r| r.t += offset);
        s
    };
    let acc = shift(acc.finish("ACCE lines")?);
    let gyro = if gyro_lines == 0 {
        None
    } else {
        Some(shift(gyro.finish("GYRO lines")?))
    };
    Ok(RawImu {
        source: path.to_path_buf(),
        acc,
        gyro,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;
    use approx::assert_relative_eq;

    fn write(body: &str) -> (tempfile::TempDir, std::path::PathBuf) {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("log.txt");
        std::fs::write(&p, body).unwrap();
        (d, p)
    }

    #[test]
    fn reads_acce_gyro_on_app_clock() {
        let (_d, p) = write(
            "% LogFile\n% ACCE;AppTimestamp(s);...\nMAGN;0.01;100.0;1;2;3;0\n\
             ACCE;0.02;100.00;0.1;0.2;9.8;3\nGYRO;0.03;100.005;0.01;0.02;0.03;3\n\
             POSI;0.04;1;40.3;-3.4;0;0\nACCE;0.05;100.02;0.1;0.2;9.7;\n\
             GYRO;0.05;100.025;0.01;0.02;0.04\nACCE;0.06;100.02;9;9;9;3\n",
        );
        let raw = read(&p).unwrap();
        assert_eq!(raw.acc.len(), 2, "duplicate SensorTimestamp dropped");
        assert_relative_eq!(raw.acc[0].t, 0.02, epsilon = 1e-9);
        assert_relative_eq!(raw.acc[1].t, 0.04, epsilon = 1e-9);
        assert_eq!(raw.acc[1].v, [0.1, 0.2, 9.7]);
        let gyro = raw.gyro.unwrap();
        assert_relative_eq!(gyro[1].t, 0.045, epsilon = 1e-9);
        assert_eq!(gyro[1].v, [0.01, 0.02, 0.04]);
    }

    #[test]
    fn accelerometer_only_log_has_no_gyro() {
        let (_d, p) = write("ACCE;0;0;0;0;9.8;3\nACCE;0.02;0.02;0;0;9.8;3\n");
        assert!(read(&p).unwrap().gyro.is_none());
    }

    #[test]
    fn errors_name_file_line_field() {
        let (_d, p) = write("% c\nACCE;0;0;0;0;9.8;3\nACCE;0.02;0.02;0;zz;9.8;3\n");
        let e = read(&p).unwrap_err().to_string();
        assert!(e.contains("log.txt:3") && e.contains("Acc_Y"), "{e}");
        let (_d, p) = write("ACCE;0;0;0;0;9.8;3\nGYRO;0.02;0.02;0;0\n");
        let e = read(&p).unwrap_err().to_string();
        assert!(
            e.contains("log.txt:2") && e.contains("row") && e.contains("found 5"),
            "{e}"
        );
        let (_d, p) = write("ACCE;0;0.5;0;0;9.8;3\nACCE;0.02;0.4;0;0;9.8;3\n");
        let e = read(&p).unwrap_err().to_string();
        assert!(
            e.contains("log.txt:2") && e.contains("SensorTimestamp"),
            "{e}"
        );
        let (_d, p) = write("ACCE;0;0;0;inf;9.8;3\n");
        let e = read(&p).unwrap_err().to_string();
        assert!(e.contains("log.txt:1") && e.contains("Acc_Y"), "{e}");
        let (_d, p) = write("% only comments\nPOSI;1;1;40.3;-3.4;0;0\n");
        assert!(matches!(read(&p), Err(Error::Invalid { .. })));
        let (_d, p) = write("ACCE;0;0;0;0;9.8;3\nhello world\n");
        let e = read(&p).unwrap_err().to_string();
        assert!(e.contains("log.txt:2") && e.contains("hello"), "{e}");
    }
}
