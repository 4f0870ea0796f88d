//! Generating a complete scenario from a world description: the built world, the mapping
//! capture (images, COLMAP export, ground truth), the pedestrian walk (IMU, the camera's frame
//! stream, ground truth, markers, true steps) and `scenario.json`.
//!
//! Output layout under the output folder (every file written atomically):
//! `world/tags.csv`, `mapping/images/NNNNN.png`, `mapping/colmap/{cameras,images,points3D}.txt`,
//! `mapping/groundtruth.tum` (camera poses, world frame), `query/imu.csv`,
//! `query/images/NNNNN.png`, `query/images.csv` (`t,file`, camera clock), `query/camera.json`
//! (the stream's rate and the reported clock offset), `query/groundtruth.tum` (phone poses at
//! the IMU rate), `query/markers.csv` (`t,x,y,id`), `query/steps.csv` (`t,length`),
//! `scenario.json`. Everything is a deterministic function of the world description, the seed
//! and the image size; each part draws from its own random stream ([`super::seeds`]).
//!
//! Pipeline inputs (what a phone, a mapping run and a survey give): `world/tags.csv`,
//! `mapping/images`, `mapping/colmap`, `query/imu.csv`, `query/images*`, `query/camera.json`,
//! `query/markers.csv` (surveyed marker points, for `eval`). Truth, for evaluation only:
//! `scenario.json`, `mapping/groundtruth.tum`, `query/groundtruth.tum`, `query/steps.csv`.

use std::path::{Path, PathBuf};
use std::sync::Mutex;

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
use super::render::{render_image, RenderBuffers, RenderSettings};
use super::seeds::{stream_seed, Stream};
use super::tags::write_tags_csv;
use super::walk::{simulate_walk, Walk};
use super::world::{CameraStream, WorldDescription};
use rand::RngExt;
use rand_distr::StandardNormal;
use reloc_pdr_core::geometry::{Similarity, SimilarityJson};

/// Spacing of the markers along the straight parts of the route, metres.
pub const MARKER_SPACING_M: f64 = 10.0;
/// Markers on straights keep at least this distance from the corners, metres.
const MARKER_CORNER_CLEARANCE_M: f64 = 3.0;
/// Entries of a scenario folder (the only ones `--force` clears).
pub const OUTPUT_ENTRIES: [&str; 4] = ["world", "mapping", "query", "scenario.json"];
/// Offset between the noise seeds of the mapping and the query images.
const QUERY_IMAGE_SEED: u64 = 0x5851_F42D_4C95_7F2D;
/// Shortest exposure as a fraction of the nominal one (the auto-exposure jitter is clamped).
const MIN_EXPOSURE_FRACTION: f64 = 0.25;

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
    /// Output folder: absent or empty, or (with `force`) an earlier scenario folder.
    pub out: PathBuf,
    /// Clear an earlier scenario in `out` first (only the entries of [`OUTPUT_ENTRIES`]; a
    /// folder with anything else in it is refused).
    pub force: bool,
}

/// The camera's frame stream as a pipeline reads it (`query/camera.json`): what the phone's
/// camera API reports.
#[derive(Debug, Clone, Serialize)]
pub struct CameraStreamJson {
    /// Nominal frame rate, Hz.
    pub rate_hz: f64,
    /// Reported camera-to-IMU clock offset: `imu time = images.csv t − clock_offset_s`.
    pub clock_offset_s: f64,
    /// What the timestamp marks.
    pub timestamp: String,
}

/// What the map export got wrong (truth).
#[derive(Debug, Clone, Serialize)]
pub struct MapErrorsJson {
    /// Per-frame pose noise, metres per axis.
    pub pose_noise_m: f64,
    /// Per-frame rotation noise, degrees per axis.
    pub pose_noise_deg: f64,
    /// Pose drift (random walk) at the end of the path, standard deviation, metres per axis.
    pub pose_drift_m: f64,
    /// Rotation drift at the end of the path, standard deviation, degrees per axis.
    pub pose_drift_deg: f64,
    /// Relative focal-length error of `cameras.txt`.
    pub focal_error: f64,
    /// Principal-point error of `cameras.txt`, pixels.
    pub principal_point_error_px: [f64; 2],
    /// The intrinsics written to `cameras.txt`.
    pub exported_intrinsics: Intrinsics,
    /// Candidate points dropped by the triangulation checks.
    pub dropped_points: usize,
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
    /// Query images (the camera stream's frames; unrelated to the number of steps).
    pub query_images: usize,
    /// The camera stream as reported to the pipeline (also in `query/camera.json`).
    pub camera_stream: CameraStreamJson,
    /// Truth: the unknown residual of the camera clock offset, seconds (`images.csv t = IMU
    /// time of the exposure start + clock_offset_s + camera_clock_residual_s`).
    pub camera_clock_residual_s: f64,
    /// Truth: mean exposure time of the query frames, seconds (each frame shows the scene at
    /// its exposure midpoint).
    pub mean_exposure_s: f64,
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
    /// Standard deviation of the COLMAP per-frame pose noise: position, metres (world units).
    pub colmap_pose_noise_m: f64,
    /// Standard deviation of the COLMAP per-frame pose noise: rotation, degrees.
    pub colmap_pose_noise_deg: f64,
    /// Every error of the map export.
    pub map_errors: MapErrorsJson,
}

