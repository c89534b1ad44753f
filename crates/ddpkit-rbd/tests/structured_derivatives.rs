//! The structured fast paths (RNEA route for the arm, chain rule through the Euler schemes and
//! through RK4's stages, analytic residual Jacobian of the reach cost) against the generic
//! dual-number references.

use ddpkit_ad::{
    Cost, CostDerivatives, CostExpansion, CostHessian, Discretized, DynamicsDerivatives, Integrator,
};
use ddpkit_linalg::Mat;
use ddpkit_rbd::ocp::{ArmDynamics, ReachCost, ReachWeights};
use ddpkit_rbd::Model;

const TOL: f64 = 1e-9;

fn assert_close(what: &str, a: &Mat<f64>, b: &Mat<f64>) {
    assert_eq!(
        (a.nrows(), a.ncols()),
        (b.nrows(), b.ncols()),
        "{what}: shape"
    );
    let scale = (0..b.ncols())
        .flat_map(|j| (0..b.nrows()).map(move |i| (i, j)))
        .map(|(i, j)| b[(i, j)].abs())
        .fold(0.0, f64::max);
    for j in 0..b.ncols() {
        for i in 0..b.nrows() {
            let (x, y) = (a[(i, j)], b[(i, j)]);
            assert!(
                (x - y).abs() <= TOL * scale,
                "{what}[{i},{j}]: fast {x} vs reference {y} (scale {scale})"
            );
        }
    }
}

fn points() -> Vec<(Vec<f64>, Vec<f64>, Vec<f64>)> {
    let mut out = Vec::new();
    for s in 0..4 {
        let f = |i: usize, a: f64| ((i as f64 + 1.0) * a + s as f64 * 0.7).sin();
        let q: Vec<f64> = (0..7).map(|i| 1.2 * f(i, 0.9)).collect();
        let v: Vec<f64> = (0..7).map(|i| 0.8 * f(i, 1.7)).collect();
        let x: Vec<f64> = q.iter().chain(&v).copied().collect();
        let u: Vec<f64> = (0..7).map(|i| 5.0 * f(i, 2.3)).collect();
        let lam: Vec<f64> = (0..14).map(|i| 3.0 * f(i, 0.37)).collect();
        out.push((x, u, lam));
    }
    out
}

fn check_dynamics(integrator: Integrator, damping: bool) {
    check_dynamics_on(Model::panda(), integrator, damping);
}

/// The test tree of `stress_arm.rs` (7 joints: prismatic ones, revolute axes off z, a
/// continuous joint, a three-way branch, fixed joints mid-chain): the Panda's axes are all
/// along z, which the fast paths' z-axis shortcuts cover alone.
fn stress_arm() -> Model {
    Model::from_urdf_str(include_str!("fixtures/stress_arm.urdf")).unwrap()
}

fn check_dynamics_on(mut model: Model, integrator: Integrator, damping: bool) {
    assert_eq!(model.nv(), 7);
    model.set_apply_damping(damping);
    let dynamics = Discretized::new(ArmDynamics::new(model), integrator, 0.01).unwrap();
    let mut e = DynamicsDerivatives::new(&dynamics);
    for (x, u, lam) in points() {
        let (mut fx, mut fu) = (Mat::zeros(14, 14), Mat::zeros(14, 7));
        let (mut rx, mut ru) = (Mat::zeros(14, 14), Mat::zeros(14, 7));
        e.jacobians(&dynamics, &x, &u, fx.as_mut(), fu.as_mut());
        e.jacobians_reference(&dynamics, &x, &u, rx.as_mut(), ru.as_mut());
        assert_close("f_x", &fx, &rx);
        assert_close("f_u", &fu, &ru);
        let (mut hxx, mut hux, mut huu) = (Mat::zeros(14, 14), Mat::zeros(7, 14), Mat::zeros(7, 7));
        let (mut gxx, mut gux, mut guu) = (Mat::zeros(14, 14), Mat::zeros(7, 14), Mat::zeros(7, 7));
        e.contracted_hessian(
            &dynamics,
            &x,
            &u,
            &lam,
            hxx.as_mut(),
            hux.as_mut(),
            huu.as_mut(),
        );
        e.contracted_hessian_reference(
            &dynamics,
            &x,
            &u,
            &lam,
            gxx.as_mut(),
            gux.as_mut(),
            guu.as_mut(),
        );
        assert_close("h_xx", &hxx, &gxx);
        assert_close("h_ux", &hux, &gux);
        assert_close("h_uu", &huu, &guu);
    }
}

