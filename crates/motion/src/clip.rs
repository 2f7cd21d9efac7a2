//! The one internal clip format: frames of MuJoCo `qpos` on a simulation model, at a fixed rate.
//!
//! A [`Clip`] holds `T` frames of `q` (row-major `T × nq`, MuJoCo's `qpos` layout: free joint
//! position in metres then quaternion w, x, y, z; hinges in radians), sampled at `fps` frames per
//! second, so frame `i` is at time `i / fps` and the clip lasts `(T − 1) / fps` seconds.
//! Velocities are not stored: they are derived from the frames one documented way (central
//! differences, [`crate::velocity::frame_velocities`]).
//!
//! A **looping** clip's last frame is the same pose as its first, displaced by one cycle (the
//! root's horizontal position and, if the clip turns, its heading): time `(T − 1)/fps` of cycle
//! `n` is time 0 of cycle `n + 1`. DeepMimic's `"Loop": "wrap"` and MimicKit's `WRAP` clips follow
//! this convention.

use crate::quat::TripleAxes;
use crate::readers::ReadError;
use sim::model::JointKind;
use sim::Model;
use std::path::PathBuf;

/// Everything that can go wrong building clips and libraries. Messages name the file and line,
/// or the clip and frame, or the model and the missing item.
#[derive(Debug, thiserror::Error)]
pub enum MotionError {
    /// A file could not be read.
    #[error("{}: cannot read: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        #[source]
        source: std::io::Error,
    },
    /// A mocap reader rejected a file (its message names the file and line).
    #[error(transparent)]
    Read(#[from] ReadError),
    /// A dataset manifest is malformed. `line` is 1-based; 0 when unknown.
    #[error("{}:{line}: {message}", file.display())]
    Manifest {
        /// The manifest file.
        file: PathBuf,
        /// The line of the offending entry (1-based; 0 when unknown).
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A clip does not fit the model or is malformed at some frame.
    #[error("clip {clip:?}{}: {message}", frame.map(|f| format!(", frame {f}")).unwrap_or_default())]
    Clip {
        /// The clip's name.
        clip: String,
        /// The first bad frame (0-based), when the problem is in one.
        frame: Option<usize>,
        /// What is wrong.
        message: String,
    },
    /// A model lacks a body or joint the operation needs, or has a structure it cannot handle.
    #[error("model {model:?}: {message}")]
    Model {
        /// The model's name.
        model: String,
        /// What it lacks or what is wrong with it.
        message: String,
    },
    /// A library or sampler was configured wrongly (no clips, bad weight, bad window).
    #[error("{0}")]
    Config(String),
}

impl MotionError {
    pub(crate) fn clip(clip: &str, frame: Option<usize>, message: impl Into<String>) -> Self {
        MotionError::Clip {
            clip: clip.to_string(),
            frame,
            message: message.into(),
        }
    }

    pub(crate) fn model(model: &Model, message: impl Into<String>) -> Self {
        MotionError::Model {
            model: model.name.clone(),
            message: message.into(),
        }
    }
}

/// One clip on a simulation skeleton.
#[derive(Clone, Debug, PartialEq)]
pub struct Clip {
    /// Name (the file stem for loaded clips).
    pub name: String,
    /// Frames per second (Hz).
    pub fps: f64,
    /// Values per frame (the model's `nq`).
    pub nq: usize,
    /// The model's `nv` (velocities derived from the frames have this length).
    pub nv: usize,
    /// `T × nq` values, row-major, MuJoCo `qpos` layout.
    pub frames: Vec<f64>,
    /// Whether the clip repeats (see the module docs).
    pub looping: bool,
}

impl Clip {
    /// Number of frames `T`.
    pub fn num_frames(&self) -> usize {
        self.frames.len().checked_div(self.nq).unwrap_or(0)
    }

    /// Duration `(T − 1) / fps` (s).
    pub fn duration(&self) -> f64 {
        (self.num_frames().saturating_sub(1)) as f64 / self.fps
    }

    /// Frame `i` (`nq` values).
    pub fn frame(&self, i: usize) -> &[f64] {
        &self.frames[i * self.nq..(i + 1) * self.nq]
    }

    /// Checks the clip against `model`: sizes, at least one frame, a positive finite rate and
    /// finite values. Errors name the clip and the first bad frame.
    pub fn validate(&self, model: &Model) -> Result<(), MotionError> {
        if self.nq != model.nq || self.nv != model.nv {
            return Err(MotionError::clip(
                &self.name,
                None,
                format!(
                    "has nq = {}, nv = {} but model {:?} has nq = {}, nv = {}",
                    self.nq, self.nv, model.name, model.nq, model.nv
                ),
            ));
        }
        if self.frames.is_empty() || !self.frames.len().is_multiple_of(self.nq) {
            return Err(MotionError::clip(
                &self.name,
                None,
                format!(
                    "has {} values, not a positive multiple of nq = {}",
                    self.frames.len(),
                    self.nq
                ),
            ));
        }
        if !(self.fps.is_finite() && self.fps > 0.0) {
            return Err(MotionError::clip(
                &self.name,
                None,
                format!("frame rate {} is not a positive number", self.fps),
            ));
        }
        if let Some(i) = self.frames.iter().position(|v| !v.is_finite()) {
            return Err(MotionError::clip(
                &self.name,
                Some(i / self.nq),
                format!("value {} is not finite", i % self.nq),
            ));
        }
        if self.looping && self.num_frames() < 2 {
            return Err(MotionError::clip(
                &self.name,
                None,
                "a looping clip needs at least 2 frames",
            ));
        }
        Ok(())
    }
}

/// How the coordinates of one group of joints are interpolated and differentiated.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum JointGroup {
    /// A free joint: position lerp, quaternion slerp; velocity = world linear + body angular.
    Free {
        /// `qpos` address of the 7 coordinates (position m, then quaternion w, x, y, z).
        qadr: usize,
        /// `qvel` address of the 6 velocities (world linear m/s, then body angular rad/s).
        dadr: usize,
    },
    /// A ball joint: quaternion slerp; velocity = angular velocity in the child frame.
    Ball {
        /// `qpos` address of the quaternion (w, x, y, z).
        qadr: usize,
        /// `qvel` address of the 3 angular velocities (rad/s, child frame).
        dadr: usize,
    },
    /// Three hinges of one body about orthonormal axes (a spherical joint written as a hinge
    /// triple): slerp of the composed rotation, converted back to the triple's angles.
    Triple {
        /// `qpos` (= `qvel`, as hinges have one of each) addresses of the three hinges.
        qadr: [usize; 3],
        /// `qvel` addresses of the three hinges.
        dadr: [usize; 3],
        /// `qpos0` of the three hinges (angles are measured from it).
        q0: [f64; 3],
        /// The three hinge axes, in order (the triple's intrinsic Euler convention).
        axes: TripleAxes,
        /// Joint ranges (rad); ±∞ for unlimited hinges.
        range: [[f64; 2]; 3],
    },
    /// Any other hinge or slide: linear interpolation of the coordinate.
    Scalar {
        /// `qpos` address of the coordinate (rad or m).
        qadr: usize,
        /// `qvel` address of its velocity.
        dadr: usize,
        /// Joint range (rad or m); ±∞ when unlimited.
        range: [f64; 2],
    },
}

