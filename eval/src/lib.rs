//! ReLoc-PDR evaluation: reference trajectories, error metrics, reports and plots, and
//! synthetic scenarios with known ground truth.
#![deny(missing_docs)]
#![warn(clippy::unwrap_used)]

pub mod synthetic;
