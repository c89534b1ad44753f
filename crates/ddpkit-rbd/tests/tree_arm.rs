//! Internal-consistency tests on a second, deliberately irregular arm: x, y, z and skewed
//! joint axes, a prismatic and a continuous joint, rpy origins everywhere, a mass-carrying
//! fixed joint (merged into its parent body) and a branch (link `l1` has two children).
//!
//! Tolerances: `|x − y| ≤ tol·max(1, |y|)` with the tol stated at each check.

#![allow(clippy::needless_range_loop)]

use ddpkit_rbd::spatial::spatial_inertia;
use ddpkit_rbd::{
    aba, crba, forward_dynamics_crba, forward_kinematics, frame_placement, frame_position_hessian,
    frame_position_jacobian, gravity_torque, nonlinear_effects, rnea, JointKind, Model,
};
use nalgebra::{DMatrix, DVector, Matrix3, Rotation3, Vector3};
use num_dual::Dual64;

mod common;
use common::{assert_close_to_largest, check_contracted_hessian_three_ways};

const LINK_L3: &str = r#"<link name="l3">
    <inertial>
      <origin xyz="0.01 0.03 0.12" rpy="-0.2 0.1 0.6"/>
      <mass value="0.9"/>
      <inertia ixx="0.011" ixy="0.0004" ixz="-0.0007" iyy="0.013" iyz="0.0011" izz="0.006"/>
    </inertial>
  </link>"#;

const TOOL: &str = r#"<link name="tool">
    <inertial>
      <origin xyz="0.03 -0.02 0.05" rpy="0.5 -0.3 0.9"/>
      <mass value="0.45"/>
      <inertia ixx="0.004" ixy="-0.0003" ixz="0.0002" iyy="0.0035" iyz="0.0001" izz="0.0025"/>
    </inertial>
  </link>
  <joint name="jf" type="fixed">
    <origin xyz="0.05 0.1 0.15" rpy="0.7 -0.4 1.1"/>
    <parent link="l3"/>
    <child link="tool"/>
  </joint>
  <link name="tip"/>
  <joint name="jtip" type="fixed">
    <origin xyz="0 0 0.1" rpy="0 0.2 0"/>
    <parent link="tool"/>
    <child link="tip"/>
  </joint>"#;

fn arm_urdf(l3: &str, tool: &str) -> String {
    format!(
        r#"<?xml version="1.0"?>
<robot name="tree_arm">
  <link name="base">
    <inertial><mass value="3.0"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial>
  </link>
  <link name="l1">
    <inertial>
      <origin xyz="0.02 -0.01 0.1" rpy="0.1 0.2 -0.3"/>
      <mass value="1.5"/>
      <inertia ixx="0.02" ixy="0.001" ixz="-0.002" iyy="0.025" iyz="0.0015" izz="0.015"/>
    </inertial>
  </link>
  <joint name="j1" type="revolute">
    <origin xyz="0 0 0.2" rpy="0.1 -0.2 0.3"/>
    <parent link="base"/>
    <child link="l1"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2" upper="2" effort="50" velocity="3"/>
    <dynamics damping="0.5" friction="0.1"/>
  </joint>
  <link name="l2">
    <inertial>
      <origin xyz="0 0.05 0.08" rpy="0 0 0.4"/>
      <mass value="1.1"/>
      <inertia ixx="0.012" ixy="0" ixz="0.001" iyy="0.009" iyz="0" izz="0.007"/>
    </inertial>
  </link>
  <joint name="j2" type="prismatic">
    <origin xyz="0.1 0 0.3" rpy="0.4 0 0"/>
    <parent link="l1"/>
    <child link="l2"/>
    <axis xyz="0 2 0"/>
    <limit lower="-0.2" upper="0.3" effort="100" velocity="0.5"/>
    <dynamics damping="2.0"/>
  </joint>
  {l3}
  <joint name="j3" type="revolute">
    <origin xyz="0 0.05 0.25" rpy="-0.3 0.5 0.2"/>
    <parent link="l2"/>
    <child link="l3"/>
    <axis xyz="1 2 -0.5"/>
    <limit lower="-3" upper="3" effort="20" velocity="4"/>
  </joint>
  {tool}
  <link name="b1">
    <inertial>
      <origin xyz="0.1 0 0" rpy="0 0 0"/>
      <mass value="0.7"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.006" iyz="0" izz="0.006"/>
    </inertial>
  </link>
  <joint name="jb1" type="continuous">
    <origin xyz="0 0.15 0.1" rpy="1.2 0 0.5"/>
    <parent link="l1"/>
    <child link="b1"/>
    <axis xyz="0 0 1"/>
    <dynamics damping="0.1"/>
  </joint>
  <link name="b2">
    <inertial>
      <origin xyz="0.05 0.01 -0.02" rpy="0.3 0.3 0.3"/>
      <mass value="0.3"/>
      <inertia ixx="0.0008" ixy="0.0001" ixz="0" iyy="0.001" iyz="0" izz="0.0011"/>
    </inertial>
  </link>
  <joint name="jb2" type="revolute">
    <origin xyz="0.2 0 0" rpy="0 0.3 0"/>
    <parent link="b1"/>
    <child link="b2"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1" upper="1" effort="5" velocity="2"/>
  </joint>
</robot>"#
    )
}

