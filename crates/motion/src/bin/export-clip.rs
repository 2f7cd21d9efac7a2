//! `export-clip MODEL.xml IN.npz [IN2.npz ...] OUT.glb|OUT.bvh`
//!
//! Exports a clip on an MJCF model to glTF 2.0 binary (`.glb`) or BVH, chosen by the output's
//! extension (see `motion::export::gltf` and `motion::export::bvh`). IN.npz holds `q` [T, nq]
//! (MuJoCo `qpos` layout, f64 or f32) and a scalar `fps`, as written by the `retarget` CLI or by
//! `numpy.savez(path, q=q, fps=fps)`. Several inputs (`.glb` only) give one character each in one
//! file, named after the input's file stem (`policy.npz`, `reference.npz`: nodes `policy_pelvis`,
//! `reference_pelvis`, ...), as `py_client/evaluate.py` writes a rollout beside its reference.
//! Any error prints one line and exits with status 2.

use motion::export;
use std::path::PathBuf;
use std::process::ExitCode;

const USAGE: &str = "usage: export-clip MODEL.xml IN.npz [IN2.npz ...] OUT.glb|OUT.bvh";

/// `export-clip --help`.
const HELP: &str = r#"export-clip: clips on an MJCF model as glTF 2.0 binary (.glb) or BVH, for Blender and
three.js.

usage:
  export-clip MODEL.xml IN.npz [IN2.npz ...] OUT.glb|OUT.bvh

inputs:
  MODEL.xml   the model the clips are on (e.g. models/amp_humanoid.xml)
  IN.npz      q [T, nq] (MuJoCo qpos layout, f64 or f32) and a scalar fps, as `retarget`
              writes it or numpy.savez(path, q=q, fps=fps)
output (chosen by the extension):
  OUT.glb     one skinned character per input (an armature with a joint per body, rotation
              and root translation channels, a box mesh per body), named after the input's
              file stem: policy.npz and reference.npz give nodes policy_pelvis,
              reference_pelvis, ... in one scene and one animation
  OUT.bvh     one input only: the armature and its channels (metres, Y up, Euler angles
              in degrees)

example:
  export-clip models/amp_humanoid.xml policy.npz reference.npz rollout.glb

Any error prints one line on stderr and exits with status 2."#;

fn run() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (model_path, inputs, output) = match args.as_slice() {
        [model, inputs @ .., output] if !inputs.is_empty() => (model, inputs, output),
        _ => {
            return Err(format!(
                "expected 3 arguments (or more: one IN.npz per character), got {}; {USAGE}",
                args.len()
            ))
        }
    };
    let output = PathBuf::from(output);
    let ext = output
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    if ext != "glb" && ext != "bvh" {
        return Err(format!(
            "{}: output extension must be .glb or .bvh; {USAGE}",
            output.display()
        ));
    }
    if ext == "bvh" && inputs.len() > 1 {
        return Err(format!(
            "{}: a .bvh holds one character, {} inputs given; {USAGE}",
            output.display(),
            inputs.len()
        ));
    }
    let model = sim::mjcf::load_file(model_path).map_err(|e| e.to_string())?;
    let clips = inputs
        .iter()
        .map(|input| export::npz::read_clip(input.as_ref(), &model))
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| e.to_string())?;
    for (i, a) in clips.iter().enumerate() {
        if clips[..i].iter().any(|b| b.name == a.name) {
            return Err(format!(
                "two inputs are named {:?}: each character needs its own file name",
                a.name
            ));
        }
    }
    match ext.as_str() {
        "glb" => export::gltf::write_characters(&model, &clips, &output),
        _ => export::bvh::write_clip(&model, &clips[0], &output),
    }
    .map_err(|e| e.to_string())
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if sim::cli::help_requested(&args) {
        return sim::cli::print_help(HELP);
    }
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("export-clip: {}", e.lines().next().unwrap_or(""));
            ExitCode::from(2)
        }
    }
}
