//! Features Φ_L and Φ_H: columns and names, values at the zero pose, invariance to turning and
//! moving the whole character, and the reference sampler's pairs and windows.

use glam::{DQuat, DVec3};
use motion::features::{body_local_rotations, FeatureConfig, FrameSummary};
use motion::quat::rotate_z;
use motion::{
    frame_summary, global_feature_names, global_features, local_feature_names, local_features,
    MotionLibrary, ReferenceSampler,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use sim::data::{quat_from_q, quat_to_q};
use sim::{kinematics, velocity, Data, Model};
use std::path::Path;
use std::sync::Arc;

fn model() -> Arc<Model> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/amp_humanoid.xml");
    Arc::new(sim::mjcf::load_file(p).unwrap())
}

fn features_of(m: &Model, cfg: &FeatureConfig, q: &[f64], qd: &[f64]) -> Vec<f64> {
    let mut d = Data::new(m);
    d.q.copy_from_slice(q);
    d.qd.copy_from_slice(qd);
    kinematics::forward_kinematics(m, &mut d);
    velocity::compute_velocities(m, &mut d);
    let mut out = vec![0.0; cfg.local_dim(m)];
    local_features(m, &d, cfg, &mut out);
    out
}

fn summary_of(m: &Model, cfg: &FeatureConfig, q: &[f64], qd: &[f64]) -> FrameSummary {
    let mut d = Data::new(m);
    d.q.copy_from_slice(q);
    d.qd.copy_from_slice(qd);
    kinematics::forward_kinematics(m, &mut d);
    velocity::compute_velocities(m, &mut d);
    frame_summary(m, &d, cfg)
}

/// A reference state of the default walk with noise on every coordinate.
fn noisy_state(lib: &MotionLibrary, rng: &mut ChaCha8Rng) -> (Vec<f64>, Vec<f64>) {
    let m = lib.model();
    let (mut q, mut qd) = (vec![0.0; m.nq], vec![0.0; m.nv]);
    lib.state_at(0, rng.random::<f64>() * 3.0, &mut q, &mut qd);
    for v in q.iter_mut().skip(7) {
        *v += rng.random_range(-0.2..0.2);
    }
    let r = quat_from_q(&q, 3)
        * DQuat::from_scaled_axis(DVec3::new(0.3, -0.2, 1.0) * rng.random::<f64>());
    quat_to_q(r, &mut q, 3);
    for v in qd.iter_mut() {
        *v += rng.random_range(-1.0..1.0);
    }
    (q, qd)
}

/// `q, qd` with the whole character turned by ψ about the vertical axis through the origin and
/// moved by `shift` horizontally (root position and orientation turned, world linear velocity
/// turned; body-frame angular velocity and joints unchanged).
fn turned(q: &[f64], qd: &[f64], psi: f64, shift: DVec3) -> (Vec<f64>, Vec<f64>) {
    let (mut q2, mut qd2) = (q.to_vec(), qd.to_vec());
    let p = rotate_z(psi, DVec3::new(q[0], q[1], q[2])) + shift;
    q2[..3].copy_from_slice(&p.to_array());
    quat_to_q(DQuat::from_rotation_z(psi) * quat_from_q(q, 3), &mut q2, 3);
    let v = rotate_z(psi, DVec3::new(qd[0], qd[1], qd[2]));
    qd2[..3].copy_from_slice(&v.to_array());
    (q2, qd2)
}