fn model() -> Model {
    Model::from_urdf_str(&arm_urdf(LINK_L3, TOOL)).expect("tree arm parses")
}

/// Deterministic pseudo-random numbers in [-1, 1).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }
    fn vec(&mut self, n: usize, scale: f64) -> Vec<f64> {
        (0..n).map(|_| scale * self.next()).collect()
    }
}

fn assert_close(what: &str, got: &[f64], want: &[f64], tol: f64) {
    assert_eq!(got.len(), want.len());
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        let err = (g - w).abs();
        assert!(
            err <= tol * w.abs().max(1.0),
            "{what}[{k}]: got {g:.15e}, want {w:.15e}, err {err:.3e} > {tol:e}"
        );
    }
}

/// (q, v, tau) samples.
fn samples() -> Vec<(Vec<f64>, Vec<f64>, Vec<f64>)> {
    let mut rng = Lcg(7);
    (0..20)
        .map(|_| (rng.vec(5, 1.5), rng.vec(5, 2.0), rng.vec(5, 5.0)))
        .collect()
}

#[test]
fn structure() {
    let m = model();
    assert_eq!(m.nv(), 5);
    assert_eq!(m.nq(), 5);
    assert_eq!(m.root_link(), "base");
    // Depth first: the l2/l3 chain before the b1/b2 branch.
    assert_eq!(m.joint_names(), &["j1", "j2", "j3", "jb1", "jb2"]);
    let parents: Vec<_> = m.joints().iter().map(|j| j.parent).collect();
    assert_eq!(parents, vec![None, Some(0), Some(1), Some(0), Some(3)]);
    assert_eq!(m.joints()[1].kind, JointKind::Prismatic);
    assert_eq!(m.joints()[3].kind, JointKind::Continuous);
    assert_eq!(m.lower_limits()[3], f64::NEG_INFINITY);
    // Axes normalised.
    let a = m.joints()[2].axis;
    assert!((a - Vector3::new(1.0, 2.0, -0.5) / 5.25f64.sqrt()).norm() < 1e-15);
    assert_eq!(m.joints()[1].axis, Vector3::new(0.0, 1.0, 0.0));
    // Tool merged into body 2 (l3), every link still a frame.
    assert!((m.joints()[2].inertia.mass - 1.35).abs() < 1e-15);
    assert_eq!(m.frame_names().count(), 8);
    let tip = m.frame_id("tip").unwrap();
    assert_eq!(m.frame(tip).unwrap().body, Some(2));
    assert_eq!(m.damping(), &[0.5, 2.0, 0.0, 0.1, 0.0]);
    assert_eq!(m.friction(), &[0.1, 0.0, 0.0, 0.0, 0.0]);
}

