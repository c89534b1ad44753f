//! The optimal-control problem and the solver machinery shared by ddpkit's iLQR and DDP.
//!
//! The problem (lesson §1–2):
//!
//! `min_u J(u) = φ(x_N) + Σ_{k=0}^{N−1} ℓ(k, x_k, u_k)` subject to `x_{k+1} = f(x_k, u_k)`,
//! `x_0` given.
//!
//! [`Solver`] runs the loop both methods share: derivatives at the nominal trajectory, the
//! backward pass (Q-function expansion, gains `k = −(Q_uu + λI)⁻¹Q_u`,
//! `K = −(Q_uu + λI)⁻¹Q_ux`, or the box-QP's step and free-block gain under control bounds;
//! value update), the forward pass with backtracking on α, the Levenberg–Marquardt schedule on λ and
//! the convergence tests. A [`Curvature`] supplies the only method-specific part, the
//! second-order dynamics terms of the Q-function. `ddpkit-ilqr` and `ddpkit-ddp` provide the two.
#![warn(missing_docs)]

mod costs;
mod error;
mod mpc;
mod problem;
mod result;
mod settings;
mod solver;

pub use costs::QuadraticCost;
pub use ddpkit_ad::setting_number;
pub use error::{check_finite, check_len, check_weights, ProblemError};
pub use mpc::{Mpc, MpcStep};
pub use problem::{check_horizon, ControlBounds, Problem, MAX_HORIZON};
pub use result::{ConvergenceTest, IterationRecord, Observer, Phase, SolveResult, Status};
pub use settings::{Settings, DEFAULT_MAX_WORKSPACE_BYTES, MAX_THREADS};
pub use solver::{
    check_workspace, check_workspace_for, cost_engine_bytes, dynamics_engine_bytes, knot_cache_len,
    result_bytes, solver_fixed_bytes, workers, workspace_bytes, Curvature, Solver, LOG_CAPACITY,
};
