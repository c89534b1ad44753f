//! Property tests of the solvers and the dynamics derivative engines.
//!
//! (a) Random linear-quadratic problems `x⁺ = A x + B u` with diagonal quadratic running and
//!     terminal costs (random positive weights, random references): one iteration with
//!     `α = 1` and `λ = 0` is one Newton step on an exactly quadratic `J(u)`, so iLQR and
//!     DDP (`Strategy::Exact`, both second-order paths) must land on the LQR optimum, which
//!     the test computes independently with a discrete Riccati recursion with affine terms
//!     (nalgebra). Controls and cost to 1e-9 relative.
//! (b) Random smooth nonlinear dynamics written generically over `Scalar` (a direct
//!     `Dynamics` and a `SecondOrderSystem` discretized by each integrator): the contracted
//!     Hessian equals the contraction of the explicit tensors (1e-10 relative), the tensors
//!     equal central differences of the Jacobians (1e-6 relative) and the Jacobians equal
//!     central differences of the map (1e-6 relative).

#![allow(clippy::needless_range_loop)]

use ddpkit::ad::{
    Discretized, Dynamics, DynamicsDerivatives, Integrator, Scalar, SecondOrderSystem,
    SecondOrderTensors,
};
use ddpkit::ddp::{self, DdpOptions, SecondOrderPath, Strategy as DdpStrategy};
use ddpkit::ilqr;
use ddpkit::linalg::Mat;
use ddpkit::ocp::{Problem, QuadraticCost, Settings, SolveResult};
use nalgebra::{DMatrix, DVector};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};

/// `cases` cases, no failure files, and a fixed seed unless `PROPTEST_RNG_SEED` picks one:
/// every CI run checks the same cases (a failure is reproducible from the log), and a run with
/// `PROPTEST_RNG_SEED=<n>` explores others.
fn config(cases: u32) -> Config {
    let mut config = Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    };
    if std::env::var_os("PROPTEST_RNG_SEED").is_none() {
        config.rng_seed = RngSeed::Fixed(0xddb1_7a5e);
    }
    config
}

// ---------------------------------------------------------------------------------------
// (a) LQ problems against the Riccati recursion
// ---------------------------------------------------------------------------------------

#[derive(Debug, Clone)]
struct Linear {
    nx: usize,
    nu: usize,
    /// Row-major nx × nx.
    a: Vec<f64>,
    /// Row-major nx × nu.
    b: Vec<f64>,
}

impl Dynamics for Linear {
    type Data<T: Scalar> = ();
    fn nx(&self) -> usize {
        self.nx
    }
    fn nu(&self) -> usize {
        self.nu
    }
    fn create_data<T: Scalar>(&self) {}
    fn step<T: Scalar>(&self, _: &mut (), x: &[T], u: &[T], xnext: &mut [T]) {
        for i in 0..self.nx {
            let mut s = T::from(0.0);
            for j in 0..self.nx {
                s += x[j] * self.a[i * self.nx + j];
            }
            for j in 0..self.nu {
                s += u[j] * self.b[i * self.nu + j];
            }
            xnext[i] = s;
        }
    }
}

#[derive(Debug, Clone)]
struct Lq {
    dynamics: Linear,
    q: Vec<f64>,
    r: Vec<f64>,
    p: Vec<f64>,
    x_ref: Vec<f64>,
    u_ref: Vec<f64>,
    x_term: Vec<f64>,
    x0: Vec<f64>,
    horizon: usize,
    us_init: Vec<Vec<f64>>,
}

