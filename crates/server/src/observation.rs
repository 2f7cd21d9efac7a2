//! The policy observation: its layout, column names and the function that fills one row.
//!
//! Everything is expressed in the character's **heading frame**: the frame at the root that is
//! rotated about +z by the root's heading h = atan2(y, x) of R_root·x̂ (AMP_REFERENCE §1a), so
//! the observation does not change when the character turns about the vertical or moves on
//! the ground. Per env, in this order:
//!
//! | columns | size | meaning |
//! |---|---|---|
//! | `root_height` | 1 | root (pelvis) height above the ground plane z = 0 (m) |
//! | `root_rot_tan_*`, `root_rot_norm_*` | 6 | tangent R·x̂ and normal R·ẑ of the root rotation with the heading removed (tan-norm, AMP_REFERENCE §1a) |
//! | `root_vel_*` | 3 | root linear velocity in the heading frame (m/s) |
//! | `root_angvel_*` | 3 | root angular velocity in the heading frame (rad/s) |
//! | `q_<joint>` | nq − 7 | joint positions (hinges: rad), MuJoCo `qpos[7..]` |
//! | `qd_<joint>` | nv − 6 | joint velocities (rad/s), MuJoCo `qvel[6..]` |
//! | `key_<body>_*` | 3 K | key body positions relative to the root, in the heading frame (m) |
//!
//! then, for each of the `reference_frames_in_obs` target frames f = 1..F (the reference at the
//! times t + f·dt after the current state; none for pure AMP):
//!
//! | columns | size | meaning |
//! |---|---|---|
//! | `ref<f>_root_pos_*` | 3 | reference root position relative to the character's root, heading frame (m) |
//! | `ref<f>_root_rot_tan_*`, `ref<f>_root_rot_norm_*` | 6 | reference root rotation in the character's heading frame (tan-norm) |
//! | `ref<f>_q_<joint>` | nq − 7 | reference joint positions (rad) |
//! | `ref<f>_key_<body>_*` | 3 K | reference key body positions relative to the character's root, heading frame (m) |

use glam::{DQuat, DVec3};
use sim::model::JointKind;
use sim::{Data, Model};

/// Rotation about +z that removes the heading of `q` (the root's world rotation).
#[inline]
pub fn heading_inverse(q: DQuat) -> DQuat {
    let x = q * DVec3::X;
    DQuat::from_rotation_z(-x.y.atan2(x.x))
}

/// Tangent R·x̂ then normal R·ẑ of a rotation (6 values).
#[inline]
pub fn tan_norm(q: DQuat) -> [f64; 6] {
    let t = q * DVec3::X;
    let n = q * DVec3::Z;
    [t.x, t.y, t.z, n.x, n.y, n.z]
}

/// Names of the position coordinates `q[7..]` and velocity coordinates `qd[6..]` after the
/// free root: one per hinge or slide, `<joint>_<k>` for the parts of a ball joint.
pub fn joint_coordinate_names(model: &Model) -> (Vec<String>, Vec<String>) {
    let mut qn = Vec::new();
    let mut vn = Vec::new();
    for j in model.joints.iter().skip(1) {
        match j.kind {
            JointKind::Hinge | JointKind::Slide => {
                qn.push(j.name.clone());
                vn.push(j.name.clone());
            }
            JointKind::Ball => {
                for k in ["w", "x", "y", "z"] {
                    qn.push(format!("{}_{k}", j.name));
                }
                for k in ["x", "y", "z"] {
                    vn.push(format!("{}_{k}", j.name));
                }
            }
            JointKind::Free => {}
        }
    }
    (qn, vn)
}

/// The observation layout of a session.
#[derive(Clone, Debug)]
pub struct ObsLayout {
    /// The key bodies `K` (model body indices), in column order.
    pub key_bodies: Vec<usize>,
    /// Target frames `F` appended after the character's own part.
    pub reference_frames: usize,
    /// One name per column (module docs), the spec's observation names.
    pub names: Vec<String>,
}

const XYZ: [&str; 3] = ["x", "y", "z"];

