//! Fusion of PDR steps with relocalization fixes in a robust factor graph (paper section III-C).
//!
//! - [`robust`]: robust kernels (none, Tukey eq. 11, Huber, Cauchy).
//! - [`factors`]: the factors of the paper's model (eq. 8, 9) and of the heading model.
//! - [`smoother`]: the incremental chain smoother (iSAM2 specialised to a chain).
//! - [`batch`]: the batch IRLS/Levenberg-Marquardt reference solver.

pub mod batch;
pub mod factors;
pub mod robust;
pub mod smoother;
