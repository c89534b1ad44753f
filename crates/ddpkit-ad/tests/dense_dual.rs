//! `DenseDual<N>`: all `N` directional derivatives of elementary-function expressions in one
//! pass, against `N` `num_dual::Dual64` directional passes of the same expression.

use ddpkit_ad::num_dual::Dual64;
use ddpkit_ad::{DenseDual, Scalar, FUSED_MUL_ADD};
use nalgebra::{ComplexField, Matrix3, RealField, Vector3};

const TOL: f64 = 1e-14;
const N: usize = 3;

/// The expressions, written once over any scalar: inputs `x` (each in a range where every
/// function is smooth).
fn exprs<T: Scalar>(x: &[T; N]) -> Vec<T> {
    let [a, b, c] = *x; // a ∈ (0.1, 0.9), b ∈ (1.2, 2.5), c ∈ (−0.8, −0.1)
    vec![
        a + b,
        a - c,
        a * b * c,
        a / b,
        b / (a * c),
        a * 2.5 + 1.0,
        (b - 3.0) / 4.0,
        -a,
        a.sin() * c.cos(),
        b.tan(),
        a.asin(),
        c.acos(),
        (a * b).atan(),
        a.sinh() + b.cosh(),
        c.tanh(),
        b.asinh(),
        b.acosh(),
        a.atanh(),
        (a * c).exp(),
        b.ln(),
        a.log(b),
        b.log2() + b.log10(),
        a.ln_1p(),
        a.exp2(),
        c.exp_m1(),
        b.sqrt(),
        c.cbrt(),
        a.powi(3),
        c.powi(-2),
        b.powi(2),
        b.powi(0),
        a.powf(b),
        b.powf(T::from(2.5)),
        c.abs(),
        a.abs(),
        a.signum() * b,
        a.hypot(c),
        c.atan2(a),
        a.atan2(c),
        b.recip(),
        a.mul_add(b, c),
        a.max(b),
        a.min(c),
        a.clamp(T::from(0.2), T::from(0.3)),
        c.copysign(a),
        a.sin_cos().0 * a.sin_cos().1,
        a.sinh_cosh().1,
        (a * b).modulus_squared(),
        {
            let mut s = a;
            s += b;
            s *= c;
            s -= a;
            s /= b;
            s
        },
        // Through nalgebra: a rotation-like product and a norm.
        {
            let v = Vector3::new(a, b, c);
            let m = Matrix3::new(a, b, c, c, a, b, b, c, a);
            (m * v).norm() + v.dot(&v).sqrt()
        },
    ]
}

fn points() -> Vec<[f64; N]> {
    vec![[0.3, 1.7, -0.4], [0.7, 1.3, -0.2], [0.15, 2.4, -0.75]]
}

#[test]
fn dense_dual_matches_dual64_directional_passes() {
    for p in points() {
        let dense: [DenseDual<N>; N] = std::array::from_fn(|i| DenseDual::variable(p[i], i));
        let fd = exprs(&dense);
        let f0 = exprs(&p);
        for j in 0..N {
            let seeded: [Dual64; N] = std::array::from_fn(|i| Dual64::new(p[i], f64::from(i == j)));
            let fj = exprs(&seeded);
            for (k, (d, r)) in fd.iter().zip(&fj).enumerate() {
                let scale = 1.0f64.max(r.eps.abs());
                assert!(
                    (d.eps[j] - r.eps).abs() <= TOL * scale,
                    "expr {k} at {p:?}, direction {j}: dense {} vs Dual64 {}",
                    d.eps[j],
                    r.eps
                );
                assert!((d.re - r.re).abs() <= TOL * 1.0f64.max(r.re.abs()));
                assert!((d.re - f0[k]).abs() <= TOL * 1.0f64.max(f0[k].abs()));
            }
        }
    }
}

#[test]
fn zero_padded_directions_stay_zero() {
    // Seed directions 5, 6 and 7 of 8 (input i along direction i + 5; inputs past the last
    // lane are constants): the first five derivative parts stay exactly 0.
    let p = points()[0];
    let x: [DenseDual<8>; N] = std::array::from_fn(|i| DenseDual::variable(p[i], i + 5));
    for (k, d) in exprs(&x).iter().enumerate() {
        assert!(d.eps[..5].iter().all(|&e| e == 0.0), "expr {k}: {d:?}");
    }
    // Out-of-range seed: a constant.
    assert_eq!(DenseDual::<4>::variable(1.0, 4).eps, [0.0; 4]);
}

