//! The rigid-body algorithms on `ddpkit_ad::DenseDual` (all directions in one pass) against one
//! `num_dual::Dual64` pass per direction; the arm's acceleration Jacobian (RNEA route, reverse
//! mode with 8 weight vectors per adjoint sweep) against its `Dual64` reference, on the Panda
//! (7 joints: one sweep) and on a 9-joint chain (two sweeps); and the chain's second-order term
//! (forward-over-reverse, 9 q directions: two `DenseDualWs` chunks) against the hyper-dual
//! reference.

use ddpkit_ad::num_dual::{Dual64, HyperDual64};
use ddpkit_ad::{AdWorkspace, DenseDual, DenseDualWs, SecondOrderSystem};
use ddpkit_linalg::Mat;
use ddpkit_rbd::ocp::ArmDynamics;
use ddpkit_rbd::{aba, rnea, Model};

mod common;
use common::check_contracted_hessian_three_ways;

const TOL: f64 = 1e-12;

fn close(what: &str, x: f64, y: f64, scale: f64) {
    assert!(
        (x - y).abs() <= TOL * scale.max(1.0),
        "{what}: dense {x} vs Dual64 {y}"
    );
}

fn point(n: usize, s: f64) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let f = |i: usize, a: f64| ((i as f64 + 1.0) * a + s).sin();
    (
        (0..n).map(|i| 1.3 * f(i, 0.9)).collect(),
        (0..n).map(|i| 0.9 * f(i, 1.7)).collect(),
        (0..n).map(|i| 5.0 * f(i, 2.3)).collect(),
    )
}

/// A serial chain of `n` revolute joints with x, y, z and skewed axes and rpy origins.
fn chain(n: usize) -> Model {
    let axes = ["0 0 1", "0 1 0", "1 0 0", "0.6 0 0.8", "0 0.8 -0.6"];
    let mut s = String::from(
        r#"<?xml version="1.0"?><robot name="chain"><link name="l0"><inertial><mass value="2.0"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>"#,
    );
    for i in 1..=n {
        let k = i as f64;
        s += &format!(
            r#"<link name="l{i}"><inertial><origin xyz="{} {} 0.1" rpy="{} 0.2 -0.1"/><mass value="{}"/><inertia ixx="0.02" ixy="0.001" ixz="-0.002" iyy="0.025" iyz="0.0015" izz="0.015"/></inertial></link>
<joint name="j{i}" type="revolute"><origin xyz="0.01 0.02 0.15" rpy="{} -0.2 0.3"/><parent link="l{}"/><child link="l{i}"/><axis xyz="{}"/><limit lower="-3" upper="3" effort="100" velocity="3"/></joint>"#,
            0.01 * k,
            -0.02 * k,
            0.1 * k,
            1.0 + 0.1 * k,
            0.05 * k,
            i - 1,
            axes[i % axes.len()],
        );
    }
    s += "</robot>";
    Model::from_urdf_str(&s).expect("chain URDF")
}

/// RNEA and ABA on `DenseDual<W>` seeded along all of `(q, v, a or τ)` (3n ≤ W) vs `3n`
/// `Dual64` passes.
fn check_algorithms<const W: usize>(model: &Model) {
    let n = model.nv();
    assert!(3 * n <= W);
    let mut dd = model.create_data::<DenseDual<W>>();
    let mut d1 = model.create_data::<Dual64>();
    for s in 0..3 {
        let (q, v, a) = point(n, 0.7 * s as f64);
        let seed = |x: &[f64], off: usize| -> Vec<DenseDual<W>> {
            (0..n).map(|i| DenseDual::variable(x[i], off + i)).collect()
        };
        let (qd, vd, ad) = (seed(&q, 0), seed(&v, n), seed(&a, 2 * n));
        let tau_d = rnea(model, &mut dd, &qd, &vd, &ad).unwrap().to_vec();
        let acc_d = aba(model, &mut dd, &qd, &vd, &ad).unwrap().to_vec();
        for j in 0..3 * n {
            let seed1 = |x: &[f64], off: usize| -> Vec<Dual64> {
                (0..n)
                    .map(|i| Dual64::new(x[i], f64::from(off + i == j)))
                    .collect()
            };
            let (q1, v1, a1) = (seed1(&q, 0), seed1(&v, n), seed1(&a, 2 * n));
            let tau1 = rnea(model, &mut d1, &q1, &v1, &a1).unwrap().to_vec();
            let acc1 = aba(model, &mut d1, &q1, &v1, &a1).unwrap().to_vec();
            let st = tau1.iter().map(|t| t.eps.abs()).fold(0.0, f64::max);
            let sa = acc1.iter().map(|t| t.eps.abs()).fold(0.0, f64::max);
            for i in 0..n {
                close(
                    &format!("rnea[{i}] dir {j}"),
                    tau_d[i].eps[j],
                    tau1[i].eps,
                    st,
                );
                close(
                    &format!("aba[{i}] dir {j}"),
                    acc_d[i].eps[j],
                    acc1[i].eps,
                    sa,
                );
                close("rnea value", tau_d[i].re, tau1[i].re, tau1[i].re.abs());
                close("aba value", acc_d[i].re, acc1[i].re, acc1[i].re.abs());
            }
        }
        // Unseeded lanes stay exactly zero.
        for t in tau_d.iter().chain(&acc_d) {
            assert!(t.eps[3 * n..].iter().all(|&e| e == 0.0));
        }
    }
}

