//! `motion-inspect`: the command-line window into the motion crate used by the Python
//! cross-checks (JSON in, JSON out).
//!
//! ```text
//! motion-inspect features MODEL.xml < in.json > out.json
//!   in:  {"q": [[nq]...], "qd": [[nv]...], "window": k (optional, default 10),
//!         "dt": s (optional, default 1/30)}
//!   out: {"local_names", "local": [[...]] (one row per state), "global_names",
//!         "global": [[...]] (one row per window of k consecutive states, oldest first, dt
//!         apart; none if fewer than k states), "body_names", "body_pos": [[[x,y,z]]] (world),
//!         "body_quat": [[[w,x,y,z]]] (world), "body_local_quat": [[[w,x,y,z]]] (relative to the
//!         parent; the root's in the world), "key_bodies": [names], "root_body": name}
//!
//! motion-inspect metrics < in.json > out.json
//!   in:  {"sim": [[[x,y,z] per body] per step], "ref": same shape,
//!         "sim_quat"/"ref_quat": [[[w,x,y,z] per body] per step] (optional, body-local)}
//!   out: {"pose_error", "global_mean_error", "global_max_error", "root_position_error",
//!         "joint_rotation_error" (if quaternions were given): one value per step,
//!         "success": bool}
//!
//! motion-inspect clip DATASET MODEL.xml [FPS]
//!   DATASET: default (the generated walk) or a manifest path (e.g. datasets/walk.yaml).
//!   out: {"clips": [{"name", "weight", "looping", "fps", "duration", "q": [[nq]...],
//!         "qd": [[nv]...]}]}: each clip's reference states at FPS (default 30 Hz) from t = 0
//!         to its duration, from MotionLibrary::state_at.
//! ```
//!
//! Bad input → exit code 2 and one line on stderr.

use glam::{DQuat, DVec3};
use motion::features::{body_local_rotations, FeatureConfig};
use motion::metrics;
use serde::{Deserialize, Serialize};
use sim::cli::{check_rows, finish, help_requested, load_model, print_help, read_stdin};
use sim::{kinematics, velocity, Data};
use std::path::Path;
use std::process::ExitCode;
use std::sync::Arc;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct FeaturesInput {
    q: Vec<Vec<f64>>,
    qd: Vec<Vec<f64>>,
    #[serde(default)]
    window: Option<usize>,
    #[serde(default)]
    dt: Option<f64>,
}

#[derive(Serialize)]
struct FeaturesOutput {
    local_names: Vec<String>,
    local: Vec<Vec<f64>>,
    global_names: Vec<String>,
    global: Vec<Vec<f64>>,
    body_names: Vec<String>,
    body_pos: Vec<Vec<[f64; 3]>>,
    body_quat: Vec<Vec<[f64; 4]>>,
    body_local_quat: Vec<Vec<[f64; 4]>>,
    key_bodies: Vec<String>,
    root_body: String,
}

fn wxyz(q: DQuat) -> [f64; 4] {
    [q.w, q.x, q.y, q.z]
}

