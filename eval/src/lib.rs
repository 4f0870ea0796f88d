//! ReLoc-PDR evaluation: reference trajectories, error metrics, reports and plots, and
//! synthetic scenarios with known ground truth.
#![deny(missing_docs)]
#![warn(clippy::unwrap_used)]

pub mod align;
pub mod associate;
pub mod error;
pub mod estimate;
pub mod evaluate;
pub mod localization;
pub mod metrics;
pub mod phone_ahead;
pub mod photo_degradation;
pub mod plot;
pub mod reference;
pub mod report;
pub mod step_reference;
pub mod sync;
pub mod synthetic;