fn lq_problem() -> impl Strategy<Value = Lq> {
    (1usize..=5, 1usize..=3, 1usize..40).prop_flat_map(|(nx, nu, horizon)| {
        // A with ‖A‖_F ≤ 1.2, hence spectral radius ≤ 1.2, so that the horizons up to 39
        // knots stay well conditioned (growth ≤ 1.2³⁹ ≈ 1.2e3); B of order one. Entries are
        // drawn in ±1.2/√nx and the matrix is scaled down when its norm exceeds 1.2 (drawn
        // unscaled, a 2×2 A with ρ = 1.38 over 38 knots once moved the optimum's controls by
        // 1.4e-9 relative, past the 1e-9 below).
        let scale = 1.2 / (nx as f64).sqrt();
        (
            prop::collection::vec(-scale..scale, nx * nx),
            prop::collection::vec(-1.0..1.0f64, nx * nu),
            prop::collection::vec(0.1..10.0f64, nx),
            prop::collection::vec(0.01..1.0f64, nu),
            prop::collection::vec(0.1..100.0f64, nx),
            prop::collection::vec(-1.0..1.0f64, nx),
            prop::collection::vec(-1.0..1.0f64, nu),
            prop::collection::vec(-1.0..1.0f64, nx),
            prop::collection::vec(-2.0..2.0f64, nx),
            prop::collection::vec(prop::collection::vec(-1.0..1.0f64, nu), horizon),
        )
            .prop_map(
                move |(mut a, b, q, r, p, x_ref, u_ref, x_term, x0, us_init)| {
                    let norm = a.iter().map(|v| v * v).sum::<f64>().sqrt();
                    if norm > 1.2 {
                        a.iter_mut().for_each(|v| *v *= 1.2 / norm);
                    }
                    Lq {
                        dynamics: Linear { nx, nu, a, b },
                        q,
                        r,
                        p,
                        x_ref,
                        u_ref,
                        x_term,
                        x0,
                        horizon,
                        us_init,
                    }
                },
            )
    })
}

impl Lq {
    fn problem(&self) -> Problem<Linear, QuadraticCost, QuadraticCost> {
        let running = QuadraticCost::new(
            self.q.clone(),
            self.r.clone(),
            self.x_ref.clone(),
            self.u_ref.clone(),
        )
        .unwrap();
        let terminal = QuadraticCost::terminal(self.p.clone(), self.x_term.clone()).unwrap();
        Problem::new(
            self.dynamics.clone(),
            running,
            terminal,
            self.x0.clone(),
            self.horizon,
        )
        .unwrap()
    }

    /// The optimal controls and cost by the backward Riccati recursion with affine terms,
    /// `V_k(x) = ½ xᵀS_k x + s_kᵀx + const`, then a forward rollout of `u = K x + k`.
    fn riccati(&self) -> (Vec<Vec<f64>>, f64) {
        let (nx, nu) = (self.dynamics.nx, self.dynamics.nu);
        let a = DMatrix::from_row_slice(nx, nx, &self.dynamics.a);
        let b = DMatrix::from_row_slice(nx, nu, &self.dynamics.b);
        let q = DMatrix::from_diagonal(&DVector::from_column_slice(&self.q));
        let r = DMatrix::from_diagonal(&DVector::from_column_slice(&self.r));
        let p = DMatrix::from_diagonal(&DVector::from_column_slice(&self.p));
        let xr = DVector::from_column_slice(&self.x_ref);
        let ur = DVector::from_column_slice(&self.u_ref);
        let xt = DVector::from_column_slice(&self.x_term);
        let mut s_mat = p.clone();
        let mut s_vec = -(&p * &xt);
        let mut gains = Vec::with_capacity(self.horizon);
        for _ in 0..self.horizon {
            let qxx = &q + a.transpose() * &s_mat * &a;
            let quu = &r + b.transpose() * &s_mat * &b;
            let qux = b.transpose() * &s_mat * &a;
            let qx = -(&q * &xr) + a.transpose() * &s_vec;
            let qu = -(&r * &ur) + b.transpose() * &s_vec;
            let chol = nalgebra::Cholesky::new(quu).expect("Q_uu is SPD for R > 0");
            let big_k = -chol.solve(&qux);
            let small_k = -chol.solve(&qu);
            s_mat = &qxx + qux.transpose() * &big_k;
            s_mat = (&s_mat + s_mat.transpose()) * 0.5;
            s_vec = qx + qux.transpose() * &small_k;
            gains.push((big_k, small_k));
        }
        gains.reverse();
        let mut x = DVector::from_column_slice(&self.x0);
        let mut us = Vec::with_capacity(self.horizon);
        let mut cost = 0.0;
        for (big_k, small_k) in &gains {
            let u = big_k * &x + small_k;
            let dx = &x - &xr;
            let du = &u - &ur;
            cost += 0.5 * (dx.dot(&(&q * &dx)) + du.dot(&(&r * &du)));
            x = &a * &x + &b * &u;
            us.push(u.iter().copied().collect());
        }
        let dx = &x - &xt;
        cost += 0.5 * dx.dot(&(&p * &dx));
        (us, cost)
    }
}

