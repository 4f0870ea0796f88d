//! Tunables of the fusion (the `[fusion]` section of the TOML config).
//!
//! Noise laws (documented here once, used by every method):
//! - ReLoc fix position sigma, the same in map x and y: for a fix that carries the PnP
//!   geometry's own sigma `s` (`Fix::position_sigma_m`, from `relocalization::uncertainty`),
//!   `sigma = hypot(geometry_sigma_scale * s, map_sigma_m)`: the first-order covariance only
//!   holds the pixel noise, so it is inflated for the errors of the map's points that project
//!   the same way, and a floor stands for what all fixes of a map share (its triangulation and
//!   scale). A fix without it (synthetic streams, fixes from markers, older observation files)
//!   follows the inlier law `sigma(n) = fix_sigma_m * sqrt(fix_reference_inliers / n)` for `n`
//!   PnP inliers (information growing linearly with the inlier count). The walking-direction
//!   sigma of every fix follows the inlier law from `yaw_sigma_rad`: it is dominated by how the
//!   phone is held, not by PnP.
//! - PDR step: along-track and cross-track sigmas per step, rotated by the step's map heading
//!   `phi`. The paper model uses the map-frame diagonal of that covariance,
//!   `sx^2 = sa^2 cos^2 phi + sc^2 sin^2 phi`, `sy^2 = sa^2 sin^2 phi + sc^2 cos^2 phi`, so that
//!   its factors are exactly expressible as the factor log's `between2` rows (equal to the full
//!   rotated covariance when `sa == sc`, the default); the heading model whitens in the along/cross
//!   frame exactly.
//! - DW-PDR/vision weight of a fix: `w(n) = n / (n + dw_half_weight_inliers)` (0.5 at that many
//!   inliers, increasing towards 1).

use serde::{Deserialize, Serialize};

use super::observations::Fix;
use super::robust::{Kernel, KernelKind, TUKEY_DEFAULT_C};
use super::smoother::SmootherConfig;
use crate::{Error, Result};

/// The graph model of `ours`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FusionModel {
    /// The paper: 2-D position per step (eq. 8-11).
    Paper,
    /// Position plus a random-walk heading offset per step, with yaw factors.
    Heading,
}

impl std::str::FromStr for FusionModel {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        match s {
            "paper" => Ok(FusionModel::Paper),
            "heading" => Ok(FusionModel::Heading),
            o => Err(format!("`{o}` is not one of paper|heading")),
        }
    }
}

