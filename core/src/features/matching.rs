//! Brute-force descriptor matching: nearest neighbour on L2-normalised descriptors, with a
//! mutual check and/or Lowe's ratio test, and named presets per feature.
//!
//! For unit vectors `|a - b|^2 = 2 - 2 a.b`, so the nearest neighbour is the largest dot
//! product. Similarities are computed a block of rows at a time as one matrix product
//! (`ndarray`'s `matrixmultiply` GEMM, f32), the blocks in parallel with rayon; each block
//! also yields its best row for every column, which gives the reverse nearest neighbours for
//! the mutual check without a second pass.
//!
//! Written by hand rather than through OpenCV's `BFMatcher`: the workspace builds OpenCV
//! without `features2d`, the job is a GEMM plus a scan, and the ratio test, mutual check and
//! similarity floor together are a few lines here (`knnMatch` + filtering in OpenCV would need
//! two passes and copies into `Mat`).

use ndarray::{ArrayView2, Axis};
use rayon::prelude::*;

use super::decode::Features;
use super::extractor::FeatureKind;
use crate::{Error, Result};

/// Rows of the first set per similarity block (a 128 x 4096 f32 block is 2 MiB).
const BLOCK_ROWS: usize = 128;

/// How matches are accepted. Presets: [`MatchConfig::preset`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatchConfig {
    /// Keep a match only when each descriptor is the other's nearest neighbour.
    pub mutual: bool,
    /// Lowe's ratio test: keep when `d1 < ratio * d2` (L2 distances to the nearest and second
    /// nearest neighbour). `None` disables it.
    pub ratio: Option<f32>,
    /// Keep only matches whose descriptor dot product (cosine similarity) exceeds this.
    pub min_similarity: Option<f32>,
}

impl MatchConfig {
    /// XFeat: mutual nearest neighbours with XFeat's own cosine floor of 0.82, no ratio test
    /// (a ratio of 0.9 loses too many matches with XFeat's 64-D descriptors).
    pub const XFEAT: MatchConfig = MatchConfig {
        mutual: true,
        ratio: None,
        min_similarity: Some(0.82),
    };

    /// SuperPoint: mutual nearest neighbours and a ratio of 0.85 (the middle of the 0.8-0.9
    /// range used with SuperPoint; not tuned here, no SuperPoint weights were available).
    pub const SUPERPOINT: MatchConfig = MatchConfig {
        mutual: true,
        ratio: Some(0.85),
        min_similarity: None,
    };

    /// The preset for a feature.
    pub fn preset(kind: FeatureKind) -> Self {
        match kind {
            FeatureKind::XFeat => Self::XFEAT,
            FeatureKind::SuperPoint => Self::SUPERPOINT,
        }
    }

    /// Checks the ranges.
    ///
    /// # Errors
    /// [`Error::Config`] for a ratio outside `(0, 1]` or a similarity outside `[-1, 1]`.
    pub fn validate(&self) -> Result<()> {
        if self.ratio.is_some_and(|r| !(r > 0.0 && r <= 1.0)) {
            return Err(Error::Config(format!(
                "match ratio {:?} must be in (0, 1]",
                self.ratio
            )));
        }
        if self
            .min_similarity
            .is_some_and(|s| !(-1.0..=1.0).contains(&s))
        {
            return Err(Error::Config(format!(
                "min_similarity {:?} must be in [-1, 1]",
                self.min_similarity
            )));
        }
        Ok(())
    }
}

/// A correspondence between keypoint `a` of the first image and `b` of the second.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Match {
    /// Index into the first feature set.
    pub a: usize,
    /// Index into the second feature set.
    pub b: usize,
    /// L2 distance between the two descriptors.
    pub distance: f32,
}

/// Best and second-best similarity of one row.
#[derive(Clone, Copy)]
struct RowBest {
    best: usize,
    s1: f32,
    s2: f32,
}

/// One block's rows (best two each) and, per column, its best `(similarity, row)`.
type Block = (Vec<RowBest>, Vec<(f32, usize)>);

