//! Retrieval pairs for mapping (paper section IV-A: "the top 50 image matching pairs for each
//! database image, inputted into the COLMAP pipeline"): one global descriptor per image of a
//! folder (VLAD over a vocabulary of those images' own local descriptors,
//! [`crate::build::global::VladBackend`], or a NetVLAD-style model,
//! [`crate::build::global::NetVladBackend`], which needs no local features), then for every
//! image its `top` most similar others by cosine similarity
//! ([`reloc_pdr_core::retrieval::GlobalIndex::all_top_k`]).
//!
//! The output is hloc's pairs format (`name0 name1` per line, names relative to the folder, as
//! COLMAP names images), each unordered pair once; `scripts/colmap_sfm.sh --pairs` matches only
//! these pairs.

use std::collections::BTreeSet;
use std::io::Write;
use std::path::{Path, PathBuf};

use rayon::prelude::*;

use reloc_pdr_core::io::write_atomic;
use reloc_pdr_core::retrieval::GlobalIndex;
use reloc_pdr_core::{Error, Result};

use crate::build::{FeatureBackend, GlobalBackend, ProgressEvent, Stage};
use crate::store::ImageFeatures;

/// File extensions read as images (case-insensitive).
pub const IMAGE_EXTENSIONS: [&str; 5] = ["jpg", "jpeg", "png", "bmp", "pgm"];

/// The images under `dir` (recursively), as `/`-separated names relative to `dir`, sorted.
///
/// # Errors
/// An unreadable folder, a non-UTF-8 name, or no image at all.
pub fn list_images(dir: &Path) -> Result<Vec<String>> {
    let mut names = Vec::new();
    collect_images(dir, dir, &mut names)?;
    if names.is_empty() {
        return Err(Error::Config(format!(
            "{}: no images ({}) in the folder",
            dir.display(),
            IMAGE_EXTENSIONS.join(", ")
        )));
    }
    names.sort();
    Ok(names)
}

fn collect_images(root: &Path, dir: &Path, out: &mut Vec<String>) -> Result<()> {
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    for entry in entries {
        let path = entry.map_err(|e| Error::io(dir, e))?.path();
        if path.is_dir() {
            collect_images(root, &path, out)?;
            continue;
        }
        let is_image = path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| IMAGE_EXTENSIONS.iter().any(|x| x.eq_ignore_ascii_case(e)));
        if !is_image {
            continue;
        }
        let rel = path.strip_prefix(root).unwrap_or(&path);
        let parts: Option<Vec<&str>> = rel.components().map(|c| c.as_os_str().to_str()).collect();
        let Some(parts) = parts else {
            return Err(Error::Config(format!(
                "{}: image name is not UTF-8",
                path.display()
            )));
        };
        let name = parts.join("/");
        if name.contains(char::is_whitespace) {
            return Err(Error::Config(format!(
                "{}: image name has white space, which the `name0 name1` pairs format cannot hold",
                path.display()
            )));
        }
        out.push(name);
    }
    Ok(())
}

/// For every row of `index`, its `top` most similar other rows; each unordered pair once, as
/// `(a, b)` with `a < b`, sorted. Every row gets at least `min(top, n - 1)` partners.
pub fn select_retrieval_pairs(index: &GlobalIndex, top: usize) -> Vec<(usize, usize)> {
    let mut pairs = BTreeSet::new();
    for (i, hits) in index.all_top_k(top).iter().enumerate() {
        for h in hits {
            pairs.insert((i.min(h.index), i.max(h.index)));
        }
    }
    pairs.into_iter().collect()
}

