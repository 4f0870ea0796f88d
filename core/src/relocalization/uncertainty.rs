//! How well a PnP pose is determined by its inliers: the first-order covariance of the camera
//! centre, `sigma_px^2 (J^T J)^-1`, where `J` is the Jacobian of the inliers' reprojections
//! with respect to the camera centre and a rotation increment in the map frame, and `sigma_px`
//! the inliers' own reprojection RMS (with `2n - 6` degrees of freedom).
//!
//! Looking down a corridor, a pose is far less certain along the viewing direction than across
//! it, and a photo of a few close points is less certain than one of many points spread over
//! the image; the inlier count alone sees neither. The largest horizontal standard deviation is
//! what the fusion can use as the fix's position sigma (see `fusion::config`). The covariance
//! only holds what the pixel noise explains: errors of the map's 3-D points that the inliers
//! share (a scale or triangulation bias) are not in it, and with pixel noise near half the
//! inlier threshold the cut-off residuals make it optimistic.

use nalgebra::{Isometry3, Matrix2, Matrix6, Point3, Rotation3, Vector3, Vector6};

use super::camera::QueryCamera;

/// Finite-difference step of the centre (metres) and of the rotation (radians).
const STEP: f64 = 1e-6;

/// Projection of world point `w` by a camera at centre `c` with rotation `world_from_cam`.
fn project(
    camera: &QueryCamera,
    world_from_cam: &Rotation3<f64>,
    c: &Vector3<f64>,
    w: &Point3<f64>,
) -> Option<[f64; 2]> {
    camera.project(&Point3::from(world_from_cam.inverse() * (w.coords - c)))
}

/// The camera of `world_from_cam` perturbed by `d` (centre increment, then a rotation
/// increment applied in the map frame).
fn perturbed(
    world_from_cam: &Rotation3<f64>,
    c: &Vector3<f64>,
    d: &Vector6<f64>,
) -> (Rotation3<f64>, Vector3<f64>) {
    let dc = Vector3::new(d[0], d[1], d[2]);
    let dr = Rotation3::from_scaled_axis(Vector3::new(d[3], d[4], d[5]));
    (dr * world_from_cam, c + dc)
}

/// The 6x6 covariance of (centre x, y, z, rotation increment x, y, z) of `cam_from_world`
/// given the inlier correspondences `world[i]` seen at `image[i]`, `i` in `inliers`. `None`
/// with fewer than four usable inliers or a degenerate geometry.
pub fn pose_covariance(
    cam_from_world: &Isometry3<f64>,
    world: &[Point3<f64>],
    image: &[[f64; 2]],
    inliers: &[usize],
    camera: &QueryCamera,
) -> Option<Matrix6<f64>> {
    let world_from_cam = cam_from_world.rotation.inverse().to_rotation_matrix();
    let c = cam_from_world.inverse().translation.vector;
    let mut h = Matrix6::zeros();
    let mut sq = 0.0;
    let mut n = 0usize;
    for &i in inliers {
        let (Some(w), Some(px)) = (world.get(i), image.get(i)) else {
            continue;
        };
        let Some(p) = project(camera, &world_from_cam, &c, w) else {
            continue;
        };
        let mut j = nalgebra::Matrix2x6::zeros();
        let mut ok = true;
        for k in 0..6 {
            let mut d = Vector6::zeros();
            d[k] = STEP;
            let (rp, cp) = perturbed(&world_from_cam, &c, &d);
            let (rm, cm) = perturbed(&world_from_cam, &c, &(-d));
            match (project(camera, &rp, &cp, w), project(camera, &rm, &cm, w)) {
                (Some(a), Some(b)) => {
                    j[(0, k)] = (a[0] - b[0]) / (2.0 * STEP);
                    j[(1, k)] = (a[1] - b[1]) / (2.0 * STEP);
                }
                _ => ok = false,
            }
        }
        if !ok {
            continue;
        }
        h += j.transpose() * j;
        sq += (p[0] - px[0]).powi(2) + (p[1] - px[1]).powi(2);
        n += 1;
    }
    if n < 4 {
        return None;
    }
    let dof = (2 * n).saturating_sub(6).max(1) as f64;
    let sigma2 = sq / dof;
    // A rank-deficient J^T J (all inliers on one ray, say) inverts to numerical noise.
    let eig = h.symmetric_eigenvalues();
    let (lo, hi) = (eig.min(), eig.max());
    if lo.is_nan() || hi.is_nan() || lo <= hi * 1e-12 {
        return None;
    }
    let cov = h.try_inverse()? * sigma2;
    cov.iter().all(|v| v.is_finite()).then_some(cov)
}

