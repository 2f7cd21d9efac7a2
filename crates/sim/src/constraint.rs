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
//! exactly on the friction disk ([`friction_block`]); limits and friction loss as scalars.
//! Warm-started from the previous step's impulses of the same constraints (unless that start
//! would raise the energy), until no impulse changes by more than `tolerance` or the sweeps
//! stall (`stall_sweeps`). Between sweeps, a momentum step (nonsmooth nonlinear conjugate
//! gradient, [`accelerate`]; `momentum`) carries the impulses further along the direction of
//! the last sweeps while their changes shrink and the step lowers the solve's objective,
//! which cuts the slow, linear convergence of Gauss–Seidel on coupled contacts (two feet on
//! one chain); the solve ends on a plain sweep. Optionally, sweeps after the first
//! `relaxation_after` are over-relaxed (projected SOR, `relaxation` = ω, 1 by default). A
//! frictional contact is one fused pass: its three row velocities together, the tangent
//! velocities moved by `A_t0` after the normal update, one combined impulse pass.
//!
//! The sweeps never touch `M̃⁻¹` densely. With `M̃ = Lᵀ D L` (tree-sparse, [`crate::crba`])
//! and `Y_r = L⁻ᵀ J_rᵀ`, which is zero outside the dofs that move the row's bodies (a half
//! solve along that chain),
//! ```text
//! q̇⁺ = v* + L⁻¹ w,   w = D⁻¹ Σ_r Y_r λ_r,   J_r q̇⁺ = J_r v* + Y_rᵀ w,   A_rs = Y_rᵀ D⁻¹ Y_s,
//! ```
//! so a row's velocity and the effect of its impulse cost one sparse dot and one sparse axpy
//! over its chain (about 13 of the humanoid's 34 dofs for a foot), and `q̇⁺` is recovered with
//! one `L⁻¹` pass at the end.

use crate::collision::Contact;
use crate::data::Data;
use crate::jacobian::for_each_chain_dof;
use crate::model::{push_runs, JointKind, Model};
use crate::spatial::SpatialVec;
use crate::{crba, vecops};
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
    /// The dofs the rows act on: `ConstraintRows::dofs[dofs.0..dofs.1]`, closed under
    /// ancestors, descending (leaves to root).
    pub dofs: (usize, usize),
    /// The same dofs as maximal runs of consecutive indices, `ConstraintRows::runs[runs.0..runs.1]`
    /// (a foot's chain is two or three runs), for contiguous dense loops.
    pub runs: (usize, usize),
    /// A_00, the Delassus diagonal of the first row, and its inverse (0 if degenerate).
    pub a00: f64,
    pub inv_a00: f64,
    /// The 2×2 tangent block of a frictional contact (regularised), row-major, and its inverse.
    pub att: [f64; 4],
    /// `A_10`, `A_20`: how the normal impulse moves the two tangent velocities.
    pub atn: [f64; 2],
    pub inv_att: [f64; 4],
}

