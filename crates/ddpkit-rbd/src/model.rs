//! The immutable kinematic/inertial [`Model`], built from URDF.

use std::collections::{HashMap, HashSet};
use std::path::Path;

use nalgebra::{Matrix3, RealField, SymmetricEigen, Vector3};

use crate::data::Data;
use crate::error::RbdError;
use crate::spatial::{rpy, SE3};

/// The built-in Franka Panda URDF (see `models/README.md` for attribution).
pub const PANDA_URDF: &str = include_str!("../models/panda_arm.urdf");

/// The kind of a movable joint (one degree of freedom each).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// Rotation about `axis` by `q` radians, limited to `[lower, upper]`.
    Revolute,
    /// Unlimited rotation about `axis` (limits are `±∞`).
    Continuous,
    /// Translation along `axis` by `q` metres.
    Prismatic,
}

impl JointKind {
    /// True for revolute and continuous joints.
    pub fn is_revolute(self) -> bool {
        !matches!(self, JointKind::Prismatic)
    }
}

/// Mass properties of a rigid body: mass, centre of mass and rotational inertia about the
/// centre of mass, all in the body frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Inertia {
    /// Mass `m` (kg).
    pub mass: f64,
    /// Centre of mass `c` in body coordinates (m).
    pub com: Vector3<f64>,
    /// Rotational inertia `I_c` about the centre of mass, body axes (kg·m²).
    pub inertia: Matrix3<f64>,
}

impl Inertia {
    /// The zero inertia (no mass).
    pub fn zero() -> Self {
        Self {
            mass: 0.0,
            com: Vector3::zeros(),
            inertia: Matrix3::zeros(),
        }
    }

    /// Expresses this inertia (given in frame `b`) in frame `a` through `aMb = (R, p)`:
    /// `c_a = R c_b + p`, `I_a = R I_b Rᵀ` (still about the centre of mass).
    pub fn transformed(&self, a_m_b: &SE3<f64>) -> Self {
        Self {
            mass: self.mass,
            com: a_m_b.transform_point(&self.com),
            inertia: a_m_b.rotation * self.inertia * a_m_b.rotation.transpose(),
        }
    }

    /// Exact sum of two rigid inertias expressed in the same frame:
    /// `m = m₁ + m₂`, `c = (m₁c₁ + m₂c₂)/m`,
    /// `I = Σₖ I_k + m_k(‖d_k‖²·1 − d_k d_kᵀ)` with `d_k = c_k − c` (parallel-axis theorem).
    pub fn add(&self, other: &Self) -> Self {
        let mass = self.mass + other.mass;
        if mass == 0.0 {
            return Self {
                mass: 0.0,
                com: Vector3::zeros(),
                inertia: self.inertia + other.inertia,
            };
        }
        let com = (self.com * self.mass + other.com * other.mass) / mass;
        let shift = |k: &Self| {
            let d = k.com - com;
            (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * k.mass
        };
        Self {
            mass,
            com,
            inertia: self.inertia + shift(self) + other.inertia + shift(other),
        }
    }
}

/// One movable joint and the rigid body it carries (its child link plus every link
/// attached to it through fixed joints).
///
/// Joint `i` moves body `i`; `q[i]`, `v[i]` belong to it (`nq == nv`).
#[derive(Clone, Debug, PartialEq)]
pub struct Joint {
    /// URDF joint name.
    pub name: String,
    /// Joint kind.
    pub kind: JointKind,
    /// Index of the parent body, `None` if the parent is the (fixed) root link.
    pub parent: Option<usize>,
    /// Placement of the joint frame in the parent body frame at `q = 0`
    /// (accumulated fixed joints included).
    pub placement: SE3<f64>,
    /// Unit joint axis in the joint (= body) frame.
    pub axis: Vector3<f64>,
    /// Merged mass properties of the body, in body coordinates.
    pub inertia: Inertia,
    /// URDF name of the child link (the body frame's link).
    pub child_link: String,
    /// Lower position limit (`-∞` for continuous joints).
    pub lower: f64,
    /// Upper position limit (`+∞` for continuous joints).
    pub upper: f64,
    /// Velocity limit (URDF `<limit velocity>`; `+∞` for a continuous joint without a
    /// `<limit>` element).
    pub velocity_limit: f64,
    /// Effort limit (URDF `<limit effort>`; `+∞` for a continuous joint without a `<limit>`
    /// element).
    pub effort_limit: f64,
    /// Viscous damping coefficient (URDF `<dynamics damping>`).
    pub damping: f64,
    /// Coulomb friction (URDF `<dynamics friction>`), stored only, never applied.
    pub friction: f64,
}

/// Index of a frame in [`Model::frames`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct FrameId(pub usize);

/// A named frame (one per URDF link), rigidly attached to a body.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Link name.
    pub name: String,
    /// Body the frame is attached to, `None` for the fixed root (world).
    pub body: Option<usize>,
    /// Placement of the frame in the body frame (in the world frame if `body` is `None`).
    pub placement: SE3<f64>,
}

