//! The unconstrained velocity of a step with torque-limited PD servos: Newton's method with an
//! exact line search on the convex, piecewise-quadratic objective of [`crate::actuation`].
//!
//! `v*` minimises
//! ```text
//! Φ(v) = ½ vᵀ M̂ v − rᵀ v + h Σ_servos ψ_a(v_a),    ∇Φ(v) = M̂ v − r − h f(v),
//! ```
//! with `M̂ = M + diag(implicit_diag)` and `f_a(v) = clamp(E_a − D_a v, lo_a, hi_a)`. Each
//! Newton step solves `H d = −∇Φ` with `H = M̂ + h diag(D_a of the servos inside their
//! bounds)`. Along the step, `φ(α) = Φ(v + α d)` is a 1-D convex piecewise quadratic whose
//! derivative
//! ```text
//! φ′(α) = dᵀ(M̂ v − r) + α dᵀM̂d − h Σ_a d_a f_a(v_a + α d_a)
//! ```
//! is piecewise linear and nondecreasing, with a knee wherever a servo enters or leaves its
//! bounds; the line search walks those knees in order and returns the exact root of `φ′`
//! (no objective evaluations; `M̂ d = −∇Φ − h Σ D_a d_a e_a` over the servos in `H`, from the
//! Newton system itself, which also updates `M̂ v − r` incrementally, so the iterations need
//! no product with `M̂`). The iteration stops when a full step keeps every servo on
//! its piece (then `v*` is exact: Φ is quadratic there) or the Newton decrement is negligible.

use crate::actuation::{servo_force, servo_potential, servo_unsaturated};
use crate::crba;
use crate::data::Data;
use crate::model::Model;

/// Relative Newton decrement below which the servo solve stops.
const NEWTON_TOLERANCE: f64 = 1e-10;

/// Largest number of Newton iterations.
const MAX_NEWTON_ITERATIONS: usize = 12;

/// `v*` into `data.efc.unconstrained_velocity` and the Hessian at `v*` factored in `data.qld`, given
/// `data.implicit_diag`, the right-hand side `r` in `data.servo_rhs` and `M̂ q̇` in
/// `data.servo_residual` (all from `crate::step::velocity_system`). Starts from the old
/// velocity `data.qd`. Returns false if a matrix is not positive definite.
pub fn solve_bounded_servos(model: &Model, data: &mut Data, h: f64) -> bool {
    let nv = model.nv;
    let mut v = std::mem::take(&mut data.servo_v);
    let mut y = std::mem::take(&mut data.servo_residual);
    let mut g = std::mem::take(&mut data.servo_grad);
    let mut d = std::mem::take(&mut data.servo_dir);
    let mut hd = std::mem::take(&mut data.servo_hd);
    v.copy_from_slice(&data.qd);
    // y = M̂ v − r, kept up to date along the iterations; M̂ q̇ comes from `velocity_system`.
    for i in 0..nv {
        y[i] -= data.servo_rhs[i];
    }
    let mut ok = true;
    data.servo_newton_iterations = 0;
    for iteration in 0..MAX_NEWTON_ITERATIONS {
        data.servo_newton_iterations += 1;
        if !refresh_hessian(model, data, h, &v, iteration == 0) {
            ok = false;
            break;
        }
        gradient(model, data, h, &v, &y, &mut g);
        for i in 0..nv {
            d[i] = -g[i];
        }
        crba::solve_with_factor(model, &data.qld, &data.qld_diag, &mut d);
        // Slope φ′(0) = ∇Φᵀ d = −λ², λ the Newton decrement.
        let slope: f64 = d.iter().zip(&g).map(|(a, b)| a * b).sum();
        let scale = 1.0 + objective(model, data, h, &v, &y).abs();
        if slope.is_nan() || -slope <= NEWTON_TOLERANCE * scale {
            // Converged: the factor in data.qld is the Hessian at v.
            break;
        }
        // M̂ d = H d − h Σ_in D_a d_a e_a = −g − h Σ_in D_a d_a e_a (H: the factored Hessian,
        // "in": the servos it holds), without a product with M̂.
        for i in 0..nv {
            hd[i] = -g[i];
        }
        for (a, act) in model.actuators.iter().enumerate() {
            if data.servo_in_factor[a] {
                let dof = model.joints[act.joint].dof_adr;
                hd[dof] -= h * data.servo.damping[a] * d[dof];
            }
        }
        let curvature: f64 = d.iter().zip(&hd).map(|(a, b)| a * b).sum();
        let alpha = exact_step(model, data, h, &v, &d, slope, curvature);
        let mut same_set = true;
        for (k, act) in model.actuators.iter().enumerate() {
            if data.servo.clamped_servo[k] {
                let dof = model.joints[act.joint].dof_adr;
                let after = v[dof] + alpha * d[dof];
                same_set &= servo_unsaturated(&data.servo, k, v[dof])
                    == servo_unsaturated(&data.servo, k, after);
            }
        }
        for i in 0..nv {
            v[i] += alpha * d[i];
            y[i] += alpha * hd[i];
        }
        if same_set && (alpha - 1.0).abs() <= 1e-12 {
            break;
        }
    }
    // M̃ for the constraint solve: the Hessian at the final velocity (nothing to do when the
    // last step kept every servo on its side).
    ok = ok && refresh_hessian(model, data, h, &v, false);
    data.efc.unconstrained_velocity.copy_from_slice(&v);
    data.servo_v = v;
    data.servo_residual = y;
    data.servo_grad = g;
    data.servo_dir = d;
    data.servo_hd = hd;
    ok
}

