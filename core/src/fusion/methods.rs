//! The fusion methods compared in the paper's tables, fed the same attached step stream:
//!
//! - `pdr`: PDR only, placed in the map frame by the first reliable fix, never corrected again.
//! - `dw` (the paper's DW-PDR/vision, after MEMS-Vision and MEMS-aid-IBL): at each reliable fix,
//!   `position = w * fix + (1 - w) * PDR prediction`, `w(n) = n / (n + dw_half_weight_inliers)`;
//!   no graph, no kernel.
//! - `ours-paper`: the paper's graph (eq. 8-11) in the incremental smoother.
//! - `ours-heading`: the heading-offset graph (offset, its rate, step-length scale) in the
//!   incremental smoother.
//!
//! Map frame ([`super::frame`]): PDR runs in its own frame. From the first fix on, `map_from_pdr`
//! (rotation `theta` and offset) is fitted robustly to all fixes so far (their yaws and the PDR
//! displacement between them) and the whole graph is rebuilt from it at each new fix, until
//! `frame_fixes` fixes agree (or `frame_max_fixes` came): then the frame is settled and the graph
//! refines it. The graph is anchored by weak priors (position `anchor_sigma_m`, offset
//! `offset_prior_sigma_rad`, scale `scale_prior_sigma`) at the first agreeing fix; every fix,
//! the first included, is a robust factor. Steps before the first fix are placed by running PDR
//! backwards; live (real-time) output starts at the first fix. The PDR increment of step `j` in
//! the map frame is `S_j [cos(psi_j + theta), sin(psi_j + theta)]` (eq. 8).
//!
//! Admission of a fix once the frame is settled (graph methods): the innovation `z - p_k`
//! whitened by the marginal covariance of the newest state (carried by the smoother's root; it
//! grows with the drift since the last admitted fix) plus the fix's own covariance must be at
//! most `gate_sigmas`; an admitted fix enters at weight 1 and is then re-weighted by its kernel
//! at the moved estimate. Rejected fixes are kept as candidates: when the last `consensus_fixes`
//! candidates agree with each other and with the PDR motion between them, and their common
//! offset is within `consensus_gate_sigmas` of the estimate's uncertainty, they are admitted
//! together (re-acquisition after an outage); a consistent wrong place far from a confident
//! estimate stays out. The marginal of the newest state is used for a fix on the previous step
//! too (one step more of drift: slightly conservative).

use std::time::Instant;

use nalgebra::SVector;
use serde::Serialize;

use super::attach::AttachedStep;
use super::config::FusionConfig;
use super::factor_log::LogRow;
use super::factors::{
    heading_state, wrap_angle, HeadingStep, HeadingUnary, PositionFix, RatePrior, ScalePrior,
    Translation, UnaryFactor, YawFix, HEADING_DIM,
};
use super::frame::{fit_frame, yaw_sigma_at, FrameFit, NodeFix};
use super::observations::Fix;
use super::replay::Point2Smoother;
use super::robust::{Kernel, KernelKind};
use super::smoother::{ChainSmoother, NewFactorWeight};
use crate::{Error, Result, Step};

/// The smoother of the heading model.
pub type HeadingSmoother = ChainSmoother<HEADING_DIM, HeadingUnary, HeadingStep>;

/// Tolerance of the final convergence pass of the graph methods (metres / radians).
const CONVERGE_TOLERANCE: f64 = 1e-9;
/// Passes at most of the final convergence.
const CONVERGE_MAX_PASSES: usize = 100;
/// A robust factor whose final weight is below this counts as rejected.
const REJECTED_WEIGHT: f64 = 1e-9;

/// A fusion method.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Method {
    /// PDR only.
    Pdr,
    /// DW-PDR/vision.
    Dw,
    /// The paper's graph.
    Paper,
    /// The heading-offset graph.
    Heading,
}

