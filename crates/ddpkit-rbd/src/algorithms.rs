//! Kinematics and dynamics algorithms (allocation-free, generic over the scalar).
//!
//! Notation: `Sᵢ` is the motion subspace (6-vector) of joint `i` in body coordinates
//! (`[0; axis]` for revolute, `[axis; 0]` for prismatic joints), `ⁱXₚ` the motion
//! transform from parent `p` to body `i` coordinates (`act_inv_motion` of `pMi`), `Iᵢ`
//! the body spatial inertia, `×ₘ`/`×*` the motion/force cross products
//! (see [`crate::spatial`]). Gravity enters as the fictitious base acceleration
//! `a₀ = [−g; 0]`.

// The recursions index several per-body arrays in lock step; index loops read like the
// textbook tables.
#![allow(clippy::needless_range_loop)]

use nalgebra::{DMatrix, Matrix3, Matrix6, RealField, Vector3, Vector6};

use crate::data::{Adjoint, Data};
use crate::error::RbdError;
use crate::joint::{
    add6, compose_const, compose_joint, dot6, force_cross_ap, force_cross_pa, force_to_parent,
    inertia_mul_cf, joint_pair, joint_placement, motion_cross_ap, motion_to_child, scale6,
    subspace_cross_force, subspace_cross_motion, subspace_dot, subspace_times, world_axis,
    JointMotion,
};
use crate::model::{FrameId, Model};
use crate::spatial::{cross3, force_cross, inertia_mul, motion_cross, mv6};
use ddpkit_ad::Scalar;

#[inline]
fn check_len(what: &'static str, expected: usize, got: usize) -> Result<(), RbdError> {
    if expected == got {
        Ok(())
    } else {
        Err(RbdError::Dimension {
            what,
            expected,
            got,
        })
    }
}

#[inline]
fn check_data<T: RealField + Copy>(model: &Model, data: &Data<T>) -> Result<(), RbdError> {
    // A workspace made from this model or a clone of it has its sizes (a model's structure
    // never changes after loading); any other is foreign, whatever its sizes.
    if !data.belongs_to(model) {
        return Err(RbdError::ForeignData {
            model: model.name().to_string(),
        });
    }
    Ok(())
}

/// Fictitious base acceleration `a₀ = [−g; 0]` (world = root coordinates).
#[inline]
fn base_acceleration<T: RealField + Copy>(model: &Model) -> Vector6<T> {
    let g = model.gravity();
    Vector6::new(
        nalgebra::convert(-g.x),
        nalgebra::convert(-g.y),
        nalgebra::convert(-g.z),
        T::zero(),
        T::zero(),
        T::zero(),
    )
}

/// `pMi(qᵢ) = pMjoint · M_J(qᵢ)` with `M_J = (Rot(axis, qᵢ), 0)` (revolute) or
/// `(1, axis·qᵢ)` (prismatic), for every joint.
#[inline]
fn update_joint_transforms<T: Scalar>(data: &mut Data<T>, q: &[T]) {
    for (i, &qi) in q.iter().enumerate().take(data.nv) {
        let jc = &data.joints[i];
        let (s, c) = joint_pair(jc, qi);
        data.li_m_i[i] = joint_placement(jc, s, c);
    }
}

/// Forward kinematics: body placements `worldMi = worldMp · pMi(qᵢ)` and frame placements
/// `worldMf = worldM_body · bodyMf` for all frames, stored in
/// [`Data::li_m_i`], [`Data::o_m_i`], [`Data::o_m_f`].
pub fn forward_kinematics<T: Scalar>(
    model: &Model,
    data: &mut Data<T>,
    q: &[T],
) -> Result<(), RbdError> {
    check_data(model, data)?;
    check_len("q", model.nq(), q.len())?;
    for i in 0..data.nv {
        let jc = &data.joints[i];
        let (s, c) = joint_pair(jc, q[i]);
        data.li_m_i[i] = joint_placement(jc, s, c);
        data.o_m_i[i] = match data.parents[i] {
            Some(p) => compose_joint(&data.o_m_i[p], jc, s, c),
            None => data.li_m_i[i],
        };
    }
    for (k, frame) in model.frames().iter().enumerate() {
        data.o_m_f[k] = match data.frame_bodies[k] {
            Some(b) => compose_const(&data.o_m_i[b], &frame.placement),
            None => data.frame_local[k],
        };
    }
    Ok(())
}

/// [`forward_kinematics`] for one frame: the body placements [`Data::o_m_i`] and the
/// placement of `frame` in [`Data::o_m_f`] only (other frames are left as they were), for
/// callers that track a single frame (end-effector costs, [`frame_position_jacobian`]).
pub fn frame_kinematics<T: Scalar>(
    model: &Model,
    data: &mut Data<T>,
    q: &[T],
    frame: FrameId,
) -> Result<(), RbdError> {
    let f = model.frame(frame)?;
    check_data(model, data)?;
    check_len("q", model.nq(), q.len())?;
    for i in 0..data.nv {
        let jc = &data.joints[i];
        let (s, c) = joint_pair(jc, q[i]);
        data.o_m_i[i] = match data.parents[i] {
            Some(p) => compose_joint(&data.o_m_i[p], jc, s, c),
            None => joint_placement(jc, s, c),
        };
    }
    data.o_m_f[frame.0] = match data.frame_bodies[frame.0] {
        Some(b) => compose_const(&data.o_m_i[b], &f.placement),
        None => data.frame_local[frame.0],
    };
    Ok(())
}

