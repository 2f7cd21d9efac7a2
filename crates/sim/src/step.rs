//! One physics step of semi-implicit Euler with implicit damping, springs and PD gains, and a
//! velocity-level constraint solve.
//!
//! 1. kinematics, velocities, passive forces, M (CRBA), C (RNEA), actuator forces;
//! 2. unconstrained velocity `v*` from `M̃ v* = M q̇ + h (τ_applied + τ_spring + τ_actuator − C)`
//!    with `M̃ = M + h diag(b + h k + D_act)` (b damping, k hinge/slide stiffness, D_act servo),
//!    which treats damping, joint springs and servo gains implicitly (MuJoCo's Euler does the
//!    same for damping only; `ImplicitTerms::Damping` reproduces that scheme, with k = 0 and
//!    the servo's kp explicit); servos with torque limits by a Newton solve (below);
//! 3. collision detection and constraint impulses ([`crate::constraint`]): q̇⁺ = v* + M̃⁻¹ Jᵀ λ
//!    (contacts, limits, friction loss, servo torque limits);
//! 4. q⁺ = q ⊕ h q̇⁺ ([`crate::integrate`]), then q⁺ ← q⁺ ⊕ h w with the penetration-recovery
//!    pseudo-velocity w (which never enters q̇, so recovery adds no energy);
//! 5. health check: a non-finite or runaway state (|q̇| > 1e3 or |q| > 1e4) restores the
//!    pre-step positions with zero velocity, sets `bad_state` and counts it; it never panics.

use crate::actuation::{
    compute_actuation, servo_force, servo_potential, servo_unsaturated, ControlMode,
};
use crate::data::Data;
use crate::model::{ImplicitTerms, JointKind, Model};
use crate::{collision, constraint, crba, forward, integrate, rnea};

/// Largest |q̇| (rad/s or m/s) before a state counts as runaway.
pub const RUNAWAY_VELOCITY: f64 = 1e3;
/// Largest |q| (m or rad) before a state counts as runaway.
pub const RUNAWAY_POSITION: f64 = 1e4;

