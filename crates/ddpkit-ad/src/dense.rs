//! [`DenseDual`]: a first-order dual number with `N` derivative directions stored inline.
//!
//! `x = re + Σⱼ eps[j]·εⱼ` with `εᵢεⱼ = 0`: one pass of a model on `DenseDual<N>` gives `N`
//! directional derivatives at once, with the value computed once and the derivative parts in a
//! plain `[f64; N]` (no `Option`, no heap), so that the per-direction work is a short, easily
//! vectorized loop. It is a full [`nalgebra::RealField`] and a [`Scalar`](crate::Scalar), so the
//! generic models run on it unchanged.
//!
//! Comparisons (`==`, `<`, …, `approx`) look at the real part only, so that a model takes the
//! same branches as in `f64`. The real part of `x / y` is `f64`'s quotient; that of `x / c`
//! with an `f64` constant `c` is `x·(1/c)`, one multiplication, which can differ from `x / c`
//! in the last bit (dividing exactly made `ddp-exact`'s panda-reach iteration 5 % slower,
//! 3.17 against 2.99 ms, session 22); for a subnormal `c`, whose `1/c` overflows, it is
//! `x / c`. `powi` gives `f64::powi`'s value.
//!
//! Where `num_dual`'s formulas fail at points where the function is differentiable, these
//! do not, so the two types can part there: `atan2(y, x)` at `x = 0` (num-dual differentiates
//! `atan(y/x)`: NaN; here the formula `(x·dy − y·dx)/(x² + y²)`, which holds there, scaled
//! by `hypot(x, y)` so that it holds from the subnormal numbers to `f64::MAX`). At the
//! points where a function is not differentiable the derivative parts are a convention, not
//! a derivative: `hypot` and `atan2` at `(0, 0)` give 0 (num-dual: NaN), `sqrt` at 0 gives
//! `±∞`, or NaN in a direction that does not move the argument (num-dual 0.15: NaN in every
//! direction, `√0·(1/0)/2`), and `powf(0, p)` with a moving exponent NaN (`0·ln 0`). Models
//! that can reach such points should not rely on either.
//!
//! Where [`FUSED_MUL_ADD`](crate::FUSED_MUL_ADD) (x86-64 built with FMA, as this workspace's
//! `.cargo/config.toml` does, or aarch64), the product's derivative parts
//! `(ab)' = a'·b + a·b'` are one fused multiply-add per lane (`a'.mul_add(b, a·b')`), and
//! [`Scalar::add_mul`](crate::Scalar::add_mul) / [`add_mul_t`](crate::Scalar::add_mul_t)
//! (`s + x·c`, `s + x·y`) are fused per component; elsewhere they are the separate multiply
//! and add, with one rounding more per lane. The measurements are in docs/benchmarks.md.

use std::fmt;
use std::iter::{Product, Sum};
use std::ops::{
    Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Rem, RemAssign, Sub, SubAssign,
};

use num_traits::{Bounded, FromPrimitive, Num, One, Signed, Zero};

/// A dual number with `N` dense derivative directions: value `re`, derivatives `eps`.
///
/// Layout: `eps` first and the type aligned to 32 bytes, so that the derivative parts start on
/// a 256-bit boundary and no AVX2 load or store of them straddles a cache line (for `N = 8`:
/// 96 bytes instead of 72). On the Panda, in alternated criterion runs: the solver's
/// second-order term per knot 8.99–9.21 → 7.59–8.04 µs, its first-order Jacobian per knot
/// 3.53–3.71 → 3.07–3.38 µs (docs/benchmarks.md).
#[derive(Clone, Copy)]
#[repr(C, align(32))]
pub struct DenseDual<const N: usize> {
    /// The derivative parts, one per direction.
    pub eps: [f64; N],
    /// The real (value) part.
    pub re: f64,
}

impl<const N: usize> DenseDual<N> {
    /// A dual number from its parts.
    #[inline]
    pub const fn new(re: f64, eps: [f64; N]) -> Self {
        Self { re, eps }
    }

