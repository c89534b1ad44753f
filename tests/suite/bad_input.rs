//! Bad input through the library API returns typed errors, never panics.

use ddpkit::ad::{AdError, Discretized, Integrator};
use ddpkit::ilqr;
use ddpkit::ocp::{Problem, ProblemError, QuadraticCost, Settings};
use ddpkit::problems::{Pendulum, PendulumSpec};

/// The items of this file's one-state, one-control test models (no workspace), `Dynamics` and
/// `Cost` alike.
macro_rules! one_state_one_control {
    () => {
        type Data<T: ddpkit::ad::Scalar> = ();
        fn nx(&self) -> usize {
            1
        }
        fn nu(&self) -> usize {
            1
        }
        fn create_data<T: ddpkit::ad::Scalar>(&self) {}
    };
}

fn pendulum_dynamics() -> Discretized<Pendulum> {
    Discretized::new(Pendulum::default(), Integrator::Euler, 0.01).unwrap()
}

fn costs() -> (QuadraticCost, QuadraticCost) {
    (
        QuadraticCost::new(vec![10.0, 1.0], vec![0.1], vec![0.0; 2], vec![0.0]).unwrap(),
        QuadraticCost::terminal(vec![50.0, 5.0], vec![0.0; 2]).unwrap(),
    )
}

#[test]
fn mismatched_dimensions() {
    let (run, term) = costs();
    let e = Problem::new(
        pendulum_dynamics(),
        run.clone(),
        term.clone(),
        vec![0.5],
        10,
    )
    .unwrap_err();
    assert!(matches!(e, ProblemError::Dimension { ref what, expected: 2, got: 1 } if what == "x0"));
    let wrong_run = QuadraticCost::new(vec![1.0; 3], vec![0.1], vec![0.0; 3], vec![0.0]).unwrap();
    let e = Problem::new(
        pendulum_dynamics(),
        wrong_run,
        term.clone(),
        vec![0.5, 0.0],
        10,
    )
    .unwrap_err();
    assert!(
        matches!(
            e,
            ProblemError::Dimension {
                expected: 2,
                got: 3,
                ..
            }
        ),
        "{e}"
    );
    let wrong_u =
        QuadraticCost::new(vec![1.0; 2], vec![0.1; 2], vec![0.0; 2], vec![0.0; 2]).unwrap();
    assert!(matches!(
        Problem::new(
            pendulum_dynamics(),
            wrong_u,
            term.clone(),
            vec![0.5, 0.0],
            10
        ),
        Err(ProblemError::Dimension {
            expected: 1,
            got: 2,
            ..
        })
    ));
    // A "terminal" cost with a control.
    assert!(matches!(
        Problem::new(
            pendulum_dynamics(),
            run.clone(),
            run.clone(),
            vec![0.5, 0.0],
            10
        ),
        Err(ProblemError::Dimension {
            expected: 0,
            got: 1,
            ..
        })
    ));
    assert!(matches!(
        QuadraticCost::new(vec![1.0; 2], vec![0.1], vec![0.0; 3], vec![0.0]),
        Err(ProblemError::Dimension { .. })
    ));
    // Initial controls of the wrong shape.
    let p = Problem::new(pendulum_dynamics(), run, term, vec![0.5, 0.0], 10).unwrap();
    let e = ilqr::solve(&p, Settings::default(), &vec![vec![0.0]; 9]).unwrap_err();
    assert!(matches!(
        e,
        ProblemError::Dimension {
            expected: 10,
            got: 9,
            ..
        }
    ));
    let mut us = vec![vec![0.0]; 10];
    us[4] = vec![0.0, 1.0];
    let e = ilqr::solve(&p, Settings::default(), &us).unwrap_err();
    assert!(e.to_string().contains("u_init[4]"), "{e}");
    us[4] = vec![f64::NAN];
    assert!(matches!(
        ilqr::solve(&p, Settings::default(), &us),
        Err(ProblemError::NonFinite { index: 0, .. })
    ));
}

#[test]
fn non_finite_x0() {
    let (run, term) = costs();
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let e = Problem::new(
            pendulum_dynamics(),
            run.clone(),
            term.clone(),
            vec![0.5, bad],
            10,
        )
        .unwrap_err();
        assert!(matches!(e, ProblemError::NonFinite { ref what, index: 1, .. } if what == "x0"));
    }
}

#[test]
fn empty_horizon() {
    let (run, term) = costs();
    assert_eq!(
        Problem::new(pendulum_dynamics(), run, term, vec![0.5, 0.0], 0).unwrap_err(),
        ProblemError::EmptyHorizon
    );
    let mut spec = PendulumSpec::lesson();
    spec.horizon = 0;
    assert!(matches!(spec.build(), Err(ProblemError::EmptyHorizon)));
}

