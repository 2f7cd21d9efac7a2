//! Change of basis between the Y-up sources (BVH, ASF/AMC, glTF, DeepMimic) and MuJoCo's Z-up
//! world.
//!
//! The project uses one change of basis, `C` = rotation of +90° about x. It maps a Y-up vector
//! `(x, y, z)` to the Z-up vector `(x, -z, y)`: the source's up axis `+y` becomes `+z`, and the
//! source's `+z` becomes `-y`. A rotation `q` expressed in the Y-up frame becomes `C·q·C⁻¹`.
//!
//! The functions below apply `C` exactly (by permuting and negating components) rather than by
//! floating-point products, so a round trip returns bit-identical values.

use glam::{DQuat, DVec3};

/// `C` as a quaternion: +90° about x (w = x = √½). `C * v` equals [`y_up_to_z_up_vec`]`(v)` up
/// to rounding.
pub const Y_UP_TO_Z_UP: DQuat = DQuat::from_xyzw(
    std::f64::consts::FRAC_1_SQRT_2,
    0.0,
    0.0,
    std::f64::consts::FRAC_1_SQRT_2,
);

/// Maps a Y-up vector to Z-up: `(x, y, z) ↦ (x, -z, y)` (that is `C·v`).
#[inline]
pub fn y_up_to_z_up_vec(v: DVec3) -> DVec3 {
    DVec3::new(v.x, -v.z, v.y)
}

/// Inverse of [`y_up_to_z_up_vec`]: `(x, y, z) ↦ (x, z, -y)` (that is `C⁻¹·v`).
#[inline]
pub fn z_up_to_y_up_vec(v: DVec3) -> DVec3 {
    DVec3::new(v.x, v.z, -v.y)
}

/// Maps a rotation expressed in Y-up coordinates to Z-up coordinates: `C·q·C⁻¹`.
///
/// Conjugation keeps the angle and rotates the axis, so the vector part is mapped like a vector
/// and `w` is unchanged.
#[inline]
pub fn y_up_to_z_up_quat(q: DQuat) -> DQuat {
    let v = y_up_to_z_up_vec(DVec3::new(q.x, q.y, q.z));
    DQuat::from_xyzw(v.x, v.y, v.z, q.w)
}

/// Inverse of [`y_up_to_z_up_quat`]: `C⁻¹·q·C`.
#[inline]
pub fn z_up_to_y_up_quat(q: DQuat) -> DQuat {
    let v = z_up_to_y_up_vec(DVec3::new(q.x, q.y, q.z));
    DQuat::from_xyzw(v.x, v.y, v.z, q.w)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_forms_match_the_quaternion_c() {
        let v = DVec3::new(0.3, -1.2, 2.5);
        assert!((Y_UP_TO_Z_UP * v - y_up_to_z_up_vec(v)).length() < 1e-15);
        assert_eq!(y_up_to_z_up_vec(DVec3::Y), DVec3::Z);
        assert_eq!(y_up_to_z_up_vec(DVec3::Z), -DVec3::Y);
        let q = DQuat::from_axis_angle(DVec3::new(1.0, 2.0, -0.5).normalize(), 0.7);
        let expected = Y_UP_TO_Z_UP * q * Y_UP_TO_Z_UP.inverse();
        assert!(y_up_to_z_up_quat(q).abs_diff_eq(expected, 1e-15));
        assert_eq!(z_up_to_y_up_quat(y_up_to_z_up_quat(q)), q);
        assert_eq!(z_up_to_y_up_vec(y_up_to_z_up_vec(v)), v);
    }
}
