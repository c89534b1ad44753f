//! Spatial (6-D) algebra after Featherstone, in Pinocchio conventions.
//!
//! * A **motion** vector (spatial velocity / acceleration / joint axis) is a
//!   [`Vector6`] `m = [v; ω]` — **linear part first, angular part second** — expressed in
//!   the coordinates of some body frame, with the linear part being the velocity of the
//!   point at that frame's origin.
//! * A **force** vector is `f = [f; n]` — force first, moment (about the frame origin)
//!   second.
//! * A rigid transform [`SE3`] `aMb = (R, p)` maps coordinates of frame `b` into frame
//!   `a`: `x_a = R x_b + p`.
//! * A spatial inertia is the 6×6 matrix `I` with `f = I m`:
//!   `I = [[m·1, −m[c]×], [m[c]×, I_c − m[c]×[c]×]]` for mass `m`, centre of mass `c` and
//!   rotational inertia `I_c` about the centre of mass.
//!
//! All functions are generic over `T: RealField + Copy` and allocation-free.

use nalgebra::{Matrix3, Matrix6, RealField, Vector3, Vector6};

/// Skew-symmetric cross-product matrix: `[a]× b = a × b`.
#[inline]
pub fn skew<T: RealField + Copy>(a: &Vector3<T>) -> Matrix3<T> {
    let z = T::zero();
    Matrix3::new(z, -a.z, a.y, a.z, z, -a.x, -a.y, a.x, z)
}

// Explicit small products: nalgebra's generic fixed-size products go through its gemv/gemm
// kernels (`y = a·x·c + β·y`, three multiplications per term and transposes copied), which
// is cheap for `f64` but costs several times the necessary work on wide dual numbers.

/// `m·x` for a 3×3 matrix (`x` may be of another scalar type `P` that `T` multiplies, e.g. an
/// `f64` constant with a dual-number matrix).
#[inline(always)]
pub fn mv3<T, P>(m: &Matrix3<T>, x: &Vector3<P>) -> Vector3<T>
where
    T: RealField + Copy + std::ops::Mul<P, Output = T>,
    P: nalgebra::Scalar + Copy,
{
    Vector3::new(
        m[(0, 0)] * x[0] + m[(0, 1)] * x[1] + m[(0, 2)] * x[2],
        m[(1, 0)] * x[0] + m[(1, 1)] * x[1] + m[(1, 2)] * x[2],
        m[(2, 0)] * x[0] + m[(2, 1)] * x[1] + m[(2, 2)] * x[2],
    )
}

/// `mᵀ·x` for a 3×3 matrix, without forming `mᵀ`.
#[inline(always)]
pub fn mtv3<T: RealField + Copy>(m: &Matrix3<T>, x: &Vector3<T>) -> Vector3<T> {
    Vector3::new(
        m[(0, 0)] * x[0] + m[(1, 0)] * x[1] + m[(2, 0)] * x[2],
        m[(0, 1)] * x[0] + m[(1, 1)] * x[1] + m[(2, 1)] * x[2],
        m[(0, 2)] * x[0] + m[(1, 2)] * x[1] + m[(2, 2)] * x[2],
    )
}

/// `a·b` for 3×3 matrices (`b` may be of another scalar type `P` that `T` multiplies).
#[inline(always)]
pub fn mm3<T, P>(a: &Matrix3<T>, b: &Matrix3<P>) -> Matrix3<T>
where
    T: RealField + Copy + std::ops::Mul<P, Output = T>,
    P: nalgebra::Scalar + Copy,
{
    let e =
        |i: usize, j: usize| a[(i, 0)] * b[(0, j)] + a[(i, 1)] * b[(1, j)] + a[(i, 2)] * b[(2, j)];
    Matrix3::new(
        e(0, 0),
        e(0, 1),
        e(0, 2),
        e(1, 0),
        e(1, 1),
        e(1, 2),
        e(2, 0),
        e(2, 1),
        e(2, 2),
    )
}

/// `a × b`.
#[inline(always)]
pub fn cross3<T: RealField + Copy>(a: &Vector3<T>, b: &Vector3<T>) -> Vector3<T> {
    Vector3::new(
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    )
}

