//! Derivatives evaluated in parallel over knots give the same iterates as sequential ones.

use ddpkit::ddp::{self, DdpOptions};
use ddpkit::ilqr;
use ddpkit::ocp::Settings;
use ddpkit::problems::ReachSpec;

#[test]
fn one_and_two_threads_agree() {
    let b = ReachSpec::panda().build().unwrap();
    let s1 = Settings::default().with_threads(1);
    let s2 = Settings::default().with_threads(2);
    let pairs = [
        (
            ilqr::solve(&b.problem, s1.clone(), &b.us_init).unwrap(),
            ilqr::solve(&b.problem, s2.clone(), &b.us_init).unwrap(),
        ),
        (
            ddp::solve(&b.problem, s1, DdpOptions::default(), &b.us_init).unwrap(),
            ddp::solve(&b.problem, s2, DdpOptions::default(), &b.us_init).unwrap(),
        ),
    ];
    for (a, c) in &pairs {
        assert_eq!(a.iterations, c.iterations);
        assert!((a.cost - c.cost).abs() <= 1e-12 * a.cost.abs());
        for (xa, xc) in a.xs.iter().zip(&c.xs) {
            for (p, q) in xa.iter().zip(xc) {
                assert!((p - q).abs() <= 1e-12, "{p} vs {q}");
            }
        }
        for (ua, uc) in a.us.iter().zip(&c.us) {
            for (p, q) in ua.iter().zip(uc) {
                assert!((p - q).abs() <= 1e-12);
            }
        }
    }
}

/// More threads than knots: one worker per knot (a pool of N threads, not 1024 engines), and
/// the same iterates as one thread (1e-12), on a 3-knot Panda reach.
#[test]
fn threads_beyond_the_horizon_are_capped_at_one_per_knot() {
    let mut spec = ReachSpec::panda();
    spec.horizon = 3;
    let b = spec.build().unwrap();
    let many = Settings::default().with_threads(ddpkit::ocp::MAX_THREADS);
    let solver = ilqr::ilqr(&b.problem, many.clone()).unwrap();
    assert_eq!(solver.workers(), 3);
    let two = ilqr::ilqr(&b.problem, Settings::default().with_threads(2)).unwrap();
    assert_eq!(two.workers(), 2);
    let one = ilqr::solve(&b.problem, Settings::default(), &b.us_init).unwrap();
    let capped = ilqr::solve(&b.problem, many, &b.us_init).unwrap();
    assert_eq!(one.iterations, capped.iterations);
    assert!((one.cost - capped.cost).abs() <= 1e-12 * one.cost.abs());
    for (xa, xc) in one.xs.iter().zip(&capped.xs) {
        for (p, q) in xa.iter().zip(xc) {
            assert!((p - q).abs() <= 1e-12, "{p} vs {q}");
        }
    }
}
