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
    // The policy's feedback on the clamped set is zero (Tassa et al.: K_C = 0): at the
    // converged trajectory every control exactly at its bound has a zero gain row and a zero
    // feed-forward (the box-QP keeps it there), and the free ones have feedback. The forward
    // pass clamps whatever K says, so only the gains themselves show this.
    for (name, r) in [("ilqr", &il), ("ddp", &dd)] {
        let (mut clamped, mut free_with_feedback) = (0, 0);
        for (k, u) in r.us.iter().enumerate() {
            for (i, (ui, l)) in u.iter().zip(LIMITS).enumerate() {
                let row_max = (0..r.gains[k].ncols())
                    .map(|j| r.gains[k][(i, j)].abs())
                    .fold(0.0, f64::max);
                if ui.abs() == l {
                    clamped += 1;
                    assert_eq!(row_max, 0.0, "{name}: K[{k}] row {i} at the bound");
                    assert_eq!(r.k[k][i], 0.0, "{name}: k[{k}][{i}] at the bound");
                } else if row_max > 0.0 {
                    free_with_feedback += 1;
                }
            }
        }
        assert!(clamped >= 10, "{name}: {clamped} controls at a bound");
        assert!(
            free_with_feedback > 100,
            "{name}: {free_with_feedback} free rows with feedback"
        );
    }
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

/// A scalar model `x⁺ = a x + b u + 0.1 sin(0.3 x)` and a cost that is not convex in `u`
/// (`½w_x(x − ½)² + ½w_u u² − ½c u² + d u + u⁴/20`, terminal `½w_N(x − ½)²`), found by a
/// random search over such problems: with `|u| ≤ lim` both controls end at the upper bound,
/// the second one by a step `ū + (lim − ū)` that rounds to an ulp below `lim`. The forward
/// pass must put it on the bound exactly, so that the projected gradient counts it as at the
/// bound (session 19; before, the solve converged an ulp inside and reported ‖∇J‖ = 0.28
/// from the gradient pointing out of the box there).
mod rounding_at_a_bound {
    use ddpkit::ad::{Cost, Dynamics, Scalar};
    use ddpkit::ddp::{self, DdpOptions, Strategy};
    use ddpkit::ilqr;
    use ddpkit::ocp::{ControlBounds, Problem, Settings};

    struct Scalar1 {
        a: f64,
        b: f64,
    }
    impl Dynamics for Scalar1 {
        type Data<T: Scalar> = ();
        fn nx(&self) -> usize {
            1
        }
        fn nu(&self) -> usize {
            1
        }
        fn create_data<T: Scalar>(&self) {}
        fn step<T: Scalar>(&self, _: &mut (), x: &[T], u: &[T], xn: &mut [T]) {
            xn[0] = x[0] * T::from(self.a)
                + u[0] * T::from(self.b)
                + (x[0] * T::from(0.3)).sin() * T::from(0.1);
        }
    }

    struct Bumpy {
        nu: usize,
        w: Vec<f64>,
        c: f64,
        d: f64,
    }
    impl Cost for Bumpy {
        type Data<T: Scalar> = ();
        fn nx(&self) -> usize {
            1
        }
        fn nu(&self) -> usize {
            self.nu
        }
        fn create_data<T: Scalar>(&self) {}
        fn n_residuals(&self) -> usize {
            1 + self.nu
        }
        fn weights(&self) -> &[f64] {
            &self.w
        }
        fn residuals<T: Scalar>(&self, _: &mut (), _k: usize, x: &[T], u: &[T], r: &mut [T]) {
            r[0] = x[0] - T::from(0.5);
            if self.nu == 1 {
                r[1] = u[0];
            }
        }
        fn has_scalar(&self) -> bool {
            self.nu == 1
        }
        fn scalar<T: Scalar>(&self, _: &mut (), _k: usize, _x: &[T], u: &[T]) -> T {
            let u = u[0];
            u * u * T::from(-0.5 * self.c) + u * T::from(self.d) + u * u * u * u * T::from(0.05)
        }
    }

