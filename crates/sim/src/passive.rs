//! Passive joint forces: springs toward `qpos_spring` and viscous damping (MuJoCo's
//! `qfrc_passive`).
//!
//!   hinge, slide:  τ = −k (q − q_spring) − b q̇
//!   ball:          τ = −k log(q_spring⁻¹ q) − b ω      (rotation vector in the child frame)
//!   free:          τ_lin = −k (p − p_spring),  τ_rot = −k log(q_spring⁻¹ q),  −b q̇ on all six

use crate::data::{quat_from_q, Data};
use crate::model::{JointKind, Model};
use glam::{DQuat, DVec3};

/// Fills `data.qfrc_passive`.
pub fn compute_passive(model: &Model, data: &mut Data) {
    for i in 0..model.nv {
        data.qfrc_passive[i] = -model.dof_damping[i] * data.qd[i];
    }
    for joint in &model.joints {
        let k = joint.stiffness;
        if k == 0.0 {
            continue;
        }
        let qa = joint.qpos_adr;
        let da = joint.dof_adr;
        match joint.kind {
            JointKind::Hinge | JointKind::Slide => {
                data.qfrc_passive[da] -= k * (data.q[qa] - model.qpos_spring[qa]);
            }
            JointKind::Ball => {
                let r = quat_difference(
                    quat_from_q(&data.q, qa),
                    quat_from_q(&model.qpos_spring, qa),
                );
                for c in 0..3 {
                    data.qfrc_passive[da + c] -= k * r[c];
                }
            }
            JointKind::Free => {
                for c in 0..3 {
                    data.qfrc_passive[da + c] -= k * (data.q[qa + c] - model.qpos_spring[qa + c]);
                }
                let r = quat_difference(
                    quat_from_q(&data.q, qa + 3),
                    quat_from_q(&model.qpos_spring, qa + 3),
                );
                for c in 0..3 {
                    data.qfrc_passive[da + 3 + c] -= k * r[c];
                }
            }
        }
    }
}

/// Rotation vector `r` (axis × angle, angle in [−π, π]) with `b · exp(r) = a`, i.e. `log(b⁻¹ a)`
/// in the frame of `b` (MuJoCo's `mju_subQuat`).
pub fn quat_difference(a: DQuat, b: DQuat) -> DVec3 {
    rotation_vector(b.conjugate() * a)
}

/// Rotation vector of a unit quaternion, angle wrapped to [−π, π].
pub fn rotation_vector(q: DQuat) -> DVec3 {
    let q = if q.w < 0.0 { -q } else { q };
    let v = DVec3::new(q.x, q.y, q.z);
    let s = v.length();
    if s < 1e-300 {
        return DVec3::ZERO;
    }
    // angle = 2 atan2(|v|, w) ∈ [0, π] since w ≥ 0.
    let angle = 2.0 * s.atan2(q.w);
    v * (angle / s)
}