fn l2_from_similarity(s: f32) -> f32 {
    (2.0 - 2.0 * s).max(0.0).sqrt()
}

/// Matches two sets of L2-normalised descriptors (row-major, `dim` each).
/// Result sorted by `a`.
///
/// # Errors
/// [`Error::Config`] when the slices are not multiples of `dim` or the config is invalid.
pub fn match_descriptors(
    a: &[f32],
    b: &[f32],
    dim: usize,
    config: &MatchConfig,
) -> Result<Vec<Match>> {
    config.validate()?;
    if dim == 0 || !a.len().is_multiple_of(dim) || !b.len().is_multiple_of(dim) {
        return Err(Error::Config(format!(
            "descriptor sets of {} and {} values are not multiples of dimension {dim}",
            a.len(),
            b.len()
        )));
    }
    let (na, nb) = (a.len() / dim, b.len() / dim);
    if na == 0 || nb == 0 {
        return Ok(Vec::new());
    }
    let av = ArrayView2::from_shape((na, dim), a).map_err(|e| Error::Config(e.to_string()))?;
    let bv = ArrayView2::from_shape((nb, dim), b).map_err(|e| Error::Config(e.to_string()))?;
    let bt = bv.t();
    // Per block: the rows' best two, and for every column its best (similarity, row).
    let chunks: Vec<ArrayView2<'_, f32>> = av.axis_chunks_iter(Axis(0), BLOCK_ROWS).collect();
    let blocks: Vec<Block> = chunks
        .into_par_iter()
        .enumerate()
        .map(|(k, chunk)| {
            let sim = chunk.dot(&bt);
            let row0 = k * BLOCK_ROWS;
            let mut cols = vec![(f32::NEG_INFINITY, usize::MAX); nb];
            let rows = sim
                .outer_iter()
                .enumerate()
                .map(|(r, row)| {
                    let mut rb = RowBest {
                        best: 0,
                        s1: f32::NEG_INFINITY,
                        s2: f32::NEG_INFINITY,
                    };
                    for (j, &s) in row.iter().enumerate() {
                        if s > rb.s1 {
                            rb.s2 = rb.s1;
                            rb.s1 = s;
                            rb.best = j;
                        } else if s > rb.s2 {
                            rb.s2 = s;
                        }
                        if s > cols[j].0 {
                            cols[j] = (s, row0 + r);
                        }
                    }
                    rb
                })
                .collect();
            (rows, cols)
        })
        .collect();
    // Reverse nearest neighbour of each column: the first block's row wins ties.
    let mut col_best = vec![(f32::NEG_INFINITY, usize::MAX); nb];
    for (_, cols) in &blocks {
        for (cb, &c) in col_best.iter_mut().zip(cols) {
            if c.0 > cb.0 {
                *cb = c;
            }
        }
    }
    let mut out = Vec::new();
    for (i, rb) in blocks.iter().flat_map(|(rows, _)| rows.iter()).enumerate() {
        if config.mutual && col_best[rb.best].1 != i {
            continue;
        }
        if config.min_similarity.is_some_and(|m| rb.s1 <= m) {
            continue;
        }
        let d1 = l2_from_similarity(rb.s1);
        if let Some(ratio) = config.ratio {
            if nb > 1 && d1 >= ratio * l2_from_similarity(rb.s2) {
                continue;
            }
        }
        out.push(Match {
            a: i,
            b: rb.best,
            distance: d1,
        });
    }
    Ok(out)
}

