//! Articulated-body algorithm: O(n) forward dynamics (Featherstone, RBDA §7.3) on the dof tree,
//! in world Plücker coordinates (so every `X_up` is the identity).
//!
//! Pass 1 (root → leaves):  c_i = Ṡ_i q̇_i,  I^A_i = I_i,  p^A_i = v_i ×* (I_i v_i)
//! Pass 2 (leaves → root):  U_i = I^A_i S_i,  D_i = S_iᵀ U_i + armature_i,  u_i = τ_i − S_iᵀ p^A_i
//!                          I^a = I^A_i − U_i U_iᵀ / D_i,  p^a = p^A_i + I^a c_i + U_i u_i / D_i
//!                          I^A_parent += I^a,  p^A_parent += p^a
//! Pass 3 (root → leaves):  a' = a_parent + c_i,  q̈_i = (u_i − U_iᵀ a') / D_i,  a_i = a' + S_i q̈_i
//! with a_root = −g.

use crate::data::Data;
use crate::model::Model;
use crate::spatial::SpatialVec;

/// Solves `M q̈ = tau − C(q, q̇)` for `data.qacc` with generalized force `tau` (gravity and
/// velocity products included through the recursion). Needs kinematics and velocities.
pub fn forward_dynamics(model: &Model, data: &mut Data, tau: &[f64]) {
    let nv = model.nv;
    for i in 0..nv {
        let v = data.cvel[i];
        let inertia = data.dof_inertia[i].to_spatial();
        data.aba_c[i] = data.cdof_dot[i] * data.qd[i];
        data.aba_ia[i] = inertia;
        data.aba_pa[i] = v.cross_force(&inertia.mul_motion(&v));
    }
    for i in (0..nv).rev() {
        let s = data.cdof[i];
        let ia = data.aba_ia[i];
        let u_vec = ia.mul_motion(&s);
        let d = s.dot(&u_vec) + model.dof_armature[i];
        let u = tau[i] - s.dot(&data.aba_pa[i]);
        data.aba_u_vec[i] = u_vec;
        data.aba_d[i] = d;
        data.aba_u[i] = u;
        if let Some(p) = model.dof_parent[i] {
            let inv_d = 1.0 / d;
            let ia_reduced = ia.sub_outer(&u_vec, inv_d);
            let pa = data.aba_pa[i] + ia_reduced.mul_motion(&data.aba_c[i]) + u_vec * (u * inv_d);
            data.aba_ia[p] += ia_reduced;
            data.aba_pa[p] += pa;
        }
    }
    let gravity_acc = SpatialVec::new(glam::DVec3::ZERO, -model.opt.gravity);
    for i in 0..nv {
        let parent_acc = match model.dof_parent[i] {
            Some(p) => data.rnea_acc[p],
            None => gravity_acc,
        };
        let a = parent_acc + data.aba_c[i];
        let qdd = (data.aba_u[i] - data.aba_u_vec[i].dot(&a)) / data.aba_d[i];
        data.qacc[i] = qdd;
        data.rnea_acc[i] = a + data.cdof[i] * qdd;
    }
}
