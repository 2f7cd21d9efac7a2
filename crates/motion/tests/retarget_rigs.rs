//! Automatic mapping of rigs without the bones the mapper expects (issue #18 §2): every rig in
//! ../shared/data keeps its mapping or is refused with what is missing, and rigs built here
//! from the CMU walk 02_01 — renamed to the Mixamo, Rigify, Unreal, 3ds Max Biped and CMU ASF
//! conventions, with bones removed (no hand, no toe, no neck, no forearm name) and added (twist,
//! IK and helper bones, spine segments, fingers) — map as the anatomy says, retarget with a
//! small keypoint error and close to the original rig's clip, and are refused where a choice
//! would be a guess.
//!
//! Every edit keeps the world motion of the joints that remain (a removed joint's rotation and
//! translation are folded into its children), so the built rigs move exactly as the mocap did.

mod common;

use common::data_dir;
use glam::{DQuat, DVec3, EulerRot};
use motion::readers::{bvh, gltf};
use motion::retarget::mapping::{correspondence, MappingFile};
use motion::retarget::{self, RetargetOptions, Retargeted};
use motion::skeleton::{SourceClip, SourceJoint};
use std::path::PathBuf;
use std::process::Command;
use std::sync::OnceLock;

fn model_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../models/amp_humanoid.xml")
}

fn model() -> &'static sim::Model {
    static M: OnceLock<sim::Model> = OnceLock::new();
    M.get_or_init(|| sim::mjcf::load_file(model_path()).unwrap())
}

/// Frames of 02_01 the built rigs use (1 s at 120 Hz: a full gait cycle).
const FRAMES: usize = 120;

// ---------------------------------------------------------------------------------------------
// Building rigs: edits of a source clip that keep the world motion of the remaining joints.

#[derive(Clone)]
struct Rig(SourceClip);

impl Rig {
    /// CMU 02_01 (Hahne BVH: Hips, LHipJoint, LeftUpLeg … LThumb), first [`FRAMES`] frames.
    fn cmu() -> Rig {
        static CLIP: OnceLock<SourceClip> = OnceLock::new();
        let clip = CLIP.get_or_init(|| {
            let opts = bvh::BvhOptions {
                scale: 1.0,
                skip_tpose: true,
            };
            let mut c = bvh::load(data_dir().join("bvh_cmu/02_01.bvh"), &opts)
                .unwrap()
                .clip;
            c.animation.frames.truncate(FRAMES);
            c
        });
        Rig(clip.clone())
    }

    fn idx(&self, name: &str) -> usize {
        self.0
            .skeleton
            .joint_index(name)
            .unwrap_or_else(|| panic!("no joint {name:?}"))
    }

    /// Renames joints; `{s}` in a pair expands to both sides (CMU `Left`/`Right`, `L`/`R` in
    /// the new name as given by `side`).
    fn rename(mut self, pairs: &[(&str, &str)], side: fn(bool) -> &'static str) -> Rig {
        // All names are looked up first, so `Spine` → `Spine1`, `Spine1` → `Spine2` chain.
        let mut renames = Vec::new();
        for (from, to) in pairs {
            for left in [true, false] {
                if !from.contains("{s}") && !from.contains("{c}") && !left {
                    continue;
                }
                let cmu = from
                    .replace("{s}", if left { "Left" } else { "Right" })
                    .replace("{c}", if left { "L" } else { "R" });
                renames.push((self.idx(&cmu), to.replace("{s}", side(left))));
            }
        }
        for (i, new) in renames {
            self.0.skeleton.joints[i].name = new;
        }
        self
    }

    /// Gives the joints the local translations of the skeleton offsets in every frame.
    fn with_translations(&mut self) {
        let offsets: Vec<DVec3> = self.0.skeleton.joints.iter().map(|j| j.offset).collect();
        for f in &mut self.0.animation.frames {
            f.local_translations.get_or_insert_with(|| offsets.clone());
        }
    }

    /// Removes a joint; its children hang from its parent and move as before.
    fn remove(mut self, name: &str) -> Rig {
        let j = self.idx(name);
        let p = self.0.skeleton.joints[j].parent.expect("not the root");
        self.with_translations();
        let sk = &mut self.0.skeleton;
        let (oj, rj) = (sk.joints[j].offset, sk.joints[j].rest_rotation);
        let kids: Vec<usize> = (0..sk.len())
            .filter(|&c| sk.joints[c].parent == Some(j))
            .collect();
        for &c in &kids {
            let jc = &mut sk.joints[c];
            jc.offset = oj + rj * jc.offset;
            jc.rest_rotation = rj * jc.rest_rotation;
            jc.parent = Some(p);
        }
        for f in &mut self.0.animation.frames {
            let (lj, tj) = (
                f.local_rotations[j],
                f.local_translations.as_ref().unwrap()[j],
            );
            for &c in &kids {
                let t = f.local_translations.as_mut().unwrap();
                t[c] = tj + lj * t[c];
                f.local_rotations[c] = lj * f.local_rotations[c];
            }
        }
        self.delete(j)
    }

    /// Deletes joint `j` (no children left) and shifts the indices above it.
    fn delete(mut self, j: usize) -> Rig {
        let sk = &mut self.0.skeleton;
        assert!(sk.joints.iter().all(|x| x.parent != Some(j)));
        sk.joints.remove(j);
        for x in &mut sk.joints {
            x.parent = x.parent.map(|p| if p > j { p - 1 } else { p });
        }
        for f in &mut self.0.animation.frames {
            f.local_rotations.remove(j);
            if let Some(t) = &mut f.local_translations {
                t.remove(j);
            }
        }
        self
    }

    /// Removes a joint and everything below it; its offset becomes the parent's end site.
    fn cut(mut self, name: &str) -> Rig {
        let j = self.idx(name);
        let p = self.0.skeleton.joints[j].parent.unwrap();
        let below: Vec<usize> = (0..self.0.skeleton.len())
            .rev()
            .filter(|&c| is_below(&self.0, c, j))
            .collect();
        let tip = self.0.skeleton.joints[j].offset;
        for c in below {
            self = self.delete(c);
        }
        self.0.skeleton.joints[p].end_site = Some(tip);
        self
    }

    /// Inserts a joint `name` between `child` and its parent, `frac` of the way along the bone.
    fn insert_above(mut self, child: &str, name: &str, frac: f64) -> Rig {
        let c = self.idx(child);
        let sk = &mut self.0.skeleton;
        let p = sk.joints[c].parent.unwrap();
        let o = sk.joints[c].offset;
        sk.joints.insert(
            c,
            SourceJoint {
                name: name.into(),
                parent: Some(p),
                offset: frac * o,
                rest_rotation: DQuat::IDENTITY,
                end_site: None,
            },
        );
        for x in sk.joints.iter_mut().skip(c + 1) {
            x.parent = x.parent.map(|q| if q >= c { q + 1 } else { q });
        }
        sk.joints[c + 1].parent = Some(c);
        sk.joints[c + 1].offset = (1.0 - frac) * o;
        for f in &mut self.0.animation.frames {
            f.local_rotations.insert(c, DQuat::IDENTITY);
            if let Some(t) = &mut f.local_translations {
                let tc = t[c];
                t.insert(c, frac * tc);
                t[c + 1] = (1.0 - frac) * tc;
            }
        }
        self
    }

