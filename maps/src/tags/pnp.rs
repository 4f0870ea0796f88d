//! Tags seen one image at a time: the metric pose of a tag of known size in one view
//! (OpenCV's `solvePnP` with `SOLVEPNP_IPPE_SQUARE`), and the scale and world frame of a
//! model from many such sightings.
//!
//! Why not only the triangulated corners ([`super::triangulate`]): a walking capture sees a
//! tag from cameras moving towards it or past it, with ray angles of 1.5-5°. Relative pose
//! errors of 0.1-0.3° between the views (what an SfM export has) then move a triangulated
//! corner by 10-100 % of its depth, and the edge lengths come out several per cent off even
//! when averaged (measured on `tiny` seed 7: −6 % from the refined squares, +1.5 % median
//! edge error from plain DLT even with the TRUE poses). One view of a tag, on the other
//! hand, gives the metric vector from the camera to the tag centre to about 0.5 % when the
//! black square spans 20 px or more (the image position fixes its direction, the tag's
//! apparent size its length): what only the model's camera *centres* (1 cm noise) need to be
//! combined with.
//!
//! With `v_i` the metric vector from camera `i` to the tag centre, rotated into the model
//! frame (`R_iᵀ t_i`), and `C_i` the camera centre (model units):
//! - scale (`--tag-size`): every sighting of tag `k` must reach the same point,
//!   `X_k = C_i + u v_i`, `u` model units per metre. Least squares over `X_k` and `u` has the
//!   closed form `u = −Σ (C_i − C̄_k)·(v_i − v̄_k) / Σ |v_i − v̄_k|²`; outlying sightings are
//!   dropped and the fit repeated.
//! - world frame (`--tags`): the surveyed centre `W_k = s R C_i + R v_i + t` for every
//!   sighting; Gauss-Newton over `(log s, R, t)` from the Umeyama fit of the sightings' tag
//!   centres, with the same outlier rejection. The scale then comes from the whole route
//!   (tens of metres between tags), not from one tag's 16 cm.

use std::collections::BTreeMap;

use nalgebra::{Matrix3, Point3, Rotation3, Vector3};
use opencv::core::{Mat, Point2d, Point3d, Vector};
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

use reloc_pdr_core::geometry::{umeyama, Similarity, SimilarityJson};
use reloc_pdr_core::{Error, Result};

use super::reference::ReferenceTag;
use super::triangulate::TagView;

/// One tag in one image, with its metric pose from the tag size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TagSighting {
    /// Tag id.
    pub id: u32,
    /// Image id.
    pub image_id: u32,
    /// Tag size used, metres.
    pub size_m: f64,
    /// Shortest edge of the black square in the image, pixels.
    pub min_side_px: f64,
    /// Camera centre, model frame.
    pub camera_centre: Point3<f64>,
    /// Metric vector from the camera centre to the tag centre, model-frame axes (`R_iᵀ t`).
    pub to_tag: Vector3<f64>,
    /// The tag's axes in model-frame orientation: columns x (right), y (down), z (into the
    /// wall), from the detector's corner order.
    pub tag_axes: Matrix3<f64>,
}

impl TagSighting {
    /// The tag centre in the model frame for `units_per_metre`.
    pub fn tag_centre(&self, units_per_metre: f64) -> Point3<f64> {
        self.camera_centre + self.to_tag * units_per_metre
    }

    /// Corner `k` (detector order) in the model frame for `units_per_metre`.
    pub fn corner(&self, k: usize, units_per_metre: f64) -> Point3<f64> {
        let h = self.size_m / 2.0;
        let (x, y) = CORNER_SIGNS[k % 4];
        let local = Vector3::new(x * h, y * h, 0.0);
        self.tag_centre(units_per_metre) + self.tag_axes * local * units_per_metre
    }
}

/// Corner `k` of the detector's order (bottom-left, bottom-right, top-right, top-left of an
/// upright tag seen from the front) in tag axes x right, y down: OpenCV's IPPE_SQUARE order.
const CORNER_SIGNS: [(f64, f64); 4] = [(-1.0, 1.0), (1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)];

