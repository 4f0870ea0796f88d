//! Incremental smoother for chain-structured factor graphs, in the manner of iSAM2.
//!
//! The graphs of both fusion models are chains: one state per step, a between factor for each
//! pair of consecutive steps and unary factors (fixes, priors) on single steps. Eliminating the
//! states in time order gives a Bayes tree that is a path whose root is the newest state, and
//! every clique holds one state and its successor. This module is that Bayes tree, stored as
//! arrays:
//!
//! - for each state `k`, the Gaussian message `(L_k, eta_k)` produced by eliminating states
//!   `0..k` onto `k` (information form, in the coordinates `delta_k = x_k - lin_k` around the
//!   linearisation point `lin_k`);
//! - the conditional `delta_k = d_k - G_k delta_{k+1}` left by eliminating `k`.
//!
//! An update adds states and factors, then re-eliminates only from the oldest state whose
//! factors changed (for a new step: the previous root only, O(1)), and back-substitutes from
//! the root towards the past, stopping where the change of the parent's solution since the child
//! was last solved falls below the wildfire threshold (iSAM2's partial back-substitution). The
//! per-step cost therefore depends on how far a new fix moves the past, not on the walk length.
//!
//! Relinearisation (iSAM2's fluid relinearisation): after each solve the states whose solution
//! changed are checked: a state touching a nonlinear factor whose `|delta|` exceeds
//! `relinearize_threshold` is relinearised (`lin += delta`), and every robust unary factor whose
//! IRLS weight at the current estimate differs from the weight it was linearised with by more
//! than `weight_threshold` gets the new weight; both mark the chain dirty from that state and the
//! update iterates (at most `max_iterations` times). [`ChainSmoother::converge`] iterates to a
//! fixed point over the whole chain, which is the solution of a batch IRLS/Levenberg-Marquardt
//! solve started from the same initial values.

use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

use super::factors::{BetweenFactor, UnaryFactor};
use crate::{Error, Result};

/// Marker for "no unary factor" in the per-state linked lists.
const NO_FACTOR: u32 = u32::MAX;

/// Tunables of the incremental smoother.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SmootherConfig {
    /// Relinearise a state touching a nonlinear factor when a component of its solution moved
    /// farther than this from the linearisation point (metres or radians).
    pub relinearize_threshold: f64,
    /// Re-weight a robust factor when its IRLS weight changed by more than this.
    pub weight_threshold: f64,
    /// Stop back-substitution where the parent's solution changed by less than this (metres
    /// or radians) since the child was last solved.
    pub wildfire_threshold: f64,
    /// Re-elimination passes per update (relinearisation and re-weighting iterate).
    pub max_iterations: usize,
    /// Weight a new robust factor starts with.
    pub new_factor_weight: NewFactorWeight,
}

/// The IRLS weight a robust factor gets when it is added.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NewFactorWeight {
    /// The kernel's weight at the current estimate (what GTSAM's ISAM2 does: new factors are
    /// linearised at the current values). A correct fix arriving after more drift than the
    /// kernel's threshold is then never admitted.
    AtEstimate,
    /// Weight 1 (IRLS started from the least-squares solution, per new factor): the update
    /// first moves towards the fix, then re-weights it at the moved estimate, so a correct fix
    /// after long drift is admitted and a gross outlier, still far after the move, is rejected.
    LeastSquares,
}

impl NewFactorWeight {
    /// The name used in config files and the factor log.
    pub fn name(self) -> &'static str {
        match self {
            NewFactorWeight::AtEstimate => "at_estimate",
            NewFactorWeight::LeastSquares => "least_squares",
        }
    }
}

impl std::str::FromStr for NewFactorWeight {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, Self::Err> {
        match s {
            "at_estimate" => Ok(NewFactorWeight::AtEstimate),
            "least_squares" => Ok(NewFactorWeight::LeastSquares),
            o => Err(format!("`{o}` is not one of at_estimate|least_squares")),
        }
    }
}