#[test]
fn non_positive_time_step() {
    for dt in [0.0, -0.01, f64::NAN] {
        assert!(matches!(
            Discretized::new(Pendulum::default(), Integrator::Euler, dt),
            Err(AdError::InvalidParameter { name: "dt", .. })
        ));
        let mut spec = PendulumSpec::lesson();
        spec.dt = dt;
        assert!(matches!(
            spec.build(),
            Err(ProblemError::InvalidSetting { name: "dt", .. })
        ));
    }
    // Extreme values print short, as the settings' do.
    let e = Discretized::new(Pendulum::default(), Integrator::Euler, -1e308).unwrap_err();
    assert_eq!(
        e.to_string(),
        "invalid dt = -1e308: expected a finite time step > 0"
    );
    let mut spec = PendulumSpec::lesson();
    spec.dt = -1e308;
    assert_eq!(
        spec.build().unwrap_err().to_string(),
        "invalid setting dt = -1e308: expected a finite time step > 0"
    );
}

#[test]
fn negative_or_non_finite_weights() {
    for w in [-1.0, f64::NAN, f64::INFINITY] {
        let e = QuadraticCost::new(vec![1.0, w], vec![0.1], vec![0.0; 2], vec![0.0]).unwrap_err();
        assert!(
            matches!(e, ProblemError::InvalidWeight { index: 1, .. }),
            "{e}"
        );
        let e = QuadraticCost::new(vec![1.0, 1.0], vec![w], vec![0.0; 2], vec![0.0]).unwrap_err();
        assert!(matches!(e, ProblemError::InvalidWeight { index: 0, .. }));
        assert!(QuadraticCost::terminal(vec![w, 1.0], vec![0.0; 2]).is_err());
        let mut spec = PendulumSpec::lesson();
        spec.r = w;
        assert!(matches!(
            spec.build(),
            Err(ProblemError::InvalidWeight { .. })
        ));
    }
    assert!(QuadraticCost::new(vec![1.0; 2], vec![0.1], vec![0.0, f64::NAN], vec![0.0]).is_err());
}

#[test]
fn invalid_settings() {
    let built = PendulumSpec::lesson().built().unwrap();
    for s in [
        Settings::default().with_max_iterations(0),
        Settings::default().with_gradient_tolerance(-1.0),
        Settings::default().with_lambda_factor(1.0),
        Settings::default().with_line_search_steps(0),
        Settings::default().with_armijo(1.5),
        Settings::default().with_threads(0),
        Settings::default().with_threads(ddpkit::ocp::MAX_THREADS + 1),
        Settings::default().with_lambda_min(0.0),
        Settings::default().with_max_workspace_bytes(0),
    ] {
        assert!(matches!(
            ilqr::solve(&built.problem, s, &built.us_init),
            Err(ProblemError::InvalidSetting { .. })
        ));
    }
}

#[test]
fn non_finite_rollout_is_a_numerical_failure_with_the_knot() {
    let built = PendulumSpec::lesson().built().unwrap();
    let mut us = vec![vec![0.1]; built.us_init.len()];
    us[7] = vec![1e200]; // ½·R·u² overflows at knot 7
    let r = ilqr::solve(&built.problem, Settings::default(), &us).unwrap();
    assert_eq!(r.status, ddpkit::ocp::Status::NumericalFailure { knot: 7 });
    assert_eq!(r.iterations, 0);
    assert!(!r.status.converged());
    // The trajectory handed back is the one evaluated, with the controls as given, all of
    // them (the ones after the failure too), and the states the rollout did not reach NaN
    // (before session 19: the trial buffer's stale x0 and zero controls).
    assert_eq!(r.us, us);
    assert_eq!(r.xs.len(), 301);
    assert!(r.xs[..=8].iter().flatten().all(|v| v.is_finite()));
    assert_eq!(r.xs[7], {
        let mut x = built.problem.x0().to_vec();
        for u in &us[..7] {
            let mut next = x.clone();
            ddpkit::ad::DynamicsDerivatives::new(built.problem.dynamics()).eval(
                built.problem.dynamics(),
                &x,
                u,
                &mut next,
            );
            x = next;
        }
        x
    });
    assert!(r.xs[9..].iter().flatten().all(|v| v.is_nan()));
}

/// x⁺ = x + dt·(u + ln(2 − u)): NaN for u > 2, so a long step produces NaN states.
struct LogBarrier;

impl ddpkit::ad::Dynamics for LogBarrier {
    one_state_one_control!();
    fn step<T: ddpkit::ad::Scalar>(&self, _: &mut (), x: &[T], u: &[T], xn: &mut [T]) {
        xn[0] = x[0] + (u[0] + (-u[0] + 2.0).ln()) * 0.1;
    }
}

#[test]
fn steps_into_non_finite_territory_are_rejected() {
    // The target is far away and control is cheap: the first Newton step overshoots into
    // u > 2, where the dynamics return NaN. The line search must reject it and shrink α.
    let running = QuadraticCost::new(vec![0.0], vec![1e-3], vec![0.0], vec![0.0]).unwrap();
    let terminal = QuadraticCost::terminal(vec![10.0], vec![5.0]).unwrap();
    let p = Problem::new(LogBarrier, running, terminal, vec![0.0], 10).unwrap();
    // The optimum sits where f_u = 0 (u = 1, the most x⁺ can grow), which only the exact
    // second-order model sees: DDP.
    let r = ddpkit::ddp::solve(
        &p,
        Settings::default(),
        ddpkit::ddp::DdpOptions::default(),
        &vec![vec![0.0]; 10],
    )
    .unwrap();
    assert!(r.cost.is_finite());
    assert!(r.us.iter().all(|u| u[0] < 2.0 && u[0].is_finite()));
    assert!(
        r.log.iter().any(|l| l.accepted && l.alpha < 1.0),
        "some full step must have been rejected: {:?}",
        r.log.iter().map(|l| l.alpha).collect::<Vec<_>>()
    );
    assert!(r.status.converged(), "{:?}", r.status);
}

