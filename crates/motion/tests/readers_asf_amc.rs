//! ASF/AMC reader: the real CMU pairs in shared/data/cmu_asf_amc, a cross-check against the BVH
//! conversion of the same trial, synthetic axis/dof-order cases, and broken copies.

mod common;

use common::*;
use glam::{DQuat, DVec3};
use motion::readers::asf_amc::{self, AsfAmcOptions};
use motion::readers::bvh::{self, BvhOptions};
use motion::readers::Location;

const PAIRS: [(&str, &str, usize); 7] = [
    ("01.asf", "01_01.amc", 2751),
    ("07-walk.asf", "07_05-walk.amc", 517),
    ("09-run.asf", "09_06-run.amc", 141),
    ("11.asf", "11_01.amc", 597),
    ("131-dance.asf", "131_04-dance.amc", 1086),
    ("135-martialArts.asf", "135_06-martialArts.amc", 3261),
    ("49.asf", "49_18.amc", 1102),
];

const BONES: [&str; 30] = [
    "lhipjoint",
    "lfemur",
    "ltibia",
    "lfoot",
    "ltoes",
    "rhipjoint",
    "rfemur",
    "rtibia",
    "rfoot",
    "rtoes",
    "lowerback",
    "upperback",
    "thorax",
    "lowerneck",
    "upperneck",
    "head",
    "lclavicle",
    "lhumerus",
    "lradius",
    "lwrist",
    "lhand",
    "lfingers",
    "lthumb",
    "rclavicle",
    "rhumerus",
    "rradius",
    "rwrist",
    "rhand",
    "rfingers",
    "rthumb",
];

fn load_pair(asf: &str, amc: &str) -> asf_amc::AsfAmcMotion {
    let dir = "cmu_asf_amc/";
    asf_amc::load(
        data_file(&format!("{dir}{asf}")),
        data_file(&format!("{dir}{amc}")),
        &AsfAmcOptions::default(),
    )
    .unwrap()
}

#[test]
fn real_pairs_have_the_documented_counts() {
    for (asf, amc, frames) in PAIRS {
        let start = std::time::Instant::now();
        let m = load_pair(asf, amc);
        eprintln!(
            "{amc}: parsed in {:.1} ms",
            start.elapsed().as_secs_f64() * 1e3
        );
        assert_eq!(m.clip.num_frames(), frames, "{amc}");
        assert_eq!(m.first_frame_number, 1, "{amc}");
        assert_eq!(m.clip.animation.fps, 120.0);
        assert_eq!(m.clip.skeleton.len(), 31, "{asf}");
        assert_eq!(m.clip.skeleton.joints[0].name, "root");
        let mut names: Vec<&str> = m.asf.bones.iter().map(|b| b.name.as_str()).collect();
        names.sort_unstable();
        let mut expected = BONES.to_vec();
        expected.sort_unstable();
        assert_eq!(names, expected, "{asf}");
        // 62 DoF: root 6 + 56 bone dofs; lhipjoint and rhipjoint have none.
        let dofs: usize = m.asf.bones.iter().map(|b| b.dofs.len()).sum();
        assert_eq!((m.asf.root.order.len(), dofs), (6, 56), "{asf}");
        // Each AMC frame lists 29 segments: root + 28 bones with dofs.
        assert_eq!(
            m.asf.bones.iter().filter(|b| !b.dofs.is_empty()).count(),
            28
        );
        assert!((m.asf.metres_per_unit() - 0.056444).abs() < 1e-6);
        m.clip.validate().unwrap();
        // Plausible: hips about a metre up (mean over the clip), feet near the floor.
        let f = &m.clip.animation.frames;
        let mean_y = f.iter().map(|p| p.root_translation.y).sum::<f64>() / f.len() as f64;
        assert!((0.7..1.1).contains(&mean_y), "{amc}: hip height {mean_y}");
        let ltoes = m.clip.skeleton.joint_index("ltoes").unwrap();
        let min_toe = (0..m.clip.num_frames())
            .map(|k| m.clip.global_positions(k)[ltoes].y)
            .fold(f64::INFINITY, f64::min);
        assert!(
            (-0.1..0.15).contains(&min_toe),
            "{amc}: lowest toe {min_toe}"
        );
    }
}

