//! Reaching problems for URDF arms, and the built-in 7-DOF Panda reach.

use crate::problems::BuiltProblem;
use crate::Error;
use ddpkit_ad::{Discretized, Integrator};
use ddpkit_ocp::{ControlBounds, Problem};
use ddpkit_rbd::ocp::{ArmDynamics, ReachCost, ReachWeights};
use ddpkit_rbd::{gravity_torque, Model};

/// Discretized arm dynamics.
pub type ArmDiscrete = Discretized<ArmDynamics>;
/// The problem type of every reach problem.
pub type ReachProblem = Problem<ArmDiscrete, ReachCost, ReachCost>;

/// How the initial controls are chosen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum InitialGuess {
    /// `u_k = g(q0)` (gravity torque at the initial configuration) for every k.
    Gravity,
    /// `u_k = 0`.
    Zero,
}

/// An end-effector reaching problem:
///
/// running cost `s·(½ w_goal ‖p(q) − p*‖² + ½ w_x ‖x − x0‖² + ½ w_u ‖u‖² + L(x))` with `s = dt`
/// (or 1 when `scale_running_by_dt` is false), terminal cost `½ w_term ‖p(q_N) − p*‖² + L(x_N)`,
/// where `L(x) = ½ w_pos ‖q − clamp(q, q_min, q_max)‖² + ½ w_vel ‖v − clamp(v, −v_max, v_max)‖²`
/// penalizes leaving the model's position and velocity limits (off while the weights are 0;
/// [`ReachCost::with_position_limits`], [`ReachCost::with_velocity_limits`]).
#[derive(Debug, Clone)]
pub struct ReachSpec {
    /// The arm.
    pub model: Model,
    /// End-effector frame.
    pub frame: String,
    /// Initial configuration.
    pub q0: Vec<f64>,
    /// Initial velocity.
    pub v0: Vec<f64>,
    /// Target position p*.
    pub target: [f64; 3],
    /// w_goal.
    pub w_goal: f64,
    /// w_x.
    pub w_state: f64,
    /// w_u.
    pub w_control: f64,
    /// w_term.
    pub w_terminal: f64,
    /// w_pos: weight of the joint-position limit penalty (0 = off), in the running cost
    /// (scaled like it) and, unscaled, in the terminal cost.
    pub w_position_limits: f64,
    /// w_vel: weight of the joint-velocity limit penalty (0 = off), applied like `w_pos`.
    pub w_velocity_limits: f64,
    /// Horizon N.
    pub horizon: usize,
    /// Time step.
    pub dt: f64,
    /// Whether the running cost is multiplied by dt.
    pub scale_running_by_dt: bool,
    /// Integrator.
    pub integrator: Integrator,
    /// Initial controls.
    pub initial_guess: InitialGuess,
    /// Symmetric torque limits `|u_i| ≤ limit_i` at every knot (control-limited solve), if any.
    pub torque_limits: Option<Vec<f64>>,
}

impl ReachSpec {
    /// The built-in `panda-reach`: Panda, frame `panda_hand_tcp`,
    /// q0 = (0, −0.785398, 0, −2.356194, 0, 1.570796, 0.785398), v0 = 0, p* = (0.45, 0.3, 0.35),
    /// N = 100, dt = 0.01, semi-implicit Euler, weights (1, 0.1, 0.1, 1000), no joint-limit
    /// terms (as in the Crocoddyl reference problem), gravity guess.
    /// Reference optimum J* = 10.5749640374.
    // The rounded angles are the problem's definition (shared with the reference solver), not
    // approximations of π/4 and π/2.
    #[allow(clippy::approx_constant)]
    pub fn panda() -> Self {
        Self {
            model: Model::panda(),
            frame: "panda_hand_tcp".into(),
            q0: vec![0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398],
            v0: vec![0.0; 7],
            target: [0.45, 0.3, 0.35],
            w_goal: 1.0,
            w_state: 0.1,
            w_control: 0.1,
            w_terminal: 1000.0,
            w_position_limits: 0.0,
            w_velocity_limits: 0.0,
            horizon: 100,
            dt: 0.01,
            scale_running_by_dt: true,
            integrator: Integrator::SemiImplicitEuler,
            initial_guess: InitialGuess::Gravity,
            torque_limits: None,
        }
    }

    /// The discretized arm dynamics of the problem (the model, `integrator` and `dt`; errors:
    /// a model without a movable joint, `dt` not finite and positive). [`build`](Self::build) uses them; they size the solver's
    /// workspace without the horizon-sized parts ([`crate::harness::check_reach_workspaces`]).
    pub fn dynamics(&self) -> Result<ArmDiscrete, Error> {
        self.check_movable()?;
        Ok(Discretized::new(
            ArmDynamics::new(self.model.clone()),
            self.integrator,
            self.dt,
        )?)
    }

