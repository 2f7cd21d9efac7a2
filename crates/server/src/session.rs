//! A session: the batch of envs of one client, its spec, and its batched operations.
//!
//! Every operation here is synchronous CPU work that the service runs on the physics pool
//! (`rayon::ThreadPool::install`), never on the async runtime's workers.

use crate::env::{EnvShared, EnvState, RowOut, Scratch, NUM_OUTPUTS, OUTPUTS};
use crate::error::ApiError;
use crate::pb::Tensor;
use crate::pb::{
    OutputSpec, QueryReferenceResponse, SampleReferenceResponse, SessionConfig, SessionSpec,
    StepResponse, TensorSpec,
};
use crate::reward::COMPONENTS;
use crate::rng::stream;
use crate::tensor::{f64_tensor, write_f32, F32Tensor};
use bytes::Bytes;
use motion::ReferenceSampler;
use rand::Rng;
use rayon::prelude::*;
use sim::batch::EnvLoop;
use std::sync::Arc;

/// One client's session: its envs, what they share, and the spec it was created with.
pub struct Session {
    /// The session id clients name in their requests.
    pub id: String,
    /// What the envs share: model, dataset, features, config.
    pub shared: Arc<EnvShared>,
    /// The envs, by index in the session.
    pub envs: Vec<EnvState>,
    /// Control steps taken by the session (StepResponse.step_count).
    pub step_count: u64,
    /// SampleReference calls served from the session's own stream.
    pub sample_calls: u64,
    /// The spec returned by CreateSession (defaults filled in).
    pub spec: SessionSpec,
    /// The loop the envs are reset and stepped in (the one `sim::Batch` steps in), with one
    /// scratch per thread of the pool that steps the session: the envs keep only their own
    /// state ([`EnvState`]) and are stepped and measured in these.
    env_loop: EnvLoop<Scratch>,
}

/// The response tensors of a Reset or Step, filled row by row: one buffer per row of
/// [`OUTPUTS`] that the response carries ([num_envs, row shape] of its dtype, zeroed).
struct Outputs {
    n: usize,
    /// Per output: its bytes, None where the response leaves it out.
    data: Vec<Option<Vec<u8>>>,
    /// Per output: the bytes of one env's row.
    row_bytes: Vec<usize>,
}

impl Outputs {
    fn new(sh: &EnvShared, n: usize, with_state: bool) -> Self {
        let row_bytes: Vec<usize> = OUTPUTS.iter().map(|o| o.row_bytes(sh)).collect();
        let data = OUTPUTS
            .iter()
            .zip(&row_bytes)
            .map(|(o, &rb)| o.present(with_state).then(|| vec![0; n * rb]))
            .collect();
        Outputs { n, data, row_bytes }
    }

    /// One `RowOut` per env, borrowing the tensors' rows.
    fn rows(&mut self) -> Vec<RowOut<'_>> {
        let mut rows: Vec<[Option<&mut [u8]>; NUM_OUTPUTS]> =
            (0..self.n).map(|_| std::array::from_fn(|_| None)).collect();
        for (k, (data, &rb)) in self.data.iter_mut().zip(&self.row_bytes).enumerate() {
            if let Some(data) = data {
                let mut rest = data.as_mut_slice();
                for row in rows.iter_mut() {
                    let (head, tail) = std::mem::take(&mut rest).split_at_mut(rb);
                    row[k] = Some(head);
                    rest = tail;
                }
            }
        }
        rows.into_iter().map(RowOut::new).collect()
    }

    fn into_response(self, sh: &EnvShared, step_count: u64) -> StepResponse {
        let mut resp = StepResponse {
            step_count,
            ..Default::default()
        };
        for (o, data) in OUTPUTS.iter().zip(self.data) {
            if let Some(data) = data {
                let mut shape = vec![self.n as i64];
                shape.extend(o.row_shape(sh).iter().map(|&d| d as i64));
                *(o.field)(&mut resp) = Some(Tensor {
                    dtype: o.dtype as i32,
                    shape,
                    data: Bytes::from(data),
                });
            }
        }
        resp
    }
}

