//! Degraded copies of a photo stream for robustness tests (issue 10, figure 4): a fraction of
//! the photos replaced by photos taken elsewhere on the walk, a fraction blacked out, and every
//! photo of a stretch of the walk blacked out. The result is a new `images.csv` (+ `camera.json`)
//! that `run --map` and `localize` read like the original, and `degradation.csv`, which says
//! what happened to each photo (truth for the evaluation; the pipeline never reads it).

use std::io::Write;
use std::path::{Path, PathBuf};

use nalgebra::Vector2;
use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use reloc_pdr_core::io::write_atomic;
use reloc_pdr_core::live::photos::{Photo, PhotoStream};
use reloc_pdr_core::trajectory::{read_tum, TumPose};

use crate::error::{EvalError, Result};

/// What to do to the stream.
#[derive(Debug, Clone, PartialEq)]
pub struct DegradationConfig {
    /// Fraction of the photos replaced by a photo taken elsewhere (0..1).
    pub replace_fraction: f64,
    /// Fraction of the photos blacked out (0..1), drawn from those not replaced.
    pub black_fraction: f64,
    /// A stretch of the walk, `(start, length)` in metres of walked distance from the start of
    /// the ground truth, whose photos are all blacked out.
    pub blackout: Option<(f64, f64)>,
    /// A replacement is taken at least this far (metres, horizontal) from the photo it replaces.
    pub min_replacement_distance_m: f64,
    /// Seed of the choice of photos and replacements.
    pub seed: u64,
}

impl Default for DegradationConfig {
    fn default() -> Self {
        DegradationConfig {
            replace_fraction: 0.0,
            black_fraction: 0.0,
            blackout: None,
            min_replacement_distance_m: 20.0,
            seed: 1,
        }
    }
}

impl DegradationConfig {
    fn validate(&self) -> Result<()> {
        let fraction_ok = |f: f64| (0.0..=1.0).contains(&f);
        if !fraction_ok(self.replace_fraction) || !fraction_ok(self.black_fraction) {
            return Err(EvalError::Config(
                "replace and black fractions must lie in [0, 1]".into(),
            ));
        }
        if self.replace_fraction + self.black_fraction > 1.0 {
            return Err(EvalError::Config(
                "replace + black fractions exceed 1".into(),
            ));
        }
        if let Some((start, len)) = self.blackout {
            if !(start.is_finite() && start >= 0.0 && len.is_finite() && len > 0.0) {
                return Err(EvalError::Config(
                    "the blackout needs a start >= 0 m and a length > 0 m".into(),
                ));
            }
        }
        if !(self.min_replacement_distance_m.is_finite() && self.min_replacement_distance_m >= 0.0)
        {
            return Err(EvalError::Config(
                "the minimum replacement distance must be >= 0 m".into(),
            ));
        }
        Ok(())
    }
}

/// What happened to one photo.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PhotoChange {
    /// Left as it was.
    Kept,
    /// Replaced by photo `source` of the stream, `distance_m` away.
    Replaced {
        /// Index of the photo put in its place.
        source: usize,
        /// Horizontal distance between the two photos' true positions, metres.
        distance_m: f64,
    },
    /// Replaced by a black image (one of the random fraction).
    Blacked,
    /// Replaced by a black image because it lies in the blackout stretch.
    BlackedOut,
}

impl PhotoChange {
    fn label(self) -> &'static str {
        match self {
            PhotoChange::Kept => "kept",
            PhotoChange::Replaced { .. } => "replaced",
            PhotoChange::Blacked => "black",
            PhotoChange::BlackedOut => "blackout",
        }
    }
}

/// Counts of what [`degrade_photos`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DegradationSummary {
    /// Photos in the stream.
    pub photos: usize,
    /// Replaced by a photo from elsewhere.
    pub replaced: usize,
    /// Blacked out at random.
    pub blacked: usize,
    /// Blacked out in the blackout stretch.
    pub blacked_out: usize,
}

