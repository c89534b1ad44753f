//! The `ddpkit` command line: the comparison harness, problem files, benchmarks.
//!
//! Exit codes: 0 every solver converged, 1 solved but not converged (`mpc`: a window solve
//! failed or the simulated plant diverged), 2 bad input.

use clap::{Parser, Subcommand};
use ddpkit::bench;
use ddpkit::harness::{self, Comparison, SolverKind, BUILTIN_PROBLEMS};
use ddpkit::ocp::Settings;
use ddpkit::plots;
use ddpkit::problem_file::ProblemFile;
use ddpkit::tracking::Millimetres;
use ddpkit::tracking::{self, CircleTracking};
use ddpkit::Error;
use indicatif::{ProgressBar, ProgressStyle};
use serde::Serialize;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "ddpkit",
    version,
    about = "iLQR and full second-order DDP for robot manipulators"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run iLQR and DDP on built-in problems (pendulum, swingup, panda-reach; all when omitted)
    /// and print per-iteration tables and a summary.
    Compare {
        /// Problem name; omit to run every built-in problem.
        problem: Option<String>,
        /// Comma-separated solvers (ilqr, ddp, ddp-exact).
        #[arg(long, default_value = "ilqr,ddp,ddp-exact")]
        solvers: String,
        /// Print one JSON document instead of tables.
        #[arg(long)]
        json: bool,
        /// Iteration cap.
        #[arg(long)]
        max_iterations: Option<usize>,
        /// Folder for convergence.svg, trajectory.svg, results.json and log.csv per problem.
        #[arg(long, default_value = "target/ddpkit/compare")]
        out: PathBuf,
    },
    /// Time one iteration (median and min over trials, with its parts) and a full solve.
    Bench {
        /// A built-in problem (pendulum, swingup, panda-reach) or a problem file FILE.toml.
        problem: String,
        /// Solver: ilqr, ddp or ddp-exact.
        #[arg(long, default_value = "ilqr")]
        solver: String,
        /// One-iteration trials.
        #[arg(long, default_value_t = 50)]
        trials: usize,
        /// Full-solve trials.
        #[arg(long, default_value_t = 5)]
        solve_trials: usize,
        /// Threads for the derivative evaluation over knots.
        #[arg(long, default_value_t = 1)]
        threads: usize,
        /// Override the horizon N (for scaling studies).
        #[arg(long)]
        horizon: Option<usize>,
        /// Override the time step dt (e.g. dt = T/N to keep the horizon's duration fixed).
        // A negative value is a value, not a flag: its error is the documented one.
        #[arg(long, allow_negative_numbers = true)]
        dt: Option<f64>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Receding-horizon tracking: the end effector follows a circle under torque limits
    /// (built-in Panda run, or a problem file with an `[mpc]` table); reports solve times per
    /// step and the tracking error, and writes a plot.
    Mpc {
        /// Problem file with an `[mpc]` table; omit for the built-in Panda circle.
        file: Option<PathBuf>,
        /// Solver: ilqr, ddp or ddp-exact.
        #[arg(long, default_value = "ilqr")]
        solver: String,
        /// Override the simulated time (s).
        #[arg(long, allow_negative_numbers = true)]
        duration: Option<f64>,
        /// Print JSON.
        #[arg(long)]
        json: bool,
        /// Folder for the plot.
        #[arg(long, default_value = "target/ddpkit/mpc")]
        out: PathBuf,
    },
    /// Solve a TOML problem file (see docs/problems.md).
    Solve {
        /// The problem file.
        file: PathBuf,
        /// Comma-separated solvers, overriding the file's `solver.solvers`.
        #[arg(long)]
        solvers: Option<String>,
        /// Print one JSON document instead of tables.
        #[arg(long)]
        json: bool,
        /// Write the solution (x, u, gains, cost, status per solver) as JSON to this file.
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

/// Why this CPU cannot run this build, if it cannot: a build with AVX2 and FMA (the
/// workspace's default on x86-64, `.cargo/config.toml`) on a CPU without them would stop with
/// an illegal instruction; this says so at once, with the remedy. The detection reads CPUID;
/// this function and `main` before it use only integer code and fixed messages, since any vector or formatting code of this
/// build may already use the missing instructions (seen under `qemu-x86_64 -cpu Nehalem`: a
/// `Vec` built here stopped the process).
#[inline(never)]
fn missing_cpu_features() -> Option<&'static str> {
    #[cfg(all(
        target_arch = "x86_64",
        any(target_feature = "avx2", target_feature = "fma")
    ))]
    {
        // CPUID itself: `is_x86_feature_detected!` answers `true` at compile time for a
        // feature the build enables. Leaf 1 ECX bit 12 is FMA, leaf 7 EBX bit 5 AVX2 (leaf 7
        // only where leaf 0 reports it), and both need the OS to save the AVX state: OSXSAVE
        // (leaf 1 ECX bit 27) and the SSE and AVX bits of XCR0.
        use std::arch::x86_64::{__cpuid, __cpuid_count, _xgetbv};
        #[allow(unused_unsafe)]
        let (max_leaf, leaf1) = unsafe { (__cpuid(0).eax, __cpuid(1)) };
        // XGETBV only where the OS has enabled it (OSXSAVE), else it faults.
        let xcr0 = if leaf1.ecx & (1 << 27) != 0 {
            unsafe { _xgetbv(0) }
        } else {
            0
        };
        #[allow(unused_unsafe)]
        let leaf7_ebx = if max_leaf >= 7 {
            unsafe { __cpuid_count(7, 0) }.ebx
        } else {
            0
        };
        let (avx2, fma) = avx2_and_fma(max_leaf, leaf1.ecx, leaf7_ebx, xcr0);
        let avx2 = !cfg!(target_feature = "avx2") || avx2;
        let fma = !cfg!(target_feature = "fma") || fma;
        if !(avx2 && fma) {
            return Some(
                "error: this ddpkit was built for x86-64 CPUs with AVX2 and FMA \
                 (.cargo/config.toml), which this CPU (or its operating system) does not \
                 provide: rebuild it with `RUSTFLAGS= cargo build --release` to run on any \
                 x86-64 CPU\n",
            );
        }
    }
    None
}

