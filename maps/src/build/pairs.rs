//! Which database image pairs to match: COLMAP covisibility when the model has 3-D points,
//! else nearby camera centres with overlapping viewing directions.

use std::collections::{BTreeMap, BTreeSet};

use nalgebra::Vector3;

use crate::colmap::Reconstruction;

/// Pair selection settings.
#[derive(Debug, Clone, PartialEq)]
pub struct PairConfig {
    /// Partners kept per image (the most covisible, or the nearest).
    pub per_image: usize,
    /// Smallest number of shared COLMAP 3-D points for a covisibility pair.
    pub min_shared_points: u32,
    /// Largest angle between the two optical axes for a proximity pair, degrees.
    pub max_view_angle_deg: f64,
}

impl Default for PairConfig {
    /// 20 partners per image (hloc's `pairs_from_covisibility` default), at least 15 shared
    /// points, optical axes within 60°.
    fn default() -> Self {
        Self {
            per_image: 20,
            min_shared_points: 15,
            max_view_angle_deg: 60.0,
        }
    }
}

/// How the pairs were chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PairSource {
    /// From the COLMAP model's shared 3-D points.
    Covisibility,
    /// From camera centres and viewing directions (a poses-only model).
    Proximity,
}

/// Counts the 3-D points shared by each image pair `(a, b)`, `a < b`, from point tracks
/// (each track: the image ids observing one point; repeated ids count once).
pub fn shared_point_counts<'a, I>(tracks: I) -> BTreeMap<(u32, u32), u32>
where
    I: IntoIterator<Item = Vec<u32>>,
    I::IntoIter: 'a,
{
    let mut counts = BTreeMap::new();
    for mut ids in tracks {
        ids.sort_unstable();
        ids.dedup();
        for i in 0..ids.len() {
            for j in i + 1..ids.len() {
                *counts.entry((ids[i], ids[j])).or_insert(0u32) += 1;
            }
        }
    }
    counts
}

/// The pairs to match, `(a, b)` with `a < b`, sorted; and how they were chosen.
pub fn select_pairs(model: &Reconstruction, config: &PairConfig) -> (Vec<(u32, u32)>, PairSource) {
    if model.points3d.is_empty() {
        (proximity_pairs(model, config), PairSource::Proximity)
    } else {
        (covisibility_pairs(model, config), PairSource::Covisibility)
    }
}

/// Keeps, for every image, its `per_image` best partners by `score` (higher first, ties by
/// id); a pair is kept when either side keeps it.
fn top_per_image(candidates: &BTreeMap<(u32, u32), f64>, per_image: usize) -> Vec<(u32, u32)> {
    let mut by_image: BTreeMap<u32, Vec<(f64, u32)>> = BTreeMap::new();
    for (&(a, b), &s) in candidates {
        by_image.entry(a).or_default().push((s, b));
        by_image.entry(b).or_default().push((s, a));
    }
    let mut out = BTreeSet::new();
    for (a, mut list) in by_image {
        list.sort_by(|x, y| y.0.total_cmp(&x.0).then(x.1.cmp(&y.1)));
        for &(_, b) in list.iter().take(per_image) {
            out.insert((a.min(b), a.max(b)));
        }
    }
    out.into_iter().collect()
}

fn covisibility_pairs(model: &Reconstruction, config: &PairConfig) -> Vec<(u32, u32)> {
    let counts = shared_point_counts(
        model
            .points3d
            .values()
            .map(|p| p.track.iter().map(|e| e.image_id).collect::<Vec<_>>()),
    );
    let candidates: BTreeMap<(u32, u32), f64> = counts
        .into_iter()
        .filter(|&(_, n)| n >= config.min_shared_points)
        .map(|(k, n)| (k, f64::from(n)))
        .collect();
    top_per_image(&candidates, config.per_image)
}

fn proximity_pairs(model: &Reconstruction, config: &PairConfig) -> Vec<(u32, u32)> {
    let cams: Vec<(u32, Vector3<f64>, Vector3<f64>)> = model
        .images
        .values()
        .map(|im| {
            let world_from_cam = im.cam_from_world.inverse();
            let axis = world_from_cam.rotation * Vector3::z();
            (im.image_id, world_from_cam.translation.vector, axis)
        })
        .collect();
    let cos_max = config.max_view_angle_deg.to_radians().cos();
    let mut candidates = BTreeMap::new();
    for (i, (a, ca, za)) in cams.iter().enumerate() {
        for (b, cb, zb) in &cams[i + 1..] {
            if za.dot(zb) >= cos_max {
                // Nearer is better: the score is the negative distance.
                candidates.insert(((*a).min(*b), (*a).max(*b)), -(ca - cb).norm());
            }
        }
    }
    top_per_image(&candidates, config.per_image)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::colmap::{Camera, CameraModel, Image, Point3D, TrackElement};
    use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};

    fn model(n: u32) -> Reconstruction {
        let mut r = Reconstruction::default();
        r.cameras.insert(
            1,
            Camera {
                camera_id: 1,
                model: CameraModel::Pinhole,
                width: 640,
                height: 480,
                params: vec![500.0, 500.0, 320.0, 240.0],
            },
        );
        for id in 1..=n {
            // Cameras along x, all looking along +z except image 3, which looks back.
            let rot = if id == 3 {
                UnitQuaternion::from_euler_angles(0.0, std::f64::consts::PI, 0.0)
            } else {
                UnitQuaternion::identity()
            };
            let c = Vector3::new(f64::from(id), 0.0, 0.0);
            let t = -(rot * c);
            r.images.insert(
                id,
                Image {
                    image_id: id,
                    cam_from_world: Isometry3::from_parts(Translation3::from(t), rot),
                    camera_id: 1,
                    name: format!("{id}.png"),
                    points2d: vec![],
                },
            );
        }
        r
    }

    #[test]
    fn proximity_pairs_are_near_and_look_the_same_way() {
        let r = model(5);
        let cfg = PairConfig {
            per_image: 1,
            ..PairConfig::default()
        };
        let (pairs, source) = select_pairs(&r, &cfg);
        assert_eq!(source, PairSource::Proximity);
        // 3 looks backwards: never paired; each other image keeps its nearest.
        assert_eq!(pairs, vec![(1, 2), (4, 5)]);
    }

    #[test]
    fn covisibility_pairs_need_enough_shared_points() {
        let mut r = model(3);
        for id in 0..20u64 {
            let mut track = vec![
                TrackElement {
                    image_id: 1,
                    point2d_idx: 0,
                },
                TrackElement {
                    image_id: 2,
                    point2d_idx: 0,
                },
            ];
            if id < 5 {
                track.push(TrackElement {
                    image_id: 3,
                    point2d_idx: 0,
                });
            }
            r.points3d.insert(
                id,
                Point3D {
                    point3d_id: id,
                    xyz: Point3::origin(),
                    rgb: [0; 3],
                    error: 0.0,
                    track,
                },
            );
        }
        let (pairs, source) = select_pairs(&r, &PairConfig::default());
        assert_eq!(source, PairSource::Covisibility);
        assert_eq!(pairs, vec![(1, 2)]);
        let counts = shared_point_counts(vec![vec![1, 2, 2, 3]]);
        assert_eq!(counts.len(), 3);
        assert_eq!(counts[&(2, 3)], 1);
    }
}