impl Default for SmootherConfig {
    /// Tuned to keep the incremental estimate within a millimetre of the batch optimum on
    /// walks with a fix every few steps, at a few microseconds per step. New robust factors
    /// start at weight 1 ([`NewFactorWeight::LeastSquares`]): the fusion admits a fix only after
    /// its innovation gate (which weighs it against the estimate's marginal), so an admitted fix
    /// is believed first and re-weighted at the moved estimate. The one default of `run`, `fuse`
    /// and the tests; the factor log records it (`solver` row).
    fn default() -> Self {
        SmootherConfig {
            relinearize_threshold: 1e-3,
            weight_threshold: 1e-4,
            wildfire_threshold: 1e-6,
            max_iterations: 8,
            new_factor_weight: NewFactorWeight::LeastSquares,
        }
    }
}

impl SmootherConfig {
    /// Checks ranges.
    ///
    /// # Errors
    /// [`Error::Config`] naming the bad value.
    pub fn validate(&self) -> Result<()> {
        for (name, v) in [
            ("relinearize_threshold", self.relinearize_threshold),
            ("weight_threshold", self.weight_threshold),
            ("wildfire_threshold", self.wildfire_threshold),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::Config(format!(
                    "smoother.{name} must be >= 0 and finite, got {v}"
                )));
            }
        }
        if self.max_iterations == 0 {
            return Err(Error::Config("smoother.max_iterations must be >= 1".into()));
        }
        Ok(())
    }
}

/// What one update did (for profiling and tests).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct UpdateStats {
    /// Elimination passes run.
    pub iterations: usize,
    /// States re-eliminated (summed over passes).
    pub eliminated: usize,
    /// States whose solution was recomputed (summed over passes).
    pub solved: usize,
    /// States relinearised.
    pub relinearized: usize,
    /// Robust factors re-weighted.
    pub reweighted: usize,
}

#[derive(Debug, Clone)]
struct Node<const D: usize, B> {
    lin: SVector<f64, D>,
    init: SVector<f64, D>,
    delta: SVector<f64, D>,
    parent_used: SVector<f64, D>,
    msg_info: SMatrix<f64, D, D>,
    msg_vec: SVector<f64, D>,
    cond_g: SMatrix<f64, D, D>,
    cond_d: SVector<f64, D>,
    /// Factor between the previous state and this one (None for state 0).
    between: Option<B>,
    first_unary: u32,
}

#[derive(Debug, Clone)]
struct UnaryEntry<U> {
    node: usize,
    next: u32,
    weight: f64,
    factor: U,
}

/// The incremental chain smoother over states of dimension `D`.
#[derive(Debug, Clone)]
pub struct ChainSmoother<const D: usize, U, B> {
    config: SmootherConfig,
    nodes: Vec<Node<D, B>>,
    unaries: Vec<UnaryEntry<U>>,
    /// Oldest state whose elimination is stale (== len when none).
    dirty: usize,
    /// Oldest state whose solution changed in the last back-substitution.
    changed_low: usize,
    /// Information matrix of the newest state from its last elimination (its marginal).
    root_info: SMatrix<f64, D, D>,
    /// The state `root_info` belongs to (usize::MAX before any elimination).
    root_node: usize,
}

