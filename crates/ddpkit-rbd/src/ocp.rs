//! The arm as an optimal-control model: forward dynamics as a [`SecondOrderSystem`] and the
//! manipulator costs, so that `f_x`, `f_u`, the second-order terms and every cost derivative of
//! a discretized arm come from automatic differentiation of the generic kernels: forward mode
//! (`Dual64`, dense duals), and the adjoint sweep of RNEA written by hand once, generically over
//! the scalar ([`crate::rnea_vjp`]), and run on dual numbers for second order. Two pieces are
//! hand-written derivatives, each tested against AD: that adjoint sweep, and the tangent of
//! CRBA (`crba_derivative`) that gives the `H_vv` block of the second-order term. The reach
//! cost's Gauss–Newton model, its frame Jacobian and the
//! Jacobian's curvature are in closed form (tested against AD).

use crate::algorithms::{
    cholesky_in_place, cholesky_solve_rows, crba_derivative_core, rnea_core_g,
};
use crate::data::{AdjointLanes, ADJOINT_WIDTH};
use crate::{
    aba, crba, frame_kinematics, frame_placement, frame_position_hessian, frame_position_jacobian,
    Data, FrameId, Model, RbdError,
};
use ddpkit_ad::num_dual::Dual64;
use ddpkit_ad::{
    Cost, CostWorkspace, DenseDualWs, Scalar, SecondOrderSystem, SystemWorkspace, DENSE_WIDTH,
};
use ddpkit_linalg::{MatMut, MatRef};
use nalgebra::DMatrix;

/// Forward dynamics `q̈ = ABA(q, v, τ)` of a [`Model`], with the controls the joint torques.
#[derive(Debug, Clone)]
pub struct ArmDynamics {
    model: Model,
}

impl ArmDynamics {
    /// Wrap a model (fully actuated: one torque per joint).
    pub fn new(model: Model) -> Self {
        Self { model }
    }
    /// The model.
    pub fn model(&self) -> &Model {
        &self.model
    }
}

impl SecondOrderSystem for ArmDynamics {
    type Data<T: Scalar> = Data<T>;
    fn nq(&self) -> usize {
        self.model.nq()
    }
    fn nu(&self) -> usize {
        self.model.nv()
    }
    fn create_data<T: Scalar>(&self) -> Data<T> {
        self.model.create_data()
    }
    /// [`Model::data_bytes`]: `O(n_v²)`.
    fn data_bytes<T: Scalar>(&self) -> u64 {
        self.model.data_bytes::<T>()
    }
    /// [`Data::belongs_to`] this arm's model (the test behind `RbdError::ForeignData`).
    fn owns_data<T: Scalar>(&self, data: &Data<T>) -> bool {
        data.belongs_to(&self.model)
    }
    /// `a = M(q)⁻¹(τ − h(q, v))`: affine in `τ`.
    fn control_affine(&self) -> bool {
        true
    }
    fn acceleration<T: Scalar>(
        &self,
        data: &mut Data<T>,
        q: &[T],
        v: &[T],
        u: &[T],
        acc: &mut [T],
    ) {
        match aba(&self.model, data, q, v, u) {
            Ok(a) => acc.copy_from_slice(a),
            // Slices of the wrong length (which the solver never passes), or a mass matrix
            // that is not positive definite at this state (a NaN state, say): a NaN makes
            // the solver report a numerical failure instead of panicking.
            Err(_) => acc.iter_mut().for_each(|a| *a = T::from(f64::NAN)),
        }
    }

    /// `∂a/∂(q, v, τ)` by the RNEA route instead of dual passes through ABA: with
    /// `a = ABA(q, v, τ)` and the identity `RNEA(q, v, a(q, v, τ)) = τ`,
    ///
    /// `∂a/∂q = −M⁻¹ ∂RNEA/∂q`, `∂a/∂v = −M⁻¹ ∂RNEA/∂v` (at `(q, v, a)`), `∂a/∂τ = M⁻¹`,
    ///
    /// with `∂RNEA/∂(q, v)` and `M = ∂RNEA/∂a` by reverse mode: one `f64` RNEA pass at
    /// `(q, v, a)`, then the adjoint sweep of [`crate::rnea_vjp`] with 8 weight vectors
    /// `ν = eₖ` carried at once as the lanes of a dense dual (all rows for `nq ≤ 8`, chunks of
    /// 8 rows beyond), `M` factored once (Cholesky) for the solves. The reference with one
    /// [`Dual64`] pass per direction (and `M` by CRBA) is
    /// [`ArmDynamics::acceleration_jacobian_reference`].
    ///
    /// With `acc` given the ABA pass for `a` is skipped (the rollout that produced the knot
    /// computed `a` by the same ABA, so the result is identical).
    fn acceleration_jacobian(
        &self,
        ws: SystemWorkspace<'_, Self>,
        q: &[f64],
        v: &[f64],
        u: &[f64],
        acc: Option<&[f64]>,
        jac: MatMut<'_, f64>,
    ) -> bool {
        self.reverse_jacobian(ws.real, q, v, u, acc, jac);
        true
    }