fn cv(e: opencv::Error) -> Error {
    Error::OpenCv(e.to_string())
}

/// The metric pose of the tag in one view (normalised undistorted corners), `None` when the
/// corners are degenerate or PnP fails. `cam_from_tag` as (rotation, translation of the
/// centre).
///
/// # Errors
/// OpenCV errors other than a failed solve.
pub fn tag_pose_in_view(
    view: &TagView,
    size_m: f64,
) -> Result<Option<(Matrix3<f64>, Vector3<f64>)>> {
    if size_m.is_nan() || size_m <= 0.0 || view.corners.iter().flatten().any(|v| !v.is_finite()) {
        return Ok(None);
    }
    let h = size_m / 2.0;
    let object: Vector<Point3d> = CORNER_SIGNS
        .iter()
        .map(|&(x, y)| Point3d::new(x * h, y * h, 0.0))
        .collect();
    let image: Vector<Point2d> = view
        .corners
        .iter()
        .map(|c| Point2d::new(c[0], c[1]))
        .collect();
    let k = Mat::eye(3, 3, opencv::core::CV_64F)
        .and_then(|m| m.to_mat())
        .map_err(cv)?;
    let dist = Mat::default();
    let mut rvec = Mat::default();
    let mut tvec = Mat::default();
    let ok = opencv::calib3d::solve_pnp(
        &object,
        &image,
        &k,
        &dist,
        &mut rvec,
        &mut tvec,
        false,
        opencv::calib3d::SOLVEPNP_IPPE_SQUARE,
    );
    match ok {
        Ok(true) => {}
        Ok(false) | Err(_) => return Ok(None),
    }
    let get = |m: &Mat, i: i32| -> Result<f64> { m.at::<f64>(i).copied().map_err(cv) };
    let r = Vector3::new(get(&rvec, 0)?, get(&rvec, 1)?, get(&rvec, 2)?);
    let t = Vector3::new(get(&tvec, 0)?, get(&tvec, 1)?, get(&tvec, 2)?);
    if !(t.iter().all(|v| v.is_finite()) && t.z > 0.0 && r.iter().all(|v| v.is_finite())) {
        return Ok(None);
    }
    Ok(Some((*Rotation3::new(r).matrix(), t)))
}

/// Settings of the sighting-based estimates.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SightingConfig {
    /// Sightings whose black square has a shorter edge are not used, pixels (the detector's
    /// corners on smaller tags are biased by a sizeable fraction of the edge: on `tiny`, PnP
    /// distances of 8-12 px tags at 10 m were 5-9 % short).
    pub min_side_px: f64,
    /// Outlier threshold as a multiple of the median residual.
    pub outlier_factor: f64,
    /// Smallest outlier threshold, metres.
    pub min_threshold_m: f64,
    /// Gauss-Newton iterations of the world fit.
    pub iterations: usize,
}

impl Default for SightingConfig {
    /// 20 px, 3 × median, 5 cm, 20 iterations.
    fn default() -> Self {
        Self {
            min_side_px: 20.0,
            outlier_factor: 3.0,
            min_threshold_m: 0.05,
            iterations: 20,
        }
    }
}

/// The sightings of every tag with a size (`size_of(id)`), biggest-enough only.
///
/// # Errors
/// OpenCV errors.
pub fn sightings(
    views: &BTreeMap<u32, Vec<TagView>>,
    size_of: impl Fn(u32) -> Option<f64>,
    config: &SightingConfig,
) -> Result<Vec<TagSighting>> {
    let mut out = Vec::new();
    for (&id, list) in views {
        let Some(size) = size_of(id) else { continue };
        for v in list {
            let min_side_px = (0..4)
                .map(|k| {
                    let (a, b) = (v.corners[k], v.corners[(k + 1) % 4]);
                    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt() * v.focal_px
                })
                .fold(f64::INFINITY, f64::min);
            if min_side_px.is_nan() || min_side_px < config.min_side_px {
                continue;
            }
            let Some((cam_from_tag, t)) = tag_pose_in_view(v, size)? else {
                continue;
            };
            let world_from_cam = v.cam_from_world.inverse();
            let r_wc = *world_from_cam.rotation.to_rotation_matrix().matrix();
            out.push(TagSighting {
                id,
                image_id: v.image_id,
                size_m: size,
                min_side_px,
                camera_centre: Point3::from(world_from_cam.translation.vector),
                to_tag: r_wc * t,
                tag_axes: r_wc * cam_from_tag,
            });
        }
    }
    Ok(out)
}

