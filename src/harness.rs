//! The comparison harness: run iLQR, DDP and exact DDP on a problem, collect the numbers, print
//! tables or JSON.

use crate::problems::{ArmDiscrete, PendulumSpec, ReachSpec};
use crate::Error;
use ddpkit_ad::{Cost, Dynamics, DynamicsDerivatives};
use ddpkit_ddp::{DdpOptions, SecondOrderPath, Strategy};
use ddpkit_ocp::{
    check_workspace_for, cost_engine_bytes, dynamics_engine_bytes, knot_cache_len, result_bytes,
    solver_fixed_bytes, workers, workspace_bytes, IterationRecord, Problem, Settings, SolveResult,
};
use ddpkit_rbd::ocp::ReachCost;
use serde::Serialize;
use std::fmt::Write as _;

/// The solvers the harness knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SolverKind {
    /// iLQR (Gauss–Newton).
    Ilqr,
    /// DDP with the default globalization (Gauss–Newton steps, then exact second order).
    Ddp,
    /// Exact second-order DDP at every iteration.
    DdpExact,
}

impl SolverKind {
    /// All solvers, in harness order.
    pub const ALL: [SolverKind; 3] = [SolverKind::Ilqr, SolverKind::Ddp, SolverKind::DdpExact];

    /// `ilqr`, `ddp`, `ddp-exact`.
    pub fn name(self) -> &'static str {
        match self {
            SolverKind::Ilqr => "ilqr",
            SolverKind::Ddp => "ddp",
            SolverKind::DdpExact => "ddp-exact",
        }
    }

    /// Parse a solver name.
    pub fn parse(name: &str) -> Result<Self, Error> {
        match name.trim() {
            "ilqr" => Ok(SolverKind::Ilqr),
            "ddp" => Ok(SolverKind::Ddp),
            "ddp-exact" => Ok(SolverKind::DdpExact),
            other => Err(Error::UnknownName {
                kind: "solver",
                name: other.to_string(),
                expected: "ilqr, ddp, ddp-exact".into(),
            }),
        }
    }

    /// The DDP options of `ddp` (globalized) and `ddp-exact` with the default
    /// [`DdpTuning`]; `None` for iLQR.
    pub fn ddp_options(self) -> Option<DdpOptions> {
        self.ddp_options_with(DdpTuning::default())
    }

    /// The DDP options of `ddp` (`Strategy::Globalized { tau }`) and `ddp-exact`
    /// (`Strategy::Exact`), both on `tuning.path`; `None` for iLQR.
    pub fn ddp_options_with(self, tuning: DdpTuning) -> Option<DdpOptions> {
        let strategy = match self {
            SolverKind::Ilqr => return None,
            SolverKind::Ddp => Strategy::Globalized { tau: tuning.tau },
            SolverKind::DdpExact => Strategy::Exact,
        };
        Some(DdpOptions {
            strategy,
            path: tuning.path,
        })
    }

    /// Parse a comma-separated, non-empty list (`ilqr,ddp`).
    pub fn parse_list(list: &str) -> Result<Vec<Self>, Error> {
        let v: Vec<Self> = list
            .split(',')
            .filter(|s| !s.trim().is_empty())
            .map(Self::parse)
            .collect::<Result<_, _>>()?;
        if v.is_empty() {
            return Err(Error::UnknownName {
                kind: "solver",
                name: list.to_string(),
                expected: "a non-empty list of ilqr, ddp, ddp-exact".into(),
            });
        }
        Ok(v)
    }
}

/// The DDP choices the harness exposes besides [`Settings`]: the switching threshold τ of `ddp`
/// (`Strategy::Globalized`; `ddp-exact` ignores it) and the second-order path of `ddp` and
/// `ddp-exact`. Problem files set them in `[solver]` (`tau`, `second_order`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DdpTuning {
    /// τ: Gauss–Newton steps while `ΔJ_exp(1) > τ·max(1, |J|)` (default 1e-3).
    pub tau: f64,
    /// How the dynamics' second-order terms are computed (default `Contracted`).
    pub path: SecondOrderPath,
}

impl Default for DdpTuning {
    fn default() -> Self {
        let tau = match Strategy::default() {
            Strategy::Globalized { tau } => tau,
            Strategy::Exact => 0.0,
        };
        Self {
            tau,
            path: SecondOrderPath::default(),
        }
    }
}