#[test]
fn rnea_aba_crba_consistency() {
    let m = model();
    let mut d = m.create_data::<f64>();
    for (q, v, tau) in samples() {
        // ABA then RNEA round trip (1e-10).
        let ddq = aba(&m, &mut d, &q, &v, &tau).unwrap().to_vec();
        let tau2 = rnea(&m, &mut d, &q, &v, &ddq).unwrap().to_vec();
        assert_close("rnea(aba)", &tau2, &tau, 1e-10);
        // ABA vs CRBA + Cholesky (1e-10).
        let ddq2 = forward_dynamics_crba(&m, &mut d, &q, &v, &tau)
            .unwrap()
            .to_vec();
        assert_close("aba vs crba", &ddq, &ddq2, 1e-10);
        // M symmetric (1e-12) and positive definite.
        let mm = crba(&m, &mut d, &q).unwrap().clone();
        assert!((&mm - mm.transpose()).amax() <= 1e-12);
        assert!(mm.clone().cholesky().is_some(), "M not SPD at q = {q:?}");
        // RNEA(q, 0, 0) = g(q) (1e-12).
        let zero = vec![0.0; 5];
        let g0 = rnea(&m, &mut d, &q, &zero, &zero).unwrap().to_vec();
        let g = gravity_torque(&m, &mut d, &q).unwrap().to_vec();
        assert_close("gravity", &g0, &g, 1e-12);
        // RNEA(q, v, a) = M a + h(q, v) (1e-10).
        let a = ddq.iter().map(|x| 0.3 * x + 0.1).collect::<Vec<_>>();
        let t = rnea(&m, &mut d, &q, &v, &a).unwrap().to_vec();
        let h = DVector::from_column_slice(nonlinear_effects(&m, &mut d, &q, &v).unwrap());
        let expect = &mm * DVector::from_column_slice(&a) + h;
        assert_close("rnea = M a + h", &t, expect.as_slice(), 1e-10);
        // Kinetic energy ½ vᵀ M v = Σ ½ vᵢ·(Iᵢ vᵢ) from the body velocities of RNEA.
        rnea(&m, &mut d, &q, &v, &a).unwrap();
        let vv = DVector::from_column_slice(&v);
        let ke_m = 0.5 * vv.dot(&(&mm * &vv));
        let ke_b: f64 = m
            .joints()
            .iter()
            .zip(&d.v)
            .map(|(j, vb)| {
                let i = spatial_inertia(j.inertia.mass, &j.inertia.com, &j.inertia.inertia);
                0.5 * vb.dot(&(i * vb))
            })
            .sum();
        assert!(
            (ke_m - ke_b).abs() <= 1e-12 * ke_m.max(1.0),
            "{ke_m} vs {ke_b}"
        );
    }
}

#[test]
fn damping_option_and_gravity_setting() {
    let mut m = model();
    let (q, v, tau) = samples().remove(3);
    let mut d = m.create_data::<f64>();
    let t_plain = rnea(&m, &mut d, &q, &v, &tau).unwrap().to_vec();
    m.set_apply_damping(true);
    let t_damp = rnea(&m, &mut d, &q, &v, &tau).unwrap().to_vec();
    let expect: Vec<f64> = (0..5).map(|i| t_plain[i] + m.damping()[i] * v[i]).collect();
    assert_close("damped rnea", &t_damp, &expect, 1e-12);
    let ddq = aba(&m, &mut d, &q, &v, &tau).unwrap().to_vec();
    let back = rnea(&m, &mut d, &q, &v, &ddq).unwrap().to_vec();
    assert_close("damped rnea(aba)", &back, &tau, 1e-10);
    let ddq2 = forward_dynamics_crba(&m, &mut d, &q, &v, &tau)
        .unwrap()
        .to_vec();
    assert_close("damped aba vs crba", &ddq, &ddq2, 1e-10);
    let g_z = gravity_torque(&m, &mut d, &q).unwrap().to_vec();
    m.set_gravity(Vector3::zeros()).unwrap();
    let g = gravity_torque(&m, &mut d, &q).unwrap();
    assert!(g.iter().all(|x| x.abs() < 1e-15));
    // Gravity along −y instead: g(q) changes but stays consistent with RNEA.
    m.set_gravity(Vector3::new(0.0, -9.81, 0.0)).unwrap();
    // A non-finite gravity is an error naming the field, and leaves the model's gravity.
    for bad in [f64::NAN, f64::INFINITY] {
        match m.set_gravity(Vector3::new(0.0, bad, 0.0)) {
            Err(ddpkit_rbd::RbdError::NonFinite {
                element: "model",
                field: "gravity",
                value,
                ..
            }) => assert!(value.to_bits() == bad.to_bits()),
            other => panic!("{other:?}"),
        }
        assert_eq!(m.gravity(), Vector3::new(0.0, -9.81, 0.0));
    }
    let g = gravity_torque(&m, &mut d, &q).unwrap().to_vec();
    let zero = vec![0.0; 5];
    let g0 = rnea(&m, &mut d, &q, &zero, &zero).unwrap().to_vec();
    assert_close("gravity -y", &g, &g0, 1e-12);
    // It changed (the default is along −z) …
    assert!(
        g.iter().zip(&g_z).any(|(a, b)| (a - b).abs() > 1e-2),
        "{g:?} vs {g_z:?}"
    );
    // … and g(q) is linear in the gravity vector: (0, −9.81, −9.81) gives the sum of the two.
    m.set_gravity(Vector3::new(0.0, -9.81, -9.81)).unwrap();
    let g_yz = gravity_torque(&m, &mut d, &q).unwrap().to_vec();
    let sum: Vec<f64> = g.iter().zip(&g_z).map(|(a, b)| a + b).collect();
    assert_close("gravity -y -z = sum", &g_yz, &sum, 1e-12);
}

