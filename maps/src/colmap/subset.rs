//! A reduced model: [`Reconstruction::without_images`] drops images and every trace of them
//! (their observations in the tracks, points left with fewer than two observations, their
//! frame data), keeping the remaining poses, cameras and ids exactly. For hold-out
//! evaluations: a map built from the reduced model is in the full model's frame, so the full
//! model's poses of the held-out images are the truth of their localization.

use std::collections::BTreeSet;

use super::model::Reconstruction;

/// Fewest observations a 3-D point keeps (a point seen once is no longer triangulated).
const MIN_TRACK: usize = 2;

/// What [`Reconstruction::without_images`] removed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SubsetReport {
    /// Images removed.
    pub images: usize,
    /// Track elements (observations) removed with them.
    pub observations: usize,
    /// 3-D points removed because fewer than two observations were left.
    pub points3d: usize,
}

impl Reconstruction {
    /// The model without the images named in `names`: their track elements are removed, 3-D
    /// points left with fewer than two observations are removed (and unlinked from the 2-D
    /// points of the images that keep them), frames lose the data of the removed images and
    /// frames left empty are removed. Everything else (poses, cameras, ids, the remaining
    /// points' positions and errors) is copied unchanged.
    ///
    /// # Errors
    /// A message naming an image that is not in the model, or saying that no image would
    /// remain.
    pub fn without_images<S: AsRef<str>>(
        &self,
        names: &[S],
    ) -> Result<(Reconstruction, SubsetReport), String> {
        let mut drop: BTreeSet<u32> = BTreeSet::new();
        for n in names {
            let n = n.as_ref();
            let im = self
                .image_by_name(n)
                .ok_or_else(|| format!("image `{n}` to exclude is not in the model"))?;
            drop.insert(im.image_id);
        }
        if drop.len() == self.images.len() {
            return Err(format!(
                "excluding {} images leaves none of the model's {}",
                drop.len(),
                self.images.len()
            ));
        }
        let mut out = self.clone();
        out.images.retain(|id, _| !drop.contains(id));
        let mut report = SubsetReport {
            images: drop.len(),
            ..SubsetReport::default()
        };
        let mut removed_points = BTreeSet::new();
        for p in out.points3d.values_mut() {
            let before = p.track.len();
            p.track.retain(|e| !drop.contains(&e.image_id));
            report.observations += before - p.track.len();
            if p.track.len() < MIN_TRACK {
                removed_points.insert(p.point3d_id);
            }
        }
        out.points3d.retain(|id, _| !removed_points.contains(id));
        report.points3d = removed_points.len();
        for im in out.images.values_mut() {
            for p in &mut im.points2d {
                if p.point3d_id.is_some_and(|id| removed_points.contains(&id)) {
                    p.point3d_id = None;
                }
            }
        }
        for f in out.frames.values_mut() {
            f.data_ids.retain(|d| {
                u32::try_from(d.id).map_or(true, |id| {
                    d.sensor.kind != super::model::SensorType::Camera || !drop.contains(&id)
                })
            });
        }
        out.frames.retain(|_, f| !f.data_ids.is_empty());
        Ok((out, report))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::colmap::{Camera, CameraModel, Image, Point2D, Point3D, TrackElement};
    use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};

    /// Three images; point 1 seen by all three, point 2 by images 1 and 3, point 3 by 2 and 3.
    fn model() -> Reconstruction {
        let mut r = Reconstruction::default();
        r.cameras.insert(
            1,
            Camera {
                camera_id: 1,
                model: CameraModel::SimplePinhole,
                width: 100,
                height: 100,
                params: vec![100.0, 50.0, 50.0],
            },
        );
        let tracks: [(u64, &[u32]); 3] = [(1, &[1, 2, 3]), (2, &[1, 3]), (3, &[2, 3])];
        for id in 1..=3u32 {
            let mut points2d = Vec::new();
            for (pid, seen) in tracks {
                if seen.contains(&id) {
                    points2d.push(Point2D {
                        xy: [10.0 * pid as f64, 20.0],
                        point3d_id: Some(pid),
                    });
                }
            }
            r.images.insert(
                id,
                Image {
                    image_id: id,
                    cam_from_world: Isometry3::from_parts(
                        Translation3::new(id as f64, 0.0, 0.0),
                        UnitQuaternion::from_euler_angles(0.0, 0.1 * id as f64, 0.0),
                    ),
                    camera_id: 1,
                    name: format!("{id:02}.jpg"),
                    points2d,
                },
            );
        }
        for (pid, seen) in tracks {
            let track = seen
                .iter()
                .map(|&image_id| TrackElement {
                    image_id,
                    point2d_idx: r.images[&image_id]
                        .points2d
                        .iter()
                        .position(|p| p.point3d_id == Some(pid))
                        .unwrap() as u32,
                })
                .collect();
            r.points3d.insert(
                pid,
                Point3D {
                    point3d_id: pid,
                    xyz: Point3::new(pid as f64, 1.0, 5.0),
                    rgb: [1, 2, 3],
                    error: 0.5,
                    track,
                },
            );
        }
        r.check_consistency().unwrap();
        r
    }

    #[test]
    fn dropping_an_image_removes_its_observations_and_orphaned_points() {
        let full = model();
        let (sub, report) = full.without_images(&["03.jpg"]).unwrap();
        sub.check_consistency().unwrap();
        assert_eq!(
            report,
            SubsetReport {
                images: 1,
                observations: 3,
                points3d: 2
            }
        );
        assert_eq!(sub.images.keys().copied().collect::<Vec<_>>(), vec![1, 2]);
        assert_eq!(sub.points3d.keys().copied().collect::<Vec<_>>(), vec![1]);
        assert_eq!(sub.points3d[&1].track.len(), 2);
        assert_eq!(sub.points3d[&1].xyz, full.points3d[&1].xyz);
        // The kept images keep their poses and lose the links to removed points.
        for id in [1, 2] {
            assert_eq!(
                sub.images[&id].cam_from_world,
                full.images[&id].cam_from_world
            );
            assert_eq!(
                sub.images[&id].points2d.len(),
                full.images[&id].points2d.len()
            );
        }
        assert_eq!(sub.images[&1].points2d[1].point3d_id, None);
    }

    #[test]
    fn unknown_names_and_empty_results_are_refused() {
        let full = model();
        let e = full.without_images(&["nope.jpg"]).unwrap_err();
        assert!(e.contains("nope.jpg"), "{e}");
        let e = full
            .without_images(&["01.jpg", "02.jpg", "03.jpg"])
            .unwrap_err();
        assert!(e.contains("leaves none"), "{e}");
        let (same, report) = full.without_images::<&str>(&[]).unwrap();
        assert_eq!(same, full);
        assert_eq!(report, SubsetReport::default());
    }
}
