//! Narrow-phase collision: contact points, normals and signed distances for geom pairs.
//!
//! Supported exactly: plane against sphere, capsule, box, cylinder and ellipsoid (planes are
//! infinite, as in MuJoCo); sphere, capsule and box among themselves. A cylinder against a
//! non-plane geom is treated as the capsule with the same radius and half length, an ellipsoid
//! as the sphere of its largest radius (both are conservative bounds; documented limitation).
//!
//! Conventions: `normal` points from `geom1` to `geom2` (unit, world frame); `dist` is the
//! signed distance between the surfaces along it (negative = penetration, m); `pos` lies
//! midway between the two surfaces. `feature` tells contacts of one pair apart (e.g. the box
//! corner), so the solver can warm-start them from the previous step.

use crate::data::Data;
use crate::model::{GeomKind, Model};
use crate::spatial::SpatialVec;
use crate::velocity;
use glam::{DMat3, DVec3};

/// One contact point.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Contact {
    /// Contact point, midway between the two surfaces (world frame, m).
    pub pos: DVec3,
    /// Unit normal from `geom1` to `geom2` (world frame).
    pub normal: DVec3,
    /// Signed distance between the surfaces along `normal` (m; negative = penetration).
    pub dist: f64,
    /// The pair's first geom (lower shape order, [`crate::model::CollisionPair`]).
    pub geom1: usize,
    /// The pair's second geom.
    pub geom2: usize,
    /// Sliding friction coefficient of the pair (the larger of the two geoms').
    pub friction: f64,
    /// Contact dimensionality of the pair (the larger of the two geoms').
    pub condim: u32,
    /// Which contact of the pair this is (e.g. the box corner), for warm starts across steps.
    pub feature: u32,
}

impl Contact {
    /// Key that identifies the same contact across steps.
    pub fn key(&self) -> u64 {
        ((self.geom1 as u64) << 40) | ((self.geom2 as u64) << 16) | self.feature as u64
    }
}

/// World pose and shape of a geom during collision.
#[derive(Clone, Copy)]
struct Shape {
    kind: GeomKind,
    pos: DVec3,
    mat: DMat3,
    size: DVec3,
}

/// Fills `data.contacts` for all candidate pairs closer than the contact margin, keeping the
/// deepest `max_contacts`. Needs kinematics and the unconstrained next velocity `v*` in
/// `data.efc.unconstrained_velocity` (for the look-ahead). Allocation-free: `data.contacts` has its capacity.
pub fn detect_contacts(model: &Model, data: &mut Data) {
    velocity::link_velocities(
        model,
        &data.cdof,
        &data.efc.unconstrained_velocity,
        &mut data.cvel_next,
    );
    for (g, geom) in model.geoms.iter().enumerate() {
        let b = geom.body;
        data.geom_xpos[g] = data.xpos[b] + data.xmat[b] * geom.pos;
        data.geom_xmat[g] = data.xmat[b] * model.geom_local_mat[g];
        data.geom_speed[g] = geom_speed_bound(model, data, g);
    }
    data.contacts.clear();
    data.contacts_dropped = 0;
    let capacity = model.opt.solver.max_contacts;
    let h = model.opt.timestep;
    for pair in &model.collision_pairs {
        let (g1, g2) = (pair.geom1, pair.geom2);
        // Look ahead by how far the two geoms can approach within one step.
        let margin =
            model.opt.solver.contact_margin + h * (data.geom_speed[g1] + data.geom_speed[g2]);
        let (p1, p2) = (data.geom_xpos[g1], data.geom_xpos[g2]);
        let kind1 = model.geoms[g1].kind;
        // Bounding-sphere test (planes: distance of the centre above the plane), squared.
        if kind1 == GeomKind::Plane {
            if data.geom_xmat[g1].col(2).dot(p2 - p1) > model.geom_rbound[g2] + margin {
                continue;
            }
        } else {
            let reach = model.geom_rbound[g1] + model.geom_rbound[g2] + margin;
            if (p2 - p1).length_squared() > reach * reach {
                continue;
            }
        }
        let s1 = Shape {
            kind: kind1,
            pos: p1,
            mat: data.geom_xmat[g1],
            size: model.geoms[g1].size,
        };
        let s2 = Shape {
            kind: model.geoms[g2].kind,
            pos: p2,
            mat: data.geom_xmat[g2],
            size: model.geoms[g2].size,
        };
        let template = Contact {
            geom1: g1,
            geom2: g2,
            friction: pair.friction,
            condim: pair.condim,
            ..Default::default()
        };
        let contacts = &mut data.contacts;
        let dropped = &mut data.contacts_dropped;
        collide(&s1, &s2, margin, &mut |pos, normal, dist, feature| {
            if dist >= margin {
                return;
            }
            let c = Contact {
                pos,
                normal,
                dist,
                feature,
                ..template
            };
            if contacts.len() < capacity {
                contacts.push(c);
            } else {
                *dropped += 1;
                // Replace the shallowest kept contact if this one is deeper.
                let (worst, worst_dist) = contacts
                    .iter()
                    .enumerate()
                    .map(|(i, k)| (i, k.dist))
                    .fold((0, f64::NEG_INFINITY), |a, b| if b.1 > a.1 { b } else { a });
                if dist < worst_dist {
                    contacts[worst] = c;
                }
            }
        });
    }
}

