//! The humanoid imitation env: one character tracking a reference clip, stepped in batches.
//!
//! # One control step (AMP_REFERENCE §10 order)
//! 1. actions → PD targets ([`ActionMap`]); `substeps` physics steps of `physics_dt`;
//!    after each, the ground contacts are checked (termination) and `bad_state` (physics reset);
//! 2. kinematics and velocities of s_{t+1}; the reference ŝ at the same clip time;
//! 3. task reward r^G and its components ([`crate::reward`]), pose error and global error;
//! 4. AMP features: Φ_L(s_t), Φ_L(s_{t+1}) and Φ_H of the window of the last k frames
//!    ending at s_{t+1};
//! 5. observation of s_{t+1} ([`ObsLayout`]);
//! 6. done: terminated (when termination is enabled: a body not allowed to touch the ground
//!    has a contact with dist < 0 with a geom of the world body, from the second control step
//!    of an episode on, or, with `tracking_termination_m` > 0, some body is farther than that
//!    from its reference, max_b ‖x_b − x̂_b‖ in the world frame; or the physics went bad) or
//!    truncated (episode length reached). A done env
//!    writes its true final observation and features into the `final_*` rows, then starts a
//!    new episode (reference state initialisation); its ordinary rows then describe the new
//!    episode's first state. With [`Autoreset::NextStep`] the ordinary rows describe the final
//!    state too, and the env's next step starts the new episode instead of stepping (action
//!    ignored, reward 0, not done).
//!
//! # Reference state initialisation (RSI)
//! An episode draws, from a ChaCha8 stream seeded by (session seed, global env id = the
//! session's `env_id_offset` + the env's index, episode number),
//! a clip by weight, a start time uniform in [0, duration) — or t = 0 with probability
//! `rsi_start_at_zero_prob` — and starts from the reference state (q, q̇) there. An env with a
//! fixed start (`SessionConfig.start_clips` / `start_times`, [`EnvConfig::fixed_starts`])
//! starts every episode from the reference state at its own clip and time instead. The feature
//! history is filled with reference frames at t0 − (k−1)·dt … t0 − dt, so windows never mix
//! episodes; Φ_L(s_{t−1}) of the first state is that of the reference at t0 − dt.
//! Results depend only on the seed, never on the number of threads.

use crate::actions::ActionMap;
use crate::config::{Autoreset, EnvConfig};
use crate::observation::ObsLayout;
use crate::pb::{DType, OutputPresence, StepResponse, Tensor};
use crate::reference::{self, Dataset, Features, Summary};
use crate::reward::tracking_errors;
use crate::rng::stream;
use crate::tensor::{dtype_size, write_f32};
use glam::DVec3;
use rand::Rng;
use sim::{kinematics, velocity, ControlMode, Data, Model, State};
use std::ops::ControlFlow;
use std::sync::Arc;

/// Everything the envs of a session share (read-only during a step).
pub struct EnvShared {
    /// The model, with the session's physics time step.
    pub model: Arc<Model>,
    /// The reference clips episodes track (the session's dataset).
    pub dataset: Arc<Dataset>,
    /// Φ_L and Φ_H of the model's bodies (AMP features; local and global dimensions).
    pub features: Features,
    /// Column layout of the policy observation.
    pub obs: ObsLayout,
    /// Normalised action in [-1, 1] → PD targets per actuator.
    pub actions: ActionMap,
    /// The session's config, defaults filled in.
    pub cfg: EnvConfig,
}

impl EnvShared {
    /// The shared part of a session's envs; an error names a model the features cannot use.
    pub fn new(model: Arc<Model>, dataset: Arc<Dataset>, cfg: EnvConfig) -> Result<Self, String> {
        let features = Features::new(&model, cfg.global_window)?;
        let key_bodies = features.key_bodies();
        let obs = ObsLayout::new(&model, &key_bodies, cfg.reference_frames_in_obs);
        let actions = ActionMap::new(&model);
        Ok(EnvShared {
            model,
            dataset,
            features,
            obs,
            actions,
            cfg,
        })
    }

    /// Length of Φ_L(s), one frame's local features.
    pub fn local_dim(&self) -> usize {
        self.features.local_dim()
    }

    /// Length of Φ_H(s_t:t+k), one window's global features.
    pub fn global_dim(&self) -> usize {
        self.features.global_dim()
    }
}