/// A horizon whose workspace exceeds `max_workspace_bytes` is refused before anything is
/// allocated: the Panda's 13,504 bytes per knot (tests/allocations.rs checks the estimate
/// against the allocator) and the part that does not grow with N (derivative engines, the
/// backward pass's buffers) at the limit's boundary, DDP's tensor
/// path with its tensors and its own engine, and a 10⁷-knot pendulum under the default 8 GiB
/// (about 26 GB; before the check, its allocation ran the machine out of memory).
#[test]
fn workspace_beyond_the_memory_limit() {
    use ddpkit::ddp::{self, DdpOptions, SecondOrderPath, Strategy};
    let arm = ddpkit::problems::ReachSpec::panda().build().unwrap();
    let p = &arm.problem;
    let limit = |bytes| Settings::default().with_max_workspace_bytes(bytes);
    let too_large = |e: ProblemError| match e {
        ProblemError::WorkspaceTooLarge {
            horizon,
            nx,
            nu,
            bytes,
            fixed_bytes,
            workers,
            limit,
        } => (horizon, nx, nu, bytes, fixed_bytes, workers, limit),
        e => panic!("{e}"),
    };
    // iLQR: 100 knots of 13,504 bytes and the part that does not grow with N (one worker's
    // dynamics and cost engines, the terminal cost's, the backward pass's buffers; exact
    // figures in tests/allocations.rs).
    let (_, _, _, ilqr_bytes, ilqr_fixed, workers, _) =
        too_large(ilqr::ilqr(p, limit(1)).err().unwrap());
    assert_eq!((ilqr_bytes - ilqr_fixed, workers), (100 * 13_504, 1));
    assert!((1_300_000..1_500_000).contains(&ilqr_fixed), "{ilqr_fixed}");
    assert!(ilqr::ilqr(p, limit(ilqr_bytes)).is_ok());
    let e = ilqr::ilqr(p, limit(ilqr_bytes - 1)).err().unwrap();
    assert_eq!(
        too_large(e),
        (100, 14, 7, ilqr_bytes, ilqr_fixed, 1, ilqr_bytes - 1)
    );
    // DDP adds its own engine and Hessian blocks (`ddp::workspace_bytes_fixed`).
    let ddp_fixed = ilqr_fixed + ddp::workspace_bytes_fixed(p.dynamics());
    let contracted = ilqr_bytes - ilqr_fixed + ddp_fixed;
    assert!(ddp::ddp(p, limit(contracted), DdpOptions::default()).is_ok());
    let e = ddp::ddp(p, limit(contracted - 1), DdpOptions::default())
        .err()
        .unwrap();
    assert_eq!(too_large(e).3, contracted);
    // The tensor path adds f_xx, f_ux, f_uu: 8·14·(14² + 14·7 + 7²) bytes and 3 blocks of 64.
    let tensor = DdpOptions {
        strategy: Strategy::Exact,
        path: SecondOrderPath::Tensor,
    };
    let with_tensors = contracted + 100 * (8 * 14 * 343 + 3 * 64);
    assert!(ddp::ddp(p, limit(with_tensors), tensor).is_ok());
    let e = ddp::ddp(p, limit(with_tensors - 1), tensor).err().unwrap();
    assert_eq!(
        too_large(e),
        (100, 14, 7, with_tensors, ddp_fixed, 1, with_tensors - 1)
    );
    let mib = |b: u64| b as f64 / 1048576.0;
    // Under 4 MiB the per-knot part is what does not fit (the fixed part is 1.8 MiB)...
    assert_eq!(
        ddp::ddp(p, limit(4 << 20), tensor)
            .err()
            .unwrap()
            .to_string(),
        format!(
            "horizon N = 100 (nx = 14, nu = 7): the solver's workspace would take about \
             {:.1} MiB ({:.1} MiB of it not growing with N: derivative workspaces, 1 worker \
             per solver, and the backward pass's buffers), above max_workspace_bytes = 4194304 \
             (4.0 MiB): expected a shorter horizon or a larger max_workspace_bytes",
            mib(with_tensors),
            mib(ddp_fixed)
        )
    );
    // ... and under 1 MiB the fixed part alone is over it.
    assert!(ddp::ddp(p, limit(1 << 20), tensor)
        .err()
        .unwrap()
        .to_string()
        .ends_with(
            "above max_workspace_bytes = 1048576 (1.0 MiB): expected a smaller model or a \
             larger max_workspace_bytes (its derivative workspaces alone exceed it)"
        ));
    // The default limit against a 10⁷-knot pendulum.
    let (running, terminal) = costs();
    let n = ddpkit::ocp::MAX_HORIZON;
    let p = Problem::new(pendulum_dynamics(), running, terminal, vec![0.5, 0.0], n).unwrap();
    let (horizon, nx, nu, bytes, _, _, limit) =
        too_large(ilqr::ilqr(&p, Settings::default()).err().unwrap());
    assert_eq!((horizon, nx, nu, limit), (n, 2, 1, 8 << 30));
    assert!(bytes > 2 * limit, "{bytes}");
    let e = ddp::ddp(&p, Settings::default(), DdpOptions::default())
        .err()
        .unwrap();
    assert!(matches!(e, ProblemError::WorkspaceTooLarge { .. }), "{e}");
}