/// `m·x` for a 6×6 matrix.
#[inline(always)]
pub fn mv6<T: RealField + Copy>(m: &Matrix6<T>, x: &Vector6<T>) -> Vector6<T> {
    let r = |i: usize| {
        m[(i, 0)] * x[0]
            + m[(i, 1)] * x[1]
            + m[(i, 2)] * x[2]
            + m[(i, 3)] * x[3]
            + m[(i, 4)] * x[4]
            + m[(i, 5)] * x[5]
    };
    Vector6::new(r(0), r(1), r(2), r(3), r(4), r(5))
}

/// `I·x` for a spatial inertia `I` as built by [`spatial_inertia`], skipping its structural
/// zeros (the off-diagonal of the `m·1` block, the diagonals of the `∓m[c]×` blocks): 24 of the
/// 36 products. Equal to the full product for finite `x` (the skipped terms are exact zeros).
#[inline(always)]
pub fn inertia_mul<T: RealField + Copy>(i: &Matrix6<T>, x: &Vector6<T>) -> Vector6<T> {
    Vector6::new(
        i[(0, 0)] * x[0] + i[(0, 4)] * x[4] + i[(0, 5)] * x[5],
        i[(1, 1)] * x[1] + i[(1, 3)] * x[3] + i[(1, 5)] * x[5],
        i[(2, 2)] * x[2] + i[(2, 3)] * x[3] + i[(2, 4)] * x[4],
        i[(3, 1)] * x[1]
            + i[(3, 2)] * x[2]
            + i[(3, 3)] * x[3]
            + i[(3, 4)] * x[4]
            + i[(3, 5)] * x[5],
        i[(4, 0)] * x[0]
            + i[(4, 2)] * x[2]
            + i[(4, 3)] * x[3]
            + i[(4, 4)] * x[4]
            + i[(4, 5)] * x[5],
        i[(5, 0)] * x[0]
            + i[(5, 1)] * x[1]
            + i[(5, 3)] * x[3]
            + i[(5, 4)] * x[4]
            + i[(5, 5)] * x[5],
    )
}

/// Linear (first three) components of a spatial vector.
#[inline(always)]
pub fn lin<T: nalgebra::Scalar + Copy>(m: &Vector6<T>) -> Vector3<T> {
    Vector3::new(m[0], m[1], m[2])
}

/// Angular (last three) components of a spatial vector.
#[inline(always)]
pub fn ang<T: nalgebra::Scalar + Copy>(m: &Vector6<T>) -> Vector3<T> {
    Vector3::new(m[3], m[4], m[5])
}

/// Stacks `[l; a]` into a spatial vector.
#[inline(always)]
pub fn stack<T: nalgebra::Scalar + Copy>(l: &Vector3<T>, a: &Vector3<T>) -> Vector6<T> {
    Vector6::new(l.x, l.y, l.z, a.x, a.y, a.z)
}

/// Spatial motion cross product `v ×ₘ m = [ω×m_v + v×m_ω; ω×m_ω]` (Featherstone eq. 2.31).
#[inline(always)]
pub fn motion_cross<T: RealField + Copy>(v: &Vector6<T>, m: &Vector6<T>) -> Vector6<T> {
    let (vl, w) = (lin(v), ang(v));
    let (ml, mw) = (lin(m), ang(m));
    stack(&(cross3(&w, &ml) + cross3(&vl, &mw)), &cross3(&w, &mw))
}

/// Spatial force cross product `v ×* f = [ω×f; ω×n + v×f]` (Featherstone eq. 2.32).
#[inline(always)]
pub fn force_cross<T: RealField + Copy>(v: &Vector6<T>, f: &Vector6<T>) -> Vector6<T> {
    let (vl, w) = (lin(v), ang(v));
    let (fl, n) = (lin(f), ang(f));
    stack(&cross3(&w, &fl), &(cross3(&w, &n) + cross3(&vl, &fl)))
}

/// Spatial inertia matrix from mass `m`, centre of mass `c` and rotational inertia `I_c`
/// about the centre of mass: `I = [[m·1, −m[c]×], [m[c]×, I_c − m[c]×[c]×]]`.
pub fn spatial_inertia<T: RealField + Copy>(
    mass: T,
    com: &Vector3<T>,
    inertia_com: &Matrix3<T>,
) -> Matrix6<T> {
    let c = skew(com);
    let mc = c * mass;
    let mut out = Matrix6::zeros();
    out.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(Matrix3::identity() * mass));
    out.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-mc));
    out.fixed_view_mut::<3, 3>(3, 0).copy_from(&mc);
    out.fixed_view_mut::<3, 3>(3, 3)
        .copy_from(&(inertia_com - mc * c));
    out
}

