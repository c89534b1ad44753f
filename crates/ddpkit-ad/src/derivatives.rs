//! Derivative engines: forward-mode dual numbers through a model written once.
//!
//! * First order: one [`Dual64`] pass per input direction `z_j` of `z = (x, u)` gives column `j`
//!   of `[f_x f_u]` (and of the residual Jacobian of a cost).
//! * Second order: one [`HyperDual64`] pass per pair `a ≤ b` of input directions gives
//!   `∂²f/∂z_a∂z_b` for every output. Kept per output, that is the three-index tensor
//!   ([`SecondOrderTensors`]); contracted on the fly with a vector `λ`, it is the Hessian of the
//!   scalar `λᵀf` ([`DynamicsDerivatives::contracted_hessian`]) and no tensor is formed.
//!
//! All buffers live in the engine, created once per model; evaluation does not allocate.
//!
//! Sizes: the engines' methods take `x`, `u` (and `λ`) of the model's `nx`, `nu` (`nx`), and
//! output blocks of the documented shapes. They check this first and panic with a message
//! naming the method, the argument and both sizes (as faer's views and
//! [`Tensor3::contract`] do): before session 24 a short `x` was silently read with the
//! previous call's entries beyond its end, giving a wrong `f_x`. The solvers check a
//! problem's sizes once, with typed errors (`ddpkit_ocp::ProblemError`),
//! before they call these.

use crate::model::{cost_value, AdWorkspace, Cost, Dynamics};
use crate::DenseDualWs;
use ddpkit_linalg::{Mat, MatMut, MatRef};
use num_dual::{Dual64, HyperDual64};

/// Panics unless every `(argument, length, expected)` matches, naming `op` and the argument.
#[track_caller]
fn check_lengths(op: &str, args: &[(&str, usize, usize)]) {
    for &(name, got, want) in args {
        assert!(
            got == want,
            "{op}: {name} has length {got}, expected {want}"
        );
    }
}

/// Panics unless the `owner`'s (model's or cost's) sizes are the engine's and `x`, `u` have
/// them.
#[track_caller]
fn check_point(
    op: &str,
    owner: &str,
    (nx, nu): (usize, usize),
    (engine_nx, engine_nu): (usize, usize),
    x: &[f64],
    u: &[f64],
) {
    if (nx, nu) != (engine_nx, engine_nu) {
        panic!(
            "{op}: the {owner} has nx = {nx}, nu = {nu}, the engine was made for nx = \
             {engine_nx}, nu = {engine_nu}"
        );
    }
    check_lengths(op, &[("x", x.len(), nx), ("u", u.len(), nu)]);
}

/// Panics unless `m` is `rows × cols`, naming `op` and the block.
#[track_caller]
fn check_shape(op: &str, name: &str, (r, c): (usize, usize), rows: usize, cols: usize) {
    assert!(
        (r, c) == (rows, cols),
        "{op}: {name} is {r} × {c}, expected {rows} × {cols}"
    );
}

/// A three-index tensor `T[i](a, b)`: a stack of `n_out` matrices of size `n_row × n_col`.
///
/// Layout: `data[(i·n_col + b)·n_row + a]` holds `T[i](a, b)`, i.e. each slice `i` is a
/// column-major `n_row × n_col` matrix ([`Tensor3::slice`]). For the dynamics, `f_xx[i](a, b) =
/// ∂²f_i/∂x_a∂x_b`, `f_ux[i](a, b) = ∂²f_i/∂u_a∂x_b` and `f_uu[i](a, b) = ∂²f_i/∂u_a∂u_b`.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor3 {
    n_out: usize,
    n_row: usize,
    n_col: usize,
    data: Vec<f64>,
}

impl Tensor3 {
    /// A zero tensor of the given shape.
    pub fn zeros(n_out: usize, n_row: usize, n_col: usize) -> Self {
        Self {
            n_out,
            n_row,
            n_col,
            data: vec![0.0; n_out * n_row * n_col],
        }
    }
    /// `(n_out, n_row, n_col)`.
    pub fn shape(&self) -> (usize, usize, usize) {
        (self.n_out, self.n_row, self.n_col)
    }
    /// Entry `T[i](a, b)`.
    #[inline]
    pub fn get(&self, i: usize, a: usize, b: usize) -> f64 {
        self.data[(i * self.n_col + b) * self.n_row + a]
    }
    #[inline]
    fn set(&mut self, i: usize, a: usize, b: usize, v: f64) {
        self.data[(i * self.n_col + b) * self.n_row + a] = v;
    }
    /// Matrix slice `T[i]` (`n_row × n_col`).
    pub fn slice(&self, i: usize) -> MatRef<'_, f64> {
        let s = self.n_row * self.n_col;
        MatRef::from_column_major_slice(&self.data[i * s..(i + 1) * s], self.n_row, self.n_col)
    }
    /// The contraction `dst = Σᵢ λᵢ T[i]` (accumulated into `dst` when `add` is true). Every
    /// slice enters, those with `λᵢ = 0` too: a non-finite entry makes the result NaN, as on
    /// the contracted path (`0·∞`); until session 23 a slice with `λᵢ = 0` was skipped, so a
    /// model with a non-finite second derivative failed on one path and not on the other.
    pub fn contract(&self, lambda: &[f64], mut dst: MatMut<'_, f64>, add: bool) {
        assert_eq!(
            lambda.len(),
            self.n_out,
            "contraction vector has the wrong length"
        );
        if !add {
            dst.fill(0.0);
        }
        for (i, &l) in lambda.iter().enumerate() {
            for b in 0..self.n_col {
                for a in 0..self.n_row {
                    dst[(a, b)] += l * self.get(i, a, b);
                }
            }
        }
    }
}