#[test]
fn traits_and_comparisons() {
    let a = DenseDual::<2>::new(1.5, [1.0, 2.0]);
    let b = DenseDual::<2>::new(1.5, [0.0, -1.0]);
    // Comparisons look at the real part only.
    assert!(a == b);
    assert_eq!(a.partial_cmp(&b), Some(std::cmp::Ordering::Equal));
    assert!(approx::relative_eq!(a, b));
    assert_eq!(a.re(), 1.5);
    assert_eq!(DenseDual::<2>::from(3.0).eps, [0.0; 2]);
    assert_eq!(<DenseDual<2> as RealField>::pi().re, std::f64::consts::PI);
    assert_eq!(nalgebra::convert::<f64, DenseDual<2>>(2.0).re, 2.0);
    let s: DenseDual<2> = [a, b].iter().sum();
    assert_eq!(s.eps, [1.0, 1.0]);
    let p = 2.0 * a - 1.0 / b;
    assert!((p.eps[1] - (4.0 - 1.0 / 2.25)).abs() < 1e-15);
    assert_eq!(format!("{}", DenseDual::<1>::new(1.0, [2.0])), "1 + [2.0]ε");
    assert_eq!(a.try_sqrt().map(|r| r.re), Some(1.5f64.sqrt()));
    assert!((-a).try_sqrt().is_none());
    // Piecewise-constant functions: derivative 0; fract keeps the derivative of x.
    let x = DenseDual::<2>::new(2.75, [1.0, -3.0]);
    assert_eq!((x.floor().re, x.floor().eps), (2.0, [0.0; 2]));
    assert_eq!((x.ceil().re, x.round().re, x.trunc().re), (3.0, 3.0, 2.0));
    assert_eq!((x.fract().re, x.fract().eps), (0.75, [1.0, -3.0]));
    // a % b = a − b·trunc(a/b).
    let (a, b) = (
        DenseDual::<2>::new(1.7, [1.0, 0.0]),
        DenseDual::<2>::new(0.3, [0.0, 1.0]),
    );
    let r = a % b;
    assert!((r.re - 1.7 % 0.3).abs() < 1e-15);
    assert_eq!(r.eps, [1.0, -5.0]);
    assert_eq!((a % 0.5).eps, [1.0, 0.0]);
    fn send_sync<T: Send + Sync + Copy>() {}
    send_sync::<DenseDual<14>>();
}

/// The product's derivative parts are `a'·b + a·b'` lane by lane: one fused multiply-add per
/// lane (`a'.mul_add(b, a·b')`) where `FUSED_MUL_ADD`, a multiply and an add otherwise, bitwise.
#[test]
fn product_lanes_fused_exactly_when_the_build_allows() {
    let a = DenseDual::<4>::new(0.3, [1.0 / 3.0, -2.7, 1e-9, 5.5]);
    let b = DenseDual::<4>::new(-1.0 / 7.0, [0.1, 4.0 / 3.0, -8.25, 1e7]);
    let p = a * b;
    assert_eq!(p.re, a.re * b.re);
    for j in 0..4 {
        let fused = a.eps[j].mul_add(b.re, a.re * b.eps[j]);
        let separate = a.eps[j] * b.re + a.re * b.eps[j];
        let expected = if FUSED_MUL_ADD { fused } else { separate };
        assert_eq!(p.eps[j].to_bits(), expected.to_bits(), "lane {j}");
        assert!((fused - separate).abs() <= 4.0 * f64::EPSILON * separate.abs().max(1.0));
    }
    // The lanes where the two roundings differ are what makes the test tell the forms apart.
    let differ = (0..4)
        .filter(|&j| a.eps[j].mul_add(b.re, a.re * b.eps[j]) != a.eps[j] * b.re + a.re * b.eps[j])
        .count();
    assert!(
        differ > 0,
        "the inputs do not separate the fused and separate forms"
    );
}

