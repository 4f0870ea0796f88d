//! Local-feature benchmarks: XFeat extraction per 640x480 image with 1 and 2 intra-op threads,
//! and brute-force matching per image pair (4096 vs 4096 and 1024 vs 1024 real descriptors).
//!
//! Needs the XFeat model: `$RELOC_PDR_SHARED/models/xfeat.onnx`, else `.deps/models/xfeat.onnx`,
//! and a photo (`$RELOC_PDR_SHARED/data/real-photos/opensfm-lund`); skips (says so) without them.
//! Run: `source scripts/env.sh; RELOC_PDR_SHARED=../shared nice -n 10 cargo bench -p reloc-pdr-core --bench features`.

use std::hint::black_box;
use std::path::PathBuf;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use ort::value::Tensor;
use reloc_pdr_core::features::decode::{decode, DenseMap};
use reloc_pdr_core::features::runtime::open_session;
use reloc_pdr_core::features::{
    match_features, Extractor, ExtractorConfig, FeatureKind, Features, GrayImage, LocalFeatures,
    MatchConfig,
};

fn inputs() -> Option<(PathBuf, PathBuf)> {
    let shared = std::env::var_os("RELOC_PDR_SHARED").map(PathBuf::from);
    let model = shared
        .as_ref()
        .map(|s| s.join("models/xfeat.onnx"))
        .filter(|p| p.exists())
        .unwrap_or_else(|| FeatureKind::XFeat.default_model_path());
    let images = shared?.join("data/real-photos/opensfm-lund/images");
    (model.exists() && images.exists()).then_some((model, images))
}

fn truncate(f: &Features, n: usize) -> Features {
    let n = n.min(f.len());
    Features {
        keypoints: f.keypoints[..n].to_vec(),
        descriptors: f.descriptors[..n * f.dim].to_vec(),
        ..f.clone()
    }
}

fn bench(c: &mut Criterion) {
    let Some((model, images)) = inputs() else {
        eprintln!("features bench: no XFeat model or lund photos (set RELOC_PDR_SHARED): skipped");
        return;
    };
    let img = GrayImage::load(&images.join("01.jpg"))
        .expect("photo loads")
        .resized(640, 480);
    let mut group = c.benchmark_group("features");
    group
        .sample_size(10)
        .measurement_time(Duration::from_secs(5))
        .warm_up_time(Duration::from_secs(1));
    for threads in [1, 2] {
        let cfg = ExtractorConfig {
            model: Some(model.clone()),
            intra_threads: threads,
            ..ExtractorConfig::new(FeatureKind::XFeat)
        };
        let mut ex = Extractor::new(&cfg).expect("model opens");
        group.bench_function(format!("xfeat_extract_640x480_threads{threads}"), |b| {
            b.iter(|| black_box(ex.extract(&img).expect("extracts")))
        });
    }
    // The decoder alone (no network) on XFeat's outputs for the same image.
    let mut session = open_session(&model, 1).expect("model opens");
    let input = Tensor::from_array(([1usize, 1, 480, 640], img.data().to_vec())).expect("tensor");
    let out = session.run(ort::inputs!["image" => input]).expect("runs");
    let grab = |name: &str| {
        let (_, d) = out[name].try_extract_tensor::<f32>().expect("f32 output");
        d.to_vec()
    };
    let (logits, desc, rel) = (
        grab("keypoint_logits"),
        grab("descriptors"),
        grab("reliability"),
    );
    let lm = DenseMap::new(65, 60, 80, &logits).expect("logits");
    let dm = DenseMap::new(64, 60, 80, &desc).expect("descriptors");
    let rm = DenseMap::new(1, 60, 80, &rel).expect("reliability");
    let preset = FeatureKind::XFeat.decoder_preset();
    group.bench_function("xfeat_decode_only_640x480", |b| {
        b.iter(|| black_box(decode(&lm, &dm, Some(&rm), &preset, 640, 480).expect("decodes")))
    });
    let mut ex = Extractor::new(&ExtractorConfig {
        model: Some(model.clone()),
        ..ExtractorConfig::new(FeatureKind::XFeat)
    })
    .expect("model opens");
    let fa = ex.extract_path(&images.join("01.jpg")).expect("extracts");
    let fb = ex.extract_path(&images.join("02.jpg")).expect("extracts");
    for n in [4096, 2048, 1024] {
        let (a, b) = (truncate(&fa, n), truncate(&fb, n));
        group.bench_function(format!("match_mutual_{}x{}", a.len(), b.len()), |bch| {
            bch.iter(|| black_box(match_features(&a, &b, &MatchConfig::XFEAT).expect("matches")))
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
