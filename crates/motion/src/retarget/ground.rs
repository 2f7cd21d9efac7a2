//! Feet: contact points of the foot geoms, contact detection, ground alignment and foot
//! pinning (foot-skate reduction).
//!
//! - **Foot points**: the 8 corners of a box geom, the lowest point of a sphere and of both
//!   end spheres of a capsule (world, from our own forward kinematics).
//! - **Contact**: a foot point is in contact when its height is below [`CONTACT_HEIGHT`].
//! - **Ground alignment**: a smoothly varying vertical offset (see [`ground_offsets`]), so
//!   stance feet rest on `z = 0` even where the mocap floor is not level.
//! - **Pinning**: per foot, every point that touches down records an anchor (where the foot's
//!   current correction puts it); while any point is in contact the correction takes the
//!   contact points back onto their anchors, so they stay where they landed; in the air it
//!   decays by [`SWING_DECAY`] per frame. The corrected foot pose is then an IK target. A
//!   rigid pin ([`Pin::rigid`]) corrects the foot's yaw too, a translation-only pin
//!   ([`Pin::translation`], the retarget of before temporal consistency) only its position,
//!   `c(t) = mean_k (anchor_k − x_k(t))`.

use glam::{DQuat, DVec2, DVec3};
use sim::model::GeomKind;
use sim::{Data, Model};

/// Height below which a foot point touches the ground (m).
pub const CONTACT_HEIGHT: f64 = 0.02;
/// Per-frame decay of the pinning correction while a foot is in the air.
pub const SWING_DECAY: f64 = 0.9;

/// World contact points of the geoms of `body` (see the module docs).
pub fn foot_points(model: &Model, data: &Data, body: usize, out: &mut Vec<DVec3>) {
    foot_points_at(model, body, data.xpos[body], data.xquat[body], out);
}

/// [`foot_points`] of `body` placed at world position `p` and orientation `r`.
pub fn foot_points_at(model: &Model, body: usize, p: DVec3, r: DQuat, out: &mut Vec<DVec3>) {
    out.clear();
    for g in model.geoms.iter().filter(|g| g.body == body) {
        let c = p + r * g.pos;
        let gr = r * g.quat;
        match g.kind {
            GeomKind::Box => {
                for k in 0..8 {
                    let s = DVec3::new(
                        if k & 1 == 0 { -1.0 } else { 1.0 },
                        if k & 2 == 0 { -1.0 } else { 1.0 },
                        if k & 4 == 0 { -1.0 } else { 1.0 },
                    );
                    out.push(c + gr * (s * g.size));
                }
            }
            GeomKind::Sphere => out.push(c - DVec3::Z * g.size.x),
            GeomKind::Capsule | GeomKind::Cylinder => {
                let half = gr * DVec3::new(0.0, 0.0, g.size.y);
                out.push(c + half - DVec3::Z * g.size.x);
                out.push(c - half - DVec3::Z * g.size.x);
            }
            GeomKind::Ellipsoid => out.push(c - DVec3::Z * g.size.z),
            GeomKind::Plane => {}
        }
    }
}

/// Half-width of the ground-level window (s): at least one stance of a walk falls in it.
pub const GROUND_WINDOW_S: f64 = 0.6;

/// Percentile of the lowest-point heights in the window taken as the floor: low enough to be
/// a stance foot, high enough to ignore brief dips (heel strikes, toe touches).
pub const GROUND_PERCENTILE: f64 = 0.1;

/// The vertical offset `Δz(t)` of every frame from the per-frame lowest foot point heights
/// `lowest` (m) at `fps`: the running [`GROUND_PERCENTILE`] over ±[`GROUND_WINDOW_S`], smoothed
/// by a moving average over the same half-width, negated:
///   g(t) = mean_{|s−t|≤w} P25_{|u−s|≤w} lowest(u),   Δz(t) = −g(t).
/// It follows a slowly varying floor height (mocap floors are not always level) while the
/// stance feet rest on z = 0.
pub fn ground_offsets(lowest: &[f64], fps: f64) -> Vec<f64> {
    let n = lowest.len();
    // No wider than the clip, whatever the rate (`as` saturates a huge or infinite product).
    let w = ((GROUND_WINDOW_S * fps).round() as usize).clamp(1, n.max(1));
    let win = |t: usize| (t.saturating_sub(w), (t + w + 1).min(n));
    let mut buf = Vec::with_capacity(2 * w + 1);
    let runmin: Vec<f64> = (0..n)
        .map(|t| {
            let (a, b) = win(t);
            buf.clear();
            buf.extend_from_slice(&lowest[a..b]);
            buf.sort_by(|x, y| x.total_cmp(y));
            buf[((buf.len() - 1) as f64 * GROUND_PERCENTILE).round() as usize]
        })
        .collect();
    (0..n)
        .map(|t| {
            let (a, b) = win(t);
            -runmin[a..b].iter().sum::<f64>() / (b - a) as f64
        })
        .collect()
}

