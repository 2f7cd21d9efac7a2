//! Composite-rigid-body algorithm for the joint-space mass matrix, and its tree-sparse
//! `Lᵀ D L` factorisation (Featherstone, RBDA §6.2 and §6.5).
//!
//!   I^c_i = I_i + Σ_{children k} I^c_k
//!   M_ii = S_iᵀ I^c_i S_i + armature_i
//!   M_ij = M_ji = S_jᵀ (I^c_i S_i)   for every ancestor j of i
//! In world coordinates no transform is needed between links.

use crate::data::Data;
use crate::model::Model;
use crate::vecops;

/// Fills `data.qm` (full symmetric nv×nv, armature included). Needs kinematics.
///
/// Only the tree's pattern is written (each dof with itself and its ancestors, both
/// triangles); the other entries of `data.qm` are zero from [`Data::new`] and stay so.
pub fn mass_matrix(model: &Model, data: &mut Data) {
    let nv = model.nv;
    // Composite inertias, accumulated leaf to root in the scratch of ABA (free here).
    let ic = &mut data.aba_ia;
    ic.copy_from_slice(&data.dof_inertia);
    for i in (0..nv).rev() {
        if let Some(p) = model.dof_parent[i] {
            let child = ic[i];
            ic[p] += child;
        }
    }
    for i in 0..nv {
        let f = ic[i].mul_motion(&data.cdof[i]);
        data.qm[i * nv + i] = data.cdof[i].dot(&f) + model.dof_armature[i];
        for &j in model.ancestors(i) {
            let mij = data.cdof[j].dot(&f);
            data.qm[i * nv + j] = mij;
            data.qm[j * nv + i] = mij;
        }
    }
}

/// Factorises `data.qm` as `M = Lᵀ D L` with `L` unit lower-triangular and with the sparsity of
/// the dof tree (`L_ki ≠ 0` only for ancestors `i` of `k`). Result in `qld` / `qld_diag`.
/// Returns false if a pivot is not positive (M not positive definite).
pub fn factor_mass_matrix(model: &Model, data: &mut Data) -> bool {
    copy_lower_pattern(model, &data.qm, &mut data.qld);
    factor_in_place(model, &mut data.qld, &mut data.qld_diag)
}

/// Copies the lower triangle of the tree pattern (each dof's diagonal and its ancestors) of
/// `src` into `dst`, the only entries [`factor_in_place`] and the solves read or write; the
/// rest of `dst` stays as it is (zero in `Data::qld`).
fn copy_lower_pattern(model: &Model, src: &[f64], dst: &mut [f64]) {
    let nv = model.nv;
    for k in 0..nv {
        let row = k * nv;
        dst[row + k] = src[row + k];
        for &(lo, hi) in model.ancestor_runs(k) {
            dst[row + lo..row + hi].copy_from_slice(&src[row + lo..row + hi]);
        }
    }
}

/// Factorises `M + diag(extra)` (e.g. the implicit damping and stiffness terms of a step).
pub fn factor_mass_matrix_plus_diagonal(model: &Model, data: &mut Data, extra: &[f64]) -> bool {
    let nv = model.nv;
    copy_lower_pattern(model, &data.qm, &mut data.qld);
    for i in 0..nv {
        data.qld[i * nv + i] += extra[i];
    }
    factor_in_place(model, &mut data.qld, &mut data.qld_diag)
}

/// In-place `Lᵀ D L` factorisation of the symmetric tree-sparse matrix `h` (RBDA §6.5):
/// for k = n−1 … 0, for each ancestor i of k: a = H_ki / H_kk, H_ij −= a H_kj for the
/// ancestors j of i (i included), H_ki = a. The ancestors of i (i included) are the rest of
/// k's list, so with the list as runs of consecutive dofs the inner loop is contiguous.
fn factor_in_place(model: &Model, h: &mut [f64], diag: &mut [f64]) -> bool {
    let nv = model.nv;
    for k in (0..nv).rev() {
        let hkk = h[k * nv + k];
        if hkk.is_nan() || hkk <= 0.0 {
            return false;
        }
        let runs = model.ancestor_runs(k);
        // Rows i < k above, row k below: disjoint borrows.
        let (above, below) = h.split_at_mut(k * nv);
        let row_k = &mut below[..nv];
        for (ri, &(lo, hi)) in runs.iter().enumerate() {
            for i in (lo..hi).rev() {
                let a = row_k[i] / hkk;
                let row_i = &mut above[i * nv..(i + 1) * nv];
                for (x, y) in row_i[lo..=i].iter_mut().zip(&row_k[lo..=i]) {
                    *x -= a * y;
                }
                for &(lo2, hi2) in &runs[ri + 1..] {
                    for (x, y) in row_i[lo2..hi2].iter_mut().zip(&row_k[lo2..hi2]) {
                        *x -= a * y;
                    }
                }
                row_k[i] = a;
            }
        }
    }
    for k in 0..nv {
        diag[k] = h[k * nv + k];
    }
    true
}

