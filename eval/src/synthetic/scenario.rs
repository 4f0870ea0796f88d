//! Generating a complete scenario from a world description: the built world, the mapping
//! capture (images, COLMAP export, ground truth), the pedestrian walk (IMU, photos at the
//! steps, ground truth, markers, true steps) and `scenario.json`.
//!
//! Output layout under the output folder (every file written atomically):
//! `world/tags.csv`, `mapping/images/NNNNN.png`, `mapping/colmap/{cameras,images,points3D}.txt`,
//! `mapping/groundtruth.tum` (camera poses, world frame), `query/imu.csv`,
//! `query/images/NNNNN.png`, `query/images.csv` (`t,file`), `query/groundtruth.tum` (phone
//! poses at the IMU rate), `query/markers.csv` (`t,x,y,id`), `query/steps.csv` (`t,length`),
//! `scenario.json`. Everything is a deterministic function of the world description, the seed
//! and the image size.

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Vector2};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::Serialize;

use reloc_pdr_core::imu::write_imu_csv;
use reloc_pdr_core::io::write_atomic;
use reloc_pdr_core::{Error, Result};

use super::build::build_world;
use super::camera::{phone_from_cam, Intrinsics};
use super::colmap_export::{colmap_camera, export_mapping, random_similarity};
use super::mapping::{MappingFrame, MappingPath};
use super::output::{
    write_images_csv, write_markers_csv, write_png, write_poses_tum, write_steps_csv, MarkerPass,
};
use super::render::{render_image, RenderSettings};
use super::tags::write_tags_csv;
use super::walk::{simulate_walk, Walk};
use super::world::WorldDescription;
use reloc_pdr_core::geometry::SimilarityJson;

/// Spacing of the markers along the straight parts of the route, metres.
pub const MARKER_SPACING_M: f64 = 10.0;
/// Markers on straights keep at least this distance from the corners, metres.
const MARKER_CORNER_CLEARANCE_M: f64 = 3.0;
/// Seed offsets of the independent random streams.
const SEED_MAPPING_NOISE: u64 = 0x51_7CC1_B727_220A;
const SEED_SIMILARITY: u64 = 0x2545_F491_4F6C_DD1D;
const SEED_IMAGE_NOISE: u64 = 0x9E37_79B9_7F4A_7C15;

/// Progress reporting of the long stages (the CLI shows bars).
pub trait Progress: Sync {
    /// A stage with `total` units starts.
    fn start(&self, stage: &str, total: usize);
    /// One unit of the current stage is done.
    fn advance(&self);
}

/// Progress reporting that does nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoProgress;

impl Progress for NoProgress {
    fn start(&self, _stage: &str, _total: usize) {}
    fn advance(&self) {}
}

/// Options of one generation run.
#[derive(Debug, Clone)]
pub struct SimulateOptions {
    /// Random seed.
    pub seed: u64,
    /// Image size override `(width, height)`.
    pub size: Option<(u32, u32)>,
    /// Output folder.
    pub out: PathBuf,
}

/// Pinhole (+k1) intrinsics as written to `scenario.json`.
#[derive(Debug, Clone, Serialize)]
pub struct IntrinsicsJson {
    /// COLMAP model name used in `cameras.txt`.
    pub model: String,
    /// The intrinsics.
    #[serde(flatten)]
    pub intrinsics: Intrinsics,
}

/// A rigid transform as JSON (rotation 3x3 row-major, translation).
#[derive(Debug, Clone, Serialize)]
pub struct RigidJson {
    /// Rotation rows.
    pub rotation: [[f64; 3]; 3],
    /// Translation, metres.
    pub translation: [f64; 3],
}

/// Contents of `scenario.json` (for tests and evaluation; build-map must not read it).
#[derive(Debug, Clone, Serialize)]
pub struct ScenarioSummary {
    /// Scenario name.
    pub name: String,
    /// Seed.
    pub seed: u64,
    /// Route polyline length, metres.
    pub route_length_m: f64,
    /// Walked (corner-rounded) path length, metres.
    pub walk_length_m: f64,
    /// Walk duration, seconds.
    pub walk_duration_s: f64,
    /// True number of steps.
    pub steps: usize,
    /// IMU rate, Hz.
    pub imu_rate_hz: f64,
    /// Query images (one per step).
    pub query_images: usize,
    /// Mapping path length, metres.
    pub mapping_length_m: f64,
    /// Mapping capture duration, seconds.
    pub mapping_duration_s: f64,
    /// Mapping images.
    pub mapping_images: usize,
    /// 3-D points in the COLMAP export.
    pub points3d: usize,
    /// AprilTags placed.
    pub tags: usize,
    /// Camera intrinsics (mapping and query).
    pub intrinsics: IntrinsicsJson,
    /// Rear camera mounting in the phone (`phone_from_cam`).
    pub phone_from_cam: RigidJson,
    /// `world = scale · rotation · colmap + translation`.
    pub world_from_colmap: SimilarityJson,
    /// Standard deviation of the COLMAP pose noise: position, metres (world units).
    pub colmap_pose_noise_m: f64,
    /// Standard deviation of the COLMAP pose noise: rotation, degrees.
    pub colmap_pose_noise_deg: f64,
}

