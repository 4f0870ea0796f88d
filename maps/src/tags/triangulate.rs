//! Triangulation of tag corners over the database images that see a tag, with the known
//! (COLMAP) poses: linear DLT for a start, then Gauss-Newton on the reprojection error.
//!
//! Views carry *normalised* image coordinates (undistorted, `x = X/Z, y = Y/Z` in the camera
//! frame) so that any camera model works: the caller unprojects the detector's pixels with its
//! camera model. Reprojection residuals are reported in pixels as `focal_px ×` the normalised
//! residual (exact for pinhole cameras, first-order for distorted ones).

use nalgebra::{Isometry3, Matrix3, Matrix4, Point3, Vector3};
use serde::{Deserialize, Serialize};

/// One view of a tag: the image's pose and the tag's 4 corners in normalised coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TagView {
    /// COLMAP image id.
    pub image_id: u32,
    /// The image's pose (COLMAP `cam_from_world`, the model frame).
    pub cam_from_world: Isometry3<f64>,
    /// Corners in detector order, normalised undistorted coordinates.
    pub corners: [[f64; 2]; 4],
    /// Focal length in pixels (to express residuals in pixels).
    pub focal_px: f64,
}

/// Residuals of one view of a triangulated tag.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ViewResidual {
    /// COLMAP image id.
    pub image_id: u32,
    /// RMS over the 4 corners, pixels.
    pub rms_px: f64,
    /// Largest corner residual, pixels.
    pub max_px: f64,
}

/// A tag whose corners were triangulated in the model (COLMAP) frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TriangulatedTag {
    /// Tag id.
    pub id: u32,
    /// Corners in detector order, model frame.
    pub corners: [[f64; 3]; 4],
    /// Edge lengths `|c1-c0|, |c2-c1|, |c3-c2|, |c0-c3|`, model units.
    pub edges: [f64; 4],
    /// Unit normal out of the tag's face (towards the cameras), model frame.
    pub normal: [f64; 3],
    /// Residuals per view.
    pub views: Vec<ViewResidual>,
    /// RMS over all views and corners, pixels.
    pub rms_px: f64,
    /// Largest angle between two rays to the tag centre, degrees.
    pub max_ray_angle_deg: f64,
}

impl TriangulatedTag {
    /// Corner `k` as a point.
    pub fn corner(&self, k: usize) -> Point3<f64> {
        Point3::from(self.corners[k])
    }

    /// Centre (mean of the corners).
    pub fn center(&self) -> Point3<f64> {
        let s = (0..4).fold(Vector3::zeros(), |a, k| a + self.corner(k).coords);
        Point3::from(s / 4.0)
    }
}

/// Why a tag was not triangulated.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SkippedTag {
    /// Tag id.
    pub id: u32,
    /// Number of views.
    pub views: usize,
    /// Reason.
    pub reason: String,
}

/// Acceptance thresholds of a triangulated tag.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TriangulationConfig {
    /// Minimum number of views.
    pub min_views: usize,
    /// Minimum largest ray angle between two views, degrees (baseline).
    pub min_ray_angle_deg: f64,
    /// Maximum RMS reprojection error over all views, pixels.
    pub max_rms_px: f64,
    /// Gauss-Newton iterations per corner.
    pub iterations: usize,
}

impl Default for TriangulationConfig {
    fn default() -> Self {
        Self {
            min_views: 2,
            min_ray_angle_deg: 2.0,
            max_rms_px: 2.0,
            iterations: 10,
        }
    }
}

/// Linear triangulation (DLT) of one point from `(cam_from_world, normalised xy)` pairs:
/// the smallest eigenvector of `AᵀA`. `None` when fewer than 2 views or the point comes out at
/// infinity.
pub fn triangulate_dlt(obs: &[(Isometry3<f64>, [f64; 2])]) -> Option<Point3<f64>> {
    if obs.len() < 2 {
        return None;
    }
    let mut ata = Matrix4::<f64>::zeros();
    for (pose, xy) in obs {
        let p = pose.to_homogeneous();
        let r0 = p.row(0).transpose();
        let r1 = p.row(1).transpose();
        let r2 = p.row(2).transpose();
        for row in [r2 * xy[0] - r0, r2 * xy[1] - r1] {
            ata += row * row.transpose();
        }
    }
    let eig = ata.symmetric_eigen();
    let i = eig.eigenvalues.imin();
    let x = eig.eigenvectors.column(i);
    if x[3].abs() < 1e-12 {
        return None;
    }
    Some(Point3::new(x[0] / x[3], x[1] / x[3], x[2] / x[3]))
}

