//! DeepMimic motion JSON reader for the `humanoid3d` character, and that character's skeleton
//! and forward kinematics.
//!
//! A file is `{"Loop": "wrap"|"none", "Frames": [[dt, root_pos x y z, root_quat w x y z,
//! chest q4, neck q4, right_hip q4, right_knee θ, right_ankle q4, right_shoulder q4,
//! right_elbow θ, left_hip q4, left_knee θ, left_ankle q4, left_shoulder q4, left_elbow θ], …]}`:
//! 44 numbers per frame; positions in metres, **Y up**; quaternions **w, x, y, z**, local to the
//! parent joint (the root's in the world); revolute angles in radians about the joint's local
//! **z** axis; `dt` is the duration of the frame in seconds (0 on the last frame). Other keys are
//! ignored; a missing `Loop` means `none`.
//!
//! Values outside physical ranges are errors naming the line: `dt` outside
//! [[`MIN_FRAME_DURATION`], [`MAX_FRAME_DURATION`]] (except a last `dt` of 0), a root coordinate
//! beyond [`MAX_ROOT_POSITION`], a revolute angle beyond [`MAX_ANGLE`].
//!
//! DeepMimic's `KinTree` places each joint at `attach` in its parent's frame, with no attach
//! rotation for humanoid3d, so the common FK of [`SourceSkeleton`] applies unchanged; the
//! wrists are fixed joints (identity rotation).

use super::error::{read_text, Location, ReadError};
use super::snap_rate;
use super::text::show;
use crate::skeleton::{
    SourceAnimation, SourceClip, SourceJoint, SourcePose, SourceSkeleton, UpAxis,
};
use glam::{DQuat, DVec3};
use serde::de::{self, DeserializeSeed, SeqAccess, Visitor};
use serde::Deserialize;
use std::fmt;
use std::path::Path;

/// Numbers per humanoid3d frame (dt + 43 pose numbers).
pub const FRAME_LEN: usize = 44;

/// Shortest frame duration `dt` accepted (s; 10 kHz). Only the last frame may have `dt = 0`.
/// The real clips have 1/120 to 1/16 s; a duration outside the range is refused where it is
/// read, before the rate `1/dt` sizes anything downstream (resampling, ground-fit windows).
pub const MIN_FRAME_DURATION: f64 = 1e-4;

/// Longest frame duration `dt` accepted (s; 0.1 Hz), see [`MIN_FRAME_DURATION`].
pub const MAX_FRAME_DURATION: f64 = 10.0;

/// Largest root position coordinate accepted (m): a capture is metres to a few hundred metres
/// across; anything beyond is a corrupt number, not a motion.
pub const MAX_ROOT_POSITION: f64 = 1e4;

/// Largest revolute angle accepted (rad, about 1,600 turns).
pub const MAX_ANGLE: f64 = 1e4;

/// Kind of a humanoid3d joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// The floating root (position + quaternion).
    Root,
    /// Ball joint: a quaternion w, x, y, z.
    Spherical,
    /// Hinge about local z: one angle (radians).
    Revolute,
    /// Rigid attachment: no data.
    Fixed,
}

/// One joint of the humanoid3d character (`data/characters/humanoid3d.txt`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Humanoid3dJoint {
    /// Joint name.
    pub name: &'static str,
    /// Parent joint ID (`None` for the root).
    pub parent: Option<usize>,
    /// Joint kind.
    pub kind: JointKind,
    /// Attach point in the parent's frame, metres, Y up.
    pub attach: [f64; 3],
}

const fn joint(
    name: &'static str,
    parent: usize,
    kind: JointKind,
    attach: [f64; 3],
) -> Humanoid3dJoint {
    Humanoid3dJoint {
        name,
        parent: Some(parent),
        kind,
        attach,
    }
}

