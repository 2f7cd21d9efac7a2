//! The gRPC front end: request validation, the physics pool hand-off, streaming.
//!
//! Every handler validates its request and answers with a status whose message says what was
//! wrong ([`ApiError`]). CPU work (session creation, Reset, Step, sampling, queries) runs on
//! the server's rayon pool, entered from `spawn_blocking`, so the async runtime's workers only
//! move bytes.
//!
//! Requests on one session at once (two Steps, a Step and a Reset or a SampleReference, …) are
//! served one after the other, in the order they came, never refused: a request first waits
//! for its session on the async runtime ([`ServerState::with_session`], holding no thread) and
//! only then enters the pool, so no pool thread ever waits for a session (which could deadlock
//! the pool; see [`crate::registry`]). Each result is the one the requests would get one after
//! the other in that order.

use crate::config;
use crate::env::EnvShared;
use crate::error::{check_name, echo, ApiError};
use crate::pb::rollout_server::Rollout;
use crate::pb::*;
use crate::reference::Dataset;
use crate::registry::{check_session_id, Registry, Slot};
use crate::session::{
    build_spec, clip_names_bytes, query_reference_bytes, response_bytes, sample_bytes, Session,
};
use crate::size::FRAME_BYTES;
use crate::tensor::decode_f64;
use sim::Model;
use std::collections::HashSet;
use std::pin::Pin;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use tokio::sync::{mpsc, OwnedSemaphorePermit, Semaphore};
use tokio_stream::wrappers::ReceiverStream;
use tokio_stream::Stream;
use tonic::{Request, Response, Status, Streaming};
use tracing::{debug, info, warn};

/// Version string of GetServerInfo.
pub const VERSION: &str = concat!(
    "rollout-server ",
    env!("CARGO_PKG_VERSION"),
    " (rollout.v1)"
);

/// What every request can see.
pub struct ServerState {
    /// The model's name as clients see it in `ServerInfo` and name it in `SessionConfig`.
    pub model_name: String,
    /// The one model every session's envs share.
    pub model: Arc<Model>,
    /// The served datasets, at least one, with distinct names; the first is the default.
    pub datasets: Vec<Arc<Dataset>>,
    /// The open sessions and the limits on them.
    pub registry: Registry,
    /// The physics thread pool (never the async runtime's workers).
    pub pool: Arc<rayon::ThreadPool>,
    /// The large queries in flight (SampleReference, QueryDynamics, QueryReference).
    pub queries: QueryGate,
    /// True from the shutdown signal on: new requests are refused (UNAVAILABLE).
    pub drain: tokio::sync::watch::Sender<bool>,
}

/// Bounds the large queries computed at once (`Limits::max_queries_in_flight`): a query takes
/// a permit before its work starts and gives it back when its response is built; the others
/// wait for one, in order, on the async runtime.
pub struct QueryGate {
    permits: Arc<Semaphore>,
    max: usize,
    waiting: AtomicUsize,
}

/// Counts a query waiting at the gate while it lives (also when the wait is cancelled).
struct Waiting<'a>(&'a AtomicUsize);

impl Drop for Waiting<'_> {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::Relaxed);
    }
}

impl QueryGate {
    /// A gate letting `max` queries through at once.
    pub fn new(max: usize) -> Self {
        QueryGate {
            permits: Arc::new(Semaphore::new(max)),
            max,
            waiting: AtomicUsize::new(0),
        }
    }

    /// Waits for a permit; the query's work holds it until the work is done.
    pub async fn enter(&self) -> Result<OwnedSemaphorePermit, ApiError> {
        self.waiting.fetch_add(1, Ordering::Relaxed);
        let _waiting = Waiting(&self.waiting);
        self.permits
            .clone()
            .acquire_owned()
            .await
            .map_err(|_| ApiError::unavailable("the server is shutting down"))
    }

    /// Queries holding a permit now.
    pub fn in_flight(&self) -> usize {
        self.max - self.permits.available_permits()
    }

