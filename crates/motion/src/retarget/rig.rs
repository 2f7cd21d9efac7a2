//! What the retargeter needs to know about the target model: its rest pose, the joints of each
//! body, and joint-angle composition and limits.

// Index loops over parallel per-body / per-dof arrays read like the equations.
#![allow(clippy::needless_range_loop)]

use crate::quat::{twist_angle, wrap_angle, TripleAxes};
use glam::{DQuat, DVec3};
use sim::model::JointKind;
use sim::{Data, Model};

/// How the joints of one body are decomposed from a desired local rotation.
#[derive(Debug, Clone)]
pub enum BodyJoints {
    /// No joints (welded to its parent).
    None,
    /// The root free joint at `qadr`.
    Free {
        /// `qpos` address of its 7 coordinates.
        qadr: usize,
    },
    /// Three hinges about orthonormal axes (an intrinsic Euler triple in the listed order).
    Triple {
        /// The three hinges (model joint indices), in the body's joint order.
        joints: [usize; 3],
        /// Their axes, in the same order.
        axes: TripleAxes,
    },
    /// Any other list of hinges, solved one after the other by swing–twist.
    Hinges {
        /// The hinges (model joint indices), in the body's joint order.
        joints: Vec<usize>,
    },
}

/// The target model with its rest pose (every joint at `qpos0`, root at the origin, identity
/// orientation) evaluated once.
pub struct TargetRig<'m> {
    /// The target model.
    pub model: &'m Model,
    /// Per body, how its joints are decomposed.
    pub joints: Vec<BodyJoints>,
    /// World position of each body origin at rest (m).
    pub rest_pos: Vec<DVec3>,
    /// World orientation of each body at rest.
    pub rest_rot: Vec<DQuat>,
    /// First child body of each body (by index), if any.
    pub children: Vec<Vec<usize>>,
}

impl<'m> TargetRig<'m> {
    /// Groups the joints of every body of `model` and evaluates its rest pose.
    pub fn new(model: &'m Model) -> Self {
        let mut data = Data::new(model);
        let q = rest_q(model);
        data.q.copy_from_slice(&q);
        sim::kinematics::forward_kinematics(model, &mut data);
        let mut children = vec![Vec::new(); model.bodies.len()];
        for (b, body) in model.bodies.iter().enumerate().skip(1) {
            children[body.parent].push(b);
        }
        let joints = model
            .bodies
            .iter()
            .map(|body| {
                let js: Vec<usize> = (body.joint_adr..body.joint_adr + body.joint_num).collect();
                if js.is_empty() {
                    return BodyJoints::None;
                }
                let j0 = &model.joints[js[0]];
                if j0.kind == JointKind::Free {
                    return BodyJoints::Free { qadr: j0.qpos_adr };
                }
                let hinges = js.iter().all(|&j| model.joints[j].kind == JointKind::Hinge);
                if hinges && js.len() == 3 {
                    let ax = |k: usize| model.joints[js[k]].axis;
                    if let Some(axes) = TripleAxes::new(ax(0), ax(1), ax(2)) {
                        return BodyJoints::Triple {
                            joints: [js[0], js[1], js[2]],
                            axes,
                        };
                    }
                }
                BodyJoints::Hinges {
                    joints: js
                        .into_iter()
                        .filter(|&j| model.joints[j].kind == JointKind::Hinge)
                        .collect(),
                }
            })
            .collect();
        TargetRig {
            model,
            joints,
            rest_pos: data.xpos.clone(),
            rest_rot: data.xquat.clone(),
            children,
        }
    }

    /// Joint range of hinge `j` (rad), ±∞ when unlimited.
    pub fn range(&self, j: usize) -> [f64; 2] {
        let joint = &self.model.joints[j];
        if joint.limited {
            joint.range
        } else {
            [f64::NEG_INFINITY, f64::INFINITY]
        }
    }

    /// The rotation of body `b`'s joints in `q`: `Π_k Rot(axis_k, q_k − q0_k)` (hinges only;
    /// the free joint is handled by the caller).
    pub fn joint_rotation(&self, b: usize, q: &[f64]) -> DQuat {
        let body = &self.model.bodies[b];
        let mut r = DQuat::IDENTITY;
        for j in body.joint_adr..body.joint_adr + body.joint_num {
            let joint = &self.model.joints[j];
            if joint.kind == JointKind::Hinge {
                let a = q[joint.qpos_adr] - self.model.qpos0[joint.qpos_adr];
                r *= DQuat::from_axis_angle(joint.axis, a);
            }
        }
        r
    }