/// Matches the descriptors of two images.
///
/// # Errors
/// [`Error::Config`] when the descriptor lengths differ, or as [`match_descriptors`].
pub fn match_features(a: &Features, b: &Features, config: &MatchConfig) -> Result<Vec<Match>> {
    if a.dim != b.dim {
        return Err(Error::Config(format!(
            "cannot match {}-D descriptors against {}-D ones",
            a.dim, b.dim
        )));
    }
    match_descriptors(&a.descriptors, &b.descriptors, a.dim, config)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit(v: &[f32]) -> Vec<f32> {
        let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
        v.iter().map(|x| x / n).collect()
    }

    fn set(rows: &[&[f32]]) -> Vec<f32> {
        rows.iter().flat_map(|r| unit(r)).collect()
    }

    const NONE: MatchConfig = MatchConfig {
        mutual: false,
        ratio: None,
        min_similarity: None,
    };

    #[test]
    fn nearest_neighbour_mutual_and_ratio() {
        let a = set(&[&[1.0, 0.0], &[0.0, 1.0], &[0.9, 0.1]]);
        let b = set(&[&[0.0, 1.0], &[1.0, 0.05], &[1.0, -0.05]]);
        let m = match_descriptors(&a, &b, 2, &NONE).unwrap();
        let pairs: Vec<_> = m.iter().map(|m| (m.a, m.b)).collect();
        assert_eq!(pairs, vec![(0, 1), (1, 0), (2, 1)]);
        // Mutual: b1's nearest is a0, so (2,1) goes.
        let cfg = MatchConfig {
            mutual: true,
            ..NONE
        };
        let pairs: Vec<_> = match_descriptors(&a, &b, 2, &cfg)
            .unwrap()
            .iter()
            .map(|m| (m.a, m.b))
            .collect();
        assert_eq!(pairs, vec![(0, 1), (1, 0)]);
        // Ratio: a0 is almost equidistant to b1 and b2 -> rejected; a1 and a2 are unambiguous.
        let cfg = MatchConfig {
            ratio: Some(0.8),
            ..NONE
        };
        let pairs: Vec<_> = match_descriptors(&a, &b, 2, &cfg)
            .unwrap()
            .iter()
            .map(|m| (m.a, m.b))
            .collect();
        assert_eq!(pairs, vec![(1, 0), (2, 1)]);
        let d = match_descriptors(&a, &b, 2, &NONE).unwrap()[1].distance;
        assert!(d.abs() < 1e-3, "{d}");
    }

    #[test]
    fn blocks_agree_with_naive_search() {
        // Deterministic pseudo-random descriptors, more rows than one block.
        let mut state = 12345u64;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 33) as f32 / (1u64 << 31) as f32) - 0.5
        };
        let dim = 8;
        let mk = |n: usize, rnd: &mut dyn FnMut() -> f32| -> Vec<f32> {
            (0..n)
                .flat_map(|_| unit(&(0..dim).map(|_| rnd()).collect::<Vec<_>>()))
                .collect()
        };
        let a = mk(300, &mut rnd);
        let b = mk(200, &mut rnd);
        let cfg = MatchConfig {
            mutual: true,
            ..NONE
        };
        let got = match_descriptors(&a, &b, dim, &cfg).unwrap();
        let dot =
            |i: usize, j: usize| -> f32 { (0..dim).map(|k| a[i * dim + k] * b[j * dim + k]).sum() };
        let argmax = |it: &mut dyn Iterator<Item = (usize, f32)>| {
            it.fold((usize::MAX, f32::NEG_INFINITY), |acc, x| {
                if x.1 > acc.1 {
                    x
                } else {
                    acc
                }
            })
            .0
        };
        let mut want = Vec::new();
        for i in 0..300 {
            let j = argmax(&mut (0..200).map(|j| (j, dot(i, j))));
            let back = argmax(&mut (0..300).map(|ii| (ii, dot(ii, j))));
            if back == i {
                want.push((i, j));
            }
        }
        let got: Vec<_> = got.iter().map(|m| (m.a, m.b)).collect();
        assert_eq!(got, want);
        assert!(!want.is_empty());
    }

    #[test]
    fn bad_inputs_are_errors() {
        assert!(match_descriptors(&[1.0; 3], &[1.0; 2], 2, &NONE).is_err());
        let bad = MatchConfig {
            ratio: Some(1.5),
            ..NONE
        };
        assert!(match_descriptors(&[1.0; 2], &[1.0; 2], 2, &bad).is_err());
        assert!(match_descriptors(&[], &[1.0; 2], 2, &NONE)
            .unwrap()
            .is_empty());
    }
}
