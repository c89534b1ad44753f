//! The outer loop shared by iLQR and DDP: derivatives, backward pass, forward pass with line
//! search, Levenberg–Marquardt regularization, convergence tests, logging.
//!
//! The two methods differ only in the Q-function's second-order dynamics terms, which a
//! [`Curvature`] supplies: nothing for iLQR (Gauss–Newton), `V_x'·f_xx`, `V_x'·f_ux`,
//! `V_x'·f_uu` for DDP.

use crate::error::ProblemError;
use crate::problem::Problem;
use crate::result::{ConvergenceTest, IterationRecord, Observer, Phase, SolveResult, Status};
use crate::settings::Settings;
use ddpkit_ad::{Cost, CostDerivatives, CostExpansion, CostHessian, Dynamics, DynamicsDerivatives};
use ddpkit_linalg::{
    copy, copy_transpose, gemm, gemv, gemv_t, sandwich_pretransposed, symmetrize, Accum, BoxQp,
    BoxQpStatus, Mat, MatMut, MatRef, RegularizedCholesky, Scale,
};
use rayon::prelude::*;
use rayon::ThreadPool;
use std::sync::Arc;
use std::time::Instant;

/// Most iterations a [`SolveResult::log`](crate::SolveResult) keeps (the first ones).
pub const LOG_CAPACITY: usize = 100_000;

/// The iteration-log records a solver with `max_iterations` reserves:
/// `min(max_iterations, LOG_CAPACITY)`.
pub(crate) fn log_capacity(max_iterations: usize) -> usize {
    max_iterations.min(LOG_CAPACITY)
}

/// Bytes charged per heap block in [`workspace_bytes`]: the structs and headers that hold the
/// blocks (`Knot`, `Vec`, `Mat`) and the allocator's own headers.
const BLOCK_OVERHEAD: u64 = 64;

/// An estimate, in bytes, of the per-knot storage of a [`Solver`] and of a solve's
/// [`SolveResult`] for `horizon` knots, `nx` states, `nu` controls,
/// rollout records of `record_len` values ([`Dynamics::record_len`]) and derivative caches of
/// `cache_len` values ([`knot_cache_len`]: [`Dynamics::derivative_cache_len`] for a curvature
/// that reads them, else 0), plus `extra_per_knot` bytes per knot (a [`Curvature`]'s own,
/// [`Curvature::workspace_bytes_per_knot`]). With
/// `p(r) = ⌈r/8⌉·8` the rows faer stores per column ([`ddpkit_linalg::stored_rows`]):
///
/// `B = N·(8·(3p(n_x)n_x + 2p(n_x)n_u + 4p(n_u)n_x + p(n_u)n_u + 4n_x + 6n_u + 2r + c) + b·64 + e)`,
///
/// from the knot's `f_x`, `f_u`, their transposes, the cost expansion, `k`, `K` and `Kᵀ`, the
/// nominal and trial trajectories and records, the knot's derivative cache, and the result's
/// `x`, `u`, `k`, `K` (`b` = 22 heap blocks, 23 with a cache, 64 bytes each for the allocator
/// and the structs that hold them). The Panda (`n_x = 14`, `n_u = 7`, `r = 7`, `c = 0`)
/// takes 13.5 KB per knot (tests/allocations.rs: 4 % above the bytes allocated); with RK4
/// (`r = 28`) 18.6 KB for DDP on the contracted path (`c = 588`) and 13.8 KB for iLQR
/// (`c = 0`). Saturates at `u64::MAX` instead of overflowing.
pub fn workspace_bytes(
    nx: usize,
    nu: usize,
    record_len: usize,
    cache_len: usize,
    horizon: usize,
    extra_per_knot: u64,
) -> u64 {
    let p = |r: usize| ddpkit_linalg::stored_rows(r) as u64;
    let (px, pu) = (p(nx), p(nu));
    let (nx, nu, r, c) = (nx as u64, nu as u64, record_len as u64, cache_len as u64);
    let blocks = if c > 0 { 23 } else { 22 };
    let values = [
        px.saturating_mul(nx).saturating_mul(3),
        px.saturating_mul(nu).saturating_mul(2),
        pu.saturating_mul(nx).saturating_mul(4),
        pu.saturating_mul(nu),
        nx.saturating_mul(4),
        nu.saturating_mul(6),
        r.saturating_mul(2),
        c,
    ]
    .into_iter()
    .fold(0u64, u64::saturating_add);
    values
        .saturating_mul(8)
        .saturating_add(blocks * BLOCK_OVERHEAD)
        .saturating_add(extra_per_knot)
        .saturating_mul(horizon as u64)
}

/// The number of derivative workers (engines, and pool threads when above 1) a [`Solver`]
/// uses for `threads` requested on `horizon` knots: with chunks of `c = ⌈N/threads⌉`
/// contiguous knots, one per worker, `⌈N/c⌉` of them (at least 1), so that none idles (1024
/// requested on 3 knots gave 1024 engines, about 1.9 GB for the Panda). Results are the same
/// for any count.
pub fn workers(threads: usize, horizon: usize) -> usize {
    let chunk = horizon.div_ceil(threads.max(1)).max(1);
    horizon.div_ceil(chunk).max(1)
}

/// An estimate, in bytes, of the per-knot storage a finished solve's
/// [`SolveResult`] keeps for `horizon` knots: its `x`, `u`, `k` and `K`
/// (four heap blocks per knot, charged 64 bytes each as in [`workspace_bytes`]),
///
/// `R = N·(8·(n_x + 2n_u + p(n_u)n_x) + 4·64)`.
///
/// [`workspace_bytes`] includes it once, for the solve in progress; a caller that keeps the
/// results of earlier solves while the next one runs adds one `R` per result kept. The Panda
/// (`n_x = 14`, `n_u = 7`) takes 1.38 KB per knot. Saturates at `u64::MAX`.
pub fn result_bytes(nx: usize, nu: usize, horizon: usize) -> u64 {
    let pu = ddpkit_linalg::stored_rows(nu) as u64;
    let (nx, nu) = (nx as u64, nu as u64);
    let values = nx
        .saturating_add(nu.saturating_mul(2))
        .saturating_add(pu.saturating_mul(nx));
    values
        .saturating_mul(8)
        .saturating_add(4 * BLOCK_OVERHEAD)
        .saturating_mul(horizon as u64)
}

/// The heap bytes of a [`Solver`]'s own buffers that grow neither with the horizon nor with
/// the worker count: the backward pass's `V_xx`, `Q`-blocks and scratch (ten matrices of
/// `n_x` or `n_u` rows, [`ddpkit_linalg::mat_bytes`]), the Cholesky and box-QP workspaces,
/// the terminal cost's expansion, eight state-sized and four control-sized vectors, and the
/// iteration log's capacity,
/// `min(max_iterations, LOG_CAPACITY)` records. [`check_workspace_for`] counts them.
pub fn solver_fixed_bytes(nx: usize, nu: usize, max_iterations: usize) -> u64 {
    use ddpkit_linalg::mat_bytes as mat;
    // Saturating throughout (a user's model may report any size; the check refuses it).
    let mats = [
        mat(nx, nx).saturating_mul(4),
        mat(nu, nx).saturating_mul(2),
        mat(nu, nu).saturating_mul(2),
        mat(nx, nu),
        mat(nu, nx.saturating_add(1)),
        mat(nx, nx),
    ];
    let vectors = (nx as u64)
        .saturating_mul(8)
        .saturating_add((nu as u64).saturating_mul(4))
        .saturating_mul(8);
    let log = log_capacity(max_iterations) as u64 * std::mem::size_of::<IterationRecord>() as u64;
    mats.into_iter()
        .chain([
            vectors,
            RegularizedCholesky::workspace_bytes(nu),
            BoxQp::workspace_bytes(nu),
            log,
        ])
        .fold(0, u64::saturating_add)
}

/// The heap bytes of the dynamics' derivative engines of `workers` workers: one
/// [`DynamicsDerivatives`] each ([`DynamicsDerivatives::workspace_bytes`]) with its struct,
/// since the solver keeps the workers' engines in one vector and the struct holds the model's
/// workspace structs inline. [`check_workspace_for`] counts them.
pub fn dynamics_engine_bytes<D: Dynamics>(dynamics: &D, workers: usize) -> u64 {
    DynamicsDerivatives::workspace_bytes(dynamics)
        .saturating_add(std::mem::size_of::<DynamicsDerivatives<D>>() as u64)
        .saturating_mul(workers as u64)
}

/// The heap bytes of a solver's derivative workers for these costs, `workers` of them: one
/// running-cost engine per worker, with its struct (the workers' engines are kept in one
/// vector), and one terminal-cost engine ([`CostDerivatives::workspace_bytes`]).
/// [`check_workspace`] adds them to the dynamics' engines of [`check_workspace_for`].
pub fn cost_engine_bytes<C: Cost, CT: Cost>(running: &C, terminal: &CT, workers: usize) -> u64 {
    // The solver keeps the workers' engines in one vector: the structs count too.
    CostDerivatives::workspace_bytes(running)
        .saturating_add(std::mem::size_of::<CostDerivatives<C>>() as u64)
        .saturating_mul(workers as u64)
        .saturating_add(CostDerivatives::workspace_bytes(terminal))
}