/// Scratch of one thread (a session's [`sim::batch::EnvLoop`] keeps one per thread, so it stays
/// in that core's cache):
/// the `Data` an env is stepped and measured in, a second one for reference frames, and row
/// buffers. Nothing in it outlives one env's turn.
pub struct Scratch {
    /// The current env's physics: its [`State`] loaded, then stepped, with the kinematics and
    /// velocities of its current state once [`EnvState::load`] or a step has run.
    pub work: Data,
    /// The reference at the env's clip time (see [`Scratch::reference`]).
    pub refd: Data,
    /// The reference state's qpos (nq) and qvel (nv), as the dataset samples them.
    pub q: Vec<f64>,
    /// See `q`.
    pub qd: Vec<f64>,
    /// Φ_L of one frame (local_dim).
    pub phi: Vec<f64>,
    /// Φ_H of the current window (global_dim).
    pub glob: Vec<f64>,
    /// The policy observation of the current state (obs dim).
    pub obs: Vec<f64>,
    /// The window's frame summaries in time order, oldest first (k of them).
    pub window: Vec<Summary>,
    /// World positions (m) of bodies 1.. of the simulated state.
    pub sim_pos: Vec<DVec3>,
    /// World positions (m) of bodies 1.. of the reference.
    pub ref_pos: Vec<DVec3>,
}

impl Scratch {
    /// Buffers sized for the session's model, features and observation.
    pub fn new(sh: &EnvShared) -> Self {
        let m = &sh.model;
        Scratch {
            work: Data::new(m),
            refd: Data::new(m),
            q: vec![0.0; m.nq],
            qd: vec![0.0; m.nv],
            phi: vec![0.0; sh.local_dim()],
            glob: vec![0.0; sh.global_dim()],
            obs: vec![0.0; sh.obs.dim()],
            window: Vec::with_capacity(sh.cfg.global_window),
            sim_pos: vec![DVec3::ZERO; m.nbody() - 1],
            ref_pos: vec![DVec3::ZERO; m.nbody() - 1],
        }
    }

    /// Puts the reference of `clip` at time `t` (s) into `refd`, body poses and link
    /// velocities computed ([`sim::forward::poses_and_velocities`]: what the rewards, errors,
    /// observations and features read; `refd`'s inertias are never computed).
    pub fn reference(&mut self, sh: &EnvShared, clip: usize, t: f64) {
        sh.dataset.state_at(clip, t, &mut self.q, &mut self.qd);
        self.refd.q.copy_from_slice(&self.q);
        self.refd.qd.copy_from_slice(&self.qd);
        sim::forward::poses_and_velocities(&sh.model, &mut self.refd);
    }
}

/// Forward kinematics and velocities of the state in `data`.
#[inline]
pub fn kinematics_and_velocities(model: &Model, data: &mut Data) {
    kinematics::forward_kinematics(model, data);
    velocity::compute_velocities(model, data);
}

/// One dimension of an output's per-env shape, sized by the session ([`Dim::size`]).
#[derive(Clone, Copy, Debug)]
pub enum Dim {
    /// Observation columns ([`ObsLayout::dim`]).
    Obs,
    /// Reward components ([`crate::reward::COMPONENTS`]).
    RewardComponents,
    /// Φ_L columns ([`EnvShared::local_dim`]).
    Local,
    /// Φ_H columns ([`EnvShared::global_dim`]).
    Global,
    /// Entries of MuJoCo's qpos (nq).
    Nq,
    /// Entries of MuJoCo's qvel (nv).
    Nv,
    /// Bodies 1.. of the model (the world body excluded).
    Bodies,
    /// A fixed size.
    Fixed(usize),
}

impl Dim {
    /// This dimension in the session of `sh`.
    pub fn size(self, sh: &EnvShared) -> usize {
        match self {
            Dim::Obs => sh.obs.dim(),
            Dim::RewardComponents => crate::reward::COMPONENTS.len(),
            Dim::Local => sh.local_dim(),
            Dim::Global => sh.global_dim(),
            Dim::Nq => sh.model.nq,
            Dim::Nv => sh.model.nv,
            Dim::Bodies => sh.model.nbody() - 1,
            Dim::Fixed(d) => d,
        }
    }
}

