//! `export-clip MODEL.xml IN.npz OUT.glb|OUT.bvh`
//!
//! Exports a clip on an MJCF model to glTF 2.0 binary (`.glb`) or BVH, chosen by the output's
//! extension (see `motion::export::gltf` and `motion::export::bvh`). IN.npz holds `q` [T, nq]
//! (MuJoCo `qpos` layout, f64 or f32) and a scalar `fps`, as written by the `retarget` CLI or by
//! `numpy.savez(path, q=q, fps=fps)`. Any error prints one line and exits with status 2.

use motion::export;
use std::path::PathBuf;
use std::process::ExitCode;

const USAGE: &str = "usage: export-clip MODEL.xml IN.npz OUT.glb|OUT.bvh";

fn run() -> Result<(), String> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.iter().any(|a| a == "-h" || a == "--help") {
        return Err(USAGE.into());
    }
    let [model_path, input, output] = args.as_slice() else {
        return Err(format!("expected 3 arguments, got {}; {USAGE}", args.len()));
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
    let model = sim::mjcf::load_file(model_path).map_err(|e| e.to_string())?;
    let clip = export::npz::read_clip(input.as_ref(), &model).map_err(|e| e.to_string())?;
    match ext.as_str() {
        "glb" => export::gltf::write_clip(&model, &clip, &output),
        _ => export::bvh::write_clip(&model, &clip, &output),
    }
    .map_err(|e| e.to_string())
}

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("export-clip: {}", e.lines().next().unwrap_or(""));
            ExitCode::from(2)
        }
    }
}
