//! The `netvlad` global backend's plumbing, end to end through ort, on the tiny model of
//! `tests/data/tiny_netvlad.py` (descriptor known exactly from the image's mean colour): free
//! and fixed input sizes, the model's identity, and models of another interface refused.

use std::path::Path;

use reloc_pdr_core::retrieval::{GlobalNet, GlobalNetConfig, RgbImage, NETVLAD_NAME};

#[path = "support/tiny_netvlad.rs"]
mod tiny_netvlad;
use tiny_netvlad::build_tiny_netvlad;

const D: usize = 8;

/// The descriptor the tiny model gives an image of mean colour `rgb`, L2-normalised.
pub fn tiny_netvlad_descriptor(rgb: [f32; 3], dim: usize) -> Vec<f32> {
    let mut v: Vec<f32> = (0..dim)
        .map(|k| {
            let dot: f32 = (0..3)
                .map(|ch| rgb[ch] * if k % 3 == ch { 1.0 } else { 0.1 })
                .sum();
            dot + 0.01 * (k + 1) as f32
        })
        .collect();
    let n = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    v.iter_mut().for_each(|x| *x /= n);
    v
}

/// A `w` x `h` PNG of one colour, written to `dir`.
fn flat_png(dir: &Path, name: &str, w: u32, h: u32, rgb: [u8; 3]) -> std::path::PathBuf {
    let p = dir.join(name);
    image::RgbImage::from_pixel(w, h, image::Rgb(rgb))
        .save(&p)
        .expect("save");
    p
}

fn rgb01(rgb: [u8; 3]) -> [f32; 3] {
    rgb.map(|v| f32::from(v) / 255.0)
}

fn assert_close(got: &[f32], want: &[f32]) {
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(want) {
        assert!((g - w).abs() < 1e-5, "got {got:?}, want {want:?}");
    }
}

#[test]
fn descriptors_are_the_models_output_l2_normalised() {
    let dir = tempfile::tempdir().expect("tmp");
    let Some(model) = build_tiny_netvlad(dir.path(), D, None) else {
        return;
    };
    let mut net = GlobalNet::new(&GlobalNetConfig::new(model.clone(), 1)).expect("open");
    assert_eq!(net.model().name, NETVLAD_NAME);
    assert_eq!(net.model().sha256.len(), 64);
    assert_eq!(net.model().path, model);

    for (name, w, h, rgb) in [
        ("red.png", 64, 48, [200u8, 30, 10]),
        ("blue.png", 40, 30, [10, 40, 220]),
        // Larger than resize_max: shrunk first, the mean colour is unchanged.
        ("wide.png", 1500, 20, [90, 90, 90]),
    ] {
        let p = flat_png(dir.path(), name, w, h, rgb);
        let v = net.describe_path(&p).expect("describe");
        assert_close(&v, &tiny_netvlad_descriptor(rgb01(rgb), D));
    }
    // Unreadable images name the file.
    let bad = dir.path().join("broken.png");
    std::fs::write(&bad, b"not a png").expect("write");
    let msg = net.describe_path(&bad).unwrap_err().to_string();
    assert!(msg.contains("broken.png"), "{msg}");
}

#[test]
fn a_fixed_input_size_is_honoured() {
    let dir = tempfile::tempdir().expect("tmp");
    let Some(model) = build_tiny_netvlad(dir.path(), D, Some((32, 48))) else {
        return;
    };
    let mut net = GlobalNet::new(&GlobalNetConfig::new(model, 1)).expect("open");
    // A 100x30 photo is resampled to the model's 48x32 (it would fail at its own size).
    let mut img = image::RgbImage::from_pixel(100, 30, image::Rgb([0, 0, 0]));
    for x in 0..50 {
        for y in 0..30 {
            img.put_pixel(x, y, image::Rgb([255, 255, 255]));
        }
    }
    let v = net.describe(&RgbImage::from_rgb8(&img)).expect("describe");
    // Half white, half black: mean 0.5 per channel (the resampling is symmetric).
    assert_close(&v, &tiny_netvlad_descriptor([0.5; 3], D));
}

#[test]
fn models_of_another_interface_are_refused() {
    let dir = tempfile::tempdir().expect("tmp");
    let Some(model) = build_tiny_netvlad(dir.path(), D, None) else {
        return;
    };
    let msg = GlobalNet::new(&GlobalNetConfig {
        resize_max: 0,
        ..GlobalNetConfig::new(model, 1)
    })
    .unwrap_err()
    .to_string();
    assert!(msg.contains("resize_max"), "{msg}");

    // The XFeat model takes a grey image: not a NetVLAD-style model.
    let xfeat = reloc_pdr_core::features::runtime::repo_root().join(".deps/models/xfeat.onnx");
    if xfeat.is_file() {
        let msg = GlobalNet::new(&GlobalNetConfig::new(xfeat, 1))
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("xfeat.onnx") && msg.contains("[1, 3, H, W]"),
            "{msg}"
        );
    }
    let junk = dir.path().join("junk.onnx");
    std::fs::write(&junk, b"junk").expect("write");
    let msg = GlobalNet::new(&GlobalNetConfig::new(junk, 1))
        .unwrap_err()
        .to_string();
    assert!(msg.contains("junk.onnx"), "{msg}");
}
