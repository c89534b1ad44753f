//! The receding-horizon driver on a short run of the Panda circle: torque limits respected at
//! every step, the tracking error settles, every warm-started window solve accepts a step.

use ddpkit::tracking::{self, CircleTracking};

#[test]
fn short_circle_tracking_run() {
    let mut spec = CircleTracking::panda();
    spec.duration = 1.5;
    let r = tracking::run(&spec).unwrap();
    assert_eq!(r.steps, 150);
    let (error_rms_after_1s, error_max_after_1s) = (
        r.error_rms_after_1s.expect("1.5 s"),
        r.error_max_after_1s.expect("1.5 s"),
    );
    assert_eq!(r.ee_path.len(), 151);
    assert!(r.max_torque_ratio <= 1.0 + 1e-12, "{}", r.max_torque_ratio);
    assert!(
        r.max_torque_ratio > 0.99,
        "the limits should be active in the approach"
    );
    assert!(
        error_rms_after_1s < 2e-3,
        "RMS error {} m",
        error_rms_after_1s
    );
    assert!(
        error_max_after_1s < 5e-3,
        "max error {} m",
        error_max_after_1s
    );
    // The approach transient starts ~15 cm away: the error must come down by two orders.
    let e0 = {
        let (p, t) = (r.ee_path[0], r.targets[0]);
        ((p[0] - t[0]).powi(2) + (p[1] - t[1]).powi(2) + (p[2] - t[2]).powi(2)).sqrt()
    };
    assert!(e0 > 0.1 && error_max_after_1s < e0 / 20.0);
    // Every warm-started window solve succeeded and accepted a step (its two iterations'
    // cost is fixed; the time of a window is the benchmark's business, not a test's).
    assert_eq!((r.failed_solves, r.stalled_solves), (0, 0));
    assert_eq!(r.diverged_at_step, None);
}

/// A plant that blows up (the circle run started at 100 rad/s on the first joint: the
/// semi-implicit Euler step at dt = 10 ms diverges within a few steps) is a run outcome, not
/// bad input: the run stops at the first non-finite state and says where, counts the window
/// solves that failed, and its figures cover the steps before (finite path, one point per
/// step). The nominal run reports neither.
#[test]
fn diverging_plant_is_reported_not_an_error() {
    let mut spec = CircleTracking::panda();
    spec.duration = 1.0;
    spec.reach.v0[0] = 100.0;
    let r = tracking::run(&spec).unwrap();
    let k = r.diverged_at_step.expect("the plant diverges");
    assert!(k < 100, "diverged at step {k}");
    assert_eq!(r.steps, k, "the steps before the divergence");
    assert_eq!(r.ee_path.len(), k + 1);
    assert!(r.ee_path.iter().flatten().all(|c| c.is_finite()));
    assert!(
        r.failed_solves >= 1 && r.failed_solves <= k + 1,
        "{} failed solves",
        r.failed_solves
    );
    let mut nominal = CircleTracking::panda();
    nominal.duration = 0.3;
    let n = tracking::run(&nominal).unwrap();
    assert_eq!((n.diverged_at_step, n.failed_solves), (None, 0));
}

/// The window's cost carries the limit penalties of the spec: the default circle run drives
/// a joint far past its URDF speed limit in the approach (16.6 rad/s over it when measured on
/// 2026-12-16), the same run with `w_velocity_limits = 1e3` stays within 1 rad/s of the
/// limits (0.44 measured over 2 s), with the tracking after the first second as good.
#[test]
fn limit_penalties_reach_the_window() {
    let mut spec = CircleTracking::panda();
    spec.duration = 1.5;
    let free = tracking::run(&spec).unwrap();
    assert!(free.max_speed_excess > 5.0, "{}", free.max_speed_excess);
    assert_eq!(free.max_position_excess, 0.0);
    spec.reach.w_position_limits = 1e4;
    spec.reach.w_velocity_limits = 1e3;
    let limited = tracking::run(&spec).unwrap();
    assert!(
        limited.max_speed_excess < 1.0,
        "{}",
        limited.max_speed_excess
    );
    assert_eq!(limited.max_position_excess, 0.0);
    assert!(limited.max_torque_ratio <= 1.0 + 1e-12);
    assert!(
        limited.error_rms_after_1s.unwrap() < 2e-3,
        "RMS error {:?} m",
        limited.error_rms_after_1s
    );
}

