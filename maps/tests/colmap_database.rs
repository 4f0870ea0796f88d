//! COLMAP `database.db`: our writer and reader agree, the schema is the one COLMAP 3.8
//! creates, bad blobs are clear errors, and Debian's COLMAP 3.8 accepts what we write:
//! `point_triangulator` on our keypoints/two-view geometries and a poses-only binary model
//! (hloc's way), and `matches_importer --match_type pairs` on our keypoints/descriptors.

use std::path::{Path, PathBuf};
use std::process::Command;

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};

use reloc_pdr_maps::colmap::database::{
    pair_id, Database, DbImage, Descriptors, Keypoints, TwoViewConfig, TwoViewGeometry,
};
use reloc_pdr_maps::colmap::{self, Camera, CameraModel, Image, Reconstruction};

fn have_colmap() -> bool {
    Command::new("colmap").arg("-h").output().is_ok()
}

fn run_colmap(args: &[&str]) {
    let out = Command::new("colmap")
        .args(args)
        .env("QT_QPA_PLATFORM", "offscreen")
        .output()
        .expect("run colmap");
    assert!(
        out.status.success(),
        "colmap {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

fn skew(t: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -t.z, t.y, t.z, 0.0, -t.x, -t.y, t.x, 0.0)
}

/// A scene with known truth: 6 cameras on an arc looking at a box of points, a SIMPLE_RADIAL
/// camera with strong distortion, every point's keypoint in every image that sees it
/// (in an image-specific order), plus unmatched keypoints.
struct Scene {
    camera: Camera,
    poses: Vec<Isometry3<f64>>,
    points: Vec<Point3<f64>>,
    /// Per image: keypoints and, per keypoint, the true point index (None: clutter).
    keypoints: Vec<Vec<([f64; 2], Option<usize>)>>,
}

fn scene() -> Scene {
    let camera = Camera::new(
        1,
        CameraModel::SimpleRadial,
        640,
        480,
        vec![450.0, 321.5, 238.5, -0.12],
    )
    .expect("camera");
    let poses: Vec<Isometry3<f64>> = (0..6)
        .map(|i| {
            let yaw = -0.25 + 0.1 * i as f64;
            let world_from_cam = Isometry3::from_parts(
                Translation3::new(-1.5 + 0.6 * i as f64, 0.05 * i as f64, 0.0),
                UnitQuaternion::from_euler_angles(0.02 * i as f64, yaw, 0.0),
            );
            world_from_cam.inverse()
        })
        .collect();
    let mut points = Vec::new();
    for i in 0..9 {
        for j in 0..7 {
            for k in 0..3 {
                points.push(Point3::new(
                    -2.4 + 0.6 * i as f64 + 0.05 * k as f64,
                    -1.2 + 0.4 * j as f64,
                    5.0 + 1.0 * k as f64 + 0.1 * ((i * j) % 3) as f64,
                ));
            }
        }
    }
    let keypoints = poses
        .iter()
        .enumerate()
        .map(|(n, pose)| {
            let mut kps: Vec<([f64; 2], Option<usize>)> = points
                .iter()
                .enumerate()
                .filter_map(|(j, p)| {
                    let xy = camera.project(&(pose * p))?;
                    let inside = xy[0] > 0.0 && xy[0] < 640.0 && xy[1] > 0.0 && xy[1] < 480.0;
                    inside.then_some((xy, Some(j)))
                })
                .collect();
            // Image-specific order, and clutter.
            let shift = n * 7 % kps.len().max(1);
            kps.rotate_left(shift);
            kps.push(([5.5 + n as f64, 7.25], None));
            kps.push(([600.0, 470.0 - n as f64], None));
            kps
        })
        .collect();
    Scene {
        camera,
        poses,
        points,
        keypoints,
    }
}

fn name(i: usize) -> String {
    format!("img{i:02}.png")
}

/// Keypoint index pairs of the same true point between images a and b.
fn true_matches(s: &Scene, a: usize, b: usize) -> Vec<[u32; 2]> {
    let mut out = Vec::new();
    for (ka, (_, pa)) in s.keypoints[a].iter().enumerate() {
        let Some(pa) = pa else { continue };
        if let Some(kb) = s.keypoints[b].iter().position(|(_, pb)| pb == &Some(*pa)) {
            out.push([ka as u32, kb as u32]);
        }
    }
    out
}

/// Writes cameras, images and keypoints (image ids 1..=6) and, if asked, descriptors.
fn write_db_base(db: &Database, s: &Scene, descriptors: bool) {
    db.transaction(|db| {
        db.add_camera(&s.camera, true)?;
        for (i, kps) in s.keypoints.iter().enumerate() {
            let id = i as u32 + 1;
            db.add_image(&DbImage {
                image_id: id,
                name: name(i),
                camera_id: 1,
                prior: None,
            })?;
            let xy: Vec<[f32; 2]> = kps
                .iter()
                .map(|(xy, _)| [xy[0] as f32, xy[1] as f32])
                .collect();
            db.write_keypoints(id, &Keypoints::from_xy(&xy))?;
            if descriptors {
                // One pseudo-random 128-byte descriptor per true point (the same in every
                // image), distinct ones for clutter.
                let mut data = Vec::new();
                for (k, (_, p)) in kps.iter().enumerate() {
                    let seed = p.map_or(100_000 + 1000 * i + k, |j| j) as u64;
                    let mut x = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
                    let v: Vec<f64> = (0..128)
                        .map(|_| {
                            x ^= x << 13;
                            x ^= x >> 7;
                            x ^= x << 17;
                            (x % 1000) as f64
                        })
                        .collect();
                    // Like SIFT in COLMAP: L2 norm 512 (COLMAP's matcher assumes it).
                    let norm = v.iter().map(|a| a * a).sum::<f64>().sqrt().max(1.0);
                    data.extend(
                        v.iter()
                            .map(|a| (a / norm * 512.0).round().min(255.0) as u8),
                    );
                }
                db.write_descriptors(id, &Descriptors { cols: 128, data })?;
            }
        }
        Ok(())
    })
    .expect("write database");
}

fn relative(s: &Scene, a: usize, b: usize) -> (UnitQuaternion<f64>, Vector3<f64>) {
    let rel = s.poses[b] * s.poses[a].inverse();
    (rel.rotation, rel.translation.vector)
}

#[test]
fn pair_ids_follow_colmap() {
    assert_eq!(pair_id(1, 2), 2_147_483_647 + 2);
    assert_eq!(pair_id(2, 1), pair_id(1, 2));
    assert_eq!(
        reloc_pdr_maps::colmap::database::image_ids_of_pair(pair_id(7, 3)),
        (3, 7)
    );
}

#[test]
fn database_round_trips_with_the_swap_convention() {
    let s = scene();
    let dir = tempfile::tempdir().expect("tmp");
    let path = dir.path().join("database.db");
    let db = Database::create(&path).expect("create");
    assert!(
        Database::create(&path).is_err(),
        "create refuses an existing file"
    );
    write_db_base(&db, &s, true);
    let (q, t) = relative(&s, 0, 1);
    let e = skew(&t) * q.to_rotation_matrix().into_inner();
    let g = TwoViewGeometry {
        config: TwoViewConfig::Calibrated,
        inliers: true_matches(&s, 0, 1),
        f: Some(e * 2.0),
        e: Some(e),
        h: Some(Matrix3::new(1.0, 0.1, 3.0, 0.0, 1.2, -4.0, 0.001, 0.0, 1.0)),
        cam2_from_cam1: Some((q, t)),
    };
    db.transaction(|db| {
        // Given as (2, 1): stored swapped.
        db.write_matches(2, 1, &true_matches(&s, 1, 0))?;
        db.write_two_view_geometry(2, 1, &g.swapped())
    })
    .expect("pairs");
    drop(db);

    let db = Database::open(&path).expect("open");
    assert_eq!(db.cameras().expect("cameras")[&1], s.camera);
    let images = db.images().expect("images");
    assert_eq!(images.len(), 6);
    assert_eq!(images[&3].name, "img02.png");
    assert_eq!(images[&3].prior, None);
    let kp = db.keypoints(2).expect("kp").expect("row");
    assert_eq!(kp.len(), s.keypoints[1].len());
    assert_eq!(
        kp.xy(0),
        Some([s.keypoints[1][0].0[0] as f32, s.keypoints[1][0].0[1] as f32])
    );
    assert_eq!(
        db.descriptors(4).expect("d").expect("row").data.len(),
        128 * s.keypoints[3].len()
    );
    assert!(db.keypoints(99).expect("kp").is_none());
    let swapped: Vec<[u32; 2]> = true_matches(&s, 1, 0)
        .iter()
        .map(|m| [m[1], m[0]])
        .collect();
    assert_eq!(db.matches(1, 2).expect("m"), Some(swapped));
    assert_eq!(db.matches(2, 1).expect("m"), Some(true_matches(&s, 1, 0)));
    let all = db.all_matches().expect("all");
    assert_eq!(all.len(), 1);
    assert_eq!(all[0].0, (1, 2));
    let back = db.two_view_geometry(1, 2).expect("g").expect("row");
    assert_eq!(back.config, TwoViewConfig::Calibrated);
    assert_eq!(back.inliers, g.inliers);
    for (a, b) in [(back.f, g.f), (back.e, g.e), (back.h, g.h)] {
        let (a, b) = (a.expect("a"), b.expect("b"));
        assert!((a - b).norm() < 1e-9 * b.norm(), "{a} vs {b}");
    }
    let (bq, bt) = back.cam2_from_cam1.expect("pose");
    assert!(bq.angle_to(&q) < 1e-12 && (bt - t).norm() < 1e-12);
    // Swapped read: transposed E.
    let sw = db.two_view_geometry(2, 1).expect("g").expect("row");
    assert!((sw.e.expect("e") - e.transpose()).norm() < 1e-9);
    assert_eq!(db.count("images").expect("n"), 6);
    assert_eq!(db.count("two_view_geometries").expect("n"), 1);
    assert!(db.count("sqlite_master").is_err());
}

#[test]
fn schema_is_the_one_colmap_creates() {
    assert!(
        have_colmap(),
        "colmap is not installed (scripts/setup.sh installs it)"
    );
    let dir = tempfile::tempdir().expect("tmp");
    let ours = dir.path().join("ours.db");
    let theirs = dir.path().join("theirs.db");
    drop(Database::create(&ours).expect("create"));
    run_colmap(&[
        "database_creator",
        "--database_path",
        theirs.to_str().expect("utf8"),
    ]);
    let schema = |p: &Path| -> Vec<String> {
        let c = rusqlite::Connection::open(p).expect("open");
        let mut st = c
            .prepare("SELECT sql FROM sqlite_master WHERE sql IS NOT NULL ORDER BY name")
            .expect("prep");
        st.query_map([], |r| r.get::<_, String>(0))
            .expect("q")
            .map(|r| r.expect("row").replace("IF NOT EXISTS ", ""))
            .collect()
    };
    let (a, b) = (schema(&ours), schema(&theirs));
    assert!(!b.is_empty());
    assert_eq!(a, b);
}

#[test]
fn bad_databases_are_clear_errors() {
    let dir = tempfile::tempdir().expect("tmp");
    let e = Database::open(&dir.path().join("none.db"))
        .expect_err("missing")
        .to_string();
    assert!(e.contains("none.db") && e.contains("does not exist"), "{e}");
    let junk = dir.path().join("junk.db");
    std::fs::write(&junk, b"this is not sqlite at all, just some bytes....").expect("w");
    let e = Database::open(&junk).expect_err("junk").to_string();
    assert!(e.contains("junk.db"), "{e}");
    let empty = dir.path().join("empty.db");
    drop(rusqlite::Connection::open(&empty).expect("sqlite"));
    let e = Database::open(&empty).expect_err("no tables").to_string();
    assert!(e.contains("no table `cameras`"), "{e}");
    // A keypoints row whose blob does not fit rows x cols.
    let path = dir.path().join("bad.db");
    let s = scene();
    let db = Database::create(&path).expect("create");
    write_db_base(&db, &s, false);
    drop(db);
    let c = rusqlite::Connection::open(&path).expect("open");
    c.execute(
        "UPDATE keypoints SET rows = rows + 1 WHERE image_id = 3",
        [],
    )
    .expect("upd");
    c.execute("UPDATE cameras SET model = 11", []).expect("upd");
    c.execute(
        "INSERT INTO matches(pair_id, rows, cols, data) VALUES (?1, 1, 2, x'0100')",
        [pair_id(1, 2) as i64],
    )
    .expect("ins");
    drop(c);
    let db = Database::open(&path).expect("open");
    let e = db.keypoints(3).expect_err("bad blob").to_string();
    assert!(
        e.contains("table `keypoints`, row 3") && e.contains("field `data`"),
        "{e}"
    );
    assert!(db.keypoints(2).is_ok());
    let e = db.cameras().expect_err("model").to_string();
    assert!(e.contains("field `model`") && e.contains("11"), "{e}");
    let e = db.matches(2, 1).expect_err("short").to_string();
    assert!(
        e.contains("table `matches`") && e.contains("2 bytes"),
        "{e}"
    );
}

/// hloc's triangulation through COLMAP 3.8: our database (keypoints + verified matches) and a
/// poses-only binary model go into `colmap point_triangulator`; the points come out where
/// they truly are, with sub-hundredth-pixel reprojection error (our SIMPLE_RADIAL projection
/// agrees with COLMAP's).
#[test]
fn colmap_point_triangulator_accepts_our_database_and_poses_only_model() {
    assert!(
        have_colmap(),
        "colmap is not installed (scripts/setup.sh installs it)"
    );
    let s = scene();
    let dir = tempfile::tempdir().expect("tmp");
    let db_path = dir.path().join("database.db");
    let db = Database::create(&db_path).expect("create");
    write_db_base(&db, &s, false);
    let n = s.poses.len();
    db.transaction(|db| {
        for a in 0..n {
            for b in a + 1..n {
                let m = true_matches(&s, a, b);
                let (q, t) = relative(&s, a, b);
                let e = skew(&t) * q.to_rotation_matrix().into_inner();
                let (f, _, cx, cy) = s.camera.pinhole();
                let k = Matrix3::new(f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0);
                let ki = k.try_inverse().expect("K");
                let (ia, ib) = (a as u32 + 1, b as u32 + 1);
                db.write_matches(ia, ib, &m)?;
                db.write_two_view_geometry(
                    ia,
                    ib,
                    &TwoViewGeometry {
                        config: TwoViewConfig::Calibrated,
                        inliers: m,
                        f: Some(ki.transpose() * e * ki),
                        e: Some(e),
                        h: None,
                        cam2_from_cam1: Some((q, t)),
                    },
                )?;
            }
        }
        Ok(())
    })
    .expect("pairs");
    drop(db);
    let mut model = Reconstruction::default();
    model.cameras.insert(1, s.camera.clone());
    for (i, pose) in s.poses.iter().enumerate() {
        let id = i as u32 + 1;
        model.images.insert(
            id,
            Image {
                image_id: id,
                cam_from_world: *pose,
                camera_id: 1,
                name: name(i),
                points2d: vec![],
            },
        );
    }
    let input = dir.path().join("input");
    let output = dir.path().join("output");
    let images = dir.path().join("images");
    for d in [&output, &images] {
        std::fs::create_dir_all(d).expect("mkdir");
    }
    colmap::write_binary(&input, &model).expect("poses-only model");
    let p = |p: &Path| p.to_str().expect("utf8").to_owned();
    run_colmap(&[
        "point_triangulator",
        "--database_path",
        &p(&db_path),
        "--image_path",
        &p(&images),
        "--input_path",
        &p(&input),
        "--output_path",
        &p(&output),
    ]);
    let out = colmap::read_model(&output).expect("read triangulated model");
    let visible = (0..s.points.len())
        .filter(|j| {
            s.keypoints
                .iter()
                .filter(|k| k.iter().any(|(_, p)| p == &Some(*j)))
                .count()
                >= 2
        })
        .count();
    let st = out.stats();
    eprintln!("point_triangulator: {st:?} ({visible} points seen twice or more)");
    assert!(
        st.points3d as f64 >= 0.95 * visible as f64,
        "{} of {visible}",
        st.points3d
    );
    assert!(st.mean_stored_error_px < 0.01, "{st:?}");
    assert!(st.mean_reprojection_error_px < 0.01, "{st:?}");
    for (i, pose) in s.poses.iter().enumerate() {
        let im = &out.images[&(i as u32 + 1)];
        let d = im.cam_from_world.inverse() * pose;
        assert!(d.translation.vector.norm() < 1e-9 && d.rotation.angle() < 1e-9);
        assert_eq!(im.points2d.len(), s.keypoints[i].len());
    }
    for pt in out.points3d.values() {
        let e = pt.track[0];
        let truth = s.keypoints[e.image_id as usize - 1][e.point2d_idx as usize]
            .1
            .expect("a clutter keypoint was triangulated");
        assert!(
            (pt.xyz - s.points[truth]).norm() < 1e-3,
            "point {}: {} vs {}",
            pt.point3d_id,
            pt.xyz,
            s.points[truth]
        );
    }
}

/// `colmap matches_importer --match_type pairs` matches our descriptors and verifies them; the
/// resulting two-view geometries read back with the true correspondences as inliers.
#[test]
fn colmap_matches_importer_accepts_our_keypoints_and_descriptors() {
    assert!(
        have_colmap(),
        "colmap is not installed (scripts/setup.sh installs it)"
    );
    let s = scene();
    let dir = tempfile::tempdir().expect("tmp");
    let db_path = dir.path().join("database.db");
    let db = Database::create(&db_path).expect("create");
    write_db_base(&db, &s, true);
    drop(db);
    let pairs = dir.path().join("pairs.txt");
    std::fs::write(
        &pairs,
        format!("{} {}\n{} {}\n", name(0), name(1), name(3), name(2)),
    )
    .expect("w");
    let p = |p: &Path| p.to_str().expect("utf8").to_owned();
    run_colmap(&[
        "matches_importer",
        "--database_path",
        &p(&db_path),
        "--match_list_path",
        &p(&pairs),
        "--match_type",
        "pairs",
        "--SiftMatching.use_gpu",
        "0",
        "--SiftMatching.num_threads",
        "1",
    ]);
    let db = Database::open(&db_path).expect("open");
    let geoms = db.all_two_view_geometries().expect("geometries");
    assert_eq!(
        geoms.iter().map(|g| g.0).collect::<Vec<_>>(),
        vec![(1, 2), (3, 4)]
    );
    for ((a, b), g) in &geoms {
        eprintln!(
            "{a}-{b}: raw {:?}, {:?} {} inliers",
            db.matches(*a, *b).expect("m").map(|m| m.len()),
            g.config,
            g.inliers.len()
        );
        let truth = true_matches(&s, *a as usize - 1, *b as usize - 1);
        assert!(
            g.inliers.len() as f64 >= 0.9 * truth.len() as f64,
            "{a}-{b}: {} of {}",
            g.inliers.len(),
            truth.len()
        );
        assert!(
            g.inliers.iter().all(|m| truth.contains(m)),
            "{a}-{b}: a false inlier"
        );
        assert!(
            matches!(
                g.config,
                TwoViewConfig::Calibrated | TwoViewConfig::Uncalibrated
            ),
            "{:?}",
            g.config
        );
        // F as read satisfies the epipolar constraint on the inliers.
        let f = g.f.expect("F");
        let kp = |id: u32| db.keypoints(id).expect("kp").expect("row");
        let (k1, k2) = (kp(*a), kp(*b));
        for m in &g.inliers {
            let (x1, x2) = (
                k1.xy(m[0] as usize).expect("x1"),
                k2.xy(m[1] as usize).expect("x2"),
            );
            let (x1, x2) = (
                Vector3::new(f64::from(x1[0]), f64::from(x1[1]), 1.0),
                Vector3::new(f64::from(x2[0]), f64::from(x2[1]), 1.0),
            );
            let l = f * x1;
            let d = x2.dot(&l).abs() / (l.x * l.x + l.y * l.y).sqrt();
            assert!(d < 4.0, "{a}-{b}: epipolar distance {d} px");
        }
        let raw = db.matches(*a, *b).expect("m").expect("raw matches");
        assert!(raw.len() >= g.inliers.len());
    }
}

/// The fuzzer's database seed (`maps/fuzz/seeds/database/tiny.db`) is a genuine COLMAP 3.8
/// database: `feature_extractor` (60 SIFT features at most) and `exhaustive_matcher` on two
/// consecutive `tiny` seed 7 mapping renders. The reader must keep reading it whole, so the
/// fuzzer starts from a file that reaches every table reader.
/// Keypoints and SIFT descriptors (128 columns) of each of `ids`.
fn sift_counts(db: &Database, ids: &[u32]) -> Vec<(usize, usize)> {
    ids.iter()
        .map(|&id| {
            let kp = db.keypoints(id).expect("keypoints").expect("present");
            let d = db.descriptors(id).expect("descriptors").expect("present");
            assert_eq!(d.cols, 128);
            (kp.len(), d.data.len() / d.cols)
        })
        .collect()
}

#[test]
fn fuzz_seed_is_a_colmap_database_read_whole() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/seeds/database/tiny.db");
    let db = Database::open_read_only(&path).expect("the seed opens");
    let cameras = db.cameras().expect("cameras");
    assert_eq!(cameras.len(), 1);
    let images = db.images().expect("images");
    let names: Vec<&str> = images.values().map(|i| i.name.as_str()).collect();
    assert_eq!(names, ["a.png", "b.png"]);
    let ids: Vec<u32> = images.keys().copied().collect();
    assert_eq!(sift_counts(&db, &ids), [(107, 107), (92, 92)]);
    let matches = db.all_matches().expect("matches");
    assert_eq!(matches.len(), 1);
    assert_eq!((matches[0].0, matches[0].1.len()), ((1, 2), 38));
    let geometries = db.all_two_view_geometries().expect("two-view geometries");
    assert_eq!(geometries.len(), 1);
    let (pair, g) = &geometries[0];
    assert_eq!((*pair, g.inliers.len()), ((1, 2), 37));
    assert_eq!(g.config, TwoViewConfig::Uncalibrated);
    assert!(g.f.is_some() && g.e.is_some());
}