/// `Scalar::add_mul` (`s + x·c`) and `add_mul_t` (`s + x·y`): fused per component where
/// `FUSED_MUL_ADD`, the separate operations otherwise, bitwise, on `f64` and on `DenseDual`.
/// The inputs make the two forms differ for certain: `(1 + 2⁻³⁰)(1 − 2⁻³⁰) − 1` is `−2⁻⁶⁰`
/// fused and `0` with the product rounded first.
#[test]
fn scalar_multiply_adds_fused_exactly_when_the_build_allows() {
    let h = 2f64.powi(-30);
    let (s, x, y) = (-1.0_f64, 1.0 + h, 1.0 - h);
    let (fused, separate) = (-h * h, 0.0);
    assert_eq!(x.mul_add(y, s), fused);
    assert_eq!(s + x * y, separate);
    let pick = |f: f64, sep: f64| if FUSED_MUL_ADD { f } else { sep };
    assert_eq!(
        Scalar::add_mul(s, x, y).to_bits(),
        pick(fused, separate).to_bits()
    );
    assert_eq!(
        Scalar::add_mul_t(s, x, y).to_bits(),
        pick(fused, separate).to_bits()
    );

    // Value and lane 0 separate the forms; the other lanes are generic.
    let sd = DenseDual::<4>::new(s, [-1.0, -1.0 / 9.0, 2.5e-3, 7.0]);
    let xd = DenseDual::<4>::new(x, [1.0 + h, 0.9, -4.0 / 3.0, 1e-6]);
    let yd = DenseDual::<4>::new(y, [0.0, -3.3, 1.0 / 11.0, 5.0]);
    let a = Scalar::add_mul(sd, xd, y);
    let b = Scalar::add_mul_t(sd, xd, yd);
    assert_eq!(a.re.to_bits(), pick(fused, separate).to_bits());
    assert_eq!(b.re.to_bits(), pick(fused, separate).to_bits());
    assert_eq!(a.eps[0].to_bits(), pick(fused, separate).to_bits());
    assert_eq!(b.eps[0].to_bits(), pick(fused, separate).to_bits());
    for j in 0..4 {
        let fa = xd.eps[j].mul_add(y, sd.eps[j]);
        let sa = sd.eps[j] + xd.eps[j] * y;
        assert_eq!(
            a.eps[j].to_bits(),
            pick(fa, sa).to_bits(),
            "add_mul lane {j}"
        );
        // (s + x·y)' = s' + x'·y + x·y', fused as x'.mul_add(y, x.mul_add(y', s')).
        let fb = xd.eps[j].mul_add(yd.re, xd.re.mul_add(yd.eps[j], sd.eps[j]));
        let sb = sd.eps[j] + (xd.eps[j] * yd.re + xd.re * yd.eps[j]);
        assert_eq!(
            b.eps[j].to_bits(),
            pick(fb, sb).to_bits(),
            "add_mul_t lane {j}"
        );
        assert!((fb - sb).abs() <= 4.0 * f64::EPSILON * sb.abs().max(1.0));
    }
}

/// The real part of a quotient of dual numbers is the `f64` quotient bit for bit (it was
/// re·(1/b), which rounds twice: 3/10 gave 0.30000000000000004), so a model branches on dual
/// numbers as in `f64` (a quotient by an `f64` constant stays x·(1/c), for speed: the module
/// documentation); and `%` differentiates with the integer quotient fmod used (6 % 0.1 =
/// 0.0999…67 is 6 − 59·0.1, so ∂/∂b = −59, where trunc(6/0.1) = 60 gave −60).
#[test]
fn quotients_and_remainders_match_f64() {
    for (a, b) in [(3.0, 10.0), (1.0, 3.0), (0.7, 0.1), (-2.5, 7.0)] {
        let x = DenseDual::<2>::new(a, [1.0, 0.0]);
        let y = DenseDual::<2>::new(b, [0.0, 1.0]);
        assert_eq!((x / y).re.to_bits(), (a / b).to_bits(), "{a} / {b}");
        assert_eq!(
            (x / b).re.to_bits(),
            (a * (1.0 / b)).to_bits(),
            "{a} / {b} (f64)"
        );
        let q = x / y;
        assert!((q.eps[0] - 1.0 / b).abs() <= 1e-15 && (q.eps[1] + a / (b * b)).abs() <= 1e-15);
    }
    let r = DenseDual::<2>::new(6.0, [1.0, 0.0]) % DenseDual::<2>::new(0.1, [0.0, 1.0]);
    assert_eq!(r.re.to_bits(), (6.0_f64 % 0.1).to_bits());
    assert_eq!(r.eps, [1.0, -59.0]);
    // Against a difference quotient in b on the side without a jump (b = 0.1 sits just above
    // the jump at 6/60: 6/b is 59.999…97 in exact arithmetic).
    let (a, b, h) = (6.0_f64, 0.1_f64, 1e-9);
    let fd = ((a % (b + 2.0 * h)) - (a % (b + h))) / h;
    assert!((r.eps[1] - fd).abs() <= 1e-4, "{fd}");
}

