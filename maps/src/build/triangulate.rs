//! Native multi-view triangulation with known poses, in the spirit of COLMAP's
//! `point_triangulator`: verified matches are joined into tracks (union-find over keypoints),
//! each track is triangulated by linear DLT on normalised coordinates and refined by
//! Gauss-Newton on the reprojection error; observations reprojecting worse than a threshold
//! are dropped (and the point re-solved), and points with a small largest triangulation angle,
//! or behind a camera, are rejected.

use std::collections::BTreeMap;

use nalgebra::{Matrix3, Matrix4, Point3, SymmetricEigen, Vector2, Vector3};
use rayon::prelude::*;

use super::view::View;
use crate::store::{MatchRecord, Observation};

/// Triangulation settings.
#[derive(Debug, Clone, PartialEq)]
pub struct TriangulationConfig {
    /// Largest reprojection error of a kept observation, pixels (COLMAP: 4).
    pub max_reprojection_px: f64,
    /// Smallest largest-angle between two observing rays, degrees (COLMAP: 1.5).
    pub min_angle_deg: f64,
    /// Gauss-Newton iterations of the refinement.
    pub refine_iterations: usize,
}

impl Default for TriangulationConfig {
    /// COLMAP's `point_triangulator` thresholds: 4 px, 1.5°; 5 refinement iterations.
    fn default() -> Self {
        Self {
            max_reprojection_px: 4.0,
            min_angle_deg: 1.5,
            refine_iterations: 5,
        }
    }
}

/// A triangulated point (COLMAP frame) with its kept observations and mean error.
#[derive(Debug, Clone, PartialEq)]
pub struct Triangulated {
    /// Position.
    pub xyz: Point3<f64>,
    /// Observations, sorted.
    pub track: Vec<Observation>,
    /// Mean reprojection error, pixels.
    pub error: f64,
}

/// Figures of one triangulation run.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct TriangulationStats {
    /// Tracks formed from the matches.
    pub tracks: usize,
    /// Tracks that named two keypoints of one image (the extra ones dropped).
    pub conflicting_tracks: usize,
    /// Points kept.
    pub points: usize,
    /// Tracks rejected (too few good observations, small angle, behind a camera).
    pub rejected: usize,
}

fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let p = parent[x as usize];
        parent[x as usize] = parent[p as usize];
        x = p;
    }
    x
}

/// Joins matches into tracks. `keypoint_counts[image_id]` gives each image's keypoint count;
/// returns each track's observations sorted, tracks sorted by their first observation.
pub fn build_tracks(
    keypoint_counts: &BTreeMap<u32, usize>,
    matches: &[MatchRecord],
) -> (Vec<Vec<Observation>>, usize) {
    let mut base = BTreeMap::new();
    let mut nodes = Vec::new();
    for (&id, &n) in keypoint_counts {
        base.insert(id, nodes.len() as u32);
        nodes.extend((0..n as u32).map(|k| Observation {
            image_id: id,
            keypoint_idx: k,
        }));
    }
    let mut parent: Vec<u32> = (0..nodes.len() as u32).collect();
    let mut used = vec![false; nodes.len()];
    for m in matches {
        let (Some(&b1), Some(&b2)) = (base.get(&m.image_id1), base.get(&m.image_id2)) else {
            continue;
        };
        for &[i, j] in &m.pairs {
            let (x, y) = (b1 + i, b2 + j);
            if x as usize >= nodes.len() || y as usize >= nodes.len() {
                continue;
            }
            used[x as usize] = true;
            used[y as usize] = true;
            let (rx, ry) = (find(&mut parent, x), find(&mut parent, y));
            if rx != ry {
                // The smaller root wins: the result does not depend on the match order.
                let (lo, hi) = (rx.min(ry), rx.max(ry));
                parent[hi as usize] = lo;
            }
        }
    }
    let mut groups: BTreeMap<u32, Vec<Observation>> = BTreeMap::new();
    for x in 0..nodes.len() as u32 {
        if used[x as usize] {
            let r = find(&mut parent, x);
            groups.entry(r).or_default().push(nodes[x as usize]);
        }
    }
    let mut conflicts = 0;
    let tracks = groups
        .into_values()
        .map(|mut t| {
            t.sort();
            let before = t.len();
            // One keypoint per image: keep the lowest index (detections are best-first).
            t.dedup_by_key(|o| o.image_id);
            if t.len() != before {
                conflicts += 1;
            }
            t
        })
        .filter(|t| t.len() >= 2)
        .collect();
    (tracks, conflicts)
}