/// Refuse `problem` when its solver's storage exceeds [`Settings::max_workspace_bytes`]
/// ([`ProblemError::WorkspaceTooLarge`]): the per-knot workspace ([`workspace_bytes`], with a
/// curvature's `extra_per_knot` bytes per knot), the derivative engines of its
/// [`workers`]`(threads, N)` workers for the dynamics and both costs
/// ([`cost_engine_bytes`]), and `extra_fixed` bytes more (a curvature's own engines,
/// [`Curvature::workspace_bytes_fixed`]). With `derivative_cache` (a curvature that reads
/// it, [`Curvature::derivative_cache`]) each knot keeps the dynamics' derivative cache
/// ([`Dynamics::derivative_cache_len`] values), else none. [`Solver::new`] calls it before
/// allocating the workspace and the curvature's storage ([`Curvature::allocate`]).
pub fn check_workspace<D: Dynamics, C: Cost, CT: Cost>(
    problem: &Problem<D, C, CT>,
    settings: &Settings,
    derivative_cache: bool,
    extra_per_knot: u64,
    extra_fixed: u64,
) -> Result<(), ProblemError> {
    let workers = workers(settings.threads, problem.horizon());
    let costs = cost_engine_bytes(problem.running(), problem.terminal(), workers);
    check_workspace_for(
        problem.dynamics(),
        problem.horizon(),
        settings,
        derivative_cache,
        extra_per_knot,
        extra_fixed.saturating_add(costs),
    )
}

/// The length of the derivative cache a [`Solver`] keeps per knot: the dynamics'
/// [`Dynamics::derivative_cache_len`] for a curvature that reads it
/// ([`Curvature::derivative_cache`]), else 0 (iLQR: the Jacobians are then computed without
/// keeping anything for second-order terms that never come).
pub fn knot_cache_len<D: Dynamics>(dynamics: &D, derivative_cache: bool) -> usize {
    if derivative_cache {
        dynamics.derivative_cache_len()
    } else {
        0
    }
}

/// [`check_workspace`] from the dynamics and the horizon alone, before a problem is built:
/// a caller that would fill horizon-sized storage of its own first (control guesses, bounds,
/// target schedules) can refuse a horizon at once. It counts the per-knot workspace, the
/// solver's own buffers ([`solver_fixed_bytes`]), the
/// dynamics' engines of [`workers`]`(settings.threads, horizon)` workers
/// ([`dynamics_engine_bytes`]) and `extra_fixed` bytes (the costs'
/// engines, [`cost_engine_bytes`], are the caller's to add: this function does not see the
/// costs); `derivative_cache` as in [`check_workspace`]. For the Panda a worker's dynamics
/// and running-cost engines take 0.9 MB; an arm's grow with the square of its joint count (a
/// 2500-joint chain's part that does not grow with `N` is 26 GB with one worker:
/// tests/allocations.rs).
pub fn check_workspace_for<D: Dynamics>(
    dynamics: &D,
    horizon: usize,
    settings: &Settings,
    derivative_cache: bool,
    extra_per_knot: u64,
    extra_fixed: u64,
) -> Result<(), ProblemError> {
    let (nx, nu) = (dynamics.nx(), dynamics.nu());
    let workers = workers(settings.threads, horizon);
    let fixed_bytes = dynamics_engine_bytes(dynamics, workers)
        .saturating_add(solver_fixed_bytes(nx, nu, settings.max_iterations))
        .saturating_add(extra_fixed);
    let (record, cache) = (
        dynamics.record_len(),
        knot_cache_len(dynamics, derivative_cache),
    );
    let bytes =
        workspace_bytes(nx, nu, record, cache, horizon, extra_per_knot).saturating_add(fixed_bytes);
    if bytes > settings.max_workspace_bytes {
        return Err(ProblemError::WorkspaceTooLarge {
            horizon,
            nx,
            nu,
            bytes,
            fixed_bytes,
            workers,
            limit: settings.max_workspace_bytes,
        });
    }
    Ok(())
}

/// The method-specific part of the Q-function expansion.
///
/// With `λ = V_{x,k+1}` the full second-order expansion of section 7 of the lesson adds
/// `Q_xx += (λᵀf)_xx`, `Q_ux += (λᵀf)_ux`, `Q_uu += (λᵀf)_uu` to the iLQR terms. iLQR's
/// implementation does nothing; DDP's computes these blocks (from contracted AD or from explicit
/// tensors) in [`add_dynamics_terms`](Curvature::add_dynamics_terms).
pub trait Curvature<D: Dynamics>: Send {
    /// Check that this curvature fits a problem with these dynamics and `horizon` knots, and
    /// that its own options are valid; called by [`Solver::new`] (default: nothing to check).
    fn check(&self, _dynamics: &D, _horizon: usize) -> Result<(), ProblemError> {
        Ok(())
    }
    /// Bytes of this curvature's own storage per knot, counted by [`Solver::new`] against
    /// [`Settings::max_workspace_bytes`] ([`check_workspace`]; default 0).
    fn workspace_bytes_per_knot(&self) -> u64 {
        0
    }
    /// Allocate this curvature's storage for `dynamics`, once: [`Solver::new`] calls it with
    /// the problem's dynamics after the memory check ([`check_workspace`], with
    /// [`workspace_bytes_per_knot`](Curvature::workspace_bytes_per_knot) and
    /// [`workspace_bytes_fixed`](Curvature::workspace_bytes_fixed)) has passed, so that a
    /// curvature can be made without its storage existing yet (default: nothing).
    fn allocate(&mut self, _dynamics: &D) {}
    /// Bytes of this curvature's own storage for `dynamics` that do not scale with the horizon
    /// (its derivative engines, caches), counted by [`Solver::new`] like
    /// [`workspace_bytes_per_knot`](Curvature::workspace_bytes_per_knot) (default 0).
    fn workspace_bytes_fixed(&self, _dynamics: &D) -> u64 {
        0
    }
    /// Whether [`add_dynamics_terms`](Curvature::add_dynamics_terms) reads the knots'
    /// derivative caches ([`Dynamics::derivative_cache_len`]). Only then does [`Solver::new`]
    /// keep one per knot (counted by [`check_workspace`]) and hand it to the Jacobians to fill;
    /// otherwise the caches are empty. Default `false` (iLQR, which adds no second-order
    /// terms).
    fn derivative_cache(&self) -> bool {
        false
    }
    /// The expansion the next derivatives and backward pass use.
    fn phase(&self) -> Phase;
    /// Called at the start of every solve: return to the initial phase (a solver may be reused,
    /// e.g. warm-started in a receding-horizon loop).
    fn reset(&mut self) {}
    /// Called after the derivatives at a new nominal trajectory were computed, when
    /// [`phase`](Curvature::phase) is [`Phase::Exact`] (e.g. to form explicit tensors): at
    /// every new nominal, so an implementation may keep state for the current nominal until
    /// the next call (DDP keeps the last knot's second-order term between the passes).
    fn prepare(&mut self, _dynamics: &D, _xs: &[Vec<f64>], _us: &[Vec<f64>]) {}
    /// Add the dynamics' second-order terms at knot `k`, with `vx_next = V_{x,k+1}`, the
    /// knot's first derivatives `fx`, `fu` (already computed at `(x, u)`, so that a model can
    /// reuse them), the record of the rollout's step at `(x, u)`
    /// ([`Dynamics::step_recorded`]) and the derivative cache written with `fx`, `fu`
    /// ([`Dynamics::jacobians_structured`]; empty unless
    /// [`derivative_cache`](Curvature::derivative_cache) is `true`). Only called in
    /// [`Phase::Exact`]. For [`Dynamics::control_affine`] dynamics the solver calls it after `Q_uu + λI` passed its
    /// check (not at all at the knot where a pass fails), with a scratch matrix as `quu`.
    #[allow(clippy::too_many_arguments)]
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
    );
    /// Review a successful backward pass: given its predicted full-step reduction and the
    /// current cost, return `true` to change phase (the iteration is then redone in the new
    /// phase at the same nominal trajectory). It is asked after an iteration's first
    /// successful pass, whatever its λ (docs/algorithms.md §5 on why the globalized switch has
    /// no λ condition), and not after the redone pass: at most one phase change per iteration
    /// (a curvature that changed phase at every review would otherwise never end it).
    fn review(&mut self, _expected_reduction: f64, _cost: f64) -> bool {
        false
    }
}

