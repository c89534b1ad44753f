//! `Solver::solve_into` writes the same result as a fresh `solve`, whatever the storage it is
//! given held before: a result of the same problem, of a longer or shorter horizon, or of a
//! problem with other state and control sizes (gains of another shape).

use ddpkit::ilqr;
use ddpkit::ocp::{IterationRecord, SolveResult};
use ddpkit::problems::{PendulumSpec, ReachSpec};

fn assert_same(a: &SolveResult, b: &SolveResult, what: &str) {
    assert_eq!(a.status, b.status, "{what}");
    assert_eq!(a.iterations, b.iterations, "{what}");
    assert_eq!(a.cost.to_bits(), b.cost.to_bits(), "{what}");
    assert_eq!(
        a.gradient_norm.to_bits(),
        b.gradient_norm.to_bits(),
        "{what}"
    );
    assert_eq!(a.xs, b.xs, "{what}");
    assert_eq!(a.us, b.us, "{what}");
    assert_eq!(a.k, b.k, "{what}");
    assert_eq!(a.gains.len(), b.gains.len(), "{what}");
    for (ga, gb) in a.gains.iter().zip(&b.gains) {
        assert_eq!((ga.nrows(), ga.ncols()), (gb.nrows(), gb.ncols()), "{what}");
        for j in 0..ga.ncols() {
            for i in 0..ga.nrows() {
                assert_eq!(ga[(i, j)].to_bits(), gb[(i, j)].to_bits(), "{what}");
            }
        }
    }
    // The log's records equal but for their wall times.
    let untimed = |r: &SolveResult| -> Vec<IterationRecord> {
        r.log
            .iter()
            .map(|l| IterationRecord {
                time_ms: 0.0,
                derivatives_ms: 0.0,
                backward_ms: 0.0,
                forward_ms: 0.0,
                ..*l
            })
            .collect()
    };
    assert_eq!(untimed(a), untimed(b), "{what}");
}

#[test]
fn solve_into_matches_a_fresh_solve_whatever_it_reuses() {
    let settings = ddpkit::ocp::Settings::default().with_max_iterations(6);
    let panda = ReachSpec::panda().build().unwrap();
    let mut short = ReachSpec::panda();
    short.horizon = 40;
    let short = short.build().unwrap();
    let pendulum = PendulumSpec::lesson().built().unwrap();

    let panda_fresh = ilqr::solve(&panda.problem, settings.clone(), &panda.us_init).unwrap();
    let mut quiet = |_: &IterationRecord| {};

    // Storage from: nothing, the same problem, a shorter horizon, a pendulum (nx = 2, nu = 1).
    let mut from_short = SolveResult::empty();
    ilqr::ilqr(&short.problem, settings.clone())
        .unwrap()
        .solve_into(&short.us_init, &mut quiet, &mut from_short)
        .unwrap();
    let mut from_pendulum = SolveResult::empty();
    ilqr::ilqr(&pendulum.problem, settings.clone())
        .unwrap()
        .solve_into(&pendulum.us_init, &mut quiet, &mut from_pendulum)
        .unwrap();
    let mut solver = ilqr::ilqr(&panda.problem, settings.clone()).unwrap();
    let mut same = SolveResult::empty();
    for (what, out) in [
        ("empty", &mut SolveResult::empty()),
        ("shorter horizon", &mut from_short),
        ("other sizes", &mut from_pendulum),
    ] {
        solver.solve_into(&panda.us_init, &mut quiet, out).unwrap();
        assert_same(out, &panda_fresh, what);
    }
    solver
        .solve_into(&panda.us_init, &mut quiet, &mut same)
        .unwrap();
    solver
        .solve_into(&panda.us_init, &mut quiet, &mut same)
        .unwrap();
    assert_same(&same, &panda_fresh, "same problem, twice");

    // A longer horizon reusing the panda's storage, and the pendulum reusing it too.
    let mut long = ReachSpec::panda();
    long.horizon = 150;
    let long = long.build().unwrap();
    let long_fresh = ilqr::solve(&long.problem, settings.clone(), &long.us_init).unwrap();
    ilqr::ilqr(&long.problem, settings.clone())
        .unwrap()
        .solve_into(&long.us_init, &mut quiet, &mut same)
        .unwrap();
    assert_same(&same, &long_fresh, "longer horizon");
    let pendulum_fresh =
        ilqr::solve(&pendulum.problem, settings.clone(), &pendulum.us_init).unwrap();
    ilqr::ilqr(&pendulum.problem, settings)
        .unwrap()
        .solve_into(&pendulum.us_init, &mut quiet, &mut same)
        .unwrap();
    assert_same(&same, &pendulum_fresh, "smaller sizes");
}

