//! `sim-inspect`: the command-line window into the dynamics used by the cross-check tests.
//!
//! `sim-inspect dynamics MODEL.xml < in.json > out.json`
//!   in:  {"q": [[nq]...], "qd": [[nv]...], "tau": [[nv]...]}
//!   out: {"nq", "nv", "nbody", "body_names", "total_mass", "body_pos", "body_quat",
//!         "mass_matrix", "bias", "passive", "qacc"} with MuJoCo's meanings (xpos, xquat, qM,
//!         qfrc_bias, qfrc_passive, unconstrained qacc with qfrc_applied = tau).
//! Bad input → exit code 2 and one line on stderr.

use serde::{Deserialize, Serialize};
use sim::{crba, forward, rnea, Data, Model};
use std::io::{Read, Write};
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
    body_pos: Vec<Vec<[f64; 3]>>,
    body_quat: Vec<Vec<[f64; 4]>>,
    mass_matrix: Vec<Vec<Vec<f64>>>,
    bias: Vec<Vec<f64>>,
    passive: Vec<Vec<f64>>,
    qacc: Vec<Vec<f64>>,
}

fn usage() -> String {
    "usage: sim-inspect dynamics MODEL.xml < in.json > out.json".to_string()
}

fn load_model(path: &str) -> Result<Model, String> {
    sim::mjcf::load_file(path).map_err(|e| e.to_string())
}

fn read_stdin() -> Result<String, String> {
    let mut text = String::new();
    std::io::stdin()
        .read_to_string(&mut text)
        .map_err(|e| format!("cannot read stdin: {e}"))?;
    Ok(text)
}

fn check_rows(name: &str, rows: &[Vec<f64>], width: usize, width_name: &str) -> Result<(), String> {
    for (i, row) in rows.iter().enumerate() {
        if row.len() != width {
            return Err(format!(
                "{name}[{i}] has {} values, expected {width_name} = {width}",
                row.len()
            ));
        }
        if let Some(k) = row.iter().position(|v| !v.is_finite()) {
            return Err(format!("{name}[{i}][{k}] is not finite"));
        }
    }
    Ok(())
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
        out.mass_matrix
            .push(data.qm.chunks(nv).map(|r| r.to_vec()).collect());
        out.bias.push(data.qfrc_bias.clone());
        out.passive.push(data.qfrc_passive.clone());
        out.qacc.push(data.qacc.clone());
    }
    serde_json::to_string(&out).map_err(|e| format!("cannot write output: {e}"))
}

fn run(args: &[String]) -> Result<String, String> {
    match args {
        [cmd, model] if cmd == "dynamics" => dynamics(model),
        _ => Err(usage()),
    }
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match run(&args) {
        Ok(text) => {
            let mut stdout = std::io::stdout().lock();
            if writeln!(stdout, "{text}").is_err() {
                return ExitCode::from(2);
            }
            ExitCode::SUCCESS
        }
        Err(msg) => {
            eprintln!("sim-inspect: {}", msg.replace('\n', " "));
            ExitCode::from(2)
        }
    }
}