/// Rigid transform `aMb = (R, p)`: `x_a = R x_b + p` (an element of SE(3)).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SE3<T: nalgebra::Scalar> {
    /// Rotation `R` (columns: axes of `b` in `a` coordinates).
    pub rotation: Matrix3<T>,
    /// Translation `p`: origin of `b` in `a` coordinates.
    pub translation: Vector3<T>,
}

impl<T: RealField + Copy> SE3<T> {
    /// The identity transform.
    #[inline]
    pub fn identity() -> Self {
        Self {
            rotation: Matrix3::identity(),
            translation: Vector3::zeros(),
        }
    }

    /// Builds a transform from rotation and translation.
    #[inline]
    pub fn new(rotation: Matrix3<T>, translation: Vector3<T>) -> Self {
        Self {
            rotation,
            translation,
        }
    }

    /// Converts an `f64` transform to scalar `T` (`T::from_subset` on every entry).
    pub fn from_f64(m: &SE3<f64>) -> Self {
        Self {
            rotation: m.rotation.cast::<T>(),
            translation: m.translation.cast::<T>(),
        }
    }

    /// Composition `aMc = aMb · bMc = (R_ab R_bc, R_ab p_bc + p_ab)`.
    #[inline]
    pub fn compose(&self, other: &Self) -> Self {
        Self {
            rotation: mm3(&self.rotation, &other.rotation),
            translation: mv3(&self.rotation, &other.translation) + self.translation,
        }
    }

    /// Inverse `bMa = (Rᵀ, −Rᵀp)`.
    #[inline]
    pub fn inverse(&self) -> Self {
        Self {
            rotation: self.rotation.transpose(),
            translation: -mtv3(&self.rotation, &self.translation),
        }
    }

    /// Maps a point of `b` into `a`: `R x + p`.
    #[inline]
    pub fn transform_point(&self, x: &Vector3<T>) -> Vector3<T> {
        mv3(&self.rotation, x) + self.translation
    }

    /// Motion from `b` to `a` coordinates (`ᵃXᵦ m`): `[R v + p × (R ω); R ω]`.
    #[inline]
    pub fn act_motion(&self, m: &Vector6<T>) -> Vector6<T> {
        let w = mv3(&self.rotation, &ang(m));
        let v = mv3(&self.rotation, &lin(m)) + cross3(&self.translation, &w);
        stack(&v, &w)
    }

    /// Motion from `a` to `b` coordinates (`ᵇXₐ m`): `[Rᵀ(v − p × ω); Rᵀ ω]`.
    #[inline]
    pub fn act_inv_motion(&self, m: &Vector6<T>) -> Vector6<T> {
        let (v, w) = (lin(m), ang(m));
        let r = &self.rotation;
        stack(&mtv3(r, &(v - cross3(&self.translation, &w))), &mtv3(r, &w))
    }

    /// Force from `b` to `a` coordinates (`ᵃXᵦ* f`): `[R f; R n + p × (R f)]`.
    #[inline]
    pub fn act_force(&self, f: &Vector6<T>) -> Vector6<T> {
        let fl = mv3(&self.rotation, &lin(f));
        let n = mv3(&self.rotation, &ang(f)) + cross3(&self.translation, &fl);
        stack(&fl, &n)
    }

    /// Force from `a` to `b` coordinates (`ᵇXₐ* f`): `[Rᵀ f; Rᵀ(n − p × f)]`.
    #[inline]
    pub fn act_inv_force(&self, f: &Vector6<T>) -> Vector6<T> {
        let (fl, n) = (lin(f), ang(f));
        let r = &self.rotation;
        stack(
            &mtv3(r, &fl),
            &mtv3(r, &(n - cross3(&self.translation, &fl))),
        )
    }

