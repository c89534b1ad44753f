//! Receding-horizon control: the Panda's hand follows a circle (radius 5 cm, 0.5 Hz) for 5 s of
//! simulated time at 100 Hz, under the URDF's torque limits, re-solving a 0.3 s window with two
//! iLQR iterations per step, warm-started from the shifted previous solution.
//!
//! `cargo run --release --example mpc_panda`
use ddpkit::harness::SolverKind;
use ddpkit::plots;
use ddpkit::tracking::{self, CircleTracking};
use std::path::Path;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // iLQR: its iterations cost the same throughout; DDP's exact phase (second-order terms at
    // every knot) is about 10× dearer per iteration and does not fit the 10 ms period yet.
    for solver in [SolverKind::Ilqr] {
        let mut spec = CircleTracking::panda();
        spec.solver = solver;
        let r = tracking::run(&spec)?;
        println!(
            "{:5}: {} steps, solve per step median {:.2} ms, worst {:.2} ms (period {:.0} ms); \
             tracking error RMS {:.1} mm (after 1 s: RMS {:.1} mm, max {:.1} mm); max |u|/limit {:.2}",
            r.solver,
            r.steps,
            r.solve_ms_median,
            r.solve_ms_max,
            r.period_ms,
            1e3 * r.error_rms,
            1e3 * r.error_rms_after_1s,
            1e3 * r.error_max_after_1s,
            r.max_torque_ratio
        );
        let out = Path::new("target/ddpkit/mpc");
        let file = plots::tracking_svg(out, &format!("mpc_panda_{}.svg", r.solver), &r)?;
        println!("       plot: {}", file.display());
    }
    Ok(())
}
