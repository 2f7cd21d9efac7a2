//! Joint correspondence: which source joint drives which target body, from a mapping file or
//! from automatic name matching ([`super::names`]) completed from the skeleton's tree
//! ([`super::anatomy`]), with the reason for each choice.
//!
//! # Mapping file (TOML)
//! ```toml
//! # target body (as named in the MJCF) = source joint (as named in the mocap file)
//! [joints]
//! pelvis = "Hips"
//! left_thigh = "LeftUpLeg"
//!
//! [options]            # all optional
//! scale = 0.056        # source → target length factor (default: target / source leg length)
//! rest_pose = "skeleton"   # or "first_frame": which source pose the rest alignment uses
//! pin_feet = true      # foot-skate reduction on/off
//! ik_iterations = 8    # Levenberg–Marquardt iterations per frame (0 = no IK)
//! temporal = true      # temporal consistency, rigid pins, proportioned keypoints
//!                      # (false: the per-frame retarget of the study's clips)
//! in_place = false     # the source walks in place: root motion from its stance feet
//! ```
//! A file with a `[joints]` table replaces the automatic matching (names and structure alike,
//! nothing is derived): only the listed target bodies are driven. Unknown keys, unknown body
//! or joint names and wrong value types are errors that name the file and the key.

use super::anatomy::{self, DerivedJoint};
use super::names::{canonical_of, Canonical, JointMatch, Side};
use super::RetargetError;
use crate::skeleton::SourceSkeleton;
use serde::Deserialize;
use sim::Model;
use std::collections::BTreeMap;
use std::path::Path;

/// Largest mapping file read, bytes (the real ones are under 1 kB); the same limit as
/// manifests (`crate::manifest::MAX_MANIFEST_BYTES`).
pub const MAX_MAPPING_BYTES: u64 = 1 << 20;

/// Which source pose is the rest pose for the rest-pose alignment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum RestPose {
    /// The skeleton's own rest pose (offsets and rest rotations): T-pose for CMU BVH and ASF.
    #[default]
    Skeleton,
    /// The first frame of the animation.
    FirstFrame,
}

/// `[options]` of a mapping file; every field is optional.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapOptions {
    /// [`RetargetOptions::scale`](super::RetargetOptions::scale).
    pub scale: Option<f64>,
    /// [`RetargetOptions::rest_pose`](super::RetargetOptions::rest_pose).
    pub rest_pose: Option<RestPose>,
    /// [`RetargetOptions::pin_feet`](super::RetargetOptions::pin_feet).
    pub pin_feet: Option<bool>,
    /// [`RetargetOptions::ik_iterations`](super::RetargetOptions::ik_iterations).
    pub ik_iterations: Option<usize>,
    /// [`RetargetOptions::temporal`](super::RetargetOptions::temporal).
    pub temporal: Option<bool>,
    /// [`RetargetOptions::in_place`](super::RetargetOptions::in_place).
    pub in_place: Option<bool>,
}

/// A parsed mapping file.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MappingFile {
    /// Target body name → source joint name.
    #[serde(default)]
    pub joints: BTreeMap<String, String>,
    /// `[options]`: retarget options that override the defaults for this mapping.
    #[serde(default)]
    pub options: MapOptions,
}

impl MappingFile {
    /// Parses TOML text; `file` names the file in errors.
    pub fn parse(text: &str, file: &str) -> Result<Self, RetargetError> {
        toml::from_str(text).map_err(|e| RetargetError::Mapping {
            file: file.to_string(),
            message: e.message().to_string()
                + &e.span()
                    .map(|s| format!(" (line {})", line_of(text, s.start)))
                    .unwrap_or_default(),
        })
    }

    /// Reads and parses a mapping file.
    pub fn load(path: &Path) -> Result<Self, RetargetError> {
        let fail = |message: String| RetargetError::Mapping {
            file: path.display().to_string(),
            message,
        };
        let bytes = crate::readers::read_bounded(path, MAX_MAPPING_BYTES)
            .map_err(|e| fail(format!("cannot read: {e}")))?;
        let text = String::from_utf8(bytes).map_err(|e| fail(format!("not UTF-8 text: {e}")))?;
        Self::parse(&text, &path.display().to_string())
    }
}

fn line_of(text: &str, byte: usize) -> usize {
    text[..byte.min(text.len())].matches('\n').count() + 1
}

/// The role of each target body: the canonical joint at its origin. Parsed from the body
/// names like source names; a body named like `head` is the `Neck` role when no body is named
/// like a neck (the head body of the AMP humanoids rotates at the base of the neck).
pub fn target_roles(model: &Model) -> Vec<Option<Canonical>> {
    let mut roles: Vec<Option<Canonical>> = model
        .bodies
        .iter()
        .enumerate()
        .map(|(i, b)| if i == 0 { None } else { canonical_of(&b.name) })
        .collect();
    if !roles.contains(&Some(Canonical::Neck)) {
        for r in roles.iter_mut() {
            if *r == Some(Canonical::Head) {
                *r = Some(Canonical::Neck);
            }
        }
    }
    // The root body is the hips whatever its name.
    if let Some(first) = roles.get_mut(1) {
        if first.is_none() {
            *first = Some(Canonical::Hips);
        }
    }
    roles
}

/// Per target body: its role and the source joint that drives it.
#[derive(Debug, Clone, PartialEq)]
pub struct Correspondence {
    /// Per model body (index 0 = world, always `None`).
    pub role: Vec<Option<Canonical>>,
    /// Per model body: the source joint index.
    pub source: Vec<Option<usize>>,
    /// Source joint whose rotation gives the head orientation (the source `Head`, if any).
    pub head_source: Option<usize>,
    /// Source toe joints (left, right), for the foot direction.
    pub toe_source: [Option<usize>; 2],
    /// Per model body: the rule that chose its source and why (for the report).
    pub reason: Vec<Option<Reason>>,
    /// Points derived from the source joints, appended to the source skeleton as joints
    /// `skeleton.len()..` by [`anatomy::append`] (empty with a mapping file).
    pub derived: Vec<DerivedJoint>,
}