/// World-from-frame rotation `R` and position `p` of `frame` (`x_world = R x_frame + p`),
/// as computed by the last [`forward_kinematics`] (or, for this frame, [`frame_kinematics`])
/// call.
pub fn frame_placement<T: Scalar>(
    model: &Model,
    data: &Data<T>,
    frame: FrameId,
) -> Result<(Matrix3<T>, Vector3<T>), RbdError> {
    model.frame(frame)?;
    check_data(model, data)?;
    let m = &data.o_m_f[frame.0];
    Ok((m.rotation, m.translation))
}

/// Runs [`frame_kinematics`] at `q` and writes the 3×nv world-axes Jacobian of the
/// frame origin position `∂p_f/∂q` into `out`:
/// column `j` (for every joint `j` supporting the frame) is `ωⱼ × (p_f − pⱼ)` for
/// revolute and `ωⱼ` for prismatic joints, `ωⱼ = worldRⱼ axisⱼ`; other columns are zero.
pub fn frame_position_jacobian<T: Scalar>(
    model: &Model,
    data: &mut Data<T>,
    q: &[T],
    frame: FrameId,
    out: &mut DMatrix<T>,
) -> Result<(), RbdError> {
    model.frame(frame)?;
    check_len("jacobian rows", 3, out.nrows())?;
    check_len("jacobian columns", model.nv(), out.ncols())?;
    frame_kinematics(model, data, q, frame)?;
    out.fill(T::zero());
    let pf = data.o_m_f[frame.0].translation;
    let mut j = data.frame_bodies[frame.0];
    while let Some(k) = j {
        let m = &data.o_m_i[k];
        let w = world_axis(&data.joints[k], &m.rotation);
        let col = if data.revolute[k] {
            cross3(&w, &(pf - m.translation))
        } else {
            w
        };
        out.fixed_view_mut::<3, 1>(0, k).copy_from(&col);
        j = data.parents[k];
    }
    Ok(())
}

/// Runs [`frame_position_jacobian`] at `q` (leaving `∂p_f/∂q` in `jac`) and writes the
/// contracted Hessian of the frame origin position, `H = ∇²_q (cᵀ p_f(q))` (nv×nv, symmetric),
/// into `out`, in closed form.
///
/// With `Jⱼ` the Jacobian column of joint `j` and `ωᵢ` the world axis of joint `i`, for joints
/// `i ⪯ j` on the frame's supporting chain (`i` an ancestor of `j`, or `i = j`):
///
/// `∂²p_f/∂qᵢ∂qⱼ = ωᵢ × Jⱼ` when joint `i` is revolute, `0` when it is prismatic,
///
/// because turning joint `i` rotates everything after it about its axis (for `Jⱼ = ωⱼ × (p_f − pⱼ)`
/// by the Jacobi identity, for a prismatic `Jⱼ = ωⱼ` directly) and sliding it translates them;
/// hence `Hᵢⱼ = Hⱼᵢ = cᵀ(ωᵢ × Jⱼ) = Jⱼᵀ(c × ωᵢ)`. Entries of joints off the chain are zero.
/// This is the residual curvature `Σᵢ cᵢ ∇²rᵢ` of a frame-position residual with `c = W r`.
pub fn frame_position_hessian<T: Scalar>(
    model: &Model,
    data: &mut Data<T>,
    q: &[T],
    frame: FrameId,
    c: &[T; 3],
    jac: &mut DMatrix<T>,
    out: &mut DMatrix<T>,
) -> Result<(), RbdError> {
    check_len("hessian rows", model.nv(), out.nrows())?;
    check_len("hessian columns", model.nv(), out.ncols())?;
    frame_position_jacobian(model, data, q, frame, jac)?;
    out.fill(T::zero());
    let c = Vector3::new(c[0], c[1], c[2]);
    let first = data.frame_bodies[frame.0];
    let mut i = first;
    while let Some(a) = i {
        if data.revolute[a] {
            let w = world_axis(&data.joints[a], &data.o_m_i[a].rotation);
            let u = cross3(&c, &w);
            // Joints j from the frame's body up to a itself: a ⪯ j.
            let mut j = first;
            while let Some(b) = j {
                let h = u[0] * jac[(0, b)] + u[1] * jac[(1, b)] + u[2] * jac[(2, b)];
                out[(a, b)] = h;
                out[(b, a)] = h;
                if b == a {
                    break;
                }
                j = data.parents[b];
            }
        }
        i = data.parents[a];
    }
    Ok(())
}

