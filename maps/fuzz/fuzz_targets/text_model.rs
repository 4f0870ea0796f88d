//! Text model readers (`cameras.txt`, `images.txt`, `points3D.txt`, `rigs.txt`, `frames.txt`)
//! on arbitrary text, then the whole-model checks and statistics.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use reloc_pdr_maps::colmap::{self, Reconstruction};

mod split;

fuzz_target!(|data: &[u8]| {
    let parts = split::split::<5>(data);
    let mut text = [""; 5];
    for (slot, part) in text.iter_mut().zip(parts) {
        match std::str::from_utf8(part) {
            Ok(t) => *slot = t,
            Err(_) => return,
        }
    }
    let [cams, ims, pts, rigs, frames] = text;
    let p = Path::new("fuzz.txt");
    let (Ok(c), Ok(i), Ok(q)) = (
        colmap::parse_cameras_txt(p, cams),
        colmap::parse_images_txt(p, ims),
        colmap::parse_points3d_txt(p, pts),
    ) else {
        return;
    };
    let mut r = Reconstruction { cameras: c, images: i, points3d: q, ..Default::default() };
    if let (Ok(rg), Ok(fr)) = (colmap::parse_rigs_txt(p, rigs), colmap::parse_frames_txt(p, frames)) {
        r.rigs = rg;
        r.frames = fr;
    }
    if r.apply_frames().is_ok() && r.check_consistency().is_ok() {
        let _ = r.stats();
    }
});
