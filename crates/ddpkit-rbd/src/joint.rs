//! Mixed-precision joint kernels: the model constants stay `f64`, only the `q`-dependent parts
//! are of the scalar type `T`.
//!
//! On a dual number a product `f64 × T` costs one multiplication per derivative direction and
//! `T × T` two plus an addition, so the recursions that carry dual numbers ([`crate::rnea`] and
//! its adjoint [`crate::rnea_vjp`]) keep joint placements, axes and inertias in `f64` and apply
//! the body transform `ⁱXₚ = X_J(qᵢ)⁻¹ · X_P⁻¹` in two steps: the constant placement `X_P` by
//! mixed products, then the joint motion `X_J(qᵢ)` (a rotation by `qᵢ` about the axis, or a
//! translation along it) from `(sin qᵢ, cos qᵢ)` alone. Joints about the local `z` axis (all of
//! the Panda's) use the two-by-two rotation directly.

use crate::lanes::{Lane, LaneOps};
use ddpkit_ad::Scalar;

use nalgebra::{Matrix3, Matrix6, Vector3, Vector6};

use crate::spatial::{ang, lin, mm3, mv3, stack, SE3};

/// How a joint moves its body relative to the joint frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum JointMotion {
    /// Rotation about the local `z` axis.
    RevoluteZ,
    /// Rotation about a general unit axis.
    Revolute,
    /// Translation along a unit axis.
    Prismatic,
}

/// The `f64` constants of one joint and its body.
#[derive(Clone, Debug)]
pub(crate) struct JointConst {
    /// `pMjoint` at `q = 0`.
    pub placement: SE3<f64>,
    /// Unit axis (joint = body frame).
    pub axis: Vector3<f64>,
    /// Body spatial inertia.
    pub inertia: Matrix6<f64>,
    /// Joint kind.
    pub motion: JointMotion,
    /// Viscous damping coefficient.
    pub damping: f64,
    /// `R_P [a]×` and `R_P [a]×²` (Rodrigues terms of `R_P·Rot(a, q)`), and `R_P a`.
    pub rp_k: Matrix3<f64>,
    pub rp_k2: Matrix3<f64>,
    pub rp_a: Vector3<f64>,
}

/// `(sin qᵢ, cos qᵢ)` for revolute joints; `(qᵢ, 1)` for prismatic ones (the translation is
/// `axis · qᵢ`), so that one pair describes the joint motion either way.
#[inline(always)]
pub(crate) fn joint_pair<T: Scalar>(jc: &JointConst, q: T) -> (T, T) {
    match jc.motion {
        JointMotion::Prismatic => (q, T::one()),
        _ => q.sin_cos(),
    }
}

/// `a × x` with a constant `a`.
#[inline(always)]
fn cross_cf<T: LaneOps>(a: &Vector3<f64>, x: &Vector3<T>) -> Vector3<T> {
    Vector3::new(
        (x[2] * a[1]).add_mul(x[1], -a[2]),
        (x[0] * a[2]).add_mul(x[2], -a[0]),
        (x[1] * a[0]).add_mul(x[0], -a[1]),
    )
}

#[inline(always)]
fn dot_cf<T: LaneOps>(a: &Vector3<f64>, x: &Vector3<T>) -> T {
    (x[0] * a[0]).add_mul(x[1], a[1]).add_mul(x[2], a[2])
}

/// `R x` (or `Rᵀ x` if `transpose`) for `R = Rot(axis, q)` given `(s, c) = (sin q, cos q)` of
/// scalar type `P` and a vector of type `A` (`A = P`, or an adjoint type carrying several
/// lanes per entry): Rodrigues, `R x = c x + s (a × x) + (1 − c)(a·x) a`.
#[inline(always)]
fn rotate<P: Scalar, A: Lane<P>>(
    jc: &JointConst,
    s: P,
    c: P,
    x: &Vector3<A>,
    transpose: bool,
) -> Vector3<A> {
    let s = if transpose { -s } else { s };
    match jc.motion {
        JointMotion::RevoluteZ => Vector3::new(
            (x[0] * c).add_mul_p(x[1], -s),
            (x[0] * s).add_mul_p(x[1], c),
            x[2],
        ),
        _ => {
            let a = &jc.axis;
            let axx = cross_cf(a, x);
            let w = dot_cf(a, x) * (P::one() - c);
            let row = |i: usize| (x[i] * c).add_mul_p(axx[i], s).add_mul(w, a[i]);
            Vector3::new(row(0), row(1), row(2))
        }
    }
}