    /// `∂²(μᵀa)/∂z²`, `z = (q, v, τ)`, by the RNEA route: with `y = (q, v, a)`, `ν = M⁻¹μ` and
    /// `φ(y) = νᵀ·RNEA(y)`, differentiating `νᵀRNEA(y(z)) = νᵀτ` twice gives
    ///
    /// `μᵀ ∂²a/∂z² = −(∂y/∂z)ᵀ ∇²_y φ (∂y/∂z)`, `∂y/∂z = [[I, 0, 0], [0, I, 0], [A_q, A_v, A_τ]]`.
    ///
    /// RNEA `= M(q)a + C(q, v)v + g(q) (+ D v)` is linear in `a` and quadratic in `v`, so
    /// `φ_aa = 0`, `φ_va = 0`, and with `H = ∇²φ` the blocks are
    /// `G_qq = H_qq + H_qa A_q + (H_qa A_q)ᵀ`, `G_qv = H_qv + H_qa A_v`, `G_qτ = H_qa A_τ`,
    /// `G_vv = H_vv`, `G_vτ = G_ττ = 0`, result `−G`. `H_qq`, `H_qv` and
    /// `H_qa = ∂(M(q)ν)/∂q` come from one forward-over-reverse pass: the adjoint sweep
    /// [`crate::rnea_vjp`] (`∇_y φ`) run on [`DenseDualWs`] inputs seeded along the `nq`
    /// directions of `q` (chunks of [`DENSE_WIDTH`] beyond that). `H_vv` needs no `v`
    /// directions: RNEA's velocity terms are the Euler–Lagrange ones,
    /// `C(q, v)v = Ṁv − ½∇_q(vᵀMv)`, so with `P = H_qaᵀ = [∂M/∂q₁ ν … ∂M/∂q_n ν]`,
    /// `H_vv = P + Pᵀ − Σₖ νₖ ∂M/∂qₖ`, the last term one tangent CRBA pass along `ν`
    /// ([`crate::crba_derivative`]).
    /// `a` itself is the recorded `acc` when given, else one ABA pass.
    fn acceleration_contracted_hessian(
        &self,
        ws: SystemWorkspace<'_, Self>,
        q: &[f64],
        v: &[f64],
        u: &[f64],
        mu: &[f64],
        acc_jac: Option<MatRef<'_, f64>>,
        acc: Option<&[f64]>,
        mut hess: MatMut<'_, f64>,
    ) -> bool {
        let d0 = ws.real;
        let n = self.model.nv();
        if [q.len(), v.len(), u.len(), mu.len()] != [n; 4] {
            // Only reachable with slices of the wrong length, which the solver never passes.
            hess.fill(f64::NAN);
            return true;
        }
        match acc_jac {
            // ∂a/∂z given: only a = ABA(q, v, τ) is needed (ν = M⁻¹μ = A_τ μ below), and not
            // even that when the step recorded it.
            Some(a) if a.nrows() == n && a.ncols() == 3 * n => {
                if load_acceleration(&self.model, d0, q, v, u, acc) {
                    let dst =
                        MatMut::from_column_major_slice_mut(d0.dd_jac.as_mut_slice(), n, 3 * n);
                    ddpkit_linalg::copy(dst, a);
                } else {
                    d0.dd_jac.fill(f64::NAN);
                }
            }
            _ => arm_acceleration_jacobian(&self.model, d0, RneaPasses::Reverse, q, v, u, acc),
        }
        arm_contracted_hessian(&self.model, d0, ws.dense, q, v, mu, hess);
        true
    }
}

impl ArmDynamics {
    /// `∂a/∂(q, v, τ)` by the reverse-mode RNEA route into `jac` (`acc`: `a`, when known).
    fn reverse_jacobian(
        &self,
        d0: &mut Data<f64>,
        q: &[f64],
        v: &[f64],
        u: &[f64],
        acc: Option<&[f64]>,
        mut jac: MatMut<'_, f64>,
    ) {
        arm_acceleration_jacobian(&self.model, d0, RneaPasses::Reverse, q, v, u, acc);
        copy_jacobian(d0, self.model.nv(), jac.as_mut());
    }

    /// The reference for [`SecondOrderSystem::acceleration_jacobian`]: the same RNEA route, with
    /// `∂RNEA/∂(q, v)` by `2·nq` [`Dual64`] RNEA passes, one direction each.
    pub fn acceleration_jacobian_reference(
        &self,
        ws: SystemWorkspace<'_, Self>,
        q: &[f64],
        v: &[f64],
        u: &[f64],
        jac: MatMut<'_, f64>,
    ) {
        arm_acceleration_jacobian(
            &self.model,
            ws.real,
            RneaPasses::Dual(ws.dual),
            q,
            v,
            u,
            None,
        );
        copy_jacobian(ws.real, self.model.nv(), jac);
    }
}

/// `jac[:, :3n] = d0.dd_jac` (column slices).
fn copy_jacobian(d0: &Data<f64>, n: usize, jac: MatMut<'_, f64>) {
    let src = MatRef::from_column_major_slice(d0.dd_jac.as_slice(), n, 3 * n);
    ddpkit_linalg::copy(jac.submatrix_mut(0, 0, n, 3 * n), src);
}

/// How [`arm_acceleration_jacobian`] differentiates RNEA along the `2·nq` directions of `(q, v)`.
enum RneaPasses<'a> {
    /// One [`Dual64`] pass per direction (the reference), `M` by CRBA.
    Dual(&'a mut Data<Dual64>),
    /// Reverse mode: one `f64` forward pass, then adjoint sweeps carrying [`ADJOINT_WIDTH`]
    /// weight vectors `ν = eₖ` at once, each giving rows `k` of `∂τ/∂q`, `∂τ/∂v` and
    /// `∂τ/∂a = M`.
    Reverse,
}

/// `d0.dd_acc = a(q, v, τ)`: the recorded `acc` when it has the right length, else one ABA
/// pass. `false` if ABA fails (sizes, or a mass matrix that is not positive definite:
/// an articulated inertia `Dᵢ ≤ 0` or NaN).
fn load_acceleration(
    model: &Model,
    d0: &mut Data<f64>,
    q: &[f64],
    v: &[f64],
    tau: &[f64],
    acc: Option<&[f64]>,
) -> bool {
    let n = model.nv();
    match acc {
        Some(a) if a.len() == n && [q.len(), v.len(), tau.len()] == [n; 3] => {
            d0.dd_acc.copy_from_slice(a);
            true
        }
        _ => match aba(model, d0, q, v, tau) {
            Ok(_) => {
                d0.dd_acc.copy_from_slice(d0.ddq.as_slice());
                true
            }
            Err(_) => false,
        },
    }
}

