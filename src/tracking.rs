//! Receding-horizon tracking of a moving end-effector target with torque limits: the Panda
//! following a circle, solved by iLQR or DDP in an MPC loop at the control rate.

use crate::harness::{DdpTuning, SolverKind};
use crate::problems::torque_bounds;
use crate::problems::ReachSpec;
use crate::Error;
use ddpkit_ad::Dynamics;
use ddpkit_ocp::{Mpc, Problem, Settings, Status};
use ddpkit_rbd::ocp::{ReachCost, ReachWeights};
use ddpkit_rbd::{forward_kinematics, frame_placement, gravity_torque};
use serde::Serialize;

/// A circle-tracking MPC run.
#[derive(Debug, Clone)]
pub struct CircleTracking {
    /// Arm, frame, q0, integrator and `dt` (= the control period), torque limits. Its weights
    /// are the tracking weights: running `dt·(w_goal/2 ‖p − p*(t)‖² + w_x/2 ‖x − x0‖² +
    /// w_u/2 ‖u − g(q0)‖²)`, terminal `w_term/2 ‖p − p*(t_N)‖²`.
    pub reach: ReachSpec,
    /// Circle centre.
    pub center: [f64; 3],
    /// Circle radius (m) (in the horizontal x–y plane).
    pub radius: f64,
    /// Revolutions per second.
    pub frequency: f64,
    /// Simulated time (s).
    pub duration: f64,
    /// Solver iterations per control step.
    pub iterations_per_step: usize,
    /// `ilqr`, `ddp` or `ddp-exact`.
    pub solver: SolverKind,
    /// The window solver's settings; `max_iterations` is replaced by `iterations_per_step`
    /// and the final gradient evaluation is off (default `Settings::default()`).
    pub settings: Settings,
    /// DDP's τ and second-order path (default [`DdpTuning::default`]).
    pub ddp: DdpTuning,
}

impl CircleTracking {
    /// The Panda following a circle of radius 5 cm (10 cm across) at 0.5 Hz for 5 s at 100 Hz,
    /// a 0.3 s window (N = 30), 2 iterations per step, torque limits from the URDF.
    pub fn panda() -> Self {
        let mut reach = ReachSpec::panda();
        reach.horizon = 30;
        reach.w_goal = 1e5;
        reach.w_state = 1.0;
        reach.w_control = 0.01;
        reach.w_terminal = 1000.0;
        reach.torque_limits = Some(reach.model.effort_limits().to_vec());
        Self {
            reach,
            center: [0.45, 0.0, 0.45],
            radius: 0.05,
            frequency: 0.5,
            duration: 5.0,
            iterations_per_step: 2,
            solver: SolverKind::Ilqr,
            settings: Settings::default(),
            ddp: DdpTuning::default(),
        }
    }

    /// The target at time `t`: `c + r (cos 2πft, sin 2πft, 0)`.
    pub fn target(&self, t: f64) -> [f64; 3] {
        let w = 2.0 * std::f64::consts::PI * self.frequency;
        [
            self.center[0] + self.radius * (w * t).cos(),
            self.center[1] + self.radius * (w * t).sin(),
            self.center[2],
        ]
    }
}

