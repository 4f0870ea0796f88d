//! The build pipeline itself: [`run`].

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use rayon::prelude::*;
use tracing::info;

use reloc_pdr_core::geometry::Similarity;
use reloc_pdr_core::{Error, Result};

use super::frame::{prepare_frame, recover_frame, WorldFrame};
use super::pairs::{select_pairs, shared_point_counts};
use super::shard::ShardSpec;
use super::triangulate::{build_tracks, triangulate_tracks};
use super::verify::verify_with_poses;
use super::view::View;
use super::{BuildConfig, BuildReport, FeatureBackend, GlobalBackend, ProgressEvent, Stage, Work};
use crate::colmap::{read_model, Reconstruction};
use crate::store::{
    DescriptorType, ImageFeatures, ImageRecord, Map, MapMeta, MapWriter, MatchRecord, PointRecord,
    StoreKind,
};

/// Largest number of missing image names listed in the error.
const MISSING_LISTED: usize = 10;

/// Builds a map (or a shard) as `config` says, reporting progress through `progress`.
///
/// # Errors
/// Bad configuration, unreadable or inconsistent inputs (naming the file), a failing stage.
/// On any error no output file is left behind.
pub fn run(
    config: &BuildConfig,
    features: &dyn FeatureBackend,
    global: Option<&dyn GlobalBackend>,
    progress: &(dyn Fn(ProgressEvent) + Sync),
) -> Result<BuildReport> {
    config.validate()?;
    let t0 = Instant::now();
    let mut report = BuildReport::default();
    let model = read_model(&config.colmap_dir)?;
    let model = if config.exclude_images.is_empty() {
        model
    } else {
        let (reduced, removed) = model
            .without_images(&config.exclude_images)
            .map_err(|e| Error::invalid(&config.colmap_dir, e))?;
        info!(
            images = removed.images,
            observations = removed.observations,
            points3d = removed.points3d,
            "excluded from the model"
        );
        report.excluded_images = removed.images;
        reduced
    };
    check_images(config, &model)?;
    if let Some(db) = &config.database {
        check_database(db, &model)?;
    }
    let frame_input = prepare_frame(config)?;
    report.images = model.images.len();
    let ids: Vec<u32> = model.images.keys().copied().collect();
    let (pairs, source) = select_pairs(&model, &config.pairs);
    report.pairs = pairs.len();
    report.pair_source = Some(source);
    info!(pairs = pairs.len(), ?source, "pairs chosen");
    if let Work::Shard(spec) = &config.work {
        let owners = ShardSpec::owners(&ids, spec.count);
        let stored: BTreeSet<u32> = spec.owned_images(&ids).into_iter().collect();
        let mine: Vec<(u32, u32)> = pairs
            .iter()
            .copied()
            .filter(|(a, _)| owners.get(a) == Some(&spec.index))
            .collect();
        let (f, m) = extract_and_match(
            config,
            &model,
            &stored,
            &mine,
            features,
            progress,
            &mut report,
        )?;
        let f: BTreeMap<u32, ImageFeatures> = f
            .into_iter()
            .filter(|(id, _)| stored.contains(id))
            .collect();
        report.extracted_images = f.len();
        let t = Instant::now();
        write_shard(config, *spec, &model, features, &f, &m)?;
        report
            .seconds
            .push((Stage::Store, t.elapsed().as_secs_f64()));
        report.total_seconds = t0.elapsed().as_secs_f64();
        return Ok(report);
    }

    // The world frame first (tags are found in seconds): a build that will fail for lack of
    // tags fails before the long feature and matching work.
    let t = Instant::now();
    progress(ProgressEvent::Start(Stage::Frame, 1));
    let frame = recover_frame(config, &model, frame_input.as_ref())?;
    progress(ProgressEvent::Finish(Stage::Frame));
    report
        .seconds
        .push((Stage::Frame, t.elapsed().as_secs_f64()));
    report.scale = frame.scale_known.then_some(frame.world_from_colmap.scale);
    report.gravity_error_deg = frame.gravity_error_deg;
    report.tags = frame.tags.len();

    let (feats, matches) = if let Work::Merge(shards) = &config.work {
        let t = Instant::now();
        let loaded = load_shards(shards, &model, features, progress)?;
        report
            .seconds
            .push((Stage::LoadShards, t.elapsed().as_secs_f64()));
        loaded
    } else {
        let stored: BTreeSet<u32> = ids.iter().copied().collect();
        extract_and_match(
            config,
            &model,
            &stored,
            &pairs,
            features,
            progress,
            &mut report,
        )?
    };
    report.verified_pairs = matches.len();
    report.verified_matches = matches.iter().map(|m| m.pairs.len()).sum();
    finish_map(
        config, &model, &frame, &feats, &matches, features, global, progress, report, t0,
    )
}