/// Recursive Newton–Euler core; result in `data.scratch`. `v`/`a` `None` mean zero.
fn rnea_core<T: Scalar>(
    model: &Model,
    data: &mut Data<T>,
    q: &[T],
    v: Option<&[T]>,
    a: Option<&[T]>,
) {
    rnea_core_g(model, data, q, v, a, true);
}

/// [`rnea_core`] with gravity switched on or off: `rnea_core_g(q, None, Some(w), false)` is
/// `M(q)·w`. No size checks (crate-internal; callers pass `nv`-length slices).
///
/// Mixed precision: the model constants stay `f64` ([`crate::joint`]); leaves `vᵢ`, `aᵢ`,
/// `ⁱXₚaₚ`, the joint `(sin, cos)` pairs and the total body forces `Fᵢ` in `data` for the adjoint
/// sweep of [`rnea_vjp`].
#[inline(always)]
pub(crate) fn rnea_core_g<T: Scalar>(
    model: &Model,
    data: &mut Data<T>,
    q: &[T],
    v: Option<&[T]>,
    a: Option<&[T]>,
    gravity: bool,
) {
    let a0 = if gravity {
        base_acceleration::<T>(model)
    } else {
        Vector6::zeros()
    };
    for i in 0..data.nv {
        let jc = &data.joints[i];
        let (s, c) = joint_pair(jc, q[i]);
        let (vp, ap) = match data.parents[i] {
            Some(p) => (
                motion_to_child(jc, s, c, &data.v[p]),
                motion_to_child(jc, s, c, &data.a[p]),
            ),
            None => (Vector6::zeros(), motion_to_child(jc, s, c, &a0)),
        };
        // vᵢ = vₚ' + S q̇ᵢ, aᵢ = aₚ' + vᵢ ×ₘ S q̇ᵢ + S q̈ᵢ  (vᵢ ×ₘ S q̇ᵢ = −(S ×ₘ vᵢ) q̇ᵢ).
        let (vi, mut ai) = match v {
            Some(v) => {
                let vi = vp + subspace_times(jc, v[i]);
                (vi, ap - scale6(&subspace_cross_motion(jc, &vi), v[i]))
            }
            None => (vp, ap),
        };
        if let Some(a) = a {
            add6(&mut ai, &subspace_times(jc, a[i]));
        }
        let h = inertia_mul_cf(&jc.inertia, &vi);
        data.f[i] = inertia_mul_cf(&jc.inertia, &ai) + force_cross(&vi, &h);
        data.sc[i] = (s, c);
        data.ap[i] = ap;
        data.v[i] = vi;
        data.a[i] = ai;
    }
    let damp = model.apply_damping();
    for i in (0..data.nv).rev() {
        let jc = &data.joints[i];
        let mut t = subspace_dot(jc, &data.f[i]);
        if let (true, Some(v)) = (damp, v) {
            t += v[i] * jc.damping;
        }
        data.scratch[i] = t;
        if let Some(p) = data.parents[i] {
            let (s, c) = data.sc[i];
            let fp = force_to_parent(jc, s, c, &data.f[i]);
            add6(&mut data.f[p], &fp);
        }
    }
}

/// [`rnea_vjp`] without size checks: the RNEA pass at `(q, v, a)`, then
/// [`rnea_adjoint_sweep`] with the weights `ν` on the same scalar type.
#[inline(always)]
pub(crate) fn rnea_vjp_core<T: Scalar>(
    model: &Model,
    data: &mut Data<T>,
    q: &[T],
    v: &[T],
    a: &[T],
    nu: &[f64],
) {
    rnea_core_g(model, data, q, Some(v), Some(a), true);
    let mut adj = std::mem::take(&mut data.adj);
    for (w, &x) in adj.nu.iter_mut().zip(nu) {
        *w = T::from(x);
    }
    rnea_adjoint_sweep(model, data, &mut adj, v);
    data.rnea_grad_q.as_mut_slice().copy_from_slice(&adj.gq);
    data.rnea_grad_v.as_mut_slice().copy_from_slice(&adj.gv);
    data.rnea_grad_a.as_mut_slice().copy_from_slice(&adj.ga);
    data.adj = adj;
}