impl Method {
    /// File stem and label: `pdr`, `dw`, `ours-paper`, `ours-heading`.
    pub fn label(&self) -> &'static str {
        match self {
            Method::Pdr => "pdr",
            Method::Dw => "dw",
            Method::Paper => "ours-paper",
            Method::Heading => "ours-heading",
        }
    }
}

/// The trajectories and statistics of one method.
#[derive(Debug, Clone)]
pub struct MethodOutput {
    /// The method.
    pub method: Method,
    /// All states after the last update (map frame).
    pub smoothed: Vec<Step>,
    /// What a live user saw: the newest state right after each update.
    pub realtime: Vec<Step>,
    /// Per-step processing time, microseconds (graph methods).
    pub update_micros: Vec<f64>,
    /// For each entry of `update_micros`: the index of the step it processed (the history is
    /// that index + 1 states) and whether the update carried at least one fix.
    pub update_steps: Vec<(usize, bool)>,
    /// Fixes used (added as factors or blended).
    pub fixes_used: usize,
    /// Robust factors with a zero weight at the end (rejected as outliers).
    pub fixes_rejected: usize,
    /// Fixes kept out of the graph by the innovation gate (or by the frame start), never
    /// re-acquired.
    pub fixes_gated: usize,
    /// Re-acquisitions by consensus.
    pub reacquisitions: usize,
    /// Admitted fixes whose walking direction was kept out by the gate (position used only).
    pub yaws_gated: usize,
    /// Final step-length scale (heading model; 1 otherwise).
    pub final_scale: f64,
}

enum Backend {
    Pdr,
    Dw,
    Paper(Box<Point2Smoother>),
    Heading(Box<HeadingSmoother>),
}

/// One method consuming the attached step stream.
pub struct MethodRunner {
    method: Method,
    config: FusionConfig,
    kernel: Kernel,
    steps: Vec<Step>,
    frame: Option<FrameFit>,
    settled: bool,
    start_fixes: Vec<NodeFix>,
    candidates: Vec<NodeFix>,
    positions: Vec<[f64; 2]>,
    backend: Backend,
    realtime: Vec<Step>,
    micros: Vec<f64>,
    update_steps: Vec<(usize, bool)>,
    record_log: bool,
    log: Option<Vec<LogRow>>,
    fixes_used: usize,
    fixes_gated: usize,
    yaws_gated: usize,
    reacquisitions: usize,
    /// Fixes that arrived before the map frame existed and could not define it (no yaw).
    pub dropped_before_frame: usize,
}

/// Records a position fix of the paper graph as a `prior2` row of the factor log, if one is kept.
fn log_position_fix(log: &mut Option<Vec<LogRow>>, node: usize, fix: &PositionFix) {
    if let Some(log) = log {
        log.push(LogRow::Prior2 {
            i: node,
            z: fix.z,
            sigma: fix.sigma,
            kernel: fix.kernel,
        });
    }
}

fn new_backend(method: Method, config: &FusionConfig) -> Result<Backend> {
    Ok(match method {
        Method::Pdr => Backend::Pdr,
        Method::Dw => Backend::Dw,
        Method::Paper => Backend::Paper(Box::new(ChainSmoother::new(config.smoother)?)),
        Method::Heading => Backend::Heading(Box::new(ChainSmoother::new(config.smoother)?)),
    })
}

impl MethodRunner {
    /// A runner; `record_log` keeps the factor log (paper model only).
    ///
    /// # Errors
    /// [`Error::Config`] for an invalid configuration.
    pub fn new(method: Method, config: &FusionConfig, record_log: bool) -> Result<Self> {
        config.validate()?;
        let record_log = record_log && method == Method::Paper;
        Ok(MethodRunner {
            method,
            config: *config,
            kernel: config.robust_kernel(),
            steps: Vec::new(),
            frame: None,
            settled: false,
            start_fixes: Vec::new(),
            candidates: Vec::new(),
            positions: Vec::new(),
            backend: new_backend(method, config)?,
            realtime: Vec::new(),
            micros: Vec::new(),
            update_steps: Vec::new(),
            record_log,
            log: record_log.then(|| vec![LogRow::Solver(config.smoother)]),
            fixes_used: 0,
            fixes_gated: 0,
            yaws_gated: 0,
            reacquisitions: 0,
            dropped_before_frame: 0,
        })
    }