#[test]
fn column_counts_and_names() {
    let m = model();
    let cfg = FeatureConfig::for_model(&m, 10).unwrap();
    assert_eq!(
        cfg.key_body_names,
        ["head", "right_hand", "left_hand", "right_foot", "left_foot"]
    );
    assert_eq!(m.bodies[cfg.root_body].name, "pelvis");
    let names = local_feature_names(&m, &cfg);
    assert_eq!(names.len(), 128);
    assert_eq!(cfg.local_dim(&m), 128);
    let g = global_feature_names(&cfg);
    assert_eq!(g.len(), 204);
    assert_eq!(cfg.global_dim(), 204);
    for list in [&names, &g] {
        let mut sorted = list.to_vec();
        sorted.sort();
        sorted.dedup();
        assert_eq!(sorted.len(), list.len(), "names are unique");
    }
    assert_eq!(names[0], "root_height");
    assert_eq!(
        names[1..7],
        [
            "root_rot_tan_x",
            "root_rot_tan_y",
            "root_rot_tan_z",
            "root_rot_norm_x",
            "root_rot_norm_y",
            "root_rot_norm_z"
        ]
    );
    assert_eq!(names[13], "torso_rot_tan_x");
    assert_eq!(names[85], "abdomen_x_vel");
    assert_eq!(names[112], "left_ankle_z_vel");
    assert_eq!(names[113], "head_pos_x");
    assert_eq!(names[127], "left_foot_pos_z");
    assert!(
        !names.iter().any(|n| n.contains("hand_rot")),
        "fixed hands have no rotation columns"
    );
    assert_eq!(g[0], "root_pos_1_x");
    assert_eq!(g[27], "root_heading_1_cos");
    assert_eq!(g[45], "head_traj_0_x");
    assert_eq!(g[198], "mean_root_speed");
    assert_eq!(g[203], "left_foot_mean_speed");
    // Other window lengths and a clear error for a missing key body or a bad window.
    assert_eq!(
        FeatureConfig::for_model(&m, 2).unwrap().global_dim(),
        3 + 2 + 30 + 3 + 1 + 5
    );
    let e = FeatureConfig::with_key_bodies(&m, &["head", "tail"], 10)
        .unwrap_err()
        .to_string();
    assert!(e.contains("tail") && e.contains("pelvis"), "{e}");
    assert!(FeatureConfig::for_model(&m, 1)
        .unwrap_err()
        .to_string()
        .contains("at least 2"));
}

#[test]
fn values_at_the_zero_pose() {
    let m = model();
    let cfg = FeatureConfig::for_model(&m, 10).unwrap();
    let f = features_of(&m, &cfg, &m.qpos0, &vec![0.0; m.nv]);
    let names = local_feature_names(&m, &cfg);
    let get = |n: &str| f[names.iter().position(|x| x == n).unwrap()];
    assert!((get("root_height") - 0.881416).abs() < 1e-12);
    for b in ["root", "torso", "left_foot"] {
        assert_eq!(get(&format!("{b}_rot_tan_x")), 1.0);
        assert_eq!(get(&format!("{b}_rot_norm_z")), 1.0);
        assert_eq!(get(&format!("{b}_rot_tan_z")), 0.0);
    }
    // The right foot origin: hip offset + thigh + shin below the pelvis.
    assert!((get("right_foot_pos_y") + 0.084887).abs() < 1e-12);
    assert!((get("right_foot_pos_z") + 0.421546 + 0.40987).abs() < 1e-12);
    assert!((get("head_pos_z") - 0.236151 - 0.223894).abs() < 1e-12);
    // A body-frame spin about z of 1 rad/s is a heading-frame angular velocity of (0, 0, 1).
    let mut qd = vec![0.0; m.nv];
    qd[5] = 1.0;
    qd[0] = 2.0;
    let mut q = m.qpos0.clone();
    quat_to_q(DQuat::from_rotation_z(0.7), &mut q, 3);
    let f = features_of(&m, &cfg, &q, &qd);
    let get = |n: &str| f[names.iter().position(|x| x == n).unwrap()];
    assert!((get("root_angvel_z") - 1.0).abs() < 1e-12);
    // World velocity (2, 0, 0) seen from heading 0.7.
    assert!((get("root_vel_x") - 2.0 * 0.7f64.cos()).abs() < 1e-12);
    assert!((get("root_vel_y") + 2.0 * 0.7f64.sin()).abs() < 1e-12);
}

/// Turning the whole character about z and moving it horizontally changes no local feature.
#[test]
fn local_features_are_heading_and_translation_invariant() {
    let m = model();
    let lib = motion::default_clip::library(m.clone()).unwrap();
    let cfg = FeatureConfig::for_model(&m, 10).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for _ in 0..50 {
        let (q, qd) = noisy_state(&lib, &mut rng);
        let a = features_of(&m, &cfg, &q, &qd);
        let psi = rng.random_range(-3.1..3.1);
        let shift = DVec3::new(
            rng.random_range(-5.0..5.0),
            rng.random_range(-5.0..5.0),
            0.0,
        );
        let (q2, qd2) = turned(&q, &qd, psi, shift);
        let b = features_of(&m, &cfg, &q2, &qd2);
        let worst = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        assert!(
            worst < 1e-12,
            "local features changed by {worst:e} under a turn of {psi}"
        );
    }
}

