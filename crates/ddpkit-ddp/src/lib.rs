//! Full second-order DDP (lesson §7): the iLQR Q-function plus the dynamics' curvature,
//!
//! `Q_xx += V_x'·f_xx`, `Q_ux += V_x'·f_ux`, `Q_uu += V_x'·f_uu`,
//!
//! where `V_x'·f_zz = Σᵢ V_{x,i}' ∂²fᵢ/∂z²` is the Hessian of the scalar `V_x'ᵀ f`, and the
//! exact cost Hessian `∇²ℓ` replaces the Gauss–Newton one. Two ways to get the dynamics terms
//! ([`SecondOrderPath`]): contract explicit tensors `f_xx, f_ux, f_uu`, or compute the Hessian
//! of `V_x'ᵀf` directly without forming a tensor (default): the model's structured path when it
//! has one (the arm: one forward-over-reverse pass of the RNEA adjoint seeded along `q` and
//! one tangent CRBA pass for the `v`–`v` block, reusing the knot's `f_x, f_u` and the
//! rollout's acceleration), else hyper-dual AD.
//!
//! Far from the optimum the exact expansion makes `Q_uu` indefinite and λ fights it. The default
//! [`Strategy::Globalized`] takes Gauss–Newton (iLQR) steps while the Gauss–Newton step's
//! predicted reduction exceeds `τ·max(1, |J|)`, then switches to the exact expansion for good;
//! [`Strategy::Exact`] is pure DDP from the first iteration.
#![warn(missing_docs)]

use ddpkit_ad::{Cost, Dynamics, DynamicsDerivatives, SecondOrderTensors};
use ddpkit_linalg::{Mat, MatMut, MatRef};
use ddpkit_ocp::{
    check_workspace, Curvature, Phase, Problem, ProblemError, Settings, SolveResult, Solver,
};

/// When to use the exact second-order expansion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Strategy {
    /// Gauss–Newton steps while the predicted reduction `ΔJ_exp > τ·max(1, |J|)`, then exact
    /// DDP to convergence (the default, with τ = 1e-3).
    Globalized {
        /// The switching threshold τ (relative to the cost).
        tau: f64,
    },
    /// Exact second-order DDP at every iteration.
    Exact,
}

impl Default for Strategy {
    fn default() -> Self {
        Strategy::Globalized { tau: 1e-3 }
    }
}

/// How the dynamics' second-order terms are computed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SecondOrderPath {
    /// Hessian of `λᵀf` directly in the backward pass (no tensor formed): the model's
    /// structured path with the knot's `f_x, f_u` given, else hyper-dual AD.
    #[default]
    Contracted,
    /// Explicit tensors `f_xx, f_ux, f_uu` at every knot after the derivatives, contracted
    /// with `λ = V_x'` in the backward pass.
    Tensor,
}

/// DDP options on top of the shared [`Settings`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DdpOptions {
    /// Globalization strategy.
    pub strategy: Strategy,
    /// Second-order path.
    pub path: SecondOrderPath,
}

impl DdpOptions {
    /// Check the options: τ of [`Strategy::Globalized`] must be finite and ≥ 0
    /// ([`ProblemError::InvalidSetting`] otherwise). [`Solver::new`] calls it for every
    /// [`SecondOrder`] (through [`Curvature::check`]), after the
    /// settings' own check.
    pub fn validate(&self) -> Result<(), ProblemError> {
        if let Strategy::Globalized { tau } = self.strategy {
            if !(tau.is_finite() && tau >= 0.0) {
                return Err(ProblemError::InvalidSetting {
                    name: "tau",
                    value: tau.to_string(),
                    expected: "a finite number ≥ 0",
                });
            }
        }
        Ok(())
    }
}

/// The DDP curvature: the dynamics' second-order terms, and the phase logic of the strategy.
pub struct SecondOrder<D: Dynamics> {
    options: DdpOptions,
    phase: Phase,
    engine: DynamicsDerivatives<D>,
    /// [`workspace_bytes_fixed`] of the dynamics it was made for.
    fixed_bytes: u64,
    tensors: Vec<SecondOrderTensors>,
    hxx: Mat<f64>,
    hux: Mat<f64>,
    huu: Mat<f64>,
    last: LastKnot,
    horizon: usize,
}

