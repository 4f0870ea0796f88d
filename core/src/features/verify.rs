//! Two-view geometric verification of matches: fundamental matrix RANSAC (unknown cameras),
//! essential matrix RANSAC (known intrinsics), both through OpenCV's `calib3d`, and the
//! epipolar check against a known relative pose (map building, where COLMAP gave the poses).
//!
//! OpenCV's RANSAC draws from its default-seeded `cv::RNG`, so results are repeatable.

use nalgebra::{Isometry3, Matrix3, Vector3};
use opencv::core::{Mat, Point2f, Vector};
use opencv::prelude::*;

use super::decode::Keypoint;
use super::matching::Match;
use crate::{Error, Result};

/// Fewest correspondences the 8-point RANSAC is tried on; with fewer nothing is verified.
pub const MIN_POINTS: usize = 8;

/// RANSAC settings. Default: 4 px (COLMAP's two-view geometry default), confidence 0.999,
/// 10 000 iterations.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VerifyConfig {
    /// Largest epipolar (point-to-line / Sampson) error of an inlier, pixels.
    pub max_error_px: f64,
    /// RANSAC confidence.
    pub confidence: f64,
    /// RANSAC iteration cap.
    pub max_iters: i32,
}

impl Default for VerifyConfig {
    fn default() -> Self {
        Self {
            max_error_px: 4.0,
            confidence: 0.999,
            max_iters: 10_000,
        }
    }
}

impl VerifyConfig {
    /// Checks the ranges.
    ///
    /// # Errors
    /// [`Error::Config`] for a non-positive threshold, a confidence outside `(0, 1)` or no
    /// iterations.
    pub fn validate(&self) -> Result<()> {
        let ok = self.max_error_px > 0.0
            && self.confidence > 0.0
            && self.confidence < 1.0
            && self.max_iters >= 1;
        if !ok {
            return Err(Error::Config(format!(
                "verification needs max_error_px > 0, 0 < confidence < 1, max_iters >= 1 (got {self:?})"
            )));
        }
        Ok(())
    }
}

/// The outcome of verifying one image pair.
#[derive(Debug, Clone, PartialEq)]
pub struct Verification {
    /// The matches consistent with the model, in input order.
    pub inliers: Vec<Match>,
    /// The estimated matrix (F in pixels, or E in normalised coordinates); `None` when there
    /// were too few matches or RANSAC found no model.
    pub matrix: Option<Matrix3<f64>>,
}

impl Verification {
    /// Inliers over `matches` (0 when `matches` is 0).
    pub fn inlier_ratio(&self, matches: usize) -> f64 {
        if matches == 0 {
            0.0
        } else {
            self.inliers.len() as f64 / matches as f64
        }
    }

    fn none() -> Self {
        Self {
            inliers: Vec::new(),
            matrix: None,
        }
    }
}

fn cv(e: opencv::Error) -> Error {
    Error::OpenCv(e.to_string())
}

/// The matched keypoint pairs, checking indices.
fn pairs<'k>(
    kp_a: &'k [Keypoint],
    kp_b: &'k [Keypoint],
    matches: &[Match],
) -> Result<Vec<(&'k Keypoint, &'k Keypoint)>> {
    matches
        .iter()
        .map(|m| match (kp_a.get(m.a), kp_b.get(m.b)) {
            (Some(a), Some(b)) => Ok((a, b)),
            _ => Err(Error::Config(format!(
                "match ({}, {}) is out of range for {} and {} keypoints",
                m.a,
                m.b,
                kp_a.len(),
                kp_b.len()
            ))),
        })
        .collect()
}

fn mat3(m: &Mat) -> Result<Option<Matrix3<f64>>> {
    if m.rows() < 3 || m.cols() != 3 {
        return Ok(None);
    }
    let mut out = Matrix3::zeros();
    for r in 0..3 {
        for c in 0..3 {
            out[(r, c)] = *m.at_2d::<f64>(r as i32, c as i32).map_err(cv)?;
        }
    }
    Ok(Some(out))
}

