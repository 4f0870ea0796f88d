//! `reloc-pdr localize`: relocalize query photos against a map
//! (`reloc_pdr_core::relocalization`), writing hloc's results file, a per-query CSV log beside
//! it and, with `--observations`, the fusion's observations file.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{bail, Context};
use indicatif::{ProgressBar, ProgressStyle};

use reloc_pdr_core::features::runtime::intra_threads_per_worker;
use reloc_pdr_core::features::ExtractorConfig;
use reloc_pdr_core::fusion::observations::write_observations;
use reloc_pdr_core::relocalization::{
    check_photos_exist, localize_all, median_p90, read_clock_offset, read_query_list, write_log,
    write_results, BatchQuery, LocalizedImage, PhotoSkipped, PnpConfig, PositionPrior, QueryCamera,
    QuerySpec, RelocConfig, Relocalizer,
};
use reloc_pdr_core::retrieval::GlobalNetConfig;
use reloc_pdr_core::trajectory::{read_tum, TumPose};
use reloc_pdr_eval::localization::interpolate;
use reloc_pdr_maps::store::{query_camera, Map};

use super::flag_values;
use super::matcher::{self, Matcher};

/// Arguments of `reloc-pdr localize`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The map (built by `build-map`).
    #[arg(long)]
    map: PathBuf,
    /// Query photos: a folder, `simulate`'s `images.csv` (`t,file`), or an hloc list
    /// (`queries.txt`: a name per line, or `name MODEL W H PARAMS...`).
    #[arg(long)]
    images: PathBuf,
    /// Folder the listed names are relative to (default: the list's folder).
    #[arg(long)]
    image_root: Option<PathBuf>,
    /// Results file (hloc: `name qw qx qy qz tx ty tz`, cam_from_world). The per-query log is
    /// written beside it as `<stem>_log.csv`.
    #[arg(long)]
    out: PathBuf,
    /// Intrinsics of every query, `MODEL,W,H,PARAMS` (default: the map's camera).
    #[arg(
        long,
        conflicts_with = "intrinsics",
        value_parser = flag_values::library(QueryCamera::parse_spec)
    )]
    camera: Option<QueryCamera>,
    /// Per-query intrinsics, hloc's `queries_with_intrinsics.txt` (`name MODEL W H PARAMS...`).
    #[arg(long)]
    intrinsics: Option<PathBuf>,
    /// Also write the fusion's observations CSV (needs times: `--images images.csv`).
    #[arg(long)]
    observations: Option<PathBuf>,
    /// `camera.json` with `clock_offset_s` (IMU time = images.csv t − offset); default: the
    /// one beside images.csv, else an offset of 0. Needs an images.csv (photo times).
    #[arg(long)]
    camera_json: Option<PathBuf>,
    /// Position prior from a TUM trajectory in the map frame (e.g. a fused run), read at each
    /// photo's IMU time: retrieval only among database images within --prior-radius. A photo
    /// outside its time span goes without (a warning); none inside it is an error.
    #[arg(long)]
    prior: Option<PathBuf>,
    /// Radius of the prior, metres.
    #[arg(
        long,
        value_parser = flag_values::positive,
        allow_negative_numbers = true,
        default_value_t = 5.0,
        requires = "prior"
    )]
    prior_radius: f64,
    /// Database images retrieved per query.
    #[arg(
        long,
        value_parser = flag_values::at_least_one,
        allow_negative_numbers = true,
        default_value_t = 10
    )]
    top_k: usize,
    /// Largest scene cluster (the retrieved image and its most covisible images; default 10,
    /// and 6 with --prior).
    #[arg(
        long,
        value_parser = flag_values::at_least_one,
        allow_negative_numbers = true,
        value_name = "N"
    )]
    max_cluster: Option<usize>,
    /// Turn off the perceptual-aliasing check (pose vs. the supporting database camera).
    #[arg(long)]
    no_aliasing_check: bool,
    /// Aliasing check: largest distance to the supporting database camera, metres.
    #[arg(
        long,
        value_parser = flag_values::positive,
        allow_negative_numbers = true,
        default_value_t = 8.0
    )]
    alias_distance: f64,
    /// Aliasing check: largest viewing-direction angle to it, degrees.
    #[arg(
        long,
        value_parser = flag_values::positive,
        allow_negative_numbers = true,
        default_value_t = 60.0
    )]
    alias_angle: f64,
    /// PnP RANSAC inlier threshold, pixels at the query image's resolution.
    #[arg(
        long,
        value_parser = flag_values::positive,
        allow_negative_numbers = true,
        default_value_t = PnpConfig::default().max_error_px
    )]
    pnp_threshold: f64,
    /// Localize only every N-th listed photo.
    #[arg(
        long,
        value_parser = flag_values::at_least_one,
        allow_negative_numbers = true,
        default_value_t = 1
    )]
    every: usize,
    /// Worker threads (each runs its own feature network).
    #[arg(
        long,
        value_parser = flag_values::at_least_one,
        allow_negative_numbers = true,
        default_value_t = 1
    )]
    threads: usize,
    /// Query keypoints kept, best first (default: the map's `--max-keypoints` budget).
    #[arg(long, value_parser = flag_values::at_least_one, allow_negative_numbers = true)]
    query_keypoints: Option<usize>,
    /// PnP RANSAC samples from this many correspondences of the most similar descriptors
    /// (0: from all).
    #[arg(
        long,
        value_parser = flag_values::zero_or_at_least_four,
        allow_negative_numbers = true,
        default_value_t = reloc_pdr_core::relocalization::config::RANSAC_POINTS
    )]
    ransac_points: usize,
    /// Match each cluster once against its 3-D points' descriptors (one per point) instead of
    /// against each cluster image.
    #[arg(long)]
    match_cluster_points: bool,
    /// PnP RANSAC iterations (at most; it stops earlier once confident).
    #[arg(
        long,
        value_parser = clap::value_parser!(i32).range(1..),
        allow_negative_numbers = true,
        default_value_t = 1000
    )]
    ransac_iterations: i32,
    /// Stop trying clusters once a pose has this many inliers.
    #[arg(long, value_name = "N", default_value_t = RelocConfig::default().early_stop_inliers)]
    early_stop_inliers: u32,
    /// Drop a query keypoint whose matches in the cluster images lead to 3-D points more than
    /// this many metres apart (a repeated pattern); 0: keep every correspondence.
    #[arg(
        long,
        value_parser = flag_values::non_negative,
        allow_negative_numbers = true,
        value_name = "M",
        default_value_t = reloc_pdr_core::relocalization::config::AMBIGUITY_M
    )]
    ambiguity_distance: f64,
    /// The local-feature ONNX model (default: .deps/models/<map's feature>.onnx).
    #[arg(long)]
    feature_model: Option<PathBuf>,
    /// The map's NetVLAD-style ONNX model, for maps built with --global netvlad.
    #[arg(long, value_name = "PATH")]
    global_model: Option<PathBuf>,
    /// Matcher: mutual nearest neighbours with the map's feature preset, or XFeat's learned
    /// LighterGlue (XFeat maps only; about a second per query on 2 cores).
    #[arg(long, value_enum, default_value_t)]
    matcher: Matcher,
    /// The LighterGlue ONNX model (default: .deps/models/lighterglue.onnx, made by setup).
    #[arg(long, value_name = "PATH")]
    matcher_model: Option<PathBuf>,
}