fn features(model_path: &str) -> Result<String, String> {
    let model = load_model(model_path)?;
    let input: FeaturesInput =
        serde_json::from_str(&read_stdin()?).map_err(|e| format!("malformed input JSON: {e}"))?;
    check_rows("q", &input.q, model.nq, "nq")?;
    check_rows("qd", &input.qd, model.nv, "nv")?;
    if input.q.len() != input.qd.len() {
        return Err(format!(
            "{} q rows but {} qd rows",
            input.q.len(),
            input.qd.len()
        ));
    }
    let window = input.window.unwrap_or(10);
    let dt = input.dt.unwrap_or(1.0 / 30.0);
    if !(dt.is_finite() && dt > 0.0) {
        return Err(format!("dt {dt} is not a positive number"));
    }
    let cfg = FeatureConfig::for_model(&model, window).map_err(|e| e.to_string())?;
    let nb = model.nbody() - 1;
    let mut data = Data::new(&model);
    let mut out = FeaturesOutput {
        local_names: motion::local_feature_names(&model, &cfg),
        local: Vec::new(),
        global_names: motion::global_feature_names(&cfg),
        global: Vec::new(),
        body_names: model.bodies[1..].iter().map(|b| b.name.clone()).collect(),
        body_pos: Vec::new(),
        body_quat: Vec::new(),
        body_local_quat: Vec::new(),
        key_bodies: cfg.key_body_names.clone(),
        root_body: model.bodies[cfg.root_body].name.clone(),
    };
    let mut summaries = Vec::new();
    let mut local_rot = vec![DQuat::IDENTITY; nb];
    for (q, qd) in input.q.iter().zip(&input.qd) {
        data.q.copy_from_slice(q);
        data.qd.copy_from_slice(qd);
        kinematics::forward_kinematics(&model, &mut data);
        velocity::compute_velocities(&model, &mut data);
        let mut f = vec![0.0; cfg.local_dim(&model)];
        motion::local_features(&model, &data, &cfg, &mut f);
        out.local.push(f);
        summaries.push(motion::frame_summary(&model, &data, &cfg));
        out.body_pos
            .push(data.xpos[1..].iter().map(|p| p.to_array()).collect());
        out.body_quat
            .push(data.xquat[1..].iter().map(|&q| wxyz(q)).collect());
        body_local_rotations(&model, &data, &mut local_rot);
        out.body_local_quat
            .push(local_rot.iter().map(|&q| wxyz(q)).collect());
    }
    for w in summaries.windows(window) {
        let mut g = vec![0.0; cfg.global_dim()];
        motion::global_features(&cfg, w, dt, &mut g);
        out.global.push(g);
    }
    serde_json::to_string(&out).map_err(|e| e.to_string())
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MetricsInput {
    sim: Vec<Vec<[f64; 3]>>,
    #[serde(rename = "ref")]
    reference: Vec<Vec<[f64; 3]>>,
    #[serde(default)]
    sim_quat: Option<Vec<Vec<[f64; 4]>>>,
    #[serde(default)]
    ref_quat: Option<Vec<Vec<[f64; 4]>>>,
}

#[derive(Serialize)]
struct MetricsOutput {
    pose_error: Vec<f64>,
    global_mean_error: Vec<f64>,
    global_max_error: Vec<f64>,
    root_position_error: Vec<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    joint_rotation_error: Option<Vec<f64>>,
    success: bool,
}

fn check_steps<const N: usize>(
    name: &str,
    a: &[Vec<[f64; N]>],
    b: &[Vec<[f64; N]>],
) -> Result<(), String> {
    if a.len() != b.len() {
        return Err(format!(
            "{name}: {} simulated steps but {} reference steps",
            a.len(),
            b.len()
        ));
    }
    for (t, (x, y)) in a.iter().zip(b).enumerate() {
        if x.len() != y.len() || x.is_empty() {
            return Err(format!(
                "{name} step {t}: {} simulated and {} reference bodies (need equal, non-zero)",
                x.len(),
                y.len()
            ));
        }
        if x.iter().chain(y).flatten().any(|v| !v.is_finite()) {
            return Err(format!("{name} step {t}: a value is not finite"));
        }
    }
    Ok(())
}

fn metrics_cmd() -> Result<String, String> {
    let input: MetricsInput =
        serde_json::from_str(&read_stdin()?).map_err(|e| format!("malformed input JSON: {e}"))?;
    check_steps("positions", &input.sim, &input.reference)?;
    let v3 = |s: &[[f64; 3]]| s.iter().map(|p| DVec3::from_array(*p)).collect::<Vec<_>>();
    let mut out = MetricsOutput {
        pose_error: Vec::new(),
        global_mean_error: Vec::new(),
        global_max_error: Vec::new(),
        root_position_error: Vec::new(),
        joint_rotation_error: None,
        success: false,
    };
    for (s, r) in input.sim.iter().zip(&input.reference) {
        let (s, r) = (v3(s), v3(r));
        out.pose_error.push(metrics::pose_error(&s, &r));
        out.global_mean_error
            .push(metrics::global_mean_error(&s, &r));
        out.global_max_error.push(metrics::global_max_error(&s, &r));
        out.root_position_error
            .push(metrics::root_position_error(&s, &r));
    }
    match (&input.sim_quat, &input.ref_quat) {
        (Some(sq), Some(rq)) => {
            check_steps("quaternions", sq, rq)?;
            let quats = |s: &[[f64; 4]]| {
                s.iter()
                    .map(|q| DQuat::from_xyzw(q[1], q[2], q[3], q[0]).normalize())
                    .collect::<Vec<_>>()
            };
            out.joint_rotation_error = Some(
                sq.iter()
                    .zip(rq)
                    .map(|(a, b)| metrics::joint_rotation_error(&quats(a), &quats(b)))
                    .collect(),
            );
        }
        (None, None) => {}
        _ => return Err("give both sim_quat and ref_quat, or neither".into()),
    }
    out.success = metrics::is_success(&out.global_mean_error);
    serde_json::to_string(&out).map_err(|e| e.to_string())
}

#[derive(Serialize)]
struct ClipOut {
    name: String,
    weight: f64,
    looping: bool,
    fps: f64,
    duration: f64,
    q: Vec<Vec<f64>>,
    qd: Vec<Vec<f64>>,
}

#[derive(Serialize)]
struct ClipsOutput {
    clips: Vec<ClipOut>,
}

fn clip_cmd(dataset: &str, model_path: &str, fps: Option<&String>) -> Result<String, String> {
    let model = Arc::new(load_model(model_path)?);
    let fps: f64 = match fps {
        Some(s) => s
            .parse()
            .map_err(|_| format!("FPS {s:?} is not a number"))?,
        None => 30.0,
    };
    if !(fps.is_finite() && fps > 0.0) {
        return Err(format!("FPS {fps} is not a positive number"));
    }
    let lib = if dataset == "default" {
        motion::default_clip::library(model.clone())
    } else {
        motion::manifest::load_library(Path::new(dataset), model.clone())
    }
    .map_err(|e| e.to_string())?;
    let mut out = ClipsOutput { clips: Vec::new() };
    let (mut q, mut qd) = (vec![0.0; model.nq], vec![0.0; model.nv]);
    for i in 0..lib.num_clips() {
        let c = lib.clip(i);
        let d = c.duration();
        let n = (d * fps + 1e-9).floor() as usize;
        let mut co = ClipOut {
            name: c.name.clone(),
            weight: lib.weight(i),
            looping: c.looping,
            fps,
            duration: d,
            q: Vec::with_capacity(n + 1),
            qd: Vec::with_capacity(n + 1),
        };
        for k in 0..=n {
            lib.state_at(i, k as f64 / fps, &mut q, &mut qd);
            co.q.push(q.clone());
            co.qd.push(qd.clone());
        }
        out.clips.push(co);
    }
    serde_json::to_string(&out).map_err(|e| e.to_string())
}

const USAGE: &str = "usage: motion-inspect features MODEL.xml < in.json | metrics < in.json | \
                     clip DATASET|default MODEL.xml [FPS]";

fn run(args: &[String]) -> Result<String, String> {
    match args.first().map(String::as_str) {
        Some("features") if args.len() == 2 => features(&args[1]),
        Some("metrics") if args.len() == 1 => metrics_cmd(),
        Some("clip") if args.len() == 3 || args.len() == 4 => {
            clip_cmd(&args[1], &args[2], args.get(3))
        }
        _ => Err(USAGE.into()),
    }
}

/// `motion-inspect --help`.
const HELP: &str = r#"motion-inspect: the motion crate's features, metrics and clips as JSON (used by the
Python cross-checks; MuJoCo coordinates: q = qpos, qd = qvel, Z up, metres).