/// The two reverse loops of [`rnea_vjp`] over the forward pass left in `primal` by
/// [`rnea_core_g`] at `(q, v, a)`, with the weights `adj.nu`; results in `adj.gq`, `adj.gv`,
/// `adj.ga`. The adjoints may be of another scalar type `A` than the forward pass `P`: with
/// `P = f64` and `A` a `crate::lanes::Lanes` whose lanes are several weight vectors, one
/// sweep gives several rows of `∂τ/∂(q, v, a)` at the cost of mixed `f64 × lane` products; on
/// dual numbers (`P = A`) it is the forward-over-reverse pass of [`rnea_vjp`].
#[inline(always)]
pub(crate) fn rnea_adjoint_sweep<P: Scalar, A: crate::lanes::Lane<P>>(
    model: &Model,
    primal: &Data<P>,
    adj: &mut Adjoint<A>,
    v: &[P],
) {
    let n = primal.nv;
    let damp = model.apply_damping();
    for i in 0..n {
        let jc = &primal.joints[i];
        let mut fbar = subspace_times(jc, adj.nu[i]);
        let mut gq = A::zero();
        if let Some(p) = primal.parents[i] {
            let (s, c) = primal.sc[i];
            let xf = motion_to_child(jc, s, c, &adj.fbar[p]);
            gq = dot6(&xf, &subspace_cross_force(jc, &primal.f[i]));
            add6(&mut fbar, &xf);
        }
        adj.gq[i] = gq;
        adj.gv[i] = if damp {
            adj.nu[i] * jc.damping
        } else {
            A::zero()
        };
        adj.fbar[i] = fbar;
        // Entry by entry: `Vector6::zeros()` goes through nalgebra's iterator constructor, a
        // memcpy per call on wide dual numbers.
        for e in adj.abar[i].iter_mut().chain(adj.vbar[i].iter_mut()) {
            *e = A::zero();
        }
    }
    for i in (0..n).rev() {
        let jc = &primal.joints[i];
        let (fb, vi) = (adj.fbar[i], primal.v[i]);
        let mut abar = inertia_mul_cf(&jc.inertia, &fb);
        add6(&mut abar, &adj.abar[i]);
        let mut vbar = inertia_mul_cf(&jc.inertia, &motion_cross_ap(&fb, &vi))
            - force_cross_ap(&fb, &inertia_mul_cf(&jc.inertia, &vi))
            + scale6(&subspace_cross_force(jc, &abar), v[i]);
        add6(&mut vbar, &adj.vbar[i]);
        adj.ga[i] = subspace_dot(jc, &abar);
        adj.gv[i] += subspace_dot(jc, &(vbar - force_cross_pa(&vi, &abar)));
        let mut gq = adj.gq[i] - dot6(&abar, &subspace_cross_motion(jc, &primal.ap[i]));
        if let Some(p) = primal.parents[i] {
            let vp = vi - subspace_times(jc, v[i]);
            gq -= dot6(&vbar, &subspace_cross_motion(jc, &vp));
            let (s, c) = primal.sc[i];
            let ab = force_to_parent(jc, s, c, &abar);
            let vb = force_to_parent(jc, s, c, &vbar);
            add6(&mut adj.abar[p], &ab);
            add6(&mut adj.vbar[p], &vb);
        }
        adj.gq[i] = gq;
    }
}

/// Vector–Jacobian product of inverse dynamics: the gradient of `φ(q, v, a) = νᵀ·RNEA(q, v, a)`
/// for a constant `ν`, by the adjoint sweep of RNEA (one forward and two reverse passes; see
/// the equations below). Results in [`Data::rnea_grad_q`] `= (∂τ/∂q)ᵀν`, [`Data::rnea_grad_v`]
/// `= (∂τ/∂v)ᵀν` and [`Data::rnea_grad_a`] `= M(q)ν`; leaves [`Data::tau`] untouched.
///
/// Generic over the scalar: on [`ddpkit_ad::DenseDual`] inputs seeded along `q` (or `(q, v)`)
/// it gives `∇²φ` row blocks in one pass (forward-over-reverse); [`crate::ocp::ArmDynamics`]
/// computes DDP's second-order term this way, seeded along `q`, with the `v`–`v` block from
/// the Euler–Lagrange identity and one [`crba_derivative`] pass.
///
/// Adjoint sweep, with `F̄`, `ā`, `v̄` the adjoints of the total body force, acceleration and
/// velocity, `wᵢ = Sᵢq̇ᵢ`, `aₚ' = ⁱXₚaₚ`, `vₚ' = ⁱXₚvₚ`:
/// root to leaves `F̄ᵢ = Sᵢνᵢ + ⁱXₚF̄ₚ`, `∂φ/∂qᵢ ← (ⁱXₚF̄ₚ)·(Sᵢ ×* Fᵢ)`; leaves to root
/// `āᵢ = IᵢF̄ᵢ + Σ_c ⁱX_c* ā_c`, `v̄ᵢ = Iᵢ(F̄ᵢ ×ₘ vᵢ) − F̄ᵢ ×* Iᵢvᵢ + wᵢ ×* āᵢ + Σ_c ⁱX_c* v̄_c`,
/// `∂φ/∂q̈ᵢ = Sᵢ·āᵢ`, `∂φ/∂q̇ᵢ = Sᵢ·(v̄ᵢ − vᵢ ×* āᵢ) (+ dᵢνᵢ)`,
/// `∂φ/∂qᵢ ← −āᵢ·(Sᵢ ×ₘ aₚ') − v̄ᵢ·(Sᵢ ×ₘ vₚ')`, from `∂(ⁱXₚm)/∂qᵢ = −Sᵢ ×ₘ ⁱXₚm` and
/// `∂(ᵖXᵢ*f)/∂qᵢ = ᵖXᵢ*(Sᵢ ×* f)`.
pub fn rnea_vjp<T: Scalar>(
    model: &Model,
    data: &mut Data<T>,
    q: &[T],
    v: &[T],
    a: &[T],
    nu: &[f64],
) -> Result<(), RbdError> {
    check_data(model, data)?;
    check_len("q", model.nq(), q.len())?;
    check_len("v", model.nv(), v.len())?;
    check_len("a", model.nv(), a.len())?;
    check_len("nu", model.nv(), nu.len())?;
    rnea_vjp_core(model, data, q, v, a, nu);
    Ok(())
}

