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
//! exactly on the friction disk (`friction_block`); limits and friction loss as scalars.
//! Warm-started from the previous step's impulses of the same constraints (unless that start
//! would raise the energy), until no impulse changes by more than `tolerance` or the sweeps
//! stall (`stall_sweeps`). Between sweeps, a momentum step (nonsmooth nonlinear conjugate
//! gradient, `accelerate`; `momentum`) carries the impulses further along the direction of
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
//! one `L⁻¹` pass at the end. A block's rows are stored side by side, one four-lane vector
//! per dof ([`ConstraintRows::rows`]), so that building `J`, the `L⁻ᵀ` solve, the Delassus
//! entries, the row velocities and the impulse updates each take one vector operation per dof
//! for all three rows of a contact.

use crate::collision::Contact;
use crate::crba;
use crate::data::Data;
use crate::jacobian::for_each_chain_dof;
use crate::model::{push_runs, JointKind, Model};
use crate::spatial::SpatialVec;
use glam::DVec3;
use wide::f64x4;

/// Whether a step detects and solves constraints (contacts, joint limits and friction loss).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Constraints {
    /// Contacts are detected, and contacts, joint limits and friction loss are solved.
    Solved,
    /// No constraint rows at all: the step is the unconstrained dynamics (`q̇⁺ = v*`).
    Ignored,
}

/// Which of the two projected Gauss–Seidel solves a run of [`pgs`] is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Pass {
    /// The velocity solve: every row, from the warm start, with momentum and over-relaxation as
    /// the solver settings say.
    Velocity,
    /// Penetration recovery: only the normal and limit rows, from rest, with the penetration
    /// targets, plain sweeps.
    Recovery,
}

/// What a block of rows constrains.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BlockKind {
    /// A contact: one normal row, then two tangent rows if it has friction.
    Contact {
        /// Sliding friction coefficient μ (0: frictionless, normal row only).
        friction: f64,
        /// Signed gap between the surfaces (m; negative = penetration).
        dist: f64,
    },
    /// A joint limit (unilateral, one row) at distance `dist` from the limit.
    Limit {
        /// Distance of the coordinate from the limit (rad or m; negative = beyond it).
        dist: f64,
    },
    /// Joint friction loss: |λ| ≤ bound (one row).
    FrictionLoss {
        /// The largest impulse, `frictionloss · h` (N·m·s or N·s).
        bound: f64,
    },
}

/// A group of consecutive rows solved together.
#[derive(Clone, Copy, Debug)]
pub struct Block {
    /// What the rows constrain.
    pub kind: BlockKind,
    /// Index of the block's first row.
    pub start: usize,
    /// Number of rows: 3 for a frictional contact, else 1.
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
    /// `1 / A_00` (0 if degenerate).
    pub inv_a00: f64,
    /// The 2×2 tangent block of a frictional contact (regularised), row-major, and its inverse.
    pub att: [f64; 4],
    /// `A_10`, `A_20`: how the normal impulse moves the two tangent velocities.
    pub atn: [f64; 2],
    /// The inverse of `att`, row-major (zeros if singular).
    pub inv_att: [f64; 4],
}