    /// Writes into `q` the angles of body `b`'s hinges that best give the local joint rotation
    /// `local` (body frame after its fixed offset), continuous with the angles already in `q`
    /// (the previous frame's) and clamped to the joint ranges. `damping` = `Some(μ)`: a
    /// three-hinge body's angles are the damped solve [`damped_triple`] from the previous
    /// angles, which near gimbal lock moves the ill-defined angle combination slowly instead
    /// of at the Euler decomposition's unbounded rate.
    pub fn set_joint_angles(&self, b: usize, local: DQuat, q: &mut [f64], damping: Option<f64>) {
        let m = self.model;
        match &self.joints[b] {
            BodyJoints::None | BodyJoints::Free { .. } => {}
            BodyJoints::Triple { joints, axes } => {
                let adr = joints.map(|j| m.joints[j].qpos_adr);
                let q0 = adr.map(|a| m.qpos0[a]);
                let near = [q[adr[0]] - q0[0], q[adr[1]] - q0[1], q[adr[2]] - q0[2]];
                let range = [0, 1, 2].map(|k| {
                    let r = self.range(joints[k]);
                    [r[0] - q0[k], r[1] - q0[k]]
                });
                // The Euler branch nearest the previous frame's angles, then clamped: continuous in
                // time (a branch chosen by range violation would jump where the limit binds).
                let th = axes.to_angles(local, near);
                let th = match damping {
                    Some(mu) => {
                        let axis = joints.map(|j| m.joints[j].axis);
                        damped_triple(axis, local, near, th, range, mu)
                    }
                    None => th,
                };
                for k in 0..3 {
                    q[adr[k]] = (q0[k] + th[k]).clamp(range[k][0] + q0[k], range[k][1] + q0[k]);
                }
            }
            BodyJoints::Hinges { joints } => {
                let mut rest = local;
                for &j in joints {
                    let joint = &m.joints[j];
                    let a = joint.qpos_adr;
                    let prev = q[a] - m.qpos0[a];
                    let th = twist_angle(rest, joint.axis);
                    let th = prev + wrap_angle(th - prev);
                    let r = self.range(j);
                    q[a] = (m.qpos0[a] + th).clamp(r[0], r[1]);
                    rest = DQuat::from_axis_angle(joint.axis, q[a] - m.qpos0[a]).inverse() * rest;
                }
            }
        }
    }
}

/// Gauss–Newton iterations of [`damped_triple`].
const DAMPED_ITERATIONS: usize = 6;

/// Rotation error (rad) by which the damped solve may trail the (clamped) exact decomposition
/// before [`damped_triple`] takes the exact one: a branch change the pose really needs.
pub const BRANCH_CHANGE_ERROR: f64 = 0.3;

/// The angles θ of three hinges (`R(θ) = Rot(a₁,θ₁)·Rot(a₂,θ₂)·Rot(a₃,θ₃)`, each within its
/// `range`) that minimise
///   |log(L·R(θ)⁻¹)|² + μ²|θ − θ_prev|²
/// for the local rotation `L`: projected Gauss–Newton from θ_prev with
///   J = [a₁, R₁a₂, R₁R₂a₃],  (JᵀJ + μ²I) Δ = Jᵀe + μ²(θ_prev − θ),  θ ← clamp(θ + Δ).
/// Away from gimbal lock and limits JᵀJ ≈ I and the result lags the exact decomposition by
/// μ²/(1 + μ²) of the frame's motion. Near gimbal lock, the combination of θ₁ and θ₃ that
/// the rotation barely determines stays near θ_prev; at a limit the angles stay on it
/// rather than snapping to wherever the clamped Euler branch lands. `exact` (the Euler branch
/// nearest θ_prev, clamped) is taken instead only when it is better by more than
/// [`BRANCH_CHANGE_ERROR`].
pub fn damped_triple(
    axes: [DVec3; 3],
    local: DQuat,
    prev: [f64; 3],
    exact: [f64; 3],
    range: [[f64; 2]; 3],
    mu: f64,
) -> [f64; 3] {
    let clamp = |th: [f64; 3]| [0, 1, 2].map(|k| th[k].clamp(range[k][0], range[k][1]));
    let rot = |th: [f64; 3]| {
        DQuat::from_axis_angle(axes[0], th[0])
            * DQuat::from_axis_angle(axes[1], th[1])
            * DQuat::from_axis_angle(axes[2], th[2])
    };
    let error = |th: [f64; 3]| crate::quat::log(local * rot(th).inverse());
    let mut th = clamp(prev);
    for _ in 0..DAMPED_ITERATIONS {
        let r1 = DQuat::from_axis_angle(axes[0], th[0]);
        let r12 = r1 * DQuat::from_axis_angle(axes[1], th[1]);
        let j = glam::DMat3::from_cols(axes[0], r1 * axes[1], r12 * axes[2]);
        let mut a = j.transpose() * j;
        for k in 0..3 {
            a.col_mut(k)[k] += mu * mu;
        }
        let rhs =
            j.transpose() * error(th) + mu * mu * (DVec3::from_array(prev) - DVec3::from_array(th));
        let step = a.inverse() * rhs;
        if !step.is_finite() {
            break;
        }
        th = clamp((DVec3::from_array(th) + step).to_array());
    }
    let exact = clamp(exact);
    if error(th).length() > error(exact).length() + BRANCH_CHANGE_ERROR {
        exact
    } else {
        th
    }
}

