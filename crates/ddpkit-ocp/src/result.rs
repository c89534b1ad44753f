//! Solver outcomes: status, per-iteration records, the solution, observers.

use ddpkit_linalg::Mat;
use serde::Serialize;
use std::time::Duration;

/// Which convergence test fired.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ConvergenceTest {
    /// `‖∇_u J‖_∞ ≤ gradient_tolerance`.
    Gradient,
    /// Predicted reduction `ΔJ_exp(1) ≤ reduction_tolerance · max(1, |J|)`, from a backward
    /// pass with `λ ≤ lambda_min`.
    ExpectedReduction,
}

/// How a solve ended. Every status comes with the best trajectory found.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(rename_all = "kebab-case", tag = "status")]
pub enum Status {
    /// A convergence test fired.
    Converged {
        /// Which one.
        test: ConvergenceTest,
    },
    /// `max_iterations` reached first.
    IterationLimit,
    /// The line search found no acceptable step and the model's predicted reduction is already
    /// negligible (`ΔJ_exp(1) ≤ 10³·reduction_tolerance·max(1, |J|)`): the remaining decrease is
    /// below what the cost evaluation resolves; no further progress possible.
    StepTooSmall,
    /// λ exceeded `lambda_max` without an acceptable step or a positive-definite `Q_uu`.
    ///
    /// The gradient test runs after the iteration's backward pass, so this status can also
    /// end a solve at a trajectory whose [`SolveResult::gradient_norm`] passes the test:
    /// one where no `λ ≤ lambda_max` makes every `Q_uu + λI` positive definite. At a local
    /// minimum whose Hessian `∇²_u J` is positive definite, the exact `Q_uu` (the pivots of
    /// that Hessian's block elimination from the last knot back) are positive definite too, so
    /// such a stationary point is a saddle or degenerate and is not reported as converged.
    RegularizationLimit,
    /// A non-finite number: the dynamics or cost at the nominal trajectory, or the backward
    /// recursion (`Q_u`, `Q_uu`, the expected reduction or the value function `V_x`, `V_xx`
    /// overflowed or became NaN from finite derivatives, or a second-order term was not
    /// finite; no λ mends that). The nominal, the best trajectory found, is returned.
    NumericalFailure {
        /// Knot at which it happened (`N` for the terminal cost; in the backward pass, the
        /// first knot, counting back from `N − 1`, whose expansion is not finite).
        knot: usize,
    },
}

impl Status {
    /// Whether a convergence test fired.
    pub fn converged(&self) -> bool {
        matches!(self, Status::Converged { .. })
    }
    /// A short machine-readable name: `converged`, `iteration-limit`, `step-too-small`,
    /// `regularization-limit`, `numerical-failure`.
    pub fn name(&self) -> &'static str {
        match self {
            Status::Converged { .. } => "converged",
            Status::IterationLimit => "iteration-limit",
            Status::StepTooSmall => "step-too-small",
            Status::RegularizationLimit => "regularization-limit",
            Status::NumericalFailure { .. } => "numerical-failure",
        }
    }
    /// Human-readable description.
    pub fn describe(&self) -> String {
        match self {
            Status::Converged { test } => match test {
                ConvergenceTest::Gradient => "converged (gradient norm)".into(),
                ConvergenceTest::ExpectedReduction => "converged (expected reduction)".into(),
            },
            Status::IterationLimit => "iteration limit reached".into(),
            Status::StepTooSmall => "no progress: step too small".into(),
            Status::RegularizationLimit => "no progress: regularization at its maximum".into(),
            Status::NumericalFailure { knot } => {
                format!(
                    "numerical failure: non-finite dynamics, cost or backward pass at knot {knot}"
                )
            }
        }
    }
}

/// The kind of Q-function expansion an iteration used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Phase {
    /// Gauss–Newton (iLQR): first-order dynamics, Gauss–Newton cost Hessian.
    GaussNewton,
    /// Full second order (DDP): exact cost Hessian plus `V_x·f_zz` dynamics terms.
    Exact,
}

