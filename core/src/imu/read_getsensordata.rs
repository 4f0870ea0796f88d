//! Android GetSensorData logfiles (the IPIN competition logger): `;`-separated lines, `%`
//! comment lines, one line per sensor event tagged by a four-letter type:
//! `ACCE;AppTimestamp;SensorTimestamp;Acc_X;Acc_Y;Acc_Z;Accuracy` (m/s²) and
//! `GYRO;AppTimestamp;SensorTimestamp;Gyr_X;Gyr_Y;Gyr_Z;Accuracy` (rad/s), times in seconds,
//! typically 50 Hz. Other line types (four upper-case letters or digits: `MAGN`, `POSI`, `WIFI`,
//! `BLE4`, `GNSS`, `LIGH`, `SOUN`, `PROX`, ...) are skipped and counted (logged per type); the
//! accuracy field is optional and ignored, and a trailing `;` is allowed. Timestamps in
//! milliseconds (a median ACCE interval of a second or more) are refused with a clear message.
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
use super::text::{
    as_text, column_count_error, data_lines, parse_fields, read_bytes, split_fields,
};
use crate::{Error, Result};

/// Tag of accelerometer lines.
const ACC_TAG: &str = "ACCE";
/// Tag of gyroscope lines.
const GYRO_TAG: &str = "GYRO";
/// Length of every line-type tag.
const TAG_LEN: usize = 4;
/// Lines starting with this are comments.
const COMMENT: char = '%';
/// Fields of an ACCE/GYRO line without and with the accuracy field.
const FIELD_COUNTS: [usize; 2] = [6, 7];
/// A median accelerometer interval at least this long means the timestamps are not seconds.
const MAX_MEDIAN_INTERVAL_S: f64 = 1.0;
/// Rough bytes per line, to size buffers.
const BYTES_PER_LINE: usize = 60;
/// Names of the fields of ACCE lines.
const ACC_COLUMNS: [&str; 7] = [
    "type",
    "AppTimestamp",
    "SensorTimestamp",
    "Acc_X",
    "Acc_Y",
    "Acc_Z",
    "Accuracy",
];
/// Names of the fields of GYRO lines.
const GYRO_COLUMNS: [&str; 7] = [
    "type",
    "AppTimestamp",
    "SensorTimestamp",
    "Gyr_X",
    "Gyr_Y",
    "Gyr_Z",
    "Accuracy",
];

