//! The common output of every mocap reader: a source skeleton and its animation, in the source's
//! own axes, in metres and radians (quaternions), f64.
//!
//! # Conventions
//!
//! * Joint 0 is the root; every other joint's parent has a smaller index (parents first), so
//!   forward kinematics is one pass.
//! * Each joint has a local frame. `local_rotations[j]` is the full orientation of joint `j`'s
//!   frame in its parent's frame (for the root: in the world frame). It is not relative to the rest
//!   orientation: the rest pose is the pose whose local rotations equal `rest_rotation`.
//! * Joint `j`'s origin sits at `translation_j` in its parent's frame, where `translation_j` is
//!   `local_translations[j]` when the pose has them and the skeleton's `offset` otherwise. The
//!   root's world position is the pose's `root_translation` (its offset is its rest position).
//! * Forward kinematics: `R_j = R_parent · local_rotations[j]`,
//!   `p_j = p_parent + R_parent · translation_j`.

use crate::axes::{y_up_to_z_up_quat, y_up_to_z_up_vec, z_up_to_y_up_quat, z_up_to_y_up_vec};
use glam::{DQuat, DVec3};

/// Which world axis points up in a [`SourceAnimation`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UpAxis {
    /// +y up (BVH, ASF/AMC, glTF, DeepMimic).
    Y,
    /// +z up (MuJoCo).
    Z,
}

/// One joint of a [`SourceSkeleton`].
#[derive(Debug, Clone, PartialEq)]
pub struct SourceJoint {
    /// Name as written in the source file (unique names are not enforced).
    pub name: String,
    /// Index of the parent joint (always smaller than this joint's index); `None` for the root.
    pub parent: Option<usize>,
    /// Rest translation of this joint's origin in the parent's frame (metres, source axes). For the
    /// root: its rest position in the world.
    pub offset: DVec3,
    /// Local orientation in the rest pose, in the parent's frame (identity for BVH, ASF/AMC and
    /// DeepMimic, whose joint frames are all aligned with the world at rest).
    pub rest_rotation: DQuat,
    /// Position of the end site (leaf tip) in this joint's frame, metres, if the source has one.
    pub end_site: Option<DVec3>,
}

/// A joint tree, root first, parents before children.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SourceSkeleton {
    /// The joints, root at index 0.
    pub joints: Vec<SourceJoint>,
}

/// World position and orientation of one joint's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointTransform {
    /// Origin of the joint frame in the world (metres).
    pub position: DVec3,
    /// Orientation of the joint frame in the world.
    pub rotation: DQuat,
}

/// One frame of a [`SourceAnimation`].
#[derive(Debug, Clone, PartialEq)]
pub struct SourcePose {
    /// World position of the root joint's origin (metres, source axes).
    pub root_translation: DVec3,
    /// Per joint: orientation in the parent's frame (root: in the world). Unit quaternions.
    pub local_rotations: Vec<DQuat>,
    /// Per joint: translation in the parent's frame, overriding the skeleton offsets; `None` when
    /// every joint keeps its rest offset. Entry 0 is unused (the root uses `root_translation`).
    pub local_translations: Option<Vec<DVec3>>,
}

/// Frames sampled at a fixed rate.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceAnimation {
    /// Frames per second.
    pub fps: f64,
    /// The frames; frame `k` is at time `k / fps` seconds.
    pub frames: Vec<SourcePose>,
    /// Up axis of the world the poses are expressed in.
    pub up_axis: UpAxis,
}

/// A skeleton together with an animation of it.
#[derive(Debug, Clone, PartialEq)]
pub struct SourceClip {
    /// The joint tree.
    pub skeleton: SourceSkeleton,
    /// Its motion.
    pub animation: SourceAnimation,
}

impl SourceSkeleton {
    /// Number of joints.
    pub fn len(&self) -> usize {
        self.joints.len()
    }