fn dual(x: &[f64], dir: Option<usize>) -> Vec<Dual64> {
    x.iter()
        .enumerate()
        .map(|(k, &xi)| Dual64::new(xi, if Some(k) == dir { 1.0 } else { 0.0 }))
        .collect()
}

#[test]
fn ad_derivatives_match_central_differences() {
    let m = model();
    let mut df = m.create_data::<f64>();
    let mut dd = m.create_data::<Dual64>();
    let h = 1e-6;
    let tip = m.frame_id("tip").unwrap();
    let mut jac = DMatrix::zeros(3, 5);
    for (q, v, tau) in samples().into_iter().take(6) {
        for which in 0..3 {
            for k in 0..5 {
                let ad: Vec<f64> = {
                    let qd = dual(&q, (which == 0).then_some(k));
                    let vd = dual(&v, (which == 1).then_some(k));
                    let td = dual(&tau, (which == 2).then_some(k));
                    aba(&m, &mut dd, &qd, &vd, &td)
                        .unwrap()
                        .iter()
                        .map(|x| x.eps)
                        .collect()
                };
                let mut eval = |s: f64| -> Vec<f64> {
                    let mut z = [q.clone(), v.clone(), tau.clone()];
                    z[which][k] += s;
                    aba(&m, &mut df, &z[0], &z[1], &z[2]).unwrap().to_vec()
                };
                let (p, n) = (eval(h), eval(-h));
                let fd: Vec<f64> = p.iter().zip(&n).map(|(a, b)| (a - b) / (2.0 * h)).collect();
                assert_close(&format!("d aba / d z[{which}][{k}]"), &ad, &fd, 1e-6);
            }
        }
        // Frame position: AD vs FD vs analytic Jacobian.
        frame_position_jacobian(&m, &mut df, &q, tip, &mut jac).unwrap();
        for k in 0..5 {
            forward_kinematics(&m, &mut dd, &dual(&q, Some(k))).unwrap();
            let (_, p) = frame_placement(&m, &dd, tip).unwrap();
            let ad: Vec<f64> = p.iter().map(|x| x.eps).collect();
            let mut pos = |s: f64| {
                let mut qq = q.clone();
                qq[k] += s;
                forward_kinematics(&m, &mut df, &qq).unwrap();
                frame_placement(&m, &df, tip).unwrap().1
            };
            let fd = (pos(h) - pos(-h)) / (2.0 * h);
            assert_close("d p_tip / dq (AD vs FD)", &ad, fd.as_slice(), 1e-6);
            let col: Vec<f64> = jac.column(k).iter().copied().collect();
            assert_close("d p_tip / dq (AD vs Jacobian)", &col, &ad, 1e-12);
        }
    }
}

