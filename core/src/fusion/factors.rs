//! Factors of the chain-structured pose graphs, each linearised into whitened form.
//!
//! A factor with measurement `z`, prediction `h(x)` and sigmas `s` has the whitened residual
//! `e = W (h(x) - z)` (`W = diag(1/s)`, possibly rotated) and the Jacobian `J = de/dx`; its cost
//! is `rho(|e|)` ([`Kernel`]). Residuals are padded to [`MAX_RESIDUAL`] rows with zeros so that
//! every factor of a model has the same linearised shape.
//!
//! Factors of the paper's model (state `x = [x, y]` per step, metres):
//! - [`PositionFix`]: eq. 9, `e = (p - z) / s` (also the prior of the first fix).
//! - [`Translation`]: eq. 8, `e = (p_b - p_a - d) / s`, `d` the PDR increment in the map frame.
//!
//! Factors of the heading model (state `x = [x, y, b, k, w]`, [`HEADING_DIM`]: `b` the heading
//! offset in radians that is added to the PDR heading after the PDR-to-map rotation, `k` the
//! step-length scale that multiplies the PDR step length, `w` the rate of the offset in rad/s,
//! i.e. the gyro's residual z bias that PDR integrates into its heading):
//! - [`PositionFix`] on the first two components.
//! - [`YawFix`]: `e = wrap(h + b - yaw) / s_yaw`, `h` the step's PDR heading in the map frame.
//! - [`ScalePrior`]: `e = (k - k0) / s_k` (the scale's prior at the frame start).
//! - [`RatePrior`]: `e = w / s_w0` (the bias prior at the frame start).
//! - [`HeadingStep`]: `e = [W R(-h) (p_b - p_a - k_b S [cos(h + b_b), sin(h + b_b)]);
//!   (b_b - b_a - w_a dt)/s_b; (k_b - k_a)/s_k; (w_b - w_a)/s_w]` with along-track/cross-track
//!   sigmas `W = diag(1/s_along, 1/s_cross)` in the nominal step direction `h`, the offset
//!   integrating the bias over the step's `dt` plus a random walk (`s_b` per step: the phone's
//!   yaw in the hand), a slow random walk of the scale (`s_k` per step: stride changes with
//!   speed) and of the bias (`s_w` per step: bias instability).

use nalgebra::{SMatrix, SVector};

use super::robust::Kernel;

/// Rows of every linearised residual (the largest factor: a heading step).
pub const MAX_RESIDUAL: usize = 5;

/// State dimension of the heading model: position x, y, heading offset, step-length scale,
/// offset rate.
pub const HEADING_DIM: usize = 5;

/// A state of the heading model.
pub type HeadingState = SVector<f64, HEADING_DIM>;

/// The heading-model state at map position (x, y) with no offset, unit scale and no rate.
pub fn heading_state(x: f64, y: f64) -> HeadingState {
    HeadingState::from([x, y, 0.0, 1.0, 0.0])
}

/// A whitened residual, padded with zeros.
pub type Residual = SVector<f64, MAX_RESIDUAL>;

/// The linearisation of a unary factor at a point.
#[derive(Debug, Clone, Copy)]
pub struct UnaryLinear<const D: usize> {
    /// Whitened residual at the point.
    pub e: Residual,
    /// Jacobian of `e` with respect to the state.
    pub j: SMatrix<f64, MAX_RESIDUAL, D>,
}

/// The linearisation of a factor between consecutive states `a` (earlier) and `b`.
#[derive(Debug, Clone, Copy)]
pub struct BetweenLinear<const D: usize> {
    /// Whitened residual at the point.
    pub e: Residual,
    /// Jacobian of `e` with respect to `a`.
    pub ja: SMatrix<f64, MAX_RESIDUAL, D>,
    /// Jacobian of `e` with respect to `b`.
    pub jb: SMatrix<f64, MAX_RESIDUAL, D>,
}

/// A factor on one state.
pub trait UnaryFactor<const D: usize>: Clone {
    /// Whitened residual and Jacobian at `x`.
    fn linearize(&self, x: &SVector<f64, D>) -> UnaryLinear<D>;
    /// The robust kernel on the whitened residual norm.
    fn kernel(&self) -> Kernel;
    /// True when the residual is affine in the state (then relinearisation only updates the
    /// robust weight).
    fn is_linear(&self) -> bool;
}

