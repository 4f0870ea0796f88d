//! Metric scale, gravity and the world frame of a COLMAP model from its triangulated tags.
//!
//! - Scale (metres per model unit): every edge of every accepted tag gives a ratio
//!   `size / edge`; the estimate is the Huber M-estimate of those ratios (started at their
//!   median, `δ = 1.345 σ` with `σ = 1.4826 MAD`, iteratively reweighted), so a badly
//!   triangulated tag cannot pull it. Residuals per tag are reported relative to it.
//! - Gravity ("up", model frame): tags hang on vertical walls, so their normals are horizontal
//!   and up is the direction most orthogonal to all of them (the smallest eigenvector of
//!   `Σ n nᵀ`), usable when the normals span enough directions; its sign, and the fallback
//!   when tags cannot say, come from the database cameras: up = −mean image y axis (image down)
//!   of the cameras in the model frame (exact for level cameras; a camera pitched by θ adds a
//!   horizontal part that averages out over a loop, not along a straight corridor).
//! - World frame with surveyed tags (`--tags`): Umeyama similarity of the triangulated corners
//!   onto the surveyed ones, robust: the best single-tag hypothesis (most corners within the
//!   inlier threshold), then iterative refits on the inliers with threshold
//!   `max(min_threshold, 3 · 1.4826 · median residual)`.

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Matrix3, Rotation3, Unit, Vector3};
use serde::{Deserialize, Serialize};

use reloc_pdr_core::geometry::{umeyama, Similarity, SimilarityJson};
use reloc_pdr_core::stats::median;
use reloc_pdr_core::{Error, Result};

use super::reference::ReferenceTag;
use super::triangulate::TriangulatedTag;

/// Scale residual of one tag.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TagScale {
    /// Tag id.
    pub id: u32,
    /// Tag size used, metres.
    pub size_m: f64,
    /// Mean of this tag's 4 edge ratios, metres per model unit.
    pub scale: f64,
    /// `scale / estimate − 1`.
    pub relative_residual: f64,
    /// Largest edge deviation within the tag, relative to the estimate.
    pub max_edge_residual: f64,
}

/// The metric scale of a model from tag edges.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScaleEstimate {
    /// Metres per model unit.
    pub metres_per_unit: f64,
    /// Edges used.
    pub edges: usize,
    /// Robust relative spread of the edge ratios (1.4826 MAD / estimate).
    pub relative_spread: f64,
    /// Per tag.
    pub tags: Vec<TagScale>,
}

/// Huber M-estimate of location, started at the median; also returns `1.4826 MAD`.
pub fn huber_location(values: &[f64]) -> (f64, f64) {
    let mut v = values.to_vec();
    let mut mu = median(&mut v);
    let mut dev: Vec<f64> = values.iter().map(|x| (x - mu).abs()).collect();
    let sigma = 1.4826 * median(&mut dev);
    if sigma.is_nan() || sigma <= 0.0 {
        return (mu, 0.0);
    }
    let delta = 1.345 * sigma;
    for _ in 0..50 {
        let (mut sw, mut swx) = (0.0, 0.0);
        for &x in values {
            let r = (x - mu).abs();
            let w = if r <= delta { 1.0 } else { delta / r };
            sw += w;
            swx += w * x;
        }
        let next = swx / sw;
        if (next - mu).abs() < 1e-15 * mu.abs().max(1.0) {
            mu = next;
            break;
        }
        mu = next;
    }
    (mu, sigma)
}