/// Where num-dual's formulas fail at a differentiable point, `DenseDual` does not: atan2(y, x)
/// at x = 0, y = 2 has gradient (∂/∂y, ∂/∂x) = (x, −y)/(x² + y²) = (0, −1/2) (num-dual's
/// atan(y/x) route gives NaN there). At (0, 0), where atan2 and hypot are not differentiable,
/// the documented convention: derivative parts 0.
#[test]
fn atan2_and_hypot_at_the_axes() {
    let y = DenseDual::<2>::variable(2.0, 0);
    let x = DenseDual::<2>::variable(0.0, 1);
    let t = y.atan2(x);
    assert_eq!(t.re, std::f64::consts::FRAC_PI_2);
    assert_eq!(t.eps, [0.0, -0.5]);
    let num = Dual64::new(2.0, 0.0).atan2(Dual64::new(0.0, 1.0));
    assert!(num.eps.is_nan(), "num-dual: {num:?}");
    // hypot at (0, 2): gradient (x, y)/h = (0, 1).
    let h = x.hypot(y);
    assert_eq!((h.re, h.eps), (2.0, [1.0, 0.0]));
    let (o0, o1) = (
        DenseDual::<2>::variable(0.0, 0),
        DenseDual::<2>::variable(0.0, 1),
    );
    assert_eq!(o0.atan2(o1).eps, [0.0, 0.0]);
    assert_eq!(o0.hypot(o1).eps, [0.0, 0.0]);
}

/// atan2 and hypot keep their derivatives at magnitudes where `x² + y²` underflows (1e-200)
/// or overflows (1e200), and near the subnormal numbers: against the closed forms
/// (x, −y)/(x² + y²) and (x, y)/h computed with the magnitude factored out by hand.
#[test]
fn atan2_and_hypot_at_extreme_magnitudes() {
    for s in [1e-200, 1e-160, 1e-300, 1e160, 1e200, 1e300] {
        let (yv, xv) = (3.0 * s, 4.0 * s);
        let y = DenseDual::<2>::variable(yv, 0);
        let x = DenseDual::<2>::variable(xv, 1);
        let t = y.atan2(x);
        assert_eq!(t.re, 0.75_f64.atan());
        // ∂/∂y = x/(x² + y²) = 4/(25 s), ∂/∂x = −y/(x² + y²) = −3/(25 s).
        let want = [4.0 / 25.0 / s, -3.0 / 25.0 / s];
        for (g, w) in t.eps.iter().zip(want) {
            assert!(
                (g - w).abs() <= 4.0 * f64::EPSILON * w.abs(),
                "s = {s:e}: {g:e} vs {w:e}"
            );
        }
        let h = x.hypot(y);
        assert!(
            (h.re - 5.0 * s).abs() <= 2.0 * f64::EPSILON * 5.0 * s,
            "s = {s:e}"
        );
        // ∂h/∂y = y/h = 0.6, ∂h/∂x = x/h = 0.8.
        for (g, w) in h.eps.iter().zip([0.6, 0.8]) {
            assert!(
                (g - w).abs() <= 4.0 * f64::EPSILON,
                "s = {s:e}: {g:e} vs {w:e}"
            );
        }
    }
    // A subnormal h: the quotient x/h is 1, not x·(1/h) = x·∞.
    let tiny = 5e-324;
    let h = DenseDual::<2>::variable(tiny, 0).hypot(DenseDual::<2>::variable(0.0, 1));
    assert_eq!(h.eps, [1.0, 0.0]);
    // Infinite h: the limit 0 for atan2.
    let t = DenseDual::<2>::variable(1.0, 0).atan2(DenseDual::<2>::variable(f64::INFINITY, 1));
    assert_eq!(t.eps, [0.0, 0.0]);
}

