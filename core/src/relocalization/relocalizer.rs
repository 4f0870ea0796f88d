//! [`Relocalizer`]: one query photo against a [`LocalizationMap`], the steps of the paper's
//! section III-B (after hloc's `localize_sfm`):
//!
//! 1. local features with the map's own model (another model is refused) and the global
//!    descriptor the map was described with: VLAD over the map's vocabulary, or the map's
//!    NetVLAD-style network ([`QueryNets`]);
//! 2. the top-k database images by cosine similarity (with a [`PositionPrior`], only among the
//!    images whose camera centre is within its radius);
//! 3. scene clusters of the retrieved images ([`scene_clusters`]), largest first;
//! 4. per cluster, matching of the query against each cluster image (the map's feature preset,
//!    [`crate::features::matching`]; only the database keypoints that have a 3-D point take
//!    part; or LighterGlue, [`Relocalizer::with_lighterglue`]) and 2-D/3-D correspondences
//!    without duplicate (query keypoint, 3-D point) pairs;
//! 5. PnP RANSAC + refinement ([`solve_pnp`]); the pose of most inliers wins, and the search
//!    stops once a pose passes `early_stop_inliers`;
//! 6. the perceptual-aliasing check ([`AliasingCheck`]): the query camera must be near one of
//!    the cluster images that support the pose (at least 10 % of its inliers) and look the same
//!    way; a pose that fails is reported as rejected, not returned.

use std::collections::HashMap;
use std::sync::Arc;
use std::time::Instant;

use nalgebra::{Isometry3, Point3, Vector3};
use rayon::prelude::*;

use super::camera::QueryCamera;
use super::cluster::{scene_clusters, Cluster};
use super::config::RelocConfig;
use super::map::{GlobalSource, LocalizationMap};
use super::pnp::{solve_pnp, PnpPose};
use super::prior::{CentreIndex, PositionPrior};
use crate::features::lighterglue::LighterGluePool;
use crate::features::matching::match_descriptors;
use crate::features::{
    Extractor, ExtractorConfig, FeatureKind, Features, GrayImage, LocalFeatures, MatchConfig,
};
use crate::fusion::observations::camera_yaw;
use crate::fusion::Fix;
use crate::retrieval::{select_top, vlad, GlobalNet, GlobalNetConfig, RgbImage};
use crate::{Error, Result};

/// One worker's networks for queries: the local-feature extractor and, for a map whose
/// global descriptors come from a network, that network (both need `&mut` to run).
#[derive(Debug)]
pub struct QueryNets {
    /// Local features (the map's model).
    pub extractor: Extractor,
    /// The map's global network; `None` for VLAD maps.
    pub global: Option<GlobalNet>,
}

impl QueryNets {
    /// Opens the extractor of `extractor` and, when given, the global network of `global`.
    ///
    /// # Errors
    /// A model that cannot be opened.
    pub fn open(extractor: &ExtractorConfig, global: Option<&GlobalNetConfig>) -> Result<Self> {
        Ok(Self {
            extractor: Extractor::new(extractor)?,
            global: global.map(GlobalNet::new).transpose()?,
        })
    }
}

/// Wall time of each stage of one query, milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct StageTimes {
    /// Local features (network + decoding).
    pub features_ms: f64,
    /// Global descriptor (VLAD or the global network).
    pub global_ms: f64,
    /// Retrieval and clustering.
    pub retrieval_ms: f64,
    /// Descriptor matching, all clusters tried.
    pub matching_ms: f64,
    /// PnP RANSAC and refinement, all clusters tried.
    pub pnp_ms: f64,
    /// The whole query.
    pub total_ms: f64,
}

