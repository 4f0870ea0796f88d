//! Issue 7, figure 4: the detector wrapper (`maps::tags::detect`) on the shared real AprilTag
//! photos.
//!
//! - `apriltag-c`: the AprilTag library's own test photos, 3 images with 47 expected tag36h11
//!   detections (decimate 1, refine_edges off, the settings the expected corners were made
//!   with): every expected detection must be found, with every corner within 1 px.
//! - `dt-apriltags`: rectified photos; the rotation series shows tag 76.

use std::path::Path;

use reloc_pdr_core::shared_data::shared_path;
use reloc_pdr_maps::tags::{DetectorConfig, GreyDecoder, TagDetection, TagDetector, TagFamily};

/// One expected detection of an `apriltag-c` `.txt` file: `ID, (x1 y1), ..., (x4 y4)`.
fn read_expected(path: &Path) -> Vec<(u32, [[f64; 2]; 4])> {
    let text = std::fs::read_to_string(path).expect("expected corners");
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let (id, rest) = l.split_once(',').expect("id");
            let nums: Vec<f64> = rest
                .replace(['(', ')', ','], " ")
                .split_whitespace()
                .map(|v| v.parse().expect("number"))
                .collect();
            assert_eq!(nums.len(), 8, "{l}");
            let c = [0, 1, 2, 3].map(|k| [nums[2 * k], nums[2 * k + 1]]);
            (id.trim().parse().expect("id"), c)
        })
        .collect()
}

fn corner_error(a: &[[f64; 2]; 4], b: &[[f64; 2]; 4]) -> f64 {
    (0..4)
        .map(|k| (a[k][0] - b[k][0]).hypot(a[k][1] - b[k][1]))
        .fold(0.0, f64::max)
}

/// Runs the `apriltag-c` comparison; returns (expected, found within 1 px, worst error of
/// those found).
fn apriltag_c(decoder: GreyDecoder, require_all: bool) -> Option<(usize, usize, f64)> {
    let dir = shared_path("data/apriltag/apriltag-c")?;
    let config = DetectorConfig {
        family: TagFamily::Tag36h11,
        decimate: 1.0,
        refine_edges: false,
        decoder,
        ..DetectorConfig::default()
    };
    let mut detector = TagDetector::new(config).expect("detector");
    let mut names: Vec<_> = std::fs::read_dir(&dir)
        .expect("dir")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "jpg"))
        .collect();
    names.sort();
    assert_eq!(names.len(), 3, "3 photos in {}", dir.display());
    let (mut expected_total, mut found_total, mut extra_total) = (0usize, 0usize, 0usize);
    let mut worst = 0.0f64;
    for jpg in &names {
        let expected = read_expected(&jpg.with_extension("txt"));
        let detections: Vec<TagDetection> = detector.detect_file(jpg).expect("detect");
        let mut used = vec![false; detections.len()];
        let mut image_worst = 0.0f64;
        for (id, corners) in &expected {
            let best = detections
                .iter()
                .enumerate()
                .filter(|(i, d)| !used[*i] && d.id == *id)
                .map(|(i, d)| (i, corner_error(&d.corners, corners)))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            match best {
                Some((i, err)) if err < 1.0 => {
                    used[i] = true;
                    image_worst = image_worst.max(err);
                    found_total += 1;
                }
                _ => {
                    println!(
                        "{}: expected tag {id} at {corners:?} not found within 1 px",
                        jpg.display()
                    );
                    assert!(
                        !require_all,
                        "{}: expected tag {id} at {corners:?} not found within 1 px",
                        jpg.display()
                    );
                }
            }
        }
        let extra = used.iter().filter(|u| !**u).count();
        println!(
            "{}: {} expected, {} detected, max corner error {image_worst:.4} px",
            jpg.file_name().and_then(|n| n.to_str()).unwrap_or("?"),
            expected.len(),
            detections.len()
        );
        expected_total += expected.len();
        extra_total += extra;
        worst = worst.max(image_worst);
    }
    println!(
        "apriltag-c ({decoder:?} decoder): {found_total}/{expected_total} expected detections \
         found within 1 px, {extra_total} extra, max corner error {worst:.4} px"
    );
    assert_eq!(expected_total, 47);
    Some((expected_total, found_total, worst))
}

/// With the library's own JPEG decoder (how the expected corners were made): all 47.
#[test]
fn apriltag_c_photos_every_expected_detection_within_one_pixel() {
    if let Some((n, found, worst)) = apriltag_c(GreyDecoder::AprilTag, true) {
        assert_eq!(found, n);
        assert!(worst < 1.0);
    }
}

/// With the `image` crate's decoder (the default for map images): one grazing tag of the
/// third photo is lost to the decoding difference; every tag found is within 1 px.
#[test]
fn apriltag_c_photos_with_the_image_crate_decoder() {
    if let Some((n, found, worst)) = apriltag_c(GreyDecoder::ImageCrate, false) {
        assert!(found + 1 >= n, "{found} of {n}");
        assert!(worst < 1.0);
    }
}

#[test]
fn dt_apriltags_photos_show_their_tags() {
    let Some(dir) = shared_path("data/apriltag/dt-apriltags") else {
        return;
    };
    let mut detector = TagDetector::new(DetectorConfig::default()).expect("detector");
    let mut names: Vec<_> = std::fs::read_dir(&dir)
        .expect("dir")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "png"))
        .collect();
    names.sort();
    assert!(names.len() >= 5);
    for png in &names {
        let dets = detector.detect_file(png).expect("detect");
        let ids: Vec<u32> = dets.iter().map(|d| d.id).collect();
        let name = png.file_name().and_then(|n| n.to_str()).unwrap_or("?");
        println!("{name}: ids {ids:?}");
        assert!(!dets.is_empty(), "{name}: no tag found");
        if name.starts_with("test_image_rotation_") {
            assert_eq!(ids, vec![76], "{name}");
        }
        for d in &dets {
            // Corners are a convex quadrilateral around the centre.
            let area: f64 = (0..4)
                .map(|k| {
                    let (a, b) = (d.corners[k], d.corners[(k + 1) % 4]);
                    a[0] * b[1] - b[0] * a[1]
                })
                .sum::<f64>()
                / 2.0;
            assert!(area.abs() > 50.0, "{name}: tag {} area {area}", d.id);
        }
    }
}
