//! glTF 2.0 reader (`.glb` and `.gltf`): a skin's joints as the skeleton, one animation
//! resampled at a fixed rate.
//!
//! * The skeleton is the chosen skin's `joints`; a joint's parent is its nearest ancestor node
//!   that is also a joint. The transforms of nodes that are not joints (ancestors of the root
//!   joint, or nodes between two joints) are folded in, so world joint positions are exactly
//!   those of the glTF node graph.
//! * Rest pose = the nodes' own TRS (not the inverse bind matrices). Joint frames are the nodes'
//!   frames: rest rotations are generally not identity.
//! * Animation channels drive node translation, rotation and scale with STEP, LINEAR (slerp for
//!   rotations) or CUBICSPLINE (Hermite with in/out tangents, rotations normalised) samplers;
//!   morph weights are ignored. Before the first and after the last key the end values hold.
//! * Node scale is supported through the world transforms: each joint's local translation is
//!   taken in its parent's (unscaled) frame, so positions stay exact for uniform scale; shear
//!   from non-uniform scale cannot be represented and is dropped.
//! * glTF is Y up, metres, quaternions x, y, z, w; [`GltfOptions::scale`] multiplies lengths.
//! * External buffers of a `.gltf` are read relative to the file by [`load`]; [`parse`] of bytes
//!   accepts GLB `BIN` chunks and `data:` URIs only.

mod container;
mod sampler;

use super::error::{read_file, Location, ReadError};
use super::snap_rate;
use crate::skeleton::{
    SourceAnimation, SourceClip, SourceJoint, SourcePose, SourceSkeleton, UpAxis,
};
use container::{Container, Expect};
use glam::{DAffine3, DQuat, DVec3};
use sampler::{Interpolation, Property, Sample, Track};
use std::path::Path;

/// Largest frames × joints a clip may have (bounds memory for absurd time ranges).
pub const MAX_JOINT_FRAMES: usize = 1 << 22;

/// Options of the glTF reader.
#[derive(Debug, Clone, PartialEq)]
pub struct GltfOptions {
    /// Name of the animation to read; `None` (default) takes the first.
    pub animation: Option<String>,
    /// Index of the skin whose joints form the skeleton (default 0).
    pub skin: usize,
    /// Output frame rate; `None` (default) uses the keyframe rate when the keys are (mostly)
    /// evenly spaced at 10–1000 Hz, else 30 Hz.
    pub fps: Option<f64>,
    /// Metres per file unit (default 1.0; glTF is in metres).
    pub scale: f64,
}

impl Default for GltfOptions {
    fn default() -> Self {
        GltfOptions {
            animation: None,
            skin: 0,
            fps: None,
            scale: 1.0,
        }
    }
}

/// A glTF animation read into the common representation.
#[derive(Debug, Clone, PartialEq)]
pub struct GltfMotion {
    /// Skeleton and resampled animation (metres, Y up). A file without animations gives one
    /// frame: the rest pose.
    pub clip: SourceClip,
    /// Index of the animation read (`None` when the file has none).
    pub animation_index: Option<usize>,
    /// Names of all animations in the file (`""` for unnamed ones).
    pub animation_names: Vec<String>,
    /// glTF node index of each joint.
    pub nodes: Vec<usize>,
    /// Animation time of frame 0, seconds (the earliest key).
    pub start_time: f64,
}

/// Reads a `.glb` or `.gltf` file (external buffers relative to its directory).
pub fn load(path: impl AsRef<Path>, options: &GltfOptions) -> Result<GltfMotion, ReadError> {
    let path = path.as_ref();
    let bytes = read_file(path)?;
    let base = path.parent().unwrap_or(Path::new("."));
    read(&bytes, &path.display().to_string(), Some(base), options)
}

/// Parses glTF bytes (GLB, or JSON with embedded `data:` buffers); `file_name` is only used
/// in error messages.
pub fn parse(
    bytes: &[u8],
    file_name: &str,
    options: &GltfOptions,
) -> Result<GltfMotion, ReadError> {
    read(bytes, file_name, None, options)
}

