//! Automatic joint matching by name: common rig naming conventions → canonical joints.
//!
//! A name is normalised in four steps:
//! 1. the namespace before the last `:` is dropped (`mixamorig:LeftUpLeg` → `LeftUpLeg`);
//! 2. it is lower-cased and split into tokens at `_`, `.`, `-` and spaces; the tokens `bip01`
//!    (any `bip` + digits), `skeleton`, `def`, `org`, `mch`, `mixamorig` (+ digits) and empty
//!    tokens are dropped (3ds Max `Bip01 L Thigh`, CesiumMan `Skeleton_arm_joint_R__2_`,
//!    Blender's `mixamorig_LeftArm`, Rigify `DEF-upper_arm.L`);
//! 3. the side is read from a token `l`/`left`/`r`/`right` (`thigh.L`, `upper_arm_r`,
//!    `Bip01 L Thigh`), else from a `left`/`right` prefix or suffix of the joined tokens
//!    (`LeftUpLeg`, `thigh_left`), else from a single-letter `l`/`r` prefix when the rest is a
//!    known alias (`lfemur`, `rShldr`);
//! 4. the remaining tokens, joined, are looked up in the alias table of [`Canonical`]
//!    (each alias has a priority: where several joints match one canonical joint, the
//!    highest-priority alias wins, then the joint nearest the root); a spine or neck segment
//!    numbered past the table (`spine_01` … `spine_05` of the Unreal mannequin, `Spine3`,
//!    Rigify `spine.003`, `neck_01`) ranks after every alias, lower numbers first.
//!
//! Chain rigs whose joints are numbered (CesiumMan / RiggedFigure `leg_joint_L_1` …
//! `leg_joint_L_5`, `arm_joint_R`, `arm_joint_R__2_`) are matched by depth: the joints of one
//! `(part, side)` chain, ordered by depth in the hierarchy, are the chain's canonical joints in
//! order (leg: thigh, shin, foot, toe; arm: upper arm, forearm, hand; torso: hips, spine; neck:
//! neck, head).
//!
//! **Rigify**: when a skeleton has `DEF-` bones, only they are matched (the `ORG-`, `MCH-` and
//! control bones of a generated rig are not the deforming skeleton); `MCH-` and `WGT-` bones
//! are never matched.
//!
//! **Ambiguity**: where the best alias of a canonical joint names several joints that are not
//! on one chain (two `hand.L` in different branches), the joint is not matched and the choice
//! is recorded in [`JointMatch::ambiguous`]: the retargeter refuses rather than guesses.
//!
//! What a name cannot identify (a hand that is only where finger chains meet, a neck that is
//! only where the arms branch off) is found from the tree by [`super::anatomy`].

use crate::skeleton::SourceSkeleton;
use std::collections::BTreeMap;

/// Body side.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Side {
    /// The subject's left (a token `l`/`left`, or a `left` prefix or suffix, in names).
    Left,
    /// The subject's right.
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
    ("ball", Canonical::Toe),
];

/// Unsided joints that may be numbered past the alias table (`spine_01`, `Spine3`, Rigify
/// `spine.003`, `neck_02`): core = prefix + digits.
const NUMBERED: &[(&str, Canonical)] = &[("spine", Canonical::Spine), ("neck", Canonical::Neck)];

/// Priority of the first numbered match (after every alias).
const NUMBERED_PRIORITY: usize = CENTRAL.len() + SIDED.len();
/// Priority of the first chain member (after every alias and numbered match).
const CHAIN_PRIORITY: usize = NUMBERED_PRIORITY + 1000;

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
    /// The side named by a side token, if any.
    pub side: Option<Side>,
    /// The remaining tokens, lower-cased and joined (step 4 looks it up in the alias table).
    pub core: String,
}