/// The result of one solver on one problem, in the shape of the JSON the harness prints.
#[derive(Debug, Clone, Serialize)]
pub struct SolverRun {
    /// Solver name.
    pub name: &'static str,
    /// Status name (see [`ddpkit_ocp::Status::name`]).
    pub status: &'static str,
    /// Human-readable status.
    pub status_detail: String,
    /// Whether a convergence test fired.
    pub converged: bool,
    /// Iterations performed.
    pub iterations: usize,
    /// Final cost.
    pub cost: f64,
    /// Final `‖∇_u J‖_∞`.
    pub gradient_norm: f64,
    /// Wall time of the solve in milliseconds.
    pub solve_ms: f64,
    /// Mean wall time per iteration in milliseconds.
    pub ms_per_iteration: f64,
    /// `x_N`.
    pub final_state: Vec<f64>,
    /// End-effector position at `x_N` (arm problems only; absent when a failed rollout did not
    /// reach a finite `x_N`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub final_ee_position: Option<[f64; 3]>,
    /// End-effector positions along the trajectory (arm problems only; not serialized).
    #[serde(skip)]
    pub ee_path: Option<Vec<[f64; 3]>>,
    /// Per-iteration log.
    pub log: Vec<IterationRecord>,
    /// The full solution (trajectory and gains), not serialized here.
    #[serde(skip)]
    pub solution: SolveResult,
}

/// All solvers on one problem.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    /// Problem name.
    pub problem: String,
    /// Time step of the problem.
    pub dt: f64,
    /// End-effector target (arm problems).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub target: Option<[f64; 3]>,
    /// One entry per solver.
    pub solvers: Vec<SolverRun>,
}

/// Run one solver (DDP with the default [`DdpTuning`]).
pub fn run_solver<D: Dynamics, C: Cost, CT: Cost>(
    problem: &Problem<D, C, CT>,
    us_init: &[Vec<f64>],
    kind: SolverKind,
    settings: &Settings,
) -> Result<SolverRun, Error>
where
    DynamicsDerivatives<D>: Send,
{
    run_solver_with(problem, us_init, kind, settings, DdpTuning::default())
}

/// Bytes per knot of a [`SolverRun`]'s end-effector path (`ee_path`, three `f64` per state).
const EE_PATH_BYTES_PER_KNOT: u64 = 24;

/// Check, before any of them runs, that `copies` solvers of each kind in `solvers` fit
/// [`Settings::max_workspace_bytes`] together on a problem with these `dynamics` and `horizon`
/// knots (`ddpkit_ocp::check_workspace_for`, with DDP's per-knot tensors on the tensor path,
/// `ddpkit_ddp::workspace_bytes_per_knot`), so that a run of several solvers is not refused
/// half-way. `ddpkit solve` and `compare` run one solver at a time (`copies = 1`); `ddpkit
/// bench` keeps two alive (2).
///
/// Each copy also has its derivative engines, which do not scale with the horizon but with
/// the model (an arm's grow with the square of its joint count): the dynamics' engines of its
/// `ddpkit_ocp::workers(settings.threads, horizon)` workers and its own buffers
/// (`ddpkit_ocp::solver_fixed_bytes`; both counted by `check_workspace_for` for one copy),
/// `cost_engines` bytes for the costs' (`ddpkit_ocp::cost_engine_bytes` at that worker count;
/// the caller's, since only it has the costs) and, for DDP, the curvature's own
/// (`ddpkit_ddp::workspace_bytes_fixed`).
///
/// The solvers run in the order given, and the results of the earlier ones are kept while a
/// later one runs ([`compare_reach_with`] returns them together): the i-th solver (from 0) is
/// checked with `i` results on top of its own storage, `i·N·(R + 24)` bytes
/// (`ddpkit_ocp::result_bytes` and the 24-byte end-effector position per knot of
/// [`SolverRun::ee_path`]). For the Panda's three solvers that is 13.5, 14.9 and 16.3 KB per
/// knot; the error reports the figure of the first solver that does not fit.
pub fn check_workspaces<D: Dynamics>(
    dynamics: &D,
    horizon: usize,
    solvers: &[SolverKind],
    settings: &Settings,
    tuning: DdpTuning,
    copies: u64,
    cost_engines: u64,
) -> Result<(), Error> {
    let (nx, nu) = (dynamics.nx(), dynamics.nu());
    let record = dynamics.record_len();
    let kept_per_run = result_bytes(nx, nu, 1).saturating_add(EE_PATH_BYTES_PER_KNOT);
    // What `check_workspace_for` counts once without growing with N, for the other copies:
    // the dynamics engines (with their structs) and the solver's own buffers.
    let dynamics_engines = dynamics_engine_bytes(dynamics, workers(settings.threads, horizon))
        .saturating_add(solver_fixed_bytes(nx, nu, settings.max_iterations));
    for (i, &kind) in solvers.iter().enumerate() {
        let options = kind.ddp_options_with(tuning);
        let own = options.map_or(0, |o| ddpkit_ddp::workspace_bytes_per_knot(nx, nu, o.path));
        // Only a DDP solver on the contracted path keeps the dynamics' derivative caches.
        let reads_cache = options.is_some_and(|o| ddpkit_ddp::reads_derivative_cache(o.path));
        let cache = knot_cache_len(dynamics, reads_cache);
        // `copies` solvers per knot: one counted by `check_workspace_for` itself, the rest here.
        let others =
            workspace_bytes(nx, nu, record, cache, 1, own).saturating_mul(copies.saturating_sub(1));
        let kept = kept_per_run.saturating_mul(i as u64);
        let extra = own.saturating_add(others).saturating_add(kept);
        // The same for the engines: `check_workspace_for` counts one copy's dynamics engines.
        let per_copy = options
            .map_or(0, |_| ddpkit_ddp::workspace_bytes_fixed(dynamics))
            .saturating_add(cost_engines);
        let fixed = per_copy
            .saturating_mul(copies)
            .saturating_add(dynamics_engines.saturating_mul(copies.saturating_sub(1)));
        check_workspace_for(dynamics, horizon, settings, reads_cache, extra, fixed)?;
    }
    Ok(())
}