/// Inverse dynamics by the recursive Newton–Euler algorithm (Featherstone Table 5.1):
/// `τ = M(q) a + C(q, v) v + g(q)` (plus `damping ⊙ v` if [`Model::apply_damping`]).
///
/// Forward pass `vᵢ = ⁱXₚ vₚ + Sᵢ q̇ᵢ`, `aᵢ = ⁱXₚ aₚ + Sᵢ q̈ᵢ + vᵢ ×ₘ Sᵢ q̇ᵢ`,
/// `fᵢ = Iᵢ aᵢ + vᵢ ×* Iᵢ vᵢ`; backward pass `τᵢ = Sᵢᵀ fᵢ`, `fₚ += ᵖXᵢ* fᵢ`.
/// Result in [`Data::tau`].
pub fn rnea<'d, T: Scalar>(
    model: &Model,
    data: &'d mut Data<T>,
    q: &[T],
    v: &[T],
    a: &[T],
) -> Result<&'d [T], RbdError> {
    check_data(model, data)?;
    check_len("q", model.nq(), q.len())?;
    check_len("v", model.nv(), v.len())?;
    check_len("a", model.nv(), a.len())?;
    rnea_core(model, data, q, Some(v), Some(a));
    data.tau.copy_from(&data.scratch);
    Ok(data.tau.as_slice())
}

/// Nonlinear effects `h(q, v) = C(q, v) v + g(q)` (= RNEA with `a = 0`; includes
/// `damping ⊙ v` if [`Model::apply_damping`]). Result in [`Data::nle`].
pub fn nonlinear_effects<'d, T: Scalar>(
    model: &Model,
    data: &'d mut Data<T>,
    q: &[T],
    v: &[T],
) -> Result<&'d [T], RbdError> {
    check_data(model, data)?;
    check_len("q", model.nq(), q.len())?;
    check_len("v", model.nv(), v.len())?;
    rnea_core(model, data, q, Some(v), None);
    data.nle.copy_from(&data.scratch);
    Ok(data.nle.as_slice())
}

/// Generalized gravity `g(q)` (= RNEA with `v = a = 0`). Result in
/// [`Data::gravity_torque`].
pub fn gravity_torque<'d, T: Scalar>(
    model: &Model,
    data: &'d mut Data<T>,
    q: &[T],
) -> Result<&'d [T], RbdError> {
    check_data(model, data)?;
    check_len("q", model.nq(), q.len())?;
    rnea_core(model, data, q, None, None);
    data.gravity_torque.copy_from(&data.scratch);
    Ok(data.gravity_torque.as_slice())
}

/// Joint-space mass matrix `M(q)` by the composite-rigid-body algorithm (Featherstone
/// Table 6.2): `Iᶜᵢ = Iᵢ + Σ_children ⁱXⱼ* Iᶜⱼ ʲXᵢ`, `Mᵢᵢ = SᵢᵀIᶜᵢSᵢ`,
/// `Mᵢⱼ = Mⱼᵢ = Sⱼᵀ (ʲXᵢ* Iᶜᵢ Sᵢ)` for ancestors `j` of `i`, zero otherwise.
/// Full symmetric result in [`Data::mass_matrix`].
pub fn crba<'d, T: Scalar>(
    model: &Model,
    data: &'d mut Data<T>,
    q: &[T],
) -> Result<&'d DMatrix<T>, RbdError> {
    check_data(model, data)?;
    check_len("q", model.nq(), q.len())?;
    crba_core(data, q);
    Ok(&data.mass_matrix)
}

fn crba_core<T: Scalar>(data: &mut Data<T>, q: &[T]) {
    update_joint_transforms(data, q);
    let n = data.nv;
    data.ycrb.copy_from_slice(&data.inertias);
    data.mass_matrix.fill(T::zero());
    for i in (0..n).rev() {
        let mut f = mv6(&data.ycrb[i], &data.subspaces[i]);
        data.mass_matrix[(i, i)] = data.subspaces[i].dot(&f);
        let mut j = i;
        while let Some(p) = data.parents[j] {
            f = data.li_m_i[j].act_force(&f);
            j = p;
            let mij = data.subspaces[j].dot(&f);
            data.mass_matrix[(i, j)] = mij;
            data.mass_matrix[(j, i)] = mij;
        }
        if let Some(p) = data.parents[i] {
            let y = data.li_m_i[i].act_rigid_inertia(&data.ycrb[i]);
            data.ycrb[p] += y;
        }
    }
}