fn read(
    bytes: &[u8],
    file: &str,
    base: Option<&Path>,
    options: &GltfOptions,
) -> Result<GltfMotion, ReadError> {
    if !(options.scale.is_finite() && options.scale > 0.0) {
        return Err(ReadError::in_file(
            file,
            format!("scale {} must be positive", options.scale),
        ));
    }
    if let Some(fps) = options.fps.filter(|f| !(f.is_finite() && *f > 0.0)) {
        return Err(ReadError::in_file(
            file,
            format!("fps {fps} must be positive"),
        ));
    }
    let c = container::open(bytes, file, base)?;
    let rig = Rig::new(&c, options.skin)?;
    let animation_names: Vec<String> = c
        .doc
        .animations()
        .map(|a| a.name().unwrap_or("").to_string())
        .collect();
    let animation_index = select_animation(&c, &animation_names, options.animation.as_deref())?;
    let tracks = match animation_index {
        Some(a) => read_tracks(&c, &rig, a)?,
        None => Vec::new(),
    };
    let fps = options
        .fps
        .or_else(|| keyframe_rate(&tracks))
        .unwrap_or(30.0);
    let start = tracks
        .iter()
        .map(|t| t.times[0])
        .fold(f64::INFINITY, f64::min);
    let end = tracks
        .iter()
        .map(|t| t.times[t.times.len() - 1])
        .fold(f64::NEG_INFINITY, f64::max);
    let (start, span) = if tracks.is_empty() {
        (0.0, 0.0)
    } else {
        (start, end - start)
    };
    // f32 key times: allow a thousandth of a frame of rounding before dropping the last frame.
    let count = (span * fps + 1e-3).floor() + 1.0;
    let joint_frames = count * rig.joints.len() as f64;
    if joint_frames.is_nan() || joint_frames > MAX_JOINT_FRAMES as f64 {
        let item = format!("animations[{}]", animation_index.unwrap_or(0));
        let msg = format!(
            "{span} s at {fps} Hz for {} joints is too long",
            rig.joints.len()
        );
        return Err(ReadError::new(file, Location::Item(item), msg));
    }
    let mut frames = Vec::with_capacity(count as usize);
    for k in 0..count as usize {
        let t = start + k as f64 / fps;
        let mut trs = rig.rest.clone();
        for track in &tracks {
            let node = &mut trs[track.node];
            match (track.property, track.sample(t)) {
                (Property::Translation, Sample::Vector(v)) => node.t = v,
                (Property::Scale, Sample::Vector(v)) => node.s = v,
                (Property::Rotation, Sample::Rotation(q)) => node.r = q,
                _ => {}
            }
        }
        let pose = rig.pose(&trs, options.scale).map_err(|(node, what)| {
            let item = format!("nodes[{node}]");
            ReadError::new(file, Location::Item(item), format!("{what} at t = {t} s"))
        })?;
        frames.push(pose);
    }
    let rest_pose = rig.pose(&rig.rest, options.scale).map_err(|(node, what)| {
        ReadError::new(
            file,
            Location::Item(format!("nodes[{node}]")),
            format!("{what} at rest"),
        )
    })?;
    let skeleton = rig.skeleton(&rest_pose);
    Ok(GltfMotion {
        clip: SourceClip {
            skeleton,
            animation: SourceAnimation {
                fps,
                frames,
                up_axis: UpAxis::Y,
            },
        },
        animation_index,
        animation_names,
        nodes: rig.joints.clone(),
        start_time: start,
    })
}

/// A node's local translation, rotation and scale.
#[derive(Debug, Clone, Copy)]
struct Trs {
    t: DVec3,
    r: DQuat,
    s: DVec3,
}

impl Trs {
    fn affine(&self) -> DAffine3 {
        DAffine3::from_scale_rotation_translation(self.s, self.r, self.t)
    }
}

/// The skin's joints within the node graph.
struct Rig {
    /// Rest TRS of every node.
    rest: Vec<Trs>,
    /// Joint nodes in output order (parents first).
    joints: Vec<usize>,
    names: Vec<String>,
    /// Output index of each joint's parent joint.
    joint_parent: Vec<Option<usize>>,
    /// Per joint: the nodes from just below its parent joint (for the root: from the top of
    /// the node tree) down to the joint itself.
    chains: Vec<Vec<usize>>,
    /// Whether a node's transform affects a joint (it is on some chain).
    relevant: Vec<bool>,
}