#[test]
fn walk_and_run_have_human_limb_lengths() {
    for (asf, amc, _) in &PAIRS[1..3] {
        let m = load_pair(asf, amc);
        let sk = &m.clip.skeleton;
        let bone = |name: &str| sk.joints[sk.joint_index(name).unwrap()].offset.length();
        // Offsets of the child joints are the parent bones' vectors.
        for (child, lo, hi) in [
            ("ltibia", 0.35, 0.5),
            ("lfoot", 0.35, 0.5),
            ("lradius", 0.22, 0.35),
        ] {
            let l = bone(child);
            assert!((lo..hi).contains(&l), "{asf}: bone before {child} is {l} m");
        }
    }
}

/// The BVH 01_01.bvh is Hahne's conversion of 01.asf + 01_01.amc (with a T-pose frame 0). Its
/// legs and lower spine use the same bone vectors, so those joints must coincide frame by
/// frame; its upper body drops the thorax and wrist lengths, so there only limb lengths agree.
#[test]
fn asf_amc_agrees_with_the_bvh_of_the_same_trial() {
    let amc = load_pair("01.asf", "01_01.amc");
    let bvh = bvh::load(data_file("bvh_cmu/01_01.bvh"), &BvhOptions::cmu()).unwrap();
    assert!(bvh.skipped_tpose);
    assert_eq!(bvh.clip.num_frames(), amc.clip.num_frames());
    let pairs = [
        ("Hips", "root"),
        ("LeftUpLeg", "lfemur"),
        ("LeftLeg", "ltibia"),
        ("LeftFoot", "lfoot"),
        ("LeftToeBase", "ltoes"),
        ("RightUpLeg", "rfemur"),
        ("RightLeg", "rtibia"),
        ("RightFoot", "rfoot"),
        ("RightToeBase", "rtoes"),
        ("Spine", "upperback"),
        ("Spine1", "thorax"),
    ];
    let (bs, asx) = (&bvh.clip.skeleton, &amc.clip.skeleton);
    let idx: Vec<(usize, usize)> = pairs
        .iter()
        .map(|(b, a)| (bs.joint_index(b).unwrap(), asx.joint_index(a).unwrap()))
        .collect();
    let mut worst: f64 = 0.0;
    for k in (0..amc.clip.num_frames()).step_by(7) {
        let pb = bvh.clip.global_positions(k);
        let pa = amc.clip.global_positions(k);
        for &(b, a) in &idx {
            worst = worst.max((pb[b] - pa[a]).length());
        }
    }
    eprintln!("BVH vs ASF/AMC 01_01: worst joint distance {worst:.2e} m");
    // BVH values are printed with 4 decimals (1e-4 degree, 1e-4 unit).
    assert!(worst < 1e-4, "BVH and ASF/AMC joints differ by {worst} m");
    // Joint orientations agree for all 31 joints (both files list them in the same order:
    // the BVH joint whose child offset is an ASF bone's vector rotates with that bone).
    let mut worst_angle: f64 = 0.0;
    for k in (0..amc.clip.num_frames()).step_by(7) {
        let rb = bs.global_transforms(&bvh.clip.animation.frames[k]);
        let ra = asx.global_transforms(&amc.clip.animation.frames[k]);
        for (b, a) in rb.iter().zip(&ra) {
            worst_angle = worst_angle.max(b.rotation.angle_between(a.rotation));
        }
    }
    eprintln!("BVH vs ASF/AMC 01_01: worst joint orientation {worst_angle:.2e} rad");
    assert!(
        worst_angle < 1e-4,
        "orientations differ by {worst_angle} rad"
    );
    // Upper-body limb lengths: upper arm, forearm, clavicle.
    for (bvh_child, asf_child) in [
        ("LeftForeArm", "lradius"),
        ("LeftHand", "lwrist"),
        ("RightArm", "rhumerus"),
    ] {
        let lb = bs.joints[bs.joint_index(bvh_child).unwrap()]
            .offset
            .length();
        let la = asx.joints[asx.joint_index(asf_child).unwrap()]
            .offset
            .length();
        assert!(
            (lb - la).abs() < 1e-4,
            "{bvh_child} {lb} vs {asf_child} {la}"
        );
    }
}

