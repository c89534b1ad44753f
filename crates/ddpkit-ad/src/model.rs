//! Model traits: discrete dynamics, continuous second-order systems and their integrators, costs.
//!
//! Models follow Pinocchio's and Crocoddyl's *model / data* split: the model is immutable and
//! `Sync`; [`Dynamics::create_data`] (and its siblings) allocate a workspace per scalar type, once,
//! which the evaluation functions then use without allocating.

use crate::{AdError, DenseDualWs, Scalar, DENSE_WIDTH};
use ddpkit_linalg::{Mat, MatMut, MatRef};
use num_dual::{Dual64, HyperDual64};

/// Mutable access to one model's workspaces at the four scalar types the derivative engines
/// keep (`f64`, [`Dual64`], [`HyperDual64`], [`DenseDualWs`]), handed to the
/// structure-exploiting hooks ([`Dynamics::jacobians_structured`],
/// [`SecondOrderSystem::acceleration_jacobian`], [`Cost::residual_jacobian`], …) so that they can
/// run the model on any of them without allocating.
pub struct AdWorkspace<'a, D0, D1, D2, D3> {
    /// The `f64` workspace.
    pub real: &'a mut D0,
    /// The [`Dual64`] workspace (first-order directional passes, one direction per pass).
    pub dual: &'a mut D1,
    /// The [`HyperDual64`] workspace (second-order directional passes).
    pub hyper: &'a mut D2,
    /// The [`DenseDualWs`] workspace (first order, [`DENSE_WIDTH`] directions per pass).
    pub dense: &'a mut D3,
}

/// The workspaces of a [`Dynamics`] model, see [`AdWorkspace`].
pub type DynamicsWorkspace<'a, D> = AdWorkspace<
    'a,
    <D as Dynamics>::Data<f64>,
    <D as Dynamics>::Data<Dual64>,
    <D as Dynamics>::Data<HyperDual64>,
    <D as Dynamics>::Data<DenseDualWs>,
>;

/// The workspaces of a [`SecondOrderSystem`], see [`AdWorkspace`].
pub type SystemWorkspace<'a, S> = AdWorkspace<
    'a,
    <S as SecondOrderSystem>::Data<f64>,
    <S as SecondOrderSystem>::Data<Dual64>,
    <S as SecondOrderSystem>::Data<HyperDual64>,
    <S as SecondOrderSystem>::Data<DenseDualWs>,
>;

/// The workspaces of a [`Cost`], see [`AdWorkspace`].
pub type CostWorkspace<'a, C> = AdWorkspace<
    'a,
    <C as Cost>::Data<f64>,
    <C as Cost>::Data<Dual64>,
    <C as Cost>::Data<HyperDual64>,
    <C as Cost>::Data<DenseDualWs>,
>;

/// Discrete-time dynamics `x_{k+1} = f(x_k, u_k)`, written once, generic over the scalar.
pub trait Dynamics: Sync {
    /// Workspace for one evaluation on scalar `T`.
    type Data<T: Scalar>: Send;
    /// State dimension `n`.
    fn nx(&self) -> usize;
    /// Control dimension `m`.
    fn nu(&self) -> usize;
    /// Allocate a workspace for scalar `T`.
    fn create_data<T: Scalar>(&self) -> Self::Data<T>;
    /// The heap bytes one [`create_data`](Dynamics::create_data) workspace on `T` takes (the
    /// sizes its buffers request). The solvers keep four per derivative worker
    /// ([`DynamicsDerivatives::workspace_bytes`](crate::DynamicsDerivatives::workspace_bytes))
    /// and count them against their memory limit before allocating (`ddpkit_ocp`'s
    /// `check_workspace`). Default 0: a model whose workspaces are small (a few vectors) may
    /// keep it; one whose workspaces grow with its size (an arm's `n × n` matrices) should
    /// report them, or the check cannot see them.
    fn data_bytes<T: Scalar>(&self) -> u64 {
        0
    }
    /// Whether `data` was made by this model's [`create_data`](Dynamics::create_data) (or by
    /// an identical model's): a workspace that caches model constants must not be used with
    /// another model of the same size. Default `true` (the workspace holds no constants).
    fn owns_data<T: Scalar>(&self, _data: &Self::Data<T>) -> bool {
        true
    }
    /// Evaluate `xnext = f(x, u)`. Slices have lengths `nx`, `nu`, `nx`.
    fn step<T: Scalar>(&self, data: &mut Self::Data<T>, x: &[T], u: &[T], xnext: &mut [T]);

    /// Optional fast path for `f_x = ∂f/∂x` (nx × nx) and `f_u = ∂f/∂u` (nx × nu) that exploits
    /// the model's structure. Return `false` (the default) to let
    /// [`DynamicsDerivatives::jacobians`](crate::DynamicsDerivatives::jacobians) fall back to
    /// generic dual-number AD through [`step`](Dynamics::step); an override must return the
    /// same matrices (to rounding) when it returns `true`. [`Discretized`] overrides it.
    ///
    /// What the solvers keep at a knot comes with the point, each possibly empty (a model
    /// ignores a slice of a length other than its own):
    /// * `record`: what [`step_recorded`](Dynamics::step_recorded) wrote at `(x, u)`
    ///   ([`record_len`](Dynamics::record_len) values), e.g. the acceleration, which the
    ///   model may reuse instead of recomputing it;
    /// * `cache`: the knot's derivative cache
    ///   ([`derivative_cache_len`](Dynamics::derivative_cache_len) values), which the model may
    ///   fill with what [`contracted_hessian_structured`](Dynamics::contracted_hessian_structured)
    ///   at the same `(x, u)` needs again (RK4's stage Jacobians). A model may rely on its cache
    ///   there only where this method returned `true` at that point; the solvers pass an empty
    ///   cache when no second-order terms will read it (iLQR, and DDP's tensor path).
    #[allow(clippy::too_many_arguments)]
    fn jacobians_structured(
        &self,
        _ws: DynamicsWorkspace<'_, Self>,
        _x: &[f64],
        _u: &[f64],
        _record: &[f64],
        _cache: &mut [f64],
        _fx: MatMut<'_, f64>,
        _fu: MatMut<'_, f64>,
    ) -> bool
    where
        Self: Sized,
    {
        false
    }

    /// Length of the per-knot record that [`step_recorded`](Dynamics::step_recorded) writes
    /// for the structured derivatives (default 0: no record).
    fn record_len(&self) -> usize {
        0
    }

    /// `true` when `f(x, u)` is affine in `u` for every `x`, so that `(λᵀf)_uu = 0` and DDP's
    /// `Q_uu` does not depend on the second-order terms of its knot: the solver then checks
    /// `Q_uu + λI` before computing them, and a backward pass that fails at a knot does not
    /// pay for that knot's terms. Default `false` (always correct; only slower). Claiming
    /// `true` for a model that is not affine drops its `(λᵀf)_uu` from `Q_uu` (debug builds
    /// assert that the term is zero).
    fn control_affine(&self) -> bool {
        false
    }