#[test]
fn arm_semi_implicit_euler_matches_reference() {
    check_dynamics(Integrator::SemiImplicitEuler, false);
}

#[test]
fn arm_explicit_euler_matches_reference() {
    check_dynamics(Integrator::Euler, false);
}

#[test]
fn arm_with_damping_matches_reference() {
    check_dynamics(Integrator::SemiImplicitEuler, true);
}

/// RK4's chain rule through its four stages (each stage's acceleration Jacobian and
/// contracted Hessian by the RNEA route) against dual-number passes through the whole step.
#[test]
fn arm_rk4_matches_reference() {
    check_dynamics(Integrator::Rk4, false);
}

#[test]
fn stress_arm_matches_reference() {
    for integrator in [Integrator::SemiImplicitEuler, Integrator::Rk4] {
        check_dynamics_on(stress_arm(), integrator, false);
    }
    let (running, terminal) = reach_costs(&stress_arm());
    check_cost(&running, 7);
    check_cost(&terminal, 0);
}

fn check_cost(cost: &ReachCost, nu: usize) {
    check_cost_at(cost, nu, &points());
}

fn check_cost_at(cost: &ReachCost, nu: usize, pts: &[(Vec<f64>, Vec<f64>, Vec<f64>)]) {
    let mut e = CostDerivatives::new(cost);
    for (x, u, _) in pts {
        let u = &u[..nu];
        for h in [CostHessian::GaussNewton, CostHessian::Exact] {
            let mut a = CostExpansion::zeros(14, nu);
            let mut b = CostExpansion::zeros(14, nu);
            e.expand(cost, 3, x, u, h, &mut a);
            e.expand_reference(cost, 3, x, u, h, &mut b);
            assert!((a.l - b.l).abs() <= TOL * b.l.abs().max(1.0));
            let lx = |v: &[f64]| Mat::from_fn(v.len(), 1, |i, _| v[i]);
            assert_close("l_x", &lx(&a.lx), &lx(&b.lx));
            assert_close("l_u", &lx(&a.lu), &lx(&b.lu));
            assert_close("l_xx", &a.lxx, &b.lxx);
            assert_close("l_ux", &a.lux, &b.lux);
            assert_close("l_uu", &a.luu, &b.luu);
        }
    }
}

/// The test reach costs on the Panda's last frame: running (`dt = 0.01`, 7 controls) and
/// terminal, weights (3, 0.1, 0.01), x_ref = 0.1.
fn reach_costs(model: &Model) -> (ReachCost, ReachCost) {
    let frame = model.frames().last().unwrap().name.clone();
    let w = ReachWeights {
        goal: 3.0,
        state: 0.1,
        control: 0.01,
    };
    let x0 = vec![0.1; 14];
    let target = [0.4, 0.2, 0.5];
    let running = ReachCost::new(
        model,
        &frame,
        target,
        w,
        x0.clone(),
        Some(vec![0.0; 7]),
        0.01,
    )
    .unwrap();
    let terminal = ReachCost::new(model, &frame, target, w, x0, None, 1.0).unwrap();
    (running, terminal)
}

#[test]
fn reach_cost_matches_reference() {
    let (running, terminal) = reach_costs(&Model::panda());
    check_cost(&running, 7);
    check_cost(&terminal, 0);
}