/// The explicit second-order tensors of discrete dynamics at one point.
#[derive(Debug, Clone, PartialEq)]
pub struct SecondOrderTensors {
    /// `f_xx`: shape `(nx, nx, nx)`.
    pub fxx: Tensor3,
    /// `f_ux`: shape `(nx, nu, nx)`; `f_xu[i] = f_ux[i]ᵀ`.
    pub fux: Tensor3,
    /// `f_uu`: shape `(nx, nu, nu)`.
    pub fuu: Tensor3,
}

impl SecondOrderTensors {
    /// Zero tensors for state dimension `nx` and control dimension `nu`.
    pub fn zeros(nx: usize, nu: usize) -> Self {
        Self {
            fxx: Tensor3::zeros(nx, nx, nx),
            fux: Tensor3::zeros(nx, nu, nx),
            fuu: Tensor3::zeros(nx, nu, nu),
        }
    }
    /// The contractions `(λᵀf)_xx`, `(λᵀf)_ux`, `(λᵀf)_uu` of the stored tensors, accumulated
    /// into the given blocks when `add` is true.
    pub fn contract(
        &self,
        lambda: &[f64],
        hxx: MatMut<'_, f64>,
        hux: MatMut<'_, f64>,
        huu: MatMut<'_, f64>,
        add: bool,
    ) {
        self.fxx.contract(lambda, hxx, add);
        self.fux.contract(lambda, hux, add);
        self.fuu.contract(lambda, huu, add);
    }
}

/// Derivative workspace ("data") for a [`Dynamics`] model: first derivatives with [`Dual64`]
/// (or the model's structured path, which may use [`DenseDual`](crate::DenseDual) lanes),
/// second derivatives with [`HyperDual64`]. Create one per model (or per knot for parallel use).
pub struct DynamicsDerivatives<D: Dynamics> {
    nx: usize,
    nu: usize,
    d0: D::Data<f64>,
    d1: D::Data<Dual64>,
    d2: D::Data<HyperDual64>,
    d3: D::Data<DenseDualWs>,
    x1: Vec<Dual64>,
    u1: Vec<Dual64>,
    o1: Vec<Dual64>,
    x2: Vec<HyperDual64>,
    u2: Vec<HyperDual64>,
    o2: Vec<HyperDual64>,
}

impl<D: Dynamics> DynamicsDerivatives<D> {
    /// Whether this engine's workspaces were made by `model` ([`Dynamics::owns_data`]): an
    /// engine made for another model of the same size would compute with that model's cached
    /// constants.
    pub fn belongs_to(&self, model: &D) -> bool {
        model.owns_data(&self.d0)
            && model.owns_data(&self.d1)
            && model.owns_data(&self.d2)
            && model.owns_data(&self.d3)
    }

    /// The heap bytes [`new`](Self::new) allocates for `model`: its four workspaces
    /// ([`Dynamics::data_bytes`] on `f64`, `Dual64`, `HyperDual64` and [`DenseDualWs`]) and the
    /// seeded input and output vectors, `(2n_x + n_u)·(16 + 32)` bytes. A solver keeps one per
    /// derivative worker, and DDP one more.
    pub fn workspace_bytes(model: &D) -> u64 {
        let (nx, nu) = (model.nx() as u64, model.nu() as u64);
        // Saturating throughout (a user's model may report any size; the check refuses it).
        let seeds = nx.saturating_mul(2).saturating_add(nu).saturating_mul(
            (std::mem::size_of::<Dual64>() + std::mem::size_of::<HyperDual64>()) as u64,
        );
        [
            model.data_bytes::<f64>(),
            model.data_bytes::<Dual64>(),
            model.data_bytes::<HyperDual64>(),
            model.data_bytes::<DenseDualWs>(),
            seeds,
        ]
        .into_iter()
        .fold(0, u64::saturating_add)
    }

    /// Allocate the workspace for `model`.
    pub fn new(model: &D) -> Self {
        let (nx, nu) = (model.nx(), model.nu());
        Self {
            nx,
            nu,
            d0: model.create_data(),
            d1: model.create_data(),
            d2: model.create_data(),
            d3: model.create_data(),
            x1: vec![Dual64::from(0.0); nx],
            u1: vec![Dual64::from(0.0); nu],
            o1: vec![Dual64::from(0.0); nx],
            x2: vec![HyperDual64::from(0.0); nx],
            u2: vec![HyperDual64::from(0.0); nu],
            o2: vec![HyperDual64::from(0.0); nx],
        }
    }

    /// Plain evaluation `xnext = f(x, u)` in `f64`.
    pub fn eval(&mut self, model: &D, x: &[f64], u: &[f64], xnext: &mut [f64]) {
        self.check_point("DynamicsDerivatives::eval", model, x, u);
        check_lengths(
            "DynamicsDerivatives::eval",
            &[("xnext", xnext.len(), self.nx)],
        );
        model.step(&mut self.d0, x, u, xnext);
    }

    /// The engine belongs to a model of `model`'s sizes, and `x`, `u` have them.
    #[track_caller]
    fn check_point(&self, op: &str, model: &D, x: &[f64], u: &[f64]) {
        check_point(
            op,
            "model",
            (model.nx(), model.nu()),
            (self.nx, self.nu),
            x,
            u,
        );
    }

    /// Shapes of `f_x` (nx × nx) and `f_u` (nx × nu).
    #[track_caller]
    fn check_first(&self, op: &str, fx: (usize, usize), fu: (usize, usize)) {
        check_shape(op, "f_x", fx, self.nx, self.nx);
        check_shape(op, "f_u", fu, self.nx, self.nu);
    }

