//! Discriminator features Φ(s), computed by ONE function for simulated states and reference
//! frames alike (both go through a `sim::Data` after forward kinematics and velocities).
//!
//! # Local features Φ_L (one state), in this order
//! With the root body's world position `p`, rotation `R` (quaternion `q_r`), heading
//! `ψ = atan2((R·x̂)_y, (R·x̂)_x)` and `H = Rz(−ψ)` (world → heading frame):
//! 1. `root_height` (1): `p_z` (m, world; the ground is z = 0).
//! 2. `root_rot_{tan,norm}_{x,y,z}` (6): tangent/normal `[R'·x̂, R'·ẑ]` of the heading-free root
//!    rotation `R' = H·R` (`root_rot_tan_y` is 0 by construction).
//! 3. `root_vel_{x,y,z}` (3): root origin linear velocity in the heading frame, `H·v` (m/s).
//! 4. `root_angvel_{x,y,z}` (3): root angular velocity in the heading frame, `H·ω` (rad/s).
//! 5. `<body>_rot_{tan,norm}_{x,y,z}` (6 per body): for every non-root body that has joints, in
//!    model (depth-first) order, the tangent/normal of its rotation relative to its parent,
//!    `R_parent⁻¹·R_body` (for a hinge triple the composed rotation of the three hinges, for a
//!    single hinge its rotation); bodies without joints (hands) are left out.
//! 6. `<joint>_vel` (1 per hinge/slide; `<joint>_vel_{x,y,z}` for ball joints): `q̇` of every
//!    joint except the root's free joint (rad/s or m/s).
//! 7. `<key>_pos_{x,y,z}` (3 per key body): `H·(x_key − p)` (m), key bodies in the order of
//!    [`FeatureConfig::key_bodies`] (head, right_hand, left_hand, right_foot, left_foot).
//!
//! Every column is invariant to turning the whole state about the vertical axis and to moving it
//! horizontally. For the default humanoid: 1 + 6 + 3 + 3 + 12·6 + 28 + 5·3 = 128 columns.
//!
//! # Global features Φ_H (a window of `k` frames, oldest first, `dt` apart)
//! Each frame is reduced to a [`FrameSummary`]. With the first (oldest) frame's root position
//! `p₀` and heading `ψ₀`, `H₀ = Rz(−ψ₀)`:
//! 1. `root_pos_{i}_{x,y,z}` for frames i = 1..k−1 (3 each): `H₀·(p_i − p₀)` (m).
//! 2. `root_heading_{i}_{cos,sin}` for i = 1..k−1 (2 each): `cos/sin(ψ_i − ψ₀)`.
//! 3. `<key>_traj_{i}_{x,y,z}` for i = 0..k−1 and every key body (3 each):
//!    `H₀·(x_key,i − p₀)` (m).
//! 4. `mean_root_vel_{x,y,z}` (3): `H₀·(p_{k−1} − p₀) / ((k−1)·dt)` (m/s).
//! 5. `mean_root_speed` (1): `(1/k) Σ_i ‖v_i‖` of the root's world linear velocity (m/s).
//! 6. `<key>_mean_speed` (1 per key body): path length `Σ_i ‖x_i − x_{i−1}‖ / ((k−1)·dt)` (m/s).
//!
//! Φ_H is invariant to moving or turning the whole window about the vertical axis. For k = 10
//! and 5 key bodies: 27 + 18 + 150 + 3 + 1 + 5 = 204 columns.

use crate::clip::MotionError;
use crate::quat::{heading, tan_norm, to_heading_frame, wrap_angle, yaw_quat};
use glam::{DQuat, DVec3};
use sim::model::JointKind;
use sim::{Data, Model};

/// Most key bodies a [`FrameSummary`] holds.
pub const MAX_KEY_BODIES: usize = 8;

/// The default key bodies, matched by name ([`FeatureConfig::for_model`]).
pub const DEFAULT_KEY_BODIES: [&str; 5] =
    ["head", "right_hand", "left_hand", "right_foot", "left_foot"];

