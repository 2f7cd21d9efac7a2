//! Composite-rigid-body algorithm for the joint-space mass matrix, and its tree-sparse
//! `Lᵀ D L` factorisation (Featherstone, RBDA §6.2 and §6.5).
//!
//!   I^c_i = I_i + Σ_{children k} I^c_k
//!   M_ii = S_iᵀ I^c_i S_i + armature_i
//!   M_ij = M_ji = S_jᵀ (I^c_i S_i)   for every ancestor j of i
//! In world coordinates no transform is needed between links.

use crate::data::Data;
use crate::model::Model;
use wide::f64x4;

/// Fills `data.qm` (full symmetric nv×nv, armature included), and `data.qm_diag` and
/// `data.qm_tree` as [`mass_matrix_tree`] does. Needs kinematics.
///
/// Only the tree's pattern is written (each dof with itself and its ancestors, both
/// triangles); the other entries of `data.qm` are zero from [`Data::new`] and stay so.
pub fn mass_matrix(model: &Model, data: &mut Data) {
    mass_matrix_tree(model, data);
    let nv = model.nv;
    for i in 0..nv {
        data.qm[i * nv + i] = data.qm_diag[i];
        let start = model.dof_ancestor_start[i];
        let ancestors = model.ancestors(i);
        for (&j, &mij) in ancestors.iter().zip(&data.qm_tree[start..]) {
            data.qm[i * nv + j] = mij;
            data.qm[j * nv + i] = mij;
        }
    }
}

/// `M` on the tree's pattern only, what a step needs: the diagonal (armature included) in
/// `data.qm_diag`, each dof's entries with its ancestors in `data.qm_tree`. Needs kinematics.
pub fn mass_matrix_tree(model: &Model, data: &mut Data) {
    let nv = model.nv;
    // Composite inertias, accumulated leaf to root.
    let ic = &mut data.composite_inertia;
    ic.copy_from_slice(&data.dof_inertia);
    for i in (0..nv).rev() {
        if let Some(p) = model.dof_parent[i] {
            let child = ic[i];
            ic[p] += child;
        }
    }
    for i in 0..nv {
        let f = ic[i].mul_motion(&data.cdof[i]);
        data.qm_diag[i] = data.cdof[i].dot(&f) + model.dof_armature[i];
        let start = model.dof_ancestor_start[i];
        let ancestors = model.ancestors(i);
        let tree = &mut data.qm_tree[start..start + ancestors.len()];
        for (&j, t) in ancestors.iter().zip(tree) {
            *t = data.cdof[j].dot(&f);
        }
    }
}

/// `out = M x` from the diagonal and tree entries of [`mass_matrix_tree`] (`data.qm_diag`,
/// `data.qm_tree`): each entry `M_ij` (i an ancestor of j or j of i) read once for both
/// triangles.
pub fn mass_matrix_times(model: &Model, diag: &[f64], tree: &[f64], x: &[f64], out: &mut [f64]) {
    for ((o, d), xi) in out.iter_mut().zip(diag).zip(x) {
        *o = d * xi;
    }
    for i in 0..model.nv {
        let start = model.dof_ancestor_start[i];
        let ancestors = model.ancestors(i);
        let mut acc = out[i];
        for (&j, &mij) in ancestors.iter().zip(&tree[start..]) {
            acc += mij * x[j];
            out[j] += mij * x[i];
        }
        out[i] = acc;
    }
}

/// Factorises `M` (`data.qm_diag` and `data.qm_tree`) as `M = Lᵀ D L` with `L` unit
/// lower-triangular and with the sparsity of the dof tree (`L_ki ≠ 0` only for ancestors `i`
/// of `k`). Result in `qld` / `qld_diag`, with
/// `L` in the ancestor-compact layout of [`factor_entry`]. Returns false if a pivot is not
/// positive (M not positive definite).
pub fn factor_mass_matrix(model: &Model, data: &mut Data) -> bool {
    load_pattern(
        model,
        &data.qm_diag,
        &data.qm_tree,
        None,
        &mut data.qld,
        &mut data.qld_diag,
    );
    factor_in_place(model, &mut data.qld, &mut data.qld_diag)
}

