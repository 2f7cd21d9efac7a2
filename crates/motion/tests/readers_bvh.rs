//! BVH reader: the real CMU files in shared/data/bvh_cmu, synthetic files for the channel
//! conventions, and truncated / corrupted copies.

mod common;

use common::*;
use glam::{DQuat, DVec3};
use motion::readers::bvh::{self, BvhChannel, BvhOptions, CMU_BVH_SCALE};
use motion::readers::{Axis, Location};

struct Expect {
    file: &'static str,
    frames_in_file: usize,
    joints: usize,
    channels: usize,
    end_sites: usize,
    tpose: bool,
}

const FILES: [Expect; 5] = [
    Expect {
        file: "bvh_cmu/01_01.bvh",
        frames_in_file: 2752,
        joints: 31,
        channels: 96,
        end_sites: 7,
        tpose: true,
    },
    Expect {
        file: "bvh_cmu/02_01.bvh",
        frames_in_file: 344,
        joints: 31,
        channels: 96,
        end_sites: 7,
        tpose: true,
    },
    Expect {
        file: "bvh_cmu/131_01_max.bvh",
        frames_in_file: 994,
        joints: 31,
        channels: 96,
        end_sites: 7,
        tpose: false,
    },
    Expect {
        file: "bvh_cmu/131_03_max.bvh",
        frames_in_file: 1102,
        joints: 31,
        channels: 96,
        end_sites: 7,
        tpose: false,
    },
    Expect {
        file: "bvh_cmu/11_01_daz.bvh",
        frames_in_file: 598,
        joints: 43,
        channels: 132,
        end_sites: 14,
        tpose: true,
    },
];

#[test]
fn real_files_have_the_documented_counts() {
    for e in &FILES {
        let start = std::time::Instant::now();
        let raw = bvh::load(data_file(e.file), &BvhOptions::default()).unwrap();
        let elapsed = start.elapsed();
        let m = bvh::load(data_file(e.file), &BvhOptions::cmu()).unwrap();
        eprintln!(
            "{}: parsed in {:.1} ms",
            e.file,
            elapsed.as_secs_f64() * 1e3
        );
        assert_eq!(raw.clip.num_frames(), e.frames_in_file, "{}", e.file);
        assert!(!raw.skipped_tpose);
        assert_eq!(m.skipped_tpose, e.tpose, "{}", e.file);
        assert_eq!(
            m.clip.num_frames(),
            e.frames_in_file - usize::from(e.tpose),
            "{}",
            e.file
        );
        assert_eq!(m.clip.skeleton.len(), e.joints, "{}", e.file);
        let channels: usize = m.channels.iter().map(Vec::len).sum();
        assert_eq!(channels, e.channels, "{}", e.file);
        let ends = m
            .clip
            .skeleton
            .joints
            .iter()
            .filter(|j| j.end_site.is_some())
            .count();
        assert_eq!(ends, e.end_sites, "{}", e.file);
        assert_eq!(m.clip.animation.fps, 120.0, "{}", e.file);
        m.clip.validate().unwrap();
        // Frames after the dropped T-pose are the file's frames 1.. unchanged.
        if e.tpose {
            assert_eq!(m.clip.animation.frames[0], {
                let mut f = raw.clip.animation.frames[1].clone();
                f.root_translation *= CMU_BVH_SCALE;
                f
            });
        }
    }
}