/// A localized query.
#[derive(Debug, Clone, PartialEq)]
pub struct QueryPose {
    /// Map-frame points into the camera frame (COLMAP's convention).
    pub cam_from_world: Isometry3<f64>,
    /// PnP inliers after refinement.
    pub inliers: u32,
    /// Largest horizontal standard deviation of the camera centre from the PnP geometry,
    /// metres (map units); `None` when degenerate.
    pub position_sigma_m: Option<f64>,
    /// Image id of the retrieved image the winning cluster grew from.
    pub cluster_image: u32,
    /// Images in that cluster.
    pub cluster_size: usize,
    /// Retrieval rank of `cluster_image` (0 = most similar).
    pub retrieval_rank: usize,
    /// Image id of the cluster image with the most inliers.
    pub support_image: u32,
    /// Distance from the query camera centre to the support image's, metres.
    pub support_distance_m: f64,
    /// Angle between the query's and the support image's viewing directions, degrees.
    pub support_angle_deg: f64,
}

impl QueryPose {
    /// Camera centre in the map frame.
    pub fn centre(&self) -> Point3<f64> {
        self.cam_from_world.inverse() * Point3::origin()
    }

    /// The fix fusion consumes, at time `t` (IMU clock).
    pub fn to_fix(&self, t: f64) -> Fix {
        let c = self.centre();
        Fix {
            t,
            x: c.x,
            y: c.y,
            camera_yaw: camera_yaw(&self.cam_from_world.rotation.inverse()),
            inliers: self.inliers,
            position_sigma_m: self.position_sigma_m,
        }
    }
}

/// One cluster tried.
#[derive(Debug, Clone, PartialEq)]
pub struct ClusterTrial {
    /// Image id of its seed.
    pub seed_image: u32,
    /// Images in it.
    pub size: usize,
    /// 2-D/3-D correspondences.
    pub correspondences: usize,
    /// PnP inliers (0 when PnP found nothing).
    pub inliers: u32,
    /// The pose failed the aliasing check.
    pub rejected_by_aliasing: bool,
}

/// Everything about one query.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct QueryOutcome {
    /// The pose, when one passed every check.
    pub pose: Option<QueryPose>,
    /// The best pose the aliasing check rejected (for diagnostics and the wrong-place rate).
    pub rejected: Option<QueryPose>,
    /// Stage times.
    pub times: StageTimes,
    /// Query keypoints.
    pub keypoints: usize,
    /// Retrieved image ids, best first.
    pub retrieved: Vec<u32>,
    /// Database images the prior allowed (`None` without prior).
    pub prior_candidates: Option<usize>,
    /// Clusters tried, in order.
    pub clusters: Vec<ClusterTrial>,
    /// Why the photo was skipped unprocessed (everything else empty then); `None` when it was
    /// processed.
    pub skipped: Option<PhotoSkipped>,
}

/// Why a photo was skipped: a fault of that photo alone, so a batch or a walk goes on without it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PhotoSkipped {
    /// The file cannot be read or decoded (missing, truncated, not an image).
    Unreadable,
    /// Its aspect ratio is not its camera's ([`Error::CameraMismatch`]).
    CameraMismatch,
}

impl PhotoSkipped {
    /// The kind of `error` when it is about the photo at `photo` itself (it names that file);
    /// `None` for any other error (the networks, the map), which must stop the work.
    pub fn of(error: &Error, photo: &std::path::Path) -> Option<Self> {
        (error.path() == Some(photo)).then_some(match error {
            Error::CameraMismatch { .. } => Self::CameraMismatch,
            _ => Self::Unreadable,
        })
    }

    /// Its name in logs and summaries.
    pub fn name(self) -> &'static str {
        match self {
            Self::Unreadable => "unreadable",
            Self::CameraMismatch => "camera_mismatch",
        }
    }
}

/// Matches of the query against one database image: `(query keypoint, 3-D point index,
/// descriptor similarity)`.
type ImageMatches = Vec<(usize, u32, f32)>;