/// Scale from tag edges; `size_of(id)` gives each tag's size in metres (`None`: tag left out).
///
/// # Errors
/// [`Error::Config`] when no tag has a size.
pub fn estimate_scale(
    tags: &[TriangulatedTag],
    size_of: impl Fn(u32) -> Option<f64>,
) -> Result<ScaleEstimate> {
    let mut ratios = Vec::new();
    let mut used = Vec::new();
    for t in tags {
        let Some(size) = size_of(t.id) else { continue };
        let r: Vec<f64> = t.edges.iter().map(|e| size / e).collect();
        ratios.extend_from_slice(&r);
        used.push((t.id, size, r));
    }
    if ratios.is_empty() {
        return Err(Error::Config(
            "no triangulated tag with a known size: metric scale unknown".into(),
        ));
    }
    let (s, sigma) = huber_location(&ratios);
    let per_tag = used
        .into_iter()
        .map(|(id, size, r)| {
            let mean = r.iter().sum::<f64>() / 4.0;
            TagScale {
                id,
                size_m: size,
                scale: mean,
                relative_residual: mean / s - 1.0,
                max_edge_residual: r.iter().map(|x| (x / s - 1.0).abs()).fold(0.0, f64::max),
            }
        })
        .collect();
    Ok(ScaleEstimate {
        metres_per_unit: s,
        edges: ratios.len(),
        relative_spread: sigma / s,
        tags: per_tag,
    })
}

/// Where the gravity estimate came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum GravitySource {
    /// Tag normals (sign from the cameras).
    TagNormals,
    /// Mean image-down direction of the cameras.
    Cameras,
}

/// The up direction in the model frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GravityEstimate {
    /// Unit up vector, model frame.
    pub up: [f64; 3],
    /// Which estimate `up` is.
    pub source: GravitySource,
    /// Up from the cameras alone.
    pub up_cameras: [f64; 3],
    /// Up from the tag normals, when they span enough directions.
    pub up_tags: Option<[f64; 3]>,
    /// Angle between the two, degrees.
    pub tags_vs_cameras_deg: Option<f64>,
    /// Tags whose normals were used.
    pub tags_used: usize,
}

impl GravityEstimate {
    /// `up` as a vector.
    pub fn up_vector(&self) -> Vector3<f64> {
        Vector3::from(self.up)
    }
}

fn angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    (a.dot(b) / (a.norm() * b.norm()))
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

/// Minimum ratio of the middle to the largest eigenvalue of `Σ n nᵀ` for the tag normals to
/// fix a vertical (normals spanning about 15 degrees or more).
const MIN_NORMAL_SPREAD: f64 = 0.07;

/// Up direction from tag normals and camera poses (`cam_from_world` of the database images).
///
/// # Errors
/// [`Error::Config`] without cameras.
pub fn estimate_gravity(
    tags: &[TriangulatedTag],
    cam_from_world: &[Isometry3<f64>],
) -> Result<GravityEstimate> {
    if cam_from_world.is_empty() {
        return Err(Error::Config("gravity needs at least one camera".into()));
    }
    let down: Vector3<f64> = cam_from_world
        .iter()
        .map(|p| p.rotation.inverse() * Vector3::y())
        .sum();
    let up_cam = if down.norm() > 1e-9 {
        -down.normalize()
    } else {
        return Err(Error::Config(
            "camera image-down directions cancel out: no gravity".into(),
        ));
    };
    let mut m = Matrix3::<f64>::zeros();
    for t in tags {
        let n = Vector3::from(t.normal);
        m += n * n.transpose();
    }
    let mut up_tags = None;
    if tags.len() >= 2 {
        let eig = m.symmetric_eigen();
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
        let (mid, max) = (eig.eigenvalues[order[1]], eig.eigenvalues[order[2]]);
        if max > 0.0 && mid / max >= MIN_NORMAL_SPREAD {
            let mut u: Vector3<f64> = eig.eigenvectors.column(order[0]).into_owned().normalize();
            if u.dot(&up_cam) < 0.0 {
                u = -u;
            }
            up_tags = Some(u);
        }
    }
    let (up, source) = match up_tags {
        Some(u) => (u, GravitySource::TagNormals),
        None => (up_cam, GravitySource::Cameras),
    };
    Ok(GravityEstimate {
        up: [up.x, up.y, up.z],
        source,
        up_cameras: [up_cam.x, up_cam.y, up_cam.z],
        up_tags: up_tags.map(|u| [u.x, u.y, u.z]),
        tags_vs_cameras_deg: up_tags.map(|u| angle_deg(&u, &up_cam)),
        tags_used: if up_tags.is_some() { tags.len() } else { 0 },
    })
}

