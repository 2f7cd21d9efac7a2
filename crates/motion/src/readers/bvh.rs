//! BVH (Biovision Hierarchy) reader.
//!
//! * Any per-joint channel list: rotation channels are Euler angles in **degrees**, applied in
//!   the order listed (intrinsic): `CHANNELS 3 Zrotation Yrotation Xrotation` gives
//!   `R = Rz · Ry · Rx`. Orders may differ from joint to joint.
//! * Position channels may appear on any joint. They give the joint's full translation in its
//!   parent's frame on that axis, replacing that component of `OFFSET` (the convention of
//!   Blender and fairmotion); axes without a position channel keep the `OFFSET` value.
//! * `End Site` offsets become [`SourceJoint::end_site`](crate::skeleton::SourceJoint).
//! * Lengths are multiplied by [`BvhOptions::scale`] (CMU files: [`CMU_BVH_SCALE`]).
//! * Joint frames are world-aligned at rest (rest rotations are identity); the world is Y up.
//! * `Frames:` must equal the number of motion rows, and every row must hold one value per
//!   channel; anything else is an error naming the line.
//! * Numbers outside physical ranges are errors naming the line: lengths (offsets, end sites,
//!   position channels) beyond ±[`MAX_LENGTH`] file units, rotations beyond
//!   ±[`MAX_ROTATION_DEG`].

use super::error::{read_text, ReadError};
use super::snap_rate;
use super::text::{check_range, clip, parse_count, parse_f64, Axis, Token, TokenStream};
use crate::skeleton::{
    SourceAnimation, SourceClip, SourceJoint, SourcePose, SourceSkeleton, UpAxis,
};
use glam::{DQuat, DVec3};
use std::path::Path;

/// Largest magnitude accepted for a length in the file (an `OFFSET` or `End Site`
/// coordinate, a position channel value), in file units: 100 m in millimetres, 5.6 km in CMU
/// units. Beyond it a number is corrupt (`OFFSET 1e308` would put the root at 1e306 m and make
/// every metric overflow); the error names the line.
pub const MAX_LENGTH: f64 = 1e5;

/// Largest magnitude accepted for a rotation channel value, degrees (about 280 turns).
pub const MAX_ROTATION_DEG: f64 = 1e5;

/// Metres per CMU length unit (1/0.45 inch), for the CMU BVH conversions: `0.0254 / 0.45`
/// rounded as the CMU FAQ gives it.
pub const CMU_BVH_SCALE: f64 = 0.056444;

/// Options of the BVH reader.
#[derive(Debug, Clone, PartialEq)]
pub struct BvhOptions {
    /// Metres per file length unit (offsets, end sites, position channels). Default 1.0.
    pub scale: f64,
    /// Drop a leading reference (T-)pose frame when one is detected, see [`is_reference_pose`].
    /// Default false.
    pub skip_tpose: bool,
}

impl Default for BvhOptions {
    fn default() -> Self {
        BvhOptions {
            scale: 1.0,
            skip_tpose: false,
        }
    }
}

impl BvhOptions {
    /// Options for CMU's BVH conversions: CMU units to metres, leading T-pose frame dropped.
    pub fn cmu() -> Self {
        BvhOptions {
            scale: CMU_BVH_SCALE,
            skip_tpose: true,
        }
    }
}

/// One BVH channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BvhChannel {
    /// `Xposition` / `Yposition` / `Zposition`.
    Position(Axis),
    /// `Xrotation` / `Yrotation` / `Zrotation` (degrees).
    Rotation(Axis),
}

/// A BVH file read into the common representation.
#[derive(Debug, Clone, PartialEq)]
pub struct BvhMotion {
    /// Skeleton and animation (metres, Y up, world-aligned joint frames).
    pub clip: SourceClip,
    /// The channels of each joint in file order (empty for joints without `CHANNELS`).
    pub channels: Vec<Vec<BvhChannel>>,
    /// `Frame Time:` of the file, seconds.
    pub frame_time: f64,
    /// True when a leading reference-pose frame was dropped ([`BvhOptions::skip_tpose`]).
    pub skipped_tpose: bool,
}

/// Reads a BVH file.
pub fn load(path: impl AsRef<Path>, options: &BvhOptions) -> Result<BvhMotion, ReadError> {
    let path = path.as_ref();
    let text = read_text(path)?;
    parse(&text, &path.display().to_string(), options)
}

/// Parses BVH text; `file_name` is only used in error messages.
pub fn parse(text: &str, file_name: &str, options: &BvhOptions) -> Result<BvhMotion, ReadError> {
    if !(options.scale.is_finite() && options.scale > 0.0) {
        return Err(ReadError::in_file(
            file_name,
            format!("scale {} must be positive", options.scale),
        ));
    }
    let lines: Vec<&str> = text.lines().collect();
    let mut tokens = TokenStream::new(&lines);
    let mut p = Parser {
        file: file_name,
        tokens: &mut tokens,
    };
    let hierarchy = p.hierarchy()?;
    let header = p.motion_header()?;
    let first_row = tokens.next_line_index();
    let rows = read_rows(file_name, &lines, first_row, &hierarchy, header.frames)?;
    build(hierarchy, header, rows, options)
}

