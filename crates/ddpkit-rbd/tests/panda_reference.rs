//! Panda arm against Pinocchio 3.9.0 reference values (tests/fixtures/panda_arm_dynamics.json).
//!
//! Tolerances: values 1e-9 (absolute, relative where |reference| > 1); first derivatives
//! of ABA by Dual64 forward-mode AD 1e-8 (same rule); Hessian of λᵀ·aba by HyperDual64
//! 1e-6 absolute, relative where |reference| > 1.
//!
//! Why relative for the Hessian: the reference Hessian is itself only ~3e-9 relative
//! accurate (it looks finite-difference generated): with a strict 1e-6 absolute bound a
//! single entry of 5292 fails (sample 4, [1,1]: −1442.529133 vs −1442.529134, err 1.24e-6,
//! relative 8.6e-10), while our HyperDual64 Hessians of two independent algorithms (ABA and
//! CRBA + Cholesky) agree with each other to ~2e-12 absolute — checked below to 1e-9.

#![allow(clippy::needless_range_loop)]

use ddpkit_rbd::{
    aba, crba, forward_dynamics_crba, forward_kinematics, frame_placement, frame_position_jacobian,
    gravity_torque, nonlinear_effects, rnea, Model,
};
use nalgebra::DMatrix;
use num_dual::{Dual64, HyperDual64};
use serde::Deserialize;

#[derive(Deserialize)]
struct Fixture {
    ee_frame: String,
    gravity: Vec<f64>,
    nv: usize,
    samples: Vec<Sample>,
}

#[derive(Deserialize)]
struct Sample {
    q: Vec<f64>,
    v: Vec<f64>,
    a: Vec<f64>,
    tau: Vec<f64>,
    rnea: Vec<f64>,
    aba: Vec<f64>,
    mass_matrix: Vec<Vec<f64>>,
    nle: Vec<f64>,
    gravity_torque: Vec<f64>,
    ee_position: Vec<f64>,
    ee_rotation: Vec<Vec<f64>>,
    ee_position_jacobian: Vec<Vec<f64>>,
    daba_dq: Vec<Vec<f64>>,
    daba_dv: Vec<Vec<f64>>,
    daba_dtau: Vec<Vec<f64>>,
    lambda: Vec<f64>,
    hess_lambda_aba: Vec<Vec<f64>>,
}

fn fixture() -> Fixture {
    let text = include_str!("fixtures/panda_arm_dynamics.json");
    serde_json::from_str(text).expect("fixture parses")
}

/// |got − want| ≤ tol·max(1, |want|).
fn close(what: &str, s: usize, got: f64, want: f64, tol: f64) {
    let err = (got - want).abs();
    assert!(
        err <= tol * want.abs().max(1.0),
        "sample {s} {what}: got {got:.15e}, want {want:.15e}, err {err:.3e} > tol {tol:e}"
    );
}

fn close_vec(what: &str, s: usize, got: &[f64], want: &[f64], tol: f64) {
    assert_eq!(got.len(), want.len(), "{what} length");
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        close(&format!("{what}[{k}]"), s, *g, *w, tol);
    }
}

fn close_mat(what: &str, s: usize, got: &DMatrix<f64>, want: &[Vec<f64>], tol: f64) {
    assert_eq!(got.nrows(), want.len(), "{what} rows");
    for (i, row) in want.iter().enumerate() {
        assert_eq!(got.ncols(), row.len(), "{what} cols");
        for (j, w) in row.iter().enumerate() {
            close(&format!("{what}[{i},{j}]"), s, got[(i, j)], *w, tol);
        }
    }
}

fn model() -> Model {
    let fx = fixture();
    let m = Model::panda();
    assert_eq!(m.nv(), fx.nv);
    assert_eq!(m.gravity().as_slice(), fx.gravity.as_slice());
    m
}

#[test]
fn panda_loads_from_file_and_is_send_sync() {
    fn assert_traits<T: Send + Sync + Clone>() {}
    assert_traits::<Model>();
    assert_traits::<ddpkit_rbd::Data<f64>>();
    assert_traits::<ddpkit_rbd::Data<Dual64>>();
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/models/panda_arm.urdf");
    let from_file = Model::from_urdf_file(path).unwrap();
    let builtin = Model::panda();
    assert_eq!(from_file.joints(), builtin.joints());
    assert_eq!(from_file.frames(), builtin.frames());
    assert_eq!(from_file.name(), "panda");
}

