//! The imitation env through the library API (no gRPC): termination, truncation, physics
//! resets, auto-reset rows, the action map.

mod common;

use glam::DQuat;
use server::pb::{SessionConfig, StepResponse, Tensor};
use server::service::ServerState;
use server::session::{build_spec, Session};
use server::{build_state, ServerConfig};
use std::sync::Arc;
use tonic::Code;

fn session(cfg: SessionConfig) -> (Session, Arc<rayon::ThreadPool>) {
    let state = build_state(&ServerConfig {
        threads: 2,
        ..Default::default()
    })
    .unwrap();
    session_in(&state, cfg)
}

/// A session on the default dataset of `state`.
fn session_in(state: &ServerState, cfg: SessionConfig) -> (Session, Arc<rayon::ThreadPool>) {
    let dataset = state.default_dataset();
    let (env_cfg, filled) = server::config::resolve(&cfg, &state.model, dataset, 4096).unwrap();
    let sh = Arc::new(
        server::env::EnvShared::new(state.model.clone(), dataset.clone(), env_cfg).unwrap(),
    );
    let spec = build_spec("t", &sh, filled, 0);
    (Session::new("t".into(), sh, spec), state.pool.clone())
}

/// A server state whose one dataset, `walk_jog`, has two clips: the DeepMimic walk (0) and
/// jog (1).
fn walk_jog_state() -> Arc<ServerState> {
    let dir = common::tmp_dir("walk-jog");
    let manifest = common::deepmimic_manifest(
        &dir,
        "walk_jog.yaml",
        &["humanoid3d_walk", "humanoid3d_jog"],
    );
    build_state(&ServerConfig {
        threads: 2,
        dataset_manifests: vec![manifest],
        ..Default::default()
    })
    .unwrap()
}