/// Every model image must be in the image folder, once.
/// Checks that a user's COLMAP `database.db` describes the model's images: every model image is
/// in the database under the same name and id (a database of another capture, or one whose ids
/// were renumbered, would silently mix up images in COLMAP tools run on both).
fn check_database(db: &Path, model: &Reconstruction) -> Result<()> {
    let images = crate::colmap::database::Database::open_read_only(db)?.images()?;
    let by_name: HashMap<&str, u32> = images
        .values()
        .map(|im| (im.name.as_str(), im.image_id))
        .collect();
    for im in model.images.values() {
        match by_name.get(im.name.as_str()) {
            None => {
                return Err(Error::invalid(
                    db,
                    format!("image `{}` of the model is not in the database", im.name),
                ))
            }
            Some(&id) if id != im.image_id => {
                return Err(Error::invalid(
                    db,
                    format!(
                        "image `{}` has id {id} in the database but {} in the model",
                        im.name, im.image_id
                    ),
                ))
            }
            Some(_) => {}
        }
    }
    Ok(())
}

fn check_images(config: &BuildConfig, model: &Reconstruction) -> Result<()> {
    if model.images.is_empty() {
        return Err(Error::invalid(
            &config.colmap_dir,
            "the COLMAP model has no images",
        ));
    }
    let mut seen: HashMap<&str, u32> = HashMap::new();
    for im in model.images.values() {
        if let Some(other) = seen.insert(im.name.as_str(), im.image_id) {
            return Err(Error::invalid(
                &config.colmap_dir,
                format!(
                    "image name `{}` appears twice in the model (image ids {other} and {})",
                    im.name, im.image_id
                ),
            ));
        }
    }
    let missing: Vec<&str> = model
        .images
        .values()
        .filter(|im| !config.images_dir.join(&im.name).is_file())
        .map(|im| im.name.as_str())
        .collect();
    if !missing.is_empty() {
        let shown: Vec<&str> = missing.iter().take(MISSING_LISTED).copied().collect();
        let more = missing.len().saturating_sub(MISSING_LISTED);
        return Err(Error::invalid(
            &config.images_dir,
            format!(
                "{} of {} model images are missing from the image folder: {}{}",
                missing.len(),
                model.images.len(),
                shown.join(", "),
                if more > 0 {
                    format!(" and {more} more")
                } else {
                    String::new()
                }
            ),
        ));
    }
    // Keypoints are taken in the image's pixels and triangulated with the model's intrinsics:
    // an image of another size than its camera (a resized copy, another folder) would give a
    // map that is wrong without any error.
    for im in model.images.values() {
        let path = config.images_dir.join(&im.name);
        let (w, h) = image::image_dimensions(&path)
            .map_err(|e| Error::invalid(&path, format!("cannot read the image size: {e}")))?;
        if let Some(cam) = model.cameras.get(&im.camera_id) {
            if (w, h) != (cam.width, cam.height) {
                return Err(Error::invalid(
                    &path,
                    format!(
                        "the image is {w}x{h} but its camera {} in the model is {}x{}: --images \
                         must hold the photos the COLMAP model was made from, at their size",
                        cam.camera_id, cam.width, cam.height
                    ),
                ));
            }
        }
    }
    Ok(())
}

fn view<'a>(model: &'a Reconstruction, id: u32) -> Option<View<'a>> {
    let im = model.images.get(&id)?;
    Some(View {
        camera: model.cameras.get(&im.camera_id)?,
        cam_from_world: im.cam_from_world,
    })
}

type Extracted = (BTreeMap<u32, ImageFeatures>, Vec<MatchRecord>);

