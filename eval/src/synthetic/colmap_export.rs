//! COLMAP text export of the mapping capture, as a real SfM run would give it: in an unknown
//! frame (a random similarity of the world), with poses that drift slowly along the path and
//! carry per-frame noise, intrinsics that are off, and 3-D points triangulated from noisy
//! keypoints through those wrong poses and intrinsics. (`scripts/colmap_sfm.sh` runs a real
//! COLMAP reconstruction of the mapping images instead.)
//!
//! - Frame: `world = scale · R · colmap + t` with log-uniform scale in
//!   [[`MIN_SCALE`], [`MAX_SCALE`]], a uniformly random rotation and a translation uniform in
//!   ±[`MAX_TRANSLATION`] per axis. A camera's `cam_from_colmap` is its (noisy)
//!   `cam_from_world` composed with that similarity, with the translation divided by the scale
//!   (the model's own unit).
//! - Pose error: each camera's world pose is perturbed before export by a slowly varying drift
//!   (random walks of position and axis-angle rotation over the frames, σ at the end of the path
//!   `pose_drift_m`, `pose_drift_deg` per axis; defaults 5 cm and 0.3°) and by independent
//!   per-frame noise (σ = `pose_noise_m`, `pose_noise_deg`; defaults 1 cm and 0.1°).
//! - Intrinsics: focal lengths off by a relative ε with |ε| uniform in `focal_error` (default
//!   0.5-1 %) and random sign, principal point off by `N(0, principal_point_error_px)` (1 px).
//! - Points: each mapping image casts `points_per_image` rays on a jittered grid; a static
//!   surface hit is kept if it is also visible (in frame, not occluded, occluders at that
//!   image's time) in at least one of the [`TRACK_WINDOW`] neighbouring images on each side.
//!   Its observations are the exact projections through the true poses plus Gaussian keypoint
//!   noise ([`KEYPOINT_NOISE_PX`]). The exported point is triangulated from those keypoints
//!   through the exported poses and intrinsics (least-squares ray intersection); points with a
//!   triangulation angle below [`MIN_TRIANGULATION_DEG`] or a mean reprojection error above
//!   [`MAX_REPROJECTION_PX`] are dropped, as COLMAP's triangulator would. `ERROR` is the mean
//!   reprojection error through the exported poses and intrinsics.

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;

use reloc_pdr_maps::colmap::{
    Camera, CameraModel, Image, Point2D, Point3D, Reconstruction, TrackElement,
};

use reloc_pdr_core::geometry::Similarity;

use super::camera::Intrinsics;
use super::mapping::MappingFrame;
use super::scene::{Occluder, Scene};
use super::world::MappingSpec;

/// Smallest random scale of the COLMAP frame.
pub const MIN_SCALE: f64 = 0.2;
/// Largest random scale of the COLMAP frame.
pub const MAX_SCALE: f64 = 5.0;
/// Largest random translation per axis, world metres.
pub const MAX_TRANSLATION: f64 = 50.0;
/// Neighbouring images (each side) searched for further observations of a point.
pub const TRACK_WINDOW: usize = 8;
/// Standard deviation of the keypoint position noise, pixels.
pub const KEYPOINT_NOISE_PX: f64 = 0.3;
/// Visibility test: allowed difference between the ray hit and the point distance, metres,
/// plus this fraction of the distance.
const VISIBILITY_TOL_M: f64 = 0.01;
const VISIBILITY_TOL_REL: f64 = 0.002;
/// Longest distance at which a surface point is sampled, metres.
const MAX_POINT_DISTANCE_M: f64 = 40.0;

/// A random similarity `world_from_colmap` (see the module docs).
pub fn random_similarity(rng: &mut ChaCha8Rng) -> Similarity {
    let scale = (rng.random_range(MIN_SCALE.ln()..MAX_SCALE.ln())).exp();
    // Uniform rotation: a normalised 4-D Gaussian quaternion.
    let q = nalgebra::Quaternion::new(gauss(rng), gauss(rng), gauss(rng), gauss(rng));
    let rotation = UnitQuaternion::from_quaternion(q).to_rotation_matrix();
    let translation = Vector3::new(
        rng.random_range(-MAX_TRANSLATION..MAX_TRANSLATION),
        rng.random_range(-MAX_TRANSLATION..MAX_TRANSLATION),
        rng.random_range(-MAX_TRANSLATION..MAX_TRANSLATION),
    );
    Similarity::new(scale, rotation, translation)
}

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    rng.sample(StandardNormal)
}

