//! Native multi-view triangulation with known poses, in the spirit of COLMAP's
//! `point_triangulator`.
//!
//! Tracks ([`build_tracks`]): verified matches are joined by union-find over keypoints, pairs
//! with more verified matches first. A join that would put two keypoints of one image into one
//! track is refused (the match is left out, both tracks stay as they were): verification with
//! known poses keeps any match near its epipolar line, and without the check a few such wrong
//! matches chain hundreds of 3-D points into one giant track that no single point explains.
//!
//! Points ([`triangulate_tracks`]): each track is triangulated robustly. Pairs of its
//! observations (all pairs, or a deterministic sample of [`TriangulationConfig::max_seeds`])
//! with a ray angle of at least `min_angle_deg` seed a two-view point (linear DLT on normalised
//! coordinates); the seed whose point reprojects within `max_reprojection_px` in front of the
//! most observing cameras wins, its consensus set is re-solved (DLT, then Gauss-Newton on the
//! reprojection error) until the set is stable, and the point is kept when the largest angle
//! between its rays still reaches `min_angle_deg`. The observations left over are triangulated
//! again the same way, so a track that joined two 3-D points through one wrong but
//! epipolar-consistent match yields both points instead of none.
//!
//! Last, COLMAP's track merging and completion over the refused joins: an observation a refused
//! join pointed to joins a point that reprojects within the threshold there (and has no
//! observation in that image yet), and two points joined by a refused match become one when the
//! point re-solved from both explains every observation.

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
    /// Most observation pairs tried as seeds per point (all pairs when a track has fewer).
    pub max_seeds: usize,
}

impl Default for TriangulationConfig {
    /// COLMAP's `point_triangulator` thresholds: 4 px, 1.5°; 5 refinement iterations; 100
    /// seed pairs (every pair of a track of up to 14 observations).
    fn default() -> Self {
        Self {
            max_reprojection_px: 4.0,
            min_angle_deg: 1.5,
            refine_iterations: 5,
            max_seeds: 100,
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
    /// Tracks formed from the matches (at least two observations).
    pub tracks: usize,
    /// Observations in those tracks.
    pub track_observations: usize,
    /// Matches left out of the tracks because both of their tracks already had an observation
    /// in a common image.
    pub refused_joins: usize,
    /// Points kept.
    pub points: usize,
    /// Observations of the kept points.
    pub point_observations: usize,
    /// Tracks that gave more than one point.
    pub split_tracks: usize,
    /// Tracks that gave no point.
    pub rejected: usize,
    /// Rejected tracks: no pair of observations with a ray angle of `min_angle_deg`.
    pub rejected_angle: usize,
    /// Rejected tracks: every wide enough seed point lay behind one of its two cameras.
    pub rejected_cheirality: usize,
    /// Rejected tracks: no point reprojected within the threshold in two cameras (or the
    /// refined consensus lost its angle).
    pub rejected_reprojection: usize,
    /// Points merged into another over a refused join.
    pub merged_points: usize,
    /// Observations added to a point over a refused join.
    pub completed_observations: usize,
}

fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        let p = parent[x as usize];
        parent[x as usize] = parent[p as usize];
        x = p;
    }
    x
}

/// Whether two sorted id lists share an element.
fn intersects(a: &[u32], b: &[u32]) -> bool {
    let (mut i, mut j) = (0, 0);
    while i < a.len() && j < b.len() {
        match a[i].cmp(&b[j]) {
            std::cmp::Ordering::Less => i += 1,
            std::cmp::Ordering::Greater => j += 1,
            std::cmp::Ordering::Equal => return true,
        }
    }
    false
}

/// Tracks joined from matches, and the matches whose join was refused.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Tracks {
    /// Each track's observations, sorted (at most one per image); tracks sorted by their first
    /// observation.
    pub tracks: Vec<Vec<Observation>>,
    /// The matches left out (two keypoints of one image would have shared a track), in the
    /// order they were met.
    pub refused: Vec<[Observation; 2]>,
}