/// A run of several solvers checks all of them before the first one runs: iLQR fits a 3 MB
/// limit on the Panda (1.35 MB per knot and 1.4 MB of engines and buffers), DDP's tensor path
/// does not (5.2 MB and 1.9 MB, and 0.14 MB for the iLQR result kept while it runs), and no
/// solver starts.
#[test]
fn every_solver_of_a_run_is_checked_before_the_first_runs() {
    use ddpkit::ddp::SecondOrderPath;
    use ddpkit::harness::{compare_reach_with, DdpTuning, SolverKind};
    let spec = ddpkit::problems::ReachSpec::panda();
    let tuning = DdpTuning {
        path: SecondOrderPath::Tensor,
        ..DdpTuning::default()
    };
    let settings = Settings::default().with_max_workspace_bytes(3_000_000);
    let mut started = Vec::new();
    let e = compare_reach_with(
        "panda-reach",
        &spec,
        &[SolverKind::Ilqr, SolverKind::Ddp],
        &settings,
        tuning,
        |_, kind| started.push(kind),
    )
    .err()
    .unwrap();
    // DDP's 7.1 MB and the iLQR result it would run beside (0.14 MB, with its end-effector
    // path): the figure of DDP's own refusal plus that result.
    let built = spec.build().unwrap();
    let ddp_alone = match ddpkit::ddp::ddp(
        &built.problem,
        settings.clone(),
        SolverKind::Ddp.ddp_options_with(tuning).unwrap(),
    ) {
        Err(ProblemError::WorkspaceTooLarge { bytes, .. }) => bytes,
        _ => panic!("DDP alone fits"),
    };
    let kept = ddpkit::ocp::result_bytes(14, 7, 100) + 24 * 100;
    let expected = format!("about {:.1} MiB", (ddp_alone + kept) as f64 / 1048576.0);
    assert!(e.to_string().contains(&expected), "{e}");
    assert!(started.is_empty(), "{started:?} ran");
    // iLQR alone runs.
    let r = compare_reach_with(
        "panda-reach",
        &spec,
        &[SolverKind::Ilqr],
        &settings,
        tuning,
        |_, _| {},
    );
    assert!(r.is_ok());
}

/// A second-order workspace made for a system of another size, or whose tensors are not one
/// per knot, is an error from `Solver::new` (not an index panic in the first exact backward
/// pass), and its options are validated there too (not only by `ddp()`). One made with another
/// arm of the same size solves exactly as the problem's own (its workspaces are made from the
/// problem's dynamics). On the contracted path another horizon is accepted: it only moves the
/// bitwise-keyed last-knot cache (tests/suite/last_knot_cache.rs relies on that).
#[test]
fn second_order_workspace_must_fit_the_problem() {
    use ddpkit::ddp::{DdpOptions, SecondOrder, SecondOrderPath, Strategy};
    use ddpkit::ocp::Solver;
    let (running, terminal) = costs();
    let p = Problem::new(pendulum_dynamics(), running, terminal, vec![0.5, 0.0], 300).unwrap();
    let exact = DdpOptions {
        strategy: Strategy::Exact,
        path: SecondOrderPath::Tensor,
    };
    let dims = |curv| match Solver::new(&p, Settings::default(), curv) {
        Err(ProblemError::Dimension {
            what,
            expected,
            got,
        }) => (what, expected, got),
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("accepted"),
    };
    let (what, expected, got) = dims(SecondOrder::new(p.dynamics(), 1, exact));
    assert_eq!((expected, got), (300, 1));
    assert!(what.contains("horizon"), "{what}");
    let contracted = DdpOptions {
        path: SecondOrderPath::Contracted,
        ..exact
    };
    assert!(Solver::new(
        &p,
        Settings::default(),
        SecondOrder::new(p.dynamics(), 1, contracted)
    )
    .is_ok());
    // One tensor per knot: more is an error too (the tensors are formed at every knot).
    let (_, expected, got) = dims(SecondOrder::new(p.dynamics(), 301, exact));
    assert_eq!((expected, got), (300, 301));
    // Another arm: a workspace for the fixture arm's 8 states against the Panda's 14.
    let panda = ddpkit::problems::ReachSpec::panda().build().unwrap();
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/three_link_arm.urdf"
    );
    let arm = ddpkit::rbd::Model::from_urdf_file(path).unwrap();
    let small = Discretized::new(
        ddpkit::rbd::ocp::ArmDynamics::new(arm),
        Integrator::SemiImplicitEuler,
        0.01,
    )
    .unwrap();
    let n = panda.problem.horizon();
    match Solver::new(
        &panda.problem,
        Settings::default(),
        SecondOrder::new(&small, n, exact),
    ) {
        Err(ProblemError::Dimension {
            what,
            expected: 14,
            got: 8,
        }) => assert!(what.contains("state"), "{what}"),
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("accepted"),
    }
    // Another arm of the same size (a second load of the Panda): the curvature's workspaces
    // are made from the problem's own dynamics when the solver is built, so it solves exactly
    // as the problem's own curvature does (bitwise).
    let twin = Discretized::new(
        ddpkit::rbd::ocp::ArmDynamics::new(ddpkit::rbd::Model::panda()),
        Integrator::SemiImplicitEuler,
        0.01,
    )
    .unwrap();
    let two = Settings::default().with_max_iterations(2);
    let exact_default = DdpOptions {
        strategy: Strategy::Exact,
        ..Default::default()
    };
    let solved = |curv| {
        let mut s = Solver::new(&panda.problem, two.clone(), curv).unwrap();
        let r = s.solve(&panda.us_init).unwrap();
        let mut bits: Vec<u64> = r.xs.iter().flatten().map(|v| v.to_bits()).collect();
        bits.push(r.cost.to_bits());
        bits
    };
    assert_eq!(
        solved(SecondOrder::new(&twin, n, exact_default)),
        solved(SecondOrder::new(panda.problem.dynamics(), n, exact_default))
    );
    let bad_tau = DdpOptions {
        strategy: Strategy::Globalized { tau: f64::NAN },
        ..Default::default()
    };
    assert!(matches!(
        Solver::new(
            &p,
            Settings::default(),
            SecondOrder::new(p.dynamics(), 300, bad_tau)
        ),
        Err(ProblemError::InvalidSetting { name: "tau", .. })
    ));
    // The fitting workspace solves.
    let mut s = Solver::new(
        &p,
        Settings::default(),
        SecondOrder::new(p.dynamics(), 300, exact),
    )
    .unwrap();
    assert!(s.solve(&vec![vec![0.0]; 300]).unwrap().status.converged());
}

