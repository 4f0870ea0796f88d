//! Exports a map's local features and verified matches as a COLMAP `database.db` and its
//! posed images as a text model without points, so that `colmap point_triangulator` can
//! triangulate the same matches with the same poses (the comparison of docs/ARCHITECTURE.md,
//! "Triangulation"):
//!
//! `cargo run --release -p reloc-pdr-maps --example map_to_colmap -- MAP.db OUT_DIR`, then
//! `colmap point_triangulator --database_path OUT_DIR/database.db --image_path IMAGES
//! --input_path OUT_DIR/model --output_path OUT_DIR/triangulated`.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;

use reloc_pdr_core::{Error, Result};
use reloc_pdr_maps::colmap::database::{
    Database, DbImage, Keypoints, TwoViewConfig, TwoViewGeometry,
};
use reloc_pdr_maps::colmap::{write_text_model, Image, Point2D, Reconstruction};
use reloc_pdr_maps::store::Map;

fn run() -> Result<()> {
    let mut args = std::env::args_os().skip(1).map(PathBuf::from);
    let (Some(map_path), Some(out)) = (args.next(), args.next()) else {
        return Err(Error::Config("usage: map_to_colmap MAP.db OUT_DIR".into()));
    };
    let map = Map::open(&map_path)?;
    let model_dir = out.join("model");
    std::fs::create_dir_all(&model_dir).map_err(|e| Error::io(&model_dir, e))?;
    let db_path = out.join("database.db");
    if db_path.exists() {
        return Err(Error::invalid(&db_path, "exists already"));
    }
    let db = Database::create(&db_path)?;
    let mut model = Reconstruction::default();
    db.transaction(|db| {
        for c in map.cameras()? {
            db.add_camera(&c, true)?;
            model.cameras.insert(c.camera_id, c);
        }
        for im in map.images()? {
            let f = map.features(im.image_id)?;
            db.add_image(&DbImage {
                image_id: im.image_id,
                name: im.name.clone(),
                camera_id: im.camera_id,
                prior: None,
            })?;
            db.write_keypoints(im.image_id, &Keypoints::from_xy(&f.keypoints))?;
            let points2d = f
                .keypoints
                .iter()
                .map(|p| Point2D {
                    xy: [f64::from(p[0]), f64::from(p[1])],
                    point3d_id: None,
                })
                .collect();
            model.images.insert(
                im.image_id,
                Image {
                    image_id: im.image_id,
                    cam_from_world: im.cam_from_world,
                    camera_id: im.camera_id,
                    name: im.name,
                    points2d,
                },
            );
        }
        let mut pairs = BTreeMap::new();
        for m in map.matches()? {
            db.write_matches(m.image_id1, m.image_id2, &m.pairs)?;
            db.write_two_view_geometry(
                m.image_id1,
                m.image_id2,
                &TwoViewGeometry {
                    config: TwoViewConfig::Calibrated,
                    inliers: m.pairs.clone(),
                    f: None,
                    e: None,
                    h: None,
                    cam2_from_cam1: None,
                },
            )?;
            pairs.insert((m.image_id1, m.image_id2), m.pairs.len());
        }
        println!(
            "{}: {} images, {} pairs, {} verified matches",
            db_path.display(),
            model.images.len(),
            pairs.len(),
            pairs.values().sum::<usize>()
        );
        Ok(())
    })?;
    write_text_model(&model_dir, &model)
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("map_to_colmap: {e}");
            ExitCode::FAILURE
        }
    }
}
