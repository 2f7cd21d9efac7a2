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
use crate::reference::{self, Dataset, Features, Summary};
use crate::reward::tracking_errors;
use crate::rng::stream;
use crate::tensor::write_f32;
use glam::DVec3;
use rand::Rng;
use sim::{kinematics, velocity, ControlMode, Data, Model, State};
use std::sync::Arc;

/// Everything the envs of a session share (read-only during a step).
pub struct EnvShared {
    /// The model, with the session's physics time step.
    pub model: Arc<Model>,
    pub dataset: Arc<Dataset>,
    pub features: Features,
    pub obs: ObsLayout,
    pub actions: ActionMap,
    pub cfg: EnvConfig,
}

impl EnvShared {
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

    pub fn local_dim(&self) -> usize {
        self.features.local_dim()
    }

    pub fn global_dim(&self) -> usize {
        self.features.global_dim()
    }
}

/// Scratch of one thread (a session keeps one per thread, so it stays in that core's cache):
/// the `Data` an env is stepped and measured in, a second one for reference frames, and row
/// buffers. Nothing in it outlives one env's turn.
pub struct Scratch {
    /// The current env's physics: its [`State`] loaded, then stepped, with the kinematics and
    /// velocities of its current state once [`EnvState::load`] or a step has run.
    pub work: Data,
    pub refd: Data,
    pub q: Vec<f64>,
    pub qd: Vec<f64>,
    pub phi: Vec<f64>,
    pub glob: Vec<f64>,
    pub obs: Vec<f64>,
    pub window: Vec<Summary>,
    pub sim_pos: Vec<DVec3>,
    pub ref_pos: Vec<DVec3>,
}

impl Scratch {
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

    /// Puts the reference of `clip` at time `t` (s) into `refd`, kinematics and velocities
    /// computed.
    pub fn reference(&mut self, sh: &EnvShared, clip: usize, t: f64) {
        sh.dataset.state_at(clip, t, &mut self.q, &mut self.qd);
        self.refd.q.copy_from_slice(&self.q);
        self.refd.qd.copy_from_slice(&self.qd);
        kinematics_and_velocities(&sh.model, &mut self.refd);
    }
}

/// Forward kinematics and velocities of the state in `data`.
#[inline]
pub fn kinematics_and_velocities(model: &Model, data: &mut Data) {
    kinematics::forward_kinematics(model, data);
    velocity::compute_velocities(model, data);
}

/// One env's output rows, little-endian float32 unless said otherwise; `None` where the
/// request did not ask for it.
pub struct RowOut<'a> {
    pub obs: &'a mut [u8],
    pub reward: &'a mut [u8],
    pub components: &'a mut [u8],
    pub pose_error: &'a mut [u8],
    pub global_error: &'a mut [u8],
    pub local: &'a mut [u8],
    pub global: &'a mut [u8],
    pub final_obs: &'a mut [u8],
    pub final_local: &'a mut [u8],
    pub final_global: &'a mut [u8],
    pub terminated: &'a mut u8,
    pub truncated: &'a mut u8,
    pub physics_reset: &'a mut u8,
    /// int32 clip index and float64 clip time (s) of the current state's reference.
    pub ref_clip: &'a mut [u8],
    pub ref_time: &'a mut [u8],
    pub state: Option<StateOut<'a>>,
}

/// The current state as float64 (for tests and tools).
pub struct StateOut<'a> {
    pub q: &'a mut [u8],
    pub qd: &'a mut [u8],
    /// World positions of bodies 1.. of the simulated character and of its reference (m).
    pub body_pos: &'a mut [u8],
    pub ref_body_pos: &'a mut [u8],
}

fn write_f64(row: &mut [u8], values: impl IntoIterator<Item = f64>) {
    for (dst, v) in row.chunks_exact_mut(8).zip(values) {
        dst.copy_from_slice(&v.to_le_bytes());
    }
}

