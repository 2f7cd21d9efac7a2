//! Velocity-level constraint solve: contacts with Coulomb friction, joint limits and joint
//! friction loss, by projected Gauss–Seidel (PGS) on impulses in joint space; then a separate
//! position-level recovery of penetrations.
//!
//! # What is solved
//! Given the unconstrained next velocity `v* = M̃⁻¹ (M q̇ + h (τ − C))` (see [`crate::step`]),
//! find impulses `λ` (N·s) on constraint rows `J` with
//!   q̇⁺ = v* + M̃⁻¹ Jᵀ λ
//! such that
//! - per contact (normal n, tangents t₁, t₂, friction μ): λ_n ≥ 0, J_n q̇⁺ ≥ b,
//!   λ_n (J_n q̇⁺ − b) = 0, ‖λ_t‖ ≤ μ λ_n, and a sliding contact's friction opposes its
//!   velocity (maximal dissipation) — Coulomb's law, no restitution;
//! - per joint limit: the same unilateral law on the joint velocity, without friction;
//! - per joint with friction loss: |λ| ≤ frictionloss·h, zero joint velocity while inside.
//!
//! Servos enter through `M̃` and `v*`, linearised at the solution of the servo Newton solve
//! (unsaturated servos as implicit damping, saturated ones as constant torques).
//!
//! The velocity target is `b = −d/h` for a gap `d ≥ 0` (a gap may close within this step but
//! no further: speculative rows, so a contact is in place the moment two geoms touch and
//! nothing tunnels) and `b = 0` for a penetration (`d < 0`). With `b ≤ 0` the problem is always
//! feasible and the solve never adds kinetic energy.
//!
//! # Penetration recovery
//! Penetration beyond `slop` is removed at the position level ("split impulse"): a second PGS
//! on the normal and limit rows finds a pseudo-velocity `w = M̃⁻¹ Jᵀ μ` with
//! `J w ≥ min(β (−d − slop) / h, v_max)`, μ ≥ 0; the positions move by `h w` and `q̇` does not,
//! so recovery cannot pump energy into the motion.
//!
//! # Parameters
//! [`crate::model::SolverSettings`]. MJCF's `solref`/`solimp` (MuJoCo's soft constraints) are
//! ignored: these constraints are hard. condim 1 gives a frictionless contact; condim 3, 4 and 6
//! give sliding friction only (torsional and rolling friction are not modelled).
//!
//! # How
//! PGS over blocks: a contact's normal row, then its two tangents as one 2×2 block solved
//! exactly on the friction disk ([`friction_block`]); limits and friction loss as scalars. Warm-started from the previous step's impulses of the same constraints (unless that
//! start would raise the energy), until no impulse changes by more than `tolerance`.

use crate::collision::Contact;
use crate::crba;
use crate::data::Data;
use crate::jacobian::for_each_chain_dof;
use crate::model::{JointKind, Model};
use crate::spatial::SpatialVec;
use glam::DVec3;

/// What a block of rows constrains.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BlockKind {
    /// A contact: one normal row, then two tangent rows if it has friction.
    Contact { friction: f64, dist: f64 },
    /// A joint limit (unilateral, one row) at distance `dist` from the limit.
    Limit { dist: f64 },
    /// Joint friction loss: |λ| ≤ bound (one row).
    FrictionLoss { bound: f64 },
}

/// A group of consecutive rows solved together.
#[derive(Clone, Copy, Debug)]
pub struct Block {
    pub kind: BlockKind,
    pub start: usize,
    pub dim: usize,
    /// Identifies the same constraint in the next step (for warm starts).
    pub key: u64,
    /// A_00, the Delassus diagonal of the first row, and its inverse (0 if degenerate).
    pub a00: f64,
    pub inv_a00: f64,
    /// Inverse of the 2×2 tangent block of a frictional contact, row-major.
    pub inv_att: [f64; 4],
}

