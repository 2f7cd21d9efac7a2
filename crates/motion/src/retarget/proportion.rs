//! Keypoints with the target's proportions: the source's segment directions, the target's
//! segment lengths.
//!
//! A uniform scale (from the legs) leaves a source whose torso or arms are proportioned
//! otherwise than the target with keypoints the target cannot reach: CesiumMan's neck sits
//! 25 cm from where the humanoid's head can be. Built along the chains
//!
//!   hips → neck → shoulder → elbow → wrist,   hips → hip → knee → ankle   (each side),
//!
//! every point is its parent's plus the target's rest length of that segment along the
//! source's direction of it:
//!
//!   p(r) = p(parent(r)) + L_r · (s(r) − s(parent(r))) / |s(r) − s(parent(r))|,
//!   p(hips) = s(hips),
//!
//! `s` the scaled source positions (the hips: the midpoint of the hip joints), `L_r` the
//! distance between the two bodies' origins in the target's rest pose. A segment of zero
//! length in the source keeps the parent's point.

use super::mapping::Correspondence;
use super::names::{Canonical, Side};
use super::rig::TargetRig;
use glam::DVec3;

/// The chains, as (role, parent role), parents first.
fn links() -> Vec<(Canonical, Canonical)> {
    let mut v = vec![(Canonical::Neck, Canonical::Hips)];
    for s in [Side::Left, Side::Right] {
        v.extend([
            (Canonical::Arm(s), Canonical::Neck),
            (Canonical::ForeArm(s), Canonical::Arm(s)),
            (Canonical::Hand(s), Canonical::ForeArm(s)),
            (Canonical::UpLeg(s), Canonical::Hips),
            (Canonical::Leg(s), Canonical::UpLeg(s)),
            (Canonical::Foot(s), Canonical::Leg(s)),
        ]);
    }
    v
}

/// The chains' target lengths, and what [`Proportions::keypoints`] needs of the source.
#[derive(Debug, Clone)]
pub struct Proportions {
    /// (role, parent role, target rest length in m).
    links: Vec<(Canonical, Canonical, f64)>,
}

impl Proportions {
    /// The target's segment lengths; `None` when a role of the chains has no driven body.
    pub fn new(rig: &TargetRig, corr: &Correspondence) -> Option<Self> {
        let pos = |r: Canonical| -> Option<DVec3> {
            if r == Canonical::Hips {
                let l = rig.rest_pos[corr.body(Canonical::UpLeg(Side::Left))?];
                let r = rig.rest_pos[corr.body(Canonical::UpLeg(Side::Right))?];
                Some(0.5 * (l + r))
            } else {
                Some(rig.rest_pos[corr.body(r)?])
            }
        };
        let links = links()
            .into_iter()
            .map(|(r, p)| Some((r, p, (pos(r)? - pos(p)?).length())))
            .collect::<Option<_>>()?;
        Some(Proportions { links })
    }

    /// The points of `roles` for one source frame: `source(r)` is the scaled source position
    /// of role `r` (the hips' midpoint for [`Canonical::Hips`]). A role off the chains gets its
    /// source position.
    pub fn keypoints(
        &self,
        roles: &[Canonical],
        source: impl Fn(Canonical) -> DVec3,
    ) -> Vec<DVec3> {
        // (role, its source position, its point), parents first.
        let hips = source(Canonical::Hips);
        let mut done: Vec<(Canonical, DVec3, DVec3)> = vec![(Canonical::Hips, hips, hips)];
        for &(r, parent, length) in &self.links {
            let &(_, s_parent, p_parent) = done
                .iter()
                .find(|d| d.0 == parent)
                .expect("links are listed parents first");
            let s = source(r);
            done.push((r, s, p_parent + length * (s - s_parent).normalize_or_zero()));
        }
        roles
            .iter()
            .map(|&r| {
                done.iter()
                    .find(|d| d.0 == r)
                    .map_or_else(|| source(r), |d| d.2)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A straight chain hips → a → b: lengths come from the target, directions from the source.
    #[test]
    fn points_follow_source_directions_at_target_lengths() {
        let p = Proportions {
            links: vec![
                (Canonical::Neck, Canonical::Hips, 0.5),
                (Canonical::Arm(Side::Left), Canonical::Neck, 0.2),
            ],
        };
        let source = |r: Canonical| match r {
            Canonical::Hips => DVec3::new(1.0, 0.0, 1.0),
            Canonical::Neck => DVec3::new(1.0, 0.0, 1.8), // 0.8 up
            Canonical::Arm(Side::Left) => DVec3::new(1.0, 0.3, 1.8), // 0.3 to the left
            _ => DVec3::splat(7.0),
        };
        let roles = [
            Canonical::Hips,
            Canonical::Neck,
            Canonical::Arm(Side::Left),
            Canonical::Hand(Side::Left),
        ];
        let k = p.keypoints(&roles, source);
        assert_eq!(k[0], DVec3::new(1.0, 0.0, 1.0));
        assert!((k[1] - DVec3::new(1.0, 0.0, 1.5)).length() < 1e-12);
        assert!((k[2] - DVec3::new(1.0, 0.2, 1.5)).length() < 1e-12);
        assert_eq!(
            k[3],
            DVec3::splat(7.0),
            "off the chains: the source's point"
        );
    }
}
