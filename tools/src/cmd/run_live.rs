//! `reloc-pdr run --map`: the live part of `run` (see `run.rs`): parse and check the live
//! options, load the map and one relocalizer per worker, call
//! `reloc_pdr_core::live::run_live`, write the outputs and report.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use indicatif::{ProgressBar, ProgressStyle};
use reloc_pdr_core::features::runtime::intra_threads_per_worker;
use reloc_pdr_core::features::ExtractorConfig;
use reloc_pdr_core::live::map_localizer::MapLocalizer;
use reloc_pdr_core::live::output::{write_fix_observations, write_jobs_log};
use reloc_pdr_core::live::{run_live, LiveConfig, LiveOutput, PhotoStream, PriorConfig};
use reloc_pdr_core::pdr::PdrConfig;
use reloc_pdr_core::relocalization::{QueryCamera, RelocConfig, Relocalizer};
use reloc_pdr_core::retrieval::GlobalNetConfig;
use reloc_pdr_maps::store::query_camera;
use reloc_pdr_maps::store::Map;
use serde::Serialize;

use super::flag_values;
use super::matcher::{self, Matcher};
use super::run::{
    check_fusion_outputs, check_input_exists, fusion_setup, ours_method, write_fusion_outputs, Args,
};

/// The options of `run --map`.
#[derive(Debug, Clone, clap::Args)]
pub struct LiveArgs {
    /// With --map: the walk's photos, `images.csv` (`t,file`, camera clock; the clock offset
    /// of `camera.json` beside it is subtracted).
    #[arg(long, value_name = "images.csv")]
    pub images: Option<PathBuf>,
    /// With --map: relocalization worker threads, each with its own feature network (in
    /// lockstep, with --prior or --lockstep, one worker with every core).
    #[arg(
        long,
        value_parser = flag_values::at_least_one,
        allow_negative_numbers = true,
        value_name = "N",
        default_value_t = 1
    )]
    pub threads: usize,
    /// With --map: send the fused live estimate as a position prior with each photo (the
    /// offline replay then waits for each answer, see --lockstep).
    #[arg(long)]
    pub prior: bool,
    /// With --map: offline replay in lockstep (each photo's answer is fused before the next
    /// photo goes; emulates a relocalizer that keeps up with the steps).
    #[arg(long)]
    pub lockstep: bool,
    /// With --map: a step takes the photo nearest in time within this many seconds
    /// (default 0.2).
    #[arg(
        long,
        value_parser = flag_values::non_negative,
        allow_negative_numbers = true,
        value_name = "S"
    )]
    pub photo_tolerance: Option<f64>,
    /// With --map: keep each fix at its photo's time (default: moved to its step's time by the
    /// PDR motion between).
    #[arg(long)]
    pub no_align_fixes: bool,
    /// With --map: every fix given to the fusion, accepted or not (observations CSV; `run
    /// --observations` replays it).
    #[arg(long, value_name = "OBS.csv")]
    pub observations_out: Option<PathBuf>,
    /// With --map: one row per photo sent (pose, inliers, prior, latency, stage times).
    #[arg(long, value_name = "PATH")]
    pub photo_log: Option<PathBuf>,
    /// With --map: counts and timings as JSON.
    #[arg(long, value_name = "PATH")]
    pub summary_json: Option<PathBuf>,
    /// With --map: photo intrinsics `MODEL,W,H,PARAMS` (default: the map's camera).
    #[arg(
        long,
        value_name = "SPEC",
        value_parser = flag_values::library(QueryCamera::parse_spec)
    )]
    pub camera: Option<QueryCamera>,
    /// With --map: the local-feature ONNX model (default: .deps/models/<map's feature>.onnx).
    #[arg(long, value_name = "PATH")]
    pub feature_model: Option<PathBuf>,
    /// With --map: the map's NetVLAD-style ONNX model, for maps built with --global netvlad.
    #[arg(long, value_name = "PATH")]
    pub global_model: Option<PathBuf>,
    /// With --map: database images retrieved per photo (default 10).
    #[arg(
        long,
        value_parser = flag_values::at_least_one,
        allow_negative_numbers = true,
        value_name = "K"
    )]
    pub top_k: Option<usize>,
    /// With --map: largest scene cluster (a retrieved image and its most covisible images;
    /// default 10, and 6 with --prior).
    #[arg(
        long,
        value_parser = flag_values::at_least_one,
        allow_negative_numbers = true,
        value_name = "N"
    )]
    pub max_cluster: Option<usize>,
    /// With --map: turn off the relocalizer's perceptual-aliasing check.
    #[arg(long)]
    pub no_aliasing_check: bool,
    /// With --map: match each cluster once against its 3-D points' descriptors instead of
    /// against each cluster image.
    #[arg(long)]
    pub match_cluster_points: bool,
    /// With --map: PnP RANSAC inlier threshold, pixels at the photo's resolution (default:
    /// the relocalizer's).
    #[arg(
        long,
        value_parser = flag_values::positive,
        allow_negative_numbers = true,
        value_name = "PX"
    )]
    pub pnp_threshold: Option<f64>,
    /// With --map: drop a photo keypoint whose matches lead to 3-D points more than this many
    /// metres apart (0: keep every correspondence; default: the relocalizer's).
    #[arg(
        long,
        value_parser = flag_values::non_negative,
        allow_negative_numbers = true,
        value_name = "M"
    )]
    pub ambiguity_distance: Option<f64>,
    /// With --map: stop trying a photo's scene clusters once a pose has this many inliers
    /// (default: the relocalizer's, 150).
    #[arg(long, value_name = "N")]
    pub early_stop_inliers: Option<u32>,
    /// With --map: matcher, mutual nearest neighbours or XFeat's learned LighterGlue (about a
    /// second per photo on 2 cores; XFeat maps only).
    #[arg(long, value_enum, default_value_t)]
    pub matcher: Matcher,
    /// With --map: the LighterGlue ONNX model (default: .deps/models/lighterglue.onnx).
    #[arg(long, value_name = "PATH")]
    pub matcher_model: Option<PathBuf>,
}