fn inliers_from_mask(mask: &Mat, matches: &[Match]) -> Result<Vec<Match>> {
    if mask.empty() {
        return Ok(Vec::new());
    }
    let flags = mask.data_typed::<u8>().map_err(cv)?;
    Ok(matches
        .iter()
        .zip(flags)
        .filter(|(_, &f)| f != 0)
        .map(|(m, _)| *m)
        .collect())
}

/// Fundamental-matrix RANSAC on pixel coordinates (OpenCV `findFundamentalMat`, `FM_RANSAC`).
///
/// # Errors
/// [`Error::Config`] for indices out of range or a bad config; [`Error::OpenCv`] when OpenCV
/// fails.
pub fn verify_fundamental(
    kp_a: &[Keypoint],
    kp_b: &[Keypoint],
    matches: &[Match],
    config: &VerifyConfig,
) -> Result<Verification> {
    config.validate()?;
    let pts = pairs(kp_a, kp_b, matches)?;
    if pts.len() < MIN_POINTS {
        return Ok(Verification::none());
    }
    let pa: Vector<Point2f> = pts.iter().map(|(a, _)| Point2f::new(a.x, a.y)).collect();
    let pb: Vector<Point2f> = pts.iter().map(|(_, b)| Point2f::new(b.x, b.y)).collect();
    let mut mask = Mat::default();
    let f = opencv::calib3d::find_fundamental_mat(
        &pa,
        &pb,
        opencv::calib3d::FM_RANSAC,
        config.max_error_px,
        config.confidence,
        config.max_iters,
        &mut mask,
    )
    .map_err(cv)?;
    let matrix = mat3(&f)?;
    if matrix.is_none() {
        return Ok(Verification::none());
    }
    Ok(Verification {
        inliers: inliers_from_mask(&mask, matches)?,
        matrix,
    })
}

/// Normalised image coordinates `K^-1 [x, y, 1]`.
fn normalise(k_inv: &Matrix3<f64>, kp: &Keypoint) -> Vector3<f64> {
    k_inv * Vector3::new(f64::from(kp.x), f64::from(kp.y), 1.0)
}

fn inverse(k: &Matrix3<f64>, which: &str) -> Result<Matrix3<f64>> {
    k.try_inverse()
        .ok_or_else(|| Error::Config(format!("camera matrix {which} is singular: {k}")))
}

/// Essential-matrix RANSAC with known intrinsics `k_a`, `k_b` (pixels, COLMAP convention):
/// points are normalised by each camera, the threshold by the mean focal length.
///
/// # Errors
/// As [`verify_fundamental`], and [`Error::Config`] for a singular camera matrix.
pub fn verify_essential(
    kp_a: &[Keypoint],
    kp_b: &[Keypoint],
    matches: &[Match],
    k_a: &Matrix3<f64>,
    k_b: &Matrix3<f64>,
    config: &VerifyConfig,
) -> Result<Verification> {
    config.validate()?;
    let pts = pairs(kp_a, kp_b, matches)?;
    if pts.len() < MIN_POINTS {
        return Ok(Verification::none());
    }
    let (ia, ib) = (inverse(k_a, "a")?, inverse(k_b, "b")?);
    let to_cv = |v: Vector3<f64>| Point2f::new((v.x / v.z) as f32, (v.y / v.z) as f32);
    let pa: Vector<Point2f> = pts.iter().map(|(a, _)| to_cv(normalise(&ia, a))).collect();
    let pb: Vector<Point2f> = pts.iter().map(|(_, b)| to_cv(normalise(&ib, b))).collect();
    let focal = (k_a[(0, 0)] + k_a[(1, 1)] + k_b[(0, 0)] + k_b[(1, 1)]) / 4.0;
    let eye = Mat::eye(3, 3, opencv::core::CV_64F)
        .and_then(|m| m.to_mat())
        .map_err(cv)?;
    let mut mask = Mat::default();
    let e = opencv::calib3d::find_essential_mat(
        &pa,
        &pb,
        &eye,
        opencv::calib3d::RANSAC,
        config.confidence,
        config.max_error_px / focal,
        config.max_iters,
        &mut mask,
    )
    .map_err(cv)?;
    // Several solutions may be stacked (3k x 3): keep the first, as the mask refers to it.
    let matrix = mat3(&e)?;
    if matrix.is_none() {
        return Ok(Verification::none());
    }
    Ok(Verification {
        inliers: inliers_from_mask(&mask, matches)?,
        matrix,
    })
}

