//! Long horizons, badly scaled weights, unreachable targets and singular starts: the solvers
//! must not panic, must return finite trajectories, must never end above the initial cost,
//! and the status must honestly say what happened:
//!
//! * `Converged { Gradient }` ⇒ the reported `‖∇J‖∞` is within the tolerance;
//! * `Converged { .. }` ⇒ fewer than `max_iterations` iterations;
//! * `IterationLimit` ⇒ exactly `max_iterations` iterations;
//! * `StepTooSmall` / `RegularizationLimit` ⇒ the last iteration accepted no step;
//! * never `NumericalFailure` on these finite problems.
//!
//! The iteration log must be monotone (every accepted step lowers the cost) and the reported
//! cost must equal an independent rollout of the returned controls (1e-12 relative).

use ddpkit::ad::{Cost, CostDerivatives, Dynamics, DynamicsDerivatives};
use ddpkit::ddp::{self, DdpOptions};
use ddpkit::ilqr;
use ddpkit::ocp::{ConvergenceTest, Problem, Settings, SolveResult, Status};
use ddpkit::problems::{PendulumSpec, ReachSpec};
use ddpkit::rbd::{forward_kinematics, frame_placement, Model};
use std::time::Instant;

/// `J(u)` by an independent rollout from `x0` (and the final state).
fn rollout<D: Dynamics, C: Cost, CT: Cost>(
    p: &Problem<D, C, CT>,
    us: &[Vec<f64>],
) -> (f64, Vec<f64>) {
    let mut dyn_ad = DynamicsDerivatives::new(p.dynamics());
    let mut run = CostDerivatives::new(p.running());
    let mut term = CostDerivatives::new(p.terminal());
    let mut x = p.x0().to_vec();
    let mut next = vec![0.0; x.len()];
    let mut j = 0.0;
    for (k, u) in us.iter().enumerate() {
        j += run.value(p.running(), k, &x, u);
        dyn_ad.eval(p.dynamics(), &x, u, &mut next);
        std::mem::swap(&mut x, &mut next);
    }
    j += term.value(p.terminal(), us.len(), &x, &[]);
    (j, x)
}

/// The honesty checks of the module doc; returns the initial cost.
fn check_honest<D: Dynamics, C: Cost, CT: Cost>(
    label: &str,
    p: &Problem<D, C, CT>,
    settings: &Settings,
    us_init: &[Vec<f64>],
    sol: &SolveResult,
) -> f64 {
    let (j0, _) = rollout(p, us_init);
    assert!(j0.is_finite(), "{label}: initial cost {j0}");
    assert!(
        sol.cost.is_finite(),
        "{label}: cost {} ({:?})",
        sol.cost,
        sol.status
    );
    assert!(
        sol.xs
            .iter()
            .chain(&sol.us)
            .flatten()
            .all(|v| v.is_finite()),
        "{label}: non-finite trajectory"
    );
    assert!(
        sol.cost <= j0,
        "{label}: final cost {} above the initial {j0}",
        sol.cost
    );
    let (j_roll, x_n) = rollout(p, &sol.us);
    assert!(
        (j_roll - sol.cost).abs() <= 1e-12 * sol.cost.abs().max(1.0),
        "{label}: reported cost {} vs rollout of the returned controls {j_roll}",
        sol.cost
    );
    let last = sol.xs.last().unwrap();
    for (a, b) in last.iter().zip(&x_n) {
        assert!(
            (a - b).abs() <= 1e-9 * b.abs().max(1.0),
            "{label}: returned x_N differs from the rollout"
        );
    }
    // Monotone log, consistent records.
    let mut prev = j0;
    for r in &sol.log {
        assert!(
            (r.cost_before - prev).abs() <= 1e-12 * prev.abs().max(1.0),
            "{label}: iteration {} started from {} instead of {prev}",
            r.iteration,
            r.cost_before
        );
        if r.accepted {
            assert!(
                r.cost < r.cost_before,
                "{label}: accepted a non-decrease: {r:?}"
            );
        } else {
            assert_eq!(
                r.cost, r.cost_before,
                "{label}: rejected step changed the cost"
            );
        }
        prev = r.cost;
    }
    assert!(
        (prev - sol.cost).abs() <= 1e-12 * prev.abs().max(1.0),
        "{label}: log ends at {prev}, result says {}",
        sol.cost
    );
    match sol.status {
        Status::Converged { test } => {
            assert!(
                sol.iterations < settings.max_iterations,
                "{label}: converged only at the cap?"
            );
            if test == ConvergenceTest::Gradient {
                assert!(
                    sol.gradient_norm <= settings.gradient_tolerance,
                    "{label}: converged by gradient with ‖∇J‖∞ = {}",
                    sol.gradient_norm
                );
            }
        }
        Status::IterationLimit => assert_eq!(
            sol.iterations, settings.max_iterations,
            "{label}: iteration limit before the cap"
        ),
        Status::StepTooSmall | Status::RegularizationLimit => {
            let last = sol.log.last().expect("a failed iteration is logged");
            assert!(
                !last.accepted,
                "{label}: {:?} after an accepted step",
                sol.status
            );
        }
        Status::NumericalFailure { knot } => {
            panic!("{label}: numerical failure at knot {knot} on a finite problem")
        }
    }
    eprintln!(
        "{label}: {} after {} iterations, J0 = {j0:e}, J = {:e}, |grad J| = {:e}",
        sol.status.describe(),
        sol.iterations,
        sol.cost,
        sol.gradient_norm
    );
    j0
}

