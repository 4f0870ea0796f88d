//! The global backends of the build:
//! - [`VladBackend`] (`vlad`): a k-means vocabulary trained on the map's own local descriptors
//!   ([`reloc_pdr_core::retrieval`]), then one VLAD vector per database image. The vocabulary is
//!   stored in the map (blob [`VOCABULARY_BLOB`]) so that queries use the same one.
//! - [`NetVladBackend`] (`netvlad`): a user's NetVLAD-style ONNX model
//!   ([`reloc_pdr_core::retrieval::GlobalNet`]) on every database photo; the map records the
//!   model's sha256, and queries must run the same file.

use std::sync::Mutex;

use sha2::{Digest, Sha256};

use reloc_pdr_core::retrieval::{
    train_vocabulary, vlad_many, GlobalNet, GlobalNetConfig, KMeansConfig,
};
use reloc_pdr_core::{Error, Result};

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
        tick: &(dyn Fn() + Sync),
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
        images.iter().for_each(|_| tick());
        Ok(GlobalOutput {
            descriptors: images.iter().map(|i| i.0).zip(vectors).collect(),
            blobs: vec![(VOCABULARY_BLOB.to_owned(), vocab.to_bytes())],
        })
    }
}

/// A NetVLAD-style ONNX model on every database photo (one session, run image by image).
#[derive(Debug)]
pub struct NetVladBackend {
    net: Mutex<GlobalNet>,
    model: ModelId,
}

impl NetVladBackend {
    /// Opens the model of `config` (its interface is checked, see [`GlobalNet::new`]).
    ///
    /// # Errors
    /// A missing or unusable model (named).
    pub fn new(config: &GlobalNetConfig) -> Result<Self> {
        let net = GlobalNet::new(config)?;
        let model = ModelId {
            name: net.model().name.clone(),
            sha256: net.model().sha256.clone(),
        };
        Ok(Self {
            net: Mutex::new(net),
            model,
        })
    }
}

impl GlobalBackend for NetVladBackend {
    fn model(&self) -> ModelId {
        self.model.clone()
    }

    fn uses_local_features(&self) -> bool {
        false
    }

    fn describe(
        &self,
        images: &[(u32, std::path::PathBuf, &ImageFeatures)],
        tick: &(dyn Fn() + Sync),
    ) -> Result<GlobalOutput> {
        let mut net = self
            .net
            .lock()
            .map_err(|_| Error::Config("the global model's session was poisoned".into()))?;
        let mut descriptors = Vec::with_capacity(images.len());
        let mut dim = None;
        for (id, path, _) in images {
            let v = net.describe_path(path)?;
            if *dim.get_or_insert(v.len()) != v.len() {
                return Err(Error::model(
                    &net.model().path,
                    format!(
                        "{}: a {}-D descriptor, earlier images gave {}-D",
                        path.display(),
                        v.len(),
                        dim.unwrap_or(0)
                    ),
                ));
            }
            descriptors.push((*id, v));
            tick();
        }
        Ok(GlobalOutput {
            descriptors,
            blobs: Vec::new(),
        })
    }
}