/// Immutable rigid-body model of a fixed-base kinematic tree (`f64` constants).
///
/// Bodies are numbered in depth-first order from the root, so `parent(i) < i`. The root
/// link is fixed to the world (its frame is the world frame); its own mass is irrelevant.
#[derive(Clone, Debug)]
pub struct Model {
    /// Identity of the loaded model, shared by its clones and kept by every [`Data`] made
    /// from it, so that an algorithm can tell a workspace of another model of the same size.
    id: u64,
    name: String,
    root_link: String,
    joints: Vec<Joint>,
    frames: Vec<Frame>,
    joint_names: Vec<String>,
    lower: Vec<f64>,
    upper: Vec<f64>,
    velocity_limits: Vec<f64>,
    effort_limits: Vec<f64>,
    damping: Vec<f64>,
    friction: Vec<f64>,
    gravity: Vector3<f64>,
    apply_damping: bool,
}

/// Source of [`Model`] identities: one per loaded model.
static NEXT_MODEL_ID: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

fn check_finite(
    element: &'static str,
    name: &str,
    field: &'static str,
    values: &[f64],
) -> Result<(), RbdError> {
    match values.iter().find(|x| !x.is_finite()) {
        Some(&value) => Err(RbdError::NonFinite {
            element,
            name: name.to_string(),
            field,
            value,
        }),
        None => Ok(()),
    }
}

fn check_not_nan(
    element: &'static str,
    name: &str,
    field: &'static str,
    values: &[f64],
) -> Result<(), RbdError> {
    match values.iter().find(|x| x.is_nan()) {
        Some(&value) => Err(RbdError::NonFinite {
            element,
            name: name.to_string(),
            field,
            value,
        }),
        None => Ok(()),
    }
}

/// The `<limit>` checks beyond NaN: `lower ≤ upper` with `lower < +∞` and `upper > −∞`
/// (position limits are ignored for continuous joints, as in the URDF specification), and
/// `velocity ≥ 0`, `effort ≥ 0`.
fn check_limit(joint: &str, kind: JointKind, lim: &urdf_rs::JointLimit) -> Result<(), RbdError> {
    let bad = |field, value, expected: String| RbdError::InvalidJointLimit {
        joint: joint.to_string(),
        field,
        value,
        expected,
    };
    if kind != JointKind::Continuous {
        if lim.lower == f64::INFINITY {
            return Err(bad("lower", lim.lower, "a lower limit below +inf".into()));
        }
        if lim.upper == f64::NEG_INFINITY {
            return Err(bad("upper", lim.upper, "an upper limit above -inf".into()));
        }
        if lim.lower > lim.upper {
            return Err(bad(
                "lower",
                lim.lower,
                format!("lower <= upper (upper=\"{}\")", lim.upper),
            ));
        }
    }
    if lim.velocity < 0.0 {
        return Err(bad("velocity", lim.velocity, "velocity >= 0".into()));
    }
    if lim.effort < 0.0 {
        return Err(bad("effort", lim.effort, "effort >= 0".into()));
    }
    Ok(())
}

fn pose_to_se3(
    element: &'static str,
    name: &str,
    field: &'static str,
    pose: &urdf_rs::Pose,
) -> Result<SE3<f64>, RbdError> {
    check_finite(element, name, field, &pose.xyz.0)?;
    check_finite(element, name, field, &pose.rpy.0)?;
    let [r, p, y] = pose.rpy.0;
    let [x, yy, z] = pose.xyz.0;
    Ok(SE3::new(rpy(r, p, y), Vector3::new(x, yy, z)))
}