impl LiveArgs {
    /// Fails when a live option is given without --map.
    ///
    /// # Errors
    /// Naming the option.
    pub fn refuse_without_map(&self) -> Result<()> {
        for (flag, given) in [
            ("--images", self.images.is_some()),
            ("--threads", self.threads != 1),
            ("--prior", self.prior),
            ("--photo-tolerance", self.photo_tolerance.is_some()),
            ("--top-k", self.top_k.is_some()),
            ("--lockstep", self.lockstep),
            ("--no-align-fixes", self.no_align_fixes),
            ("--observations-out", self.observations_out.is_some()),
            ("--photo-log", self.photo_log.is_some()),
            ("--summary-json", self.summary_json.is_some()),
            ("--camera", self.camera.is_some()),
            ("--feature-model", self.feature_model.is_some()),
            ("--global-model", self.global_model.is_some()),
            ("--max-cluster", self.max_cluster.is_some()),
            ("--no-aliasing-check", self.no_aliasing_check),
            ("--match-cluster-points", self.match_cluster_points),
            ("--pnp-threshold", self.pnp_threshold.is_some()),
            ("--ambiguity-distance", self.ambiguity_distance.is_some()),
            ("--early-stop-inliers", self.early_stop_inliers.is_some()),
            ("--matcher", self.matcher != Matcher::Nn),
            ("--matcher-model", self.matcher_model.is_some()),
        ] {
            if given {
                bail!("{flag} needs --map");
            }
        }
        Ok(())
    }
}

/// What `--summary-json` holds.
#[derive(Debug, Serialize)]
pub struct RunSummary {
    /// Counts and timings of the live pipeline.
    pub live: reloc_pdr_core::live::LiveStats,
    /// Fusion input accounting.
    pub fusion: reloc_pdr_core::fusion::FusionSummary,
    /// Per method: label, fixes used, gated out, at zero weight, re-acquisitions.
    pub methods: Vec<MethodSummary>,
    /// Fixes with too few inliers (the fusion's reliability gate).
    pub min_inliers: u32,
}

/// One method's use of the fixes.
#[derive(Debug, Serialize)]
pub struct MethodSummary {
    /// `pdr`, `dw`, `ours-paper`, `ours-heading`.
    pub method: String,
    /// Fixes used.
    pub fixes_used: usize,
    /// Kept out by the innovation gate (never re-acquired).
    pub fixes_gated: usize,
    /// Robust factors at zero weight at the end.
    pub fixes_zero_weight: usize,
    /// Re-acquisitions by consensus.
    pub reacquisitions: usize,
}

