//! Receding-horizon control: the Panda's hand follows a circle (radius 5 cm, 0.5 Hz) for 5 s of
//! simulated time at 100 Hz, under the URDF's torque limits, re-solving a 0.3 s window with two
//! iLQR iterations per step, warm-started from the shifted previous solution.
//!
//! `cargo run --release --example mpc_panda`
use ddpkit::plots;
use ddpkit::tracking::{self, CircleTracking};
use std::path::Path;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // iLQR: its iterations cost the same throughout. (DDP's exact phase, with second-order
    // terms at every knot, is several times dearer per iteration: set `spec.solver`.)
    let spec = CircleTracking::panda();
    let r = tracking::run(&spec)?;
    println!(
        "{}: {} steps, solve per step median {:.2} ms, worst {:.2} ms (period {:.0} ms)",
        r.solver, r.steps, r.solve_ms_median, r.solve_ms_max, r.period_ms
    );
    println!(
        "tracking error: RMS {:.2} mm over the run; after the 1 s approach RMS {:.2} mm, max {:.2} mm",
        1e3 * r.error_rms,
        1e3 * r.error_rms_after_1s.unwrap_or(f64::NAN),
        1e3 * r.error_max_after_1s.unwrap_or(f64::NAN)
    );
    println!("largest |u_i| / limit_i applied: {:.3}", r.max_torque_ratio);
    // The claims, checked: after the approach the hand stays within a millimetre of the
    // circle, and no torque exceeds its limit (the example fails otherwise).
    let (rms, max) = (r.error_rms_after_1s, r.error_max_after_1s);
    if !(rms.is_some_and(|e| e <= 1e-3) && max.is_some_and(|e| e <= 1e-3)) {
        return Err(format!(
            "tracking error after 1 s: RMS {rms:?} m, max {max:?} m; expected <= 1 mm"
        )
        .into());
    }
    if r.max_torque_ratio.is_nan() || r.max_torque_ratio > 1.0 + 1e-12 {
        return Err(format!(
            "|u_i| / limit_i reached {}; expected <= 1",
            r.max_torque_ratio
        )
        .into());
    }
    println!(
        "largest excess over the URDF limits: {:.2e} rad (position), {:.2e} rad/s (speed; no limit penalties in this window)",
        r.max_position_excess, r.max_speed_excess
    );
    let file = plots::tracking_svg(Path::new("target/ddpkit/mpc"), "mpc_panda_ilqr.svg", &r)?;
    println!("plot: {}", file.display());
    Ok(())
}
