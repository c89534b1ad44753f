//! The iteration log's backward-pass count against the λ schedule it implies.

use ddpkit::ddp::{self, DdpOptions, Strategy};
use ddpkit::ilqr;
use ddpkit::ocp::{Phase, Settings};
use ddpkit::problems::ReachSpec;

/// λ after `failures` failed passes, by the solver's rule (Tassa's schedule):
/// `δ ← max(δ·f, f)`, `λ ← max(λ·δ, λ_min)`, from `δ = 1`, `λ = λ_init`.
fn lambda_after(s: &Settings, failures: usize) -> f64 {
    let (mut lambda, mut delta) = (s.lambda_init, 1.0_f64);
    for _ in 0..failures {
        delta = (delta * s.lambda_factor).max(s.lambda_factor);
        lambda = (lambda * delta).max(s.lambda_min);
    }
    lambda
}

#[test]
fn backward_passes_count_the_lambda_increases() {
    let built = ReachSpec::panda().build().unwrap();
    let s = Settings::default();
    // Exact DDP from the initial guess: the exact expansion is indefinite there, so λ is
    // raised before a pass succeeds, and the logged λ is the one after that many failures.
    let exact = DdpOptions {
        strategy: Strategy::Exact,
        ..Default::default()
    };
    let one = s.clone().with_max_iterations(1);
    let r = ddp::solve(&built.problem, one, exact, &built.us_init).unwrap();
    let first = r.log[0];
    assert!(first.backward_passes >= 2, "{}", first.backward_passes);
    let expected = lambda_after(&s, first.backward_passes - 1);
    assert!(
        (first.lambda - expected).abs() <= 1e-12 * expected,
        "λ {} after {} passes, schedule gives {expected}",
        first.lambda,
        first.backward_passes
    );
    // iLQR needs no increase at the guess; later iterations start from a decreased λ.
    let r = ilqr::solve(&built.problem, s.clone(), &built.us_init).unwrap();
    assert_eq!(r.log[0].backward_passes, 1);
    assert!(r.log.iter().all(|l| l.backward_passes >= 1));
    // The globalized DDP redoes the pass of the iteration where it switches to the exact
    // expansion.
    let r = ddp::solve(&built.problem, s, DdpOptions::default(), &built.us_init).unwrap();
    let switch = r
        .log
        .iter()
        .position(|l| l.phase == Phase::Exact)
        .expect("a switch to the exact expansion");
    assert!(r.log[switch].backward_passes >= 2);
    assert!(r.log[..switch]
        .iter()
        .all(|l| l.phase == Phase::GaussNewton));
}