/// Other spellings accepted for the default key bodies (first match wins).
const KEY_BODY_ALIASES: [&[&str]; 5] = [
    &["head", "Head", "neck"],
    &[
        "right_hand",
        "hand_right",
        "rhand",
        "RightHand",
        "right_wrist",
    ],
    &["left_hand", "hand_left", "lhand", "LeftHand", "left_wrist"],
    &[
        "right_foot",
        "foot_right",
        "rfoot",
        "RightFoot",
        "right_ankle",
    ],
    &["left_foot", "foot_left", "lfoot", "LeftFoot", "left_ankle"],
];

/// Which bodies the features use.
#[derive(Clone, Debug, PartialEq)]
pub struct FeatureConfig {
    /// Key bodies (indices into `model.bodies`), at most [`MAX_KEY_BODIES`].
    pub key_bodies: Vec<usize>,
    /// The root body (the body of the free joint; the pelvis).
    pub root_body: usize,
    /// Frames per global-feature window (k ≥ 2; default 10).
    pub window: usize,
    /// Names of the key bodies as the model spells them (for the feature names).
    pub key_body_names: Vec<String>,
}

impl FeatureConfig {
    /// The default configuration for `model`: the body of the free joint as root and the key
    /// bodies head, right_hand, left_hand, right_foot, left_foot (matched by name, with a few
    /// common aliases). Errors name what is missing.
    pub fn for_model(model: &Model, window: usize) -> Result<Self, MotionError> {
        let names: Vec<&str> = KEY_BODY_ALIASES
            .iter()
            .zip(DEFAULT_KEY_BODIES)
            .map(|(aliases, default)| {
                aliases
                    .iter()
                    .copied()
                    .find(|n| model.body_id(n).is_some())
                    .unwrap_or(default)
            })
            .collect();
        Self::with_key_bodies(model, &names, window)
    }

    /// A configuration with key bodies given by name.
    pub fn with_key_bodies(
        model: &Model,
        key_body_names: &[&str],
        window: usize,
    ) -> Result<Self, MotionError> {
        let root_body = model
            .joints
            .iter()
            .find(|j| j.kind == JointKind::Free)
            .map(|j| j.body)
            .ok_or_else(|| MotionError::model(model, "has no free joint, so no root body"))?;
        if key_body_names.len() > MAX_KEY_BODIES {
            return Err(MotionError::Config(format!(
                "{} key bodies given, at most {MAX_KEY_BODIES} are supported",
                key_body_names.len()
            )));
        }
        if window < 2 {
            return Err(MotionError::Config(format!(
                "global feature window {window} is too short: it needs at least 2 frames"
            )));
        }
        let mut key_bodies = Vec::with_capacity(key_body_names.len());
        for name in key_body_names {
            let id = model.body_id(name).filter(|&b| b > 0).ok_or_else(|| {
                let have: Vec<&str> = model.bodies[1..].iter().map(|b| b.name.as_str()).collect();
                MotionError::model(
                    model,
                    format!("has no key body {name:?} (bodies: {})", have.join(", ")),
                )
            })?;
            key_bodies.push(id);
        }
        Ok(Self {
            key_bodies,
            root_body,
            window,
            key_body_names: key_body_names.iter().map(|s| s.to_string()).collect(),
        })
    }

    /// Number of local features.
    pub fn local_dim(&self, model: &Model) -> usize {
        let rot_bodies = joint_bodies(model, self.root_body).count();
        let vel = model
            .joints
            .iter()
            .filter(|j| !is_root_joint(model, self.root_body, j))
            .map(|j| j.kind.nv())
            .sum::<usize>();
        1 + 6 + 3 + 3 + 6 * rot_bodies + vel + 3 * self.key_bodies.len()
    }

    /// Number of global features.
    pub fn global_dim(&self) -> usize {
        let (k, nk) = (self.window, self.key_bodies.len());
        3 * (k - 1) + 2 * (k - 1) + 3 * k * nk + 3 + 1 + nk
    }
}

/// Bodies whose rotation relative to the parent is a feature: non-root bodies with joints.
fn joint_bodies(model: &Model, root: usize) -> impl Iterator<Item = usize> + '_ {
    (1..model.nbody()).filter(move |&b| b != root && model.bodies[b].joint_num > 0)
}

