//! The AMC motion file: numbered frames of per-bone dof values, turned into poses of the ASF
//! skeleton (see the parent module for the semantics).

use super::asf::{AsfSkeleton, RootDof};
use super::MAX_VALUE;
use super::{AsfAmcMotion, AsfAmcOptions};
use crate::readers::error::ReadError;
use crate::readers::text::{check_range, clip, parse_f64, Axis};
use crate::skeleton::{SourceAnimation, SourceClip, SourcePose, UpAxis};
use glam::DQuat;
use std::collections::HashMap;

/// Parses AMC text for a parsed ASF; `file_name` is only used in error messages.
pub fn parse_amc(
    asf: AsfSkeleton,
    text: &str,
    file_name: &str,
    options: &AsfAmcOptions,
) -> Result<AsfAmcMotion, ReadError> {
    let scale = options.scale.unwrap_or_else(|| asf.metres_per_unit());
    if !(scale.is_finite() && scale > 0.0) {
        return Err(ReadError::in_file(
            file_name,
            format!("scale {scale} must be positive"),
        ));
    }
    if !(options.fps.is_finite() && options.fps > 0.0) {
        let msg = format!("fps {} must be positive", options.fps);
        return Err(ReadError::in_file(file_name, msg));
    }
    let skeleton = asf.source_skeleton(scale);
    let mut amc = AmcReader::new(&asf, file_name, scale);
    let mut last_line = 0;
    for (i, raw) in text.lines().enumerate() {
        last_line = i + 1;
        amc.line(i + 1, raw)?;
    }
    amc.finish_frame(last_line.max(1))?;
    let first_frame_number = amc.first_number.unwrap_or(1);
    let frames = amc.frames;
    if frames.is_empty() {
        return Err(ReadError::at_line(
            file_name,
            last_line.max(1),
            "AMC holds no frame",
        ));
    }
    let clip = SourceClip {
        skeleton,
        animation: SourceAnimation {
            fps: options.fps,
            frames,
            up_axis: UpAxis::Y,
        },
    };
    Ok(AsfAmcMotion {
        clip,
        asf,
        first_frame_number,
    })
}

/// Line-by-line AMC state: collects one frame's bone lines, then builds its pose.
struct AmcReader<'a> {
    asf: &'a AsfSkeleton,
    file: &'a str,
    scale: f64,
    degrees: bool,
    in_header: bool,
    bone_index: HashMap<&'a str, usize>,
    /// `C` and `C⁻¹` per bone.
    axes: Vec<(DQuat, DQuat)>,
    /// Joint index (output order) of each bone.
    joint_of_bone: Vec<usize>,
    /// Bones with dofs: each must appear once per frame.
    required: usize,
    first_number: Option<i64>,
    current: Option<PendingFrame>,
    frames: Vec<SourcePose>,
}

struct PendingFrame {
    number: i64,
    line: usize,
    root: Option<Vec<f64>>,
    /// Per bone: its values (radians), once seen.
    bones: Vec<Option<[f64; 3]>>,
    seen: usize,
}

impl<'a> AmcReader<'a> {
    fn new(asf: &'a AsfSkeleton, file: &'a str, scale: f64) -> Self {
        let mut joint_of_bone = vec![0; asf.bones.len()];
        for (k, &b) in asf.joint_order.iter().enumerate() {
            joint_of_bone[b] = k + 1;
        }
        AmcReader {
            asf,
            file,
            scale,
            degrees: asf.degrees,
            in_header: true,
            bone_index: asf
                .bones
                .iter()
                .enumerate()
                .map(|(i, b)| (b.name.as_str(), i))
                .collect(),
            axes: (0..asf.bones.len())
                .map(|b| {
                    let c = asf.bone_axis(b);
                    (c, c.inverse())
                })
                .collect(),
            joint_of_bone,
            required: asf.bones.iter().filter(|b| !b.dofs.is_empty()).count(),
            first_number: None,
            current: None,
            frames: Vec::new(),
        }
    }

    fn err(&self, line: usize, msg: impl Into<String>) -> ReadError {
        ReadError::at_line(self.file, line, msg)
    }