/// Fusion configuration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FusionConfig {
    /// Graph model used by `--method ours`.
    pub model: FusionModel,
    /// A fix is reliable (used) when its inlier count is strictly greater than this (paper: 25).
    pub min_inliers: u32,
    /// Position sigma of a fix with `fix_reference_inliers` inliers, metres.
    pub fix_sigma_m: f64,
    /// Inlier count at which a fix has `fix_sigma_m` / `yaw_sigma_rad`.
    pub fix_reference_inliers: f64,
    /// Use a fix's own PnP sigma when it has one (false: the inlier law for every fix).
    pub use_fix_geometry: bool,
    /// Factor on a fix's PnP sigma (the map points' errors it does not hold).
    pub geometry_sigma_scale: f64,
    /// Floor of the position sigma of a fix with a PnP sigma: what all fixes of one map share,
    /// metres.
    pub map_sigma_m: f64,
    /// Robust kernel on ReLoc factors (`none|tukey|huber|cauchy`).
    pub kernel: KernelKind,
    /// Kernel constant on the whitened residual (GTSAM's Tukey default 4.685).
    pub kernel_c: f64,
    /// A fix farther than this from every step (in time) is dropped, seconds.
    pub max_fix_interval_s: f64,
    /// Walking direction = camera yaw + this offset (the phone's mounting), radians.
    pub mount_offset_rad: f64,
    /// Paper model: PDR along-track sigma per step, metres (covers the uncorrected heading
    /// drift too).
    pub pdr_sigma_along_m: f64,
    /// Paper model: PDR cross-track sigma per step, metres.
    pub pdr_sigma_cross_m: f64,
    /// Heading model: PDR along-track sigma per step, metres.
    pub heading_sigma_along_m: f64,
    /// Heading model: PDR cross-track sigma per step, metres.
    pub heading_sigma_cross_m: f64,
    /// Heading model: two steps further apart in time than this have a standstill between
    /// them, seconds.
    pub standstill_s: f64,
    /// Heading model: along-track sigma of the steps at the ends of a walking bout (the last
    /// step before a standstill and the first one after it), metres. Weinberg's length does not
    /// hold there: the body moves part of a step, or nothing when the step is the weight shift
    /// of setting off.
    pub bout_end_sigma_m: f64,
    /// Heading model: random-walk sigma of the heading offset per step, radians.
    pub offset_sigma_rad: f64,
    /// Heading model: walking-direction sigma of a fix at `fix_reference_inliers`, radians.
    pub yaw_sigma_rad: f64,
    /// Heading model: add a yaw factor from each reliable fix (false: positions only).
    pub use_fix_yaw: bool,
    /// DW-PDR/vision: inlier count at which the fix weight is 0.5.
    pub dw_half_weight_inliers: f64,
    /// Heading model: prior sigma of the step-length scale at the frame start (the calibrated
    /// K is trusted to this fraction).
    pub scale_prior_sigma: f64,
    /// Heading model: random-walk sigma of the step-length scale per step.
    pub scale_sigma_per_step: f64,
    /// Heading model: prior sigma of the offset rate (the gyro's residual z bias that PDR
    /// integrates into its heading) at the frame start, rad/s.
    pub rate_prior_sigma_rad_s: f64,
    /// Heading model: random-walk sigma of the offset rate per step (bias instability), rad/s.
    pub rate_sigma_per_step: f64,
    /// Frame start: the map frame is settled once this many fixes agree on it (before that it
    /// is re-fitted, and the graph rebuilt, at every new fix).
    pub frame_fixes: usize,
    /// Frame start: after this many fixes, two agreeing fixes settle the frame (after four times
    /// this many, the best fit does).
    pub frame_max_fixes: usize,
    /// Frame start: a fix's yaw supports a rotation within this angle, radians.
    pub frame_yaw_tolerance_rad: f64,
    /// Frame start: two fixes give a rotation candidate when PDR moved at least this far
    /// between them, metres.
    pub frame_min_pair_m: f64,
    /// Frame start: position tolerance of a fix grows by this fraction of its PDR distance from
    /// the centroid of the start fixes (heading and step-length errors).
    pub frame_drift_fraction: f64,
    /// Frame start: sigma of the weak position prior that anchors the graph where the fitted
    /// frame puts the first agreeing fix, metres (the fixes themselves do the rest).
    pub anchor_sigma_m: f64,
    /// Heading model: sigma of the offset prior at the anchor, radians.
    pub offset_prior_sigma_rad: f64,
    /// Innovation gate: a new fix is admitted when its innovation, whitened by the estimate's
    /// marginal covariance plus the fix's own, is at most this many sigmas.
    pub gate_sigmas: f64,
    /// Re-acquisition: this many consecutive gate-rejected fixes that agree with each other and
    /// with the PDR motion between them are admitted together ...
    pub consensus_fixes: usize,
    /// ... when their common offset from the estimate is within this many sigmas of the
    /// estimate's marginal plus the fixes' own (a consistent wrong place farther than this
    /// from a confident estimate stays out).
    pub consensus_gate_sigmas: f64,
    /// Re-acquisition: agreement tolerance grows by this fraction of the PDR distance between
    /// two candidate fixes.
    pub consensus_drift_fraction: f64,
    /// Incremental solver settings.
    pub smoother: SmootherConfig,
}