    /// Spatial inertia from `b` to `a` coordinates: `I_a = ᵃXᵦ* I_b ᵇXₐ`
    /// (Featherstone eq. 2.66), computed blockwise with 3×3 products.
    ///
    /// With `I_b = [[A, B], [Bᵀ, C]]`, `A' = RARᵀ`, `B' = RBRᵀ`, `C' = RCRᵀ`, `P = [p]×`:
    /// `I_a = [[A', B' − A'P], [(B' − A'P)ᵀ, C' + P(B' − A'P) − B'ᵀP]]`.
    pub fn act_inertia(&self, i: &Matrix6<T>) -> Matrix6<T> {
        let r = &self.rotation;
        let rt = r.transpose();
        let a: Matrix3<T> = i.fixed_view::<3, 3>(0, 0).into_owned();
        let b: Matrix3<T> = i.fixed_view::<3, 3>(0, 3).into_owned();
        let c: Matrix3<T> = i.fixed_view::<3, 3>(3, 3).into_owned();
        let a1 = mm3(&mm3(r, &a), &rt);
        let b1 = mm3(&mm3(r, &b), &rt);
        let c1 = mm3(&mm3(r, &c), &rt);
        let p = skew(&self.translation);
        let b2 = b1 - mm3(&a1, &p);
        let c2 = c1 + mm3(&p, &b2) - mm3(&b1.transpose(), &p);
        let mut out = Matrix6::zeros();
        for col in 0..3 {
            for row in 0..3 {
                out[(row, col)] = a1[(row, col)];
                out[(row, col + 3)] = b2[(row, col)];
                out[(row + 3, col)] = b2[(col, row)];
                out[(row + 3, col + 3)] = c2[(row, col)];
            }
        }
        out
    }

    /// [`act_inertia`](Self::act_inertia) for a matrix with the structure of a rigid body's
    /// spatial inertia, `I = [[m·1, −[h]×], [[h]×, C]]` with `h = m·c` and `C = Cᵀ` (any
    /// composite of rigid bodies, and any tangent of such a family: `m = 0` there), in about a
    /// third of the multiplications.
    ///
    /// Only `m = I₀₀`, `h` (from the lower-left block) and the lower triangle of `C` are read.
    /// With `r = R h`: `m' = m`, `h' = r + m p`, and
    /// `C' = R C Rᵀ + (2 p·r + m p·p) 1 − (r pᵀ + p rᵀ) − m p pᵀ`
    /// (the blocks of `act_inertia` with `[a]×[b]× = b aᵀ − (a·b) 1`).
    pub fn act_rigid_inertia(&self, i: &Matrix6<T>) -> Matrix6<T> {
        debug_assert!(
            has_rigid_inertia_structure(i),
            "act_rigid_inertia: not of the form [[m·1, −[h]×], [[h]×, C]]: {i}"
        );
        let r = &self.rotation;
        let p = &self.translation;
        let m = i[(0, 0)];
        let h = Vector3::new(i[(5, 1)], i[(3, 2)], i[(4, 0)]);
        // C, symmetric, from its lower triangle.
        let c = |a: usize, b: usize| {
            if a >= b {
                i[(3 + a, 3 + b)]
            } else {
                i[(3 + b, 3 + a)]
            }
        };
        let rh = mv3(r, &h);
        let hn = rh + p * m;
        // T = R C, then the lower triangle of T Rᵀ.
        let mut t = Matrix3::zeros();
        for a in 0..3 {
            for b in 0..3 {
                t[(a, b)] = r[(a, 0)] * c(0, b) + r[(a, 1)] * c(1, b) + r[(a, 2)] * c(2, b);
            }
        }
        let pr = p.dot(&rh);
        let diag = (pr + pr) + p.dot(p) * m;
        let mut out = Matrix6::zeros();
        for a in 0..3 {
            for b in 0..=a {
                let mut e = t[(a, 0)] * r[(b, 0)] + t[(a, 1)] * r[(b, 1)] + t[(a, 2)] * r[(b, 2)]
                    - (rh[a] * p[b] + p[a] * rh[b])
                    - p[a] * p[b] * m;
                if a == b {
                    e += diag;
                }
                out[(3 + a, 3 + b)] = e;
                out[(3 + b, 3 + a)] = e;
            }
            out[(a, a)] = m;
        }
        // Off-diagonal blocks: [h']× below, −[h']× above.
        let hx = skew(&hn);
        for a in 0..3 {
            for b in 0..3 {
                out[(3 + a, b)] = hx[(a, b)];
                out[(a, 3 + b)] = -hx[(a, b)];
            }
        }
        out
    }
}

