//! COLMAP model import/export: round trips (text and binary, every camera model, poses-only,
//! rigs and frames) and bad input (missing files, truncated binaries, malformed text rows,
//! duplicate names, dangling references). Synthetic models with known content.

use std::path::Path;

use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};

use reloc_pdr_maps::colmap::{
    self, Camera, CameraModel, DataId, Frame, Image, ModelFormat, Point2D, Point3D, Reconstruction,
    Rig, RigSensor, SensorId, SensorType, TrackElement,
};

fn params(model: CameraModel) -> Vec<f64> {
    match model {
        CameraModel::SimplePinhole => vec![510.5, 320.25, 240.75],
        CameraModel::Pinhole => vec![500.0, 505.5, 321.0, 239.0],
        CameraModel::SimpleRadial => vec![700.0, 512.0, 384.0, -0.0312345],
        CameraModel::Radial => vec![650.0, 511.0, 383.0, -0.05, 0.0123],
        CameraModel::Opencv => vec![600.0, 601.0, 320.0, 240.0, -0.1, 0.02, 1e-3, -2e-3],
    }
}

/// A consistent model: one camera of each model, two images per camera looking at a cloud
/// of points; every point seen by every image it projects into (in front).
fn synthetic(with_points: bool) -> Reconstruction {
    let mut r = Reconstruction::default();
    for (k, m) in CameraModel::ALL.into_iter().enumerate() {
        let id = k as u32 + 1;
        r.cameras.insert(
            id,
            Camera::new(id, m, 640 + k as u32, 480, params(m)).expect("camera"),
        );
    }
    let mut image_id = 0u32;
    for cam in 1..=CameraModel::ALL.len() as u32 {
        for j in 0..2 {
            image_id += 1;
            let a = 0.1 * f64::from(image_id);
            r.images.insert(
                image_id,
                Image {
                    image_id,
                    cam_from_world: Isometry3::from_parts(
                        Translation3::new(0.1 * a, -0.05 * a, 4.0 + 0.01 * a),
                        UnitQuaternion::from_euler_angles(0.02 * a, -0.03 * a, 0.05 * a),
                    ),
                    camera_id: cam,
                    name: format!("seq {j}/img_{image_id:03}.jpg"),
                    points2d: vec![],
                },
            );
        }
    }
    if !with_points {
        return r;
    }
    let mut pid = 100u64;
    for gx in -2..=2 {
        for gy in -2..=2 {
            pid += 3;
            let xyz = Point3::new(
                f64::from(gx) * 0.4,
                f64::from(gy) * 0.3,
                0.2 * f64::from(gx * gy),
            );
            let mut track = Vec::new();
            for im in r.images.values_mut() {
                let cam = &r.cameras[&im.camera_id];
                let Some(xy) = cam.project(&(im.cam_from_world * xyz)) else {
                    continue;
                };
                track.push(TrackElement {
                    image_id: im.image_id,
                    point2d_idx: im.points2d.len() as u32,
                });
                im.points2d.push(Point2D {
                    xy: [xy[0] + 0.25, xy[1] - 0.125],
                    point3d_id: Some(pid),
                });
                // An unmatched keypoint too.
                im.points2d.push(Point2D {
                    xy: [xy[0] + 7.0, xy[1]],
                    point3d_id: None,
                });
            }
            r.points3d.insert(
                pid,
                Point3D {
                    point3d_id: pid,
                    xyz,
                    rgb: [(gx + 2) as u8 * 50, (gy + 2) as u8 * 50, 255],
                    error: 0.3,
                    track,
                },
            );
        }
    }
    r.check_consistency()
        .expect("synthetic model is consistent");
    r
}

/// COLMAP 3.12-style trivial rigs: one rig per camera, one frame per image.
fn with_trivial_rigs(mut r: Reconstruction) -> Reconstruction {
    for c in r.cameras.keys() {
        r.rigs.insert(
            *c,
            Rig {
                rig_id: *c,
                ref_sensor: Some(SensorId {
                    kind: SensorType::Camera,
                    id: *c,
                }),
                sensors: vec![],
            },
        );
    }
    for im in r.images.values() {
        r.frames.insert(
            im.image_id,
            Frame {
                frame_id: im.image_id,
                rig_id: im.camera_id,
                rig_from_world: im.cam_from_world,
                data_ids: vec![DataId {
                    sensor: SensorId {
                        kind: SensorType::Camera,
                        id: im.camera_id,
                    },
                    id: u64::from(im.image_id),
                }],
            },
        );
    }
    r
}

