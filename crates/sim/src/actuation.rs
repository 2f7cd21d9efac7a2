//! Actuator forces: torque motors and PD servos (MJCF `position` actuators).
//!
//! Motor: `f = clamp(ctrl, forcerange)`, joint force `g f` (g = gear).
//! Position servo, integrated implicitly in the velocity update so stiff gains are stable:
//!   f = kp (ctrl − g q⁺) − kv g q̇⁺ with q⁺ = q + h q̇⁺
//!     = kp (ctrl − g q) − g (kp h + kv) q̇⁺,
//! so the explicit joint force is `g kp (ctrl − g q)` and `g² (kp h + kv)` is added to the
//! diagonal of the velocity system (`g² kv` only with `ImplicitTerms::Damping`, MuJoCo's
//! scheme, which keeps `kp` explicit). When the force predicted at the current velocity leaves
//! `forcerange` (or the joint's `actuatorfrcrange`), the clamped force is applied explicitly
//! instead (a saturated servo is a constant torque).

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

/// Fills `data.qfrc_actuator` (explicit part) and `data.actuator_implicit` (per-dof diagonal
/// coefficient, N·m·s/rad) from `data.ctrl`, clamped to the control ranges. Time step `h`.
pub fn compute_actuation(model: &Model, data: &mut Data, mode: ControlMode, h: f64) {
    data.qfrc_actuator.fill(0.0);
    data.actuator_implicit.fill(0.0);
    for (a, act) in model.actuators.iter().enumerate() {
        let joint = &model.joints[act.joint];
        let (qa, da) = (joint.qpos_adr, joint.dof_adr);
        let mut ctrl = data.ctrl[a];
        if !ctrl.is_finite() {
            ctrl = 0.0;
        }
        if let Some([lo, hi]) = act.ctrl_range {
            ctrl = ctrl.clamp(lo, hi);
        }
        let g = act.gear;
        let clamp = |f: f64| match act.force_range {
            Some([lo, hi]) => f.clamp(lo, hi),
            None => f,
        };
        match (mode, act.kind) {
            (ControlMode::Native, ActuatorKind::Position { kp, kv }) => {
                let length = g * data.q[qa];
                // With ImplicitTerms::Damping only kv is implicit (MuJoCo's scheme).
                let stiff = if model.opt.implicit == ImplicitTerms::DampingAndStiffness {
                    kp * h
                } else {
                    0.0
                };
                let damping = stiff + kv;
                let predicted = kp * (ctrl - length) - damping * g * data.qd[da];
                if clamp(predicted) != predicted {
                    data.qfrc_actuator[da] += g * clamp(predicted);
                } else {
                    data.qfrc_actuator[da] += g * kp * (ctrl - length);
                    data.actuator_implicit[da] += g * g * damping;
                }
            }
            _ => data.qfrc_actuator[da] += g * clamp(ctrl),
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
