//! Recursive Newton–Euler inverse dynamics on the dof tree, in world Plücker coordinates.
//!
//! Forward pass (a_root = −g, the gravity trick):
//!   a_i = a_parent(i) + S_i q̈_i + Ṡ_i q̇_i
//!   f_i = I_i a_i + v_i ×* (I_i v_i)
//! Backward pass:
//!   τ_i = S_iᵀ f_i,   f_parent(i) += f_i

use crate::data::Data;
use crate::model::Model;
use crate::spatial::SpatialVec;

/// `tau = RNEA(q, q̇, qacc) = M(q) q̈ + C(q, q̇)` without armature (gravity included when
/// `with_gravity`). Needs kinematics and velocities. With `qacc = None` it is MuJoCo's
/// `qfrc_bias`.
pub fn inverse_dynamics(
    model: &Model,
    data: &mut Data,
    qacc: Option<&[f64]>,
    with_gravity: bool,
    tau: &mut [f64],
) {
    let gravity_acc = if with_gravity {
        SpatialVec::new(glam::DVec3::ZERO, -model.opt.gravity)
    } else {
        SpatialVec::ZERO
    };
    for i in 0..model.nv {
        let parent_acc = match model.dof_parent[i] {
            Some(p) => data.rnea_acc[p],
            None => gravity_acc,
        };
        let mut a = parent_acc + data.cdof_dot[i] * data.qd[i];
        if let Some(qdd) = qacc {
            a += data.cdof[i] * qdd[i];
        }
        data.rnea_acc[i] = a;
        // A body's inertia sits on its last dof; the others (massless links of multi-dof
        // joints) have none, so no force of their own.
        data.rnea_force[i] = if model.bodies[model.dof_body[i]].motion_dof == Some(i) {
            let inertia = &data.dof_inertia[i];
            let v = data.cvel[i];
            inertia.mul_motion(&a) + v.cross_force(&inertia.mul_motion(&v))
        } else {
            SpatialVec::ZERO
        };
    }
    project_toward_root(model, &data.cdof, &mut data.rnea_force, tau);
}

/// `out = M(q) q̇`, the generalized momentum, as `Σ_b J_bᵀ I_b v_b` over the bodies: each
/// body's spatial momentum `I_b v_b` (world frame, at the origin) summed from the leaves to
/// the root and projected on each dof's axis, `(M q̇)_i = S_iᵀ Σ_{b below i} I_b v_b`. No
/// armature (as [`inverse_dynamics`]). Needs kinematics and velocities; `data.rnea_force` is
/// its scratch.
pub fn generalized_momentum(model: &Model, data: &mut Data, out: &mut [f64]) {
    for i in 0..model.nv {
        data.rnea_force[i] = if model.bodies[model.dof_body[i]].motion_dof == Some(i) {
            data.dof_inertia[i].mul_motion(&data.cvel[i])
        } else {
            SpatialVec::ZERO
        };
    }
    project_toward_root(model, &data.cdof, &mut data.rnea_force, out);
}

/// The backward pass of both: leaves to root, `out_i = S_iᵀ f_i`, then `f_parent(i) += f_i`
/// (`forces` accumulates in place).
fn project_toward_root(
    model: &Model,
    cdof: &[SpatialVec],
    forces: &mut [SpatialVec],
    out: &mut [f64],
) {
    for i in (0..model.nv).rev() {
        let f = forces[i];
        out[i] = cdof[i].dot(&f);
        if let Some(p) = model.dof_parent[i] {
            forces[p] += f;
        }
    }
}

/// Fills `data.qfrc_bias` = C(q, q̇) including gravity (MuJoCo's `qfrc_bias`).
pub fn compute_bias(model: &Model, data: &mut Data) {
    let mut bias = std::mem::take(&mut data.qfrc_bias);
    inverse_dynamics(model, data, None, true, &mut bias);
    data.qfrc_bias = bias;
}
