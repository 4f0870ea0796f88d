//! `reloc-pdr pairs`: retrieval pairs for COLMAP mapping (`reloc_pdr_maps::mapping_pairs`),
//! each image's top-K most similar others by VLAD (or a NetVLAD-style model, `--model`), in
//! hloc's `name0 name1` format.

use std::path::PathBuf;
use std::str::FromStr;
use std::time::Instant;

use anyhow::Context;

use reloc_pdr_core::features::FeatureKind;
use reloc_pdr_maps::build::global::VladBackend;
use reloc_pdr_maps::build::GlobalBackend;
use reloc_pdr_maps::mapping_pairs::{list_images, retrieval_pairs, write_pairs};

use super::build_map::{feature_pool, netvlad_backend, Bars, DEFAULT_MAX_KEYPOINTS};
use super::flag_values;

/// Arguments of `reloc-pdr pairs`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Folder of the mapping images (searched recursively; names in the output are relative
    /// to it, as COLMAP names images).
    #[arg(long)]
    images: PathBuf,
    /// Partners retrieved per image (the paper: 50).
    #[arg(
        long,
        value_parser = flag_values::at_least_one,
        allow_negative_numbers = true,
        default_value_t = 50
    )]
    top: usize,
    /// Output pairs file (`name0 name1` per line, each unordered pair once).
    #[arg(long)]
    out: PathBuf,
    /// Local features for the VLAD vocabulary: xfeat or superpoint.
    #[arg(long, default_value = "xfeat", value_parser = flag_values::library(FeatureKind::from_str))]
    features: FeatureKind,
    /// The local-feature ONNX model (default: .deps/models/xfeat.onnx).
    #[arg(long)]
    feature_model: Option<PathBuf>,
    /// A NetVLAD-style ONNX model instead of VLAD (one RGB input [1,3,H,W] in [0,1], one
    /// vector out); local features are then not extracted.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Keypoints kept per image.
    #[arg(
        long,
        value_parser = flag_values::at_least_one,
        allow_negative_numbers = true,
        default_value_t = DEFAULT_MAX_KEYPOINTS
    )]
    max_keypoints: usize,
    /// Parallel feature extractors (default: the cores).
    #[arg(long, value_parser = flag_values::at_least_one, allow_negative_numbers = true)]
    workers: Option<usize>,
}

/// Runs the command.
pub fn execute(args: Args) -> anyhow::Result<()> {
    let t = Instant::now();
    let kind = args.features;
    let names = list_images(&args.images)?;
    let bars = Bars::new();
    let progress = |e| bars.event(e);
    let (pairs, global_name) = match &args.model {
        Some(model) => {
            let net = netvlad_backend(model)?;
            let pairs = retrieval_pairs(&args.images, &names, args.top, None, &net, &progress);
            (pairs, format!("{} {}", net.model().name, model.display()))
        }
        None => {
            let features = feature_pool(
                kind,
                args.feature_model.clone(),
                args.max_keypoints,
                args.workers,
            )?;
            let vlad = VladBackend::default();
            let pairs = retrieval_pairs(
                &args.images,
                &names,
                args.top,
                Some(&features),
                &vlad,
                &progress,
            );
            (pairs, vlad.name())
        }
    };
    let pairs = pairs.with_context(|| format!("pairs for {}", args.images.display()))?;
    write_pairs(&args.out, &names, &pairs)?;
    println!(
        "{}: {} pairs over {} images (top {} each, {}), {:.1} s",
        args.out.display(),
        pairs.len(),
        names.len(),
        args.top,
        global_name,
        t.elapsed().as_secs_f64()
    );
    Ok(())
}
