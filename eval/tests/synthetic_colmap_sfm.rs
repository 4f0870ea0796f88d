//! Issue 4, item 5: a genuine COLMAP run (`scripts/colmap_sfm.sh`, Debian's COLMAP installed
//! by `scripts/setup.sh`) on the mapping images of the `tiny` scenario: the images register,
//! and after a similarity fit (the workspace's `core::geometry::umeyama`) the COLMAP camera centres
//! lie on the ground truth. This is the alternative map source to the synthetic export.

use std::path::Path;
use std::process::Command;

use nalgebra::Vector3;

use reloc_pdr_core::geometry::umeyama;
use reloc_pdr_core::trajectory::read_tum;
use reloc_pdr_eval::synthetic::scenario::{simulate, NoProgress, SimulateOptions};
use reloc_pdr_eval::synthetic::world::WorldDescription;
use reloc_pdr_maps::colmap::read_text_model;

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
            force: false,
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
        src.push(im.center().coords);
        dst.push(gt[idx].position);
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
    let sim = umeyama(&src, &dst, 3, true).expect("similarity fit");
    let s = sim.scale;
    let errors: Vec<f64> = src
        .iter()
        .zip(&dst)
        .map(|(a, b): (&Vector3<f64>, &Vector3<f64>)| (sim.apply(a) - b).norm())
        .collect();
    let rmse = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    let max = errors.iter().cloned().fold(0.0, f64::max);
    println!("camera centres after a Sim(3) fit: RMSE {rmse:.3} m, max {max:.3} m (scale {s:.4})");
    assert!(
        rmse < 0.15,
        "camera-centre RMSE {rmse} m after the similarity fit"
    );
}
