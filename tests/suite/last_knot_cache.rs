//! DDP keeps the last knot's second-order term between the backward passes of one λ search
//! (there `V_x' = φ_x(x_N)` does not depend on λ). The kept blocks must be exactly the freshly
//! computed ones, and must not survive a new nominal (`prepare`), a new solve (`reset`) or a
//! different `V_x'`.

use ddpkit::ad::{Dynamics, DynamicsDerivatives};
use ddpkit::ddp::{DdpOptions, SecondOrder, SecondOrderPath, Strategy};
use ddpkit::linalg::{Mat, MatMut};
use ddpkit::ocp::Curvature;
use ddpkit::problems::ReachSpec;

struct Knot {
    x: Vec<f64>,
    u: Vec<f64>,
    fx: Mat<f64>,
    fu: Mat<f64>,
    record: Vec<f64>,
    cache: Vec<f64>,
}

fn knot<D: Dynamics>(f: &D, ad: &mut DynamicsDerivatives<D>, x: Vec<f64>, u: Vec<f64>) -> Knot {
    let (nx, nu) = (f.nx(), f.nu());
    let mut record = vec![0.0; f.record_len()];
    let mut xnext = vec![0.0; nx];
    ad.eval_recorded(f, &x, &u, &mut xnext, &mut record);
    let (mut fx, mut fu) = (Mat::zeros(nx, nx), Mat::zeros(nx, nu));
    let mut cache = vec![0.0; f.derivative_cache_len()];
    ad.jacobians_at_knot(f, &x, &u, &record, &mut cache, fx.as_mut(), fu.as_mut());
    Knot {
        x,
        u,
        fx,
        fu,
        record,
        cache,
    }
}

