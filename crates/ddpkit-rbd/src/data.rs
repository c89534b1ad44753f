//! The per-scalar workspace [`Data`].

use nalgebra::{DMatrix, DVector, Matrix6, RealField, Vector6};

use crate::joint::JointConst;
use crate::model::Model;
use crate::spatial::{spatial_inertia, stack, SE3};
use num_traits::Zero;

/// Workspace of the algorithms for scalar `T` (Pinocchio's model/data split).
///
/// Created once per model and scalar type with [`Data::new`] / [`Model::create_data`]; the
/// algorithms never allocate. It caches the model constants, in `f64` for the mixed-precision
/// kernels (joint placements, axes, inertias, damping) and converted to `T` where ABA and CRBA
/// use them (motion subspaces, spatial inertias, frame placements), so it must be used only with
/// the model (or a clone of the model) it was created from; gravity and the damping switch are
/// read from the model at each call.
///
/// Spatial vectors follow [`crate::spatial`]: `[linear; angular]`, in local body
/// coordinates.
#[derive(Clone, Debug)]
pub struct Data<T: RealField + Copy> {
    // ----- cached model constants (converted to T) -----
    /// The identity of the model these constants come from (`Model::id`).
    pub(crate) model_id: u64,
    pub(crate) nv: usize,
    pub(crate) parents: Vec<Option<usize>>,
    pub(crate) revolute: Vec<bool>,
    pub(crate) subspaces: Vec<Vector6<T>>,
    pub(crate) inertias: Vec<Matrix6<T>>,
    pub(crate) damping: Vec<T>,
    pub(crate) frame_bodies: Vec<Option<usize>>,
    pub(crate) frame_local: Vec<SE3<T>>,
    /// The same joint constants in `f64`, for the mixed-precision kernels ([`crate::joint`]).
    pub(crate) joints: Vec<JointConst>,
    /// `(sin qᵢ, cos qᵢ)` (or `(qᵢ, 1)` for prismatic joints) of the last RNEA pass.
    pub(crate) sc: Vec<(T, T)>,
    /// `ⁱXₚ aₚ` of the last RNEA pass (the parent's acceleration in body coordinates).
    pub(crate) ap: Vec<Vector6<T>>,
    /// Buffers of the RNEA adjoint sweep on `T` ([`crate::rnea_vjp`]).
    pub(crate) adj: Adjoint<T>,
    /// Buffers of the adjoint sweep with [`ADJOINT_WIDTH`] weight vectors at once over this
    /// workspace's forward pass (the arm's `∂RNEA/∂(q, v, a)` rows, [`crate::ocp`]).
    pub(crate) adj_lanes: Adjoint<AdjointLanes>,

    // ----- kinematics -----
    /// `parentMi(q)`: placement of body `i` in its parent body (or the world), as of the last
    /// [`crate::forward_kinematics`], [`crate::crba`] or [`crate::aba`] call (RNEA and
    /// [`crate::frame_kinematics`] do not refresh it).
    pub li_m_i: Vec<SE3<T>>,
    /// `worldMi(q)`: placement of body `i` in the world (after [`crate::forward_kinematics`]).
    pub o_m_i: Vec<SE3<T>>,
    /// `worldMf(q)`: placement of every frame in the world (after [`crate::forward_kinematics`]).
    pub o_m_f: Vec<SE3<T>>,
    /// Spatial velocity of each body, local coordinates.
    pub v: Vec<Vector6<T>>,
    /// Spatial acceleration of each body (including the fictitious `−g` base
    /// acceleration), local coordinates.
    pub a: Vec<Vector6<T>>,
    /// Spatial force transmitted from the parent to each body (RNEA), local coordinates.
    pub f: Vec<Vector6<T>>,

