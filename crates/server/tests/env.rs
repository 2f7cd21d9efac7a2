//! The imitation env through the library API (no gRPC): termination, truncation, physics
//! resets, auto-reset rows, the action map.

use glam::DQuat;
use server::pb::{SessionConfig, StepResponse, Tensor};
use server::session::{build_spec, Session};
use server::{build_state, ServerConfig};
use std::sync::Arc;

fn session(cfg: SessionConfig) -> (Session, Arc<rayon::ThreadPool>) {
    let state = build_state(&ServerConfig {
        threads: 2,
        ..Default::default()
    })
    .unwrap();
    let (env_cfg, filled) =
        server::config::resolve(&cfg, &state.model, &state.dataset, 4096).unwrap();
    let sh = Arc::new(
        server::env::EnvShared::new(state.model.clone(), state.dataset.clone(), env_cfg).unwrap(),
    );
    let spec = build_spec("t", &sh, filled, 0);
    (Session::new("t".into(), sh, spec), state.pool.clone())
}

fn u8s(t: &Option<Tensor>) -> Vec<u8> {
    t.as_ref().unwrap().data.to_vec()
}

fn i32s(t: &Option<Tensor>) -> Vec<i32> {
    t.as_ref()
        .unwrap()
        .data
        .chunks_exact(4)
        .map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

fn f32s(t: &Option<Tensor>) -> Vec<f32> {
    t.as_ref()
        .unwrap()
        .data
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

/// Lays env `i` on its back on the ground (root 0.12 m high, pitched 90°), at rest.
fn lay_down(s: &mut Session, i: usize) {
    let d = &mut s.envs[i].physics;
    d.q[2] = 0.12;
    let r = DQuat::from_rotation_y(std::f64::consts::FRAC_PI_2);
    sim::data::quat_to_q(r, &mut d.q, 3);
    d.qd.fill(0.0);
}

fn step(s: &mut Session, pool: &rayon::ThreadPool) -> StepResponse {
    let n = s.envs.len();
    let zeros = vec![0.0; n * 28];
    pool.install(|| s.step(&zeros, false)).unwrap()
}

fn base(n: u32) -> SessionConfig {
    SessionConfig {
        num_envs: n,
        seed: 3,
        enable_termination: true,
        ..Default::default()
    }
}

#[test]
fn a_body_on_the_ground_terminates_after_the_first_step() {
    let (mut s, pool) = session(base(2));
    pool.install(|| s.reset(&[], false)).unwrap();
    lay_down(&mut s, 0);
    // The first control step of an episode never terminates.
    let r = step(&mut s, &pool);
    assert_eq!(u8s(&r.terminated), vec![0, 0]);
    lay_down(&mut s, 0);
    let r = step(&mut s, &pool);
    assert_eq!(u8s(&r.terminated), vec![1, 0]);
    assert_eq!(u8s(&r.truncated), vec![0, 0]);
    // It was reset: a new episode, its final observation reported.
    assert_eq!(i32s(&r.episode_step), vec![0, 2]);
    let od = s.shared.obs.dim();
    let fin = f32s(&r.final_observation);
    assert!(fin[..od].iter().any(|&v| v != 0.0));
    assert!((fin[0] - 0.12).abs() < 0.1, "final root height {}", fin[0]);
    assert!(fin[od..].iter().all(|&v| v == 0.0));
    let obs = f32s(&r.observation);
    assert!(
        obs[0] > 0.5,
        "the new episode starts standing, root height {}",
        obs[0]
    );
}

#[test]
fn allowed_bodies_and_disabled_termination_do_not_end_the_episode() {
    let mut all = base(1);
    all.contact_allowed_bodies = sim::mjcf::load_str(server::DEFAULT_MODEL_XML, "m", None)
        .unwrap()
        .bodies[1..]
        .iter()
        .map(|b| b.name.clone())
        .collect();
    let off = SessionConfig {
        enable_termination: false,
        ..base(1)
    };
    for cfg in [all, off] {
        let (mut s, pool) = session(cfg);
        pool.install(|| s.reset(&[], false)).unwrap();
        for _ in 0..3 {
            lay_down(&mut s, 0);
            let r = step(&mut s, &pool);
            assert_eq!(u8s(&r.terminated), vec![0]);
        }
    }
}

#[test]
fn episodes_truncate_at_their_length() {
    let cfg = SessionConfig {
        episode_length: 3,
        enable_termination: false,
        ..base(2)
    };
    let (mut s, pool) = session(cfg);
    pool.install(|| s.reset(&[], false)).unwrap();
    for k in 1..=7 {
        let r = step(&mut s, &pool);
        let t = (k % 3 == 0) as u8;
        assert_eq!(u8s(&r.truncated), vec![t, t], "step {k}");
        assert_eq!(i32s(&r.episode_step), vec![k % 3; 2]);
    }
}

#[test]
fn bad_physics_resets_the_env_and_is_reported() {
    let (mut s, pool) = session(base(3));
    pool.install(|| s.reset(&[], false)).unwrap();
    s.envs[1].physics.qd[10] = f64::NAN;
    let r = step(&mut s, &pool);
    assert_eq!(u8s(&r.physics_reset), vec![0, 1, 0]);
    assert_eq!(u8s(&r.terminated), vec![0, 1, 0]);
    assert_eq!(i32s(&r.episode_step), vec![1, 0, 1]);
    assert!(f32s(&r.observation).iter().all(|v| v.is_finite()));
    assert!(f32s(&r.final_observation).iter().all(|v| v.is_finite()));
    // The others went on undisturbed, and the reset env steps again.
    let r = step(&mut s, &pool);
    assert_eq!(u8s(&r.physics_reset), vec![0, 0, 0]);
    assert_eq!(i32s(&r.episode_step), vec![2, 1, 2]);
}

#[test]
fn rsi_start_at_zero_starts_every_episode_at_t0() {
    let cfg = SessionConfig {
        rsi_start_at_zero_prob: 1.0,
        ..base(4)
    };
    let (mut s, pool) = session(cfg);
    let r = pool.install(|| s.reset(&[], false)).unwrap();
    let t: Vec<f64> = r
        .ref_time
        .as_ref()
        .unwrap()
        .data
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
        .collect();
    assert_eq!(t, vec![0.0; 4]);
    let cfg = SessionConfig {
        rsi_start_at_zero_prob: 0.0,
        ..base(4)
    };
    let (mut s, pool) = session(cfg);
    let r = pool.install(|| s.reset(&[], false)).unwrap();
    let t = r.ref_time.as_ref().unwrap().data.to_vec();
    assert!(t
        .chunks_exact(8)
        .all(|c| f64::from_le_bytes(c.try_into().unwrap()) > 0.0));
}

#[test]
fn actions_map_to_pd_targets_over_the_joint_ranges() {
    let (s, _) = session(base(1));
    let m = &s.shared.model;
    let map = &s.shared.actions;
    let mut ctrl = vec![0.0; 28];
    map.targets(&[-1.0; 28], &mut ctrl);
    for (a, c) in m.actuators.iter().zip(&ctrl) {
        assert!((c - a.ctrl_range.unwrap()[0]).abs() < 1e-12);
    }
    map.targets(&[7.0; 28], &mut ctrl); // clipped to +1
    for (a, c) in m.actuators.iter().zip(&ctrl) {
        assert!((c - a.ctrl_range.unwrap()[1]).abs() < 1e-12);
    }
}

/// The encoded responses of a session of 6 envs stepped with random actions on `threads`
/// threads (episodes of 5 steps, so envs start new episodes on their own; a partial reset
/// midway).
fn responses_with_threads(threads: usize) -> Vec<Vec<u8>> {
    use prost::Message;
    use rand::{Rng, SeedableRng};
    let cfg = SessionConfig {
        episode_length: 5,
        ..base(6)
    };
    let (mut s, _) = session(cfg);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(41);
    let mut out = vec![pool.install(|| s.reset(&[], true)).unwrap().encode_to_vec()];
    for k in 0..12 {
        if k == 6 {
            out.push(
                pool.install(|| s.reset(&[2], true))
                    .unwrap()
                    .encode_to_vec(),
            );
        }
        let actions: Vec<f64> = (0..6 * 28).map(|_| rng.random_range(-1.0..1.0)).collect();
        out.push(
            pool.install(|| s.step(&actions, true))
                .unwrap()
                .encode_to_vec(),
        );
    }
    out
}

#[test]
fn responses_are_identical_for_1_and_3_threads() {
    // One thread steps every env in one scratch, three threads in three: a step that read
    // anything of its scratch from another env's turn would differ.
    let one = responses_with_threads(1);
    let three = responses_with_threads(3);
    assert_eq!(one.len(), three.len());
    for (k, (a, b)) in one.iter().zip(&three).enumerate() {
        assert!(a == b, "response {k} differs between 1 and 3 threads");
    }
}
