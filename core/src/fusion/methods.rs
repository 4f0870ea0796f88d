//! The fusion methods compared in the paper's tables, fed the same attached step stream:
//!
//! - `pdr`: PDR only, placed in the map frame by the first reliable fix, never corrected again.
//! - `dw` (the paper's DW-PDR/vision, after MEMS-Vision and MEMS-aid-IBL): at each reliable fix,
//!   `position = w * fix + (1 - w) * PDR prediction`, `w(n) = n / (n + dw_half_weight_inliers)`;
//!   no graph, no kernel.
//! - `ours-paper`: the paper's graph (eq. 8-11) in the incremental smoother.
//! - `ours-heading`: the heading-offset graph in the incremental smoother.
//!
//! Map frame: PDR runs in its own frame. The first reliable fix with a camera yaw (node `k`)
//! defines `map_from_pdr`: the rotation `theta = (camera yaw + mount offset) - psi_k` and the
//! translation putting node `k` on the fix. Steps before it are placed by running PDR backwards
//! from it; live (real-time) output starts at that step. The PDR increment of step `j` in the
//! map frame is `S_j [cos(psi_j + theta), sin(psi_j + theta)]` (eq. 8).

use std::time::Instant;

use nalgebra::SVector;
use serde::Serialize;

use super::attach::AttachedStep;
use super::config::FusionConfig;
use super::factor_log::LogRow;
use super::factors::{wrap_angle, HeadingStep, HeadingUnary, PositionFix, Translation, YawFix};
use super::observations::Fix;
use super::replay::Point2Smoother;
use super::robust::{Kernel, KernelKind};
use super::smoother::ChainSmoother;
use crate::{Error, Result, Step};

/// The smoother of the heading model.
pub type HeadingSmoother = ChainSmoother<3, HeadingUnary, HeadingStep>;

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
    /// Fixes used (added as factors or blended).
    pub fixes_used: usize,
    /// Robust factors with a zero weight at the end (rejected as outliers).
    pub fixes_rejected: usize,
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
    theta: Option<f64>,
    positions: Vec<[f64; 2]>,
    backend: Backend,
    realtime: Vec<Step>,
    micros: Vec<f64>,
    log: Option<Vec<LogRow>>,
    fixes_used: usize,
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

impl MethodRunner {
    /// A runner; `record_log` keeps the factor log (paper model only).
    ///
    /// # Errors
    /// [`Error::Config`] for an invalid configuration.
    pub fn new(method: Method, config: &FusionConfig, record_log: bool) -> Result<Self> {
        config.validate()?;
        let backend = match method {
            Method::Pdr => Backend::Pdr,
            Method::Dw => Backend::Dw,
            Method::Paper => Backend::Paper(Box::new(ChainSmoother::new(config.smoother)?)),
            Method::Heading => Backend::Heading(Box::new(ChainSmoother::new(config.smoother)?)),
        };
        Ok(MethodRunner {
            method,
            config: *config,
            kernel: config.robust_kernel(),
            steps: Vec::new(),
            theta: None,
            positions: Vec::new(),
            backend,
            realtime: Vec::new(),
            micros: Vec::new(),
            log: (record_log && method == Method::Paper).then(Vec::new),
            fixes_used: 0,
            dropped_before_frame: 0,
        })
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
        let mut fixes: Vec<(usize, Fix)> = Vec::new();
        if n >= 2 {
            fixes.extend(a.fixes_prev.iter().map(|f| (n - 2, *f)));
        } else {
            self.dropped_before_frame += a.fixes_prev.len();
        }
        fixes.extend(a.fixes.iter().map(|f| (n - 1, *f)));
        if let Some(theta) = self.theta {
            self.extend(theta)?;
        } else {
            let Some(pos) = fixes.iter().position(|(_, f)| f.camera_yaw.is_some()) else {
                self.dropped_before_frame += fixes.len();
                return Ok(());
            };
            let (k, anchor) = fixes.remove(pos);
            self.dropped_before_frame += pos;
            fixes.drain(..pos);
            self.initialize(k, &anchor)?;
        }
        for (node, fix) in fixes {
            self.add_fix(node, &fix)?;
        }
        self.update()?;
        let last = self.state(n - 1);
        self.realtime.push(last);
        if matches!(self.backend, Backend::Paper(_) | Backend::Heading(_)) {
            self.micros.push(start.elapsed().as_secs_f64() * 1e6);
        }
        Ok(())
    }

