//! Writers of the scenario files (all atomic): PNG images, `query/images.csv` (`t,file`),
//! `query/steps.csv` (`t,length`), `query/markers.csv` (`t,x,y,id`), and the TUM ground truth.

use std::io::Write;
use std::path::Path;

use image::RgbImage;
use nalgebra::Isometry3;

use reloc_pdr_core::io::write_atomic;
use reloc_pdr_core::trajectory::{write_tum, TumPose};
use reloc_pdr_core::{Error, Result};

/// Writes a PNG image atomically.
pub fn write_png(path: &Path, img: &RgbImage) -> Result<()> {
    // Room for the raw pixels: the encoder's output rarely needs to grow.
    let mut bytes: Vec<u8> = Vec::with_capacity(img.as_raw().len());
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )
    .map_err(|e| Error::invalid(path, format!("PNG encoding failed: {e}")))?;
    write_atomic(path, |w| {
        w.write_all(&bytes).map_err(|e| Error::io(path, e))
    })
}

/// Writes `t,file` rows.
pub fn write_images_csv(path: &Path, rows: &[(f64, String)]) -> Result<()> {
    write_atomic(path, |w| {
        let io = |e| Error::io(path, e);
        writeln!(w, "t,file").map_err(io)?;
        for (t, f) in rows {
            writeln!(w, "{t:.6},{f}").map_err(io)?;
        }
        Ok(())
    })
}

/// Writes the true steps as `t,length` (heel-strike time in seconds, step length in metres).
pub fn write_steps_csv(path: &Path, steps: &[(f64, f64)]) -> Result<()> {
    write_atomic(path, |w| {
        let io = |e| Error::io(path, e);
        writeln!(w, "t,length").map_err(io)?;
        for (t, l) in steps {
            writeln!(w, "{t:.6},{l:.6}").map_err(io)?;
        }
        Ok(())
    })
}

/// A marker pass: time, surveyed position, marker id.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerPass {
    /// Pass time, seconds.
    pub t: f64,
    /// Marker x, metres.
    pub x: f64,
    /// Marker y, metres.
    pub y: f64,
    /// Marker id.
    pub id: usize,
}

/// Writes the marker CSV `t,x,y,id`.
pub fn write_markers_csv(path: &Path, markers: &[MarkerPass]) -> Result<()> {
    write_atomic(path, |w| {
        let io = |e| Error::io(path, e);
        writeln!(w, "t,x,y,id").map_err(io)?;
        for m in markers {
            writeln!(w, "{:.6},{:.6},{:.6},{}", m.t, m.x, m.y, m.id).map_err(io)?;
        }
        Ok(())
    })
}

/// Writes timed poses as TUM (`world_from_body`).
pub fn write_poses_tum(path: &Path, poses: &[(f64, Isometry3<f64>)]) -> Result<()> {
    let tum: Vec<TumPose> = poses
        .iter()
        .map(|(t, p)| TumPose {
            t: *t,
            position: p.translation.vector,
            rotation: p.rotation,
        })
        .collect();
    write_tum(path, &tum)
}
