//! Session configuration: defaults, validation and the resolved values the envs use.
//!
//! The proto's convention is "0 = default" for sizes and rates; every other out-of-range value
//! is rejected with INVALID_ARGUMENT and a message naming the field, its value and the range.

use crate::error::ApiError;
use crate::pb::{RewardWeights, SessionConfig};
use crate::reference::Dataset;
use crate::reward::RewardParams;
use motion::ClipWeights;
use sim::Model;

// Defaults (AMP_REFERENCE §3: 30 Hz control over 120 Hz physics, 300-step episodes).
/// Control rate when the config gives 0 (Hz).
pub const DEFAULT_CONTROL_HZ: f64 = 30.0;
/// Physics steps per control step when the config gives 0.
pub const DEFAULT_SUBSTEPS: u32 = 4;
/// Control steps before truncation when the config gives 0.
pub const DEFAULT_EPISODE_LENGTH: u32 = 300;
/// Frames `k` of the global (window) features when the config gives 0.
pub const DEFAULT_GLOBAL_WINDOW: u32 = 10;

// Ranges accepted.
/// Highest control rate accepted (Hz).
pub const MAX_CONTROL_HZ: f64 = 1000.0;
/// Most physics steps per control step.
pub const MAX_SUBSTEPS: u32 = 64;
/// Physics rates accepted (Hz): control_hz × substeps.
pub const PHYSICS_HZ_RANGE: [f64; 2] = [30.0, 4000.0];
/// Longest episode (control steps).
pub const MAX_EPISODE_LENGTH: u32 = 1_000_000;
/// Most reference frames appended to the observation.
pub const MAX_REFERENCE_FRAMES: u32 = 16;
/// Global feature window lengths accepted (frames, inclusive).
pub const GLOBAL_WINDOW_RANGE: [u32; 2] = [2, 64];
/// Largest reward weight and scale: with four weights of at most 1e6 the reward (at most their
/// sum) stays finite also as float32, where 1e39 was infinite.
pub const MAX_REWARD_WEIGHT: f64 = 1e6;
/// Largest reward scale (`scale_i` of a component `exp(−scale_i · err_i)`); see
/// [`MAX_REWARD_WEIGHT`].
pub const MAX_REWARD_SCALE: f64 = 1e6;

/// The validated configuration of one session.
#[derive(Clone, Debug)]
pub struct EnvConfig {
    /// Envs in the session.
    pub num_envs: usize,
    /// Control period (s).
    pub control_dt: f64,
    /// Physics steps per control step.
    pub substeps: usize,
    /// Physics time step (s) = control_dt / substeps.
    pub physics_dt: f64,
    /// Control steps before an episode is truncated.
    pub episode_length: u32,
    /// Seed of the session's RNG streams (one per env).
    pub seed: u64,
    /// Weights and scales of the tracking reward's terms.
    pub reward: RewardParams,
    /// Per body: ground contact of this body does not end the episode.
    pub contact_allowed: Vec<bool>,
    /// Whether episodes terminate (fall, tracking error); false: they only truncate.
    pub enable_termination: bool,
    /// Probability that reference state initialisation starts a clip at t = 0.
    pub rsi_start_at_zero_prob: f64,
    /// With `enable_termination`: terminate when max_b ‖x_b − x̂_b‖ exceeds this (m); 0 = off.
    pub tracking_termination_m: f64,
    /// Where episodes start: the session's clip weights, or the dataset's.
    pub episode_clips: ClipWeights,
    /// Fixed episode starts, one per env: (clip index, clip time in s) where every episode of
    /// that env starts. Empty = reference state initialisation (`episode_clips`, uniform time).
    pub fixed_starts: Vec<(usize, f64)>,
    /// Reference (target) frames appended to the observation (0 = pure AMP).
    pub reference_frames_in_obs: usize,
    /// Frames `k` of the global (window) features.
    pub global_window: usize,
    /// What a step does when an episode ends (`SessionConfig.autoreset`).
    pub autoreset: Autoreset,
    /// Global index of env 0 (`SessionConfig.env_id_offset`): env i draws its episodes from
    /// the RNG stream of env `env_id_offset + i`.
    pub env_id_offset: u32,
}