fn is_root_joint(model: &Model, root: usize, j: &sim::model::Joint) -> bool {
    let _ = model;
    j.kind == JointKind::Free && j.body == root
}

/// Names of the local features, in order (module docs).
pub fn local_feature_names(model: &Model, cfg: &FeatureConfig) -> Vec<String> {
    let mut n = vec!["root_height".to_string()];
    let xyz = ["x", "y", "z"];
    let tn = |prefix: &str, n: &mut Vec<String>| {
        for part in ["tan", "norm"] {
            for a in xyz {
                n.push(format!("{prefix}_rot_{part}_{a}"));
            }
        }
    };
    tn("root", &mut n);
    for a in xyz {
        n.push(format!("root_vel_{a}"));
    }
    for a in xyz {
        n.push(format!("root_angvel_{a}"));
    }
    for b in joint_bodies(model, cfg.root_body) {
        tn(&model.bodies[b].name, &mut n);
    }
    for j in &model.joints {
        if is_root_joint(model, cfg.root_body, j) {
            continue;
        }
        match j.kind {
            JointKind::Hinge | JointKind::Slide => n.push(format!("{}_vel", j.name)),
            JointKind::Ball | JointKind::Free => {
                let comps: &[&str] = if j.kind == JointKind::Ball {
                    &["x", "y", "z"]
                } else {
                    &["vx", "vy", "vz", "wx", "wy", "wz"]
                };
                for a in comps {
                    n.push(format!("{}_vel_{a}", j.name));
                }
            }
        }
    }
    for &k in &cfg.key_bodies {
        for a in xyz {
            n.push(format!("{}_pos_{a}", model.bodies[k].name));
        }
    }
    n
}

/// World linear velocity of body `b`'s origin and its world angular velocity (needs
/// `compute_velocities`).
#[inline]
fn body_velocity(model: &Model, data: &Data, b: usize) -> (DVec3, DVec3) {
    match model.bodies[b].motion_dof {
        Some(d) => {
            let v = data.cvel[d];
            (v.velocity_at(data.xpos[b]), v.ang)
        }
        None => (DVec3::ZERO, DVec3::ZERO),
    }
}

#[inline]
fn put3(out: &mut [f64], k: &mut usize, v: DVec3) {
    out[*k] = v.x;
    out[*k + 1] = v.y;
    out[*k + 2] = v.z;
    *k += 3;
}

#[inline]
fn put6(out: &mut [f64], k: &mut usize, v: [f64; 6]) {
    out[*k..*k + 6].copy_from_slice(&v);
    *k += 6;
}

/// Φ_L of one state (module docs). `data` holds `q`, `qd`, and
/// `sim::kinematics::forward_kinematics` and `sim::velocity::compute_velocities` have been run
/// on it. `out.len()` must equal `local_feature_names(model, cfg).len()`. Allocates nothing.
pub fn local_features(model: &Model, data: &Data, cfg: &FeatureConfig, out: &mut [f64]) {
    let r = cfg.root_body;
    let p = data.xpos[r];
    let q_root = data.xquat[r];
    let psi = heading(q_root);
    let mut k = 0;
    out[k] = p.z;
    k += 1;
    // R' = Rz(−ψ)·R
    put6(out, &mut k, tan_norm(yaw_quat(-psi) * q_root));
    let (v, w) = body_velocity(model, data, r);
    put3(out, &mut k, to_heading_frame(psi, v));
    put3(out, &mut k, to_heading_frame(psi, w));
    for b in joint_bodies(model, r) {
        // R_parent⁻¹ · R_body
        let local: DQuat = data.xquat[model.bodies[b].parent].conjugate() * data.xquat[b];
        put6(out, &mut k, tan_norm(local));
    }
    for j in &model.joints {
        if is_root_joint(model, r, j) {
            continue;
        }
        let n = j.kind.nv();
        out[k..k + n].copy_from_slice(&data.qd[j.dof_adr..j.dof_adr + n]);
        k += n;
    }
    for &b in &cfg.key_bodies {
        put3(out, &mut k, to_heading_frame(psi, data.xpos[b] - p));
    }
    debug_assert_eq!(k, out.len(), "local feature buffer has the wrong length");
}

