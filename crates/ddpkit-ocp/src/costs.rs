//! Ready-made quadratic costs.

use crate::error::{check_finite, check_len, check_weights, ProblemError};
use ddpkit_ad::{Cost, Scalar};

/// Diagonal quadratic tracking cost
/// `ℓ(x, u) = ½ (x − x_ref)ᵀ diag(q) (x − x_ref) + ½ (u − u_ref)ᵀ diag(r) (u − u_ref)`,
/// as the residual `r = (x − x_ref, u − u_ref)` with weights `(q, r)`.
///
/// With `nu = 0` it is a terminal cost `½ (x − x_ref)ᵀ diag(p) (x − x_ref)`.
#[derive(Debug, Clone, PartialEq)]
pub struct QuadraticCost {
    x_ref: Vec<f64>,
    u_ref: Vec<f64>,
    weights: Vec<f64>,
}

impl QuadraticCost {
    /// Running cost with state weights `q`, control weights `r`, references `x_ref`, `u_ref`.
    pub fn new(
        q: Vec<f64>,
        r: Vec<f64>,
        x_ref: Vec<f64>,
        u_ref: Vec<f64>,
    ) -> Result<Self, ProblemError> {
        check_len("x_ref", &x_ref, q.len())?;
        check_len("u_ref", &u_ref, r.len())?;
        check_finite("x_ref", &x_ref)?;
        check_finite("u_ref", &u_ref)?;
        check_weights("state weights", &q)?;
        check_weights("control weights", &r)?;
        let mut weights = q;
        weights.extend_from_slice(&r);
        Ok(Self {
            x_ref,
            u_ref,
            weights,
        })
    }

    /// Terminal cost `½ (x − x_ref)ᵀ diag(p) (x − x_ref)`.
    pub fn terminal(p: Vec<f64>, x_ref: Vec<f64>) -> Result<Self, ProblemError> {
        Self::new(p, Vec::new(), x_ref, Vec::new())
    }

    /// Multiply every weight by `s ≥ 0` (e.g. the time step, for `dt·ℓ`).
    pub fn scaled(mut self, s: f64) -> Result<Self, ProblemError> {
        if !(s.is_finite() && s >= 0.0) {
            return Err(ProblemError::InvalidWeight {
                what: "cost scale".into(),
                index: 0,
                value: s,
            });
        }
        self.weights.iter_mut().for_each(|w| *w *= s);
        Ok(self)
    }
}

impl Cost for QuadraticCost {
    type Data<T: Scalar> = ();
    fn nx(&self) -> usize {
        self.x_ref.len()
    }
    fn nu(&self) -> usize {
        self.u_ref.len()
    }
    fn create_data<T: Scalar>(&self) {}
    fn n_residuals(&self) -> usize {
        self.weights.len()
    }
    fn weights(&self) -> &[f64] {
        &self.weights
    }
    fn residuals<T: Scalar>(&self, _: &mut (), _k: usize, x: &[T], u: &[T], r: &mut [T]) {
        let nx = self.x_ref.len();
        for i in 0..nx {
            r[i] = x[i] - self.x_ref[i];
        }
        for i in 0..self.u_ref.len() {
            r[nx + i] = u[i] - self.u_ref[i];
        }
    }
}