/// The 15 humanoid3d joints in ID order, as in DeepMimic's `humanoid3d.txt`.
pub const HUMANOID3D: [Humanoid3dJoint; 15] = {
    use JointKind::*;
    [
        Humanoid3dJoint {
            name: "root",
            parent: None,
            kind: Root,
            attach: [0.0, 0.0, 0.0],
        },
        joint("chest", 0, Spherical, [0.0, 0.236151, 0.0]),
        joint("neck", 1, Spherical, [0.0, 0.223894, 0.0]),
        joint("right_hip", 0, Spherical, [0.0, 0.0, 0.084887]),
        joint("right_knee", 3, Revolute, [0.0, -0.421546, 0.0]),
        joint("right_ankle", 4, Spherical, [0.0, -0.40987, 0.0]),
        joint("right_shoulder", 1, Spherical, [-0.02405, 0.2435, 0.18311]),
        joint("right_elbow", 6, Revolute, [0.0, -0.274788, 0.0]),
        joint("right_wrist", 7, Fixed, [0.0, -0.258947, 0.0]),
        joint("left_hip", 0, Spherical, [0.0, 0.0, -0.084887]),
        joint("left_knee", 9, Revolute, [0.0, -0.421546, 0.0]),
        joint("left_ankle", 10, Spherical, [0.0, -0.40987, 0.0]),
        joint("left_shoulder", 1, Spherical, [-0.02405, 0.2435, -0.18311]),
        joint("left_elbow", 12, Revolute, [0.0, -0.274788, 0.0]),
        joint("left_wrist", 13, Fixed, [0.0, -0.258947, 0.0]),
    ]
};

/// The humanoid3d skeleton in the common representation (joint `i` = humanoid3d ID `i`, Y up,
/// metres, identity rest rotations).
pub fn humanoid3d_skeleton() -> SourceSkeleton {
    SourceSkeleton {
        joints: HUMANOID3D
            .iter()
            .map(|j| SourceJoint {
                name: j.name.to_string(),
                parent: j.parent,
                offset: DVec3::from_array(j.attach),
                rest_rotation: DQuat::IDENTITY,
                end_site: None,
            })
            .collect(),
    }
}

/// Whether the clip loops.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoopMode {
    /// `"wrap"`: the clip repeats.
    Wrap,
    /// `"none"`: the clip plays once.
    None,
}

/// Options of the DeepMimic reader (none yet; kept for a uniform reader API).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DeepMimicOptions {}

/// A DeepMimic clip.
#[derive(Debug, Clone, PartialEq)]
pub struct DeepMimicMotion {
    /// Skeleton ([`humanoid3d_skeleton`]) and animation (Y up). `fps` is `1 / dt` of the first
    /// frame, snapped to an integer when within 1e-4 relative.
    pub clip: SourceClip,
    /// `Loop`.
    pub loop_mode: LoopMode,
    /// The frames as written (44 numbers each, quaternions not normalised).
    pub raw_frames: Vec<[f64; FRAME_LEN]>,
}

impl DeepMimicMotion {
    /// Frame durations `dt` as written, seconds.
    pub fn frame_durations(&self) -> Vec<f64> {
        self.raw_frames.iter().map(|f| f[0]).collect()
    }
}

/// Reads a DeepMimic motion file.
pub fn load(
    path: impl AsRef<Path>,
    options: &DeepMimicOptions,
) -> Result<DeepMimicMotion, ReadError> {
    let path = path.as_ref();
    parse(&read_text(path)?, &path.display().to_string(), options)
}