/// `[v]x`, the cross-product matrix.
fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// The fundamental matrix (pixels) of two cameras with intrinsics `k_a`, `k_b` and relative
/// pose `cam_b_from_cam_a`: `x_b^T F x_a = 0`.
///
/// # Errors
/// [`Error::Config`] for a singular camera matrix.
pub fn fundamental_from_pose(
    k_a: &Matrix3<f64>,
    k_b: &Matrix3<f64>,
    cam_b_from_cam_a: &Isometry3<f64>,
) -> Result<Matrix3<f64>> {
    let r = cam_b_from_cam_a.rotation.to_rotation_matrix().into_inner();
    let e = skew(&cam_b_from_cam_a.translation.vector) * r;
    Ok(inverse(k_b, "b")?.transpose() * e * inverse(k_a, "a")?)
}

/// Sampson distance (pixels) of the correspondence `a <-> b` under `f`.
pub fn sampson_error(f: &Matrix3<f64>, a: &Keypoint, b: &Keypoint) -> f64 {
    let xa = Vector3::new(f64::from(a.x), f64::from(a.y), 1.0);
    let xb = Vector3::new(f64::from(b.x), f64::from(b.y), 1.0);
    let fa = f * xa;
    let fb = f.transpose() * xb;
    let num = xb.dot(&fa);
    let den = fa.x * fa.x + fa.y * fa.y + fb.x * fb.x + fb.y * fb.y;
    if den <= 0.0 {
        return f64::INFINITY;
    }
    (num * num / den).sqrt()
}

