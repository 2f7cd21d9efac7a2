//! Retargeting a source clip (BVH, ASF/AMC, glTF) onto a `sim::Model`.
//!
//! # Pipeline (see docs/retargeting.md for the full description)
//! 1. **Correspondence** source joint → target body, from a mapping file ([`mapping`]) or from
//!    automatic name matching ([`names`]) completed from the skeleton's tree ([`anatomy`]:
//!    a hand where finger chains meet, a neck where the arms branch off; points that no joint
//!    holds are derived and appended to the source as joints); each target body has a *role*
//!    (the canonical joint at its origin), read from its name.
//! 2. **Source frames**: world joint transforms after [`SourceClip::y_up_to_z_up`], positions
//!    multiplied by the scale `s = target leg length / source leg length` (hip → knee → ankle,
//!    mean of both legs, rest poses).
//! 3. **Rotation transfer** per frame ([`transfer`]): root position from the hip midpoint, root
//!    orientation from the hip line and the spine, limbs from the source joint rotations after a
//!    rest-pose alignment, decomposed into each body's hinges in its axis order, continuous
//!    with the previous frame, clamped to the joint ranges.
//! 4. **IK refinement** ([`ik`]): a few Levenberg–Marquardt iterations on the keypoints
//!    (pelvis, head, elbows, hands, knees, feet; body origins against the scaled source
//!    joints, with temporal consistency in the target's proportions: [`proportion`]) plus the feet orientations, inside the joint limits. With
//!    [`RetargetOptions::temporal`] (the default) each frame starts from the previous frame's
//!    solution and is held near it ([`TEMPORAL_WEIGHT`]), and three-hinge decompositions are
//!    damped ([`rig::damped_triple`]), so hinges do not jump between equally good solutions.
//! 5. **Ground alignment and foot pinning** ([`ground`]): a smoothly varying vertical offset,
//!    then feet in contact held in place by [`PIN_PASSES`] leg-only IK passes, then a smooth
//!    per-frame lift ([`ground::lift_offsets`]) wherever a foot point would still be below z = 0.
//! 6. **Velocities** by the one scheme of the motion crate (central differences, SO(3) log for
//!    the root, angular velocity in the body frame; [`crate::velocity`]).
//! 7. **Report** ([`report`]), measured with our forward kinematics on the target.

// Index loops over parallel per-body / per-dof arrays read like the equations.
#![allow(clippy::needless_range_loop)]

pub mod anatomy;
pub mod cache;
pub mod ground;
pub mod ik;
pub mod mapping;
pub mod names;
pub mod proportion;
pub mod report;
pub mod rig;
pub mod root_motion;
pub mod source;
pub mod transfer;

use crate::clip::{Clip, JointLayout};
use crate::readers::ReadError;
use crate::skeleton::{JointTransform, SourceClip, SourcePose};
use glam::{DQuat, DVec3};
use mapping::{correspondence, MappingFile, RestPose};
use names::{Canonical, Side};
use report::Report;
use rig::TargetRig;
use sim::{Data, Model};

