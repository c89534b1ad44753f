//! The lesson's pendulum through the library API: iLQR and DDP, optimal cost and first gains.
use ddpkit::ddp::{self, DdpOptions};
use ddpkit::ilqr;
use ddpkit::ocp::Settings;
use ddpkit::problems::PendulumSpec;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let built = PendulumSpec::lesson().built()?;
    let r = ilqr::solve(&built.problem, Settings::default(), &built.us_init)?;
    println!(
        "ilqr: {} after {} iterations, J = {:.10}",
        r.status.describe(),
        r.iterations,
        r.cost
    );
    for rec in &r.log {
        println!(
            "  {:3} J={:.12} g={:.3e} lam={:.1e} a={} exp={:.3e} act={:.3e}",
            rec.iteration,
            rec.cost,
            rec.gradient_norm,
            rec.lambda,
            rec.alpha,
            rec.expected_reduction,
            rec.actual_reduction
        );
    }
    let d = ddp::solve(
        &built.problem,
        Settings::default(),
        DdpOptions::default(),
        &built.us_init,
    )?;
    println!(
        "ddp:  {} after {} iterations, J = {:.10}",
        d.status.describe(),
        d.iterations,
        d.cost
    );
    let sw = PendulumSpec::swingup().built()?;
    for (name, opts) in [
        ("ddp", DdpOptions::default()),
        (
            "ddp-exact",
            DdpOptions {
                strategy: ddp::Strategy::Exact,
                ..Default::default()
            },
        ),
    ] {
        let d = ddp::solve(&sw.problem, Settings::default(), opts, &sw.us_init)?;
        println!(
            "swingup {name}: {} after {} iterations, J = {:.10}",
            d.status.describe(),
            d.iterations,
            d.cost
        );
    }
    let r = ilqr::solve(&sw.problem, Settings::default(), &sw.us_init)?;
    println!(
        "swingup ilqr: {} after {} iterations, J = {:.10}",
        r.status.describe(),
        r.iterations,
        r.cost
    );
    for rec in &r.log {
        println!(
            "  {:3} J={:.12} g={:.3e} lam={:.1e} a={} exp={:.3e} act={:.3e}",
            rec.iteration,
            rec.cost,
            rec.gradient_norm,
            rec.lambda,
            rec.alpha,
            rec.expected_reduction,
            rec.actual_reduction
        );
    }
    Ok(())
}