/// Half-width of the penetration-lift window (s), see [`lift_offsets`].
pub const LIFT_WINDOW_S: f64 = 0.1;

/// The upward offset `l(t) ≥ 0` (m) of every frame from the per-frame penetration depths
/// `need(t) = max(0, −min_k z_k(t))` of the feet points (m) at `fps`: a running maximum over
/// ±[`LIFT_WINDOW_S`], then a moving average over the same half-width:
///   m(s) = max_{|u−s|≤w} need(u),   l(t) = mean_{|s−t|≤w} m(s).
/// Every `s` in the average has `t` in its window, so `m(s) ≥ need(t)` and `l(t) ≥ need(t)`:
/// no frame penetrates, and the lift ramps in and out smoothly over about 2w instead of jumping.
pub fn lift_offsets(need: &[f64], fps: f64) -> Vec<f64> {
    let n = need.len();
    // No wider than the clip, whatever the rate (`as` saturates a huge or infinite product).
    let w = ((LIFT_WINDOW_S * fps).round() as usize).clamp(1, n.max(1));
    let win = |t: usize| (t.saturating_sub(w), (t + w + 1).min(n));
    let runmax: Vec<f64> = (0..n)
        .map(|t| {
            let (a, b) = win(t);
            need[a..b].iter().fold(0.0_f64, |m, &v| m.max(v))
        })
        .collect();
    (0..n)
        .map(|t| {
            let (a, b) = win(t);
            runmax[a..b].iter().sum::<f64>() / (b - a) as f64
        })
        .collect()
}

/// Contact points closer together than this (m, largest distance from their centroid) fix
/// no yaw: a rigid pin then keeps the previous frame's.
pub const MIN_YAW_SPREAD: f64 = 0.01;

/// A foot's pinning correction for one frame: move the foot by `shift` (m, world x–y) and
/// turn it by `yaw` (rad) about the vertical through its origin:
///   x ↦ o + R_z(yaw)(x − o) + shift.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Correction {
    /// Horizontal translation of the foot origin (m).
    pub shift: DVec2,
    /// Turn about the vertical through the foot origin (rad); 0 for a translation-only pin.
    pub yaw: f64,
}

impl Correction {
    /// Where the correction takes world point `x` (x–y) of a foot with origin `o` (x–y).
    pub fn apply(&self, o: DVec2, x: DVec2) -> DVec2 {
        o + DVec2::from_angle(self.yaw).rotate(x - o) + self.shift
    }

    /// Whether it moves the foot at all (more than 1e-5 m or rad).
    pub fn moves(&self) -> bool {
        self.shift.length() > 1e-5 || self.yaw.abs() > 1e-5
    }
}

/// Pinning state of one foot.
#[derive(Debug, Clone, Default)]
pub struct Pin {
    anchors: Vec<Option<DVec2>>,
    correction: Correction,
    rigid: bool,
}

impl Pin {
    /// A translation-only pin: the contact points' mean stays where they landed, a foot that
    /// turns in place keeps turning.
    pub fn translation() -> Self {
        Pin::default()
    }

    /// A rigid pin: the correction turns the foot too (the 2-D Procrustes fit of the contact
    /// points onto their anchors), so a stance foot neither slides nor pivots on the floor.
    pub fn rigid() -> Self {
        Pin {
            rigid: true,
            ..Pin::default()
        }
    }