/// Inverse of a symmetric positive-definite matrix through `h = L diag(d) L^T` with a unit
/// lower `L`; None when a pivot `d_j` is not positive and finite (where a Cholesky
/// factorisation fails). Each elimination solves with it; with nalgebra's generic `Cholesky`
/// in its place the fusion of the shared walks took 1.6-1.8x as long (docs/ARCHITECTURE.md).
#[allow(clippy::needless_range_loop)] // triangular index loops, written as the formulas
fn spd_inverse<const D: usize>(h: &SMatrix<f64, D, D>) -> Option<SMatrix<f64, D, D>> {
    // Factor: d_j = h_jj - sum_k l_jk^2 d_k, l_ij = (h_ij - sum_k l_ik l_jk d_k) / d_j.
    let mut l = [[0.0; D]; D];
    let mut d = [0.0; D];
    let mut d_inv = [0.0; D];
    for j in 0..D {
        let mut pivot = h[(j, j)];
        for k in 0..j {
            pivot -= l[j][k] * l[j][k] * d[k];
        }
        if !(pivot > 0.0 && pivot.is_finite()) {
            return None;
        }
        d[j] = pivot;
        d_inv[j] = 1.0 / pivot;
        for i in j + 1..D {
            let mut s = h[(i, j)];
            for k in 0..j {
                s -= l[i][k] * l[j][k] * d[k];
            }
            l[i][j] = s * d_inv[j];
        }
    }
    // M = L^-1 (unit lower triangular), then h^-1 = M^T diag(1 / d) M.
    let mut m = [[0.0; D]; D];
    for j in 0..D {
        m[j][j] = 1.0;
        for i in j + 1..D {
            let mut s = 0.0;
            for k in j..i {
                s -= l[i][k] * m[k][j];
            }
            m[i][j] = s;
        }
    }
    let mut inv = SMatrix::<f64, D, D>::zeros();
    for i in 0..D {
        for j in 0..=i {
            let mut s = 0.0;
            for k in i..D {
                s += m[k][i] * d_inv[k] * m[k][j];
            }
            inv[(i, j)] = s;
            inv[(j, i)] = s;
        }
    }
    Some(inv)
}

fn graph_error(message: String) -> Error {
    Error::invalid("<factor graph>", message)
}

impl<const D: usize, U: UnaryFactor<D>, B: BetweenFactor<D>> ChainSmoother<D, U, B> {
    /// An empty smoother.
    ///
    /// # Errors
    /// [`Error::Config`] for an invalid configuration.
    pub fn new(config: SmootherConfig) -> Result<Self> {
        config.validate()?;
        Ok(ChainSmoother {
            config,
            nodes: Vec::new(),
            unaries: Vec::new(),
            dirty: 0,
            changed_low: 0,
            root_info: SMatrix::zeros(),
            root_node: usize::MAX,
        })
    }

    /// Number of states.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// True when there is no state.
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// Number of factors (between and unary).
    pub fn factor_count(&self) -> usize {
        self.nodes.len().saturating_sub(1) + self.unaries.len()
    }

    fn new_node(init: SVector<f64, D>, between: Option<B>) -> Node<D, B> {
        Node {
            lin: init,
            init,
            delta: SVector::zeros(),
            parent_used: SVector::zeros(),
            msg_info: SMatrix::zeros(),
            msg_vec: SVector::zeros(),
            cond_g: SMatrix::zeros(),
            cond_d: SVector::zeros(),
            between,
            first_unary: NO_FACTOR,
        }
    }

    /// Adds the first state with its initial value; returns its index (0).
    ///
    /// # Errors
    /// When the smoother already has states.
    pub fn push_first(&mut self, init: SVector<f64, D>) -> Result<usize> {
        if !self.nodes.is_empty() {
            return Err(graph_error("the first state exists already".into()));
        }
        self.nodes.push(Self::new_node(init, None));
        self.dirty = 0;
        Ok(0)
    }

    /// Appends a state linked to the newest one by `between`, initialised at the prediction of
    /// `between` from the newest estimate. Returns the new index.
    ///
    /// # Errors
    /// When the smoother has no state yet.
    pub fn push(&mut self, between: B) -> Result<usize> {
        let last = self
            .nodes
            .len()
            .checked_sub(1)
            .ok_or_else(|| graph_error("a between factor needs a previous state".into()))?;
        let init = between.predict(&self.estimate(last));
        self.nodes.push(Self::new_node(init, Some(between)));
        self.dirty = self.dirty.min(last);
        Ok(last + 1)
    }

