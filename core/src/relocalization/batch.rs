//! Many queries: worker threads (one [`QueryNets`] each, as the networks need `&mut`) over
//! a list of photos, and the per-query CSV log.

use std::io::Write;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use super::camera::QueryCamera;
use super::prior::PositionPrior;
use super::queries::QuerySpec;
use super::relocalizer::{PhotoSkipped, QueryNets, QueryOutcome, Relocalizer};
use crate::features::ExtractorConfig;
use crate::io::write_atomic;
use crate::retrieval::GlobalNetConfig;
use crate::{Error, Result};

/// One query of a batch: the photo, its camera, an optional prior.
#[derive(Debug, Clone, PartialEq)]
pub struct BatchQuery {
    /// The photo.
    pub spec: QuerySpec,
    /// Its calibration.
    pub camera: QueryCamera,
    /// Optional position prior.
    pub prior: Option<PositionPrior>,
}

/// Localizes every query with `threads` workers, each with an extractor of `extractor` and,
/// for a map described by a network, that network (`global`); `progress` is called after each
/// query. The outcomes are in input order. A photo that cannot be read or does not fit its
/// camera is skipped with a warning naming it ([`QueryOutcome::skipped`]), as COLMAP skips an
/// image it cannot read.
///
/// # Errors
/// The first query failing for another reason (a network or OpenCV failure), or a model that
/// cannot be opened or is not the map's.
pub fn localize_all(
    relocalizer: &Relocalizer,
    extractor: &ExtractorConfig,
    global: Option<&GlobalNetConfig>,
    queries: &[BatchQuery],
    threads: usize,
    progress: &(dyn Fn(usize) + Sync),
) -> Result<Vec<QueryOutcome>> {
    let threads = threads.clamp(1, queries.len().max(1));
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<QueryOutcome>>> = Mutex::new(vec![None; queries.len()]);
    let failure: Mutex<Option<Error>> = Mutex::new(None);
    let mut workers = Vec::with_capacity(threads);
    for _ in 0..threads {
        let nets = QueryNets::open(extractor, global)?;
        relocalizer.check_nets(&nets)?;
        workers.push(nets);
    }
    std::thread::scope(|s| {
        for mut nets in workers {
            let (next, results, failure) = (&next, &results, &failure);
            s.spawn(move || loop {
                if failure.lock().map_or(true, |f| f.is_some()) {
                    return;
                }
                let k = next.fetch_add(1, Ordering::SeqCst);
                let Some(q) = queries.get(k) else { return };
                let r = relocalizer.localize_photo(
                    &mut nets,
                    &q.spec.path,
                    &q.camera,
                    q.prior.as_ref(),
                );
                let r = match r {
                    Err(e) => match PhotoSkipped::of(&e, &q.spec.path) {
                        Some(kind) => {
                            tracing::warn!("photo skipped: {e}");
                            Ok(QueryOutcome {
                                skipped: Some(kind),
                                ..QueryOutcome::default()
                            })
                        }
                        None => Err(e),
                    },
                    ok => ok,
                };
                match r {
                    Ok(o) => {
                        if let Ok(mut v) = results.lock() {
                            v[k] = Some(o);
                        }
                        progress(k);
                    }
                    Err(e) => {
                        if let Ok(mut f) = failure.lock() {
                            f.get_or_insert(e);
                        }
                        return;
                    }
                }
            });
        }
    });
    if let Some(e) = failure.into_inner().ok().flatten() {
        return Err(e);
    }
    results
        .into_inner()
        .map_err(|_| Error::Config("a localization worker panicked".into()))?
        .into_iter()
        .enumerate()
        .map(|(k, o)| {
            o.ok_or_else(|| Error::Config(format!("query {k} was not localized (worker failed)")))
        })
        .collect()
}

/// Header of the per-query log.
pub const LOG_HEADER: &str = "name,t,localized,inliers,x,y,z,cluster_image,cluster_size,\
retrieval_rank,support_image,support_distance_m,support_angle_deg,position_sigma_m,\
rejected_inliers,\
rejected_x,rejected_y,keypoints,prior_candidates,clusters_tried,features_ms,global_ms,\
retrieval_ms,matching_ms,pnp_ms,total_ms,skipped";

/// Writes the per-query CSV log ([`LOG_HEADER`]) atomically; `t` empty when unknown, pose
/// fields empty for an unlocalized query, `skipped` the [`PhotoSkipped`] name of a skipped one.
///
/// # Errors
/// I/O errors naming `path`; queries and outcomes of different lengths.
pub fn write_log(path: &Path, queries: &[BatchQuery], outcomes: &[QueryOutcome]) -> Result<()> {
    if queries.len() != outcomes.len() {
        return Err(Error::Config(format!(
            "{} queries but {} outcomes",
            queries.len(),
            outcomes.len()
        )));
    }
    let opt = |v: Option<String>| v.unwrap_or_default();
    write_atomic(path, |w| {
        writeln!(w, "{LOG_HEADER}").map_err(|e| Error::io(path, e))?;
        for (q, o) in queries.iter().zip(outcomes) {
            let p = o.pose.as_ref();
            let c = p.map(|p| p.centre());
            let rc = o.rejected.as_ref().map(|r| r.centre());
            let tm = &o.times;
            writeln!(
                w,
                "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:.2},{:.2},{:.2},{:.2},{:.2},{:.2},{}",
                q.spec.name.replace(',', "_"),
                opt(q.spec.t.map(|t| format!("{t:.6}"))),
                u8::from(p.is_some()),
                p.map_or(0, |p| p.inliers),
                opt(c.map(|c| format!("{:.4}", c.x))),
                opt(c.map(|c| format!("{:.4}", c.y))),
                opt(c.map(|c| format!("{:.4}", c.z))),
                opt(p.map(|p| p.cluster_image.to_string())),
                opt(p.map(|p| p.cluster_size.to_string())),
                opt(p.map(|p| p.retrieval_rank.to_string())),
                opt(p.map(|p| p.support_image.to_string())),
                opt(p.map(|p| format!("{:.3}", p.support_distance_m))),
                opt(p.map(|p| format!("{:.2}", p.support_angle_deg))),
                opt(p.and_then(|p| p.position_sigma_m).map(|s| format!("{s:.4}"))),
                o.rejected.as_ref().map_or(0, |r| r.inliers),
                opt(rc.map(|c| format!("{:.4}", c.x))),
                opt(rc.map(|c| format!("{:.4}", c.y))),
                o.keypoints,
                opt(o.prior_candidates.map(|n| n.to_string())),
                o.clusters.len(),
                tm.features_ms,
                tm.global_ms,
                tm.retrieval_ms,
                tm.matching_ms,
                tm.pnp_ms,
                tm.total_ms,
                o.skipped.map_or("", PhotoSkipped::name),
            )
            .map_err(|e| Error::io(path, e))?;
        }
        Ok(())
    })
}

/// Median and 90th percentile (nearest rank) of `values`; `(NaN, NaN)` when empty.
pub fn median_p90(values: &[f64]) -> (f64, f64) {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
    (at(0.5), at(0.9))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles() {
        let (m, p) = median_p90(&[5.0, 1.0, 3.0, 2.0, 4.0, 6.0, 7.0, 8.0, 9.0, 10.0]);
        assert_eq!((m, p), (5.0, 9.0));
        assert!(median_p90(&[]).0.is_nan());
    }
}
