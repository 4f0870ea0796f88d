//! The product's [`PhotoLocalizer`]: the shared [`Relocalizer`] of a map with this worker's own
//! networks ([`QueryNets`]) and the photos' camera.

use std::sync::Arc;

use super::localizer::{CameraPose, LocalizeAnswer, LocalizeJob, PhotoLocalizer};
use crate::features::ExtractorConfig;
use crate::relocalization::{PositionPrior, QueryCamera, QueryNets, QueryOutcome, Relocalizer};
use crate::retrieval::GlobalNetConfig;
use crate::Result;

/// One worker's relocalizer.
pub struct MapLocalizer {
    reloc: Arc<Relocalizer>,
    nets: QueryNets,
    camera: QueryCamera,
}

impl MapLocalizer {
    /// A worker over `reloc` with its own networks; refuses networks that are not the map's.
    ///
    /// # Errors
    /// [`crate::Error::Config`] for another feature or global model.
    pub fn new(reloc: Arc<Relocalizer>, nets: QueryNets, camera: QueryCamera) -> Result<Self> {
        reloc.check_nets(&nets)?;
        camera.validate()?;
        Ok(MapLocalizer {
            reloc,
            nets,
            camera,
        })
    }

    /// `n` workers over `reloc`, each with an extractor of `config` (the map's model) and, for
    /// a map described by a network, that network (`global`).
    ///
    /// # Errors
    /// A model that cannot be loaded or is not the map's.
    pub fn workers(
        reloc: &Arc<Relocalizer>,
        config: &ExtractorConfig,
        global: Option<&GlobalNetConfig>,
        camera: &QueryCamera,
        n: usize,
    ) -> Result<Vec<Self>> {
        (0..n)
            .map(|_| Self::new(Arc::clone(reloc), QueryNets::open(config, global)?, *camera))
            .collect()
    }
}

/// Stage times of an outcome as `(name, ms)`.
pub fn stage_list(o: &QueryOutcome) -> Vec<(String, f64)> {
    let t = &o.times;
    [
        ("features", t.features_ms),
        ("global", t.global_ms),
        ("retrieval", t.retrieval_ms),
        ("matching", t.matching_ms),
        ("pnp", t.pnp_ms),
        ("total", t.total_ms),
    ]
    .into_iter()
    .map(|(n, v)| (n.to_owned(), v))
    .collect()
}

impl PhotoLocalizer for MapLocalizer {
    fn localize(&mut self, job: &LocalizeJob) -> Result<LocalizeAnswer> {
        let prior = job.prior.map(|p| PositionPrior {
            x: p.x,
            y: p.y,
            radius: p.radius,
        });
        let out = self.reloc.localize_photo(
            &mut self.nets,
            &job.photo.path,
            &self.camera,
            prior.as_ref(),
        )?;
        let pose = out.pose.as_ref().map(|p| CameraPose {
            world_from_cam: p.cam_from_world.inverse(),
            inliers: p.inliers,
            position_sigma_m: p.position_sigma_m,
        });
        Ok(LocalizeAnswer {
            pose,
            stages: stage_list(&out),
        })
    }

    fn name(&self) -> &str {
        "map relocalizer"
    }
}