/// The spec's settings reach the window solver: two threads track exactly as one (1e-12), and
/// a λ that starts at 10⁶ (Levenberg–Marquardt steps of about 1/λ) makes the two iterations
/// per step gradient steps, which track measurably worse.
#[test]
fn settings_reach_the_window_solver() {
    let mut spec = CircleTracking::panda();
    spec.duration = 0.5;
    let one = tracking::run(&spec).unwrap();
    spec.settings = spec.settings.clone().with_threads(2);
    let two = tracking::run(&spec).unwrap();
    assert_eq!(one.ee_path.len(), two.ee_path.len());
    for (a, b) in one.ee_path.iter().zip(&two.ee_path) {
        for i in 0..3 {
            assert!((a[i] - b[i]).abs() <= 1e-12, "{a:?} vs {b:?}");
        }
    }
    spec.settings = ddpkit::ocp::Settings::default()
        .with_lambda_init(1e6)
        .with_lambda_min(1e5);
    let stiff = tracking::run(&spec).unwrap();
    let last = |r: &tracking::TrackingReport| {
        let (p, t) = (
            r.ee_path[r.ee_path.len() - 1],
            r.targets[r.ee_path.len() - 1],
        );
        ((p[0] - t[0]).powi(2) + (p[1] - t[1]).powi(2) + (p[2] - t[2]).powi(2)).sqrt()
    };
    // Measured 2026-12-17: 0.156 m against 1.0e-4 m after 0.5 s.
    assert!(
        last(&one) < 1e-3 && last(&stiff) > 0.05,
        "{} vs {}",
        last(&stiff),
        last(&one)
    );
}

/// Torque limits get the checks `ReachSpec::build` makes (one shared function): a limit of 0
/// would make the report's torque ratio |u|/0, a wrong count a bare bounds error.
#[test]
fn torque_limits_are_checked_as_for_a_reach_problem() {
    for (limits, needle) in [
        (vec![0.0; 7], "limit 0 = 0 must be > 0"),
        (vec![-5.0; 7], "limit 0 = -5 must be > 0"),
        (vec![10.0; 6], "expected 7 limits (one per joint), got 6"),
    ] {
        let mut spec = CircleTracking::panda();
        spec.duration = 0.05;
        spec.reach.torque_limits = Some(limits);
        let e = tracking::run(&spec).unwrap_err();
        match &e {
            ddpkit::Error::Field { field, message } => {
                assert_eq!(*field, "torque_limits");
                assert!(message.contains(needle), "{message}");
            }
            other => panic!("{other:?}"),
        }
    }
}

/// A bounded window's `MpcStep` carries knot 0's bounds, and its policy stays in them away
/// from the nominal, where the feedback of the free controls alone would leave the box (the
/// policy did not clamp before session 19). Without bounds the same steps carry ±∞ and the
/// policy is ū₀ + K₀ δx unclamped.
#[test]
fn bounded_mpc_policy_stays_in_the_box() {
    use ddpkit::ilqr;
    use ddpkit::ocp::{Mpc, Settings};
    use ddpkit::problems::ReachSpec;
    const LIMITS: [f64; 7] = [25.0, 25.0, 25.0, 25.0, 6.0, 6.0, 6.0];
    let mut spec = ReachSpec::panda();
    spec.horizon = 20;
    let free = spec.build().unwrap();
    spec.torque_limits = Some(LIMITS.to_vec());
    let bounded = spec.build().unwrap();
    let s = Settings::default().with_max_iterations(5);
    let x0 = bounded.problem.x0().to_vec();
    // A state far from the nominal: the feedback term dominates.
    let far: Vec<f64> = x0
        .iter()
        .enumerate()
        .map(|(i, v)| v + if i < 7 { 0.5 } else { 5.0 })
        .collect();
    let mut mpc = Mpc::new(
        ilqr::ilqr(&bounded.problem, s.clone()).unwrap(),
        bounded.us_init.clone(),
    );
    let step = mpc.step(&x0).unwrap();
    let lower: Vec<f64> = LIMITS.iter().map(|l| -l).collect();
    assert_eq!(
        (step.u_lower.clone(), step.u_upper.clone()),
        (lower, LIMITS.to_vec())
    );
    let mut u = vec![0.0; 7];
    step.policy(&far, &mut u).unwrap();
    assert!(
        u.iter().zip(LIMITS).all(|(v, l)| v.abs() <= l),
        "policy {u:?} outside the limits"
    );
    // The same gains without the clamp leave the box: the clamp is doing the work.
    let raw: Vec<f64> = (0..7)
        .map(|i| {
            step.u[i]
                + (0..14)
                    .map(|j| step.gain[(i, j)] * (far[j] - step.x_nominal[j]))
                    .sum::<f64>()
        })
        .collect();
    assert!(
        raw.iter().zip(LIMITS).any(|(v, l)| v.abs() > l),
        "the test state does not push the policy out of the box: {raw:?}"
    );
    assert!(u.iter().zip(&raw).any(|(a, b)| a != b));
    let mut unbounded = Mpc::new(ilqr::ilqr(&free.problem, s).unwrap(), free.us_init.clone());
    let step = unbounded.step(&x0).unwrap();
    assert!(step.u_lower.iter().all(|v| *v == f64::NEG_INFINITY));
    assert!(step.u_upper.iter().all(|v| *v == f64::INFINITY));
}