/// Fills `d0.dd_acc = ABA(q, v, τ)` (or `acc` when given and of length nv),
/// `d0.dd_chol = chol(M(q))`, `d0.dd_jac = ∂a/∂(q, v, τ)`.
fn arm_acceleration_jacobian(
    model: &Model,
    d0: &mut Data<f64>,
    passes: RneaPasses<'_>,
    q: &[f64],
    v: &[f64],
    tau: &[f64],
    acc: Option<&[f64]>,
) {
    let n = model.nv();
    if !load_acceleration(model, d0, q, v, tau, acc) {
        d0.dd_jac.fill(f64::NAN);
        return;
    }
    // Row-major right-hand sides `[−∂RNEA/∂(q, v) | I]` (row i at `rows[i·w..]`), solved
    // with M below; the result goes to dd_jac.
    let w = 3 * n;
    let mut rows = std::mem::take(&mut d0.dd_rows);
    match passes {
        RneaPasses::Dual(d1) => {
            let ok = crba(model, d0, q).map(|_| ()).and_then(|_| {
                d0.dd_chol.copy_from(&d0.mass_matrix);
                cholesky_in_place(&mut d0.dd_chol)
            });
            if ok.is_err() {
                d0.dd_jac.fill(f64::NAN);
                d0.dd_rows = rows;
                return;
            }
            let (mut qd, mut vd, mut ad) = (
                std::mem::take(&mut d1.ad_q),
                std::mem::take(&mut d1.ad_v),
                std::mem::take(&mut d1.ad_a),
            );
            for i in 0..n {
                qd[i] = Dual64::new(q[i], 0.0);
                vd[i] = Dual64::new(v[i], 0.0);
                ad[i] = Dual64::new(d0.dd_acc[i], 0.0);
            }
            for j in 0..2 * n {
                let slot = if j < n { &mut qd[j] } else { &mut vd[j - n] };
                slot.eps = 1.0;
                rnea_core_g(model, d1, &qd, Some(&vd), Some(&ad), true);
                let slot = if j < n { &mut qd[j] } else { &mut vd[j - n] };
                slot.eps = 0.0;
                for i in 0..n {
                    rows[i * w + j] = -d1.scratch[i].eps;
                }
            }
            d1.ad_q = qd;
            d1.ad_v = vd;
            d1.ad_a = ad;
        }
        RneaPasses::Reverse => {
            let acc = std::mem::take(&mut d0.dd_acc);
            rnea_core_g(model, d0, q, Some(v), Some(&acc), true);
            d0.dd_acc = acc;
            let mut adj = std::mem::take(&mut d0.adj_lanes);
            for start in (0..n).step_by(ADJOINT_WIDTH) {
                // Lane l carries the weight vector e_{start + l}.
                for (i, w) in adj.nu.iter_mut().enumerate() {
                    *w = AdjointLanes::unit(i.wrapping_sub(start));
                }
                simd::adjoint_sweep(model, d0, &mut adj, v);
                for k in start..n.min(start + ADJOINT_WIDTH) {
                    let l = k - start;
                    let (gq, gv) = rows[k * w..k * w + 2 * n].split_at_mut(n);
                    for (j, (a, b)) in gq.iter_mut().zip(gv.iter_mut()).enumerate() {
                        *a = -adj.gq[j].0[l];
                        *b = -adj.gv[j].0[l];
                    }
                    for (j, g) in adj.ga.iter().enumerate() {
                        d0.dd_chol[(k, j)] = g.0[l];
                    }
                }
            }
            d0.adj_lanes = adj;
            if cholesky_in_place(&mut d0.dd_chol).is_err() {
                d0.dd_jac.fill(f64::NAN);
                d0.dd_rows = rows;
                return;
            }
        }
    }
    // Solve M·X = [−∂RNEA/∂(q, v) | I] for all 3n columns at once.
    if n == 0 {
        d0.dd_rows = rows;
        return;
    }
    for (i, row) in rows.chunks_exact_mut(w).enumerate() {
        for (j, e) in row[2 * n..].iter_mut().enumerate() {
            *e = f64::from(i == j);
        }
    }
    cholesky_solve_rows(&d0.dd_chol, &mut rows, w);
    for (j, col) in d0.dd_jac.as_mut_slice().chunks_exact_mut(n).enumerate() {
        for (e, row) in col.iter_mut().zip(rows.chunks_exact(w)) {
            *e = row[j];
        }
    }
    d0.dd_rows = rows;
}

