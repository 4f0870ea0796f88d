//! Relocalization recall: the position and rotation error of each localized query against
//! ground truth, and the fraction of all queries within (0.25 m, 2°), (0.5 m, 5°), (5 m, 10°),
//! as the visual localization benchmarks report it. A localized query more than 5 m off counts
//! as a *wrong place* (the perceptual-aliasing failure the corridor provokes).
//!
//! Ground truth: `simulate`'s phone trajectory (`query/groundtruth.tum`, IMU clock) at each
//! photo's time (`images.csv t − clock_offset_s` of `camera.json`), composed with
//! `phone_from_cam` of `scenario.json`; or the image poses of a COLMAP model (optionally moved
//! into the map frame by a similarity, e.g. the map's `world_from_colmap`). The photo shows the
//! scene at mid-exposure (2-20 ms after the timestamp) and the camera clock has an unknown
//! residual of a few ms: at walking speed both are millimetres.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::Serialize;

use reloc_pdr_core::geometry::{umeyama, Similarity};
use reloc_pdr_core::relocalization::{read_clock_offset, read_query_list, LocalizedImage};
use reloc_pdr_core::stats::median;
use reloc_pdr_core::trajectory::{read_tum, TumPose};

use crate::error::{EvalError, Result};

/// The benchmark thresholds: (metres, degrees).
pub const THRESHOLDS: [(f64, f64); 3] = [(0.25, 2.0), (0.5, 5.0), (5.0, 10.0)];

/// A localized query farther than this from the truth is at a wrong place, metres.
pub const WRONG_PLACE_M: f64 = 5.0;

/// The error of one localized query.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PoseError {
    /// Image name.
    pub name: String,
    /// Camera centre error, metres.
    pub position_m: f64,
    /// Rotation error (angle of `R_est R_true^T`), degrees.
    pub rotation_deg: f64,
}

/// Recall figures of one results file.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RecallReport {
    /// Queries with ground truth (the denominator).
    pub queries: usize,
    /// Of those, localized.
    pub localized: usize,
    /// `(metres, degrees, fraction of queries)` per threshold.
    pub recall: Vec<(f64, f64, f64)>,
    /// Localized queries more than [`WRONG_PLACE_M`] off.
    pub wrong_place: usize,
    /// Median position error of the localized queries, metres.
    pub median_position_m: f64,
    /// Median rotation error of the localized queries, degrees.
    pub median_rotation_deg: f64,
    /// Per localized query.
    pub errors: Vec<PoseError>,
}

/// Camera centre and world-from-camera rotation of a `cam_from_world` pose, moved by `align`.
fn centre_and_rotation(
    cam_from_world: &Isometry3<f64>,
    align: Option<&Similarity>,
) -> (Vector3<f64>, Matrix3<f64>) {
    let world_from_cam = cam_from_world.inverse();
    let c = world_from_cam.translation.vector;
    let r = *world_from_cam.rotation.to_rotation_matrix().matrix();
    match align {
        Some(s) => (s.apply(&c), s.rotation * r),
        None => (c, r),
    }
}

/// Errors of the results against ground truth (`cam_from_world` by name); results without
/// ground truth are skipped. `align` maps the results' frame onto the truth's.
pub fn pose_errors(
    results: &[LocalizedImage],
    truth: &HashMap<String, Isometry3<f64>>,
    align: Option<&Similarity>,
) -> Vec<PoseError> {
    results
        .iter()
        .filter_map(|r| {
            let gt = truth.get(&r.name)?;
            let (c, rot) = centre_and_rotation(&r.cam_from_world, align);
            let (gc, grot) = centre_and_rotation(gt, None);
            let d = Rotation3::from_matrix_unchecked(rot * grot.transpose());
            Some(PoseError {
                name: r.name.clone(),
                position_m: (c - gc).norm(),
                rotation_deg: d.angle().to_degrees(),
            })
        })
        .collect()
}

/// The names of `results` that have no ground truth, in results order: spelt otherwise than
/// in the truth (another folder prefix), or photos the truth does not hold.
pub fn names_without_truth<'a>(
    results: &'a [LocalizedImage],
    truth: &HashMap<String, Isometry3<f64>>,
) -> Vec<&'a str> {
    results
        .iter()
        .filter(|r| !truth.contains_key(&r.name))
        .map(|r| r.name.as_str())
        .collect()
}