    /// Length of `λ` (nx) and shapes of the blocks `h_xx` (nx × nx), `h_ux` (nu × nx),
    /// `h_uu` (nu × nu).
    #[track_caller]
    fn check_second(
        &self,
        op: &str,
        lambda: &[f64],
        hxx: (usize, usize),
        hux: (usize, usize),
        huu: (usize, usize),
    ) {
        check_lengths(op, &[("lambda", lambda.len(), self.nx)]);
        check_shape(op, "h_xx", hxx, self.nx, self.nx);
        check_shape(op, "h_ux", hux, self.nu, self.nx);
        check_shape(op, "h_uu", huu, self.nu, self.nu);
    }

    /// [`eval`](Self::eval) that also writes the model's per-knot record
    /// ([`Dynamics::step_recorded`], [`Dynamics::record_len`] values) into `record`.
    pub fn eval_recorded(
        &mut self,
        model: &D,
        x: &[f64],
        u: &[f64],
        xnext: &mut [f64],
        record: &mut [f64],
    ) {
        let op = "DynamicsDerivatives::eval_recorded";
        self.check_point(op, model, x, u);
        check_lengths(op, &[("xnext", xnext.len(), self.nx)]);
        model.step_recorded(&mut self.d0, x, u, xnext, record);
    }

    /// [`jacobians`](Self::jacobians) at a knot: at a point whose
    /// [`eval_recorded`](Self::eval_recorded) wrote `record`, filling the knot's derivative
    /// `cache` ([`Dynamics::derivative_cache_len`] values, or empty for none) for
    /// [`contracted_hessian_at_knot`](Self::contracted_hessian_at_knot) at the same point
    /// ([`Dynamics::jacobians_structured`]; the model ignores a record or cache of the wrong
    /// length). Same `f_x`, `f_u` as [`jacobians`](Self::jacobians). The cache is filled with
    /// NaN first (whatever its length), so that what the model does not write (all of it
    /// where the model has no structured path) can never be read back as a stale value: a
    /// Hessian made from it is NaN, not wrong.
    #[allow(clippy::too_many_arguments)]
    pub fn jacobians_at_knot(
        &mut self,
        model: &D,
        x: &[f64],
        u: &[f64],
        record: &[f64],
        cache: &mut [f64],
        fx: MatMut<'_, f64>,
        fu: MatMut<'_, f64>,
    ) {
        let op = "DynamicsDerivatives::jacobians_at_knot";
        self.check_point(op, model, x, u);
        self.check_first(op, (fx.nrows(), fx.ncols()), (fu.nrows(), fu.ncols()));
        self.jacobians_with(model, x, u, record, cache, fx, fu);
    }

    /// `f_x = ∂f/∂x` (nx × nx) and `f_u = ∂f/∂u` (nx × nu): the model's structured fast path
    /// ([`Dynamics::jacobians_structured`], e.g. the chain rule through a [`Discretized`]
    /// Euler scheme) when it has one, else [`jacobians_reference`](Self::jacobians_reference).
    ///
    /// [`Discretized`]: crate::Discretized
    pub fn jacobians(
        &mut self,
        model: &D,
        x: &[f64],
        u: &[f64],
        fx: MatMut<'_, f64>,
        fu: MatMut<'_, f64>,
    ) {
        let op = "DynamicsDerivatives::jacobians";
        self.check_point(op, model, x, u);
        self.check_first(op, (fx.nrows(), fx.ncols()), (fu.nrows(), fu.ncols()));
        self.jacobians_with(model, x, u, &[], &mut [], fx, fu);
    }

    #[allow(clippy::too_many_arguments)]
    fn jacobians_with(
        &mut self,
        model: &D,
        x: &[f64],
        u: &[f64],
        record: &[f64],
        cache: &mut [f64],
        mut fx: MatMut<'_, f64>,
        mut fu: MatMut<'_, f64>,
    ) {
        let ws = AdWorkspace {
            real: &mut self.d0,
            dual: &mut self.d1,
            hyper: &mut self.d2,
            dense: &mut self.d3,
        };
        cache.fill(f64::NAN);
        let structured =
            model.jacobians_structured(ws, x, u, record, cache, fx.as_mut(), fu.as_mut());
        if !structured {
            cache.fill(f64::NAN);
            self.jacobians_reference(model, x, u, fx, fu);
        }
    }

    /// The generic reference for [`jacobians`](Self::jacobians): `nx + nu` directional
    /// [`Dual64`] passes through [`Dynamics::step`], pass `j` seeded along `z_j`, `z = (x, u)`,
    /// giving column `j` of `[f_x f_u]`.
    pub fn jacobians_reference(
        &mut self,
        model: &D,
        x: &[f64],
        u: &[f64],
        mut fx: MatMut<'_, f64>,
        mut fu: MatMut<'_, f64>,
    ) {
        let op = "DynamicsDerivatives::jacobians_reference";
        self.check_point(op, model, x, u);
        self.check_first(op, (fx.nrows(), fx.ncols()), (fu.nrows(), fu.ncols()));
        let (nx, nu) = (self.nx, self.nu);
        load_duals(&mut self.x1, &mut self.u1, x, u);
        for j in 0..nx + nu {
            seed_direction(&mut self.x1, &mut self.u1, j, 1.0);
            model.step(&mut self.d1, &self.x1, &self.u1, &mut self.o1);
            for i in 0..nx {
                if j < nx {
                    fx[(i, j)] = self.o1[i].eps;
                } else {
                    fu[(i, j - nx)] = self.o1[i].eps;
                }
            }
            seed_direction(&mut self.x1, &mut self.u1, j, 0.0);
        }
    }

    /// One hyper-dual pass seeded along input directions `a` (ε₁) and `b` (ε₂) of `z = (x, u)`;
    /// afterwards `self.o2[i].eps1eps2 = ∂²f_i/∂z_a∂z_b`.
    fn second_pass(&mut self, model: &D, x: &[f64], u: &[f64], a: usize, b: usize) {
        load_hyper_duals(&mut self.x2, &mut self.u2, x, u, a, b);
        model.step(&mut self.d2, &self.x2, &self.u2, &mut self.o2);
    }

