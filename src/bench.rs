//! `ddpkit bench`: the time of one solver iteration from the problem's initial guess and of a
//! full solve, with the median time of each part of the iteration.
//!
//! One iteration follows Crocoddyl's benchmark convention: the rollout and cost of the nominal
//! trajectory, the derivatives at every knot, the backward pass, and the forward pass with its
//! line search (a solve capped at one iteration, without the final gradient evaluation). The
//! solver and its workspaces are created once, outside the timed region.

use crate::harness::{check_reach_workspaces, check_workspaces, DdpTuning, SolverKind};
use crate::problem_file::ProblemFile;
use crate::problems::{PendulumSpec, ReachSpec};
use crate::Error;
use ddpkit_ad::{Cost, Dynamics, DynamicsDerivatives};
use ddpkit_ocp::{Curvature, Problem, Settings, SolveResult, Solver};
use serde::Serialize;
use std::path::Path;

/// What `ddpkit bench --json` prints.
#[derive(Debug, Clone, Serialize)]
pub struct BenchResult {
    /// Problem name.
    pub problem: String,
    /// Solver name.
    pub solver: &'static str,
    /// Threads asked for (`--threads`).
    pub threads: usize,
    /// Derivative workers the solver ran: `ddpkit_ocp::workers(threads, N)`, at most one per
    /// knot and none idle.
    pub workers: usize,
    /// Horizon N.
    #[serde(rename = "N")]
    pub horizon: usize,
    /// Number of timed one-iteration trials.
    pub trials: usize,
    /// Median wall time of one iteration (ms).
    pub iter_ms_median: f64,
    /// Fastest iteration (ms).
    pub iter_ms_min: f64,
    /// Median time of the derivatives part (ms).
    pub derivatives_ms_median: f64,
    /// Median time of the backward pass (ms).
    pub backward_ms_median: f64,
    /// Median time of the forward pass with line search (ms).
    pub forward_ms_median: f64,
    /// Median of the rest of each timed iteration (ms): `iteration − derivatives − backward −
    /// forward` per trial, which is the nominal's rollout and cost (before the derivatives),
    /// the convergence tests and the solver's bookkeeping. With the three parts it accounts
    /// for the whole iteration (medians of per-trial values, so the four medians need not add
    /// up to `iter_ms_median` exactly). `null` when the parts are.
    pub rest_ms_median: f64,
    /// Backward passes the timed iteration ran (more than 1 when λ had to be raised).
    pub backward_passes: usize,
    /// Median wall time (ms) of the full solves' iterations that ran the derivatives and a
    /// single backward pass (then the forward pass; the nominal's rollout is the previous
    /// iteration's forward pass): the cost of an iteration without the λ search. Left out:
    /// iterations that raised λ, the globalized DDP's switch iteration (its pass is redone),
    /// and iterations after a rejected line search (no new derivatives). `null` when there
    /// were none.
    pub one_pass_iter_ms_median: f64,
    /// How many iterations of the full solves that median is over.
    pub one_pass_iterations: usize,
    /// Median wall time of a full solve (ms).
    pub solve_ms_median: f64,
    /// Iterations of the full solve.
    pub iterations: usize,
    /// Final cost of the full solve.
    pub cost: f64,
    /// Status of the full solve.
    pub status: &'static str,
    /// Whether the full solve converged (`ddpkit bench` exits with 1 when it did not, as
    /// `solve` and `compare` do).
    pub converged: bool,
}

/// Median of a non-empty sample (sorts it).
pub fn median(v: &mut [f64]) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Per-trial `[iteration, derivatives, backward, forward]` times and the backward passes of
/// the timed iteration (the same in every trial: the solve is deterministic), full-solve
/// times, the times of the full solves' one-pass iterations, last solve.
type Timings = (Vec<[f64; 4]>, usize, Vec<f64>, Vec<f64>, SolveResult);