#[test]
fn pendulum_horizon_5000_converges() {
    let mut spec = PendulumSpec::lesson();
    spec.horizon = 5000;
    let built = spec.built().unwrap();
    let settings = Settings::default().with_max_iterations(100);
    let sol = ddp::solve(
        &built.problem,
        settings.clone(),
        DdpOptions::default(),
        &built.us_init,
    )
    .unwrap();
    check_honest(
        "ddp N=5000",
        &built.problem,
        &settings,
        &built.us_init,
        &sol,
    );
    assert!(sol.status.converged(), "ddp N=5000: {:?}", sol.status);
    let (ddp_cost, ddp_iterations) = (sol.cost, sol.iterations);
    let sol = ilqr::solve(&built.problem, settings.clone(), &built.us_init).unwrap();
    check_honest(
        "ilqr N=5000",
        &built.problem,
        &settings,
        &built.us_init,
        &sol,
    );
    assert!(sol.status.converged(), "ilqr N=5000: {:?}", sol.status);
    // Same optimum from both methods.
    assert!(
        (sol.cost - ddp_cost).abs() <= 1e-8 * ddp_cost,
        "ilqr {} vs ddp {ddp_cost}",
        sol.cost
    );
    // The horizon is 50 s: the pendulum settles, so the state ends at the reference.
    let x_n = sol.xs.last().unwrap();
    assert!(x_n[0].abs() < 1e-6 && x_n[1].abs() < 1e-6, "x_N = {x_n:?}");
    // Iterations, not wall time (session 23: 6 and 6; the time is the benchmarks' business).
    assert!(
        ddp_iterations <= 10 && sol.iterations <= 10,
        "ddp {ddp_iterations}, ilqr {} iterations",
        sol.iterations
    );
}

#[test]
fn pendulum_weights_scaled_by_1e_minus_8_and_1e8() {
    for scale in [1e-8, 1e8] {
        let mut spec = PendulumSpec::lesson();
        spec.q = spec.q.map(|w| w * scale);
        spec.r *= scale;
        spec.p = spec.p.map(|w| w * scale);
        let built = spec.built().unwrap();
        let settings = Settings::default().with_max_iterations(60);
        let sol = ilqr::solve(&built.problem, settings.clone(), &built.us_init).unwrap();
        let label = format!("ilqr weights ×{scale:e}");
        let j0 = check_honest(&label, &built.problem, &settings, &built.us_init, &sol);
        // The scaled problem has the same minimizer: the cost is the lesson optimum × scale.
        // Every solver converges (session 23: the gradient test at ×1e-8, the reduction test at
        // ×1e8); the absolute gradient tolerance 1e-9 on costs of 8e-7 leaves iLQR 4e-8 from
        // the optimum at ×1e-8, hence the relative 1e-6.
        let j_star = 77.2491123213 * scale;
        assert!(sol.status.converged(), "{label}: {:?}", sol.status);
        assert!(
            (sol.cost - j_star).abs() <= 1e-6 * j_star,
            "{label}: converged to {} (lesson optimum × scale = {j_star}, J0 = {j0})",
            sol.cost
        );
        for opts in [
            DdpOptions::default(),
            DdpOptions {
                strategy: ddp::Strategy::Exact,
                ..DdpOptions::default()
            },
        ] {
            let sol = ddp::solve(&built.problem, settings.clone(), opts, &built.us_init).unwrap();
            let label = format!("ddp {:?} weights ×{scale:e}", opts.strategy);
            check_honest(&label, &built.problem, &settings, &built.us_init, &sol);
            assert!(sol.status.converged(), "{label}: {:?}", sol.status);
            assert!(
                (sol.cost - j_star).abs() <= 1e-6 * j_star,
                "{label}: converged to {} (expected {j_star})",
                sol.cost
            );
        }
    }
}