    /// Advances one frame with the foot's origin `origin` and points `points` (uncorrected,
    /// world) and returns the correction for this frame.
    pub fn step(&mut self, origin: DVec3, points: &[DVec3]) -> Correction {
        self.anchors.resize(points.len(), None);
        if !self.rigid {
            self.correction.shift = self.translation_step(points);
            return self.correction;
        }
        let o = origin.truncate();
        // Pairs (u, v) = (point, anchor) relative to the origin, for the points in contact.
        let mut pairs = Vec::with_capacity(points.len());
        for (a, p) in self.anchors.iter_mut().zip(points) {
            let xy = p.truncate();
            if p.z < CONTACT_HEIGHT {
                let anchor = *a.get_or_insert_with(|| self.correction.apply(o, xy));
                pairs.push((xy - o, anchor - o));
            } else {
                *a = None;
            }
        }
        if pairs.is_empty() {
            self.correction.shift *= SWING_DECAY;
            self.correction.yaw *= SWING_DECAY;
            return self.correction;
        }
        let n = pairs.len() as f64;
        let u_mean = pairs.iter().map(|p| p.0).sum::<DVec2>() / n;
        let v_mean = pairs.iter().map(|p| p.1).sum::<DVec2>() / n;
        let spread = pairs
            .iter()
            .fold(0.0_f64, |m, p| m.max((p.0 - u_mean).length()));
        if spread > MIN_YAW_SPREAD {
            // θ = atan2(Σ (u−ū) × (v−v̄), Σ (u−ū) · (v−v̄)) minimises Σ |R(θ)(u−ū) − (v−v̄)|².
            let (mut cross, mut dot) = (0.0, 0.0);
            for (u, v) in &pairs {
                let (du, dv) = (*u - u_mean, *v - v_mean);
                cross += du.perp_dot(dv);
                dot += du.dot(dv);
            }
            self.correction.yaw = cross.atan2(dot);
        }
        // shift = v̄ − R(θ) ū: the centroid of the contact points lands on its anchors'.
        self.correction.shift = v_mean - DVec2::from_angle(self.correction.yaw).rotate(u_mean);
        self.correction
    }

    /// The translation-only step: `c(t) = mean_k (anchor_k − x_k(t))` over the points in
    /// contact, decaying in the air.
    fn translation_step(&mut self, points: &[DVec3]) -> DVec2 {
        let c = self.correction.shift;
        let mut sum = DVec2::ZERO;
        let mut n = 0;
        for (a, p) in self.anchors.iter_mut().zip(points) {
            let xy = p.truncate();
            if p.z < CONTACT_HEIGHT {
                let anchor = *a.get_or_insert(xy + c);
                sum += anchor - xy;
                n += 1;
            } else {
                *a = None;
            }
        }
        if n > 0 {
            sum / n as f64
        } else {
            c * SWING_DECAY
        }
    }
}

/// Height (m, world z) of the lowest foot point of `feet` in configuration `q`; `data` and `pts`
/// are scratch. Infinite when there are no foot points.
pub fn lowest_foot_point(
    model: &sim::Model,
    data: &mut sim::Data,
    q: &[f64],
    feet: &[usize],
    pts: &mut Vec<glam::DVec3>,
) -> f64 {
    data.q.copy_from_slice(q);
    sim::kinematics::forward_kinematics(model, data);
    let mut lo = f64::INFINITY;
    for &b in feet {
        foot_points(model, data, b, pts);
        lo = pts.iter().fold(lo, |m, p| m.min(p.z));
    }
    lo
}

/// [`lowest_foot_point`] of every frame (m).
pub fn lowest_foot_points<'a>(
    model: &sim::Model,
    data: &mut sim::Data,
    frames: impl IntoIterator<Item = &'a [f64]>,
    feet: &[usize],
    pts: &mut Vec<glam::DVec3>,
) -> Vec<f64> {
    frames
        .into_iter()
        .map(|q| lowest_foot_point(model, data, q, feet, pts))
        .collect()
}

/// Per frame, how far the lowest foot point is below the floor: `max(0, −lowest)` (m; 0 where
/// the height is not finite, e.g. no foot points), the input of [`lift_offsets`].
pub fn penetration_depths(lowest: &[f64]) -> Vec<f64> {
    lowest
        .iter()
        .map(|lo| if lo.is_finite() { (-lo).max(0.0) } else { 0.0 })
        .collect()
}