/// When a done env starts its next episode.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Autoreset {
    /// In the step that ended the episode (the final state goes to the `final_*` rows).
    SameStep,
    /// In the next step, which then does not step that env (Gymnasium's NEXT_STEP).
    NextStep,
}

/// Validates `cfg` against `model`, `dataset` and the server's limit on envs; returns the
/// resolved config and the request's config with the defaults filled in (echoed in the spec).
pub fn resolve(
    cfg: &SessionConfig,
    model: &Model,
    dataset: &Dataset,
    max_envs: u32,
) -> Result<(EnvConfig, SessionConfig), ApiError> {
    if cfg.num_envs == 0 {
        return Err(ApiError::invalid("num_envs must be at least 1, got 0"));
    }
    if cfg.num_envs > max_envs {
        return Err(ApiError::exhausted(format!(
            "num_envs = {} is over this server's limit of {max_envs} envs per session",
            cfg.num_envs
        )));
    }
    let control_hz = if cfg.control_hz == 0.0 {
        DEFAULT_CONTROL_HZ
    } else {
        cfg.control_hz
    };
    if !(control_hz.is_finite() && control_hz > 0.0 && control_hz <= MAX_CONTROL_HZ) {
        return Err(ApiError::invalid(format!(
            "control_hz must be in (0, {MAX_CONTROL_HZ}] (0 = {DEFAULT_CONTROL_HZ}), got {}",
            cfg.control_hz
        )));
    }
    let substeps = if cfg.substeps == 0 {
        DEFAULT_SUBSTEPS
    } else {
        cfg.substeps
    };
    if substeps > MAX_SUBSTEPS {
        return Err(ApiError::invalid(format!(
            "substeps must be in [1, {MAX_SUBSTEPS}] (0 = {DEFAULT_SUBSTEPS}), got {}",
            cfg.substeps
        )));
    }
    let physics_hz = control_hz * substeps as f64;
    if !(PHYSICS_HZ_RANGE[0]..=PHYSICS_HZ_RANGE[1]).contains(&physics_hz) {
        return Err(ApiError::invalid(format!(
            "control_hz × substeps = {physics_hz} Hz is outside the physics rates accepted, \
             [{}, {}] Hz",
            PHYSICS_HZ_RANGE[0], PHYSICS_HZ_RANGE[1]
        )));
    }
    let episode_length = if cfg.episode_length == 0 {
        DEFAULT_EPISODE_LENGTH
    } else {
        cfg.episode_length
    };
    if episode_length > MAX_EPISODE_LENGTH {
        return Err(ApiError::invalid(format!(
            "episode_length must be at most {MAX_EPISODE_LENGTH} control steps, got {}",
            cfg.episode_length
        )));
    }
    let p0 = cfg.rsi_start_at_zero_prob;
    if !(p0.is_finite() && (0.0..=1.0).contains(&p0)) {
        return Err(ApiError::invalid(format!(
            "rsi_start_at_zero_prob must be a probability in [0, 1], got {p0}"
        )));
    }
    let tracking_m = cfg.tracking_termination_m;
    if !(tracking_m.is_finite() && tracking_m >= 0.0) {
        return Err(ApiError::invalid(format!(
            "tracking_termination_m must be a distance >= 0 m (0 = off), got {tracking_m}"
        )));
    }
    let episode_clips = episode_clip_weights(&cfg.clip_weights, dataset)?;
    let fixed_starts = fixed_starts(cfg, dataset)?;
    if cfg.reference_frames_in_obs > MAX_REFERENCE_FRAMES {
        return Err(ApiError::invalid(format!(
            "reference_frames_in_obs must be at most {MAX_REFERENCE_FRAMES}, got {}",
            cfg.reference_frames_in_obs
        )));
    }
    let global_window = if cfg.global_window == 0 {
        DEFAULT_GLOBAL_WINDOW
    } else {
        cfg.global_window
    };
    if global_window < GLOBAL_WINDOW_RANGE[0] || global_window > GLOBAL_WINDOW_RANGE[1] {
        return Err(ApiError::invalid(format!(
            "global_window must be in [{}, {}] frames (0 = {DEFAULT_GLOBAL_WINDOW}), got {}",
            GLOBAL_WINDOW_RANGE[0], GLOBAL_WINDOW_RANGE[1], cfg.global_window
        )));
    }
    let autoreset = match crate::pb::AutoresetMode::try_from(cfg.autoreset) {
        Ok(crate::pb::AutoresetMode::AutoresetSameStep) => Autoreset::SameStep,
        Ok(crate::pb::AutoresetMode::AutoresetNextStep) => Autoreset::NextStep,
        Err(_) => {
            return Err(ApiError::invalid(format!(
                "autoreset must be AUTORESET_SAME_STEP (0) or AUTORESET_NEXT_STEP (1), got {}",
                cfg.autoreset
            )))
        }
    };
    if cfg.env_id_offset.checked_add(cfg.num_envs).is_none() {
        return Err(ApiError::invalid(format!(
            "env_id_offset + num_envs = {} + {} overflows uint32 (global env indices must \
             be below 2^32)",
            cfg.env_id_offset, cfg.num_envs
        )));
    }
    let reward = match &cfg.reward {
        None => RewardParams::default(),
        Some(w) => RewardParams::from_proto(w)?,
    };

    let mut contact_allowed = vec![false; model.nbody()];
    let mut allowed_names = cfg.contact_allowed_bodies.clone();
    if allowed_names.is_empty() {
        allowed_names = default_contact_bodies(model);
    }
    for name in &allowed_names {
        let b = model.body_id(name).filter(|&b| b > 0).ok_or_else(|| {
            let names: Vec<&str> = model.bodies[1..].iter().map(|b| b.name.as_str()).collect();
            ApiError::invalid(format!(
                "contact_allowed_bodies names \"{}\", which is not a body of model \"{}\" \
                 (bodies: {})",
                crate::error::echo(name),
                model.name,
                names.join(", ")
            ))
        })?;
        contact_allowed[b] = true;
    }

    let resolved = EnvConfig {
        num_envs: cfg.num_envs as usize,
        control_dt: 1.0 / control_hz,
        substeps: substeps as usize,
        physics_dt: 1.0 / physics_hz,
        episode_length,
        seed: cfg.seed,
        reward,
        contact_allowed,
        enable_termination: cfg.enable_termination,
        rsi_start_at_zero_prob: p0,
        tracking_termination_m: tracking_m,
        episode_clips,
        fixed_starts,
        reference_frames_in_obs: cfg.reference_frames_in_obs as usize,
        global_window: global_window as usize,
        autoreset,
        env_id_offset: cfg.env_id_offset,
    };
    let mut filled = cfg.clone();
    filled.control_hz = control_hz;
    filled.substeps = substeps;
    filled.episode_length = episode_length;
    filled.global_window = global_window;
    filled.reward = Some(resolved.reward.to_proto());
    filled.contact_allowed_bodies = allowed_names;
    filled.clip_weights = resolved.episode_clips.as_slice().to_vec();
    Ok((resolved, filled))
}