    /// [`step`](Dynamics::step) in `f64` that also writes into `record`
    /// ([`record_len`](Dynamics::record_len) values) what the derivatives at the same `(x, u)`
    /// can reuse, e.g. the acceleration of a [`Discretized`] Euler scheme: the solvers keep one
    /// record per knot of the rollout that produced the nominal trajectory. Default: `step`.
    fn step_recorded(
        &self,
        data: &mut Self::Data<f64>,
        x: &[f64],
        u: &[f64],
        xnext: &mut [f64],
        _record: &mut [f64],
    ) {
        self.step(data, x, u, xnext);
    }

    /// Length of the per-knot derivative cache (default 0: none), which
    /// [`jacobians_structured`](Dynamics::jacobians_structured) fills at a point for
    /// [`contracted_hessian_structured`](Dynamics::contracted_hessian_structured) at the same
    /// point, e.g. RK4's four stage acceleration Jacobians in [`Discretized`]. DDP on its
    /// contracted path (`ddpkit_ddp`'s default, for both strategies) keeps one cache per
    /// knot, written with the nominal's Jacobians and read by every backward pass at that
    /// nominal (the engine fills it with NaN before the model writes it, so that what the
    /// model leaves unwritten is never read as a stale value).
    fn derivative_cache_len(&self) -> usize {
        0
    }

    /// Optional fast path for the Hessian blocks of the scalar `λᵀf(x, u)`: `hxx = (λᵀf)_xx`
    /// (nx × nx), `hux = (λᵀf)_ux` (nu × nx), `huu = (λᵀf)_uu` (nu × nu). Return `false` (the
    /// default) for generic hyper-dual AD through [`step`](Dynamics::step). [`Discretized`]
    /// overrides it for all three schemes (RK4 through its stages).
    ///
    /// What the caller knows at `(x, u)` comes with it, each possibly absent or empty (a model
    /// ignores a slice of a length other than its own):
    /// * `first`: `(f_x, f_u)` at the same point (from
    ///   [`DynamicsDerivatives::jacobians`](crate::DynamicsDerivatives::jacobians)), which a
    ///   model may reuse instead of recomputing first derivatives;
    /// * `record`: what [`step_recorded`](Dynamics::step_recorded) wrote at `(x, u)`;
    /// * `cache`: what [`jacobians_structured`](Dynamics::jacobians_structured) kept at `(x, u)`.
    #[allow(clippy::too_many_arguments)]
    fn contracted_hessian_structured(
        &self,
        _ws: DynamicsWorkspace<'_, Self>,
        _x: &[f64],
        _u: &[f64],
        _lambda: &[f64],
        _first: Option<(MatRef<'_, f64>, MatRef<'_, f64>)>,
        _record: &[f64],
        _cache: &[f64],
        _hxx: MatMut<'_, f64>,
        _hux: MatMut<'_, f64>,
        _huu: MatMut<'_, f64>,
    ) -> bool
    where
        Self: Sized,
    {
        false
    }
}

/// A continuous-time mechanical system `q̈ = a(q, v, u)` with state `x = (q, v)`, `v = q̇`.
pub trait SecondOrderSystem: Sync {
    /// Workspace for one evaluation on scalar `T`.
    type Data<T: Scalar>: Send;
    /// Number of generalized coordinates (the state has `2·nq` entries).
    fn nq(&self) -> usize;
    /// Control dimension.
    fn nu(&self) -> usize;
    /// Allocate a workspace for scalar `T`.
    fn create_data<T: Scalar>(&self) -> Self::Data<T>;
    /// See [`Dynamics::data_bytes`]: the heap bytes of one
    /// [`create_data`](SecondOrderSystem::create_data) workspace on `T`. Default 0.
    fn data_bytes<T: Scalar>(&self) -> u64 {
        0
    }
    /// See [`Dynamics::owns_data`]. Default `true`.
    fn owns_data<T: Scalar>(&self, _data: &Self::Data<T>) -> bool {
        true
    }
    /// `true` when `a(q, v, u)` is affine in `u` (e.g. `M(q)⁻¹(u − h(q, v))`), which makes the
    /// Euler schemes' step affine in `u` ([`Dynamics::control_affine`]). Default `false`.
    fn control_affine(&self) -> bool {
        false
    }
    /// Write the acceleration `a(q, v, u)` into `acc` (length `nq`).
    fn acceleration<T: Scalar>(
        &self,
        data: &mut Self::Data<T>,
        q: &[T],
        v: &[T],
        u: &[T],
        acc: &mut [T],
    );

    /// Optional fast path for the acceleration Jacobian `jac = ∂a/∂(q, v, u)`
    /// (nq × (2·nq + nu), columns ordered `q`, `v`, `u`). Return `false` (the default) to get
    /// generic [`DenseDualWs`] AD through [`acceleration`](SecondOrderSystem::acceleration),
    /// [`DENSE_WIDTH`] input directions per pass; an override must agree with it to rounding.
    /// `acc`, when given, is `a(q, v, u)` itself (computed by the step that produced the
    /// point), which a system may use instead of recomputing it (the result must not change
    /// beyond rounding).
    fn acceleration_jacobian(
        &self,
        _ws: SystemWorkspace<'_, Self>,
        _q: &[f64],
        _v: &[f64],
        _u: &[f64],
        _acc: Option<&[f64]>,
        _jac: MatMut<'_, f64>,
    ) -> bool
    where
        Self: Sized,
    {
        false
    }

    /// Optional fast path for the contracted acceleration Hessian
    /// `hess = ∂²(μᵀa)/∂z²` over `z = (q, v, u)` ((2·nq + nu) square, symmetric, full).
    /// Return `false` (the default) for generic [`HyperDual64`] AD through
    /// [`acceleration`](SecondOrderSystem::acceleration), one pass per pair of directions.
    /// `acc_jac`, when given, is `∂a/∂z` at the same point (nq × (2·nq + nu)), which the
    /// Hessian by the RNEA route needs and may reuse instead of recomputing; `acc`, when
    /// given, is `a(q, v, u)` itself (from the step that produced the point).
    #[allow(clippy::too_many_arguments)]
    fn acceleration_contracted_hessian(
        &self,
        _ws: SystemWorkspace<'_, Self>,
        _q: &[f64],
        _v: &[f64],
        _u: &[f64],
        _mu: &[f64],
        _acc_jac: Option<MatRef<'_, f64>>,
        _acc: Option<&[f64]>,
        _hess: MatMut<'_, f64>,
    ) -> bool
    where
        Self: Sized,
    {
        false
    }
}

/// Time discretization of a [`SecondOrderSystem`] with step `dt`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Integrator {
    /// Explicit Euler, the lesson's scheme: `q⁺ = q + dt·v`, `v⁺ = v + dt·a(q, v, u)`.
    Euler,
    /// Semi-implicit (symplectic) Euler: `v⁺ = v + dt·a(q, v, u)`, `q⁺ = q + dt·v⁺`.
    SemiImplicitEuler,
    /// Classical fourth-order Runge–Kutta on `ẋ = (v, a(q, v, u))` with `u` held over the step.
    Rk4,
}

impl Integrator {
    /// Parse `euler`, `semi-implicit-euler` (also `semi_implicit_euler`, `symplectic-euler`),
    /// `rk4`.
    pub fn parse(s: &str) -> Option<Self> {
        match s.to_ascii_lowercase().replace('_', "-").as_str() {
            "euler" | "explicit-euler" => Some(Self::Euler),
            "semi-implicit-euler" | "symplectic-euler" | "semi-implicit" => {
                Some(Self::SemiImplicitEuler)
            }
            "rk4" | "runge-kutta" => Some(Self::Rk4),
            _ => None,
        }
    }

