//! Quality measures of a retargeted clip, from our own forward kinematics on the target.

// Index loops over parallel per-body / per-dof arrays read like the equations.
#![allow(clippy::needless_range_loop)]

use super::ground::{foot_points, foot_points_at, CONTACT_HEIGHT};
use super::rig::TargetRig;
use glam::{DQuat, DVec3};
use serde::Serialize;
use sim::model::JointKind;
use sim::Data;

/// The report written as REPORT.json. Lengths in metres, speeds in m/s, angles in radians.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Report {
    /// Number of frames of the retargeted clip.
    pub frames: usize,
    /// Its frame rate (Hz), the source's.
    pub fps: f64,
    /// Its duration (s).
    pub duration_s: f64,
    /// Source → target length factor.
    pub scale: f64,
    /// Mean vertical offset added to the clip for ground alignment (m).
    pub ground_offset_m: f64,
    /// Mean over frames and keypoints of `|x_k − x̂_k|`, against the reference keypoints (the
    /// scaled, grounded source; with temporal consistency in the target's proportions).
    pub keypoint_mpjpe_m: f64,
    /// Largest single keypoint error over the clip.
    pub keypoint_max_m: f64,
    /// Per keypoint (target body name) mean error.
    pub keypoint_mean_by_body_m: Vec<(String, f64)>,
    /// Mean horizontal speed of the foot points in contact (height < 2 cm) at two successive
    /// frames.
    pub foot_skate_m_per_s: f64,
    /// The source's own skating on the same contacts: the same mean, over the same (foot
    /// point, frame pair)s, of the speed the point would have if the foot followed the
    /// source exactly (at its reference keypoint, in the orientation the rotation transfer
    /// gives it). Mocap whose feet slide or pivot in stance shows here: the retarget cannot
    /// skate less without leaving the source. `None` without a foot keypoint or contacts.
    pub source_foot_skate_m_per_s: Option<f64>,
    /// Fraction of (foot point, frame) pairs in contact.
    pub contact_fraction: f64,
    /// Deepest foot point below z = 0 over the clip (≥ 0).
    pub max_penetration_m: f64,
    /// Number of (frame, hinge) values outside the joint range (tolerance 1e-9 rad).
    pub joint_limit_violations: usize,
    /// Largest frame-to-frame change of any hinge angle (rad).
    pub max_hinge_step_rad: f64,
    /// Frame-to-frame hinge changes faster than [`FLIP_SPEED_RAD_S`] (jumps no human joint
    /// makes: branch switches and snaps).
    pub flips: usize,
    /// Largest hinge speed `|q(t+1) − q(t)|·fps` over the clip (rad/s), and where.
    pub max_joint_speed_rad_s: f64,
    /// The step with that speed (`None` for a one-frame clip).
    pub max_joint_speed_at: Option<FastStep>,
    /// The flips whose source segment turns no faster than [`FLIP_SPEED_RAD_S`] itself: the
    /// jumps the retarget made, not the mocap.
    pub flips_unexplained: usize,
    /// Every flip (the first [`MAX_LISTED_STEPS`]), with the source's own speed.
    pub fast_steps: Vec<FastStep>,
    /// Target body → source joint used (a derived point is named `<role>`, e.g.
    /// `<left_hand>`).
    pub correspondence: Vec<(String, String)>,
    /// Per driven target body, in body order: the source joint or derived point that drives
    /// it, the rule that chose it and why.
    pub drivers: Vec<Driver>,
}

/// Which source joint or derived point drives one target body, and why.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct Driver {
    /// Target body name.
    pub body: String,
    /// Source joint name, or `<role>` for a derived point (as in `correspondence`).
    pub source: String,
    /// `name` (alias or numbered segment), `chain` (numbered chain by depth), `root`,
    /// `structure` (found from the tree), `derived` (a point from neighbouring joints) or
    /// `mapping file`.
    pub rule: String,
    /// The reason in words, e.g. `name match: LeftHand (alias "hand")`; for the neck body also
    /// the joint that gives the head orientation, for a foot the toe that gives its direction.
    pub why: String,
}

/// Hinge speed above which a frame-to-frame change counts as a flip (rad/s). Human joints peak
/// around 20–25 rad/s (a baseball pitch's elbow extension and shoulder rotation, the fastest
/// measured); 30 rad/s leaves a margin.
pub const FLIP_SPEED_RAD_S: f64 = 30.0;

