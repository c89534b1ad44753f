//! Property tests on random arms: proptest generates serial and branched (tree) arms as URDF
//! strings — random joint types (revolute, continuous, prismatic), random normalized axes,
//! random joint origins (xyz, rpy), random masses in [0.1, 5] with random centres of mass and
//! physically valid random inertias (`R·diag(a, b, c)·Rᵀ` whose principal moments come from
//! positive second moments of mass points, so they satisfy the triangle inequality strictly),
//! some mass-carrying fixed "tool" links merged into their parent — and random `q`, `v`, `τ`.
//!
//! Properties (tolerances `|x − y| ≤ tol·scale`, the scale stated at each check):
//! * `RNEA(q, v, ABA(q, v, τ)) = τ` (1e-9 relative);
//! * `M = CRBA(q)` symmetric (1e-12 relative), positive definite (Cholesky), and its columns
//!   are `RNEA(q, 0, e_j) − g(q)` (1e-9 relative);
//! * `RNEA(q, 0, 0) = gravity_torque(q)` (1e-12 relative);
//! * `Dual64` directional derivatives of ABA along every coordinate of `(q, v, τ)` equal
//!   central finite differences (1e-6 relative);
//! * the `HyperDual64` Hessian of `λᵀ ABA` equals central differences of the `Dual64` first
//!   derivatives (1e-5 relative) and is symmetric.

#![allow(clippy::needless_range_loop)]

use ddpkit_rbd::{aba, crba, gravity_torque, rnea, Data, Model};
use nalgebra::{DMatrix, Matrix3, Rotation3};
use num_dual::{Dual64, HyperDual64};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use std::fmt::Write as _;

/// Up to this many movable joints.
const MAX_DOF: usize = 6;

#[derive(Debug, Clone)]
struct LinkSpec {
    /// Maps to the parent: `floor(parent_pick · i)` among the links before it (0 = base).
    parent_pick: f64,
    /// 0 revolute, 1 prismatic, 2 continuous.
    kind: u8,
    axis: [f64; 3],
    xyz: [f64; 3],
    rpy: [f64; 3],
    mass: f64,
    com: [f64; 3],
    com_rpy: [f64; 3],
    /// Positive second moments `Σ m x², Σ m y², Σ m z²` about the centre of mass, per kg.
    second_moments: [f64; 3],
    /// A mass-carrying fixed child link (merged into this body), if `Some(mass)`.
    tool: Option<f64>,
}

#[derive(Debug, Clone)]
struct Arm {
    branched: bool,
    links: Vec<LinkSpec>,
}

fn triple(lo: f64, hi: f64) -> impl Strategy<Value = [f64; 3]> {
    [lo..hi, lo..hi, lo..hi]
}