impl ObsLayout {
    /// The layout for `model` with these key bodies and `reference_frames` target frames.
    pub fn new(model: &Model, key_bodies: &[usize], reference_frames: usize) -> Self {
        let (qn, vn) = joint_coordinate_names(model);
        let mut names = vec!["root_height".to_string()];
        names.extend(XYZ.map(|a| format!("root_rot_tan_{a}")));
        names.extend(XYZ.map(|a| format!("root_rot_norm_{a}")));
        names.extend(XYZ.map(|a| format!("root_vel_{a}")));
        names.extend(XYZ.map(|a| format!("root_angvel_{a}")));
        names.extend(qn.iter().map(|n| format!("q_{n}")));
        names.extend(vn.iter().map(|n| format!("qd_{n}")));
        for &k in key_bodies {
            names.extend(XYZ.map(|a| format!("key_{}_{a}", model.bodies[k].name)));
        }
        for f in 1..=reference_frames {
            names.extend(XYZ.map(|a| format!("ref{f}_root_pos_{a}")));
            names.extend(XYZ.map(|a| format!("ref{f}_root_rot_tan_{a}")));
            names.extend(XYZ.map(|a| format!("ref{f}_root_rot_norm_{a}")));
            names.extend(qn.iter().map(|n| format!("ref{f}_q_{n}")));
            for &k in key_bodies {
                names.extend(XYZ.map(|a| format!("ref{f}_key_{}_{a}", model.bodies[k].name)));
            }
        }
        ObsLayout {
            key_bodies: key_bodies.to_vec(),
            reference_frames,
            names,
        }
    }

    /// Columns per env (the observation size).
    pub fn dim(&self) -> usize {
        self.names.len()
    }

    /// Columns of the character's own part (before the reference frames).
    pub fn self_dim(&self, model: &Model) -> usize {
        1 + 6 + 6 + (model.nq - 7) + (model.nv - 6) + 3 * self.key_bodies.len()
    }

    /// Columns of one reference frame.
    pub fn frame_dim(&self, model: &Model) -> usize {
        3 + 6 + (model.nq - 7) + 3 * self.key_bodies.len()
    }

    /// Writes the character's part of the observation of `data` (kinematics computed) into
    /// `out[..self_dim]`.
    pub fn write_self(&self, model: &Model, data: &Data, out: &mut [f64]) {
        let root = data.xpos[1];
        let rot = data.xquat[1];
        let hinv = heading_inverse(rot);
        let mut i = 0;
        out[i] = root.z;
        i += 1;
        out[i..i + 6].copy_from_slice(&tan_norm(hinv * rot));
        i += 6;
        let v = hinv * DVec3::new(data.qd[0], data.qd[1], data.qd[2]);
        out[i..i + 3].copy_from_slice(&v.to_array());
        i += 3;
        let w = hinv * (rot * DVec3::new(data.qd[3], data.qd[4], data.qd[5]));
        out[i..i + 3].copy_from_slice(&w.to_array());
        i += 3;
        let nqj = model.nq - 7;
        out[i..i + nqj].copy_from_slice(&data.q[7..]);
        i += nqj;
        let nvj = model.nv - 6;
        out[i..i + nvj].copy_from_slice(&data.qd[6..]);
        i += nvj;
        for &k in &self.key_bodies {
            let p = hinv * (data.xpos[k] - root);
            out[i..i + 3].copy_from_slice(&p.to_array());
            i += 3;
        }
        debug_assert_eq!(i, self.self_dim(model));
    }

    /// Writes one reference frame `refd` (kinematics computed) relative to the character
    /// `data` into `out[..frame_dim]`.
    pub fn write_reference_frame(&self, model: &Model, data: &Data, refd: &Data, out: &mut [f64]) {
        let root = data.xpos[1];
        let hinv = heading_inverse(data.xquat[1]);
        let mut i = 0;
        out[i..i + 3].copy_from_slice(&(hinv * (refd.xpos[1] - root)).to_array());
        i += 3;
        out[i..i + 6].copy_from_slice(&tan_norm(hinv * refd.xquat[1]));
        i += 6;
        let nqj = model.nq - 7;
        out[i..i + nqj].copy_from_slice(&refd.q[7..]);
        i += nqj;
        for &k in &self.key_bodies {
            out[i..i + 3].copy_from_slice(&(hinv * (refd.xpos[k] - root)).to_array());
            i += 3;
        }
        debug_assert_eq!(i, self.frame_dim(model));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heading_inverse_removes_yaw_only() {
        let q = DQuat::from_rotation_z(1.2) * DQuat::from_rotation_y(0.3);
        let local = heading_inverse(q) * q;
        let x = local * DVec3::X;
        assert!(x.y.abs() < 1e-12 && x.x > 0.0);
        let tn = tan_norm(local);
        let tn_ref = tan_norm(DQuat::from_rotation_y(0.3));
        for k in 0..6 {
            assert!((tn[k] - tn_ref[k]).abs() < 1e-12);
        }
    }
}
