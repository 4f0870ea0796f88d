//! Issue 7 (tags, covisibility) on the `tiny` simulate scenario (seed 7): AprilTags detected
//! in the mapping images with `maps::tags`, triangulated with the COLMAP export's poses, give
//! the metric scale, gravity and, with `world/tags.csv`, the similarity `world_from_colmap`
//! that `scenario.json` records as the truth. Also the covisibility of the export's tracks.

use std::collections::BTreeMap;
use std::path::PathBuf;

use reloc_pdr_core::geometry::{Similarity, SimilarityJson};
use reloc_pdr_eval::synthetic::scenario::{simulate, NoProgress, SimulateOptions};
use reloc_pdr_eval::synthetic::world::WorldDescription;
use reloc_pdr_maps::colmap::read_text_model;
use reloc_pdr_maps::covisibility::{Covisibility, MAX_SCENE_CLUSTER};
use reloc_pdr_maps::tags::{
    detect_files, estimate_tag_frame, read_tag_reference, unproject_undistorted,
    views_from_detections, DetectorConfig, TagFrameConfig, TagScaleInput,
};

struct Scene {
    _dir: tempfile::TempDir,
    root: PathBuf,
}

fn tiny() -> Scene {
    let dir = tempfile::tempdir().expect("tempdir");
    let root = dir.path().join("tiny");
    let world = WorldDescription::builtin("tiny").expect("tiny world");
    let options = SimulateOptions {
        seed: 7,
        size: None,
        out: root.clone(),
        force: false,
    };
    simulate(&world, &options, &NoProgress).expect("simulate tiny");
    Scene { _dir: dir, root }
}

/// Figures (tiny seed 7, 640 x 480; the export's focal length is 0.76 % short, its poses carry
/// 1 cm / 0.1 deg per-frame noise and 5 cm / 0.3 deg drift): see the `println!`s. The
/// `--tag-size` scale comes from single-view tag poses (`tags::pnp`) and inherits the
/// export's focal error (PnP distances scale with the focal length), so it is asserted at 3 %;
/// with `tags.csv` the scale comes from the whole route and is asserted at the issue's
/// 0.5 %, the camera centres at its 5 cm.
#[test]
fn tags_give_scale_gravity_and_world_frame_of_the_colmap_export() {
    let scene = tiny();
    let root = &scene.root;
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("scenario.json")).expect("json"))
            .expect("json");
    let truth: SimilarityJson =
        serde_json::from_value(json["world_from_colmap"].clone()).expect("world_from_colmap");
    let truth = Similarity::from_json(&truth);
    let model = read_text_model(&root.join("mapping/colmap")).expect("model");

    // Detection over every database image.
    let ids: Vec<u32> = model.images.keys().copied().collect();
    let paths: Vec<PathBuf> = ids
        .iter()
        .map(|id| root.join("mapping/images").join(&model.images[id].name))
        .collect();
    let found = detect_files(&paths, &DetectorConfig::default()).expect("detect");
    let detections: BTreeMap<u32, _> = ids.iter().copied().zip(found).collect();
    let n_det: usize = detections.values().map(Vec::len).sum();
    let views = views_from_detections(&model, &detections, unproject_undistorted).expect("views");
    let poses: Vec<_> = model.images.values().map(|im| im.cam_from_world).collect();

    // --tag-size only: scale and gravity.
    let report = estimate_tag_frame(
        &views,
        &poses,
        &TagScaleInput::Size(0.16),
        &TagFrameConfig::default(),
    )
    .expect("tag frame");
    let err = report.errors_against(&truth);
    let ss = report.sighting_scale.as_ref().expect("sighting scale");
    println!(
        "tiny seed 7: {n_det} detections, {} tags triangulated ({} skipped); tag-size scale \
         error {:+.3} % from {} sightings of {} tags ({} out, centre RMS {:.4} m; triangulated \
         edges alone {:+.3} %), gravity error {:.3} deg from {:?} (cameras alone {:?} deg off \
         the tags)",
        report.tags.len(),
        report.skipped.len(),
        100.0 * err.tag_scale_error,
        ss.inliers,
        ss.tags,
        ss.outliers,
        ss.rms_m,
        100.0 * err.edge_scale_error,
        err.gravity_error_deg,
        report.gravity.source,
        report.gravity.tags_vs_cameras_deg,
    );
    assert!(ss.tags >= 3, "{} tags with sightings", ss.tags);
    assert!(
        err.tag_scale_error.abs() < 0.03,
        "scale error {}",
        err.tag_scale_error
    );
    assert!(
        err.gravity_error_deg < 2.0,
        "gravity error {}",
        err.gravity_error_deg
    );
    for t in &report.tags {
        assert!(t.rms_px < 4.0 && !t.views.is_empty());
    }

    // --tags: the similarity into the marker frame.
    let reference = read_tag_reference(&root.join("world/tags.csv")).expect("tags.csv");
    let report = estimate_tag_frame(
        &views,
        &poses,
        &TagScaleInput::Reference(reference),
        &TagFrameConfig::default(),
    )
    .expect("tag frame");
    let fit = report.sighting_fit.as_ref().expect("sighting fit");
    let sim = report.surveyed_fit().expect("fit");
    let err = report.errors_against(&truth);
    // Camera centres through the fitted and the true transform.
    let mut sq = 0.0;
    for im in model.images.values() {
        let c = im.center();
        sq += (sim.apply_point(&c) - truth.apply_point(&c)).norm_squared();
    }
    let centre_rms = (sq / model.images.len() as f64).sqrt();
    println!(
        "with tags.csv: {} tags matched, {} sightings in, {} out, tag centre RMS {:.4} m (max \
         {:.4} m), scale error {:+.3} %, gravity error {:.3} deg, camera centres vs the true \
         transform RMS {:.4} m",
        fit.tags_matched,
        fit.inliers,
        fit.outliers,
        fit.rms_m,
        fit.max_m,
        100.0 * err.scale_error,
        err.gravity_error_deg,
        centre_rms
    );
    assert!(fit.rms_m < 0.05, "tag centre RMS {}", fit.rms_m);
    assert!(
        err.scale_error.abs() < 0.005,
        "scale error {}",
        err.scale_error
    );
    assert!(err.gravity_error_deg < 2.0);
    assert!(centre_rms < 0.05, "camera centre RMS {centre_rms}");

    // Covisibility of the export's tracks: neighbouring frames share the most points.
    let covis = Covisibility::from_reconstruction(&model);
    let mut near = 0usize;
    let mut total = 0usize;
    for &id in &ids {
        let cluster = covis.scene_cluster(id, MAX_SCENE_CLUSTER, 1);
        assert_eq!(cluster[0], id);
        assert!(cluster.len() <= MAX_SCENE_CLUSTER);
        if let Some(&(best, _)) = covis.top(id, 1).first() {
            total += 1;
            if best.abs_diff(id) <= 8 {
                near += 1;
            }
        }
    }
    println!("covisibility: most covisible image within 8 frames for {near} of {total} images");
    assert!(total + 2 >= ids.len());
    assert!(near * 10 >= total * 9);
}