/// The constraint rows of one step and the solver's scratch; sized once from the model.
#[derive(Clone, Debug)]
pub struct ConstraintRows {
    /// The model's `nv`.
    pub nv: usize,
    /// Capacity in rows (contacts kept, limits and friction-loss dofs of the model).
    pub max_rows: usize,
    /// Rows in use this step.
    pub nrows: usize,
    /// The rows of each block side by side (nv entries per block, block after block): entry i
    /// of block b is `[row_0[i], row_1[i], row_2[i], 0]`, the lanes past the block's `dim`
    /// zero, so that one four-lane operation serves a contact's three rows. `J` while the rows
    /// are built, replaced in place by `Y = L⁻ᵀ Jᵀ` (see the module docs) when the solve
    /// starts. Only the entries of the block's dofs are set and read (`J` and `Y` vanish off
    /// them); the others hold stale values.
    pub rows: Vec<f64x4>,
    /// Per row, its velocity at `v*`: `J_r v*`.
    pub free_row_velocity: Vec<f64>,
    /// Lower bound `b` on the row velocity (unilateral rows) or 0.
    pub target: Vec<f64>,
    /// Per row, its impulse λ (N·s, or N·m·s for joint rows).
    pub lambda: Vec<f64>,
    /// This step's blocks, in row order.
    pub blocks: Vec<Block>,
    /// The blocks' dof lists and dof runs `[lo, hi)`, back to back (see [`Block::dofs`]).
    pub dofs: Vec<usize>,
    /// See `dofs` (and [`Block::runs`]).
    pub runs: Vec<(usize, usize)>,
    /// `w = D⁻¹ Σ_r Y_r λ_r` (nv), so that `q̇⁺ = v* + L⁻¹ w`.
    pub dual: Vec<f64>,
    /// `D⁻¹` of the factored `M̃` (nv).
    pub inv_diag: Vec<f64>,
    /// Warm-start memory: keys and impulses of the previous step's blocks.
    pub prev_keys: Vec<u64>,
    /// The impulses of the block with the same index in `prev_keys` (zero past its `dim`).
    pub prev_lambda: Vec<[f64; 3]>,
    /// The unconstrained next velocity `v*` (nv): set by the step before the solve (and read
    /// by collision detection for its look-ahead), never changed by the solve.
    pub unconstrained_velocity: Vec<f64>,
    /// The solve's result `q̇⁺ = v* + M̃⁻¹ Jᵀ λ` (nv; `v*` when there are no rows).
    pub constrained_velocity: Vec<f64>,
    /// Momentum scratch: impulses and `w` before a sweep, and the search direction in both.
    pub lambda_before: Vec<f64>,
    /// `w` before the sweep (nv).
    pub dual_before: Vec<f64>,
    /// The search direction in the impulses (one per row).
    pub lambda_dir: Vec<f64>,
    /// The search direction in `w` (nv).
    pub dual_dir: Vec<f64>,
    /// Pseudo-velocity of penetration recovery (nv), valid when `has_pseudo_velocity`.
    pub pseudo_velocity: Vec<f64>,
    /// Whether the last solve found a penetration to recover (then positions move by
    /// `h · pseudo_velocity`).
    pub has_pseudo_velocity: bool,
    /// Sweeps used by the last velocity solve.
    pub iterations_used: usize,
    /// Whether the last velocity solve started from the previous step's impulses (a diagnostic).
    pub warm_started: bool,
}

