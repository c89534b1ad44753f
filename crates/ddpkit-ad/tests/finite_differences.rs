//! AD derivatives of a coupled nonlinear system (a planar two-link arm, written once
//! generically) against central finite differences, and the contracted second-order form
//! against the contraction of the explicit tensors.

use ddpkit_ad::{
    Cost, CostDerivatives, CostExpansion, CostHessian, Discretized, Dynamics, DynamicsDerivatives,
    Integrator, Scalar, SecondOrderSystem, SecondOrderTensors,
};
use ddpkit_linalg::Mat;

/// Planar two-link arm with point masses at the link tips and viscous joint friction.
struct TwoLink;

impl SecondOrderSystem for TwoLink {
    type Data<T: Scalar> = ();
    fn nq(&self) -> usize {
        2
    }
    fn nu(&self) -> usize {
        2
    }
    fn create_data<T: Scalar>(&self) {}
    fn acceleration<T: Scalar>(&self, _: &mut (), q: &[T], v: &[T], u: &[T], acc: &mut [T]) {
        let (m1, m2, l1, l2, g, b) = (1.0, 0.7, 0.9, 0.6, 9.81, 0.05);
        let c2 = q[1].cos();
        let s2 = q[1].sin();
        let m11 = T::from(m1 * l1 * l1 + m2 * (l1 * l1 + l2 * l2)) + c2 * (2.0 * m2 * l1 * l2);
        let m12 = T::from(m2 * l2 * l2) + c2 * (m2 * l1 * l2);
        let m22 = T::from(m2 * l2 * l2);
        let h = s2 * (m2 * l1 * l2);
        let c1 = -(h * v[1] * (v[0] * 2.0 + v[1]));
        let cc2 = h * v[0] * v[0];
        let g1 = q[0].cos() * ((m1 + m2) * l1 * g) + (q[0] + q[1]).cos() * (m2 * l2 * g);
        let g2 = (q[0] + q[1]).cos() * (m2 * l2 * g);
        let r1 = u[0] - c1 - g1 - v[0] * b;
        let r2 = u[1] - cc2 - g2 - v[1] * b;
        let det = m11 * m22 - m12 * m12;
        acc[0] = (m22 * r1 - m12 * r2) / det;
        acc[1] = (m11 * r2 - m12 * r1) / det;
    }
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * 1f64.max(b.abs())
}

const X: [f64; 4] = [0.4, -1.1, 0.8, -0.3];
const U: [f64; 2] = [1.5, -0.7];

fn eval(model: &Discretized<TwoLink>, z: &[f64]) -> Vec<f64> {
    let mut d = model.create_data::<f64>();
    let mut out = vec![0.0; 4];
    model.step(&mut d, &z[..4], &z[4..], &mut out);
    out
}

fn jac(model: &Discretized<TwoLink>, z: &[f64]) -> Mat<f64> {
    let mut ad = DynamicsDerivatives::new(model);
    let mut fx = Mat::zeros(4, 4);
    let mut fu = Mat::zeros(4, 2);
    ad.jacobians(model, &z[..4], &z[4..], fx.as_mut(), fu.as_mut());
    Mat::from_fn(4, 6, |i, j| if j < 4 { fx[(i, j)] } else { fu[(i, j - 4)] })
}

#[test]
fn first_derivatives_match_central_differences() {
    for integ in [
        Integrator::Euler,
        Integrator::SemiImplicitEuler,
        Integrator::Rk4,
    ] {
        let model = Discretized::new(TwoLink, integ, 0.05).unwrap();
        let z: Vec<f64> = X.iter().chain(U.iter()).copied().collect();
        let j = jac(&model, &z);
        let h = 1e-6;
        for c in 0..6 {
            let mut zp = z.clone();
            let mut zm = z.clone();
            zp[c] += h;
            zm[c] -= h;
            let (fp, fm) = (eval(&model, &zp), eval(&model, &zm));
            for i in 0..4 {
                let fd = (fp[i] - fm[i]) / (2.0 * h);
                assert!(
                    close(j[(i, c)], fd, 1e-6),
                    "{integ:?} ({i},{c}): {} vs {fd}",
                    j[(i, c)]
                );
            }
        }
        // The f64 evaluation of the engine is f itself.
        let mut ad = DynamicsDerivatives::new(&model);
        let mut xn = vec![0.0; 4];
        ad.eval(&model, &X, &U, &mut xn);
        assert_eq!(xn, eval(&model, &z));
    }
}

