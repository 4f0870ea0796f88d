//! Brute-force descriptor matching: nearest neighbour on L2-normalised descriptors, with a
//! mutual check and/or Lowe's ratio test, and named presets per feature.
//!
//! For unit vectors `|a - b|^2 = 2 - 2 a.b`, so the nearest neighbour is the largest dot
//! product. Similarities are computed a block of rows at a time as one matrix product
//! (`ndarray`'s `matrixmultiply` GEMM, f32), the blocks in parallel with rayon; each block
//! also yields its best row for every column, which gives the reverse nearest neighbours for
//! the mutual check without a second pass. Both scans of a block (best two per row, best row
//! per column) run eight lanes at a time (`wide::f32x8`): written as plain loops with branches
//! they took more time than the GEMM itself, and the compiler did not vectorize them.
//!
//! Written by hand rather than through OpenCV's `BFMatcher`: the workspace builds OpenCV
//! without `features2d`, the job is a GEMM plus a scan, and the ratio test, mutual check and
//! similarity floor together are a few lines here (`knnMatch` + filtering in OpenCV would need
//! two passes and copies into `Mat`).

use ndarray::{ArrayView2, Axis};
use rayon::prelude::*;
use wide::{f32x8, CmpGt};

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

/// One block's rows (best two each) and, per column, its best row.
type Block = (Vec<RowBest>, ColumnBest);

/// Lanes of the SIMD scans below (`wide`'s `f32x8`). Written with branches, the scans cost
/// more than the GEMM; the compiler does not vectorize them on its own.
const LANES: usize = 8;

/// Indices are carried in `f32` lanes beside the values: exact below 2^24.
const MAX_SET: usize = 1 << 24;

fn lanes_of(v: &[f32]) -> f32x8 {
    f32x8::new(std::array::from_fn(|l| v[l]))
}

/// The best and second-best similarity of a row; the first index wins ties, as a plain
/// left-to-right scan with `>` would give.
fn row_best_two(row: &[f32]) -> RowBest {
    let mut m1 = f32x8::splat(f32::NEG_INFINITY);
    let mut m2 = m1;
    let mut i1 = f32x8::splat(0.0);
    let mut idx = f32x8::new([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]);
    let step = f32x8::splat(LANES as f32);
    let lanes = row.chunks_exact(LANES);
    let rest = lanes.remainder();
    for v in lanes {
        let x = lanes_of(v);
        let gt = x.cmp_gt(m1);
        m2 = m2.fast_max(gt.blend(m1, x));
        i1 = gt.blend(idx, i1);
        m1 = gt.blend(x, m1);
        idx += step;
    }
    let (m1, m2, i1) = (m1.to_array(), m2.to_array(), i1.to_array());
    // The lane with the largest best (lowest index on ties) wins; the others' bests compete
    // with its second best.
    let w = (0..LANES).fold(0, |w, l| {
        if m1[l] > m1[w] || (m1[l] == m1[w] && i1[l] < i1[w]) {
            l
        } else {
            w
        }
    });
    let mut rb = RowBest {
        best: i1[w] as usize,
        s1: m1[w],
        s2: (0..LANES)
            .map(|l| if l == w { m2[l] } else { m1[l] })
            .fold(f32::NEG_INFINITY, |a, b| if b > a { b } else { a }),
    };
    let offset = row.len() - rest.len();
    for (j, &x) in rest.iter().enumerate() {
        if x > rb.s1 {
            rb.s2 = rb.s1;
            rb.s1 = x;
            rb.best = offset + j;
        } else if x > rb.s2 {
            rb.s2 = x;
        }
    }
    rb
}

/// Per column of a similarity matrix, its best value and the first row that has it (as `f32`).
struct ColumnBest {
    value: Vec<f32>,
    row: Vec<f32>,
}

impl ColumnBest {
    fn new(n: usize) -> Self {
        Self {
            value: vec![f32::NEG_INFINITY; n],
            row: vec![-1.0; n],
        }
    }

    /// Takes row `r` into account (rows in increasing order).
    fn update(&mut self, row: &[f32], r: usize) {
        let rf = r as f32;
        let rv = f32x8::splat(rf);
        let mut values = self.value.chunks_exact_mut(LANES);
        let mut rows = self.row.chunks_exact_mut(LANES);
        let mut xs = row.chunks_exact(LANES);
        for ((v, i), x) in (&mut values).zip(&mut rows).zip(&mut xs) {
            let (x, old) = (lanes_of(x), lanes_of(v));
            let gt = x.cmp_gt(old);
            v.copy_from_slice(&gt.blend(x, old).to_array());
            i.copy_from_slice(&gt.blend(rv, lanes_of(i)).to_array());
        }
        let tail = values
            .into_remainder()
            .iter_mut()
            .zip(rows.into_remainder())
            .zip(xs.remainder());
        for ((v, i), &x) in tail {
            if x > *v {
                *v = x;
                *i = rf;
            }
        }
    }

    /// Takes a later block's columns into account.
    fn merge(&mut self, later: &Self) {
        for (k, (&x, &r)) in later.value.iter().zip(&later.row).enumerate() {
            if x > self.value[k] {
                self.value[k] = x;
                self.row[k] = r;
            }
        }
    }
}