/// Extracts the features of `stored` images and the partners of `pairs`, matches and verifies
/// `pairs`.
fn extract_and_match(
    config: &BuildConfig,
    model: &Reconstruction,
    stored: &BTreeSet<u32>,
    pairs: &[(u32, u32)],
    features: &dyn FeatureBackend,
    progress: &(dyn Fn(ProgressEvent) + Sync),
    report: &mut BuildReport,
) -> Result<Extracted> {
    let mut need: BTreeSet<u32> = stored.clone();
    for &(a, b) in pairs {
        need.insert(a);
        need.insert(b);
    }
    let need: Vec<u32> = need.into_iter().collect();
    let t = Instant::now();
    progress(ProgressEvent::Start(Stage::Extract, need.len()));
    let extracted: Vec<(u32, ImageFeatures)> = need
        .par_iter()
        .map(|&id| {
            let im = &model.images[&id];
            let f = features.extract(&config.images_dir.join(&im.name))?;
            progress(ProgressEvent::Advance(Stage::Extract));
            Ok((id, f))
        })
        .collect::<Result<_>>()?;
    progress(ProgressEvent::Finish(Stage::Extract));
    report
        .seconds
        .push((Stage::Extract, t.elapsed().as_secs_f64()));
    report.extracted_images = extracted.len();
    let feats: BTreeMap<u32, ImageFeatures> = extracted.into_iter().collect();

    let t = Instant::now();
    progress(ProgressEvent::Start(Stage::Match, pairs.len()));
    let matched: Vec<(usize, Option<MatchRecord>)> = pairs
        .par_iter()
        .map(|&(a, b)| {
            let (fa, fb) = (&feats[&a], &feats[&b]);
            let putative = features.match_pair(fa, fb)?;
            let (Some(va), Some(vb)) = (view(model, a), view(model, b)) else {
                return Err(Error::invalid(
                    &config.colmap_dir,
                    format!("image {a} or {b} has no camera"),
                ));
            };
            let kept = verify_with_poses(
                &va,
                &fa.keypoints,
                &vb,
                &fb.keypoints,
                &putative,
                &config.verify,
            );
            progress(ProgressEvent::Advance(Stage::Match));
            Ok((
                putative.len(),
                (!kept.is_empty()).then_some(MatchRecord {
                    image_id1: a,
                    image_id2: b,
                    pairs: kept,
                }),
            ))
        })
        .collect::<Result<_>>()?;
    progress(ProgressEvent::Finish(Stage::Match));
    report
        .seconds
        .push((Stage::Match, t.elapsed().as_secs_f64()));
    report.putative_matches = matched.iter().map(|m| m.0).sum();
    let matches = matched.into_iter().filter_map(|m| m.1).collect();
    Ok((feats, matches))
}

fn write_shard(
    config: &BuildConfig,
    spec: ShardSpec,
    model: &Reconstruction,
    features: &dyn FeatureBackend,
    feats: &BTreeMap<u32, ImageFeatures>,
    matches: &[MatchRecord],
) -> Result<()> {
    let dim = feats.values().next().map_or(0, |f| f.dim);
    let mut w = MapWriter::create(&config.out, DescriptorType::F32)?;
    w.set_meta(&MapMeta {
        kind: StoreKind::Shard {
            index: spec.index,
            count: spec.count,
        },
        feature_model: features.model(),
        descriptor_dim: dim,
        global_model: None,
        world_from_colmap: Similarity::identity(),
        scale_known: false,
        gravity_error_deg: None,
        max_keypoints: features.max_keypoints(),
        build: serde_json::json!({ "colmap": config.colmap_dir, "shard": spec.to_string() }),
    })?;
    for c in model.cameras.values() {
        w.add_camera(c)?;
    }
    for im in model.images.values() {
        w.add_image(&ImageRecord {
            image_id: im.image_id,
            name: im.name.clone(),
            camera_id: im.camera_id,
            cam_from_world: im.cam_from_world,
        })?;
    }
    for (id, f) in feats {
        w.add_features(*id, f)?;
    }
    for m in matches {
        w.add_matches(m)?;
    }
    w.finish()
}

