//! Spatial (6-D) vectors and inertias in Plücker coordinates at the world origin.
//!
//! Every spatial quantity in this crate is expressed in the world frame, at the world origin
//! (MuJoCo uses the same idea with the subtree COM as origin). A motion vector is
//! `m = [ω; v_O]`: angular velocity and the linear velocity of the body point that currently
//! coincides with the world origin. A force vector is `f = [n_O; f]`: moment about the origin
//! and linear force. With one fixed frame for everything, Featherstone's coordinate transforms
//! `X_up` are the identity and vanish from the algorithms.

use glam::{DMat3, DVec3};
use std::ops::{Add, AddAssign, Mul, Neg, Sub, SubAssign};

/// A motion vector `[ω; v_O]` (rad/s, m/s) or a force vector `[n_O; f]` (N·m, N), world frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SpatialVec {
    /// Angular part: ω for motion, moment about the world origin for force.
    pub ang: DVec3,
    /// Linear part: velocity of the point at the world origin for motion, force for force.
    pub lin: DVec3,
}

impl SpatialVec {
    /// The zero motion or force.
    pub const ZERO: Self = Self {
        ang: DVec3::ZERO,
        lin: DVec3::ZERO,
    };

    /// `[ang; lin]`.
    pub const fn new(ang: DVec3, lin: DVec3) -> Self {
        Self { ang, lin }
    }

    /// Motion of a rotation with unit rate about `axis` through `point`: `[a; point × a]`.
    pub fn rotation_about(axis: DVec3, point: DVec3) -> Self {
        Self {
            ang: axis,
            lin: point.cross(axis),
        }
    }

    /// Motion of a translation with unit rate along `axis`: `[0; a]`.
    pub fn translation_along(axis: DVec3) -> Self {
        Self {
            ang: DVec3::ZERO,
            lin: axis,
        }
    }

    /// Scalar product of a motion and a force vector (power), `m · f`.
    #[inline]
    pub fn dot(&self, other: &Self) -> f64 {
        self.ang.dot(other.ang) + self.lin.dot(other.lin)
    }

    /// Motion cross product `m₁ ×ₘ m₂ = [ω₁×ω₂; ω₁×v₂ + v₁×ω₂]`.
    #[inline]
    pub fn cross_motion(&self, m: &Self) -> Self {
        Self {
            ang: self.ang.cross(m.ang),
            lin: self.ang.cross(m.lin) + self.lin.cross(m.ang),
        }
    }

    /// Force cross product `m ×* f = [ω×n + v×f; ω×f]`.
    #[inline]
    pub fn cross_force(&self, f: &Self) -> Self {
        Self {
            ang: self.ang.cross(f.ang) + self.lin.cross(f.lin),
            lin: self.ang.cross(f.lin),
        }
    }

    /// Linear velocity of the world point `p` for this motion: `v_O + ω × p`.
    #[inline]
    pub fn velocity_at(&self, p: DVec3) -> DVec3 {
        self.lin + self.ang.cross(p)
    }

    /// Whether all six components are finite.
    pub fn is_finite(&self) -> bool {
        self.ang.is_finite() && self.lin.is_finite()
    }
}

impl Add for SpatialVec {
    type Output = Self;
    #[inline]
    fn add(self, o: Self) -> Self {
        Self {
            ang: self.ang + o.ang,
            lin: self.lin + o.lin,
        }
    }
}

impl Sub for SpatialVec {
    type Output = Self;
    #[inline]
    fn sub(self, o: Self) -> Self {
        Self {
            ang: self.ang - o.ang,
            lin: self.lin - o.lin,
        }
    }
}

impl Neg for SpatialVec {
    type Output = Self;
    #[inline]
    fn neg(self) -> Self {
        Self {
            ang: -self.ang,
            lin: -self.lin,
        }
    }
}

impl AddAssign for SpatialVec {
    #[inline]
    fn add_assign(&mut self, o: Self) {
        self.ang += o.ang;
        self.lin += o.lin;
    }
}

impl SubAssign for SpatialVec {
    #[inline]
    fn sub_assign(&mut self, o: Self) {
        self.ang -= o.ang;
        self.lin -= o.lin;
    }
}

