//! Integration tests of `simulate` on the built-in `tiny` scenario (generated once per test
//! binary): AprilTag geometry (issue 4, item 1), the COLMAP export's similarity (item 3),
//! file layout and consistency, and determinism per seed.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use apriltag::{DetectorBuilder, Family, Image};
use nalgebra::{Matrix3, Point3, Vector3};

use reloc_pdr_core::trajectory::read_tum;
use reloc_pdr_eval::synthetic::camera::Intrinsics;
use reloc_pdr_eval::synthetic::scenario::{simulate, NoProgress, SimulateOptions};
use reloc_pdr_eval::synthetic::tags::read_tags_csv;
use reloc_pdr_eval::synthetic::world::WorldDescription;
use reloc_pdr_maps::colmap::read_text_model;

const SEED: u64 = 7;
/// A tag counts as visible (resolved) when the shortest edge of its black square spans at
/// least this many pixels: 1.5 px per module of the 8-module square.
const MIN_RESOLVED_EDGE_PX: f64 = 12.0;

struct Generated {
    _dir: tempfile::TempDir,
    root: PathBuf,
}

fn tiny() -> &'static Path {
    static GEN: OnceLock<Generated> = OnceLock::new();
    &GEN.get_or_init(|| {
        let dir = tempfile::tempdir().expect("tempdir");
        let root = dir.path().join("tiny");
        let world = WorldDescription::builtin("tiny").expect("tiny world");
        let options = SimulateOptions {
            seed: SEED,
            size: None,
            out: root.clone(),
        };
        simulate(&world, &options, &NoProgress).expect("simulate tiny");
        Generated { _dir: dir, root }
    })
    .root
}

fn scenario_json(root: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(root.join("scenario.json")).expect("scenario.json");
    serde_json::from_str(&text).expect("json")
}

fn intrinsics(json: &serde_json::Value) -> Intrinsics {
    let k = &json["intrinsics"];
    let f = |name: &str| k[name].as_f64().expect(name);
    Intrinsics {
        width: f("width") as u32,
        height: f("height") as u32,
        fx: f("fx"),
        fy: f("fy"),
        cx: f("cx"),
        cy: f("cy"),
        k1: f("k1"),
    }
}

#[test]
fn writes_every_file_of_the_layout() {
    let root = tiny();
    for f in [
        "world/tags.csv",
        "mapping/colmap/cameras.txt",
        "mapping/colmap/images.txt",
        "mapping/colmap/points3D.txt",
        "mapping/groundtruth.tum",
        "query/imu.csv",
        "query/images.csv",
        "query/groundtruth.tum",
        "query/markers.csv",
        "query/steps.csv",
        "scenario.json",
        "mapping/images/00000.png",
        "query/images/00000.png",
    ] {
        assert!(root.join(f).is_file(), "missing {f}");
    }
    let json = scenario_json(root);
    let n_map = json["mapping_images"].as_u64().expect("n") as usize;
    assert_eq!(
        std::fs::read_dir(root.join("mapping/images"))
            .expect("dir")
            .count(),
        n_map
    );
    let images_csv = std::fs::read_to_string(root.join("query/images.csv")).expect("csv");
    assert_eq!(
        images_csv.lines().count() - 1,
        json["query_images"].as_u64().expect("q") as usize
    );
    assert_eq!(json["query_images"], json["steps"]);
    let imu = std::fs::read_to_string(root.join("query/imu.csv")).expect("imu");
    assert_eq!(imu.lines().next(), Some("t,ax,ay,az,gx,gy,gz"));
}

