//! Inverse-kinematics refinement on keypoints: damped least squares (Levenberg–Marquardt),
//! box-constrained to the joint limits by projection.
//!
//! Residual `e` stacks `w_k (x̂_k − x_k(q))` for position targets and
//! `w_r log(R̂ R(q)⁻¹)` (world rotation vector) for orientation targets, and a prior
//! `μ (q_ref − q)` on the hinges (`q_ref` = the starting point). One step solves
//!   (JᵀJ + λ I) Δ = Jᵀ e
//! with `J` from [`sim::jacobian::point_jacobian`], applies `Δ` (free joint: world position,
//! body-frame rotation `quat ← quat · exp(Δω)`; hinges: `q += Δ`, then clamped to the range,
//! and with a speed bound ([`Priors::max_step`]) also to `[q_prev − δ, q_prev + δ]`), and
//! keeps the step only if the cost `|e|²` drops; otherwise `λ` grows ×10.

// Index loops over parallel per-body / per-dof arrays read like the equations.
#![allow(clippy::needless_range_loop)]

use super::rig::TargetRig;
use crate::quat::{exp, log};
use glam::{DQuat, DVec3};
use sim::jacobian::point_jacobian;
use sim::model::JointKind;
use sim::Data;

/// A body that should reach `target` with `weight`: a world point ([`PointTarget`]) or a world
/// orientation ([`OrientTarget`]).
#[derive(Debug, Clone, Copy)]
pub struct Target<T> {
    /// The body (model index) whose origin or orientation is driven.
    pub body: usize,
    /// Where it should be: a world point (m) or a world orientation.
    pub target: T,
    /// Weight `w` of the residual `e` in the cost `w² ‖e‖²` (1 for points; metres per radian
    /// for orientations, so both residuals are lengths).
    pub weight: f64,
}

/// A point of a body that should be at `target` (world, m).
pub type PointTarget = Target<DVec3>;

/// A body whose world orientation should be `target`; `weight` in metres per radian.
pub type OrientTarget = Target<DQuat>;

impl<T: Copy> Target<T> {
    /// One target per (body, target) pair, all with `weight`.
    pub fn list(bodies: &[usize], targets: &[T], weight: f64) -> Vec<Self> {
        bodies
            .iter()
            .zip(targets)
            .map(|(&body, &target)| Self {
                body,
                target,
                weight,
            })
            .collect()
    }
}

/// Weight of the prior that keeps hinge angles near the rotation-transfer solution (m per
/// rad): it makes each frame's problem well posed, so the solution is continuous in time.
pub const PRIOR_WEIGHT: f64 = 0.03;

/// The priors of [`Ik::solve`] besides the targets.
#[derive(Debug, Clone, Copy, Default)]
pub struct Priors<'a> {
    /// `q_ref` of the prior `μ (q_ref − q)` ([`PRIOR_WEIGHT`]); `None`: the starting point.
    pub reference: Option<&'a [f64]>,
    /// The previous frame's solution `q_prev` and the weight `μ_t` (m per rad) of the temporal
    /// prior `μ_t (q_prev − q)` on the hinges: motion that the targets do not determine (a
    /// twist, a gimbal direction) then stays where it was instead of following the
    /// per-frame solution from one branch to another.
    pub previous: Option<(&'a [f64], f64)>,
    /// Per joint (model joint index), the most a hinge may move from `previous` in this frame
    /// (rad): the box `[q_prev − δ, q_prev + δ] ∩ range` replaces the range. Needs `previous`.
    pub max_step: Option<&'a [f64]>,
}

/// Scratch for [`Ik::solve`], sized once per model.
pub struct Ik {
    jl: Vec<DVec3>,
    ja: Vec<DVec3>,
    jt: Vec<f64>,
    a: Vec<f64>,
    g: Vec<f64>,
    trial: Vec<f64>,
    prior: Vec<f64>,
    previous: Vec<f64>,
    previous_weight: f64,
    /// Per joint, the hinge's box of this solve (its range, or narrowed by a speed bound).
    bounds: Vec<[f64; 2]>,
}

impl Ik {
    /// Scratch for a model with `nv` dofs.
    pub fn new(nv: usize) -> Self {
        Ik {
            jl: vec![DVec3::ZERO; nv],
            ja: vec![DVec3::ZERO; nv],
            jt: Vec::new(),
            a: vec![0.0; nv * nv],
            g: vec![0.0; nv],
            trial: Vec::new(),
            prior: Vec::new(),
            previous: Vec::new(),
            previous_weight: 0.0,
            bounds: Vec::new(),
        }
    }

