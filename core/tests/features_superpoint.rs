//! The `superpoint` backend's plumbing, end to end through ort, on a tiny ONNX model with
//! SuperPoint's interface built by `tests/data/tiny_superpoint.py` (known logits and
//! descriptors, see there). Needs `.deps/onnx-venv` (numpy + onnx): skipped when it is missing,
//! except under CI (`CI` set), where that is a failure.

use std::path::{Path, PathBuf};

use reloc_pdr_core::features::{Extractor, ExtractorConfig, FeatureKind, GrayImage, LocalFeatures};

#[path = "support/onnx_venv.rs"]
mod onnx_venv;
use onnx_venv::build_tiny_model;

const H: usize = 48;
const W: usize = 64;
const D: usize = 256;

/// Builds the model into `dir`, or `None` (skip) when the venv is missing outside CI.
fn build_model(dir: &Path) -> Option<PathBuf> {
    let args = [H.to_string(), W.to_string(), D.to_string()];
    build_tiny_model(
        "tiny_superpoint.py",
        dir.join("tiny_superpoint.onnx"),
        &args,
    )
}

/// The model's descriptor map, as the script defines it.
fn desc_at(k: usize, i: f32, j: f32) -> f32 {
    let (a, b, c) = (
        1.0 + (k % 3) as f32,
        0.1 * (k % 5) as f32,
        0.05 * (k % 7) as f32,
    );
    a + b * i + c * j
}

/// Softmax probability of a pixel whose logit is `20 v` in a cell where every other pixel is
/// listed in `others` (logits) or 0, with the dustbin at 10.
fn prob(logit: f64, others: &[f64]) -> f32 {
    let n_zero = 64 - 1 - others.len();
    let z = logit.exp() + others.iter().map(|o| o.exp()).sum::<f64>() + n_zero as f64 + 10f64.exp();
    (logit.exp() / z) as f32
}

#[test]
fn superpoint_backend_decodes_known_logits_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let Some(model) = build_model(dir.path()) else {
        return;
    };
    let cfg = ExtractorConfig {
        model: Some(model.clone()),
        intra_threads: 1,
        ..ExtractorConfig::new(FeatureKind::SuperPoint)
    };
    let mut ex = Extractor::new(&cfg).unwrap();
    assert_eq!(ex.model().name, "superpoint");
    assert_eq!(ex.model().sha256.len(), 64);

    // Pixels (x, y, value): logit = 20 value.
    let mut px = vec![0.0f32; W * H];
    let mut set = |x: usize, y: usize, v: f32| px[y * W + x] = v;
    set(10, 9, 1.0); // cell (1,1): the strongest
    set(12, 9, 0.9); // same cell, 2 px away: suppressed by NMS radius 4
    set(40, 30, 0.8); // cell (3,5)
    set(2, 2, 1.0); // inside the 4-px border: dropped
    set(60, 20, 0.1); // logit 2 in its own cell: p ~ 3e-4 < threshold 0.005
    let img = GrayImage::new(W, H, px).unwrap();
    let f = ex.extract(&img).unwrap();

    let got: Vec<(f32, f32)> = f.keypoints.iter().map(|k| (k.x, k.y)).collect();
    // Best first: (40,30) is alone in its cell (p ~ 0.9975), (10,9) shares its cell with the
    // suppressed neighbour (p ~ 0.88).
    assert_eq!(got, vec![(40.5, 30.5), (10.5, 9.5)]);
    let p_40 = prob(f64::from(20.0f32 * 0.8), &[]);
    let p_10 = prob(20.0, &[f64::from(20.0f32 * 0.9)]);
    let s = (f.keypoints[0].score, f.keypoints[1].score);
    assert!((s.0 - p_40).abs() < 1e-6, "{} vs {p_40}", s.0);
    assert!((s.1 - p_10).abs() < 1e-6, "{} vs {p_10}", s.1);

    // Descriptors: bilinear of a linear map is exact; grid position u = x/8 - 0.5.
    assert_eq!(f.dim, D);
    for (n, k) in f.keypoints.iter().enumerate() {
        let (u, v) = (k.x / 8.0 - 0.5, k.y / 8.0 - 0.5);
        let want: Vec<f32> = (0..D).map(|c| desc_at(c, v, u)).collect();
        let norm = want.iter().map(|x| x * x).sum::<f32>().sqrt();
        for (g, w) in f.descriptor(n).iter().zip(&want) {
            assert!((g - w / norm).abs() < 1e-6, "{g} vs {}", w / norm);
        }
    }

    // A 128x96 image: its grid does not match the model's fixed `desc` output, which must be
    // a clear error naming the output and the model.
    let big = GrayImage::new(2 * W, 2 * H, vec![0.0; 4 * W * H]).unwrap();
    let msg = ex.extract(&big).unwrap_err().to_string();
    assert!(
        msg.contains("desc") && msg.contains("tiny_superpoint.onnx"),
        "{msg}"
    );
}

#[test]
fn superpoint_without_a_model_says_to_bring_one() {
    let cfg = ExtractorConfig {
        model: None,
        ..ExtractorConfig::new(FeatureKind::SuperPoint)
    };
    if cfg.model_path().exists() {
        return; // a user's own export is installed at the default path
    }
    let msg = Extractor::new(&cfg).unwrap_err().to_string();
    assert!(msg.contains("--feature-model"), "{msg}");
}