fn link_spec() -> impl Strategy<Value = LinkSpec> {
    (
        0.0..1.0f64,
        0u8..3,
        triple(-1.0, 1.0).prop_filter("axis must not be tiny", |a| {
            (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt() > 0.2
        }),
        triple(-0.3, 0.3),
        triple(-3.2, 3.2),
        0.1..5.0f64,
        triple(-0.1, 0.1),
        triple(-3.2, 3.2),
        triple(1e-4, 0.02),
        prop::option::weighted(0.3, 0.05..1.0f64),
    )
        .prop_map(
            |(parent_pick, kind, axis, xyz, rpy, mass, com, com_rpy, second_moments, tool)| {
                LinkSpec {
                    parent_pick,
                    kind,
                    axis,
                    xyz,
                    rpy,
                    mass,
                    com,
                    com_rpy,
                    second_moments,
                    tool,
                }
            },
        )
}

fn arm() -> impl Strategy<Value = Arm> {
    (
        any::<bool>(),
        prop::collection::vec(link_spec(), 1..=MAX_DOF),
    )
        .prop_map(|(branched, links)| Arm { branched, links })
}

impl Arm {
    fn parent(&self, i: usize) -> usize {
        // Links are numbered 1..=n, 0 is the base.
        if self.branched {
            ((self.links[i - 1].parent_pick * i as f64) as usize).min(i - 1)
        } else {
            i - 1
        }
    }

    fn urdf(&self) -> String {
        let mut s = String::from("<?xml version=\"1.0\"?>\n<robot name=\"random_arm\">\n");
        s.push_str(
            "  <link name=\"l0\"><inertial><mass value=\"2.0\"/>\
             <inertia ixx=\"0.1\" ixy=\"0\" ixz=\"0\" iyy=\"0.1\" iyz=\"0\" izz=\"0.1\"/>\
             </inertial></link>\n",
        );
        for (k, l) in self.links.iter().enumerate() {
            let i = k + 1;
            let inertia = inertia_matrix(l.mass, &l.second_moments, &l.com_rpy);
            writeln!(
                s,
                "  <link name=\"l{i}\"><inertial><origin xyz=\"{} {} {}\" rpy=\"0 0 0\"/>\
                 <mass value=\"{}\"/>\
                 <inertia ixx=\"{}\" ixy=\"{}\" ixz=\"{}\" iyy=\"{}\" iyz=\"{}\" izz=\"{}\"/>\
                 </inertial></link>",
                l.com[0],
                l.com[1],
                l.com[2],
                l.mass,
                inertia[(0, 0)],
                inertia[(0, 1)],
                inertia[(0, 2)],
                inertia[(1, 1)],
                inertia[(1, 2)],
                inertia[(2, 2)],
            )
            .unwrap();
            let kind = ["revolute", "prismatic", "continuous"][l.kind as usize];
            writeln!(
                s,
                "  <joint name=\"j{i}\" type=\"{kind}\">\
                 <origin xyz=\"{} {} {}\" rpy=\"{} {} {}\"/>\
                 <parent link=\"l{}\"/><child link=\"l{i}\"/><axis xyz=\"{} {} {}\"/>\
                 <limit lower=\"-3\" upper=\"3\" effort=\"100\" velocity=\"10\"/></joint>",
                l.xyz[0],
                l.xyz[1],
                l.xyz[2],
                l.rpy[0],
                l.rpy[1],
                l.rpy[2],
                self.parent(i),
                l.axis[0],
                l.axis[1],
                l.axis[2],
            )
            .unwrap();
            if let Some(m) = l.tool {
                let inertia = inertia_matrix(m, &[0.002, 0.003, 0.001], &[0.3, -0.2, 0.7]);
                writeln!(
                    s,
                    "  <link name=\"tool{i}\"><inertial><origin xyz=\"0.05 -0.02 0.1\" rpy=\"0.2 0.1 -0.4\"/>\
                     <mass value=\"{m}\"/>\
                     <inertia ixx=\"{}\" ixy=\"{}\" ixz=\"{}\" iyy=\"{}\" iyz=\"{}\" izz=\"{}\"/>\
                     </inertial></link>\n  <joint name=\"f{i}\" type=\"fixed\">\
                     <origin xyz=\"0.1 0.0 0.05\" rpy=\"0.5 0 0.3\"/>\
                     <parent link=\"l{i}\"/><child link=\"tool{i}\"/></joint>",
                    inertia[(0, 0)],
                    inertia[(0, 1)],
                    inertia[(0, 2)],
                    inertia[(1, 1)],
                    inertia[(1, 2)],
                    inertia[(2, 2)],
                )
                .unwrap();
            }
        }
        s.push_str("</robot>\n");
        s
    }
}

/// `R·diag(a, b, c)·Rᵀ` with principal moments `a = m(s_y + s_z)`, `b = m(s_x + s_z)`,
/// `c = m(s_x + s_y)` from positive second moments: physically valid (triangle inequality
/// strict).
fn inertia_matrix(mass: f64, s: &[f64; 3], rpy: &[f64; 3]) -> Matrix3<f64> {
    let d = Matrix3::from_diagonal(&nalgebra::Vector3::new(
        mass * (s[1] + s[2]),
        mass * (s[0] + s[2]),
        mass * (s[0] + s[1]),
    ));
    let r = Rotation3::from_euler_angles(rpy[0], rpy[1], rpy[2]).into_inner();
    let i = r * d * r.transpose();
    // Exactly symmetric (the URDF stores one triangle).
    (i + i.transpose()) * 0.5
}

/// A random state: `q`, `v`, `τ` of length `MAX_DOF` each (truncated to the model's nv).
fn state() -> impl Strategy<Value = (Vec<f64>, Vec<f64>, Vec<f64>)> {
    (
        prop::collection::vec(-1.0..1.0f64, MAX_DOF),
        prop::collection::vec(-2.0..2.0f64, MAX_DOF),
        prop::collection::vec(-5.0..5.0f64, MAX_DOF),
    )
}

struct Case {
    model: Model,
    q: Vec<f64>,
    v: Vec<f64>,
    tau: Vec<f64>,
}

fn build(arm: &Arm, st: &(Vec<f64>, Vec<f64>, Vec<f64>)) -> Result<Case, TestCaseError> {
    let urdf = arm.urdf();
    let model = Model::from_urdf_str(&urdf)
        .map_err(|e| TestCaseError::fail(format!("valid random URDF rejected: {e}\n{urdf}")))?;
    let n = model.nv();
    prop_assert_eq!(n, arm.links.len());
    // Revolute angles in [−π, π], prismatic displacements in [−0.5, 0.5].
    let q = (0..n)
        .map(|i| {
            if model.joints()[i].kind.is_revolute() {
                st.0[i] * std::f64::consts::PI
            } else {
                st.0[i] * 0.5
            }
        })
        .collect();
    Ok(Case {
        model,
        q,
        v: st.1[..n].to_vec(),
        tau: st.2[..n].to_vec(),
    })
}

fn inf_norm(x: &[f64]) -> f64 {
    x.iter().fold(0.0, |m, v| m.max(v.abs()))
}

/// 64 cases, no failure files, and a fixed seed unless `PROPTEST_RNG_SEED` picks one: every
/// CI run checks the same arms (a failure is reproducible from the log), and a run with
/// `PROPTEST_RNG_SEED=<n>` explores others.
fn config() -> Config {
    let mut config = Config {
        cases: 64,
        failure_persistence: None,
        ..Config::default()
    };
    if std::env::var_os("PROPTEST_RNG_SEED").is_none() {
        config.rng_seed = RngSeed::Fixed(0xa7_3a_5e);
    }
    config
}

fn dual_aba(
    model: &Model,
    data: &mut Data<Dual64>,
    q: &[f64],
    v: &[f64],
    tau: &[f64],
    dir: usize,
) -> Vec<Dual64> {
    let n = q.len();
    let seed = |x: &[f64], off: usize| -> Vec<Dual64> {
        x.iter()
            .enumerate()
            .map(|(i, &xi)| Dual64::new(xi, if i + off == dir { 1.0 } else { 0.0 }))
            .collect()
    };
    let (qd, vd, td) = (seed(q, 0), seed(v, n), seed(tau, 2 * n));
    aba(model, data, &qd, &vd, &td).unwrap().to_vec()
}

/// Column `dir` of `∂ABA/∂(q, v, τ)` (one `Dual64` pass).
fn aba_directional(model: &Model, data: &mut Data<Dual64>, z: &[f64], dir: usize) -> Vec<f64> {
    let n = z.len() / 3;
    dual_aba(model, data, &z[..n], &z[n..2 * n], &z[2 * n..], dir)
        .iter()
        .map(|d| d.eps)
        .collect()
}

fn aba_f64(model: &Model, data: &mut Data<f64>, z: &[f64]) -> Vec<f64> {
    let n = z.len() / 3;
    aba(model, data, &z[..n], &z[n..2 * n], &z[2 * n..])
        .unwrap()
        .to_vec()
}

proptest! {
    #![proptest_config(config())]

    #[test]
    fn rnea_inverts_aba_and_mass_matrix_is_spd(arm in arm(), st in state()) {
        let Case { model, q, v, tau } = build(&arm, &st)?;
        let n = model.nv();
        let mut data = model.create_data::<f64>();
        let ddq = aba(&model, &mut data, &q, &v, &tau).unwrap().to_vec();
        prop_assert!(ddq.iter().all(|a| a.is_finite()), "ABA not finite: {ddq:?}");
        let tau2 = rnea(&model, &mut data, &q, &v, &ddq).unwrap().to_vec();
        let h = rnea(&model, &mut data, &q, &v, &vec![0.0; n]).unwrap().to_vec();
        // Scale: the size of the terms that cancel, τ and h(q, v).
        let scale = 1f64.max(inf_norm(&tau)).max(inf_norm(&h));
        for i in 0..n {
            prop_assert!(
                (tau2[i] - tau[i]).abs() <= 1e-9 * scale,
                "RNEA(ABA(τ))[{i}] = {} vs τ = {} (scale {scale})", tau2[i], tau[i]
            );
        }

        // Gravity: RNEA(q, 0, 0) = g(q).
        let zero = vec![0.0; n];
        let g_rnea = rnea(&model, &mut data, &q, &zero, &zero).unwrap().to_vec();
        let g = gravity_torque(&model, &mut data, &q).unwrap().to_vec();
        let gs = 1f64.max(inf_norm(&g));
        for i in 0..n {
            prop_assert!(
                (g_rnea[i] - g[i]).abs() <= 1e-12 * gs,
                "RNEA(q,0,0)[{i}] = {} vs gravity_torque = {}", g_rnea[i], g[i]
            );
        }

        // Mass matrix: symmetric, SPD, columns RNEA(q, 0, e_j) − g.
        let m: DMatrix<f64> = crba(&model, &mut data, &q).unwrap().clone();
        let ms = 1f64.max(m.amax());
        for i in 0..n {
            for j in 0..n {
                prop_assert!(
                    (m[(i, j)] - m[(j, i)]).abs() <= 1e-12 * ms,
                    "M not symmetric at ({i},{j}): {} vs {}", m[(i, j)], m[(j, i)]
                );
            }
        }
        let chol = nalgebra::Cholesky::new(m.clone());
        prop_assert!(chol.is_some(), "M not positive definite:\n{m}");
        let eig = nalgebra::SymmetricEigen::new(m.clone()).eigenvalues;
        prop_assert!(eig.min() > 0.0, "M eigenvalues {eig}");
        for j in 0..n {
            let mut e = vec![0.0; n];
            e[j] = 1.0;
            let col = rnea(&model, &mut data, &q, &zero, &e).unwrap().to_vec();
            for i in 0..n {
                let mij = col[i] - g[i];
                prop_assert!(
                    (mij - m[(i, j)]).abs() <= 1e-9 * ms.max(gs),
                    "RNEA(q,0,e_{j})−g [{i}] = {mij} vs M = {}", m[(i, j)]
                );
            }
        }
        // And M·ABA(τ) = τ − h.
        let mddq = &m * nalgebra::DVector::from_column_slice(&ddq);
        for i in 0..n {
            prop_assert!(
                (mddq[i] - (tau[i] - h[i])).abs() <= 1e-9 * scale,
                "M·ddq [{i}] = {} vs τ − h = {}", mddq[i], tau[i] - h[i]
            );
        }
    }

    #[test]
    fn aba_dual_derivatives_match_central_differences(arm in arm(), st in state()) {
        let Case { model, q, v, tau } = build(&arm, &st)?;
        let n = model.nv();
        let z: Vec<f64> = q.iter().chain(&v).chain(&tau).copied().collect();
        let mut d0 = model.create_data::<f64>();
        let mut d1 = model.create_data::<Dual64>();
        // The dual pass must also reproduce the value.
        let val = aba_f64(&model, &mut d0, &z);
        let dv = dual_aba(&model, &mut d1, &q, &v, &tau, 0);
        for i in 0..n {
            prop_assert!((dv[i].re - val[i]).abs() <= 1e-12 * 1f64.max(val[i].abs()));
        }
        let h = 1e-5;
        for c in 0..3 * n {
            let ad = aba_directional(&model, &mut d1, &z, c);
            let (mut zp, mut zm) = (z.clone(), z.clone());
            zp[c] += h;
            zm[c] -= h;
            let fp = aba_f64(&model, &mut d0, &zp);
            let fm = aba_f64(&model, &mut d0, &zm);
            let scale = 1f64.max(inf_norm(&ad));
            for i in 0..n {
                let fd = (fp[i] - fm[i]) / (2.0 * h);
                prop_assert!(
                    (ad[i] - fd).abs() <= 1e-6 * scale,
                    "∂ABA_{i}/∂z_{c}: AD {} vs FD {fd} (scale {scale})", ad[i]
                );
            }
        }
    }

    #[test]
    fn aba_hyperdual_hessian_matches_differences_of_duals(
        arm in arm(),
        st in state(),
        lambda in prop::collection::vec(-1.0..1.0f64, MAX_DOF),
    ) {
        let Case { model, q, v, tau } = build(&arm, &st)?;
        let n = model.nv();
        let nz = 3 * n;
        let lambda = &lambda[..n];
        let z: Vec<f64> = q.iter().chain(&v).chain(&tau).copied().collect();
        let mut d1 = model.create_data::<Dual64>();
        let mut d2 = model.create_data::<HyperDual64>();
        // H_ab = ∂²(λᵀABA)/∂z_a∂z_b from one HyperDual64 pass per ordered pair.
        let mut hess = DMatrix::<f64>::zeros(nz, nz);
        let mut grad = vec![0.0; nz];
        for a in 0..nz {
            for b in 0..nz {
                let zz: Vec<HyperDual64> = z
                    .iter()
                    .enumerate()
                    .map(|(i, &zi)| {
                        HyperDual64::new(
                            zi,
                            if i == a { 1.0 } else { 0.0 },
                            if i == b { 1.0 } else { 0.0 },
                            0.0,
                        )
                    })
                    .collect();
                let out = aba(&model, &mut d2, &zz[..n], &zz[n..2 * n], &zz[2 * n..])
                    .unwrap()
                    .to_vec();
                hess[(a, b)] = out.iter().zip(lambda).map(|(o, l)| o.eps1eps2 * l).sum();
                if b == 0 {
                    grad[a] = out.iter().zip(lambda).map(|(o, l)| o.eps1 * l).sum();
                }
            }
        }
        // Its first-order part equals the Dual64 gradient.
        for a in 0..nz {
            let g: f64 = aba_directional(&model, &mut d1, &z, a)
                .iter()
                .zip(lambda)
                .map(|(x, l)| x * l)
                .sum();
            prop_assert!((g - grad[a]).abs() <= 1e-12 * 1f64.max(g.abs()));
        }
        let hs = 1f64.max(hess.amax());
        for a in 0..nz {
            for b in 0..nz {
                prop_assert!(
                    (hess[(a, b)] - hess[(b, a)]).abs() <= 1e-10 * hs,
                    "H not symmetric at ({a},{b}): {} vs {}", hess[(a, b)], hess[(b, a)]
                );
            }
        }
        // Column b of H by central differences (along z_b) of the Dual64 gradient g_a.
        let h = 1e-5;
        for b in 0..nz {
            let (mut zp, mut zm) = (z.clone(), z.clone());
            zp[b] += h;
            zm[b] -= h;
            for a in 0..nz {
                let gp: f64 = aba_directional(&model, &mut d1, &zp, a)
                    .iter()
                    .zip(lambda)
                    .map(|(x, l)| x * l)
                    .sum();
                let gm: f64 = aba_directional(&model, &mut d1, &zm, a)
                    .iter()
                    .zip(lambda)
                    .map(|(x, l)| x * l)
                    .sum();
                let fd = (gp - gm) / (2.0 * h);
                prop_assert!(
                    (hess[(a, b)] - fd).abs() <= 1e-5 * hs,
                    "∂²(λᵀABA)/∂z_{a}∂z_{b}: HyperDual {} vs FD of Dual {fd} (scale {hs})",
                    hess[(a, b)]
                );
            }
        }
    }
}
