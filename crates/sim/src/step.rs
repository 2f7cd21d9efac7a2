//! One physics step of semi-implicit Euler with implicit damping, springs and PD gains, and a
//! velocity-level constraint solve.
//!
//! 1. kinematics, velocities, passive forces, M (CRBA), C (RNEA), actuator forces;
//! 2. unconstrained velocity `v*` from `M̃ v* = M q̇ + h (τ_applied + τ_spring + τ_actuator − C)`
//!    with `M̃ = M + h diag(b + h k + D_act)` (b damping, k hinge/slide stiffness, D_act servo),
//!    which treats damping, joint springs and servo gains implicitly (MuJoCo's Euler does the
//!    same for damping only; `ImplicitTerms::Damping` reproduces that scheme, with k = 0 and
//!    the servo's kp explicit); servos with torque limits by a Newton solve
//!    ([`crate::servo_solve`]);
//! 3. collision detection and constraint impulses ([`crate::constraint`]): q̇⁺ = v* + M̃⁻¹ Jᵀ λ
//!    (contacts, limits, friction loss, servo torque limits);
//! 4. q⁺ = q ⊕ h q̇⁺ ([`crate::integrate`]), then q⁺ ← q⁺ ⊕ h w with the penetration-recovery
//!    pseudo-velocity w (which never enters q̇, so recovery adds no energy);
//! 5. health check: a non-finite or runaway state (|q̇| > 1e3 or |q| > 1e4) restores the
//!    pre-step positions with zero velocity, sets `bad_state` and counts it; it never panics.

use crate::actuation::{compute_actuation, ControlMode};
use crate::constraint::Constraints;
use crate::data::Data;
use crate::model::{ImplicitTerms, JointKind, Model};
use crate::{collision, constraint, crba, forward, integrate, rnea, servo_solve};

/// Largest |q̇| (rad/s or m/s) before a state counts as runaway.
pub const RUNAWAY_VELOCITY: f64 = 1e3;
/// Largest |q| (m or rad) before a state counts as runaway.
pub const RUNAWAY_POSITION: f64 = 1e4;

/// Advances one env by `model.opt.timestep` with controls `ctrl` (length nu; extra values are
/// ignored, missing ones read as 0). Constraints (contacts, limits, friction loss) are solved
/// with [`Constraints::Solved`] and left out with [`Constraints::Ignored`].
pub fn step(
    model: &Model,
    data: &mut Data,
    ctrl: &[f64],
    mode: ControlMode,
    constraints: Constraints,
) {
    let h = model.opt.timestep;
    let nv = model.nv;
    if !state_is_healthy(data) {
        // A state that arrives broken (set from outside) is flagged, never stepped.
        data.bad_state = true;
        data.bad_state_count += 1;
        data.qd.fill(0.0);
        return;
    }
    data.q_prev.copy_from_slice(&data.q);
    for (i, c) in data.ctrl.iter_mut().enumerate() {
        *c = ctrl.get(i).copied().unwrap_or(0.0);
    }

    dynamics_and_actuation(model, data, mode, h);

    if !unconstrained_velocity(model, data, h) {
        mark_bad(data);
        return;
    }

    match constraints {
        Constraints::Solved => collision::detect_contacts(model, data),
        Constraints::Ignored => data.contacts.clear(),
    }
    constraint::solve_constraints(model, data, h, constraints);

    for i in 0..nv {
        let v = data.efc.constrained_velocity[i];
        data.qacc[i] = (v - data.qd[i]) / h;
        data.qd[i] = v;
    }
    integrate::integrate_positions(model, data, h);
    if data.efc.has_pseudo_velocity {
        integrate::apply_position_correction(model, data, h);
    }
    data.time += h;

    let healthy = data
        .q
        .iter()
        .all(|v| v.is_finite() && v.abs() < RUNAWAY_POSITION)
        && data
            .qd
            .iter()
            .all(|v| v.is_finite() && v.abs() < RUNAWAY_VELOCITY);
    if !healthy {
        mark_bad(data);
    }
}

