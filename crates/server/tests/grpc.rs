//! End-to-end tests of the gRPC service in-process: a server on port 0 of the loopback
//! interface, stopped through its signal channel, and the generated tonic client.

mod common;

use server::pb::rollout_client::RolloutClient;
use server::pb::*;
use server::registry::Limits;
use server::service::ServerState;
use server::ServerConfig;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::mpsc;
use tokio::task::JoinHandle;
use tonic::transport::Channel;
use tonic::Code;

struct TestServer {
    addr: SocketAddr,
    /// The shutdown signals (SIGTERM of the binary).
    signals: mpsc::Sender<()>,
    handle: Option<JoinHandle<Result<(), String>>>,
}

impl TestServer {
    async fn start(cfg: ServerConfig) -> Self {
        Self::start_with_state(cfg).await.0
    }

    /// A server and its state (for tests that reach into its physics pool).
    async fn start_with_state(cfg: ServerConfig) -> (Self, Arc<ServerState>) {
        let state = server::build_state(&cfg).expect("server state");
        let shared = state.clone();
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
            .await
            .expect("bind");
        let addr = listener.local_addr().expect("addr");
        let (tx, rx) = mpsc::channel::<()>(2);
        let handle =
            tokio::spawn(
                async move { server::serve_with_signals(state, &cfg, listener, rx).await },
            );
        let srv = TestServer {
            addr,
            signals: tx,
            handle: Some(handle),
        };
        (srv, shared)
    }

    /// One shutdown signal: the first starts the drain, a second ends it.
    async fn signal(&self) {
        self.signals.send(()).await.expect("the server listens");
    }

