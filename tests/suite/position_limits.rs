//! The joint-limit penalties of the reach problems (`ReachSpec::w_position_limits`,
//! `w_velocity_limits`; `ReachCost::with_position_limits`, `with_velocity_limits`) on
//! panda-reach, whose reference optimum (the one Crocoddyl also reaches, J = 10.5749640370)
//! takes joint 6 to −0.50 rad, below its URDF limit of −0.0175 rad, and joints 2 and 6 to 6.9
//! and 11.9 rad/s, against limits of 2.175 and 2.61 rad/s.

use ddpkit::ddp::{DdpOptions, SecondOrderPath, Strategy};
use ddpkit::ocp::{Settings, SolveResult};
use ddpkit::problems::ReachSpec;
use ddpkit::rbd::Model;

/// The largest distance of any joint from its position limits over the trajectory (0 inside).
fn violation(r: &SolveResult) -> f64 {
    let m = Model::panda();
    let (lo, hi) = (m.lower_limits(), m.upper_limits());
    r.xs.iter()
        .flat_map(|x| (0..7).map(move |i| (x[i] - x[i].clamp(lo[i], hi[i])).abs()))
        .fold(0.0, f64::max)
}

/// The largest excess of any joint speed over its velocity limit (0 inside).
fn velocity_violation(r: &SolveResult) -> f64 {
    let m = Model::panda();
    let vl = m.velocity_limits();
    r.xs.iter()
        .flat_map(|x| (0..7).map(move |i| (x[7 + i].abs() - vl[i]).max(0.0)))
        .fold(0.0, f64::max)
}

fn ilqr(w_limits: f64) -> SolveResult {
    let mut spec = ReachSpec::panda();
    spec.w_position_limits = w_limits;
    let b = spec.build().unwrap();
    let r = ddpkit::ilqr::solve(&b.problem, Settings::default(), &b.us_init).unwrap();
    assert!(r.status.converged(), "w_limits {w_limits}: {:?}", r.status);
    r
}

#[test]
fn penalty_brings_panda_reach_back_inside_the_joint_limits() {
    // Without the term: the reference optimum, 0.48 rad below joint 6's lower limit.
    let free = ilqr(0.0);
    assert!((free.cost - 10.5749640370).abs() <= 1e-9, "{}", free.cost);
    let lower6 = Model::panda().lower_limits()[5];
    let q6_min = free.xs.iter().map(|x| x[5]).fold(f64::INFINITY, f64::min);
    assert!(q6_min < lower6 - 0.4, "joint 6 reaches {q6_min}");
    // With it: the violation shrinks as the weight grows (a penalty, about ∝ 1/w), to ≤ 2 mrad
    // at w = 1e4, and the optimum costs more than the unconstrained one.
    let (w3, w4) = (ilqr(1e3), ilqr(1e4));
    let (v3, v4) = (violation(&w3), violation(&w4));
    assert!(
        v4 <= 2e-3 && v3 > 4.0 * v4,
        "violations {v3} (1e3), {v4} (1e4)"
    );
    assert!(w4.cost > free.cost + 0.1, "{} vs {}", w4.cost, free.cost);
    // Exact DDP (its own exact cost Hessian, limit rows included) reaches the same optimum.
    let mut spec = ReachSpec::panda();
    spec.w_position_limits = 1e4;
    let b = spec.build().unwrap();
    let options = DdpOptions {
        strategy: Strategy::Exact,
        path: SecondOrderPath::Contracted,
    };
    let exact = ddpkit::ddp::solve(&b.problem, Settings::default(), options, &b.us_init).unwrap();
    assert!(exact.status.converged(), "{:?}", exact.status);
    assert!(
        (exact.cost - w4.cost).abs() <= 1e-9 * w4.cost,
        "ddp-exact {} vs ilqr {}",
        exact.cost,
        w4.cost
    );
    assert!(violation(&exact) <= 2e-3);
}

#[test]
fn velocity_penalty_slows_panda_reach_down() {
    let mut spec = ReachSpec::panda();
    let free = spec.build().unwrap();
    let free = ddpkit::ilqr::solve(&free.problem, Settings::default(), &free.us_init).unwrap();
    assert!(
        velocity_violation(&free) > 9.0,
        "{}",
        velocity_violation(&free)
    );
    spec.w_position_limits = 1e4;
    spec.w_velocity_limits = 1e2;
    let b = spec.build().unwrap();
    let a = ddpkit::ilqr::solve(&b.problem, Settings::default(), &b.us_init).unwrap();
    let d = ddpkit::ddp::solve(
        &b.problem,
        Settings::default(),
        DdpOptions::default(),
        &b.us_init,
    )
    .unwrap();
    assert!(
        a.status.converged() && d.status.converged(),
        "{:?} {:?}",
        a.status,
        d.status
    );
    // Two solvers, one optimum; the speeds stay within 0.05 rad/s of their limits (measured
    // 0.032), the positions inside theirs.
    assert!(
        (a.cost - d.cost).abs() <= 1e-9 * a.cost,
        "ilqr {} vs ddp {}",
        a.cost,
        d.cost
    );
    assert!(velocity_violation(&a) <= 0.05, "{}", velocity_violation(&a));
    assert!(violation(&a) <= 2e-3, "{}", violation(&a));
}
