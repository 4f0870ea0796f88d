//! k-means vocabulary of local descriptors: k-means++ seeding (Arthur & Vassilvitskii 2007)
//! with a fixed ChaCha8 seed, then Lloyd iterations with parallel assignment. Deterministic for
//! a given input, configuration and seed (the reductions are per-cluster sums in input order).

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::{Error, Result};

/// A k-means vocabulary: `k` centres of dimension `dim`, row-major.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Vocabulary {
    /// Number of centres.
    pub k: usize,
    /// Descriptor dimension.
    pub dim: usize,
    /// Seed it was trained with.
    pub seed: u64,
    /// Centres, `k * dim` values.
    pub centers: Vec<f32>,
}

/// Training settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct KMeansConfig {
    /// Number of centres (VLAD: 64).
    pub k: usize,
    /// Random seed (subsampling and k-means++).
    pub seed: u64,
    /// At most this many descriptors are used (a deterministic random subset).
    pub max_samples: usize,
    /// Lloyd iterations at most (stops early when no assignment changes).
    pub iterations: usize,
}

impl Default for KMeansConfig {
    fn default() -> Self {
        Self {
            k: 64,
            seed: 7,
            max_samples: 50_000,
            iterations: 25,
        }
    }
}

/// Squared Euclidean distance.
#[inline]
pub fn dist2(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

impl Vocabulary {
    /// Centre `c`.
    pub fn center(&self, c: usize) -> &[f32] {
        &self.centers[c * self.dim..(c + 1) * self.dim]
    }

    /// Nearest centre of a descriptor and its squared distance (ties: lowest index).
    pub fn assign(&self, d: &[f32]) -> (usize, f32) {
        let mut best = (0usize, f32::INFINITY);
        for c in 0..self.k {
            let e = dist2(d, self.center(c));
            if e < best.1 {
                best = (c, e);
            }
        }
        best
    }

    /// Binary form for the map store: `RPVOCAB1`, then `k`, `dim` (u32 LE), `seed` (u64 LE),
    /// then the centres as f32 LE.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(24 + 4 * self.centers.len());
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&(self.k as u32).to_le_bytes());
        out.extend_from_slice(&(self.dim as u32).to_le_bytes());
        out.extend_from_slice(&self.seed.to_le_bytes());
        for v in &self.centers {
            out.extend_from_slice(&v.to_le_bytes());
        }
        out
    }

    /// Reads [`Vocabulary::to_bytes`] back.
    ///
    /// # Errors
    /// [`Error::Config`] naming the byte offset for a bad magic, a truncated blob or
    /// non-finite values.
    pub fn from_bytes(bytes: &[u8]) -> Result<Self> {
        let bad =
            |offset: usize, m: &str| Error::Config(format!("vocabulary blob, byte {offset}: {m}"));
        if bytes.len() < 24 || &bytes[..8] != MAGIC {
            return Err(bad(0, "not a vocabulary (magic RPVOCAB1 missing)"));
        }
        let u32_at = |o: usize| {
            u32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]) as usize
        };
        let (k, dim) = (u32_at(8), u32_at(12));
        let mut seed = [0u8; 8];
        seed.copy_from_slice(&bytes[16..24]);
        let n = k
            .checked_mul(dim)
            .filter(|&n| n > 0)
            .ok_or_else(|| bad(8, "k or dim is zero or too large"))?;
        let expected = n.checked_mul(4).and_then(|b| b.checked_add(24));
        if expected != Some(bytes.len()) {
            return Err(bad(
                bytes.len(),
                &format!(
                    "{} bytes, {k} x {dim} centres need {}",
                    bytes.len(),
                    24 + 4 * n
                ),
            ));
        }
        let mut centers = Vec::with_capacity(n);
        for (i, c) in bytes[24..].chunks_exact(4).enumerate() {
            let v = f32::from_le_bytes([c[0], c[1], c[2], c[3]]);
            if !v.is_finite() {
                return Err(bad(24 + 4 * i, "non-finite value"));
            }
            centers.push(v);
        }
        Ok(Self {
            k,
            dim,
            seed: u64::from_le_bytes(seed),
            centers,
        })
    }
}

const MAGIC: &[u8; 8] = b"RPVOCAB1";

