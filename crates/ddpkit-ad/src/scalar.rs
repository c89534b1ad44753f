//! The scalar abstraction every model is written against.

use std::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Sub, SubAssign};

/// Whether this build fuses the multiply-adds of [`Scalar::add_mul`], [`Scalar::add_mul_t`]
/// and [`DenseDual`](crate::DenseDual)'s product into one `f64::mul_add` each (one rounding
/// instead of two): true where the target has an FMA instruction the compiler may use, that is
/// x86-64 built with the `fma` target feature (this workspace's `.cargo/config.toml`) and
/// aarch64. Elsewhere `f64::mul_add` would be a C library call, so the separate multiply and
/// add are used.
pub const FUSED_MUL_ADD: bool = cfg!(any(target_feature = "fma", target_arch = "aarch64"));

/// A real scalar that dynamics and costs are written over: `f64` for evaluation, or one of
/// num-dual's dual numbers ([`num_dual::Dual64`], [`num_dual::HyperDual64`], …) or this crate's
/// [`DenseDual`](crate::DenseDual) for derivatives.
///
/// It is [`nalgebra::RealField`] (so generic spatial algebra works, and `x.sin()`, `x.sqrt()`, …
/// come from there) plus mixed arithmetic with `f64` constants (`x * 2.0`, `x + 1.0`) and
/// `T::from(c)` for constants. Implemented for `f64`, num-dual's dual numbers and this crate's
/// [`DenseDual`](crate::DenseDual).
pub trait Scalar:
    nalgebra::RealField
    + Copy
    + Send
    + Sync
    + From<f64>
    + Add<f64, Output = Self>
    + Sub<f64, Output = Self>
    + Mul<f64, Output = Self>
    + Div<f64, Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + DivAssign
{
    /// The real (value) part, discarding derivative parts.
    fn re(&self) -> f64;

    /// `self + x·c` for a constant `c`. The default is the multiply and the add; `f64` and
    /// [`DenseDual`](crate::DenseDual) fuse them per component where [`FUSED_MUL_ADD`].
    #[inline(always)]
    fn add_mul(self, x: Self, c: f64) -> Self {
        self + x * c
    }

    /// `self + x·y`. The default is the product and the add; `f64` and
    /// [`DenseDual`](crate::DenseDual) fuse them where [`FUSED_MUL_ADD`].
    #[inline(always)]
    fn add_mul_t(self, x: Self, y: Self) -> Self {
        self + x * y
    }
}

impl Scalar for f64 {
    #[inline]
    fn re(&self) -> f64 {
        *self
    }
    #[inline(always)]
    fn add_mul(self, x: f64, c: f64) -> f64 {
        if FUSED_MUL_ADD {
            x.mul_add(c, self)
        } else {
            self + x * c
        }
    }
    #[inline(always)]
    fn add_mul_t(self, x: f64, y: f64) -> f64 {
        self.add_mul(x, y)
    }
}

impl Scalar for num_dual::Dual64 {
    #[inline]
    fn re(&self) -> f64 {
        self.re
    }
}

impl Scalar for num_dual::HyperDual64 {
    #[inline]
    fn re(&self) -> f64 {
        self.re
    }
}

impl<const N: usize> Scalar for num_dual::DualSVec64<N> {
    #[inline]
    fn re(&self) -> f64 {
        self.re
    }
}

impl<const M: usize, const N: usize> Scalar for num_dual::HyperDualSVec64<M, N> {
    #[inline]
    fn re(&self) -> f64 {
        self.re
    }
}

impl<const N: usize> Scalar for num_dual::Dual2SVec64<N> {
    #[inline]
    fn re(&self) -> f64 {
        self.re
    }
}