/// The per-env outputs of a Reset or Step response; `Out::X as usize` is X's row of
/// [`OUTPUTS`] (checked when the crate compiles).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[allow(missing_docs)] // one variant per StepResponse field of the same name: see the proto
pub enum Out {
    Observation,
    Reward,
    RewardComponents,
    Terminated,
    Truncated,
    PoseError,
    GlobalError,
    LocalFeatures,
    GlobalFeatures,
    FinalObservation,
    FinalLocalFeatures,
    FinalGlobalFeatures,
    PhysicsReset,
    RefClip,
    RefTime,
    EpisodeStep,
    Q,
    Qd,
    BodyPos,
    RefBodyPos,
}

/// One per-env output: a row of [`OUTPUTS`].
pub struct Output {
    /// Its index in [`OUTPUTS`].
    pub out: Out,
    /// The StepResponse field that carries it, and its name in `SessionSpec.outputs`.
    pub name: &'static str,
    /// The tensor's element type.
    pub dtype: DType,
    /// The shape of one env's row; the tensor is [num_envs, shape..], row-major.
    pub shape: &'static [Dim],
    /// When a response carries it.
    pub presence: OutputPresence,
    /// The StepResponse field itself (the one named `name`).
    pub field: fn(&mut StepResponse) -> &mut Option<Tensor>,
}

impl Output {
    /// The per-env shape in the session of `sh`.
    pub fn row_shape(&self, sh: &EnvShared) -> Vec<usize> {
        self.shape.iter().map(|d| d.size(sh)).collect()
    }

    /// Bytes of one env's row.
    pub fn row_bytes(&self, sh: &EnvShared) -> usize {
        self.shape.iter().map(|d| d.size(sh)).product::<usize>() * dtype_size(self.dtype)
    }

    /// Whether a response carries it (`with_state`: the request set return_state).
    pub fn present(&self, with_state: bool) -> bool {
        self.presence != OutputPresence::WithState || with_state
    }
}

/// A row of [`OUTPUTS`]: `output!(Variant, field, DType, [dims], Presence)`; the name is the
/// StepResponse field's.
macro_rules! output {
    ($out:ident, $field:ident, $dtype:ident, [$($dim:expr),*], $presence:ident) => {
        Output {
            out: Out::$out,
            name: stringify!($field),
            dtype: DType::$dtype,
            shape: &[$($dim),*],
            presence: OutputPresence::$presence,
            field: |r| &mut r.$field,
        }
    };
}

/// Every per-env output of a Reset or Step response, in StepResponse order (the proto
/// comments give each one's meaning and units). The session sizes its buffers, hands each env
/// its rows ([`RowOut`]), builds the response, estimates its size and announces
/// `SessionSpec.outputs` from this table; the Python client parses responses by that spec. A
/// new output is a row here (and an [`Out`] variant and StepResponse field), and its
/// computation in [`EnvState`].
#[rustfmt::skip]
pub const OUTPUTS: &[Output] = {
    use Dim::*;
    &[
        output!(Observation,         observation,           DtypeFloat32, [Obs],              Always),
        output!(Reward,              reward,                DtypeFloat32, [],                 Always),
        output!(RewardComponents,    reward_components,     DtypeFloat32, [RewardComponents], Always),
        output!(Terminated,          terminated,            DtypeUint8,   [],                 Always),
        output!(Truncated,           truncated,             DtypeUint8,   [],                 Always),
        output!(PoseError,           pose_error,            DtypeFloat32, [],                 Always),
        output!(GlobalError,         global_error,          DtypeFloat32, [],                 Always),
        output!(LocalFeatures,       local_features,        DtypeFloat32, [Fixed(2), Local],  Always),
        output!(GlobalFeatures,      global_features,       DtypeFloat32, [Global],           Always),
        output!(FinalObservation,    final_observation,     DtypeFloat32, [Obs],              DoneRows),
        output!(FinalLocalFeatures,  final_local_features,  DtypeFloat32, [Fixed(2), Local],  DoneRows),
        output!(FinalGlobalFeatures, final_global_features, DtypeFloat32, [Global],           DoneRows),
        output!(PhysicsReset,        physics_reset,         DtypeUint8,   [],                 Always),
        output!(RefClip,             ref_clip,              DtypeInt32,   [],                 Always),
        output!(RefTime,             ref_time,              DtypeFloat64, [],                 Always),
        output!(EpisodeStep,         episode_step,          DtypeInt32,   [],                 Always),
        output!(Q,                   q,                     DtypeFloat64, [Nq],               WithState),
        output!(Qd,                  qd,                    DtypeFloat64, [Nv],               WithState),
        output!(BodyPos,             body_pos,              DtypeFloat64, [Bodies, Fixed(3)], WithState),
        output!(RefBodyPos,          ref_body_pos,          DtypeFloat64, [Bodies, Fixed(3)], WithState),
    ]
};