/// Run `f` on a thread of `pool`, or on the current thread when there is none
/// (`threads = 1`). On a thread of the pool already, `ThreadPool::install` runs `f` in place.
pub(crate) fn on_pool<R: Send>(pool: Option<Arc<ThreadPool>>, f: impl FnOnce() -> R + Send) -> R {
    match pool {
        Some(pool) => pool.install(f),
        None => f(),
    }
}

/// How a solve ended, before its trajectories are copied out ([`SolveResult`]'s scalars).
struct Summary {
    status: Status,
    iterations: usize,
    cost: f64,
    gradient_norm: f64,
    solve_time: std::time::Duration,
}

/// Derivative scratch (dual-number model data): one per worker thread, not per knot, so the
/// per-knot storage is only the results and stays cache-friendly for long horizons.
struct Engine<D: Dynamics, C: Cost> {
    dyn_ad: DynamicsDerivatives<D>,
    cost_ad: CostDerivatives<C>,
}

struct Knot {
    fx: Mat<f64>,
    fu: Mat<f64>,
    /// `f_xᵀ` and `f_uᵀ`, stored column-major with every new `f_x`, `f_u` (once per nominal,
    /// however many backward passes use them): the backward pass multiplies
    /// by the transposes (`f_xᵀ V_xx' f_x`, …), and a transposed (row-major) left operand makes
    /// faer's small-matrix kernels copy it at every product and pass.
    fxt: Mat<f64>,
    fut: Mat<f64>,
    cost: CostExpansion,
    k: Vec<f64>,
    gain: Mat<f64>,
    /// `Kᵀ`, for the same reason (the `V_xx` update).
    gain_t: Mat<f64>,
    /// The dynamics' derivative cache at this knot ([`knot_cache_len`] values: empty unless
    /// the curvature reads it, [`Curvature::derivative_cache`]), written with `f_x`, `f_u`,
    /// read by the backward passes' second-order terms.
    cache: Vec<f64>,
    finite: bool,
}

/// Preallocated solver workspace and the loop itself. Create once per problem; [`Solver::solve`]
/// may be called repeatedly (e.g. warm-started) without new allocations inside iterations.
pub struct Solver<'p, D: Dynamics, C: Cost, CT: Cost, S: Curvature<D>> {
    problem: &'p Problem<D, C, CT>,
    settings: Settings,
    curvature: S,
    /// The pool for `threads > 1` (shared with the solve running inside it).
    pool: Option<Arc<ThreadPool>>,
    knots: Vec<Knot>,
    engines: Vec<Engine<D, C>>,
    term_ad: CostDerivatives<CT>,
    term: CostExpansion,
    xs: Vec<Vec<f64>>,
    us: Vec<Vec<f64>>,
    xs_trial: Vec<Vec<f64>>,
    us_trial: Vec<Vec<f64>>,
    /// Per-knot records of the rollout that produced the nominal ([`Dynamics::step_recorded`],
    /// e.g. the acceleration), reused by the derivatives at the same points; and the trial's.
    recs: Vec<Vec<f64>>,
    recs_trial: Vec<Vec<f64>>,
    vx: Vec<f64>,
    vx_next: Vec<f64>,
    vxx: Mat<f64>,
    vxx_next: Mat<f64>,
    qx: Vec<f64>,
    qu: Vec<f64>,
    qxx: Mat<f64>,
    qux: Mat<f64>,
    quu: Mat<f64>,
    /// Receives the (zero) `(λᵀf)_uu` of a control-affine model, so that `quu` stays the
    /// matrix that was factored.
    quu_dyn: Mat<f64>,
    tmp_xx: Mat<f64>,
    tmp_xu: Mat<f64>,
    tmp_ux: Mat<f64>,
    tmp_u: Vec<f64>,
    rhs: Mat<f64>,
    chol: RegularizedCholesky,
    boxqp: BoxQp,
    lo: Vec<f64>,
    hi: Vec<f64>,
    p: Vec<f64>,
    p_next: Vec<f64>,
    dx: Vec<f64>,
    log: Vec<IterationRecord>,
    x0: Vec<f64>,
    offset: usize,
    /// Knot at which the last forward pass met a non-finite state or cost (`N`: terminal).
    bad_knot: usize,
}

impl<'p, D: Dynamics, C: Cost, CT: Cost, S: Curvature<D>> Solver<'p, D, C, CT, S> {
    /// Validate the settings and the curvature against `problem` ([`Curvature::check`]), check
    /// the workspace's memory against [`Settings::max_workspace_bytes`] ([`check_workspace`],
    /// [`ProblemError::WorkspaceTooLarge`]), and then allocate every buffer for `problem`, the
    /// curvature's per-knot storage included ([`Curvature::allocate`]).
    pub fn new(
        problem: &'p Problem<D, C, CT>,
        settings: Settings,
        mut curvature: S,
    ) -> Result<Self, ProblemError> {
        settings.validate()?;
        let (nx, nu, n) = (problem.nx(), problem.nu(), problem.horizon());
        curvature.check(problem.dynamics(), n)?;
        let derivative_cache = curvature.derivative_cache();
        check_workspace(
            problem,
            &settings,
            derivative_cache,
            curvature.workspace_bytes_per_knot(),
            curvature.workspace_bytes_fixed(problem.dynamics()),
        )?;
        curvature.allocate(problem.dynamics());
        let workers = workers(settings.threads, n);
        let pool = if workers > 1 {
            Some(Arc::new(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(workers)
                    .build()
                    .map_err(|e| ProblemError::InvalidSetting {
                        name: "threads",
                        value: format!("{} ({e})", settings.threads),
                        expected: "a thread count the system can start",
                    })?,
            ))
        } else {
            None
        };
        let cache_len = knot_cache_len(problem.dynamics(), derivative_cache);
        let knots = (0..n)
            .map(|_| Knot {
                fx: Mat::zeros(nx, nx),
                fu: Mat::zeros(nx, nu),
                fxt: Mat::zeros(nx, nx),
                fut: Mat::zeros(nu, nx),
                cost: CostExpansion::zeros(nx, nu),
                k: vec![0.0; nu],
                gain: Mat::zeros(nu, nx),
                gain_t: Mat::zeros(nx, nu),
                // NaN until the first derivatives write it (never read before them).
                cache: vec![f64::NAN; cache_len],
                finite: true,
            })
            .collect();
        // The log keeps at most the first LOG_CAPACITY iterations (a huge iteration cap must not
        // reserve memory up front).
        let log_records = log_capacity(settings.max_iterations);
        let engines = (0..workers)
            .map(|_| Engine {
                dyn_ad: DynamicsDerivatives::new(problem.dynamics()),
                cost_ad: CostDerivatives::new(problem.running()),
            })
            .collect();
        Ok(Self {
            problem,
            curvature,
            pool,
            knots,
            engines,
            term_ad: CostDerivatives::new(problem.terminal()),
            term: CostExpansion::zeros(nx, 0),
            xs: vec![problem.x0().to_vec(); n + 1],
            us: vec![vec![0.0; nu]; n],
            xs_trial: vec![problem.x0().to_vec(); n + 1],
            us_trial: vec![vec![0.0; nu]; n],
            recs: vec![vec![0.0; problem.dynamics().record_len()]; n],
            recs_trial: vec![vec![0.0; problem.dynamics().record_len()]; n],
            vx: vec![0.0; nx],
            vx_next: vec![0.0; nx],
            vxx: Mat::zeros(nx, nx),
            vxx_next: Mat::zeros(nx, nx),
            qx: vec![0.0; nx],
            qu: vec![0.0; nu],
            qxx: Mat::zeros(nx, nx),
            qux: Mat::zeros(nu, nx),
            quu: Mat::zeros(nu, nu),
            quu_dyn: Mat::zeros(nu, nu),
            tmp_xx: Mat::zeros(nx, nx),
            tmp_xu: Mat::zeros(nx, nu),
            tmp_ux: Mat::zeros(nu, nx),
            tmp_u: vec![0.0; nu],
            rhs: Mat::zeros(nu, nx + 1),
            chol: RegularizedCholesky::new(nu),
            boxqp: BoxQp::new(nu),
            lo: vec![0.0; nu],
            hi: vec![0.0; nu],
            p: vec![0.0; nx],
            p_next: vec![0.0; nx],
            dx: vec![0.0; nx],
            log: Vec::with_capacity(log_records),
            x0: problem.x0().to_vec(),
            offset: 0,
            bad_knot: 0,
            settings,
        })
    }

    /// Replace the initial state (receding-horizon use: the measured state). Default: the
    /// problem's `x0`.
    pub fn set_initial_state(&mut self, x0: &[f64]) -> Result<(), ProblemError> {
        crate::error::check_len("x0", x0, self.problem.nx())?;
        crate::error::check_finite("x0", x0)?;
        self.x0.copy_from_slice(x0);
        Ok(())
    }