fn round_trip(r: &Reconstruction, format: ModelFormat) -> Reconstruction {
    let dir = tempfile::tempdir().expect("tmp");
    colmap::write_model(dir.path(), r, format).expect("write");
    assert_eq!(colmap::detect_format(dir.path()).expect("detect"), format);
    colmap::read_model(dir.path()).expect("read back")
}

#[test]
fn text_and_binary_round_trips_are_exact_for_every_camera_model() {
    let r = synthetic(true);
    assert!(r.points3d.len() > 10);
    for format in [ModelFormat::Text, ModelFormat::Binary] {
        let back = round_trip(&r, format);
        assert_eq!(back, r, "{format:?}");
        // And a second generation is identical too.
        assert_eq!(round_trip(&back, format), r, "{format:?}");
    }
    // Binary and text of the same model read to the same reconstruction.
    let dir = tempfile::tempdir().expect("tmp");
    colmap::write_text(&dir.path().join("t"), &r).expect("text");
    colmap::write_binary(&dir.path().join("b"), &r).expect("binary");
    assert_eq!(
        colmap::read_text_model(&dir.path().join("t")).expect("t"),
        colmap::read_binary_model(&dir.path().join("b")).expect("b")
    );
}

#[test]
fn stats_of_a_synthetic_model() {
    let r = synthetic(true);
    let s = r.stats();
    assert_eq!(s.cameras, 5);
    assert_eq!(s.images, 10);
    assert_eq!(s.points3d, r.points3d.len());
    let obs: usize = r.points3d.values().map(|p| p.track.len()).sum();
    assert_eq!(s.observations, obs);
    assert!((s.mean_track_length - obs as f64 / r.points3d.len() as f64).abs() < 1e-12);
    // Keypoints are offset by (0.25, -0.125) from the exact projection.
    let offset = (0.25f64.powi(2) + 0.125f64.powi(2)).sqrt();
    assert!(
        (s.mean_reprojection_error_px - offset).abs() < 1e-9,
        "{s:?}"
    );
    assert!((s.mean_stored_error_px - 0.3).abs() < 1e-12);
    assert_eq!(s.behind_camera, 0);
}

#[test]
fn poses_only_model_is_valid() {
    let r = synthetic(false);
    assert!(r.points3d.is_empty());
    for format in [ModelFormat::Text, ModelFormat::Binary] {
        let back = round_trip(&r, format);
        assert_eq!(back, r);
        let s = back.stats();
        assert_eq!((s.images, s.points3d, s.observations), (10, 0, 0));
        assert_eq!(s.mean_track_length, 0.0);
    }
}

#[test]
fn trivial_rigs_and_frames_load_into_the_same_images() {
    let legacy = synthetic(true);
    let rigged = with_trivial_rigs(legacy.clone());
    for format in [ModelFormat::Text, ModelFormat::Binary] {
        let back = round_trip(&rigged, format);
        assert_eq!(back.images, legacy.images, "{format:?}");
        assert_eq!(back.points3d, legacy.points3d);
        assert_eq!(back.rigs, rigged.rigs);
        assert_eq!(back.frames, rigged.frames);
    }
}