/// Upper bound of the speed of any point of geom `g` this step (m/s): |v(centre)| + |ω| r_bound,
/// the larger of its values at the current velocity and at the unconstrained next one `v*`
/// (which holds this step's gravity and actuation).
fn geom_speed_bound(model: &Model, data: &Data, g: usize) -> f64 {
    match model.bodies[model.geoms[g].body].motion_dof {
        None => 0.0,
        Some(d) => {
            let r = model.geom_rbound[g];
            let bound = |v: SpatialVec| {
                v.velocity_at(data.geom_xpos[g]).length()
                    + if r.is_finite() {
                        v.ang.length() * r
                    } else {
                        0.0
                    }
            };
            bound(data.cvel[d]).max(bound(data.cvel_next[d]))
        }
    }
}

type Emit<'a> = dyn FnMut(DVec3, DVec3, f64, u32) + 'a;

fn collide(a: &Shape, b: &Shape, margin: f64, emit: &mut Emit) {
    use GeomKind::*;
    match (a.kind, b.kind) {
        (Plane, Sphere) => plane_sphere(a, b.pos, b.size.x, 0, emit),
        (Plane, Capsule) => {
            let (p0, p1) = segment(b);
            plane_sphere(a, p0, b.size.x, 0, emit);
            plane_sphere(a, p1, b.size.x, 1, emit);
        }
        (Plane, Box) => plane_box(a, b, emit),
        (Plane, Cylinder) => plane_cylinder(a, b, emit),
        (Plane, Ellipsoid) => plane_ellipsoid(a, b, emit),
        _ => {
            let a = as_basic(a);
            let b = as_basic(b);
            match (a.kind, b.kind) {
                (Sphere, Sphere) => sphere_sphere(a.pos, a.size.x, b.pos, b.size.x, 0, emit),
                (Sphere, Capsule) => {
                    let (p0, p1) = segment(&b);
                    let t = closest_on_segment(p0, p1, a.pos);
                    sphere_sphere(a.pos, a.size.x, p0.lerp(p1, t), b.size.x, 0, emit);
                }
                (Capsule, Capsule) => capsule_capsule(&a, &b, emit),
                (Sphere, Box) => sphere_box(a.pos, a.size.x, &b, 0, false, emit),
                (Capsule, Box) => {
                    let (p0, p1) = segment(&a);
                    segment_box(p0, p1, a.size.x, &b, 0, false, margin, emit);
                }
                (Box, Box) => box_box(&a, &b, margin, emit),
                // as_basic maps every kind to sphere, capsule or box, in canonical order.
                _ => {}
            }
        }
    }
}

/// Cylinders become capsules, ellipsoids spheres (see the module docs).
fn as_basic(s: &Shape) -> Shape {
    match s.kind {
        GeomKind::Cylinder => Shape {
            kind: GeomKind::Capsule,
            ..*s
        },
        GeomKind::Ellipsoid => Shape {
            kind: GeomKind::Sphere,
            size: DVec3::splat(s.size.max_element()),
            ..*s
        },
        _ => *s,
    }
}

