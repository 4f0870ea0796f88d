//! The supported IMU recording formats and detection of the format of a path from its content.

use std::fmt;
use std::io::Read;
use std::path::Path;
use std::str::FromStr;

use super::read_csv::CSV_HEADER;
use super::read_humolire::{ACC_FILE, GYRO_FILE};
use super::text::as_text;
use crate::{Error, Result};

/// How many bytes of a file [`detect_format`] looks at.
const DETECT_PREFIX_BYTES: u64 = 64 * 1024;
/// Smallest and largest step between the first two Oxford rows, nanoseconds (10 µs .. 1 s):
/// tells a nanosecond clock from an integer clock in other units.
const OXFORD_STEP_NS: (u64, u64) = (10_000, 1_000_000_000);
/// Column counts of the two Oxford layouts (user walks; optimisation folder).
pub(super) const OXFORD_COLUMNS: [usize; 2] = [7, 5];

/// A supported IMU recording format. The names (`Display`/`FromStr`) are the CLI's
/// `--imu-format` values.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ImuFormat {
    /// Canonical CSV: header `t,ax,ay,az,gx,gy,gz`, `t` seconds strictly increasing (`csv`).
    Csv,
    /// Humolire folder: `accelerometer-calibrated.txt` + `gyroscope-calibrated.txt` (`humolire`).
    Humolire,
    /// Android GetSensorData logfile: `;`-separated `ACCE`/`GYRO` lines (`getsensordata`).
    GetSensorData,
    /// Oxford step counter CSV: header-less, nanosecond timestamps, accelerometer only
    /// (`oxford`).
    Oxford,
}

impl ImuFormat {
    /// Every format, in the order the CLI lists them.
    pub const ALL: [ImuFormat; 4] = [
        ImuFormat::Csv,
        ImuFormat::Humolire,
        ImuFormat::GetSensorData,
        ImuFormat::Oxford,
    ];

    /// The CLI name: `csv`, `humolire`, `getsensordata` or `oxford`.
    pub fn name(self) -> &'static str {
        match self {
            ImuFormat::Csv => "csv",
            ImuFormat::Humolire => "humolire",
            ImuFormat::GetSensorData => "getsensordata",
            ImuFormat::Oxford => "oxford",
        }
    }
}

impl fmt::Display for ImuFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The error of parsing an [`ImuFormat`] name: holds the unknown name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown IMU format `{0}`: expected one of csv, humolire, getsensordata, oxford")]
pub struct UnknownImuFormat(pub String);

impl FromStr for ImuFormat {
    type Err = UnknownImuFormat;

    /// Parses a CLI name (case-insensitive).
    fn from_str(s: &str) -> std::result::Result<Self, UnknownImuFormat> {
        let s = s.trim();
        ImuFormat::ALL
            .into_iter()
            .find(|f| f.name().eq_ignore_ascii_case(s))
            .ok_or_else(|| UnknownImuFormat(s.to_owned()))
    }
}

/// Detects the format of `path`:
/// - a folder containing `accelerometer-calibrated.txt` (or that file or
///   `gyroscope-calibrated.txt` itself) -> [`ImuFormat::Humolire`];
/// - a file whose first line that is not blank and not a `#` comment starts with the header
///   `t,ax,ay,az,gx,gy,gz` -> [`ImuFormat::Csv`];
/// - a file starting with `%` comments or `;`-separated lines whose first field is a
///   four-letter tag such as `ACCE;`/`GYRO;` -> [`ImuFormat::GetSensorData`];
/// - a header-less file of numeric comma rows (5 or 7 columns) whose first column is an
///   integer nanosecond clock -> [`ImuFormat::Oxford`].
///
/// Only the first 64 KiB of a file are read.
///
/// # Errors
/// [`Error::Io`] when the path does not exist or cannot be read; [`Error::Invalid`] naming the
/// path when no rule matches.
pub fn detect_format(path: &Path) -> Result<ImuFormat> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if meta.is_dir() {
        if path.join(ACC_FILE).is_file() {
            return Ok(ImuFormat::Humolire);
        }
        return Err(Error::invalid(
            path,
            format!(
                "cannot detect the IMU format: a folder must be a humolire recording with \
                 `{ACC_FILE}`, which it lacks"
            ),
        ));
    }
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
    if name == ACC_FILE || name == GYRO_FILE {
        return Ok(ImuFormat::Humolire);
    }
    let mut prefix = Vec::new();
    crate::io::open(path)?
        .take(DETECT_PREFIX_BYTES)
        .read_to_end(&mut prefix)
        .map_err(|e| Error::io(path, e))?;
    detect_from_text(&as_text(&prefix)).map_err(|why| {
        Error::invalid(
            path,
            format!(
                "cannot detect the IMU format: {why}; expected a canonical CSV (header \
                 `{CSV_HEADER}`), a GetSensorData log (`%` comments, `ACCE;...` lines), an \
                 Oxford step-counter CSV (header-less `timestamp_ns,...` rows) or a humolire \
                 folder; or give the format (csv|humolire|getsensordata|oxford)"
            ),
        )
    })
}