    /// Adds a leaf joint `name` under `parent` at `offset` (file units), not moving.
    fn add(mut self, parent: &str, name: &str, offset: DVec3) -> Rig {
        let p = self.idx(parent);
        self.0.skeleton.joints.push(SourceJoint {
            name: name.into(),
            parent: Some(p),
            offset,
            rest_rotation: DQuat::IDENTITY,
            end_site: None,
        });
        for f in &mut self.0.animation.frames {
            f.local_rotations.push(DQuat::IDENTITY);
            if let Some(t) = &mut f.local_translations {
                t.push(offset);
            }
        }
        self
    }

    /// Gives every joint frame a rest rotation (as glTF rigs have), world motion unchanged:
    /// frame `j` becomes `F_j·Q_j`.
    // Index loops over the parallel per-joint arrays read like the equations.
    #[allow(clippy::needless_range_loop)]
    fn with_rest_frames(mut self) -> Rig {
        let n = self.0.skeleton.len();
        let q: Vec<DQuat> = (0..n)
            .map(|j| {
                let a = 0.7 * j as f64 + 0.3;
                DQuat::from_euler(EulerRot::ZXY, a.sin(), (1.3 * a).cos(), 0.5 * a)
            })
            .collect();
        self.with_translations();
        let sk = &mut self.0.skeleton;
        let qp = |sk: &motion::skeleton::SourceSkeleton, j: usize| {
            sk.joints[j].parent.map_or(DQuat::IDENTITY, |p| q[p])
        };
        for j in 0..n {
            let qpj = qp(sk, j);
            let x = &mut sk.joints[j];
            if x.parent.is_some() {
                x.offset = qpj.inverse() * x.offset;
            }
            x.rest_rotation = qpj.inverse() * x.rest_rotation * q[j];
            x.end_site = x.end_site.map(|e| q[j].inverse() * e);
        }
        let parents: Vec<Option<usize>> = sk.joints.iter().map(|x| x.parent).collect();
        for f in &mut self.0.animation.frames {
            for j in 0..n {
                let qpj = parents[j].map_or(DQuat::IDENTITY, |p| q[p]);
                f.local_rotations[j] = qpj.inverse() * f.local_rotations[j] * q[j];
                if parents[j].is_some() {
                    let t = f.local_translations.as_mut().unwrap();
                    t[j] = qpj.inverse() * t[j];
                }
            }
        }
        self
    }
}

fn is_below(clip: &SourceClip, mut c: usize, j: usize) -> bool {
    loop {
        if c == j {
            return true;
        }
        match clip.skeleton.joints[c].parent {
            Some(p) => c = p,
            None => return false,
        }
    }
}

fn lr(left: bool) -> &'static str {
    if left {
        "L"
    } else {
        "R"
    }
}

fn lr_lower(left: bool) -> &'static str {
    if left {
        "l"
    } else {
        "r"
    }
}

fn left_right(left: bool) -> &'static str {
    if left {
        "Left"
    } else {
        "Right"
    }
}

// The conventions, as renames of the CMU joints.

fn mixamo(prefix: &str) -> Rig {
    let p = |s: &str| format!("{prefix}{s}");
    let pairs: Vec<(String, String)> = [
        ("Hips", "Hips"),
        ("LowerBack", "Spine"),
        ("Spine", "Spine1"),
        ("Spine1", "Spine2"),
        ("Neck", "Neck"),
        ("Head", "Head"),
        ("{s}Shoulder", "{s}Shoulder"),
        ("{s}Arm", "{s}Arm"),
        ("{s}ForeArm", "{s}ForeArm"),
        ("{s}Hand", "{s}Hand"),
        ("{s}FingerBase", "{s}HandIndex1"),
        ("{s}HandIndex1", "{s}HandIndex2"),
        ("{c}Thumb", "{s}HandThumb1"),
        ("{s}UpLeg", "{s}UpLeg"),
        ("{s}Leg", "{s}Leg"),
        ("{s}Foot", "{s}Foot"),
        ("{s}ToeBase", "{s}ToeBase"),
    ]
    .iter()
    .map(|(a, b)| (a.to_string(), p(b)))
    .collect();
    let pairs: Vec<(&str, &str)> = pairs
        .iter()
        .map(|(a, b)| (a.as_str(), b.as_str()))
        .collect();
    let mut r = Rig::cmu()
        .remove("Neck1")
        .remove("LHipJoint")
        .remove("RHipJoint")
        .rename(&pairs, left_right);
    r = r.add(&p("Head"), &p("HeadTop_End"), DVec3::new(0.0, 1.8, 0.0));
    for s in ["Left", "Right"] {
        r = r.add(
            &p(&format!("{s}ToeBase")),
            &p(&format!("{s}Toe_End")),
            DVec3::new(0.0, 0.0, 1.1),
        );
        // More fingers than CMU's two.
        for (k, f) in ["Middle", "Ring", "Pinky"].iter().enumerate() {
            let x = if s == "Left" { 0.6 } else { -0.6 };
            let base = format!("{s}Hand{f}1");
            r = r.add(
                &p(&format!("{s}Hand")),
                &p(&base),
                DVec3::new(x, 0.0, 0.15 * (k as f64 - 1.0)),
            );
            r = r.add(
                &p(&base),
                &p(&format!("{s}Hand{f}2")),
                DVec3::new(x * 0.5, 0.0, 0.0),
            );
        }
    }
    r
}

fn rigify() -> Rig {
    let pairs = [
        ("Hips", "DEF-spine"),
        ("LowerBack", "DEF-spine.001"),
        ("Spine", "DEF-spine.002"),
        ("Spine1", "DEF-spine.003"),
        ("Neck", "DEF-spine.004"),
        ("Neck1", "DEF-spine.005"),
        ("Head", "DEF-spine.006"),
        ("{s}Shoulder", "DEF-shoulder.{s}"),
        ("{s}Arm", "DEF-upper_arm.{s}"),
        ("{s}ForeArm", "DEF-forearm.{s}"),
        ("{s}Hand", "DEF-hand.{s}"),
        ("{s}FingerBase", "DEF-f_index.01.{s}"),
        ("{s}HandIndex1", "DEF-f_index.02.{s}"),
        ("{c}Thumb", "DEF-thumb.01.{s}"),
        ("{s}UpLeg", "DEF-thigh.{s}"),
        ("{s}Leg", "DEF-shin.{s}"),
        ("{s}Foot", "DEF-foot.{s}"),
        ("{s}ToeBase", "DEF-toe.{s}"),
    ];
    let mut r = Rig::cmu()
        .remove("LHipJoint")
        .remove("RHipJoint")
        .rename(&pairs, lr);
    for s in ["L", "R"] {
        // Rigify's deforming limbs come in two segments each.
        for (bone, below) in [
            ("upper_arm", "forearm"),
            ("forearm", "hand"),
            ("thigh", "shin"),
            ("shin", "foot"),
        ] {
            r = r.insert_above(
                &format!("DEF-{below}.{s}"),
                &format!("DEF-{bone}.{s}.001"),
                0.5,
            );
        }
        let x = if s == "L" { 1.0 } else { -1.0 };
        r = r.add(
            "DEF-spine",
            &format!("DEF-pelvis.{s}"),
            DVec3::new(x, 0.0, 0.5),
        );
        r = r.add(
            "DEF-spine.003",
            &format!("DEF-breast.{s}"),
            DVec3::new(x, 0.0, 1.0),
        );
        // Control, mechanism and original bones of the generated rig, named like the
        // deforming ones: not matched when DEF- bones exist.
        r = r.add(
            "DEF-spine",
            &format!("ORG-hand.{s}"),
            DVec3::new(x * 9.0, 4.0, 0.0),
        );
        r = r.add(
            "DEF-spine",
            &format!("MCH-hand_ik.{s}"),
            DVec3::new(x * 9.0, 4.0, 0.0),
        );
        r = r.add(
            "DEF-spine",
            &format!("hand_ik.{s}"),
            DVec3::new(x * 9.0, 4.0, 0.0),
        );
        r = r.add(
            "DEF-spine",
            &format!("foot_ik.{s}"),
            DVec3::new(x, -15.0, 0.0),
        );
    }
    r.add("DEF-spine", "torso", DVec3::new(0.0, 1.0, 3.0))
        .add("DEF-spine", "hips", DVec3::new(0.0, 0.0, 3.0))
        .add("DEF-spine", "ORG-spine", DVec3::ZERO)
}

