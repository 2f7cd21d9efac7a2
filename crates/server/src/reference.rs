//! The session's motion dataset and discriminator features, behind one small interface.
//!
//! STAND-IN: the motion crate's library, features and metrics are being written; until they
//! land this module serves one clip (the model's zero pose, standing still) and simple
//! features, so that everything around it can be built and tested. Every function here maps
//! one-to-one onto a `motion::{library, features, metrics}` call.

use glam::DVec3;
use sim::{Data, Model};
use std::path::Path;
use std::sync::Arc;

/// A motion dataset on the server's model: clips with sampling weights.
pub struct Dataset {
    pub name: String,
    model: Arc<Model>,
    clips: Vec<(String, f64, bool, f64)>,
}

impl Dataset {
    /// The project's default clip.
    pub fn default_walk(model: Arc<Model>) -> Result<Self, String> {
        Ok(Dataset {
            name: "default_walk".into(),
            model,
            clips: vec![("stand".into(), 2.0, true, 1.0)],
        })
    }

    /// A dataset manifest (a list of clip files with weights).
    pub fn from_manifest(path: &Path, model: Arc<Model>) -> Result<Self, String> {
        let _ = (path, model);
        Err("dataset manifests need the motion library (not built yet)".into())
    }

    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    pub fn num_clips(&self) -> usize {
        self.clips.len()
    }

    pub fn clip_name(&self, clip: usize) -> &str {
        &self.clips[clip].0
    }

    /// Clip length (s).
    pub fn clip_duration(&self, clip: usize) -> f64 {
        self.clips[clip].1
    }

    pub fn clip_looping(&self, clip: usize) -> bool {
        self.clips[clip].2
    }

    /// The clip drawn by `u` ∈ [0, 1), in proportion to the weights.
    pub fn sample_clip(&self, u: f64) -> usize {
        let total: f64 = self.clips.iter().map(|c| c.3).sum();
        let mut acc = 0.0;
        for (i, c) in self.clips.iter().enumerate() {
            acc += c.3 / total;
            if u < acc {
                return i;
            }
        }
        self.clips.len() - 1
    }

    /// The reference state of `clip` at time `t` (s): `q` (nq) and `qd` (nv), MuJoCo layout.
    pub fn state_at(&self, clip: usize, t: f64, q: &mut [f64], qd: &mut [f64]) {
        let _ = (clip, t);
        q.copy_from_slice(&self.model.qpos0);
        qd.fill(0.0);
    }
}

/// One frame's summary for the window (global) features.
#[derive(Clone, Copy, Debug, Default)]
pub struct Summary {
    root: DVec3,
}

/// The discriminator features of a session: Φ_L per frame and Φ_H per window of k frames.
pub struct Features {
    pub window: usize,
    pub local_names: Vec<String>,
    pub global_names: Vec<String>,
}

impl Features {
    pub fn new(model: &Model, window: usize) -> Self {
        let mut local_names = vec!["root_height".to_string()];
        for j in &model.joints[1..] {
            local_names.push(format!("q_{}", j.name));
        }
        let global_names = (0..window)
            .flat_map(|k| ["x", "y", "z"].map(|a| format!("frame{k}_root_{a}")))
            .collect();
        Features {
            window,
            local_names,
            global_names,
        }
    }

    /// Key bodies (ids) of the features, also used by the observation and the reward: the head,
    /// hands and feet where the model has them.
    pub fn key_bodies(&self, model: &Model) -> Vec<usize> {
        ["head", "right_hand", "left_hand", "right_foot", "left_foot"]
            .iter()
            .filter_map(|n| model.body_id(n))
            .collect()
    }

    pub fn local_dim(&self) -> usize {
        self.local_names.len()
    }

    pub fn global_dim(&self) -> usize {
        self.global_names.len()
    }

    /// Φ_L of the state in `data` (kinematics and velocities computed).
    pub fn local(&self, model: &Model, data: &Data, out: &mut [f64]) {
        out[0] = data.xpos[1].z;
        for (k, j) in model.joints[1..].iter().enumerate() {
            out[1 + k] = data.q[j.qpos_adr];
        }
    }

    pub fn summary(&self, _model: &Model, data: &Data) -> Summary {
        Summary { root: data.xpos[1] }
    }

    /// Φ_H of a window (oldest first, `window` frames spaced `dt` s).
    pub fn global(&self, window: &[Summary], _dt: f64, out: &mut [f64]) {
        let newest = window[window.len() - 1].root;
        for (k, s) in window.iter().enumerate() {
            let d = s.root - newest;
            out[3 * k..3 * k + 3].copy_from_slice(&d.to_array());
        }
    }
}

/// Pose error (DESIGN.md, m): mean over non-root bodies of the root-relative position error.
/// `sim` and `reference` hold world positions of bodies 1.. (root first).
pub fn pose_error(sim: &[DVec3], reference: &[DVec3]) -> f64 {
    let n = sim.len() - 1;
    let (r, rr) = (sim[0], reference[0]);
    sim[1..]
        .iter()
        .zip(&reference[1..])
        .map(|(a, b)| ((*a - r) - (*b - rr)).length())
        .sum::<f64>()
        / n as f64
}

/// Mean global body position error (m).
pub fn global_mean_error(sim: &[DVec3], reference: &[DVec3]) -> f64 {
    sim.iter()
        .zip(reference)
        .map(|(a, b)| (*a - *b).length())
        .sum::<f64>()
        / sim.len() as f64
}