fn one_newton_step() -> Settings {
    Settings::default()
        .with_lambda_init(0.0)
        .with_max_iterations(1)
}

fn check_optimum(
    name: &str,
    sol: &SolveResult,
    us_opt: &[Vec<f64>],
    j_opt: f64,
) -> Result<(), TestCaseError> {
    prop_assert_eq!(sol.iterations, 1, "{}: {:?}", name, sol.status);
    prop_assert!(
        sol.log.len() == 1 && sol.log[0].accepted && sol.log[0].alpha == 1.0,
        "{name}: the single step must be the full step α = 1: {:?}",
        sol.log
    );
    prop_assert_eq!(sol.log[0].lambda, 0.0, "{}: λ must stay 0", name);
    let u_scale = us_opt.iter().flatten().fold(1f64, |m, v| m.max(v.abs()));
    for (k, (u, u_opt)) in sol.us.iter().zip(us_opt).enumerate() {
        for (i, (a, b)) in u.iter().zip(u_opt).enumerate() {
            prop_assert!(
                (a - b).abs() <= 1e-9 * u_scale,
                "{name}: u[{k}][{i}] = {a} vs Riccati {b} (scale {u_scale})"
            );
        }
    }
    prop_assert!(
        (sol.cost - j_opt).abs() <= 1e-9 * j_opt.abs().max(1.0),
        "{name}: J = {} vs Riccati {j_opt}",
        sol.cost
    );
    Ok(())
}

proptest! {
    #![proptest_config(config(128))]

    #[test]
    fn one_full_step_solves_random_lq_problems_exactly(lq in lq_problem()) {
        let problem = lq.problem();
        let (us_opt, j_opt) = lq.riccati();
        prop_assert!(j_opt.is_finite());

        let sol = ilqr::solve(&problem, one_newton_step(), &lq.us_init).unwrap();
        check_optimum("ilqr", &sol, &us_opt, j_opt)?;

        for path in [SecondOrderPath::Contracted, SecondOrderPath::Tensor] {
            let options = DdpOptions { strategy: DdpStrategy::Exact, path };
            let sol = ddp::solve(&problem, one_newton_step(), options, &lq.us_init).unwrap();
            check_optimum(&format!("ddp exact {path:?}"), &sol, &us_opt, j_opt)?;
        }
        // The default DDP options, too.
        let sol = ddp::solve(&problem, one_newton_step(), DdpOptions::default(), &lq.us_init)
            .unwrap();
        check_optimum("ddp default", &sol, &us_opt, j_opt)?;
    }
}

// ---------------------------------------------------------------------------------------
// (b) Second-order derivative engines on random smooth nonlinear dynamics
// ---------------------------------------------------------------------------------------

/// `x⁺ᵢ = xᵢ + dt·(Σⱼ Cᵢⱼ tanh((W x + V u + b)ⱼ) + αᵢ sin(xᵢ)·u_{i mod nu} + βᵢ x_{i+1}²)`.
#[derive(Debug, Clone)]
struct TanhNet {
    nx: usize,
    nu: usize,
    dt: f64,
    w: Vec<f64>,
    v: Vec<f64>,
    b: Vec<f64>,
    c: Vec<f64>,
    alpha: Vec<f64>,
    beta: Vec<f64>,
}