impl Rig {
    fn new(c: &Container, skin_index: usize) -> Result<Rig, ReadError> {
        let file = c.file.as_str();
        let item = |path: String, msg: String| ReadError::new(file, Location::Item(path), msg);
        let n = c.doc.nodes().len();
        let children: Vec<Vec<usize>> = c
            .doc
            .nodes()
            .map(|nd| nd.children().map(|ch| ch.index()).collect())
            .collect();
        let mut parent: Vec<Option<usize>> = vec![None; n];
        let mut rest = Vec::with_capacity(n);
        for node in c.doc.nodes() {
            for child in node.children() {
                let ci = child.index();
                if ci == node.index() || parent[ci].replace(node.index()).is_some() {
                    let msg = format!("node {ci} has two parents or is its own child");
                    return Err(item(format!("nodes[{}].children", node.index()), msg));
                }
            }
            rest.push(node_trs(&node).ok_or_else(|| {
                item(
                    format!("nodes[{}]", node.index()),
                    "transform is not finite or is degenerate".into(),
                )
            })?);
        }
        let skins = c.doc.skins().len();
        let skin = c.doc.skins().nth(skin_index).ok_or_else(|| {
            item(
                "skins".into(),
                format!("file has {skins} skins; skin {skin_index} does not exist"),
            )
        })?;
        let mut is_joint = vec![false; n];
        for j in skin.joints() {
            if std::mem::replace(&mut is_joint[j.index()], true) {
                let msg = format!("node {} is listed twice", j.index());
                return Err(item(format!("skins[{skin_index}].joints"), msg));
            }
        }
        // Ancestor walks are bounded by the node count, so a cycle cannot loop forever.
        let ancestors = |start: usize| -> Result<Vec<usize>, ReadError> {
            let mut chain = Vec::new();
            let mut at = parent[start];
            while let Some(p) = at {
                if chain.len() > n {
                    return Err(item(
                        format!("nodes[{start}]"),
                        "node hierarchy has a cycle".into(),
                    ));
                }
                chain.push(p);
                at = parent[p];
            }
            Ok(chain)
        };
        let mut roots = Vec::new();
        for j in skin.joints() {
            if !ancestors(j.index())?.iter().any(|&a| is_joint[a]) {
                roots.push(j.index());
            }
        }
        if roots.len() != 1 {
            let msg = format!(
                "skin has {} root joints ({roots:?}); exactly one is required",
                roots.len()
            );
            return Err(item(format!("skins[{skin_index}]"), msg));
        }
        // Depth-first from the root joint: every joint's parent joint comes before it.
        let mut joints = Vec::new();
        let mut stack = vec![roots[0]];
        while let Some(node) = stack.pop() {
            if is_joint[node] {
                joints.push(node);
            }
            stack.extend(children[node].iter().rev());
        }
        let mut out_index = vec![usize::MAX; n];
        for (k, &j) in joints.iter().enumerate() {
            out_index[j] = k;
        }
        let mut joint_parent = Vec::with_capacity(joints.len());
        let mut chains = Vec::with_capacity(joints.len());
        let mut relevant = vec![false; n];
        for &j in &joints {
            let up = ancestors(j)?;
            let stop = up.iter().position(|&a| is_joint[a]);
            joint_parent.push(stop.map(|i| out_index[up[i]]));
            let mut chain: Vec<usize> = up[..stop.unwrap_or(up.len())].to_vec();
            chain.reverse();
            chain.push(j);
            for &node in &chain {
                relevant[node] = true;
            }
            chains.push(chain);
        }
        let node_names: Vec<Option<&str>> = c.doc.nodes().map(|nd| nd.name()).collect();
        let names = joints
            .iter()
            .map(|&j| node_names[j].map_or_else(|| format!("node{j}"), str::to_string))
            .collect();
        Ok(Rig {
            rest,
            joints,
            names,
            joint_parent,
            chains,
            relevant,
        })
    }

