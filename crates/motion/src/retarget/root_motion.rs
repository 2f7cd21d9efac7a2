//! Root motion for clips that walk in place (a treadmill cycle, as game rigs often ship):
//! the body is moved so that the source's stance foot stays where it is.
//!
//! Per frame step `t → t+1`, the stance foot `s(t)` is the lower of the two feet if it is
//! within [`STANCE_HEIGHT`] of that foot's lowest height over the clip; the horizontal offset
//! added to every joint then grows by what that foot slides:
//!
//!   Δ(0) = 0,   Δ(t+1) = Δ(t) − (x_s(t+1) − x_s(t))   (x–y only),
//!
//! and without a stance foot (a flight phase) by the step before. Heights are untouched.

use crate::skeleton::JointTransform;
use glam::{DVec2, DVec3};

/// Moves every frame of `globals` (per frame, every joint's world transform; Z up, scaled) by
/// its [`offsets`], from the two foot joints `feet = [left, right]`.
pub fn walk_from_stance(globals: &mut [Vec<JointTransform>], feet: [usize; 2]) {
    let positions: Vec<[DVec3; 2]> = globals
        .iter()
        .map(|g| [g[feet[0]].position, g[feet[1]].position])
        .collect();
    for (g, d) in globals.iter_mut().zip(offsets(&positions)) {
        for t in g.iter_mut() {
            t.position += d.extend(0.0);
        }
    }
}

/// Height above a foot's lowest point over the clip (m, after scaling) below which it stands.
pub const STANCE_HEIGHT: f64 = 0.03;

/// The horizontal offsets `Δ(t)` (m) of every frame from the two feet's world positions
/// `feet[t] = [left, right]` (Z up, scaled).
pub fn offsets(feet: &[[DVec3; 2]]) -> Vec<DVec2> {
    let lowest = |k: usize| feet.iter().fold(f64::INFINITY, |m, f| m.min(f[k].z));
    let floor = [lowest(0), lowest(1)];
    let mut out = Vec::with_capacity(feet.len());
    let mut delta = DVec2::ZERO;
    let mut step = DVec2::ZERO;
    for (t, f) in feet.iter().enumerate() {
        out.push(delta);
        let Some(next) = feet.get(t + 1) else { break };
        let lower = if f[0].z - floor[0] <= f[1].z - floor[1] {
            0
        } else {
            1
        };
        if f[lower].z - floor[lower] <= STANCE_HEIGHT {
            step = -(next[lower] - f[lower]).truncate();
        }
        delta += step;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A treadmill walk: the standing foot slides back 1 cm per frame while the other swings
    /// forward in the air; they swap every 10 frames. The offsets move the body forward 1 cm
    /// per frame, so the standing foot stays put.
    #[test]
    fn the_stance_foot_stays_put() {
        let n = 40;
        let feet: Vec<[DVec3; 2]> = (0..n)
            .map(|t| {
                let phase = (t / 10) % 2; // which foot stands
                let local = (t % 10) as f64;
                let stand = DVec3::new(0.05 - 0.01 * local, 0.0, 0.08);
                let swing = DVec3::new(-0.05 + 0.01 * local, 0.0, 0.15);
                if phase == 0 {
                    [stand + DVec3::Y * 0.1, swing - DVec3::Y * 0.1]
                } else {
                    [swing + DVec3::Y * 0.1, stand - DVec3::Y * 0.1]
                }
            })
            .collect();
        let d = offsets(&feet);
        assert_eq!(d.len(), n);
        for t in 0..n - 1 {
            // Within a stance (not across a swap) the standing foot does not move.
            if (t + 1) % 10 != 0 {
                let k = (t / 10) % 2;
                let a = feet[t][k].truncate() + d[t];
                let b = feet[t + 1][k].truncate() + d[t + 1];
                assert!((a - b).length() < 1e-12, "frame {t}");
            }
        }
        assert!((d[n - 1].x - 0.01 * (n - 1) as f64).abs() < 1e-9);
        assert!(d.iter().all(|v| v.y.abs() < 1e-12));
    }
}
