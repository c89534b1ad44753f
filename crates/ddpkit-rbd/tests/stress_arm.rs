//! A model that exercises what the Panda does not, against Pinocchio 3.9.0
//! (tests/fixtures/stress_arm.urdf, reference values from `stress_arm_reference.py`): a
//! massive root, fixed joints in the middle of the chain and at its end (one merged link
//! without an `<inertial>`), two prismatic joints (one along the non-unit axis (0, 2, 0)),
//! revolute axes along x, (1, 2, −0.5) and −z, a continuous joint without `<limit>`, a link
//! with three child joints, and roll-pitch-yaw on every joint origin and inertial.
//!
//! RNEA, gravity torque, ABA, the mass matrix, and the placement and position Jacobian of
//! every link's frame, at four random states; tolerance 1e-10 absolute (relative where the
//! reference exceeds 1). Joint values are matched by joint name: Pinocchio orders the joints
//! of a tree differently.

use ddpkit_rbd::{
    aba, crba, forward_kinematics, frame_placement, frame_position_jacobian, gravity_torque, rnea,
    Model,
};
use nalgebra::DMatrix;
use serde::Deserialize;
use std::collections::HashMap;

#[derive(Deserialize)]
struct Fixture {
    pinocchio: String,
    joints: Vec<String>,
    cases: Vec<Case>,
}

#[derive(Deserialize)]
struct Case {
    q: Vec<f64>,
    v: Vec<f64>,
    a: Vec<f64>,
    tau: Vec<f64>,
    rnea: Vec<f64>,
    gravity: Vec<f64>,
    aba: Vec<f64>,
    mass_matrix: Vec<Vec<f64>>,
    frames: HashMap<String, FrameRef>,
}

#[derive(Deserialize)]
struct FrameRef {
    p: Vec<f64>,
    #[serde(rename = "R")]
    r: Vec<Vec<f64>>,
    #[serde(rename = "J")]
    j: Vec<Vec<f64>>,
}

const TOL: f64 = 1e-10;

fn close(what: &str, got: f64, want: f64) {
    let err = (got - want).abs();
    assert!(
        err <= TOL * want.abs().max(1.0),
        "{what}: got {got:.15e}, want {want:.15e}, err {err:.3e}"
    );
}

#[test]
fn stress_arm_matches_pinocchio() {
    let fixture: Fixture =
        serde_json::from_str(include_str!("fixtures/stress_arm_reference.json")).unwrap();
    assert_eq!(fixture.pinocchio, "3.9.0");
    let model = Model::from_urdf_str(include_str!("fixtures/stress_arm.urdf")).unwrap();
    let n = model.nv();
    assert_eq!(n, fixture.joints.len());
    // perm[i]: the reference's index of the model's joint i.
    let perm: Vec<usize> = model
        .joint_names()
        .iter()
        .map(|name| fixture.joints.iter().position(|j| j == name).unwrap())
        .collect();
    let ours = |x: &[f64]| -> Vec<f64> { perm.iter().map(|&p| x[p]).collect() };
    let mut data = model.create_data::<f64>();
    let mut jac = DMatrix::zeros(3, n);
    let mut frames_checked = 0;
    for (c, case) in fixture.cases.iter().enumerate() {
        let (q, v, a, tau) = (ours(&case.q), ours(&case.v), ours(&case.a), ours(&case.tau));
        for (what, got, want) in [
            (
                "rnea",
                rnea(&model, &mut data, &q, &v, &a).unwrap().to_vec(),
                &case.rnea,
            ),
            (
                "gravity",
                gravity_torque(&model, &mut data, &q).unwrap().to_vec(),
                &case.gravity,
            ),
            (
                "aba",
                aba(&model, &mut data, &q, &v, &tau).unwrap().to_vec(),
                &case.aba,
            ),
        ] {
            for (i, g) in got.iter().enumerate() {
                close(
                    &format!("case {c} {what}[{}]", model.joint_names()[i]),
                    *g,
                    want[perm[i]],
                );
            }
        }
        let m = crba(&model, &mut data, &q).unwrap().clone();
        for i in 0..n {
            for j in 0..n {
                close(
                    &format!("case {c} M[{i},{j}]"),
                    m[(i, j)],
                    case.mass_matrix[perm[i]][perm[j]],
                );
            }
        }
        forward_kinematics(&model, &mut data, &q).unwrap();
        for (name, want) in &case.frames {
            let id = model.frame_id(name).unwrap();
            let (r, p) = frame_placement(&model, &data, id).unwrap();
            for k in 0..3 {
                close(&format!("case {c} {name} p[{k}]"), p[k], want.p[k]);
                for l in 0..3 {
                    close(
                        &format!("case {c} {name} R[{k},{l}]"),
                        r[(k, l)],
                        want.r[k][l],
                    );
                }
            }
            frame_position_jacobian(&model, &mut data, &q, id, &mut jac).unwrap();
            for k in 0..3 {
                for i in 0..n {
                    close(
                        &format!("case {c} {name} J[{k},{i}]"),
                        jac[(k, i)],
                        want.j[k][perm[i]],
                    );
                }
            }
            frames_checked += 1;
        }
    }
    // Every link of the URDF has a body frame in the reference: 13 links, four cases.
    assert_eq!(frames_checked, 13 * fixture.cases.len());
}