    /// The pose for node transforms `trs`: world transforms of the joints, then each joint
    /// relative to its parent joint's (unscaled) frame. Errors name a node whose world
    /// transform is degenerate.
    fn pose(&self, trs: &[Trs], scale: f64) -> Result<SourcePose, (usize, &'static str)> {
        let mut world: Vec<DAffine3> = Vec::with_capacity(self.joints.len());
        let mut rot = Vec::with_capacity(self.joints.len());
        let mut pos = Vec::with_capacity(self.joints.len());
        for (k, chain) in self.chains.iter().enumerate() {
            let mut w = self.joint_parent[k].map_or(DAffine3::IDENTITY, |p| world[p]);
            for &node in chain {
                w *= trs[node].affine();
            }
            let (s, r, t) = w.to_scale_rotation_translation();
            if !(s.is_finite() && r.is_finite() && t.is_finite()) || s.abs().min_element() < 1e-12 {
                return Err((self.joints[k], "degenerate world transform"));
            }
            world.push(w);
            rot.push(r.normalize());
            pos.push(t * scale);
        }
        let mut local_rotations = Vec::with_capacity(self.joints.len());
        let mut local_translations = Vec::with_capacity(self.joints.len());
        for k in 0..self.joints.len() {
            match self.joint_parent[k] {
                None => {
                    local_rotations.push(rot[k]);
                    local_translations.push(pos[k]);
                }
                Some(p) => {
                    let inv = rot[p].inverse();
                    local_rotations.push((inv * rot[k]).normalize());
                    local_translations.push(inv * (pos[k] - pos[p]));
                }
            }
        }
        Ok(SourcePose {
            root_translation: pos[0],
            local_rotations,
            local_translations: Some(local_translations),
        })
    }

    /// The skeleton whose offsets and rest rotations are those of `rest`.
    fn skeleton(&self, rest: &SourcePose) -> SourceSkeleton {
        let t = rest.local_translations.as_deref().unwrap_or(&[]);
        let joints = (0..self.joints.len())
            .map(|k| SourceJoint {
                name: self.names[k].clone(),
                parent: self.joint_parent[k],
                offset: t.get(k).copied().unwrap_or(DVec3::ZERO),
                rest_rotation: rest.local_rotations[k],
                end_site: None,
            })
            .collect();
        SourceSkeleton { joints }
    }
}

/// A node's rest TRS in f64 (a `matrix` is decomposed); `None` if not finite or degenerate.
fn node_trs(node: &::gltf::Node) -> Option<Trs> {
    let trs = match node.transform() {
        ::gltf::scene::Transform::Matrix { matrix } => {
            let cols = matrix.map(|c| c.map(f64::from));
            let m = glam::DMat4::from_cols_array_2d(&cols);
            let (s, r, t) = m.to_scale_rotation_translation();
            Trs { t, r, s }
        }
        ::gltf::scene::Transform::Decomposed {
            translation,
            rotation,
            scale,
        } => Trs {
            t: DVec3::from_array(translation.map(f64::from)),
            r: DQuat::from_array(rotation.map(f64::from)),
            s: DVec3::from_array(scale.map(f64::from)),
        },
    };
    let ok = trs.t.is_finite() && trs.s.is_finite() && trs.r.is_finite() && trs.r.length() > 1e-6;
    ok.then(|| Trs {
        r: trs.r.normalize(),
        ..trs
    })
}

fn select_animation(
    c: &Container,
    names: &[String],
    wanted: Option<&str>,
) -> Result<Option<usize>, ReadError> {
    let Some(wanted) = wanted else {
        return Ok((!names.is_empty()).then_some(0));
    };
    if let Some(i) = names.iter().position(|n| n == wanted) {
        return Ok(Some(i));
    }
    let listed: Vec<String> = names
        .iter()
        .enumerate()
        .map(|(i, n)| {
            if n.is_empty() {
                format!("#{i} (unnamed)")
            } else {
                format!("'{n}'")
            }
        })
        .collect();
    let available = if listed.is_empty() {
        "none".to_string()
    } else {
        listed.join(", ")
    };
    let msg = format!("no animation named '{wanted}'; available: {available}");
    Err(ReadError::new(
        &c.file,
        Location::Item("animations".into()),
        msg,
    ))
}

