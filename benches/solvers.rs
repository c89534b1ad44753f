//! iLQR vs DDP: one iteration from the initial guess (rollout, derivatives at every knot,
//! backward pass, line search — Crocoddyl's benchmark convention) and a full solve, on the
//! pendulum problems and panda-reach.
use criterion::{criterion_group, criterion_main, Criterion};
use ddpkit::ad::{Cost, Dynamics, DynamicsDerivatives};
use ddpkit::ddp::{self, DdpOptions, Strategy};
use ddpkit::ilqr;
use ddpkit::ocp::{Problem, Settings};
use ddpkit::problems::{PendulumSpec, ReachSpec};
use std::hint::black_box;

fn bench_problem<D: Dynamics, C: Cost, CT: Cost>(
    c: &mut Criterion,
    name: &str,
    problem: &Problem<D, C, CT>,
    us: &[Vec<f64>],
    full_solve: bool,
) where
    DynamicsDerivatives<D>: Send,
{
    let mut g = c.benchmark_group(name);
    g.sample_size(20);
    let one = Settings::default()
        .with_max_iterations(1)
        .with_final_gradient(false);
    let exact = DdpOptions {
        strategy: Strategy::Exact,
        ..Default::default()
    };
    let mut il = ilqr::ilqr(problem, one.clone()).unwrap();
    g.bench_function("iteration/ilqr", |b| {
        b.iter(|| black_box(il.solve(us).unwrap()))
    });
    let mut de = ddp::ddp(problem, one.clone(), exact).unwrap();
    g.bench_function("iteration/ddp-exact", |b| {
        b.iter(|| black_box(de.solve(us).unwrap()))
    });
    if full_solve {
        let mut il = ilqr::ilqr(problem, Settings::default()).unwrap();
        g.bench_function("solve/ilqr", |b| {
            b.iter(|| black_box(il.solve(us).unwrap()))
        });
        let mut dd = ddp::ddp(problem, Settings::default(), DdpOptions::default()).unwrap();
        g.bench_function("solve/ddp", |b| b.iter(|| black_box(dd.solve(us).unwrap())));
    }
    g.finish();
}

fn pendulum(c: &mut Criterion) {
    for (name, spec) in [
        ("pendulum", PendulumSpec::lesson()),
        ("swingup", PendulumSpec::swingup()),
    ] {
        let b = spec.built().unwrap();
        bench_problem(c, name, &b.problem, &b.us_init, true);
    }
}

fn panda(c: &mut Criterion) {
    let b = ReachSpec::panda().build().unwrap();
    bench_problem(c, "panda-reach", &b.problem, &b.us_init, false);
}

criterion_group!(benches, pendulum, panda);
criterion_main!(benches);
