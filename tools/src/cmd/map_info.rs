//! `reloc-pdr map-info`: what a map holds.

use std::path::PathBuf;

use reloc_pdr_maps::store::{Map, StoreKind};

/// Arguments of `reloc-pdr map-info`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The map file.
    #[arg(
        value_name = "MAP",
        required_unless_present = "map_flag",
        conflicts_with = "map_flag"
    )]
    map: Option<PathBuf>,
    /// The map file, given as the other subcommands take it (`--map MAP`).
    #[arg(long = "map", value_name = "MAP")]
    map_flag: Option<PathBuf>,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

/// Runs the command.
pub fn execute(args: Args) -> anyhow::Result<()> {
    let Some(path) = args.map.or(args.map_flag) else {
        anyhow::bail!("give the map file: `map-info MAP` or `map-info --map MAP`");
    };
    let map = Map::open(&path)?;
    let s = map.stats()?;
    let m = map.meta();
    let kind = match m.kind {
        StoreKind::Map => "map".to_owned(),
        StoreKind::Shard { index, count } => format!("shard {index}/{count}"),
    };
    let scale = m.scale_known.then_some(m.world_from_colmap.scale);
    let json = serde_json::json!({
        "kind": kind,
        "images": s.images,
        "cameras": s.cameras,
        "keypoints": s.keypoints,
        "points3d": s.points3d,
        "observations": s.observations,
        "mean_track_length": s.mean_track_length,
        "mean_reprojection_error_px": s.mean_reprojection_error_px,
        "matched_pairs": s.matched_pairs,
        "global_descriptors": s.global_descriptors,
        "tags": s.tags,
        "feature_model": {"name": m.feature_model.name, "sha256": m.feature_model.sha256},
        "descriptor_dim": m.descriptor_dim,
        "global_model": m.global_model.as_ref().map(|g| serde_json::json!({"name": g.name, "sha256": g.sha256})),
        "scale": scale,
        "gravity_error_deg": m.gravity_error_deg,
        "world_from_colmap": m.world_from_colmap.to_json(),
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&json)?);
        return Ok(());
    }
    println!("{} ({kind})", path.display());
    println!(
        "  {} images, {} cameras, {} keypoints, {} matched pairs",
        s.images, s.cameras, s.keypoints, s.matched_pairs
    );
    println!(
        "  {} 3-D points, {} observations, mean track length {:.2}, mean reprojection error {:.2} px",
        s.points3d, s.observations, s.mean_track_length, s.mean_reprojection_error_px
    );
    println!(
        "  feature model {} (sha256 {}), {}-D",
        m.feature_model.name, m.feature_model.sha256, m.descriptor_dim
    );
    match &m.global_model {
        Some(g) => println!(
            "  global model {} ({} descriptors)",
            g.name, s.global_descriptors
        ),
        None => println!("  no global descriptors"),
    }
    match scale {
        Some(v) => println!("  scale {v:.6} m per COLMAP unit, {} tags", s.tags),
        None => println!(
            "  no metric scale: the map is in its COLMAP model's frame and units (built without tags)"
        ),
    }
    if let Some(g) = m.gravity_error_deg {
        println!("  gravity error {g:.3} deg");
    }
    Ok(())
}