impl Default for FusionConfig {
    /// The paper's choices (inliers > 25, Tukey 4.685) with noise levels for a handheld phone:
    /// fixes of 0.5 m at 100 inliers; PDR steps of 0.25 m in the paper model (whose increments
    /// carry the heading drift) and 0.1 m in the heading model (which estimates it, with a
    /// 0.005 rad per step random walk of the offset). Tuned on the synthetic streams of
    /// [`super::synthetic`] (2% PDR drift, fixes every 3 steps). The offset rate (residual gyro
    /// bias, prior 0.01 rad/s = 0.57 deg/s, random walk 5e-5 rad/s per step) and the consensus
    /// gate (5 sigmas) were set on the three shared humolire walks of user 1 (training
    /// figures): the figures there change by at most 15 mm between a rate prior of 0.003 and
    /// 0.03 rad/s or a rate walk of 1e-5 and 2e-4 rad/s; a consensus gate of 6 or more admits a
    /// twin place 10 m off after the outage of figure 3, 3.5 to 5 does not.
    fn default() -> Self {
        FusionConfig {
            model: FusionModel::Heading,
            min_inliers: 25,
            fix_sigma_m: 0.5,
            fix_reference_inliers: 100.0,
            use_fix_geometry: true,
            geometry_sigma_scale: GEOMETRY_SIGMA_SCALE,
            map_sigma_m: MAP_SIGMA_M,
            kernel: KernelKind::Tukey,
            kernel_c: TUKEY_DEFAULT_C,
            max_fix_interval_s: 1.0,
            mount_offset_rad: 0.0,
            pdr_sigma_along_m: 0.25,
            pdr_sigma_cross_m: 0.25,
            heading_sigma_along_m: 0.1,
            heading_sigma_cross_m: 0.1,
            standstill_s: crate::trajectory::STANDSTILL_S,
            bout_end_sigma_m: BOUT_END_SIGMA_M,
            offset_sigma_rad: 0.005,
            yaw_sigma_rad: 0.1,
            use_fix_yaw: true,
            dw_half_weight_inliers: 100.0,
            scale_prior_sigma: 0.1,
            scale_sigma_per_step: 0.002,
            rate_prior_sigma_rad_s: 0.01,
            rate_sigma_per_step: 5e-5,
            frame_fixes: 3,
            frame_max_fixes: 6,
            frame_yaw_tolerance_rad: 0.35,
            frame_min_pair_m: 4.0,
            frame_drift_fraction: 0.1,
            anchor_sigma_m: 10.0,
            offset_prior_sigma_rad: 0.3,
            gate_sigmas: 3.5,
            consensus_fixes: 3,
            consensus_gate_sigmas: 5.0,
            consensus_drift_fraction: 0.15,
            smoother: SmootherConfig::default(),
        }
    }
}