/// Puts a clip's feet on the floor of `model` in place: the [`ground_offsets`] alignment, then
/// the [`lift_offsets`] penetration lift, both on the root height only (`q[2]`, the free
/// joint's z); joint angles and the horizontal root path are untouched. For clips made for
/// another character with the same skeleton (DeepMimic's humanoid3d on our model), whose foot
/// geoms sit differently. A looping clip is treated as periodic (its offsets are computed on
/// three copies and the middle one kept), so the seam stays continuous. `feet`: foot bodies.
/// Returns the largest |offset| applied (m).
pub fn fit_clip_to_ground(model: &Model, clip: &mut crate::clip::Clip, feet: &[usize]) -> f64 {
    let (nq, n) = (clip.nq, clip.num_frames());
    if n == 0 || feet.is_empty() {
        return 0.0;
    }
    let mut data = Data::new(model);
    let mut pts = Vec::new();
    let mut lowest_of = |frames: &[f64]| {
        lowest_foot_points(model, &mut data, frames.chunks_exact(nq), feet, &mut pts)
    };
    // Offsets over the clip, or over three copies (periodic) keeping the middle.
    let periodic = |values: &[f64], f: &dyn Fn(&[f64]) -> Vec<f64>| -> Vec<f64> {
        if clip.looping {
            let tiled: Vec<f64> = values.iter().chain(values).chain(values).copied().collect();
            f(&tiled)[n..2 * n].to_vec()
        } else {
            f(values)
        }
    };
    let fps = clip.fps;
    let lowest = lowest_of(&clip.frames);
    if lowest.iter().any(|z| !z.is_finite()) {
        return 0.0;
    }
    let dz = periodic(&lowest, &|v| ground_offsets(v, fps));
    for (q, d) in clip.frames.chunks_exact_mut(nq).zip(&dz) {
        q[2] += d;
    }
    let need = penetration_depths(&lowest_of(&clip.frames));
    let lift = periodic(&need, &|v| lift_offsets(v, fps));
    let mut worst: f64 = 0.0;
    for ((q, d), l) in clip.frames.chunks_exact_mut(nq).zip(&dz).zip(&lift) {
        q[2] += l;
        worst = worst.max((d + l).abs());
    }
    worst
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Four sole corners that turn by 0.1 rad about the vertical through the foot origin and
    /// slide by 2 cm after touching down: the rigid pin's correction takes them back onto
    /// their anchors; a translation-only pin takes back the slide, not the turn.
    #[test]
    fn a_rigid_pin_undoes_a_stance_foot_turn_and_slide() {
        let o = DVec3::new(0.3, -0.1, 0.08);
        let corners: Vec<DVec3> = [(0.1, 0.04), (0.1, -0.04), (-0.05, 0.04), (-0.05, -0.04)]
            .iter()
            .map(|&(x, y)| o + DVec3::new(x, y, -0.07))
            .collect();
        let moved = |yaw: f64, slide: DVec2| -> Vec<DVec3> {
            corners
                .iter()
                .map(|c| {
                    let xy = o.truncate()
                        + DVec2::from_angle(yaw).rotate(c.truncate() - o.truncate())
                        + slide;
                    xy.extend(c.z)
                })
                .collect()
        };
        let slide = DVec2::new(0.02, 0.0);
        let after = moved(0.1, slide);
        let origin = o + slide.extend(0.0);
        let mut rigid = Pin::rigid();
        rigid.step(o, &corners);
        let c = rigid.step(origin, &after);
        assert!((c.yaw + 0.1).abs() < 1e-12, "{c:?}");
        for (p, want) in after.iter().zip(&corners) {
            let back = c.apply(origin.truncate(), p.truncate());
            assert!((back - want.truncate()).length() < 1e-12);
        }
        let mut translation = Pin::translation();
        translation.step(o, &corners);
        let c = translation.step(origin, &after);
        assert_eq!(c.yaw, 0.0);
        let centroid = |pts: &[DVec2]| pts.iter().sum::<DVec2>() / pts.len() as f64;
        let back: Vec<DVec2> = after
            .iter()
            .map(|p| c.apply(origin.truncate(), p.truncate()))
            .collect();
        let want: Vec<DVec2> = corners.iter().map(|p| p.truncate()).collect();
        assert!(
            (centroid(&back) - centroid(&want)).length() < 1e-12,
            "{c:?}"
        );
        // ... but the corners stay turned: 0.1 rad × 0.1 m off at the front.
        assert!((back[0] - want[0]).length() > 0.005);
        // In the air both decay.
        let lifted: Vec<DVec3> = after.iter().map(|p| *p + DVec3::Z).collect();
        let c0 = rigid.step(origin, &after);
        let c1 = rigid.step(origin, &lifted);
        assert!((c1.yaw - SWING_DECAY * c0.yaw).abs() < 1e-12);
        assert!((c1.shift - SWING_DECAY * c0.shift).length() < 1e-12);
    }
}
