//! The adjoint side of the spatial helpers: what the reverse (adjoint) sweeps need of a
//! scalar, and a pure lane vector for sweeps that carry several weight vectors at once.

use std::ops::{Add, AddAssign, Mul, Neg, Sub, SubAssign};

use num_traits::Zero;

/// A vector space over `f64` ([`LaneOps`]) whose elements can also be scaled by the forward
/// pass's scalar `P`: all the adjoint sweep of RNEA does with its adjoints (sums, differences,
/// negation, products with model constants and with forward values). Every
/// [`Scalar`](ddpkit_ad::Scalar) is a `Lane` of itself (so the helpers keep running on `f64`
/// and dual numbers, `f64` being `Lane<f64>`), and [`Lanes`] is a `Lane<f64>` without a real
/// part. The products that are summed go through `add_mul`/`add_mul_p`, fused into one
/// multiply-add per lane where `ddpkit_ad::FUSED_MUL_ADD`.
pub(crate) trait Lane<P = f64>: LaneOps + Mul<P, Output = Self> {
    /// `self + x·p` for a forward value `p` (fused per lane where `ddpkit_ad::FUSED_MUL_ADD`).
    fn add_mul_p(self, x: Self, p: P) -> Self;
}

impl<T: ddpkit_ad::Scalar> Lane<T> for T {
    #[inline(always)]
    fn add_mul_p(self, x: Self, p: T) -> Self {
        ddpkit_ad::Scalar::add_mul_t(self, x, p)
    }
}

impl<const N: usize> Lane<f64> for Lanes<N> {
    #[inline(always)]
    fn add_mul_p(self, x: Self, p: f64) -> Self {
        self.add_mul(x, p)
    }
}

/// What [`Lane`] asks of a type for every forward scalar: the vector-space operations and the
/// product with `f64` model constants, plus `self + x·c` fused where the build allows.
pub(crate) trait LaneOps:
    nalgebra::Scalar
    + Copy
    + Zero
    + Add<Output = Self>
    + Sub<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + Mul<f64, Output = Self>
{
    /// `self + x·c` for a model constant `c` (fused per lane where `ddpkit_ad::FUSED_MUL_ADD`).
    fn add_mul(self, x: Self, c: f64) -> Self;
}

impl<T: ddpkit_ad::Scalar> LaneOps for T {
    #[inline(always)]
    fn add_mul(self, x: Self, c: f64) -> Self {
        ddpkit_ad::Scalar::add_mul(self, x, c)
    }
}

impl<const N: usize> LaneOps for Lanes<N> {
    #[inline(always)]
    fn add_mul(mut self, x: Self, c: f64) -> Self {
        for (a, b) in self.0.iter_mut().zip(&x.0) {
            *a = if ddpkit_ad::FUSED_MUL_ADD {
                b.mul_add(c, *a)
            } else {
                *a + *b * c
            };
        }
        self
    }
}

/// `N` independent `f64` lanes, operated on lane by lane: the adjoint of a sweep seeded with
/// `N` weight vectors `ν = e_k` at once (lane `l` is the adjoint for weight vector `l`).
///
/// Unlike a dual number it has no real part: in a reverse sweep with `f64` forward values the
/// real part of a dual adjoint is always 0 and only costs arithmetic and memory (a
/// `DenseDual<8>` is 96 bytes, `Lanes<8>` 64: one cache line, the type being 64-byte aligned;
/// smaller `N` are padded to 64 bytes).
#[derive(Clone, Copy, PartialEq, Debug)]
#[repr(C, align(64))]
pub(crate) struct Lanes<const N: usize>(pub [f64; N]);

impl<const N: usize> Lanes<N> {
    /// The unit vector `e_j` (all lanes 0 when `j ≥ N`).
    #[inline]
    pub(crate) fn unit(j: usize) -> Self {
        let mut l = [0.0; N];
        if j < N {
            l[j] = 1.0;
        }
        Self(l)
    }
}

impl<const N: usize> Zero for Lanes<N> {
    #[inline(always)]
    fn zero() -> Self {
        Self([0.0; N])
    }
    #[inline]
    fn is_zero(&self) -> bool {
        self.0.iter().all(|x| *x == 0.0)
    }
}

