//! `--matcher` of `localize` and `run --map`: nearest neighbours or LighterGlue.

use std::path::Path;
use std::sync::Arc;

use anyhow::Context;
use reloc_pdr_core::features::lighterglue::{self, LighterGluePool};
use reloc_pdr_core::relocalization::Relocalizer;

/// How query photos are matched against the cluster images.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum Matcher {
    /// Mutual nearest neighbours with the map's feature preset.
    #[default]
    Nn,
    /// LighterGlue, XFeat's learned matcher (XFeat maps only).
    Lighterglue,
}

/// `reloc` with `matcher`; LighterGlue from `model` (default `.deps/models/lighterglue.onnx`).
///
/// # Errors
/// A missing or invalid model, a map of another feature than XFeat.
pub fn apply(
    reloc: Relocalizer,
    matcher: Matcher,
    model: Option<&Path>,
) -> anyhow::Result<Relocalizer> {
    match matcher {
        Matcher::Nn => {
            if model.is_some() {
                anyhow::bail!("--matcher-model needs --matcher lighterglue");
            }
            Ok(reloc)
        }
        Matcher::Lighterglue => {
            let path = model.map_or_else(lighterglue::default_model_path, Path::to_path_buf);
            // One intra-op thread per session: the cluster images are matched in parallel.
            let pool = LighterGluePool::new(&path, 1).context("--matcher lighterglue")?;
            Ok(reloc.with_lighterglue(Arc::new(pool))?)
        }
    }
}