/// A rigid transform in the workspace's one rotation-to-JSON form (that of
/// [`SimilarityJson`], scale 1).
fn rigid_json(p: &Isometry3<f64>) -> RigidJson {
    let j = Similarity::new(1.0, p.rotation.to_rotation_matrix(), p.translation.vector).to_json();
    RigidJson {
        rotation: j.rotation,
        translation: j.translation,
    }
}

/// Checks the output folder: absent or empty is fine; an earlier scenario is cleared with
/// `force`; anything else is refused (stale images must never mix into a new scenario).
fn prepare_output(out: &Path, force: bool) -> Result<()> {
    if !out.exists() {
        return Ok(());
    }
    if !out.is_dir() {
        return Err(Error::invalid(out, "--out exists and is not a folder"));
    }
    let entries: Vec<String> = std::fs::read_dir(out)
        .map_err(|e| Error::io(out, e))?
        .map(|e| {
            e.map(|e| e.file_name().to_string_lossy().into_owned())
                .map_err(|err| Error::io(out, err))
        })
        .collect::<Result<_>>()?;
    if entries.is_empty() {
        return Ok(());
    }
    if !force {
        return Err(Error::invalid(
            out,
            format!(
                "--out is not empty ({} entries, e.g. `{}`); give an empty or new folder, or \
                 --force to clear an earlier scenario",
                entries.len(),
                entries[0]
            ),
        ));
    }
    if let Some(other) = entries
        .iter()
        .find(|e| !OUTPUT_ENTRIES.contains(&e.as_str()))
    {
        return Err(Error::invalid(
            out,
            format!(
                "--force clears only an earlier scenario folder, but `{other}` is not a \
                 scenario entry ({})",
                OUTPUT_ENTRIES.join(", ")
            ),
        ));
    }
    for e in &entries {
        let p = out.join(e);
        let removed = if p.is_dir() {
            std::fs::remove_dir_all(&p)
        } else {
            std::fs::remove_file(&p)
        };
        removed.map_err(|err| Error::io(&p, err))?;
    }
    Ok(())
}

/// One frame of the query camera stream.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamFrame {
    /// Start of the exposure, IMU clock, seconds.
    pub start: f64,
    /// Exposure time, seconds.
    pub exposure: f64,
    /// Timestamp on the camera clock (what `images.csv` holds), seconds.
    pub stamp: f64,
}

impl StreamFrame {
    /// The instant the frame shows (exposure midpoint), IMU clock.
    pub fn mid(&self) -> f64 {
        self.start + 0.5 * self.exposure
    }
}

