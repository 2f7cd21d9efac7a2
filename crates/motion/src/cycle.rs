//! The cycle transform of a looping clip: the planar rigid motion (turn about z, horizontal
//! shift) that takes the root of frame 0 to the root of the last frame.
//!
//! The heading change `Δψ` is applied only if `|Δψ| > TURN_THRESHOLD` (smaller changes are mocap
//! noise that would bend a straight walk into a circle), the horizontal displacement always.
//! [`crate::library`] applies powers of it to play a clip past its end, and
//! [`crate::velocity`] to difference across the loop seam.

use crate::clip::{Clip, JointLayout};
use crate::quat::{heading, wrap_angle, yaw_quat};
use sim::data::{quat_from_q, quat_to_q};

/// Heading changes per cycle below this (rad, ≈ 29°) are not applied when looping: mocap loops
/// are rarely closed exactly (DeepMimic's straight walk ends 7° off its first heading), and applying
/// such noise would bend a straight walk into a circle.
pub const TURN_THRESHOLD: f64 = 0.5;

/// The planar cycle transform of a looping clip: `z ↦ r·z + d` on the horizontal plane written
/// as complex numbers (`r = e^{iΔψ}`).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Cycle {
    /// Heading change per cycle `Δψ` (rad; 0 when below [`TURN_THRESHOLD`]).
    pub yaw: f64,
    /// `d` (m): the horizontal shift after the turn.
    pub shift: [f64; 2],
    /// Root displacement per cycle, last frame minus first (m, world, horizontal).
    pub displacement: [f64; 2],
}

impl Cycle {
    /// The cycle transform of `clip` (module docs): zero for a non-looping clip, one with fewer
    /// than 2 frames, or a model without a free joint.
    pub fn of(layout: &JointLayout, clip: &Clip) -> Cycle {
        let Some((qa, _)) = layout.free_joint() else {
            return Cycle::default();
        };
        if !clip.looping || clip.num_frames() < 2 {
            return Cycle::default();
        }
        let (f0, f1) = (clip.frame(0), clip.frame(clip.num_frames() - 1));
        let dpsi = wrap_angle(heading(quat_from_q(f1, qa + 3)) - heading(quat_from_q(f0, qa + 3)));
        let yaw = if dpsi.abs() > TURN_THRESHOLD {
            dpsi
        } else {
            0.0
        };
        // d = p₁ − r·p₀ so that T(p₀) = p₁.
        let (s, c) = yaw.sin_cos();
        let (x0, y0) = (f0[qa], f0[qa + 1]);
        Cycle {
            yaw,
            shift: [f1[qa] - (c * x0 - s * y0), f1[qa + 1] - (s * x0 + c * y0)],
            displacement: [f1[qa] - x0, f1[qa + 1] - y0],
        }
    }

    /// `Tⁿ` applied to the horizontal point `(x, y)`:
    ///   Tⁿ(z) = rⁿ z + d (1 − rⁿ)/(1 − r)   (= z + n d when r = 1).
    pub fn apply(&self, n: f64, x: f64, y: f64) -> (f64, f64) {
        if n == 0.0 {
            return (x, y);
        }
        let (d0, d1) = (self.shift[0], self.shift[1]);
        if self.yaw == 0.0 {
            return (x + n * d0, y + n * d1);
        }
        let (sn, cn) = (n * self.yaw).sin_cos();
        let (s1, c1) = self.yaw.sin_cos();
        // rⁿ z
        let rx = cn * x - sn * y;
        let ry = sn * x + cn * y;
        // (1 − rⁿ)/(1 − r) as a complex quotient.
        let (ax, ay) = (1.0 - cn, -sn);
        let (bx, by) = (1.0 - c1, -s1);
        let den = bx * bx + by * by;
        let qx = (ax * bx + ay * by) / den;
        let qy = (ay * bx - ax * by) / den;
        (rx + qx * d0 - qy * d1, ry + qx * d1 + qy * d0)
    }

    /// Applies `n` cycle transforms to the root position and orientation of `q` (MuJoCo `qpos`
    /// layout; nothing without a free joint).
    pub fn transform_root(&self, layout: &JointLayout, n: f64, q: &mut [f64]) {
        if let Some((qa, _)) = layout.free_joint() {
            let (x, y) = self.apply(n, q[qa], q[qa + 1]);
            q[qa] = x;
            q[qa + 1] = y;
            if self.yaw != 0.0 {
                let rot = yaw_quat(n * self.yaw) * quat_from_q(q, qa + 3);
                quat_to_q(rot, q, qa + 3);
            }
        }
    }
}
