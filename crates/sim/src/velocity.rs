//! Link velocities of the dof tree and the derivatives of the motion subspace.
//!
//!   v_i = v_parent(i) + S_i q̇_i,     c_i = Ṡ_i q̇_i,   Ṡ_i = v_base ×ₘ S_i,
//! where `v_base` is the velocity of the frame that carries the joint's axes: the link before
//! the joint for hinges and slides, the link before the whole joint for all three axes of a
//! ball, and the link after the translation for a free joint's rotations (its translation axes
//! are fixed in the world, Ṡ = 0).

use crate::data::Data;
use crate::model::{JointKind, Model};
use crate::spatial::SpatialVec;

/// Computes `cvel` and `cdof_dot` from `cdof` (needs [`crate::kinematics::forward_kinematics`]).
pub fn compute_velocities(model: &Model, data: &mut Data) {
    for joint in &model.joints {
        let da = joint.dof_adr;
        let mut v = match model.dof_parent[da] {
            Some(p) => data.cvel[p],
            None => SpatialVec::ZERO,
        };
        match joint.kind {
            JointKind::Free => {
                for k in 0..3 {
                    data.cdof_dot[da + k] = SpatialVec::ZERO;
                    v += data.cdof[da + k] * data.qd[da + k];
                    data.cvel[da + k] = v;
                }
                let base = v;
                for k in 3..6 {
                    data.cdof_dot[da + k] = base.cross_motion(&data.cdof[da + k]);
                    v += data.cdof[da + k] * data.qd[da + k];
                    data.cvel[da + k] = v;
                }
            }
            JointKind::Ball => {
                let base = v;
                for k in 0..3 {
                    data.cdof_dot[da + k] = base.cross_motion(&data.cdof[da + k]);
                    v += data.cdof[da + k] * data.qd[da + k];
                    data.cvel[da + k] = v;
                }
            }
            JointKind::Hinge | JointKind::Slide => {
                data.cdof_dot[da] = v.cross_motion(&data.cdof[da]);
                data.cvel[da] = v + data.cdof[da] * data.qd[da];
            }
        }
    }
}
