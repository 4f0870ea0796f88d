//! Geometric verification of putative matches with the KNOWN poses: the essential matrix of
//! the relative pose is exact, so no RANSAC is needed; a match is kept when its Sampson
//! distance to the epipolar geometry is under a pixel threshold.
//!
//! With `x₁, x₂` normalised homogeneous coordinates, `cam2_from_cam1 = (R, t)` and
//! `E = [t]ₓ R`, the Sampson distance is
//! `(x₂ᵀ E x₁)² / ((E x₁)₀² + (E x₁)₁² + (Eᵀ x₂)₀² + (Eᵀ x₂)₁²)` (squared, normalised units),
//! scaled to pixels by the mean focal length of the two cameras.

use nalgebra::{Matrix3, Vector3};

use super::view::View;

/// Verification settings.
#[derive(Debug, Clone, PartialEq)]
pub struct VerifyConfig {
    /// Largest Sampson distance of an inlier, pixels.
    pub max_epipolar_px: f64,
    /// A pair with fewer inliers is dropped (COLMAP's `min_num_inliers` is 15).
    pub min_inliers: usize,
}

impl Default for VerifyConfig {
    /// 4 px (COLMAP's `max_error` for two-view geometry), 15 inliers.
    fn default() -> Self {
        Self {
            max_epipolar_px: 4.0,
            min_inliers: 15,
        }
    }
}

/// Keeps the matches `(i in image 1, j in image 2)` consistent with the known relative pose.
/// Returns no match at all when fewer than `min_inliers` survive or the cameras coincide.
pub fn verify_with_poses(
    v1: &View<'_>,
    kp1: &[[f32; 2]],
    v2: &View<'_>,
    kp2: &[[f32; 2]],
    matches: &[[u32; 2]],
    config: &VerifyConfig,
) -> Vec<[u32; 2]> {
    let rel = v2.cam_from_world * v1.cam_from_world.inverse();
    let t = rel.translation.vector;
    if t.norm() < 1e-12 {
        return Vec::new();
    }
    let t = t.normalize();
    let tx = Matrix3::new(0.0, -t.z, t.y, t.z, 0.0, -t.x, -t.y, t.x, 0.0);
    let e = tx * rel.rotation.to_rotation_matrix().matrix();
    let focal = 0.5 * (v1.focal() + v2.focal());
    let max_sq = (config.max_epipolar_px / focal).powi(2);
    let kept: Vec<[u32; 2]> = matches
        .iter()
        .copied()
        .filter(|&[i, j]| {
            let (Some(a), Some(b)) = (
                kp1.get(i as usize).and_then(|p| v1.normalized(*p)),
                kp2.get(j as usize).and_then(|p| v2.normalized(*p)),
            ) else {
                return false;
            };
            let x1 = Vector3::new(a.x, a.y, 1.0);
            let x2 = Vector3::new(b.x, b.y, 1.0);
            let ex1 = e * x1;
            let etx2 = e.transpose() * x2;
            let num = x2.dot(&ex1).powi(2);
            let den = ex1.x.powi(2) + ex1.y.powi(2) + etx2.x.powi(2) + etx2.y.powi(2);
            den > 0.0 && num / den <= max_sq
        })
        .collect();
    if kept.len() < config.min_inliers {
        Vec::new()
    } else {
        kept
    }
}