fn time_solver<D: Dynamics, C: Cost, CT: Cost, S: Curvature<D>>(
    mut one: Solver<'_, D, C, CT, S>,
    mut full: Solver<'_, D, C, CT, S>,
    us: &[Vec<f64>],
    trials: usize,
    solve_trials: usize,
) -> Result<Timings, Error> {
    // Warm-up (page faults, thread pool start-up).
    one.solve(us)?;
    let mut parts = Vec::with_capacity(trials);
    let mut passes = 0;
    for _ in 0..trials {
        let r = one.solve(us)?;
        let it = r.log.first().copied();
        passes = it.map_or(0, |l| l.backward_passes);
        parts.push([
            r.solve_time.as_secs_f64() * 1e3,
            it.map_or(f64::NAN, |l| l.derivatives_ms),
            it.map_or(f64::NAN, |l| l.backward_ms),
            it.map_or(f64::NAN, |l| l.forward_ms),
        ]);
    }
    let mut solves = Vec::with_capacity(solve_trials);
    let mut one_pass = Vec::new();
    // With more than one solve, a first one warms up the full-solve workspace (a solver of its
    // own, whose pages the one-iteration trials did not touch) and is not timed.
    let mut last = full.solve(us)?;
    for t in 0..solve_trials {
        if t > 0 || solve_trials > 1 {
            last = full.solve(us)?;
        }
        solves.push(last.solve_time.as_secs_f64() * 1e3);
        one_pass.extend(
            last.log
                .iter()
                .filter(|l| l.backward_passes == 1 && l.derivatives_ms > 0.0)
                .map(|l| l.time_ms),
        );
    }
    Ok((parts, passes, solves, one_pass, last))
}

/// The most one-iteration or full-solve trials [`run`] accepts: every trial keeps its
/// timings until the medians are taken.
pub const MAX_TRIALS: usize = 1_000_000;

/// Check the trial counts of [`run`]: each at most [`MAX_TRIALS`] (`Error::Field` naming
/// `--trials` or `--solve-trials`). `ddpkit bench` calls it before it builds the problem;
/// [`run`] calls it too.
pub fn check_trials(trials: usize, solve_trials: usize) -> Result<(), Error> {
    for (field, n) in [("--trials", trials), ("--solve-trials", solve_trials)] {
        if n > MAX_TRIALS {
            return Err(Error::Field {
                field,
                message: format!("{n} trials: expected at most {MAX_TRIALS}"),
            });
        }
    }
    Ok(())
}

/// Benchmark `kind` on `problem` from `us_init` with `trials` one-iteration trials and
/// `solve_trials` full solves (0 counts as 1; at most [`MAX_TRIALS`] each; with more than one,
/// after an untimed warm-up solve), using `threads`
/// threads for the derivatives; DDP with `tuning`.
#[allow(clippy::too_many_arguments)]
pub fn run<D: Dynamics, C: Cost, CT: Cost>(
    name: &str,
    problem: &Problem<D, C, CT>,
    us_init: &[Vec<f64>],
    kind: SolverKind,
    trials: usize,
    solve_trials: usize,
    threads: usize,
    base: &Settings,
    tuning: DdpTuning,
) -> Result<BenchResult, Error>
where
    DynamicsDerivatives<D>: Send,
{
    check_trials(trials, solve_trials)?;
    let trials = trials.max(1);
    let solve_trials = solve_trials.max(1);
    let full_s = base.clone().with_threads(threads);
    // The one-iteration and the full-solve solver are alive together.
    let workers = ddpkit_ocp::workers(threads, problem.horizon());
    check_workspaces(
        problem.dynamics(),
        problem.horizon(),
        &[kind],
        &full_s,
        tuning,
        2,
        ddpkit_ocp::cost_engine_bytes(problem.running(), problem.terminal(), workers),
    )?;
    let one_s = full_s
        .clone()
        .with_max_iterations(1)
        .with_final_gradient(false);
    let (parts, passes, mut solves, mut one_pass, last) = match kind.ddp_options_with(tuning) {
        None => time_solver(
            ddpkit_ilqr::ilqr(problem, one_s)?,
            ddpkit_ilqr::ilqr(problem, full_s)?,
            us_init,
            trials,
            solve_trials,
        )?,
        Some(opts) => time_solver(
            ddpkit_ddp::ddp(problem, one_s, opts)?,
            ddpkit_ddp::ddp(problem, full_s, opts)?,
            us_init,
            trials,
            solve_trials,
        )?,
    };
    let col = |i: usize| -> Vec<f64> { parts.iter().map(|p| p[i]).collect() };
    let mut iter = col(0);
    let iter_min = iter.iter().copied().fold(f64::INFINITY, f64::min);
    Ok(BenchResult {
        problem: name.to_string(),
        solver: kind.name(),
        threads,
        workers: ddpkit_ocp::workers(threads, problem.horizon()),
        horizon: problem.horizon(),
        trials,
        iter_ms_median: median(&mut iter),
        iter_ms_min: iter_min,
        derivatives_ms_median: median(&mut col(1)),
        backward_ms_median: median(&mut col(2)),
        forward_ms_median: median(&mut col(3)),
        rest_ms_median: median(
            &mut parts
                .iter()
                .map(|p| p[0] - p[1] - p[2] - p[3])
                .collect::<Vec<_>>(),
        ),
        backward_passes: passes,
        one_pass_iter_ms_median: median(&mut one_pass),
        one_pass_iterations: one_pass.len(),
        solve_ms_median: median(&mut solves),
        iterations: last.iterations,
        cost: last.cost,
        status: last.status.name(),
        converged: last.status.converged(),
    })
}