/// A knot offset whose terminal index `offset + N` overflows is an error (the costs would
/// otherwise see a wrapped index in release builds, and debug builds would panic).
#[test]
fn knot_offset_overflow_is_an_error() {
    let (running, terminal) = costs();
    let p = Problem::new(pendulum_dynamics(), running, terminal, vec![0.5, 0.0], 300).unwrap();
    let mut s = ilqr::ilqr(&p, Settings::default()).unwrap();
    assert!(matches!(
        s.set_knot_offset(usize::MAX - 299),
        Err(ProblemError::InvalidSetting {
            name: "knot offset",
            ..
        })
    ));
    s.set_knot_offset(usize::MAX - 300).unwrap();
    s.set_knot_offset(0).unwrap();
    assert!(s.solve(&vec![vec![0.0]; 300]).unwrap().status.converged());
}

/// A setting's error shows extreme values in scientific notation: `Display` printed every
/// digit (a 309-character `armijo = 1e308`, a 310-character `lambda_factor = 1e-308`).
#[test]
fn extreme_setting_values_print_short() {
    for (s, needle) in [
        (Settings::default().with_armijo(1e308), "armijo = 1e308"),
        (
            Settings::default().with_lambda_factor(1e-308),
            "lambda_factor = 1e-308",
        ),
        (
            Settings::default().with_gradient_tolerance(-2.5e-300),
            "gradient_tolerance = -2.5e-300",
        ),
        // Ordinary magnitudes as written.
        (Settings::default().with_armijo(2.0), "armijo = 2:"),
        (
            Settings::default().with_lambda_max(-1.0),
            "lambda_max = -1 (lambda_min = 0.000001)",
        ),
    ] {
        let msg = s.validate().unwrap_err().to_string();
        assert!(msg.contains(needle) && msg.len() < 120, "{msg}");
    }
}

/// x⁺ = 10²⁰⁰·x + u: finite derivatives everywhere, but the backward recursion overflows
/// (`Q_xx = ℓ_xx + f_x² V_xx'` is +∞ at the last knot, and `V_xx` there ∞ − ∞ = NaN).
struct Explosive;

impl ddpkit::ad::Dynamics for Explosive {
    one_state_one_control!();
    fn step<T: ddpkit::ad::Scalar>(&self, _: &mut (), x: &[T], u: &[T], xn: &mut [T]) {
        xn[0] = x[0] * 1e200 + u[0];
    }
}