    /// Replaces the between factor that links state `node - 1` to state `node` (a factor whose
    /// noise is known better only later); the chain is re-eliminated from `node - 1` at the next
    /// update.
    ///
    /// # Errors
    /// When `node` is 0 or does not exist.
    pub fn replace_between(&mut self, node: usize, between: B) -> Result<()> {
        if node == 0 || node >= self.nodes.len() {
            return Err(graph_error(format!(
                "no between factor into state {node} ({} states)",
                self.nodes.len()
            )));
        }
        self.nodes[node].between = Some(between);
        self.dirty = self.dirty.min(node - 1);
        Ok(())
    }

    /// Adds a unary factor on state `node`, starting with the weight of the configured
    /// [`NewFactorWeight`].
    ///
    /// # Errors
    /// When `node` does not exist.
    pub fn add_unary(&mut self, node: usize, factor: U) -> Result<()> {
        self.add_unary_with(node, factor, self.config.new_factor_weight)
    }

    /// Adds a unary factor on state `node` starting with the weight rule `start`.
    ///
    /// # Errors
    /// When `node` does not exist.
    pub fn add_unary_with(&mut self, node: usize, factor: U, start: NewFactorWeight) -> Result<()> {
        if node >= self.nodes.len() {
            return Err(graph_error(format!(
                "unary factor on state {node}, but only {} states exist",
                self.nodes.len()
            )));
        }
        let weight = match start {
            NewFactorWeight::AtEstimate => {
                let x = self.estimate(node);
                factor.kernel().weight(factor.linearize(&x).e.norm())
            }
            NewFactorWeight::LeastSquares => 1.0,
        };
        let index = u32::try_from(self.unaries.len())
            .map_err(|_| graph_error("too many unary factors".into()))?;
        self.unaries.push(UnaryEntry {
            node,
            next: self.nodes[node].first_unary,
            weight,
            factor,
        });
        self.nodes[node].first_unary = index;
        self.dirty = self.dirty.min(node);
        Ok(())
    }

    /// Reserves room for `states` more states and `unaries` more unary factors. A chain whose
    /// final size is known (a factor log replayed) then never reallocates while it grows: a
    /// reallocation copies the whole chain inside one update, which shows as a spike at every
    /// power-of-two length.
    pub fn reserve(&mut self, states: usize, unaries: usize) {
        self.nodes.reserve(states);
        self.unaries.reserve(unaries);
    }

    /// Heap bytes held by the states and factors (for memory-per-step reports).
    pub fn memory_bytes(&self) -> usize {
        self.nodes.capacity() * std::mem::size_of::<Node<D, B>>()
            + self.unaries.capacity() * std::mem::size_of::<UnaryEntry<U>>()
    }

    /// Marginal covariance of the newest state (the inverse of its information after its last
    /// elimination: the root of the Bayes tree holds it at no extra cost; weights and
    /// linearisation are those of that elimination). None when the newest state was not
    /// eliminated yet (no [`ChainSmoother::update`] since it was pushed) or the information is
    /// singular.
    pub fn newest_covariance(&self) -> Option<SMatrix<f64, D, D>> {
        if self.nodes.is_empty() || self.root_node != self.nodes.len() - 1 {
            return None;
        }
        spd_inverse(&self.root_info)
    }

    /// Current estimate of state `k` (panics on a bad index, like slice indexing).
    pub fn estimate(&self, k: usize) -> SVector<f64, D> {
        self.nodes[k].lin + self.nodes[k].delta
    }

    /// All current estimates, oldest first.
    pub fn estimates(&self) -> Vec<SVector<f64, D>> {
        self.nodes.iter().map(|n| n.lin + n.delta).collect()
    }

    /// Initial values the states were created with (for a batch solve from the same start).
    pub fn initial_values(&self) -> Vec<SVector<f64, D>> {
        self.nodes.iter().map(|n| n.init).collect()
    }

    /// The between factors in order: element `k` links state `k` to `k + 1`.
    pub fn between_factors(&self) -> Vec<B> {
        self.nodes
            .iter()
            .filter_map(|n| n.between.clone())
            .collect()
    }