fn unreal(ue5: bool) -> Rig {
    let pairs = [
        ("Hips", "pelvis"),
        ("LowerBack", "spine_01"),
        ("Spine", if ue5 { "spine_03" } else { "spine_02" }),
        ("Spine1", if ue5 { "spine_05" } else { "spine_03" }),
        ("Neck", "neck_01"),
        ("Neck1", "neck_02"),
        ("Head", "head"),
        ("{s}Shoulder", "clavicle_{s}"),
        ("{s}Arm", "upperarm_{s}"),
        ("{s}ForeArm", "lowerarm_{s}"),
        ("{s}Hand", "hand_{s}"),
        ("{s}FingerBase", "index_01_{s}"),
        ("{s}HandIndex1", "index_02_{s}"),
        ("{c}Thumb", "thumb_01_{s}"),
        ("{s}UpLeg", "thigh_{s}"),
        ("{s}Leg", "calf_{s}"),
        ("{s}Foot", "foot_{s}"),
        ("{s}ToeBase", "ball_{s}"),
    ];
    let mut r = Rig::cmu()
        .remove("LHipJoint")
        .remove("RHipJoint")
        .rename(&pairs, lr_lower);
    if ue5 {
        r = r
            .insert_above("spine_03", "spine_02", 0.5)
            .insert_above("spine_05", "spine_04", 0.5);
    }
    for s in ["l", "r"] {
        // Twist bones: leaves beside the limb chain.
        for (parent, twist) in [
            ("upperarm", "upperarm_twist_01"),
            ("lowerarm", "lowerarm_twist_01"),
            ("thigh", "thigh_twist_01"),
            ("calf", "calf_twist_01"),
        ] {
            r = r.add(
                &format!("{parent}_{s}"),
                &format!("{twist}_{s}"),
                DVec3::new(0.0, 0.0, 0.0),
            );
        }
    }
    // IK helper bones off the root.
    r.add("pelvis", "ik_foot_root", DVec3::new(0.0, -17.0, 0.0))
        .add("ik_foot_root", "ik_foot_l", DVec3::new(1.6, 0.0, 0.0))
        .add("ik_foot_root", "ik_foot_r", DVec3::new(-1.6, 0.0, 0.0))
        .add("pelvis", "ik_hand_root", DVec3::new(0.0, -17.0, 0.0))
        .add("ik_hand_root", "ik_hand_gun", DVec3::new(-10.0, 10.0, 0.0))
        .add("ik_hand_gun", "ik_hand_l", DVec3::new(20.0, 0.0, 0.0))
        .add("ik_hand_gun", "ik_hand_r", DVec3::ZERO)
}

fn biped() -> Rig {
    let pairs = [
        ("Hips", "Bip01 Pelvis"),
        ("LowerBack", "Bip01 Spine"),
        ("Spine", "Bip01 Spine1"),
        ("Spine1", "Bip01 Spine2"),
        ("Neck", "Bip01 Neck"),
        ("Head", "Bip01 Head"),
        ("{s}Shoulder", "Bip01 {s} Clavicle"),
        ("{s}Arm", "Bip01 {s} UpperArm"),
        ("{s}ForeArm", "Bip01 {s} Forearm"),
        ("{s}Hand", "Bip01 {s} Hand"),
        ("{s}FingerBase", "Bip01 {s} Finger1"),
        ("{s}HandIndex1", "Bip01 {s} Finger11"),
        ("{c}Thumb", "Bip01 {s} Finger0"),
        ("{s}UpLeg", "Bip01 {s} Thigh"),
        ("{s}Leg", "Bip01 {s} Calf"),
        ("{s}Foot", "Bip01 {s} Foot"),
        ("{s}ToeBase", "Bip01 {s} Toe0"),
    ];
    let mut r = Rig::cmu()
        .remove("Neck1")
        .remove("LHipJoint")
        .remove("RHipJoint")
        .rename(&pairs, lr)
        .add("Bip01 Head", "Bip01 HeadNub", DVec3::new(0.0, 1.8, 0.0))
        .add(
            "Bip01 Pelvis",
            "Bip01 Footsteps",
            DVec3::new(0.0, -17.0, 0.0),
        );
    for s in ["L", "R"] {
        r = r
            .add(
                &format!("Bip01 {s} Forearm"),
                &format!("Bip01 {s} ForeTwist"),
                DVec3::ZERO,
            )
            .add(
                &format!("Bip01 {s} UpperArm"),
                &format!("Bip01 {s} UpArmTwist"),
                DVec3::ZERO,
            )
            .add(
                &format!("Bip01 {s} Toe0"),
                &format!("Bip01 {s} Toe0Nub"),
                DVec3::new(0.0, 0.0, 1.1),
            );
    }
    r
}

fn cmu_asf_names() -> Rig {
    let pairs = [
        ("Hips", "root"),
        ("{c}HipJoint", "{s}hipjoint"),
        ("{s}UpLeg", "{s}femur"),
        ("{s}Leg", "{s}tibia"),
        ("{s}Foot", "{s}foot"),
        ("{s}ToeBase", "{s}toes"),
        ("LowerBack", "lowerback"),
        ("Spine", "upperback"),
        ("Spine1", "thorax"),
        ("Neck", "lowerneck"),
        ("Neck1", "upperneck"),
        ("Head", "head"),
        ("{s}Shoulder", "{s}clavicle"),
        ("{s}Arm", "{s}humerus"),
        ("{s}ForeArm", "{s}radius"),
        ("{s}Hand", "{s}wrist"),
        ("{s}FingerBase", "{s}hand"),
        ("{s}HandIndex1", "{s}fingers"),
        ("{c}Thumb", "{s}thumb"),
    ];
    Rig::cmu().rename(&pairs, lr_lower)
}

