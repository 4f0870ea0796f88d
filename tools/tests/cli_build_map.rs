//! `build-map` and `map-info` from the command line.
//!
//! Bad input (fast, a hand-written three-image model): each case is a clear error naming the
//! problem, exit code 1 and no map file left behind. They load the shared XFeat model
//! (skipped with a message when `RELOC_PDR_SHARED` is unset).
//!
//! The `tiny` scenario build (scale error, camera-centre RMS, points, two shards = one shot)
//! takes 3-7 minutes on the shared 2-core machine, so it is `#[ignore]`d: run it with
//! `cargo test --release -p reloc-pdr --test cli_build_map -- --ignored --nocapture`.

use std::path::{Path, PathBuf};
use std::process::Output;

use reloc_pdr_core::shared_data::shared_path;

#[path = "support/run_cli.rs"]
mod run_cli;
use run_cli::reloc;

#[path = "support/tiny_scene.rs"]
mod tiny_scene;
use tiny_scene::tiny_scenario;

fn xfeat() -> Option<PathBuf> {
    let Some(p) = shared_path("models/xfeat.onnx") else {
        eprintln!("RELOC_PDR_SHARED is unset: skipping build-map test");
        return None;
    };
    assert!(p.is_file(), "{} missing", p.display());
    Some(p)
}

const CAMERAS: &str = "1 PINHOLE 640 480 500 500 320 240\n";

fn images_txt(names: &[&str]) -> String {
    names
        .iter()
        .enumerate()
        .map(|(i, n)| format!("{} 1 0 0 0 {} 0 0 1 {n}\n\n", i + 1, i as f64 * 0.3))
        .collect()
}

/// A model folder and an image folder with three (empty) image files.
fn fixture(dir: &Path, names: &[&str]) -> (PathBuf, PathBuf) {
    let model = dir.join("model");
    let images = dir.join("images");
    std::fs::create_dir_all(&model).expect("mkdir");
    std::fs::create_dir_all(&images).expect("mkdir");
    std::fs::write(model.join("cameras.txt"), CAMERAS).expect("write");
    std::fs::write(model.join("images.txt"), images_txt(names)).expect("write");
    std::fs::write(model.join("points3D.txt"), "").expect("write");
    for n in names {
        image::GrayImage::new(640, 480)
            .save(images.join(n))
            .expect("write");
    }
    (model, images)
}

/// Runs build-map and checks: exit 1, stderr contains `needle`, no file in `dir` besides
/// the inputs.
fn expect_failure(dir: &Path, extra: &[&str], model: &Path, images: &Path, needle: &str) {
    let Some(xfeat) = xfeat() else { return };
    let out = dir.join("map.db");
    let mut args = vec![
        "build-map",
        "--colmap",
        model.to_str().expect("utf8"),
        "--images",
        images.to_str().expect("utf8"),
        "--out",
        out.to_str().expect("utf8"),
        "--feature-model",
        xfeat.to_str().expect("utf8"),
    ];
    args.extend_from_slice(extra);
    let o = reloc(&args);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "stderr: {err}");
    assert!(err.contains(needle), "expected `{needle}` in: {err}");
    let left: Vec<String> = std::fs::read_dir(dir)
        .expect("ls")
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| {
            !["model", "images", "tags.csv", "database.db", "exclude.txt"].contains(&n.as_str())
        })
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
}

#[test]
fn missing_model_file_is_an_error() {
    let dir = tempfile::tempdir().expect("tmp");
    let (model, images) = fixture(dir.path(), &["a.png", "b.png", "c.png"]);
    std::fs::remove_file(model.join("images.txt")).expect("rm");
    expect_failure(dir.path(), &[], &model, &images, "images");
}

#[test]
fn truncated_model_file_is_an_error() {
    let dir = tempfile::tempdir().expect("tmp");
    let (model, images) = fixture(dir.path(), &["a.png", "b.png", "c.png"]);
    let text = images_txt(&["a.png", "b.png", "c.png"]);
    std::fs::write(model.join("images.txt"), &text[..text.len() / 2 - 7]).expect("write");
    expect_failure(dir.path(), &[], &model, &images, "images.txt");
}

#[test]
fn images_missing_from_the_folder_are_listed() {
    let dir = tempfile::tempdir().expect("tmp");
    let (model, images) = fixture(dir.path(), &["a.png", "b.png", "c.png"]);
    std::fs::remove_file(images.join("b.png")).expect("rm");
    expect_failure(
        dir.path(),
        &[],
        &model,
        &images,
        "missing from the image folder: b.png",
    );
}

#[test]
fn excluding_an_image_the_model_does_not_have_is_an_error() {
    let dir = tempfile::tempdir().expect("tmp");
    let (model, images) = fixture(dir.path(), &["a.png", "b.png", "c.png"]);
    let list = dir.path().join("exclude.txt");
    std::fs::write(&list, "b.png\nz.png\n").expect("write");
    expect_failure(
        dir.path(),
        &["--exclude-images", list.to_str().expect("utf8")],
        &model,
        &images,
        "image `z.png` to exclude is not in the model",
    );
}

