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

/// A user's curvature that asks for a phase change at every review (Gauss–Newton ⇄ exact, no
/// second-order dynamics terms of its own).
struct FlipFlop(Phase);

impl<D: ddpkit::ad::Dynamics> ddpkit::ocp::Curvature<D> for FlipFlop {
    fn phase(&self) -> Phase {
        self.0
    }
    fn add_dynamics_terms(
        &mut self,
        _k: usize,
        _dynamics: &D,
        _x: &[f64],
        _u: &[f64],
        _fx: ddpkit::linalg::MatRef<'_, f64>,
        _fu: ddpkit::linalg::MatRef<'_, f64>,
        _record: &[f64],
        _cache: &[f64],
        _vx_next: &[f64],
        _qxx: ddpkit::linalg::MatMut<'_, f64>,
        _qux: ddpkit::linalg::MatMut<'_, f64>,
        _quu: ddpkit::linalg::MatMut<'_, f64>,
    ) {
    }
    fn review(&mut self, _expected_reduction: f64, _cost: f64) -> bool {
        self.0 = match self.0 {
            Phase::GaussNewton => Phase::Exact,
            Phase::Exact => Phase::GaussNewton,
        };
        true
    }
}

/// At most one phase change per iteration: a curvature whose `review` always asks for one
/// gets each iteration's pass redone once, in the other phase, and the solve ends (before
/// session 23 the redone pass was reviewed again, and the first iteration never ended). The
/// pendulum converges to the lesson's optimum, every iteration with two backward passes.
#[test]
fn one_phase_change_per_iteration() {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let built = ddpkit::problems::PendulumSpec::lesson().built().unwrap();
        let mut s = ddpkit::ocp::Solver::new(
            &built.problem,
            Settings::default(),
            FlipFlop(Phase::GaussNewton),
        )
        .unwrap();
        tx.send(s.solve(&built.us_init).unwrap()).ok();
    });
    let r = rx
        .recv_timeout(std::time::Duration::from_secs(60))
        .expect("the solve did not end within 60 s");
    assert!(r.status.converged(), "{:?}", r.status);
    assert!(
        (r.cost - 77.2491123213).abs() <= 1e-9 * 77.2491123213,
        "{}",
        r.cost
    );
    assert!(!r.log.is_empty());
    for rec in &r.log {
        assert_eq!(rec.backward_passes, 2, "{rec:?}");
    }
    // The phase flips once per iteration (and once more in the pass that found convergence).
    for w in r.log.windows(2) {
        assert_ne!(w[0].phase, w[1].phase, "{w:?}");
    }
}