    /// True when there are no joints.
    pub fn is_empty(&self) -> bool {
        self.joints.is_empty()
    }

    /// Index of the first joint called `name`.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Checks the structural invariants: one root at index 0, parents before children, finite
    /// offsets and unit rest rotations. Returns a message naming the first offending joint.
    pub fn validate(&self) -> Result<(), String> {
        if self.joints.is_empty() {
            return Err("skeleton has no joints".into());
        }
        for (i, j) in self.joints.iter().enumerate() {
            match (i, j.parent) {
                (0, None) => {}
                (0, Some(_)) => return Err(format!("root joint '{}' has a parent", j.name)),
                (_, None) => return Err(format!("joint '{}' is a second root", j.name)),
                (_, Some(p)) if p >= i => {
                    return Err(format!("joint '{}' comes before its parent", j.name))
                }
                _ => {}
            }
            let end_ok = j.end_site.is_none_or(|e| e.is_finite());
            if !j.offset.is_finite() || !end_ok {
                return Err(format!("joint '{}' has a non-finite offset", j.name));
            }
            if !j.rest_rotation.is_finite() || (j.rest_rotation.length() - 1.0).abs() > 1e-6 {
                return Err(format!("joint '{}' has a non-unit rest rotation", j.name));
            }
        }
        Ok(())
    }

    /// The rest pose: rest rotations, rest offsets, root at its rest position.
    pub fn rest_pose(&self) -> SourcePose {
        SourcePose {
            root_translation: self.joints.first().map_or(DVec3::ZERO, |j| j.offset),
            local_rotations: self.joints.iter().map(|j| j.rest_rotation).collect(),
            local_translations: None,
        }
    }

    /// World transform of every joint frame in `pose` (forward kinematics, see the module docs).
    ///
    /// # Panics
    /// If `pose` does not hold one rotation (and translation, when present) per joint.
    pub fn global_transforms(&self, pose: &SourcePose) -> Vec<JointTransform> {
        let n = self.joints.len();
        assert_eq!(pose.local_rotations.len(), n, "pose has wrong joint count");
        if let Some(t) = &pose.local_translations {
            assert_eq!(t.len(), n, "pose has wrong translation count");
        }
        let mut out: Vec<JointTransform> = Vec::with_capacity(n);
        for (i, joint) in self.joints.iter().enumerate() {
            let local_rot = pose.local_rotations[i];
            let world = match joint.parent {
                None => JointTransform {
                    position: pose.root_translation,
                    rotation: local_rot,
                },
                Some(p) => {
                    let parent = out[p];
                    let t = pose
                        .local_translations
                        .as_ref()
                        .map_or(joint.offset, |t| t[i]);
                    JointTransform {
                        position: parent.position + parent.rotation * t,
                        rotation: parent.rotation * local_rot,
                    }
                }
            };
            out.push(world);
        }
        out
    }

    /// World position of every joint origin in `pose` (metres, source axes).
    ///
    /// # Panics
    /// As [`global_transforms`](Self::global_transforms).
    pub fn global_positions(&self, pose: &SourcePose) -> Vec<DVec3> {
        self.global_transforms(pose)
            .into_iter()
            .map(|t| t.position)
            .collect()
    }

    /// World position of every joint's end site in `pose` (`None` for joints without one).
    ///
    /// # Panics
    /// As [`global_transforms`](Self::global_transforms).
    pub fn global_end_sites(&self, pose: &SourcePose) -> Vec<Option<DVec3>> {
        let world = self.global_transforms(pose);
        self.joints
            .iter()
            .zip(world)
            .map(|(j, w)| j.end_site.map(|e| w.position + w.rotation * e))
            .collect()
    }

    fn map_axes(&self, vec: fn(DVec3) -> DVec3, quat: fn(DQuat) -> DQuat) -> SourceSkeleton {
        let joints = self
            .joints
            .iter()
            .map(|j| SourceJoint {
                name: j.name.clone(),
                parent: j.parent,
                offset: vec(j.offset),
                rest_rotation: quat(j.rest_rotation),
                end_site: j.end_site.map(vec),
            })
            .collect();
        SourceSkeleton { joints }
    }
}