#[test]
fn excluded_images_are_dropped_before_the_image_check() {
    let dir = tempfile::tempdir().expect("tmp");
    let (model, images) = fixture(dir.path(), &["a.png", "b.png"]);
    // b.png is missing from the folder but excluded: the build goes on and fails on a.png,
    // an empty file, instead of listing b.png as missing.
    std::fs::remove_file(images.join("b.png")).expect("rm");
    std::fs::write(images.join("a.png"), b"").expect("write");
    let list = dir.path().join("exclude.txt");
    std::fs::write(&list, "b.png\n").expect("write");
    expect_failure(
        dir.path(),
        &["--exclude-images", list.to_str().expect("utf8")],
        &model,
        &images,
        "a.png",
    );
}

#[test]
fn an_image_of_another_size_than_its_camera_is_an_error() {
    let dir = tempfile::tempdir().expect("tmp");
    let (model, images) = fixture(dir.path(), &["a.png", "b.png", "c.png"]);
    // A half-size copy of b.png (the camera is 640x480).
    image::GrayImage::new(320, 240)
        .save(images.join("b.png"))
        .expect("write");
    expect_failure(
        dir.path(),
        &[],
        &model,
        &images,
        "b.png: the image is 320x240 but its camera 1 in the model is 640x480",
    );
}

#[test]
fn an_image_named_twice_is_an_error() {
    let dir = tempfile::tempdir().expect("tmp");
    let (model, images) = fixture(dir.path(), &["a.png", "b.png", "a.png"]);
    expect_failure(dir.path(), &[], &model, &images, "a.png");
}

#[test]
fn a_database_of_other_images_is_an_error() {
    use reloc_pdr_maps::colmap::database::{Database, DbImage};
    use reloc_pdr_maps::colmap::{Camera, CameraModel};
    let dir = tempfile::tempdir().expect("tmp");
    let (model, images) = fixture(dir.path(), &["a.png", "b.png", "c.png"]);
    let db_path = dir.path().join("database.db");
    {
        let db = Database::create(&db_path).expect("create database");
        let camera = Camera {
            camera_id: 1,
            model: CameraModel::Pinhole,
            width: 640,
            height: 480,
            params: vec![500.0, 500.0, 320.0, 240.0],
        };
        db.add_camera(&camera, false).expect("camera");
        for (id, name) in [(1, "a.png"), (2, "b.png"), (3, "other.png")] {
            db.add_image(&DbImage {
                image_id: id,
                name: name.into(),
                camera_id: 1,
                prior: None,
            })
            .expect("image");
        }
    }
    let db = db_path.to_str().expect("utf8").to_owned();
    expect_failure(
        dir.path(),
        &["--database", &db],
        &model,
        &images,
        "image `c.png` of the model is not in the database",
    );
}

#[test]
fn a_tag_file_with_bad_rows_is_an_error() {
    let dir = tempfile::tempdir().expect("tmp");
    let (model, images) = fixture(dir.path(), &["a.png", "b.png", "c.png"]);
    let tags = dir.path().join("tags.csv");
    std::fs::write(
        &tags,
        "id,size,cx,cy,cz,nx,ny,nz,x0,y0,z0,x1,y1,z1,x2,y2,z2,x3,y3,z3\n0,0.16,abc,0,0,0,-1,0,0,0,0,0,0,0,0,0,0,0,0,0\n",
    )
    .expect("write");
    let t = tags.to_str().expect("utf8").to_owned();
    expect_failure(dir.path(), &["--tags", &t], &model, &images, "tags.csv:2");
}

#[test]
fn map_info_of_a_missing_map_is_an_error() {
    // The map as a positional argument or as `--map`, the way the other subcommands take it.
    for args in [
        &["/nonexistent/map.db"][..],
        &["--map", "/nonexistent/map.db"],
    ] {
        let o = reloc(&[&["map-info"], args, &["--json"]].concat());
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert!(
            err.contains("/nonexistent/map.db: no such map file"),
            "{err}"
        );
    }
    // Neither, or both.
    for args in [&[][..], &["a.db", "--map", "b.db"]] {
        let o = reloc(&[&["map-info"], args].concat());
        assert_eq!(o.status.code(), Some(2), "{args:?}: clap's usage error");
    }
}

/// Camera centres of `mapping/groundtruth.tum` (frame i = image `i + 1`).
fn groundtruth_centres(path: &Path) -> Vec<[f64; 3]> {
    std::fs::read_to_string(path)
        .expect("groundtruth")
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f64> = l
                .split_whitespace()
                .map(|x| x.parse().expect("number"))
                .collect();
            [v[1], v[2], v[3]]
        })
        .collect()
}

