//! The lesson's pendulum (section 8) through the library API: iLQR and DDP from zero controls,
//! the optimal cost (IPOPT: J* = 77.2491123213) and the first feedback gains.
//!
//! `cargo run --release --example pendulum`
use ddpkit::ddp::{self, DdpOptions};
use ddpkit::ilqr;
use ddpkit::ocp::Settings;
use ddpkit::problems::PendulumSpec;

/// The optimum of the lesson's problem (IPOPT, docs/problems.md).
const J_STAR: f64 = 77.2491123213;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // m = l = 1, g = 9.81, dt = 0.01, explicit Euler, N = 300, x0 = (0.5, 0) → 0,
    // Q = diag(10, 1), R = 0.1, P_N = diag(50, 5).
    let built = PendulumSpec::lesson().built()?;
    let ilqr_sol = ilqr::solve(&built.problem, Settings::default(), &built.us_init)?;
    let ddp_sol = ddp::solve(
        &built.problem,
        Settings::default(),
        DdpOptions::default(),
        &built.us_init,
    )?;
    for (name, sol) in [("ilqr", &ilqr_sol), ("ddp", &ddp_sol)] {
        println!(
            "{name:5} {} in {} iterations: J = {:.10} (J* = {J_STAR}), |grad| = {:.1e}",
            sol.status.describe(),
            sol.iterations,
            sol.cost,
            sol.gradient_norm
        );
    }
    // The claim, checked (the example fails, and with it `.ci/run`, unless every solver
    // says it converged and its cost is J* to a relative 1e-9).
    for (name, sol) in [("ilqr", &ilqr_sol), ("ddp", &ddp_sol)] {
        if !sol.status.converged() || (sol.cost - J_STAR).abs() > 1e-9 * J_STAR {
            return Err(format!(
                "{name}: {} with J = {}; expected convergence to J* = {J_STAR} (relative 1e-9)",
                sol.status.describe(),
                sol.cost
            )
            .into());
        }
    }
    // The local feedback policy u_k = ū_k + K_k (x − x̄_k) from the last backward pass.
    println!("first gains (DDP):");
    for k in 0..3 {
        let g = &ddp_sol.gains[k];
        println!(
            "  k = {k}: ū = {:+.6}, K = [{:+.6}, {:+.6}]",
            ddp_sol.us[k][0],
            g[(0, 0)],
            g[(0, 1)]
        );
    }
    Ok(())
}
