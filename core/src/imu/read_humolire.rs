//! The humolire recording folder (Ghaoui et al., IEEE Sensors J. 2023):
//! `accelerometer-calibrated.txt` (m/s²) and `gyroscope-calibrated.txt` (rad/s), each with
//! 6 header lines (the 6th is `elapsed-time-system elapsed-time-sensor x y z`) then one
//! whitespace-separated row per sample. Times are seconds from the start of the record; the
//! sensor time (`elapsed-time-sensor`, the clock of `references.txt`) is used. The rate is about
//! 418 Hz and irregular. The timestamps have 1 ms resolution, so a row whose time equals the
//! previous row's is dropped (counted in a warning); a time going backwards is an error.

use std::path::{Path, PathBuf};

use super::raw::{RawImu, RawSample, StreamBuilder, TimePolicy};
use super::text::{as_text, read_bytes};
use crate::io::parse_f64;
use crate::{Error, Result};

/// Accelerometer file of a humolire folder.
pub(super) const ACC_FILE: &str = "accelerometer-calibrated.txt";
/// Gyroscope file of a humolire folder.
pub(super) const GYRO_FILE: &str = "gyroscope-calibrated.txt";
/// Header lines before the first sample.
const HEADER_LINES: usize = 6;
/// Start of the column-name line (the last header line).
const COLUMNS_LINE_START: &str = "elapsed-time-system";
/// Column names of a data row.
const COLUMNS: [&str; 5] = ["elapsed-time-system", "elapsed-time-sensor", "x", "y", "z"];
/// Rough bytes per row, to size buffers.
const BYTES_PER_ROW: usize = 40;

/// The folder of a humolire recording given as the folder or one of its two sensor files.
fn folder(path: &Path) -> PathBuf {
    let name = path.file_name().and_then(|n| n.to_str());
    if path.is_file() && (name == Some(ACC_FILE) || name == Some(GYRO_FILE)) {
        path.parent().map_or_else(PathBuf::new, Path::to_path_buf)
    } else {
        path.to_path_buf()
    }
}

/// Reads both sensor files of a humolire folder.
pub(super) fn read(path: &Path) -> Result<RawImu> {
    let dir = folder(path);
    if !dir.is_dir() {
        return Err(Error::io(
            &dir,
            std::io::Error::new(
                std::io::ErrorKind::NotFound,
                "not a folder (a humolire recording is a folder with accelerometer-calibrated.txt \
                 and gyroscope-calibrated.txt)",
            ),
        ));
    }
    let acc = read_sensor_file(&dir.join(ACC_FILE))?;
    let gyro = read_sensor_file(&dir.join(GYRO_FILE))?;
    Ok(RawImu {
        source: dir,
        acc,
        gyro: Some(gyro),
    })
}

/// Reads one `*-calibrated.txt` file.
fn read_sensor_file(path: &Path) -> Result<Vec<RawSample>> {
    let bytes = read_bytes(path)?;
    let text = as_text(&bytes);
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l));
    for (number, line) in lines.by_ref().take(HEADER_LINES) {
        if number == HEADER_LINES && !line.trim_start().starts_with(COLUMNS_LINE_START) {
            return Err(Error::parse(
                path,
                number,
                "header",
                format!(
                    "expected the column line `{}`, found `{}`",
                    COLUMNS.join(" "),
                    line.trim()
                ),
            ));
        }
    }
    let mut stream = StreamBuilder::new(
        path,
        COLUMNS[1],
        TimePolicy::DropDuplicates,
        bytes.len() / BYTES_PER_ROW,
    );
    for (number, line) in lines {
        let mut fields = line.split_ascii_whitespace();
        let mut values = [0.0; 5];
        let mut count = 0;
        for field in fields.by_ref().take(COLUMNS.len()) {
            values[count] = parse_f64(field, path, number, COLUMNS[count])?;
            count += 1;
        }
        if count == 0 {
            continue;
        }
        let extra = fields.count();
        if count < COLUMNS.len() || extra > 0 {
            return Err(Error::parse(
                path,
                number,
                "row",
                format!(
                    "expected {} columns ({}), found {}",
                    COLUMNS.len(),
                    COLUMNS.join(" "),
                    count + extra
                ),
            ));
        }
        let [_, t, x, y, z] = values;
        stream.push(number, t, [x, y, z])?;
    }
    stream.finish("samples")
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;

    const HEADER: &str = "accelerometer-calibrated.txt\n\nAll values are in SI units (m/s^2).\n\
                          http://x\n\nelapsed-time-system elapsed-time-sensor x y z\n";

    fn write(dir: &Path, name: &str, body: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, format!("{HEADER}{body}")).unwrap();
        p
    }

    #[test]
    fn reads_sensor_time_and_drops_duplicates() {
        let d = tempfile::tempdir().unwrap();
        let p = write(
            d.path(),
            ACC_FILE,
            "0.5 0.1 1 2 3\n0.5 0.1 4 5 6\n0.6 0.2 7 8 9\n\n",
        );
        let s = read_sensor_file(&p).unwrap();
        assert_eq!(s.len(), 2);
        assert_eq!(
            s[0],
            RawSample {
                t: 0.1,
                v: [1.0, 2.0, 3.0]
            }
        );
        assert_eq!(s[1].t, 0.2);
    }

    #[test]
    fn errors_name_file_line_field() {
        let d = tempfile::tempdir().unwrap();
        let p = write(d.path(), ACC_FILE, "0.5 0.1 1 2 3\n0.6 0.2 1 x 3\n");
        let e = read_sensor_file(&p).unwrap_err().to_string();
        assert!(
            e.contains(ACC_FILE) && e.contains(":8:") && e.contains("`y`"),
            "{e}"
        );
        let p = write(d.path(), ACC_FILE, "0.5 0.1 1 2 3\n0.6 0.2 1 3\n");
        let e = read_sensor_file(&p).unwrap_err().to_string();
        assert!(
            e.contains(":8:") && e.contains("row") && e.contains("found 4"),
            "{e}"
        );
        let p = write(d.path(), ACC_FILE, "0.5 0.3 1 2 3\n0.6 0.2 1 2 3\n");
        let e = read_sensor_file(&p).unwrap_err().to_string();
        assert!(
            e.contains(":8:") && e.contains("elapsed-time-sensor"),
            "{e}"
        );
        let p = write(d.path(), ACC_FILE, "0.5 0.3 1 NaN 3\n");
        let e = read_sensor_file(&p).unwrap_err().to_string();
        assert!(
            e.contains(":7:") && e.contains("`y`") && e.contains("finite"),
            "{e}"
        );
        let p = write(d.path(), ACC_FILE, "");
        assert!(matches!(read_sensor_file(&p), Err(Error::Invalid { .. })));
        std::fs::write(&p, "just one line\n").unwrap();
        assert!(matches!(read_sensor_file(&p), Err(Error::Invalid { .. })));
    }

    #[test]
    fn missing_gyroscope_file_is_io_naming_it() {
        let d = tempfile::tempdir().unwrap();
        write(d.path(), ACC_FILE, "0.5 0.1 1 2 3\n0.6 0.2 1 2 3\n");
        let e = read(d.path()).unwrap_err();
        assert!(matches!(e, Error::Io { .. }));
        assert!(e.to_string().contains(GYRO_FILE), "{e}");
    }
}
