//! Automatic joint matching by name: common rig naming conventions → canonical joints.
//!
//! A name is normalised in four steps:
//! 1. the namespace before the last `:` is dropped (`mixamorig:LeftUpLeg` → `LeftUpLeg`);
//! 2. it is lower-cased and split into tokens at `_`, `.`, `-` and spaces; the tokens `bip01`,
//!    `bip001`, `skeleton`, `def` and empty tokens are dropped (3ds Max `Bip01 L Thigh`,
//!    CesiumMan `Skeleton_arm_joint_R__2_`);
//! 3. the side is read from a token `l`/`left`/`r`/`right` (`thigh.L`, `upper_arm_r`,
//!    `Bip01 L Thigh`), else from a `left`/`right` prefix or suffix of the joined tokens
//!    (`LeftUpLeg`, `thigh_left`), else from a single-letter `l`/`r` prefix when the rest is a
//!    known alias (`lfemur`, `rShldr`);
//! 4. the remaining tokens, joined, are looked up in the alias table of [`Canonical`]
//!    (each alias has a priority: where several joints match one canonical joint, the
//!    highest-priority alias wins, then the joint nearest the root).
//!
//! Chain rigs whose joints are numbered (CesiumMan / RiggedFigure `leg_joint_L_1` …
//! `leg_joint_L_5`, `arm_joint_R`, `arm_joint_R__2_`) are matched by depth: the joints of one
//! `(part, side)` chain, ordered by depth in the hierarchy, are the chain's canonical joints in
//! order (leg: thigh, shin, foot, toe; arm: upper arm, forearm, hand; torso: hips, spine; neck:
//! neck, head).

use crate::skeleton::SourceSkeleton;
use std::collections::BTreeMap;

/// Body side.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Side {
    Left,
    Right,
}

/// The canonical joints the retargeter uses. A joint is identified with the point where it
/// rotates (its origin), e.g. `UpLeg` is the hip joint and `Leg` the knee.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Canonical {
    /// Pelvis / root.
    Hips,
    /// Lower or upper spine (the abdomen joint; several may match, see [`JointMatch::spine`]).
    Spine,
    /// Base of the neck.
    Neck,
    /// Head (top of the neck).
    Head,
    /// Clavicle / collar.
    Clavicle(Side),
    /// Shoulder joint (upper arm).
    Arm(Side),
    /// Elbow joint (forearm).
    ForeArm(Side),
    /// Wrist joint (hand).
    Hand(Side),
    /// Hip joint (thigh).
    UpLeg(Side),
    /// Knee joint (shin).
    Leg(Side),
    /// Ankle joint (foot).
    Foot(Side),
    /// Toe joint.
    Toe(Side),
}

impl Canonical {
    /// A readable name such as `left_upleg`.
    pub fn label(self) -> String {
        let side = |s: Side| if s == Side::Left { "left" } else { "right" };
        match self {
            Canonical::Hips => "hips".into(),
            Canonical::Spine => "spine".into(),
            Canonical::Neck => "neck".into(),
            Canonical::Head => "head".into(),
            Canonical::Clavicle(s) => format!("{}_clavicle", side(s)),
            Canonical::Arm(s) => format!("{}_arm", side(s)),
            Canonical::ForeArm(s) => format!("{}_forearm", side(s)),
            Canonical::Hand(s) => format!("{}_hand", side(s)),
            Canonical::UpLeg(s) => format!("{}_upleg", side(s)),
            Canonical::Leg(s) => format!("{}_leg", side(s)),
            Canonical::Foot(s) => format!("{}_foot", side(s)),
            Canonical::Toe(s) => format!("{}_toe", side(s)),
        }
    }

    /// The canonical joints the retargeter needs (the others are optional).
    pub fn required() -> Vec<Canonical> {
        let mut v = vec![Canonical::Hips, Canonical::Neck];
        for s in [Side::Left, Side::Right] {
            v.extend([
                Canonical::Arm(s),
                Canonical::ForeArm(s),
                Canonical::Hand(s),
                Canonical::UpLeg(s),
                Canonical::Leg(s),
                Canonical::Foot(s),
            ]);
        }
        v
    }
}

/// Aliases of the unsided joints, in priority order.
const CENTRAL: &[(&str, Canonical)] = &[
    ("hips", Canonical::Hips),
    ("hip", Canonical::Hips),
    ("pelvis", Canonical::Hips),
    ("root", Canonical::Hips),
    ("spine", Canonical::Spine),
    ("spine1", Canonical::Spine),
    ("spine2", Canonical::Spine),
    ("spine001", Canonical::Spine),
    ("spine002", Canonical::Spine),
    ("chest", Canonical::Spine),
    ("chest2", Canonical::Spine),
    ("upperback", Canonical::Spine),
    ("lowerback", Canonical::Spine),
    ("thorax", Canonical::Spine),
    ("abdomen", Canonical::Spine),
    ("torso", Canonical::Spine),
    ("waist", Canonical::Spine),
    ("lowerneck", Canonical::Neck),
    ("neck", Canonical::Neck),
    ("neck1", Canonical::Neck),
    ("head", Canonical::Head),
];