/// The hand-merged equivalent of `l3` + `tool` (+ massless `tip`), computed here with an
/// independent implementation (nalgebra's Euler angles, explicit parallel-axis theorem).
fn hand_merged_l3() -> String {
    let rot = |r: f64, p: f64, y: f64| *Rotation3::from_euler_angles(r, p, y).matrix();
    let inertia = |xx, xy, xz, yy, yz, zz| Matrix3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz);
    // l3's own inertial in the l3 frame.
    let (m3, c3) = (0.9, Vector3::new(0.01, 0.03, 0.12));
    let r3 = rot(-0.2, 0.1, 0.6);
    let i3 = r3 * inertia(0.011, 0.0004, -0.0007, 0.013, 0.0011, 0.006) * r3.transpose();
    // Tool inertial in the tool frame, then in the l3 frame through jf.
    let (rf, pf) = (rot(0.7, -0.4, 1.1), Vector3::new(0.05, 0.1, 0.15));
    let rt = rot(0.5, -0.3, 0.9);
    let mt = 0.45;
    let ct = rf * Vector3::new(0.03, -0.02, 0.05) + pf;
    let it = rf
        * (rt * inertia(0.004, -0.0003, 0.0002, 0.0035, 0.0001, 0.0025) * rt.transpose())
        * rf.transpose();
    let m = m3 + mt;
    let c = (c3 * m3 + ct * mt) / m;
    let pa = |mass: f64, ck: Vector3<f64>| {
        let d = ck - c;
        (Matrix3::identity() * d.dot(&d) - d * d.transpose()) * mass
    };
    let i = i3 + pa(m3, c3) + it + pa(mt, ct);
    format!(
        r#"<link name="l3">
    <inertial>
      <origin xyz="{} {} {}" rpy="0 0 0"/>
      <mass value="{}"/>
      <inertia ixx="{}" ixy="{}" ixz="{}" iyy="{}" iyz="{}" izz="{}"/>
    </inertial>
  </link>"#,
        c.x,
        c.y,
        c.z,
        m,
        i[(0, 0)],
        i[(0, 1)],
        i[(0, 2)],
        i[(1, 1)],
        i[(1, 2)],
        i[(2, 2)]
    )
}

#[test]
fn fixed_joint_merge_is_exact() {
    let auto = model();
    let manual = Model::from_urdf_str(&arm_urdf(&hand_merged_l3(), "")).unwrap();
    assert_eq!(manual.nv(), 5);
    assert_eq!(manual.frame_names().count(), 6);
    let (mut da, mut dm) = (auto.create_data::<f64>(), manual.create_data::<f64>());
    let l3a = auto.frame_id("l3").unwrap();
    let l3m = manual.frame_id("l3").unwrap();
    for (q, v, tau) in samples() {
        let ta = rnea(&auto, &mut da, &q, &v, &tau).unwrap().to_vec();
        let tm = rnea(&manual, &mut dm, &q, &v, &tau).unwrap().to_vec();
        assert_close("rnea merged", &ta, &tm, 1e-12);
        let aa = aba(&auto, &mut da, &q, &v, &tau).unwrap().to_vec();
        let am = aba(&manual, &mut dm, &q, &v, &tau).unwrap().to_vec();
        assert_close("aba merged", &aa, &am, 1e-12);
        let ma = crba(&auto, &mut da, &q).unwrap().clone();
        let mm = crba(&manual, &mut dm, &q).unwrap().clone();
        assert_close("crba merged", ma.as_slice(), mm.as_slice(), 1e-12);
        forward_kinematics(&auto, &mut da, &q).unwrap();
        forward_kinematics(&manual, &mut dm, &q).unwrap();
        let (ra, pa) = frame_placement(&auto, &da, l3a).unwrap();
        let (rm, pm) = frame_placement(&manual, &dm, l3m).unwrap();
        assert!((ra - rm).amax() < 1e-15 && (pa - pm).amax() < 1e-15);
    }
}

