//! `Dynamics::control_affine`: the claim holds for the models that make it (their exact
//! `(λᵀf)_uu` is zero), and the solver's reordering (Q_uu checked before the knot's
//! second-order terms) changes no iterate.

use ddpkit::ad::{Cost, Dynamics, DynamicsDerivatives, DynamicsWorkspace, Integrator, Scalar};
use ddpkit::ddp::{self, DdpOptions, Strategy};
use ddpkit::linalg::{Mat, MatMut, MatRef};
use ddpkit::ocp::{ControlBounds, Problem, Settings};
use ddpkit::problems::{PendulumSpec, ReachSpec};

/// Delegates everything to `D` but claims nothing about the control; with `records: false` it
/// keeps no step record either (so the derivatives run ABA at every knot).
struct NotAffine<D> {
    inner: D,
    records: bool,
}

impl<D: Dynamics> Dynamics for NotAffine<D> {
    type Data<T: Scalar> = D::Data<T>;
    fn nx(&self) -> usize {
        self.inner.nx()
    }
    fn nu(&self) -> usize {
        self.inner.nu()
    }
    fn create_data<T: Scalar>(&self) -> Self::Data<T> {
        self.inner.create_data()
    }
    fn data_bytes<T: Scalar>(&self) -> u64 {
        self.inner.data_bytes::<T>()
    }
    fn step<T: Scalar>(&self, d: &mut Self::Data<T>, x: &[T], u: &[T], xnext: &mut [T]) {
        self.inner.step(d, x, u, xnext)
    }
    // The solver hands this model records of its own `record_len` and caches of its own
    // `derivative_cache_len` (0): with `records: false` and always for the cache, empty slices,
    // which the inner model ignores.
    #[allow(clippy::too_many_arguments)]
    fn jacobians_structured(
        &self,
        ws: DynamicsWorkspace<'_, Self>,
        x: &[f64],
        u: &[f64],
        record: &[f64],
        cache: &mut [f64],
        fx: MatMut<'_, f64>,
        fu: MatMut<'_, f64>,
    ) -> bool {
        self.inner
            .jacobians_structured(ws, x, u, record, cache, fx, fu)
    }
    fn record_len(&self) -> usize {
        if self.records {
            self.inner.record_len()
        } else {
            0
        }
    }
    fn step_recorded(
        &self,
        d: &mut Self::Data<f64>,
        x: &[f64],
        u: &[f64],
        xnext: &mut [f64],
        record: &mut [f64],
    ) {
        self.inner.step_recorded(d, x, u, xnext, record)
    }
    fn contracted_hessian_structured(
        &self,
        ws: DynamicsWorkspace<'_, Self>,
        x: &[f64],
        u: &[f64],
        lambda: &[f64],
        first: Option<(MatRef<'_, f64>, MatRef<'_, f64>)>,
        record: &[f64],
        cache: &[f64],
        hxx: MatMut<'_, f64>,
        hux: MatMut<'_, f64>,
        huu: MatMut<'_, f64>,
    ) -> bool {
        self.inner
            .contracted_hessian_structured(ws, x, u, lambda, first, record, cache, hxx, hux, huu)
    }
}

/// The generic hyper-dual `(λᵀf)_uu` at a few points: exactly zero for a model that claims
/// `control_affine` (no product of two u-dependent terms exists in its step).
fn check_huu_zero<D: Dynamics>(name: &str, d: &D, scale: f64) {
    assert!(d.control_affine(), "{name}");
    let (nx, nu) = (d.nx(), d.nu());
    let mut e = DynamicsDerivatives::new(d);
    let (mut hxx, mut hux, mut huu) = (Mat::zeros(nx, nx), Mat::zeros(nu, nx), Mat::zeros(nu, nu));
    for s in 0..3 {
        let f = |i: usize| ((i + 5 * s + 1) as f64 * 0.61).sin();
        let x: Vec<f64> = (0..nx).map(f).collect();
        let u: Vec<f64> = (0..nu).map(|i| scale * f(i + 3)).collect();
        let lambda: Vec<f64> = (0..nx).map(|i| f(i + 11)).collect();
        e.contracted_hessian_reference(
            d,
            &x,
            &u,
            &lambda,
            hxx.as_mut(),
            hux.as_mut(),
            huu.as_mut(),
        );
        let hmax = (0..nx)
            .flat_map(|j| (0..nx).map(move |i| (i, j)))
            .map(|(i, j)| hxx[(i, j)].abs())
            .fold(0.0, f64::max);
        assert!(hmax > 0.0, "{name}: a trivial point");
        for j in 0..nu {
            for i in 0..nu {
                assert_eq!(huu[(i, j)], 0.0, "{name}: (λᵀf)_uu[{i},{j}]");
            }
        }
    }
}

#[test]
fn affine_claims_hold() {
    let panda = ReachSpec::panda().build().unwrap();
    check_huu_zero("panda", panda.problem.dynamics(), 10.0);
    let pend = PendulumSpec::swingup().built().unwrap();
    check_huu_zero("pendulum", pend.problem.dynamics(), 1.0);
    // RK4 evaluates a at states that depend on u: not affine.
    let rk4 = ddpkit::ad::Discretized::new(
        ddpkit::rbd::ocp::ArmDynamics::new(ddpkit::rbd::Model::panda()),
        Integrator::Rk4,
        0.01,
    )
    .unwrap();
    assert!(!rk4.control_affine());
}