/// A backward pass that overflows is a `NumericalFailure` at the knot whose expansion overflows
/// (N − 1 here: its `V_xx`; until session 23 the next knot, N − 2, which reads it, was named),
/// found in the first pass, with the nominal returned; no λ can mend it (before session 20 λ
/// was raised to `lambda_max`, 34 more passes, and the solve reported `RegularizationLimit`).
/// Both solvers, with and without control bounds.
#[test]
fn an_overflowing_backward_pass_is_a_numerical_failure() {
    let n = 12;
    let running = QuadraticCost::new(vec![1.0], vec![1.0], vec![0.0], vec![0.0]).unwrap();
    let terminal = QuadraticCost::terminal(vec![1.0], vec![1.0]).unwrap();
    let free = Problem::new(Explosive, running, terminal, vec![0.0], n).unwrap();
    let running = QuadraticCost::new(vec![1.0], vec![1.0], vec![0.0], vec![0.0]).unwrap();
    let terminal = QuadraticCost::terminal(vec![1.0], vec![1.0]).unwrap();
    let bounded = Problem::new(Explosive, running, terminal, vec![0.0], n)
        .unwrap()
        .with_control_bounds(ddpkit::ocp::ControlBounds::uniform(vec![-1.0], vec![1.0], n).unwrap())
        .unwrap();
    let guess = vec![vec![0.0]; n];
    let exact = ddpkit::ddp::DdpOptions {
        strategy: ddpkit::ddp::Strategy::Exact,
        ..Default::default()
    };
    for (label, p) in [("free", &free), ("bounded", &bounded)] {
        let results = [
            ("ilqr", ilqr::solve(p, Settings::default(), &guess).unwrap()),
            (
                "ddp-exact",
                ddpkit::ddp::solve(p, Settings::default(), exact, &guess).unwrap(),
            ),
        ];
        for (solver, r) in results {
            assert_eq!(
                r.status,
                ddpkit::ocp::Status::NumericalFailure { knot: n - 1 },
                "{solver}, {label}"
            );
            assert_eq!(r.iterations, 0, "{solver}, {label}");
            assert_eq!(r.log.len(), 0, "{solver}, {label}");
            assert_eq!(r.us, guess, "{solver}, {label}");
            assert!(r.xs.iter().all(|x| x[0] == 0.0), "{solver}, {label}");
            assert_eq!(r.cost, 0.5 * 1.0, "{solver}, {label}: ½·w_N·(0 − 1)²");
        }
    }
}

/// `x⁺ = x + u` whose second-order term has a NaN in its `u–x` block only (a model's
/// structured fast path, as a user's could): `Q_uu` and `Q_u` stay finite, `Q_ux`, and with it
/// `K` and `V_xx`, do not.
struct NanCrossTerm;

impl ddpkit::ad::Dynamics for NanCrossTerm {
    one_state_one_control!();
    fn step<T: ddpkit::ad::Scalar>(&self, _: &mut (), x: &[T], u: &[T], xn: &mut [T]) {
        xn[0] = x[0] + u[0];
    }
    fn contracted_hessian_structured(
        &self,
        _ws: ddpkit::ad::DynamicsWorkspace<'_, Self>,
        _x: &[f64],
        _u: &[f64],
        _lambda: &[f64],
        _first: Option<(
            ddpkit::linalg::MatRef<'_, f64>,
            ddpkit::linalg::MatRef<'_, f64>,
        )>,
        _record: &[f64],
        _cache: &[f64],
        mut hxx: ddpkit::linalg::MatMut<'_, f64>,
        mut hux: ddpkit::linalg::MatMut<'_, f64>,
        mut huu: ddpkit::linalg::MatMut<'_, f64>,
    ) -> bool {
        hxx.fill(0.0);
        hux.fill(f64::NAN);
        huu.fill(0.0);
        true
    }
}

/// A non-finite second-order term in `Q_ux` is a `NumericalFailure` at its knot, N − 1, in the
/// first pass. Before session 23 it was seen one knot later (N − 2, through `V_x`), and with a
/// single knot not at all: `K₀ = NaN` made every trial rollout NaN (`NaN · 0`), λ climbed
/// through the line-search failures and the solve reported `RegularizationLimit` with NaN
/// gains.
#[test]
fn a_nan_second_order_cross_term_is_a_numerical_failure() {
    let exact = ddpkit::ddp::DdpOptions {
        strategy: ddpkit::ddp::Strategy::Exact,
        ..Default::default()
    };
    for n in [1, 5] {
        let running = QuadraticCost::new(vec![1.0], vec![1.0], vec![0.0], vec![0.0]).unwrap();
        let terminal = QuadraticCost::terminal(vec![1.0], vec![1.0]).unwrap();
        let p = Problem::new(NanCrossTerm, running, terminal, vec![0.0], n).unwrap();
        let guess = vec![vec![0.0]; n];
        let r = ddpkit::ddp::solve(&p, Settings::default(), exact, &guess).unwrap();
        assert_eq!(
            r.status,
            ddpkit::ocp::Status::NumericalFailure { knot: n - 1 },
            "N = {n}"
        );
        assert_eq!((r.iterations, r.us.clone()), (0, guess), "N = {n}");
        // iLQR never reads the term: it converges.
        let r = ilqr::solve(&p, Settings::default(), &vec![vec![0.0]; n]).unwrap();
        assert!(r.status.converged(), "N = {n}: {:?}", r.status);
    }
}

/// `x⁺ = A x + u` with `A = [[10, 10], [10, −10]]`: the derivatives are finite, but the
/// open-loop costate `p_k = ℓ_x + Aᵀ p_{k+1}` grows by |eig| = 14.1 per knot and, over 300
/// knots, overflows to (∞, ∞ − ∞ = NaN). The backward pass is closed-loop (`f_u = I` and a
/// control cost make it an LQR recursion) and stays finite.
struct Expanding;

