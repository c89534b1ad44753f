//! A user system with no derivative hooks: the engine's default structured path for the Euler
//! schemes and RK4 (acceleration-level AD + chain rule, RK4 through its stages) must equal the
//! generic whole-step reference.

use ddpkit_ad::{Discretized, DynamicsDerivatives, Integrator, Scalar, SecondOrderSystem};
use ddpkit_linalg::Mat;

/// A coupled nonlinear system with 2 coordinates and 3 controls (no hooks overridden).
struct Toy;

impl SecondOrderSystem for Toy {
    type Data<T: Scalar> = ();
    fn nq(&self) -> usize {
        2
    }
    fn nu(&self) -> usize {
        3
    }
    fn create_data<T: Scalar>(&self) {}
    fn acceleration<T: Scalar>(&self, _: &mut (), q: &[T], v: &[T], u: &[T], acc: &mut [T]) {
        let m = q[1].cos() * 0.3 + 1.5;
        acc[0] = (u[0] * q[1].sin() - v[0] * v[1] * 0.4 + u[2] * u[1] * 0.2) / m;
        acc[1] = (q[0] * q[1]).sin() + v[1] * v[1] * u[1] * 0.1 - (q[0] + v[0]).cos() * u[2];
    }
}

fn close(what: &str, a: &Mat<f64>, b: &Mat<f64>) {
    for j in 0..b.ncols() {
        for i in 0..b.nrows() {
            let (x, y) = (a[(i, j)], b[(i, j)]);
            assert!(
                (x - y).abs() <= 1e-12 * y.abs().max(1.0),
                "{what}[{i},{j}]: {x} vs {y}"
            );
        }
    }
}

#[test]
fn default_structured_path_matches_reference() {
    for integrator in [
        Integrator::Euler,
        Integrator::SemiImplicitEuler,
        Integrator::Rk4,
    ] {
        let model = Discretized::new(Toy, integrator, 0.05).unwrap();
        let mut e = DynamicsDerivatives::new(&model);
        let x = [0.4, -1.1, 0.7, 0.3];
        let u = [0.5, -0.8, 1.2];
        let lam = [0.9, -0.4, 1.3, 0.6];
        let (mut fx, mut fu, mut rx, mut ru) = (
            Mat::zeros(4, 4),
            Mat::zeros(4, 3),
            Mat::zeros(4, 4),
            Mat::zeros(4, 3),
        );
        e.jacobians(&model, &x, &u, fx.as_mut(), fu.as_mut());
        e.jacobians_reference(&model, &x, &u, rx.as_mut(), ru.as_mut());
        close("f_x", &fx, &rx);
        close("f_u", &fu, &ru);
        let mut h = [Mat::zeros(4, 4), Mat::zeros(3, 4), Mat::zeros(3, 3)];
        let mut g = [Mat::zeros(4, 4), Mat::zeros(3, 4), Mat::zeros(3, 3)];
        let [h0, h1, h2] = &mut h;
        e.contracted_hessian(&model, &x, &u, &lam, h0.as_mut(), h1.as_mut(), h2.as_mut());
        let [g0, g1, g2] = &mut g;
        e.contracted_hessian_reference(&model, &x, &u, &lam, g0.as_mut(), g1.as_mut(), g2.as_mut());
        close("h_xx", &h[0], &g[0]);
        close("h_ux", &h[1], &g[1]);
        close("h_uu", &h[2], &g[2]);
    }
}

/// `nq = 6`, `nu = 6`: 18 input directions, so the default acceleration Jacobian takes three
/// dense-dual chunks of `DENSE_WIDTH` = 8 (8 + 8 + 2, the last zero-padded).
struct Wide;

impl SecondOrderSystem for Wide {
    type Data<T: Scalar> = ();
    fn nq(&self) -> usize {
        6
    }
    fn nu(&self) -> usize {
        6
    }
    fn create_data<T: Scalar>(&self) {}
    fn acceleration<T: Scalar>(&self, _: &mut (), q: &[T], v: &[T], u: &[T], acc: &mut [T]) {
        for i in 0..6 {
            let k = (i + 1) % 6;
            acc[i] = (q[i] * q[k]).sin() + v[i] * v[k] * u[i] * 0.3 - (u[k] + q[i]).cos() * 0.5
                + (v[i] * v[i] + 1.0).sqrt() * u[(i + 2) % 6];
        }
    }
}

#[test]
fn default_structured_path_in_chunks_matches_reference() {
    for integrator in [
        Integrator::Euler,
        Integrator::SemiImplicitEuler,
        Integrator::Rk4,
    ] {
        let model = Discretized::new(Wide, integrator, 0.05).unwrap();
        let mut e = DynamicsDerivatives::new(&model);
        let x: Vec<f64> = (0..12).map(|i| (i as f64 * 0.83).sin()).collect();
        let u: Vec<f64> = (0..6).map(|i| (i as f64 * 1.37).cos()).collect();
        let (mut fx, mut fu, mut rx, mut ru) = (
            Mat::zeros(12, 12),
            Mat::zeros(12, 6),
            Mat::zeros(12, 12),
            Mat::zeros(12, 6),
        );
        e.jacobians(&model, &x, &u, fx.as_mut(), fu.as_mut());
        e.jacobians_reference(&model, &x, &u, rx.as_mut(), ru.as_mut());
        close("f_x", &fx, &rx);
        close("f_u", &fu, &ru);
    }
}
