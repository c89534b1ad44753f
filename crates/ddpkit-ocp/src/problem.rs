//! The finite-horizon optimal-control problem.

use crate::error::{check_finite, check_len, check_weights, ProblemError};
use ddpkit_ad::{Cost, Dynamics};

/// Largest horizon a problem accepts (memory for the per-knot workspaces grows linearly).
pub const MAX_HORIZON: usize = 10_000_000;

/// Check a horizon before anything is sized by it: `1 ≤ horizon ≤` [`MAX_HORIZON`]
/// ([`ProblemError::EmptyHorizon`], [`ProblemError::InvalidSetting`] naming `horizon`).
pub fn check_horizon(horizon: usize) -> Result<(), ProblemError> {
    if horizon == 0 {
        return Err(ProblemError::EmptyHorizon);
    }
    if horizon > MAX_HORIZON {
        return Err(ProblemError::InvalidSetting {
            name: "horizon",
            value: horizon.to_string(),
            expected: "at most 10,000,000 knots",
        });
    }
    Ok(())
}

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
    bounds: Option<ControlBounds>,
}

/// One knot's bounds: as many upper as lower entries, each pair a
/// [`valid_bound_pair`](ddpkit_linalg::valid_bound_pair).
fn check_pairs(k: usize, lo: &[f64], hi: &[f64]) -> Result<(), ProblemError> {
    check_len(format_args!("upper control bound[{k}]"), hi, lo.len())?;
    match lo
        .iter()
        .zip(hi)
        .position(|(&l, &h)| !ddpkit_linalg::valid_bound_pair(l, h))
    {
        Some(i) => Err(ProblemError::InvalidBounds {
            knot: k,
            index: i,
            lower: lo[i],
            upper: hi[i],
        }),
        None => Ok(()),
    }
}

/// Box bounds on the controls, `lower_k ≤ u_k ≤ upper_k` at every knot `k`.
///
/// Valid by construction: every constructor checks each pair (no NaN, `lower ≤ upper`,
/// `lower < +∞`, `upper > −∞`, so the box is never empty) and that `lower[k]` and `upper[k]`
/// have the same length; [`Problem::with_control_bounds`] checks the lengths against the
/// problem's `nu` and horizon.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlBounds {
    lower: Vec<Vec<f64>>,
    upper: Vec<Vec<f64>>,
}

impl ControlBounds {
    /// The same bounds at every knot of a horizon `N` (checked once, as knot 0; the horizon by
    /// [`check_horizon`] before anything is sized by it).
    pub fn uniform(lower: Vec<f64>, upper: Vec<f64>, horizon: usize) -> Result<Self, ProblemError> {
        check_horizon(horizon)?;
        check_pairs(0, &lower, &upper)?;
        Ok(Self {
            lower: vec![lower; horizon],
            upper: vec![upper; horizon],
        })
    }
    /// Symmetric bounds `−limit ≤ u ≤ limit` at every knot (each limit ≥ 0).
    pub fn symmetric(limit: &[f64], horizon: usize) -> Result<Self, ProblemError> {
        Self::uniform(limit.iter().map(|l| -l).collect(), limit.to_vec(), horizon)
    }
    /// Bounds given per knot (`lower[k]`, `upper[k]` for k = 0 … N−1), checked knot by knot.
    pub fn per_knot(lower: Vec<Vec<f64>>, upper: Vec<Vec<f64>>) -> Result<Self, ProblemError> {
        if lower.len() != upper.len() {
            return Err(ProblemError::Dimension {
                what: "control bounds (upper, number of knots)".into(),
                expected: lower.len(),
                got: upper.len(),
            });
        }
        for (k, (lo, hi)) in lower.iter().zip(&upper).enumerate() {
            check_pairs(k, lo, hi)?;
        }
        Ok(Self { lower, upper })
    }
    /// Number of knots the bounds cover.
    pub fn knots(&self) -> usize {
        self.lower.len()
    }
    /// Lower bound at knot `k`.
    ///
    /// # Panics
    /// If `k ≥` [`knots`](Self::knots), as slice indexing does.
    pub fn lower(&self, k: usize) -> &[f64] {
        &self.lower[k]
    }
    /// Upper bound at knot `k`.
    ///
    /// # Panics
    /// If `k ≥` [`knots`](Self::knots), as slice indexing does.
    pub fn upper(&self, k: usize) -> &[f64] {
        &self.upper[k]
    }
    /// Clamp `u` into the bounds of knot `k` (its first `min(u.len(), nu)` entries).
    ///
    /// # Panics
    /// If `k ≥` [`knots`](Self::knots), as slice indexing does.
    pub fn clamp(&self, k: usize, u: &mut [f64]) {
        for ((ui, lo), hi) in u.iter_mut().zip(&self.lower[k]).zip(&self.upper[k]) {
            *ui = ui.clamp(*lo, *hi);
        }
    }
}

impl<D: Dynamics, C: Cost, CT: Cost> Problem<D, C, CT> {
    /// Build a problem with `horizon = N` control knots.
    ///
    /// Errors: `N = 0` or `N >` [`MAX_HORIZON`] ([`check_horizon`]); `x0` of the wrong length
    /// or not finite; a running cost whose state or control dimension differs from the
    /// dynamics'; a terminal cost with another state dimension or a control dimension ≠ 0;
    /// weights that are negative or not finite.
    pub fn new(
        dynamics: D,
        running: C,
        terminal: CT,
        x0: Vec<f64>,
        horizon: usize,
    ) -> Result<Self, ProblemError> {
        check_horizon(horizon)?;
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
            bounds: None,
        })
    }

    /// Add control bounds (control-limited DDP/iLQR). Errors: not `N` knots or bounds of a
    /// length other than `nu` ([`ProblemError::Dimension`]); the values were checked by the
    /// [`ControlBounds`] constructor (infinite bounds are allowed).
    pub fn with_control_bounds(mut self, bounds: ControlBounds) -> Result<Self, ProblemError> {
        if bounds.knots() != self.horizon {
            return Err(ProblemError::Dimension {
                what: "control bounds (number of knots)".into(),
                expected: self.horizon,
                got: bounds.knots(),
            });
        }
        for k in 0..self.horizon {
            // Each pair was checked by the constructor; the lengths against nu here.
            check_len(
                format_args!("lower control bound[{k}]"),
                &bounds.lower[k],
                self.nu(),
            )?;
        }
        self.bounds = Some(bounds);
        Ok(self)
    }

    /// The control bounds, if any.
    pub fn control_bounds(&self) -> Option<&ControlBounds> {
        self.bounds.as_ref()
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
        // `format_args!`: the knot's name is formatted only for an error, since this check
        // runs at every solve, also in the receding-horizon loop, which must not allocate.
        for (k, u) in us.iter().enumerate() {
            check_len(format_args!("u_init[{k}]"), u, self.nu())?;
            check_finite(format_args!("u_init[{k}]"), u)?;
        }
        Ok(())
    }
}