impl ddpkit::ad::Dynamics for Expanding {
    type Data<T: ddpkit::ad::Scalar> = ();
    fn nx(&self) -> usize {
        2
    }
    fn nu(&self) -> usize {
        2
    }
    fn create_data<T: ddpkit::ad::Scalar>(&self) {}
    fn step<T: ddpkit::ad::Scalar>(&self, _: &mut (), x: &[T], u: &[T], xn: &mut [T]) {
        let ten = T::from(10.0);
        xn[0] = (x[0] + x[1]) * ten + u[0];
        xn[1] = (x[0] - x[1]) * ten + u[1];
    }
}

/// A gradient that cannot be evaluated (an overflowed costate) is reported as NaN, with and
/// without bounds, never as a finite number: `f64::max` drops a NaN component, and with bounds
/// the residual min(|g|, distance) turned an infinite one into the box's width (before
/// session 22 the unbounded solve reported 4.4e307, the largest finite component, and the
/// bounded one 1e3; both "converged" by the expected-reduction test, as they still do).
#[test]
fn an_overflowing_costate_reports_no_gradient() {
    let n = 300;
    let problem = || {
        let running =
            QuadraticCost::new(vec![1.0; 2], vec![1.0; 2], vec![0.0; 2], vec![0.0; 2]).unwrap();
        let terminal = QuadraticCost::terminal(vec![1.0; 2], vec![1.0, 0.0]).unwrap();
        Problem::new(Expanding, running, terminal, vec![0.0; 2], n).unwrap()
    };
    let bounded = problem()
        .with_control_bounds(
            ddpkit::ocp::ControlBounds::uniform(vec![-1e3; 2], vec![1e3; 2], n).unwrap(),
        )
        .unwrap();
    let guess = vec![vec![0.0; 2]; n];
    for (label, p) in [("free", &problem()), ("bounded", &bounded)] {
        let r = ilqr::solve(p, Settings::default(), &guess).unwrap();
        assert!(
            r.gradient_norm.is_nan(),
            "{label}: {:?}, |grad| {:e}",
            r.status,
            r.gradient_norm
        );
        assert!(!r.log.is_empty(), "{label}: {:?}", r.status);
        for it in &r.log {
            assert!(it.gradient_norm.is_nan(), "{label}: {it:?}");
        }
        assert!(r.status.converged(), "{label}: {:?}", r.status);
        assert!(
            r.cost.is_finite() && r.cost <= 0.5,
            "{label}: J = {}",
            r.cost
        );
    }
}

/// x⁺ = x + u, plus √(x − x̂) for x > 1 with x̂ the value of x held constant: 0 in value, an
/// infinite (or NaN) derivative. Finite derivatives at x = 0, non-finite ones above 1.
struct KinkAboveOne;

impl ddpkit::ad::Dynamics for KinkAboveOne {
    one_state_one_control!();
    fn step<T: ddpkit::ad::Scalar>(&self, _: &mut (), x: &[T], u: &[T], xn: &mut [T]) {
        xn[0] = x[0] + u[0];
        if x[0].re() > 1.0 {
            xn[0] += (x[0] - T::from(x[0].re())).sqrt();
        }
    }
}

/// Derivatives that fail at a trajectory the line search accepted: `NumericalFailure` at the
/// knot, that trajectory and its cost returned, and its gradient NaN (not evaluated). Before
/// session 24 the result carried the previous trajectory's gradient, a plausible finite 5.
#[test]
fn derivatives_failing_after_a_step_report_no_gradient() {
    use ddpkit::ocp::Status;
    let running = QuadraticCost::new(vec![0.0], vec![1.0], vec![0.0], vec![0.0]).unwrap();
    let terminal = QuadraticCost::terminal(vec![1.0], vec![5.0]).unwrap();
    let p = Problem::new(KinkAboveOne, running, terminal, vec![0.0], 3).unwrap();
    let guess = vec![vec![0.0]; 3];
    let ddp = ddpkit::ddp::DdpOptions::default();
    for r in [
        ilqr::solve(&p, Settings::default(), &guess).unwrap(),
        ddpkit::ddp::solve(&p, Settings::default(), ddp, &guess).unwrap(),
    ] {
        assert_eq!(r.status, Status::NumericalFailure { knot: 1 });
        assert_eq!(r.iterations, 1);
        assert!(r.log[0].accepted && r.log[0].gradient_norm.is_finite());
        assert!(r.gradient_norm.is_nan(), "|grad| {:e}", r.gradient_norm);
        // The accepted trajectory: x₁ = u₀ > 1 (so its derivatives at knot 1 fail), with
        // its cost.
        assert!(r.xs[1][0] > 1.0, "{:?}", r.xs);
        assert_eq!(r.cost, r.log[0].cost);
    }
}

/// A model of a billion controls (a user's `Dynamics` and `Cost` that allocate nothing of
/// that size themselves).
struct Wide;

