//! The root package's integration tests, one module per file, compiled as one test binary
//! (`cargo test --test suite`; one module: `cargo test --test suite bad_input::`).
//!
//! Each test binary links the whole library and monomorphizes the same generic solver and
//! dynamics code again: as fourteen binaries they took about 260 s of compile time per clean
//! build, most of it the same code. `tests/allocations.rs` stays a binary of its own: it
//! installs a counting global allocator and runs without libtest's harness.

mod bad_input;
mod bounds;
mod cli;
mod control_affine;
mod convergence_order;
mod hostile_inputs;
mod iteration_log;
mod last_knot_cache;
mod long_and_badly_scaled;
mod mpc;
mod pendulum;
mod position_limits;
mod proptest_solvers;
mod solve_into;
mod threads;
