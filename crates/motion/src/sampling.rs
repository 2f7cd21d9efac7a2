//! Sampling of reference features for the discriminators: (Φ_L(s_t), Φ_L(s_t+dt)) pairs and
//! k-frame windows → Φ_H, clips drawn by weight, at the policy time step `dt`.
//!
//! The reference state at a time comes from [`MotionLibrary::state_at`] (interpolated, never raw
//! frames), is put into a scratch `sim::Data`, and goes through the same forward kinematics,
//! velocities and feature functions as a simulated state. The caller supplies the uniform
//! numbers (`u_clip`, `u_time` in [0, 1)), so sampling is deterministic for a given RNG stream.
//!
//! Times: a looping clip can be sampled at any time (`t = u_time·D`, windows may reach into the
//! previous cycle). In a non-looping clip the samples are placed so that every frame they use lies
//! in the clip: a pair starts at `t = u_time·(D − dt)`, a window ends at
//! `t = (k−1)·dt + u_time·(D − (k−1)·dt)` (both clamped to `[0, D]` when the clip is shorter).

use crate::features::{
    frame_summary, global_features, local_features, FeatureConfig, FrameSummary,
};
use crate::library::MotionLibrary;
use glam::DVec3;
use sim::{kinematics, velocity, Data};

/// Scratch state for evaluating reference frames. One per thread; allocation-free after `new`.
#[derive(Clone, Debug)]
pub struct ReferenceSampler {
    data: Data,
    q: Vec<f64>,
    qd: Vec<f64>,
    window: Vec<FrameSummary>,
    local_dim: usize,
}

impl ReferenceSampler {
    /// Scratch for `lib`'s model and the feature configuration `cfg` (window length, key
    /// bodies); allocates everything the sampling needs.
    pub fn new(lib: &MotionLibrary, cfg: &FeatureConfig) -> Self {
        let model = lib.model();
        Self {
            data: Data::new(model),
            q: vec![0.0; model.nq],
            qd: vec![0.0; model.nv],
            window: vec![FrameSummary::default(); cfg.window],
            local_dim: cfg.local_dim(model),
        }
    }

    /// The reference state of `clip` at time `t` (s) in the scratch `Data`, with forward
    /// kinematics and velocities computed (for reference state initialisation, rewards, ...).
    pub fn reference_data(&mut self, lib: &MotionLibrary, clip: usize, t: f64) -> &Data {
        let model = lib.model();
        self.load_state(lib, clip, t);
        kinematics::forward_kinematics(model, &mut self.data);
        velocity::compute_velocities(model, &mut self.data);
        &self.data
    }

    /// The reference state of `clip` at time `t` (s) with body poses and link velocities only
    /// ([`sim::forward::poses_and_velocities`]): all the features read.
    fn reference_poses(&mut self, lib: &MotionLibrary, clip: usize, t: f64) {
        self.load_state(lib, clip, t);
        sim::forward::poses_and_velocities(lib.model(), &mut self.data);
    }

    /// `q`, `qd` of `clip` at time `t` (s) into the scratch `Data`.
    fn load_state(&mut self, lib: &MotionLibrary, clip: usize, t: f64) {
        lib.state_at(clip, t, &mut self.q, &mut self.qd);
        self.data.q.copy_from_slice(&self.q);
        self.data.qd.copy_from_slice(&self.qd);
    }

    /// Start time of a pair / end time of a window of span `span` in clip `clip` (module docs).
    fn place(lib: &MotionLibrary, clip: usize, u_time: f64, span: f64) -> f64 {
        let c = lib.clip(clip);
        let d = c.duration();
        let u = if u_time.is_finite() {
            u_time.clamp(0.0, 1.0)
        } else {
            0.0
        };
        if c.looping {
            u * d
        } else {
            (u * (d - span).max(0.0)).min(d)
        }
    }

    /// (Φ_L(s_t), Φ_L(s_t+dt)) of clip `clip` at time `t`: `out` = 2·local_dim values.
    pub fn local_pair_at(
        &mut self,
        lib: &MotionLibrary,
        cfg: &FeatureConfig,
        clip: usize,
        t: f64,
        dt: f64,
        out: &mut [f64],
    ) {
        let l = self.local_dim;
        assert_eq!(
            out.len(),
            2 * l,
            "local_pair: out must hold 2·local_dim values"
        );
        let model = lib.model().clone();
        for (i, ti) in [t, t + dt].into_iter().enumerate() {
            self.reference_poses(lib, clip, ti);
            local_features(&model, &self.data, cfg, &mut out[i * l..(i + 1) * l]);
        }
    }

    /// (Φ_L(s_t), Φ_L(s_t+dt)) at a clip drawn by weight with `u_clip` and a time placed by
    /// `u_time` (module docs): `out` = 2·local_dim values.
    pub fn local_pair(
        &mut self,
        lib: &MotionLibrary,
        cfg: &FeatureConfig,
        u_clip: f64,
        u_time: f64,
        dt: f64,
        out: &mut [f64],
    ) {
        let clip = lib.sample_clip(u_clip);
        let t = Self::place(lib, clip, u_time, dt);
        self.local_pair_at(lib, cfg, clip, t, dt, out);
    }

    /// Φ_H of the `cfg.window` frames of clip `clip` ending at time `t_end`, spaced `dt` apart.
    pub fn global_window_at(
        &mut self,
        lib: &MotionLibrary,
        cfg: &FeatureConfig,
        clip: usize,
        t_end: f64,
        dt: f64,
        out: &mut [f64],
    ) {
        let k = cfg.window;
        let model = lib.model().clone();
        for i in 0..k {
            let t = t_end - (k - 1 - i) as f64 * dt;
            self.reference_poses(lib, clip, t);
            self.window[i] = frame_summary(&model, &self.data, cfg);
        }
        global_features(cfg, &self.window, dt, out);
    }

    /// A k-frame window (spacing `dt`) at a clip drawn by weight with `u_clip`, its last frame
    /// placed by `u_time` (module docs) → global features.
    pub fn global_window(
        &mut self,
        lib: &MotionLibrary,
        cfg: &FeatureConfig,
        u_clip: f64,
        u_time: f64,
        dt: f64,
        out: &mut [f64],
    ) {
        let clip = lib.sample_clip(u_clip);
        let span = (cfg.window - 1) as f64 * dt;
        let c = lib.clip(clip);
        let t_end = if c.looping {
            Self::place(lib, clip, u_time, span)
        } else {
            (span + Self::place(lib, clip, u_time, span)).min(c.duration())
        };
        self.global_window_at(lib, cfg, clip, t_end, dt, out);
    }

    /// Body world positions (m) of the reference at `(clip, t)`: `nbody − 1` entries, the world
    /// body excluded (index 0 = root), as the metrics take them.
    pub fn body_positions(&mut self, lib: &MotionLibrary, clip: usize, t: f64, out: &mut [DVec3]) {
        let data = self.reference_data(lib, clip, t);
        out.copy_from_slice(&data.xpos[1..]);
    }
}