/// Validates a link's `<inertial>` and returns it in link coordinates.
fn link_inertia(link: &urdf_rs::Link) -> Result<Inertia, RbdError> {
    let name = &link.name;
    let inertial = &link.inertial;
    let origin = pose_to_se3("link", name, "inertial.origin", &inertial.origin)?;
    let mass = inertial.mass.value;
    if !mass.is_finite() || mass < 0.0 {
        return Err(RbdError::InvalidMass {
            link: name.clone(),
            mass,
            reason: "inertial.mass must be finite and >= 0".into(),
        });
    }
    let i = &inertial.inertia;
    check_finite(
        "link",
        name,
        "inertial.inertia",
        &[i.ixx, i.ixy, i.ixz, i.iyy, i.iyz, i.izz],
    )?;
    let rot = Matrix3::new(
        i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz,
    );
    let eig = SymmetricEigen::new(rot).eigenvalues;
    let (l0, l1, l2) = (eig[0], eig[1], eig[2]);
    let scale = l0.abs() + l1.abs() + l2.abs();
    let tol = 1e-9 * scale;
    if eig.min() < -tol {
        return Err(RbdError::InvalidInertia {
            link: name.clone(),
            reason: format!(
                "inertial.inertia must be positive semidefinite, principal moments are ({l0}, {l1}, {l2})"
            ),
        });
    }
    // Triangle inequality of principal moments: each <= sum of the other two
    // (relative tolerance 1e-6 for rounded URDF figures).
    let tri_tol = 1e-6 * scale;
    if l0 > l1 + l2 + tri_tol || l1 > l0 + l2 + tri_tol || l2 > l0 + l1 + tri_tol {
        return Err(RbdError::InvalidInertia {
            link: name.clone(),
            reason: format!(
                "inertial.inertia violates the triangle inequality: principal moments \
                 ({l0}, {l1}, {l2}), each must be <= the sum of the other two"
            ),
        });
    }
    let local = Inertia {
        mass,
        com: Vector3::zeros(),
        inertia: rot,
    };
    Ok(local.transformed(&origin))
}

/// Line and column (1-based) of byte offset `pos` in `text`.
fn line_col(text: &str, pos: usize) -> (usize, usize) {
    let before = &text[..pos.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.chars().rev().take_while(|c| *c != '\n').count() + 1;
    (line, col)
}

/// Prefix a urdf-rs error message with where it happened: the position of the first XML syntax
/// error (found by a quick-xml scan), or else the line of the offending value when the message
/// quotes it (`… for [0 0 abc]`).
fn with_location(text: &str, message: &str) -> String {
    let mut reader = quick_xml::Reader::from_str(text);
    loop {
        match reader.read_event() {
            Ok(quick_xml::events::Event::Eof) => break,
            Ok(_) => {}
            Err(_) => {
                let pos = usize::try_from(reader.error_position()).unwrap_or(text.len());
                let (l, c) = line_col(text, pos);
                return format!("line {l}, column {c}: {message}");
            }
        }
    }
    if let (Some(a), Some(b)) = (message.rfind(" for ["), message.rfind(']')) {
        let quoted = &message[a + 6..b];
        if !quoted.trim().is_empty() {
            if let Some(pos) = text.find(quoted.trim()) {
                let (l, c) = line_col(text, pos);
                return format!("line {l}, column {c}: {message}");
            }
        }
    }
    message.to_string()
}

/// Names of the `<robot>`'s joints that have no `<limit>` child element. `urdf_rs::Joint`
/// cannot say: an absent `<limit>` reads as zero limits, the same as a written
/// `<limit lower="0" upper="0" effort="0" velocity="0"/>`. Only direct children of `<robot>`
/// count (a `<transmission>` also has `<joint>` elements). Called on text urdf-rs has parsed,
/// so XML errors cannot occur; if one did, the scan stops there.
fn joints_without_limit(text: &str) -> HashSet<String> {
    use quick_xml::events::{BytesStart, Event};
    // By local name, as urdf-rs's deserializer reads it (`a:name="j1"` names the joint j1).
    let name_of = |e: &BytesStart<'_>| -> Option<String> {
        e.attributes()
            .flatten()
            .find(|a| a.key.local_name().as_ref() == b"name")
            .and_then(|a| a.unescape_value().ok().map(|v| v.into_owned()))
    };
    let mut reader = quick_xml::Reader::from_str(text);
    let mut missing = HashSet::new();
    // Depth of the open elements (`<robot>`'s children are at 2) and the joint being read,
    // with whether a `<limit>` was seen in it.
    let mut depth = 0usize;
    let mut joint: Option<(Option<String>, bool)> = None;
    loop {
        let (e, empty) = match reader.read_event() {
            Ok(Event::Start(e)) => (e, false),
            Ok(Event::Empty(e)) => (e, true),
            Ok(Event::End(_)) => {
                if depth == 2 {
                    if let Some((Some(name), false)) = joint.take() {
                        missing.insert(name);
                    }
                }
                depth = depth.saturating_sub(1);
                continue;
            }
            Ok(Event::Eof) | Err(_) => break,
            Ok(_) => continue,
        };
        match (depth + 1, e.local_name().as_ref()) {
            // A self-closing `<joint/>` has no children, so no `<limit>`.
            (2, b"joint") if empty => missing.extend(name_of(&e)),
            (2, b"joint") => joint = Some((name_of(&e), false)),
            (3, b"limit") => {
                if let Some((_, seen)) = &mut joint {
                    *seen = true;
                }
            }
            _ => {}
        }
        if !empty {
            depth += 1;
        }
    }
    missing
}