/// Linear triangulation (DLT) from normalised coordinates.
fn dlt(obs: &[(&View<'_>, Vector2<f64>)]) -> Option<Point3<f64>> {
    let mut ata = Matrix4::<f64>::zeros();
    for (v, n) in obs {
        let r = v.cam_from_world.rotation.to_rotation_matrix();
        let t = v.cam_from_world.translation.vector;
        let m = r.matrix();
        let row = |k: usize| nalgebra::RowVector4::new(m[(k, 0)], m[(k, 1)], m[(k, 2)], t[k]);
        let (p1, p2, p3) = (row(0), row(1), row(2));
        for a in [p3 * n.x - p1, p3 * n.y - p2] {
            ata += a.transpose() * a;
        }
    }
    let eig = SymmetricEigen::new(ata);
    let (imin, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let h = eig.eigenvectors.column(imin);
    (h[3].abs() > 1e-12).then(|| Point3::new(h[0] / h[3], h[1] / h[3], h[2] / h[3]))
}

/// Gauss-Newton refinement of the normalised reprojection error.
fn refine(x: Point3<f64>, obs: &[(&View<'_>, Vector2<f64>)], iterations: usize) -> Point3<f64> {
    let mut x = x;
    for _ in 0..iterations {
        let mut h = Matrix3::<f64>::zeros();
        let mut g = Vector3::<f64>::zeros();
        for (v, n) in obs {
            let pc = v.cam_from_world * x;
            if pc.z <= 1e-9 {
                return x;
            }
            let r = v.cam_from_world.rotation.to_rotation_matrix();
            let iz = 1.0 / pc.z;
            let res = Vector2::new(pc.x * iz - n.x, pc.y * iz - n.y);
            let dproj =
                nalgebra::Matrix2x3::new(iz, 0.0, -pc.x * iz * iz, 0.0, iz, -pc.y * iz * iz);
            let j = dproj * r.matrix();
            h += j.transpose() * j;
            g += j.transpose() * res;
        }
        match h.lu().solve(&(-g)) {
            Some(dx) => {
                x += dx;
                if dx.norm() < 1e-12 {
                    break;
                }
            }
            None => break,
        }
    }
    x
}

/// Largest angle between the rays from the observing cameras to `x`, degrees.
fn max_angle_deg(x: &Point3<f64>, views: &[&View<'_>]) -> f64 {
    let rays: Vec<Vector3<f64>> = views.iter().map(|v| (x - v.center()).normalize()).collect();
    let mut best: f64 = 0.0;
    for i in 0..rays.len() {
        for j in i + 1..rays.len() {
            best = best.max(rays[i].dot(&rays[j]).clamp(-1.0, 1.0).acos());
        }
    }
    best.to_degrees()
}

/// Triangulates one track; `None` when it fails the filters.
fn triangulate_track<'a, F>(
    track: &[Observation],
    view_of: &F,
    keypoint: &(dyn Fn(Observation) -> Option<[f32; 2]> + Sync),
    config: &TriangulationConfig,
) -> Option<Triangulated>
where
    F: Fn(u32) -> Option<View<'a>> + Sync,
{
    let mut items: Vec<(Observation, View<'a>, [f32; 2], Vector2<f64>)> = track
        .iter()
        .filter_map(|&o| {
            let v = view_of(o.image_id)?;
            let px = keypoint(o)?;
            let n = v.normalized(px)?;
            Some((o, v, px, n))
        })
        .collect();
    for _round in 0..3 {
        if items.len() < 2 {
            return None;
        }
        let obs: Vec<(&View<'_>, Vector2<f64>)> = items.iter().map(|i| (&i.1, i.3)).collect();
        let x = refine(dlt(&obs)?, &obs, config.refine_iterations);
        let errors: Vec<Option<f64>> = items
            .iter()
            .map(|(_, v, px, _)| {
                let p = v.project(&x)?;
                Some(((p[0] - f64::from(px[0])).powi(2) + (p[1] - f64::from(px[1])).powi(2)).sqrt())
            })
            .collect();
        let good = |e: &Option<f64>| e.is_some_and(|e| e <= config.max_reprojection_px);
        if errors.iter().all(good) {
            let views: Vec<&View<'_>> = items.iter().map(|i| &i.1).collect();
            if max_angle_deg(&x, &views) < config.min_angle_deg {
                return None;
            }
            let error = errors.iter().flatten().sum::<f64>() / errors.len() as f64;
            return Some(Triangulated {
                xyz: x,
                track: items.iter().map(|i| i.0).collect(),
                error,
            });
        }
        let mut k = 0;
        items.retain(|_| {
            let keep = good(&errors[k]);
            k += 1;
            keep
        });
    }
    None
}

/// Triangulates every track in parallel; results keep the track order (deterministic).
pub fn triangulate_tracks<'a, F>(
    tracks: &[Vec<Observation>],
    view_of: &F,
    keypoint: &(dyn Fn(Observation) -> Option<[f32; 2]> + Sync),
    config: &TriangulationConfig,
) -> Vec<Option<Triangulated>>
where
    F: Fn(u32) -> Option<View<'a>> + Sync,
{
    tracks
        .par_iter()
        .map(|t| triangulate_track(t, view_of, keypoint, config))
        .collect()
}