/// Reads shard files: each must be a shard of the same count and feature model, of the same
/// images as the model; together they must cover every index once.
fn load_shards(
    paths: &[PathBuf],
    model: &Reconstruction,
    features: &dyn FeatureBackend,
    progress: &(dyn Fn(ProgressEvent) + Sync),
) -> Result<Extracted> {
    progress(ProgressEvent::Start(Stage::LoadShards, paths.len()));
    let want = features.model();
    let mut seen: BTreeMap<u32, &Path> = BTreeMap::new();
    let mut total = None;
    let mut feats = BTreeMap::new();
    let mut matches = Vec::new();
    for path in paths {
        let shard = Map::open_for_model(path, &want)?;
        let StoreKind::Shard { index, count } = shard.meta().kind else {
            return Err(Error::invalid(
                path,
                "not a shard file (built without --shard)",
            ));
        };
        if *total.get_or_insert(count) != count {
            return Err(Error::invalid(
                path,
                format!("shard {index}/{count} does not belong with shards of another count"),
            ));
        }
        if let Some(prev) = seen.insert(index, path) {
            return Err(Error::invalid(
                path,
                format!(
                    "shard {index}/{count} given twice (also {})",
                    prev.display()
                ),
            ));
        }
        let names: BTreeMap<u32, String> = shard
            .images()?
            .into_iter()
            .map(|im| (im.image_id, im.name))
            .collect();
        let expect: BTreeMap<u32, String> = model
            .images
            .values()
            .map(|im| (im.image_id, im.name.clone()))
            .collect();
        if names != expect {
            return Err(Error::invalid(
                path,
                "the shard was built from another COLMAP model (image ids or names differ)",
            ));
        }
        let spec = ShardSpec::new(index, count)?;
        let ids: Vec<u32> = expect.keys().copied().collect();
        for id in spec.owned_images(&ids) {
            feats.insert(id, shard.features(id)?);
        }
        matches.extend(shard.matches()?);
        progress(ProgressEvent::Advance(Stage::LoadShards));
    }
    progress(ProgressEvent::Finish(Stage::LoadShards));
    let count = total.unwrap_or(0);
    let missing: Vec<String> = (1..=count)
        .filter(|k| !seen.contains_key(k))
        .map(|k| format!("{k}/{count}"))
        .collect();
    if !missing.is_empty() {
        return Err(Error::Config(format!(
            "--merge: shards {} are missing",
            missing.join(", ")
        )));
    }
    matches.sort_by_key(|m| (m.image_id1, m.image_id2));
    Ok((feats, matches))
}

/// `cam_from_world` in the map frame from `cam_from_colmap`: with `world = s R c + t`,
/// `x_cam (metric) = R_c Rᵀ (world − t) + s t_c`.
fn pose_in_world(
    cam_from_colmap: &Isometry3<f64>,
    world_from_colmap: &Similarity,
) -> Isometry3<f64> {
    let r_wc = world_from_colmap.rotation3();
    let rot = cam_from_colmap.rotation * UnitQuaternion::from_rotation_matrix(&r_wc).inverse();
    let t = cam_from_colmap.translation.vector * world_from_colmap.scale
        - rot * world_from_colmap.translation;
    Isometry3::from_parts(Translation3::from(t), rot)
}