/// The issue's glTF character: Blender names, no hand bone (the forearm carries the palm and
/// thumb chains: `LowerArm.L` → `Palm1.L`, `Palm2.L`, `Thumb.L`).
fn blender_palms() -> Rig {
    let pairs = [
        ("Hips", "Hips"),
        ("LowerBack", "Spine"),
        ("Spine", "Chest"),
        ("Spine1", "UpperChest"),
        ("Neck", "Neck"),
        ("Head", "Head"),
        ("{s}Shoulder", "Shoulder.{s}"),
        ("{s}Arm", "UpperArm.{s}"),
        ("{s}ForeArm", "LowerArm.{s}"),
        ("{s}Hand", "Hand.{s}"),
        ("{s}FingerBase", "Palm1.{s}"),
        ("{s}HandIndex1", "Finger1.{s}"),
        ("{c}Thumb", "Thumb.{s}"),
        ("{s}UpLeg", "UpperLeg.{s}"),
        ("{s}Leg", "LowerLeg.{s}"),
        ("{s}Foot", "Foot.{s}"),
        ("{s}ToeBase", "Toe.{s}"),
    ];
    let mut r = Rig::cmu()
        .remove("Neck1")
        .remove("LHipJoint")
        .remove("RHipJoint")
        .rename(&pairs, lr);
    for s in ["L", "R"] {
        let x = if s == "L" { 1.0 } else { -1.0 };
        r = r
            .add(
                &format!("Hand.{s}"),
                &format!("Palm2.{s}"),
                DVec3::new(0.1 * x, 0.0, -0.2),
            )
            .add(
                &format!("Palm2.{s}"),
                &format!("Finger2.{s}"),
                DVec3::new(0.7 * x, 0.0, 0.0),
            )
            .remove(&format!("Hand.{s}"));
    }
    r
}

// ---------------------------------------------------------------------------------------------
// Running and checking.

fn run(rig: &Rig) -> Retargeted {
    retarget::retarget(&rig.0, model(), None, &RetargetOptions::default(), "rig")
        .unwrap_or_else(|e| panic!("retarget: {e}"))
}

fn refusal(rig: &Rig) -> String {
    match retarget::retarget(&rig.0, model(), None, &RetargetOptions::default(), "rig") {
        Ok(r) => panic!("mapped, should be refused: {:?}", r.report.correspondence),
        Err(e) => e.to_string(),
    }
}

/// The original rig's retarget, which the built rigs are compared with.
fn baseline() -> &'static Retargeted {
    static B: OnceLock<Retargeted> = OnceLock::new();
    B.get_or_init(|| run(&Rig::cmu()))
}

/// The driver of `body`: (source, rule, why).
fn driver<'a>(r: &'a Retargeted, body: &str) -> (&'a str, &'a str, &'a str) {
    let d = r
        .report
        .drivers
        .iter()
        .find(|d| d.body == body)
        .unwrap_or_else(|| panic!("no driver for {body}: {:?}", r.report.drivers));
    (d.source.as_str(), d.rule.as_str(), d.why.as_str())
}

/// Asserts the source and rule of each listed body (both sides where the body name has `{s}`,
/// `{S}` in the source standing for the side as written by `side`).
fn expect(r: &Retargeted, rows: &[(&str, &str, &str)], side: fn(bool) -> &'static str) {
    // Every report line names a body, a source and a rule; the two lists agree.
    assert_eq!(r.report.drivers.len(), r.report.correspondence.len());
    for (d, (b, s)) in r.report.drivers.iter().zip(&r.report.correspondence) {
        assert_eq!((&d.body, &d.source), (b, s));
        assert!(!d.why.is_empty() && !d.rule.is_empty(), "{d:?}");
    }
    for (body, source, rule) in rows {
        for left in [true, false] {
            if !body.contains("{s}") && !left {
                continue;
            }
            let b = body.replace("{s}", if left { "left" } else { "right" });
            let s = source
                .replace("{S}", side(left))
                .replace("{side}", if left { "left" } else { "right" });
            let (got, got_rule, why) = driver(r, &b);
            assert_eq!((got, got_rule), (s.as_str(), *rule), "{b}: {why}");
        }
    }
}

/// Mean and largest distance (m) over frames between the bodies of `r` and of the original
/// rig's retarget (our forward kinematics).
fn body_distance(r: &Retargeted) -> (f64, f64) {
    let m = model();
    let base = baseline();
    let mut data = sim::Data::new(m);
    let mut pos = |q: &[f64]| {
        data.q.copy_from_slice(q);
        sim::kinematics::forward_kinematics(m, &mut data);
        data.xpos.clone()
    };
    let (mut sum, mut max, mut n) = (0.0f64, 0.0f64, 0usize);
    for (a, b) in r
        .clip
        .frames
        .chunks(m.nq)
        .zip(base.clip.frames.chunks(m.nq))
    {
        let (pa, pb) = (pos(a), pos(b));
        for k in 1..m.bodies.len() {
            let d = (pa[k] - pb[k]).length();
            sum += d;
            max = max.max(d);
            n += 1;
        }
    }
    (sum / n as f64, max)
}

/// A built rig's retarget: keypoint error like the original rig's, every body near where the
/// original rig's retarget put it.
fn assert_close(what: &str, r: &Retargeted, max_mean_m: f64) {
    let rep = &r.report;
    let base = &baseline().report;
    let (mean, max) = body_distance(r);
    eprintln!(
        "{what}: keypoint {:.4} m (original {:.4}), bodies {mean:.4} m mean, {max:.4} m max",
        rep.keypoint_mpjpe_m, base.keypoint_mpjpe_m
    );
    assert_eq!(rep.frames, FRAMES, "{what}");
    assert!(rep.keypoint_mpjpe_m < 0.035, "{what}: {rep:?}");
    assert_eq!(rep.joint_limit_violations, 0, "{what}");
    assert_eq!(rep.flips, 0, "{what}");
    assert!(mean < max_mean_m && max < 0.25, "{what}: {mean} {max}");
}

// ---------------------------------------------------------------------------------------------
// The rigs of ../shared/data.

fn shared_source(rel: &str, asf: Option<&str>) -> SourceClip {
    let d = data_dir();
    retarget::source::load_source(&d.join(rel), asf.map(|a| d.join(a)).as_deref(), None).unwrap()
}