/// On an error (bad initial controls) the storage is left as it was.
#[test]
fn solve_into_leaves_the_storage_on_error() {
    let b = ReachSpec::panda().build().unwrap();
    let settings = ddpkit::ocp::Settings::default().with_max_iterations(2);
    let mut solver = ilqr::ilqr(&b.problem, settings).unwrap();
    let mut out = SolveResult::empty();
    let mut quiet = |_: &IterationRecord| {};
    solver.solve_into(&b.us_init, &mut quiet, &mut out).unwrap();
    let before = out.clone();
    let mut bad = b.us_init.clone();
    bad[3][2] = f64::NAN;
    assert!(solver.solve_into(&bad, &mut quiet, &mut out).is_err());
    assert_same(&out, &before, "after an error");
}

/// A solver reused after a solve whose initial rollout failed solves the next problem as a
/// fresh one does. Before session 21 the failed rollout's NaN states stayed the nominal, and
/// the next initial rollout computed its controls as ū + 0·(x − NaN): the next solve failed
/// one knot later, and the one after it one more (found by a random search over problems).
/// iLQR and DDP, with and without control bounds.
#[test]
fn a_solver_reused_after_a_failed_rollout_solves_as_a_fresh_one() {
    use ddpkit::ddp::{self, DdpOptions};
    use ddpkit::ocp::{ControlBounds, Status};
    let settings = ddpkit::ocp::Settings::default();
    let free = PendulumSpec::lesson().built().unwrap();
    let n = free.us_init.len();
    let bounded = PendulumSpec::lesson()
        .built()
        .unwrap()
        .problem
        .with_control_bounds(ControlBounds::uniform(vec![-1e300], vec![1e300], n).unwrap())
        .unwrap();
    let guess = vec![vec![0.1]; n];
    let mut huge = guess.clone();
    huge[7] = vec![1e200]; // ½·R·u² overflows at knot 7; the states after knot 8 are NaN
                           // The reused solver's failed solve, then its solve of `guess` against a fresh solve's.
    macro_rules! check {
        ($what:expr, $solver:expr, $fresh:expr) => {{
            let mut solver = $solver;
            let fresh = $fresh;
            assert!(fresh.status.converged(), "{}", $what);
            let failed = solver.solve(&huge).unwrap();
            assert_eq!(
                failed.status,
                Status::NumericalFailure { knot: 7 },
                "{}",
                $what
            );
            assert!(failed.xs[9..].iter().flatten().all(|v| v.is_nan()));
            let again = solver.solve(&guess).unwrap();
            assert_same(
                &again,
                &fresh,
                &format!("{}, after a failed rollout", $what),
            );
        }};
    }
    for (what, problem) in [("free", &free.problem), ("bounded", &bounded)] {
        check!(
            format!("ilqr, {what}"),
            ilqr::ilqr(problem, settings.clone()).unwrap(),
            ilqr::solve(problem, settings.clone(), &guess).unwrap()
        );
        let options = DdpOptions::default();
        check!(
            format!("ddp, {what}"),
            ddp::ddp(problem, settings.clone(), options).unwrap(),
            ddp::solve(problem, settings.clone(), options, &guess).unwrap()
        );
    }
}
