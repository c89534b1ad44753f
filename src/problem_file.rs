//! TOML problem files for `ddpkit solve`, `ddpkit bench FILE.toml` and `ddpkit mpc FILE.toml`:
//! a reaching problem for any URDF arm (the sample below; `robot.limits` and the `[mpc]` table
//! are optional, see `examples/problems/panda_mpc.toml`).
//!
//! ```toml
//! [robot]
//! urdf = "../../crates/ddpkit-rbd/models/panda_arm.urdf"  # relative to this file
//! frame = "panda_hand_tcp"
//!
//! [initial]
//! q0 = [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398]
//! v0 = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # optional, default zeros
//! guess = "gravity"                            # or "zero"
//!
//! [task]
//! target = [0.45, 0.3, 0.35]
//! horizon = 100
//! dt = 0.01
//! integrator = "semi-implicit-euler"           # "euler", "rk4"
//!
//! [weights]
//! goal = 1.0
//! state = 0.1
//! control = 0.1
//! terminal = 1000.0
//! scale_running_by_dt = true                   # optional, default true
//! position_limits = 0.0                        # optional, default 0 (off)
//! velocity_limits = 0.0                        # optional, default 0 (off)
//!
//! [solver]
//! solvers = ["ilqr", "ddp"]                    # any of ilqr, ddp, ddp-exact
//! max_iterations = 500                         # optional
//! reduction_tolerance = 1e-12                  # optional
//! gradient_tolerance = 1e-9                    # optional
//! # optional, defaults of ddpkit_ocp::Settings: lambda_init, lambda_min, lambda_max,
//! # lambda_factor, line_search_steps, armijo, threads, max_workspace_bytes
//! tau = 1e-3                                   # optional: ddp's switching threshold
//! second_order = "contracted"                  # optional, or "tensor" (ddp, ddp-exact)
//! ```
//!
//! Every field, `robot.limits` and `[mpc]` included, is documented in `docs/problems.md`.
//! Unknown fields are errors.

use crate::harness::{DdpTuning, SolverKind};
use crate::problems::{InitialGuess, ReachSpec};
use crate::Error;
use ddpkit_ad::Integrator;
use ddpkit_ddp::SecondOrderPath;
use ddpkit_ocp::Settings;
use ddpkit_rbd::Model;
use serde::Deserialize;
use std::path::{Path, PathBuf};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileSpec {
    robot: RobotSpec,
    initial: InitialSpec,
    task: TaskSpec,
    weights: WeightsSpec,
    #[serde(default)]
    solver: SolverSpec,
    mpc: Option<MpcSpec>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RobotSpec {
    urdf: PathBuf,
    frame: String,
    /// `"urdf"` (the URDF's effort limits) or a list of symmetric torque limits.
    limits: Option<LimitsSpec>,
}

#[derive(Debug)]
enum LimitsSpec {
    Named(String),
    Values(Vec<f64>),
}

impl<'de> Deserialize<'de> for LimitsSpec {
    /// `"urdf"` (any string here; its value is checked later) or an array of numbers, with
    /// an error that says so instead of naming this type.
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl<'de> serde::de::Visitor<'de> for Visitor {
            type Value = LimitsSpec;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("\"urdf\" or an array of torque limits, one number per joint")
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<LimitsSpec, E> {
                Ok(LimitsSpec::Named(v.to_string()))
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> Result<LimitsSpec, A::Error> {
                let mut v = Vec::new();
                while let Some(x) = seq.next_element::<f64>()? {
                    v.push(x);
                }
                Ok(LimitsSpec::Values(v))
            }
        }
        d.deserialize_any(Visitor)
    }
}

/// Exactly three numbers (TOML's deserializer fills a `[f64; 3]` from the first three entries
/// of a longer array and ignores the rest).
fn three<'de, D: serde::Deserializer<'de>>(d: D) -> Result<[f64; 3], D::Error> {
    let v = Vec::<f64>::deserialize(d)?;
    <[f64; 3]>::try_from(v.as_slice())
        .map_err(|_| serde::de::Error::invalid_length(v.len(), &"3 numbers (x, y, z)"))
}

/// The `[mpc]` table: a circle for the end effector to follow in a receding-horizon loop.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MpcSpec {
    /// Circle centre (exactly 3 numbers).
    #[serde(deserialize_with = "three")]
    pub center: [f64; 3],
    /// Radius (m).
    pub radius: f64,
    /// Revolutions per second.
    pub frequency: f64,
    /// Simulated time (s).
    pub duration: f64,
    /// Iterations per control step (default 2).
    #[serde(default = "default_iterations")]
    pub iterations_per_step: usize,
}

