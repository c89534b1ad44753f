//! iLQR vs DDP: one iteration from the initial guess (rollout, derivatives at every knot,
//! backward pass, line search — Crocoddyl's benchmark convention), its derivative phase and its
//! backward pass, and a full solve, on the pendulum problems and panda-reach.
//!
//! Everything is timed as `ddpkit bench` times it: by the solver's own timers, handed to
//! criterion through `iter_custom` (each sample runs whole solves and counts only the timed
//! part). `iteration/…` and `solve/…` count `SolveResult::solve_time`, which ends before the
//! result's copies of the trajectories and gains (`Solver::solve_into` into a result kept
//! across calls, so there is no allocation either); `derivatives/…` and `backward/…` count the
//! one-iteration solve's phase timers (`IterationRecord::derivatives_ms`, `backward_ms`, λ
//! search included).
use criterion::{criterion_group, criterion_main, BenchmarkGroup, Criterion};
use ddpkit::ad::{Cost, Dynamics, DynamicsDerivatives};
use ddpkit::ddp::{self, DdpOptions, Strategy};
use ddpkit::ilqr;
use ddpkit::ocp::{Curvature, IterationRecord, Problem, Settings, SolveResult, Solver};
use ddpkit::problems::{PendulumSpec, ReachSpec};
use std::hint::black_box;
use std::time::Duration;

/// One iteration, its derivative phase and its backward pass, for one solver.
fn bench_iteration<D: Dynamics, C: Cost, CT: Cost, S: Curvature<D>>(
    g: &mut BenchmarkGroup<'_, criterion::measurement::WallTime>,
    solver_name: &str,
    mut solver: Solver<'_, D, C, CT, S>,
    us: &[Vec<f64>],
) {
    let mut out = SolveResult::empty();
    bench_solve_time(
        g,
        &format!("iteration/{solver_name}"),
        &mut solver,
        us,
        &mut out,
    );
    let mut quiet = |_: &IterationRecord| {};
    type Part = fn(&IterationRecord) -> f64;
    let parts: [(&str, Part); 2] = [
        ("derivatives", |r| r.derivatives_ms),
        ("backward", |r| r.backward_ms),
    ];
    for (part, ms) in parts {
        g.bench_function(format!("{part}/{solver_name}"), |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                for _ in 0..iters {
                    solver.solve_into(us, &mut quiet, &mut out).unwrap();
                    let record = out.log.first().expect("one iteration recorded");
                    total += Duration::from_secs_f64(ms(record) * 1e-3);
                }
                total
            })
        });
    }
}

/// `name`: the solver's `solve_time` of solves into `out` (kept across calls).
fn bench_solve_time<D: Dynamics, C: Cost, CT: Cost, S: Curvature<D>>(
    g: &mut BenchmarkGroup<'_, criterion::measurement::WallTime>,
    name: &str,
    solver: &mut Solver<'_, D, C, CT, S>,
    us: &[Vec<f64>],
    out: &mut SolveResult,
) {
    let mut quiet = |_: &IterationRecord| {};
    g.bench_function(name, |b| {
        b.iter_custom(|iters| {
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                solver.solve_into(us, &mut quiet, out).unwrap();
                total += black_box(out.solve_time);
            }
            total
        })
    });
}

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
    bench_iteration(
        &mut g,
        "ilqr",
        ilqr::ilqr(problem, one.clone()).unwrap(),
        us,
    );
    bench_iteration(
        &mut g,
        "ddp-exact",
        ddp::ddp(problem, one.clone(), exact).unwrap(),
        us,
    );
    if full_solve {
        let mut out = SolveResult::empty();
        let mut il = ilqr::ilqr(problem, Settings::default()).unwrap();
        bench_solve_time(&mut g, "solve/ilqr", &mut il, us, &mut out);
        let mut dd = ddp::ddp(problem, Settings::default(), DdpOptions::default()).unwrap();
        bench_solve_time(&mut g, "solve/ddp", &mut dd, us, &mut out);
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