/// [`check_workspaces`] for a reaching problem before it is built: its horizon against
/// `ddpkit_ocp::MAX_HORIZON` first, then its time step ([`ReachSpec::dynamics`]), then its
/// costs ([`ReachSpec::costs`]: the initial state, the frame, the weights), then the solvers'
/// workspaces with the costs' engines, so that a horizon that is too long is refused before
/// [`ReachSpec::build`] fills horizon-sized control guesses and bounds (about 1 s and 0.9 GB
/// for 10⁷ Panda knots), and a model too large for the solvers' derivative workspaces before
/// any of them is made. Returns the dynamics it checked.
pub fn check_reach_workspaces(
    spec: &ReachSpec,
    solvers: &[SolverKind],
    settings: &Settings,
    tuning: DdpTuning,
    copies: u64,
) -> Result<ArmDiscrete, Error> {
    ddpkit_ocp::check_horizon(spec.horizon)?;
    let dynamics = spec.dynamics()?;
    let (running, terminal) = spec.costs()?;
    let costs = cost_engine_bytes(&running, &terminal, workers(settings.threads, spec.horizon));
    check_workspaces(
        &dynamics,
        spec.horizon,
        solvers,
        settings,
        tuning,
        copies,
        costs,
    )?;
    Ok(dynamics)
}

/// Run one solver, DDP with `tuning`.
pub fn run_solver_with<D: Dynamics, C: Cost, CT: Cost>(
    problem: &Problem<D, C, CT>,
    us_init: &[Vec<f64>],
    kind: SolverKind,
    settings: &Settings,
    tuning: DdpTuning,
) -> Result<SolverRun, Error>
where
    DynamicsDerivatives<D>: Send,
{
    let result = match kind.ddp_options_with(tuning) {
        None => ddpkit_ilqr::solve(problem, settings.clone(), us_init)?,
        Some(opts) => ddpkit_ddp::solve(problem, settings.clone(), opts, us_init)?,
    };
    Ok(SolverRun::from_result(kind, result))
}

impl SolverRun {
    /// Summarize a solve result.
    pub fn from_result(kind: SolverKind, result: SolveResult) -> Self {
        let solve_ms = result.solve_time.as_secs_f64() * 1e3;
        Self {
            name: kind.name(),
            status: result.status.name(),
            status_detail: result.status.describe(),
            converged: result.status.converged(),
            iterations: result.iterations,
            cost: result.cost,
            gradient_norm: result.gradient_norm,
            solve_ms,
            ms_per_iteration: solve_ms / result.iterations.max(1) as f64,
            final_state: result.xs.last().cloned().unwrap_or_default(),
            final_ee_position: None,
            ee_path: None,
            log: result.log.clone(),
            solution: result,
        }
    }
}

