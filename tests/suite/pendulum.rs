//! The lesson's pendulum: AD against the hand-derived linearization, and the optima of the
//! `pendulum` and `swingup` problems (J* from IPOPT, given in the issue).

use ddpkit::ad::{Dynamics, DynamicsDerivatives};
use ddpkit::ddp::{self, DdpOptions, SecondOrderPath, Strategy};
use ddpkit::ilqr;
use ddpkit::linalg::Mat;
use ddpkit::ocp::Settings;
use ddpkit::problems::PendulumSpec;

const PENDULUM_OPT: f64 = 77.2491123213;
const SWINGUP_OPT: f64 = 63.0261541366;

/// The lesson's `linearize_dynamics` (section 8), transcribed.
fn seed_linearization(x: [f64; 2], _u: f64) -> ([[f64; 2]; 2], [f64; 2]) {
    let (m, l, g, dt) = (1.0, 1.0, 9.81, 0.01);
    let ddtheta_dtheta = (-g / l) * x[0].cos();
    let ddtheta_du = 1.0 / (m * l * l);
    (
        [[1.0, dt], [dt * ddtheta_dtheta, 1.0]],
        [0.0, dt * ddtheta_du],
    )
}

#[test]
fn ad_jacobians_equal_the_seed_linearization() {
    let built = PendulumSpec::lesson().built().unwrap();
    let f = built.problem.dynamics();
    let mut ad = DynamicsDerivatives::new(f);
    let (mut fx, mut fu) = (Mat::zeros(2, 2), Mat::zeros(2, 1));
    for (x, u) in [([0.5, 0.0], 0.0), ([-2.0, 3.1], 1.7), ([3.0, -0.2], -4.0)] {
        ad.jacobians(f, &x, &[u], fx.as_mut(), fu.as_mut());
        let (sx, su) = seed_linearization(x, u);
        for i in 0..2 {
            for j in 0..2 {
                assert!((fx[(i, j)] - sx[i][j]).abs() <= 1e-12, "f_x({i},{j})");
            }
            assert!((fu[(i, 0)] - su[i]).abs() <= 1e-12, "f_u({i})");
        }
        // And the step itself is the lesson's `dynamics` (with u a scalar, as the math says).
        let mut d = f.create_data::<f64>();
        let mut xn = [0.0; 2];
        f.step(&mut d, &x, &[u], &mut xn);
        let dd = -9.81 * x[0].sin() + u;
        assert_eq!(xn, [x[0] + 0.01 * x[1], x[1] + 0.01 * dd]);
    }
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

#[test]
fn pendulum_reaches_the_ipopt_optimum() {
    let built = PendulumSpec::lesson().built().unwrap();
    let il = ilqr::solve(&built.problem, Settings::default(), &built.us_init).unwrap();
    assert!(il.status.converged(), "{:?}", il.status);
    assert!(
        il.iterations <= 10,
        "iLQR took {} iterations",
        il.iterations
    );
    assert!(rel(il.cost, PENDULUM_OPT) <= 1e-9, "iLQR J = {}", il.cost);
    let d = ddp::solve(
        &built.problem,
        Settings::default(),
        DdpOptions::default(),
        &built.us_init,
    )
    .unwrap();
    assert!(d.status.converged());
    assert!(rel(d.cost, PENDULUM_OPT) <= 1e-9, "DDP J = {}", d.cost);
    // The returned trajectory is a rollout of the returned controls.
    let f = built.problem.dynamics();
    let mut data = f.create_data::<f64>();
    let mut x = built.problem.x0().to_vec();
    for (k, u) in d.us.iter().enumerate() {
        let mut xn = vec![0.0; 2];
        f.step(&mut data, &x, u, &mut xn);
        x = xn;
        assert_eq!(x, d.xs[k + 1]);
    }
    assert_eq!(d.gains.len(), 300);
    assert_eq!(d.log.len(), d.iterations);
}

#[test]
fn swingup_all_solvers_reach_the_optimum_and_ddp_is_faster_than_ilqr() {
    let built = PendulumSpec::swingup().built().unwrap();
    let s = Settings::default();
    let il = ilqr::solve(&built.problem, s.clone(), &built.us_init).unwrap();
    let dd = ddp::solve(
        &built.problem,
        s.clone(),
        DdpOptions::default(),
        &built.us_init,
    )
    .unwrap();
    let exact = DdpOptions {
        strategy: Strategy::Exact,
        ..Default::default()
    };
    let de = ddp::solve(&built.problem, s.clone(), exact, &built.us_init).unwrap();
    for (name, r) in [("ilqr", &il), ("ddp", &dd), ("ddp-exact", &de)] {
        assert!(r.status.converged(), "{name}: {:?}", r.status);
        assert!(rel(r.cost, SWINGUP_OPT) <= 1e-9, "{name}: J = {}", r.cost);
    }
    assert!(
        dd.iterations < il.iterations,
        "ddp {} vs ilqr {}",
        dd.iterations,
        il.iterations
    );
}

#[test]
fn tensor_and_contracted_paths_give_the_same_ddp_iterates() {
    let built = PendulumSpec::swingup().built().unwrap();
    let s = Settings::default().with_max_iterations(6);
    let run = |path| {
        let o = DdpOptions {
            strategy: Strategy::Exact,
            path,
        };
        ddp::solve(&built.problem, s.clone(), o, &built.us_init).unwrap()
    };
    let a = run(SecondOrderPath::Contracted);
    let b = run(SecondOrderPath::Tensor);
    assert_eq!(a.iterations, b.iterations);
    assert!((a.cost - b.cost).abs() <= 1e-10 * a.cost.abs());
    for (ua, ub) in a.us.iter().zip(&b.us) {
        assert!((ua[0] - ub[0]).abs() <= 1e-10, "{} vs {}", ua[0], ub[0]);
    }
    for (ga, gb) in a.gains.iter().zip(&b.gains) {
        for j in 0..2 {
            assert!((ga[(0, j)] - gb[(0, j)]).abs() <= 1e-8 * (1.0 + ga[(0, j)].abs()));
        }
    }
}

#[test]
fn a_reused_ddp_solver_starts_each_solve_in_its_initial_phase() {
    // The globalized strategy switches to the exact phase during a solve; solving again with
    // the same solver must start over with Gauss–Newton steps and give the same iterates.
    let built = PendulumSpec::swingup().built().unwrap();
    let mut solver = ddp::ddp(&built.problem, Settings::default(), DdpOptions::default()).unwrap();
    let a = solver.solve(&built.us_init).unwrap();
    let b = solver.solve(&built.us_init).unwrap();
    assert_eq!(a.iterations, b.iterations);
    assert_eq!(a.cost, b.cost);
    assert_eq!(a.log[0].phase, ddpkit::ocp::Phase::GaussNewton);
    assert_eq!(b.log[0].phase, ddpkit::ocp::Phase::GaussNewton);
}

/// A large initial λ makes the gains tiny, k ≈ −Q_u/λ, and so the predicted reduction
/// ΔJ_exp ≈ ½‖Q_u‖²/λ, far from the optimum. The reduction test counts only once λ is back at
/// `lambda_min` or below (before session 21, `lambda_init = 1e14` gave `converged (expected
/// reduction)` at the initial guess, 0 iterations, with ‖∇J‖ far above the tolerance). Every
/// solver reaches the IPOPT optimum from there.
#[test]
fn a_large_initial_lambda_is_not_mistaken_for_convergence() {
    let built = PendulumSpec::lesson().built().unwrap();
    let settings = Settings::default()
        .with_lambda_max(1e20)
        .with_lambda_init(1e14);
    let runs = [
        (
            "ilqr",
            ilqr::solve(&built.problem, settings.clone(), &built.us_init).unwrap(),
        ),
        (
            "ddp",
            ddp::solve(
                &built.problem,
                settings.clone(),
                DdpOptions::default(),
                &built.us_init,
            )
            .unwrap(),
        ),
        (
            "ddp-exact",
            ddp::solve(
                &built.problem,
                settings.clone(),
                DdpOptions {
                    strategy: Strategy::Exact,
                    ..DdpOptions::default()
                },
                &built.us_init,
            )
            .unwrap(),
        ),
    ];
    for (name, r) in runs {
        assert!(r.status.converged(), "{name}: {:?}", r.status);
        assert!(r.iterations > 0, "{name}");
        assert!(rel(r.cost, PENDULUM_OPT) <= 1e-9, "{name}: J = {}", r.cost);
        assert!(
            r.gradient_norm <= 1e-6,
            "{name}: |grad| = {:e}",
            r.gradient_norm
        );
    }
}

/// A solve stopped by `max_iterations` at a trajectory that passes the gradient test reports
/// `Converged { test: Gradient }`, as the next iteration's first test would: each of these
/// solves, converged by the gradient test after n iterations, is repeated with
/// `max_iterations = n` and ends at the same trajectory with the same status (session 22;
/// before, `IterationLimit` with a gradient below the tolerance).
#[test]
fn a_gradient_convergence_at_the_iteration_cap_is_reported() {
    use ddpkit::ocp::{ConvergenceTest, Status};
    let gradient = Status::Converged {
        test: ConvergenceTest::Gradient,
    };
    let mut found = 0;
    for spec in [PendulumSpec::lesson(), PendulumSpec::swingup()] {
        let built = spec.built().unwrap();
        let solve = |s: Settings, strategy: Option<Strategy>| match strategy {
            None => ilqr::solve(&built.problem, s, &built.us_init).unwrap(),
            Some(strategy) => ddp::solve(
                &built.problem,
                s,
                DdpOptions {
                    strategy,
                    ..DdpOptions::default()
                },
                &built.us_init,
            )
            .unwrap(),
        };
        for strategy in [
            None,
            Some(DdpOptions::default().strategy),
            Some(Strategy::Exact),
        ] {
            let full = solve(Settings::default(), strategy);
            if full.status != gradient || full.iterations == 0 {
                continue;
            }
            found += 1;
            let capped = solve(
                Settings::default().with_max_iterations(full.iterations),
                strategy,
            );
            assert_eq!(capped.status, gradient, "{strategy:?}");
            assert_eq!(capped.iterations, full.iterations);
            assert_eq!(capped.cost.to_bits(), full.cost.to_bits());
            assert_eq!(capped.us, full.us);
            assert_eq!(capped.gradient_norm.to_bits(), full.gradient_norm.to_bits());
            // One iteration fewer stays an iteration limit: the gradient is not yet small.
            let short = solve(
                Settings::default().with_max_iterations(full.iterations - 1),
                strategy,
            );
            assert_eq!(short.status, Status::IterationLimit, "{strategy:?}");
        }
    }
    assert!(found > 0, "no solve converged by the gradient test");
}