#[allow(clippy::too_many_arguments)]
fn finish_map(
    config: &BuildConfig,
    model: &Reconstruction,
    frame: &WorldFrame,
    feats: &BTreeMap<u32, ImageFeatures>,
    matches: &[MatchRecord],
    features: &dyn FeatureBackend,
    global: Option<&dyn GlobalBackend>,
    progress: &(dyn Fn(ProgressEvent) + Sync),
    mut report: BuildReport,
    t0: Instant,
) -> Result<BuildReport> {
    // Triangulation (COLMAP frame).
    let t = Instant::now();
    let counts: BTreeMap<u32, usize> = feats
        .iter()
        .map(|(id, f)| (*id, f.keypoints.len()))
        .collect();
    let tracks = build_tracks(&counts, matches);
    progress(ProgressEvent::Start(Stage::Triangulate, 1));
    let view_of = |id: u32| view(model, id);
    let keypoint = |o: crate::store::Observation| {
        feats
            .get(&o.image_id)
            .and_then(|f| f.keypoints.get(o.keypoint_idx as usize).copied())
    };
    let (points, stats) = triangulate_tracks(&tracks, &view_of, &keypoint, &config.triangulation);
    progress(ProgressEvent::Finish(Stage::Triangulate));
    info!(?stats, "triangulated");
    report.triangulation = Some(stats);
    report
        .seconds
        .push((Stage::Triangulate, t.elapsed().as_secs_f64()));

    // Global descriptors.
    let t = Instant::now();
    let global_out = match global {
        Some(g) => {
            progress(ProgressEvent::Start(Stage::Global, feats.len()));
            let input: Vec<(u32, PathBuf, &ImageFeatures)> = feats
                .iter()
                .map(|(id, f)| (*id, config.images_dir.join(&model.images[id].name), f))
                .collect();
            let out = g.describe(&input, &|| progress(ProgressEvent::Advance(Stage::Global)))?;
            progress(ProgressEvent::Finish(Stage::Global));
            Some((g.model(), out))
        }
        None => None,
    };
    report
        .seconds
        .push((Stage::Global, t.elapsed().as_secs_f64()));

    // Store.
    let t = Instant::now();
    progress(ProgressEvent::Start(Stage::Store, points.len()));
    let wfc = &frame.world_from_colmap;
    let dim = feats.values().next().map_or(0, |f| f.dim);
    let mut w = MapWriter::create(&config.out, config.descriptor_type)?;
    w.set_meta(&MapMeta {
        kind: StoreKind::Map,
        feature_model: features.model(),
        descriptor_dim: dim,
        global_model: global_out.as_ref().map(|g| g.0.clone()),
        world_from_colmap: *wfc,
        scale_known: frame.scale_known,
        gravity_error_deg: frame.gravity_error_deg,
        // Merged shards were extracted by other runs: their budget is not known here.
        max_keypoints: match config.work {
            Work::OneShot => features.max_keypoints(),
            _ => None,
        },
        build: serde_json::json!({
            "colmap": config.colmap_dir,
            "images": config.images_dir,
            "pairs": report.pairs,
            "pair_source": report.pair_source,
            "verified_matches": report.verified_matches,
            "frame": frame.report,
            "excluded_images": config.exclude_images,
        }),
    })?;
    for c in model.cameras.values() {
        w.add_camera(c)?;
    }
    for im in model.images.values() {
        w.add_image(&ImageRecord {
            image_id: im.image_id,
            name: im.name.clone(),
            camera_id: im.camera_id,
            cam_from_world: pose_in_world(&im.cam_from_world, wfc),
        })?;
    }
    for (id, f) in feats {
        w.add_features(*id, f)?;
    }
    for m in matches {
        w.add_matches(m)?;
    }
    for (i, p) in points.iter().enumerate() {
        w.add_point(&PointRecord {
            point3d_id: i as u64 + 1,
            xyz: wfc.apply_point(&p.xyz),
            rgb: [0, 0, 0],
            error: p.error,
            track: p.track.clone(),
        })?;
        progress(ProgressEvent::Advance(Stage::Store));
    }
    let covis = shared_point_counts(
        points
            .iter()
            .map(|p| p.track.iter().map(|o| o.image_id).collect::<Vec<_>>()),
    );
    for ((a, b), n) in covis {
        w.add_covisibility(a, b, n)?;
    }
    if let Some((_, out)) = &global_out {
        for (id, d) in &out.descriptors {
            w.add_global_descriptor(*id, d)?;
        }
        for (key, data) in &out.blobs {
            w.add_blob(key, data)?;
        }
    }
    for tag in &frame.tags {
        w.add_tag(tag)?;
    }
    w.finish()?;
    progress(ProgressEvent::Finish(Stage::Store));
    report
        .seconds
        .push((Stage::Store, t.elapsed().as_secs_f64()));
    report.total_seconds = t0.elapsed().as_secs_f64();
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Rotation3, Vector3};

    #[test]
    fn poses_follow_the_similarity() {
        let s = Similarity::new(
            2.0,
            Rotation3::from_euler_angles(0.3, -0.2, 1.0),
            Vector3::new(1.0, 2.0, 3.0),
        );
        let cam_from_colmap = Isometry3::from_parts(
            Translation3::new(0.1, 0.2, 0.3),
            UnitQuaternion::from_euler_angles(0.5, 0.1, -0.4),
        );
        let c = Point3::new(0.7, -1.1, 2.0);
        let metric = cam_from_colmap * c;
        let p = pose_in_world(&cam_from_colmap, &s) * s.apply_point(&c);
        assert!((p.coords - metric.coords * 2.0).norm() < 1e-9);
    }
}