/// End points of a capsule's (or cylinder's) axis segment.
fn segment(s: &Shape) -> (DVec3, DVec3) {
    let half = s.mat.col(2) * s.size.y;
    (s.pos - half, s.pos + half)
}

fn plane_sphere(plane: &Shape, center: DVec3, r: f64, feature: u32, emit: &mut Emit) {
    let n = plane.mat.col(2);
    let dist = n.dot(center - plane.pos) - r;
    emit(center - n * (r + 0.5 * dist), n, dist, feature);
}

fn plane_box(plane: &Shape, bx: &Shape, emit: &mut Emit) {
    let n = plane.mat.col(2);
    for k in 0..8u32 {
        let sign = DVec3::new(
            if k & 1 == 0 { -1.0 } else { 1.0 },
            if k & 2 == 0 { -1.0 } else { 1.0 },
            if k & 4 == 0 { -1.0 } else { 1.0 },
        );
        let corner = bx.pos + bx.mat * (sign * bx.size);
        let dist = n.dot(corner - plane.pos);
        emit(corner - n * (0.5 * dist), n, dist, k);
    }
}

fn plane_cylinder(plane: &Shape, cyl: &Shape, emit: &mut Emit) {
    let n = plane.mat.col(2);
    let axis = cyl.mat.col(2);
    // Rim direction pointing most against the normal; a near-vertical axis falls back to x.
    let mut radial = -(n - axis * axis.dot(n));
    if radial.length() < 1e-9 {
        radial = cyl.mat.col(0);
    }
    let radial = radial.normalize();
    let other = axis.cross(radial);
    let (c120, s120) = (
        (2.0 * std::f64::consts::PI / 3.0).cos(),
        (2.0 * std::f64::consts::PI / 3.0).sin(),
    );
    let dirs = [
        radial,
        radial * c120 + other * s120,
        radial * c120 - other * s120,
    ];
    let mut feature = 0;
    for cap in [-1.0, 1.0] {
        let centre = cyl.pos + axis * (cap * cyl.size.y);
        for d in dirs {
            let p = centre + d * cyl.size.x;
            let dist = n.dot(p - plane.pos);
            emit(p - n * (0.5 * dist), n, dist, feature);
            feature += 1;
        }
    }
}

fn plane_ellipsoid(plane: &Shape, ell: &Shape, emit: &mut Emit) {
    let n = plane.mat.col(2);
    // Support point in −n: p = c − R S² Rᵀ n / |S Rᵀ n|, S = diag(radii).
    let nl = ell.mat.transpose() * n;
    let sn = nl * ell.size;
    let len = sn.length();
    let p = ell.pos - ell.mat * (sn * ell.size / len);
    let dist = n.dot(p - plane.pos);
    emit(p - n * (0.5 * dist), n, dist, 0);
}

fn sphere_sphere(c1: DVec3, r1: f64, c2: DVec3, r2: f64, feature: u32, emit: &mut Emit) {
    let d = c2 - c1;
    let len = d.length();
    let n = if len > 1e-12 { d / len } else { DVec3::Z };
    let dist = len - r1 - r2;
    emit(c1 + n * (r1 + 0.5 * dist), n, dist, feature);
}

/// Parameter t ∈ [0, 1] of the point of segment p0–p1 closest to `p`.
fn closest_on_segment(p0: DVec3, p1: DVec3, p: DVec3) -> f64 {
    let d = p1 - p0;
    let l2 = d.length_squared();
    if l2 < 1e-24 {
        0.0
    } else {
        ((p - p0).dot(d) / l2).clamp(0.0, 1.0)
    }
}

