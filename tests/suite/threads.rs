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

/// More threads than knots, or than chunks: `workers(threads, N)` engines and pool threads,
/// none idle (1024 on 3 knots gives 3; 4 on 5 knots gives chunks of 2, so 3; 64 on 100 gives
/// chunks of 2, so 50), and the same iterates as one thread (1e-12), on short Panda reaches.
#[test]
fn workers_are_capped_so_that_none_idles() {
    use ddpkit::ocp::workers;
    assert_eq!(
        [
            workers(1024, 3),
            workers(4, 5),
            workers(64, 100),
            workers(3, 100)
        ],
        [3, 3, 50, 3]
    );
    assert_eq!([workers(1, 100), workers(2, 100), workers(7, 1)], [1, 2, 1]);
    for (horizon, threads, expected) in [(3, ddpkit::ocp::MAX_THREADS, 3), (5, 4, 3)] {
        let mut spec = ReachSpec::panda();
        spec.horizon = horizon;
        let b = spec.build().unwrap();
        let many = Settings::default().with_threads(threads);
        assert_eq!(
            ilqr::ilqr(&b.problem, many.clone()).unwrap().workers(),
            expected
        );
        let one = ilqr::solve(&b.problem, Settings::default(), &b.us_init).unwrap();
        let capped = ilqr::solve(&b.problem, many, &b.us_init).unwrap();
        assert_eq!(one.iterations, capped.iterations);
        assert!((one.cost - capped.cost).abs() <= 1e-12 * one.cost.abs());
        assert_eq!(one.xs.len(), capped.xs.len());
        for (xa, xc) in one.xs.iter().zip(&capped.xs) {
            for (p, q) in xa.iter().zip(xc) {
                assert!((p - q).abs() <= 1e-12, "{p} vs {q}");
            }
        }
    }
}