    // ----- ABA / CRBA internals -----
    pub(crate) c: Vec<Vector6<T>>,
    pub(crate) ia: Vec<Matrix6<T>>,
    pub(crate) pa: Vec<Vector6<T>>,
    pub(crate) u_vec: Vec<Vector6<T>>,
    pub(crate) d_inv: Vec<T>,
    pub(crate) u_scalar: Vec<T>,
    pub(crate) ycrb: Vec<Matrix6<T>>,
    /// Directional derivatives of the composite inertias ([`crate::crba_derivative`]).
    pub(crate) dycrb: Vec<Matrix6<T>>,
    pub(crate) chol: DMatrix<T>,
    pub(crate) rhs: DVector<T>,
    pub(crate) scratch: DVector<T>,

    // ----- outputs -----
    /// Joint torques of the last [`crate::rnea`] call.
    pub tau: DVector<T>,
    /// Joint accelerations of the last [`crate::aba`] / [`crate::forward_dynamics_crba`] call.
    pub ddq: DVector<T>,
    /// Nonlinear effects `C(q, v) v + g(q)` of the last [`crate::nonlinear_effects`] call.
    pub nle: DVector<T>,
    /// Generalized gravity `g(q)` of the last [`crate::gravity_torque`] call.
    pub gravity_torque: DVector<T>,
    /// Joint-space mass matrix `M(q)` (full, symmetric) of the last [`crate::crba`] or
    /// [`crate::crba_derivative`] call.
    pub mass_matrix: DMatrix<T>,
    /// Directional derivative `Σₖ (∂M/∂qₖ) δqₖ` (full, symmetric) of the last
    /// [`crate::crba_derivative`] call.
    pub mass_matrix_derivative: DMatrix<T>,
    /// `∂(νᵀ·RNEA)/∂q` of the last [`crate::rnea_vjp`] call.
    pub rnea_grad_q: DVector<T>,
    /// `∂(νᵀ·RNEA)/∂v` of the last [`crate::rnea_vjp`] call.
    pub rnea_grad_v: DVector<T>,
    /// `∂(νᵀ·RNEA)/∂a = M(q)ν` of the last [`crate::rnea_vjp`] call.
    pub rnea_grad_a: DVector<T>,

    // ----- buffers of the structured derivatives (crate::ocp) -----
    /// Seeded inputs `q`, `v`, `a` of the directional passes.
    pub(crate) ad_q: Vec<T>,
    pub(crate) ad_v: Vec<T>,
    pub(crate) ad_a: Vec<T>,
    /// Frame position Jacobian (3 × nv).
    pub(crate) pos_jac: DMatrix<T>,
    /// Contracted frame position Hessian (nv × nv).
    pub(crate) pos_hess: DMatrix<T>,
    /// `f64` results: acceleration, Cholesky factor of `M`, `∂a/∂(q, v, τ)` (nv × 3nv),
    /// Hessian blocks of `νᵀ·RNEA` (`qq`, `qv`, `qa`, `vv`, nv × nv each), `ν`.
    pub(crate) dd_acc: Vec<f64>,
    pub(crate) dd_chol: DMatrix<f64>,
    pub(crate) dd_jac: DMatrix<f64>,
    pub(crate) dd_h: [DMatrix<f64>; 4],
    pub(crate) dd_nu: Vec<f64>,
    /// `H_qa · ∂a/∂(q, v, τ)` (nv × 3nv), the one product of the contracted Hessian's assembly.
    pub(crate) dd_ha: DMatrix<f64>,
    /// Right-hand sides `[−∂RNEA/∂(q, v) | I]` (nv × 3nv), row-major, for one blocked solve.
    pub(crate) dd_rows: Vec<f64>,
}

/// Lanes of the multi-weight adjoint sweep: `ADJOINT_WIDTH` weight vectors `ν` per sweep.
pub(crate) const ADJOINT_WIDTH: usize = 8;

/// The adjoint type of the multi-weight sweep: one lane per weight vector, no real part.
pub(crate) type AdjointLanes = crate::lanes::Lanes<ADJOINT_WIDTH>;