impl Mul<f64> for SpatialVec {
    type Output = Self;
    #[inline]
    fn mul(self, s: f64) -> Self {
        Self {
            ang: self.ang * s,
            lin: self.lin * s,
        }
    }
}

/// Skew-symmetric matrix `[a]×` with `[a]× b = a × b`.
#[inline]
pub fn skew(a: DVec3) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(0.0, a.z, -a.y),
        DVec3::new(-a.z, 0.0, a.x),
        DVec3::new(a.y, -a.x, 0.0),
    )
}

/// Outer product `a bᵀ`.
#[inline]
pub fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

/// A symmetric 6×6 inertia acting on motion vectors, in blocks:
/// `f = I m = [A ω + B v; Bᵀ ω + C v]`, with `A`, `C` symmetric.
///
/// A rigid body of mass `m`, COM `c` and rotational inertia `I_c` about its COM (world axes)
/// has `A = I_c − m [c]×²`, `B = m [c]×`, `C = m 1`. Articulated-body inertias `I_A` use the
/// general form.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpatialInertia {
    /// `A`, the angular–angular block (kg·m², symmetric).
    pub a: DMat3,
    /// `B`, the angular–linear block (kg·m).
    pub b: DMat3,
    /// `C`, the linear–linear block (kg, symmetric).
    pub c: DMat3,
}

impl Default for SpatialInertia {
    fn default() -> Self {
        Self::ZERO
    }
}

impl SpatialInertia {
    /// The inertia of nothing.
    pub const ZERO: Self = Self {
        a: DMat3::ZERO,
        b: DMat3::ZERO,
        c: DMat3::ZERO,
    };

    /// `I m`.
    #[inline]
    pub fn mul_motion(&self, m: &SpatialVec) -> SpatialVec {
        SpatialVec {
            ang: self.a * m.ang + self.b * m.lin,
            lin: self.b.transpose() * m.ang + self.c * m.lin,
        }
    }

    /// `I − U Uᵀ / D`: the rank-one reduction of an articulated inertia across a joint axis.
    #[inline]
    pub fn sub_outer(&self, u: &SpatialVec, inv_d: f64) -> Self {
        let ua = u.ang * inv_d;
        let ul = u.lin * inv_d;
        Self {
            a: self.a - outer(ua, u.ang),
            b: self.b - outer(ua, u.lin),
            c: self.c - outer(ul, u.lin),
        }
    }
}

/// The spatial inertia of a rigid body (or of rigid bodies summed), in the 13 numbers that
/// determine it: mass `m`, first moment `h = m c` and `A = I_c − m [c]×²`, the rotational
/// inertia about the world origin (world axes). As a [`SpatialInertia`], `B = [h]×` and
/// `C = m 1`; so `I m = [A ω + h × v; m v − h × ω]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigidInertia {
    /// Mass `m` (kg).
    pub mass: f64,
    /// First moment `h = m c` about the world origin (kg·m, world frame).
    pub h: DVec3,
    /// `A = I_c − m [c]×²`: rotational inertia about the world origin, world axes (kg·m²).
    pub a: DMat3,
}

impl Default for RigidInertia {
    fn default() -> Self {
        Self::ZERO
    }
}

impl RigidInertia {
    /// The inertia of nothing.
    pub const ZERO: Self = Self {
        mass: 0.0,
        h: DVec3::ZERO,
        a: DMat3::ZERO,
    };

    /// From mass (kg), world COM (m) and the rotational inertia about the COM in world axes
    /// (kg·m², symmetric; its upper triangle is read).
    pub fn new(mass: f64, com: DVec3, inertia_com: DMat3) -> Self {
        // −[c]×² = |c|² 1 − c cᵀ (the parallel-axis term), entry by entry on the symmetric A.
        let h = com * mass;
        let cc = com.length_squared();
        let i = |row: usize, col: usize| inertia_com.col(col)[row];
        let (xx, yy, zz) = (
            i(0, 0) + mass * cc - h.x * com.x,
            i(1, 1) + mass * cc - h.y * com.y,
            i(2, 2) + mass * cc - h.z * com.z,
        );
        let (xy, xz, yz) = (
            i(0, 1) - h.x * com.y,
            i(0, 2) - h.x * com.z,
            i(1, 2) - h.y * com.z,
        );
        Self {
            mass,
            h,
            a: DMat3::from_cols(
                DVec3::new(xx, xy, xz),
                DVec3::new(xy, yy, yz),
                DVec3::new(xz, yz, zz),
            ),
        }
    }