/// Decides what happens to each photo: `walked[i]` and `position[i]` are the walked distance and
/// true horizontal position of photo `i`.
///
/// # Errors
/// [`EvalError::Config`] for a bad configuration, or when a photo to replace has no photo far
/// enough away.
pub fn plan_degradation(
    walked: &[f64],
    position: &[Vector2<f64>],
    config: &DegradationConfig,
) -> Result<Vec<PhotoChange>> {
    config.validate()?;
    let n = walked.len();
    let mut changes = vec![PhotoChange::Kept; n];
    if let Some((start, len)) = config.blackout {
        for (c, &d) in changes.iter_mut().zip(walked) {
            if d >= start && d <= start + len {
                *c = PhotoChange::BlackedOut;
            }
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut free: Vec<usize> = (0..n)
        .filter(|&i| changes[i] == PhotoChange::Kept)
        .collect();
    free.shuffle(&mut rng);
    let n_replace = (config.replace_fraction * n as f64).round() as usize;
    let n_black = (config.black_fraction * n as f64).round() as usize;
    if n_replace + n_black > free.len() {
        return Err(EvalError::Config(format!(
            "{} photos to replace or black out but only {} outside the blackout",
            n_replace + n_black,
            free.len()
        )));
    }
    for &i in &free[..n_replace] {
        let far: Vec<usize> = (0..n)
            .filter(|&j| (position[j] - position[i]).norm() >= config.min_replacement_distance_m)
            .collect();
        if far.is_empty() {
            return Err(EvalError::Config(format!(
                "no photo lies {} m or more from photo {i}: the walk is too short for replacements",
                config.min_replacement_distance_m
            )));
        }
        let source = far[rng.random_range(0..far.len())];
        changes[i] = PhotoChange::Replaced {
            source,
            distance_m: (position[source] - position[i]).norm(),
        };
    }
    for &i in &free[n_replace..n_replace + n_black] {
        changes[i] = PhotoChange::Blacked;
    }
    Ok(changes)
}

/// Writes a degraded copy of the photo stream `images_csv` (with `camera.json` beside it, if
/// any) into `out_dir`: `images.csv` (same times, files as absolute paths), `camera.json`,
/// `black.png` (the size of the first photo) and `degradation.csv`
/// (`index,t,change,file,source,distance_m`). `groundtruth` is the phone's TUM trajectory on
/// the IMU clock, which places each photo on the walk.
///
/// # Errors
/// Input errors naming the file; [`EvalError::Config`] for a bad configuration or when
/// `out_dir` already holds an `images.csv`.
pub fn degrade_photos(
    images_csv: &Path,
    groundtruth: &Path,
    out_dir: &Path,
    config: &DegradationConfig,
) -> Result<DegradationSummary> {
    config.validate()?;
    let (stream, camera) = PhotoStream::read_with_camera_json(images_csv)?;
    let truth = read_tum(groundtruth)?;
    let walked_at = walked_distance(&truth);
    let mut walked = Vec::with_capacity(stream.len());
    let mut position = Vec::with_capacity(stream.len());
    for photo in stream.photos() {
        let k = nearest_pose(&truth, photo.t);
        walked.push(walked_at[k]);
        position.push(truth[k].position.xy());
    }
    let changes = plan_degradation(&walked, &position, config)?;

    if out_dir.join("images.csv").exists() {
        return Err(EvalError::Config(format!(
            "{}: already holds an images.csv; choose a new folder",
            out_dir.display()
        )));
    }
    // Everything that reads happens before anything is written.
    let offset = camera.map_or(0.0, |c| c.clock_offset_s);
    let camera_json = match camera {
        Some(_) => {
            let json = images_csv.with_file_name("camera.json");
            Some(std::fs::read(&json).map_err(|e| reloc_pdr_core::Error::io(&json, e))?)
        }
        None => None,
    };
    let photos = stream.photos();
    let (w, h) = image::image_dimensions(&photos[0].path).map_err(|e| {
        reloc_pdr_core::Error::invalid(&photos[0].path, format!("cannot read the image size: {e}"))
    })?;
    let mut sources = Vec::with_capacity(photos.len());
    for (photo, change) in photos.iter().zip(&changes) {
        sources.push(match change {
            PhotoChange::Kept => Some(absolute(&photo.path)?),
            PhotoChange::Replaced { source, .. } => Some(absolute(&photos[*source].path)?),
            PhotoChange::Blacked | PhotoChange::BlackedOut => None,
        });
    }
    std::fs::create_dir_all(out_dir).map_err(|e| reloc_pdr_core::Error::io(out_dir, e))?;
    let black = absolute(out_dir)?.join("black.png");
    let files: Vec<PathBuf> = sources
        .into_iter()
        .map(|f| f.unwrap_or_else(|| black.clone()))
        .collect();
    let written = [
        black.clone(),
        out_dir.join("camera.json"),
        out_dir.join("images.csv"),
    ];
    let write_all = || -> Result<()> {
        write_black_image(w, h, &black)?;
        if let Some(text) = &camera_json {
            let target = out_dir.join("camera.json");
            write_atomic(&target, |out| {
                out.write_all(text)
                    .map_err(|e| reloc_pdr_core::Error::io(&target, e))
            })?;
        }
        write_stream_files(out_dir, photos, &files, &changes, offset)
    };
    if let Err(e) = write_all() {
        // No half-written output: what was written before the failure goes too.
        for f in &written {
            let _ = std::fs::remove_file(f);
        }
        return Err(e);
    }
    let count = |f: fn(&PhotoChange) -> bool| changes.iter().filter(|c| f(c)).count();
    Ok(DegradationSummary {
        photos: photos.len(),
        replaced: count(|c| matches!(c, PhotoChange::Replaced { .. })),
        blacked: count(|c| *c == PhotoChange::Blacked),
        blacked_out: count(|c| *c == PhotoChange::BlackedOut),
    })
}

/// `images.csv` (photo times on the camera clock, `offset` added back) and `degradation.csv`.
fn write_stream_files(
    out_dir: &Path,
    photos: &[Photo],
    files: &[PathBuf],
    changes: &[PhotoChange],
    offset: f64,
) -> Result<()> {
    let images_out = out_dir.join("images.csv");
    write_atomic(&images_out, |w| {
        let err = |e| reloc_pdr_core::Error::io(&images_out, e);
        writeln!(w, "t,file").map_err(err)?;
        for (photo, file) in photos.iter().zip(files) {
            writeln!(w, "{:.6},{}", photo.t + offset, file.display()).map_err(err)?;
        }
        Ok(())
    })?;
    let log = out_dir.join("degradation.csv");
    write_atomic(&log, |w| {
        let err = |e| reloc_pdr_core::Error::io(&log, e);
        writeln!(w, "index,t,change,file,source,distance_m").map_err(err)?;
        for ((photo, file), change) in photos.iter().zip(files).zip(changes) {
            let (source, distance) = match change {
                PhotoChange::Replaced { source, distance_m } => {
                    (source.to_string(), format!("{distance_m:.3}"))
                }
                _ => (String::new(), String::new()),
            };
            writeln!(
                w,
                "{},{:.6},{},{},{},{}",
                photo.index,
                photo.t,
                change.label(),
                file.display(),
                source,
                distance
            )
            .map_err(err)?;
        }
        Ok(())
    })?;
    Ok(())
}

/// Cumulative horizontal distance along the ground truth at each pose.
fn walked_distance(truth: &[TumPose]) -> Vec<f64> {
    let mut out = Vec::with_capacity(truth.len());
    let mut d = 0.0;
    for (k, p) in truth.iter().enumerate() {
        if k > 0 {
            d += (p.position.xy() - truth[k - 1].position.xy()).norm();
        }
        out.push(d);
    }
    out
}

/// Index of the pose nearest in time to `t` (`truth` is sorted by time and not empty).
fn nearest_pose(truth: &[TumPose], t: f64) -> usize {
    let k = truth.partition_point(|p| p.t < t);
    if k == 0 {
        0
    } else if k == truth.len() || t - truth[k - 1].t <= truth[k].t - t {
        k - 1
    } else {
        k
    }
}

fn write_black_image(w: u32, h: u32, target: &Path) -> Result<()> {
    let tmp = target.with_extension("png.tmp");
    let _unfinished = reloc_pdr_core::io::UnfinishedFile::new(&tmp);
    image::GrayImage::new(w, h)
        .save_with_format(&tmp, image::ImageFormat::Png)
        .map_err(|e| reloc_pdr_core::Error::invalid(&tmp, format!("cannot write: {e}")))?;
    std::fs::rename(&tmp, target).map_err(|e| reloc_pdr_core::Error::io(target, e))?;
    Ok(())
}

fn absolute(path: &Path) -> Result<PathBuf> {
    Ok(std::fs::canonicalize(path).map_err(|e| reloc_pdr_core::Error::io(path, e))?)
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn straight_walk(n: usize) -> (Vec<f64>, Vec<Vector2<f64>>) {
        let walked: Vec<f64> = (0..n).map(|i| i as f64).collect();
        let position = walked.iter().map(|&d| Vector2::new(d, 0.0)).collect();
        (walked, position)
    }

    #[test]
    fn fractions_and_blackout_are_exact_and_disjoint() {
        let (walked, position) = straight_walk(200);
        let config = DegradationConfig {
            replace_fraction: 0.1,
            black_fraction: 0.3,
            blackout: Some((50.0, 60.0)),
            ..DegradationConfig::default()
        };
        let plan = plan_degradation(&walked, &position, &config).unwrap();
        let blackout: Vec<usize> = (0..200)
            .filter(|&i| plan[i] == PhotoChange::BlackedOut)
            .collect();
        assert_eq!(blackout, (50..=110).collect::<Vec<_>>());
        let replaced = plan
            .iter()
            .filter(|c| matches!(c, PhotoChange::Replaced { .. }))
            .count();
        assert_eq!(replaced, 20);
        assert_eq!(
            plan.iter().filter(|c| **c == PhotoChange::Blacked).count(),
            60
        );
        for (i, c) in plan.iter().enumerate() {
            if let PhotoChange::Replaced { source, distance_m } = *c {
                assert!(distance_m >= 20.0 && (source as f64 - i as f64).abs() >= 20.0);
            }
        }
        assert_eq!(plan, plan_degradation(&walked, &position, &config).unwrap());
        let other = DegradationConfig { seed: 2, ..config };
        assert_ne!(plan, plan_degradation(&walked, &position, &other).unwrap());
    }

    #[test]
    fn impossible_requests_are_refused() {
        let (walked, position) = straight_walk(10);
        let bad = DegradationConfig {
            replace_fraction: 0.7,
            black_fraction: 0.5,
            ..DegradationConfig::default()
        };
        assert!(plan_degradation(&walked, &position, &bad).is_err());
        let too_short = DegradationConfig {
            replace_fraction: 0.5,
            ..DegradationConfig::default()
        };
        let msg = plan_degradation(&walked, &position, &too_short)
            .unwrap_err()
            .to_string();
        assert!(msg.contains("too short"), "{msg}");
    }

    /// `n` grey 8x6 photos at t = i + 0.5 s in `src` (`images.csv`) and a walk along x at
    /// 1 m/s (`gt.tum`).
    fn write_query(src: &Path, n: usize) {
        std::fs::create_dir_all(src.join("images")).unwrap();
        let mut csv = String::from("t,file\n");
        let mut tum = String::new();
        for i in 0..n {
            let name = format!("images/{i:03}.png");
            image::GrayImage::from_pixel(8, 6, image::Luma([200]))
                .save(src.join(&name))
                .unwrap();
            csv.push_str(&format!("{:.3},{name}\n", i as f64 + 0.5));
            tum.push_str(&format!("{i}.0 {i}.0 0 0 0 0 0 1\n"));
        }
        std::fs::write(src.join("images.csv"), csv).unwrap();
        std::fs::write(src.join("gt.tum"), tum).unwrap();
    }

    #[test]
    fn writes_a_stream_the_pipeline_reads() {
        let dir = tempfile::tempdir().unwrap();
        let src = dir.path().join("query");
        write_query(&src, 60);
        std::fs::write(
            src.join("camera.json"),
            r#"{"rate_hz": 1.0, "clock_offset_s": 0.5}"#,
        )
        .unwrap();
        let out = dir.path().join("degraded");
        let config = DegradationConfig {
            replace_fraction: 0.1,
            black_fraction: 0.1,
            blackout: Some((30.0, 10.0)),
            ..DegradationConfig::default()
        };
        let summary =
            degrade_photos(&src.join("images.csv"), &src.join("gt.tum"), &out, &config).unwrap();
        assert_eq!(
            (
                summary.photos,
                summary.replaced,
                summary.blacked,
                summary.blacked_out
            ),
            (60, 6, 6, 11)
        );
        let (stream, camera) = PhotoStream::read_with_camera_json(&out.join("images.csv")).unwrap();
        assert_eq!(stream.len(), 60);
        assert_eq!(camera.unwrap().clock_offset_s, 0.5);
        assert!((stream.photos()[0].t).abs() < 1e-9);
        let black = stream.photos()[35].path.clone();
        assert!(black.ends_with("black.png"));
        assert_eq!(image::image_dimensions(&black).unwrap(), (8, 6));
        let log = std::fs::read_to_string(out.join("degradation.csv")).unwrap();
        assert_eq!(log.lines().filter(|l| l.contains(",blackout,")).count(), 11);
        let again = degrade_photos(&src.join("images.csv"), &src.join("gt.tum"), &out, &config);
        assert!(again.unwrap_err().to_string().contains("already holds"));
    }

    #[test]
    fn a_late_failure_leaves_no_output() {
        let dir = tempfile::tempdir().unwrap();
        let src = dir.path().join("query");
        write_query(&src, 40);
        let out = dir.path().join("degraded");
        // The last file cannot be written: a folder stands where degradation.csv goes.
        std::fs::create_dir_all(out.join("degradation.csv").join("x")).unwrap();
        let config = DegradationConfig {
            black_fraction: 0.2,
            ..DegradationConfig::default()
        };
        let err = degrade_photos(&src.join("images.csv"), &src.join("gt.tum"), &out, &config);
        assert!(err.unwrap_err().to_string().contains("degradation.csv"));
        assert!(!out.join("black.png").exists());
        assert!(!out.join("images.csv").exists());
    }
}
