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
            rel <= 1e-9,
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
    // The horizon is checked before the bounds are sized by it (usize::MAX was a capacity
    // overflow panic).
    assert!(matches!(
        ControlBounds::uniform(vec![0.0], vec![1.0], 0),
        Err(ProblemError::EmptyHorizon)
    ));
    for horizon in [10_000_001, usize::MAX] {
        assert!(matches!(
            ControlBounds::symmetric(&[1.0], horizon),
            Err(ProblemError::InvalidSetting {
                name: "horizon",
                ..
            })
        ));
    }
}

/// The random family of bounded test problems that sessions 19 and 22 searched: dynamics
/// `x⁺_i = Σ_j A_ij x_j + Σ_j B_ij u_j + 0.1 sin(0.3 x_i) + e_i sin(x_i + u_{i mod nu})` and a
/// running cost that is not convex in `u`,
/// `Σ_i ½w_i(x_i − ½)² + Σ_j (½w_{nx+j} u_j² − ½c_j u_j² + d_j u_j + u_j⁴/20)`, with the terminal
/// cost `Σ_i ½w_{N,i}(x_i − ½)²`.
mod family {
    use ddpkit::ad::{Cost, Dynamics, Scalar};
    use ddpkit::ddp::{self, DdpOptions, Strategy};
    use ddpkit::ilqr;
    use ddpkit::ocp::{Problem, Settings, SolveResult};

    /// `ilqr`, `ddp` (the globalized one, when `hybrid`) and `ddp-exact` from `guess`, with
    /// the default settings.
    pub fn solve_all(
        problem: &Problem<Lin, Bumpy, Bumpy>,
        guess: &[Vec<f64>],
        hybrid: bool,
    ) -> Vec<(&'static str, SolveResult)> {
        let exact = DdpOptions {
            strategy: Strategy::Exact,
            ..Default::default()
        };
        let s = Settings::default;
        let mut out = vec![("ilqr", ilqr::solve(problem, s(), guess).unwrap())];
        if hybrid {
            let r = ddp::solve(problem, s(), DdpOptions::default(), guess).unwrap();
            out.push(("ddp", r));
        }
        out.push(("ddp-exact", ddp::solve(problem, s(), exact, guess).unwrap()));
        out
    }

    pub struct Lin {
        pub nx: usize,
        pub nu: usize,
        /// Row-major `nx × nx`.
        pub a: Vec<f64>,
        /// Row-major `nx × nu`.
        pub b: Vec<f64>,
        pub e: Vec<f64>,
    }
    impl Lin {
        /// The scalar model `x⁺ = a x + b u + 0.1 sin(0.3 x)`.
        pub fn scalar(a: f64, b: f64) -> Self {
            Lin {
                nx: 1,
                nu: 1,
                a: vec![a],
                b: vec![b],
                e: vec![0.0],
            }
        }
        /// The step in `f64`, for costs recomputed outside the solver.
        pub fn step_f64(&self, x: &[f64], u: &[f64]) -> Vec<f64> {
            let mut xn = vec![0.0; self.nx];
            self.step(&mut (), x, u, &mut xn);
            xn
        }
    }
    impl Dynamics for Lin {
        type Data<T: Scalar> = ();
        fn nx(&self) -> usize {
            self.nx
        }
        fn nu(&self) -> usize {
            self.nu
        }
        fn create_data<T: Scalar>(&self) {}
        fn step<T: Scalar>(&self, _: &mut (), x: &[T], u: &[T], xn: &mut [T]) {
            for i in 0..self.nx {
                let mut s = x[0] * T::from(self.a[i * self.nx]);
                for j in 1..self.nx {
                    s += x[j] * T::from(self.a[i * self.nx + j]);
                }
                for j in 0..self.nu {
                    s += u[j] * T::from(self.b[i * self.nu + j]);
                }
                s += (x[i] * T::from(0.3)).sin() * T::from(0.1);
                if self.e[i] != 0.0 {
                    s += (x[i] + u[i % self.nu]).sin() * T::from(self.e[i]);
                }
                xn[i] = s;
            }
        }
    }