/// The mass matrix and its directional derivative `δM = Σₖ (∂M/∂qₖ) δqₖ` along `dq`, by the
/// tangent of the composite-rigid-body algorithm ([`crba`]), in one pass on the same scalar.
///
/// Moving `qᵢ` by `δqᵢ` turns body `i` (and its subtree) by `Sᵢδqᵢ` in its own coordinates, so
/// the tangents of the two transforms CRBA applies are
/// `δ(ᵖXᵢ* Y ⁱXₚ) = ᵖXᵢ* (δY + δqᵢ (Sᵢ ×* Y − Y Sᵢ ×ₘ)) ⁱXₚ` and
/// `δ(ᵖXⱼ* f) = ᵖXⱼ* (δf + δqⱼ Sⱼ ×* f)`; with `C = Sᵢ ×* Y` and `Y` symmetric,
/// `Sᵢ ×* Y − Y Sᵢ ×ₘ = C + Cᵀ`. Hence `δIᶜᵢ = Σ_children ⁱXⱼ* (δIᶜⱼ + δqⱼ(Cⱼ + Cⱼᵀ)) ʲXᵢ`,
/// `δFᵢ = δIᶜᵢ Sᵢ`, carried to each ancestor by the tangent transform
/// `δF ← ᵖXⱼ* (δF + δqⱼ Sⱼ ×* F)` as `F ← ᵖXⱼ* F`, and `δMᵢⱼ = Sⱼᵀ δF` (`Sⱼ` is constant in
/// its own coordinates). Results in [`Data::mass_matrix`] and
/// [`Data::mass_matrix_derivative`]. With `δq = ν`, `δM = Σₖ νₖ ∂M/∂qₖ` is the term of
/// DDP's velocity block that [`crate::ocp::ArmDynamics`] needs; it equals the dual part of
/// [`crba`] run on `Dual64` inputs `q + ε δq` (tested to 1e-12), in 1.17 against 1.39 µs on
/// the Panda (`cargo bench --bench dynamics`, session 5). Both transform the composite
/// inertias and their tangents with [`crate::spatial::SE3::act_rigid_inertia`].
pub fn crba_derivative<'d, T: Scalar>(
    model: &Model,
    data: &'d mut Data<T>,
    q: &[T],
    dq: &[T],
) -> Result<&'d DMatrix<T>, RbdError> {
    check_data(model, data)?;
    check_len("q", model.nq(), q.len())?;
    check_len("dq", model.nv(), dq.len())?;
    crba_derivative_core(data, q, dq);
    Ok(&data.mass_matrix_derivative)
}

pub(crate) fn crba_derivative_core<T: Scalar>(data: &mut Data<T>, q: &[T], dq: &[T]) {
    update_joint_transforms(data, q);
    let n = data.nv;
    data.ycrb.copy_from_slice(&data.inertias);
    for y in data.dycrb.iter_mut() {
        y.fill(T::zero());
    }
    data.mass_matrix.fill(T::zero());
    data.mass_matrix_derivative.fill(T::zero());
    for i in (0..n).rev() {
        let s = data.subspaces[i];
        let mut f = mv6(&data.ycrb[i], &s);
        let mut df = mv6(&data.dycrb[i], &s);
        data.mass_matrix[(i, i)] = s.dot(&f);
        data.mass_matrix_derivative[(i, i)] = s.dot(&df);
        let mut j = i;
        while let Some(p) = data.parents[j] {
            let mut g = df;
            add6(
                &mut g,
                &scale6(&subspace_cross_force(&data.joints[j], &f), dq[j]),
            );
            df = data.li_m_i[j].act_force(&g);
            f = data.li_m_i[j].act_force(&f);
            j = p;
            let (mij, dmij) = (data.subspaces[j].dot(&f), data.subspaces[j].dot(&df));
            data.mass_matrix[(i, j)] = mij;
            data.mass_matrix[(j, i)] = mij;
            data.mass_matrix_derivative[(i, j)] = dmij;
            data.mass_matrix_derivative[(j, i)] = dmij;
        }
        if let Some(p) = data.parents[i] {
            // δY + δqᵢ (C + Cᵀ), C = Sᵢ ×* Y column by column.
            let y = data.ycrb[i];
            let mut dy = data.dycrb[i];
            let mut c = Matrix6::zeros();
            for col in 0..6 {
                let v = subspace_cross_force(&data.joints[i], &y.column(col).into_owned());
                c.set_column(col, &v);
            }
            dy += (c + c.transpose()) * dq[i];
            let up = data.li_m_i[i].act_rigid_inertia(&y);
            let dup = data.li_m_i[i].act_rigid_inertia(&dy);
            data.ycrb[p] += up;
            data.dycrb[p] += dup;
        }
    }
}

