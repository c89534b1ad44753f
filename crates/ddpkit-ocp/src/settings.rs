//! Solver settings shared by iLQR and DDP.

use crate::error::ProblemError;
use ddpkit_ad::setting_number;

/// The largest [`Settings::threads`]: each thread gets its own derivative workspace, and
/// more threads than cores or knots gain nothing.
pub const MAX_THREADS: usize = 1024;

/// The default [`Settings::max_workspace_bytes`]: 8 GiB (about 640,000 knots of the Panda).
pub const DEFAULT_MAX_WORKSPACE_BYTES: u64 = 8 << 30;

/// Settings of the shared iLQR/DDP outer loop. Build with [`Settings::default`] and the `with_*`
/// builder methods; [`Settings::validate`] is called by every solver.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// Iteration cap (default 500). One iteration = derivatives, backward pass, line search.
    pub max_iterations: usize,
    /// Converged when `‖∇_u J‖_∞ ≤ gradient_tolerance` (default 1e-9). The gradient is the exact
    /// one of `J(u₀, …, u_{N−1})`, from the costate recursion `p_N = φ_x`,
    /// `p_k = ℓ_x + f_xᵀ p_{k+1}`, `∇_{u_k} J = ℓ_u + f_uᵀ p_{k+1}`. With control bounds the
    /// norm is that of the projected-gradient residual `u − Π(u − ∇_u J)` (Π the projection
    /// onto the box): a component is `min(|g|, distance to the bound that −g points at)`.
    pub gradient_tolerance: f64,
    /// Converged when the model's predicted reduction of a full step,
    /// `ΔJ_exp(1) = −Σ_k (k_kᵀ Q_u + ½ k_kᵀ Q_uu k_k)`, is at most
    /// `reduction_tolerance · max(1, |J|)` and the pass's λ is at most `lambda_min` (with a
    /// large λ the step is a short gradient step, `k ≈ −Q_u/λ`, whose predicted reduction is
    /// small far from a minimum) (default 1e-12).
    pub reduction_tolerance: f64,
    /// Initial Levenberg–Marquardt regularization λ on `Q_uu` (default 1e-6).
    pub lambda_init: f64,
    /// Smallest non-zero λ; a decrease below it sets λ = 0 (default 1e-6).
    pub lambda_min: f64,
    /// Largest λ; exceeding it stops with [`Status::RegularizationLimit`](crate::Status)
    /// (default 1e10).
    pub lambda_max: f64,
    /// The factor Δ₀ of the schedule of Tassa, Erez & Todorov (IROS 2012) (default 2):
    /// increase `Δ ← max(Δ₀, Δ·Δ₀), λ ← max(λ_min, λ·Δ)`; decrease `Δ ← min(1/Δ₀, Δ/Δ₀),
    /// λ ← λ·Δ` (0 when below λ_min). m increases in a row from `Δ = 1` multiply λ by
    /// `Δ₀^{m(m+1)/2}`, so crossing from λ_min to λ_max takes about
    /// `√(2 ln(λ_max/λ_min) / ln Δ₀)` backward passes: 11 with the defaults, about 27,000 for
    /// `Δ₀ = 1 + 10⁻⁷` (any finite `Δ₀ > 1` is accepted).
    pub lambda_factor: f64,
    /// Number of backtracking steps: α ∈ {1, ½, ¼, …, 2^−(steps−1)} (default 12).
    pub line_search_steps: usize,
    /// Accept a step when the actual reduction is finite, positive and at least
    /// `armijo · ΔJ_exp(α)` (default 1e-4).
    pub armijo: f64,
    /// Threads for the derivative evaluation over knots (default 1 = sequential, no pool);
    /// at most [`MAX_THREADS`]. A solver uses [`workers`](crate::workers)`(threads, N)` of
    /// them, at most one per knot and none idle; results are the same for any count.
    pub threads: usize,
    /// After the last accepted step, evaluate the derivatives once more so that
    /// [`SolveResult::gradient_norm`](crate::SolveResult) is the gradient at the returned
    /// trajectory (default true). Benchmarks of single iterations turn it off.
    pub final_gradient: bool,
    /// The most memory, in bytes, that a solver's per-knot storage may take
    /// ([`workspace_bytes`](crate::workspace_bytes): the solver's matrices and trajectories,
    /// a solve's result, and a curvature's own per-knot storage). A larger problem is refused
    /// by [`Solver::new`](crate::Solver::new) with
    /// [`ProblemError::WorkspaceTooLarge`](crate::ProblemError) before that storage is
    /// allocated, instead of running the machine out of memory (default
    /// [`DEFAULT_MAX_WORKSPACE_BYTES`], 8 GiB; at least 1).
    pub max_workspace_bytes: u64,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            max_iterations: 500,
            gradient_tolerance: 1e-9,
            reduction_tolerance: 1e-12,
            lambda_init: 1e-6,
            lambda_min: 1e-6,
            lambda_max: 1e10,
            lambda_factor: 2.0,
            line_search_steps: 12,
            armijo: 1e-4,
            threads: 1,
            final_gradient: true,
            max_workspace_bytes: DEFAULT_MAX_WORKSPACE_BYTES,
        }
    }
}

