//! `reloc-pdr build-map`: a learned-feature map from a COLMAP model of the database images
//! (`reloc_pdr_maps::build::run`), with progress bars and a summary.

use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::Mutex;

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};

use super::flag_values;
use reloc_pdr_core::features::runtime::intra_threads_per_worker;
use reloc_pdr_core::features::{ExtractorConfig, FeatureKind, MatchConfig};
use reloc_pdr_core::relocalization::read_query_list;
use reloc_pdr_core::retrieval::{GlobalKind, GlobalNetConfig};
use reloc_pdr_maps::build::features::OrtFeatures;
use reloc_pdr_maps::build::global::{NetVladBackend, VladBackend};
use reloc_pdr_maps::build::{
    run, BuildConfig, FrameSource, GlobalBackend, ProgressEvent, ShardSpec, Work,
};
use reloc_pdr_maps::store::{DescriptorType, Map};

/// Arguments of `reloc-pdr build-map`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// COLMAP model folder (text or binary) of the database images.
    #[arg(long)]
    colmap: PathBuf,
    /// Folder the model's image names are relative to.
    #[arg(long)]
    images: PathBuf,
    /// Output map file (SQLite); with --shard, the shard file.
    #[arg(long)]
    out: PathBuf,
    /// COLMAP database.db of the same images: every model image must be in it under the same
    /// name and id.
    #[arg(long)]
    database: Option<PathBuf>,
    /// Surveyed tags (`world/tags.csv` format): the map comes out in their frame.
    #[arg(long, conflicts_with = "tag_size", group = "tag_source")]
    tags: Option<PathBuf>,
    /// AprilTag edge (black square), metres: metric scale and z up from the tags.
    #[arg(
        long,
        value_parser = flag_values::positive,
        allow_negative_numbers = true,
        group = "tag_source"
    )]
    tag_size: Option<f64>,
    /// AprilTag family (with --tags or --tag-size).
    #[arg(long, default_value = "tag36h11", requires = "tag_source")]
    tag_family: String,
    /// Local features: xfeat or superpoint.
    #[arg(long, default_value = "xfeat", value_parser = flag_values::library(FeatureKind::from_str))]
    features: FeatureKind,
    /// The local-feature ONNX model (default: .deps/models/xfeat.onnx).
    #[arg(long)]
    feature_model: Option<PathBuf>,
    /// Global descriptor: vlad (no weights) or netvlad (--global-model).
    #[arg(long, default_value = "vlad", value_parser = flag_values::library(GlobalKind::parse))]
    global: GlobalKind,
    /// NetVLAD-style ONNX model for --global netvlad: one RGB input [1,3,H,W] in [0,1], one
    /// vector out. Queries against the map must pass the same file.
    #[arg(long)]
    global_model: Option<PathBuf>,
    /// Extract and match shard K of N (1-based) into --out.
    #[arg(long, conflicts_with = "merge", value_parser = flag_values::library(ShardSpec::from_str))]
    shard: Option<ShardSpec>,
    /// Join these shard files, triangulate and write the map.
    #[arg(long, num_args = 1..)]
    merge: Vec<PathBuf>,
    /// Store descriptors as f16 (half the size) instead of f32.
    #[arg(long)]
    f16: bool,
    /// Parallel feature extractors (default: rayon's thread count, i.e. the cores).
    #[arg(long, value_parser = flag_values::at_least_one, allow_negative_numbers = true)]
    workers: Option<usize>,
    /// Keypoints kept per image (the matching cost grows with its square).
    #[arg(
        long,
        value_parser = flag_values::at_least_one,
        allow_negative_numbers = true,
        default_value_t = DEFAULT_MAX_KEYPOINTS
    )]
    max_keypoints: usize,
    /// Partners matched per database image (the most covisible, or the nearest).
    #[arg(
        long,
        value_parser = flag_values::at_least_one,
        allow_negative_numbers = true,
        default_value_t = DEFAULT_PAIRS_PER_IMAGE
    )]
    pairs_per_image: usize,
    /// Leave these model images out of the map (hold-out evaluation): a list as `localize
    /// --images` reads it (hloc `queries.txt`: one name per line as in the model, or `name
    /// MODEL W H PARAMS...`). They and their observations are dropped from the COLMAP model
    /// before the build; the map keeps the model's frame.
    #[arg(long)]
    exclude_images: Option<PathBuf>,
}

/// Default `--max-keypoints` (see docs/ARCHITECTURE.md, "build-map speed").
pub const DEFAULT_MAX_KEYPOINTS: usize = 2048;
/// Default `--pairs-per-image`.
pub const DEFAULT_PAIRS_PER_IMAGE: usize = 10;

/// One progress bar per stage (also used by `pairs`).
pub(crate) struct Bars {
    bar: Mutex<Option<ProgressBar>>,
}

impl Bars {
    /// No bar yet.
    pub(crate) fn new() -> Self {
        Self {
            bar: Mutex::new(None),
        }
    }

    /// Shows one progress event.
    pub(crate) fn event(&self, e: ProgressEvent) {
        let Ok(mut slot) = self.bar.lock() else {
            return;
        };
        match e {
            ProgressEvent::Start(stage, total) => {
                let bar = ProgressBar::new(total as u64);
                if let Ok(style) = ProgressStyle::with_template(
                    "{msg:>20} [{bar:30}] {pos}/{len} {elapsed_precise} eta {eta}",
                ) {
                    bar.set_style(style.progress_chars("=> "));
                }
                bar.set_message(stage.label());
                *slot = Some(bar);
            }
            ProgressEvent::Advance(_) => {
                if let Some(b) = slot.as_ref() {
                    b.inc(1);
                }
            }
            ProgressEvent::Finish(_) => {
                if let Some(b) = slot.take() {
                    b.finish();
                }
            }
        }
    }
}

