//! Shard bookkeeping: which images and pairs a shard `K/N` owns.
//!
//! Images are ordered by id; shard `K` (1-based) owns the images at positions `p` with
//! `p mod N = K − 1`, and the pairs `(a, b)`, `a < b`, whose first image `a` it owns. A shard
//! extracts the features of its images (storing them) and of the partners its pairs need
//! (not stored: the partner's own shard stores them), then matches and verifies its pairs.
//! Every image and every pair belongs to exactly one shard.

use std::collections::BTreeMap;
use std::fmt;
use std::str::FromStr;

use reloc_pdr_core::Error;

/// Shard `index` of `count` (1-based).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ShardSpec {
    /// 1-based index.
    pub index: u32,
    /// Number of shards.
    pub count: u32,
}

impl ShardSpec {
    /// A checked spec.
    ///
    /// # Errors
    /// [`Error::Config`] unless `1 ≤ index ≤ count`.
    pub fn new(index: u32, count: u32) -> Result<Self, Error> {
        if count == 0 || index == 0 || index > count {
            return Err(Error::Config(format!(
                "shard {index}/{count}: need 1 <= K <= N"
            )));
        }
        Ok(Self { index, count })
    }

    /// The spec from a 0-based array index (Slurm's `SLURM_ARRAY_TASK_ID` with `--array=0-N-1`,
    /// Kubernetes' `JOB_COMPLETION_INDEX`).
    ///
    /// # Errors
    /// As [`ShardSpec::new`].
    pub fn from_zero_based(index0: u32, count: u32) -> Result<Self, Error> {
        Self::new(index0.saturating_add(1), count)
    }

    /// The owned image ids, from all image ids.
    pub fn owned_images(&self, ids: &[u32]) -> Vec<u32> {
        let mut sorted = ids.to_vec();
        sorted.sort_unstable();
        sorted
            .into_iter()
            .enumerate()
            .filter(|(p, _)| *p as u32 % self.count == self.index - 1)
            .map(|(_, id)| id)
            .collect()
    }

    /// The shard (1-based) owning each image id.
    pub fn owners(ids: &[u32], count: u32) -> BTreeMap<u32, u32> {
        let mut sorted = ids.to_vec();
        sorted.sort_unstable();
        sorted
            .into_iter()
            .enumerate()
            .map(|(p, id)| (id, p as u32 % count + 1))
            .collect()
    }
}

impl fmt::Display for ShardSpec {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl FromStr for ShardSpec {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self, Error> {
        let bad = || Error::Config(format!("shard `{s}`: expected K/N, e.g. 2/8"));
        let (k, n) = s.split_once('/').ok_or_else(bad)?;
        let k = k.trim().parse().map_err(|_| bad())?;
        let n = n.trim().parse().map_err(|_| bad())?;
        Self::new(k, n)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_images() {
        let ids = [5, 1, 9, 3, 7];
        let a: ShardSpec = "1/2".parse().expect("spec");
        let b: ShardSpec = "2/2".parse().expect("spec");
        assert_eq!(a.owned_images(&ids), vec![1, 5, 9]);
        assert_eq!(b.owned_images(&ids), vec![3, 7]);
        assert_eq!(ShardSpec::owners(&ids, 2)[&7], 2);
        assert_eq!(ShardSpec::from_zero_based(0, 2).expect("z"), a);
        for bad in ["0/2", "3/2", "1/0", "x", "1-2"] {
            assert!(bad.parse::<ShardSpec>().is_err(), "{bad}");
        }
    }
}