/// Factorises `M + diag(extra)` (e.g. the implicit damping and stiffness terms of a step).
pub fn factor_mass_matrix_plus_diagonal(model: &Model, data: &mut Data, extra: &[f64]) -> bool {
    load_pattern(
        model,
        &data.qm_diag,
        &data.qm_tree,
        Some(extra),
        &mut data.qld,
        &mut data.qld_diag,
    );
    factor_in_place(model, &mut data.qld, &mut data.qld_diag)
}

/// `L_ki` of a factor `l` in the ancestor-compact layout: row k holds one entry per ancestor
/// of k, in the order of [`Model::ancestors`] (nearest first), at
/// `l[model.dof_ancestor_start[k]..]`; 0 if i is not an ancestor of k, 1 if i = k.
pub fn factor_entry(model: &Model, l: &[f64], k: usize, i: usize) -> f64 {
    if i == k {
        return 1.0;
    }
    let start = model.dof_ancestor_start[k];
    model
        .ancestors(k)
        .iter()
        .position(|&a| a == i)
        .map_or(0.0, |j| l[start + j])
}

/// The tree pattern of the symmetric `m` (+ `extra` on the diagonal) in the compact layout:
/// the diagonal (`m_diag`) into `diag`, each dof's entries with its ancestors (`m_tree`, which
/// [`mass_matrix_tree`] writes in that layout) into `l`.
fn load_pattern(
    model: &Model,
    m_diag: &[f64],
    m_tree: &[f64],
    extra: Option<&[f64]>,
    l: &mut [f64],
    diag: &mut [f64],
) {
    for k in 0..model.nv {
        diag[k] = m_diag[k] + extra.map_or(0.0, |e| e[k]);
    }
    l.copy_from_slice(m_tree);
}

/// In-place `Lᵀ D L` factorisation of the tree-sparse matrix held as `diag` and compact rows
/// `h` (RBDA §6.5): for k = n−1 … 0, for each ancestor i of k: a = H_ki / H_kk,
/// H_ij −= a H_kj for the ancestors j of i (i included), H_ki = a. The ancestors of i are the
/// rest of k's list after i, so in the compact layout row i's update is one contiguous loop
/// over the tail of row k.
fn factor_in_place(model: &Model, h: &mut [f64], diag: &mut [f64]) -> bool {
    let nv = model.nv;
    // Row k, copied out while the rows of its ancestors change: a local copy cannot alias
    // them, so the row updates need no overlap checks (deeper chains read it in place).
    let mut copy = [0.0f64; MAX_DEPTH];
    for k in (0..nv).rev() {
        let hkk = diag[k];
        if hkk.is_nan() || hkk <= 0.0 {
            return false;
        }
        let start = model.dof_ancestor_start[k];
        let ancestors = model.ancestors(k);
        let n = ancestors.len();
        let inv_hkk = 1.0 / hkk;
        if n <= MAX_DEPTH {
            let row_k = &mut copy[..n];
            row_k.copy_from_slice(&h[start..start + n]);
            for (j, &i) in ancestors.iter().enumerate() {
                let a = row_k[j] * inv_hkk;
                let tail = &row_k[j + 1..];
                eliminate_row(model, h, diag, i, a, row_k[j], tail);
                h[start + j] = a;
            }
        } else {
            for (j, &i) in ancestors.iter().enumerate() {
                // Rows i < k are stored before row k: disjoint borrows.
                let (before, from_k) = h.split_at_mut(start);
                let row_k = &from_k[..n];
                let a = row_k[j] * inv_hkk;
                eliminate_row(model, before, diag, i, a, row_k[j], &row_k[j + 1..]);
                from_k[j] = a;
            }
        }
    }
    true
}

