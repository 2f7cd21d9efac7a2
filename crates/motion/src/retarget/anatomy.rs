//! Completing a name match from the skeleton's tree: the joints no name identifies, found or
//! derived from their neighbours where the anatomy leaves one answer, and the checks that the
//! match is a standing biped.
//!
//! Every rule runs only for a canonical joint that the names ([`super::names`]) left unmatched
//! and not ambiguous, so a rig whose names say everything maps exactly as by its names alone.
//! In order:
//! 1. **Hips**, when only the root stood in: the nearest common ancestor of the two up-legs.
//! 2. **A joint between two found ones** (upper arm between clavicle and forearm, forearm
//!    between upper arm and hand, shin between thigh and foot): the one joint on the path.
//! 3. **Hand**, below a found forearm:
//!    - the forearm has one child: that joint, the end of the arm chain (the wrist; e.g. a
//!      palm bone whose children are the finger chains);
//!    - several children (finger chains, palm bones and a thumb hanging from the forearm): the
//!      point where they meet, the mean of their origins, as a *derived joint* carried by the
//!      forearm; refused when two of those children branch themselves (two candidate hands);
//!    - none: the forearm's end site (BVH), else refused.
//! 4. **Foot**, below a found shin: its one child or its end site; refused when that child is
//!    a toe or ball bone (no ankle) or when the shin has several children.
//! 5. **Toe** (optional): the found foot's one child.
//! 6. **Neck**: `C` = where the arm chains branch off (the nearest common ancestor of the
//!    clavicles, else of the upper arms). Its one *central* child (no side, not an arm chain,
//!    not towards the legs) is the neck, unless that child is the head; then, and when `C` has
//!    no central child, the neck is derived: the mean of the two arm chains' origins at `C`,
//!    the base of the neck (where CMU puts its neck joint). Several central children: refused.
//!    Spine joints at or above a neck found this way are no longer spine (Rigify names its
//!    neck and head `spine.004` … `spine.006`).
//! 7. **Head** (optional): the end of the neck's chain, followed while each joint has exactly
//!    one child.
//!
//! *Helper* joints never count as children or candidates: twist and roll bones, IK, pole and
//! target bones, limb segments named after their parent (Rigify `forearm.L.001`) and the
//! bones [`names::candidates`] excludes (a Rigify rig's non-`DEF-` bones).
//!
//! A derived point is appended to the source skeleton as a joint ([`append`]): a child of the
//! joint that carries it, with the identity rotation and, in every frame, the mean of the listed
//! joints' translations, so its world position is exactly the mean of theirs.
//!
//! [`check`] then refuses matches that are not a standing biped: limb joints out of chain order
//! (a hand not below its forearm), or a trunk more than [`MAX_TRUNK_TILT_DEG`] from the legs'
//! direction in the rest pose (a quadruped named like a humanoid).

use super::names::{self, is_ancestor, parse_name, Canonical, How, JointMatch, ParsedName, Side};
use crate::skeleton::{SourceClip, SourceJoint, SourceSkeleton};
use glam::{DQuat, DVec3};

/// Largest angle (degrees) between the trunk (hip midpoint → neck) and the legs' up direction
/// (feet midpoint → hip midpoint) in the rest pose. The humanoids of ../shared/data measure
/// 0.4°–10.4° (CMU BVH and ASF, DAZ, 3ds Max, CesiumMan, RiggedFigure), Fox.glb with humanoid
/// names 72°.
pub const MAX_TRUNK_TILT_DEG: f64 = 45.0;

/// A point derived from neighbouring joints, appended to the source skeleton as a joint.
#[derive(Debug, Clone, PartialEq)]
pub struct DerivedJoint {
    /// Its name in the report: the canonical label in angle brackets, e.g. `<left_hand>`.
    pub name: String,
    /// The joint that carries it.
    pub parent: usize,
    /// Where it is in the parent's frame.
    pub point: DerivedPoint,
}

