//! Rigid-body dynamics for fixed-base URDF arms (serial chains and trees), generic over
//! the scalar so the same code runs on `f64` and on dual numbers (e.g. `num_dual::Dual64`,
//! `HyperDual64`) for forward-mode automatic differentiation.
//!
//! * [`Model`] — immutable `f64` model built from URDF ([`Model::from_urdf_str`],
//!   [`Model::from_urdf_file`], [`Model::panda`]). Fixed joints are merged into their
//!   parent body; every link keeps a named frame.
//! * [`Data<T>`] — per-scalar workspace, allocated once; algorithms never allocate.
//! * Algorithms: [`forward_kinematics`], [`frame_kinematics`], [`frame_placement`],
//!   [`frame_position_jacobian`], [`rnea`], [`rnea_vjp`] (its adjoint, the gradient of
//!   `νᵀ·RNEA`), [`nonlinear_effects`], [`gravity_torque`], [`crba`], [`aba`],
//!   [`forward_dynamics_crba`].
//! * The recursions that run on dual numbers keep the model constants in `f64` and apply
//!   each joint transform from `(sin qᵢ, cos qᵢ)` (mixed `f64 × dual` products; `z`-axis
//!   joints specialized), see `docs/architecture.md`.
//!
//! Conventions (Pinocchio's, Featherstone's algorithms): body frames coincide with the
//! joint frames; spatial vectors are `[linear; angular]` in local body coordinates (see
//! [`spatial`]); `q[i]`, `v[i]` belong to joint/body `i`, bodies numbered depth-first
//! (`parent(i) < i`); gravity default `(0, 0, −9.81)` m/s² in the root (world) frame.
//! Joint damping is stored but only applied after [`Model::set_apply_damping`]; joint
//! friction is stored and never applied (both must be ≥ 0). Read from URDF text
//! ([`Model::from_urdf_str`], [`Model::from_urdf_file`]), a revolute or prismatic joint needs a
//! `<limit>` element, as in the URDF specification, and a continuous joint without one has no
//! velocity or effort limit (`+∞`); [`Model::from_urdf_robot`] cannot tell and takes urdf-rs's
//! zeros.
//!
//! ```
//! use ddpkit_rbd::{aba, rnea, Model};
//! let model = Model::panda();
//! let mut data = model.create_data::<f64>();
//! let q = [0.0, -0.3, 0.0, -2.0, 0.0, 1.8, 0.8];
//! let v = [0.1; 7];
//! let tau = [1.0; 7];
//! let ddq = aba(&model, &mut data, &q, &v, &tau).unwrap().to_vec();
//! let tau2 = rnea(&model, &mut data, &q, &v, &ddq).unwrap();
//! assert!(tau2.iter().zip(&tau).all(|(a, b)| (a - b).abs() < 1e-9));
//! ```
#![deny(missing_docs)]

mod algorithms;
mod data;
mod error;
mod joint;
mod lanes;
mod model;
pub mod ocp;
pub mod spatial;

pub use algorithms::{
    aba, crba, crba_derivative, forward_dynamics_crba, forward_kinematics, frame_kinematics,
    frame_placement, frame_position_hessian, frame_position_jacobian, gravity_torque,
    nonlinear_effects, rnea, rnea_vjp,
};
pub use data::Data;
pub use error::{RbdError, NAMES_SHOWN};
pub use model::{Frame, FrameId, Inertia, Joint, JointKind, Model, PANDA_URDF};
pub use spatial::SE3;
