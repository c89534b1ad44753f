use ddpkit::ddp::{self, DdpOptions};
use ddpkit::ilqr;
use ddpkit::ocp::Settings;
use ddpkit::problems::ReachSpec;
fn main() -> Result<(), Box<dyn std::error::Error>> {
    let b = ReachSpec::panda().build()?;
    let which = std::env::args().nth(1).unwrap_or("ilqr".into());
    let t = std::time::Instant::now();
    let r = match which.as_str() {
        "ilqr" => ilqr::solve(&b.problem, Settings::default(), &b.us_init)?,
        "ddp" => ddp::solve(
            &b.problem,
            Settings::default(),
            DdpOptions::default(),
            &b.us_init,
        )?,
        _ => ddp::solve(
            &b.problem,
            Settings::default(),
            DdpOptions {
                strategy: ddp::Strategy::Exact,
                ..Default::default()
            },
            &b.us_init,
        )?,
    };
    println!(
        "{which}: {} after {} iterations, J = {:.10} in {:?}",
        r.status.describe(),
        r.iterations,
        r.cost,
        t.elapsed()
    );
    for rec in &r.log {
        println!(
            "  {:3} J={:.12} g={:.3e} lam={:.1e} a={} exp={:.3e} act={:.3e} {:?} {:.1}ms",
            rec.iteration,
            rec.cost,
            rec.gradient_norm,
            rec.lambda,
            rec.alpha,
            rec.expected_reduction,
            rec.actual_reduction,
            rec.phase,
            rec.time_ms
        );
    }
    Ok(())
}