/// The episode-start clip distribution: `weights` (one per clip of `dataset`), or the
/// dataset's own weights when empty.
fn episode_clip_weights(weights: &[f64], dataset: &Dataset) -> Result<ClipWeights, ApiError> {
    if weights.is_empty() {
        return Ok(dataset.lib.weights().clone());
    }
    let n = dataset.num_clips();
    if weights.len() != n {
        let names: Vec<&str> = (0..n).map(|c| dataset.clip_name(c)).collect();
        return Err(ApiError::invalid(format!(
            "clip_weights has {} values; dataset \"{}\" has {n} clips ({}), one weight each \
             (empty = the dataset's weights)",
            weights.len(),
            dataset.name,
            names.join(", ")
        )));
    }
    ClipWeights::new(weights).map_err(|e| ApiError::invalid(format!("clip_weights: {e}")))
}

/// The fixed episode starts of `cfg.start_clips` and `cfg.start_times` (both empty: none;
/// else one of each per env, each clip of `dataset` and each time within that clip).
fn fixed_starts(cfg: &SessionConfig, dataset: &Dataset) -> Result<Vec<(usize, f64)>, ApiError> {
    let (clips, times) = (&cfg.start_clips, &cfg.start_times);
    if clips.is_empty() && times.is_empty() {
        return Ok(Vec::new());
    }
    let n = cfg.num_envs as usize;
    for (field, len) in [("start_clips", clips.len()), ("start_times", times.len())] {
        if len != n {
            return Err(ApiError::invalid(format!(
                "{field} has {len} values; the session has {n} envs, one value each (start_clips \
                 and start_times both empty = reference state initialisation)"
            )));
        }
    }
    let nc = dataset.num_clips();
    let mut starts = Vec::with_capacity(n);
    for (i, (&c, &t)) in clips.iter().zip(times).enumerate() {
        let clip = c as usize;
        if clip >= nc {
            return Err(ApiError::invalid(format!(
                "start_clips[{i}] (env {i}) = {c} is not a clip of dataset \"{}\": clip indices \
                 are in [0, {}]",
                dataset.name,
                nc - 1
            )));
        }
        let duration = dataset.clip_duration(clip);
        if !(t.is_finite() && (0.0..=duration).contains(&t)) {
            return Err(ApiError::invalid(format!(
                "start_times[{i}] (env {i}) = {t} s is outside clip {c} (\"{}\"): times are in \
                 [0, {duration}] s",
                dataset.clip_name(clip)
            )));
        }
        starts.push((clip, t));
    }
    Ok(starts)
}