    pub struct Bumpy {
        pub nx: usize,
        /// 0 for a terminal cost.
        pub nu: usize,
        /// `nx + nu` weights.
        pub w: Vec<f64>,
        pub c: Vec<f64>,
        pub d: Vec<f64>,
    }
    impl Bumpy {
        /// The cost in `f64`, term by term as the definition above.
        pub fn value(&self, x: &[f64], u: &[f64]) -> f64 {
            let mut l = 0.0;
            for (i, xi) in x.iter().enumerate() {
                l += 0.5 * self.w[i] * (xi - 0.5).powi(2);
            }
            for (j, v) in u.iter().enumerate() {
                l += 0.5 * self.w[self.nx + j] * v * v - 0.5 * self.c[j] * v * v
                    + self.d[j] * v
                    + 0.05 * v.powi(4);
            }
            l
        }
    }
    impl Cost for Bumpy {
        type Data<T: Scalar> = ();
        fn nx(&self) -> usize {
            self.nx
        }
        fn nu(&self) -> usize {
            self.nu
        }
        fn create_data<T: Scalar>(&self) {}
        fn n_residuals(&self) -> usize {
            self.nx + self.nu
        }
        fn weights(&self) -> &[f64] {
            &self.w
        }
        fn residuals<T: Scalar>(&self, _: &mut (), _k: usize, x: &[T], u: &[T], r: &mut [T]) {
            for i in 0..self.nx {
                r[i] = x[i] - T::from(0.5);
            }
            for j in 0..self.nu {
                r[self.nx + j] = u[j];
            }
        }
        fn has_scalar(&self) -> bool {
            self.nu > 0
        }
        fn scalar<T: Scalar>(&self, _: &mut (), _k: usize, _x: &[T], u: &[T]) -> T {
            let mut s = T::from(0.0);
            for j in 0..self.nu {
                let v = u[j];
                s += v * v * T::from(-0.5 * self.c[j])
                    + v * T::from(self.d[j])
                    + v * v * v * v * T::from(0.05);
            }
            s
        }
    }
}

/// A problem of the family with one state and one control (`x⁺ = a x + b u + 0.1 sin(0.3 x)`),
/// found by a random search: with `|u| ≤ lim` both controls end at the upper bound, the second
/// one by a step `ū + (lim − ū)` that rounds to an ulp below `lim`. The forward pass must put it
/// on the bound exactly, so that the projected gradient counts it as at the bound (session 19;
/// before, the solve converged an ulp inside and reported ‖∇J‖ = 0.28 from the gradient
/// pointing out of the box there).
mod rounding_at_a_bound {
    use super::family::{solve_all, Bumpy, Lin};
    use ddpkit::ilqr;
    use ddpkit::ocp::{ControlBounds, Problem, Settings};