/// A rig of ../shared/data and the mapping it has had since automatic matching began.
struct Shared {
    file: String,
    asf: Option<String>,
    /// Source joint of each body of the default model, in body order.
    sources: &'static str,
    head: &'static str,
    toes: Option<[&'static str; 2]>,
    rule: &'static str,
}

#[test]
fn every_shared_humanoid_keeps_its_mapping() {
    let cmu_bvh = "Hips Spine Neck RightArm RightForeArm RightHand LeftArm LeftForeArm \
                   LeftHand RightUpLeg RightLeg RightFoot LeftUpLeg LeftLeg LeftFoot";
    let max_bvh = "Hips Chest lowerneck RightShoulder RightElbow RightWrist LeftShoulder \
                   LeftElbow LeftWrist RightHip RightKnee RightAnkle LeftHip LeftKnee LeftAnkle";
    let daz = "hip chest neck rShldr rForeArm rHand lShldr lForeArm lHand rThigh rShin rFoot \
               lThigh lShin lFoot";
    let asf = "root upperback lowerneck rhumerus rradius rwrist lhumerus lradius lwrist rfemur \
               rtibia rfoot lfemur ltibia lfoot";
    let cesium = "Skeleton_torso_joint_1 Skeleton_torso_joint_2 Skeleton_neck_joint_1 \
                  Skeleton_arm_joint_R Skeleton_arm_joint_R__2_ Skeleton_arm_joint_R__3_ \
                  Skeleton_arm_joint_L__4_ Skeleton_arm_joint_L__3_ Skeleton_arm_joint_L__2_ \
                  leg_joint_R_1 leg_joint_R_2 leg_joint_R_3 leg_joint_L_1 leg_joint_L_2 \
                  leg_joint_L_3";
    let figure = "torso_joint_1 torso_joint_2 neck_joint_1 arm_joint_R_1 arm_joint_R_2 \
                  arm_joint_R_3 arm_joint_L_1 arm_joint_L_2 arm_joint_L_3 leg_joint_R_1 \
                  leg_joint_R_2 leg_joint_R_3 leg_joint_L_1 leg_joint_L_2 leg_joint_L_3";
    let case = |file: String, asf, sources, head, toes, rule| Shared {
        file,
        asf,
        sources,
        head,
        toes,
        rule,
    };
    let mut cases = Vec::new();
    for f in ["01_01", "02_01"] {
        let toes = Some(["LeftToeBase", "RightToeBase"]);
        cases.push(case(
            format!("bvh_cmu/{f}.bvh"),
            None,
            cmu_bvh,
            "Head",
            toes,
            "name",
        ));
    }
    for f in ["131_01_max", "131_03_max"] {
        let toes = Some(["LeftToe", "RightToe"]);
        cases.push(case(
            format!("bvh_cmu/{f}.bvh"),
            None,
            max_bvh,
            "Head",
            toes,
            "name",
        ));
    }
    // DAZ's feet end in end sites, no toe joints.
    cases.push(case(
        "bvh_cmu/11_01_daz.bvh".into(),
        None,
        daz,
        "head",
        None,
        "name",
    ));
    for (s, m) in [
        ("01", "01_01"),
        ("07-walk", "07_05-walk"),
        ("09-run", "09_06-run"),
        ("11", "11_01"),
        ("131-dance", "131_04-dance"),
        ("135-martialArts", "135_06-martialArts"),
        ("49", "49_18"),
    ] {
        let toes = Some(["ltoes", "rtoes"]);
        let a = Some(format!("cmu_asf_amc/{s}.asf"));
        cases.push(case(
            format!("cmu_asf_amc/{m}.amc"),
            a,
            asf,
            "head",
            toes,
            "name",
        ));
    }
    // CesiumMan's and RiggedFigure's chains are numbered; every other rig is named.
    let toes = Some(["leg_joint_L_5", "leg_joint_R_5"]);
    let head = "Skeleton_neck_joint_2";
    cases.push(case(
        "gltf/CesiumMan.glb".into(),
        None,
        cesium,
        head,
        toes,
        "chain",
    ));
    let head = "neck_joint_2";
    cases.push(case(
        "gltf/RiggedFigure.glb".into(),
        None,
        figure,
        head,
        toes,
        "chain",
    ));
    let m = model();
    for c in cases {
        let file = &c.file;
        let src = shared_source(file, c.asf.as_deref()).y_up_to_z_up();
        let sk = &src.skeleton;
        let corr = correspondence(m, sk, None).unwrap_or_else(|e| panic!("{file}: {e}"));
        let name = |j: Option<usize>| j.map(|j| sk.joints[j].name.as_str());
        let got: Vec<&str> = (1..m.bodies.len())
            .map(|b| name(corr.source[b]).unwrap())
            .collect();
        assert_eq!(
            got,
            c.sources.split_whitespace().collect::<Vec<_>>(),
            "{file}"
        );
        assert!(corr.derived.is_empty(), "{file}");
        assert_eq!(name(corr.head_source), Some(c.head), "{file}");
        let toes = corr.toe_source.map(name);
        assert_eq!(
            toes,
            c.toes.map(|t| t.map(Some)).unwrap_or([None, None]),
            "{file}"
        );
        for r in corr.reason.iter().skip(1) {
            let r = r.as_ref().unwrap();
            assert_eq!(r.rule, c.rule, "{file}: {}", r.why);
        }
    }
}

#[test]
fn quadruped_and_two_bone_rigs_are_refused_with_what_is_missing() {
    let m = model();
    for (f, names) in [
        ("gltf/Fox.glb", vec!["b_Hip_01", "b_LeftForeArm_010"]),
        ("gltf/RiggedSimple.glb", vec!["Bone, Bone.001"]),
    ] {
        let g = gltf::load(data_dir().join(f), &Default::default()).unwrap();
        let src = g.clip.y_up_to_z_up();
        let e = correspondence(m, &src.skeleton, None)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("no source joint matches the required joints [neck, left_arm,")
                && e.contains("left_hand")
                && e.contains("right_foot]")
                && e.contains("--map"),
            "{f}: {e}"
        );
        for n in names {
            assert!(e.contains(n), "{f}: {e}");
        }
    }
}

#[test]
fn a_quadruped_with_humanoid_names_is_refused_as_not_standing() {
    // Fox.glb renamed to Mixamo names: every joint matches, but its trunk is horizontal.
    let mut g = gltf::load(data_dir().join("gltf/Fox.glb"), &Default::default())
        .unwrap()
        .clip;
    for j in &mut g.skeleton.joints {
        let Some(n) = j.name.strip_prefix("b_") else {
            continue;
        };
        let n = &n[..n.rfind('_').unwrap_or(n.len())];
        j.name = match n {
            "Hip" => "Hips".into(),
            "Spine01" => "Spine".into(),
            "Spine02" => "Spine1".into(),
            "RightUpperArm" => "RightArm".into(),
            "LeftUpperArm" => "LeftArm".into(),
            "LeftLeg01" => "LeftUpLeg".into(),
            "LeftLeg02" => "LeftLeg".into(),
            "LeftFoot01" => "LeftFoot".into(),
            "LeftFoot02" => "LeftToeBase".into(),
            "RightLeg01" => "RightUpLeg".into(),
            "RightLeg02" => "RightLeg".into(),
            "RightFoot01" => "RightFoot".into(),
            "RightFoot02" => "RightToeBase".into(),
            other => other.into(),
        };
    }
    let e = refusal(&Rig(g));
    assert!(e.starts_with("not a standing biped"), "{e}");
    assert!(e.contains("quadruped") && e.contains("--map"), "{e}");
}

// ---------------------------------------------------------------------------------------------
// Naming conventions, with added bones (twist, IK, control, segments, fingers).

#[test]
fn plain_renames_give_the_original_clip() {
    // The CMU ASF names on the BVH skeleton: same joints, so the same clip to rounding.
    let r = run(&cmu_asf_names());
    expect(
        &r,
        &[
            ("pelvis", "root", "name"),
            ("torso", "upperback", "name"),
            ("head", "lowerneck", "name"),
            ("{s}_lower_arm", "{S}radius", "name"),
            ("{s}_hand", "{S}wrist", "name"),
            ("{s}_foot", "{S}foot", "name"),
        ],
        lr_lower,
    );
    let base = baseline();
    let d = r
        .clip
        .frames
        .iter()
        .zip(&base.clip.frames)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(d < 1e-9, "{d}");
    // glTF-style rest rotations on every joint frame: the rest-pose alignment absorbs them.
    let r = run(&cmu_asf_names().with_rest_frames());
    let (mean, max) = body_distance(&r);
    assert!(mean < 1e-6 && max < 1e-5, "{mean} {max}");
}

