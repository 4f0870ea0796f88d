//! ReLoc-PDR maps: COLMAP import, the map store and map building.
#![deny(missing_docs)]
#![warn(clippy::unwrap_used)]

pub mod colmap;
pub mod store;
