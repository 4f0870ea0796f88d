//! Test fixture (never used by the product): a [`PhotoLocalizer`] that answers from a
//! simulated scenario's ground truth (`query/groundtruth.tum` phone poses, `phone_from_cam`,
//! the camera clock residual and the mean exposure of `scenario.json`), with seeded Gaussian
//! position noise, optional wrong answers, and an optional delay that makes results come back
//! late as a slow relocalizer's would.

#![allow(dead_code, clippy::unwrap_used)]

use std::path::Path;
use std::time::Duration;

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use reloc_pdr_core::live::{CameraPose, LocalizeAnswer, LocalizeJob, PhotoLocalizer};
use reloc_pdr_core::Result;

/// Ground truth of a scenario folder.
#[derive(Clone)]
pub struct Truth {
    /// (t, world_from_phone) at 100 Hz.
    pub poses: Vec<(f64, Isometry3<f64>)>,
    /// Phone-from-camera transform.
    pub phone_from_cam: Isometry3<f64>,
    /// Photo IMU time (images.csv t - clock_offset_s) to the time the photo shows.
    pub photo_time_shift: f64,
}

impl Truth {
    /// Reads `scenario.json` and `query/groundtruth.tum` of `dir`.
    pub fn read(dir: &Path) -> Self {
        let json: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("scenario.json")).unwrap())
                .unwrap();
        let pc = &json["phone_from_cam"];
        let r: Vec<f64> = pc["rotation"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|row| row.as_array().unwrap().iter().map(|v| v.as_f64().unwrap()))
            .collect();
        let t: Vec<f64> = pc["translation"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let rot = Rotation3::from_matrix_unchecked(Matrix3::from_row_slice(&r));
        let phone_from_cam = Isometry3::from_parts(
            Translation3::new(t[0], t[1], t[2]),
            UnitQuaternion::from_rotation_matrix(&rot),
        );
        let residual = json["camera_clock_residual_s"].as_f64().unwrap();
        let exposure = json["mean_exposure_s"].as_f64().unwrap();
        let text = std::fs::read_to_string(dir.join("query/groundtruth.tum")).unwrap();
        let poses = text
            .lines()
            .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
            .map(|l| {
                let v: Vec<f64> = l.split_whitespace().map(|x| x.parse().unwrap()).collect();
                let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                    v[7], v[4], v[5], v[6],
                ));
                (
                    v[0],
                    Isometry3::from_parts(Translation3::new(v[1], v[2], v[3]), q),
                )
            })
            .collect();
        Truth {
            poses,
            phone_from_cam,
            photo_time_shift: -residual + exposure / 2.0,
        }
    }

    /// World-from-phone at `t` (linear position, slerp rotation).
    pub fn phone_at(&self, t: f64) -> Isometry3<f64> {
        let i = self.poses.partition_point(|(pt, _)| *pt <= t);
        if i == 0 {
            return self.poses[0].1;
        }
        if i >= self.poses.len() {
            return self.poses[self.poses.len() - 1].1;
        }
        let (ta, a) = self.poses[i - 1];
        let (tb, b) = self.poses[i];
        let u = (t - ta) / (tb - ta);
        let p = a.translation.vector.lerp(&b.translation.vector, u);
        let q = a.rotation.slerp(&b.rotation, u);
        Isometry3::from_parts(Translation3::from(p), q)
    }

    /// The camera pose a perfect relocalizer returns for a photo at pipeline time `t`.
    pub fn camera_at(&self, t: f64) -> Isometry3<f64> {
        self.phone_at(t + self.photo_time_shift) * self.phone_from_cam
    }
}

/// The fixture localizer.
pub struct TruthLocalizer {
    pub truth: Truth,
    /// Position noise, metres (per horizontal axis).
    pub sigma_m: f64,
    /// Every n-th photo (by index) answers a place this far off along +x (0: never).
    pub wrong_every: usize,
    /// How far off the wrong answers are, metres.
    pub wrong_offset_m: f64,
    /// Sleep per photo.
    pub delay: Duration,
    /// Inliers reported.
    pub inliers: u32,
}

/// Deterministic standard normal from an index (splitmix64 + Box-Muller).
pub fn normal(seed: u64) -> f64 {
    fn mix(mut z: u64) -> u64 {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    let u1 = ((mix(seed) >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    let u2 = ((mix(seed ^ 0xDEAD_BEEF) >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}

impl PhotoLocalizer for TruthLocalizer {
    fn localize(&mut self, job: &LocalizeJob) -> Result<LocalizeAnswer> {
        if !self.delay.is_zero() {
            std::thread::sleep(self.delay);
        }
        let mut pose = self.truth.camera_at(job.photo.t);
        let k = job.photo.index as u64;
        pose.translation.vector += Vector3::new(
            self.sigma_m * normal(2 * k),
            self.sigma_m * normal(2 * k + 1),
            0.0,
        );
        if self.wrong_every > 0 && job.photo.index.is_multiple_of(self.wrong_every) {
            pose.translation.vector.x += self.wrong_offset_m;
        }
        Ok(LocalizeAnswer {
            pose: Some(CameraPose {
                world_from_cam: pose,
                inliers: self.inliers,
                position_sigma_m: None,
            }),
            stages: vec![("truth".into(), 0.0)],
        })
    }

    fn name(&self) -> &str {
        "ground truth (test fixture)"
    }
}
