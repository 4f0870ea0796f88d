//! ReLoc-PDR core: everything that runs on the phone side of the pipeline.
//!
//! Frames and units: metres, seconds, radians. The map frame is right-handed with z up;
//! "horizontal" means x, y. Headings are counter-clockwise from +x. Transforms are named
//! `b_from_a` (a point in frame `a` maps to frame `b`).
#![deny(missing_docs)]
#![warn(clippy::unwrap_used)]

pub mod error;
pub mod features;
pub mod fusion;
pub mod geometry;
pub mod imu;
pub mod io;
pub mod live;
pub mod pdr;
pub mod relocalization;
pub mod retrieval;
pub mod shared_data;
pub mod stats;
pub mod trajectory;

pub use error::{Error, Result};
pub use trajectory::Step;