/// The joint-limit terms (`ReachCost::with_position_limits`, `with_velocity_limits`): the
/// closed form against the AD reference at the test points, with joint 4 moved above its upper
/// limit (−0.0698) in every other point (joint 6 is below its lower limit, −0.0175, in some),
/// joint 3 below −2.175 rad/s in the same points and joint 2 above 2.175 rad/s in the others,
/// and the gradient of the closed form's value against central differences.
#[test]
fn reach_cost_with_joint_limits_matches_reference() {
    let model = Model::panda();
    let (lo, hi) = (model.lower_limits().to_vec(), model.upper_limits().to_vec());
    let vl = model.velocity_limits().to_vec();
    let mut pts = points();
    for (x, _, _) in pts.iter_mut().step_by(2) {
        x[3] += 1.5;
        x[9] -= 3.0;
    }
    for (x, _, _) in pts.iter_mut().skip(1).step_by(2) {
        x[8] += 3.0;
    }
    let (mut above, mut below, mut inside) = (0, 0, 0);
    for (x, _, _) in &pts {
        for i in 0..7 {
            match x[i] {
                q if q > hi[i] => above += 1,
                q if q < lo[i] => below += 1,
                _ => inside += 1,
            }
        }
    }
    let fast_up = pts.iter().filter(|(x, _, _)| x[8] > vl[1]).count();
    let fast_down = pts.iter().filter(|(x, _, _)| x[9] < -vl[2]).count();
    assert!(
        above > 0 && below > 0 && inside > 0 && fast_up > 0 && fast_down > 0,
        "{above} {below} {inside} {fast_up} {fast_down}"
    );
    let limited = |c: ReachCost| {
        c.with_position_limits(50.0)
            .unwrap()
            .with_velocity_limits(20.0)
            .unwrap()
    };
    let (running, terminal) = reach_costs(&model);
    let (running, terminal) = (limited(running), limited(terminal));
    assert_eq!(running.n_residuals(), 3 + 14 + 7 + 14);
    check_cost_at(&running, 7, &pts);
    check_cost_at(&terminal, 0, &pts);
    // Central differences of the closed form's value, step 1e-6, against its gradient.
    let mut e = CostDerivatives::new(&running);
    let mut value = |x: &[f64], u: &[f64]| {
        let mut c = CostExpansion::zeros(14, 7);
        e.expand(&running, 3, x, u, CostHessian::GaussNewton, &mut c);
        c
    };
    for (x, u, _) in &pts {
        let g = value(x, u);
        for j in 0..14 {
            let h = 1e-6;
            let (mut xp, mut xm) = (x.clone(), x.clone());
            xp[j] += h;
            xm[j] -= h;
            let fd = (value(&xp, u).l - value(&xm, u).l) / (2.0 * h);
            assert!(
                (fd - g.lx[j]).abs() <= 1e-6 * g.lx[j].abs().max(1.0),
                "l_x[{j}]: {} vs central difference {fd}",
                g.lx[j]
            );
        }
    }
    // Weight 0 turns a term off again, both off remove the rows; a negative or NaN weight is
    // an error.
    let half = running.clone().with_position_limits(0.0).unwrap();
    assert_eq!(half.n_residuals(), 3 + 14 + 7 + 14);
    assert!(!half.has_position_limits() && half.has_velocity_limits());
    let off = half.with_velocity_limits(0.0).unwrap();
    assert_eq!(off.n_residuals(), 3 + 14 + 7);
    assert!(!off.has_velocity_limits());
    let err = running
        .clone()
        .with_position_limits(-1.0)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("position_limits") && err.contains("-1"),
        "{err}"
    );
    let err = running
        .with_velocity_limits(f64::NAN)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("velocity_limits") && err.contains("NaN"),
        "{err}"
    );
}