    /// `I m`: the same products as [`SpatialInertia::mul_motion`] of [`Self::to_spatial`]
    /// without the zeros of `B` and `C`, so the same values.
    #[inline]
    pub fn mul_motion(&self, m: &SpatialVec) -> SpatialVec {
        SpatialVec {
            ang: self.a * m.ang + self.h.cross(m.lin),
            lin: m.ang.cross(self.h) + m.lin * self.mass,
        }
    }

    /// The general 6×6 form.
    pub fn to_spatial(&self) -> SpatialInertia {
        SpatialInertia {
            a: self.a,
            b: skew(self.h),
            c: DMat3::from_diagonal(DVec3::splat(self.mass)),
        }
    }
}

impl AddAssign for RigidInertia {
    #[inline]
    fn add_assign(&mut self, o: Self) {
        self.mass += o.mass;
        self.h += o.h;
        self.a += o.a;
    }
}

impl Add for SpatialInertia {
    type Output = Self;
    #[inline]
    fn add(self, o: Self) -> Self {
        Self {
            a: self.a + o.a,
            b: self.b + o.b,
            c: self.c + o.c,
        }
    }
}

impl AddAssign for SpatialInertia {
    #[inline]
    fn add_assign(&mut self, o: Self) {
        self.a += o.a;
        self.b += o.b;
        self.c += o.c;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rigid_inertia_gives_momentum_about_origin() {
        let m = 2.5;
        let c = DVec3::new(0.3, -0.2, 1.1);
        let ic = DMat3::from_cols(
            DVec3::new(0.4, 0.01, 0.02),
            DVec3::new(0.01, 0.3, -0.03),
            DVec3::new(0.02, -0.03, 0.2),
        );
        let inertia = RigidInertia::new(m, c, ic);
        let w = DVec3::new(0.7, -1.2, 0.4);
        let v_o = DVec3::new(-0.5, 0.9, 0.1);
        let h = inertia.mul_motion(&SpatialVec::new(w, v_o));
        // Linear momentum p = m v_c, with v_c = v_O + ω × c; angular L_O = I_c ω + c × p.
        let p = (v_o + w.cross(c)) * m;
        let l = ic * w + c.cross(p);
        assert!((h.lin - p).length() < 1e-14);
        assert!((h.ang - l).length() < 1e-14);
    }

    /// The 13-number form is the textbook `A = I_c − m [c]×²`, `B = m [c]×`, `C = m 1`, gives
    /// the same products as its general form bit for bit, and sums the same way.
    #[test]
    fn rigid_form_matches_general_form_exactly() {
        let ic = DMat3::from_cols(
            DVec3::new(0.4, 0.01, 0.02),
            DVec3::new(0.01, 0.3, -0.03),
            DVec3::new(0.02, -0.03, 0.2),
        );
        let (m, c) = (2.5, DVec3::new(0.3, -0.2, 1.1));
        let mut rigid = RigidInertia::new(m, c, ic);
        let mut general = rigid.to_spatial();
        let cx = skew(c);
        let textbook = [
            ic - cx * cx * m,
            cx * m,
            DMat3::from_diagonal(DVec3::splat(m)),
        ];
        for (got, want) in [general.a, general.b, general.c].iter().zip(textbook) {
            assert!(got.abs_diff_eq(want, 1e-15), "{got} vs {want}");
        }
        let other = RigidInertia::new(1.7, DVec3::new(-0.6, 0.45, 0.2), ic * 0.5);
        rigid += other;
        general += other.to_spatial();
        assert_eq!(rigid.to_spatial(), general);
        let m = SpatialVec::new(DVec3::new(0.7, -1.2, 0.4), DVec3::new(-0.5, 0.9, 0.1));
        assert_eq!(rigid.mul_motion(&m), general.mul_motion(&m));
    }

    #[test]
    fn skew_is_cross_product() {
        let a = DVec3::new(1.0, 2.0, 3.0);
        let b = DVec3::new(-0.5, 0.25, 4.0);
        assert!((skew(a) * b - a.cross(b)).length() < 1e-15);
    }
}