/// Everything that can go wrong retargeting; messages name the file, joint or body.
#[derive(Debug, thiserror::Error)]
pub enum RetargetError {
    /// The motion file could not be read or is unusable.
    #[error("{0}")]
    Input(String),
    /// A reader rejected the motion file.
    #[error(transparent)]
    Read(#[from] ReadError),
    /// A mapping file is malformed.
    #[error("{file}: bad mapping file: {message}")]
    Mapping {
        /// The mapping file.
        file: String,
        /// What is wrong with it.
        message: String,
    },
    /// Required joints have no correspondence.
    #[error("{0}")]
    Unmatched(String),
    /// The model lacks what retargeting needs.
    #[error("{0}")]
    Model(String),
}

/// Options of [`retarget`]; [`RetargetOptions::from_map`] reads them from a mapping file.
#[derive(Debug, Clone, PartialEq)]
pub struct RetargetOptions {
    /// Source → target length factor; `None` = target leg length / source leg length.
    pub scale: Option<f64>,
    /// Which source pose is the rest pose for the alignment.
    pub rest_pose: RestPose,
    /// Foot-skate reduction (pinning stance feet).
    pub pin_feet: bool,
    /// LM iterations per frame and pass.
    pub ik_iterations: usize,
    /// Temporal consistency (issue #18): each frame's IK starts from the previous frame's
    /// solution and is held near it by the temporal prior ([`TEMPORAL_WEIGHT`]), so that a
    /// hinge does not jump between solutions that reach the keypoints equally well; the
    /// foot-pinning passes pin stance feet rigidly (position and yaw, [`ground::Pin::rigid`]),
    /// and the keypoints take the target's proportions ([`proportion`]). `false`: the
    /// per-frame solves, translation-only pins and uniformly scaled keypoints of the clips
    /// retargeted before it (the study's datasets), bit for bit.
    pub temporal: bool,
    /// The source walks in place (a treadmill cycle): the body is moved so that its stance
    /// foot stays put ([`root_motion`]). Off by default: it changes the source's root path.
    pub in_place: bool,
}

impl Default for RetargetOptions {
    fn default() -> Self {
        RetargetOptions {
            scale: None,
            rest_pose: RestPose::Skeleton,
            pin_feet: true,
            ik_iterations: 10,
            temporal: true,
            in_place: false,
        }
    }
}

impl RetargetOptions {
    /// Defaults overridden by the `[options]` of a mapping file.
    pub fn from_map(map: &MappingFile) -> Self {
        RetargetOptions::default().with(&map.options)
    }

