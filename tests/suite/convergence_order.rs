//! The local order of convergence, measured: exact DDP converges quadratically near a local
//! minimum, iLQR (Gauss–Newton) linearly.
//!
//! This is the end-to-end check of every second-order term the exact backward pass uses (the
//! dynamics' `V_x'·f_zz` contraction through each integrator and the cost's exact Hessian):
//! DDP with exact second-order terms is a Newton-type method on the controls and converges
//! quadratically near a minimum with a positive definite Hessian (Mayne 1966; Murray &
//! Yakowitz 1984; Liao & Shoemaker 1992), so one iteration from `ū* + ε·w` leaves the gradient
//! `g₁(ε) = C·g₀(ε)² + O(g₀³)`. If a second-order term were off by a relative δ, the step would
//! leave a part `∝ δ·g₀` and the order would fall towards 1. iLQR leaves the curvature of the
//! dynamics and the residual curvature of the cost out, and converges linearly.
//!
//! The estimate: `ū*` is the solution polished to the gradient floor by exact DDP, `w` a fixed
//! pattern `w_{k,i} = sin(7k + 3i)`, and one iteration with `λ = 0` and a full step (both
//! asserted) from `ū* + ε·w` for two `ε` a decade apart in the asymptotic range (above the
//! gradient's rounding floor):
//!
//! `p̂ = log(g₁(ε₂)/g₁(ε₁)) / log(g₀(ε₂)/g₀(ε₁))`, asserted within 0.02 of 2 (DDP) and 1 (iLQR),
//! 0.1 on swingup, with `g₀(ε₂)/g₀(ε₁)` within 1 % of 1/10 (the start is in the linear range of
//! `g₀(ε)`, so the base was polished enough).
//!
//! Measured (session 18): 2.000–2.001 for DDP on the pendulum, panda-reach with each
//! integrator and with torque limits, 1.956 on swingup (its rounding floor, about 3·10⁻¹³, is
//! closest); 1.000–1.019 for iLQR. A 0.1 % error in one second-order term (the semi-implicit
//! weight `dt²`, RK4's stage adjoint, the reach cost's `r·∇²p`, the dynamics' Q_xx term) moved
//! DDP's estimate to 2.33, 1.89, 0.93 and 0.95–1.70 on the problems using it
//! (docs/algorithms.md §5.1).

use ddpkit::ad::{Cost, Dynamics, DynamicsDerivatives, Integrator};
use ddpkit::ddp::{self, DdpOptions, SecondOrderPath, Strategy};
use ddpkit::ilqr;
use ddpkit::ocp::{Problem, Settings, SolveResult};
use ddpkit::problems::{PendulumSpec, ReachSpec};

fn exact(path: SecondOrderPath) -> DdpOptions {
    DdpOptions {
        strategy: Strategy::Exact,
        path,
    }
}

/// The problem's solution, by globalized DDP and then exact DDP with `λ = 0` until the
/// gradient stops decreasing (the line search fails at the cost's rounding floor).
fn polished<D: Dynamics, C: Cost, CT: Cost>(
    problem: &Problem<D, C, CT>,
    us_init: &[Vec<f64>],
    path: SecondOrderPath,
) -> SolveResult
where
    DynamicsDerivatives<D>: Send,
{
    let first = ddp::solve(problem, Settings::default(), DdpOptions::default(), us_init).unwrap();
    assert!(first.status.converged(), "{:?}", first.status);
    let settings = Settings::default()
        .with_lambda_init(0.0)
        .with_gradient_tolerance(1e-13)
        .with_reduction_tolerance(0.0)
        .with_max_iterations(8);
    let polished = ddp::solve(problem, settings, exact(path), &first.us).unwrap();
    assert!(
        polished.gradient_norm <= 1e-9,
        "polished gradient {:e}",
        polished.gradient_norm
    );
    polished
}

/// `(g₀, g₁)` of one iteration from `us` with `λ = 0`, which must take the full step, and the
/// controls it returns.
fn one_step<D: Dynamics, C: Cost, CT: Cost>(
    name: &str,
    problem: &Problem<D, C, CT>,
    us: &[Vec<f64>],
    ddp_path: Option<SecondOrderPath>,
) -> (f64, f64, Vec<Vec<f64>>)
where
    DynamicsDerivatives<D>: Send,
{
    // g₁ is the gradient at the returned trajectory (`final_gradient`).
    let settings = Settings::default()
        .with_lambda_init(0.0)
        .with_gradient_tolerance(0.0)
        .with_reduction_tolerance(0.0)
        .with_max_iterations(1)
        .with_final_gradient(true);
    let r = match ddp_path {
        Some(path) => ddp::solve(problem, settings, exact(path), us).unwrap(),
        None => ilqr::solve(problem, settings, us).unwrap(),
    };
    assert_eq!(r.log.len(), 1, "{name}: {:?}", r.status);
    let it = &r.log[0];
    assert!(
        it.accepted && it.alpha == 1.0 && it.lambda == 0.0,
        "{name}: not a full, unregularized step: {it:?}"
    );
    (it.gradient_norm, r.gradient_norm, r.us)
}

