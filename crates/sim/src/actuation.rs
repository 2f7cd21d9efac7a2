//! Actuator forces: torque motors and PD servos (MJCF `position` actuators).
//!
//! Motor: `f = clamp(ctrl, forcerange)`, joint force `g f` (g = gear).
//! Position servo, integrated implicitly in the velocity update so stiff gains are stable:
//!   f = kp (ctrl − g q⁺) − kv g q̇⁺ with q⁺ = q + h q̇⁺
//!     = kp (ctrl − g q) − g (kp h + kv) q̇⁺,
//! so the explicit joint force is `g kp (ctrl − g q)` and `g² (kp h + kv)` is added to the
//! diagonal of the velocity system (`g² kv` only with `ImplicitTerms::Damping`, MuJoCo's
//! scheme, which keeps `kp` explicit).
//!
//! Torque limits: a servo's force must stay in `forcerange`. The implicit force depends on
//! the new velocity, so the clamp is part of the velocity solve: with the clamped servo force
//! `f(v) = clamp(E − D v, lo, hi)` (E explicit part, D implicit coefficient), the new velocity
//! minimises the convex function
//!   Φ(v) = ½ vᵀ M̂ v − rᵀ v + h Σ_servos ψ(v_d),   ψ′ = −f,
//! which [`crate::servo_solve`] does by Newton's method with an exact line search (never
//! increasing Φ). Deciding the saturation beforehand from the old velocity instead turns
//! saturated servos into bang-bang torques that pump energy into fast motions; it is used only
//! with `ImplicitTerms::Damping`, which reproduces MuJoCo's scheme step by step. Motors are
//! clamped directly. The joint-level `actuatorfrcrange` clamps the summed force explicitly.

use crate::data::Data;
use crate::model::{ActuatorKind, ImplicitTerms, Model};

/// How controls are read.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ControlMode {
    /// Each actuator as the model defines it (motors take torques, position actuators targets).
    Native,
    /// Every actuator as a motor: `ctrl × gear`, clamped to its force range.
    Torque,
}

/// Per-actuator terms of the current step (in joint space, N·m or N).
#[derive(Clone, Debug, Default)]
pub struct ServoState {
    /// Joint force independent of the new velocity: `g kp (ctrl − g q)` for a servo, `g f` for
    /// a motor.
    pub explicit: Vec<f64>,
    /// Coefficient of the new velocity: the joint force is `explicit − damping q̇⁺`.
    pub damping: Vec<f64>,
    /// Lower joint-force bound: of the bounds `[g lo, g hi]` (sorted), the lower (N·m or N),
    /// infinite when unlimited.
    pub lo: Vec<f64>,
    /// Upper joint-force bound (`g hi` of the pair above; N·m or N).
    pub hi: Vec<f64>,
    /// Whether the actuator is a servo with finite force bounds (solved by Newton's method).
    pub clamped_servo: Vec<bool>,
}

impl ServoState {
    /// Per-actuator terms for `nu` actuators (motors, unbounded).
    pub fn new(nu: usize) -> Self {
        Self {
            explicit: vec![0.0; nu],
            damping: vec![0.0; nu],
            lo: vec![f64::NEG_INFINITY; nu],
            hi: vec![f64::INFINITY; nu],
            clamped_servo: vec![false; nu],
        }
    }
}