#[test]
fn mixamo_rigs_map_by_name_with_or_without_namespace() {
    for prefix in ["mixamorig:", "mixamorig_", "mixamorig1:"] {
        let r = run(&mixamo(prefix));
        let p = |s: &str| format!("{prefix}{s}");
        let rows = [
            ("pelvis".to_string(), p("Hips")),
            ("torso".into(), p("Spine")),
            ("head".into(), p("Neck")),
            ("{s}_upper_arm".into(), p("{S}Arm")),
            ("{s}_lower_arm".into(), p("{S}ForeArm")),
            ("{s}_hand".into(), p("{S}Hand")),
            ("{s}_thigh".into(), p("{S}UpLeg")),
            ("{s}_shin".into(), p("{S}Leg")),
            ("{s}_foot".into(), p("{S}Foot")),
        ];
        let rows: Vec<(&str, &str, &str)> = rows
            .iter()
            .map(|(a, b)| (a.as_str(), b.as_str(), "name"))
            .collect();
        expect(&r, &rows, left_right);
        assert!(driver(&r, "left_foot").2.contains("LeftToeBase"));
        assert_close(&format!("mixamo {prefix}"), &r, 0.03);
    }
}

#[test]
fn rigify_deform_bones_map_and_its_spine_numbers_give_neck_and_head() {
    let r = run(&rigify());
    expect(
        &r,
        &[
            ("pelvis", "DEF-spine", "structure"),
            ("torso", "DEF-spine.001", "name"),
            ("head", "DEF-spine.004", "structure"),
            ("{s}_upper_arm", "DEF-upper_arm.{S}", "name"),
            ("{s}_lower_arm", "DEF-forearm.{S}", "name"),
            ("{s}_hand", "DEF-hand.{S}", "name"),
            ("{s}_thigh", "DEF-thigh.{S}", "name"),
            ("{s}_shin", "DEF-shin.{S}", "name"),
            ("{s}_foot", "DEF-foot.{S}", "name"),
        ],
        lr,
    );
    let (_, _, why) = driver(&r, "head");
    assert!(
        why.contains("arms branch off at DEF-spine.003") && why.contains("DEF-spine.006"),
        "{why}"
    );
    assert!(driver(&r, "pelvis").2.contains("where the legs meet"));
    assert!(driver(&r, "left_foot").2.contains("DEF-toe.L"));
    assert_close("rigify", &r, 0.03);
}

#[test]
fn unreal_mannequins_map_with_numbered_spines_twist_and_ik_bones() {
    for ue5 in [false, true] {
        let r = run(&unreal(ue5));
        expect(
            &r,
            &[
                ("pelvis", "pelvis", "name"),
                ("torso", "spine_01", "name"),
                ("head", "neck_01", "name"),
                ("{s}_upper_arm", "upperarm_{S}", "name"),
                ("{s}_lower_arm", "lowerarm_{S}", "name"),
                ("{s}_hand", "hand_{S}", "name"),
                ("{s}_thigh", "thigh_{S}", "name"),
                ("{s}_shin", "calf_{S}", "name"),
                ("{s}_foot", "foot_{S}", "name"),
            ],
            lr_lower,
        );
        assert!(driver(&r, "right_foot").2.contains("ball_r"));
        assert!(driver(&r, "head").2.contains("head orientation from head"));
        assert_close(&format!("unreal ue5={ue5}"), &r, 0.03);
    }
}

#[test]
fn biped_rigs_map_by_name() {
    let r = run(&biped());
    expect(
        &r,
        &[
            ("pelvis", "Bip01 Pelvis", "name"),
            ("torso", "Bip01 Spine", "name"),
            ("head", "Bip01 Neck", "name"),
            ("{s}_upper_arm", "Bip01 {S} UpperArm", "name"),
            ("{s}_lower_arm", "Bip01 {S} Forearm", "name"),
            ("{s}_hand", "Bip01 {S} Hand", "name"),
            ("{s}_thigh", "Bip01 {S} Thigh", "name"),
            ("{s}_shin", "Bip01 {S} Calf", "name"),
            ("{s}_foot", "Bip01 {S} Foot", "name"),
        ],
        lr,
    );
    assert!(driver(&r, "left_foot").2.contains("Bip01 L Toe0"));
    assert_close("biped", &r, 0.03);
}

// ---------------------------------------------------------------------------------------------
// Removed bones: the anatomy places them.

#[test]
fn a_hand_is_where_the_finger_chains_meet() {
    // The issue's rig: LowerArm.L → Palm1.L, Palm2.L, Thumb.L.
    let r = run(&blender_palms());
    expect(
        &r,
        &[
            ("{s}_hand", "<{side}_hand>", "derived"),
            ("{s}_lower_arm", "LowerArm.{S}", "name"),
            ("{s}_upper_arm", "UpperArm.{S}", "name"),
            ("torso", "Spine", "name"),
            ("{s}_foot", "Foot.{S}", "name"),
        ],
        lr,
    );
    let (_, _, why) = driver(&r, "left_hand");
    assert!(
        why.contains("finger chains Palm1.L, Thumb.L, Palm2.L") && why.contains("LowerArm.L"),
        "{why}"
    );
    assert!(r
        .report
        .correspondence
        .contains(&("left_hand".into(), "<left_hand>".into())));
    assert_close("palms", &r, 0.03);
    // The same with glTF-style rest frames: the derived point moves with them.
    let g = run(&blender_palms().with_rest_frames());
    let d = g
        .clip
        .frames
        .iter()
        .zip(&r.clip.frames)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(d < 1e-6, "{d}");

    // Mixamo without its hand bones: the finger chains hang from the forearm.
    let rig = mixamo("mixamorig:")
        .remove("mixamorig:LeftHand")
        .remove("mixamorig:RightHand");
    let r = run(&rig);
    expect(&r, &[("{s}_hand", "<{side}_hand>", "derived")], left_right);
    assert!(driver(&r, "right_hand")
        .2
        .contains("mixamorig:RightHandIndex1"));
    // The finger bases of this rig sit at the wrist, so the derived point is the wrist.
    assert_close("mixamo without hands", &r, 0.02);
}

#[test]
fn a_hand_is_the_arm_chains_end_below_the_forearm() {
    // An unnamed palm joint (Mixamo's hand renamed) whose children are the finger chains.
    let mut rig = mixamo("");
    for (cmu, palm) in [("LeftHand", "Palm_L"), ("RightHand", "Palm_R")] {
        let i = rig.idx(cmu);
        rig.0.skeleton.joints[i].name = palm.into();
    }
    let r = run(&rig);
    let (src, rule, why) = driver(&r, "left_hand");
    assert_eq!((src, rule), ("Palm_L", "structure"), "{why}");
    assert!(
        why.contains("where the finger chains LeftHandIndex1, LeftHandThumb1, LeftHandMiddle1")
            && why.contains("below the forearm LeftForeArm"),
        "{why}"
    );
    assert_close("palm bone", &r, 0.03);

    // A BVH forearm that ends in an end site (no hand, no fingers).
    let rig = mixamo("").cut("LeftHand").cut("RightHand");
    let r = run(&rig);
    let (src, rule, why) = driver(&r, "left_hand");
    assert_eq!((src, rule), ("<left_hand>", "derived"), "{why}");
    assert!(
        why.contains("end of the forearm LeftForeArm (its end site)"),
        "{why}"
    );
    assert_close("forearm end site", &r, 0.02);
}

#[test]
fn an_unnamed_forearm_is_the_joint_between_upper_arm_and_hand() {
    let mut rig = unreal(false);
    for s in ["l", "r"] {
        let i = rig.idx(&format!("lowerarm_{s}"));
        rig.0.skeleton.joints[i].name = format!("Bone_{s}");
    }
    let r = run(&rig);
    let (src, rule, why) = driver(&r, "left_lower_arm");
    assert_eq!((src, rule), ("Bone_l", "structure"), "{why}");
    assert!(why.contains("between upperarm_l and hand_l"), "{why}");
    assert_close("unnamed forearm", &r, 0.03);
}

