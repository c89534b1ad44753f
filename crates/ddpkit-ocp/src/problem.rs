//! The finite-horizon optimal-control problem.

use crate::error::{check_finite, check_len, check_weights, ProblemError};
use ddpkit_ad::{Cost, Dynamics};

/// `min_u  φ(x_N) + Σ_{k=0}^{N−1} ℓ(k, x_k, u_k)  s.t.  x_{k+1} = f(x_k, u_k), x_0 given.`
///
/// Immutable once built; [`Problem::new`] checks every dimension and number a user supplies.
#[derive(Debug, Clone)]
pub struct Problem<D, C, CT> {
    dynamics: D,
    running: C,
    terminal: CT,
    x0: Vec<f64>,
    horizon: usize,
}

impl<D: Dynamics, C: Cost, CT: Cost> Problem<D, C, CT> {
    /// Build a problem with `horizon = N` control knots.
    ///
    /// Errors: `N = 0`; `x0` of the wrong length or not finite; a running cost whose state or
    /// control dimension differs from the dynamics'; a terminal cost with another state dimension
    /// or a control dimension ≠ 0; weights that are negative or not finite.
    pub fn new(
        dynamics: D,
        running: C,
        terminal: CT,
        x0: Vec<f64>,
        horizon: usize,
    ) -> Result<Self, ProblemError> {
        if horizon == 0 {
            return Err(ProblemError::EmptyHorizon);
        }
        let (nx, nu) = (dynamics.nx(), dynamics.nu());
        check_len("x0", &x0, nx)?;
        check_finite("x0", &x0)?;
        let dim = |what: &str, expected: usize, got: usize| {
            if expected != got {
                Err(ProblemError::Dimension {
                    what: what.to_string(),
                    expected,
                    got,
                })
            } else {
                Ok(())
            }
        };
        dim("running cost state dimension", nx, running.nx())?;
        dim("running cost control dimension", nu, running.nu())?;
        dim("terminal cost state dimension", nx, terminal.nx())?;
        dim("terminal cost control dimension", 0, terminal.nu())?;
        dim(
            "running cost weights",
            running.n_residuals(),
            running.weights().len(),
        )?;
        dim(
            "terminal cost weights",
            terminal.n_residuals(),
            terminal.weights().len(),
        )?;
        check_weights("running cost", running.weights())?;
        check_weights("terminal cost", terminal.weights())?;
        Ok(Self {
            dynamics,
            running,
            terminal,
            x0,
            horizon,
        })
    }

    /// The dynamics `f`.
    pub fn dynamics(&self) -> &D {
        &self.dynamics
    }
    /// The running cost `ℓ`.
    pub fn running(&self) -> &C {
        &self.running
    }
    /// The terminal cost `φ`.
    pub fn terminal(&self) -> &CT {
        &self.terminal
    }
    /// The initial state.
    pub fn x0(&self) -> &[f64] {
        &self.x0
    }
    /// The horizon `N` (number of controls).
    pub fn horizon(&self) -> usize {
        self.horizon
    }
    /// State dimension.
    pub fn nx(&self) -> usize {
        self.dynamics.nx()
    }
    /// Control dimension.
    pub fn nu(&self) -> usize {
        self.dynamics.nu()
    }

    /// Check an initial control sequence: `N` controls of length `nu`, all finite.
    pub fn check_controls(&self, us: &[Vec<f64>]) -> Result<(), ProblemError> {
        if us.len() != self.horizon {
            return Err(ProblemError::Dimension {
                what: "initial controls (number of knots)".into(),
                expected: self.horizon,
                got: us.len(),
            });
        }
        for (k, u) in us.iter().enumerate() {
            check_len(&format!("u_init[{k}]"), u, self.nu())?;
            check_finite(&format!("u_init[{k}]"), u)?;
        }
        Ok(())
    }
}