impl FusionConfig {
    /// Checks every value.
    ///
    /// # Errors
    /// [`Error::Config`] naming the bad value.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("fix_sigma_m", self.fix_sigma_m),
            ("fix_reference_inliers", self.fix_reference_inliers),
            ("geometry_sigma_scale", self.geometry_sigma_scale),
            ("map_sigma_m", self.map_sigma_m),
            ("max_fix_interval_s", self.max_fix_interval_s),
            ("pdr_sigma_along_m", self.pdr_sigma_along_m),
            ("pdr_sigma_cross_m", self.pdr_sigma_cross_m),
            ("heading_sigma_along_m", self.heading_sigma_along_m),
            ("heading_sigma_cross_m", self.heading_sigma_cross_m),
            ("standstill_s", self.standstill_s),
            ("bout_end_sigma_m", self.bout_end_sigma_m),
            ("offset_sigma_rad", self.offset_sigma_rad),
            ("yaw_sigma_rad", self.yaw_sigma_rad),
            ("dw_half_weight_inliers", self.dw_half_weight_inliers),
            ("scale_prior_sigma", self.scale_prior_sigma),
            ("scale_sigma_per_step", self.scale_sigma_per_step),
            ("rate_prior_sigma_rad_s", self.rate_prior_sigma_rad_s),
            ("rate_sigma_per_step", self.rate_sigma_per_step),
            ("frame_yaw_tolerance_rad", self.frame_yaw_tolerance_rad),
            ("frame_min_pair_m", self.frame_min_pair_m),
            ("frame_drift_fraction", self.frame_drift_fraction),
            ("anchor_sigma_m", self.anchor_sigma_m),
            ("offset_prior_sigma_rad", self.offset_prior_sigma_rad),
            ("gate_sigmas", self.gate_sigmas),
            ("consensus_gate_sigmas", self.consensus_gate_sigmas),
            ("consensus_drift_fraction", self.consensus_drift_fraction),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::Config(format!(
                    "fusion.{name} must be positive and finite, got {v}"
                )));
            }
        }
        for (name, v, min) in [
            ("frame_fixes", self.frame_fixes, 1),
            ("frame_max_fixes", self.frame_max_fixes, 1),
            ("consensus_fixes", self.consensus_fixes, 2),
        ] {
            if v < min {
                return Err(Error::Config(format!(
                    "fusion.{name} must be >= {min}, got {v}"
                )));
            }
        }
        if self.frame_max_fixes < self.frame_fixes {
            return Err(Error::Config(
                "fusion.frame_max_fixes must be >= fusion.frame_fixes".into(),
            ));
        }
        if !self.mount_offset_rad.is_finite() {
            return Err(Error::Config(
                "fusion.mount_offset_rad must be finite".into(),
            ));
        }
        self.robust_kernel().validate()?;
        self.smoother.validate()
    }

    /// The kernel of ReLoc factors.
    pub fn robust_kernel(&self) -> Kernel {
        Kernel {
            kind: self.kernel,
            c: if self.kernel == KernelKind::None {
                0.0
            } else {
                self.kernel_c
            },
        }
    }

    /// True when a fix with `inliers` is used (paper: more than 25).
    pub fn is_reliable(&self, inliers: u32) -> bool {
        inliers > self.min_inliers
    }

    /// Scale of the sigmas of a fix with `inliers`: `sqrt(reference / n)`.
    pub fn fix_sigma_scale(&self, inliers: u32) -> f64 {
        (self.fix_reference_inliers / f64::from(inliers.max(1))).sqrt()
    }

    /// Position sigma of a fix by the inlier law, metres.
    pub fn fix_sigma(&self, inliers: u32) -> f64 {
        self.fix_sigma_m * self.fix_sigma_scale(inliers)
    }

    /// Position sigma of `fix`, metres: from its PnP sigma when it has one (and
    /// `use_fix_geometry`), else by the inlier law (see the module docs).
    pub fn fix_position_sigma(&self, fix: &Fix) -> f64 {
        match fix.position_sigma_m {
            Some(s) if self.use_fix_geometry => {
                (self.geometry_sigma_scale * s).hypot(self.map_sigma_m)
            }
            _ => self.fix_sigma(fix.inliers),
        }
    }

    /// Walking-direction sigma of a fix, radians.
    pub fn yaw_sigma(&self, inliers: u32) -> f64 {
        self.yaw_sigma_rad * self.fix_sigma_scale(inliers)
    }

    /// DW-PDR/vision weight of a fix.
    pub fn dw_weight(&self, inliers: u32) -> f64 {
        let n = f64::from(inliers);
        n / (n + self.dw_half_weight_inliers)
    }

    /// Map-frame diagonal sigmas of a PDR step with map heading `phi` (see the module docs).
    pub fn pdr_map_sigmas(&self, phi: f64) -> [f64; 2] {
        let (s, c) = phi.sin_cos();
        let (a2, c2) = (
            self.pdr_sigma_along_m.powi(2),
            self.pdr_sigma_cross_m.powi(2),
        );
        [
            (a2 * c * c + c2 * s * s).sqrt(),
            (a2 * s * s + c2 * c * c).sqrt(),
        ]
    }
}

/// Default [`FusionConfig::geometry_sigma_scale`]. With [`MAP_SIGMA_M`], the maximum-likelihood
/// fit to the errors of corridor seed 1's every-14th query photo (59 correct fixes; a training
/// figure): their errors are 5 to 10 times the first-order PnP sigma, which ranks them (Spearman
/// 0.5) but leaves out the map's own errors.
pub const GEOMETRY_SIGMA_SCALE: f64 = 5.0;

/// Default [`FusionConfig::map_sigma_m`], metres (see [`GEOMETRY_SIGMA_SCALE`]).
pub const MAP_SIGMA_M: f64 = 0.04;

/// Default [`FusionConfig::bout_end_sigma_m`], metres: half a step.
pub const BOUT_END_SIGMA_M: f64 = 0.3;

/// Name of the fusion table in the TOML config.
pub const FUSION_SECTION: &str = "fusion";

/// Splits a TOML config into its `[fusion]` section (defaults when absent, validated) and the
/// rest of the document (the PDR config), so that one file configures the whole pipeline.
///
/// # Errors
/// [`Error::Config`] for invalid TOML or an invalid fusion section.
pub fn split_fusion_section(text: &str) -> Result<(FusionConfig, String)> {
    let mut table: toml::Table = text
        .parse()
        .map_err(|e| Error::Config(format!("invalid TOML: {e}")))?;
    let config = match table.remove(FUSION_SECTION) {
        Some(v) => v
            .try_into::<FusionConfig>()
            .map_err(|e| Error::Config(format!("invalid [fusion] section: {e}")))?,
        None => FusionConfig::default(),
    };
    config.validate()?;
    let rest = toml::to_string(&table).map_err(|e| Error::Config(e.to_string()))?;
    Ok((config, rest))
}