/// A factor between consecutive states (never robust: the paper puts no kernel on PDR).
pub trait BetweenFactor<const D: usize>: Clone {
    /// Whitened residual and Jacobians at (`a`, `b`).
    fn linearize(&self, a: &SVector<f64, D>, b: &SVector<f64, D>) -> BetweenLinear<D>;
    /// The state `b` that zeroes the residual given `a` (initial value of a new node).
    fn predict(&self, a: &SVector<f64, D>) -> SVector<f64, D>;
    /// True when the residual is affine in the states.
    fn is_linear(&self) -> bool;
}

/// Wraps an angle to `(-pi, pi]`.
pub fn wrap_angle(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut r = a.rem_euclid(two_pi);
    if r > std::f64::consts::PI {
        r -= two_pi;
    }
    r
}

/// A horizontal position measurement of one state (eq. 9; also the prior).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionFix {
    /// Measured map position, metres.
    pub z: [f64; 2],
    /// Standard deviations in map x and y, metres.
    pub sigma: [f64; 2],
    /// Robust kernel.
    pub kernel: Kernel,
}

impl<const D: usize> UnaryFactor<D> for PositionFix {
    fn linearize(&self, x: &SVector<f64, D>) -> UnaryLinear<D> {
        let mut e = Residual::zeros();
        let mut j = SMatrix::<f64, MAX_RESIDUAL, D>::zeros();
        for k in 0..2 {
            e[k] = (x[k] - self.z[k]) / self.sigma[k];
            j[(k, k)] = 1.0 / self.sigma[k];
        }
        UnaryLinear { e, j }
    }
    fn kernel(&self) -> Kernel {
        self.kernel
    }
    fn is_linear(&self) -> bool {
        true
    }
}

/// The PDR increment between consecutive steps in the map frame (eq. 8), with a diagonal
/// map-frame covariance (exactly what the factor log's `between2` row holds).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Translation {
    /// Increment `p_b - p_a` in the map frame, metres.
    pub d: [f64; 2],
    /// Standard deviations in map x and y, metres.
    pub sigma: [f64; 2],
}

impl BetweenFactor<2> for Translation {
    fn linearize(&self, a: &SVector<f64, 2>, b: &SVector<f64, 2>) -> BetweenLinear<2> {
        let mut e = Residual::zeros();
        let mut ja = SMatrix::<f64, MAX_RESIDUAL, 2>::zeros();
        let mut jb = SMatrix::<f64, MAX_RESIDUAL, 2>::zeros();
        for k in 0..2 {
            e[k] = (b[k] - a[k] - self.d[k]) / self.sigma[k];
            ja[(k, k)] = -1.0 / self.sigma[k];
            jb[(k, k)] = 1.0 / self.sigma[k];
        }
        BetweenLinear { e, ja, jb }
    }
    fn predict(&self, a: &SVector<f64, 2>) -> SVector<f64, 2> {
        SVector::<f64, 2>::new(a[0] + self.d[0], a[1] + self.d[1])
    }
    fn is_linear(&self) -> bool {
        true
    }
}

/// A walking-direction measurement of one state of the heading model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct YawFix {
    /// The step's PDR heading rotated into the map frame, radians.
    pub heading: f64,
    /// Measured walking direction in the map frame, radians.
    pub yaw: f64,
    /// Standard deviation, radians.
    pub sigma: f64,
    /// Robust kernel.
    pub kernel: Kernel,
}

impl<const D: usize> UnaryFactor<D> for YawFix {
    /// Uses state component 2 (the heading offset); `D` must be at least 3.
    fn linearize(&self, x: &SVector<f64, D>) -> UnaryLinear<D> {
        let mut e = Residual::zeros();
        let mut j = SMatrix::<f64, MAX_RESIDUAL, D>::zeros();
        e[0] = wrap_angle(self.heading + x[2] - self.yaw) / self.sigma;
        j[(0, 2)] = 1.0 / self.sigma;
        UnaryLinear { e, j }
    }
    fn kernel(&self) -> Kernel {
        self.kernel
    }
    fn is_linear(&self) -> bool {
        // Affine up to the 2*pi wrap, which is re-evaluated at every linearisation.
        true
    }
}