/// The largest standard deviation of the camera centre in the horizontal map plane (x, y),
/// in map units, from a [`pose_covariance`].
pub fn horizontal_sigma(cov: &Matrix6<f64>) -> f64 {
    let m: Matrix2<f64> = cov.fixed_view::<2, 2>(0, 0).into_owned();
    let (a, b, d) = (m[(0, 0)], 0.5 * (m[(0, 1)] + m[(1, 0)]), m[(1, 1)]);
    let mean = 0.5 * (a + d);
    let spread = (0.25 * (a - d).powi(2) + b * b).sqrt();
    (mean + spread).max(0.0).sqrt()
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;
    use crate::relocalization::{solve_pnp, PnpConfig};
    use nalgebra::{Translation3, UnitQuaternion};

    fn cam_from_centre(world_from_cam: &Rotation3<f64>, centre: &Vector3<f64>) -> Isometry3<f64> {
        let r = world_from_cam.inverse();
        Isometry3::from_parts(
            Translation3::from(-(r * centre)),
            UnitQuaternion::from_rotation_matrix(&r),
        )
    }

    fn rnd(s: &mut u64) -> f64 {
        *s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*s >> 11) as f64 / (1u64 << 53) as f64
    }

    /// A camera at the origin looking along +x (camera z = world x, y down = world -z).
    fn along_x() -> Rotation3<f64> {
        Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[
            -Vector3::y(),
            -Vector3::z(),
            Vector3::x(),
        ]))
    }

    /// A true pose, its points, their noisy pixels and the camera.
    type Scene = (Isometry3<f64>, Vec<Point3<f64>>, Vec<[f64; 2]>, QueryCamera);

    /// Points in front of the camera at depths `near..far`, seen with Gaussian-ish pixel noise.
    fn scene(near: f64, far: f64, n: usize, noise_px: f64, seed: u64) -> Scene {
        let camera = QueryCamera::pinhole(640, 480, 500.0, 500.0, 320.0, 240.0);
        let pose = cam_from_centre(&along_x(), &Vector3::new(1.0, 2.0, 1.5));
        let mut s = seed;
        let (mut world, mut image) = (Vec::new(), Vec::new());
        for _ in 0..n {
            let z = near + (far - near) * rnd(&mut s);
            let cam = Point3::new((rnd(&mut s) - 0.5) * z, (rnd(&mut s) - 0.5) * 0.7 * z, z);
            let mut px = camera.project(&cam).unwrap();
            // Sum of uniforms: zero mean, sd = noise_px.
            for v in &mut px {
                *v += noise_px * (rnd(&mut s) + rnd(&mut s) + rnd(&mut s) - 1.5) * 2.0;
            }
            world.push(pose.inverse() * cam);
            image.push(px);
        }
        (pose, world, image, camera)
    }

    #[test]
    fn predicts_the_spread_of_repeated_pnp_solutions() {
        // 40 noise draws (2 px) of one scene: the spread of the PnP centres matches the sigma.
        let (mut xs, mut predicted) = (Vec::new(), Vec::new());
        for seed in 0..40 {
            let (truth, world, image, camera) = scene(3.0, 25.0, 150, 2.0, 100 + seed);
            // A threshold well above the noise: at 4 px, 2 px noise is cut off and the
            // inlier set leans towards the RANSAC pose (the spread is then 1.8x the sigma).
            let wide = PnpConfig {
                max_error_px: 12.0,
                ..PnpConfig::default()
            };
            let pose = solve_pnp(&world, &image, None, &camera, &wide)
                .unwrap()
                .unwrap();
            let cov = pose_covariance(&pose.cam_from_world, &world, &image, &pose.inliers, &camera)
                .unwrap();
            let c = pose.cam_from_world.inverse().translation.vector;
            let t = truth.inverse().translation.vector;
            xs.push(c.x - t.x);
            predicted.push(cov[(0, 0)].sqrt());
        }
        let n = xs.len() as f64;
        let spread = (xs.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
        let mean_predicted = predicted.iter().sum::<f64>() / n;
        let ratio = spread / mean_predicted;
        assert!(
            (0.7..1.4).contains(&ratio),
            "spread {spread}, predicted {mean_predicted}"
        );
    }

    #[test]
    fn grows_with_depth_and_noise_and_shrinks_with_points() {
        // Deep scene: the sigma is dominated by the along-view (x) direction.
        let (pose, world, image, camera) = scene(5.0, 40.0, 200, 1.0, 3);
        let all: Vec<usize> = (0..world.len()).collect();
        let cov = pose_covariance(&pose, &world, &image, &all, &camera).unwrap();
        assert!(cov[(0, 0)] > 2.0 * cov[(1, 1)], "{cov}");
        let deep = horizontal_sigma(&cov);
        assert!((deep - cov[(0, 0)].sqrt()).abs() < 0.2 * deep, "{deep}");
        // More noise, larger sigma, in proportion.
        let (pose2, world2, image2, _) = scene(5.0, 40.0, 200, 2.0, 3);
        let noisy =
            horizontal_sigma(&pose_covariance(&pose2, &world2, &image2, &all, &camera).unwrap());
        assert!((noisy / deep - 2.0).abs() < 0.3, "{noisy} vs {deep}");
        // Close points pin the centre much better than far ones.
        let (pose3, world3, image3, _) = scene(1.0, 4.0, 200, 1.0, 3);
        let near =
            horizontal_sigma(&pose_covariance(&pose3, &world3, &image3, &all, &camera).unwrap());
        assert!(near < 0.3 * deep, "{near} vs {deep}");
        // Four times the points, half the sigma.
        let (pose4, world4, image4, _) = scene(5.0, 40.0, 800, 1.0, 3);
        let all4: Vec<usize> = (0..world4.len()).collect();
        let many =
            horizontal_sigma(&pose_covariance(&pose4, &world4, &image4, &all4, &camera).unwrap());
        assert!((many / deep - 0.5).abs() < 0.15, "{many} vs {deep}");
    }

    #[test]
    fn too_few_or_degenerate_inliers_give_none() {
        let (pose, world, image, camera) = scene(2.0, 10.0, 20, 1.0, 5);
        assert!(pose_covariance(&pose, &world, &image, &[0, 1, 2], &camera).is_none());
        // Indices out of range are skipped, not a panic.
        assert!(pose_covariance(&pose, &world, &image, &[100, 101, 102, 103], &camera).is_none());
        // Every inlier the same point: singular.
        let same = vec![world[0]; 10];
        let px = vec![image[0]; 10];
        let idx: Vec<usize> = (0..10).collect();
        assert!(pose_covariance(&pose, &same, &px, &idx, &camera).is_none());
    }
}
