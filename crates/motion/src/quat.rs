//! Rotation helpers shared by the motion library, the features and the metrics.
//!
//! Quaternions are glam `DQuat` (x, y, z, w in memory); MuJoCo's `q` stores them w, x, y, z
//! (use [`sim::data::quat_from_q`] / [`sim::data::quat_to_q`] at the boundary). All angles are
//! radians, all frames right-handed, Z up.
//!
//! - **Tangent/normal** of a rotation `R`: `[R·x̂, R·ẑ]` (6 numbers, tangent first), as in
//!   MimicKit's `quat_to_tan_norm`.
//! - **Heading** of a rotation `R`: `ψ = atan2((R·x̂)_y, (R·x̂)_x)`, the yaw of the body's x axis
//!   projected on the ground plane. The **heading frame** is the world frame turned by `ψ` about
//!   `+z`; a world vector is expressed in it by `Rz(−ψ)·v`.
//! - **SO(3) log/exp**: `log(q)` is the rotation vector `θ·n̂` (|θ| ≤ π, shortest path), `exp`
//!   its inverse.
//! - **Hinge triple ↔ rotation**: a body with three serial hinges about orthonormal axes
//!   `a₁, a₂, a₃` (body frame) has `R = Rot(a₁, θ₁)·Rot(a₂, θ₂)·Rot(a₃, θ₃)` (MuJoCo applies the
//!   joints of a body in the order listed). With `P = [a₁ a₂ a₃]` (a rotation, after flipping
//!   `a₃` if the axes are left-handed) this is `P·Rx(θ₁)Ry(θ₂)Rz(θ₃)·Pᵀ`, so the angles are the
//!   intrinsic XYZ Euler angles of `Pᵀ·R·P`; see [`TripleAxes`].

use glam::{DMat3, DQuat, DVec3};
use std::f64::consts::{PI, TAU};

/// Tangent/normal of `q`: `[R·x̂, R·ẑ]`.
#[inline]
pub fn tan_norm(q: DQuat) -> [f64; 6] {
    let t = q * DVec3::X;
    let n = q * DVec3::Z;
    [t.x, t.y, t.z, n.x, n.y, n.z]
}

/// Heading `ψ = atan2((R·x̂)_y, (R·x̂)_x)` (rad, in (−π, π]).
#[inline]
pub fn heading(q: DQuat) -> f64 {
    let t = q * DVec3::X;
    t.y.atan2(t.x)
}

/// `Rz(ψ)` as a quaternion.
#[inline]
pub fn yaw_quat(psi: f64) -> DQuat {
    DQuat::from_rotation_z(psi)
}

/// `v` rotated by `−ψ` about z: a world vector expressed in the heading frame `ψ`.
#[inline]
pub fn to_heading_frame(psi: f64, v: DVec3) -> DVec3 {
    let (s, c) = psi.sin_cos();
    DVec3::new(c * v.x + s * v.y, -s * v.x + c * v.y, v.z)
}

/// `v` rotated by `+ψ` about z.
#[inline]
pub fn rotate_z(psi: f64, v: DVec3) -> DVec3 {
    let (s, c) = psi.sin_cos();
    DVec3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z)
}

/// Wraps an angle to (−π, π].
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    let r = (a + PI).rem_euclid(TAU) - PI;
    if r <= -PI {
        r + TAU
    } else {
        r
    }
}

/// SO(3) log: the rotation vector `θ·n̂` of `q`, with `θ ∈ [0, π]` (the sign of `q` is chosen
/// so that `w ≥ 0`). `θ = 2·atan2(|v|, w)`, stable for small angles.
#[inline]
pub fn log(q: DQuat) -> DVec3 {
    let q = if q.w < 0.0 { -q } else { q };
    let v = DVec3::new(q.x, q.y, q.z);
    let s = v.length();
    if s < 1e-12 {
        // θ ≈ 2|v|, n̂ ≈ v/|v|: the rotation vector is 2v/w to first order.
        return v * (2.0 / q.w.max(1e-300));
    }
    let theta = 2.0 * s.atan2(q.w);
    v * (theta / s)
}

/// SO(3) exp: the unit quaternion of the rotation vector `r` (angle `|r|` about `r/|r|`).
#[inline]
pub fn exp(r: DVec3) -> DQuat {
    let theta = r.length();
    if theta < 1e-12 {
        return DQuat::from_xyzw(0.5 * r.x, 0.5 * r.y, 0.5 * r.z, 1.0).normalize();
    }
    let (s, c) = (0.5 * theta).sin_cos();
    let v = r * (s / theta);
    DQuat::from_xyzw(v.x, v.y, v.z, c)
}

/// Geodesic angle between two rotations (rad, in [0, π]): `2·atan2(|v|, |w|)` of `a⁻¹·b`.
#[inline]
pub fn angle_between(a: DQuat, b: DQuat) -> f64 {
    let d = a.conjugate() * b;
    let v = DVec3::new(d.x, d.y, d.z).length();
    2.0 * v.atan2(d.w.abs())
}