/// A prior must cover the photos' times (IMU clock: list time − `offset`): none covered is an
/// error (another walk, another clock), some a warning (those photos go without a prior).
fn check_prior_span(
    path: &Path,
    prior: &[TumPose],
    list: &[QuerySpec],
    offset: f64,
) -> anyhow::Result<()> {
    let (Some(first), Some(last)) = (prior.first(), prior.last()) else {
        return Ok(());
    };
    let times: Vec<f64> = list
        .iter()
        .filter_map(|q| q.t)
        .map(|t| t - offset)
        .collect();
    let outside = times.iter().filter(|&&t| t < first.t || t > last.t).count();
    if outside == 0 {
        return Ok(());
    }
    let (lo, hi) = times
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &t| {
            (a.min(t), b.max(t))
        });
    let span = format!(
        "it spans {:.3}..{:.3} s, the photos {lo:.3}..{hi:.3} s (IMU clock: list time - clock \
         offset {offset} s)",
        first.t, last.t
    );
    if outside == times.len() {
        bail!(
            "--prior {}: no photo falls in its time span: {span}",
            path.display()
        );
    }
    tracing::warn!(
        "--prior {}: {outside} of {} photos fall outside its time span and go without a prior: \
         {span}",
        path.display(),
        times.len()
    );
    Ok(())
}