/// True when a row of channel values (degrees, file order) looks like an inserted reference
/// pose: every root rotation value is below 1e-3°, and at least 75 % of the other joints'
/// rotation values are below 0.5°. CMU's BVH conversions insert such a frame 0 (zero except a
/// few fixed leg and arm angles of up to ~21°).
pub fn is_reference_pose(channels: &[Vec<BvhChannel>], row: &[f64]) -> bool {
    let mut k = 0;
    let (mut other, mut small) = (0usize, 0usize);
    for (j, joint_channels) in channels.iter().enumerate() {
        for c in joint_channels {
            let v = row.get(k).copied().unwrap_or(0.0).abs();
            k += 1;
            if let BvhChannel::Rotation(_) = c {
                if j == 0 {
                    if v >= 1e-3 {
                        return false;
                    }
                } else {
                    other += 1;
                    small += usize::from(v < 0.5);
                }
            }
        }
    }
    other == 0 || small * 4 >= other * 3
}

/// The joint tree and channel layout of the HIERARCHY section (lengths not yet scaled).
struct Hierarchy {
    joints: Vec<SourceJoint>,
    channels: Vec<Vec<BvhChannel>>,
    num_channels: usize,
}

struct MotionHeader {
    frames: usize,
    frame_time: f64,
}

struct Parser<'a, 't> {
    file: &'a str,
    tokens: &'a mut TokenStream<'t>,
}