#[test]
fn tensors_and_contraction_match_finite_differences() {
    let lambda = [0.3, -1.2, 2.0, 0.7];
    for integ in [
        Integrator::Euler,
        Integrator::SemiImplicitEuler,
        Integrator::Rk4,
    ] {
        let model = Discretized::new(TwoLink, integ, 0.05).unwrap();
        let z: Vec<f64> = X.iter().chain(U.iter()).copied().collect();
        let mut ad = DynamicsDerivatives::new(&model);
        let mut t = SecondOrderTensors::zeros(4, 2);
        ad.tensors(&model, &X, &U, &mut t);
        // FD of the AD Jacobian: d/dz_c ∂f_i/∂z_a.
        let h = 1e-5;
        let mut full = vec![Mat::<f64>::zeros(6, 6); 4];
        for c in 0..6 {
            let mut zp = z.clone();
            let mut zm = z.clone();
            zp[c] += h;
            zm[c] -= h;
            let (jp, jm) = (jac(&model, &zp), jac(&model, &zm));
            for i in 0..4 {
                for a in 0..6 {
                    full[i][(a, c)] = (jp[(i, a)] - jm[(i, a)]) / (2.0 * h);
                }
            }
        }
        for i in 0..4 {
            for a in 0..6 {
                for b in 0..6 {
                    let ad_v = match (a < 4, b < 4) {
                        (true, true) => t.fxx.get(i, a, b),
                        (false, true) => t.fux.get(i, a - 4, b),
                        (true, false) => t.fux.get(i, b - 4, a),
                        (false, false) => t.fuu.get(i, a - 4, b - 4),
                    };
                    let fd = full[i][(a, b)];
                    assert!(
                        close(ad_v, fd, 1e-6),
                        "{integ:?} f_{i} ({a},{b}): {ad_v} vs {fd}"
                    );
                }
            }
        }
        // Direct contraction = contraction of the explicit tensors (1e-10), and = FD (1e-6).
        let (mut hxx, mut hux, mut huu) = (Mat::zeros(4, 4), Mat::zeros(2, 4), Mat::zeros(2, 2));
        ad.contracted_hessian(
            &model,
            &X,
            &U,
            &lambda,
            hxx.as_mut(),
            hux.as_mut(),
            huu.as_mut(),
        );
        let (mut txx, mut tux, mut tuu) = (Mat::zeros(4, 4), Mat::zeros(2, 4), Mat::zeros(2, 2));
        t.contract(&lambda, txx.as_mut(), tux.as_mut(), tuu.as_mut(), false);
        for a in 0..6 {
            for b in 0..6 {
                let (direct, explicit) = match (a < 4, b < 4) {
                    (true, true) => (hxx[(a, b)], txx[(a, b)]),
                    (false, true) => (hux[(a - 4, b)], tux[(a - 4, b)]),
                    (true, false) => (hux[(b - 4, a)], tux[(b - 4, a)]),
                    (false, false) => (huu[(a - 4, b - 4)], tuu[(a - 4, b - 4)]),
                };
                assert!((direct - explicit).abs() <= 1e-10, "{direct} vs {explicit}");
                let fd: f64 = (0..4).map(|i| lambda[i] * full[i][(a, b)]).sum();
                assert!(close(direct, fd, 1e-6));
            }
        }
    }
}

/// A cost with a nonlinear residual and a scalar part, to check both Hessian kinds.
struct Nonlinear {
    w: [f64; 3],
}

impl Cost for Nonlinear {
    type Data<T: Scalar> = ();
    fn nx(&self) -> usize {
        4
    }
    fn nu(&self) -> usize {
        2
    }
    fn create_data<T: Scalar>(&self) {}
    fn n_residuals(&self) -> usize {
        3
    }
    fn weights(&self) -> &[f64] {
        &self.w
    }
    fn residuals<T: Scalar>(&self, _: &mut (), k: usize, x: &[T], u: &[T], r: &mut [T]) {
        r[0] = x[0].sin() * u[0] - 0.2 * k as f64;
        r[1] = x[1] * x[2] + u[1];
        r[2] = (x[3] + u[0] * u[1]).exp();
    }
    fn has_scalar(&self) -> bool {
        true
    }
    fn scalar<T: Scalar>(&self, _: &mut (), _: usize, x: &[T], u: &[T]) -> T {
        x[1].cos() * x[0] * x[0] + u[0] * u[1] * x[3]
    }
}