/// Joins matches into tracks (see the module docs). `keypoint_counts[image_id]` gives each
/// image's keypoint count.
pub fn build_tracks(keypoint_counts: &BTreeMap<u32, usize>, matches: &[MatchRecord]) -> Tracks {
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
    // Images of each root's track, sorted; empty for a single keypoint (its own image).
    let mut images: Vec<Vec<u32>> = vec![Vec::new(); nodes.len()];
    let mut used = vec![false; nodes.len()];
    let mut order: Vec<&MatchRecord> = matches.iter().collect();
    order.sort_by_key(|m| (std::cmp::Reverse(m.pairs.len()), m.image_id1, m.image_id2));
    let mut refused = Vec::new();
    for m in order {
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
            if rx == ry {
                continue;
            }
            let set = |r: u32, images: &mut Vec<Vec<u32>>| {
                if images[r as usize].is_empty() {
                    vec![nodes[r as usize].image_id]
                } else {
                    std::mem::take(&mut images[r as usize])
                }
            };
            let (sx, sy) = (set(rx, &mut images), set(ry, &mut images));
            if intersects(&sx, &sy) {
                refused.push([nodes[x as usize], nodes[y as usize]]);
                images[rx as usize] = sx;
                images[ry as usize] = sy;
                continue;
            }
            let mut merged = Vec::with_capacity(sx.len() + sy.len());
            merged.extend_from_slice(&sx);
            merged.extend_from_slice(&sy);
            merged.sort_unstable();
            // The smaller root wins: the result depends on the order of the pairs only.
            let (lo, hi) = (rx.min(ry), rx.max(ry));
            parent[hi as usize] = lo;
            images[lo as usize] = merged;
        }
    }
    let mut groups: BTreeMap<u32, Vec<Observation>> = BTreeMap::new();
    for x in 0..nodes.len() as u32 {
        if used[x as usize] {
            let r = find(&mut parent, x);
            groups.entry(r).or_default().push(nodes[x as usize]);
        }
    }
    let mut tracks: Vec<Vec<Observation>> = groups
        .into_values()
        .filter(|t| t.len() >= 2)
        .map(|mut t| {
            t.sort();
            t
        })
        .collect();
    tracks.sort();
    Tracks { tracks, refused }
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

/// One usable observation of a track.
struct Item<'a> {
    obs: Observation,
    view: View<'a>,
    px: [f32; 2],
    normalized: Vector2<f64>,
}

impl Item<'_> {
    /// Reprojection error in pixels, `None` behind the camera.
    fn error(&self, x: &Point3<f64>) -> Option<f64> {
        let p = self.view.project(x)?;
        Some(
            ((p[0] - f64::from(self.px[0])).powi(2) + (p[1] - f64::from(self.px[1])).powi(2))
                .sqrt(),
        )
    }
}

/// Why a track gave no point (the furthest stage any seed reached).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Rejection {
    /// No seed pair with a wide enough angle.
    Angle,
    /// Wide seeds only behind a camera.
    Cheirality,
    /// No consensus of two observations.
    Reprojection,
}

/// What one track gave.
struct TrackOutcome {
    points: Vec<Triangulated>,
    rejection: Option<Rejection>,
}