    fn theta(&self) -> f64 {
        self.frame.as_ref().map_or(0.0, |f| f.theta)
    }

    fn map_heading(&self, j: usize, theta: f64) -> f64 {
        self.steps[j].heading + theta
    }

    fn increment(&self, j: usize, theta: f64) -> [f64; 2] {
        let (s, c) = self.map_heading(j, theta).sin_cos();
        let l = self.steps[j].step_length;
        [l * c, l * s]
    }

    fn fix_heading(&self, fix: &Fix) -> Option<f64> {
        fix.camera_yaw.map(|y| y + self.config.mount_offset_rad)
    }

    /// Processes one attached step.
    ///
    /// # Errors
    /// When the graph cannot be solved.
    pub fn on_step(&mut self, a: &AttachedStep) -> Result<()> {
        let start = Instant::now();
        self.steps.push(a.step);
        let n = self.steps.len();
        let mut fixes: Vec<NodeFix> = Vec::new();
        if n >= 2 {
            fixes.extend(a.fixes_prev.iter().map(|f| NodeFix {
                node: n - 2,
                fix: *f,
            }));
        } else {
            self.dropped_before_frame += a.fixes_prev.len();
        }
        fixes.extend(a.fixes.iter().map(|f| NodeFix {
            node: n - 1,
            fix: *f,
        }));
        let had_fix = !fixes.is_empty();
        if self.settled {
            self.extend()?;
            self.admit(&fixes)?;
        } else if fixes.is_empty() {
            if self.frame.is_some() {
                self.extend()?;
                self.update()?;
            }
        } else {
            self.start_fixes.extend(fixes);
            self.start_frame()?;
        }
        if self.frame.is_none() {
            return Ok(());
        }
        let last = self.state(n - 1);
        self.realtime.push(last);
        if matches!(self.backend, Backend::Paper(_) | Backend::Heading(_)) {
            let us = start.elapsed().as_secs_f64() * 1e6;
            self.micros.push(us);
            self.update_steps.push((n - 1, had_fix));
        }
        Ok(())
    }

    /// Re-fits the frame to the start fixes and rebuilds the graph from it.
    fn start_frame(&mut self) -> Result<()> {
        let Some(fit) = fit_frame(&self.config, &self.steps, &self.start_fixes) else {
            return Ok(());
        };
        let agreeing = fit.position_inliers();
        if agreeing == 0 {
            // The start fixes disagree with each other (e.g. two, far apart): keep the previous
            // frame (if any) and wait for more.
            return self.rebuild();
        }
        // Settled once `frame_fixes` positions agree. After `frame_max_fixes` fixes, two
        // agreeing positions are enough when both their yaws confirm the rotation too (two
        // positions alone are no evidence: a rotation fitted to a pair of wrong fixes always
        // makes them agree in direction, and at 50 % outliers some pair of wrong fixes has the
        // right distance). After four times that many, whatever fits best (bounds the rebuilds).
        let n_start = self.start_fixes.len();
        self.settled = agreeing >= self.config.frame_fixes
            || (n_start >= self.config.frame_max_fixes && agreeing >= 2 && fit.yaw_inliers >= 2)
            || n_start >= 4 * self.config.frame_max_fixes;
        self.frame = Some(fit);
        self.rebuild()?;
        if self.settled {
            if let Some(f) = &self.frame {
                tracing::debug!(
                    "map frame settled: theta {:.4} rad from {} fixes ({} agree)",
                    f.theta,
                    self.start_fixes.len(),
                    agreeing
                );
                self.fixes_gated += f.inliers.iter().filter(|b| !**b).count();
            }
        }
        Ok(())
    }