impl SourcePose {
    fn map_axes(&self, vec: fn(DVec3) -> DVec3, quat: fn(DQuat) -> DQuat) -> SourcePose {
        SourcePose {
            root_translation: vec(self.root_translation),
            local_rotations: self.local_rotations.iter().map(|&q| quat(q)).collect(),
            local_translations: self
                .local_translations
                .as_ref()
                .map(|t| t.iter().map(|&v| vec(v)).collect()),
        }
    }
}

impl SourceClip {
    /// Number of frames.
    pub fn num_frames(&self) -> usize {
        self.animation.frames.len()
    }

    /// Time of the last frame, `(frames - 1) / fps` seconds (0 for fewer than two frames).
    pub fn duration(&self) -> f64 {
        self.num_frames().saturating_sub(1) as f64 / self.animation.fps
    }

    /// World joint positions of frame `frame` (metres, in the clip's axes).
    ///
    /// # Panics
    /// If `frame` is out of range.
    pub fn global_positions(&self, frame: usize) -> Vec<DVec3> {
        self.skeleton
            .global_positions(&self.animation.frames[frame])
    }

    /// Checks the skeleton invariants and that every frame matches the skeleton and is finite.
    pub fn validate(&self) -> Result<(), String> {
        self.skeleton.validate()?;
        if !(self.animation.fps.is_finite() && self.animation.fps > 0.0) {
            return Err(format!("frame rate {} is not positive", self.animation.fps));
        }
        let n = self.skeleton.len();
        for (k, f) in self.animation.frames.iter().enumerate() {
            if f.local_rotations.len() != n
                || f.local_translations.as_ref().is_some_and(|t| t.len() != n)
            {
                return Err(format!("frame {k} does not have {n} joints"));
            }
            let finite = f.root_translation.is_finite()
                && f.local_rotations.iter().all(|q| q.is_finite())
                && f.local_translations
                    .as_ref()
                    .is_none_or(|t| t.iter().all(|v| v.is_finite()));
            if !finite {
                return Err(format!("frame {k} has non-finite values"));
            }
        }
        Ok(())
    }

    /// The same clip expressed in MuJoCo's Z-up world: every position, offset and rotation is
    /// mapped with the change of basis `C` (+90° about x, `(x, y, z) ↦ (x, -z, y)`), see
    /// [`crate::axes`]. World joint positions of the result are `C·p` of the original's. A clip
    /// that is already Z up is returned unchanged.
    pub fn y_up_to_z_up(&self) -> SourceClip {
        if self.animation.up_axis == UpAxis::Z {
            return self.clone();
        }
        self.map_axes(y_up_to_z_up_vec, y_up_to_z_up_quat, UpAxis::Z)
    }

    /// Inverse of [`y_up_to_z_up`](Self::y_up_to_z_up): maps a Z-up clip back to Y up with `C⁻¹`.
    /// A clip that is already Y up is returned unchanged.
    pub fn z_up_to_y_up(&self) -> SourceClip {
        if self.animation.up_axis == UpAxis::Y {
            return self.clone();
        }
        self.map_axes(z_up_to_y_up_vec, z_up_to_y_up_quat, UpAxis::Y)
    }

    fn map_axes(
        &self,
        vec: fn(DVec3) -> DVec3,
        quat: fn(DQuat) -> DQuat,
        up_axis: UpAxis,
    ) -> SourceClip {
        SourceClip {
            skeleton: self.skeleton.map_axes(vec, quat),
            animation: SourceAnimation {
                fps: self.animation.fps,
                frames: self
                    .animation
                    .frames
                    .iter()
                    .map(|f| f.map_axes(vec, quat))
                    .collect(),
                up_axis,
            },
        }
    }
}