#[test]
fn cmu_joint_names_and_rotation_orders() {
    let m = bvh::load(data_file("bvh_cmu/01_01.bvh"), &BvhOptions::cmu()).unwrap();
    let names: Vec<&str> = m
        .clip
        .skeleton
        .joints
        .iter()
        .map(|j| j.name.as_str())
        .collect();
    assert_eq!(
        &names[..6],
        [
            "Hips",
            "LHipJoint",
            "LeftUpLeg",
            "LeftLeg",
            "LeftFoot",
            "LeftToeBase"
        ]
    );
    assert_eq!(names[30], "RThumb");
    let zyx = [Axis::Z, Axis::Y, Axis::X].map(BvhChannel::Rotation);
    assert!(m.channels[1..].iter().all(|c| c[..] == zyx));
    assert_eq!(
        m.channels[0][..3],
        [Axis::X, Axis::Y, Axis::Z].map(BvhChannel::Position)
    );

    // 131_01_max: ZYX on 19 joints, ZXY on the 12 arm joints.
    let m = bvh::load(data_file("bvh_cmu/131_01_max.bvh"), &BvhOptions::cmu()).unwrap();
    let zxy = [Axis::Z, Axis::X, Axis::Y].map(BvhChannel::Rotation);
    let rot = |c: &Vec<BvhChannel>| c[c.len() - 3..].to_vec();
    let n_zyx = m.channels.iter().filter(|c| rot(c) == zyx).count();
    let n_zxy = m.channels.iter().filter(|c| rot(c) == zxy).count();
    assert_eq!((n_zyx, n_zxy), (19, 12));
    let shoulder = m.clip.skeleton.joint_index("LeftShoulder").unwrap();
    assert_eq!(rot(&m.channels[shoulder]), zxy);

    // DAZ: root ZYX, all others ZXY.
    let m = bvh::load(data_file("bvh_cmu/11_01_daz.bvh"), &BvhOptions::default()).unwrap();
    assert_eq!(rot(&m.channels[0]), zyx);
    assert!(m.channels[1..].iter().all(|c| rot(c) == zxy));
}

#[test]
fn cmu_walk_hip_height_and_limbs_are_human() {
    let m = bvh::load(data_file("bvh_cmu/02_01.bvh"), &BvhOptions::cmu()).unwrap();
    let frames = &m.clip.animation.frames;
    let mean_y = frames.iter().map(|f| f.root_translation.y).sum::<f64>() / frames.len() as f64;
    assert!((0.9..1.0).contains(&mean_y), "hip height {mean_y}");
    // Thigh (LeftUpLeg -> LeftLeg) and shin lengths: 0.35-0.5 m.
    let sk = &m.clip.skeleton;
    for name in ["LeftLeg", "LeftFoot", "RightLeg", "RightFoot"] {
        let l = sk.joints[sk.joint_index(name).unwrap()].offset.length();
        assert!((0.35..0.5).contains(&l), "{name} bone {l}");
    }
    // The feet are below the hips and near the floor in every frame.
    for k in 0..m.clip.num_frames() {
        let p = m.clip.global_positions(k);
        let toe = p[sk.joint_index("LeftToeBase").unwrap()];
        assert!(toe.y < 0.25 && toe.y > -0.1, "frame {k}: toe at {toe}");
    }
    // DAZ file is in centimetres: hip ≈ 0.85 m with scale 0.01.
    let opts = BvhOptions {
        scale: 0.01,
        skip_tpose: true,
    };
    let daz = bvh::load(data_file("bvh_cmu/11_01_daz.bvh"), &opts).unwrap();
    let y = daz.clip.animation.frames[0].root_translation.y;
    assert!((0.75..0.95).contains(&y), "daz hip {y}");
}