/// The record also lets DDP's contracted Hessian skip ABA: `contracted_hessian_at_knot`
/// equals `contracted_hessian_given` bitwise (the reference from a fresh engine, the recorded
/// blocks from one last used at another point, so neither leans on the other's workspace
/// state), uses the record, and ignores one of the wrong length.
#[test]
fn recorded_acceleration_gives_identical_contracted_hessian() {
    use ddpkit_ad::Dynamics;
    for integrator in INTEGRATORS {
        let dynamics = damped_panda(integrator);
        let len = dynamics.record_len();
        let mut e = DynamicsDerivatives::new(&dynamics);
        for (s, (x, u, _)) in points().into_iter().enumerate() {
            let lambda = weights(s);
            // `f_x, f_u` and the reference blocks from fresh engines; the recorded blocks from
            // `e`, whose workspaces were last used at the previous point.
            let (record, fx, fu) = recorded_knot(&dynamics, &x, &u);
            let (fx, fu) = (fx.as_ref(), fu.as_ref());
            let (mut given, mut recorded) = (blocks(), blocks());
            let [a, b, c] = &mut given;
            DynamicsDerivatives::new(&dynamics).contracted_hessian_given(
                &dynamics,
                &x,
                &u,
                fx,
                fu,
                &lambda,
                a.as_mut(),
                b.as_mut(),
                c.as_mut(),
            );
            let [a, b, c] = &mut recorded;
            e.contracted_hessian_at_knot(
                &dynamics,
                &x,
                &u,
                fx,
                fu,
                &record,
                &[],
                &lambda,
                a.as_mut(),
                b.as_mut(),
                c.as_mut(),
            );
            // The step's acceleration is ABA's to the last bit, so the blocks are identical.
            assert!(
                given == recorded,
                "{integrator:?}: the recorded acceleration changed the Hessian"
            );
            if len > 0 {
                // The record is what the Hessian uses for `a` (H_qq depends on it).
                let other: Vec<f64> = record.iter().map(|a| a + 1.0).collect();
                let [a, b, c] = &mut recorded;
                e.contracted_hessian_at_knot(
                    &dynamics,
                    &x,
                    &u,
                    fx,
                    fu,
                    &other,
                    &[],
                    &lambda,
                    a.as_mut(),
                    b.as_mut(),
                    c.as_mut(),
                );
                assert!(
                    given[0] != recorded[0],
                    "{integrator:?}: the record was not used"
                );
            }
            let wrong = vec![1e3; len + 1];
            let [a, b, c] = &mut recorded;
            e.contracted_hessian_at_knot(
                &dynamics,
                &x,
                &u,
                fx,
                fu,
                &wrong,
                &[],
                &lambda,
                a.as_mut(),
                b.as_mut(),
                c.as_mut(),
            );
            assert!(
                given == recorded,
                "{integrator:?}: a wrong-length record was used"
            );
        }
    }
}

/// RK4's derivative cache (its four stage acceleration Jacobians, kept by `jacobians_at_knot`)
/// lets the contracted Hessian skip them: `contracted_hessian_at_knot` with the cache equals
/// it without one bitwise, `jacobians_at_knot` gives the same `f_x, f_u` with and without a
/// cache, the cache is what the Hessian uses, and one of the wrong length is
/// ignored. The Euler schemes keep no cache (they read `A` back from `f_x, f_u`).
#[test]
fn derivative_cache_gives_identical_contracted_hessian() {
    use ddpkit_ad::Dynamics;
    for integrator in INTEGRATORS {
        let dynamics = damped_panda(integrator);
        let len = dynamics.derivative_cache_len();
        let rk4 = matches!(integrator, Integrator::Rk4);
        assert_eq!(len, if rk4 { 4 * 7 * 21 } else { 0 }, "{integrator:?}");
        let mut e = DynamicsDerivatives::new(&dynamics);
        for (s, (x, u, _)) in points().into_iter().enumerate() {
            let lambda = weights(s);
            let (record, fx, fu) = recorded_knot(&dynamics, &x, &u);
            // The cache from `e`, last used at the previous point.
            let mut cache = vec![f64::NAN; len];
            let (mut gx, mut gu) = (Mat::zeros(14, 14), Mat::zeros(14, 7));
            let r = &record;
            e.jacobians_at_knot(&dynamics, &x, &u, r, &mut cache, gx.as_mut(), gu.as_mut());
            assert!(
                gx == fx && gu == fu,
                "{integrator:?}: cached Jacobians differ"
            );
            assert!(
                cache.iter().all(|c| c.is_finite()),
                "{integrator:?}: cache not written"
            );
            let (fx, fu) = (fx.as_ref(), fu.as_ref());
            let hessian = |e: &mut DynamicsDerivatives<_>, cache: &[f64]| {
                let mut out = blocks();
                let [a, b, c] = &mut out;
                let (a, b, c) = (a.as_mut(), b.as_mut(), c.as_mut());
                e.contracted_hessian_at_knot(&dynamics, &x, &u, fx, fu, r, cache, &lambda, a, b, c);
                out
            };
            let mut reference = blocks();
            let [a, b, c] = &mut reference;
            DynamicsDerivatives::new(&dynamics).contracted_hessian_at_knot(
                &dynamics,
                &x,
                &u,
                fx,
                fu,
                r,
                &[],
                &lambda,
                a.as_mut(),
                b.as_mut(),
                c.as_mut(),
            );
            assert!(
                hessian(&mut e, &cache) == reference,
                "{integrator:?}: the cache changed the Hessian"
            );
            if rk4 {
                // The cache is what the Hessian uses for the stage Jacobians.
                let other: Vec<f64> = cache.iter().map(|c| c * 1.001).collect();
                assert!(
                    hessian(&mut e, &other)[0] != reference[0],
                    "the cache was not used"
                );
            }
            let wrong = vec![1e3; len + 1];
            assert!(
                hessian(&mut e, &wrong) == reference,
                "{integrator:?}: a wrong-length cache was used"
            );
        }
    }
}