/// Where a [`DerivedJoint`] sits in its parent's frame.
#[derive(Debug, Clone, PartialEq)]
pub enum DerivedPoint {
    /// The mean of these children's origins (their translations, frame by frame).
    MeanOf(Vec<usize>),
    /// The parent's end site.
    EndSite,
}

impl DerivedJoint {
    /// The translation in the parent's frame, from the children's translations `t`.
    fn translation(&self, skeleton: &SourceSkeleton, t: impl Fn(usize) -> DVec3) -> DVec3 {
        match &self.point {
            DerivedPoint::MeanOf(js) => {
                js.iter().map(|&j| t(j)).sum::<DVec3>() / js.len().max(1) as f64
            }
            DerivedPoint::EndSite => skeleton.joints[self.parent].end_site.unwrap_or(DVec3::ZERO),
        }
    }
}

/// `skeleton` with the derived joints appended (rest offsets from the skeleton's offsets).
pub fn skeleton_with(skeleton: &SourceSkeleton, derived: &[DerivedJoint]) -> SourceSkeleton {
    let mut out = skeleton.clone();
    for d in derived {
        let offset = d.translation(skeleton, |j| skeleton.joints[j].offset);
        out.joints.push(SourceJoint {
            name: d.name.clone(),
            parent: Some(d.parent),
            offset,
            rest_rotation: DQuat::IDENTITY,
            end_site: None,
        });
    }
    out
}

/// `clip` with the derived joints appended to its skeleton and to every frame; unchanged when
/// there are none.
pub fn append(mut clip: SourceClip, derived: &[DerivedJoint]) -> SourceClip {
    if derived.is_empty() {
        return clip;
    }
    let skeleton = skeleton_with(&clip.skeleton, derived);
    for f in &mut clip.animation.frames {
        for d in derived {
            f.local_rotations.push(DQuat::IDENTITY);
            if let Some(t) = &mut f.local_translations {
                let v = d.translation(&clip.skeleton, |j| t[j]);
                t.push(v);
            }
        }
    }
    clip.skeleton = skeleton;
    clip
}

/// The tree as the rules see it: parsed names and the children of each joint, helpers aside.
struct Tree<'a> {
    sk: &'a SourceSkeleton,
    parsed: Vec<ParsedName>,
    helper: Vec<bool>,
    children: Vec<Vec<usize>>,
}

impl<'a> Tree<'a> {
    fn new(sk: &'a SourceSkeleton) -> Self {
        let allowed = names::candidates(sk);
        let parsed: Vec<ParsedName> = sk.joints.iter().map(|j| parse_name(&j.name)).collect();
        let helper: Vec<bool> = (0..sk.len())
            .map(|i| {
                let core = parsed[i].core.as_str();
                let segment = sk.joints[i].parent.is_some_and(|p| {
                    let pc = &parsed[p];
                    pc.side.is_some()
                        && pc.side == parsed[i].side
                        && names::is_sided_alias(&pc.core)
                        && core
                            .strip_prefix(pc.core.as_str())
                            .is_some_and(|d| !d.is_empty() && d.bytes().all(|b| b.is_ascii_digit()))
                });
                !allowed[i]
                    || segment
                    || ["twist", "roll", "pole", "target", "helper"]
                        .iter()
                        .any(|w| core.contains(w))
                    || core.starts_with("ik")
                    || core.ends_with("ik")
            })
            .collect();
        let mut children = vec![Vec::new(); sk.len()];
        for (i, j) in sk.joints.iter().enumerate() {
            if let (Some(p), false) = (j.parent, helper[i]) {
                children[p].push(i);
            }
        }
        Tree {
            sk,
            parsed,
            helper,
            children,
        }
    }

    fn name(&self, j: usize) -> &str {
        &self.sk.joints[j].name
    }