/// The constraint rows of one step and the solver's scratch; sized once from the model.
#[derive(Clone, Debug)]
pub struct ConstraintRows {
    pub nv: usize,
    pub max_rows: usize,
    pub nrows: usize,
    /// Row-major `J` (max_rows × nv) and `M̃⁻¹ Jᵀ` stored as rows (max_rows × nv).
    pub j: Vec<f64>,
    pub minv_jt: Vec<f64>,
    /// Lower bound `b` on the row velocity (unilateral rows) or 0.
    pub target: Vec<f64>,
    pub lambda: Vec<f64>,
    pub blocks: Vec<Block>,
    /// Warm-start memory: keys and impulses of the previous step's blocks.
    pub prev_keys: Vec<u64>,
    pub prev_lambda: Vec<[f64; 3]>,
    /// Velocity being solved for (nv): holds `v*` on entry, `q̇⁺` on exit.
    pub velocity: Vec<f64>,
    /// Pseudo-velocity of penetration recovery (nv), valid when `has_pseudo_velocity`.
    pub pseudo_velocity: Vec<f64>,
    pub has_pseudo_velocity: bool,
    /// Scratch for the unconstrained velocity (nv).
    pub free_velocity: Vec<f64>,
    /// Sweeps used by the last velocity solve.
    pub iterations_used: usize,
}

impl ConstraintRows {
    pub fn new(model: &Model) -> Self {
        let nv = model.nv;
        let max_contacts = model.opt.solver.max_contacts;
        let limited = model
            .joints
            .iter()
            .filter(|j| j.limited && matches!(j.kind, JointKind::Hinge | JointKind::Slide))
            .count();
        let friction = model
            .joints
            .iter()
            .filter(|j| j.frictionloss > 0.0)
            .map(|j| j.kind.nv())
            .sum::<usize>();
        let max_blocks = max_contacts + 2 * limited + friction;
        let max_rows = 3 * max_contacts + 2 * limited + friction;
        ConstraintRows {
            nv,
            max_rows,
            nrows: 0,
            j: vec![0.0; max_rows * nv],
            minv_jt: vec![0.0; max_rows * nv],
            target: vec![0.0; max_rows],
            lambda: vec![0.0; max_rows],
            blocks: Vec::with_capacity(max_blocks),
            prev_keys: Vec::with_capacity(max_blocks),
            prev_lambda: Vec::with_capacity(max_blocks),
            velocity: vec![0.0; nv],
            pseudo_velocity: vec![0.0; nv],
            has_pseudo_velocity: false,
            free_velocity: vec![0.0; nv],
            iterations_used: 0,
        }
    }

    fn row(&self, r: usize) -> &[f64] {
        &self.j[r * self.nv..(r + 1) * self.nv]
    }

    fn push_block(&mut self, kind: BlockKind, dim: usize, key: u64) -> usize {
        let start = self.nrows;
        self.blocks.push(Block {
            kind,
            start,
            dim,
            key,
            a00: 0.0,
            inv_a00: 0.0,
            inv_att: [0.0; 4],
        });
        self.nrows += dim;
        for r in start..start + dim {
            self.j[r * self.nv..(r + 1) * self.nv].fill(0.0);
            self.target[r] = 0.0;
        }
        start
    }
}

/// Tangent directions of a contact normal, deterministic.
pub fn tangent_frame(n: DVec3) -> (DVec3, DVec3) {
    let a = if n.x.abs() < 0.57 {
        DVec3::X
    } else if n.y.abs() < 0.57 {
        DVec3::Y
    } else {
        DVec3::Z
    };
    let t1 = n.cross(a).normalize();
    (t1, n.cross(t1))
}

