//! The task reward r^G: DeepMimic-style pose tracking of the env's reference motion.
//!
//! Four components, each r_i = exp(−scale_i · err_i) ∈ (0, 1], returned separately; the task
//! reward is r^G = Σ_i w_i r_i. Errors, all between the simulated state s and the reference ŝ
//! at the same time (world frame; AMP_REFERENCE §7, DeepMimic's `CalcRewardImitate`):
//! - pose: Σ_b θ_b², θ_b (rad) = angle between the simulated and reference rotation of body b
//!   relative to its parent, over the non-root bodies;
//! - velocity: Σ_i (q̇_i − q̂̇_i)² over the joint dofs (root excluded, rad/s);
//! - end_effector: Σ_k ‖(x_k − x_root) − (x̂_k − x̂_root)‖² over the key bodies (m);
//! - root: ‖x_root − x̂_root‖² + 0.1 θ_root² + 0.01 ‖v_root − v̂_root‖² + 0.001 ‖ω_root − ω̂_root‖²
//!   (m, rad, m/s, rad/s; ω in the world frame).
//!
//! Defaults: weights 0.5 / 0.1 / 0.15 / 0.25 (MimicKit's pose, vel, key_pos and root_pose +
//! root_vel weights; they sum to 1), scales 0.25 / 0.01 / 10 / 5 (MimicKit pose, vel, key_pos;
//! DeepMimic root).

use glam::{DQuat, DVec3};
use sim::{Data, Model};

/// Component names, in the order of `reward_components` columns.
pub const COMPONENTS: [&str; 4] = ["pose", "velocity", "end_effector", "root"];

/// The tracking reward's parameters: `r^G = Σ_i w_i exp(−scale_i · err_i)` (module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RewardParams {
    /// w_i, in the order of [`COMPONENTS`].
    pub weights: [f64; 4],
    /// scale_i in exp(−scale_i · err_i).
    pub scales: [f64; 4],
}

impl Default for RewardParams {
    fn default() -> Self {
        RewardParams {
            weights: [0.5, 0.1, 0.15, 0.25],
            scales: [0.25, 0.01, 10.0, 5.0],
        }
    }
}

/// Tracking errors of one state against its reference (see the module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TrackingErrors {
    /// `err_i` in the order of [`COMPONENTS`] (rad², (rad/s)², m², and the root's mixed sum).
    pub errors: [f64; 4],
}

impl RewardParams {
    /// (r^G, [r_pose, r_velocity, r_end_effector, r_root]).
    pub fn reward(&self, e: &TrackingErrors) -> (f64, [f64; 4]) {
        let r: [f64; 4] = std::array::from_fn(|i| (-self.scales[i] * e.errors[i]).exp());
        let total = r.iter().zip(&self.weights).map(|(r, w)| r * w).sum();
        (total, r)
    }
}

/// Angle (rad, in [0, π]) between two unit quaternions.
#[inline]
pub fn quat_angle(a: DQuat, b: DQuat) -> f64 {
    2.0 * a.dot(b).abs().min(1.0).acos()
}

/// World angular velocity of the free root (q̇[3..6] is in the body frame).
#[inline]
pub fn root_angular_velocity_world(data: &Data) -> DVec3 {
    data.xquat[1] * DVec3::new(data.qd[3], data.qd[4], data.qd[5])
}

/// Errors of the simulated state `sim` against the reference `refd`; both have kinematics
/// computed. `key_bodies` are body ids; body 1 is the free root.
pub fn tracking_errors(
    model: &Model,
    sim: &Data,
    refd: &Data,
    key_bodies: &[usize],
) -> TrackingErrors {
    let mut pose = 0.0;
    for b in 2..model.nbody() {
        let p = model.bodies[b].parent;
        let local_sim = sim.xquat[p].inverse() * sim.xquat[b];
        let local_ref = refd.xquat[p].inverse() * refd.xquat[b];
        let th = quat_angle(local_sim, local_ref);
        pose += th * th;
    }
    let vel: f64 = sim.qd[6..]
        .iter()
        .zip(&refd.qd[6..])
        .map(|(a, b)| (a - b) * (a - b))
        .sum();
    let (root, root_ref) = (sim.xpos[1], refd.xpos[1]);
    let ee: f64 = key_bodies
        .iter()
        .map(|&k| ((sim.xpos[k] - root) - (refd.xpos[k] - root_ref)).length_squared())
        .sum();
    let th_root = quat_angle(sim.xquat[1], refd.xquat[1]);
    let dv = DVec3::new(
        sim.qd[0] - refd.qd[0],
        sim.qd[1] - refd.qd[1],
        sim.qd[2] - refd.qd[2],
    );
    let dw = root_angular_velocity_world(sim) - root_angular_velocity_world(refd);
    let root_err = (root - root_ref).length_squared()
        + 0.1 * th_root * th_root
        + 0.01 * dv.length_squared()
        + 0.001 * dw.length_squared();
    TrackingErrors {
        errors: [pose, vel, ee, root_err],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zero_error_gives_the_sum_of_weights() {
        let p = RewardParams::default();
        let (r, c) = p.reward(&TrackingErrors::default());
        assert!((r - 1.0).abs() < 1e-12);
        assert_eq!(c, [1.0; 4]);
    }

    #[test]
    fn components_are_exponentials_of_scaled_errors() {
        let p = RewardParams::default();
        let e = TrackingErrors {
            errors: [1.0, 10.0, 0.1, 0.2],
        };
        let (r, c) = p.reward(&e);
        for (i, ci) in c.iter().enumerate() {
            assert!((ci - (-p.scales[i] * e.errors[i]).exp()).abs() < 1e-15);
        }
        let expected: f64 = (0..4).map(|i| p.weights[i] * c[i]).sum();
        assert!((r - expected).abs() < 1e-15);
    }

    #[test]
    fn quat_angle_is_sign_invariant() {
        let a = DQuat::from_rotation_z(0.3);
        assert!((quat_angle(a, -a)).abs() < 1e-7);
        assert!((quat_angle(DQuat::IDENTITY, a) - 0.3).abs() < 1e-12);
    }
}