/// The fusion config as a TOML `[fusion]` section.
///
/// # Errors
/// [`Error::Config`] if serialisation fails.
pub fn fusion_section_toml(config: &FusionConfig) -> Result<String> {
    let mut table = toml::Table::new();
    table.insert(
        FUSION_SECTION.into(),
        toml::Value::try_from(config).map_err(|e| Error::Config(e.to_string()))?,
    );
    toml::to_string(&table).map_err(|e| Error::Config(e.to_string()))
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_laws_behave() {
        let c = FusionConfig::default();
        c.validate().unwrap();
        assert!(!c.is_reliable(25) && c.is_reliable(26));
        assert!((c.fix_sigma(100) - 0.5).abs() < 1e-12);
        assert!((c.fix_sigma(25) - 1.0).abs() < 1e-12);
        assert!((c.dw_weight(100) - 0.5).abs() < 1e-12);
        assert!(c.dw_weight(400) > c.dw_weight(100));
        // A fix with a PnP sigma: inflated, with the map's floor; without: the inlier law.
        let mut fix = Fix {
            t: 0.0,
            x: 0.0,
            y: 0.0,
            camera_yaw: None,
            inliers: 25,
            position_sigma_m: Some(0.006),
        };
        let expected = (c.geometry_sigma_scale * 0.006).hypot(c.map_sigma_m);
        assert!((c.fix_position_sigma(&fix) - expected).abs() < 1e-12);
        let tiny = Fix {
            position_sigma_m: Some(1e-6),
            ..fix
        };
        assert!((c.fix_position_sigma(&tiny) - c.map_sigma_m).abs() < 1e-6);
        let law_only = FusionConfig {
            use_fix_geometry: false,
            ..c
        };
        assert!((law_only.fix_position_sigma(&fix) - 1.0).abs() < 1e-12);
        fix.position_sigma_m = None;
        assert!((c.fix_position_sigma(&fix) - 1.0).abs() < 1e-12);
        let mut aniso = c;
        aniso.pdr_sigma_along_m = 0.2;
        aniso.pdr_sigma_cross_m = 0.05;
        let s = aniso.pdr_map_sigmas(std::f64::consts::FRAC_PI_2);
        assert!((s[0] - 0.05).abs() < 1e-12 && (s[1] - 0.2).abs() < 1e-12);
    }

    #[test]
    fn bad_values_are_rejected_and_toml_round_trips() {
        let mut c = FusionConfig {
            fix_sigma_m: -1.0,
            ..FusionConfig::default()
        };
        assert!(c
            .validate()
            .unwrap_err()
            .to_string()
            .contains("fix_sigma_m"));
        c.fix_sigma_m = 0.5;
        c.kernel_c = 0.0;
        assert!(c.validate().is_err());
        let text = toml::to_string(&FusionConfig::default()).unwrap();
        let back: FusionConfig = toml::from_str(&text).unwrap();
        assert_eq!(back, FusionConfig::default());
        assert!(toml::from_str::<FusionConfig>("bogus = 1").is_err());
    }

    #[test]
    fn fusion_section_splits_from_the_pdr_config() {
        let text = "[step_length]\nk = 0.5\n\n[fusion]\nmodel = \"paper\"\nkernel_c = 3.0\n";
        let (f, rest) = split_fusion_section(text).unwrap();
        assert_eq!(f.model, FusionModel::Paper);
        assert_eq!(f.kernel_c, 3.0);
        assert!(
            rest.contains("k = 0.5") && !rest.contains("fusion"),
            "{rest}"
        );
        let (d, _) = split_fusion_section("").unwrap();
        assert_eq!(d, FusionConfig::default());
        assert!(split_fusion_section("[fusion]\nfix_sigma_m = -1\n").is_err());
        let printed = fusion_section_toml(&f).unwrap();
        assert_eq!(split_fusion_section(&printed).unwrap().0, f);
        // A config saved with a byte-order mark: the `[fusion]` header on its first line is
        // still found (the toml parser skips the mark).
        let (b, _) = split_fusion_section(&format!(
            "\u{feff}{}",
            &text[text.find("[fusion]").unwrap()..]
        ))
        .unwrap();
        assert_eq!(b, f);
    }
}