/// `qpos0` with the free joint (if any) at the origin with identity orientation.
pub fn rest_q(model: &Model) -> Vec<f64> {
    let mut q = model.qpos0.clone();
    for j in &model.joints {
        if j.kind == JointKind::Free {
            q[j.qpos_adr..j.qpos_adr + 3].fill(0.0);
            sim::data::quat_to_q(DQuat::IDENTITY, &mut q, j.qpos_adr + 3);
        }
    }
    q
}

/// The rotation taking unit `a` to unit `b` along the great circle (identity for parallel
/// vectors; a half turn about an axis normal to `a` for opposite ones).
pub fn arc(a: DVec3, b: DVec3) -> DQuat {
    let (a, b) = (a.normalize_or_zero(), b.normalize_or_zero());
    if a == DVec3::ZERO || b == DVec3::ZERO {
        return DQuat::IDENTITY;
    }
    DQuat::from_rotation_arc(a, b)
}

/// The orthonormal frame (as a rotation, columns x, y, z) with its `primary` axis along `p`
/// and its `secondary` axis in the plane of `p` and `s` (Gram–Schmidt):
///   e_p = p/|p|,  e_s = (s − (s·e_p) e_p)/|…|,  third = right-handed completion.
/// `primary`/`secondary` are 0, 1, 2 for x, y, z. `None` when `p` and `s` are parallel.
pub fn frame_from(p: DVec3, s: DVec3, primary: usize, secondary: usize) -> Option<DQuat> {
    let ep = p.try_normalize()?;
    let es = (s - s.dot(ep) * ep).try_normalize()?;
    let mut cols = [DVec3::ZERO; 3];
    cols[primary] = ep;
    cols[secondary] = es;
    let third = 3 - primary - secondary;
    // cols[k] = cols[k+1] × cols[k+2] (cyclic).
    cols[third] = cols[(third + 1) % 3].cross(cols[(third + 2) % 3]);
    Some(DQuat::from_mat3(&glam::DMat3::from_cols(cols[0], cols[1], cols[2])).normalize())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    const AXES: [DVec3; 3] = [DVec3::X, DVec3::Y, DVec3::Z];
    const FREE: [[f64; 2]; 3] = [[-10.0, 10.0]; 3];

    fn rot(th: [f64; 3]) -> DQuat {
        DQuat::from_axis_angle(AXES[0], th[0])
            * DQuat::from_axis_angle(AXES[1], th[1])
            * DQuat::from_axis_angle(AXES[2], th[2])
    }

    #[test]
    fn away_from_gimbal_lock_the_damped_solve_is_the_decomposition() {
        let prev = [0.3, -0.4, 0.8];
        let target = [0.32, -0.37, 0.79];
        let th = damped_triple(AXES, rot(target), prev, target, FREE, 0.1);
        // Lag μ²/(1 + μ²) ≈ 1 % of the 0.04 rad motion.
        for k in 0..3 {
            assert!((th[k] - target[k]).abs() < 1e-3, "{th:?}");
        }
    }

    #[test]
    fn near_gimbal_lock_the_ill_defined_combination_stays_put() {
        // θ₂ near π/2: θ₁ and θ₃ nearly act about one axis; the exact decomposition of a
        // tiny rotation change can move them by a radian each in opposite directions.
        let prev = [0.2, FRAC_PI_2 - 1e-3, -0.1];
        let exact = [1.2, FRAC_PI_2 - 1e-3, -1.1];
        let th = damped_triple(AXES, rot(exact), prev, exact, FREE, 0.1);
        let moved = (0..3).map(|k| (th[k] - prev[k]).abs()).fold(0.0, f64::max);
        assert!(moved < 0.05, "{th:?}");
        // The rotation is still reached to within the small angle the combination stands for.
        let err = crate::quat::log(rot(exact) * rot(th).inverse()).length();
        assert!(err < 2e-3, "{err}");
    }

    #[test]
    fn the_damped_solve_stays_inside_the_ranges() {
        let range = [[-0.5, 0.5], [-0.2, 0.2], [-1.0, 1.0]];
        let prev = [0.4, 0.1, 0.0];
        let target = [0.9, 0.3, 0.2];
        let th = damped_triple(AXES, rot(target), prev, target, range, 0.1);
        for k in 0..3 {
            assert!(th[k] >= range[k][0] && th[k] <= range[k][1], "{th:?}");
        }
    }
}