fn build(tiny: &Path, out: &Path, xfeat: &Path, extra: &[&str]) -> Output {
    let colmap = tiny.join("mapping/colmap");
    let images = tiny.join("mapping/images");
    let tags = tiny.join("world/tags.csv");
    let mut args = vec![
        "build-map",
        "--colmap",
        colmap.to_str().expect("utf8"),
        "--images",
        images.to_str().expect("utf8"),
        "--out",
        out.to_str().expect("utf8"),
        "--tags",
        tags.to_str().expect("utf8"),
        "--feature-model",
        xfeat.to_str().expect("utf8"),
    ];
    args.extend_from_slice(extra);
    let o = reloc(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    println!("{}", String::from_utf8_lossy(&o.stdout));
    o
}

/// The `tiny` scenario (seed 7), one shot with `--tags`, then two shards merged.
#[test]
#[ignore = "3-7 min on 2 shared cores; run with --ignored --nocapture"]
fn tiny_scenario_map_is_metric_and_shards_equal_one_shot() {
    use reloc_pdr_maps::store::Map;
    let Some(xfeat) = xfeat() else { return };
    let dir = tempfile::tempdir().expect("tmp");
    let tiny = tiny_scenario(dir.path());
    let one = dir.path().join("one.db");
    build(&tiny, &one, &xfeat, &[]);

    let scenario: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(tiny.join("scenario.json")).expect("scenario"),
    )
    .expect("json");
    let true_scale = scenario["world_from_colmap"]["scale"]
        .as_f64()
        .expect("scale");
    let map = Map::open(&one).expect("open");
    let stats = map.stats().expect("stats");
    let scale = map.meta().world_from_colmap.scale;
    let scale_error = scale / true_scale - 1.0;
    let gt = groundtruth_centres(&tiny.join("mapping/groundtruth.tum"));
    let images = map.images().expect("images");
    let mut sq = 0.0;
    for im in &images {
        let c = im.cam_from_world.inverse().translation.vector;
        let g = gt[(im.image_id - 1) as usize];
        sq += (c.x - g[0]).powi(2) + (c.y - g[1]).powi(2) + (c.z - g[2]).powi(2);
    }
    let rms = (sq / images.len() as f64).sqrt();
    println!(
        "tiny seed 7: scale error {:+.3} %, camera-centre RMS {:.4} m, {} points, track {:.2}, reprojection {:.2} px, gravity {:?} deg",
        100.0 * scale_error,
        rms,
        stats.points3d,
        stats.mean_track_length,
        stats.mean_reprojection_error_px,
        map.meta().gravity_error_deg
    );
    // 24,534 points since tracks are split, merged and completed (10,335 before).
    assert!(stats.points3d > 15000, "{} points", stats.points3d);
    // The goals: scale within 0.5 %, camera centres within 5 cm of the truth (tiny
    // seed 7: +0.006 %, 0.038 m, the export's own drift included).
    assert!(scale_error.abs() < 0.005, "scale error {scale_error}");
    assert!(rms < 0.05, "camera-centre RMS {rms} m");

    let info = reloc(&["map-info", one.to_str().expect("utf8"), "--json"]);
    assert!(info.status.success());
    let j: serde_json::Value = serde_json::from_slice(&info.stdout).expect("json");
    for key in [
        "images",
        "points3d",
        "mean_track_length",
        "mean_reprojection_error_px",
        "feature_model",
        "global_model",
        "scale",
        "world_from_colmap",
    ] {
        assert!(!j[key].is_null(), "map-info lacks {key}");
    }
    assert_eq!(
        j["world_from_colmap"]["rotation"].as_array().map(Vec::len),
        Some(3)
    );

    // Two shards, merged, equal the one-shot map.
    let s1 = dir.path().join("s1.db");
    let s2 = dir.path().join("s2.db");
    build(&tiny, &s1, &xfeat, &["--shard", "1/2"]);
    build(&tiny, &s2, &xfeat, &["--shard", "2/2"]);
    let merged = dir.path().join("merged.db");
    build(
        &tiny,
        &merged,
        &xfeat,
        &[
            "--merge",
            s1.to_str().expect("utf8"),
            s2.to_str().expect("utf8"),
        ],
    );
    let m = Map::open(&merged).expect("merged");
    assert_eq!(m.stats().expect("stats"), stats);
    assert_eq!(m.points().expect("p"), map.points().expect("p"));
    assert_eq!(m.matches().expect("m"), map.matches().expect("m"));
    assert_eq!(
        m.global_descriptors().expect("g"),
        map.global_descriptors().expect("g")
    );
    assert_eq!(m.meta().world_from_colmap, map.meta().world_from_colmap);
}

#[test]
fn global_descriptor_options_are_checked() {
    let dir = tempfile::tempdir().expect("tmp");
    let (model, images) = fixture(dir.path(), &["a.png", "b.png", "c.png"]);
    let Some(xfeat) = xfeat() else { return };
    let grey = xfeat.to_str().expect("utf8");
    for (extra, needle) in [
        (vec!["--global", "netvlad"], "needs --global-model"),
        (
            vec!["--global", "vlad", "--global-model", grey],
            "only used with --global netvlad",
        ),
        // A grey-input model is not a NetVLAD-style model.
        (
            vec!["--global", "netvlad", "--global-model", grey],
            "[1, 3, H, W]",
        ),
    ] {
        expect_failure(dir.path(), &extra, &model, &images, needle);
    }
}