/// The rotation taking `up` (model frame) onto +z.
pub fn rotation_up_to_z(up: &Vector3<f64>) -> Rotation3<f64> {
    let u = up.normalize();
    Rotation3::rotation_between(&u, &Vector3::z()).unwrap_or_else(|| {
        // Anti-parallel: half a turn about x.
        Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::x()), std::f64::consts::PI)
    })
}

/// Angle in degrees between the estimated up (model frame) and the true one
/// (`world_from_model⁻¹ · z`).
pub fn gravity_error_deg(up: &Vector3<f64>, true_world_from_model: &Similarity) -> f64 {
    let true_up = true_world_from_model.rotation.transpose() * Vector3::z();
    angle_deg(up, &true_up)
}

/// Residual of one corner after the world fit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CornerResidual {
    /// Tag id.
    pub id: u32,
    /// Corner index (detector order).
    pub corner: u8,
    /// Distance from the surveyed corner after the fit, metres.
    pub residual_m: f64,
    /// Used in the final fit.
    pub inlier: bool,
}

/// Settings of the robust world fit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WorldFitConfig {
    /// Smallest inlier threshold, metres.
    pub min_threshold_m: f64,
    /// Refit iterations.
    pub iterations: usize,
}

impl Default for WorldFitConfig {
    fn default() -> Self {
        Self {
            min_threshold_m: 0.05,
            iterations: 10,
        }
    }
}

/// The similarity `world_from_model` fitted on surveyed tags.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WorldFit {
    /// `world_from_model` (`world_from_colmap`).
    pub world_from_model: SimilarityJson,
    /// RMS residual over the inlier corners, metres.
    pub rms_m: f64,
    /// Largest inlier residual, metres.
    pub max_m: f64,
    /// Inlier threshold of the final fit, metres.
    pub threshold_m: f64,
    /// Tags matched by id between the map and the survey.
    pub tags_matched: usize,
    /// Corners used.
    pub inliers: usize,
    /// Corners rejected.
    pub outliers: usize,
    /// Every matched corner.
    pub corners: Vec<CornerResidual>,
}

impl WorldFit {
    /// The transform.
    pub fn similarity(&self) -> Similarity {
        Similarity::from_json(&self.world_from_model)
    }
}