/// Solves `M x = b` in place with the factors of [`factor_mass_matrix`].
pub fn solve_mass_matrix(model: &Model, data: &Data, x: &mut [f64]) {
    solve_with_factor(model, &data.qld, &data.qld_diag, x);
}

/// Solves `Lᵀ D L x = b` in place, given `L` (tree-sparse, row-major nv×nv) and `D`.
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

/// `x ← L⁻ᵀ x` for each of the `rows.len() / nv` vectors `x` stored back to back in `rows`
/// (e.g. a constraint block's rows), all zero outside `dofs`, a set of dofs closed under
/// taking ancestors (e.g. the dofs that move a body) listed from leaves to root (descending).
/// The results are zero outside `dofs` as well, so only those entries are touched; the
/// vectors share each row of `L` while it is in cache.
pub fn solve_lt_on_chain_rows(model: &Model, l: &[f64], rows: &mut [f64], dofs: &[usize]) {
    let nv = model.nv;
    if rows.len() == 3 * nv {
        // A frictional contact's three rows in one pass over each ancestor run.
        for &k in dofs {
            eliminate_three_toward_root(model, l, rows, k);
        }
        return;
    }
    for &k in dofs {
        for x in rows.chunks_exact_mut(nv) {
            eliminate_toward_root(model, l, x, k);
        }
    }
}

/// [`eliminate_toward_root`] on three vectors back to back in `rows` at once (the same
/// operations on each, so the same results).
#[inline]
fn eliminate_three_toward_root(model: &Model, l: &[f64], rows: &mut [f64], k: usize) {
    let nv = model.nv;
    let (a, rest) = rows.split_at_mut(nv);
    let (b, c) = rest.split_at_mut(nv);
    let (ak, bk, ck) = (a[k], b[k], c[k]);
    if ak == 0.0 && bk == 0.0 && ck == 0.0 {
        return;
    }
    let row = &l[k * nv..(k + 1) * nv];
    for &(lo, hi) in model.ancestor_runs(k) {
        let abc = a[lo..hi].iter_mut().zip(&mut b[lo..hi]).zip(&mut c[lo..hi]);
        for (((ai, bi), ci), li) in abc.zip(&row[lo..hi]) {
            *ai -= li * ak;
            *bi -= li * bk;
            *ci -= li * ck;
        }
    }
}

/// One step of `Lᵀ z = b` (leaves to root): `x_i −= L_ki x_k` for the ancestors i of k.
#[inline]
fn eliminate_toward_root(model: &Model, l: &[f64], x: &mut [f64], k: usize) {
    let xk = x[k];
    if xk == 0.0 {
        // Sparse right-hand sides skip whole branches here.
        return;
    }
    let nv = model.nv;
    let row = &l[k * nv..(k + 1) * nv];
    for &(lo, hi) in model.ancestor_runs(k) {
        for (xi, li) in x[lo..hi].iter_mut().zip(&row[lo..hi]) {
            *xi -= li * xk;
        }
    }
}

/// `x ← L⁻¹ x` (root to leaves), the last stage of [`solve_with_factor`].
pub fn solve_l_in_place(model: &Model, l: &[f64], x: &mut [f64]) {
    let nv = model.nv;
    for k in 0..nv {
        let row = &l[k * nv..(k + 1) * nv];
        let mut acc = x[k];
        for &(lo, hi) in model.ancestor_runs(k) {
            acc -= vecops::dot(&row[lo..hi], &x[lo..hi]);
        }
        x[k] = acc;
    }
}