/// Builds the spec announced at creation.
pub fn build_spec(id: &str, sh: &EnvShared, filled: SessionConfig, max_bytes: u64) -> SessionSpec {
    let m = &sh.model;
    let ds = &sh.dataset;
    let tensor_spec = |name: &str, shape: Vec<i64>, cols: Vec<String>| TensorSpec {
        name: name.into(),
        shape,
        column_names: cols,
    };
    SessionSpec {
        session_id: id.into(),
        num_envs: sh.cfg.num_envs as u32,
        control_dt: sh.cfg.control_dt,
        observation: Some(tensor_spec(
            "observation",
            vec![sh.obs.dim() as i64],
            sh.obs.names.clone(),
        )),
        action: Some(tensor_spec(
            "action",
            vec![sh.actions.dim() as i64],
            sh.actions.names.clone(),
        )),
        action_low: vec![-1.0; sh.actions.dim()],
        action_high: vec![1.0; sh.actions.dim()],
        reward_components: Some(tensor_spec(
            "reward_components",
            vec![COMPONENTS.len() as i64],
            COMPONENTS.iter().map(|s| s.to_string()).collect(),
        )),
        local_features: Some(tensor_spec(
            "local_features",
            vec![sh.local_dim() as i64],
            sh.features.local_names.clone(),
        )),
        global_features: Some(tensor_spec(
            "global_features",
            vec![sh.global_dim() as i64],
            sh.features.global_names.clone(),
        )),
        global_window: sh.cfg.global_window as u32,
        config: Some(filled),
        physics_dt: sh.cfg.physics_dt,
        action_target_mid: sh.actions.mid.clone(),
        action_target_half: sh.actions.half.clone(),
        clip_names: (0..ds.num_clips())
            .map(|c| ds.clip_name(c).to_string())
            .collect(),
        clip_durations: (0..ds.num_clips()).map(|c| ds.clip_duration(c)).collect(),
        clip_loops: (0..ds.num_clips()).map(|c| ds.clip_looping(c)).collect(),
        body_names: m.bodies[1..].iter().map(|b| b.name.clone()).collect(),
        key_bodies: sh
            .obs
            .key_bodies
            .iter()
            .map(|&b| m.bodies[b].name.clone())
            .collect(),
        max_message_bytes: max_bytes,
        outputs: OUTPUTS
            .iter()
            .map(|o| OutputSpec {
                name: o.name.into(),
                dtype: o.dtype as i32,
                shape: o.row_shape(sh).iter().map(|&d| d as i64).collect(),
                presence: o.presence as i32,
            })
            .collect(),
    }
}

/// Upper bound of the encoded size of a StepResponse with states (bytes): every output's data
/// for `n` envs, plus 4096 for tags, dtypes, shapes and the step count.
pub fn response_bytes(sh: &EnvShared, n: usize) -> u64 {
    let per_env: usize = OUTPUTS.iter().map(|o| o.row_bytes(sh)).sum();
    (per_env * n) as u64 + 4096
}

/// Bytes of one sample in a SampleReference response: a Φ_L pair and, unless `local_only`,
/// a Φ_H window (float32).
pub fn sample_bytes(sh: &EnvShared, local_only: bool) -> u64 {
    let g = if local_only { 0 } else { sh.global_dim() };
    4 * (2 * sh.local_dim() + g) as u64
}

/// Bytes of one time in a QueryReference response: q, q̇ and body positions (float64) and Φ_L
/// (float32).
pub fn query_reference_bytes(sh: &EnvShared) -> u64 {
    let m = &sh.model;
    (8 * (m.nq + m.nv + 3 * (m.nbody() - 1)) + 4 * sh.local_dim()) as u64
}

/// Bytes of the clip names that every QueryReference response carries (each with its tag and
/// length).
pub fn clip_names_bytes(sh: &EnvShared) -> u64 {
    let ds = &sh.dataset;
    (0..ds.num_clips())
        .map(|c| ds.clip_name(c).len() as u64 + 6)
        .sum()
}

impl Session {
    /// A session of `sh.cfg.num_envs` envs, not reset yet.
    pub fn new(id: String, shared: Arc<EnvShared>, spec: SessionSpec) -> Self {
        let n = shared.cfg.num_envs;
        let envs = (0..n as u32)
            .into_par_iter()
            .map(|i| EnvState::new(&shared, i))
            .collect();
        Session {
            id,
            shared,
            envs,
            step_count: 0,
            sample_calls: 0,
            spec,
            env_loop: EnvLoop::new(),
        }
    }

    /// Resets the listed envs (all when empty) and reports every env's current state.
    pub fn reset(&mut self, env_ids: &[u32], with_state: bool) -> Result<StepResponse, ApiError> {
        let n = self.envs.len();
        let mut selected = vec![env_ids.is_empty(); n];
        for &i in env_ids {
            if i as usize >= n {
                return Err(ApiError::invalid(format!(
                    "env_ids holds {i}, but the session has {n} envs (ids 0..{})",
                    n - 1
                )));
            }
            selected[i as usize] = true;
        }
        if let Some(i) = (0..n).find(|&i| !selected[i] && !self.envs[i].started) {
            return Err(ApiError::precondition(format!(
                "env {i} was never reset; reset all envs (empty env_ids) before a partial reset"
            )));
        }
        let sh = &*self.shared;
        let mut out = Outputs::new(sh, n, with_state);
        let rows = out.rows();
        self.env_loop.run(
            &mut self.envs,
            rows.into_par_iter().zip(selected),
            || Scratch::new(sh),
            |env, (mut row, sel), s| {
                if sel {
                    env.begin_episode(sh, s);
                } else {
                    env.load(sh, s);
                }
                env.report(sh, s, &mut row);
            },
        );
        Ok(out.into_response(sh, self.step_count))
    }

