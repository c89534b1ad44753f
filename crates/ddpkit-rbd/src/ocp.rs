//! The arm as an optimal-control model: forward dynamics as a [`SecondOrderSystem`] and the
//! manipulator costs, so that `f_x`, `f_u`, the second-order terms and every cost derivative of
//! a discretized arm come from `ddpkit-ad` with no hand-written derivative.

use crate::{aba, forward_kinematics, frame_placement, Data, FrameId, Model, RbdError};
use ddpkit_ad::{Cost, Scalar, SecondOrderSystem};

/// Forward dynamics `q̈ = ABA(q, v, τ)` of a [`Model`], with the controls the joint torques.
#[derive(Debug, Clone)]
pub struct ArmDynamics {
    model: Model,
}

impl ArmDynamics {
    /// Wrap a model (fully actuated: one torque per joint).
    pub fn new(model: Model) -> Self {
        Self { model }
    }
    /// The model.
    pub fn model(&self) -> &Model {
        &self.model
    }
}

impl SecondOrderSystem for ArmDynamics {
    type Data<T: Scalar> = Data<T>;
    fn nq(&self) -> usize {
        self.model.nq()
    }
    fn nu(&self) -> usize {
        self.model.nv()
    }
    fn create_data<T: Scalar>(&self) -> Data<T> {
        self.model.create_data()
    }
    fn acceleration<T: Scalar>(
        &self,
        data: &mut Data<T>,
        q: &[T],
        v: &[T],
        u: &[T],
        acc: &mut [T],
    ) {
        match aba(&self.model, data, q, v, u) {
            Ok(a) => acc.copy_from_slice(a),
            // Only reachable with slices of the wrong length, which the solver never passes;
            // a NaN makes the solver report a numerical failure instead of panicking.
            Err(_) => acc.iter_mut().for_each(|a| *a = T::from(f64::NAN)),
        }
    }
}

/// Weights of a [`ReachCost`]; a weight of 0 drops its term.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReachWeights {
    /// `w_goal`: end-effector position term `½ w ‖p(q) − p*‖²`.
    pub goal: f64,
    /// `w_x`: state regularization `½ w ‖x − x_ref‖²`.
    pub state: f64,
    /// `w_u`: control regularization `½ w ‖u − u_ref‖²`.
    pub control: f64,
}

/// Manipulator stage (or terminal) cost, scaled by `s` (e.g. `dt` for running costs):
///
/// `ℓ(x, u) = s · ( ½ w_goal ‖p_f(q) − p*‖² + ½ w_x ‖x − x_ref‖² + ½ w_u ‖u − u_ref‖² )`,
///
/// in least-squares form with residuals `(p_f(q) − p*, x − x_ref, u − u_ref)`: iLQR uses the
/// Gauss–Newton Hessian `J_rᵀWJ_r`, DDP's second-order phase the exact one, which adds
/// `s·w_goal Σᵢ (p_f − p*)ᵢ ∇²p_{f,i}`. A terminal cost has no control (`u_ref` empty).
#[derive(Debug, Clone)]
pub struct ReachCost {
    model: Model,
    frame: FrameId,
    target: [f64; 3],
    x_ref: Vec<f64>,
    u_ref: Vec<f64>,
    weights: Vec<f64>,
}

impl ReachCost {
    /// Running cost (`with_control = true`, `u_ref` = zeros unless set) or terminal cost.
    ///
    /// Errors: unknown frame; non-finite target or reference; negative or non-finite weight
    /// or scale; `x_ref` not of length `2·nq`.
    pub fn new(
        model: &Model,
        frame: &str,
        target: [f64; 3],
        weights: ReachWeights,
        x_ref: Vec<f64>,
        u_ref: Option<Vec<f64>>,
        scale: f64,
    ) -> Result<Self, RbdError> {
        let frame_id = model.frame_id(frame)?;
        let nx = 2 * model.nq();
        if x_ref.len() != nx {
            return Err(RbdError::Dimension {
                what: "x_ref",
                expected: nx,
                got: x_ref.len(),
            });
        }
        let finite = |field: &'static str, v: &[f64]| match v.iter().position(|x| !x.is_finite()) {
            Some(i) => Err(RbdError::NonFinite {
                element: "cost",
                name: format!("{field}[{i}]"),
                field,
                value: v[i],
            }),
            None => Ok(()),
        };
        finite("target", &target)?;
        finite("x_ref", &x_ref)?;
        let u_ref = u_ref.unwrap_or_default();
        finite("u_ref", &u_ref)?;
        if !u_ref.is_empty() && u_ref.len() != model.nv() {
            return Err(RbdError::Dimension {
                what: "u_ref",
                expected: model.nv(),
                got: u_ref.len(),
            });
        }
        for (field, w) in [
            ("weight goal", weights.goal),
            ("weight state", weights.state),
            ("weight control", weights.control),
            ("scale", scale),
        ] {
            if !(w.is_finite() && w >= 0.0) {
                return Err(RbdError::InvalidParameter {
                    name: field.to_string(),
                    value: w,
                    expected: "a finite number ≥ 0",
                });
            }
        }
        let mut w = vec![scale * weights.goal; 3];
        w.extend(std::iter::repeat_n(scale * weights.state, nx));
        w.extend(std::iter::repeat_n(scale * weights.control, u_ref.len()));
        Ok(Self {
            model: model.clone(),
            frame: frame_id,
            target,
            x_ref,
            u_ref,
            weights: w,
        })
    }

    /// The frame whose position is tracked.
    pub fn frame(&self) -> FrameId {
        self.frame
    }

    /// The target position `p*`.
    pub fn target(&self) -> [f64; 3] {
        self.target
    }
}

impl Cost for ReachCost {
    type Data<T: Scalar> = Data<T>;
    fn nx(&self) -> usize {
        self.x_ref.len()
    }
    fn nu(&self) -> usize {
        self.u_ref.len()
    }
    fn create_data<T: Scalar>(&self) -> Data<T> {
        self.model.create_data()
    }
    fn n_residuals(&self) -> usize {
        self.weights.len()
    }
    fn weights(&self) -> &[f64] {
        &self.weights
    }
    fn residuals<T: Scalar>(&self, data: &mut Data<T>, _k: usize, x: &[T], u: &[T], r: &mut [T]) {
        let nq = self.model.nq();
        let p = forward_kinematics(&self.model, data, &x[..nq])
            .and_then(|_| frame_placement(&self.model, data, self.frame));
        match p {
            Ok((_, p)) => {
                for i in 0..3 {
                    r[i] = p[i] - self.target[i];
                }
            }
            // Only reachable with a wrong-length state, which the solver never passes.
            Err(_) => r[..3].iter_mut().for_each(|v| *v = T::from(f64::NAN)),
        }
        for (i, (xi, xr)) in x.iter().zip(&self.x_ref).enumerate() {
            r[3 + i] = *xi - *xr;
        }
        let off = 3 + x.len();
        for (i, (ui, ur)) in u.iter().zip(&self.u_ref).enumerate() {
            r[off + i] = *ui - *ur;
        }
    }
}