/// Residual of one sighting after a fit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SightingResidual {
    /// Tag id.
    pub id: u32,
    /// Image id.
    pub image_id: u32,
    /// Distance of the sighting's tag centre from the fitted one, metres.
    pub residual_m: f64,
    /// Used in the final fit.
    pub inlier: bool,
}

/// Scale from the sightings (`--tag-size`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SightingScale {
    /// Metres per model unit.
    pub metres_per_unit: f64,
    /// Tags with two or more inlier sightings.
    pub tags: usize,
    /// Sightings used.
    pub inliers: usize,
    /// Sightings rejected.
    pub outliers: usize,
    /// RMS distance of the inlier sightings' tag centres from their tag's mean, metres.
    pub rms_m: f64,
    /// Per-tag estimates (metres per unit) of tags with two or more inlier sightings.
    pub per_tag: Vec<(u32, f64)>,
    /// Every sighting.
    pub sightings: Vec<SightingResidual>,
}

/// `(Σ ΔC·Δv, Σ |Δv|²)` over the tags of `used` sightings (deviations from each tag's mean).
fn scale_sums(s: &[TagSighting], used: &[bool], tag: Option<u32>) -> (f64, f64) {
    let mut groups: BTreeMap<u32, Vec<usize>> = BTreeMap::new();
    for (i, x) in s.iter().enumerate() {
        if used[i] && tag.is_none_or(|t| t == x.id) {
            groups.entry(x.id).or_default().push(i);
        }
    }
    let (mut num, mut den) = (0.0, 0.0);
    for idx in groups.values().filter(|g| g.len() >= 2) {
        let n = idx.len() as f64;
        let cm: Vector3<f64> = idx
            .iter()
            .map(|&i| s[i].camera_centre.coords)
            .sum::<Vector3<f64>>()
            / n;
        let vm: Vector3<f64> = idx.iter().map(|&i| s[i].to_tag).sum::<Vector3<f64>>() / n;
        for &i in idx {
            let dc = s[i].camera_centre.coords - cm;
            let dv = s[i].to_tag - vm;
            num += dc.dot(&dv);
            den += dv.norm_squared();
        }
    }
    (num, den)
}