impl<const N: usize> Add for Lanes<N> {
    type Output = Self;
    #[inline(always)]
    fn add(mut self, rhs: Self) -> Self {
        self += rhs;
        self
    }
}

impl<const N: usize> Sub for Lanes<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(mut self, rhs: Self) -> Self {
        self -= rhs;
        self
    }
}

impl<const N: usize> AddAssign for Lanes<N> {
    #[inline(always)]
    fn add_assign(&mut self, rhs: Self) {
        for (a, b) in self.0.iter_mut().zip(&rhs.0) {
            *a += *b;
        }
    }
}

impl<const N: usize> SubAssign for Lanes<N> {
    #[inline(always)]
    fn sub_assign(&mut self, rhs: Self) {
        for (a, b) in self.0.iter_mut().zip(&rhs.0) {
            *a -= *b;
        }
    }
}

impl<const N: usize> Neg for Lanes<N> {
    type Output = Self;
    #[inline(always)]
    fn neg(mut self) -> Self {
        for a in &mut self.0 {
            *a = -*a;
        }
        self
    }
}

impl<const N: usize> Mul<f64> for Lanes<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(mut self, rhs: f64) -> Self {
        for a in &mut self.0 {
            *a *= rhs;
        }
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lane_arithmetic_is_lane_by_lane() {
        let a = Lanes([1.0, -2.0, 3.5, 0.25]);
        let b = Lanes([0.5, 4.0, -1.0, 8.0]);
        assert_eq!((a + b).0, [1.5, 2.0, 2.5, 8.25]);
        assert_eq!((a - b).0, [0.5, -6.0, 4.5, -7.75]);
        assert_eq!((-a).0, [-1.0, 2.0, -3.5, -0.25]);
        assert_eq!((a * 2.0).0, [2.0, -4.0, 7.0, 0.5]);
        assert_eq!(Lanes::<4>::unit(2).0, [0.0, 0.0, 1.0, 0.0]);
        assert_eq!(Lanes::<4>::unit(9).0, [0.0; 4]);
        assert!(Lanes::<4>::zero().is_zero() && !a.is_zero());
        let mut c = a;
        c += b;
        assert_eq!(c.0, (a + b).0);
        c -= b;
        assert_eq!(c.0, a.0);
        assert_eq!(std::mem::size_of::<Lanes<8>>(), 64);
    }

    /// `add_mul` and `add_mul_p` on `Lanes` and, through the blanket impls, on `f64`: fused
    /// exactly where `FUSED_MUL_ADD` (lane 0's `(1 + 2⁻³⁰)(1 − 2⁻³⁰) − 1` is `−2⁻⁶⁰` fused and 0
    /// with the product rounded first), lane by lane otherwise.
    #[test]
    fn multiply_adds_fused_exactly_when_the_build_allows() {
        let h = 2f64.powi(-30);
        let (c, fused) = (1.0 - h, -h * h);
        let s = Lanes([-1.0, 0.5, 3.0, -2.0]);
        let x = Lanes([1.0 + h, 1.0 / 3.0, -0.7, 1e-3]);
        for r in [LaneOps::add_mul(s, x, c), Lane::add_mul_p(s, x, c)] {
            for j in 0..4 {
                let want = if ddpkit_ad::FUSED_MUL_ADD {
                    x.0[j].mul_add(c, s.0[j])
                } else {
                    s.0[j] + x.0[j] * c
                };
                assert_eq!(r.0[j].to_bits(), want.to_bits(), "lane {j}");
            }
            let lane0 = if ddpkit_ad::FUSED_MUL_ADD { fused } else { 0.0 };
            assert_eq!(r.0[0], lane0);
        }
        let f = <f64 as Lane<f64>>::add_mul_p(-1.0, 1.0 + h, c);
        assert_eq!(f, if ddpkit_ad::FUSED_MUL_ADD { fused } else { 0.0 });
        assert_eq!(LaneOps::add_mul(-1.0_f64, 1.0 + h, c), f);
    }
}