/// `3×3 · x` with a constant matrix (`m x`, or `mᵀ x` if `transpose`).
#[inline(always)]
fn mv3_cf<T: LaneOps>(m: &nalgebra::Matrix3<f64>, x: &Vector3<T>, transpose: bool) -> Vector3<T> {
    let e = |i: usize, j: usize| if transpose { m[(j, i)] } else { m[(i, j)] };
    let row = |i: usize| {
        (x[0] * e(i, 0))
            .add_mul(x[1], e(i, 1))
            .add_mul(x[2], e(i, 2))
    };
    Vector3::new(row(0), row(1), row(2))
}

/// Motion from parent to body coordinates, `ⁱXₚ m = X_J(q)⁻¹ X_P⁻¹ m`, with `(s, c)` from
/// [`joint_pair`].
#[inline(always)]
pub(crate) fn motion_to_child<P: Scalar, A: Lane<P>>(
    jc: &JointConst,
    s: P,
    c: P,
    m: &Vector6<A>,
) -> Vector6<A> {
    // X_P⁻¹ m = [Rᵀ(v − p × ω); Rᵀ ω].
    let p = &jc.placement;
    let (v, w) = (lin(m), ang(m));
    let v1 = mv3_cf(&p.rotation, &(v - cross_cf(&p.translation, &w)), true);
    let w1 = mv3_cf(&p.rotation, &w, true);
    match jc.motion {
        // X_J = (1, a q): X_J⁻¹ m = [v − (a q) × ω; ω].
        JointMotion::Prismatic => stack(&(v1 - scale3(&cross_cf(&jc.axis, &w1), s)), &w1),
        _ => stack(&rotate(jc, s, c, &v1, true), &rotate(jc, s, c, &w1, true)),
    }
}

/// Force from body to parent coordinates, `ᵖXᵢ* f = X_P* X_J(q)* f`.
#[inline(always)]
pub(crate) fn force_to_parent<P: Scalar, A: Lane<P>>(
    jc: &JointConst,
    s: P,
    c: P,
    f: &Vector6<A>,
) -> Vector6<A> {
    let (fl, n) = (lin(f), ang(f));
    let (fl1, n1) = match jc.motion {
        // X_J* f = [f; n + (a q) × f].
        JointMotion::Prismatic => (fl, n + scale3(&cross_cf(&jc.axis, &fl), s)),
        _ => (rotate(jc, s, c, &fl, false), rotate(jc, s, c, &n, false)),
    };
    // X_P* f = [R f; R n + p × (R f)].
    let p = &jc.placement;
    let rf = mv3_cf(&p.rotation, &fl1, false);
    let rn = mv3_cf(&p.rotation, &n1, false) + cross_cf(&p.translation, &rf);
    stack(&rf, &rn)
}

/// `S·x` for the motion subspace.
#[inline(always)]
pub(crate) fn subspace_dot<T: LaneOps>(jc: &JointConst, x: &Vector6<T>) -> T {
    match jc.motion {
        JointMotion::RevoluteZ => x[5],
        JointMotion::Revolute => dot_cf(&jc.axis, &ang(x)),
        JointMotion::Prismatic => dot_cf(&jc.axis, &lin(x)),
    }
}