    /// A constant (all derivative parts zero).
    #[inline]
    pub const fn constant(re: f64) -> Self {
        Self { re, eps: [0.0; N] }
    }

    /// A variable seeded along direction `j` (`eps = e_j`; no direction when `j ≥ N`).
    #[inline]
    pub fn variable(re: f64, j: usize) -> Self {
        let mut eps = [0.0; N];
        if j < N {
            eps[j] = 1.0;
        }
        Self { re, eps }
    }

    /// `f(self)` given `f = f(re)` and `df = f'(re)`: the chain rule.
    #[inline(always)]
    fn chain(self, f: f64, df: f64) -> Self {
        let mut eps = self.eps;
        for e in &mut eps {
            *e *= df;
        }
        Self { re: f, eps }
    }
}

impl<const N: usize> Default for DenseDual<N> {
    #[inline(always)]
    fn default() -> Self {
        Self::constant(0.0)
    }
}

impl<const N: usize> From<f64> for DenseDual<N> {
    #[inline(always)]
    fn from(re: f64) -> Self {
        Self::constant(re)
    }
}

impl<const N: usize> fmt::Debug for DenseDual<N> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("DenseDual")
            .field("re", &self.re)
            .field("eps", &self.eps)
            .finish()
    }
}

impl<const N: usize> fmt::Display for DenseDual<N> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} + {:?}ε", self.re, self.eps)
    }
}

// ----- comparisons on the real part -----

impl<const N: usize> PartialEq for DenseDual<N> {
    #[inline]
    fn eq(&self, other: &Self) -> bool {
        self.re == other.re
    }
}

impl<const N: usize> PartialOrd for DenseDual<N> {
    #[inline]
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        self.re.partial_cmp(&other.re)
    }
}

impl<const N: usize> approx::AbsDiffEq for DenseDual<N> {
    type Epsilon = Self;
    #[inline]
    fn default_epsilon() -> Self {
        Self::constant(f64::default_epsilon())
    }
    #[inline]
    fn abs_diff_eq(&self, other: &Self, epsilon: Self) -> bool {
        self.re.abs_diff_eq(&other.re, epsilon.re)
    }
}

impl<const N: usize> approx::RelativeEq for DenseDual<N> {
    #[inline]
    fn default_max_relative() -> Self {
        Self::constant(f64::default_max_relative())
    }
    #[inline]
    fn relative_eq(&self, other: &Self, epsilon: Self, max_relative: Self) -> bool {
        self.re.relative_eq(&other.re, epsilon.re, max_relative.re)
    }
}

impl<const N: usize> approx::UlpsEq for DenseDual<N> {
    #[inline]
    fn default_max_ulps() -> u32 {
        f64::default_max_ulps()
    }
    #[inline]
    fn ulps_eq(&self, other: &Self, epsilon: Self, max_ulps: u32) -> bool {
        self.re.ulps_eq(&other.re, epsilon.re, max_ulps)
    }
}

// ----- arithmetic -----

impl<const N: usize> Neg for DenseDual<N> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        let mut eps = self.eps;
        for e in &mut eps {
            *e = -*e;
        }
        Self { re: -self.re, eps }
    }
}

impl<const N: usize> Add for DenseDual<N> {
    type Output = Self;
    #[inline(always)]
    fn add(self, rhs: Self) -> Self {
        let mut eps = self.eps;
        for (e, r) in eps.iter_mut().zip(&rhs.eps) {
            *e += *r;
        }
        Self {
            re: self.re + rhs.re,
            eps,
        }
    }
}

impl<const N: usize> Sub for DenseDual<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, rhs: Self) -> Self {
        let mut eps = self.eps;
        for (e, r) in eps.iter_mut().zip(&rhs.eps) {
            *e -= *r;
        }
        Self {
            re: self.re - rhs.re,
            eps,
        }
    }
}

