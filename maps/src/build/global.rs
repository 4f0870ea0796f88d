//! The `vlad` global backend of the build: a k-means vocabulary trained on the map's own local
//! descriptors ([`reloc_pdr_core::retrieval`]), then one VLAD vector per database image. The
//! vocabulary is stored in the map (blob [`VOCABULARY_BLOB`]) so that queries use the same one.

use sha2::{Digest, Sha256};

use reloc_pdr_core::retrieval::{train_vocabulary, vlad_many, KMeansConfig};
use reloc_pdr_core::Result;

use super::{GlobalBackend, GlobalOutput};
use crate::store::{ImageFeatures, ModelId};

/// Blob key of the VLAD vocabulary (`Vocabulary::to_bytes`).
pub const VOCABULARY_BLOB: &str = "global_vocabulary";

/// VLAD over a vocabulary of the map's own descriptors.
#[derive(Debug, Clone, Default)]
pub struct VladBackend {
    /// k-means settings (k = 64, at most 50,000 training descriptors by default).
    pub kmeans: KMeansConfig,
}

impl VladBackend {
    /// The model name, which encodes k (`vlad-k64`).
    pub fn name(&self) -> String {
        format!("vlad-k{}", self.kmeans.k)
    }
}

impl GlobalBackend for VladBackend {
    fn model(&self) -> ModelId {
        // Without weights, the identity is the settings; the trained vocabulary's own hash is
        // recorded with the blob in `describe`.
        let mut h = Sha256::new();
        h.update(format!("{:?}", self.kmeans).as_bytes());
        ModelId {
            name: self.name(),
            sha256: format!("{:x}", h.finalize()),
        }
    }

    fn describe(
        &self,
        images: &[(u32, std::path::PathBuf, &ImageFeatures)],
    ) -> Result<GlobalOutput> {
        let dim = images.first().map_or(0, |i| i.2.dim);
        // A deterministic training sample: the best-scored descriptors of every image, in equal
        // shares (features are stored best score first).
        let share = self.kmeans.max_samples.div_ceil(images.len().max(1));
        let mut sample = Vec::new();
        for (_, _, f) in images {
            let n = f.keypoints.len().min(share);
            sample.extend_from_slice(&f.descriptors[..n * f.dim]);
        }
        let vocab = train_vocabulary(&sample, dim, &self.kmeans)?;
        let slices: Vec<&[f32]> = images.iter().map(|i| i.2.descriptors.as_slice()).collect();
        let vectors = vlad_many(&vocab, &slices)?;
        Ok(GlobalOutput {
            descriptors: images.iter().map(|i| i.0).zip(vectors).collect(),
            blobs: vec![(VOCABULARY_BLOB.to_owned(), vocab.to_bytes())],
        })
    }
}