/// Most flips listed in [`Report::fast_steps`] (all are counted).
pub const MAX_LISTED_STEPS: usize = 100;

/// One hinge step between frames `frame` and `frame + 1`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct FastStep {
    /// The first frame of the step (0-based).
    pub frame: usize,
    /// The target hinge.
    pub joint: String,
    /// The hinge's speed over the step, `|Δq|·fps` (rad/s).
    pub speed_rad_s: f64,
    /// The source joint that drives the hinge's body, and how fast it turns relative to the
    /// source joint of the parent body (rad/s; `None` when the body is not driven).
    pub source_joint: Option<String>,
    /// That source joint's speed over the same step (rad/s).
    pub source_speed_rad_s: Option<f64>,
}

/// Inputs of [`measure`] besides the clip.
pub struct Measure<'a> {
    /// The `K` target bodies whose origins are compared with the reference keypoints.
    pub keypoint_bodies: &'a [usize],
    /// `T × K` reference keypoints (scaled, grounded source, or its proportioned version).
    pub reference: &'a [Vec<DVec3>],
    /// The foot bodies whose sole points are checked for skating, contact and penetration.
    pub feet: &'a [usize],
    /// `T × feet` world orientations of the feet as the source poses them (the rotation
    /// transfer's, before IK), for `source_foot_skate_m_per_s`; empty to leave it out.
    pub foot_orientation: &'a [Vec<DQuat>],
    /// Per body, the driving source joint's name and its speed per frame step (`T − 1`
    /// values, rad/s): see [`source_speeds`].
    pub source_speed: &'a [Option<(String, Vec<f64>)>],
}

/// Per target body with a source joint `j` (and parent body with source joint `p`, if any): the
/// angle of `S(t)⁻¹·S(t+1)` times `fps`, with `S = W_p⁻¹·W_j` the source joint's world rotation
/// relative to the parent's (world rotations `global[t][j]`).
pub fn source_speeds(
    rig: &TargetRig,
    source_of: &[Option<usize>],
    names: &[String],
    global: &[Vec<glam::DQuat>],
    fps: f64,
) -> Vec<Option<(String, Vec<f64>)>> {
    let m = rig.model;
    (0..m.bodies.len())
        .map(|b| {
            let j = source_of.get(b).copied().flatten()?;
            let p = (b > 0)
                .then(|| source_of.get(m.bodies[b].parent).copied().flatten())
                .flatten();
            let rel = |t: usize| match p {
                Some(p) if p != j => global[t][p].inverse() * global[t][j],
                _ => global[t][j],
            };
            let speeds = (1..global.len())
                .map(|t| {
                    let d = rel(t - 1).inverse() * rel(t);
                    crate::quat::log(d).length() * fps
                })
                .collect();
            Some((names[j].clone(), speeds))
        })
        .collect()
}

