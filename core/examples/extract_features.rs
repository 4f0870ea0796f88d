//! Prints keypoint counts and extraction times of XFeat (or `--superpoint MODEL`) on images.
//!
//! `cargo run --release -p reloc-pdr-core --example extract_features -- [--model M] [--threads N] [--superpoint] IMG...`

use std::path::PathBuf;
use std::time::Instant;

use reloc_pdr_core::features::{Extractor, ExtractorConfig, FeatureKind, LocalFeatures};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1).peekable();
    let mut kind = FeatureKind::XFeat;
    let mut model = None;
    let mut threads = reloc_pdr_core::features::runtime::DEFAULT_INTRA_THREADS;
    let mut images = Vec::new();
    while let Some(a) = args.next() {
        match a.as_str() {
            "--superpoint" => kind = FeatureKind::SuperPoint,
            "--model" => model = args.next().map(PathBuf::from),
            "--threads" => threads = args.next().and_then(|t| t.parse().ok()).unwrap_or(threads),
            _ => images.push(PathBuf::from(a)),
        }
    }
    let cfg = ExtractorConfig {
        model,
        intra_threads: threads,
        ..ExtractorConfig::new(kind)
    };
    let mut ex = Extractor::new(&cfg)?;
    println!(
        "model {} sha256 {}",
        ex.model().path.display(),
        ex.model().sha256
    );
    for p in images {
        let t = Instant::now();
        let f = ex.extract_path(&p)?;
        println!(
            "{}: {}x{}, {} keypoints, {:.1} ms",
            p.display(),
            f.width,
            f.height,
            f.len(),
            t.elapsed().as_secs_f64() * 1e3
        );
    }
    Ok(())
}