impl Dynamics for TanhNet {
    type Data<T: Scalar> = Vec<T>;
    fn nx(&self) -> usize {
        self.nx
    }
    fn nu(&self) -> usize {
        self.nu
    }
    fn create_data<T: Scalar>(&self) -> Vec<T> {
        vec![T::from(0.0); self.nx]
    }
    fn step<T: Scalar>(&self, hidden: &mut Vec<T>, x: &[T], u: &[T], xnext: &mut [T]) {
        let (nx, nu) = (self.nx, self.nu);
        for j in 0..nx {
            let mut s = T::from(self.b[j]);
            for k in 0..nx {
                s += x[k] * self.w[j * nx + k];
            }
            for k in 0..nu {
                s += u[k] * self.v[j * nu + k];
            }
            hidden[j] = s.tanh();
        }
        for i in 0..nx {
            let mut d = x[i].sin() * u[i % nu] * self.alpha[i];
            let xn = x[(i + 1) % nx];
            d += xn * xn * self.beta[i];
            for j in 0..nx {
                d += hidden[j] * self.c[i * nx + j];
            }
            xnext[i] = x[i] + d * self.dt;
        }
    }
}

fn tanh_net() -> impl Strategy<Value = TanhNet> {
    (1usize..5, 1usize..4).prop_flat_map(|(nx, nu)| {
        (
            0.01..0.5f64,
            prop::collection::vec(-1.5..1.5f64, nx * nx),
            prop::collection::vec(-1.5..1.5f64, nx * nu),
            prop::collection::vec(-0.5..0.5f64, nx),
            prop::collection::vec(-2.0..2.0f64, nx * nx),
            prop::collection::vec(-1.0..1.0f64, nx),
            prop::collection::vec(-1.0..1.0f64, nx),
        )
            .prop_map(move |(dt, w, v, b, c, alpha, beta)| TanhNet {
                nx,
                nu,
                dt,
                w,
                v,
                b,
                c,
                alpha,
                beta,
            })
    })
}

/// A coupled second-order system for the `Discretized` fast paths:
/// `aᵢ = −kᵢ sin(qᵢ) − dᵢ vᵢ·|v|²/(1+|v|²) + Σⱼ Gᵢⱼ tanh(q_j + u_{j mod nu}) + cᵢ q_{i+1} v_i
///       + u_{i mod nu} cos(q_i)`.
#[derive(Debug, Clone)]
struct Coupled {
    nq: usize,
    nu: usize,
    k: Vec<f64>,
    d: Vec<f64>,
    g: Vec<f64>,
    c: Vec<f64>,
}

impl SecondOrderSystem for Coupled {
    type Data<T: Scalar> = ();
    fn nq(&self) -> usize {
        self.nq
    }
    fn nu(&self) -> usize {
        self.nu
    }
    fn create_data<T: Scalar>(&self) {}
    fn acceleration<T: Scalar>(&self, _: &mut (), q: &[T], v: &[T], u: &[T], acc: &mut [T]) {
        let n = self.nq;
        let mut v2 = T::from(0.0);
        for vi in v {
            v2 += *vi * *vi;
        }
        let sat = v2 / (v2 + 1.0);
        for i in 0..n {
            let mut a = -(q[i].sin() * self.k[i]) - v[i] * sat * self.d[i];
            for j in 0..n {
                a += (q[j] + u[j % self.nu]).tanh() * self.g[i * n + j];
            }
            a += q[(i + 1) % n] * v[i] * self.c[i] + u[i % self.nu] * q[i].cos();
            acc[i] = a;
        }
    }
}

fn coupled() -> impl Strategy<Value = (Coupled, f64, usize)> {
    (1usize..4, 1usize..3).prop_flat_map(|(nq, nu)| {
        (
            prop::collection::vec(0.1..10.0f64, nq),
            prop::collection::vec(0.0..2.0f64, nq),
            prop::collection::vec(-2.0..2.0f64, nq * nq),
            prop::collection::vec(-1.0..1.0f64, nq),
            0.005..0.2f64,
            0usize..3,
        )
            .prop_map(move |(k, d, g, c, dt, integ)| (Coupled { nq, nu, k, d, g, c }, dt, integ))
    })
}