    /// Queries waiting for a permit now.
    pub fn waiting(&self) -> usize {
        self.waiting.load(Ordering::Relaxed)
    }
}

impl ServerState {
    /// The default dataset (the first served): that of sessions whose config names none.
    pub fn default_dataset(&self) -> &Arc<Dataset> {
        &self.datasets[0]
    }

    /// The served dataset named `name`, if any.
    pub fn dataset(&self, name: &str) -> Option<&Arc<Dataset>> {
        self.datasets.iter().find(|d| d.name == name)
    }

    /// Names of the served datasets, the default first.
    pub fn dataset_names(&self) -> Vec<String> {
        self.datasets.iter().map(|d| d.name.clone()).collect()
    }

    /// Refuses new requests from the shutdown signal on, with UNAVAILABLE.
    pub fn admit(&self) -> Result<(), Status> {
        if *self.drain.borrow() {
            return Err(shutting_down().into_status());
        }
        Ok(())
    }

    /// Refuses a model name other than the served model's (empty = the served model).
    pub fn check_model(&self, name: &str) -> Result<(), ApiError> {
        if name.is_empty() || name == self.model_name {
            return Ok(());
        }
        Err(ApiError::invalid(format!(
            "model \"{}\" is not served here; models: [\"{}\"] (empty = the default)",
            echo(name),
            self.model_name
        )))
    }

    /// The dataset a session config asks for: `name`, or the default when empty.
    pub fn session_dataset(&self, name: &str) -> Result<&Arc<Dataset>, ApiError> {
        if name.is_empty() {
            return Ok(self.default_dataset());
        }
        self.dataset(name).ok_or_else(|| {
            let names: Vec<String> = self
                .datasets
                .iter()
                .map(|d| format!("\"{}\"", d.name))
                .collect();
            ApiError::invalid(format!(
                "dataset \"{}\" is not served here; datasets: [{}] (empty = the default)",
                echo(name),
                names.join(", ")
            ))
        })
    }

    /// Runs `f` on the physics pool (from a blocking thread, never on a runtime worker).
    pub async fn physics<T, F>(&self, f: F) -> Result<T, ApiError>
    where
        T: Send + 'static,
        F: FnOnce() -> Result<T, ApiError> + Send + 'static,
    {
        let pool = self.pool.clone();
        tokio::task::spawn_blocking(move || pool.install(f))
            .await
            .map_err(|e| ApiError::internal(format!("the physics task failed: {e}")))?
    }

    /// Runs `f` on the session of `slot` on the physics pool, once no other request holds
    /// that session. The session is locked here, on the async runtime, before the job enters
    /// the pool, so no pool thread ever waits for a session (see [`crate::registry`]).
    pub async fn with_session<T, F>(&self, slot: &Arc<Slot>, f: F) -> Result<T, ApiError>
    where
        T: Send + 'static,
        F: FnOnce(&mut Session) -> Result<T, ApiError> + Send + 'static,
    {
        let mut session = slot.lock().await?;
        self.physics(move || f(&mut session)).await
    }
}

/// The `rollout.v1.Rollout` gRPC service: validates requests and hands their work to the
/// physics pool.
#[derive(Clone)]
pub struct RolloutService {
    /// What the handlers share.
    pub state: Arc<ServerState>,
}

impl RolloutService {
    /// The service over `state`.
    pub fn new(state: Arc<ServerState>) -> Self {
        RolloutService { state }
    }

    fn info(&self) -> ServerInfo {
        let s = &self.state;
        let l = &s.registry.limits;
        ServerInfo {
            version: VERSION.into(),
            models: vec![s.model_name.clone()],
            datasets: s.dataset_names(),
            max_envs_per_session: l.max_envs_per_session,
            max_sessions: l.max_sessions,
            max_message_bytes: l.max_message_bytes as u64,
            threads: s.pool.current_num_threads() as u32,
            idle_timeout_s: l.idle_timeout.as_secs_f64(),
            max_total_envs: l.max_total_envs,
            max_samples_per_request: l.max_samples_per_request,
            active_sessions: s.registry.len() as u32,
        }
    }