/// The constraint rows of one step and the solver's scratch; sized once from the model.
#[derive(Clone, Debug)]
pub struct ConstraintRows {
    pub nv: usize,
    pub max_rows: usize,
    pub nrows: usize,
    /// Row-major rows (max_rows × nv): `J` while the rows are built, replaced in place by
    /// `Y = L⁻ᵀ Jᵀ` (see the module docs) when the solve starts. Only the entries of the
    /// block's dofs are set and read (`J` and `Y` vanish off them); the others hold stale values.
    pub rows: Vec<f64>,
    /// Per row, its velocity at `v*`: `J_r v*`.
    pub free_row_velocity: Vec<f64>,
    /// Lower bound `b` on the row velocity (unilateral rows) or 0.
    pub target: Vec<f64>,
    pub lambda: Vec<f64>,
    pub blocks: Vec<Block>,
    /// The blocks' dof lists and dof runs `[lo, hi)`, back to back (see [`Block::dofs`]).
    pub dofs: Vec<usize>,
    pub runs: Vec<(usize, usize)>,
    /// `w = D⁻¹ Σ_r Y_r λ_r` (nv), so that `q̇⁺ = v* + L⁻¹ w`.
    pub dual: Vec<f64>,
    /// `D⁻¹` of the factored `M̃` (nv).
    pub inv_diag: Vec<f64>,
    /// Warm-start memory: keys and impulses of the previous step's blocks.
    pub prev_keys: Vec<u64>,
    pub prev_lambda: Vec<[f64; 3]>,
    /// Velocity being solved for (nv): holds `v*` on entry, `q̇⁺` on exit.
    pub velocity: Vec<f64>,
    /// Momentum scratch: impulses and `w` before a sweep, and the search direction in both.
    pub lambda_before: Vec<f64>,
    pub dual_before: Vec<f64>,
    pub lambda_dir: Vec<f64>,
    pub dual_dir: Vec<f64>,
    /// Pseudo-velocity of penetration recovery (nv), valid when `has_pseudo_velocity`.
    pub pseudo_velocity: Vec<f64>,
    pub has_pseudo_velocity: bool,
    /// Sweeps used by the last velocity solve.
    pub iterations_used: usize,
    /// Whether the last velocity solve started from the previous step's impulses (a diagnostic).
    pub warm_started: bool,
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
            rows: vec![0.0; max_rows * nv],
            free_row_velocity: vec![0.0; max_rows],
            target: vec![0.0; max_rows],
            lambda: vec![0.0; max_rows],
            blocks: Vec::with_capacity(max_blocks),
            // A block's dofs are at most nv; two chains are merged in place, so room for 2 nv.
            dofs: Vec::with_capacity(max_blocks * nv + nv),
            runs: Vec::with_capacity(max_blocks * nv),
            dual: vec![0.0; nv],
            inv_diag: vec![0.0; nv],
            prev_keys: Vec::with_capacity(max_blocks),
            prev_lambda: Vec::with_capacity(max_blocks),
            velocity: vec![0.0; nv],
            lambda_before: vec![0.0; max_rows],
            dual_before: vec![0.0; nv],
            lambda_dir: vec![0.0; max_rows],
            dual_dir: vec![0.0; nv],
            pseudo_velocity: vec![0.0; nv],
            has_pseudo_velocity: false,
            iterations_used: 0,
            warm_started: false,
        }
    }

    /// Appends a block of `dim` rows acting on the dofs pushed to `self.dofs` since
    /// `dofs_start` (exactly the chain of dof `chain` when that is given, whose runs the model
    /// holds), zeroed on those dofs when `zeroed` (a caller that assigns every entry passes
    /// false); returns its first row.
    #[allow(clippy::too_many_arguments)]
    fn push_block(
        &mut self,
        model: &Model,
        kind: BlockKind,
        dim: usize,
        key: u64,
        dofs_start: usize,
        chain: Option<usize>,
        zeroed: bool,
    ) -> usize {
        let start = self.nrows;
        let runs_start = self.runs.len();
        match chain {
            Some(d) => self.runs.extend_from_slice(model.chain_runs(d)),
            None => push_runs(&self.dofs[dofs_start..], &mut self.runs),
        }
        self.blocks.push(Block {
            kind,
            start,
            dim,
            key,
            dofs: (dofs_start, self.dofs.len()),
            runs: (runs_start, self.runs.len()),
            a00: 0.0,
            inv_a00: 0.0,
            att: [0.0; 4],
            atn: [0.0; 2],
            inv_att: [0.0; 4],
        });
        self.nrows += dim;
        let nv = self.nv;
        for r in start..start + dim {
            if zeroed {
                let row = &mut self.rows[r * nv..(r + 1) * nv];
                for &(lo, hi) in &self.runs[runs_start..] {
                    row[lo..hi].fill(0.0);
                }
            }
            self.target[r] = 0.0;
        }
        start
    }

    /// Pushes the dofs that move `body` or `other` (descending, without repeats). Returns the
    /// dof whose chain they are when only one of the two moves (a ground contact: the world
    /// and static bodies have no dofs).
    fn push_chains(&mut self, model: &Model, body: usize, other: usize) -> Option<usize> {
        let own = model.bodies[body].motion_dof;
        let other_dof = model.bodies[other].motion_dof.filter(|_| other != body);
        let (Some(da), Some(db)) = (own, other_dof) else {
            let single = own.or(other_dof);
            if let Some(d) = single {
                self.push_dof_chain(model, d);
            }
            return single;
        };
        // Both chains are descending: merge them.
        let (mut a, mut b) = (model.chain(da).peekable(), model.chain(db).peekable());
        loop {
            let next = match (a.peek().copied(), b.peek().copied()) {
                (Some(x), Some(y)) if x == y => {
                    b.next();
                    a.next()
                }
                (Some(x), Some(y)) if x > y => a.next(),
                (Some(_), Some(_)) | (None, Some(_)) => b.next(),
                (Some(_), None) => a.next(),
                (None, None) => break,
            };
            self.dofs.extend(next);
        }
        None
    }

    /// Pushes dof `d` and its ancestors (descending).
    fn push_dof_chain(&mut self, model: &Model, d: usize) {
        self.dofs.push(d);
        self.dofs.extend_from_slice(model.ancestors(d));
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
/// `M̃` must be factored in `data.qld`/`data.qld_diag`, and `data.cvel_next` must hold the
/// link velocities at `v*` ([`crate::collision::detect_contacts`] leaves them there; the
/// contact rows take their velocities at `v*` from them).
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
    for k in 0..nv {
        efc.inv_diag[k] = 1.0 / data.qld_diag[k];
    }
    // J → Y = L⁻ᵀ Jᵀ along each block's chain (the row velocities at v* are in place).
    for b in &efc.blocks {
        let dofs = &efc.dofs[b.dofs.0..b.dofs.1];
        let rows = &mut efc.rows[b.start * nv..(b.start + b.dim) * nv];
        crba::solve_lt_on_chain_rows(model, &data.qld, rows, dofs);
    }
    prepare_blocks(efc);
    warm_start(efc, &data.qld_diag);
    efc.iterations_used = pgs(model, efc, &data.qld_diag, false);
    // q̇⁺ = v* + L⁻¹ w (pseudo_velocity as scratch; recovery overwrites it).
    efc.pseudo_velocity.copy_from_slice(&efc.dual);
    crba::solve_l_in_place(model, &data.qld, &mut efc.pseudo_velocity);
    for (v, dv) in efc.velocity.iter_mut().zip(&efc.pseudo_velocity) {
        *v += dv;
    }
    efc.prev_keys.clear();
    efc.prev_lambda.clear();
    for b in &efc.blocks {
        let mut l = [0.0; 3];
        l[..b.dim].copy_from_slice(&efc.lambda[b.start..b.start + b.dim]);
        efc.prev_keys.push(b.key);
        efc.prev_lambda.push(l);
    }
    recover_penetration(model, efc, &data.qld, &data.qld_diag, h);
}