/// Aliases of the sided joints (side removed), in priority order per canonical joint.
type Sided = fn(Side) -> Canonical;
const SIDED: &[(&str, Sided)] = &[
    ("collar", Canonical::Clavicle),
    ("clavicle", Canonical::Clavicle),
    ("shoulder", Canonical::Clavicle),
    ("arm", Canonical::Arm),
    ("upperarm", Canonical::Arm),
    ("humerus", Canonical::Arm),
    ("shldr", Canonical::Arm),
    ("shoulder", Canonical::Arm),
    ("forearm", Canonical::ForeArm),
    ("lowerarm", Canonical::ForeArm),
    ("radius", Canonical::ForeArm),
    ("elbow", Canonical::ForeArm),
    ("wrist", Canonical::Hand),
    ("hand", Canonical::Hand),
    ("upleg", Canonical::UpLeg),
    ("thigh", Canonical::UpLeg),
    ("femur", Canonical::UpLeg),
    ("upperleg", Canonical::UpLeg),
    ("hip", Canonical::UpLeg),
    ("leg", Canonical::Leg),
    ("shin", Canonical::Leg),
    ("tibia", Canonical::Leg),
    ("calf", Canonical::Leg),
    ("lowerleg", Canonical::Leg),
    ("knee", Canonical::Leg),
    ("foot", Canonical::Foot),
    ("ankle", Canonical::Foot),
    ("toebase", Canonical::Toe),
    ("toe", Canonical::Toe),
    ("toes", Canonical::Toe),
    ("toe0", Canonical::Toe),
];

/// Numbered chains (`{part}joint{n}`): the canonical joints of the chain in depth order.
fn chain(part: &str, side: Option<Side>) -> Option<Vec<Canonical>> {
    match (part, side) {
        ("leg", Some(s)) => Some(vec![
            Canonical::UpLeg(s),
            Canonical::Leg(s),
            Canonical::Foot(s),
            Canonical::Toe(s),
        ]),
        ("arm", Some(s)) => Some(vec![
            Canonical::Arm(s),
            Canonical::ForeArm(s),
            Canonical::Hand(s),
        ]),
        ("torso", None) => Some(vec![Canonical::Hips, Canonical::Spine, Canonical::Spine]),
        ("neck", None) => Some(vec![Canonical::Neck, Canonical::Head]),
        _ => None,
    }
}

/// A name split into its side and the joined remaining tokens (see the module docs).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParsedName {
    pub side: Option<Side>,
    pub core: String,
}

/// Normalises a joint name (steps 1–3 of the module docs).
pub fn parse_name(raw: &str) -> ParsedName {
    let base = raw.rsplit(':').next().unwrap_or(raw).to_lowercase();
    let mut side = None;
    let mut tokens = Vec::new();
    for t in base.split(['_', '.', '-', ' ']) {
        match t {
            "" | "bip01" | "bip001" | "skeleton" | "def" => {}
            "l" | "left" if side.is_none() => side = Some(Side::Left),
            "r" | "right" if side.is_none() => side = Some(Side::Right),
            _ => tokens.push(t),
        }
    }
    let mut core: String = tokens.concat();
    if side.is_none() {
        for (word, s) in [("left", Side::Left), ("right", Side::Right)] {
            if let Some(rest) = core.strip_prefix(word) {
                side = Some(s);
                core = rest.to_string();
                break;
            }
            if let Some(rest) = core.strip_suffix(word) {
                side = Some(s);
                core = rest.to_string();
                break;
            }
        }
    }
    if side.is_none()
        && lookup(&ParsedName {
            side: None,
            core: core.clone(),
        })
        .is_none()
    {
        for (letter, s) in [('l', Side::Left), ('r', Side::Right)] {
            if let Some(rest) = core.strip_prefix(letter) {
                if SIDED.iter().any(|(a, _)| *a == rest) {
                    side = Some(s);
                    core = rest.to_string();
                    break;
                }
            }
        }
    }
    ParsedName { side, core }
}

/// The best canonical joint for one name (highest-priority alias), ignoring numbered chains.
pub fn canonical_of(raw: &str) -> Option<Canonical> {
    lookup(&parse_name(raw)).map(|v| v[0].1)
}

/// The canonical joints a parsed name may be, with the alias priority (lower is better).
fn lookup(name: &ParsedName) -> Option<Vec<(usize, Canonical)>> {
    let found: Vec<(usize, Canonical)> = match name.side {
        None => CENTRAL
            .iter()
            .enumerate()
            .filter(|(_, (a, _))| *a == name.core)
            .map(|(i, (_, c))| (i, *c))
            .collect(),
        Some(s) => SIDED
            .iter()
            .enumerate()
            .filter(|(_, (a, _))| *a == name.core)
            .map(|(i, (_, c))| (i, c(s)))
            .collect(),
    };
    (!found.is_empty()).then_some(found)
}