    /// Offset added to the knot index passed to the costs (`ℓ(k + offset, x, u)`,
    /// `φ(N + offset, x)`): a receding-horizon driver sets it to the current time step so that
    /// time-indexed references move with the window. Default 0. Errors when `offset + N`
    /// does not fit in a `usize` (the terminal cost's index); the offset is then unchanged.
    pub fn set_knot_offset(&mut self, offset: usize) -> Result<(), ProblemError> {
        if offset.checked_add(self.problem.horizon()).is_none() {
            return Err(ProblemError::InvalidSetting {
                name: "knot offset",
                value: offset.to_string(),
                expected: "offset + horizon ≤ usize::MAX",
            });
        }
        self.offset = offset;
        Ok(())
    }

    /// The problem this solver was made for.
    pub fn problem(&self) -> &'p Problem<D, C, CT> {
        self.problem
    }

    /// The settings in use.
    pub fn settings(&self) -> &Settings {
        &self.settings
    }

    /// The curvature strategy (e.g. to inspect a DDP phase).
    pub fn curvature(&self) -> &S {
        &self.curvature
    }

    /// Solve from the initial controls `us_init` (the states are their rollout from `x0`).
    pub fn solve(&mut self, us_init: &[Vec<f64>]) -> Result<SolveResult, ProblemError> {
        self.solve_observed(us_init, &mut |_: &IterationRecord| {})
    }

    /// [`solve`](Self::solve) with an observer called after every iteration.
    ///
    /// With [`Settings::threads`] > 1 the whole solve runs inside the solver's thread pool
    /// (`ThreadPool::install`, one hand-over per solve), so that the per-iteration fork of the
    /// derivative phase is a worker-local `join`, which does not allocate; the observer is then
    /// called on a pool thread.
    pub fn solve_observed(
        &mut self,
        us_init: &[Vec<f64>],
        observer: &mut dyn Observer,
    ) -> Result<SolveResult, ProblemError> {
        let mut out = SolveResult::empty();
        self.solve_into(us_init, observer, &mut out)?;
        Ok(out)
    }

    /// The number of derivative workers, [`workers`]`(threads, N)` (a thread pool of that size
    /// when it is above 1).
    pub fn workers(&self) -> usize {
        self.engines.len()
    }

    /// The solver's pool (`threads > 1`).
    pub(crate) fn pool(&self) -> Option<Arc<ThreadPool>> {
        self.pool.clone()
    }

    /// Run `f` with this solver on one of its pool's threads (on the current thread when
    /// [`Settings::threads`] = 1). Every solve inside `f` then runs there directly instead of
    /// being handed to the pool, so a loop of solves (a receding-horizon controller,
    /// [`Mpc::in_pool`](crate::Mpc::in_pool)) queues nothing on rayon's injector, which
    /// allocates a block every 63 hand-overs.
    pub fn in_pool<R: Send>(&mut self, f: impl FnOnce(&mut Self) -> R + Send) -> R {
        on_pool(self.pool(), || f(self))
    }

    /// [`solve_observed`](Self::solve_observed) into an existing result, reusing its storage:
    /// when `out` already holds a result of this solver's problem (same horizon and sizes, a log
    /// at least this long), copying the trajectories, gains and log into it allocates nothing.
    /// This is the receding-horizon loop's path ([`Mpc::step`](crate::Mpc::step)). On an error
    /// `out` is left as it was.
    pub fn solve_into(
        &mut self,
        us_init: &[Vec<f64>],
        observer: &mut dyn Observer,
        out: &mut SolveResult,
    ) -> Result<(), ProblemError> {
        let summary = on_pool(self.pool(), || self.solve_here(us_init, observer))?;
        self.write_result(summary, out);
        Ok(())
    }

    /// The solve on the current thread (inside the pool when there is one).
    fn solve_here(
        &mut self,
        us_init: &[Vec<f64>],
        observer: &mut dyn Observer,
    ) -> Result<Summary, ProblemError> {
        self.problem.check_controls(us_init)?;
        let start = Instant::now();
        self.log.clear();
        self.curvature.reset();
        let s = self.settings.clone();
        // Initial rollout: zero gains, α = 0 relative to the initial controls.
        for (k, (u, ui)) in self.us.iter_mut().zip(us_init).enumerate() {
            u.copy_from_slice(ui);
            if let Some(b) = self.problem.control_bounds() {
                b.clamp(k, u);
            }
        }
        for kn in &mut self.knots {
            kn.k.iter_mut().for_each(|v| *v = 0.0);
            kn.gain.fill(0.0);
        }
        // The rollout reads the nominal states only as 0·(x − x̄): x̄ = 0 keeps that 0 when
        // the previous solve's nominal is not finite (its rollout failed, leaving NaN states),
        // which would otherwise make the new controls NaN.
        for x in &mut self.xs {
            x.fill(0.0);
        }
        let mut cost = self.forward(0.0);
        self.accept_trial();
        let mut status = Status::IterationLimit;
        let mut iterations = 0;
        let mut gradient_norm = f64::NAN;
        if !cost.is_finite() {
            let knot = self.bad_knot;
            // The rollout stopped at `knot`: the controls after it are the (clamped) guess,
            // which the swap left in the trial buffer, and the states after its step were
            // never reached (NaN), not the stale values of the trial buffer.
            let n = self.us.len();
            for j in (knot + 1).min(n)..n {
                self.us[j].copy_from_slice(&self.us_trial[j]);
            }
            for x in self.xs.iter_mut().skip(knot + 2) {
                x.fill(f64::NAN);
            }
            return Ok(self.finish(
                Status::NumericalFailure { knot },
                0,
                cost,
                gradient_norm,
                start,
            ));
        }
        let mut lambda = s.lambda_init;
        let mut delta = 1.0_f64;
        let mut stale = true;
        let increase = |lambda: &mut f64, delta: &mut f64| {
            *delta = (*delta * s.lambda_factor).max(s.lambda_factor);
            *lambda = (*lambda * *delta).max(s.lambda_min);
        };
        'outer: while iterations < s.max_iterations {
            let t_iter = Instant::now();
            let mut t_deriv = 0.0;
            let mut t_back = 0.0;
            let mut passes = 0;
            if stale {
                let t = Instant::now();
                if let Err(knot) = self.derivatives(true) {
                    status = Status::NumericalFailure { knot };
                    // Evaluated (and failed) at this nominal: the final gradient would only
                    // run the derivatives again. The gradient of the returned trajectory is
                    // not known (the one held is the previous nominal's, after an accepted
                    // step).
                    gradient_norm = f64::NAN;
                    stale = false;
                    break;
                }
                if self.curvature.phase() == Phase::Exact {
                    self.curvature
                        .prepare(self.problem.dynamics(), &self.xs, &self.us);
                }
                gradient_norm = self.gradient_norm();
                stale = false;
                t_deriv += ms(t);
            }
            // Backward pass, raising λ until Q_uu + λI is positive definite at every knot. At
            // most one phase change per iteration: the redone pass is not reviewed again.
            let mut reviewed = false;
            let (d1, d2) = loop {
                let t = Instant::now();
                let res = self.backward(lambda);
                t_back += ms(t);
                passes += 1;
                match res {
                    Ok((d1, d2)) => {
                        if !reviewed && self.curvature.review(-(d1 + d2), cost) {
                            reviewed = true;
                            // Phase changed: re-expand the costs and redo the pass.
                            let t = Instant::now();
                            if let Err(knot) = self.derivatives(false) {
                                status = Status::NumericalFailure { knot };
                                break 'outer;
                            }
                            if self.curvature.phase() == Phase::Exact {
                                self.curvature
                                    .prepare(self.problem.dynamics(), &self.xs, &self.us);
                            }
                            t_deriv += ms(t);
                            continue;
                        }
                        break (d1, d2);
                    }
                    Err(PassFailure::NonFinite(knot)) => {
                        // More λ cannot mend an overflow or a NaN: the nominal (the best
                        // trajectory so far) is returned with the knot.
                        status = Status::NumericalFailure { knot };
                        break 'outer;
                    }
                    Err(PassFailure::NotPositiveDefinite(_)) => {
                        increase(&mut lambda, &mut delta);
                        if lambda > s.lambda_max {
                            status = Status::RegularizationLimit;
                            break 'outer;
                        }
                    }
                }
            };
            let expected_full = -(d1 + d2);
            let scale = cost.abs().max(1.0);
            if gradient_norm <= s.gradient_tolerance {
                status = Status::Converged {
                    test: ConvergenceTest::Gradient,
                };
                break;
            }
            // The model's prediction is the Newton one only when λ is small: with a large λ,
            // k ≈ −Q_u/λ and ΔJ_exp ≈ ½‖Q_u‖²/λ is small far from a minimum.
            if expected_full <= s.reduction_tolerance * scale && lambda <= s.lambda_min {
                status = Status::Converged {
                    test: ConvergenceTest::ExpectedReduction,
                };
                break;
            }
            iterations += 1;
            // Line search on α.
            let t = Instant::now();
            let mut accepted = None;
            let mut alpha = 1.0;
            for _ in 0..s.line_search_steps {
                let trial = self.forward(alpha);
                let expected = -(alpha * d1 + alpha * alpha * d2);
                let actual = cost - trial;
                if trial.is_finite() && actual > 0.0 && actual >= s.armijo * expected {
                    accepted = Some((alpha, trial, expected, actual));
                    break;
                }
                alpha *= 0.5;
            }
            let t_fwd = ms(t);
            let cost_before = cost;
            let phase = self.curvature.phase();
            let rec_lambda = lambda;
            let (alpha, expected, actual) = match accepted {
                Some((alpha, trial, expected, actual)) => {
                    self.accept_trial();
                    cost = trial;
                    stale = true;
                    delta = (delta / s.lambda_factor).min(1.0 / s.lambda_factor);
                    lambda *= delta;
                    if lambda < s.lambda_min {
                        lambda = 0.0;
                    }
                    (alpha, expected, actual)
                }
                None => {
                    if expected_full <= 1e3 * s.reduction_tolerance * scale {
                        status = Status::StepTooSmall;
                    } else {
                        increase(&mut lambda, &mut delta);
                        if lambda > s.lambda_max {
                            status = Status::RegularizationLimit;
                        }
                    }
                    (0.0, expected_full, 0.0)
                }
            };
            let record = IterationRecord {
                iteration: iterations,
                cost_before,
                cost,
                gradient_norm,
                lambda: rec_lambda,
                alpha,
                expected_reduction: expected,
                actual_reduction: actual,
                accepted: accepted.is_some(),
                phase,
                time_ms: ms(t_iter),
                derivatives_ms: t_deriv,
                backward_ms: t_back,
                forward_ms: t_fwd,
                backward_passes: passes,
            };
            // At most max_iterations records, so LOG_CAPACITY is the only cap needed; the
            // storage was reserved for min(max_iterations, LOG_CAPACITY) of them.
            if self.log.len() < LOG_CAPACITY {
                self.log.push(record);
            }
            observer.observe(&record);
            if matches!(status, Status::StepTooSmall | Status::RegularizationLimit) {
                break;
            }
        }
        if stale && s.final_gradient {
            // The last accepted step moved the nominal: report the gradient there.
            gradient_norm = match self.derivatives(true) {
                Ok(()) => self.gradient_norm(),
                Err(_) => f64::NAN,
            };
            // Stopped by the iteration cap at a trajectory that passes the gradient test: it
            // has converged there (the next iteration's first test would say so). Its gains
            // are the previous nominal's: no backward pass ran at the returned one.
            if status == Status::IterationLimit && gradient_norm <= s.gradient_tolerance {
                status = Status::Converged {
                    test: ConvergenceTest::Gradient,
                };
            }
        }
        Ok(self.finish(status, iterations, cost, gradient_norm, start))
    }

    fn finish(
        &mut self,
        status: Status,
        iterations: usize,
        cost: f64,
        gradient_norm: f64,
        start: Instant,
    ) -> Summary {
        Summary {
            status,
            iterations,
            cost,
            gradient_norm,
            // The solve's own time: taken before the result's copies of the trajectories and
            // gains.
            solve_time: start.elapsed(),
        }
    }

    /// Copy the solver's trajectories, gains and log into `out`, reusing its storage where the
    /// sizes match (`Vec::clone_from` keeps capacity; gains of the right shape are copied in
    /// place).
    fn write_result(&self, summary: Summary, out: &mut SolveResult) {
        out.status = summary.status;
        out.iterations = summary.iterations;
        out.cost = summary.cost;
        out.gradient_norm = summary.gradient_norm;
        out.solve_time = summary.solve_time;
        out.xs.clone_from(&self.xs);
        out.us.clone_from(&self.us);
        out.k.truncate(self.knots.len());
        for (i, kn) in self.knots.iter().enumerate() {
            match out.k.get_mut(i) {
                Some(k) => k.clone_from(&kn.k),
                None => out.k.push(kn.k.clone()),
            }
        }
        out.gains.truncate(self.knots.len());
        for (i, kn) in self.knots.iter().enumerate() {
            match out.gains.get_mut(i) {
                Some(g) if g.nrows() == kn.gain.nrows() && g.ncols() == kn.gain.ncols() => {
                    g.copy_from(&kn.gain)
                }
                Some(g) => *g = kn.gain.clone(),
                None => out.gains.push(kn.gain.clone()),
            }
        }
        out.log.clear();
        out.log.extend_from_slice(&self.log);
    }

    /// Derivatives at the nominal trajectory: `f_x, f_u` and the running-cost expansions at every
    /// knot (in parallel when `threads > 1`), and the terminal expansion. With `dynamics = false`
    /// only the cost expansions are recomputed (after a phase change). Returns the first knot
    /// with a non-finite number.
    fn derivatives(&mut self, dynamics: bool) -> Result<(), usize> {
        let problem = self.problem;
        let hess = match self.curvature.phase() {
            Phase::GaussNewton => CostHessian::GaussNewton,
            Phase::Exact => CostHessian::Exact,
        };
        let xs = &self.xs;
        let us = &self.us;
        let recs = &self.recs;
        let offset = self.offset;
        let work = |k: usize, kn: &mut Knot, eng: &mut Engine<D, C>| {
            let (x, u) = (&xs[k], &us[k]);
            if dynamics {
                eng.dyn_ad.jacobians_at_knot(
                    problem.dynamics(),
                    x,
                    u,
                    &recs[k],
                    &mut kn.cache,
                    kn.fx.as_mut(),
                    kn.fu.as_mut(),
                );
                copy_transpose(kn.fxt.as_mut(), kn.fx.as_ref());
                copy_transpose(kn.fut.as_mut(), kn.fu.as_ref());
            }
            eng.cost_ad
                .expand(problem.running(), k + offset, x, u, hess, &mut kn.cost);
            kn.finite = all_finite_mat(&kn.fx)
                && all_finite_mat(&kn.fu)
                && kn.cost.l.is_finite()
                && kn.cost.lx.iter().chain(&kn.cost.lu).all(|v| v.is_finite())
                && all_finite_mat(&kn.cost.lxx)
                && all_finite_mat(&kn.cost.lux)
                && all_finite_mat(&kn.cost.luu);
        };
        match self.engines.len() {
            // Several engines: `solve_observed` runs this inside the solver's pool, so the
            // parallel iterator forks onto that pool's workers (contiguous chunks of knots, one
            // engine each).
            n_engines if n_engines > 1 => {
                debug_assert!(rayon::current_thread_index().is_some());
                let chunk = self.knots.len().div_ceil(n_engines).max(1);
                self.knots
                    .par_chunks_mut(chunk)
                    .zip(self.engines.par_iter_mut())
                    .enumerate()
                    .for_each(|(c, (part, eng))| {
                        for (i, kn) in part.iter_mut().enumerate() {
                            work(c * chunk + i, kn, eng);
                        }
                    })
            }
            _ => {
                let eng = &mut self.engines[0];
                for (k, kn) in self.knots.iter_mut().enumerate() {
                    work(k, kn, eng);
                }
            }
        }
        let n = problem.horizon();
        self.term_ad.expand(
            problem.terminal(),
            n + offset,
            &self.xs[n],
            &[],
            hess,
            &mut self.term,
        );
        if let Some(k) = self.knots.iter().position(|kn| !kn.finite) {
            return Err(k);
        }
        let t = &self.term;
        if !(t.l.is_finite() && t.lx.iter().all(|v| v.is_finite()) && all_finite_mat(&t.lxx)) {
            return Err(n);
        }
        Ok(())
    }

    /// `‖∇_u J‖_∞` from the costate recursion `p_N = φ_x`, `p_k = ℓ_x + f_xᵀ p_{k+1}`,
    /// `∇_{u_k} J = ℓ_u + f_uᵀ p_{k+1}`; with control bounds the projected-gradient residual
    /// `‖u − Π(u − ∇_u J)‖_∞` (Π the projection onto the box).
    fn gradient_norm(&mut self) -> f64 {
        self.p_next.copy_from_slice(&self.term.lx);
        let mut gmax = 0.0_f64;
        let bounds = self.problem.control_bounds();
        for (k, kn) in self.knots.iter().enumerate().rev() {
            self.tmp_u.copy_from_slice(&kn.cost.lu);
            gemv(
                &mut self.tmp_u,
                Accum::Add,
                kn.fut.as_ref(),
                &self.p_next,
                1.0,
            );
            for (i, &g) in self.tmp_u.iter().enumerate() {
                if !g.is_finite() {
                    // The costate overflowed (derivatives are finite, but p_k grows without
                    // bound where f_x expands): the gradient could not be evaluated. Checked
                    // here because `f64::min`/`max` would drop a NaN, and min(∞, room) is finite.
                    return f64::NAN;
                }
                // With bounds, the projected-gradient residual |u − Π(u − g)|: the distance
                // to the bound the descent direction −g points at, when that is shorter than
                // |g|. Computed as min(|g|, distance), which is exact where Π is inactive (the
                // difference u − (u − g) would round away a small g beside a large u).
                let r = match bounds {
                    Some(b) => {
                        let u = self.us[k][i];
                        let room = if g > 0.0 {
                            u - b.lower(k)[i]
                        } else {
                            b.upper(k)[i] - u
                        };
                        g.abs().min(room.max(0.0))
                    }
                    None => g.abs(),
                };
                gmax = gmax.max(r);
            }
            self.p.copy_from_slice(&kn.cost.lx);
            gemv(&mut self.p, Accum::Add, kn.fxt.as_ref(), &self.p_next, 1.0);
            std::mem::swap(&mut self.p, &mut self.p_next);
        }
        gmax
    }

    /// The backward pass (lesson §5, plus the curvature's second-order terms), with `Q_uu + λI`.
    /// Returns `(Σ kᵀQ_u, Σ ½ kᵀQ_uu k)`, or the knot where `Q_uu + λI` is not positive definite
    /// or where the recursion left the finite numbers (its `Q_uu` or `Q_u` overflowed or holds a
    /// NaN, or the expected-reduction sums or the value function `V_x`, `V_xx` did; derivatives
    /// are checked finite before).
    fn backward(&mut self, lambda: f64) -> Result<(f64, f64), PassFailure> {
        let exact = self.curvature.phase() == Phase::Exact;
        // Control-affine dynamics: (λᵀf)_uu = 0, so Q_uu is final before the knot's
        // second-order terms, which are then added after the check (a failing knot skips them).
        let deferred = exact && self.problem.dynamics().control_affine();
        self.vx_next.copy_from_slice(&self.term.lx);
        copy(self.vxx_next.as_mut(), self.term.lxx.as_ref());
        let (mut d1, mut d2) = (0.0, 0.0);
        let nx = self.problem.nx();
        for k in (0..self.knots.len()).rev() {
            let kn = &mut self.knots[k];
            let c = &kn.cost;
            // Q_x = ℓ_x + f_xᵀ V_x',  Q_u = ℓ_u + f_uᵀ V_x'
            self.qx.copy_from_slice(&c.lx);
            gemv(
                &mut self.qx,
                Accum::Add,
                kn.fxt.as_ref(),
                &self.vx_next,
                1.0,
            );
            self.qu.copy_from_slice(&c.lu);
            gemv(
                &mut self.qu,
                Accum::Add,
                kn.fut.as_ref(),
                &self.vx_next,
                1.0,
            );
            // Q_xx = ℓ_xx + f_xᵀ V_xx' f_x, Q_uu = ℓ_uu + f_uᵀ V_xx' f_u, Q_ux = ℓ_ux + f_uᵀ V_xx' f_x
            copy(self.qxx.as_mut(), c.lxx.as_ref());
            // (left operands f_xᵀ, f_uᵀ stored column-major: see `Knot::fxt`)
            sandwich_pretransposed(
                self.qxx.as_mut(),
                Accum::Add,
                kn.fxt.as_ref(),
                self.vxx_next.as_ref(),
                kn.fx.as_ref(),
                self.tmp_xx.as_mut(),
            );
            copy(self.quu.as_mut(), c.luu.as_ref());
            sandwich_pretransposed(
                self.quu.as_mut(),
                Accum::Add,
                kn.fut.as_ref(),
                self.vxx_next.as_ref(),
                kn.fu.as_ref(),
                self.tmp_xu.as_mut(),
            );
            copy(self.qux.as_mut(), c.lux.as_ref());
            gemm(
                self.qux.as_mut(),
                Accum::Add,
                kn.fut.as_ref(),
                self.tmp_xx.as_ref(),
                1.0,
            );
            // tmp_xx still holds V_xx' f_x from the Q_xx product: Q_ux += f_uᵀ (V_xx' f_x).
            // The dynamics' second-order terms, added into Q_xx, Q_ux and the given Q_uu target.
            let (fx, fu, cache) = (kn.fx.as_ref(), kn.fu.as_ref(), &kn.cache[..]);
            let (curvature, problem) = (&mut self.curvature, self.problem);
            let (x, u, rec, vx_next) = (&self.xs[k], &self.us[k], &self.recs[k], &self.vx_next);
            let (qxx, qux) = (&mut self.qxx, &mut self.qux);
            let mut add_terms = |quu: MatMut<'_, f64>| {
                curvature.add_dynamics_terms(
                    k,
                    problem.dynamics(),
                    x,
                    u,
                    fx,
                    fu,
                    rec,
                    cache,
                    vx_next,
                    qxx.as_mut(),
                    qux.as_mut(),
                    quu,
                );
                symmetrize(qxx.as_mut());
            };
            if exact && !deferred {
                add_terms(self.quu.as_mut());
            }
            if exact {
                // Both orders factor a symmetrized Q_uu in the exact phase.
                symmetrize(self.quu.as_mut());
            }
            // Control-affine dynamics: the terms go in once Q_uu + λI has passed its check, and
            // their Q_uu block, zero by the model's claim, into a scratch matrix.
            let mut add_deferred_terms = || {
                if deferred {
                    self.quu_dyn.fill(0.0);
                    add_terms(self.quu_dyn.as_mut());
                    debug_assert!(
                        (0..self.quu_dyn.ncols())
                            .all(|j| (0..self.quu_dyn.nrows()).all(|i| self.quu_dyn[(i, j)] == 0.0)),
                        "a control-affine model's (λᵀf)_uu is not zero"
                    );
                }
            };
            if let Some(b) = self.problem.control_bounds() {
                // Control-limited DDP (Tassa, Mansard & Todorov 2014): k from the box-QP
                // min ½ δuᵀ(Q_uu + λI)δu + Q_uᵀδu s.t. lower ≤ ū + δu ≤ upper, warm-started at the
                // previous k; K_F = −(Q_uu + λI)_FF⁻¹ Q_ux,F on the free set, K_C = 0.
                for i in 0..kn.k.len() {
                    self.lo[i] = b.lower(k)[i] - self.us[k][i];
                    self.hi[i] = b.upper(k)[i] - self.us[k][i];
                }
                if !exact {
                    // The box-QP's gradient reads the whole matrix and its Cholesky one
                    // triangle: the same matrix for both, as in the exact phase.
                    symmetrize(self.quu.as_mut());
                }
                bounded_step(
                    &mut self.boxqp,
                    KnotQp {
                        k,
                        quu: &self.quu,
                        qu: &self.qu,
                        lambda,
                        lower: &self.lo,
                        upper: &self.hi,
                        warm: &kn.k,
                    },
                    &mut self.tmp_u,
                )?;
                add_deferred_terms();
                kn.k.copy_from_slice(self.boxqp.solution());
                let qux = &self.qux;
                let gain = &mut kn.gain;
                self.boxqp
                    .solve_free_rows(nx, &|i, c| qux[(i, c)], &mut |i, c, v| gain[(i, c)] = -v);
            } else {
                // [k K] = −(Q_uu + λI)⁻¹ [Q_u Q_ux]
                if self.chol.factor(self.quu.as_ref(), lambda).is_err() {
                    return Err(if all_finite_mat(&self.quu) {
                        PassFailure::NotPositiveDefinite(k)
                    } else {
                        PassFailure::NonFinite(k)
                    });
                }
                add_deferred_terms();
                for (i, q) in self.qu.iter().enumerate() {
                    self.rhs[(i, 0)] = *q;
                }
                copy(self.rhs.as_mut().subcols_mut(1, nx), self.qux.as_ref());
                self.chol.solve_in_place(self.rhs.as_mut());
                for (i, kv) in kn.k.iter_mut().enumerate() {
                    *kv = -self.rhs[(i, 0)];
                }
                for j in 0..nx {
                    for i in 0..kn.k.len() {
                        kn.gain[(i, j)] = -self.rhs[(i, j + 1)];
                    }
                }
            }
            // Expected-reduction terms.
            let kq: f64 = kn.k.iter().zip(&self.qu).map(|(a, b)| a * b).sum();
            self.tmp_u.iter_mut().for_each(|v| *v = 0.0);
            gemv(&mut self.tmp_u, Accum::Add, self.quu.as_ref(), &kn.k, 1.0);
            let kqk: f64 = kn.k.iter().zip(&self.tmp_u).map(|(a, b)| a * b).sum();
            d1 += kq;
            d2 += 0.5 * kqk;
            if !(d1 + d2).is_finite() {
                // A non-finite Q_u (or k) that the factorization did not see.
                return Err(PassFailure::NonFinite(k));
            }
            copy_transpose(kn.gain_t.as_mut(), kn.gain.as_ref());
            // V_x = Q_x + Kᵀ(Q_uu k + Q_u) + Q_uxᵀ k
            self.vx.copy_from_slice(&self.qx);
            for (t, q) in self.tmp_u.iter_mut().zip(&self.qu) {
                *t += *q;
            }
            gemv(
                &mut self.vx,
                Accum::Add,
                kn.gain_t.as_ref(),
                &self.tmp_u,
                1.0,
            );
            gemv_t(&mut self.vx, Accum::Add, self.qux.as_ref(), &kn.k, 1.0);
            // V_xx = Q_xx + Kᵀ Q_uu K + Kᵀ Q_ux + Q_uxᵀ K, symmetrized. The last two terms are
            // transposes of each other, so with sym(A) = (A + Aᵀ)/2,
            // V_xx = sym(Q_xx + Kᵀ(Q_uu K + 2 Q_ux)): one product, its left operand Kᵀ stored.
            copy(self.vxx.as_mut(), self.qxx.as_ref());
            copy(self.tmp_ux.as_mut(), self.qux.as_ref());
            self.tmp_ux *= Scale(2.0);
            gemm(
                self.tmp_ux.as_mut(),
                Accum::Add,
                self.quu.as_ref(),
                kn.gain.as_ref(),
                1.0,
            );
            gemm(
                self.vxx.as_mut(),
                Accum::Add,
                kn.gain_t.as_ref(),
                self.tmp_ux.as_ref(),
                1.0,
            );
            symmetrize(self.vxx.as_mut());
            // A non-finite Q_x, Q_xx or Q_ux that Q_uu and Q_u did not show (an overflow in
            // f_xᵀV_xx'f_x, a NaN in the second-order terms' x–x or u–x blocks): it reaches the
            // gains K and the value function here, at this knot. Unchecked, the next knot
            // reported it (one knot late), or, at knot 0, K₀ = NaN made every trial rollout NaN
            // and λ climbed to `lambda_max`. At knot 0 only the gains are used (x₀ is fixed, V₀
            // is never read), so there they are what is checked.
            let finite = if k == 0 {
                all_finite_mat(&kn.gain)
            } else {
                self.vx.iter().all(|v| v.is_finite()) && all_finite_mat(&self.vxx)
            };
            if !finite {
                return Err(PassFailure::NonFinite(k));
            }
            std::mem::swap(&mut self.vx, &mut self.vx_next);
            std::mem::swap(&mut self.vxx, &mut self.vxx_next);
        }
        Ok((d1, d2))
    }

    /// The trial trajectory (and its per-knot records) becomes the nominal.
    fn accept_trial(&mut self) {
        std::mem::swap(&mut self.xs, &mut self.xs_trial);
        std::mem::swap(&mut self.us, &mut self.us_trial);
        std::mem::swap(&mut self.recs, &mut self.recs_trial);
    }

    /// Forward pass (lesson §6): `u_k = ū_k + α k_k + K_k (x_k − x̄_k)`, `x_{k+1} = f(x_k, u_k)`,
    /// into the trial buffers. Returns the trial cost (+∞ when a state or cost is not finite).
    fn forward(&mut self, alpha: f64) -> f64 {
        let problem = self.problem;
        let n = problem.horizon();
        self.xs_trial[0].copy_from_slice(&self.x0);
        let mut total = 0.0;
        for k in 0..n {
            let kn = &mut self.knots[k];
            for ((d, a), b) in self.dx.iter_mut().zip(&self.xs_trial[k]).zip(&self.xs[k]) {
                *d = a - b;
            }
            let u = &mut self.us_trial[k];
            for (i, ui) in u.iter_mut().enumerate() {
                *ui = self.us[k][i] + alpha * kn.k[i];
            }
            // u += K dx, then clamp into the bounds (control-limited forward pass).
            gemv(u, Accum::Add, kn.gain.as_ref(), &self.dx, 1.0);
            if let Some(b) = problem.control_bounds() {
                b.clamp(k, u);
                // A control the box-QP clamped (its step the bound's distance `bound − ū`,
                // bit for bit, and its gain row zero) lands on the bound exactly: the sum
                // ū + (bound − ū) can round to an ulp inside it, and the projected gradient
                // would then count it as free.
                let (lower, upper) = (b.lower(k), b.upper(k));
                for (i, ui) in u.iter_mut().enumerate() {
                    let (step, ubar) = (alpha * kn.k[i], self.us[k][i]);
                    let bound = if step == upper[i] - ubar {
                        upper[i]
                    } else if step == lower[i] - ubar {
                        lower[i]
                    } else {
                        continue;
                    };
                    if (0..kn.gain.ncols()).all(|j| kn.gain[(i, j)] == 0.0) {
                        *ui = bound;
                    }
                }
            }
            let (head, tail) = self.xs_trial.split_at_mut(k + 1);
            let eng = &mut self.engines[0];
            eng.dyn_ad.eval_recorded(
                problem.dynamics(),
                &head[k],
                u,
                &mut tail[0],
                &mut self.recs_trial[k],
            );
            total += eng
                .cost_ad
                .value(problem.running(), k + self.offset, &head[k], u);
            if !(total.is_finite() && tail[0].iter().all(|v| v.is_finite())) {
                self.bad_knot = k;
                return f64::INFINITY;
            }
        }
        total += self
            .term_ad
            .value(problem.terminal(), n + self.offset, &self.xs_trial[n], &[]);
        if total.is_finite() {
            total
        } else {
            self.bad_knot = n;
            f64::INFINITY
        }
    }
}