/// Relocalization workers and each one's intra-op threads for `--threads N`: `N` workers
/// sharing the cores, except in lockstep, where only one photo is ever in flight and a single
/// worker gets every core (more workers would sit idle while the one busy network ran on a
/// core of its own).
fn worker_layout(threads: usize, lockstep: bool) -> (usize, usize) {
    let workers = if lockstep { 1 } else { threads.max(1) };
    (workers, intra_threads_per_worker(workers))
}

/// Runs `run --map`; returns the live output (the demo uses it).
///
/// # Errors
/// Bad options or input, a map that cannot be loaded, a relocalization or fusion failure.
pub fn run_map(
    args: &Args,
    config: &PdrConfig,
    imu_path: &Path,
    map_path: &Path,
    out: &Path,
) -> Result<LiveOutput> {
    let live_args = &args.live;
    let Some(images) = live_args.images.as_deref() else {
        bail!("--map needs --images images.csv");
    };
    check_input_exists(imu_path, "--imu")?;
    check_input_exists(map_path, "--map")?;
    check_input_exists(images, "--images")?;
    let (fusion, methods) = fusion_setup(args)?;
    let inputs = [
        ("--imu", imu_path),
        ("--map", map_path),
        ("--images", images),
    ];
    let mut extra: Vec<(&str, &Path)> = Vec::new();
    extra.extend(
        live_args
            .observations_out
            .as_deref()
            .map(|p| ("--observations-out", p)),
    );
    extra.extend(live_args.photo_log.as_deref().map(|p| ("--photo-log", p)));
    extra.extend(
        live_args
            .summary_json
            .as_deref()
            .map(|p| ("--summary-json", p)),
    );
    check_fusion_outputs(args, &methods, &inputs, out, &extra)?;
    args.imu_read.check_rate(config)?;
    let live = LiveConfig {
        photo_tolerance_s: live_args
            .photo_tolerance
            .unwrap_or(LiveConfig::default().photo_tolerance_s),
        align_fixes: !live_args.no_align_fixes,
        prior: live_args.prior.then(PriorConfig::default),
        lockstep: live_args.lockstep,
        record_factor_log: args.factor_log.is_some(),
    };
    live.validate().context("live options")?;

    let (photos, camera_json) = PhotoStream::read_with_camera_json(images)
        .with_context(|| format!("cannot read the photos {}", images.display()))?;
    if camera_json.is_none() {
        eprintln!(
            "warning: no camera.json beside {}: photo times are taken as IMU times",
            images.display()
        );
    }
    let recording = args.imu_read.load(imu_path)?;

    let load = std::time::Instant::now();
    let map = Map::open(map_path)
        .with_context(|| format!("cannot open the map {}", map_path.display()))?;
    let lmap = map
        .localization_map()
        .with_context(|| format!("cannot load the map {}", map_path.display()))?;
    let camera = match live_args.camera {
        Some(camera) => camera,
        None => match map.cameras()?.as_slice() {
            [c] => query_camera(c)?,
            _ => bail!("the map has several cameras: give --camera MODEL,W,H,PARAMS"),
        },
    };
    let kind = lmap.feature_kind;
    let defaults = RelocConfig::default();
    let mut reloc_config = RelocConfig {
        top_k: live_args.top_k.unwrap_or(defaults.top_k),
        match_cluster_points: live_args.match_cluster_points,
        ..defaults
    };
    if let Some(n) = live_args.max_cluster {
        reloc_config.set_max_cluster(n);
    }
    if let Some(n) = live_args.early_stop_inliers {
        reloc_config.early_stop_inliers = n;
    }
    if live_args.no_aliasing_check {
        reloc_config.aliasing = None;
    }
    if let Some(px) = live_args.pnp_threshold {
        reloc_config.pnp.max_error_px = px;
    }
    if let Some(d) = live_args.ambiguity_distance {
        reloc_config.ambiguity_m = (d > 0.0).then_some(d);
    }
    let reloc = Arc::new(matcher::apply(
        Relocalizer::new(Arc::new(lmap), reloc_config)?,
        live_args.matcher,
        live_args.matcher_model.as_deref(),
    )?);
    let mut extractor = ExtractorConfig::new(kind);
    extractor.model = live_args.feature_model.clone();
    let (n_workers, intra_threads) = worker_layout(live_args.threads, live.in_lockstep());
    if n_workers < live_args.threads {
        tracing::info!(
            "the replay goes in lockstep (one photo in flight): 1 worker with {intra_threads} \
             intra-op threads instead of {} workers",
            live_args.threads
        );
    }
    extractor.intra_threads = intra_threads;
    extractor.decoder.max_keypoints = reloc.query_keypoints();
    let global = live_args
        .global_model
        .clone()
        .map(|m| GlobalNetConfig::new(m, intra_threads));
    let workers = MapLocalizer::workers(&reloc, &extractor, global.as_ref(), &camera, n_workers)
        .context("cannot start the relocalization workers")?;
    let load_s = load.elapsed().as_secs_f64();

    let bar = ProgressBar::new(0);
    if let Ok(style) = ProgressStyle::with_template(
        "run --map [{bar:30}] {pos}/{len} photos relocalized, {msg} {elapsed_precise}",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    let output = run_live(
        &recording,
        photos,
        config,
        &fusion,
        &methods,
        &live,
        workers,
        &mut |p| {
            bar.set_length(p.jobs_submitted as u64);
            bar.set_position(p.jobs_done as u64);
            bar.set_message(format!("walk at {:.0}/{:.0} s", p.imu_t, p.imu_end));
        },
    )
    .context("the live pipeline failed")?;
    bar.finish_and_clear();

    write_fusion_outputs(args, out, &output.fusion)?;
    if let Some(p) = &live_args.observations_out {
        write_fix_observations(p, &output.jobs)
            .with_context(|| format!("cannot write {}", p.display()))?;
    }
    if let Some(p) = &live_args.photo_log {
        write_jobs_log(p, &output.jobs).with_context(|| format!("cannot write {}", p.display()))?;
    }
    let summary = RunSummary {
        live: output.stats,
        fusion: output.fusion.summary,
        methods: output
            .fusion
            .methods
            .iter()
            .map(|m| MethodSummary {
                method: m.method.label().to_owned(),
                fixes_used: m.fixes_used,
                fixes_gated: m.fixes_gated,
                fixes_zero_weight: m.fixes_rejected,
                reacquisitions: m.reacquisitions,
            })
            .collect(),
        min_inliers: fusion.min_inliers,
    };
    if let Some(p) = &live_args.summary_json {
        let text = serde_json::to_string_pretty(&summary)?;
        reloc_pdr_core::io::write_atomic(p, |w| {
            use std::io::Write;
            w.write_all(text.as_bytes())
                .map_err(|e| reloc_pdr_core::Error::io(p, e))
        })
        .with_context(|| format!("cannot write {}", p.display()))?;
    }
    let s = &output.stats;
    let c = output.fusion.summary.fixes;
    let ours = ours_method(fusion.model);
    let main = output
        .fusion
        .methods
        .iter()
        .find(|m| m.method == ours)
        .or(output.fusion.methods.first());
    eprintln!(
        "run --map: {} steps, {} photos in the stream, {} sent (one per step within {} s), {} \
         localized, {} unreadable, {} not fitting the camera; fixes: {} rejected by the inlier gate (inliers <= {}), {} \
         attached, {} dropped",
        s.steps,
        s.photos,
        s.jobs,
        live.photo_tolerance_s,
        s.localized,
        s.unreadable,
        s.camera_mismatch,
        c.unreliable,
        fusion.min_inliers,
        c.attached,
        c.before_first_step + c.after_last_step + c.far_from_steps
    );
    if let Some(m) = main {
        eprintln!(
            "  {}: {} fixes accepted, {} gated out, {} down-weighted to zero by the kernel, {} \
             re-acquisitions",
            m.method.label(),
            m.fixes_used,
            m.fixes_gated,
            m.fixes_rejected,
            m.reacquisitions
        );
    }
    eprintln!(
        "  relocalization latency median {:.0} ms, p90 {:.0} ms (max {:.0}) on {} worker(s); \
         walk {:.1} s in {:.1} s wall (+{load_s:.1} s loading the map): real-time factor {:.2}",
        s.latency_ms.median,
        s.latency_ms.p90,
        s.latency_ms.max,
        s.workers,
        s.walk_s,
        s.wall_s,
        s.realtime_factor
    );
    Ok(output)
}

#[cfg(test)]
mod tests {
    use super::worker_layout;

    #[test]
    fn lockstep_runs_one_worker_on_every_core() {
        let cores = std::thread::available_parallelism().map_or(2, usize::from);
        assert_eq!(worker_layout(2, true), (1, cores));
        assert_eq!(worker_layout(1, true), (1, cores));
        assert_eq!(worker_layout(2, false), (2, (cores / 2).max(1)));
        assert_eq!(worker_layout(1, false), (1, cores));
    }
}
