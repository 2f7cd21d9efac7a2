//! BVH writer: a clip on a `sim::Model` as a Biovision Hierarchy file.
//!
//! * HIERARCHY: one joint per model body (the world excluded; a synthetic `world` root only when
//!   several bodies hang from the world), nested as `Model.bodies` parents. `OFFSET` is the
//!   body's rest offset in its parent, `C⁻¹·pos` (metres, Y up). Leaves get an `End Site` at the
//!   body's centre of mass (or 5 cm along the incoming bone when the COM is at the origin), so
//!   that every bone has a length in Blender.
//! * Channels: the root has `Xposition Yposition Zposition Xrotation Zrotation Yrotation`; every
//!   other joint `Xrotation Zrotation Yrotation`, plus `Xposition Yposition Zposition` first when
//!   its translation in the parent changes during the clip (joints away from the body origin,
//!   slide joints). Position channels give the full translation in the parent (they replace
//!   `OFFSET`, Blender's convention).
//! * Rotations: the body's local rotation relative to its parent, `r = C⁻¹·(R_parent⁻¹·R_body)·C`,
//!   as intrinsic Euler angles in degrees in the listed order, `r = Rx(a)·Rz(b)·Ry(c)`. With
//!   `C⁻¹` mapping MuJoCo's y to −z and z to y, a MuJoCo hinge triple about x, y, z
//!   (`Rx(α)·Ry(β)·Rz(γ)`) is exactly `Rx(α)·Rz(−β)·Ry(γ)`: one channel per hinge. Angles are
//!   made continuous from frame to frame (the equivalent triple `(a+π, π−b, c+π)` and 2π shifts
//!   are chosen nearest the previous frame).
//! * Axes: BVH is Y up; every value is converted with `C⁻¹: (x, y, z)_mujoco ↦ (x, z, −y)_bvh`
//!   (the inverse of [`crate::axes::y_up_to_z_up_vec`]); lengths in metres (read back with
//!   scale 1.0). MOTION has `Frames: T` and `Frame Time: 1/fps`.

use super::{ExportError, ExportTree};
use crate::clip::Clip;
use glam::{DQuat, DVec3, EulerRot};
use sim::Model;
use std::f64::consts::{PI, TAU};
use std::fmt::Write as _;
use std::path::Path;

/// Writes `clip` on `model` as a BVH file (see the module docs).
pub fn write_clip(model: &Model, clip: &Clip, path: &Path) -> Result<(), ExportError> {
    let text = to_bvh_string(model, clip)?;
    std::fs::write(path, text).map_err(|e| ExportError::file(path, e))
}

/// The BVH text of `clip` on `model` (see the module docs).
pub fn to_bvh_string(model: &Model, clip: &Clip) -> Result<String, ExportError> {
    let tree = ExportTree::new(model, clip)?;
    let n = tree.len();
    let children = tree.children();
    // A joint gets position channels when it is the root or its translation varies.
    let translated: Vec<bool> = (0..n)
        .map(|j| {
            let t0 = tree.frames[0][j].0;
            j == 0 || tree.frames.iter().any(|f| (f[j].0 - t0).length() > 1e-12)
        })
        .collect();
    let offset = |j: usize| -> DVec3 {
        match tree.bodies[j] {
            Some(b) => crate::axes::z_up_to_y_up_vec(model.bodies[b].pos),
            None => DVec3::ZERO,
        }
    };

    let mut s = String::with_capacity(64 * n + 16 * tree.frames.len() * n * 6);
    s.push_str("HIERARCHY\n");
    // Depth-first, iteratively: (joint, depth, opened?).
    let mut stack: Vec<(usize, usize, bool)> = vec![(0, 0, false)];
    let mut order = Vec::with_capacity(n);
    while let Some((j, depth, opened)) = stack.pop() {
        let pad = "  ".repeat(depth);
        if opened {
            if children[j].is_empty() {
                let e = end_site(model, &tree, j);
                let _ = writeln!(
                    s,
                    "{pad}  End Site\n{pad}  {{\n{pad}    OFFSET {}\n{pad}  }}",
                    vec3(e)
                );
            }
            let _ = writeln!(s, "{pad}}}");
            continue;
        }
        order.push(j);
        let kw = if j == 0 { "ROOT" } else { "JOINT" };
        let _ = writeln!(s, "{pad}{kw} {}\n{pad}{{", tree.names[j]);
        let _ = writeln!(s, "{pad}  OFFSET {}", vec3(offset(j)));
        if translated[j] {
            let _ = writeln!(
                s,
                "{pad}  CHANNELS 6 Xposition Yposition Zposition Xrotation Zrotation Yrotation"
            );
        } else {
            let _ = writeln!(s, "{pad}  CHANNELS 3 Xrotation Zrotation Yrotation");
        }
        stack.push((j, depth, true));
        for &c in children[j].iter().rev() {
            stack.push((c, depth + 1, false));
        }
    }
    let _ = writeln!(
        s,
        "MOTION\nFrames: {}\nFrame Time: {:.10}",
        tree.frames.len(),
        1.0 / clip.fps
    );
    let mut prev: Vec<Option<[f64; 3]>> = vec![None; n];
    let mut row = Vec::with_capacity(6 * n);
    for f in &tree.frames {
        row.clear();
        for &j in &order {
            let (t, r) = f[j];
            if translated[j] {
                row.extend([t.x, t.y, t.z]);
            }
            let e = continuous_euler(r, prev[j]);
            prev[j] = Some(e);
            row.extend(e.map(f64::to_degrees));
        }
        let line: Vec<String> = row.iter().map(|v| format!("{v:.9}")).collect();
        s.push_str(&line.join(" "));
        s.push('\n');
    }
    Ok(s)
}