/// Names of the built-in problems.
pub const BUILTIN_PROBLEMS: [&str; 3] = ["pendulum", "swingup", "panda-reach"];

/// Run `solvers` on a reach problem, adding the final end-effector positions (DDP with the
/// default [`DdpTuning`]).
pub fn compare_reach(
    name: &str,
    spec: &ReachSpec,
    solvers: &[SolverKind],
    settings: &Settings,
    progress: impl FnMut(&str, SolverKind),
) -> Result<Comparison, Error> {
    compare_reach_with(
        name,
        spec,
        solvers,
        settings,
        DdpTuning::default(),
        progress,
    )
}

/// [`compare_reach`] with DDP's `tuning` (a problem file's `[solver]` table).
pub fn compare_reach_with(
    name: &str,
    spec: &ReachSpec,
    solvers: &[SolverKind],
    settings: &Settings,
    tuning: DdpTuning,
    mut progress: impl FnMut(&str, SolverKind),
) -> Result<Comparison, Error> {
    check_reach_workspaces(spec, solvers, settings, tuning, 1)?;
    let built = spec.build()?;
    let mut runs = Vec::new();
    for &kind in solvers {
        progress(name, kind);
        let mut run = run_solver_with(&built.problem, &built.us_init, kind, settings, tuning)?;
        // A state a failed rollout did not reach (or reached as non-finite) has no end
        // effector: NaN in the path (null in JSON), and no final position.
        let path = run
            .solution
            .xs
            .iter()
            .map(|x| match x.iter().all(|v| v.is_finite()) {
                true => ee_position(built.problem.terminal(), spec, x),
                false => Ok([f64::NAN; 3]),
            })
            .collect::<Result<Vec<_>, _>>()?;
        run.final_ee_position = path
            .last()
            .copied()
            .filter(|p| p.iter().all(|v| v.is_finite()));
        run.ee_path = Some(path);
        runs.push(run);
    }
    Ok(Comparison {
        problem: name.to_string(),
        dt: spec.dt,
        target: Some(spec.target),
        solvers: runs,
    })
}

/// Position of the cost's frame at state `x`.
fn ee_position(cost: &ReachCost, spec: &ReachSpec, x: &[f64]) -> Result<[f64; 3], Error> {
    let mut data = spec.model.create_data::<f64>();
    let nq = spec.model.nq();
    ddpkit_rbd::forward_kinematics(&spec.model, &mut data, &x[..nq])?;
    let (_, p) = ddpkit_rbd::frame_placement(&spec.model, &data, cost.frame())?;
    Ok([p[0], p[1], p[2]])
}

/// Run `solvers` on the built-in problem `name` (`pendulum`, `swingup`, `panda-reach`).
pub fn compare_builtin(
    name: &str,
    solvers: &[SolverKind],
    settings: &Settings,
    mut progress: impl FnMut(&str, SolverKind),
) -> Result<Comparison, Error> {
    let pendulum = match name {
        "pendulum" => Some(PendulumSpec::lesson()),
        "swingup" => Some(PendulumSpec::swingup()),
        "panda-reach" => None,
        other => {
            return Err(Error::UnknownName {
                kind: "problem",
                name: other.to_string(),
                expected: BUILTIN_PROBLEMS.join(", "),
            })
        }
    };
    match pendulum {
        Some(spec) => {
            let built = spec.built()?;
            let mut runs = Vec::new();
            for &kind in solvers {
                progress(name, kind);
                runs.push(run_solver(&built.problem, &built.us_init, kind, settings)?);
            }
            Ok(Comparison {
                problem: name.to_string(),
                dt: spec.dt,
                target: None,
                solvers: runs,
            })
        }
        None => compare_reach(name, &ReachSpec::panda(), solvers, settings, progress),
    }
}

/// A cost as the tables print it: ten decimals while that takes at most 18 characters (the
/// tables' column: `|J| < 10⁷`, or `< 10⁶` for a negative J), else `{:.9e}` (a diverged run's
/// `6.460852123e301` instead of a 300-digit number); `NaN` and `inf` as Rust writes them.
/// Honours the width and alignment of the format it is written with.
#[derive(Debug, Clone, Copy)]
pub(crate) struct CostFmt(pub f64);

