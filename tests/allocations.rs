//! No heap allocation inside solver iterations: a counting global allocator, read by an
//! observer after every iteration, sees the same count from the second iteration on. The same
//! allocator's live-byte count checks the solver's workspace estimate
//! (`ddpkit_ocp::workspace_bytes`, against `Settings::max_workspace_bytes`).
//!
//! The counter is process-wide, so this test binary has no libtest harness (`harness = false`
//! in Cargo.toml): `main` runs the checks one after another on its own thread. Under libtest
//! the main thread prints each finished test's result while the next test runs, and those
//! allocations were counted inside the next test's iterations (seen once in CI: 4 allocations
//! between two MPC steps). Before each check, `main` also waits for the threads of an earlier
//! check's rayon pool to exit.

use ddpkit::ad::Dynamics;
use ddpkit::ddp::{self, DdpOptions, SecondOrderPath, Strategy};
use ddpkit::ilqr;
use ddpkit::ocp::{Curvature, IterationRecord, Observer, Settings};
use ddpkit::problems::{ArmDiscrete, BuiltProblem, ReachSpec};
use ddpkit::rbd::ocp::ReachCost;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicIsize, AtomicUsize, Ordering};

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
/// Bytes requested and not yet freed (the layouts' sizes, without the allocator's headers).
static LIVE_BYTES: AtomicIsize = AtomicIsize::new(0);
/// The largest `LIVE_BYTES` since a check last reset it.
static PEAK_BYTES: AtomicIsize = AtomicIsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        let size = layout.size() as isize;
        let live = LIVE_BYTES.fetch_add(size, Ordering::Relaxed) + size;
        PEAK_BYTES.fetch_max(live, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        LIVE_BYTES.fetch_sub(layout.size() as isize, Ordering::Relaxed);
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        let change = new_size as isize - layout.size() as isize;
        let live = LIVE_BYTES.fetch_add(change, Ordering::Relaxed) + change;
        PEAK_BYTES.fetch_max(live, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

type Built = BuiltProblem<ArmDiscrete, ReachCost, ReachCost>;

/// Allocation counts at the end of each iteration (the observer itself does not allocate:
/// the vector is reserved up front).
fn counts(run: impl FnOnce(&mut dyn Observer)) -> Vec<usize> {
    let mut seen = Vec::with_capacity(1000);
    let mut observer = |_: &IterationRecord| {
        if seen.len() < seen.capacity() {
            seen.push(ALLOCATIONS.load(Ordering::Relaxed));
        }
    };
    run(&mut observer);
    seen
}

/// The counts of an iLQR solve (`None`) or a DDP solve with `options`, from the guess.
fn solve_counts(b: &Built, s: &Settings, options: Option<DdpOptions>) -> Vec<usize> {
    match options {
        None => {
            let mut il = ilqr::ilqr(&b.problem, s.clone()).unwrap();
            counts(|obs| {
                il.solve_observed(&b.us_init, obs).unwrap();
            })
        }
        Some(o) => {
            let mut dd = ddp::ddp(&b.problem, s.clone(), o).unwrap();
            counts(|obs| {
                dd.solve_observed(&b.us_init, obs).unwrap();
            })
        }
    }
}

const EXACT: DdpOptions = DdpOptions {
    strategy: Strategy::Exact,
    path: SecondOrderPath::Contracted,
};

fn assert_flat(name: &str, c: &[usize]) {
    assert!(c.len() >= 3, "{name}: only {} iterations", c.len());
    for w in c[1..].windows(2) {
        assert_eq!(w[0], w[1], "{name}: allocations inside an iteration: {c:?}");
    }
}

fn no_allocation_in_iterations_after_the_first() {
    // The counter is live: an allocation is seen.
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    let v = std::hint::black_box(vec![1u8; 64]);
    assert!(ALLOCATIONS.load(Ordering::Relaxed) > before);
    drop(v);
    let b = ReachSpec::panda().build().unwrap();
    let s = Settings::default().with_max_iterations(8);
    assert_flat("ilqr", &solve_counts(&b, &s, None));
    assert_flat("ddp-exact", &solve_counts(&b, &s, Some(EXACT)));
    assert_flat("ddp", &solve_counts(&b, &s, Some(DdpOptions::default())));
    // RK4's structured derivatives (the chain rule and the stage Hessians) use the engine's
    // buffers too.
    let b = panda_rk4().build().unwrap();
    assert_flat("ilqr, rk4", &solve_counts(&b, &s, None));
    assert_flat("ddp-exact, rk4", &solve_counts(&b, &s, Some(EXACT)));
    // Torque limits: the box-QP backward pass (its warm starts, re-solves and free-set
    // gains) and the forward pass's clamping work in preallocated buffers too.
    let mut limited = ReachSpec::panda();
    limited.torque_limits = Some(vec![25.0, 25.0, 25.0, 25.0, 6.0, 6.0, 6.0]);
    let b = limited.build().unwrap();
    assert_flat("ilqr, torque-limited", &solve_counts(&b, &s, None));
    assert_flat(
        "ddp-exact, torque-limited",
        &solve_counts(&b, &s, Some(EXACT)),
    );
}

/// The built-in Panda reach problem with the RK4 integrator.
fn panda_rk4() -> ReachSpec {
    let mut spec = ReachSpec::panda();
    spec.integrator = ddpkit::ad::Integrator::Rk4;
    spec
}

/// The same with two threads, over more iterations than rayon's injector queue holds per block
/// (63 jobs): the solve runs inside the solver's pool, so the derivative phase forks with a
/// worker-local `join` and queues nothing on the injector. (When each iteration handed its
/// derivative phase to the pool from outside, a 1520-byte injector block was allocated every
/// 63 iterations.)
fn no_allocation_in_iterations_with_two_threads() {
    let mut spec = ReachSpec::panda();
    // Stiff limit penalties: exact DDP then runs to the iteration cap (docs/problems.md).
    spec.w_position_limits = 1e4;
    spec.w_velocity_limits = 1e3;
    let b = spec.build().unwrap();
    let s = Settings::default().with_max_iterations(150).with_threads(2);
    let c = solve_counts(&b, &s, Some(EXACT));
    assert!(c.len() >= 130, "only {} iterations", c.len());
    assert_flat("ddp-exact, 2 threads", &c);
    assert_flat("ilqr, 2 threads", &solve_counts(&b, &s, None));
}

/// A receding-horizon loop allocates only in its first step: `Mpc::step` solves into the
/// driver's own result (`Solver::solve_into`) and refills the returned step in place, so the
/// steps after the first allocate nothing, for iLQR and for DDP, with a moving measured state.
/// (The controls check of every solve formatted its field names eagerly: 2 allocations per
/// knot per step, until this test.)
fn no_allocation_in_mpc_steps_after_the_first() {
    use ddpkit::ocp::Mpc;
    let mut spec = ReachSpec::panda();
    spec.horizon = 20;
    let b = spec.build().unwrap();
    let s = Settings::default()
        .with_max_iterations(3)
        .with_final_gradient(false);
    let x0 = b.problem.x0().to_vec();
    let mut il = Mpc::new(
        ilqr::ilqr(&b.problem, s.clone()).unwrap(),
        b.us_init.clone(),
    );
    run_steps("ilqr", &mut il, &x0, 12);
    let mut dd = Mpc::new(
        ddp::ddp(&b.problem, s.clone(), DdpOptions::default()).unwrap(),
        b.us_init.clone(),
    );
    run_steps("ddp", &mut dd, &x0, 12);
    // Two threads, more steps than rayon's injector holds per block (63 hand-overs): the loop
    // runs inside the pool (`Mpc::in_pool`), so no step hands its solve over.
    let mut two = Mpc::new(
        ilqr::ilqr(&b.problem, s.clone().with_threads(2)).unwrap(),
        b.us_init.clone(),
    );
    two.in_pool(|mpc| run_steps("ilqr, 2 threads", mpc, &x0, 80));
}

/// `steps` MPC steps from `x0` with a moving measured state; the allocation count must stay
/// the same from the end of the first step on.
fn run_steps<S: ddpkit::ocp::Curvature<ArmDiscrete>>(
    name: &str,
    mpc: &mut ddpkit::ocp::Mpc<'_, ArmDiscrete, ReachCost, ReachCost, S>,
    x0: &[f64],
    steps: usize,
) {
    let mut x = x0.to_vec();
    let mut xp = x0.to_vec();
    let mut u = vec![0.0; 7];
    let mut seen = Vec::with_capacity(100);
    for _ in 0..steps {
        let step = mpc.step(&x).unwrap();
        // The policy at a nearby state; then the measured state moves.
        xp.copy_from_slice(&x);
        xp[0] += 1e-3;
        step.policy(&xp, &mut u).unwrap();
        assert!(u.iter().all(|v| v.is_finite()), "{name}: {u:?}");
        assert!(step.iterations >= 1, "{name}");
        for (i, xi) in x.iter_mut().enumerate().take(7) {
            *xi += 1e-3 * (i as f64 + 1.0);
        }
        seen.push(ALLOCATIONS.load(Ordering::Relaxed));
    }
    // Step 1 allocates the driver's result and step; the later ones nothing.
    for w in seen.windows(2) {
        assert_eq!(w[0], w[1], "{name}: allocations inside a step: {seen:?}");
    }
}

/// A later window that logs more iteration records than the first does not allocate either:
/// the driver's result keeps the solver's log capacity from the start. Here the first window
/// starts at its optimum (the guess is the solved window, so it converges before a first
/// iteration), and the later ones, from measured states pushed away, run up to the cap. (The
/// result's log was sized by the first window and reallocated in the later ones, until
/// session 22.)
fn no_allocation_when_a_later_mpc_window_logs_more() {
    use ddpkit::ocp::Mpc;
    let mut spec = ReachSpec::panda();
    spec.horizon = 20;
    let b = spec.build().unwrap();
    let solved = ilqr::solve(&b.problem, Settings::default(), &b.us_init).unwrap();
    assert!(solved.status.converged(), "{:?}", solved.status);
    let s = Settings::default()
        .with_max_iterations(8)
        .with_final_gradient(false);
    let mut mpc = Mpc::new(ilqr::ilqr(&b.problem, s).unwrap(), solved.us.clone());
    let mut x = b.problem.x0().to_vec();
    let first = mpc.step(&x).unwrap().iterations;
    let after_first = ALLOCATIONS.load(Ordering::Relaxed);
    let mut most = 0;
    for _ in 0..6 {
        x[0] += 0.05;
        x[7] -= 0.5;
        most = most.max(mpc.step(&x).unwrap().iterations);
    }
    let n = ALLOCATIONS.load(Ordering::Relaxed) - after_first;
    println!("mpc windows: the first {first} iterations, the later ones up to {most}");
    assert!(most > first.max(4), "first {first}, later at most {most}");
    assert_eq!(n, 0, "{n} allocations in the later steps");
}

/// Live bytes of a solver for `spec` at horizon `n` and of its one-iteration result, while both
/// are alive (the problem itself is built before the count starts).
fn live_solver_bytes(spec: &ReachSpec, n: usize, options: Option<DdpOptions>) -> isize {
    let mut spec = spec.clone();
    spec.horizon = n;
    let b = spec.build().unwrap();
    let s = Settings::default().with_max_iterations(1);
    let before = LIVE_BYTES.load(Ordering::Relaxed);
    match options {
        None => {
            let mut il = ilqr::ilqr(&b.problem, s).unwrap();
            let r = il.solve(&b.us_init).unwrap();
            let live = LIVE_BYTES.load(Ordering::Relaxed) - before;
            drop((r, il));
            live
        }
        Some(o) => {
            let mut dd = ddp::ddp(&b.problem, s, o).unwrap();
            let r = dd.solve(&b.us_init).unwrap();
            let live = LIVE_BYTES.load(Ordering::Relaxed) - before;
            drop((r, dd));
            live
        }
    }
}

/// The workspace estimate that `Settings::max_workspace_bytes` is checked against, per knot,
/// against the bytes a solver and its result hold per knot (the difference between horizons
/// 200 and 100, Panda): at least those bytes, and at most 25 % above them (the estimate's
/// 64 bytes per heap block cover the structs that hold the blocks, which the count includes,
/// and the allocator's headers, which it leaves out). A refused solver allocates nothing, and
/// a tensor-path curvature made for 10⁷ knots holds no tensors until `Solver::new` accepts it.
fn workspace_estimate_covers_the_allocations() {
    let spec = ReachSpec::panda();
    let tensor = DdpOptions {
        strategy: Strategy::Exact,
        path: SecondOrderPath::Tensor,
    };
    // The tensor path's own per-knot bytes, as `ddp::ddp` counts them.
    let arm = spec.build().unwrap();
    let tensor_extra =
        ddp::SecondOrder::new(arm.problem.dynamics(), 1, tensor).workspace_bytes_per_knot();
    assert!(tensor_extra > 0);
    // RK4: records of its four stage accelerations and, for exact DDP, a derivative cache of
    // their Jacobians.
    let rk4 = panda_rk4();
    let rk4_dynamics = rk4.dynamics().unwrap();
    let (rk4_record, rk4_cache) = (
        rk4_dynamics.record_len(),
        rk4_dynamics.derivative_cache_len(),
    );
    assert_eq!((rk4_record, rk4_cache), (28, 4 * 7 * 21));
    for (name, spec, options, (record, cache), extra) in [
        ("ilqr", &spec, None, (7, 0), 0u64),
        ("ddp-exact, contracted", &spec, Some(EXACT), (7, 0), 0),
        (
            "ddp-exact, tensor",
            &spec,
            Some(tensor),
            (7, 0),
            tensor_extra,
        ),
        (
            "ddp-exact, rk4",
            &rk4,
            Some(EXACT),
            (rk4_record, rk4_cache),
            0,
        ),
        // iLQR adds no second-order terms: its knots keep no derivative cache.
        ("ilqr, rk4", &rk4, None, (rk4_record, 0), 0),
    ] {
        let measured = (live_solver_bytes(spec, 200, options)
            - live_solver_bytes(spec, 100, options)) as f64
            / 100.0;
        let estimate = ddpkit::ocp::workspace_bytes(14, 7, record, cache, 1, extra) as f64;
        println!("{name}: {measured} bytes per knot allocated, {estimate} estimated");
        assert!(
            estimate >= measured && estimate <= 1.25 * measured,
            "{name}: estimate {estimate} against {measured} bytes per knot"
        );
    }
    // Refused (1 kB allowed): not one allocation, the tensor path's tensors included.
    let small = Settings::default().with_max_workspace_bytes(1000);
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    assert!(ilqr::ilqr(&arm.problem, small.clone()).is_err());
    assert!(ddp::ddp(&arm.problem, small.clone(), tensor).is_err());
    assert!(ddp::ddp(&arm.problem, small, EXACT).is_err());
    assert_eq!(
        ALLOCATIONS.load(Ordering::Relaxed),
        before,
        "a refused solver allocated"
    );
    // A tensor-path curvature made for 10⁷ pendulum knots and handed to `Solver::new`
    // directly: `SecondOrder::new` allocates nothing (the tensors, 304 bytes per knot and three
    // heap blocks, came to 3 GB in 3·10⁷ allocations before the refusal when it made them),
    // and the solver refuses the problem before `Curvature::allocate` makes anything.
    use ddpkit::ad::{Discretized, Integrator};
    use ddpkit::ocp::{Problem, ProblemError, QuadraticCost, Solver, MAX_HORIZON};
    let dynamics = Discretized::new(
        ddpkit::problems::Pendulum::default(),
        Integrator::Euler,
        0.01,
    )
    .unwrap();
    let running = QuadraticCost::new(vec![10.0, 1.0], vec![0.1], vec![0.0; 2], vec![0.0]).unwrap();
    let terminal = QuadraticCost::terminal(vec![50.0, 5.0], vec![0.0; 2]).unwrap();
    let p = Problem::new(dynamics, running, terminal, vec![0.5, 0.0], MAX_HORIZON).unwrap();
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    let (bytes, curvature) =
        held_bytes(|| ddp::SecondOrder::new(p.dynamics(), MAX_HORIZON, tensor));
    let made = ALLOCATIONS.load(Ordering::Relaxed) - before;
    println!("tensor curvature for 10^7 knots: {made} allocations, {bytes} bytes");
    assert_eq!((made, bytes), (0, 0), "SecondOrder::new allocated");
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    match Solver::new(&p, Settings::default(), curvature) {
        Err(ProblemError::WorkspaceTooLarge { horizon, .. }) => assert_eq!(horizon, MAX_HORIZON),
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("accepted"),
    }
    assert_eq!(
        ALLOCATIONS.load(Ordering::Relaxed),
        before,
        "the refusal allocated"
    );
}

/// The live bytes `make` leaves allocated while its value is held.
fn held_bytes<R>(make: impl FnOnce() -> R) -> (u64, R) {
    let before = LIVE_BYTES.load(Ordering::Relaxed);
    let value = make();
    ((LIVE_BYTES.load(Ordering::Relaxed) - before) as u64, value)
}

/// A serial chain of `n` movable joints for the engine checks: revolute joints about three
/// axes, every fourth one prismatic, and a fixed joint with a tool frame at the end, so that
/// the joints, the frames and the velocity coordinates are counted separately.
fn chain_model(n: usize) -> ddpkit::rbd::Model {
    let inertial = r#"<inertial><origin xyz="0.01 0.02 0.05"/><mass value="1.5"/><inertia ixx="0.02" ixy="0.001" ixz="0" iyy="0.025" iyz="0" izz="0.015"/></inertial>"#;
    let mut urdf = format!(r#"<robot name="chain"><link name="l0">{inertial}</link>"#);
    for i in 1..=n {
        let (kind, axis) = match i % 4 {
            0 => ("prismatic", "0 0 1"),
            1 => ("revolute", "0 0 1"),
            2 => ("revolute", "0 1 0"),
            _ => ("revolute", "1 0 0"),
        };
        urdf += &format!(
            r#"<link name="l{i}">{inertial}</link><joint name="j{i}" type="{kind}"><origin xyz="0 0.01 0.1"/><parent link="l{}"/><child link="l{i}"/><axis xyz="{axis}"/><limit lower="-2" upper="2" effort="50" velocity="2"/></joint>"#,
            i - 1
        );
    }
    urdf += &format!(
        r#"<link name="tool"/><joint name="tool_joint" type="fixed"><origin xyz="0 0 0.05"/><parent link="l{n}"/><child link="tool"/></joint></robot>"#
    );
    ddpkit::rbd::Model::from_urdf_str(&urdf).unwrap()
}

/// `panda-reach`'s task on a [`chain_model`] of `n` joints (frame `tool`, `q0 = 0.1`, at
/// rest) with `horizon` knots.
fn chain_spec(n: usize, horizon: usize) -> ReachSpec {
    let mut spec = ReachSpec::panda();
    spec.model = chain_model(n);
    spec.frame = "tool".into();
    spec.q0 = vec![0.1; n];
    spec.v0 = vec![0.0; n];
    spec.horizon = horizon;
    spec
}

/// The derivative engines' estimates, which `Settings::max_workspace_bytes` is checked
/// against with the per-knot workspace, are the bytes the engines allocate, exactly: the arm
/// workspace on each scalar type (`Model::data_bytes`), the dynamics and cost engines
/// (`DynamicsDerivatives::workspace_bytes`, `CostDerivatives::workspace_bytes`) and DDP's own
/// (`ddpkit_ddp::workspace_bytes_fixed`), for the Panda and for a 40-joint chain. Then whole
/// solvers on the chain against the figure their check uses: covered, and at most 10 % above
/// it (the per-knot part's 64 bytes per heap block, as in
/// `workspace_estimate_covers_the_allocations`): with one thread and its result after one
/// iteration, and with two threads (two workers) as built. Refused one byte below the
/// figure, without allocating.
///
/// Not counted: faer's matrix products above the small kernels' size (`n_x = 80` here, not
/// the Panda's 14) go through the `gemm` crate, which keeps a 4 MiB packing buffer per thread
/// that runs one, made at its first product and kept until the thread exits, whatever solver
/// or problem it serves. A warm-up solve makes this thread's before the measurement (a
/// two-thread solver runs its backward pass on a thread of its own pool, which would make
/// another).
fn engine_estimates_are_the_allocations() {
    use ddpkit::ad::num_dual::{Dual64, HyperDual64};
    use ddpkit::ad::{CostDerivatives, DenseDualWs, Dynamics as _, DynamicsDerivatives};
    fn data<T: ddpkit::ad::Scalar>(name: &str, model: &ddpkit::rbd::Model) {
        let (bytes, _data) = held_bytes(|| model.create_data::<T>());
        println!("  {name}: {bytes} bytes");
        assert_eq!(bytes, model.data_bytes::<T>(), "{name}");
    }
    let chain = chain_spec(40, 20);
    for (name, spec) in [
        ("panda", ReachSpec::panda()),
        ("panda, rk4", panda_rk4()),
        ("40-joint chain", chain.clone()),
    ] {
        println!("{name}:");
        data::<f64>("Data<f64>", &spec.model);
        data::<Dual64>("Data<Dual64>", &spec.model);
        data::<HyperDual64>("Data<HyperDual64>", &spec.model);
        data::<DenseDualWs>("Data<DenseDualWs>", &spec.model);
        let b = spec.build().unwrap();
        let (bytes, _engine) = held_bytes(|| DynamicsDerivatives::new(b.problem.dynamics()));
        println!("  dynamics engine: {bytes} bytes");
        assert_eq!(
            bytes,
            DynamicsDerivatives::workspace_bytes(b.problem.dynamics())
        );
        for (which, cost) in [
            ("running", b.problem.running()),
            ("terminal", b.problem.terminal()),
        ] {
            let (bytes, _engine) = held_bytes(|| CostDerivatives::new(cost));
            println!("  {which} cost engine: {bytes} bytes");
            assert_eq!(bytes, CostDerivatives::workspace_bytes(cost), "{which}");
        }
        // `SecondOrder::new` allocates nothing; `allocate` makes the fixed part.
        let (made, mut curvature) =
            held_bytes(|| ddp::SecondOrder::new(b.problem.dynamics(), spec.horizon, EXACT));
        assert_eq!(made, 0, "SecondOrder::new allocated");
        let (bytes, ()) = held_bytes(|| curvature.allocate(b.problem.dynamics()));
        println!("  DDP curvature: {bytes} bytes");
        assert_eq!(bytes, ddp::workspace_bytes_fixed(b.problem.dynamics()));
    }
    let b = chain.build().unwrap();
    let (nx, nu, n) = (b.problem.nx(), b.problem.nu(), chain.horizon);
    let record = b.problem.dynamics().record_len();
    let s = Settings::default().with_max_iterations(1);
    let iterations = s.max_iterations;
    // The figure `check_workspace` compares with the limit, for `threads`.
    let estimate = |threads: usize| {
        let workers = ddpkit::ocp::workers(threads, n);
        assert_eq!(workers, threads);
        let cache = b.problem.dynamics().derivative_cache_len();
        ddpkit::ocp::workspace_bytes(nx, nu, record, cache, n, 0)
            + ddpkit::ocp::solver_fixed_bytes(nx, nu, iterations)
            + ddpkit::ocp::dynamics_engine_bytes(b.problem.dynamics(), workers)
            + ddpkit::ocp::cost_engine_bytes(b.problem.running(), b.problem.terminal(), workers)
            + ddp::workspace_bytes_fixed(b.problem.dynamics())
    };
    ddp::solve(&b.problem, s.clone(), EXACT, &b.us_init).unwrap();
    let (measured, _solved) = held_bytes(|| {
        let mut solver = ddp::ddp(&b.problem, s.clone(), EXACT).unwrap();
        let result = solver.solve(&b.us_init).unwrap();
        (solver, result)
    });
    let s = s.with_threads(2);
    let (built, _solver) = held_bytes(|| ddp::ddp(&b.problem, s.clone(), EXACT).unwrap());
    for (what, measured, estimate) in [
        ("1 thread, solved", measured, estimate(1)),
        ("2 threads, built", built, estimate(2)),
    ] {
        println!("chain solver, {what}: {measured} bytes allocated, {estimate} estimated");
        assert!(
            estimate >= measured && estimate as f64 <= 1.10 * measured as f64,
            "{what}: estimate {estimate} against {measured} bytes"
        );
    }
    let estimate = estimate(2);
    assert!(ddp::ddp(
        &b.problem,
        s.clone().with_max_workspace_bytes(estimate),
        EXACT
    )
    .is_ok());
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    let refused = ddp::ddp(&b.problem, s.with_max_workspace_bytes(estimate - 1), EXACT);
    assert!(refused.is_err());
    assert_eq!(
        ALLOCATIONS.load(Ordering::Relaxed),
        before,
        "a refused solver allocated"
    );
}

/// A model whose derivative workspaces alone are over the limit is refused before any of
/// them is made: a 2500-joint chain, whose engines would take about 26 GB against the default
/// 8 GiB, through `ddpkit solve`'s path (`harness::compare_reach_with`), with iLQR alone. The
/// peak of the live bytes during the refusal stays below 64 MB (the chain's model and costs,
/// about 5 MB); before the engines were counted, the first dynamics engine alone took about
/// 6.6 GB, and the whole solver more than the machine has.
fn large_models_are_refused_before_their_engines() {
    use ddpkit::harness::{self, DdpTuning, SolverKind};
    use ddpkit::ocp::ProblemError;
    let spec = chain_spec(2500, 20);
    let base = LIVE_BYTES.load(Ordering::Relaxed);
    PEAK_BYTES.store(base, Ordering::Relaxed);
    let e = harness::compare_reach_with(
        "chain",
        &spec,
        &[SolverKind::Ilqr],
        &Settings::default(),
        DdpTuning::default(),
        |_, _| {},
    )
    .unwrap_err();
    let peak = PEAK_BYTES.load(Ordering::Relaxed) - base;
    println!("2500-joint chain refused at a peak of {peak} live bytes: {e}");
    match e {
        ddpkit::Error::Problem(ProblemError::WorkspaceTooLarge {
            fixed_bytes, limit, ..
        }) => assert!(fixed_bytes > 3 * limit, "{fixed_bytes} {limit}"),
        e => panic!("{e}"),
    }
    assert!(peak < 64 << 20, "{peak} bytes");
    // A DDP curvature for the same model, made directly and handed to `Solver::new`: it
    // allocates nothing until the solver's check has passed (its engine alone would be about
    // 6.6 GB), and the check refuses.
    let built = spec.build().unwrap();
    let base = LIVE_BYTES.load(Ordering::Relaxed);
    PEAK_BYTES.store(base, Ordering::Relaxed);
    let curvature = ddp::SecondOrder::new(built.problem.dynamics(), spec.horizon, EXACT);
    let e = ddpkit::ocp::Solver::new(&built.problem, Settings::default(), curvature);
    let peak = PEAK_BYTES.load(Ordering::Relaxed) - base;
    println!("2500-joint DDP curvature refused at a peak of {peak} live bytes");
    assert!(
        matches!(e, Err(ProblemError::WorkspaceTooLarge { .. })),
        "not refused"
    );
    assert!(peak < 1 << 20, "{peak} bytes");
}

/// `ddpkit solve` with three solvers keeps the first two results while the third runs
/// (`harness::compare_reach_with`). The peak of the live bytes per knot of such a run (Panda,
/// horizons 200 against 100, less the problem's own bytes, which exist before any solver) is
/// covered by the figure its last solver is checked against (`harness::check_workspaces`:
/// `workspace_bytes` and two `result_bytes` with their end-effector paths), and the figure is
/// at most 25 % above it.
fn kept_results_are_in_the_estimate() {
    use ddpkit::harness::{self, DdpTuning, SolverKind};
    let solvers = [SolverKind::Ilqr, SolverKind::Ddp, SolverKind::DdpExact];
    let settings = Settings::default().with_max_iterations(2);
    let peak_and_problem = |n: usize| -> (isize, isize) {
        let mut spec = ReachSpec::panda();
        spec.horizon = n;
        let before = LIVE_BYTES.load(Ordering::Relaxed);
        let built = spec.build().unwrap();
        let problem = LIVE_BYTES.load(Ordering::Relaxed) - before;
        drop(built);
        let before = LIVE_BYTES.load(Ordering::Relaxed);
        PEAK_BYTES.store(before, Ordering::Relaxed);
        let c = harness::compare_reach_with(
            "kept",
            &spec,
            &solvers,
            &settings,
            DdpTuning::default(),
            |_, _| {},
        )
        .unwrap();
        let peak = PEAK_BYTES.load(Ordering::Relaxed) - before;
        assert_eq!(c.solvers.len(), 3);
        drop(c);
        (peak, problem)
    };
    let (peak_100, problem_100) = peak_and_problem(100);
    let (peak_200, problem_200) = peak_and_problem(200);
    let measured = ((peak_200 - problem_200) - (peak_100 - problem_100)) as f64 / 100.0;
    let kept = ddpkit::ocp::result_bytes(14, 7, 1) + 24;
    let estimate = (ddpkit::ocp::workspace_bytes(14, 7, 7, 0, 1, 0) + 2 * kept) as f64;
    let problem = (problem_200 - problem_100) as f64 / 100.0;
    println!(
        "three solvers: peak {measured} bytes per knot besides the problem's {problem}, {estimate} estimated"
    );
    assert!(
        estimate >= measured && estimate <= 1.25 * measured,
        "estimate {estimate} against {measured} bytes per knot"
    );
}

/// A horizon whose workspace is over the limit is refused before anything horizon-sized is
/// built: 10⁷ Panda knots (about 126 GiB of workspace) through `ddpkit solve`'s and `ddpkit
/// mpc`'s paths. Building first made at least one allocation per knot (the control guess and
/// the bounds: about 1 s and 0.9 GB for `solve`, 6.6 s and 3.3 GB for `mpc`).
fn long_horizons_are_refused_before_building() {
    use ddpkit::bench;
    use ddpkit::harness::{self, DdpTuning, SolverKind};
    use ddpkit::ocp::ProblemError;
    use ddpkit::tracking::{self, CircleTracking};
    let too_large = |e: &ddpkit::Error| {
        matches!(
            e,
            ddpkit::Error::Problem(ProblemError::WorkspaceTooLarge {
                horizon: 10_000_000,
                ..
            })
        )
    };
    let mut spec = ReachSpec::panda();
    spec.horizon = 10_000_000;
    let solvers = [SolverKind::Ilqr, SolverKind::DdpExact];
    let settings = Settings::default();
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    let e = harness::compare_reach_with(
        "long",
        &spec,
        &solvers,
        &settings,
        DdpTuning::default(),
        |_, _| {},
    )
    .unwrap_err();
    let solve = ALLOCATIONS.load(Ordering::Relaxed) - before;
    assert!(too_large(&e), "{e}");
    let mut mpc = CircleTracking::panda();
    mpc.reach.horizon = 10_000_000;
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    let e = tracking::run(&mpc).unwrap_err();
    let track = ALLOCATIONS.load(Ordering::Relaxed) - before;
    assert!(too_large(&e), "{e}");
    println!("refused at 10^7 knots after {solve} (solve) and {track} (mpc) allocations");
    assert!(
        solve < 10_000 && track < 10_000,
        "{solve}, {track} allocations"
    );
    // `ddpkit bench --horizon 10000000` on each built-in problem (two solvers alive).
    for problem in ["pendulum", "swingup", "panda-reach"] {
        let mut req = bench::BenchRequest::new(problem, SolverKind::DdpExact);
        req.horizon = Some(10_000_000);
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        let e = bench::run_request(&req).unwrap_err();
        let n = ALLOCATIONS.load(Ordering::Relaxed) - before;
        assert!(too_large(&e), "{problem}: {e}");
        println!("bench {problem} refused at 10^7 knots after {n} allocations");
        // The Panda's URDF parse is about 6,500 of them, the pendulums make none; building
        // first would be over 10^7 (one control vector per knot).
        if problem == "panda-reach" {
            assert!(n < 100_000, "bench {problem}: {n} allocations");
        } else {
            assert_eq!(n, 0, "bench {problem}");
        }
    }
}

fn main() {
    let checks: [(&str, fn()); 9] = [
        (
            "no_allocation_in_iterations_after_the_first",
            no_allocation_in_iterations_after_the_first,
        ),
        (
            "no_allocation_in_iterations_with_two_threads",
            no_allocation_in_iterations_with_two_threads,
        ),
        (
            "no_allocation_in_mpc_steps_after_the_first",
            no_allocation_in_mpc_steps_after_the_first,
        ),
        (
            "no_allocation_when_a_later_mpc_window_logs_more",
            no_allocation_when_a_later_mpc_window_logs_more,
        ),
        (
            "workspace_estimate_covers_the_allocations",
            workspace_estimate_covers_the_allocations,
        ),
        (
            "engine_estimates_are_the_allocations",
            engine_estimates_are_the_allocations,
        ),
        (
            "large_models_are_refused_before_their_engines",
            large_models_are_refused_before_their_engines,
        ),
        (
            "kept_results_are_in_the_estimate",
            kept_results_are_in_the_estimate,
        ),
        (
            "long_horizons_are_refused_before_building",
            long_horizons_are_refused_before_building,
        ),
    ];
    // A panic fails the binary (exit code 101), which `cargo test` reports.
    for (name, check) in checks {
        wait_for_other_threads_to_exit();
        check();
        println!("test {name} ... ok");
    }
    println!("test result: ok. {} passed (allocations)", checks.len());
}

/// Wait until this process runs only the main thread again, and fail if other threads are
/// still alive after 60 s (they exit within milliseconds: measured 0.03–5 ms per wait). A
/// dropped rayon pool does not join its workers: they exit in the background, and an exiting
/// thread may allocate (seen once in CI: 1 allocation between two MPC steps of the check after
/// the two-thread one), so the next check must not start before they are gone. Reads
/// `Threads:` in /proc/self/status, between checks only; elsewhere, no wait. Where that file
/// does not exist, no wait.
fn wait_for_other_threads_to_exit() {
    let threads = || -> Option<usize> {
        let status = std::fs::read_to_string("/proc/self/status").ok()?;
        status
            .lines()
            .find_map(|l| l.strip_prefix("Threads:"))
            .and_then(|n| n.trim().parse().ok())
    };
    let start = std::time::Instant::now();
    while let Some(n @ 2..) = threads() {
        assert!(
            start.elapsed().as_secs() < 60,
            "{} threads besides the main one still alive 60 s after the last check",
            n - 1
        );
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
}
