//! A genuine COLMAP 3.8 export: `scripts/colmap_sfm.sh --pairs` (Debian's COLMAP, CPU) on a
//! subset of the real lund photos (`$RELOC_PDR_SHARED/data/real-photos/opensfm-lund/images`,
//! 1024x768). Its binary sparse model and its text export read to the same reconstruction,
//! and its `database.db` reads: the model's 2-D points are the database's keypoints, and the
//! stored fundamental matrices (row-major) fit the stored inliers.
//!
//! Skipped with a message when `RELOC_PDR_SHARED` is unset; fails when it is set and the
//! photos are missing. The full 29-photo run is the report figure (by hand, see
//! docs/ARCHITECTURE.md).

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use nalgebra::Vector3;

use reloc_pdr_maps::colmap::database::{Database, TwoViewConfig};
use reloc_pdr_maps::colmap::{self, ModelFormat};

/// Photos of the subset (consecutive views of the building).
const SUBSET: [&str; 6] = ["01.jpg", "02.jpg", "03.jpg", "04.jpg", "05.jpg", "06.jpg"];

fn lund_images() -> Option<PathBuf> {
    let Some(shared) = std::env::var_os("RELOC_PDR_SHARED") else {
        eprintln!("skipped: RELOC_PDR_SHARED is not set");
        return None;
    };
    let dir = Path::new(&shared).join("data/real-photos/opensfm-lund/images");
    for n in SUBSET {
        assert!(
            dir.join(n).is_file(),
            "RELOC_PDR_SHARED is set but {} is missing",
            dir.join(n).display()
        );
    }
    Some(dir)
}

#[test]
#[ignore = "flaky: COLMAP 3.8's mapper often finds no initial pair on this six-photo subset \
            (passed once by hand, failed in 4 test runs); needs a better-conditioned subset. \
            Run with --ignored."]