impl<const N: usize> Mul for DenseDual<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, rhs: Self) -> Self {
        let mut eps = [0.0; N];
        for ((e, a), b) in eps.iter_mut().zip(&self.eps).zip(&rhs.eps) {
            // Fused where the build allows (one rounding fewer per lane, and fewer registers
            // live in the wide kernels); `f64::mul_add` is a library call otherwise.
            *e = if crate::FUSED_MUL_ADD {
                a.mul_add(rhs.re, self.re * *b)
            } else {
                *a * rhs.re + self.re * *b
            };
        }
        Self {
            re: self.re * rhs.re,
            eps,
        }
    }
}

impl<const N: usize> Div for DenseDual<N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, rhs: Self) -> Self {
        let inv = 1.0 / rhs.re;
        // The value as `f64` divides (re·(1/b) rounds twice: 3·(1/10) is 0.30000000000000004),
        // so that a model takes the same branches on dual numbers as in `f64`.
        let re = self.re / rhs.re;
        let mut eps = [0.0; N];
        if inv.is_finite() || rhs.re == 0.0 {
            for ((e, a), b) in eps.iter_mut().zip(&self.eps).zip(&rhs.eps) {
                *e = (*a - re * *b) * inv;
            }
        } else {
            // A subnormal divisor: 1/b overflows, the quotients need not.
            for ((e, a), b) in eps.iter_mut().zip(&self.eps).zip(&rhs.eps) {
                *e = (*a - re * *b) / rhs.re;
            }
        }
        Self { re, eps }
    }
}

impl<const N: usize> Rem for DenseDual<N> {
    type Output = Self;
    /// `a % b = a − b·trunc(a/b)`, differentiated with `trunc` locally constant.
    #[inline(always)]
    fn rem(self, rhs: Self) -> Self {
        // The integer quotient fmod used: from the exact remainder, not trunc of the rounded
        // a/b (6 % 0.1 = 0.0999…67 takes 59 tenths, but 6/0.1 rounds to 60).
        let re = self.re % rhs.re;
        let k = ((self.re - re) / rhs.re).round();
        let mut eps = self.eps;
        for (e, b) in eps.iter_mut().zip(&rhs.eps) {
            *e -= k * *b;
        }
        Self { re, eps }
    }
}

impl<const N: usize> Add<f64> for DenseDual<N> {
    type Output = Self;
    #[inline(always)]
    fn add(mut self, rhs: f64) -> Self {
        self.re += rhs;
        self
    }
}

impl<const N: usize> Sub<f64> for DenseDual<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(mut self, rhs: f64) -> Self {
        self.re -= rhs;
        self
    }
}

impl<const N: usize> Mul<f64> for DenseDual<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, rhs: f64) -> Self {
        self.chain(self.re * rhs, rhs)
    }
}

impl<const N: usize> Div<f64> for DenseDual<N> {
    type Output = Self;
    #[inline(always)]
    /// `x·(1/c)`: see the module documentation on its real part. For a subnormal `c`, whose
    /// `1/c` overflows, the quotients `x/c` (the product gave ∞, or NaN for `x = 0`).
    fn div(self, rhs: f64) -> Self {
        let inv = 1.0 / rhs;
        if inv.is_finite() || rhs == 0.0 {
            self.chain(self.re * inv, inv)
        } else {
            let mut eps = self.eps;
            for e in &mut eps {
                *e /= rhs;
            }
            Self {
                re: self.re / rhs,
                eps,
            }
        }
    }
}

impl<const N: usize> Rem<f64> for DenseDual<N> {
    type Output = Self;
    #[inline(always)]
    fn rem(mut self, rhs: f64) -> Self {
        self.re %= rhs;
        self
    }
}

impl<const N: usize> Add<DenseDual<N>> for f64 {
    type Output = DenseDual<N>;
    #[inline(always)]
    fn add(self, rhs: DenseDual<N>) -> DenseDual<N> {
        rhs + self
    }
}

impl<const N: usize> Sub<DenseDual<N>> for f64 {
    type Output = DenseDual<N>;
    #[inline(always)]
    fn sub(self, rhs: DenseDual<N>) -> DenseDual<N> {
        -rhs + self
    }
}

