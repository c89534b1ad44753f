//! The comparison harness as a library call: iLQR, DDP and exact DDP on the built-in problems,
//! the summary table, and the plots written to target/ddpkit/example-compare.
//!
//! `cargo run --release --example compare`
use ddpkit::harness::{self, SolverKind};
use ddpkit::ocp::Settings;
use ddpkit::plots;
use std::path::Path;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut comparisons = Vec::new();
    // panda-reach's exact DDP takes the longest; add "panda-reach" here to include it.
    for problem in ["pendulum", "swingup"] {
        let c =
            harness::compare_builtin(problem, &SolverKind::ALL, &Settings::default(), |p, s| {
                eprintln!("solving {p} with {}", s.name())
            })?;
        let dir = plots::write_all(Path::new("target/ddpkit/example-compare"), &c)?;
        eprintln!("plots in {}", dir.display());
        comparisons.push(c);
    }
    print!("{}", harness::summary_table(&comparisons));
    Ok(())
}
