//! Shared fixtures of the integration tests.
pub mod groundtruth_localizer;
