//! Model traits: discrete dynamics, continuous second-order systems and their integrators, costs.
//!
//! Models follow Pinocchio's and Crocoddyl's *model / data* split: the model is immutable and
//! `Sync`; [`Dynamics::create_data`] (and its siblings) allocate a workspace per scalar type, once,
//! which the evaluation functions then use without allocating.

use crate::{AdError, Scalar};

/// Discrete-time dynamics `x_{k+1} = f(x_k, u_k)`, written once, generic over the scalar.
pub trait Dynamics: Sync {
    /// Workspace for one evaluation on scalar `T`.
    type Data<T: Scalar>: Send;
    /// State dimension `n`.
    fn nx(&self) -> usize;
    /// Control dimension `m`.
    fn nu(&self) -> usize;
    /// Allocate a workspace for scalar `T`.
    fn create_data<T: Scalar>(&self) -> Self::Data<T>;
    /// Evaluate `xnext = f(x, u)`. Slices have lengths `nx`, `nu`, `nx`.
    fn step<T: Scalar>(&self, data: &mut Self::Data<T>, x: &[T], u: &[T], xnext: &mut [T]);
}

/// A continuous-time mechanical system `q̈ = a(q, v, u)` with state `x = (q, v)`, `v = q̇`.
pub trait SecondOrderSystem: Sync {
    /// Workspace for one evaluation on scalar `T`.
    type Data<T: Scalar>: Send;
    /// Number of generalized coordinates (the state has `2·nq` entries).
    fn nq(&self) -> usize;
    /// Control dimension.
    fn nu(&self) -> usize;
    /// Allocate a workspace for scalar `T`.
    fn create_data<T: Scalar>(&self) -> Self::Data<T>;
    /// Write the acceleration `a(q, v, u)` into `acc` (length `nq`).
    fn acceleration<T: Scalar>(
        &self,
        data: &mut Self::Data<T>,
        q: &[T],
        v: &[T],
        u: &[T],
        acc: &mut [T],
    );
}

/// Time discretization of a [`SecondOrderSystem`] with step `dt`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Integrator {
    /// Explicit Euler, the lesson's scheme: `q⁺ = q + dt·v`, `v⁺ = v + dt·a(q, v, u)`.
    Euler,
    /// Semi-implicit (symplectic) Euler: `v⁺ = v + dt·a(q, v, u)`, `q⁺ = q + dt·v⁺`.
    SemiImplicitEuler,
    /// Classical fourth-order Runge–Kutta on `ẋ = (v, a(q, v, u))` with `u` held over the step.
    Rk4,
}

impl Integrator {
    /// Parse `euler`, `semi-implicit-euler` (also `semi_implicit_euler`, `symplectic-euler`),
    /// `rk4`.
    pub fn parse(s: &str) -> Option<Self> {
        match s.to_ascii_lowercase().replace('_', "-").as_str() {
            "euler" | "explicit-euler" => Some(Self::Euler),
            "semi-implicit-euler" | "symplectic-euler" | "semi-implicit" => {
                Some(Self::SemiImplicitEuler)
            }
            "rk4" | "runge-kutta" => Some(Self::Rk4),
            _ => None,
        }
    }

    /// Canonical name, the inverse of [`Integrator::parse`].
    pub fn name(self) -> &'static str {
        match self {
            Self::Euler => "euler",
            Self::SemiImplicitEuler => "semi-implicit-euler",
            Self::Rk4 => "rk4",
        }
    }
}

/// A [`SecondOrderSystem`] discretized by an [`Integrator`]: itself a [`Dynamics`], so its
/// derivatives (first and second order) come from AD through the integrator.
#[derive(Debug, Clone)]
pub struct Discretized<S> {
    system: S,
    integrator: Integrator,
    dt: f64,
}

impl<S: SecondOrderSystem> Discretized<S> {
    /// Discretize `system` with step `dt` (must be finite and > 0).
    pub fn new(system: S, integrator: Integrator, dt: f64) -> Result<Self, AdError> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(AdError::InvalidParameter {
                name: "dt",
                value: dt,
                expected: "a finite time step > 0",
            });
        }
        Ok(Self {
            system,
            integrator,
            dt,
        })
    }
    /// The continuous system.
    pub fn system(&self) -> &S {
        &self.system
    }
    /// The integrator.
    pub fn integrator(&self) -> Integrator {
        self.integrator
    }
    /// The time step.
    pub fn dt(&self) -> f64 {
        self.dt
    }
}

/// Workspace of [`Discretized`]: the system's own data plus integrator stages.
#[derive(Debug, Clone)]
pub struct DiscretizedData<D, T> {
    /// The continuous system's workspace.
    pub system: D,
    acc: Vec<T>,
    // RK4 stage buffers: q and v of the stage point, and the four (q̇, v̇) slopes.
    qs: Vec<T>,
    vs: Vec<T>,
    kq: [Vec<T>; 4],
    kv: [Vec<T>; 4],
}

impl<S: SecondOrderSystem> Dynamics for Discretized<S> {
    type Data<T: Scalar> = DiscretizedData<S::Data<T>, T>;

