//! `retarget INPUT [--skeleton FILE.asf] [--clip NAME] [--map FILE.toml] --model MODEL.xml
//!  --out OUT.npz --report REPORT.json`
//!
//! Retargets a mocap file onto an MJCF model (see `motion::retarget`). OUT.npz holds `q`
//! [T, nq], `qd` [T, nv] (MuJoCo layouts), `fps` and `joint_names`; REPORT.json the quality
//! report. Any error prints one line and exits with status 2.

use motion::export::npz::{self, NpyArray};
use motion::retarget::{self, mapping::MappingFile, RetargetOptions};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// `retarget --help`.
const HELP: &str = r#"retarget: a mocap clip onto an MJCF model, as MuJoCo qpos frames and a quality report.

usage:
  retarget INPUT --model MODEL.xml [--out OUT.npz] [--report REPORT.json]
           [--skeleton FILE.asf] [--clip NAME] [--map FILE.toml]

inputs:
  INPUT          BVH (.bvh), ASF/AMC motion (.amc, with --skeleton FILE.asf) or glTF 2.0
                 (.gltf/.glb; --clip NAME picks one of its animations, default the first)
  --model        the simulated character (MJCF), e.g. models/amp_humanoid.xml
  --map          a TOML mapping file: which source joint drives each target body, scale
                 and axes overrides (docs/retarget_map_cmu_bvh.toml is an example); it
                 replaces the automatic mapping. Without it the mapping comes from the
                 joint names (Mixamo, Rigify, Unreal, 3ds Max Biped, CMU, DAZ, numbered
                 chains) and, where a name is missing, from the skeleton's tree: a hand
                 where the finger chains meet, a neck where the arms branch off, a joint
                 between two found ones; a point no joint holds is derived (e.g. the mean
                 of the finger chains' origins). Ambiguous rigs and rigs that are not a
                 standing biped are refused with what is missing (docs/retargeting.md)
outputs (at least one):
  --out OUT.npz  q [T, nq] and qd [T, nv] (MuJoCo qpos / qvel layouts, f64), fps (scalar),
                 joint_names; export-clip and the motion manifests read it
  --report FILE  JSON, lengths in m, speeds in m/s, angles in rad:
                 frames, fps, duration_s, scale (source -> target length factor),
                 ground_offset_m, keypoint_mpjpe_m, keypoint_max_m (against the scaled,
                 grounded source, in the target's proportions unless temporal = false),
                 keypoint_mean_by_body_m, foot_skate_m_per_s,
                 source_foot_skate_m_per_s (the source's own skating on the same
                 contacts: the foot points placed on the source's foot),
                 contact_fraction, max_penetration_m, joint_limit_violations,
                 max_hinge_step_rad, flips (hinge steps faster than 30 rad/s),
                 flips_unexplained (those whose source segment turns slower than 30 rad/s),
                 max_joint_speed_rad_s and max_joint_speed_at, fast_steps (each flip:
                 frame, joint, speed_rad_s, source_joint, source_speed_rad_s),
                 correspondence [[target body, source joint], ...] (a derived point is
                 named <role>, e.g. <left_hand>), drivers [{body, source, rule, why}, ...]:
                 per driven body the source joint or derived point, the rule (name, chain,
                 root, structure, derived, mapping file) and why in words, e.g. "derived:
                 the meeting point of the finger chains Palm1.L, Palm2.L, Thumb.L ..."
  a mapping file's [options] may set temporal = false: per-frame IK solves, as before the
  temporal consistency (docs/retargeting.md)

example:
  retarget $SHARED_DATA/bvh_cmu/02_01.bvh --model models/amp_humanoid.xml \
    --out /tmp/02_01.npz --report /tmp/02_01.json

Any error prints one line on stderr and exits with status 2."#;

const USAGE: &str = "usage: retarget INPUT [--skeleton FILE.asf] [--clip NAME] [--map FILE.toml] \
--model MODEL.xml --out OUT.npz --report REPORT.json";

#[derive(Default)]
struct Args {
    input: Option<PathBuf>,
    skeleton: Option<PathBuf>,
    clip: Option<String>,
    map: Option<PathBuf>,
    model: Option<PathBuf>,
    out: Option<PathBuf>,
    report: Option<PathBuf>,
}

fn parse_args() -> Result<Args, String> {
    let mut a = Args::default();
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        let mut val = || {
            it.next()
                .ok_or_else(|| format!("{arg} needs a value; {USAGE}"))
        };
        match arg.as_str() {
            "--skeleton" => a.skeleton = Some(val()?.into()),
            "--clip" => a.clip = Some(val()?),
            "--map" => a.map = Some(val()?.into()),
            "--model" => a.model = Some(val()?.into()),
            "--out" => a.out = Some(val()?.into()),
            "--report" => a.report = Some(val()?.into()),
            s if s.starts_with("--") => return Err(format!("unknown option {s}; {USAGE}")),
            _ if a.input.is_none() => a.input = Some(arg.into()),
            _ => return Err(format!("unexpected argument {arg:?}; {USAGE}")),
        }
    }
    Ok(a)
}

fn run() -> Result<(), String> {
    let a = parse_args()?;
    let input = a.input.ok_or_else(|| format!("missing INPUT; {USAGE}"))?;
    let model_path = a.model.ok_or_else(|| format!("missing --model; {USAGE}"))?;
    if a.out.is_none() && a.report.is_none() {
        return Err(format!(
            "nothing to write: give --out and/or --report; {USAGE}"
        ));
    }
    let model = sim::mjcf::load_file(&model_path).map_err(|e| e.to_string())?;
    let map = a
        .map
        .as_deref()
        .map(MappingFile::load)
        .transpose()
        .map_err(|e| e.to_string())?;
    let options = map
        .as_ref()
        .map(RetargetOptions::from_map)
        .unwrap_or_default();
    let source = retarget::source::load_source(&input, a.skeleton.as_deref(), a.clip.as_deref())
        .map_err(|e| e.to_string())?;
    let name = input
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let start = std::time::Instant::now();
    let r = retarget::retarget(&source, &model, map.as_ref(), &options, &name)
        .map_err(|e| e.to_string())?;
    let secs = start.elapsed().as_secs_f64();
    if let Some(out) = &a.out {
        write_npz(out, &model, &r).map_err(|e| e.to_string())?;
    }
    if let Some(path) = &a.report {
        let mut v = serde_json::to_value(&r.report).map_err(|e| e.to_string())?;
        v["retarget_seconds"] = serde_json::json!(secs);
        let text = serde_json::to_string_pretty(&v).map_err(|e| e.to_string())?;
        std::fs::write(path, text + "\n").map_err(|e| format!("{}: {e}", path.display()))?;
    }
    Ok(())
}

fn write_npz(
    out: &Path,
    model: &sim::Model,
    r: &retarget::Retargeted,
) -> Result<(), motion::export::ExportError> {
    let t = r.clip.num_frames();
    let names: Vec<String> = model.joints.iter().map(|j| j.name.clone()).collect();
    npz::write(
        out,
        &[
            (
                "q",
                NpyArray::F64 {
                    shape: vec![t, model.nq],
                    data: &r.clip.frames,
                },
            ),
            (
                "qd",
                NpyArray::F64 {
                    shape: vec![t, model.nv],
                    data: &r.qd,
                },
            ),
            (
                "fps",
                NpyArray::F64 {
                    shape: vec![],
                    data: &[r.clip.fps],
                },
            ),
            ("joint_names", NpyArray::Str(&names)),
        ],
    )
}

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if sim::cli::help_requested(&args) {
        return sim::cli::print_help(HELP);
    }
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("retarget: {}", e.lines().next().unwrap_or(""));
            ExitCode::from(2)
        }
    }
}