    /// Canonical name, the inverse of [`Integrator::parse`].
    pub fn name(self) -> &'static str {
        match self {
            Self::Euler => "euler",
            Self::SemiImplicitEuler => "semi-implicit-euler",
            Self::Rk4 => "rk4",
        }
    }
}

/// A [`SecondOrderSystem`] discretized by an [`Integrator`]: itself a [`Dynamics`], whose
/// derivatives (first and second order) come from the chain rule through the scheme (RK4
/// through its four stages) over the system's acceleration derivatives (its fast paths, or AD
/// of [`SecondOrderSystem::acceleration`]); AD through the whole step stays the reference.
#[derive(Debug, Clone)]
pub struct Discretized<S> {
    system: S,
    integrator: Integrator,
    dt: f64,
}

impl<S: SecondOrderSystem> Discretized<S> {
    /// Discretize `system` with step `dt` (must be finite and > 0).
    pub fn new(system: S, integrator: Integrator, dt: f64) -> Result<Self, AdError> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(AdError::InvalidParameter {
                name: "dt",
                value: dt,
                expected: "a finite time step > 0",
            });
        }
        Ok(Self {
            system,
            integrator,
            dt,
        })
    }
    /// The continuous system.
    pub fn system(&self) -> &S {
        &self.system
    }
    /// The integrator.
    pub fn integrator(&self) -> Integrator {
        self.integrator
    }
    /// The time step.
    pub fn dt(&self) -> f64 {
        self.dt
    }
}

/// Workspace of [`Discretized`]: the system's own data plus integrator stages and the buffers
/// of the structured derivatives (acceleration Jacobian and contracted Hessian).
#[derive(Debug, Clone)]
pub struct DiscretizedData<D, T> {
    /// The continuous system's workspace.
    pub system: D,
    acc: Vec<T>,
    // RK4 stage buffers: q and v of the stage point, and the four (q̇, v̇) slopes. `qs`, `vs`,
    // `us` also hold the seeded inputs of the acceleration-level AD fallback.
    qs: Vec<T>,
    vs: Vec<T>,
    us: Vec<T>,
    kq: [Vec<T>; 4],
    kv: [Vec<T>; 4],
    // Structured derivatives: ∂a/∂z (nq × nz; RK4: the four stages' side by side,
    // nq × 4nz), ∂²(μᵀa)/∂z² (nz × nz), μ (nq).
    ajac: Mat<f64>,
    ahess: Mat<f64>,
    mu: Vec<f64>,
    // RK4's structured derivatives (empty for the Euler schemes): the stage states X_s (4 × 2nq)
    // and accelerations a_s (4 × nq), ∂k_s/∂z (2nq × 4nz), the stage input Jacobian G_s, a
    // product buffer and the accumulated Hessian (nz × nz each), the stage adjoint ρ_s and a
    // buffer (2nq each).
    rk_x: Vec<f64>,
    rk_acc: Vec<f64>,
    rk_dk: Mat<f64>,
    rk_g: Mat<f64>,
    rk_t: Mat<f64>,
    rk_h: Mat<f64>,
    rk_rho: Vec<f64>,
    rk_tmp: Vec<f64>,
}

/// The continuous system's four workspaces inside [`Discretized`]'s, for the system's hooks:
/// `real` is the `f64` one's (borrowed apart from the structured buffers beside it), the
/// others' are taken whole.
fn system_workspace<'a, S: SecondOrderSystem>(
    real: &'a mut S::Data<f64>,
    dual: &'a mut DiscretizedData<S::Data<Dual64>, Dual64>,
    hyper: &'a mut DiscretizedData<S::Data<HyperDual64>, HyperDual64>,
    dense: &'a mut DiscretizedData<S::Data<DenseDualWs>, DenseDualWs>,
) -> SystemWorkspace<'a, S> {
    AdWorkspace {
        real,
        dual: &mut dual.system,
        hyper: &mut hyper.system,
        dense: &mut dense.system,
    }
}

/// RK4's stage offsets: stage `s` is evaluated at `X_s = x + RK4_C[s]·dt·k_{s−1}`.
const RK4_C: [f64; 4] = [0.0, 0.5, 0.5, 1.0];
/// RK4's weights: `x⁺ = x + dt/6 · Σ_s RK4_W[s]·k_s`.
const RK4_W: [f64; 4] = [1.0, 2.0, 2.0, 1.0];

