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
    /// A file could not be written or read, or is malformed.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// The clips or their model cannot be exported (no clip, a model without bodies or with a
    /// body before its parent, a file too large for the format, an encoding error).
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

/// The exported joint tree: one joint per model body except the world, in body order (parents
/// before children). When more than one body hangs from the world, a synthetic joint `world`
/// (identity transform) is added as joint 0 so that the tree has one root, as BVH and a glTF skin
/// require.
pub(crate) struct ExportTree {
    /// Joint names (body names; `world` for the synthetic root).
    pub names: Vec<String>,
    /// Parent joint of each joint (`None` for the root, joint 0).
    pub parents: Vec<Option<usize>>,
    /// Model body of each joint (`None` for the synthetic root).
    pub bodies: Vec<Option<usize>>,
    /// Per frame, per joint: the joint's frame in its parent's frame, Y up, `(t, r)` (metres,
    /// unit quaternion), see [`local_frames`].
    pub frames: Vec<Vec<(DVec3, DQuat)>>,
}

impl ExportTree {
    /// Builds the tree of `model` and the local frames of every frame of `clip`.
    pub fn new(model: &Model, clip: &Clip) -> Result<ExportTree, ExportError> {
        if model.nbody() < 2 {
            return Err(ExportError::Clip(format!(
                "model {:?} has no bodies besides the world",
                model.name
            )));
        }
        let roots = (1..model.nbody())
            .filter(|&b| model.bodies[b].parent == 0)
            .count();
        let synthetic = roots != 1;
        // Joint index of body b: b with the synthetic root (the world is joint 0), else b − 1.
        let joint_of = |b: usize| if synthetic { b } else { b - 1 };
        let mut names = Vec::with_capacity(model.nbody());
        let mut parents = Vec::with_capacity(model.nbody());
        let mut bodies = Vec::with_capacity(model.nbody());
        if synthetic {
            names.push("world".to_string());
            parents.push(None);
            bodies.push(None);
        }
        for b in 1..model.nbody() {
            let p = model.bodies[b].parent;
            if p >= b {
                return Err(ExportError::Clip(format!(
                    "body {:?} comes before its parent",
                    model.bodies[b].name
                )));
            }
            names.push(model.bodies[b].name.clone());
            parents.push((p != 0 || synthetic).then(|| if p == 0 { 0 } else { joint_of(p) }));
            bodies.push(Some(b));
        }
        let mut frames = local_frames(model, clip)?;
        if synthetic {
            for f in &mut frames {
                f.insert(0, (DVec3::ZERO, DQuat::IDENTITY));
            }
        }
        Ok(ExportTree {
            names,
            parents,
            bodies,
            frames,
        })
    }

    /// Number of joints.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// Children of each joint, in joint order.
    pub fn children(&self) -> Vec<Vec<usize>> {
        let mut c = vec![Vec::new(); self.len()];
        for (j, p) in self.parents.iter().enumerate() {
            if let Some(p) = *p {
                c[p].push(j);
            }
        }
        c
    }

    /// World frame of every joint in frame `t`, Y up:
    /// `R_j = R_parent · r_j`, `p_j = p_parent + R_parent · t_j`.
    pub fn world(&self, t: usize) -> Vec<(DVec3, DQuat)> {
        let mut w: Vec<(DVec3, DQuat)> = Vec::with_capacity(self.len());
        for (j, &(tj, rj)) in self.frames[t].iter().enumerate() {
            w.push(match self.parents[j] {
                None => (tj, rj),
                Some(p) => (w[p].0 + w[p].1 * tj, (w[p].1 * rj).normalize()),
            });
        }
        w
    }
}

/// Per frame, per body `1..nbody`: the body's frame in its parent's frame (the world for
/// children of the world body), converted to Y up: `(C⁻¹·t, C⁻¹·r·C)`, where in the Z-up world
/// `t = R_parent⁻¹ · (p_body − p_parent)` (metres) and `r = R_parent⁻¹ · R_body`.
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