fn colmap_sfm_on_real_photos_reads_as_binary_text_and_database() {
    let Some(src) = lund_images() else { return };
    let tmp = tempfile::tempdir().expect("tmp");
    let images = tmp.path().join("images");
    std::fs::create_dir_all(&images).expect("mkdir");
    for n in SUBSET {
        std::fs::copy(src.join(n), images.join(n)).expect("copy photo");
    }
    // hloc-style pairs: every pair of the subset (15). With only each photo's next two, COLMAP
    // 3.8 finds no initial pair on this subset. (The swap convention of pairs given as
    // (id2, id1) is tested on synthetic databases in colmap_database.rs.)
    let mut pairs = String::new();
    for (i, a) in SUBSET.iter().enumerate() {
        for b in SUBSET.iter().skip(i + 1) {
            pairs.push_str(&format!("{a} {b}\n"));
        }
    }
    let pairs_path = tmp.path().join("pairs.txt");
    std::fs::write(&pairs_path, pairs).expect("pairs");
    let out = tmp.path().join("out");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/colmap_sfm.sh");
    let t0 = Instant::now();
    let run = Command::new("bash")
        .arg(&script)
        .arg("--pairs")
        .arg(&pairs_path)
        .arg(&images)
        .arg(&out)
        .env("THREADS", "2")
        .output()
        .expect("run colmap_sfm.sh");
    eprintln!(
        "colmap_sfm.sh --pairs on {} lund photos: {:.1} s\n{}",
        SUBSET.len(),
        t0.elapsed().as_secs_f64(),
        String::from_utf8_lossy(&run.stderr)
    );
    assert!(
        run.status.success(),
        "colmap_sfm.sh failed: {}",
        String::from_utf8_lossy(&run.stderr)
    );

    // The text export is of the largest model; find its binary twin.
    let text = colmap::read_model(&out.join("model")).expect("text export");
    assert_eq!(
        colmap::detect_format(&out.join("model")).expect("fmt"),
        ModelFormat::Text
    );
    let mut binary = None;
    for e in std::fs::read_dir(out.join("sparse")).expect("sparse") {
        let dir = e.expect("entry").path();
        let m = colmap::read_model(&dir).expect("binary model");
        assert_eq!(
            colmap::detect_format(&dir).expect("fmt"),
            ModelFormat::Binary
        );
        if m.images.len() == text.images.len() && m.points3d.len() == text.points3d.len() {
            binary = Some(m);
        }
    }
    let binary = binary.expect("a binary model with the text export's counts");
    let st = binary.stats();
    eprintln!("lund subset: {st:?}");
    assert!(
        st.images >= 5,
        "only {} of {} photos registered",
        st.images,
        SUBSET.len()
    );
    assert!(st.points3d > 300, "{st:?}");
    assert!(
        st.mean_track_length > 2.0 && st.mean_reprojection_error_px < 2.0,
        "{st:?}"
    );
    assert!(
        (st.mean_reprojection_error_px - st.mean_stored_error_px).abs()
            < 0.1 * st.mean_stored_error_px + 0.05,
        "our projection disagrees with COLMAP's errors: {st:?}"
    );
    // Binary and text agree (COLMAP's text has 17 significant digits, so to ~1e-12).
    assert_eq!(
        binary.cameras.keys().collect::<Vec<_>>(),
        text.cameras.keys().collect::<Vec<_>>()
    );
    for (id, c) in &binary.cameras {
        let t = &text.cameras[id];
        assert_eq!((c.model, c.width, c.height), (t.model, t.width, t.height));
        for (a, b) in c.params.iter().zip(&t.params) {
            assert!(
                (a - b).abs() <= 1e-9 * a.abs().max(1.0),
                "camera {id}: {a} vs {b}"
            );
        }
    }
    for (id, im) in &binary.images {
        let t = &text.images[id];
        assert_eq!(
            (&im.name, im.camera_id, im.points2d.len()),
            (&t.name, t.camera_id, t.points2d.len())
        );
        let d = im.cam_from_world.inverse() * t.cam_from_world;
        assert!(
            d.translation.vector.norm() < 1e-9 && d.rotation.angle() < 1e-9,
            "image {id}"
        );
        for (a, b) in im.points2d.iter().zip(&t.points2d) {
            assert_eq!(a.point3d_id, b.point3d_id);
            assert!((a.xy[0] - b.xy[0]).abs() < 1e-9 && (a.xy[1] - b.xy[1]).abs() < 1e-9);
        }
    }
    for (id, p) in &binary.points3d {
        let t = &text.points3d[id];
        assert!((p.xyz - t.xyz).norm() < 1e-9 * p.xyz.coords.norm().max(1.0));
        assert_eq!((p.rgb, &p.track), (t.rgb, &t.track));
    }

    // The database COLMAP wrote.
    let db = Database::open_read_only(&out.join("database.db")).expect("database");
    let db_images = db.images().expect("images");
    assert_eq!(db_images.len(), SUBSET.len());
    let cams = db.cameras().expect("cameras");
    assert_eq!(cams.len(), 1);
    for im in binary.images.values() {
        let row = &db_images[&im.image_id];
        assert_eq!((&row.name, row.camera_id), (&im.name, im.camera_id));
        let kp = db
            .keypoints(im.image_id)
            .expect("kp")
            .expect("keypoints row");
        assert_eq!(kp.cols, 6, "SIFT keypoints are stored with affine shape");
        assert_eq!(kp.len(), im.points2d.len());
        for (k, p) in im.points2d.iter().enumerate() {
            let xy = kp.xy(k).expect("xy");
            assert!(
                (f64::from(xy[0]) - p.xy[0]).abs() < 1e-3
                    && (f64::from(xy[1]) - p.xy[1]).abs() < 1e-3
            );
        }
        let d = db
            .descriptors(im.image_id)
            .expect("d")
            .expect("descriptors row");
        assert_eq!(d.cols, 128);
        assert_eq!(d.data.len(), 128 * kp.len());
    }
    // Only listed pairs were matched, and F fits the inliers.
    let matched: Vec<(u32, u32)> = db
        .all_matches()
        .expect("matches")
        .into_iter()
        .map(|m| m.0)
        .collect();
    assert!(!matched.is_empty() && matched.len() <= 15, "{matched:?}");
    let mut verified = 0;
    for ((a, b), g) in db.all_two_view_geometries().expect("geometries") {
        if g.inliers.is_empty() || g.config == TwoViewConfig::Undefined {
            continue;
        }
        verified += 1;
        let f = g.f.expect("F");
        let (k1, k2) = (
            db.keypoints(a).expect("k").expect("k"),
            db.keypoints(b).expect("k").expect("k"),
        );
        let mut d: Vec<f64> = g
            .inliers
            .iter()
            .map(|m| {
                let p = |k: &reloc_pdr_maps::colmap::database::Keypoints, i: u32| {
                    let xy = k.xy(i as usize).expect("xy");
                    Vector3::new(f64::from(xy[0]), f64::from(xy[1]), 1.0)
                };
                let (x1, x2) = (p(&k1, m[0]), p(&k2, m[1]));
                let l = f * x1;
                x2.dot(&l).abs() / (l.x * l.x + l.y * l.y).sqrt()
            })
            .collect();
        d.sort_by(f64::total_cmp);
        let median = d[d.len() / 2];
        eprintln!(
            "pair {a}-{b}: {:?}, {} inliers, median epipolar distance {median:.3} px",
            g.config,
            g.inliers.len()
        );
        assert!(
            median < 2.0,
            "pair {a}-{b}: median epipolar distance {median} px"
        );
    }
    assert!(verified >= 4, "{verified} verified pairs");
}