    /// The Hessian blocks of the scalar `λᵀf(x, u)`, computed directly (no tensor formed):
    /// `hxx = (λᵀf)_xx` (nx × nx), `hux = (λᵀf)_ux` (nu × nx), `huu = (λᵀf)_uu` (nu × nu).
    /// Uses the model's structured fast path ([`Dynamics::contracted_hessian_structured`]:
    /// for a [`Discretized`] Euler scheme `λᵀf = linear + μᵀa`, so only `∂²(μᵀa)` is needed;
    /// for RK4 the stages' `∂²(μ_sᵀa)` chained through the stages' adjoint)
    /// when it has one, else [`contracted_hessian_reference`](Self::contracted_hessian_reference).
    ///
    /// [`Discretized`]: crate::Discretized
    #[allow(clippy::too_many_arguments)]
    pub fn contracted_hessian(
        &mut self,
        model: &D,
        x: &[f64],
        u: &[f64],
        lambda: &[f64],
        hxx: MatMut<'_, f64>,
        hux: MatMut<'_, f64>,
        huu: MatMut<'_, f64>,
    ) {
        self.check_hessian_args(
            "DynamicsDerivatives::contracted_hessian",
            model,
            x,
            u,
            None,
            lambda,
            (hxx.as_ref(), hux.as_ref(), huu.as_ref()),
        );
        self.contracted_hessian_with(model, x, u, None, &[], &[], lambda, hxx, hux, huu);
    }

    /// The checks of the `contracted_hessian` methods.
    #[allow(clippy::too_many_arguments)]
    #[track_caller]
    fn check_hessian_args(
        &self,
        op: &str,
        model: &D,
        x: &[f64],
        u: &[f64],
        first: Option<(MatRef<'_, f64>, MatRef<'_, f64>)>,
        lambda: &[f64],
        (hxx, hux, huu): (MatRef<'_, f64>, MatRef<'_, f64>, MatRef<'_, f64>),
    ) {
        self.check_point(op, model, x, u);
        if let Some((fx, fu)) = first {
            self.check_first(op, (fx.nrows(), fx.ncols()), (fu.nrows(), fu.ncols()));
        }
        let shape = |m: MatRef<'_, f64>| (m.nrows(), m.ncols());
        self.check_second(op, lambda, shape(hxx), shape(hux), shape(huu));
    }

    /// [`contracted_hessian`](Self::contracted_hessian) at a point where `f_x`, `f_u` are
    /// already known (from [`jacobians`](Self::jacobians) at the same `(x, u)`): the model's
    /// structured path may reuse them (the arm's RNEA route then skips its own first
    /// derivatives). Same result up to rounding.
    #[allow(clippy::too_many_arguments)]
    pub fn contracted_hessian_given(
        &mut self,
        model: &D,
        x: &[f64],
        u: &[f64],
        fx: MatRef<'_, f64>,
        fu: MatRef<'_, f64>,
        lambda: &[f64],
        hxx: MatMut<'_, f64>,
        hux: MatMut<'_, f64>,
        huu: MatMut<'_, f64>,
    ) {
        let first = Some((fx, fu));
        self.check_hessian_args(
            "DynamicsDerivatives::contracted_hessian_given",
            model,
            x,
            u,
            first,
            lambda,
            (hxx.as_ref(), hux.as_ref(), huu.as_ref()),
        );
        self.contracted_hessian_with(model, x, u, first, &[], &[], lambda, hxx, hux, huu);
    }

    /// [`contracted_hessian_given`](Self::contracted_hessian_given) at a knot: at a point
    /// whose [`eval_recorded`](Self::eval_recorded) wrote `record` (the arm then skips its ABA
    /// pass for `a`) and where [`jacobians_at_knot`](Self::jacobians_at_knot) filled `cache`
    /// (RK4 then reuses its stage Jacobians); either may be empty. Same result (a
    /// [`Discretized`](crate::Discretized) model ignores a record or cache of the wrong
    /// length).
    #[allow(clippy::too_many_arguments)]
    pub fn contracted_hessian_at_knot(
        &mut self,
        model: &D,
        x: &[f64],
        u: &[f64],
        fx: MatRef<'_, f64>,
        fu: MatRef<'_, f64>,
        record: &[f64],
        cache: &[f64],
        lambda: &[f64],
        hxx: MatMut<'_, f64>,
        hux: MatMut<'_, f64>,
        huu: MatMut<'_, f64>,
    ) {
        let first = Some((fx, fu));
        self.check_hessian_args(
            "DynamicsDerivatives::contracted_hessian_at_knot",
            model,
            x,
            u,
            first,
            lambda,
            (hxx.as_ref(), hux.as_ref(), huu.as_ref()),
        );
        self.contracted_hessian_with(model, x, u, first, record, cache, lambda, hxx, hux, huu);
    }

    #[allow(clippy::too_many_arguments)]
    fn contracted_hessian_with(
        &mut self,
        model: &D,
        x: &[f64],
        u: &[f64],
        first: Option<(MatRef<'_, f64>, MatRef<'_, f64>)>,
        record: &[f64],
        cache: &[f64],
        lambda: &[f64],
        mut hxx: MatMut<'_, f64>,
        mut hux: MatMut<'_, f64>,
        mut huu: MatMut<'_, f64>,
    ) {
        let ws = AdWorkspace {
            real: &mut self.d0,
            dual: &mut self.d1,
            hyper: &mut self.d2,
            dense: &mut self.d3,
        };
        if !model.contracted_hessian_structured(
            ws,
            x,
            u,
            lambda,
            first,
            record,
            cache,
            hxx.as_mut(),
            hux.as_mut(),
            huu.as_mut(),
        ) {
            self.contracted_hessian_reference(model, x, u, lambda, hxx, hux, huu);
        }
    }

    /// The generic reference for [`contracted_hessian`](Self::contracted_hessian):
    /// `(nx + nu)(nx + nu + 1)/2` [`HyperDual64`] passes through [`Dynamics::step`], the pass
    /// seeded along `(z_a, z_b)` giving `∂²(λᵀf)/∂z_a∂z_b = Σᵢ λᵢ ∂²f_i/∂z_a∂z_b`.
    #[allow(clippy::too_many_arguments)]
    pub fn contracted_hessian_reference(
        &mut self,
        model: &D,
        x: &[f64],
        u: &[f64],
        lambda: &[f64],
        mut hxx: MatMut<'_, f64>,
        mut hux: MatMut<'_, f64>,
        mut huu: MatMut<'_, f64>,
    ) {
        self.check_hessian_args(
            "DynamicsDerivatives::contracted_hessian_reference",
            model,
            x,
            u,
            None,
            lambda,
            (hxx.as_ref(), hux.as_ref(), huu.as_ref()),
        );
        let (nx, nu) = (self.nx, self.nu);
        let nz = nx + nu;
        for a in 0..nz {
            for b in a..nz {
                self.second_pass(model, x, u, a, b);
                let s: f64 = self
                    .o2
                    .iter()
                    .zip(lambda)
                    .map(|(o, l)| o.eps1eps2 * l)
                    .sum();
                // z = (x, u): a ≤ b, so (a, b) is in xx, (b ≥ nx, a < nx) is ux, or uu.
                if b < nx {
                    hxx[(a, b)] = s;
                    hxx[(b, a)] = s;
                } else if a < nx {
                    hux[(b - nx, a)] = s;
                } else {
                    huu[(a - nx, b - nx)] = s;
                    huu[(b - nx, a - nx)] = s;
                }
            }
        }
        let _ = nu;
    }

    /// The explicit second-order tensors `f_xx`, `f_ux`, `f_uu` (see [`SecondOrderTensors`]).
    pub fn tensors(&mut self, model: &D, x: &[f64], u: &[f64], t: &mut SecondOrderTensors) {
        let op = "DynamicsDerivatives::tensors";
        self.check_point(op, model, x, u);
        let (nx, nu) = (self.nx, self.nu);
        for (name, tensor, want) in [
            ("f_xx", &t.fxx, (nx, nx, nx)),
            ("f_ux", &t.fux, (nx, nu, nx)),
            ("f_uu", &t.fuu, (nx, nu, nu)),
        ] {
            let got = tensor.shape();
            assert!(
                got == want,
                "{op}: {name} has shape {got:?}, expected {want:?}"
            );
        }
        let nx = self.nx;
        let nz = nx + self.nu;
        for a in 0..nz {
            for b in a..nz {
                self.second_pass(model, x, u, a, b);
                for i in 0..nx {
                    let s = self.o2[i].eps1eps2;
                    if b < nx {
                        t.fxx.set(i, a, b, s);
                        t.fxx.set(i, b, a, s);
                    } else if a < nx {
                        t.fux.set(i, b - nx, a, s);
                    } else {
                        t.fuu.set(i, a - nx, b - nx, s);
                        t.fuu.set(i, b - nx, a - nx, s);
                    }
                }
            }
        }
    }
}

/// Which cost Hessian to form.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CostHessian {
    /// Gauss–Newton: `J_rᵀ W J_r + ∇²s` (iLQR).
    GaussNewton,
    /// Exact: `∇²ℓ = J_rᵀ W J_r + Σ wᵢ rᵢ ∇²rᵢ + ∇²s` (DDP's second-order phase).
    Exact,
}