fn build_rows(model: &Model, data: &mut Data, h: f64, contacts_and_limits: bool) {
    let nv = model.nv;
    let efc = &mut data.efc;
    efc.nrows = 0;
    efc.blocks.clear();
    efc.dofs.clear();
    efc.runs.clear();
    if contacts_and_limits {
        for c in &data.contacts {
            let frictional = c.condim > 1 && c.friction > 0.0;
            let dim = if frictional { 3 } else { 1 };
            if efc.nrows + dim > efc.max_rows {
                break;
            }
            let friction = if frictional { c.friction } else { 0.0 };
            let dofs_start = efc.dofs.len();
            let b1 = model.geoms[c.geom1].body;
            let b2 = model.geoms[c.geom2].body;
            let chain = efc.push_chains(model, b2, b1);
            let start = efc.push_block(
                model,
                BlockKind::Contact {
                    friction,
                    dist: c.dist,
                },
                dim,
                c.key(),
                dofs_start,
                chain,
                // Two moving bodies accumulate into their merged chains; one assigns its own.
                chain.is_none(),
            );
            let (t1, t2) = tangent_frame(c.normal);
            let dirs = [c.normal, t1, t2];
            // J_r v* = dir_r · (v₂(p) − v₁(p)), the bodies' point velocities at v*, which
            // collision detection left in `cvel_next`.
            let point_velocity = |body: usize| {
                model.bodies[body]
                    .motion_dof
                    .map_or(DVec3::ZERO, |d| data.cvel_next[d].velocity_at(c.pos))
            };
            let relative = point_velocity(b2) - point_velocity(b1);
            for (k, dir) in dirs[..dim].iter().enumerate() {
                efc.free_row_velocity[start + k] = dir.dot(relative);
            }
            contact_rows(
                model,
                &data.cdof,
                c,
                &dirs[..dim],
                &mut efc.rows[start * nv..(start + dim) * nv],
            );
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
                        let dofs_start = efc.dofs.len();
                        efc.push_dof_chain(model, joint.dof_adr);
                        let r = efc.push_block(
                            model,
                            BlockKind::Limit { dist },
                            1,
                            key,
                            dofs_start,
                            Some(joint.dof_adr),
                            true,
                        );
                        efc.rows[r * nv + joint.dof_adr] = sign;
                        efc.free_row_velocity[r] = sign * efc.velocity[joint.dof_adr];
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
                    let dofs_start = efc.dofs.len();
                    efc.push_dof_chain(model, joint.dof_adr + k);
                    let r = efc.push_block(
                        model,
                        BlockKind::FrictionLoss {
                            bound: joint.frictionloss * h,
                        },
                        1,
                        key,
                        dofs_start,
                        Some(joint.dof_adr + k),
                        true,
                    );
                    efc.rows[r * nv + joint.dof_adr + k] = 1.0;
                    efc.free_row_velocity[r] = efc.velocity[joint.dof_adr + k];
                }
            }
        }
    }
}

/// `row_k = dir_kᵀ (J_p,2(p) − J_p,1(p))` for each direction, rows back to back in `rows`:
/// the relative velocity of geom2's body over geom1's at the contact point along `dir_k`
/// (each dof's point velocity computed once for all directions). The rows must be zero on
/// the block's dofs when both bodies move; with one moving body (a ground contact) every
/// entry of its chain is assigned.
fn contact_rows(model: &Model, cdof: &[SpatialVec], c: &Contact, dirs: &[DVec3], rows: &mut [f64]) {
    let nv = model.nv;
    let b1 = model.geoms[c.geom1].body;
    let b2 = model.geoms[c.geom2].body;
    let (d1, d2) = (model.bodies[b1].motion_dof, model.bodies[b2].motion_dof);
    if let (Some(_), Some(_)) = (d1, d2) {
        for (body, sign) in [(b2, 1.0), (b1, -1.0)] {
            for_each_chain_dof(model, body, |i| {
                let vp = cdof[i].velocity_at(c.pos) * sign;
                for (k, dir) in dirs.iter().enumerate() {
                    rows[k * nv + i] += dir.dot(vp);
                }
            });
        }
        return;
    }
    // One moving body: assign its chain, the dof and its ancestors.
    let (d, sign) = match (d2, d1) {
        (Some(d), _) => (d, 1.0),
        (None, Some(d)) => (d, -1.0),
        (None, None) => return,
    };
    let chain = model.chain(d);
    if let [n, t1, t2] = *dirs {
        let (r0, rest) = rows.split_at_mut(nv);
        let (r1, r2) = rest.split_at_mut(nv);
        if n == DVec3::Z && t1 == DVec3::Y && t2 == DVec3::NEG_X {
            // A level floor's frame: the three products are components of the point velocity.
            for i in chain {
                let vp = cdof[i].velocity_at(c.pos) * sign;
                r0[i] = vp.z;
                r1[i] = vp.y;
                r2[i] = -vp.x;
            }
            return;
        }
        for i in chain {
            let vp = cdof[i].velocity_at(c.pos) * sign;
            r0[i] = n.dot(vp);
            r1[i] = t1.dot(vp);
            r2[i] = t2.dot(vp);
        }
    } else {
        for i in chain {
            let vp = cdof[i].velocity_at(c.pos) * sign;
            for (k, dir) in dirs.iter().enumerate() {
                rows[k * nv + i] = dir.dot(vp);
            }
        }
    }
}