#[test]
fn cost_expansion_matches_finite_differences() {
    let cost = Nonlinear { w: [2.0, 0.5, 0.1] };
    let mut ad = CostDerivatives::new(&cost);
    let grad = |ad: &mut CostDerivatives<Nonlinear>, z: &[f64]| {
        let mut e = CostExpansion::zeros(4, 2);
        ad.expand(&cost, 3, &z[..4], &z[4..], CostHessian::Exact, &mut e);
        e.lx.iter()
            .chain(e.lu.iter())
            .copied()
            .collect::<Vec<f64>>()
    };
    let z: Vec<f64> = X.iter().chain(U.iter()).copied().collect();
    let mut ex = CostExpansion::zeros(4, 2);
    ad.expand(&cost, 3, &X, &U, CostHessian::Exact, &mut ex);
    let g = grad(&mut ad, &z);
    let h = 1e-6;
    for c in 0..6 {
        let mut zp = z.clone();
        let mut zm = z.clone();
        zp[c] += h;
        zm[c] -= h;
        let fd = (ad.value(&cost, 3, &zp[..4], &zp[4..]) - ad.value(&cost, 3, &zm[..4], &zm[4..]))
            / (2.0 * h);
        assert!(close(g[c], fd, 1e-6), "grad {c}: {} vs {fd}", g[c]);
        let (gp, gm) = (grad(&mut ad, &zp), grad(&mut ad, &zm));
        for a in 0..6 {
            let fdh = (gp[a] - gm[a]) / (2.0 * h);
            let adh = match (a < 4, c < 4) {
                (true, true) => ex.lxx[(a, c)],
                (false, true) => ex.lux[(a - 4, c)],
                (true, false) => ex.lux[(c - 4, a)],
                (false, false) => ex.luu[(a - 4, c - 4)],
            };
            assert!(close(adh, fdh, 1e-6), "hess ({a},{c}): {adh} vs {fdh}");
        }
    }
    // Gauss–Newton: J_rᵀ W J_r + ∇²s, with J_r by finite differences of the residuals and ∇²s
    // as the exact Hessian minus the residual curvature: check against an explicit formula.
    let mut gn = CostExpansion::zeros(4, 2);
    ad.expand(&cost, 3, &X, &U, CostHessian::GaussNewton, &mut gn);
    assert_eq!(gn.l, ex.l);
    assert_eq!(gn.lx, ex.lx);
    let res = |z: &[f64]| {
        let mut r = [0.0; 3];
        cost.residuals(&mut (), 3, &z[..4], &z[4..], &mut r);
        r
    };
    let sval = |z: &[f64]| cost.scalar(&mut (), 3, &z[..4], &z[4..]);
    let mut jr = [[0.0; 6]; 3];
    for c in 0..6 {
        let mut zp = z.clone();
        let mut zm = z.clone();
        zp[c] += h;
        zm[c] -= h;
        let (rp, rm) = (res(&zp), res(&zm));
        for i in 0..3 {
            jr[i][c] = (rp[i] - rm[i]) / (2.0 * h);
        }
    }
    let hs = 1e-4;
    for a in 0..6 {
        for c in 0..6 {
            let mut s2 = 0.0;
            for (sa, sc, sign) in [
                (1.0, 1.0, 1.0),
                (1.0, -1.0, -1.0),
                (-1.0, 1.0, -1.0),
                (-1.0, -1.0, 1.0),
            ] {
                let mut zz = z.clone();
                zz[a] += sa * hs;
                zz[c] += sc * hs;
                s2 += sign * sval(&zz);
            }
            s2 /= 4.0 * hs * hs;
            let expect: f64 = (0..3).map(|i| cost.w[i] * jr[i][a] * jr[i][c]).sum::<f64>() + s2;
            let got = match (a < 4, c < 4) {
                (true, true) => gn.lxx[(a, c)],
                (false, true) => gn.lux[(a - 4, c)],
                (true, false) => gn.lux[(c - 4, a)],
                (false, false) => gn.luu[(a - 4, c - 4)],
            };
            assert!(close(got, expect, 1e-6), "GN ({a},{c}): {got} vs {expect}");
        }
    }
}