/// The result of matching a skeleton: canonical joint → source joint index.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct JointMatch {
    /// The chosen joint of each matched canonical joint.
    pub joints: BTreeMap<Canonical, usize>,
    /// Every joint that matched `Spine`, root-most first (the retargeter picks one by height).
    pub spine: Vec<usize>,
}

impl JointMatch {
    /// The source joint of `c`, if matched.
    pub fn get(&self, c: Canonical) -> Option<usize> {
        self.joints.get(&c).copied()
    }

    /// The required canonical joints (see [`Canonical::required`]) that are not matched.
    pub fn missing(&self) -> Vec<Canonical> {
        Canonical::required()
            .into_iter()
            .filter(|c| !self.joints.contains_key(c))
            .collect()
    }
}

/// Matches the joints of `skeleton` to canonical joints by name (see the module docs). The
/// root joint stands in for `Hips` when no joint is named like hips.
pub fn match_skeleton(skeleton: &SourceSkeleton) -> JointMatch {
    let depth = depths(skeleton);
    // (priority, depth, joint) per canonical joint; the smallest wins.
    let mut best: BTreeMap<Canonical, (usize, usize, usize)> = BTreeMap::new();
    let mut spine = Vec::new();
    let mut chains: BTreeMap<(String, Option<Side>), Vec<usize>> = BTreeMap::new();
    let mut offer = |c: Canonical, key: (usize, usize, usize)| {
        let e = best.entry(c).or_insert(key);
        if key < *e {
            *e = key;
        }
    };
    for (i, joint) in skeleton.joints.iter().enumerate() {
        let name = parse_name(&joint.name);
        if let Some(found) = lookup(&name) {
            for (prio, c) in found {
                if c == Canonical::Spine {
                    spine.push(i);
                }
                offer(c, (prio, depth[i], i));
            }
            continue;
        }
        let part = name.core.trim_end_matches(|c: char| c.is_ascii_digit());
        if let Some(p) = part.strip_suffix("joint") {
            if chain(p, name.side).is_some() {
                chains
                    .entry((p.to_string(), name.side))
                    .or_default()
                    .push(i);
            }
        }
    }
    for ((part, side), mut members) in chains {
        members.sort_by_key(|&i| (depth[i], i));
        let roles = chain(&part, side).unwrap_or_default();
        for (k, (&i, &c)) in members.iter().zip(roles.iter()).enumerate() {
            if c == Canonical::Spine {
                spine.push(i);
            }
            // Chain matches rank after every alias match.
            offer(c, (SIDED.len() + CENTRAL.len() + k, depth[i], i));
        }
    }
    let mut joints: BTreeMap<Canonical, usize> =
        best.into_iter().map(|(c, (_, _, i))| (c, i)).collect();
    if !skeleton.is_empty() {
        joints.entry(Canonical::Hips).or_insert(0);
    }
    if let Some(&h) = joints.get(&Canonical::Hips) {
        spine.retain(|&i| i != h);
    }
    spine.sort_by_key(|&i| (depth[i], i));
    spine.dedup();
    if let Some(&s) = spine.first() {
        joints.entry(Canonical::Spine).or_insert(s);
    }
    JointMatch { joints, spine }
}

fn depths(skeleton: &SourceSkeleton) -> Vec<usize> {
    let mut d = vec![0; skeleton.len()];
    for (i, j) in skeleton.joints.iter().enumerate() {
        if let Some(p) = j.parent {
            d[i] = d[p] + 1;
        }
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    fn canon(name: &str) -> Option<Vec<(usize, Canonical)>> {
        lookup(&parse_name(name))
    }

    #[test]
    fn conventions() {
        let first = |n: &str| canon(n).map(|v| v[0].1);
        assert_eq!(
            first("mixamorig:LeftUpLeg"),
            Some(Canonical::UpLeg(Side::Left))
        );
        assert_eq!(first("thigh.R"), Some(Canonical::UpLeg(Side::Right)));
        assert_eq!(first("upper_arm.L"), Some(Canonical::Arm(Side::Left)));
        assert_eq!(first("Bip01 L Calf"), Some(Canonical::Leg(Side::Left)));
        assert_eq!(first("lfemur"), Some(Canonical::UpLeg(Side::Left)));
        assert_eq!(first("rShldr"), Some(Canonical::Arm(Side::Right)));
        assert_eq!(first("foot_l"), Some(Canonical::Foot(Side::Left)));
        assert_eq!(first("lowerback"), Some(Canonical::Spine));
        assert_eq!(first("Bip01 Pelvis"), Some(Canonical::Hips));
        assert_eq!(first("LHipJoint"), None);
    }
}