#[test]
fn feet_without_toes_and_toes_without_names() {
    // The toe bone removed: its end marker is the foot's only child, so it gives the direction.
    let rig = mixamo("").remove("LeftToeBase").remove("RightToeBase");
    let r = run(&rig);
    let (src, _, why) = driver(&r, "left_foot");
    assert_eq!(src, "LeftFoot");
    assert!(
        why.contains("LeftToe_End (the only child of the foot LeftFoot)"),
        "{why}"
    );
    assert_close("toe end", &r, 0.03);
    // No toe at all: the foot follows the source foot's rotation.
    let rig = rig.remove("LeftToe_End").remove("RightToe_End");
    let r = run(&rig);
    let (src, rule, why) = driver(&r, "left_foot");
    assert_eq!((src, rule), ("LeftFoot", "name"));
    assert!(!why.contains("toe"), "{why}");
    assert_close("no toe", &r, 0.03);
}

#[test]
fn a_missing_neck_is_derived_where_the_arms_branch_off() {
    // Mixamo without the neck bone: the head hangs from Spine2 between the shoulders.
    let rig = mixamo("").remove("Neck");
    let r = run(&rig);
    let (src, rule, why) = driver(&r, "head");
    assert_eq!((src, rule), ("<neck>", "derived"), "{why}");
    assert!(
        why.contains("between the arm chains LeftShoulder and RightShoulder")
            && why.contains("leave Spine2")
            && why.contains("head orientation from Head"),
        "{why}"
    );
    assert_close("no neck", &r, 0.03);
    // An unnamed neck bone between the chest and the head: the central chain.
    let mut rig = mixamo("");
    let i = rig.idx("Neck");
    rig.0.skeleton.joints[i].name = "Bone.004".into();
    let r = run(&rig);
    let (src, rule, why) = driver(&r, "head");
    assert_eq!((src, rule), ("Bone.004", "structure"), "{why}");
    assert_close("unnamed neck", &r, 0.03);
}

// ---------------------------------------------------------------------------------------------
// Ambiguity and broken anatomy: refused, not guessed; a mapping file overrides.

#[test]
fn two_candidate_hands_are_refused() {
    // Two joints named like the left hand in different branches.
    let rig = mixamo("").add("Spine2", "hand.L", DVec3::new(3.0, 0.0, 0.0));
    let e = refusal(&rig);
    assert!(
        e.contains("[left_hand]")
            && e.contains("left_hand is ambiguous: hand.L, LeftHand are named alike"),
        "{e}"
    );
    // A forearm carrying two branching palms (two hands?) and no hand bone.
    let mut rig = blender_palms();
    for s in ["L", "R"] {
        rig = rig.add(
            &format!("Palm1.{s}"),
            &format!("Extra1.{s}"),
            DVec3::new(0.5, 0.0, 0.2),
        );
        rig = rig.add(
            &format!("Palm2.{s}"),
            &format!("Extra2.{s}"),
            DVec3::new(0.5, 0.0, 0.2),
        );
    }
    let e = refusal(&rig);
    assert!(
        e.contains(
            "left_hand is ambiguous: Palm1.L, Palm2.L both branch below the forearm LowerArm.L"
        ),
        "{e}"
    );
    // Two central chains where the arms branch off, and no neck name.
    let rig = mixamo("")
        .remove("Neck")
        .add("Spine2", "Bone.007", DVec3::new(0.0, 1.0, 0.0));
    let e = refusal(&rig);
    assert!(e.contains("neck is ambiguous: Head, Bone.007"), "{e}");
}

#[test]
fn a_shin_ending_in_a_toe_has_no_ankle_and_is_refused() {
    let rig = unreal(false).remove("foot_l");
    let e = refusal(&rig);
    assert!(
        e.contains("[left_foot]") && e.contains("the shin calf_l ends in the toe ball_l"),
        "{e}"
    );
    // A hand named under the wrong arm: out of chain order.
    let mut rig = mixamo("");
    let (a, b) = (rig.idx("LeftHand"), rig.idx("RightHand"));
    rig.0.skeleton.joints[a].name = "RightHand".into();
    rig.0.skeleton.joints[b].name = "LeftHand".into();
    let e = refusal(&rig);
    assert!(e.contains("is not below the"), "{e}");
}

#[test]
fn a_mapping_file_overrides_the_automatic_mapping() {
    // The ambiguous two-palm rig, mapped by hand.
    let mut rig = blender_palms();
    for s in ["L", "R"] {
        rig = rig.add(
            &format!("Palm1.{s}"),
            &format!("Extra1.{s}"),
            DVec3::new(0.5, 0.0, 0.2),
        );
        rig = rig.add(
            &format!("Palm2.{s}"),
            &format!("Extra2.{s}"),
            DVec3::new(0.5, 0.0, 0.2),
        );
    }
    let mut text =
        String::from("[joints]\npelvis = \"Hips\"\ntorso = \"Spine\"\nhead = \"Neck\"\n");
    for (side, s) in [("left", "L"), ("right", "R")] {
        for (body, joint) in [
            ("upper_arm", "UpperArm"),
            ("lower_arm", "LowerArm"),
            ("hand", "Palm1"),
            ("thigh", "UpperLeg"),
            ("shin", "LowerLeg"),
            ("foot", "Foot"),
        ] {
            text += &format!("{side}_{body} = \"{joint}.{s}\"\n");
        }
    }
    let map = MappingFile::parse(&text, "palms.toml").unwrap();
    let r = retarget::retarget(
        &rig.0,
        model(),
        Some(&map),
        &RetargetOptions::default(),
        "m",
    )
    .unwrap();
    let (src, rule, why) = driver(&r, "left_hand");
    assert_eq!((src, rule), ("Palm1.L", "mapping file"), "{why}");
    assert!(why.contains("left_hand = \"Palm1.L\""), "{why}");
    assert_eq!(r.report.drivers.len(), 15);
    assert_close("mapping file", &r, 0.03);
}

// ---------------------------------------------------------------------------------------------
// The CLI: --help and the report's drivers, on a BVH file written from a built rig.

/// BVH text of a rig whose rest rotations are the identity (every joint with rotation channels
/// in Z, X, Y order, position channels where its translation varies).
fn to_bvh(rig: &Rig) -> String {
    to_bvh_with_orders(rig, &|_| EulerRot::ZXY)
}

/// The BVH rotation channels of an intrinsic Euler order (`CHANNELS` lists them in order).
fn rotation_channels(order: EulerRot) -> &'static str {
    match order {
        EulerRot::XYZ => "Xrotation Yrotation Zrotation",
        EulerRot::XZY => "Xrotation Zrotation Yrotation",
        EulerRot::YXZ => "Yrotation Xrotation Zrotation",
        EulerRot::YZX => "Yrotation Zrotation Xrotation",
        EulerRot::ZXY => "Zrotation Xrotation Yrotation",
        EulerRot::ZYX => "Zrotation Yrotation Xrotation",
        other => panic!("not an intrinsic three-axis order: {other:?}"),
    }
}

