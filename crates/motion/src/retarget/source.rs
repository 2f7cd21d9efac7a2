//! Loading a source clip for retargeting by file extension.

use super::RetargetError;
use crate::readers::{asf_amc, bvh, gltf};
use crate::skeleton::SourceClip;
use std::path::Path;

/// Reads `input` as BVH (`.bvh`), ASF/AMC (`.amc`, with `skeleton` = the `.asf`) or glTF
/// (`.glb`/`.gltf`, `clip` = animation name). BVH: a leading reference T-pose frame is
/// dropped; lengths stay in file units (the retargeter scales by leg length).
pub fn load_source(
    input: &Path,
    skeleton: Option<&Path>,
    clip: Option<&str>,
) -> Result<SourceClip, RetargetError> {
    let ext = input
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let clip = match ext.as_str() {
        "bvh" => {
            let opts = bvh::BvhOptions {
                scale: 1.0,
                skip_tpose: true,
            };
            bvh::load(input, &opts)?.clip
        }
        "amc" => {
            let asf = skeleton.ok_or_else(|| {
                RetargetError::Input(format!(
                    "{}: an AMC motion needs its skeleton: --skeleton FILE.asf",
                    input.display()
                ))
            })?;
            asf_amc::load(asf, input, &asf_amc::AsfAmcOptions::default())?.clip
        }
        "glb" | "gltf" => {
            let opts = gltf::GltfOptions {
                animation: clip.map(str::to_string),
                ..Default::default()
            };
            gltf::load(input, &opts)?.clip
        }
        _ => {
            return Err(RetargetError::Input(format!(
                "{}: unknown motion format (expected .bvh, .amc or .glb/.gltf)",
                input.display()
            )))
        }
    };
    clip.validate()
        .map_err(|m| RetargetError::Input(format!("{}: {m}", input.display())))?;
    if clip.num_frames() == 0 {
        return Err(RetargetError::Input(format!(
            "{}: no frames",
            input.display()
        )));
    }
    Ok(clip)
}
