//! DeepMimic `humanoid3d` clips → [`Clip`]s on the default humanoid (`models/amp_humanoid.xml`,
//! arms down, Z up), AMP_REFERENCE §9 "DeepMimic → MK conversion", arms-down variant.
//!
//! - Change of basis `C` = +90° about x ([`crate::axes`]): DeepMimic (x, y, z) ↦ (x, −z, y).
//! - Root: `p = C·p_dm`, `q_root = C·q_dm·C⁻¹`.
//! - Joints: humanoid3d and the default humanoid both have every body frame aligned with the
//!   world at rest (arms hanging down in both), so the rest offset `B` is the identity and a
//!   joint's local rotation is `C·q_dm·C⁻¹` (composed with the inverse of the model body's fixed
//!   `quat`, identity here). A hinge triple gets the intrinsic XYZ Euler angles of that rotation
//!   in its axis order ([`TripleAxes::to_angles_ranged`]): of the two Euler branches and the 2π
//!   shifts, the one inside the joint ranges if there is one, else the least outside, ties going
//!   to the one nearest the previous frame's angles; a ball joint gets the quaternion itself.
//! - Revolute joints (knees, elbows: DeepMimic angle θ about local z): `C` maps z to −y, so a
//!   hinge about +y gets `−θ` (knee = −θ_dm ∈ [0, π], elbow = −θ_dm ∈ [−π, 0]); in general the
//!   angle is the twist of the rotation about the hinge axis.
//! - Bodies are matched by name: root→pelvis, chest→torso, neck→head, `*_hip`→`*_thigh`,
//!   `*_knee`→`*_shin`, `*_ankle`→`*_foot`, `*_shoulder`→`*_upper_arm`,
//!   `*_elbow`→`*_lower_arm` (wrists are fixed: `*_hand` have no joints).
//! - Values are converted exactly, never clamped to the model's joint ranges (so the clip's
//!   forward kinematics equals DeepMimic's); [`count_out_of_range`] reports how often a frame
//!   leaves a range.
//! - Rate: the reader's `fps` (1/dt of the first frame); `"Loop": "wrap"` → looping.

use crate::axes::{y_up_to_z_up_quat, y_up_to_z_up_vec};
use crate::clip::{Clip, MotionError};
use crate::quat::{twist_angle, wrap_angle, TripleAxes};
use crate::readers::deepmimic::{self, DeepMimicMotion, JointKind as DmKind, LoopMode, HUMANOID3D};
use glam::DQuat;
use sim::data::quat_to_q;
use sim::model::JointKind;
use sim::Model;
use std::path::Path;

/// Model body name for each humanoid3d joint, in humanoid3d ID order.
pub const BODY_FOR_JOINT: [&str; 15] = [
    "pelvis",
    "torso",
    "head",
    "right_thigh",
    "right_shin",
    "right_foot",
    "right_upper_arm",
    "right_lower_arm",
    "right_hand",
    "left_thigh",
    "left_shin",
    "left_foot",
    "left_upper_arm",
    "left_lower_arm",
    "left_hand",
];

/// How one humanoid3d joint's rotation is written into `q`.
#[derive(Clone, Copy, Debug)]
enum Target {
    Free {
        qadr: usize,
    },
    Triple {
        qadr: [usize; 3],
        q0: [f64; 3],
        axes: TripleAxes,
        range: [[f64; 2]; 3],
    },
    Ball {
        qadr: usize,
    },
    Hinge {
        qadr: usize,
        q0: f64,
        axis: glam::DVec3,
    },
    Fixed,
}