/// End site of leaf joint `j` in its frame (metres, Y up): the body's COM, else 5 cm along the
/// bone from the parent, else 5 cm up.
fn end_site(model: &Model, tree: &ExportTree, j: usize) -> DVec3 {
    let Some(b) = tree.bodies[j] else {
        return DVec3::new(0.0, 0.05, 0.0);
    };
    let com = crate::axes::z_up_to_y_up_vec(model.bodies[b].com);
    if com.length() > 1e-3 {
        return com;
    }
    let bone = crate::axes::z_up_to_y_up_vec(model.bodies[b].pos);
    if bone.length() > 1e-6 {
        // In the joint's rest frame (its rotation at frame 0 relative to the parent).
        let r = tree.frames[0][j].1;
        return r.inverse() * bone.normalize() * 0.05;
    }
    DVec3::new(0.0, 0.05, 0.0)
}

fn vec3(v: DVec3) -> String {
    format!("{:.9} {:.9} {:.9}", v.x, v.y, v.z)
}

/// Euler angles `(a, b, c)` (radians) with `r = Rx(a)·Rz(b)·Ry(c)`, chosen nearest `prev`: among
/// the two equivalent triples `(a, b, c)` and `(a+π, π−b, c+π)`, each angle shifted by a
/// multiple of 2π towards `prev`, the one with the smallest squared distance.
pub fn continuous_euler(r: DQuat, prev: Option<[f64; 3]>) -> [f64; 3] {
    let (a, b, c) = r.normalize().to_euler(EulerRot::XZY);
    let Some(p) = prev else {
        return [a, b, c];
    };
    let near = |x: f64, to: f64| x + TAU * ((to - x) / TAU).round();
    let cands = [[a, b, c], [a + PI, PI - b, c + PI]].map(|e| {
        let e = [near(e[0], p[0]), near(e[1], p[1]), near(e[2], p[2])];
        let d: f64 = (0..3).map(|k| (e[k] - p[k]).powi(2)).sum();
        (e, d)
    });
    if cands[1].1 < cands[0].1 {
        cands[1].0
    } else {
        cands[0].0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn euler_quat(e: [f64; 3]) -> DQuat {
        DQuat::from_rotation_x(e[0]) * DQuat::from_rotation_z(e[1]) * DQuat::from_rotation_y(e[2])
    }

    #[test]
    fn euler_order_and_the_equivalent_triple() {
        let e = [0.3, -1.1, 2.4];
        let q = euler_quat(e);
        let back = continuous_euler(q, None);
        assert!(euler_quat(back).dot(q).abs() > 1.0 - 1e-14, "{back:?}");
        let alt = [e[0] + PI, PI - e[1], e[2] + PI];
        assert!(euler_quat(alt).dot(q).abs() > 1.0 - 1e-14);
        // Near the previous frame's angles, the branch is continuous (no ±2π jump).
        let prev = [e[0] + TAU, e[1], e[2] - TAU];
        let c = continuous_euler(q, Some(prev));
        for k in 0..3 {
            assert!((c[k] - prev[k]).abs() < 1e-9, "{c:?} vs {prev:?}");
        }
    }
}
