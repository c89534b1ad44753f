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
