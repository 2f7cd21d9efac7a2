//! One env's mutable state and all the scratch its computations need, sized once.

use crate::actuation::ServoState;
use crate::collision::Contact;
use crate::constraint::ConstraintRows;
use crate::model::{JointKind, Model};
use crate::spatial::{RigidInertia, SpatialInertia, SpatialVec};
use glam::{DMat3, DQuat, DVec3};

/// Mutable state of one env and the workspace of its computations. Created by [`Data::new`];
/// every array has its final size, so a step allocates nothing. What a step carries from one
/// step to the next is [`crate::State`]'s part ([`Data::load_state`], [`Data::save_state`],
/// [`Data::reset`]); a field added here that a step reads before writing it gets a line in the
/// list in `crate::state`, which generates those.
#[derive(Clone, Debug)]
pub struct Data {
    /// Simulation time (s).
    pub time: f64,
    /// Generalized positions, MuJoCo's `qpos` layout.
    pub q: Vec<f64>,
    /// Generalized velocities, MuJoCo's `qvel` layout.
    pub qd: Vec<f64>,
    /// Generalized accelerations from the last forward-dynamics call.
    pub qacc: Vec<f64>,
    /// Applied generalized force (MuJoCo's `qfrc_applied`).
    pub qfrc_applied: Vec<f64>,
    /// Actuator controls.
    pub ctrl: Vec<f64>,

    // --- kinematics (world frame) ---
    /// Body frame origins (m).
    pub xpos: Vec<DVec3>,
    /// Body orientations.
    pub xquat: Vec<DQuat>,
    /// Body rotation matrices (columns = body axes in world).
    pub xmat: Vec<DMat3>,
    /// Body COM positions (m).
    pub xipos: Vec<DVec3>,
    /// Body inertias at the world origin.
    pub cinert: Vec<RigidInertia>,
    /// Joint anchors in world coordinates (m), per joint.
    pub xanchor: Vec<DVec3>,
    /// Joint axes in world coordinates (unit), per joint.
    pub xaxis: Vec<DVec3>,
    /// Motion subspace column `S_i` of each dof (world Plücker coordinates).
    pub cdof: Vec<SpatialVec>,
    /// Sum of the inertias of the bodies that move with each dof (`I_i` of the dof tree); zero
    /// for the massless links inside multi-dof joints, which kinematics never writes.
    pub dof_inertia: Vec<RigidInertia>,

    // --- velocities ---
    /// Spatial velocity of the dof-tree link after dof `i`.
    pub cvel: Vec<SpatialVec>,
    /// `Ṡ_i` such that the velocity-product acceleration of dof `i` is `c_i = Ṡ_i q̇_i`.
    pub cdof_dot: Vec<SpatialVec>,

    // --- dynamics ---
    /// Joint-space mass matrix (row-major nv×nv; armature included). Only entries of dof pairs
    /// in an ancestor relation are non-zero.
    pub qm: Vec<f64>,
    /// The off-diagonal entries of `qm` on the tree's pattern in the ancestor-compact layout of
    /// `qld` (row k: `M_ki` for the ancestors i of k, nearest first), which the factorisation
    /// starts from.
    pub qm_tree: Vec<f64>,
    /// The diagonal of `M` (armature included). With `qm_tree` it is all of `M`: a step writes
    /// only these two ([`crate::crba::mass_matrix_tree`]); `qm` is filled by
    /// [`crate::crba::mass_matrix`].
    pub qm_diag: Vec<f64>,
    /// `L` (strictly lower part, tree-sparse, in the ancestor-compact layout of
    /// [`crate::crba::factor_entry`]) and `D` of `M = Lᵀ D L`.
    pub qld: Vec<f64>,
    /// `D` of `M = Lᵀ D L` (nv).
    pub qld_diag: Vec<f64>,
    /// Bias force `C(q, q̇) = RNEA(q, q̇, 0)`, gravity included (MuJoCo's `qfrc_bias`).
    pub qfrc_bias: Vec<f64>,
    /// Spring and damper forces (MuJoCo's `qfrc_passive`).
    pub qfrc_passive: Vec<f64>,
    /// Actuator forces in joint space (explicit part).
    pub qfrc_actuator: Vec<f64>,
    /// Per-actuator servo terms of the current step.
    pub servo: ServoState,
    /// Per-dof coefficient of the implicit servo damping `g² (kp h + kv)`.
    pub actuator_implicit: Vec<f64>,
    /// Diagonal added to M in the velocity update of a step.
    pub implicit_diag: Vec<f64>,
    /// Scratch of the servo Newton solve in a step ([`crate::servo_solve`]; nv each):
    /// right-hand side r, iterate v, residual M̂ v − r (M̂ q̇ after `step::velocity_system`),
    /// gradient, direction d, M̂ d; and the
    /// line search's knees and curvature changes (capacity 2 nu).
    pub servo_rhs: Vec<f64>,
    /// Servo solve: the iterate v (nv).
    pub servo_v: Vec<f64>,
    /// Servo solve: the residual M̂ v − r (nv).
    pub servo_residual: Vec<f64>,
    /// Servo solve: the gradient (nv).
    pub servo_grad: Vec<f64>,
    /// Servo solve: the direction d (nv).
    pub servo_dir: Vec<f64>,
    /// Servo solve: M̂ d (nv).
    pub servo_hd: Vec<f64>,
    /// Servo line search: (step length, curvature change) at each knee (capacity 2 nu).
    pub servo_knees: Vec<(f64, f64)>,
    /// Per actuator: whether its implicit damping `h D_a` is in the factored Hessian in `qld`
    /// (a bounded servo inside its bounds at the velocity of the last factorisation).
    pub servo_in_factor: Vec<bool>,
    /// Newton iterations of the last step's servo solve (a diagnostic).
    pub servo_newton_iterations: usize,
    /// Positions at the start of the current step (restored if the step goes bad).
    pub q_prev: Vec<f64>,

