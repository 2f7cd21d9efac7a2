//! The driver: lists the stages of smooth forward dynamics in order.

use crate::data::Data;
use crate::model::Model;
use crate::{aba, crba, kinematics, passive, rnea, velocity};

/// Position- and velocity-dependent quantities: kinematics, velocities, passive forces.
pub fn position_velocity(model: &Model, data: &mut Data) {
    kinematics::forward_kinematics(model, data);
    velocity::compute_velocities(model, data);
    passive::compute_passive(model, data);
}

/// Body poses and link velocities only (`xpos, xquat, xmat, xanchor, xaxis, cdof, cvel`):
/// what the features, rewards and observations of a state read, without the inertias and
/// `cdof_dot` that only the dynamics need (those are left as they were). For states that are
/// looked at, never stepped: reference frames.
pub fn poses_and_velocities(model: &Model, data: &mut Data) {
    kinematics::body_poses(model, data);
    velocity::compute_link_velocities(model, data);
}

/// Unconstrained forward dynamics with ABA: `qacc = M⁻¹ (qfrc_applied + qfrc_passive +
/// qfrc_actuator − C)`. Fills `qacc` (and the stages before it); `qfrc_actuator` is used as it is.
pub fn forward_dynamics_aba(model: &Model, data: &mut Data) {
    position_velocity(model, data);
    let mut tau = std::mem::take(&mut data.scratch_nv);
    for i in 0..model.nv {
        tau[i] = data.qfrc_applied[i] + data.qfrc_passive[i] + data.qfrc_actuator[i];
    }
    aba::forward_dynamics(model, data, &tau);
    data.scratch_nv = tau;
}

/// The same accelerations through CRBA, RNEA and the `Lᵀ D L` factorisation; also leaves
/// `qm` and `qfrc_bias` filled. Returns false if M is not positive definite.
pub fn forward_dynamics_crba(model: &Model, data: &mut Data) -> bool {
    position_velocity(model, data);
    crba::mass_matrix(model, data);
    rnea::compute_bias(model, data);
    if !crba::factor_mass_matrix(model, data) {
        return false;
    }
    let mut x = std::mem::take(&mut data.qacc);
    for i in 0..model.nv {
        x[i] =
            data.qfrc_applied[i] + data.qfrc_passive[i] + data.qfrc_actuator[i] - data.qfrc_bias[i];
    }
    crba::solve_mass_matrix(model, data, &mut x);
    data.qacc = x;
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `poses_and_velocities` computes its fields exactly as the full kinematics and velocities
    /// do, and the inertias added afterwards complete them bit for bit.
    #[test]
    fn poses_and_velocities_are_the_full_kinematics_bit_for_bit() {
        let model = crate::test_humanoid();
        let mut full = Data::new(&model);
        for (k, q) in full.q.iter_mut().enumerate() {
            *q = model.qpos0[k] + 0.4 * ((k * 7 % 11) as f64 / 11.0 - 0.5);
        }
        for (k, v) in full.qd.iter_mut().enumerate() {
            *v = ((k * 5 % 13) as f64 - 6.0) / 3.0;
        }
        let mut part = full.clone();
        kinematics::forward_kinematics(&model, &mut full);
        velocity::compute_velocities(&model, &mut full);
        poses_and_velocities(&model, &mut part);
        assert_eq!(part.xpos, full.xpos);
        assert_eq!(part.xquat, full.xquat);
        assert_eq!(part.xmat, full.xmat);
        assert_eq!(part.xanchor, full.xanchor);
        assert_eq!(part.xaxis, full.xaxis);
        assert_eq!(part.cdof, full.cdof);
        assert_eq!(part.cvel, full.cvel);
        kinematics::body_inertias(&model, &mut part);
        assert_eq!(part.xipos, full.xipos);
        assert_eq!(part.cinert, full.cinert);
        assert_eq!(part.dof_inertia, full.dof_inertia);
    }
}