impl<S: SecondOrderSystem> Discretized<S> {
    /// The step's recorded acceleration(s), when `record` is one (of [`Dynamics::record_len`]
    /// values: the Euler schemes' `a`, RK4's four stage accelerations); records of any other
    /// length are ignored.
    fn recorded_acceleration<'r>(&self, record: &'r [f64]) -> Option<&'r [f64]> {
        (record.len() == self.record_len() && !record.is_empty()).then_some(record)
    }

    /// RK4's derivative cache when `cache` is one ([`Dynamics::derivative_cache_len`] values:
    /// the four stage acceleration Jacobians `A_s`, `ajac`'s `nq × 4nz` column-major); `None`
    /// for the Euler schemes and for a cache of any other length.
    fn stage_jacobian_cache<'c>(&self, cache: &'c [f64]) -> Option<&'c [f64]> {
        let len = self.derivative_cache_len();
        (len > 0 && cache.len() == len).then_some(cache)
    }

    /// The chain rule of [`Dynamics::jacobians_structured`], with the step's record (its
    /// acceleration(s)) when known: the Euler schemes' here, RK4's by
    /// [`rk4_jacobians`](Self::rk4_jacobians), which also fills `cache` when given.
    #[allow(clippy::too_many_arguments)]
    fn structured_jacobians(
        &self,
        ws: DynamicsWorkspace<'_, Self>,
        x: &[f64],
        u: &[f64],
        acc: Option<&[f64]>,
        cache: Option<&mut [f64]>,
        mut fx: MatMut<'_, f64>,
        mut fu: MatMut<'_, f64>,
    ) -> bool {
        if matches!(self.integrator, Integrator::Rk4) {
            return self.rk4_jacobians(ws, x, u, acc, cache, fx, fu);
        }
        let n = self.system.nq();
        let m = self.system.nu();
        let (q, v) = x.split_at(n);
        let dt = self.dt;
        let AdWorkspace {
            real,
            dual,
            hyper,
            dense,
        } = ws;
        let jac = &mut real.ajac;
        let sws = system_workspace::<S>(&mut real.system, dual, hyper, dense);
        let structured = self
            .system
            .acceleration_jacobian(sws, q, v, u, acc, jac.as_mut());
        if !structured {
            acceleration_jacobian_ad(&self.system, dense, q, v, u, jac.as_mut());
        }
        let semi = matches!(self.integrator, Integrator::SemiImplicitEuler);
        let c = if semi { dt * dt } else { 0.0 };
        let jac = jac.as_ref();
        for j in 0..2 * n {
            let id = |r: usize| f64::from(r == j);
            let a = jac.col(j);
            // q⁺ rows, then v⁺ rows.
            let (aq, av) = (
                |i: usize| id(i) + dt * id(i + n) + c * a[i],
                |i: usize| id(i + n) + dt * a[i],
            );
            euler_column(fx.as_mut().col_mut(j), n, aq, av);
        }
        for j in 0..m {
            let a = jac.col(2 * n + j);
            euler_column(fu.as_mut().col_mut(j), n, |i| c * a[i], |i| dt * a[i]);
        }
        true
    }

    /// RK4's stages at `(x, u)`, into `real`'s RK4 buffers: the stage states
    /// `X_s = x + c_s·dt·k_{s−1}` (formed as [`Dynamics::step`] forms them), the accelerations
    /// `a_s = a(X_s, u)`, the acceleration Jacobians `A_s = ∂a/∂(q, v, u)` at `(X_s, u)` (the
    /// system's fast path, or its AD default) in `ajac`'s column block `s`, and
    /// `∂k_s/∂z` in `rk_dk`'s block `s`, `z = (x, u)`, `k_s = (v_s, a_s)`:
    ///
    /// `∂X_s/∂z = E + c_s·dt·∂k_{s−1}/∂z` (`E = [I 0]`), `∂v_s/∂z` its velocity rows, and
    /// `∂a_s/∂z = A_s·[∂X_s/∂z; 0 I] = A_s + c_s·dt·A_{s,x}·∂k_{s−1}/∂z`.
    ///
    /// `recorded`: the step's record (the four accelerations, [`Dynamics::step_recorded`]),
    /// used instead of the four ABA passes; the stage states are formed from it exactly as the
    /// step formed them, so the result is the same to the last bit. `cached`: the four `A_s`
    /// as [`rk4_jacobians`](Self::rk4_jacobians) kept them at the same point
    /// ([`Dynamics::derivative_cache_len`]), copied instead of recomputed (the same bits).
    #[allow(clippy::too_many_arguments)]
    fn rk4_stages(
        &self,
        real: &mut DiscretizedData<S::Data<f64>, f64>,
        dual: &mut DiscretizedData<S::Data<Dual64>, Dual64>,
        hyper: &mut DiscretizedData<S::Data<HyperDual64>, HyperDual64>,
        dense: &mut DiscretizedData<S::Data<DenseDualWs>, DenseDualWs>,
        x: &[f64],
        u: &[f64],
        recorded: Option<&[f64]>,
        cached: Option<&[f64]>,
    ) {
        let n = self.system.nq();
        let nx = 2 * n;
        let nz = nx + self.system.nu();
        let DiscretizedData {
            system: rsys,
            ajac,
            rk_dk,
            rk_x,
            rk_acc,
            ..
        } = real;
        for s in 0..4 {
            let hs = RK4_C[s] * self.dt;
            let (prev, cur) = rk_x.split_at_mut(s * nx);
            let cur = &mut cur[..nx];
            if s == 0 {
                cur.copy_from_slice(x);
            } else {
                let (pv, pa) = (&prev[(s - 1) * nx + n..], &rk_acc[(s - 1) * n..s * n]);
                for i in 0..n {
                    cur[i] = x[i] + pv[i] * hs;
                    cur[n + i] = x[n + i] + pa[i] * hs;
                }
            }
            let (qs, vs) = cur.split_at(n);
            let stage_acc = &mut rk_acc[s * n..(s + 1) * n];
            match recorded {
                Some(r) => stage_acc.copy_from_slice(&r[s * n..(s + 1) * n]),
                None => self.system.acceleration(rsys, qs, vs, u, stage_acc),
            }
            let acc = &rk_acc[s * n..(s + 1) * n];
            if let Some(c) = cached {
                let block = s * nz * n..(s + 1) * nz * n;
                let src = MatRef::from_column_major_slice(&c[block], n, nz);
                ddpkit_linalg::copy(ajac.as_mut().submatrix_mut(0, s * nz, n, nz), src);
            } else {
                let sws = system_workspace::<S>(rsys, dual, hyper, dense);
                let jac = ajac.as_mut().submatrix_mut(0, s * nz, n, nz);
                if !self
                    .system
                    .acceleration_jacobian(sws, qs, vs, u, Some(acc), jac)
                {
                    let jac = ajac.as_mut().submatrix_mut(0, s * nz, n, nz);
                    acceleration_jacobian_ad(&self.system, dense, qs, vs, u, jac);
                }
            }
            let (done, rest) = rk_dk.as_mut().split_at_col_mut(s * nz);
            let mut dk = rest.submatrix_mut(0, 0, nx, nz);
            for j in 0..nz {
                for i in 0..n {
                    let carry = if s > 0 {
                        hs * done[(n + i, (s - 1) * nz + j)]
                    } else {
                        0.0
                    };
                    dk[(i, j)] = f64::from(j == n + i) + carry;
                    dk[(n + i, j)] = ajac[(i, s * nz + j)];
                }
            }
            if s > 0 {
                ddpkit_linalg::gemm(
                    dk.submatrix_mut(n, 0, n, nz),
                    ddpkit_linalg::Accum::Add,
                    ajac.as_ref().submatrix(0, s * nz, n, nx),
                    done.as_ref().submatrix(0, (s - 1) * nz, nx, nz),
                    hs,
                );
            }
        }
    }

    /// RK4's Jacobians by the chain rule through its stages ([`rk4_stages`](Self::rk4_stages)):
    /// `[f_x f_u] = E + dt/6 · Σ_s w_s·∂k_s/∂z`, `w = (1, 2, 2, 1)`. Four acceleration
    /// Jacobians (the system's fast path) and three `nq × 2nq × nz` products, instead of `nz`
    /// dual-number passes through the four stages. With `cache` (of
    /// [`Dynamics::derivative_cache_len`] values) the four `A_s` are kept there for
    /// [`rk4_contracted_hessian`](Self::rk4_contracted_hessian) at the same point.
    #[allow(clippy::too_many_arguments)]
    fn rk4_jacobians(
        &self,
        ws: DynamicsWorkspace<'_, Self>,
        x: &[f64],
        u: &[f64],
        recorded: Option<&[f64]>,
        cache: Option<&mut [f64]>,
        mut fx: MatMut<'_, f64>,
        mut fu: MatMut<'_, f64>,
    ) -> bool {
        let AdWorkspace {
            real,
            dual,
            hyper,
            dense,
        } = ws;
        self.rk4_stages(real, dual, hyper, dense, x, u, recorded, None);
        let n = self.system.nq();
        let nx = 2 * n;
        let nz = nx + self.system.nu();
        if let Some(c) = cache.filter(|c| c.len() == self.derivative_cache_len()) {
            let dst = MatMut::from_column_major_slice_mut(c, n, 4 * nz);
            ddpkit_linalg::copy(dst, real.ajac.as_ref());
        }
        let c = self.dt / 6.0;
        let dk = &real.rk_dk;
        for j in 0..nz {
            for i in 0..nx {
                let sum: f64 = (0..4).map(|s| RK4_W[s] * dk[(i, s * nz + j)]).sum();
                let value = f64::from(i == j) + c * sum;
                if j < nx {
                    fx[(i, j)] = value;
                } else {
                    fu[(i, j - nx)] = value;
                }
            }
        }
        true
    }

    /// RK4's contracted Hessian `∂²(λᵀf)/∂z²` through its stages. The step is linear in the
    /// slopes `k_s = F(Y_s)`, `F(q, v, u) = (v, a(q, v, u))`, `Y_s = (X_s, u)`, and `X_s` is linear
    /// in `z` and `k_{s−1}`, so all curvature is the stages':
    ///
    /// `∂²(λᵀf)/∂z² = Σ_s G_sᵀ · ∂²(μ_sᵀa)/∂Y² (Y_s) · G_s`, `G_s = ∂Y_s/∂z = [∂X_s/∂z; 0 I]`,
    ///
    /// with `μ_s` the velocity half of the stage adjoint `ρ_s = ∂(λᵀf)/∂k_s` (total), from
    /// `ρ_3 = dt/6·λ`, `ρ_{s−1} = dt/6·w_{s−1}·λ + c_s·dt·F_Xᵀ(X_s)ρ_s`,
    /// `F_Xᵀρ = (A_qᵀρ_v, ρ_q + A_vᵀρ_v)`. Each stage's `∂²(μ_sᵀa)` is the system's fast path
    /// ([`SecondOrderSystem::acceleration_contracted_hessian`] with `A_s` and `a_s` given) or its
    /// AD default. `cached`: the four `A_s` kept by [`rk4_jacobians`](Self::rk4_jacobians) at
    /// the same point, used instead of recomputing them.
    #[allow(clippy::too_many_arguments)]
    fn rk4_contracted_hessian(
        &self,
        ws: DynamicsWorkspace<'_, Self>,
        x: &[f64],
        u: &[f64],
        recorded: Option<&[f64]>,
        cached: Option<&[f64]>,
        lambda: &[f64],
        hxx: MatMut<'_, f64>,
        hux: MatMut<'_, f64>,
        huu: MatMut<'_, f64>,
    ) -> bool {
        let AdWorkspace {
            real,
            dual,
            hyper,
            dense,
        } = ws;
        self.rk4_stages(real, dual, hyper, dense, x, u, recorded, cached);
        let n = self.system.nq();
        let m = self.system.nu();
        let nx = 2 * n;
        let nz = nx + m;
        let c = self.dt / 6.0;
        let DiscretizedData {
            system: rsys,
            ajac,
            ahess,
            mu,
            rk_x,
            rk_acc,
            rk_dk,
            rk_g,
            rk_t,
            rk_h,
            rk_rho,
            rk_tmp,
            ..
        } = real;
        for (r, &l) in rk_rho.iter_mut().zip(lambda) {
            *r = c * RK4_W[3] * l;
        }
        rk_h.fill(0.0);
        for s in (0..4).rev() {
            let (qs, vs) = rk_x[s * nx..(s + 1) * nx].split_at(n);
            mu.copy_from_slice(&rk_rho[n..nx]);
            let sws = system_workspace::<S>(rsys, dual, hyper, dense);
            let a_s = ajac.as_ref().submatrix(0, s * nz, n, nz);
            let acc = &rk_acc[s * n..(s + 1) * n];
            if !self.system.acceleration_contracted_hessian(
                sws,
                qs,
                vs,
                u,
                mu,
                Some(a_s),
                Some(acc),
                ahess.as_mut(),
            ) {
                acceleration_hessian_ad(&self.system, hyper, qs, vs, u, mu, ahess.as_mut());
            }
            if s == 0 {
                // G_0 = I.
                ddpkit_linalg::add_to(rk_h.as_mut(), ahess.as_ref());
                continue;
            }
            let hs = RK4_C[s] * self.dt;
            for j in 0..nz {
                for i in 0..nz {
                    let carry = if i < nx {
                        hs * rk_dk[(i, (s - 1) * nz + j)]
                    } else {
                        0.0
                    };
                    rk_g[(i, j)] = f64::from(i == j) + carry;
                }
            }
            ddpkit_linalg::sandwich(
                rk_h.as_mut(),
                ddpkit_linalg::Accum::Add,
                rk_g.as_ref(),
                ahess.as_ref(),
                rk_g.as_ref(),
                rk_t.as_mut(),
            );
            for i in 0..n {
                let (mut gq, mut gv) = (0.0, rk_rho[i]);
                for r in 0..n {
                    gq += ajac[(r, s * nz + i)] * rk_rho[n + r];
                    gv += ajac[(r, s * nz + n + i)] * rk_rho[n + r];
                }
                rk_tmp[i] = gq;
                rk_tmp[n + i] = gv;
            }
            for i in 0..nx {
                rk_rho[i] = c * RK4_W[s - 1] * lambda[i] + hs * rk_tmp[i];
            }
        }
        ddpkit_linalg::symmetrize(rk_h.as_mut());
        let h = rk_h.as_ref();
        ddpkit_linalg::copy(hxx, h.submatrix(0, 0, nx, nx));
        ddpkit_linalg::copy(hux, h.submatrix(nx, 0, m, nx));
        ddpkit_linalg::copy(huu, h.submatrix(nx, nx, m, m));
        true
    }

    /// `μ` of `λᵀf = (terms linear in x) + μᵀa(q, v, u)`: `μ = dt·λ_v` (explicit Euler),
    /// `μ = dt·λ_v + dt²·λ_q` (semi-implicit Euler), since `v⁺ = v + dt·a` and `q⁺ = q + dt·v`
    /// resp. `q⁺ = q + dt·v + dt²·a`.
    fn contraction_weights(&self, lambda: &[f64], mu: &mut [f64]) {
        let n = self.system.nq();
        let dt = self.dt;
        for i in 0..n {
            mu[i] = match self.integrator {
                Integrator::SemiImplicitEuler => dt * lambda[n + i] + dt * dt * lambda[i],
                _ => dt * lambda[n + i],
            };
        }
    }
}