/// `S·t` for the motion subspace (a joint velocity or acceleration `t` along it).
#[inline(always)]
pub(crate) fn subspace_times<T: LaneOps>(jc: &JointConst, t: T) -> Vector6<T> {
    let z = T::zero();
    match jc.motion {
        JointMotion::RevoluteZ => Vector6::new(z, z, z, z, z, t),
        JointMotion::Revolute => {
            let a = &jc.axis;
            Vector6::new(z, z, z, t * a[0], t * a[1], t * a[2])
        }
        JointMotion::Prismatic => {
            let a = &jc.axis;
            Vector6::new(t * a[0], t * a[1], t * a[2], z, z, z)
        }
    }
}

/// `a × x` for the joint axis `a` (`(−x₁, x₀, 0)` about `z`).
#[inline(always)]
fn axis_cross<T: LaneOps>(jc: &JointConst, x: &Vector3<T>) -> Vector3<T> {
    match jc.motion {
        JointMotion::RevoluteZ => Vector3::new(-x[1], x[0], T::zero()),
        _ => cross_cf(&jc.axis, x),
    }
}

/// `S ×ₘ m` (motion cross product with the constant subspace vector).
#[inline(always)]
pub(crate) fn subspace_cross_motion<T: LaneOps>(jc: &JointConst, m: &Vector6<T>) -> Vector6<T> {
    match jc.motion {
        // [0; a] ×ₘ [v; ω] = [a × v; a × ω].
        JointMotion::RevoluteZ | JointMotion::Revolute => {
            stack(&axis_cross(jc, &lin(m)), &axis_cross(jc, &ang(m)))
        }
        // [a; 0] ×ₘ [v; ω] = [a × ω; 0].
        JointMotion::Prismatic => stack(&axis_cross(jc, &ang(m)), &Vector3::zeros()),
    }
}

/// `S ×* f` (force cross product with the constant subspace vector).
#[inline(always)]
pub(crate) fn subspace_cross_force<T: LaneOps>(jc: &JointConst, f: &Vector6<T>) -> Vector6<T> {
    match jc.motion {
        // [0; a] ×* [f; n] = [a × f; a × n].
        JointMotion::RevoluteZ | JointMotion::Revolute => {
            stack(&axis_cross(jc, &lin(f)), &axis_cross(jc, &ang(f)))
        }
        // [a; 0] ×* [f; n] = [0; a × f].
        JointMotion::Prismatic => stack(&Vector3::zeros(), &axis_cross(jc, &lin(f))),
    }
}

/// `I·x` for a constant spatial inertia, skipping its structural zeros (see
/// [`crate::spatial::inertia_mul`]).
#[inline(always)]
pub(crate) fn inertia_mul_cf<T: LaneOps>(i: &Matrix6<f64>, x: &Vector6<T>) -> Vector6<T> {
    // Σ_j x_j I_rj over the row's structural non-zeros, accumulated left to right.
    let row = |r: usize, cols: &[usize]| {
        cols[1..]
            .iter()
            .fold(x[cols[0]] * i[(r, cols[0])], |acc, &c| {
                acc.add_mul(x[c], i[(r, c)])
            })
    };
    Vector6::new(
        row(0, &[0, 4, 5]),
        row(1, &[1, 3, 5]),
        row(2, &[2, 3, 4]),
        row(3, &[1, 2, 3, 4, 5]),
        row(4, &[0, 2, 3, 4, 5]),
        row(5, &[0, 1, 3, 4, 5]),
    )
}

impl JointConst {
    /// The constants of joint `j` of a model.
    pub(crate) fn new(j: &crate::model::Joint) -> Self {
        let k = crate::spatial::skew(&j.axis);
        let revolute = j.kind.is_revolute();
        let motion = if !revolute {
            JointMotion::Prismatic
        } else if j.axis == Vector3::z() {
            JointMotion::RevoluteZ
        } else {
            JointMotion::Revolute
        };
        Self {
            placement: j.placement,
            axis: j.axis,
            inertia: crate::spatial::spatial_inertia(
                j.inertia.mass,
                &j.inertia.com,
                &j.inertia.inertia,
            ),
            motion,
            damping: j.damping,
            rp_k: j.placement.rotation * k,
            rp_k2: j.placement.rotation * k * k,
            rp_a: j.placement.rotation * j.axis,
        }
    }
}

