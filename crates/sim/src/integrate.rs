//! Position update of semi-implicit Euler: `q ← q ⊕ h q̇⁺`, on SO(3) for quaternions.
//!
//!   hinge, slide: q ← q + h q̇
//!   ball:         quat ← quat · exp(h ω)          (ω in the child frame)
//!   free:         p ← p + h v (world),  quat ← quat · exp(h ω)  (ω in the body frame)
//! Quaternions are renormalised after every update.

use crate::data::{quat_from_q, quat_to_q, Data};
use crate::model::{JointKind, Model};
use glam::{DQuat, DVec3};

/// Advances `data.q` by `h` with the velocities in `data.qd`.
pub fn integrate_positions(model: &Model, data: &mut Data, h: f64) {
    for joint in &model.joints {
        let (qa, da) = (joint.qpos_adr, joint.dof_adr);
        match joint.kind {
            JointKind::Hinge | JointKind::Slide => data.q[qa] += h * data.qd[da],
            JointKind::Ball => rotate(
                &mut data.q,
                qa,
                DVec3::new(data.qd[da], data.qd[da + 1], data.qd[da + 2]) * h,
            ),
            JointKind::Free => {
                for k in 0..3 {
                    data.q[qa + k] += h * data.qd[da + k];
                }
                let w = DVec3::new(data.qd[da + 3], data.qd[da + 4], data.qd[da + 5]);
                rotate(&mut data.q, qa + 3, w * h);
            }
        }
    }
}

/// Moves `data.q` by `h` times the pseudo-velocity of penetration recovery
/// (`data.efc.pseudo_velocity`), leaving `q̇` untouched.
pub fn apply_position_correction(model: &Model, data: &mut Data, h: f64) {
    for joint in &model.joints {
        let (qa, da) = (joint.qpos_adr, joint.dof_adr);
        let w = &data.efc.pseudo_velocity;
        match joint.kind {
            JointKind::Hinge | JointKind::Slide => data.q[qa] += h * w[da],
            JointKind::Ball => {
                let r = DVec3::new(w[da], w[da + 1], w[da + 2]) * h;
                rotate(&mut data.q, qa, r);
            }
            JointKind::Free => {
                for k in 0..3 {
                    data.q[qa + k] += h * w[da + k];
                }
                let r = DVec3::new(w[da + 3], w[da + 4], w[da + 5]) * h;
                rotate(&mut data.q, qa + 3, r);
            }
        }
    }
}

/// `quat ← normalise(quat · exp(r))` for the rotation vector `r` in the local frame.
fn rotate(q: &mut [f64], adr: usize, r: DVec3) {
    let quat = quat_from_q(q, adr) * DQuat::from_scaled_axis(r);
    quat_to_q(quat.normalize(), q, adr);
}