usage:
  motion-inspect features MODEL.xml < in.json > out.json
  motion-inspect metrics < in.json > out.json
  motion-inspect clip DATASET MODEL.xml [FPS] > out.json

features: the discriminator features of states
  in:  {"q": [[nq]...], "qd": [[nv]...], "window": k (optional, 10), "dt": s (optional, 1/30)}
  out: {"local_names", "local": [[...]] (one row per state), "global_names", "global": [[...]]
        (one row per window of k consecutive states, dt apart), "body_names", "body_pos"
        [[[x,y,z]]] (world), "body_quat" [[[w,x,y,z]]] (world), "body_local_quat" (relative to
        the parent), "key_bodies", "root_body"}

metrics: the study's pose error and its companions, per step
  in:  {"sim": [[[x,y,z] per body] per step], "ref": same shape,
        "sim_quat"/"ref_quat": [[[w,x,y,z] per body] per step] (optional, body-local)}
  out: {"pose_error", "global_mean_error", "global_max_error", "root_position_error",
        "joint_rotation_error" (with quaternions): one value per step, in m (rad);
        "success": the global mean error stayed <= 0.5 m}

clip: a dataset's reference states
  DATASET: default (the generated walk) or a manifest path (e.g. datasets/walk.yaml)
  out: {"clips": [{"name", "weight", "looping", "fps", "duration" (s), "q": [[nq]...],
        "qd": [[nv]...]}]}, each clip sampled at FPS (default 30 Hz) from t = 0 to its end

example:
  echo '{"sim": [[[0,0,1],[0,0,2]]], "ref": [[[0,0,1],[0,0.1,2]]]}' | motion-inspect metrics
  {"pose_error":[0.05],...}

Bad input: exit status 2 and one line on stderr."#;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if help_requested(&args) {
        return print_help(HELP);
    }
    finish("motion-inspect", run(&args))
}