#[test]
fn a_colmap_4_database_reads() {
    // Written by pycolmap 4.2.1 (`tests/data/colmap42_fixtures.py`): no pose-prior columns in
    // `images`, a descriptor `type`, rigs and frames.
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/colmap42.db");
    let db = Database::open_read_only(&path).expect("a COLMAP 4.2 database opens");
    let cameras = db.cameras().expect("cameras");
    assert_eq!(cameras[&1].model, CameraModel::SimpleRadial);
    assert_eq!((cameras[&1].width, cameras[&1].height), (640, 480));
    let images = db.images().expect("images");
    let rows: Vec<(u32, &str, u32, bool)> = images
        .values()
        .map(|i| (i.image_id, i.name.as_str(), i.camera_id, i.prior.is_some()))
        .collect();
    assert_eq!(rows, [(1, "a.png", 1, false), (2, "b.png", 1, false)]);
    assert_eq!(sift_counts(&db, &[1, 2]), [(12, 12), (9, 9)]);
    let matches = db.matches(1, 2).expect("matches").expect("present");
    assert_eq!(matches, (0..7).map(|i| [i, i]).collect::<Vec<_>>());
    let g = db
        .two_view_geometry(1, 2)
        .expect("two-view geometry")
        .expect("present");
    assert_eq!(g.config, TwoViewConfig::Calibrated);
    assert_eq!(g.inliers.len(), 5);
}