/// One iteration, as given to observers and kept in [`SolveResult::log`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct IterationRecord {
    /// Iteration number, from 1.
    pub iteration: usize,
    /// Cost of the nominal trajectory the iteration started from.
    pub cost_before: f64,
    /// Cost after the iteration (equal to `cost_before` when no step was accepted).
    pub cost: f64,
    /// `‖∇_u J‖_∞` at the starting nominal (with bounds, of the projected-gradient residual;
    /// see [`Settings::gradient_tolerance`](crate::Settings)).
    pub gradient_norm: f64,
    /// λ used by the successful backward pass.
    pub lambda: f64,
    /// Accepted step size α (0 when no step was accepted).
    pub alpha: f64,
    /// Predicted reduction for the accepted α (or for α = 1 when none was accepted).
    pub expected_reduction: f64,
    /// Actual reduction `J_before − J_after` (0 when none was accepted).
    pub actual_reduction: f64,
    /// Whether a step was accepted.
    pub accepted: bool,
    /// Expansion used.
    pub phase: Phase,
    /// Wall time of the whole iteration.
    pub time_ms: f64,
    /// Of which: derivatives at all knots.
    pub derivatives_ms: f64,
    /// Of which: backward pass(es), including any DDP second-order terms computed there.
    pub backward_ms: f64,
    /// Of which: forward pass / line search.
    pub forward_ms: f64,
    /// Backward passes run: 1, plus one per failed pass (λ raised and the pass restarted) and
    /// one per redo after a phase change of the curvature.
    pub backward_passes: usize,
}

/// Receives each iteration as it happens (argmin-style observer; it never holds the solver).
/// `Send`, because with several threads the solve, and with it the observer, runs on a thread
/// of the solver's pool.
pub trait Observer: Send {
    /// Called once per iteration, after the step decision.
    fn observe(&mut self, record: &IterationRecord);
}

impl<F: FnMut(&IterationRecord) + Send> Observer for F {
    fn observe(&mut self, record: &IterationRecord) {
        self(record)
    }
}

/// The outcome of a solve.
#[derive(Debug, Clone)]
pub struct SolveResult {
    /// How it ended.
    pub status: Status,
    /// Iterations performed.
    pub iterations: usize,
    /// Cost of the returned trajectory (the best found).
    pub cost: f64,
    /// `‖∇_u J‖_∞` at the returned trajectory (NaN if it could not be evaluated, as when its
    /// derivatives are not finite; with bounds, of the projected-gradient residual, see
    /// [`Settings::gradient_tolerance`](crate::Settings)). With
    /// [`Settings::final_gradient`](crate::Settings) off, a solve that ends at the iteration
    /// limit after an accepted step reports the gradient at the start of its last iteration,
    /// one trajectory behind the returned one.
    pub gradient_norm: f64,
    /// States `x_0 … x_N`.
    pub xs: Vec<Vec<f64>>,
    /// Controls `u_0 … u_{N−1}`.
    pub us: Vec<Vec<f64>>,
    /// Feed-forward gains `k_k` of the last backward pass.
    pub k: Vec<Vec<f64>>,
    /// Feedback gains `K_k` (nu × nx) of the last backward pass: the local policy
    /// `u = ū_k + K_k (x − x̄_k)`.
    pub gains: Vec<Mat<f64>>,
    /// Per-iteration log.
    pub log: Vec<IterationRecord>,
    /// Wall time of the solve, up to (not including) the copies of the trajectories, gains and
    /// log into this result.
    pub solve_time: Duration,
}

impl SolveResult {
    /// A result with no trajectory (status `IterationLimit`, zero iterations, NaN cost), the
    /// storage that [`Solver::solve_into`](crate::Solver::solve_into) fills.
    pub fn empty() -> Self {
        Self {
            status: Status::IterationLimit,
            iterations: 0,
            cost: f64::NAN,
            gradient_norm: f64::NAN,
            xs: Vec::new(),
            us: Vec::new(),
            k: Vec::new(),
            gains: Vec::new(),
            log: Vec::new(),
            solve_time: Duration::ZERO,
        }
    }
}