/// What the global features need of one frame (world frame).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FrameSummary {
    /// Root origin position (m).
    pub root_pos: DVec3,
    /// Root heading ψ (rad).
    pub heading: f64,
    /// Key body origin positions (m), the first `cfg.key_bodies.len()` entries used.
    pub key_pos: [DVec3; MAX_KEY_BODIES],
    /// Root origin linear velocity (m/s).
    pub root_vel: DVec3,
}

/// The [`FrameSummary`] of a state (same preconditions as [`local_features`]).
pub fn frame_summary(model: &Model, data: &Data, cfg: &FeatureConfig) -> FrameSummary {
    let r = cfg.root_body;
    let mut key_pos = [DVec3::ZERO; MAX_KEY_BODIES];
    for (slot, &b) in key_pos.iter_mut().zip(&cfg.key_bodies) {
        *slot = data.xpos[b];
    }
    FrameSummary {
        root_pos: data.xpos[r],
        heading: heading(data.xquat[r]),
        key_pos,
        root_vel: body_velocity(model, data, r).0,
    }
}

/// Names of the global features, in order (module docs).
pub fn global_feature_names(cfg: &FeatureConfig) -> Vec<String> {
    let k = cfg.window;
    let xyz = ["x", "y", "z"];
    let mut n = Vec::with_capacity(cfg.global_dim());
    for i in 1..k {
        for a in xyz {
            n.push(format!("root_pos_{i}_{a}"));
        }
    }
    for i in 1..k {
        n.push(format!("root_heading_{i}_cos"));
        n.push(format!("root_heading_{i}_sin"));
    }
    for i in 0..k {
        for name in &cfg.key_body_names {
            for a in xyz {
                n.push(format!("{name}_traj_{i}_{a}"));
            }
        }
    }
    for a in xyz {
        n.push(format!("mean_root_vel_{a}"));
    }
    n.push("mean_root_speed".into());
    for name in &cfg.key_body_names {
        n.push(format!("{name}_mean_speed"));
    }
    n
}

/// Φ_H of a window of `cfg.window` frames, oldest first, spaced `dt` (s) apart (module docs).
/// `out.len()` must equal `global_feature_names(cfg).len()`. Allocates nothing.
pub fn global_features(cfg: &FeatureConfig, window: &[FrameSummary], dt: f64, out: &mut [f64]) {
    let k = cfg.window;
    assert_eq!(
        window.len(),
        k,
        "global_features: window length != cfg.window"
    );
    let nk = cfg.key_bodies.len();
    let p0 = window[0].root_pos;
    let psi0 = window[0].heading;
    let span = (k - 1) as f64 * dt;
    let mut o = 0;
    for f in &window[1..] {
        put3(out, &mut o, to_heading_frame(psi0, f.root_pos - p0));
    }
    for f in &window[1..] {
        let d = wrap_angle(f.heading - psi0);
        out[o] = d.cos();
        out[o + 1] = d.sin();
        o += 2;
    }
    for f in window {
        for j in 0..nk {
            put3(out, &mut o, to_heading_frame(psi0, f.key_pos[j] - p0));
        }
    }
    // H₀·(p_{k−1} − p₀) / ((k−1)·dt)
    put3(
        out,
        &mut o,
        to_heading_frame(psi0, window[k - 1].root_pos - p0) / span,
    );
    out[o] = window.iter().map(|f| f.root_vel.length()).sum::<f64>() / k as f64;
    o += 1;
    for j in 0..nk {
        let path: f64 = window
            .windows(2)
            .map(|w| (w[1].key_pos[j] - w[0].key_pos[j]).length())
            .sum();
        out[o] = path / span;
        o += 1;
    }
    debug_assert_eq!(o, out.len(), "global feature buffer has the wrong length");
}

/// Rotation of every non-world body relative to its parent (`R_parent⁻¹·R_body`; the root's
/// parent is the world, so its entry is its world rotation), for
/// [`crate::metrics::joint_rotation_error`]. `out.len() == nbody − 1`.
pub fn body_local_rotations(model: &Model, data: &Data, out: &mut [DQuat]) {
    for b in 1..model.nbody() {
        out[b - 1] = data.xquat[model.bodies[b].parent].conjugate() * data.xquat[b];
    }
}