/// Trains a vocabulary on `data` (`n * dim` values, one descriptor per row).
///
/// # Errors
/// [`Error::Config`] for `dim == 0`, data not a multiple of `dim`, non-finite values, or
/// fewer (distinct) descriptors than `k`.
pub fn train_vocabulary(data: &[f32], dim: usize, config: &KMeansConfig) -> Result<Vocabulary> {
    if dim == 0 || data.len() % dim != 0 {
        return Err(Error::Config(format!(
            "k-means: {} values are not rows of dimension {dim}",
            data.len()
        )));
    }
    if config.k == 0 {
        return Err(Error::Config("k-means: k must be at least 1".into()));
    }
    if data.iter().any(|v| !v.is_finite()) {
        return Err(Error::Config("k-means: non-finite descriptor value".into()));
    }
    let n_all = data.len() / dim;
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    // Deterministic subsample: partial Fisher-Yates over the row indices.
    let mut idx: Vec<usize> = (0..n_all).collect();
    let n = n_all.min(config.max_samples.max(config.k));
    for i in 0..n {
        let j = rng.random_range(i..n_all);
        idx.swap(i, j);
    }
    idx.truncate(n);
    idx.sort_unstable();
    let rows: Vec<&[f32]> = idx.iter().map(|&i| &data[i * dim..(i + 1) * dim]).collect();
    if rows.len() < config.k {
        return Err(Error::Config(format!(
            "k-means: {} descriptors for k = {}",
            rows.len(),
            config.k
        )));
    }
    // k-means++ seeding.
    let k = config.k;
    let mut centers: Vec<f32> = Vec::with_capacity(k * dim);
    let first = rng.random_range(0..rows.len());
    centers.extend_from_slice(rows[first]);
    let mut d2: Vec<f32> = rows.par_iter().map(|r| dist2(r, rows[first])).collect();
    for c in 1..k {
        let total: f64 = d2.iter().map(|&v| v as f64).sum();
        if !(total > 0.0) {
            return Err(Error::Config(format!(
                "k-means: only {c} distinct descriptors for k = {k}"
            )));
        }
        let target = rng.random::<f64>() * total;
        let mut acc = 0.0;
        let mut pick = rows.len() - 1;
        for (i, &v) in d2.iter().enumerate() {
            acc += v as f64;
            if acc >= target && v > 0.0 {
                pick = i;
                break;
            }
        }
        let new = rows[pick].to_vec();
        d2.par_iter_mut()
            .zip(rows.par_iter())
            .for_each(|(d, r)| *d = d.min(dist2(r, &new)));
        centers.extend_from_slice(&new);
    }
    let mut vocab = Vocabulary {
        k,
        dim,
        seed: config.seed,
        centers,
    };
    // Lloyd iterations.
    let mut assignment: Vec<usize> = vec![usize::MAX; rows.len()];
    for it in 0..config.iterations {
        let next: Vec<(usize, f32)> = rows.par_iter().map(|r| vocab.assign(r)).collect();
        let changed = next
            .iter()
            .zip(&assignment)
            .filter(|((a, _), b)| a != *b)
            .count();
        assignment = next.iter().map(|(a, _)| *a).collect();
        let mut sums = vec![0f64; k * dim];
        let mut counts = vec![0usize; k];
        for (r, &a) in rows.iter().zip(&assignment) {
            counts[a] += 1;
            for (s, v) in sums[a * dim..(a + 1) * dim].iter_mut().zip(r.iter()) {
                *s += *v as f64;
            }
        }
        // Empty clusters take the rows farthest from their centres.
        let mut far: Vec<(usize, f32)> = next
            .iter()
            .copied()
            .enumerate()
            .map(|(i, (_, e))| (i, e))
            .collect();
        far.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
        let mut far_iter = far.into_iter();
        for c in 0..k {
            let dst = &mut vocab.centers[c * dim..(c + 1) * dim];
            if counts[c] == 0 {
                if let Some((i, _)) = far_iter.next() {
                    dst.copy_from_slice(rows[i]);
                }
            } else {
                for (d, s) in dst.iter_mut().zip(&sums[c * dim..(c + 1) * dim]) {
                    *d = (*s / counts[c] as f64) as f32;
                }
            }
        }
        tracing::debug!(iteration = it, changed, "k-means");
        if changed == 0 {
            break;
        }
    }
    Ok(vocab)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Three well-separated blobs in 4-D.
    fn blobs() -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let means = [
            [5.0, 0.0, 0.0, 0.0],
            [0.0, 5.0, 0.0, 0.0],
            [0.0, 0.0, 0.0, 5.0],
        ];
        let mut out = Vec::new();
        for i in 0..300 {
            let m = means[i % 3];
            for v in m {
                out.push(v + rng.random_range(-0.5f32..0.5));
            }
        }
        out
    }

    #[test]
    fn finds_the_blobs_deterministically() {
        let cfg = KMeansConfig {
            k: 3,
            ..KMeansConfig::default()
        };
        let v = train_vocabulary(&blobs(), 4, &cfg).expect("train");
        let mut found = [false; 3];
        for c in 0..3 {
            let ctr = v.center(c);
            let which = (0..4)
                .max_by(|&a, &b| ctr[a].total_cmp(&ctr[b]))
                .unwrap_or(0);
            let slot = match which {
                0 => 0,
                1 => 1,
                _ => 2,
            };
            assert!(ctr[which] > 4.5 && ctr[which] < 5.5, "{ctr:?}");
            found[slot] = true;
        }
        assert!(found.iter().all(|f| *f));
        let again = train_vocabulary(&blobs(), 4, &cfg).expect("train");
        assert_eq!(v, again);
        let other =
            train_vocabulary(&blobs(), 4, &KMeansConfig { seed: 99, ..cfg }).expect("train");
        assert_eq!(other.seed, 99);
    }

    #[test]
    fn bad_input_is_refused() {
        let cfg = KMeansConfig {
            k: 3,
            ..KMeansConfig::default()
        };
        assert!(train_vocabulary(&[1.0; 7], 4, &cfg).is_err());
        assert!(
            train_vocabulary(&[1.0; 8], 4, &cfg).is_err(),
            "2 rows for k = 3"
        );
        assert!(
            train_vocabulary(&[1.0; 40], 4, &cfg).is_err(),
            "identical rows"
        );
        let mut d = blobs();
        d[5] = f32::NAN;
        assert!(train_vocabulary(&d, 4, &cfg).is_err());
    }

    #[test]
    fn bytes_round_trip_and_truncation_is_reported() {
        let cfg = KMeansConfig {
            k: 3,
            ..KMeansConfig::default()
        };
        let v = train_vocabulary(&blobs(), 4, &cfg).expect("train");
        let b = v.to_bytes();
        assert_eq!(Vocabulary::from_bytes(&b).expect("read"), v);
        let e = Vocabulary::from_bytes(&b[..b.len() - 3]).expect_err("truncated");
        assert!(e.to_string().contains("byte"), "{e}");
        assert!(Vocabulary::from_bytes(b"garbage garbage garbage!").is_err());
        let json = serde_json::to_string(&v).expect("json");
        let back: Vocabulary = serde_json::from_str(&json).expect("json");
        assert_eq!(back, v);
    }
}