/// The contracted term of the last knot `N − 1`, kept between the backward passes at one
/// nominal trajectory. There `V_x' = φ_x(x_N)` is the terminal cost's gradient, the same in
/// every pass of the λ search, so the term is too: the passes after the first reuse it
/// (bitwise the same blocks). Invalidated by every [`Curvature::prepare`] (a new nominal) and
/// [`Curvature::reset`], and only used when `x`, `u` and `V_x'` are bitwise the ones it was
/// computed at (so a caller that skipped `prepare` still gets fresh blocks for a new point).
struct LastKnot {
    valid: bool,
    /// `(x, u, V_x')`, concatenated.
    key: Vec<f64>,
    hxx: Mat<f64>,
    hux: Mat<f64>,
    huu: Mat<f64>,
}

impl LastKnot {
    fn parts<'a>(x: &'a [f64], u: &'a [f64], vx: &'a [f64]) -> impl Iterator<Item = f64> + 'a {
        x.iter().chain(u).chain(vx).copied()
    }

    fn matches(&self, x: &[f64], u: &[f64], vx_next: &[f64]) -> bool {
        self.valid
            && self.key.len() == x.len() + u.len() + vx_next.len()
            && self
                .key
                .iter()
                .zip(Self::parts(x, u, vx_next))
                .all(|(a, b)| a.to_bits() == b.to_bits())
    }

    /// Keep the blocks computed at `(x, u, V_x')` (sizes as allocated, else nothing is kept).
    fn store(&mut self, x: &[f64], u: &[f64], vx: &[f64], h: [MatRef<'_, f64>; 3]) {
        self.valid = false;
        if self.key.len() != x.len() + u.len() + vx.len() {
            return;
        }
        for (k, v) in self.key.iter_mut().zip(Self::parts(x, u, vx)) {
            *k = v;
        }
        ddpkit_linalg::copy(self.hxx.as_mut(), h[0]);
        ddpkit_linalg::copy(self.hux.as_mut(), h[1]);
        ddpkit_linalg::copy(self.huu.as_mut(), h[2]);
        self.valid = true;
    }
}

/// Bytes per knot that a [`SecondOrder`] on `path` keeps on top of the solver's own workspace
/// (the `extra_per_knot` of [`check_workspace`]): the [`SecondOrderPath::Tensor`] path's
/// tensors `f_xx`, `f_ux`, `f_uu`, `8·n_x(n_x² + n_x n_u + n_u²)` bytes and 64 for each of
/// their three heap blocks; 0 on the contracted path, which keeps no per-knot storage.
pub fn workspace_bytes_per_knot(nx: usize, nu: usize, path: SecondOrderPath) -> u64 {
    match path {
        SecondOrderPath::Contracted => 0,
        SecondOrderPath::Tensor => {
            let (nx, nu) = (nx as u64, nu as u64);
            let per_output = [
                nx.saturating_mul(nx),
                nx.saturating_mul(nu),
                nu.saturating_mul(nu),
            ]
            .into_iter()
            .fold(0u64, u64::saturating_add);
            nx.saturating_mul(per_output)
                .saturating_mul(8)
                .saturating_add(3 * 64)
        }
    }
}

/// Bytes a [`SecondOrder`] for `dynamics` keeps that do not scale with the horizon (the
/// `extra_fixed` of [`check_workspace`]): its derivative engine
/// ([`DynamicsDerivatives::workspace_bytes`]; the backward pass runs on one thread), its
/// three Hessian blocks and the last knot's cache of them with its key.
pub fn workspace_bytes_fixed<D: Dynamics>(dynamics: &D) -> u64 {
    let (nx, nu) = (dynamics.nx(), dynamics.nu());
    let mat = ddpkit_linalg::mat_bytes;
    let blocks = mat(nx, nx) + mat(nu, nx) + mat(nu, nu);
    DynamicsDerivatives::workspace_bytes(dynamics)
        .saturating_add(2 * blocks)
        .saturating_add(8 * (2 * nx + nu) as u64)
}