fn l2_from_similarity(s: f32) -> f32 {
    (2.0 - 2.0 * s).max(0.0).sqrt()
}

/// The nearest neighbour of one descriptor of the first set in the second set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    /// Index of the nearest descriptor in the second set.
    pub b: usize,
    /// Dot product with it (cosine similarity).
    pub similarity: f32,
    /// Dot product with the second nearest (`-inf` when the second set has one descriptor).
    pub second_similarity: f32,
    /// True when this descriptor is also the nearest neighbour of `b` in the first set.
    pub mutual: bool,
}

impl MatchConfig {
    /// Whether a nearest neighbour passes this setting; its L2 distance when it does.
    pub fn accept(&self, n: &Neighbour) -> Option<f32> {
        if self.mutual && !n.mutual {
            return None;
        }
        if self.min_similarity.is_some_and(|m| n.similarity <= m) {
            return None;
        }
        let d1 = l2_from_similarity(n.similarity);
        if let Some(ratio) = self.ratio {
            if n.second_similarity.is_finite()
                && d1 >= ratio * l2_from_similarity(n.second_similarity)
            {
                return None;
            }
        }
        Some(d1)
    }
}

/// For every descriptor of `a`, its nearest neighbour in `b` (row-major, `dim` each, unit
/// norm). Empty when either set is empty.
///
/// # Errors
/// [`Error::Config`] when the slices are not multiples of `dim`.
pub fn nearest_neighbours(a: &[f32], b: &[f32], dim: usize) -> Result<Vec<Neighbour>> {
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
    if na.max(nb) >= MAX_SET {
        return Err(Error::Config(format!(
            "descriptor sets of {na} and {nb}: at most {MAX_SET} each"
        )));
    }
    let av = ArrayView2::from_shape((na, dim), a).map_err(|e| Error::Config(e.to_string()))?;
    let bv = ArrayView2::from_shape((nb, dim), b).map_err(|e| Error::Config(e.to_string()))?;
    let bt = bv.t();
    let chunks: Vec<ArrayView2<'_, f32>> = av.axis_chunks_iter(Axis(0), BLOCK_ROWS).collect();
    let blocks: Vec<Block> = chunks
        .into_par_iter()
        .enumerate()
        .map(|(k, chunk)| {
            let sim = chunk.dot(&bt);
            let row0 = k * BLOCK_ROWS;
            let mut cols = ColumnBest::new(nb);
            let rows = sim
                .outer_iter()
                .enumerate()
                .map(|(r, row)| {
                    let row = row.as_slice().expect("a fresh GEMM result is row-major");
                    cols.update(row, row0 + r);
                    row_best_two(row)
                })
                .collect();
            (rows, cols)
        })
        .collect();
    // Reverse nearest neighbour of each column: the first block's row wins ties.
    let mut col_best = ColumnBest::new(nb);
    for (_, cols) in &blocks {
        col_best.merge(cols);
    }
    Ok(blocks
        .iter()
        .flat_map(|(rows, _)| rows.iter())
        .enumerate()
        .map(|(i, rb)| Neighbour {
            b: rb.best,
            similarity: rb.s1,
            second_similarity: rb.s2,
            mutual: col_best.row[rb.best] == i as f32,
        })
        .collect())
}

/// The matches among `neighbours` (from [`nearest_neighbours`]) that pass `config`, sorted
/// by `a`.
pub fn filter_matches(neighbours: &[Neighbour], config: &MatchConfig) -> Vec<Match> {
    neighbours
        .iter()
        .enumerate()
        .filter_map(|(a, n)| {
            config.accept(n).map(|distance| Match {
                a,
                b: n.b,
                distance,
            })
        })
        .collect()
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
    Ok(filter_matches(&nearest_neighbours(a, b, dim)?, config))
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
    fn simd_scans_keep_the_first_index_on_ties() {
        // Small integer components: every dot product is exact, so ties are exact, and the
        // set sizes leave remainders after the 8-lane chunks and span several row blocks.
        let dim = 3;
        let mut state = 7u64;
        let mut digit = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 33) % 3) as f32
        };
        for (na, nb) in [(1, 1), (5, 13), (37, 21), (300, 203)] {
            let a: Vec<f32> = (0..na * dim).map(|_| digit()).collect();
            let b: Vec<f32> = (0..nb * dim).map(|_| digit()).collect();
            let dot = |i: usize, j: usize| -> f32 {
                (0..dim).map(|k| a[i * dim + k] * b[j * dim + k]).sum()
            };
            let got = nearest_neighbours(&a, &b, dim).unwrap();
            for (i, n) in got.iter().enumerate() {
                let (mut best, mut s1, mut s2) = (0, f32::NEG_INFINITY, f32::NEG_INFINITY);
                for j in 0..nb {
                    let s = dot(i, j);
                    if s > s1 {
                        (s2, s1, best) = (s1, s, j);
                    } else if s > s2 {
                        s2 = s;
                    }
                }
                let first_row =
                    (0..na).fold(0, |r, ii| if dot(ii, best) > dot(r, best) { ii } else { r });
                assert_eq!(
                    (n.b, n.similarity, n.second_similarity),
                    (best, s1, s2),
                    "{na}x{nb} row {i}"
                );
                assert_eq!(n.mutual, first_row == i, "{na}x{nb} row {i}");
            }
        }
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
