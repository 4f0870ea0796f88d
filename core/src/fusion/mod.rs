//! Fusion of PDR steps with relocalization fixes in a robust factor graph (paper section III-C).
//!
//! - [`robust`]: robust kernels (none, Tukey eq. 11, Huber, Cauchy).
//! - [`factors`]: the factors of the paper's model (eq. 8, 9) and of the heading model.
//! - [`smoother`]: the incremental chain smoother (iSAM2 specialised to a chain).
//! - [`batch`]: the batch IRLS/Levenberg-Marquardt reference solver.
//! - [`config`]: the `[fusion]` tunables and noise laws.
//! - [`observations`]: the observations CSV (relocalization fixes).
//! - [`factor_log`] and [`replay`]: the GTSAM-replayable factor log and its replay.

pub mod batch;
pub mod config;
pub mod factor_log;
pub mod factors;
pub mod observations;
pub mod replay;
pub mod robust;
pub mod smoother;
