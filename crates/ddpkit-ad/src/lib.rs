//! Automatic differentiation of discrete dynamics and costs for ddpkit, on [`num_dual`].
//!
//! A user writes the dynamics `x_{k+1} = f(x_k, u_k)` ([`Dynamics`], or a continuous
//! [`SecondOrderSystem`] discretized by an [`Integrator`]) and the costs ([`Cost`]) once, generic
//! over a [`Scalar`]; the engines here return, without hand-written derivatives and without
//! allocating after construction:
//!
//! * `f_x`, `f_u` ([`DynamicsDerivatives::jacobians`]);
//! * the three-index tensors `f_xx`, `f_ux`, `f_uu` ([`DynamicsDerivatives::tensors`], layout in
//!   [`Tensor3`]);
//! * their contraction with a vector, `(λᵀf)_xx`, `(λᵀf)_ux`, `(λᵀf)_uu`, computed directly
//!   as the Hessian of the scalar `λᵀf` ([`DynamicsDerivatives::contracted_hessian`]);
//! * `ℓ, ℓ_x, ℓ_u, ℓ_xx, ℓ_ux, ℓ_uu` of a cost with a Gauss–Newton or exact Hessian
//!   ([`CostDerivatives::expand`]).
//!
//! The sizes are the model's (dynamic); dual numbers are the scalar `Copy` types [`Dual64`] and
//! [`HyperDual64`], one directional pass per input direction (first order) or per pair of
//! directions (second order), and this crate's [`DenseDual`]`<N>`, `N` first-order directions in
//! one pass (the engines keep a [`DenseDualWs`] workspace, [`DENSE_WIDTH`] directions per pass,
//! for the fast paths: first order, and the forward-over-reverse second-order pass of arms).
//!
//! [`Dual64`]: num_dual::Dual64
//! [`HyperDual64`]: num_dual::HyperDual64
#![warn(missing_docs)]

mod dense;
mod derivatives;
mod model;
mod scalar;

pub use dense::DenseDual;
pub use derivatives::{
    CostDerivatives, CostExpansion, CostHessian, DynamicsDerivatives, SecondOrderTensors, Tensor3,
};
pub use model::{
    cost_value, AdWorkspace, Cost, CostWorkspace, Discretized, DiscretizedData, Dynamics,
    DynamicsWorkspace, Integrator, SecondOrderSystem, SystemWorkspace,
};
pub use num_dual;
pub use scalar::{Scalar, FUSED_MUL_ADD};

/// Number of directions of the dense dual number kept in every derivative workspace
/// ([`AdWorkspace::dense`]): the `q` directions of a 7-joint arm in one pass, in two 256-bit
/// vectors per dual number; larger direction sets are processed in chunks of this width.
pub const DENSE_WIDTH: usize = 8;

/// The dense dual number of the derivative workspaces, [`DenseDual`]`<`[`DENSE_WIDTH`]`>`.
pub type DenseDualWs = DenseDual<DENSE_WIDTH>;

/// A setting's or parameter's value as an error message shows it: as written for ordinary
/// magnitudes (`2`, `0.000001`), in scientific notation beyond them (`1e308`, `1e-308`), where
/// `Display` would print every digit (a 309-digit `armijo`). Used by [`AdError`], by
/// `ddpkit_ocp`'s `Settings::validate` (which re-exports it) and by the solvers' and the
/// command line's own checks (DDP's `tau`, a time step).
pub fn setting_number(x: f64) -> String {
    let a = x.abs();
    if a.is_finite() && a != 0.0 && !(1e-6..1e16).contains(&a) {
        format!("{x:e}")
    } else {
        x.to_string()
    }
}

/// Errors of model construction in this crate.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AdError {
    /// A model parameter is out of its valid range.
    #[error("invalid {name} = {}: expected {expected}", setting_number(*.value))]
    InvalidParameter {
        /// The parameter's name.
        name: &'static str,
        /// The value given.
        value: f64,
        /// What was expected.
        expected: &'static str,
    },
}
