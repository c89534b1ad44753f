//! Control-limited iLQR/DDP (box-QP backward pass, clamped forward pass) on panda-reach.

use ddpkit::ddp::{self, DdpOptions};
use ddpkit::ilqr;
use ddpkit::ocp::{ControlBounds, ProblemError, Settings, SolveResult};
use ddpkit::problems::ReachSpec;

const LIMITS: [f64; 7] = [25.0, 25.0, 25.0, 25.0, 6.0, 6.0, 6.0];
/// Crocoddyl 3.2 BoxFDDP on the same problem (`croc_reach.py --solvers boxfddp --ulim
/// 25,25,25,25,6,6,6`, see docs/benchmarks.md), converged in 26 iterations.
const BOXFDDP_COST: f64 = 10.687456302852462;

fn solve_both(spec: &ReachSpec) -> (SolveResult, SolveResult) {
    let b = spec.build().unwrap();
    (
        ilqr::solve(&b.problem, Settings::default(), &b.us_init).unwrap(),
        ddp::solve(
            &b.problem,
            Settings::default(),
            DdpOptions::default(),
            &b.us_init,
        )
        .unwrap(),
    )
}

#[test]
fn torque_limited_panda_reach() {
    let unconstrained = solve_both(&ReachSpec::panda()).0;
    let mut spec = ReachSpec::panda();
    spec.torque_limits = Some(LIMITS.to_vec());
    let (il, dd) = solve_both(&spec);
    for (name, r) in [("ilqr", &il), ("ddp", &dd)] {
        assert!(r.status.converged(), "{name}: {:?}", r.status);
        let rel = (r.cost - BOXFDDP_COST).abs() / BOXFDDP_COST;
        assert!(
            rel <= 1e-6,
            "{name}: J = {} vs BoxFDDP {BOXFDDP_COST}",
            r.cost
        );
        for u in &r.us {
            for (ui, l) in u.iter().zip(LIMITS) {
                assert!(ui.abs() <= l + 1e-12, "{name}: |u| = {} > {l}", ui.abs());
            }
        }
    }
    assert!((il.cost - dd.cost).abs() <= 1e-9 * il.cost);
    // Every joint whose unconstrained optimal torque exceeds its limit saturates in the
    // bounded solution, at the knots where the violation is largest.
    let mut saturated_joints = 0;
    for (i, lim) in LIMITS.iter().enumerate() {
        let (k_worst, worst) = unconstrained
            .us
            .iter()
            .enumerate()
            .map(|(k, u)| (k, u[i].abs()))
            .fold((0, 0.0), |a, b| if b.1 > a.1 { b } else { a });
        if worst > *lim {
            saturated_joints += 1;
            let at_bound = il.us.iter().filter(|u| u[i].abs() == *lim).count();
            assert!(at_bound > 0, "joint {i} never saturates");
            assert_eq!(il.us[k_worst][i].abs(), *lim, "joint {i} at knot {k_worst}");
        }
    }
    assert!(saturated_joints >= 2, "the limits must be active somewhere");
}

#[test]
fn generous_bounds_reproduce_the_unconstrained_solution() {
    let (a, b) = solve_both(&ReachSpec::panda());
    let mut spec = ReachSpec::panda();
    spec.torque_limits = Some(vec![1e3; 7]);
    let (c, d) = solve_both(&spec);
    for (free, bounded) in [(&a, &c), (&b, &d)] {
        assert_eq!(free.iterations, bounded.iterations);
        assert!((free.cost - bounded.cost).abs() <= 1e-9 * free.cost);
        for (u, v) in free.us.iter().zip(&bounded.us) {
            for (x, y) in u.iter().zip(v) {
                assert!((x - y).abs() <= 1e-9, "{x} vs {y}");
            }
        }
    }
}

#[test]
fn invalid_bounds_are_errors() {
    let b = ReachSpec::panda().build().unwrap();
    let p = b.problem;
    let bad = |lower: f64, upper: f64, index: usize| {
        let (mut lo, mut hi) = (vec![-1.0; 7], vec![1.0; 7]);
        (lo[index], hi[index]) = (lower, upper);
        match ControlBounds::uniform(lo, hi, 100) {
            Err(ProblemError::InvalidBounds {
                knot: 0,
                index: i,
                lower: l,
                upper: u,
            }) => {
                assert_eq!(i, index);
                assert!(l.to_bits() == lower.to_bits() && u.to_bits() == upper.to_bits());
            }
            other => panic!("({lower}, {upper}) at {index}: {other:?}"),
        }
    };
    bad(1.0, 0.0, 0);
    bad(f64::NAN, 1.0, 3);
    bad(-1.0, f64::NAN, 6);
    // An empty box at infinity: u would be clamped to ±∞ (and ∞ − ∞ = NaN in the box-QP).
    bad(f64::INFINITY, f64::INFINITY, 2);
    bad(f64::NEG_INFINITY, f64::NEG_INFINITY, 5);
    // Infinite bounds on the open side are allowed.
    assert!(
        ControlBounds::uniform(vec![f64::NEG_INFINITY; 7], vec![f64::INFINITY; 7], 100).is_ok()
    );
    let e = ControlBounds::symmetric(&[1.0, 1.0, -2.0, 1.0, 1.0, 1.0, 1.0], 100).unwrap_err();
    assert!(e.to_string().contains("lower 2 / upper -2"), "{e}");
    // Knot counts and lengths of lower and upper must agree.
    assert!(matches!(
        ControlBounds::per_knot(vec![vec![0.0; 7]; 3], vec![vec![1.0; 7]; 2]),
        Err(ProblemError::Dimension {
            expected: 3,
            got: 2,
            ..
        })
    ));
    assert!(matches!(
        ControlBounds::per_knot(
            vec![vec![0.0; 7]; 3],
            vec![vec![1.0; 7], vec![1.0; 6], vec![1.0; 7]]
        ),
        Err(ProblemError::Dimension {
            expected: 7,
            got: 6,
            ..
        })
    ));
    // Lengths against the problem.
    assert!(matches!(
        p.clone()
            .with_control_bounds(ControlBounds::symmetric(&[1.0; 6], 100).unwrap()),
        Err(ProblemError::Dimension {
            expected: 7,
            got: 6,
            ..
        })
    ));
    assert!(matches!(
        p.clone()
            .with_control_bounds(ControlBounds::symmetric(&[1.0; 7], 99).unwrap()),
        Err(ProblemError::Dimension {
            expected: 100,
            got: 99,
            ..
        })
    ));
    assert!(p
        .with_control_bounds(ControlBounds::symmetric(&[1.0; 7], 100).unwrap())
        .is_ok());
    let mut spec = ReachSpec::panda();
    spec.torque_limits = Some(vec![-1.0; 7]);
    assert!(spec.build().is_err());
}