impl<const N: usize> Mul<DenseDual<N>> for f64 {
    type Output = DenseDual<N>;
    #[inline(always)]
    fn mul(self, rhs: DenseDual<N>) -> DenseDual<N> {
        rhs * self
    }
}

impl<const N: usize> Div<DenseDual<N>> for f64 {
    type Output = DenseDual<N>;
    #[inline(always)]
    fn div(self, rhs: DenseDual<N>) -> DenseDual<N> {
        DenseDual::constant(self) / rhs
    }
}

macro_rules! assign_ops {
    ($($tr:ident $f:ident $op:tt),*) => {$(
        impl<const N: usize> $tr for DenseDual<N> {
            #[inline(always)]
            fn $f(&mut self, rhs: Self) {
                *self = *self $op rhs;
            }
        }
        impl<const N: usize> $tr<f64> for DenseDual<N> {
            #[inline(always)]
            fn $f(&mut self, rhs: f64) {
                *self = *self $op rhs;
            }
        }
    )*};
}
assign_ops!(AddAssign add_assign +, SubAssign sub_assign -, MulAssign mul_assign *,
    DivAssign div_assign /, RemAssign rem_assign %);

impl<const N: usize> Sum for DenseDual<N> {
    #[inline]
    fn sum<I: Iterator<Item = Self>>(iter: I) -> Self {
        iter.fold(Self::zero(), |a, b| a + b)
    }
}

impl<'a, const N: usize> Sum<&'a DenseDual<N>> for DenseDual<N> {
    #[inline]
    fn sum<I: Iterator<Item = &'a Self>>(iter: I) -> Self {
        iter.fold(Self::zero(), |a, b| a + *b)
    }
}

impl<const N: usize> Product for DenseDual<N> {
    #[inline]
    fn product<I: Iterator<Item = Self>>(iter: I) -> Self {
        iter.fold(Self::one(), |a, b| a * b)
    }
}

// ----- num-traits -----

impl<const N: usize> Zero for DenseDual<N> {
    #[inline]
    fn zero() -> Self {
        Self::constant(0.0)
    }
    #[inline]
    fn is_zero(&self) -> bool {
        self.re == 0.0
    }
}

impl<const N: usize> One for DenseDual<N> {
    #[inline]
    fn one() -> Self {
        Self::constant(1.0)
    }
}

impl<const N: usize> Num for DenseDual<N> {
    type FromStrRadixErr = <f64 as Num>::FromStrRadixErr;
    fn from_str_radix(s: &str, radix: u32) -> Result<Self, Self::FromStrRadixErr> {
        f64::from_str_radix(s, radix).map(Self::constant)
    }
}

impl<const N: usize> Signed for DenseDual<N> {
    #[inline]
    fn abs(&self) -> Self {
        if self.re.is_sign_negative() {
            -*self
        } else {
            *self
        }
    }
    #[inline]
    fn abs_sub(&self, other: &Self) -> Self {
        if self.re > other.re {
            *self - *other
        } else {
            Self::zero()
        }
    }
    #[inline]
    fn signum(&self) -> Self {
        Self::constant(self.re.signum())
    }
    #[inline]
    fn is_positive(&self) -> bool {
        self.re.is_sign_positive()
    }
    #[inline]
    fn is_negative(&self) -> bool {
        self.re.is_sign_negative()
    }
}

impl<const N: usize> Bounded for DenseDual<N> {
    #[inline]
    fn min_value() -> Self {
        Self::constant(f64::MIN)
    }
    #[inline]
    fn max_value() -> Self {
        Self::constant(f64::MAX)
    }
}

impl<const N: usize> FromPrimitive for DenseDual<N> {
    #[inline]
    fn from_i64(n: i64) -> Option<Self> {
        f64::from_i64(n).map(Self::constant)
    }
    #[inline]
    fn from_u64(n: u64) -> Option<Self> {
        f64::from_u64(n).map(Self::constant)
    }
    #[inline]
    fn from_f64(n: f64) -> Option<Self> {
        Some(Self::constant(n))
    }
    #[inline]
    fn from_f32(n: f32) -> Option<Self> {
        Some(Self::constant(f64::from(n)))
    }
}