/// Whether AVX2 and FMA can be used, from CPUID and XCR0: `max_leaf` is leaf 0's EAX,
/// `leaf1_ecx` leaf 1's ECX (bit 12 FMA, bit 27 OSXSAVE), `leaf7_ebx` leaf 7's EBX (bit 5
/// AVX2; only read where `max_leaf ≥ 7`) and `xcr0` the OS's XCR0 (bits 1 and 2: the SSE and
/// AVX state saved; 0 without OSXSAVE). Both need the OS's AVX state. Integer code only (see
/// [`missing_cpu_features`]).
#[inline(always)]
fn avx2_and_fma(max_leaf: u32, leaf1_ecx: u32, leaf7_ebx: u32, xcr0: u64) -> (bool, bool) {
    let os_avx = leaf1_ecx & (1 << 27) != 0 && xcr0 & 0b110 == 0b110;
    let avx2 = os_avx && max_leaf >= 7 && leaf7_ebx & (1 << 5) != 0;
    let fma = os_avx && leaf1_ecx & (1 << 12) != 0;
    (avx2, fma)
}

/// Write to stdout, ignoring a closed pipe (`ddpkit compare | head` must not panic).
fn emit(text: &str) {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    let _ = out.write_all(text.as_bytes()).and_then(|_| out.flush());
}

macro_rules! out {
    ($($t:tt)*) => { emit(&format!($($t)*)) };
}

macro_rules! outln {
    ($($t:tt)*) => { emit(&format!("{}\n", format_args!($($t)*))) };
}

fn main() -> ExitCode {
    // Nothing of the build's own code may run before this check (see `missing_cpu_features`).
    if let Some(message) = missing_cpu_features() {
        use std::io::Write;
        let _ = std::io::stderr().write_all(message.as_bytes());
        return ExitCode::from(2);
    }
    real_main()
}

#[inline(never)]
fn real_main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            let message = ddpkit::error::shortened(
                &ddpkit::error::printable(&e.to_string()),
                ddpkit::error::MAX_MESSAGE_CHARS,
            );
            eprintln!("error: {message}");
            ExitCode::from(2)
        }
    }
}