impl Model {
    /// Parses a URDF document (see [`Model::from_urdf_robot`] for the rules). A joint without
    /// a `<limit>` element is refused when it is revolute or prismatic (the URDF specification
    /// requires one; urdfdom, and with it Pinocchio, refuses it too:
    /// [`RbdError::MissingJointLimit`]); a continuous one gets no velocity and effort limits
    /// (`+∞`).
    pub fn from_urdf_str(urdf: &str) -> Result<Model, RbdError> {
        let robot = urdf_rs::read_from_string(urdf).map_err(|e| RbdError::UrdfParse {
            source_name: "<string>".into(),
            message: with_location(urdf, &e.to_string()),
        })?;
        Self::from_urdf_parts(&robot, &joints_without_limit(urdf))
    }

    /// Reads and parses a URDF file; I/O and XML errors name the file. Joints without a
    /// `<limit>` element as in [`Model::from_urdf_str`].
    pub fn from_urdf_file(path: impl AsRef<Path>) -> Result<Model, RbdError> {
        let path = path.as_ref();
        // Refuse FIFOs and devices before opening: opening a FIFO blocks until a writer
        // appears, and reading `/dev/zero` never ends.
        match std::fs::metadata(path) {
            Ok(meta) if !meta.is_file() => {
                return Err(RbdError::Io {
                    path: path.display().to_string(),
                    message: "not a regular file".into(),
                })
            }
            _ => {}
        }
        let text = std::fs::read_to_string(path).map_err(|e| RbdError::Io {
            path: path.display().to_string(),
            message: e.to_string(),
        })?;
        let robot = urdf_rs::read_from_string(&text).map_err(|e| RbdError::UrdfParse {
            source_name: path.display().to_string(),
            message: with_location(&text, &e.to_string()),
        })?;
        Self::from_urdf_parts(&robot, &joints_without_limit(&text))
    }

    /// The built-in Franka Panda arm (7 revolute joints, hand and fingers frozen and merged
    /// into `panda_link7`; frames include `panda_hand` and `panda_hand_tcp`).
    pub fn panda() -> Model {
        // Invariant: the bundled file is fixed at compile time and loads (tested).
        Self::from_urdf_str(PANDA_URDF).expect("built-in Panda URDF is valid")
    }

    /// Builds the model from a parsed `urdf_rs::Robot`.
    ///
    /// * The root is the unique link that is never a child; it is fixed to the world.
    /// * Revolute, continuous and prismatic joints become bodies; fixed joints are merged
    ///   into their parent body (mass properties summed exactly), each link keeps a frame.
    /// * Joint origin `(xyz, rpy)` gives `parentMjoint = (Rz(y)Ry(p)Rx(r), xyz)`; the axis
    ///   is normalised.
    /// * Validation: finite numbers, mass ≥ 0, rotational inertia positive semidefinite and
    ///   within the triangle inequality for every link (a point mass, zero inertia, is
    ///   accepted), a proper tree, `<limit>` ranges and `<dynamics>` coefficients ≥ 0, and
    ///   every movable joint moving something (else `M(q)` has a zero diagonal entry at every
    ///   `q`): a prismatic joint some mass in its subtree (`Mᵢᵢ` is the subtree's mass), a
    ///   revolute or continuous joint either some inertia about its own axis in its body
    ///   (`aᵀI_c a + m‖a × c‖² > 0`, after merging fixed children) or any mass or inertia
    ///   in the bodies after it. A massless body with massive children (a pan-tilt yoke) is
    ///   fine. This is necessary, not complete: later bodies that stay on a revolute joint's
    ///   axis at every configuration leave `M(q)` singular everywhere, which shows at run
    ///   time ([`RbdError::NotPositiveDefinite`] from `aba` and `forward_dynamics_crba`).
    /// * Limits are taken as `urdf_rs` gives them: a parsed `Robot` does not say whether a
    ///   joint had a `<limit>` element, and one without reads as all zeros (a revolute joint
    ///   locked to `[0, 0]`, a continuous one with velocity and effort limits 0).
    ///   [`Model::from_urdf_str`] and [`Model::from_urdf_file`] see the text and do better.
    pub fn from_urdf_robot(robot: &urdf_rs::Robot) -> Result<Model, RbdError> {
        Self::from_urdf_parts(robot, &HashSet::new())
    }