/// Builds the rows (contacts, limits and friction loss; none when `contacts_and_limits` is
/// false), solves for the impulses and leaves `q̇⁺` in `data.efc.velocity`, which must
/// hold `v*` on entry, and the recovery pseudo-velocity in `data.efc.pseudo_velocity`.
/// `M̃` must be factored in `data.qld`/`data.qld_diag`.
pub fn solve_constraints(model: &Model, data: &mut Data, h: f64, contacts_and_limits: bool) {
    build_rows(model, data, h, contacts_and_limits);
    let efc = &mut data.efc;
    efc.has_pseudo_velocity = false;
    if efc.nrows == 0 {
        efc.prev_keys.clear();
        efc.prev_lambda.clear();
        efc.iterations_used = 0;
        return;
    }
    let nv = efc.nv;
    for r in 0..efc.nrows {
        let (src, dst) = (
            &efc.j[r * nv..(r + 1) * nv],
            &mut efc.minv_jt[r * nv..(r + 1) * nv],
        );
        dst.copy_from_slice(src);
        crba::solve_with_factor(model, &data.qld, &data.qld_diag, dst);
    }
    prepare_blocks(efc);
    efc.free_velocity.copy_from_slice(&efc.velocity);
    warm_start(model, efc, &data.qld, &data.qld_diag);
    efc.iterations_used = pgs(model, efc, false);
    efc.prev_keys.clear();
    efc.prev_lambda.clear();
    for b in &efc.blocks {
        let mut l = [0.0; 3];
        l[..b.dim].copy_from_slice(&efc.lambda[b.start..b.start + b.dim]);
        efc.prev_keys.push(b.key);
        efc.prev_lambda.push(l);
    }
    recover_penetration(model, efc, h);
}

fn build_rows(model: &Model, data: &mut Data, h: f64, contacts_and_limits: bool) {
    let nv = model.nv;
    let efc = &mut data.efc;
    efc.nrows = 0;
    efc.blocks.clear();
    if contacts_and_limits {
        for c in &data.contacts {
            let frictional = c.condim > 1 && c.friction > 0.0;
            let dim = if frictional { 3 } else { 1 };
            if efc.nrows + dim > efc.max_rows {
                break;
            }
            let friction = if frictional { c.friction } else { 0.0 };
            let start = efc.push_block(
                BlockKind::Contact {
                    friction,
                    dist: c.dist,
                },
                dim,
                c.key(),
            );
            let (t1, t2) = tangent_frame(c.normal);
            for (k, dir) in [c.normal, t1, t2].iter().take(dim).enumerate() {
                let r = start + k;
                contact_row(model, &data.cdof, c, *dir, &mut efc.j[r * nv..(r + 1) * nv]);
            }
            efc.target[start] = (-c.dist / h).min(0.0);
        }
        for (jid, joint) in model.joints.iter().enumerate() {
            if joint.limited && matches!(joint.kind, JointKind::Hinge | JointKind::Slide) {
                let q = data.q[joint.qpos_adr];
                let reach = model.opt.solver.limit_margin + efc.velocity[joint.dof_adr].abs() * h;
                for (side, dist, sign) in [
                    (0u64, q - joint.range[0], 1.0),
                    (1u64, joint.range[1] - q, -1.0),
                ] {
                    if dist < reach && efc.nrows < efc.max_rows {
                        let key = (1u64 << 62) | ((jid as u64) << 1) | side;
                        let r = efc.push_block(BlockKind::Limit { dist }, 1, key);
                        efc.j[r * nv + joint.dof_adr] = sign;
                        efc.target[r] = (-dist / h).min(0.0);
                    }
                }
            }
            if joint.frictionloss > 0.0 {
                for k in 0..joint.kind.nv() {
                    if efc.nrows >= efc.max_rows {
                        break;
                    }
                    let key = (2u64 << 62) | ((joint.dof_adr + k) as u64);
                    let r = efc.push_block(
                        BlockKind::FrictionLoss {
                            bound: joint.frictionloss * h,
                        },
                        1,
                        key,
                    );
                    efc.j[r * nv + joint.dof_adr + k] = 1.0;
                }
            }
        }
    }
}

