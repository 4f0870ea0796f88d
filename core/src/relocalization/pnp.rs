//! Absolute pose from 2-D/3-D correspondences: OpenCV's `solvePnPRansac` with the AP3P
//! minimal solver (on the correspondences of the most similar descriptors when
//! [`PnpConfig::ransac_points`] caps them), the inliers of its pose among all correspondences,
//! Levenberg-Marquardt refinement (`solvePnPRefineLM`) on those, and the inliers counted again
//! through the refined pose, with the centre's uncertainty from their geometry.

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use opencv::core::{Mat, Point2d, Point3d, TermCriteria, Vector};
use opencv::prelude::*;

use super::camera::QueryCamera;
use super::config::PnpConfig;
use super::uncertainty::{horizontal_sigma, pose_covariance};
use crate::{Error, Result};

/// A PnP solution.
#[derive(Debug, Clone, PartialEq)]
pub struct PnpPose {
    /// Map-frame points into the camera frame.
    pub cam_from_world: Isometry3<f64>,
    /// Indices of the inlier correspondences (through the refined pose).
    pub inliers: Vec<usize>,
    /// Largest horizontal standard deviation of the camera centre from the inliers' geometry
    /// and reprojection noise, map units ([`super::uncertainty`]); `None` when degenerate.
    pub position_sigma: Option<f64>,
}

/// Rounds of refinement on the inliers of the previous pose at most.
const REFINE_ROUNDS: usize = 4;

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

/// The correspondences RANSAC samples from: all, or the `config.ransac_points` of highest
/// `similarity` (ties: lower index first), in index order.
fn ransac_subset(similarity: Option<&[f32]>, n: usize, config: &PnpConfig) -> Vec<usize> {
    match (similarity, config.ransac_points) {
        (Some(s), Some(m)) if n > m => {
            let mut order: Vec<usize> = (0..n).collect();
            order.sort_by(|&a, &b| s[b].total_cmp(&s[a]).then(a.cmp(&b)));
            order.truncate(m);
            order.sort_unstable();
            order
        }
        _ => (0..n).collect(),
    }
}

/// The correspondences `indices` as OpenCV's object and image points.
fn cv_points(
    world: &[Point3<f64>],
    image: &[[f64; 2]],
    indices: &[usize],
) -> (Vector<Point3d>, Vector<Point2d>) {
    let obj = indices
        .iter()
        .map(|&i| Point3d::new(world[i].x, world[i].y, world[i].z))
        .collect();
    let img = indices
        .iter()
        .map(|&i| Point2d::new(image[i][0], image[i][1]))
        .collect();
    (obj, img)
}

fn pose_of(rvec: &Mat, tvec: &Mat) -> Result<Option<Isometry3<f64>>> {
    let r = vec3(rvec)?;
    let t = vec3(tvec)?;
    if !(r.iter().chain(t.iter()).all(|v| v.is_finite())) {
        return Ok(None);
    }
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_scaled_axis(r));
    Ok(Some(Isometry3::from_parts(Translation3::from(t), rot)))
}

/// The camera pose from `world[i]` seen at pixel `image[i]`; `similarity[i]` (descriptor
/// similarity of the match, higher is better) chooses RANSAC's sample set when
/// `config.ransac_points` caps it. `None` when there are too few correspondences, RANSAC finds
/// no model, or fewer than `config.min_inliers` survive.
///
/// # Errors
/// [`Error::Config`] for slices of different lengths; [`Error::OpenCv`] when OpenCV fails.
pub fn solve_pnp(
    world: &[Point3<f64>],
    image: &[[f64; 2]],
    similarity: Option<&[f32]>,
    camera: &QueryCamera,
    config: &PnpConfig,
) -> Result<Option<PnpPose>> {
    if world.len() != image.len() || similarity.is_some_and(|s| s.len() != world.len()) {
        return Err(Error::Config(format!(
            "PnP: {} 3-D points, {} image points, {} similarities",
            world.len(),
            image.len(),
            similarity.map_or(world.len(), <[f32]>::len)
        )));
    }
    if world.len() < config.min_correspondences.max(4) {
        return Ok(None);
    }
    let subset = ransac_subset(similarity, world.len(), config);
    let (obj, img) = cv_points(world, image, &subset);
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
    let Some(ransac_pose) = pose_of(&rvec, &tvec)? else {
        return Ok(None);
    };
    // Refine on the inliers among all correspondences, not only the sampled ones, and again on
    // the inliers of the refined pose until they settle: the RANSAC pose's own inlier set
    // leans towards that (minimal-sample) pose.
    let criteria = TermCriteria::new(
        opencv::core::TermCriteria_COUNT + opencv::core::TermCriteria_EPS,
        20,
        f64::EPSILON,
    )
    .map_err(cv)?;
    let mut support = inliers_of(&ransac_pose, world, image, camera, config.max_error_px);
    let mut pose = ransac_pose;
    for _ in 0..REFINE_ROUNDS {
        if support.len() < 4 {
            return Ok(None);
        }
        let (sub_obj, sub_img) = cv_points(world, image, &support);
        opencv::calib3d::solve_pnp_refine_lm(
            &sub_obj, &sub_img, &k, &d, &mut rvec, &mut tvec, criteria,
        )
        .map_err(cv)?;
        let Some(refined) = pose_of(&rvec, &tvec)? else {
            return Ok(None);
        };
        pose = refined;
        let again = inliers_of(&pose, world, image, camera, config.max_error_px);
        let settled = again == support;
        support = again;
        if settled {
            break;
        }
    }
    let inliers = support;
    if (inliers.len() as u32) < config.min_inliers {
        return Ok(None);
    }
    let position_sigma =
        pose_covariance(&pose, world, image, &inliers, camera).map(|c| horizontal_sigma(&c));
    Ok(Some(PnpPose {
        cam_from_world: pose,
        inliers,
        position_sigma,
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
        let pose = solve_pnp(&world, &image, None, &camera, &PnpConfig::default())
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
        // 80 % outliers, 30 iterations: RANSAC samples from the 60 most similar (the true
        // matches are the similar ones), and the inliers are counted among all correspondences.
        let mut world2 = world.clone();
        let mut image2 = image.clone();
        for _ in 0..800 {
            world2.push(Point3::new(
                rnd() * 4.0 - 2.0,
                rnd() * 3.0 - 1.5,
                2.0 + rnd() * 6.0,
            ));
            image2.push([rnd() * 640.0, rnd() * 480.0]);
        }
        let sim: Vec<f32> = (0..world2.len())
            .map(|i| if i < 300 && i % 3 != 0 { 0.95 } else { 0.85 })
            .collect();
        let few = PnpConfig {
            iterations: 30,
            ransac_points: Some(60),
            ..PnpConfig::default()
        };
        let pose = solve_pnp(&world2, &image2, Some(&sim), &camera, &few)
            .unwrap()
            .unwrap();
        let dt = (pose.cam_from_world.translation.vector - truth.translation.vector).norm();
        assert!(dt < 1e-3, "{dt} m");
        assert!(pose.inliers.len() >= 200, "{}", pose.inliers.len());
        assert!(solve_pnp(&world2, &image2, Some(&sim[..10]), &camera, &few).is_err());
        // Too few correspondences: no pose, no error.
        assert!(solve_pnp(
            &world[..5],
            &image[..5],
            None,
            &camera,
            &PnpConfig::default()
        )
        .unwrap()
        .is_none());
        assert!(solve_pnp(
            &world[..5],
            &image[..4],
            None,
            &camera,
            &PnpConfig::default()
        )
        .is_err());
    }
}