    /// [`Model::from_urdf_robot`] knowing which joints had no `<limit>` element.
    fn from_urdf_parts(
        robot: &urdf_rs::Robot,
        without_limit: &HashSet<String>,
    ) -> Result<Model, RbdError> {
        // --- links ---
        let mut link_index: HashMap<&str, usize> = HashMap::new();
        for (k, l) in robot.links.iter().enumerate() {
            if link_index.insert(l.name.as_str(), k).is_some() {
                return Err(RbdError::DuplicateName {
                    element: "link",
                    name: l.name.clone(),
                });
            }
        }
        let nlinks = robot.links.len();
        // --- joints & topology ---
        let mut joint_names_seen: HashMap<&str, ()> = HashMap::new();
        let mut parent_joint: Vec<Option<usize>> = vec![None; nlinks];
        let mut children: Vec<Vec<usize>> = vec![Vec::new(); nlinks];
        for (jk, j) in robot.joints.iter().enumerate() {
            if joint_names_seen.insert(j.name.as_str(), ()).is_some() {
                return Err(RbdError::DuplicateName {
                    element: "joint",
                    name: j.name.clone(),
                });
            }
            match j.joint_type {
                urdf_rs::JointType::Revolute
                | urdf_rs::JointType::Continuous
                | urdf_rs::JointType::Prismatic
                | urdf_rs::JointType::Fixed => {}
                ref other => {
                    return Err(RbdError::UnsupportedJoint {
                        joint: j.name.clone(),
                        kind: format!("{other:?}").to_lowercase(),
                    })
                }
            }
            // A fixed joint has no coordinate to tie: its <mimic> changes nothing.
            if let (Some(m), false) = (&j.mimic, j.joint_type == urdf_rs::JointType::Fixed) {
                return Err(RbdError::UnsupportedMimic {
                    joint: j.name.clone(),
                    mimicked: m.joint.clone(),
                });
            }
            let lookup = |name: &str| {
                link_index
                    .get(name)
                    .copied()
                    .ok_or_else(|| RbdError::UnknownLink {
                        joint: j.name.clone(),
                        link: name.to_string(),
                    })
            };
            let p = lookup(&j.parent.link)?;
            let c = lookup(&j.child.link)?;
            if let Some(prev) = parent_joint[c] {
                return Err(RbdError::MultipleParents {
                    link: j.child.link.clone(),
                    first: robot.joints[prev].name.clone(),
                    second: j.name.clone(),
                });
            }
            parent_joint[c] = Some(jk);
            children[p].push(jk);
        }
        let roots: Vec<usize> = (0..nlinks).filter(|&k| parent_joint[k].is_none()).collect();
        let root = match roots.as_slice() {
            [] => return Err(RbdError::NoRoot),
            [r] => *r,
            _ => {
                return Err(RbdError::MultipleRoots {
                    roots: roots.iter().map(|&k| robot.links[k].name.clone()).collect(),
                })
            }
        };

        // --- depth-first traversal: bodies and link placements ---
        // For every link: (body index or None for the root body, placement in that body).
        let mut link_body: Vec<Option<(Option<usize>, SE3<f64>)>> = vec![None; nlinks];
        link_body[root] = Some((None, SE3::identity()));
        let mut joints: Vec<Joint> = Vec::new();
        let mut stack: Vec<usize> = children[root].iter().rev().copied().collect();
        while let Some(jk) = stack.pop() {
            let j = &robot.joints[jk];
            let p = link_index[j.parent.link.as_str()];
            let c = link_index[j.child.link.as_str()];
            // Invariant: the depth-first traversal from the root pushes a joint only after its
            // parent link was placed, so `link_body[p]` is set.
            let (pbody, pplace) = link_body[p].expect("parent visited first");
            let origin = pose_to_se3("joint", &j.name, "origin", &j.origin)?;
            let placement = pplace.compose(&origin);
            if j.joint_type == urdf_rs::JointType::Fixed {
                link_body[c] = Some((pbody, placement));
            } else {
                check_finite("joint", &j.name, "axis.xyz", &j.axis.xyz.0)?;
                let axis = Vector3::from(j.axis.xyz.0);
                // Normalised with the largest component factored out: `axis.norm()` squares
                // the components, and above about 1.3e154 its infinite norm turned the axis
                // into (0, 0, 0) (a joint that moves nothing); the norm itself, largest ×
                // ‖axis/largest‖, still overflows above about 1e308 and is only compared.
                let largest = axis.amax();
                let scaled = if largest > 0.0 { axis / largest } else { axis };
                let norm = largest * scaled.norm();
                if norm < 1e-12 {
                    return Err(RbdError::ZeroAxis {
                        joint: j.name.clone(),
                    });
                }
                let kind = match j.joint_type {
                    urdf_rs::JointType::Revolute => JointKind::Revolute,
                    urdf_rs::JointType::Continuous => JointKind::Continuous,
                    _ => JointKind::Prismatic,
                };
                let lim = &j.limit;
                let no_limit = without_limit.contains(&j.name);
                if no_limit && kind != JointKind::Continuous {
                    return Err(RbdError::MissingJointLimit {
                        joint: j.name.clone(),
                        kind: if kind == JointKind::Revolute {
                            "revolute"
                        } else {
                            "prismatic"
                        },
                    });
                }
                check_not_nan(
                    "joint",
                    &j.name,
                    "limit",
                    &[lim.lower, lim.upper, lim.velocity, lim.effort],
                )?;
                check_limit(&j.name, kind, lim)?;
                // A continuous joint without a `<limit>`: no velocity or effort limit.
                let (velocity_limit, effort_limit) = if no_limit {
                    (f64::INFINITY, f64::INFINITY)
                } else {
                    (lim.velocity, lim.effort)
                };
                let (damping, friction) = j
                    .dynamics
                    .as_ref()
                    .map_or((0.0, 0.0), |d| (d.damping, d.friction));
                check_finite("joint", &j.name, "dynamics.damping", &[damping])?;
                check_finite("joint", &j.name, "dynamics.friction", &[friction])?;
                for (field, value) in [("damping", damping), ("friction", friction)] {
                    if value < 0.0 {
                        return Err(RbdError::InvalidJointDynamics {
                            joint: j.name.clone(),
                            field,
                            value,
                        });
                    }
                }
                let (lower, upper) = if kind == JointKind::Continuous {
                    (f64::NEG_INFINITY, f64::INFINITY)
                } else {
                    (lim.lower, lim.upper)
                };
                let body = joints.len();
                joints.push(Joint {
                    name: j.name.clone(),
                    kind,
                    parent: pbody,
                    placement,
                    axis: scaled / scaled.norm(),
                    inertia: Inertia::zero(),
                    child_link: j.child.link.clone(),
                    lower,
                    upper,
                    velocity_limit,
                    effort_limit,
                    damping,
                    friction,
                });
                link_body[c] = Some((Some(body), SE3::identity()));
            }
            stack.extend(children[c].iter().rev().copied());
        }
        let unreached: Vec<String> = (0..nlinks)
            .filter(|&k| link_body[k].is_none())
            .map(|k| robot.links[k].name.clone())
            .collect();
        if !unreached.is_empty() {
            return Err(RbdError::Cycle {
                root: robot.links[root].name.clone(),
                links: unreached,
            });
        }

        // --- inertias (validated per link, merged per body) and frames ---
        let mut frames = Vec::with_capacity(nlinks);
        // Frames in traversal-independent (declaration) order.
        for (k, link) in robot.links.iter().enumerate() {
            let inertia = link_inertia(link)?;
            // Invariant: unreachable links (cycles, several roots) were rejected above with a
            // typed error, so the traversal placed every link.
            let (body, placement) = link_body[k].expect("all links reached");
            if let Some(b) = body {
                let merged = joints[b].inertia.add(&inertia.transformed(&placement));
                joints[b].inertia = merged;
            }
            frames.push(Frame {
                name: link.name.clone(),
                body,
                placement,
            });
        }
        // For each body, whether the bodies after it (its strict subtree) have any mass, and
        // any mass or inertia: parents come before their children, so one backward sweep
        // collects the subtrees.
        let n_b = joints.len();
        let (mut below_mass, mut below_inertia) = (vec![false; n_b], vec![false; n_b]);
        for b in (0..n_b).rev() {
            if let Some(p) = joints[b].parent {
                let i = &joints[b].inertia;
                below_mass[p] |= below_mass[b] || i.mass > 0.0;
                below_inertia[p] |= below_inertia[b] || i.mass > 0.0 || i.inertia.trace() > 0.0;
            }
        }
        for (b, j) in joints.iter().enumerate() {
            // Individually finite numbers can still overflow when composed (placements along a
            // chain, parallel-axis terms of far-away fixed children): reject instead of letting
            // every algorithm return NaN.
            let i = &j.inertia;
            if !(i.mass.is_finite()
                && i.com.iter().all(|v| v.is_finite())
                && i.inertia.iter().all(|v| v.is_finite()))
            {
                return Err(RbdError::InvalidInertia {
                    link: j.child_link.clone(),
                    reason:
                        "mass, centre of mass or inertia is not finite after merging fixed children"
                            .into(),
                });
            }
            if !(j.placement.translation.iter().all(|v| v.is_finite())
                && j.placement.rotation.iter().all(|v| v.is_finite()))
            {
                return Err(RbdError::NonFinite {
                    element: "joint",
                    name: j.name.clone(),
                    field: "origin (composed placement)",
                    value: j
                        .placement
                        .translation
                        .iter()
                        .copied()
                        .find(|v| !v.is_finite())
                        .unwrap_or(f64::NAN),
                });
            }
            // A joint that moves nothing with inertia gives M(q) a zero row at every q. A
            // massless body with massive children (a pan-tilt yoke, a link whose <inertial> is
            // left out) is fine: what the joint moves is the subtree. A prismatic joint's Mᵢᵢ
            // is its subtree's mass, whatever the rotational inertias; a revolute joint's own
            // body contributes aᵀI_c a + m‖a × c‖² (its axis a in the body frame), whatever
            // the joint angles, and the bodies after it their mass or inertia (at some
            // configurations). The rule is necessary, not complete: later bodies that stay on
            // the axis whatever the configuration (a prismatic joint along it carrying a point
            // mass on it) leave Mᵢᵢ = 0 at every q, which shows at run time
            // (`RbdError::NotPositiveDefinite`).
            let moves = match j.kind {
                JointKind::Prismatic => i.mass > 0.0 || below_mass[b],
                JointKind::Revolute | JointKind::Continuous => {
                    let a = j.axis;
                    let own = a.dot(&(i.inertia * a)) + i.mass * a.cross(&i.com).norm_squared();
                    own > 0.0 || below_inertia[b]
                }
            };
            if !moves {
                let reason = match j.kind {
                    JointKind::Prismatic => format!(
                        "prismatic joint '{}' moves no mass: its body (after merging its fixed children) and every body after it are massless (rotational inertia does not resist a translation)",
                        j.name
                    ),
                    _ => format!(
                        "joint '{}' moves no inertia: its body (after merging its fixed children) has none about the joint's axis (massless, or a point mass on the axis) and no body after it has mass or rotational inertia",
                        j.name
                    ),
                };
                return Err(RbdError::InvalidMass {
                    link: j.child_link.clone(),
                    mass: j.inertia.mass,
                    reason,
                });
            }
        }

        Ok(Model {
            id: NEXT_MODEL_ID.fetch_add(1, std::sync::atomic::Ordering::Relaxed),
            name: robot.name.clone(),
            root_link: robot.links[root].name.clone(),
            joint_names: joints.iter().map(|j| j.name.clone()).collect(),
            lower: joints.iter().map(|j| j.lower).collect(),
            upper: joints.iter().map(|j| j.upper).collect(),
            velocity_limits: joints.iter().map(|j| j.velocity_limit).collect(),
            effort_limits: joints.iter().map(|j| j.effort_limit).collect(),
            damping: joints.iter().map(|j| j.damping).collect(),
            friction: joints.iter().map(|j| j.friction).collect(),
            joints,
            frames,
            gravity: Vector3::new(0.0, 0.0, -9.81),
            apply_damping: false,
        })
    }