/// Column `dst` (length `2n`) of `f_x` or `f_u` of an Euler scheme: rows `i < n` from `top(i)`,
/// rows `n + i` from `bottom(i)`; over a contiguous slice when the column is one.
#[inline(always)]
fn euler_column(
    mut dst: ddpkit_linalg::ColMut<'_, f64>,
    n: usize,
    top: impl Fn(usize) -> f64,
    bottom: impl Fn(usize) -> f64,
) {
    match dst.as_mut().try_as_col_major_mut() {
        Some(col) => {
            let (t, b) = col.as_slice_mut().split_at_mut(n);
            for (i, (t, b)) in t.iter_mut().zip(b.iter_mut()).enumerate() {
                *t = top(i);
                *b = bottom(i);
            }
        }
        None => {
            for i in 0..n {
                dst[i] = top(i);
                dst[n + i] = bottom(i);
            }
        }
    }
}

/// `jac = ∂a/∂(q, v, u)` by [`DenseDualWs`] passes of the acceleration, [`DENSE_WIDTH`] input
/// directions per pass (the last chunk zero-padded) — the default of
/// [`SecondOrderSystem::acceleration_jacobian`].
fn acceleration_jacobian_ad<S: SecondOrderSystem>(
    sys: &S,
    d: &mut DiscretizedData<S::Data<DenseDualWs>, DenseDualWs>,
    q: &[f64],
    v: &[f64],
    u: &[f64],
    mut jac: MatMut<'_, f64>,
) {
    let n = sys.nq();
    let nz = 2 * n + sys.nu();
    for start in (0..nz).step_by(DENSE_WIDTH) {
        // Input z_j is seeded along direction j − start of this chunk.
        let seed = |b: &mut [DenseDualWs], s: &[f64], off: usize| {
            for (i, (d, &x)) in b.iter_mut().zip(s).enumerate() {
                *d = DenseDualWs::variable(x, (i + off).wrapping_sub(start));
            }
        };
        seed(&mut d.qs, q, 0);
        seed(&mut d.vs, v, n);
        seed(&mut d.us, u, 2 * n);
        sys.acceleration(&mut d.system, &d.qs, &d.vs, &d.us, &mut d.acc);
        for j in start..nz.min(start + DENSE_WIDTH) {
            for i in 0..n {
                jac[(i, j)] = d.acc[i].eps[j - start];
            }
        }
    }
}