/// `cam_from_colmap` of a camera with pose `world_from_cam`, for `world = sim(colmap)`.
pub fn cam_from_colmap(
    world_from_cam: &Isometry3<f64>,
    world_from_colmap: &Similarity,
) -> Isometry3<f64> {
    let cam_from_world = world_from_cam.inverse();
    let r = cam_from_world.rotation
        * UnitQuaternion::from_rotation_matrix(&world_from_colmap.rotation3());
    let t = (cam_from_world.rotation * world_from_colmap.translation
        + cam_from_world.translation.vector)
        / world_from_colmap.scale;
    Isometry3::from_parts(Translation3::from(t), r)
}

/// The COLMAP camera of the synthetic intrinsics (PINHOLE without distortion, else OPENCV).
pub fn colmap_camera(k: &Intrinsics) -> Camera {
    let (model, params) = if k.k1 == 0.0 {
        (CameraModel::Pinhole, vec![k.fx, k.fy, k.cx, k.cy])
    } else {
        (
            CameraModel::Opencv,
            vec![k.fx, k.fy, k.cx, k.cy, k.k1, 0.0, 0.0, 0.0],
        )
    };
    Camera {
        camera_id: 1,
        model,
        width: k.width,
        height: k.height,
        params,
    }
}

struct Candidate {
    rgb: [u8; 3],
    observations: Vec<(usize, [f64; 2])>,
}

fn visible(
    scene: &Scene,
    frame: &MappingFrame,
    occluders: &[Occluder],
    k: &Intrinsics,
    x: &Point3<f64>,
) -> Option<[f64; 2]> {
    let cam_from_world = frame.world_from_cam.inverse();
    let uv = k.project(&(cam_from_world * x).coords)?;
    if !k.contains(uv) {
        return None;
    }
    let o = Point3::from(frame.world_from_cam.translation.vector);
    let dist = (x - o).norm();
    let d = (x - o) / dist;
    let hit = scene.cast(&o, &d, dist + 1.0, occluders)?;
    (hit.is_static && (hit.t - dist).abs() < VISIBILITY_TOL_M + VISIBILITY_TOL_REL * dist)
        .then_some(uv)
}

fn candidates_of(
    scene: &Scene,
    frames: &[MappingFrame],
    occluders_of: &[Vec<Occluder>],
    i: usize,
    k: &Intrinsics,
    per_image: usize,
    seed: u64,
) -> Vec<Candidate> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ (i as u64).wrapping_mul(0x2545_F491_4F6C_DD1D));
    let aspect = k.width as f64 / k.height as f64;
    let rows = ((per_image as f64 / aspect).sqrt().ceil() as usize).max(1);
    let cols = ((per_image as f64 / rows as f64).ceil() as usize).max(1);
    let frame = &frames[i];
    let o = Point3::from(frame.world_from_cam.translation.vector);
    let occluders = &occluders_of[i];
    let mut out = Vec::new();
    for r in 0..rows {
        for c in 0..cols {
            let u = (c as f64 + rng.random_range(0.05..0.95)) * k.width as f64 / cols as f64;
            let v = (r as f64 + rng.random_range(0.05..0.95)) * k.height as f64 / rows as f64;
            let d = frame.world_from_cam.rotation * k.unproject(u, v);
            let Some(hit) = scene.cast(&o, &d, MAX_POINT_DISTANCE_M, occluders) else {
                continue;
            };
            if !hit.is_static {
                continue;
            }
            let x = o + d * hit.t;
            let (albedo, _) = scene.textures[hit.texture as usize].sample(hit.uv[0], hit.uv[1]);
            let rgb = albedo.map(|a| (a.clamp(0.0, 1.0) * 255.0).round() as u8);
            let lo = i.saturating_sub(TRACK_WINDOW);
            let hi = (i + TRACK_WINDOW).min(frames.len() - 1);
            let observations: Vec<(usize, [f64; 2])> = (lo..=hi)
                .filter_map(|j| {
                    if j == i {
                        Some((j, [u, v]))
                    } else {
                        visible(scene, &frames[j], &occluders_of[j], k, &x).map(|uv| (j, uv))
                    }
                })
                .collect();
            if observations.len() >= 2 {
                out.push(Candidate { rgb, observations });
            }
        }
    }
    out
}

