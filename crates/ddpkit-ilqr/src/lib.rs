//! iLQR: the Gauss–Newton variant of DDP (lesson §5 and §7).
//!
//! The Q-function keeps only first-order dynamics,
//!
//! `Q_x = ℓ_x + f_xᵀV_x'`, `Q_u = ℓ_u + f_uᵀV_x'`, `Q_xx = ℓ_xx + f_xᵀV_xx'f_x`,
//! `Q_uu = ℓ_uu + f_uᵀV_xx'f_u`, `Q_ux = ℓ_ux + f_uᵀV_xx'f_x`,
//!
//! with the Gauss–Newton cost Hessian `J_rᵀWJ_r` for least-squares costs. Everything else (the
//! loop, line search, regularization, convergence tests) is [`ddpkit_ocp::Solver`].
#![warn(missing_docs)]

use ddpkit_ad::{Cost, Dynamics};
use ddpkit_linalg::{MatMut, MatRef};
use ddpkit_ocp::{Curvature, Phase, Problem, ProblemError, Settings, SolveResult, Solver};

/// The iLQR curvature: Gauss–Newton expansion, no dynamics second-order terms.
#[derive(Debug, Clone, Copy, Default)]
pub struct GaussNewton;

impl<D: Dynamics> Curvature<D> for GaussNewton {
    fn phase(&self) -> Phase {
        Phase::GaussNewton
    }
    fn add_dynamics_terms(
        &mut self,
        _k: usize,
        _dynamics: &D,
        _x: &[f64],
        _u: &[f64],
        _fx: MatRef<'_, f64>,
        _fu: MatRef<'_, f64>,
        _record: &[f64],
        _cache: &[f64],
        _vx_next: &[f64],
        _qxx: MatMut<'_, f64>,
        _qux: MatMut<'_, f64>,
        _quu: MatMut<'_, f64>,
    ) {
    }
}

/// An iLQR solver for `problem` (workspace allocated here, once).
pub type Ilqr<'p, D, C, CT> = Solver<'p, D, C, CT, GaussNewton>;

/// Create an iLQR solver.
pub fn ilqr<'p, D: Dynamics, C: Cost, CT: Cost>(
    problem: &'p Problem<D, C, CT>,
    settings: Settings,
) -> Result<Ilqr<'p, D, C, CT>, ProblemError> {
    Solver::new(problem, settings, GaussNewton)
}

/// Solve `problem` with iLQR from the initial controls `us_init`.
pub fn solve<D: Dynamics, C: Cost, CT: Cost>(
    problem: &Problem<D, C, CT>,
    settings: Settings,
    us_init: &[Vec<f64>],
) -> Result<SolveResult, ProblemError> {
    ilqr(problem, settings)?.solve(us_init)
}