    // --- scratch for RNEA and ABA (Featherstone's names) ---
    /// RNEA: link accelerations and forces.
    pub rnea_acc: Vec<SpatialVec>,
    /// RNEA: link forces (spatial), per dof.
    pub rnea_force: Vec<SpatialVec>,
    /// ABA: articulated inertias `I_A`, bias forces `p_A`, `U = I_A S`, `D = Sᵀ U + armature`,
    /// `u = τ − Sᵀ p_A`, velocity-product accelerations `c`.
    pub aba_ia: Vec<SpatialInertia>,
    /// CRBA: composite inertias `I^c_i`.
    pub composite_inertia: Vec<RigidInertia>,
    /// ABA: bias forces `p_A`, per dof.
    pub aba_pa: Vec<SpatialVec>,
    /// ABA: `U = I_A S`, per dof.
    pub aba_u_vec: Vec<SpatialVec>,
    /// ABA: `D = Sᵀ U + armature`, per dof.
    pub aba_d: Vec<f64>,
    /// ABA: `u = τ − Sᵀ p_A`, per dof.
    pub aba_u: Vec<f64>,
    /// ABA: velocity-product accelerations `c`, per dof.
    pub aba_c: Vec<SpatialVec>,
    /// Generic nv-sized scratch.
    pub scratch_nv: Vec<f64>,

    // --- collision and constraints ---
    /// World poses of the geoms.
    pub geom_xpos: Vec<DVec3>,
    /// World orientations of the geoms (rotation matrices).
    pub geom_xmat: Vec<DMat3>,
    /// Per dof: the link velocities at the unconstrained next velocity `v*` (spatial, world
    /// frame at the origin, like `cvel`), for the collision look-ahead.
    pub cvel_next: Vec<SpatialVec>,
    /// Per geom: an upper bound of the speed of its points this step (m/s), at the current
    /// velocity and at `v*`, for the speculative contact margin.
    pub geom_speed: Vec<f64>,
    /// Contacts of the current step (capacity `max_contacts`, never grown).
    pub contacts: Vec<Contact>,
    /// Contacts found beyond capacity in the last step (the deepest were kept).
    pub contacts_dropped: usize,
    /// Constraint rows of the current step; see [`crate::constraint`].
    pub efc: ConstraintRows,

    /// Number of times this env's state went non-finite or ran away.
    pub bad_state_count: u64,
    /// Set when the state is non-finite or ran away; cleared by a reset.
    pub bad_state: bool,
}