/// Measures `frames` (`T × nq`) on `rig`; fills everything but the descriptive fields
/// (`scale`, `ground_offset_m`, `correspondence`, `drivers`), which are left at defaults.
pub fn measure(rig: &TargetRig, frames: &[Vec<f64>], fps: f64, m: &Measure) -> Report {
    let model = rig.model;
    let mut data = Data::new(model);
    let k = m.keypoint_bodies.len();
    let mut err_sum = vec![0.0; k];
    let mut err_max: f64 = 0.0;
    let mut pen: f64 = 0.0;
    let mut skate_sum = 0.0;
    let mut skate_n = 0usize;
    let mut contact_n = 0usize;
    let mut points_n = 0usize;
    let mut prev_pts: Vec<Vec<DVec3>> = vec![Vec::new(); m.feet.len()];
    let mut pts = Vec::new();
    // Per foot: its keypoint index (where the source puts it), and its points placed on the
    // source's foot at the previous and this frame.
    let foot_keypoint: Vec<Option<usize>> = m
        .feet
        .iter()
        .map(|f| m.keypoint_bodies.iter().position(|b| b == f))
        .collect();
    let mut prev_src_pts: Vec<Vec<DVec3>> = vec![Vec::new(); m.feet.len()];
    let mut src_pts = Vec::new();
    let (mut src_skate_sum, mut src_skate_n) = (0.0, 0usize);
    for (t, q) in frames.iter().enumerate() {
        data.q.copy_from_slice(q);
        sim::kinematics::forward_kinematics(model, &mut data);
        for (i, &b) in m.keypoint_bodies.iter().enumerate() {
            let e = (data.xpos[b] - m.reference[t][i]).length();
            err_sum[i] += e;
            err_max = err_max.max(e);
        }
        for (f, &b) in m.feet.iter().enumerate() {
            foot_points(model, &data, b, &mut pts);
            let source_pose = foot_keypoint[f]
                .zip(m.foot_orientation.get(t).and_then(|o| o.get(f)))
                .map(|(i, &r)| (m.reference[t][i], r));
            src_pts.clear();
            if let Some((p, r)) = source_pose {
                foot_points_at(model, b, p, r, &mut src_pts);
            }
            for (n, p) in pts.iter().enumerate() {
                pen = pen.max(-p.z);
                points_n += 1;
                if p.z < CONTACT_HEIGHT {
                    contact_n += 1;
                    if let Some(pp) = prev_pts[f].get(n) {
                        if pp.z < CONTACT_HEIGHT {
                            skate_sum += (p.truncate() - pp.truncate()).length() * fps;
                            skate_n += 1;
                            if let (Some(s), Some(sp)) = (src_pts.get(n), prev_src_pts[f].get(n)) {
                                src_skate_sum += (s.truncate() - sp.truncate()).length() * fps;
                                src_skate_n += 1;
                            }
                        }
                    }
                }
            }
            prev_pts[f].clone_from(&pts);
            prev_src_pts[f].clone_from(&src_pts);
        }
    }
    let mut violations = 0;
    let mut max_step: f64 = 0.0;
    let mut flips = 0;
    let mut unexplained = 0;
    let mut fast_steps = Vec::new();
    let mut fastest: Option<FastStep> = None;
    for (j, joint) in model.joints.iter().enumerate() {
        if joint.kind != JointKind::Hinge {
            continue;
        }
        let a = joint.qpos_adr;
        let r = rig.range(j);
        let source = m.source_speed.get(joint.body).and_then(Option::as_ref);
        for (t, q) in frames.iter().enumerate() {
            if q[a] < r[0] - 1e-9 || q[a] > r[1] + 1e-9 {
                violations += 1;
            }
            if t == 0 {
                continue;
            }
            let d = (q[a] - frames[t - 1][a]).abs();
            max_step = max_step.max(d);
            let speed = d * fps;
            let step = || FastStep {
                frame: t - 1,
                joint: joint.name.clone(),
                speed_rad_s: speed,
                source_joint: source.map(|s| s.0.clone()),
                source_speed_rad_s: source.and_then(|s| s.1.get(t - 1).copied()),
            };
            if fastest.as_ref().is_none_or(|f| speed > f.speed_rad_s) {
                fastest = Some(step());
            }
            if speed > FLIP_SPEED_RAD_S {
                flips += 1;
                let s = step();
                if s.source_speed_rad_s.is_none_or(|v| v <= FLIP_SPEED_RAD_S) {
                    unexplained += 1;
                }
                if fast_steps.len() < MAX_LISTED_STEPS {
                    fast_steps.push(s);
                }
            }
        }
    }
    fast_steps.sort_by_key(|s| s.frame);
    let tn = frames.len().max(1) as f64;
    let by_body: Vec<(String, f64)> = m
        .keypoint_bodies
        .iter()
        .zip(&err_sum)
        .map(|(&b, s)| (model.bodies[b].name.clone(), s / tn))
        .collect();
    Report {
        frames: frames.len(),
        fps,
        duration_s: frames.len().saturating_sub(1) as f64 / fps,
        scale: 1.0,
        ground_offset_m: 0.0,
        keypoint_mpjpe_m: err_sum.iter().sum::<f64>() / (tn * k.max(1) as f64),
        keypoint_max_m: err_max,
        keypoint_mean_by_body_m: by_body,
        foot_skate_m_per_s: if skate_n > 0 {
            skate_sum / skate_n as f64
        } else {
            0.0
        },
        source_foot_skate_m_per_s: (src_skate_n > 0).then(|| src_skate_sum / src_skate_n as f64),
        contact_fraction: contact_n as f64 / points_n.max(1) as f64,
        max_penetration_m: pen.max(0.0),
        joint_limit_violations: violations,
        max_hinge_step_rad: max_step,
        flips,
        max_joint_speed_rad_s: fastest.as_ref().map_or(0.0, |f| f.speed_rad_s),
        max_joint_speed_at: fastest,
        flips_unexplained: unexplained,
        fast_steps,
        correspondence: Vec::new(),
        drivers: Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn model() -> sim::Model {
        let xml = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/amp_humanoid.xml");
        sim::mjcf::load_file(xml).unwrap()
    }

    /// Two frames at 120 Hz with one hinge 0.5 rad apart: 60 rad/s, a flip; explained only when
    /// the source turns faster than 30 rad/s itself.
    #[test]
    fn a_hinge_faster_than_30_rad_s_is_a_flip_and_the_source_speed_explains_it() {
        let m = model();
        let rig = TargetRig::new(&m);
        let q0 = super::super::rig::rest_q(&m);
        let j = m.joints.iter().position(|j| j.name == "left_knee").unwrap();
        let mut q1 = q0.clone();
        q1[m.joints[j].qpos_adr] -= 0.5;
        let frames = vec![q0, q1];
        let body = m.joints[j].body;
        let run = |source_speed: f64| {
            let mut speeds = vec![None; m.bodies.len()];
            speeds[body] = Some(("lknee".to_string(), vec![source_speed]));
            let reference = vec![vec![DVec3::ZERO]; 2];
            measure(
                &rig,
                &frames,
                120.0,
                &Measure {
                    keypoint_bodies: &[1],
                    reference: &reference,
                    feet: &[],
                    foot_orientation: &[],
                    source_speed: &speeds,
                },
            )
        };
        let r = run(2.0);
        assert_eq!((r.flips, r.flips_unexplained), (1, 1));
        assert!((r.max_joint_speed_rad_s - 60.0).abs() < 1e-9);
        let at = r.max_joint_speed_at.as_ref().unwrap();
        assert_eq!((at.frame, at.joint.as_str()), (0, "left_knee"));
        assert_eq!(r.fast_steps.len(), 1);
        assert_eq!(r.fast_steps[0].source_speed_rad_s, Some(2.0));
        let r = run(45.0);
        assert_eq!((r.flips, r.flips_unexplained), (1, 0));
    }

    /// A foot flat on the floor that slides 1 cm per frame at 100 Hz (1 m/s) while its source
    /// foot, posed the same, slides half as fast: the source's skating is measured on the same
    /// contacts.
    #[test]
    fn source_foot_skate_is_measured_on_the_targets_contacts() {
        let m = model();
        let rig = TargetRig::new(&m);
        let foot = m.bodies.iter().position(|b| b.name == "left_foot").unwrap();
        let mut data = Data::new(&m);
        let mut q = super::super::rig::rest_q(&m);
        data.q.copy_from_slice(&q);
        sim::kinematics::forward_kinematics(&m, &mut data);
        let mut pts = Vec::new();
        foot_points(&m, &data, foot, &mut pts);
        let lowest = pts.iter().fold(f64::INFINITY, |a, p| a.min(p.z));
        q[2] -= lowest; // the foot's sole on z = 0
        data.q.copy_from_slice(&q);
        sim::kinematics::forward_kinematics(&m, &mut data);
        let (origin, orientation) = (data.xpos[foot], data.xquat[foot]);
        let frames: Vec<Vec<f64>> = (0..5)
            .map(|t| {
                let mut f = q.clone();
                f[0] += 0.01 * t as f64;
                f
            })
            .collect();
        let reference: Vec<Vec<DVec3>> = (0..5)
            .map(|t| vec![origin + DVec3::X * 0.005 * t as f64])
            .collect();
        let orientations = vec![vec![orientation]; 5];
        let run = |keypoint: usize, foot_orientation: &[Vec<DQuat>]| {
            measure(
                &rig,
                &frames,
                100.0,
                &Measure {
                    keypoint_bodies: &[keypoint],
                    reference: &reference,
                    feet: &[foot],
                    foot_orientation,
                    source_speed: &vec![None; m.bodies.len()],
                },
            )
        };
        let r = run(foot, &orientations);
        assert!((r.foot_skate_m_per_s - 1.0).abs() < 1e-9);
        assert!((r.source_foot_skate_m_per_s.unwrap() - 0.5).abs() < 1e-9);
        // No foot keypoint or no source orientation: nothing to compare.
        assert_eq!(run(1, &orientations).source_foot_skate_m_per_s, None);
        assert_eq!(run(foot, &[]).source_foot_skate_m_per_s, None);
    }
}
