//! The optional position prior from PDR: retrieval restricted to database images whose camera
//! centre lies within a radius of the predicted position (a kiddo k-d tree over the horizontal
//! camera centres).

use kiddo::{ImmutableKdTree, SquaredEuclidean};

use crate::{Error, Result};

/// A predicted position in the map frame and how far off it may be (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionPrior {
    /// Map x, metres.
    pub x: f64,
    /// Map y, metres.
    pub y: f64,
    /// Search radius, metres (e.g. 3 sigma of the fused position).
    pub radius: f64,
}

impl PositionPrior {
    /// Checks that the values are finite and the radius positive.
    ///
    /// # Errors
    /// [`Error::Config`].
    pub fn validate(&self) -> Result<()> {
        if !(self.x.is_finite()
            && self.y.is_finite()
            && self.radius > 0.0
            && self.radius.is_finite())
        {
            return Err(Error::Config(format!(
                "position prior ({}, {}) radius {} is not usable",
                self.x, self.y, self.radius
            )));
        }
        Ok(())
    }
}

/// The database camera centres (x, y) in a k-d tree.
pub struct CentreIndex {
    tree: ImmutableKdTree<f64, 2>,
    count: usize,
}

impl std::fmt::Debug for CentreIndex {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CentreIndex")
            .field("count", &self.count)
            .finish_non_exhaustive()
    }
}

impl CentreIndex {
    /// The tree over `centres` (item `i` is `centres[i]`).
    ///
    /// # Errors
    /// [`Error::Config`] without centres or with a non-finite one.
    pub fn new(centres: &[[f64; 2]]) -> Result<Self> {
        if centres.is_empty() || centres.iter().flatten().any(|v| !v.is_finite()) {
            return Err(Error::Config(
                "camera centre index: no centres, or a non-finite one".into(),
            ));
        }
        let tree = ImmutableKdTree::new_from_slice(centres)
            .map_err(|e| Error::Config(format!("camera centre index: {e:?}")))?;
        Ok(Self {
            tree,
            count: centres.len(),
        })
    }

    /// Indices of the centres within the prior's radius, sorted.
    pub fn within(&self, prior: &PositionPrior) -> Vec<usize> {
        let r2 = prior.radius * prior.radius;
        let mut out: Vec<usize> = self
            .tree
            .query(&[prior.x, prior.y])
            .within::<SquaredEuclidean<f64>>(r2)
            .execute()
            .into_iter()
            .map(|n| n.item as usize)
            .collect();
        out.sort_unstable();
        out
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn radius_search_matches_brute_force() {
        let centres: Vec<[f64; 2]> = (0..200)
            .map(|i| {
                let a = i as f64 * 0.37;
                [a.cos() * i as f64 * 0.1, a.sin() * i as f64 * 0.1]
            })
            .collect();
        let idx = CentreIndex::new(&centres).unwrap();
        let prior = PositionPrior {
            x: 3.0,
            y: -2.0,
            radius: 4.0,
        };
        let want: Vec<usize> = centres
            .iter()
            .enumerate()
            .filter(|(_, c)| (c[0] - 3.0).hypot(c[1] + 2.0) <= 4.0)
            .map(|(i, _)| i)
            .collect();
        assert!(!want.is_empty());
        assert_eq!(idx.within(&prior), want);
        assert!(CentreIndex::new(&[]).is_err());
        assert!(PositionPrior {
            radius: 0.0,
            ..prior
        }
        .validate()
        .is_err());
    }
}