/// Why a target body is driven by its source (see [`super::report::Driver`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Reason {
    /// `name`, `chain`, `root`, `structure`, `derived` or `mapping file`.
    pub rule: String,
    /// What the rule matched, in words (shown in the report).
    pub why: String,
}

impl Correspondence {
    /// The target body of `role`, if the model has one that is driven.
    pub fn body(&self, role: Canonical) -> Option<usize> {
        (1..self.role.len()).find(|&b| self.role[b] == Some(role) && self.source[b].is_some())
    }

    /// The source joint of the body with `role`.
    pub fn source_of(&self, role: Canonical) -> Option<usize> {
        self.body(role).and_then(|b| self.source[b])
    }
}

/// Builds the correspondence from name matching and the skeleton's structure (`map` =
/// `None`) or from a mapping file, and checks that every required role is driven (the error
/// lists the missing ones and why the structural rules could not place them).
pub fn correspondence(
    model: &Model,
    skeleton: &SourceSkeleton,
    map: Option<&MappingFile>,
) -> Result<Correspondence, RetargetError> {
    let role = target_roles(model);
    let mut matched = super::names::match_skeleton(skeleton);
    let mut source = vec![None; model.bodies.len()];
    let mut reason = vec![None; model.bodies.len()];
    match map.filter(|m| !m.joints.is_empty()) {
        None => {
            anatomy::complete(skeleton, &mut matched);
            let missing: Vec<String> = matched
                .missing()
                .into_iter()
                .filter(|c| role.contains(&Some(*c)))
                .map(|c| c.label())
                .collect();
            if !missing.is_empty() {
                let notes = if matched.notes.is_empty() {
                    String::new()
                } else {
                    format!(" ({})", matched.notes.join("; "))
                };
                return Err(RetargetError::Unmatched(format!(
                    "no source joint matches the required joints [{}]{notes} (source joints: \
                     {}); give a mapping file with --map",
                    missing.join(", "),
                    skeleton
                        .joints
                        .iter()
                        .map(|j| j.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", ")
                )));
            }
            anatomy::check(skeleton, &matched).map_err(RetargetError::Unmatched)?;
            let full = anatomy::skeleton_with(skeleton, &matched.derived);
            for b in 1..model.bodies.len() {
                let Some(r) = role[b] else { continue };
                if let (Some(j), Some(how)) = (matched.get(r), matched.how.get(&r)) {
                    source[b] = Some(j);
                    reason[b] = Some(Reason {
                        rule: how.rule().to_string(),
                        why: how.describe(&full.joints[j].name),
                    });
                }
            }
        }
        Some(m) => {
            for (body, joint) in &m.joints {
                let b = model.body_id(body).ok_or_else(|| {
                    RetargetError::Unmatched(format!(
                        "mapping: model {:?} has no body {body:?}",
                        model.name
                    ))
                })?;
                let j = skeleton.joint_index(joint).ok_or_else(|| {
                    RetargetError::Unmatched(format!(
                        "mapping: source has no joint {joint:?} (for body {body:?})"
                    ))
                })?;
                source[b] = Some(j);
                reason[b] = Some(Reason {
                    rule: "mapping file".into(),
                    why: format!("mapping file: {body} = \"{joint}\""),
                });
            }
            // The head orientation and the toes still come from the names alone.
        }
    }
    let toe_source = [
        matched.get(Canonical::Toe(Side::Left)),
        matched.get(Canonical::Toe(Side::Right)),
    ];
    let head_source = matched.get(Canonical::Head);
    add_aux_reasons(skeleton, &matched, &role, &source, &mut reason);
    let c = Correspondence {
        role,
        source,
        head_source,
        toe_source,
        reason,
        derived: matched.derived,
    };
    let missing: Vec<String> = Canonical::required()
        .into_iter()
        .filter(|r| c.role.contains(&Some(*r)) && c.source_of(*r).is_none())
        .map(|r| r.label())
        .collect();
    if !missing.is_empty() {
        return Err(RetargetError::Unmatched(format!(
            "target bodies for [{}] have no source joint",
            missing.join(", ")
        )));
    }
    Ok(c)
}

/// Adds to the reasons of the neck body the joint that gives the head orientation, and to the
/// feet the toe that gives their direction.
fn add_aux_reasons(
    skeleton: &SourceSkeleton,
    matched: &JointMatch,
    role: &[Option<Canonical>],
    source: &[Option<usize>],
    reason: &mut [Option<Reason>],
) {
    let full = anatomy::skeleton_with(skeleton, &matched.derived);
    let describe = |c: Canonical| {
        let j = matched.get(c)?;
        let how = matched.how.get(&c)?;
        Some((j, how.short(&full.joints[j].name)))
    };
    for b in 0..role.len() {
        let (Some(r), Some(why)) = (role[b], reason[b].as_mut()) else {
            continue;
        };
        let aux = match r {
            Canonical::Neck => describe(Canonical::Head)
                .filter(|(j, _)| Some(*j) != source[b])
                .map(|(_, d)| format!("; head orientation from {d}")),
            Canonical::Foot(s) => describe(Canonical::Toe(s))
                .map(|(_, d)| format!("; foot direction towards the toe {d}")),
            _ => None,
        };
        if let Some(a) = aux {
            why.why += &a;
        }
    }
}