/// `X · Rot(a, q)` for a rotation `X` of scalar type, given `(s, c)`: for the `z` axis the
/// two first columns mix (`[c X₀ + s X₁, −s X₀ + c X₁, X₂]`), else Rodrigues
/// `X + s X[a]× + (1 − c) X[a]×²`.
#[inline(always)]
fn rotate_cols<T: Scalar>(jc: &JointConst, x: &Matrix3<T>, s: T, c: T) -> Matrix3<T> {
    match jc.motion {
        JointMotion::RevoluteZ => {
            let mut r = *x;
            for i in 0..3 {
                let (x0, x1) = (x[(i, 0)], x[(i, 1)]);
                r[(i, 0)] = c * x0 + s * x1;
                r[(i, 1)] = c * x1 - s * x0;
            }
            r
        }
        _ => {
            let k = crate::spatial::skew(&jc.axis);
            let k2 = k * k;
            let omc = T::one() - c;
            let rj = Matrix3::from_fn(|i, j| {
                let d = if i == j { 1.0 } else { 0.0 };
                s * k[(i, j)] + omc * k2[(i, j)] + d
            });
            mm3(x, &rj)
        }
    }
}

/// The joint's placement in its parent at `q`: `pMi = (R_P·R_J(q), p_P)` (revolute) or
/// `(R_P, p_P + R_P a q)` (prismatic), by mixed products.
#[inline(always)]
pub(crate) fn joint_placement<T: Scalar>(jc: &JointConst, s: T, c: T) -> SE3<T> {
    let p = &jc.placement;
    let t = p.translation.map(T::from);
    match jc.motion {
        JointMotion::RevoluteZ => {
            let r = Matrix3::from_fn(|i, j| match j {
                0 => s * p.rotation[(i, 1)] + c * p.rotation[(i, 0)],
                1 => c * p.rotation[(i, 1)] - s * p.rotation[(i, 0)],
                _ => T::from(p.rotation[(i, 2)]),
            });
            SE3::new(r, t)
        }
        JointMotion::Revolute => {
            let omc = T::one() - c;
            let r = Matrix3::from_fn(|i, j| {
                s * jc.rp_k[(i, j)] + omc * jc.rp_k2[(i, j)] + p.rotation[(i, j)]
            });
            SE3::new(r, t)
        }
        JointMotion::Prismatic => SE3::new(
            p.rotation.map(T::from),
            Vector3::from_fn(|i, _| s * jc.rp_a[i] + p.translation[i]),
        ),
    }
}

/// `oMp · pMi(q)` with the constant placement applied by mixed products first:
/// `((oR_p R_P) R_J(q), oR_p p_P + o_p)`.
#[inline(always)]
pub(crate) fn compose_joint<T: Scalar>(o_m_p: &SE3<T>, jc: &JointConst, s: T, c: T) -> SE3<T> {
    let p = &jc.placement;
    let x = mm3(&o_m_p.rotation, &p.rotation);
    let mut t = mv3(&o_m_p.rotation, &p.translation) + o_m_p.translation;
    let r = match jc.motion {
        JointMotion::Prismatic => {
            t += mv3(&x, &jc.axis) * s;
            x
        }
        _ => rotate_cols(jc, &x, s, c),
    };
    SE3::new(r, t)
}

/// `oMb · bMf` for a constant `bMf`.
#[inline(always)]
pub(crate) fn compose_const<T: Scalar>(o_m_b: &SE3<T>, b_m_f: &SE3<f64>) -> SE3<T> {
    SE3::new(
        mm3(&o_m_b.rotation, &b_m_f.rotation),
        mv3(&o_m_b.rotation, &b_m_f.translation) + o_m_b.translation,
    )
}