/// The quadratic model of a cost at one point: `l, l_x, l_u, l_xx, l_ux, l_uu`.
#[derive(Debug, Clone)]
pub struct CostExpansion {
    /// Value `ℓ`.
    pub l: f64,
    /// Gradient `ℓ_x` (nx).
    pub lx: Vec<f64>,
    /// Gradient `ℓ_u` (nu).
    pub lu: Vec<f64>,
    /// Hessian block `ℓ_xx` (nx × nx).
    pub lxx: Mat<f64>,
    /// Hessian block `ℓ_ux` (nu × nx).
    pub lux: Mat<f64>,
    /// Hessian block `ℓ_uu` (nu × nu).
    pub luu: Mat<f64>,
}

impl CostExpansion {
    /// Zeroed storage for the given dimensions.
    pub fn zeros(nx: usize, nu: usize) -> Self {
        Self {
            l: 0.0,
            lx: vec![0.0; nx],
            lu: vec![0.0; nu],
            lxx: Mat::zeros(nx, nx),
            lux: Mat::zeros(nu, nx),
            luu: Mat::zeros(nu, nu),
        }
    }
}

/// Derivative workspace for a [`Cost`].
pub struct CostDerivatives<C: Cost> {
    nx: usize,
    nu: usize,
    d0: C::Data<f64>,
    d1: C::Data<Dual64>,
    d2: C::Data<HyperDual64>,
    d3: C::Data<DenseDualWs>,
    r0: Vec<f64>,
    r1: Vec<Dual64>,
    r2: Vec<HyperDual64>,
    x1: Vec<Dual64>,
    u1: Vec<Dual64>,
    x2: Vec<HyperDual64>,
    u2: Vec<HyperDual64>,
    /// Residual Jacobian `J_r` (nr × nz), column-major.
    jac: Mat<f64>,
    /// Hessian over z (nz × nz).
    hess: Mat<f64>,
    /// Residual curvature `Σ cᵢ∇²rᵢ` over z (nz × nz), structured path.
    curv: Mat<f64>,
    /// `cᵢ = wᵢ rᵢ`.
    c: Vec<f64>,
}