/// 2-D/3-D correspondences of one cluster: map point `world[k]` seen at query pixel
/// `image[k]`, the descriptor similarity of the match, and the cluster images it came from.
#[derive(Debug, Default)]
struct Correspondences {
    world: Vec<Point3<f64>>,
    image: Vec<[f64; 2]>,
    similarity: Vec<f32>,
    source: Vec<Vec<usize>>,
}

impl Correspondences {
    /// Per query keypoint (`query[k]` is correspondence `k`'s): when all its 3-D points lie
    /// within `max_spread` metres of its most similar one, that one alone, with the sources of
    /// all; otherwise none (a repeated pattern matched at different instances). Kept
    /// correspondences stay in their order.
    fn without_ambiguous(self, query: &[usize], max_spread: f64) -> Self {
        let mut groups: HashMap<usize, Vec<usize>> = HashMap::new();
        for (k, &a) in query.iter().enumerate() {
            groups.entry(a).or_default().push(k);
        }
        let mut keep: Vec<(usize, Vec<usize>)> = Vec::new();
        for ks in groups.values() {
            // The most similar; the first of equals.
            let Some(&best) = ks.iter().max_by(|&&x, &&y| {
                self.similarity[x]
                    .total_cmp(&self.similarity[y])
                    .then(y.cmp(&x))
            }) else {
                continue;
            };
            if ks
                .iter()
                .all(|&k| (self.world[k] - self.world[best]).norm() <= max_spread)
            {
                let mut sources: Vec<usize> = ks
                    .iter()
                    .flat_map(|&k| self.source[k].iter().copied())
                    .collect();
                sources.sort_unstable();
                sources.dedup();
                keep.push((best, sources));
            }
        }
        keep.sort_unstable_by_key(|k| k.0);
        let mut out = Correspondences::default();
        for (k, sources) in keep {
            out.world.push(self.world[k]);
            out.image.push(self.image[k]);
            out.similarity.push(self.similarity[k]);
            out.source.push(sources);
        }
        out
    }
}

/// Per database image: its triangulated keypoints (with descriptors and the image size) and
/// their 3-D points, `points[k]` for keypoint `k` of `features`.
#[derive(Debug)]
struct Triangulated {
    features: Features,
    points: Vec<u32>,
}

/// A relocalizer over one map, shared by threads (`&self`; each thread brings its extractor).
#[derive(Debug)]
pub struct Relocalizer {
    map: Arc<LocalizationMap>,
    config: RelocConfig,
    matching: MatchConfig,
    lighterglue: Option<Arc<LighterGluePool>>,
    centres: CentreIndex,
    triangulated: Vec<Triangulated>,
}

impl Relocalizer {
    /// A relocalizer over `map`.
    ///
    /// # Errors
    /// [`Error::Config`] for an inconsistent map or a bad configuration.
    pub fn new(map: Arc<LocalizationMap>, config: RelocConfig) -> Result<Self> {
        map.validate()?;
        config.validate()?;
        let centres: Vec<[f64; 2]> = map
            .images
            .iter()
            .map(|im| {
                let c = im.centre();
                [c.x, c.y]
            })
            .collect();
        let centres = CentreIndex::new(&centres)?;
        let triangulated = map
            .images
            .iter()
            .map(|im| {
                let f = &im.features;
                let mut features = Features {
                    keypoints: Vec::new(),
                    descriptors: Vec::new(),
                    dim: f.dim,
                    width: f.width,
                    height: f.height,
                };
                let mut points = Vec::new();
                for (k, p) in im.point_of_keypoint.iter().enumerate() {
                    if let Some(p) = p {
                        features.keypoints.push(f.keypoints[k]);
                        features.descriptors.extend_from_slice(f.descriptor(k));
                        points.push(*p);
                    }
                }
                Triangulated { features, points }
            })
            .collect();
        let matching = config
            .matching
            .unwrap_or_else(|| MatchConfig::preset(map.feature_kind));
        Ok(Self {
            map,
            config,
            matching,
            lighterglue: None,
            centres,
            triangulated,
        })
    }