fn default_iterations() -> usize {
    2
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct InitialSpec {
    q0: Vec<f64>,
    v0: Option<Vec<f64>>,
    #[serde(default = "default_guess")]
    guess: String,
}

fn default_guess() -> String {
    "gravity".into()
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct TaskSpec {
    target: Vec<f64>,
    horizon: usize,
    dt: f64,
    #[serde(default = "default_integrator")]
    integrator: String,
}

fn default_integrator() -> String {
    "semi-implicit-euler".into()
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct WeightsSpec {
    goal: f64,
    state: f64,
    control: f64,
    terminal: f64,
    #[serde(default = "default_true")]
    scale_running_by_dt: bool,
    #[serde(default)]
    position_limits: f64,
    #[serde(default)]
    velocity_limits: f64,
}

fn default_true() -> bool {
    true
}

#[derive(Debug, Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct SolverSpec {
    solvers: Option<Vec<String>>,
    max_iterations: Option<usize>,
    reduction_tolerance: Option<f64>,
    gradient_tolerance: Option<f64>,
    lambda_init: Option<f64>,
    lambda_min: Option<f64>,
    lambda_max: Option<f64>,
    lambda_factor: Option<f64>,
    line_search_steps: Option<usize>,
    armijo: Option<f64>,
    threads: Option<usize>,
    max_workspace_bytes: Option<u64>,
    tau: Option<f64>,
    second_order: Option<String>,
}

/// A loaded problem file: the problem, the solvers to run and their settings.
#[derive(Debug, Clone)]
pub struct ProblemFile {
    /// The file it came from.
    pub path: PathBuf,
    /// The reaching problem.
    pub spec: ReachSpec,
    /// Solvers to run (default: ilqr, ddp).
    pub solvers: Vec<SolverKind>,
    /// Solver settings.
    pub settings: Settings,
    /// DDP's switching threshold τ and second-order path (`[solver]` `tau`, `second_order`).
    pub ddp: DdpTuning,
    /// The `[mpc]` table, if present.
    pub mpc: Option<MpcSpec>,
}

impl ProblemFile {
    /// Read and validate a problem file. Errors name the file and the field.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, Error> {
        let path = path.as_ref();
        // Refuse FIFOs and devices before opening: opening a FIFO blocks until a writer
        // appears, and reading `/dev/zero` never ends.
        match std::fs::metadata(path) {
            Ok(meta) if !meta.is_file() => {
                return Err(Error::Io {
                    path: path.to_path_buf(),
                    message: "not a regular file".into(),
                })
            }
            _ => {}
        }
        let bytes = std::fs::read(path).map_err(|e| Error::Io {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        let text = String::from_utf8(bytes).map_err(|e| Error::ProblemFile {
            path: path.to_path_buf(),
            message: format!(
                "not valid UTF-8 (invalid byte at offset {})",
                e.utf8_error().valid_up_to()
            ),
        })?;
        let base = path.parent().unwrap_or(Path::new("."));
        Self::parse(&text, path, base)
    }

    /// Parse problem-file text; `path` names it in errors and `base` resolves the URDF path.
    /// A syntax or type error quotes its line, trimmed, or, for a line of more than
    /// [`QUOTE_CHARS`] characters, the part of it around the error's column.
    pub fn parse(text: &str, path: &Path, base: &Path) -> Result<Self, Error> {
        let file_err = |message: String| Error::ProblemFile {
            path: path.to_path_buf(),
            message,
        };
        let spec: FileSpec = toml::from_str(text).map_err(|e| {
            let at = e
                .span()
                .map(|span| {
                    // A table missing from the document: the toml crate points at the
                    // document itself (an empty span at 0), which has no line to quote.
                    if e.message().starts_with("missing field") && span.start == 0 && span.end == 0
                    {
                        return "the top-level table: ".to_string();
                    }
                    let before = &text[..span.start.min(text.len())];
                    let line = before.matches('\n').count() + 1;
                    let col = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
                    let src = text[span.start.min(text.len())..]
                        .lines()
                        .next()
                        .unwrap_or("");
                    let whole = text.lines().nth(line - 1).unwrap_or(src);
                    format!("line {line}, column {col} (`{}`): ", around(whole, col))
                })
                .unwrap_or_default();
            file_err(format!(
                "{at}{}",
                e.message().trim_end().replace('\n', "; ")
            ))
        })?;
        let urdf_path = base.join(&spec.robot.urdf);
        let model = Model::from_urdf_file(&urdf_path)
            .map_err(|e| file_err(format!("field 'robot.urdf': {e}")))?;
        let nq = model.nq();
        let field =
            |field: &'static str, message: String| file_err(format!("field '{field}': {message}"));
        let vector = |name: &'static str, v: &[f64], n: usize| -> Result<(), Error> {
            if v.len() != n {
                return Err(field(name, format!("expected {n} values, got {}", v.len())));
            }
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(field(name, format!("entry {i} = {} is not finite", v[i])));
            }
            Ok(())
        };
        // A model with nothing to move is the URDF's problem, not q0's ("expected 0 values").
        if nq == 0 {
            return Err(field(
                "robot.urdf",
                "the model has no movable joint (a single link, or fixed joints only): \
                 expected at least one revolute, continuous or prismatic joint"
                    .into(),
            ));
        }
        vector("initial.q0", &spec.initial.q0, nq)?;
        let v0 = spec.initial.v0.clone().unwrap_or_else(|| vec![0.0; nq]);
        vector("initial.v0", &v0, nq)?;
        vector("task.target", &spec.task.target, 3)?;
        if spec.task.horizon == 0 {
            return Err(field("task.horizon", "expected at least 1 knot".into()));
        }
        if spec.task.horizon > ddpkit_ocp::MAX_HORIZON {
            return Err(field(
                "task.horizon",
                format!(
                    "{} knots: expected at most 10,000,000 (MAX_HORIZON)",
                    spec.task.horizon
                ),
            ));
        }
        if !(spec.task.dt.is_finite() && spec.task.dt > 0.0) {
            return Err(field(
                "task.dt",
                format!(
                    "{} is not a finite time step > 0",
                    ddpkit_ocp::setting_number(spec.task.dt)
                ),
            ));
        }
        let integrator = Integrator::parse(&spec.task.integrator).ok_or_else(|| {
            field(
                "task.integrator",
                format!(
                    "unknown integrator '{}'; expected euler, semi-implicit-euler or rk4",
                    spec.task.integrator
                ),
            )
        })?;
        let guess = match spec.initial.guess.as_str() {
            "gravity" => InitialGuess::Gravity,
            "zero" => InitialGuess::Zero,
            other => {
                return Err(field(
                    "initial.guess",
                    format!("unknown guess '{other}'; expected gravity or zero"),
                ))
            }
        };
        let w = &spec.weights;
        for (name, value) in [
            ("weights.goal", w.goal),
            ("weights.state", w.state),
            ("weights.control", w.control),
            ("weights.terminal", w.terminal),
            ("weights.position_limits", w.position_limits),
            ("weights.velocity_limits", w.velocity_limits),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(field(
                    name,
                    format!(
                        "{} is not a finite weight ≥ 0",
                        ddpkit_ocp::setting_number(value)
                    ),
                ));
            }
        }
        let solvers = match &spec.solver.solvers {
            Some(list) if list.is_empty() => {
                return Err(field(
                    "solver.solvers",
                    "expected at least one solver".into(),
                ))
            }
            Some(list) => list
                .iter()
                .map(|s| SolverKind::parse(s))
                .collect::<Result<Vec<_>, _>>()
                .map_err(|e| field("solver.solvers", e.to_string()))?,
            None => vec![SolverKind::Ilqr, SolverKind::Ddp],
        };
        // Each field given replaces the default of `Settings`; `validate` then names the first
        // value out of its range (`field 'solver.<name>': invalid setting <name> = …`).
        let sv = &spec.solver;
        let d = Settings::default();
        let settings = Settings {
            max_iterations: sv.max_iterations.unwrap_or(d.max_iterations),
            reduction_tolerance: sv.reduction_tolerance.unwrap_or(d.reduction_tolerance),
            gradient_tolerance: sv.gradient_tolerance.unwrap_or(d.gradient_tolerance),
            lambda_init: sv.lambda_init.unwrap_or(d.lambda_init),
            lambda_min: sv.lambda_min.unwrap_or(d.lambda_min),
            lambda_max: sv.lambda_max.unwrap_or(d.lambda_max),
            lambda_factor: sv.lambda_factor.unwrap_or(d.lambda_factor),
            line_search_steps: sv.line_search_steps.unwrap_or(d.line_search_steps),
            armijo: sv.armijo.unwrap_or(d.armijo),
            threads: sv.threads.unwrap_or(d.threads),
            max_workspace_bytes: sv.max_workspace_bytes.unwrap_or(d.max_workspace_bytes),
            ..d
        };
        settings.validate().map_err(|e| match &e {
            ddpkit_ocp::ProblemError::InvalidSetting { name, .. } => {
                file_err(format!("field 'solver.{name}': {e}"))
            }
            other => field("solver", other.to_string()),
        })?;
        let mut ddp = DdpTuning::default();
        if let Some(tau) = sv.tau {
            ddp.tau = tau;
            SolverKind::Ddp
                .ddp_options_with(ddp)
                .map_or(Ok(()), |o| o.validate())
                .map_err(|e| field("solver.tau", e.to_string()))?;
        }
        if let Some(path) = &sv.second_order {
            ddp.path = match path.trim() {
                "contracted" => SecondOrderPath::Contracted,
                "tensor" => SecondOrderPath::Tensor,
                other => {
                    return Err(field(
                        "solver.second_order",
                        format!(
                            "unknown second-order path '{other}'; expected contracted or tensor"
                        ),
                    ))
                }
            };
        }
        let target = [
            spec.task.target[0],
            spec.task.target[1],
            spec.task.target[2],
        ];
        let reach = ReachSpec {
            model,
            frame: spec.robot.frame.clone(),
            q0: spec.initial.q0.clone(),
            v0,
            target,
            w_goal: w.goal,
            w_state: w.state,
            w_control: w.control,
            w_terminal: w.terminal,
            w_position_limits: w.position_limits,
            w_velocity_limits: w.velocity_limits,
            horizon: spec.task.horizon,
            dt: spec.task.dt,
            scale_running_by_dt: w.scale_running_by_dt,
            integrator,
            initial_guess: guess,
            torque_limits: None,
        };
        let mut reach = reach;
        reach.torque_limits = match &spec.robot.limits {
            None => None,
            Some(LimitsSpec::Named(n)) if n == "urdf" => {
                let lim = reach.model.effort_limits().to_vec();
                if let Some(i) = lim.iter().position(|l| l.is_nan() || *l <= 0.0) {
                    return Err(field(
                        "robot.limits",
                        format!(
                            "\"urdf\": joint {i} ('{}') has effort limit {} in the URDF (a <limit> \
                             without effort reads as 0 before URDF 1.2); expected > 0",
                            reach.model.joint_names()[i], lim[i]
                        ),
                    ));
                }
                Some(lim)
            }
            Some(LimitsSpec::Named(n)) => {
                return Err(field(
                    "robot.limits",
                    format!("unknown limits '{n}'; expected \"urdf\" or a list of torques"),
                ))
            }
            Some(LimitsSpec::Values(v)) => {
                vector("robot.limits", v, nq)?;
                if let Some(i) = v.iter().position(|l| *l <= 0.0) {
                    return Err(field(
                        "robot.limits",
                        format!("limit {i} = {} must be > 0", v[i]),
                    ));
                }
                Some(v.clone())
            }
        };
        if let Some(m) = &spec.mpc {
            vector("mpc.center", &m.center, 3)?;
            for (name, v) in [
                ("mpc.radius", m.radius),
                ("mpc.frequency", m.frequency),
                ("mpc.duration", m.duration),
            ] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(field(
                        name,
                        format!(
                            "{} is not a finite number ≥ 0",
                            ddpkit_ocp::setting_number(v)
                        ),
                    ));
                }
            }
            if m.iterations_per_step == 0 {
                return Err(field(
                    "mpc.iterations_per_step",
                    "expected at least 1".into(),
                ));
            }
        }
        // Surface frame errors (and any other construction error) at load time.
        reach
            .model
            .frame_id(&reach.frame)
            .map_err(|e| field("robot.frame", e.to_string()))?;
        // The limit penalties need real ranges in the URDF.
        use ddpkit_rbd::ocp::state_limit_bounds;
        state_limit_bounds(&reach.model, w.position_limits > 0.0, false)
            .map_err(|e| field("weights.position_limits", e.to_string()))?;
        state_limit_bounds(&reach.model, false, w.velocity_limits > 0.0)
            .map_err(|e| field("weights.velocity_limits", e.to_string()))?;
        Ok(Self {
            path: path.to_path_buf(),
            spec: reach,
            solvers,
            settings,
            ddp,
            mpc: spec.mpc.clone(),
        })
    }
}

/// The most characters of a problem file's line that an error quotes ([`ProblemFile::parse`]).
pub const QUOTE_CHARS: usize = 100;

/// `line` trimmed, or, when longer than [`QUOTE_CHARS`] characters, the [`QUOTE_CHARS`]
/// characters around byte column `col` (from 1) with `…` where it was cut.
fn around(line: &str, col: usize) -> String {
    let trimmed = line.trim();
    if trimmed.chars().count() <= QUOTE_CHARS {
        return trimmed.to_string();
    }
    let at = line
        .char_indices()
        .take_while(|&(i, _)| i + 1 < col)
        .count();
    let first = at.saturating_sub(QUOTE_CHARS / 2);
    let total = line.chars().count();
    let last = (first + QUOTE_CHARS).min(total);
    let first = last.saturating_sub(QUOTE_CHARS);
    let part: String = line.chars().skip(first).take(last - first).collect();
    format!(
        "{}{}{}",
        if first > 0 { "…" } else { "" },
        part.trim(),
        if last < total { "…" } else { "" }
    )
}