/// The COLMAP 4 fixture (a WAL database, as COLMAP 4 writes them) copied to `dir/sub`.
fn colmap4_copy(dir: &Path, sub: &str) -> PathBuf {
    let folder = dir.join(sub);
    std::fs::create_dir(&folder).expect("folder");
    let path = folder.join("database.db");
    std::fs::copy(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/colmap42.db"),
        &path,
    )
    .expect("copy");
    path
}

fn image_names(db: &Database) -> Vec<String> {
    let images = db.images().expect("images");
    images.values().map(|i| i.name.clone()).collect()
}

#[test]
fn a_wal_database_reads_with_nothing_created_beside_it() {
    // Read-only, a WAL database without a log is opened immutable. A normal open creates
    // `-shm` and `-wal` beside it, and fails where the folder cannot be written ("attempt to
    // write a readonly database", as a user without write access sees it). The folder's name
    // holds characters that a SQLite URI must encode.
    let dir = tempfile::tempdir().expect("tempdir");
    let path = colmap4_copy(dir.path(), "a b?#%c");
    let db = Database::open_read_only(&path).expect("opens");
    assert_eq!(image_names(&db), ["a.png", "b.png"]);
    let mut beside: Vec<String> = std::fs::read_dir(path.parent().expect("folder"))
        .expect("list")
        .map(|e| e.expect("entry").file_name().to_string_lossy().into_owned())
        .collect();
    beside.sort();
    assert_eq!(beside, ["database.db"]);
}

#[test]
fn a_wal_database_with_rows_still_in_its_log_reads_them() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = colmap4_copy(dir.path(), "db");
    let writer = rusqlite::Connection::open(&path).expect("writer");
    writer
        .execute_batch(
            "PRAGMA wal_autocheckpoint = 0;
             INSERT INTO images (image_id, name, camera_id) VALUES (3, 'c.png', 1);",
        )
        .expect("insert");
    let wal = path.with_file_name("database.db-wal");
    assert!(std::fs::metadata(&wal).expect("log").len() > 0);
    let db = Database::open_read_only(&path).expect("opens");
    assert_eq!(image_names(&db), ["a.png", "b.png", "c.png"]);
    drop(writer);
}
