//! glTF 2.0 binary (`.glb`) writer: a clip on a `sim::Model` as a node hierarchy with one TRS
//! animation.
//!
//! * One node per model body (the world excluded; a synthetic `world` root node only when several
//!   bodies hang from the world), children mirroring `Model.bodies` parents, named after the
//!   bodies. Each node's rest TRS is the body's local frame at the clip's first frame.
//! * One skin whose joints are all the nodes (inverse bind matrices = inverse world transforms at
//!   the first frame), so skin-based importers (Blender's armature import, this crate's
//!   [`crate::readers::gltf`]) see the hierarchy as a skeleton. No mesh: a node hierarchy
//!   animates in Blender and three.js as it is.
//! * One animation: per node a `rotation` channel (VEC4 float, x y z w, unit length, sign chosen
//!   continuous from frame to frame: `q_k ← −q_k` when `q_k · q_{k−1} < 0`) and a `translation`
//!   channel (VEC3 float, metres), LINEAR samplers sharing one time accessor (`t_k = k / fps`
//!   seconds, with its min and max).
//! * Axes: glTF is Y up, MuJoCo Z up. Every sample is converted (there is no extra root node):
//!   a body frame `(R, p)` of the Z-up world is written as `(C⁻¹·R·C, C⁻¹·p)` with
//!   `C⁻¹: (x, y, z)_mujoco ↦ (x, z, −y)_gltf`, the inverse of [`crate::axes::y_up_to_z_up_vec`].
//!   Reading the file back and applying `y_up_to_z_up` gives the model's body frames.
//! * Values are f32, as glTF requires for these accessors: positions round to ~1e-7 m.

use super::{ExportError, ExportTree};
use crate::clip::Clip;
use glam::{DAffine3, DQuat};
use serde_json::{json, Value};
use sim::Model;
use std::path::Path;

/// Writes `clip` on `model` as a `.glb` file (see the module docs).
pub fn write_clip(model: &Model, clip: &Clip, path: &Path) -> Result<(), ExportError> {
    let bytes = to_glb_bytes(model, clip)?;
    std::fs::write(path, bytes).map_err(|e| ExportError::file(path, e))
}

/// The `.glb` bytes of `clip` on `model` (see the module docs).
pub fn to_glb_bytes(model: &Model, clip: &Clip) -> Result<Vec<u8>, ExportError> {
    let tree = ExportTree::new(model, clip)?;
    let n = tree.len();
    let frames = tree.frames.len();
    let children = tree.children();
    let mut bin = Bin::default();

    // Time accessor: t_k = k / fps (s).
    let times: Vec<f32> = (0..frames).map(|k| (k as f64 / clip.fps) as f32).collect();
    let t_max = times.last().copied().unwrap_or(0.0);
    let time_acc = bin.accessor(&times, "SCALAR", Some((vec![0.0], vec![t_max])));

    let mut channels = Vec::with_capacity(2 * n);
    let mut samplers = Vec::with_capacity(2 * n);
    for j in 0..n {
        let mut rot = Vec::with_capacity(4 * frames);
        let mut tra = Vec::with_capacity(3 * frames);
        let mut prev: Option<DQuat> = None;
        for f in &tree.frames {
            let (t, mut r) = f[j];
            r = r.normalize();
            // Sign continuity: q and −q are the same rotation; keep the one nearer the last key.
            if prev.is_some_and(|p| p.dot(r) < 0.0) {
                r = -r;
            }
            prev = Some(r);
            rot.extend([r.x as f32, r.y as f32, r.z as f32, r.w as f32]);
            tra.extend([t.x as f32, t.y as f32, t.z as f32]);
        }
        for (data, kind, path) in [(rot, "VEC4", "rotation"), (tra, "VEC3", "translation")] {
            let acc = bin.accessor(&data, kind, None);
            channels.push(json!({
                "sampler": samplers.len(),
                "target": {"node": j, "path": path}
            }));
            samplers.push(json!({"input": time_acc, "output": acc, "interpolation": "LINEAR"}));
        }
    }

    // Inverse bind matrices: inverse world transforms of the first frame (column-major).
    let world0 = tree.world(0);
    let ibm: Vec<f32> = world0
        .iter()
        .flat_map(|&(p, r)| {
            DAffine3::from_rotation_translation(r, p)
                .inverse()
                .to_cols_array()
                .map(|v| v as f32)
                .into_iter()
                .collect::<Vec<_>>()
        })
        .collect();
    let ibm = {
        // DAffine3 has 12 values; expand each to a 4×4 matrix with the last row (0 0 0 1).
        let mut m = Vec::with_capacity(16 * n);
        for c in ibm.chunks_exact(12) {
            for col in 0..4 {
                m.extend(&c[3 * col..3 * col + 3]);
                m.push(if col == 3 { 1.0 } else { 0.0 });
            }
        }
        m
    };
    let ibm_acc = bin.accessor(&ibm, "MAT4", None);

    let nodes: Vec<Value> = (0..n)
        .map(|j| {
            let (t, r) = tree.frames[0][j];
            let r = r.normalize();
            let mut node = json!({
                "name": tree.names[j],
                "translation": [t.x as f32, t.y as f32, t.z as f32],
                "rotation": [r.x as f32, r.y as f32, r.z as f32, r.w as f32],
            });
            if !children[j].is_empty() {
                node["children"] = json!(children[j]);
            }
            node
        })
        .collect();
    let doc = json!({
        "asset": {"version": "2.0", "generator": "amp motion export (crates/motion)"},
        "scene": 0,
        "scenes": [{"name": clip.name, "nodes": [0]}],
        "nodes": nodes,
        "skins": [{"name": "skeleton", "joints": (0..n).collect::<Vec<_>>(),
                   "skeleton": 0, "inverseBindMatrices": ibm_acc}],
        "animations": [{"name": clip.name, "channels": channels, "samplers": samplers}],
        "buffers": [{"byteLength": bin.data.len()}],
        "bufferViews": bin.views,
        "accessors": bin.accessors,
    });
    let json = serde_json::to_vec(&doc).map_err(|e| ExportError::Clip(e.to_string()))?;
    if json.len() + bin.data.len() + 32 > u32::MAX as usize {
        return Err(ExportError::Clip(format!(
            "clip {:?} is too large for a .glb (over 4 GiB)",
            clip.name
        )));
    }
    Ok(glb(json, bin.data))
}

