//! `sim-inspect`: the command-line window into the dynamics used by the cross-check tests.
//!
//! ```text
//! sim-inspect dynamics MODEL.xml < in.json > out.json
//!   in:  {"q": [[nq]...], "qd": [[nv]...], "tau": [[nv]...]}
//!   out: {"nq", "nv", "nbody", "body_names", "total_mass", the model's values named as
//!         mjModel's fields ("body_mass", "qpos0", "qpos_spring", "jnt_type", "jnt_limited",
//!         "jnt_range", "jnt_stiffness", "jnt_actfrcrange", "dof_damping", "dof_armature",
//!         "dof_frictionloss", "geom_*", "actuator_*": see --help), then per state "body_pos",
//!         "body_quat", "mass_matrix", "bias", "passive", "qacc"} with MuJoCo's meanings (xpos,
//!         xquat, qM, qfrc_bias, qfrc_passive, unconstrained qacc with qfrc_applied = tau).
//!
//! sim-inspect rollout MODEL.xml < in.json > out.json
//!   in:  {"q0": [nq], "qd0": [nv], "dt": s, "steps": N, "mode": "torque"|"pd",
//!         "ctrl": [[nu]...] (one row per step, or one row held throughout),
//!         "contacts": true|false, "record_every": k}
//!   out: {"time": [...], "q": [[nq]...], "qd": [[nv]...], "ncon": [...]}, one record after
//!         every k-th step. `dt` overrides the model's timestep. "contacts": false disables
//!         every constraint (contacts, joint limits, friction loss). "torque": ctrl × gear for
//!         every actuator; "pd": position targets of the model's `position` actuators.
//!         Optional "integrator": "implicit_pd" (default: damping, springs and kp implicit) or
//!         "mujoco_euler" (damping and kv implicit, as MuJoCo's Euler/implicitfast).
//! ```
//!
//! Bad input → exit code 2 and one line on stderr.

use serde::{Deserialize, Serialize};
use sim::cli::{check_rows, finish, help_requested, load_model, print_help, read_stdin};
use sim::model::{ActuatorKind, GeomKind, ImplicitTerms, JointKind, Model};
use sim::{crba, forward, rnea, Constraints, ControlMode, Data};
use std::process::ExitCode;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct DynamicsInput {
    q: Vec<Vec<f64>>,
    qd: Vec<Vec<f64>>,
    tau: Vec<Vec<f64>>,
}

#[derive(Serialize)]
struct DynamicsOutput {
    nq: usize,
    nv: usize,
    nbody: usize,
    body_names: Vec<String>,
    total_mass: f64,
    #[serde(flatten)]
    model: ModelFields,
    body_pos: Vec<Vec<[f64; 3]>>,
    body_quat: Vec<Vec<[f64; 4]>>,
    mass_matrix: Vec<Vec<Vec<f64>>>,
    bias: Vec<Vec<f64>>,
    passive: Vec<Vec<f64>>,
    qacc: Vec<Vec<f64>>,
}

/// The loaded model's values, named and laid out as MuJoCo's `mjModel` fields (world body left
/// out; a range that is not enforced is `null`).
#[derive(Serialize)]
struct ModelFields {
    body_mass: Vec<f64>,
    qpos0: Vec<f64>,
    qpos_spring: Vec<f64>,
    jnt_type: Vec<&'static str>,
    jnt_limited: Vec<bool>,
    jnt_range: Vec<[f64; 2]>,
    jnt_stiffness: Vec<f64>,
    jnt_actfrcrange: Vec<Option<[f64; 2]>>,
    dof_damping: Vec<f64>,
    dof_armature: Vec<f64>,
    dof_frictionloss: Vec<f64>,
    geom_type: Vec<&'static str>,
    geom_bodyid: Vec<usize>,
    geom_size: Vec<[f64; 3]>,
    geom_pos: Vec<[f64; 3]>,
    geom_quat: Vec<[f64; 4]>,
    geom_friction: Vec<[f64; 3]>,
    geom_contype: Vec<i32>,
    geom_conaffinity: Vec<i32>,
    geom_condim: Vec<u32>,
    actuator_gear: Vec<f64>,
    actuator_ctrlrange: Vec<Option<[f64; 2]>>,
    actuator_forcerange: Vec<Option<[f64; 2]>>,
}

