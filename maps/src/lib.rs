//! ReLoc-PDR maps: COLMAP import, the map store and map building.
#![deny(missing_docs)]
#![warn(clippy::unwrap_used)]

pub mod build;
pub mod colmap;
pub mod covisibility;
pub mod mapping_pairs;
pub mod store;
pub mod tags;