/// Parses DeepMimic motion JSON; `file_name` is only used in error messages.
pub fn parse(
    text: &str,
    file_name: &str,
    _options: &DeepMimicOptions,
) -> Result<DeepMimicMotion, ReadError> {
    let file: MotionFile = serde_json::from_str(text).map_err(|e| {
        let loc = if e.line() == 0 {
            Location::File
        } else {
            Location::LineColumn(e.line(), e.column())
        };
        ReadError::new(file_name, loc, json_message(&e))
    })?;
    let end_line = text.lines().count().max(1);
    let raw_frames = file.frames.0;
    if raw_frames.is_empty() {
        return Err(ReadError::at_line(
            file_name,
            end_line,
            "\"Frames\" is empty",
        ));
    }
    let loop_mode = match file.loop_mode.as_deref() {
        None | Some("none") => LoopMode::None,
        Some("wrap") => LoopMode::Wrap,
        Some(other) => {
            let msg = format!("\"Loop\" must be \"wrap\" or \"none\", found \"{other}\"");
            let line = 1 + text
                .lines()
                .position(|l| l.contains("\"Loop\""))
                .unwrap_or(0);
            return Err(ReadError::at_line(file_name, line, msg));
        }
    };
    let dt = raw_frames[0][0];
    let fps = if raw_frames.len() == 1 && dt == 0.0 {
        30.0
    } else {
        snap_rate(1.0 / dt)
    };
    if !fps.is_finite() {
        let msg = format!("frame 0 has duration {dt}, too short for a frame rate");
        return Err(ReadError::at_line(file_name, 1, msg));
    }
    let n = raw_frames.len();
    if raw_frames[..n - 1]
        .iter()
        .any(|f| (f[0] - dt).abs() > 1e-3 * dt)
    {
        log::warn!("{file_name}: frame durations vary; using 1/dt of the first frame");
    }
    let frames = raw_frames.iter().map(frame_pose).collect();
    Ok(DeepMimicMotion {
        clip: SourceClip {
            skeleton: humanoid3d_skeleton(),
            animation: SourceAnimation {
                fps,
                frames,
                up_axis: UpAxis::Y,
            },
        },
        loop_mode,
        raw_frames,
    })
}

/// serde_json's message without its " at line L column C" suffix (the location is kept apart).
fn json_message(e: &serde_json::Error) -> String {
    let s = e.to_string();
    match s.rfind(" at line ") {
        Some(i) => s[..i].to_string(),
        None => s,
    }
}

/// A quaternion stored w, x, y, z, normalised (the reader has checked its length).
fn quat_wxyz(v: &[f64]) -> DQuat {
    DQuat::from_xyzw(v[1], v[2], v[3], v[0]).normalize()
}

/// The pose of one frame: per joint ID, its local rotation.
fn frame_pose(f: &[f64; FRAME_LEN]) -> SourcePose {
    let mut rotations = Vec::with_capacity(HUMANOID3D.len());
    let mut k = 4; // after dt and root position
    for j in &HUMANOID3D {
        let r = match j.kind {
            JointKind::Root | JointKind::Spherical => {
                k += 4;
                quat_wxyz(&f[k - 4..k])
            }
            JointKind::Revolute => {
                k += 1;
                DQuat::from_rotation_z(f[k - 1])
            }
            JointKind::Fixed => DQuat::IDENTITY,
        };
        rotations.push(r);
    }
    SourcePose {
        root_translation: DVec3::new(f[1], f[2], f[3]),
        local_rotations: rotations,
        local_translations: None,
    }
}

/// DeepMimic forward kinematics of one frame, straight from its numbers (`KinTree`): world
/// positions of the 15 joints in ID order, metres, Y up. `p_j = p_parent + R_parent · attach_j`,
/// `R_j = R_parent · R_local_j`.
pub fn forward_kinematics(frame: &[f64; FRAME_LEN]) -> [DVec3; 15] {
    let mut pos = [DVec3::ZERO; 15];
    let mut rot = [DQuat::IDENTITY; 15];
    let mut k = 8;
    pos[0] = DVec3::new(frame[1], frame[2], frame[3]);
    rot[0] = quat_wxyz(&frame[4..8]);
    for (i, j) in HUMANOID3D.iter().enumerate().skip(1) {
        let p = j.parent.unwrap_or(0);
        let local = match j.kind {
            JointKind::Spherical => {
                k += 4;
                quat_wxyz(&frame[k - 4..k])
            }
            JointKind::Revolute => {
                k += 1;
                DQuat::from_axis_angle(DVec3::Z, frame[k - 1])
            }
            JointKind::Fixed | JointKind::Root => DQuat::IDENTITY,
        };
        pos[i] = pos[p] + rot[p] * DVec3::from_array(j.attach);
        rot[i] = rot[p] * local;
    }
    pos
}

#[derive(Deserialize)]
struct MotionFile {
    #[serde(rename = "Loop", default)]
    loop_mode: Option<String>,
    #[serde(rename = "Frames")]
    frames: Frames,
}

/// The `Frames` array, checked frame by frame so that errors carry serde_json's position.
struct Frames(Vec<[f64; FRAME_LEN]>);