/// Issue 4, item 1: detected tag corners within 1 px of the projected surveyed corners.
#[test]
fn detected_tag_corners_match_projected_world_corners() {
    let root = tiny();
    let json = scenario_json(root);
    let k = intrinsics(&json);
    let tags = read_tags_csv(&root.join("world/tags.csv")).expect("tags");
    assert!(tags.len() >= 6, "tiny places {} tags", tags.len());
    let gt = read_tum(&root.join("mapping/groundtruth.tum")).expect("gt");
    let mut detector = DetectorBuilder::new()
        .add_family_bits(Family::tag_36h11(), 1)
        .build()
        .expect("detector");
    detector.set_decimation(1.0);
    detector.set_refine_edges(true);
    let (mut detections, mut worst, mut sum, mut n_corners) = (0usize, 0.0f64, 0.0f64, 0usize);
    let mut unresolved = 0usize;
    let mut seen_ids = std::collections::BTreeSet::new();
    for (i, pose) in gt.iter().enumerate() {
        let png = root.join(format!("mapping/images/{i:05}.png"));
        let grey = image::open(&png).expect("png").to_luma8();
        let (w, h) = (grey.width() as usize, grey.height() as usize);
        let mut img = Image::zeros_with_stride(w, h, w).expect("image");
        img.as_slice_mut().copy_from_slice(grey.as_raw());
        let cam_from_world =
            nalgebra::Isometry3::from_parts(pose.position.into(), pose.rotation).inverse();
        for det in detector.detect(&img) {
            let tag = tags
                .iter()
                .find(|t| t.id as usize == det.id())
                .expect("detected id is a placed tag");
            let projected: Vec<[f64; 2]> = tag
                .corners()
                .iter()
                .map(|c| k.project(&(cam_from_world * c).coords).expect("in front"))
                .collect();
            let shortest_edge = (0..4)
                .map(|j| {
                    let (a, b) = (projected[j], projected[(j + 1) % 4]);
                    (a[0] - b[0]).hypot(a[1] - b[1])
                })
                .fold(f64::INFINITY, f64::min);
            if shortest_edge < MIN_RESOLVED_EDGE_PX {
                unresolved += 1;
                continue;
            }
            detections += 1;
            seen_ids.insert(tag.id);
            for (c_det, p) in det.corners().iter().zip(&projected) {
                // The AprilTag library and the simulator (COLMAP) both put the centre of the
                // top-left pixel at (0.5, 0.5).
                let err = (c_det[0] - p[0]).hypot(c_det[1] - p[1]);
                worst = worst.max(err);
                sum += err;
                n_corners += 1;
            }
        }
    }
    let mean = sum / n_corners.max(1) as f64;
    println!(
        "{detections} detections of {} tags: corner error mean {mean:.3} px, max {worst:.3} px \
         ({unresolved} detections of tags under {MIN_RESOLVED_EDGE_PX} px left out)",
        seen_ids.len()
    );
    assert!(detections >= 10, "only {detections} detections");
    assert!(seen_ids.len() >= 4, "only tags {seen_ids:?} detected");
    assert!(worst < 1.0, "worst corner error {worst} px");
}

