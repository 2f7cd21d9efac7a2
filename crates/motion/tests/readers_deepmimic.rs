//! DeepMimic reader: the real humanoid3d clips, the character constants against
//! humanoid3d.txt, forward kinematics, and broken copies.

mod common;

use common::*;
use glam::DVec3;
use motion::readers::deepmimic::{
    self, forward_kinematics, humanoid3d_skeleton, DeepMimicOptions, JointKind, LoopMode,
    HUMANOID3D,
};
use motion::readers::Location;

/// (file, loop, fps, frames) from shared/data/LICENSES.md §2.
const CLIPS: [(&str, LoopMode, f64, usize); 10] = [
    ("humanoid3d_walk.txt", LoopMode::Wrap, 30.0, 39),
    ("humanoid3d_run.txt", LoopMode::Wrap, 30.0, 25),
    ("humanoid3d_jog.txt", LoopMode::Wrap, 30.0, 26),
    ("humanoid3d_zombie_walk.txt", LoopMode::Wrap, 60.0, 102),
    ("humanoid3d_stealthy_walk.txt", LoopMode::Wrap, 24.0, 97),
    ("humanoid3d_cartwheel.txt", LoopMode::Wrap, 60.0, 164),
    ("humanoid3d_jump.txt", LoopMode::Wrap, 60.0, 107),
    ("humanoid3d_dance_a.txt", LoopMode::Wrap, 60.0, 98),
    ("humanoid3d_kick.txt", LoopMode::None, 30.0, 47),
    ("humanoid3d_backflip.txt", LoopMode::Wrap, 16.0, 29),
];

fn load(name: &str) -> deepmimic::DeepMimicMotion {
    deepmimic::load(
        data_file(&format!("deepmimic/{name}")),
        &DeepMimicOptions::default(),
    )
    .unwrap()
}

#[test]
fn real_clips_have_the_documented_counts() {
    for (name, loop_mode, fps, frames) in CLIPS {
        let start = std::time::Instant::now();
        let m = load(name);
        eprintln!(
            "{name}: parsed in {:.2} ms",
            start.elapsed().as_secs_f64() * 1e3
        );
        assert_eq!(m.clip.num_frames(), frames, "{name}");
        assert_eq!(m.loop_mode, loop_mode, "{name}");
        assert_eq!(m.clip.animation.fps, fps, "{name}");
        assert_eq!(*m.frame_durations().last().unwrap(), 0.0, "{name}");
        assert_eq!(m.clip.skeleton.len(), 15);
        m.clip.validate().unwrap();
    }
    // The documented first numbers of the walk.
    let walk = load("humanoid3d_walk.txt");
    assert_eq!(
        &walk.raw_frames[0][..8],
        &[0.033332, 0.0, 0.847532, 0.0, 0.998678, 0.014104, -0.000698, -0.049423]
    );
}

#[test]
fn character_constants_match_humanoid3d_txt() {
    let text = data_text("deepmimic/humanoid3d.txt");
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let joints = v["Skeleton"]["Joints"].as_array().unwrap();
    assert_eq!(joints.len(), HUMANOID3D.len());
    for (j, c) in joints.iter().zip(&HUMANOID3D) {
        assert_eq!(j["Name"].as_str().unwrap(), c.name);
        let parent = j["Parent"].as_i64().unwrap();
        assert_eq!(c.parent.map_or(-1, |p| p as i64), parent, "{}", c.name);
        let attach = [
            j["AttachX"].as_f64().unwrap(),
            j["AttachY"].as_f64().unwrap(),
            j["AttachZ"].as_f64().unwrap(),
        ];
        assert_eq!(attach, c.attach, "{}", c.name);
        for t in ["AttachThetaX", "AttachThetaY", "AttachThetaZ"] {
            assert_eq!(j[t].as_f64().unwrap(), 0.0);
        }
        let kind = match j["Type"].as_str().unwrap() {
            "none" => JointKind::Root,
            "spherical" => JointKind::Spherical,
            "revolute" => JointKind::Revolute,
            "fixed" => JointKind::Fixed,
            other => panic!("type {other}"),
        };
        assert_eq!(kind, c.kind, "{}", c.name);
    }
    // 7 + 8·4 + 4 = 43 pose numbers.
    let n: usize = HUMANOID3D
        .iter()
        .map(|j| match j.kind {
            JointKind::Root => 7,
            JointKind::Spherical => 4,
            JointKind::Revolute => 1,
            JointKind::Fixed => 0,
        })
        .sum();
    assert_eq!(n + 1, deepmimic::FRAME_LEN);
}