    fn nx(&self) -> usize {
        2 * self.system.nq()
    }
    fn nu(&self) -> usize {
        self.system.nu()
    }
    fn create_data<T: Scalar>(&self) -> Self::Data<T> {
        let n = self.system.nq();
        let z = || vec![T::zero(); n];
        let rk = matches!(self.integrator, Integrator::Rk4);
        let zr = || if rk { vec![T::zero(); n] } else { Vec::new() };
        DiscretizedData {
            system: self.system.create_data(),
            acc: z(),
            qs: zr(),
            vs: zr(),
            kq: [zr(), zr(), zr(), zr()],
            kv: [zr(), zr(), zr(), zr()],
        }
    }

    fn step<T: Scalar>(&self, d: &mut Self::Data<T>, x: &[T], u: &[T], xnext: &mut [T]) {
        let n = self.system.nq();
        let (q, v) = x.split_at(n);
        let dt = self.dt;
        match self.integrator {
            Integrator::Euler => {
                self.system.acceleration(&mut d.system, q, v, u, &mut d.acc);
                for i in 0..n {
                    xnext[i] = q[i] + v[i] * dt;
                    xnext[n + i] = v[i] + d.acc[i] * dt;
                }
            }
            Integrator::SemiImplicitEuler => {
                self.system.acceleration(&mut d.system, q, v, u, &mut d.acc);
                for i in 0..n {
                    let vn = v[i] + d.acc[i] * dt;
                    xnext[n + i] = vn;
                    xnext[i] = q[i] + vn * dt;
                }
            }
            Integrator::Rk4 => {
                // k1 at (q, v); k2 at x + dt/2 k1; k3 at x + dt/2 k2; k4 at x + dt k3.
                let h = [0.0, 0.5 * dt, 0.5 * dt, dt];
                for s in 0..4 {
                    if s == 0 {
                        d.qs.copy_from_slice(q);
                        d.vs.copy_from_slice(v);
                    } else {
                        for i in 0..n {
                            d.qs[i] = q[i] + d.kq[s - 1][i] * h[s];
                            d.vs[i] = v[i] + d.kv[s - 1][i] * h[s];
                        }
                    }
                    self.system
                        .acceleration(&mut d.system, &d.qs, &d.vs, u, &mut d.acc);
                    d.kq[s].copy_from_slice(&d.vs);
                    d.kv[s].copy_from_slice(&d.acc);
                }
                let c = dt / 6.0;
                for i in 0..n {
                    xnext[i] =
                        q[i] + (d.kq[0][i] + d.kq[1][i] * 2.0 + d.kq[2][i] * 2.0 + d.kq[3][i]) * c;
                    xnext[n + i] =
                        v[i] + (d.kv[0][i] + d.kv[1][i] * 2.0 + d.kv[2][i] * 2.0 + d.kv[3][i]) * c;
                }
            }
        }
    }
}

/// A stage or terminal cost in least-squares-plus-scalar form,
///
/// `ℓ(x, u) = ½ Σᵢ wᵢ rᵢ(x, u)² + s(x, u)`,
///
/// written once, generic over the scalar. The residual part gives iLQR its Gauss–Newton Hessian
/// `J_rᵀ W J_r`; the exact Hessian adds `Σᵢ wᵢ rᵢ ∇²rᵢ` and both add `∇²s`. A terminal cost is
/// evaluated with an empty control slice (`nu() == 0`).
pub trait Cost: Sync {
    /// Workspace for one evaluation on scalar `T`.
    type Data<T: Scalar>: Send;
    /// State dimension.
    fn nx(&self) -> usize;
    /// Control dimension (0 for a terminal cost).
    fn nu(&self) -> usize;
    /// Allocate a workspace for scalar `T`.
    fn create_data<T: Scalar>(&self) -> Self::Data<T>;
    /// Number of residuals `rᵢ` (may be 0).
    fn n_residuals(&self) -> usize;
    /// The residual weights `wᵢ ≥ 0` (length [`n_residuals`](Cost::n_residuals)).
    fn weights(&self) -> &[f64];
    /// Write the residuals `r(x, u)` at knot `k` into `r`.
    fn residuals<T: Scalar>(
        &self,
        data: &mut Self::Data<T>,
        k: usize,
        x: &[T],
        u: &[T],
        r: &mut [T],
    );
    /// Whether [`scalar`](Cost::scalar) is non-zero (lets the derivative code skip it).
    fn has_scalar(&self) -> bool {
        false
    }
    /// The non-least-squares part `s(x, u)` at knot `k` (default 0).
    fn scalar<T: Scalar>(&self, _data: &mut Self::Data<T>, _k: usize, _x: &[T], _u: &[T]) -> T {
        T::zero()
    }
}

/// Evaluate `ℓ = ½ Σ wᵢ rᵢ² + s` on any scalar, with `r` a scratch of length `n_residuals`.
pub fn cost_value<C: Cost, T: Scalar>(
    cost: &C,
    data: &mut C::Data<T>,
    k: usize,
    x: &[T],
    u: &[T],
    r: &mut [T],
) -> T {
    cost.residuals(data, k, x, u, r);
    let mut acc = T::zero();
    for (ri, wi) in r.iter().zip(cost.weights()) {
        acc += *ri * *ri * (0.5 * wi);
    }
    if cost.has_scalar() {
        acc += cost.scalar(data, k, x, u);
    }
    acc
}