/// Computes the per-actuator terms from `data.ctrl` (clamped to the control ranges), then
/// assembles the linear part: `qfrc_actuator` (motors, unbounded servos' E) and
/// `actuator_implicit` (unbounded servos' D). Bounded servos are left to the Newton solve of
/// the step. Time step `h`.
pub fn compute_actuation(model: &Model, data: &mut Data, mode: ControlMode, h: f64) {
    for (a, act) in model.actuators.iter().enumerate() {
        let joint = &model.joints[act.joint];
        let qa = joint.qpos_adr;
        let mut ctrl = data.ctrl[a];
        if !ctrl.is_finite() {
            ctrl = 0.0;
        }
        if let Some([lo, hi]) = act.ctrl_range {
            ctrl = ctrl.clamp(lo, hi);
        }
        let g = act.gear;
        let (lo, hi) = match act.force_range {
            Some([lo, hi]) => ((g * lo).min(g * hi), (g * lo).max(g * hi)),
            None => (f64::NEG_INFINITY, f64::INFINITY),
        };
        let s = &mut data.servo;
        s.lo[a] = lo;
        s.hi[a] = hi;
        match (mode, act.kind) {
            (ControlMode::Native, ActuatorKind::Position { kp, kv }) => {
                let stiff = if model.opt.implicit == ImplicitTerms::DampingAndStiffness {
                    kp * h
                } else {
                    0.0
                };
                s.explicit[a] = g * kp * (ctrl - g * data.q[qa]);
                s.damping[a] = g * g * (stiff + kv);
                let bounded = lo.is_finite() || hi.is_finite();
                let predicted = s.explicit[a] - s.damping[a] * data.qd[joint.dof_adr];
                if model.opt.implicit == ImplicitTerms::Damping && bounded {
                    // MuJoCo's rule: the clamp is decided at the current velocity, and a clamped
                    // force is a constant.
                    s.clamped_servo[a] = false;
                    if predicted < lo || predicted > hi {
                        s.explicit[a] = predicted.clamp(lo, hi);
                        s.damping[a] = 0.0;
                    }
                } else {
                    s.clamped_servo[a] = bounded && s.damping[a] > 0.0;
                    if s.damping[a] == 0.0 {
                        s.explicit[a] = s.explicit[a].clamp(lo, hi);
                    }
                }
            }
            _ => {
                s.explicit[a] = (g * ctrl).clamp(lo, hi);
                s.damping[a] = 0.0;
                s.clamped_servo[a] = false;
            }
        }
    }
    assemble(model, data);
}

/// `qfrc_actuator` and `actuator_implicit` from the servo terms.
fn assemble(model: &Model, data: &mut Data) {
    data.qfrc_actuator.fill(0.0);
    data.actuator_implicit.fill(0.0);
    for (a, act) in model.actuators.iter().enumerate() {
        let d = model.joints[act.joint].dof_adr;
        let s = &data.servo;
        if !s.clamped_servo[a] {
            data.qfrc_actuator[d] += s.explicit[a];
            data.actuator_implicit[d] += s.damping[a];
        }
    }
    for joint in &model.joints {
        if let Some([lo, hi]) = joint.actuator_force_range {
            let d = joint.dof_adr;
            let predicted = data.qfrc_actuator[d] - data.actuator_implicit[d] * data.qd[d];
            if predicted < lo || predicted > hi {
                data.qfrc_actuator[d] = predicted.clamp(lo, hi);
                data.actuator_implicit[d] = 0.0;
            }
        }
    }
}

/// Clamped force `clamp(E − D v, lo, hi)` of servo `a` at joint velocity `v`.
#[inline]
pub fn servo_force(s: &ServoState, a: usize, v: f64) -> f64 {
    (s.explicit[a] - s.damping[a] * v).clamp(s.lo[a], s.hi[a])
}

/// Whether servo `a` is inside its bounds at `v` (so it contributes its damping to the Hessian).
#[inline]
pub fn servo_unsaturated(s: &ServoState, a: usize, v: f64) -> bool {
    let f = s.explicit[a] - s.damping[a] * v;
    f >= s.lo[a] && f <= s.hi[a]
}

/// ψ(v) of servo `a`, the convex potential with ψ′ = −clamp(E − D v) (see the module docs):
///   ψ = ½ D v² − E v between the knees v_hi = (E − hi)/D and v_lo = (E − lo)/D,
///   continued linearly with slopes −hi (v < v_hi) and −lo (v > v_lo).
pub fn servo_potential(s: &ServoState, a: usize, v: f64) -> f64 {
    let (e, d, lo, hi) = (s.explicit[a], s.damping[a], s.lo[a], s.hi[a]);
    let mid = |x: f64| 0.5 * d * x * x - e * x;
    let v_hi = (e - hi) / d;
    let v_lo = (e - lo) / d;
    if v < v_hi {
        mid(v_hi) - hi * (v - v_hi)
    } else if v > v_lo {
        mid(v_lo) - lo * (v - v_lo)
    } else {
        mid(v)
    }
}