/// The mapping of humanoid3d joints onto `model`; errors name the missing or unsuitable body.
fn targets(model: &Model) -> Result<[Target; 15], MotionError> {
    let mut out = [Target::Fixed; 15];
    for (i, (dm, &name)) in HUMANOID3D.iter().zip(&BODY_FOR_JOINT).enumerate() {
        let b = model.body_id(name).ok_or_else(|| {
            MotionError::model(
                model,
                format!("has no body {name:?} for DeepMimic joint {:?}", dm.name),
            )
        })?;
        let body = &model.bodies[b];
        let aligned = body.quat.abs_diff_eq(DQuat::IDENTITY, 1e-12)
            || body.quat.abs_diff_eq(-DQuat::IDENTITY, 1e-12);
        if !aligned {
            return Err(MotionError::model(
                model,
                format!("body {name:?} has a rotated frame; the conversion needs aligned frames"),
            ));
        }
        let joints = &model.joints[body.joint_adr..body.joint_adr + body.joint_num];
        let kinds: Vec<JointKind> = joints.iter().map(|j| j.kind).collect();
        let bad = |what: &str| {
            MotionError::model(
                model,
                format!(
                    "body {name:?} (DeepMimic {:?}, {what}) has joints {kinds:?}",
                    dm.name
                ),
            )
        };
        out[i] = match dm.kind {
            DmKind::Root => match kinds.as_slice() {
                [JointKind::Free] => Target::Free {
                    qadr: joints[0].qpos_adr,
                },
                _ => return Err(bad("the root, needs a free joint")),
            },
            DmKind::Spherical => match kinds.as_slice() {
                [JointKind::Ball] => Target::Ball {
                    qadr: joints[0].qpos_adr,
                },
                [JointKind::Hinge, JointKind::Hinge, JointKind::Hinge] => {
                    let axes = TripleAxes::new(joints[0].axis, joints[1].axis, joints[2].axis)
                        .ok_or_else(|| bad("spherical, needs orthonormal hinge axes"))?;
                    let qadr = [joints[0].qpos_adr, joints[1].qpos_adr, joints[2].qpos_adr];
                    let q0 = qadr.map(|a| model.qpos0[a]);
                    let range = [0, 1, 2].map(|k| {
                        let j = &joints[k];
                        if j.limited {
                            [j.range[0] - q0[k], j.range[1] - q0[k]]
                        } else {
                            [f64::NEG_INFINITY, f64::INFINITY]
                        }
                    });
                    Target::Triple {
                        qadr,
                        q0,
                        axes,
                        range,
                    }
                }
                _ => return Err(bad("spherical, needs a ball joint or 3 hinges")),
            },
            DmKind::Revolute => match kinds.as_slice() {
                [JointKind::Hinge] => {
                    let axis = joints[0].axis;
                    // DeepMimic's z axis becomes −y; the hinge must be about ±y.
                    if (axis.y.abs() - 1.0).abs() > 1e-9 {
                        return Err(bad("revolute about z, needs one hinge about ±y"));
                    }
                    Target::Hinge {
                        qadr: joints[0].qpos_adr,
                        q0: model.qpos0[joints[0].qpos_adr],
                        axis,
                    }
                }
                _ => return Err(bad("revolute, needs one hinge")),
            },
            DmKind::Fixed => match kinds.as_slice() {
                [] => Target::Fixed,
                _ => return Err(bad("fixed, needs no joints")),
            },
        };
    }
    Ok(out)
}