/// `row = dirᵀ (J_p,2(p) − J_p,1(p))`: relative velocity of geom2's body over geom1's at the
/// contact point along `dir`.
fn contact_row(model: &Model, cdof: &[SpatialVec], c: &Contact, dir: DVec3, row: &mut [f64]) {
    let b1 = model.geoms[c.geom1].body;
    let b2 = model.geoms[c.geom2].body;
    for_each_chain_dof(model, b2, |i| row[i] += dir.dot(cdof[i].velocity_at(c.pos)));
    for_each_chain_dof(model, b1, |i| row[i] -= dir.dot(cdof[i].velocity_at(c.pos)));
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn axpy(y: &mut [f64], a: f64, x: &[f64]) {
    for (yi, xi) in y.iter_mut().zip(x) {
        *yi += a * xi;
    }
}

/// Diagonal blocks of the Delassus matrix `A = J M̃⁻¹ Jᵀ`, inverted.
fn prepare_blocks(efc: &mut ConstraintRows) {
    let nv = efc.nv;
    for bi in 0..efc.blocks.len() {
        let b = efc.blocks[bi];
        let mrow = |r: usize| &efc.minv_jt[r * nv..(r + 1) * nv];
        let a00 = dot(efc.row(b.start), mrow(b.start));
        let mut block = b;
        block.a00 = a00;
        block.inv_a00 = if a00 > 1e-14 { 1.0 / a00 } else { 0.0 };
        if b.dim == 3 {
            let (r1, r2) = (b.start + 1, b.start + 2);
            let a11 = dot(efc.row(r1), mrow(r1));
            let a12 = dot(efc.row(r1), mrow(r2));
            let a22 = dot(efc.row(r2), mrow(r2));
            let eps = 1e-12 * (a11 + a22).max(1e-12);
            let (a11, a22) = (a11 + eps, a22 + eps);
            let det = a11 * a22 - a12 * a12;
            block.inv_att = if det > 0.0 {
                [a22 / det, -a12 / det, -a12 / det, a11 / det]
            } else {
                [0.0; 4]
            };
        }
        efc.blocks[bi] = block;
    }
}

/// Starts from the previous step's impulses of the same constraints, unless that start is worse
/// than zero impulses for the solve's objective f(λ) = E(v) − E(v*) − λᵀb (E: kinetic energy
/// in M̃), in which case it starts from zero; so warm starts never add energy.
fn warm_start(model: &Model, efc: &mut ConstraintRows, l: &[f64], d: &[f64]) {
    let nv = efc.nv;
    efc.lambda[..efc.nrows].fill(0.0);
    let mut any = false;
    let mut lambda_dot_b = 0.0;
    for bi in 0..efc.blocks.len() {
        let b = efc.blocks[bi];
        if let Some(p) = efc.prev_keys.iter().position(|k| *k == b.key) {
            let prev = efc.prev_lambda[p];
            for (k, &value) in prev.iter().enumerate().take(b.dim) {
                let r = b.start + k;
                efc.lambda[r] = value;
                lambda_dot_b += value * efc.target[r];
                let (v, m) = (&mut efc.velocity, &efc.minv_jt[r * nv..(r + 1) * nv]);
                axpy(v, value, m);
                any = true;
            }
        }
    }
    if any {
        let e_warm = crba::quadratic_form_with_factor(model, l, d, &efc.velocity);
        let e_free = crba::quadratic_form_with_factor(model, l, d, &efc.free_velocity);
        if e_warm - e_free - lambda_dot_b > 0.0 {
            efc.lambda[..efc.nrows].fill(0.0);
            efc.velocity.copy_from_slice(&efc.free_velocity);
        }
    }
}

/// The exact Coulomb update of one contact's tangential impulse, with the other impulses fixed.
///
/// With `A` the 2×2 tangent block, `v` the current tangential velocity and `λ₀` the current
/// impulse, `w = v − A λ₀` is the velocity without this friction. Sticking needs
/// `λ = −A⁻¹ w`; if that lies inside the disk ‖λ‖ ≤ r it is the answer. Otherwise the contact
/// slides and friction opposes the resulting velocity (maximal dissipation):
/// `λ = −r u`, `w − r A u = s u` with s > 0, i.e. `u = (r A + s I)⁻¹ w`, ‖u‖ = 1.
/// In A's eigenbasis (A = Q diag(a₁, a₂) Qᵀ, w̃ = Qᵀ w), ‖u(s)‖² = Σ w̃ₖ² / (r aₖ + s)², and
/// φ(s) = 1/‖u(s)‖ − 1 is increasing and concave, so Newton's method from s = 0 converges
/// monotonically (the trust-region secular equation).
fn friction_block(inv_a: [f64; 4], v: [f64; 2], old: [f64; 2], r: f64) -> [f64; 2] {
    if r <= 0.0 {
        return [0.0, 0.0];
    }
    let det_inv = inv_a[0] * inv_a[3] - inv_a[1] * inv_a[2];
    if det_inv <= 0.0 {
        return [0.0, 0.0];
    }
    let a = [
        inv_a[3] / det_inv,
        -inv_a[1] / det_inv,
        -inv_a[2] / det_inv,
        inv_a[0] / det_inv,
    ];
    let w = [
        v[0] - (a[0] * old[0] + a[1] * old[1]),
        v[1] - (a[2] * old[0] + a[3] * old[1]),
    ];
    let stick = [
        -(inv_a[0] * w[0] + inv_a[1] * w[1]),
        -(inv_a[2] * w[0] + inv_a[3] * w[1]),
    ];
    if stick[0] * stick[0] + stick[1] * stick[1] <= r * r {
        return stick;
    }
    // Eigen-decomposition of the symmetric A = [[p, q], [q, t]].
    let (p, q, t) = (a[0], 0.5 * (a[1] + a[2]), a[3]);
    let mean = 0.5 * (p + t);
    let radius = (0.25 * (p - t) * (p - t) + q * q).sqrt();
    let (a1, a2) = (mean + radius, mean - radius);
    let (c, sn) = if q.abs() < 1e-300 && p >= t {
        (1.0, 0.0)
    } else if q.abs() < 1e-300 {
        (0.0, 1.0)
    } else {
        let (x, y) = (q, a1 - p);
        let n = (x * x + y * y).sqrt();
        (x / n, y / n)
    };
    // Coordinates of w in the eigenbasis (q₁ = (c, s), q₂ = (−s, c)).
    let w1 = c * w[0] + sn * w[1];
    let w2 = -sn * w[0] + c * w[1];
    let mut s = 0.0f64;
    for _ in 0..30 {
        let (d1, d2) = (r * a1 + s, r * a2 + s);
        let n2 = w1 * w1 / (d1 * d1) + w2 * w2 / (d2 * d2);
        let n = n2.sqrt();
        let phi = 1.0 / n - 1.0;
        if phi.abs() < 1e-13 {
            break;
        }
        let dn2 = w1 * w1 / (d1 * d1 * d1) + w2 * w2 / (d2 * d2 * d2);
        let dphi = dn2 / (n2 * n);
        s = (s - phi / dphi).max(0.0);
    }
    let (u1, u2) = (w1 / (r * a1 + s), w2 / (r * a2 + s));
    let (ux, uy) = (c * u1 - sn * u2, sn * u1 + c * u2);
    let n = (ux * ux + uy * uy).sqrt();
    if n > 0.0 {
        [-r * ux / n, -r * uy / n]
    } else {
        [0.0, 0.0]
    }
}

/// PGS sweeps on `efc.lambda`/`efc.velocity`; returns the sweeps used. With `recovery`, only
/// the normal and limit rows take part, with the penetration targets already in `target`.
fn pgs(model: &Model, efc: &mut ConstraintRows, recovery: bool) -> usize {
    let nv = efc.nv;
    let settings = &model.opt.solver;
    let max_sweeps = if recovery {
        settings.recovery_iterations
    } else {
        settings.iterations
    };
    let mut used = 0;
    for _ in 0..max_sweeps {
        used += 1;
        let mut max_change: f64 = 0.0;
        for bi in 0..efc.blocks.len() {
            let b = efc.blocks[bi];
            if recovery && !matches!(b.kind, BlockKind::Contact { .. } | BlockKind::Limit { .. }) {
                continue;
            }
            let r0 = b.start;
            let old0 = efc.lambda[r0];
            let v0 = dot(efc.row(r0), &efc.velocity);
            let new0 = match b.kind {
                BlockKind::Contact { .. } | BlockKind::Limit { .. } => {
                    (old0 + (efc.target[r0] - v0) * b.inv_a00).max(0.0)
                }
                BlockKind::FrictionLoss { bound } => (old0 - v0 * b.inv_a00).clamp(-bound, bound),
            };
            let d0 = new0 - old0;
            if d0 != 0.0 {
                efc.lambda[r0] = new0;
                axpy(&mut efc.velocity, d0, &efc.minv_jt[r0 * nv..(r0 + 1) * nv]);
                max_change = max_change.max(d0.abs());
            }
            if recovery {
                continue;
            }
            if let (BlockKind::Contact { friction, .. }, 3) = (b.kind, b.dim) {
                let (r1, r2) = (r0 + 1, r0 + 2);
                let v1 = dot(efc.row(r1), &efc.velocity);
                let v2 = dot(efc.row(r2), &efc.velocity);
                let (o1, o2) = (efc.lambda[r1], efc.lambda[r2]);
                let [n1, n2] =
                    friction_block(b.inv_att, [v1, v2], [o1, o2], friction * efc.lambda[r0]);
                let (d1, d2) = (n1 - o1, n2 - o2);
                efc.lambda[r1] = n1;
                efc.lambda[r2] = n2;
                axpy(&mut efc.velocity, d1, &efc.minv_jt[r1 * nv..(r1 + 1) * nv]);
                axpy(&mut efc.velocity, d2, &efc.minv_jt[r2 * nv..(r2 + 1) * nv]);
                max_change = max_change.max(d1.abs()).max(d2.abs());
            }
        }
        let scale = efc.lambda[..efc.nrows]
            .iter()
            .fold(0.0f64, |m, l| m.max(l.abs()));
        if max_change <= settings.tolerance * scale.max(1e-9) {
            break;
        }
    }
    used
}

/// Position-level recovery of penetrations deeper than `slop` (see the module docs). Reuses
/// the rows, `M̃⁻¹ Jᵀ` and Delassus diagonals of the velocity solve; `velocity` is restored.
fn recover_penetration(model: &Model, efc: &mut ConstraintRows, h: f64) {
    let s = &model.opt.solver;
    let mut any = false;
    for bi in 0..efc.blocks.len() {
        let b = efc.blocks[bi];
        let depth = match b.kind {
            BlockKind::Contact { dist, .. } | BlockKind::Limit { dist } => -dist,
            _ => continue,
        };
        let target = if depth > s.slop {
            (s.baumgarte * (depth - s.slop) / h).min(s.max_correction_speed)
        } else {
            -1e30
        };
        any |= target > -1e30;
        efc.target[b.start] = target;
    }
    if !any {
        return;
    }
    // Solve in the pseudo-velocity from zero; keep q̇⁺ aside in free_velocity.
    std::mem::swap(&mut efc.velocity, &mut efc.free_velocity);
    efc.velocity.fill(0.0);
    for b in &efc.blocks {
        efc.lambda[b.start] = 0.0;
    }
    pgs(model, efc, true);
    std::mem::swap(&mut efc.velocity, &mut efc.pseudo_velocity);
    std::mem::swap(&mut efc.velocity, &mut efc.free_velocity);
    efc.has_pseudo_velocity = true;
}
