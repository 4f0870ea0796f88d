//! Integration tests of `simulate` on the built-in `tiny` scenario (generated once per test
//! binary): AprilTag geometry (issue 4, item 1), the COLMAP export's errors after a similarity
//! fit (issue 9, figure 2), the camera stream's timing (issue 9, figure 1), file layout and
//! consistency, determinism per seed, and the library's refusal of degenerate worlds and
//! non-empty output folders (issue 9, figure 4).
//!
//! `RELOC_PDR_SIM_OUT=DIR` (a folder written by `reloc-pdr simulate`) makes
//! `figures_of_a_generated_scenario` print figures 1 and 2 for that scenario too.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use apriltag::{DetectorBuilder, Family, Image};
use nalgebra::{Matrix3, Point3, Vector3};

use reloc_pdr_core::geometry::umeyama;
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
            force: false,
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
        "query/camera.json",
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
    // The camera stream runs on its own clock: about rate × duration frames, whatever the steps.
    let rate = json["camera_stream"]["rate_hz"].as_f64().expect("rate");
    let duration = json["walk_duration_s"].as_f64().expect("duration");
    let frames = json["query_images"].as_u64().expect("q") as f64;
    assert!((frames - rate * duration).abs() <= 2.0, "{frames} frames");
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

fn json_f64(v: &serde_json::Value, what: &str) -> f64 {
    v.as_f64()
        .unwrap_or_else(|| panic!("scenario.json: {what} missing"))
}

/// Reads `t,file` rows of `query/images.csv`.
fn image_times(root: &Path) -> Vec<f64> {
    let text = std::fs::read_to_string(root.join("query/images.csv")).expect("images.csv");
    text.lines()
        .skip(1)
        .map(|l| l.split(',').next().expect("t").parse().expect("t"))
        .collect()
}

/// Figure 1: photos and steps, time from each true step to the nearest photo (photo times on
/// the IMU clock as the pipeline sees them: images.csv t − the reported offset).
fn stream_figures(root: &Path) -> (usize, usize, f64, f64) {
    let json = scenario_json(root);
    let offset = json_f64(&json["camera_stream"]["clock_offset_s"], "clock_offset_s");
    let residual = json_f64(&json["camera_clock_residual_s"], "camera_clock_residual_s");
    let photos: Vec<f64> = image_times(root).iter().map(|t| t - offset).collect();
    let steps_text = std::fs::read_to_string(root.join("query/steps.csv")).expect("steps");
    let steps: Vec<f64> = steps_text
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().expect("t").parse().expect("t"))
        .collect();
    let mut gaps: Vec<f64> = steps
        .iter()
        .map(|s| {
            photos
                .iter()
                .map(|p| (p - s).abs())
                .fold(f64::INFINITY, f64::min)
        })
        .collect();
    gaps.sort_by(f64::total_cmp);
    let (median, max) = (gaps[gaps.len() / 2], gaps[gaps.len() - 1]);
    println!(
        "{}: {} photos, {} steps; true step to nearest photo: median {:.1} ms, max {:.1} ms; \
         clock offset written {:.1} ms, residual used {:.2} ms, mean exposure {:.1} ms",
        root.display(),
        photos.len(),
        steps.len(),
        1e3 * median,
        1e3 * max,
        1e3 * offset,
        1e3 * residual,
        1e3 * json_f64(&json["mean_exposure_s"], "mean_exposure_s"),
    );
    (photos.len(), steps.len(), median, max)
}

/// Figure 2 numbers of the COLMAP export of a scenario folder.
struct ExportFigures {
    pos_rms: f64,
    pos_max: f64,
    rot_rms_deg: f64,
    rot_max_deg: f64,
    focal_error: f64,
    reprojection_median_px: f64,
    points: usize,
}