/// Whether `i` has, to 1e-9 relative to its largest entry, the structure
/// [`SE3::act_rigid_inertia`] assumes: symmetric, upper-left block `m·1`, off-diagonal blocks
/// skew-symmetric. A matrix with a non-finite entry passes (there is no structure to check;
/// the transform propagates the non-finite values, which the callers report as errors, as for
/// the hostile-URDF tests).
fn has_rigid_inertia_structure<T: RealField + Copy>(i: &Matrix6<T>) -> bool {
    if !i.iter().all(|x| x.is_finite()) {
        return true;
    }
    let scale = i.iter().fold(T::one(), |a, &b| a.max(b.abs()));
    let tol = scale * nalgebra::convert::<f64, T>(1e-9);
    let near = |a: T, b: T| (a - b).abs() <= tol;
    let m = i[(0, 0)];
    (0..6).all(|a| (0..6).all(|b| near(i[(a, b)], i[(b, a)])))
        && (0..3).all(|a| {
            (0..3).all(|b| {
                near(i[(a, b)], if a == b { m } else { T::zero() })
                    && near(i[(a, 3 + b)], -i[(b, 3 + a)])
            })
        })
}

/// Rotation matrix of angle `theta` about the unit axis `axis` (Rodrigues' formula):
/// `R = 1 + sin θ [a]× + (1 − cos θ)[a]×²`.
#[inline]
pub fn axis_angle<T: RealField + Copy>(axis: &Vector3<T>, theta: T) -> Matrix3<T> {
    // Rodrigues, I + s·K + (1 − c)·K² with K = [axis]× and K² = a·aᵀ − |a|²·I, entrywise.
    let (s, c) = theta.sin_cos();
    let omc = T::one() - c;
    let (x, y, z) = (axis.x, axis.y, axis.z);
    let n2 = x * x + y * y + z * z;
    let d = |a: T| T::one() + (a * a - n2) * omc;
    let o = |a: T, b: T| a * b * omc;
    Matrix3::new(
        d(x),
        o(x, y) - z * s,
        o(x, z) + y * s,
        o(x, y) + z * s,
        d(y),
        o(y, z) - x * s,
        o(x, z) - y * s,
        o(y, z) + x * s,
        d(z),
    )
}

/// URDF roll-pitch-yaw rotation `R = Rz(yaw) · Ry(pitch) · Rx(roll)`.
pub fn rpy(roll: f64, pitch: f64, yaw: f64) -> Matrix3<f64> {
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let (sy, cy) = yaw.sin_cos();
    let rx = Matrix3::new(1.0, 0.0, 0.0, 0.0, cr, -sr, 0.0, sr, cr);
    let ry = Matrix3::new(cp, 0.0, sp, 0.0, 1.0, 0.0, -sp, 0.0, cp);
    let rz = Matrix3::new(cy, -sy, 0.0, sy, cy, 0.0, 0.0, 0.0, 1.0);
    rz * ry * rx
}

#[cfg(test)]
mod tests {
    use super::*;