/// The number of per-env outputs.
pub const NUM_OUTPUTS: usize = OUTPUTS.len();

// Row `Out::X as usize` of OUTPUTS is X's.
const _: () = {
    let mut i = 0;
    while i < NUM_OUTPUTS {
        assert!(OUTPUTS[i].out as usize == i, "OUTPUTS is not in Out order");
        i += 1;
    }
};

/// One env's rows of the response's outputs (little-endian, of each output's dtype), where
/// the response carries them.
pub struct RowOut<'a> {
    rows: [Option<&'a mut [u8]>; NUM_OUTPUTS],
}

impl<'a> RowOut<'a> {
    /// `rows[k]`: the env's row of output `OUTPUTS[k]`, None where the response leaves it out.
    pub fn new(rows: [Option<&'a mut [u8]>; NUM_OUTPUTS]) -> Self {
        RowOut { rows }
    }

    /// Whether the response carries `out`.
    pub fn has(&self, out: Out) -> bool {
        self.rows[out as usize].is_some()
    }

    /// The row of `out`; panics where the response does not carry it (see [`Self::has`]).
    pub fn get(&mut self, out: Out) -> &mut [u8] {
        match self.rows[out as usize].as_deref_mut() {
            Some(row) => row,
            None => panic!("the response does not carry {}", OUTPUTS[out as usize].name),
        }
    }

    /// Sets the uint8 flag `out` (0 or 1).
    pub fn set_flag(&mut self, out: Out, value: bool) {
        self.get(out)[0] = value as u8;
    }
}

fn write_f64(row: &mut [u8], values: impl IntoIterator<Item = f64>) {
    for (dst, v) in row.chunks_exact_mut(8).zip(values) {
        dst.copy_from_slice(&v.to_le_bytes());
    }
}

/// One env's state between steps.
pub struct EnvState {
    /// The env's index in its session (the global index is this plus `env_id_offset`).
    pub id: u32,
    /// The physics state, stepped in [`Scratch::work`].
    pub physics: State,
    /// Episodes started so far (the RNG stream index of the next one).
    pub episodes: u64,
    /// Control steps taken in the current episode.
    pub episode_step: u32,
    /// The dataset clip the current episode tracks.
    pub clip: usize,
    /// Clip time of the episode's first state (s).
    pub t0: f64,
    /// An episode has been started (by a Reset or an autoreset) since the env was made.
    pub started: bool,
    /// [`Autoreset::NextStep`]: the episode has ended; the next step starts a new one.
    pub awaiting_reset: bool,
    /// Ring of the last k frame summaries; `head` is the oldest.
    history: Vec<Summary>,
    head: usize,
    /// Φ_L of the previous and of the current state.
    phi_prev: Vec<f64>,
    phi_cur: Vec<f64>,
    ctrl: Vec<f64>,
}

impl EnvState {
    /// Env `id` of a session, not yet reset (no episode started).
    pub fn new(sh: &EnvShared, id: u32) -> Self {
        EnvState {
            id,
            physics: State::new(&sh.model),
            episodes: 0,
            episode_step: 0,
            clip: 0,
            t0: 0.0,
            started: false,
            awaiting_reset: false,
            history: vec![Summary::default(); sh.cfg.global_window],
            head: 0,
            phi_prev: vec![0.0; sh.local_dim()],
            phi_cur: vec![0.0; sh.local_dim()],
            ctrl: vec![0.0; sh.model.nu()],
        }
    }

    /// Clip time of the current state (s).
    pub fn clip_time(&self, sh: &EnvShared) -> f64 {
        self.t0 + self.episode_step as f64 * sh.cfg.control_dt
    }

    /// Puts this env's physics state into `s.work`, with kinematics and velocities.
    pub fn load(&self, sh: &EnvShared, s: &mut Scratch) {
        s.work.load_state(&self.physics);
        kinematics_and_velocities(&sh.model, &mut s.work);
    }