impl BenchResult {
    /// A human-readable block. A median over no samples (the timed solve recorded no
    /// iteration: it converged at its first test, which comes after the first backward pass,
    /// or failed before it; or no iteration of the full solves ran a single backward pass)
    /// reads `n/a`, as it is `null` in the JSON.
    pub fn describe(&self) -> String {
        let ms = |x: f64, digits: usize| {
            if x.is_finite() {
                format!("{x:.digits$} ms")
            } else {
                "n/a".to_string()
            }
        };
        let stopped = if self.backward_passes == 0 {
            format!(
                " (the timed solve recorded no iteration: it ended at a convergence test \
                 after its first backward pass, before a forward pass, or failed before \
                 that; the full solve: {})",
                self.status
            )
        } else {
            String::new()
        };
        format!(
            "{} / {} (N = {}, threads = {}, {} trials)\n  one iteration: median {}, min {}, {} backward pass(es){}\n    derivatives {}, backward {}, forward {}, rest (nominal's rollout and cost) {} (medians)\n  full solve: median {}, {} iterations, cost {} ({})\n    iterations with one backward pass: median {} ({} of them)",
            self.problem,
            self.solver,
            self.horizon,
            self.threads,
            self.trials,
            ms(self.iter_ms_median, 3),
            ms(self.iter_ms_min, 3),
            self.backward_passes,
            stopped,
            ms(self.derivatives_ms_median, 3),
            ms(self.backward_ms_median, 3),
            ms(self.forward_ms_median, 3),
            ms(self.rest_ms_median, 3),
            ms(self.solve_ms_median, 1),
            self.iterations,
            crate::harness::CostFmt(self.cost),
            self.status,
            ms(self.one_pass_iter_ms_median, 3),
            self.one_pass_iterations
        )
    }
}

/// What `ddpkit bench` is asked for: a problem by name, a solver, the trial counts, the thread
/// count, and the command line's overrides of the problem's horizon and time step.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchRequest {
    /// A built-in problem (`pendulum`, `swingup`, `panda-reach`) or a problem file `FILE.toml`.
    pub problem: String,
    /// The solver to time.
    pub solver: SolverKind,
    /// One-iteration trials (0 counts as 1; at most [`MAX_TRIALS`]).
    pub trials: usize,
    /// Full solves (0 counts as 1; at most [`MAX_TRIALS`]).
    pub solve_trials: usize,
    /// Threads for the derivatives (≥ 1).
    pub threads: usize,
    /// Horizon N instead of the problem's (`--horizon`).
    pub horizon: Option<usize>,
    /// Time step instead of the problem's (`--dt`).
    pub dt: Option<f64>,
}

impl BenchRequest {
    /// A request for `problem` and `solver` with the command line's defaults: 50 trials, 5
    /// full solves, one thread, the problem's own horizon and time step.
    pub fn new(problem: impl Into<String>, solver: SolverKind) -> Self {
        Self {
            problem: problem.into(),
            solver,
            trials: 50,
            solve_trials: 5,
            threads: 1,
            horizon: None,
            dt: None,
        }
    }
}

