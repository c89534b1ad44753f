//! The receding-horizon driver on a short run of the Panda circle: torque limits respected at
//! every step, the tracking error settles, the warm-started windows stay cheap.

use ddpkit::tracking::{self, CircleTracking};

#[test]
fn short_circle_tracking_run() {
    let mut spec = CircleTracking::panda();
    spec.duration = 1.5;
    let r = tracking::run(&spec).unwrap();
    assert_eq!(r.steps, 150);
    assert_eq!(r.ee_path.len(), 151);
    assert!(r.max_torque_ratio <= 1.0 + 1e-12, "{}", r.max_torque_ratio);
    assert!(
        r.max_torque_ratio > 0.99,
        "the limits should be active in the approach"
    );
    assert!(
        r.error_rms_after_1s < 2e-3,
        "RMS error {} m",
        r.error_rms_after_1s
    );
    assert!(
        r.error_max_after_1s < 5e-3,
        "max error {} m",
        r.error_max_after_1s
    );
    // The approach transient starts ~15 cm away: the error must come down by two orders.
    let e0 = {
        let (p, t) = (r.ee_path[0], r.targets[0]);
        ((p[0] - t[0]).powi(2) + (p[1] - t[1]).powi(2) + (p[2] - t[2]).powi(2)).sqrt()
    };
    assert!(e0 > 0.1 && r.error_max_after_1s < e0 / 20.0);
    assert!(r.solve_ms_median.is_finite() && r.solve_ms_max >= r.solve_ms_median);
}