/// The joints of a model grouped for interpolation: see [`JointGroup`]. Built once per model.
#[derive(Clone, Debug)]
pub struct JointLayout {
    /// The groups in body order (the model's joint order), covering every joint once.
    pub groups: Vec<JointGroup>,
}

impl JointLayout {
    /// Groups the joints of `model`. Three consecutive hinges of one body whose axes are
    /// orthonormal form a [`JointGroup::Triple`]; other hinges and slides are scalars.
    pub fn new(model: &Model) -> Self {
        let mut groups = Vec::new();
        for body in &model.bodies {
            let joints = &model.joints[body.joint_adr..body.joint_adr + body.joint_num];
            let mut k = 0;
            while k < joints.len() {
                let j = &joints[k];
                match j.kind {
                    JointKind::Free => {
                        groups.push(JointGroup::Free {
                            qadr: j.qpos_adr,
                            dadr: j.dof_adr,
                        });
                        k += 1;
                        continue;
                    }
                    JointKind::Ball => {
                        groups.push(JointGroup::Ball {
                            qadr: j.qpos_adr,
                            dadr: j.dof_adr,
                        });
                        k += 1;
                        continue;
                    }
                    _ => {}
                }
                if k + 3 <= joints.len() {
                    let t = &joints[k..k + 3];
                    if t.iter().all(|j| j.kind == JointKind::Hinge) {
                        if let Some(axes) = TripleAxes::new(t[0].axis, t[1].axis, t[2].axis) {
                            let range = |j: &sim::model::Joint| {
                                if j.limited {
                                    j.range
                                } else {
                                    [f64::NEG_INFINITY, f64::INFINITY]
                                }
                            };
                            groups.push(JointGroup::Triple {
                                qadr: [t[0].qpos_adr, t[1].qpos_adr, t[2].qpos_adr],
                                dadr: [t[0].dof_adr, t[1].dof_adr, t[2].dof_adr],
                                q0: [
                                    model.qpos0[t[0].qpos_adr],
                                    model.qpos0[t[1].qpos_adr],
                                    model.qpos0[t[2].qpos_adr],
                                ],
                                axes,
                                range: [range(&t[0]), range(&t[1]), range(&t[2])],
                            });
                            k += 3;
                            continue;
                        }
                    }
                }
                groups.push(JointGroup::Scalar {
                    qadr: j.qpos_adr,
                    dadr: j.dof_adr,
                    range: if j.limited {
                        j.range
                    } else {
                        [f64::NEG_INFINITY, f64::INFINITY]
                    },
                });
                k += 1;
            }
        }
        Self { groups }
    }

    /// The free joint's `(qpos, qvel)` addresses, if the model has one at its root.
    pub fn free_joint(&self) -> Option<(usize, usize)> {
        self.groups.iter().find_map(|g| match *g {
            JointGroup::Free { qadr, dadr } => Some((qadr, dadr)),
            _ => None,
        })
    }
}