fn rigid_json(p: &Isometry3<f64>) -> RigidJson {
    let m = p.rotation.to_rotation_matrix().into_inner();
    let t = p.translation.vector;
    RigidJson {
        rotation: [
            [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
            [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
            [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
        ],
        translation: [t.x, t.y, t.z],
    }
}

fn image_name(i: usize) -> String {
    format!("{i:05}.png")
}

/// Marker passes: every waypoint (at the walker's point on the walked path), and points every
/// [`MARKER_SPACING_M`] along each straight leg, timed when the walker's body passes them.
fn markers(world: &WorldDescription, walk: &Walk) -> Vec<MarkerPass> {
    let mut out: Vec<MarkerPass> = walk
        .waypoint_passes
        .iter()
        .map(|p| MarkerPass {
            t: p.t,
            x: p.path_xy[0],
            y: p.path_xy[1],
            id: 0,
        })
        .collect();
    let forward = world.walk.hold.forward_m;
    let wps = &world.route.waypoints;
    for (k, w) in wps.windows(2).enumerate() {
        let (a, b) = (Vector2::new(w[0].x, w[0].y), Vector2::new(w[1].x, w[1].y));
        let len = (b - a).norm();
        let dir = (b - a) / len;
        let (Some(t0), Some(t1)) = (
            walk.waypoint_passes
                .iter()
                .find(|p| p.index == k)
                .map(|p| p.t),
            walk.waypoint_passes
                .iter()
                .find(|p| p.index == k + 1)
                .map(|p| p.t),
        ) else {
            continue;
        };
        let along = |p: &Isometry3<f64>| {
            let xy = Vector2::new(p.translation.vector.x, p.translation.vector.y);
            (xy - a).dot(&dir) - forward
        };
        let window: Vec<_> = walk
            .poses
            .iter()
            .filter(|p| p.t >= t0 && p.t <= t1)
            .collect();
        let mut s = MARKER_SPACING_M;
        while s < len - MARKER_CORNER_CLEARANCE_M {
            if s > MARKER_CORNER_CLEARANCE_M {
                let crossing = window.windows(2).find_map(|q| {
                    let (sa, sb) = (along(&q[0].world_from_phone), along(&q[1].world_from_phone));
                    (sa < s && sb >= s).then(|| q[0].t + (q[1].t - q[0].t) * (s - sa) / (sb - sa))
                });
                if let Some(t) = crossing {
                    let p = a + dir * s;
                    out.push(MarkerPass {
                        t,
                        x: p.x,
                        y: p.y,
                        id: 0,
                    });
                }
            }
            s += MARKER_SPACING_M;
        }
    }
    out.sort_by(|a, b| a.t.total_cmp(&b.t));
    for (i, m) in out.iter_mut().enumerate() {
        m.id = i;
    }
    out
}

/// A batch of images to render: the camera pose over time and the image times.
struct Shots<'a> {
    stage: &'a str,
    dir: &'a Path,
    times: &'a [f64],
    pose_at: &'a (dyn Fn(f64) -> Isometry3<f64> + Sync),
    noise_seed: u64,
}

fn render_all(
    shots: Shots<'_>,
    built: &super::build::BuiltWorld,
    settings: &RenderSettings,
    progress: &dyn Progress,
) -> Result<()> {
    let Shots {
        stage,
        dir,
        times,
        pose_at,
        noise_seed,
    } = shots;
    progress.start(stage, times.len());
    times.par_iter().enumerate().try_for_each(|(i, &t)| {
        let seed = noise_seed.wrapping_add((i as u64).wrapping_mul(0x6A09_E667_F3BC_C909));
        let img = render_image(&built.scene, settings, &|s| pose_at(s), t, seed);
        write_png(&dir.join(image_name(i)), &img)?;
        progress.advance();
        Ok(())
    })
}

/// Generates the scenario `world` into `options.out`.
pub fn simulate(
    world: &WorldDescription,
    options: &SimulateOptions,
    progress: &dyn Progress,
) -> Result<ScenarioSummary> {
    let out = &options.out;
    let seed = options.seed;
    let (width, height) = options
        .size
        .unwrap_or((world.camera.width, world.camera.height));
    if width < 16 || height < 16 {
        return Err(Error::Config(format!(
            "image size {width}x{height} is too small (>= 16x16)"
        )));
    }
    let intrinsics = Intrinsics::from_hfov(width, height, world.camera.hfov_deg, world.camera.k1);
    let settings =
        RenderSettings::new(intrinsics, world.camera.supersample, world.lighting.clone());

    progress.start("building world", 1);
    let built = build_world(world, seed)?;
    write_tags_csv(&out.join("world/tags.csv"), &built.tags)?;
    progress.advance();

    // Mapping capture.
    let path = MappingPath::new(&world.route, &world.mapping);
    let frames: Vec<MappingFrame> = path.frames();
    let times: Vec<f64> = frames.iter().map(|f| f.t).collect();
    let names: Vec<String> = (0..frames.len()).map(image_name).collect();
    let map_pose = |t: f64| path.world_from_cam_at(t);
    let map_dir = out.join("mapping/images");
    let shots = Shots {
        stage: "mapping images",
        dir: &map_dir,
        times: &times,
        pose_at: &map_pose,
        noise_seed: seed ^ SEED_IMAGE_NOISE,
    };
    render_all(shots, &built, &settings, progress)?;
    let gt: Vec<(f64, Isometry3<f64>)> = frames.iter().map(|f| (f.t, f.world_from_cam)).collect();
    write_poses_tum(&out.join("mapping/groundtruth.tum"), &gt)?;

    progress.start("COLMAP export", 1);
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ SEED_SIMILARITY);
    let world_from_colmap = random_similarity(&mut rng);
    let model = export_mapping(
        &built.scene,
        &frames,
        &names,
        &intrinsics,
        &world.mapping,
        &world_from_colmap,
        seed ^ SEED_MAPPING_NOISE,
    );
    reloc_pdr_maps::colmap::write_text_model(&out.join("mapping/colmap"), &model)?;
    progress.advance();

    // The walk.
    progress.start("walk and IMU", 1);
    let walk = simulate_walk(&world.walk, &world.route, seed)?;
    write_imu_csv(&out.join("query/imu.csv"), &walk.imu)?;
    let phone: Vec<(f64, Isometry3<f64>)> = walk
        .poses
        .iter()
        .map(|p| (p.t, p.world_from_phone))
        .collect();
    write_poses_tum(&out.join("query/groundtruth.tum"), &phone)?;
    let steps: Vec<(f64, f64)> = walk.steps.iter().map(|s| (s.t, s.length)).collect();
    write_steps_csv(&out.join("query/steps.csv"), &steps)?;
    write_markers_csv(&out.join("query/markers.csv"), &markers(world, &walk))?;
    progress.advance();

    let query_times: Vec<f64> = walk.steps.iter().map(|s| s.t).collect();
    let cam_mount = phone_from_cam();
    let query_pose = |t: f64| walk.world_from_phone_at(t) * cam_mount;
    let query_dir = out.join("query/images");
    let shots = Shots {
        stage: "query images",
        dir: &query_dir,
        times: &query_times,
        pose_at: &query_pose,
        noise_seed: seed ^ SEED_IMAGE_NOISE ^ 1,
    };
    render_all(shots, &built, &settings, progress)?;
    let rows: Vec<(f64, String)> = query_times
        .iter()
        .enumerate()
        .map(|(i, &t)| (t, format!("images/{}", image_name(i))))
        .collect();
    write_images_csv(&out.join("query/images.csv"), &rows)?;

    let summary = ScenarioSummary {
        name: world.name.clone(),
        seed,
        route_length_m: world.route.length(),
        walk_length_m: walk.path_length,
        walk_duration_s: walk.duration_s,
        steps: walk.steps.len(),
        imu_rate_hz: world.walk.rate_hz,
        query_images: query_times.len(),
        mapping_length_m: path.length(),
        mapping_duration_s: times.last().copied().unwrap_or(0.0),
        mapping_images: frames.len(),
        points3d: model.points3d.len(),
        tags: built.tags.len(),
        intrinsics: IntrinsicsJson {
            model: colmap_camera(&intrinsics).model.name().to_owned(),
            intrinsics,
        },
        phone_from_cam: rigid_json(&cam_mount),
        world_from_colmap: world_from_colmap.to_json(),
        colmap_pose_noise_m: world.mapping.pose_noise_m,
        colmap_pose_noise_deg: world.mapping.pose_noise_deg,
    };
    let json_path = out.join("scenario.json");
    let text = serde_json::to_string_pretty(&summary)
        .map_err(|e| Error::invalid(&json_path, e.to_string()))?;
    write_atomic(&json_path, |w| {
        use std::io::Write;
        w.write_all(text.as_bytes())
            .map_err(|e| Error::io(&json_path, e))
    })?;
    Ok(summary)
}