impl<C: Cost> CostDerivatives<C> {
    /// The heap bytes [`new`](Self::new) allocates for `cost`: its four workspaces
    /// ([`Cost::data_bytes`] on `f64`, `Dual64`, `HyperDual64` and [`DenseDualWs`]), the
    /// residual and seed vectors and the `n_r × n_z` Jacobian and two `n_z × n_z` Hessians
    /// (`n_z = n_x + n_u`). A solver keeps one per derivative worker for the running cost and
    /// one for the terminal cost.
    pub fn workspace_bytes(cost: &C) -> u64 {
        let (nx, nu, nr) = (cost.nx(), cost.nu(), cost.n_residuals());
        // Saturating throughout (a user's cost may report any size; the check refuses it).
        let nz = nx.saturating_add(nu);
        let (d1, d2) = (
            std::mem::size_of::<Dual64>() as u64,
            std::mem::size_of::<HyperDual64>() as u64,
        );
        let vectors = (nr as u64)
            .saturating_mul(8 + d1 + d2 + 8)
            .saturating_add((nz as u64).saturating_mul(d1 + d2));
        let mats = ddpkit_linalg::mat_bytes(nr, nz)
            .saturating_add(ddpkit_linalg::mat_bytes(nz, nz).saturating_mul(2));
        [
            cost.data_bytes::<f64>(),
            cost.data_bytes::<Dual64>(),
            cost.data_bytes::<HyperDual64>(),
            cost.data_bytes::<DenseDualWs>(),
            vectors,
            mats,
        ]
        .into_iter()
        .fold(0, u64::saturating_add)
    }

    /// Allocate the workspace for `cost`. For a terminal cost `nu` is `cost.nu()` (0).
    pub fn new(cost: &C) -> Self {
        let (nx, nu, nr) = (cost.nx(), cost.nu(), cost.n_residuals());
        let nz = nx + nu;
        Self {
            nx,
            nu,
            d0: cost.create_data(),
            d1: cost.create_data(),
            d2: cost.create_data(),
            d3: cost.create_data(),
            r0: vec![0.0; nr],
            r1: vec![Dual64::from(0.0); nr],
            r2: vec![HyperDual64::from(0.0); nr],
            x1: vec![Dual64::from(0.0); nx],
            u1: vec![Dual64::from(0.0); nu],
            x2: vec![HyperDual64::from(0.0); nx],
            u2: vec![HyperDual64::from(0.0); nu],
            jac: Mat::zeros(nr, nz),
            hess: Mat::zeros(nz, nz),
            curv: Mat::zeros(nz, nz),
            c: vec![0.0; nr],
        }
    }

    /// The value `ℓ(x, u)` at knot `k` in `f64`.
    pub fn value(&mut self, cost: &C, k: usize, x: &[f64], u: &[f64]) -> f64 {
        self.check_point("CostDerivatives::value", cost, x, u);
        cost_value(cost, &mut self.d0, k, x, u, &mut self.r0)
    }

    /// The engine belongs to a cost of `cost`'s sizes, and `x`, `u` have them.
    #[track_caller]
    fn check_point(&self, op: &str, cost: &C, x: &[f64], u: &[f64]) {
        check_point(op, "cost", (cost.nx(), cost.nu()), (self.nx, self.nu), x, u);
    }

    /// The sizes of an expansion's blocks: `nx`, `nu` vectors, `nx × nx`, `nu × nx`, `nu × nu`.
    #[track_caller]
    fn check_expansion(&self, op: &str, out: &CostExpansion) {
        let (nx, nu) = (self.nx, self.nu);
        check_lengths(op, &[("l_x", out.lx.len(), nx), ("l_u", out.lu.len(), nu)]);
        let shape = |m: &Mat<f64>| (m.nrows(), m.ncols());
        check_shape(op, "l_xx", shape(&out.lxx), nx, nx);
        check_shape(op, "l_ux", shape(&out.lux), nu, nx);
        check_shape(op, "l_uu", shape(&out.luu), nu, nu);
    }