#[test]
fn panda_model_structure() {
    let m = Model::panda();
    assert_eq!(m.nq(), 7);
    assert_eq!(m.nv(), 7);
    assert_eq!(m.root_link(), "panda_link0");
    assert_eq!(m.joint_names()[0], "panda_joint1");
    assert_eq!(
        m.effort_limits(),
        &[87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0]
    );
    assert_eq!(m.damping(), &[0.003; 7]);
    assert!(!m.apply_damping());
    assert_eq!(m.lower_limits()[3], -3.0718);
    assert_eq!(m.upper_limits()[5], 3.7525);
    assert_eq!(m.velocity_limits()[6], 2.61);
    // 13 links -> 13 frames; hand, fingers, tcp all on the last body.
    assert_eq!(m.frame_names().count(), 13);
    let tcp = m.frame_id("panda_hand_tcp").unwrap();
    assert_eq!(m.frame(tcp).unwrap().body, Some(6));
    // Hand (0.73) + two fingers (0.015 each) merged into link 7.
    let m7 = m.joints()[6].inertia.mass;
    assert!((m7 - (0.735522 + 0.73 + 0.03)).abs() < 1e-12, "{m7}");
}

#[test]
fn panda_values_match_pinocchio() {
    let fx = fixture();
    let model = model();
    let tcp = model.frame_id(&fx.ee_frame).unwrap();
    let mut data = model.create_data::<f64>();
    let mut jac = DMatrix::zeros(3, model.nv());
    let tol = 1e-9;
    for (s, smp) in fx.samples.iter().enumerate() {
        let t = rnea(&model, &mut data, &smp.q, &smp.v, &smp.a).unwrap();
        close_vec("rnea", s, t, &smp.rnea, tol);
        let dd = aba(&model, &mut data, &smp.q, &smp.v, &smp.tau).unwrap();
        close_vec("aba", s, dd, &smp.aba, tol);
        let dd = forward_dynamics_crba(&model, &mut data, &smp.q, &smp.v, &smp.tau).unwrap();
        close_vec("forward_dynamics_crba", s, dd, &smp.aba, tol);
        let mm = crba(&model, &mut data, &smp.q).unwrap();
        close_mat("mass_matrix", s, mm, &smp.mass_matrix, tol);
        let h = nonlinear_effects(&model, &mut data, &smp.q, &smp.v).unwrap();
        close_vec("nle", s, h, &smp.nle, tol);
        let g = gravity_torque(&model, &mut data, &smp.q).unwrap();
        close_vec("gravity_torque", s, g, &smp.gravity_torque, tol);
        forward_kinematics(&model, &mut data, &smp.q).unwrap();
        let (r, p) = frame_placement(&model, &data, tcp).unwrap();
        close_vec("ee_position", s, p.as_slice(), &smp.ee_position, tol);
        close_mat(
            "ee_rotation",
            s,
            &DMatrix::from_iterator(3, 3, r.iter().copied()),
            &smp.ee_rotation,
            tol,
        );
        frame_position_jacobian(&model, &mut data, &smp.q, tcp, &mut jac).unwrap();
        close_mat(
            "ee_position_jacobian",
            s,
            &jac,
            &smp.ee_position_jacobian,
            tol,
        );
    }
}

fn dual_vec(x: &[f64], dir: Option<usize>) -> Vec<Dual64> {
    x.iter()
        .enumerate()
        .map(|(k, &xi)| Dual64::new(xi, if Some(k) == dir { 1.0 } else { 0.0 }))
        .collect()
}

#[test]
fn panda_aba_first_derivatives_by_dual64() {
    let fx = fixture();
    let model = model();
    let n = model.nv();
    let mut data = model.create_data::<Dual64>();
    for (s, smp) in fx.samples.iter().enumerate() {
        // Direction k over z = (q, v, tau): one forward pass gives column k.
        for which in 0..3 {
            let (name, want) = match which {
                0 => ("daba_dq", &smp.daba_dq),
                1 => ("daba_dv", &smp.daba_dv),
                _ => ("daba_dtau", &smp.daba_dtau),
            };
            for k in 0..n {
                let q = dual_vec(&smp.q, (which == 0).then_some(k));
                let v = dual_vec(&smp.v, (which == 1).then_some(k));
                let tau = dual_vec(&smp.tau, (which == 2).then_some(k));
                let dd = aba(&model, &mut data, &q, &v, &tau).unwrap();
                for i in 0..n {
                    close(&format!("{name}[{i},{k}]"), s, dd[i].eps, want[i][k], 1e-8);
                    close(&format!("aba[{i}] (re)"), s, dd[i].re, smp.aba[i], 1e-9);
                }
            }
        }
    }
}