fn model_fields(model: &Model) -> ModelFields {
    let joints = &model.joints;
    ModelFields {
        body_mass: model.bodies[1..].iter().map(|b| b.mass).collect(),
        qpos0: model.qpos0.clone(),
        qpos_spring: model.qpos_spring.clone(),
        jnt_type: joints
            .iter()
            .map(|j| match j.kind {
                JointKind::Free => "free",
                JointKind::Ball => "ball",
                JointKind::Slide => "slide",
                JointKind::Hinge => "hinge",
            })
            .collect(),
        jnt_limited: joints.iter().map(|j| j.limited).collect(),
        jnt_range: joints.iter().map(|j| j.range).collect(),
        jnt_stiffness: joints.iter().map(|j| j.stiffness).collect(),
        jnt_actfrcrange: joints.iter().map(|j| j.actuator_force_range).collect(),
        dof_damping: model.dof_damping.clone(),
        dof_armature: model.dof_armature.clone(),
        dof_frictionloss: model
            .dof_joint
            .iter()
            .map(|&j| joints[j].frictionloss)
            .collect(),
        geom_type: model
            .geoms
            .iter()
            .map(|g| match g.kind {
                GeomKind::Plane => "plane",
                GeomKind::Sphere => "sphere",
                GeomKind::Capsule => "capsule",
                GeomKind::Cylinder => "cylinder",
                GeomKind::Ellipsoid => "ellipsoid",
                GeomKind::Box => "box",
            })
            .collect(),
        geom_bodyid: model.geoms.iter().map(|g| g.body).collect(),
        geom_size: model.geoms.iter().map(|g| g.size.to_array()).collect(),
        geom_pos: model.geoms.iter().map(|g| g.pos.to_array()).collect(),
        geom_quat: model
            .geoms
            .iter()
            .map(|g| [g.quat.w, g.quat.x, g.quat.y, g.quat.z])
            .collect(),
        geom_friction: model.geoms.iter().map(|g| g.friction).collect(),
        geom_contype: model.geoms.iter().map(|g| g.contype as i32).collect(),
        geom_conaffinity: model.geoms.iter().map(|g| g.conaffinity as i32).collect(),
        geom_condim: model.geoms.iter().map(|g| g.condim).collect(),
        actuator_gear: model.actuators.iter().map(|a| a.gear).collect(),
        actuator_ctrlrange: model.actuators.iter().map(|a| a.ctrl_range).collect(),
        actuator_forcerange: model.actuators.iter().map(|a| a.force_range).collect(),
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RolloutInput {
    q0: Vec<f64>,
    qd0: Vec<f64>,
    dt: f64,
    steps: usize,
    mode: String,
    ctrl: Vec<Vec<f64>>,
    contacts: bool,
    record_every: usize,
    #[serde(default)]
    integrator: Option<String>,
}

#[derive(Serialize)]
struct RolloutOutput {
    time: Vec<f64>,
    q: Vec<Vec<f64>>,
    qd: Vec<Vec<f64>>,
    ncon: Vec<usize>,
    bad_state_count: u64,
}

/// Most steps one rollout may ask for.
const MAX_ROLLOUT_STEPS: usize = 10_000_000;

fn rollout(model_path: &str) -> Result<String, String> {
    let mut model = load_model(model_path)?;
    let text = read_stdin()?;
    let input: RolloutInput =
        serde_json::from_str(&text).map_err(|e| format!("malformed input JSON: {e}"))?;
    check_rows("q0", std::slice::from_ref(&input.q0), model.nq, "nq")?;
    check_rows("qd0", std::slice::from_ref(&input.qd0), model.nv, "nv")?;
    if !(input.dt.is_finite() && input.dt > 0.0) {
        return Err(format!("dt must be a positive number, got {}", input.dt));
    }
    if input.steps > MAX_ROLLOUT_STEPS {
        return Err(format!(
            "steps = {} is over the limit of {MAX_ROLLOUT_STEPS}",
            input.steps
        ));
    }
    if input.record_every == 0 {
        return Err("record_every must be at least 1".into());
    }
    let mode = match input.mode.as_str() {
        "torque" => ControlMode::Torque,
        "pd" => {
            if model.actuators.is_empty()
                || !model
                    .actuators
                    .iter()
                    .all(|a| matches!(a.kind, ActuatorKind::Position { .. }))
            {
                return Err(
                    "mode \"pd\" needs a model whose actuators are all <position> actuators".into(),
                );
            }
            ControlMode::Native
        }
        other => {
            return Err(format!(
                "mode must be \"torque\" or \"pd\", got \"{other}\""
            ))
        }
    };
    if input.ctrl.len() != 1 && input.ctrl.len() != input.steps {
        return Err(format!(
            "ctrl must have 1 row or one row per step ({}), got {}",
            input.steps,
            input.ctrl.len()
        ));
    }
    check_rows("ctrl", &input.ctrl, model.nu(), "nu")?;
    model.opt.timestep = input.dt;
    model.opt.implicit = match input.integrator.as_deref() {
        None | Some("implicit_pd") => ImplicitTerms::DampingAndStiffness,
        Some("mujoco_euler") => ImplicitTerms::Damping,
        Some(other) => {
            return Err(format!(
                "integrator must be \"implicit_pd\" or \"mujoco_euler\", got \"{other}\""
            ))
        }
    };
    let mut data = Data::new(&model);
    data.set_state(&input.q0, &input.qd0)?;
    let mut out = RolloutOutput {
        time: vec![],
        q: vec![],
        qd: vec![],
        ncon: vec![],
        bad_state_count: 0,
    };
    for s in 0..input.steps {
        let ctrl = if input.ctrl.len() == 1 {
            &input.ctrl[0]
        } else {
            &input.ctrl[s]
        };
        let constraints = if input.contacts {
            Constraints::Solved
        } else {
            Constraints::Ignored
        };
        sim::step::step(&model, &mut data, ctrl, mode, constraints);
        if (s + 1) % input.record_every == 0 {
            out.time.push(data.time);
            out.q.push(data.q.clone());
            out.qd.push(data.qd.clone());
            out.ncon.push(data.contacts.len());
        }
    }
    out.bad_state_count = data.bad_state_count;
    serde_json::to_string(&out).map_err(|e| format!("cannot write output: {e}"))
}

fn usage() -> String {
    "usage: sim-inspect dynamics|rollout MODEL.xml < in.json > out.json".to_string()
}

fn dynamics(model_path: &str) -> Result<String, String> {
    let model = load_model(model_path)?;
    let text = read_stdin()?;
    let input: DynamicsInput =
        serde_json::from_str(&text).map_err(|e| format!("malformed input JSON: {e}"))?;
    let n = input.q.len();
    if input.qd.len() != n || input.tau.len() != n {
        return Err(format!(
            "q, qd and tau must have the same number of states, got {}, {} and {}",
            n,
            input.qd.len(),
            input.tau.len()
        ));
    }
    check_rows("q", &input.q, model.nq, "nq")?;
    check_rows("qd", &input.qd, model.nv, "nv")?;
    check_rows("tau", &input.tau, model.nv, "nv")?;

    let nv = model.nv;
    let mut out = DynamicsOutput {
        nq: model.nq,
        nv,
        nbody: model.nbody() - 1,
        body_names: model.bodies[1..].iter().map(|b| b.name.clone()).collect(),
        total_mass: model.total_mass(),
        model: model_fields(&model),
        body_pos: Vec::with_capacity(n),
        body_quat: Vec::with_capacity(n),
        mass_matrix: Vec::with_capacity(n),
        bias: Vec::with_capacity(n),
        passive: Vec::with_capacity(n),
        qacc: Vec::with_capacity(n),
    };
    let mut data = Data::new(&model);
    for s in 0..n {
        data.set_state(&input.q[s], &input.qd[s])?;
        data.qfrc_applied.copy_from_slice(&input.tau[s]);
        data.qfrc_actuator.fill(0.0);
        forward::forward_dynamics_aba(&model, &mut data);
        crba::mass_matrix(&model, &mut data);
        rnea::compute_bias(&model, &mut data);
        out.body_pos
            .push(data.xpos[1..].iter().map(|p| p.to_array()).collect());
        out.body_quat.push(
            data.xquat[1..]
                .iter()
                .map(|q| [q.w, q.x, q.y, q.z])
                .collect(),
        );
        // (`chunks` needs a non-zero size; a model without dofs has an empty matrix.)
        out.mass_matrix
            .push(data.qm.chunks(nv.max(1)).map(|r| r.to_vec()).collect());
        out.bias.push(data.qfrc_bias.clone());
        out.passive.push(data.qfrc_passive.clone());
        out.qacc.push(data.qacc.clone());
    }
    serde_json::to_string(&out).map_err(|e| format!("cannot write output: {e}"))
}

fn run(args: &[String]) -> Result<String, String> {
    match args {
        [cmd, model] if cmd == "dynamics" => dynamics(model),
        [cmd, model] if cmd == "rollout" => rollout(model),
        _ => Err(usage()),
    }
}

/// `sim-inspect --help`.
const HELP: &str = r#"sim-inspect: the dynamics of an MJCF model, as JSON on stdin and stdout (MuJoCo's
coordinates and meanings: q = qpos, free joint position then quaternion w,x,y,z; qd = qvel).

usage:
  sim-inspect dynamics MODEL.xml < in.json > out.json
  sim-inspect rollout MODEL.xml < in.json > out.json

dynamics: one record per state s (n states, rows of nq, nv, nv values)
  in:  {"q": [[nq]...], "qd": [[nv]...], "tau": [[nv]...]}
  out: {"nq", "nv", "nbody" (bodies without the world), "body_names", "total_mass" (kg),
        the model, named as MuJoCo's mjModel fields (the world body left out):
          "body_mass" [nbody], "qpos0" [nq], "qpos_spring" [nq],
          per joint: "jnt_type" ("free" | "ball" | "slide" | "hinge"), "jnt_limited",
            "jnt_range" [2] (rad or m when limited; as written when not, as MuJoCo keeps it;
            a ball joint's is [0, largest angle]), "jnt_stiffness",
            "jnt_actfrcrange" [2] or null (null: actuator forces not clamped),
          per dof: "dof_damping", "dof_armature", "dof_frictionloss",
          per geom: "geom_type", "geom_bodyid" (0 = world), "geom_size" [3], "geom_pos" [3],
            "geom_quat" [4] (w,x,y,z, in the body frame), "geom_friction" [3],
            "geom_contype", "geom_conaffinity", "geom_condim",
          per actuator: "actuator_gear" (the first of MuJoCo's six), "actuator_ctrlrange" [2]
            or null, "actuator_forcerange" [2] or null (null: not limited),
        then per state: "body_pos" [n][nbody][3] (m, world: MuJoCo's xpos), "body_quat"
        [n][nbody][4] (w,x,y,z: xquat), "mass_matrix" [n][nv][nv] (qM), "bias" [n][nv]
        (qfrc_bias), "passive" [n][nv] (qfrc_passive), "qacc" [n][nv] (unconstrained, with
        qfrc_applied = tau)}

rollout: steps from one state, with contacts and joint limits
  in:  {"q0": [nq], "qd0": [nv], "dt": s, "steps": N, "mode": "torque" | "pd",
        "ctrl": [[nu]...] (one row per step, or one row held throughout),
        "contacts": true | false, "record_every": k,
        "integrator": "implicit_pd" (default) | "mujoco_euler" (optional)}
  out: {"time": [...] (s), "q": [[nq]...], "qd": [[nv]...], "ncon": [...] (contacts),
        "bad_state_count"}: one record after every k-th step. "torque": ctrl x gear of every
        actuator; "pd": position targets of the model's position actuators. "contacts": false
        disables every constraint (contacts, joint limits, friction loss).

example (ball.xml: one body "ball", a free joint and a 1 kg sphere of radius 0.1 m):
  echo '{"q": [[0,0,1.2, 1,0,0,0]], "qd": [[0,0,0, 0,0,0]], "tau": [[0,0,0, 0,0,0]]}' \
    | sim-inspect dynamics ball.xml
  {"nq":7,"nv":6,"nbody":1,"body_names":["ball"],"total_mass":1.0,"body_mass":[1.0],...,
   "body_pos":[[[0.0,0.0,1.2]]],"body_quat":[[[1.0,0.0,0.0,0.0]]],"mass_matrix":...}

Bad input: exit status 2 and one line on stderr naming what was wrong."#;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if help_requested(&args) {
        return print_help(HELP);
    }
    finish("sim-inspect", run(&args))
}
