//! Real photos: `build-map --exclude-images` on a COLMAP model of the 29 lund photos
//! (`$RELOC_PDR_SHARED/data/real-photos/opensfm-lund/images`, 1024x768), then `localize` the
//! three held-out photos and `eval-loc` them against the full model's poses (the reduced model
//! keeps the full model's frame, so those poses are the truth).
//!
//! Needs `RELOC_PDR_SHARED` (photos, XFeat model) and `RELOC_PDR_LUND_MODEL`: the COLMAP model
//! of all 29 photos, made once with
//! `scripts/colmap_sfm.sh $RELOC_PDR_SHARED/data/real-photos/opensfm-lund/images OUT` (its
//! `OUT/model`). COLMAP is not run here: the SfM of the 29 photos takes about 7 minutes on this
//! 2-core machine (exhaustive SIFT matching is 6 of them), and on subsets small enough for a
//! test COLMAP 3.8's mapper often finds no initial pair (`maps/tests/colmap_real.rs`). The
//! map build and the three queries take about a minute. Skipped with a message when either
//! variable is unset.
//!
//! Bounds are in the model's own units (it has no metric scale), relative to the median
//! spacing of its consecutive cameras (0.40 units, the scene is about 11 units long). Measured
//! here: median 0.16 units (0.40 spacings) and 2.2 degrees on these three photos (per photo
//! 0.03-0.36 units, 0.1-11.9 degrees; README, "Real photos (lund)"); asserted: every
//! held-out photo localized, median position error under one spacing, median rotation error
//! under 5 degrees. A wrong frame, camera or pose convention gives errors of whole units and
//! tens of degrees.
#![allow(clippy::unwrap_used)]

use std::path::{Path, PathBuf};
use std::process::Output;

use reloc_pdr_core::shared_data::shared_path;

#[path = "support/run_cli.rs"]
mod run_cli;
use reloc_pdr_maps::colmap::read_model;
use reloc_pdr_maps::store::Map;
use run_cli::reloc;

/// The held-out photos (spread over the walk around the building).
const HELD_OUT: [&str; 3] = ["05.jpg", "15.jpg", "25.jpg"];

fn ok(o: &Output) -> String {
    assert!(
        o.status.success(),
        "stdout: {}\nstderr: {}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Median distance between the centres of consecutive images (by name) of a model.
fn median_spacing(model: &Path) -> f64 {
    let m = read_model(model).unwrap();
    let mut ims: Vec<_> = m.images.values().collect();
    ims.sort_by(|a, b| a.name.cmp(&b.name));
    let mut d: Vec<f64> = ims
        .windows(2)
        .map(|w| (w[1].center() - w[0].center()).norm())
        .collect();
    d.sort_by(f64::total_cmp);
    d[d.len() / 2]
}

#[test]
fn held_out_real_photos_localize_against_colmap_poses() {
    let (Some(images), Some(xfeat), Some(model)) = (
        shared_path("data/real-photos/opensfm-lund/images"),
        shared_path("models/xfeat.onnx"),
        std::env::var_os("RELOC_PDR_LUND_MODEL").map(PathBuf::from),
    ) else {
        eprintln!(
            "skipped: set RELOC_PDR_SHARED and RELOC_PDR_LUND_MODEL (the model folder of \
             scripts/colmap_sfm.sh on the lund photos)"
        );
        return;
    };
    assert!(
        images.join("01.jpg").is_file(),
        "{} missing",
        images.display()
    );
    let dir = tempfile::tempdir().unwrap();
    let list = dir.path().join("held_out.txt");
    std::fs::write(&list, HELD_OUT.join("\n") + "\n").unwrap();
    let map = dir.path().join("map.db");
    let s = |p: &Path| p.to_str().unwrap().to_owned();

    let out = ok(&reloc(&[
        "build-map",
        "--colmap",
        &s(&model),
        "--images",
        &s(&images),
        "--exclude-images",
        &s(&list),
        "--feature-model",
        &s(&xfeat),
        "--out",
        &s(&map),
    ]));
    eprintln!("{out}");
    assert!(out.contains("(3 excluded)"), "{out}");
    assert!(out.contains("inlier ratio"), "{out}");
    assert!(out.contains("no metric scale"), "{out}");
    let full = read_model(&model).unwrap();
    let stored = Map::open(&map).unwrap();
    let names: Vec<String> = stored
        .images()
        .unwrap()
        .into_iter()
        .map(|i| i.name)
        .collect();
    assert_eq!(names.len(), full.images.len() - HELD_OUT.len());
    for h in HELD_OUT {
        assert!(!names.iter().any(|n| n == h), "{h} is in the map");
    }
    assert!(!stored.meta().scale_known);
    assert!(stored.stats().unwrap().points3d > 500);

    let poses = dir.path().join("poses.txt");
    eprintln!(
        "{}",
        ok(&reloc(&[
            "localize",
            "--map",
            &s(&map),
            "--images",
            &s(&list),
            "--image-root",
            &s(&images),
            "--feature-model",
            &s(&xfeat),
            "--out",
            &s(&poses),
        ]))
    );
    let json = dir.path().join("eval.json");
    let out = ok(&reloc(&[
        "eval-loc",
        "--results",
        &s(&poses),
        "--colmap",
        &s(&model),
        "--map",
        &s(&map),
        "--per-query",
        "--json",
        &s(&json),
    ]));
    eprintln!("{out}");
    assert!(out.contains("COLMAP model's units"), "{out}");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(r["queries"], 3, "{r}");
    assert_eq!(r["localized"], 3, "{r}");
    let spacing = median_spacing(&model);
    let pos = r["median_position_m"].as_f64().unwrap();
    let rot = r["median_rotation_deg"].as_f64().unwrap();
    eprintln!(
        "median error {pos:.4} units ({:.3} of the camera spacing {spacing:.3}), {rot:.2} deg",
        pos / spacing
    );
    assert!(
        pos < spacing,
        "median position error {pos} vs spacing {spacing}"
    );
    assert!(rot < 5.0, "median rotation error {rot} deg");
}