/// [`to_bvh`] with joint `j`'s rotation channels in the order `order(j)`.
fn to_bvh_with_orders(rig: &Rig, order_of: &dyn Fn(usize) -> EulerRot) -> String {
    let sk = &rig.0.skeleton;
    let frames = &rig.0.animation.frames;
    let moves = |j: usize| {
        j == 0
            || frames.iter().any(|f| {
                f.local_translations
                    .as_ref()
                    .is_some_and(|t| (t[j] - sk.joints[j].offset).length() > 1e-12)
            })
    };
    let mut out = String::from("HIERARCHY\n");
    let mut order = Vec::new();
    #[allow(clippy::too_many_arguments)]
    fn write(
        sk: &motion::skeleton::SourceSkeleton,
        j: usize,
        depth: usize,
        moves: &dyn Fn(usize) -> bool,
        rotation: &dyn Fn(usize) -> EulerRot,
        out: &mut String,
        order: &mut Vec<usize>,
    ) {
        let pad = "  ".repeat(depth);
        let kind = if depth == 0 { "ROOT" } else { "JOINT" };
        let o = sk.joints[j].offset;
        out.push_str(&format!("{pad}{kind} {}\n{pad}{{\n", sk.joints[j].name));
        out.push_str(&format!("{pad}  OFFSET {:.9} {:.9} {:.9}\n", o.x, o.y, o.z));
        let pos = if moves(j) {
            "Xposition Yposition Zposition "
        } else {
            ""
        };
        let n = if moves(j) { 6 } else { 3 };
        out.push_str(&format!(
            "{pad}  CHANNELS {n} {pos}{}\n",
            rotation_channels(rotation(j))
        ));
        order.push(j);
        let kids: Vec<usize> = (0..sk.len())
            .filter(|&c| sk.joints[c].parent == Some(j))
            .collect();
        for c in &kids {
            write(sk, *c, depth + 1, moves, rotation, out, order);
        }
        if let (true, Some(e)) = (kids.is_empty(), sk.joints[j].end_site) {
            out.push_str(&format!(
                "{pad}  End Site\n{pad}  {{\n{pad}    OFFSET {:.9} {:.9} {:.9}\n{pad}  }}\n",
                e.x, e.y, e.z
            ));
        }
        out.push_str(&format!("{pad}}}\n"));
    }
    write(sk, 0, 0, &moves, order_of, &mut out, &mut order);
    out.push_str(&format!(
        "MOTION\nFrames: {}\nFrame Time: {:.7}\n",
        frames.len(),
        1.0 / rig.0.animation.fps
    ));
    for f in frames {
        let mut row = Vec::new();
        for &j in &order {
            if moves(j) {
                let t = if j == 0 {
                    f.root_translation
                } else {
                    f.local_translations.as_ref().unwrap()[j]
                };
                row.extend([t.x, t.y, t.z]);
            }
            let (a, b, c) = f.local_rotations[j].to_euler(order_of(j));
            row.extend([a, b, c].map(f64::to_degrees));
        }
        let row: Vec<String> = row.iter().map(|v| format!("{v:.9}")).collect();
        out.push_str(&(row.join(" ") + "\n"));
    }
    out
}

#[test]
fn cli_report_says_what_drives_each_body_and_why() {
    let help = Command::new(env!("CARGO_BIN_EXE_retarget"))
        .arg("--help")
        .output()
        .unwrap();
    let help = String::from_utf8_lossy(&help.stdout);
    assert!(
        help.contains("drivers") && help.contains("derived"),
        "{help}"
    );

    let dir = std::env::temp_dir().join(format!("retarget_rigs_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bvh_path = dir.join("palms.bvh");
    std::fs::write(&bvh_path, to_bvh(&blender_palms())).unwrap();
    let rep = dir.join("palms.json");
    let out = Command::new(env!("CARGO_BIN_EXE_retarget"))
        .arg(&bvh_path)
        .arg("--model")
        .arg(model_path())
        .arg("--report")
        .arg(&rep)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&rep).unwrap()).unwrap();
    let drivers = r["drivers"].as_array().unwrap();
    assert_eq!(drivers.len(), 15);
    let hand = drivers.iter().find(|d| d["body"] == "left_hand").unwrap();
    assert_eq!(hand["source"], "<left_hand>");
    assert_eq!(hand["rule"], "derived");
    let why = hand["why"].as_str().unwrap();
    assert!(why.contains("Palm1.L, Thumb.L, Palm2.L"), "{why}");
    let thigh = drivers.iter().find(|d| d["body"] == "left_thigh").unwrap();
    assert_eq!(thigh["why"], "name match: UpperLeg.L (alias \"upperleg\")");
    // `correspondence` keeps its meaning: [body, source] pairs, the derived point by name.
    let corr = r["correspondence"].as_array().unwrap();
    assert!(corr
        .iter()
        .any(|p| p[0] == "left_hand" && p[1] == "<left_hand>"));
    assert!(r["keypoint_mpjpe_m"].as_f64().unwrap() < 0.035);
    std::fs::remove_dir_all(&dir).ok();

    // An automatically refused rig: one line naming what is missing, status 2.
    let out = Command::new(env!("CARGO_BIN_EXE_retarget"))
        .arg(data_dir().join("gltf/RiggedSimple.glb"))
        .arg("--model")
        .arg(model_path())
        .args(["--report", "/tmp/never_written.json"])
        .output()
        .unwrap();
    common::assert_fails_with(&out, "no source joint matches the required joints [neck");
}

// ---------------------------------------------------------------------------------------------
// Mixed channel orders (issue #18 §1): the same motion written with a different Euler order
// per joint, as 3ds Max and DAZ exports do, retargets to the same clip within the targets.

#[test]
fn mixed_channel_orders_give_the_same_retarget_within_the_targets() {
    let opts = bvh::BvhOptions {
        scale: 1.0,
        skip_tpose: true,
    };
    let whole = Rig(bvh::load(data_dir().join("bvh_cmu/02_01.bvh"), &opts)
        .unwrap()
        .clip);
    let plain = run(&whole);
    let orders = [
        EulerRot::ZXY,
        EulerRot::XYZ,
        EulerRot::YZX,
        EulerRot::ZYX,
        EulerRot::XZY,
        EulerRot::YXZ,
    ];
    for shift in [0, 3] {
        let text = to_bvh_with_orders(&whole, &|j| orders[(j + shift) % orders.len()]);
        let no_skip = bvh::BvhOptions {
            scale: 1.0,
            skip_tpose: false,
        };
        let mixed = bvh::parse(&text, "mixed.bvh", &no_skip).unwrap();
        let used: std::collections::HashSet<String> = mixed
            .channels
            .iter()
            .map(|c| format!("{:?}", &c[c.len() - 3..]))
            .collect();
        assert_eq!(used.len(), 6, "every order is used: {used:?}");
        let r = run(&Rig(mixed.clip));
        let rep = &r.report;
        let what = format!("orders shifted by {shift}: {rep:?}");
        // The walk targets of the issue, and no jump.
        assert!(
            rep.keypoint_mpjpe_m <= 0.03 && rep.keypoint_max_m <= 0.08,
            "{what}"
        );
        assert!(rep.foot_skate_m_per_s <= 0.05, "{what}");
        assert!(rep.max_penetration_m <= 0.01, "{what}");
        assert_eq!(rep.joint_limit_violations, 0, "{what}");
        assert!(rep.max_joint_speed_rad_s <= 30.0, "{what}");
        // The same motion: the same clip as the original file's, up to the 1e-9 degrees the
        // text keeps.
        let worst = r
            .clip
            .frames
            .iter()
            .zip(&plain.clip.frames)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f64, f64::max);
        assert!(
            worst < 1e-4,
            "{what}: largest coordinate difference {worst}"
        );
    }
}