/// `hess = ∂²(μᵀa)/∂z²` by one [`HyperDual64`] pass of the acceleration per pair of input
/// directions (the default of [`SecondOrderSystem::acceleration_contracted_hessian`]).
fn acceleration_hessian_ad<S: SecondOrderSystem>(
    sys: &S,
    d: &mut DiscretizedData<S::Data<HyperDual64>, HyperDual64>,
    q: &[f64],
    v: &[f64],
    u: &[f64],
    mu: &[f64],
    mut hess: MatMut<'_, f64>,
) {
    let n = sys.nq();
    let nz = 2 * n + sys.nu();
    for a in 0..nz {
        for b in a..nz {
            let seed = |buf: &mut [HyperDual64], s: &[f64], off: usize| {
                for (i, (h, &x)) in buf.iter_mut().zip(s).enumerate() {
                    *h = HyperDual64::new(x, f64::from(i + off == a), f64::from(i + off == b), 0.0);
                }
            };
            seed(&mut d.qs, q, 0);
            seed(&mut d.vs, v, n);
            seed(&mut d.us, u, 2 * n);
            sys.acceleration(&mut d.system, &d.qs, &d.vs, &d.us, &mut d.acc);
            let s: f64 = d.acc.iter().zip(mu).map(|(o, m)| o.eps1eps2 * m).sum();
            hess[(a, b)] = s;
            hess[(b, a)] = s;
        }
    }
}

impl<S: SecondOrderSystem> Dynamics for Discretized<S> {
    type Data<T: Scalar> = DiscretizedData<S::Data<T>, T>;

    fn owns_data<T: Scalar>(&self, data: &Self::Data<T>) -> bool {
        self.system.owns_data(&data.system)
    }

    fn nx(&self) -> usize {
        2 * self.system.nq()
    }
    fn nu(&self) -> usize {
        self.system.nu()
    }
    /// The system's workspace, the stage buffers (`3n + m` values of `T`, and `8n` more for
    /// RK4) and, in `f64`, the structured derivatives' buffers: `∂a/∂z` (`n × (2n + m)`),
    /// `∂²(μᵀa)/∂z²` and `μ`; for RK4 four stages' `∂a/∂z` and `∂k/∂z` (`2n × 4(2n + m)`),
    /// three more `(2n + m)²` matrices and `16n` values (stage states, accelerations, adjoint).
    fn data_bytes<T: Scalar>(&self) -> u64 {
        let n = self.system.nq();
        let m = self.system.nu();
        let nz = 2 * n + m;
        let t = std::mem::size_of::<T>() as u64;
        let rk = matches!(self.integrator, Integrator::Rk4);
        let stages = if rk { 11 * n + m } else { 3 * n + m } as u64;
        let structured = if rk {
            ddpkit_linalg::mat_bytes(n, 4 * nz)
                + ddpkit_linalg::mat_bytes(2 * n, 4 * nz)
                + 4 * ddpkit_linalg::mat_bytes(nz, nz)
                + 8 * (n + 8 * n + 4 * n + 2 * n + 2 * n) as u64
        } else {
            ddpkit_linalg::mat_bytes(n, nz) + ddpkit_linalg::mat_bytes(nz, nz) + 8 * n as u64
        };
        self.system
            .data_bytes::<T>()
            .saturating_add(stages * t)
            .saturating_add(structured)
    }
    fn create_data<T: Scalar>(&self) -> Self::Data<T> {
        let n = self.system.nq();
        let m = self.system.nu();
        let nz = 2 * n + m;
        let z = |k: usize| vec![T::zero(); k];
        let rk = matches!(self.integrator, Integrator::Rk4);
        let zr = || if rk { vec![T::zero(); n] } else { Vec::new() };
        let (ajac, ahess, mu) = if rk {
            (Mat::zeros(n, 4 * nz), Mat::zeros(nz, nz), vec![0.0; n])
        } else {
            (Mat::zeros(n, nz), Mat::zeros(nz, nz), vec![0.0; n])
        };
        let rk_len = |k: usize| if rk { vec![0.0; k] } else { Vec::new() };
        let rk_mat = |r: usize, c: usize| {
            if rk {
                Mat::zeros(r, c)
            } else {
                Mat::zeros(0, 0)
            }
        };
        DiscretizedData {
            system: self.system.create_data(),
            acc: z(n),
            qs: z(n),
            vs: z(n),
            us: z(m),
            kq: [zr(), zr(), zr(), zr()],
            kv: [zr(), zr(), zr(), zr()],
            ajac,
            ahess,
            mu,
            rk_x: rk_len(8 * n),
            rk_acc: rk_len(4 * n),
            rk_dk: rk_mat(2 * n, 4 * nz),
            rk_g: rk_mat(nz, nz),
            rk_t: rk_mat(nz, nz),
            rk_h: rk_mat(nz, nz),
            rk_rho: rk_len(2 * n),
            rk_tmp: rk_len(2 * n),
        }
    }

    /// Euler schemes: from `A = ∂a/∂(q, v, u)` ([`SecondOrderSystem::acceleration_jacobian`],
    /// or its AD default) by the chain rule. Explicit Euler: `f_x = [[I, dt·I], [dt·A_q,
    /// I + dt·A_v]]`, `f_u = [[0], [dt·A_u]]`; semi-implicit Euler: `f_x = [[I + dt²A_q,
    /// dt·I + dt²A_v], [dt·A_q, I + dt·A_v]]`, `f_u = [[dt²A_u], [dt·A_u]]`. RK4: the chain
    /// rule through its four stages, `[f_x f_u] = E + dt/6·Σ_s w_s·∂k_s/∂z` (`E = [I 0]`,
    /// `w = (1, 2, 2, 1)`, `∂k_s/∂z` from the stages' acceleration Jacobians: see
    /// `Discretized::rk4_stages`).
    ///
    /// A record of the step (its acceleration, or RK4's four) is handed to
    /// [`SecondOrderSystem::acceleration_jacobian`] instead of being recomputed. RK4 also
    /// keeps its four stage acceleration Jacobians in `cache` when it is one
    /// ([`derivative_cache_len`](Dynamics::derivative_cache_len) values).
    #[allow(clippy::too_many_arguments)]
    fn jacobians_structured(
        &self,
        ws: DynamicsWorkspace<'_, Self>,
        x: &[f64],
        u: &[f64],
        record: &[f64],
        cache: &mut [f64],
        fx: MatMut<'_, f64>,
        fu: MatMut<'_, f64>,
    ) -> bool {
        let acc = self.recorded_acceleration(record);
        self.structured_jacobians(ws, x, u, acc, Some(cache), fx, fu)
    }