/// What a tracking run reports.
#[derive(Debug, Clone, Serialize)]
pub struct TrackingReport {
    /// Solver.
    pub solver: &'static str,
    /// Control steps simulated: `round(duration / dt)`, or fewer when the simulated state
    /// diverged ([`diverged_at_step`](TrackingReport::diverged_at_step)).
    pub steps: usize,
    /// Window solves that ended in `regularization-limit` or `numerical-failure` (their first
    /// control, the nominal's, was applied all the same). Iteration limits are the normal
    /// end of an MPC window's solve and are not counted.
    pub failed_solves: usize,
    /// Window solves that ran at least one iteration and accepted no step (every line search
    /// rejected): the applied control was the previous window's solution, shifted by one
    /// knot. Not a failure (nothing non-finite, and λ still below `lambda_max`), but the
    /// window did not improve on its warm start.
    pub stalled_solves: usize,
    /// The control step after which the simulated plant's state was no longer finite (the run
    /// stops there; the path figures cover the states before it, the solve times and
    /// `max_torque_ratio` the steps through it), or `None`.
    pub diverged_at_step: Option<usize>,
    /// Control period (ms).
    pub period_ms: f64,
    /// Median solve time per step (ms).
    pub solve_ms_median: f64,
    /// Worst solve time per step (ms).
    pub solve_ms_max: f64,
    /// RMS end-effector tracking error over the whole run (m).
    pub error_rms: f64,
    /// RMS tracking error after the first second (the approach transient) (m); `None` when
    /// the run (or the part of it before a divergence) is shorter than 1 s.
    pub error_rms_after_1s: Option<f64>,
    /// Largest tracking error after the first second (m); `None` as for
    /// [`error_rms_after_1s`](Self::error_rms_after_1s).
    pub error_max_after_1s: Option<f64>,
    /// Largest `|u_i| / limit_i` applied (≤ 1 with limits).
    pub max_torque_ratio: f64,
    /// Largest distance of a joint of the executed path outside its URDF position limits
    /// (rad or m; 0 inside).
    pub max_position_excess: f64,
    /// Largest excess of a joint speed of the executed path over its URDF velocity limit
    /// (0 inside; joints whose limit is not > 0, such as a continuous joint without a
    /// `<limit>` element, have none).
    pub max_speed_excess: f64,
    /// End-effector positions `p(q_t)`, t = 0 … steps.
    #[serde(skip)]
    pub ee_path: Vec<[f64; 3]>,
    /// Targets `p*(t)`, t = 0 … steps.
    #[serde(skip)]
    pub targets: Vec<[f64; 3]>,
}

/// A length in metres as the reports print it: in millimetres with two decimals up to 1000 km,
/// in metres in scientific notation beyond (a target circle of radius 1e200 m printed a
/// 200-digit number of millimetres before session 23; not-finite values as `NaN mm`, `inf mm`).
pub struct Millimetres(pub f64);

impl std::fmt::Display for Millimetres {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.0.abs() < 1e6 || !self.0.is_finite() {
            write!(f, "{:.2} mm", 1e3 * self.0)
        } else {
            write!(f, "{:.3e} m", self.0)
        }
    }
}

/// A time in seconds with three decimals, in scientific notation from 10⁹ s on.
pub struct Seconds(pub f64);

impl std::fmt::Display for Seconds {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.0.abs() < 1e9 || !self.0.is_finite() {
            write!(f, "{:.3}", self.0)
        } else {
            write!(f, "{:.3e}", self.0)
        }
    }
}

/// The most control steps [`run`] takes (`duration / dt`): the run keeps a target, an
/// end-effector position and a solve time per step, so an unbounded count would only end in
/// an allocation failure. 10⁶ steps are 10⁴ s of control at dt = 0.01 s.
pub const MAX_STEPS: usize = 1_000_000;

/// Run the MPC loop: plant = the same discrete arm dynamics, state measured exactly.
///
/// Errors name the field, in this order: a horizon outside [`ddpkit_ocp::check_horizon`]'s
/// range, a time step that is not a finite positive number (`dt`, from the integrator's
/// check), a window solver whose workspace exceeds `Settings::max_workspace_bytes`
/// (`ProblemError::WorkspaceTooLarge`; [`crate::harness::check_reach_workspaces`]), a
/// `duration / dt` of zero or more than [`MAX_STEPS`] steps, a circle whose targets are not
/// finite.
pub fn run(spec: &CircleTracking) -> Result<TrackingReport, Error> {
    run_with_progress(spec, &mut |_, _| {})
}