/// See [`ArmDynamics::acceleration_contracted_hessian`]; needs [`arm_acceleration_jacobian`]
/// at the same point first.
fn arm_contracted_hessian(
    model: &Model,
    d0: &mut Data<f64>,
    dd: &mut Data<DenseDualWs>,
    q: &[f64],
    v: &[f64],
    mu: &[f64],
    mut hess: MatMut<'_, f64>,
) {
    let n = model.nv();
    if n > 0 && d0.dd_jac[(0, 0)].is_nan() {
        hess.fill(f64::NAN);
        return;
    }
    // ν = M⁻¹ μ = A_τ μ (A_τ = ∂a/∂τ = M⁻¹, symmetric).
    let mut nu = std::mem::take(&mut d0.dd_nu);
    for (i, x) in nu.iter_mut().enumerate() {
        *x = (0..n).map(|j| d0.dd_jac[(i, 2 * n + j)] * mu[j]).sum();
    }
    let mut blocks = std::mem::replace(&mut d0.dd_h, std::array::from_fn(|_| DMatrix::zeros(0, 0)));
    let [hqq, hqv, hqa, hvv] = &mut blocks;
    // Forward-over-reverse: the adjoint sweep of RNEA (∇_y φ) on dense duals seeded along q
    // gives the rows of ∇²φ for the q directions, DENSE_WIDTH directions per pass.
    {
        let (mut qd, mut vd, mut ad) = (
            std::mem::take(&mut dd.ad_q),
            std::mem::take(&mut dd.ad_v),
            std::mem::take(&mut dd.ad_a),
        );
        for i in 0..n {
            vd[i] = DenseDualWs::constant(v[i]);
            ad[i] = DenseDualWs::constant(d0.dd_acc[i]);
        }
        for start in (0..n).step_by(DENSE_WIDTH) {
            for i in 0..n {
                qd[i] = DenseDualWs::variable(q[i], i.wrapping_sub(start));
            }
            simd::rnea_vjp_dense(model, dd, &qd, &vd, &ad, &nu);
            for j in start..n.min(start + DENSE_WIDTH) {
                let l = j - start;
                for k in 0..n {
                    // ∂/∂q_j of (∂φ/∂q_k, ∂φ/∂v_k, ∂φ/∂a_k).
                    hqq[(k, j)] = dd.rnea_grad_q[k].eps[l];
                    hqv[(j, k)] = dd.rnea_grad_v[k].eps[l];
                    hqa[(j, k)] = dd.rnea_grad_a[k].eps[l];
                }
            }
        }
        dd.ad_q = qd;
        dd.ad_v = vd;
        dd.ad_a = ad;
    }
    // H_vv without v directions: RNEA's velocity terms are the Euler–Lagrange ones,
    // C(q, v)v = Ṁv − ½∇_q(vᵀMv), so with N_k = ∂M/∂q_k and P = [N_1ν … N_nν] = H_qaᵀ,
    // H_vv = ∇²_v(νᵀC(q, v)v) = P + Pᵀ − Σ_k ν_k N_k; the last term is the derivative of M along
    // ν, one tangent CRBA pass in f64 (damping D v is linear in v and adds nothing). Symmetric
    // by construction (both triangles are written).
    crba_derivative_core(d0, q, &nu);
    for b in 0..n {
        for a in 0..n {
            hvv[(a, b)] = hqa[(b, a)] + hqa[(a, b)] - d0.mass_matrix_derivative[(a, b)];
        }
    }
    // Exact symmetry of H_qq (its two triangles agree to rounding).
    for i in 0..n {
        for j in (i + 1)..n {
            let s = 0.5 * (hqq[(i, j)] + hqq[(j, i)]);
            hqq[(i, j)] = s;
            hqq[(j, i)] = s;
        }
    }
    // Assemble −G over z = (q, v, τ), with HA = H_qa [A_q A_v A_τ] from one product
    // (n × n × 3n; faer's small kernels, vectorized, instead of a scalar triple loop).
    let ha = &mut d0.dd_ha;
    ddpkit_linalg::gemm(
        MatMut::from_column_major_slice_mut(ha.as_mut_slice(), n, 3 * n),
        ddpkit_linalg::Accum::Replace,
        MatRef::from_column_major_slice(hqa.as_slice(), n, n),
        MatRef::from_column_major_slice(d0.dd_jac.as_slice(), n, 3 * n),
        1.0,
    );
    for bj in 0..n {
        for ai in 0..n {
            let (sv, st) = (ha[(ai, n + bj)], ha[(ai, 2 * n + bj)]);
            let qv = -(hqv[(ai, bj)] + sv);
            hess[(ai, n + bj)] = qv;
            hess[(n + bj, ai)] = qv;
            hess[(ai, 2 * n + bj)] = -st;
            hess[(2 * n + bj, ai)] = -st;
            hess[(n + ai, n + bj)] = -hvv[(ai, bj)];
            hess[(n + ai, 2 * n + bj)] = 0.0;
            hess[(2 * n + bj, n + ai)] = 0.0;
            hess[(2 * n + ai, 2 * n + bj)] = 0.0;
        }
    }
    // The q–q block −(H_qq + P + Pᵀ), P = H_qa A_q = HA's first n columns.
    for j in 0..n {
        for i in j..n {
            let s = -(hqq[(i, j)] + ha[(i, j)] + ha[(j, i)]);
            hess[(i, j)] = s;
            hess[(j, i)] = s;
        }
    }
    d0.dd_h = blocks;
    d0.dd_nu = nu;
}

/// Weights of a [`ReachCost`]; a weight of 0 drops its term.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReachWeights {
    /// `w_goal`: end-effector position term `½ w ‖p(q) − p*‖²`.
    pub goal: f64,
    /// `w_x`: state regularization `½ w ‖x − x_ref‖²`.
    pub state: f64,
    /// `w_u`: control regularization `½ w ‖u − u_ref‖²`.
    pub control: f64,
}