    /// Builds the whole graph (or PDR/DW positions) from the current frame and start fixes.
    fn rebuild(&mut self) -> Result<()> {
        let Some(frame) = self.frame.clone() else {
            return Ok(());
        };
        let theta = frame.theta;
        let n = self.steps.len();
        let Some(anchor) = self
            .start_fixes
            .iter()
            .zip(&frame.inliers)
            .find(|(_, ok)| **ok)
            .map(|(f, _)| f.node)
        else {
            return Ok(());
        };
        let mut p = vec![[0.0; 2]; n];
        p[anchor] = frame.apply([self.steps[anchor].x, self.steps[anchor].y]);
        for j in (1..=anchor).rev() {
            let d = self.increment(j, theta);
            p[j - 1] = [p[j][0] - d[0], p[j][1] - d[1]];
        }
        for j in anchor + 1..n {
            let d = self.increment(j, theta);
            p[j] = [p[j - 1][0] + d[0], p[j - 1][1] + d[1]];
        }
        self.backend = new_backend(self.method, &self.config)?;
        self.log = self
            .record_log
            .then(|| vec![LogRow::Solver(self.config.smoother)]);
        self.fixes_used = 0;
        let config = self.config;
        let increments: Vec<[f64; 2]> = (1..n).map(|j| self.increment(j, theta)).collect();
        let headings: Vec<f64> = (0..n).map(|j| self.map_heading(j, theta)).collect();
        let prior = PositionFix {
            z: p[anchor],
            sigma: [config.anchor_sigma_m; 2],
            kernel: Kernel::NONE,
        };
        match &mut self.backend {
            Backend::Pdr | Backend::Dw => self.positions = p,
            Backend::Paper(s) => {
                s.push_first(SVector::<f64, 2>::new(p[0][0], p[0][1]))?;
                if let Some(log) = &mut self.log {
                    log.push(LogRow::Init2 { i: 0, x: p[0] });
                }
                for j in 1..n {
                    let t = Translation {
                        d: increments[j - 1],
                        sigma: config.pdr_map_sigmas(headings[j]),
                    };
                    s.push(t)?;
                    if let Some(log) = &mut self.log {
                        log.push(LogRow::Between2 {
                            i: j - 1,
                            j,
                            d: t.d,
                            sigma: t.sigma,
                        });
                    }
                }
                s.add_unary(anchor, prior)?;
                log_position_fix(&mut self.log, anchor, &prior);
            }
            Backend::Heading(s) => {
                s.push_first(heading_state(p[0][0], p[0][1]))?;
                for (j, heading) in headings.iter().enumerate().skip(1) {
                    s.push(heading_step(&config, &self.steps, j, *heading))?;
                }
                s.add_unary(anchor, HeadingUnary::Position(prior))?;
                s.add_unary(
                    anchor,
                    HeadingUnary::Yaw(YawFix {
                        heading: headings[anchor],
                        yaw: headings[anchor],
                        sigma: config.offset_prior_sigma_rad,
                        kernel: Kernel::NONE,
                    }),
                )?;
                s.add_unary(
                    anchor,
                    HeadingUnary::Scale(ScalePrior {
                        scale: 1.0,
                        sigma: config.scale_prior_sigma,
                    }),
                )?;
                s.add_unary(
                    anchor,
                    HeadingUnary::Rate(RatePrior {
                        sigma: config.rate_prior_sigma_rad_s,
                    }),
                )?;
            }
        }
        let start: Vec<NodeFix> = self
            .start_fixes
            .iter()
            .zip(&frame.inliers)
            .filter(|(_, ok)| **ok)
            .map(|(f, _)| *f)
            .collect();
        for f in &start {
            self.add_fix(f.node, &f.fix)?;
        }
        self.update()
    }

