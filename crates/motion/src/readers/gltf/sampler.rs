//! glTF animation samplers: keyframe tracks and their STEP, LINEAR and CUBICSPLINE
//! interpolation (glTF 2.0 spec, Appendix C).

use glam::{DQuat, DVec3, DVec4};

/// Which node property a track drives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Property {
    Translation,
    Rotation,
    Scale,
}

/// Interpolation of a sampler.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Interpolation {
    Step,
    Linear,
    CubicSpline,
}

/// One animated property of one node.
#[derive(Debug, Clone)]
pub(super) struct Track {
    pub node: usize,
    pub property: Property,
    pub interpolation: Interpolation,
    /// Key times, seconds, non-decreasing.
    pub times: Vec<f64>,
    /// Key values: one per key, or three per key (in-tangent, value, out-tangent) for
    /// CUBICSPLINE. Vectors in xyz (w = 0), rotations as quaternion xyzw.
    pub values: Vec<DVec4>,
}

/// A sampled node property.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Sample {
    Vector(DVec3),
    Rotation(DQuat),
}

impl Track {
    /// Value of key `k` (the middle element of a cubic triple).
    fn key(&self, k: usize) -> DVec4 {
        match self.interpolation {
            Interpolation::CubicSpline => self.values[3 * k + 1],
            _ => self.values[k],
        }
    }

    fn finish(&self, v: DVec4) -> Sample {
        match self.property {
            Property::Rotation => Sample::Rotation(DQuat::from_vec4(v).normalize()),
            _ => Sample::Vector(v.truncate()),
        }
    }

    /// The property at time `t` seconds; before the first key and after the last the end
    /// values hold.
    pub fn sample(&self, t: f64) -> Sample {
        let n = self.times.len();
        // Index of the first key after t.
        let next = self.times.partition_point(|&k| k <= t);
        if next == 0 {
            return self.finish(self.key(0));
        }
        if next == n {
            return self.finish(self.key(n - 1));
        }
        let k = next - 1;
        let dt = self.times[next] - self.times[k];
        if dt <= 0.0 {
            return self.finish(self.key(next));
        }
        let u = (t - self.times[k]) / dt;
        match self.interpolation {
            Interpolation::Step => self.finish(self.key(k)),
            Interpolation::Linear => match self.property {
                Property::Rotation => {
                    let a = DQuat::from_vec4(self.key(k)).normalize();
                    let b = DQuat::from_vec4(self.key(next)).normalize();
                    Sample::Rotation(a.slerp(b, u).normalize())
                }
                _ => self.finish(self.key(k).lerp(self.key(next), u)),
            },
            Interpolation::CubicSpline => {
                let (u2, u3) = (u * u, u * u * u);
                let v0 = self.values[3 * k + 1];
                let b0 = self.values[3 * k + 2]; // out-tangent of key k
                let a1 = self.values[3 * next]; // in-tangent of key k + 1
                let v1 = self.values[3 * next + 1];
                let p = v0 * (2.0 * u3 - 3.0 * u2 + 1.0)
                    + b0 * (dt * (u3 - 2.0 * u2 + u))
                    + v1 * (-2.0 * u3 + 3.0 * u2)
                    + a1 * (dt * (u3 - u2));
                self.finish(p)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn track(interpolation: Interpolation, property: Property, values: Vec<DVec4>) -> Track {
        Track {
            node: 0,
            property,
            interpolation,
            times: vec![1.0, 2.0, 4.0],
            values,
        }
    }

    fn vec(s: Sample) -> DVec3 {
        match s {
            Sample::Vector(v) => v,
            Sample::Rotation(_) => panic!("expected a vector"),
        }
    }

    #[test]
    fn step_linear_and_clamping() {
        let v = vec![
            DVec4::ZERO,
            DVec4::new(2.0, 4.0, 6.0, 0.0),
            DVec4::new(4.0, 0.0, 0.0, 0.0),
        ];
        let step = track(Interpolation::Step, Property::Translation, v.clone());
        assert_eq!(vec(step.sample(1.9)), DVec3::ZERO);
        assert_eq!(vec(step.sample(2.0)), DVec3::new(2.0, 4.0, 6.0));
        let lin = track(Interpolation::Linear, Property::Translation, v);
        assert_eq!(vec(lin.sample(1.5)), DVec3::new(1.0, 2.0, 3.0));
        assert_eq!(vec(lin.sample(3.0)), DVec3::new(3.0, 2.0, 3.0));
        assert_eq!(vec(lin.sample(-5.0)), DVec3::ZERO);
        assert_eq!(vec(lin.sample(9.0)), DVec3::new(4.0, 0.0, 0.0));
    }

    #[test]
    fn cubic_spline_is_hermite_with_scaled_tangents() {
        // Keys 0 → 1 over dt = 1 with zero tangents: smoothstep 3u² − 2u³.
        let z = DVec4::ZERO;
        let one = DVec4::new(1.0, 0.0, 0.0, 0.0);
        let t = track(
            Interpolation::CubicSpline,
            Property::Scale,
            vec![z, z, z, z, one, z, z, one, z],
        );
        assert!((vec(t.sample(1.25)).x - (3.0 * 0.0625 - 2.0 * 0.015625)).abs() < 1e-15);
        // Unit out-tangent at key 0 and in-tangent at key 1: a straight line through (u, u).
        let t = track(
            Interpolation::CubicSpline,
            Property::Scale,
            vec![z, z, one, one, one, z, z, one, z],
        );
        assert!((vec(t.sample(1.3)).x - 0.3).abs() < 1e-15);
        // Over the 2 s interval tangents (per second) are scaled by dt: values 1 → 2 with
        // tangents 0.5 /s give the straight line 1 + (t − 2) / 2.
        let half = one * 0.5;
        let t = track(
            Interpolation::CubicSpline,
            Property::Scale,
            vec![z, z, z, z, one, half, half, one * 2.0, z],
        );
        assert!((vec(t.sample(3.0)).x - 1.5).abs() < 1e-15);
        assert!((vec(t.sample(2.5)).x - 1.25).abs() < 1e-15);
    }

    #[test]
    fn rotations_slerp_and_normalise() {
        let a = DQuat::IDENTITY;
        let b = DQuat::from_rotation_y(1.0);
        let c = DQuat::from_rotation_y(2.0);
        let v = [a, b, c]
            .iter()
            .map(|q| DVec4::from_array(q.to_array()))
            .collect();
        let t = track(Interpolation::Linear, Property::Rotation, v);
        match t.sample(1.5) {
            Sample::Rotation(q) => assert!(q.abs_diff_eq(DQuat::from_rotation_y(0.5), 1e-12)),
            Sample::Vector(_) => panic!(),
        }
    }
}