/// Distances (metres) of each sighting's tag centre from its tag's mean centre for
/// `units_per_metre`, over the `used` sightings' means.
fn centre_residuals(s: &[TagSighting], used: &[bool], u: f64) -> Vec<f64> {
    let mut sums: BTreeMap<u32, (Vector3<f64>, usize)> = BTreeMap::new();
    for (x, _) in s.iter().zip(used).filter(|(_, &k)| k) {
        let e = sums.entry(x.id).or_insert((Vector3::zeros(), 0));
        e.0 += x.tag_centre(u).coords;
        e.1 += 1;
    }
    s.iter()
        .map(|x| match sums.get(&x.id) {
            Some(&(sum, n)) if n > 0 => (x.tag_centre(u).coords - sum / n as f64).norm() / u,
            _ => f64::INFINITY,
        })
        .collect()
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Metric scale from the sightings: the closed form above, then outliers (beyond
/// `outlier_factor` × the median residual, at least `min_threshold_m`) out and again.
///
/// # Errors
/// [`Error::Config`] when no tag has two sightings from different places.
pub fn scale_from_sightings(s: &[TagSighting], config: &SightingConfig) -> Result<SightingScale> {
    let mut used = vec![true; s.len()];
    let mut u = 0.0;
    for round in 0..3 {
        let (num, den) = scale_sums(s, &used, None);
        if den.is_nan() || den <= 0.0 || (-num / den).is_nan() || -num / den <= 0.0 {
            return Err(Error::Config(format!(
                "tag scale: no tag seen well (black square >= {} px) from two places ({} sightings)",
                config.min_side_px,
                s.len()
            )));
        }
        u = -num / den;
        if round == 2 {
            break;
        }
        let res = centre_residuals(s, &used, u);
        let mut inl: Vec<f64> = res
            .iter()
            .zip(&used)
            .filter(|(_, &k)| k)
            .map(|(r, _)| *r)
            .collect();
        let thr = (config.outlier_factor * median(&mut inl)).max(config.min_threshold_m);
        let next: Vec<bool> = res.iter().map(|&r| r <= thr).collect();
        if next == used {
            break;
        }
        used = next;
    }
    let res = centre_residuals(s, &used, u);
    let mut tags: BTreeMap<u32, usize> = BTreeMap::new();
    for (x, _) in s.iter().zip(&used).filter(|(_, &k)| k) {
        *tags.entry(x.id).or_default() += 1;
    }
    let per_tag: Vec<(u32, f64)> = tags
        .iter()
        .filter(|(_, &n)| n >= 2)
        .filter_map(|(&id, _)| {
            let (num, den) = scale_sums(s, &used, Some(id));
            (den > 0.0 && -num / den > 0.0).then(|| (id, den / -num))
        })
        .collect();
    let inl: Vec<f64> = res
        .iter()
        .zip(&used)
        .filter(|(_, &k)| k)
        .map(|(r, _)| *r)
        .collect();
    Ok(SightingScale {
        metres_per_unit: 1.0 / u,
        tags: per_tag.len(),
        inliers: inl.len(),
        outliers: s.len() - inl.len(),
        rms_m: (inl.iter().map(|r| r * r).sum::<f64>() / inl.len().max(1) as f64).sqrt(),
        per_tag,
        sightings: s
            .iter()
            .zip(res.iter().zip(&used))
            .map(|(x, (&r, &k))| SightingResidual {
                id: x.id,
                image_id: x.image_id,
                residual_m: r,
                inlier: k,
            })
            .collect(),
    })
}

/// `world_from_model` fitted on the sightings of surveyed tags.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SightingWorldFit {
    /// `world_from_model` (`world_from_colmap`).
    pub world_from_model: SimilarityJson,
    /// RMS distance of the inlier sightings' tag centres from the surveyed ones, metres.
    pub rms_m: f64,
    /// Largest inlier distance, metres.
    pub max_m: f64,
    /// Inlier threshold of the final fit, metres.
    pub threshold_m: f64,
    /// Surveyed tags with an inlier sighting.
    pub tags_matched: usize,
    /// Sightings used.
    pub inliers: usize,
    /// Sightings rejected.
    pub outliers: usize,
    /// Every sighting of a surveyed tag.
    pub sightings: Vec<SightingResidual>,
}

impl SightingWorldFit {
    /// The transform.
    pub fn similarity(&self) -> Similarity {
        Similarity::from_json(&self.world_from_model)
    }
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Residuals `s R C + R v + t − W` of `obs` (camera centre, to-tag vector, surveyed centre).
fn world_residual(sim: &Similarity, o: &(Point3<f64>, Vector3<f64>, Point3<f64>)) -> Vector3<f64> {
    sim.scale * (sim.rotation * o.0.coords) + sim.rotation * o.1 + sim.translation - o.2.coords
}

/// Gauss-Newton over `(log s, rotation, translation)` on the `used` observations.
fn refine_world(
    mut sim: Similarity,
    obs: &[(Point3<f64>, Vector3<f64>, Point3<f64>)],
    used: &[bool],
    iterations: usize,
) -> Similarity {
    for _ in 0..iterations {
        let mut h = nalgebra::SMatrix::<f64, 7, 7>::zeros();
        let mut g = nalgebra::SVector::<f64, 7>::zeros();
        for (o, _) in obs.iter().zip(used).filter(|(_, &k)| k) {
            let r = world_residual(&sim, o);
            let rc = sim.rotation * o.0.coords;
            let a = sim.scale * rc + sim.rotation * o.1;
            let mut j = nalgebra::SMatrix::<f64, 3, 7>::zeros();
            j.fixed_view_mut::<3, 1>(0, 0).copy_from(&(sim.scale * rc));
            j.fixed_view_mut::<3, 3>(0, 1).copy_from(&(-skew(&a)));
            j.fixed_view_mut::<3, 3>(0, 4)
                .copy_from(&Matrix3::identity());
            h += j.transpose() * j;
            g += j.transpose() * r;
        }
        let Some(dx) = h.lu().solve(&(-g)) else { break };
        let dtheta = Vector3::new(dx[1], dx[2], dx[3]);
        // Left-multiplied rotation update: translation absorbs the change of the rotated point.
        let dr = Rotation3::new(dtheta);
        sim = Similarity::new(
            sim.scale * dx[0].exp(),
            Rotation3::from_matrix_unchecked(dr.matrix() * sim.rotation),
            sim.translation + Vector3::new(dx[4], dx[5], dx[6]),
        );
        if dx.norm() < 1e-12 {
            break;
        }
    }
    sim
}

/// Fits `world_from_model` so that every sighting of a surveyed tag lands on its surveyed
/// centre, starting from the tag centres at `units_per_metre` (from
/// [`scale_from_sightings`]).
///
/// # Errors
/// [`Error::Config`] with fewer than 3 surveyed tags sighted, or a degenerate fit.
pub fn fit_world_from_sightings(
    s: &[TagSighting],
    reference: &[ReferenceTag],
    units_per_metre: f64,
    config: &SightingConfig,
) -> Result<SightingWorldFit> {
    let by_id: BTreeMap<u32, &ReferenceTag> = reference.iter().map(|r| (r.id, r)).collect();
    let mut obs = Vec::new();
    let mut labels = Vec::new();
    for x in s {
        if let Some(r) = by_id.get(&x.id) {
            obs.push((x.camera_centre, x.to_tag, Point3::from(r.center)));
            labels.push((x.id, x.image_id));
        }
    }
    let distinct = labels
        .iter()
        .map(|l| l.0)
        .collect::<std::collections::BTreeSet<_>>()
        .len();
    if distinct < 3 {
        return Err(Error::Config(format!(
            "tag world fit: only {distinct} surveyed tag(s) seen well enough (black square >= {} px); need 3",
            config.min_side_px
        )));
    }
    // Start: Umeyama of the sightings' tag centres onto the surveyed centres.
    let src: Vec<Vector3<f64>> = obs
        .iter()
        .map(|o| o.0.coords + o.1 * units_per_metre)
        .collect();
    let dst: Vec<Vector3<f64>> = obs.iter().map(|o| o.2.coords).collect();
    let mut sim =
        umeyama(&src, &dst, 3, true).map_err(|e| Error::Config(format!("tag world fit: {e}")))?;
    let mut used = vec![true; obs.len()];
    let mut thr = f64::INFINITY;
    for _ in 0..4 {
        sim = refine_world(sim, &obs, &used, config.iterations);
        let res: Vec<f64> = obs.iter().map(|o| world_residual(&sim, o).norm()).collect();
        let mut inl: Vec<f64> = res
            .iter()
            .zip(&used)
            .filter(|(_, &k)| k)
            .map(|(r, _)| *r)
            .collect();
        thr = (config.outlier_factor * median(&mut inl)).max(config.min_threshold_m);
        let next: Vec<bool> = res.iter().map(|&r| r <= thr).collect();
        let ok = labels
            .iter()
            .zip(&next)
            .filter(|(_, &k)| k)
            .map(|(l, _)| l.0)
            .collect::<std::collections::BTreeSet<_>>()
            .len();
        if next == used || ok < 3 {
            break;
        }
        used = next;
    }
    if !(sim.scale.is_finite() && sim.scale > 0.0) {
        return Err(Error::Config("tag world fit degenerated".into()));
    }
    let res: Vec<f64> = obs.iter().map(|o| world_residual(&sim, o).norm()).collect();
    let inl: Vec<f64> = res
        .iter()
        .zip(&used)
        .filter(|(_, &k)| k)
        .map(|(r, _)| *r)
        .collect();
    let tags_matched = labels
        .iter()
        .zip(&used)
        .filter(|(_, &k)| k)
        .map(|(l, _)| l.0)
        .collect::<std::collections::BTreeSet<_>>()
        .len();
    Ok(SightingWorldFit {
        world_from_model: sim.to_json(),
        rms_m: (inl.iter().map(|r| r * r).sum::<f64>() / inl.len().max(1) as f64).sqrt(),
        max_m: inl.iter().copied().fold(0.0, f64::max),
        threshold_m: thr,
        tags_matched,
        inliers: inl.len(),
        outliers: obs.len() - inl.len(),
        sightings: labels
            .iter()
            .zip(res.iter().zip(&used))
            .map(|(&(id, image_id), (&r, &k))| SightingResidual {
                id,
                image_id,
                residual_m: r,
                inlier: k,
            })
            .collect(),
    })
}

/// Per tag, the mean of its inlier sightings' normals (tag z, out of the wall towards the
/// viewer = −z of the tag axes), model frame, unit length.
pub fn sighting_normals(s: &[TagSighting]) -> BTreeMap<u32, Vector3<f64>> {
    let mut sums: BTreeMap<u32, Vector3<f64>> = BTreeMap::new();
    for x in s {
        *sums.entry(x.id).or_insert_with(Vector3::zeros) -= x.tag_axes.column(2).into_owned();
    }
    sums.into_iter()
        .filter(|(_, v)| v.norm() > 1e-9)
        .map(|(id, v)| (id, v.normalize()))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};

    /// A tag of 0.2 m at `centre` facing -y (normal towards the viewer at -y), seen from
    /// cameras along x at y = -3 looking at +y (image y down = world -z).
    fn scene(units_per_metre: f64) -> (Vec<TagView>, Similarity) {
        // Model = world scaled by units_per_metre, rotated and shifted.
        let truth = Similarity::new(
            1.0 / units_per_metre,
            Rotation3::from_euler_angles(0.3, -0.2, 1.1),
            Vector3::new(4.0, -2.0, 1.0),
        );
        let centre = Vector3::new(0.0, 0.0, 1.5);
        let h = 0.1;
        // Detector order: bottom-left, bottom-right, top-right, top-left seen from -y.
        let corners_w = [
            centre + Vector3::new(-h, 0.0, -h),
            centre + Vector3::new(h, 0.0, -h),
            centre + Vector3::new(h, 0.0, h),
            centre + Vector3::new(-h, 0.0, h),
        ];
        // Camera axes in world: x = +x, y = -z, z = +y.
        let r_wc = Rotation3::from_matrix_unchecked(Matrix3::new(
            1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, -1.0, 0.0,
        ));
        let inv = truth.inverse();
        let mut views = Vec::new();
        for (i, x) in [-1.0, -0.5, 0.0, 0.4, 0.9].iter().enumerate() {
            let c_w = Vector3::new(*x, -2.0 - 0.3 * i as f64, 1.4);
            let cam_from_world_w = Isometry3::from_parts(
                Translation3::from(-(r_wc.inverse() * c_w)),
                UnitQuaternion::from_rotation_matrix(&r_wc.inverse()),
            );
            let corners = corners_w.map(|p| {
                let q = cam_from_world_w * Point3::from(p);
                [q.x / q.z, q.y / q.z]
            });
            // The same camera in the model frame.
            let c_m = inv.apply_point(&Point3::from(c_w));
            let r_mc = Rotation3::from_matrix_unchecked(inv.rotation * r_wc.matrix());
            let cam_from_model = Isometry3::from_parts(
                Translation3::from(-(r_mc.inverse() * c_m.coords)),
                UnitQuaternion::from_rotation_matrix(&r_mc.inverse()),
            );
            views.push(TagView {
                image_id: i as u32 + 1,
                cam_from_world: cam_from_model,
                corners,
                focal_px: 500.0,
            });
        }
        (views, truth)
    }

    fn reference_tag(id: u32, size_m: f64, center: [f64; 3]) -> ReferenceTag {
        ReferenceTag {
            id,
            size_m,
            center,
            normal: [0.0, -1.0, 0.0],
            corners: [center; 4],
        }
    }

    #[test]
    fn one_view_gives_the_metric_vector_to_the_tag() {
        let (views, _) = scene(2.0);
        let (r, t) = tag_pose_in_view(&views[2], 0.2).unwrap().unwrap();
        // Camera at (0, -2.6, 1.4) world, tag centre (0, 0, 1.5): camera frame (0, -0.1, 2.6).
        assert!((t - Vector3::new(0.0, -0.1, 2.6)).norm() < 1e-6, "{t}");
        // Tag z (into the wall) is the camera's +z.
        assert!((r.column(2) - Vector3::z()).norm() < 1e-6, "{r}");
        // Corners of a wrong size scale the distance.
        let (_, t2) = tag_pose_in_view(&views[2], 0.1).unwrap().unwrap();
        assert!((t2.norm() / t.norm() - 0.5).abs() < 1e-6);
    }

    #[test]
    fn scale_and_world_fit_are_exact_on_exact_sightings() {
        let u = 2.5;
        let (views, truth) = scene(u);
        let mut map = BTreeMap::new();
        map.insert(7u32, views.clone());
        let cfg = SightingConfig {
            min_side_px: 1.0,
            ..SightingConfig::default()
        };
        let s = sightings(&map, |_| Some(0.2), &cfg).unwrap();
        assert_eq!(s.len(), 5);
        let sc = scale_from_sightings(&s, &cfg).unwrap();
        assert!(
            (sc.metres_per_unit * u - 1.0).abs() < 1e-6,
            "{}",
            sc.metres_per_unit
        );
        assert_eq!(sc.outliers, 0);
        // Too few surveyed tags for a world fit.
        let reference = vec![reference_tag(7, 0.2, [0.0, 0.0, 1.5])];
        assert!(fit_world_from_sightings(&s, &reference, u, &cfg).is_err());
        // Three tags: the same views reused for tags shifted in the world.
        let mut s3 = Vec::new();
        let mut refs = Vec::new();
        for (k, shift) in [[0.0, 0.0, 0.0], [6.0, 0.0, 0.0], [2.0, 0.0, 3.0]]
            .iter()
            .enumerate()
        {
            let sh = Vector3::from(*shift);
            for x in &s {
                let mut y = *x;
                y.id = k as u32;
                // Move the camera in the model frame by the world shift.
                y.camera_centre += truth.inverse().rotation * sh * u;
                s3.push(y);
            }
            refs.push(reference_tag(
                k as u32,
                0.2,
                [shift[0], shift[1], 1.5 + shift[2]],
            ));
        }
        let fit = fit_world_from_sightings(&s3, &refs, u * 1.05, &cfg).unwrap();
        let sim = fit.similarity();
        assert!(
            (sim.scale / truth.scale - 1.0).abs() < 1e-6,
            "{}",
            sim.scale
        );
        assert!(fit.rms_m < 1e-6, "{}", fit.rms_m);
        assert_eq!(fit.tags_matched, 3);
        let p = Point3::new(1.0, 2.0, 3.0);
        assert!((sim.apply_point(&p) - truth.apply_point(&p)).norm() < 1e-5);
    }

    #[test]
    fn small_tags_and_missing_sizes_are_left_out() {
        let (views, _) = scene(1.0);
        let mut map = BTreeMap::new();
        map.insert(3u32, views);
        let cfg = SightingConfig {
            min_side_px: 1e6,
            ..SightingConfig::default()
        };
        assert!(sightings(&map, |_| Some(0.2), &cfg).unwrap().is_empty());
        let cfg = SightingConfig::default();
        assert!(sightings(&map, |_| None, &cfg).unwrap().is_empty());
        assert!(scale_from_sightings(&[], &cfg).is_err());
    }
}
