//! The 7-DOF Franka Panda reaching a point: load the URDF, define the costs, solve with DDP,
//! read the feedback gains. (The same problem is built in as `ReachSpec::panda()`; here it is
//! spelled out.)
//!
//! `cargo run --release --example panda_reach`
use ddpkit::ad::{Discretized, Integrator};
use ddpkit::ddp::{self, DdpOptions};
use ddpkit::ocp::{Problem, Settings};
use ddpkit::rbd::ocp::{ArmDynamics, ReachCost, ReachWeights};
use ddpkit::rbd::{forward_kinematics, frame_placement, gravity_torque, Model};

/// The optimum from this guess (Crocoddyl's FDDP and every ddpkit solver, docs/problems.md).
const J_STAR: f64 = 10.5749640374;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // Any URDF arm works: Model::from_urdf_file("my_arm.urdf")?. This is the bundled Panda.
    let model = Model::panda();
    let (dt, n) = (0.01, 100);
    // The problem's rounded angles (shared with the reference solver), not approximations of π.
    #[allow(clippy::approx_constant)]
    let q0 = vec![0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398];
    let x0: Vec<f64> = q0.iter().copied().chain([0.0; 7]).collect();
    let target = [0.45, 0.3, 0.35];

    // x⁺ from semi-implicit Euler on q̈ = ABA(q, v, τ); all derivatives come from AD.
    let dynamics = Discretized::new(
        ArmDynamics::new(model.clone()),
        Integrator::SemiImplicitEuler,
        dt,
    )?;
    // Running: dt·(½‖p − p*‖² + 0.1·½‖x − x0‖² + 0.1·½‖u‖²); terminal: 1000·½‖p(q_N) − p*‖².
    let w = |goal, state, control| ReachWeights {
        goal,
        state,
        control,
    };
    let running = ReachCost::new(
        &model,
        "panda_hand_tcp",
        target,
        w(1.0, 0.1, 0.1),
        x0.clone(),
        Some(vec![0.0; 7]),
        dt,
    )?;
    let terminal = ReachCost::new(
        &model,
        "panda_hand_tcp",
        target,
        w(1000.0, 0.0, 0.0),
        x0.clone(),
        None,
        1.0,
    )?;
    let problem = Problem::new(dynamics, running, terminal, x0, n)?;

    // Initial guess: hold the gravity torque at q0.
    let mut data = model.create_data::<f64>();
    let g0 = gravity_torque(&model, &mut data, &q0)?.to_vec();
    let sol = ddp::solve(
        &problem,
        Settings::default(),
        DdpOptions::default(),
        &vec![g0; n],
    )?;
    println!(
        "DDP: {} after {} iterations, J = {:.10} (reference {J_STAR}), {:.0} ms",
        sol.status.describe(),
        sol.iterations,
        sol.cost,
        sol.solve_time.as_secs_f64() * 1e3
    );
    // The claim, checked: the example fails unless DDP converged to the reference (relative
    // 1e-9).
    if !sol.status.converged() || (sol.cost - J_STAR).abs() > 1e-9 * J_STAR {
        return Err(format!(
            "{}, J = {}: expected convergence to {J_STAR} (relative 1e-9)",
            sol.status.describe(),
            sol.cost
        )
        .into());
    }

    let q_n = &sol.xs[n][..7];
    forward_kinematics(&model, &mut data, q_n)?;
    let (_, p) = frame_placement(&model, &data, model.frame_id("panda_hand_tcp")?)?;
    println!(
        "end effector at ({:.5}, {:.5}, {:.5}), target {target:?}",
        p[0], p[1], p[2]
    );

    // The feedback policy u = ū_0 + K_0 (x − x̄_0): 7 × 14 gains at the first knot.
    let k0 = &sol.gains[0];
    println!("K_0 (torque per unit state error), rows = joints, columns = q1..q7 | v1..v7:");
    for i in 0..k0.nrows() {
        let row: Vec<String> = (0..k0.ncols())
            .map(|j| format!("{:+8.2}", k0[(i, j)]))
            .collect();
        println!("  {}", row.join(" "));
    }
    Ok(())
}