/// Advances one env by `model.opt.timestep` with controls `ctrl` (length nu; extra values are
/// ignored, missing ones read as 0). Constraints (contacts, limits, friction loss) are solved
/// when `constraints` is true.
pub fn step(model: &Model, data: &mut Data, ctrl: &[f64], mode: ControlMode, constraints: bool) {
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

    forward::position_velocity(model, data);
    crba::mass_matrix(model, data);
    rnea::compute_bias(model, data);
    compute_actuation(model, data, mode, h);

    if !unconstrained_velocity(model, data, h) {
        mark_bad(data);
        return;
    }

    if constraints {
        collision::detect_contacts(model, data);
    } else {
        data.contacts.clear();
    }
    constraint::solve_constraints(model, data, h, constraints);

    for i in 0..nv {
        let v = data.efc.velocity[i];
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

/// Relative Newton decrement below which the servo solve stops.
const NEWTON_TOLERANCE: f64 = 1e-10;

/// Largest number of Newton iterations of the servo solve.
const MAX_NEWTON_ITERATIONS: usize = 12;

/// The unconstrained new velocity `v*` into `data.efc.velocity`, and `M̃` (the Hessian at `v*`)
/// factored in `data.qld`.
///
/// Without bounded servos this is one linear solve:
/// ```text
/// M̂ v* = r,   M̂ = M + h diag(b + h k + D_unbounded),
/// r = M q̇ + h (τ_applied + τ_spring + τ_actuator − C)
/// ```
/// With bounded servos, `v*` minimises `Φ(v) = ½ vᵀ M̂ v − rᵀ v + h Σ ψ(v_d)` (see
/// [`crate::actuation`]) by Newton's method: `H = M̂ + h diag(D of the unsaturated servos)`,
/// step `−H⁻¹ ∇Φ`, backtracking line search on Φ. It stops when a full step keeps the active
/// set (then `v*` is exact: Φ is quadratic on that piece). Returns false if a matrix is not
/// positive definite.
fn unconstrained_velocity(model: &Model, data: &mut Data, h: f64) -> bool {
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
    for i in 0..nv {
        let row = &data.qm[i * nv..(i + 1) * nv];
        let m_qd: f64 = row.iter().zip(&data.qd).map(|(a, b)| a * b).sum();
        // qfrc_passive holds −b q̇ explicitly; add it back since damping is implicit here.
        let tau = data.qfrc_applied[i]
            + data.qfrc_passive[i]
            + model.dof_damping[i] * data.qd[i]
            + data.qfrc_actuator[i]
            - data.qfrc_bias[i];
        data.servo_rhs[i] = m_qd + h * tau;
    }
    let any_bounded = data.servo.clamped_servo.iter().any(|c| *c);
    if !any_bounded {
        if !factor_hessian(model, data, h, None) {
            return false;
        }
        data.efc.velocity.copy_from_slice(&data.servo_rhs);
        crba::solve_with_factor(model, &data.qld, &data.qld_diag, &mut data.efc.velocity);
        return true;
    }

    // Newton from the old velocity.
    let mut v = std::mem::take(&mut data.servo_v);
    v.copy_from_slice(&data.qd);
    let mut ok = true;
    let mut factored_at_final = false;
    data.servo_newton_iterations = 0;
    for _ in 0..MAX_NEWTON_ITERATIONS {
        data.servo_newton_iterations += 1;
        if !factor_hessian(model, data, h, Some(&v)) {
            ok = false;
            factored_at_final = true;
            break;
        }
        servo_gradient(model, data, h, &v);
        for i in 0..nv {
            data.servo_dir[i] = -data.servo_grad[i];
        }
        let mut dir = std::mem::take(&mut data.servo_dir);
        crba::solve_with_factor(model, &data.qld, &data.qld_diag, &mut dir);
        let slope: f64 = dir.iter().zip(&data.servo_grad).map(|(a, b)| a * b).sum();
        if slope.is_nan() || slope >= 0.0 {
            // Converged: the factor in data.qld is the Hessian at v.
            data.servo_dir = dir;
            factored_at_final = true;
            break;
        }
        let phi0 = servo_objective(model, data, h, &v);
        // Newton decrement λ² = −∇Φᵀ d: the predicted decrease; stop when it is negligible
        // against the size of Φ (the step would change v by rounding only).
        if -slope <= NEWTON_TOLERANCE * (1.0 + phi0.abs()) {
            data.servo_dir = dir;
            factored_at_final = true;
            break;
        }
        let mut alpha = 1.0;
        for _ in 0..30 {
            for i in 0..nv {
                data.servo_trial[i] = v[i] + alpha * dir[i];
            }
            let trial = std::mem::take(&mut data.servo_trial);
            let phi = servo_objective(model, data, h, &trial);
            data.servo_trial = trial;
            if phi <= phi0 + 1e-4 * alpha * slope {
                break;
            }
            alpha *= 0.5;
        }
        data.servo_dir = dir;
        let same_set = active_set_unchanged(model, data, &v, &data.servo_trial);
        v.copy_from_slice(&data.servo_trial);
        factored_at_final = same_set;
        if alpha == 1.0 && same_set {
            break;
        }
    }
    // M̃ for the constraint solve: the Hessian at the final velocity (already factored when the
    // last step kept the active set).
    if !factored_at_final {
        ok = ok && factor_hessian(model, data, h, Some(&v));
    }
    data.efc.velocity.copy_from_slice(&v);
    data.servo_v = v;
    ok
}

/// Factors `H = M + implicit_diag + h diag(D of the bounded servos unsaturated at v)`.
fn factor_hessian(model: &Model, data: &mut Data, h: f64, v: Option<&[f64]>) -> bool {
    let mut extra = std::mem::take(&mut data.scratch_nv);
    extra.copy_from_slice(&data.implicit_diag);
    if let Some(v) = v {
        for (a, act) in model.actuators.iter().enumerate() {
            let d = model.joints[act.joint].dof_adr;
            if data.servo.clamped_servo[a] && servo_unsaturated(&data.servo, a, v[d]) {
                extra[d] += h * data.servo.damping[a];
            }
        }
    }
    let ok = crba::factor_mass_matrix_plus_diagonal(model, data, &extra);
    data.scratch_nv = extra;
    ok
}

/// `∇Φ(v) = M̂ v − r − h f(v)` into `data.servo_grad`.
fn servo_gradient(model: &Model, data: &mut Data, h: f64, v: &[f64]) {
    let nv = model.nv;
    for i in 0..nv {
        let row = &data.qm[i * nv..(i + 1) * nv];
        let mv: f64 = row.iter().zip(v).map(|(a, b)| a * b).sum();
        data.servo_grad[i] = mv + data.implicit_diag[i] * v[i] - data.servo_rhs[i];
    }
    for (a, act) in model.actuators.iter().enumerate() {
        if data.servo.clamped_servo[a] {
            let d = model.joints[act.joint].dof_adr;
            data.servo_grad[d] -= h * servo_force(&data.servo, a, v[d]);
        }
    }
}

/// `Φ(v) = ½ vᵀ M̂ v − rᵀ v + h Σ ψ(v_d)`.
fn servo_objective(model: &Model, data: &Data, h: f64, v: &[f64]) -> f64 {
    let nv = model.nv;
    let mut phi = 0.0;
    for i in 0..nv {
        let row = &data.qm[i * nv..(i + 1) * nv];
        let mv: f64 = row.iter().zip(v).map(|(a, b)| a * b).sum();
        phi += 0.5 * v[i] * (mv + data.implicit_diag[i] * v[i]) - data.servo_rhs[i] * v[i];
    }
    for (a, act) in model.actuators.iter().enumerate() {
        if data.servo.clamped_servo[a] {
            let d = model.joints[act.joint].dof_adr;
            phi += h * servo_potential(&data.servo, a, v[d]);
        }
    }
    phi
}

/// Whether every bounded servo is on the same piece (saturated or not) at `a` and `b`.
fn active_set_unchanged(model: &Model, data: &Data, a: &[f64], b: &[f64]) -> bool {
    model.actuators.iter().enumerate().all(|(k, act)| {
        let d = model.joints[act.joint].dof_adr;
        !data.servo.clamped_servo[k]
            || servo_unsaturated(&data.servo, k, a[d]) == servo_unsaturated(&data.servo, k, b[d])
    })
}

/// Restores the pre-step positions at rest and flags the env.
fn mark_bad(data: &mut Data) {
    data.q.copy_from_slice(&data.q_prev);
    data.qd.fill(0.0);
    data.qacc.fill(0.0);
    data.bad_state = true;
    data.bad_state_count += 1;
}