/// Manipulator stage (or terminal) cost, scaled by `s` (e.g. `dt` for running costs):
///
/// `ℓ(x, u) = s · ( ½ w_goal ‖p_f(q) − p*‖² + ½ w_x ‖x − x_ref‖² + ½ w_u ‖u − u_ref‖²
///                  + ½ w_pos ‖q − clamp(q, q_min, q_max)‖² + ½ w_vel ‖v − clamp(v, −v_max, v_max)‖² )`,
///
/// in least-squares form with residuals `(p_f(q) − p*, x − x_ref, u − u_ref, x − clamp(x))`:
/// iLQR uses the Gauss–Newton Hessian `J_rᵀWJ_r`, DDP's second-order phase the exact one, which
/// adds `s·w_goal Σᵢ (p_f − p*)ᵢ ∇²p_{f,i}`. A terminal cost has no control (`u_ref` empty).
/// The joint-limit terms are off unless
/// [`with_position_limits`](ReachCost::with_position_limits) or
/// [`with_velocity_limits`](ReachCost::with_velocity_limits) turns them on.
#[derive(Debug, Clone)]
pub struct ReachCost {
    model: Model,
    frame: FrameId,
    target: [f64; 3],
    schedule: Vec<[f64; 3]>,
    x_ref: Vec<f64>,
    u_ref: Vec<f64>,
    weights: Vec<f64>,
    scale: f64,
    /// The unscaled position and velocity limit weights `(w_pos, w_vel)`.
    limit_weights: (f64, f64),
    /// `x_min`, `x_max` of the state-limit residuals (`±∞` where a term is off); empty while
    /// both terms are off.
    x_lower: Vec<f64>,
    x_upper: Vec<f64>,
}

impl ReachCost {
    /// A running cost, with the control term `½ w_u ‖u − u_ref‖²`, when `u_ref` is `Some`; a
    /// terminal cost (no control term) when it is `None`.
    ///
    /// Errors: unknown frame; non-finite target or reference; negative or non-finite weight
    /// or scale; `x_ref` not of length `2·nq`.
    pub fn new(
        model: &Model,
        frame: &str,
        target: [f64; 3],
        weights: ReachWeights,
        x_ref: Vec<f64>,
        u_ref: Option<Vec<f64>>,
        scale: f64,
    ) -> Result<Self, RbdError> {
        let frame_id = model.frame_id(frame)?;
        let nx = 2 * model.nq();
        if x_ref.len() != nx {
            return Err(RbdError::Dimension {
                what: "x_ref",
                expected: nx,
                got: x_ref.len(),
            });
        }
        let finite = |field: &'static str, v: &[f64]| match v.iter().position(|x| !x.is_finite()) {
            Some(i) => Err(RbdError::NonFinite {
                element: "cost",
                name: format!("{field}[{i}]"),
                field,
                value: v[i],
            }),
            None => Ok(()),
        };
        finite("target", &target)?;
        finite("x_ref", &x_ref)?;
        let u_ref = u_ref.unwrap_or_default();
        finite("u_ref", &u_ref)?;
        if !u_ref.is_empty() && u_ref.len() != model.nv() {
            return Err(RbdError::Dimension {
                what: "u_ref",
                expected: model.nv(),
                got: u_ref.len(),
            });
        }
        for (field, w) in [
            ("weight goal", weights.goal),
            ("weight state", weights.state),
            ("weight control", weights.control),
            ("scale", scale),
        ] {
            check_weight(field, w)?;
        }
        let mut w = vec![scale * weights.goal; 3];
        w.extend(std::iter::repeat_n(scale * weights.state, nx));
        w.extend(std::iter::repeat_n(scale * weights.control, u_ref.len()));
        Ok(Self {
            model: model.clone(),
            frame: frame_id,
            target,
            schedule: Vec::new(),
            x_ref,
            u_ref,
            weights: w,
            scale,
            limit_weights: (0.0, 0.0),
            x_lower: Vec::new(),
            x_upper: Vec::new(),
        })
    }

    /// Adds the joint-position limit term `s · ½ w_pos Σᵢ (qᵢ − clamp(qᵢ, q_min,i, q_max,i))²`
    /// with the model's limits ([`Model::lower_limits`], [`Model::upper_limits`]; a continuous
    /// joint's are ±∞, so its residual is always 0). With either limit term on, the cost has
    /// `2·nq` more residuals after the control ones, `x − clamp(x, x_min, x_max)`: each is
    /// `xᵢ − x_max,i` above the range, `xᵢ − x_min,i` below it and 0 inside (Crocoddyl's
    /// quadratic barrier on the state). The term is zero inside the limits, continuously
    /// differentiable, and its Hessian is `s·w_pos` on the joints outside them, for
    /// Gauss–Newton and exact alike. It is a penalty: a solution may leave the limits by
    /// roughly (the force pushing it out) / (s·w_pos).
    ///
    /// A weight of 0 turns the term off. Calling it again replaces the weight.
    /// Errors: a negative or non-finite weight; a joint whose range is empty or reversed
    /// (`lower ≥ upper`; a URDF `<limit>` without `lower` and `upper` gives `[0, 0]`).
    pub fn with_position_limits(mut self, weight: f64) -> Result<Self, RbdError> {
        check_weight("weight position_limits", weight)?;
        self.limit_weights.0 = weight;
        self.rebuild_limits()?;
        Ok(self)
    }

    /// Adds the joint-velocity limit term `s · ½ w_vel Σᵢ (vᵢ − clamp(vᵢ, −v_max,i, v_max,i))²`
    /// with the model's [`Model::velocity_limits`] (URDF `<limit velocity>`), in the same
    /// residuals as [`with_position_limits`](ReachCost::with_position_limits) (see there).
    ///
    /// A weight of 0 turns the term off. Calling it again replaces the weight.
    /// Errors: a negative or non-finite weight; a velocity limit that is not > 0 (URDF
    /// `velocity="0"`).
    pub fn with_velocity_limits(mut self, weight: f64) -> Result<Self, RbdError> {
        check_weight("weight velocity_limits", weight)?;
        self.limit_weights.1 = weight;
        self.rebuild_limits()?;
        Ok(self)
    }

    /// Whether the joint-position limit term is on.
    pub fn has_position_limits(&self) -> bool {
        self.limit_weights.0 > 0.0
    }

    /// Whether the joint-velocity limit term is on.
    pub fn has_velocity_limits(&self) -> bool {
        self.limit_weights.1 > 0.0
    }

    /// The limit rows' bounds and weights from `limit_weights` (none if both are 0).
    fn rebuild_limits(&mut self) -> Result<(), RbdError> {
        let nq = self.model.nq();
        let (wp, wv) = self.limit_weights;
        let (lower, upper) = state_limit_bounds(&self.model, wp > 0.0, wv > 0.0)?;
        let base = 3 + self.x_ref.len() + self.u_ref.len();
        self.weights.truncate(base);
        if wp == 0.0 && wv == 0.0 {
            self.x_lower.clear();
            self.x_upper.clear();
        } else {
            self.x_lower = lower;
            self.x_upper = upper;
            let s = self.scale;
            self.weights.extend(std::iter::repeat_n(s * wp, nq));
            self.weights.extend(std::iter::repeat_n(s * wv, nq));
        }
        Ok(())
    }

    /// The limit residual `xᵢ − clamp(xᵢ, x_min,i, x_max,i)` of state component `i` and its
    /// derivative in `xᵢ` (1 outside the limits, 0 inside and on them).
    fn limit_residual(&self, i: usize, x: f64) -> (f64, f64) {
        let (lo, hi) = (self.x_lower[i], self.x_upper[i]);
        if x < lo {
            (x - lo, 1.0)
        } else if x > hi {
            (x - hi, 1.0)
        } else {
            (0.0, 0.0)
        }
    }

    /// The frame whose position is tracked.
    pub fn frame(&self) -> FrameId {
        self.frame
    }

    /// The (constant) target position `p*`.
    pub fn target(&self) -> [f64; 3] {
        self.target
    }

    /// A moving target: `p*_k = targets[min(k, len − 1)]`, indexed by the knot index the solver
    /// passes (which a receding-horizon driver offsets to absolute time). Errors on an empty or
    /// non-finite schedule.
    pub fn with_target_schedule(mut self, targets: Vec<[f64; 3]>) -> Result<Self, RbdError> {
        if targets.is_empty() {
            return Err(RbdError::Dimension {
                what: "target schedule",
                expected: 1,
                got: 0,
            });
        }
        if let Some((k, t)) = targets
            .iter()
            .enumerate()
            .find(|(_, t)| t.iter().any(|v| !v.is_finite()))
        {
            return Err(RbdError::NonFinite {
                element: "cost",
                name: format!("target schedule[{k}]"),
                field: "target",
                value: t
                    .iter()
                    .copied()
                    .find(|v| !v.is_finite())
                    .unwrap_or(f64::NAN),
            });
        }
        self.schedule = targets;
        Ok(self)
    }

    /// The target at knot `k`.
    pub fn target_at(&self, k: usize) -> [f64; 3] {
        match self.schedule.len() {
            0 => self.target,
            n => self.schedule[k.min(n - 1)],
        }
    }
}

