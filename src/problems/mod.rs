//! Built-in reference problems.

mod pendulum;
mod reach;

pub use pendulum::{Pendulum, PendulumDynamics, PendulumSpec};
pub(crate) use reach::torque_bounds;
pub use reach::{ArmDiscrete, InitialGuess, ReachProblem, ReachSpec};

use ddpkit_ocp::Problem;

/// A problem together with its initial control guess.
#[derive(Debug, Clone)]
pub struct BuiltProblem<D, C, CT> {
    /// The problem.
    pub problem: Problem<D, C, CT>,
    /// Initial controls `u_0 … u_{N−1}`.
    pub us_init: Vec<Vec<f64>>,
}

/// Shorthand for [`BuiltProblem`].
pub type Built<D, C, CT> = BuiltProblem<D, C, CT>;