/// `p̂` of exact DDP and of iLQR from `ū* + ε·w`, `ε ∈ {eps, eps/10}`, `ū* = star` (from
/// [`polished`]); `free` chooses the controls that are perturbed (the others keep their value,
/// e.g. at a bound). Each step must keep that choice: a control free at `ū*` is free after the
/// step and one held (at a bound) is held, so that the two steps of an estimate solve the same
/// equality-constrained problem (an active set that changes between them would make `p̂`
/// meaningless).
fn orders<D: Dynamics, C: Cost, CT: Cost>(
    name: &str,
    problem: &Problem<D, C, CT>,
    star: &SolveResult,
    path: SecondOrderPath,
    eps: f64,
    free: impl Fn(usize, f64) -> bool,
) -> (f64, f64)
where
    DynamicsDerivatives<D>: Send,
{
    let start = |e: f64| -> Vec<Vec<f64>> {
        star.us
            .iter()
            .enumerate()
            .map(|(k, u)| {
                u.iter()
                    .enumerate()
                    .map(|(i, &v)| {
                        if free(i, v) {
                            v + e * ((7 * k + 3 * i) as f64).sin()
                        } else {
                            v
                        }
                    })
                    .collect()
            })
            .collect()
    };
    let (a, b) = (start(eps), start(eps / 10.0));
    let same_set = |us: &[Vec<f64>], what: &str| {
        for (k, (u, s)) in us.iter().zip(&star.us).enumerate() {
            for (i, (&v, &w)) in u.iter().zip(s).enumerate() {
                assert_eq!(
                    free(i, v),
                    free(i, w),
                    "{name}, {what}: u[{k}][{i}] = {v} after the step, {w} at the optimum"
                );
            }
        }
    };
    let order = |solver: Option<SecondOrderPath>| {
        let what = if solver.is_some() { "DDP" } else { "iLQR" };
        let (g0a, g1a, ua) = one_step(name, problem, &a, solver);
        let (g0b, g1b, ub) = one_step(name, problem, &b, solver);
        same_set(&ua, what);
        same_set(&ub, what);
        let linear = g0b / g0a;
        assert!(
            (linear - 0.1).abs() <= 1e-3,
            "{name}: g₀ is not linear in ε: g₀(ε/10)/g₀(ε) = {linear}"
        );
        (g1b / g1a).ln() / linear.ln()
    };
    let p = (order(Some(path)), order(None));
    eprintln!("{name}: order DDP {:.4}, iLQR {:.4}", p.0, p.1);
    p
}

/// `p̂` within `tol` of 2 (exact DDP) and of 1 (iLQR).
fn assert_orders(name: &str, (ddp, ilqr): (f64, f64), tol: f64) {
    assert!(
        (ddp - 2.0).abs() <= tol,
        "{name}: exact DDP's order {ddp} (quadratic: 2 ± {tol})"
    );
    assert!(
        (ilqr - 1.0).abs() <= tol,
        "{name}: iLQR's order {ilqr} (linear: 1 ± {tol})"
    );
}

#[test]
fn pendulum_exact_ddp_converges_quadratically() {
    let b = PendulumSpec::lesson().built().unwrap();
    for path in [SecondOrderPath::Contracted, SecondOrderPath::Tensor] {
        let name = format!("pendulum ({path:?})");
        let star = polished(&b.problem, &b.us_init, path);
        let p = orders(&name, &b.problem, &star, path, 1e-2, |_, _| true);
        assert_orders(&name, p, 0.02);
    }
}

#[test]
fn swingup_exact_ddp_converges_quadratically() {
    let b = PendulumSpec::swingup().built().unwrap();
    let path = SecondOrderPath::Contracted;
    let star = polished(&b.problem, &b.us_init, path);
    // Its rounding floor is closest to g₁: the wider band.
    let p = orders("swingup", &b.problem, &star, path, 3e-5, |_, _| true);
    assert_orders("swingup", p, 0.1);
}

#[test]
fn panda_reach_exact_ddp_converges_quadratically_with_each_integrator() {
    for integrator in [
        Integrator::SemiImplicitEuler,
        Integrator::Euler,
        Integrator::Rk4,
    ] {
        let mut spec = ReachSpec::panda();
        spec.integrator = integrator;
        let b = spec.build().unwrap();
        let name = format!("panda-reach ({integrator:?})");
        let path = SecondOrderPath::Contracted;
        let star = polished(&b.problem, &b.us_init, path);
        let p = orders(&name, &b.problem, &star, path, 1e-5, |_, _| true);
        assert_orders(&name, p, 0.02);
    }
}

/// With torque limits (box-QP backward pass) the controls at a bound stay there, the others
/// are perturbed: on the free set the step is a Newton step again.
#[test]
fn torque_limited_panda_reach_exact_ddp_converges_quadratically() {
    const LIMITS: [f64; 7] = [25.0, 25.0, 25.0, 25.0, 6.0, 6.0, 6.0];
    let mut spec = ReachSpec::panda();
    spec.torque_limits = Some(LIMITS.to_vec());
    let b = spec.build().unwrap();
    let name = "panda-reach, torque-limited";
    // The forward pass clamps exactly, so a control at a bound is ±L to the last bit: "held"
    // means exactly at it, and an active set that changed by a step of size O(ε) is seen.
    let free = |i: usize, v: f64| v.abs() != LIMITS[i];
    let path = SecondOrderPath::Contracted;
    let star = polished(&b.problem, &b.us_init, path);
    let at_bound = (star.us.iter())
        .flat_map(|u| u.iter().enumerate().filter(|&(i, &v)| !free(i, v)))
        .count();
    assert!(at_bound >= 10, "only {at_bound} controls at a bound");
    // No free control within 10³ε of its bound: the perturbed start stays inside the box, and
    // the classification is unambiguous.
    for (k, u) in star.us.iter().enumerate() {
        for (i, &v) in u.iter().enumerate() {
            assert!(
                !free(i, v) || v.abs() < LIMITS[i] - 1e-2,
                "u*[{k}][{i}] = {v} is {:e} from its bound",
                LIMITS[i] - v.abs()
            );
        }
    }
    let p = orders(name, &b.problem, &star, path, 1e-5, free);
    assert_orders(name, p, 0.02);
}