    /// Euler schemes: affine in `u` when the acceleration is (`v⁺ = v + dt·a`, and `q⁺` is
    /// affine in `v⁺`); RK4 evaluates `a` at states that depend on `u`, so `false`.
    fn control_affine(&self) -> bool {
        !matches!(self.integrator, Integrator::Rk4) && self.system.control_affine()
    }

    /// Euler schemes: `a(q, v, u)`, the first (and only) acceleration of the step; RK4: its
    /// four stages' accelerations `a_s = a(X_s, u)`, one after the other (`4·nq` values).
    fn record_len(&self) -> usize {
        match self.integrator {
            Integrator::Rk4 => 4 * self.system.nq(),
            Integrator::Euler | Integrator::SemiImplicitEuler => self.system.nq(),
        }
    }

    fn step_recorded(
        &self,
        data: &mut Self::Data<f64>,
        x: &[f64],
        u: &[f64],
        xnext: &mut [f64],
        record: &mut [f64],
    ) {
        self.step(data, x, u, xnext);
        if self.recorded_acceleration(record).is_some() {
            match self.integrator {
                Integrator::Rk4 => {
                    for (r, a) in record.chunks_exact_mut(self.system.nq()).zip(&data.kv) {
                        r.copy_from_slice(a);
                    }
                }
                Integrator::Euler | Integrator::SemiImplicitEuler => {
                    record.copy_from_slice(&data.acc)
                }
            }
        }
    }

    /// RK4: its four stage acceleration Jacobians `A_s = ∂a/∂(q, v, u)(X_s, u)`, `nq × nz`
    /// each, side by side column-major (`4·nq·(2nq + nu)` values), which its contracted
    /// Hessian needs again at every backward pass; the Euler schemes read theirs back from
    /// `f_x`, `f_u` instead (0).
    fn derivative_cache_len(&self) -> usize {
        match self.integrator {
            Integrator::Rk4 => {
                let n = self.system.nq();
                4 * n * (2 * n + self.system.nu())
            }
            Integrator::Euler | Integrator::SemiImplicitEuler => 0,
        }
    }

    /// Euler schemes: `λᵀf = (terms linear in x) + μᵀa(q, v, u)` (see
    /// [`Integrator`]; `μ = dt·λ_v`, or `dt·λ_v + dt²·λ_q` for semi-implicit Euler), so the
    /// Hessian of `λᵀf` over `z = (x, u)` is `∂²(μᵀa)/∂z²`
    /// ([`SecondOrderSystem::acceleration_contracted_hessian`] or its AD default). RK4: below.
    ///
    /// With `first = (f_x, f_u)` the acceleration Jacobian is read back from their velocity
    /// rows (both schemes: `v⁺ = v + dt·a`, so `A_{q,v} = (f_x[v⁺, ·] − [0, I]) / dt`,
    /// `A_u = f_u[v⁺, ·] / dt`, exact up to the rounding of `1 + dt·A_v`) and handed to the
    /// system's Hessian instead of being recomputed; a record of the step (the acceleration)
    /// is handed over as `a` itself.
    ///
    /// RK4: `Σ_s G_sᵀ·∂²(μ_sᵀa)/∂Y²(Y_s)·G_s` over its four stages `Y_s = (X_s, u)`,
    /// `G_s = ∂Y_s/∂z`, with `μ_s` from the adjoint of the stages (`Discretized`'s
    /// `rk4_contracted_hessian`); `first` is not used, a record of the step (the four stages'
    /// accelerations) replaces the stages' ABA passes, and a cache that
    /// [`jacobians_structured`](Dynamics::jacobians_structured) filled at the same point (the
    /// four `A_s`) replaces their recomputation: bitwise the same blocks, and 14 % fewer
    /// instructions per exact-DDP solve of panda-reach with RK4 (docs/benchmarks.md,
    /// "panda-reach with RK4").
    #[allow(clippy::too_many_arguments)]
    fn contracted_hessian_structured(
        &self,
        ws: DynamicsWorkspace<'_, Self>,
        x: &[f64],
        u: &[f64],
        lambda: &[f64],
        first: Option<(MatRef<'_, f64>, MatRef<'_, f64>)>,
        record: &[f64],
        cache: &[f64],
        hxx: MatMut<'_, f64>,
        hux: MatMut<'_, f64>,
        huu: MatMut<'_, f64>,
    ) -> bool {
        if matches!(self.integrator, Integrator::Rk4) {
            let acc = self.recorded_acceleration(record);
            let stages = self.stage_jacobian_cache(cache);
            return self.rk4_contracted_hessian(ws, x, u, acc, stages, lambda, hxx, hux, huu);
        }
        let n = self.system.nq();
        let nx = 2 * n;
        let m = self.system.nu();
        let (q, v) = x.split_at(n);
        let AdWorkspace {
            real,
            dual,
            hyper,
            dense,
        } = ws;
        let h = &mut real.ahess;
        let mu = &mut real.mu;
        self.contraction_weights(lambda, mu);
        let acc_jac = match first {
            Some((fx, fu))
                if fx.nrows() == nx && fx.ncols() == nx && fu.nrows() == nx && fu.ncols() == m =>
            {
                let jac = &mut real.ajac;
                ddpkit_linalg::copy(
                    jac.as_mut().submatrix_mut(0, 0, n, nx),
                    fx.submatrix(n, 0, n, nx),
                );
                ddpkit_linalg::copy(
                    jac.as_mut().submatrix_mut(0, nx, n, m),
                    fu.submatrix(n, 0, n, m),
                );
                for i in 0..n {
                    jac[(i, n + i)] -= 1.0;
                }
                *jac *= ddpkit_linalg::Scale(1.0 / self.dt);
                Some(real.ajac.as_ref())
            }
            _ => None,
        };
        let acc = self.recorded_acceleration(record);
        let sws = system_workspace::<S>(&mut real.system, dual, hyper, dense);
        if !self
            .system
            .acceleration_contracted_hessian(sws, q, v, u, mu, acc_jac, acc, h.as_mut())
        {
            acceleration_hessian_ad(&self.system, hyper, q, v, u, mu, h.as_mut());
        }
        let h = h.as_ref();
        ddpkit_linalg::copy(hxx, h.submatrix(0, 0, nx, nx));
        ddpkit_linalg::copy(hux, h.submatrix(nx, 0, m, nx));
        ddpkit_linalg::copy(huu, h.submatrix(nx, nx, m, m));
        true
    }