fn run(cli: Cli) -> Result<u8, Error> {
    match cli.command {
        Command::Compare {
            problem,
            solvers,
            json,
            max_iterations,
            out,
        } => {
            let solvers = SolverKind::parse_list(&solvers)?;
            let mut settings = Settings::default();
            if let Some(m) = max_iterations {
                settings.max_iterations = m;
                // The flag's error, before any problem runs.
                settings.validate().map_err(|e| Error::Field {
                    field: "--max-iterations",
                    message: e.to_string(),
                })?;
            }
            let names: Vec<String> = match problem {
                Some(p) => vec![p],
                None => BUILTIN_PROBLEMS.iter().map(|s| s.to_string()).collect(),
            };
            // Each problem's outputs go to `out/<problem>/`.
            for name in &names {
                plots::check_out_folder(&out.join(name))?;
            }
            let progress = Progress::new((names.len() * solvers.len()) as u64);
            let mut comparisons = Vec::new();
            for name in &names {
                let c = harness::compare_builtin(name, &solvers, &settings, |p, s| {
                    progress.step(&format!("{p} / {}", s.name()))
                })?;
                progress.finish_problem(&c);
                let folder = plots::write_all(&out, &c)?;
                if !json {
                    progress.println(&c.tables());
                    progress.println(&format!(
                        "wrote {}/{{convergence.svg, trajectory.svg, results.json, log.csv}}\n",
                        folder.display()
                    ));
                }
                comparisons.push(c);
            }
            progress.done();
            if json {
                if comparisons.len() == 1 {
                    outln!("{}", to_json(&comparisons[0])?);
                } else {
                    outln!("{}", to_json(&comparisons)?);
                }
            } else if comparisons.len() > 1 {
                outln!("== summary ==");
                out!("{}", harness::summary_table(&comparisons));
            }
            Ok(harness::exit_code(&comparisons) as u8)
        }
        Command::Bench {
            problem,
            solver,
            trials,
            solve_trials,
            threads,
            horizon,
            dt,
            json,
        } => {
            let r = bench::run_request(&bench::BenchRequest {
                problem,
                solver: SolverKind::parse(&solver)?,
                trials,
                solve_trials,
                threads,
                horizon,
                dt,
            })?;
            if json {
                outln!("{}", to_json(&r)?);
            } else {
                outln!("{}", r.describe());
            }
            Ok(u8::from(!r.converged))
        }
        Command::Mpc {
            file,
            solver,
            duration,
            json,
            out,
        } => {
            let mut spec = CircleTracking::panda();
            if let Some(f) = &file {
                let pf = ProblemFile::load(f)?;
                let m = pf.mpc.ok_or_else(|| Error::ProblemFile {
                    path: f.clone(),
                    message: "no [mpc] table (center, radius, frequency, duration)".into(),
                })?;
                spec.reach = pf.spec;
                spec.center = m.center;
                spec.radius = m.radius;
                spec.frequency = m.frequency;
                spec.duration = m.duration;
                spec.iterations_per_step = m.iterations_per_step;
                spec.settings = pf.settings;
                spec.ddp = pf.ddp;
            }
            spec.solver = SolverKind::parse(&solver)?;
            plots::check_out_folder(&out)?;
            if let Some(d) = duration {
                if !(d.is_finite() && d > 0.0) {
                    return Err(Error::Field {
                        field: "--duration",
                        message: format!(
                            "{} is not a positive time",
                            ddpkit_ocp::setting_number(d)
                        ),
                    });
                }
                spec.duration = d;
            }
            // The file is named, with `--duration` when the flag changed its run; the run's
            // length is then the flag's own error.
            // A progress bar on a terminal (a long run says how long it will take).
            let bar = std::io::stderr().is_terminal().then(|| {
                let b = ProgressBar::new(0);
                if let Ok(style) = ProgressStyle::with_template(
                    "{bar:30} {pos}/{len} control steps  [{elapsed} of about {duration}]",
                ) {
                    b.set_style(style);
                }
                b
            });
            let mut progress = |done: usize, steps: usize| {
                if let Some(b) = &bar {
                    b.set_length(steps as u64);
                    b.set_position(done as u64);
                }
            };
            let run = tracking::run_with_progress(&spec, &mut progress);
            if let Some(b) = &bar {
                b.finish_and_clear();
            }
            let r = run.map_err(|e| match (e, &file, duration) {
                // The run's length set by the flag: the flag's error, named as the flag.
                (
                    Error::Field {
                        field: "mpc.duration",
                        message,
                    },
                    _,
                    Some(_),
                ) => Error::Field {
                    field: "--duration",
                    message,
                },
                (e, Some(f), Some(d)) => e.in_file_with(
                    f,
                    &[format!("--duration {}", ddpkit_ocp::setting_number(d))],
                ),
                (e, Some(f), None) => e.in_file(f),
                (e, None, _) => e,
            })?;
            let plot = plots::tracking_svg(&out, &format!("mpc_{}.svg", r.solver), &r)?;
            if json {
                outln!("{}", to_json(&r)?);
            } else {
                outln!(
                    "{}: {} steps at {} ms; solve per step median {:.2} ms, worst {:.2} ms; tracking error RMS {} ({}); max |u|/limit {:.3}; outside the URDF limits by at most {:.2e} (position), {:.2e} (speed)\nplot: {}",
                    r.solver,
                    r.steps,
                    ddpkit_ocp::setting_number(r.period_ms),
                    r.solve_ms_median,
                    r.solve_ms_max,
                    Millimetres(r.error_rms),
                    match (r.error_rms_after_1s, r.error_max_after_1s) {
                        (Some(rms), Some(max)) => format!(
                            "after 1 s: RMS {}, max {}",
                            Millimetres(rms),
                            Millimetres(max)
                        ),
                        _ => "the run is shorter than 1 s: no figures after it".into(),
                    },
                    r.max_torque_ratio,
                    r.max_position_excess,
                    r.max_speed_excess,
                    plot.display()
                );
                if r.failed_solves > 0 {
                    outln!(
                        "{} of {} window solves ended in regularization-limit or numerical-failure",
                        r.failed_solves,
                        r.steps + usize::from(r.diverged_at_step.is_some())
                    );
                }
                if r.stalled_solves > 0 {
                    outln!(
                        "{} of {} window solves accepted no step: their first control was the previous window's",
                        r.stalled_solves,
                        r.steps + usize::from(r.diverged_at_step.is_some())
                    );
                }
                if let Some(k) = r.diverged_at_step {
                    outln!(
                        "the simulated state is not finite after control step {k} (t = {} s): the run stopped there",
                        ddpkit::tracking::Seconds((k + 1) as f64 * r.period_ms * 1e-3)
                    );
                }
            }
            // 1 when a window solve failed or the plant diverged, as for `solve`'s statuses.
            Ok(u8::from(
                r.failed_solves > 0 || r.diverged_at_step.is_some(),
            ))
        }
        Command::Solve {
            file,
            solvers,
            json,
            out,
        } => {
            let pf = ProblemFile::load(&file)?;
            let solvers = match solvers {
                Some(s) => SolverKind::parse_list(&s)?,
                None => pf.solvers.clone(),
            };
            if let Some(out) = &out {
                plots::check_out_file(out)?;
            }
            let name = file
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "problem".into());
            let c = harness::compare_reach_with(
                &name,
                &pf.spec,
                &solvers,
                &pf.settings,
                pf.ddp,
                |_, _| {},
            );
            let c = c.map_err(|e| e.in_file(&file))?;
            if json {
                outln!("{}", to_json(&c)?);
            } else {
                out!("{}", c.tables());
            }
            if let Some(out) = out {
                write_solution(&out, &c)?;
            }
            Ok(harness::exit_code(&[c]) as u8)
        }
    }
}

