//! Rigid-body kernels on the Panda (f64 and dual numbers) and the per-knot derivative engines
//! of the arm problem: f_x/f_u (structured RNEA route and the generic reference), the DDP
//! second-order term (V_x'·f_zz), and the cost expansions.
use criterion::{criterion_group, criterion_main, Criterion};
use ddpkit::ad::num_dual::{Dual64, HyperDual64};
use ddpkit::ad::{
    CostDerivatives, CostExpansion, CostHessian, DenseDualWs, Dynamics, DynamicsDerivatives,
};
use ddpkit::linalg::Mat;
use ddpkit::problems::ReachSpec;
use ddpkit::rbd::{aba, crba, crba_derivative, rnea, Model};
use std::hint::black_box;

const Q: [f64; 7] = [0.1, -0.7, 0.2, -2.2, 0.1, 1.6, 0.8];
const V: [f64; 7] = [0.3, -0.2, 0.1, 0.4, -0.3, 0.2, 0.1];
const A: [f64; 7] = [1.0, -0.5, 0.3, 0.2, -0.1, 0.4, 0.6];

fn kernels(c: &mut Criterion) {
    let m = Model::panda();
    let mut g = c.benchmark_group("panda");
    let mut d = m.create_data::<f64>();
    g.bench_function("rnea/f64", |b| {
        b.iter(|| black_box(rnea(&m, &mut d, &Q, &V, &A).unwrap()[0]))
    });
    g.bench_function("aba/f64", |b| {
        b.iter(|| black_box(aba(&m, &mut d, &Q, &V, &A).unwrap()[0]))
    });
    g.bench_function("crba/f64", |b| {
        b.iter(|| black_box(crba(&m, &mut d, &Q).unwrap()[(0, 0)]))
    });
    let mut dd = m.create_data::<Dual64>();
    let seed = |x: &[f64; 7], i: usize| -> [Dual64; 7] {
        std::array::from_fn(|j| Dual64::new(x[j], if i == j { 1.0 } else { 0.0 }))
    };
    let (qd, vd, ad) = (seed(&Q, 0), seed(&V, 7), seed(&A, 7));
    g.bench_function("rnea/Dual64 (one direction)", |b| {
        b.iter(|| black_box(rnea(&m, &mut dd, &qd, &vd, &ad).unwrap()[0]))
    });
    g.bench_function("aba/Dual64 (one direction)", |b| {
        b.iter(|| black_box(aba(&m, &mut dd, &qd, &vd, &ad).unwrap()[0]))
    });
    // δM along a direction: CRBA on Dual64 against its hand-written tangent in f64.
    let qv: [Dual64; 7] = std::array::from_fn(|j| Dual64::new(Q[j], V[j]));
    g.bench_function("crba/Dual64 (one direction)", |b| {
        b.iter(|| black_box(crba(&m, &mut dd, &qv).unwrap()[(0, 1)].eps))
    });
    g.bench_function("crba_derivative/f64 (the same direction)", |b| {
        b.iter(|| black_box(crba_derivative(&m, &mut d, &Q, &V).unwrap()[(0, 1)]))
    });
    let mut dh = m.create_data::<HyperDual64>();
    let h = |x: &[f64; 7]| -> [HyperDual64; 7] {
        std::array::from_fn(|j| HyperDual64::new(x[j], f64::from(j == 0), f64::from(j == 1), 0.0))
    };
    let (qh, vh, ah) = (h(&Q), h(&V), h(&A));
    g.bench_function("rnea/HyperDual64 (one pair)", |b| {
        b.iter(|| black_box(rnea(&m, &mut dh, &qh, &vh, &ah).unwrap()[0]))
    });
    let mut dw = m.create_data::<DenseDualWs>();
    let dense = |x: &[f64; 7], off: usize| -> [DenseDualWs; 7] {
        std::array::from_fn(|j| DenseDualWs::variable(x[j], off + j))
    };
    let (qw, vw, aw) = (
        dense(&Q, 0),
        V.map(DenseDualWs::constant),
        A.map(DenseDualWs::constant),
    );
    g.bench_function("rnea/DenseDual<8> (the q directions)", |b| {
        b.iter(|| black_box(rnea(&m, &mut dw, &qw, &vw, &aw).unwrap()[0].re))
    });
    g.finish();
}

fn knot_derivatives(c: &mut Criterion) {
    let built = ReachSpec::panda().build().unwrap();
    let p = &built.problem;
    let f = p.dynamics();
    let x: Vec<f64> = Q.iter().chain(V.iter()).copied().collect();
    let u = built.us_init[0].clone();
    let lambda: Vec<f64> = (0..14).map(|i| 0.1 * i as f64 - 0.5).collect();
    let mut ad = DynamicsDerivatives::new(f);
    let (mut fx, mut fu) = (Mat::zeros(14, 14), Mat::zeros(14, 7));
    let (mut hxx, mut hux, mut huu) = (Mat::zeros(14, 14), Mat::zeros(7, 14), Mat::zeros(7, 7));
    let mut g = c.benchmark_group("knot");
    g.bench_function("jacobians (f_x, f_u)", |b| {
        b.iter(|| ad.jacobians(f, &x, &u, fx.as_mut(), fu.as_mut()))
    });
    let mut record = vec![0.0; f.record_len()];
    let mut xnext = vec![0.0; 14];
    ad.eval_recorded(f, &x, &u, &mut xnext, &mut record);
    g.bench_function(
        "jacobians, acceleration recorded by the rollout (the solver's path)",
        |b| b.iter(|| ad.jacobians_at_knot(f, &x, &u, &record, &mut [], fx.as_mut(), fu.as_mut())),
    );
    g.bench_function("jacobians reference (21 Dual64 passes of the step)", |b| {
        b.iter(|| ad.jacobians_reference(f, &x, &u, fx.as_mut(), fu.as_mut()))
    });
    g.bench_function("contracted hessian (V_x'·f_zz)", |b| {
        b.iter(|| {
            ad.contracted_hessian(f, &x, &u, &lambda, hxx.as_mut(), hux.as_mut(), huu.as_mut())
        })
    });
    ad.jacobians(f, &x, &u, fx.as_mut(), fu.as_mut());
    g.bench_function("contracted hessian, f_x/f_u given", |b| {
        b.iter(|| {
            ad.contracted_hessian_given(
                f,
                &x,
                &u,
                fx.as_ref(),
                fu.as_ref(),
                &lambda,
                hxx.as_mut(),
                hux.as_mut(),
                huu.as_mut(),
            )
        })
    });
    g.bench_function(
        "contracted hessian, f_x/f_u given, acceleration recorded (the solver's path)",
        |b| {
            b.iter(|| {
                ad.contracted_hessian_at_knot(
                    f,
                    &x,
                    &u,
                    fx.as_ref(),
                    fu.as_ref(),
                    &record,
                    &[],
                    &lambda,
                    hxx.as_mut(),
                    hux.as_mut(),
                    huu.as_mut(),
                )
            })
        },
    );
    let mut cd = CostDerivatives::new(p.running());
    let mut e = CostExpansion::zeros(14, 7);
    g.bench_function("cost expansion, Gauss-Newton", |b| {
        b.iter(|| cd.expand(p.running(), 0, &x, &u, CostHessian::GaussNewton, &mut e))
    });
    g.bench_function("cost expansion, exact", |b| {
        b.iter(|| cd.expand(p.running(), 0, &x, &u, CostHessian::Exact, &mut e))
    });
    g.finish();
}

criterion_group!(benches, kernels, knot_derivatives);
criterion_main!(benches);