#[test]
fn frame_poses_override_image_poses_and_rig_sensors_compose() {
    // A stereo rig: camera 1 reference, camera 2 at 0.2 to the right; images 1 (cam 1) and
    // 2 (cam 2) in one frame. The stored image poses are wrong on purpose: frames win.
    let mut r = synthetic(false);
    r.images.retain(|id, _| *id <= 3);
    if let Some(im) = r.images.get_mut(&3) {
        im.camera_id = 2;
    }
    let sensor_from_rig = Isometry3::translation(-0.2, 0.0, 0.0);
    r.rigs.insert(
        7,
        Rig {
            rig_id: 7,
            ref_sensor: Some(SensorId {
                kind: SensorType::Camera,
                id: 1,
            }),
            sensors: vec![
                RigSensor {
                    sensor: SensorId {
                        kind: SensorType::Camera,
                        id: 2,
                    },
                    sensor_from_rig: Some(sensor_from_rig),
                },
                RigSensor {
                    sensor: SensorId {
                        kind: SensorType::Imu,
                        id: 1,
                    },
                    sensor_from_rig: None,
                },
            ],
        },
    );
    let rig_from_world = Isometry3::from_parts(
        Translation3::new(1.0, 2.0, 3.0),
        UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
    );
    let cam = |id| SensorId {
        kind: SensorType::Camera,
        id,
    };
    r.frames.insert(
        1,
        Frame {
            frame_id: 1,
            rig_id: 7,
            rig_from_world,
            data_ids: vec![
                DataId {
                    sensor: cam(1),
                    id: 1,
                },
                DataId {
                    sensor: cam(2),
                    id: 3,
                },
                DataId {
                    sensor: SensorId {
                        kind: SensorType::Imu,
                        id: 1,
                    },
                    id: 99,
                },
            ],
        },
    );
    r.frames.insert(
        2,
        Frame {
            frame_id: 2,
            rig_id: 7,
            rig_from_world: Isometry3::identity(),
            data_ids: vec![DataId {
                sensor: cam(1),
                id: 2,
            }],
        },
    );
    for format in [ModelFormat::Text, ModelFormat::Binary] {
        let back = round_trip(&r, format);
        let d1 = back.images[&1].cam_from_world.inverse() * rig_from_world;
        assert!(d1.translation.vector.norm() < 1e-12 && d1.rotation.angle() < 1e-12);
        let d3 = back.images[&3].cam_from_world.inverse() * (sensor_from_rig * rig_from_world);
        assert!(d3.translation.vector.norm() < 1e-12 && d3.rotation.angle() < 1e-12);
        assert_eq!(back.images[&2].cam_from_world, Isometry3::identity());
        assert_eq!(back.rigs, r.rigs);
        assert_eq!(back.frames, r.frames);
    }
    // An image in no frame is an error.
    let mut orphan = r.clone();
    if let Some(f) = orphan.frames.get_mut(&2) {
        f.data_ids.clear();
    }
    let dir = tempfile::tempdir().expect("tmp");
    colmap::write_binary(dir.path(), &orphan).expect("write");
    let e = colmap::read_model(dir.path())
        .expect_err("orphan image")
        .to_string();
    assert!(e.contains("image 2 belongs to no frame"), "{e}");
}

fn err_of(dir: &Path) -> String {
    colmap::read_model(dir).expect_err("must fail").to_string()
}

#[test]
fn missing_files_are_named() {
    let r = synthetic(true);
    let dir = tempfile::tempdir().expect("tmp");
    let e = err_of(&dir.path().join("nope"));
    assert!(e.contains("does not exist"), "{e}");
    colmap::write_binary(dir.path(), &r).expect("write");
    std::fs::remove_file(dir.path().join("points3D.bin")).expect("rm");
    let e = err_of(dir.path());
    assert!(e.contains("missing") && e.contains("points3D.bin"), "{e}");
    colmap::write_binary(dir.path(), &with_trivial_rigs(r)).expect("write");
    std::fs::remove_file(dir.path().join("frames.bin")).expect("rm");
    let e = err_of(dir.path());
    assert!(e.contains("frames.bin") && e.contains("missing"), "{e}");
}

#[test]
fn every_truncation_of_every_binary_file_is_an_error() {
    let r = with_trivial_rigs(synthetic(true));
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("x.bin");
    let files: [(&str, Vec<u8>); 5] = [
        ("cameras", colmap::cameras_bin(&r)),
        ("images", colmap::images_bin(&r)),
        ("points3D", colmap::points3d_bin(&r)),
        ("rigs", colmap::rigs_bin(&r)),
        ("frames", colmap::frames_bin(&r)),
    ];
    for (name, bytes) in &files {
        let parse = |b: &[u8]| -> Result<(), String> {
            let e = match *name {
                "cameras" => colmap::parse_cameras_bin(&path, b).err(),
                "images" => colmap::parse_images_bin(&path, b).err(),
                "points3D" => colmap::parse_points3d_bin(&path, b).err(),
                "rigs" => colmap::parse_rigs_bin(&path, b).err(),
                _ => colmap::parse_frames_bin(&path, b).err(),
            };
            e.map_or(Ok(()), |e| Err(e.to_string()))
        };
        parse(bytes).unwrap_or_else(|e| panic!("{name}: whole file fails: {e}"));
        for len in 0..bytes.len() {
            let e = parse(&bytes[..len]).expect_err("a truncated file must not parse");
            assert!(
                e.contains("x.bin") && e.contains("byte "),
                "{name} [..{len}]: {e}"
            );
        }
        // Trailing garbage too.
        let mut longer = bytes.clone();
        longer.push(0);
        let e = parse(&longer).expect_err("trailing byte");
        assert!(e.contains("trailing"), "{e}");
    }
}