    /// Infinite bounds are no bounds: a box of ±∞, and one open on the side the solution does
    /// not reach, give the unbounded solve's iterations, cost and gradient (bitwise: the
    /// box-QP's unconstrained Newton step is the Cholesky one up to rounding, so to 1e-12).
    #[test]
    fn infinite_bounds_are_no_bounds() {
        let problem = |bounds: Option<(f64, f64)>| {
            let p = Problem::new(
                Scalar1 { a: 0.9, b: 0.5 },
                Bumpy {
                    nu: 1,
                    w: vec![1.0, 1.0],
                    c: 0.0,
                    d: 0.3,
                },
                Bumpy {
                    nu: 0,
                    w: vec![5.0],
                    c: 0.0,
                    d: 0.0,
                },
                vec![-1.0],
                20,
            )
            .unwrap();
            match bounds {
                None => p,
                Some((lo, hi)) => p
                    .with_control_bounds(ControlBounds::uniform(vec![lo], vec![hi], 20).unwrap())
                    .unwrap(),
            }
        };
        let guess = vec![vec![0.0]; 20];
        let free = ilqr::solve(&problem(None), Settings::default(), &guess).unwrap();
        assert!(
            free.status.converged() && free.iterations > 1,
            "{:?}",
            free.status
        );
        let top = free
            .us
            .iter()
            .map(|u| u[0])
            .fold(f64::NEG_INFINITY, f64::max);
        for (lo, hi) in [
            (f64::NEG_INFINITY, f64::INFINITY),
            (f64::NEG_INFINITY, top + 1.0),
            (-1e3, f64::INFINITY),
        ] {
            let r = ilqr::solve(&problem(Some((lo, hi))), Settings::default(), &guess).unwrap();
            assert_eq!(r.iterations, free.iterations, "[{lo}, {hi}]");
            assert!(
                (r.cost - free.cost).abs() <= 1e-12 * free.cost,
                "[{lo}, {hi}]"
            );
            assert!(
                (r.gradient_norm - free.gradient_norm).abs() <= 1e-9,
                "[{lo}, {hi}]: {:e} vs {:e}",
                r.gradient_norm,
                free.gradient_norm
            );
        }
    }

    #[test]
    fn clamped_controls_land_exactly_on_their_bound() {
        let lim = 0.4447222196486621;
        let problem = Problem::new(
            Scalar1 {
                a: 0.7184056280485256,
                b: -0.2856868878118426,
            },
            Bumpy {
                nu: 1,
                w: vec![1.3119848670276175, 0.13088390575358047],
                c: 0.5984890973245616,
                d: -0.544719034829962,
            },
            Bumpy {
                nu: 0,
                w: vec![2.7010087202096407],
                c: 0.0,
                d: 0.0,
            },
            vec![0.2432893761351056],
            2,
        )
        .unwrap()
        .with_control_bounds(ControlBounds::uniform(vec![-lim], vec![lim], 2).unwrap())
        .unwrap();
        let guess = vec![vec![0.16617768792405896], vec![-0.4256790796480575]];
        let exact = DdpOptions {
            strategy: Strategy::Exact,
            ..Default::default()
        };
        for (name, r) in [
            (
                "ilqr",
                ilqr::solve(&problem, Settings::default(), &guess).unwrap(),
            ),
            (
                "ddp-exact",
                ddp::solve(&problem, Settings::default(), exact, &guess).unwrap(),
            ),
        ] {
            assert!(r.status.converged(), "{name}: {:?}", r.status);
            // The case itself: both controls exactly at the bound (the second was an ulp
            // below it).
            assert!(r.us[0][0] == lim, "{name}: u[0] = {}", r.us[0][0]);
            assert!(r.us[1][0] == lim, "{name}: u[1] = {}", r.us[1][0]);
            // The gradient pushes both out of the box: the projected gradient is zero.
            assert!(
                r.gradient_norm <= 1e-12,
                "{name}: projected gradient {:e} at the bound",
                r.gradient_norm
            );
            assert!(
                r.log.iter().all(|it| it.expected_reduction >= 0.0),
                "{name}: a step predicted an increase"
            );
        }
    }
}
