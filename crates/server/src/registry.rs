//! The session registry: ids → sessions, limits on sessions and envs, idle expiry.
//!
//! Each session sits behind its own mutex, so sessions never wait for each other; a request on
//! one session waits only for requests on the same session, in the order they came. The mutex
//! is an async one ([`tokio::sync::Mutex`]): a request waits for its session on the async
//! runtime, holding no thread, and only the request holding the session runs on the physics
//! pool. (A pool thread that waited for a session could deadlock the pool: the thread holding
//! the session waits inside its step for the step's own pool tasks, and while it waits rayon
//! may hand it, or the pool's other threads, the second request's job.) A session whose mutex is
//! held (a step in flight) is never expired.

use crate::env::EnvShared;
use crate::error::{check_name, ApiError};
use crate::session::Session;
use std::collections::HashMap;
use std::ops::{Deref, DerefMut};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// Refuses an empty or over-long session id (INVALID_ARGUMENT).
pub fn check_session_id(id: &str) -> Result<(), ApiError> {
    if id.is_empty() {
        return Err(ApiError::invalid("session_id is empty"));
    }
    check_name("session_id", id)
}

/// Server-wide limits.
#[derive(Clone, Debug)]
pub struct Limits {
    /// Most envs one session may have.
    pub max_envs_per_session: u32,
    /// Most sessions open at once.
    pub max_sessions: u32,
    /// Most envs over all open sessions.
    pub max_total_envs: u32,
    /// Sessions unused for this long are closed.
    pub idle_timeout: Duration,
    /// Largest request or response message (bytes).
    pub max_message_bytes: usize,
    /// Largest batch of SampleReference, QueryDynamics and QueryReference.
    pub max_samples_per_request: u32,
    /// Most of those queries computed at once; others wait for their turn. Each response is at
    /// most `max_message_bytes`, so this bounds the memory of the queries in flight.
    pub max_queries_in_flight: u32,
}

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_envs_per_session: 4096,
            max_sessions: 16,
            max_total_envs: 16384,
            idle_timeout: Duration::from_secs(300),
            max_message_bytes: 128 << 20,
            max_samples_per_request: 65536,
            max_queries_in_flight: 2,
        }
    }
}

/// One registered session.
pub struct Slot {
    /// The session's id (what clients name it by).
    pub id: String,
    /// Its number of envs (counted against [`Limits::max_total_envs`]).
    pub num_envs: usize,
    /// The session's read-only part (model, dataset, layouts, config), readable without
    /// waiting for the session: for checks done before a request's work.
    pub shared: Arc<EnvShared>,
    session: Arc<tokio::sync::Mutex<Session>>,
    /// An operation on the session panicked: its state may be half updated.
    failed: AtomicBool,
    /// Milliseconds since the registry's start at the last use.
    last_used_ms: AtomicU64,
}

impl Slot {
    /// Waits for the session's turn (on the async runtime, holding no thread); a session whose
    /// earlier operation panicked is reported, not used.
    pub async fn lock(self: &Arc<Self>) -> Result<SessionGuard, ApiError> {
        let guard = self.session.clone().lock_owned().await;
        if self.failed.load(Ordering::Acquire) {
            return Err(ApiError::internal(format!(
                "session {} failed in an earlier request and cannot be used; close it",
                self.id
            )));
        }
        Ok(SessionGuard {
            guard,
            slot: self.clone(),
        })
    }

    /// True while a request holds the session.
    fn in_use(&self) -> bool {
        self.session.try_lock().is_err()
    }
}

/// A locked session, movable to the thread that runs its operation. Dropped while that thread
/// panics, it marks the session failed before it lets the next request in.
pub struct SessionGuard {
    guard: tokio::sync::OwnedMutexGuard<Session>,
    slot: Arc<Slot>,
}

impl Deref for SessionGuard {
    type Target = Session;
    fn deref(&self) -> &Session {
        &self.guard
    }
}

impl DerefMut for SessionGuard {
    fn deref_mut(&mut self) -> &mut Session {
        &mut self.guard
    }
}

impl Drop for SessionGuard {
    fn drop(&mut self) {
        // Runs before `guard` is dropped (fields drop after this body), so no request can see
        // the session between a panic and the flag.
        if std::thread::panicking() {
            self.slot.failed.store(true, Ordering::Release);
        }
    }
}

struct Inner {
    sessions: HashMap<String, Arc<Slot>>,
    /// Sessions and envs reserved by creations in progress.
    reserved_sessions: usize,
    reserved_envs: usize,
}

impl Inner {
    fn total_envs(&self) -> usize {
        self.sessions.values().map(|s| s.num_envs).sum::<usize>() + self.reserved_envs
    }
}

/// The open sessions by id, with the limits on them and the reservations of sessions being
/// created; shared by the service's handlers.
pub struct Registry {
    inner: Mutex<Inner>,
    start: Instant,
    counter: AtomicU64,
    /// The limits it enforces.
    pub limits: Limits,
}