    /// Infinite bounds are no bounds: a box of ±∞, and one open on the side the solution does
    /// not reach, give the unbounded solve's status, iterations, every iteration's cost and
    /// the controls (to 1e-12: the box-QP's unconstrained Newton step is the Cholesky one up
    /// to rounding), and the box of ±∞ every iteration's gradient too.
    #[test]
    fn infinite_bounds_are_no_bounds() {
        let problem = |bounds: Option<(f64, f64)>| {
            let p = Problem::new(
                Lin::scalar(0.9, 0.5),
                Bumpy {
                    nx: 1,
                    nu: 1,
                    w: vec![1.0, 1.0],
                    c: vec![0.0],
                    d: vec![0.3],
                },
                Bumpy {
                    nx: 1,
                    nu: 0,
                    w: vec![5.0],
                    c: vec![],
                    d: vec![],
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
            assert_eq!(
                (r.status, r.iterations),
                (free.status, free.iterations),
                "[{lo}, {hi}]"
            );
            assert!(
                (r.cost - free.cost).abs() <= 1e-12 * free.cost,
                "[{lo}, {hi}]"
            );
            // The path: every iteration's cost and, for the box of ±∞, its gradient (order 1
            // at the start, so relative 1e-12 is a real check, where the final ones are both
            // below the 1e-9 tolerance; a half-open box reports the projected residual, which
            // its finite side caps at the distance to it: 1.94 against 6.02 at the guess).
            assert_eq!(r.log.len(), free.log.len(), "[{lo}, {hi}]");
            for (a, b) in r.log.iter().zip(&free.log) {
                assert!(
                    (a.cost - b.cost).abs() <= 1e-12 * b.cost,
                    "[{lo}, {hi}], iteration {}: J {} vs {}",
                    a.iteration,
                    a.cost,
                    b.cost
                );
                if lo.is_infinite() && hi.is_infinite() {
                    assert!(
                        (a.gradient_norm - b.gradient_norm).abs()
                            <= 1e-12 * b.gradient_norm.max(1e-3),
                        "[{lo}, {hi}], iteration {}: {:e} vs {:e}",
                        a.iteration,
                        a.gradient_norm,
                        b.gradient_norm
                    );
                }
            }
            // The final gradients (both 1.25e-9, bitwise equal in session 23; the iterates
            // agree to 1e-12, which bounds their gradients' difference far below 1e-6 of it).
            assert!(
                (r.gradient_norm - free.gradient_norm).abs() <= 1e-6 * free.gradient_norm,
                "{:?} {:e}, {:?} {:e}",
                r.status,
                r.gradient_norm,
                free.status,
                free.gradient_norm
            );
            assert!(
                free.log[0].gradient_norm > 0.1,
                "{}",
                free.log[0].gradient_norm
            );
            for (a, b) in r.us.iter().zip(&free.us) {
                assert!(
                    (a[0] - b[0]).abs() <= 1e-12,
                    "[{lo}, {hi}]: {} vs {}",
                    a[0],
                    b[0]
                );
            }
        }
    }

    #[test]
    fn clamped_controls_land_exactly_on_their_bound() {
        let lim = 0.4447222196486621;
        let problem = Problem::new(
            Lin::scalar(0.7184056280485256, -0.2856868878118426),
            Bumpy {
                nx: 1,
                nu: 1,
                w: vec![1.3119848670276175, 0.13088390575358047],
                c: vec![0.5984890973245616],
                d: vec![-0.544719034829962],
            },
            Bumpy {
                nx: 1,
                nu: 0,
                w: vec![2.7010087202096407],
                c: vec![],
                d: vec![],
            },
            vec![0.2432893761351056],
            2,
        )
        .unwrap()
        .with_control_bounds(ControlBounds::uniform(vec![-lim], vec![lim], 2).unwrap())
        .unwrap();
        let guess = vec![vec![0.16617768792405896], vec![-0.4256790796480575]];
        for (name, r) in solve_all(&problem, &guess, false) {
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

/// The reported gradient with bounds is the projected-gradient residual
/// `‖u − Π(u − ∇J)‖_∞`, checked against central differences of the cost on a problem of the
/// family (4 states, 2 controls, N = 46; seed 262 of session 22's search). On it iLQR's line
/// search takes α < 1 to the end, so a control the box-QP clamps approaches its bound by a
/// factor (1 − α) per iteration and ends inside it by less than 1e-6, with the gradient pointing
/// out of the box. Before session 22 the measure counted such a control as free and the solve
/// reported ‖∇J‖ = 0.35 at a point stationary to 1e-6.
mod projected_gradient_residual {
    use super::family::{solve_all, Bumpy, Lin};
    use ddpkit::ocp::{ControlBounds, Problem};

    const LIM: [f64; 2] = [0.8309609978971586, 0.7864538187400066];
    const GUESS: [[f64; 2]; 46] = [
        [0.5231611968972913, 0.6897758114843399],
        [-0.1536686655794982, -0.46753396112809203],
        [0.7291794393718016, 0.2695767037536264],
        [0.19620599398226846, 0.277209039569544],
        [0.6433708734684795, -0.342546228819925],
        [-0.6885909585028323, 0.3884884860044341],
        [-0.5164057771350806, -0.3888016731739155],
        [0.1795495946867507, 0.34654269470876187],
        [0.25109865183334223, -0.3968127392470648],
        [0.09243500029483742, 0.7737465255781936],
        [-0.6888490399378908, -0.2641012073311987],
        [0.2974793574961858, 0.7202699961981499],
        [-0.6866259155355343, -0.47160454436920846],
        [0.24455585390313672, -0.13747686656998603],
        [-0.6697325301177895, 0.21605801805596225],
        [0.11244382369882644, -0.39145021071600145],
        [-0.6259558642140358, 0.1687104852651894],
        [-0.5244562107283435, -0.6828839066777387],
        [-0.6346713025808384, 0.12930805377709498],
        [-0.3497668045391656, 0.35273171588356844],
        [0.6284474762732715, -0.5945377339758948],
        [0.632042110359545, -0.17508305759714626],
        [-0.2472565567952828, -0.5201775510572171],
        [0.7935446768173888, 0.08086304203354877],
        [-0.6160977169303847, -0.14556505571505796],
        [-0.00504073512976988, 0.25956327437774374],
        [-0.09844259814367384, -0.19741058337178718],
        [-0.3766926022824338, -0.7166544062400958],
        [0.7415800683114306, 0.76046022480834],
        [0.7189487759547906, -0.5021721753061809],
        [0.2961933685802256, 0.31675490812565454],
        [-0.41665560813948943, 0.5369647478908898],
        [-0.3549946872369846, -0.7427845194130279],
        [0.2047611976816357, 0.7488854890459099],
        [-0.006277260889763547, -0.5312080951470158],
        [-0.18416228220093067, 0.5241120630145618],
        [0.6380590168279789, -0.3144466956468574],
        [-0.438053298714158, 0.39891935207299156],
        [-0.39844501325717957, -0.018971535330726264],
        [-0.49994339905052115, -0.49957926155773963],
        [-0.4852695381486156, -0.7538341566239981],
        [-0.20487930465901283, -0.6541267306967238],
        [0.657861437003443, -0.6446362298800207],
        [0.5433031641194543, 0.29100821935571053],
        [-0.5328099871504453, 0.018450101445536937],
        [0.8123772039628352, 0.5028397031344528],
    ];

    fn models() -> (Lin, Bumpy, Bumpy) {
        (
            Lin {
                nx: 4,
                nu: 2,
                a: vec![
                    -0.3924781495219486,
                    -0.48930686134898116,
                    0.18301436585493958,
                    -0.2921578032202277,
                    0.46590795341426416,
                    -0.4512051600384269,
                    -0.44313403793193407,
                    0.03491270235713151,
                    -0.26614009811837275,
                    -0.10138438687510709,
                    -0.077780361578075,
                    0.3527071549873383,
                    0.1581512555556922,
                    0.3569300575713893,
                    -0.0024859351880821556,
                    -0.3487948260955079,
                ],
                b: vec![
                    -0.9953461432887354,
                    -0.15001200817869886,
                    -0.354740350197305,
                    0.5015623406123519,
                    0.7262289950633205,
                    -0.45342601381188063,
                    -0.7995633757944236,
                    0.4096739122607451,
                ],
                e: vec![
                    -0.6472216975859632,
                    -0.7902694275950073,
                    -0.1265891709524194,
                    0.5705604683762957,
                ],
            },
            Bumpy {
                nx: 4,
                nu: 2,
                w: vec![
                    0.6973498826621841,
                    2.6872264162323503,
                    2.1937730325663685,
                    0.944209783718674,
                    0.3161075034310086,
                    0.4687055306211203,
                ],
                c: vec![0.2055139449188288, 1.2053683587337916],
                d: vec![0.6301661657030899, 0.2742349973726006],
            },
            Bumpy {
                nx: 4,
                nu: 0,
                w: vec![
                    1.5262601038826775,
                    1.7223352964461691,
                    7.523446924116737,
                    1.5221792565382382,
                ],
                c: vec![],
                d: vec![],
            },
        )
    }

    const X0: [f64; 4] = [
        -1.6802288153198872,
        -0.2535730599880597,
        1.9590593899532243,
        1.361539879201163,
    ];

    /// J(u₀ … u₄₅) in `f64`, from the models' definitions (not the solver's rollout).
    fn cost(us: &[Vec<f64>]) -> f64 {
        let (dynamics, running, terminal) = models();
        let mut x = X0.to_vec();
        let mut total = 0.0;
        for u in us {
            total += running.value(&x, u);
            x = dynamics.step_f64(&x, u);
        }
        total + terminal.value(&x, &[])
    }

    #[test]
    fn the_reported_gradient_is_the_projected_residual() {
        let (dynamics, running, terminal) = models();
        let problem = Problem::new(dynamics, running, terminal, X0.to_vec(), 46)
            .unwrap()
            .with_control_bounds(ControlBounds::symmetric(&LIM, 46).unwrap())
            .unwrap();
        let guess: Vec<Vec<f64>> = GUESS.iter().map(|u| u.to_vec()).collect();
        for (name, r) in solve_all(&problem, &guess, true) {
            assert!(r.status.converged(), "{name}: {:?}", r.status);
            let j = cost(&r.us);
            assert!(
                (j - r.cost).abs() <= 1e-12 * j,
                "{name}: J {j} vs {}",
                r.cost
            );
            // The residual from central differences (h = 1e-6; the cost is smooth here, so
            // the error is about 1e-9), and the crawl: a control inside its bound by less
            // than 1e-6 with the gradient pointing out, |∇J| > 0.1.
            let (mut residual, mut crawling) = (0.0_f64, 0);
            for k in 0..46 {
                for i in 0..2 {
                    let h = 1e-6;
                    let (mut up, mut down) = (r.us.clone(), r.us.clone());
                    up[k][i] += h;
                    down[k][i] -= h;
                    let g = (cost(&up) - cost(&down)) / (2.0 * h);
                    let u = r.us[k][i];
                    let room = if g > 0.0 { u + LIM[i] } else { LIM[i] - u };
                    residual = residual.max(g.abs().min(room));
                    if room > 0.0 && room < 1e-6 && g.abs() > 0.1 {
                        crawling += 1;
                    }
                }
            }
            assert!(
                (r.gradient_norm - residual).abs() <= 1e-8,
                "{name}: reported {:e}, finite differences {residual:e}",
                r.gradient_norm
            );
            assert!(r.gradient_norm <= 1e-4, "{name}: {:e}", r.gradient_norm);
            if name == "ilqr" {
                assert!(crawling > 0, "no control ends just inside a bound");
            }
        }
    }
}