impl<D: Dynamics> SecondOrder<D> {
    /// Workspace for a problem with this dynamics and horizon (the problem's `N`: the last
    /// knot's second-order term is kept between the backward passes at one nominal, see
    /// `LastKnot`). [`Solver::new`] checks it against the problem
    /// ([`Curvature::check`]): the dynamics' sizes, and for the
    /// [`SecondOrderPath::Tensor`] path the horizon, which sizes its per-knot tensors; on the
    /// contracted path another horizon only leaves the last-knot cache unused.
    ///
    /// It allocates what does not grow with the horizon ([`workspace_bytes_fixed`]: the
    /// derivative engine and the Hessian blocks). The [`SecondOrderPath::Tensor`] path's
    /// per-knot tensors ([`workspace_bytes_per_knot`], 38 KB per Panda knot) are allocated by
    /// [`Curvature::allocate`], which [`Solver::new`] calls once its memory check
    /// ([`Settings::max_workspace_bytes`]) has passed: a curvature made for 10⁷ knots and
    /// handed to `Solver::new` directly is refused before its 380 GB of tensors exist.
    /// [`ddp()`] checks the whole workspace before calling this.
    pub fn new(dynamics: &D, horizon: usize, options: DdpOptions) -> Self {
        let (nx, nu) = (dynamics.nx(), dynamics.nu());
        Self {
            options,
            phase: initial_phase(options.strategy),
            engine: DynamicsDerivatives::new(dynamics),
            fixed_bytes: workspace_bytes_fixed(dynamics),
            tensors: Vec::new(),
            hxx: Mat::zeros(nx, nx),
            hux: Mat::zeros(nu, nx),
            huu: Mat::zeros(nu, nu),
            last: LastKnot {
                valid: false,
                key: vec![0.0; 2 * nx + nu],
                hxx: Mat::zeros(nx, nx),
                hux: Mat::zeros(nu, nx),
                huu: Mat::zeros(nu, nu),
            },
            horizon,
        }
    }

    /// The options.
    pub fn options(&self) -> DdpOptions {
        self.options
    }
}

/// The phase a solve starts in: Gauss–Newton for the globalized strategy, exact otherwise.
fn initial_phase(strategy: Strategy) -> Phase {
    match strategy {
        Strategy::Exact => Phase::Exact,
        Strategy::Globalized { .. } => Phase::GaussNewton,
    }
}