#[test]
fn forward_kinematics_agrees_with_the_common_skeleton_and_is_plausible() {
    let sk = humanoid3d_skeleton();
    for (name, ..) in CLIPS {
        let m = load(name);
        let mut worst: f64 = 0.0;
        for (k, raw) in m.raw_frames.iter().enumerate() {
            let direct = forward_kinematics(raw);
            let common = m.clip.global_positions(k);
            for (a, b) in direct.iter().zip(&common) {
                worst = worst.max((*a - *b).length());
            }
        }
        assert!(worst < 1e-12, "{name}: {worst}");
    }
    // Walk: ankles near the floor, head end above the chest, bone lengths preserved.
    let m = load("humanoid3d_walk.txt");
    for k in 0..m.clip.num_frames() {
        let p = m.clip.global_positions(k);
        let ankle = p[5].y.min(p[11].y);
        assert!(
            (0.0..0.2).contains(&ankle),
            "frame {k}: lowest ankle {ankle}"
        );
        assert!(
            p[2].y > p[1].y && p[1].y > p[0].y,
            "frame {k}: spine not upright"
        );
        assert!(((p[4] - p[3]).length() - 0.421546).abs() < 1e-9);
        assert!(((p[5] - p[4]).length() - 0.40987).abs() < 1e-9);
    }
    // Rest pose: the right hip is on +z (DeepMimic's right side), wrists below the shoulders.
    let rest = sk.global_positions(&sk.rest_pose());
    assert_eq!(rest[3], DVec3::new(0.0, 0.0, 0.084887));
    assert!(
        (rest[8] - DVec3::new(-0.02405, 0.236151 + 0.2435 - 0.274788 - 0.258947, 0.18311)).length()
            < 1e-12
    );
}

#[test]
fn errors_name_the_file_and_line() {
    let text = data_text("deepmimic/humanoid3d_walk.txt");
    let opts = DeepMimicOptions::default();
    let line_of = |t: &str, pat: &str| 1 + t.lines().position(|l| l.contains(pat)).unwrap();
    let check = |t: &str, line: usize, contains: &str| {
        let err = deepmimic::parse(t, "walk.txt", &opts).unwrap_err();
        assert_eq!(err.file, "walk.txt");
        assert_eq!(err.line(), Some(line), "{err}");
        assert!(err.message.contains(contains), "{err}");
        assert!(
            err.to_string().starts_with(&format!("walk.txt:{line}:")),
            "{err}"
        );
    };
    // A number replaced by garbage (frame 3 is line 8: "{", "Loop", "Frames", "[", frames…).
    let lines: Vec<&str> = text.lines().collect();
    let mut l = lines.clone();
    let bad = l[7].replacen("0.", "0.x", 1);
    l[7] = &bad;
    check(&l.join("\n"), 8, "");
    // A frame with a value missing, and one with an extra value.
    let mut l = lines.clone();
    let first = l[7].find(',').unwrap();
    let second = first + 1 + l[7][first + 1..].find(',').unwrap();
    let short = format!("{}{}", &l[7][..first], &l[7][second..]);
    l[7] = &short;
    check(&l.join("\n"), 8, "frame 3 has 43 numbers, expected 44");
    let t = text.replacen("0.0333320000,", "0.0333320000, 1.0,", 4);
    check(&t, line_of(&t, "1.0,"), "frame 0 has more than 44 numbers");
    // A brace removed, a bracket removed, a bad Loop, a zero quaternion, NaN-like tokens.
    check(&text.replacen('{', "", 1), 2, "");
    let last = text.trim_end().rfind(']').unwrap();
    let t = format!("{}{}", &text[..last], &text[last + 1..]);
    assert!(deepmimic::parse(&t, "walk.txt", &opts)
        .unwrap_err()
        .line()
        .is_some());
    check(&text.replace("\"wrap\"", "\"loop\""), 2, "\"Loop\" must be");
    let t = text.replacen(
        "0.9986780000,        0.0141040000,       -0.0006980000,       -0.0494230000",
        "0, 0, 0, 0",
        1,
    );
    check(&t, 5, "frame 0: root quaternion has length 0");
    check(&text.replacen("0.8475320000", "NaN", 1), 5, "");
    check(&text.replacen("0.8475320000", "1e999", 1), 5, "");
    // A zero duration before the last frame.
    let t = text.replacen("0.0333320000", "0.0", 1);
    check(&t, 6, "frame 0 has duration 0 but is not the last frame");
    // Not JSON at all / empty.
    let err = deepmimic::parse("", "walk.txt", &opts).unwrap_err();
    assert!(
        matches!(err.location, Location::LineColumn(1, 0) | Location::File),
        "{err}"
    );
    check(
        "{\"Loop\": \"wrap\", \"Frames\": []}",
        1,
        "\"Frames\" is empty",
    );
}

#[test]
fn truncated_copies_fail_with_a_line_and_never_panic() {
    for (name, ..) in CLIPS {
        let text = data_text(&format!("deepmimic/{name}"));
        let end = text.trim_end().len();
        for cut in cut_points(text.len()) {
            let r = no_panic(&format!("{name} cut at {cut}"), || {
                deepmimic::parse(&text[..cut], "cut.txt", &DeepMimicOptions::default())
            });
            if cut < end {
                assert_located(
                    &must_fail(r, &format!("{name} cut at {cut} parsed")),
                    "cut.txt",
                );
            }
        }
    }
}