// ----- simba / nalgebra -----

impl<const N: usize> simba::scalar::SubsetOf<DenseDual<N>> for DenseDual<N> {
    #[inline]
    fn to_superset(&self) -> Self {
        *self
    }
    #[inline]
    fn from_superset(element: &Self) -> Option<Self> {
        Some(*element)
    }
    #[inline]
    fn from_superset_unchecked(element: &Self) -> Self {
        *element
    }
    #[inline]
    fn is_in_subset(_: &Self) -> bool {
        true
    }
}

impl<const N: usize> simba::scalar::SupersetOf<f64> for DenseDual<N> {
    #[inline]
    fn is_in_subset(&self) -> bool {
        true
    }
    #[inline]
    fn to_subset_unchecked(&self) -> f64 {
        self.re
    }
    #[inline]
    fn from_subset(element: &f64) -> Self {
        Self::constant(*element)
    }
}

impl<const N: usize> simba::scalar::SupersetOf<f32> for DenseDual<N> {
    #[inline]
    fn is_in_subset(&self) -> bool {
        true
    }
    #[inline]
    fn to_subset_unchecked(&self) -> f32 {
        self.re as f32
    }
    #[inline]
    fn from_subset(element: &f32) -> Self {
        Self::constant(f64::from(*element))
    }
}

impl<const N: usize> nalgebra::SimdValue for DenseDual<N> {
    const LANES: usize = 1;
    type Element = Self;
    type SimdBool = bool;
    #[inline]
    fn splat(val: Self) -> Self {
        val
    }
    #[inline]
    fn extract(&self, _: usize) -> Self {
        *self
    }
    #[inline]
    unsafe fn extract_unchecked(&self, _: usize) -> Self {
        *self
    }
    #[inline]
    fn replace(&mut self, _: usize, val: Self) {
        *self = val;
    }
    #[inline]
    unsafe fn replace_unchecked(&mut self, _: usize, val: Self) {
        *self = val;
    }
    #[inline]
    fn select(self, cond: bool, other: Self) -> Self {
        if cond {
            self
        } else {
            other
        }
    }
}

impl<const N: usize> nalgebra::Field for DenseDual<N> {}

impl<const N: usize> nalgebra::ComplexField for DenseDual<N> {
    type RealField = Self;

