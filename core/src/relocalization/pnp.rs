//! Absolute pose from 2-D/3-D correspondences: OpenCV's `solvePnPRansac` with the AP3P
//! minimal solver, then Levenberg-Marquardt refinement (`solvePnPRefineLM`) on the inliers, and
//! the inliers counted again through the refined pose.

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use opencv::core::{Mat, Point2d, Point3d, TermCriteria, Vector};
use opencv::prelude::*;

use super::camera::QueryCamera;
use super::config::PnpConfig;
use crate::{Error, Result};

/// A PnP solution.
#[derive(Debug, Clone, PartialEq)]
pub struct PnpPose {
    /// Map-frame points into the camera frame.
    pub cam_from_world: Isometry3<f64>,
    /// Indices of the inlier correspondences (through the refined pose).
    pub inliers: Vec<usize>,
}

fn cv(e: opencv::Error) -> Error {
    Error::OpenCv(e.to_string())
}

fn camera_mats(camera: &QueryCamera) -> Result<(Mat, Mat)> {
    let k = Mat::from_slice_2d(&[
        [camera.fx, 0.0, camera.cx],
        [0.0, camera.fy, camera.cy],
        [0.0, 0.0, 1.0],
    ])
    .map_err(cv)?;
    let d = Mat::from_slice(&camera.dist)
        .map_err(cv)?
        .try_clone()
        .map_err(cv)?;
    Ok((k, d))
}

fn vec3(m: &Mat) -> Result<Vector3<f64>> {
    let v = m.data_typed::<f64>().map_err(cv)?;
    if v.len() != 3 {
        return Err(Error::OpenCv(format!(
            "expected a 3-vector, got {} values",
            v.len()
        )));
    }
    Ok(Vector3::new(v[0], v[1], v[2]))
}

/// Indices of the correspondences that project within `max_error_px` through `pose`.
pub fn inliers_of(
    pose: &Isometry3<f64>,
    world: &[Point3<f64>],
    image: &[[f64; 2]],
    camera: &QueryCamera,
    max_error_px: f64,
) -> Vec<usize> {
    let t2 = max_error_px * max_error_px;
    world
        .iter()
        .zip(image)
        .enumerate()
        .filter_map(|(i, (w, px))| {
            let p = camera.project(&(pose * w))?;
            let e = (p[0] - px[0]).powi(2) + (p[1] - px[1]).powi(2);
            (e <= t2).then_some(i)
        })
        .collect()
}

/// The camera pose from `world[i]` seen at pixel `image[i]`; `None` when there are too few
/// correspondences, RANSAC finds no model, or fewer than `config.min_inliers` survive.
///
/// # Errors
/// [`Error::Config`] for slices of different lengths; [`Error::OpenCv`] when OpenCV fails.
pub fn solve_pnp(
    world: &[Point3<f64>],
    image: &[[f64; 2]],
    camera: &QueryCamera,
    config: &PnpConfig,
) -> Result<Option<PnpPose>> {
    if world.len() != image.len() {
        return Err(Error::Config(format!(
            "PnP: {} 3-D points but {} image points",
            world.len(),
            image.len()
        )));
    }
    if world.len() < config.min_correspondences.max(4) {
        return Ok(None);
    }
    let obj: Vector<Point3d> = world.iter().map(|p| Point3d::new(p.x, p.y, p.z)).collect();
    let img: Vector<Point2d> = image.iter().map(|p| Point2d::new(p[0], p[1])).collect();
    let (k, d) = camera_mats(camera)?;
    let mut rvec = Mat::default();
    let mut tvec = Mat::default();
    let mut inl: Vector<i32> = Vector::new();
    let ok = opencv::calib3d::solve_pnp_ransac(
        &obj,
        &img,
        &k,
        &d,
        &mut rvec,
        &mut tvec,
        false,
        config.iterations,
        config.max_error_px as f32,
        config.confidence,
        &mut inl,
        opencv::calib3d::SOLVEPNP_AP3P,
    )
    .map_err(cv)?;
    if !ok || inl.len() < 4 {
        return Ok(None);
    }
    let sub_obj: Vector<Point3d> = inl
        .iter()
        .map(|i| obj.get(i as usize))
        .collect::<opencv::Result<_>>()
        .map_err(cv)?;
    let sub_img: Vector<Point2d> = inl
        .iter()
        .map(|i| img.get(i as usize))
        .collect::<opencv::Result<_>>()
        .map_err(cv)?;
    let criteria = TermCriteria::new(
        opencv::core::TermCriteria_COUNT + opencv::core::TermCriteria_EPS,
        20,
        f64::EPSILON,
    )
    .map_err(cv)?;
    opencv::calib3d::solve_pnp_refine_lm(
        &sub_obj, &sub_img, &k, &d, &mut rvec, &mut tvec, criteria,
    )
    .map_err(cv)?;
    let r = vec3(&rvec)?;
    let t = vec3(&tvec)?;
    if !(r.iter().chain(t.iter()).all(|v| v.is_finite())) {
        return Ok(None);
    }
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_scaled_axis(r));
    let pose = Isometry3::from_parts(Translation3::from(t), rot);
    let inliers = inliers_of(&pose, world, image, camera, config.max_error_px);
    if (inliers.len() as u32) < config.min_inliers {
        return Ok(None);
    }
    Ok(Some(PnpPose {
        cam_from_world: pose,
        inliers,
    }))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_known_pose_with_outliers() {
        let camera = QueryCamera {
            dist: [-0.03, 0.0, 0.0, 0.0],
            ..QueryCamera::pinhole(640, 480, 490.0, 490.0, 320.0, 240.0)
        };
        let truth = Isometry3::from_parts(
            Translation3::new(0.3, -0.2, 4.0),
            UnitQuaternion::from_euler_angles(0.1, -0.4, 0.2),
        );
        let mut world = Vec::new();
        let mut image = Vec::new();
        let mut s = 7u64;
        let mut rnd = || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (s >> 11) as f64 / (1u64 << 53) as f64
        };
        for i in 0..300 {
            let cam = Point3::new(rnd() * 4.0 - 2.0, rnd() * 3.0 - 1.5, 2.0 + rnd() * 6.0);
            let w = truth.inverse() * cam;
            let mut px = camera.project(&cam).unwrap();
            if i % 3 == 0 {
                px = [rnd() * 640.0, rnd() * 480.0]; // a third are outliers
            }
            world.push(w);
            image.push(px);
        }
        let pose = solve_pnp(&world, &image, &camera, &PnpConfig::default())
            .unwrap()
            .unwrap();
        let dt = (pose.cam_from_world.translation.vector - truth.translation.vector).norm();
        let dr = pose
            .cam_from_world
            .rotation
            .angle_to(&truth.rotation)
            .to_degrees();
        assert!(dt < 1e-3 && dr < 1e-3, "{dt} m, {dr} deg");
        assert!(pose.inliers.len() >= 200, "{}", pose.inliers.len());
        // Too few correspondences: no pose, no error.
        assert!(
            solve_pnp(&world[..5], &image[..5], &camera, &PnpConfig::default())
                .unwrap()
                .is_none()
        );
        assert!(solve_pnp(&world[..5], &image[..4], &camera, &PnpConfig::default()).is_err());
    }
}