/// What the export got wrong, by construction (truth, for `scenario.json` and tests).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ExportErrors {
    /// The intrinsics written to `cameras.txt` (the true ones are the renderer's).
    pub intrinsics: Intrinsics,
    /// Relative focal-length error, `fx_exported / fx_true − 1`.
    pub focal_error: f64,
    /// Principal-point error (exported − true), pixels.
    pub principal_point_error_px: [f64; 2],
    /// Points dropped: too small a triangulation angle, behind a camera or reprojection error
    /// above [`MAX_REPROJECTION_PX`].
    pub dropped_points: usize,
}

/// Smallest largest angle between the rays of a point's observations, degrees (COLMAP's
/// triangulator default is 1.5°).
pub const MIN_TRIANGULATION_DEG: f64 = 1.5;
/// Largest mean reprojection error of a kept point, pixels (COLMAP's default filter: 4 px).
pub const MAX_REPROJECTION_PX: f64 = 4.0;

/// The exported (wrong) camera poses `world_from_cam`: each true pose composed with a slowly
/// varying drift (random walks of the position and the rotation over the frames, whose
/// standard deviation at the last frame is `pose_drift_m` / `pose_drift_deg` per axis) and an
/// independent per-frame error (σ = `pose_noise_m`, `pose_noise_deg`).
pub fn exported_poses(
    frames: &[MappingFrame],
    spec: &MappingSpec,
    rng: &mut ChaCha8Rng,
) -> Vec<Isometry3<f64>> {
    let steps = frames.len().saturating_sub(1).max(1) as f64;
    let (dp, dr) = (
        spec.pose_drift_m / steps.sqrt(),
        spec.pose_drift_deg.to_radians() / steps.sqrt(),
    );
    let mut drift_p = Vector3::zeros();
    let mut drift_r = Vector3::zeros();
    frames
        .iter()
        .enumerate()
        .map(|(i, f)| {
            if i > 0 {
                drift_p += Vector3::new(gauss(rng), gauss(rng), gauss(rng)) * dp;
                drift_r += Vector3::new(gauss(rng), gauss(rng), gauss(rng)) * dr;
            }
            let axis = Vector3::new(gauss(rng), gauss(rng), gauss(rng))
                * spec.pose_noise_deg.to_radians()
                + drift_r;
            let dt = Vector3::new(gauss(rng), gauss(rng), gauss(rng)) * spec.pose_noise_m + drift_p;
            let rot = UnitQuaternion::from_scaled_axis(axis) * f.world_from_cam.rotation;
            Isometry3::from_parts(
                Translation3::from(f.world_from_cam.translation.vector + dt),
                rot,
            )
        })
        .collect()
}

/// The exported intrinsics: focal lengths scaled by `1 + ε` (|ε| uniform in
/// `spec.focal_error`, random sign), principal point shifted by `N(0, principal_point_error_px)`.
pub fn exported_intrinsics(k: &Intrinsics, spec: &MappingSpec, rng: &mut ChaCha8Rng) -> Intrinsics {
    let [lo, hi] = spec.focal_error;
    let size = if hi > lo {
        rng.random_range(lo..hi)
    } else {
        lo
    };
    let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
    let eps = sign * size;
    Intrinsics {
        fx: k.fx * (1.0 + eps),
        fy: k.fy * (1.0 + eps),
        cx: k.cx + spec.principal_point_error_px * gauss(rng),
        cy: k.cy + spec.principal_point_error_px * gauss(rng),
        ..*k
    }
}