impl Data {
    /// A state at the model's reference configuration `qpos0`, at rest.
    pub fn new(model: &Model) -> Self {
        let nb = model.nbody();
        let nv = model.nv;
        let nj = model.joints.len();
        Data {
            time: 0.0,
            q: model.qpos0.clone(),
            qd: vec![0.0; nv],
            qacc: vec![0.0; nv],
            qfrc_applied: vec![0.0; nv],
            ctrl: vec![0.0; model.nu()],
            xpos: vec![DVec3::ZERO; nb],
            xquat: vec![DQuat::IDENTITY; nb],
            xmat: vec![DMat3::IDENTITY; nb],
            xipos: vec![DVec3::ZERO; nb],
            cinert: vec![RigidInertia::ZERO; nb],
            xanchor: vec![DVec3::ZERO; nj],
            xaxis: vec![DVec3::Z; nj],
            cdof: vec![SpatialVec::ZERO; nv],
            dof_inertia: vec![RigidInertia::ZERO; nv],
            cvel: vec![SpatialVec::ZERO; nv],
            cdof_dot: vec![SpatialVec::ZERO; nv],
            qm: vec![0.0; nv * nv],
            qm_tree: vec![0.0; model.dof_ancestors.len()],
            qm_diag: vec![0.0; nv],
            qld: vec![0.0; model.dof_ancestors.len()],
            qld_diag: vec![0.0; nv],
            qfrc_bias: vec![0.0; nv],
            qfrc_passive: vec![0.0; nv],
            qfrc_actuator: vec![0.0; nv],
            servo: ServoState::new(model.nu()),
            actuator_implicit: vec![0.0; nv],
            implicit_diag: vec![0.0; nv],
            servo_rhs: vec![0.0; nv],
            servo_v: vec![0.0; nv],
            servo_grad: vec![0.0; nv],
            servo_dir: vec![0.0; nv],
            servo_residual: vec![0.0; nv],
            servo_hd: vec![0.0; nv],
            servo_knees: Vec::with_capacity(2 * model.nu()),
            servo_in_factor: vec![false; model.nu()],
            servo_newton_iterations: 0,
            q_prev: model.qpos0.clone(),
            rnea_acc: vec![SpatialVec::ZERO; nv],
            rnea_force: vec![SpatialVec::ZERO; nv],
            aba_ia: vec![SpatialInertia::ZERO; nv],
            composite_inertia: vec![RigidInertia::ZERO; nv],
            aba_pa: vec![SpatialVec::ZERO; nv],
            aba_u_vec: vec![SpatialVec::ZERO; nv],
            aba_d: vec![0.0; nv],
            aba_u: vec![0.0; nv],
            aba_c: vec![SpatialVec::ZERO; nv],
            scratch_nv: vec![0.0; nv],
            geom_xpos: vec![DVec3::ZERO; model.geoms.len()],
            geom_xmat: vec![DMat3::IDENTITY; model.geoms.len()],
            cvel_next: vec![SpatialVec::ZERO; nv],
            geom_speed: vec![0.0; model.geoms.len()],
            contacts: Vec::with_capacity(model.opt.solver.max_contacts),
            contacts_dropped: 0,
            efc: ConstraintRows::new(model),
            bad_state_count: 0,
            bad_state: false,
        }
    }

    /// Sets `q` and `q̇`, checking lengths. Quaternions are used as given (normalised later).
    pub fn set_state(&mut self, q: &[f64], qd: &[f64]) -> Result<(), String> {
        if q.len() != self.q.len() {
            return Err(format!(
                "q has {} values, the model has nq = {}",
                q.len(),
                self.q.len()
            ));
        }
        if qd.len() != self.qd.len() {
            return Err(format!(
                "qd has {} values, the model has nv = {}",
                qd.len(),
                self.qd.len()
            ));
        }
        self.q.copy_from_slice(q);
        self.qd.copy_from_slice(qd);
        Ok(())
    }
}

/// Reads the unit quaternion stored at `q[adr..adr + 4]` as w,x,y,z; a zero quaternion reads as
/// identity.
#[inline]
pub fn quat_from_q(q: &[f64], adr: usize) -> DQuat {
    let raw = DQuat::from_xyzw(q[adr + 1], q[adr + 2], q[adr + 3], q[adr]);
    let n = raw.length();
    if n > 0.0 && n.is_finite() {
        raw / n
    } else {
        DQuat::IDENTITY
    }
}

/// Writes `quat` into `q[adr..adr + 4]` as w,x,y,z.
#[inline]
pub fn quat_to_q(quat: DQuat, q: &mut [f64], adr: usize) {
    q[adr] = quat.w;
    q[adr + 1] = quat.x;
    q[adr + 2] = quat.y;
    q[adr + 3] = quat.z;
}

/// Number of quaternion-carrying joints (free or ball), for callers that normalise states.
pub fn quaternion_joints(model: &Model) -> impl Iterator<Item = usize> + '_ {
    model.joints.iter().filter_map(|j| match j.kind {
        JointKind::Free => Some(j.qpos_adr + 3),
        JointKind::Ball => Some(j.qpos_adr),
        _ => None,
    })
}