/// Issue 4, item 3: scenario.json's similarity maps the COLMAP camera centres onto the world
/// ground truth, to the stated pose noise; 3-D points reproject onto their observations.
#[test]
fn colmap_export_maps_onto_ground_truth_through_the_similarity() {
    let root = tiny();
    let json = scenario_json(root);
    let sim = &json["world_from_colmap"];
    let scale = sim["scale"].as_f64().expect("scale");
    let r: Vec<f64> = (0..3)
        .flat_map(|i| (0..3).map(move |j| (i, j)))
        .map(|(i, j)| sim["rotation"][i][j].as_f64().expect("r"))
        .collect();
    let rot = Matrix3::from_row_slice(&r);
    let t = Vector3::new(
        sim["translation"][0].as_f64().expect("t"),
        sim["translation"][1].as_f64().expect("t"),
        sim["translation"][2].as_f64().expect("t"),
    );
    assert!((rot.transpose() * rot - Matrix3::identity()).norm() < 1e-9);
    assert!(
        (scale - 1.0).abs() > 1e-3 || rot != Matrix3::identity(),
        "frame is not disguised"
    );
    let noise_m = json["colmap_pose_noise_m"].as_f64().expect("noise");
    let noise_deg = json["colmap_pose_noise_deg"].as_f64().expect("noise");
    let model = read_text_model(&root.join("mapping/colmap")).expect("model");
    let gt = read_tum(&root.join("mapping/groundtruth.tum")).expect("gt");
    assert_eq!(model.images.len(), gt.len());
    let (mut worst_pos, mut sum2, mut worst_rot) = (0.0f64, 0.0f64, 0.0f64);
    for (i, pose) in gt.iter().enumerate() {
        let image = &model.images[&(i as u32 + 1)];
        assert_eq!(image.name, format!("{i:05}.png"));
        let centre = image.center();
        let world = rot * centre.coords * scale + t;
        let e = (world - pose.position).norm();
        worst_pos = worst_pos.max(e);
        sum2 += e * e;
        // Rotation: world_from_cam = R_sim * colmap_from_cam.
        let colmap_from_cam = image.cam_from_world.rotation.inverse().to_rotation_matrix();
        let world_from_cam = rot * colmap_from_cam.matrix();
        let d = pose.rotation.to_rotation_matrix().matrix().transpose() * world_from_cam;
        let angle = ((d.trace() - 1.0) / 2.0)
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees();
        worst_rot = worst_rot.max(angle);
    }
    let rms = (sum2 / gt.len() as f64).sqrt();
    println!(
        "camera centres: rms {rms:.4} m, max {worst_pos:.4} m; rotation max {worst_rot:.3} deg"
    );
    // 3-D noise of sigma per axis: rms of the norm is sqrt(3) sigma; max within 5 sigma.
    assert!(
        rms < 2.0 * 3f64.sqrt() * noise_m && rms > 0.3 * noise_m,
        "rms {rms}"
    );
    assert!(worst_pos < 5.0 * 3f64.sqrt() * noise_m, "max {worst_pos}");
    assert!(
        worst_rot < 5.0 * 3f64.sqrt() * noise_deg,
        "rotation {worst_rot}"
    );
    // Points: seen twice or more, consistent tracks, small reprojection errors.
    let cam = &model.cameras[&1];
    let (fx, fy, cx, cy) = cam.pinhole();
    assert!(model.points3d.len() > 1000);
    let mut errs: Vec<f64> = Vec::new();
    for p in model.points3d.values() {
        assert!(p.track.len() >= 2);
        for e in &p.track {
            let im = &model.images[&e.image_id];
            let obs = im.points2d[e.point2d_idx as usize];
            let x = im.cam_from_world * p.xyz;
            let uv = [fx * x.x / x.z + cx, fy * x.y / x.z + cy];
            errs.push((uv[0] - obs.xy[0]).hypot(uv[1] - obs.xy[1]));
        }
    }
    errs.sort_by(f64::total_cmp);
    let median = errs[errs.len() / 2];
    println!(
        "reprojection error median {median:.3} px over {} observations",
        errs.len()
    );
    assert!(median < 3.0, "median reprojection error {median}");
    // A point maps to the world surface it came from: inside the corridor's bounding box.
    for p in model.points3d.values().take(200) {
        let w = rot * p.xyz.coords * scale + t;
        assert!(w.z > -0.01 && w.z < 2.71, "point height {}", w.z);
        assert!(Point3::from(w).x > -2.0 && w.x < 12.0 && w.y > -2.0 && w.y < 7.0);
    }
}

#[test]
fn same_seed_gives_identical_files_other_seed_differs() {
    let root = tiny();
    let dir = tempfile::tempdir().expect("tmp");
    let world = WorldDescription::builtin("tiny").expect("tiny");
    let again = dir.path().join("again");
    simulate(
        &world,
        &SimulateOptions {
            seed: SEED,
            size: None,
            out: again.clone(),
        },
        &NoProgress,
    )
    .expect("again");
    for f in [
        "scenario.json",
        "world/tags.csv",
        "query/imu.csv",
        "mapping/colmap/points3D.txt",
        "mapping/images/00010.png",
        "query/images/00005.png",
    ] {
        let (a, b) = (
            std::fs::read(root.join(f)).expect("a"),
            std::fs::read(again.join(f)).expect("b"),
        );
        assert!(a == b, "{f} differs between two runs with the same seed");
    }
    let other = dir.path().join("other");
    simulate(
        &world,
        &SimulateOptions {
            seed: SEED + 1,
            size: Some((64, 48)),
            out: other.clone(),
        },
        &NoProgress,
    )
    .expect("other");
    let (a, b) = (
        std::fs::read(root.join("query/imu.csv")).expect("a"),
        std::fs::read(other.join("query/imu.csv")).expect("b"),
    );
    assert!(a != b, "another seed gives the same IMU");
    let small = image::open(other.join("mapping/images/00000.png")).expect("png");
    assert_eq!((small.width(), small.height()), (64, 48));
}