/// A prior on the step-length scale of the heading model (state component 3).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScalePrior {
    /// Prior value (1: the calibrated K is right).
    pub scale: f64,
    /// Standard deviation.
    pub sigma: f64,
}

impl UnaryFactor<HEADING_DIM> for ScalePrior {
    fn linearize(&self, x: &HeadingState) -> UnaryLinear<HEADING_DIM> {
        let mut e = Residual::zeros();
        let mut j = SMatrix::<f64, MAX_RESIDUAL, HEADING_DIM>::zeros();
        e[0] = (x[3] - self.scale) / self.sigma;
        j[(0, 3)] = 1.0 / self.sigma;
        UnaryLinear { e, j }
    }
    fn kernel(&self) -> Kernel {
        Kernel::NONE
    }
    fn is_linear(&self) -> bool {
        true
    }
}

/// A zero-mean prior on the offset rate of the heading model (state component 4): the gyro's
/// residual bias is unknown to within `sigma` at the frame start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RatePrior {
    /// Standard deviation, rad/s.
    pub sigma: f64,
}

impl UnaryFactor<HEADING_DIM> for RatePrior {
    fn linearize(&self, x: &HeadingState) -> UnaryLinear<HEADING_DIM> {
        let mut e = Residual::zeros();
        let mut j = SMatrix::<f64, MAX_RESIDUAL, HEADING_DIM>::zeros();
        e[0] = x[4] / self.sigma;
        j[(0, 4)] = 1.0 / self.sigma;
        UnaryLinear { e, j }
    }
    fn kernel(&self) -> Kernel {
        Kernel::NONE
    }
    fn is_linear(&self) -> bool {
        true
    }
}

/// A unary factor of the heading model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum HeadingUnary {
    /// Position fix (or the position prior).
    Position(PositionFix),
    /// Walking-direction fix (or the offset prior).
    Yaw(YawFix),
    /// The step-length scale prior.
    Scale(ScalePrior),
    /// The offset-rate (gyro bias) prior.
    Rate(RatePrior),
}

impl UnaryFactor<HEADING_DIM> for HeadingUnary {
    fn linearize(&self, x: &HeadingState) -> UnaryLinear<HEADING_DIM> {
        match self {
            HeadingUnary::Position(p) => UnaryFactor::<HEADING_DIM>::linearize(p, x),
            HeadingUnary::Yaw(y) => UnaryFactor::<HEADING_DIM>::linearize(y, x),
            HeadingUnary::Scale(k) => k.linearize(x),
            HeadingUnary::Rate(w) => w.linearize(x),
        }
    }
    fn kernel(&self) -> Kernel {
        match self {
            HeadingUnary::Position(p) => p.kernel,
            HeadingUnary::Yaw(y) => y.kernel,
            HeadingUnary::Scale(_) | HeadingUnary::Rate(_) => Kernel::NONE,
        }
    }
    fn is_linear(&self) -> bool {
        true
    }
}

/// One PDR step of the heading model: length (times the scale) along the PDR heading corrected
/// by the offset; the offset integrates its rate over the step, plus the random walks of the
/// offset, the scale and the rate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeadingStep {
    /// Step length, metres.
    pub length: f64,
    /// The step's PDR heading rotated into the map frame, radians.
    pub heading: f64,
    /// Along-track standard deviation, metres.
    pub sigma_along: f64,
    /// Cross-track standard deviation, metres.
    pub sigma_cross: f64,
    /// Standard deviation of the offset change over this step, radians.
    pub sigma_offset: f64,
    /// Standard deviation of the scale change over this step.
    pub sigma_scale: f64,
    /// Time from the previous step to this one, seconds (the offset integrates its rate over
    /// it).
    pub dt: f64,
    /// Standard deviation of the rate change over this step, rad/s.
    pub sigma_rate: f64,
}

