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

/// Linear (first three) components of a spatial vector.
#[inline]
pub fn lin<T: RealField + Copy>(m: &Vector6<T>) -> Vector3<T> {
    Vector3::new(m[0], m[1], m[2])
}

/// Angular (last three) components of a spatial vector.
#[inline]
pub fn ang<T: RealField + Copy>(m: &Vector6<T>) -> Vector3<T> {
    Vector3::new(m[3], m[4], m[5])
}

/// Stacks `[l; a]` into a spatial vector.
#[inline]
pub fn stack<T: RealField + Copy>(l: &Vector3<T>, a: &Vector3<T>) -> Vector6<T> {
    Vector6::new(l.x, l.y, l.z, a.x, a.y, a.z)
}

/// Spatial motion cross product `v ×ₘ m = [ω×m_v + v×m_ω; ω×m_ω]` (Featherstone eq. 2.31).
#[inline]
pub fn motion_cross<T: RealField + Copy>(v: &Vector6<T>, m: &Vector6<T>) -> Vector6<T> {
    let (vl, w) = (lin(v), ang(v));
    let (ml, mw) = (lin(m), ang(m));
    stack(&(w.cross(&ml) + vl.cross(&mw)), &w.cross(&mw))
}

/// Spatial force cross product `v ×* f = [ω×f; ω×n + v×f]` (Featherstone eq. 2.32).
#[inline]
pub fn force_cross<T: RealField + Copy>(v: &Vector6<T>, f: &Vector6<T>) -> Vector6<T> {
    let (vl, w) = (lin(v), ang(v));
    let (fl, n) = (lin(f), ang(f));
    stack(&w.cross(&fl), &(w.cross(&n) + vl.cross(&fl)))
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
            rotation: self.rotation * other.rotation,
            translation: self.rotation * other.translation + self.translation,
        }
    }

    /// Inverse `bMa = (Rᵀ, −Rᵀp)`.
    #[inline]
    pub fn inverse(&self) -> Self {
        let rt = self.rotation.transpose();
        Self {
            rotation: rt,
            translation: -(rt * self.translation),
        }
    }

    /// Maps a point of `b` into `a`: `R x + p`.
    #[inline]
    pub fn transform_point(&self, x: &Vector3<T>) -> Vector3<T> {
        self.rotation * x + self.translation
    }

    /// Motion from `b` to `a` coordinates (`ᵃXᵦ m`): `[R v + p × (R ω); R ω]`.
    #[inline]
    pub fn act_motion(&self, m: &Vector6<T>) -> Vector6<T> {
        let w = self.rotation * ang(m);
        let v = self.rotation * lin(m) + self.translation.cross(&w);
        stack(&v, &w)
    }

    /// Motion from `a` to `b` coordinates (`ᵇXₐ m`): `[Rᵀ(v − p × ω); Rᵀ ω]`.
    #[inline]
    pub fn act_inv_motion(&self, m: &Vector6<T>) -> Vector6<T> {
        let (v, w) = (lin(m), ang(m));
        let rt = self.rotation.transpose();
        stack(&(rt * (v - self.translation.cross(&w))), &(rt * w))
    }

    /// Force from `b` to `a` coordinates (`ᵃXᵦ* f`): `[R f; R n + p × (R f)]`.
    #[inline]
    pub fn act_force(&self, f: &Vector6<T>) -> Vector6<T> {
        let fl = self.rotation * lin(f);
        let n = self.rotation * ang(f) + self.translation.cross(&fl);
        stack(&fl, &n)
    }

    /// Force from `a` to `b` coordinates (`ᵇXₐ* f`): `[Rᵀ f; Rᵀ(n − p × f)]`.
    #[inline]
    pub fn act_inv_force(&self, f: &Vector6<T>) -> Vector6<T> {
        let (fl, n) = (lin(f), ang(f));
        let rt = self.rotation.transpose();
        stack(&(rt * fl), &(rt * (n - self.translation.cross(&fl))))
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
        let a1 = r * a * rt;
        let b1 = r * b * rt;
        let c1 = r * c * rt;
        let p = skew(&self.translation);
        let b2 = b1 - a1 * p;
        let c2 = c1 + p * b2 - b1.transpose() * p;
        let mut out = Matrix6::zeros();
        out.fixed_view_mut::<3, 3>(0, 0).copy_from(&a1);
        out.fixed_view_mut::<3, 3>(0, 3).copy_from(&b2);
        out.fixed_view_mut::<3, 3>(3, 0).copy_from(&b2.transpose());
        out.fixed_view_mut::<3, 3>(3, 3).copy_from(&c2);
        out
    }
}

/// Rotation matrix of angle `theta` about the unit axis `axis` (Rodrigues' formula):
/// `R = 1 + sin θ [a]× + (1 − cos θ)[a]×²`.
#[inline]
pub fn axis_angle<T: RealField + Copy>(axis: &Vector3<T>, theta: T) -> Matrix3<T> {
    let (s, c) = theta.sin_cos();
    let k = skew(axis);
    Matrix3::identity() + k * s + (k * k) * (T::one() - c)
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
        let full = xf * inertia * xf.transpose();
        assert!((m.act_inertia(&inertia) - full).norm() < 1e-13);
        // Power is frame invariant: (X* f)·(X m) = f·m.
        assert!((m.act_force(&v).dot(&m.act_motion(&v)) - v.dot(&v)).abs() < 1e-13);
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