/// Closest points of two segments (Ericson, *Real-Time Collision Detection* §5.1.9): (s, t).
fn closest_segments(p1: DVec3, q1: DVec3, p2: DVec3, q2: DVec3) -> (f64, f64) {
    let d1 = q1 - p1;
    let d2 = q2 - p2;
    let r = p1 - p2;
    let a = d1.length_squared();
    let e = d2.length_squared();
    let f = d2.dot(r);
    if a < 1e-24 && e < 1e-24 {
        return (0.0, 0.0);
    }
    if a < 1e-24 {
        return (0.0, (f / e).clamp(0.0, 1.0));
    }
    let c = d1.dot(r);
    if e < 1e-24 {
        return ((-c / a).clamp(0.0, 1.0), 0.0);
    }
    let b = d1.dot(d2);
    let denom = a * e - b * b;
    let mut s = if denom > 1e-18 * a * e {
        ((b * f - c * e) / denom).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let mut t = (b * s + f) / e;
    if t < 0.0 {
        t = 0.0;
        s = (-c / a).clamp(0.0, 1.0);
    } else if t > 1.0 {
        t = 1.0;
        s = ((b - c) / a).clamp(0.0, 1.0);
    }
    (s, t)
}

fn capsule_capsule(a: &Shape, b: &Shape, emit: &mut Emit) {
    let (p1, q1) = segment(a);
    let (p2, q2) = segment(b);
    let (s, t) = closest_segments(p1, q1, p2, q2);
    sphere_sphere(p1.lerp(q1, s), a.size.x, p2.lerp(q2, t), b.size.x, 0, emit);
    // Nearly parallel capsules touch along a line: add the end points as a second support.
    let (da, db) = ((q1 - p1).normalize_or_zero(), (q2 - p2).normalize_or_zero());
    if da.dot(db).abs() > 0.99 {
        for (k, end) in [p1, q1].into_iter().enumerate() {
            let tb = closest_on_segment(p2, q2, end);
            if tb > 0.0 && tb < 1.0 {
                sphere_sphere(end, a.size.x, p2.lerp(q2, tb), b.size.x, 1 + k as u32, emit);
            }
        }
    }
}

/// Signed distance from a point to a box surface, the outward normal there, and the closest
/// surface point.
fn point_box(p: DVec3, bx: &Shape) -> (f64, DVec3, DVec3) {
    let local = bx.mat.transpose() * (p - bx.pos);
    let h = bx.size;
    let clamped = local.clamp(-h, h);
    if clamped != local {
        let d = local - clamped;
        let len = d.length();
        return (len, bx.mat * (d / len), bx.pos + bx.mat * clamped);
    }
    // Inside: leave through the nearest face.
    let depth = h - local.abs();
    let k = if depth.x <= depth.y && depth.x <= depth.z {
        0
    } else if depth.y <= depth.z {
        1
    } else {
        2
    };
    let mut n_local = DVec3::ZERO;
    n_local[k] = if local[k] >= 0.0 { 1.0 } else { -1.0 };
    let mut surface = local;
    surface[k] = n_local[k] * h[k];
    (-depth[k], bx.mat * n_local, bx.pos + bx.mat * surface)
}

/// Sphere (centre `c`, radius `r`) against a box. `box_first` flips the normal for a pair
/// whose first geom is the box.
fn sphere_box(c: DVec3, r: f64, bx: &Shape, feature: u32, box_first: bool, emit: &mut Emit) {
    let (d, n_box_out, surface) = point_box(c, bx);
    let dist = d - r;
    // Normal from the sphere toward the box is −n_box_out.
    let n = if box_first { n_box_out } else { -n_box_out };
    emit(surface + n_box_out * (0.5 * dist), n, dist, feature);
}

/// A capsule axis (or a box edge when r = 0) against a box: both end points, and the closest
/// interior point when it is closer than both (found by golden-section search, the distance
/// being convex along the segment).
#[allow(clippy::too_many_arguments)]
fn segment_box(
    p0: DVec3,
    p1: DVec3,
    r: f64,
    bx: &Shape,
    feature: u32,
    box_first: bool,
    margin: f64,
    emit: &mut Emit,
) {
    // The search runs in the box's frame.
    let to_local = bx.mat.transpose();
    let (l0, l1) = (to_local * (p0 - bx.pos), to_local * (p1 - bx.pos));
    let dist_at = |t: f64| local_box_distance(l0.lerp(l1, t), bx.size);
    let (d0, d1) = (dist_at(0.0), dist_at(1.0));
    sphere_box(p0, r, bx, feature, box_first, emit);
    sphere_box(p1, r, bx, feature + 1, box_first, emit);
    // The distance is 1-Lipschitz along the segment (length ℓ), so no interior point is
    // closer than (d0 + d1 − ℓ)/2: most pairs end here.
    if 0.5 * (d0 + d1 - (l1 - l0).length()) - r >= margin {
        return;
    }
    // The signed distance is convex along the segment, so if it rises into the segment from
    // an end point outside the box (gradient: the unit vector from the box to the point), that
    // end is the closest point and no interior contact exists.
    let rises_from = |l: DVec3, into: DVec3| {
        let away = l - l.clamp(-bx.size, bx.size);
        away != DVec3::ZERO && away.dot(into) >= 0.0
    };
    if rises_from(l0, l1 - l0) || rises_from(l1, l0 - l1) {
        return;
    }
    let t = match closest_outside_box(l0, l1, bx.size) {
        Some(t) => t,
        None => golden_section_minimum(&dist_at),
    };
    let dt = dist_at(t);
    if dt < d0.min(d1) - 1e-6 && dt - r < margin {
        sphere_box(p0.lerp(p1, t), r, bx, feature + 2, box_first, emit);
    }
}

/// The parameter t ∈ [0, 1] of the point of the segment `l0 + t (l1 − l0)` (box frame) closest
/// to the box with half sizes `h`, exactly, when the whole segment stays outside the box; None
/// when it reaches the box. The squared distance `Σ_k max(0, |x_k(t)| − h_k)²` is a convex
/// piecewise quadratic whose pieces end where a coordinate crosses ±h_k: on each piece the
/// violated bounds are fixed, `g(t) = Σ (d_k t + l0_k − s_k)²` over them, minimised at
/// `t = −Σ d_k (l0_k − s_k) / Σ d_k²` (clamped to the piece); the least of the pieces' minima
/// is the minimum.
fn closest_outside_box(l0: DVec3, l1: DVec3, h: DVec3) -> Option<f64> {
    let d = l1 - l0;
    // Piece ends: 0, 1 and the crossings inside (0, 1), sorted (at most 8).
    let mut ends = [0.0f64; 8];
    let mut n = 0;
    let mut push = |t: f64| {
        let mut i = n;
        while i > 0 && ends[i - 1] > t {
            ends[i] = ends[i - 1];
            i -= 1;
        }
        ends[i] = t;
        n += 1;
    };
    push(0.0);
    push(1.0);
    for k in 0..3 {
        if d[k] != 0.0 {
            for bound in [-h[k], h[k]] {
                let t = (bound - l0[k]) / d[k];
                if t > 0.0 && t < 1.0 {
                    push(t);
                }
            }
        }
    }
    let squared_distance = |t: f64| {
        let x = l0 + d * t;
        (x - x.clamp(-h, h)).length_squared()
    };
    let mut best = (f64::INFINITY, 0.0);
    for piece in ends[..n].windows(2) {
        let (ta, tb) = (piece[0], piece[1]);
        if tb <= ta {
            continue;
        }
        let mid = l0 + d * (0.5 * (ta + tb));
        let (mut curvature, mut slope) = (0.0, 0.0);
        for k in 0..3 {
            let bound = if mid[k] > h[k] {
                h[k]
            } else if mid[k] < -h[k] {
                -h[k]
            } else {
                continue;
            };
            curvature += d[k] * d[k];
            slope += d[k] * (l0[k] - bound);
        }
        let t = if curvature > 0.0 {
            (-slope / curvature).clamp(ta, tb)
        } else {
            ta
        };
        let g = squared_distance(t);
        if g < best.0 {
            best = (g, t);
        }
    }
    (best.0 > 0.0).then_some(best.1)
}

/// The minimiser on [0, 1] of a convex `f`, by golden-section search (to about 1e-8).
fn golden_section_minimum(f: &dyn Fn(f64) -> f64) -> f64 {
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let mut x1 = hi - g * (hi - lo);
    let mut x2 = lo + g * (hi - lo);
    let (mut f1, mut f2) = (f(x1), f(x2));
    for _ in 0..40 {
        if f1 < f2 {
            hi = x2;
            x2 = x1;
            f2 = f1;
            x1 = hi - g * (hi - lo);
            f1 = f(x1);
        } else {
            lo = x1;
            x1 = x2;
            f1 = f2;
            x2 = lo + g * (hi - lo);
            f2 = f(x2);
        }
    }
    0.5 * (lo + hi)
}

/// Signed distance (m) from a point in a box's frame to the surface of the box with half
/// sizes `h` (negative inside: minus the depth below the nearest face); as [`point_box`].
fn local_box_distance(local: DVec3, h: DVec3) -> f64 {
    let clamped = local.clamp(-h, h);
    if clamped != local {
        (local - clamped).length()
    } else {
        -(h - local.abs()).min_element()
    }
}

/// Separating-axis test: whether the boxes are farther apart than `margin` along one of the 15
/// candidate axes (face normals of each, and the pairwise edge cross products).
fn boxes_separated(a: &Shape, b: &Shape, margin: f64) -> bool {
    let d = b.pos - a.pos;
    let radius = |s: &Shape, axis: DVec3| {
        (0..3)
            .map(|k| s.size[k] * s.mat.col(k).dot(axis).abs())
            .sum::<f64>()
    };
    let separated = |axis: DVec3| {
        let len = axis.length();
        if len < 1e-9 {
            return false;
        }
        let axis = axis / len;
        d.dot(axis).abs() > radius(a, axis) + radius(b, axis) + margin
    };
    for k in 0..3 {
        if separated(a.mat.col(k)) || separated(b.mat.col(k)) {
            return true;
        }
    }
    for i in 0..3 {
        for j in 0..3 {
            if separated(a.mat.col(i).cross(b.mat.col(j))) {
                return true;
            }
        }
    }
    false
}

fn box_box(a: &Shape, b: &Shape, margin: f64, emit: &mut Emit) {
    if boxes_separated(a, b, margin) {
        return;
    }
    let corner = |s: &Shape, k: u32| {
        let sign = DVec3::new(
            if k & 1 == 0 { -1.0 } else { 1.0 },
            if k & 2 == 0 { -1.0 } else { 1.0 },
            if k & 4 == 0 { -1.0 } else { 1.0 },
        );
        s.pos + s.mat * (sign * s.size)
    };
    // Corners of each box against the other (face contacts).
    for k in 0..8 {
        sphere_box(corner(a, k), 0.0, b, k, false, emit);
        sphere_box(corner(b, k), 0.0, a, 8 + k, true, emit);
    }
    // Edges of `a` against `b` (edge–edge contacts): only the interior closest points.
    const EDGES: [(u32, u32); 12] = [
        (0, 1),
        (2, 3),
        (4, 5),
        (6, 7),
        (0, 2),
        (1, 3),
        (4, 6),
        (5, 7),
        (0, 4),
        (1, 5),
        (2, 6),
        (3, 7),
    ];
    for (e, (i, j)) in EDGES.iter().enumerate() {
        let feature = 16 + 3 * e as u32;
        let mut interior = |pos: DVec3, n: DVec3, dist: f64, f: u32| {
            if f == feature + 2 {
                emit(pos, n, dist, f);
            }
        };
        segment_box(
            corner(a, *i),
            corner(a, *j),
            0.0,
            b,
            feature,
            false,
            margin,
            &mut interior,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn collect(a: &Shape, b: &Shape) -> Vec<(DVec3, DVec3, f64, u32)> {
        let mut out = Vec::new();
        collide(a, b, 0.01, &mut |p, n, d, f| {
            if d < 0.01 {
                out.push((p, n, d, f))
            }
        });
        out
    }

    fn ground() -> Shape {
        Shape {
            kind: GeomKind::Plane,
            pos: DVec3::ZERO,
            mat: DMat3::IDENTITY,
            size: DVec3::new(1.0, 1.0, 0.1),
        }
    }

    #[test]
    fn sphere_on_plane() {
        let s = Shape {
            kind: GeomKind::Sphere,
            pos: DVec3::new(0.3, 0.2, 0.095),
            mat: DMat3::IDENTITY,
            size: DVec3::splat(0.1),
        };
        let c = collect(&ground(), &s);
        assert_eq!(c.len(), 1);
        assert!((c[0].2 + 0.005).abs() < 1e-12);
        assert!((c[0].1 - DVec3::Z).length() < 1e-12);
    }

    #[test]
    fn box_resting_on_plane_has_four_corners() {
        let b = Shape {
            kind: GeomKind::Box,
            pos: DVec3::new(0.0, 0.0, 0.2),
            mat: DMat3::IDENTITY,
            size: DVec3::new(0.1, 0.2, 0.2),
        };
        let c = collect(&ground(), &b);
        assert_eq!(c.len(), 4);
        assert!(c.iter().all(|k| k.2.abs() < 1e-12));
    }

    #[test]
    fn crossed_capsules_touch_at_closest_points() {
        let rot = DMat3::from_rotation_x(std::f64::consts::FRAC_PI_2);
        let a = Shape {
            kind: GeomKind::Capsule,
            pos: DVec3::ZERO,
            mat: DMat3::from_rotation_y(std::f64::consts::FRAC_PI_2),
            size: DVec3::new(0.05, 0.5, 0.0),
        };
        let b = Shape {
            kind: GeomKind::Capsule,
            pos: DVec3::new(0.1, 0.2, 0.09),
            mat: rot,
            size: DVec3::new(0.05, 0.5, 0.0),
        };
        let c = collect(&a, &b);
        assert_eq!(c.len(), 1);
        assert!((c[0].2 + 0.01).abs() < 1e-12);
        assert!((c[0].1 - DVec3::Z).length() < 1e-12);
    }

    #[test]
    fn sphere_inside_box_leaves_through_nearest_face() {
        let b = Shape {
            kind: GeomKind::Box,
            pos: DVec3::ZERO,
            mat: DMat3::IDENTITY,
            size: DVec3::splat(0.5),
        };
        let (d, n, _) = point_box(DVec3::new(0.1, 0.45, 0.0), &b);
        assert!((d + 0.05).abs() < 1e-12);
        assert!((n - DVec3::Y).length() < 1e-12);
    }

    #[test]
    fn stacked_boxes_make_face_contacts() {
        // A smaller box resting 1 mm deep on a larger one: its four bottom corners touch the top face.
        let a = Shape {
            kind: GeomKind::Box,
            pos: DVec3::ZERO,
            mat: DMat3::IDENTITY,
            size: DVec3::splat(0.5),
        };
        let b = Shape {
            kind: GeomKind::Box,
            pos: DVec3::new(0.0, 0.0, 0.899),
            mat: DMat3::IDENTITY,
            size: DVec3::new(0.4, 0.3, 0.4),
        };
        let c = collect(&a, &b);
        let deep: Vec<_> = c.iter().filter(|k| k.2 < 0.0).collect();
        assert_eq!(deep.len(), 4, "{c:?}");
        assert!(deep
            .iter()
            .all(|k| (k.1 - DVec3::Z).length() < 1e-9 && (k.2 + 0.001).abs() < 1e-9));
    }

    /// A capsule passing a box edge: its closest approach is inside the segment, found to
    /// within 1e-9 m of a dense sampling; and a capsule farther than the margin makes no
    /// contact at all (the Lipschitz bound prunes it).
    #[test]
    fn capsule_across_box_edge_touches_at_interior_point() {
        let bx = Shape {
            kind: GeomKind::Box,
            pos: DVec3::new(0.1, -0.2, 0.3),
            mat: DMat3::from_rotation_z(0.4) * DMat3::from_rotation_x(0.2),
            size: DVec3::new(0.2, 0.1, 0.15),
        };
        // Capsule axis along world y through a point just beyond the box's +x +z edge.
        let edge = bx.pos + bx.mat * DVec3::new(0.2, 0.0, 0.15);
        let outward = (bx.mat * DVec3::new(1.0, 0.0, 1.0)).normalize();
        let axis = bx.mat * DVec3::Y;
        for (gap, expect_contact) in [(-0.004, true), (0.005, true), (0.05, false)] {
            let r = 0.03;
            let centre = edge + outward * (r + gap);
            let cap = Shape {
                kind: GeomKind::Capsule,
                pos: centre,
                mat: DMat3::from_quat(glam::DQuat::from_rotation_arc(DVec3::Z, axis)),
                size: DVec3::new(r, 0.4, 0.0),
            };
            let (p0, p1) = segment(&cap);
            let sampled = (0..=100_000)
                .map(|k| point_box(p0.lerp(p1, k as f64 / 100_000.0), &bx).0 - r)
                .fold(f64::INFINITY, f64::min);
            let c = collect(&cap, &bx);
            let interior: Vec<_> = c.iter().filter(|k| k.3 == 2).collect();
            if expect_contact {
                assert_eq!(interior.len(), 1, "gap {gap}: {c:?}");
                assert!(
                    (interior[0].2 - sampled).abs() < 1e-9,
                    "gap {gap}: {c:?} vs {sampled}"
                );
                assert!((interior[0].2 - gap).abs() < 1e-9, "gap {gap}: {c:?}");
            } else {
                assert!(c.is_empty(), "gap {gap}: {c:?}");
            }
        }
    }

    /// A capsule pointing away from a box: the distance rises from the near end along the
    /// whole axis, so the end point is the only contact (no interior search), at the distance
    /// a dense sampling finds.
    /// The exact closest point of a segment outside a box agrees with a dense sampling of the
    /// segment (never farther than its best sample, closer by at most the sampling step), and
    /// a segment that reaches the box is left to the search.
    #[test]
    fn segment_outside_box_closest_point_matches_sampling() {
        let mut s = 0x9e37_79b9_7f4a_7c15u64;
        let mut uniform = |lo: f64, hi: f64| {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            lo + (hi - lo) * (s % 1_000_000) as f64 / 1_000_000.0
        };
        let (mut outside, mut reaching) = (0, 0);
        for _ in 0..500 {
            let h = DVec3::new(uniform(0.05, 0.3), uniform(0.05, 0.3), uniform(0.05, 0.3));
            let l0 = DVec3::new(uniform(-0.6, 0.6), uniform(-0.6, 0.6), uniform(-0.6, 0.6));
            let l1 = DVec3::new(uniform(-0.6, 0.6), uniform(-0.6, 0.6), uniform(-0.6, 0.6));
            let dist = |t: f64| {
                let x = l0.lerp(l1, t);
                (x - x.clamp(-h, h)).length()
            };
            let samples = 20_000;
            let sampled = (0..=samples)
                .map(|i| dist(i as f64 / samples as f64))
                .fold(f64::INFINITY, f64::min);
            match closest_outside_box(l0, l1, h) {
                Some(t) => {
                    outside += 1;
                    let exact = dist(t);
                    let step = (l1 - l0).length() / samples as f64;
                    assert!(
                        exact <= sampled + 1e-12,
                        "exact {exact} > sampled {sampled}"
                    );
                    assert!(exact >= sampled - step, "exact {exact} far below {sampled}");
                }
                None => {
                    reaching += 1;
                    assert!(sampled < 1e-3, "segment {l0} → {l1} kept out at {sampled}");
                }
            }
        }
        assert!(
            outside > 100 && reaching > 50,
            "{outside} outside, {reaching} reaching"
        );
    }

    #[test]
    fn capsule_pointing_away_touches_with_its_end() {
        let bx = Shape {
            kind: GeomKind::Box,
            pos: DVec3::ZERO,
            mat: DMat3::from_rotation_z(0.3),
            size: DVec3::new(0.2, 0.1, 0.15),
        };
        let r = 0.03;
        let near = bx.mat * DVec3::new(0.2 + r + 0.001, 0.02, 0.01);
        let axis = (bx.mat * DVec3::new(1.0, 0.3, 0.2)).normalize();
        let half = 0.2;
        let cap = Shape {
            kind: GeomKind::Capsule,
            pos: near + axis * half,
            mat: DMat3::from_quat(glam::DQuat::from_rotation_arc(DVec3::Z, axis)),
            size: DVec3::new(r, half, 0.0),
        };
        let (p0, p1) = segment(&cap);
        let sampled = (0..=100_000)
            .map(|k| point_box(p0.lerp(p1, k as f64 / 100_000.0), &bx).0 - r)
            .fold(f64::INFINITY, f64::min);
        let c = collect(&cap, &bx);
        assert!(c.iter().all(|k| k.3 != 2), "{c:?}");
        let closest = c.iter().map(|k| k.2).fold(f64::INFINITY, f64::min);
        assert!((closest - sampled).abs() < 1e-12, "{c:?} vs {sampled}");
        assert!((closest - 0.001).abs() < 1e-12, "{c:?}");
    }
}
