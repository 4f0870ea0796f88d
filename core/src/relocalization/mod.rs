//! Visual relocalization (the paper's section III-B): a query photo's camera pose in the map
//! frame from local features, global retrieval, covisibility clusters and PnP.
//!
//! - [`camera`]: the PnP camera (pinhole + OpenCV distortion) and query intrinsics files.
//! - [`map`]: [`LocalizationMap`], the in-memory map (filled by `reloc-pdr-maps`).
//! - [`config`]: [`RelocConfig`] (top-k, cluster size, PnP, early stop, aliasing check).
//! - [`prior`]: the optional PDR position prior and the k-d tree of camera centres.
//! - [`cluster`]: scene clusters of the retrieved images.
//! - [`pnp`]: OpenCV PnP RANSAC (AP3P) + LM refinement.
//! - [`uncertainty`]: the covariance of a PnP camera centre from its inliers.
//! - [`relocalizer`]: [`Relocalizer::localize`], the whole query.
//! - [`queries`]: query lists (folder, `images.csv`, hloc lists) and `camera.json`.
//! - [`batch`]: many queries on worker threads, the per-query CSV log.
//! - [`results`]: hloc's results file (`name qw qx qy qz tx ty tz`).

pub mod batch;
pub mod camera;
pub mod cluster;
pub mod config;
pub mod map;
pub mod pnp;
pub mod prior;
pub mod queries;
pub mod relocalizer;
pub mod results;
pub mod uncertainty;

pub use batch::{localize_all, median_p90, write_log, BatchQuery};
pub use camera::{read_queries_with_intrinsics, QueryCamera};
pub use cluster::{scene_clusters, Cluster};
pub use config::{AliasingCheck, PnpConfig, RelocConfig};
pub use map::{features_from_parts, DbImage, FeatureModelId, GlobalSource, LocalizationMap};
pub use pnp::{solve_pnp, PnpPose};
pub use prior::{CentreIndex, PositionPrior};
pub use queries::{check_photos_exist, read_clock_offset, read_query_list, QuerySpec};
pub use relocalizer::{
    ClusterTrial, PhotoSkipped, QueryNets, QueryOutcome, QueryPose, Relocalizer, StageTimes,
};
pub use results::{read_results, write_results, LocalizedImage};