    /// Matches with LighterGlue instead of nearest neighbours: the query's keypoints against
    /// the triangulated keypoints of each cluster image, as nearest neighbours match (all
    /// keypoints as context took 1.5-2x as long on `night`, for about the same recall); the match
    /// score stands for the descriptor similarity.
    ///
    /// # Errors
    /// [`Error::Config`] for a map of another feature than XFeat, or with
    /// `match_cluster_points` (LighterGlue matches images, not point sets).
    pub fn with_lighterglue(mut self, pool: Arc<LighterGluePool>) -> Result<Self> {
        if self.map.feature_kind != FeatureKind::XFeat {
            return Err(Error::Config(format!(
                "LighterGlue matches XFeat features; the map was built with `{}`",
                self.map.feature_model.name
            )));
        }
        if self.config.match_cluster_points {
            return Err(Error::Config(
                "LighterGlue matches the query against cluster images, not against the \
                 cluster's 3-D points (match_cluster_points)"
                    .into(),
            ));
        }
        self.lighterglue = Some(pool);
        Ok(self)
    }

    /// The map.
    pub fn map(&self) -> &Arc<LocalizationMap> {
        &self.map
    }

    /// The settings.
    pub fn config(&self) -> &RelocConfig {
        &self.config
    }

    /// Query keypoints kept: the configured `query_keypoints`, else the map's budget.
    pub fn query_keypoints(&self) -> Option<usize> {
        self.config
            .query_keypoints
            .or_else(|| self.map.keypoint_budget())
    }

    /// Refuses an extractor whose model is not the map's (name and sha256).
    ///
    /// # Errors
    /// [`Error::Config`] naming both models.
    pub fn check_extractor(&self, extractor: &Extractor) -> Result<()> {
        let m = extractor.model();
        let want = &self.map.feature_model;
        if m.name != want.name || m.sha256 != want.sha256 {
            return Err(Error::Config(format!(
                "the map was built with feature model `{}` (sha256 {}), the query extractor runs \
                 `{}` (sha256 {}, {}): use the map's model",
                want.name,
                want.sha256,
                m.name,
                m.sha256,
                m.path.display()
            )));
        }
        Ok(())
    }

    /// Refuses networks that are not the map's: the extractor's model (as
    /// [`Relocalizer::check_extractor`]) and, for a map described by a network, a missing or
    /// different global model; a global model for a VLAD map is refused too.
    ///
    /// # Errors
    /// [`Error::Config`] naming the models.
    pub fn check_nets(&self, nets: &QueryNets) -> Result<()> {
        self.check_extractor(&nets.extractor)?;
        match (&self.map.global_source, &nets.global) {
            (GlobalSource::Vlad(_), None) => Ok(()),
            (GlobalSource::Vlad(_), Some(net)) => Err(Error::Config(format!(
                "the map's global descriptors are VLAD; the global model {} is not used by it: \
                 leave it out",
                net.model().path.display()
            ))),
            (GlobalSource::Network(want), None) => Err(Error::Config(format!(
                "the map's global descriptors come from model `{}` (sha256 {}): pass that ONNX \
                 model (--global-model PATH)",
                want.name, want.sha256
            ))),
            (GlobalSource::Network(want), Some(net)) => {
                let m = net.model();
                if m.name == want.name && m.sha256 == want.sha256 {
                    Ok(())
                } else {
                    Err(Error::Config(format!(
                        "the map was described with global model `{}` (sha256 {}), the query \
                         runs `{}` (sha256 {}, {}): use the map's model",
                        want.name,
                        want.sha256,
                        m.name,
                        m.sha256,
                        m.path.display()
                    )))
                }
            }
        }
    }

