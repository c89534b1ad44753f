//! Per-knot timing of the derivative kernels on the Panda (semi-implicit Euler, dt = 0.01):
//! structured fast paths vs the generic dual-number references.
//!
//! `cargo run --release -p ddpkit-rbd --example derivative_timing`
use std::hint::black_box;
use std::time::Instant;

use ddpkit_ad::{
    CostDerivatives, CostExpansion, CostHessian, Discretized, DynamicsDerivatives, Integrator,
};
use ddpkit_linalg::Mat;
use ddpkit_rbd::ocp::{ArmDynamics, ReachCost, ReachWeights};
use ddpkit_rbd::Model;

fn time(name: &str, iters: usize, mut f: impl FnMut()) {
    for _ in 0..iters.div_ceil(10) {
        f();
    }
    let t0 = Instant::now();
    for _ in 0..iters {
        f();
    }
    let us = t0.elapsed().as_secs_f64() * 1e6 / iters as f64;
    println!("{name:<44} {us:>10.1} µs/knot");
}

fn main() {
    let model = Model::panda();
    let dynamics = Discretized::new(
        ArmDynamics::new(model.clone()),
        Integrator::SemiImplicitEuler,
        0.01,
    )
    .unwrap();
    let x: Vec<f64> = [
        0.3, -0.5, 0.2, -2.0, 0.4, 1.7, -0.6, 0.5, -0.2, 0.3, 0.1, -0.4, 0.6, 0.2,
    ]
    .to_vec();
    let u = vec![3.0, -2.0, 1.0, 4.0, 0.5, -0.3, 0.2];
    let lam: Vec<f64> = (0..14).map(|i| (i as f64 * 0.7).sin()).collect();
    let mut e = DynamicsDerivatives::new(&dynamics);
    let (mut fx, mut fu) = (Mat::zeros(14, 14), Mat::zeros(14, 7));
    let (mut hxx, mut hux, mut huu) = (Mat::zeros(14, 14), Mat::zeros(7, 14), Mat::zeros(7, 7));
    time("jacobians (RNEA route)", 20_000, || {
        e.jacobians(&dynamics, black_box(&x), &u, fx.as_mut(), fu.as_mut())
    });
    time("jacobians_reference (21 Dual64 steps)", 5_000, || {
        e.jacobians_reference(&dynamics, black_box(&x), &u, fx.as_mut(), fu.as_mut())
    });
    time("contracted_hessian (RNEA route)", 2_000, || {
        e.contracted_hessian(
            &dynamics,
            black_box(&x),
            &u,
            &lam,
            hxx.as_mut(),
            hux.as_mut(),
            huu.as_mut(),
        )
    });
    time("contracted_hessian_reference (231 HyperDual)", 200, || {
        e.contracted_hessian_reference(
            &dynamics,
            black_box(&x),
            &u,
            &lam,
            hxx.as_mut(),
            hux.as_mut(),
            huu.as_mut(),
        )
    });
    let frame = model.frames().last().unwrap().name.clone();
    let w = ReachWeights {
        goal: 1.0,
        state: 0.1,
        control: 0.1,
    };
    let cost = ReachCost::new(
        &model,
        &frame,
        [0.4, 0.2, 0.5],
        w,
        x.clone(),
        Some(vec![0.0; 7]),
        0.01,
    )
    .unwrap();
    let mut c = CostDerivatives::new(&cost);
    let mut out = CostExpansion::zeros(14, 7);
    for h in [CostHessian::GaussNewton, CostHessian::Exact] {
        time(&format!("expand {h:?}"), 20_000, || {
            c.expand(&cost, 1, black_box(&x), &u, h, &mut out)
        });
        time(&format!("expand_reference {h:?}"), 1_000, || {
            c.expand_reference(&cost, 1, black_box(&x), &u, h, &mut out)
        });
    }
}