/// `rnea_vjp` (the adjoint sweep, f64) against `Σₖ νₖ ∂τₖ/∂yⱼ` by one `Dual64` RNEA pass per
/// direction `yⱼ` of `(q, v, a)`, with and without damping: two exact computations, 1e-10.
#[test]
fn rnea_vjp_matches_forward_mode() {
    let mut model = model();
    let n = model.nv();
    let mut rng = Lcg(31);
    for damping in [false, true] {
        model.set_apply_damping(damping);
        let mut d = model.create_data::<f64>();
        let mut d1 = model.create_data::<Dual64>();
        for (q, v, a) in samples().into_iter().take(8) {
            let nu = rng.vec(n, 3.0);
            ddpkit_rbd::rnea_vjp(&model, &mut d, &q, &v, &a, &nu).unwrap();
            let mut want = vec![0.0; 3 * n];
            for j in 0..3 * n {
                let seed = |x: &[f64], off: usize| -> Vec<Dual64> {
                    (0..n)
                        .map(|i| Dual64::new(x[i], f64::from(off + i == j)))
                        .collect()
                };
                let tau = rnea(
                    &model,
                    &mut d1,
                    &seed(&q, 0),
                    &seed(&v, n),
                    &seed(&a, 2 * n),
                )
                .unwrap()
                .to_vec();
                want[j] = (0..n).map(|k| nu[k] * tau[k].eps).sum();
            }
            assert_close("∂φ/∂q", d.rnea_grad_q.as_slice(), &want[..n], 1e-10);
            assert_close("∂φ/∂v", d.rnea_grad_v.as_slice(), &want[n..2 * n], 1e-10);
            assert_close("∂φ/∂a", d.rnea_grad_a.as_slice(), &want[2 * n..], 1e-10);
        }
    }
    let mut d = model.create_data::<f64>();
    let (z4, z5) = ([0.0; 4], [0.0; 5]);
    for (q, v, a, nu) in [
        (&z4[..], &z5[..], &z5[..], &z5[..]),
        (&z5, &z4, &z5, &z5),
        (&z5, &z5, &z4, &z5),
        (&z5, &z5, &z5, &z4),
    ] {
        assert!(ddpkit_rbd::rnea_vjp(&model, &mut d, q, v, a, nu).is_err());
    }
}

/// The arm's contracted second-order term (forward-over-reverse RNEA adjoint on dense duals)
/// against the generic hyper-dual reference through ABA, on this irregular arm (prismatic and
/// skewed axes, a branch, damping on): 1e-9 relative; and the solver's path with `f_x`, `f_u`
/// given equal to it, 1e-9 relative.
#[test]
fn contracted_hessian_fast_path_matches_reference_on_tree_arm() {
    use ddpkit_ad::{Discretized, DynamicsDerivatives, Integrator};
    use ddpkit_rbd::ocp::ArmDynamics;
    let mut m = model();
    m.set_apply_damping(true);
    let n = m.nv();
    let dynamics =
        Discretized::new(ArmDynamics::new(m), Integrator::SemiImplicitEuler, 0.01).unwrap();
    let mut e = DynamicsDerivatives::new(&dynamics);
    let mut rng = Lcg(5);
    for (q, v, tau) in samples().into_iter().take(5) {
        let x: Vec<f64> = q.iter().chain(&v).copied().collect();
        let lam = rng.vec(2 * n, 3.0);
        check_contracted_hessian_three_ways(&mut e, &dynamics, &x, &tau, &lam, 1e-9);
    }
}

/// The arm's acceleration Jacobian (reverse mode: one f64 RNEA pass and an 8-lane adjoint sweep,
/// M from the same sweep) against its reference (one `Dual64` RNEA pass per direction, M by
/// CRBA) on this irregular arm with damping: 1e-12 relative to the largest entry.
#[test]
fn reverse_acceleration_jacobian_matches_reference_on_tree_arm() {
    use ddpkit_ad::num_dual::HyperDual64;
    use ddpkit_ad::{AdWorkspace, DenseDualWs, SecondOrderSystem};
    use ddpkit_linalg::Mat;
    use ddpkit_rbd::ocp::ArmDynamics;
    let mut m = model();
    m.set_apply_damping(true);
    let n = m.nv();
    let arm = ArmDynamics::new(m);
    let mut d0 = arm.create_data::<f64>();
    let mut d1 = arm.create_data::<Dual64>();
    let mut d2 = arm.create_data::<HyperDual64>();
    let mut d3 = arm.create_data::<DenseDualWs>();
    let (mut fast, mut reference) = (Mat::zeros(n, 3 * n), Mat::zeros(n, 3 * n));
    for (q, v, tau) in samples().into_iter().take(6) {
        let ws = AdWorkspace {
            real: &mut d0,
            dual: &mut d1,
            hyper: &mut d2,
            dense: &mut d3,
        };
        assert!(arm.acceleration_jacobian(ws, &q, &v, &tau, None, fast.as_mut()));
        let ws = AdWorkspace {
            real: &mut d0,
            dual: &mut d1,
            hyper: &mut d2,
            dense: &mut d3,
        };
        arm.acceleration_jacobian_reference(ws, &q, &v, &tau, reference.as_mut());
        assert_close_to_largest("∂a/∂z", &fast, &reference, 1e-12);
    }
}