    /// Localizes the photo at `path` with this worker's `nets` (the map's models, see
    /// [`Relocalizer::check_nets`]). `camera` is the photo's calibration (scaled when the photo
    /// has another size).
    ///
    /// # Errors
    /// An unreadable photo, [`Error::CameraMismatch`] for a photo of another aspect ratio than
    /// `camera` (before any network runs), networks that are not the map's, a failing network
    /// or OpenCV call, a bad prior.
    pub fn localize_photo(
        &self,
        nets: &mut QueryNets,
        path: &std::path::Path,
        camera: &QueryCamera,
        prior: Option<&PositionPrior>,
    ) -> Result<QueryOutcome> {
        self.check_nets(nets)?;
        let start = Instant::now();
        let image = GrayImage::load(path)?;
        // Checked before the networks run: a photo the camera does not fit gives no pose.
        let (w, h) = (image.width() as u32, image.height() as u32);
        let camera = camera
            .scaled_to(w, h)
            .ok_or_else(|| Error::CameraMismatch {
                path: path.to_path_buf(),
                message: format!(
                    "the photo is {w}x{h} but its camera is {}x{}: another aspect ratio \
                     (a photo rotated in its pixels, or cropped) does not fit the camera's \
                     intrinsics; give the photo its own camera (--camera, --intrinsics)",
                    camera.width, camera.height
                ),
            })?;
        let mut features = nets.extractor.extract(&image)?;
        if let Some(n) = self.query_keypoints() {
            // Keypoints come best first: this is the extractor's own top-n.
            features.keypoints.truncate(n);
            features.descriptors.truncate(n * features.dim);
        }
        let features_ms = ms(start);
        let t = Instant::now();
        let global = match (&self.map.global_source, nets.global.as_mut()) {
            (GlobalSource::Network(_), Some(net)) => net.describe(&RgbImage::load(path)?)?,
            _ => self.vlad_descriptor(&features)?,
        };
        let global_ms = ms(t);
        let mut out = self.localize_described(&features, &global, &camera, prior)?;
        out.times.features_ms = features_ms;
        out.times.global_ms = global_ms;
        out.times.total_ms = ms(start);
        Ok(out)
    }

    /// The VLAD descriptor of `features` over the map's vocabulary.
    ///
    /// # Errors
    /// A map described by a network (its descriptor needs the photo), descriptors of another
    /// dimension.
    fn vlad_descriptor(&self, features: &Features) -> Result<Vec<f32>> {
        match &self.map.global_source {
            GlobalSource::Vlad(v) => vlad(v, &features.descriptors),
            GlobalSource::Network(m) => Err(Error::Config(format!(
                "the map's global descriptors come from model `{}`: localize the photo with \
                 that model (QueryNets), not its features alone",
                m.name
            ))),
        }
    }

    /// Steps 1 (VLAD) to 6 on features already extracted (with the map's model; the caller
    /// vouches), for maps with VLAD global descriptors.
    ///
    /// # Errors
    /// A map described by a network, a bad prior, descriptors of another dimension, a failing
    /// OpenCV call.
    pub fn localize_features(
        &self,
        features: &Features,
        camera: &QueryCamera,
        prior: Option<&PositionPrior>,
    ) -> Result<QueryOutcome> {
        let t = Instant::now();
        let g = self.vlad_descriptor(features)?;
        let global_ms = ms(t);
        let mut out = self.localize_described(features, &g, camera, prior)?;
        out.times.global_ms = global_ms;
        out.times.total_ms += global_ms;
        Ok(out)
    }