impl<D: Dynamics> Curvature<D> for SecondOrder<D>
where
    DynamicsDerivatives<D>: Send,
{
    /// The tensor path's per-knot tensors (`8·n_x(n_x² + n_x n_u + n_u²)` bytes and three heap
    /// blocks per knot); 0 on the contracted path.
    fn workspace_bytes_per_knot(&self) -> u64 {
        workspace_bytes_per_knot(self.hxx.nrows(), self.huu.nrows(), self.options.path)
    }

    /// [`workspace_bytes_fixed`] for the dynamics this curvature was made for.
    fn workspace_bytes_fixed(&self) -> u64 {
        self.fixed_bytes
    }

    /// The options ([`DdpOptions::validate`]) and the dynamics and horizon this curvature was
    /// made for ([`SecondOrder::new`]) against the solver's problem: the state and control
    /// sizes must be the problem's, its workspaces must belong to the problem's dynamics
    /// ([`DynamicsDerivatives::belongs_to`]: not another arm of the same size), and the
    /// [`SecondOrderPath::Tensor`] path's per-knot tensors must be one per knot. On the
    /// contracted path the horizon only places the last-knot cache, which is keyed bitwise on
    /// the knot's `x`, `u` and `V_x'`, so any horizon gives the same results (another one only
    /// leaves the cache unused).
    fn check(&self, dynamics: &D, horizon: usize) -> Result<(), ProblemError> {
        self.options.validate()?;
        let tensor_knots = match self.options.path {
            SecondOrderPath::Tensor => self.horizon,
            SecondOrderPath::Contracted => horizon,
        };
        for (what, expected, got) in [
            (
                "second-order workspace (state size)",
                dynamics.nx(),
                self.hxx.nrows(),
            ),
            (
                "second-order workspace (controls)",
                dynamics.nu(),
                self.huu.nrows(),
            ),
            (
                "second-order workspace (horizon of the tensor path)",
                horizon,
                tensor_knots,
            ),
        ] {
            if expected != got {
                return Err(ProblemError::Dimension {
                    what: what.into(),
                    expected,
                    got,
                });
            }
        }
        if !self.engine.belongs_to(dynamics) {
            return Err(ProblemError::InvalidSetting {
                name: "second-order workspace",
                value: "made for other dynamics of the same size".into(),
                expected: "SecondOrder::new(problem.dynamics(), …)",
            });
        }
        Ok(())
    }

    fn phase(&self) -> Phase {
        self.phase
    }

    fn reset(&mut self) {
        self.phase = initial_phase(self.options.strategy);
        self.last.valid = false;
    }

    /// The [`SecondOrderPath::Tensor`] path's `N` per-knot tensors (nothing on the contracted
    /// path, or when they exist already).
    fn allocate(&mut self) {
        if self.options.path == SecondOrderPath::Tensor && self.tensors.len() != self.horizon {
            let (nx, nu) = (self.hxx.nrows(), self.huu.nrows());
            self.tensors = (0..self.horizon)
                .map(|_| SecondOrderTensors::zeros(nx, nu))
                .collect();
        }
    }

    fn prepare(&mut self, dynamics: &D, xs: &[Vec<f64>], us: &[Vec<f64>]) {
        self.last.valid = false;
        // A curvature used without `Solver::new` gets its tensors here, once.
        self.allocate();
        if self.options.path == SecondOrderPath::Tensor {
            for (k, t) in self.tensors.iter_mut().enumerate() {
                self.engine.tensors(dynamics, &xs[k], &us[k], t);
            }
        }
    }

    fn add_dynamics_terms(
        &mut self,
        k: usize,
        dynamics: &D,
        x: &[f64],
        u: &[f64],
        fx: MatRef<'_, f64>,
        fu: MatRef<'_, f64>,
        record: &[f64],
        vx_next: &[f64],
        qxx: MatMut<'_, f64>,
        qux: MatMut<'_, f64>,
        quu: MatMut<'_, f64>,
    ) {
        match self.options.path {
            SecondOrderPath::Contracted
                if k + 1 == self.horizon && self.last.matches(x, u, vx_next) =>
            {
                ddpkit_linalg::add_to(qxx, self.last.hxx.as_ref());
                ddpkit_linalg::add_to(qux, self.last.hux.as_ref());
                ddpkit_linalg::add_to(quu, self.last.huu.as_ref());
                return;
            }
            SecondOrderPath::Contracted => {
                self.engine.contracted_hessian_recorded(
                    dynamics,
                    x,
                    u,
                    fx,
                    fu,
                    record,
                    vx_next,
                    self.hxx.as_mut(),
                    self.hux.as_mut(),
                    self.huu.as_mut(),
                );
                if k + 1 == self.horizon {
                    let h = [self.hxx.as_ref(), self.hux.as_ref(), self.huu.as_ref()];
                    self.last.store(x, u, vx_next, h);
                }
            }
            SecondOrderPath::Tensor => {
                self.tensors[k].contract(
                    vx_next,
                    self.hxx.as_mut(),
                    self.hux.as_mut(),
                    self.huu.as_mut(),
                    false,
                );
            }
        }
        ddpkit_linalg::add_to(qxx, self.hxx.as_ref());
        ddpkit_linalg::add_to(qux, self.hux.as_ref());
        ddpkit_linalg::add_to(quu, self.huu.as_ref());
    }

    fn review(&mut self, expected_reduction: f64, cost: f64) -> bool {
        if let Strategy::Globalized { tau } = self.options.strategy {
            if self.phase == Phase::GaussNewton && expected_reduction <= tau * cost.abs().max(1.0) {
                self.phase = Phase::Exact;
                return true;
            }
        }
        false
    }
}

/// A DDP solver for `problem`.
pub type Ddp<'p, D, C, CT> = Solver<'p, D, C, CT, SecondOrder<D>>;

/// Create a DDP solver (workspaces allocated here, once). The workspace, with the tensor
/// path's per-knot tensors, is checked against [`Settings::max_workspace_bytes`] before any
/// of it is allocated ([`check_workspace`]).
pub fn ddp<'p, D: Dynamics, C: Cost, CT: Cost>(
    problem: &'p Problem<D, C, CT>,
    settings: Settings,
    options: DdpOptions,
) -> Result<Ddp<'p, D, C, CT>, ProblemError>
where
    DynamicsDerivatives<D>: Send,
{
    settings.validate()?;
    options.validate()?;
    check_workspace(
        problem,
        &settings,
        workspace_bytes_per_knot(problem.nx(), problem.nu(), options.path),
        workspace_bytes_fixed(problem.dynamics()),
    )?;
    let curvature = SecondOrder::new(problem.dynamics(), problem.horizon(), options);
    Solver::new(problem, settings, curvature)
}

/// Solve `problem` with DDP from the initial controls `us_init`.
pub fn solve<D: Dynamics, C: Cost, CT: Cost>(
    problem: &Problem<D, C, CT>,
    settings: Settings,
    options: DdpOptions,
    us_init: &[Vec<f64>],
) -> Result<SolveResult, ProblemError>
where
    DynamicsDerivatives<D>: Send,
{
    ddp(problem, settings, options)?.solve(us_init)
}
