//! [`RelocConfig`]: the settings of one relocalizer, with their ranges.

use crate::features::MatchConfig;
use crate::{Error, Result};

/// PnP RANSAC settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PnpConfig {
    /// Largest reprojection error of an inlier, pixels (at the query image's resolution).
    /// [`PNP_THRESHOLD_PX`] by default.
    pub max_error_px: f64,
    /// RANSAC iterations (OpenCV's cap; it stops earlier at `confidence`).
    pub iterations: i32,
    /// RANSAC confidence.
    pub confidence: f64,
    /// Fewest 2-D/3-D correspondences PnP is tried on.
    pub min_correspondences: usize,
    /// A pose is returned only with at least this many inliers after refinement.
    pub min_inliers: u32,
    /// RANSAC samples only from this many correspondences, those of the most similar
    /// descriptors (`None`: from all). Inliers are then counted, and the pose refined, on all
    /// of them. True matches are the similar ones, so the sample set has a far higher inlier
    /// ratio: RANSAC needs fewer iterations, each projects fewer points.
    pub ransac_points: Option<usize>,
}

/// Default [`PnpConfig::max_error_px`]. A looser threshold lets a pose shifted along a long
/// corridor keep its far points as inliers while the near ones fit a repeated pattern (floor
/// tiles) one period away: on `corridor` seed 1, 8 px put 33 % of the photos more than 5 m off,
/// 4 px 21 % (a training figure; docs/RESULTS.md, "Table I setting").
pub const PNP_THRESHOLD_PX: f64 = 4.0;

/// Default [`RelocConfig::max_cluster`]: the paper allows up to 20 images per cluster; 10 (the
/// seed and its 9 most covisible images) keeps the correspondences on the images that see the
/// query's scene best. On corridor seed 1 (every 7th photo; a training figure) it raised recall at
/// (0.25 m, 2°) from 70.7 to 76.0 % and cut the latency 37 %, with 17.3 instead of 14.0 % wrong
/// places without a prior; on overcast and `tiny`, where nothing was chosen, recall rose by 2
/// points and latency fell 17-61 % (overcast: 7.9 instead of 5.9 % wrong places). On the real
/// lund photos (a 20-image map, where a cluster of 20 is the whole map) it costs: one of nine
/// held-out photos is no longer localized (22 inliers with 20), and `lund_holdout`'s 25.jpg goes
/// from right to 0.40 units, 13.8° off. `--max-cluster 20` is the paper's setting.
pub const MAX_CLUSTER: usize = 10;

/// Default [`RelocConfig::prior_max_cluster`]: with a position prior every candidate image is
/// already near the photo, so the cluster need not reach far for the right images. Smaller
/// clusters also keep more correspondences: the ambiguity filter drops a query keypoint as
/// soon as one cluster image matches it to a repeated instance of its pattern, and each extra
/// image is another chance of that. On corridor seed 1 with `--prior` (a training figure) 6
/// instead of 10 raised the median inliers of a fix from 107 to 166, so the early stop is
/// reached and 1.9 clusters are no longer tried per photo; latency 169 -> 109 ms median, no fix
/// more than 0.5 m off (6 before). docs/RESULTS.md has overcast, night and `tiny`.
pub const PRIOR_MAX_CLUSTER: usize = 6;

/// Default [`RelocConfig::ambiguity_m`]: further apart than this, two 3-D points matched by one
/// query keypoint are two instances of a pattern, not one feature triangulated twice.
pub const AMBIGUITY_M: f64 = 0.25;

/// Default [`PnpConfig::ransac_points`] (chosen on `tiny` seed 7: a training figure).
pub const RANSAC_POINTS: usize = 200;

impl Default for PnpConfig {
    fn default() -> Self {
        Self {
            max_error_px: PNP_THRESHOLD_PX,
            iterations: 1000,
            confidence: 0.9999,
            min_correspondences: 12,
            min_inliers: 12,
            ransac_points: Some(RANSAC_POINTS),
        }
    }
}

/// The check of a PnP pose against the database cameras that support it (perceptual aliasing):
/// the query camera must be near one of the cluster images that support it (at least 10 % of
/// the inliers) and look the same way.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AliasingCheck {
    /// Largest distance between the query camera centre and the supporting image's, metres.
    pub max_distance_m: f64,
    /// Largest angle between the two viewing directions, degrees.
    pub max_angle_deg: f64,
}