/// Why a backward pass stopped at a knot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum PassFailure {
    /// `Q_uu + λI` is not positive definite there: a larger λ may pass.
    NotPositiveDefinite(usize),
    /// The recursion is not finite there: no λ mends it.
    NonFinite(usize),
}

/// One knot's box-QP in the bounded backward pass: `Q_uu`, `Q_u`, λ, the bounds on δu and the
/// warm start (the previous k).
#[derive(Clone, Copy)]
struct KnotQp<'a> {
    k: usize,
    quu: &'a Mat<f64>,
    qu: &'a [f64],
    lambda: f64,
    lower: &'a [f64],
    upper: &'a [f64],
    warm: &'a [f64],
}

/// Solve the knot's box-QP `min ½ δuᵀ(Q_uu + λI)δu + Q_uᵀδu` s.t. `lower ≤ δu ≤ upper` from the
/// warm start; afterwards `boxqp` holds the step and its free set. `scratch` has `nu` entries.
///
/// The box-QP descends from its warm start and factors only its free block: where
/// `Q_uu + λI` is indefinite along clamped directions it can stop at a local minimum whose
/// model value (λ included) is above the value 0 of δu = 0, a step that may predict an
/// increase (d₁ + d₂ leaves out ½λ‖δu‖², so the test is the conservative one).
/// δu = 0 is feasible (ū is in the box), so the QP is then solved again from there: its
/// descent keeps the value at most 0. The same re-solve follows a failed factorization from a
/// non-zero warm start: a warm start inside the box along a direction of negative curvature
/// makes that direction free, where δu = 0 may clamp it (a control at its bound with the
/// gradient pointing out). (From δu = 0 every variable not at a bound is free, so an
/// indefinite direction there fails the factorization and the pass: λ rises.)
fn bounded_step(boxqp: &mut BoxQp, qp: KnotQp<'_>, scratch: &mut [f64]) -> Result<(), PassFailure> {
    let KnotQp {
        k,
        quu,
        qu,
        lambda,
        lower,
        upper,
        warm,
    } = qp;
    let h = |i: usize, j: usize| quu[(i, j)] + if i == j { lambda } else { 0.0 };
    let status = boxqp.solve(&h, qu, lower, upper, warm);
    // Bounds are validated and the sizes are the solver's own, so `InvalidInput` means a
    // non-finite `Q_u` (or a non-finite warm start, the previous k).
    let retry = match box_qp_failure(status, k, quu, qu) {
        Some(PassFailure::NotPositiveDefinite(_)) if warm.iter().any(|&v| v != 0.0) => true,
        Some(failure) => return Err(failure),
        None => model_value(boxqp.solution(), quu.as_ref(), qu, lambda, scratch) > 0.0,
    };
    if retry {
        scratch.iter_mut().for_each(|v| *v = 0.0);
        let status = boxqp.solve(&h, qu, lower, upper, scratch);
        if let Some(failure) = box_qp_failure(status, k, quu, qu) {
            return Err(failure);
        }
    }
    Ok(())
}