    fn initialize(&mut self, k: usize, fix: &Fix) -> Result<()> {
        let yaw = self.fix_heading(fix).unwrap_or(0.0);
        let theta = wrap_angle(yaw - self.steps[k].heading);
        self.theta = Some(theta);
        let n = self.steps.len();
        let mut p = vec![[0.0; 2]; n];
        p[k] = [fix.x, fix.y];
        for j in (1..=k).rev() {
            let d = self.increment(j, theta);
            p[j - 1] = [p[j][0] - d[0], p[j][1] - d[1]];
        }
        for j in k + 1..n {
            let d = self.increment(j, theta);
            p[j] = [p[j - 1][0] + d[0], p[j - 1][1] + d[1]];
        }
        self.fixes_used += 1;
        let sigma = self.config.fix_sigma(fix.inliers);
        let prior = PositionFix {
            z: [fix.x, fix.y],
            sigma: [sigma, sigma],
            kernel: Kernel::NONE,
        };
        let config = self.config;
        let increments: Vec<[f64; 2]> = (1..n).map(|j| self.increment(j, theta)).collect();
        let headings: Vec<f64> = (0..n).map(|j| self.map_heading(j, theta)).collect();
        match &mut self.backend {
            Backend::Pdr | Backend::Dw => self.positions = p,
            Backend::Paper(s) => {
                s.push_first(SVector::<f64, 2>::new(p[0][0], p[0][1]))?;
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
                s.add_unary(k, prior)?;
                log_position_fix(&mut self.log, k, &prior);
            }
            Backend::Heading(s) => {
                s.push_first(SVector::<f64, 3>::new(p[0][0], p[0][1], 0.0))?;
                for (j, heading) in headings.iter().enumerate().skip(1) {
                    s.push(heading_step(&config, self.steps[j].step_length, *heading))?;
                }
                s.add_unary(k, HeadingUnary::Position(prior))?;
                s.add_unary(
                    k,
                    HeadingUnary::Yaw(YawFix {
                        heading: headings[k],
                        yaw,
                        sigma: config.yaw_sigma(fix.inliers),
                        kernel: Kernel::NONE,
                    }),
                )?;
            }
        }
        Ok(())
    }

    fn extend(&mut self, theta: f64) -> Result<()> {
        let j = self.steps.len() - 1;
        let d = self.increment(j, theta);
        let heading = self.map_heading(j, theta);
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
                s.push(heading_step(
                    &self.config,
                    self.steps[j].step_length,
                    heading,
                ))?;
            }
        }
        Ok(())
    }

    fn add_fix(&mut self, node: usize, fix: &Fix) -> Result<()> {
        let Some(theta) = self.theta else {
            return Ok(());
        };
        let sigma = self.config.fix_sigma(fix.inliers);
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
        match &mut self.backend {
            Backend::Pdr => return Ok(()),
            Backend::Dw => {}
            Backend::Paper(s) => {
                s.add_unary(node, position)?;
                log_position_fix(&mut self.log, node, &position);
            }
            Backend::Heading(s) => {
                s.add_unary(node, HeadingUnary::Position(position))?;
                if let (true, Some(yaw)) = (self.config.use_fix_yaw, yaw) {
                    s.add_unary(
                        node,
                        HeadingUnary::Yaw(YawFix {
                            heading,
                            yaw,
                            sigma: self.config.yaw_sigma(fix.inliers),
                            kernel: self.kernel,
                        }),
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
        let theta = self.theta.unwrap_or(0.0);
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
        Step {
            x,
            y,
            heading: wrap_angle(s.heading + theta + offset),
            ..s
        }
    }

    /// Ends the stream: `last_fixes` go to the newest step, then the graph is converged.
    ///
    /// # Errors
    /// When no reliable fix with a yaw ever placed PDR in the map frame, or solving fails.
    pub fn finish(mut self, last_fixes: &[Fix]) -> Result<(MethodOutput, Option<Vec<LogRow>>)> {
        if self.theta.is_none() {
            return Err(Error::invalid(
                "<observations>",
                "no reliable fix with a camera yaw near a step: PDR cannot be placed in the map",
            ));
        }
        let n = self.steps.len();
        if !last_fixes.is_empty() {
            for f in last_fixes {
                self.add_fix(n - 1, f)?;
            }
            self.update()?;
        }
        let fixes_rejected = match &mut self.backend {
            Backend::Paper(s) => {
                s.converge(CONVERGE_TOLERANCE, CONVERGE_MAX_PASSES)?;
                count_rejected(s.unary_factors().map(|(_, f, w)| (f.kernel, w)))
            }
            Backend::Heading(s) => {
                s.converge(CONVERGE_TOLERANCE, CONVERGE_MAX_PASSES)?;
                count_rejected(s.unary_factors().map(|(_, f, w)| {
                    let k = match f {
                        HeadingUnary::Position(p) => p.kernel,
                        HeadingUnary::Yaw(y) => y.kernel,
                    };
                    (k, w)
                }))
            }
            Backend::Pdr | Backend::Dw => 0,
        };
        let smoothed = (0..n).map(|j| self.state(j)).collect();
        Ok((
            MethodOutput {
                method: self.method,
                smoothed,
                realtime: self.realtime,
                update_micros: self.micros,
                fixes_used: self.fixes_used,
                fixes_rejected,
            },
            self.log,
        ))
    }
}

fn count_rejected(it: impl Iterator<Item = (Kernel, f64)>) -> usize {
    it.filter(|(k, w)| k.kind != KernelKind::None && *w < REJECTED_WEIGHT)
        .count()
}

fn heading_step(config: &FusionConfig, length: f64, heading: f64) -> HeadingStep {
    HeadingStep {
        length,
        heading,
        sigma_along: config.heading_sigma_along_m,
        sigma_cross: config.heading_sigma_cross_m,
        sigma_offset: config.offset_sigma_rad,
    }
}
