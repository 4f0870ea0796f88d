//! Files of a live run: the observations CSV of every fix given to the fusion (accepted by it
//! or not; the format of [`crate::fusion::observations`], so `run --observations` replays the
//! same fusion), and a per-photo log.

use std::io::Write;
use std::path::Path;

use super::pipeline::JobRecord;
use crate::fusion::observations::{sigma_field, OBSERVATIONS_HEADER};
use crate::io::write_atomic;
use crate::{Error, Result};

/// Header of the per-photo log.
pub const JOBS_HEADER: &str = "step,step_t,photo,photo_t,file,localized,inliers,x,y,z,fix_t,fix_x,fix_y,prior_x,prior_y,prior_radius,latency_ms,queued_ms,worker,stages";

/// Writes one observations row per fix (time and position as given to the fusion, height and
/// rotation of the relocalized camera), in time order, atomically.
///
/// # Errors
/// I/O errors naming `path`.
pub fn write_fix_observations(path: &Path, jobs: &[JobRecord]) -> Result<()> {
    let mut rows: Vec<(f64, String)> = jobs
        .iter()
        .filter_map(|j| {
            let (pose, fix) = (j.pose?, j.fix?);
            let z = pose.world_from_cam.translation.vector.z;
            let q = pose.rotation();
            let q = q.quaternion();
            Some((
                fix.t,
                format!(
                    "{},{},{},{},{},{},{},{},{},{}",
                    fix.t,
                    fix.x,
                    fix.y,
                    z,
                    q.w,
                    q.i,
                    q.j,
                    q.k,
                    fix.inliers,
                    sigma_field(fix.position_sigma_m)
                ),
            ))
        })
        .collect();
    rows.sort_by(|a, b| a.0.total_cmp(&b.0));
    write_atomic(path, |w| {
        writeln!(w, "{}", OBSERVATIONS_HEADER.join(",")).map_err(|e| Error::io(path, e))?;
        for (_, r) in &rows {
            writeln!(w, "{r}").map_err(|e| Error::io(path, e))?;
        }
        Ok(())
    })
}

/// Writes the per-photo log ([`JOBS_HEADER`]; empty fields when not applicable; `stages` as
/// `name=ms` joined by `;`), atomically.
///
/// # Errors
/// I/O errors naming `path`.
pub fn write_jobs_log(path: &Path, jobs: &[JobRecord]) -> Result<()> {
    fn opt(v: Option<f64>) -> String {
        v.map(|x| format!("{x}")).unwrap_or_default()
    }
    write_atomic(path, |w| {
        writeln!(w, "{JOBS_HEADER}").map_err(|e| Error::io(path, e))?;
        for j in jobs {
            let c = j.pose.map(|p| p.world_from_cam.translation.vector);
            let stages: Vec<String> = j
                .stages
                .iter()
                .map(|(n, ms)| format!("{n}={ms:.3}"))
                .collect();
            let file = j.photo.path.display().to_string().replace(',', "_");
            writeln!(
                w,
                "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{:.3},{:.3},{},{}",
                j.step,
                j.step_t,
                j.photo.index,
                j.photo.t,
                file,
                u8::from(j.pose.is_some()),
                j.pose.map(|p| p.inliers.to_string()).unwrap_or_default(),
                opt(c.map(|c| c.x)),
                opt(c.map(|c| c.y)),
                opt(c.map(|c| c.z)),
                opt(j.fix.map(|f| f.t)),
                opt(j.fix.map(|f| f.x)),
                opt(j.fix.map(|f| f.y)),
                opt(j.prior.map(|p| p.x)),
                opt(j.prior.map(|p| p.y)),
                opt(j.prior.map(|p| p.radius)),
                j.latency_s * 1e3,
                j.queued_s * 1e3,
                j.worker,
                stages.join(";")
            )
            .map_err(|e| Error::io(path, e))?;
        }
        Ok(())
    })
}