    async fn create(&self, req: CreateSessionRequest) -> Result<CreateSessionResponse, ApiError> {
        let st = &self.state;
        let cfg = req.config.unwrap_or_default();
        check_names(&cfg)?;
        st.check_model(&cfg.model)?;
        let dataset = st.session_dataset(&cfg.dataset)?.clone();
        let limits = &st.registry.limits;
        let (env_cfg, mut filled) =
            config::resolve(&cfg, &st.model, &dataset, limits.max_envs_per_session)?;
        filled.model = st.model_name.clone();
        filled.dataset = dataset.name.clone();
        let reservation = st.registry.reserve(env_cfg.num_envs)?;

        let model = if (st.model.opt.timestep - env_cfg.physics_dt).abs() > 1e-12 {
            let mut m = (*st.model).clone();
            m.opt.timestep = env_cfg.physics_dt;
            Arc::new(m)
        } else {
            st.model.clone()
        };
        let shared = Arc::new(EnvShared::new(model, dataset, env_cfg).map_err(ApiError::internal)?);
        let bytes = response_bytes(&shared, shared.cfg.num_envs);
        if bytes > limits.max_message_bytes as u64 {
            return Err(ApiError::exhausted(format!(
                "a step response of this session would take about {bytes} bytes, over the \
                 server's message limit of {} bytes; use fewer envs or reference frames",
                limits.max_message_bytes
            )));
        }
        let id = st.registry.new_id();
        let spec = build_spec(&id, &shared, filled, bytes);
        let spec_out = spec.clone();
        let sid = id.clone();
        let session = st
            .physics(move || Ok(Session::new(sid, shared, spec)))
            .await?;
        let n = session.envs.len();
        st.registry.insert(reservation, session);
        info!(session = %id, num_envs = n, obs_dim = spec_out.observation.as_ref().map(|o| o.shape[0]).unwrap_or(0), "session created");
        Ok(CreateSessionResponse {
            spec: Some(spec_out),
        })
    }

    async fn reset_impl(&self, req: ResetRequest) -> Result<StepResponse, ApiError> {
        let slot = self.state.registry.get(&req.session_id)?;
        self.state
            .with_session(&slot, move |session| {
                session.reset(&req.env_ids, req.return_state)
            })
            .await
    }

    /// One Step, shared by the unary and the streaming call.
    pub async fn step_impl(&self, req: StepRequest) -> Result<StepResponse, ApiError> {
        let slot = self.state.registry.get(&req.session_id)?;
        self.state
            .with_session(&slot, move |session| {
                let n = session.envs.len();
                let nu = session.shared.actions.dim();
                let actions = decode_f64(req.actions.as_ref(), "actions", &[n, nu])?;
                let start = std::time::Instant::now();
                let r = session.step(&actions, req.return_state);
                debug!(
                    session = %session.id,
                    envs = n,
                    step = session.step_count,
                    physics_ms = start.elapsed().as_secs_f64() * 1e3,
                    "step"
                );
                r
            })
            .await
    }

    async fn sample_impl(
        &self,
        req: SampleReferenceRequest,
    ) -> Result<SampleReferenceResponse, ApiError> {
        let max = self.state.registry.limits.max_samples_per_request;
        if req.num_samples == 0 {
            return Err(ApiError::invalid("num_samples must be at least 1, got 0"));
        }
        if req.num_samples > max {
            return Err(ApiError::exhausted(format!(
                "num_samples = {} is over the limit of {max} per request",
                req.num_samples
            )));
        }
        let slot = self.state.registry.get(&req.session_id)?;
        crate::size::check(
            "SampleReference",
            "samples",
            req.num_samples as usize,
            sample_bytes(&slot.shared, req.local_only),
            FRAME_BYTES,
            self.state.registry.limits.max_message_bytes,
        )?;
        let permit = self.state.queries.enter().await?;
        self.state
            .with_session(&slot, move |session| {
                let _permit = permit;
                Ok(session.sample_reference(req.num_samples as usize, req.seed, req.local_only))
            })
            .await
    }