    /// The model's identity ([`Data`] made from this model or a clone of it carries it).
    pub(crate) fn id(&self) -> u64 {
        self.id
    }

    /// Allocates a workspace for scalar `T` (same as [`Data::new`]).
    pub fn create_data<T: RealField + Copy>(&self) -> Data<T> {
        Data::new(self)
    }

    /// The heap bytes of one [`create_data`](Model::create_data) workspace on `T`
    /// ([`Data::heap_bytes`]).
    pub fn data_bytes<T: RealField + Copy>(&self) -> u64 {
        Data::<T>::heap_bytes(self)
    }

    /// Robot name from the URDF.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Name of the root link (fixed to the world).
    pub fn root_link(&self) -> &str {
        &self.root_link
    }

    /// Dimension of the configuration `q` (equals [`Model::nv`]: one coordinate per joint).
    pub fn nq(&self) -> usize {
        self.joints.len()
    }

    /// Dimension of the velocity `v` (number of movable joints / bodies).
    pub fn nv(&self) -> usize {
        self.joints.len()
    }

    /// The movable joints, in body order (`parent < child`).
    pub fn joints(&self) -> &[Joint] {
        &self.joints
    }

    /// Movable joint names, in `q` order.
    pub fn joint_names(&self) -> &[String] {
        &self.joint_names
    }