    #[inline]
    fn from_real(re: Self) -> Self {
        re
    }
    #[inline]
    fn real(self) -> Self {
        self
    }
    #[inline]
    fn imaginary(self) -> Self {
        Self::zero()
    }
    #[inline]
    fn modulus(self) -> Self {
        Signed::abs(&self)
    }
    #[inline]
    fn modulus_squared(self) -> Self {
        self * self
    }
    #[inline]
    fn argument(self) -> Self {
        if self.re < 0.0 {
            Self::constant(std::f64::consts::PI)
        } else {
            Self::zero()
        }
    }
    #[inline]
    fn norm1(self) -> Self {
        Signed::abs(&self)
    }
    #[inline]
    fn scale(self, factor: Self) -> Self {
        self * factor
    }
    #[inline]
    fn unscale(self, factor: Self) -> Self {
        self / factor
    }
    // Piecewise-constant functions: derivative zero (almost everywhere).
    #[inline]
    fn floor(self) -> Self {
        Self::constant(self.re.floor())
    }
    #[inline]
    fn ceil(self) -> Self {
        Self::constant(self.re.ceil())
    }
    #[inline]
    fn round(self) -> Self {
        Self::constant(self.re.round())
    }
    #[inline]
    fn trunc(self) -> Self {
        Self::constant(self.re.trunc())
    }
    #[inline]
    fn fract(self) -> Self {
        let mut r = self;
        r.re = self.re.fract();
        r
    }
    #[inline]
    fn mul_add(self, a: Self, b: Self) -> Self {
        self * a + b
    }
    #[inline]
    fn abs(self) -> Self {
        Signed::abs(&self)
    }
    #[inline]
    fn hypot(self, other: Self) -> Self {
        let h = self.re.hypot(other.re);
        // x/h and y/h as quotients (not x·(1/h)): 1/h overflows for a subnormal h.
        let (a, b) = if h == 0.0 {
            (0.0, 0.0)
        } else {
            (self.re / h, other.re / h)
        };
        let mut eps = [0.0; N];
        for ((e, x), y) in eps.iter_mut().zip(&self.eps).zip(&other.eps) {
            *e = a * *x + b * *y;
        }
        Self { re: h, eps }
    }
    #[inline]
    fn recip(self) -> Self {
        let r = 1.0 / self.re;
        self.chain(r, -r * r)
    }
    #[inline]
    fn conjugate(self) -> Self {
        self
    }
    #[inline]
    fn sin(self) -> Self {
        let (s, c) = self.re.sin_cos();
        self.chain(s, c)
    }
    #[inline]
    fn cos(self) -> Self {
        let (s, c) = self.re.sin_cos();
        self.chain(c, -s)
    }
    #[inline]
    fn sin_cos(self) -> (Self, Self) {
        let (s, c) = self.re.sin_cos();
        (self.chain(s, c), self.chain(c, -s))
    }
    #[inline]
    fn sinh_cosh(self) -> (Self, Self) {
        let (s, c) = (self.re.sinh(), self.re.cosh());
        (self.chain(s, c), self.chain(c, s))
    }
    #[inline]
    fn tan(self) -> Self {
        let t = self.re.tan();
        self.chain(t, 1.0 + t * t)
    }
    #[inline]
    fn asin(self) -> Self {
        let x = self.re;
        self.chain(x.asin(), 1.0 / (1.0 - x * x).sqrt())
    }
    #[inline]
    fn acos(self) -> Self {
        let x = self.re;
        self.chain(x.acos(), -1.0 / (1.0 - x * x).sqrt())
    }
    #[inline]
    fn atan(self) -> Self {
        let x = self.re;
        self.chain(x.atan(), 1.0 / (1.0 + x * x))
    }
    #[inline]
    fn sinh(self) -> Self {
        self.chain(self.re.sinh(), self.re.cosh())
    }
    #[inline]
    fn cosh(self) -> Self {
        self.chain(self.re.cosh(), self.re.sinh())
    }
    #[inline]
    fn tanh(self) -> Self {
        let t = self.re.tanh();
        self.chain(t, 1.0 - t * t)
    }
    #[inline]
    /// `d = 1/√(x² + 1)`, as `1/hypot(x, 1)` (x² overflowed above 1.3e154 and gave 0).
    fn asinh(self) -> Self {
        let x = self.re;
        self.chain(x.asinh(), 1.0 / x.hypot(1.0))
    }
    /// `d = 1/√(x² − 1)`, as `1/(√(x − 1)·√(x + 1))` (x² overflowed above 1.3e154 and gave 0;
    /// this form is also exact near 1, where x² − 1 cancels).
    #[inline]
    fn acosh(self) -> Self {
        let x = self.re;
        self.chain(x.acosh(), 1.0 / ((x - 1.0).sqrt() * (x + 1.0).sqrt()))
    }
    #[inline]
    fn atanh(self) -> Self {
        let x = self.re;
        self.chain(x.atanh(), 1.0 / (1.0 - x * x))
    }
    #[inline]
    fn log(self, base: Self) -> Self {
        nalgebra::ComplexField::ln(self) / nalgebra::ComplexField::ln(base)
    }
    #[inline]
    fn log2(self) -> Self {
        self.chain(self.re.log2(), 1.0 / (self.re * std::f64::consts::LN_2))
    }
    #[inline]
    fn log10(self) -> Self {
        self.chain(self.re.log10(), 1.0 / (self.re * std::f64::consts::LN_10))
    }
    #[inline]
    fn ln(self) -> Self {
        self.chain(self.re.ln(), 1.0 / self.re)
    }
    #[inline]
    fn ln_1p(self) -> Self {
        self.chain(self.re.ln_1p(), 1.0 / (1.0 + self.re))
    }
    #[inline]
    fn sqrt(self) -> Self {
        let s = self.re.sqrt();
        self.chain(s, 0.5 / s)
    }
    #[inline]
    fn exp(self) -> Self {
        let e = self.re.exp();
        self.chain(e, e)
    }
    #[inline]
    fn exp2(self) -> Self {
        let e = self.re.exp2();
        self.chain(e, e * std::f64::consts::LN_2)
    }
    #[inline]
    fn exp_m1(self) -> Self {
        self.chain(self.re.exp_m1(), self.re.exp())
    }
    #[inline]
    fn powi(self, n: i32) -> Self {
        match n {
            0 => Self::one(),
            1 => self,
            2 => self * self,
            // The value as `f64` computes it (x^(n−1)·x overflowed or underflowed before the
            // result for n < 0: 0^(−1) was NaN, (1e-200)^(−1) inf), the derivative n·x^(n−1)
            // (for n = i32::MIN, whose n − 1 is no i32, through powf).
            _ => {
                let d = match n.checked_sub(1) {
                    Some(m) => f64::from(n) * self.re.powi(m),
                    None => f64::from(n) * self.re.powf(f64::from(n) - 1.0),
                };
                self.chain(self.re.powi(n), d)
            }
        }
    }
    /// `x^n` with a dual exponent: `d(x^n) = n·x^(n−1)·dx + x^n·ln(x)·dn` (the `ln` term only
    /// where `dn ≠ 0`, so constant exponents work at `x ≤ 0`).
    #[inline]
    fn powf(self, n: Self) -> Self {
        let (x, p) = (self.re, n.re);
        let re = x.powf(p);
        let dx = if p == 0.0 { 0.0 } else { p * x.powf(p - 1.0) };
        let mut eps = [0.0; N];
        for ((e, a), b) in eps.iter_mut().zip(&self.eps).zip(&n.eps) {
            *e = dx * *a;
            if *b != 0.0 {
                *e += re * x.ln() * *b;
            }
        }
        Self { re, eps }
    }
    #[inline]
    fn powc(self, n: Self) -> Self {
        nalgebra::ComplexField::powf(self, n)
    }
    #[inline]
    fn cbrt(self) -> Self {
        let c = self.re.cbrt();
        self.chain(c, 1.0 / (3.0 * c * c))
    }
    #[inline]
    fn is_finite(&self) -> bool {
        self.re.is_finite()
    }
    #[inline]
    fn try_sqrt(self) -> Option<Self> {
        if self.re >= 0.0 {
            Some(nalgebra::ComplexField::sqrt(self))
        } else {
            None
        }
    }
    #[inline]
    fn signum(self) -> Self {
        Signed::signum(&self)
    }
}