/// Φ_H is unchanged when the whole window is turned about z and moved horizontally.
#[test]
fn global_features_are_heading_and_translation_invariant() {
    let m = model();
    let lib = motion::default_clip::library(m.clone()).unwrap();
    let cfg = FeatureConfig::for_model(&m, 10).unwrap();
    let dt = 1.0 / 30.0;
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..20 {
        let t0 = rng.random::<f64>() * 5.0;
        let psi = rng.random_range(-3.1..3.1);
        let shift = DVec3::new(
            rng.random_range(-50.0..50.0),
            rng.random_range(-50.0..50.0),
            0.0,
        );
        let (mut wa, mut wb) = (Vec::new(), Vec::new());
        for i in 0..cfg.window {
            let (mut q, mut qd) = (vec![0.0; m.nq], vec![0.0; m.nv]);
            lib.state_at(0, t0 + i as f64 * dt, &mut q, &mut qd);
            wa.push(summary_of(&m, &cfg, &q, &qd));
            let (q2, qd2) = turned(&q, &qd, psi, shift);
            wb.push(summary_of(&m, &cfg, &q2, &qd2));
        }
        let (mut a, mut b) = (vec![0.0; cfg.global_dim()], vec![0.0; cfg.global_dim()]);
        global_features(&cfg, &wa, dt, &mut a);
        global_features(&cfg, &wb, dt, &mut b);
        let worst = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-9, "global features changed by {worst:e}");
        // The mean root velocity of a straight walk is close to its speed.
        let names = global_feature_names(&cfg);
        let vx = a[names.iter().position(|n| n == "mean_root_vel_x").unwrap()];
        assert!((vx - 1.2).abs() < 0.3, "mean forward velocity {vx}");
    }
}

/// The sampler's pair is Φ_L at t and t + dt, and its window Φ_H of the frames ending at t.
#[test]
fn sampler_pairs_windows_and_body_positions() {
    let m = model();
    let lib = motion::default_clip::library(m.clone()).unwrap();
    let cfg = FeatureConfig::for_model(&m, 10).unwrap();
    let mut s = ReferenceSampler::new(&lib, &cfg);
    let l = cfg.local_dim(&m);
    let dt = 1.0 / 30.0;
    let d = lib.clip(0).duration();
    let mut pair = vec![0.0; 2 * l];
    s.local_pair(&lib, &cfg, 0.3, 0.25, dt, &mut pair);
    for (k, t) in [0.25 * d, 0.25 * d + dt].into_iter().enumerate() {
        let (mut q, mut qd) = (vec![0.0; m.nq], vec![0.0; m.nv]);
        lib.state_at(0, t, &mut q, &mut qd);
        assert_eq!(
            &pair[k * l..(k + 1) * l],
            features_of(&m, &cfg, &q, &qd).as_slice()
        );
    }
    let mut g = vec![0.0; cfg.global_dim()];
    s.global_window(&lib, &cfg, 0.9, 0.5, dt, &mut g);
    let mut win = Vec::new();
    for i in 0..cfg.window {
        let t = 0.5 * d - (cfg.window - 1 - i) as f64 * dt;
        let (mut q, mut qd) = (vec![0.0; m.nq], vec![0.0; m.nv]);
        lib.state_at(0, t, &mut q, &mut qd);
        win.push(summary_of(&m, &cfg, &q, &qd));
    }
    let mut want = vec![0.0; cfg.global_dim()];
    global_features(&cfg, &win, dt, &mut want);
    assert_eq!(g, want);
    let mut pos = vec![DVec3::ZERO; m.nbody() - 1];
    s.body_positions(&lib, 0, 0.4, &mut pos);
    let data = s.reference_data(&lib, 0, 0.4);
    assert_eq!(pos.as_slice(), &data.xpos[1..]);
    let mut rots = vec![DQuat::IDENTITY; m.nbody() - 1];
    body_local_rotations(&m, data, &mut rots);
    assert!(
        rots[5].abs_diff_eq(DQuat::IDENTITY, 1e-12),
        "right_hand is welded to its forearm"
    );
}