    async fn query_reference_impl(
        &self,
        req: QueryReferenceRequest,
    ) -> Result<QueryReferenceResponse, ApiError> {
        let max = self.state.registry.limits.max_samples_per_request as usize;
        if req.times.len() > max {
            return Err(ApiError::exhausted(format!(
                "times holds {} values, over the limit of {max} per request",
                req.times.len()
            )));
        }
        if let Some(i) = req.times.iter().position(|t| !t.is_finite()) {
            return Err(ApiError::invalid(format!(
                "times[{i}] = {} is not finite",
                req.times[i]
            )));
        }
        let slot = self.state.registry.get(&req.session_id)?;
        crate::size::check(
            "QueryReference",
            "times",
            req.times.len(),
            query_reference_bytes(&slot.shared),
            FRAME_BYTES + clip_names_bytes(&slot.shared),
            self.state.registry.limits.max_message_bytes,
        )?;
        let permit = self.state.queries.enter().await?;
        self.state
            .with_session(&slot, move |session| {
                let _permit = permit;
                let nc = session.shared.dataset.num_clips();
                if req.clip as usize >= nc {
                    return Err(ApiError::invalid(format!(
                        "clip {} does not exist; the session's dataset has {nc} clips",
                        req.clip
                    )));
                }
                Ok(session.query_reference(req.clip as usize, &req.times))
            })
            .await
    }

    async fn query_dynamics_impl(
        &self,
        req: QueryDynamicsRequest,
    ) -> Result<QueryDynamicsResponse, ApiError> {
        let st = &self.state;
        check_name("model", &req.model)?;
        st.check_model(&req.model)?;
        let model = st.model.clone();
        let limits = &st.registry.limits;
        let max = limits.max_samples_per_request as usize;
        let n = crate::dynamics::count(&req, &model, max)?;
        crate::size::check(
            "QueryDynamics",
            "states",
            n,
            crate::dynamics::response_bytes_per_state(&model),
            FRAME_BYTES,
            limits.max_message_bytes,
        )?;
        let permit = st.queries.enter().await?;
        st.physics(move || {
            let _permit = permit;
            let s = crate::dynamics::decode(&req, &model, max)?;
            crate::dynamics::compute(&model, s.n, &s.q, &s.qd, &s.tau)
        })
        .await
    }
}

/// The refusal of new work during the drain.
fn shutting_down() -> ApiError {
    ApiError::unavailable(
        "the server is shutting down and takes no new requests; retry on another server",
    )
}

/// Refuses over-long names in a session config (before any of them is echoed).
fn check_names(cfg: &SessionConfig) -> Result<(), ApiError> {
    check_name("model", &cfg.model)?;
    check_name("dataset", &cfg.dataset)?;
    for (i, name) in cfg.contact_allowed_bodies.iter().enumerate() {
        check_name(&format!("contact_allowed_bodies[{i}]"), name)?;
    }
    Ok(())
}

fn status<T>(r: Result<T, ApiError>) -> Result<Response<T>, Status> {
    r.map(Response::new).map_err(ApiError::into_status)
}

type StepStream = Pin<Box<dyn Stream<Item = Result<StepResponse, Status>> + Send + 'static>>;

#[tonic::async_trait]
impl Rollout for RolloutService {
    async fn get_server_info(
        &self,
        _req: Request<GetServerInfoRequest>,
    ) -> Result<Response<ServerInfo>, Status> {
        self.state.admit()?;
        Ok(Response::new(self.info()))
    }

    async fn create_session(
        &self,
        req: Request<CreateSessionRequest>,
    ) -> Result<Response<CreateSessionResponse>, Status> {
        self.state.admit()?;
        let r = self.create(req.into_inner()).await;
        if let Err(e) = &r {
            info!(code = ?e.code, error = %e.message, "create_session rejected");
        }
        status(r)
    }

