//! The error type of problem construction and solver setup.

/// What a user can get wrong when building a problem or calling a solver.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProblemError {
    /// Two sizes that must agree do not.
    #[error("dimension mismatch for {what}: expected {expected}, got {got}")]
    Dimension {
        /// Which quantity (e.g. "x0", "running cost state dimension", `u_init[3]`).
        what: String,
        /// The required size.
        expected: usize,
        /// The size given.
        got: usize,
    },
    /// A number that must be finite is NaN or infinite.
    #[error("{what}[{index}] = {value} is not finite")]
    NonFinite {
        /// Which quantity.
        what: String,
        /// Index of the offending entry.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A weight is negative (or not finite).
    #[error("weight {what}[{index}] = {value}: expected a finite number ≥ 0")]
    InvalidWeight {
        /// Which cost's weights.
        what: String,
        /// Index of the weight.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A control bound is NaN, its lower bound exceeds the upper one, or the box is empty
    /// (`lower = +∞` or `upper = −∞`).
    #[error("control bounds at knot {knot}, control {index}: lower {lower} / upper {upper}: expected lower ≤ upper, lower < +∞, upper > −∞, no NaN")]
    InvalidBounds {
        /// Knot.
        knot: usize,
        /// Control index.
        index: usize,
        /// Lower bound given.
        lower: f64,
        /// Upper bound given.
        upper: f64,
    },
    /// The horizon has no knots.
    #[error("horizon N = 0: a problem needs at least one control knot")]
    EmptyHorizon,
    /// The solver's storage for this horizon would exceed
    /// [`Settings::max_workspace_bytes`](crate::Settings): its per-knot workspace
    /// ([`workspace_bytes`](crate::workspace_bytes)), its derivative engines and its own
    /// buffers ([`check_workspace`](crate::check_workspace)). The message says what would
    /// help: a shorter horizon, or, when the part that does not grow with `N` alone is over
    /// the limit, a smaller model (or fewer threads).
    #[error("horizon N = {horizon} (nx = {nx}, nu = {nu}): the solver's workspace would take about {mib:.1} MiB ({fixed_mib:.1} MiB of it not growing with N: derivative workspaces, {workers} worker{s} per solver, and the backward pass's buffers), above max_workspace_bytes = {limit} ({limit_mib:.1} MiB): expected {advice}", mib = *.bytes as f64 / 1048576.0, fixed_mib = *.fixed_bytes as f64 / 1048576.0, limit_mib = *.limit as f64 / 1048576.0, s = if *.workers == 1 { "" } else { "s" }, advice = workspace_advice(*.fixed_bytes, *.workers, *.limit))]
    WorkspaceTooLarge {
        /// The horizon `N`.
        horizon: usize,
        /// State dimension.
        nx: usize,
        /// Control dimension.
        nu: usize,
        /// The estimate, in bytes (saturated at `u64::MAX`).
        bytes: u64,
        /// The part of `bytes` that does not grow with `N`: the derivative engines
        /// (per worker) and the solver's own buffers.
        fixed_bytes: u64,
        /// The derivative workers ([`workers`](crate::workers)).
        workers: usize,
        /// [`Settings::max_workspace_bytes`](crate::Settings).
        limit: u64,
    },
    /// A solver setting is outside its valid range.
    #[error("invalid setting {name} = {value}: expected {expected}")]
    InvalidSetting {
        /// The setting's name.
        name: &'static str,
        /// The value given.
        value: String,
        /// What is accepted.
        expected: &'static str,
    },
}

/// Check that every entry of `v` is finite. `what` names `v` in the error and is formatted
/// only then (pass `format_args!(…)` to name a knot without allocating on success).
pub fn check_finite(what: impl std::fmt::Display, v: &[f64]) -> Result<(), ProblemError> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(ProblemError::NonFinite {
            what: what.to_string(),
            index,
            value: v[index],
        }),
        None => Ok(()),
    }
}

/// Check that `v` has length `expected`. `what` is formatted only for the error, as in
/// [`check_finite`].
pub fn check_len(
    what: impl std::fmt::Display,
    v: &[f64],
    expected: usize,
) -> Result<(), ProblemError> {
    if v.len() != expected {
        return Err(ProblemError::Dimension {
            what: what.to_string(),
            expected,
            got: v.len(),
        });
    }
    Ok(())
}

/// Check that weights are finite and non-negative.
pub fn check_weights(what: &str, w: &[f64]) -> Result<(), ProblemError> {
    match w.iter().position(|x| !(x.is_finite() && *x >= 0.0)) {
        Some(index) => Err(ProblemError::InvalidWeight {
            what: what.to_string(),
            index,
            value: w[index],
        }),
        None => Ok(()),
    }
}

/// What would bring a refused workspace under the limit: a shorter horizon while the
/// part that does not grow with `N` fits, else a smaller model (an arm with fewer joints) or,
/// when there are several workers, fewer threads.
fn workspace_advice(fixed_bytes: u64, workers: usize, limit: u64) -> &'static str {
    if fixed_bytes < limit {
        "a shorter horizon or a larger max_workspace_bytes"
    } else if workers > 1 {
        "a smaller model, fewer threads or a larger max_workspace_bytes (the derivative workspaces alone exceed it)"
    } else {
        "a smaller model or a larger max_workspace_bytes (its derivative workspaces alone exceed it)"
    }
}
