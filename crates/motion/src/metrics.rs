//! Tracking metrics: pure functions over body world positions (metres) or body rotations.
//!
//! Inputs are per-body arrays of the same length, the world body excluded and **index 0 the
//! root** (the pelvis): for a `sim::Data`, `xpos[1..]`. `sim` is the simulated character, `reference`
//! the reference motion at the same time. The functions panic if the lengths differ or are zero
//! (a caller bug, not a data condition).

use crate::quat::angle_between;
use glam::{DQuat, DVec3};

/// An episode fails once the global mean body position error exceeds this (m).
pub const SUCCESS_THRESHOLD_M: f64 = 0.5;

fn check(a: usize, b: usize) {
    assert!(
        a == b && a > 0,
        "metrics: {a} simulated and {b} reference entries (need equal, non-zero counts)"
    );
}

/// Pose error as DESIGN.md defines it (m), the mean over all N non-world bodies of the
/// root-relative position error:
///
///   e_pose = (1/N) Σ_j ‖(x_j − x_root) − (x̂_j − x̂_root)‖₂
///
/// N counts every body, the root included; the root's own term is zero, so this equals
/// MimicKit's `body_pos_err` (multiply by N/(N−1) for a mean over non-root joints only).
pub fn pose_error(sim: &[DVec3], reference: &[DVec3]) -> f64 {
    check(sim.len(), reference.len());
    let (r, rh) = (sim[0], reference[0]);
    let sum: f64 = sim
        .iter()
        .zip(reference)
        .map(|(x, xh)| ((*x - r) - (*xh - rh)).length())
        .sum();
    sum / sim.len() as f64
}

/// Global mean body position error (m): `(1/N) Σ_j ‖x_j − x̂_j‖₂` (PM2's `gt_err`).
pub fn global_mean_error(sim: &[DVec3], reference: &[DVec3]) -> f64 {
    check(sim.len(), reference.len());
    let sum: f64 = sim
        .iter()
        .zip(reference)
        .map(|(x, xh)| (*x - *xh).length())
        .sum();
    sum / sim.len() as f64
}

/// Global max body position error (m): `max_j ‖x_j − x̂_j‖₂` (PM2's `max_joint_err`).
pub fn global_max_error(sim: &[DVec3], reference: &[DVec3]) -> f64 {
    check(sim.len(), reference.len());
    sim.iter()
        .zip(reference)
        .map(|(x, xh)| (*x - *xh).length())
        .fold(0.0, f64::max)
}

/// Root position error (m): `‖x_root − x̂_root‖₂` (entry 0).
pub fn root_position_error(sim: &[DVec3], reference: &[DVec3]) -> f64 {
    check(sim.len(), reference.len());
    (sim[0] - reference[0]).length()
}

/// Joint rotation error (rad): the mean geodesic angle `2·atan2(‖v‖, |w|)` of `q_j⁻¹·q̂_j` over
/// the entries, for body-local rotations (each body relative to its parent, the root relative to
/// the world: [`crate::features::body_local_rotations`]).
pub fn joint_rotation_error(sim: &[DQuat], reference: &[DQuat]) -> f64 {
    check(sim.len(), reference.len());
    let sum: f64 = sim
        .iter()
        .zip(reference)
        .map(|(a, b)| angle_between(*a, *b))
        .sum();
    sum / sim.len() as f64
}

/// Success of an episode: the global mean body position error stays ≤
/// [`SUCCESS_THRESHOLD_M`] at every step (a NaN counts as a failure; an empty episode succeeds).
pub fn is_success(global_mean_errors_over_time: &[f64]) -> bool {
    global_mean_errors_over_time
        .iter()
        .all(|&e| e <= SUCCESS_THRESHOLD_M)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn simple_values() {
        let a = [DVec3::ZERO, DVec3::X, DVec3::Y];
        let b = [DVec3::Z, DVec3::X + DVec3::Z, DVec3::Y * 2.0 + DVec3::Z];
        // Translating everything leaves the pose error at the one displaced joint: 1/3.
        assert!((pose_error(&a, &b) - 1.0 / 3.0).abs() < 1e-15);
        let expected_mean = (1.0 + 1.0 + 2f64.sqrt()) / 3.0;
        assert!((global_mean_error(&a, &b) - expected_mean).abs() < 1e-15);
        assert!((global_max_error(&a, &b) - 2f64.sqrt()).abs() < 1e-15);
        assert_eq!(root_position_error(&a, &b), 1.0);
        let qa = [DQuat::IDENTITY, DQuat::from_rotation_x(0.3)];
        let qb = [DQuat::from_rotation_z(0.2), -DQuat::from_rotation_x(0.3)];
        assert!((joint_rotation_error(&qa, &qb) - 0.1).abs() < 1e-12);
        assert!(is_success(&[0.1, 0.5]));
        assert!(!is_success(&[0.1, 0.5000001]));
        assert!(!is_success(&[f64::NAN]));
    }
}