/// Applies the content rules to the first lines of a file; the error says what was seen.
fn detect_from_text(text: &str) -> std::result::Result<ImuFormat, String> {
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + 1, l.trim()))
        .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
    let Some((number, first)) = lines.next() else {
        return Err("the file is empty".to_owned());
    };
    if first.starts_with('%') || is_tagged_line(first) {
        return Ok(ImuFormat::GetSensorData);
    }
    let header: String = first.chars().filter(|c| !c.is_whitespace()).collect();
    if header.starts_with(CSV_HEADER) {
        return Ok(ImuFormat::Csv);
    }
    if let Some(ts) = oxford_timestamp(first) {
        let plausible = match lines.next().and_then(|(_, l)| oxford_timestamp(l)) {
            Some(next) => next
                .checked_sub(ts)
                .is_some_and(|d| (OXFORD_STEP_NS.0..=OXFORD_STEP_NS.1).contains(&d)),
            None => true,
        };
        if plausible {
            return Ok(ImuFormat::Oxford);
        }
        return Err(format!(
            "line {number} looks like an Oxford row but the first two timestamps are not \
             10 µs..1 s apart in nanoseconds"
        ));
    }
    let shown: String = first.chars().take(60).collect();
    Err(format!("line {number} `{shown}` matches no known format"))
}

/// Whether `line` is a GetSensorData record: a four-letter upper-case tag then `;`.
fn is_tagged_line(line: &str) -> bool {
    line.split_once(';')
        .is_some_and(|(tag, _)| tag.len() == 4 && tag.bytes().all(|b| b.is_ascii_uppercase()))
}

/// The timestamp of an Oxford row: 5 or 7 comma-separated numbers, the first an integer.
fn oxford_timestamp(line: &str) -> Option<u64> {
    let fields: Vec<&str> = line.split(',').map(str::trim).collect();
    if !OXFORD_COLUMNS.contains(&fields.len()) {
        return None;
    }
    if !fields[1..].iter().all(|f| f.parse::<f64>().is_ok()) {
        return None;
    }
    fields[0].parse().ok()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for f in ImuFormat::ALL {
            assert_eq!(f.to_string().parse::<ImuFormat>().unwrap(), f);
        }
        assert_eq!(
            "GetSensorData".parse::<ImuFormat>().unwrap(),
            ImuFormat::GetSensorData
        );
        let e = "tum".parse::<ImuFormat>().unwrap_err().to_string();
        assert!(e.contains("tum") && e.contains("humolire"), "{e}");
    }

    #[test]
    fn content_rules() {
        assert_eq!(
            detect_from_text("# c\nt,ax,ay,az,gx,gy,gz\n0,1,2,3,4,5,6"),
            Ok(ImuFormat::Csv)
        );
        assert_eq!(
            detect_from_text("t, ax, ay, az, gx, gy, gz\n"),
            Ok(ImuFormat::Csv)
        );
        assert_eq!(
            detect_from_text("% log\nACCE;1;2;3;4;5;0"),
            Ok(ImuFormat::GetSensorData)
        );
        assert_eq!(
            detect_from_text("GYRO;1;2;3;4;5;0"),
            Ok(ImuFormat::GetSensorData)
        );
        assert_eq!(
            detect_from_text("2117738378638,1.2,8.6,5.7,0,0,0\n2117748329419,1.9,4.8,7.3,0,0,0"),
            Ok(ImuFormat::Oxford)
        );
        assert_eq!(
            detect_from_text("376184715063,3,-0.35,5.67,8.48\n376194710427,3,-0.42,5.80,8.30"),
            Ok(ImuFormat::Oxford)
        );
    }

    #[test]
    fn undetectable_says_why() {
        assert!(detect_from_text("").unwrap_err().contains("empty"));
        assert!(detect_from_text("time,x,y,z\n")
            .unwrap_err()
            .contains("line 1"));
        // Seconds, not nanoseconds.
        assert!(detect_from_text("1,3,0.1,0.2,9.8\n2,3,0.1,0.2,9.8").is_err());
    }
}