/// Runs the command.
pub fn execute(args: Args) -> anyhow::Result<()> {
    let kind = args.features;
    let mut config = BuildConfig::new(&args.colmap, &args.images, &args.out);
    config.database = args.database.clone();
    config.frame = match (&args.tags, args.tag_size) {
        (Some(path), _) => FrameSource::TagsFile {
            path: path.clone(),
            family: args.tag_family.clone(),
        },
        (None, Some(size)) => FrameSource::TagSize {
            size,
            family: args.tag_family.clone(),
        },
        (None, None) => FrameSource::Colmap,
    };
    config.work = match (&args.shard, args.merge.is_empty()) {
        (Some(s), _) => Work::Shard(*s),
        (None, false) => Work::Merge(args.merge.clone()),
        (None, true) => Work::OneShot,
    };
    config.pairs.per_image = args.pairs_per_image;
    if let Some(list) = &args.exclude_images {
        config.exclude_images = read_query_list(list, None)?
            .into_iter()
            .map(|q| q.name)
            .collect();
    }
    if args.f16 {
        config.descriptor_type = DescriptorType::F16;
    }
    config.validate()?;

    let vlad = VladBackend::default();
    let netvlad;
    let global: Option<&dyn GlobalBackend> = match args.global {
        GlobalKind::Vlad => {
            if args.global_model.is_some() {
                bail!("--global-model is only used with --global netvlad");
            }
            Some(&vlad)
        }
        GlobalKind::Netvlad => {
            let Some(model) = &args.global_model else {
                bail!(
                    "--global netvlad needs --global-model PATH: an ONNX model with one RGB input \
                     [1,3,H,W] in [0,1] and one vector out (no NetVLAD weights ship with reloc-pdr)"
                );
            };
            netvlad = netvlad_backend(model)?;
            Some(&netvlad)
        }
    };
    let features = feature_pool(
        kind,
        args.feature_model.clone(),
        args.max_keypoints,
        args.workers,
    )?;

    let bars = Bars::new();
    let report = run(&config, &features, global, &|e| bars.event(e))
        .with_context(|| format!("build-map {}", args.out.display()))?;

    let n = report.images.max(1) as f64;
    println!(
        "{}: {} images{}, {} pairs ({:?}), {} of {} putative matches verified in {} pairs",
        args.out.display(),
        report.images,
        if report.excluded_images > 0 {
            format!(" ({} excluded)", report.excluded_images)
        } else {
            String::new()
        },
        report.pairs,
        report.pair_source,
        report.verified_matches,
        report.putative_matches,
        report.verified_pairs
    );
    if report.putative_matches > 0 {
        println!(
            "  matching preset inlier ratio {:.3} (verified / putative matches over the pairs)",
            report.verified_matches as f64 / report.putative_matches as f64
        );
    }
    for (stage, s) in &report.seconds {
        println!("  {:<20} {:8.1} s", stage.label(), s);
    }
    println!(
        "  total {:.1} s, {:.3} s per database image",
        report.total_seconds,
        report.total_seconds / n
    );
    if matches!(config.work, Work::Shard(_)) {
        println!(
            "  shard: features of {} images stored",
            report.extracted_images
        );
        return Ok(());
    }
    let map = Map::open(&args.out)?;
    let s = map.stats()?;
    println!(
        "  {} 3-D points, mean track length {:.2}, mean reprojection error {:.2} px",
        s.points3d, s.mean_track_length, s.mean_reprojection_error_px
    );
    if let Some(t) = &report.triangulation {
        println!(
            "  {} tracks ({} joins refused: two keypoints of one image), {} split into several points; \
             {} without a point (angle {}, behind a camera {}, reprojection {}); over the refused joins \
             {} points merged, {} observations added",
            t.tracks,
            t.refused_joins,
            t.split_tracks,
            t.rejected,
            t.rejected_angle,
            t.rejected_cheirality,
            t.rejected_reprojection,
            t.merged_points,
            t.completed_observations
        );
    }
    match report.scale {
        Some(scale) => println!("  scale {scale:.6} m per COLMAP unit, {} tags", report.tags),
        None => println!(
            "  no metric scale (no tags given): the map is in the COLMAP model's frame and units"
        ),
    }
    if let Some(g) = report.gravity_error_deg {
        println!("  gravity vs surveyed frame {g:.3} deg");
    }
    Ok(())
}

/// The NetVLAD-style network of `build-map --global netvlad` and `pairs --model`: one
/// network describing the images in turn, so it gets the intra-op threads of a single worker.
pub(crate) fn netvlad_backend(model: &Path) -> anyhow::Result<NetVladBackend> {
    Ok(NetVladBackend::new(&GlobalNetConfig::new(
        model.to_path_buf(),
        intra_threads_per_worker(1),
    ))?)
}

/// The extraction workers of `build-map` and `pairs`: `workers` feature networks (default: one
/// per core) of one intra-op thread each, keeping the `max_keypoints` best, with the feature's
/// matching preset.
pub(crate) fn feature_pool(
    kind: FeatureKind,
    model: Option<PathBuf>,
    max_keypoints: usize,
    workers: Option<usize>,
) -> anyhow::Result<OrtFeatures> {
    let mut extractor = ExtractorConfig::new(kind);
    extractor.model = model;
    extractor.intra_threads = 1;
    extractor.decoder.max_keypoints = Some(max_keypoints);
    let workers =
        workers.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    Ok(OrtFeatures::new(
        &extractor,
        workers,
        MatchConfig::preset(kind),
    )?)
}