    /// Steps 2-6 on features and the global descriptor `g` already computed.
    ///
    /// # Errors
    /// A bad prior, descriptors of another dimension, a failing OpenCV call.
    fn localize_described(
        &self,
        features: &Features,
        g: &[f32],
        camera: &QueryCamera,
        prior: Option<&PositionPrior>,
    ) -> Result<QueryOutcome> {
        let start = Instant::now();
        let map = &*self.map;
        camera.validate()?;
        let mut out = QueryOutcome {
            keypoints: features.keypoints.len(),
            ..QueryOutcome::default()
        };

        let t = Instant::now();
        let scores = map.global.scores(g)?;
        let retrieved: Vec<usize> = match prior {
            None => select_top(&scores, self.config.top_k, None)
                .iter()
                .map(|h| h.index)
                .collect(),
            Some(p) => {
                p.validate()?;
                let allowed = self.centres.within(p);
                out.prior_candidates = Some(allowed.len());
                let sub: Vec<f32> = allowed.iter().map(|&i| scores[i]).collect();
                select_top(&sub, self.config.top_k, None)
                    .iter()
                    .map(|h| allowed[h.index])
                    .collect()
            }
        };
        out.retrieved = retrieved.iter().map(|&i| map.images[i].image_id).collect();
        let max_cluster = match prior {
            Some(_) => self.config.prior_max_cluster,
            None => self.config.max_cluster,
        };
        let clusters = scene_clusters(
            &retrieved,
            &map.covisibility,
            max_cluster,
            self.config.min_shared_points,
        );
        out.times.retrieval_ms = ms(t);

        let query_kp: Vec<[f64; 2]> = features
            .keypoints
            .iter()
            .map(|k| [f64::from(k.x), f64::from(k.y)])
            .collect();
        let mut cache: HashMap<usize, ImageMatches> = HashMap::new();
        let mut best: Option<(QueryPose, bool)> = None;
        let mut best_rejected: Option<QueryPose> = None;
        for cluster in &clusters {
            let t = Instant::now();
            let Correspondences {
                world,
                image,
                similarity,
                source,
            } = if self.config.match_cluster_points {
                self.point_correspondences(features, cluster, &query_kp)?
            } else {
                self.image_correspondences(features, cluster, &query_kp, &mut cache)?
            };
            out.times.matching_ms += ms(t);
            let t = Instant::now();
            let pnp = solve_pnp(&world, &image, Some(&similarity), camera, &self.config.pnp)?;
            out.times.pnp_ms += ms(t);
            let mut trial = ClusterTrial {
                seed_image: map.images[cluster.seed].image_id,
                size: cluster.images.len(),
                correspondences: world.len(),
                inliers: 0,
                rejected_by_aliasing: false,
            };
            if let Some(pnp) = pnp {
                let (pose, passes) = self.describe(cluster, &pnp, &source);
                trial.inliers = pose.inliers;
                trial.rejected_by_aliasing = !passes;
                if passes {
                    if best.as_ref().is_none_or(|(b, _)| pose.inliers > b.inliers) {
                        best = Some((pose, true));
                    }
                } else if best_rejected
                    .as_ref()
                    .is_none_or(|b| pose.inliers > b.inliers)
                {
                    best_rejected = Some(pose);
                }
            }
            tracing::debug!(
                seed = trial.seed_image,
                size = trial.size,
                correspondences = trial.correspondences,
                inliers = trial.inliers,
                rejected = trial.rejected_by_aliasing,
                "cluster tried"
            );
            out.clusters.push(trial);
            if best
                .as_ref()
                .is_some_and(|(b, _)| b.inliers >= self.config.early_stop_inliers)
            {
                break;
            }
        }
        out.pose = best.map(|(p, _)| p);
        // A rejected pose is only of interest when it beat the accepted one.
        out.rejected =
            best_rejected.filter(|r| out.pose.as_ref().is_none_or(|p| r.inliers > p.inliers));
        out.times.total_ms = ms(start);
        Ok(out)
    }