/// Forward dynamics by the articulated-body algorithm (Featherstone Table 7.1):
/// `q̈ = M(q)⁻¹ (τ − C(q, v) v − g(q))` (minus `damping ⊙ v` if enabled), O(n).
///
/// Pass 1: `vᵢ`, `cᵢ = vᵢ ×ₘ Sᵢq̇ᵢ`, `Iᴬᵢ = Iᵢ`, `pᴬᵢ = vᵢ ×* Iᵢvᵢ`.
/// Pass 2 (leaves to root): `Uᵢ = IᴬᵢSᵢ`, `Dᵢ = SᵢᵀUᵢ`, `uᵢ = τᵢ − Sᵢᵀpᴬᵢ`,
/// `Iᵃ = Iᴬᵢ − UᵢUᵢᵀ/Dᵢ`, `pᵃ = pᴬᵢ + Iᵃcᵢ + Uᵢuᵢ/Dᵢ`, `Iᴬₚ += ᵖXᵢ* Iᵃ ⁱXₚ`,
/// `pᴬₚ += ᵖXᵢ* pᵃ`.
/// Pass 3: `a'ᵢ = ⁱXₚaₚ + cᵢ`, `q̈ᵢ = (uᵢ − Uᵢᵀa'ᵢ)/Dᵢ`, `aᵢ = a'ᵢ + Sᵢq̈ᵢ`.
///
/// Result in [`Data::ddq`]. Errors with [`RbdError::NotPositiveDefinite`] (the joint `i`)
/// if a `Dᵢ` is `≤ 0` or NaN, or so small that `1/Dᵢ` overflows: `M(q)` is then not
/// (numerically) positive definite (or an input is NaN), and no acceleration is defined.
///
/// ABA is the faster forward dynamics on the 7-DoF Panda at every scalar type measured
/// (f64: ≈ 1.1 µs against ≈ 1.5 µs for [`forward_dynamics_crba`] when measured; current figures
/// in `docs/benchmarks.md`, from `cargo bench --bench dynamics`).
pub fn aba<'d, T: Scalar>(
    model: &Model,
    data: &'d mut Data<T>,
    q: &[T],
    v: &[T],
    tau: &[T],
) -> Result<&'d [T], RbdError> {
    check_data(model, data)?;
    check_len("q", model.nq(), q.len())?;
    check_len("v", model.nv(), v.len())?;
    check_len("tau", model.nv(), tau.len())?;
    let n = data.nv;
    let a0 = base_acceleration::<T>(model);
    update_joint_transforms(data, q);
    // Pass 1.
    for i in 0..n {
        let s = data.subspaces[i];
        let vj = s * v[i];
        let vi = match data.parents[i] {
            Some(p) => data.li_m_i[i].act_inv_motion(&data.v[p]) + vj,
            None => vj,
        };
        data.v[i] = vi;
        data.c[i] = motion_cross(&vi, &vj);
        let inertia = data.inertias[i];
        data.pa[i] = force_cross(&vi, &inertia_mul(&inertia, &vi));
        data.ia[i] = inertia;
    }
    // Pass 2.
    let damp = model.apply_damping();
    for i in (0..n).rev() {
        let s = data.subspaces[i];
        // Uᵢ = IᴬᵢSᵢ, Dᵢ = SᵢᵀUᵢ, Sᵢᵀpᴬᵢ: for z-axis joints a column and entries of Iᴬ, pᴬ.
        let (u, d, sp) = if data.joints[i].motion == JointMotion::RevoluteZ {
            let ia = &data.ia[i];
            let u = Vector6::new(
                ia[(0, 5)],
                ia[(1, 5)],
                ia[(2, 5)],
                ia[(3, 5)],
                ia[(4, 5)],
                ia[(5, 5)],
            );
            (u, u[5], data.pa[i][5])
        } else {
            let u = mv6(&data.ia[i], &s);
            (u, s.dot(&u), s.dot(&data.pa[i]))
        };
        // Dᵢ ≤ 0 or NaN (a joint that moves nothing at this q, a NaN input), or so small
        // that 1/Dᵢ overflows: M is not (numerically) positive definite, and 1/Dᵢ would
        // spread inf and NaN through every joint.
        let dr = d.re();
        if !(dr > 0.0 && (1.0 / dr).is_finite()) {
            return Err(RbdError::NotPositiveDefinite {
                pivot: i,
                value: dr,
            });
        }
        let d_inv = T::one() / d;
        let mut ui = tau[i] - sp;
        if damp {
            ui -= data.damping[i] * v[i];
        }
        data.u_vec[i] = u;
        data.d_inv[i] = d_inv;
        data.u_scalar[i] = ui;
        if let Some(p) = data.parents[i] {
            let ud = u * d_inv;
            let ia = Matrix6::from_fn(|r, c| data.ia[i][(r, c)] - ud[r] * u[c]);
            let pa = data.pa[i] + mv6(&ia, &data.c[i]) + u * (ui * d_inv);
            let m = data.li_m_i[i];
            data.ia[p] += m.act_inertia(&ia);
            data.pa[p] += m.act_force(&pa);
        }
    }
    // Pass 3.
    for i in 0..n {
        let m = data.li_m_i[i];
        let ap = match data.parents[i] {
            Some(p) => m.act_inv_motion(&data.a[p]),
            None => m.act_inv_motion(&a0),
        } + data.c[i];
        let qdd = (data.u_scalar[i] - dot6(&data.u_vec[i], &ap)) * data.d_inv[i];
        data.ddq[i] = qdd;
        data.a[i] = ap + subspace_times(&data.joints[i], qdd);
    }
    Ok(data.ddq.as_slice())
}

