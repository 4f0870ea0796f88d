//! Writing COLMAP text models (atomically, one file at a time). Numbers are written in Rust's
//! shortest round-trip form, so a text model reads back bit-identical.

use std::io::Write;
use std::path::Path;

use nalgebra::Isometry3;

use reloc_pdr_core::io::write_atomic;
use reloc_pdr_core::{Error, Result};

use super::model::Reconstruction;

fn pose_text(p: &Isometry3<f64>) -> String {
    let q = p.rotation.into_inner();
    let t = p.translation.vector;
    format!("{} {} {} {} {} {} {}", q.w, q.i, q.j, q.k, t.x, t.y, t.z)
}

/// Writes `cameras.txt`, `images.txt` and `points3D.txt` into `dir` (created if missing), in
/// the layout of COLMAP's own text export, and `rigs.txt`, `frames.txt` when the model has
/// rigs or frames (COLMAP 3.12+ layout).
pub fn write_text(dir: &Path, model: &Reconstruction) -> Result<()> {
    write_text_model(dir, model)?;
    if !model.rigs.is_empty() || !model.frames.is_empty() {
        write_rigs_frames_text(dir, model)?;
    }
    Ok(())
}

fn write_rigs_frames_text(dir: &Path, model: &Reconstruction) -> Result<()> {
    let path = dir.join("rigs.txt");
    write_atomic(&path, |w| {
        let io = |e| Error::io(&path, e);
        writeln!(w, "# Rig calib list with one line of data per calib:").map_err(io)?;
        writeln!(w, "#   RIG_ID, NUM_SENSORS, REF_SENSOR_TYPE, REF_SENSOR_ID, SENSORS[] as (SENSOR_TYPE, SENSOR_ID, HAS_POSE, [QW, QX, QY, QZ, TX, TY, TZ])").map_err(io)?;
        writeln!(w, "# Number of rigs: {}", model.rigs.len()).map_err(io)?;
        for r in model.rigs.values() {
            let n = r.ref_sensor.map_or(0, |_| 1 + r.sensors.len());
            write!(w, "{} {n}", r.rig_id).map_err(io)?;
            if let Some(s) = &r.ref_sensor {
                write!(w, " {} {}", s.kind.name(), s.id).map_err(io)?;
                for s in &r.sensors {
                    write!(w, " {} {}", s.sensor.kind.name(), s.sensor.id).map_err(io)?;
                    match &s.sensor_from_rig {
                        Some(p) => write!(w, " 1 {}", pose_text(p)).map_err(io)?,
                        None => write!(w, " 0").map_err(io)?,
                    }
                }
            }
            writeln!(w).map_err(io)?;
        }
        Ok(())
    })?;
    let path = dir.join("frames.txt");
    write_atomic(&path, |w| {
        let io = |e| Error::io(&path, e);
        writeln!(w, "# Frame list with one line of data per frame:").map_err(io)?;
        writeln!(w, "#   FRAME_ID, RIG_ID, QW, QX, QY, QZ, TX, TY, TZ, NUM_DATA_IDS, DATA_IDS[] as (SENSOR_TYPE, SENSOR_ID, DATA_ID)").map_err(io)?;
        writeln!(w, "# Number of frames: {}", model.frames.len()).map_err(io)?;
        for f in model.frames.values() {
            write!(
                w,
                "{} {} {} {}",
                f.frame_id,
                f.rig_id,
                pose_text(&f.rig_from_world),
                f.data_ids.len()
            )
            .map_err(io)?;
            for d in &f.data_ids {
                write!(w, " {} {} {}", d.sensor.kind.name(), d.sensor.id, d.id).map_err(io)?;
            }
            writeln!(w).map_err(io)?;
        }
        Ok(())
    })
}

/// Writes `cameras.txt`, `images.txt` and `points3D.txt` only (COLMAP 3.8's layout; rigs and
/// frames are not written). Prefer [`write_text`].
pub fn write_text_model(dir: &Path, model: &Reconstruction) -> Result<()> {
    let path = dir.join("cameras.txt");
    write_atomic(&path, |w| {
        let io = |e| Error::io(&path, e);
        writeln!(w, "# Camera list with one line of data per camera:").map_err(io)?;
        writeln!(w, "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]").map_err(io)?;
        writeln!(w, "# Number of cameras: {}", model.cameras.len()).map_err(io)?;
        for c in model.cameras.values() {
            write!(
                w,
                "{} {} {} {}",
                c.camera_id,
                c.model.name(),
                c.width,
                c.height
            )
            .map_err(io)?;
            for p in &c.params {
                write!(w, " {p}").map_err(io)?;
            }
            writeln!(w).map_err(io)?;
        }
        Ok(())
    })?;

    let path = dir.join("images.txt");
    let observations: usize = model
        .images
        .values()
        .map(|im| {
            im.points2d
                .iter()
                .filter(|p| p.point3d_id.is_some())
                .count()
        })
        .sum();
    let mean_obs = observations as f64 / model.images.len().max(1) as f64;
    write_atomic(&path, |w| {
        let io = |e| Error::io(&path, e);
        writeln!(w, "# Image list with two lines of data per image:").map_err(io)?;
        writeln!(
            w,
            "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME"
        )
        .map_err(io)?;
        writeln!(w, "#   POINTS2D[] as (X, Y, POINT3D_ID)").map_err(io)?;
        writeln!(
            w,
            "# Number of images: {}, mean observations per image: {mean_obs}",
            model.images.len()
        )
        .map_err(io)?;
        for im in model.images.values() {
            writeln!(
                w,
                "{} {} {} {}",
                im.image_id,
                pose_text(&im.cam_from_world),
                im.camera_id,
                im.name
            )
            .map_err(io)?;
            let mut first = true;
            for p in &im.points2d {
                if !first {
                    write!(w, " ").map_err(io)?;
                }
                first = false;
                let id = p.point3d_id.map_or(-1, |v| v as i64);
                write!(w, "{} {} {id}", p.xy[0], p.xy[1]).map_err(io)?;
            }
            writeln!(w).map_err(io)?;
        }
        Ok(())
    })?;

    let path = dir.join("points3D.txt");
    let track_total: usize = model.points3d.values().map(|p| p.track.len()).sum();
    let mean_track = track_total as f64 / model.points3d.len().max(1) as f64;
    write_atomic(&path, |w| {
        let io = |e| Error::io(&path, e);
        writeln!(w, "# 3D point list with one line of data per point:").map_err(io)?;
        writeln!(
            w,
            "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)"
        )
        .map_err(io)?;
        writeln!(
            w,
            "# Number of points: {}, mean track length: {mean_track}",
            model.points3d.len()
        )
        .map_err(io)?;
        for p in model.points3d.values() {
            write!(
                w,
                "{} {} {} {} {} {} {} {}",
                p.point3d_id, p.xyz.x, p.xyz.y, p.xyz.z, p.rgb[0], p.rgb[1], p.rgb[2], p.error
            )
            .map_err(io)?;
            for e in &p.track {
                write!(w, " {} {}", e.image_id, e.point2d_idx).map_err(io)?;
            }
            writeln!(w).map_err(io)?;
        }
        Ok(())
    })
}