    /// The quadratic model of `ℓ` at `(x, u)`, knot `k`, with the requested Hessian.
    ///
    /// A cost with the closed form [`Cost::gauss_newton_expansion`] writes the Gauss–Newton
    /// model itself (the exact Hessian adds [`Cost::residual_curvature`]). Otherwise, when the
    /// cost provides [`Cost::residual_jacobian`] (`J_r`), the gradient is
    /// `ℓ_z = J_rᵀ W r + ∇s` and the Gauss–Newton Hessian `J_rᵀ W J_r + ∇²s` with no dual pass
    /// through the residuals (`∇s`, `∇²s` by AD of the scalar part only); the exact Hessian adds
    /// [`Cost::residual_curvature`] `Σᵢ wᵢ rᵢ ∇²rᵢ` when provided (else it falls back to
    /// hyper-dual AD of the whole cost). Without the hooks this is
    /// [`expand_reference`](Self::expand_reference).
    pub fn expand(
        &mut self,
        cost: &C,
        k: usize,
        x: &[f64],
        u: &[f64],
        hessian: CostHessian,
        out: &mut CostExpansion,
    ) {
        let op = "CostDerivatives::expand";
        self.check_point(op, cost, x, u);
        self.check_expansion(op, out);
        let (nx, nu) = (self.nx, self.nu);
        let nz = nx + nu;
        let nr = self.r0.len();
        let w = cost.weights();
        let ws = AdWorkspace {
            real: &mut self.d0,
            dual: &mut self.d1,
            hyper: &mut self.d2,
            dense: &mut self.d3,
        };
        if cost.gauss_newton_expansion(ws, k, x, u, &mut self.r0, out) {
            if hessian == CostHessian::Exact {
                for i in 0..nr {
                    self.c[i] = w[i] * self.r0[i];
                }
                if !self.residual_curvature(cost, k, x, u) {
                    // A closed-form Gauss–Newton model without its curvature: exact by AD.
                    self.expand_reference(cost, k, x, u, hessian, out);
                    return;
                }
                let c = self.curv.as_ref();
                out.lxx += c.submatrix(0, 0, nx, nx);
                out.lux += c.submatrix(nx, 0, nu, nx);
                out.luu += c.submatrix(nx, nx, nu, nu);
            }
            return;
        }
        let ws = AdWorkspace {
            real: &mut self.d0,
            dual: &mut self.d1,
            hyper: &mut self.d2,
            dense: &mut self.d3,
        };
        if !cost.residual_jacobian(ws, k, x, u, self.jac.as_mut()) {
            self.expand_reference(cost, k, x, u, hessian, out);
            return;
        }
        out.l = self.value(cost, k, x, u);
        for i in 0..nr {
            self.c[i] = w[i] * self.r0[i];
        }
        // Gradient J_rᵀ (w ⊙ r) (+ ∇s below).
        for j in 0..nz {
            let mut g = 0.0;
            for i in 0..nr {
                g += self.c[i] * self.jac[(i, j)];
            }
            if j < nx {
                out.lx[j] = g;
            } else {
                out.lu[j - nx] = g;
            }
        }
        if cost.has_scalar() {
            load_duals(&mut self.x1, &mut self.u1, x, u);
            for j in 0..nz {
                seed_direction(&mut self.x1, &mut self.u1, j, 1.0);
                let g = cost.scalar(&mut self.d1, k, &self.x1, &self.u1).eps;
                seed_direction(&mut self.x1, &mut self.u1, j, 0.0);
                if j < nx {
                    out.lx[j] += g;
                } else {
                    out.lu[j - nx] += g;
                }
            }
        }
        // Gauss–Newton part J_rᵀ W J_r, skipping zero weights and zero Jacobian entries.
        self.hess.fill(0.0);
        for i in 0..nr {
            if w[i] == 0.0 {
                continue;
            }
            for b in 0..nz {
                let jb = self.jac[(i, b)];
                if jb == 0.0 {
                    continue;
                }
                let wb = w[i] * jb;
                for a in 0..nz {
                    self.hess[(a, b)] += wb * self.jac[(i, a)];
                }
            }
        }
        if hessian == CostHessian::Exact {
            if self.residual_curvature(cost, k, x, u) {
                ddpkit_linalg::add_to(self.hess.as_mut(), self.curv.as_ref());
            } else {
                // No structured curvature: the exact Hessian of the whole cost by AD.
                for a in 0..nz {
                    for b in a..nz {
                        self.seed2(x, u, a, b);
                        let s = cost_value(cost, &mut self.d2, k, &self.x2, &self.u2, &mut self.r2)
                            .eps1eps2;
                        self.hess[(a, b)] = s;
                        self.hess[(b, a)] = s;
                    }
                }
                self.copy_hessian(out);
                return;
            }
        }
        if cost.has_scalar() {
            self.add_scalar_hessian(cost, k, x, u);
        }
        self.copy_hessian(out);
    }

    /// `Σᵢ cᵢ∇²rᵢ` with `c = self.c` into `self.curv` by the cost's
    /// [`Cost::residual_curvature`] hook; `false` when the cost has none.
    fn residual_curvature(&mut self, cost: &C, k: usize, x: &[f64], u: &[f64]) -> bool {
        let ws = AdWorkspace {
            real: &mut self.d0,
            dual: &mut self.d1,
            hyper: &mut self.d2,
            dense: &mut self.d3,
        };
        self.curv.fill(0.0);
        cost.residual_curvature(ws, k, x, u, &self.c, self.curv.as_mut())
    }

    fn add_scalar_hessian(&mut self, cost: &C, k: usize, x: &[f64], u: &[f64]) {
        let nz = self.nx + self.nu;
        for a in 0..nz {
            for b in a..nz {
                self.seed2(x, u, a, b);
                let s = cost.scalar(&mut self.d2, k, &self.x2, &self.u2).eps1eps2;
                self.hess[(a, b)] += s;
                if a != b {
                    self.hess[(b, a)] += s;
                }
            }
        }
    }

    fn copy_hessian(&self, out: &mut CostExpansion) {
        let (nx, nu) = (self.nx, self.nu);
        for b in 0..nx {
            for a in 0..nx {
                out.lxx[(a, b)] = self.hess[(a, b)];
            }
            for a in 0..nu {
                out.lux[(a, b)] = self.hess[(nx + a, b)];
            }
        }
        for b in 0..nu {
            for a in 0..nu {
                out.luu[(a, b)] = self.hess[(nx + a, nx + b)];
            }
        }
    }