/// The matches consistent with a known relative pose: Sampson error below `max_error_px`.
///
/// # Errors
/// [`Error::Config`] for indices out of range or a singular camera matrix.
pub fn verify_with_pose(
    kp_a: &[Keypoint],
    kp_b: &[Keypoint],
    matches: &[Match],
    k_a: &Matrix3<f64>,
    k_b: &Matrix3<f64>,
    cam_b_from_cam_a: &Isometry3<f64>,
    max_error_px: f64,
) -> Result<Verification> {
    let f = fundamental_from_pose(k_a, k_b, cam_b_from_cam_a)?;
    let pts = pairs(kp_a, kp_b, matches)?;
    let inliers = matches
        .iter()
        .zip(pts)
        .filter(|(_, (a, b))| sampson_error(&f, a, b) < max_error_px)
        .map(|(m, _)| *m)
        .collect();
    Ok(Verification {
        inliers,
        matrix: Some(f),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Translation3, UnitQuaternion};

    type Scene = (
        Vec<Keypoint>,
        Vec<Keypoint>,
        Vec<Match>,
        Matrix3<f64>,
        Isometry3<f64>,
        usize,
    );

    /// A synthetic two-view scene: points in front of both cameras, 20% outliers.
    fn scene() -> Scene {
        let k = Matrix3::new(500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0);
        let b_from_a = Isometry3::from_parts(
            Translation3::new(-0.5, 0.05, 0.1),
            UnitQuaternion::from_euler_angles(0.02, 0.1, -0.03),
        );
        let project = |p: &Point3<f64>| {
            let q = k * p.coords;
            Keypoint {
                x: (q.x / q.z) as f32,
                y: (q.y / q.z) as f32,
                score: 1.0,
            }
        };
        let (mut ka, mut kb, mut m) = (Vec::new(), Vec::new(), Vec::new());
        let mut outliers = 0;
        for i in 0..100 {
            let t = i as f64;
            let p = Point3::new(
                (t * 0.37).sin() * 2.0,
                (t * 0.73).cos() * 1.5,
                4.0 + (t * 0.11).sin() * 2.0,
            );
            let a = project(&p);
            let mut b = project(&(b_from_a * p));
            if i % 5 == 0 {
                b.x += 40.0 + t as f32;
                b.y -= 25.0;
                outliers += 1;
            }
            ka.push(a);
            kb.push(b);
            m.push(Match {
                a: i,
                b: i,
                distance: 0.1,
            });
        }
        (ka, kb, m, k, b_from_a, outliers)
    }

    /// The matches whose true Sampson error is below 1 px (a few shifted "outliers" may
    /// land near their epipolar line and count as inliers).
    fn true_inliers(
        ka: &[Keypoint],
        kb: &[Keypoint],
        m: &[Match],
        k: &Matrix3<f64>,
        pose: &Isometry3<f64>,
    ) -> Vec<usize> {
        let f = fundamental_from_pose(k, k, pose).unwrap();
        m.iter()
            .filter(|m| sampson_error(&f, &ka[m.a], &kb[m.b]) < 1.0)
            .map(|m| m.a)
            .collect()
    }

    #[test]
    fn fundamental_ransac_rejects_outliers() {
        let (ka, kb, m, k, pose, outliers) = scene();
        let truth = true_inliers(&ka, &kb, &m, &k, &pose);
        assert!(truth.len() >= m.len() - outliers && truth.len() < m.len());
        let v = verify_fundamental(
            &ka,
            &kb,
            &m,
            &VerifyConfig {
                max_error_px: 1.0,
                ..Default::default()
            },
        )
        .unwrap();
        let got: Vec<usize> = v.inliers.iter().map(|m| m.a).collect();
        // Every true inlier kept; at most one point classified otherwise (F has 7 dof more
        // freedom than the true pose).
        let missed = truth.iter().filter(|i| !got.contains(i)).count();
        let extra = got.iter().filter(|i| !truth.contains(i)).count();
        assert!(missed + extra <= 1, "missed {missed}, extra {extra}");
        assert!(v.matrix.is_some());
    }

    #[test]
    fn essential_ransac_and_known_pose_agree() {
        let (ka, kb, m, k, pose, _) = scene();
        let truth = true_inliers(&ka, &kb, &m, &k, &pose);
        let cfg = VerifyConfig {
            max_error_px: 1.0,
            ..Default::default()
        };
        let v = verify_essential(&ka, &kb, &m, &k, &k, &cfg).unwrap();
        let got: Vec<usize> = v.inliers.iter().map(|m| m.a).collect();
        assert_eq!(got, truth);
        let p = verify_with_pose(&ka, &kb, &m, &k, &k, &pose, 1.0).unwrap();
        let got: Vec<usize> = p.inliers.iter().map(|m| m.a).collect();
        assert_eq!(got, truth);
        // A wrong pose (camera moving sideways instead) rejects most true matches.
        let wrong = Isometry3::translation(0.0, 0.5, 0.0);
        let w = verify_with_pose(&ka, &kb, &m, &k, &k, &wrong, 1.0).unwrap();
        assert!(w.inliers.len() < 40, "{}", w.inliers.len());
    }

    #[test]
    fn few_matches_and_bad_indices() {
        let (ka, kb, m, _, _, _) = scene();
        let v = verify_fundamental(&ka, &kb, &m[..5], &VerifyConfig::default()).unwrap();
        assert!(v.inliers.is_empty() && v.matrix.is_none());
        let bad = [Match {
            a: 1000,
            b: 0,
            distance: 0.0,
        }];
        assert!(verify_fundamental(&ka, &kb, &bad, &VerifyConfig::default()).is_err());
    }
}