impl std::fmt::Display for CostFmt {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let c = self.0;
        let s = if c.is_finite() {
            let fixed = format!("{c:.10}");
            if fixed.len() <= 18 {
                fixed
            } else {
                format!("{c:.9e}")
            }
        } else {
            format!("{c}")
        };
        f.pad(&s)
    }
}

impl Comparison {
    /// The per-iteration table and summary line of every solver.
    pub fn tables(&self) -> String {
        let mut s = String::new();
        for run in &self.solvers {
            let _ = writeln!(s, "== {} / {} ==", self.problem, run.name);
            let _ = writeln!(
                s,
                "{:>5} {:>18} {:>10} {:>9} {:>8} {:>10} {:>10} {:>6}",
                "iter", "cost", "|grad|", "lambda", "alpha", "expected", "actual", "phase"
            );
            for r in &run.log {
                let _ = writeln!(
                    s,
                    "{:>5} {:>18} {:>10.3e} {:>9.1e} {:>8.4} {:>10.3e} {:>10.3e} {:>6}",
                    r.iteration,
                    CostFmt(r.cost),
                    r.gradient_norm,
                    r.lambda,
                    r.alpha,
                    r.expected_reduction,
                    r.actual_reduction,
                    match r.phase {
                        ddpkit_ocp::Phase::GaussNewton => "gn",
                        ddpkit_ocp::Phase::Exact => "exact",
                    }
                );
            }
            let _ = writeln!(s, "{}", run.summary_line());
            let _ = writeln!(s);
        }
        s
    }
}

impl SolverRun {
    /// `ilqr: converged (…), 4 iterations, cost 77.2491123213, |grad| 3.1e-10, 1.2 ms (0.30
    /// ms/iter)`, and `, end effector (x, y, z)` for an arm.
    pub fn summary_line(&self) -> String {
        let mut line = format!(
            "{}: {}, {} iterations, cost {}, |grad| {:.2e}, {:.1} ms ({:.2} ms/iter)",
            self.name,
            self.status_detail,
            self.iterations,
            CostFmt(self.cost),
            self.gradient_norm,
            self.solve_ms,
            self.ms_per_iteration
        );
        if let Some(p) = self.final_ee_position {
            let _ = write!(
                line,
                ", end effector ({:.5}, {:.5}, {:.5})",
                p[0], p[1], p[2]
            );
        }
        line
    }
}

/// One summary table over several comparisons (problem × solver).
pub fn summary_table(comparisons: &[Comparison]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{:<12} {:<10} {:<22} {:>6} {:>18} {:>11} {:>10}",
        "problem", "solver", "status", "iters", "final cost", "solve ms", "ms/iter"
    );
    for c in comparisons {
        for r in &c.solvers {
            let _ = writeln!(
                s,
                "{:<12} {:<10} {:<22} {:>6} {:>18} {:>11.1} {:>10.3}",
                c.problem,
                r.name,
                r.status,
                r.iterations,
                CostFmt(r.cost),
                r.solve_ms,
                r.ms_per_iteration
            );
        }
    }
    s
}

/// Exit code for a set of runs: 0 when every solver converged, 1 otherwise.
pub fn exit_code(comparisons: &[Comparison]) -> i32 {
    if comparisons
        .iter()
        .all(|c| c.solvers.iter().all(|r| r.converged))
    {
        0
    } else {
        1
    }
}

#[cfg(test)]
mod tests {
    use super::CostFmt;

    /// Ten decimals while they fit 18 characters (below 10⁷, or 10⁶ for negative costs),
    /// scientific beyond, `NaN`/`inf` as Rust writes them; the tables' `{:>18}` pads every
    /// case to the column.
    #[test]
    fn costs_fit_the_tables_column() {
        let cases: [(f64, &str); 10] = [
            (10.574964037, "10.5749640370"),
            (-0.5, "-0.5000000000"),
            (9_999_999.5, "9999999.5000000000"),
            (1e7, "1.000000000e7"),
            (-999_999.5, "-999999.5000000000"),
            (-1_234_567.5, "-1.234567500e6"),
            (6.460852122566992e301, "6.460852123e301"),
            (-2.5e-300, "-0.0000000000"),
            (f64::NAN, "NaN"),
            (f64::INFINITY, "inf"),
        ];
        for (c, want) in cases {
            assert_eq!(CostFmt(c).to_string(), want, "{c:e}");
            let padded = format!("{:>18}", CostFmt(c));
            assert_eq!(padded.chars().count(), 18, "{padded}");
            assert!(padded.ends_with(want), "{padded}");
        }
    }
}