    async fn close_session(
        &self,
        req: Request<CloseSessionRequest>,
    ) -> Result<Response<CloseSessionResponse>, Status> {
        self.state.admit()?;
        let id = req.into_inner().session_id;
        check_session_id(&id).map_err(ApiError::into_status)?;
        if self.state.registry.remove(&id) {
            info!(session = %id, "session closed");
            Ok(Response::new(CloseSessionResponse {}))
        } else {
            Err(ApiError::not_found(format!("no session \"{id}\" to close")).into_status())
        }
    }

    async fn reset(&self, req: Request<ResetRequest>) -> Result<Response<StepResponse>, Status> {
        self.state.admit()?;
        status(self.reset_impl(req.into_inner()).await)
    }

    async fn step(&self, req: Request<StepRequest>) -> Result<Response<StepResponse>, Status> {
        self.state.admit()?;
        status(self.step_impl(req.into_inner()).await)
    }

    type StepStreamStream = StepStream;

    /// One response per request, in order. A request that fails ends the stream with its
    /// status (the session stays). A client that goes away (cancel, reset, broken connection)
    /// frees every session this stream stepped.
    async fn step_stream(
        &self,
        req: Request<Streaming<StepRequest>>,
    ) -> Result<Response<Self::StepStreamStream>, Status> {
        self.state.admit()?;
        let mut inbound = req.into_inner();
        let (tx, rx) = mpsc::channel::<Result<StepResponse, Status>>(2);
        let svc = self.clone();
        let mut drain = self.state.drain.subscribe();
        tokio::spawn(async move {
            let mut used: HashSet<String> = HashSet::new();
            let mut disconnected = false;
            loop {
                let next = tokio::select! {
                    m = inbound.message() => m,
                    // The response stream was dropped: the client went away.
                    _ = tx.closed() => {
                        disconnected = true;
                        break;
                    }
                    // The shutdown: no new steps; the client is told, its sessions stay.
                    _ = async { drain.wait_for(|d| *d).await.is_ok() } => {
                        let _ = tx.send(Err(shutting_down().into_status())).await;
                        break;
                    }
                };
                match next {
                    Ok(Some(request)) => {
                        used.insert(request.session_id.clone());
                        let result = svc.step_impl(request).await.map_err(ApiError::into_status);
                        let failed = result.is_err();
                        if tx.send(result).await.is_err() {
                            disconnected = true;
                            break;
                        }
                        if failed {
                            break;
                        }
                    }
                    Ok(None) => {
                        debug!("step stream: the client ended its requests");
                        break;
                    }
                    // A request over the message limit (crate::limit): the client is still
                    // there and gets the status; its sessions stay.
                    Err(e) if e.code() == tonic::Code::ResourceExhausted => {
                        let _ = tx.send(Err(e)).await;
                        break;
                    }
                    Err(e) => {
                        debug!(error = %e, "step stream: inbound error");
                        disconnected = true;
                        break;
                    }
                }
            }
            if disconnected {
                for id in used {
                    if svc.state.registry.remove(&id) {
                        warn!(session = %id, "client disconnected mid-stream; session freed");
                    }
                }
            }
        });
        Ok(Response::new(Box::pin(ReceiverStream::new(rx))))
    }

    async fn sample_reference(
        &self,
        req: Request<SampleReferenceRequest>,
    ) -> Result<Response<SampleReferenceResponse>, Status> {
        self.state.admit()?;
        status(self.sample_impl(req.into_inner()).await)
    }

    async fn query_dynamics(
        &self,
        req: Request<QueryDynamicsRequest>,
    ) -> Result<Response<QueryDynamicsResponse>, Status> {
        self.state.admit()?;
        status(self.query_dynamics_impl(req.into_inner()).await)
    }

    async fn query_reference(
        &self,
        req: Request<QueryReferenceRequest>,
    ) -> Result<Response<QueryReferenceResponse>, Status> {
        self.state.admit()?;
        status(self.query_reference_impl(req.into_inner()).await)
    }
}
