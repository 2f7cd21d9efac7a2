//! Velocities of a clip at its frames: the one scheme, used by the motion library and the
//! retargeter alike.
//!
//! `qd` at frame `i` is a **central difference at the clip rate**, `h = 1/fps`, in MuJoCo's
//! `qvel` layout:
//! - free joint, linear (world frame): `v = (p_{i+1} − p_{i−1}) / 2h`;
//! - free joint angular (**body** frame) and ball joints (child frame):
//!   `ω = (log(q_i⁻¹ q_{i+1}) − log(q_i⁻¹ q_{i−1})) / 2h`, with the SO(3) log, both terms in the
//!   frame of `q_i` (second-order accurate);
//! - hinge and slide coordinates: `(θ_{i+1} − θ_{i−1}) / 2h` (hinge differences wrapped to
//!   (−π, π]).
//!
//! At the ends of a non-looping clip the difference is one-sided (forward at frame 0, backward at
//! the last frame). A looping clip wraps: frame 0's previous frame is frame `T − 2` of the
//! previous cycle (moved by the inverse [`Cycle`] transform), and the last frame's velocity is
//! frame 0's (its root velocity turned by the cycle's heading change), so velocities are
//! continuous across the loop.

use crate::clip::{Clip, JointGroup, JointLayout};
use crate::cycle::Cycle;
use crate::quat::{log, rotate_z, wrap_angle};
use glam::DVec3;
use sim::data::quat_from_q;

/// `T × nv` velocities of `clip` at its frames (module docs), row-major in MuJoCo's `qvel`
/// layout (m/s and rad/s; free-joint linear velocity in the world frame, angular velocities in
/// the body frame). `layout` must be that of the clip's model ([`JointLayout::new`]); the clip
/// must be valid for it ([`Clip::validate`]). All zeros for a one-frame clip.
pub fn frame_velocities(layout: &JointLayout, clip: &Clip) -> Vec<f64> {
    frame_velocities_in_cycle(layout, clip, &Cycle::of(layout, clip))
}

/// [`frame_velocities`] with the clip's cycle transform already known (`Cycle::of(layout, clip)`).
pub(crate) fn frame_velocities_in_cycle(
    layout: &JointLayout,
    clip: &Clip,
    cycle: &Cycle,
) -> Vec<f64> {
    let (nq, nv, frames) = (clip.nq, clip.nv, clip.num_frames());
    let mut qd = vec![0.0; frames * nv];
    if frames < 2 {
        return qd;
    }
    let h = 1.0 / clip.fps;
    let mut prev_buf = vec![0.0; nq];
    let last = frames - 1;
    for i in 0..frames {
        if clip.looping && i == last {
            break; // copied from frame 0 below
        }
        // Neighbours and the time between them.
        let (prev, next, span): (&[f64], &[f64], f64) = if clip.looping {
            let next = clip.frame(i + 1);
            if i == 0 {
                prev_buf.copy_from_slice(clip.frame(last - 1));
                cycle.transform_root(layout, -1.0, &mut prev_buf);
                (&prev_buf, next, 2.0 * h)
            } else {
                (clip.frame(i - 1), next, 2.0 * h)
            }
        } else if i == 0 {
            (clip.frame(0), clip.frame(1), h)
        } else if i == last {
            (clip.frame(last - 1), clip.frame(last), h)
        } else {
            (clip.frame(i - 1), clip.frame(i + 1), 2.0 * h)
        };
        let cur = clip.frame(i);
        let out = &mut qd[i * nv..(i + 1) * nv];
        difference(layout, prev, cur, next, span, out);
    }
    if clip.looping {
        let (head, tail) = qd.split_at_mut(last * nv);
        tail.copy_from_slice(&head[..nv]);
        if let Some((_, da)) = layout.free_joint() {
            let v = rotate_z(cycle.yaw, DVec3::new(tail[da], tail[da + 1], tail[da + 2]));
            tail[da] = v.x;
            tail[da + 1] = v.y;
            tail[da + 2] = v.z;
        }
    }
    qd
}

/// Central difference `(next ⊖ prev) / span` in `qvel` layout, rotations in the frame of `cur`
/// (module docs).
fn difference(
    layout: &JointLayout,
    prev: &[f64],
    cur: &[f64],
    next: &[f64],
    span: f64,
    out: &mut [f64],
) {
    // ω = (log(q⁻¹ q_next) − log(q⁻¹ q_prev)) / span, in the frame of q (= cur).
    let ang = |adr: usize| -> DVec3 {
        let qc = quat_from_q(cur, adr);
        let qn = quat_from_q(next, adr);
        let qp = quat_from_q(prev, adr);
        (log(qc.conjugate() * qn) - log(qc.conjugate() * qp)) / span
    };
    for g in &layout.groups {
        match *g {
            JointGroup::Free { qadr, dadr } => {
                for k in 0..3 {
                    out[dadr + k] = (next[qadr + k] - prev[qadr + k]) / span;
                }
                let w = ang(qadr + 3);
                out[dadr + 3] = w.x;
                out[dadr + 4] = w.y;
                out[dadr + 5] = w.z;
            }
            JointGroup::Ball { qadr, dadr } => {
                let w = ang(qadr);
                out[dadr] = w.x;
                out[dadr + 1] = w.y;
                out[dadr + 2] = w.z;
            }
            JointGroup::Triple { qadr, dadr, .. } => {
                for k in 0..3 {
                    out[dadr[k]] = wrap_angle(next[qadr[k]] - prev[qadr[k]]) / span;
                }
            }
            JointGroup::Scalar { qadr, dadr, .. } => {
                out[dadr] = (next[qadr] - prev[qadr]) / span;
            }
        }
    }
}
