//! Pendulum swing-up from hanging (0, 0) to (π, 0): where exact second-order DDP pays off.
//! Prints iLQR's and DDP's per-iteration costs and every solver's iteration count, exact DDP's
//! included (IPOPT: J* = 63.0261541366).
//!
//! `cargo run --release --example swingup`
use ddpkit::ddp::{self, DdpOptions, Strategy};
use ddpkit::ilqr;
use ddpkit::ocp::{IterationRecord, Settings};
use ddpkit::problems::PendulumSpec;

/// The swing-up's optimum (IPOPT, docs/problems.md).
const J_STAR: f64 = 63.0261541366;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let built = PendulumSpec::swingup().built()?;
    let settings = Settings::default();

    // An observer sees every iteration as it happens.
    let mut printer = |r: &IterationRecord| {
        println!(
            "  it {:2}  J = {:14.10}  |grad| = {:8.2e}  alpha = {:6.4}  phase = {:?}",
            r.iteration, r.cost, r.gradient_norm, r.alpha, r.phase
        )
    };
    println!("iLQR:");
    let il = ilqr::ilqr(&built.problem, settings.clone())?
        .solve_observed(&built.us_init, &mut printer)?;
    println!("DDP (Gauss–Newton until ΔJ_exp ≤ τ|J|, then exact):");
    let dd = ddp::ddp(&built.problem, settings.clone(), DdpOptions::default())?
        .solve_observed(&built.us_init, &mut printer)?;
    let exact = DdpOptions {
        strategy: Strategy::Exact,
        ..Default::default()
    };
    let de = ddp::solve(&built.problem, settings, exact, &built.us_init)?;
    for (name, s) in [("ilqr", &il), ("ddp", &dd), ("ddp-exact", &de)] {
        println!(
            "{name:10} {:32} {:3} iterations  J = {:.10}  {:.1} ms",
            s.status.describe(),
            s.iterations,
            s.cost,
            s.solve_time.as_secs_f64() * 1e3
        );
    }
    // The claim, checked (the example fails, and with it `.ci/run`, unless every solver
    // says it converged and its cost is J* to a relative 1e-9).
    for (name, sol) in [("ilqr", &il), ("ddp", &dd), ("ddp-exact", &de)] {
        if !sol.status.converged() || (sol.cost - J_STAR).abs() > 1e-9 * J_STAR {
            return Err(format!(
                "{name}: {} with J = {}; expected convergence to J* = {J_STAR} (relative 1e-9)",
                sol.status.describe(),
                sol.cost
            )
            .into());
        }
    }
    Ok(())
}