/// Normalises a joint name (steps 1–3 of the module docs).
pub fn parse_name(raw: &str) -> ParsedName {
    let base = raw.rsplit(':').next().unwrap_or(raw).to_lowercase();
    let mut side = None;
    let mut tokens = Vec::new();
    for t in base.split(['_', '.', '-', ' ']) {
        if dropped_token(t) {
            continue;
        }
        match t {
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

/// Tokens that carry no anatomy: empty, `skeleton`, Rigify's `def`/`org`/`mch`, 3ds Max's
/// `bip01` (`bip` + digits), Mixamo's `mixamorig` (+ digits, as Blender writes the namespace).
fn dropped_token(t: &str) -> bool {
    let numbered = |prefix: &str, min_digits: usize| {
        t.strip_prefix(prefix)
            .is_some_and(|d| d.len() >= min_digits && d.bytes().all(|b| b.is_ascii_digit()))
    };
    matches!(t, "" | "skeleton" | "def" | "org" | "mch")
        || numbered("bip", 1)
        || numbered("mixamorig", 0)
}

/// `spine_01` → (Spine, 1): a numbered spine or neck segment (see [`NUMBERED`]).
fn numbered(name: &ParsedName) -> Option<(Canonical, usize)> {
    if name.side.is_some() {
        return None;
    }
    NUMBERED.iter().find_map(|&(prefix, c)| {
        let digits = name.core.strip_prefix(prefix)?;
        let ok =
            !digits.is_empty() && digits.len() <= 4 && digits.bytes().all(|b| b.is_ascii_digit());
        ok.then(|| (c, digits.parse().unwrap_or(0)))
    })
}

/// True when `core` (a parsed name without its side) is an alias of a sided joint.
pub(crate) fn is_sided_alias(core: &str) -> bool {
    SIDED.iter().any(|(a, _)| *a == core)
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

/// How a canonical joint was found (the report says it for every target body).
#[derive(Debug, Clone, PartialEq)]
pub enum How {
    /// The joint's name is this alias of the canonical joint.
    Alias(&'static str),
    /// A spine or neck segment numbered past the alias table (`spine_03`).
    Numbered,
    /// Joint `k` (0-based, by depth) of the numbered `{part}_joint` chain.
    Chain {
        /// The chain's part token (`leg`, `arm`, `torso`, `neck`).
        part: String,
        /// The joint's position in the chain (0 = nearest the root).
        k: usize,
    },
    /// The root joint stands in: no joint is named like the hips.
    Root,
    /// Found from the skeleton's tree ([`super::anatomy`]); the text says how.
    Structure(String),
    /// A point derived from neighbouring joints ([`super::anatomy`]); the text says how.
    Derived(String),
}

impl How {
    /// The rule's short name in the report: `name`, `chain`, `root`, `structure`, `derived`.
    pub fn rule(&self) -> &'static str {
        match self {
            How::Alias(_) | How::Numbered => "name",
            How::Chain { .. } => "chain",
            How::Root => "root",
            How::Structure(_) => "structure",
            How::Derived(_) => "derived",
        }
    }

    /// Why `joint` (its name) is the canonical joint, for the report.
    pub fn describe(&self, joint: &str) -> String {
        match self {
            How::Alias(a) => format!("name match: {joint} (alias \"{a}\")"),
            How::Numbered => format!("name match: {joint} (numbered segment)"),
            How::Chain { part, k } => format!(
                "chain by depth: {joint} is joint {} of the numbered {part} chain",
                k + 1
            ),
            How::Root => format!("the root joint {joint} (no joint is named like the hips)"),
            How::Structure(t) => format!("structure: {joint} is {t}"),
            How::Derived(t) => format!("derived: {t}"),
        }
    }

    /// `joint (rule)`, for a joint named as an aside in another body's reason.
    pub fn short(&self, joint: &str) -> String {
        match self {
            How::Alias(_) | How::Numbered => format!("{joint} (name match)"),
            How::Chain { .. } => format!("{joint} (chain by depth)"),
            How::Root => format!("{joint} (the root)"),
            How::Structure(t) => format!("{joint} ({t})"),
            How::Derived(t) => format!("{joint} ({t})"),
        }
    }
}

/// One offer of a joint for a canonical joint: `(priority, depth, joint)`, smallest wins.
type Key = (usize, usize, usize);

/// The result of matching a skeleton: canonical joint → source joint index.
///
/// After [`super::anatomy::complete`], an index `≥ skeleton.len()` is the derived point
/// `derived[index − skeleton.len()]`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct JointMatch {
    /// The chosen joint of each matched canonical joint.
    pub joints: BTreeMap<Canonical, usize>,
    /// Every joint that matched `Spine`, root-most first.
    pub spine: Vec<usize>,
    /// How each matched canonical joint was found.
    pub how: BTreeMap<Canonical, How>,
    /// Canonical joints left unmatched because their best name fits several joints that are
    /// not on one chain (the candidates).
    pub ambiguous: BTreeMap<Canonical, Vec<usize>>,
    /// Points derived from the tree (see [`super::anatomy`]), appended as joints.
    pub derived: Vec<super::anatomy::DerivedJoint>,
    /// Why a structural rule could not place a joint (for the refusal message).
    pub notes: Vec<String>,
    /// The offers of `Spine` (the choice is redone when the hips or the neck move).
    pub(crate) spine_offers: Vec<(Key, How)>,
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

    /// Sets `c` to joint `j`, found as `how`.
    pub fn set(&mut self, c: Canonical, j: usize, how: How) {
        self.joints.insert(c, j);
        self.how.insert(c, how);
    }

    /// Chooses `Spine` among its offers: the best that is neither the hips nor `excluded`.
    pub(crate) fn choose_spine(&mut self, excluded: impl Fn(usize) -> bool) {
        let hips = self.get(Canonical::Hips);
        let best = self
            .spine_offers
            .iter()
            .filter(|(k, _)| Some(k.2) != hips && !excluded(k.2))
            .min_by_key(|(k, _)| *k)
            .cloned();
        // (depth, joint): root-most first.
        let mut spine: Vec<(usize, usize)> = self
            .spine_offers
            .iter()
            .map(|(k, _)| (k.1, k.2))
            .filter(|&(_, i)| Some(i) != hips && !excluded(i))
            .collect();
        spine.sort_unstable();
        spine.dedup();
        self.spine = spine.into_iter().map(|(_, i)| i).collect();
        match best {
            Some((k, how)) => self.set(Canonical::Spine, k.2, how),
            None => {
                self.joints.remove(&Canonical::Spine);
                self.how.remove(&Canonical::Spine);
            }
        }
    }
}

/// Which joints may be matched at all: with Rigify `DEF-` bones present only those; never
/// `MCH-` or `WGT-` bones.
pub fn candidates(skeleton: &SourceSkeleton) -> Vec<bool> {
    let prefix = |name: &str| {
        let base = name.rsplit(':').next().unwrap_or(name).to_ascii_lowercase();
        ["def", "org", "mch", "wgt"].into_iter().find(|p| {
            base.strip_prefix(p)
                .is_some_and(|r| r.starts_with(['-', '_', '.']))
        })
    };
    let has_def = skeleton
        .joints
        .iter()
        .any(|j| prefix(&j.name) == Some("def"));
    skeleton
        .joints
        .iter()
        .map(|j| match prefix(&j.name) {
            Some("def") => true,
            Some("mch" | "wgt") => false,
            _ => !has_def,
        })
        .collect()
}

/// True when `a` is `b` or an ancestor of `b`.
pub(crate) fn is_ancestor(skeleton: &SourceSkeleton, a: usize, mut b: usize) -> bool {
    loop {
        if a == b {
            return true;
        }
        match skeleton.joints.get(b).and_then(|j| j.parent) {
            Some(p) => b = p,
            None => return false,
        }
    }
}

/// Matches the joints of `skeleton` to canonical joints by name (see the module docs). The
/// root joint stands in for `Hips` when no joint is named like hips.
pub fn match_skeleton(skeleton: &SourceSkeleton) -> JointMatch {
    let depth = depths(skeleton);
    let allowed = candidates(skeleton);
    let mut offers: BTreeMap<Canonical, Vec<(Key, How)>> = BTreeMap::new();
    let mut chains: BTreeMap<(String, Option<Side>), Vec<usize>> = BTreeMap::new();
    let mut offer =
        |c: Canonical, key: Key, how: How| offers.entry(c).or_default().push((key, how));
    for (i, joint) in skeleton.joints.iter().enumerate() {
        if !allowed[i] {
            continue;
        }
        let name = parse_name(&joint.name);
        if let Some(found) = lookup(&name) {
            for (prio, c) in found {
                let alias = alias_at(name.side.is_some(), prio);
                offer(c, (prio, depth[i], i), How::Alias(alias));
            }
            continue;
        }
        if let Some((c, n)) = numbered(&name) {
            offer(c, (NUMBERED_PRIORITY + n, depth[i], i), How::Numbered);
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
            // Chain matches rank after every alias match.
            let how = How::Chain {
                part: part.clone(),
                k,
            };
            offer(c, (CHAIN_PRIORITY + k, depth[i], i), how);
        }
    }
    let mut m = JointMatch::default();
    for (c, mut list) in offers {
        list.sort_by_key(|(k, _)| *k);
        if c == Canonical::Spine {
            m.spine_offers = list;
            continue;
        }
        let best = list[0].0 .0;
        let tied: Vec<usize> = list
            .iter()
            .filter(|(k, _)| k.0 == best)
            .map(|(k, _)| k.2)
            .collect();
        // Tied joints on one chain (one an ancestor of the others) resolve to the root-most;
        // tied joints in different branches are ambiguous.
        let one_chain = tied.iter().all(|&a| {
            tied.iter()
                .all(|&b| is_ancestor(skeleton, a, b) || is_ancestor(skeleton, b, a))
        });
        if one_chain {
            let (k, how) = list.swap_remove(0);
            m.set(c, k.2, how);
        } else {
            m.ambiguous.insert(c, tied);
        }
    }
    if !skeleton.is_empty()
        && !m.joints.contains_key(&Canonical::Hips)
        && !m.ambiguous.contains_key(&Canonical::Hips)
    {
        m.set(Canonical::Hips, 0, How::Root);
    }
    m.choose_spine(|_| false);
    m
}

/// The alias text at priority `prio` of the sided or unsided table.
fn alias_at(sided: bool, prio: usize) -> &'static str {
    if sided {
        SIDED[prio].0
    } else {
        CENTRAL[prio].0
    }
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

    #[test]
    fn namespaces_prefixes_toes_and_numbered_segments() {
        let first = |n: &str| canon(n).map(|v| v[0].1);
        // Blender writes Mixamo's namespace with `_`; Rigify and 3ds Max prefixes.
        assert_eq!(first("mixamorig_LeftArm"), Some(Canonical::Arm(Side::Left)));
        assert_eq!(
            first("mixamorig1:LeftArm"),
            Some(Canonical::Arm(Side::Left))
        );
        assert_eq!(
            first("DEF-forearm.R"),
            Some(Canonical::ForeArm(Side::Right))
        );
        assert_eq!(first("ORG-shin.L"), Some(Canonical::Leg(Side::Left)));
        assert_eq!(first("Bip002 R Hand"), Some(Canonical::Hand(Side::Right)));
        // Unreal's ball and numbered spine / neck.
        assert_eq!(first("ball_l"), Some(Canonical::Toe(Side::Left)));
        let num = |n: &str| numbered(&parse_name(n));
        assert_eq!(num("spine_03"), Some((Canonical::Spine, 3)));
        assert_eq!(num("DEF-spine.006"), Some((Canonical::Spine, 6)));
        assert_eq!(num("Spine5"), Some((Canonical::Spine, 5)));
        assert_eq!(num("neck_02"), Some((Canonical::Neck, 2)));
        assert_eq!(num("spine_01_l"), None);
        // Twist and IK bones match nothing.
        assert_eq!(first("upperarm_twist_01_l"), None);
        assert_eq!(first("ik_hand_l"), None);
    }

    #[test]
    fn rigify_matches_only_deform_bones_and_ties_in_two_branches_are_ambiguous() {
        use crate::skeleton::SourceJoint;
        use glam::{DQuat, DVec3};
        let joint = |name: &str, parent: Option<usize>| SourceJoint {
            name: name.into(),
            parent,
            offset: DVec3::Y,
            rest_rotation: DQuat::IDENTITY,
            end_site: None,
        };
        let sk = SourceSkeleton {
            joints: vec![
                joint("root", None),
                joint("DEF-spine", Some(0)),
                joint("ORG-hand.L", Some(0)),
                joint("MCH-hand.L", Some(0)),
                joint("hand.L", Some(0)),
                joint("DEF-hand.L", Some(1)),
                joint("DEF-foot.L", Some(1)),
                joint("DEF-foot.L", Some(1)),
            ],
        };
        assert_eq!(
            candidates(&sk),
            vec![false, true, false, false, false, true, true, true]
        );
        let m = match_skeleton(&sk);
        assert_eq!(m.get(Canonical::Hand(Side::Left)), Some(5));
        assert_eq!(m.get(Canonical::Foot(Side::Left)), None);
        assert_eq!(
            m.ambiguous.get(&Canonical::Foot(Side::Left)),
            Some(&vec![6, 7])
        );
        // The root is not a candidate, but it still stands in for the hips.
        assert_eq!(m.get(Canonical::Hips), Some(0));
        assert_eq!(m.how.get(&Canonical::Hips), Some(&How::Root));
    }
}
