//! The phone's photo stream on the IMU clock: `images.csv` (`t,file`, camera clock, `file`
//! relative to the folder of `images.csv`) and the reported camera-to-IMU clock offset of
//! `camera.json` (`camera time = IMU time + clock_offset_s`), and the choice of the photo taken
//! at a step (nearest in time, within a tolerance, already taken, each photo used once).

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::io::{csv_with_header, numbered_records, parse_f64};
use crate::{Error, Result};

/// Header of `images.csv`.
pub const IMAGES_HEADER: [&str; 2] = ["t", "file"];

/// One photo of the stream.
#[derive(Debug, Clone, PartialEq)]
pub struct Photo {
    /// Index in the stream (row order of `images.csv`).
    pub index: usize,
    /// Time of the photo on the IMU clock, seconds.
    pub t: f64,
    /// Image file.
    pub path: PathBuf,
}

/// What `camera.json` holds (other fields are ignored).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
pub struct CameraStream {
    /// Nominal frame rate, Hz.
    pub rate_hz: f64,
    /// Camera-to-IMU clock offset: `camera time = IMU time + clock_offset_s`.
    pub clock_offset_s: f64,
}

impl CameraStream {
    /// Reads `camera.json`.
    ///
    /// # Errors
    /// [`Error::Io`] when unreadable, [`Error::Invalid`] when not the expected JSON or when a
    /// value is not finite (or the rate not positive).
    pub fn read(path: &Path) -> Result<Self> {
        let text = crate::io::read_text(path)?;
        let c: CameraStream = serde_json::from_str(&text)
            .map_err(|e| Error::invalid(path, format!("not a camera stream description: {e}")))?;
        if !c.clock_offset_s.is_finite() {
            return Err(Error::invalid(path, "field `clock_offset_s` is not finite"));
        }
        if !(c.rate_hz.is_finite() && c.rate_hz > 0.0) {
            return Err(Error::invalid(path, "field `rate_hz` must be positive"));
        }
        Ok(c)
    }
}

/// The photos of a walk in IMU time order.
#[derive(Debug, Clone, PartialEq)]
pub struct PhotoStream {
    photos: Vec<Photo>,
    used: Vec<bool>,
}

impl PhotoStream {
    /// Photos from rows already on the IMU clock; sorted by time.
    pub fn new(mut photos: Vec<Photo>) -> Self {
        photos.sort_by(|a, b| a.t.total_cmp(&b.t));
        let used = vec![false; photos.len()];
        PhotoStream { photos, used }
    }

    /// Reads `images.csv`; `clock_offset_s` (from `camera.json`, 0 when the photo times are
    /// already on the IMU clock) is subtracted from each time. Files are relative to the folder
    /// of `images.csv` (absolute paths are kept).
    ///
    /// # Errors
    /// [`Error::Parse`] naming the line and field for a bad row, a non-finite time or an empty
    /// file name; [`Error::Invalid`] for a file without photo or a listed file that does not exist.
    pub fn read_csv(path: &Path, clock_offset_s: f64) -> Result<Self> {
        let base = path.parent().unwrap_or(Path::new("."));
        let mut rdr = csv_with_header(path, &IMAGES_HEADER)?;
        let mut photos = Vec::new();
        for (line, rec) in numbered_records(&mut rdr, path)? {
            let rec = rec.map_err(|e| Error::parse(path, line, "row", e.to_string()))?;
            if rec.len() != IMAGES_HEADER.len() {
                return Err(Error::parse(
                    path,
                    line,
                    "row",
                    format!("{} fields, expected {}", rec.len(), IMAGES_HEADER.len()),
                ));
            }
            let t = parse_f64(&rec[0], path, line, "t")?;
            let file = rec[1].trim();
            if file.is_empty() {
                return Err(Error::parse(path, line, "file", "empty file name"));
            }
            let p = base.join(file);
            if !p.is_file() {
                return Err(Error::parse(
                    path,
                    line,
                    "file",
                    format!("{}: no such file", p.display()),
                ));
            }
            photos.push(Photo {
                index: photos.len(),
                t: t - clock_offset_s,
                path: p,
            });
        }
        if photos.is_empty() {
            return Err(Error::invalid(path, "no photo listed"));
        }
        Ok(Self::new(photos))
    }

