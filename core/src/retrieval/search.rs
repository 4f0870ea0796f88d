//! Retrieval: the top-k database images of a query by cosine similarity of global
//! descriptors, brute force (parallel over the database).
//!
//! Brute force costs `n · d` multiply-adds per query: 2 M for 490 images of 4096-D VLAD, about
//! a millisecond; it stays below the local-feature matching cost of relocalization up to
//! roughly 10⁵ images. A k-d tree would pay only on low-dimensional vectors (after PCA to
//! ≲ 32 dimensions) with many more images than that; in 4096 dimensions it degenerates to a
//! linear scan, and an inverted file / product quantisation index is the tool instead.

use rayon::prelude::*;

use crate::{Error, Result};

/// Global descriptors of the database images, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct GlobalIndex {
    dim: usize,
    vectors: Vec<f32>,
    norms: Vec<f32>,
}

/// One retrieved image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Row in the index.
    pub index: usize,
    /// Cosine similarity.
    pub score: f32,
}

fn norm(v: &[f32]) -> f32 {
    v.iter().map(|x| x * x).sum::<f32>().sqrt()
}

impl GlobalIndex {
    /// An index of vectors that all have dimension `dim`.
    ///
    /// # Errors
    /// [`Error::Config`] when a vector has another dimension or a non-finite value.
    pub fn new(dim: usize, vectors: &[Vec<f32>]) -> Result<Self> {
        let mut flat = Vec::with_capacity(dim * vectors.len());
        for (i, v) in vectors.iter().enumerate() {
            if v.len() != dim {
                return Err(Error::Config(format!(
                    "global descriptor {i} has {} values, the index {dim}",
                    v.len()
                )));
            }
            if v.iter().any(|x| !x.is_finite()) {
                return Err(Error::Config(format!(
                    "global descriptor {i} has a non-finite value"
                )));
            }
            flat.extend_from_slice(v);
        }
        let norms = flat.chunks_exact(dim.max(1)).map(norm).collect();
        Ok(Self {
            dim,
            vectors: flat,
            norms,
        })
    }

    /// Number of images.
    pub fn len(&self) -> usize {
        self.norms.len()
    }

    /// True without images.
    pub fn is_empty(&self) -> bool {
        self.norms.is_empty()
    }

    /// Dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Vector `i`.
    pub fn vector(&self, i: usize) -> &[f32] {
        &self.vectors[i * self.dim..(i + 1) * self.dim]
    }

    /// Cosine similarity of `query` with every image (0 against zero vectors).
    ///
    /// # Errors
    /// [`Error::Config`] for a query of another dimension.
    pub fn scores(&self, query: &[f32]) -> Result<Vec<f32>> {
        if query.len() != self.dim {
            return Err(Error::Config(format!(
                "query descriptor has {} values, the index {}",
                query.len(),
                self.dim
            )));
        }
        let qn = norm(query);
        Ok((0..self.len())
            .into_par_iter()
            .map(|i| {
                let den = qn * self.norms[i];
                if den > 0.0 {
                    self.vector(i)
                        .iter()
                        .zip(query)
                        .map(|(a, b)| a * b)
                        .sum::<f32>()
                        / den
                } else {
                    0.0
                }
            })
            .collect())
    }

    /// The `k` most similar images, best first (ties: lower index first), leaving out
    /// `exclude` (the query itself when it is in the database).
    ///
    /// # Errors
    /// As [`GlobalIndex::scores`].
    pub fn top_k(&self, query: &[f32], k: usize, exclude: Option<usize>) -> Result<Vec<Hit>> {
        let scores = self.scores(query)?;
        Ok(select_top(&scores, k, exclude))
    }

    /// For every image of the index, its `k` most similar other images (parallel).
    pub fn all_top_k(&self, k: usize) -> Vec<Vec<Hit>> {
        (0..self.len())
            .into_par_iter()
            .map(|i| {
                // Same dimension by construction.
                let scores = self.scores(self.vector(i)).unwrap_or_default();
                select_top(&scores, k, Some(i))
            })
            .collect()
    }
}

/// The `k` best of `scores`, best first, ties by index, without `exclude`.
pub fn select_top(scores: &[f32], k: usize, exclude: Option<usize>) -> Vec<Hit> {
    let mut hits: Vec<Hit> = scores
        .iter()
        .enumerate()
        .filter(|(i, _)| Some(*i) != exclude)
        .map(|(index, &score)| Hit { index, score })
        .collect();
    let order = |a: &Hit, b: &Hit| b.score.total_cmp(&a.score).then(a.index.cmp(&b.index));
    if k < hits.len() {
        hits.select_nth_unstable_by(k, order);
        hits.truncate(k);
    }
    hits.sort_by(order);
    hits
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranks_by_cosine_with_ties_by_index() {
        let idx = GlobalIndex::new(
            2,
            &[
                vec![1.0, 0.0],
                vec![0.0, 1.0],
                vec![2.0, 0.1],
                vec![0.0, 0.0],
                vec![3.0, 0.0],
            ],
        )
        .expect("index");
        let hits = idx.top_k(&[1.0, 0.0], 3, None).expect("top");
        let got: Vec<usize> = hits.iter().map(|h| h.index).collect();
        assert_eq!(got, vec![0, 4, 2]);
        assert!((hits[0].score - 1.0).abs() < 1e-6);
        let hits = idx.top_k(&[1.0, 0.0], 10, Some(0)).expect("top");
        assert_eq!(hits.len(), 4);
        assert_eq!(hits[0].index, 4);
        assert_eq!(hits[3].index, 3, "zero vector last with score 0");
        assert!(idx.top_k(&[1.0], 1, None).is_err());
        let all = idx.all_top_k(1);
        assert_eq!(all[0][0].index, 4);
        assert_eq!(all[1][0].index, 2);
    }

    #[test]
    fn bad_vectors_are_refused() {
        assert!(GlobalIndex::new(2, &[vec![1.0]]).is_err());
        assert!(GlobalIndex::new(2, &[vec![1.0, f32::NAN]]).is_err());
    }
}