fn f64s(t: &Option<Tensor>) -> Vec<f64> {
    t.as_ref()
        .unwrap()
        .data
        .chunks_exact(8)
        .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
        .collect()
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
fn next_step_autoreset_reports_the_final_state_then_starts_the_episode_same_step_starts() {
    // Episodes of 3 steps, env 0 also terminated at its second step: SAME_STEP and NEXT_STEP
    // sessions with one seed see the same episodes, NEXT_STEP one step later after each end.
    let cfg = |mode: server::pb::AutoresetMode| SessionConfig {
        episode_length: 3,
        autoreset: mode as i32,
        ..base(2)
    };
    let (mut same, pool) = session(cfg(server::pb::AutoresetMode::AutoresetSameStep));
    let (mut next, _) = session(cfg(server::pb::AutoresetMode::AutoresetNextStep));
    pool.install(|| same.reset(&[], false)).unwrap();
    pool.install(|| next.reset(&[], false)).unwrap();
    let od = same.shared.obs.dim();
    step(&mut same, &pool);
    step(&mut next, &pool);
    lay_down(&mut same, 0);
    lay_down(&mut next, 0);
    let (a, b) = (step(&mut same, &pool), step(&mut next, &pool));
    assert_eq!(u8s(&a.terminated), vec![1, 0]);
    assert_eq!(u8s(&b.terminated), vec![1, 0]);
    assert_eq!(f32s(&a.reward), f32s(&b.reward));
    assert_eq!(
        f32s(&a.final_observation)[..od],
        f32s(&b.final_observation)[..od]
    );
    // NEXT_STEP: the ordinary rows are the final state; SAME_STEP: the next episode's first.
    assert_eq!(f32s(&b.observation)[..od], f32s(&a.final_observation)[..od]);
    assert_eq!(i32s(&b.episode_step), vec![2, 2]);
    assert_eq!(i32s(&a.episode_step), vec![0, 2]);
    // Env 1 truncates at step 3 in both; NEXT_STEP's env 0 starts its episode instead of
    // stepping: reward 0, not done, the first state SAME_STEP reported a step earlier.
    let (a3, b3) = (step(&mut same, &pool), step(&mut next, &pool));
    assert_eq!(u8s(&a3.truncated), vec![0, 1]);
    assert_eq!(u8s(&b3.truncated), vec![0, 1]);
    assert_eq!(u8s(&b3.terminated), vec![0, 0]);
    assert_eq!(f32s(&b3.reward)[0], 0.0);
    assert!(f32s(&b3.reward_components)
        .iter()
        .take(f32s(&b3.reward_components).len() / 2)
        .all(|&c| c == 0.0));
    assert_eq!(f32s(&b3.observation)[..od], f32s(&a.observation)[..od]);
    assert_eq!(i32s(&b3.episode_step)[0], 0);
    assert_eq!(
        f32s(&b3.observation)[od..],
        f32s(&a3.final_observation)[od..]
    );
    // From there env 0 runs one step behind: NEXT_STEP's step 4 is SAME_STEP's step 3.
    let b4 = step(&mut next, &pool);
    assert_eq!(f32s(&b4.observation)[..od], f32s(&a3.observation)[..od]);
    assert_eq!(f32s(&b4.reward)[0], f32s(&a3.reward)[0]);
    assert_eq!(f32s(&b4.observation)[od..], f32s(&a3.observation)[od..]);
    assert_eq!(i32s(&b4.episode_step), vec![1, 0]);
}

#[test]
fn an_unknown_autoreset_mode_is_an_invalid_argument() {
    let state = build_state(&ServerConfig::default()).unwrap();
    let cfg = SessionConfig {
        autoreset: 7,
        ..base(1)
    };
    let err = server::config::resolve(&cfg, &state.model, state.default_dataset(), 16)
        .err()
        .unwrap();
    assert_eq!(err.code, Code::InvalidArgument, "{}", err.message);
    assert!(err.message.contains("autoreset"), "{}", err.message);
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

#[test]
fn fixed_starts_start_every_episode_at_their_clip_and_time() {
    let state = walk_jog_state();
    let ds = state.default_dataset();
    assert_eq!(state.dataset_names(), vec!["walk_jog"]);
    let (d0, d1) = (ds.clip_duration(0), ds.clip_duration(1));
    let clips = vec![1, 0, 1];
    let times = vec![0.0, 0.5 * d0, d1];
    let cfg = SessionConfig {
        episode_length: 3,
        enable_termination: false,
        // RSI would start every episode on clip 0 at t = 0: the fixed starts win.
        clip_weights: vec![1.0, 0.0],
        rsi_start_at_zero_prob: 1.0,
        start_clips: clips.clone(),
        start_times: times.clone(),
        ..base(3)
    };
    let (mut s, pool) = session_in(&state, cfg);
    let echoed = s.spec.config.clone().unwrap();
    assert_eq!(echoed.start_clips, clips);
    assert_eq!(echoed.start_times, times);
    let want_clips: Vec<i32> = clips.iter().map(|&c| c as i32).collect();

    let r = pool.install(|| s.reset(&[], false)).unwrap();
    assert_eq!(i32s(&r.ref_clip), want_clips);
    assert_eq!(f64s(&r.ref_time), times);
    for e in f32s(&r.pose_error) {
        assert!(e.abs() < 1e-6, "pose error at a fixed start {e}");
    }
    let dt = s.shared.cfg.control_dt;
    for episode in 1..=2 {
        let r = step(&mut s, &pool);
        assert_eq!(i32s(&r.ref_clip), want_clips);
        let after: Vec<f64> = times.iter().map(|t| t + dt).collect();
        assert_eq!(f64s(&r.ref_time), after, "episode {episode}, step 1");
        step(&mut s, &pool);
        // The third step truncates; every env starts over at its fixed start.
        let r = step(&mut s, &pool);
        assert_eq!(u8s(&r.truncated), vec![1, 1, 1], "episode {episode}");
        assert_eq!(i32s(&r.episode_step), vec![0, 0, 0]);
        assert_eq!(i32s(&r.ref_clip), want_clips, "episode {episode}");
        assert_eq!(f64s(&r.ref_time), times, "episode {episode}");
    }
    // A partial reset starts at the fixed start too.
    step(&mut s, &pool);
    let r = pool.install(|| s.reset(&[1], false)).unwrap();
    assert_eq!(i32s(&r.ref_clip), want_clips);
    assert_eq!(
        f64s(&r.ref_time),
        vec![times[0] + dt, times[1], times[2] + dt]
    );
}

#[test]
fn a_fixed_start_gives_the_state_that_rsi_gives_at_its_clip_and_time() {
    use prost::Message;
    let state = walk_jog_state();
    let cfg = SessionConfig {
        episode_length: 4,
        ..base(4)
    };
    let (mut rsi, pool) = session_in(&state, cfg.clone());
    let r = pool.install(|| rsi.reset(&[], true)).unwrap();
    let clips: Vec<u32> = i32s(&r.ref_clip).iter().map(|&c| c as u32).collect();
    let times = f64s(&r.ref_time);
    assert!(clips.contains(&0) && clips.contains(&1), "{clips:?}");
    let fixed_cfg = SessionConfig {
        start_clips: clips,
        start_times: times,
        ..cfg
    };
    let (mut fixed, _) = session_in(&state, fixed_cfg);
    let f = pool.install(|| fixed.reset(&[], true)).unwrap();
    assert!(
        r.encode_to_vec() == f.encode_to_vec(),
        "reset responses differ"
    );
    let actions = vec![0.1; 4 * 28];
    let a = pool.install(|| rsi.step(&actions, true)).unwrap();
    let b = pool.install(|| fixed.step(&actions, true)).unwrap();
    assert!(
        a.encode_to_vec() == b.encode_to_vec(),
        "step responses differ"
    );
}

#[test]
fn bad_fixed_starts_are_invalid_arguments_naming_field_env_value_and_range() {
    let state = walk_jog_state();
    let ds = state.default_dataset();
    let (d0, d1) = (ds.clip_duration(0), ds.clip_duration(1));
    assert!(d0 != d1, "the walk and the jog have the same duration {d0}");
    // A time within the longer clip but past the end of the shorter one.
    let (short, d_short, d_long) = if d0 < d1 { (0, d0, d1) } else { (1, d1, d0) };
    let between = 0.5 * (d_short + d_long);
    let cfg = |clips: Vec<u32>, times: Vec<f64>| SessionConfig {
        start_clips: clips,
        start_times: times,
        ..base(2)
    };
    let cases: Vec<(SessionConfig, String)> = vec![
        (
            cfg(vec![0, 1], vec![]),
            "start_times has 0 values; the session has 2 envs".into(),
        ),
        (
            cfg(vec![], vec![0.0, 0.0]),
            "start_clips has 0 values; the session has 2 envs".into(),
        ),
        (
            cfg(vec![0, 1, 0], vec![0.0, 0.0, 0.0]),
            "start_clips has 3 values; the session has 2 envs".into(),
        ),
        (
            cfg(vec![0, 1], vec![0.0]),
            "start_times has 1 values; the session has 2 envs".into(),
        ),
        (
            cfg(vec![0, 2], vec![0.0, 0.0]),
            "start_clips[1] (env 1) = 2 is not a clip of dataset \"walk_jog\": clip indices are \
             in [0, 1]"
                .into(),
        ),
        (
            cfg(vec![1, 0], vec![-0.5, 0.0]),
            format!(
                "start_times[0] (env 0) = -0.5 s is outside clip 1 (\"humanoid3d_jog\"): times \
                 are in [0, {d1}] s"
            ),
        ),
        (
            cfg(vec![0, short], vec![0.0, between]),
            format!("start_times[1] (env 1) = {between} s is outside clip {short}"),
        ),
        (
            cfg(vec![0, 0], vec![0.0, f64::NAN]),
            format!("start_times[1] (env 1) = NaN s is outside clip 0 (\"humanoid3d_walk\"): times are in [0, {d0}] s"),
        ),
        (
            cfg(vec![0, 0], vec![f64::INFINITY, 0.0]),
            format!("start_times[0] (env 0) = inf s is outside clip 0 (\"humanoid3d_walk\"): times are in [0, {d0}] s"),
        ),
    ];
    for (cfg, want) in cases {
        let e = server::config::resolve(&cfg, &state.model, ds, 4096).unwrap_err();
        assert_eq!(e.code, Code::InvalidArgument, "{}", e.message);
        assert!(
            e.message.contains(&want),
            "want {want:?} in {:?}",
            e.message
        );
    }
    // The ends of a clip are starts.
    let ok = cfg(vec![short, 1 - short], vec![d_short, 0.0]);
    assert!(server::config::resolve(&ok, &state.model, ds, 4096).is_ok());
}