/// The channels of animation `a` that drive nodes affecting the joints.
fn read_tracks(c: &Container, rig: &Rig, a: usize) -> Result<Vec<Track>, ReadError> {
    let Some(anim) = c.doc.animations().nth(a) else {
        return Ok(Vec::new());
    };
    let mut tracks = Vec::new();
    for (k, channel) in anim.channels().enumerate() {
        let (node, property) = channel_target(c, a, k)?;
        let property = match property {
            ::gltf::animation::Property::Translation => Property::Translation,
            ::gltf::animation::Property::Rotation => Property::Rotation,
            ::gltf::animation::Property::Scale => Property::Scale,
            ::gltf::animation::Property::MorphTargetWeights => continue,
        };
        if !rig.relevant[node] {
            continue;
        }
        let sampler = channel.sampler();
        let item = format!("animations[{a}].samplers[{}]", sampler.index());
        let fail = |msg: String| ReadError::new(&c.file, Location::Item(item.clone()), msg);
        let interpolation = match sampler.interpolation() {
            ::gltf::animation::Interpolation::Step => Interpolation::Step,
            ::gltf::animation::Interpolation::Linear => Interpolation::Linear,
            ::gltf::animation::Interpolation::CubicSpline => Interpolation::CubicSpline,
        };
        let times: Vec<f64> = c
            .read(
                &sampler.input(),
                Expect {
                    dims: 1,
                    normalized_ok: false,
                },
            )?
            .iter()
            .map(|v| v.x)
            .collect();
        if times.windows(2).any(|w| w[1] < w[0]) {
            return Err(fail("key times decrease".into()));
        }
        let dims = if property == Property::Rotation { 4 } else { 3 };
        let expect = Expect {
            dims,
            normalized_ok: property == Property::Rotation,
        };
        let values = c.read(&sampler.output(), expect)?;
        let per_key = if interpolation == Interpolation::CubicSpline {
            3
        } else {
            1
        };
        if values.len() != times.len() * per_key {
            return Err(fail(format!(
                "output has {} elements for {} keys ({per_key} per key)",
                values.len(),
                times.len()
            )));
        }
        if property == Property::Rotation {
            let keys = values.iter().skip(per_key / 2).step_by(per_key);
            if keys.into_iter().any(|q| q.length() < 1e-6) {
                return Err(fail("a rotation key has zero length".into()));
            }
        }
        tracks.push(Track {
            node,
            property,
            interpolation,
            times,
            values,
        });
    }
    Ok(tracks)
}

/// The node and property of channel `k` of animation `a`, checked here: the `gltf` crate's
/// validation does not look at channel targets, and its accessors panic on an unknown
/// `target.path` or a `target.node` out of range.
fn channel_target(
    c: &Container,
    a: usize,
    k: usize,
) -> Result<(usize, ::gltf::animation::Property), ReadError> {
    use ::gltf::json::validation::Checked;
    let item = format!("animations[{a}].channels[{k}].target");
    let fail = |msg: String| ReadError::new(&c.file, Location::Item(item.clone()), msg);
    let json = c.doc.as_json();
    let target = &json.animations[a].channels[k].target;
    let node = target.node.value();
    if node >= json.nodes.len() {
        return Err(fail(format!(
            "node {node} does not exist (the file has {} nodes)",
            json.nodes.len()
        )));
    }
    match target.path {
        Checked::Valid(p) => Ok((node, p)),
        Checked::Invalid => Err(fail(format!(
            "unknown path (known: {})",
            ::gltf::json::animation::VALID_PROPERTIES.join(", ")
        ))),
    }
}

/// The keyframe rate: the highest `1 / dt` among tracks where at least 90 % of the key
/// intervals equal their median `dt` within 1 % (exporters bake at a rate, then may drop a
/// few keys), if it lies in 10–1000 Hz.
fn keyframe_rate(tracks: &[Track]) -> Option<f64> {
    let mut best: Option<f64> = None;
    for t in tracks {
        let mut dts: Vec<f64> = t.times.windows(2).map(|w| w[1] - w[0]).collect();
        if dts.is_empty() {
            continue;
        }
        dts.sort_by(f64::total_cmp);
        let median = dts[dts.len() / 2];
        let on_rate = dts
            .iter()
            .filter(|&&d| (d - median).abs() <= 0.01 * median)
            .count();
        if median > 0.0 && on_rate * 10 >= dts.len() * 9 {
            let rate = snap_rate(1.0 / median);
            best = Some(best.map_or(rate, |b: f64| b.max(rate)));
        }
    }
    best.filter(|r| (10.0..=1000.0).contains(r))
}