/// `Y_rᵀ D⁻¹ Y_s` over the block's dof runs: an entry of the Delassus matrix `A = J M̃⁻¹ Jᵀ`.
fn delassus(efc: &ConstraintRows, runs: (usize, usize), r: usize, s: usize) -> f64 {
    let nv = efc.nv;
    let (yr, ys) = (
        &efc.rows[r * nv..(r + 1) * nv],
        &efc.rows[s * nv..(s + 1) * nv],
    );
    efc.runs[runs.0..runs.1]
        .iter()
        .map(|&(lo, hi)| {
            yr[lo..hi]
                .iter()
                .zip(&ys[lo..hi])
                .zip(&efc.inv_diag[lo..hi])
                .map(|((a, b), d)| a * b * d)
                .sum::<f64>()
        })
        .sum()
}

/// The rows `Y_0, Y_1, Y_2` of the frictional contact block starting at row `r0`.
#[inline]
fn contact_block_rows(rows: &[f64], nv: usize, r0: usize) -> [&[f64]; 3] {
    [0, 1, 2].map(|k| &rows[(r0 + k) * nv..(r0 + k + 1) * nv])
}

/// The Delassus entries of a frictional contact block starting at row `r0`, in one pass:
/// `[A_00, A_11, A_12, A_22, A_10, A_20]` (each summed as in [`delassus`]).
fn contact_delassus(efc: &ConstraintRows, runs: (usize, usize), r0: usize) -> [f64; 6] {
    let [y0, y1, y2] = contact_block_rows(&efc.rows, efc.nv, r0);
    let mut total = [0.0f64; 6];
    for &(lo, hi) in &efc.runs[runs.0..runs.1] {
        let mut run = [0.0f64; 6];
        let rows = y0[lo..hi].iter().zip(&y1[lo..hi]).zip(&y2[lo..hi]);
        for (((a, b), c), d) in rows.zip(&efc.inv_diag[lo..hi]) {
            run[0] += a * a * d;
            run[1] += b * b * d;
            run[2] += b * c * d;
            run[3] += c * c * d;
            run[4] += b * a * d;
            run[5] += c * a * d;
        }
        for (t, r) in total.iter_mut().zip(run) {
            *t += r;
        }
    }
    total
}

/// Diagonal blocks of the Delassus matrix, and their inverses.
fn prepare_blocks(efc: &mut ConstraintRows) {
    for bi in 0..efc.blocks.len() {
        let mut b = efc.blocks[bi];
        if b.dim == 3 {
            let [a00, a11, a12, a22, a10, a20] = contact_delassus(efc, b.runs, b.start);
            b.a00 = a00;
            b.atn = [a10, a20];
            let eps = 1e-12 * (a11 + a22).max(1e-12);
            let (a11, a22) = (a11 + eps, a22 + eps);
            let det = a11 * a22 - a12 * a12;
            b.att = [a11, a12, a12, a22];
            b.inv_att = if det > 0.0 {
                [a22 / det, -a12 / det, -a12 / det, a11 / det]
            } else {
                [0.0; 4]
            };
        } else {
            b.a00 = delassus(efc, b.runs, b.start, b.start);
        }
        b.inv_a00 = if b.a00 > 1e-14 { 1.0 / b.a00 } else { 0.0 };
        efc.blocks[bi] = b;
    }
}

/// `J_r q̇ = J_r v* + Y_rᵀ w` of row `r` (without the `J_r v*` term in recovery, which starts
/// from rest).
#[inline]
fn row_velocity(efc: &ConstraintRows, runs: (usize, usize), r: usize, recovery: bool) -> f64 {
    let nv = efc.nv;
    let y = &efc.rows[r * nv..(r + 1) * nv];
    let base = if recovery {
        0.0
    } else {
        efc.free_row_velocity[r]
    };
    base + efc.runs[runs.0..runs.1]
        .iter()
        .map(|&(lo, hi)| vecops::dot(&y[lo..hi], &efc.dual[lo..hi]))
        .sum::<f64>()
}

/// `w += D⁻¹ Y_r δ`: the effect of an impulse change `δ` on row `r`.
#[inline]
fn apply_impulse(efc: &mut ConstraintRows, runs: (usize, usize), r: usize, delta: f64) {
    let nv = efc.nv;
    let y = &efc.rows[r * nv..(r + 1) * nv];
    for &(lo, hi) in &efc.runs[runs.0..runs.1] {
        for ((w, yk), dk) in efc.dual[lo..hi]
            .iter_mut()
            .zip(&y[lo..hi])
            .zip(&efc.inv_diag[lo..hi])
        {
            *w += delta * yk * dk;
        }
    }
}