/// Three zero blocks `(nx × nx, nu × nx, nu × nu)` filled by `fill`, flattened column-major.
fn blocks(
    nx: usize,
    nu: usize,
    fill: impl FnOnce(MatMut<'_, f64>, MatMut<'_, f64>, MatMut<'_, f64>),
) -> [Vec<f64>; 3] {
    let (mut a, mut b, mut c) = (Mat::zeros(nx, nx), Mat::zeros(nu, nx), Mat::zeros(nu, nu));
    fill(a.as_mut(), b.as_mut(), c.as_mut());
    [flat(&a), flat(&b), flat(&c)]
}

/// The blocks `(Q_xx, Q_ux, Q_uu)` that `add_dynamics_terms` adds to zero matrices at knot `k`.
fn through_curvature<D: Dynamics>(
    c: &mut SecondOrder<D>,
    f: &D,
    k: usize,
    kn: &Knot,
    vx: &[f64],
) -> [Vec<f64>; 3] {
    blocks(f.nx(), f.nu(), |qxx, qux, quu| {
        let (fx, fu) = (kn.fx.as_ref(), kn.fu.as_ref());
        let (rec, cache) = (&kn.record[..], &kn.cache[..]);
        c.add_dynamics_terms(k, f, &kn.x, &kn.u, fx, fu, rec, cache, vx, qxx, qux, quu)
    })
}

/// The same blocks computed directly by the AD engine.
fn fresh<D: Dynamics>(
    ad: &mut DynamicsDerivatives<D>,
    f: &D,
    kn: &Knot,
    vx: &[f64],
) -> [Vec<f64>; 3] {
    let h = blocks(f.nx(), f.nu(), |hxx, hux, huu| {
        let (fx, fu) = (kn.fx.as_ref(), kn.fu.as_ref());
        ad.contracted_hessian_at_knot(f, &kn.x, &kn.u, fx, fu, &kn.record, &[], vx, hxx, hux, huu)
    });
    // As added to zero matrices (`0 + (−0) = +0`).
    h.map(|b| b.into_iter().map(|x| 0.0 + x).collect())
}

fn flat(m: &Mat<f64>) -> Vec<f64> {
    let mut v = Vec::with_capacity(m.nrows() * m.ncols());
    for j in 0..m.ncols() {
        for i in 0..m.nrows() {
            v.push(m[(i, j)]);
        }
    }
    v
}

/// A Panda state `(q, v)` away from the initial guess's.
fn panda_state() -> Vec<f64> {
    let q = [0.1, -0.7, 0.2, -2.2, 0.1, 1.6, 0.8];
    let v = [0.3, -0.2, 0.1, 0.4, -0.3, 0.2, 0.1];
    q.iter().chain(&v).copied().collect()
}

fn bits(b: &[Vec<f64>; 3]) -> Vec<u64> {
    b.iter().flatten().map(|x| x.to_bits()).collect()
}

#[test]
fn last_knot_term_is_reused_only_while_valid() {
    let built = ReachSpec::panda().build().unwrap();
    let p = &built.problem;
    let f = p.dynamics();
    let n = p.horizon();
    let last = n - 1;
    let mut ad = DynamicsDerivatives::new(f);
    let options = DdpOptions {
        strategy: Strategy::Exact,
        path: SecondOrderPath::Contracted,
    };
    let mut c = SecondOrder::new(f, n, options);
    let x1 = panda_state();
    let mut x2 = x1.clone();
    x2[1] += 0.05;
    x2[10] -= 0.2;
    let u = built.us_init[last].clone();
    let k1 = knot(f, &mut ad, x1, u.clone());
    let k2 = knot(f, &mut ad, x2, u);
    let vx: Vec<f64> = (0..14).map(|i| 0.3 * i as f64 - 1.7).collect();
    let mut vx2 = vx.clone();
    vx2[12] *= 1.5;
    let xs = vec![vec![0.0; 14]; n + 1];
    let us = vec![vec![0.0; 7]; n];

    c.prepare(f, &xs, &us);
    let want1 = bits(&fresh(&mut ad, f, &k1, &vx));
    // First pass computes, the second reuses: both bitwise the fresh blocks.
    assert_eq!(bits(&through_curvature(&mut c, f, last, &k1, &vx)), want1);
    assert_eq!(bits(&through_curvature(&mut c, f, last, &k1, &vx)), want1);
    // Another V_x' at the same nominal is computed again.
    let want_vx2 = bits(&fresh(&mut ad, f, &k1, &vx2));
    assert_ne!(want_vx2, want1);
    assert_eq!(
        bits(&through_curvature(&mut c, f, last, &k1, &vx2)),
        want_vx2
    );
    // A new nominal (prepare), with the same V_x': computed at the new state, not reused.
    assert_eq!(bits(&through_curvature(&mut c, f, last, &k1, &vx)), want1);
    c.prepare(f, &xs, &us);
    let want2 = bits(&fresh(&mut ad, f, &k2, &vx));
    assert_ne!(want2, want1);
    assert_eq!(bits(&through_curvature(&mut c, f, last, &k2, &vx)), want2);
    // A new solve (reset) invalidates too.
    c.reset();
    assert_eq!(bits(&through_curvature(&mut c, f, last, &k1, &vx)), want1);
    // Earlier knots never read the kept blocks.
    assert_eq!(
        bits(&through_curvature(&mut c, f, last - 1, &k2, &vx)),
        want2
    );
}

/// The whole solve: exact DDP on panda-reach (eight backward passes in its first iteration, so
/// the kept term is used seven times there) against the same solver with the cache unusable
/// (a horizon no knot matches): the same iterates, bitwise, and the same iteration log.
#[test]
fn exact_solve_is_bitwise_the_uncached_one() {
    use ddpkit::ocp::{Settings, Solver};
    let built = ReachSpec::panda().build().unwrap();
    let p = &built.problem;
    let f = p.dynamics();
    let n = p.horizon();
    let options = DdpOptions {
        strategy: Strategy::Exact,
        path: SecondOrderPath::Contracted,
    };
    let settings = Settings::default().with_max_iterations(6);
    let mut cached = Solver::new(p, settings.clone(), SecondOrder::new(f, n, options)).unwrap();
    let mut plain = Solver::new(p, settings, SecondOrder::new(f, n + 1, options)).unwrap();
    let a = cached.solve(&built.us_init).unwrap();
    let b = plain.solve(&built.us_init).unwrap();
    // The λ search of the first iteration, as the doc says (1e-6 up to 268 in this build).
    assert_eq!(
        a.log[0].backward_passes, 8,
        "the λ search that exercises the cache"
    );
    assert_eq!(a.iterations, b.iterations);
    assert_eq!(a.cost.to_bits(), b.cost.to_bits());
    let flat = |r: &ddpkit::ocp::SolveResult| -> Vec<u64> {
        r.xs.iter()
            .chain(&r.us)
            .flatten()
            .map(|x| x.to_bits())
            .collect()
    };
    assert_eq!(flat(&a), flat(&b));
    for (ra, rb) in a.log.iter().zip(&b.log) {
        assert_eq!(ra.backward_passes, rb.backward_passes);
        assert_eq!(ra.lambda.to_bits(), rb.lambda.to_bits());
        assert_eq!(ra.cost.to_bits(), rb.cost.to_bits());
    }
    // A second solve with the same solver (reset) again matches.
    let a2 = cached.solve(&built.us_init).unwrap();
    assert_eq!(flat(&a2), flat(&b));
}

/// A curvature used without a solver follows the dynamics it is handed: made with another arm
/// of the same size (the Panda with its second link 1 kg heavier, so that its workspaces cache
/// other constants) and then given the problem's, its blocks are bitwise the fresh ones of the
/// dynamics it was given. On the contracted path they would be even with the other arm's
/// workspace (its kernels read the model's own constants); the tensor path's hyper-dual ABA
/// reads the inertias its workspace caches, so there only a new workspace gives them (without
/// the rebuild in `SecondOrder`'s workspace lookup this test fails).
#[test]
fn curvature_follows_the_dynamics_it_is_handed() {
    use ddpkit::ad::{Discretized, Integrator};
    let built = ReachSpec::panda().build().unwrap();
    let p = &built.problem;
    let f = p.dynamics();
    let n = p.horizon();
    let heavier = ddpkit::rbd::PANDA_URDF.replacen(
        r#"<mass value="4.970684" />"#,
        r#"<mass value="5.970684" />"#,
        1,
    );
    assert_ne!(heavier, ddpkit::rbd::PANDA_URDF);
    let twin = Discretized::new(
        ddpkit::rbd::ocp::ArmDynamics::new(ddpkit::rbd::Model::from_urdf_str(&heavier).unwrap()),
        Integrator::SemiImplicitEuler,
        p.dynamics().dt(),
    )
    .unwrap();
    let options = DdpOptions {
        strategy: Strategy::Exact,
        path: SecondOrderPath::Contracted,
    };
    let x = panda_state();
    let u = built.us_init[3].clone();
    let vx: Vec<f64> = (0..14).map(|i| 0.3 * i as f64 - 1.7).collect();
    let mut ad_twin = DynamicsDerivatives::new(&twin);
    let mut ad = DynamicsDerivatives::new(f);
    let kn_twin = knot(&twin, &mut ad_twin, x.clone(), u.clone());
    let kn = knot(f, &mut ad, x, u);
    let want_twin = fresh(&mut ad_twin, &twin, &kn_twin, &vx);
    let want = fresh(&mut ad, f, &kn, &vx);
    assert!(want.iter().flatten().all(|v| v.is_finite()));
    assert_ne!(bits(&want), bits(&want_twin));
    let mut c = SecondOrder::new(&twin, n, options);
    assert_eq!(
        bits(&through_curvature(&mut c, &twin, 3, &kn_twin, &vx)),
        bits(&want_twin)
    );
    assert_eq!(
        bits(&through_curvature(&mut c, f, 3, &kn, &vx)),
        bits(&want)
    );
    // The tensor path (its tensors formed by `prepare` on hyper-dual ABA passes, which read
    // the inertias the workspace caches): against a curvature made for the problem's arm.
    let tensor = DdpOptions {
        path: SecondOrderPath::Tensor,
        ..options
    };
    let xs = vec![kn.x.clone(); 2];
    let us = vec![kn.u.clone()];
    let mut own = SecondOrder::new(f, 1, tensor);
    own.prepare(f, &xs, &us);
    let want = through_curvature(&mut own, f, 0, &kn, &vx);
    assert!(want.iter().flatten().all(|v| v.is_finite()));
    let mut c = SecondOrder::new(&twin, 1, tensor);
    c.prepare(&twin, &xs, &us);
    assert_ne!(
        bits(&through_curvature(&mut c, &twin, 0, &kn, &vx)),
        bits(&want)
    );
    c.prepare(f, &xs, &us);
    assert_eq!(
        bits(&through_curvature(&mut c, f, 0, &kn, &vx)),
        bits(&want)
    );
}