/// More bounded servos changing sides than this since the last factorisation: refactor
/// rather than update (an update costs about 1/50 of a factorisation on the humanoid).
const MAX_RANK_ONE_UPDATES: usize = 16;

/// Makes the factor in `data.qld` the Hessian at `v`. On the first Newton iteration of a step
/// (`fresh`) it is factored from scratch ([`factor_hessian`]); later, the Hessian differs from
/// the factored one only in the diagonal entries `h D_a` of the servos that entered or left
/// their bounds, so each of those is a rank-one update of the factor
/// ([`crba::update_diagonal`]), with a refactorisation if there are many or an update fails.
fn refresh_hessian(model: &Model, data: &mut Data, h: f64, v: &[f64], fresh: bool) -> bool {
    if fresh {
        return factor_hessian(model, data, h, v);
    }
    let mut changes = 0;
    for (a, act) in model.actuators.iter().enumerate() {
        let dof = model.joints[act.joint].dof_adr;
        let inside = servo_unsaturated(&data.servo, a, v[dof]);
        if !data.servo.clamped_servo[a] || inside == data.servo_in_factor[a] {
            continue;
        }
        changes += 1;
        if changes > MAX_RANK_ONE_UPDATES {
            // The factorisation starts from M̂ again, so the updates so far do not matter.
            return factor_hessian(model, data, h, v);
        }
        let sigma = h * data.servo.damping[a] * if inside { 1.0 } else { -1.0 };
        if !crba::update_diagonal(model, &mut data.qld, &mut data.qld_diag, dof, sigma) {
            return factor_hessian(model, data, h, v);
        }
        data.servo_in_factor[a] = inside;
    }
    true
}

/// Factors `H = M + implicit_diag + h diag(D of the bounded servos unsaturated at v)` into
/// `data.qld`, and records which servos it holds in `data.servo_in_factor`.
fn factor_hessian(model: &Model, data: &mut Data, h: f64, v: &[f64]) -> bool {
    let mut extra = std::mem::take(&mut data.scratch_nv);
    extra.copy_from_slice(&data.implicit_diag);
    for (a, act) in model.actuators.iter().enumerate() {
        let dof = model.joints[act.joint].dof_adr;
        let inside = data.servo.clamped_servo[a] && servo_unsaturated(&data.servo, a, v[dof]);
        data.servo_in_factor[a] = inside;
        if inside {
            extra[dof] += h * data.servo.damping[a];
        }
    }
    let ok = crba::factor_mass_matrix_plus_diagonal(model, data, &extra);
    data.scratch_nv = extra;
    ok
}

