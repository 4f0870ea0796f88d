//! Issue 4, item 5: a genuine COLMAP run (`scripts/colmap_sfm.sh`, Debian's COLMAP installed
//! by `scripts/setup.sh`) on the mapping images of the `tiny` scenario: the images register,
//! and after a similarity (Umeyama) fit the COLMAP camera centres lie on the ground truth.

use std::path::Path;
use std::process::Command;

use nalgebra::{Matrix3, Point3, Vector3};

use reloc_pdr_core::trajectory::read_tum;
use reloc_pdr_eval::synthetic::scenario::{simulate, NoProgress, SimulateOptions};
use reloc_pdr_eval::synthetic::world::WorldDescription;
use reloc_pdr_maps::colmap::read_text_model;

/// Umeyama (1991) least-squares similarity `dst ≈ s R src + t`; returns (s, R, t).
fn umeyama(src: &[Point3<f64>], dst: &[Point3<f64>]) -> (f64, Matrix3<f64>, Vector3<f64>) {
    let n = src.len() as f64;
    let mean = |p: &[Point3<f64>]| p.iter().map(|q| q.coords).sum::<Vector3<f64>>() / n;
    let (ms, md) = (mean(src), mean(dst));
    let mut cov = Matrix3::zeros();
    let mut var_src = 0.0;
    for (a, b) in src.iter().zip(dst) {
        let (da, db) = (a.coords - ms, b.coords - md);
        cov += db * da.transpose();
        var_src += da.norm_squared();
    }
    cov /= n;
    var_src /= n;
    let svd = cov.svd(true, true);
    let (u, vt) = (svd.u.expect("u"), svd.v_t.expect("v"));
    let mut d = Matrix3::identity();
    if (u * vt).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = u * d * vt;
    let s = (svd.singular_values.component_mul(&d.diagonal())).sum() / var_src;
    let t = md - r * ms * s;
    (s, r, t)
}

#[test]
fn umeyama_recovers_a_known_similarity() {
    let r = nalgebra::Rotation3::from_euler_angles(0.3, -0.2, 1.1).into_inner();
    let src: Vec<Point3<f64>> = (0..10)
        .map(|i| Point3::new(i as f64, (i * i) as f64 * 0.1, (i % 3) as f64))
        .collect();
    let dst: Vec<Point3<f64>> = src
        .iter()
        .map(|p| Point3::from(r * p.coords * 2.5 + Vector3::new(1.0, -2.0, 3.0)))
        .collect();
    let (s, rr, t) = umeyama(&src, &dst);
    assert!((s - 2.5).abs() < 1e-9 && (rr - r).norm() < 1e-9);
    assert!((t - Vector3::new(1.0, -2.0, 3.0)).norm() < 1e-9);
}

#[test]
fn colmap_sfm_registers_tiny_and_matches_ground_truth() {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/colmap_sfm.sh");
    let have_colmap = Command::new("colmap").arg("-h").output().is_ok();
    assert!(
        have_colmap,
        "colmap is not installed: run scripts/setup.sh (installs Debian's colmap)"
    );
    let dir = tempfile::tempdir().expect("tmp");
    let root = dir.path().join("tiny");
    let world = WorldDescription::builtin("tiny").expect("tiny");
    simulate(
        &world,
        &SimulateOptions {
            seed: 3,
            size: None,
            out: root.clone(),
        },
        &NoProgress,
    )
    .expect("simulate tiny");
    let out = dir.path().join("sfm");
    let status = Command::new("bash")
        .arg(&script)
        .arg(root.join("mapping/images"))
        .arg(&out)
        .status()
        .expect("run colmap_sfm.sh");
    assert!(status.success(), "colmap_sfm.sh failed");
    let model = read_text_model(&out.join("model")).expect("COLMAP text model");
    let gt = read_tum(&root.join("mapping/groundtruth.tum")).expect("gt");
    let (mut src, mut dst) = (Vec::new(), Vec::new());
    for im in model.images.values() {
        let idx: usize = im
            .name
            .trim_end_matches(".png")
            .parse()
            .expect("image name");
        src.push(im.center());
        dst.push(Point3::from(gt[idx].position));
    }
    let registered = src.len();
    println!(
        "COLMAP registered {registered} of {} tiny mapping images, {} points",
        gt.len(),
        model.points3d.len()
    );
    assert!(
        registered as f64 >= 0.9 * gt.len() as f64,
        "only {registered} of {} registered",
        gt.len()
    );
    let (s, r, t) = umeyama(&src, &dst);
    let errors: Vec<f64> = src
        .iter()
        .zip(&dst)
        .map(|(a, b)| (r * a.coords * s + t - b.coords).norm())
        .collect();
    let rmse = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    let max = errors.iter().cloned().fold(0.0, f64::max);
    println!("camera centres after a Sim(3) fit: RMSE {rmse:.3} m, max {max:.3} m (scale {s:.4})");
    assert!(
        rmse < 0.15,
        "camera-centre RMSE {rmse} m after the similarity fit"
    );
}