impl ConstraintRows {
    /// Rows and scratch sized for `model`: its `max_contacts` contacts (3 rows each), two rows
    /// per limited hinge or slide, one per friction-loss dof.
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
            rows: vec![f64x4::ZERO; max_blocks * nv],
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
            unconstrained_velocity: vec![0.0; nv],
            constrained_velocity: vec![0.0; nv],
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
    /// false); returns its index and its first row.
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
    ) -> (usize, usize) {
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
        let bi = self.blocks.len() - 1;
        if zeroed {
            // Entry by entry over the block's dofs: a dozen stores, too few for `memset` calls.
            let rows = &mut self.rows[bi * nv..(bi + 1) * nv];
            for &d in &self.dofs[dofs_start..] {
                rows[d] = f64x4::ZERO;
            }
        }
        self.target[start..start + dim].fill(0.0);
        (bi, start)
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
    if n == DVec3::Z {
        // A level floor (most contacts): what the general case gives for it, without the
        // normalisation.
        return (DVec3::Y, DVec3::NEG_X);
    }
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

/// Builds the rows (contacts, limits and friction loss; none with [`Constraints::Ignored`]),
/// solves for the impulses and leaves `q̇⁺` in `data.efc.constrained_velocity` (from `v*` in
/// `data.efc.unconstrained_velocity`) and the recovery pseudo-velocity in
/// `data.efc.pseudo_velocity`.
/// `M̃` must be factored in `data.qld`/`data.qld_diag`, and `data.cvel_next` must hold the
/// link velocities at `v*` ([`crate::collision::detect_contacts`] leaves them there; the
/// contact rows take their velocities at `v*` from them).
pub fn solve_constraints(model: &Model, data: &mut Data, h: f64, constraints: Constraints) {
    build_rows(model, data, h, constraints);
    let efc = &mut data.efc;
    efc.has_pseudo_velocity = false;
    if efc.nrows == 0 {
        efc.constrained_velocity
            .copy_from_slice(&efc.unconstrained_velocity);
        efc.prev_keys.clear();
        efc.prev_lambda.clear();
        efc.iterations_used = 0;
        efc.warm_started = false;
        return;
    }
    let nv = efc.nv;
    for k in 0..nv {
        efc.inv_diag[k] = 1.0 / data.qld_diag[k];
    }
    // J → Y = L⁻ᵀ Jᵀ along each block's chain (the row velocities at v* are in place).
    for (bi, b) in efc.blocks.iter().enumerate() {
        let dofs = &efc.dofs[b.dofs.0..b.dofs.1];
        let rows = &mut efc.rows[bi * nv..(bi + 1) * nv];
        crba::solve_lt_on_chain_lanes(model, &data.qld, rows, dofs);
    }
    prepare_blocks(efc);
    warm_start(efc, &data.qld_diag);
    efc.iterations_used = pgs(model, efc, &data.qld_diag, Pass::Velocity);
    // q̇⁺ = v* + L⁻¹ w (pseudo_velocity as scratch; recovery overwrites it).
    efc.pseudo_velocity.copy_from_slice(&efc.dual);
    crba::solve_l_in_place(model, &data.qld, &mut efc.pseudo_velocity);
    for ((v, v_star), dv) in efc
        .constrained_velocity
        .iter_mut()
        .zip(&efc.unconstrained_velocity)
        .zip(&efc.pseudo_velocity)
    {
        *v = v_star + dv;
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

fn build_rows(model: &Model, data: &mut Data, h: f64, constraints: Constraints) {
    let nv = model.nv;
    let efc = &mut data.efc;
    efc.nrows = 0;
    efc.blocks.clear();
    efc.dofs.clear();
    efc.runs.clear();
    if constraints == Constraints::Solved {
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
            let (bi, start) = efc.push_block(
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
                &mut efc.rows[bi * nv..(bi + 1) * nv],
            );
            efc.target[start] = (-c.dist / h).min(0.0);
        }
        for (jid, joint) in model.joints.iter().enumerate() {
            if joint.limited && matches!(joint.kind, JointKind::Hinge | JointKind::Slide) {
                let q = data.q[joint.qpos_adr];
                let reach = model.opt.solver.limit_margin
                    + efc.unconstrained_velocity[joint.dof_adr].abs() * h;
                for (side, dist, sign) in [
                    (0u64, q - joint.range[0], 1.0),
                    (1u64, joint.range[1] - q, -1.0),
                ] {
                    if dist < reach && efc.nrows < efc.max_rows {
                        let key = (1u64 << 62) | ((jid as u64) << 1) | side;
                        let dofs_start = efc.dofs.len();
                        efc.push_dof_chain(model, joint.dof_adr);
                        let (bi, r) = efc.push_block(
                            model,
                            BlockKind::Limit { dist },
                            1,
                            key,
                            dofs_start,
                            Some(joint.dof_adr),
                            true,
                        );
                        efc.rows[bi * nv + joint.dof_adr] = f64x4::from([sign, 0.0, 0.0, 0.0]);
                        efc.free_row_velocity[r] = sign * efc.unconstrained_velocity[joint.dof_adr];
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
                    let (bi, r) = efc.push_block(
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
                    efc.rows[bi * nv + joint.dof_adr + k] = f64x4::from([1.0, 0.0, 0.0, 0.0]);
                    efc.free_row_velocity[r] = efc.unconstrained_velocity[joint.dof_adr + k];
                }
            }
        }
    }
}

/// `row_k = dir_kᵀ (J_p,2(p) − J_p,1(p))` for each direction, side by side in `rows` (one
/// block's entries, see [`ConstraintRows::rows`]): the relative velocity of geom2's body over
/// geom1's at the contact point p along `dir_k`. Per dof i with motion `S_i = [ω_i; v_i]`,
/// `dir · (v_i + ω_i × p) = dir · v_i + (p × dir) · ω_i`: six products, each one four-lane
/// operation for all the rows. The rows must be zero on the block's dofs when both bodies
/// move; with one moving body (a ground contact) every entry of its chain is assigned.
fn contact_rows(
    model: &Model,
    cdof: &[SpatialVec],
    c: &Contact,
    dirs: &[DVec3],
    rows: &mut [f64x4],
) {
    let b1 = model.geoms[c.geom1].body;
    let b2 = model.geoms[c.geom2].body;
    let (d1, d2) = (model.bodies[b1].motion_dof, model.bodies[b2].motion_dof);
    // Lane r of coefficient k: `sign · dir_r[k]` (k < 3) and `sign · (p × dir_r)[k − 3]`.
    let coefficients = |sign: f64| {
        let mut lanes = [[0.0; 4]; 6];
        for (r, dir) in dirs.iter().enumerate() {
            let moment = c.pos.cross(*dir);
            for k in 0..3 {
                lanes[k][r] = sign * dir[k];
                lanes[3 + k][r] = sign * moment[k];
            }
        }
        let lane = |k: usize| f64x4::from(lanes[k]);
        [lane(0), lane(1), lane(2), lane(3), lane(4), lane(5)]
    };
    let entry = |k: &[f64x4; 6], s: &SpatialVec| {
        let lin = k[0] * f64x4::splat(s.lin.x)
            + k[1] * f64x4::splat(s.lin.y)
            + k[2] * f64x4::splat(s.lin.z);
        let ang = k[3] * f64x4::splat(s.ang.x)
            + k[4] * f64x4::splat(s.ang.y)
            + k[5] * f64x4::splat(s.ang.z);
        lin + ang
    };
    if let (Some(_), Some(_)) = (d1, d2) {
        for (body, sign) in [(b2, 1.0), (b1, -1.0)] {
            let k = coefficients(sign);
            for_each_chain_dof(model, body, |i| {
                rows[i] += entry(&k, &cdof[i]);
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
    let k = coefficients(sign);
    for i in model.chain(d) {
        rows[i] = entry(&k, &cdof[i]);
    }
}

/// Block `bi`'s entries in `rows` (see [`ConstraintRows::rows`]).
#[inline]
fn block_rows(rows: &[f64x4], nv: usize, bi: usize) -> &[f64x4] {
    &rows[bi * nv..(bi + 1) * nv]
}

/// The Delassus entries `A = J M̃⁻¹ Jᵀ = Yᵀ D⁻¹ Y` of block `bi`'s rows among themselves, over
/// its dof runs in one pass: `([A_00, A_11, A_22, 0], [A_01, A_12, A_20, 0])` (entries of rows
/// the block does not have are zero).
fn block_delassus(efc: &ConstraintRows, runs: (usize, usize), bi: usize) -> ([f64; 4], [f64; 4]) {
    let y = block_rows(&efc.rows, efc.nv, bi);
    let (mut square, mut cross) = (f64x4::ZERO, f64x4::ZERO);
    for &(lo, hi) in &efc.runs[runs.0..runs.1] {
        for (yi, di) in y[lo..hi].iter().zip(&efc.inv_diag[lo..hi]) {
            let scaled = *yi * f64x4::splat(*di);
            let [a, b, c, _] = yi.to_array();
            square += scaled * *yi;
            cross += scaled * f64x4::from([b, c, a, 0.0]);
        }
    }
    (square.to_array(), cross.to_array())
}

/// Diagonal blocks of the Delassus matrix, and their inverses.
fn prepare_blocks(efc: &mut ConstraintRows) {
    for bi in 0..efc.blocks.len() {
        let mut b = efc.blocks[bi];
        let ([a00, a11, a22, _], [a01, a12, a20, _]) = block_delassus(efc, b.runs, bi);
        b.a00 = a00;
        if b.dim == 3 {
            b.atn = [a01, a20];
            let eps = 1e-12 * (a11 + a22).max(1e-12);
            let (a11, a22) = (a11 + eps, a22 + eps);
            let det = a11 * a22 - a12 * a12;
            b.att = [a11, a12, a12, a22];
            b.inv_att = if det > 0.0 {
                [a22 / det, -a12 / det, -a12 / det, a11 / det]
            } else {
                [0.0; 4]
            };
        }
        b.inv_a00 = if b.a00 > 1e-14 { 1.0 / b.a00 } else { 0.0 };
        efc.blocks[bi] = b;
    }
}

/// `Y_rᵀ w` of block `bi`'s rows (lanes past its `dim` are zero), over its dof runs in one
/// pass. Each lane alternates between two partial sums (even and odd entries of each run),
/// which halves the chain of dependent additions; the order is fixed, so the result is
/// deterministic.
#[inline]
fn block_dual_products(efc: &ConstraintRows, runs: (usize, usize), bi: usize) -> [f64; 4] {
    let y = block_rows(&efc.rows, efc.nv, bi);
    let (mut even, mut odd) = (f64x4::ZERO, f64x4::ZERO);
    for &(lo, hi) in &efc.runs[runs.0..runs.1] {
        let (y, w) = (&y[lo..hi], &efc.dual[lo..hi]);
        for (y, w) in y.chunks_exact(2).zip(w.chunks_exact(2)) {
            even += y[0] * f64x4::splat(w[0]);
            odd += y[1] * f64x4::splat(w[1]);
        }
        if (hi - lo) % 2 == 1 {
            let k = hi - lo - 1;
            even += y[k] * f64x4::splat(w[k]);
        }
    }
    (even + odd).to_array()
}

/// The velocities `J_r q̇ = J_r v* + Y_rᵀ w` of block `bi`'s rows, starting at row `r0`
/// (without the `J_r v*` term in recovery, which starts from rest); lanes past the block's
/// `dim` are meaningless.
#[inline]
fn block_velocities(efc: &ConstraintRows, b: &Block, bi: usize, pass: Pass) -> [f64; 3] {
    let [p0, p1, p2, _] = block_dual_products(efc, b.runs, bi);
    if pass == Pass::Recovery {
        return [p0, p1, p2];
    }
    let f = &efc.free_row_velocity[b.start..];
    match b.dim {
        3 => [f[0] + p0, f[1] + p1, f[2] + p2],
        _ => [f[0] + p0, 0.0, 0.0],
    }
}

/// `w += D⁻¹ Σ_k Y_k δ_k`: the effect of impulse changes `δ` on block `bi`'s rows (entries of
/// `δ` past the block's `dim` must be zero).
#[inline]
fn apply_block_impulse(efc: &mut ConstraintRows, runs: (usize, usize), bi: usize, d: [f64; 3]) {
    let y = block_rows(&efc.rows, efc.nv, bi);
    let delta = f64x4::from([d[0], d[1], d[2], 0.0]);
    for &(lo, hi) in &efc.runs[runs.0..runs.1] {
        for ((w, dk), yk) in efc.dual[lo..hi]
            .iter_mut()
            .zip(&efc.inv_diag[lo..hi])
            .zip(&y[lo..hi])
        {
            let [p0, p1, p2, _] = (*yk * delta).to_array();
            *w += dk * ((p0 + p1) + p2);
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
            // prev_lambda is zero past the block's dim.
            apply_block_impulse(efc, b.runs, bi, prev);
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
    // Newton on φ(s) = 1/‖u‖ − 1 with u_k = w̃_k / (r a_k + s): φ' = Σ u_k² / (r a_k + s) / ‖u‖³,
    // so the step φ/φ' = (1 − ‖u‖) ‖u‖² / Σ u_k² / (r a_k + s), one division per iteration.
    let mut s = 0.0f64;
    let (mut u1, mut u2) = (0.0, 0.0);
    for _ in 0..30 {
        let (i1, i2) = (1.0 / (r * a1 + s), 1.0 / (r * a2 + s));
        (u1, u2) = (w1 * i1, w2 * i2);
        let n2 = u1 * u1 + u2 * u2;
        let n = n2.sqrt();
        if (1.0 - n).abs() < 1e-13 * n {
            break;
        }
        let slope = u1 * u1 * i1 + u2 * u2 * i2;
        s = (s - (1.0 - n) * n2 / slope).max(0.0);
    }
    let (ux, uy) = (c * u1 - sn * u2, sn * u1 + c * u2);
    let n = (ux * ux + uy * uy).sqrt();
    if n > 0.0 {
        let scale = r / n;
        [-scale * ux, -scale * uy]
    } else {
        [0.0, 0.0]
    }
}

/// PGS sweeps on `efc.lambda`/`efc.dual`, with a momentum step between them when
/// `SolverSettings::momentum` is on ([`accelerate`]); returns the sweeps used. In the
/// [`Pass::Recovery`] pass only the normal and limit rows take part, from rest, with the
/// penetration targets in `target`, and without momentum. `d`: `D` of the factored `M̃`.
fn pgs(model: &Model, efc: &mut ConstraintRows, d: &[f64], pass: Pass) -> usize {
    let settings = &model.opt.solver;
    let recovery = pass == Pass::Recovery;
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
        for (bi, b) in blocks.iter().enumerate() {
            if recovery
                && (!matches!(b.kind, BlockKind::Contact { .. } | BlockKind::Limit { .. })
                    || (efc.target[b.start] == NO_RECOVERY && efc.lambda[b.start] == 0.0))
            {
                // A row that needs no recovery starts at zero and stays there.
                continue;
            }
            let r0 = b.start;
            if let (Pass::Velocity, BlockKind::Contact { friction, .. }, 3) = (pass, b.kind, b.dim)
            {
                // Normal, then the friction disk, with the tangent velocities updated through
                // A_t0 instead of a second pass; one fused pass to apply all three.
                let old = [efc.lambda[r0], efc.lambda[r0 + 1], efc.lambda[r0 + 2]];
                let [v0, v1, v2] = block_velocities(efc, b, bi, Pass::Velocity);
                if old == [0.0; 3] && (efc.target[r0] - v0) * b.inv_a00 <= 0.0 {
                    // An open contact stays open unless its normal row asks for an impulse
                    // (about half the contacts of a lying humanoid).
                    continue;
                }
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
                    apply_block_impulse(efc, b.runs, bi, d);
                    max_change = max_change.max(d[0].abs()).max(d[1].abs()).max(d[2].abs());
                }
                continue;
            }
            let old0 = efc.lambda[r0];
            let [v0, ..] = block_velocities(efc, b, bi, pass);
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
                apply_block_impulse(efc, b.runs, bi, [d0, 0.0, 0.0]);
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

/// The recovery target of a row that is not penetrating beyond `slop`: no lower bound.
const NO_RECOVERY: f64 = -1e30;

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
            NO_RECOVERY
        };
        any |= target > NO_RECOVERY;
        efc.target[b.start] = target;
    }
    if !any {
        return;
    }
    efc.dual.fill(0.0);
    for b in &efc.blocks {
        efc.lambda[b.start] = 0.0;
    }
    pgs(model, efc, d, Pass::Recovery);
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
        let model = crate::test_humanoid();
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
            let v_star = data.efc.unconstrained_velocity.clone();
            build_rows(&model, &mut data, h, Constraints::Solved);
            let efc = &data.efc;
            assert!(efc.nrows >= 6, "seed {seed}: only {} rows", efc.nrows);
            // Dense J: each row's entries on its block's dofs (the rest is never read), checked
            // against the point Jacobians of both bodies, which are zero off those dofs.
            let mut j = vec![0.0; efc.nrows * nv];
            for (bi, b) in efc.blocks.iter().enumerate() {
                let dofs = &efc.dofs[b.dofs.0..b.dofs.1];
                let covered: usize = efc.runs[b.runs.0..b.runs.1]
                    .iter()
                    .map(|(lo, hi)| hi - lo)
                    .sum();
                assert_eq!(covered, dofs.len());
                for lane in 0..b.dim {
                    let r = b.start + lane;
                    for &k in dofs {
                        j[r * nv + k] = efc.rows[bi * nv + k].to_array()[lane];
                    }
                    // The lanes past the block's rows are zero.
                    for &k in dofs {
                        let unused = &efc.rows[bi * nv + k].to_array()[b.dim..];
                        assert!(unused.iter().all(|x| *x == 0.0), "block {bi} dof {k}");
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
            solve_constraints(&model, &mut data, h, Constraints::Solved);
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
                    (efc.constrained_velocity[k] - expected[k]).abs() <= 1e-10 * scale,
                    "seed {seed}: q̇⁺[{k}] = {} but v* + M̃⁻¹Jᵀλ = {}",
                    efc.constrained_velocity[k],
                    expected[k]
                );
            }
            assert!(lambda.iter().any(|l| *l > 0.0));
        }
    }

    /// The friction disk update obeys Coulomb's law on random 2×2 blocks: a sticking contact
    /// ends at rest inside the disk; a sliding one has its impulse on the rim, opposite to the
    /// resulting tangential velocity `v⁺ = w + A λ` (maximal dissipation).
    #[test]
    fn friction_block_obeys_coulomb() {
        let mut s = 0x2545_f491_4f6c_dd1du64;
        let mut uniform = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s % 1_000_000) as f64 / 1_000_000.0
        };
        let (mut sticking, mut sliding) = (0, 0);
        for _ in 0..2000 {
            // A = R diag(a1, a2) Rᵀ with a condition number up to 100.
            let (angle, a1) = (6.3 * uniform(), 0.01 + uniform());
            let a2 = a1 * (0.01 + 0.99 * uniform());
            let (c, sn) = (angle.cos(), angle.sin());
            let off = (a1 - a2) * c * sn;
            let a = [
                a1 * c * c + a2 * sn * sn,
                off,
                off,
                a1 * sn * sn + a2 * c * c,
            ];
            let det = a[0] * a[3] - a[1] * a[2];
            let inv = [a[3] / det, -a[1] / det, -a[2] / det, a[0] / det];
            let v = [uniform() - 0.5, uniform() - 0.5];
            let old = [0.1 * (uniform() - 0.5), 0.1 * (uniform() - 0.5)];
            let r = 3.0 * uniform();
            let l = friction_block(a, inv, v, old, r);
            let w = [
                v[0] - (a[0] * old[0] + a[1] * old[1]),
                v[1] - (a[2] * old[0] + a[3] * old[1]),
            ];
            let after = [
                w[0] + a[0] * l[0] + a[1] * l[1],
                w[1] + a[2] * l[0] + a[3] * l[1],
            ];
            let norm = (l[0] * l[0] + l[1] * l[1]).sqrt();
            let speed = (after[0] * after[0] + after[1] * after[1]).sqrt();
            assert!(norm <= r * (1.0 + 1e-12), "|λ| {norm} outside the disk {r}");
            if speed <= 1e-12 {
                sticking += 1;
                continue;
            }
            sliding += 1;
            assert!((norm - r).abs() <= 1e-12 * r, "sliding |λ| {norm}, rim {r}");
            // λ = −r v⁺/|v⁺|.
            for k in 0..2 {
                let expected = -r * after[k] / speed;
                assert!(
                    (l[k] - expected).abs() <= 1e-9 * r,
                    "λ {l:?} against v⁺ {after:?}"
                );
            }
        }
        assert!(
            sticking > 100 && sliding > 100,
            "{sticking} sticking, {sliding} sliding"
        );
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
        solve_constraints(&model, &mut data, h, Constraints::Solved);
        let efc = &data.efc;
        let impulses = efc
            .blocks
            .iter()
            .map(|b| b.kind)
            .zip(efc.prev_lambda.clone());
        (
            efc.constrained_velocity.clone(),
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
