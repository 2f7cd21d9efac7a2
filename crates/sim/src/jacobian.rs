//! Jacobians of body points: `ẋ = J_p q̇` (linear) and `ω = J_r q̇` (angular), world frame.
//!
//! Column i, for every dof i on the path from the body to its root:
//!   J_p[:, i] = v_i + ω_i × p,   J_r[:, i] = ω_i,   with S_i = [ω_i; v_i].

use crate::data::Data;
use crate::model::Model;
use glam::DVec3;

/// Fills `jac_lin` and `jac_ang` (each nv columns of `DVec3`) for the world point `point` moving
/// with body `body`. Columns of dofs that do not move the body are zero.
pub fn point_jacobian(
    model: &Model,
    data: &Data,
    body: usize,
    point: DVec3,
    jac_lin: &mut [DVec3],
    jac_ang: &mut [DVec3],
) {
    jac_lin.fill(DVec3::ZERO);
    jac_ang.fill(DVec3::ZERO);
    for_each_chain_dof(model, body, |i| {
        let s = data.cdof[i];
        jac_lin[i] = s.velocity_at(point);
        jac_ang[i] = s.ang;
    });
}

/// Calls `f(i)` for every dof `i` that moves `body`, from the body toward the root (the body's
/// motion dof and its ancestors, [`Model::chain`]).
#[inline]
pub fn for_each_chain_dof(model: &Model, body: usize, mut f: impl FnMut(usize)) {
    if let Some(d) = model.bodies[body].motion_dof {
        for i in model.chain(d) {
            f(i);
        }
    }
}