/// `powi`'s value is `f64::powi`'s, bit for bit, also where x^(n−1)·x over- or underflowed
/// before the result (0^(−1) was NaN, (1e-200)^(−1) inf, (1e200)^(−1) 0); its derivative is
/// n·x^(n−1), for n = i32::MIN too (n − 1 overflowed i32).
#[test]
fn powi_values_are_f64s() {
    for x in [
        0.0,
        -0.0,
        1e-200,
        1e-110,
        0.37,
        3.0,
        -2.5,
        1e200,
        f64::INFINITY,
    ] {
        for n in [-7, -2, -1, 3, 5, 7] {
            let p = DenseDual::<1>::variable(x, 0).powi(n);
            assert_eq!(p.re.to_bits(), x.powi(n).to_bits(), "{x:e}^{n}");
            let d = f64::from(n) * x.powi(n - 1);
            assert_eq!(p.eps[0].to_bits(), d.to_bits(), "d({x:e}^{n})");
        }
    }
    let p = DenseDual::<1>::variable(1.0, 0).powi(i32::MIN);
    assert_eq!((p.re, p.eps[0]), (1.0, f64::from(i32::MIN)));
}

/// Dividing by a subnormal constant or dual: 1/c overflows, the quotient need not (x / c
/// with x = 1e-300, c = 1e-310 is 1e10, not ∞; 0 / c is 0, not NaN).
#[test]
fn division_by_a_subnormal_is_the_quotient() {
    let c = 1e-310;
    let x = DenseDual::<2>::new(1e-300, [1e-300, 0.0]);
    let q = x / c;
    assert_eq!(q.re, 1e-300 / c);
    assert_eq!(q.eps, [1e-300 / c, 0.0]);
    let z = DenseDual::<2>::constant(0.0) / c;
    assert_eq!((z.re, z.eps), (0.0, [0.0, 0.0]));
    // Dual by dual: d(a/b) = (da − (a/b)·db)/b.
    let b = DenseDual::<2>::new(c, [0.0, 1e-320]);
    let q = x / b;
    assert_eq!(q.re, 1e-300 / c);
    let want = [1e-300 / c, (0.0 - q.re * 1e-320) / c];
    assert_eq!(q.eps, want);
    assert!(q.eps.iter().all(|e| e.is_finite()));
    // By zero: as f64 (∞ and NaN), unchanged.
    assert_eq!((x / 0.0).re, f64::INFINITY);
    assert!((DenseDual::<2>::constant(0.0) / 0.0).re.is_nan());
}

/// asinh and acosh keep their derivatives where x² overflows (1e200: 1/x = 1e-200, was 0),
/// and acosh's is accurate near 1 (x² − 1 cancelled).
#[test]
fn asinh_and_acosh_at_large_arguments() {
    for x in [1e155, 1e200, 1e300] {
        let a = DenseDual::<1>::variable(x, 0).asinh();
        assert!(
            (a.eps[0] * x - 1.0).abs() <= 4.0 * f64::EPSILON,
            "{x:e}: {:e}",
            a.eps[0]
        );
        let b = DenseDual::<1>::variable(x, 0).acosh();
        assert!(
            (b.eps[0] * x - 1.0).abs() <= 4.0 * f64::EPSILON,
            "{x:e}: {:e}",
            b.eps[0]
        );
        let n = DenseDual::<1>::variable(-x, 0).asinh();
        assert!((n.eps[0] * x - 1.0).abs() <= 4.0 * f64::EPSILON, "{x:e}");
    }
    // Near 1: x = 1 + 2⁻³⁰, exactly representable; 1/√(x² − 1) = 1/√(2⁻²⁹ + 2⁻⁶⁰).
    let x = 1.0 + 2f64.powi(-30);
    let b = DenseDual::<1>::variable(x, 0).acosh();
    let want = 1.0 / (2f64.powi(-29) + 2f64.powi(-60)).sqrt();
    assert!(
        (b.eps[0] / want - 1.0).abs() <= 4.0 * f64::EPSILON,
        "{} vs {want}",
        b.eps[0]
    );
}