    /// Lower position limits (`-∞` for continuous joints).
    pub fn lower_limits(&self) -> &[f64] {
        &self.lower
    }

    /// Upper position limits (`+∞` for continuous joints).
    pub fn upper_limits(&self) -> &[f64] {
        &self.upper
    }

    /// Velocity limits (`+∞` for a continuous joint without a `<limit>` element).
    pub fn velocity_limits(&self) -> &[f64] {
        &self.velocity_limits
    }

    /// Effort (torque/force) limits (`+∞` for a continuous joint without a `<limit>` element).
    pub fn effort_limits(&self) -> &[f64] {
        &self.effort_limits
    }

    /// Viscous damping coefficients (applied only if [`Model::apply_damping`]).
    pub fn damping(&self) -> &[f64] {
        &self.damping
    }

    /// Coulomb friction coefficients (stored, never applied).
    pub fn friction(&self) -> &[f64] {
        &self.friction
    }

    /// Gravity vector in world coordinates (default `(0, 0, −9.81)` m/s²).
    pub fn gravity(&self) -> Vector3<f64> {
        self.gravity
    }

    /// Sets the gravity vector in world coordinates. Takes effect on every subsequent
    /// algorithm call (existing [`Data`] stays valid). A NaN or infinite component is
    /// [`RbdError::NonFinite`] (field `gravity`), and the model keeps its gravity.
    pub fn set_gravity(&mut self, g: Vector3<f64>) -> Result<(), RbdError> {
        if let Some(&value) = g.iter().find(|c| !c.is_finite()) {
            return Err(RbdError::NonFinite {
                element: "model",
                name: self.name().to_string(),
                field: "gravity",
                value,
            });
        }
        self.gravity = g;
        Ok(())
    }

