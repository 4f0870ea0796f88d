//! Global image descriptors and retrieval, used by map building (mapping pairs, the map's
//! retrieval index) and by query-time relocalization (retrieve, then match a scene cluster).
//!
//! - [`kmeans`]: the vocabulary (k-means++ and Lloyd, deterministic seed, serialisable).
//! - [`vlad`]: VLAD with intra- and power normalisation (the default global descriptor; no
//!   weights needed).
//! - [`netvlad`]: a user's NetVLAD-style ONNX model (RGB image in, one vector out).
//! - [`search`]: top-k by cosine similarity.
//!
//! [`GlobalKind`] names the descriptor a map was built with.

pub mod kmeans;
pub mod netvlad;
pub mod search;
pub mod vlad;

pub use kmeans::{train_vocabulary, KMeansConfig, Vocabulary};
pub use netvlad::{GlobalNet, GlobalNetConfig, RgbImage, NETVLAD_NAME};
pub use search::{select_top, GlobalIndex, Hit};
pub use vlad::{l2_normalize, vlad, vlad_many};

use crate::{Error, Result};

/// The global descriptor of a map.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum GlobalKind {
    /// VLAD over a vocabulary of the map's own local descriptors.
    Vlad,
    /// A user's NetVLAD-style ONNX model (RGB image in, one vector out).
    Netvlad,
}

impl GlobalKind {
    /// The command-line name.
    pub fn name(self) -> &'static str {
        match self {
            GlobalKind::Vlad => "vlad",
            GlobalKind::Netvlad => "netvlad",
        }
    }

    /// Parses `vlad` or `netvlad`.
    ///
    /// # Errors
    /// [`Error::Config`] for another name.
    pub fn parse(name: &str) -> Result<Self> {
        match name.trim().to_ascii_lowercase().as_str() {
            "vlad" => Ok(GlobalKind::Vlad),
            "netvlad" => Ok(GlobalKind::Netvlad),
            other => Err(Error::Config(format!(
                "unknown global descriptor `{other}` (known: vlad, netvlad)"
            ))),
        }
    }
}