const MINI_ASF: &str = "# test\n:version 1.10\n:name t\n:units\n  length 0.0254\n  angle deg\n:root\n  order TX TY TZ RZ RY RX\n  axis XYZ\n  position 0 0 0\n  orientation 0 0 0\n:bonedata\n  begin\n    id 1\n    name a\n    direction 0 1 0\n    length 2\n    axis 10 20 30 ZXY\n    dof rz rx\n    limits (-90 90)\n           (-inf inf)\n  end\n  begin\n    name b\n    direction 1 0 0\n    length 1\n    axis 0 0 0 XYZ\n  end\n:hierarchy\n  begin\n    root a\n    a b\n  end\n";

#[test]
fn axis_and_dof_orders_follow_the_acclaim_convention() {
    let amc = ":FULLY-SPECIFIED\n:DEGREES\n7\nroot 1 2 3 10 20 30\na 40 50\n";
    let m = asf_amc::parse(MINI_ASF, "t.asf", amc, "t.amc", &AsfAmcOptions::default()).unwrap();
    assert_eq!(m.first_frame_number, 7);
    assert_eq!(m.asf.metres_per_unit(), 1.0);
    let d = |x: f64| x.to_radians();
    let f = &m.clip.animation.frames[0];
    assert_eq!(f.root_translation, DVec3::new(1.0, 2.0, 3.0));
    // Root order RZ RY RX about fixed axes: R = Rx · Ry · Rz.
    let root = DQuat::from_rotation_x(d(30.0))
        * DQuat::from_rotation_y(d(20.0))
        * DQuat::from_rotation_z(d(10.0));
    assert!(f.local_rotations[0].abs_diff_eq(root, 1e-12));
    // Bone a: C from axis 10 20 30 in order ZXY = Ry(20)·Rx(10)·Rz(30); M from dof rz rx =
    // Rx(50)·Rz(40); L = C·M·C⁻¹.
    let c = DQuat::from_rotation_y(d(20.0))
        * DQuat::from_rotation_x(d(10.0))
        * DQuat::from_rotation_z(d(30.0));
    let mm = DQuat::from_rotation_x(d(50.0)) * DQuat::from_rotation_z(d(40.0));
    assert!(f.local_rotations[1].abs_diff_eq(c * mm * c.inverse(), 1e-12));
    assert_eq!(f.local_rotations[2], DQuat::IDENTITY); // b has no dofs
                                                       // b starts at a's end: root + L_root·L_a·(0, 2, 0); b's end site is its own vector.
    let p = m.clip.global_positions(0);
    let expected_b = f.root_translation + root * f.local_rotations[1] * DVec3::new(0.0, 2.0, 0.0);
    assert!((p[2] - expected_b).length() < 1e-12);
    assert_eq!(m.clip.skeleton.joints[2].end_site, Some(DVec3::X));
    assert_eq!(m.asf.bones[0].limits[1], (f64::NEG_INFINITY, f64::INFINITY));
    // Radians in the AMC header override the ASF's degrees.
    let amc = ":RADIANS\n1\nroot 0 0 0 0 0 1\na 0 0\n";
    let m = asf_amc::parse(MINI_ASF, "t.asf", amc, "t.amc", &AsfAmcOptions::default()).unwrap();
    let r = m.clip.animation.frames[0].local_rotations[0];
    assert!(r.abs_diff_eq(DQuat::from_rotation_x(1.0), 1e-12));
}

