//! The iteration log's backward-pass count and λ against the solver's λ rule, replayed.

use ddpkit::ddp::{self, DdpOptions, Strategy};
use ddpkit::ilqr;
use ddpkit::ocp::{IterationRecord, Phase, Settings};
use ddpkit::problems::ReachSpec;

/// Replays the λ rule (Tassa's schedule) over a log: each iteration starts from the λ the
/// previous one left, raises it once per failed backward pass (`δ ← max(δ·f, f)`,
/// `λ ← max(λ·δ, λ_min)`) and logs the λ that passed; an accepted step lowers it
/// (`δ ← min(δ/f, 1/f)`, `λ ← λ·δ`, 0 below `λ_min`), a rejected one raises it. `redo` is the
/// iteration whose pass was redone after a phase switch (one pass that is not a failure).
fn replay(s: &Settings, log: &[IterationRecord], redo: Option<usize>) {
    let f = s.lambda_factor;
    let (mut lambda, mut delta) = (s.lambda_init, 1.0_f64);
    let raise = |lambda: &mut f64, delta: &mut f64| {
        *delta = (*delta * f).max(f);
        *lambda = (*lambda * *delta).max(s.lambda_min);
    };
    for (i, l) in log.iter().enumerate() {
        let failures = l.backward_passes - 1 - usize::from(redo == Some(i));
        for _ in 0..failures {
            raise(&mut lambda, &mut delta);
        }
        assert_eq!(
            l.lambda, lambda,
            "iteration {}: {} passes",
            l.iteration, l.backward_passes
        );
        if l.accepted {
            delta = (delta / f).min(1.0 / f);
            lambda *= delta;
            if lambda < s.lambda_min {
                lambda = 0.0;
            }
        } else {
            raise(&mut lambda, &mut delta);
        }
    }
}

#[test]
fn backward_passes_and_lambda_follow_the_schedule() {
    let built = ReachSpec::panda().build().unwrap();
    let s = Settings::default();
    // Exact DDP from the initial guess: the exact expansion is indefinite there, so λ is
    // raised before a pass succeeds.
    let exact = DdpOptions {
        strategy: Strategy::Exact,
        ..Default::default()
    };
    let r = ddp::solve(&built.problem, s.clone(), exact, &built.us_init).unwrap();
    assert!(r.status.converged(), "{:?}", r.status);
    assert!(
        r.log[0].backward_passes >= 2,
        "{}",
        r.log[0].backward_passes
    );
    replay(&s, &r.log, None);
    // iLQR needs no increase at the guess.
    let r = ilqr::solve(&built.problem, s.clone(), &built.us_init).unwrap();
    assert_eq!(r.log[0].backward_passes, 1);
    replay(&s, &r.log, None);
    // The globalized DDP redoes the pass of the iteration where it switches to the exact
    // expansion.
    let r = ddp::solve(
        &built.problem,
        s.clone(),
        DdpOptions::default(),
        &built.us_init,
    )
    .unwrap();
    let switch = r
        .log
        .iter()
        .position(|l| l.phase == Phase::Exact)
        .expect("a switch to the exact expansion");
    assert!(r.log[switch].backward_passes >= 2);
    assert!(r.log[..switch]
        .iter()
        .all(|l| l.phase == Phase::GaussNewton));
    replay(&s, &r.log, Some(switch));
}