#[test]
fn channel_order_is_intrinsic_in_listed_order_and_positions_replace_offsets() {
    let text = "HIERARCHY\nROOT A\n{\n OFFSET 1 2 3\n CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation\n JOINT B\n {\n  OFFSET 0 10 0\n  CHANNELS 4 Yrotation Xrotation Yposition Zrotation\n  End Site\n  {\n   OFFSET 0 0 5\n  }\n }\n}\nMOTION\nFrames: 1\nFrame Time: 0.04\n0.5 1.5 2.5 30 40 50 10 20 7 60\n";
    let m = bvh::parse(
        text,
        "t.bvh",
        &BvhOptions {
            scale: 2.0,
            skip_tpose: false,
        },
    )
    .unwrap();
    assert_eq!(m.clip.animation.fps, 25.0);
    let f = &m.clip.animation.frames[0];
    let d = |x: f64| x.to_radians();
    let ra = DQuat::from_rotation_z(d(30.0))
        * DQuat::from_rotation_x(d(40.0))
        * DQuat::from_rotation_y(d(50.0));
    let rb = DQuat::from_rotation_y(d(10.0))
        * DQuat::from_rotation_x(d(20.0))
        * DQuat::from_rotation_z(d(60.0));
    assert!(f.local_rotations[0].abs_diff_eq(ra, 1e-12));
    assert!(f.local_rotations[1].abs_diff_eq(rb, 1e-12));
    assert_eq!(f.root_translation, DVec3::new(1.0, 3.0, 5.0));
    // Joint B: Yposition 7 replaces OFFSET y = 10; x and z keep the offset; all scaled by 2.
    assert_eq!(
        f.local_translations.as_ref().unwrap()[1],
        DVec3::new(0.0, 14.0, 0.0)
    );
    let p = m.clip.global_positions(0);
    assert!((p[1] - (f.root_translation + ra * DVec3::new(0.0, 14.0, 0.0))).length() < 1e-12);
    let end = m.clip.skeleton.global_end_sites(f)[1].unwrap();
    let expected_end = p[1] + ra * rb * DVec3::new(0.0, 0.0, 10.0);
    assert!((end - expected_end).length() < 1e-12);
}

#[test]
fn tpose_detection_only_drops_a_reference_frame() {
    let make = |rows: &str, n: usize| {
        format!(
            "HIERARCHY\nROOT H\n{{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation\n JOINT K\n {{\n  OFFSET 0 -1 0\n  CHANNELS 3 Zrotation Yrotation Xrotation\n  End Site\n  {{\n   OFFSET 0 -1 0\n  }}\n }}\n}}\nMOTION\nFrames: {n}\nFrame Time: .0083333\n{rows}"
        )
    };
    let opts = BvhOptions {
        scale: 1.0,
        skip_tpose: true,
    };
    let t = make("1 2 3 0 0 0 0 0 0\n1 2 3 5 6 7 40 10 0\n", 2);
    let m = bvh::parse(&t, "a.bvh", &opts).unwrap();
    assert!(m.skipped_tpose);
    assert_eq!(m.clip.num_frames(), 1);
    // A clip that starts moving at once keeps its first frame.
    let t = make("1 2 3 5 6 7 40 10 0\n1 2 3 5 6 7 40 10 0\n", 2);
    assert!(!bvh::parse(&t, "b.bvh", &opts).unwrap().skipped_tpose);
    // Two rest frames in a row: the clip just starts at rest, nothing dropped.
    let t = make("1 2 3 0 0 0 0 0 0\n1 2 3 0 0 0 0 0 0\n", 2);
    assert!(!bvh::parse(&t, "c.bvh", &opts).unwrap().skipped_tpose);
}