    /// A model without a movable joint (one link, or fixed joints only) has nothing to
    /// control: `Error::Field` on `robot`.
    fn check_movable(&self) -> Result<(), Error> {
        if self.model.nq() == 0 {
            return Err(Error::Field {
                field: "robot",
                message: "the model has no movable joint (a single link, or fixed joints only): \
                          expected at least one revolute, continuous or prismatic joint"
                    .into(),
            });
        }
        Ok(())
    }

    /// The running and terminal reach costs of the problem. Errors, in this order: a model
    /// without a movable joint, `q0` or `v0` of the wrong length or not finite, a bad `dt`
    /// (the running cost's scale), a frame the model does not have, and the costs' weights. [`build`](Self::build) uses them; their derivative
    /// workspaces, which grow with the square of the joint count, are counted before the build
    /// ([`crate::harness::check_reach_workspaces`]).
    pub fn costs(&self) -> Result<(ReachCost, ReachCost), Error> {
        self.check_movable()?;
        let nq = self.model.nq();
        let check = |field: &'static str, v: &[f64]| -> Result<(), Error> {
            if v.len() != nq {
                return Err(Error::Field {
                    field,
                    message: format!("expected {nq} values (one per joint), got {}", v.len()),
                });
            }
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(Error::Field {
                    field,
                    message: format!("entry {i} = {} is not finite", v[i]),
                });
            }
            Ok(())
        };
        check("q0", &self.q0)?;
        check("v0", &self.v0)?;
        // The time step before the costs, whose running scale it is (`build`'s order).
        self.dynamics()?;
        let x0 = self.x0();
        let scale = if self.scale_running_by_dt {
            self.dt
        } else {
            1.0
        };
        let running = ReachCost::new(
            &self.model,
            &self.frame,
            self.target,
            ReachWeights {
                goal: self.w_goal,
                state: self.w_state,
                control: self.w_control,
            },
            x0.clone(),
            Some(vec![0.0; nq]),
            scale,
        )?
        .with_position_limits(self.w_position_limits)?
        .with_velocity_limits(self.w_velocity_limits)?;
        let terminal = ReachCost::new(
            &self.model,
            &self.frame,
            self.target,
            ReachWeights {
                goal: self.w_terminal,
                state: 0.0,
                control: 0.0,
            },
            x0,
            None,
            1.0,
        )?
        .with_position_limits(self.w_position_limits)?
        .with_velocity_limits(self.w_velocity_limits)?;
        Ok((running, terminal))
    }

    /// The initial state `(q0, v0)`.
    fn x0(&self) -> Vec<f64> {
        let mut x0 = self.q0.clone();
        x0.extend_from_slice(&self.v0);
        x0
    }

    /// Build the problem and its initial controls. Errors: those of
    /// [`costs`](Self::costs) (a model without a movable joint, `q0` or `v0` of the wrong
    /// length or not finite, a bad `dt`, a frame the model does not have, the weights), and
    /// the errors of the problem's bounds.
    pub fn build(&self) -> Result<BuiltProblem<ArmDiscrete, ReachCost, ReachCost>, Error> {
        let (running, terminal) = self.costs()?;
        let nq = self.model.nq();
        let x0 = self.x0();
        let dynamics = self.dynamics()?;
        let u0 = match self.initial_guess {
            InitialGuess::Gravity => {
                let mut data = self.model.create_data::<f64>();
                gravity_torque(&self.model, &mut data, &self.q0)?.to_vec()
            }
            InitialGuess::Zero => vec![0.0; nq],
        };
        let mut problem = Problem::new(dynamics, running, terminal, x0, self.horizon)?;
        if let Some(lim) = &self.torque_limits {
            problem = problem.with_control_bounds(torque_bounds(lim, nq, self.horizon)?)?;
        }
        Ok(BuiltProblem {
            problem,
            us_init: vec![u0; self.horizon],
        })
    }
}

/// The box `−limit ≤ τ ≤ limit` at every knot from per-joint torque limits: `nq` of them,
/// each > 0 (or +∞), else `field 'torque_limits'` errors.
pub(crate) fn torque_bounds(
    limits: &[f64],
    nq: usize,
    horizon: usize,
) -> Result<ControlBounds, Error> {
    if limits.len() != nq {
        return Err(Error::Field {
            field: "torque_limits",
            message: format!("expected {nq} limits (one per joint), got {}", limits.len()),
        });
    }
    if let Some(i) = limits.iter().position(|l| l.is_nan() || *l <= 0.0) {
        return Err(Error::Field {
            field: "torque_limits",
            message: format!("limit {i} = {} must be > 0 (or +inf)", limits[i]),
        });
    }
    Ok(ControlBounds::symmetric(limits, horizon)?)
}
