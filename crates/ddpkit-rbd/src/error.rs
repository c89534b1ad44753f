//! The crate's single error type.

use thiserror::Error;

/// Everything that can go wrong when building a [`Model`](crate::Model) or running an
/// algorithm. Each message says what was wrong, where (joint, link, frame, file or
/// argument) and what was expected.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RbdError {
    /// The URDF file could not be read.
    #[error("cannot read URDF file '{path}': {message}")]
    Io {
        /// Path of the file.
        path: String,
        /// The operating-system error message.
        message: String,
    },

    /// `urdf-rs` rejected the document (malformed XML, missing required element, ...).
    #[error("URDF parse error in {source_name}: {message}")]
    UrdfParse {
        /// `"<string>"` for [`Model::from_urdf_str`](crate::Model::from_urdf_str), otherwise the file path.
        source_name: String,
        /// The message of the underlying parser.
        message: String,
    },

    /// A joint type that this crate does not model (floating, planar, spherical).
    #[error("joint '{joint}' has unsupported type '{kind}' (supported: revolute, continuous, prismatic, fixed)")]
    UnsupportedJoint {
        /// Joint name.
        joint: String,
        /// The URDF joint type.
        kind: String,
    },

    /// A joint with a `<mimic>` element: its coordinate would be a function of another's,
    /// which this crate does not model (every movable joint is an independent coordinate), so
    /// it is refused rather than silently solved as an independent joint.
    #[error("joint '{joint}' mimics joint '{mimicked}'; mimic joints are not supported (expected an independent joint)")]
    UnsupportedMimic {
        /// Joint name.
        joint: String,
        /// The joint named by its `<mimic joint=...>`.
        mimicked: String,
    },

    /// A revolute/continuous/prismatic joint whose `<axis xyz>` is (numerically) zero.
    #[error("joint '{joint}' has a zero axis; expected a non-zero <axis xyz=...>")]
    ZeroAxis {
        /// Joint name.
        joint: String,
    },

    /// A number in the URDF (or given to the model) is NaN or infinite where a finite value is
    /// required.
    #[error("{element} '{name}': field '{field}' must be finite, got {value}")]
    NonFinite {
        /// `"joint"`, `"link"`, or `"model"` ([`Model::set_gravity`](crate::Model::set_gravity)).
        element: &'static str,
        /// Joint or link name.
        name: String,
        /// The offending field, e.g. `"origin.xyz"`, `"inertial.mass"`.
        field: &'static str,
        /// The value found.
        value: f64,
    },

    /// A link mass is negative or non-finite, or a movable joint moves nothing (after merging
    /// fixed children: a prismatic joint with no mass in its subtree, a revolute joint with
    /// no inertia about its axis in its body and no mass or inertia after it), which would
    /// give the mass matrix a zero diagonal entry at every configuration.
    #[error("link '{link}': invalid mass {mass}: {reason}")]
    InvalidMass {
        /// Link name.
        link: String,
        /// The offending mass.
        mass: f64,
        /// What was expected.
        reason: String,
    },

    /// A rotational inertia is not symmetric positive definite or violates the triangle
    /// inequality of principal moments.
    #[error("link '{link}': invalid inertia: {reason}")]
    InvalidInertia {
        /// Link name.
        link: String,
        /// What was wrong (principal moments are quoted).
        reason: String,
    },

    /// Two links or two joints share a name.
    #[error("duplicate {element} name '{name}'")]
    DuplicateName {
        /// `"link"` or `"joint"`.
        element: &'static str,
        /// The repeated name.
        name: String,
    },

    /// A joint references a link that is not declared.
    #[error("joint '{joint}' references unknown link '{link}'")]
    UnknownLink {
        /// Joint name.
        joint: String,
        /// Missing link name.
        link: String,
    },

    /// A link is the child of two joints (the links do not form a tree).
    #[error(
        "link '{link}' has two parent joints '{first}' and '{second}'; the links must form a tree"
    )]
    MultipleParents {
        /// Link name.
        link: String,
        /// First parent joint.
        first: String,
        /// Second parent joint.
        second: String,
    },

    /// More than one link is never a child.
    #[error(
        "several root links {}; expected exactly one link that is never a child",
        name_list(roots)
    )]
    MultipleRoots {
        /// Names of the parentless links.
        roots: Vec<String>,
    },

    /// Every link is some joint's child (or there are no links at all).
    #[error("no root link: every link is a child of some joint (cycle) or the robot has no links")]
    NoRoot,

    /// Some links are not reachable from the root: they form a cycle.
    #[error(
        "links {} are not reachable from root '{root}': the joints form a cycle",
        name_list(links)
    )]
    Cycle {
        /// Root link name.
        root: String,
        /// Unreachable links.
        links: Vec<String>,
    },

    /// A frame name that the model does not have.
    #[error("unknown frame '{name}'; model frames are: {available}")]
    UnknownFrame {
        /// Requested name.
        name: String,
        /// The model's frame names, comma-separated: the first [`NAMES_SHOWN`] of them and how
        /// many more there are (a 100,000-link URDF would otherwise put every name on one
        /// error line).
        available: String,
    },

    /// A frame id out of range (e.g. from another model).
    #[error("frame id {id} out of range: model has {count} frames")]
    FrameOutOfRange {
        /// The id.
        id: usize,
        /// Number of frames of the model.
        count: usize,
    },

    /// A URDF `<limit>` that cannot describe a joint: `lower > upper`, a `lower` of `+∞` or an
    /// `upper` of `−∞`, or a negative `velocity` or `effort`. (`lower = upper`, which a
    /// `<limit>` without `lower` and `upper` gives as `[0, 0]`, is accepted here and rejected
    /// where a range is needed: [`RbdError::InvalidLimits`].)
    #[error("joint '{joint}': <limit {field}=\"{value}\">: expected {expected}")]
    InvalidJointLimit {
        /// Joint name.
        joint: String,
        /// The `<limit>` attribute: `"lower"`, `"upper"`, `"velocity"` or `"effort"`.
        field: &'static str,
        /// The value found.
        value: f64,
        /// What was expected (for `lower`, quoting `upper`).
        expected: String,
    },

    /// A revolute or prismatic joint without a `<limit>` element, which the URDF
    /// specification requires for those types (urdfdom refuses such a file too). A continuous
    /// joint may omit it: it then has no velocity or effort limit.
    #[error("joint '{joint}' is {kind} but has no <limit> element; expected <limit lower=... upper=... effort=... velocity=...> (the URDF specification requires one for revolute and prismatic joints)")]
    MissingJointLimit {
        /// Joint name.
        joint: String,
        /// `"revolute"` or `"prismatic"`.
        kind: &'static str,
    },

    /// A negative `<dynamics damping>` or `<dynamics friction>`: a negative viscous damping
    /// would feed energy into the joint.
    #[error("joint '{joint}': <dynamics {field}=\"{value}\">: expected {field} >= 0")]
    InvalidJointDynamics {
        /// Joint name.
        joint: String,
        /// `"damping"` or `"friction"`.
        field: &'static str,
        /// The value found.
        value: f64,
    },

    /// A joint-limit penalty over limits that cannot be a range.
    #[error(
        "joint '{joint}': {which} limits [{lower}, {upper}] are empty or reversed; the {which} limit penalty needs lower < upper{}",
        limits_hint(.which)
    )]
    InvalidLimits {
        /// Joint name.
        joint: String,
        /// `"position"` or `"velocity"`.
        which: &'static str,
        /// Lower limit (`−v_max` for velocities).
        lower: f64,
        /// Upper limit (`v_max` for velocities).
        upper: f64,
    },

    /// A numeric parameter (weight, scale, …) is outside its valid range.
    #[error("invalid {name} = {value}: expected {expected}")]
    InvalidParameter {
        /// The parameter.
        name: String,
        /// The value given.
        value: f64,
        /// What is accepted.
        expected: &'static str,
    },
    /// A [`Data`](crate::Data) workspace made from another model (even one of the same
    /// size: the workspace caches the model's inertias, joint axes and tree).
    #[error("the data workspace was not made from model '{model}' (or a clone of it): create it with that model's create_data()")]
    ForeignData {
        /// Name of the model the algorithm was called with.
        model: String,
    },
    /// An input slice or output buffer has the wrong size.
    #[error("dimension mismatch for {what}: expected {expected}, got {got}")]
    Dimension {
        /// Which argument, e.g. `"q"`, `"v"`, `"tau"`, `"jacobian columns"`.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        got: usize,
    },

    /// The joint-space mass matrix is not numerically positive definite: a pivot of its
    /// factorization is ≤ 0 or NaN. For [`forward_dynamics_crba`](crate::forward_dynamics_crba)
    /// the Cholesky pivot `j`; for [`aba`](crate::aba) the articulated inertia of joint `i`
    /// along its axis, `Dᵢ = SᵢᵀIᴬᵢSᵢ` (the pivots of the `LᵀDL` factorization of `M` that ABA
    /// performs, leaves to root).
    #[error("mass matrix is not positive definite: pivot {pivot} is {value}")]
    NotPositiveDefinite {
        /// Index of the failing pivot (for ABA: the joint).
        pivot: usize,
        /// Real part of the pivot value.
        value: f64,
    },
}

/// The cause [`RbdError::InvalidLimits`] points to: a `<limit>` without `lower` and `upper`
/// for positions, a `velocity` that is not > 0 for speeds.
fn limits_hint(which: &str) -> &'static str {
    if which == "position" {
        " (a URDF <limit> without lower and upper gives [0, 0])"
    } else {
        " (the URDF's <limit velocity> is not > 0)"
    }
}

/// How many names an error message lists before it says how many more there are.
pub const NAMES_SHOWN: usize = 20;

/// `"a", "b", "c"` for names, quoted: the first [`NAMES_SHOWN`], then `… and N more`.
pub(crate) fn name_list(names: &[String]) -> String {
    shown_names(names.iter().map(|n| format!("{n:?}")), names.len())
}

/// `a, b, c` from `count` names: the first [`NAMES_SHOWN`] of them, then `… and N more`.
pub(crate) fn shown_names(names: impl Iterator<Item = String>, count: usize) -> String {
    let mut list = names.take(NAMES_SHOWN).collect::<Vec<_>>().join(", ");
    if count > NAMES_SHOWN {
        list += &format!(", … and {} more", count - NAMES_SHOWN);
    }
    list
}