    /// Runs up to `iterations` LM steps from `q` (updated in place, always within limits)
    /// with the priors `priors`; dofs marked in `frozen` do not move.
    /// `data` is scratch; on return it holds the kinematics of `q`. Returns the final cost.
    #[allow(clippy::too_many_arguments)]
    pub fn solve(
        &mut self,
        rig: &TargetRig,
        data: &mut Data,
        q: &mut [f64],
        points: &[PointTarget],
        orients: &[OrientTarget],
        iterations: usize,
        frozen: Option<&[bool]>,
        priors: &Priors,
    ) -> f64 {
        let m = rig.model;
        let nv = m.nv;
        let mut lambda = 1e-4;
        self.prior.clear();
        self.prior.extend_from_slice(priors.reference.unwrap_or(q));
        self.previous.clear();
        self.previous_weight = 0.0;
        if let Some((prev, w)) = priors.previous {
            self.previous.extend_from_slice(prev);
            self.previous_weight = w;
        }
        self.bounds.clear();
        self.bounds
            .extend((0..m.joints.len()).map(|j| rig.range(j)));
        if let (Some(step), Some((prev, _))) = (priors.max_step, priors.previous) {
            for (j, joint) in m.joints.iter().enumerate() {
                if joint.kind == JointKind::Hinge {
                    let (p, r) = (prev[joint.qpos_adr], self.bounds[j]);
                    // Never empty: q_prev lies within the range.
                    self.bounds[j] = [(p - step[j]).max(r[0]), (p + step[j]).min(r[1])];
                }
            }
            // Start inside the box, so every step the solver takes stays inside it.
            clamp_hinges(m, &self.bounds, q);
        }
        let mut cost = self.linearise(rig, data, q, points, orients);
        for _ in 0..iterations {
            // A = JᵀJ + λI, g = Jᵀe (built by linearise in self.a / self.g).
            let mut a = self.a.clone();
            for i in 0..nv {
                a[i * nv + i] += lambda;
                if frozen.is_some_and(|f| f[i]) {
                    // A frozen dof: its row and column are decoupled and its step is zero.
                    for j in 0..nv {
                        a[i * nv + j] = 0.0;
                        a[j * nv + i] = 0.0;
                    }
                    a[i * nv + i] = 1.0;
                }
            }
            let mut delta = self.g.clone();
            if let Some(f) = frozen {
                for i in 0..nv {
                    if f[i] {
                        delta[i] = 0.0;
                    }
                }
            }
            if !cholesky_solve(&mut a, &mut delta, nv) {
                lambda *= 10.0;
                continue;
            }
            self.trial.clear();
            self.trial.extend_from_slice(q);
            apply_step(rig, &mut self.trial, &delta);
            clamp_hinges(m, &self.bounds, &mut self.trial);
            let trial = std::mem::take(&mut self.trial);
            let c = self.linearise(rig, data, &trial, points, orients);
            if c < cost {
                q.copy_from_slice(&trial);
                cost = c;
                lambda = (lambda * 0.3).max(1e-7);
            } else {
                lambda *= 10.0;
                // Restore the linearisation at q.
                self.linearise(rig, data, q, points, orients);
            }
            self.trial = trial;
        }
        data.q.copy_from_slice(q);
        sim::kinematics::forward_kinematics(m, data);
        cost
    }

