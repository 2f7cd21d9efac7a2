//! The action map: normalised actions a ∈ [−1, 1] → PD targets of the `position` actuators.
//!
//! target_i = mid_i + clamp(a_i, −1, 1) · half_i, with mid and half the centre and half width of
//! actuator i's control range (for the default humanoid, its joint's range, rad), so a = 0 is
//! the middle of the range and a = ±1 its ends. Values outside [−1, 1] are clipped (Gaussian
//! policies sample past the bounds); non-finite values are rejected before they get here.
//!
//! Published variants (AMP_REFERENCE §3): MimicKit and Isaac Gym scale 1-DoF joints by
//! mid ± 0.7·(hi − lo) (= 1.4 × our half range, so the ends are reached at |a| = 0.71) and the
//! 3-DoF joints by ±1.2·max|limit| or ±π in exp-map coordinates; our hinge triples are Euler
//! angles, so a per-hinge map over the joint's own range is the natural equivalent.

use sim::Model;

/// The affine map from actions in [−1, 1] to the actuators' PD targets:
/// `ctrl_i = mid_i + clamp(a_i, −1, 1) · half_i`.
#[derive(Clone, Debug)]
pub struct ActionMap {
    /// Per actuator, the target at action 0: the middle of its range (rad or m).
    pub mid: Vec<f64>,
    /// Per actuator, half its range: the target moves this far at action ±1.
    pub half: Vec<f64>,
    /// Per actuator, its name (the action's name in the spec).
    pub names: Vec<String>,
}

impl ActionMap {
    /// The map of `model`'s actuators. An actuator without a control range uses its joint's
    /// range when limited, else ±π.
    pub fn new(model: &Model) -> Self {
        let mut mid = Vec::with_capacity(model.nu());
        let mut half = Vec::with_capacity(model.nu());
        for a in &model.actuators {
            let joint = &model.joints[a.joint];
            let [lo, hi] = a.ctrl_range.unwrap_or(if joint.limited {
                joint.range
            } else {
                [-std::f64::consts::PI, std::f64::consts::PI]
            });
            mid.push(0.5 * (lo + hi));
            half.push(0.5 * (hi - lo));
        }
        let names = model.actuators.iter().map(|a| a.name.clone()).collect();
        ActionMap { mid, half, names }
    }

    /// Length of one env's action (the number of actuators).
    pub fn dim(&self) -> usize {
        self.mid.len()
    }

    /// PD targets (the actuators' ctrl) for one env's action row.
    #[inline]
    pub fn targets(&self, action: &[f64], ctrl: &mut [f64]) {
        for i in 0..self.mid.len() {
            ctrl[i] = self.mid[i] + action[i].clamp(-1.0, 1.0) * self.half[i];
        }
    }
}