    /// These options, overridden by the ones given in `o`.
    pub fn with(&self, o: &mapping::MapOptions) -> Self {
        RetargetOptions {
            scale: o.scale.or(self.scale),
            rest_pose: o.rest_pose.unwrap_or(self.rest_pose),
            pin_feet: o.pin_feet.unwrap_or(self.pin_feet),
            ik_iterations: o.ik_iterations.unwrap_or(self.ik_iterations),
            temporal: o.temporal.unwrap_or(self.temporal),
            in_place: o.in_place.unwrap_or(self.in_place),
        }
    }
}

/// A retargeted clip with its velocities and report.
#[derive(Debug, Clone)]
pub struct Retargeted {
    /// The frames on the target model (not looping).
    pub clip: Clip,
    /// `T × nv` velocities (MuJoCo `qvel` layout).
    pub qd: Vec<f64>,
    /// How well the clip follows the source, measured on the target ([`report`]).
    pub report: Report,
}

/// Weight of the feet orientation targets in the IK (m per rad).
const FOOT_ORIENT_WEIGHT: f64 = 0.3;

/// Weight of a pinned foot's position target in the pinning passes (the other keypoints
/// weigh 1): with rigid pins (temporal consistency), and with the translation-only pins of the
/// per-frame retarget. The rigid pins' 10 holds every clip's stance feet under 4 cm/s of
/// skating (docs/retargeting.md#measured-release-build); 3 left 131_04 at 8 cm/s.
const RIGID_PIN_WEIGHT: f64 = 10.0;
/// See [`RIGID_PIN_WEIGHT`].
const TRANSLATION_PIN_WEIGHT: f64 = 3.0;

/// Passes of the foot-pinning IK: each pass pins the feet of the previous pass's result, so the
/// part of the correction one pass's IK could not reach is taken up by the next.
pub const PIN_PASSES: usize = 5;

/// Weight μ_t of the temporal prior (m per rad) at 120 frames/s, scaled by fps / 120 so that it
/// weighs a hinge's speed alike at any frame rate: a hinge that moves by Δ from one frame to
/// the next costs as much as a keypoint μ_t·Δ away from its target. Why 0.1:
/// docs/retargeting.md#temporal-consistency.
pub const TEMPORAL_WEIGHT: f64 = 0.1;

/// Damping μ of the three-hinge decompositions with temporal consistency (rad of rotation
/// error per rad of angle change; [`rig::damped_triple`]).
pub const DECOMPOSITION_DAMPING: f64 = 0.1;

/// Hinge speed bound of the temporal retarget (rad/s), just under the report's flip speed
/// ([`report::FLIP_SPEED_RAD_S`]): a hinge follows a faster demand of the keypoints over a
/// few frames instead of jumping (leaving a pose clamped at a joint limit, a gimbal
/// direction). Where the hinge's source segment itself turns faster than the flip speed, the
/// bound is [`SOURCE_SPEED_FACTOR`] times the source's speed instead.
pub const HINGE_SPEED_BOUND_RAD_S: f64 = 0.98 * report::FLIP_SPEED_RAD_S;

/// Multiple of the source segment's speed a hinge may reach where the source turns faster
/// than the flip speed (an Euler angle can turn faster than the rotation it is part of).
pub const SOURCE_SPEED_FACTOR: f64 = 1.5;

/// LM iterations of the first frame, relative to `ik_iterations`, with temporal consistency:
/// later frames start from it, so it is solved to convergence.
pub const FIRST_FRAME_ITERATIONS: usize = 10;

/// The keypoint roles, in report order.
pub fn keypoint_roles() -> Vec<Canonical> {
    let mut v = vec![Canonical::Hips, Canonical::Neck];
    for s in [Side::Left, Side::Right] {
        v.extend([
            Canonical::ForeArm(s),
            Canonical::Hand(s),
            Canonical::Leg(s),
            Canonical::Foot(s),
        ]);
    }
    v
}

/// Retargets `source` onto `model` (see the module docs). `name` names the clip.
pub fn retarget(
    source: &SourceClip,
    model: &Model,
    map: Option<&MappingFile>,
    options: &RetargetOptions,
    name: &str,
) -> Result<Retargeted, RetargetError> {
    source.validate().map_err(RetargetError::Input)?;
    if source.num_frames() == 0 {
        return Err(RetargetError::Input("source clip has no frames".into()));
    }
    let src = source.y_up_to_z_up();
    let corr = correspondence(model, &src.skeleton, map)?;
    let src = anatomy::append(src, &corr.derived);
    let rig = TargetRig::new(model);
    if !matches!(rig.joints.get(1), Some(rig::BodyJoints::Free { .. })) {
        return Err(RetargetError::Model(format!(
            "model {:?}: body 1 must have a free joint (the root)",
            model.name
        )));
    }
    let rest_pose: SourcePose = match options.rest_pose {
        RestPose::Skeleton => src.skeleton.rest_pose(),
        RestPose::FirstFrame => src.animation.frames[0].clone(),
    };
    let rest = src.skeleton.global_transforms(&rest_pose);
    let need = |r: Canonical| {
        corr.body(r).ok_or_else(|| {
            RetargetError::Model(format!(
                "model {:?} has no body for {}",
                model.name,
                r.label()
            ))
        })
    };
    // Scale from leg length (hip → knee → ankle), both legs.
    let leg = |pos: &dyn Fn(Canonical) -> Option<DVec3>| -> Option<f64> {
        let mut total = 0.0;
        for s in [Side::Left, Side::Right] {
            let (h, k, a) = (
                pos(Canonical::UpLeg(s))?,
                pos(Canonical::Leg(s))?,
                pos(Canonical::Foot(s))?,
            );
            total += (k - h).length() + (a - k).length();
        }
        Some(total / 2.0)
    };
    let tgt_leg = leg(&|r| corr.body(r).map(|b| rig.rest_pos[b]))
        .ok_or_else(|| RetargetError::Model("model has no legs to scale by".into()))?;
    let src_leg = leg(&|r| corr.source_of(r).map(|j| rest[j].position))
        .filter(|l| *l > 1e-9)
        .ok_or_else(|| RetargetError::Input("source legs have zero length".into()))?;
    let scale = options.scale.unwrap_or(tgt_leg / src_leg);
    if !(scale.is_finite() && scale > 0.0) {
        return Err(RetargetError::Input(format!(
            "scale {scale} is not positive"
        )));
    }
    let scaled = |ts: Vec<JointTransform>| -> Vec<JointTransform> {
        ts.into_iter()
            .map(|t| JointTransform {
                position: t.position * scale,
                rotation: t.rotation,
            })
            .collect()
    };
    let rest = scaled(rest);
    let transfer = transfer::Transfer::new(&rig, &corr, &rest, &src.skeleton).ok_or_else(|| {
        RetargetError::Unmatched("hips, legs and neck must be mapped to retarget".into())
    })?;

    let roles = keypoint_roles();
    // With temporal consistency the keypoints take the target's proportions.
    let proportions = options
        .temporal
        .then(|| proportion::Proportions::new(&rig, &corr))
        .flatten();
    let kp_bodies: Vec<usize> = roles.iter().map(|&r| need(r)).collect::<Result<_, _>>()?;
    let feet: Vec<usize> = [Canonical::Foot(Side::Left), Canonical::Foot(Side::Right)]
        .iter()
        .map(|&r| need(r))
        .collect::<Result<_, _>>()?;

    // The source's world transforms per frame, and each target body's source segment speed
    // (for the hinge speed bounds and the report).
    let fps = src.animation.fps;
    let mut globals: Vec<Vec<JointTransform>> = src
        .animation
        .frames
        .iter()
        .map(|pose| scaled(src.skeleton.global_transforms(pose)))
        .collect();
    if options.in_place {
        let foot = |s: Side| corr.source_of(Canonical::Foot(s));
        if let (Some(l), Some(r)) = (foot(Side::Left), foot(Side::Right)) {
            root_motion::walk_from_stance(&mut globals, [l, r]);
        }
    }
    let global_rotations: Vec<Vec<DQuat>> = globals
        .iter()
        .map(|g| g.iter().map(|t| t.rotation).collect())
        .collect();
    let names: Vec<String> = src.skeleton.joints.iter().map(|j| j.name.clone()).collect();
    let source_speed = report::source_speeds(&rig, &corr.source, &names, &global_rotations, fps);

    // 3. Rotation transfer, 4. IK.
    let nframes = src.num_frames();
    let mut q = rig::rest_q(model);
    let mut data = Data::new(model);
    let mut solver = ik::Ik::new(model.nv);
    let mut frames: Vec<Vec<f64>> = Vec::with_capacity(nframes);
    let mut reference: Vec<Vec<DVec3>> = Vec::with_capacity(nframes);
    let mut foot_rot: Vec<Vec<DQuat>> = Vec::with_capacity(nframes);
    let mut prev = q.clone();
    let mut reference_q = q.clone();
    let mut max_step = Vec::new();
    let temporal_weight = TEMPORAL_WEIGHT * fps / 120.0;
    for (t, g) in globals.iter().enumerate() {
        let g = g.as_slice();
        q.copy_from_slice(&prev);
        let damping = (options.temporal && t > 0).then_some(DECOMPOSITION_DAMPING);
        transfer.apply(&rig, g, &mut q, damping);
        reference_q.copy_from_slice(&q);
        let source_at = |r: Canonical| {
            if r == Canonical::Hips {
                transfer.hip_mid(g)
            } else {
                corr.source_of(r).map_or(DVec3::ZERO, |j| g[j].position)
            }
        };
        let kp: Vec<DVec3> = match &proportions {
            Some(p) => p.keypoints(&roles, source_at),
            None => roles.iter().map(|&r| source_at(r)).collect(),
        };
        data.q.copy_from_slice(&q);
        sim::kinematics::forward_kinematics(model, &mut data);
        let fr: Vec<DQuat> = feet.iter().map(|&b| data.xquat[b]).collect();
        let points = ik::PointTarget::list(&kp_bodies, &kp, 1.0);
        let orients = ik::OrientTarget::list(&feet, &fr, FOOT_ORIENT_WEIGHT);
        // Without IK iterations the transfer's angles are the result.
        let temporal = options.temporal && t > 0 && options.ik_iterations > 0;
        if temporal {
            // Start from the previous solution, the root where the transfer puts it.
            let root = root_coordinates(model);
            q.copy_from_slice(&prev);
            q[root.clone()].copy_from_slice(&reference_q[root]);
        }
        let priors = if temporal {
            hinge_max_steps(model, &source_speed, t, fps, &mut max_step);
            ik::Priors {
                reference: Some(&reference_q),
                previous: Some((&prev, temporal_weight)),
                max_step: Some(&max_step),
            }
        } else {
            ik::Priors::default()
        };
        let iterations = if options.temporal && t == 0 {
            options.ik_iterations * FIRST_FRAME_ITERATIONS
        } else {
            options.ik_iterations
        };
        solver.solve(
            &rig, &mut data, &mut q, &points, &orients, iterations, None, &priors,
        );
        prev.copy_from_slice(&q);
        frames.push(q.clone());
        reference.push(kp);
        foot_rot.push(fr);
    }

    // 5. Ground alignment.
    let mut pts = Vec::new();
    let lowest = ground::lowest_foot_points(
        model,
        &mut data,
        frames.iter().map(Vec::as_slice),
        &feet,
        &mut pts,
    );
    let dz = ground::ground_offsets(&lowest, src.animation.fps);
    raise(&mut frames, &mut reference, &dz);

    // Foot pinning: a second IK pass with the feet held where they touched down.
    if options.pin_feet {
        // Temporal consistency pins stance feet rigidly (position and yaw), the per-frame
        // retarget of the study's clips by translation only.
        let rigid_pins = options.temporal;
        let mut pins = Vec::new();
        // Only the legs move in this pass: every dof that does not move a foot is frozen.
        let frozen: Vec<bool> = (0..model.nv)
            .map(|d| {
                let on_leg = feet.iter().any(|&f| {
                    let mut hit = false;
                    sim::jacobian::for_each_chain_dof(model, f, |i| hit |= i == d);
                    hit
                });
                !on_leg || model.dof_body[d] == 1
            })
            .collect();
        for t in 0..frames.len() * PIN_PASSES {
            // Each pass starts with fresh pins at frame 0 and corrects what the last one missed.
            let t = t % frames.len();
            if t == 0 {
                let pin = if rigid_pins {
                    ground::Pin::rigid()
                } else {
                    ground::Pin::translation()
                };
                pins = vec![pin; feet.len()];
            }
            data.q.copy_from_slice(&frames[t]);
            sim::kinematics::forward_kinematics(model, &mut data);
            let mut moved = false;
            let mut foot_targets = Vec::with_capacity(feet.len());
            let mut foot_orients = Vec::with_capacity(feet.len());
            for (f, &b) in feet.iter().enumerate() {
                ground::foot_points(model, &data, b, &mut pts);
                let c = pins[f].step(data.xpos[b], &pts);
                moved |= c.moves();
                foot_targets.push(data.xpos[b] + c.shift.extend(0.0));
                // A rigid pin turns the foot as it stands now (the first pass followed the
                // source); a translation-only one keeps the source's orientation target.
                foot_orients.push(if rigid_pins {
                    DQuat::from_rotation_z(c.yaw) * data.xquat[b]
                } else {
                    foot_rot[t][f]
                });
            }
            // With temporal consistency, frame t must also stay within the speed bounds of
            // frame t − 1 as this pass left it (re-solved when not).
            let previous = (options.temporal && t > 0).then(|| frames[t - 1].clone());
            if let Some(p) = &previous {
                hinge_max_steps(model, &source_speed, t, fps, &mut max_step);
                moved |= !within_steps(model, p, &frames[t], &max_step);
            }
            if !moved {
                continue;
            }
            let mut points = ik::PointTarget::list(&kp_bodies, &reference[t], 1.0);
            for p in points.iter_mut() {
                if let Some(f) = feet.iter().position(|&b| b == p.body) {
                    p.target = foot_targets[f];
                    p.weight = if rigid_pins {
                        RIGID_PIN_WEIGHT
                    } else {
                        TRANSLATION_PIN_WEIGHT
                    };
                }
            }
            let orients = ik::OrientTarget::list(&feet, &foot_orients, FOOT_ORIENT_WEIGHT * 3.0);
            let mut q = frames[t].clone();
            // With temporal consistency the legs are also held near the previous frame as
            // this pass left it, within the speed bounds.
            let priors = ik::Priors {
                reference: None,
                previous: previous.as_deref().map(|p| (p, temporal_weight)),
                max_step: previous.is_some().then_some(max_step.as_slice()),
            };
            solver.solve(
                &rig,
                &mut data,
                &mut q,
                &points,
                &orients,
                options.ik_iterations,
                Some(&frozen),
                &priors,
            );
            frames[t] = q;
        }
    }

    // 5b. Penetration lift: a smooth upward offset wherever a frame would still put a foot
    // point below the floor (after pinning), applied to the root and the reference alike.
    let lowest = ground::lowest_foot_points(
        model,
        &mut data,
        frames.iter().map(Vec::as_slice),
        &feet,
        &mut pts,
    );
    let need = ground::penetration_depths(&lowest);
    let lift = ground::lift_offsets(&need, fps);
    raise(&mut frames, &mut reference, &lift);

    // 6. Velocities, 7. report.
    let clip = Clip {
        name: name.to_string(),
        fps,
        nq: model.nq,
        nv: model.nv,
        frames: frames.concat(),
        looping: false,
    };
    let qd = velocities(model, &clip)?;
    let mut report = report::measure(
        &rig,
        &frames,
        fps,
        &report::Measure {
            keypoint_bodies: &kp_bodies,
            reference: &reference,
            feet: &feet,
            foot_orientation: &foot_rot,
            source_speed: &source_speed,
        },
    );
    report.scale = scale;
    report.ground_offset_m =
        dz.iter().zip(&lift).map(|(d, l)| d + l).sum::<f64>() / dz.len().max(1) as f64;
    report.correspondence = (1..model.bodies.len())
        .filter_map(|b| {
            corr.source[b].map(|j| {
                (
                    model.bodies[b].name.clone(),
                    src.skeleton.joints[j].name.clone(),
                )
            })
        })
        .collect();
    report.drivers = (1..model.bodies.len())
        .filter_map(|b| {
            let (j, reason) = (corr.source[b]?, corr.reason[b].as_ref()?);
            Some(report::Driver {
                body: model.bodies[b].name.clone(),
                source: src.skeleton.joints[j].name.clone(),
                rule: reason.rule.clone(),
                why: reason.why.clone(),
            })
        })
        .collect();
    Ok(Retargeted { clip, qd, report })
}

/// Per model joint, the most its hinge may move from frame `t − 1` to `t` (rad):
/// [`HINGE_SPEED_BOUND_RAD_S`] / fps, or [`SOURCE_SPEED_FACTOR`] × the speed of the body's
/// source segment where that is faster than the flip speed (`source_speed` from
/// [`report::source_speeds`]). Written into `out`.
fn hinge_max_steps(
    model: &Model,
    source_speed: &[Option<(String, Vec<f64>)>],
    t: usize,
    fps: f64,
    out: &mut Vec<f64>,
) {
    out.clear();
    out.extend(model.joints.iter().map(|joint| {
        let source = source_speed
            .get(joint.body)
            .and_then(Option::as_ref)
            .and_then(|(_, v)| v.get(t.wrapping_sub(1)).copied())
            .unwrap_or(0.0);
        let speed = if source > report::FLIP_SPEED_RAD_S {
            SOURCE_SPEED_FACTOR * source
        } else {
            HINGE_SPEED_BOUND_RAD_S
        };
        speed / fps
    }));
}

/// Whether every hinge of `q` is within `max_step` (per joint, rad) of `prev`.
fn within_steps(model: &Model, prev: &[f64], q: &[f64], max_step: &[f64]) -> bool {
    model.joints.iter().zip(max_step).all(|(joint, &d)| {
        joint.kind != sim::model::JointKind::Hinge
            || (q[joint.qpos_adr] - prev[joint.qpos_adr]).abs() <= d + 1e-12
    })
}

/// The `q` coordinates of the root's free joint (position and quaternion).
fn root_coordinates(model: &Model) -> std::ops::Range<usize> {
    let a = model.joints[model.bodies[1].joint_adr].qpos_adr;
    a..a + 7
}

/// Moves every frame up by its offset (m): the root height of the joint frames and the
/// reference key points alike.
fn raise(frames: &mut [Vec<f64>], reference: &mut [Vec<DVec3>], offsets: &[f64]) {
    for ((q, kp), d) in frames.iter_mut().zip(reference.iter_mut()).zip(offsets) {
        q[2] += d;
        for p in kp.iter_mut() {
            p.z += d;
        }
    }
}

/// `T × nv` velocities of `clip` by the motion crate's one scheme
/// ([`crate::velocity::frame_velocities`]), after checking the clip against `model`.
pub fn velocities(model: &Model, clip: &Clip) -> Result<Vec<f64>, RetargetError> {
    clip.validate(model)
        .map_err(|e| RetargetError::Input(e.to_string()))?;
    Ok(crate::velocity::frame_velocities(
        &JointLayout::new(model),
        clip,
    ))
}