    /// Appends the newest step to the graph (or the PDR/DW positions).
    fn extend(&mut self) -> Result<()> {
        let theta = self.theta();
        let j = self.steps.len() - 1;
        let d = self.increment(j, theta);
        let heading = self.map_heading(j, theta);
        // A standstill before this step makes the previous one the end of a bout.
        let bout_ended = (j >= 2 && is_bout_end(&self.config, &self.steps, j)).then(|| {
            let previous = self.map_heading(j - 1, theta);
            heading_step(&self.config, &self.steps, j - 1, previous)
        });
        match &mut self.backend {
            Backend::Pdr | Backend::Dw => {
                let last = self.positions[j - 1];
                self.positions.push([last[0] + d[0], last[1] + d[1]]);
            }
            Backend::Paper(s) => {
                let t = Translation {
                    d,
                    sigma: self.config.pdr_map_sigmas(heading),
                };
                s.push(t)?;
                if let Some(log) = &mut self.log {
                    log.push(LogRow::Between2 {
                        i: j - 1,
                        j,
                        d: t.d,
                        sigma: t.sigma,
                    });
                }
            }
            Backend::Heading(s) => {
                s.push(heading_step(&self.config, &self.steps, j, heading))?;
                if let Some(previous) = bout_ended {
                    s.replace_between(j - 1, previous)?;
                }
            }
        }
        Ok(())
    }

    /// The method of this runner.
    pub fn method(&self) -> Method {
        self.method
    }

    /// What a live user sees now: the newest state (map frame) and, for the graph methods, the
    /// marginal position covariance of the newest state; None before PDR is placed in the map.
    pub fn live_estimate(&self) -> Option<(Step, Option<[[f64; 2]; 2]>)> {
        let last = *self.realtime.last()?;
        let k = self.steps.len().checked_sub(1)?;
        Some((last, self.position_and_marginal(k).map(|(_, c)| c)))
    }

    /// Estimated map position of node `k` and the marginal position covariance of the newest
    /// state (None for PDR/DW or when unavailable).
    fn position_and_marginal(&self, k: usize) -> Option<([f64; 2], [[f64; 2]; 2])> {
        match &self.backend {
            Backend::Paper(s) => {
                let c = s.newest_covariance()?;
                let e = s.estimate(k);
                Some((
                    [e[0], e[1]],
                    [[c[(0, 0)], c[(0, 1)]], [c[(1, 0)], c[(1, 1)]]],
                ))
            }
            Backend::Heading(s) => {
                let c = s.newest_covariance()?;
                let e = s.estimate(k);
                Some((
                    [e[0], e[1]],
                    [[c[(0, 0)], c[(0, 1)]], [c[(1, 0)], c[(1, 1)]]],
                ))
            }
            Backend::Pdr | Backend::Dw => None,
        }
    }

    /// Gates the fixes of a step against the estimate, re-acquires by consensus, updates.
    fn admit(&mut self, fixes: &[NodeFix]) -> Result<()> {
        if fixes.is_empty() || matches!(self.backend, Backend::Pdr | Backend::Dw) {
            for f in fixes {
                self.add_fix(f.node, &f.fix)?;
            }
            return self.update();
        }
        self.update()?;
        let gate2 = self.config.gate_sigmas.powi(2);
        let mut admitted = Vec::new();
        let mut p_newest = None;
        for f in fixes {
            let Some((p, cov)) = self.position_and_marginal(f.node) else {
                // No marginal (cannot happen after the update above): keep it as a candidate.
                self.candidates.push(*f);
                continue;
            };
            p_newest = Some(cov);
            let r = [f.fix.x - p[0], f.fix.y - p[1]];
            let s2 = self.config.fix_position_sigma(&f.fix).powi(2);
            if mahalanobis2(r, cov, s2) <= gate2 {
                admitted.push(*f);
            } else {
                tracing::debug!(
                    "fix at t={} gated out: innovation {:.2} m",
                    f.fix.t,
                    r[0].hypot(r[1])
                );
                self.candidates.push(*f);
            }
        }
        if !admitted.is_empty() {
            self.fixes_gated += self.candidates.len();
            self.candidates.clear();
        } else if let Some(cov) = p_newest {
            if let Some(group) = self.consensus(cov) {
                self.reacquisitions += 1;
                self.fixes_gated += self.candidates.len() - group.len();
                self.candidates.clear();
                tracing::debug!("re-acquired by consensus of {} fixes", group.len());
                admitted = group;
            }
        }
        if admitted.is_empty() {
            return Ok(());
        }
        for f in &admitted {
            self.add_fix(f.node, &f.fix)?;
        }
        self.update()
    }