    /// The unary factors with their state and current IRLS weight, in insertion order.
    pub fn unary_factors(&self) -> impl Iterator<Item = (usize, &U, f64)> {
        self.unaries.iter().map(|u| (u.node, &u.factor, u.weight))
    }

    /// Solves the same graph in batch ([`super::batch::solve`]) from the initial values the
    /// states were created with: the reference for this smoother.
    ///
    /// # Errors
    /// As [`super::batch::solve`].
    pub fn batch_solve(
        &self,
        config: &super::batch::BatchConfig,
    ) -> Result<super::batch::BatchSolution<D>> {
        let unaries: Vec<(usize, U)> = self
            .unaries
            .iter()
            .map(|u| (u.node, u.factor.clone()))
            .collect();
        super::batch::solve(
            &self.initial_values(),
            &self.between_factors(),
            &unaries,
            config,
        )
    }

    /// Eliminates state `k` given its incoming message, leaving its conditional and the
    /// message into `k + 1`.
    fn eliminate(&mut self, k: usize) -> Result<()> {
        let n = self.nodes.len();
        let mut h = self.nodes[k].msg_info;
        let mut g = self.nodes[k].msg_vec;
        let lin_k = self.nodes[k].lin;
        let mut u = self.nodes[k].first_unary;
        while u != NO_FACTOR {
            let entry = &self.unaries[u as usize];
            let l = entry.factor.linearize(&lin_k);
            h += entry.weight * l.j.tr_mul(&l.j);
            g -= entry.weight * l.j.tr_mul(&l.e);
            u = entry.next;
        }
        if k + 1 < n {
            let next_lin = self.nodes[k + 1].lin;
            let between = self.nodes[k + 1]
                .between
                .as_ref()
                .ok_or_else(|| graph_error(format!("state {} has no between factor", k + 1)))?;
            let l = between.linearize(&lin_k, &next_lin);
            h += l.ja.tr_mul(&l.ja);
            g -= l.ja.tr_mul(&l.e);
            let h_ab = l.ja.tr_mul(&l.jb);
            let h_inv = spd_inverse(&h).ok_or_else(|| {
                graph_error(format!(
                    "state {k} is not determined (singular information)"
                ))
            })?;
            let cond_g = h_inv * h_ab;
            let cond_d = h_inv * g;
            let info = l.jb.tr_mul(&l.jb) - h_ab.tr_mul(&cond_g);
            let vec = -l.jb.tr_mul(&l.e) - h_ab.tr_mul(&cond_d);
            let next = &mut self.nodes[k + 1];
            next.msg_info = (info + info.transpose()) * 0.5;
            next.msg_vec = vec;
            let node = &mut self.nodes[k];
            node.cond_g = cond_g;
            node.cond_d = cond_d;
        } else {
            let h_inv = spd_inverse(&h).ok_or_else(|| {
                graph_error(format!(
                    "the newest state {k} is not determined (no prior or fix reaches it)"
                ))
            })?;
            self.root_info = h;
            self.root_node = k;
            let node = &mut self.nodes[k];
            node.cond_d = h_inv * g;
            node.cond_g = SMatrix::zeros();
        }
        Ok(())
    }

    /// Back-substitutes from the root; states older than `dirty` are solved only while their
    /// parent moved by more than `wildfire` (0 and `full` = every state). Returns states solved.
    fn back_substitute(&mut self, dirty: usize, wildfire: f64, full: bool) -> usize {
        let n = self.nodes.len();
        let root = n - 1;
        self.nodes[root].delta = self.nodes[root].cond_d;
        self.changed_low = root;
        let mut solved = 1;
        for k in (0..root).rev() {
            let parent = self.nodes[k + 1].delta;
            let node = &mut self.nodes[k];
            if !full && k < dirty && (parent - node.parent_used).amax() <= wildfire {
                break;
            }
            node.delta = node.cond_d - node.cond_g * parent;
            node.parent_used = parent;
            self.changed_low = k;
            solved += 1;
        }
        solved
    }