fn point(n: usize) -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(-1.5..1.5f64, n)
}

fn jac<D: Dynamics>(model: &D, x: &[f64], u: &[f64]) -> (Mat<f64>, Mat<f64>) {
    let (nx, nu) = (model.nx(), model.nu());
    let mut ad = DynamicsDerivatives::new(model);
    let mut fx = Mat::zeros(nx, nx);
    let mut fu = Mat::zeros(nx, nu);
    ad.jacobians(model, x, u, fx.as_mut(), fu.as_mut());
    (fx, fu)
}

fn mat_amax(m: &Mat<f64>) -> f64 {
    let mut s = 0f64;
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            s = s.max(m[(i, j)].abs());
        }
    }
    s
}

/// Every check of (b) for one model at one point `z = (x, u)` with contraction vector λ.
fn check_second_order<D: Dynamics>(
    model: &D,
    z: &[f64],
    lambda: &[f64],
) -> Result<(), TestCaseError> {
    let (nx, nu) = (model.nx(), model.nu());
    let nz = nx + nu;
    let (x, u) = (&z[..nx], &z[nx..nz]);
    let mut ad = DynamicsDerivatives::new(model);

    // Jacobians: fast path vs reference (rounding) and vs central differences of f.
    let (fx, fu) = jac(model, x, u);
    let mut fx_ref = Mat::zeros(nx, nx);
    let mut fu_ref = Mat::zeros(nx, nu);
    ad.jacobians_reference(model, x, u, fx_ref.as_mut(), fu_ref.as_mut());
    let js = 1f64.max(mat_amax(&fx)).max(mat_amax(&fu));
    let h = 1e-5;
    let mut out_p = vec![0.0; nx];
    let mut out_m = vec![0.0; nx];
    for c in 0..nz {
        let (mut zp, mut zm) = (z.to_vec(), z.to_vec());
        zp[c] += h;
        zm[c] -= h;
        ad.eval(model, &zp[..nx], &zp[nx..], &mut out_p);
        ad.eval(model, &zm[..nx], &zm[nx..], &mut out_m);
        for i in 0..nx {
            let fd = (out_p[i] - out_m[i]) / (2.0 * h);
            let (j, jr) = if c < nx {
                (fx[(i, c)], fx_ref[(i, c)])
            } else {
                (fu[(i, c - nx)], fu_ref[(i, c - nx)])
            };
            prop_assert!(
                (j - jr).abs() <= 1e-12 * js,
                "jacobians vs jacobians_reference ({i},{c}): {j} vs {jr}"
            );
            prop_assert!(
                (j - fd).abs() <= 1e-6 * js,
                "∂f_{i}/∂z_{c}: AD {j} vs FD {fd} (scale {js})"
            );
        }
    }

    // Tensors.
    let mut t = SecondOrderTensors::zeros(nx, nu);
    ad.tensors(model, x, u, &mut t);
    let t_at = |i: usize, a: usize, b: usize| -> f64 {
        // ∂²f_i/∂z_a∂z_b from the three blocks.
        match (a < nx, b < nx) {
            (true, true) => t.fxx.get(i, a, b),
            (false, true) => t.fux.get(i, a - nx, b),
            (true, false) => t.fux.get(i, b - nx, a),
            (false, false) => t.fuu.get(i, a - nx, b - nx),
        }
    };
    let mut ts = 1f64;
    for i in 0..nx {
        for a in 0..nz {
            for b in 0..nz {
                ts = ts.max(t_at(i, a, b).abs());
            }
        }
    }
    // Tensors vs central differences (along z_b) of the Jacobian columns z_a.
    for b in 0..nz {
        let (mut zp, mut zm) = (z.to_vec(), z.to_vec());
        zp[b] += h;
        zm[b] -= h;
        let (fxp, fup) = jac(model, &zp[..nx], &zp[nx..]);
        let (fxm, fum) = jac(model, &zm[..nx], &zm[nx..]);
        for a in 0..nz {
            for i in 0..nx {
                let (jp, jm) = if a < nx {
                    (fxp[(i, a)], fxm[(i, a)])
                } else {
                    (fup[(i, a - nx)], fum[(i, a - nx)])
                };
                let fd = (jp - jm) / (2.0 * h);
                let tv = t_at(i, a, b);
                prop_assert!(
                    (tv - fd).abs() <= 1e-6 * ts,
                    "∂²f_{i}/∂z_{a}∂z_{b}: tensor {tv} vs FD of Jacobians {fd} (scale {ts})"
                );
            }
        }
    }

    // Contracted Hessian (fast path where the model has one) vs the tensors' contraction,
    // both computed by the test by hand and by SecondOrderTensors::contract.
    let mut hxx = Mat::zeros(nx, nx);
    let mut hux = Mat::zeros(nu, nx);
    let mut huu = Mat::zeros(nu, nu);
    ad.contracted_hessian(
        model,
        x,
        u,
        lambda,
        hxx.as_mut(),
        hux.as_mut(),
        huu.as_mut(),
    );
    let mut cxx = Mat::zeros(nx, nx);
    let mut cux = Mat::zeros(nu, nx);
    let mut cuu = Mat::zeros(nu, nu);
    t.contract(lambda, cxx.as_mut(), cux.as_mut(), cuu.as_mut(), false);
    let mut rxx = Mat::zeros(nx, nx);
    let mut rux = Mat::zeros(nu, nx);
    let mut ruu = Mat::zeros(nu, nu);
    ad.contracted_hessian_reference(
        model,
        x,
        u,
        lambda,
        rxx.as_mut(),
        rux.as_mut(),
        ruu.as_mut(),
    );
    let hs = 1f64
        .max(mat_amax(&cxx))
        .max(mat_amax(&cux))
        .max(mat_amax(&cuu));
    for a in 0..nz {
        for b in 0..nz {
            let by_hand: f64 = (0..nx).map(|i| lambda[i] * t_at(i, a, b)).sum();
            let (got, contracted, reference) = match (a < nx, b < nx) {
                (true, true) => (hxx[(a, b)], cxx[(a, b)], rxx[(a, b)]),
                (false, true) => (hux[(a - nx, b)], cux[(a - nx, b)], rux[(a - nx, b)]),
                (true, false) => continue, // the xu block is the transpose of ux
                (false, false) => (
                    huu[(a - nx, b - nx)],
                    cuu[(a - nx, b - nx)],
                    ruu[(a - nx, b - nx)],
                ),
            };
            prop_assert!(
                (got - by_hand).abs() <= 1e-10 * hs,
                "contracted_hessian ({a},{b}) = {got} vs Σ λᵢ tensorᵢ = {by_hand}"
            );
            prop_assert!(
                (contracted - by_hand).abs() <= 1e-10 * hs,
                "SecondOrderTensors::contract ({a},{b}) = {contracted} vs by hand {by_hand}"
            );
            prop_assert!(
                (reference - by_hand).abs() <= 1e-10 * hs,
                "contracted_hessian_reference ({a},{b}) = {reference} vs {by_hand}"
            );
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(config(64))]

    #[test]
    fn tanh_net_second_order_derivatives(
        model in tanh_net(),
        z in point(8),
        lambda in prop::collection::vec(-2.0..2.0f64, 4),
    ) {
        let nz = model.nx + model.nu;
        check_second_order(&model, &z[..nz], &lambda[..model.nx])?;
    }

    #[test]
    fn discretized_system_second_order_derivatives(
        (system, dt, integ) in coupled(),
        z in point(9),
        lambda in prop::collection::vec(-2.0..2.0f64, 6),
    ) {
        let integrator = [Integrator::Euler, Integrator::SemiImplicitEuler, Integrator::Rk4][integ];
        let (nq, nu) = (system.nq, system.nu);
        let model = Discretized::new(system, integrator, dt).unwrap();
        let nz = 2 * nq + nu;
        check_second_order(&model, &z[..nz], &lambda[..2 * nq])?;
    }
}