/// The bodies allowed to touch the ground by default: the feet (bodies whose name contains
/// "foot"; AMP_REFERENCE §3: MimicKit's `contact_bodies` = [right_foot, left_foot]).
pub fn default_contact_bodies(model: &Model) -> Vec<String> {
    model.bodies[1..]
        .iter()
        .filter(|b| b.name.to_ascii_lowercase().contains("foot"))
        .map(|b| b.name.clone())
        .collect()
}

impl RewardParams {
    /// The weights and scales in force: each field of `w` that is set, the default
    /// ([`RewardParams::default`]) for each that is not. A set weight is taken as given (0
    /// switches a component off) and must lie in [0, [`MAX_REWARD_WEIGHT`]]; a set scale of 0
    /// means its default (as unset), others must lie in (0, [`MAX_REWARD_SCALE`]].
    pub fn from_proto(w: &RewardWeights) -> Result<Self, ApiError> {
        let d = RewardParams::default();
        let weight = |name: &str, v: Option<f64>, default: f64| match v {
            None => Ok(default),
            Some(v) if (0.0..=MAX_REWARD_WEIGHT).contains(&v) => Ok(v),
            Some(v) => Err(ApiError::invalid(format!(
                "reward.{name} must be a weight in [0, {MAX_REWARD_WEIGHT:e}], got {v}"
            ))),
        };
        let scale = |name: &str, v: Option<f64>, default: f64| match v {
            None | Some(0.0) => Ok(default),
            Some(v) if v > 0.0 && v <= MAX_REWARD_SCALE => Ok(v),
            Some(v) => Err(ApiError::invalid(format!(
                "reward.{name} must be a scale in (0, {MAX_REWARD_SCALE:e}] (0 = default \
                 {default}), got {v}"
            ))),
        };
        Ok(RewardParams {
            weights: [
                weight("pose", w.pose, d.weights[0])?,
                weight("velocity", w.velocity, d.weights[1])?,
                weight("end_effector", w.end_effector, d.weights[2])?,
                weight("root", w.root, d.weights[3])?,
            ],
            scales: [
                scale("pose_scale", w.pose_scale, d.scales[0])?,
                scale("velocity_scale", w.velocity_scale, d.scales[1])?,
                scale("end_effector_scale", w.end_effector_scale, d.scales[2])?,
                scale("root_scale", w.root_scale, d.scales[3])?,
            ],
        })
    }

    /// Every weight and scale set: what the session spec echoes as the values in force.
    pub fn to_proto(&self) -> RewardWeights {
        RewardWeights {
            pose: Some(self.weights[0]),
            velocity: Some(self.weights[1]),
            end_effector: Some(self.weights[2]),
            root: Some(self.weights[3]),
            pose_scale: Some(self.scales[0]),
            velocity_scale: Some(self.scales[1]),
            end_effector_scale: Some(self.scales[2]),
            root_scale: Some(self.scales[3]),
        }
    }
}