fn to_json<T: Serialize>(v: &T) -> Result<String, Error> {
    serde_json::to_string_pretty(v).map_err(|e| Error::Field {
        field: "json",
        message: e.to_string(),
    })
}

#[derive(Serialize)]
struct SolutionOut<'a> {
    name: &'a str,
    status: &'a str,
    converged: bool,
    iterations: usize,
    cost: f64,
    xs: &'a [Vec<f64>],
    us: &'a [Vec<f64>],
    k: &'a [Vec<f64>],
    /// Feedback gains K_k, row-major nu × nx.
    gains: Vec<Vec<Vec<f64>>>,
}

fn write_solution(path: &PathBuf, c: &Comparison) -> Result<(), Error> {
    let sols: Vec<SolutionOut<'_>> = c
        .solvers
        .iter()
        .map(|r| SolutionOut {
            name: r.name,
            status: r.status,
            converged: r.converged,
            iterations: r.iterations,
            cost: r.cost,
            xs: &r.solution.xs,
            us: &r.solution.us,
            k: &r.solution.k,
            gains: r
                .solution
                .gains
                .iter()
                .map(|g| {
                    (0..g.nrows())
                        .map(|i| (0..g.ncols()).map(|j| g[(i, j)]).collect())
                        .collect()
                })
                .collect(),
        })
        .collect();
    let text = to_json(&serde_json::json!({ "problem": c.problem, "solutions": sols }))?;
    std::fs::write(path, text).map_err(|e| Error::Output {
        path: path.clone(),
        message: e.to_string(),
    })
}