/// Shortest-path spherical linear interpolation, `α ∈ [0, 1]`: `α = 0` gives `a` and `α = 1`
/// gives `±b` exactly; the result is normalised.
#[inline]
pub fn slerp(a: DQuat, b: DQuat, alpha: f64) -> DQuat {
    if alpha == 0.0 {
        return a;
    }
    let b = if a.dot(b) < 0.0 { -b } else { b };
    if alpha == 1.0 {
        return b;
    }
    // q(α) = a · exp(α · log(a⁻¹ b)).
    (a * exp(log(a.conjugate() * b) * alpha)).normalize()
}

/// The three orthonormal axes of a hinge triple and the change of frame that makes their
/// decomposition intrinsic XYZ Euler angles (see the module docs).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TripleAxes {
    /// `P = [a₁ a₂ s·a₃]`, a proper rotation.
    p: DMat3,
    /// `s = ±1`: −1 when the listed axes are left-handed (then `θ₃` changes sign).
    sign3: f64,
}

impl TripleAxes {
    /// Axes in the body frame, in the listed order. `None` unless they are orthonormal within
    /// 1e-9.
    pub fn new(a1: DVec3, a2: DVec3, a3: DVec3) -> Option<Self> {
        let ok = |v: DVec3| (v.length() - 1.0).abs() < 1e-9;
        if !(ok(a1) && ok(a2) && ok(a3)) {
            return None;
        }
        if a1.dot(a2).abs() > 1e-9 || a1.dot(a3).abs() > 1e-9 || a2.dot(a3).abs() > 1e-9 {
            return None;
        }
        let sign3 = if a1.cross(a2).dot(a3) > 0.0 {
            1.0
        } else {
            -1.0
        };
        Some(Self {
            p: DMat3::from_cols(a1, a2, a3 * sign3),
            sign3,
        })
    }

    /// `R = Rot(a₁, θ₁)·Rot(a₂, θ₂)·Rot(a₃, θ₃)`.
    pub fn to_quat(&self, theta: [f64; 3]) -> DQuat {
        DQuat::from_axis_angle(self.p.col(0), theta[0])
            * DQuat::from_axis_angle(self.p.col(1), theta[1])
            * DQuat::from_axis_angle(self.p.col(2), theta[2] * self.sign3)
    }

    /// The angles `θ` with `to_quat(θ) = q`, chosen among the two Euler branches and their 2π
    /// shifts as the one nearest to `near` (Euclidean distance in angle space). At gimbal lock
    /// (`|θ₂| = π/2`, where only `θ₁ ± θ₃` is defined) `θ₁` is taken from `near`.
    ///
    /// With `M = Pᵀ·R·P = Rx(a)·Ry(b)·Rz(c)`:
    ///   b = asin(M₀₂),  a = atan2(−M₁₂, M₂₂),  c = atan2(−M₀₁, M₀₀);
    /// the other branch is (a + π, π − b, c + π).
    pub fn to_angles(&self, q: DQuat, near: [f64; 3]) -> [f64; 3] {
        let m = self.p.transpose() * DMat3::from_quat(q) * self.p;
        // glam matrices are column-major: m.col(j)[i] = M_ij.
        let mij = |i: usize, j: usize| m.col(j)[i];
        let near_m = [near[0], near[1], near[2] * self.sign3];
        let s = mij(0, 2).clamp(-1.0, 1.0);
        let out = if s.abs() > 1.0 - 1e-12 {
            // Gimbal lock: b = ±π/2, M₁₀ = sin(a ± c), M₁₁ = cos(a ± c) (+ for b = +π/2).
            let b = s.signum() * PI / 2.0;
            let phi = mij(1, 0).atan2(mij(1, 1));
            let a = near_m[0];
            let c = if s > 0.0 { phi - a } else { phi + a };
            let cand = [a, b, c];
            nearest_shift(cand, near_m)
        } else {
            let b = s.asin();
            let a = (-mij(1, 2)).atan2(mij(2, 2));
            let c = (-mij(0, 1)).atan2(mij(0, 0));
            let c1 = nearest_shift([a, b, c], near_m);
            let c2 = nearest_shift([a + PI, PI - b, c + PI], near_m);
            if dist2(c1, near_m) <= dist2(c2, near_m) {
                c1
            } else {
                c2
            }
        };
        [out[0], out[1], out[2] * self.sign3]
    }
}

