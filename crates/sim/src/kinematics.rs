//! Forward kinematics: body poses, COMs, world inertias, joint axes and the motion subspace.
//!
//! Per body, in MuJoCo's order: start from the parent frame moved by the body's fixed offset,
//!   R = R_parent · quat_body,  p = p_parent + R_parent · pos_body,
//! then apply its joints in the order listed:
//!   hinge: anchor a = p + R·pos_j, axis â = R·axis_j, R ← R · rot(axis_j, q − q0), p ← a − R·pos_j;
//!   slide: â = R·axis_j, p ← p + â (q − q0);
//!   ball:  a = p + R·pos_j, R ← R · quat(q), p ← a − R·pos_j;
//!   free:  p = q[0..3], R = quat(q[3..7]).
//! Motion subspace columns `S` (world Plücker): hinge `[â; a × â]`, slide `[0; â]`, ball and
//! free rotations `[R e_k; a × R e_k]` (axes of the frame after the joint), free translations
//! `[0; e_k]`.

use crate::data::{quat_from_q, Data};
use crate::model::{JointKind, Model};
use crate::spatial::{RigidInertia, SpatialVec};
use glam::{DMat3, DQuat, DVec3};

/// Computes `xpos, xquat, xmat, xipos, cinert, xanchor, xaxis, cdof, dof_inertia` from `q`:
/// [`body_poses`], then [`body_inertias`].
pub fn forward_kinematics(model: &Model, data: &mut Data) {
    body_poses(model, data);
    body_inertias(model, data);
}

/// The kinematic half of [`forward_kinematics`]: `xpos, xquat, xmat, xanchor, xaxis, cdof`
/// from `q` (what poses, features and link velocities read); `xipos, cinert, dof_inertia` are
/// left as they were.
pub fn body_poses(model: &Model, data: &mut Data) {
    data.xpos[0] = DVec3::ZERO;
    data.xquat[0] = DQuat::IDENTITY;
    data.xmat[0] = DMat3::IDENTITY;

    for b in 1..model.nbody() {
        let body = &model.bodies[b];
        let parent = body.parent;
        let mut rot = data.xquat[parent] * body.quat;
        let mut pos = data.xpos[parent] + data.xmat[parent] * body.pos;

        for j in body.joint_adr..body.joint_adr + body.joint_num {
            let joint = &model.joints[j];
            let qa = joint.qpos_adr;
            let da = joint.dof_adr;
            match joint.kind {
                JointKind::Free => {
                    pos = DVec3::new(data.q[qa], data.q[qa + 1], data.q[qa + 2]);
                    rot = quat_from_q(&data.q, qa + 3);
                    data.xanchor[j] = pos;
                    data.xaxis[j] = DVec3::Z;
                    let m = DMat3::from_quat(rot);
                    for k in 0..3 {
                        data.cdof[da + k] = SpatialVec::translation_along(DVec3::AXES[k]);
                        data.cdof[da + 3 + k] = SpatialVec::rotation_about(m.col(k), pos);
                    }
                }
                JointKind::Ball => {
                    let anchor = offset_point(pos, rot, joint.pos);
                    rot *= quat_from_q(&data.q, qa);
                    pos = offset_point(anchor, rot, -joint.pos);
                    data.xanchor[j] = anchor;
                    data.xaxis[j] = rot * DVec3::Z;
                    let m = DMat3::from_quat(rot);
                    for k in 0..3 {
                        data.cdof[da + k] = SpatialVec::rotation_about(m.col(k), anchor);
                    }
                }
                JointKind::Hinge => {
                    let anchor = offset_point(pos, rot, joint.pos);
                    let axis = rot * joint.axis;
                    let angle = data.q[qa] - model.qpos0[qa];
                    rot *= DQuat::from_axis_angle(joint.axis, angle);
                    pos = offset_point(anchor, rot, -joint.pos);
                    data.xanchor[j] = anchor;
                    data.xaxis[j] = axis;
                    data.cdof[da] = SpatialVec::rotation_about(axis, anchor);
                }
                JointKind::Slide => {
                    let anchor = pos + rot * joint.pos;
                    let axis = rot * joint.axis;
                    pos += axis * (data.q[qa] - model.qpos0[qa]);
                    data.xanchor[j] = anchor;
                    data.xaxis[j] = axis;
                    data.cdof[da] = SpatialVec::translation_along(axis);
                }
            }
        }

        let rot = rot.normalize();
        data.xquat[b] = rot;
        data.xmat[b] = DMat3::from_quat(rot);
        data.xpos[b] = pos;
    }
}

/// The inertial half of [`forward_kinematics`]: `xipos, cinert, dof_inertia` from the body
/// poses of [`body_poses`].
pub fn body_inertias(model: &Model, data: &mut Data) {
    data.xipos[0] = DVec3::ZERO;
    data.cinert[0] = RigidInertia::ZERO;
    for b in 1..model.nbody() {
        let body = &model.bodies[b];
        let (pos, mat) = (data.xpos[b], data.xmat[b]);
        let com = pos + mat * body.com;
        data.xipos[b] = com;
        // Rotational inertia about the COM in world axes: R I_body Rᵀ.
        let inertia_world = rotate_inertia(mat, body);
        data.cinert[b] = RigidInertia::new(body.mass, com, inertia_world);
    }

    // Only the dofs that carry a body's inertia are written; the others (massless links of
    // multi-dof joints) stay zero from `Data::new`.
    for b in 1..model.nbody() {
        if let Some(d) = model.bodies[b].motion_dof {
            data.dof_inertia[d] = RigidInertia::ZERO;
        }
    }
    for b in 1..model.nbody() {
        if let Some(d) = model.bodies[b].motion_dof {
            data.dof_inertia[d] += data.cinert[b];
        }
    }
}

/// `R I Rᵀ` for the body's inertia `I` (symmetric): with `I = diag(d)` in the body's axes (most
/// bodies: their axes are principal), the sum `Σ_k d_k r_k r_kᵀ` over the columns `r_k` of
/// `R`, on the six entries of the symmetric result.
#[inline]
fn rotate_inertia(r: DMat3, body: &crate::model::Body) -> DMat3 {
    let i = body.inertia;
    let off_diagonal = [
        i.x_axis.y, i.x_axis.z, i.y_axis.x, i.y_axis.z, i.z_axis.x, i.z_axis.y,
    ];
    if off_diagonal.iter().any(|v| *v != 0.0) {
        return r * i * r.transpose();
    }
    let d = DVec3::new(i.x_axis.x, i.y_axis.y, i.z_axis.z);
    let (c0, c1, c2) = (r.x_axis * d.x, r.y_axis * d.y, r.z_axis * d.z);
    let entry =
        |a: usize, b: usize| c0[a] * r.x_axis[b] + c1[a] * r.y_axis[b] + c2[a] * r.z_axis[b];
    let (xy, xz, yz) = (entry(0, 1), entry(0, 2), entry(1, 2));
    DMat3::from_cols(
        DVec3::new(entry(0, 0), xy, xz),
        DVec3::new(xy, entry(1, 1), yz),
        DVec3::new(xz, yz, entry(2, 2)),
    )
}

/// `p + R x`, skipping the rotation for a joint at the body origin (`x = 0`, most joints).
#[inline]
fn offset_point(p: DVec3, rot: DQuat, x: DVec3) -> DVec3 {
    if x == DVec3::ZERO {
        p
    } else {
        p + rot * x
    }
}