/// The binary buffer and its views and accessors (one view per accessor, all f32).
#[derive(Default)]
struct Bin {
    data: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl Bin {
    /// Appends `values` (f32, little-endian, 4-byte aligned) as one accessor of `kind`; returns
    /// its index. `bounds` = (min, max) per component, when given.
    fn accessor(
        &mut self,
        values: &[f32],
        kind: &str,
        bounds: Option<(Vec<f32>, Vec<f32>)>,
    ) -> usize {
        let comps = match kind {
            "SCALAR" => 1,
            "VEC3" => 3,
            "VEC4" => 4,
            _ => 16,
        };
        let offset = self.data.len();
        self.data
            .extend(values.iter().flat_map(|v| v.to_le_bytes()));
        self.views.push(json!({
            "buffer": 0, "byteOffset": offset, "byteLength": values.len() * 4
        }));
        let mut acc = json!({
            "bufferView": self.views.len() - 1,
            "componentType": 5126,
            "count": values.len() / comps,
            "type": kind,
        });
        if let Some((min, max)) = bounds {
            acc["min"] = json!(min);
            acc["max"] = json!(max);
        }
        self.accessors.push(acc);
        self.accessors.len() - 1
    }
}

/// A GLB container: the 12-byte header (`glTF`, version 2, total length), the JSON chunk padded
/// with spaces to 4 bytes, then the BIN chunk padded with zeros.
fn glb(mut json: Vec<u8>, mut bin: Vec<u8>) -> Vec<u8> {
    while json.len() % 4 != 0 {
        json.push(b' ');
    }
    while bin.len() % 4 != 0 {
        bin.push(0);
    }
    let total = 12 + 8 + json.len() + 8 + bin.len();
    let mut out = Vec::with_capacity(total);
    out.extend(b"glTF");
    out.extend(2u32.to_le_bytes());
    out.extend((total as u32).to_le_bytes());
    out.extend((json.len() as u32).to_le_bytes());
    out.extend(b"JSON");
    out.extend(json);
    out.extend((bin.len() as u32).to_le_bytes());
    out.extend(b"BIN\0");
    out.extend(bin);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn glb_header_and_padding() {
        let b = glb(b"{}".to_vec(), vec![1, 2, 3, 4, 5]);
        assert_eq!(&b[0..4], b"glTF");
        assert_eq!(
            u32::from_le_bytes(b[8..12].try_into().unwrap()) as usize,
            b.len()
        );
        assert_eq!(&b[20..24], b"{}  ");
        assert_eq!(&b[28..32], b"BIN\0");
        assert_eq!(&b[32..40], &[1, 2, 3, 4, 5, 0, 0, 0]);
    }
}