/// The failure a box-QP status means at knot `k`, or `None` for a usable solution. A failed
/// factorization of a non-finite `Q_uu`, and `InvalidInput` (the solver's own sizes and
/// validated bounds leave only a non-finite `Q_u` or warm start), are `NonFinite`.
fn box_qp_failure(
    status: BoxQpStatus,
    k: usize,
    quu: &Mat<f64>,
    qu: &[f64],
) -> Option<PassFailure> {
    match status {
        BoxQpStatus::InvalidInput => Some(PassFailure::NonFinite(k)),
        BoxQpStatus::NotPositiveDefinite => {
            Some(if all_finite_mat(quu) && qu.iter().all(|v| v.is_finite()) {
                PassFailure::NotPositiveDefinite(k)
            } else {
                PassFailure::NonFinite(k)
            })
        }
        _ => None,
    }
}

/// The box-QP's objective at `step`, `δuᵀQ_u + ½δuᵀ(Q_uu + λI)δu` (`hd` is scratch of the
/// control size).
fn model_value(step: &[f64], quu: MatRef<'_, f64>, qu: &[f64], lambda: f64, hd: &mut [f64]) -> f64 {
    hd.iter_mut().for_each(|v| *v = 0.0);
    gemv(hd, Accum::Add, quu, step, 1.0);
    step.iter()
        .zip(qu)
        .zip(hd.iter())
        .map(|((d, q), h)| d * q + 0.5 * d * (h + lambda * d))
        .sum()
}