/// `ddpkit bench`: find the problem of `req`, apply its overrides, check everything that can be
/// checked before the problem is built, build it and [`run`] it.
///
/// The checks come in this order, each before anything horizon-sized is allocated: the trial
/// counts ([`check_trials`]), the `--horizon` and `--dt` overrides (each the flag's error),
/// `--threads` (`Settings::validate`), the horizon against `ddpkit_ocp::MAX_HORIZON`, the time
/// step, then the two solvers' workspaces against
/// `Settings::max_workspace_bytes` (`harness::check_workspaces` with `copies = 2`), so that a
/// horizon of 10⁷ knots is refused in microseconds instead of after a build of about a second
/// and half a gigabyte. The pendulums run with `Settings::default()` and the default
/// [`DdpTuning`]; a problem file with its `[solver]` table's settings, `tau` and `second_order`.
///
/// Errors: [`unknown_problem`] for a name that is neither built in nor `*.toml`; a file's own
/// errors from `ProblemFile::load`; and the errors of building and running a problem file's
/// problem **name the file** (`Error::in_file`), and the `--horizon` and `--dt` overrides
/// with it when they changed the problem (`Error::in_file_with`). A `threads` of 0 is the
/// flag's error in every case (after a bad `--horizon` or `--dt`).
pub fn run_request(req: &BenchRequest) -> Result<BenchResult, Error> {
    check_trials(req.trials, req.solve_trials)?;
    // The overrides are the flags' errors, named as such (before the problem is looked at).
    if let Some(h) = req.horizon {
        ddpkit_ocp::check_horizon(h).map_err(|e| Error::Field {
            field: "--horizon",
            message: e.to_string(),
        })?;
    }
    if let Some(dt) = req.dt {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(Error::Field {
                field: "--dt",
                message: format!(
                    "invalid setting dt = {}: expected a finite time step > 0",
                    ddpkit_ocp::setting_number(dt)
                ),
            });
        }
    }
    let kind = req.solver;
    let name = req.problem.as_str();
    match name {
        "pendulum" | "swingup" => {
            let mut spec = if name == "pendulum" {
                PendulumSpec::lesson()
            } else {
                PendulumSpec::swingup()
            };
            spec.horizon = req.horizon.unwrap_or(spec.horizon);
            spec.dt = req.dt.unwrap_or(spec.dt);
            let settings = Settings::default();
            let threaded = settings.clone().with_threads(req.threads);
            threads_flag(&threaded)?;
            ddpkit_ocp::check_horizon(spec.horizon)?;
            let dynamics = spec.dynamics()?;
            let tuning = DdpTuning::default();
            // The pendulums' quadratic costs keep a few hundred bytes per engine (`run`
            // counts them exactly once the problem is built).
            check_workspaces(&dynamics, spec.horizon, &[kind], &threaded, tuning, 2, 0)?;
            let b = spec.built()?;
            run_built(req, &b.problem, &b.us_init, &settings, tuning)
        }
        _ => {
            let (mut spec, settings, tuning) = if name == "panda-reach" {
                (
                    ReachSpec::panda(),
                    Settings::default(),
                    DdpTuning::default(),
                )
            } else if name.ends_with(".toml") {
                let pf = ProblemFile::load(name)?;
                (pf.spec, pf.settings, pf.ddp)
            } else {
                return Err(unknown_problem(name));
            };
            spec.horizon = req.horizon.unwrap_or(spec.horizon);
            spec.dt = req.dt.unwrap_or(spec.dt);
            // `threads` is the flag's own error, not the file's.
            let threaded = settings.clone().with_threads(req.threads);
            threads_flag(&threaded)?;
            let bench_it = || -> Result<BenchResult, Error> {
                check_reach_workspaces(&spec, &[kind], &threaded, tuning, 2)?;
                let b = spec.build()?;
                run_built(req, &b.problem, &b.us_init, &settings, tuning)
            };
            let overrides: Vec<String> = [("--horizon", req.horizon.map(|h| h.to_string()))]
                .into_iter()
                .chain([("--dt", req.dt.map(ddpkit_ocp::setting_number))])
                .filter_map(|(flag, v)| v.map(|v| format!("{flag} {v}")))
                .collect();
            bench_it().map_err(|e| {
                if name.ends_with(".toml") {
                    e.in_file_with(Path::new(name), &overrides)
                } else {
                    e
                }
            })
        }
    }
}

/// `Settings::validate` on the problem's settings with `--threads` applied. The problem's own
/// settings were valid (the built-ins' defaults, or a file's, checked when it loaded), so the
/// only setting that can fail is the flag's, and the error names it: `field '--threads':
/// invalid setting threads = 0: expected between 1 and 1024 (MAX_THREADS)`.
fn threads_flag(threaded: &Settings) -> Result<(), Error> {
    threaded.validate().map_err(|e| match e {
        ddpkit_ocp::ProblemError::InvalidSetting {
            name: "threads", ..
        } => Error::Field {
            field: "--threads",
            message: e.to_string(),
        },
        other => other.into(),
    })
}

/// [`run`] with the trial and thread counts of `req`.
fn run_built<D: Dynamics, C: Cost, CT: Cost>(
    req: &BenchRequest,
    problem: &Problem<D, C, CT>,
    us_init: &[Vec<f64>],
    settings: &Settings,
    tuning: DdpTuning,
) -> Result<BenchResult, Error>
where
    DynamicsDerivatives<D>: Send,
{
    run(
        &req.problem,
        problem,
        us_init,
        req.solver,
        req.trials,
        req.solve_trials,
        req.threads,
        settings,
        tuning,
    )
}

/// Check that a name is a built-in problem or an existing file, for a clear error.
pub fn unknown_problem(name: &str) -> Error {
    Error::UnknownName {
        kind: "problem",
        name: name.to_string(),
        expected: "pendulum, swingup, panda-reach, or a problem file FILE.toml".into(),
    }
}
