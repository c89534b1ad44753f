//! Every failure mode returns its own `RbdError` variant and a message naming the culprit.

use ddpkit_rbd::{aba, crba, frame_position_jacobian, rnea, FrameId, Model, RbdError};
use nalgebra::DMatrix;

const GOOD_INERTIAL: &str = r#"<inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>"#;

/// A two-link robot `base -[j1]-> l1` with replaceable joint type/axis and l1 inertial.
fn robot(joint_type: &str, axis: &str, l1_inertial: &str) -> String {
    format!(
        r#"<robot name="r">
  <link name="base"/>
  <link name="l1">{l1_inertial}</link>
  <joint name="j1" type="{joint_type}">
    <parent link="base"/><child link="l1"/>
    <axis xyz="{axis}"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
</robot>"#
    )
}

fn err(urdf: &str) -> RbdError {
    Model::from_urdf_str(urdf).expect_err("must be rejected")
}

#[test]
fn malformed_xml() {
    let e = err(r#"<robot name="r"><link name="a"></robot>"#);
    assert!(matches!(e, RbdError::UrdfParse { .. }), "{e:?}");
    assert!(
        e.to_string().contains("URDF parse error in <string>"),
        "{e}"
    );
}

#[test]
fn missing_file_names_the_file() {
    let e = Model::from_urdf_file("/nonexistent/dir/arm.urdf").unwrap_err();
    assert!(matches!(e, RbdError::Io { .. }), "{e:?}");
    assert!(e.to_string().contains("/nonexistent/dir/arm.urdf"), "{e}");
}

#[test]
fn parse_error_in_file_names_the_file() {
    let path = std::env::temp_dir().join(format!("ddpkit_rbd_bad_{}.urdf", std::process::id()));
    std::fs::write(&path, "<robot name=\"x\"><joint").unwrap();
    let e = Model::from_urdf_file(&path).unwrap_err();
    std::fs::remove_file(&path).ok();
    assert!(matches!(e, RbdError::UrdfParse { .. }), "{e:?}");
    assert!(e.to_string().contains(&path.display().to_string()), "{e}");
}

#[test]
fn unknown_frame_lists_the_name() {
    let m = Model::panda();
    let e = m.frame_id("panda_hand_tpc").unwrap_err();
    assert!(matches!(e, RbdError::UnknownFrame { .. }), "{e:?}");
    let msg = e.to_string();
    assert!(
        msg.contains("'panda_hand_tpc'") && msg.contains("panda_hand_tcp"),
        "{msg}"
    );
    let e = m.frame(FrameId(99)).unwrap_err();
    assert!(
        matches!(e, RbdError::FrameOutOfRange { id: 99, count: 13 }),
        "{e:?}"
    );
}

#[test]
fn floating_and_planar_joints_unsupported() {
    for kind in ["floating", "planar"] {
        let e = err(&robot(kind, "0 0 1", GOOD_INERTIAL));
        assert!(
            matches!(&e, RbdError::UnsupportedJoint { joint, kind: k } if joint == "j1" && k == kind),
            "{e:?}"
        );
        assert!(e.to_string().contains("joint 'j1'"), "{e}");
    }
}

/// A `<mimic>` joint is refused, naming both joints (it was solved as an independent joint).
#[test]
fn mimic_joints_unsupported() {
    let urdf = robot("revolute", "0 0 1", GOOD_INERTIAL).replace(
        "<axis xyz=\"0 0 1\"/>",
        "<axis xyz=\"0 0 1\"/><mimic joint=\"j0\" multiplier=\"1\" offset=\"0\"/>",
    );
    assert!(urdf.contains("<mimic"));
    let e = err(&urdf);
    assert!(
        matches!(&e, RbdError::UnsupportedMimic { joint, mimicked } if joint == "j1" && mimicked == "j0"),
        "{e:?}"
    );
    let msg = e.to_string();
    assert!(
        msg.contains("'j1'") && msg.contains("'j0'") && msg.contains("mimic"),
        "{msg}"
    );
}

#[test]
fn zero_axis() {
    let e = err(&robot("revolute", "0 0 0", GOOD_INERTIAL));
    assert!(
        matches!(&e, RbdError::ZeroAxis { joint } if joint == "j1"),
        "{e:?}"
    );
    assert!(e.to_string().contains("'j1'") && e.to_string().contains("axis"));
}

#[test]
fn negative_mass() {
    let inertial = r#"<inertial><mass value="-2"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>"#;
    let e = err(&robot("revolute", "0 0 1", inertial));
    assert!(
        matches!(&e, RbdError::InvalidMass { link, mass, .. } if link == "l1" && *mass == -2.0),
        "{e:?}"
    );
    assert!(
        e.to_string().contains("'l1'") && e.to_string().contains("mass"),
        "{e}"
    );
}

#[test]
fn massless_moving_body() {
    let e = err(&robot("revolute", "0 0 1", ""));
    assert!(
        matches!(&e, RbdError::InvalidMass { link, .. } if link == "l1"),
        "{e:?}"
    );
    assert!(e.to_string().contains("joint 'j1'"), "{e}");
}

#[test]
fn triangle_inequality_violated() {
    let inertial = r#"<inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.05"/></inertial>"#;
    let e = err(&robot("revolute", "0 0 1", inertial));
    assert!(
        matches!(&e, RbdError::InvalidInertia { link, .. } if link == "l1"),
        "{e:?}"
    );
    let msg = e.to_string();
    assert!(msg.contains("'l1'") && msg.contains("triangle"), "{msg}");
}

#[test]
fn inertia_not_positive_definite() {
    let inertial = r#"<inertial><mass value="1"/><inertia ixx="0.01" ixy="0.02" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>"#;
    let e = err(&robot("revolute", "0 0 1", inertial));
    assert!(
        matches!(&e, RbdError::InvalidInertia { link, .. } if link == "l1"),
        "{e:?}"
    );
    assert!(e.to_string().contains("positive semidefinite"), "{e}");
}

/// Valid models the loader refused before session 22: a massless link between two moving
/// joints (a pan-tilt yoke: what the pan joint moves is the head, so M(q) is well posed), and a
/// point mass (a massive link with zero rotational inertia). Against closed forms (Pinocchio
/// 3.9 gives the same numbers): the head of 1 kg with its centre 0.1 m along the tilt link's z
/// and I_c = diag(0.01, 0.02, 0.03) has M = diag(0.03, 0.02) for every tilt, gravity torque
/// (0, −m g l sin q₂) and, at τ = 0, q̈ = (0, m g l sin q₂ / 0.02); the 2 kg point mass 0.5 m
/// along x of a y-axis joint has M = m r² = 0.5 and g(q) = −m g r cos q.
#[test]
fn massless_intermediate_links_and_point_masses_load() {
    let gimbal = r#"<robot name="gimbal">
  <link name="base"/><link name="yoke"/>
  <link name="head"><inertial><origin xyz="0 0 0.1"/><mass value="1"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.03"/></inertial></link>
  <joint name="pan" type="revolute"><parent link="base"/><child link="yoke"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="10" velocity="2"/></joint>
  <joint name="tilt" type="revolute"><parent link="yoke"/><child link="head"/>
    <axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="10" velocity="2"/></joint>
</robot>"#;
    let m = Model::from_urdf_str(gimbal).unwrap();
    let mut d = m.create_data::<f64>();
    let g0 = 9.81;
    for q in [[0.3, 0.4], [-1.2, 0.9]] {
        let mm = crba(&m, &mut d, &q).unwrap().clone();
        let want = DMatrix::from_row_slice(2, 2, &[0.03, 0.0, 0.0, 0.02]);
        assert!((&mm - &want).abs().max() <= 1e-15, "{mm}");
        let g = rnea(&m, &mut d, &q, &[0.0; 2], &[0.0; 2]).unwrap().to_vec();
        let mgl = 1.0 * g0 * 0.1;
        assert!(
            g[0].abs() <= 1e-15 && (g[1] + mgl * q[1].sin()).abs() <= 1e-15,
            "{g:?}"
        );
        let a = aba(&m, &mut d, &q, &[0.0; 2], &[0.0; 2]).unwrap().to_vec();
        let want = mgl * q[1].sin() / 0.02;
        assert!(a[0].abs() <= 1e-13 && (a[1] - want).abs() <= 1e-13, "{a:?}");
    }
    let point = r#"<robot name="point">
  <link name="base"/>
  <link name="bob"><inertial><origin xyz="0.5 0 0"/><mass value="2"/>
    <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>
  <joint name="hinge" type="continuous"><parent link="base"/><child link="bob"/>
    <axis xyz="0 1 0"/></joint>
</robot>"#;
    let m = Model::from_urdf_str(point).unwrap();
    let mut d = m.create_data::<f64>();
    for q in [0.3, -2.0] {
        let mm = crba(&m, &mut d, &[q]).unwrap()[(0, 0)];
        assert!((mm - 0.5).abs() <= 1e-15, "{mm}");
        let g = rnea(&m, &mut d, &[q], &[0.0], &[0.0]).unwrap()[0];
        assert!((g + 2.0 * g0 * 0.5 * q.cos()).abs() <= 1e-14, "{g}");
    }
    // A joint that moves nothing with mass is still refused, also behind a massless chain.
    let empty = gimbal.replace(
        r#"<inertial><origin xyz="0 0 0.1"/><mass value="1"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.03"/></inertial>"#,
        "",
    );
    match Model::from_urdf_str(&empty) {
        Err(RbdError::InvalidMass { link, reason, .. }) => {
            assert_eq!(link, "yoke");
            assert!(reason.contains("joint 'pan' moves no inertia"), "{reason}");
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn non_finite_numbers_name_the_field() {
    let urdf = robot("revolute", "0 0 1", GOOD_INERTIAL)
        .replace("<axis", r#"<origin xyz="0 NaN 0" rpy="0 0 0"/><axis"#);
    let e = err(&urdf);
    assert!(
        matches!(&e, RbdError::NonFinite { element: "joint", name, field: "origin", .. } if name == "j1"),
        "{e:?}"
    );
    let inertial = r#"<inertial><mass value="1"/><inertia ixx="inf" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>"#;
    let e = err(&robot("revolute", "0 0 1", inertial));
    assert!(
        matches!(
            &e,
            RbdError::NonFinite {
                element: "link",
                field: "inertial.inertia",
                ..
            }
        ),
        "{e:?}"
    );
    assert!(e.to_string().contains("link 'l1'"), "{e}");
}

/// `robot()` with its `<limit>` replaced.
fn with_limit(joint_type: &str, limit: &str) -> String {
    robot(joint_type, "0 0 1", GOOD_INERTIAL).replace(
        r#"<limit lower="-1" upper="1" effort="1" velocity="1"/>"#,
        limit,
    )
}

#[test]
fn joint_limits_that_cannot_be_limits() {
    let cases: [(&str, &str, &str, f64, &str); 5] = [
        (
            "revolute",
            r#"<limit lower="1.5" upper="-1.5" effort="1" velocity="1"/>"#,
            "lower",
            1.5,
            "lower <= upper (upper=\"-1.5\")",
        ),
        (
            "prismatic",
            r#"<limit lower="inf" upper="inf" effort="1" velocity="1"/>"#,
            "lower",
            f64::INFINITY,
            "below +inf",
        ),
        (
            "revolute",
            r#"<limit lower="-inf" upper="-inf" effort="1" velocity="1"/>"#,
            "upper",
            f64::NEG_INFINITY,
            "above -inf",
        ),
        (
            "revolute",
            r#"<limit lower="-1" upper="1" effort="1" velocity="-2"/>"#,
            "velocity",
            -2.0,
            "velocity >= 0",
        ),
        (
            "continuous",
            r#"<limit effort="-0.5" velocity="1"/>"#,
            "effort",
            -0.5,
            "effort >= 0",
        ),
    ];
    for (kind, limit, field, value, expected) in cases {
        let e = err(&with_limit(kind, limit));
        match &e {
            RbdError::InvalidJointLimit {
                joint,
                field: f,
                value: v,
                ..
            } => {
                assert_eq!((joint.as_str(), *f, *v), ("j1", field, value), "{limit}");
            }
            other => panic!("{limit}: expected InvalidJointLimit, got {other:?}"),
        }
        let msg = e.to_string();
        assert!(
            msg.contains("joint 'j1'") && msg.contains(field) && msg.contains(expected),
            "{msg}"
        );
    }
    // Accepted: continuous joints ignore reversed position limits (the URDF specification
    // ignores them), a `<limit>` without lower and upper reads [0, 0], infinite ranges and
    // zero velocity and effort.
    for (kind, limit) in [
        (
            "continuous",
            r#"<limit lower="2" upper="-2" effort="1" velocity="1"/>"#,
        ),
        ("revolute", r#"<limit effort="0" velocity="0"/>"#),
        (
            "prismatic",
            r#"<limit lower="-inf" upper="inf" effort="1" velocity="inf"/>"#,
        ),
        (
            "revolute",
            r#"<limit lower="0.25" upper="0.25" effort="1" velocity="1"/>"#,
        ),
    ] {
        let m = Model::from_urdf_str(&with_limit(kind, limit))
            .unwrap_or_else(|e| panic!("{limit} must load: {e}"));
        assert_eq!(m.nq(), 1);
    }
    let m = Model::from_urdf_str(&with_limit(
        "revolute",
        r#"<limit lower="-0.5" upper="2" effort="3" velocity="4"/>"#,
    ))
    .unwrap();
    assert_eq!(
        (
            m.lower_limits(),
            m.upper_limits(),
            m.velocity_limits(),
            m.effort_limits()
        ),
        (&[-0.5][..], &[2.0][..], &[4.0][..], &[3.0][..])
    );
}

/// A joint without a `<limit>` element: refused for revolute and prismatic joints (the URDF
/// specification requires one, as urdfdom does); a continuous joint has no velocity or effort
/// limit (`+∞`). Before session 23 every such joint loaded with zeros (urdf-rs's default):
/// revolute joints locked to `[0, 0]`, continuous ones with velocity and effort limits 0.
/// A `<limit>` inside a `<transmission>`'s `<joint>` is not the joint's.
#[test]
fn joints_without_a_limit_element() {
    for kind in ["revolute", "prismatic"] {
        let e = err(&with_limit(kind, ""));
        assert_eq!(
            e,
            RbdError::MissingJointLimit {
                joint: "j1".into(),
                kind
            }
        );
        let msg = e.to_string();
        assert!(
            msg.starts_with(&format!("joint 'j1' is {kind} but has no <limit> element")),
            "{msg}"
        );
    }
    let m = Model::from_urdf_str(&with_limit("continuous", "")).unwrap();
    assert_eq!(
        (
            m.lower_limits(),
            m.upper_limits(),
            m.velocity_limits(),
            m.effort_limits()
        ),
        (
            &[f64::NEG_INFINITY][..],
            &[f64::INFINITY][..],
            &[f64::INFINITY][..],
            &[f64::INFINITY][..]
        )
    );
    // A written `<limit>` on a continuous joint keeps its numbers, zeros included.
    let m = Model::from_urdf_str(&with_limit(
        "continuous",
        r#"<limit effort="0" velocity="0"/>"#,
    ))
    .unwrap();
    assert_eq!(
        (m.velocity_limits(), m.effort_limits()),
        (&[0.0][..], &[0.0][..])
    );
    // The transmission's `<joint>` (with a `<limit>` of its own, not URDF but not refused by
    // the parser) does not lend the joint a limit; the file's joint still needs its own.
    let transmission = r#"<transmission name="t"><type>SimpleTransmission</type><joint name="j1"><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></transmission></robot>"#;
    let e = err(&with_limit("revolute", "").replace("</robot>", transmission));
    assert!(matches!(e, RbdError::MissingJointLimit { .. }), "{e:?}");
    let m = Model::from_urdf_str(
        &with_limit(
            "revolute",
            r#"<limit lower="-0.5" upper="2" effort="3" velocity="4"/>"#,
        )
        .replace("</robot>", &transmission.replace("<limit", "<nolimit")),
    )
    .unwrap();
    assert_eq!(m.velocity_limits(), &[4.0]);
    // `from_urdf_robot` cannot tell (a parsed `Robot` has the zeros): it loads as written.
    let robot = urdf_rs::read_from_string(&with_limit("revolute", "")).unwrap();
    let m = Model::from_urdf_robot(&robot).unwrap();
    assert_eq!(
        (m.lower_limits(), m.upper_limits()),
        (&[0.0][..], &[0.0][..])
    );
}

/// Negative `<dynamics>` coefficients are refused (a negative damping feeds energy in).
#[test]
fn negative_damping_or_friction() {
    for (dynamics, field, value) in [
        (r#"<dynamics damping="-0.5"/>"#, "damping", -0.5),
        (
            r#"<dynamics damping="0.1" friction="-2"/>"#,
            "friction",
            -2.0,
        ),
    ] {
        let urdf = with_limit(
            "revolute",
            &format!(r#"<limit lower="-1" upper="1" effort="1" velocity="1"/>{dynamics}"#),
        );
        let e = err(&urdf);
        assert_eq!(
            e,
            RbdError::InvalidJointDynamics {
                joint: "j1".into(),
                field,
                value
            }
        );
        assert_eq!(
            e.to_string(),
            format!("joint 'j1': <dynamics {field}=\"{value}\">: expected {field} >= 0")
        );
    }
    let ok = with_limit(
        "revolute",
        r#"<limit lower="-1" upper="1" effort="1" velocity="1"/><dynamics damping="0" friction="0"/>"#,
    );
    assert_eq!(Model::from_urdf_str(&ok).unwrap().damping(), &[0.0]);
}

#[test]
fn two_parents() {
    let urdf = format!(
        r#"<robot name="r">
  <link name="base"/>
  <link name="a">{GOOD_INERTIAL}</link>
  <link name="b">{GOOD_INERTIAL}</link>
  <joint name="ja" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/></joint>
  <joint name="jb" type="revolute"><parent link="base"/><child link="b"/><axis xyz="0 0 1"/></joint>
  <joint name="jab" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/></joint>
</robot>"#
    );
    let e = err(&urdf);
    assert!(
        matches!(&e, RbdError::MultipleParents { link, first, second } if link == "b" && first == "jb" && second == "jab"),
        "{e:?}"
    );
    assert!(e.to_string().contains("'b'"), "{e}");
}

#[test]
fn cycle() {
    // base is the root; a and b form a loop that is never reached from it.
    let urdf = format!(
        r#"<robot name="r">
  <link name="base"/>
  <link name="a">{GOOD_INERTIAL}</link>
  <link name="b">{GOOD_INERTIAL}</link>
  <joint name="jab" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/></joint>
  <joint name="jba" type="revolute"><parent link="b"/><child link="a"/><axis xyz="0 0 1"/></joint>
</robot>"#
    );
    let e = err(&urdf);
    assert!(
        matches!(&e, RbdError::Cycle { root, links } if root == "base" && links == &["a", "b"]),
        "{e:?}"
    );
    assert!(e.to_string().contains("cycle"), "{e}");
    // Pure cycle: no root at all.
    let urdf = format!(
        r#"<robot name="r">
  <link name="a">{GOOD_INERTIAL}</link>
  <link name="b">{GOOD_INERTIAL}</link>
  <joint name="jab" type="revolute"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/></joint>
  <joint name="jba" type="revolute"><parent link="b"/><child link="a"/><axis xyz="0 0 1"/></joint>
</robot>"#
    );
    assert!(matches!(err(&urdf), RbdError::NoRoot));
}

/// Name lists in errors stop after `NAMES_SHOWN` names and say how many more there are: 500
/// stray links (500 roots), and an unknown frame on a 500-link chain. The full names stay in
/// the error's fields.
#[test]
fn long_name_lists_are_cut() {
    let mut urdf = String::from(r#"<robot name="r">"#);
    for i in 0..500 {
        urdf += &format!(r#"<link name="stray{i}"/>"#);
    }
    urdf += "</robot>";
    let e = err(&urdf);
    let roots = match &e {
        RbdError::MultipleRoots { roots } => roots.len(),
        e => panic!("{e:?}"),
    };
    assert_eq!(roots, 500);
    assert_eq!(
        e.to_string(),
        format!(
            "several root links {}, … and 480 more; expected exactly one link that is never a \
             child",
            (0..20)
                .map(|i| format!("\"stray{i}\""))
                .collect::<Vec<_>>()
                .join(", ")
        )
    );
    let mut urdf = format!(r#"<robot name="r"><link name="l0">{GOOD_INERTIAL}</link>"#);
    for i in 1..500 {
        urdf += &format!(
            r#"<link name="l{i}">{GOOD_INERTIAL}</link><joint name="j{i}" type="continuous"><parent link="l{}"/><child link="l{i}"/><axis xyz="0 0 1"/></joint>"#,
            i - 1
        );
    }
    urdf += "</robot>";
    let m = Model::from_urdf_str(&urdf).unwrap();
    let msg = m.frame_id("tool").unwrap_err().to_string();
    assert!(
        msg.starts_with("unknown frame 'tool'; model frames are: l0, l1, l2,")
            && msg.ends_with(", l19, … and 480 more"),
        "{msg}"
    );
    assert_eq!(ddpkit_rbd::NAMES_SHOWN, 20);
}

#[test]
fn several_roots_and_unknown_links() {
    let urdf = format!(
        r#"<robot name="r"><link name="base"/><link name="stray"/><link name="a">{GOOD_INERTIAL}</link>
  <joint name="j" type="revolute"><parent link="base"/><child link="a"/><axis xyz="0 0 1"/></joint></robot>"#
    );
    let e = err(&urdf);
    assert!(
        matches!(&e, RbdError::MultipleRoots { roots } if roots == &["base", "stray"]),
        "{e:?}"
    );
    let urdf = r#"<robot name="r"><link name="base"/>
  <joint name="j" type="revolute"><parent link="base"/><child link="ghost"/><axis xyz="0 0 1"/></joint></robot>"#;
    let e = err(urdf);
    assert!(
        matches!(&e, RbdError::UnknownLink { joint, link } if joint == "j" && link == "ghost"),
        "{e:?}"
    );
    let urdf = r#"<robot name="r"><link name="base"/><link name="base"/></robot>"#;
    assert!(matches!(
        err(urdf),
        RbdError::DuplicateName {
            element: "link",
            ..
        }
    ));
}

#[test]
fn wrong_lengths() {
    let m = Model::panda();
    let mut d = m.create_data::<f64>();
    let q6 = [0.0; 6];
    let x7 = [0.0; 7];
    let e = rnea(&m, &mut d, &q6, &x7, &x7).unwrap_err();
    assert!(
        matches!(
            e,
            RbdError::Dimension {
                what: "q",
                expected: 7,
                got: 6
            }
        ),
        "{e:?}"
    );
    assert!(e.to_string().contains("q") && e.to_string().contains("expected 7, got 6"));
    let e = aba(&m, &mut d, &x7, &x7, &[0.0; 8]).unwrap_err();
    assert!(
        matches!(
            e,
            RbdError::Dimension {
                what: "tau",
                expected: 7,
                got: 8
            }
        ),
        "{e:?}"
    );
    assert!(matches!(
        crba(&m, &mut d, &q6).unwrap_err(),
        RbdError::Dimension { what: "q", .. }
    ));
    let tcp = m.frame_id("panda_hand_tcp").unwrap();
    let mut jac = DMatrix::zeros(3, 6);
    let e = frame_position_jacobian(&m, &mut d, &x7, tcp, &mut jac).unwrap_err();
    assert!(
        matches!(
            e,
            RbdError::Dimension {
                what: "jacobian columns",
                ..
            }
        ),
        "{e:?}"
    );
    // Data made for another model.
    let other = Model::from_urdf_str(&robot("revolute", "0 0 1", GOOD_INERTIAL)).unwrap();
    let mut d1 = other.create_data::<f64>();
    let e = rnea(&m, &mut d1, &x7, &x7, &x7).unwrap_err();
    assert!(matches!(e, RbdError::ForeignData { .. }), "{e:?}");
    // Even one of the same size: a second load of the Panda (the workspace caches the first
    // load's inertias and tree, so it must not be used with another model). A clone shares
    // the model's identity and its workspaces.
    let twin = Model::panda();
    let e = rnea(&twin, &mut d, &x7, &x7, &x7).unwrap_err();
    match &e {
        RbdError::ForeignData { model } => assert_eq!(model, twin.name()),
        other => panic!("{other:?}"),
    }
    assert!(e.to_string().contains("create_data"), "{e}");
    let e = crba(&twin, &mut d, &x7).unwrap_err();
    assert!(matches!(e, RbdError::ForeignData { .. }), "{e:?}");
    let clone = m.clone();
    let tau_clone = rnea(&clone, &mut d, &x7, &x7, &x7).unwrap().to_vec();
    let tau = rnea(&m, &mut d, &x7, &x7, &x7).unwrap().to_vec();
    assert_eq!(tau_clone, tau);
}

#[test]
fn urdf_parse_errors_give_line_and_column() {
    let nested = "<robot name=\"x\">\n  <link name=\"a\">\n  </lnk>\n</robot>\n";
    let e = ddpkit_rbd::Model::from_urdf_str(nested).unwrap_err();
    assert!(matches!(e, ddpkit_rbd::RbdError::UrdfParse { .. }));
    assert!(e.to_string().contains("line 3, column 3"), "{e}");
    let value = "<robot name=\"x\">\n <link name=\"a\"/>\n <joint name=\"j\" type=\"revolute\">\n  <origin xyz=\"0 0 abc\"/>\n </joint>\n</robot>\n";
    let e = ddpkit_rbd::Model::from_urdf_str(value).unwrap_err();
    assert!(e.to_string().contains("line 4"), "{e}");
}

/// A NaN in the mass matrix fails its Cholesky factorization (the test was `pivot ≤ 0`, false
/// for NaN, so `forward_dynamics_crba` returned NaN accelerations as a success).
#[test]
fn a_nan_mass_matrix_is_not_factored() {
    let model = Model::panda();
    let mut data = model.create_data::<f64>();
    let mut q = vec![0.1; 7];
    q[3] = f64::NAN;
    let z = vec![0.0; 7];
    match ddpkit_rbd::forward_dynamics_crba(&model, &mut data, &q, &z, &z) {
        Err(RbdError::NotPositiveDefinite { value, .. }) => assert!(value.is_nan()),
        other => panic!("{other:?}"),
    }
}

/// A joint's name given with a namespace prefix (`a:name`) is the joint's name for urdf-rs, and
/// so for the `<limit>` scan: the joint without one is refused, not loaded locked to [0, 0].
#[test]
fn a_prefixed_name_attribute_is_the_joints_name() {
    let urdf = with_limit("revolute", "")
        .replace("<robot name=\"r\">", "<robot name=\"r\" xmlns:a=\"urn:x\">")
        .replace("<joint name=\"j1\"", "<joint a:name=\"j1\"");
    assert!(urdf.contains("a:name=\"j1\""), "{urdf}");
    let e = err(&urdf);
    assert_eq!(
        e,
        RbdError::MissingJointLimit {
            joint: "j1".into(),
            kind: "revolute"
        }
    );
}

/// A joint that moves nothing is refused at load with the rule of its kind: a prismatic
/// joint needs mass in its subtree (rotational inertia does not resist a translation: a
/// massless slider carrying only inertia loaded and every ABA acceleration was NaN), a
/// revolute joint inertia about its own axis in its body or anything after it (a point
/// mass on the axis loaded, with the same NaN). The loadable neighbours of each case load.
#[test]
fn joints_that_move_nothing_are_refused_by_kind() {
    let slider = |inertial: &str| {
        format!(
            r#"<robot name="s">
  <link name="base"/>
  <link name="arm"><inertial><origin xyz="0.2 0 0"/><mass value="1"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>
  <link name="puck">{inertial}</link>
  <joint name="shoulder" type="continuous"><parent link="base"/><child link="arm"/>
    <axis xyz="0 0 1"/></joint>
  <joint name="slide" type="prismatic"><parent link="arm"/><child link="puck"/>
    <origin xyz="0.4 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-0.1" upper="0.1" effort="10" velocity="1"/></joint>
</robot>"#
        )
    };
    let spinning = r#"<inertial><mass value="0"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>"#;
    match Model::from_urdf_str(&slider(spinning)) {
        Err(RbdError::InvalidMass { link, reason, .. }) => {
            assert_eq!(link, "puck");
            assert!(
                reason.contains("prismatic joint 'slide' moves no mass"),
                "{reason}"
            );
        }
        other => panic!("{other:?}"),
    }
    // With mass it loads, and M's slider entry is that mass.
    let massive = spinning.replace(r#"<mass value="0"/>"#, r#"<mass value="0.5"/>"#);
    let m = Model::from_urdf_str(&slider(&massive)).unwrap();
    let mut d = m.create_data::<f64>();
    let mm = crba(&m, &mut d, &[0.3, 0.05]).unwrap().clone();
    assert!((mm[(1, 1)] - 0.5).abs() <= 1e-15, "{mm}");

    let hinge = |com: &str| {
        format!(
            r#"<robot name="h">
  <link name="base"/>
  <link name="bob"><inertial><origin xyz="{com}"/><mass value="1"/>
    <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>
  <joint name="spin" type="revolute"><parent link="base"/><child link="bob"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>"#
        )
    };
    match Model::from_urdf_str(&hinge("0 0 0.3")) {
        Err(RbdError::InvalidMass { link, reason, .. }) => {
            assert_eq!(link, "bob");
            assert!(reason.contains("joint 'spin' moves no inertia"), "{reason}");
        }
        other => panic!("{other:?}"),
    }
    // Off the axis: M = m r² = 0.04.
    let m = Model::from_urdf_str(&hinge("0.2 0 0.3")).unwrap();
    let mut d = m.create_data::<f64>();
    let mm = crba(&m, &mut d, &[0.7]).unwrap()[(0, 0)];
    assert!((mm - 0.04).abs() <= 1e-15, "{mm}");
}

/// Where the mass matrix is singular at some configurations only (a later body's mass swung
/// onto the first joint's axis), `aba` says so with `NotPositiveDefinite` at that joint, as
/// `forward_dynamics_crba` does, instead of returning NaN accelerations; elsewhere it agrees
/// with the CRBA route to 1e-12. A NaN state fails the same way.
#[test]
fn aba_refuses_a_singular_mass_matrix() {
    let urdf = r#"<robot name="z">
  <link name="base"/>
  <link name="yoke"/>
  <link name="bob"><inertial><origin xyz="0 0 0.3"/><mass value="1"/>
    <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial></link>
  <joint name="pan" type="continuous"><parent link="base"/><child link="yoke"/>
    <axis xyz="0 0 1"/></joint>
  <joint name="tilt" type="continuous"><parent link="yoke"/><child link="bob"/>
    <origin xyz="0 0 0.5"/><axis xyz="1 0 0"/></joint>
</robot>"#;
    let m = Model::from_urdf_str(urdf).unwrap();
    let mut d = m.create_data::<f64>();
    let z = [0.0; 2];
    // Tilt 0: the bob is on the pan axis, M₀₀ = 0.
    match aba(&m, &mut d, &[0.4, 0.0], &z, &z) {
        Err(RbdError::NotPositiveDefinite { pivot, value }) => {
            assert_eq!((pivot, value), (0, 0.0));
        }
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        ddpkit_rbd::forward_dynamics_crba(&m, &mut d, &[0.4, 0.0], &z, &z),
        Err(RbdError::NotPositiveDefinite { .. })
    ));
    // Tilted, M is positive definite: ABA and CRBA + Cholesky agree.
    let (q, v, tau) = ([0.4, 0.6], [0.3, -0.2], [0.1, 0.05]);
    let a = aba(&m, &mut d, &q, &v, &tau).unwrap().to_vec();
    let b = ddpkit_rbd::forward_dynamics_crba(&m, &mut d, &q, &v, &tau)
        .unwrap()
        .to_vec();
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() <= 1e-12 * y.abs().max(1.0), "{a:?} vs {b:?}");
    }
    match aba(&m, &mut d, &[0.4, f64::NAN], &z, &z) {
        Err(RbdError::NotPositiveDefinite { value, .. }) => assert!(value.is_nan()),
        other => panic!("{other:?}"),
    }
    // A subnormal inertia: D > 0, but 1/D overflows (the accelerations were inf and NaN).
    let tiny = urdf.replace(r#"<mass value="1"/>"#, r#"<mass value="1e-320"/>"#);
    let m = Model::from_urdf_str(&tiny).unwrap();
    let mut d = m.create_data::<f64>();
    match aba(&m, &mut d, &[0.4, 0.6], &z, &z) {
        Err(RbdError::NotPositiveDefinite { value, .. }) => {
            assert!(value > 0.0 && value < 1e-300, "{value:e}")
        }
        other => panic!("{other:?}"),
    }
}

/// An axis with components above 1.3e154 is normalised like any other (its squared norm
/// overflowed and the axis became (0, 0, 0): a joint that moves nothing), also where its norm
/// itself overflows (components near f64::MAX); the model equals the one with the small axis
/// of the same direction, bit for bit.
#[test]
fn huge_axes_are_normalised() {
    let inertial = r#"<inertial><origin xyz="0.1 0.2 0.3"/><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>"#;
    for (huge, unit) in [
        ("0 1e200 0", "0 1 0"),
        ("1e308 1e308 1e308", "1 1 1"),
        // Its norm, 1.1e308·√3, overflows itself.
        ("1.1e308 1.1e308 1.1e308", "1 1 1"),
        ("1.3e308 -1.3e308 0", "1 -1 0"),
        ("0 0 -1e300", "0 0 -1"),
    ] {
        let a = Model::from_urdf_str(&robot("revolute", huge, inertial)).unwrap();
        let b = Model::from_urdf_str(&robot("revolute", unit, inertial)).unwrap();
        let (ja, jb) = (&a.joints()[0], &b.joints()[0]);
        assert_eq!(ja.axis, jb.axis, "{huge}");
        assert!((ja.axis.norm() - 1.0).abs() <= 1e-15, "{huge}");
        let (mut da, mut db) = (a.create_data::<f64>(), b.create_data::<f64>());
        let qa = aba(&a, &mut da, &[0.3], &[0.1], &[0.2]).unwrap().to_vec();
        let qb = aba(&b, &mut db, &[0.3], &[0.1], &[0.2]).unwrap().to_vec();
        assert_eq!(qa, qb, "{huge}");
    }
}
