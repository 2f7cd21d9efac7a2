//! The motion library: clips on one model, with weights, interpolation, velocities and loops.
//!
//! # Interpolation
//! The reference state at a time `τ` inside a clip blends frames `i = ⌊τ·fps⌋` and `i + 1`
//! with `α = τ·fps − i`, joint group by joint group ([`JointGroup`]):
//! - free joint: position `p = (1 − α) p_i + α p_{i+1}`, quaternion `slerp(q_i, q_{i+1}, α)`;
//! - ball joint: `slerp`;
//! - **hinge triple** (a spherical joint written as three serial hinges): each frame's angles
//!   give a rotation `R = Rot(a₁,θ₁)·Rot(a₂,θ₂)·Rot(a₃,θ₃)` (angles measured from `qpos0`); the
//!   two rotations are slerped and the result converted back to the triple's angles (intrinsic
//!   XYZ Euler in the triple's axis order, [`crate::quat::TripleAxes::to_angles_ranged`]): of the two Euler
//!   branches and 2π shifts, one inside the joint range, nearest to the linear blend of the two
//!   frames' angles (so angles stay continuous), then clamped to the joint range widened to
//!   include both frames' values (the data is never clamped, but an interpolated angle never
//!   leaves the range unless a frame does);
//! - other hinges and slides: linear interpolation.
//!
//! At a frame time (`α = 0` or `1`) the frame is returned exactly.
//!
//! # Velocities
//! `qd` at the frames is computed once per clip by [`crate::velocity::frame_velocities`]
//! (central differences at the clip rate, continuous across a loop). Between frames, `qd`
//! is the linear blend of the two frames' velocities with the same `α` (so integrating `qd` over
//! a frame interval is the trapezoid rule on the frame velocities).
//!
//! # Loops
//! A looping clip's **cycle transform** ([`Cycle`]) is the planar rigid motion (turn about z,
//! horizontal shift) that takes the root of frame 0 to the root of the last frame: the heading
//! change `Δψ` (only if `|Δψ| > TURN_THRESHOLD`, smaller changes being mocap noise that would
//! bend a straight walk into a circle) and the horizontal displacement. At time
//! `t = n·D + τ` (`D` = duration, `0 ≤ τ < D`) the state is the clip's state at `τ` with the
//! `n`-th power of the cycle transform applied to the root position (x, y), its orientation
//! (turned by `n·Δψ`) and its world linear velocity; the root height and all joints are the
//! clip's. Non-looping clips clamp `t` to `[0, D]`.

use crate::clip::{Clip, JointGroup, JointLayout, MotionError};
use crate::cycle::Cycle;
use crate::quat::{rotate_z, slerp, yaw_quat};
use crate::velocity::frame_velocities_in_cycle;
use glam::{DQuat, DVec3};
use sim::data::{quat_from_q, quat_to_q};
use sim::Model;
use std::sync::Arc;

/// Most frame intervals a resampled or cut clip may have ([`MotionLibrary::cut_clip`]): 2^20,
/// 9.7 h at 30 Hz, 290 MB of `q` for a 35-value humanoid. A longer request (an absurd rate or
/// duration from a corrupt file) is an error, never an allocation of that size.
pub const MAX_RESAMPLED_FRAMES: usize = 1 << 20;

/// Derived data of one clip.
#[derive(Clone, Debug)]
struct ClipData {
    /// `T × nv` velocities at the frames.
    qd: Vec<f64>,
    cycle: Cycle,
    /// `T × (hinge triples)` rotations of the layout's triples at the frames
    /// ([`triple_rotations`]), so that interpolating between two frames costs no `to_quat`.
    triple_rot: Vec<DQuat>,
}

/// Clips on one model, with normalised weights; see the module docs for the interpolation,
/// velocity and loop conventions.
#[derive(Clone, Debug)]
pub struct MotionLibrary {
    model: Arc<Model>,
    layout: JointLayout,
    clips: Vec<Clip>,
    data: Vec<ClipData>,
    weights: ClipWeights,
}

/// A categorical distribution over clips: normalised weights and their cumulative sums, drawn
/// from with a caller-supplied uniform number (the caller owns the RNG).
#[derive(Clone, Debug, PartialEq)]
pub struct ClipWeights {
    /// Normalised weights (sum 1).
    weights: Vec<f64>,
    /// Cumulative weights; from the last clip of positive weight on they are exactly 1, so a
    /// clip of weight 0 is never drawn.
    cumulative: Vec<f64>,
    /// The last clip of positive weight (what `u` >= 1 draws).
    last_positive: usize,
}