/// One env's state between steps.
pub struct EnvState {
    pub id: u32,
    /// The physics state, stepped in [`Scratch::work`].
    pub physics: State,
    /// Episodes started so far (the RNG stream index of the next one).
    pub episodes: u64,
    /// Control steps taken in the current episode.
    pub episode_step: u32,
    pub clip: usize,
    /// Clip time of the episode's first state (s).
    pub t0: f64,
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
    /// rows, and the reference index and time.
    fn write_current(&self, sh: &EnvShared, s: &mut Scratch, row: &mut RowOut) {
        self.observation(sh, s);
        write_f32(row.obs, &s.obs);
        let l = sh.local_dim();
        write_f32(&mut row.local[..4 * l], &self.phi_prev);
        write_f32(&mut row.local[4 * l..], &self.phi_cur);
        self.global_features(sh, s);
        write_f32(row.global, &s.glob);
        row.ref_clip
            .copy_from_slice(&(self.clip as i32).to_le_bytes());
        row.ref_time
            .copy_from_slice(&self.clip_time(sh).to_le_bytes());
        if let Some(st) = row.state.as_mut() {
            write_f64(st.q, s.work.q.iter().copied());
            write_f64(st.qd, s.work.qd.iter().copied());
            write_f64(
                st.body_pos,
                s.work.xpos[1..].iter().flat_map(|p| p.to_array()),
            );
            s.reference(sh, self.clip, self.clip_time(sh));
            write_f64(
                st.ref_body_pos,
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
        write_f32(row.pose_error, &[pose]);
        write_f32(row.global_error, &[global]);
    }

    /// One control step with the action row `action` (normalised, finite).
    pub fn step(&mut self, sh: &EnvShared, action: &[f64], s: &mut Scratch, row: &mut RowOut) {
        if self.awaiting_reset {
            // NEXT_STEP autoreset: this step starts the next episode; the action is ignored.
            self.begin_episode(sh, s);
            write_f32(row.reward, &[0.0]);
            row.components.fill(0); // 0.0f32 is four zero bytes
            *row.terminated = 0;
            *row.truncated = 0;
            *row.physics_reset = 0;
            self.report(sh, s, row);
            return;
        }
        let model = &*sh.model;
        let cfg = &sh.cfg;
        sh.actions.targets(action, &mut self.ctrl);
        let check_contacts = cfg.enable_termination && self.episode_step >= 1;
        let mut fallen = false;
        let mut bad = false;
        s.work.load_state(&self.physics);
        for _ in 0..cfg.substeps {
            sim::step::step(
                model,
                &mut s.work,
                &self.ctrl,
                ControlMode::Native,
                sim::Constraints::Solved,
            );
            if s.work.bad_state {
                bad = true;
                break;
            }
            if check_contacts && !fallen {
                fallen = Self::touches_ground(model, &s.work, &cfg.contact_allowed);
            }
        }
        s.work.save_state(&mut self.physics);
        kinematics_and_velocities(model, &mut s.work);
        self.episode_step += 1;

        // Reward and errors against the reference at the new state's clip time.
        s.reference(sh, self.clip, self.clip_time(sh));
        let e = tracking_errors(model, &s.work, &s.refd, &sh.obs.key_bodies);
        let (r, comps) = cfg.reward.reward(&e);
        write_f32(row.reward, &[r]);
        write_f32(row.components, &comps);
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
        *row.terminated = terminated as u8;
        *row.truncated = truncated as u8;
        *row.physics_reset = bad as u8;
        if terminated || truncated {
            self.observation(sh, s);
            write_f32(row.final_obs, &s.obs);
            let l = sh.local_dim();
            write_f32(&mut row.final_local[..4 * l], &self.phi_prev);
            write_f32(&mut row.final_local[4 * l..], &self.phi_cur);
            self.global_features(sh, s);
            write_f32(row.final_global, &s.glob);
            match cfg.autoreset {
                Autoreset::SameStep => self.begin_episode(sh, s),
                Autoreset::NextStep => self.awaiting_reset = true, // s.work keeps the final state
            }
        }
        self.write_current(sh, s, row);
    }
}
