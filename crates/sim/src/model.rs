//! The immutable model: bodies, joints, degrees of freedom, geoms, actuators and options.
//!
//! Built once (by the MJCF loader) and shared by every env through `Arc<Model>`.
//! Index 0 of `bodies` is the world body, as in MuJoCo. Frames and units follow MuJoCo:
//! Z up, SI units, quaternions w,x,y,z in `q` (glam's `DQuat` is x,y,z,w in memory).

use glam::{DMat3, DQuat, DVec3};

/// Joint types with MuJoCo's `qpos`/`qvel` layouts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum JointKind {
    /// 7 qpos (position, quaternion w,x,y,z), 6 qvel (world linear velocity, body-frame ω).
    Free,
    /// 4 qpos (quaternion w,x,y,z), 3 qvel (angular velocity in the child frame).
    Ball,
    /// 1 qpos (m), 1 qvel, translation along `axis`.
    Slide,
    /// 1 qpos (rad), 1 qvel, rotation about `axis` through `pos`.
    Hinge,
}

impl JointKind {
    /// Number of `qpos` coordinates of the joint (free 7, ball 4, hinge and slide 1).
    pub fn nq(self) -> usize {
        match self {
            JointKind::Free => 7,
            JointKind::Ball => 4,
            JointKind::Slide | JointKind::Hinge => 1,
        }
    }

    /// Number of `qvel` degrees of freedom of the joint (free 6, ball 3, hinge and slide 1).
    pub fn nv(self) -> usize {
        match self {
            JointKind::Free => 6,
            JointKind::Ball => 3,
            JointKind::Slide | JointKind::Hinge => 1,
        }
    }
}

/// One joint. Positions and axes are in the frame of the body that owns it.
#[derive(Clone, Debug)]
pub struct Joint {
    /// Name from the MJCF (empty if it has none).
    pub name: String,
    /// Free, ball, slide or hinge.
    pub kind: JointKind,
    /// Index of the body that owns the joint.
    pub body: usize,
    /// Index of its first coordinate in `q` (MuJoCo's `jnt_qposadr`).
    pub qpos_adr: usize,
    /// Index of its first degree of freedom in `qd` (MuJoCo's `jnt_dofadr`).
    pub dof_adr: usize,
    /// Anchor in the body frame (m).
    pub pos: DVec3,
    /// Unit axis in the body frame (hinge, slide).
    pub axis: DVec3,
    /// Whether `range` is enforced as a constraint.
    pub limited: bool,
    /// Where `limited`: hinge rad, slide m, ball `[0, largest angle]` rad (a largest angle of 0
    /// or less holds a ball joint at its reference in MuJoCo; the constraint solver enforces
    /// hinge and slide limits only). Otherwise as written in the file (MuJoCo's `jnt_range`).
    pub range: [f64; 2],
    /// Spring stiffness toward `springref` (N·m/rad or N/m).
    pub stiffness: f64,
    /// Coulomb friction loss (N·m or N), a constraint; not a passive force.
    pub frictionloss: f64,
    /// Clamp of the total actuator force on this joint, if any (N·m or N).
    pub actuator_force_range: Option<[f64; 2]>,
}

/// One body. `pos`/`quat` place it in its parent's frame; inertia is about its COM.
#[derive(Clone, Debug)]
pub struct Body {
    /// Name from the MJCF (`world` for body 0).
    pub name: String,
    /// Parent body index (the world body is its own parent).
    pub parent: usize,
    /// Origin in the parent's frame (m), at `qpos0`.
    pub pos: DVec3,
    /// Orientation relative to the parent's frame (unit quaternion).
    pub quat: DQuat,
    /// Mass (kg).
    pub mass: f64,
    /// COM in the body frame (m).
    pub com: DVec3,
    /// Rotational inertia about the COM, in body-frame axes (kg·m²).
    pub inertia: DMat3,
    /// Index of the body's first joint in [`Model::joints`] (its joints are consecutive).
    pub joint_adr: usize,
    /// Number of joints of the body (0 for a body welded to its parent).
    pub joint_num: usize,
    /// The degree of freedom whose motion this body shares: its own last dof, or the nearest
    /// ancestor's. `None` for bodies welded to the world.
    pub motion_dof: Option<usize>,
}