/// World direction of the joint axis, `oR_i a` (the third column for `z` joints).
#[inline(always)]
pub(crate) fn world_axis<T: Scalar>(jc: &JointConst, o_r_i: &Matrix3<T>) -> Vector3<T> {
    match jc.motion {
        JointMotion::RevoluteZ => Vector3::new(o_r_i[(0, 2)], o_r_i[(1, 2)], o_r_i[(2, 2)]),
        _ => mv3(o_r_i, &jc.axis),
    }
}

/// `t·m` component by component (inlined into the dual-number kernels, unlike nalgebra's
/// generic scalar product).
#[inline(always)]
pub(crate) fn scale6<P: Scalar, A: Lane<P>>(m: &Vector6<A>, t: P) -> Vector6<A> {
    Vector6::new(m[0] * t, m[1] * t, m[2] * t, m[3] * t, m[4] * t, m[5] * t)
}

/// `x += y` component by component.
#[inline(always)]
pub(crate) fn add6<T: LaneOps>(x: &mut Vector6<T>, y: &Vector6<T>) {
    for i in 0..6 {
        x[i] += y[i];
    }
}

/// `x·y` for spatial vectors.
#[inline(always)]
pub(crate) fn dot6<P: Scalar, A: Lane<P>>(x: &Vector6<A>, y: &Vector6<P>) -> A {
    (1..6).fold(x[0] * y[0], |acc, i| acc.add_mul_p(x[i], y[i]))
}

/// `a × b` for `a` of the adjoint type `A` and `b` of the primal type `P`.
#[inline(always)]
fn cross_ap<P: Scalar, A: Lane<P>>(a: &Vector3<A>, b: &Vector3<P>) -> Vector3<A> {
    Vector3::new(
        (a[1] * b[2]).add_mul_p(a[2], -b[1]),
        (a[2] * b[0]).add_mul_p(a[0], -b[2]),
        (a[0] * b[1]).add_mul_p(a[1], -b[0]),
    )
}

/// Spatial motion cross product `m ×ₘ v = [ω_m × v_l + m_l × ω_v; ω_m × ω_v]` with `m` of the
/// adjoint type and `v` of the primal type.
#[inline(always)]
pub(crate) fn motion_cross_ap<P: Scalar, A: Lane<P>>(m: &Vector6<A>, v: &Vector6<P>) -> Vector6<A> {
    let (ml, mw) = (lin(m), ang(m));
    let (vl, vw) = (lin(v), ang(v));
    stack(
        &(cross_ap(&mw, &vl) + cross_ap(&ml, &vw)),
        &cross_ap(&mw, &vw),
    )
}

/// Spatial force cross product `m ×* f = [ω × f; ω × n + v × f]` with the motion `m` of the
/// adjoint type and the force `f` of the primal type.
#[inline(always)]
pub(crate) fn force_cross_ap<P: Scalar, A: Lane<P>>(m: &Vector6<A>, f: &Vector6<P>) -> Vector6<A> {
    let (ml, mw) = (lin(m), ang(m));
    let (fl, n) = (lin(f), ang(f));
    stack(
        &cross_ap(&mw, &fl),
        &(cross_ap(&mw, &n) + cross_ap(&ml, &fl)),
    )
}

/// Spatial force cross product `v ×* f` with the motion `v` of the primal type and the force
/// `f` of the adjoint type (`= −f̃ᵀ…`, written out: `[ω × f; ω × n + v × f]`).
#[inline(always)]
pub(crate) fn force_cross_pa<P: Scalar, A: Lane<P>>(v: &Vector6<P>, f: &Vector6<A>) -> Vector6<A> {
    let (vl, w) = (lin(v), ang(v));
    let (fl, n) = (lin(f), ang(f));
    // a × b = −(b × a).
    let c = |x: &Vector3<P>, y: &Vector3<A>| -cross_ap(y, x);
    stack(&c(&w, &fl), &(c(&w, &n) + c(&vl, &fl)))
}

#[inline(always)]
fn scale3<P: Scalar, A: Lane<P>>(m: &Vector3<A>, t: P) -> Vector3<A> {
    Vector3::new(m[0] * t, m[1] * t, m[2] * t)
}
