//! Mass properties of primitive geoms, as MuJoCo's compiler computes them, and their
//! combination into a body inertia.

use crate::model::GeomKind;
use glam::{DMat3, DQuat, DVec3};
use std::f64::consts::PI;

/// Volume of a primitive (m³); planes have none.
pub fn volume(kind: GeomKind, size: DVec3) -> f64 {
    match kind {
        GeomKind::Plane => 0.0,
        GeomKind::Sphere => 4.0 / 3.0 * PI * size.x.powi(3),
        // A cylinder of length 2h plus a ball of radius r.
        GeomKind::Capsule => PI * size.x * size.x * 2.0 * size.y + 4.0 / 3.0 * PI * size.x.powi(3),
        GeomKind::Cylinder => PI * size.x * size.x * 2.0 * size.y,
        GeomKind::Ellipsoid => 4.0 / 3.0 * PI * size.x * size.y * size.z,
        GeomKind::Box => 8.0 * size.x * size.y * size.z,
    }
}

/// Principal moments of inertia (kg·m²) about the geom's centre in its own frame, for mass `m`.
pub fn principal_inertia(kind: GeomKind, size: DVec3, m: f64) -> DVec3 {
    match kind {
        GeomKind::Plane => DVec3::ZERO,
        GeomKind::Sphere => DVec3::splat(0.4 * m * size.x * size.x),
        GeomKind::Capsule => {
            let (r, h) = (size.x, 2.0 * size.y);
            let v_cyl = PI * r * r * h;
            let v_ball = 4.0 / 3.0 * PI * r.powi(3);
            let density = m / (v_cyl + v_ball);
            let (m_cyl, m_ball) = (density * v_cyl, density * v_ball);
            // Cylinder about its centre, plus two half-balls whose COMs sit 3r/8 beyond the ends:
            // I_xx = m_c (3r² + h²)/12 + m_b (2r²/5 + h²/4 + 3hr/8).
            let ixx = m_cyl * (3.0 * r * r + h * h) / 12.0
                + m_ball * (0.4 * r * r + h * h / 4.0 + 3.0 * h * r / 8.0);
            let izz = 0.5 * m_cyl * r * r + 0.4 * m_ball * r * r;
            DVec3::new(ixx, ixx, izz)
        }
        GeomKind::Cylinder => {
            let (r, h) = (size.x, 2.0 * size.y);
            let ixx = m * (3.0 * r * r + h * h) / 12.0;
            DVec3::new(ixx, ixx, 0.5 * m * r * r)
        }
        GeomKind::Ellipsoid => {
            let (a, b, c) = (size.x, size.y, size.z);
            DVec3::new(
                m * (b * b + c * c) / 5.0,
                m * (a * a + c * c) / 5.0,
                m * (a * a + b * b) / 5.0,
            )
        }
        GeomKind::Box => {
            let (a, b, c) = (2.0 * size.x, 2.0 * size.y, 2.0 * size.z);
            DVec3::new(
                m * (b * b + c * c) / 12.0,
                m * (a * a + c * c) / 12.0,
                m * (a * a + b * b) / 12.0,
            )
        }
    }
}

/// A mass with its COM and rotational inertia about the COM, in one frame.
#[derive(Clone, Copy, Debug)]
pub struct MassProps {
    pub mass: f64,
    pub com: DVec3,
    pub inertia: DMat3,
}

impl MassProps {
    pub const ZERO: Self = Self {
        mass: 0.0,
        com: DVec3::ZERO,
        inertia: DMat3::ZERO,
    };

    /// Principal moments `diag` in a frame at `pos` rotated by `quat`.
    pub fn from_principal(mass: f64, pos: DVec3, quat: DQuat, diag: DVec3) -> Self {
        let r = DMat3::from_quat(quat);
        Self {
            mass,
            com: pos,
            inertia: r * DMat3::from_diagonal(diag) * r.transpose(),
        }
    }

    /// Sum of parts, by the parallel-axis theorem: I = Σ I_k + m_k (|d_k|² 1 − d_k d_kᵀ).
    pub fn combine(parts: &[MassProps]) -> Self {
        let mass: f64 = parts.iter().map(|p| p.mass).sum();
        if mass <= 0.0 {
            return Self::ZERO;
        }
        let com = parts.iter().map(|p| p.com * p.mass).sum::<DVec3>() / mass;
        let mut inertia = DMat3::ZERO;
        for p in parts {
            let d = p.com - com;
            let shift = DMat3::from_diagonal(DVec3::splat(d.length_squared()))
                - crate::spatial::outer(d, d);
            inertia += p.inertia + shift * p.mass;
        }
        Self { mass, com, inertia }
    }
}