fn rotation_angle_deg(m: &Matrix3<f64>) -> f64 {
    ((m.trace() - 1.0) / 2.0)
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

/// Camera poses of the export against `mapping/groundtruth.tum` after a Sim(3) fit of the
/// centres; intrinsics against the renderer's; reprojection errors of the tracks.
fn export_figures(root: &Path) -> ExportFigures {
    let json = scenario_json(root);
    let k_true = intrinsics(&json);
    let model = read_text_model(&root.join("mapping/colmap")).expect("model");
    let gt = read_tum(&root.join("mapping/groundtruth.tum")).expect("gt");
    assert_eq!(model.images.len(), gt.len());
    let (mut src, mut dst) = (Vec::new(), Vec::new());
    for (i, pose) in gt.iter().enumerate() {
        let image = &model.images[&(i as u32 + 1)];
        assert_eq!(image.name, format!("{i:05}.png"));
        src.push(image.center().coords);
        dst.push(pose.position);
    }
    let sim = umeyama(&src, &dst, 3, true).expect("fit");
    let pos: Vec<f64> = src
        .iter()
        .zip(&dst)
        .map(|(a, b)| (sim.apply(a) - b).norm())
        .collect();
    let rot: Vec<f64> = gt
        .iter()
        .enumerate()
        .map(|(i, pose)| {
            let image = &model.images[&(i as u32 + 1)];
            let colmap_from_cam = image.cam_from_world.rotation.inverse().to_rotation_matrix();
            let world_from_cam = sim.rotation * colmap_from_cam.matrix();
            let d = pose.rotation.to_rotation_matrix().matrix().transpose() * world_from_cam;
            rotation_angle_deg(&d)
        })
        .collect();
    let rms = |v: &[f64]| (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt();
    let max = |v: &[f64]| v.iter().cloned().fold(0.0, f64::max);
    let cam = &model.cameras[&1];
    let (fx, fy, cx, cy) = cam.pinhole();
    let k1 = if cam.params.len() > 4 {
        cam.params[4]
    } else {
        0.0
    };
    let focal_error = fx / k_true.fx - 1.0;
    let mut errs: Vec<f64> = Vec::new();
    for p in model.points3d.values() {
        assert!(p.track.len() >= 2);
        for e in &p.track {
            let im = &model.images[&e.image_id];
            let obs = im.points2d[e.point2d_idx as usize];
            let x = im.cam_from_world * p.xyz;
            let (u, v) = (x.x / x.z, x.y / x.z);
            let d = 1.0 + k1 * (u * u + v * v);
            let uv = [fx * u * d + cx, fy * v * d + cy];
            errs.push((uv[0] - obs.xy[0]).hypot(uv[1] - obs.xy[1]));
        }
    }
    errs.sort_by(f64::total_cmp);
    let figures = ExportFigures {
        pos_rms: rms(&pos),
        pos_max: max(&pos),
        rot_rms_deg: rms(&rot),
        rot_max_deg: max(&rot),
        focal_error,
        reprojection_median_px: errs[errs.len() / 2],
        points: model.points3d.len(),
    };
    println!(
        "{}: export after a Sim(3) fit (scale {:.4}): position RMS {:.4} m, max {:.4} m; \
         rotation RMS {:.3}°, max {:.3}°; focal {:+.3} % (fx {:.2} vs {:.2}), principal point \
         ({:+.2}, {:+.2}) px; {} points, reprojection median {:.3} px over {} observations",
        root.display(),
        sim.scale,
        figures.pos_rms,
        figures.pos_max,
        figures.rot_rms_deg,
        figures.rot_max_deg,
        100.0 * focal_error,
        fx,
        k_true.fx,
        cx - k_true.cx,
        cy - k_true.cy,
        figures.points,
        figures.reprojection_median_px,
        errs.len()
    );
    let _ = fy;
    figures
}

/// Issue 9, figure 2 (and issue 4, item 3): scenario.json's similarity disguises the frame;
/// after a similarity fit the export's poses are off by the stated drift and noise, its focal
/// length by 0.5-1 %, and its triangulated points reproject onto their keypoints.
#[test]
fn colmap_export_carries_drift_intrinsics_error_and_triangulated_points() {
    let root = tiny();
    let json = scenario_json(root);
    let sim = &json["world_from_colmap"];
    let scale = json_f64(&sim["scale"], "scale");
    let r: Vec<f64> = (0..3)
        .flat_map(|i| (0..3).map(move |j| (i, j)))
        .map(|(i, j)| sim["rotation"][i][j].as_f64().expect("r"))
        .collect();
    let rot = Matrix3::from_row_slice(&r);
    let t = Vector3::new(
        json_f64(&sim["translation"][0], "t"),
        json_f64(&sim["translation"][1], "t"),
        json_f64(&sim["translation"][2], "t"),
    );
    assert!((rot.transpose() * rot - Matrix3::identity()).norm() < 1e-9);
    assert!(
        (scale - 1.0).abs() > 1e-3 || rot != Matrix3::identity(),
        "frame is not disguised"
    );
    let errors = &json["map_errors"];
    let noise_m = json_f64(&errors["pose_noise_m"], "pose_noise_m");
    let drift_m = json_f64(&errors["pose_drift_m"], "pose_drift_m");
    let noise_deg = json_f64(&errors["pose_noise_deg"], "pose_noise_deg");
    let drift_deg = json_f64(&errors["pose_drift_deg"], "pose_drift_deg");
    let f = export_figures(root);
    // Per axis sigma at most noise + drift: the norm's RMS within 2 sqrt(3) of it, max 5 sqrt(3).
    let (sigma_m, sigma_deg) = (noise_m + drift_m, noise_deg + drift_deg);
    assert!(f.pos_rms < 2.0 * 3f64.sqrt() * sigma_m, "rms {}", f.pos_rms);
    assert!(f.pos_rms > 0.3 * noise_m, "rms {} (no error?)", f.pos_rms);
    assert!(f.pos_max < 5.0 * 3f64.sqrt() * sigma_m, "max {}", f.pos_max);
    assert!(
        f.rot_max_deg < 5.0 * 3f64.sqrt() * sigma_deg,
        "rot {}",
        f.rot_max_deg
    );
    // Intrinsics off by 0.5-1 % (the world file's default range), as scenario.json states.
    assert!(
        (0.005 - 1e-9..=0.01 + 1e-9).contains(&f.focal_error.abs()),
        "focal error {}",
        f.focal_error
    );
    assert!((f.focal_error - json_f64(&errors["focal_error"], "focal_error")).abs() < 1e-6);
    assert!(f.points > 1000, "{} points", f.points);
    assert!(
        f.reprojection_median_px < 3.0,
        "{}",
        f.reprojection_median_px
    );
    // Triangulated, not copied: points lie near (not on) the world surfaces; through the true
    // similarity they stay inside the corridor's bounding box (with the drift's slack).
    let model = read_text_model(&root.join("mapping/colmap")).expect("model");
    for p in model.points3d.values().take(200) {
        let w = rot * p.xyz.coords * scale + t;
        assert!(w.z > -0.3 && w.z < 3.0, "point height {}", w.z);
        assert!(Point3::from(w).x > -2.5 && w.x < 12.5 && w.y > -2.5 && w.y < 7.5);
    }
    let off_floor = model
        .points3d
        .values()
        .map(|p| (rot * p.xyz.coords * scale + t).z)
        .filter(|z| z.abs() < 0.2)
        .filter(|z| z.abs() > 1e-4)
        .count();
    assert!(
        off_floor > 0,
        "floor points sit exactly on z = 0: not triangulated"
    );
}

/// Issue 9, figure 1 on `tiny`: photos on the camera's clock, not at the steps.
#[test]
fn query_photos_come_from_a_stream_on_the_camera_clock() {
    let root = tiny();
    let json = scenario_json(root);
    let (photos, steps, median, max) = stream_figures(root);
    assert_ne!(photos, steps);
    let rate = json_f64(&json["camera_stream"]["rate_hz"], "rate");
    // Frames about 1/rate apart, not at heel strikes.
    let times = image_times(root);
    for w in times.windows(2) {
        let dt = w[1] - w[0];
        assert!((dt * rate - 1.0).abs() < 0.1, "frame interval {dt}");
    }
    assert!(max <= 0.5 / rate + 0.01, "max gap {max}");
    assert!(median > 0.0);
    let residual = json_f64(&json["camera_clock_residual_s"], "residual");
    assert!(residual != 0.0 && residual.abs() < 0.02, "{residual}");
    let camera: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(root.join("query/camera.json")).expect("camera.json"),
    )
    .expect("json");
    assert_eq!(
        camera["clock_offset_s"],
        json["camera_stream"]["clock_offset_s"]
    );
    assert!(camera.get("residual").is_none());
}

/// Figures 1 and 2 of a scenario generated by the CLI (`RELOC_PDR_SIM_OUT=DIR`); skipped
/// without it.
#[test]
fn figures_of_a_generated_scenario() {
    let Some(dir) = std::env::var_os("RELOC_PDR_SIM_OUT") else {
        eprintln!("RELOC_PDR_SIM_OUT unset: skipping the figures of a generated scenario");
        return;
    };
    let root = PathBuf::from(dir);
    assert!(
        root.join("scenario.json").is_file(),
        "RELOC_PDR_SIM_OUT={} holds no scenario",
        root.display()
    );
    stream_figures(&root);
    export_figures(&root);
}

fn degenerate(edit: impl Fn(&mut WorldDescription)) -> String {
    let mut world = WorldDescription::builtin("tiny").expect("tiny");
    edit(&mut world);
    let dir = tempfile::tempdir().expect("tmp");
    let out = dir.path().join("out");
    let options = SimulateOptions {
        seed: 1,
        size: Some((32, 24)),
        out: out.clone(),
        force: false,
    };
    let err = simulate(&world, &options, &NoProgress)
        .expect_err("a degenerate world must be refused")
        .to_string();
    assert!(!out.exists(), "output written for a refused world: {err}");
    err
}

/// Issue 9, figure 4 (library side): `simulate` itself validates the world.
#[test]
fn the_library_entry_point_refuses_degenerate_worlds() {
    let e = degenerate(|w| {
        let p = w.route.waypoints[0];
        w.route.waypoints[1] = p;
    });
    assert!(
        e.contains("route.waypoints") && e.contains("points 0 and 1"),
        "{e}"
    );
    let e = degenerate(|w| w.corridors[0].path = vec![[1.0, 1.0], [1.0, 1.0]]);
    assert!(e.contains("corridors[0].path"), "{e}");
    let e = degenerate(|w| {
        w.occluders
            .push(reloc_pdr_eval::synthetic::world::Occluder {
                kind: reloc_pdr_eval::synthetic::world::OccluderKind::Person,
                path: vec![[0.0, 0.0]],
                offset_m: 0.0,
                speed_mps: 1.0,
                start_m: 0.0,
            })
    });
    assert!(
        e.contains("occluders[") && e.contains("at least two points"),
        "{e}"
    );
}

/// Issue 9, figure 4 (library side): a non-empty output folder is refused; `force` clears an
/// earlier scenario but never a folder with other things in it.
#[test]
fn non_empty_output_is_refused_and_force_clears_only_a_scenario() {
    let world = WorldDescription::builtin("tiny").expect("tiny");
    let dir = tempfile::tempdir().expect("tmp");
    let out = dir.path().join("out");
    std::fs::create_dir_all(out.join("mapping/images")).expect("mkdir");
    let stale = out.join("mapping/images/99999.png");
    std::fs::write(&stale, b"stale").expect("write");
    let mut options = SimulateOptions {
        seed: 1,
        size: Some((32, 24)),
        out: out.clone(),
        force: false,
    };
    let err = simulate(&world, &options, &NoProgress).expect_err("non-empty out");
    assert!(err.to_string().contains("not empty"), "{err}");
    assert!(stale.is_file(), "refusal touched the folder");
    std::fs::write(out.join("notes.txt"), b"mine").expect("write");
    options.force = true;
    let err = simulate(&world, &options, &NoProgress).expect_err("foreign entry");
    assert!(err.to_string().contains("notes.txt"), "{err}");
    assert!(out.join("notes.txt").is_file() && stale.is_file());
    std::fs::remove_file(out.join("notes.txt")).expect("rm");
    simulate(&world, &options, &NoProgress).expect("force clears an earlier scenario");
    assert!(!stale.exists(), "stale image survived --force");
    assert!(out.join("scenario.json").is_file());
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
            force: false,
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
            force: false,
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
