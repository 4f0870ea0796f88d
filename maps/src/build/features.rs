//! The build's local features over [`reloc_pdr_core::features`]: a pool of ONNX Runtime
//! extractors (one per rayon worker, one intra-op thread each, so both cores run whole
//! images in parallel) and the feature's matching preset.

use std::path::Path;
use std::sync::Mutex;

use reloc_pdr_core::features::{
    matching::match_descriptors, Extractor, ExtractorConfig, LocalFeatures, MatchConfig, ModelInfo,
};
use reloc_pdr_core::{Error, Result};

use super::FeatureBackend;
use crate::store::{ImageFeatures, ModelId};

/// Extraction with a pool of extractors, matching with a preset.
#[derive(Debug)]
pub struct OrtFeatures {
    pool: Vec<Mutex<Extractor>>,
    info: ModelInfo,
    matching: MatchConfig,
    max_keypoints: Option<usize>,
}

impl OrtFeatures {
    /// Opens `workers` extractors of `config` (its `intra_threads` is used per extractor) and
    /// matches with `matching`.
    ///
    /// # Errors
    /// As [`Extractor::new`] (a missing model names the file and says how to get it).
    pub fn new(config: &ExtractorConfig, workers: usize, matching: MatchConfig) -> Result<Self> {
        matching.validate()?;
        let pool: Vec<Mutex<Extractor>> = (0..workers.max(1))
            .map(|_| Extractor::new(config).map(Mutex::new))
            .collect::<Result<_>>()?;
        let info = pool[0]
            .lock()
            .map_err(|_| Error::Config("feature extractor lock poisoned".into()))?
            .model()
            .clone();
        Ok(Self {
            pool,
            info,
            matching,
            max_keypoints: config.decoder.max_keypoints,
        })
    }

    /// The model.
    pub fn info(&self) -> &ModelInfo {
        &self.info
    }
}

impl FeatureBackend for OrtFeatures {
    fn model(&self) -> ModelId {
        ModelId {
            name: self.info.name.clone(),
            sha256: self.info.sha256.clone(),
        }
    }

    fn extract(&self, image: &Path) -> Result<ImageFeatures> {
        let slot = rayon::current_thread_index().unwrap_or(0) % self.pool.len();
        let mut ex = self.pool[slot]
            .lock()
            .map_err(|_| Error::Config("feature extractor lock poisoned".into()))?;
        let f = ex.extract_path(image)?;
        Ok(ImageFeatures {
            keypoints: f.keypoints.iter().map(|k| [k.x, k.y]).collect(),
            scores: f.keypoints.iter().map(|k| k.score).collect(),
            descriptors: f.descriptors,
            dim: f.dim,
        })
    }

    fn max_keypoints(&self) -> Option<usize> {
        self.max_keypoints
    }

    fn match_pair(&self, a: &ImageFeatures, b: &ImageFeatures) -> Result<Vec<[u32; 2]>> {
        if a.dim != b.dim {
            return Err(Error::Config(format!(
                "descriptor dimensions differ: {} and {}",
                a.dim, b.dim
            )));
        }
        let m = match_descriptors(&a.descriptors, &b.descriptors, a.dim, &self.matching)?;
        Ok(m.iter().map(|m| [m.a as u32, m.b as u32]).collect())
    }
}