impl ClipWeights {
    /// Normalises `weights`: each must be finite and >= 0, and their sum > 0. The error says
    /// which weight is wrong (by index) and why.
    pub fn new(weights: &[f64]) -> Result<Self, String> {
        if weights.is_empty() {
            return Err("no clip weights".into());
        }
        if let Some((i, w)) = weights
            .iter()
            .enumerate()
            .find(|(_, w)| !(w.is_finite() && **w >= 0.0))
        {
            return Err(format!(
                "weight {i} is {w}; weights must be finite and >= 0"
            ));
        }
        let total: f64 = weights.iter().sum();
        if !(total > 0.0 && total.is_finite()) {
            return Err(format!(
                "the weights sum to {total}; at least one must be > 0"
            ));
        }
        let mut acc = 0.0;
        let mut out = ClipWeights {
            weights: Vec::with_capacity(weights.len()),
            cumulative: Vec::with_capacity(weights.len()),
            last_positive: weights.iter().rposition(|&w| w > 0.0).unwrap_or(0),
        };
        for w in weights {
            out.weights.push(w / total);
            acc += w / total;
            out.cumulative.push(acc);
        }
        for c in &mut out.cumulative[out.last_positive..] {
            *c = 1.0;
        }
        Ok(out)
    }

    /// Number of clips the distribution is over.
    pub fn len(&self) -> usize {
        self.weights.len()
    }

    /// Whether it has no clips (never, for one built by [`ClipWeights::new`]).
    pub fn is_empty(&self) -> bool {
        self.weights.is_empty()
    }

    /// Normalised weight of clip `i`.
    pub fn weight(&self, i: usize) -> f64 {
        self.weights[i]
    }

    /// All normalised weights, by clip index.
    pub fn as_slice(&self) -> &[f64] {
        &self.weights
    }

    /// The clip drawn by `u` uniform in [0, 1): the first whose cumulative weight exceeds `u`.
    /// A non-finite `u` counts as 0.
    pub fn sample(&self, u: f64) -> usize {
        let u = if u.is_finite() { u } else { 0.0 };
        let i = self.cumulative.partition_point(|&c| c <= u);
        i.min(self.last_positive)
    }
}

impl MotionLibrary {
    /// A library of `clips` with sampling weights (normalised here). Every clip must match the
    /// model's `nq`/`nv` and have finite values; every weight must be positive and finite.
    pub fn new(model: Arc<Model>, clips: Vec<(Clip, f64)>) -> Result<Self, MotionError> {
        if clips.is_empty() {
            return Err(MotionError::Config(
                "a motion library needs at least one clip".into(),
            ));
        }
        let layout = JointLayout::new(&model);
        for (clip, w) in &clips {
            clip.validate(&model)?;
            if !(w.is_finite() && *w > 0.0) {
                return Err(MotionError::clip(
                    &clip.name,
                    None,
                    format!("weight {w} is not a positive number"),
                ));
            }
        }
        let raw: Vec<f64> = clips.iter().map(|(_, w)| *w).collect();
        let weights = ClipWeights::new(&raw).map_err(MotionError::Config)?;
        let mut lib = MotionLibrary {
            model,
            layout,
            clips: Vec::with_capacity(clips.len()),
            data: Vec::with_capacity(clips.len()),
            weights,
        };
        for (clip, _) in clips {
            let cycle = Cycle::of(&lib.layout, &clip);
            let qd = frame_velocities_in_cycle(&lib.layout, &clip, &cycle);
            let triple_rot = (0..clip.num_frames())
                .flat_map(|f| triple_rotations(&lib.layout, clip.frame(f)))
                .collect();
            lib.clips.push(clip);
            lib.data.push(ClipData {
                qd,
                cycle,
                triple_rot,
            });
        }
        Ok(lib)
    }

    /// The model every clip is on.
    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    /// The joint grouping used for interpolation.
    pub fn layout(&self) -> &JointLayout {
        &self.layout
    }

    /// Number of clips (at least 1).
    pub fn num_clips(&self) -> usize {
        self.clips.len()
    }

    /// Clip `i` as given to [`MotionLibrary::new`].
    pub fn clip(&self, i: usize) -> &Clip {
        &self.clips[i]
    }

    /// Normalised weight of clip `i` (the weights sum to 1).
    pub fn weight(&self, i: usize) -> f64 {
        self.weights.weight(i)
    }

    /// The clip distribution of the dataset (its normalised weights).
    pub fn weights(&self) -> &ClipWeights {
        &self.weights
    }

    /// Velocities of clip `i` at its frames (`T × nv`, see the module docs).
    pub fn frame_velocities_of(&self, i: usize) -> &[f64] {
        &self.data[i].qd
    }

    /// The cycle transform of clip `i` (zero for non-looping clips).
    pub fn cycle(&self, i: usize) -> &Cycle {
        &self.data[i].cycle
    }

    /// A clip index drawn by weight from `u` uniform in [0, 1) (the caller owns the RNG).
    pub fn sample_clip(&self, u: f64) -> usize {
        self.weights.sample(u)
    }

