//! Batch reference solver: iteratively reweighted Levenberg-Marquardt over the whole chain.
//!
//! Minimises `sum_between |e|^2 / 2 + sum_unary rho(|e|)` from given initial values. Each
//! iteration computes the IRLS weights `w = rho'(|e|)/|e|` at the current estimate, assembles
//! the full normal equations (block tridiagonal for a chain), damps them
//! (`H + lambda diag(H)`), solves them directly (block Cholesky / Thomas algorithm) and accepts
//! the step when the robust cost does not increase. It stops when the largest step component
//! is below the tolerance: a fixed point of IRLS, i.e. a stationary point of the robust cost.
//! Nothing is cached between iterations: this is the reference the incremental
//! [`super::smoother::ChainSmoother`] is tested against.

use nalgebra::{SMatrix, SVector};

use super::factors::{BetweenFactor, UnaryFactor};
use crate::{Error, Result};

/// Settings of the batch solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatchConfig {
    /// Outer iterations at most.
    pub max_iterations: usize,
    /// Convergence: largest step component (metres or radians).
    pub tolerance: f64,
    /// Initial Levenberg-Marquardt damping.
    pub initial_lambda: f64,
}

impl Default for BatchConfig {
    /// Converges to well below a micrometre on the fusion graphs.
    fn default() -> Self {
        BatchConfig {
            max_iterations: 200,
            tolerance: 1e-10,
            initial_lambda: 1e-6,
        }
    }
}

/// Result of a batch solve.
#[derive(Debug, Clone)]
pub struct BatchSolution<const D: usize> {
    /// The estimate of every state.
    pub states: Vec<SVector<f64, D>>,
    /// Outer iterations run.
    pub iterations: usize,
    /// Robust cost at the solution.
    pub cost: f64,
}

/// Robust cost of the graph at `x`.
pub fn robust_cost<const D: usize, U: UnaryFactor<D>, B: BetweenFactor<D>>(
    x: &[SVector<f64, D>],
    betweens: &[B],
    unaries: &[(usize, U)],
) -> f64 {
    let mut cost = 0.0;
    for (k, b) in betweens.iter().enumerate() {
        cost += 0.5 * b.linearize(&x[k], &x[k + 1]).e.norm_squared();
    }
    for (k, u) in unaries {
        cost += u.kernel().loss(u.linearize(&x[*k]).e.norm());
    }
    cost
}

/// Solves the symmetric block-tridiagonal system with diagonal blocks `diag`, super-diagonal
/// blocks `upper` (`upper[k]` couples `k` and `k + 1`) and right-hand side `rhs`.
/// Returns None when the matrix is not positive definite.
pub fn solve_block_tridiagonal<const D: usize>(
    diag: &[SMatrix<f64, D, D>],
    upper: &[SMatrix<f64, D, D>],
    rhs: &[SVector<f64, D>],
) -> Option<Vec<SVector<f64, D>>> {
    let n = diag.len();
    if n == 0 || upper.len() + 1 != n || rhs.len() != n {
        return None;
    }
    // Forward: S_k = A_k - U_{k-1}^T S_{k-1}^{-1} U_{k-1}; y_k = b_k - U_{k-1}^T S_{k-1}^{-1} y_{k-1}.
    let mut chols = Vec::with_capacity(n);
    let mut y = Vec::with_capacity(n);
    let mut s = diag[0];
    let mut yk = rhs[0];
    for k in 0..n {
        if k > 0 {
            let prev: &nalgebra::Cholesky<f64, nalgebra::Const<D>> = &chols[k - 1];
            let u = upper[k - 1];
            s = diag[k] - u.tr_mul(&prev.solve(&u));
            yk = rhs[k] - u.tr_mul(&prev.solve(&y[k - 1]));
        }
        chols.push(s.cholesky()?);
        y.push(yk);
    }
    // Backward: x_k = S_k^{-1} (y_k - U_k x_{k+1}).
    let mut x = vec![SVector::<f64, D>::zeros(); n];
    x[n - 1] = chols[n - 1].solve(&y[n - 1]);
    for k in (0..n - 1).rev() {
        x[k] = chols[k].solve(&(y[k] - upper[k] * x[k + 1]));
    }
    Some(x)
}