    /// The generic reference for [`expand`](Self::expand): `J_r` and `∇s` by `nx + nu`
    /// [`Dual64`] passes through [`Cost::residuals`] / [`Cost::scalar`]; Gauss–Newton Hessian
    /// `J_rᵀ W J_r + ∇²s` (`∇²s` by hyper-dual passes), exact Hessian `∇²ℓ` by one
    /// [`HyperDual64`] pass of the whole cost per pair of directions.
    pub fn expand_reference(
        &mut self,
        cost: &C,
        k: usize,
        x: &[f64],
        u: &[f64],
        hessian: CostHessian,
        out: &mut CostExpansion,
    ) {
        let op = "CostDerivatives::expand_reference";
        self.check_point(op, cost, x, u);
        self.check_expansion(op, out);
        let (nx, nu) = (self.nx, self.nu);
        let nz = nx + nu;
        let nr = self.r0.len();
        let w = cost.weights();
        out.l = self.value(cost, k, x, u);
        // First order: residual Jacobian and gradient of the scalar part.
        load_duals(&mut self.x1, &mut self.u1, x, u);
        for j in 0..nz {
            seed_direction(&mut self.x1, &mut self.u1, j, 1.0);
            cost.residuals(&mut self.d1, k, &self.x1, &self.u1, &mut self.r1);
            let mut g = 0.0;
            for i in 0..nr {
                self.jac[(i, j)] = self.r1[i].eps;
                g += w[i] * self.r1[i].re * self.r1[i].eps;
            }
            if cost.has_scalar() {
                g += cost.scalar(&mut self.d1, k, &self.x1, &self.u1).eps;
            }
            seed_direction(&mut self.x1, &mut self.u1, j, 0.0);
            if j < nx {
                out.lx[j] = g;
            } else {
                out.lu[j - nx] = g;
            }
        }
        // Second order.
        match hessian {
            CostHessian::GaussNewton => {
                // J_rᵀ W J_r, then ∇²s by hyper-dual passes when there is a scalar part.
                for a in 0..nz {
                    for b in a..nz {
                        let mut s = 0.0;
                        for i in 0..nr {
                            s += w[i] * self.jac[(i, a)] * self.jac[(i, b)];
                        }
                        self.hess[(a, b)] = s;
                        self.hess[(b, a)] = s;
                    }
                }
                if cost.has_scalar() {
                    for a in 0..nz {
                        for b in a..nz {
                            self.seed2(x, u, a, b);
                            let s = cost.scalar(&mut self.d2, k, &self.x2, &self.u2).eps1eps2;
                            self.hess[(a, b)] += s;
                            if a != b {
                                self.hess[(b, a)] += s;
                            }
                        }
                    }
                }
            }
            CostHessian::Exact => {
                for a in 0..nz {
                    for b in a..nz {
                        self.seed2(x, u, a, b);
                        let s = cost_value(cost, &mut self.d2, k, &self.x2, &self.u2, &mut self.r2)
                            .eps1eps2;
                        self.hess[(a, b)] = s;
                        self.hess[(b, a)] = s;
                    }
                }
            }
        }
        for b in 0..nx {
            for a in 0..nx {
                out.lxx[(a, b)] = self.hess[(a, b)];
            }
            for a in 0..nu {
                out.lux[(a, b)] = self.hess[(nx + a, b)];
            }
        }
        for b in 0..nu {
            for a in 0..nu {
                out.luu[(a, b)] = self.hess[(nx + a, nx + b)];
            }
        }
    }

    fn seed2(&mut self, x: &[f64], u: &[f64], a: usize, b: usize) {
        load_hyper_duals(&mut self.x2, &mut self.u2, x, u, a, b);
    }
}

/// Load `z = (x, u)` into `Dual64` buffers with zero derivative parts.
fn load_duals(xd: &mut [Dual64], ud: &mut [Dual64], x: &[f64], u: &[f64]) {
    for (d, &v) in xd.iter_mut().zip(x) {
        *d = Dual64::new(v, 0.0);
    }
    for (d, &v) in ud.iter_mut().zip(u) {
        *d = Dual64::new(v, 0.0);
    }
}

/// Set the derivative part of direction `j` of `z = (x, u)` to `s` (1 to seed, 0 to clear).
#[inline]
fn seed_direction(xd: &mut [Dual64], ud: &mut [Dual64], j: usize, s: f64) {
    match xd.get_mut(j) {
        Some(d) => d.eps = s,
        None => ud[j - xd.len()].eps = s,
    }
}

/// Load `z = (x, u)` into `HyperDual64` buffers seeded with ε₁ along `z_a` and ε₂ along `z_b`.
fn load_hyper_duals(
    xd: &mut [HyperDual64],
    ud: &mut [HyperDual64],
    x: &[f64],
    u: &[f64],
    a: usize,
    b: usize,
) {
    let nx = xd.len();
    for (i, (d, &v)) in xd.iter_mut().zip(x).enumerate() {
        *d = HyperDual64::new(v, f64::from(i == a), f64::from(i == b), 0.0);
    }
    for (i, (d, &v)) in ud.iter_mut().zip(u).enumerate() {
        *d = HyperDual64::new(v, f64::from(i + nx == a), f64::from(i + nx == b), 0.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `Σᵢ λᵢ T[i]` reads every slice: with λ = (1, 0), a NaN in slice 1 makes the result NaN
    /// (it was skipped before session 23), and finite slices give the plain sum.
    #[test]
    fn contraction_reads_every_slice() {
        let mut t = Tensor3::zeros(2, 2, 2);
        for (a, b, v) in [(0, 0, 1.0), (1, 0, 2.0), (0, 1, 3.0), (1, 1, 4.0)] {
            t.set(0, a, b, v);
            t.set(1, a, b, 10.0 * v);
        }
        let mut out = Mat::<f64>::zeros(2, 2);
        t.contract(&[0.5, -2.0], out.as_mut(), false);
        assert_eq!(
            [out[(0, 0)], out[(1, 0)], out[(0, 1)], out[(1, 1)]],
            [-19.5, -39.0, -58.5, -78.0]
        );
        t.contract(&[1.0, 0.0], out.as_mut(), false);
        assert_eq!(out[(1, 1)], 4.0);
        t.set(1, 1, 0, f64::NAN);
        t.contract(&[1.0, 0.0], out.as_mut(), false);
        assert!(out[(1, 0)].is_nan() && out[(0, 0)] == 1.0, "{out:?}");
    }
}