/// The camera stream over `[0, duration]` (see [`CameraStream`]); returns the frames and the
/// clock residual drawn.
pub fn camera_stream(
    stream: &CameraStream,
    nominal_exposure: f64,
    duration: f64,
    rng: &mut ChaCha8Rng,
) -> (Vec<StreamFrame>, f64) {
    let gauss = |rng: &mut ChaCha8Rng| -> f64 { rng.sample(StandardNormal) };
    let residual = stream.clock_residual_ms * 1e-3 * gauss(rng);
    let period = 1.0 / stream.rate_hz;
    let first = period * rng.random::<f64>();
    let mut frames = Vec::new();
    for k in 0.. {
        let jitter =
            (stream.frame_jitter_ms * 1e-3 * gauss(rng)).clamp(-0.25 * period, 0.25 * period);
        let start = (first + k as f64 * period + jitter).max(0.0);
        let exposure = nominal_exposure
            * (1.0 + stream.exposure_jitter_cv * gauss(rng)).max(MIN_EXPOSURE_FRACTION);
        if start + exposure > duration {
            break;
        }
        frames.push(StreamFrame {
            start,
            exposure,
            stamp: start + stream.clock_offset_s + residual,
        });
    }
    (frames, residual)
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
    exposures: Option<&[f64]>,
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
    // Image buffers reused from frame to frame: at most one per rendering thread. (Rayon's
    // per-job `*_init` state would be rebuilt for every stolen piece of the batch.)
    let pool = Mutex::new(Vec::new());
    let take = || pool.lock().expect("buffer pool").pop().unwrap_or_default();
    let give_back = |b: RenderBuffers| pool.lock().expect("buffer pool").push(b);
    times.par_iter().enumerate().try_for_each(|(i, &t)| {
        let seed = noise_seed.wrapping_add((i as u64).wrapping_mul(0x6A09_E667_F3BC_C909));
        let exposure = exposures.map_or(settings.lighting.exposure_time_s, |e| e[i]);
        let mut buffers = take();
        let pose = |s| pose_at(s);
        let img = render_image(
            &built.scene,
            settings,
            &pose,
            t,
            exposure,
            seed,
            &mut buffers,
        );
        let written = write_png(&dir.join(image_name(i)), &img);
        buffers.recycle(img);
        give_back(buffers);
        written?;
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
    world
        .validate()
        .map_err(|m| Error::Config(format!("world `{}`: {m}", world.name)))?;
    world
        .walk
        .validate()
        .map_err(|e| Error::Config(format!("world `{}`: walk: {e}", world.name)))?;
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

    prepare_output(out, options.force)?;
    // The walk first: a route the walker cannot walk fails before any image is rendered.
    let walk = simulate_walk(&world.walk, &world.route, seed)?;

    progress.start("building world", 1);
    let built = build_world(world, stream_seed(seed, Stream::World))?;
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
        noise_seed: stream_seed(seed, Stream::Render),
    };
    render_all(shots, None, &built, &settings, progress)?;
    let gt: Vec<(f64, Isometry3<f64>)> = frames.iter().map(|f| (f.t, f.world_from_cam)).collect();
    write_poses_tum(&out.join("mapping/groundtruth.tum"), &gt)?;

    progress.start("COLMAP export", 1);
    let mut rng = ChaCha8Rng::seed_from_u64(stream_seed(seed, Stream::Similarity));
    let world_from_colmap = random_similarity(&mut rng);
    let (model, map_errors) = export_mapping(
        &built.scene,
        &frames,
        &names,
        &intrinsics,
        &world.mapping,
        &world_from_colmap,
        stream_seed(seed, Stream::Mapping),
    );
    reloc_pdr_maps::colmap::write_text_model(&out.join("mapping/colmap"), &model)?;
    progress.advance();

    // The walk.
    progress.start("walk and IMU", 1);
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

    let mut camera_rng = ChaCha8Rng::seed_from_u64(stream_seed(seed, Stream::Camera));
    let (stream_frames, residual) = camera_stream(
        &world.camera.stream,
        world.lighting.exposure_time_s,
        walk.duration_s,
        &mut camera_rng,
    );
    let query_times: Vec<f64> = stream_frames.iter().map(StreamFrame::mid).collect();
    let exposures: Vec<f64> = stream_frames.iter().map(|f| f.exposure).collect();
    let cam_mount = phone_from_cam();
    let query_pose = |t: f64| walk.world_from_phone_at(t) * cam_mount;
    let query_dir = out.join("query/images");
    let shots = Shots {
        stage: "query images",
        dir: &query_dir,
        times: &query_times,
        pose_at: &query_pose,
        noise_seed: stream_seed(seed, Stream::Render) ^ QUERY_IMAGE_SEED,
    };
    render_all(shots, Some(&exposures), &built, &settings, progress)?;
    let rows: Vec<(f64, String)> = stream_frames
        .iter()
        .enumerate()
        .map(|(i, f)| (f.stamp, format!("images/{}", image_name(i))))
        .collect();
    write_images_csv(&out.join("query/images.csv"), &rows)?;
    let camera_stream = CameraStreamJson {
        rate_hz: world.camera.stream.rate_hz,
        clock_offset_s: world.camera.stream.clock_offset_s,
        timestamp: "start of exposure, camera clock".into(),
    };
    write_json(&out.join("query/camera.json"), &camera_stream)?;
    let mean_exposure_s = exposures.iter().sum::<f64>() / exposures.len().max(1) as f64;

    let summary = ScenarioSummary {
        name: world.name.clone(),
        seed,
        route_length_m: world.route.length(),
        walk_length_m: walk.path_length,
        walk_duration_s: walk.duration_s,
        steps: walk.steps.len(),
        imu_rate_hz: world.walk.rate_hz,
        query_images: query_times.len(),
        camera_stream,
        camera_clock_residual_s: residual,
        mean_exposure_s,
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
        map_errors: MapErrorsJson {
            pose_noise_m: world.mapping.pose_noise_m,
            pose_noise_deg: world.mapping.pose_noise_deg,
            pose_drift_m: world.mapping.pose_drift_m,
            pose_drift_deg: world.mapping.pose_drift_deg,
            focal_error: map_errors.focal_error,
            principal_point_error_px: map_errors.principal_point_error_px,
            exported_intrinsics: map_errors.intrinsics,
            dropped_points: map_errors.dropped_points,
        },
    };
    write_json(&out.join("scenario.json"), &summary)?;
    Ok(summary)
}

/// Writes a value as pretty JSON, atomically.
fn write_json<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let text =
        serde_json::to_string_pretty(value).map_err(|e| Error::invalid(path, e.to_string()))?;
    write_atomic(path, |w| {
        use std::io::Write;
        w.write_all(text.as_bytes()).map_err(|e| Error::io(path, e))
    })
}
