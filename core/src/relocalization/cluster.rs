//! Scene clusters (the paper's section III-B, after hloc): each retrieved image with the
//! database images that share its 3-D points, at most `max_size`; a retrieved image already in
//! an earlier cluster is skipped; clusters are tried largest first (ties: retrieval order).

/// One scene cluster.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Cluster {
    /// The retrieved image it grew from (index into the map's images).
    pub seed: usize,
    /// Its rank in the retrieval (0 = most similar).
    pub retrieval_rank: usize,
    /// Image indices, the seed first, then most shared points first.
    pub images: Vec<usize>,
}

/// The clusters of `retrieved` (indices, best first) over `covisibility` (per image,
/// `(other, shared points)`, most shared first).
pub fn scene_clusters(
    retrieved: &[usize],
    covisibility: &[Vec<(usize, u32)>],
    max_size: usize,
    min_shared: u32,
) -> Vec<Cluster> {
    let mut clusters: Vec<Cluster> = Vec::new();
    let mut covered = std::collections::HashSet::new();
    for (rank, &seed) in retrieved.iter().enumerate() {
        if max_size == 0 || covered.contains(&seed) {
            continue;
        }
        let mut images = vec![seed];
        if let Some(list) = covisibility.get(seed) {
            images.extend(
                list.iter()
                    .filter(|(j, c)| *c >= min_shared.max(1) && *j != seed)
                    .take(max_size - 1)
                    .map(|(j, _)| *j),
            );
        }
        covered.extend(images.iter().copied());
        clusters.push(Cluster {
            seed,
            retrieval_rank: rank,
            images,
        });
    }
    // Stable: equal sizes keep retrieval order.
    clusters.sort_by(|a, b| b.images.len().cmp(&a.images.len()));
    clusters
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clusters_skip_covered_seeds_and_sort_by_size() {
        // 0-1-2 covisible, 3-4 covisible, 5 alone.
        let cov = vec![
            vec![(1, 30), (2, 10)],
            vec![(0, 30), (2, 5)],
            vec![(0, 10), (1, 5)],
            vec![(4, 7)],
            vec![(3, 7)],
            vec![],
        ];
        let c = scene_clusters(&[5, 3, 1, 0, 4], &cov, 20, 1);
        let got: Vec<(usize, Vec<usize>)> = c.iter().map(|c| (c.seed, c.images.clone())).collect();
        assert_eq!(
            got,
            vec![(1, vec![1, 0, 2]), (3, vec![3, 4]), (5, vec![5])],
            "0 and 4 were covered by earlier clusters"
        );
        assert_eq!(c[0].retrieval_rank, 2);
        let c = scene_clusters(&[0], &cov, 2, 1);
        assert_eq!(c[0].images, vec![0, 1]);
        let c = scene_clusters(&[0], &cov, 20, 11);
        assert_eq!(c[0].images, vec![0, 1]);
    }
}