    /// FK at `q`, then `self.a = JᵀJ`, `self.g = Jᵀe`; returns `|e|²`.
    fn linearise(
        &mut self,
        rig: &TargetRig,
        data: &mut Data,
        q: &[f64],
        points: &[PointTarget],
        orients: &[OrientTarget],
    ) -> f64 {
        let m = rig.model;
        let nv = m.nv;
        data.q.copy_from_slice(q);
        sim::kinematics::forward_kinematics(m, data);
        self.a.fill(0.0);
        self.g.fill(0.0);
        let mut cost = 0.0;
        let rows =
            |jac: &[DVec3], e: DVec3, w: f64, a: &mut [f64], g: &mut [f64], jt: &mut Vec<f64>| {
                // Three rows: w·jac[i].k, residual w·e.k.
                for k in 0..3 {
                    jt.clear();
                    jt.extend(jac.iter().map(|c| w * c[k]));
                    let r = w * e[k];
                    for i in 0..nv {
                        let ji = jt[i];
                        if ji == 0.0 {
                            continue;
                        }
                        g[i] += ji * r;
                        for j in 0..nv {
                            a[i * nv + j] += ji * jt[j];
                        }
                    }
                }
            };
        for p in points {
            let x = data.xpos[p.body];
            point_jacobian(m, data, p.body, x, &mut self.jl, &mut self.ja);
            let e = p.target - x;
            cost += p.weight * p.weight * e.length_squared();
            rows(
                &self.jl,
                e,
                p.weight,
                &mut self.a,
                &mut self.g,
                &mut self.jt,
            );
        }
        // Prior rows μ (q_ref − q) on the hinges and slides.
        let mu2 = PRIOR_WEIGHT * PRIOR_WEIGHT;
        for joint in &m.joints {
            if matches!(joint.kind, JointKind::Hinge | JointKind::Slide) {
                let (qa, da) = (joint.qpos_adr, joint.dof_adr);
                let e = self.prior.get(qa).map_or(0.0, |p| p - q[qa]);
                cost += mu2 * e * e;
                self.a[da * nv + da] += mu2;
                self.g[da] += mu2 * e;
            }
        }
        // Temporal prior rows μ_t (q_prev − q) on the hinges; on a free joint's orientation
        // the rows μ_t log(R⁻¹ R_prev) and μ log(R⁻¹ R_ref) (body frame, the frame of its
        // angular dofs), so that the root does not turn where only the limbs should.
        let mt2 = self.previous_weight * self.previous_weight;
        if mt2 > 0.0 {
            for joint in &m.joints {
                let (qa, da) = (joint.qpos_adr, joint.dof_adr);
                match joint.kind {
                    JointKind::Hinge => {
                        let e = self.previous[qa] - q[qa];
                        cost += mt2 * e * e;
                        self.a[da * nv + da] += mt2;
                        self.g[da] += mt2 * e;
                    }
                    JointKind::Free => {
                        let r = sim::data::quat_from_q(q, qa + 3);
                        for (target, w2) in [(&self.previous, mt2), (&self.prior, mu2)] {
                            let e = log(r.inverse() * sim::data::quat_from_q(target, qa + 3));
                            cost += w2 * e.length_squared();
                            for k in 0..3 {
                                let d = da + 3 + k;
                                self.a[d * nv + d] += w2;
                                self.g[d] += w2 * e[k];
                            }
                        }
                    }
                    _ => {}
                }
            }
        }
        for o in orients {
            let x = data.xpos[o.body];
            point_jacobian(m, data, o.body, x, &mut self.jl, &mut self.ja);
            let e = log(o.target * data.xquat[o.body].inverse());
            cost += o.weight * o.weight * e.length_squared();
            rows(
                &self.ja,
                e,
                o.weight,
                &mut self.a,
                &mut self.g,
                &mut self.jt,
            );
        }
        cost
    }
}

/// Each hinge of `q` clamped to its `bounds` entry (per model joint).
fn clamp_hinges(m: &sim::Model, bounds: &[[f64; 2]], q: &mut [f64]) {
    for (joint, b) in m.joints.iter().zip(bounds) {
        if joint.kind == JointKind::Hinge {
            q[joint.qpos_adr] = q[joint.qpos_adr].clamp(b[0], b[1]);
        }
    }
}

/// `q ← q ⊕ Δ`, then hinges clamped to their ranges.
pub fn apply_step(rig: &TargetRig, q: &mut [f64], delta: &[f64]) {
    for (j, joint) in rig.model.joints.iter().enumerate() {
        let (qa, da) = (joint.qpos_adr, joint.dof_adr);
        match joint.kind {
            JointKind::Free => {
                for k in 0..3 {
                    q[qa + k] += delta[da + k];
                }
                let w = DVec3::new(delta[da + 3], delta[da + 4], delta[da + 5]);
                let r = sim::data::quat_from_q(q, qa + 3) * exp(w);
                sim::data::quat_to_q(r.normalize(), q, qa + 3);
            }
            JointKind::Ball => {
                let w = DVec3::new(delta[da], delta[da + 1], delta[da + 2]);
                let r = sim::data::quat_from_q(q, qa) * exp(w);
                sim::data::quat_to_q(r.normalize(), q, qa);
            }
            JointKind::Hinge | JointKind::Slide => {
                let r = rig.range(j);
                q[qa] = (q[qa] + delta[da]).clamp(r[0], r[1]);
            }
        }
    }
}

/// Solves `A x = b` in place for symmetric positive-definite `A` (n × n, row-major) by
/// Cholesky factorisation; `false` when `A` is not positive definite.
fn cholesky_solve(a: &mut [f64], b: &mut [f64], n: usize) -> bool {
    for j in 0..n {
        let mut d = a[j * n + j];
        for k in 0..j {
            d -= a[j * n + k] * a[j * n + k];
        }
        if d.is_nan() || d <= 0.0 {
            return false;
        }
        let d = d.sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for k in 0..j {
                s -= a[i * n + k] * a[j * n + k];
            }
            a[i * n + j] = s / d;
        }
    }
    for i in 0..n {
        let mut s = b[i];
        for k in 0..i {
            s -= a[i * n + k] * b[k];
        }
        b[i] = s / a[i * n + i];
    }
    for i in (0..n).rev() {
        let mut s = b[i];
        for k in i + 1..n {
            s -= a[k * n + i] * b[k];
        }
        b[i] = s / a[i * n + i];
    }
    true
}