#[test]
fn panda_hessian_of_lambda_aba_by_hyperdual64() {
    let fx = fixture();
    let model = model();
    let n = model.nv();
    let mut data = model.create_data::<HyperDual64>();
    let mut z = vec![HyperDual64::from_re(0.0); 3 * n];
    for (s, smp) in fx.samples.iter().enumerate() {
        let base: Vec<f64> = smp
            .q
            .iter()
            .chain(&smp.v)
            .chain(&smp.tau)
            .copied()
            .collect();
        for i in 0..3 * n {
            for j in i..3 * n {
                for (k, zk) in z.iter_mut().enumerate() {
                    *zk = HyperDual64::new(
                        base[k],
                        if k == i { 1.0 } else { 0.0 },
                        if k == j { 1.0 } else { 0.0 },
                        0.0,
                    );
                }
                let lam = |dd: &[HyperDual64]| -> f64 {
                    dd.iter()
                        .zip(&smp.lambda)
                        .map(|(a, l)| a.eps1eps2 * l)
                        .sum()
                };
                let h = lam(aba(&model, &mut data, &z[..n], &z[n..2 * n], &z[2 * n..]).unwrap());
                let h_crba = lam(forward_dynamics_crba(
                    &model,
                    &mut data,
                    &z[..n],
                    &z[n..2 * n],
                    &z[2 * n..],
                )
                .unwrap());
                assert!(
                    (h - h_crba).abs() <= 1e-9,
                    "sample {s} hess[{i},{j}]: ABA {h:.15e} vs CRBA+Cholesky {h_crba:.15e}"
                );
                for want in [smp.hess_lambda_aba[i][j], smp.hess_lambda_aba[j][i]] {
                    let err = (h - want).abs();
                    assert!(
                        err <= 1e-6_f64.max(1e-8 * want.abs()),
                        "sample {s} hess[{i},{j}]: got {h:.12e}, want {want:.12e}, err {err:.3e}"
                    );
                }
            }
        }
    }
}

/// Every Hessian entry that misses the reference by more than 1e-6 absolute is checked against
/// an independent value: Richardson-extrapolated central differences (h = 1e-4, 5e-5) of the
/// exact Dual64 first derivative of λᵀ·aba. Where the two agree to 1e-8 relative and the
/// reference does not, the reference's finite-difference error is the residual (the one such
/// entry, sample 4 [1, 1]: AD −1442.529133246, Richardson −1442.529133247, reference
/// −1442.529134484).
#[test]
fn hessian_entries_off_the_reference_are_confirmed_independently() {
    let fx = fixture();
    let m = model();
    let nv = fx.nv;
    let mut dh = m.create_data::<HyperDual64>();
    let mut dd = m.create_data::<Dual64>();
    let mut checked = 0;
    for s in &fx.samples {
        let z: Vec<f64> = s.q.iter().chain(&s.v).chain(&s.tau).copied().collect();
        for a in 0..3 * nv {
            for b in a..3 * nv {
                let hz: Vec<HyperDual64> = z
                    .iter()
                    .enumerate()
                    .map(|(i, &x)| HyperDual64::new(x, f64::from(i == a), f64::from(i == b), 0.0))
                    .collect();
                let acc = aba(&m, &mut dh, &hz[..nv], &hz[nv..2 * nv], &hz[2 * nv..]).unwrap();
                let ad: f64 = acc.iter().zip(&s.lambda).map(|(x, l)| x.eps1eps2 * l).sum();
                let reference = s.hess_lambda_aba[a][b];
                if (ad - reference).abs() <= 1e-6 {
                    continue;
                }
                checked += 1;
                // g(t) = ∂(λᵀaba)/∂z_a at z + t e_b, exactly (Dual64 along a).
                let mut g = |t: f64| -> f64 {
                    let dz: Vec<Dual64> = z
                        .iter()
                        .enumerate()
                        .map(|(i, &x)| {
                            Dual64::new(x + if i == b { t } else { 0.0 }, f64::from(i == a))
                        })
                        .collect();
                    let acc = aba(&m, &mut dd, &dz[..nv], &dz[nv..2 * nv], &dz[2 * nv..]).unwrap();
                    acc.iter().zip(&s.lambda).map(|(x, l)| x.eps * l).sum()
                };
                let c1 = (g(1e-4) - g(-1e-4)) / 2e-4;
                let c2 = (g(5e-5) - g(-5e-5)) / 1e-4;
                let richardson = (4.0 * c2 - c1) / 3.0;
                assert!(
                    (ad - richardson).abs() <= 1e-8 * ad.abs().max(1.0),
                    "entry ({a},{b}): AD {ad} vs independent {richardson} (reference {reference})"
                );
            }
        }
    }
    // Exactly the one entry named above: 0 would mean the confirmation checked nothing (a
    // changed fixture or model), more that the reference and AD part in new places.
    assert_eq!(
        checked, 1,
        "{checked} entries off the reference by more than 1e-6 (expected the one, sample 4 [1, 1])"
    );
}