/// Whether every entry is finite: the sum of the entries is finite (one pass of additions,
/// about 70 ns for a 14 × 14 matrix on the machine of session 23, ahead of a branch-free
/// `&` of `is_finite` at 75 ns and four lanes of `x·0` at 78 ns), else the entries one by one
/// (a sum can overflow from finite entries).
fn all_finite_mat(m: &Mat<f64>) -> bool {
    let sum: f64 = (0..m.ncols())
        .map(|j| m.col_as_slice(j).iter().sum::<f64>())
        .sum();
    sum.is_finite() || (0..m.ncols()).all(|j| m.col_as_slice(j).iter().all(|v| v.is_finite()))
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Entrywise equal to 1e-15 (the box-QP's Newton step is a Cholesky solve).
    fn close(x: &[f64], y: &[f64]) -> bool {
        x.len() == y.len() && x.iter().zip(y).all(|(a, b)| (a - b).abs() <= 1e-15)
    }

    fn diag(d: &[f64]) -> Mat<f64> {
        Mat::from_fn(d.len(), d.len(), |i, j| if i == j { d[i] } else { 0.0 })
    }

    /// Knot `k`'s QP with `λ = 0`.
    fn knot_qp<'a>(
        k: usize,
        quu: &'a Mat<f64>,
        qu: &'a [f64],
        (lower, upper): (&'a [f64], &'a [f64]),
        warm: &'a [f64],
    ) -> KnotQp<'a> {
        KnotQp {
            k,
            quu,
            qu,
            lambda: 0.0,
            lower,
            upper,
            warm,
        }
    }

    /// `Q_uu + λI = diag(2, −1)`, `Q_u = (0.2, 0.9)`, δu₂ ∈ [0, 1] (ū₂ at its lower bound),
    /// warm start (0, 1). From there the box-QP stops at the local minimum (−0.1, 1) (δu₂
    /// clamped at its upper bound, the gradient −0.1 pushing out), whose value
    /// −0.01 + 0.4 = 0.39 predicts an increase. Solved again from δu = 0, δu₂ is clamped at
    /// its lower bound (gradient 0.9) and the step is the global minimum (−0.1, 0), value
    /// −0.01.
    #[test]
    fn a_local_minimum_above_zero_is_solved_again_from_zero() {
        let (quu, qu) = (diag(&[2.0, -1.0]), [0.2, 0.9]);
        let (lower, upper) = ([-1.0, 0.0], [1.0, 1.0]);
        let mut boxqp = BoxQp::new(2);
        let mut scratch = [0.0; 2];
        let qp = |warm| knot_qp(3, &quu, &qu, (&lower, &upper), warm);
        // The warm start's own minimum, as the box-QP alone finds it.
        let h = |i: usize, j: usize| quu[(i, j)];
        boxqp.solve(&h, &qu, &lower, &upper, &[0.0, 1.0]);
        assert!(close(boxqp.solution(), &[-0.1, 1.0]));
        let value = model_value(boxqp.solution(), quu.as_ref(), &qu, 0.0, &mut scratch);
        assert!((value - 0.39).abs() < 1e-15, "{value}");
        // The knot's step.
        assert_eq!(
            bounded_step(&mut boxqp, qp(&[0.0, 1.0]), &mut scratch),
            Ok(())
        );
        assert!(close(boxqp.solution(), &[-0.1, 0.0]));
        let value = model_value(boxqp.solution(), quu.as_ref(), &qu, 0.0, &mut scratch);
        assert!((value + 0.01).abs() < 1e-15, "{value}");
        // A warm start at the global minimum is kept as it is.
        assert_eq!(
            bounded_step(&mut boxqp, qp(&[-0.1, 0.0]), &mut scratch),
            Ok(())
        );
        assert!(close(boxqp.solution(), &[-0.1, 0.0]));
    }

    /// The same QP with δu₂ ∈ [−1, 1]: from δu = 0 both variables are free, the indefinite
    /// `Q_uu + λI` does not factor, and the pass fails at the knot (λ rises), rather than
    /// taking the warm start's step that predicts an increase.
    #[test]
    fn an_indefinite_free_block_at_zero_fails_the_pass() {
        let (quu, qu) = (diag(&[2.0, -1.0]), [0.2, 0.9]);
        let (lower, upper) = ([-1.0, -1.0], [1.0, 1.0]);
        let mut boxqp = BoxQp::new(2);
        let mut scratch = [0.0; 2];
        let qp = knot_qp(3, &quu, &qu, (&lower, &upper), &[0.0, 1.0]);
        assert_eq!(
            bounded_step(&mut boxqp, qp, &mut scratch),
            Err(PassFailure::NotPositiveDefinite(3))
        );
        // λ = 1.5 makes it definite: the unconstrained minimum (−0.2/3.5, −0.9/0.5) clamped
        // along δu₂, that is (−0.2/3.5, −1).
        let qp = KnotQp { lambda: 1.5, ..qp };
        assert_eq!(bounded_step(&mut boxqp, qp, &mut scratch), Ok(()));
        let x = boxqp.solution();
        assert!((x[0] + 0.2 / 3.5).abs() < 1e-15 && x[1] == -1.0, "{x:?}");
    }

    /// A warm start inside the box along a direction of negative curvature makes that direction
    /// free, and the free block does not factor; δu = 0, where the same control sits at its
    /// bound (δu₂ ∈ [0, 1]) with the gradient pointing out (0.9 > 0), clamps it. The pass
    /// takes that step, (−0.1, 0) with value −0.01, instead of failing at every λ below
    /// |Q_uu,22| (with Q_uu,22 = −1e11 at every λ up to the default `lambda_max`, 1e10: a
    /// `RegularizationLimit` although λ = 0 works). From a warm start of 0 the failure stands.
    #[test]
    fn a_failed_factorization_from_the_warm_start_is_solved_again_from_zero() {
        let (lower, upper) = ([-1.0, 0.0], [1.0, 1.0]);
        let mut boxqp = BoxQp::new(2);
        let mut scratch = [0.0; 2];
        for q22 in [-1.0, -1e11] {
            let (quu, qu) = (diag(&[2.0, q22]), [0.2, 0.9]);
            let qp = knot_qp(3, &quu, &qu, (&lower, &upper), &[0.0, 0.5]);
            let h = |i: usize, j: usize| quu[(i, j)];
            assert_eq!(
                boxqp.solve(&h, &qu, &lower, &upper, &[0.0, 0.5]),
                BoxQpStatus::NotPositiveDefinite
            );
            assert_eq!(bounded_step(&mut boxqp, qp, &mut scratch), Ok(()));
            assert!(
                close(boxqp.solution(), &[-0.1, 0.0]),
                "{:?}",
                boxqp.solution()
            );
            // From δu = 0 with δu₂ ∈ [−1, 1] both are free: no re-solve can help.
            let (lower, upper) = ([-1.0, -1.0], [1.0, 1.0]);
            let qp = knot_qp(3, &quu, &qu, (&lower, &upper), &[0.0, 0.0]);
            assert_eq!(
                bounded_step(&mut boxqp, qp, &mut scratch),
                Err(PassFailure::NotPositiveDefinite(3))
            );
        }
    }

    /// A non-finite `Q_u` or `Q_uu` is `NonFinite`, not a reason to raise λ.
    #[test]
    fn non_finite_knot_qps_are_numerical_failures() {
        let (lower, upper) = ([-1.0, -1.0], [1.0, 1.0]);
        let mut boxqp = BoxQp::new(2);
        let mut scratch = [0.0; 2];
        for (quu, qu) in [
            (diag(&[2.0, 1.0]), [f64::NAN, 0.0]),
            (diag(&[2.0, 1.0]), [f64::INFINITY, 0.0]),
            (diag(&[2.0, f64::NAN]), [0.1, 0.0]),
            (diag(&[f64::INFINITY, 1.0]), [0.1, 0.0]),
        ] {
            let qp = knot_qp(5, &quu, &qu, (&lower, &upper), &[0.0, 0.0]);
            assert_eq!(
                bounded_step(&mut boxqp, qp, &mut scratch),
                Err(PassFailure::NonFinite(5)),
                "{quu:?} {qu:?}"
            );
        }
    }
}