/// The three schemes the structured-derivative tests cover.
const INTEGRATORS: [Integrator; 3] = [
    Integrator::SemiImplicitEuler,
    Integrator::Euler,
    Integrator::Rk4,
];

/// Zero Hessian blocks `(λᵀf)_xx`, `(λᵀf)_ux`, `(λᵀf)_uu` of the Panda.
fn blocks() -> [Mat<f64>; 3] {
    [Mat::zeros(14, 14), Mat::zeros(7, 14), Mat::zeros(7, 7)]
}

/// The contraction weights `λ` used at test point `s`.
fn weights(s: usize) -> Vec<f64> {
    (0..14).map(|i| ((i + 3 * s) as f64 * 0.37).cos()).collect()
}

/// A knot as the solver makes it, by a fresh engine: the step's record at `(x, u)` and the
/// Jacobians from it (no derivative cache).
fn recorded_knot(
    dynamics: &Discretized<ArmDynamics>,
    x: &[f64],
    u: &[f64],
) -> (Vec<f64>, Mat<f64>, Mat<f64>) {
    use ddpkit_ad::Dynamics;
    let mut e = DynamicsDerivatives::new(dynamics);
    let mut next = vec![0.0; 14];
    let mut record = vec![f64::NAN; dynamics.record_len()];
    e.eval_recorded(dynamics, x, u, &mut next, &mut record);
    let (mut fx, mut fu) = (Mat::zeros(14, 14), Mat::zeros(14, 7));
    e.jacobians_at_knot(dynamics, x, u, &record, &mut [], fx.as_mut(), fu.as_mut());
    (record, fx, fu)
}

/// The Panda with joint damping, discretized with `integrator` at dt = 0.01.
fn damped_panda(integrator: Integrator) -> Discretized<ArmDynamics> {
    let mut model = Model::panda();
    model.set_apply_damping(true);
    Discretized::new(ArmDynamics::new(model), integrator, 0.01).unwrap()
}