/// Recall over `queries` queries (every query with ground truth, localized or not).
pub fn recall(errors: Vec<PoseError>, queries: usize) -> RecallReport {
    let n = queries.max(1) as f64;
    let recall = THRESHOLDS
        .iter()
        .map(|&(m, d)| {
            let k = errors
                .iter()
                .filter(|e| e.position_m <= m && e.rotation_deg <= d)
                .count();
            (m, d, k as f64 / n)
        })
        .collect();
    let mut p: Vec<f64> = errors.iter().map(|e| e.position_m).collect();
    let mut r: Vec<f64> = errors.iter().map(|e| e.rotation_deg).collect();
    RecallReport {
        queries,
        localized: errors.len(),
        recall,
        wrong_place: errors
            .iter()
            .filter(|e| e.position_m > WRONG_PLACE_M)
            .count(),
        median_position_m: median(&mut p),
        median_rotation_deg: median(&mut r),
        errors,
    }
}

/// The pose of a TUM trajectory at `t` (linear position, slerp rotation); `None` outside it.
pub fn interpolate(tum: &[TumPose], t: f64) -> Option<Isometry3<f64>> {
    let k = tum.partition_point(|p| p.t <= t);
    if k == 0 || k > tum.len() {
        return None;
    }
    let a = &tum[k - 1];
    if k == tum.len() {
        return ((t - a.t).abs() < 1e-9)
            .then(|| Isometry3::from_parts(Translation3::from(a.position), a.rotation));
    }
    let b = &tum[k];
    let s = (t - a.t) / (b.t - a.t);
    let pos = a.position + (b.position - a.position) * s;
    let rot = a.rotation.slerp(&b.rotation, s);
    Some(Isometry3::from_parts(Translation3::from(pos), rot))
}

fn rigid_from_json(v: &serde_json::Value, path: &Path, field: &str) -> Result<Isometry3<f64>> {
    let bad = |m: &str| EvalError::Json {
        path: path.to_path_buf(),
        field: field.into(),
        message: m.into(),
    };
    let o = v.get(field).ok_or_else(|| bad("missing"))?;
    let rows: [[f64; 3]; 3] =
        serde_json::from_value(o.get("rotation").cloned().unwrap_or_default())
            .map_err(|e| bad(&format!("rotation: {e}")))?;
    let t: [f64; 3] = serde_json::from_value(o.get("translation").cloned().unwrap_or_default())
        .map_err(|e| bad(&format!("translation: {e}")))?;
    let m = Matrix3::from_fn(|r, c| rows[r][c]);
    if ((m * m.transpose()) - Matrix3::identity()).norm() > 1e-6 {
        return Err(bad("rotation is not orthonormal"));
    }
    Ok(Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m)),
    ))
}

/// Ground truth of a simulated scenario's query photos, by the names of `images.csv`:
/// `cam_from_world` of `world_from_phone(t − clock_offset) · phone_from_cam`. `camera_json`
/// defaults to `camera.json` beside `images.csv` (an offset of 0 when absent, as in scenarios
/// from before the camera stream).
///
/// # Errors
/// Unreadable or malformed files.
pub fn simulation_truth(
    images_csv: &Path,
    tum: &Path,
    scenario_json: &Path,
    camera_json: Option<&Path>,
) -> Result<HashMap<String, Isometry3<f64>>> {
    let list = read_query_list(images_csv, None)?;
    let beside = images_csv.with_file_name("camera.json");
    let offset = match camera_json {
        Some(p) => read_clock_offset(p)?,
        None if beside.is_file() => read_clock_offset(&beside)?,
        None => 0.0,
    };
    let traj = read_tum(tum)?;
    let text = reloc_pdr_core::io::read_text(scenario_json)?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| EvalError::Json {
        path: scenario_json.to_path_buf(),
        field: "(file)".into(),
        message: e.to_string(),
    })?;
    let phone_from_cam = rigid_from_json(&v, scenario_json, "phone_from_cam")?;
    let mut out = HashMap::new();
    for q in list {
        let Some(t) = q.t else { continue };
        if let Some(world_from_phone) = interpolate(&traj, t - offset) {
            out.insert(q.name, (world_from_phone * phone_from_cam).inverse());
        }
    }
    if out.is_empty() {
        return Err(EvalError::Config(format!(
            "no photo of {} falls within the trajectory {}",
            images_csv.display(),
            tum.display()
        )));
    }
    Ok(out)
}