/// Gauss-Newton refinement of one point on the normalised reprojection error. `None` when the
/// point falls behind a camera.
pub fn refine_point(
    obs: &[(Isometry3<f64>, [f64; 2])],
    start: Point3<f64>,
    iterations: usize,
) -> Option<Point3<f64>> {
    let mut x = start;
    for _ in 0..iterations {
        let mut jtj = Matrix3::<f64>::zeros();
        let mut jtr = Vector3::<f64>::zeros();
        for (pose, xy) in obs {
            let p = pose * x;
            if p.z <= 1e-9 {
                return None;
            }
            let iz = 1.0 / p.z;
            let r = [p.x * iz - xy[0], p.y * iz - xy[1]];
            let rot = pose.rotation.to_rotation_matrix();
            let ju = Vector3::new(iz, 0.0, -p.x * iz * iz);
            let jv = Vector3::new(0.0, iz, -p.y * iz * iz);
            let gu = rot.matrix().transpose() * ju;
            let gv = rot.matrix().transpose() * jv;
            jtj += gu * gu.transpose() + gv * gv.transpose();
            jtr += gu * r[0] + gv * r[1];
        }
        let Some(step) = jtj.try_inverse().map(|m| -(m * jtr)) else {
            break;
        };
        x += step;
        if step.norm() < 1e-12 * (1.0 + x.coords.norm()) {
            break;
        }
    }
    obs.iter().all(|(pose, _)| (pose * x).z > 0.0).then_some(x)
}

fn ray_angle_deg(views: &[TagView], target: &Point3<f64>) -> f64 {
    let dirs: Vec<Vector3<f64>> = views
        .iter()
        .map(|v| {
            let c = v.cam_from_world.inverse() * Point3::origin();
            (target - c).normalize()
        })
        .collect();
    let mut best = 0.0f64;
    for i in 0..dirs.len() {
        for j in i + 1..dirs.len() {
            best = best.max(dirs[i].dot(&dirs[j]).clamp(-1.0, 1.0).acos());
        }
    }
    best.to_degrees()
}