    /// One control step of every env with `actions` ([num_envs × nu], finite).
    pub fn step(&mut self, actions: &[f64], with_state: bool) -> Result<StepResponse, ApiError> {
        if let Some(i) = self.envs.iter().position(|e| !e.started) {
            return Err(ApiError::precondition(format!(
                "session {} must be reset before it is stepped (env {i} has not been reset)",
                self.id
            )));
        }
        let sh = &*self.shared;
        let nu = sh.actions.dim();
        let n = self.envs.len();
        debug_assert_eq!(actions.len(), n * nu);
        let mut out = Outputs::new(sh, n, with_state);
        let rows = out.rows();
        self.env_loop.run(
            &mut self.envs,
            rows.into_par_iter().zip(actions.par_chunks(nu.max(1))),
            || Scratch::new(sh),
            |env, (mut row, a), s| env.step(sh, a, s, &mut row),
        );
        self.step_count += 1;
        Ok(out.into_response(sh, self.step_count))
    }

    /// `n` reference samples: (Φ_L(s_t), Φ_L(s_{t+1})) pairs at the control dt and, unless
    /// `local_only`, Φ_H windows of k frames, each with a clip drawn by weight and a uniform
    /// time placed so that every frame lies in the clip (`motion::sampling`). `seed` = 0 uses
    /// and advances the session's own stream; sample i of a call depends only on (stream, i).
    pub fn sample_reference(
        &mut self,
        n: usize,
        seed: u64,
        local_only: bool,
    ) -> SampleReferenceResponse {
        let stream_seed = if seed == 0 {
            self.sample_calls += 1;
            crate::rng::mix(self.shared.cfg.seed ^ 0x5EED_5A3F_0000_0000)
                ^ crate::rng::mix(self.sample_calls)
        } else {
            seed
        };
        let sh = &*self.shared;
        let l = sh.local_dim();
        let g = if local_only { 0 } else { sh.global_dim() };
        let mut pairs = F32Tensor::zeros(&[n, 2, l]);
        let mut windows = F32Tensor::zeros(&[n, g]);
        let dt = sh.cfg.control_dt;
        let lib = &sh.dataset.lib;
        let cfg = &sh.features.cfg;
        // One (empty) window chunk per sample also when there are no windows.
        let window_chunks: Vec<&mut [u8]> = if local_only {
            (0..n).map(|_| <&mut [u8]>::default()).collect()
        } else {
            windows.bytes.chunks_mut((4 * g).max(1)).collect()
        };
        pairs
            .bytes
            .par_chunks_mut((8 * l).max(1))
            .zip(window_chunks)
            .enumerate()
            .for_each_init(
                || {
                    (
                        ReferenceSampler::new(lib, cfg),
                        vec![0.0; 2 * l],
                        vec![0.0; g],
                    )
                },
                |(sampler, pair_buf, win_buf), (i, (pair, win))| {
                    let mut rng = stream(stream_seed, 1, i as u64);
                    let u: [f64; 4] = [rng.random(), rng.random(), rng.random(), rng.random()];
                    sampler.local_pair(lib, cfg, u[0], u[1], dt, pair_buf);
                    write_f32(pair, pair_buf);
                    if !local_only {
                        sampler.global_window(lib, cfg, u[2], u[3], dt, win_buf);
                        write_f32(win, win_buf);
                    }
                },
            );
        SampleReferenceResponse {
            local_pairs: Some(pairs.into_proto()),
            global_windows: (!local_only).then(|| windows.into_proto()),
        }
    }

    /// Reference states, body positions and Φ_L of `clip` at `times` (s).
    pub fn query_reference(&self, clip: usize, times: &[f64]) -> QueryReferenceResponse {
        let sh = &*self.shared;
        let m = &*sh.model;
        let n = times.len();
        let nb = m.nbody() - 1;
        let mut q = vec![0.0; n * m.nq];
        let mut qd = vec![0.0; n * m.nv];
        let mut bp = vec![0.0; n * nb * 3];
        let mut phi = vec![0.0; n * sh.local_dim()];
        let mut s = Scratch::new(sh);
        for (i, &t) in times.iter().enumerate() {
            s.reference(sh, clip, t);
            q[i * m.nq..(i + 1) * m.nq].copy_from_slice(&s.refd.q);
            qd[i * m.nv..(i + 1) * m.nv].copy_from_slice(&s.refd.qd);
            for (b, p) in s.refd.xpos[1..].iter().enumerate() {
                bp[(i * nb + b) * 3..(i * nb + b) * 3 + 3].copy_from_slice(&p.to_array());
            }
            let l = sh.local_dim();
            sh.features.local(m, &s.refd, &mut phi[i * l..(i + 1) * l]);
        }
        let ds = &sh.dataset;
        QueryReferenceResponse {
            q: Some(f64_tensor(&[n, m.nq], &q)),
            qd: Some(f64_tensor(&[n, m.nv], &qd)),
            body_pos: Some(f64_tensor(&[n, nb, 3], &bp)),
            local_features: Some(crate::tensor::f32_tensor(&[n, sh.local_dim()], &phi)),
            clip_names: (0..ds.num_clips())
                .map(|c| ds.clip_name(c).to_string())
                .collect(),
        }
    }
}