#[test]
fn panda_rnea_and_aba_on_dense_dual_match_dual64_passes() {
    check_algorithms::<21>(&Model::panda());
}

#[test]
fn chain_rnea_and_aba_on_dense_dual_match_dual64_passes() {
    check_algorithms::<27>(&chain(9));
}

/// `ArmDynamics::acceleration_jacobian` (reverse mode, 8-lane adjoint sweeps) vs
/// `acceleration_jacobian_reference` (one `Dual64` RNEA pass per direction).
fn check_fast_path(model: Model) {
    let n = model.nv();
    let arm = ArmDynamics::new(model);
    let mut d0 = arm.create_data::<f64>();
    let mut d1 = arm.create_data::<Dual64>();
    let mut d2 = arm.create_data::<HyperDual64>();
    let mut dd = arm.create_data::<DenseDualWs>();
    let (mut fast, mut reference) = (Mat::zeros(n, 3 * n), Mat::zeros(n, 3 * n));
    for s in 0..4 {
        let (q, v, tau) = point(n, 0.45 * s as f64);
        let ws = AdWorkspace {
            real: &mut d0,
            dual: &mut d1,
            hyper: &mut d2,
            dense: &mut dd,
        };
        assert!(arm.acceleration_jacobian(ws, &q, &v, &tau, None, fast.as_mut()));
        let ws = AdWorkspace {
            real: &mut d0,
            dual: &mut d1,
            hyper: &mut d2,
            dense: &mut dd,
        };
        arm.acceleration_jacobian_reference(ws, &q, &v, &tau, reference.as_mut());
        let scale = (0..3 * n)
            .flat_map(|j| (0..n).map(move |i| (i, j)))
            .map(|(i, j)| reference[(i, j)].abs())
            .fold(0.0, f64::max);
        for j in 0..3 * n {
            for i in 0..n {
                close(
                    &format!("∂a[{i}]/∂z[{j}]"),
                    fast[(i, j)],
                    reference[(i, j)],
                    scale,
                );
            }
        }
    }
}

#[test]
fn panda_dense_acceleration_jacobian_matches_dual64_reference() {
    check_fast_path(Model::panda());
}

#[test]
fn chunked_dense_acceleration_jacobian_matches_dual64_reference() {
    check_fast_path(chain(9));
}

/// The contracted second-order term on a 9-joint chain (9 q directions: two dense chunks of the
/// forward-over-reverse pass) against the generic hyper-dual reference through ABA, 1e-9
/// relative to the largest entry, with and without `f_x, f_u` given.
#[test]
fn chunked_contracted_hessian_matches_reference() {
    use ddpkit_ad::{Discretized, DynamicsDerivatives, Integrator};
    let model = chain(9);
    let n = model.nv();
    let dynamics =
        Discretized::new(ArmDynamics::new(model), Integrator::SemiImplicitEuler, 0.01).unwrap();
    let mut e = DynamicsDerivatives::new(&dynamics);
    for s in 0..3 {
        let (q, v, tau) = point(n, 0.6 * s as f64);
        let x: Vec<f64> = q.iter().chain(&v).copied().collect();
        let lam: Vec<f64> = (0..2 * n)
            .map(|i| (0.37 * i as f64 + s as f64).sin())
            .collect();
        check_contracted_hessian_three_ways(&mut e, &dynamics, &x, &tau, &lam, 1e-9);
    }
}