    fn touches_nonlinear(&self, k: usize) -> bool {
        let own = self.nodes[k]
            .between
            .as_ref()
            .is_some_and(|b| !b.is_linear());
        let next = self
            .nodes
            .get(k + 1)
            .and_then(|n| n.between.as_ref())
            .is_some_and(|b| !b.is_linear());
        let mut u = self.nodes[k].first_unary;
        let mut unary = false;
        while u != NO_FACTOR {
            unary |= !self.unaries[u as usize].factor.is_linear();
            u = self.unaries[u as usize].next;
        }
        own || next || unary
    }

    /// Relinearises and re-weights states `from..len` against the thresholds; returns the new
    /// dirty index (len when nothing changed) and what was done.
    fn relinearize(
        &mut self,
        from: usize,
        relin: f64,
        reweight: f64,
        stats: &mut UpdateStats,
    ) -> usize {
        let n = self.nodes.len();
        let mut dirty = n;
        for k in from..n {
            if self.touches_nonlinear(k) && self.nodes[k].delta.amax() > relin {
                let node = &mut self.nodes[k];
                node.lin += node.delta;
                node.delta = SVector::zeros();
                dirty = dirty.min(k.saturating_sub(1));
                stats.relinearized += 1;
            }
            let x = self.estimate(k);
            let mut u = self.nodes[k].first_unary;
            while u != NO_FACTOR {
                let entry = &mut self.unaries[u as usize];
                if entry.factor.kernel().kind != super::robust::KernelKind::None {
                    let w = entry
                        .factor
                        .kernel()
                        .weight(entry.factor.linearize(&x).e.norm());
                    if (w - entry.weight).abs() > reweight {
                        entry.weight = w;
                        dirty = dirty.min(k);
                        stats.reweighted += 1;
                    }
                }
                u = entry.next;
            }
        }
        dirty
    }

    /// Incorporates everything added since the last update.
    ///
    /// # Errors
    /// When a state is not determined by its factors (e.g. no prior anywhere).
    pub fn update(&mut self) -> Result<UpdateStats> {
        let mut stats = UpdateStats::default();
        let n = self.nodes.len();
        if n == 0 {
            return Ok(stats);
        }
        for _ in 0..self.config.max_iterations {
            if self.dirty >= n {
                break;
            }
            let dirty = self.dirty;
            for k in dirty..n {
                self.eliminate(k)?;
            }
            stats.eliminated += n - dirty;
            stats.solved += self.back_substitute(dirty, self.config.wildfire_threshold, false);
            stats.iterations += 1;
            self.dirty = self.relinearize(
                self.changed_low,
                self.config.relinearize_threshold,
                self.config.weight_threshold,
                &mut stats,
            );
        }
        Ok(stats)
    }

    /// Iterates relinearisation, re-weighting and full back-substitution over the whole chain
    /// until nothing moves by more than `tolerance` (at most `max_iterations` passes): the batch
    /// fixed point reached from the incremental state. Returns the passes run.
    ///
    /// # Errors
    /// As [`ChainSmoother::update`].
    pub fn converge(&mut self, tolerance: f64, max_iterations: usize) -> Result<usize> {
        let n = self.nodes.len();
        if n == 0 {
            return Ok(0);
        }
        let mut stats = UpdateStats::default();
        for pass in 0..max_iterations {
            let dirty = self.dirty.min(n);
            for k in dirty..n {
                self.eliminate(k)?;
            }
            let before: Vec<SVector<f64, D>> = self.estimates();
            self.back_substitute(dirty, 0.0, true);
            let moved = self
                .estimates()
                .iter()
                .zip(&before)
                .map(|(a, b)| (a - b).amax())
                .fold(0.0, f64::max);
            self.dirty = self.relinearize(0, tolerance, tolerance, &mut stats);
            if self.dirty >= n && moved <= tolerance {
                return Ok(pass + 1);
            }
        }
        Ok(max_iterations)
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)] // tests fail loudly on purpose
mod tests {
    use super::*;
    use crate::fusion::factors::{PositionFix, Translation};
    use crate::fusion::robust::Kernel;