    fn names(&self, js: &[usize]) -> String {
        js.iter()
            .map(|&j| self.name(j))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// The child of `a` on the way down to its descendant `b`.
    fn child_towards(&self, a: usize, mut b: usize) -> Option<usize> {
        while let Some(p) = self.sk.joints[b].parent {
            if p == a {
                return Some(b);
            }
            b = p;
        }
        None
    }

    /// Nearest common ancestor of `a` and `b`.
    fn common_ancestor(&self, a: usize, b: usize) -> Option<usize> {
        let mut x = Some(a);
        while let Some(j) = x {
            if is_ancestor(self.sk, j, b) {
                return Some(j);
            }
            x = self.sk.joints[j].parent;
        }
        None
    }
}

/// Runs the rules of the module docs on `m`, which holds the name match of `skeleton`.
pub fn complete(skeleton: &SourceSkeleton, m: &mut JointMatch) {
    let t = Tree::new(skeleton);
    let n = skeleton.len();
    let free =
        |m: &JointMatch, c: Canonical| !m.joints.contains_key(&c) && !m.ambiguous.contains_key(&c);
    for (c, js) in &m.ambiguous {
        m.notes.push(format!(
            "{} is ambiguous: {} are named alike in different branches",
            c.label(),
            t.names(js)
        ));
    }
    let sides = [Side::Left, Side::Right];

    // 1. Hips where the legs meet.
    if m.how.get(&Canonical::Hips) == Some(&How::Root) {
        let legs = (
            m.get(Canonical::UpLeg(Side::Left)),
            m.get(Canonical::UpLeg(Side::Right)),
        );
        if let (Some(l), Some(r)) = legs {
            if let Some(a) = t.common_ancestor(l, r).filter(|&a| a != l && a != r) {
                let text = format!(
                    "where the legs meet (nearest common ancestor of {} and {})",
                    t.name(l),
                    t.name(r)
                );
                m.set(Canonical::Hips, a, How::Structure(text));
                m.choose_spine(|_| false);
            }
        }
    }

    // 2. The one joint between two found ones.
    for s in sides {
        for (a, mid, b) in [
            (
                Canonical::Clavicle(s),
                Canonical::Arm(s),
                Canonical::ForeArm(s),
            ),
            (Canonical::Arm(s), Canonical::ForeArm(s), Canonical::Hand(s)),
            (Canonical::UpLeg(s), Canonical::Leg(s), Canonical::Foot(s)),
        ] {
            let (Some(ja), Some(jb)) = (m.get(a), m.get(b)) else {
                continue;
            };
            if !free(m, mid) || ja == jb || !is_ancestor(skeleton, ja, jb) {
                continue;
            }
            let mut path = Vec::new();
            let mut x = skeleton.joints[jb].parent;
            while let Some(j) = x.filter(|&j| j != ja) {
                if !t.helper[j] {
                    path.push(j);
                }
                x = skeleton.joints[j].parent;
            }
            match path.as_slice() {
                [j] => {
                    let text = format!("the one joint between {} and {}", t.name(ja), t.name(jb));
                    m.set(mid, *j, How::Structure(text));
                }
                [] => m.notes.push(format!(
                    "{}: no joint between {} and {}",
                    mid.label(),
                    t.name(ja),
                    t.name(jb)
                )),
                _ => m.notes.push(format!(
                    "{}: several joints between {} and {} ({})",
                    mid.label(),
                    t.name(ja),
                    t.name(jb),
                    t.names(&path)
                )),
            }
        }
    }

    // 3. Hands, 4. feet, 5. toes.
    for s in sides {
        let hand = Canonical::Hand(s);
        if let Some(f) = m
            .get(Canonical::ForeArm(s))
            .filter(|&f| f < n && free(m, hand))
        {
            let kids = t.children[f].clone();
            let fname = t.name(f).to_string();
            match kids.as_slice() {
                [] if skeleton.joints[f].end_site.is_some() => derive(
                    m,
                    n,
                    hand,
                    f,
                    DerivedPoint::EndSite,
                    format!("the end of the forearm {fname} (its end site)"),
                ),
                [] => m.notes.push(format!(
                    "{}: the forearm {fname} has no child or end site",
                    hand.label()
                )),
                [k] => {
                    let fingers = &t.children[*k];
                    let text = if fingers.len() >= 2 {
                        format!(
                            "where the finger chains {} meet, below the forearm {fname}",
                            t.names(fingers)
                        )
                    } else {
                        format!("the end of the arm chain below the forearm {fname}")
                    };
                    m.set(hand, *k, How::Structure(text));
                }
                _ => {
                    let branching: Vec<usize> = kids
                        .iter()
                        .copied()
                        .filter(|&c| t.children[c].len() >= 2)
                        .collect();
                    if branching.len() >= 2 {
                        m.notes.push(format!(
                            "{} is ambiguous: {} both branch below the forearm {fname}",
                            hand.label(),
                            t.names(&branching)
                        ));
                        m.ambiguous.insert(hand, branching);
                    } else {
                        let text = format!(
                            "the meeting point of the finger chains {} (mean of their \
                             origins), carried by the forearm {fname}",
                            t.names(&kids)
                        );
                        derive(m, n, hand, f, DerivedPoint::MeanOf(kids), text);
                    }
                }
            }
        }
        let foot = Canonical::Foot(s);
        if let Some(k) = m.get(Canonical::Leg(s)).filter(|&k| k < n && free(m, foot)) {
            let kname = t.name(k).to_string();
            match t.children[k].as_slice() {
                [] if skeleton.joints[k].end_site.is_some() => derive(
                    m,
                    n,
                    foot,
                    k,
                    DerivedPoint::EndSite,
                    format!("the end of the shin {kname} (its end site)"),
                ),
                [] => m.notes.push(format!(
                    "{}: the shin {kname} has no child or end site",
                    foot.label()
                )),
                [c] if names::canonical_of(t.name(*c)).is_some_and(|x| x == Canonical::Toe(s)) => {
                    m.notes.push(format!(
                        "{}: the shin {kname} ends in the toe {} (no ankle joint)",
                        foot.label(),
                        t.name(*c)
                    ))
                }
                [c] => {
                    let text = format!("the end of the leg chain below the shin {kname}");
                    m.set(foot, *c, How::Structure(text));
                }
                kids => m.notes.push(format!(
                    "{}: the shin {kname} has several children ({}), no single ankle",
                    foot.label(),
                    t.names(kids)
                )),
            }
        }
        let toe = Canonical::Toe(s);
        if let Some(f) = m.get(foot).filter(|&f| f < n && free(m, toe)) {
            if let [c] = t.children[f].as_slice() {
                let text = format!("the only child of the foot {}", t.name(f));
                m.set(toe, *c, How::Structure(text));
            }
        }
    }

    // 6. The neck, where the arms branch off.
    let arm_root = |m: &JointMatch, s: Side| {
        m.get(Canonical::Clavicle(s))
            .or(m.get(Canonical::Arm(s)))
            .filter(|&j| j < n)
    };
    if free(m, Canonical::Neck) {
        if let (Some(a), Some(b)) = (arm_root(m, Side::Left), arm_root(m, Side::Right)) {
            let c = t.common_ancestor(a, b).filter(|&c| c != a && c != b);
            let arms = c.and_then(|c| Some((c, t.child_towards(c, a)?, t.child_towards(c, b)?)));
            if let Some((c, ka, kb)) = arms {
                let legs: Vec<usize> = [Canonical::Hips, Canonical::UpLeg(Side::Left)]
                    .iter()
                    .filter_map(|&r| m.get(r))
                    .filter(|&j| j < n)
                    .collect();
                let central: Vec<usize> = t.children[c]
                    .iter()
                    .copied()
                    .filter(|&k| {
                        k != ka
                            && k != kb
                            && t.parsed[k].side.is_none()
                            && !legs.iter().any(|&l| is_ancestor(skeleton, k, l))
                    })
                    .collect();
                let head = m.get(Canonical::Head);
                let cname = t.name(c).to_string();
                match central.as_slice() {
                    [k] if Some(*k) != head => {
                        let text =
                            format!("the central chain above where the arms branch off at {cname}");
                        m.set(Canonical::Neck, *k, How::Structure(text));
                        let k = *k;
                        m.choose_spine(|i| is_ancestor(skeleton, k, i));
                    }
                    [] | [_] => {
                        let text = format!(
                            "the base of the neck between the arm chains {} and {} where they \
                             leave {cname} (mean of their origins){}",
                            t.name(ka),
                            t.name(kb),
                            head.filter(|&h| h < n)
                                .map(|h| format!("; the head {} hangs from {cname}", t.name(h)))
                                .unwrap_or_default()
                        );
                        derive(
                            m,
                            n,
                            Canonical::Neck,
                            c,
                            DerivedPoint::MeanOf(vec![ka, kb]),
                            text,
                        );
                    }
                    _ => {
                        m.notes.push(format!(
                            "neck is ambiguous: {} all rise from {cname} where the arms branch off",
                            t.names(&central)
                        ));
                        m.ambiguous.insert(Canonical::Neck, central);
                    }
                }
            }
        }
    }

    // 7. The head at the end of the neck's chain.
    if let Some(nk) = m
        .get(Canonical::Neck)
        .filter(|&j| j < n && free(m, Canonical::Head))
    {
        let mut cur = nk;
        while let [k] = t.children[cur].as_slice() {
            if t.parsed[*k].side.is_some() {
                break;
            }
            cur = *k;
        }
        if cur != nk {
            let text = format!("the end of the neck chain from {}", t.name(nk));
            m.set(Canonical::Head, cur, How::Structure(text));
        }
    }
}

/// Records a derived joint for `c`, carried by `parent`.
fn derive(
    m: &mut JointMatch,
    n: usize,
    c: Canonical,
    parent: usize,
    point: DerivedPoint,
    text: String,
) {
    m.derived.push(DerivedJoint {
        name: format!("<{}>", c.label()),
        parent,
        point,
    });
    m.set(c, n + m.derived.len() - 1, How::Derived(text));
}

/// Refuses a completed match that is not a standing biped (see the module docs).
pub fn check(skeleton: &SourceSkeleton, m: &JointMatch) -> Result<(), String> {
    let full = skeleton_with(skeleton, &m.derived);
    let name = |j: usize| full.joints[j].name.as_str();
    for s in [Side::Left, Side::Right] {
        for chain in [
            [Canonical::Arm(s), Canonical::ForeArm(s), Canonical::Hand(s)],
            [Canonical::UpLeg(s), Canonical::Leg(s), Canonical::Foot(s)],
        ] {
            for w in chain.windows(2) {
                let (Some(a), Some(b)) = (m.get(w[0]), m.get(w[1])) else {
                    continue;
                };
                if a == b || !is_ancestor(&full, a, b) {
                    return Err(format!(
                        "the matched {} ({}) is not below the {} ({}); give a mapping file \
                         with --map",
                        w[1].label(),
                        name(b),
                        w[0].label(),
                        name(a)
                    ));
                }
            }
        }
    }
    let rest = full.global_positions(&full.rest_pose());
    let at = |c: Canonical| m.get(c).map(|j| rest[j]);
    let pair = |c: fn(Side) -> Canonical| Some(0.5 * (at(c(Side::Left))? + at(c(Side::Right))?));
    if let (Some(hips), Some(feet), Some(neck)) = (
        pair(Canonical::UpLeg),
        pair(Canonical::Foot),
        at(Canonical::Neck),
    ) {
        let (up, trunk) = (hips - feet, neck - hips);
        if up.length() > 1e-9 && trunk.length() > 1e-9 {
            let tilt = up.angle_between(trunk).to_degrees();
            if tilt > MAX_TRUNK_TILT_DEG {
                return Err(format!(
                    "not a standing biped: in the rest pose the trunk (hips → {}) is {tilt:.0}° \
                     from the legs' direction (at most {MAX_TRUNK_TILT_DEG:.0}°; a quadruped?); \
                     give a mapping file with --map",
                    name(m.get(Canonical::Neck).unwrap_or(0))
                ));
            }
        }
    }
    Ok(())
}