/// The three row velocities of a frictional contact block starting at row `r0`, in one pass.
/// Each row's dot alternates between two partial sums (even and odd entries of each run), which
/// halves the chain of dependent additions; the order is fixed, so the result is deterministic.
#[inline]
fn contact_velocities(efc: &ConstraintRows, runs: (usize, usize), r0: usize) -> [f64; 3] {
    let [y0, y1, y2] = contact_block_rows(&efc.rows, efc.nv, r0);
    let mut even = [0.0f64; 3];
    let mut odd = [0.0f64; 3];
    for &(lo, hi) in &efc.runs[runs.0..runs.1] {
        let (a, b, c, w) = (&y0[lo..hi], &y1[lo..hi], &y2[lo..hi], &efc.dual[lo..hi]);
        let pairs = a
            .chunks_exact(2)
            .zip(b.chunks_exact(2))
            .zip(c.chunks_exact(2))
            .zip(w.chunks_exact(2));
        for (((a, b), c), w) in pairs {
            even[0] += a[0] * w[0];
            even[1] += b[0] * w[0];
            even[2] += c[0] * w[0];
            odd[0] += a[1] * w[1];
            odd[1] += b[1] * w[1];
            odd[2] += c[1] * w[1];
        }
        if (hi - lo) % 2 == 1 {
            let k = hi - lo - 1;
            even[0] += a[k] * w[k];
            even[1] += b[k] * w[k];
            even[2] += c[k] * w[k];
        }
    }
    let f = &efc.free_row_velocity;
    [
        f[r0] + (even[0] + odd[0]),
        f[r0 + 1] + (even[1] + odd[1]),
        f[r0 + 2] + (even[2] + odd[2]),
    ]
}

/// The first of [`contact_velocities`] alone (summed in the same order, so the same value).
#[inline]
fn contact_normal_velocity(efc: &ConstraintRows, runs: (usize, usize), r0: usize) -> f64 {
    let nv = efc.nv;
    let y0 = &efc.rows[r0 * nv..(r0 + 1) * nv];
    let (mut even, mut odd) = (0.0f64, 0.0f64);
    for &(lo, hi) in &efc.runs[runs.0..runs.1] {
        let (a, w) = (&y0[lo..hi], &efc.dual[lo..hi]);
        for (a, w) in a.chunks_exact(2).zip(w.chunks_exact(2)) {
            even += a[0] * w[0];
            odd += a[1] * w[1];
        }
        if (hi - lo) % 2 == 1 {
            let k = hi - lo - 1;
            even += a[k] * w[k];
        }
    }
    efc.free_row_velocity[r0] + (even + odd)
}

/// `w += D⁻¹ (Y_0 δ_0 + Y_1 δ_1 + Y_2 δ_2)` for the contact block starting at row `r0`.
#[inline]
fn apply_contact_impulse(efc: &mut ConstraintRows, runs: (usize, usize), r0: usize, d: [f64; 3]) {
    let [y0, y1, y2] = contact_block_rows(&efc.rows, efc.nv, r0);
    for &(lo, hi) in &efc.runs[runs.0..runs.1] {
        let rows = y0[lo..hi].iter().zip(&y1[lo..hi]).zip(&y2[lo..hi]);
        for ((w, dk), ((a, b), c)) in efc.dual[lo..hi]
            .iter_mut()
            .zip(&efc.inv_diag[lo..hi])
            .zip(rows)
        {
            *w += dk * (a * d[0] + b * d[1] + c * d[2]);
        }
    }
}