/// Ground truth from a COLMAP model's image poses, moved into another frame by `world_from_model`
/// (e.g. a map's `world_from_colmap`); keyed by image name.
///
/// # Errors
/// An unreadable model.
pub fn colmap_truth(
    dir: &Path,
    world_from_model: Option<&Similarity>,
) -> Result<HashMap<String, Isometry3<f64>>> {
    let model = reloc_pdr_maps::colmap::read_model(dir)?;
    Ok(model
        .images
        .values()
        .map(|im| {
            let pose = match world_from_model {
                None => im.cam_from_world,
                Some(s) => {
                    let wfc = im.cam_from_world.inverse();
                    let c = s.apply(&wfc.translation.vector);
                    let r = s.rotation * wfc.rotation.to_rotation_matrix().matrix();
                    Isometry3::from_parts(
                        Translation3::from(c),
                        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
                    )
                    .inverse()
                }
            };
            (im.name.clone(), pose)
        })
        .collect())
}

/// The similarity from the map frame onto the simulated world, fitted (Umeyama, with scale) on
/// the database camera centres (of `cam_from_world` poses) against `mapping/groundtruth.tum` (row k = the k-th image in
/// name order). For maps whose frame is not yet the world's (no tags, or a tag scale still
/// off): it is fitted on the map, never on the queries.
///
/// # Errors
/// Different counts, a degenerate fit.
pub fn map_to_world(
    db_poses: &[(String, Isometry3<f64>)],
    mapping_tum: &Path,
) -> Result<Similarity> {
    let gt = read_tum(mapping_tum)?;
    let mut db: Vec<(&String, Point3<f64>)> = db_poses
        .iter()
        .map(|(n, p)| (n, p.inverse() * Point3::origin()))
        .collect();
    db.sort_by(|a, b| a.0.cmp(b.0));
    if db.len() != gt.len() {
        return Err(EvalError::Config(format!(
            "{} database images but {} poses in {}",
            db.len(),
            gt.len(),
            mapping_tum.display()
        )));
    }
    let src: Vec<Vector3<f64>> = db.iter().map(|d| d.1.coords).collect();
    let dst: Vec<Vector3<f64>> = gt.iter().map(|p| p.position).collect();
    umeyama(&src, &dst, 3, true).map_err(|m| EvalError::Config(format!("map-to-world fit: {m}")))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    fn pose(x: f64, yaw: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(x, 0.0, 0.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        )
        .inverse()
    }

    #[test]
    fn recall_counts_thresholds_and_wrong_places() {
        let truth: HashMap<String, Isometry3<f64>> = (0..4)
            .map(|i| (format!("{i}"), pose(i as f64, 0.0)))
            .collect();
        let res = vec![
            LocalizedImage {
                name: "0".into(),
                cam_from_world: pose(0.1, 0.01),
            },
            LocalizedImage {
                name: "1".into(),
                cam_from_world: pose(1.4, 0.06),
            },
            LocalizedImage {
                name: "2".into(),
                cam_from_world: pose(12.0, 0.0),
            },
            LocalizedImage {
                name: "x".into(),
                cam_from_world: pose(0.0, 0.0),
            },
        ];
        let e = pose_errors(&res, &truth, None);
        assert_eq!(e.len(), 3);
        assert_eq!(names_without_truth(&res, &truth), ["x"]);
        assert!((e[1].position_m - 0.4).abs() < 1e-9);
        assert!((e[1].rotation_deg - 0.06f64.to_degrees()).abs() < 1e-6);
        let r = recall(e, truth.len());
        assert_eq!(r.localized, 3);
        assert_eq!(r.wrong_place, 1);
        assert_eq!(r.recall[0].2, 0.25);
        assert_eq!(r.recall[1].2, 0.5);
        assert_eq!(r.recall[2].2, 0.5);
        // An alignment moves the estimates.
        let s = Similarity::new(1.0, Rotation3::identity(), Vector3::new(-0.1, 0.0, 0.0));
        let e = pose_errors(&res[..1], &truth, Some(&s));
        assert!(e[0].position_m < 1e-9);
    }

    #[test]
    fn interpolation_between_samples() {
        let tum = vec![
            TumPose {
                t: 0.0,
                position: Vector3::zeros(),
                rotation: UnitQuaternion::identity(),
            },
            TumPose {
                t: 1.0,
                position: Vector3::new(2.0, 0.0, 0.0),
                rotation: UnitQuaternion::from_euler_angles(0.0, 0.0, 1.0),
            },
        ];
        let p = interpolate(&tum, 0.25).unwrap();
        assert!((p.translation.vector.x - 0.5).abs() < 1e-12);
        assert!((p.rotation.angle() - 0.25).abs() < 1e-12);
        assert!(interpolate(&tum, -0.1).is_none());
        assert!(interpolate(&tum, 1.1).is_none());
        assert!(interpolate(&tum, 1.0).is_some());
    }
}