/// One row update of [`factor_in_place`]: `H_ii −= a H_ki` and row i (the ancestors of i,
/// compact) `−= a ·` the tail of row k after i.
#[inline(always)]
fn eliminate_row(
    model: &Model,
    h: &mut [f64],
    diag: &mut [f64],
    i: usize,
    a: f64,
    hki: f64,
    tail: &[f64],
) {
    diag[i] -= a * hki;
    let si = model.dof_ancestor_start[i];
    for (x, t) in h[si..si + tail.len()].iter_mut().zip(tail) {
        *x -= a * t;
    }
}

/// Updates the factor `(l, diag)` of a matrix `H` (compact layout) to that of
/// `H + sigma e_d e_dᵀ`, a change of one diagonal entry, in place (LDLᵀ rank-one update,
/// Gill, Golub, Murray and Saunders 1974, method C1). With `H = Σ_k D_k l_k l_kᵀ`, row k of `L`
/// holding k and its ancestors, the update visits d and then its ancestors (the only pivots
/// the change reaches), each over its own ancestors: Σ over the path of the depth, about 80
/// multiply-adds for a humanoid's foot instead of a refactorisation. Returns false (factor left
/// partly updated) if a pivot would not stay positive; then refactor.
pub fn update_diagonal(
    model: &Model,
    l: &mut [f64],
    diag: &mut [f64],
    d: usize,
    sigma: f64,
) -> bool {
    // w starts as e_d and fills only the ancestors of d; `w[j]` is w at the j-th ancestor.
    let path = model.ancestors(d);
    let mut w = [0.0f64; MAX_DEPTH];
    if path.len() > MAX_DEPTH {
        return false;
    }
    let mut alpha = sigma;
    let mut p = 1.0;
    let mut k = d;
    let mut offset = 0; // k = path[offset - 1] (or d when offset = 0)
    loop {
        let dk = diag[k];
        let new_dk = dk + alpha * p * p;
        if new_dk <= 0.0 || !new_dk.is_finite() {
            return false;
        }
        let beta = p * alpha / new_dk;
        alpha *= dk / new_dk;
        diag[k] = new_dk;
        // Row k's entries are its ancestors, which are path[offset..] (nearest first).
        let start = model.dof_ancestor_start[k];
        let row = &mut l[start..start + (path.len() - offset)];
        for (lki, wi) in row.iter_mut().zip(&mut w[offset..path.len()]) {
            *wi -= p * *lki;
            *lki += beta * *wi;
        }
        if offset == path.len() {
            return true;
        }
        k = path[offset];
        p = w[offset];
        offset += 1;
        if p == 0.0 {
            // Nothing reaches k; the rest of w is zero too (it only fills from the path).
            if w[offset..path.len()].iter().all(|x| *x == 0.0) {
                return true;
            }
        }
    }
}

/// Deepest dof path [`update_diagonal`] handles without refactoring.
const MAX_DEPTH: usize = 64;

/// Solves `M x = b` in place with the factors of [`factor_mass_matrix`].
pub fn solve_mass_matrix(model: &Model, data: &Data, x: &mut [f64]) {
    solve_with_factor(model, &data.qld, &data.qld_diag, x);
}

/// Solves `Lᵀ D L x = b` in place, given `L` (compact layout, see [`factor_entry`]) and `D`.
pub fn solve_with_factor(model: &Model, l: &[f64], d: &[f64], x: &mut [f64]) {
    let nv = model.nv;
    // Lᵀ z = b, leaves to root.
    for k in (0..nv).rev() {
        eliminate_toward_root(model, l, x, k);
    }
    for k in 0..nv {
        x[k] /= d[k];
    }
    solve_l_in_place(model, l, x);
}

