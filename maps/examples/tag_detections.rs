//! Counts the AprilTags the detector finds in a folder of images, with and without the
//! low-light pass (docs/ARCHITECTURE.md, "Tags at night"): images with a detection, and per
//! tag id the number of images it is found in.
//!
//! `cargo run --release -p reloc-pdr-maps --example tag_detections -- IMAGES_DIR`

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;

use reloc_pdr_core::{Error, Result};
use reloc_pdr_maps::tags::{detect_files, DetectorConfig};

fn run() -> Result<()> {
    let Some(dir) = std::env::args_os().nth(1).map(PathBuf::from) else {
        return Err(Error::Config("usage: tag_detections IMAGES_DIR".into()));
    };
    let mut paths: Vec<PathBuf> = std::fs::read_dir(&dir)
        .map_err(|e| Error::invalid(&dir, format!("cannot list the folder: {e}")))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .and_then(|x| x.to_str())
                .is_some_and(|x| matches!(x.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
        })
        .collect();
    paths.sort();
    for (label, low_light_sigma) in [
        ("plain pass only", 0.0),
        (
            "with the low-light pass",
            DetectorConfig::default().low_light_sigma,
        ),
    ] {
        let config = DetectorConfig {
            low_light_sigma,
            ..DetectorConfig::default()
        };
        let found = detect_files(&paths, &config)?;
        let mut per_tag: BTreeMap<u32, usize> = BTreeMap::new();
        for dets in &found {
            for d in dets {
                *per_tag.entry(d.id).or_default() += 1;
            }
        }
        let images = found.iter().filter(|d| !d.is_empty()).count();
        let ids: Vec<String> = per_tag.iter().map(|(id, n)| format!("{id}:{n}")).collect();
        println!(
            "{label}: {images} of {} images with a detection, {} tags (id:images) {}",
            paths.len(),
            per_tag.len(),
            ids.join(" ")
        );
    }
    Ok(())
}

fn main() -> ExitCode {
    run().map_or_else(
        |e| {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        },
        |()| ExitCode::SUCCESS,
    )
}
