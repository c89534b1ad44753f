//! A user's own system, written once generically: a cart-pole swing-up. Its derivatives (first
//! and second order) come from AD; iLQR and DDP solve it.
//!
//! `cargo run --release --example custom_dynamics`
use ddpkit::ad::{Discretized, Integrator, Scalar, SecondOrderSystem};
use ddpkit::ddp::{self, DdpOptions};
use ddpkit::ilqr;
use ddpkit::ocp::{Problem, QuadraticCost, Settings};

/// Cart-pole: q = (cart position x, pole angle θ from hanging), u = horizontal force.
struct CartPole {
    cart_mass: f64,
    pole_mass: f64,
    pole_length: f64,
    gravity: f64,
}

impl SecondOrderSystem for CartPole {
    type Data<T: Scalar> = (); // no workspace needed
    fn nq(&self) -> usize {
        2
    }
    fn nu(&self) -> usize {
        1
    }
    fn create_data<T: Scalar>(&self) {}
    /// ẍ = (u + m_p sin θ (l θ̇² + g cos θ)) / (m_c + m_p sin² θ),
    /// θ̈ = −(u cos θ + m_p l θ̇² sin θ cos θ + (m_c + m_p) g sin θ) / (l (m_c + m_p sin² θ)).
    fn acceleration<T: Scalar>(&self, _: &mut (), q: &[T], v: &[T], u: &[T], a: &mut [T]) {
        let (mc, mp, l, g) = (
            self.cart_mass,
            self.pole_mass,
            self.pole_length,
            self.gravity,
        );
        let (s, c) = (q[1].sin(), q[1].cos());
        let den = s * s * mp + mc;
        a[0] = (u[0] + s * mp * (v[1] * v[1] * l + c * g)) / den;
        a[1] = -(u[0] * c + v[1] * v[1] * s * c * (mp * l) + s * ((mc + mp) * g)) / (den * l);
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let system = CartPole {
        cart_mass: 1.0,
        pole_mass: 0.3,
        pole_length: 0.5,
        gravity: 9.81,
    };
    let (dt, n) = (0.02, 150);
    let dynamics = Discretized::new(system, Integrator::Rk4, dt)?;
    let upright = vec![0.0, std::f64::consts::PI, 0.0, 0.0];
    let running = QuadraticCost::new(
        vec![0.1, 0.1, 0.01, 0.01],
        vec![0.01],
        upright.clone(),
        vec![0.0],
    )?
    .scaled(dt)?;
    let terminal = QuadraticCost::terminal(vec![100.0, 100.0, 10.0, 10.0], upright)?;
    let problem = Problem::new(dynamics, running, terminal, vec![0.0; 4], n)?;
    let us = vec![vec![0.0]; n];

    let il = ilqr::solve(&problem, Settings::default(), &us)?;
    let dd = ddp::solve(&problem, Settings::default(), DdpOptions::default(), &us)?;
    for (name, s) in [("ilqr", &il), ("ddp", &dd)] {
        let x = &s.xs[n];
        println!(
            "{name:5} {} in {} iterations, J = {:.8}, final state (x, θ, ẋ, θ̇) = ({:.4}, {:.4}, {:.4}, {:.4})",
            s.status.describe(),
            s.iterations,
            s.cost,
            x[0],
            x[1],
            x[2],
            x[3]
        );
    }
    // The claim, checked: both solvers converge, to the same cost (relative 1e-9), with the
    // pole upright at the end (within 0.01 rad).
    for (name, s) in [("ilqr", &il), ("ddp", &dd)] {
        let theta = s.xs[n][1];
        if !s.status.converged()
            || (s.cost - il.cost).abs() > 1e-9 * il.cost
            || (theta - std::f64::consts::PI).abs() > 0.01
        {
            return Err(format!(
                "{name}: {}, J = {}, θ_N = {theta}; expected convergence to ilqr's J = {} with \
                 θ_N within 0.01 of π",
                s.status.describe(),
                s.cost,
                il.cost
            )
            .into());
        }
    }
    Ok(())
}