/// Buffers of one RNEA adjoint sweep with adjoint scalar `A`: the weights `ν`, the adjoints of
/// the total body forces `F̄ᵢ`, accelerations `āᵢ` and velocities `v̄ᵢ` (accumulated from the
/// children), and the gradient `∂(νᵀτ)/∂(q, v, a)`.
#[derive(Clone, Debug)]
pub(crate) struct Adjoint<A: nalgebra::Scalar + Copy + Zero> {
    pub nu: Vec<A>,
    pub fbar: Vec<Vector6<A>>,
    pub abar: Vec<Vector6<A>>,
    pub vbar: Vec<Vector6<A>>,
    pub gq: Vec<A>,
    pub gv: Vec<A>,
    pub ga: Vec<A>,
}

impl<A: nalgebra::Scalar + Copy + Zero> Default for Adjoint<A> {
    /// Empty buffers (no allocation), for `std::mem::take`.
    fn default() -> Self {
        Self {
            nu: Vec::new(),
            fbar: Vec::new(),
            abar: Vec::new(),
            vbar: Vec::new(),
            gq: Vec::new(),
            gv: Vec::new(),
            ga: Vec::new(),
        }
    }
}

impl<A: nalgebra::Scalar + Copy + Zero> Adjoint<A> {
    fn new(nv: usize) -> Self {
        let z = A::zero();
        Self {
            nu: vec![z; nv],
            fbar: vec![Vector6::zeros(); nv],
            abar: vec![Vector6::zeros(); nv],
            vbar: vec![Vector6::zeros(); nv],
            gq: vec![z; nv],
            gv: vec![z; nv],
            ga: vec![z; nv],
        }
    }
}

impl<T: RealField + Copy> Data<T> {
    /// Whether this workspace was made from `model` or a clone of it (it caches that model's
    /// constants: inertias, joint axes, the tree).
    pub fn belongs_to(&self, model: &Model) -> bool {
        self.model_id == model.id()
    }

    /// Allocates every buffer and converts the model constants to `T`.
    pub fn new(model: &Model) -> Self {
        let nv = model.nv();
        let joints = model.joints();
        let zero6 = Vector6::<T>::zeros();
        let zero66 = Matrix6::<T>::zeros();
        let conv = |x: f64| -> T { nalgebra::convert(x) };
        let axes: Vec<nalgebra::Vector3<T>> = joints.iter().map(|j| j.axis.cast::<T>()).collect();
        let subspaces = joints
            .iter()
            .zip(&axes)
            .map(|(j, ax)| {
                let z = nalgebra::Vector3::zeros();
                if j.kind.is_revolute() {
                    stack(&z, ax)
                } else {
                    stack(ax, &z)
                }
            })
            .collect();
        let inertias = joints
            .iter()
            .map(|j| {
                spatial_inertia(
                    conv(j.inertia.mass),
                    &j.inertia.com.cast::<T>(),
                    &j.inertia.inertia.cast::<T>(),
                )
            })
            .collect();
        let nf = model.frames().len();
        Data {
            model_id: model.id(),
            nv,
            parents: joints.iter().map(|j| j.parent).collect(),
            revolute: joints.iter().map(|j| j.kind.is_revolute()).collect(),
            subspaces,
            inertias,
            damping: model.damping().iter().map(|&d| conv(d)).collect(),
            frame_bodies: model.frames().iter().map(|f| f.body).collect(),
            frame_local: model
                .frames()
                .iter()
                .map(|f| SE3::from_f64(&f.placement))
                .collect(),
            joints: joints.iter().map(JointConst::new).collect(),
            sc: vec![(T::zero(), T::one()); nv],
            ap: vec![zero6; nv],
            adj: Adjoint::new(nv),
            adj_lanes: Adjoint::new(nv),
            li_m_i: vec![SE3::identity(); nv],
            o_m_i: vec![SE3::identity(); nv],
            o_m_f: vec![SE3::identity(); nf],
            v: vec![zero6; nv],
            a: vec![zero6; nv],
            f: vec![zero6; nv],
            c: vec![zero6; nv],
            ia: vec![zero66; nv],
            pa: vec![zero6; nv],
            u_vec: vec![zero6; nv],
            d_inv: vec![T::zero(); nv],
            u_scalar: vec![T::zero(); nv],
            ycrb: vec![zero66; nv],
            dycrb: vec![zero66; nv],
            chol: DMatrix::zeros(nv, nv),
            rhs: DVector::zeros(nv),
            scratch: DVector::zeros(nv),
            tau: DVector::zeros(nv),
            ddq: DVector::zeros(nv),
            nle: DVector::zeros(nv),
            gravity_torque: DVector::zeros(nv),
            mass_matrix: DMatrix::zeros(nv, nv),
            mass_matrix_derivative: DMatrix::zeros(nv, nv),
            rnea_grad_q: DVector::zeros(nv),
            rnea_grad_v: DVector::zeros(nv),
            rnea_grad_a: DVector::zeros(nv),
            ad_q: vec![T::zero(); nv],
            ad_v: vec![T::zero(); nv],
            ad_a: vec![T::zero(); nv],
            pos_jac: DMatrix::zeros(3, nv),
            pos_hess: DMatrix::zeros(nv, nv),
            dd_acc: vec![0.0; nv],
            dd_chol: DMatrix::zeros(nv, nv),
            dd_jac: DMatrix::zeros(nv, 3 * nv),
            dd_h: std::array::from_fn(|_| DMatrix::zeros(nv, nv)),
            dd_nu: vec![0.0; nv],
            dd_ha: DMatrix::zeros(nv, 3 * nv),
            dd_rows: vec![0.0; 3 * nv * nv],
        }
    }