fn log_path(out: &Path) -> PathBuf {
    let stem = out
        .file_stem()
        .map_or_else(|| "poses".into(), |s| s.to_string_lossy().into_owned());
    out.with_file_name(format!("{stem}_log.csv"))
}

/// Runs the command.
pub fn execute(args: Args) -> anyhow::Result<()> {
    // The inputs first: a missing photo or a prior that misses the walk is named before the
    // map and the networks load.
    let list = read_query_list(&args.images, args.image_root.as_deref())?;
    let list: Vec<_> = list.into_iter().step_by(args.every).collect();
    check_photos_exist(&list, &args.images)?;
    let per_image = match &args.intrinsics {
        Some(p) => Some(reloc_pdr_core::relocalization::read_queries_with_intrinsics(p)?),
        None => None,
    };
    let has_times = list.iter().all(|q| q.t.is_some());
    if (args.observations.is_some() || args.prior.is_some() || args.camera_json.is_some())
        && !has_times
    {
        bail!(
            "--observations, --prior and --camera-json need photo times: give --images as an \
             images.csv (t,file)"
        );
    }
    let offset = match (&args.camera_json, args.images.with_file_name("camera.json")) {
        (Some(p), _) => read_clock_offset(p)?,
        (None, beside) if has_times && beside.is_file() => read_clock_offset(&beside)?,
        _ => 0.0,
    };
    let prior_traj = match &args.prior {
        Some(path) => {
            let traj = read_tum(path)?;
            check_prior_span(path, &traj, &list, offset)?;
            Some(traj)
        }
        None => None,
    };
    let map = Map::open(&args.map)?;
    let lmap = map
        .localization_map()
        .with_context(|| format!("loading {}", args.map.display()))?;
    let map_camera = match map.cameras()?.as_slice() {
        [c] => Some(query_camera(c)?),
        _ => None,
    };
    let kind = lmap.feature_kind;
    let mut config = RelocConfig {
        top_k: args.top_k,
        query_keypoints: args.query_keypoints,
        match_cluster_points: args.match_cluster_points,
        ambiguity_m: (args.ambiguity_distance > 0.0).then_some(args.ambiguity_distance),
        early_stop_inliers: args.early_stop_inliers,
        ..RelocConfig::default()
    };
    if let Some(n) = args.max_cluster {
        config.set_max_cluster(n);
    }
    config.pnp.max_error_px = args.pnp_threshold;
    config.pnp.ransac_points = (args.ransac_points > 0).then_some(args.ransac_points);
    config.pnp.iterations = args.ransac_iterations;
    if args.no_aliasing_check {
        config.aliasing = None;
    } else if let Some(a) = config.aliasing.as_mut() {
        a.max_distance_m = args.alias_distance;
        a.max_angle_deg = args.alias_angle;
    }
    let reloc = matcher::apply(
        Relocalizer::new(Arc::new(lmap), config)?,
        args.matcher,
        args.matcher_model.as_deref(),
    )?;

    let all_camera = args.camera;
    let mut queries = Vec::with_capacity(list.len());
    for spec in list {
        let camera = if let Some(c) = spec.camera {
            c
        } else if let Some(pi) = &per_image {
            pi.iter()
                .find(|(_, n, _)| *n == spec.name)
                .map(|(_, _, c)| *c)
                .with_context(|| format!("{} is not in --intrinsics", spec.name))?
        } else if let Some(c) = all_camera.or(map_camera) {
            c
        } else {
            bail!("the map has several cameras: give --camera or --intrinsics");
        };
        let prior = match (&prior_traj, spec.t) {
            (Some(traj), Some(t)) => interpolate(traj, t - offset).map(|p| PositionPrior {
                x: p.translation.vector.x,
                y: p.translation.vector.y,
                radius: args.prior_radius,
            }),
            _ => None,
        };
        queries.push(BatchQuery {
            spec,
            camera,
            prior,
        });
    }

    let mut extractor = ExtractorConfig::new(kind);
    extractor.model = args.feature_model.clone();
    extractor.intra_threads = intra_threads_per_worker(args.threads);
    extractor.decoder.max_keypoints = reloc.query_keypoints();
    let bar = ProgressBar::new(queries.len() as u64);
    if let Ok(style) =
        ProgressStyle::with_template("localize [{bar:30}] {pos}/{len} {elapsed_precise} eta {eta}")
    {
        bar.set_style(style.progress_chars("=> "));
    }
    let started = std::time::Instant::now();
    let global = args
        .global_model
        .clone()
        .map(|m| GlobalNetConfig::new(m, extractor.intra_threads));
    let outcomes = localize_all(
        &reloc,
        &extractor,
        global.as_ref(),
        &queries,
        args.threads,
        &|_| bar.inc(1),
    )?;
    bar.finish_and_clear();
    let wall = started.elapsed().as_secs_f64();
    let skipped = |kind| outcomes.iter().filter(|o| o.skipped == Some(kind)).count();
    let (unreadable, mismatch) = (
        skipped(PhotoSkipped::Unreadable),
        skipped(PhotoSkipped::CameraMismatch),
    );
    if unreadable + mismatch == queries.len() {
        bail!(
            "{}: none of its {} photos could be used ({unreadable} unreadable, {mismatch} not \
             fitting the camera; the warnings above name them)",
            args.images.display(),
            queries.len()
        );
    }

    let results: Vec<LocalizedImage> = queries
        .iter()
        .zip(&outcomes)
        .filter_map(|(q, o)| {
            o.pose.as_ref().map(|p| LocalizedImage {
                name: q.spec.name.clone(),
                cam_from_world: p.cam_from_world,
            })
        })
        .collect();
    write_results(&args.out, &results)?;
    let log = log_path(&args.out);
    write_log(&log, &queries, &outcomes)?;
    if let Some(obs) = &args.observations {
        let mut fixes: Vec<_> = queries
            .iter()
            .zip(&outcomes)
            .filter_map(|(q, o)| Some(o.pose.as_ref()?.to_fix(q.spec.t? - offset)))
            .collect();
        fixes.sort_by(|a, b| a.t.total_cmp(&b.t));
        write_observations(obs, &fixes)?;
        println!("{}: {} fixes", obs.display(), fixes.len());
    }

    let n = queries.len();
    let rejected = outcomes
        .iter()
        .filter(|o| o.pose.is_none() && o.rejected.is_some())
        .count();
    println!(
        "{}: {} of {} queries localized ({} more rejected by the aliasing check; {unreadable} \
         unreadable, {mismatch} not fitting the camera), log {}",
        args.out.display(),
        results.len(),
        n,
        rejected,
        log.display()
    );
    // Stage times of the photos processed (a skipped one has none).
    let stage = |name: &str, f: &dyn Fn(&reloc_pdr_core::relocalization::StageTimes) -> f64| {
        let v: Vec<f64> = outcomes
            .iter()
            .filter(|o| o.skipped.is_none())
            .map(|o| f(&o.times))
            .collect();
        let (m, p) = median_p90(&v);
        println!("  {name:<10} median {m:7.1} ms  p90 {p:7.1} ms");
    };
    stage("features", &|t| t.features_ms);
    stage("global", &|t| t.global_ms);
    stage("retrieval", &|t| t.retrieval_ms);
    stage("matching", &|t| t.matching_ms);
    stage("pnp", &|t| t.pnp_ms);
    stage("total", &|t| t.total_ms);
    println!(
        "  wall {wall:.1} s for {n} queries ({:.1} queries/s, {} threads)",
        n as f64 / wall.max(1e-9),
        args.threads
    );
    Ok(())
}