    /// Reference state at time `t` (s) of clip `clip`: `q` (nq) and `qd` (nv), see the module
    /// docs. Looping clips repeat with the root advanced per cycle; non-looping clips clamp `t`
    /// to `[0, duration]`. Allocates nothing.
    pub fn state_at(&self, clip: usize, t: f64, q: &mut [f64], qd: &mut [f64]) {
        let c = &self.clips[clip];
        let d = c.duration();
        let t = if t.is_finite() { t } else { 0.0 };
        let (n, tau) = if c.looping && d > 0.0 {
            let n = (t / d).floor();
            (n, (t - n * d).clamp(0.0, d))
        } else {
            (0.0, t.clamp(0.0, d))
        };
        self.eval(clip, tau, q, qd);
        if n != 0.0 {
            self.apply_cycles(clip, n, q, qd);
        }
    }

    /// State at `τ ∈ [0, D]` inside the clip's first cycle (no loop transform).
    fn eval(&self, clip: usize, tau: f64, q: &mut [f64], qd: &mut [f64]) {
        let c = &self.clips[clip];
        let (nq, nv) = (c.nq, c.nv);
        let frames = c.num_frames();
        let vel = &self.data[clip].qd;
        if frames == 1 {
            q.copy_from_slice(c.frame(0));
            qd.copy_from_slice(&vel[..nv]);
            return;
        }
        let mut x = tau * c.fps;
        if (x - x.round()).abs() < 1e-9 {
            x = x.round();
        }
        let i = (x.floor().max(0.0) as usize).min(frames - 2);
        let alpha = (x - i as f64).clamp(0.0, 1.0);
        let (qa, qb) = (c.frame(i), c.frame(i + 1));
        let (va, vb) = (&vel[i * nv..(i + 1) * nv], &vel[(i + 1) * nv..(i + 2) * nv]);
        if alpha == 0.0 {
            q.copy_from_slice(qa);
            qd.copy_from_slice(va);
            return;
        }
        if alpha == 1.0 {
            q.copy_from_slice(qb);
            qd.copy_from_slice(vb);
            return;
        }
        debug_assert_eq!(q.len(), nq);
        for k in 0..nv {
            qd[k] = (1.0 - alpha) * va[k] + alpha * vb[k];
        }
        let rot = &self.data[clip].triple_rot;
        let triples = rot.len() / frames;
        let (ra, rb) = (
            &rot[i * triples..(i + 1) * triples],
            &rot[(i + 1) * triples..(i + 2) * triples],
        );
        interpolate_q(&self.layout, qa, qb, ra, rb, alpha, q);
    }

    /// Applies `n` cycle transforms to the root of `(q, qd)`.
    fn apply_cycles(&self, clip: usize, n: f64, q: &mut [f64], qd: &mut [f64]) {
        let Some((qa, da)) = self.layout.free_joint() else {
            return;
        };
        let cyc = &self.data[clip].cycle;
        let (x, y) = cyc.apply(n, q[qa], q[qa + 1]);
        q[qa] = x;
        q[qa + 1] = y;
        if cyc.yaw != 0.0 {
            let turn = n * cyc.yaw;
            let rot = yaw_quat(turn) * quat_from_q(q, qa + 3);
            quat_to_q(rot, q, qa + 3);
            let v = rotate_z(turn, DVec3::new(qd[da], qd[da + 1], qd[da + 2]));
            qd[da] = v.x;
            qd[da + 1] = v.y;
            qd[da + 2] = v.z;
        }
    }

    /// Clip `i` resampled at `fps` (Hz) over its whole duration, with this library's
    /// interpolation. The rate is adjusted so the duration holds a whole number of frame
    /// intervals (`n = max(1, round(D·fps))`, rate `n / D`), so a looping clip stays a loop and the
    /// duration is kept exactly.
    pub fn resampled_clip(&self, i: usize, fps: f64) -> Result<Clip, MotionError> {
        let c = &self.clips[i];
        self.cut_clip(i, 0.0, c.duration(), fps, c.looping, c.name.clone())
    }