/// Primitive geom shapes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GeomKind {
    /// An infinite plane through the geom's origin with normal +z of its frame (collision
    /// ignores its finite size).
    Plane,
    /// A sphere of radius `size.x` about the geom's origin.
    Sphere,
    /// A capsule along the geom's z axis: radius `size.x`, half length `size.y` (of the
    /// segment between the two cap centres).
    Capsule,
    /// A cylinder along the geom's z axis: radius `size.x`, half length `size.y`.
    Cylinder,
    /// An ellipsoid with radii `size` along the geom's axes.
    Ellipsoid,
    /// A box with half sizes `size` along the geom's axes.
    Box,
}

impl GeomKind {
    /// Order used to put pairs in canonical form (lower first).
    pub fn order(self) -> u8 {
        match self {
            GeomKind::Plane => 0,
            GeomKind::Sphere => 1,
            GeomKind::Capsule => 2,
            GeomKind::Cylinder => 3,
            GeomKind::Ellipsoid => 4,
            GeomKind::Box => 5,
        }
    }
}

/// A collision geom, placed in its body's frame.
#[derive(Clone, Debug)]
pub struct Geom {
    /// Name from the MJCF (empty if it has none).
    pub name: String,
    /// Its shape.
    pub kind: GeomKind,
    /// Index of the body it is attached to.
    pub body: usize,
    /// Position in the body frame (m).
    pub pos: DVec3,
    /// Orientation relative to the body frame (unit quaternion).
    pub quat: DQuat,
    /// MuJoCo's size: sphere `[r]`, capsule/cylinder `[r, half length]`, box half sizes,
    /// ellipsoid radii, plane `[half x, half y, grid]` (m).
    pub size: DVec3,
    /// Sliding, torsional, rolling friction coefficients.
    pub friction: [f64; 3],
    /// Collision bitmask (MuJoCo's `contype`): two geoms may collide when either one's
    /// `contype` shares a bit with the other's `conaffinity`.
    pub contype: u32,
    /// Collision bitmask matched against the other geom's `contype`.
    pub conaffinity: u32,
    /// Contact dimensionality (MuJoCo's `condim`): 1 frictionless, 3 and more sliding friction
    /// (torsional and rolling friction are not modelled).
    pub condim: u32,
}

/// How an actuator turns its control into a joint force.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ActuatorKind {
    /// `force = gear · ctrl`.
    Motor,
    /// `force = kp (ctrl − q) − kv q̇`: a PD servo with a position target.
    Position {
        /// Position gain (N·m/rad or N/m, per unit of the joint coordinate).
        kp: f64,
        /// Velocity gain (N·m·s/rad or N·s/m).
        kv: f64,
    },
}

/// One actuator (MJCF `<motor>` or `<position>`) on one joint.
#[derive(Clone, Debug)]
pub struct Actuator {
    /// Name from the MJCF (empty if it has none).
    pub name: String,
    /// How the control becomes a force.
    pub kind: ActuatorKind,
    /// Joint driven by the actuator (hinge or slide).
    pub joint: usize,
    /// Transmission gear: the joint force is `gear` times the actuator force.
    pub gear: f64,
    /// Clamp of the control, if `ctrllimited` (same units as `ctrl`).
    pub ctrl_range: Option<[f64; 2]>,
    /// Clamp of the actuator force, if `forcelimited` (N·m or N, before the gear).
    pub force_range: Option<[f64; 2]>,
}

/// Global options from MJCF `<option>`, plus the constraint solver's settings.
#[derive(Clone, Debug)]
pub struct Options {
    /// Physics time step (s).
    pub timestep: f64,
    /// Gravitational acceleration, world frame (m/s²).
    pub gravity: DVec3,
    /// Settings of the constraint solver ([`crate::constraint`]).
    pub solver: SolverSettings,
    /// Which stiff terms the velocity update treats implicitly (see [`crate::step`]).
    pub implicit: ImplicitTerms,
}

/// Terms of the velocity update that are integrated implicitly.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ImplicitTerms {
    /// Joint damping and servo `kv` only: MuJoCo's Euler/implicitfast scheme (springs and `kp`
    /// explicit), for step-by-step comparisons with MuJoCo.
    Damping,
    /// Damping, joint stiffness and servo `kp` ("stable PD"): unconditionally stable for stiff
    /// gains at large steps. The default.
    DampingAndStiffness,
}

impl Default for Options {
    fn default() -> Self {
        Self {
            timestep: 0.002,
            gravity: DVec3::new(0.0, 0.0, -9.81),
            solver: SolverSettings::default(),
            implicit: ImplicitTerms::DampingAndStiffness,
        }
    }
}