    /// The last `consensus_fixes` candidates when they agree with each other under the PDR
    /// motion and their common offset is plausible for the estimate's uncertainty `cov`.
    fn consensus(&self, cov: [[f64; 2]; 2]) -> Option<Vec<NodeFix>> {
        let m = self.config.consensus_fixes;
        if self.candidates.len() < m {
            return None;
        }
        let group = &self.candidates[self.candidates.len() - m..];
        let mut offsets = Vec::with_capacity(m);
        let mut points = Vec::with_capacity(m);
        for f in group {
            let (p, _) = self.position_and_marginal(f.node)?;
            offsets.push([f.fix.x - p[0], f.fix.y - p[1]]);
            points.push(p);
        }
        for a in 0..m {
            for b in a + 1..m {
                let (fa, fb) = (&group[a].fix, &group[b].fix);
                let d = (points[b][0] - points[a][0]).hypot(points[b][1] - points[a][1]);
                let tol = self.config.gate_sigmas
                    * (self.config.fix_position_sigma(fa).powi(2)
                        + self.config.fix_position_sigma(fb).powi(2))
                    .sqrt()
                    + self.config.consensus_drift_fraction * d;
                let gap = (offsets[b][0] - offsets[a][0]).hypot(offsets[b][1] - offsets[a][1]);
                if gap > tol {
                    return None;
                }
            }
        }
        let mean = [
            offsets.iter().map(|o| o[0]).sum::<f64>() / m as f64,
            offsets.iter().map(|o| o[1]).sum::<f64>() / m as f64,
        ];
        let s2 = group
            .iter()
            .map(|f| self.config.fix_position_sigma(&f.fix).powi(2))
            .sum::<f64>()
            / (m * m) as f64;
        (mahalanobis2(mean, cov, s2) <= self.config.consensus_gate_sigmas.powi(2))
            .then(|| group.to_vec())
    }

