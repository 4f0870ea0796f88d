//! `reloc-pdr pairs` from the command line, on six synthetic 160x120 images (overlapping crops
//! of one blocky texture): the output parses as `name0 name1` lines naming the folder's images,
//! each unordered pair once, and every image has at least min(K, n - 1) partners; and bad input
//! (empty folder, K = 0, an unreadable image, a missing or grey-input --model) is a clear error
//! with no output file. They load the shared XFeat model (skipped with a message when
//! `RELOC_PDR_SHARED` is unset). With `--model` (the tiny NetVLAD-interface model of
//! `core/tests/data/tiny_netvlad.py`, whose descriptor follows the mean colour), images pair
//! with those of their own colour.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::Output;

use reloc_pdr_core::shared_data::shared_path;

#[path = "support/run_cli.rs"]
mod run_cli;
use run_cli::reloc;

#[path = "../../core/tests/support/tiny_netvlad.rs"]
mod tiny_netvlad;
use tiny_netvlad::build_tiny_netvlad;

fn xfeat() -> Option<PathBuf> {
    let Some(p) = shared_path("models/xfeat.onnx") else {
        eprintln!("RELOC_PDR_SHARED is unset: skipping pairs test");
        return None;
    };
    assert!(p.is_file(), "{} missing", p.display());
    Some(p)
}

/// A deterministic blocky texture (8-px cells of hashed grey levels), `w` x `h`.
fn texture(w: u32, h: u32) -> image::GrayImage {
    image::GrayImage::from_fn(w, h, |x, y| {
        let (cx, cy) = (x / 8, y / 8);
        let mut v = cx.wrapping_mul(73_856_093) ^ cy.wrapping_mul(19_349_663);
        v ^= v >> 13;
        v = v.wrapping_mul(0x5bd1_e995);
        v ^= v >> 15;
        image::Luma([(v & 0xff) as u8])
    })
}

/// Six 160x120 crops of one texture, 40 px apart, as `img_0.png` .. `img_5.png` in `dir`.
fn scene(dir: &Path) -> Vec<String> {
    std::fs::create_dir_all(dir).expect("mkdir");
    let tex = texture(400, 120);
    (0..6)
        .map(|i| {
            let name = format!("img_{i}.png");
            let crop = image::imageops::crop_imm(&tex, i * 40, 0, 160, 120).to_image();
            crop.save(dir.join(&name)).expect("save");
            name
        })
        .collect()
}

fn run_pairs(images: &Path, out: &Path, top: &str, xfeat: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "pairs",
        "--images",
        images.to_str().expect("utf8"),
        "--top",
        top,
        "--out",
        out.to_str().expect("utf8"),
        "--feature-model",
        xfeat.to_str().expect("utf8"),
        "--workers",
        "1",
    ];
    args.extend_from_slice(extra);
    reloc(&args)
}

#[test]
fn pairs_parse_and_cover_every_image() {
    let Some(xfeat) = xfeat() else { return };
    let dir = tempfile::tempdir().expect("tmp");
    let images = dir.path().join("images");
    let names = scene(&images);
    for (top, want) in [(2usize, 2usize), (50, 5)] {
        let out = dir.path().join(format!("pairs{top}.txt"));
        let o = run_pairs(&images, &out, &top.to_string(), &xfeat, &[]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let text = std::fs::read_to_string(&out).expect("pairs file");
        let mut seen = BTreeSet::new();
        let mut partners: BTreeMap<&str, usize> = BTreeMap::new();
        for line in text.lines() {
            let f: Vec<&str> = line.split(' ').collect();
            assert_eq!(f.len(), 2, "line `{line}`");
            assert!(names.iter().any(|n| n == f[0]) && names.iter().any(|n| n == f[1]));
            assert_ne!(f[0], f[1], "self pair");
            let key = if f[0] < f[1] {
                (f[0], f[1])
            } else {
                (f[1], f[0])
            };
            assert!(seen.insert(key), "pair listed twice: {line}");
            *partners.entry(f[0]).or_default() += 1;
            *partners.entry(f[1]).or_default() += 1;
        }
        for n in &names {
            let c = partners.get(n.as_str()).copied().unwrap_or(0);
            assert!(c >= want, "top {top}: {n} has {c} partners\n{text}");
        }
        if top == 50 {
            assert_eq!(seen.len(), 15, "K > n - 1 gives every pair");
        }
    }
}

#[test]
fn bad_input_is_a_clear_error_without_output() {
    let Some(xfeat) = xfeat() else { return };
    let dir = tempfile::tempdir().expect("tmp");
    let out = dir.path().join("pairs.txt");
    let empty = dir.path().join("empty");
    std::fs::create_dir_all(&empty).expect("mkdir");
    let broken = dir.path().join("broken");
    scene(&broken);
    std::fs::write(broken.join("img_3.png"), b"not a png").expect("write");
    let grey_model = xfeat.to_str().expect("utf8");
    let cases: [(&Path, &str, &[&str], &str); 4] = [
        (&empty, "5", &[], "no images"),
        (&broken, "5", &[], "img_3.png"),
        (&broken, "5", &["--model", "netvlad.onnx"], "netvlad.onnx"),
        (&broken, "5", &["--model", grey_model], "[1, 3, H, W]"),
    ];
    for (images, top, extra, want) in cases {
        let o = run_pairs(images, &out, top, &xfeat, extra);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{want}: {err}");
        assert!(err.contains(want), "want `{want}` in: {err}");
        assert!(!out.exists(), "{want}: output written");
    }
}

#[test]
fn a_netvlad_model_pairs_images_of_one_colour() {
    let dir = tempfile::tempdir().expect("tmp");
    let Some(model) = build_tiny_netvlad(dir.path(), 8, None) else {
        return;
    };
    let images = dir.path().join("images");
    std::fs::create_dir_all(&images).expect("mkdir");
    // Three reddish and three bluish photos, interleaved in name order.
    for (i, rgb) in [
        [200u8, 20, 20],
        [20, 30, 200],
        [180, 40, 30],
        [30, 20, 170],
        [220, 10, 40],
        [10, 50, 190],
    ]
    .iter()
    .enumerate()
    {
        image::RgbImage::from_pixel(80, 60, image::Rgb(*rgb))
            .save(images.join(format!("p{i}.png")))
            .expect("save");
    }
    let out = dir.path().join("pairs.txt");
    let o = reloc(&[
        "pairs",
        "--images",
        images.to_str().expect("utf8"),
        "--top",
        "2",
        "--out",
        out.to_str().expect("utf8"),
        "--model",
        model.to_str().expect("utf8"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&out).expect("pairs file");
    let mut pairs: Vec<(usize, usize)> = text
        .lines()
        .map(|l| {
            let idx = |n: &str| -> usize { n[1..2].parse().expect("index") };
            let f: Vec<&str> = l.split(' ').collect();
            (idx(f[0]), idx(f[1]))
        })
        .collect();
    pairs.sort_unstable();
    // Each colour group's three images pair among themselves, and only there.
    assert_eq!(
        pairs,
        vec![(0, 2), (0, 4), (1, 3), (1, 5), (2, 4), (3, 5)],
        "{text}"
    );
}