    /// The paper's matching: the query against each cluster image (an image matched for an
    /// earlier cluster comes from `cache`); each (query keypoint, 3-D point) once, with its
    /// best descriptor similarity; every cluster image that gave it counts as its source.
    fn image_correspondences(
        &self,
        features: &Features,
        cluster: &Cluster,
        query_kp: &[[f64; 2]],
        cache: &mut HashMap<usize, ImageMatches>,
    ) -> Result<Correspondences> {
        let todo: Vec<usize> = cluster
            .images
            .iter()
            .copied()
            .filter(|i| !cache.contains_key(i))
            .collect();
        let matched: Vec<(usize, ImageMatches)> = todo
            .par_iter()
            .map(|&i| self.match_image(features, i).map(|m| (i, m)))
            .collect::<Result<_>>()?;
        cache.extend(matched);
        let mut seen: HashMap<(usize, u32), usize> = HashMap::new();
        let mut c = Correspondences::default();
        let mut query = Vec::new();
        for &i in &cluster.images {
            for &(a, p, sim) in cache.get(&i).map_or(&[][..], |v| v.as_slice()) {
                match seen.get(&(a, p)) {
                    Some(&k) => {
                        c.source[k].push(i);
                        c.similarity[k] = c.similarity[k].max(sim);
                    }
                    None => {
                        seen.insert((a, p), c.world.len());
                        c.world.push(self.map.points[p as usize]);
                        c.image.push(query_kp[a]);
                        c.similarity.push(sim);
                        c.source.push(vec![i]);
                        query.push(a);
                    }
                }
            }
        }
        Ok(match self.config.ambiguity_m {
            Some(d) => c.without_ambiguous(&query, d),
            None => c,
        })
    }

    /// Matching against the cluster's 3-D points: the query once against one descriptor per
    /// 3-D point seen by the cluster's images (that of its first observation in cluster order,
    /// the seed first); every cluster image that sees the point counts as its source.
    fn point_correspondences(
        &self,
        features: &Features,
        cluster: &Cluster,
        query_kp: &[[f64; 2]],
    ) -> Result<Correspondences> {
        let dim = self.map.descriptor_dim().unwrap_or(features.dim);
        if features.dim != dim {
            return Err(Error::Config(format!(
                "query descriptors are {}-D, the map's {dim}-D",
                features.dim
            )));
        }
        let mut slot: HashMap<u32, usize> = HashMap::new();
        let mut descriptors: Vec<f32> = Vec::new();
        let mut points: Vec<u32> = Vec::new();
        let mut seen_by: Vec<Vec<usize>> = Vec::new();
        for &i in &cluster.images {
            let tri = &self.triangulated[i];
            for (k, &p) in tri.points.iter().enumerate() {
                match slot.get(&p) {
                    Some(&j) => seen_by[j].push(i),
                    None => {
                        slot.insert(p, points.len());
                        points.push(p);
                        descriptors.extend_from_slice(tri.features.descriptor(k));
                        seen_by.push(vec![i]);
                    }
                }
            }
        }
        let mut c = Correspondences::default();
        if points.is_empty() || features.keypoints.is_empty() {
            return Ok(c);
        }
        for m in match_descriptors(&features.descriptors, &descriptors, dim, &self.matching)? {
            c.world.push(self.map.points[points[m.b] as usize]);
            c.image.push(query_kp[m.a]);
            c.similarity.push(1.0 - 0.5 * m.distance * m.distance);
            c.source.push(seen_by[m.b].clone());
        }
        Ok(c)
    }

    /// Matches of the query against database image `i`: `(query keypoint, 3-D point index,
    /// descriptor similarity)`.
    fn match_image(&self, features: &Features, i: usize) -> Result<ImageMatches> {
        let tri = &self.triangulated[i];
        if tri.points.is_empty() || features.keypoints.is_empty() {
            return Ok(Vec::new());
        }
        let dim = self.map.images[i].features.dim;
        if features.dim != dim {
            return Err(Error::Config(format!(
                "query descriptors are {}-D, the map's {dim}-D",
                features.dim
            )));
        }
        if let Some(pool) = &self.lighterglue {
            let m = pool.match_features(features, &tri.features)?;
            return Ok(m.iter().map(|m| (m.a, tri.points[m.b], m.score)).collect());
        }
        let m = match_descriptors(
            &features.descriptors,
            &tri.features.descriptors,
            dim,
            &self.matching,
        )?;
        // Unit descriptors: |a - b|^2 = 2 - 2 a.b.
        Ok(m.iter()
            .map(|m| (m.a, tri.points[m.b], 1.0 - 0.5 * m.distance * m.distance))
            .collect())
    }