impl ddpkit::ad::Dynamics for Wide {
    type Data<T: ddpkit::ad::Scalar> = ();
    fn nx(&self) -> usize {
        1
    }
    fn nu(&self) -> usize {
        1_100_000_000
    }
    fn create_data<T: ddpkit::ad::Scalar>(&self) {}
    fn step<T: ddpkit::ad::Scalar>(&self, _: &mut (), x: &[T], u: &[T], xn: &mut [T]) {
        xn[0] = x[0] + u[0];
    }
}

struct WideCost(usize);

impl ddpkit::ad::Cost for WideCost {
    type Data<T: ddpkit::ad::Scalar> = ();
    fn nx(&self) -> usize {
        1
    }
    fn nu(&self) -> usize {
        self.0
    }
    fn create_data<T: ddpkit::ad::Scalar>(&self) {}
    fn n_residuals(&self) -> usize {
        0
    }
    fn weights(&self) -> &[f64] {
        &[]
    }
    fn residuals<T: ddpkit::ad::Scalar>(
        &self,
        _: &mut (),
        _: usize,
        _: &[T],
        _: &[T],
        _: &mut [T],
    ) {
    }
}

/// Workspace estimates for huge dimensions saturate instead of overflowing: a billion controls
/// is refused as `WorkspaceTooLarge` by every solver (before session 23 the byte sums
/// overflowed first, and in a build with overflow checks, as the tests', `ilqr()` and `ddp()`
/// panicked).
#[test]
fn huge_dimensions_are_refused_not_overflowed() {
    let p = Problem::new(Wide, WideCost(1_100_000_000), WideCost(0), vec![0.0], 3).unwrap();
    let too_large = |e: ProblemError| matches!(e, ProblemError::WorkspaceTooLarge { .. });
    assert!(too_large(
        ilqr::ilqr(&p, Settings::default()).err().unwrap()
    ));
    for strategy in [
        ddpkit::ddp::DdpOptions::default().strategy,
        ddpkit::ddp::Strategy::Exact,
    ] {
        let opts = ddpkit::ddp::DdpOptions {
            strategy,
            ..Default::default()
        };
        assert!(too_large(
            ddpkit::ddp::ddp(&p, Settings::default(), opts)
                .err()
                .unwrap()
        ));
    }
}

/// `½(x² + u²)` plus a huge, finite state curvature at the first two knots: `ℓ_xx = f64::MAX`
/// at knot 0 and 1e293 at knot 1, so that `Q_xx₀ = ℓ_xx₀ + V_xx₁` overflows while everything
/// the solver uses stays finite.
struct HugeEarlyCurvature;

impl ddpkit::ad::Cost for HugeEarlyCurvature {
    one_state_one_control!();
    fn n_residuals(&self) -> usize {
        2
    }
    fn weights(&self) -> &[f64] {
        &[1.0, 1.0]
    }
    fn residuals<T: ddpkit::ad::Scalar>(
        &self,
        _: &mut (),
        _: usize,
        x: &[T],
        u: &[T],
        r: &mut [T],
    ) {
        r[0] = x[0];
        r[1] = u[0];
    }
    fn has_scalar(&self) -> bool {
        true
    }
    fn scalar<T: ddpkit::ad::Scalar>(&self, _: &mut (), k: usize, x: &[T], _: &[T]) -> T {
        match k {
            0 => x[0] * x[0] * T::from(0.5 * f64::MAX),
            1 => x[0] * x[0] * T::from(0.5e293),
            _ => T::zero(),
        }
    }
}

/// The value function at knot 0 is never used (x₀ is fixed): an overflow there (`V_xx₀ = ∞`)
/// is no failure, the gains `K₀` are checked instead. The solve from the optimum, x₀ = 0 and
/// u = 0, converges at once (checking V there too reported `NumericalFailure { knot: 0 }`).
#[test]
fn an_overflow_of_the_unused_first_value_function_is_no_failure() {
    /// `x⁺ = x + u`.
    struct Sum;
    impl ddpkit::ad::Dynamics for Sum {
        one_state_one_control!();
        fn step<T: ddpkit::ad::Scalar>(&self, _: &mut (), x: &[T], u: &[T], xn: &mut [T]) {
            xn[0] = x[0] + u[0];
        }
    }
    let terminal = QuadraticCost::terminal(vec![1.0], vec![0.0]).unwrap();
    let p = Problem::new(Sum, HugeEarlyCurvature, terminal, vec![0.0], 2).unwrap();
    let guess = vec![vec![0.0]; 2];
    let exact = ddpkit::ddp::DdpOptions {
        strategy: ddpkit::ddp::Strategy::Exact,
        ..Default::default()
    };
    let results = [
        (
            "ilqr",
            ilqr::solve(&p, Settings::default(), &guess).unwrap(),
        ),
        (
            "ddp-exact",
            ddpkit::ddp::solve(&p, Settings::default(), exact, &guess).unwrap(),
        ),
    ];
    for (name, r) in results {
        assert_eq!(
            r.status,
            ddpkit::ocp::Status::Converged {
                test: ddpkit::ocp::ConvergenceTest::Gradient
            },
            "{name}"
        );
        assert_eq!((r.iterations, r.cost), (0, 0.0), "{name}");
        assert!(
            r.gains[0][(0, 0)].is_finite(),
            "{name}: K₀ = {:?}",
            r.gains[0]
        );
    }
}