/// Stage 1 of a step: kinematics, velocities, passive forces, `M` (CRBA), `C` (RNEA) and the
/// actuator terms for controls `data.ctrl`.
pub(crate) fn dynamics_and_actuation(model: &Model, data: &mut Data, mode: ControlMode, h: f64) {
    forward::position_velocity(model, data);
    crba::mass_matrix_tree(model, data);
    rnea::compute_bias(model, data);
    compute_actuation(model, data, mode, h);
}

/// Finite, and within the runaway bounds.
fn state_is_healthy(data: &Data) -> bool {
    data.q
        .iter()
        .all(|v| v.is_finite() && v.abs() < RUNAWAY_POSITION)
        && data
            .qd
            .iter()
            .all(|v| v.is_finite() && v.abs() < RUNAWAY_VELOCITY)
}

/// The unconstrained new velocity `v*` into `data.efc.unconstrained_velocity`, and `M̃` (the Hessian at `v*`)
/// factored in `data.qld`.
///
/// Without bounded servos this is one linear solve:
/// ```text
/// M̂ v* = r,   M̂ = M + h diag(b + h k + D_unbounded),
/// r = M q̇ + h (τ_applied + τ_spring + τ_actuator − C)
/// ```
/// With bounded servos, `v*` minimises `Φ(v) = ½ vᵀ M̂ v − rᵀ v + h Σ ψ(v_d)` (see
/// [`crate::actuation`]), by Newton's method ([`crate::servo_solve`]). Returns false if a
/// matrix is not positive definite.
pub(crate) fn unconstrained_velocity(model: &Model, data: &mut Data, h: f64) -> bool {
    velocity_system(model, data, h);
    let any_bounded = data.servo.clamped_servo.iter().any(|c| *c);
    if any_bounded {
        return servo_solve::solve_bounded_servos(model, data, h);
    }
    let diag = std::mem::take(&mut data.implicit_diag);
    let ok = crba::factor_mass_matrix_plus_diagonal(model, data, &diag);
    data.implicit_diag = diag;
    if !ok {
        return false;
    }
    data.efc
        .unconstrained_velocity
        .copy_from_slice(&data.servo_rhs);
    crba::solve_with_factor(
        model,
        &data.qld,
        &data.qld_diag,
        &mut data.efc.unconstrained_velocity,
    );
    true
}

/// The linear part of the velocity update: `M̂ − M` in `data.implicit_diag`, `r` in
/// `data.servo_rhs` and `M̂ q̇` in `data.servo_residual` (see [`unconstrained_velocity`]).
pub(crate) fn velocity_system(model: &Model, data: &mut Data, h: f64) {
    let nv = model.nv;
    for i in 0..nv {
        data.implicit_diag[i] = h * (model.dof_damping[i] + data.actuator_implicit[i]);
    }
    if model.opt.implicit == ImplicitTerms::DampingAndStiffness {
        for joint in &model.joints {
            if matches!(joint.kind, JointKind::Hinge | JointKind::Slide) {
                data.implicit_diag[joint.dof_adr] += h * h * joint.stiffness;
            }
        }
    }
    // M q̇ first (armature added here), into the M̂ q̇ it becomes below.
    let mut m_qd_all = std::mem::take(&mut data.servo_residual);
    rnea::generalized_momentum(model, data, &mut m_qd_all);
    data.servo_residual = m_qd_all;
    for i in 0..nv {
        let m_qd = data.servo_residual[i] + model.dof_armature[i] * data.qd[i];
        // M̂ q̇, where the servo Newton solve starts (it saves that solve a product with M̂).
        data.servo_residual[i] = m_qd + data.implicit_diag[i] * data.qd[i];
        // qfrc_passive holds −b q̇ explicitly; add it back since damping is implicit here.
        let tau = data.qfrc_applied[i]
            + data.qfrc_passive[i]
            + model.dof_damping[i] * data.qd[i]
            + data.qfrc_actuator[i]
            - data.qfrc_bias[i];
        data.servo_rhs[i] = m_qd + h * tau;
    }
}

/// Restores the pre-step positions at rest and flags the env.
fn mark_bad(data: &mut Data) {
    data.q.copy_from_slice(&data.q_prev);
    data.qd.fill(0.0);
    data.qacc.fill(0.0);
    data.bad_state = true;
    data.bad_state_count += 1;
}
