//! # ddpkit
//!
//! Nonlinear trajectory optimization for robot manipulators with iLQR and full second-order DDP,
//! with every derivative (including the dynamics Hessians DDP needs) from automatic
//! differentiation.
//!
//! This crate re-exports the member crates:
//!
//! | crate | what it owns |
//! |---|---|
//! | [`ad`] (`ddpkit-ad`) | model traits, integrators, dual-number derivatives |
//! | [`linalg`] (`ddpkit-linalg`) | faer-backed kernels of the backward pass |
//! | [`ocp`] (`ddpkit-ocp`) | problem, settings, results, the loop shared by both solvers |
//! | [`ilqr`] (`ddpkit-ilqr`) | the Gauss–Newton curvature |
//! | [`ddp`] (`ddpkit-ddp`) | the second-order curvature (contracted or tensor), globalization |
//! | [`rbd`] (`ddpkit-rbd`) | URDF arms: kinematics, RNEA, CRBA, ABA, generic over the scalar |
//!
//! and holds the built-in [`problems`] and the comparison harness ([`harness`]) behind the
//! `ddpkit` binary.
#![warn(missing_docs)]

pub use ddpkit_ad as ad;
pub use ddpkit_ddp as ddp;
pub use ddpkit_ilqr as ilqr;
pub use ddpkit_linalg as linalg;
pub use ddpkit_ocp as ocp;

pub use ddpkit_rbd as rbd;

pub mod bench;
pub mod error;
pub mod harness;
pub mod plots;
pub mod problem_file;
pub mod problems;
pub mod tracking;

pub use error::Error;
