//! VLAD global descriptors (Jégou et al. 2010; Arandjelović & Zisserman, "All about VLAD",
//! 2013) over a [`Vocabulary`] of the map's own local descriptors.
//!
//! For an image with local descriptors `x_i`: each is assigned to its nearest centre `c(i)`;
//! block `c` of the VLAD vector is `Σ_{c(i)=c} (x_i − μ_c)` (residual aggregation). Then, in
//! this order: intra-normalisation (each block L2-normalised on its own, so bursty clusters
//! cannot dominate), power normalisation (signed square root of each component), final L2
//! normalisation. The result has `k · dim` components (4096 for k = 64 and XFeat's 64-D
//! descriptors); an image without local descriptors gives the zero vector (cosine 0 to
//! everything).

use rayon::prelude::*;

use super::kmeans::Vocabulary;
use crate::{Error, Result};

/// L2-normalises `v` in place (a zero vector stays zero).
pub fn l2_normalize(v: &mut [f32]) {
    let n: f32 = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    if n > 0.0 {
        v.iter_mut().for_each(|x| *x /= n);
    }
}

/// The VLAD vector of one image's local descriptors (`n * vocab.dim` values).
///
/// # Errors
/// [`Error::Config`] when the data are not rows of the vocabulary's dimension.
pub fn vlad(vocab: &Vocabulary, descriptors: &[f32]) -> Result<Vec<f32>> {
    let dim = vocab.dim;
    if dim == 0 || descriptors.len() % dim != 0 {
        return Err(Error::Config(format!(
            "VLAD: {} values are not rows of the vocabulary's dimension {dim}",
            descriptors.len()
        )));
    }
    let mut out = vec![0f32; vocab.k * dim];
    for d in descriptors.chunks_exact(dim) {
        let (c, _) = vocab.assign(d);
        let block = &mut out[c * dim..(c + 1) * dim];
        for ((o, x), m) in block.iter_mut().zip(d).zip(vocab.center(c)) {
            *o += x - m;
        }
    }
    for block in out.chunks_exact_mut(dim) {
        l2_normalize(block);
    }
    for v in out.iter_mut() {
        *v = v.signum() * v.abs().sqrt();
    }
    l2_normalize(&mut out);
    Ok(out)
}

/// VLAD of many images in parallel (order kept).
///
/// # Errors
/// The first image whose descriptors do not fit the vocabulary.
pub fn vlad_many(vocab: &Vocabulary, images: &[&[f32]]) -> Result<Vec<Vec<f32>>> {
    images.par_iter().map(|d| vlad(vocab, d)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vocab() -> Vocabulary {
        Vocabulary {
            k: 2,
            dim: 2,
            seed: 0,
            centers: vec![1.0, 0.0, 0.0, 1.0],
        }
    }

    #[test]
    fn residuals_are_aggregated_and_normalised_in_order() {
        // Two descriptors near centre 0 (residuals (0, 0.3) and (0, 0.1)), one near centre 1
        // (residual (-0.4, 0)): block 0 = (0, 0.4) -> (0, 1); block 1 -> (-1, 0); signed sqrt
        // keeps ±1 and 0; final L2 -> 1/sqrt(2).
        let d = [1.0, 0.3, 1.0, 0.1, -0.4, 1.0];
        let v = vlad(&vocab(), &d).expect("vlad");
        let h = 1.0 / 2f32.sqrt();
        let want = [0.0, h, -h, 0.0];
        for (a, b) in v.iter().zip(want) {
            assert!((a - b).abs() < 1e-6, "{v:?}");
        }
    }

    #[test]
    fn power_normalisation_flattens_a_block() {
        // One residual (0.6, 0.8) in block 0: intra-norm keeps it, sqrt gives (0.775, 0.894).
        let v = vlad(&vocab(), &[1.6, 0.8]).expect("vlad");
        let (a, b) = (0.6f32.sqrt(), 0.8f32.sqrt());
        let n = (a * a + b * b).sqrt();
        assert!(
            (v[0] - a / n).abs() < 1e-6 && (v[1] - b / n).abs() < 1e-6,
            "{v:?}"
        );
        assert_eq!(&v[2..], &[0.0, 0.0]);
        let norm: f32 = v.iter().map(|x| x * x).sum();
        assert!((norm - 1.0).abs() < 1e-6);
    }

    #[test]
    fn empty_and_misshaped_input() {
        let v = vlad(&vocab(), &[]).expect("empty");
        assert!(v.iter().all(|x| *x == 0.0));
        assert!(vlad(&vocab(), &[1.0, 2.0, 3.0]).is_err());
        let many = vlad_many(&vocab(), &[&[1.6, 0.8], &[]]).expect("many");
        assert_eq!(many.len(), 2);
    }
}
