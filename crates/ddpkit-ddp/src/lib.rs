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
use ddpkit_ocp::{Curvature, Phase, Problem, ProblemError, Settings, SolveResult, Solver};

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
                    value: ddpkit_ocp::setting_number(tau),
                    expected: "a finite number ≥ 0",
                });
            }
        }
        Ok(())
    }
}

/// The DDP curvature: the dynamics' second-order terms, and the phase logic of the strategy.
///
/// Made without storage ([`SecondOrder::new`] allocates nothing): its derivative engine,
/// Hessian blocks and the tensor path's per-knot tensors are made by
/// [`Curvature::allocate`], which [`Solver::new`] calls after its memory check, from the
/// solver's own dynamics.
pub struct SecondOrder<D: Dynamics> {
    options: DdpOptions,
    phase: Phase,
    nx: usize,
    nu: usize,
    horizon: usize,
    work: Option<Work<D>>,
}

/// What a [`SecondOrder`] allocates: [`workspace_bytes_fixed`] and, on the tensor path, the
/// per-knot tensors.
struct Work<D: Dynamics> {
    engine: DynamicsDerivatives<D>,
    tensors: Vec<SecondOrderTensors>,
    hxx: Mat<f64>,
    hux: Mat<f64>,
    huu: Mat<f64>,
    last: LastKnot,
}

impl<D: Dynamics> Work<D> {
    fn new(dynamics: &D, horizon: usize, path: SecondOrderPath) -> Self {
        let (nx, nu) = (dynamics.nx(), dynamics.nu());
        let tensors = match path {
            SecondOrderPath::Tensor => (0..horizon)
                .map(|_| SecondOrderTensors::zeros(nx, nu))
                .collect(),
            SecondOrderPath::Contracted => Vec::new(),
        };
        Self {
            engine: DynamicsDerivatives::new(dynamics),
            tensors,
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
        }
    }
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

/// Whether a [`SecondOrder`] on `path` reads the knots' derivative caches
/// ([`Curvature::derivative_cache`]): the contracted path hands them to the model's Hessian
/// (RK4's stage Jacobians, `ddpkit_ad::Dynamics::derivative_cache_len`); the tensor path forms
/// its tensors without them.
pub fn reads_derivative_cache(path: SecondOrderPath) -> bool {
    path == SecondOrderPath::Contracted
}

/// Bytes per knot that a [`SecondOrder`] on `path` keeps on top of the solver's own workspace
/// (the `extra_per_knot` of [`check_workspace`](ddpkit_ocp::check_workspace)): the
/// [`SecondOrderPath::Tensor`] path's tensors `f_xx`, `f_ux`, `f_uu`,
/// `8·n_x(n_x² + n_x n_u + n_u²)` bytes and 64 for each of their three heap blocks; 0 on the
/// contracted path, which keeps no per-knot storage.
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
/// `extra_fixed` of [`check_workspace`](ddpkit_ocp::check_workspace)): its derivative engine
/// ([`DynamicsDerivatives::workspace_bytes`]; the backward pass runs on one thread), its
/// three Hessian blocks and the last knot's cache of them with its key.
pub fn workspace_bytes_fixed<D: Dynamics>(dynamics: &D) -> u64 {
    let (nx, nu) = (dynamics.nx(), dynamics.nu());
    let mat = ddpkit_linalg::mat_bytes;
    let blocks = mat(nx, nx)
        .saturating_add(mat(nu, nx))
        .saturating_add(mat(nu, nu));
    let key = (nx as u64)
        .saturating_mul(2)
        .saturating_add(nu as u64)
        .saturating_mul(8);
    DynamicsDerivatives::workspace_bytes(dynamics)
        .saturating_add(blocks.saturating_mul(2))
        .saturating_add(key)
}

impl<D: Dynamics> SecondOrder<D> {
    /// A curvature for a problem with this dynamics' sizes and this horizon (the problem's
    /// `N`: the tensor path keeps one tensor set per knot). It allocates nothing: the derivative
    /// engine and the Hessian blocks ([`workspace_bytes_fixed`], 0.47 MB for the Panda, about
    /// 6.6 GB for a 2500-joint chain) and the tensor path's per-knot tensors
    /// ([`workspace_bytes_per_knot`], 38 KB per Panda knot) are made by
    /// [`Curvature::allocate`], which [`Solver::new`] calls once its check
    /// ([`Curvature::check`]) and its memory check ([`Settings::max_workspace_bytes`]) have
    /// passed, from the problem's own dynamics. A curvature used without a solver makes them
    /// at its first [`Curvature::prepare`] or
    /// [`add_dynamics_terms`](Curvature::add_dynamics_terms).
    pub fn new(dynamics: &D, horizon: usize, options: DdpOptions) -> Self {
        Self {
            options,
            phase: initial_phase(options.strategy),
            nx: dynamics.nx(),
            nu: dynamics.nu(),
            horizon,
            work: None,
        }
    }

    /// The options.
    pub fn options(&self) -> DdpOptions {
        self.options
    }