/// The bounds `(x_min, x_max)` on the state `x = (q, v)` of the limit penalties
/// ([`ReachCost::with_position_limits`], [`ReachCost::with_velocity_limits`]): the model's
/// `[lower, upper]` for `q` if `position`, `[−velocity, velocity]` for `v` if `velocity`, and
/// `±∞` for a part that is off.
///
/// Errors ([`RbdError::InvalidLimits`], naming the first such joint): a joint whose position
/// range is empty or reversed (`lower ≥ upper`; a URDF `<limit>` without `lower` and `upper`
/// gives `[0, 0]`), or whose velocity limit is not > 0, in a part that is on.
pub fn state_limit_bounds(
    model: &Model,
    position: bool,
    velocity: bool,
) -> Result<(Vec<f64>, Vec<f64>), RbdError> {
    let nq = model.nq();
    let names = model.joint_names();
    let mut lower = vec![f64::NEG_INFINITY; 2 * nq];
    let mut upper = vec![f64::INFINITY; 2 * nq];
    if position {
        for i in 0..nq {
            let (lo, hi) = (model.lower_limits()[i], model.upper_limits()[i]);
            if lo >= hi {
                return Err(RbdError::InvalidLimits {
                    joint: names[i].clone(),
                    which: "position",
                    lower: lo,
                    upper: hi,
                });
            }
            (lower[i], upper[i]) = (lo, hi);
        }
    }
    if velocity {
        for i in 0..nq {
            let vmax = model.velocity_limits()[i];
            if vmax <= 0.0 {
                return Err(RbdError::InvalidLimits {
                    joint: names[i].clone(),
                    which: "velocity",
                    // `0.0 - vmax`, not `-vmax`: a zero limit prints as [0, 0], not [-0, 0].
                    lower: 0.0 - vmax,
                    upper: vmax,
                });
            }
            (lower[nq + i], upper[nq + i]) = (-vmax, vmax);
        }
    }
    Ok((lower, upper))
}

/// A weight (or scale) must be finite and ≥ 0.
fn check_weight(name: &str, weight: f64) -> Result<(), RbdError> {
    if weight.is_finite() && weight >= 0.0 {
        Ok(())
    } else {
        Err(RbdError::InvalidParameter {
            name: name.to_string(),
            value: weight,
            expected: "a finite number ≥ 0",
        })
    }
}