    fn step<T: Scalar>(&self, d: &mut Self::Data<T>, x: &[T], u: &[T], xnext: &mut [T]) {
        let n = self.system.nq();
        let (q, v) = x.split_at(n);
        let dt = self.dt;
        match self.integrator {
            Integrator::Euler => {
                self.system.acceleration(&mut d.system, q, v, u, &mut d.acc);
                for i in 0..n {
                    xnext[i] = q[i] + v[i] * dt;
                    xnext[n + i] = v[i] + d.acc[i] * dt;
                }
            }
            Integrator::SemiImplicitEuler => {
                self.system.acceleration(&mut d.system, q, v, u, &mut d.acc);
                for i in 0..n {
                    let vn = v[i] + d.acc[i] * dt;
                    xnext[n + i] = vn;
                    xnext[i] = q[i] + vn * dt;
                }
            }
            Integrator::Rk4 => {
                // k1 at (q, v); k2 at x + dt/2 k1; k3 at x + dt/2 k2; k4 at x + dt k3.
                let h = [0.0, 0.5 * dt, 0.5 * dt, dt];
                for s in 0..4 {
                    if s == 0 {
                        d.qs.copy_from_slice(q);
                        d.vs.copy_from_slice(v);
                    } else {
                        for i in 0..n {
                            d.qs[i] = q[i] + d.kq[s - 1][i] * h[s];
                            d.vs[i] = v[i] + d.kv[s - 1][i] * h[s];
                        }
                    }
                    self.system
                        .acceleration(&mut d.system, &d.qs, &d.vs, u, &mut d.acc);
                    d.kq[s].copy_from_slice(&d.vs);
                    d.kv[s].copy_from_slice(&d.acc);
                }
                let c = dt / 6.0;
                for i in 0..n {
                    xnext[i] =
                        q[i] + (d.kq[0][i] + d.kq[1][i] * 2.0 + d.kq[2][i] * 2.0 + d.kq[3][i]) * c;
                    xnext[n + i] =
                        v[i] + (d.kv[0][i] + d.kv[1][i] * 2.0 + d.kv[2][i] * 2.0 + d.kv[3][i]) * c;
                }
            }
        }
    }
}

/// A stage or terminal cost in least-squares-plus-scalar form,
///
/// `ℓ(x, u) = ½ Σᵢ wᵢ rᵢ(x, u)² + s(x, u)`,
///
/// written once, generic over the scalar. The residual part gives iLQR its Gauss–Newton Hessian
/// `J_rᵀ W J_r`; the exact Hessian adds `Σᵢ wᵢ rᵢ ∇²rᵢ` and both add `∇²s`. A terminal cost is
/// evaluated with an empty control slice (`nu() == 0`).
pub trait Cost: Sync {
    /// Workspace for one evaluation on scalar `T`.
    type Data<T: Scalar>: Send;
    /// State dimension.
    fn nx(&self) -> usize;
    /// Control dimension (0 for a terminal cost).
    fn nu(&self) -> usize;
    /// Allocate a workspace for scalar `T`.
    fn create_data<T: Scalar>(&self) -> Self::Data<T>;
    /// See [`Dynamics::data_bytes`]: the heap bytes of one
    /// [`create_data`](Cost::create_data) workspace on `T`
    /// ([`CostDerivatives::workspace_bytes`](crate::CostDerivatives::workspace_bytes) counts
    /// four). Default 0.
    fn data_bytes<T: Scalar>(&self) -> u64 {
        0
    }
    /// Number of residuals `rᵢ` (may be 0).
    fn n_residuals(&self) -> usize;
    /// The residual weights `wᵢ ≥ 0` (length [`n_residuals`](Cost::n_residuals)).
    fn weights(&self) -> &[f64];
    /// Write the residuals `r(x, u)` at knot `k` into `r`.
    fn residuals<T: Scalar>(
        &self,
        data: &mut Self::Data<T>,
        k: usize,
        x: &[T],
        u: &[T],
        r: &mut [T],
    );
    /// Whether [`scalar`](Cost::scalar) is non-zero (lets the derivative code skip it).
    fn has_scalar(&self) -> bool {
        false
    }
    /// The non-least-squares part `s(x, u)` at knot `k` (default 0).
    fn scalar<T: Scalar>(&self, _data: &mut Self::Data<T>, _k: usize, _x: &[T], _u: &[T]) -> T {
        T::zero()
    }

    /// Optional fast path for the residual Jacobian `jac = ∂r/∂(x, u)`
    /// ([`n_residuals`](Cost::n_residuals) × (nx + nu), columns `x` then `u`) at knot `k`.
    /// Return `false` (the default) for generic [`Dual64`] AD through
    /// [`residuals`](Cost::residuals), one pass per input direction.
    fn residual_jacobian(
        &self,
        _ws: CostWorkspace<'_, Self>,
        _k: usize,
        _x: &[f64],
        _u: &[f64],
        _jac: MatMut<'_, f64>,
    ) -> bool
    where
        Self: Sized,
    {
        false
    }

    /// Optional closed form of the whole Gauss–Newton model at knot `k`: the value `ℓ`, the
    /// gradient `ℓ_z = J_rᵀ W r + ∇s` and the Hessian `J_rᵀ W J_r + ∇²s` written into `out`,
    /// and the residuals `r` into `r` (length [`n_residuals`](Cost::n_residuals)), for costs
    /// whose residual Jacobian is mostly structural (identity rows of tracking terms), where
    /// the dense products `J_rᵀ W J_r` would be mostly zeros. The exact Hessian then adds
    /// [`residual_curvature`](Cost::residual_curvature) with `cᵢ = wᵢ rᵢ` (without it the exact
    /// Hessian falls back to the AD reference). Return `false` (the default) for the generic
    /// [`residual_jacobian`](Cost::residual_jacobian) route.
    fn gauss_newton_expansion(
        &self,
        _ws: CostWorkspace<'_, Self>,
        _k: usize,
        _x: &[f64],
        _u: &[f64],
        _r: &mut [f64],
        _out: &mut crate::CostExpansion,
    ) -> bool
    where
        Self: Sized,
    {
        false
    }

    /// Optional fast path for the residual curvature `hess = Σᵢ cᵢ ∇²rᵢ(x, u)`
    /// ((nx + nu) square, full) with given coefficients `c` (the engine passes `cᵢ = wᵢ rᵢ`, so
    /// that the exact Hessian is `J_rᵀ W J_r + hess + ∇²s`). Only used together with
    /// [`residual_jacobian`](Cost::residual_jacobian); return `false` (the default) for generic
    /// hyper-dual AD of the whole cost.
    #[allow(clippy::too_many_arguments)]
    fn residual_curvature(
        &self,
        _ws: CostWorkspace<'_, Self>,
        _k: usize,
        _x: &[f64],
        _u: &[f64],
        _c: &[f64],
        _hess: MatMut<'_, f64>,
    ) -> bool
    where
        Self: Sized,
    {
        false
    }
}

/// Evaluate `ℓ = ½ Σ wᵢ rᵢ² + s` on any scalar, with `r` a scratch of length `n_residuals`.
pub fn cost_value<C: Cost, T: Scalar>(
    cost: &C,
    data: &mut C::Data<T>,
    k: usize,
    x: &[T],
    u: &[T],
    r: &mut [T],
) -> T {
    cost.residuals(data, k, x, u, r);
    let mut acc = T::zero();
    for (ri, wi) in r.iter().zip(cost.weights()) {
        acc += *ri * *ri * (0.5 * wi);
    }
    if cost.has_scalar() {
        acc += cost.scalar(data, k, x, u);
    }
    acc
}