#[test]
fn huge_counts_and_bad_values_in_binary_are_errors() {
    let path = Path::new("cameras.bin");
    // A count of 2^60 cameras in a 12-byte file: refused before allocating.
    let mut b = (1u64 << 60).to_le_bytes().to_vec();
    b.extend_from_slice(&[0; 4]);
    let e = colmap::parse_cameras_bin(path, &b)
        .expect_err("huge")
        .to_string();
    assert!(e.contains("byte 0") && e.contains("num_cameras"), "{e}");
    // Unknown model id 7 (FOV) at byte 12.
    let mut r = synthetic(false);
    r.cameras.retain(|id, _| *id == 1);
    let mut b = colmap::cameras_bin(&r);
    b[12..16].copy_from_slice(&7i32.to_le_bytes());
    let e = colmap::parse_cameras_bin(path, &b)
        .expect_err("model")
        .to_string();
    assert!(e.contains("byte 12") && e.contains("model_id"), "{e}");
    // A NaN focal length.
    let mut b = colmap::cameras_bin(&r);
    b[32..40].copy_from_slice(&f64::NAN.to_le_bytes());
    let e = colmap::parse_cameras_bin(path, &b)
        .expect_err("nan")
        .to_string();
    assert!(e.contains("byte 32") && e.contains("params"), "{e}");
    // A non-unit quaternion in images.bin (qw at byte 12).
    let mut b = colmap::images_bin(&synthetic(false));
    b[12..20].copy_from_slice(&3.0f64.to_le_bytes());
    let e = colmap::parse_images_bin(Path::new("images.bin"), &b)
        .expect_err("q")
        .to_string();
    assert!(e.contains("byte 12") && e.contains("unit norm"), "{e}");
}

fn write_text_with(
    r: &Reconstruction,
    file: &str,
    edit: impl Fn(&str) -> String,
) -> tempfile::TempDir {
    let dir = tempfile::tempdir().expect("tmp");
    colmap::write_text(dir.path(), r).expect("write");
    let p = dir.path().join(file);
    let text = std::fs::read_to_string(&p).expect("read");
    std::fs::write(&p, edit(&text)).expect("write edited");
    dir
}