impl Cost for ReachCost {
    type Data<T: Scalar> = Data<T>;
    fn nx(&self) -> usize {
        self.x_ref.len()
    }
    fn nu(&self) -> usize {
        self.u_ref.len()
    }
    fn create_data<T: Scalar>(&self) -> Data<T> {
        self.model.create_data()
    }
    /// [`Model::data_bytes`]: `O(n_v²)`.
    fn data_bytes<T: Scalar>(&self) -> u64 {
        self.model.data_bytes::<T>()
    }
    fn n_residuals(&self) -> usize {
        self.weights.len()
    }
    fn weights(&self) -> &[f64] {
        &self.weights
    }
    fn residuals<T: Scalar>(&self, data: &mut Data<T>, k: usize, x: &[T], u: &[T], r: &mut [T]) {
        let nq = self.model.nq();
        let target = self.target_at(k);
        let p = frame_kinematics(&self.model, data, &x[..nq], self.frame)
            .and_then(|_| frame_placement(&self.model, data, self.frame));
        match p {
            Ok((_, p)) => {
                for i in 0..3 {
                    r[i] = p[i] - target[i];
                }
            }
            // Only reachable with a wrong-length state, which the solver never passes.
            Err(_) => r[..3].iter_mut().for_each(|v| *v = T::from(f64::NAN)),
        }
        for (i, (xi, xr)) in x.iter().zip(&self.x_ref).enumerate() {
            r[3 + i] = *xi - *xr;
        }
        let off = 3 + x.len();
        for (i, (ui, ur)) in u.iter().zip(&self.u_ref).enumerate() {
            r[off + i] = *ui - *ur;
        }
        let off = off + self.u_ref.len();
        for (i, (lo, hi)) in self.x_lower.iter().zip(&self.x_upper).enumerate() {
            let xi = x[i];
            r[off + i] = if xi.re() < *lo {
                xi - *lo
            } else if xi.re() > *hi {
                xi - *hi
            } else {
                T::from(0.0)
            };
        }
    }

    /// `J_r` directly: rows `0..3` are the analytic frame position Jacobian `∂p_f/∂q`
    /// ([`frame_position_jacobian`], one `f64` forward-kinematics pass) in the `q` columns, the
    /// state and control residuals `x − x_ref`, `u − u_ref` contribute identity rows, and a
    /// limit residual a unit entry in its `xᵢ` column while that component is outside its
    /// limits.
    fn residual_jacobian(
        &self,
        ws: CostWorkspace<'_, Self>,
        _k: usize,
        x: &[f64],
        _u: &[f64],
        mut jac: MatMut<'_, f64>,
    ) -> bool {
        let nq = self.model.nq();
        let nx = self.x_ref.len();
        jac.fill(0.0);
        let d = ws.real;
        let mut pj = std::mem::replace(&mut d.pos_jac, DMatrix::zeros(0, 0));
        match frame_position_jacobian(&self.model, d, &x[..nq], self.frame, &mut pj) {
            Ok(()) => {
                for j in 0..nq {
                    for r in 0..3 {
                        jac[(r, j)] = pj[(r, j)];
                    }
                }
            }
            Err(_) => (0..nq).for_each(|j| (0..3).for_each(|r| jac[(r, j)] = f64::NAN)),
        }
        d.pos_jac = pj;
        for i in 0..nx + self.u_ref.len() {
            jac[(3 + i, i)] = 1.0;
        }
        let off = 3 + nx + self.u_ref.len();
        for i in 0..self.x_lower.len() {
            jac[(off + i, i)] = self.limit_residual(i, x[i]).1;
        }
        true
    }

    /// The Gauss–Newton model in closed form, from one `f64` pass of the frame position and its
    /// analytic Jacobian `J_p = ∂p_f/∂q`: with `r_p = p_f − p*` and the (scaled) weights,
    ///
    /// `ℓ = ½(w_p‖r_p‖² + Σ w_x,i (x − x_ref)ᵢ² + Σ w_u,i (u − u_ref)ᵢ²)`,
    /// `ℓ_q = w_p J_pᵀ r_p + w_x ⊙ (q − q_ref)`, `ℓ_v = w_x ⊙ (v − v_ref)`, `ℓ_u = w_u ⊙ (u − u_ref)`,
    /// `ℓ_qq = w_p J_pᵀ J_p + diag(w_x)`, `ℓ_vv = diag(w_x)`, `ℓ_uu = diag(w_u)`, `ℓ_ux = 0`;
    /// with the limit terms, `ℓ += ½ Σ w_lim,i r_lim,i²`, `ℓ_x += w_lim ⊙ r_lim` and
    /// `ℓ_xx += diag(w_lim ⊙ 1[x outside the limits])` (`r_lim = x − clamp(x, x_min, x_max)`).
    fn gauss_newton_expansion(
        &self,
        ws: CostWorkspace<'_, Self>,
        k: usize,
        x: &[f64],
        u: &[f64],
        r: &mut [f64],
        out: &mut ddpkit_ad::CostExpansion,
    ) -> bool {
        let nq = self.model.nq();
        let nx = self.x_ref.len();
        let nu = self.u_ref.len();
        let w = &self.weights;
        let d = ws.real;
        let target = self.target_at(k);
        let mut pj = std::mem::replace(&mut d.pos_jac, DMatrix::zeros(0, 0));
        let ok = frame_position_jacobian(&self.model, d, &x[..nq], self.frame, &mut pj).is_ok();
        let p = d.o_m_f[self.frame.0].translation;
        for i in 0..3 {
            r[i] = if ok { p[i] - target[i] } else { f64::NAN };
        }
        for i in 0..nx {
            r[3 + i] = x[i] - self.x_ref[i];
        }
        for i in 0..nu {
            r[3 + nx + i] = u[i] - self.u_ref[i];
        }
        let off = 3 + nx + nu;
        for i in 0..self.x_lower.len() {
            r[off + i] = self.limit_residual(i, x[i]).0;
        }
        out.l = 0.5 * (0..r.len()).map(|i| w[i] * r[i] * r[i]).sum::<f64>();
        for j in 0..nx {
            out.lx[j] = w[3 + j] * r[3 + j];
        }
        for j in 0..nu {
            out.lu[j] = w[3 + nx + j] * r[3 + nx + j];
        }
        out.lxx.fill(0.0);
        out.lux.fill(0.0);
        out.luu.fill(0.0);
        for j in 0..nq {
            out.lx[j] += (0..3).map(|i| w[i] * r[i] * pj[(i, j)]).sum::<f64>();
            for a in 0..nq {
                out.lxx[(a, j)] = (0..3).map(|i| w[i] * pj[(i, a)] * pj[(i, j)]).sum();
            }
        }
        for j in 0..nx {
            out.lxx[(j, j)] += w[3 + j];
        }
        for j in 0..nu {
            out.luu[(j, j)] = w[3 + nx + j];
        }
        for i in 0..self.x_lower.len() {
            let (ri, dri) = self.limit_residual(i, x[i]);
            out.lx[i] += w[off + i] * ri;
            out.lxx[(i, i)] += w[off + i] * dri;
        }
        d.pos_jac = pj;
        true
    }

