//! The live pipeline of the paper (Fig. 1): IMU samples stream into PDR; each detected step
//! sends the photo nearest in time to a pool of relocalization workers (PDR never waits); each
//! pose that comes back is fused, attached to the step it was taken at.
//!
//! - [`photos`]: the photo stream on the IMU clock and the photo of a step.
//! - [`localizer`]: the [`PhotoLocalizer`] trait the pipeline is generic over, jobs, answers.
//! - [`map_localizer`]: [`map_localizer::MapLocalizer`], the map relocalizer as a worker.
//! - [`pool`]: the worker pool (one localizer per thread).
//! - [`sequencer`]: the order of steps and fixes given to the fusion; fixes moved to step time.
//! - [`prior`]: the optional position prior from the fused live estimate.
//! - [`pipeline`]: [`run_live`], statistics.
//! - [`output`]: the observations file of every fix and the per-photo log.
//! - [`replay`]: PDR fused with the fixes of an observations file (no relocalization).

pub mod localizer;
pub mod map_localizer;
pub mod output;
pub mod photos;
pub mod pipeline;
pub mod pool;
pub mod prior;
pub mod replay;
pub mod sequencer;

pub use localizer::{CameraPose, LocalizeAnswer, LocalizeJob, PhotoLocalizer, PriorHint};
pub use photos::{CameraStream, Photo, PhotoStream};
pub use pipeline::{run_live, JobRecord, LiveConfig, LiveOutput, LiveStats, Percentiles, Progress};
pub use prior::PriorConfig;
