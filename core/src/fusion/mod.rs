//! Fusion of PDR steps with relocalization fixes in a robust factor graph (paper section III-C).
//!
//! - [`robust`]: robust kernels (none, Tukey eq. 11, Huber, Cauchy).
//! - [`factors`]: the factors of the paper's model (eq. 8, 9) and of the heading model.
//! - [`frame`]: the robust frame start (`map_from_pdr` from several fixes).
//! - [`smoother`]: the incremental chain smoother (iSAM2 specialised to a chain).
//! - [`batch`]: the batch IRLS/Levenberg-Marquardt reference solver.
//! - [`config`]: the `[fusion]` tunables and noise laws.
//! - [`observations`]: the observations CSV (relocalization fixes).
//! - [`factor_log`] and [`replay`]: the GTSAM-replayable factor log and its replay.
//! - [`attach`]: fixes to the nearest step; reported drops.
//! - [`methods`]: `pdr`, `dw`, `ours-paper`, `ours-heading` on the same stream.
//! - [`engine`]: the fusion thread and [`run`].
//! - [`synthetic`]: observation streams with known truth for tests and benchmarks.

pub mod attach;
pub mod batch;
pub mod config;
pub mod engine;
pub mod factor_log;
pub mod factors;
pub mod frame;
pub mod methods;
pub mod observations;
pub mod replay;
pub mod robust;
pub mod smoother;
pub mod synthetic;

pub use config::{FusionConfig, FusionModel};
pub use engine::{run, Event, Fusion, FusionOutput, FusionSummary, FusionThread};
pub use methods::{Method, MethodOutput};
pub use observations::{read_observations, Fix, Observations};