    /// Starts a new episode with reference state initialisation, or at the env's fixed start
    /// (`EnvConfig::fixed_starts`); leaves its first state in `s.work`, as [`Self::load`]
    /// would.
    pub fn begin_episode(&mut self, sh: &EnvShared, s: &mut Scratch) {
        let cfg = &sh.cfg;
        // The global env index (the session's offset + its own), so a learner's env draws the
        // same episodes whichever server holds it.
        let global_id = cfg.env_id_offset as u64 + self.id as u64;
        let mut rng = stream(cfg.seed, global_id, self.episodes);
        self.episodes += 1;
        // Drawn with a fixed start too: every episode takes the same three numbers.
        let (u_clip, u_time, u_zero): (f64, f64, f64) = (rng.random(), rng.random(), rng.random());
        let (clip, t0) = match cfg.fixed_starts.get(self.id as usize) {
            Some(&start) => start,
            None => {
                let clip = cfg.episode_clips.sample(u_clip);
                let t0 = if u_zero < cfg.rsi_start_at_zero_prob {
                    0.0
                } else {
                    u_time * sh.dataset.clip_duration(clip)
                };
                (clip, t0)
            }
        };
        self.clip = clip;
        self.t0 = t0;
        self.episode_step = 0;
        self.started = true;
        self.awaiting_reset = false;

        let model = &*sh.model;
        sh.dataset.state_at(clip, t0, &mut s.q, &mut s.qd);
        self.physics.reset(model);
        self.physics.q.copy_from_slice(&s.q);
        self.physics.qd.copy_from_slice(&s.qd);
        self.load(sh, s);

        let k = cfg.global_window;
        let dt = cfg.control_dt;
        for j in 0..k - 1 {
            s.reference(sh, clip, t0 - (k - 1 - j) as f64 * dt);
            self.history[j] = sh.features.summary(model, &s.refd);
        }
        self.history[k - 1] = sh.features.summary(model, &s.work);
        self.head = 0;
        s.reference(sh, clip, t0 - dt);
        sh.features.local(model, &s.refd, &mut self.phi_prev);
        sh.features.local(model, &s.work, &mut self.phi_cur);
    }

    /// Whether a body that may not touch the ground has a contact (dist < 0) with a geom of the
    /// world body.
    fn touches_ground(model: &Model, data: &Data, allowed: &[bool]) -> bool {
        data.contacts.iter().any(|c| {
            if c.dist >= 0.0 {
                return false;
            }
            let b1 = model.geoms[c.geom1].body;
            let b2 = model.geoms[c.geom2].body;
            (b1 == 0 && b2 != 0 && !allowed[b2]) || (b2 == 0 && b1 != 0 && !allowed[b1])
        })
    }

    /// Φ_H of the current window into `s.glob`.
    fn global_features(&self, sh: &EnvShared, s: &mut Scratch) {
        s.window.clear();
        let k = self.history.len();
        for j in 0..k {
            s.window.push(self.history[(self.head + j) % k]);
        }
        sh.features
            .global(&s.window, sh.cfg.control_dt, &mut s.glob);
    }

    /// The observation of the current state (in `s.work`) into `s.obs` (uses `s.refd` for
    /// target frames).
    fn observation(&self, sh: &EnvShared, s: &mut Scratch) {
        let model = &*sh.model;
        let self_dim = sh.obs.self_dim(model);
        let frame_dim = sh.obs.frame_dim(model);
        let mut obs = std::mem::take(&mut s.obs);
        sh.obs.write_self(model, &s.work, &mut obs[..self_dim]);
        let t = self.clip_time(sh);
        for f in 0..sh.obs.reference_frames {
            s.reference(sh, self.clip, t + (f + 1) as f64 * sh.cfg.control_dt);
            let start = self_dim + f * frame_dim;
            sh.obs.write_reference_frame(
                model,
                &s.work,
                &s.refd,
                &mut obs[start..start + frame_dim],
            );
        }
        s.obs = obs;
    }