    fn motion_matrix(m: &SE3<f64>) -> Matrix6<f64> {
        let mut x = Matrix6::zeros();
        let r = m.rotation;
        x.fixed_view_mut::<3, 3>(0, 0).copy_from(&r);
        x.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(skew(&m.translation) * r));
        x.fixed_view_mut::<3, 3>(3, 3).copy_from(&r);
        x
    }

    fn sample() -> SE3<f64> {
        SE3::new(rpy(0.3, -0.7, 1.9), Vector3::new(0.2, -0.5, 0.9))
    }

    #[test]
    fn transforms_match_matrices() {
        let m = sample();
        let x = motion_matrix(&m);
        let xf = x.try_inverse().unwrap().transpose();
        let v = Vector6::new(0.1, -0.2, 0.3, 0.7, 0.4, -0.9);
        assert!((m.act_motion(&v) - x * v).norm() < 1e-14);
        assert!((m.act_inv_motion(&m.act_motion(&v)) - v).norm() < 1e-14);
        assert!((m.act_force(&v) - xf * v).norm() < 1e-14);
        assert!((m.act_inv_force(&m.act_force(&v)) - v).norm() < 1e-14);
        let inertia = spatial_inertia(
            2.5,
            &Vector3::new(0.1, 0.2, -0.3),
            &Matrix3::new(0.3, 0.01, 0.02, 0.01, 0.4, 0.03, 0.02, 0.03, 0.5),
        );
        assert!((inertia_mul(&inertia, &v) - inertia * v).norm() < 1e-15);
        assert!((mv6(&inertia, &v) - inertia * v).norm() < 1e-15);
        let full = xf * inertia * xf.transpose();
        assert!((m.act_inertia(&inertia) - full).norm() < 1e-13);
        assert!((m.act_rigid_inertia(&inertia) - full).norm() < 1e-13);
        // Power is frame invariant: (X* f)·(X m) = f·m.
        assert!((m.act_force(&v).dot(&m.act_motion(&v)) - v.dot(&v)).abs() < 1e-13);
    }

    /// `act_rigid_inertia` equals the general `act_inertia` on rigid-body inertias, on sums of
    /// them (composites) and on tangents of such families (mass 0, `h` and `C` arbitrary), to
    /// 1e-13, for several transforms.
    #[test]
    fn rigid_inertia_transform_matches_general() {
        let bodies = [
            spatial_inertia(
                2.5,
                &Vector3::new(0.1, 0.2, -0.3),
                &Matrix3::new(0.3, 0.01, 0.02, 0.01, 0.4, 0.03, 0.02, 0.03, 0.5),
            ),
            spatial_inertia(
                0.7,
                &Vector3::new(-0.4, 0.05, 0.6),
                &Matrix3::new(0.02, -0.003, 0.001, -0.003, 0.05, 0.004, 0.001, 0.004, 0.03),
            ),
        ];
        let mut tangent = Matrix6::zeros();
        let hx = skew(&Vector3::new(0.3, -1.2, 0.8));
        tangent.fixed_view_mut::<3, 3>(3, 0).copy_from(&hx);
        tangent.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-hx));
        tangent
            .fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&Matrix3::new(
                0.5, -0.2, 0.1, -0.2, -0.7, 0.3, 0.1, 0.3, 0.9,
            ));
        // Tangents as CRBA forms them, δq (C + Cᵀ) with C = (S ×*) Y, for a revolute axis
        // through the origin, one off the origin and a prismatic axis; S ×* is the matrix
        // [[ω×, 0], [v×, ω×]] of the motion S = (v, ω), written out here independently of
        // `subspace_cross_force`.
        let force_cross = |v: Vector3<f64>, w: Vector3<f64>| {
            let mut x = Matrix6::zeros();
            x.fixed_view_mut::<3, 3>(0, 0).copy_from(&skew(&w));
            x.fixed_view_mut::<3, 3>(3, 0).copy_from(&skew(&v));
            x.fixed_view_mut::<3, 3>(3, 3).copy_from(&skew(&w));
            x
        };
        let composite = bodies[0] + bodies[1];
        let axis = Vector3::new(0.3, -0.5, 0.8).normalize();
        let crba_tangents = [
            force_cross(Vector3::zeros(), axis),
            force_cross(Vector3::new(0.2, 0.1, -0.4).cross(&axis), axis),
            force_cross(axis, Vector3::zeros()),
        ]
        .map(|s| {
            let c = s * composite;
            (c + c.transpose()) * 0.7
        });
        let transforms = [
            sample(),
            SE3::new(rpy(-1.1, 0.4, 2.7), Vector3::new(-0.3, 0.05, 0.4)),
            SE3::new(Matrix3::identity(), Vector3::zeros()),
        ];
        for x in &transforms {
            let cases = [bodies[0], bodies[1], composite, tangent]
                .into_iter()
                .chain(crba_tangents);
            for i in cases {
                assert!(has_rigid_inertia_structure(&i));
                let d = (x.act_rigid_inertia(&i) - x.act_inertia(&i)).norm();
                assert!(d < 1e-13, "difference {d:e}");
            }
        }
    }

    #[test]
    fn rpy_convention() {
        // Pure yaw: x axis goes to (cos, sin, 0).
        let r = rpy(0.0, 0.0, 0.5);
        assert!((r.column(0) - Vector3::new(0.5f64.cos(), 0.5f64.sin(), 0.0)).norm() < 1e-15);
        let r = rpy(0.1, 0.2, 0.3);
        let expect = axis_angle(&Vector3::z(), 0.3)
            * axis_angle(&Vector3::y(), 0.2)
            * axis_angle(&Vector3::x(), 0.1);
        assert!((r - expect).norm() < 1e-15);
    }
}