/// `x ← L⁻ᵀ x` for up to four vectors side by side (`x[i]` holds entry i of each, as a
/// constraint block's rows, see [`crate::constraint::ConstraintRows::rows`]), each zero outside
/// `dofs`, a set of dofs closed under taking ancestors (e.g. the dofs that move a body) listed
/// from leaves to root (descending). The results are zero outside `dofs` as well, so only the
/// entries of `dofs` are read and written (the others may hold anything). Each step
/// `x_i −= L_ki x_k` is one four-lane operation: per lane the same operations in the same
/// order as one vector at a time, so the same results.
pub fn solve_lt_on_chain_lanes(model: &Model, l: &[f64], x: &mut [f64x4], dofs: &[usize]) {
    for &k in dofs {
        let xk = x[k];
        if xk.to_array() == [0.0; 4] {
            // Sparse right-hand sides skip whole branches here.
            continue;
        }
        let (ancestors, row) = factor_row(model, l, k);
        for (&i, &li) in ancestors.iter().zip(row) {
            x[i] -= f64x4::splat(li) * xk;
        }
    }
}

/// Row k of `L` (compact) with the ancestors it belongs to.
#[inline]
fn factor_row<'a>(model: &'a Model, l: &'a [f64], k: usize) -> (&'a [usize], &'a [f64]) {
    let ancestors = model.ancestors(k);
    let start = model.dof_ancestor_start[k];
    (ancestors, &l[start..start + ancestors.len()])
}

/// One step of `Lᵀ z = b` (leaves to root): `x_i −= L_ki x_k` for the ancestors i of k.
#[inline]
fn eliminate_toward_root(model: &Model, l: &[f64], x: &mut [f64], k: usize) {
    let xk = x[k];
    if xk == 0.0 {
        // Sparse right-hand sides skip whole branches here.
        return;
    }
    let (ancestors, row) = factor_row(model, l, k);
    for (&i, li) in ancestors.iter().zip(row) {
        x[i] -= li * xk;
    }
}