/// `out = M̂ x` (the tests' reference for Φ; the solve itself needs no product with M̂).
#[cfg(test)]
fn mat_vec(model: &Model, data: &Data, x: &[f64], out: &mut [f64]) {
    crba::mass_matrix_times(model, &data.qm_diag, &data.qm_tree, x, out);
    for ((o, d), xi) in out.iter_mut().zip(&data.implicit_diag).zip(x) {
        *o += d * xi;
    }
}

/// `∇Φ(v) = y − h f(v)` with `y = M̂ v − r`.
fn gradient(model: &Model, data: &Data, h: f64, v: &[f64], y: &[f64], g: &mut [f64]) {
    g.copy_from_slice(y);
    for (a, act) in model.actuators.iter().enumerate() {
        if data.servo.clamped_servo[a] {
            let dof = model.joints[act.joint].dof_adr;
            g[dof] -= h * servo_force(&data.servo, a, v[dof]);
        }
    }
}

/// `Φ(v) = ½ vᵀ M̂ v − rᵀ v + h Σ ψ(v_a)`, from `y = M̂ v − r`.
fn objective(model: &Model, data: &Data, h: f64, v: &[f64], y: &[f64]) -> f64 {
    // ½ vᵀM̂v − rᵀv = ½ vᵀ(y + r) − rᵀv = ½ vᵀ(y − r).
    let mut phi: f64 = v
        .iter()
        .zip(y)
        .zip(&data.servo_rhs)
        .map(|((vi, yi), ri)| 0.5 * vi * (yi - ri))
        .sum();
    for (a, act) in model.actuators.iter().enumerate() {
        if data.servo.clamped_servo[a] {
            let dof = model.joints[act.joint].dof_adr;
            phi += h * servo_potential(&data.servo, a, v[dof]);
        }
    }
    phi
}

/// The exact minimiser α ≥ 0 of `φ(α) = Φ(v + α d)`, given `φ′(0) = slope < 0` and
/// `curvature = dᵀM̂d > 0`: walks the knees of the piecewise-linear `φ′` in increasing α.
///
/// Servo a's force along the step is `F(α) = E − D (v_a + α d_a)`, linear in α, so it crosses
/// each finite bound at most once; crossing into `[lo, hi]` adds `h D d_a²` to φ″, crossing
/// out removes it.
fn exact_step(
    model: &Model,
    data: &mut Data,
    h: f64,
    v: &[f64],
    d: &[f64],
    slope: f64,
    curvature: f64,
) -> f64 {
    let s = &data.servo;
    let mut knees = std::mem::take(&mut data.servo_knees);
    knees.clear();
    // φ″ just after α = 0.
    let mut second = curvature;
    for (a, act) in model.actuators.iter().enumerate() {
        let dof = model.joints[act.joint].dof_adr;
        if !s.clamped_servo[a] || d[dof] == 0.0 {
            continue;
        }
        let free = s.explicit[a] - s.damping[a] * v[dof];
        let rate = s.damping[a] * d[dof];
        let weight = h * s.damping[a] * d[dof] * d[dof];
        // F(0⁺) inside the bounds (a force on a bound moving inwards counts as inside).
        let inside = (free < s.hi[a] || (free == s.hi[a] && rate > 0.0))
            && (free > s.lo[a] || (free == s.lo[a] && rate < 0.0));
        if inside {
            second += weight;
        }
        // F(α) = bound ⇔ α = (free − bound) / rate; F decreases when rate > 0, so it enters
        // through hi and leaves through lo, and the other way round when rate < 0.
        for (bound, enters) in [(s.hi[a], rate > 0.0), (s.lo[a], rate < 0.0)] {
            let alpha = (free - bound) / rate;
            if alpha.is_finite() && alpha > 0.0 {
                knees.push((alpha, if enters { weight } else { -weight }));
            }
        }
    }
    // Visit the knees in increasing α by selection (the root usually comes after a few of
    // them, so sorting them all would cost more).
    let mut from = 0.0;
    let mut dphi = slope;
    let mut result = None;
    while !knees.is_empty() {
        let next = first_smallest_knee(&knees);
        let (knee, change) = knees.swap_remove(next);
        let root = from - dphi / second;
        if root <= knee {
            result = Some(root);
            break;
        }
        dphi += second * (knee - from);
        from = knee;
        // Rounding can only leave a tiny negative remainder; M̂'s part keeps φ″ > 0.
        second = (second + change).max(curvature);
    }
    data.servo_knees = knees;
    // Past the last knee φ″ ≥ dᵀM̂d > 0, so the root lies there if not before.
    result.unwrap_or(from - dphi / second).max(0.0)
}