/// Forward dynamics by CRBA + dense Cholesky: solves `M(q) q̈ = τ − h(q, v)` with
/// `M = LLᵀ` (in-place, allocation-free). Same result as [`aba`]; also leaves
/// [`Data::mass_matrix`] and [`Data::nle`] filled. Result in [`Data::ddq`].
///
/// Errors with [`RbdError::NotPositiveDefinite`] if a Cholesky pivot is `≤ 0` or NaN.
pub fn forward_dynamics_crba<'d, T: Scalar>(
    model: &Model,
    data: &'d mut Data<T>,
    q: &[T],
    v: &[T],
    tau: &[T],
) -> Result<&'d [T], RbdError> {
    check_data(model, data)?;
    check_len("q", model.nq(), q.len())?;
    check_len("v", model.nv(), v.len())?;
    check_len("tau", model.nv(), tau.len())?;
    let n = data.nv;
    rnea_core(model, data, q, Some(v), None);
    data.nle.copy_from(&data.scratch);
    crba_core(data, q);
    for i in 0..n {
        data.rhs[i] = tau[i] - data.nle[i];
    }
    // In-place Cholesky M = L Lᵀ (lower triangle of `chol`).
    data.chol.copy_from(&data.mass_matrix);
    cholesky_in_place(&mut data.chol)?;
    let l = &data.chol;
    for i in 0..n {
        let mut s = data.rhs[i];
        for k in 0..i {
            s -= l[(i, k)] * data.rhs[k];
        }
        data.rhs[i] = s / l[(i, i)];
    }
    for i in (0..n).rev() {
        let mut s = data.rhs[i];
        for k in (i + 1)..n {
            s -= l[(k, i)] * data.ddq[k];
        }
        data.ddq[i] = s / l[(i, i)];
    }
    Ok(data.ddq.as_slice())
}

/// In-place Cholesky factorization `M = L Lᵀ` of a symmetric matrix (lower triangle of `l`
/// overwritten by `L`); [`RbdError::NotPositiveDefinite`] if a pivot is `≤ 0` or NaN.
pub(crate) fn cholesky_in_place<T: RealField + Copy>(l: &mut DMatrix<T>) -> Result<(), RbdError> {
    let n = l.nrows();
    for j in 0..n {
        let mut d = l[(j, j)];
        for k in 0..j {
            d -= l[(j, k)] * l[(j, k)];
        }
        // Not `d <= 0`: a NaN pivot (a NaN in M) fails too.
        if d.partial_cmp(&T::zero()) != Some(std::cmp::Ordering::Greater) {
            return Err(RbdError::NotPositiveDefinite {
                pivot: j,
                value: d.to_subset().unwrap_or(f64::NAN),
            });
        }
        let djj = d.sqrt();
        l[(j, j)] = djj;
        for i in (j + 1)..n {
            let mut s = l[(i, j)];
            for k in 0..j {
                s -= l[(i, k)] * l[(j, k)];
            }
            l[(i, j)] = s / djj;
        }
    }
    Ok(())
}

/// Solve `L Lᵀ X = B` in place for `w` right-hand sides at once with the factor of
/// [`cholesky_in_place`], `B` stored row-major in `b` (`b[i·w + j]` is row `i` of right-hand
/// side `j`), the inner loops running along the right-hand sides.
pub(crate) fn cholesky_solve_rows(l: &DMatrix<f64>, b: &mut [f64], w: usize) {
    let n = l.nrows();
    for i in 0..n {
        let (done, rest) = b.split_at_mut(i * w);
        let bi = &mut rest[..w];
        for k in 0..i {
            let lik = l[(i, k)];
            for (x, y) in bi.iter_mut().zip(&done[k * w..(k + 1) * w]) {
                *x -= lik * *y;
            }
        }
        let d = l[(i, i)];
        bi.iter_mut().for_each(|x| *x /= d);
    }
    for i in (0..n).rev() {
        let (head, tail) = b.split_at_mut((i + 1) * w);
        let bi = &mut head[i * w..];
        for k in (i + 1)..n {
            let lki = l[(k, i)];
            let off = (k - i - 1) * w;
            for (x, y) in bi.iter_mut().zip(&tail[off..off + w]) {
                *x -= lki * *y;
            }
        }
        let d = l[(i, i)];
        bi.iter_mut().for_each(|x| *x /= d);
    }
}