/// Settings of the velocity-level constraint solver (see [`crate::constraint`]). MJCF's
/// `solref`/`solimp` describe MuJoCo's soft constraints and are not used: our contacts and limits
/// are hard.
#[derive(Clone, Debug)]
pub struct SolverSettings {
    /// Contacts are generated for geom pairs closer than this (m) plus how far they can
    /// approach within the step (speed bounds at the current velocity and at `v*`, times h); a
    /// gap `d > 0` may close in one step but no further (speculative contact), so nothing
    /// tunnels.
    pub contact_margin: f64,
    /// Joint-limit rows are generated when a joint is closer than this to its limit (rad or m).
    pub limit_margin: f64,
    /// Fraction of the penetration beyond `slop` removed per step at the position level
    /// (0..1).
    pub baumgarte: f64,
    /// Penetration tolerated without correction (m).
    pub slop: f64,
    /// Largest pseudo-velocity (m/s) of penetration recovery.
    pub max_correction_speed: f64,
    /// Projected Gauss–Seidel sweeps at most.
    pub iterations: usize,
    /// Projected Gauss–Seidel sweeps of the penetration recovery at most.
    pub recovery_iterations: usize,
    /// Early exit when no impulse changed in a sweep (the sweep itself, not the momentum step
    /// after it) by more than this fraction of the largest impulse. Default 1e-2; smaller
    /// values take more sweeps and leave less contact violation and penetration (why 1e-2:
    /// docs/benchmarks.md#solver-settings).
    pub tolerance: f64,
    /// Early exit when the sweeps stall: the largest relative impulse change of a sweep has not
    /// fallen below 0.9 of its best for this many sweeps (PGS with friction can settle into a
    /// cycle, e.g. of a lying humanoid's contacts, that further sweeps only repeat). 0 disables.
    /// Default 6 (why: docs/benchmarks.md#solver-settings).
    pub stall_sweeps: usize,
    /// Contacts kept per env and step (the deepest ones are kept).
    pub max_contacts: usize,
    /// Over-relaxation factor ω (0 < ω < 2) of the velocity solve's sweeps after the first
    /// `relaxation_after`: each impulse moves ω times its Gauss–Seidel update, then is
    /// projected back onto its admissible set. The fixed point, where every Gauss–Seidel update
    /// is zero, is the same. Default 1 (plain projected Gauss–Seidel; why:
    /// docs/benchmarks.md#solver-settings).
    pub relaxation: f64,
    /// Sweeps of the velocity solve run plainly (ω = 1) before `relaxation` applies.
    pub relaxation_after: usize,
    /// Momentum between the velocity solve's sweeps (nonsmooth nonlinear conjugate gradient:
    /// each sweep's change is extended along the previous direction while the changes shrink
    /// and the step lowers the solve's objective; see `constraint::accelerate`). The solve
    /// still ends on a plain sweep, so its impulses are admissible. Default on (why:
    /// docs/benchmarks.md#solver-settings).
    pub momentum: bool,
}

impl Default for SolverSettings {
    fn default() -> Self {
        Self {
            contact_margin: 0.002,
            limit_margin: 0.01,
            baumgarte: 0.2,
            slop: 0.0005,
            max_correction_speed: 1.0,
            iterations: 40,
            recovery_iterations: 30,
            tolerance: 1e-2,
            stall_sweeps: 6,
            max_contacts: 40,
            relaxation: 1.0,
            relaxation_after: 5,
            momentum: true,
        }
    }
}

/// Appends the maximal runs `[lo, hi)` of consecutive indices of `descending` (a strictly
/// decreasing dof list, e.g. a chain from a leaf toward the root) to `out`, highest run first.
pub(crate) fn push_runs(descending: &[usize], out: &mut Vec<(usize, usize)>) {
    let mut run: Option<(usize, usize)> = None;
    for &i in descending {
        run = match run {
            Some((lo, hi)) if i + 1 == lo => Some((i, hi)),
            Some(done) => {
                out.push(done);
                Some((i, i + 1))
            }
            None => Some((i, i + 1)),
        };
    }
    if let Some(done) = run {
        out.push(done);
    }
}

/// A geom pair that may collide (passes contype/conaffinity, the parent–child filter and the
/// excludes). `geom1` has the lower shape order (plane < sphere < capsule < ...).
#[derive(Clone, Copy, Debug)]
pub struct CollisionPair {
    /// The geom of lower shape order.
    pub geom1: usize,
    /// The other geom (contact normals point from `geom1` to `geom2`).
    pub geom2: usize,
    /// Combined friction (MuJoCo: element-wise max of the two geoms).
    pub friction: f64,
    /// Combined contact dimensionality (max of the two).
    pub condim: u32,
}