/// Reads the ACCE and GYRO lines of a GetSensorData logfile.
pub(super) fn read(path: &Path) -> Result<RawImu> {
    let bytes = read_bytes(path)?;
    let text = as_text(&bytes);
    let rows = bytes.len() / BYTES_PER_LINE / 2;
    let mut acc = StreamBuilder::new(path, ACC_COLUMNS[2], TimePolicy::DropDuplicates, rows);
    let mut gyro = StreamBuilder::new(path, GYRO_COLUMNS[2], TimePolicy::DropDuplicates, rows);
    let (mut acc_lines, mut gyro_lines) = (0usize, 0usize);
    let mut offset = f64::INFINITY;
    let mut fields = [""; 8];
    let mut skipped: std::collections::BTreeMap<String, usize> = Default::default();
    for (number, line) in data_lines(&text, COMMENT) {
        let tag = line.split(';').next().unwrap_or("").trim();
        let (stream, columns) = match tag {
            ACC_TAG => {
                acc_lines += 1;
                (&mut acc, &ACC_COLUMNS)
            }
            GYRO_TAG => {
                gyro_lines += 1;
                (&mut gyro, &GYRO_COLUMNS)
            }
            t if t.len() == TAG_LEN
                && t.bytes()
                    .all(|b| b.is_ascii_uppercase() || b.is_ascii_digit()) =>
            {
                *skipped.entry(t.to_string()).or_default() += 1;
                continue;
            }
            _ => {
                let shown: String = line.chars().take(40).collect();
                return Err(Error::parse(
                    path,
                    number,
                    "row",
                    format!(
                        "not a GetSensorData line: expected a four-letter type such as ACCE or \
                         GYRO then `;`, found `{shown}`"
                    ),
                ));
            }
        };
        let mut count = split_fields(line, ';', &mut fields);
        if count > 1 && fields.get(count - 1).is_some_and(|f| f.is_empty()) {
            count -= 1; // trailing `;`
        }
        if !FIELD_COUNTS.contains(&count) {
            let expected = format!(
                "{} or {} fields ({})",
                FIELD_COUNTS[0],
                FIELD_COUNTS[1],
                columns.join(";")
            );
            return Err(column_count_error(path, number, &expected, count));
        }
        let [app_t, sensor_t, x, y, z] =
            parse_fields(&fields, [1, 2, 3, 4, 5], columns, path, number)?;
        offset = offset.min(app_t - sensor_t);
        stream.push(number, sensor_t, [x, y, z])?;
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
    if !skipped.is_empty() {
        let list: Vec<String> = skipped.iter().map(|(t, n)| format!("{t} {n}")).collect();
        tracing::info!(
            "{}: skipped {} lines of other types ({})",
            path.display(),
            skipped.values().sum::<usize>(),
            list.join(", ")
        );
    }
    let acc = acc.finish("ACCE lines")?;
    let mut steps: Vec<f64> = acc.windows(2).map(|w| w[1].t - w[0].t).collect();
    steps.sort_by(f64::total_cmp);
    if let Some(&median) = steps.get(steps.len() / 2) {
        if median >= MAX_MEDIAN_INTERVAL_S {
            return Err(Error::invalid(
                path,
                format!(
                    "the median ACCE SensorTimestamp interval is {median} s: the timestamps look                      like milliseconds, but GetSensorData logs are in seconds (divide them by                      1000)"
                ),
            ));
        }
    }
    let acc = shift(acc);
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

    /// A log with every GetSensorData line type (as a field log has them) loads: the other
    /// types are skipped, blank lines included, and line numbers stay right after them.
    #[test]
    fn every_line_type_loads_and_blank_lines_keep_line_numbers() {
        let others = [
            "MAGN;0.01;100.0;1;2;3;0",
            "PRES;0.01;100.0;1013.2;0",
            "AHRS;0.01;100.0;1;2;3;0.1;0.2;0.3;0",
            "GNSS;0.01;100.0;40.3;-3.4;650;10;12;0;0;3;4",
            "WIFI;0.01;100.0;eduroam;00:11:22:33:44:55;2412;-70",
            "BLE4;0.01;100.0;12:34:56:78:9A:BC;-80;-59;ibeacon",
            "LIGH;0.01;100.0;250;0",
            "SOUN;0.01;100.0;0.02;-60;0",
            "PROX;0.01;100.0;5;0",
            "HUMI;0.01;100.0;40;0",
            "TEMP;0.01;100.0;22;0",
            "POSI;0.01;1;40.3;-3.4;0;0",
        ];
        let mut body = String::from("% LogFile\n\n");
        for (k, o) in others.iter().enumerate() {
            let t = 100.0 + 0.02 * k as f64;
            body.push_str(&format!("{o}\nACCE;{};{t};0.1;0.2;9.8;3\n\n", t - 99.9));
            body.push_str(&format!("GYRO;{};{};0;0;0.01;3\n", t - 99.9, t + 0.005));
        }
        let (_d, p) = write(&body);
        let raw = read(&p).unwrap();
        assert_eq!(raw.acc.len(), others.len());
        assert_eq!(raw.gyro.unwrap().len(), others.len());
        let (_d, p) =
            write("ACCE;0;0;0;0;9.8;3\n\n\nWIFI;1;1;x;y;1;2\nACCE;0.02;0.02;0;zz;9.8;3\n");
        let e = read(&p).unwrap_err().to_string();
        assert!(e.contains("log.txt:5") && e.contains("Acc_Y"), "{e}");
    }

    #[test]
    fn millisecond_timestamps_are_refused() {
        let (_d, p) =
            write("ACCE;1000;1000;0;0;9.8;3\nACCE;1020;1020;0;0;9.8;3\nACCE;1040;1040;0;0;9.8;3\n");
        let e = read(&p).unwrap_err().to_string();
        assert!(e.contains("milliseconds") && e.contains("log.txt"), "{e}");
    }
}