impl BetweenFactor<HEADING_DIM> for HeadingStep {
    fn linearize(&self, a: &HeadingState, b: &HeadingState) -> BetweenLinear<HEADING_DIM> {
        let phi = self.heading + b[2];
        let (s, c) = phi.sin_cos();
        let (sh, ch) = self.heading.sin_cos();
        let len = self.length * b[3];
        // r = p_b - p_a - k S [cos phi, sin phi]; whitened in the nominal along/cross frame.
        let rx = b[0] - a[0] - len * c;
        let ry = b[1] - a[1] - len * s;
        // dr/db_offset = -k S [-sin phi, cos phi]; dr/db_scale = -S [cos phi, sin phi].
        let (dx_db, dy_db) = (len * s, -len * c);
        let (dx_dk, dy_dk) = (-self.length * c, -self.length * s);
        let rot = |x: f64, y: f64| (ch * x + sh * y, -sh * x + ch * y);
        let (ra, rc) = rot(rx, ry);
        let (da, dc) = rot(dx_db, dy_db);
        let (ka, kc) = rot(dx_dk, dy_dk);
        let (ia, ic, io, is, iw) = (
            1.0 / self.sigma_along,
            1.0 / self.sigma_cross,
            1.0 / self.sigma_offset,
            1.0 / self.sigma_scale,
            1.0 / self.sigma_rate,
        );
        let mut e = Residual::zeros();
        e[0] = ra * ia;
        e[1] = rc * ic;
        e[2] = (b[2] - a[2] - a[4] * self.dt) * io;
        e[3] = (b[3] - a[3]) * is;
        e[4] = (b[4] - a[4]) * iw;
        let mut ja = SMatrix::<f64, MAX_RESIDUAL, HEADING_DIM>::zeros();
        let mut jb = SMatrix::<f64, MAX_RESIDUAL, HEADING_DIM>::zeros();
        // d(rotated r)/d p_b = R(-h); d/d p_a = -R(-h).
        jb[(0, 0)] = ch * ia;
        jb[(0, 1)] = sh * ia;
        jb[(1, 0)] = -sh * ic;
        jb[(1, 1)] = ch * ic;
        jb[(0, 2)] = da * ia;
        jb[(1, 2)] = dc * ic;
        jb[(0, 3)] = ka * ia;
        jb[(1, 3)] = kc * ic;
        jb[(2, 2)] = io;
        jb[(3, 3)] = is;
        for r in 0..2 {
            for col in 0..2 {
                ja[(r, col)] = -jb[(r, col)];
            }
        }
        jb[(4, 4)] = iw;
        ja[(2, 2)] = -io;
        ja[(2, 4)] = -self.dt * io;
        ja[(3, 3)] = -is;
        ja[(4, 4)] = -iw;
        BetweenLinear { e, ja, jb }
    }
    fn predict(&self, a: &HeadingState) -> HeadingState {
        let offset = a[2] + a[4] * self.dt;
        let phi = self.heading + offset;
        let len = self.length * a[3];
        HeadingState::from([
            a[0] + len * phi.cos(),
            a[1] + len * phi.sin(),
            offset,
            a[3],
            a[4],
        ])
    }
    fn is_linear(&self) -> bool {
        false
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;

    /// The analytic Jacobians of the nonlinear heading step match finite differences.
    #[test]
    fn heading_step_jacobians_match_finite_differences() {
        let f = HeadingStep {
            length: 0.7,
            heading: 0.9,
            sigma_along: 0.05,
            sigma_cross: 0.1,
            sigma_offset: 0.01,
            sigma_scale: 0.002,
            dt: 0.55,
            sigma_rate: 1e-4,
        };
        let a = HeadingState::from([1.0, 2.0, 0.03, 1.02, 0.004]);
        let b = HeadingState::from([1.5, 2.4, 0.05, 1.03, 0.0041]);
        let lin = f.linearize(&a, &b);
        let h = 1e-7;
        for k in 0..HEADING_DIM {
            let mut ap = a;
            ap[k] += h;
            let mut bp = b;
            bp[k] += h;
            let da = (f.linearize(&ap, &b).e - lin.e) / h;
            let db = (f.linearize(&a, &bp).e - lin.e) / h;
            for r in 0..MAX_RESIDUAL {
                assert!((da[r] - lin.ja[(r, k)]).abs() < 1e-4, "ja[{r},{k}]");
                assert!((db[r] - lin.jb[(r, k)]).abs() < 1e-4, "jb[{r},{k}]");
            }
        }
        let pred = f.predict(&a);
        let zero = f.linearize(&a, &pred).e;
        assert!(zero.norm() < 1e-9);
    }

    #[test]
    fn wrap_angle_stays_in_range() {
        assert!((wrap_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_angle(-0.5) + 0.5).abs() < 1e-12);
        assert!((wrap_angle(7.0) - (7.0 - std::f64::consts::TAU)).abs() < 1e-12);
    }
}