/// Starts from the previous step's impulses of the same constraints, unless that start is worse
/// than zero impulses for the solve's objective
/// `f(λ) = E(q̇) − E(v*) − λᵀb = λᵀ(J v* − b) + ½ λᵀAλ` (E: kinetic energy in M̃;
/// `λᵀAλ = wᵀ D w`), in which case it starts from zero; so warm starts never add energy.
fn warm_start(efc: &mut ConstraintRows, d: &[f64]) {
    efc.lambda[..efc.nrows].fill(0.0);
    efc.dual.fill(0.0);
    let mut any = false;
    let mut linear = 0.0;
    for bi in 0..efc.blocks.len() {
        let b = efc.blocks[bi];
        if let Some(p) = efc.prev_keys.iter().position(|k| *k == b.key) {
            let prev = efc.prev_lambda[p];
            for (k, &value) in prev.iter().enumerate().take(b.dim) {
                let r = b.start + k;
                efc.lambda[r] = value;
                linear += value * (efc.free_row_velocity[r] - efc.target[r]);
            }
            if b.dim == 3 {
                apply_contact_impulse(efc, b.runs, b.start, prev);
            } else {
                apply_impulse(efc, b.runs, b.start, prev[0]);
            }
            any = true;
        }
    }
    efc.warm_started = any;
    if any {
        let quadratic: f64 = efc.dual.iter().zip(d).map(|(w, dk)| 0.5 * w * w * dk).sum();
        if linear + quadratic > 0.0 {
            efc.lambda[..efc.nrows].fill(0.0);
            efc.dual.fill(0.0);
            efc.warm_started = false;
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
fn friction_block(a: [f64; 4], inv_a: [f64; 4], v: [f64; 2], old: [f64; 2], r: f64) -> [f64; 2] {
    if r <= 0.0 || inv_a == [0.0; 4] {
        return [0.0, 0.0];
    }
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

/// PGS sweeps on `efc.lambda`/`efc.dual`, with a momentum step between them when
/// `SolverSettings::momentum` is on ([`accelerate`]); returns the sweeps used. With
/// `recovery`, only the normal and limit rows take part, from rest, with the penetration
/// targets in `target`, and without momentum. `d`: `D` of the factored `M̃`.
fn pgs(model: &Model, efc: &mut ConstraintRows, d: &[f64], recovery: bool) -> usize {
    let settings = &model.opt.solver;
    let max_sweeps = if recovery {
        settings.recovery_iterations
    } else {
        settings.iterations
    };
    let mut used = 0;
    // Stall detection (see `SolverSettings::stall_sweeps`).
    let mut best_relative = f64::INFINITY;
    let mut stalled = 0usize;
    // The blocks are read, never changed, by the sweeps: borrowed out so that no block is
    // copied per visit (put back below).
    let blocks = std::mem::take(&mut efc.blocks);
    let momentum = settings.momentum && !recovery;
    let mut direction = SearchDirection::default();
    for sweep in 0..max_sweeps {
        used += 1;
        // A momentum step follows every sweep but the last.
        let accelerating = momentum && sweep + 1 < max_sweeps;
        if accelerating {
            let m = efc.nrows;
            efc.lambda_before[..m].copy_from_slice(&efc.lambda[..m]);
            efc.dual_before.copy_from_slice(&efc.dual);
        }
        let mut max_change: f64 = 0.0;
        // Over-relaxation once the sweeps are slow (see `SolverSettings::relaxation`).
        let omega = if !recovery && sweep >= settings.relaxation_after {
            settings.relaxation
        } else {
            1.0
        };
        for b in &blocks {
            if recovery && !matches!(b.kind, BlockKind::Contact { .. } | BlockKind::Limit { .. }) {
                continue;
            }
            let r0 = b.start;
            if let (false, BlockKind::Contact { friction, .. }, 3) = (recovery, b.kind, b.dim) {
                // Normal, then the friction disk, with the tangent velocities updated through
                // A_t0 instead of a second pass; one fused pass to apply all three.
                let old = [efc.lambda[r0], efc.lambda[r0 + 1], efc.lambda[r0 + 2]];
                if old == [0.0; 3] {
                    // An open contact stays open unless its normal row asks for an impulse:
                    // check that row alone (about half the contacts of a lying humanoid).
                    let v0 = contact_normal_velocity(efc, b.runs, r0);
                    if (efc.target[r0] - v0) * b.inv_a00 <= 0.0 {
                        continue;
                    }
                }
                let [v0, v1, v2] = contact_velocities(efc, b.runs, r0);
                let n0 = (old[0] + omega * (efc.target[r0] - v0) * b.inv_a00).max(0.0);
                let d0 = n0 - old[0];
                let (v1, v2) = (v1 + b.atn[0] * d0, v2 + b.atn[1] * d0);
                let rim = friction * n0;
                let [mut n1, mut n2] =
                    friction_block(b.att, b.inv_att, [v1, v2], [old[1], old[2]], rim);
                if omega != 1.0 {
                    // λ_t ← λ_t + ω (λ_t,GS − λ_t), projected back onto the disk.
                    n1 = old[1] + omega * (n1 - old[1]);
                    n2 = old[2] + omega * (n2 - old[2]);
                    let norm = (n1 * n1 + n2 * n2).sqrt();
                    if norm > rim {
                        let s = if norm > 0.0 { rim / norm } else { 0.0 };
                        n1 *= s;
                        n2 *= s;
                    }
                }
                let d = [d0, n1 - old[1], n2 - old[2]];
                if d != [0.0; 3] {
                    efc.lambda[r0] = n0;
                    efc.lambda[r0 + 1] = n1;
                    efc.lambda[r0 + 2] = n2;
                    apply_contact_impulse(efc, b.runs, r0, d);
                    max_change = max_change.max(d[0].abs()).max(d[1].abs()).max(d[2].abs());
                }
                continue;
            }
            let old0 = efc.lambda[r0];
            let v0 = row_velocity(efc, b.runs, r0, recovery);
            let new0 = match b.kind {
                BlockKind::Contact { .. } | BlockKind::Limit { .. } => {
                    (old0 + omega * (efc.target[r0] - v0) * b.inv_a00).max(0.0)
                }
                BlockKind::FrictionLoss { bound } => {
                    (old0 - omega * v0 * b.inv_a00).clamp(-bound, bound)
                }
            };
            let d0 = new0 - old0;
            if d0 != 0.0 {
                efc.lambda[r0] = new0;
                apply_impulse(efc, b.runs, r0, d0);
                max_change = max_change.max(d0.abs());
            }
        }
        let scale = efc.lambda[..efc.nrows]
            .iter()
            .fold(0.0f64, |m, l| m.max(l.abs()));
        let relative = max_change / scale.max(1e-9);
        if relative <= settings.tolerance {
            break;
        }
        if relative < 0.9 * best_relative {
            best_relative = relative;
            stalled = 0;
        } else {
            stalled += 1;
            if settings.stall_sweeps > 0 && stalled >= settings.stall_sweeps {
                break;
            }
        }
        if accelerating {
            accelerate(efc, d, &mut direction);
        }
    }
    efc.blocks = blocks;
    used
}

/// The state of the momentum between sweeps (see [`accelerate`]).
#[derive(Default)]
struct SearchDirection {
    /// `‖g‖²` of the previous sweep's change `g` (0: no direction yet).
    previous_change2: f64,
}

/// Nonsmooth nonlinear conjugate gradient (Silcowitz, Niebe and Erleben, 2010) on top of a
/// sweep that went from `λ_before` to `λ`: with the sweep's change `g = λ − λ_before` and the
/// previous direction `p`, `β = ‖g‖² / ‖g_prev‖²`, and if `β ≤ 1` the impulses move on by
/// `β p` (`w` by `β D⁻¹ Y p`, tracked in `dual_dir`, since `w` is linear in `λ`); the new
/// direction is the total move since `λ_before`. The step is taken only if it lowers the
/// solve's objective `f(λ) = λᵀ(J v* − b) + ½ wᵀ D w` (see [`warm_start`]); otherwise, and
/// when `β > 1`, the direction restarts from `g`. The move may leave the admissible set; the
/// next sweep projects back, and a solve always ends on a sweep.
fn accelerate(efc: &mut ConstraintRows, d: &[f64], state: &mut SearchDirection) {
    let m = efc.nrows;
    let change2: f64 = efc.lambda[..m]
        .iter()
        .zip(&efc.lambda_before[..m])
        .map(|(a, b)| (a - b) * (a - b))
        .sum();
    let beta = if state.previous_change2 > 0.0 {
        change2 / state.previous_change2
    } else {
        f64::INFINITY
    };
    state.previous_change2 = change2;
    let mut step = false;
    if beta <= 1.0 {
        // f(λ + βp) − f(λ) = β pᵀ(J v* − b) + β wᵀ D w_p + ½ β² w_pᵀ D w_p.
        let linear: f64 = (0..m)
            .map(|r| efc.lambda_dir[r] * (efc.free_row_velocity[r] - efc.target[r]))
            .sum();
        let (mut cross, mut square) = (0.0, 0.0);
        for ((w, wp), dk) in efc.dual.iter().zip(&efc.dual_dir).zip(d) {
            cross += w * wp * dk;
            square += wp * wp * dk;
        }
        step = beta * (linear + cross) + 0.5 * beta * beta * square < 0.0;
    }
    if step {
        for k in 0..m {
            efc.lambda[k] += beta * efc.lambda_dir[k];
        }
        for k in 0..efc.nv {
            efc.dual[k] += beta * efc.dual_dir[k];
        }
    }
    // The next direction: the whole move since the sweep began.
    for k in 0..m {
        efc.lambda_dir[k] = efc.lambda[k] - efc.lambda_before[k];
    }
    for k in 0..efc.nv {
        efc.dual_dir[k] = efc.dual[k] - efc.dual_before[k];
    }
}

/// Position-level recovery of penetrations deeper than `slop` (see the module docs). Reuses
/// the rows `Y` and Delassus diagonals of the velocity solve; `w = M̃⁻¹ Jᵀ μ` goes to
/// `pseudo_velocity` (`l`: the factor L of M̃).
fn recover_penetration(model: &Model, efc: &mut ConstraintRows, l: &[f64], d: &[f64], h: f64) {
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
    efc.dual.fill(0.0);
    for b in &efc.blocks {
        efc.lambda[b.start] = 0.0;
    }
    pgs(model, efc, d, true);
    efc.pseudo_velocity.copy_from_slice(&efc.dual);
    crba::solve_l_in_place(model, l, &mut efc.pseudo_velocity);
    efc.has_pseudo_velocity = true;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::actuation::ControlMode;
    use crate::collision;

    /// The default humanoid lowered into the floor with random velocities, up to `v*` and the
    /// factored `M̃` (what [`solve_constraints`] expects).
    fn humanoid_in_contact(seed: u64) -> (Model, Data) {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../models/amp_humanoid.xml");
        let model = crate::mjcf::load_file(path).expect("default humanoid");
        let mut data = Data::new(&model);
        data.q.copy_from_slice(&model.qpos0);
        data.q[2] -= 0.02;
        let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
        for v in data.qd.iter_mut() {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            *v = (s % 1000) as f64 / 1000.0 - 0.5;
        }
        let h = model.opt.timestep;
        crate::step::dynamics_and_actuation(&model, &mut data, ControlMode::Torque, h);
        assert!(crate::step::unconstrained_velocity(&model, &mut data, h));
        collision::detect_contacts(&model, &mut data);
        (model, data)
    }

    /// The chain-sparse solve agrees with the dense formulas: every row is zero outside its
    /// block's dofs, the Delassus diagonals are `J_r M̃⁻¹ J_rᵀ`, and the result is
    /// `q̇⁺ = v* + M̃⁻¹ Jᵀ λ`.
    #[test]
    fn sparse_rows_match_dense_delassus_and_velocity() {
        for seed in 1..4 {
            let (model, mut data) = humanoid_in_contact(seed);
            let (nv, h) = (model.nv, model.opt.timestep);
            let v_star = data.efc.velocity.clone();
            build_rows(&model, &mut data, h, true);
            let efc = &data.efc;
            assert!(efc.nrows >= 6, "seed {seed}: only {} rows", efc.nrows);
            // Dense J: each row's entries on its block's dofs (the rest is never read), checked
            // against the point Jacobians of both bodies, which are zero off those dofs.
            let mut j = vec![0.0; efc.nrows * nv];
            for b in &efc.blocks {
                let dofs = &efc.dofs[b.dofs.0..b.dofs.1];
                let covered: usize = efc.runs[b.runs.0..b.runs.1]
                    .iter()
                    .map(|(lo, hi)| hi - lo)
                    .sum();
                assert_eq!(covered, dofs.len());
                for r in b.start..b.start + b.dim {
                    for &k in dofs {
                        j[r * nv + k] = efc.rows[r * nv + k];
                    }
                }
            }
            for (ci, c) in data.contacts.iter().enumerate() {
                let b = efc.blocks[ci];
                let (t1, t2) = tangent_frame(c.normal);
                let dirs = [c.normal, t1, t2];
                let mut lin = [vec![DVec3::ZERO; nv], vec![DVec3::ZERO; nv]];
                let mut ang = vec![DVec3::ZERO; nv];
                for (side, g) in [(0, c.geom2), (1, c.geom1)] {
                    let body = model.geoms[g].body;
                    crate::jacobian::point_jacobian(
                        &model,
                        &data,
                        body,
                        c.pos,
                        &mut lin[side],
                        &mut ang,
                    );
                }
                for k in 0..b.dim {
                    for i in 0..nv {
                        let expected = dirs[k].dot(lin[0][i] - lin[1][i]);
                        let got = j[(b.start + k) * nv + i];
                        assert!(
                            (got - expected).abs() <= 1e-12 * (1.0 + expected.abs()),
                            "seed {seed}: contact {ci} row {k} dof {i}: {got} vs {expected}"
                        );
                    }
                }
            }
            solve_constraints(&model, &mut data, h, true);
            let efc = &data.efc;
            // The velocity solve's impulses (penetration recovery reuses `lambda` afterwards).
            let mut lambda = vec![0.0; efc.nrows];
            for (b, l) in efc.blocks.iter().zip(&efc.prev_lambda) {
                lambda[b.start..b.start + b.dim].copy_from_slice(&l[..b.dim]);
            }
            let mut expected = v_star.clone();
            for r in 0..efc.nrows {
                let mut col = j[r * nv..(r + 1) * nv].to_vec();
                crba::solve_with_factor(&model, &data.qld, &data.qld_diag, &mut col);
                let a_rr: f64 = j[r * nv..(r + 1) * nv]
                    .iter()
                    .zip(&col)
                    .map(|(a, b)| a * b)
                    .sum();
                if let Some(b) = efc.blocks.iter().find(|b| b.start == r) {
                    assert!(
                        (b.a00 - a_rr).abs() <= 1e-10 * a_rr.max(1e-12),
                        "A_rr of row {r}"
                    );
                }
                for k in 0..nv {
                    expected[k] += col[k] * lambda[r];
                }
            }
            let scale = expected.iter().fold(1.0f64, |m, v| m.max(v.abs()));
            for k in 0..nv {
                assert!(
                    (efc.velocity[k] - expected[k]).abs() <= 1e-10 * scale,
                    "seed {seed}: q̇⁺[{k}] = {} but v* + M̃⁻¹Jᵀλ = {}",
                    efc.velocity[k],
                    expected[k]
                );
            }
            assert!(lambda.iter().any(|l| *l > 0.0));
        }
    }

    /// `q̇⁺`, the sweeps used, and each block's kind with its impulses.
    type Solved = (Vec<f64>, usize, Vec<(BlockKind, [f64; 3])>);

    /// Solves the humanoid-in-contact problem of `seed` with the given settings; returns
    /// `q̇⁺`, the sweeps used and the velocity solve's impulses per block, with the block's kind.
    fn solve_with(seed: u64, momentum: bool, tolerance: f64) -> Solved {
        let (mut model, mut data) = humanoid_in_contact(seed);
        let s = &mut model.opt.solver;
        s.momentum = momentum;
        s.tolerance = tolerance;
        s.iterations = 2000;
        s.stall_sweeps = 0;
        let h = model.opt.timestep;
        solve_constraints(&model, &mut data, h, true);
        let efc = &data.efc;
        let impulses = efc
            .blocks
            .iter()
            .map(|b| b.kind)
            .zip(efc.prev_lambda.clone());
        (
            efc.velocity.clone(),
            efc.iterations_used,
            impulses.collect(),
        )
    }

    /// Momentum changes the path, not the answer: run to a tight tolerance, `q̇⁺` with and
    /// without it agree, its impulses are admissible (λ_n ≥ 0, ‖λ_t‖ ≤ μ λ_n), and it gets
    /// there in fewer sweeps on these coupled contacts.
    #[test]
    fn momentum_reaches_the_same_velocity_in_fewer_sweeps() {
        let (mut with_total, mut without_total) = (0, 0);
        for seed in 1..6 {
            let (v_plain, sweeps_plain, _) = solve_with(seed, false, 1e-10);
            let (v_mom, sweeps_mom, lambda) = solve_with(seed, true, 1e-10);
            let scale = v_plain.iter().fold(1.0f64, |m, v| m.max(v.abs()));
            for (k, (a, b)) in v_plain.iter().zip(&v_mom).enumerate() {
                assert!(
                    (a - b).abs() <= 1e-6 * scale,
                    "seed {seed}: q̇⁺[{k}] {a} without momentum, {b} with"
                );
            }
            assert!(lambda.iter().any(|(_, l)| l[0] > 0.0));
            for (kind, l) in &lambda {
                if let BlockKind::Contact { friction, .. } = kind {
                    let tangent = (l[1] * l[1] + l[2] * l[2]).sqrt();
                    assert!(l[0] >= 0.0, "seed {seed}: normal impulse {}", l[0]);
                    assert!(
                        tangent <= friction * l[0] * (1.0 + 1e-12) + 1e-15,
                        "seed {seed}: friction {tangent} outside μ λ_n = {}",
                        friction * l[0]
                    );
                }
            }
            println!("seed {seed}: {sweeps_plain} sweeps without momentum, {sweeps_mom} with");
            with_total += sweeps_mom;
            without_total += sweeps_plain;
        }
        assert!(
            with_total * 3 < without_total * 2,
            "sweeps to 1e-10: {with_total} with momentum, {without_total} without"
        );
    }
}