/// The immutable model shared by all envs.
#[derive(Clone, Debug)]
pub struct Model {
    /// The MJCF's `model` attribute (`MuJoCo Model` when it has none).
    pub name: String,
    /// Time step, gravity, integrator and solver settings.
    pub opt: Options,
    /// Bodies in tree order (every parent before its children); body 0 is the world.
    pub bodies: Vec<Body>,
    /// Joints in MJCF order, each body's consecutive (see [`Body::joint_adr`]).
    pub joints: Vec<Joint>,
    /// Collision geoms.
    pub geoms: Vec<Geom>,
    /// Actuators, in the order of the control vector.
    pub actuators: Vec<Actuator>,
    /// Pairs of bodies excluded from collision (MJCF `<contact><exclude>`).
    pub contact_excludes: Vec<(usize, usize)>,
    /// Candidate collision pairs, computed once from the geoms and the filters.
    pub collision_pairs: Vec<CollisionPair>,
    /// Radius of a sphere about each geom's centre that bounds it (m); infinite for planes.
    pub geom_rbound: Vec<f64>,
    /// Each geom's orientation in its body's frame as a matrix (`Geom::quat`), so that
    /// collision detection does not convert the quaternion every step.
    pub geom_local_mat: Vec<DMat3>,
    /// Number of position coordinates (length of `q`, MuJoCo's `nq`).
    pub nq: usize,
    /// Number of degrees of freedom (length of `qd`, MuJoCo's `nv`).
    pub nv: usize,
    /// Reference configuration (MuJoCo's `qpos0`): hinge/slide angles are measured from it.
    pub qpos0: Vec<f64>,
    /// Spring rest configuration (MuJoCo's `qpos_spring`).
    pub qpos_spring: Vec<f64>,
    /// Per dof: parent dof in the kinematic tree (`None` at a root).
    pub dof_parent: Vec<Option<usize>>,
    /// Ancestors of every dof, nearest first, flattened: those of dof k are
    /// `dof_ancestors[dof_ancestor_start[k]..dof_ancestor_start[k + 1]]`. The ancestors of the
    /// i-th ancestor of k are the rest of k's list, which the tree-sparse factorisation uses.
    pub dof_ancestors: Vec<usize>,
    /// Start of each dof's list in `dof_ancestors` (nv + 1 entries).
    pub dof_ancestor_start: Vec<usize>,
    /// Dof k with its ancestors (the dofs that move k's body) as maximal runs `[lo, hi)` of
    /// consecutive dofs, highest run first: those of dof k are
    /// `dof_chain_runs[dof_chain_run_start[k]..dof_chain_run_start[k + 1]]` (see
    /// [`Model::chain_runs`]); a constraint on one body copies them.
    pub dof_chain_runs: Vec<(usize, usize)>,
    /// Start of each dof's runs in `dof_chain_runs` (nv + 1 entries).
    pub dof_chain_run_start: Vec<usize>,
    /// Per dof: the body it moves (the body of its joint).
    pub dof_body: Vec<usize>,
    /// Per dof: its joint.
    pub dof_joint: Vec<usize>,
    /// Rotor inertia added to the mass-matrix diagonal.
    pub dof_armature: Vec<f64>,
    /// Viscous damping coefficient (N·m·s/rad or N·s/m).
    pub dof_damping: Vec<f64>,
}