/// Triangulates a point from observations `(pixel, world_from_cam)` through intrinsics `k`:
/// the point closest to all rays (least squares). `None` when the largest angle between rays is
/// below [`MIN_TRIANGULATION_DEG`] or the point lies behind a camera.
pub fn triangulate(k: &Intrinsics, obs: &[([f64; 2], Isometry3<f64>)]) -> Option<Point3<f64>> {
    let rays: Vec<(Vector3<f64>, Vector3<f64>)> = obs
        .iter()
        .map(|(uv, pose)| {
            (
                pose.translation.vector,
                pose.rotation * k.unproject(uv[0], uv[1]),
            )
        })
        .collect();
    let min_cos = MIN_TRIANGULATION_DEG.to_radians().cos();
    let wide = rays
        .iter()
        .enumerate()
        .any(|(i, a)| rays[i + 1..].iter().any(|b| a.1.dot(&b.1) < min_cos));
    if !wide {
        return None;
    }
    let mut a = nalgebra::Matrix3::zeros();
    let mut b = Vector3::zeros();
    for (o, d) in &rays {
        let p = nalgebra::Matrix3::identity() - d * d.transpose();
        a += p;
        b += p * o;
    }
    let x = a.lu().solve(&b)?;
    let in_front = obs
        .iter()
        .all(|(_, pose)| (pose.inverse() * Point3::from(x)).z > 0.0);
    in_front.then_some(Point3::from(x))
}