    fn line(&mut self, line: usize, raw: &str) -> Result<(), ReadError> {
        let raw = raw.split('#').next().unwrap_or("");
        let mut toks = raw.split_whitespace();
        let Some(first) = toks.next() else {
            return Ok(());
        };
        if let Some(flag) = first.strip_prefix(':') {
            if !self.in_header {
                return Err(self.err(
                    line,
                    format!("header line ':{}' after frame data", clip(flag)),
                ));
            }
            match flag.to_ascii_uppercase().as_str() {
                "DEGREES" => self.degrees = true,
                "RADIANS" => self.degrees = false,
                _ => {} // :FULLY-SPECIFIED and vendor flags
            }
            return Ok(());
        }
        if first.bytes().all(|b| b.is_ascii_digit() || b == b'-') {
            let number: i64 = first
                .parse()
                .map_err(|_| self.err(line, format!("bad frame number '{}'", clip(first))))?;
            if toks.next().is_some() {
                return Err(self.err(line, "frame number line holds more than a number"));
            }
            self.finish_frame(line)?;
            let expected = self.frames.len() as i64 + self.first_number.unwrap_or(number);
            if number != expected {
                return Err(self.err(line, format!("frame number {number}, expected {expected}")));
            }
            self.first_number.get_or_insert(number);
            self.in_header = false;
            self.current = Some(PendingFrame {
                number,
                line,
                root: None,
                bones: vec![None; self.asf.bones.len()],
                seen: 0,
            });
            return Ok(());
        }
        let Some(frame) = self.current.as_mut() else {
            return Err(ReadError::at_line(
                self.file,
                line,
                format!("'{}' before the first frame number", clip(first)),
            ));
        };
        let mut values = [0.0f64; 6];
        let mut count = 0usize;
        for t in toks {
            let v = parse_f64(t)
                .and_then(|v| check_range(v, MAX_VALUE, "value"))
                .map_err(|m| {
                    ReadError::at_line(self.file, line, format!("bone '{}': {m}", clip(first)))
                })?;
            if count < 6 {
                values[count] = v;
            }
            count += 1;
        }
        let file = self.file;
        let bad_count = |expected: usize| {
            ReadError::at_line(
                file,
                line,
                format!("'{first}' takes {expected} values, found {count}"),
            )
        };
        if first.eq_ignore_ascii_case("root") {
            let n = self.asf.root.order.len();
            if count != n {
                return Err(bad_count(n));
            }
            if frame.root.replace(values[..n].to_vec()).is_some() {
                return Err(ReadError::at_line(
                    file,
                    line,
                    "root listed twice in one frame",
                ));
            }
            return Ok(());
        }
        let &b = self.bone_index.get(first).ok_or_else(|| {
            ReadError::at_line(file, line, format!("unknown bone '{}'", clip(first)))
        })?;
        let n = self.asf.bones[b].dofs.len();
        if count != n {
            return Err(bad_count(n));
        }
        if n == 0 {
            return Ok(()); // a bone without dofs may be listed with no values
        }
        let to_rad = |v: f64| if self.degrees { v.to_radians() } else { v };
        let angles = [to_rad(values[0]), to_rad(values[1]), to_rad(values[2])];
        if frame.bones[b].replace(angles).is_some() {
            return Err(ReadError::at_line(
                file,
                line,
                format!("bone '{first}' listed twice in frame {}", frame.number),
            ));
        }
        frame.seen += 1;
        Ok(())
    }

    /// Checks the open frame is complete and turns it into a pose. `line` is where the next
    /// frame (or the end of file) was found.
    fn finish_frame(&mut self, line: usize) -> Result<(), ReadError> {
        let Some(frame) = self.current.take() else {
            return Ok(());
        };
        let Some(root) = frame.root.as_ref() else {
            return Err(self.err(line, format!("frame {} has no root line", frame.number)));
        };
        if frame.seen != self.required {
            let missing = self
                .asf
                .bones
                .iter()
                .zip(&frame.bones)
                .find(|(b, v)| !b.dofs.is_empty() && v.is_none())
                .map_or("?", |(b, _)| b.name.as_str());
            return Err(self.err(
                line,
                format!(
                    "frame {} (line {}) lists {} of {} bones; '{missing}' is missing",
                    frame.number, frame.line, frame.seen, self.required
                ),
            ));
        }
        let pose = self.pose(root, &frame);
        self.frames.push(pose);
        Ok(())
    }

    fn pose(&self, root: &[f64], frame: &PendingFrame) -> SourcePose {
        let asf = self.asf;
        let mut rotations = vec![DQuat::IDENTITY; asf.bones.len() + 1];
        // Root: translation + rotations about fixed axes in `order`.
        let mut t = asf.root.position;
        let mut m = DQuat::IDENTITY;
        for (d, &v) in asf.root.order.iter().zip(root) {
            match *d {
                RootDof::Translation(Axis::X) => t.x += v,
                RootDof::Translation(Axis::Y) => t.y += v,
                RootDof::Translation(Axis::Z) => t.z += v,
                RootDof::Rotation(a) => {
                    let angle = if self.degrees { v.to_radians() } else { v };
                    m = a.rotation(angle) * m;
                }
            }
        }
        let c = asf.root_axis();
        rotations[0] = (c * m * c.inverse()).normalize();
        for (b, bone) in asf.bones.iter().enumerate() {
            let Some(angles) = frame.bones[b] else {
                continue;
            };
            let m = bone
                .dofs
                .iter()
                .zip(angles)
                .fold(DQuat::IDENTITY, |r, (&a, v)| a.rotation(v) * r);
            let (c, c_inv) = self.axes[b];
            rotations[self.joint_of_bone[b]] = (c * m * c_inv).normalize();
        }
        SourcePose {
            root_translation: t * self.scale,
            local_rotations: rotations,
            local_translations: None,
        }
    }
}