    async fn client(&self) -> RolloutClient<Channel> {
        let url = format!("http://{}", self.addr);
        let mut last = None;
        for _ in 0..50 {
            match RolloutClient::connect(url.clone()).await {
                Ok(c) => return c.max_decoding_message_size(256 << 20),
                Err(e) => last = Some(e),
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        panic!("cannot connect: {last:?}");
    }

    async fn stop(self) {
        self.signal().await;
        self.stopped(20).await;
    }

    /// Waits at most `secs` for the server to stop by itself.
    async fn stopped(mut self, secs: u64) {
        let handle = self.handle.take().expect("task");
        let r = tokio::time::timeout(Duration::from_secs(secs), handle)
            .await
            .unwrap_or_else(|_| panic!("the server did not stop within {secs} s"))
            .expect("server task");
        r.expect("server result");
    }
}

fn small_config() -> ServerConfig {
    ServerConfig {
        threads: 2,
        limits: Limits {
            max_envs_per_session: 64,
            max_sessions: 3,
            max_total_envs: 128,
            ..Limits::default()
        },
        drain_delay: Duration::from_millis(10),
        shutdown_timeout: Duration::from_secs(5),
        ..ServerConfig::default()
    }
}

fn session_config(num_envs: u32, seed: u64) -> SessionConfig {
    SessionConfig {
        num_envs,
        seed,
        episode_length: 5,
        enable_termination: true,
        reference_frames_in_obs: 2,
        global_window: 4,
        ..Default::default()
    }
}

fn actions(n: usize, nu: usize, value: impl Fn(usize, usize) -> f32) -> Tensor {
    let mut data = Vec::with_capacity(n * nu * 4);
    for i in 0..n {
        for j in 0..nu {
            data.extend_from_slice(&value(i, j).to_le_bytes());
        }
    }
    Tensor {
        dtype: DType::DtypeFloat32 as i32,
        shape: vec![n as i64, nu as i64],
        data: data.into(),
    }
}

fn f32s(t: &Option<Tensor>) -> Vec<f32> {
    let t = t.as_ref().expect("tensor");
    assert_eq!(t.dtype, DType::DtypeFloat32 as i32);
    t.data
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

fn shape(t: &Option<Tensor>) -> Vec<i64> {
    t.as_ref().expect("tensor").shape.clone()
}

async fn create(c: &mut RolloutClient<Channel>, cfg: SessionConfig) -> SessionSpec {
    c.create_session(CreateSessionRequest { config: Some(cfg) })
        .await
        .expect("create")
        .into_inner()
        .spec
        .expect("spec")
}

/// Resets every env of session `id` (no state returned).
async fn reset_all(c: &mut RolloutClient<Channel>, id: &str) {
    c.reset(ResetRequest {
        session_id: id.to_string(),
        env_ids: vec![],
        return_state: false,
    })
    .await
    .expect("reset");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn spec_reset_and_step_shapes() {
    let srv = TestServer::start(small_config()).await;
    let mut c = srv.client().await;
    let info = c
        .get_server_info(GetServerInfoRequest {})
        .await
        .unwrap()
        .into_inner();
    assert_eq!(info.models, vec!["amp_humanoid".to_string()]);
    assert_eq!(info.max_envs_per_session, 64);

    let spec = create(&mut c, session_config(3, 7)).await;
    let obs = spec.observation.clone().unwrap();
    let act = spec.action.clone().unwrap();
    assert_eq!(obs.column_names.len() as i64, obs.shape[0]);
    assert_eq!(act.shape, vec![28]);
    assert_eq!(spec.action_low, vec![-1.0; 28]);
    assert_eq!(spec.action_high, vec![1.0; 28]);
    assert_eq!(
        spec.reward_components.as_ref().unwrap().column_names.len(),
        4
    );
    assert!((spec.control_dt - 1.0 / 30.0).abs() < 1e-12);
    assert!((spec.physics_dt - 1.0 / 120.0).abs() < 1e-12);
    let cfg = spec.config.clone().unwrap();
    assert_eq!(cfg.substeps, 4);
    assert_eq!(cfg.contact_allowed_bodies, vec!["right_foot", "left_foot"]);
    let od = obs.shape[0];
    let ld = spec.local_features.as_ref().unwrap().shape[0];
    let gd = spec.global_features.as_ref().unwrap().shape[0];

    let r = c
        .reset(ResetRequest {
            session_id: spec.session_id.clone(),
            env_ids: vec![],
            return_state: true,
        })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(shape(&r.observation), vec![3, od]);
    assert_eq!(shape(&r.local_features), vec![3, 2, ld]);
    assert_eq!(shape(&r.global_features), vec![3, gd]);
    assert_eq!(shape(&r.q), vec![3, 35]);
    assert_eq!(shape(&r.body_pos), vec![3, 15, 3]);
    // At a reset the character is on its reference.
    for e in f32s(&r.pose_error) {
        assert!(e.abs() < 1e-6, "pose error at reset {e}");
    }

    let mut truncated_seen = false;
    for k in 0..6 {
        let s = c
            .step(StepRequest {
                session_id: spec.session_id.clone(),
                actions: Some(actions(3, 28, |i, j| ((i + j) as f32 * 0.1).sin() * 0.5)),
                return_state: false,
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(s.step_count, k + 1);
        assert_eq!(shape(&s.observation), vec![3, od]);
        assert_eq!(shape(&s.reward), vec![3]);
        assert_eq!(shape(&s.reward_components), vec![3, 4]);
        assert_eq!(shape(&s.final_observation), vec![3, od]);
        assert!(f32s(&s.observation).iter().all(|v| v.is_finite()));
        let trunc = &s.truncated.as_ref().unwrap().data;
        if k == 4 {
            // Episode length 5: every env that did not fall truncates at its 5th step.
            let term = &s.terminated.as_ref().unwrap().data;
            assert!((0..3).all(|i| trunc[i] == 1 || term[i] == 1));
            truncated_seen = true;
        }
        for r in f32s(&s.reward) {
            assert!((0.0..=1.0 + 1e-6).contains(&r), "reward {r}");
        }
    }
    assert!(truncated_seen);
    c.close_session(CloseSessionRequest {
        session_id: spec.session_id.clone(),
    })
    .await
    .unwrap();
    srv.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_gets_the_matching_status() {
    let srv = TestServer::start(small_config()).await;
    let mut c = srv.client().await;
    let code = |r: Result<tonic::Response<StepResponse>, tonic::Status>| r.unwrap_err().code();

    // Unknown session.
    let r = c
        .step(StepRequest {
            session_id: "nope".into(),
            actions: None,
            return_state: false,
        })
        .await;
    let st = r.unwrap_err();
    assert_eq!(st.code(), Code::NotFound);
    assert!(st.message().contains("nope"));

    // Out-of-range config values.
    for cfg in [
        SessionConfig {
            num_envs: 0,
            ..Default::default()
        },
        SessionConfig {
            num_envs: 2,
            control_hz: -1.0,
            ..Default::default()
        },
        SessionConfig {
            num_envs: 2,
            rsi_start_at_zero_prob: 1.5,
            ..Default::default()
        },
        SessionConfig {
            num_envs: 2,
            global_window: 1,
            ..Default::default()
        },
        SessionConfig {
            num_envs: 2,
            model: "other".into(),
            ..Default::default()
        },
        SessionConfig {
            num_envs: 2,
            contact_allowed_bodies: vec!["tail".into()],
            ..Default::default()
        },
        SessionConfig {
            num_envs: 2,
            env_id_offset: u32::MAX - 1,
            ..Default::default()
        },
    ] {
        let st = c
            .create_session(CreateSessionRequest { config: Some(cfg) })
            .await
            .unwrap_err();
        assert_eq!(st.code(), Code::InvalidArgument, "{}", st.message());
    }
    // Too many envs.
    let st = c
        .create_session(CreateSessionRequest {
            config: Some(session_config(65, 0)),
        })
        .await
        .unwrap_err();
    assert_eq!(st.code(), Code::ResourceExhausted);
    assert!(st.message().contains("64"), "{}", st.message());

    let spec = create(&mut c, session_config(2, 1)).await;
    let id = spec.session_id.clone();
    // Step before reset.
    let r = c
        .step(StepRequest {
            session_id: id.clone(),
            actions: Some(actions(2, 28, |_, _| 0.0)),
            return_state: false,
        })
        .await;
    assert_eq!(code(r), Code::FailedPrecondition);
    reset_all(&mut c, &id).await;
    // Wrong shape, wrong dtype, NaN, Inf.
    let r = c
        .step(StepRequest {
            session_id: id.clone(),
            actions: Some(actions(2, 27, |_, _| 0.0)),
            return_state: false,
        })
        .await;
    let st = r.unwrap_err();
    assert_eq!(st.code(), Code::InvalidArgument);
    assert!(st.message().contains("[2, 27]") && st.message().contains("[2, 28]"));
    let mut t = actions(2, 28, |_, _| 0.0);
    t.dtype = DType::DtypeInt32 as i32;
    let r = c
        .step(StepRequest {
            session_id: id.clone(),
            actions: Some(t),
            return_state: false,
        })
        .await;
    assert_eq!(code(r), Code::InvalidArgument);
    for bad in [f32::NAN, f32::INFINITY] {
        let t = actions(2, 28, |i, j| if i == 1 && j == 3 { bad } else { 0.0 });
        let r = c
            .step(StepRequest {
                session_id: id.clone(),
                actions: Some(t),
                return_state: false,
            })
            .await;
        let st = r.unwrap_err();
        assert_eq!(st.code(), Code::InvalidArgument);
        assert!(st.message().contains("row 1, column 3"), "{}", st.message());
    }
    // Bad env id in a reset.
    let st = c
        .reset(ResetRequest {
            session_id: id.clone(),
            env_ids: vec![9],
            return_state: false,
        })
        .await
        .unwrap_err();
    assert_eq!(st.code(), Code::InvalidArgument);
    // The session still works after all that.
    c.step(StepRequest {
        session_id: id.clone(),
        actions: Some(actions(2, 28, |_, _| 0.0)),
        return_state: false,
    })
    .await
    .unwrap();
    // Too many sessions (limit 3).
    let _a = create(&mut c, session_config(1, 0)).await;
    let _b = create(&mut c, session_config(1, 0)).await;
    let st = c
        .create_session(CreateSessionRequest {
            config: Some(session_config(1, 0)),
        })
        .await
        .unwrap_err();
    assert_eq!(st.code(), Code::ResourceExhausted);
    // Closing twice.
    c.close_session(CloseSessionRequest {
        session_id: id.clone(),
    })
    .await
    .unwrap();
    let st = c
        .close_session(CloseSessionRequest {
            session_id: id.clone(),
        })
        .await
        .unwrap_err();
    assert_eq!(st.code(), Code::NotFound);
    srv.stop().await;
}

async fn rollout_bytes(threads: usize) -> Vec<Vec<u8>> {
    let cfg = ServerConfig {
        threads,
        ..small_config()
    };
    let srv = TestServer::start(cfg).await;
    let mut c = srv.client().await;
    let spec = create(&mut c, session_config(5, 42)).await;
    let id = spec.session_id.clone();
    let mut out = Vec::new();
    let r = c
        .reset(ResetRequest {
            session_id: id.clone(),
            env_ids: vec![],
            return_state: true,
        })
        .await
        .unwrap()
        .into_inner();
    out.push(prost::Message::encode_to_vec(&r));
    for k in 0..7 {
        let s = c
            .step(StepRequest {
                session_id: id.clone(),
                actions: Some(actions(5, 28, |i, j| ((i * 31 + j * 7 + k) as f32).cos())),
                return_state: true,
            })
            .await
            .unwrap()
            .into_inner();
        out.push(prost::Message::encode_to_vec(&s));
    }
    for local_only in [false, true] {
        let s = c
            .sample_reference(SampleReferenceRequest {
                session_id: id.clone(),
                num_samples: 16,
                seed: 0,
                local_only,
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(s.global_windows.is_none(), local_only);
        out.push(prost::Message::encode_to_vec(&s));
    }
    srv.stop().await;
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn same_seed_gives_the_same_bytes_for_any_thread_count() {
    let one = rollout_bytes(1).await;
    let three = rollout_bytes(3).await;
    assert_eq!(one.len(), three.len());
    for (k, (a, b)) in one.iter().zip(&three).enumerate() {
        assert!(a == b, "message {k} differs between 1 and 3 threads");
    }
}

/// Observation, reward, done and final-observation bytes of `steps` steps of a session of
/// `n` envs whose env 0 is global env `offset`, for global envs `offset..offset + n`; the
/// action of global env g is a function of g.
async fn block_rows(
    c: &mut RolloutClient<Channel>,
    offset: u32,
    n: u32,
    steps: usize,
) -> Vec<Vec<Vec<u8>>> {
    let cfg = SessionConfig {
        env_id_offset: offset,
        ..session_config(n, 7)
    };
    let id = create(c, cfg).await.session_id;
    let r = c
        .reset(ResetRequest {
            session_id: id.clone(),
            env_ids: vec![],
            return_state: false,
        })
        .await
        .unwrap()
        .into_inner();
    let rows = |t: &Option<Tensor>| -> Vec<Vec<u8>> {
        let t = t.as_ref().expect("tensor");
        let per = t.data.len() / n as usize;
        t.data.chunks(per).map(|c| c.to_vec()).collect()
    };
    let mut out = vec![rows(&r.observation)];
    for k in 0..steps {
        let a = actions(n as usize, 28, |i, j| {
            (((i + offset as usize) * 31 + j * 7 + k) as f32).sin()
        });
        let s = c
            .step(StepRequest {
                session_id: id.clone(),
                actions: Some(a),
                return_state: false,
            })
            .await
            .unwrap()
            .into_inner();
        for t in [
            &s.observation,
            &s.reward,
            &s.terminated,
            &s.truncated,
            &s.final_observation,
        ] {
            out.push(rows(t));
        }
    }
    c.close_session(CloseSessionRequest { session_id: id })
        .await
        .unwrap();
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn env_id_offset_splits_a_session_into_identical_blocks() {
    let srv = TestServer::start(small_config()).await;
    let mut c = srv.client().await;
    // Episodes of 5 steps: 12 steps cross two resets.
    let whole = block_rows(&mut c, 0, 6, 12).await;
    let head = block_rows(&mut c, 0, 2, 12).await;
    let tail = block_rows(&mut c, 2, 4, 12).await;
    for (k, w) in whole.iter().enumerate() {
        let joined: Vec<Vec<u8>> = head[k].iter().chain(&tail[k]).cloned().collect();
        assert!(
            *w == joined,
            "tensor {k}: the split session differs from the whole"
        );
    }
    // A different offset draws different episodes.
    let shifted = block_rows(&mut c, 1, 2, 0).await;
    assert!(shifted[0] != head[0]);
    srv.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stream_answers_in_order_and_a_disconnect_frees_the_session() {
    let srv = TestServer::start(small_config()).await;
    let mut c = srv.client().await;
    let spec = create(&mut c, session_config(2, 3)).await;
    let id = spec.session_id.clone();
    reset_all(&mut c, &id).await;

    let (tx, rx) = mpsc::channel::<StepRequest>(4);
    let mut responses = c
        .step_stream(tokio_stream::wrappers::ReceiverStream::new(rx))
        .await
        .unwrap()
        .into_inner();
    for k in 1..=4u64 {
        tx.send(StepRequest {
            session_id: id.clone(),
            actions: Some(actions(2, 28, |_, _| 0.1)),
            return_state: false,
        })
        .await
        .unwrap();
        let r = responses
            .message()
            .await
            .unwrap()
            .expect("one response per request");
        assert_eq!(r.step_count, k);
    }
    // Half-closing the stream keeps the session.
    drop(tx);
    assert!(responses.message().await.unwrap().is_none());
    c.step(StepRequest {
        session_id: id.clone(),
        actions: Some(actions(2, 28, |_, _| 0.0)),
        return_state: false,
    })
    .await
    .unwrap();

    // A client that goes away mid-stream (its connection closes without ending the stream)
    // frees the session: run it on a runtime of its own and shut that down under it.
    let addr = srv.addr;
    let sid = id.clone();
    std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let (tx, responses) = rt.block_on(async move {
            let mut c2 = RolloutClient::connect(format!("http://{addr}"))
                .await
                .unwrap();
            let (tx, rx) = mpsc::channel::<StepRequest>(4);
            let mut responses = c2
                .step_stream(tokio_stream::wrappers::ReceiverStream::new(rx))
                .await
                .unwrap()
                .into_inner();
            tx.send(StepRequest {
                session_id: sid,
                actions: Some(actions(2, 28, |_, _| 0.0)),
                return_state: false,
            })
            .await
            .unwrap();
            responses.message().await.unwrap().unwrap();
            (tx, responses)
        });
        rt.shutdown_background();
        drop((tx, responses));
    })
    .join()
    .unwrap();
    let mut gone = false;
    for _ in 0..100 {
        tokio::time::sleep(Duration::from_millis(20)).await;
        let r = c
            .step(StepRequest {
                session_id: id.clone(),
                actions: Some(actions(2, 28, |_, _| 0.0)),
                return_state: false,
            })
            .await;
        if let Err(st) = r {
            assert_eq!(st.code(), Code::NotFound);
            gone = true;
            break;
        }
    }
    assert!(gone, "the session survived its stream's disconnect");
    srv.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_sessions_expire() {
    let mut cfg = small_config();
    cfg.limits.idle_timeout = Duration::from_millis(300);
    let srv = TestServer::start(cfg).await;
    let mut c = srv.client().await;
    let spec = create(&mut c, session_config(1, 0)).await;
    tokio::time::sleep(Duration::from_millis(900)).await;
    let st = c
        .reset(ResetRequest {
            session_id: spec.session_id,
            env_ids: vec![],
            return_state: false,
        })
        .await
        .unwrap_err();
    assert_eq!(st.code(), Code::NotFound);
    srv.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_serving_then_not_serving_at_shutdown() {
    use tonic_health::pb::health_check_response::ServingStatus;
    let cfg = ServerConfig {
        drain_delay: Duration::from_millis(300),
        shutdown_timeout: Duration::from_secs(1),
        ..small_config()
    };
    let srv = TestServer::start(cfg).await;
    let channel = Channel::from_shared(format!("http://{}", srv.addr))
        .unwrap()
        .connect()
        .await
        .unwrap();
    let mut health = tonic_health::pb::health_client::HealthClient::new(channel);
    let req = |s: &str| tonic_health::pb::HealthCheckRequest { service: s.into() };
    for name in ["rollout.v1.Rollout", ""] {
        let r = health.check(req(name)).await.unwrap().into_inner();
        assert_eq!(r.status, ServingStatus::Serving as i32);
    }
    let mut watch = health
        .watch(req("rollout.v1.Rollout"))
        .await
        .unwrap()
        .into_inner();
    let first = watch.message().await.unwrap().unwrap();
    assert_eq!(first.status, ServingStatus::Serving as i32);
    let stopping = tokio::spawn(srv.stop());
    let next = tokio::time::timeout(Duration::from_secs(5), watch.message())
        .await
        .expect("a status change before the server stops")
        .unwrap()
        .unwrap();
    assert_eq!(next.status, ServingStatus::NotServing as i32);
    stopping.await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reflection_lists_the_services() {
    use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
    use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
    use tonic_reflection::pb::v1::server_reflection_response::MessageResponse;
    use tonic_reflection::pb::v1::ServerReflectionRequest;
    let srv = TestServer::start(small_config()).await;
    let channel = Channel::from_shared(format!("http://{}", srv.addr))
        .unwrap()
        .connect()
        .await
        .unwrap();
    let mut client = ServerReflectionClient::new(channel);
    let req = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let mut stream = client
        .server_reflection_info(tokio_stream::iter(vec![req]))
        .await
        .unwrap()
        .into_inner();
    let resp = stream.message().await.unwrap().unwrap();
    let Some(MessageResponse::ListServicesResponse(list)) = resp.message_response else {
        panic!("unexpected reflection answer {resp:?}");
    };
    let names: Vec<String> = list.service.into_iter().map(|s| s.name).collect();
    for want in ["rollout.v1.Rollout", "grpc.health.v1.Health"] {
        assert!(names.iter().any(|n| n == want), "{want} not in {names:?}");
    }
    srv.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn several_datasets_serve_sessions_on_each() {
    let dir = common::tmp_dir("datasets");
    let walk = common::deepmimic_manifest(&dir, "walk.yaml", &["humanoid3d_walk"]);
    let jog = common::deepmimic_manifest(&dir, "jog.yaml", &["humanoid3d_jog"]);
    let cfg = ServerConfig {
        dataset_manifests: vec![walk, jog],
        ..small_config()
    };
    let srv = TestServer::start(cfg).await;
    let mut c = srv.client().await;
    let info = c
        .get_server_info(GetServerInfoRequest {})
        .await
        .unwrap()
        .into_inner();
    assert_eq!(info.datasets, vec!["walk", "jog"], "the default first");

    // (SessionConfig.dataset, the dataset served, its clip)
    let cases = [
        ("", "walk", "humanoid3d_walk"),
        ("walk", "walk", "humanoid3d_walk"),
        ("jog", "jog", "humanoid3d_jog"),
    ];
    let mut samples = Vec::new();
    for (asked, served, clip) in cases {
        let cfg = SessionConfig {
            dataset: asked.into(),
            ..session_config(2, 5)
        };
        let spec = create(&mut c, cfg).await;
        let id = spec.session_id.clone();
        assert_eq!(spec.config.as_ref().unwrap().dataset, served, "{asked:?}");
        assert_eq!(spec.clip_names, vec![clip], "{asked:?}");
        c.reset(ResetRequest {
            session_id: id.clone(),
            env_ids: vec![],
            return_state: false,
        })
        .await
        .unwrap();
        c.step(StepRequest {
            session_id: id.clone(),
            actions: Some(actions(2, 28, |_, _| 0.0)),
            return_state: false,
        })
        .await
        .unwrap();
        let q = c
            .query_reference(QueryReferenceRequest {
                session_id: id.clone(),
                clip: 0,
                times: vec![0.1],
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(q.clip_names, vec![clip], "{asked:?}");
        let s = c
            .sample_reference(SampleReferenceRequest {
                session_id: id.clone(),
                num_samples: 8,
                seed: 9,
                local_only: true,
            })
            .await
            .unwrap()
            .into_inner();
        samples.push(s.local_pairs.unwrap().data);
        c.close_session(CloseSessionRequest { session_id: id })
            .await
            .unwrap();
    }
    // Reference samples come from the session's dataset.
    assert_eq!(samples[0], samples[1], "the default is the first dataset");
    assert_ne!(samples[0], samples[2], "a jog session samples the jog");

    let st = c
        .create_session(CreateSessionRequest {
            config: Some(SessionConfig {
                dataset: "nope".into(),
                ..session_config(2, 5)
            }),
        })
        .await
        .unwrap_err();
    assert_eq!(st.code(), Code::InvalidArgument);
    assert_eq!(
        st.message(),
        "dataset \"nope\" is not served here; datasets: [\"walk\", \"jog\"] (empty = the default)"
    );
    srv.stop().await;
}

#[test]
fn datasets_of_the_same_name_are_refused_naming_both_manifests() {
    let dir = common::tmp_dir("same-name");
    for sub in ["a", "b"] {
        std::fs::create_dir_all(dir.join(sub)).unwrap();
    }
    let a = common::deepmimic_manifest(&dir.join("a"), "walk.yaml", &["humanoid3d_walk"]);
    let b = common::deepmimic_manifest(&dir.join("b"), "walk.yaml", &["humanoid3d_jog"]);
    let cfg = ServerConfig {
        dataset_manifests: vec![a.clone(), b.clone()],
        ..small_config()
    };
    let Err(e) = server::build_state(&cfg) else {
        panic!("two datasets named \"walk\" were accepted");
    };
    for want in [a.display().to_string(), b.display().to_string()] {
        assert!(e.contains(&want), "{want} not in: {e}");
    }
    assert!(e.contains("\"walk\""), "{e}");
}

/// Waits at most `secs` for `f`; a test that would hang fails instead, naming `what`.
async fn bounded<T>(
    secs: u64,
    what: &str,
    f: impl std::future::Future<Output = T>,
) -> Result<T, String> {
    tokio::time::timeout(Duration::from_secs(secs), f)
        .await
        .map_err(|_| format!("{what} did not finish within {secs} s"))
}

/// Runs `body` against a server on a runtime of its own, abandoned (not waited for) when
/// `body` fails: the runtime of a server whose physics pool is stuck would wait forever for its
/// blocking tasks when dropped, and hang the test instead of failing it.
fn on_detached_server(
    cfg: ServerConfig,
    body: impl AsyncFnOnce(&TestServer) -> Result<(), String>,
) {
    let server_rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let client_rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let srv = server_rt.block_on(TestServer::start(cfg));
    let result = client_rt.block_on(async {
        body(&srv).await?;
        bounded(30, "the server's stop", srv.stop()).await
    });
    if let Err(e) = result {
        server_rt.shutdown_background();
        panic!("{e}");
    }
}

fn step_request(id: &str, n: usize, k: usize) -> StepRequest {
    StepRequest {
        session_id: id.into(),
        actions: Some(actions(n, 28, |i, j| {
            ((i * 13 + j * 5 + k) as f32 * 0.1).sin()
        })),
        return_state: false,
    }
}

/// Round `round` of [`concurrent_requests_on_one_session_all_finish`]: a Step of session `id`
/// and, at the same time, a Step, a Reset or a SampleReference of it (by `round`).
async fn concurrent_pair(
    c: &RolloutClient<Channel>,
    id: &str,
    n: usize,
    round: usize,
) -> Result<(), String> {
    let (mut a, mut b) = (c.clone(), c.clone());
    let first = a.step(step_request(id, n, round));
    let kind = ["Step", "Reset", "SampleReference"][round % 3];
    let second = async {
        match round % 3 {
            0 => b.step(step_request(id, n, round + 1)).await.map(|_| ()),
            1 => b
                .reset(ResetRequest {
                    session_id: id.into(),
                    env_ids: vec![],
                    return_state: true,
                })
                .await
                .map(|_| ()),
            _ => b
                .sample_reference(SampleReferenceRequest {
                    session_id: id.into(),
                    num_samples: 512,
                    seed: 0,
                    local_only: false,
                })
                .await
                .map(|_| ()),
        }
    };
    let what = format!("round {round}: Step + {kind}");
    let (r1, r2) = bounded(20, &what, async { tokio::join!(first, second) }).await?;
    r1.map_err(|e| format!("{what}: the Step failed: {e}"))?;
    r2.map_err(|e| format!("{what}: the {kind} failed: {e}"))?;
    Ok(())
}

/// Two requests on one session at once, on a pool of 2 and of 3 threads: a pool thread that
/// held the session inside a step used to pick up the second request's job while it waited
/// for the step's own tasks, and block on the session forever. Every pair must finish (one
/// after the other), and another session keeps working.
#[test]
fn concurrent_requests_on_one_session_all_finish() {
    for threads in [2, 3] {
        let cfg = ServerConfig {
            threads,
            ..small_config()
        };
        on_detached_server(cfg, async |srv: &TestServer| {
            let mut c = srv.client().await;
            let n = 24;
            let id = create(&mut c, session_config(n as u32, 11))
                .await
                .session_id;
            let other = create(&mut c, session_config(2, 12)).await.session_id;
            for sid in [&id, &other] {
                c.reset(ResetRequest {
                    session_id: sid.clone(),
                    env_ids: vec![],
                    return_state: false,
                })
                .await
                .unwrap();
            }
            for round in 0..20 {
                concurrent_pair(&c, &id, n, round)
                    .await
                    .map_err(|e| format!("{threads} threads, {e}"))?;
            }
            let step = c.step(step_request(&other, 2, 0));
            bounded(20, "a step of the other session", step)
                .await?
                .map_err(|e| format!("the other session: {e}"))?;
            Ok(())
        });
    }
}

/// Occupies every thread of `state`'s physics pool until the returned senders are dropped (or
/// 30 s have passed, so that a failing test cannot leave the pool stuck).
fn block_pool(state: &ServerState) -> Vec<std::sync::mpsc::Sender<()>> {
    let threads = state.pool.current_num_threads();
    let (started_tx, started_rx) = std::sync::mpsc::channel::<()>();
    let mut release = Vec::new();
    for _ in 0..threads {
        let (tx, rx) = std::sync::mpsc::channel::<()>();
        let started = started_tx.clone();
        state.pool.spawn(move || {
            let _ = started.send(());
            let _ = rx.recv_timeout(Duration::from_secs(30));
        });
        release.push(tx);
    }
    for _ in 0..threads {
        started_rx
            .recv_timeout(Duration::from_secs(10))
            .expect("every pool thread takes a blocking job");
    }
    release
}

/// Health follows the physics pool: NOT_SERVING while a trivial job cannot run on it within
/// the watchdog's timeout, SERVING again once it can.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_is_not_serving_while_the_physics_pool_is_stuck() {
    use tonic_health::pb::health_check_response::ServingStatus;
    let cfg = ServerConfig {
        watchdog_period: Duration::from_millis(50),
        watchdog_timeout: Duration::from_millis(300),
        ..small_config()
    };
    let (srv, state) = TestServer::start_with_state(cfg).await;
    let channel = Channel::from_shared(format!("http://{}", srv.addr))
        .unwrap()
        .connect()
        .await
        .unwrap();
    let mut health = tonic_health::pb::health_client::HealthClient::new(channel);
    let mut watch = health
        .watch(tonic_health::pb::HealthCheckRequest {
            service: "rollout.v1.Rollout".into(),
        })
        .await
        .unwrap()
        .into_inner();
    let mut next = async || {
        bounded(10, "a health change", watch.message())
            .await
            .unwrap()
            .unwrap()
            .expect("a status")
            .status
    };
    assert_eq!(next().await, ServingStatus::Serving as i32);
    let release = block_pool(&state);
    assert_eq!(next().await, ServingStatus::NotServing as i32);
    let check = health
        .check(tonic_health::pb::HealthCheckRequest { service: "".into() })
        .await
        .unwrap()
        .into_inner();
    assert_eq!(check.status, ServingStatus::NotServing as i32);
    drop(release);
    assert_eq!(next().await, ServingStatus::Serving as i32);
    // An open watch would hold the server's stop for its whole shutdown timeout.
    drop(watch);
    bounded(30, "the server's stop", srv.stop()).await.unwrap();
}

fn f64_tensor(shape: &[usize], value: impl Fn(usize) -> f64) -> Tensor {
    let n: usize = shape.iter().product();
    let mut data = Vec::with_capacity(n * 8);
    for k in 0..n {
        data.extend_from_slice(&value(k).to_le_bytes());
    }
    Tensor {
        dtype: DType::DtypeFloat64 as i32,
        shape: shape.iter().map(|&d| d as i64).collect(),
        data: data.into(),
    }
}

/// QueryDynamics of `n` copies of the humanoid's standing state (nq = 35, nv = 34).
fn dynamics_request(n: usize) -> QueryDynamicsRequest {
    let mut q0 = vec![0.0; 35];
    q0[2] = 1.0;
    q0[3] = 1.0;
    QueryDynamicsRequest {
        model: String::new(),
        q: Some(f64_tensor(&[n, 35], |k| q0[k % 35])),
        qd: Some(f64_tensor(&[n, 34], |_| 0.0)),
        tau: None,
    }
}

/// The numbers of a refusal of `count` items of `per_item` bytes over `limit`: (estimate, the
/// most that fit), as the server computes them (4096 bytes of framing, plus `extra`).
fn size_numbers(count: usize, per_item: usize, extra: usize, limit: usize) -> (usize, usize) {
    (
        count * per_item + 4096 + extra,
        (limit - 4096 - extra) / per_item,
    )
}

fn assert_refused_for_size(st: &tonic::Status, count: usize, per_item: usize, extra: usize) {
    let limit = 4 << 20;
    let (bytes, fit) = size_numbers(count, per_item, extra, limit);
    assert_eq!(st.code(), Code::ResourceExhausted, "{}", st.message());
    for want in [
        format!("would take about {bytes} bytes"),
        format!("message limit of {limit} bytes"),
        format!("at most {fit} "),
    ] {
        assert!(
            st.message().contains(&want),
            "{want:?} not in {}",
            st.message()
        );
    }
}

/// Responses over the message limit are refused from the request alone, before any work: they
/// are refused while every pool thread is busy, and the largest count that fits is served.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn over_size_queries_are_refused_before_any_work() {
    let limit = 4 << 20;
    let cfg = ServerConfig {
        limits: Limits {
            max_message_bytes: limit,
            ..small_config().limits
        },
        ..small_config()
    };
    let (srv, state) = TestServer::start_with_state(cfg).await;
    let mut c = srv.client().await;
    let spec = create(
        &mut c,
        SessionConfig {
            global_window: 64,
            ..session_config(2, 1)
        },
    )
    .await;
    let id = spec.session_id.clone();
    let l = spec.local_features.as_ref().unwrap().shape[0] as usize;
    let g = spec.global_features.as_ref().unwrap().shape[0] as usize;
    let clip_names: usize = spec.clip_names.iter().map(|s| s.len() + 6).sum();
    // Per item: QueryDynamics M, bias, qacc, body_pos (f64); SampleReference a Φ_L pair and a
    // Φ_H window (f32); QueryReference q, qd, body_pos (f64) and Φ_L (f32).
    let per_state = 8 * (34 * 34 + 2 * 34 + 15 * 3);
    let per_sample = 4 * (2 * l + g);
    let per_time = 8 * (35 + 34 + 15 * 3) + 4 * l;
    let fit_states = size_numbers(1, per_state, 0, limit).1;
    let fit_samples = size_numbers(1, per_sample, 0, limit).1;
    let fit_times = size_numbers(1, per_time, clip_names, limit).1;
    let sample = |n: usize| SampleReferenceRequest {
        session_id: id.clone(),
        num_samples: n as u32,
        seed: 3,
        local_only: false,
    };
    let times = |n: usize| QueryReferenceRequest {
        session_id: id.clone(),
        clip: 0,
        times: (0..n).map(|i| i as f64 * 1e-3).collect(),
    };

    let release = block_pool(&state);
    let st = bounded(
        10,
        "QueryDynamics",
        c.query_dynamics(dynamics_request(fit_states + 1)),
    )
    .await
    .unwrap()
    .unwrap_err();
    assert_refused_for_size(&st, fit_states + 1, per_state, 0);
    let st = bounded(
        10,
        "SampleReference",
        c.sample_reference(sample(fit_samples + 1)),
    )
    .await
    .unwrap()
    .unwrap_err();
    assert_refused_for_size(&st, fit_samples + 1, per_sample, 0);
    let st = bounded(
        10,
        "QueryReference",
        c.query_reference(times(fit_times + 1)),
    )
    .await
    .unwrap()
    .unwrap_err();
    assert_refused_for_size(&st, fit_times + 1, per_time, clip_names);
    drop(release);

    // The largest counts that fit are served, and their responses are within the estimate.
    let r = bounded(
        60,
        "QueryDynamics",
        c.query_dynamics(dynamics_request(fit_states)),
    )
    .await
    .unwrap()
    .unwrap()
    .into_inner();
    assert!(prost::Message::encoded_len(&r) <= size_numbers(fit_states, per_state, 0, limit).0);
    let r = bounded(
        60,
        "SampleReference",
        c.sample_reference(sample(fit_samples)),
    )
    .await
    .unwrap()
    .unwrap()
    .into_inner();
    assert!(prost::Message::encoded_len(&r) <= size_numbers(fit_samples, per_sample, 0, limit).0);
    let r = bounded(60, "QueryReference", c.query_reference(times(fit_times)))
        .await
        .unwrap()
        .unwrap()
        .into_inner();
    let bound = size_numbers(fit_times, per_time, clip_names, limit).0;
    assert!(prost::Message::encoded_len(&r) <= bound);
    bounded(30, "the server's stop", srv.stop()).await.unwrap();
}

/// At most `Limits::max_queries_in_flight` queries are computed at once; the others wait for
/// their turn, and all are served.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn queries_in_flight_are_bounded() {
    let cfg = ServerConfig {
        limits: Limits {
            max_queries_in_flight: 1,
            ..small_config().limits
        },
        ..small_config()
    };
    let (srv, state) = TestServer::start_with_state(cfg).await;
    let c = srv.client().await;
    let release = block_pool(&state);
    let queries: Vec<_> = (0..3)
        .map(|_| {
            let mut c = c.clone();
            tokio::spawn(async move { c.query_dynamics(dynamics_request(2)).await })
        })
        .collect();
    let mut seen = (0, 0);
    for _ in 0..200 {
        seen = (state.queries.in_flight(), state.queries.waiting());
        if seen == (1, 2) {
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    assert_eq!(seen, (1, 2), "(in flight, waiting) with the pool blocked");
    drop(release);
    for q in queries {
        bounded(30, "a query", q).await.unwrap().unwrap().unwrap();
    }
    assert_eq!((state.queries.in_flight(), state.queries.waiting()), (0, 0));
    bounded(30, "the server's stop", srv.stop()).await.unwrap();
}

/// A 1 MiB name or session id is refused with INVALID_ARGUMENT and a short message saying its
/// length and the limit (it used to be echoed whole into grpc-message, metadata, and the client
/// got RESOURCE_EXHAUSTED "received metadata size exceeds hard limit" instead).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn over_long_names_and_ids_are_invalid_argument() {
    let srv = TestServer::start(small_config()).await;
    let mut c = srv.client().await;
    let long = "x".repeat(1 << 20);
    let check = |field: &str, st: tonic::Status| {
        assert_eq!(
            st.code(),
            Code::InvalidArgument,
            "{field}: {}",
            st.message()
        );
        let want = format!("{field} is 1048576 bytes long, over the limit of 256 bytes");
        assert!(
            st.message().starts_with(&want),
            "{want:?}: {}",
            st.message()
        );
        assert!(
            st.message().len() < 200,
            "{field}: {} bytes",
            st.message().len()
        );
    };
    for (field, cfg) in [
        (
            "model",
            SessionConfig {
                model: long.clone(),
                ..session_config(1, 0)
            },
        ),
        (
            "dataset",
            SessionConfig {
                dataset: long.clone(),
                ..session_config(1, 0)
            },
        ),
        (
            "contact_allowed_bodies[1]",
            SessionConfig {
                contact_allowed_bodies: vec!["left_foot".into(), long.clone()],
                ..session_config(1, 0)
            },
        ),
    ] {
        let r = c
            .create_session(CreateSessionRequest { config: Some(cfg) })
            .await;
        check(field, r.unwrap_err());
    }
    let mut q = dynamics_request(1);
    q.model = long.clone();
    check("model", c.query_dynamics(q).await.unwrap_err());

    let id = long.clone();
    check(
        "session_id",
        c.step(step_request(&id, 1, 0)).await.unwrap_err(),
    );
    let reset = ResetRequest {
        session_id: id.clone(),
        env_ids: vec![],
        return_state: false,
    };
    check("session_id", c.reset(reset).await.unwrap_err());
    let sample = SampleReferenceRequest {
        session_id: id.clone(),
        num_samples: 1,
        seed: 0,
        local_only: true,
    };
    check("session_id", c.sample_reference(sample).await.unwrap_err());
    let query = QueryReferenceRequest {
        session_id: id.clone(),
        clip: 0,
        times: vec![0.0],
    };
    check("session_id", c.query_reference(query).await.unwrap_err());
    let close = CloseSessionRequest { session_id: id };
    check("session_id", c.close_session(close).await.unwrap_err());
    // A name of the limit's length is only not found.
    let st = c
        .reset(ResetRequest {
            session_id: "y".repeat(256),
            env_ids: vec![],
            return_state: false,
        })
        .await
        .unwrap_err();
    assert_eq!(st.code(), Code::NotFound, "{}", st.message());
    bounded(30, "the server's stop", srv.stop()).await.unwrap();
}

/// A request over the message limit is RESOURCE_EXHAUSTED (not tonic's OUT_OF_RANGE), saying
/// its size and the limit, unary or streamed; the session stays usable.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn requests_over_the_message_limit_are_resource_exhausted() {
    let limit = 1 << 20;
    let cfg = ServerConfig {
        limits: Limits {
            max_message_bytes: limit,
            ..small_config().limits
        },
        ..small_config()
    };
    let srv = TestServer::start(cfg).await;
    let mut c = srv.client().await;
    let id = create(&mut c, session_config(2, 1)).await.session_id;
    reset_all(&mut c, &id).await;
    let big = StepRequest {
        session_id: id.clone(),
        actions: Some(Tensor {
            dtype: DType::DtypeFloat32 as i32,
            shape: vec![2, 28],
            data: vec![0u8; 2 << 20].into(),
        }),
        return_state: false,
    };
    let size = prost::Message::encoded_len(&big);
    let check = |st: tonic::Status| {
        assert_eq!(st.code(), Code::ResourceExhausted, "{}", st.message());
        assert_eq!(
            st.message(),
            format!(
                "the {} request message is {size} bytes, over the server's message limit of \
                 {limit} bytes (--max-message-mib)",
                "Step"
            )
        );
    };
    check(
        bounded(20, "Step", c.step(big.clone()))
            .await
            .unwrap()
            .unwrap_err(),
    );

    // Streamed: the step before it is answered, then the stream ends with the status.
    let (tx, rx) = mpsc::channel::<StepRequest>(4);
    let mut responses = c
        .step_stream(tokio_stream::wrappers::ReceiverStream::new(rx))
        .await
        .unwrap()
        .into_inner();
    tx.send(step_request(&id, 2, 0)).await.unwrap();
    tx.send(big).await.unwrap();
    let first = bounded(20, "the first streamed step", responses.message())
        .await
        .unwrap();
    assert_eq!(first.unwrap().expect("a response").step_count, 1);
    let end = bounded(20, "the stream's end", responses.message())
        .await
        .unwrap();
    let st = end.expect_err("the stream ends with the status");
    assert_eq!(st.code(), Code::ResourceExhausted, "{}", st.message());
    assert!(
        st.message().contains(&format!("limit of {limit} bytes")),
        "{}",
        st.message()
    );
    drop(tx);
    let r = bounded(20, "a step after", c.step(step_request(&id, 2, 1)))
        .await
        .unwrap();
    assert_eq!(r.unwrap().into_inner().step_count, 2);
    bounded(30, "the server's stop", srv.stop()).await.unwrap();
}

/// Reward weights and scales that would make the reward overflow (1e39 is infinite as float32,
/// four weights of 1e308 sum to infinity) are refused, naming the field and the range.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn reward_weights_out_of_range_are_invalid_argument() {
    let srv = TestServer::start(small_config()).await;
    let mut c = srv.client().await;
    let with = |reward: RewardWeights| SessionConfig {
        reward: Some(reward),
        ..session_config(1, 0)
    };
    for (field, range, reward) in [
        (
            "reward.pose",
            "[0, 1e6]",
            RewardWeights {
                pose: Some(1e39),
                ..Default::default()
            },
        ),
        (
            "reward.pose",
            "[0, 1e6]",
            RewardWeights {
                pose: Some(1e308),
                velocity: Some(1e308),
                end_effector: Some(1e308),
                root: Some(1e308),
                ..Default::default()
            },
        ),
        (
            "reward.root_scale",
            "(0, 1e6]",
            RewardWeights {
                root_scale: Some(1e308),
                ..Default::default()
            },
        ),
    ] {
        let st = c
            .create_session(CreateSessionRequest {
                config: Some(with(reward)),
            })
            .await
            .unwrap_err();
        assert_eq!(st.code(), Code::InvalidArgument, "{}", st.message());
        assert!(
            st.message().starts_with(&format!("{field} must be a "))
                && st.message().contains(range),
            "{field} {range}: {}",
            st.message()
        );
    }
    // The largest weights accepted give a finite reward.
    let big = RewardWeights {
        pose: Some(1e6),
        velocity: Some(1e6),
        end_effector: Some(1e6),
        root: Some(1e6),
        ..Default::default()
    };
    let id = create(&mut c, with(big)).await.session_id;
    reset_all(&mut c, &id).await;
    let s = c.step(step_request(&id, 1, 0)).await.unwrap().into_inner();
    assert!(
        f32s(&s.reward).iter().all(|r| r.is_finite()),
        "{:?}",
        f32s(&s.reward)
    );
    bounded(30, "the server's stop", srv.stop()).await.unwrap();
}

/// RewardWeights fields have presence: unset fields take the server's defaults, set ones
/// (0 included) are used, and the spec echoes all eight values in force. A session with only
/// `pose` set to its default steps exactly like one with no reward message at all.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unset_reward_weights_take_the_server_defaults() {
    let srv = TestServer::start(small_config()).await;
    let mut c = srv.client().await;
    let with = |reward: Option<RewardWeights>| SessionConfig {
        reward,
        ..session_config(2, 5)
    };
    let defaults = server::reward::RewardParams::default().to_proto();
    let plain = create(&mut c, with(None)).await;
    assert_eq!(plain.config.as_ref().unwrap().reward, Some(defaults));
    let only_pose = RewardWeights {
        pose: Some(0.5),
        ..Default::default()
    };
    let same = create(&mut c, with(Some(only_pose))).await;
    assert_eq!(same.config.as_ref().unwrap().reward, Some(defaults));
    let pose_off = RewardWeights {
        pose: Some(0.0),
        root_scale: Some(0.0), // 0 = the default scale
        ..Default::default()
    };
    let off = create(&mut c, with(Some(pose_off))).await;
    let echoed = off.config.as_ref().unwrap().reward.unwrap();
    assert_eq!(
        echoed,
        RewardWeights {
            pose: Some(0.0),
            ..defaults
        }
    );
    let mut rewards = Vec::new();
    for spec in [&plain, &same, &off] {
        reset_all(&mut c, &spec.session_id).await;
        let r = c.step(step_request(&spec.session_id, 2, 0)).await.unwrap();
        rewards.push(f32s(&r.into_inner().reward));
    }
    assert_eq!(rewards[0], rewards[1]);
    // Without the pose component (weight 0.5 of a reward in (0, 1]) the reward is lower.
    assert!(
        rewards[2].iter().zip(&rewards[0]).all(|(off, on)| off < on),
        "{rewards:?}"
    );
    bounded(30, "the server's stop", srv.stop()).await.unwrap();
}

/// QueryDynamics of a state whose qd is 1e300 (a bias of qd² overflows) or whose tau is 1e308
/// (qacc = M⁻¹ tau overflows) used to answer OK with inf/NaN: it is refused with
/// INVALID_ARGUMENT naming the state, the output and the inputs' magnitudes.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn non_finite_dynamics_are_invalid_argument() {
    let srv = TestServer::start(small_config()).await;
    let mut c = srv.client().await;
    for (input, value, output) in [("qd", 1e300, "bias"), ("tau", 1e308, "qacc")] {
        let mut req = dynamics_request(3);
        // State 1's row of `input` is `value`; states 0 and 2 are ordinary.
        let row = |i: usize| if i / 34 == 1 { value } else { 0.0 };
        match input {
            "qd" => req.qd = Some(f64_tensor(&[3, 34], row)),
            _ => req.tau = Some(f64_tensor(&[3, 34], row)),
        }
        let st = c.query_dynamics(req).await.unwrap_err();
        let msg = st.message();
        assert_eq!(st.code(), Code::InvalidArgument, "{input}: {msg}");
        assert!(
            msg.starts_with(&format!("state 1: {output} is not finite")),
            "{input}: {msg}"
        );
        assert!(
            msg.contains(&format!("|{input}| <= {value:e}")),
            "{input}: {msg}"
        );
    }
    // Ordinary states are answered as before.
    let r = c
        .query_dynamics(dynamics_request(3))
        .await
        .unwrap()
        .into_inner();
    assert_eq!(shape(&r.mass_matrix), vec![3, 34, 34]);
    bounded(30, "the server's stop", srv.stop()).await.unwrap();
}

/// A Step of session `id` (of `n` envs) in flight on `c`, as a task.
fn step_in_flight(
    c: &RolloutClient<Channel>,
    id: &str,
    n: usize,
) -> JoinHandle<Result<tonic::Response<StepResponse>, tonic::Status>> {
    let mut c = c.clone();
    let req = step_request(id, n, 0);
    tokio::spawn(async move { c.step(req).await })
}

/// A new connection's GetServerInfo: an error, at once (a refused connection or UNAVAILABLE).
async fn new_connection_is_refused(addr: SocketAddr, what: &str) {
    let attempt = async {
        let mut c = RolloutClient::connect(format!("http://{addr}")).await?;
        c.get_server_info(GetServerInfoRequest {})
            .await
            .map_err(|st| st.into())
            .map(|_| ())
    };
    let r: Result<(), Box<dyn std::error::Error>> =
        bounded(3, what, attempt).await.expect("an answer at once");
    let e = r.expect_err("a new connection during the drain is not served");
    if let Some(st) = e.downcast_ref::<tonic::Status>() {
        assert_eq!(st.code(), Code::Unavailable, "{what}: {}", st.message());
    }
}

/// During the drain after the shutdown signal new work is refused at once (UNAVAILABLE, then
/// refused connections once the listener is closed), health is NOT_SERVING, and the request in
/// flight is served; then the server stops.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_drain_refuses_new_work_at_once_and_serves_what_is_in_flight() {
    use tonic_health::pb::health_check_response::ServingStatus;
    let cfg = ServerConfig {
        drain_delay: Duration::from_millis(500),
        shutdown_timeout: Duration::from_secs(20),
        ..small_config()
    };
    let (srv, state) = TestServer::start_with_state(cfg).await;
    let mut c = srv.client().await;
    let id = create(&mut c, session_config(2, 1)).await.session_id;
    reset_all(&mut c, &id).await;
    let release = block_pool(&state);
    let in_flight = step_in_flight(&c, &id, 2);
    tokio::time::sleep(Duration::from_millis(100)).await;
    srv.signal().await;
    tokio::time::sleep(Duration::from_millis(100)).await;

    // In the drain delay: the connection is open, but new work is refused.
    let st = bounded(
        3,
        "CreateSession",
        c.create_session(CreateSessionRequest {
            config: Some(session_config(1, 0)),
        }),
    )
    .await
    .unwrap()
    .unwrap_err();
    assert_eq!(st.code(), Code::Unavailable, "{}", st.message());
    assert!(st.message().contains("shutting down"), "{}", st.message());
    let st = bounded(3, "a step", c.step(step_request(&id, 2, 1)))
        .await
        .unwrap()
        .unwrap_err();
    assert_eq!(st.code(), Code::Unavailable, "{}", st.message());
    let channel = Channel::from_shared(format!("http://{}", srv.addr))
        .unwrap()
        .connect()
        .await
        .unwrap();
    let mut health = tonic_health::pb::health_client::HealthClient::new(channel);
    let check = health.check(tonic_health::pb::HealthCheckRequest {
        service: "rollout.v1.Rollout".into(),
    });
    let r = bounded(3, "a health check", check).await.unwrap().unwrap();
    assert_eq!(r.into_inner().status, ServingStatus::NotServing as i32);
    drop(health);

    // After the drain delay the listener is closed: new connections are refused at once.
    tokio::time::sleep(Duration::from_millis(600)).await;
    new_connection_is_refused(srv.addr, "a new connection after the drain delay").await;

    // The step in flight is served, then the server stops.
    drop(release);
    let r = bounded(20, "the step in flight", in_flight)
        .await
        .unwrap()
        .unwrap();
    assert_eq!(r.unwrap().into_inner().step_count, 1);
    drop(c);
    srv.stopped(20).await;
}

/// A second signal ends the drain at once, requests still in flight or not.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_signal_ends_the_drain() {
    let cfg = ServerConfig {
        drain_delay: Duration::from_millis(10),
        shutdown_timeout: Duration::from_secs(60),
        ..small_config()
    };
    let (srv, state) = TestServer::start_with_state(cfg).await;
    let mut c = srv.client().await;
    let id = create(&mut c, session_config(2, 1)).await.session_id;
    reset_all(&mut c, &id).await;
    let release = block_pool(&state);
    let in_flight = step_in_flight(&c, &id, 2);
    tokio::time::sleep(Duration::from_millis(100)).await;
    srv.signal().await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    assert!(
        !in_flight.is_finished(),
        "the step waits for the blocked pool"
    );
    srv.signal().await;
    // Before the second signal counted, this waited for the shutdown timeout (60 s).
    srv.stopped(3).await;
    drop(release);
    let _ = bounded(20, "the dropped step", in_flight).await;
}