    /// The workspace for `dynamics`: made at the first call, and made again when the one held
    /// was made for another model (its workspaces cache that model's constants,
    /// [`DynamicsDerivatives::belongs_to`]) or for other sizes (a caller without a solver
    /// handing it other dynamics; the sizes [`Curvature::check`] compares follow).
    fn work(&mut self, dynamics: &D) -> &mut Work<D> {
        let (nx, nu) = (dynamics.nx(), dynamics.nu());
        let fits = self.work.as_ref().is_some_and(|w| {
            w.hxx.nrows() == nx && w.huu.nrows() == nu && w.engine.belongs_to(dynamics)
        });
        if !fits {
            (self.nx, self.nu) = (nx, nu);
            self.work = Some(Work::new(dynamics, self.horizon, self.options.path));
        }
        match &mut self.work {
            Some(w) => w,
            None => unreachable!("made above"),
        }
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
        workspace_bytes_per_knot(self.nx, self.nu, self.options.path)
    }

    /// [`workspace_bytes_fixed`]`(dynamics)`: the engine and blocks
    /// [`allocate`](Curvature::allocate) makes for them.
    fn workspace_bytes_fixed(&self, dynamics: &D) -> u64 {
        workspace_bytes_fixed(dynamics)
    }

    /// [`reads_derivative_cache`]`(path)`: `true` on the contracted path.
    fn derivative_cache(&self) -> bool {
        reads_derivative_cache(self.options.path)
    }

    /// The options ([`DdpOptions::validate`]) and the sizes and horizon this curvature was
    /// made for ([`SecondOrder::new`]) against the solver's problem: the state and control
    /// sizes must be the problem's, and the [`SecondOrderPath::Tensor`] path's per-knot
    /// tensors must be one per knot. On the contracted path the horizon only places the
    /// last-knot cache, which is keyed bitwise on the knot's `x`, `u` and `V_x'`, so any
    /// horizon gives the same results (another one only leaves the cache unused). The
    /// workspaces themselves are made from the problem's dynamics
    /// ([`allocate`](Curvature::allocate)), so a curvature made with another model of the
    /// same sizes computes with the problem's.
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
                self.nx,
            ),
            ("second-order workspace (controls)", dynamics.nu(), self.nu),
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
        Ok(())
    }

    fn phase(&self) -> Phase {
        self.phase
    }

    fn reset(&mut self) {
        self.phase = initial_phase(self.options.strategy);
        if let Some(w) = &mut self.work {
            w.last.valid = false;
        }
    }

    /// The derivative engine and Hessian blocks for `dynamics` and the
    /// [`SecondOrderPath::Tensor`] path's `N` per-knot tensors (nothing when they exist
    /// already for `dynamics`).
    fn allocate(&mut self, dynamics: &D) {
        self.work(dynamics);
    }

    fn prepare(&mut self, dynamics: &D, xs: &[Vec<f64>], us: &[Vec<f64>]) {
        let path = self.options.path;
        // A curvature used without `Solver::new` gets its workspace here, once.
        let w = self.work(dynamics);
        w.last.valid = false;
        if path == SecondOrderPath::Tensor {
            for (k, t) in w.tensors.iter_mut().enumerate() {
                w.engine.tensors(dynamics, &xs[k], &us[k], t);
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
        cache: &[f64],
        vx_next: &[f64],
        qxx: MatMut<'_, f64>,
        qux: MatMut<'_, f64>,
        quu: MatMut<'_, f64>,
    ) {
        let (path, horizon) = (self.options.path, self.horizon);
        let w = self.work(dynamics);
        match path {
            SecondOrderPath::Contracted if k + 1 == horizon && w.last.matches(x, u, vx_next) => {
                ddpkit_linalg::add_to(qxx, w.last.hxx.as_ref());
                ddpkit_linalg::add_to(qux, w.last.hux.as_ref());
                ddpkit_linalg::add_to(quu, w.last.huu.as_ref());
                return;
            }
            SecondOrderPath::Contracted => {
                w.engine.contracted_hessian_at_knot(
                    dynamics,
                    x,
                    u,
                    fx,
                    fu,
                    record,
                    cache,
                    vx_next,
                    w.hxx.as_mut(),
                    w.hux.as_mut(),
                    w.huu.as_mut(),
                );
                if k + 1 == horizon {
                    let h = [w.hxx.as_ref(), w.hux.as_ref(), w.huu.as_ref()];
                    w.last.store(x, u, vx_next, h);
                }
            }
            SecondOrderPath::Tensor => {
                w.tensors[k].contract(
                    vx_next,
                    w.hxx.as_mut(),
                    w.hux.as_mut(),
                    w.huu.as_mut(),
                    false,
                );
            }
        }
        ddpkit_linalg::add_to(qxx, w.hxx.as_ref());
        ddpkit_linalg::add_to(qux, w.hux.as_ref());
        ddpkit_linalg::add_to(quu, w.huu.as_ref());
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

/// Create a DDP solver (workspaces allocated here, once). The workspace, with the
/// curvature's engine and the tensor path's per-knot tensors, is checked against
/// [`Settings::max_workspace_bytes`] before any of it is allocated ([`Solver::new`]).
pub fn ddp<'p, D: Dynamics, C: Cost, CT: Cost>(
    problem: &'p Problem<D, C, CT>,
    settings: Settings,
    options: DdpOptions,
) -> Result<Ddp<'p, D, C, CT>, ProblemError>
where
    DynamicsDerivatives<D>: Send,
{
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