#[test]
fn errors_name_the_file_and_line() {
    let opts = AsfAmcOptions::default();
    let asf = data_text("cmu_asf_amc/01.asf");
    let amc = data_text("cmu_asf_amc/01_01.amc");
    let amc_lines: Vec<&str> = amc.lines().collect();
    let check = |asf: &str, amc: &str, file: &str, line: usize, contains: &str| {
        let err = asf_amc::parse(asf, "01.asf", amc, "01_01.amc", &opts).unwrap_err();
        assert_eq!(err.file, file, "{err}");
        assert_eq!(err.location, Location::Line(line), "{err}");
        assert!(err.message.contains(contains), "{err}");
    };
    // rhumerus has three dofs.
    let i = amc_lines
        .iter()
        .position(|l| l.starts_with("rhumerus"))
        .unwrap();
    let mut l = amc_lines.clone();
    let short = l[i].rsplit_once(' ').unwrap().0.to_string();
    l[i] = &short;
    check(
        &asf,
        &l.join("\n"),
        "01_01.amc",
        i + 1,
        "'rhumerus' takes 3 values, found 2",
    );
    // Garbage number.
    let mut l = amc_lines.clone();
    let bad = l[i].replacen('-', "x-", 1);
    l[i] = &bad;
    check(&asf, &l.join("\n"), "01_01.amc", i + 1, "expected a number");
    // A missing bone line: reported where the frame ends (next frame number).
    let mut l = amc_lines.clone();
    l.remove(i);
    let next_frame = l.iter().position(|x| x.trim() == "2").unwrap();
    check(
        &asf,
        &l.join("\n"),
        "01_01.amc",
        next_frame + 1,
        "'rhumerus' is missing",
    );
    // A skipped frame number.
    let t = amc.replacen("\n3\r\n", "\n4\r\n", 1);
    let line = 1 + t.lines().position(|x| x.trim() == "4").unwrap();
    check(&asf, &t, "01_01.amc", line, "frame number 4, expected 3");
    // An unknown bone.
    let t = amc.replacen("lfemur", "lfemurX", 1);
    let line = 1 + t.lines().position(|x| x.starts_with("lfemurX")).unwrap();
    check(&asf, &t, "01_01.amc", line, "unknown bone 'lfemurX'");
    // ASF: a corrupted direction, an unknown hierarchy bone, a missing 'end'.
    let asf_lines: Vec<&str> = asf.lines().collect();
    let d = asf_lines
        .iter()
        .position(|l| l.contains("direction"))
        .unwrap();
    let mut l = asf_lines.clone();
    let bad = l[d].replace("0.566809", "0.56#6809");
    l[d] = &bad;
    check(
        &l.join("\n"),
        &amc,
        "01.asf",
        d + 1,
        "'direction' needs 3 numbers",
    );
    let t = asf.replacen("lfemur ltibia", "lfemur ltibiaa", 1);
    let line = 1 + t.lines().position(|x| x.contains("ltibiaa")).unwrap();
    check(&t, &amc, "01.asf", line, "unknown bone 'ltibiaa'");
    let e = asf_lines.iter().position(|l| l.trim() == "end").unwrap();
    let mut l = asf_lines.clone();
    l.remove(e);
    let err = asf_amc::parse(&l.join("\n"), "01.asf", &amc, "01_01.amc", &opts).unwrap_err();
    assert_eq!(err.file, "01.asf");
    assert!(err.message.contains("missing 'end'"), "{err}");
    // A bone missing from the hierarchy.
    let t = asf.replacen("    rhand rfingers\r\n", "", 1);
    let err = asf_amc::parse(&t, "01.asf", &amc, "01_01.amc", &opts).unwrap_err();
    assert!(err.message.contains("'rfingers' is not connected"), "{err}");
}

#[test]
fn truncated_copies_fail_with_a_line_and_never_panic() {
    let opts = AsfAmcOptions::default();
    for (asf_name, amc_name, _) in &PAIRS[1..3] {
        let asf = data_text(&format!("cmu_asf_amc/{asf_name}"));
        let amc = data_text(&format!("cmu_asf_amc/{amc_name}"));
        // A cut ASF never parses (the hierarchy comes last and needs its 'end').
        let hierarchy_end = asf.trim_end().len() - 3;
        for cut in cut_points(asf.len()) {
            let r = no_panic(&format!("{asf_name} cut at {cut}"), || {
                asf_amc::parse(&asf[..cut], "cut.asf", &amc, "m.amc", &opts)
            });
            if cut <= hierarchy_end {
                assert_located(
                    &must_fail(r, &format!("{asf_name} cut at {cut}")),
                    "cut.asf",
                );
            }
        }
        // A cut AMC fails unless the cut falls at a frame boundary or in the last number.
        for cut in cut_points(amc.len()) {
            let text = &amc[..cut];
            let r = no_panic(&format!("{amc_name} cut at {cut}"), || {
                asf_amc::parse(&asf, "a.asf", text, "cut.amc", &opts)
            });
            let last_line = text.trim_end().lines().last().unwrap_or("");
            let at_boundary = last_line.starts_with("rtoes") || last_line.starts_with("ltoes");
            match r {
                Ok(m) => assert!(
                    at_boundary || cut + 3 >= amc.len(),
                    "{amc_name} cut at {cut}: {} frames",
                    m.clip.num_frames()
                ),
                Err(e) => assert_located(&e, "cut.amc"),
            }
        }
    }
}