    /// Writes the current state's (in `s.work`) observation and features into the ordinary
    /// rows, the reference index and time, the episode step and, where the response carries
    /// them, the state and body positions.
    fn write_current(&self, sh: &EnvShared, s: &mut Scratch, row: &mut RowOut) {
        self.observation(sh, s);
        write_f32(row.get(Out::Observation), &s.obs);
        let l = sh.local_dim();
        let local = row.get(Out::LocalFeatures);
        write_f32(&mut local[..4 * l], &self.phi_prev);
        write_f32(&mut local[4 * l..], &self.phi_cur);
        self.global_features(sh, s);
        write_f32(row.get(Out::GlobalFeatures), &s.glob);
        row.get(Out::RefClip)
            .copy_from_slice(&(self.clip as i32).to_le_bytes());
        row.get(Out::RefTime)
            .copy_from_slice(&self.clip_time(sh).to_le_bytes());
        row.get(Out::EpisodeStep)
            .copy_from_slice(&(self.episode_step as i32).to_le_bytes());
        if row.has(Out::Q) {
            write_f64(row.get(Out::Q), s.work.q.iter().copied());
        }
        if row.has(Out::Qd) {
            write_f64(row.get(Out::Qd), s.work.qd.iter().copied());
        }
        if row.has(Out::BodyPos) {
            write_f64(
                row.get(Out::BodyPos),
                s.work.xpos[1..].iter().flat_map(|p| p.to_array()),
            );
        }
        if row.has(Out::RefBodyPos) {
            s.reference(sh, self.clip, self.clip_time(sh));
            write_f64(
                row.get(Out::RefBodyPos),
                s.refd.xpos[1..].iter().flat_map(|p| p.to_array()),
            );
        }
    }

    /// Reports the current state without stepping (rows of a Reset response): observation,
    /// features and errors against the reference; no reward. The state must be in `s.work`
    /// ([`Self::load`], or [`Self::begin_episode`] which leaves it there).
    pub fn report(&self, sh: &EnvShared, s: &mut Scratch, row: &mut RowOut) {
        let model = &*sh.model;
        s.reference(sh, self.clip, self.clip_time(sh));
        Self::errors(model, s, row);
        self.write_current(sh, s, row);
    }

    /// Pose error and global error of the current state (in `s.work`) against `s.refd` (the
    /// body positions are left in `s.sim_pos` and `s.ref_pos`).
    fn errors(model: &Model, s: &mut Scratch, row: &mut RowOut) {
        s.sim_pos.copy_from_slice(&s.work.xpos[1..model.nbody()]);
        s.ref_pos.copy_from_slice(&s.refd.xpos[1..model.nbody()]);
        let pose = reference::pose_error(&s.sim_pos, &s.ref_pos);
        let global = reference::global_mean_error(&s.sim_pos, &s.ref_pos);
        write_f32(row.get(Out::PoseError), &[pose]);
        write_f32(row.get(Out::GlobalError), &[global]);
    }