fn with_bounds<D: Dynamics, C: Cost, CT: Cost>(
    bounds: Option<&ControlBounds>,
    p: Problem<D, C, CT>,
) -> Problem<D, C, CT> {
    match bounds {
        Some(b) => p.with_control_bounds(b.clone()).unwrap(),
        None => p,
    }
}

/// Exact DDP on panda-reach (and with torque limits, the box-QP backward pass) for a few
/// iterations: iterates, λ and pass counts bitwise equal whether the solver checks `Q_uu`
/// before the knot's terms or not, and whether the terms use the rollout's records or
/// recompute the acceleration (a record from the wrong knot would change them).
#[test]
fn checking_quu_first_changes_no_iterate() {
    let built = ReachSpec::panda().build().unwrap();
    let exact = DdpOptions {
        strategy: Strategy::Exact,
        ..Default::default()
    };
    let s = Settings::default().with_max_iterations(6);
    let limits = [25.0, 25.0, 25.0, 25.0, 6.0, 6.0, 6.0];
    for bounded in [false, true] {
        let p = &built.problem;
        let bounds = ControlBounds::uniform(
            limits.iter().map(|l| -l).collect(),
            limits.to_vec(),
            p.horizon(),
        )
        .unwrap();
        let bound_if = bounded.then_some(&bounds);
        let plain = with_bounds(
            bound_if,
            Problem::new(
                p.dynamics().clone(),
                p.running().clone(),
                p.terminal().clone(),
                p.x0().to_vec(),
                p.horizon(),
            )
            .unwrap(),
        );
        let wrap = |records| {
            with_bounds(
                bound_if,
                Problem::new(
                    NotAffine {
                        inner: p.dynamics().clone(),
                        records,
                    },
                    p.running().clone(),
                    p.terminal().clone(),
                    p.x0().to_vec(),
                    p.horizon(),
                )
                .unwrap(),
            )
        };
        let a = ddp::solve(&plain, s.clone(), exact, &built.us_init).unwrap();
        assert!(a.log[0].backward_passes > 1, "the first iteration raises λ");
        assert_eq!(bounded, plain.control_bounds().is_some());
        for records in [true, false] {
            let other = wrap(records);
            let b = ddp::solve(&other, s.clone(), exact, &built.us_init).unwrap();
            let what = format!("bounded {bounded}, records {records}");
            assert_eq!(a.log.len(), b.log.len(), "{what}");
            for (x, y) in a.log.iter().zip(&b.log) {
                assert_eq!(x.backward_passes, y.backward_passes, "{what}");
                assert_eq!(x.cost, y.cost, "{what}: iteration {}", x.iteration);
                assert_eq!(x.lambda, y.lambda, "{what}");
            }
            assert_eq!(a.xs, b.xs, "{what}");
            assert_eq!(a.us, b.us, "{what}");
        }
    }
}

/// RK4's derivative cache (the four stage acceleration Jacobians kept per knot with `f_x, f_u`)
/// changes no iterate of exact DDP: against the same dynamics behind `NotAffine`, whose
/// `derivative_cache_len` is 0, so the solver keeps no cache and the inner model gets empty
/// ones (its Hessian recomputes the stage Jacobians at every pass), bitwise equal
/// iterates, λ and pass counts, with one thread and with two (chunked knots).
#[test]
fn rk4_derivative_cache_changes_no_iterate() {
    let mut spec = ReachSpec::panda();
    spec.integrator = Integrator::Rk4;
    let built = spec.build().unwrap();
    let p = &built.problem;
    assert_eq!(p.dynamics().derivative_cache_len(), 4 * 7 * 21);
    let exact = DdpOptions {
        strategy: Strategy::Exact,
        ..Default::default()
    };
    let hidden = Problem::new(
        NotAffine {
            inner: p.dynamics().clone(),
            records: true,
        },
        p.running().clone(),
        p.terminal().clone(),
        p.x0().to_vec(),
        p.horizon(),
    )
    .unwrap();
    assert_eq!(hidden.dynamics().derivative_cache_len(), 0);
    for threads in [1, 2] {
        let s = Settings::default()
            .with_max_iterations(4)
            .with_threads(threads);
        let a = ddp::solve(p, s.clone(), exact, &built.us_init).unwrap();
        let b = ddp::solve(&hidden, s, exact, &built.us_init).unwrap();
        assert!(a.log[0].backward_passes > 1, "the first iteration raises λ");
        assert_eq!(a.log.len(), b.log.len(), "threads {threads}");
        for (x, y) in a.log.iter().zip(&b.log) {
            assert_eq!(x.backward_passes, y.backward_passes, "threads {threads}");
            assert_eq!(
                x.cost, y.cost,
                "threads {threads}: iteration {}",
                x.iteration
            );
            assert_eq!(x.lambda, y.lambda, "threads {threads}");
        }
        assert_eq!(a.xs, b.xs, "threads {threads}");
        assert_eq!(a.us, b.us, "threads {threads}");
    }
}
