//! Writing clips out: NumPy `.npz` ([`npz`]), glTF 2.0 binary ([`gltf`]) and BVH ([`bvh`]).
//!
//! glTF and BVH are Y up; the model is Z up. Both writers use the project's one change of basis
//! `C` ([`crate::axes`]): every body frame of the model, `(R, p)` in the Z-up world, is written
//! as `(C⁻¹·R·C, C⁻¹·p)`, so that reading the file back and applying
//! [`SourceClip::y_up_to_z_up`](crate::skeleton::SourceClip::y_up_to_z_up) gives back exactly the
//! model's body frames.

pub mod bvh;
pub mod gltf;
pub mod npz;

use crate::clip::Clip;
use glam::{DQuat, DVec3};
use sim::{Data, Model};

/// Errors of the writers and the `.npz` reader; messages name the file.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error("{path}: {message}")]
    File { path: String, message: String },
    #[error("{0}")]
    Clip(String),
}

impl ExportError {
    pub(crate) fn file(path: &std::path::Path, message: impl std::fmt::Display) -> Self {
        ExportError::File {
            path: path.display().to_string(),
            message: message.to_string(),
        }
    }
}

/// Per frame, per body `1..nbody`: the body's frame in its parent's frame (the world for
/// children of the world body), converted to Y up: `(C⁻¹·t, C⁻¹·r·C)`.
#[allow(dead_code)] // used by the glTF and BVH writers (not written yet)
pub(crate) fn local_frames(
    model: &Model,
    clip: &Clip,
) -> Result<Vec<Vec<(DVec3, DQuat)>>, ExportError> {
    clip.validate(model)
        .map_err(|e| ExportError::Clip(e.to_string()))?;
    let mut data = Data::new(model);
    let mut out = Vec::with_capacity(clip.num_frames());
    for t in 0..clip.num_frames() {
        data.q.copy_from_slice(clip.frame(t));
        sim::kinematics::forward_kinematics(model, &mut data);
        out.push(
            (1..model.nbody())
                .map(|b| {
                    let p = model.bodies[b].parent;
                    let rp = data.xquat[p];
                    let t = rp.inverse() * (data.xpos[b] - data.xpos[p]);
                    let r = (rp.inverse() * data.xquat[b]).normalize();
                    (
                        crate::axes::z_up_to_y_up_vec(t),
                        crate::axes::z_up_to_y_up_quat(r),
                    )
                })
                .collect(),
        );
    }
    Ok(out)
}