/// Batch IRLS/Levenberg-Marquardt solve of a chain. `betweens[k]` links states `k` and `k+1`;
/// `unaries` are `(state, factor)`.
///
/// # Errors
/// When the sizes disagree, a unary names a missing state, or the system is singular.
pub fn solve<const D: usize, U: UnaryFactor<D>, B: BetweenFactor<D>>(
    init: &[SVector<f64, D>],
    betweens: &[B],
    unaries: &[(usize, U)],
    config: &BatchConfig,
) -> Result<BatchSolution<D>> {
    let n = init.len();
    let bad = |m: String| Error::invalid("<factor graph>", m);
    if n == 0 || betweens.len() + 1 != n {
        return Err(bad(format!(
            "{n} states need {} between factors, got {}",
            n.saturating_sub(1),
            betweens.len()
        )));
    }
    if let Some((k, _)) = unaries.iter().find(|(k, _)| *k >= n) {
        return Err(bad(format!("unary factor on missing state {k}")));
    }
    let mut x = init.to_vec();
    let mut cost = robust_cost(&x, betweens, unaries);
    let mut lambda = config.initial_lambda;
    let mut iterations = 0;
    for _ in 0..config.max_iterations {
        iterations += 1;
        let mut diag = vec![SMatrix::<f64, D, D>::zeros(); n];
        let mut upper = vec![SMatrix::<f64, D, D>::zeros(); n - 1];
        let mut g = vec![SVector::<f64, D>::zeros(); n];
        for (k, b) in betweens.iter().enumerate() {
            let l = b.linearize(&x[k], &x[k + 1]);
            diag[k] += l.ja.tr_mul(&l.ja);
            diag[k + 1] += l.jb.tr_mul(&l.jb);
            upper[k] += l.ja.tr_mul(&l.jb);
            g[k] -= l.ja.tr_mul(&l.e);
            g[k + 1] -= l.jb.tr_mul(&l.e);
        }
        for (k, u) in unaries {
            let l = u.linearize(&x[*k]);
            let w = u.kernel().weight(l.e.norm());
            diag[*k] += w * l.j.tr_mul(&l.j);
            g[*k] -= w * l.j.tr_mul(&l.e);
        }
        let mut accepted = None;
        for _ in 0..30 {
            let damped: Vec<SMatrix<f64, D, D>> = diag
                .iter()
                .map(|h| {
                    let mut d = *h;
                    for i in 0..D {
                        d[(i, i)] += lambda * h[(i, i)];
                    }
                    d
                })
                .collect();
            let step = solve_block_tridiagonal(&damped, &upper, &g)
                .ok_or_else(|| bad("the batch system is singular".into()))?;
            let cand: Vec<SVector<f64, D>> = x.iter().zip(&step).map(|(a, d)| a + d).collect();
            let c = robust_cost(&cand, betweens, unaries);
            if c <= cost * (1.0 + 1e-12) + 1e-15 {
                lambda = (lambda / 10.0).max(1e-12);
                let size = step.iter().map(|d| d.amax()).fold(0.0, f64::max);
                accepted = Some((cand, c, size));
                break;
            }
            lambda *= 10.0;
        }
        match accepted {
            Some((cand, c, size)) => {
                x = cand;
                cost = c;
                if size < config.tolerance {
                    break;
                }
            }
            None => break,
        }
    }
    Ok(BatchSolution {
        states: x,
        iterations,
        cost,
    })
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    /// The block-tridiagonal solver agrees with a dense solve.
    #[test]
    fn block_tridiagonal_matches_dense() {
        let n = 7;
        let mut diag = Vec::new();
        let mut upper = Vec::new();
        let mut rhs = Vec::new();
        for k in 0..n {
            let a = k as f64;
            diag.push(SMatrix::<f64, 3, 3>::new(
                6.0 + a,
                0.5,
                0.1,
                0.5,
                5.0,
                0.3 * a.sin(),
                0.1,
                0.3 * a.sin(),
                4.0,
            ));
            rhs.push(SVector::<f64, 3>::new(a.cos(), 1.0, -a));
            if k + 1 < n {
                upper.push(SMatrix::<f64, 3, 3>::new(
                    -1.0, 0.2, 0.0, 0.1, -1.5, 0.3, 0.0, 0.4, -0.9,
                ));
            }
        }
        let mut dense = DMatrix::<f64>::zeros(3 * n, 3 * n);
        let mut b = nalgebra::DVector::<f64>::zeros(3 * n);
        for k in 0..n {
            dense.view_mut((3 * k, 3 * k), (3, 3)).copy_from(&diag[k]);
            b.rows_mut(3 * k, 3).copy_from(&rhs[k]);
            if k + 1 < n {
                dense
                    .view_mut((3 * k, 3 * k + 3), (3, 3))
                    .copy_from(&upper[k]);
                dense
                    .view_mut((3 * k + 3, 3 * k), (3, 3))
                    .copy_from(&upper[k].transpose());
            }
        }
        let expected = dense.lu().solve(&b).unwrap();
        let got = solve_block_tridiagonal(&diag, &upper, &rhs).unwrap();
        for k in 0..n {
            for i in 0..3 {
                assert!((got[k][i] - expected[3 * k + i]).abs() < 1e-10);
            }
        }
    }
}