impl<'t> Parser<'_, 't> {
    fn err(&self, line: usize, msg: impl Into<String>) -> ReadError {
        ReadError::at_line(self.file, line, msg)
    }

    fn next(&mut self, what: &str) -> Result<Token<'t>, ReadError> {
        self.tokens.next_token().ok_or_else(|| {
            ReadError::at_line(
                self.file,
                self.tokens.last_line(),
                format!("file ends where {what} was expected"),
            )
        })
    }

    fn expect(&mut self, keyword: &str) -> Result<Token<'t>, ReadError> {
        let t = self.next(&format!("'{keyword}'"))?;
        if t.text.eq_ignore_ascii_case(keyword) {
            Ok(t)
        } else {
            Err(self.err(
                t.line,
                format!("expected '{keyword}', found '{}'", clip(t.text)),
            ))
        }
    }

    /// Three lengths, each within ±[`MAX_LENGTH`].
    fn vec3(&mut self, what: &str) -> Result<DVec3, ReadError> {
        let mut v = [0.0; 3];
        for x in &mut v {
            let t = self.next(what)?;
            *x = parse_f64(t.text)
                .and_then(|x| check_range(x, MAX_LENGTH, "length"))
                .map_err(|m| self.err(t.line, format!("{what}: {m}")))?;
        }
        Ok(DVec3::from_array(v))
    }

    /// The joint name after `ROOT` / `JOINT` (the rest of the line, so it may hold spaces),
    /// then its opening brace, which may end the same line (`JOINT Hips {`).
    fn joint_name(&mut self, keyword: Token<'t>) -> Result<String, ReadError> {
        let rest = self.tokens.rest_of_line().map(|t| t.text);
        let (name, brace) =
            match rest.map(|r| r.strip_suffix('{').map_or((r, false), |n| (n, true))) {
                Some((name, brace)) => (name.trim_end(), brace),
                None => ("", false),
            };
        if name.is_empty() {
            return Err(self.err(keyword.line, format!("{} without a name", keyword.text)));
        }
        if !brace {
            self.expect("{")?;
        }
        Ok(name.to_string())
    }

    /// `HIERARCHY ROOT name { ... }`, iteratively (no recursion on nesting depth).
    fn hierarchy(&mut self) -> Result<Hierarchy, ReadError> {
        self.expect("HIERARCHY")?;
        let root = self.expect("ROOT")?;
        let name = self.joint_name(root)?;
        let mut h = Hierarchy {
            joints: vec![new_joint(name, None)],
            channels: vec![Vec::new()],
            num_channels: 0,
        };
        let mut has_offset = vec![false];
        let mut open: Vec<usize> = vec![0];
        while let Some(&current) = open.last() {
            let t = self.next("'}'")?;
            match t.text.to_ascii_uppercase().as_str() {
                "OFFSET" => {
                    if has_offset[current] {
                        return Err(self.err(t.line, "second OFFSET in one joint"));
                    }
                    h.joints[current].offset = self.vec3("OFFSET")?;
                    has_offset[current] = true;
                }
                "CHANNELS" => {
                    if !h.channels[current].is_empty() {
                        return Err(self.err(t.line, "second CHANNELS in one joint"));
                    }
                    let channels = self.channel_list(t.line)?;
                    h.num_channels += channels.len();
                    h.channels[current] = channels;
                }
                "JOINT" => {
                    let name = self.joint_name(t)?;
                    h.joints.push(new_joint(name, Some(current)));
                    h.channels.push(Vec::new());
                    has_offset.push(false);
                    open.push(h.joints.len() - 1);
                }
                "END" => {
                    self.expect("Site")?;
                    self.expect("{")?;
                    self.expect("OFFSET")?;
                    let end = self.vec3("End Site OFFSET")?;
                    self.expect("}")?;
                    if h.joints[current].end_site.replace(end).is_some() {
                        return Err(self.err(t.line, "second End Site in one joint"));
                    }
                }
                "}" => {
                    if !has_offset[current] {
                        let name = &h.joints[current].name;
                        return Err(self.err(t.line, format!("joint '{name}' has no OFFSET")));
                    }
                    open.pop();
                }
                _ => {
                    let name = &h.joints[current].name;
                    return Err(self.err(
                        t.line,
                        format!("unexpected '{}' in joint '{name}'", clip(t.text)),
                    ));
                }
            }
        }
        if h.num_channels == 0 {
            return Err(self.err(self.tokens.last_line(), "no joint has CHANNELS"));
        }
        Ok(h)
    }

    /// `CHANNELS n name…`: at most one position and one rotation channel per axis.
    fn channel_list(&mut self, line: usize) -> Result<Vec<BvhChannel>, ReadError> {
        let t = self.next("a channel count")?;
        let n = parse_count(t.text).map_err(|m| self.err(t.line, m))?;
        if n == 0 || n > 6 {
            return Err(self.err(line, format!("CHANNELS count {n} is not in 1..=6")));
        }
        let mut out = Vec::with_capacity(n);
        for _ in 0..n {
            let t = self.next("a channel name")?;
            let c = parse_channel(t.text)
                .ok_or_else(|| self.err(t.line, format!("unknown channel '{}'", clip(t.text))))?;
            if out.contains(&c) {
                return Err(self.err(t.line, format!("channel '{}' listed twice", t.text)));
            }
            out.push(c);
        }
        Ok(out)
    }

    /// `MOTION Frames: n Frame Time: t`.
    fn motion_header(&mut self) -> Result<MotionHeader, ReadError> {
        let t = self.next("'MOTION'")?;
        if t.text == "ROOT" {
            return Err(self.err(t.line, "a second ROOT is not supported"));
        }
        if !t.text.eq_ignore_ascii_case("MOTION") {
            return Err(self.err(
                t.line,
                format!("expected 'MOTION', found '{}'", clip(t.text)),
            ));
        }
        self.label("Frames:")?;
        let t = self.next("a frame count")?;
        let frames = parse_count(t.text).map_err(|m| self.err(t.line, format!("Frames: {m}")))?;
        self.label("Frame Time:")?;
        let t = self.next("a frame time")?;
        let frame_time = parse_f64(t.text)
            .ok()
            .filter(|&v| v > 0.0 && (1.0 / v).is_finite())
            .ok_or_else(|| {
                self.err(
                    t.line,
                    format!(
                        "Frame Time must be a positive number, found '{}'",
                        clip(t.text)
                    ),
                )
            })?;
        Ok(MotionHeader { frames, frame_time })
    }

    /// Accepts a label such as `Frame Time:` however its tokens are split (`Frames:`,
    /// `Frames :`), case-insensitively.
    fn label(&mut self, label: &str) -> Result<(), ReadError> {
        let target: String = label
            .split_whitespace()
            .collect::<String>()
            .to_ascii_lowercase();
        let mut seen = String::new();
        loop {
            let t = self.next(&format!("'{label}'"))?;
            seen.push_str(&t.text.to_ascii_lowercase());
            if seen == target {
                return Ok(());
            }
            if !target.starts_with(&seen) {
                return Err(self.err(
                    t.line,
                    format!("expected '{label}', found '{}'", clip(t.text)),
                ));
            }
        }
    }
}

fn new_joint(name: String, parent: Option<usize>) -> SourceJoint {
    SourceJoint {
        name,
        parent,
        offset: DVec3::ZERO,
        rest_rotation: DQuat::IDENTITY,
        end_site: None,
    }
}

fn parse_channel(name: &str) -> Option<BvhChannel> {
    let lower = name.to_ascii_lowercase();
    let mut chars = lower.chars();
    let axis = Axis::from_letter(chars.next()?)?;
    match chars.as_str() {
        "position" => Some(BvhChannel::Position(axis)),
        "rotation" => Some(BvhChannel::Rotation(axis)),
        _ => None,
    }
}