    /// The pose with its support: among the cluster images that gave at least
    /// `max(min_inliers, 10 %)` of the inliers (most inliers first), the first that passes the
    /// aliasing check (near the query camera, looking the same way); when none does, the one
    /// with the most inliers, and `false`.
    fn describe(
        &self,
        cluster: &Cluster,
        pnp: &PnpPose,
        source: &[Vec<usize>],
    ) -> (QueryPose, bool) {
        let (pose, inliers) = (&pnp.cam_from_world, &pnp.inliers);
        let mut per_image: HashMap<usize, u32> = HashMap::new();
        for &k in inliers {
            for &i in &source[k] {
                *per_image.entry(i).or_default() += 1;
            }
        }
        let mut support: Vec<(usize, u32)> = per_image.into_iter().collect();
        support.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        let floor = self
            .config
            .pnp
            .min_inliers
            .max(inliers.len() as u32 / 10)
            .min(support.first().map_or(0, |s| s.1));
        let centre = pose.inverse() * Point3::origin();
        let view = pose.rotation.inverse() * Vector3::z();
        let measure = |i: usize| {
            let db = &self.map.images[i];
            (
                (centre - db.centre()).norm(),
                view.angle(&db.view_direction()).to_degrees(),
            )
        };
        let passes = |(d, a): (f64, f64)| {
            self.config
                .aliasing
                .is_none_or(|c| d <= c.max_distance_m && a <= c.max_angle_deg)
        };
        let candidates: Vec<usize> = support
            .iter()
            .filter(|s| s.1 >= floor)
            .map(|s| s.0)
            .collect();
        let chosen = candidates.iter().copied().find(|&i| passes(measure(i)));
        let (idx, ok) = match chosen {
            Some(i) => (i, true),
            None => (candidates.first().copied().unwrap_or(cluster.seed), false),
        };
        let (d, a) = measure(idx);
        (
            QueryPose {
                cam_from_world: *pose,
                inliers: inliers.len() as u32,
                position_sigma_m: pnp.position_sigma,
                cluster_image: self.map.images[cluster.seed].image_id,
                cluster_size: cluster.images.len(),
                retrieval_rank: cluster.retrieval_rank,
                support_image: self.map.images[idx].image_id,
                support_distance_m: d,
                support_angle_deg: a,
            },
            ok,
        )
    }
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ambiguous_query_keypoints_are_dropped_and_duplicates_merged() {
        let mut c = Correspondences::default();
        // (query keypoint, point x, similarity, source image)
        let rows = [
            (0, 0.0, 0.9, 0), // keypoint 0: one feature triangulated twice, 2 cm apart
            (0, 0.02, 0.95, 1),
            (1, 5.0, 0.8, 0), // keypoint 1: two tile instances 0.6 m apart
            (1, 5.6, 0.9, 2),
            (2, 9.0, 0.7, 3), // keypoint 2: a single match
        ];
        let mut query = Vec::new();
        for (a, x, sim, src) in rows {
            c.world.push(Point3::new(x, 0.0, 3.0));
            c.image.push([a as f64, 0.0]);
            c.similarity.push(sim);
            c.source.push(vec![src]);
            query.push(a);
        }
        let out = c.without_ambiguous(&query, 0.1);
        assert_eq!(out.world.len(), 2);
        assert_eq!(out.world[0].x, 0.02);
        assert_eq!(out.source[0], vec![0, 1]);
        assert_eq!(out.similarity[0], 0.95);
        assert_eq!(out.image[1], [2.0, 0.0]);
        assert_eq!(out.source[1], vec![3]);
    }
}