/// Builds the COLMAP model of the mapping frames (image `i` is id `i + 1`, named
/// `names[i]`) in the frame `world_from_colmap`, as an SfM run would: poses with drift and
/// noise ([`exported_poses`]), intrinsics off ([`exported_intrinsics`]), and 3-D points
/// triangulated ([`triangulate`]) from the noisy keypoints through those exported poses and
/// intrinsics (the surface points only decide what is seen where). Randomness from `seed`.
#[allow(clippy::too_many_arguments)]
pub fn export_mapping(
    scene: &Scene,
    frames: &[MappingFrame],
    names: &[String],
    k: &Intrinsics,
    spec: &MappingSpec,
    world_from_colmap: &Similarity,
    seed: u64,
) -> (Reconstruction, ExportErrors) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let colmap_from_world = world_from_colmap.inverse();
    let noisy = exported_poses(frames, spec, &mut rng);
    let k_out = exported_intrinsics(k, spec, &mut rng);
    let mut model = Reconstruction::default();
    model.cameras.insert(1, colmap_camera(&k_out));
    let cams: Vec<Isometry3<f64>> = noisy
        .iter()
        .map(|p| cam_from_colmap(p, world_from_colmap))
        .collect();
    for (i, cam) in cams.iter().enumerate() {
        let id = i as u32 + 1;
        model.images.insert(
            id,
            Image {
                image_id: id,
                cam_from_world: *cam,
                camera_id: 1,
                name: names[i].clone(),
                points2d: Vec::new(),
            },
        );
    }
    let occluders_of: Vec<Vec<Occluder>> = frames
        .iter()
        .map(|f| scene.occluders_at(Some(f.t)))
        .collect();
    let per_frame: Vec<Vec<Candidate>> = (0..frames.len())
        .into_par_iter()
        .map(|i| {
            candidates_of(
                scene,
                frames,
                &occluders_of,
                i,
                k,
                spec.points_per_image,
                seed,
            )
        })
        .collect();
    let mut next_id = 1u64;
    let mut dropped = 0usize;
    for cand in per_frame.into_iter().flatten() {
        let observed: Vec<(usize, [f64; 2])> = cand
            .observations
            .iter()
            .map(|(j, uv)| {
                (
                    *j,
                    [
                        uv[0] + KEYPOINT_NOISE_PX * gauss(&mut rng),
                        uv[1] + KEYPOINT_NOISE_PX * gauss(&mut rng),
                    ],
                )
            })
            .collect();
        let rays: Vec<([f64; 2], Isometry3<f64>)> =
            observed.iter().map(|(j, uv)| (*uv, noisy[*j])).collect();
        let Some(xw) = triangulate(&k_out, &rays) else {
            dropped += 1;
            continue;
        };
        let xc = colmap_from_world.apply_point(&xw);
        let mut err_sum = 0.0;
        for (j, uv) in &observed {
            match k_out.project(&(cams[*j] * xc).coords) {
                Some(p) => err_sum += (p[0] - uv[0]).hypot(p[1] - uv[1]),
                None => err_sum = f64::INFINITY,
            }
        }
        let error = err_sum / observed.len().max(1) as f64;
        if error.is_nan() || error > MAX_REPROJECTION_PX {
            dropped += 1;
            continue;
        }
        let mut track = Vec::with_capacity(observed.len());
        for (j, uv) in &observed {
            let Some(image) = model.images.get_mut(&(*j as u32 + 1)) else {
                continue;
            };
            track.push(TrackElement {
                image_id: image.image_id,
                point2d_idx: image.points2d.len() as u32,
            });
            image.points2d.push(Point2D {
                xy: *uv,
                point3d_id: Some(next_id),
            });
        }
        model.points3d.insert(
            next_id,
            Point3D {
                point3d_id: next_id,
                xyz: xc,
                rgb: cand.rgb,
                error,
                track,
            },
        );
        next_id += 1;
    }
    let errors = ExportErrors {
        intrinsics: k_out,
        focal_error: k_out.fx / k.fx - 1.0,
        principal_point_error_px: [k_out.cx - k.cx, k_out.cy - k.cy],
        dropped_points: dropped,
    };
    (model, errors)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn triangulation_recovers_a_point_and_refuses_a_narrow_baseline() {
        let k = Intrinsics::from_hfov(640, 480, 60.0, -0.02);
        let x = Point3::new(5.0, 1.0, 1.2);
        let look = |c: Point3<f64>| {
            crate::synthetic::camera::world_from_cam_looking(c, (x.y - c.y).atan2(x.x - c.x), 0.0)
        };
        let obs = |c: Point3<f64>| {
            let pose = look(c);
            let uv = k.project(&(pose.inverse() * x).coords).expect("front");
            (uv, pose)
        };
        let wide = [
            obs(Point3::new(0.0, 0.0, 1.4)),
            obs(Point3::new(0.5, 0.6, 1.4)),
        ];
        let got = triangulate(&k, &wide).expect("wide baseline");
        assert!((got - x).norm() < 1e-6, "{got}");
        let narrow = [
            obs(Point3::new(0.0, 0.0, 1.4)),
            obs(Point3::new(0.01, 0.0, 1.4)),
        ];
        assert!(triangulate(&k, &narrow).is_none());
    }

    #[test]
    fn similarity_inverse_and_camera_transfer() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let sim = random_similarity(&mut rng);
        let x = Point3::new(1.0, -2.0, 0.5);
        let back = sim.apply_point(&sim.inverse().apply_point(&x));
        assert!((back - x).norm() < 1e-9);
        // A camera at (3, 1, 1.4) looking towards the test point (6, 2, 1), tilted a little.
        let world_from_cam = crate::synthetic::camera::world_from_cam_looking(
            Point3::new(3.0, 1.0, 1.4),
            (1.0f64).atan2(3.0) + 0.1,
            0.15,
        );
        let k = Intrinsics::from_hfov(640, 480, 60.0, 0.0);
        let p_world = Point3::new(6.0, 2.0, 1.0);
        let expect = k
            .project(&(world_from_cam.inverse() * p_world).coords)
            .expect("front");
        let c = cam_from_colmap(&world_from_cam, &sim);
        let got = k
            .project(&(c * sim.inverse().apply_point(&p_world)).coords)
            .expect("front");
        assert!((expect[0] - got[0]).abs() < 1e-6 && (expect[1] - got[1]).abs() < 1e-6);
        // The camera centre maps back to the world through the similarity.
        let centre = Point3::from(c.inverse().translation.vector);
        assert!(
            (sim.apply_point(&centre) - Point3::from(world_from_cam.translation.vector)).norm()
                < 1e-9
        );
    }
}