    fn fix(x: f64, y: f64, s: f64, kernel: Kernel) -> PositionFix {
        PositionFix {
            z: [x, y],
            sigma: [s, s],
            kernel,
        }
    }

    /// Two states, prior on the first, a fix on the second: the closed-form weighted mean.
    #[test]
    fn two_state_chain_gives_weighted_mean() {
        let mut s: ChainSmoother<2, PositionFix, Translation> =
            ChainSmoother::new(SmootherConfig::default()).unwrap();
        s.push_first(SVector::<f64, 2>::new(0.0, 0.0)).unwrap();
        s.add_unary(0, fix(0.0, 0.0, 1.0, Kernel::NONE)).unwrap();
        s.push(Translation {
            d: [1.0, 0.0],
            sigma: [1.0, 1.0],
        })
        .unwrap();
        s.add_unary(1, fix(3.0, 0.0, 1.0, Kernel::NONE)).unwrap();
        s.update().unwrap();
        // Minimise x0^2 + (x1-x0-1)^2 + (x1-3)^2: x0 = 2/3, x1 = 7/3.
        assert!((s.estimate(0)[0] - 2.0 / 3.0).abs() < 1e-12);
        assert!((s.estimate(1)[0] - 7.0 / 3.0).abs() < 1e-12);
        assert!(s.estimate(1)[1].abs() < 1e-12);
    }