/// A window whose only line search is rejected is counted as stalled, not as failed: with one
/// iteration per step, one line-search step and an Armijo factor of 0.99, most windows reject
/// their full step, and the run says so (`stalled_solves`); the nominal run has none. The
/// "after 1 s" figures start at the first step with t·dt ≥ 1 s: with dt = 0.03 and 0.99 s
/// there is none (round(1/dt) = 33 took the step at 0.99 s, before session 22).
#[test]
fn stalled_windows_are_counted() {
    let mut spec = CircleTracking::panda();
    spec.duration = 0.5;
    let nominal = tracking::run(&spec).unwrap();
    assert_eq!(nominal.stalled_solves, 0);
    spec.iterations_per_step = 1;
    spec.settings = spec
        .settings
        .clone()
        .with_line_search_steps(1)
        .with_armijo(0.99);
    let r = tracking::run(&spec).unwrap();
    assert_eq!(r.failed_solves, 0);
    assert!(
        r.stalled_solves > r.steps / 2 && r.stalled_solves <= r.steps,
        "{} of {} windows stalled",
        r.stalled_solves,
        r.steps
    );
    let mut short = CircleTracking::panda();
    short.reach.dt = 0.03;
    short.duration = 0.99;
    let s = tracking::run(&short).unwrap();
    assert_eq!(s.steps, 33);
    assert_eq!((s.error_rms_after_1s, s.error_max_after_1s), (None, None));
    // dt = 10¹⁰ s, one step: the error at t·dt = 10¹⁰ s is the one settled figure, t = 0's is
    // not (session 22's margin of 1e-9 took t = 0 as settled for dt > 10⁹ s).
    short.reach.dt = 1e10;
    short.reach.horizon = 3;
    short.duration = 1e10;
    let s = tracking::run(&short).unwrap();
    assert_eq!(s.steps, 1);
    let (rms, max) = (s.error_rms_after_1s.unwrap(), s.error_max_after_1s.unwrap());
    assert_eq!(rms, max, "one error, e_1");
    // The whole run's RMS is over e_0 and e_1, which differ.
    assert_ne!(s.error_rms, rms);
}