impl<const N: usize> nalgebra::RealField for DenseDual<N> {
    #[inline]
    fn is_sign_positive(&self) -> bool {
        self.re.is_sign_positive()
    }
    #[inline]
    fn is_sign_negative(&self) -> bool {
        self.re.is_sign_negative()
    }
    #[inline]
    fn copysign(self, sign: Self) -> Self {
        let a = Signed::abs(&self);
        if sign.re.is_sign_positive() {
            a
        } else {
            -a
        }
    }
    #[inline]
    fn max(self, other: Self) -> Self {
        if other.re > self.re {
            other
        } else {
            self
        }
    }
    #[inline]
    fn min(self, other: Self) -> Self {
        if other.re < self.re {
            other
        } else {
            self
        }
    }
    #[inline]
    fn clamp(self, min: Self, max: Self) -> Self {
        if self.re < min.re {
            min
        } else if self.re > max.re {
            max
        } else {
            self
        }
    }
    /// `atan2(y, x)`, `d = (x·dy − y·dx)/(x² + y²)`, evaluated as `((x/h)·dy − (y/h)·dx)/h`
    /// with `h = hypot(x, y)`, so that neither `x² + y²` underflowing (below about 1e-154)
    /// nor overflowing (above about 1e154) loses the derivative. At `h = 0` and at an infinite
    /// `h` the derivative parts are 0 (at infinity, the limit).
    #[inline]
    fn atan2(self, other: Self) -> Self {
        let (y, x) = (self.re, other.re);
        let h = x.hypot(y);
        let (a, b) = if h == 0.0 || h == f64::INFINITY {
            (0.0, 0.0)
        } else {
            (x / h / h, -(y / h) / h)
        };
        let mut eps = [0.0; N];
        for ((e, dy), dx) in eps.iter_mut().zip(&self.eps).zip(&other.eps) {
            *e = a * *dy + b * *dx;
        }
        Self {
            re: y.atan2(x),
            eps,
        }
    }
    #[inline]
    fn min_value() -> Option<Self> {
        Some(Self::constant(f64::MIN))
    }
    #[inline]
    fn max_value() -> Option<Self> {
        Some(Self::constant(f64::MAX))
    }
    #[inline]
    fn pi() -> Self {
        Self::constant(std::f64::consts::PI)
    }
    #[inline]
    fn two_pi() -> Self {
        Self::constant(std::f64::consts::TAU)
    }
    #[inline]
    fn frac_pi_2() -> Self {
        Self::constant(std::f64::consts::FRAC_PI_2)
    }
    #[inline]
    fn frac_pi_3() -> Self {
        Self::constant(std::f64::consts::FRAC_PI_3)
    }
    #[inline]
    fn frac_pi_4() -> Self {
        Self::constant(std::f64::consts::FRAC_PI_4)
    }
    #[inline]
    fn frac_pi_6() -> Self {
        Self::constant(std::f64::consts::FRAC_PI_6)
    }
    #[inline]
    fn frac_pi_8() -> Self {
        Self::constant(std::f64::consts::FRAC_PI_8)
    }
    #[inline]
    fn frac_1_pi() -> Self {
        Self::constant(std::f64::consts::FRAC_1_PI)
    }
    #[inline]
    fn frac_2_pi() -> Self {
        Self::constant(std::f64::consts::FRAC_2_PI)
    }
    #[inline]
    fn frac_2_sqrt_pi() -> Self {
        Self::constant(std::f64::consts::FRAC_2_SQRT_PI)
    }
    #[inline]
    fn e() -> Self {
        Self::constant(std::f64::consts::E)
    }
    #[inline]
    fn log2_e() -> Self {
        Self::constant(std::f64::consts::LOG2_E)
    }
    #[inline]
    fn log10_e() -> Self {
        Self::constant(std::f64::consts::LOG10_E)
    }
    #[inline]
    fn ln_2() -> Self {
        Self::constant(std::f64::consts::LN_2)
    }
    #[inline]
    fn ln_10() -> Self {
        Self::constant(std::f64::consts::LN_10)
    }
}

impl<const N: usize> crate::Scalar for DenseDual<N> {
    #[inline]
    fn re(&self) -> f64 {
        self.re
    }
    #[inline(always)]
    fn add_mul(self, x: Self, c: f64) -> Self {
        if crate::FUSED_MUL_ADD {
            let mut eps = self.eps;
            for (e, xe) in eps.iter_mut().zip(&x.eps) {
                *e = xe.mul_add(c, *e);
            }
            Self {
                re: x.re.mul_add(c, self.re),
                eps,
            }
        } else {
            self + x * c
        }
    }
    #[inline(always)]
    fn add_mul_t(self, x: Self, y: Self) -> Self {
        if crate::FUSED_MUL_ADD {
            // (s + x·y)' = s' + x'·y + x·y'.
            let mut eps = self.eps;
            for ((e, xe), ye) in eps.iter_mut().zip(&x.eps).zip(&y.eps) {
                *e = xe.mul_add(y.re, x.re.mul_add(*ye, *e));
            }
            Self {
                re: x.re.mul_add(y.re, self.re),
                eps,
            }
        } else {
            self + x * y
        }
    }
}
