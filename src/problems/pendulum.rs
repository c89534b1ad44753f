//! The lesson's pendulum (section 8) and its swing-up variant.

use crate::problems::{Built, BuiltProblem};
use ddpkit_ad::{Discretized, Integrator, Scalar, SecondOrderSystem};
use ddpkit_ocp::{Problem, ProblemError, QuadraticCost};

/// A single-link pendulum, `θ̈ = −(g/l) sin θ + u/(m l²)`, with `θ = 0` hanging… or, in the
/// lesson's convention, the equilibrium the cost drives to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pendulum {
    /// Mass m.
    pub mass: f64,
    /// Length l.
    pub length: f64,
    /// Gravity g.
    pub gravity: f64,
}

impl Default for Pendulum {
    /// The lesson's values: m = l = 1, g = 9.81.
    fn default() -> Self {
        Self {
            mass: 1.0,
            length: 1.0,
            gravity: 9.81,
        }
    }
}

impl SecondOrderSystem for Pendulum {
    type Data<T: Scalar> = ();
    fn nq(&self) -> usize {
        1
    }
    fn nu(&self) -> usize {
        1
    }
    fn create_data<T: Scalar>(&self) {}
    /// `a = −(g/l) sin θ + u/(m l²)`: affine in `u`.
    fn control_affine(&self) -> bool {
        true
    }
    fn acceleration<T: Scalar>(&self, _: &mut (), q: &[T], _v: &[T], u: &[T], a: &mut [T]) {
        let (m, l, g) = (self.mass, self.length, self.gravity);
        a[0] = q[0].sin() * (-g / l) + u[0] / (m * l * l);
    }
}

/// The discretized pendulum with explicit Euler at `dt`.
pub type PendulumDynamics = Discretized<Pendulum>;

/// Parameters of a pendulum tracking problem (both built-ins are instances).
#[derive(Debug, Clone, PartialEq)]
pub struct PendulumSpec {
    /// Time step.
    pub dt: f64,
    /// Horizon N.
    pub horizon: usize,
    /// Initial state (θ, θ̇).
    pub x0: [f64; 2],
    /// Reference state.
    pub x_ref: [f64; 2],
    /// Diagonal of Q.
    pub q: [f64; 2],
    /// R.
    pub r: f64,
    /// Diagonal of P_N.
    pub p: [f64; 2],
}

impl PendulumSpec {
    /// The lesson's problem: x0 = (0.5, 0) to 0, Q = diag(10, 1), R = 0.1, P_N = diag(50, 5),
    /// dt = 0.01, N = 300, explicit Euler, running cost without a dt factor.
    /// Optimum from zero controls: J* = 77.2491123213.
    pub fn lesson() -> Self {
        Self {
            dt: 0.01,
            horizon: 300,
            x0: [0.5, 0.0],
            x_ref: [0.0, 0.0],
            q: [10.0, 1.0],
            r: 0.1,
            p: [50.0, 5.0],
        }
    }

    /// Swing-up: x0 = (0, 0) to (π, 0), Q = diag(0.1, 0.01), R = 0.01, P_N = diag(1000, 100),
    /// N = 300, dt = 0.01, explicit Euler. Optimum from zero controls: J* = 63.0261541366.
    pub fn swingup() -> Self {
        Self {
            dt: 0.01,
            horizon: 300,
            x0: [0.0, 0.0],
            x_ref: [std::f64::consts::PI, 0.0],
            q: [0.1, 0.01],
            r: 0.01,
            p: [1000.0, 100.0],
        }
    }

    /// The discretized dynamics alone (explicit Euler at `dt`), without the horizon-sized
    /// parts of the problem: what `ddpkit bench` checks a horizon's workspace against before it
    /// builds the problem. Errors: a `dt` that is not a finite time step > 0.
    pub fn dynamics(&self) -> Result<PendulumDynamics, ProblemError> {
        Discretized::new(Pendulum::default(), Integrator::Euler, self.dt).map_err(|_| {
            ProblemError::InvalidSetting {
                name: "dt",
                value: ddpkit_ocp::setting_number(self.dt),
                expected: "a finite time step > 0",
            }
        })
    }

    /// Build the problem.
    pub fn build(
        &self,
    ) -> Result<Problem<PendulumDynamics, QuadraticCost, QuadraticCost>, ProblemError> {
        let dynamics = self.dynamics()?;
        let running = QuadraticCost::new(
            self.q.to_vec(),
            vec![self.r],
            self.x_ref.to_vec(),
            vec![0.0],
        )?;
        let terminal = QuadraticCost::terminal(self.p.to_vec(), self.x_ref.to_vec())?;
        Problem::new(dynamics, running, terminal, self.x0.to_vec(), self.horizon)
    }

    /// The problem with its initial guess (zero controls).
    pub fn built(
        &self,
    ) -> Result<Built<PendulumDynamics, QuadraticCost, QuadraticCost>, ProblemError> {
        let problem = self.build()?;
        let us_init = vec![vec![0.0]; self.horizon];
        Ok(BuiltProblem { problem, us_init })
    }
}