    /// One control step with the action row `action` (normalised, finite).
    pub fn step(&mut self, sh: &EnvShared, action: &[f64], s: &mut Scratch, row: &mut RowOut) {
        if self.awaiting_reset {
            // NEXT_STEP autoreset: this step starts the next episode; the action is ignored.
            self.begin_episode(sh, s);
            write_f32(row.get(Out::Reward), &[0.0]);
            row.get(Out::RewardComponents).fill(0); // 0.0f32 is four zero bytes
            row.set_flag(Out::Terminated, false);
            row.set_flag(Out::Truncated, false);
            row.set_flag(Out::PhysicsReset, false);
            self.report(sh, s, row);
            return;
        }
        let model = &*sh.model;
        let cfg = &sh.cfg;
        sh.actions.targets(action, &mut self.ctrl);
        let check_contacts = cfg.enable_termination && self.episode_step >= 1;
        let mut fallen = false;
        let mut bad = false;
        sim::batch::step_substeps(
            model,
            &mut self.physics,
            &mut s.work,
            &self.ctrl,
            ControlMode::Native,
            cfg.substeps,
            |work| {
                if work.bad_state {
                    bad = true;
                    return ControlFlow::Break(());
                }
                if check_contacts && !fallen {
                    fallen = Self::touches_ground(model, work, &cfg.contact_allowed);
                }
                ControlFlow::Continue(())
            },
        );
        kinematics_and_velocities(model, &mut s.work);
        self.episode_step += 1;

        // Reward and errors against the reference at the new state's clip time.
        s.reference(sh, self.clip, self.clip_time(sh));
        let e = tracking_errors(model, &s.work, &s.refd, &sh.obs.key_bodies);
        let (r, comps) = cfg.reward.reward(&e);
        write_f32(row.get(Out::Reward), &[r]);
        write_f32(row.get(Out::RewardComponents), &comps);
        Self::errors(model, s, row);
        let off_track = cfg.enable_termination
            && cfg.tracking_termination_m > 0.0
            && reference::global_max_error(&s.sim_pos, &s.ref_pos) > cfg.tracking_termination_m;

        // Features of s_{t+1}: Φ_L pair and the window ending at s_{t+1}.
        std::mem::swap(&mut self.phi_prev, &mut self.phi_cur);
        sh.features.local(model, &s.work, &mut self.phi_cur);
        let k = self.history.len();
        self.history[self.head] = sh.features.summary(model, &s.work);
        self.head = (self.head + 1) % k;

        let terminated = fallen || off_track || bad;
        let truncated = !terminated && self.episode_step >= cfg.episode_length;
        row.set_flag(Out::Terminated, terminated);
        row.set_flag(Out::Truncated, truncated);
        row.set_flag(Out::PhysicsReset, bad);
        if terminated || truncated {
            self.observation(sh, s);
            write_f32(row.get(Out::FinalObservation), &s.obs);
            let l = sh.local_dim();
            let final_local = row.get(Out::FinalLocalFeatures);
            write_f32(&mut final_local[..4 * l], &self.phi_prev);
            write_f32(&mut final_local[4 * l..], &self.phi_cur);
            self.global_features(sh, s);
            write_f32(row.get(Out::FinalGlobalFeatures), &s.glob);
            match cfg.autoreset {
                Autoreset::SameStep => self.begin_episode(sh, s),
                Autoreset::NextStep => self.awaiting_reset = true, // s.work keeps the final state
            }
        }
        self.write_current(sh, s, row);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost::Message;

    // The parts of descriptor.proto that name a message's fields.
    #[derive(Clone, PartialEq, Message)]
    struct FileSet {
        #[prost(message, repeated, tag = "1")]
        file: Vec<File>,
    }
    #[derive(Clone, PartialEq, Message)]
    struct File {
        #[prost(message, repeated, tag = "4")]
        message_type: Vec<Descriptor>,
    }
    #[derive(Clone, PartialEq, Message)]
    struct Descriptor {
        #[prost(string, tag = "1")]
        name: String,
        #[prost(message, repeated, tag = "2")]
        field: Vec<Field>,
    }
    #[derive(Clone, PartialEq, Message)]
    struct Field {
        #[prost(string, tag = "1")]
        name: String,
        #[prost(int32, tag = "3")]
        number: i32,
        #[prost(string, tag = "6")]
        type_name: String,
    }

    /// The StepResponse fields of type Tensor, (name, number) in declaration order.
    fn tensor_fields() -> Vec<(String, u32)> {
        let set = FileSet::decode(crate::pb::FILE_DESCRIPTOR_SET).expect("descriptor set");
        let msg = set
            .file
            .iter()
            .flat_map(|f| &f.message_type)
            .find(|m| m.name == "StepResponse")
            .expect("StepResponse in the descriptor set");
        msg.field
            .iter()
            .filter(|f| f.type_name == ".rollout.v1.Tensor")
            .map(|f| (f.name.clone(), f.number as u32))
            .collect()
    }

    #[test]
    fn outputs_are_exactly_the_tensor_fields_of_step_response() {
        let fields = tensor_fields();
        let names: Vec<&str> = fields.iter().map(|(n, _)| n.as_str()).collect();
        let table: Vec<&str> = OUTPUTS.iter().map(|o| o.name).collect();
        assert_eq!(
            table, names,
            "OUTPUTS and StepResponse's Tensor fields differ"
        );
        for (o, (name, number)) in OUTPUTS.iter().zip(&fields) {
            // The row's accessor sets the field of its name: the only tag encoded is its number.
            let mut resp = StepResponse::default();
            *(o.field)(&mut resp) = Some(Tensor::default());
            let bytes = resp.encode_to_vec();
            let key = prost::encoding::decode_varint(&mut &bytes[..]).expect("a field key");
            assert_eq!(
                key >> 3,
                *number as u64,
                "row {} sets another field than {name}",
                o.name
            );
        }
    }
}