macro_rules! builder {
    ($($(#[$doc:meta])* $name:ident: $field:ident: $ty:ty;)*) => {
        impl Settings {
            $(
                $(#[$doc])*
                pub fn $name(mut self, value: $ty) -> Self {
                    self.$field = value;
                    self
                }
            )*
        }
    };
}

builder! {
    /// Set [`Settings::max_iterations`].
    with_max_iterations: max_iterations: usize;
    /// Set [`Settings::gradient_tolerance`].
    with_gradient_tolerance: gradient_tolerance: f64;
    /// Set [`Settings::reduction_tolerance`].
    with_reduction_tolerance: reduction_tolerance: f64;
    /// Set [`Settings::lambda_init`].
    with_lambda_init: lambda_init: f64;
    /// Set [`Settings::lambda_min`].
    with_lambda_min: lambda_min: f64;
    /// Set [`Settings::lambda_max`].
    with_lambda_max: lambda_max: f64;
    /// Set [`Settings::lambda_factor`].
    with_lambda_factor: lambda_factor: f64;
    /// Set [`Settings::line_search_steps`].
    with_line_search_steps: line_search_steps: usize;
    /// Set [`Settings::armijo`].
    with_armijo: armijo: f64;
    /// Set [`Settings::threads`].
    with_threads: threads: usize;
    /// Set [`Settings::final_gradient`].
    with_final_gradient: final_gradient: bool;
    /// Set [`Settings::max_workspace_bytes`].
    with_max_workspace_bytes: max_workspace_bytes: u64;
}

impl Settings {
    /// Check every field's range.
    pub fn validate(&self) -> Result<(), ProblemError> {
        let bad = |name: &'static str, value: String, expected: &'static str| {
            Err(ProblemError::InvalidSetting {
                name,
                value,
                expected,
            })
        };
        let nonneg = |x: f64| x.is_finite() && x >= 0.0;
        if self.max_iterations == 0 {
            return bad("max_iterations", "0".into(), "at least 1");
        }
        if !nonneg(self.gradient_tolerance) {
            return bad(
                "gradient_tolerance",
                setting_number(self.gradient_tolerance),
                "a finite number ≥ 0",
            );
        }
        if !nonneg(self.reduction_tolerance) {
            return bad(
                "reduction_tolerance",
                setting_number(self.reduction_tolerance),
                "a finite number ≥ 0",
            );
        }
        if !(self.lambda_min.is_finite() && self.lambda_min > 0.0) {
            return bad(
                "lambda_min",
                setting_number(self.lambda_min),
                "a finite number > 0",
            );
        }
        // λ_max before λ_init, so that a bad λ_max is reported as itself; each pair's error
        // names the value it was compared with.
        if !(self.lambda_max.is_finite() && self.lambda_max >= self.lambda_min) {
            let value = if self.lambda_max.is_finite() {
                format!(
                    "{} (lambda_min = {})",
                    setting_number(self.lambda_max),
                    setting_number(self.lambda_min)
                )
            } else {
                setting_number(self.lambda_max)
            };
            return bad("lambda_max", value, "a finite number ≥ lambda_min");
        }
        if !(nonneg(self.lambda_init) && self.lambda_init <= self.lambda_max) {
            let value = if nonneg(self.lambda_init) {
                format!(
                    "{} (lambda_max = {})",
                    setting_number(self.lambda_init),
                    setting_number(self.lambda_max)
                )
            } else {
                setting_number(self.lambda_init)
            };
            return bad("lambda_init", value, "a finite number in [0, lambda_max]");
        }
        if !(self.lambda_factor.is_finite() && self.lambda_factor > 1.0) {
            return bad(
                "lambda_factor",
                setting_number(self.lambda_factor),
                "a finite number > 1",
            );
        }
        if self.line_search_steps == 0 || self.line_search_steps > 60 {
            return bad(
                "line_search_steps",
                self.line_search_steps.to_string(),
                "between 1 and 60",
            );
        }
        if !(self.armijo.is_finite() && (0.0..1.0).contains(&self.armijo)) {
            return bad("armijo", setting_number(self.armijo), "a number in [0, 1)");
        }
        if self.threads == 0 || self.threads > MAX_THREADS {
            return bad(
                "threads",
                self.threads.to_string(),
                "between 1 and 1024 (MAX_THREADS)",
            );
        }
        if self.max_workspace_bytes == 0 {
            return bad("max_workspace_bytes", "0".into(), "at least 1");
        }
        Ok(())
    }
}