impl TripleAxes {
    /// Like [`Self::to_angles`], but preferring angles inside `range` (per hinge, rad): among the
    /// two Euler branches and the 2π shifts of each angle, the candidate with the smallest total
    /// range violation wins, ties (e.g. several in range) going to the one nearest `near`. Used
    /// where a pose can be written inside the joint limits in more than one way.
    pub fn to_angles_ranged(&self, q: DQuat, near: [f64; 3], range: [[f64; 2]; 3]) -> [f64; 3] {
        let base = self.to_angles(q, near);
        // The other branch, expressed in the listed axes: (a + π, π − b, c + π) in P's frame
        // (Rx(a+π)·Ry(π−b)·Rz(c+π) = Rx(a)·Ry(b)·Rz(c) for all angles), where the third angle
        // carries the handedness sign.
        let s = self.sign3;
        let other = [base[0] + PI, PI - base[1], base[2] + PI * s];
        let mut best = base;
        let mut best_key = (f64::INFINITY, f64::INFINITY);
        for cand in [base, other] {
            let mut out = [0.0; 3];
            let mut viol = 0.0;
            for k in 0..3 {
                let w = wrap_angle(cand[k]);
                let mut bk = (f64::INFINITY, f64::INFINITY, w);
                for shift in [-TAU, 0.0, TAU] {
                    let x = w + shift;
                    let v = (range[k][0] - x).max(x - range[k][1]).max(0.0);
                    let key = (if v > 1e-12 { v } else { 0.0 }, (x - near[k]).abs(), x);
                    if (key.0, key.1) < (bk.0, bk.1) {
                        bk = key;
                    }
                }
                out[k] = bk.2;
                viol += bk.0;
            }
            let key = (viol, dist2(out, near));
            if key < best_key {
                best_key = key;
                best = out;
            }
        }
        best
    }
}

fn dist2(a: [f64; 3], b: [f64; 3]) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)
}

/// Each angle shifted by a multiple of 2π to lie within π of `near`.
fn nearest_shift(a: [f64; 3], near: [f64; 3]) -> [f64; 3] {
    [
        near[0] + wrap_angle(a[0] - near[0]),
        near[1] + wrap_angle(a[1] - near[1]),
        near[2] + wrap_angle(a[2] - near[2]),
    ]
}

/// Angle of the hinge about unit `axis` whose rotation is closest to `q` (swing-twist
/// decomposition: the twist of `q` about `axis`), `2·atan2(v·â, w)` wrapped to (−π, π]; exact
/// when `q` is a rotation about `axis`.
#[inline]
pub fn twist_angle(q: DQuat, axis: DVec3) -> f64 {
    let v = DVec3::new(q.x, q.y, q.z);
    wrap_angle(2.0 * v.dot(axis).atan2(q.w))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_exp_round_trip() {
        for &(axis, angle) in &[
            (DVec3::X, 0.3),
            (DVec3::new(1.0, -2.0, 0.5).normalize(), 2.9),
            (DVec3::Z, 1e-14),
            (DVec3::Y, PI - 1e-9),
        ] {
            let q = DQuat::from_axis_angle(axis, angle);
            let r = log(q);
            assert!((r - axis * angle).length() < 1e-12, "{r:?}");
            assert!(exp(r).abs_diff_eq(q, 1e-12));
        }
    }

    #[test]
    fn triple_round_trip_including_left_handed_and_branch_choice() {
        let xyz = TripleAxes::new(DVec3::X, DVec3::Y, DVec3::Z).unwrap();
        let zyx = TripleAxes::new(DVec3::Z, DVec3::Y, DVec3::X).unwrap(); // left-handed
        let odd = TripleAxes::new(DVec3::Y, DVec3::NEG_X, DVec3::Z).unwrap();
        for t in [[0.3, -0.7, 1.1], [2.5, 0.2, -2.9], [-0.1, 1.4, 0.05]] {
            for ax in [xyz, zyx, odd] {
                let q = ax.to_quat(t);
                let back = ax.to_angles(q, t);
                for k in 0..3 {
                    assert!((back[k] - t[k]).abs() < 1e-9, "{t:?} -> {back:?}");
                }
                // Far from `near`, the same rotation is still reproduced.
                let other = ax.to_angles(q, [0.0; 3]);
                assert!(angle_between(ax.to_quat(other), q) < 1e-9);
            }
        }
        // Gimbal lock keeps θ₁ from `near`.
        let q = xyz.to_quat([0.4, PI / 2.0, 0.3]);
        let back = xyz.to_angles(q, [0.4, 1.5, 0.0]);
        assert!(angle_between(xyz.to_quat(back), q) < 1e-9);
        assert!((back[0] - 0.4).abs() < 1e-9);
        assert!(TripleAxes::new(DVec3::X, DVec3::X, DVec3::Z).is_none());
    }

    #[test]
    fn heading_frame_and_tan_norm() {
        let q = DQuat::from_rotation_z(0.8) * DQuat::from_rotation_y(0.3);
        assert!((heading(q) - 0.8).abs() < 1e-12);
        let v = DVec3::new(1.0, 2.0, 3.0);
        assert!((to_heading_frame(0.8, rotate_z(0.8, v)) - v).length() < 1e-12);
        let tn = tan_norm(DQuat::IDENTITY);
        assert_eq!(tn, [1.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        let s = slerp(DQuat::IDENTITY, DQuat::from_rotation_x(1.0), 0.25);
        assert!(s.abs_diff_eq(DQuat::from_rotation_x(0.25), 1e-12));
        let q2 = DQuat::from_rotation_y(0.7);
        assert!((twist_angle(q2, DVec3::Y) - 0.7).abs() < 1e-12);
        assert!((twist_angle(q2, DVec3::NEG_Y) + 0.7).abs() < 1e-12);
    }
}