impl Model {
    /// Computes the derived collision data (`geom_rbound`, `geom_local_mat`, `collision_pairs`)
    /// from the geoms,
    /// bodies and excludes, with MuJoCo's filters: contype/conaffinity bitmasks, no pairs
    /// within one rigid body (bodies welded without joints count as one), no parent–child pairs
    /// unless the parent is the world, and the `<contact><exclude>` list.
    pub fn finalize_collisions(&mut self) {
        self.geom_rbound = self
            .geoms
            .iter()
            .map(|g| match g.kind {
                GeomKind::Plane => f64::INFINITY,
                GeomKind::Sphere => g.size.x,
                GeomKind::Capsule => g.size.x + g.size.y,
                GeomKind::Cylinder => (g.size.x * g.size.x + g.size.y * g.size.y).sqrt(),
                GeomKind::Ellipsoid => g.size.max_element(),
                GeomKind::Box => g.size.length(),
            })
            .collect();
        self.geom_local_mat = self
            .geoms
            .iter()
            .map(|g| DMat3::from_quat(g.quat))
            .collect();
        // weld[b]: the nearest body at or above b that has joints (0 = welded to the world).
        let mut weld = vec![0usize; self.bodies.len()];
        for b in 1..self.bodies.len() {
            weld[b] = if self.bodies[b].joint_num > 0 {
                b
            } else {
                weld[self.bodies[b].parent]
            };
        }
        let mut pairs = Vec::new();
        for i in 0..self.geoms.len() {
            for j in i + 1..self.geoms.len() {
                let (gi, gj) = (&self.geoms[i], &self.geoms[j]);
                if (gi.contype & gj.conaffinity) == 0 && (gj.contype & gi.conaffinity) == 0 {
                    continue;
                }
                let (wi, wj) = (weld[gi.body], weld[gj.body]);
                if wi == wj {
                    continue;
                }
                let parent_i = weld[self.bodies[wi].parent];
                let parent_j = weld[self.bodies[wj].parent];
                if wi != 0 && wj != 0 && (parent_i == wj || parent_j == wi) {
                    continue;
                }
                let key = (gi.body.min(gj.body), gi.body.max(gj.body));
                if self.contact_excludes.contains(&key) {
                    continue;
                }
                if gi.kind == GeomKind::Plane && gj.kind == GeomKind::Plane {
                    continue;
                }
                let (a, b) = if gi.kind.order() <= gj.kind.order() {
                    (i, j)
                } else {
                    (j, i)
                };
                pairs.push(CollisionPair {
                    geom1: a,
                    geom2: b,
                    friction: gi.friction[0].max(gj.friction[0]),
                    condim: gi.condim.max(gj.condim),
                });
            }
        }
        self.collision_pairs = pairs;
    }

    /// Fills `dof_ancestors`/`dof_ancestor_start` and the chain runs from `dof_parent`.
    pub fn finalize_dofs(&mut self) {
        self.dof_ancestors.clear();
        self.dof_ancestor_start.clear();
        for k in 0..self.nv {
            self.dof_ancestor_start.push(self.dof_ancestors.len());
            let mut d = self.dof_parent[k];
            while let Some(i) = d {
                self.dof_ancestors.push(i);
                d = self.dof_parent[i];
            }
        }
        self.dof_ancestor_start.push(self.dof_ancestors.len());
        self.dof_chain_runs.clear();
        self.dof_chain_run_start.clear();
        let mut chain = Vec::new();
        for k in 0..self.nv {
            self.dof_chain_run_start.push(self.dof_chain_runs.len());
            chain.clear();
            chain.extend(self.chain(k));
            push_runs(&chain, &mut self.dof_chain_runs);
        }
        self.dof_chain_run_start.push(self.dof_chain_runs.len());
    }

    /// Dof `k` and its ancestors, descending: the dofs that move `k`'s body, leaf to root.
    pub fn chain(&self, k: usize) -> impl Iterator<Item = usize> + '_ {
        std::iter::once(k).chain(self.ancestors(k).iter().copied())
    }

    /// Dof `k` and its ancestors as runs `[lo, hi)` of consecutive dofs, highest first.
    pub fn chain_runs(&self, k: usize) -> &[(usize, usize)] {
        &self.dof_chain_runs[self.dof_chain_run_start[k]..self.dof_chain_run_start[k + 1]]
    }

    /// Ancestors of dof `k`, nearest first.
    #[inline]
    pub fn ancestors(&self, k: usize) -> &[usize] {
        &self.dof_ancestors[self.dof_ancestor_start[k]..self.dof_ancestor_start[k + 1]]
    }

    /// Number of bodies, the world included.
    pub fn nbody(&self) -> usize {
        self.bodies.len()
    }

    /// Number of actuators (length of the control vector, MuJoCo's `nu`).
    pub fn nu(&self) -> usize {
        self.actuators.len()
    }

    /// Index of the first body named `name`.
    pub fn body_id(&self, name: &str) -> Option<usize> {
        self.bodies.iter().position(|b| b.name == name)
    }

    /// Index of the first joint named `name`.
    pub fn joint_id(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Total mass of all bodies (kg).
    pub fn total_mass(&self) -> f64 {
        self.bodies.iter().map(|b| b.mass).sum()
    }

    /// Whether dof `ancestor` lies on the path from dof `dof` to its root (itself included).
    pub fn dof_is_ancestor(&self, ancestor: usize, dof: usize) -> bool {
        let mut d = Some(dof);
        while let Some(i) = d {
            if i == ancestor {
                return true;
            }
            if i < ancestor {
                return false;
            }
            d = self.dof_parent[i];
        }
        false
    }
}