/// splitmix64: a deterministic sample of seed pairs.
fn splitmix(x: &mut u64) -> u64 {
    *x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *x;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Seed pairs `(i, j)`, `i < j < n`: all of them, or `max` drawn deterministically from `salt`.
fn seed_pairs(n: usize, max: usize, salt: u64) -> Vec<(usize, usize)> {
    if n * (n - 1) / 2 <= max {
        return (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .collect();
    }
    let mut state = salt;
    (0..max)
        .map(|_| {
            let i = (splitmix(&mut state) % n as u64) as usize;
            let mut j = (splitmix(&mut state) % (n as u64 - 1)) as usize;
            if j >= i {
                j += 1;
            }
            (i.min(j), i.max(j))
        })
        .collect()
}

/// Indices of the items within the threshold of `x` (in front of their cameras), and the sum of
/// their errors.
fn consensus(items: &[Item<'_>], x: &Point3<f64>, max_px: f64) -> (Vec<usize>, f64) {
    let mut inliers = Vec::new();
    let mut sum = 0.0;
    for (k, it) in items.iter().enumerate() {
        if let Some(e) = it.error(x).filter(|&e| e <= max_px) {
            inliers.push(k);
            sum += e;
        }
    }
    (inliers, sum)
}

/// DLT then Gauss-Newton on the given items.
fn solve(items: &[Item<'_>], subset: &[usize], iterations: usize) -> Option<Point3<f64>> {
    let obs: Vec<(&View<'_>, Vector2<f64>)> = subset
        .iter()
        .map(|&k| (&items[k].view, items[k].normalized))
        .collect();
    Some(refine(dlt(&obs)?, &obs, iterations))
}

/// The best point of `items` and its consensus, or why there is none.
fn best_point(
    items: &[Item<'_>],
    config: &TriangulationConfig,
) -> std::result::Result<(Point3<f64>, Vec<usize>, f64), Rejection> {
    let salt = items.first().map_or(0, |i| {
        (u64::from(i.obs.image_id) << 32) | u64::from(i.obs.keypoint_idx)
    });
    let mut furthest = Rejection::Angle;
    let mut best: Option<(Point3<f64>, Vec<usize>, f64)> = None;
    for (i, j) in seed_pairs(items.len(), config.max_seeds.max(1), salt) {
        let Some(x) = solve(items, &[i, j], 0) else {
            continue;
        };
        if max_angle_deg(&x, &[&items[i].view, &items[j].view]) < config.min_angle_deg {
            continue;
        }
        furthest = furthest.max(Rejection::Cheirality);
        if items[i].error(&x).is_none() || items[j].error(&x).is_none() {
            continue;
        }
        furthest = Rejection::Reprojection;
        let (inliers, sum) = consensus(items, &x, config.max_reprojection_px);
        let better = best.as_ref().is_none_or(|(_, b, s)| {
            inliers.len() > b.len() || (inliers.len() == b.len() && sum < *s)
        });
        if inliers.len() >= 2 && better {
            best = Some((x, inliers, sum));
        }
    }
    let (mut x, mut inliers, mut sum) = best.ok_or(furthest)?;
    for _ in 0..3 {
        let Some(y) = solve(items, &inliers, config.refine_iterations) else {
            break;
        };
        let (next, s) = consensus(items, &y, config.max_reprojection_px);
        if next.len() < 2 {
            break;
        }
        let stable = next == inliers;
        (x, inliers, sum) = (y, next, s);
        if stable {
            break;
        }
    }
    let views: Vec<&View<'_>> = inliers.iter().map(|&k| &items[k].view).collect();
    if max_angle_deg(&x, &views) < config.min_angle_deg {
        return Err(Rejection::Reprojection);
    }
    Ok((x, inliers, sum))
}

/// Triangulates one track into as many points as its observations support.
fn triangulate_track<'a, F>(
    track: &[Observation],
    view_of: &F,
    keypoint: &(dyn Fn(Observation) -> Option<[f32; 2]> + Sync),
    config: &TriangulationConfig,
) -> TrackOutcome
where
    F: Fn(u32) -> Option<View<'a>> + Sync,
{
    let mut items: Vec<Item<'a>> = track
        .iter()
        .filter_map(|&obs| {
            let view = view_of(obs.image_id)?;
            let px = keypoint(obs)?;
            let normalized = view.normalized(px)?;
            Some(Item {
                obs,
                view,
                px,
                normalized,
            })
        })
        .collect();
    let mut points = Vec::new();
    let mut rejection = None;
    while items.len() >= 2 {
        match best_point(&items, config) {
            Ok((xyz, inliers, sum)) => {
                points.push(Triangulated {
                    xyz,
                    track: inliers.iter().map(|&k| items[k].obs).collect(),
                    error: sum / inliers.len() as f64,
                });
                let mut k = 0;
                items.retain(|_| {
                    let keep = inliers.binary_search(&k).is_err();
                    k += 1;
                    keep
                });
            }
            Err(r) => {
                rejection = Some(r);
                break;
            }
        }
    }
    TrackOutcome {
        rejection: points.is_empty().then_some(rejection).flatten(),
        points,
    }
}

/// COLMAP's track merging and completion over the refused joins: for a refused match `(x, y)`
/// where `x` is in a point `P`, `y` joins `P` when it is in no point, `P` has no observation in
/// its image and `P` reprojects within the threshold there; when `y` is in another point `Q`
/// with no image in common, `P` and `Q` become one point when the point re-solved from both
/// reprojects within the threshold in every observation. Returns (merges, completions).
fn merge_and_complete<'a, F>(
    points: &mut [Option<Triangulated>],
    refused: &[[Observation; 2]],
    view_of: &F,
    keypoint: &(dyn Fn(Observation) -> Option<[f32; 2]> + Sync),
    config: &TriangulationConfig,
) -> (usize, usize)
where
    F: Fn(u32) -> Option<View<'a>> + Sync,
{
    let item = |obs: Observation| -> Option<Item<'a>> {
        let view = view_of(obs.image_id)?;
        let px = keypoint(obs)?;
        let normalized = view.normalized(px)?;
        Some(Item {
            obs,
            view,
            px,
            normalized,
        })
    };
    let mut point_of: BTreeMap<Observation, usize> = points
        .iter()
        .enumerate()
        .filter_map(|(k, p)| Some((k, p.as_ref()?)))
        .flat_map(|(k, p)| p.track.iter().map(move |&o| (o, k)))
        .collect();
    let (mut merges, mut completions) = (0, 0);
    for &[a, b] in refused {
        for (x, y) in [(a, b), (b, a)] {
            let Some(&p) = point_of.get(&x) else {
                continue;
            };
            let q = point_of.get(&y).copied();
            if q == Some(p) {
                continue;
            }
            let Some(pt) = points[p].as_ref() else {
                continue;
            };
            let shares_image = |track: &[Observation]| {
                track
                    .iter()
                    .any(|o| pt.track.iter().any(|t| t.image_id == o.image_id))
            };
            match q {
                None => {
                    if shares_image(&[y]) {
                        continue;
                    }
                    let Some(it) = item(y) else { continue };
                    let Some(e) = it
                        .error(&pt.xyz)
                        .filter(|&e| e <= config.max_reprojection_px)
                    else {
                        continue;
                    };
                    let Some(pt) = points[p].as_mut() else {
                        continue;
                    };
                    let n = pt.track.len() as f64;
                    pt.error = (pt.error * n + e) / (n + 1.0);
                    pt.track.push(y);
                    pt.track.sort();
                    point_of.insert(y, p);
                    completions += 1;
                }
                Some(q) => {
                    let Some(other) = points[q].as_ref() else {
                        continue;
                    };
                    if shares_image(&other.track) {
                        continue;
                    }
                    let items: Option<Vec<Item<'a>>> = pt
                        .track
                        .iter()
                        .chain(&other.track)
                        .map(|&o| item(o))
                        .collect();
                    let Some(items) = items else { continue };
                    let all: Vec<usize> = (0..items.len()).collect();
                    let Some(xyz) = solve(&items, &all, config.refine_iterations) else {
                        continue;
                    };
                    let (inliers, sum) = consensus(&items, &xyz, config.max_reprojection_px);
                    if inliers.len() != items.len() {
                        continue;
                    }
                    let mut track: Vec<Observation> = items.iter().map(|i| i.obs).collect();
                    track.sort();
                    for o in &track {
                        point_of.insert(*o, p);
                    }
                    points[p] = Some(Triangulated {
                        xyz,
                        error: sum / track.len() as f64,
                        track,
                    });
                    points[q] = None;
                    merges += 1;
                }
            }
        }
    }
    (merges, completions)
}

/// Triangulates every track in parallel, then merges and completes points over the refused
/// joins; points in track order (deterministic), with the figures of the run.
pub fn triangulate_tracks<'a, F>(
    tracks: &Tracks,
    view_of: &F,
    keypoint: &(dyn Fn(Observation) -> Option<[f32; 2]> + Sync),
    config: &TriangulationConfig,
) -> (Vec<Triangulated>, TriangulationStats)
where
    F: Fn(u32) -> Option<View<'a>> + Sync,
{
    let outcomes: Vec<TrackOutcome> = tracks
        .tracks
        .par_iter()
        .map(|t| triangulate_track(t, view_of, keypoint, config))
        .collect();
    let mut stats = TriangulationStats {
        tracks: tracks.tracks.len(),
        track_observations: tracks.tracks.iter().map(Vec::len).sum(),
        refused_joins: tracks.refused.len(),
        ..TriangulationStats::default()
    };
    let mut points = Vec::new();
    for o in outcomes {
        match o.points.len() {
            0 => stats.rejected += 1,
            1 => {}
            _ => stats.split_tracks += 1,
        }
        match o.rejection {
            Some(Rejection::Angle) => stats.rejected_angle += 1,
            Some(Rejection::Cheirality) => stats.rejected_cheirality += 1,
            Some(Rejection::Reprojection) => stats.rejected_reprojection += 1,
            None => {}
        }
        points.extend(o.points.into_iter().map(Some));
    }
    (stats.merged_points, stats.completed_observations) =
        merge_and_complete(&mut points, &tracks.refused, view_of, keypoint, config);
    let points: Vec<Triangulated> = points.into_iter().flatten().collect();
    stats.points = points.len();
    stats.point_observations = points.iter().map(|p| p.track.len()).sum();
    (points, stats)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::colmap::{Camera, CameraModel};
    use nalgebra::{Isometry3, Translation3};

    /// `n` cameras on the x axis, 0.3 m apart, looking along +z.
    fn rig(n: usize) -> (Camera, Vec<Isometry3<f64>>) {
        let camera = Camera {
            camera_id: 1,
            model: CameraModel::Pinhole,
            width: 640,
            height: 480,
            params: vec![500.0, 500.0, 320.0, 240.0],
        };
        let poses = (0..n)
            .map(|k| {
                Isometry3::from_parts(
                    Translation3::new(-0.3 * k as f64, 0.0, 0.0),
                    Default::default(),
                )
            })
            .collect();
        (camera, poses)
    }

    /// A scene: `points[p]` seen in `images[p]`; keypoint `p` of every image is point `p`'s
    /// projection (a point not seen in an image leaves an unused keypoint there).
    struct Scene {
        camera: Camera,
        poses: Vec<Isometry3<f64>>,
        points: Vec<Point3<f64>>,
        seen: Vec<Vec<u32>>,
    }

    impl Scene {
        fn keypoint(&self, o: Observation) -> Option<[f32; 2]> {
            let x = self.points.get(o.keypoint_idx as usize)?;
            let p = self
                .camera
                .project(&(self.poses[o.image_id as usize] * x))?;
            Some([p[0] as f32, p[1] as f32])
        }

        /// Correct matches: every image pair of each point's images.
        fn matches(&self) -> Vec<MatchRecord> {
            let n = self.poses.len() as u32;
            let mut out = Vec::new();
            for a in 0..n {
                for b in a + 1..n {
                    let pairs: Vec<[u32; 2]> = (0..self.points.len() as u32)
                        .filter(|&p| {
                            let s = &self.seen[p as usize];
                            s.contains(&a) && s.contains(&b)
                        })
                        .map(|p| [p, p])
                        .collect();
                    if !pairs.is_empty() {
                        out.push(MatchRecord {
                            image_id1: a,
                            image_id2: b,
                            pairs,
                        });
                    }
                }
            }
            out
        }

        fn run(&self, matches: &[MatchRecord]) -> (Vec<Triangulated>, TriangulationStats) {
            let counts: BTreeMap<u32, usize> = (0..self.poses.len() as u32)
                .map(|i| (i, self.points.len()))
                .collect();
            let tracks = build_tracks(&counts, matches);
            let view_of = |id: u32| {
                Some(View {
                    camera: &self.camera,
                    cam_from_world: *self.poses.get(id as usize)?,
                })
            };
            let keypoint = |o: Observation| self.keypoint(o);
            triangulate_tracks(
                &tracks,
                &view_of,
                &keypoint,
                &TriangulationConfig::default(),
            )
        }

        /// Every point is exact and observes only its own keypoints.
        fn assert_exact(&self, points: &[Triangulated]) {
            for p in points {
                let k = p.track[0].keypoint_idx;
                assert!(p.track.iter().all(|o| o.keypoint_idx == k), "{:?}", p.track);
                assert!((p.xyz - self.points[k as usize]).norm() < 1e-4, "{p:?}");
                assert!(p.error < 1e-3, "{p:?}");
            }
        }
    }

    fn point(k: usize, side: f64) -> Point3<f64> {
        Point3::new(
            side + 0.1 * k as f64,
            -0.5 + 0.07 * k as f64,
            5.0 + 0.2 * k as f64,
        )
    }

    #[test]
    fn clean_tracks_give_one_point_each() {
        let (camera, poses) = rig(6);
        let scene = Scene {
            camera,
            poses,
            points: (0..10).map(|k| point(k, 0.0)).collect(),
            seen: vec![(0..6).collect(); 10],
        };
        let (points, stats) = scene.run(&scene.matches());
        assert_eq!(points.len(), 10);
        assert!(points.iter().all(|p| p.track.len() == 6));
        assert_eq!(
            (stats.refused_joins, stats.rejected, stats.split_tracks),
            (0, 0, 0)
        );
        scene.assert_exact(&points);
    }

    /// A wrong match (near its epipolar line, so verification keeps it) joins point `A_k`
    /// (images 0-3) to point `B_k` (images 4-7): one track of 8 observations that no single
    /// point explains. The old triangulation (DLT over all, then dropping the observations
    /// over 4 px) lost both points of every such track; now each track splits into its two.
    #[test]
    fn a_chaining_match_splits_into_both_points() {
        let (camera, poses) = rig(8);
        let n = 10;
        let mut points: Vec<Point3<f64>> = (0..n).map(|k| point(k, -1.0)).collect();
        points.extend((0..n).map(|k| point(k, 1.5)));
        let mut seen = vec![(0..4).collect::<Vec<u32>>(); n];
        seen.extend(vec![(4..8).collect::<Vec<u32>>(); n]);
        let scene = Scene {
            camera,
            poses,
            points,
            seen,
        };
        let mut matches = scene.matches();
        matches.push(MatchRecord {
            image_id1: 3,
            image_id2: 4,
            pairs: (0..n as u32).map(|k| [k, k + n as u32]).collect(),
        });
        let (points, stats) = scene.run(&matches);
        assert_eq!(stats.tracks, n);
        assert_eq!(stats.split_tracks, n);
        assert_eq!(points.len(), 2 * n);
        assert!(points.iter().all(|p| p.track.len() == 4));
        scene.assert_exact(&points);
    }

    /// Swapped matches in one pair would put two keypoints of every image into one track; the
    /// joins are refused, both points survive and the completion over the refused joins gives
    /// each back the observation the swap took.
    #[test]
    fn conflicting_joins_are_refused() {
        let (camera, poses) = rig(6);
        let n = 6;
        let scene = Scene {
            camera,
            poses,
            points: (0..2 * n).map(|k| point(k, 0.0)).collect(),
            seen: vec![(0..6).collect(); 2 * n],
        };
        let mut matches = scene.matches();
        let last = matches
            .iter_mut()
            .find(|m| (m.image_id1, m.image_id2) == (0, 5))
            .expect("pair 0-5");
        for k in 0..n as u32 {
            // Swap point 2k and 2k+1 in image 5.
            last.pairs[2 * k as usize] = [2 * k, 2 * k + 1];
            last.pairs[2 * k as usize + 1] = [2 * k + 1, 2 * k];
        }
        let (points, stats) = scene.run(&matches);
        assert!(stats.refused_joins > 0);
        assert!(stats.completed_observations > 0);
        assert_eq!(points.len(), 2 * n);
        assert!(points.iter().all(|p| p.track.len() == 6), "{points:?}");
        scene.assert_exact(&points);
    }

    #[test]
    fn a_narrow_track_is_rejected_for_its_angle() {
        let (camera, mut poses) = rig(2);
        poses[1] = Isometry3::from_parts(Translation3::new(-0.01, 0.0, 0.0), Default::default());
        let scene = Scene {
            camera,
            poses,
            points: vec![point(0, 0.0)],
            seen: vec![vec![0, 1]],
        };
        let (points, stats) = scene.run(&scene.matches());
        assert!(points.is_empty());
        assert_eq!((stats.rejected, stats.rejected_angle), (1, 1));
    }

    #[test]
    fn seed_pairs_are_all_pairs_or_a_fixed_sample() {
        assert_eq!(seed_pairs(3, 100, 1), vec![(0, 1), (0, 2), (1, 2)]);
        let s = seed_pairs(40, 50, 7);
        assert_eq!(s.len(), 50);
        assert!(s.iter().all(|&(i, j)| i < j && j < 40));
        assert_eq!(s, seed_pairs(40, 50, 7));
    }
}