/// Retrieval pairs of the images `names` (relative to `dir`): local features with `features`
/// when `global` uses them (VLAD; a network needs none), global descriptors with `global`,
/// then [`select_retrieval_pairs`]. Returns the pairs as indices into `names`.
///
/// # Errors
/// `top == 0`, fewer than two images, an unreadable image (named), a failing network, too few
/// local descriptors for the vocabulary, no `features` for a backend that needs them.
pub fn retrieval_pairs(
    dir: &Path,
    names: &[String],
    top: usize,
    features: Option<&dyn FeatureBackend>,
    global: &dyn GlobalBackend,
    progress: &(dyn Fn(ProgressEvent) + Sync),
) -> Result<Vec<(usize, usize)>> {
    if top == 0 {
        return Err(Error::Config("pairs: --top must be at least 1".into()));
    }
    if names.len() < 2 {
        return Err(Error::Config(format!(
            "{}: {} image(s); pairs need at least two",
            dir.display(),
            names.len()
        )));
    }
    let feats: Vec<ImageFeatures> = if global.uses_local_features() {
        let features = features.ok_or_else(|| {
            Error::Config("pairs: the global descriptor needs local features".into())
        })?;
        progress(ProgressEvent::Start(Stage::Extract, names.len()));
        let feats = names
            .par_iter()
            .map(|n| {
                let f = features.extract(&dir.join(n))?;
                progress(ProgressEvent::Advance(Stage::Extract));
                Ok(f)
            })
            .collect::<Result<_>>()?;
        progress(ProgressEvent::Finish(Stage::Extract));
        feats
    } else {
        vec![ImageFeatures::default(); names.len()]
    };

    progress(ProgressEvent::Start(Stage::Global, names.len()));
    let images: Vec<(u32, PathBuf, &ImageFeatures)> = names
        .iter()
        .zip(&feats)
        .enumerate()
        .map(|(i, (n, f))| (i as u32, dir.join(n), f))
        .collect();
    let out = global.describe(&images, &|| progress(ProgressEvent::Advance(Stage::Global)))?;
    progress(ProgressEvent::Finish(Stage::Global));
    let vectors: Vec<Vec<f32>> = out.descriptors.into_iter().map(|(_, v)| v).collect();
    let dim = vectors.first().map_or(0, Vec::len);
    let index = GlobalIndex::new(dim, &vectors)?;
    Ok(select_retrieval_pairs(&index, top))
}

/// Writes `pairs` (indices into `names`) to `path` atomically, `name0 name1` per line.
///
/// # Errors
/// An I/O error (the file is then left untouched).
pub fn write_pairs(path: &Path, names: &[String], pairs: &[(usize, usize)]) -> Result<()> {
    let tmp_err = |e| Error::io(path, e);
    write_atomic(path, |w| {
        for &(a, b) in pairs {
            writeln!(w, "{} {}", names[a], names[b]).map_err(tmp_err)?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn partners(pairs: &[(usize, usize)], n: usize) -> Vec<usize> {
        let mut count = vec![0; n];
        for &(a, b) in pairs {
            count[a] += 1;
            count[b] += 1;
        }
        count
    }

    #[test]
    fn pairs_are_symmetric_deduplicated_and_cover_top() {
        // Images 0 and 1 are each other's best match: the pair appears once.
        let idx = GlobalIndex::new(
            2,
            &[
                vec![1.0, 0.0],
                vec![0.99, 0.1],
                vec![0.0, 1.0],
                vec![0.1, 0.99],
                vec![0.7, 0.7],
            ],
        )
        .expect("index");
        let pairs = select_retrieval_pairs(&idx, 1);
        assert_eq!(pairs, vec![(0, 1), (1, 4), (2, 3)], "{pairs:?}");
        assert!(partners(&pairs, 5).iter().all(|&c| c >= 1));
        let pairs = select_retrieval_pairs(&idx, 2);
        assert!(pairs.iter().all(|&(a, b)| a < b));
        assert!(partners(&pairs, 5).iter().all(|&c| c >= 2));
    }

    #[test]
    fn top_larger_than_the_image_count_gives_all_pairs() {
        let idx = GlobalIndex::new(1, &[vec![1.0], vec![2.0], vec![-1.0]]).expect("index");
        let pairs = select_retrieval_pairs(&idx, 50);
        assert_eq!(pairs, vec![(0, 1), (0, 2), (1, 2)]);
    }

    #[test]
    fn listing_finds_images_recursively_and_refuses_empty_folders() {
        let dir = tempfile::tempdir().expect("tmp");
        assert!(list_images(dir.path()).is_err(), "empty folder");
        std::fs::create_dir(dir.path().join("sub")).expect("mkdir");
        for n in ["b.JPG", "a.png", "sub/c.jpg", "notes.txt"] {
            std::fs::write(dir.path().join(n), b"").expect("write");
        }
        let names = list_images(dir.path()).expect("list");
        assert_eq!(names, vec!["a.png", "b.JPG", "sub/c.jpg"]);
        std::fs::write(dir.path().join("with space.png"), b"").expect("write");
        let e = list_images(dir.path()).expect_err("space");
        assert!(e.to_string().contains("white space"), "{e}");
    }

    #[test]
    fn pairs_file_is_name_pairs() {
        let dir = tempfile::tempdir().expect("tmp");
        let out = dir.path().join("pairs.txt");
        let names = vec!["a.png".to_owned(), "sub/b.png".to_owned()];
        write_pairs(&out, &names, &[(0, 1)]).expect("write");
        assert_eq!(
            std::fs::read_to_string(&out).expect("read"),
            "a.png sub/b.png\n"
        );
    }
}