    /// The part `[start, end]` (s) of clip `i`, sampled at about `fps` (adjusted as in
    /// [`Self::resampled_clip`]), as a new clip.
    pub fn cut_clip(
        &self,
        i: usize,
        start: f64,
        end: f64,
        fps: f64,
        looping: bool,
        name: String,
    ) -> Result<Clip, MotionError> {
        let c = &self.clips[i];
        let d = c.duration();
        if !(fps.is_finite() && fps > 0.0) {
            return Err(MotionError::clip(
                &c.name,
                None,
                format!("resampling rate {fps} is not a positive number"),
            ));
        }
        if !(start.is_finite() && end.is_finite() && 0.0 <= start && start < end && end <= d + 1e-9)
        {
            return Err(MotionError::clip(
                &c.name,
                None,
                format!("time range [{start}, {end}] s is not inside [0, {d}] s"),
            ));
        }
        let end = end.min(d);
        let span = end - start;
        let intervals = (span * fps).round();
        // Also refuses NaN (`span * fps` of an infinite rate and a zero span).
        if intervals.is_nan() || intervals > MAX_RESAMPLED_FRAMES as f64 {
            return Err(MotionError::clip(
                &c.name,
                None,
                format!("{span} s at {fps} Hz is more than {MAX_RESAMPLED_FRAMES} frames"),
            ));
        }
        let n = (intervals as usize).max(1);
        let rate = n as f64 / span;
        let mut frames = vec![0.0; (n + 1) * c.nq];
        let mut qd = vec![0.0; c.nv];
        for k in 0..=n {
            let tau = if k == n { end } else { start + k as f64 / rate };
            self.eval(i, tau, &mut frames[k * c.nq..(k + 1) * c.nq], &mut qd);
        }
        Ok(Clip {
            name,
            fps: rate,
            nq: c.nq,
            nv: c.nv,
            frames,
            looping,
        })
    }

    /// The library with every clip resampled at `fps` ([`Self::resampled_clip`]), same weights.
    pub fn resample(&self, fps: f64) -> Result<Self, MotionError> {
        let clips = (0..self.num_clips())
            .map(|i| Ok((self.resampled_clip(i, fps)?, self.weights.weight(i))))
            .collect::<Result<Vec<_>, MotionError>>()?;
        Self::new(self.model.clone(), clips)
    }
}

/// The rotation `axes.to_quat(θ − q0)` of each hinge triple of `layout` at the pose `q`, in the
/// layout's order of triples.
pub fn triple_rotations<'a>(
    layout: &'a JointLayout,
    q: &'a [f64],
) -> impl Iterator<Item = DQuat> + 'a {
    layout.groups.iter().filter_map(move |g| match *g {
        JointGroup::Triple { qadr, q0, axes, .. } => {
            Some(axes.to_quat([q[qadr[0]] - q0[0], q[qadr[1]] - q0[1], q[qadr[2]] - q0[2]]))
        }
        _ => None,
    })
}

/// `q = interp(qa, qb, α)` group by group (module docs), given the rotations of the hinge
/// triples at `qa` and `qb` ([`triple_rotations`]). Allocates nothing.
fn interpolate_q(
    layout: &JointLayout,
    qa: &[f64],
    qb: &[f64],
    rot_a: &[DQuat],
    rot_b: &[DQuat],
    alpha: f64,
    q: &mut [f64],
) {
    let mut triple = 0;
    for g in &layout.groups {
        match *g {
            JointGroup::Free { qadr, .. } => {
                for k in 0..3 {
                    q[qadr + k] = (1.0 - alpha) * qa[qadr + k] + alpha * qb[qadr + k];
                }
                let r = slerp(quat_from_q(qa, qadr + 3), quat_from_q(qb, qadr + 3), alpha);
                quat_to_q(r, q, qadr + 3);
            }
            JointGroup::Ball { qadr, .. } => {
                let r = slerp(quat_from_q(qa, qadr), quat_from_q(qb, qadr), alpha);
                quat_to_q(r, q, qadr);
            }
            JointGroup::Triple {
                qadr,
                q0,
                axes,
                range,
                ..
            } => {
                let ta = [
                    qa[qadr[0]] - q0[0],
                    qa[qadr[1]] - q0[1],
                    qa[qadr[2]] - q0[2],
                ];
                let tb = [
                    qb[qadr[0]] - q0[0],
                    qb[qadr[1]] - q0[1],
                    qb[qadr[2]] - q0[2],
                ];
                let near = [
                    ta[0] + alpha * (tb[0] - ta[0]),
                    ta[1] + alpha * (tb[1] - ta[1]),
                    ta[2] + alpha * (tb[2] - ta[2]),
                ];
                let r = slerp(rot_a[triple], rot_b[triple], alpha);
                triple += 1;
                let rel = [0, 1, 2].map(|k| [range[k][0] - q0[k], range[k][1] - q0[k]]);
                let th = axes.to_angles_ranged(r, near, rel);
                for k in 0..3 {
                    let (va, vb) = (qa[qadr[k]], qb[qadr[k]]);
                    let lo = range[k][0].min(va).min(vb);
                    let hi = range[k][1].max(va).max(vb);
                    q[qadr[k]] = (th[k] + q0[k]).clamp(lo, hi);
                }
            }
            JointGroup::Scalar { qadr, .. } => {
                q[qadr] = (1.0 - alpha) * qa[qadr] + alpha * qb[qadr];
            }
        }
    }
}