/// `x ← L⁻¹ x` (root to leaves), the last stage of [`solve_with_factor`].
pub fn solve_l_in_place(model: &Model, l: &[f64], x: &mut [f64]) {
    let nv = model.nv;
    for k in 0..nv {
        let (ancestors, row) = factor_row(model, l, k);
        let mut acc = x[k];
        for (&i, li) in ancestors.iter().zip(row) {
            acc -= li * x[i];
        }
        x[k] = acc;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rank-one updates of diagonal entries agree with refactoring the changed matrix: the
    /// humanoid's M plus a diagonal at a random pose, entries raised and lowered on leaves,
    /// inner dofs and the root, one after another.
    #[test]
    fn diagonal_updates_match_refactorisation() {
        let model = crate::test_humanoid();
        let mut data = Data::new(&model);
        let mut s = 0x2545_F491_4F6C_DD1Du64;
        let mut uniform = || {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            (s % 10_000) as f64 / 10_000.0 - 0.5
        };
        for (q, q0) in data.q.iter_mut().zip(&model.qpos0) {
            *q = q0 + 0.6 * uniform();
        }
        crate::forward::position_velocity(&model, &mut data);
        mass_matrix(&model, &mut data);
        let mut extra: Vec<f64> = (0..model.nv)
            .map(|_| 0.05 + 0.1 * uniform().abs())
            .collect();
        assert!(factor_mass_matrix_plus_diagonal(&model, &mut data, &extra));
        let changes = [
            (33, 0.2),
            (20, -0.04),
            (8, 0.5),
            (33, -0.15),
            (0, 0.3),
            (15, 1e-3),
        ];
        for (dof, sigma) in changes {
            assert!(update_diagonal(
                &model,
                &mut data.qld,
                &mut data.qld_diag,
                dof,
                sigma
            ));
            extra[dof] += sigma;
            let mut fresh = Data::new(&model);
            fresh.qm_diag.copy_from_slice(&data.qm_diag);
            fresh.qm_tree.copy_from_slice(&data.qm_tree);
            assert!(factor_mass_matrix_plus_diagonal(&model, &mut fresh, &extra));
            for k in 0..model.nv {
                let (a, b) = (data.qld_diag[k], fresh.qld_diag[k]);
                assert!(
                    (a - b).abs() <= 1e-11 * b.abs(),
                    "D[{k}] {a} vs {b} after dof {dof}"
                );
            }
            for (i, (a, b)) in data.qld.iter().zip(&fresh.qld).enumerate() {
                assert!(
                    (a - b).abs() <= 1e-10 * (1.0 + b.abs()),
                    "L entry {i}: {a} vs {b}"
                );
            }
        }
    }

    /// The tree product `M x`, and `M q̇` as the generalized momentum of the step, agree with
    /// the dense matrix of [`mass_matrix`].
    #[test]
    fn tree_product_and_momentum_match_dense_mass_matrix() {
        let model = crate::test_humanoid();
        let mut data = Data::new(&model);
        let nv = model.nv;
        for (k, q) in data.q.iter_mut().enumerate() {
            *q = model.qpos0[k] + 0.3 * ((k * 7 % 11) as f64 / 11.0 - 0.5);
        }
        crate::kinematics::forward_kinematics(&model, &mut data);
        mass_matrix(&model, &mut data);
        let x: Vec<f64> = (0..nv).map(|k| ((k * 5 % 13) as f64 - 6.0) / 7.0).collect();
        let mut tree = vec![0.0; nv];
        mass_matrix_times(&model, &data.qm_diag, &data.qm_tree, &x, &mut tree);
        data.qd.copy_from_slice(&x);
        crate::velocity::compute_velocities(&model, &mut data);
        let mut momentum = vec![0.0; nv];
        crate::rnea::generalized_momentum(&model, &mut data, &mut momentum);
        for i in 0..nv {
            let dense: f64 = (0..nv).map(|j| data.qm[i * nv + j] * x[j]).sum();
            let with_armature = momentum[i] + model.dof_armature[i] * x[i];
            for (what, got) in [("tree", tree[i]), ("momentum", with_armature)] {
                assert!(
                    (got - dense).abs() <= 1e-12 * (1.0 + dense.abs()),
                    "(M x)[{i}]: {what} {got} vs dense {dense}"
                );
            }
        }
    }

    /// A chain deeper than `MAX_DEPTH` takes the factorisation's in-place path; its solves
    /// still invert M (M x recovered from the product).
    #[test]
    fn deep_chain_factor_solves_the_mass_matrix() {
        let depth = MAX_DEPTH + 6;
        let mut xml = String::from("<mujoco><worldbody>");
        for i in 0..depth {
            let axis = ["1 0 0", "0 1 0", "0 0 1"][i % 3];
            xml += &format!(
                "<body pos=\"0 0 -0.1\"><joint type=\"hinge\" axis=\"{axis}\"/>\
                 <geom type=\"capsule\" fromto=\"0 0 0 0 0 -0.1\" size=\"0.02\"/>"
            );
        }
        xml += &"</body>".repeat(depth);
        xml += "</worldbody></mujoco>";
        let model = crate::mjcf::load_str(&xml, "deep.xml", None).expect("deep chain");
        assert_eq!(model.nv, depth);
        let mut data = Data::new(&model);
        for (k, q) in data.q.iter_mut().enumerate() {
            *q = 0.3 * ((k as f64) * 0.7).sin();
        }
        crate::forward::position_velocity(&model, &mut data);
        mass_matrix(&model, &mut data);
        assert!(factor_mass_matrix(&model, &mut data));
        let nv = model.nv;
        let x: Vec<f64> = (0..nv).map(|k| ((k as f64) * 1.3).cos()).collect();
        let mut b: Vec<f64> = (0..nv)
            .map(|i| (0..nv).map(|j| data.qm[i * nv + j] * x[j]).sum())
            .collect();
        solve_mass_matrix(&model, &data, &mut b);
        for k in 0..nv {
            assert!(
                (b[k] - x[k]).abs() <= 1e-6,
                "x[{k}] = {} recovered as {}",
                x[k],
                b[k]
            );
        }
    }
}