    /// The heap bytes [`Data::new`] allocates for `model` on scalar `T` (the sizes its buffers
    /// request, without the allocator's own headers; `tests/allocations.rs` checks the figure
    /// against a counting allocator). With `n = n_v`, `n_f` frames and `s = size_of::<T>()` it
    /// is dominated by the `n × n` matrices: `4s·n²` (`M`, its Cholesky factor, `∂M`, the frame
    /// Hessian) and `14·8·n²` (the `f64` buffers of the second-order term), so it grows with
    /// the square of the joint count (on `DenseDual<8>`: 0.24 MB for the Panda, about 4.5 GB
    /// for 3000 joints). The solvers count it per derivative worker against
    /// `Settings::max_workspace_bytes` ([`Model::data_bytes`]).
    pub fn heap_bytes(model: &Model) -> u64 {
        use std::mem::size_of;
        let nv = model.nv() as u64;
        let nj = model.joints().len() as u64;
        let nf = model.frames().len() as u64;
        let nd = model.damping().len() as u64;
        let t = size_of::<T>() as u64;
        let v6 = size_of::<Vector6<T>>() as u64;
        let m6 = size_of::<Matrix6<T>>() as u64;
        let se3 = size_of::<SE3<T>>() as u64;
        let adjoint = |a: u64, a6: u64| 4 * nv * a + 3 * nv * a6;
        let constants = nj * (size_of::<Option<usize>>() as u64 + 1 + v6 + m6)
            + nd * t
            + nf * (size_of::<Option<usize>>() as u64 + se3)
            + nj * size_of::<JointConst>() as u64;
        let buffers = nv * size_of::<(T, T)>() as u64
            + nv * v6
            + adjoint(t, v6)
            + adjoint(
                size_of::<AdjointLanes>() as u64,
                size_of::<Vector6<AdjointLanes>>() as u64,
            )
            + (2 * nv + nf) * se3
            + 6 * nv * v6
            + 3 * nv * m6
            + 14 * nv * t
            + (4 * nv * nv + 3 * nv) * t;
        let f64_buffers = (14 * nv * nv + 2 * nv) * 8;
        constants + buffers + f64_buffers
    }

    /// Number of velocity coordinates this workspace was sized for.
    pub fn nv(&self) -> usize {
        self.nv
    }
}
