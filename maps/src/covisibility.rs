//! Covisibility of database images: how many 3-D points two images share, from the point
//! tracks of a model (an image observing a point twice counts once).
//!
//! The query-time *scene cluster* (paper section III-B): a retrieved database image plus the
//! images that share its 3-D points, the most covisible first, at most 20 images in all; the
//! query is matched against the 3-D points those images observe.

use std::collections::{BTreeMap, BTreeSet};

use serde::{Deserialize, Serialize};

use crate::colmap::Reconstruction;

/// Pairs of images and their shared 3-D point counts.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Covisibility {
    /// For each image id, its covisible images with counts, most shared first (ties: lower
    /// image id first). Symmetric.
    neighbours: BTreeMap<u32, Vec<(u32, u32)>>,
}

/// The paper's largest scene cluster.
pub const MAX_SCENE_CLUSTER: usize = 20;

impl Covisibility {
    /// Counts from point tracks: each track is the list of image ids observing one 3-D point.
    pub fn from_tracks<I, T>(tracks: I) -> Self
    where
        I: IntoIterator<Item = T>,
        T: IntoIterator<Item = u32>,
    {
        let mut counts: BTreeMap<(u32, u32), u32> = BTreeMap::new();
        let mut images: BTreeSet<u32> = BTreeSet::new();
        for track in tracks {
            let ids: BTreeSet<u32> = track.into_iter().collect();
            let ids: Vec<u32> = ids.into_iter().collect();
            images.extend(ids.iter().copied());
            for (a, &i) in ids.iter().enumerate() {
                for &j in &ids[a + 1..] {
                    *counts.entry((i, j)).or_insert(0) += 1;
                }
            }
        }
        Self::from_pairs(counts.into_iter().map(|((i, j), c)| (i, j, c)), images)
    }

    /// Counts of a COLMAP model (from its 3-D points' tracks).
    pub fn from_reconstruction(model: &Reconstruction) -> Self {
        let mut c = Self::from_tracks(
            model
                .points3d
                .values()
                .map(|p| p.track.iter().map(|e| e.image_id).collect::<Vec<u32>>()),
        );
        for id in model.images.keys() {
            c.neighbours.entry(*id).or_default();
        }
        c
    }

    /// From stored pairs `(image a, image b, shared points)` (one per unordered pair, as the
    /// map store keeps them); `images` lists images that may have no covisible partner.
    pub fn from_pairs(
        pairs: impl IntoIterator<Item = (u32, u32, u32)>,
        images: impl IntoIterator<Item = u32>,
    ) -> Self {
        let mut neighbours: BTreeMap<u32, Vec<(u32, u32)>> = BTreeMap::new();
        for id in images {
            neighbours.entry(id).or_default();
        }
        let mut seen = BTreeSet::new();
        for (i, j, c) in pairs {
            let key = (i.min(j), i.max(j));
            if i == j || c == 0 || !seen.insert(key) {
                continue;
            }
            neighbours.entry(i).or_default().push((j, c));
            neighbours.entry(j).or_default().push((i, c));
        }
        for list in neighbours.values_mut() {
            list.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        }
        Self { neighbours }
    }

    /// Every unordered pair once `(a, b, count)` with `a < b`, sorted (for storage).
    pub fn pairs(&self) -> Vec<(u32, u32, u32)> {
        let mut out: Vec<(u32, u32, u32)> = self
            .neighbours
            .iter()
            .flat_map(|(&i, l)| {
                l.iter()
                    .filter(move |(j, _)| i < *j)
                    .map(move |&(j, c)| (i, j, c))
            })
            .collect();
        out.sort_unstable();
        out
    }

    /// Shared 3-D points of two images (0 when none or unknown).
    pub fn count(&self, a: u32, b: u32) -> u32 {
        self.neighbours
            .get(&a)
            .and_then(|l| l.iter().find(|(j, _)| *j == b))
            .map_or(0, |(_, c)| *c)
    }

    /// Images known (with or without partners).
    pub fn images(&self) -> impl Iterator<Item = u32> + '_ {
        self.neighbours.keys().copied()
    }

    /// The `n` images most covisible with `image` (`(image id, shared points)`, most first).
    pub fn top(&self, image: u32, n: usize) -> &[(u32, u32)] {
        self.neighbours
            .get(&image)
            .map_or(&[][..], |l| &l[..n.min(l.len())])
    }

    /// The scene cluster of a retrieved image: the image itself first, then its covisible
    /// images, most shared points first, `max_size` images at most (the paper: 20,
    /// [`MAX_SCENE_CLUSTER`]). `min_shared` drops weak links (1 keeps every covisible image).
    pub fn scene_cluster(&self, image: u32, max_size: usize, min_shared: u32) -> Vec<u32> {
        if max_size == 0 {
            return Vec::new();
        }
        let mut out = vec![image];
        out.extend(
            self.top(image, usize::MAX)
                .iter()
                .filter(|(_, c)| *c >= min_shared.max(1))
                .take(max_size - 1)
                .map(|(j, _)| *j),
        );
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Covisibility {
        // Images 1..=5; 1-2 share 3 points, 1-3 share 2, 2-3 share 2, 4-5 share 1, 1-4 share 1.
        Covisibility::from_tracks(vec![
            vec![1, 2, 3],
            vec![1, 2, 3],
            vec![1, 2],
            vec![4, 5],
            vec![1, 4, 4],
            vec![6],
        ])
    }

    #[test]
    fn counts_are_symmetric_and_sorted() {
        let c = sample();
        assert_eq!(c.count(1, 2), 3);
        assert_eq!(c.count(2, 1), 3);
        assert_eq!(c.count(1, 3), 2);
        assert_eq!(c.count(1, 4), 1, "a repeated image in a track counts once");
        assert_eq!(c.count(3, 5), 0);
        assert_eq!(c.top(1, 2), &[(2, 3), (3, 2)]);
        assert!(c.top(6, 5).is_empty());
        assert!(c.images().any(|i| i == 6));
        let pairs = c.pairs();
        assert_eq!(
            pairs,
            vec![(1, 2, 3), (1, 3, 2), (1, 4, 1), (2, 3, 2), (4, 5, 1)]
        );
        assert_eq!(Covisibility::from_pairs(pairs, c.images()), c);
    }

    #[test]
    fn scene_cluster_is_the_image_then_its_covisible_images() {
        let c = sample();
        assert_eq!(c.scene_cluster(1, 20, 1), vec![1, 2, 3, 4]);
        assert_eq!(c.scene_cluster(1, 2, 1), vec![1, 2]);
        assert_eq!(c.scene_cluster(1, 20, 2), vec![1, 2, 3]);
        assert_eq!(c.scene_cluster(6, 20, 1), vec![6]);
        assert!(c.scene_cluster(1, 0, 1).is_empty());
    }

    #[test]
    fn cluster_is_capped_at_twenty() {
        let tracks: Vec<Vec<u32>> = (2..40u32)
            .flat_map(|j| (0..j).map(move |_| vec![1, j]))
            .collect();
        let c = Covisibility::from_tracks(tracks);
        let cl = c.scene_cluster(1, MAX_SCENE_CLUSTER, 1);
        assert_eq!(cl.len(), 20);
        assert_eq!(cl[..3], [1, 39, 38]);
    }
}