/// [`run`], calling `progress(done, steps)` after each control step (`ddpkit mpc` draws a
/// progress bar with it on a terminal). The call comes from the thread that runs the loop:
/// with `threads > 1`, a thread of the solver's pool.
pub fn run_with_progress(
    spec: &CircleTracking,
    progress: &mut (dyn FnMut(usize, usize) + Send),
) -> Result<TrackingReport, Error> {
    let r = &spec.reach;
    let model = &r.model;
    let nq = model.nq();
    let dt = r.dt;
    // The window solver's settings: the file's, with its own iteration budget.
    let settings = spec
        .settings
        .clone()
        .with_max_iterations(spec.iterations_per_step)
        .with_final_gradient(false);
    // The horizon, the time step and the solver's workspace first: they size what follows
    // (with the settings the run uses: the log's capacity follows `max_iterations`).
    let dynamics =
        crate::harness::check_reach_workspaces(r, &[spec.solver], &settings, spec.ddp, 1)?;
    let n = r.horizon;
    let ratio = (spec.duration / dt).round();
    if !(1.0..=MAX_STEPS as f64).contains(&ratio) {
        return Err(Error::Field {
            field: "mpc.duration",
            message: format!(
                "duration {} s at dt = {} s is {} steps: expected 1 to {MAX_STEPS}",
                ddpkit_ocp::setting_number(spec.duration),
                ddpkit_ocp::setting_number(dt),
                ddpkit_ocp::setting_number(ratio)
            ),
        });
    }
    let steps = ratio as usize;
    if spec.iterations_per_step == 0 {
        return Err(Error::Field {
            field: "mpc.iterations_per_step",
            message: "0: expected at least 1".into(),
        });
    }
    let targets: Vec<[f64; 3]> = (0..=steps + n)
        .map(|k| spec.target(k as f64 * dt))
        .collect();
    if let Some(k) = targets
        .iter()
        .position(|p| p.iter().any(|c| !c.is_finite()))
    {
        return Err(Error::Field {
            field: "mpc",
            message: format!(
                "the circle's target at t = {:?} s is {:?}: expected finite numbers \
                 (center {:?}, radius {:?}, frequency {:?})",
                k as f64 * dt,
                targets[k],
                spec.center,
                spec.radius,
                spec.frequency
            ),
        });
    }
    let mut x0 = r.q0.clone();
    x0.extend_from_slice(&r.v0);
    let mut data = model.create_data::<f64>();
    let g0 = gravity_torque(model, &mut data, &r.q0)?.to_vec();
    let w = |goal, state, control| ReachWeights {
        goal,
        state,
        control,
    };
    let running = ReachCost::new(
        model,
        &r.frame,
        targets[0],
        w(r.w_goal, r.w_state, r.w_control),
        x0.clone(),
        Some(g0.clone()),
        dt,
    )?
    .with_target_schedule(targets.clone())?
    .with_position_limits(r.w_position_limits)?
    .with_velocity_limits(r.w_velocity_limits)?;
    let terminal = ReachCost::new(
        model,
        &r.frame,
        targets[0],
        w(r.w_terminal, 0.0, 0.0),
        x0.clone(),
        None,
        1.0,
    )?
    .with_target_schedule(targets.clone())?
    .with_position_limits(r.w_position_limits)?
    .with_velocity_limits(r.w_velocity_limits)?;
    let mut problem = Problem::new(dynamics, running, terminal, x0.clone(), n)?;
    let limits = r.torque_limits.clone();
    if let Some(lim) = &limits {
        problem = problem.with_control_bounds(torque_bounds(lim, nq, n)?)?;
    }
    let us0 = vec![g0; n];
    let frame = model.frame_id(&r.frame)?;
    let mut ee = |q: &[f64]| -> Result<[f64; 3], Error> {
        forward_kinematics(model, &mut data, q)?;
        let (_, p) = frame_placement(model, &data, frame)?;
        Ok([p[0], p[1], p[2]])
    };
    let mut plant = problem.dynamics().create_data::<f64>();
    let mut x = x0.clone();
    let mut xn = x.clone();
    let mut solve_ms = Vec::with_capacity(steps);
    let mut path = Vec::with_capacity(steps + 1);
    path.push(ee(&x[..nq])?);
    let mut max_ratio = 0.0_f64;
    let (q_lo, q_hi, v_lim) = (
        model.lower_limits(),
        model.upper_limits(),
        model.velocity_limits(),
    );
    let excess = |x: &[f64]| -> (f64, f64) {
        (0..nq).fold((0.0_f64, 0.0_f64), |(p, v), i| {
            (
                // Distance outside [lower, upper] (the URDF loader rejects lower > upper,
                // `RbdError::InvalidJointLimit`).
                p.max(q_lo[i] - x[i]).max(x[i] - q_hi[i]),
                // A limit that is not > 0 is none: a continuous joint without a `<limit>`
                // element loads with +∞, and a written `velocity="0"` is taken as none too
                // (the velocity-limit penalty refuses a limit ≤ 0 and leaves a joint with +∞
                // unpenalized).
                if v_lim[i] > 0.0 {
                    v.max(x[nq + i].abs() - v_lim[i])
                } else {
                    v
                },
            )
        })
    };
    let (mut max_pos, mut max_speed) = excess(&x);
    let mut failed_solves = 0;
    let mut stalled_solves = 0;
    let mut diverged_at_step = None;
    macro_rules! run_loop {
        ($mpc:expr) => {{
            let mut mpc = $mpc;
            // The whole loop on a pool thread (with `threads > 1`): the steps then hand
            // nothing to the pool (`Mpc::in_pool`).
            mpc.in_pool(|mpc| -> Result<(), Error> {
                for step in 0..steps {
                    let s = mpc.step(&x)?;
                    solve_ms.push(s.solve_time.as_secs_f64() * 1e3);
                    if matches!(
                        s.status,
                        Status::RegularizationLimit | Status::NumericalFailure { .. }
                    ) {
                        failed_solves += 1;
                    } else if s.iterations > 0 && s.accepted == 0 {
                        stalled_solves += 1;
                    }
                    if let Some(lim) = &limits {
                        for (ui, li) in s.u.iter().zip(lim) {
                            max_ratio = max_ratio.max(ui.abs() / li);
                        }
                    }
                    problem.dynamics().step(&mut plant, &x, &s.u, &mut xn);
                    if xn.iter().any(|v| !v.is_finite()) {
                        // The plant blew up (e.g. semi-implicit Euler at a large dt on a fast
                        // arm): stop, and report the steps before.
                        diverged_at_step = Some(step);
                        break;
                    }
                    std::mem::swap(&mut x, &mut xn);
                    path.push(ee(&x[..nq])?);
                    let (p, v) = excess(&x);
                    (max_pos, max_speed) = (max_pos.max(p), max_speed.max(v));
                    progress(step + 1, steps);
                }
                Ok(())
            })?
        }};
    }
    match spec.solver.ddp_options_with(spec.ddp) {
        None => run_loop!(Mpc::new(ddpkit_ilqr::ilqr(&problem, settings)?, us0)),
        Some(opts) => run_loop!(Mpc::new(ddpkit_ddp::ddp(&problem, settings, opts)?, us0)),
    }
    // Distances and their RMS without overflowing squares (a target circle of radius 1e308
    // gave an RMS of inf): `hypot`, and the RMS scaled by the largest error.
    let errors: Vec<f64> = path
        .iter()
        .zip(&targets)
        .map(|(p, t)| (p[0] - t[0]).hypot(p[1] - t[1]).hypot(p[2] - t[2]))
        .collect();
    let rms = |e: &[f64]| {
        if e.iter().any(|v| v.is_nan()) {
            return f64::NAN;
        }
        let scale = e.iter().copied().fold(0.0, f64::max);
        if scale == 0.0 || !scale.is_finite() {
            return scale;
        }
        let mean = e.iter().map(|v| (v / scale).powi(2)).sum::<f64>() / e.len().max(1) as f64;
        scale * mean.sqrt()
    };
    // Control steps t with t·dt ≥ 1 s, when the run gets there (e_t for t = 0 … steps): the
    // first is ⌈1/dt⌉ (less a relative rounding margin, so that dt = 0.01 gives 100), not
    // round(1/dt), which started at 0.99 s for dt = 0.03 and at t = 0 for dt > 2 s; at least 1
    // (an absolute margin of 1e-9 gave t = 0 for dt > 1e9 s, session 22).
    let settled = errors
        .get(((1.0 / dt) * (1.0 - 1e-12)).ceil().max(1.0) as usize..)
        .filter(|e| !e.is_empty());
    let mut sorted = solve_ms.clone();
    let median = crate::bench::median(&mut sorted);
    // The steps simulated: one path point per step after the initial one.
    let steps = path.len() - 1;
    Ok(TrackingReport {
        solver: spec.solver.name(),
        steps,
        failed_solves,
        stalled_solves,
        diverged_at_step,
        period_ms: dt * 1e3,
        solve_ms_median: median,
        solve_ms_max: solve_ms.iter().copied().fold(0.0, f64::max),
        error_rms: rms(&errors),
        error_rms_after_1s: settled.map(rms),
        error_max_after_1s: settled.map(|e| e.iter().copied().fold(0.0, f64::max)),
        max_torque_ratio: max_ratio,
        max_position_excess: max_pos,
        max_speed_excess: max_speed.max(0.0),
        ee_path: path,
        targets: targets[..=steps].to_vec(),
    })
}