fn ee_position(model: &Model, frame: &str, q: &[f64]) -> [f64; 3] {
    let mut data = model.create_data::<f64>();
    forward_kinematics(model, &mut data, q).unwrap();
    let id = model.frame_id(frame).unwrap();
    let (_, p) = frame_placement(model, &data, id).unwrap();
    [p.x, p.y, p.z]
}

fn dist(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

#[test]
fn panda_target_out_of_reach() {
    let mut spec = ReachSpec::panda();
    spec.target = [3.0, 0.0, 0.3];
    let nq = spec.model.nq();
    let built = spec.build().unwrap();
    let settings = Settings::default().with_max_iterations(150);
    let t = Instant::now();
    let sol = ilqr::solve(&built.problem, settings.clone(), &built.us_init).unwrap();
    let elapsed = t.elapsed();
    check_honest(
        "panda far target",
        &built.problem,
        &settings,
        &built.us_init,
        &sol,
    );
    let p0 = ee_position(&spec.model, &spec.frame, &spec.q0);
    let p_n = ee_position(&spec.model, &spec.frame, &sol.xs.last().unwrap()[..nq]);
    let target = spec.target;
    let (d0, d_n) = (dist(&p0, &target), dist(&p_n, &target));
    assert!(
        d_n < d0 - 0.3,
        "end effector {p_n:?} not much closer to {target:?} than the start {p0:?}: {d_n} vs {d0}"
    );
    // Stretched toward the target: 0.85–1.05 m from the base, on the line from the
    // shoulder (the origin of panda_link2, the centre of the reachable workspace) to the
    // target, within 0.1 m.
    let r = dist(&p_n, &[0.0, 0.0, 0.0]);
    assert!(
        (0.85..=1.05).contains(&r),
        "end effector {p_n:?} at {r} m from the base"
    );
    let s = ee_position(&spec.model, "panda_link2", &spec.q0);
    let sub = |a: &[f64; 3], b: &[f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let (dt, dp) = (sub(&target, &s), sub(&p_n, &s));
    let tn = dist(&dt, &[0.0; 3]);
    let along = (dp[0] * dt[0] + dp[1] * dt[1] + dp[2] * dt[2]) / tn;
    let off_line = (dist(&dp, &[0.0; 3]).powi(2) - along * along)
        .max(0.0)
        .sqrt();
    assert!(
        along > 0.85 && off_line < 0.1,
        "end effector {p_n:?}: {along} m along the shoulder→target line, {off_line} m off it"
    );
    eprintln!(
        "panda far target: {} after {} iterations, J = {}, end effector {p_n:?} \
         ({r:.3} m from the base, {off_line:.3} m off the line), {d_n:.3} m from the target (start {d0:.3})",
        sol.status.describe(),
        sol.iterations,
        sol.cost
    );
    eprintln!(
        "panda far target: {} iterations in {elapsed:?}",
        sol.iterations
    );
}

#[test]
fn panda_from_the_singular_upright_configuration() {
    let mut spec = ReachSpec::panda();
    spec.q0 = vec![0.0; 7];
    let built = spec.build().unwrap();
    let settings = Settings::default().with_max_iterations(300);
    let t = Instant::now();
    let sol = ilqr::solve(&built.problem, settings.clone(), &built.us_init).unwrap();
    let elapsed = t.elapsed();
    check_honest(
        "panda q0 = 0",
        &built.problem,
        &settings,
        &built.us_init,
        &sol,
    );
    assert!(
        sol.status.converged(),
        "panda q0 = 0: {:?} after {} iterations, J = {}",
        sol.status,
        sol.iterations,
        sol.cost
    );
    let p_n = ee_position(&spec.model, &spec.frame, &sol.xs.last().unwrap()[..7]);
    assert!(
        dist(&p_n, &spec.target) < 0.02,
        "final end effector {p_n:?} vs target {:?}",
        spec.target
    );
    // Iterations, not wall time (session 23: 27).
    assert!(sol.iterations <= 40, "{} iterations", sol.iterations);
    eprintln!("panda q0 = 0: {} iterations in {elapsed:?}", sol.iterations);
}