    /// Whether RNEA/ABA add viscous joint damping `τ_damp = damping ⊙ v` (default `false`).
    pub fn apply_damping(&self) -> bool {
        self.apply_damping
    }

    /// Enables or disables viscous damping `τ_damp = damping ⊙ v`, i.e. RNEA returns
    /// `M a + C v + g + damping ⊙ v` and ABA solves that for `a`. Takes effect on every
    /// subsequent algorithm call.
    pub fn set_apply_damping(&mut self, on: bool) {
        self.apply_damping = on;
    }

    /// All frames (one per URDF link, declaration order).
    pub fn frames(&self) -> &[Frame] {
        &self.frames
    }

    /// Frame names (URDF link names, declaration order).
    pub fn frame_names(&self) -> impl Iterator<Item = &str> {
        self.frames.iter().map(|f| f.name.as_str())
    }

    /// Looks a frame up by link name; the error lists the model's frames.
    pub fn frame_id(&self, name: &str) -> Result<FrameId, RbdError> {
        self.frames
            .iter()
            .position(|f| f.name == name)
            .map(FrameId)
            .ok_or_else(|| RbdError::UnknownFrame {
                name: name.to_string(),
                available: crate::error::shown_names(
                    self.frame_names().map(str::to_string),
                    self.frames.len(),
                ),
            })
    }

    /// The frame with id `id`.
    pub fn frame(&self, id: FrameId) -> Result<&Frame, RbdError> {
        self.frames.get(id.0).ok_or(RbdError::FrameOutOfRange {
            id: id.0,
            count: self.frames.len(),
        })
    }
}