    /// `Σᵢ cᵢ∇²rᵢ = ∇²_q (c₀..₂ · p_f(q))` in the `q` block (the other residuals are affine, the
    /// limit residuals piecewise affine),
    /// in closed form by [`frame_position_hessian`] (one `f64` forward-kinematics pass).
    fn residual_curvature(
        &self,
        ws: CostWorkspace<'_, Self>,
        _k: usize,
        x: &[f64],
        _u: &[f64],
        c: &[f64],
        mut hess: MatMut<'_, f64>,
    ) -> bool {
        let nq = self.model.nq();
        hess.fill(0.0);
        if c[..3].iter().all(|&ci| ci == 0.0) {
            return true;
        }
        let d = ws.real;
        let mut pj = std::mem::replace(&mut d.pos_jac, DMatrix::zeros(0, 0));
        let mut ph = std::mem::replace(&mut d.pos_hess, DMatrix::zeros(0, 0));
        let cp = [c[0], c[1], c[2]];
        let ok =
            frame_position_hessian(&self.model, d, &x[..nq], self.frame, &cp, &mut pj, &mut ph)
                .is_ok();
        for j in 0..nq {
            for i in 0..nq {
                hess[(i, j)] = ph[(i, j)];
            }
        }
        if !ok {
            hess.fill(f64::NAN);
        }
        d.pos_jac = pj;
        d.pos_hess = ph;
        true
    }
}

/// The dense-dual passes, compiled a second time with AVX2 enabled and chosen at run time when
/// the CPU has it (the generic kernels are inlined into these wrappers, so the 256-bit vector
/// instructions apply to the `[f64; N]` derivative loops of every dual operation). This
/// workspace's own x86-64 builds enable AVX2 and FMA for all code (`.cargo/config.toml`), which
/// also fuses the dual product's multiply-add and the spatial helpers' sums of products
/// (`ddpkit_ad::FUSED_MUL_ADD`); the wrappers keep the vector loops for builds without those
/// flags, such as a dependent crate's.
mod simd {
    use crate::algorithms::{rnea_adjoint_sweep, rnea_vjp_core};
    use crate::data::{Adjoint, AdjointLanes};
    use crate::{Data, Model};
    use ddpkit_ad::DenseDualWs;

    /// [`rnea_adjoint_sweep`] with `f64` forward values and [`AdjointLanes`] adjoints.
    pub(super) fn adjoint_sweep(
        model: &Model,
        primal: &Data<f64>,
        adj: &mut Adjoint<AdjointLanes>,
        v: &[f64],
    ) {
        #[cfg(target_arch = "x86_64")]
        if has_avx2() {
            // SAFETY: the CPU supports the features the function is compiled for.
            unsafe { adjoint_sweep_avx2(model, primal, adj, v) };
            return;
        }
        rnea_adjoint_sweep(model, primal, adj, v);
    }

    /// # Safety
    /// Only call when the CPU supports AVX2 (`has_avx2()`).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn adjoint_sweep_avx2(
        model: &Model,
        primal: &Data<f64>,
        adj: &mut Adjoint<AdjointLanes>,
        v: &[f64],
    ) {
        rnea_adjoint_sweep(model, primal, adj, v);
    }

    #[cfg(target_arch = "x86_64")]
    fn has_avx2() -> bool {
        std::is_x86_feature_detected!("avx2")
    }

    /// [`crate::rnea_vjp`] on dense duals (sizes checked by the caller,
    /// `ArmDynamics::acceleration_contracted_hessian`).
    pub(super) fn rnea_vjp_dense(
        model: &Model,
        dd: &mut Data<DenseDualWs>,
        q: &[DenseDualWs],
        v: &[DenseDualWs],
        a: &[DenseDualWs],
        nu: &[f64],
    ) {
        #[cfg(target_arch = "x86_64")]
        if has_avx2() {
            // SAFETY: the CPU supports the features the function is compiled for.
            unsafe { rnea_vjp_dense_avx2(model, dd, q, v, a, nu) };
            return;
        }
        rnea_vjp_core(model, dd, q, v, a, nu);
    }

    /// # Safety
    /// Only call when the CPU supports AVX2 (`has_avx2()`).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn rnea_vjp_dense_avx2(
        model: &Model,
        dd: &mut Data<DenseDualWs>,
        q: &[DenseDualWs],
        v: &[DenseDualWs],
        a: &[DenseDualWs],
        nu: &[f64],
    ) {
        rnea_vjp_core(model, dd, q, v, a, nu);
    }
}