/// The rollout's record (the step's acceleration; RK4's four stage accelerations) lets the
/// Jacobians skip ABA: the step is the same with and without the record, the record is
/// `a(q, v, τ)` (RK4: its four accelerations give the step's `v⁺ = v + dt/6·(a₁ + 2a₂ + 2a₃ +
/// a₄)`), and `jacobians_at_knot` equals `jacobians` exactly (the same ABA passes produced
/// both); a record of the wrong length is ignored.
#[test]
fn recorded_acceleration_gives_identical_jacobians() {
    use ddpkit_ad::Dynamics;
    for integrator in INTEGRATORS {
        let dynamics = damped_panda(integrator);
        let len = dynamics.record_len();
        assert_eq!(len, if integrator == Integrator::Rk4 { 28 } else { 7 });
        let mut e = DynamicsDerivatives::new(&dynamics);
        for (x, u, _) in points() {
            let (mut next, mut next_rec) = (vec![0.0; 14], vec![0.0; 14]);
            let mut record = vec![f64::NAN; len];
            e.eval(&dynamics, &x, &u, &mut next);
            e.eval_recorded(&dynamics, &x, &u, &mut next_rec, &mut record);
            assert_eq!(next, next_rec, "{integrator:?}: step with a record");
            // v⁺ = v + dt·a for both Euler schemes, v + dt·ā for RK4 with ā the weighted mean
            // of its stages' accelerations.
            for i in 0..7 {
                let a = (next[7 + i] - x[7 + i]) / 0.01;
                let recorded = match integrator {
                    Integrator::Rk4 => {
                        (record[i] + 2.0 * record[7 + i] + 2.0 * record[14 + i] + record[21 + i])
                            / 6.0
                    }
                    _ => record[i],
                };
                assert!(
                    (recorded - a).abs() <= 1e-9 * a.abs().max(1.0),
                    "{integrator:?}: a[{i}]"
                );
            }
            let (mut fx, mut fu) = (Mat::zeros(14, 14), Mat::zeros(14, 7));
            let (mut gx, mut gu) = (Mat::zeros(14, 14), Mat::zeros(14, 7));
            e.jacobians(&dynamics, &x, &u, fx.as_mut(), fu.as_mut());
            e.jacobians_at_knot(
                &dynamics,
                &x,
                &u,
                &record,
                &mut [],
                gx.as_mut(),
                gu.as_mut(),
            );
            assert!(
                fx == gx && fu == gu,
                "{integrator:?}: recorded Jacobians differ"
            );
            // The record is what the Jacobian uses for `a` (∂a/∂q depends on it).
            let other: Vec<f64> = record.iter().map(|a| a + 1.0).collect();
            e.jacobians_at_knot(&dynamics, &x, &u, &other, &mut [], gx.as_mut(), gu.as_mut());
            assert!(fx != gx, "{integrator:?}: the record was not used");
            let wrong = vec![1e3; len + 1];
            e.jacobians_at_knot(&dynamics, &x, &u, &wrong, &mut [], gx.as_mut(), gu.as_mut());
            assert!(
                fx == gx && fu == gu,
                "{integrator:?}: a wrong-length record was used"
            );
        }
    }
}

/// A limit penalty over a range that is not one is a typed error naming the joint: a
/// `<limit>` without `lower`/`upper` (urdf-rs reads `[0, 0]`) for positions, with
/// `velocity="0"` for speeds. The cost without the penalty is fine.
#[test]
fn limit_penalty_over_missing_urdf_limits_is_an_error() {
    let urdf = r#"<robot name="r"><link name="base"/>
        <link name="arm"><inertial><mass value="1"/>
        <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
        <joint name="elbow" type="revolute"><parent link="base"/><child link="arm"/>
        <axis xyz="0 0 1"/><limit effort="5" velocity="0"/></joint></robot>"#;
    let model = Model::from_urdf_str(urdf).unwrap();
    let w = ReachWeights {
        goal: 1.0,
        state: 0.1,
        control: 0.1,
    };
    let cost = ReachCost::new(&model, "arm", [0.1, 0.0, 0.0], w, vec![0.0; 2], None, 1.0).unwrap();
    for (err, which) in [
        (
            cost.clone().with_position_limits(1.0).unwrap_err(),
            "position",
        ),
        (
            cost.clone().with_velocity_limits(1.0).unwrap_err(),
            "velocity",
        ),
    ] {
        let msg = err.to_string();
        assert!(
            matches!(err, ddpkit_rbd::RbdError::InvalidLimits { .. }),
            "{msg}"
        );
        assert!(msg.contains("'elbow'") && msg.contains(which), "{msg}");
    }
    assert!(cost.with_position_limits(0.0).is_ok());
}