/// A progress bar on a terminal, plain lines on stderr otherwise.
struct Progress {
    bar: Option<ProgressBar>,
}

impl Progress {
    fn new(total: u64) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let b = ProgressBar::new(total);
            if let Ok(style) =
                ProgressStyle::with_template("{bar:30} {pos}/{len} solves  {msg}  [{elapsed}]")
            {
                b.set_style(style);
            }
            b
        });
        Self { bar }
    }
    fn step(&self, what: &str) {
        match &self.bar {
            Some(b) => {
                b.set_message(what.to_string());
            }
            None => eprintln!("solving {what} ..."),
        }
    }
    fn finish_problem(&self, c: &Comparison) {
        if let Some(b) = &self.bar {
            b.inc(c.solvers.len() as u64);
        }
    }
    fn println(&self, text: &str) {
        match &self.bar {
            Some(b) => b.suspend(|| out!("{text}")),
            None => out!("{text}"),
        }
    }
    fn done(&self) {
        if let Some(b) = &self.bar {
            b.finish_and_clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::avx2_and_fma;

    /// CPUID and XCR0 (leaf 0's EAX, leaf 1's ECX, leaf 7's EBX, XCR0) as in CPUID dumps of a
    /// Core i7-920, i7-2600 and i7-4770 (the bits that decide are named at each), and as read
    /// off this project's Zen 4 machine. The CPUID reading itself was checked by hand under
    /// qemu-user (`qemu-x86_64 -cpu Nehalem` exits with 2 and the message; README).
    #[test]
    fn cpu_features_from_cpuid() {
        // Nehalem (Core i7 920; qemu `-cpu Nehalem`): no AVX, FMA, XSAVE or leaf-7 features.
        assert_eq!(avx2_and_fma(0xb, 0x0098_e3bd, 0, 0), (false, false));
        // Sandy Bridge: AVX and OSXSAVE, XCR0 = 7, but neither FMA nor AVX2.
        assert_eq!(
            avx2_and_fma(0xd, 0x1fba_e3ff, 0x0000_0000, 7),
            (false, false)
        );
        // Haswell: FMA (ECX bit 12), OSXSAVE, AVX2 (leaf 7 EBX bit 5), XCR0 = 7.
        let haswell = (0xd, 0x7ffa_fbff, 0x0000_27ab);
        assert_eq!(
            avx2_and_fma(haswell.0, haswell.1, haswell.2, 7),
            (true, true)
        );
        // The same CPU under an OS that does not save the AVX state (XCR0 = 3: x87 and SSE
        // only), or that has not enabled XSAVE (no OSXSAVE bit, XCR0 not readable: 0).
        assert_eq!(
            avx2_and_fma(haswell.0, haswell.1, haswell.2, 3),
            (false, false)
        );
        let no_osxsave = haswell.1 & !(1 << 27);
        assert_eq!(
            avx2_and_fma(haswell.0, no_osxsave, haswell.2, 0),
            (false, false)
        );
        // A leaf 7 that the CPU does not report (max leaf 6) is not read, whatever it holds.
        assert_eq!(avx2_and_fma(6, haswell.1, haswell.2, 7), (false, true));
        // AMD EPYC Zen 4 (read off the benchmark machine of session 16, in its VM): AVX-512
        // and its XCR0 bits besides.
        assert_eq!(
            avx2_and_fma(0x1c, 0xfffa_3203, 0xf1bf_07ab, 0xe7),
            (true, true)
        );
    }
}
