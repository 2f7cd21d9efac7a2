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
    compute_link_velocities(model, data);
    for joint in &model.joints {
        let da = joint.dof_adr;
        let before = |d: usize| model.dof_parent[d].map_or(SpatialVec::ZERO, |p| data.cvel[p]);
        match joint.kind {
            JointKind::Free => {
                // Translations: fixed world axes. Rotations: about axes carried by the link after
                // the translation.
                let base = data.cvel[da + 2];
                for k in 0..3 {
                    data.cdof_dot[da + k] = SpatialVec::ZERO;
                    data.cdof_dot[da + 3 + k] = base.cross_motion(&data.cdof[da + 3 + k]);
                }
            }
            JointKind::Ball => {
                let base = before(da);
                for k in 0..3 {
                    data.cdof_dot[da + k] = base.cross_motion(&data.cdof[da + k]);
                }
            }
            JointKind::Hinge | JointKind::Slide => {
                data.cdof_dot[da] = before(da).cross_motion(&data.cdof[da]);
            }
        }
    }
}

/// `cvel` alone (needs [`crate::kinematics::body_poses`]): [`compute_velocities`] without
/// `cdof_dot`, which only the dynamics read.
pub fn compute_link_velocities(model: &Model, data: &mut Data) {
    link_velocities(model, &data.cdof, &data.qd, &mut data.cvel);
}

/// `v_i = v_parent(i) + S_i q̇_i` for every dof at the dof velocities `qd` (`out`: nv link
/// velocities, spatial, world frame at the origin); `cvel` when `qd` is `data.qd`.
pub fn link_velocities(model: &Model, cdof: &[SpatialVec], qd: &[f64], out: &mut [SpatialVec]) {
    for d in 0..model.nv {
        let parent = model.dof_parent[d].map_or(SpatialVec::ZERO, |p| out[p]);
        out[d] = parent + cdof[d] * qd[d];
    }
}