/// Replaces the first data line (not a comment) of a file.
fn replace_first_data_line(text: &str, f: impl Fn(&str) -> String) -> String {
    let mut done = false;
    text.lines()
        .map(|l| {
            if !done && !l.starts_with('#') {
                done = true;
                f(l)
            } else {
                l.to_owned()
            }
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn malformed_text_rows_name_file_line_and_field() {
    let r = synthetic(true);
    type Edit = Box<dyn Fn(&str) -> String>;
    let cases: Vec<(&str, Edit, &str)> = vec![
        (
            "cameras.txt",
            Box::new(|l: &str| l.replacen("SIMPLE_PINHOLE", "FOV", 1)),
            "cameras.txt:4: field `MODEL`",
        ),
        (
            "cameras.txt",
            Box::new(|l: &str| format!("{l} 1.0")),
            "cameras.txt:4: field `PARAMS`",
        ),
        (
            "cameras.txt",
            Box::new(|l: &str| l.replacen("640", "-640", 1)),
            "cameras.txt:4: field `WIDTH`",
        ),
        (
            "cameras.txt",
            Box::new(|_: &str| "1 PINHOLE".to_owned()),
            "cameras.txt:4: field `camera`",
        ),
        (
            "images.txt",
            Box::new(|l: &str| l.replacen(" 1 seq", " x seq", 1)),
            "images.txt:5: field `CAMERA_ID`",
        ),
        (
            "images.txt",
            Box::new(|l: &str| {
                let mut f: Vec<&str> = l.split(' ').collect();
                f[1] = "2.0";
                f.join(" ")
            }),
            "images.txt:5: field `QW`",
        ),
        (
            "images.txt",
            Box::new(|l: &str| {
                let mut f: Vec<&str> = l.split(' ').collect();
                f[5] = "nan";
                f.join(" ")
            }),
            "images.txt:5: field `TX`",
        ),
        (
            "points3D.txt",
            Box::new(|l: &str| format!("{l} 3")),
            "points3D.txt:4: field `TRACK`",
        ),
        (
            "points3D.txt",
            Box::new(|l: &str| {
                let mut f: Vec<&str> = l.split(' ').collect();
                f[4] = "256";
                f.join(" ")
            }),
            "points3D.txt:4: field `R`",
        ),
    ];
    for (file, edit, want) in cases {
        let dir = write_text_with(&r, file, |t| replace_first_data_line(t, &edit));
        let e = err_of(dir.path());
        assert!(e.contains(want), "want `{want}`, got: {e}");
    }
    // The 2-D point line of the first image (line 6).
    let dir = write_text_with(&r, "images.txt", |t| {
        let mut lines: Vec<String> = t.lines().map(str::to_owned).collect();
        lines[5].push_str(" 1.0");
        lines.join("\n")
    });
    let e = err_of(dir.path());
    assert!(e.contains("images.txt:6: field `POINTS2D`"), "{e}");
}

#[test]
fn duplicate_names_ids_and_dangling_references_are_errors() {
    let r = synthetic(true);
    let mut dup = r.clone();
    let first_name = dup.images[&1].name.clone();
    if let Some(im) = dup.images.get_mut(&2) {
        im.name = first_name;
    }
    for format in [ModelFormat::Text, ModelFormat::Binary] {
        let dir = tempfile::tempdir().expect("tmp");
        colmap::write_model(dir.path(), &dup, format).expect("write");
        let e = err_of(dir.path());
        assert!(
            e.contains("appears twice") && e.contains("img_001.jpg"),
            "{format:?}: {e}"
        );
    }
    // Duplicate camera id in text.
    let dir = write_text_with(&r, "cameras.txt", |t| {
        let first = t
            .lines()
            .find(|l| !l.starts_with('#'))
            .unwrap_or("")
            .to_owned();
        format!("{t}{first}\n")
    });
    let e = err_of(dir.path());
    assert!(
        e.contains("cameras.txt:9: field `CAMERA_ID`: camera 1 appears twice"),
        "{e}"
    );
    // A track naming an image that is not in the model.
    let mut dangling = r.clone();
    if let Some(p) = dangling.points3d.values_mut().next() {
        p.track.push(TrackElement {
            image_id: 77,
            point2d_idx: 0,
        });
    }
    for format in [ModelFormat::Text, ModelFormat::Binary] {
        let dir = tempfile::tempdir().expect("tmp");
        colmap::write_model(dir.path(), &dangling, format).expect("write");
        let e = err_of(dir.path());
        assert!(e.contains("unknown image 77"), "{e}");
    }
    // A 2-D point naming a missing 3-D point.
    let mut missing = r.clone();
    if let Some(im) = missing.images.get_mut(&1) {
        im.points2d[1].point3d_id = Some(123_456);
    }
    let dir = tempfile::tempdir().expect("tmp");
    colmap::write_binary(dir.path(), &missing).expect("write");
    let e = err_of(dir.path());
    assert!(e.contains("unknown 3-D point 123456"), "{e}");
    // An image of an unknown camera.
    let mut nocam = r;
    nocam.cameras.remove(&5);
    let dir = tempfile::tempdir().expect("tmp");
    colmap::write_text(dir.path(), &nocam).expect("write");
    let e = err_of(dir.path());
    assert!(e.contains("unknown camera 5"), "{e}");
}

#[test]
fn a_colmap_4_model_reads() {
    // Written by pycolmap 4.2.1 (`tests/data/colmap42_fixtures.py`): text and binary, with
    // `rigs` and `frames` (trivial: one rig, one frame per image); its point has no computed
    // error (`-1`).
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/colmap42_model");
    let text = colmap::read_model(&dir.join("text")).expect("text model");
    let bin = colmap::read_model(&dir.join("bin")).expect("binary model");
    for m in [&text, &bin] {
        assert_eq!((m.rigs.len(), m.frames.len()), (1, 2));
        let names: Vec<&str> = m.images.values().map(|i| i.name.as_str()).collect();
        assert_eq!(names, ["a.png", "b.png"]);
        let centre = m.images[&2].center();
        assert!(
            (centre - Point3::new(-0.2, 0.0, 0.0)).norm() < 1e-12,
            "{centre}"
        );
        let p = &m.points3d[&1];
        assert_eq!(p.track.len(), 2);
        assert_eq!(p.rgb, [10, 20, 30]);
        assert_eq!(m.images[&1].points2d[0].point3d_id, Some(1));
        assert_eq!(m.cameras[&1].params, [500.0, 500.0, 320.0, 240.0]);
    }
    assert_eq!(text.images, bin.images);
    assert_eq!(text.points3d, bin.points3d);
}