/// A joint whose URDF gives no velocity limit (a continuous joint without a `<limit>`
/// element; it loads with +∞ since session 23, with 0 before) has none in `max_speed_excess`: the Panda with every joint made
/// continuous and its limits removed reports 0, where the default run's joints go 16.6 rad/s
/// over theirs (before session 22 it reported each joint's whole speed as the excess).
#[test]
fn joints_without_a_velocity_limit_have_no_speed_excess() {
    let urdf = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/crates/ddpkit-rbd/models/panda_arm.urdf"
    ))
    .unwrap();
    let continuous: String = urdf
        .replace("type=\"revolute\"", "type=\"continuous\"")
        .lines()
        .filter(|l| !l.trim_start().starts_with("<limit "))
        .collect::<Vec<_>>()
        .join("\n");
    let model = ddpkit::rbd::Model::from_urdf_str(&continuous).unwrap();
    assert!(model.velocity_limits().iter().all(|&v| v == f64::INFINITY));
    let mut spec = CircleTracking::panda();
    spec.duration = 0.5;
    spec.reach.torque_limits = Some(vec![87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]);
    let with_limits = tracking::run(&spec).unwrap();
    assert!(
        with_limits.max_speed_excess > 1.0,
        "{}",
        with_limits.max_speed_excess
    );
    spec.reach.model = model;
    let r = tracking::run(&spec).unwrap();
    assert_eq!((r.max_speed_excess, r.max_position_excess), (0.0, 0.0));
    // The same motion: only the limits differ.
    assert_eq!(r.error_rms, with_limits.error_rms);
}

/// The workspace check of a run uses the settings the run solves with: the window solver's
/// `max_iterations` is `iterations_per_step`, so a file's large `max_iterations` (whose
/// iteration log alone would be 13 MB) does not get a run refused under a 5 MB limit that its
/// solver fits in (before session 22 it was refused).
#[test]
fn the_workspace_check_uses_the_runs_settings() {
    let mut spec = CircleTracking::panda();
    spec.duration = 0.05;
    spec.settings = spec
        .settings
        .clone()
        .with_max_iterations(100_000)
        .with_max_workspace_bytes(5_000_000);
    let r = tracking::run(&spec).unwrap();
    assert_eq!(r.steps, 5);
    // A limit the window solver does not fit in is still refused.
    spec.settings = spec.settings.clone().with_max_workspace_bytes(10_000);
    assert!(tracking::run(&spec).is_err());
}

/// The tracking plot of a run whose positions or time axis are near f64::MAX is written (before
/// session 23 plotters' key-point search looped forever on the overflowed axis range, and
/// `ddpkit mpc` hung at 100 % CPU before printing anything): a circle of radius 9e307, and the
/// same report with an infinite period (dt = 1e306 gives period_ms = +∞).
#[test]
fn extreme_tracking_plots_are_written() {
    let mut spec = CircleTracking::panda();
    spec.duration = 0.05;
    spec.radius = 9e307;
    let r = tracking::run(&spec).unwrap();
    let mut long = r.clone();
    long.period_ms = f64::INFINITY;
    // No steps of an infinite period: a time axis of 0·∞ = NaN.
    let mut none = long.clone();
    none.steps = 0;
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let dir = std::env::temp_dir().join(format!("ddpkit_extreme_plot_{}", std::process::id()));
        let out = [
            ddpkit::plots::tracking_svg(&dir, "big.svg", &r).map(|_| ()),
            ddpkit::plots::tracking_svg(&dir, "long.svg", &long).map(|_| ()),
            ddpkit::plots::tracking_svg(&dir, "none.svg", &none).map(|_| ()),
        ];
        std::fs::remove_dir_all(&dir).ok();
        tx.send(out).ok();
    });
    let out = rx
        .recv_timeout(std::time::Duration::from_secs(120))
        .expect("the plots were not written within 120 s (plotters looping on the axis range)");
    for o in out {
        o.unwrap();
    }
}

/// How the reports print lengths and times: millimetres up to 1000 km, metres in scientific
/// notation beyond (a radius of 1e200 m printed 200 digits of millimetres before session 23);
/// seconds with three decimals below 10⁹ s.
#[test]
fn lengths_and_times_print_short() {
    use ddpkit::tracking::{Millimetres, Seconds};
    for (m, text) in [
        (1.234e-4, "0.12 mm"),
        (999.0, "999000.00 mm"),
        (1e6, "1.000e6 m"),
        (-1e200, "-1.000e200 m"),
        (1e308, "1.000e308 m"),
        (f64::NAN, "NaN mm"),
        (f64::INFINITY, "inf mm"),
    ] {
        assert_eq!(Millimetres(m).to_string(), text);
    }
    for (t, text) in [(0.57, "0.570"), (1e300, "1.000e300"), (-2e9, "-2.000e9")] {
        assert_eq!(Seconds(t).to_string(), text);
    }
}