    /// `spd_inverse` against nalgebra's Cholesky on random SPD matrices of the sizes both models
    /// use (and 1, 3, 4), and None where a Cholesky factorisation fails.
    #[test]
    fn spd_inverse_matches_cholesky_and_refuses_what_cholesky_refuses() {
        use rand::{RngExt, SeedableRng};
        fn check<const D: usize>(rng: &mut rand_chacha::ChaCha8Rng) {
            for _ in 0..50 {
                let a = SMatrix::<f64, D, D>::from_fn(|_, _| rng.random_range(-1.0..1.0));
                let h = a * a.transpose() + SMatrix::<f64, D, D>::identity() * 1e-3;
                let ours = spd_inverse(&h).unwrap();
                let theirs = h.cholesky().unwrap().inverse();
                let scale = theirs.amax();
                assert!(
                    (ours - theirs).amax() <= 1e-9 * scale,
                    "{D}x{D}: {ours} vs {theirs}"
                );
                assert_eq!(ours, ours.transpose());
            }
            // Positive semi-definite of rank D - 1, indefinite, and not finite.
            let mut v = SVector::<f64, D>::zeros();
            v[D - 1] = 1.0;
            let singular = SMatrix::<f64, D, D>::identity() - v * v.transpose();
            assert!(spd_inverse(&singular).is_none());
            assert!(spd_inverse(&(-SMatrix::<f64, D, D>::identity())).is_none());
            let mut nan = SMatrix::<f64, D, D>::identity();
            nan[(0, 0)] = f64::NAN;
            assert!(spd_inverse(&nan).is_none());
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        check::<1>(&mut rng);
        check::<2>(&mut rng);
        check::<3>(&mut rng);
        check::<4>(&mut rng);
        check::<5>(&mut rng);
    }

    #[test]
    fn undetermined_chain_is_an_error_not_a_panic() {
        let mut s: ChainSmoother<2, PositionFix, Translation> =
            ChainSmoother::new(SmootherConfig::default()).unwrap();
        s.push_first(SVector::<f64, 2>::zeros()).unwrap();
        s.push(Translation {
            d: [1.0, 0.0],
            sigma: [1.0, 1.0],
        })
        .unwrap();
        let e = s.update().unwrap_err().to_string();
        assert!(e.contains("not determined"), "{e}");
        assert!(s.add_unary(5, fix(0.0, 0.0, 1.0, Kernel::NONE)).is_err());
    }

    /// Replacing a between factor already eliminated gives the chain built with it from the
    /// start, and a missing factor is an error.
    #[test]
    fn replaced_between_equals_the_chain_built_with_it() {
        let tight = Translation {
            d: [1.0, 0.0],
            sigma: [0.1, 0.1],
        };
        let loose = Translation {
            sigma: [0.5, 0.5],
            ..tight
        };
        let build = |second: Translation| {
            let mut s: ChainSmoother<2, PositionFix, Translation> =
                ChainSmoother::new(SmootherConfig::default()).unwrap();
            s.push_first(SVector::<f64, 2>::zeros()).unwrap();
            s.add_unary(0, fix(0.0, 0.0, 0.1, Kernel::NONE)).unwrap();
            s.push(tight).unwrap();
            s.push(second).unwrap();
            s.update().unwrap();
            s.push(tight).unwrap();
            s.add_unary(3, fix(2.4, 0.0, 0.1, Kernel::NONE)).unwrap();
            s.update().unwrap();
            s
        };
        let mut replaced = build(tight);
        let reference = build(loose);
        assert!((replaced.estimate(2)[0] - reference.estimate(2)[0]).abs() > 0.05);
        replaced.replace_between(2, loose).unwrap();
        replaced.update().unwrap();
        for k in 0..4 {
            assert!(
                (replaced.estimate(k) - reference.estimate(k)).norm() < 1e-9,
                "state {k}"
            );
        }
        assert!(replaced.replace_between(0, loose).is_err());
        assert!(replaced.replace_between(4, loose).is_err());
    }

    /// A new step without a fix costs one elimination and one solve (the wildfire stops at once).
    #[test]
    fn step_without_fix_touches_only_the_root() {
        let mut s: ChainSmoother<2, PositionFix, Translation> =
            ChainSmoother::new(SmootherConfig::default()).unwrap();
        s.push_first(SVector::<f64, 2>::zeros()).unwrap();
        s.add_unary(0, fix(0.0, 0.0, 0.5, Kernel::NONE)).unwrap();
        let t = Translation {
            d: [0.7, 0.1],
            sigma: [0.1, 0.1],
        };
        for _ in 0..50 {
            s.push(t).unwrap();
            s.update().unwrap();
        }
        s.push(t).unwrap();
        let stats = s.update().unwrap();
        assert_eq!(stats.eliminated, 2);
        assert!(stats.solved <= 2, "{stats:?}");
        assert!((s.estimate(51)[0] - 51.0 * 0.7).abs() < 1e-9);
    }

    /// A chain grown within what was reserved keeps its storage (no reallocation while it
    /// grows) and solves as one grown without the reservation.
    #[test]
    fn reserved_chain_grows_without_reallocating() {
        let t = Translation {
            d: [0.7, 0.1],
            sigma: [0.1, 0.1],
        };
        let grow = |reserve: bool| {
            let mut s: ChainSmoother<2, PositionFix, Translation> =
                ChainSmoother::new(SmootherConfig::default()).unwrap();
            if reserve {
                s.reserve(300, 101);
            }
            s.push_first(SVector::<f64, 2>::zeros()).unwrap();
            s.add_unary(0, fix(0.0, 0.0, 0.5, Kernel::NONE)).unwrap();
            let reserved = s.memory_bytes();
            for k in 1..300 {
                s.push(t).unwrap();
                if k % 3 == 0 {
                    s.add_unary(k, fix(0.7 * k as f64, 0.2, 0.3, Kernel::NONE))
                        .unwrap();
                }
                s.update().unwrap();
            }
            (s, reserved)
        };
        let (reserved, bytes) = grow(true);
        assert_eq!(reserved.memory_bytes(), bytes);
        let (grown, _) = grow(false);
        assert!(grown.memory_bytes() != bytes);
        for k in 0..300 {
            assert_eq!(reserved.estimate(k), grown.estimate(k), "state {k}");
        }
    }
}
