//! QueryDynamics: smooth dynamics of given states, for tests and tools.
//!
//! Per state: M(q) (CRBA, armature included), the bias C(q, q̇) = RNEA(q, q̇, 0) with gravity
//! (MuJoCo's `qfrc_bias`), qacc = M⁻¹ (τ + passive − C) (ABA, no actuators, no contacts;
//! MuJoCo's unconstrained `qacc` with `qfrc_applied` = τ) and world body positions.

use crate::error::ApiError;
use crate::pb::{QueryDynamicsRequest, QueryDynamicsResponse};
use crate::tensor::{decode_f64, f64_tensor, leading_dim};
use rayon::prelude::*;
use sim::{crba, forward, rnea, Data, Model};

/// A validated request: n states of q (n × nq), q̇ and τ (n × nv).
pub struct States {
    /// Number of states.
    pub n: usize,
    /// `n × nq` positions (MuJoCo `qpos` layout).
    pub q: Vec<f64>,
    /// `n × nv` velocities (MuJoCo `qvel` layout).
    pub qd: Vec<f64>,
    /// `n × nv` generalized forces (N·m or N per dof).
    pub tau: Vec<f64>,
}

/// The number of states of the request (q's leading dimension), at least 1 and at most
/// `max_n`.
pub fn count(req: &QueryDynamicsRequest, model: &Model, max_n: usize) -> Result<usize, ApiError> {
    let n = leading_dim(req.q.as_ref(), "q", &[model.nq])?;
    if n == 0 {
        return Err(ApiError::invalid("q holds no state (shape [0, nq])"));
    }
    if n > max_n {
        return Err(ApiError::exhausted(format!(
            "q holds {n} states, over the limit of {max_n} per request"
        )));
    }
    Ok(n)
}

/// Validates the request against `model` and `max_n` states.
pub fn decode(req: &QueryDynamicsRequest, model: &Model, max_n: usize) -> Result<States, ApiError> {
    let n = count(req, model, max_n)?;
    let q = decode_f64(req.q.as_ref(), "q", &[n, model.nq])?;
    let qd = decode_f64(req.qd.as_ref(), "qd", &[n, model.nv])?;
    let tau = match &req.tau {
        None => vec![0.0; n * model.nv],
        Some(t) => decode_f64(Some(t), "tau", &[n, model.nv])?,
    };
    Ok(States { n, q, qd, tau })
}

/// Bytes of one state's rows in a response: M (nv × nv), bias and qacc (nv each) and body
/// positions (nbody − 1 × 3), float64.
pub fn response_bytes_per_state(model: &Model) -> u64 {
    let (nv, nb) = (model.nv, model.nbody() - 1);
    8 * (nv * nv + 2 * nv + 3 * nb) as u64
}

/// Computes the response on the current rayon pool; a state whose results are not finite (q,
/// q̇ or τ too large, e.g. 1e300) is refused with INVALID_ARGUMENT naming it.
pub fn compute(
    model: &Model,
    n: usize,
    q: &[f64],
    qd: &[f64],
    tau: &[f64],
) -> Result<QueryDynamicsResponse, ApiError> {
    let (nq, nv, nb) = (model.nq, model.nv, model.nbody() - 1);
    let mut mm = vec![0.0; n * nv * nv];
    let mut bias = vec![0.0; n * nv];
    let mut qacc = vec![0.0; n * nv];
    let mut pos = vec![0.0; n * nb * 3];
    mm.par_chunks_mut(nv * nv)
        .zip(bias.par_chunks_mut(nv))
        .zip(qacc.par_chunks_mut(nv))
        .zip(pos.par_chunks_mut(nb * 3))
        .enumerate()
        .for_each_init(
            || Data::new(model),
            |data, (i, (((mm, bias), qacc), pos))| {
                data.q.copy_from_slice(&q[i * nq..(i + 1) * nq]);
                data.qd.copy_from_slice(&qd[i * nv..(i + 1) * nv]);
                data.qfrc_applied
                    .copy_from_slice(&tau[i * nv..(i + 1) * nv]);
                data.qfrc_actuator.fill(0.0);
                forward::forward_dynamics_aba(model, data);
                crba::mass_matrix(model, data);
                rnea::compute_bias(model, data);
                mm.copy_from_slice(&data.qm);
                bias.copy_from_slice(&data.qfrc_bias);
                qacc.copy_from_slice(&data.qacc);
                for (b, p) in data.xpos[1..].iter().enumerate() {
                    pos[3 * b..3 * b + 3].copy_from_slice(&p.to_array());
                }
            },
        );
    let outputs = [
        ("mass_matrix", &mm[..], nv * nv),
        ("bias", &bias[..], nv),
        ("qacc", &qacc[..], nv),
        ("body_pos", &pos[..], nb * 3),
    ];
    let inputs = [("q", q, nq), ("qd", qd, nv), ("tau", tau, nv)];
    if let Some(e) = first_non_finite(n, &outputs, &inputs) {
        return Err(e);
    }
    Ok(QueryDynamicsResponse {
        mass_matrix: Some(f64_tensor(&[n, nv, nv], &mm)),
        bias: Some(f64_tensor(&[n, nv], &bias)),
        qacc: Some(f64_tensor(&[n, nv], &qacc)),
        body_pos: Some(f64_tensor(&[n, nb, 3], &pos)),
    })
}

/// (name, values of all states, values per state) of one tensor.
type Rows<'a> = (&'static str, &'a [f64], usize);

/// State `i`'s values of `rows`.
fn row<'a>(rows: &Rows<'a>, i: usize) -> &'a [f64] {
    let (_, values, len) = *rows;
    &values[i * len..(i + 1) * len]
}

/// The error of the first of `n` states with a non-finite output: it names the state, the
/// output and its first bad value, with the largest magnitudes of the state's inputs.
fn first_non_finite(n: usize, outputs: &[Rows<'_>], inputs: &[Rows<'_>]) -> Option<ApiError> {
    let bad = |i: usize| {
        outputs.iter().find_map(|out| {
            let k = row(out, i).iter().position(|v| !v.is_finite())?;
            Some((out.0, k, row(out, i)[k]))
        })
    };
    let i = (0..n).into_par_iter().find_first(|&i| bad(i).is_some())?;
    let (field, k, v) = bad(i)?;
    let largest: Vec<String> = inputs
        .iter()
        .map(|input| {
            let m = row(input, i).iter().fold(0.0f64, |m, v| m.max(v.abs()));
            format!("|{}| <= {m:e}", input.0)
        })
        .collect();
    Some(ApiError::invalid(format!(
        "state {i}: {field} is not finite ({v} at its value {k}); the state's q, qd or tau are \
         too large for finite dynamics ({})",
        largest.join(", ")
    )))
}