/// Converts a parsed DeepMimic motion onto `model` (module docs). `name` names the clip.
pub fn convert(motion: &DeepMimicMotion, model: &Model, name: &str) -> Result<Clip, MotionError> {
    let targets = targets(model)?;
    let anim = &motion.clip.animation;
    let nq = model.nq;
    let mut frames = vec![0.0; anim.frames.len() * nq];
    for (f, pose) in anim.frames.iter().enumerate() {
        let (done, rest) = frames.split_at_mut(f * nq);
        let q = &mut rest[..nq];
        q.copy_from_slice(&model.qpos0);
        let prev = if f > 0 {
            Some(&done[(f - 1) * nq..])
        } else {
            None
        };
        for (j, target) in targets.iter().enumerate() {
            // Local rotation in Z-up coordinates: C·q_dm·C⁻¹.
            let r = y_up_to_z_up_quat(pose.local_rotations[j]).normalize();
            match *target {
                Target::Free { qadr } => {
                    let p = y_up_to_z_up_vec(pose.root_translation);
                    q[qadr] = p.x;
                    q[qadr + 1] = p.y;
                    q[qadr + 2] = p.z;
                    let r = match prev {
                        // Keep the quaternion sign continuous (same rotation).
                        Some(pq) if quat_dot(pq, qadr + 3, r) < 0.0 => -r,
                        _ => r,
                    };
                    quat_to_q(r, q, qadr + 3);
                }
                Target::Ball { qadr } => quat_to_q(r, q, qadr),
                Target::Triple {
                    qadr,
                    q0,
                    axes,
                    range,
                } => {
                    let near = match prev {
                        Some(pq) => [0, 1, 2].map(|k| pq[qadr[k]] - q0[k]),
                        None => [0.0; 3],
                    };
                    let th = axes.to_angles_ranged(r, near, range);
                    for k in 0..3 {
                        q[qadr[k]] = th[k] + q0[k];
                    }
                }
                Target::Hinge { qadr, q0, axis } => {
                    let a = twist_angle(r, axis);
                    let a = match prev {
                        Some(pq) => {
                            let p = pq[qadr] - q0;
                            p + wrap_angle(a - p)
                        }
                        None => a,
                    };
                    q[qadr] = a + q0;
                }
                Target::Fixed => {}
            }
        }
        if let Some(i) = q.iter().position(|v| !v.is_finite()) {
            return Err(MotionError::clip(
                name,
                Some(f),
                format!("conversion gave a non-finite value at q[{i}]"),
            ));
        }
    }
    Ok(Clip {
        name: name.to_string(),
        fps: anim.fps,
        nq,
        nv: model.nv,
        frames,
        looping: motion.loop_mode == LoopMode::Wrap,
    })
}

fn quat_dot(q: &[f64], adr: usize, r: DQuat) -> f64 {
    q[adr] * r.w + q[adr + 1] * r.x + q[adr + 2] * r.y + q[adr + 3] * r.z
}

/// Reads a DeepMimic file (with [`crate::readers::deepmimic`]) and converts it onto `model`; the
/// clip is named after the file stem.
pub fn load(path: &Path, model: &Model) -> Result<Clip, MotionError> {
    let motion = deepmimic::load(path, &Default::default())?;
    let name = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| path.display().to_string());
    convert(&motion, model, &name)
}

/// [`load`], then the root height fitted to `model`'s floor
/// ([`crate::retarget::ground::fit_clip_to_ground`] with the `left_foot`/`right_foot` bodies):
/// humanoid3d's FK is kept exactly except for a smooth vertical offset, since our foot geoms
/// sit differently from DeepMimic's (e.g. the stealthy walk would put a foot 7 cm into the
/// floor). Motion libraries load DeepMimic clips this way. Returns the clip and the largest
/// offset (m).
pub fn load_on_ground(path: &Path, model: &Model) -> Result<(Clip, f64), MotionError> {
    let mut clip = load(path, model)?;
    let feet: Vec<usize> = ["left_foot", "right_foot"]
        .iter()
        .filter_map(|n| model.body_id(n))
        .collect();
    let offset = crate::retarget::ground::fit_clip_to_ground(model, &mut clip, &feet);
    Ok((clip, offset))
}

/// Number of (frame, hinge) values of `clip` outside the model's joint ranges (by more than
/// `tol` rad), and the largest excess (rad).
pub fn count_out_of_range(clip: &Clip, model: &Model, tol: f64) -> (usize, f64) {
    let mut n = 0;
    let mut worst: f64 = 0.0;
    for f in 0..clip.num_frames() {
        let q = clip.frame(f);
        for j in model
            .joints
            .iter()
            .filter(|j| j.limited && j.kind == JointKind::Hinge)
        {
            let v = q[j.qpos_adr];
            let excess = (j.range[0] - v).max(v - j.range[1]);
            if excess > tol {
                n += 1;
                worst = worst.max(excess);
            }
        }
    }
    (n, worst)
}
