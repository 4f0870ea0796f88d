//! Prints the summary of a COLMAP model folder (binary or text) and, if given, of its
//! `database.db`: the figures of `scripts/colmap_sfm.sh` runs.
//!
//! `cargo run --release -p reloc-pdr-maps --example colmap_stats -- MODEL_DIR [DATABASE]`

use std::path::PathBuf;
use std::process::ExitCode;

use reloc_pdr_maps::colmap::{self, database::Database};

fn run() -> reloc_pdr_core::Result<()> {
    let mut args = std::env::args_os().skip(1).map(PathBuf::from);
    let Some(dir) = args.next() else {
        return Err(reloc_pdr_core::Error::Config(
            "usage: colmap_stats MODEL_DIR [DATABASE]".into(),
        ));
    };
    let format = colmap::detect_format(&dir)?;
    let model = colmap::read_model(&dir)?;
    let s = model.stats();
    println!("model {} ({format:?})", dir.display());
    println!(
        "  cameras {}, registered images {}, 3-D points {}",
        s.cameras, s.images, s.points3d
    );
    println!(
        "  observations {}, mean track length {:.3}, mean observations per image {:.1}",
        s.observations, s.mean_track_length, s.mean_observations_per_image
    );
    println!(
        "  mean reprojection error {:.4} px (recomputed over observations), {:.4} px (mean of points' ERROR, as colmap model_analyzer)",
        s.mean_reprojection_error_px, s.mean_stored_error_px
    );
    if s.behind_camera > 0 {
        println!("  {} observations behind their camera", s.behind_camera);
    }
    if let Some(db) = args.next() {
        let db = Database::open_read_only(&db)?;
        let geoms = db.all_two_view_geometries()?;
        let verified = geoms.iter().filter(|(_, g)| !g.inliers.is_empty()).count();
        let inliers: usize = geoms.iter().map(|(_, g)| g.inliers.len()).sum();
        let raw: usize = db.all_matches()?.iter().map(|(_, m)| m.len()).sum();
        println!(
            "database {}: images {}, matched pairs {}, verified pairs {verified}, raw matches {raw}, inlier matches {inliers} (ratio {:.3})",
            db.path().display(),
            db.count("images")?,
            db.count("matches")?,
            inliers as f64 / raw.max(1) as f64
        );
    }
    Ok(())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