    /// Adds one fix as factors (or blends it, DW).
    fn add_fix(&mut self, node: usize, fix: &Fix) -> Result<()> {
        let theta = self.theta();
        let sigma = self.config.fix_position_sigma(fix);
        let position = PositionFix {
            z: [fix.x, fix.y],
            sigma: [sigma, sigma],
            kernel: self.kernel,
        };
        let yaw = self.fix_heading(fix);
        let heading = self.map_heading(node, theta);
        if matches!(self.backend, Backend::Dw) {
            let w = self.config.dw_weight(fix.inliers);
            let p = &mut self.positions[node];
            *p = [w * fix.x + (1.0 - w) * p[0], w * fix.y + (1.0 - w) * p[1]];
            for j in node + 1..self.positions.len() {
                let d = self.increment(j, theta);
                let prev = self.positions[j - 1];
                self.positions[j] = [prev[0] + d[0], prev[1] + d[1]];
            }
        }
        let start = NewFactorWeight::LeastSquares;
        // The walking direction of a fix enters only when it agrees with the estimate's offset
        // within the gate (offset marginal plus the fix's yaw sigma): a yaw taken at a corner
        // must not bend the heading before the kernel can weigh it.
        // Where PDR turns at the fix's step, the step heading is ambiguous: the yaw sigma
        // includes the turn ([`super::frame::yaw_sigma_at`]).
        let yaw_sigma = yaw_sigma_at(&self.config, &self.steps, node, fix);
        let yaw_ok = match (&self.backend, yaw) {
            (Backend::Heading(s), Some(yaw)) if self.settled => match s.newest_covariance() {
                Some(c) => {
                    let e = s.estimate(node);
                    let r = wrap_angle(heading + e[2] - yaw);
                    r * r <= self.config.gate_sigmas.powi(2) * (c[(2, 2)] + yaw_sigma.powi(2))
                }
                None => true,
            },
            (Backend::Heading(_), Some(yaw)) => {
                wrap_angle(yaw - heading).abs() <= self.config.frame_yaw_tolerance_rad
            }
            _ => true,
        };
        if !yaw_ok {
            self.yaws_gated += 1;
        }
        match &mut self.backend {
            Backend::Pdr => return Ok(()),
            Backend::Dw => {}
            Backend::Paper(s) => {
                s.add_unary_with(node, position, start)?;
                log_position_fix(&mut self.log, node, &position);
            }
            Backend::Heading(s) => {
                s.add_unary_with(node, HeadingUnary::Position(position), start)?;
                if let (true, true, Some(yaw)) = (self.config.use_fix_yaw, yaw_ok, yaw) {
                    s.add_unary_with(
                        node,
                        HeadingUnary::Yaw(YawFix {
                            heading,
                            yaw,
                            sigma: yaw_sigma,
                            kernel: self.kernel,
                        }),
                        start,
                    )?;
                }
            }
        }
        self.fixes_used += 1;
        Ok(())
    }

    fn update(&mut self) -> Result<()> {
        match &mut self.backend {
            Backend::Pdr | Backend::Dw => {}
            Backend::Paper(s) => {
                s.update()?;
                if let Some(log) = &mut self.log {
                    log.push(LogRow::Update { i: s.len() - 1 });
                }
            }
            Backend::Heading(s) => {
                s.update()?;
            }
        }
        Ok(())
    }

    /// The map-frame state of node `j` as a trajectory row.
    fn state(&self, j: usize) -> Step {
        let theta = self.theta();
        let s = self.steps[j];
        let (x, y, offset) = match &self.backend {
            Backend::Pdr | Backend::Dw => (self.positions[j][0], self.positions[j][1], 0.0),
            Backend::Paper(g) => {
                let e = g.estimate(j);
                (e[0], e[1], 0.0)
            }
            Backend::Heading(g) => {
                let e = g.estimate(j);
                (e[0], e[1], e[2])
            }
        };
        let scale = match &self.backend {
            Backend::Heading(g) => g.estimate(j)[3],
            _ => 1.0,
        };
        Step {
            x,
            y,
            heading: wrap_angle(s.heading + theta + offset),
            step_length: s.step_length * scale,
            ..s
        }
    }

