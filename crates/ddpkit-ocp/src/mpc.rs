//! A receding-horizon (MPC) driver over any solver: at each control step, solve from the
//! measured state with the previous solution shifted by one knot as the warm start, a few
//! iterations per step, and return the first control and the local feedback policy.

use crate::error::{check_finite, check_len, ProblemError};
use crate::result::{IterationRecord, SolveResult, Status};
use crate::solver::{log_capacity, on_pool, Curvature, Solver};
use ddpkit_ad::{Cost, Dynamics};
use ddpkit_linalg::Mat;
use std::time::Duration;

/// The outcome of one MPC step.
#[derive(Debug, Clone)]
pub struct MpcStep {
    /// The control to apply now, `ū_0`.
    pub u: Vec<f64>,
    /// The nominal initial state of the solved window (the measured state).
    pub x_nominal: Vec<f64>,
    /// The feedback gain `K_0` of the window's first knot: between solves apply
    /// `u = ū_0 + K_0 (x − x̄_0)` ([`MpcStep::policy`]).
    pub gain: Mat<f64>,
    /// The control bounds at the window's first knot (`−∞` and `+∞` without bounds), which
    /// [`MpcStep::policy`] clamps to, as the solver's forward pass does.
    pub u_lower: Vec<f64>,
    /// See [`u_lower`](MpcStep::u_lower).
    pub u_upper: Vec<f64>,
    /// Solver status of the window (usually the iteration limit: MPC runs few iterations).
    pub status: Status,
    /// Iterations used.
    pub iterations: usize,
    /// Line-search steps the window's solve accepted. 0 after at least one iteration means
    /// that no step was accepted: `u` is then the warm start's, the previous window's
    /// solution shifted by one knot.
    pub accepted: usize,
    /// Cost of the window's trajectory.
    pub cost: f64,
    /// Wall time of the solve.
    pub solve_time: Duration,
}

impl MpcStep {
    /// The local policy `u = clamp(ū_0 + K_0 (x − x̄_0), u_lower, u_upper)`, written into `u`
    /// (no allocation: it may run at a higher rate than the solves). The clamp keeps it in
    /// the box away from `x̄_0`, where the feedback of the free controls can leave it, as
    /// the solver's forward pass does. Errors: `x` not of length `nx` or not finite, `u` not
    /// of length `nu` (`u` is then left as it was).
    pub fn policy(&self, x: &[f64], u: &mut [f64]) -> Result<(), ProblemError> {
        check_len("policy state x", x, self.x_nominal.len())?;
        check_finite("policy state x", x)?;
        check_len("policy control u", u, self.u.len())?;
        for (i, ui) in u.iter_mut().enumerate() {
            let v = self.u[i]
                + (0..x.len())
                    .map(|j| self.gain[(i, j)] * (x[j] - self.x_nominal[j]))
                    .sum::<f64>();
            // `max` then `min`, not `f64::clamp`: the bounds are valid (lower ≤ upper), and
            // a policy never panics; a NaN (from a non-finite gain) stays NaN, not a bound.
            *ui = if v.is_nan() {
                v
            } else {
                v.max(self.u_lower[i]).min(self.u_upper[i])
            };
        }
        Ok(())
    }
}

/// Receding-horizon driver. The window is the solver's problem (horizon N); step `s` passes
/// knot indices `s + k` to the costs, so time-indexed references move with the window. Control
/// bounds do not: they are the problem's, indexed by the window's own knot `k` (per-knot
/// bounds describe the window, e.g. tighter limits towards its end, not the run's timeline).
pub struct Mpc<'p, D: Dynamics, C: Cost, CT: Cost, S: Curvature<D>> {
    solver: Solver<'p, D, C, CT, S>,
    warm: Vec<Vec<f64>>,
    step: usize,
    /// The window's solution, refilled in place every step.
    result: SolveResult,
    /// The step handed out, refilled in place (`None` before the first step).
    last: Option<MpcStep>,
}

impl<'p, D: Dynamics, C: Cost, CT: Cost, S: Curvature<D>> Mpc<'p, D, C, CT, S> {
    /// Start from a solver (its settings' `max_iterations` is the per-step iteration budget)
    /// and the initial control guess of the first window.
    pub fn new(solver: Solver<'p, D, C, CT, S>, us_init: Vec<Vec<f64>>) -> Self {
        // The result's log at the solver's own log capacity from the start: sized by the
        // first window instead, it reallocated in a later window that logged more records.
        let mut result = SolveResult::empty();
        result
            .log
            .reserve(log_capacity(solver.settings().max_iterations));
        Self {
            solver,
            warm: us_init,
            step: 0,
            result,
            last: None,
        }
    }

    /// Run `f` (a control loop calling [`step`](Self::step)) on one of the solver's pool
    /// threads ([`Solver::in_pool`]): with `threads > 1` the steps inside then allocate nothing
    /// either, as with one thread. With one thread it just calls `f`.
    pub fn in_pool<R: Send>(&mut self, f: impl FnOnce(&mut Self) -> R + Send) -> R {
        on_pool(self.solver.pool(), || f(self))
    }

