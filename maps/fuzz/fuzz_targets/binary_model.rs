//! Binary model readers (`cameras.bin`, `images.bin`, `points3D.bin`, `rigs.bin`,
//! `frames.bin`) on arbitrary bytes, then the whole-model checks and statistics: errors are
//! fine, panics, overflows and huge allocations are bugs.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use reloc_pdr_maps::colmap::{self, Reconstruction};

mod split;

fuzz_target!(|data: &[u8]| {
    let [cams, ims, pts, rigs, frames] = split::split::<5>(data);
    let p = Path::new("fuzz.bin");
    let mut r = Reconstruction::default();
    let (Ok(c), Ok(i), Ok(q)) = (
        colmap::parse_cameras_bin(p, cams),
        colmap::parse_images_bin(p, ims),
        colmap::parse_points3d_bin(p, pts),
    ) else {
        return;
    };
    r.cameras = c;
    r.images = i;
    r.points3d = q;
    if let (Ok(rg), Ok(fr)) = (colmap::parse_rigs_bin(p, rigs), colmap::parse_frames_bin(p, frames)) {
        r.rigs = rg;
        r.frames = fr;
    }
    if r.apply_frames().is_ok() && r.check_consistency().is_ok() {
        let _ = r.stats();
        // What parsed must write and parse back to the same model.
        let back = colmap::parse_images_bin(p, &colmap::images_bin(&r)).expect("re-read images");
        assert_eq!(back.len(), r.images.len());
    }
});