    /// Ends the stream: `last_fixes` go to the newest step, then the graph is converged.
    ///
    /// # Errors
    /// When no reliable fix with a camera yaw (or two far enough apart) ever placed PDR in the
    /// map frame, or solving fails.
    pub fn finish(mut self, last_fixes: &[Fix]) -> Result<(MethodOutput, Option<Vec<LogRow>>)> {
        let n = self.steps.len();
        if !last_fixes.is_empty() && n > 0 {
            let fixes: Vec<NodeFix> = last_fixes
                .iter()
                .map(|f| NodeFix {
                    node: n - 1,
                    fix: *f,
                })
                .collect();
            if self.settled {
                self.admit(&fixes)?;
            } else {
                self.start_fixes.extend(fixes);
                self.start_frame()?;
            }
        }
        if self.frame.is_none() {
            return Err(Error::invalid(
                "<observations>",
                "no reliable fix with a camera yaw (or two far enough apart) near the steps: PDR \
                 cannot be placed in the map",
            ));
        }
        if !self.settled {
            if let Some(f) = &self.frame {
                self.fixes_gated += f.inliers.iter().filter(|b| !**b).count();
            }
        }
        self.fixes_gated += self.candidates.len();
        let fixes_rejected = match &mut self.backend {
            Backend::Paper(s) => {
                s.converge(CONVERGE_TOLERANCE, CONVERGE_MAX_PASSES)?;
                if let Some(log) = &mut self.log {
                    log.push(LogRow::Converge {
                        i: n.saturating_sub(1),
                        tolerance: CONVERGE_TOLERANCE,
                        max_passes: CONVERGE_MAX_PASSES,
                    });
                }
                count_rejected(s.unary_factors().map(|(_, f, w)| (f.kernel, w)))
            }
            Backend::Heading(s) => {
                s.converge(CONVERGE_TOLERANCE, CONVERGE_MAX_PASSES)?;
                count_rejected(s.unary_factors().map(|(_, f, w)| (f.kernel(), w)))
            }
            Backend::Pdr | Backend::Dw => 0,
        };
        let final_scale = match &self.backend {
            Backend::Heading(s) if n > 0 => s.estimate(n - 1)[3],
            _ => 1.0,
        };
        let smoothed = (0..n).map(|j| self.state(j)).collect();
        Ok((
            MethodOutput {
                method: self.method,
                smoothed,
                realtime: self.realtime,
                update_micros: self.micros,
                update_steps: self.update_steps,
                fixes_used: self.fixes_used,
                fixes_rejected,
                fixes_gated: self.fixes_gated,
                reacquisitions: self.reacquisitions,
                yaws_gated: self.yaws_gated,
                final_scale,
            },
            self.log,
        ))
    }
}

/// `r^T (C + s2 I)^-1 r` for a 2-D innovation `r`, covariance `C` and isotropic variance `s2`.
fn mahalanobis2(r: [f64; 2], c: [[f64; 2]; 2], s2: f64) -> f64 {
    let (a, b, d) = (c[0][0] + s2, 0.5 * (c[0][1] + c[1][0]), c[1][1] + s2);
    let det = a * d - b * b;
    if det.is_nan() || det <= 0.0 {
        return f64::INFINITY;
    }
    (d * r[0] * r[0] - 2.0 * b * r[0] * r[1] + a * r[1] * r[1]) / det
}

fn count_rejected(it: impl Iterator<Item = (Kernel, f64)>) -> usize {
    it.filter(|(k, w)| k.kind != KernelKind::None && *w < REJECTED_WEIGHT)
        .count()
}

/// The heading-model factor of step `j` (from step `j - 1`), whose map heading is `heading`.
fn heading_step(config: &FusionConfig, steps: &[Step], j: usize, heading: f64) -> HeadingStep {
    let dt = j
        .checked_sub(1)
        .map_or(0.0, |i| (steps[j].t - steps[i].t).max(0.0));
    let sigma_along = if is_bout_end(config, steps, j) {
        config.heading_sigma_along_m.max(config.bout_end_sigma_m)
    } else {
        config.heading_sigma_along_m
    };
    HeadingStep {
        length: steps[j].step_length,
        heading,
        dt,
        sigma_rate: config.rate_sigma_per_step,
        sigma_along,
        sigma_cross: config.heading_sigma_cross_m,
        sigma_offset: config.offset_sigma_rad,
        sigma_scale: config.scale_sigma_per_step,
    }
}

/// True when step `j` ends or starts a walking bout: a standstill (see
/// [`FusionConfig::standstill_s`]) follows it among the steps known so far, or precedes it.
fn is_bout_end(config: &FusionConfig, steps: &[Step], j: usize) -> bool {
    let gap = |a: usize, b: usize| steps[b].t - steps[a].t > config.standstill_s;
    (j >= 1 && gap(j - 1, j)) || (j + 1 < steps.len() && gap(j, j + 1))
}