#[test]
fn invalid_time_step_is_an_error() {
    for dt in [0.0, -0.01, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            Discretized::new(TwoLink, Integrator::Euler, dt),
            Err(ddpkit_ad::AdError::InvalidParameter { name: "dt", .. })
        ));
    }
    assert_eq!(
        Integrator::parse("semi_implicit_euler"),
        Some(Integrator::SemiImplicitEuler)
    );
    assert_eq!(Integrator::parse("rk4").map(Integrator::name), Some("rk4"));
    assert_eq!(Integrator::parse("leapfrog"), None);
}

/// The engines check their arguments' sizes and panic naming the method, the argument and
/// both sizes. Before session 24 a short `x` went through `jacobians` silently: its missing
/// entries were the previous call's (a fresh engine's zeros), and f_x was plausible and wrong.
#[test]
fn engines_refuse_arguments_of_the_wrong_size() {
    let model = Discretized::new(TwoLink, Integrator::SemiImplicitEuler, 0.01).unwrap();
    let message = |f: &mut dyn FnMut()| -> String {
        let e = std::panic::catch_unwind(std::panic::AssertUnwindSafe(f)).unwrap_err();
        e.downcast_ref::<String>().cloned().unwrap_or_default()
    };
    let mut ad = DynamicsDerivatives::new(&model);
    let (mut fx, mut fu) = (Mat::zeros(4, 4), Mat::zeros(4, 2));
    // The call of the report: the right x first, then one entry short.
    ad.jacobians(&model, &X, &U, fx.as_mut(), fu.as_mut());
    let m = message(&mut || ad.jacobians(&model, &X[..3], &U, fx.as_mut(), fu.as_mut()));
    assert_eq!(
        m,
        "DynamicsDerivatives::jacobians: x has length 3, expected 4"
    );
    let mut wrong = Mat::zeros(4, 3);
    let m = message(&mut || ad.jacobians(&model, &X, &U, fx.as_mut(), wrong.as_mut()));
    assert_eq!(
        m,
        "DynamicsDerivatives::jacobians: f_u is 4 × 3, expected 4 × 2"
    );
    let mut next = vec![0.0; 3];
    let m = message(&mut || ad.eval(&model, &X, &U, &mut next));
    assert_eq!(
        m,
        "DynamicsDerivatives::eval: xnext has length 3, expected 4"
    );
    let (mut hxx, mut hux, mut huu) = (Mat::zeros(4, 4), Mat::zeros(2, 4), Mat::zeros(2, 2));
    let m = message(&mut || {
        ad.contracted_hessian(
            &model,
            &X,
            &U,
            &[1.0; 2],
            hxx.as_mut(),
            hux.as_mut(),
            huu.as_mut(),
        )
    });
    assert_eq!(
        m,
        "DynamicsDerivatives::contracted_hessian: lambda has length 2, expected 4"
    );
    let mut t = SecondOrderTensors::zeros(4, 3);
    let m = message(&mut || ad.tensors(&model, &X, &U, &mut t));
    assert!(
        m.starts_with("DynamicsDerivatives::tensors: f_ux has shape"),
        "{m}"
    );
    // The cost engine.
    let cost = Nonlinear { w: [2.0, 0.5, 0.1] };
    let mut cd = CostDerivatives::new(&cost);
    let m = message(&mut || {
        cd.value(&cost, 0, &X, &U[..1]);
    });
    assert_eq!(m, "CostDerivatives::value: u has length 1, expected 2");
    let mut e = CostExpansion::zeros(4, 1);
    let m = message(&mut || cd.expand(&cost, 0, &X, &U, CostHessian::Exact, &mut e));
    assert_eq!(m, "CostDerivatives::expand: l_u has length 1, expected 2");
    // The right sizes still work, and give the same f_x as before the refusals.
    let before = fx.clone();
    ad.jacobians(&model, &X, &U, fx.as_mut(), fu.as_mut());
    assert_eq!(fx, before);
}