/// Robust Umeyama fit of `world_from_model` on the tags present in both lists (by id).
///
/// # Errors
/// [`Error::Config`] when fewer than one tag matches, or the fit degenerates.
pub fn fit_world_from_model(
    tags: &[TriangulatedTag],
    reference: &[ReferenceTag],
    config: &WorldFitConfig,
) -> Result<WorldFit> {
    let by_id: BTreeMap<u32, &ReferenceTag> = reference.iter().map(|r| (r.id, r)).collect();
    let mut src = Vec::new();
    let mut dst = Vec::new();
    let mut labels = Vec::new();
    let mut matched = 0;
    for t in tags {
        let Some(r) = by_id.get(&t.id) else { continue };
        matched += 1;
        for k in 0..4 {
            src.push(t.corner(k).coords);
            dst.push(r.corner(k).coords);
            labels.push((t.id, k as u8));
        }
    }
    if matched == 0 {
        return Err(Error::Config(
            "no triangulated tag is listed in the tag reference file".into(),
        ));
    }
    let fit = |idx: &[usize]| -> Result<Similarity> {
        let s: Vec<_> = idx.iter().map(|&i| src[i]).collect();
        let d: Vec<_> = idx.iter().map(|&i| dst[i]).collect();
        umeyama(&s, &d, 3, true).map_err(|e| Error::Config(format!("tag world fit: {e}")))
    };
    let residuals = |sim: &Similarity| -> Vec<f64> {
        src.iter()
            .zip(&dst)
            .map(|(s, d)| (sim.apply(s) - d).norm())
            .collect()
    };
    // Hypotheses: each tag alone (4 corners), keep the one with most inliers.
    let mut best: Option<(usize, f64, Similarity)> = None;
    for start in (0..src.len()).step_by(4) {
        let Ok(sim) = fit(&(start..start + 4).collect::<Vec<_>>()) else {
            continue;
        };
        let res = residuals(&sim);
        let inl = res.iter().filter(|&&r| r <= config.min_threshold_m).count();
        let cost: f64 = res.iter().map(|r| r.min(config.min_threshold_m)).sum();
        if best
            .as_ref()
            .is_none_or(|(bi, bc, _)| inl > *bi || (inl == *bi && cost < *bc))
        {
            best = Some((inl, cost, sim));
        }
    }
    let mut sim = match best {
        Some((_, _, s)) => s,
        None => fit(&(0..src.len()).collect::<Vec<_>>())?,
    };
    let mut inliers: Vec<usize> = Vec::new();
    let mut threshold = config.min_threshold_m;
    for _ in 0..config.iterations.max(1) {
        let res = residuals(&sim);
        let mut sorted: Vec<f64> = inliers.iter().map(|&i| res[i]).collect();
        if !sorted.is_empty() {
            threshold = (3.0 * 1.4826 * median(&mut sorted)).max(config.min_threshold_m);
        }
        let next: Vec<usize> = (0..src.len()).filter(|&i| res[i] <= threshold).collect();
        if next.len() < 3 {
            break;
        }
        let changed = next != inliers;
        inliers = next;
        sim = fit(&inliers)?;
        if !changed {
            break;
        }
    }
    if inliers.len() < 3 {
        inliers = (0..src.len()).collect();
        sim = fit(&inliers)?;
    }
    let res = residuals(&sim);
    let in_set: std::collections::BTreeSet<usize> = inliers.iter().copied().collect();
    let n_in = inliers.len();
    let rms = (inliers.iter().map(|&i| res[i] * res[i]).sum::<f64>() / n_in as f64).sqrt();
    let max = inliers.iter().map(|&i| res[i]).fold(0.0, f64::max);
    Ok(WorldFit {
        world_from_model: sim.to_json(),
        rms_m: rms,
        max_m: max,
        threshold_m: threshold,
        tags_matched: matched,
        inliers: n_in,
        outliers: src.len() - n_in,
        corners: labels
            .iter()
            .enumerate()
            .map(|(i, &(id, corner))| CornerResidual {
                id,
                corner,
                residual_m: res[i],
                inlier: in_set.contains(&i),
            })
            .collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Translation3, UnitQuaternion};

    fn tag(id: u32, corners: [Point3<f64>; 4]) -> TriangulatedTag {
        let edges = [0, 1, 2, 3].map(|k| (corners[(k + 1) % 4] - corners[k]).norm());
        let n = (corners[1] - corners[0])
            .cross(&(corners[3] - corners[0]))
            .normalize();
        TriangulatedTag {
            id,
            corners: corners.map(|c| [c.x, c.y, c.z]),
            edges,
            normal: [n.x, n.y, n.z],
            views: vec![],
            rms_px: 0.0,
            max_ray_angle_deg: 10.0,
        }
    }

    fn world_tags() -> Vec<ReferenceTag> {
        // Tags on walls facing several directions, upright, 0.16 m.
        (0..6)
            .map(|i| {
                let yaw = i as f64 * 1.1;
                let n = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
                let c = Point3::new(4.0 * yaw.cos(), 3.0 * yaw.sin(), 1.5);
                let right = (-n).cross(&Vector3::z());
                let (r, u) = (right * 0.08, Vector3::z() * 0.08);
                let cs = [c - r - u, c + r - u, c + r + u, c - r + u];
                ReferenceTag {
                    id: i + 10,
                    size_m: 0.16,
                    center: [c.x, c.y, c.z],
                    normal: [n.x, n.y, n.z],
                    corners: cs.map(|p| [p.x, p.y, p.z]),
                }
            })
            .collect()
    }

    fn truth() -> Similarity {
        Similarity::new(
            2.5,
            Rotation3::from_euler_angles(0.4, -1.0, 2.0),
            Vector3::new(10.0, -3.0, 7.0),
        )
    }

    fn model_tags() -> Vec<TriangulatedTag> {
        let inv = truth().inverse();
        world_tags()
            .iter()
            .map(|r| tag(r.id, [0, 1, 2, 3].map(|k| inv.apply_point(&r.corner(k)))))
            .collect()
    }

    #[test]
    fn scale_is_recovered_and_an_outlier_tag_does_not_move_it() {
        let mut tags = model_tags();
        let s = estimate_scale(&tags, |_| Some(0.16)).expect("scale");
        assert!(
            (s.metres_per_unit - 2.5).abs() < 1e-9,
            "{}",
            s.metres_per_unit
        );
        // One tag 30 % too large.
        let c = tags[0].center();
        let big: [Point3<f64>; 4] = [0, 1, 2, 3].map(|k| c + (tags[0].corner(k) - c) * 1.3);
        tags[0] = tag(tags[0].id, big);
        let s = estimate_scale(&tags, |_| Some(0.16)).expect("scale");
        assert!(
            (s.metres_per_unit / 2.5 - 1.0).abs() < 0.01,
            "{}",
            s.metres_per_unit
        );
        let worst = s
            .tags
            .iter()
            .map(|t| t.relative_residual.abs())
            .fold(0.0, f64::max);
        assert!(worst > 0.2, "the outlier shows in the per-tag residuals");
        assert!(estimate_scale(&tags, |_| None).is_err());
    }

    #[test]
    fn gravity_from_tag_normals_and_cameras() {
        let tags = model_tags();
        let inv = truth().inverse();
        // Cameras pitched 5 degrees down, all looking the same way (a straight corridor).
        let pitch = Rotation3::from_euler_angles(-90f64.to_radians() - 0.087, 0.0, 0.0);
        let world_from_cam = UnitQuaternion::from_rotation_matrix(&pitch);
        let model_from_world = UnitQuaternion::from_rotation_matrix(&inv.rotation3());
        let cam_from_model = (model_from_world * world_from_cam).inverse();
        let poses = vec![Isometry3::from_parts(Translation3::identity(), cam_from_model); 3];
        let g = estimate_gravity(&tags, &poses).expect("gravity");
        assert_eq!(g.source, GravitySource::TagNormals);
        assert!(gravity_error_deg(&g.up_vector(), &truth()) < 1e-6);
        let cam_err = gravity_error_deg(&Vector3::from(g.up_cameras), &truth());
        assert!((cam_err - 5.0).abs() < 0.2, "camera-only error {cam_err}");
        // One tag only: the cameras decide.
        let g = estimate_gravity(&tags[..1], &poses).expect("gravity");
        assert_eq!(g.source, GravitySource::Cameras);
        // Rotating up onto z.
        let r = rotation_up_to_z(&Vector3::new(0.0, 0.0, -1.0));
        assert!((r * Vector3::new(0.0, 0.0, -1.0) - Vector3::z()).norm() < 1e-12);
    }

    #[test]
    fn world_fit_recovers_the_similarity_and_rejects_a_bad_tag() {
        let mut tags = model_tags();
        // Tag 11 misplaced by 0.5 m in the model.
        let shift = truth().inverse().rotation * Vector3::new(0.2, 0.0, 0.0);
        let moved: [Point3<f64>; 4] = [0, 1, 2, 3].map(|k| tags[1].corner(k) + shift);
        tags[1] = tag(tags[1].id, moved);
        let fit =
            fit_world_from_model(&tags, &world_tags(), &WorldFitConfig::default()).expect("fit");
        let s = fit.similarity();
        assert!((s.scale - 2.5).abs() < 1e-6, "scale {}", s.scale);
        assert!((s.translation - truth().translation).norm() < 1e-6);
        assert_eq!(fit.outliers, 4, "{:?}", fit.corners);
        assert!(fit.corners.iter().filter(|c| !c.inlier).all(|c| c.id == 11));
        assert!(fit.rms_m < 1e-6);
        assert_eq!(fit.tags_matched, 6);
        let none: Vec<ReferenceTag> = vec![];
        assert!(fit_world_from_model(&tags, &none, &WorldFitConfig::default()).is_err());
    }
}