    /// Reads `images.csv` and, when `camera.json` exists beside it, its clock offset.
    ///
    /// # Errors
    /// As [`PhotoStream::read_csv`] and [`CameraStream::read`].
    pub fn read_with_camera_json(images_csv: &Path) -> Result<(Self, Option<CameraStream>)> {
        let json = images_csv.with_file_name("camera.json");
        let camera = if json.is_file() {
            Some(CameraStream::read(&json)?)
        } else {
            None
        };
        let offset = camera.map_or(0.0, |c| c.clock_offset_s);
        Ok((Self::read_csv(images_csv, offset)?, camera))
    }

    /// Number of photos.
    pub fn len(&self) -> usize {
        self.photos.len()
    }

    /// Whether there is no photo.
    pub fn is_empty(&self) -> bool {
        self.photos.is_empty()
    }

    /// All photos in time order.
    pub fn photos(&self) -> &[Photo] {
        &self.photos
    }

    /// The unused photo nearest to `t` within `tolerance` seconds and taken by `now` (a live
    /// phone has no later photo), marked used.
    pub fn take_nearest(&mut self, t: f64, tolerance: f64, now: f64) -> Option<Photo> {
        // First photo at or after t - tolerance.
        let lo = self.photos.partition_point(|p| p.t < t - tolerance);
        let mut best: Option<usize> = None;
        for (i, p) in self.photos.iter().enumerate().skip(lo) {
            if p.t > t + tolerance || p.t > now {
                break;
            }
            if self.used[i] {
                continue;
            }
            if best.is_none_or(|b| (p.t - t).abs() < (self.photos[b].t - t).abs()) {
                best = Some(i);
            }
        }
        let i = best?;
        self.used[i] = true;
        Some(self.photos[i].clone())
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;

    fn stream(times: &[f64]) -> PhotoStream {
        PhotoStream::new(
            times
                .iter()
                .enumerate()
                .map(|(i, t)| Photo {
                    index: i,
                    t: *t,
                    path: PathBuf::from(format!("{i}.png")),
                })
                .collect(),
        )
    }

    #[test]
    fn nearest_photo_within_tolerance_taken_once_and_never_from_the_future() {
        let mut s = stream(&[0.0, 0.33, 0.66, 1.0, 1.33]);
        assert_eq!(s.take_nearest(0.6, 0.2, 10.0).unwrap().index, 2);
        // 2 is used: the next nearest within tolerance is 1 (0.27 away) - too far for 0.2.
        assert!(s.take_nearest(0.6, 0.2, 10.0).is_none());
        assert_eq!(s.take_nearest(0.6, 0.3, 10.0).unwrap().index, 1);
        // Not taken yet at `now`: photo 4 (1.33) is nearer to 1.3 but in the future.
        assert_eq!(s.take_nearest(1.3, 0.4, 1.2).unwrap().index, 3);
        assert!(s.take_nearest(5.0, 0.5, 10.0).is_none());
    }

    #[test]
    fn images_csv_with_clock_offset_and_bad_rows() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("images")).unwrap();
        std::fs::write(dir.path().join("images/a.png"), b"x").unwrap();
        let csv = dir.path().join("images.csv");
        std::fs::write(&csv, "t,file\n1.035,images/a.png\n").unwrap();
        std::fs::write(
            dir.path().join("camera.json"),
            r#"{"rate_hz":3.0,"clock_offset_s":0.035,"timestamp":"x"}"#,
        )
        .unwrap();
        let (s, cam) = PhotoStream::read_with_camera_json(&csv).unwrap();
        assert!((cam.unwrap().clock_offset_s - 0.035).abs() < 1e-12);
        assert!((s.photos()[0].t - 1.0).abs() < 1e-9);
        // A camera.json saved with a byte-order mark reads the same.
        std::fs::write(
            dir.path().join("camera.json"),
            "\u{feff}{\"rate_hz\":3.0,\"clock_offset_s\":0.035}",
        )
        .unwrap();
        let (s, _) = PhotoStream::read_with_camera_json(&csv).unwrap();
        assert!((s.photos()[0].t - 1.0).abs() < 1e-9);
        std::fs::write(&csv, "t,file\n1.0,images/a.png\nx,images/a.png\n").unwrap();
        let e = PhotoStream::read_csv(&csv, 0.0).unwrap_err().to_string();
        assert!(e.contains(":3: field `t`"), "{e}");
        std::fs::write(&csv, "t,file\n1.0,images/missing.png\n").unwrap();
        let e = PhotoStream::read_csv(&csv, 0.0).unwrap_err().to_string();
        assert!(e.contains(":2: field `file`"), "{e}");
        std::fs::write(&csv, "t,file\n").unwrap();
        assert!(PhotoStream::read_csv(&csv, 0.0).is_err());
    }
}