#[test]
fn errors_name_the_file_and_line() {
    let text = data_text("bvh_cmu/02_01.bvh");
    let lines: Vec<&str> = text.lines().collect();
    let opts = BvhOptions::default();

    // A row with one value missing: line 190 is frame 2 (1-based lines; row 1 is line 189).
    let mut l = lines.clone();
    let short = l[189].rsplit_once(' ').unwrap().0.to_string();
    l[189] = &short;
    let err = bvh::parse(&l.join("\n"), "02_01.bvh", &opts).unwrap_err();
    assert_eq!(err.location, Location::Line(190), "{err}");
    assert_eq!(
        err.to_string(),
        "02_01.bvh:190: expected 96 channel values, found 95"
    );

    // A number replaced by garbage.
    let garbage = lines[200].replacen("0", "0x#", 1);
    let mut l = lines.clone();
    l[200] = &garbage;
    let err = bvh::parse(&l.join("\n"), "02_01.bvh", &opts).unwrap_err();
    assert_eq!(err.line(), Some(201), "{err}");
    assert!(err.message.contains("expected a number"), "{err}");

    // NaN and infinity are rejected.
    for bad in ["nan", "inf", "-infinity", "1e999"] {
        let row = format!("{bad} {}", lines[200].split_once(' ').unwrap().1);
        let mut l = lines.clone();
        l[200] = &row;
        let err = bvh::parse(&l.join("\n"), "02_01.bvh", &opts).unwrap_err();
        assert_eq!(err.line(), Some(201), "{bad}: {err}");
    }

    // A brace removed in the hierarchy.
    let brace = lines.iter().position(|l| l.trim() == "}").unwrap();
    let mut l = lines.clone();
    l.remove(brace);
    let err = bvh::parse(&l.join("\n"), "02_01.bvh", &opts).unwrap_err();
    assert!(err.line().is_some(), "{err}");

    // Frames says more than the file holds; huge counts do not allocate.
    let t = text.replace("Frames: 344", "Frames: 99999999999");
    let err = bvh::parse(&t, "02_01.bvh", &opts).unwrap_err();
    assert!(
        err.message.contains("file ends after 344 of 99999999999"),
        "{err}"
    );
    let t = text.replace("Frames: 344", "Frames: 343");
    let err = bvh::parse(&t, "02_01.bvh", &opts).unwrap_err();
    assert!(err.message.contains("more motion rows"), "{err}");
    let t = text.replace("Frames: 344", "Frames: 184467440737095516150");
    assert!(bvh::parse(&t, "02_01.bvh", &opts).is_err());

    // Missing file.
    let err = bvh::load("/nonexistent/x.bvh", &opts).unwrap_err();
    assert_eq!(err.location, Location::File);
    assert!(
        err.to_string()
            .starts_with("/nonexistent/x.bvh: cannot read"),
        "{err}"
    );
}

#[test]
fn truncated_copies_fail_with_a_line_and_never_panic() {
    for e in &FILES {
        let text = data_text(e.file);
        // Cutting inside the last number can leave a valid file; any earlier cut cannot.
        let last_token = text.trim_end().rfind(char::is_whitespace).unwrap();
        for cut in cut_points(text.len()) {
            let cut = floor_boundary(&text, cut);
            let r = no_panic(&format!("{} cut at {cut}", e.file), || {
                bvh::parse(&text[..cut], "cut.bvh", &BvhOptions::cmu())
            });
            if cut <= last_token {
                let err = must_fail(r, &format!("{} cut at {cut} parsed", e.file));
                assert_located(&err, "cut.bvh");
            }
        }
    }
}

#[test]
fn names_with_spaces_braces_on_the_joint_line_and_lowercase_keywords() {
    let text = "HIERARCHY\nROOT My Hips {\n offset 0 0 0\n channels 3 Xrotation Yrotation Zrotation\n JOINT Left Leg{\n  OFFSET 0 -1 0\n  end site\n  {\n   OFFSET 0 -1 0\n  }\n }\n}\nMOTION\nFrames : 2\nFrame Time : 0.5\n0 0 0\n90 0 0\n";
    let m = bvh::parse(text, "s.bvh", &BvhOptions::default()).unwrap();
    let names: Vec<&str> = m
        .clip
        .skeleton
        .joints
        .iter()
        .map(|j| j.name.as_str())
        .collect();
    assert_eq!(names, ["My Hips", "Left Leg"]);
    assert_eq!(m.clip.animation.fps, 2.0);
    assert_eq!(m.channels[1], []);
    let p = m
        .clip
        .skeleton
        .global_end_sites(&m.clip.animation.frames[1])[1]
        .unwrap();
    assert!((p - DVec3::new(0.0, 0.0, -2.0)).length() < 1e-12, "{p}");
}
