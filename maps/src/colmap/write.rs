//! Writing COLMAP text models (atomically, one file at a time).

use std::io::Write;
use std::path::Path;

use reloc_pdr_core::io::write_atomic;
use reloc_pdr_core::{Error, Result};

use super::Reconstruction;

/// Writes `cameras.txt`, `images.txt` and `points3D.txt` into `dir` (created if missing), in
/// the layout of COLMAP's own text export.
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
            let q = im.cam_from_world.rotation.into_inner();
            let t = im.cam_from_world.translation.vector;
            writeln!(
                w,
                "{} {} {} {} {} {} {} {} {} {}",
                im.image_id, q.w, q.i, q.j, q.k, t.x, t.y, t.z, im.camera_id, im.name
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