/// The closed-form contracted frame-position Hessian `∇²_q(cᵀp_f)` equals forward-mode AD of
/// the analytic Jacobian (`Σ_r c_r ∂J_r/∂q_k`, Dual64) at every frame of the tree arm (revolute
/// and prismatic joints, skew axes, a branch), to 1e-12 relative to the largest entry.
#[test]
fn frame_position_hessian_matches_forward_mode_on_tree_arm() {
    let m = model();
    let n = m.nv();
    let mut df = m.create_data::<f64>();
    let mut dd = m.create_data::<Dual64>();
    let mut rng = Lcg(29);
    let (mut jac, mut hess) = (DMatrix::zeros(3, n), DMatrix::zeros(n, n));
    let mut jd = DMatrix::from_element(3, n, Dual64::from(0.0));
    let frames: Vec<String> = m.frames().iter().map(|f| f.name.clone()).collect();
    assert!(frames.len() >= 3);
    for name in &frames {
        let frame = m.frame_id(name).unwrap();
        for (q, _, _) in samples().into_iter().take(6) {
            let c = [rng.next(), rng.next(), rng.next()];
            frame_position_hessian(&m, &mut df, &q, frame, &c, &mut jac, &mut hess).unwrap();
            let mut reference = ddpkit_linalg::Mat::zeros(n, n);
            for k in 0..n {
                frame_position_jacobian(&m, &mut dd, &dual(&q, Some(k)), frame, &mut jd).unwrap();
                for i in 0..n {
                    reference[(i, k)] = (0..3).map(|r| c[r] * jd[(r, i)].eps).sum();
                }
            }
            let got = ddpkit_linalg::Mat::from_fn(n, n, |i, j| hess[(i, j)]);
            assert_close_to_largest(&format!("H({name})"), &got, &reference, 1e-12);
            let jac_ref = ddpkit_linalg::Mat::from_fn(3, n, |r, i| jd[(r, i)].re);
            let jac_got = ddpkit_linalg::Mat::from_fn(3, n, |r, i| jac[(r, i)]);
            assert_close_to_largest(&format!("J({name})"), &jac_got, &jac_ref, 1e-14);
        }
    }
    // Wrong output shape: a typed error, no panic.
    let mut small = DMatrix::zeros(n - 1, n);
    let tip = m.frame_id("tip").unwrap();
    let q = vec![0.1; n];
    assert!(frame_position_hessian(&m, &mut df, &q, tip, &[1.0; 3], &mut jac, &mut small).is_err());
}

/// `crba_derivative` (the hand-written tangent of CRBA, f64) against forward-mode AD of
/// `crba` on `Dual64` inputs `q + ε δq`, on this arm (prismatic joint, skewed axes, a branch)
/// and on the Panda, to 1e-12 of the largest entry; the mass matrix it returns is `crba`'s.
#[test]
fn crba_derivative_matches_forward_mode() {
    use ddpkit_rbd::crba_derivative;
    for (name, m) in [("tree arm", model()), ("panda", Model::panda())] {
        let n = m.nv();
        let mut rng = Lcg(11);
        let (mut d, mut d1) = (m.create_data::<f64>(), m.create_data::<Dual64>());
        for _ in 0..10 {
            let (q, dq) = (rng.vec(n, 1.5), rng.vec(n, 2.0));
            let qd: Vec<Dual64> = q
                .iter()
                .zip(&dq)
                .map(|(&a, &b)| Dual64::new(a, b))
                .collect();
            let ad = crba(&m, &mut d1, &qd).unwrap().clone();
            let mass = crba(&m, &mut d, &q).unwrap().clone();
            let dm = crba_derivative(&m, &mut d, &q, &dq).unwrap().clone();
            let scale = ad.iter().map(|x| x.eps.abs()).fold(0.0, f64::max);
            assert!(scale > 1e-3, "{name}: a trivial direction");
            for i in 0..n {
                for j in 0..n {
                    let (got, want) = (dm[(i, j)], ad[(i, j)].eps);
                    assert!(
                        (got - want).abs() <= 1e-12 * scale,
                        "{name}: δM[{i},{j}] {got:.15e} vs AD {want:.15e}"
                    );
                    assert!(
                        (d.mass_matrix[(i, j)] - mass[(i, j)]).abs() <= 1e-14 * mass.amax(),
                        "{name}: M[{i},{j}]"
                    );
                }
            }
        }
    }
}
