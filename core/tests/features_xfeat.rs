//! XFeat through ort on real photos (`$RELOC_PDR_SHARED/models/xfeat.onnx`).

use std::path::{Path, PathBuf};

use ort::value::Tensor;
use reloc_pdr_core::features::decode::{heatmap_from_logits, DenseMap};
use reloc_pdr_core::features::runtime::open_session;
use reloc_pdr_core::features::{Extractor, ExtractorConfig, FeatureKind, GrayImage, LocalFeatures};
use reloc_pdr_core::shared_data::shared_path;

const XFEAT_SHA256: &str = "13a62d41c61c027f98fb50f4cd9306c140c144400624d96dc06653ec5ab2f30d";

fn xfeat(model: &Path) -> Extractor {
    let cfg = ExtractorConfig {
        model: Some(model.to_path_buf()),
        ..ExtractorConfig::new(FeatureKind::XFeat)
    };
    Extractor::new(&cfg).expect("XFeat model opens")
}

fn lund(i: usize) -> PathBuf {
    shared_path("data/real-photos/opensfm-lund/images")
        .expect("shared set")
        .join(format!("{i:02}.jpg"))
}

#[test]
fn xfeat_extracts_4096_keypoints_inside_the_image() {
    let Some(model) = shared_path("models/xfeat.onnx") else {
        return;
    };
    let mut ex = xfeat(&model);
    assert_eq!(ex.model().name, "xfeat");
    assert_eq!(ex.model().sha256, XFEAT_SHA256);
    let f = ex.extract_path(&lund(1)).unwrap();
    assert_eq!((f.width, f.height, f.dim), (1024, 768, 64));
    assert_eq!(f.len(), 4096, "a textured 1024x768 photo fills the top-k");
    for (i, k) in f.keypoints.iter().enumerate() {
        assert!(
            k.x > 0.0 && k.x < 1024.0 && k.y > 0.0 && k.y < 768.0,
            "{k:?}"
        );
        // pixel centres: integer + 0.5 at full resolution (no resize for 1024x768)
        assert_eq!(k.x.fract(), 0.5);
        let n: f32 = f.descriptor(i).iter().map(|v| v * v).sum();
        assert!((n - 1.0).abs() < 1e-4);
    }
    assert!(f.keypoints.windows(2).all(|w| w[0].score >= w[1].score));
    // Deterministic.
    let g = ex.extract_path(&lund(1)).unwrap();
    assert_eq!(f, g);
}

#[test]
fn decoder_heatmap_equals_the_models_own_scores() {
    let Some(model) = shared_path("models/xfeat.onnx") else {
        return;
    };
    let img = GrayImage::load(&lund(5)).unwrap().resized(320, 256);
    let mut session = open_session(&model, 1).unwrap();
    let input = Tensor::from_array(([1usize, 1, 256, 320], img.data().to_vec())).unwrap();
    let out = session.run(ort::inputs!["image" => input]).unwrap();
    let (_, logits) = out["keypoint_logits"].try_extract_tensor::<f32>().unwrap();
    let (shape, scores) = out["scores"].try_extract_tensor::<f32>().unwrap();
    assert_eq!(shape.to_vec(), vec![1, 256, 320]);
    let heat = heatmap_from_logits(&DenseMap::new(65, 32, 40, logits).unwrap()).unwrap();
    let worst = heat
        .data
        .iter()
        .zip(scores)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(worst < 1e-5, "largest difference {worst}");
}

#[test]
fn resized_and_small_images_map_back_to_original_pixels() {
    let Some(model) = shared_path("models/xfeat.onnx") else {
        return;
    };
    let mut ex = xfeat(&model);
    // 1000x750 runs at 992x736: keypoints must still cover the whole original frame.
    let img = GrayImage::load(&lund(2)).unwrap().resized(1000, 750);
    let f = ex.extract(&img).unwrap();
    assert!(f.len() > 1000);
    let max_x = f.keypoints.iter().map(|k| k.x).fold(0.0, f32::max);
    assert!(max_x > 950.0 && max_x < 1000.0, "{max_x}");
    // An image smaller than one 32-pixel block still runs.
    let tiny = GrayImage::new(20, 12, vec![0.5; 240]).unwrap();
    let t = ex.extract(&tiny).unwrap();
    assert!(t.keypoints.iter().all(|k| k.x < 20.0 && k.y < 12.0));
}

#[test]
fn a_model_of_the_wrong_kind_is_refused() {
    let Some(model) = shared_path("models/xfeat.onnx") else {
        return;
    };
    let cfg = ExtractorConfig {
        model: Some(model.clone()),
        ..ExtractorConfig::new(FeatureKind::SuperPoint)
    };
    let msg = Extractor::new(&cfg).unwrap_err().to_string();
    assert!(
        msg.contains("not a superpoint model") && msg.contains("semi"),
        "{msg}"
    );
    // A truncated model file.
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("xfeat.onnx");
    let bytes = std::fs::read(&model).unwrap();
    std::fs::write(&bad, &bytes[..bytes.len() / 3]).unwrap();
    let cfg = ExtractorConfig {
        model: Some(bad),
        ..ExtractorConfig::new(FeatureKind::XFeat)
    };
    let msg = Extractor::new(&cfg).unwrap_err().to_string();
    assert!(
        msg.contains("xfeat.onnx") && msg.contains("cannot open model"),
        "{msg}"
    );
}