/// Triangulates the 4 corners of tag `id` from its views.
///
/// # Errors
/// A [`SkippedTag`] saying why (too few views, small baseline, behind a camera, large
/// residuals).
pub fn triangulate_tag(
    id: u32,
    views: &[TagView],
    config: &TriangulationConfig,
) -> Result<TriangulatedTag, SkippedTag> {
    let skip = |reason: String| SkippedTag {
        id,
        views: views.len(),
        reason,
    };
    if views.len() < config.min_views.max(2) {
        return Err(skip(format!(
            "seen in {} image(s), needs {}",
            views.len(),
            config.min_views.max(2)
        )));
    }
    let mut corners = [Point3::origin(); 4];
    for (k, corner) in corners.iter_mut().enumerate() {
        let obs: Vec<(Isometry3<f64>, [f64; 2])> = views
            .iter()
            .map(|v| (v.cam_from_world, v.corners[k]))
            .collect();
        let start = triangulate_dlt(&obs).ok_or_else(|| skip("degenerate DLT".into()))?;
        *corner = refine_point(&obs, start, config.iterations)
            .ok_or_else(|| skip(format!("corner {k} triangulates behind a camera")))?;
    }
    let center = Point3::from(corners.iter().fold(Vector3::zeros(), |a, c| a + c.coords) / 4.0);
    let angle = ray_angle_deg(views, &center);
    if angle < config.min_ray_angle_deg {
        return Err(skip(format!(
            "largest ray angle {angle:.2} deg under {} deg",
            config.min_ray_angle_deg
        )));
    }
    let mut residuals = Vec::with_capacity(views.len());
    let (mut sum2, mut n) = (0.0, 0usize);
    for v in views {
        let (mut s2, mut mx) = (0.0f64, 0.0f64);
        for (k, c) in corners.iter().enumerate() {
            let p = v.cam_from_world * c;
            let du = (p.x / p.z - v.corners[k][0]) * v.focal_px;
            let dv = (p.y / p.z - v.corners[k][1]) * v.focal_px;
            let e2 = du * du + dv * dv;
            s2 += e2;
            mx = mx.max(e2.sqrt());
        }
        sum2 += s2;
        n += 4;
        residuals.push(ViewResidual {
            image_id: v.image_id,
            rms_px: (s2 / 4.0).sqrt(),
            max_px: mx,
        });
    }
    let rms = (sum2 / n as f64).sqrt();
    if rms > config.max_rms_px {
        return Err(skip(format!(
            "RMS reprojection error {rms:.2} px over {} px",
            config.max_rms_px
        )));
    }
    let edges = [0, 1, 2, 3].map(|k| (corners[(k + 1) % 4] - corners[k]).norm());
    // Detector order bl, br, tr, tl: (br - bl) x (tl - bl) points out of the tag's face.
    let mut normal = (corners[1] - corners[0])
        .cross(&(corners[3] - corners[0]))
        .normalize();
    let towards: Vector3<f64> = views
        .iter()
        .map(|v| (v.cam_from_world.inverse() * Point3::origin()) - center)
        .sum();
    if normal.dot(&towards) < 0.0 {
        normal = -normal;
    }
    Ok(TriangulatedTag {
        id,
        corners: corners.map(|c| [c.x, c.y, c.z]),
        edges,
        normal: [normal.x, normal.y, normal.z],
        views: residuals,
        rms_px: rms,
        max_ray_angle_deg: angle,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn look_at(center: Point3<f64>, target: Point3<f64>) -> Isometry3<f64> {
        // Camera z towards the target, y roughly down (world z up).
        let z = (target - center).normalize();
        let x = z.cross(&Vector3::z()).normalize();
        let y = z.cross(&x);
        let r = Matrix3::from_rows(&[x.transpose(), y.transpose(), z.transpose()]);
        let rot = UnitQuaternion::from_matrix(&r);
        Isometry3::from_parts(Translation3::from(-(rot * center.coords)), rot)
    }

    fn project(pose: &Isometry3<f64>, p: &Point3<f64>) -> [f64; 2] {
        let q = pose * p;
        [q.x / q.z, q.y / q.z]
    }

    fn tag_corners() -> [Point3<f64>; 4] {
        // A 0.2 wide tag on the wall x = 3 facing -x: right is +y... detector order.
        let c = Point3::new(3.0, 0.5, 1.5);
        let n = Vector3::new(-1.0, 0.0, 0.0);
        let right = (-n).cross(&Vector3::z());
        let (r, u) = (right * 0.1, Vector3::z() * 0.1);
        [c - r - u, c + r - u, c + r + u, c - r + u]
    }

    fn views(noise: f64) -> Vec<TagView> {
        let corners = tag_corners();
        let target = Point3::new(3.0, 0.5, 1.5);
        (0..5)
            .map(|i| {
                let c = Point3::new(0.0, -1.0 + 0.5 * i as f64, 1.4);
                let pose = look_at(c, target);
                let mut px = corners.map(|p| project(&pose, &p));
                for (k, q) in px.iter_mut().enumerate() {
                    // Deterministic pseudo-noise.
                    q[0] += noise * ((i * 7 + k * 3) as f64).sin() / 500.0;
                    q[1] += noise * ((i * 5 + k * 11) as f64).cos() / 500.0;
                }
                TagView {
                    image_id: i as u32 + 1,
                    cam_from_world: pose,
                    corners: px,
                    focal_px: 500.0,
                }
            })
            .collect()
    }

    #[test]
    fn exact_projections_triangulate_exactly() {
        let t = triangulate_tag(4, &views(0.0), &TriangulationConfig::default()).expect("tag");
        for (k, c) in tag_corners().iter().enumerate() {
            assert!((t.corner(k) - c).norm() < 1e-9, "corner {k}");
        }
        assert!(t.edges.iter().all(|e| (e - 0.2).abs() < 1e-9));
        assert!(t.rms_px < 1e-6);
        assert!((t.normal[0] + 1.0).abs() < 1e-9, "normal {:?}", t.normal);
        assert_eq!(t.views.len(), 5);
    }

    #[test]
    fn noisy_projections_stay_close_and_report_residuals() {
        let t = triangulate_tag(4, &views(0.5), &TriangulationConfig::default()).expect("tag");
        for (k, c) in tag_corners().iter().enumerate() {
            assert!(
                (t.corner(k) - c).norm() < 1.5e-2,
                "corner {k}: {}",
                (t.corner(k) - c).norm()
            );
        }
        assert!(t.rms_px > 0.05 && t.rms_px < 0.6, "rms {}", t.rms_px);
        assert!(t.views.iter().all(|v| v.max_px < 1.0));
    }

    #[test]
    fn single_view_and_small_baseline_are_skipped() {
        let v = views(0.0);
        let e = triangulate_tag(4, &v[..1], &TriangulationConfig::default()).expect_err("1 view");
        assert!(e.reason.contains("1 image"), "{}", e.reason);
        let strict = TriangulationConfig {
            min_ray_angle_deg: 80.0,
            ..TriangulationConfig::default()
        };
        let e = triangulate_tag(4, &v, &strict).expect_err("baseline");
        assert!(e.reason.contains("ray angle"), "{}", e.reason);
    }

    #[test]
    fn gauss_newton_improves_a_bad_start() {
        let v = views(0.0);
        let obs: Vec<_> = v.iter().map(|v| (v.cam_from_world, v.corners[2])).collect();
        let truth = tag_corners()[2];
        let x = refine_point(&obs, truth + Vector3::new(0.3, -0.2, 0.1), 20).expect("refined");
        assert!((x - truth).norm() < 1e-8);
    }
}
