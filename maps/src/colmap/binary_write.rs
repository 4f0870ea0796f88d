//! Writing COLMAP binary models in COLMAP's exact little-endian layout (each file atomically).

use std::io::Write;
use std::path::Path;

use nalgebra::Isometry3;

use reloc_pdr_core::io::write_atomic;
use reloc_pdr_core::{Error, Result};

use super::model::{Reconstruction, SensorId};

fn pose(b: &mut Vec<u8>, p: &Isometry3<f64>) {
    let q = p.rotation.into_inner();
    let t = p.translation.vector;
    for v in [q.w, q.i, q.j, q.k, t.x, t.y, t.z] {
        b.extend_from_slice(&v.to_le_bytes());
    }
}

fn sensor(b: &mut Vec<u8>, s: &SensorId) {
    b.extend_from_slice(&s.kind.id().to_le_bytes());
    b.extend_from_slice(&s.id.to_le_bytes());
}

fn len64(n: usize) -> [u8; 8] {
    (n as u64).to_le_bytes()
}

/// The bytes of `cameras.bin`.
pub fn cameras_bin(model: &Reconstruction) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(&len64(model.cameras.len()));
    for c in model.cameras.values() {
        b.extend_from_slice(&c.camera_id.to_le_bytes());
        b.extend_from_slice(&c.model.id().to_le_bytes());
        b.extend_from_slice(&u64::from(c.width).to_le_bytes());
        b.extend_from_slice(&u64::from(c.height).to_le_bytes());
        for p in &c.params {
            b.extend_from_slice(&p.to_le_bytes());
        }
    }
    b
}

/// The bytes of `images.bin`.
pub fn images_bin(model: &Reconstruction) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(&len64(model.images.len()));
    for im in model.images.values() {
        b.extend_from_slice(&im.image_id.to_le_bytes());
        pose(&mut b, &im.cam_from_world);
        b.extend_from_slice(&im.camera_id.to_le_bytes());
        b.extend_from_slice(im.name.as_bytes());
        b.push(0);
        b.extend_from_slice(&len64(im.points2d.len()));
        for p in &im.points2d {
            b.extend_from_slice(&p.xy[0].to_le_bytes());
            b.extend_from_slice(&p.xy[1].to_le_bytes());
            b.extend_from_slice(&p.point3d_id.unwrap_or(u64::MAX).to_le_bytes());
        }
    }
    b
}

/// The bytes of `points3D.bin`.
pub fn points3d_bin(model: &Reconstruction) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(&len64(model.points3d.len()));
    for p in model.points3d.values() {
        b.extend_from_slice(&p.point3d_id.to_le_bytes());
        for v in [p.xyz.x, p.xyz.y, p.xyz.z] {
            b.extend_from_slice(&v.to_le_bytes());
        }
        b.extend_from_slice(&p.rgb);
        b.extend_from_slice(&p.error.to_le_bytes());
        b.extend_from_slice(&len64(p.track.len()));
        for e in &p.track {
            b.extend_from_slice(&e.image_id.to_le_bytes());
            b.extend_from_slice(&e.point2d_idx.to_le_bytes());
        }
    }
    b
}

/// The bytes of `rigs.bin`.
pub fn rigs_bin(model: &Reconstruction) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(&len64(model.rigs.len()));
    for r in model.rigs.values() {
        b.extend_from_slice(&r.rig_id.to_le_bytes());
        let n = r.ref_sensor.map_or(0, |_| 1 + r.sensors.len()) as u32;
        b.extend_from_slice(&n.to_le_bytes());
        if let Some(s) = &r.ref_sensor {
            sensor(&mut b, s);
            for s in &r.sensors {
                sensor(&mut b, &s.sensor);
                match &s.sensor_from_rig {
                    Some(p) => {
                        b.push(1);
                        pose(&mut b, p);
                    }
                    None => b.push(0),
                }
            }
        }
    }
    b
}

/// The bytes of `frames.bin`.
pub fn frames_bin(model: &Reconstruction) -> Vec<u8> {
    let mut b = Vec::new();
    b.extend_from_slice(&len64(model.frames.len()));
    for f in model.frames.values() {
        b.extend_from_slice(&f.frame_id.to_le_bytes());
        b.extend_from_slice(&f.rig_id.to_le_bytes());
        pose(&mut b, &f.rig_from_world);
        b.extend_from_slice(&(f.data_ids.len() as u32).to_le_bytes());
        for d in &f.data_ids {
            sensor(&mut b, &d.sensor);
            b.extend_from_slice(&d.id.to_le_bytes());
        }
    }
    b
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic(path, |w| w.write_all(bytes).map_err(|e| Error::io(path, e)))
}

/// Writes `cameras.bin`, `images.bin`, `points3D.bin` into `dir` (created if missing), and
/// `rigs.bin`, `frames.bin` when the model has rigs or frames (COLMAP 3.12+ layout).
pub fn write_binary(dir: &Path, model: &Reconstruction) -> Result<()> {
    write_file(&dir.join("cameras.bin"), &cameras_bin(model))?;
    write_file(&dir.join("images.bin"), &images_bin(model))?;
    write_file(&dir.join("points3D.bin"), &points3d_bin(model))?;
    if !model.rigs.is_empty() || !model.frames.is_empty() {
        write_file(&dir.join("rigs.bin"), &rigs_bin(model))?;
        write_file(&dir.join("frames.bin"), &frames_bin(model))?;
    }
    Ok(())
}