impl Default for AliasingCheck {
    fn default() -> Self {
        Self {
            max_distance_m: 8.0,
            max_angle_deg: 60.0,
        }
    }
}

/// Settings of a [`super::Relocalizer`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RelocConfig {
    /// Database images retrieved by global descriptor (the paper's k; default 10).
    pub top_k: usize,
    /// Largest scene cluster (the retrieved image and its most covisible images;
    /// [`MAX_CLUSTER`] by default).
    pub max_cluster: usize,
    /// Largest scene cluster when a position prior restricts retrieval
    /// ([`PRIOR_MAX_CLUSTER`] by default).
    pub prior_max_cluster: usize,
    /// Covisible images sharing fewer 3-D points than this stay out of a cluster.
    pub min_shared_points: u32,
    /// Matching preset; `None` uses the map's feature preset ([`MatchConfig::preset`]).
    pub matching: Option<MatchConfig>,
    /// PnP.
    pub pnp: PnpConfig,
    /// Stop trying clusters once a pose has this many inliers.
    pub early_stop_inliers: u32,
    /// The aliasing check; `None` turns it off.
    pub aliasing: Option<AliasingCheck>,
    /// Match the query once per cluster against one descriptor per 3-D point of the cluster,
    /// instead of against each cluster image (the paper's way, the default): about a track
    /// length fewer descriptors to compare, and each query keypoint gives at most one
    /// correspondence per cluster.
    pub match_cluster_points: bool,
    /// Query keypoints kept (the best-scored); `None` uses the map's budget
    /// ([`super::LocalizationMap::keypoint_budget`]): more query keypoints than the database
    /// images have only add matching cost.
    pub query_keypoints: Option<usize>,
    /// Drops a query keypoint whose matches in the cluster images lead to 3-D points more
    /// than this far apart (metres): a repeated pattern (floor tiles, doors) matched at
    /// different instances. Matches within it are one feature: only the most similar is kept.
    /// `None`: every (query keypoint, 3-D point) pair is a correspondence, as in hloc.
    /// [`AMBIGUITY_M`] by default.
    pub ambiguity_m: Option<f64>,
}

impl Default for RelocConfig {
    fn default() -> Self {
        Self {
            top_k: 10,
            max_cluster: MAX_CLUSTER,
            prior_max_cluster: PRIOR_MAX_CLUSTER,
            min_shared_points: 1,
            matching: None,
            pnp: PnpConfig::default(),
            early_stop_inliers: 150,
            aliasing: Some(AliasingCheck::default()),
            query_keypoints: None,
            match_cluster_points: false,
            ambiguity_m: Some(AMBIGUITY_M),
        }
    }
}

impl RelocConfig {
    /// One cluster limit for queries with and without a prior (`--max-cluster`).
    pub fn set_max_cluster(&mut self, n: usize) {
        self.max_cluster = n;
        self.prior_max_cluster = n;
    }

    /// Checks the ranges.
    ///
    /// # Errors
    /// [`Error::Config`] naming the field.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: &str| Err(Error::Config(format!("relocalization: {m}")));
        if self.top_k == 0 {
            return bad("top_k must be at least 1");
        }
        if self.max_cluster == 0 || self.prior_max_cluster == 0 {
            return bad("max_cluster and prior_max_cluster must be at least 1");
        }
        let p = &self.pnp;
        if !(p.max_error_px > 0.0 && p.max_error_px.is_finite()) {
            return bad("pnp.max_error_px must be positive");
        }
        if p.iterations < 1 || !(p.confidence > 0.0 && p.confidence < 1.0) {
            return bad("pnp needs iterations >= 1 and 0 < confidence < 1");
        }
        if self.query_keypoints == Some(0) {
            return bad("query_keypoints must be at least 1");
        }
        if self
            .ambiguity_m
            .is_some_and(|d| !(d > 0.0 && d.is_finite()))
        {
            return bad("ambiguity_m must be a positive distance");
        }
        if p.ransac_points.is_some_and(|n| n < 4) {
            return bad("pnp.ransac_points must be at least 4");
        }
        if p.min_correspondences < 4 {
            return bad("pnp.min_correspondences must be at least 4");
        }
        if let Some(a) = &self.aliasing {
            if !(a.max_distance_m > 0.0 && a.max_angle_deg > 0.0) {
                return bad("aliasing check needs positive max_distance_m and max_angle_deg");
            }
        }
        if let Some(m) = &self.matching {
            m.validate()?;
        }
        Ok(())
    }
}