impl<'de> Deserialize<'de> for Frames {
    fn deserialize<D: de::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_seq(FramesVisitor)
    }
}

struct FramesVisitor;

impl<'de> Visitor<'de> for FramesVisitor {
    type Value = Frames;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("an array of frames")
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Frames, A::Error> {
        let mut frames: Vec<[f64; FRAME_LEN]> = Vec::new();
        loop {
            let seed = FrameSeed {
                index: frames.len(),
                prev_dt: frames.last().map(|f| f[0]),
            };
            match seq.next_element_seed(seed)? {
                Some(frame) => frames.push(frame),
                None => break,
            }
        }
        Ok(Frames(frames))
    }
}

/// One frame, knowing its index and the previous frame's duration (only the last frame may
/// have duration 0).
struct FrameSeed {
    index: usize,
    prev_dt: Option<f64>,
}

impl<'de> DeserializeSeed<'de> for FrameSeed {
    type Value = [f64; FRAME_LEN];

    fn deserialize<D: de::Deserializer<'de>>(self, d: D) -> Result<Self::Value, D::Error> {
        d.deserialize_seq(self)
    }
}

impl<'de> Visitor<'de> for FrameSeed {
    type Value = [f64; FRAME_LEN];

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        write!(f, "frame {} as an array of {FRAME_LEN} numbers", self.index)
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
        let index = self.index;
        if let Some(dt) = self.prev_dt.filter(|&dt| dt <= 0.0) {
            return Err(de::Error::custom(format!(
                "frame {} has duration {dt} but is not the last frame",
                index - 1
            )));
        }
        let mut out = [0.0; FRAME_LEN];
        let mut n = 0;
        while let Some(v) = seq.next_element::<f64>()? {
            if n == FRAME_LEN {
                return Err(de::Error::custom(format!(
                    "frame {index} has more than {FRAME_LEN} numbers"
                )));
            }
            out[n] = v;
            n += 1;
        }
        if n != FRAME_LEN {
            return Err(de::Error::custom(format!(
                "frame {index} has {n} numbers, expected {FRAME_LEN}"
            )));
        }
        check_frame(index, &out).map_err(de::Error::custom)?;
        Ok(out)
    }
}

/// Finite values, a non-negative duration and quaternions of non-zero length.
fn check_frame(index: usize, f: &[f64; FRAME_LEN]) -> Result<(), String> {
    if let Some(i) = f.iter().position(|v| !v.is_finite()) {
        return Err(format!("frame {index}: value {i} is not finite"));
    }
    if f[0] < 0.0 {
        return Err(format!("frame {index}: negative duration {}", f[0]));
    }
    if f[0] != 0.0 && !(MIN_FRAME_DURATION..=MAX_FRAME_DURATION).contains(&f[0]) {
        return Err(format!(
            "frame {index}: duration {} s is outside [{MIN_FRAME_DURATION}, \
             {MAX_FRAME_DURATION}] s",
            show(f[0])
        ));
    }
    if let Some(i) = (1..4).find(|&i| f[i].abs() > MAX_ROOT_POSITION) {
        return Err(format!(
            "frame {index}: root position value {i} = {} m is beyond ±{MAX_ROOT_POSITION} m",
            show(f[i])
        ));
    }
    let mut k = 4;
    for j in &HUMANOID3D {
        match j.kind {
            JointKind::Root | JointKind::Spherical => {
                let q = &f[k..k + 4];
                let norm2: f64 = q.iter().map(|v| v * v).sum();
                if !(norm2 > 1e-12 && norm2.is_finite()) {
                    return Err(format!(
                        "frame {index}: {} quaternion has length {}",
                        j.name,
                        norm2.sqrt()
                    ));
                }
                k += 4;
            }
            JointKind::Revolute => {
                if f[k].abs() > MAX_ANGLE {
                    return Err(format!(
                        "frame {index}: {} angle {} rad is beyond ±{MAX_ANGLE} rad",
                        j.name,
                        show(f[k])
                    ));
                }
                k += 1;
            }
            JointKind::Fixed => {}
        }
    }
    Ok(())
}