/// A reservation of room for one session; released on drop unless it was used.
pub struct Reservation<'a> {
    registry: &'a Registry,
    num_envs: usize,
    used: bool,
}

impl Drop for Reservation<'_> {
    fn drop(&mut self) {
        if !self.used {
            let mut inner = self.registry.inner();
            inner.reserved_sessions -= 1;
            inner.reserved_envs -= self.num_envs;
        }
    }
}

impl Registry {
    /// An empty registry enforcing `limits`.
    pub fn new(limits: Limits) -> Self {
        Registry {
            inner: Mutex::new(Inner {
                sessions: HashMap::new(),
                reserved_sessions: 0,
                reserved_envs: 0,
            }),
            start: Instant::now(),
            counter: AtomicU64::new(0),
            limits,
        }
    }

    fn inner(&self) -> MutexGuard<'_, Inner> {
        // The registry's critical sections cannot panic; recover the map if one ever did.
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn now_ms(&self) -> u64 {
        self.start.elapsed().as_millis() as u64
    }

    /// A new session id: unique in this process and unpredictable enough for a client not to
    /// guess another's by accident.
    pub fn new_id(&self) -> String {
        let n = self.counter.fetch_add(1, Ordering::Relaxed) + 1;
        let salt = crate::rng::mix(
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_nanos() as u64)
                .unwrap_or(0)
                ^ n.rotate_left(32),
        );
        format!("s{n}-{salt:016x}")
    }

    /// Reserves room for a session of `num_envs` envs, or says which limit is in the way.
    pub fn reserve(&self, num_envs: usize) -> Result<Reservation<'_>, ApiError> {
        let mut inner = self.inner();
        let sessions = inner.sessions.len() + inner.reserved_sessions;
        if sessions >= self.limits.max_sessions as usize {
            return Err(ApiError::exhausted(format!(
                "this server already holds {sessions} sessions, its limit; close one first"
            )));
        }
        let total = inner.total_envs();
        if total + num_envs > self.limits.max_total_envs as usize {
            return Err(ApiError::exhausted(format!(
                "a session of {num_envs} envs would bring this server to {} envs, over its \
                 limit of {} (now {total})",
                total + num_envs,
                self.limits.max_total_envs
            )));
        }
        inner.reserved_sessions += 1;
        inner.reserved_envs += num_envs;
        Ok(Reservation {
            registry: self,
            num_envs,
            used: false,
        })
    }

    /// Registers a session built under `reservation`.
    pub fn insert(&self, mut reservation: Reservation<'_>, session: Session) -> Arc<Slot> {
        let slot = Arc::new(Slot {
            id: session.id.clone(),
            num_envs: session.envs.len(),
            shared: session.shared.clone(),
            session: Arc::new(tokio::sync::Mutex::new(session)),
            failed: AtomicBool::new(false),
            last_used_ms: AtomicU64::new(self.now_ms()),
        });
        let mut inner = self.inner();
        inner.reserved_sessions -= 1;
        inner.reserved_envs -= reservation.num_envs;
        reservation.used = true;
        inner.sessions.insert(slot.id.clone(), slot.clone());
        slot
    }

    /// The session `id`, marked as used now.
    pub fn get(&self, id: &str) -> Result<Arc<Slot>, ApiError> {
        check_session_id(id)?;
        let slot = self.inner().sessions.get(id).cloned().ok_or_else(|| {
            ApiError::not_found(format!(
                "no session \"{id}\" (never created, closed, expired after {} s idle, or its \
                 stream disconnected)",
                self.limits.idle_timeout.as_secs_f64()
            ))
        })?;
        self.touch(&slot);
        Ok(slot)
    }

    /// Marks `slot` as used now (restarts its idle time, [`Limits::idle_timeout`]).
    pub fn touch(&self, slot: &Slot) {
        slot.last_used_ms.store(self.now_ms(), Ordering::Relaxed);
    }

    /// Removes session `id`; false if there was none.
    pub fn remove(&self, id: &str) -> bool {
        self.inner().sessions.remove(id).is_some()
    }

    /// Number of open sessions.
    pub fn len(&self) -> usize {
        self.inner().sessions.len()
    }

    /// Whether no session is open.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Closes the sessions idle for longer than the timeout and not in use; returns their ids.
    pub fn expire_idle(&self) -> Vec<String> {
        let now = self.now_ms();
        let limit = self.limits.idle_timeout.as_millis() as u64;
        let mut inner = self.inner();
        let expired: Vec<String> = inner
            .sessions
            .values()
            .filter(|s| {
                now.saturating_sub(s.last_used_ms.load(Ordering::Relaxed)) > limit && !s.in_use()
            })
            .map(|s| s.id.clone())
            .collect();
        for id in &expired {
            inner.sessions.remove(id);
        }
        expired
    }
}