/// Index of the first knee with the smallest α. Every α here is finite and > 0, so a plain `<`
/// orders them as `f64::total_cmp` would, at a fraction of its cost (this scan runs once per
/// knee passed, on every Newton iteration of every step).
#[inline]
fn first_smallest_knee(knees: &[(f64, f64)]) -> usize {
    let mut best = 0;
    for (k, knee) in knees.iter().enumerate().skip(1) {
        if knee.0 < knees[best].0 {
            best = k;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::actuation::ControlMode;

    /// Three-link arm with torque-limited servos, far from its targets so that some saturate.
    fn arm() -> (Model, Data) {
        let xml = r#"<mujoco><option timestep="0.01"/>
          <worldbody><body><joint name="a" type="hinge" axis="0 1 0"/>
            <geom type="capsule" fromto="0 0 0 0.5 0 0" size="0.05" mass="2"/>
            <body pos="0.5 0 0"><joint name="b" type="hinge" axis="0 1 0"/>
              <geom type="capsule" fromto="0 0 0 0.5 0 0" size="0.05" mass="1"/>
              <body pos="0.5 0 0"><joint name="c" type="hinge" axis="0 0 1"/>
                <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.04" mass="0.5"/>
              </body></body></body></worldbody>
          <actuator>
            <position joint="a" kp="400" kv="10" forcerange="-20 20"/>
            <position joint="b" kp="300" kv="5" forcerange="-5 5"/>
            <position joint="c" kp="200" kv="2" forcerange="-1 1"/>
          </actuator></mujoco>"#;
        let model = crate::mjcf::load_str(xml, "arm.xml", None).expect("arm model");
        let data = Data::new(&model);
        (model, data)
    }

    #[test]
    fn newton_solution_minimises_the_servo_objective() {
        let (model, mut data) = arm();
        let h = model.opt.timestep;
        for (case, (q, qd, ctrl)) in [
            ([0.3, -0.5, 0.2], [1.0, -2.0, 3.0], [1.5, -1.0, 0.8]),
            ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.01, 0.0, -0.01]),
            ([1.0, 1.0, -1.0], [-5.0, 4.0, 10.0], [-1.0, 1.5, 1.0]),
        ]
        .into_iter()
        .enumerate()
        {
            data.q.copy_from_slice(&q);
            data.qd.copy_from_slice(&qd);
            data.ctrl.copy_from_slice(&ctrl);
            crate::step::dynamics_and_actuation(&model, &mut data, ControlMode::Native, h);
            crate::step::velocity_system(&model, &mut data, h);
            assert!(solve_bounded_servos(&model, &mut data, h));
            let v = data.efc.unconstrained_velocity.clone();
            let phi = |data: &Data, x: &[f64]| {
                let mut y = vec![0.0; 3];
                mat_vec(&model, data, x, &mut y);
                for i in 0..3 {
                    y[i] -= data.servo_rhs[i];
                }
                objective(&model, data, h, x, &y)
            };
            let best = phi(&data, &v);
            for i in 0..3 {
                for eps in [1e-3, -1e-3, 1e-6, -1e-6] {
                    let mut x = v.clone();
                    x[i] += eps;
                    assert!(
                        phi(&data, &x) >= best - 1e-12,
                        "case {case}: Φ decreases along dof {i} by {eps}"
                    );
                }
            }
            assert!(data.servo_newton_iterations <= MAX_NEWTON_ITERATIONS);
        }
    }
}