    /// The step index (number of [`step`](Self::step) calls so far).
    pub fn time_step(&self) -> usize {
        self.step
    }

    /// Solve the window starting at the measured state `x`, then shift the solution by one
    /// knot (the last control repeated) as the next warm start.
    ///
    /// The step is returned by reference into storage the driver keeps: after the first step
    /// (which allocates it), a step allocates nothing with one thread, and with
    /// `Settings::threads > 1` inside [`in_pool`](Self::in_pool) (`tests/allocations.rs`).
    /// Clone it to keep it past the next step.
    pub fn step(&mut self, x: &[f64]) -> Result<&MpcStep, ProblemError> {
        // The offset first: a failing call leaves the solver as it was.
        self.solver.set_knot_offset(self.step)?;
        self.solver.set_initial_state(x)?;
        self.solver
            .solve_into(&self.warm, &mut |_: &IterationRecord| {}, &mut self.result)?;
        let r = &self.result;
        let n = self.warm.len();
        for k in 0..n {
            let src = &r.us[(k + 1).min(n - 1)];
            self.warm[k].copy_from_slice(src);
        }
        self.step += 1;
        if let Some(out) = &mut self.last {
            out.u.copy_from_slice(&r.us[0]);
            out.x_nominal.copy_from_slice(&r.xs[0]);
            out.gain.copy_from(&r.gains[0]);
        }
        let bounds = self.solver.problem().control_bounds();
        let out = self.last.get_or_insert_with(|| {
            let nu = r.us[0].len();
            let (lower, upper) = match bounds {
                Some(b) => (b.lower(0).to_vec(), b.upper(0).to_vec()),
                None => (vec![f64::NEG_INFINITY; nu], vec![f64::INFINITY; nu]),
            };
            MpcStep {
                u: r.us[0].clone(),
                x_nominal: r.xs[0].clone(),
                gain: r.gains[0].clone(),
                u_lower: lower,
                u_upper: upper,
                status: r.status,
                iterations: r.iterations,
                accepted: 0,
                cost: r.cost,
                solve_time: r.solve_time,
            }
        });
        out.status = r.status;
        out.iterations = r.iterations;
        out.accepted = r.log.iter().filter(|it| it.accepted).count();
        out.cost = r.cost;
        out.solve_time = r.solve_time;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn policy_is_feedforward_plus_feedback() {
        let step = MpcStep {
            u: vec![1.0, -2.0],
            x_nominal: vec![0.5, 0.0, 1.0],
            gain: Mat::from_fn(2, 3, |i, j| (i * 3 + j) as f64),
            u_lower: vec![f64::NEG_INFINITY; 2],
            u_upper: vec![f64::INFINITY; 2],
            status: Status::IterationLimit,
            iterations: 1,
            accepted: 1,
            cost: 0.0,
            solve_time: Duration::ZERO,
        };
        let mut u = [0.0; 2];
        step.policy(&[1.5, 2.0, 0.0], &mut u).unwrap(); // dx = (1, 2, −1)
        assert_eq!(u, [1.0 + (0.0 + 2.0 - 2.0), -2.0 + (3.0 + 8.0 - 5.0)]);
        // With bounds the same policy is clamped into them: (1, 4) into [−1, 2] × [−3, 3].
        let bounded = MpcStep {
            u_lower: vec![-1.0, -3.0],
            u_upper: vec![2.0, 3.0],
            ..step.clone()
        };
        let mut ub = [0.0; 2];
        bounded.policy(&[1.5, 2.0, 0.0], &mut ub).unwrap();
        assert_eq!(ub, [1.0, 3.0]);
        bounded.policy(&[-10.0, 0.0, 0.0], &mut ub).unwrap(); // dx = (−10.5, 0, −1)
                                                              // (1 − 2, −2 − 31.5 − 5) = (−1, −38.5): the first at its lower bound, the second clamped.
        assert_eq!(ub, [-1.0, -3.0]);
        // Wrong lengths and non-finite states are errors, and leave u alone.
        let before = u;
        for (x, n_u, want) in [
            (&[1.5, 2.0][..], 2, ("policy state x", 3, 2)),
            (&[1.5, 2.0, 0.0, 1.0][..], 2, ("policy state x", 3, 4)),
            (&[1.5, 2.0, 0.0][..], 3, ("policy control u", 2, 3)),
        ] {
            let mut u3 = [0.0; 3];
            let target = if n_u == 2 { &mut u[..] } else { &mut u3[..] };
            match step.policy(x, target) {
                Err(ProblemError::Dimension {
                    what,
                    expected,
                    got,
                }) => assert_eq!((what.as_str(), expected, got), want),
                other => panic!("{x:?}: {other:?}"),
            }
        }
        assert!(matches!(
            step.policy(&[1.5, f64::NAN, 0.0], &mut u),
            Err(ProblemError::NonFinite { index: 1, .. })
        ));
        assert_eq!(u, before);
    }
}