/// Reads `frames` rows of `num_channels` finite numbers each, one row per non-blank line.
fn read_rows(
    file: &str,
    lines: &[&str],
    first: usize,
    h: &Hierarchy,
    frames: usize,
) -> Result<Vec<f64>, ReadError> {
    let n = h.num_channels;
    // Capacity from what the file can hold (a value takes at least two bytes), never from
    // the header's count alone.
    let rest_bytes: usize = lines.iter().skip(first).map(|l| l.len() + 1).sum();
    let mut values = Vec::with_capacity(frames.saturating_mul(n).min(rest_bytes / 2 + 1));
    // The bound of each value, by channel kind.
    let bounds: Vec<(f64, &str)> = h
        .channels
        .iter()
        .flatten()
        .map(|c| match c {
            BvhChannel::Position(_) => (MAX_LENGTH, "position"),
            BvhChannel::Rotation(_) => (MAX_ROTATION_DEG, "rotation (degrees)"),
        })
        .collect();
    let mut rows = 0usize;
    for (i, line) in lines.iter().enumerate().skip(first) {
        let line_no = i + 1;
        if line.trim().is_empty() {
            continue;
        }
        if rows == frames {
            return Err(ReadError::at_line(
                file,
                line_no,
                format!("more motion rows than 'Frames: {frames}'"),
            ));
        }
        let mut found = 0usize;
        for tok in line.split_whitespace() {
            found += 1;
            if found <= n {
                let (max, what) = bounds[found - 1];
                let v = parse_f64(tok)
                    .and_then(|v| check_range(v, max, what))
                    .map_err(|m| {
                        ReadError::at_line(file, line_no, format!("value {found}: {m}"))
                    })?;
                values.push(v);
            }
        }
        if found != n {
            return Err(ReadError::at_line(
                file,
                line_no,
                format!("expected {n} channel values, found {found}"),
            ));
        }
        rows += 1;
    }
    if rows < frames {
        return Err(ReadError::at_line(
            file,
            lines.len().max(1),
            format!("file ends after {rows} of {frames} motion rows ('Frames: {frames}')"),
        ));
    }
    Ok(values)
}

/// Turns channel rows into poses (degrees to radians, lengths scaled).
fn build(
    mut h: Hierarchy,
    header: MotionHeader,
    values: Vec<f64>,
    options: &BvhOptions,
) -> Result<BvhMotion, ReadError> {
    let s = options.scale;
    for j in &mut h.joints {
        j.offset *= s;
        j.end_site = j.end_site.map(|e| e * s);
    }
    let n = h.num_channels;
    let mut rows: Vec<&[f64]> = values.chunks_exact(n).collect();
    let skipped_tpose = options.skip_tpose
        && rows.len() >= 2
        && is_reference_pose(&h.channels, rows[0])
        && !is_reference_pose(&h.channels, rows[1]);
    if skipped_tpose {
        rows.remove(0);
    }
    let translated = h
        .channels
        .iter()
        .skip(1)
        .any(|c| c.iter().any(|c| matches!(c, BvhChannel::Position(_))));
    let frames = rows
        .iter()
        .map(|row| pose_from_row(&h, row, s, translated))
        .collect();
    let clip = SourceClip {
        skeleton: SourceSkeleton { joints: h.joints },
        animation: SourceAnimation {
            fps: snap_rate(1.0 / header.frame_time),
            frames,
            up_axis: UpAxis::Y,
        },
    };
    Ok(BvhMotion {
        clip,
        channels: h.channels,
        frame_time: header.frame_time,
        skipped_tpose,
    })
}

fn pose_from_row(h: &Hierarchy, row: &[f64], scale: f64, translated: bool) -> SourcePose {
    let mut k = 0;
    let mut rotations = Vec::with_capacity(h.joints.len());
    let mut translations = Vec::with_capacity(if translated { h.joints.len() } else { 0 });
    let mut root_translation = DVec3::ZERO;
    for (j, channels) in h.channels.iter().enumerate() {
        let mut r = DQuat::IDENTITY;
        let mut t = h.joints[j].offset;
        for c in channels {
            let v = row[k];
            k += 1;
            match *c {
                BvhChannel::Rotation(a) => r *= a.rotation(v.to_radians()),
                BvhChannel::Position(Axis::X) => t.x = v * scale,
                BvhChannel::Position(Axis::Y) => t.y = v * scale,
                BvhChannel::Position(Axis::Z) => t.z = v * scale,
            }
        }
        rotations.push(r.normalize());
        if j == 0 {
            root_translation = t;
        }
        if translated {
            translations.push(t);
        }
    }
    SourcePose {
        root_translation,
        local_rotations: rotations,
        local_translations: translated.then_some(translations),
    }
}
